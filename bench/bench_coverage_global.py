"""Benchmark (issue 15, target 5): global 1-degree coverage day, one-pass statistics vs today.

Run by hand (not under pytest):

    .venv/bin/python bench/bench_coverage_global.py [--repeat 3] [--cap-repeat 3]
        [--baseline-epochs 12] [--baseline-points 4096] [--no-cap] [--write-doc]

Case (as bench_coverage_study.py): the `walker-24` preset with the `lcns-south-pole` payload
and receiver (11.5 dBW, 30 deg nadir cone, 2.491 GHz; NF 1 dB, T_ant 150 K, 30 dBHz, 5 deg
mask), one day at 60 s (1441 epochs) from 2026-06-11T15:00:00 UTC, the global 1-degree grid of
cell centres (64,800 points), PDOP <= 6, plus the named sites.

Timed in the same process, interleaved run by run so that the load of the shared machine hits
both alike (best of --repeat, every run listed):

- multi-pass (before): `studies.coverage.run_coverage` with its statistics function swapped for
  `signal.grid_statistics.multi_pass_statistics` (kernel, then the statistics in five compiled
  passes + two numpy reductions per chunk of points, as before the one-pass kernel);
- one-pass: `run_coverage` with the kernel, then `signal.coverage_statistics.
  one_pass_statistics` per chunk (`two_step`: the path before the fused kernel of
  `signal.coverage_fused`, which bench_coverage_fused.py compares with this one), checked to
  give an identical dataset; and the same with the two maps
  (`results.maps.plot_coverage_maps`);
- plain numpy: `visibility.evaluate` + `visibility.dop_of` (numpy) on --baseline-epochs epochs
  spread over the day on all points, scaled linearly to 1441 epochs (cost linear in epochs),
  plus numpy statistics (`numpy_statistics`: sort per point, "linear" percentiles, means,
  shares, run lengths) on all 1441 epochs of --baseline-points points, scaled linearly to
  64,800 points (cost linear in points); both cross-checked against the compiled results;
- the 0.1-degree south-polar cap (lat <= -80: 100 x 3600 = 360,000 cells) day, today vs
  one-pass.
"""

from __future__ import annotations

import argparse
import datetime as dt
import os
import platform
import resource
import sys
import tempfile
import time
import tomllib
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "src"))

from lunanav.core.constants import R_MOON_M  # noqa: E402
from lunanav.core.frames import enu_axes  # noqa: E402
from lunanav.scenario.load import load_scenario, validate_scenario_dict
from lunanav.signal import (
    grid_statistics,  # noqa: E402
    visibility,  # noqa: E402
)
from lunanav.signal.coverage_kernel import surface_grid_dop  # noqa: E402
from lunanav.signal.coverage_statistics import DOP_LIMITS, one_pass_statistics  # noqa: E402
from lunanav.studies import coverage as coverage_study  # noqa: E402

DOC = ROOT / "docs" / "performance_coverage.md"
START, END = "<!-- bench_coverage_global:start -->", "<!-- bench_coverage_global:end -->"
TODAY_STATS = grid_statistics.multi_pass_statistics
FUSED = coverage_study.surface_grid_statistics


def two_step(kernel=surface_grid_dop, stats=one_pass_statistics):
    """A stand-in for studies.coverage.surface_grid_statistics (the fused kernel) that takes
    the two steps it fuses: `kernel` -> (T, P) DOP arrays -> `stats` (the path before the
    fusion; bench_coverage_fused.py, tests/test_coverage_fused.py)."""

    def run(sat, lat, lon, mask, payload, receiver, step_s, pdop_max, dop_percentiles=True,
            dop_limits=DOP_LIMITS, height_m=0.0):
        dop = kernel(sat, lat, lon, mask, payload, receiver, height_m=height_m)
        return stats(dop, step_s, pdop_max, dop_percentiles, dop_limits)

    return run


def two_step_terrain(kernel, stats=one_pass_statistics):
    """`two_step` for studies.coverage.surface_grid_statistics_terrain (the --terrain path)."""

    def run(sat, lat, lon, mask, horizon, payload, receiver, step_s, pdop_max,
            dop_percentiles=True, dop_limits=DOP_LIMITS):
        dop = kernel(sat, lat, lon, mask, horizon, payload, receiver)
        return stats(dop, step_s, pdop_max, dop_percentiles, dop_limits)

    return run


def scenario_with(preset: str):
    """lcns-south-pole (payload, receiver, time grid) with another constellation preset."""
    text = load_scenario("lcns-south-pole").text.replace('preset = "lcns-5"',
                                                         f'preset = "{preset}"')
    return validate_scenario_dict(tomllib.loads(text), file=f"<lcns-south-pole:{preset}>",
                                  text=text)


