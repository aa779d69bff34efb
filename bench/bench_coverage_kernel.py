"""Benchmark: the culled coverage kernels against the kernels before culling (issue 15 target 5,
issue 13 terrain-coverage speed).

Run by hand (not under pytest):

    .venv/bin/python bench/bench_coverage_kernel.py [--repeat 2] [--cap-repeat 1]
        [--no-cap] [--no-terrain] [--write-doc]

Before: `tests/coverage_kernel_reference.py` (the kernels of main at 4fdb1e9: every pair of every
block through the full test, the global C/N0 band to the exact scalar test). After: the
product's `signal.coverage_kernel.surface_grid_dop` / `signal.coverage_terrain_kernel.
surface_grid_dop_terrain` (visibility-cap culling, per-bin C/N0 bounds, horizon bounds). Timed
interleaved run by run in one process (the shared machine's load hits both alike), wall and
process CPU time (all threads), load average printed; outputs checked bit-identical:

- global 1-degree day, walker-24 (as bench_coverage_global.py): `run_coverage` end to end
  with `studies.coverage.surface_grid_dop` swapped for the reference, and the new one, plus the
  two maps; the plain numpy estimate of bench_coverage_global.numpy_baseline for the ratio;
- 0.1-degree south cap (lat <= -80, 360,000 cells) day, walker-24, `run_coverage`;
- terrain: lcns-south-pole, 0.25-degree cap (57,600 cells), the cells' horizons computed once,
  then `point_statistics(..., horizon_rad=...)` with the reference and the new terrain kernel,
  and `run_coverage(..., terrain=...)` end to end (masks + kernel + dataset) with the new one.
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "src"))
sys.path.insert(0, str(ROOT / "tests"))
sys.path.insert(0, str(ROOT / "bench"))

import coverage_kernel_reference as reference  # noqa: E402
from bench_coverage_global import (  # noqa: E402
    numpy_baseline,
    same_dataset,
    scenario_with,
    two_step,
    two_step_terrain,
)

from lunanav.geometry.grids import latlon_grid  # noqa: E402
from lunanav.scenario.load import load_scenario  # noqa: E402
from lunanav.signal.coverage_kernel import surface_grid_dop  # noqa: E402
from lunanav.signal.coverage_terrain_kernel import surface_grid_dop_terrain  # noqa: E402
from lunanav.studies import coverage as coverage_study  # noqa: E402
from lunanav.studies.coverage_terrain import coverage_terrain  # noqa: E402

DOC = ROOT / "docs" / "performance_coverage.md"
START, END = "<!-- bench_coverage_kernel:start -->", "<!-- bench_coverage_kernel:end -->"
NEW = {"surface_grid_dop": surface_grid_dop,
       "surface_grid_dop_terrain": surface_grid_dop_terrain}
FUSED = coverage_study.surface_grid_statistics
FUSED_TERRAIN = coverage_study.surface_grid_statistics_terrain
OLD = {"surface_grid_dop": reference.surface_grid_dop,
       "surface_grid_dop_terrain": reference.surface_grid_dop_terrain}


def timed(kernels, func, *args, **kwargs):
    """(wall s, CPU s, result) of func with studies.coverage's kernels set to `kernels` (the
    surface one through the two steps, kernel then statistics: culling alone is compared;
    the fusion is bench_coverage_fused.py's)."""
    coverage_study.surface_grid_statistics = two_step(kernels["surface_grid_dop"])
    coverage_study.surface_grid_statistics_terrain = two_step_terrain(
        kernels["surface_grid_dop_terrain"])
    try:
        t0, c0 = time.perf_counter(), time.process_time()
        out = func(*args, **kwargs)
        return time.perf_counter() - t0, time.process_time() - c0, out
    finally:
        coverage_study.surface_grid_statistics = FUSED
        coverage_study.surface_grid_statistics_terrain = FUSED_TERRAIN


def interleaved(n, func, *args, **kwargs):
    """Best (wall, CPU) of n runs each, before and after, alternating; outputs compared."""
    old, new, same = [], [], True
    for _ in range(max(1, n)):
        *r_old, a = timed(OLD, func, *args, **kwargs)
        *r_new, b = timed(NEW, func, *args, **kwargs)
        old.append(r_old)
        new.append(r_new)
        same &= (same_dataset(a, b) if hasattr(a, "data_vars") else
                 all(np.array_equal(a[k], b[k], equal_nan=True) for k in a))
        last = b
    return old, new, same, last


