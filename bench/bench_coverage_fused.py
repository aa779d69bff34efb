"""Benchmark (issue 15 target 5): the fused coverage kernel + statistics against the two steps.

Run by hand (not under pytest):

    .venv/bin/python bench/bench_coverage_fused.py [--repeat 3] [--cap] [--no-rss] [--write-doc]
    .venv/bin/python bench/bench_coverage_fused.py --before REV [--repeat 3] [--cap] [--write-doc]

With --before REV the baseline is instead the fused kernel of commit REV (bench/kernel_before.py
loads that commit's coverage_kernel.py + coverage_fused.py next to today's; issue 15 target 5,
the pair test and DOP solve): one chunk with NUMBA threads 1 and the default, the global day
and with --cap the 0.1-degree cap, interleaved, CPU and wall time, bit-identity every run;
written to its own section (bench_coverage_pair).

Before: the two steps `run_coverage` took until now, per chunk of points (8,832 by default):
`signal.coverage_kernel.surface_grid_dop` -> (T, chunk) DOP arrays (21 B per epoch and point)
-> `signal.coverage_statistics.one_pass_statistics` (bench_coverage_global.two_step swapped in
for `studies.coverage.surface_grid_statistics`). After: the product's fused
`signal.coverage_fused.surface_grid_statistics` (per work item of 128 points, the DOPs into a
block-local buffer reduced at once). Same case as bench_coverage_global.py (walker-24 with the
lcns-south-pole payload and receiver, one day at 60 s = 1441 epochs, global 1-degree grid,
PDOP <= 6, named sites). Timed in one process, interleaved run by run (the shared machine's load
hits both alike), best of --repeat, wall and process CPU time (all threads), load average at
start and end; datasets checked bit-identical every run:

- `point_statistics` alone on one chunk (8,832 cells of the global grid x 1441 epochs);
- `run_coverage` end to end, global 1-degree day (and with --cap the 0.1-degree south cap);
- peak resident memory (ru_maxrss) of a fresh child process running the global
  `point_statistics` each way (--no-rss skips it).
"""

from __future__ import annotations

import argparse
import os
import resource
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "src"))
sys.path.insert(0, str(ROOT / "bench"))

from bench_coverage_global import same_dataset, scenario_with, two_step  # noqa: E402

from lunanav.geometry.grids import latlon_grid  # noqa: E402
from lunanav.studies import coverage as coverage_study  # noqa: E402

DOC = ROOT / "docs" / "performance_coverage.md"
START, END = "<!-- bench_coverage_fused:start -->", "<!-- bench_coverage_fused:end -->"
FUSED = coverage_study.surface_grid_statistics
TWO_STEP = two_step()


def timed(path, func, *args, **kwargs):
    """(wall s, CPU s, result) of func with the study's surface path set to `path`."""
    coverage_study.surface_grid_statistics = path
    try:
        t0, c0 = time.perf_counter(), time.process_time()
        out = func(*args, **kwargs)
        return time.perf_counter() - t0, time.process_time() - c0, out
    finally:
        coverage_study.surface_grid_statistics = FUSED


def same(a, b) -> bool:
    if hasattr(a, "data_vars"):
        return same_dataset(a, b)
    return list(a) == list(b) and all(
        a[k].dtype == b[k].dtype and np.array_equal(a[k], b[k], equal_nan=a[k].dtype.kind == "f")
        for k in a)


def interleaved(n, func, *args, **kwargs):
    """(before runs, after runs, bit-identical every run) of n alternating runs each."""
    old, new, ok = [], [], True
    for _ in range(max(1, n)):
        *r_old, a = timed(TWO_STEP, func, *args, **kwargs)
        *r_new, b = timed(FUSED, func, *args, **kwargs)
        old.append(r_old)
        new.append(r_new)
        ok &= same(a, b)
        print(f"  before {r_old[0]:.2f} s (CPU {r_old[1]:.2f}), fused {r_new[0]:.2f} s "
              f"(CPU {r_new[1]:.2f}), load {os.getloadavg()[0]:.1f}", flush=True)
    return old, new, ok


