"""Compare two `lunanav run` output folders: NetCDF content bit for bit, other files by bytes.

    .venv/bin/python bench/compare_outputs.py DIR_A DIR_B

For speed work that must not change results (issue 15, target 2): run the same scenario with
the previous code and the new one (e.g. `git archive OLD src | tar -x -C /tmp/old`, then
`PYTHONPATH=/tmp/old/src python -m lunanav.cli.main run SCENARIO -o DIR_A --no-plots`), then
compare. NetCDF: per variable dtype, dimensions, shape, attributes (NaN `_FillValue` equal to
NaN), filters, chunk shapes and raw values (NaN equal to NaN), the global attributes but
`scenario_source` (the scenario's path names the install folder) and the dimensions.
manifest.json is skipped (it holds hashes of the files' bytes, and HDF5 files written by
different code paths may differ in layout with equal content). Exit status 1 on a difference.
"""

from __future__ import annotations

import sys
from pathlib import Path

import netCDF4
import numpy as np

SKIP_GLOBAL = ("scenario_source",)


def _same(x, y) -> bool:
    x, y = np.asarray(x), np.asarray(y)
    return (x.dtype == y.dtype and x.shape == y.shape
            and np.array_equal(x, y, equal_nan=x.dtype.kind == "f"))


def same_netcdf(a: Path, b: Path) -> bool:
    with netCDF4.Dataset(a) as na, netCDF4.Dataset(b) as nb:
        na.set_auto_maskandscale(False)
        nb.set_auto_maskandscale(False)
        if ({k: len(d) for k, d in na.dimensions.items()}
                != {k: len(d) for k, d in nb.dimensions.items()}):
            return False
        if set(na.ncattrs()) != set(nb.ncattrs()) or set(na.variables) != set(nb.variables):
            return False
        if not all(_same(na.getncattr(k), nb.getncattr(k)) for k in na.ncattrs()
                   if k not in SKIP_GLOBAL):
            return False
        for name, va in na.variables.items():
            vb = nb[name]
            if (va.dtype != vb.dtype or va.dimensions != vb.dimensions or va.shape != vb.shape
                    or va.filters() != vb.filters() or va.chunking() != vb.chunking()
                    or set(va.ncattrs()) != set(vb.ncattrs())):
                return False
            if not all(_same(va.getncattr(k), vb.getncattr(k)) for k in va.ncattrs()):
                return False
            if not _same(va[:], vb[:]):
                return False
    return True


def main() -> int:
    a, b = Path(sys.argv[1]), Path(sys.argv[2])
    names = sorted(p.name for p in a.iterdir() if p.is_file())
    other = sorted(p.name for p in b.iterdir() if p.is_file())
    bad = 0 if names == other else 1
    if bad:
        print(f"DIFF file lists: {sorted(set(names) ^ set(other))}")
    for name in (n for n in names if n in other and n != "manifest.json"):
        ok = (same_netcdf(a / name, b / name) if name.endswith(".nc")
              else (a / name).read_bytes() == (b / name).read_bytes())
        print(("same " if ok else "DIFF ") + name)
        bad += not ok
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
