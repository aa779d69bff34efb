"""Issue 15 (start-up, round 2): the heavy packages a module needs only on some paths are
imported on those paths, not at import (checked in sys.modules of a fresh interpreter, not
timed). The DOP853 tableau is scipy's, read on the first propagation: the same arrays."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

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


@pytest.mark.parametrize(("module", "absent"), [
    ("lunanav.orbits.numerical", ("scipy.integrate",)),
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