class StatsTimer:
    """Stands in for the statistics step of `two_step` and adds up the time spent in it."""

    def __init__(self, func):
        self.func, self.total = func, 0.0

    def __call__(self, *args, **kwargs):
        t0 = time.perf_counter()
        try:
            return self.func(*args, **kwargs)
        finally:
            self.total += time.perf_counter() - t0


def timed_run(loaded, stats_func, **kwargs):
    """(wall s, CPU s, stats s, dataset) of run_coverage end to end (states included), the
    two steps (kernel, then `stats_func`) in place of the fused kernel."""
    timer = StatsTimer(stats_func)
    coverage_study.surface_grid_statistics = two_step(surface_grid_dop, timer)
    try:
        t0, c0 = time.perf_counter(), time.process_time()
        ds = coverage_study.run_coverage(loaded, **kwargs)
        return time.perf_counter() - t0, time.process_time() - c0, timer.total, ds
    finally:
        coverage_study.surface_grid_statistics = FUSED


def same_dataset(a, b) -> bool:
    """Every variable bit-identical (NaN where NaN), same coordinates and attributes."""
    if set(a.data_vars) != set(b.data_vars) or a.attrs.keys() != b.attrs.keys():
        return False
    return all(a[k].dtype == b[k].dtype and np.array_equal(a[k].values, b[k].values,
                                                           equal_nan=a[k].dtype.kind == "f")
               for k in a.data_vars)


def numpy_statistics(dop: dict, step_s: float, pdop_max: float, limits=DOP_LIMITS) -> dict:
    """The same statistics in plain vectorised numpy over (T, P): NaN -> +inf, sort along
    time, "linear" percentiles at (k - 1) q from the k finite values (numpy's lerp)."""
    n_t = dop["pdop"].shape[0]
    fix = np.isfinite(dop["pdop"])
    n_fix = fix.sum(0)
    ok = fix & (dop["pdop"] <= pdop_max)
    # longest run of unavailable epochs: cumulative count reset at each available epoch
    idx = np.arange(1, n_t + 1)[:, None]
    last_ok = np.maximum.accumulate(np.where(ok, idx, 0), axis=0)
    out = {"availability": ok.mean(0), "max_outage_s": np.minimum(
        (idx - last_ok).max(0) * step_s, (n_t - 1) * step_s)}
    for key in ("pdop", "gdop", "hdop", "vdop"):
        v = np.sort(np.where(np.isfinite(dop[key]), dop[key], np.inf).astype(np.float64), 0)
        k = np.isfinite(dop[key]).sum(0)
        for q in (50, 95):
            pos = np.maximum(k - 1, 0) * (q / 100.0)
            lo = np.floor(pos).astype(int)
            a = np.take_along_axis(v, lo[None], 0)[0]
            b = np.take_along_axis(v, np.minimum(lo + 1, np.maximum(k - 1, 0))[None], 0)[0]
            g = pos - lo
            val = np.where(g >= 0.5, b - (b - a) * (1.0 - g), a + (b - a) * g)
            out[f"{key}_p{q}"] = np.where(k > 0, val, np.nan)
    out["fix_share"] = fix.mean(0)
    out["mean_in_view"] = dop["n_tracked"].mean(0, dtype=np.float64)
    out["min_in_view"] = dop["n_tracked"].min(0).astype(np.int16)
    with np.errstate(invalid="ignore", divide="ignore"):
        for key in ("gdop", "pdop", "hdop", "vdop"):
            out[f"{key}_mean"] = np.where(fix, dop[key], 0.0).sum(0, dtype=np.float64) / n_fix
    lim = np.asarray(limits)
    for key in ("gdop", "pdop"):
        out[f"{key}_below_share"] = (fix[..., None] & (dop[key][..., None] <= lim)).mean(0)
    return out


def numpy_geometry_pdop(sat_me, step_s, lat, lon, mask_rad, payload, receiver, chunk=2048):
    """PDOP (T, P) by the plain numpy path: visibility.evaluate + dop_of, in MOON_ME."""
    axes_p = enu_axes(lat, lon)  # (P, 3, 3) rows E, N, U
    sat_vel = np.gradient(sat_me, step_s, axis=0)  # only Doppler uses it, not tracking
    n_t = sat_me.shape[0]
    pdop = np.empty((n_t, lat.size))
    for i0 in range(0, lat.size, chunk):
        sl = slice(i0, i0 + chunk)
        m = axes_p[sl].shape[0]
        axes = np.broadcast_to(axes_p[sl][None], (n_t, m, 3, 3))
        upos = np.broadcast_to(R_MOON_M * axes_p[sl, 2][None], (n_t, m, 3))
        res = visibility.evaluate(sat_me, sat_vel, upos, np.zeros_like(upos), axes,
                                  np.full(m, mask_rad), payload, receiver)
        pdop[:, sl] = visibility.dop_of(res, axes).pdop
    return pdop


