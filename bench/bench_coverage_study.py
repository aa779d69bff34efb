"""Benchmark: `coverage_study.run_coverage` end to end, global 1-degree grid, one day at 60 s.

Run by hand (not under pytest):

    .venv/bin/python bench/bench_coverage_study.py [--repeat 2] [--presets] [--maps DIR]
                                                   [--write-doc]

Case: the `walker-24` preset (24/3/1 polar Walker, a = 3 R_moon) with the seed's LCNS payload
and receiver as in the bundled `lcns-south-pole` scenario (11.5 dBW EIRP, 30 deg nadir cone,
2.491 GHz; NF 1 dB, T_ant 150 K, 30 dBHz, 1 dB losses, zenith antenna, 5 deg mask), one day
at 60 s (1441 epochs) from 2026-06-11T15:00:00 UTC, the global 1-degree grid of cell centres
(64,800 points). `run_coverage` is timed as a user calls it: scenario -> states (Kepler,
MOON_ICRF) -> MOON_ME -> chunks of points through the fused kernel
`coverage_fused.surface_grid_statistics` (visibility, DOPs and the statistics: availability,
outage, PDOP/GDOP/HDOP/VDOP percentiles, numbers in view, in one compiled pass per block of
points) -> dataset, plus the four named sites. A warm-up run on a 30-degree grid loads the
numba cache first. The time inside the fused kernel is measured by wrapping it; CPU
time (process_time, all threads) is given beside the wall time, as the machine is shared; peak
resident memory (ru_maxrss) shows that no (T, P) DOP array is held (the fused kernel keeps
block-local buffers only).

With ``--presets`` every preset's global and south-cap availability is measured on the same
grid and time grid; ``--maps DIR`` writes the maps; ``--write-doc`` replaces this benchmark's
section of docs/performance.md (between its own markers).

``--cli`` instead times ``lunanav coverage SCEN -o OUT`` END TO END as a user runs it: the
same walker-24 day written as a scenario file by the bench, a warm numba cache (one untimed
run first), with maps and with ``--no-plots``, each in a fresh interpreter (the console
script's code, `lunanav.cli.main.main`). Two kinds of run, interleaved, best of ``--repeat``:

- plain: the wall time from spawn to exit, and the child's CPU time (user + system, all
  threads: RUSAGE_CHILDREN);
- probed (`probe`, run as the child's program): the same command with timers wrapped
  around each stage (interpreter start, imports, scenario load and checks, states,
  kernel + statistics, dataset, numba cache loads, coverage.nc, summary, each map, printing)
  and around `numba.core.caching.Cache.load_overload` (each dispatcher's cache load, ms each;
  the count matches NUMBA_DEBUG_CACHE=1's "data loaded" lines).

    .venv/bin/python bench/bench_coverage_study.py --cli [--repeat 3] [--write-doc]

writes its table into docs/performance_coverage.md (between its own markers).
"""

from __future__ import annotations

import argparse
import datetime as dt
import os
import platform
import resource
import sys
import time
import tomllib
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "src"))

from lunanav.orbits.constellation import PRESETS
from lunanav.scenario.load import load_scenario, validate_scenario_dict
from lunanav.studies import coverage as coverage_study

START, END = "<!-- bench_coverage_study:start -->", "<!-- bench_coverage_study:end -->"


def scenario_with(preset: str):
    """lcns-south-pole (payload, receiver, time grid) with another constellation preset."""
    text = load_scenario("lcns-south-pole").text.replace('preset = "lcns-5"',
                                                         f'preset = "{preset}"')
    return validate_scenario_dict(tomllib.loads(text), file=f"<lcns-south-pole:{preset}>",
                                  text=text)


class Timer:
    """Wraps a function in coverage_study and accumulates the time spent in it."""

    def __init__(self, name: str):
        self.name, self.total = name, 0.0
        self.func = getattr(coverage_study, name)
        setattr(coverage_study, name, self)

    def __call__(self, *args, **kwargs):
        t0 = time.perf_counter()
        try:
            return self.func(*args, **kwargs)
        finally:
            self.total += time.perf_counter() - t0