def fmt(runs):
    best_w, best_c = min(r[0] for r in runs), min(r[1] for r in runs)
    return (f"**{best_w:.1f} s** wall (runs {', '.join(f'{r[0]:.1f}' for r in runs)}); "
            f"CPU {best_c:.1f} s")


def ratio(old, new, i):
    return min(r[i] for r in old) / min(r[i] for r in new)


def global_rows(args):
    loaded = scenario_with("walker-24")
    for k in (OLD, NEW):  # warm-up: numba cache load (or compile)
        timed(k, coverage_study.run_coverage, loaded, grid_deg=30.0)
    old, new, same, ds = interleaved(args.repeat, coverage_study.run_coverage, loaded,
                                     grid_deg=1.0)
    with tempfile.TemporaryDirectory() as tmp:
        from lunanav.results.maps import plot_coverage_maps

        t0 = time.perf_counter()
        plot_coverage_maps(ds, Path(tmp))
        t_maps = time.perf_counter() - t0
    inputs = coverage_study.coverage_inputs(loaded)
    pts = latlon_grid(1.0).points()
    stats_ref = {k: ds[k].values.reshape(pts.lat_rad.size, -1).squeeze(-1)
                 if k not in coverage_study.LIMIT_STATISTICS
                 else ds[k].values.reshape(pts.lat_rad.size, -1)
                 for k in coverage_study.STATISTICS}
    t_np, np_rows, check = numpy_baseline(inputs, pts.lat_rad, pts.lon_rad, stats_ref, args)
    b_new = min(r[0] for r in new)
    rows = [
        ("global 1 deg day (64,800 cells x 1441 epochs x 24 satellites), `run_coverage`, "
         "kernel before culling", fmt(old)),
        ("the same, culled kernel", fmt(new)),
        ("end-to-end speed-up, before / after (wall; CPU)",
         f"{ratio(old, new, 0):.2f}x; {ratio(old, new, 1):.2f}x"),
        ("two maps (`plot_coverage_maps`)", f"{t_maps:.2f} s"),
        ("culled total with maps (best run + maps)", f"**{b_new + t_maps:.1f} s** wall"),
        *np_rows,
        ("speed-up, plain numpy / culled `run_coverage` (no maps; with maps)",
         f"**{t_np / b_new:.0f}x**; {t_np / (b_new + t_maps):.0f}x"),
        ("datasets bit-identical, before / after (every run)", str(same)),
    ]
    return rows, [check]


def cap_rows(args):
    loaded = scenario_with("walker-24")
    old, new, same, _ = interleaved(args.cap_repeat, coverage_study.run_coverage, loaded,
                                    grid_deg=0.1, lat_max=-80.0)
    return [("0.1 deg south cap (lat <= -80, 360,000 cells) day, walker-24, before", fmt(old)),
            ("the same, culled", fmt(new)),
            ("cap speed-up, before / after (wall; CPU)",
             f"{ratio(old, new, 0):.2f}x; {ratio(old, new, 1):.2f}x"),
            ("cap datasets bit-identical", str(same))]


def terrain_rows(args):
    loaded = load_scenario("lcns-south-pole")
    inputs = coverage_study.coverage_inputs(loaded)
    terrain = coverage_terrain(loaded)
    for k in (OLD, NEW):  # warm-up
        timed(k, coverage_study.run_coverage, loaded, 5.0, lat_max=-80.0, inputs=inputs,
              sites={}, terrain=terrain)
    grid = latlon_grid(0.25, -90.0, -80.0, -180.0, 180.0)
    pts = grid.points()
    t0, c0 = time.perf_counter(), time.process_time()
    horizon = terrain.grid_horizon(grid)
    t_h, c_h = time.perf_counter() - t0, time.process_time() - c0
    old, new, same, _ = interleaved(args.repeat, coverage_study.point_statistics, inputs,
                                    pts.lat_rad, pts.lon_rad, horizon_rad=horizon)
    w, c, _ = timed(NEW, coverage_study.run_coverage, loaded, 0.25, lat_max=-80.0,
                    inputs=inputs, sites={}, terrain=terrain)
    return [
        (f"terrain cap, lcns-south-pole, 0.25 deg ({pts.lat_rad.size:,} cells), horizon masks "
         f"({terrain.n_azimuth} azimuths)", f"{t_h:.1f} s wall; CPU {c_h:.1f} s"),
        ("terrain kernel + statistics (`point_statistics`), before", fmt(old)),
        ("the same, culled terrain kernel", fmt(new)),
        ("terrain kernel + statistics speed-up (wall; CPU)",
         f"{ratio(old, new, 0):.2f}x; {ratio(old, new, 1):.2f}x"),
        ("statistics bit-identical", str(same)),
        ("**`run_coverage(..., terrain=...)` end to end** (masks + kernel + dataset), culled",
         f"**{w:.1f} s** wall; CPU {c:.1f} s"),
    ]