def numpy_baseline(inputs, lat, lon, stats_ref, args):
    """(scaled s for 1441 epochs x all points, rows describing it, cross-check text)."""
    n_t, n_p = inputs.sat_pos_me.shape[0], lat.size
    idx = np.linspace(0, n_t - 1, args.baseline_epochs).round().astype(int)
    t0 = time.perf_counter()
    pdop_np = numpy_geometry_pdop(inputs.sat_pos_me[idx], inputs.step_s, lat, lon,
                                  inputs.elevation_mask_rad, inputs.payload, inputs.receiver)
    t_geo = time.perf_counter() - t0
    dop_sub = surface_grid_dop(inputs.sat_pos_me[idx], lat, lon, inputs.elevation_mask_rad,
                               inputs.payload, inputs.receiver)
    d_pdop = np.nanmax(np.abs(pdop_np - dop_sub["pdop"]) / pdop_np)  # relative (float32 out)
    nan_same = bool(np.array_equal(np.isnan(pdop_np), np.isnan(dop_sub["pdop"])))
    pts = np.linspace(0, n_p - 1, args.baseline_points).round().astype(int)
    dop = surface_grid_dop(inputs.sat_pos_me, lat[pts], lon[pts], inputs.elevation_mask_rad,
                           inputs.payload, inputs.receiver)
    t0 = time.perf_counter()
    st_np = numpy_statistics(dop, inputs.step_s, 6.0)
    t_st = time.perf_counter() - t0
    d_stat = max(float(np.nanmax(np.abs(st_np[k] - stats_ref[k][pts]))) for k in st_np)
    t_total = t_geo * n_t / idx.size + t_st * n_p / pts.size
    rows = [
        (f"plain numpy `evaluate` + `dop_of`: {idx.size} epochs x {n_p} points measured "
         f"({t_geo:.2f} s), scaled x{n_t / idx.size:.1f} to {n_t} epochs",
         f"{t_geo * n_t / idx.size:.0f} s"),
        (f"plain numpy statistics (`numpy_statistics`): {n_t} epochs x {pts.size} points "
         f"measured ({t_st:.2f} s), scaled x{n_p / pts.size:.1f} to {n_p} points",
         f"{t_st * n_p / pts.size:.1f} s"),
        ("plain numpy total, global 1 deg day (scaled)", f"**{t_total:.0f} s**"),
    ]
    check = (f"Cross-checks: numpy PDOP vs kernel on the {idx.size} baseline epochs, all points: "
             f"max |dPDOP| / PDOP = {d_pdop:.2g}, NaN pattern identical: {nan_same}; numpy "
             f"statistics vs one-pass on the {pts.size} baseline points: max |difference| "
             f"over every statistic = {d_stat:.2g}.")
    return t_total, rows, check


