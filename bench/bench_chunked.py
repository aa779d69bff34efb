"""Benchmark: a coverage job split into chunks on the local Dask cluster (issue 15, target 6),
against the single-process run, and the chunk plans of jobs too large for one machine.

Run by hand (not under pytest):

    .venv/bin/python bench/bench_chunked.py [--chunks 8] [--workers 2] [--grid-deg 1]

Case: the `walker-24` preset with the `lcns-south-pole` payload and receiver, one day at 60 s
(1441 epochs), the global grid (64,800 cells at 1 deg), PDOP <= 6, no maps. Timed end to end
through `lunanav.api.coverage` into an output folder (coverage.nc, coverage_summary.json):
first in this process, then with ``scheduler="local"`` (`--workers` worker processes,
`--chunks` chunks of grid points; cluster start-up and shut-down included), then once more
into the same folder (every chunk reused from the store). CPU time: this process
(``process_time``) plus its finished children (the worker processes, ``RUSAGE_CHILDREN``);
"in the tasks" is the sum of the worker-side task times. A warm-up on a 30-degree grid loads
the numba cache first. The datasets of the two runs are compared variable by variable.

Then the chunk plans (numbers only, nothing allocated): the 0.05-degree global grid
(25.9 M cells) on 2 local workers and on 8-GB workers of an external cluster, and 10,000
surface users (one day at 60 s, with and without the 1 Hz kinematic EKF).
"""

from __future__ import annotations

import argparse
import os
import platform
import resource
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "src"))

from lunanav.api import coverage, load_scenario, run  # noqa: E402
from lunanav.results.datasets import read_netcdf  # noqa: E402
from lunanav.studies.coverage_chunks import coverage_plan  # noqa: E402
from lunanav.studies.run_chunks import run_plan  # noqa: E402

GLOBAL = (-90.0, 90.0, -180.0, 180.0)


def _cpu() -> float:
    kids = resource.getrusage(resource.RUSAGE_CHILDREN)
    return time.process_time() + kids.ru_utime + kids.ru_stime


def _timed(fn):
    w0, c0 = time.perf_counter(), _cpu()
    out = fn()
    return out, time.perf_counter() - w0, _cpu() - c0


def _same(a, b) -> bool:
    return set(a.variables) == set(b.variables) and all(
        a[k].dtype == b[k].dtype and np.array_equal(a[k].values, b[k].values,
                                                    equal_nan=a[k].dtype.kind == "f")
        for k in a.variables)


def _users_scenario(n: int, filt: bool, duration_s: float = 86400.0):
    changes = {"users": [{"name": f"u{i}", "kind": "surface", "lat_deg": -89.0 + (i % 170),
                          "lon_deg": float(i % 360) - 180.0} for i in range(n)]}
    if filt:
        changes |= {"filter": {"step_s": 1.0}, "sise": {"orbit_m": 15.0, "clock_m": 10.0},
                    "output": {"precision_series": "decimated"}}
    return load_scenario("lcns-south-pole", {**changes, "scenario.duration_s": duration_s})


