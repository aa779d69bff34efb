"""Benchmark: today's 1 Hz chain (`lunanav run`) for N surface users, and per-user vs summary plots.

Run by hand (not under pytest), from the repository root:

    PYTHONPATH=src .venv/bin/python bench/bench_scale.py chain --users 10,30,100 [--plots both]
    PYTHONPATH=src .venv/bin/python bench/bench_scale.py plots --users 10,30,100

Case (issue 15, target 1-3 baseline): the bundled `lcns-south-pole` scenario (LCNS 5-satellite
ELFO, Grenier et al. 2022 Table 1; 24 h from 2026-06-11 15:00 UTC at 60 s) with N surface users
spread over the south polar cap (latitude -80 to -89.5 deg, `polar_users`), and the `[filter]`
and `[sise]` sections of the bundled `lcns-llo` scenario (kinematic EKF at 1 Hz, seed Tables
3/4), so every user runs 86,401 filter epochs.

`chain`: one `lunanav run SCENARIO -o DIR --no-progress --plots=auto|--no-plots` subprocess per case
(N, plots on/off), wall time from start to exit, peak resident memory by psutil (sum over the
process and its children, sampled every 0.05 s) and, as a cross-check, the kernel's
`ru_maxrss` of the child from `os.wait4`. A case is killed after `--timeout` s (default 600).
Cases whose estimated peak (0.107 GB per user-day, the issue's 100-user figure) exceeds
`--max-gb` (default 12) are skipped.

`plots`: builds the results and precision datasets of `lunanav run` for N users once (the same
`run_scenario` call, in this process), then times, on that same dataset, today's per-user
figures (`plots.plot_all` + `plots.plot_precision_all`, serial) against the summary figures of
`lunanav.results.summary_plots` drawn serially and in parallel (`draw_figures`).

Memory does not depend on machine load; wall time does (the bench machine is shared, see
docs/performance_scale.md).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
import tomllib
from pathlib import Path

import numpy as np
import psutil

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "src"))

try:  # the scenario package after its split (scenario.load); before it, scenario.schema
    from lunanav.scenario.load import bundled_scenarios, load_scenario  # noqa: E402
except ImportError:
    from lunanav.scenario.schema import bundled_scenarios, load_scenario  # noqa: E402


def polar_users(n: int, lat_min_deg: float = -89.5, lat_max_deg: float = -80.0):
    """`n` (lat, lon) points spread evenly in area over the south polar cap between the two
    latitudes (Fibonacci / golden-angle lattice: equal-area bands in sin(lat), longitude
    advanced by the golden angle 137.5 deg)."""
    k = np.arange(n) + 0.5
    s = np.sin(np.radians(lat_min_deg)) + (np.sin(np.radians(lat_max_deg))
                                           - np.sin(np.radians(lat_min_deg))) * k / n
    lat = np.degrees(np.arcsin(s))
    lon = (np.degrees(np.pi * (3.0 - np.sqrt(5.0))) * np.arange(n) + 180.0) % 360.0 - 180.0
    return lat, lon


def scenario_text(n: int, series: str | None = None) -> str:
    """lcns-south-pole with `n` polar surface users and lcns-llo's [filter] and [sise]."""
    sp = bundled_scenarios()["lcns-south-pole"].read_text(encoding="utf-8")
    llo = bundled_scenarios()["lcns-llo"].read_text(encoding="utf-8")
    head = sp.split("[[users]]")[0].replace('name = "lcns-south-pole"',
                                            f'name = "bench-scale-{n}"')
    head = "\n".join(f'description = "{n} surface users on the south polar cap, 1 Hz EKF"'
                      if line.startswith("description") else line for line in head.split("\n"))
    lat, lon = polar_users(n)
    users = "".join(
        f'[[users]]\nname = "site-{i:04d}"\nkind = "surface"\nlat_deg = {la:.6f}\n'
        f"lon_deg = {lo:.6f}\nheight_m = 0.0\n\n" for i, (la, lo) in enumerate(zip(lat, lon)))
    tail = "[filter]" + llo.split("[filter]", 1)[1]
    text = head + users + tail
    if series:  # [output] precision_series (lunanav.scenario.stream)
        text += f'\n[output]\nprecision_series = "{series}"\n'
    tomllib.loads(text)  # well-formed
    return text