def fmt(runs):
    return (f"**{min(r[0] for r in runs):.2f} s** wall (runs "
            f"{', '.join(f'{r[0]:.2f}' for r in runs)}); CPU {min(r[1] for r in runs):.2f} s")


def rows_for(label, old, new, ok):
    r_w = min(r[0] for r in old) / min(r[0] for r in new)
    r_c = min(r[1] for r in old) / min(r[1] for r in new)
    return [(f"{label}, two steps (kernel -> (T, chunk) arrays -> statistics)", fmt(old)),
            ("the same, fused", fmt(new)),
            ("speed-up, two steps / fused (wall; CPU); bit-identical every run",
             f"**{r_w:.2f}x; {r_c:.2f}x**; {ok}")]


def child_rss(path_name: str) -> tuple[float, float]:
    """(peak RSS, peak RSS above the RSS before the call) (MB) of a fresh process running the
    global 1 deg point_statistics (after a warm-up call and the states)."""
    code = (f"import sys; sys.argv = ['x']; sys.path.insert(0, {str(ROOT / 'bench')!r}); "
            "import bench_coverage_fused as b; b.rss_child(" + repr(path_name) + ")")
    env = {**os.environ, "PYTHONPATH": str(ROOT / "src")}
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         env=env, check=True)
    peak, above = out.stdout.strip().splitlines()[-1].split()
    return float(peak), float(above)


def _status_kb(field: str) -> float:
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith(field + ":"):
            return float(line.split()[1])
    return float("nan")


def rss_child(path_name: str) -> None:
    loaded = scenario_with("walker-24")
    inputs = coverage_study.coverage_inputs(loaded)
    pts = latlon_grid(1.0).points()
    coverage_study.surface_grid_statistics = FUSED if path_name == "fused" else TWO_STEP
    coverage_study.point_statistics(inputs, pts.lat_rad[:300], pts.lon_rad[:300], 6.0)
    rss0 = _status_kb("VmRSS")
    Path("/proc/self/clear_refs").write_text("5")  # reset the peak (VmHWM) to the current RSS
    coverage_study.point_statistics(inputs, pts.lat_rad, pts.lon_rad, 6.0)
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
    print(peak, (_status_kb("VmHWM") - rss0) / 1024.0)


PAIR_START, PAIR_END = "<!-- bench_coverage_pair:start -->", "<!-- bench_coverage_pair:end -->"


def before_after(args, argv) -> str:
    """--before REV: REV's fused kernel against today's, interleaved; the table's text."""
    global TWO_STEP
    import kernel_before
    import numba

    load0 = os.getloadavg()[0]
    TWO_STEP = kernel_before.load(args.before)[1].surface_grid_statistics
    loaded = scenario_with("walker-24")
    inputs = coverage_study.coverage_inputs(loaded)
    for path in (TWO_STEP, FUSED):  # warm-up: numba cache load (or compile)
        timed(path, coverage_study.run_coverage, loaded, grid_deg=30.0, inputs=inputs)
    pts = latlon_grid(1.0).points()
    p0 = pts.lat_rad.size // 2 - 4416
    lat, lon = pts.lat_rad[p0:p0 + 8832], pts.lon_rad[p0:p0 + 8832]
    rows, n_default = [], numba.get_num_threads()
    for n in (1, n_default):
        numba.set_num_threads(n)
        rows += pair_rows(f"`point_statistics`, one chunk (8,832 cells x 1441 epochs), "
                          f"walker-24, NUMBA threads {n}",
                          *interleaved(args.repeat, coverage_study.point_statistics, inputs,
                                       lat, lon, 6.0), args.before)
    numba.set_num_threads(n_default)
    rows += pair_rows("**`run_coverage`, global 1 deg day** (64,800 cells x 1441 epochs x 24 "
                      "satellites, states included, no maps)",
                      *interleaved(args.repeat, coverage_study.run_coverage, loaded,
                                   grid_deg=1.0), args.before)
    if args.cap:
        rows += pair_rows("`run_coverage`, 0.1 deg south cap (lat <= -80, 360,000 cells) day",
                          *interleaved(1, coverage_study.run_coverage, loaded, grid_deg=0.1,
                                       lat_max=-80.0), args.before)
    from perfdoc import machine_header

    header = machine_header("bench_coverage_fused.py", argv or sys.argv[1:], load0)
    return "\n".join([header, "", "| step | time |", "|---|---|",
                      *[f"| {a} | {b} |" for a, b in rows]])