def kernel_rows(args):
    """The kernels alone on one chunk of run_coverage (8,832 points x 1441 epochs), best of
    --repeat + 1 interleaved runs: global-grid rows for walker-24, cap rows with a synthetic
    0-12 deg horizon for the terrain kernel (lcns-south-pole)."""
    rows = []
    for name, preset, step, lat_max in (("walker-24", "walker-24", 1.0, 90.0),
                                        ("lcns-south-pole (5 LCNS)", None, 0.25, -80.0)):
        loaded = scenario_with(preset) if preset else load_scenario("lcns-south-pole")
        inp = coverage_study.coverage_inputs(loaded)
        pts = latlon_grid(step, -90.0, lat_max, -180.0, 180.0).points()
        p0 = pts.lat_rad.size // 2 - 4416 if preset else 20000
        lat, lon = pts.lat_rad[p0:p0 + 8832], pts.lon_rad[p0:p0 + 8832]
        rng = np.random.default_rng(0)
        az = 2 * np.pi * np.arange(90) / 90
        hz = np.radians(rng.uniform(0, 6, (lat.size, 1))
                        + 6 * np.sin(2 * az + rng.uniform(0, 6, (lat.size, 1))) ** 2)
        cases = [("surface_grid_dop", (inp.sat_pos_me, lat, lon, inp.elevation_mask_rad,
                                       inp.payload, inp.receiver))]
        if not preset:
            cases.append(("surface_grid_dop_terrain",
                          (inp.sat_pos_me, lat, lon, inp.elevation_mask_rad, hz, inp.payload,
                           inp.receiver)))
        for func, a in cases:
            OLD[func](*(x[:2] if i == 0 else x for i, x in enumerate(a)))  # warm-up
            NEW[func](*(x[:2] if i == 0 else x for i, x in enumerate(a)))
            old, new, same = [], [], True
            for _ in range(args.repeat + 1):
                t0, c0 = time.perf_counter(), time.process_time()
                o = OLD[func](*a)
                old.append((time.perf_counter() - t0, time.process_time() - c0))
                t0, c0 = time.perf_counter(), time.process_time()
                n = NEW[func](*a)
                new.append((time.perf_counter() - t0, time.process_time() - c0))
                same &= all(np.array_equal(o[k], n[k], equal_nan=True) for k in o)
            rows += [(f"`{func}` alone, {name}, one chunk (8,832 cells x 1441 epochs), before",
                      fmt(old)),
                     ("the same, culled", fmt(new)),
                     ("kernel speed-up (wall; CPU); outputs bit-identical",
                      f"**{ratio(old, new, 0):.2f}x; {ratio(old, new, 1):.2f}x**; {same}")]
            print(*rows[-3:], sep="\n", flush=True)
    return rows


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=2)
    ap.add_argument("--cap-repeat", type=int, default=1)
    ap.add_argument("--baseline-epochs", type=int, default=6)
    ap.add_argument("--baseline-points", type=int, default=2048)
    ap.add_argument("--no-cap", action="store_true")
    ap.add_argument("--no-terrain", action="store_true")
    ap.add_argument("--kernel-only", action="store_true",
                    help="only the kernels on one chunk (written between the _chunk markers)")
    ap.add_argument("--write-doc", action="store_true", help=f"write {DOC.name}")
    args = ap.parse_args(argv)
    load0 = os.getloadavg()[0]
    global START, END
    if args.kernel_only:
        START, END = (m.replace(":", "_chunk:") for m in (START, END))
        rows, notes = kernel_rows(args), []
        args.no_cap = args.no_terrain = True
    else:
        rows, notes = global_rows(args)
    print(*rows, sep="\n", flush=True)
    if not args.no_cap:
        rows += cap_rows(args)
        print(*rows[-4:], sep="\n", flush=True)
    if not args.no_terrain:
        rows += terrain_rows(args)
    from perfdoc import machine_header

    header = machine_header("bench_coverage_kernel.py", argv or sys.argv[1:], load0)
    text = "\n".join([header, "", "| step | time |", "|---|---|",
                      *[f"| {a} | {b} |" for a, b in rows], "", *notes])
    print(text)
    if args.write_doc:
        from perfdoc import write_section

        write_section(START, END, f"{START}\n{text}\n{END}", DOC)


if __name__ == "__main__":
    main()