def _tree_rss(proc: psutil.Process) -> int:
    try:
        procs = [proc, *proc.children(recursive=True)]
    except psutil.Error:
        return 0
    total = 0
    for p in procs:
        try:
            total += p.memory_info().rss
        except psutil.Error:
            pass
    return total


def run_case(n: int, plots: bool, timeout_s: float, work: Path, threads: int | None = None,
             series: str | None = None) -> dict:
    scen = work / f"scale-{n}.toml"
    scen.write_text(scenario_text(n, series), encoding="utf-8")
    out = work / f"out-{n}-{'plots' if plots else 'noplots'}"
    cmd = [sys.executable, "-c", "from lunanav.cli.main import main; main()", "run", str(scen),
           "-o", str(out), "--no-progress", "--plots=auto" if plots else "--no-plots",
           "--max-memory-gb", "64"]
    env = dict(os.environ, PYTHONPATH=str(ROOT / "src"), MPLBACKEND="Agg")
    if threads:  # the EKF's prange and the geometry threads (lunanav.scenario.stream)
        env["NUMBA_NUM_THREADS"] = str(threads)
    t0 = time.perf_counter()
    p = subprocess.Popen(cmd, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    ps = psutil.Process(p.pid)
    peak, status, ru = 0, None, None
    while status is None:
        peak = max(peak, _tree_rss(ps))
        pid, st, ru = os.wait4(p.pid, os.WNOHANG)
        if pid:
            status = os.waitstatus_to_exitcode(st)
            p.returncode = status
            break
        if time.perf_counter() - t0 > timeout_s:
            p.kill()
            _, st, ru = os.wait4(p.pid, 0)
            status = "timeout"
            p.returncode = -9
            break
        time.sleep(0.05)
    wall = time.perf_counter() - t0
    err = p.stderr.read().decode(errors="replace")[-400:] if p.stderr else ""
    pngs = len(list(out.glob("*.png"))) if out.exists() else 0
    return {"users": n, "plots": plots, "threads": threads,
            "series": series or "full", "estimate_gb": round(estimate_gb(n, series), 2),
            "status": status, "wall_s": round(wall, 1),
            "peak_rss_gb": round(peak / 1e9, 2),
            "ru_maxrss_gb": round(ru.ru_maxrss * 1024 / 1e9, 2) if ru else None,
            # the child's CPU time (user + system, all its threads) and the load at its end:
            # on the shared machine the wall time depends on the load, this much less
            "cpu_s": round(ru.ru_utime + ru.ru_stime, 1) if ru else None,
            "load_average_end": round(os.getloadavg()[0], 1),
            "pngs": pngs, "stderr_tail": err if status != 0 else ""}


def estimate_gb(n: int, series: str | None = None) -> float:
    """The resource preflight's peak estimate of the case (lunanav.scenario.preflight)."""
    from lunanav.scenario.preflight import scenario_items, total_bytes
    from lunanav.scenario.schema import Scenario

    m = Scenario.model_validate(tomllib.loads(scenario_text(n, series)))
    return total_bytes(scenario_items(m)) / 1e9


def bench_chain(users: list[int], plot_modes: list[bool], timeout_s: float, max_gb: float,
                log: Path, threads: list[int | None] = (None,),
                series: str | None = None) -> list[dict]:
    """One `lunanav run` per case; not started where the preflight estimate passes max_gb.
    With several thread counts, the cases of one user count run back to back."""
    rows = []
    with tempfile.TemporaryDirectory(prefix="bench_scale_") as tmp:
        for n, plots, th in ((n, p, t) for n in users for p in plot_modes for t in threads):
            est = estimate_gb(n, series)
            if est > max_gb:
                row = {"users": n, "plots": plots, "threads": th,
                       "status": f"skipped (preflight estimate {est:.1f} > {max_gb} GB)"}
            else:
                row = run_case(n, plots, timeout_s, Path(tmp), th, series)
                for d in Path(tmp).glob("out-*"):  # free the disk between cases
                    subprocess.run(["rm", "-rf", str(d)], check=False)
            print(json.dumps(row), flush=True)
            with log.open("a", encoding="utf-8") as f:
                f.write(json.dumps(row) + "\n")
            rows.append(row)
    return rows


def _timed(row: dict, label: str, draw) -> None:
    t0 = time.perf_counter()
    files = draw()
    row[f"{label}_s"], row[f"{label}_files"] = round(time.perf_counter() - t0, 2), len(files)


def bench_plots(users: list[int], log: Path, workers: int | None,
                per_user_max: int, keep: Path | None = None) -> list[dict]:
    """Per-user figures (serial, as `lunanav run` today, and in parallel) against the summary
    figures (serial and parallel), all on the same datasets."""
    from lunanav.results import plot_jobs
    from lunanav.results import plots as per_user
    from lunanav.scenario.run import run_scenario

    rows = []
    with tempfile.TemporaryDirectory(prefix="bench_plots_") as tmp:
        for n in users:
            scen = Path(tmp) / f"scale-{n}.toml"
            scen.write_text(scenario_text(n), encoding="utf-8")
            t0 = time.perf_counter()
            res = run_scenario(load_scenario(scen))
            run_s = time.perf_counter() - t0
            ds, prec = res.results, res.precision
            row: dict = {"users": n, "run_scenario_s": round(run_s, 1)}
            out = {k: Path(tmp) / f"{k}-{n}" for k in ("pu", "pup", "ss", "sp")}
            if n <= per_user_max:
                _timed(row, "per_user_serial", lambda: per_user.plot_all(ds, out["pu"])
                       + per_user.plot_precision_all(prec, out["pu"]))
                _timed(row, "per_user_parallel", lambda: plot_jobs.draw_figures(
                    plot_jobs.per_user_jobs(ds, prec, out["pup"]), max_workers=workers,
                    min_parallel_jobs=2))
            _timed(row, "summary_serial", lambda: plot_jobs.draw_figures(
                plot_jobs.summary_jobs(ds, prec, out["ss"]), max_workers=1))
            _timed(row, "summary_parallel", lambda: plot_jobs.draw_figures(
                plot_jobs.summary_jobs(ds, prec, out["sp"]), max_workers=workers,
                min_parallel_jobs=2))
            if keep is not None:  # the summary figures, to look at
                (keep / str(n)).mkdir(parents=True, exist_ok=True)
                for png in out["sp"].glob("*.png"):
                    (keep / str(n) / png.name).write_bytes(png.read_bytes())
            print(json.dumps(row), flush=True)
            with log.open("a", encoding="utf-8") as f:
                f.write(json.dumps(row) + "\n")
            rows.append(row)
    return rows


def threaded_geometry(sat_pos, sat_vel, tracks, masks, payload, receiver) -> dict:
    """Visibility and C/N0 of one chunk (T, U, S) alone, on `stream.stream_threads()` threads
    over blocks of users (the stream itself runs the whole per-user chain per block,
    `stream._block_chain`): the geometry stage of `threads`."""
    from concurrent.futures import ThreadPoolExecutor

    from lunanav.scenario import stream

    def part(idx):
        return stream._signal(sat_pos, sat_vel, [tracks[i] for i in idx], masks[idx], payload,
                              receiver)

    blocks = [b for b in np.array_split(np.arange(len(tracks)), stream.stream_threads())
              if b.size]
    if len(blocks) == 1:
        return part(blocks[0])
    with ThreadPoolExecutor(len(blocks)) as pool:
        parts = list(pool.map(part, blocks))
    return {k: np.concatenate([p[k] for p in parts], axis=1) for k in parts[0]}


def bench_threads(n: int, epochs: int, repeats: int, log: Path) -> dict:
    """The streamed chain's stages in one process, 1 vs 2 threads interleaved
    (numba.set_num_threads; the geometry's thread blocks follow it): one chunk of `epochs`
    filter epochs for `n` users, best of `repeats`, wall and process CPU time."""
    import numba

    from lunanav.core.epochs import Epoch
    from lunanav.estimation.precision import covariance_analysis
    from lunanav.scenario import stream
    from lunanav.scenario.build import (
        build_payload,
        build_receiver,
        build_user_tracks,
        filter_config,
        sise_model,
        tracking_loops,
    )

    with tempfile.TemporaryDirectory(prefix="bench_threads_") as tmp:
        scen = Path(tmp) / "t.toml"
        scen.write_text(scenario_text(n), encoding="utf-8")
        loaded = load_scenario(scen)
    epoch0 = Epoch.from_string(loaded.model.scenario.start)
    ep = Epoch.grid(epoch0, epochs - 1, 1.0)
    names, sp, sv = stream._satellites(loaded, ep, epoch0)
    tracks, masks = build_user_tracks(loaded, ep, epoch0)
    payload, receiver = build_payload(loaded), build_receiver(loaded)
    a = threaded_geometry(sp, sv, tracks, masks, payload, receiver)
    trk = stream.tracked_mask_carry(a["cn0_dbhz"], a["visible"], 30.0, 30.0,
                                    np.zeros((n, len(names)), bool))
    up, uv, ax = (np.stack([getattr(u, k) for u in tracks], axis=1)
                  for k in ("pos_m", "vel_mps", "axes"))
    t_s = ep.elapsed_s(epoch0)
    from concurrent.futures import ThreadPoolExecutor

    from lunanav.estimation.ekf import FilterState

    pool = ThreadPoolExecutor(2)  # the stream's pool; with 1 thread the chain runs inline
    ctx = (payload, receiver, filter_config(loaded), sise_model(loaded), tracking_loops(loaded))
    job = stream._ChunkJob(sp, sv, t_s, None, tracks, masks, np.zeros((n, len(names)), bool),
                           FilterState.fresh(n, len(names), False))
    stages = {
        # the stream's chunk: geometry, tracking and EKF per block of users, one hand-off
        "block_chain": lambda: stream._chunk_chain(job, ctx, pool),
        "user_tracks": lambda: build_user_tracks(loaded, ep, epoch0),
        "geometry": lambda: threaded_geometry(sp, sv, tracks, masks, payload, receiver),
        "ekf": lambda: covariance_analysis(t_s, sp, sv, up, uv, ax, trk, a["cn0_dbhz"],
                                           filter_config(loaded), sise_model(loaded),
                                           tracking_loops(loaded)),
    }
    row: dict = {"users": n, "epochs": epochs, "repeats": repeats,
                 "load_average": round(os.getloadavg()[0], 1)}
    for fn in stages.values():  # warm-up: numba cache load, first-touch allocations
        fn()
    for _ in range(repeats):
        for th in (1, 2):
            numba.set_num_threads(th)
            for name, fn in stages.items():
                w0, c0 = time.perf_counter(), time.process_time()
                fn()
                w, c = time.perf_counter() - w0, time.process_time() - c0
                key = f"{name}_{th}t"
                row[key + "_wall_s"] = round(min(row.get(key + "_wall_s", 1e9), w), 3)
                row[key + "_cpu_s"] = round(min(row.get(key + "_cpu_s", 1e9), c), 3)
    for name in stages:
        row[f"{name}_speedup"] = round(row[f"{name}_1t_wall_s"] / row[f"{name}_2t_wall_s"], 2)
    print(json.dumps(row), flush=True)
    with log.open("a", encoding="utf-8") as f:
        f.write(json.dumps(row) + "\n")
    return row


SPLIT_PARTS = {  # label: (module path, attribute) timed by thread CPU time
    "satellites (propagation on the filter grid)": ("lunanav.scenario.stream", "_satellites"),
    "user tracks (per chunk; overlapped with the blocks on 2 threads)":
        ("lunanav.scenario.stream", "build_user_tracks"),
    "user blocks: geometry, tracking, EKF (parallel over users)":
        ("lunanav.scenario.stream", "_block_chain"),
    "writer jobs: band copies, deflate (writer thread)":
        ("lunanav.results.series_file", "SeriesWriter.write"),
    "writer jobs: precision rows as datasets (writer thread; + the results grid's once)":
        ("lunanav.scenario.run", "precision_dataset"),
    "finish: last bands' deflate, close (serial)": ("lunanav.results.series_file",
                                                    "SeriesWriter.finish"),
    "outputs: results.nc, summaries read back, tables (serial)":
        ("lunanav.api", "write_run_outputs"),
}


def bench_split(n: int, hours: float, log: Path) -> dict:
    """Where the CPU time of one `lunanav.run` goes (the streamed chain, full series, output
    folder, no plots), on ONE thread (numba.set_num_threads(1): every part runs on the thread
    that calls it, so its thread CPU time is its cost), and the Amdahl estimate for 2 cores:
    T2 = serial + parallel / 2, the parallel part being what runs beside other work on 2
    threads (the user blocks, the writer thread's jobs, the next chunk's user tracks)."""
    import importlib

    import numba

    from lunanav import api

    numba.set_num_threads(1)
    acc: dict[str, float] = {}

    def timed(label, fn):
        def wrapper(*args, **kwargs):
            c0 = time.thread_time()
            try:
                return fn(*args, **kwargs)
            finally:
                acc[label] = acc.get(label, 0.0) + time.thread_time() - c0
        return wrapper

    for label, (mod, attr) in SPLIT_PARTS.items():
        owner = importlib.import_module(mod)
        *outer, name = attr.split(".")
        for part in outer:
            owner = getattr(owner, part)
        setattr(owner, name, timed(label, getattr(owner, name)))
    with tempfile.TemporaryDirectory(prefix="bench_split_") as tmp:
        text = scenario_text(n).replace("duration_s = 86400",
                                        f"duration_s = {round(hours * 3600)}")
        scen = Path(tmp) / "s.toml"
        scen.write_text(text, encoding="utf-8")
        c0, w0 = time.process_time(), time.perf_counter()
        api.run(scen, Path(tmp) / "out", plots="none", progress=False)
        total, wall = time.process_time() - c0, time.perf_counter() - w0
    start = subprocess.run(  # the fixed cost of a `lunanav run` process before its work
        [sys.executable, "-c", "import time; t = time.process_time(); import lunanav.api, "
         "lunanav.scenario.run, lunanav.cli.main; print(time.process_time() - t)"],
        env=dict(os.environ, PYTHONPATH=str(ROOT / "src")), capture_output=True, text=True)
    parts = {k: round(v, 2) for k, v in acc.items()}
    parts["imports (a fresh process)"] = round(float(start.stdout.strip() or "nan"), 2)
    parts["rest (in api.run)"] = round(total - sum(acc.values()), 2)
    parallel = sum(v for k, v in parts.items() if k.startswith(("user blocks", "writer jobs",
                                                               "user tracks")))
    t1 = sum(parts.values())
    row = {"users": n, "hours": hours, "load_average": round(os.getloadavg()[0], 1),
           "api_run_wall_s": round(wall, 1), "api_run_cpu_s": round(total, 1),
           "cpu_s": parts, "serial_cpu_s": round(t1 - parallel, 1),
           "parallel_cpu_s": round(parallel, 1),
           "amdahl_2_cores": round(t1 / (t1 - parallel + parallel / 2), 2)}
    print(json.dumps(row, indent=1), flush=True)
    with log.open("a", encoding="utf-8") as f:
        f.write(json.dumps(row) + "\n")
    return row


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("part", choices=("chain", "plots", "threads", "split"))
    ap.add_argument("--hours", type=float, default=24.0, help="split: scenario length")
    ap.add_argument("--epochs", type=int, default=3600, help="threads: filter epochs")
    ap.add_argument("--repeats", type=int, default=3, help="threads: interleaved repeats")
    ap.add_argument("--users", default="10,30,100")
    ap.add_argument("--plots", choices=("both", "on", "off"), default="both")
    ap.add_argument("--timeout", type=float, default=600.0)
    ap.add_argument("--max-gb", type=float, default=8.0,
                    help="skip a case whose preflight estimate passes this (GB)")
    ap.add_argument("--threads", default="",
                    help="NUMBA_NUM_THREADS per case, e.g. 1,2 (back to back); default unset")
    ap.add_argument("--series", choices=("full", "decimated"), default=None,
                    help="[output] precision_series of the case (default: not set, full)")
    ap.add_argument("--workers", type=int, default=None,
                    help="plot workers (default: all cores)")
    ap.add_argument("--per-user-max", type=int, default=10**9,
                    help="plots: time the per-user figures only up to this many users")
    ap.add_argument("--keep-figures", type=Path, default=None,
                    help="plots: copy the summary figures to DIR/N/")
    ap.add_argument("--log", type=Path, default=Path("bench_scale.jsonl"))
    a = ap.parse_args()
    users = [int(x) for x in a.users.split(",")]
    print(f"# {time.strftime('%Y-%m-%d %H:%M:%S UTC', time.gmtime())}, {os.cpu_count()} cores, "
          f"load average {os.getloadavg()[0]:.1f}, {psutil.virtual_memory().available / 1e9:.1f} "
          "GB available", flush=True)
    if a.part == "chain":
        modes = {"both": [False, True], "on": [True], "off": [False]}[a.plots]
        threads = [int(x) for x in a.threads.split(",")] if a.threads else [None]
        bench_chain(users, modes, a.timeout, a.max_gb, a.log, threads, a.series)
    elif a.part == "split":
        for n in users:
            bench_split(n, a.hours, a.log)
    elif a.part == "threads":
        for n in users:
            bench_threads(n, a.epochs, a.repeats, a.log)
    else:
        bench_plots(users, a.log, a.workers, a.per_user_max, a.keep_figures)


if __name__ == "__main__":
    main()
