"""Benchmark (issue 15 target 5): the fused coverage kernel + statistics against the two steps.

Run by hand (not under pytest):

    .venv/bin/python bench/bench_coverage_fused.py [--repeat 3] [--cap] [--no-rss] [--write-doc]
    .venv/bin/python bench/bench_coverage_fused.py --before REV [--repeat 3] [--cap] [--write-doc]

With --before REV the baseline is instead the fused kernel of commit REV (bench/kernel_before.py
loads that commit's coverage_kernel.py + coverage_fused.py next to today's; issue 15 target 5,
the pair test and DOP solve): one chunk with NUMBA threads 1 and the default, the global day
and with --cap the 0.1-degree cap, interleaved, CPU and wall time, bit-identity every run;
written to its own section (bench_coverage_pair; `--section NAME` another marker pair). It
also times the kernel alone (`surface_grid_dop`, NUMBA threads 1, the chunk in Z-order) per
point-epoch and per tracked pair (the culled pairs tested = the pairs tracked for walker-24);
`--kernel-only` runs only those rows.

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

With --stats instead (issue 15 target 5, the statistics' selection; writes its own section
with --write-doc): the per-point statistics kernel of main 89540ab
(`tests/coverage_statistics_reference.py`) against today's `coverage_statistics._stats_block`,
single thread, process CPU time, interleaved, best of --repeat:

- `_stats_block` alone on the kernel's own (T, 128) block buffers (the fused path's layout)
  for a 1,280-point slice of the global grid at the equator, all four DOP kinds' percentiles
  and PDOP's only, in ns per value (one DOP of one epoch of one point: 4 x 1441 x 1280);
- plain numpy statistics (`bench_coverage_global.numpy_statistics`: sort per point) on the
  same (T, 1280) arrays, the ratio to the compiled kernel;
- `run_coverage` global 1-degree day with the fused path of the previous statistics
  (`surface_grid_statistics_reference`) swapped in against today's, datasets compared.

    PYTHONPATH=src .venv/bin/python bench/bench_coverage_fused.py --stats --repeat 5 [--write-doc]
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
sys.path.insert(0, str(ROOT / "tests"))

import coverage_statistics_reference as stats_ref  # noqa: E402
import numba as nb  # noqa: E402
from bench_coverage_global import (  # noqa: E402
    numpy_statistics,
    same_dataset,
    scenario_with,
    two_step,
)

from lunanav.geometry.grids import latlon_grid  # noqa: E402
from lunanav.signal import coverage_statistics  # noqa: E402
from lunanav.signal.coverage_kernel import surface_grid_dop  # noqa: E402
from lunanav.studies import coverage as coverage_study  # noqa: E402

DOC = ROOT / "docs" / "performance_coverage.md"
START, END = "<!-- bench_coverage_fused:start -->", "<!-- bench_coverage_fused:end -->"
S_START = "<!-- bench_coverage_fused_stats:start -->"
S_END = "<!-- bench_coverage_fused_stats:end -->"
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


def walker_chunk():
    """(walker-24 scenario, its coverage inputs, lat, lon of the 8,832 cells of the 1-degree
    grid around the equator: the one-chunk case) after a warm-up of both paths (TWO_STEP,
    which --before REV replaces, and FUSED) on a 30-degree grid: numba cache load or compile."""
    loaded = scenario_with("walker-24")
    inputs = coverage_study.coverage_inputs(loaded)
    for path in (TWO_STEP, FUSED):
        timed(path, coverage_study.run_coverage, loaded, grid_deg=30.0, inputs=inputs)
    pts = latlon_grid(1.0).points()
    p0 = pts.lat_rad.size // 2 - 4416
    return loaded, inputs, pts.lat_rad[p0:p0 + 8832], pts.lon_rad[p0:p0 + 8832]


def interleaved(n, func, *args, before=None, **kwargs):
    """(before runs, after runs, bit-identical every run) of n alternating runs each, the
    study's surface path `before` (default TWO_STEP, which --before REV replaces), then the
    product's."""
    before = TWO_STEP if before is None else before
    old, new, ok = [], [], True
    for _ in range(max(1, n)):
        *r_old, a = timed(before, func, *args, **kwargs)
        *r_new, b = timed(FUSED, func, *args, **kwargs)
        old.append(r_old)
        new.append(r_new)
        ok &= same(a, b)
        print(f"  before {r_old[0]:.2f} s (CPU {r_old[1]:.2f}), now {r_new[0]:.2f} s "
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


def _block_driver(block):
    """A compiled loop calling `block` (a `_stats_block`) on every (T, 128) buffer of a list,
    in sub-blocks of 64 points, as coverage_fused._fused_block does."""

    @nb.njit
    def drive(buffers, limits, all_pct, res, below, max_run, min_n):
        for i in range(len(buffers)):
            g, p, h, v, n = buffers[i]
            for q0 in range(0, g.shape[1], 64):
                block(i * g.shape[1] + q0, min(64, g.shape[1] - q0), (g, p, h, v), n, 6.0,
                      limits, all_pct, res, below, max_run, min_n, q0)

    return drive


def _cpu(func, *args):
    c0 = time.process_time()
    func(*args)
    return time.process_time() - c0


def stats_rows(inputs, repeat):
    """Rows of the statistics-kernel table (single thread: compiled loops, no prange)."""
    pts = latlon_grid(1.0).points()
    p0 = pts.lat_rad.size // 2 - 640
    dop = surface_grid_dop(inputs.sat_pos_me, pts.lat_rad[p0:p0 + 1280],
                           pts.lon_rad[p0:p0 + 1280], inputs.elevation_mask_rad,
                           inputs.payload, inputs.receiver)
    keys = (*coverage_statistics.STAT_DOP_KEYS, "n_tracked")
    buffers = nb.typed.List([tuple(np.ascontiguousarray(dop[k][:, b:b + 128]) for k in keys)
                             for b in range(0, 1280, 128)])
    lim = np.asarray(coverage_statistics.DOP_LIMITS, dtype=np.float64)
    n_val = 4 * dop["pdop"].size
    drivers = {"before": _block_driver(stats_ref._stats_block),
               "now": _block_driver(coverage_statistics._stats_block)}
    best = {}
    for all_pct in (True, False):
        outs = {}
        for name, drive in drivers.items():  # compile, and the outputs compared below
            outs[name] = coverage_statistics.result_buffers(1280, lim.size)
            drive(buffers, lim, all_pct, *outs[name])
        same_out = all(np.array_equal(a, b, equal_nan=True)
                       for a, b in zip(outs["before"], outs["now"], strict=True))
        for _ in range(repeat):
            for name, drive in drivers.items():
                t = _cpu(drive, buffers, lim, all_pct, *outs[name])
                best[name, all_pct] = min(best.get((name, all_pct), np.inf), t)
        print(f"  all_pct={all_pct}: before {best['before', all_pct]:.4f} s, now "
              f"{best['now', all_pct]:.4f} s CPU, identical {same_out}", flush=True)
        best["same", all_pct] = same_out
    t_np = min(_cpu(numpy_statistics, dop, inputs.step_s, 6.0) for _ in range(2))
    rows = []
    for all_pct, label in ((True, "all four DOP kinds' p50/p95"), (False, "PDOP's p50/p95")):
        b, n = best["before", all_pct], best["now", all_pct]
        rows.append((f"`_stats_block`, 1,280 equator cells x 1441 epochs, {label}: before "
                     "(main 89540ab); now; ratio; outputs bit-identical",
                     f"{b * 1e3:.1f} ms ({b / n_val * 1e9:.2f} ns/value); **{n * 1e3:.1f} ms "
                     f"({n / n_val * 1e9:.2f} ns/value)**; **{b / n:.2f}x**; "
                     f"{best['same', all_pct]}"))
    n = best["now", True]
    rows.append(("plain numpy statistics (sort per point) on the same arrays; ratio to now",
                 f"{t_np:.2f} s ({t_np / n_val * 1e9:.1f} ns/value); **{t_np / n:.0f}x**"))
    return rows


def stats_main(args, load0):
    """--stats: the statistics kernel before/after and the global day with each."""
    loaded = scenario_with("walker-24")
    inputs = coverage_study.coverage_inputs(loaded)
    before = stats_ref.surface_grid_statistics_reference
    for path in (before, FUSED):  # warm-up: numba cache load (or compile)
        timed(path, coverage_study.run_coverage, loaded, grid_deg=30.0, inputs=inputs)
    rows = stats_rows(inputs, args.repeat)
    print(*rows, sep="\n", flush=True)
    old, new, ok = interleaved(args.repeat, coverage_study.run_coverage, loaded, grid_deg=1.0,
                               before=before)
    r_w = min(r[0] for r in old) / min(r[0] for r in new)
    r_c = min(r[1] for r in old) / min(r[1] for r in new)
    rows += [("**`run_coverage`, global 1 deg day** (64,800 cells x 1441 epochs x 24 "
              "satellites, states included, no maps), fused path with the statistics of main "
              "89540ab", fmt(old)),
             ("the same, today's statistics", fmt(new)),
             ("ratio before / now (wall; CPU); datasets bit-identical every run",
              f"**{r_w:.2f}x; {r_c:.2f}x**; {ok}")]
    from perfdoc import machine_header

    header = machine_header("bench_coverage_fused.py", sys.argv[1:], load0)
    text = "\n".join([header, "", "| step | time (process CPU unless marked wall) |",
                      "|---|---|", *[f"| {a} | {b} |" for a, b in rows]])
    print(text)
    if args.write_doc:
        from perfdoc import write_section

        write_section(S_START, S_END, f"{S_START}\n{text}\n{S_END}", DOC)



def before_after(args, argv) -> str:
    """--before REV: REV's fused kernel against today's, interleaved; the table's text."""
    global TWO_STEP
    import kernel_before
    import numba

    load0 = os.getloadavg()[0]
    TWO_STEP = kernel_before.load(args.before)[1].surface_grid_statistics
    loaded, inputs, lat, lon = walker_chunk()
    rows, n_default = kernel_rows(args, inputs, lat, lon), numba.get_num_threads()
    for n in (() if args.kernel_only else (1, n_default)):
        numba.set_num_threads(n)
        rows += pair_rows(f"`point_statistics`, one chunk (8,832 cells x 1441 epochs), "
                          f"walker-24, NUMBA threads {n}",
                          *interleaved(args.repeat, coverage_study.point_statistics, inputs,
                                       lat, lon, 6.0), args.before)
    numba.set_num_threads(n_default)
    if args.kernel_only:
        return _table(argv, load0, rows)
    rows += pair_rows("**`run_coverage`, global 1 deg day** (64,800 cells x 1441 epochs x 24 "
                      "satellites, states included, no maps)",
                      *interleaved(args.repeat, coverage_study.run_coverage, loaded,
                                   grid_deg=1.0), args.before)
    if args.cap:
        rows += pair_rows("`run_coverage`, 0.1 deg south cap (lat <= -80, 360,000 cells) day",
                          *interleaved(1, coverage_study.run_coverage, loaded, grid_deg=0.1,
                                       lat_max=-80.0), args.before)
    return _table(argv, load0, rows)


def _table(argv, load0, rows) -> str:
    """The --before table: machine header and rows."""
    from perfdoc import machine_header

    header = machine_header("bench_coverage_fused.py", argv or sys.argv[1:], load0)
    return "\n".join([header, "", "| step | time |", "|---|---|",
                      *[f"| {a} | {b} |" for a, b in rows]])


def kernel_rows(args, inputs, lat, lon):
    """Rows: `surface_grid_dop` of REV and of today on the chunk (Z-order), NUMBA threads 1,
    interleaved, best CPU time of args.repeat, in ns per point-epoch and per tracked pair."""
    import kernel_before
    import numba

    from lunanav.signal import coverage_kernel
    from lunanav.signal.coverage_cull import compact_order

    perm = compact_order(lat, lon)
    call = (inputs.sat_pos_me, lat[perm], lon[perm], inputs.elevation_mask_rad, inputs.payload,
            inputs.receiver)
    mods = (kernel_before.load(args.before)[0], coverage_kernel)
    n_default, cpu, outs = numba.get_num_threads(), ([], []), [None, None]
    numba.set_num_threads(1)
    try:
        for _ in range(max(1, args.repeat)):
            for k, mod in enumerate(mods):
                c0 = time.process_time()
                outs[k] = mod.surface_grid_dop(*call)
                cpu[k].append(time.process_time() - c0)
    finally:
        numba.set_num_threads(n_default)
    n_pe = lat.size * inputs.sat_pos_me.shape[0]
    n_pairs = float(outs[1]["n_tracked"].sum(dtype=np.int64))
    ok = same(outs[0], outs[1])
    text = [f"CPU **{min(c):.3f} s** (runs {', '.join(f'{x:.3f}' for x in c)}): "
            f"{min(c) / n_pe * 1e9:.1f} ns per point-epoch, {min(c) / n_pairs * 1e9:.2f} ns "
            f"per tracked pair" for c in cpu]
    label = (f"kernel alone (`surface_grid_dop`), the chunk in Z-order, NUMBA threads 1, "
             f"{n_pairs / n_pe:.2f} tracked pairs per point-epoch")
    return [(f"{label}, kernel of `{args.before}`", text[0]), ("the same, this kernel", text[1]),
            ("speed-up, before / after (CPU); bit-identical every run",
             f"**{min(cpu[0]) / min(cpu[1]):.2f}x**; {ok}")]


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
    ap.add_argument("--stats", action="store_true",
                    help="the statistics kernel before/after instead (see the docstring)")
    ap.add_argument("--before", metavar="REV", help="baseline: the fused kernel of commit REV")
    ap.add_argument("--kernel-only", action="store_true",
                    help="with --before: only the kernel-alone rows (serial, the chunk)")
    ap.add_argument("--section", default="bench_coverage_pair",
                    help="with --before: the doc's marker pair to write (<!-- NAME:start -->)")
    args = ap.parse_args(argv)
    if args.before:
        text = before_after(args, argv)
        print(text)
        if args.write_doc:
            from perfdoc import write_section

            start, end = f"<!-- {args.section}:start -->", f"<!-- {args.section}:end -->"
            write_section(start, end, f"{start}\n{text}\n{end}", DOC)
        return
    load0 = os.getloadavg()[0]
    if args.stats:
        return stats_main(args, load0)
    loaded, inputs, lat, lon = walker_chunk()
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