def maxrss_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=2, help="timed runs, best reported")
    ap.add_argument("--presets", action="store_true", help="availability of every preset")
    ap.add_argument("--maps", type=Path, default=None, help="write the maps here")
    ap.add_argument("--write-doc", action="store_true")
    ap.add_argument("--cli", action="store_true",
                    help="time `lunanav coverage` end to end (subprocesses) instead")
    ap.add_argument("--baseline-src", type=Path, default=None,
                    help="--cli: also time this src/ tree (say, a copy of main's), interleaved")
    args = ap.parse_args(argv)
    if args.cli:
        return cli_bench(args.repeat, args.write_doc, args.baseline_src)

    loaded = scenario_with("walker-24")
    t0 = time.perf_counter()
    coverage_study.run_coverage(loaded, 30.0, 6.0)  # warm-up: numba cache load
    t_warm = time.perf_counter() - t0
    rss_before = maxrss_mb()

    runs = []
    for _ in range(max(1, args.repeat)):
        kernel = Timer("surface_grid_statistics")
        t0, c0 = time.perf_counter(), time.process_time()
        inputs = coverage_study.coverage_inputs(loaded)
        t_states = time.perf_counter() - t0
        ds = coverage_study.run_coverage(loaded, 1.0, 6.0, inputs=inputs)
        total = time.perf_counter() - t0
        runs.append((total, t_states, kernel.total, time.process_time() - c0))
        coverage_study.surface_grid_statistics = kernel.func
    core_runs, core_cpu = [], []
    for _ in range(max(1, args.repeat)):
        t0, c0 = time.perf_counter(), time.process_time()
        coverage_study.run_coverage(loaded, 1.0, 6.0, dop_percentiles=False)
        core_runs.append(time.perf_counter() - t0)
        core_cpu.append(time.process_time() - c0)
    best = min(runs)
    rss_after = maxrss_mb()
    s = coverage_study.summary(ds)
    n_t, n_p = ds.attrs["n_epochs"], ds["availability"].size
    chunk = coverage_study.default_chunk_points(n_t, n_p)

    rows = [
        ("warm-up `run_coverage`, 30 deg grid (numba cache load)", f"{t_warm:.2f} s"),
        ((f"`run_coverage`, 1 deg global, total (best of {len(runs)}: "
          + ", ".join(f"{r[0]:.2f}" for r in runs) + " s)"),
         f"**{best[0]:.2f} s** (CPU {min(r[3] for r in runs):.1f} s)"),
        ("of which: scenario -> states, MOON_ICRF -> MOON_ME (`coverage_inputs`)",
         f"{best[1]:.2f} s"),
        (f"of which: `surface_grid_statistics` (fused visibility, DOPs and statistics), "
         f"{math_ceil(n_p, chunk)} chunks of <= {chunk} points", f"{best[2]:.2f} s"),
        ("rest (grid, dataset, sites)", f"{best[0] - best[1] - best[2]:.2f} s"),
        (("`run_coverage(..., dop_percentiles=False)` (no GDOP/HDOP/VDOP percentiles), total "
          f"(best of {len(core_runs)}: " + ", ".join(f"{t:.2f}" for t in core_runs) + " s)"),
         f"{min(core_runs):.2f} s (CPU {min(core_cpu):.1f} s)"),
        ("peak resident memory before / after the 1-degree runs",
         f"{rss_before:.0f} MB / {rss_after:.0f} MB"),
    ]
    machine = (f"{platform.processor() or platform.machine()}, {os.cpu_count()} cores "
               f"(load average {os.getloadavg()[0]:.1f} at the end of the timed runs)")
    header = (
        f"{dt.date.today().isoformat()}, {machine}, Python {platform.python_version()}, "
        f"numpy {np.__version__}, numba {__import__('numba').__version__}. Command: "
        f"`.venv/bin/python bench/bench_coverage_study.py --repeat {args.repeat}"
        f"{' --presets' if args.presets else ''} --write-doc`."
    )
    lines = [header, "", "| step | time |", "|---|---|"]
    lines += [f"| {a} | {b} |" for a, b in rows]
    lines += ["", (
        f"Result (walker-24, PDOP <= 6): area-weighted mean availability "
        f"{s['mean_availability']:.4f}, availability >= 0.9 on {s['area_share_good']:.1%} of "
        f"the area, minimum {s['min_availability']:.3f}, worst outage "
        f"{s['worst_outage_s'] / 60:.0f} min, median PDOP p95 {s['median_pdop_p95']:.2f}; "
        f"south cap (lat <= -80) {s['cap_mean_availability']:.4f}.")]

    ds10 = coverage_study.run_coverage(loaded, 1.0, 10.0, dop_percentiles=False, sites={})
    s10 = coverage_study.summary(ds10)
    lines += ["", (
        f"At PDOP <= 10, the GT seed's 'PDOP availability' (99.6 % for Pereira & Selva's "
        f"24-satellite design, with their receiver and mask): mean availability "
        f"{s10['mean_availability']:.4f}, >= 0.9 on {s10['area_share_good']:.1%} of the area; "
        f"epochs with a fix at all (>= 4 tracked): "
        f"{coverage_study.area_weighted(ds10, 'fix_share'):.4f}.")]

    if args.presets:
        lines += ["", ("Availability per preset, same receiver and time grid (global 1-degree "
                       "grid, one day at 60 s, PDOP <= 6; area-weighted; south cap: cells at or "
                       "south of -80 deg; Shackleton and Marius Hills: the sites themselves):"),
                  "", ("| preset | satellites | global mean | area >= 0.9 | south cap | "
                       "north cap (>= 80 N) | Shackleton | Marius Hills | mean in view | time |"),
                  "|---|---|---|---|---|---|---|---|---|---|"]
        for name in PRESETS:
            t0 = time.perf_counter()
            dsp = ds if name == "walker-24" else coverage_study.run_coverage(
                scenario_with(name), 1.0, 6.0)
            tp = time.perf_counter() - t0
            sp = coverage_study.summary(dsp)
            north = np.broadcast_to(dsp["lat"].values[:, None] >= 80.0, dsp["availability"].shape)
            a_n = coverage_study.area_weighted(dsp, "availability", north)
            lines.append(
                f"| {name} | {dsp.attrs['n_satellites']} | {sp['mean_availability']:.3f} | "
                f"{sp['area_share_good']:.1%} | {sp['cap_mean_availability']:.3f} | {a_n:.3f} | "
                f"{sp['sites']['shackleton']['availability']:.3f} | "
                f"{sp['sites']['marius-hills']['availability']:.3f} | "
                f"{coverage_study.area_weighted(dsp, 'mean_in_view'):.2f} | "
                f"{'(above)' if name == 'walker-24' else f'{tp:.1f} s'} |")
            if args.maps is not None:
                from lunanav.results.maps import plot_coverage_maps

                plot_coverage_maps(dsp, args.maps / name)
    elif args.maps is not None:
        from lunanav.results.maps import plot_coverage_maps

        plot_coverage_maps(ds, args.maps / "walker-24")

    text = "\n".join(lines)
    print(text)
    if args.write_doc:
        write_doc(text)


