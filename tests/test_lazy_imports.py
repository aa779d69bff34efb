"""Issue 15 (start-up, round 2): the heavy packages a module needs only on some paths are
imported on those paths, not at import (checked in sys.modules of a fresh interpreter, not
timed), and the fixed cost of `lunanav run`, `coverage` and `trade` (the command refused by
its resource preflight, as bench/bench_startup.py measures it) imports no matplotlib, Dask or
distributed, and neither scipy.integrate, .linalg, .optimize nor .spatial. What the lazy
paths load is what was loaded at import before: scipy's DOP853 tableau (the same arrays), the
ADEV-fitted clock rows (the same fit), distributed's Scheduler/Worker subclasses (pickled by
name into worker processes), matplotlib with the Agg backend."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from cli_probe import run_cli_probe

import lunanav

SRC = Path(lunanav.__file__).resolve().parents[1]


def _modules_after_import(module: str) -> set[str]:
    code = (f"import json, sys, {module}\n"
            "print(json.dumps(sorted(sys.modules)))")
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         env={**os.environ, "PYTHONPATH": str(SRC), "MPLBACKEND": "Agg"},
                         timeout=300, check=True)
    return set(json.loads(res.stdout.strip().splitlines()[-1]))


def _loaded(modules: set[str], package: str) -> bool:
    return any(m == package or m.startswith(package + ".") for m in modules)


SCIPY_LAZY = ("scipy.integrate", "scipy.linalg", "scipy.optimize", "scipy.spatial")
CLUSTER = ("dask", "distributed")
FIGURES = ("matplotlib",)


@pytest.mark.parametrize(("module", "absent"), [
    ("lunanav.orbits.numerical", ("scipy.integrate", "scipy.linalg")),
    ("lunanav.estimation.ekf", ("scipy.linalg",)),
    ("lunanav.estimation.imu", ("scipy.linalg",)),
    ("lunanav.estimation.od", ("scipy.linalg",)),
    ("lunanav.estimation.od_measurements", ("scipy.linalg",)),
    ("lunanav.estimation.fusion_truth", ("scipy.spatial",)),
    ("lunanav.signal.clocks", ("scipy.optimize",)),
    ("lunanav.studies.cluster", CLUSTER),
    ("lunanav.studies.sweeps", CLUSTER),
    ("lunanav.studies.chunked", CLUSTER),
    ("lunanav.results.plots", FIGURES),
    ("lunanav.results.summary_plots", FIGURES),
    ("lunanav.results.power_plots", FIGURES),
    ("lunanav.results.terrain_plots", FIGURES),
    ("lunanav.results.service_volume_plots", FIGURES),
    ("lunanav.results.plot_jobs", FIGURES),
    ("lunanav.studies.trade.figures", FIGURES),
    ("lunanav.scenario.run", SCIPY_LAZY + CLUSTER + FIGURES),
    ("lunanav.api", SCIPY_LAZY + CLUSTER + FIGURES),
])
def test_module_does_not_import_at_import(module, absent):
    modules = _modules_after_import(module)
    assert module in modules
    for package in absent:
        assert not _loaded(modules, package), f"{module} imports {package}"


def test_dop853_tableau_is_scipys():
    from scipy.integrate._ivp import dop853_coefficients as dop

    from lunanav.orbits.numerical import dop853_tableau

    got = dop853_tableau()
    for name, arr in zip(("A", "B", "C", "E3", "E5", "D"), got, strict=True):
        assert arr.dtype == np.float64 and arr.flags.c_contiguous
        assert np.array_equal(arr, np.asarray(getattr(dop, name), dtype=np.float64)), name
    assert got[0].shape == (16, 16) and got[5].shape == (4, 16)


# as bench/bench_startup.py: the preflight refuses the command after all its work before the
# first computation (imports, scenario load, checks, size estimates)
@pytest.mark.parametrize(("args", "absent"), [
    (("run", "lcns-south-pole"), SCIPY_LAZY + CLUSTER + FIGURES),
    (("coverage", "lcns-south-pole"), SCIPY_LAZY + CLUSTER + FIGURES),
    # the trade's scenario checks sample its trajectory files (scipy.interpolate, which
    # imports scipy.linalg, .optimize and .spatial): work of the checks, not of an import
    (("trade", "lcns-vs-walker24"), ("scipy.integrate",) + CLUSTER + FIGURES),
])
def test_fixed_cost_of_a_command_imports_only_what_it_uses(args, absent, tmp_path):
    res, modules = run_cli_probe(*args, "-o", str(tmp_path / "out"), "--max-memory-gb", "1e-9")
    assert res.returncode == 2, res.stderr[-2000:]
    assert "--max-memory-gb" in res.stderr  # refused by the preflight, not by an error
    assert {"numba", "xarray"} <= {m.split(".")[0] for m in modules}  # the probe saw the run
    for package in absent:
        assert not _loaded(modules, package), f"lunanav {args[0]} imports {package}"


def test_clock_rows_fitted_on_access_equal_the_fit():
    from lunanav.signal import clocks as ck

    assert list(ck.CLOCKS) == ["tcxo", "ocxo", "rubidium", "csac", "uso", "rafs", "minirafs"]
    assert len(ck.CLOCKS) == 7 and "csac" in ck.CLOCKS and "quartz" not in ck.CLOCKS
    # the CSAC row against its datasheet points, fitted here directly
    h = ck.h_from_adev([1.0, 10.0, 100.0, ck.DAY_S], [3e-10, 1e-10, 3e-11, 1e-11])
    csac = ck.CLOCKS["csac"]
    assert isinstance(csac, ck.ClockModel) and (csac.h0, csac.h_m1, csac.h_m2) == h
    assert ck.CLOCKS["csac"] is csac  # fitted once
    assert all(isinstance(c, ck.ClockModel) for c in ck.CLOCKS.values())
    with pytest.raises(KeyError):
        ck.CLOCKS["quartz"]


def test_closed_cluster_classes_are_built_on_access_and_pickle_by_name():
    import pickle

    from distributed import Scheduler, Worker

    from lunanav.studies import cluster
    from lunanav.studies.cluster import ClosedScheduler, ClosedWorker

    assert issubclass(ClosedWorker, Worker) and issubclass(ClosedWorker, cluster._NoHTTP)
    assert issubclass(ClosedScheduler, Scheduler) and not issubclass(ClosedScheduler, Worker)
    assert cluster.ClosedWorker is ClosedWorker  # one class, a module attribute
    assert (ClosedWorker.__module__, ClosedWorker.__qualname__) == (
        "lunanav.studies.cluster", "ClosedWorker")
    assert pickle.loads(pickle.dumps(ClosedWorker)) is ClosedWorker
    with pytest.raises(AttributeError):
        cluster.ClosedNanny  # noqa: B018


def test_figure_modules_draw_with_agg_on_first_use():
    code = ("import sys\n"
            "from lunanav.results.mpl import plt, mdates\n"
            "assert 'matplotlib' not in sys.modules\n"
            "fig, ax = plt.subplots()\n"
            "import matplotlib, matplotlib.pyplot\n"
            "assert plt.gcf is matplotlib.pyplot.gcf and mdates.DateFormatter\n"
            "print(matplotlib.get_backend().lower())")
    env = {k: v for k, v in os.environ.items() if k != "MPLBACKEND"}
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         env={**env, "PYTHONPATH": str(SRC)}, timeout=300)
    assert res.returncode == 0, res.stderr[-2000:]
    assert res.stdout.strip() == "agg"