def fmt_runs(runs, i):
    return ", ".join(f"{r[i]:.2f}" for r in runs)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=3, help="global runs per path, best reported")
    ap.add_argument("--cap-repeat", type=int, default=3, help="0.1 deg cap runs per path")
    ap.add_argument("--baseline-epochs", type=int, default=12)
    ap.add_argument("--baseline-points", type=int, default=4096)
    ap.add_argument("--no-cap", action="store_true", help="skip the 0.1 deg polar cap")
    ap.add_argument("--write-doc", action="store_true", help=f"write {DOC.name}")
    args = ap.parse_args(argv)

    loaded = scenario_with("walker-24")
    t0 = time.perf_counter()  # warm-up: numba cache load (or compile) of both paths
    timed_run(loaded, TODAY_STATS, grid_deg=30.0)
    timed_run(loaded, one_pass_statistics, grid_deg=30.0)
    t_warm = time.perf_counter() - t0

    old, new, maps = [], [], []
    identical = True
    for _ in range(max(1, args.repeat)):
        *r, ds_old = timed_run(loaded, TODAY_STATS, grid_deg=1.0)
        old.append(tuple(r))
        *r, ds = timed_run(loaded, one_pass_statistics, grid_deg=1.0)
        new.append(tuple(r))
        identical &= same_dataset(ds_old, ds)
        ds_old = None
        with tempfile.TemporaryDirectory() as tmp:
            from lunanav.results.maps import plot_coverage_maps

            t0 = time.perf_counter()
            plot_coverage_maps(ds, Path(tmp))
            maps.append(time.perf_counter() - t0)
    b_old, b_new = min(old), min(new)
    rows = [
        ("warm-up: both paths on a 30 deg grid (numba cache load)", f"{t_warm:.2f} s"),
        (f"today `run_coverage`, 1 deg global day, total (runs: {fmt_runs(old, 0)} s)",
         f"**{b_old[0]:.2f} s** (CPU {min(r[1] for r in old):.1f} s)"),
        ("of which the statistics (multi-pass, best run)", f"{b_old[2]:.2f} s"),
        (f"one-pass `run_coverage`, same, total (runs: {fmt_runs(new, 0)} s)",
         f"**{b_new[0]:.2f} s** (CPU {min(r[1] for r in new):.1f} s)"),
        ("of which the statistics (`one_pass_statistics`, best run)", f"{b_new[2]:.2f} s"),
        ("statistics speed-up, today / one-pass (same runs)", f"{b_old[2] / b_new[2]:.1f}x"),
        ("two maps (`plot_coverage_maps`: availability, pdop_p95) (runs: "
         + ", ".join(f"{t:.2f}" for t in maps) + " s)", f"{min(maps):.2f} s"),
        ("one-pass total with maps (best run + best maps)", f"**{b_new[0] + min(maps):.2f} s**"),
        ("end-to-end speed-up, today / one-pass (no maps)", f"{b_old[0] / b_new[0]:.2f}x"),
    ]
    inputs = coverage_study.coverage_inputs(loaded)
    pts = coverage_study.latlon_grid(1.0).points()
    stats_ref = {k: ds[k].values.reshape(pts.lat_rad.size, -1).squeeze(-1)
                 if k not in coverage_study.LIMIT_STATISTICS
                 else ds[k].values.reshape(pts.lat_rad.size, -1)
                 for k in coverage_study.STATISTICS}
    t_np, np_rows, check = numpy_baseline(inputs, pts.lat_rad, pts.lon_rad, stats_ref, args)
    rows += np_rows
    rows.append(("speed-up, plain numpy / one-pass `run_coverage` (no maps; with maps)",
                 f"**{t_np / b_new[0]:.0f}x**; {t_np / (b_new[0] + min(maps)):.0f}x"))

    if not args.no_cap:
        cap_old, cap_new = [], []
        for _ in range(max(1, args.cap_repeat)):
            cap_old.append(timed_run(loaded, TODAY_STATS, grid_deg=0.1, lat_max=-80.0)[:3])
            *r, ds_cap = timed_run(loaded, one_pass_statistics, grid_deg=0.1, lat_max=-80.0)
            cap_new.append(tuple(r))
        c_old, c_new = min(cap_old), min(cap_new)
        n_cap = ds_cap["availability"].size
        rows += [
            (f"today, 0.1 deg south cap (lat <= -80, {n_cap} cells) day "
             f"(runs: {fmt_runs(cap_old, 0)} s)",
             f"{c_old[0]:.1f} s (CPU {min(r[1] for r in cap_old):.1f} s; statistics "
             f"{c_old[2]:.1f} s)"),
            (f"one-pass, same cap (runs: {fmt_runs(cap_new, 0)} s)",
             f"**{c_new[0]:.1f} s** (CPU {min(r[1] for r in cap_new):.1f} s; statistics "
             f"{c_new[2]:.1f} s)"),
            ("cap statistics speed-up, today / one-pass", f"{c_old[2] / c_new[2]:.1f}x"),
        ]
    machine = (f"{platform.processor() or platform.machine()}, {os.cpu_count()} cores, load "
               f"average {os.getloadavg()[0]:.1f} at the end")
    header = (
        f"{dt.date.today().isoformat()}, {machine}, Python {platform.python_version()}, "
        f"numpy {np.__version__}, numba {__import__('numba').__version__}. Command: "
        f"`.venv/bin/python bench/bench_coverage_global.py {' '.join(argv or sys.argv[1:])}`.")
    rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
    lines = [header, "", "| step | time |", "|---|---|", *[f"| {a} | {b} |" for a, b in rows],
             "", check, "", (f"One-pass dataset identical to today's (every variable "
                             f"bit-equal, every global run): {identical}. Peak resident "
                             f"memory of the bench process: {rss:.0f} MB.")]
    text = "\n".join(lines)
    print(text)
    if args.write_doc:
        write_doc(text)


def write_doc(text: str) -> None:
    """Replace this benchmark's section of docs/performance_coverage.md."""
    from perfdoc import write_section

    write_section(START, END, f"{START}\n{text}\n{END}", DOC)


if __name__ == "__main__":
    main()
