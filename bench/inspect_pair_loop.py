"""The coverage kernel's vector loops and their runtime alias checks, before and after.

Compiles `coverage_kernel._grid_block` of commit REV (bench/kernel_before.py) and of today in a
fresh numba cache (cached code cannot be inspected) and counts, in the optimised LLVM IR, the
pointer-pair tests (`found.conflict`) of each `vector.memcheck` block (one block per vectorised
loop: the flag-free and flagged pair loops, the DOP loop, small copies) and the vector widths
of the square roots. Run by hand (about two minutes of compiling):

    PYTHONPATH=src .venv/bin/python bench/inspect_pair_loop.py [--before e455bf4]
"""

from __future__ import annotations

import argparse
import atexit
import os
import re
import shutil
import sys
import tempfile
from pathlib import Path

os.environ["NUMBA_CACHE_DIR"] = tempfile.mkdtemp(prefix="lunanav-inspect-")
atexit.register(shutil.rmtree, os.environ["NUMBA_CACHE_DIR"], True)
ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "src"))
sys.path.insert(0, str(ROOT / "bench"))

import numpy as np  # noqa: E402
from bench_coverage_global import scenario_with  # noqa: E402

from lunanav.signal import coverage_kernel  # noqa: E402
from lunanav.studies import coverage as coverage_study  # noqa: E402


def checks(mod, inputs) -> tuple[list[int], list[str]]:
    """(pointer-pair tests per vector.memcheck block, sqrt vector widths) of mod._grid_block."""
    lat, lon = np.linspace(-0.1, 0.1, 50), np.linspace(0.0, 0.3, 50)
    args = mod.grid_kernel_inputs(inputs.sat_pos_me[:3], lat, lon, inputs.elevation_mask_rad,
                                  inputs.payload, inputs.receiver)
    out = [np.zeros((3, 50), np.int8)] + [np.zeros((3, 50), np.float32) for _ in range(5)]
    mod._grid_block(0, 50, *args, *out, 0)
    ir = mod._grid_block.inspect_llvm(mod._grid_block.signatures[0])
    counts = [len(re.findall(r"%found\.conflict[\w.]* = ", block))
              for block in re.split(r"\n(?=[\w.]+:)", ir)
              if block.split(":", 1)[0].startswith("vector.memcheck")]
    return counts, sorted(set(re.findall(r"llvm\.sqrt\.v(\d+)f64", ir)))


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--before", default="e455bf4", help="the baseline commit")
    args = ap.parse_args(argv)
    import kernel_before

    inputs = coverage_study.coverage_inputs(scenario_with("walker-24"))
    for name, mod in ((args.before, kernel_before.load(args.before)[0]),
                      ("this tree", coverage_kernel)):
        counts, widths = checks(mod, inputs)
        print(f"{name}: alias tests per vectorised loop {counts}; sqrt vector widths {widths}")


if __name__ == "__main__":
    main()