def math_ceil(a: int, b: int) -> int:
    return -(-a // b)


SECTION_INTRO = """\
## Coverage study end to end (`bench/bench_coverage_study.py`)

`coverage_study.run_coverage` as `lunanav coverage` calls it: the `walker-24` preset with the
`lcns-south-pole` payload and receiver (11.5 dBW, 30 deg nadir cone, 2.491 GHz; NF 1 dB,
T_ant 150 K, 30 dBHz, 5 deg mask), one day at 60 s (1441 epochs), global 1-degree grid of cell
centres (64,800 points), PDOP <= 6, plus the four named sites. Statistics are computed chunk
by chunk of points (default: the chunk's (T, P) kernel outputs within 256 MiB), so the
1.96 GB of DOP arrays a one-shot `surface_grid_dop` call would return are never held. Times
follow a warm-up run (numba cache load); best of `--repeat`, with the least CPU time (all
threads) beside it: the 2-core machine is shared with other sessions' jobs, which move
single runs' wall time by up to 2x (the load average is in the header).
"""


def write_doc(text: str) -> None:
    """Replace this benchmark's section of docs/performance.md (append it if absent)."""
    from perfdoc import write_section

    write_section(START, END, f"{START}\n{SECTION_INTRO}\n{text}\n{END}")


# ---------------------------------------------------------------------------------------------
# `lunanav coverage` end to end (--cli)

CLI_START, CLI_END = "<!-- bench_coverage_cli:start -->", "<!-- bench_coverage_cli:end -->"
PERFORMANCE_COVERAGE_MD = ROOT / "docs" / "performance_coverage.md"
T_SPAWN_ENV = "LUNANAV_BENCH_T_SPAWN"


class StageTimer:
    """Wraps `module.name` (if it exists) and adds each call's wall time to `totals[label]`;
    a call nested in another timed stage is subtracted from the outer one (self time)."""

    local = __import__("threading").local()

    def __init__(self, module, name: str, label: str, totals: dict):
        self.module, self.name, self.label, self.totals = module, name, label, totals
        self.func = getattr(module, name, None)
        if self.func is not None:
            setattr(module, name, self)

    def __call__(self, *args, **kwargs):
        stack = StageTimer.local.__dict__.setdefault("stack", [])  # per thread
        t0, c0 = time.perf_counter(), time.thread_time()
        stack.append((0.0, 0.0))
        try:
            return self.func(*args, **kwargs)
        finally:
            dt_s, dc_s = time.perf_counter() - t0, time.thread_time() - c0
            inner_t, inner_c = stack.pop()
            wall, cpu = self.totals.get(self.label, (0.0, 0.0))
            self.totals[self.label] = (wall + dt_s - inner_t, cpu + dc_s - inner_c)
            if stack:
                stack[-1] = (stack[-1][0] + dt_s, stack[-1][1] + dc_s)


def probe(cli_args: list[str]) -> None:
    """The child of a probed run: `lunanav CLI_ARGS` with stage timers; JSON on stderr."""
    import json

    t_enter = time.time()
    totals: dict[str, float] = {}
    loads: list[tuple[str, float]] = []
    t0, c0 = time.perf_counter(), time.thread_time()
    import lunanav.cli.main as cli_main  # noqa: F401 (timed: the CLI's own imports)
    totals["imports: lunanav.cli.main"] = (time.perf_counter() - t0, time.thread_time() - c0)
    t0, c0 = time.perf_counter(), time.thread_time()
    import lunanav.api  # noqa: F401 (timed: what the command imports on first use)
    totals["imports: lunanav.api (numpy, numba, xarray, ...)"] = (time.perf_counter() - t0,
                                                                  time.thread_time() - c0)
    from numba.core import caching

    from lunanav import api
    from lunanav.results import maps  # (the worker's are not wrapped: it draws unprobed)
    from lunanav.studies import coverage, coverage_products

    orig_load = caching.Cache.load_overload

    def timed_load(self, *a, **k):
        t = time.perf_counter()
        try:
            return orig_load(self, *a, **k)
        finally:
            loads.append((self._name, time.perf_counter() - t))

    caching.Cache.load_overload = timed_load
    stages = [
        (api, "_loaded", "scenario: load and check"),
        (api, "check_scenario", "scenario: preflight"),
        (coverage_products, "start_map_worker", "maps: start the drawing process"),
        (coverage, "coverage_inputs", "states (propagation, MOON_ME)"),
        (coverage, "point_statistics", "kernel + statistics (grid and sites; incl. numba load)"),
        (coverage, "grid_dataset", "dataset (xarray; its first Dataset imports dask.array)"),
        (api, "write_coverage_outputs", "outputs: waiting for the maps / coverage.nc"),
        (coverage_products, "write_netcdf", "coverage.nc (NetCDF write, in its own thread)"),
        (coverage_products, "coverage_figures", "summary figures + JSON"),
        (coverage_products, "write_text_atomic", "summary figures + JSON"),
        (maps, "plot_global_map", "maps drawn in this process: global (all)"),
        (maps, "plot_south_polar_map", "maps drawn in this process: south polar (all)"),
    ]
    for mod, name, label in stages:
        StageTimer(mod, name, label, totals)
    worker_cpu: list[float] = []
    try:
        from lunanav.results import figure_pool
    except ImportError:  # a tree before the drawing worker
        figure_pool = None
    if figure_pool is not None:
        close = figure_pool.FigureWorker.close

        def close_and_count(self, cancel=False):
            ru = self.submit(resource.getrusage, resource.RUSAGE_SELF).result()
            worker_cpu.append(ru.ru_utime + ru.ru_stime)
            return close(self, cancel)

        figure_pool.FigureWorker.close = close_and_count
    from lunanav.cli.main import main

    t_main, c_main = time.perf_counter(), time.thread_time()
    try:
        main(cli_args)
    except SystemExit as e:
        if e.code:
            raise
    t_end, c_end = time.perf_counter(), time.thread_time()
    ru = resource.getrusage(resource.RUSAGE_SELF)
    t_spawn = float(os.environ.get("LUNANAV_BENCH_T_SPAWN", t_enter))
    out = {"interpreter start": t_enter - t_spawn, "stages": totals,
           "command total (in process)": (t_end - t_main, c_end - c_main), "loads": loads,
           "cpu_s": ru.ru_utime + ru.ru_stime, "worker_cpu_s": sum(worker_cpu)}
    print("PROBE=" + json.dumps(out), file=sys.stderr)


def _probe_source() -> str:
    """`probe` as a program of its own: a child that imports nothing before the timers."""
    import inspect

    return ("import os, resource, sys, time\n" + inspect.getsource(StageTimer) + "\n"
            + inspect.getsource(probe) + "\nprobe(sys.argv[1:])\n")


def _write_cli_scenario(folder: Path) -> Path:
    text = load_scenario("lcns-south-pole").text.replace('preset = "lcns-5"',
                                                         'preset = "walker-24"')
    path = folder / "walker24_day.toml"
    path.write_text(text, encoding="utf-8")
    return path


def _run_cli(args: list[str], probe_run: bool, src: Path = ROOT / "src") -> dict:
    """One `lunanav ARGS` in a fresh interpreter: wall s, CPU s (RUSAGE_CHILDREN delta), and
    with `probe_run` the child's stage breakdown."""
    import json
    import subprocess

    env = {**os.environ, "PYTHONPATH": str(src), "MPLBACKEND": "Agg",
           "COLUMNS": "120", T_SPAWN_ENV: repr(time.time())}
    cmd = ([sys.executable, "-c", _probe_source(), *args] if probe_run
           else [sys.executable, "-c", "from lunanav.cli.main import main; main()", *args])
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    env[T_SPAWN_ENV] = repr(time.time())
    res = subprocess.run(cmd, env=env, capture_output=True, text=True, check=False)
    wall = time.perf_counter() - t0
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    if res.returncode:
        raise RuntimeError(f"{' '.join(cmd)} failed:\n{res.stderr[-3000:]}")
    out = {"wall_s": wall, "cpu_s": (after.ru_utime - before.ru_utime)
           + (after.ru_stime - before.ru_stime)}
    for line in res.stderr.splitlines():
        if line.startswith("PROBE="):
            out.update(json.loads(line[6:]))
    return out


def _cli_rows(best: dict, probed: dict, label: str) -> list[str]:
    st = probed["stages"]
    loads = probed["loads"]
    main_thread = {k: v for k, v in st.items() if "own thread" not in k}
    rest = [probed["command total (in process)"][i] - sum(
        v[i] for k, v in main_thread.items() if not k.startswith("imports")) for i in (0, 1)]
    rows = [f"| **{label}: `lunanav coverage` wall, spawn to exit (best of {best['n']})** | "
            f"**{best['wall_s']:.2f} s** | CPU {best['cpu_s']:.2f} s (command's process) |",
            f"| probed run: interpreter start (spawn to first line of the child) | "
            f"{probed['interpreter start']:.2f} s | |"]
    rows += [f"| probed run: {k} | {w:.3f} s | {c:.3f} s |" for k, (w, c) in st.items()]
    rows.append(f"| probed run: numba cache loads inside the stages above: {len(loads)} "
                f"dispatcher(s): " + ", ".join(n.split()[1] if n.startswith("<function")
                                               else n for n, _ in loads)
                + f" | {sum(t for _, t in loads):.3f} s | |")
    rows.append(f"| probed run: rest of the command (options, output folder, manifest, "
                f"printing) | {rest[0]:.3f} s | {rest[1]:.3f} s |")
    rows.append(f"| probed run: CPU time, all threads: the command's process, its drawing "
                f"worker | | {probed['cpu_s']:.2f} s, {probed.get('worker_cpu_s', 0.0):.2f} s |")
    return rows


def cli_bench(repeat: int, write: bool, baseline: Path | None = None) -> None:
    """`lunanav coverage` end to end, with maps and --no-plots, interleaved (see module doc);
    with `baseline` (another tree's src/) the same runs of that tree interleaved."""
    import tempfile

    load0 = os.getloadavg()[0]
    trees = {"this tree": ROOT / "src"}
    if baseline is not None:
        trees = {"baseline": baseline.resolve(), **trees}
    cases = {"with maps": [], "--no-plots": ["--no-plots"]}
    runs: dict = {(t, c): [] for t in trees for c in cases}
    probes: dict = {(t, c): [] for t in trees for c in cases}
    with tempfile.TemporaryDirectory(prefix="bench_cov_cli_") as tmp:
        scen = _write_cli_scenario(Path(tmp))
        base = ["coverage", str(scen), "-o", str(Path(tmp) / "out"), "--no-progress"]
        for src in trees.values():
            _run_cli(base, False, src)  # warm-up: fills the numba cache if it is cold
        for _ in range(max(1, repeat)):
            for (tree, name), extra in ((k, cases[k[1]]) for k in runs):
                runs[tree, name].append(_run_cli(base + extra, False, trees[tree]))
                probes[tree, name].append(_run_cli(base + extra, True, trees[tree]))
        map_rows = _map_rows(Path(tmp) / "out" / "coverage.nc")
    lines = [_cli_header(repeat, load0, baseline), "",
             "| step | wall | CPU of the thread that ran it |", "|---|---|---|"]
    for tree, name in runs:
        label = f"{tree}, {name}" if baseline is not None else name
        best = min(runs[tree, name], key=lambda r: r["wall_s"])
        best = {**best, "n": len(runs[tree, name]),
                "cpu_s": min(r["cpu_s"] for r in runs[tree, name])}
        lines += _cli_rows(best, min(probes[tree, name], key=lambda r: r["wall_s"]), label)
        lines.append(f"| {label}: all plain runs, wall (CPU of the command's process) | "
                     + ", ".join(f"{r['wall_s']:.2f} ({r['cpu_s']:.2f})"
                                 for r in runs[tree, name]) + " s | |")
    lines += ["", "Each map alone, drawn in the bench process from the last run's coverage.nc "
              "(CPU time, best of 3; matplotlib already imported):", ""] + map_rows
    text = "\n".join(lines)
    print(text)
    if write:
        from perfdoc import write_section

        write_section(CLI_START, CLI_END, f"{CLI_START}\n{CLI_INTRO}\n{text}\n{CLI_END}",
                      PERFORMANCE_COVERAGE_MD)


def _map_rows(nc: Path) -> list[str]:
    from lunanav.results import maps
    from lunanav.results.datasets import read_netcdf

    ds = read_netcdf(nc)
    out = nc.parent / "maps_alone"
    rows = ["| map | CPU s |", "|---|---|"]
    maps.plot_global_map(ds, "availability", out / "warm.png")  # imports matplotlib
    for var in ("availability", "pdop_p95"):
        for kind, func in (("global", maps.plot_global_map),
                           ("south_polar", maps.plot_south_polar_map)):
            best = float("inf")
            for _ in range(3):
                c0 = time.process_time()
                func(ds, var, out / f"{var}_{kind}.png")
                best = min(best, time.process_time() - c0)
            rows.append(f"| {var}_{kind}.png | {best:.3f} |")
    return rows


def _cli_header(repeat: int, load0: float, baseline: Path | None) -> str:
    from perfdoc import machine_header

    extra = [] if baseline is None else ["--baseline-src", str(baseline)]
    return machine_header("bench_coverage_study.py", ["--cli", "--repeat", str(repeat), *extra,
                                                      "--write-doc"], load0)


CLI_INTRO = """\
## `lunanav coverage` end to end (`bench/bench_coverage_study.py --cli`)

The global 1-degree day of walker-24 (lcns-south-pole's payload and receiver, 1441 epochs,
64,800 cells, the named sites) as a user runs it: `lunanav coverage walker24_day.toml -o OUT
--no-progress`, a fresh interpreter per run, warm numba cache. Plain runs give the wall time
(spawn to exit) and CPU time (user + system of all threads); probed runs of the same command
give the breakdown (self times: a stage's nested stages are not counted twice; the stage
timers and the import split add a few ms). Wall times on the shared 2-core machine move with
the other sessions' load (load average in the header): compare CPU times. `--baseline-src
DIR/src` times another tree interleaved (a copy of main: `git archive main src | tar -x -C
DIR`; its first run fills that tree's numba cache).
"""


if __name__ == "__main__":
    main()