def pair_rows(label, old, new, ok, rev):
    r_w = min(r[0] for r in old) / min(r[0] for r in new)
    r_c = min(r[1] for r in old) / min(r[1] for r in new)
    return [(f"{label}, kernel of `{rev}`", fmt(old)), ("the same, this kernel", fmt(new)),
            ("speed-up, before / after (wall; CPU); bit-identical every run",
             f"**{r_w:.2f}x; {r_c:.2f}x**; {ok}")]


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--cap", action="store_true", help="also the 0.1 deg south cap")
    ap.add_argument("--no-rss", action="store_true")
    ap.add_argument("--write-doc", action="store_true", help=f"write {DOC.name}")
    ap.add_argument("--before", metavar="REV", help="baseline: the fused kernel of commit REV")
    args = ap.parse_args(argv)
    if args.before:
        text = before_after(args, argv)
        print(text)
        if args.write_doc:
            from perfdoc import write_section

            write_section(PAIR_START, PAIR_END, f"{PAIR_START}\n{text}\n{PAIR_END}", DOC)
        return
    load0 = os.getloadavg()[0]
    loaded = scenario_with("walker-24")
    inputs = coverage_study.coverage_inputs(loaded)
    for path in (TWO_STEP, FUSED):  # warm-up: numba cache load (or compile)
        timed(path, coverage_study.run_coverage, loaded, grid_deg=30.0, inputs=inputs)
    pts = latlon_grid(1.0).points()
    p0 = pts.lat_rad.size // 2 - 4416
    lat, lon = pts.lat_rad[p0:p0 + 8832], pts.lon_rad[p0:p0 + 8832]
    rows = rows_for("`point_statistics`, one chunk (8,832 cells x 1441 epochs), walker-24",
                    *interleaved(args.repeat, coverage_study.point_statistics, inputs, lat, lon,
                                 6.0))
    print(*rows, sep="\n", flush=True)
    rows += rows_for("**`run_coverage`, global 1 deg day** (64,800 cells x 1441 epochs x 24 "
                     "satellites, states included, no maps)",
                     *interleaved(args.repeat, coverage_study.run_coverage, loaded,
                                  grid_deg=1.0))
    print(*rows[-3:], sep="\n", flush=True)
    if args.cap:
        rows += rows_for("`run_coverage`, 0.1 deg south cap (lat <= -80, 360,000 cells) day",
                         *interleaved(1, coverage_study.run_coverage, loaded, grid_deg=0.1,
                                      lat_max=-80.0))
    if not args.no_rss:
        (p_old, a_old), (p_new, a_new) = child_rss("two_step"), child_rss("fused")
        rows.append(("peak RSS of `point_statistics` (global 1 deg, default chunks) above the "
                     "process's RSS before it, fresh process (two steps; fused)",
                     f"{a_old:.0f} MB; **{a_new:.0f} MB** (process peak {p_old:.0f}; "
                     f"{p_new:.0f} MB)"))
    from perfdoc import machine_header

    header = machine_header("bench_coverage_fused.py", argv or sys.argv[1:], load0)
    text = "\n".join([header, "", "| step | time |", "|---|---|",
                      *[f"| {a} | {b} |" for a, b in rows]])
    print(text)
    if args.write_doc:
        from perfdoc import write_section

        write_section(START, END, f"{START}\n{text}\n{END}", DOC)


if __name__ == "__main__":
    if sys.argv[1:2] == ["--rss-only"]:
        print(child_rss("two_step"), child_rss("fused"))
    else:
        main()