def users_bench(args) -> None:
    """`lunanav run` of N users in one process and split over the local cluster."""
    sc = _users_scenario(args.users, True, 21600.0)
    run(load_scenario("lcns-llo"), None)  # numba cache
    print(f"load average {os.getloadavg()[0]:.1f} at the start")
    with tempfile.TemporaryDirectory() as tmp:
        one, w1, c1 = _timed(lambda: run(sc, Path(tmp) / "single", plots="none"))
        split, w2, c2 = _timed(lambda: run(sc, Path(tmp) / "split", plots="none",
                                           scheduler="local", workers=args.workers,
                                           chunks=args.chunks, notify=print))
        a, b = Path(tmp) / "single", Path(tmp) / "split"
        same = all(_same(read_netcdf(a / f), read_netcdf(b / f))
                   for f in ("results.nc", "precision.nc"))
    print(f"load average {os.getloadavg()[0]:.1f} at the end")
    print(f"| {args.users} users, 6 h, 1 Hz EKF | wall [s] | CPU [s] | in the tasks [s] |")
    print("|---|---|---|---|")
    print(f"| single process | {w1:.1f} | {c1:.1f} | |")
    print(f"| `--scheduler local --workers {args.workers} --chunks {args.chunks}` | {w2:.1f} | "
          f"{c2:.1f} | {split.chunks['compute_s']:.1f} |")
    print(f"identical results.nc and precision.nc (every variable): {same}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--chunks", type=int, default=8)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--grid-deg", type=float, default=1.0)
    ap.add_argument("--users", type=int, default=0,
                    help="instead: N surface users, 6 h with the 1 Hz EKF (decimated), "
                         "single process against --workers local workers and --chunks chunks")
    ap.add_argument("--serial", action="store_true",
                    help="only the split run in this process (scheduler serial)")
    args = ap.parse_args()
    if args.users:
        return users_bench(args)
    sc = load_scenario("lcns-south-pole", {"constellation.preset": "walker-24"})
    coverage(sc, None, grid_deg=30.0, plots=False)  # numba cache
    print(f"{platform.machine()}, {os.cpu_count()} cores, load average "
          f"{os.getloadavg()[0]:.1f} at the start, Python {platform.python_version()}")
    if args.serial:
        with tempfile.TemporaryDirectory() as tmp:
            res, w, c = _timed(lambda: coverage(sc, Path(tmp) / "serial", grid_deg=args.grid_deg,
                                                plots=False, scheduler="serial",
                                                chunks=args.chunks))
        print(f"| `--scheduler serial --chunks {args.chunks}` | {w:.1f} | {c:.1f} | "
              f"{res.chunks['compute_s']:.1f} | load {os.getloadavg()[0]:.1f} |")
        return
    with tempfile.TemporaryDirectory() as tmp:
        one, w1, c1 = _timed(lambda: coverage(sc, Path(tmp) / "single", grid_deg=args.grid_deg,
                                              plots=False))
        split, w2, c2 = _timed(lambda: coverage(
            sc, Path(tmp) / "split", grid_deg=args.grid_deg, plots=False, scheduler="local",
            workers=args.workers, chunks=args.chunks, notify=print))
        again, w3, c3 = _timed(lambda: coverage(
            sc, Path(tmp) / "split", grid_deg=args.grid_deg, plots=False, scheduler="local",
            workers=args.workers, chunks=args.chunks))
    n = one.dataset.sizes["lat"] * one.dataset.sizes["lon"]
    print(f"load average {os.getloadavg()[0]:.1f} at the end")
    print(f"\n| run ({n:,} cells, walker-24, 1441 epochs) | wall [s] | CPU [s] | in the tasks "
          "[s] |\n|---|---|---|---|")
    print(f"| single process (`lunanav coverage`) | {w1:.1f} | {c1:.1f} | |")
    k = split.chunks
    print(f"| `--scheduler local --workers {args.workers} --chunks {args.chunks}` "
          f"({k['computed']} computed) | {w2:.1f} | {c2:.1f} | {k['compute_s']:.1f} |")
    print(f"| the same again ({again.chunks['reused']} chunks reused) | {w3:.1f} | {c3:.1f} | "
          f"{again.chunks['compute_s']:.1f} |")
    same = _same(one.dataset, split.dataset)
    print(f"\nidentical datasets (every variable, bit for bit): {same}")
    print(f"mean availability {one.summary['mean_availability']:.4f} / "
          f"{split.summary['mean_availability']:.4f}\n")
    for label, sched, gb in (("0.05 deg global, local 2 workers", "local", None),
                             ("0.05 deg global, external 8 GB workers", "tls://h:8786", 8.0)):
        p = coverage_plan(sc, 0.05, GLOBAL, sched, 2 if sched == "local" else 8,
                          worker_memory_gb=gb)
        print(f"- {label}: {p.line()}")
    for filt in (False, True):
        s = _users_scenario(10_000, filt)
        p = run_plan(s, "tls://h:8786", 8, worker_memory_gb=8.0)
        print(f"- 10,000 users{' + 1 Hz EKF (decimated series)' if filt else ''}, 8 GB "
              f"workers: {p.line()}")


if __name__ == "__main__":
    main()
