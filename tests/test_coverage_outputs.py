"""What `lunanav coverage` writes around the kernel (issue 15, target 5): coverage.nc written in
a second thread while the summary and maps are drawn, the maps of a large run drawn in a worker
process started ahead (`results.figure_pool.FigureWorker`), both giving the same files as the
serial path; `--no-plots` imports no matplotlib (sys.modules of a real CLI process); the DOP
colour bars' plain-text decade labels."""

from __future__ import annotations

import errno
import hashlib
import json
from pathlib import Path

import numpy as np
import pytest
from cli_probe import run_cli_probe, top_level

from lunanav.core.output_folder import OutputFolder
from lunanav.results.datasets import read_netcdf, write_netcdf
from lunanav.results.figure_pool import FigureWorker
from lunanav.results.maps import decade_label
from lunanav.scenario.load import load_scenario
from lunanav.studies import coverage_products
from lunanav.studies.coverage import run_coverage
from lunanav.studies.coverage_products import start_map_worker, write_coverage_outputs

MAPS = ["availability_global.png", "availability_south_polar.png", "pdop_p95_global.png",
        "pdop_p95_south_polar.png"]


@pytest.fixture(scope="module")
def small():
    """lcns-south-pole (one day at 60 s) on a 30 deg grid: 72 cells, the named sites."""
    loaded = load_scenario("lcns-south-pole")
    return loaded, run_coverage(loaded, 30.0, 6.0)


def _modules_after(*args: str) -> tuple[int, set[str], str]:
    res, modules = run_cli_probe(*args, timeout=600)
    return res.returncode, top_level(modules), res.stdout + res.stderr


def test_no_plots_imports_no_matplotlib(tmp_path):
    args = ("coverage", "lcns-south-pole", "--grid-deg", "30", "--no-progress")
    code, modules, out = _modules_after(*args, "-o", str(tmp_path / "a"), "--no-plots")
    assert code == 0, out
    assert "matplotlib" not in modules  # (dask and distributed: xarray's to_netcdf asks them)
    assert (tmp_path / "a" / "coverage.nc").is_file()
    assert not list((tmp_path / "a").glob("*.png"))
    # the same probe sees matplotlib where the maps are drawn (in process: a small run)
    code, modules, out = _modules_after(*args, "-o", str(tmp_path / "b"))
    assert code == 0, out
    assert "matplotlib" in modules
    assert sorted(p.name for p in (tmp_path / "b").glob("*.png")) == MAPS


def _manifest_files(out: Path) -> dict:
    return json.loads((out / "manifest.json").read_text())["files"]


def test_threaded_netcdf_is_the_serial_file(small, tmp_path):
    loaded, ds = small
    out = tmp_path / "o"
    with OutputFolder(out, "coverage", loaded.source, loaded.text):
        figures, files = write_coverage_outputs(ds, loaded, out, 30.0, 6.0, -80.0, plots=False)
    assert [p.name for p in files] == ["coverage.nc", "coverage_summary.json"]
    write_netcdf(ds, tmp_path / "serial.nc")
    threaded, serial = read_netcdf(out / "coverage.nc"), read_netcdf(tmp_path / "serial.nc")
    assert threaded.identical(serial)  # values, dtypes, attributes
    for key in ("availability", "pdop_p95", "min_in_view", "gdop_below_share"):
        np.testing.assert_array_equal(threaded[key].values, ds[key].values)
        assert threaded[key].dtype == ds[key].dtype
    # the manifest lists the file written by the thread, with its digest (fixed order)
    listed = _manifest_files(out)
    assert list(listed) == ["coverage_summary.json", "coverage.nc"]
    digest = hashlib.sha256((out / "coverage.nc").read_bytes()).hexdigest()
    assert listed["coverage.nc"]["sha256"] == digest
    assert json.loads((out / "coverage_summary.json").read_text())["grid_cells"] == 72
    assert figures["grid_cells"] == 72


def test_netcdf_error_in_the_thread_is_raised(small, tmp_path, monkeypatch):
    loaded, ds = small

    def full_disk(ds, path):
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(coverage_products, "write_netcdf", full_disk)
    with pytest.raises(OSError, match="No space left"):
        write_coverage_outputs(ds, loaded, tmp_path / "o", 30.0, 6.0, -80.0, plots=False)


def test_maps_from_the_worker_are_the_same_files(small, tmp_path):
    loaded, ds = small
    outs = {}
    for name in ("here", "worker"):
        out = tmp_path / name
        worker = FigureWorker() if name == "worker" else None
        try:
            with OutputFolder(out, "coverage", loaded.source, loaded.text):
                _, files = write_coverage_outputs(ds, loaded, out, 30.0, 6.0, -80.0, True, worker)
        finally:
            if worker is not None:
                worker.close()
        outs[name] = (out, [p.name for p in files])
    (here, names_here), (there, names_there) = outs["here"], outs["worker"]
    assert names_here == names_there == ["coverage.nc", "coverage_summary.json", *MAPS]
    for m in MAPS:  # drawn by the same code in another process: the same bytes
        assert (here / m).read_bytes() == (there / m).read_bytes(), m
    # the worker's files are recorded in the manifest, in the same order
    assert list(_manifest_files(there)) == list(_manifest_files(here)) == [
        "coverage_summary.json", *MAPS, "coverage.nc"]


def test_map_worker_only_for_large_runs_with_plots(small, monkeypatch):
    loaded, _ = small
    assert start_map_worker(loaded, 72, True) is None  # 72 cells x 1441 epochs: too small
    assert start_map_worker(loaded, 64_800, False) is None  # no plots
    monkeypatch.setattr(coverage_products, "MAP_WORKER_MIN_POINT_EPOCHS", 1)
    worker = start_map_worker(loaded, 72, True)
    try:
        assert isinstance(worker, FigureWorker)
        assert worker.submit(abs, -3).result(timeout=300) == 3
    finally:
        worker.close()


def test_decade_labels_are_matplotlibs_as_plain_text():
    # LogFormatterSciNotation writes $\mathdefault{10^{k}}$ at the decades, nothing between
    assert [decade_label(v) for v in (1.0, 10.0, 100.0, 0.1, 1e-3)] == [
        "10⁰", "10¹", "10²", "10⁻¹", "10⁻³"]
    assert [decade_label(v) for v in (2.0, 50.0, 0.0, -10.0, float("nan"))] == [""] * 5
