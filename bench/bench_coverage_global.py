"""Benchmark (issue 15, target 5): the product's coverage path vs a plain numpy implementation.

Run by hand (not under pytest), from the repository root:

    PYTHONPATH=src .venv/bin/python bench/bench_coverage_global.py [--repeat 3]
        [--baseline-epochs 96] [--baseline-points 2048] [--seed 0] [--cap] [--write-doc]

Case (as bench_coverage_study.py): the `walker-24` preset with the `lcns-south-pole` payload
and receiver (11.5 dBW, 30 deg nadir cone, 2.491 GHz; NF 1 dB, T_ant 150 K, 30 dBHz, 5 deg
mask), one day at 60 s (1441 epochs) from 2026-06-11T15:00:00 UTC, the global 1-degree grid of
cell centres (64,800 points), PDOP <= 6, plus the named sites.

Timed in the same process, interleaved run by run so that the load of the shared machine hits
both alike, by process CPU time (all threads) and wall time (best of --repeat, every run
listed):

- product: `studies.coverage.run_coverage(loaded, grid_deg=1.0)` as `lunanav coverage` calls
  it (the fused kernel `signal.coverage_fused.surface_grid_statistics` per Z-ordered block:
  DOPs and every statistic, the GDOP/HDOP/VDOP percentiles included, plus the named sites and
  the dataset), then the two maps (`results.maps.plot_coverage_maps`);
- plain numpy, geometry + DOP, two implementations of the same tests (Moon occultation,
  elevation mask, transmit cone, C/N0 through both gain patterns, tracking threshold) and the
  same DOP solve (G'WG stacked, `numpy.linalg.inv`, the library's condition rule), vectorised
  over epochs x points x satellites, no Python loop over pairs:
  `lean_numpy_dop` (hand-written: cosines for the mask and cone tests, angles only on the
  visible pairs, matmul normal matrices; the faster, so the ratio to trust) and
  `numpy_geometry_dop` (the library's own numpy path, `signal.visibility.evaluate` +
  `visibility.dop_of`: atan2 angles on every pair, range rate; what the earlier ratios used),
  each on --baseline-points grid cells drawn uniformly at random (seed --seed) from the 64,800
  cells x --baseline-epochs epochs evenly spread over the day, scaled by point-epochs to
  64,800 x 1441 (the subset's satellites tracked are compared with the globe's, and the
  numpy cost per point-epoch is measured on three latitude bands to show how much it
  depends on where the cells are);
- plain numpy statistics (`numpy_statistics`: sort per point along time, "linear"
  percentiles, means, shares, run lengths) on all 1441 epochs of the same cells, scaled by
  points to 64,800;
- cross-checks on the subset: numpy DOPs / satellites tracked against the product's kernel
  on the same cells and epochs, numpy statistics against the product's dataset at the same
  cells; and how representative the subset is (satellites tracked, fix share) of the globe;
- with --cap: the 0.1-degree south-polar cap (lat <= -80: 360,000 cells) day, product path.
"""

from __future__ import annotations

import argparse
import os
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
from lunanav.geometry.dop import _valid_inverse  # noqa: E402  (the library's condition rule)
from lunanav.geometry.line_of_sight import OCCULTATION_TOLERANCE_M  # noqa: E402
from lunanav.scenario.load import load_scenario, validate_scenario_dict  # noqa: E402
from lunanav.signal import visibility  # noqa: E402
from lunanav.signal.coverage_kernel import surface_grid_dop  # noqa: E402
from lunanav.signal.coverage_statistics import DOP_LIMITS, one_pass_statistics  # noqa: E402
from lunanav.signal.linkbudget import cn0_dbhz  # noqa: E402
from lunanav.studies import coverage as coverage_study  # noqa: E402

DOC = ROOT / "docs" / "performance_coverage.md"
START, END = "<!-- bench_coverage_global:start -->", "<!-- bench_coverage_global:end -->"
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


def numpy_geometry_dop(sat_me, step_s, lat, lon, mask_rad, payload, receiver,
                       chunk=None, block=12288) -> dict:
    """GDOP/PDOP/HDOP/VDOP (T, P) float64 and n_tracked (T, P) by the plain numpy path:
    `visibility.evaluate` + `visibility.dop_of`, in MOON_ME, points in chunks of `chunk`
    (default: `block` point-epochs per numpy call, T x chunk ~ block, arrays that stay in
    cache)."""
    chunk = chunk or max(1, block // sat_me.shape[0])
    axes_p = enu_axes(lat, lon)  # (P, 3, 3) rows E, N, U
    sat_vel = np.gradient(sat_me, step_s, axis=0)  # only the range rate uses it
    n_t = sat_me.shape[0]
    out = {k: np.empty((n_t, lat.size)) for k in ("gdop", "pdop", "hdop", "vdop")}
    out["n_tracked"] = np.empty((n_t, lat.size), dtype=np.int64)
    for i0 in range(0, lat.size, chunk):
        sl = slice(i0, i0 + chunk)
        m = axes_p[sl].shape[0]
        axes = np.broadcast_to(axes_p[sl][None], (n_t, m, 3, 3))
        upos = np.broadcast_to(R_MOON_M * axes_p[sl, 2][None], (n_t, m, 3))
        res = visibility.evaluate(sat_me, sat_vel, upos, np.zeros_like(upos), axes,
                                  np.full(m, mask_rad), payload, receiver)
        dop = visibility.dop_of(res, axes)
        for k in out:
            out[k][:, sl] = getattr(dop, k)
    return out


def lean_numpy_dop(sat_me, step_s, lat, lon, mask_rad, payload, receiver, block=12288) -> dict:
    """The same tests and DOPs as `numpy_geometry_dop`, written lean by hand in numpy (the
    faster, so the conservative, baseline): cosines instead of angles for the elevation mask
    (sin el = los . up >= sin mask) and the transmit cone (s_hat . los >= cos half-angle),
    the segment-sphere occultation test, the angles (arccos) only on the visible pairs for the
    two gain patterns and C/N0, no range rate; normal matrices G'WG by stacked matmul,
    inverted by `numpy.linalg.inv` with the library's condition rule (`dop._valid_inverse`).
    `step_s` is unused (same signature as `numpy_geometry_dop`)."""
    axes_p = enu_axes(lat, lon)  # (P, 3, 3) rows E, N, U
    n_t = sat_me.shape[0]
    chunk = max(1, block // n_t)
    s_hat = sat_me / np.linalg.norm(sat_me, axis=-1, keepdims=True)  # (T, S, 3)
    sin_mask = np.sin(mask_rad)
    cos_beam = np.cos(payload.beam.half_angle_rad)
    r_occ2 = (R_MOON_M - OCCULTATION_TOLERANCE_M) ** 2
    out = {k: np.empty((n_t, lat.size)) for k in ("gdop", "pdop", "hdop", "vdop")}
    out["n_tracked"] = np.empty((n_t, lat.size), dtype=np.int64)
    for i0 in range(0, lat.size, chunk):
        sl = slice(i0, i0 + chunk)
        ax = axes_p[sl]  # (m, 3, 3)
        u = R_MOON_M * ax[:, 2]  # (m, 3) on the sphere
        d = sat_me[:, None] - u[None, :, None]  # (T, m, S, 3)
        d2 = np.einsum("...i,...i->...", d, d)
        rng = np.sqrt(d2)
        los = d / rng[..., None]
        loc = los @ np.swapaxes(ax, 1, 2)[None]  # (T, m, S, 3) in E, N, U
        tau = np.clip(-np.einsum("mi,tmsi->tms", u, d) / d2, 0.0, 1.0)
        closest = u[None, :, None] + tau[..., None] * d
        occulted = np.einsum("...i,...i->...", closest, closest) < r_occ2
        cos_nadir = np.einsum("tsi,tmsi->tms", s_hat, los)
        vis = ~occulted & (loc[..., 2] >= sin_mask) & (cos_nadir >= cos_beam)
        cn0 = cn0_dbhz(rng[vis], payload.frequency_hz, payload.eirp_dbw,
                       payload.beam.gain_dbi(np.arccos(np.clip(cos_nadir[vis], -1.0, 1.0))),
                       receiver.pattern.gain_dbi(np.arccos(np.clip(loc[..., 2][vis], -1.0,
                                                                   1.0))),
                       receiver.other_losses_db, receiver.t_sys_k)
        tracked = vis.copy()
        tracked[vis] = cn0 >= receiver.tracking_threshold_dbhz
        g = np.empty(loc.shape[:-1] + (4,))
        g[..., :3], g[..., 3] = -loc, 1.0
        g *= tracked[..., None]
        a = np.swapaxes(g, -1, -2) @ g  # (T, m, 4, 4) G'WG
        n = tracked.sum(-1)
        q, ok = _valid_inverse(a.reshape(-1, 4, 4), (n >= 4).ravel())
        dq = np.where(ok[:, None], np.diagonal(q, axis1=-2, axis2=-1), np.nan).reshape(
            n.shape + (4,))
        h2 = dq[..., 0] + dq[..., 1]
        out["hdop"][:, sl], out["vdop"][:, sl] = np.sqrt(h2), np.sqrt(dq[..., 2])
        out["pdop"][:, sl] = np.sqrt(h2 + dq[..., 2])
        out["gdop"][:, sl] = np.sqrt(h2 + dq[..., 2] + dq[..., 3])
        out["n_tracked"][:, sl] = n
    return out


def numpy_geometry_pdop(sat_me, step_s, lat, lon, mask_rad, payload, receiver, chunk=None):
    """PDOP (T, P) by the plain numpy path (kept for the other benches)."""
    return numpy_geometry_dop(sat_me, step_s, lat, lon, mask_rad, payload, receiver,
                              chunk)["pdop"]


def timed(func, *args, **kwargs):
    """(wall s, CPU s of the process, all threads, result)."""
    t0, c0 = time.perf_counter(), time.process_time()
    out = func(*args, **kwargs)
    return time.perf_counter() - t0, time.process_time() - c0, out


def baseline_subset(n_t: int, n_p: int, n_epochs: int, n_points: int, seed: int = 0):
    """(epoch indices, cell indices): `n_epochs` evenly spread over the day (both ends
    included), `n_points` cells drawn uniformly without replacement from all cells (sorted:
    lat-major, as the product walks them)."""
    idx = np.unique(np.linspace(0, n_t - 1, min(n_epochs, n_t)).round().astype(int))
    pts = np.sort(np.random.default_rng(seed).choice(n_p, size=min(n_points, n_p),
                                                     replace=False))
    return idx, pts


#: the two plain numpy geometry + DOP implementations timed: name -> (function, row label)
NUMPY_PATHS = {
    "lean": (lean_numpy_dop, "lean numpy (`lean_numpy_dop`: cosines, angles only where visible)"),
    "library": (numpy_geometry_dop, "library numpy (`visibility.evaluate` + `dop_of`)"),
}


class NumpyBaseline:
    """The plain numpy implementations on a subset of cells x epochs, timed, and their
    cross-checks against the product (kernel DOPs on the same subset, dataset statistics)."""

    def __init__(self, inputs, lat, lon, n_epochs, n_points, seed=0, block=12288):
        self.inputs, self.lat, self.lon, self.block = inputs, lat, lon, block
        self.n_t, self.n_p = inputs.sat_pos_me.shape[0], lat.size
        self.idx, self.pts = baseline_subset(self.n_t, self.n_p, n_epochs, n_points, seed)
        # the numpy statistics' input: the product kernel's DOPs of the subset's cells, all
        # epochs (its time is not counted; the statistics cost the same on numpy's DOPs)
        self.dop_full = surface_grid_dop(inputs.sat_pos_me, lat[self.pts], lon[self.pts],
                                         inputs.elevation_mask_rad, inputs.payload,
                                         inputs.receiver)
        self.geo, self.stats = {}, None

    @property
    def scale_geo(self) -> float:
        return self.n_t * self.n_p / (self.idx.size * self.pts.size)

    @property
    def scale_stats(self) -> float:
        return self.n_p / self.pts.size

    def run_geometry(self, name="library"):
        """(wall s, CPU s) of numpy geometry + DOP `name` (NUMPY_PATHS) on the subset."""
        inp = self.inputs
        w, c, self.geo[name] = timed(NUMPY_PATHS[name][0], inp.sat_pos_me[self.idx],
                                     inp.step_s, self.lat[self.pts], self.lon[self.pts],
                                     inp.elevation_mask_rad, inp.payload, inp.receiver,
                                     block=self.block)
        return w, c

    def run_statistics(self, pdop_max=6.0):
        """(wall s, CPU s) of the numpy statistics on the subset's cells, all epochs."""
        w, c, self.stats = timed(numpy_statistics, self.dop_full, self.inputs.step_s, pdop_max)
        return w, c

    def checks(self, stats_ref: dict, pdop_max=6.0) -> str:
        """Agreement of the last numpy runs with the product on the subset, as text."""
        inp = self.inputs
        ker = surface_grid_dop(inp.sat_pos_me[self.idx], self.lat[self.pts],
                               self.lon[self.pts], inp.elevation_mask_rad, inp.payload,
                               inp.receiver)
        text = [f"Cross-checks on the subset ({self.pts.size} cells x {self.idx.size} epochs) "
                "against the product's kernel (`surface_grid_dop`, float32 DOPs) on the same "
                "cells and epochs:"]
        for name, geo in self.geo.items():
            rel = {k: np.abs(geo[k] - ker[k]) / geo[k] for k in ("gdop", "pdop", "hdop", "vdop")}
            good = {k: float(np.nanmax(np.where(geo[k] <= pdop_max, r, np.nan)))
                    for k, r in rel.items()}
            i = int(np.nanargmax(rel["pdop"]))
            text.append(
                f"{name} numpy: satellites tracked identical at every pair: "
                f"{bool(np.array_equal(geo['n_tracked'], ker['n_tracked']))}; no-fix (NaN) "
                f"pattern identical: "
                f"{all(np.array_equal(np.isnan(geo[k]), np.isnan(ker[k])) for k in rel)}; max "
                f"relative difference where the DOP <= {pdop_max:g}: "
                + ", ".join(f"{k.upper()} {v:.2e}" for k, v in good.items())
                + f" (float32 rounding: <= 2^-24 = {2.0 ** -24:.2e}); largest over all fixes "
                f"{float(np.nanmax(rel['pdop'])):.1e} in PDOP, at a near-singular geometry "
                f"(PDOP {geo['pdop'].flat[i]:.3g}, {int(geo['n_tracked'].flat[i])} tracked).")
        d_stat = max(float(np.nanmax(np.abs(self.stats[k] - stats_ref[k][self.pts])))
                     for k in self.stats)
        text.append(f"Numpy statistics ({self.pts.size} cells x {self.n_t} epochs) vs the "
                    f"product's dataset at the same cells: max |difference| over every "
                    f"statistic (percentiles included) = {d_stat:.2g}.")
        return " ".join(text)

    def representativeness(self, ds) -> str:
        """Satellites tracked and fix share: globe (all cells equal, as the product's cost
        counts them), the subset, and an equator-only band for contrast."""
        geo = next(iter(self.geo.values()))
        miv = ds["mean_in_view"].values.ravel()
        fix = ds["fix_share"].values.ravel()
        lat_deg = np.degrees(self.lat)
        eq = np.abs(lat_deg) < 10.0
        return (f"Representativeness (the product's cost is per cell, so cells count equally): "
                f"mean satellites tracked per point-epoch, all 64,800 cells x 1441 epochs "
                f"{miv.mean():.3f}, the subset's cells x 1441 epochs "
                f"{miv[self.pts].mean():.3f}, the timed subset ({self.idx.size} epochs) "
                f"{float(geo['n_tracked'].mean()):.3f}, cells within 10 deg of the equator "
                f"{miv[eq].mean():.3f}; fix share {fix.mean():.4f} / {fix[self.pts].mean():.4f}"
                f" / {float(np.isfinite(geo['pdop']).mean()):.4f} / {fix[eq].mean():.4f}; "
                f"subset latitudes {lat_deg[self.pts].min():.1f} to "
                f"{lat_deg[self.pts].max():.1f} deg, mean |lat| "
                f"{np.abs(lat_deg[self.pts]).mean():.1f} deg (all cells 45.0).")


def band_costs(base: NumpyBaseline, bands=((0.0, 10.0), (40.0, 50.0), (80.0, 90.0)),
               n_cells=512, seed=1) -> str:
    """Sensitivity of the numpy cost to where the cells are: CPU ns per point-epoch of each
    numpy path on `n_cells` random cells of each |latitude| band, the baseline's epochs."""
    inp, lat_deg = base.inputs, np.abs(np.degrees(base.lat))
    rng = np.random.default_rng(seed)
    parts = []
    for lo, hi in bands:
        cells = np.sort(rng.choice(np.flatnonzero((lat_deg >= lo) & (lat_deg < hi)),
                                   size=n_cells, replace=False))
        pe = base.idx.size * cells.size
        cost = {}
        for name, (func, _) in NUMPY_PATHS.items():
            _, c, out = timed(func, inp.sat_pos_me[base.idx], inp.step_s, base.lat[cells],
                              base.lon[cells], inp.elevation_mask_rad, inp.payload,
                              inp.receiver, block=base.block)
            cost[name] = 1e9 * c / pe
        parts.append(f"|lat| {lo:g}-{hi:g} deg: " + ", ".join(
            f"{k} {v:.0f}" for k, v in cost.items())
            + f" ns (mean tracked {float(out['n_tracked'].mean()):.2f})")
    return (f"Numpy cost by latitude band (CPU ns per point-epoch, {n_cells} random cells x "
            f"{base.idx.size} epochs each, one run): " + "; ".join(parts) + ".")


def numpy_baseline(inputs, lat, lon, stats_ref, args, name="library"):
    """One numpy measurement for the other benches: (scaled wall s for 1441 epochs x all
    points, rows describing it, cross-check text)."""
    nb_ = NumpyBaseline(inputs, lat, lon, args.baseline_epochs, args.baseline_points,
                        getattr(args, "seed", 0))
    g_w, _ = nb_.run_geometry(name)
    s_w, _ = nb_.run_statistics()
    t_total = g_w * nb_.scale_geo + s_w * nb_.scale_stats
    rows = [
        (f"plain {NUMPY_PATHS[name][1]}: {nb_.idx.size} epochs x {nb_.pts.size} random "
         f"cells measured ({g_w:.2f} s), scaled x{nb_.scale_geo:.0f} by point-epochs",
         f"{g_w * nb_.scale_geo:.0f} s"),
        (f"plain numpy statistics: {nb_.n_t} epochs x {nb_.pts.size} cells measured "
         f"({s_w:.2f} s), scaled x{nb_.scale_stats:.1f} to {nb_.n_p} points",
         f"{s_w * nb_.scale_stats:.1f} s"),
        ("plain numpy total, global 1 deg day (scaled)", f"**{t_total:.0f} s**"),
    ]
    return t_total, rows, nb_.checks(stats_ref)


def fmt_runs(runs, i):
    return ", ".join(f"{r[i]:.2f}" for r in runs)


def product_stats(ds, n_p: int) -> dict:
    """The dataset's statistics as (P,) / (P, L) arrays in the grid's lat-major point order."""
    return {k: ds[k].values.reshape(n_p, -1).squeeze(-1)
            if k not in coverage_study.LIMIT_STATISTICS else ds[k].values.reshape(n_p, -1)
            for k in coverage_study.STATISTICS}


def plot_maps(ds):
    from lunanav.results.maps import plot_coverage_maps  # matplotlib: only when maps are timed

    with tempfile.TemporaryDirectory() as tmp:
        plot_coverage_maps(ds, Path(tmp))


def measure(args):
    """Interleaved runs: {path: [(wall s, CPU s), ...]} for the product, the maps, each numpy
    geometry path and the numpy statistics; the baseline object; the last dataset."""
    loaded = scenario_with("walker-24")
    coverage_study.run_coverage(loaded, grid_deg=30.0)  # warm-up: numba cache load or compile
    inputs = coverage_study.coverage_inputs(loaded)
    pts = coverage_study.latlon_grid(1.0).points()
    base = NumpyBaseline(inputs, pts.lat_rad, pts.lon_rad, args.baseline_epochs,
                         args.baseline_points, args.seed, args.numpy_block)
    runs = {k: [] for k in ("product", "maps", *NUMPY_PATHS, "statistics")}
    ds = None
    for _ in range(max(1, args.repeat)):
        ds = None  # free the previous dataset before the next run
        w, c, ds = timed(coverage_study.run_coverage, loaded, grid_deg=1.0)
        runs["product"].append((w, c))
        runs["maps"].append(timed(plot_maps, ds)[:2])
        for name in NUMPY_PATHS:
            runs[name].append(base.run_geometry(name))
        runs["statistics"].append(base.run_statistics())
        print("run (wall s, CPU s): " + ", ".join(f"{k} {v[-1][0]:.2f}, {v[-1][1]:.2f}"
                                                   for k, v in runs.items()), flush=True)
    return runs, base, ds, loaded


def ratio_rows(runs, base):
    best = {k: (min(r[0] for r in v), min(r[1] for r in v)) for k, v in runs.items()}
    pe = base.idx.size * base.pts.size

    def both(v):
        return f"wall {fmt_runs(v, 0)}; CPU {fmt_runs(v, 1)}"

    rows = [
        ("product: `run_coverage`, global 1 deg day (fused kernel, all statistics, sites, "
         f"dataset) ({both(runs['product'])} s)",
         f"**CPU {best['product'][1]:.2f} s**, wall {best['product'][0]:.2f} s"),
        (f"two maps, `plot_coverage_maps` ({both(runs['maps'])} s)",
         f"CPU {best['maps'][1]:.2f} s, wall {best['maps'][0]:.2f} s"),
        (f"plain numpy statistics, {base.n_t} epochs x {base.pts.size} cells "
         f"({both(runs['statistics'])} s), scaled x{base.scale_stats:.1f} to {base.n_p} cells",
         f"CPU {best['statistics'][1] * base.scale_stats:.1f} s, wall "
         f"{best['statistics'][0] * base.scale_stats:.1f} s"),
    ]
    with_maps = [best["product"][i] + best["maps"][i] for i in (0, 1)]
    for name, (_, label) in NUMPY_PATHS.items():
        b = best[name]
        tot = [b[i] * base.scale_geo + best["statistics"][i] * base.scale_stats for i in (0, 1)]
        rows += [
            (f"plain {label} geometry + DOP, {base.idx.size} epochs x {base.pts.size} random "
             f"cells = {pe} point-epochs ({both(runs[name])} s), scaled x{base.scale_geo:.1f} "
             f"to {base.n_p} x {base.n_t}",
             f"CPU {b[1] * base.scale_geo:.0f} s, wall {b[0] * base.scale_geo:.0f} s "
             f"({1e9 * b[1] / pe:.0f} ns CPU per point-epoch)"),
            (f"{name} numpy total (geometry + DOP + statistics), global 1 deg day (scaled)",
             f"CPU {tot[1]:.0f} s, wall {tot[0]:.0f} s"),
            (f"**ratio, {name} numpy / product** (no maps; with the two maps)",
             f"**CPU {tot[1] / best['product'][1]:.0f}x**, wall "
             f"{tot[0] / best['product'][0]:.0f}x; with maps CPU "
             f"{tot[1] / with_maps[1]:.0f}x, wall {tot[0] / with_maps[0]:.0f}x"),
        ]
    return rows


def cap_rows(loaded, repeat):
    runs = [timed(coverage_study.run_coverage, loaded, grid_deg=0.1, lat_max=-80.0)[:2]
            for _ in range(max(1, repeat))]
    return [(f"product, 0.1 deg south cap (lat <= -80, 360,000 cells) day (wall "
             f"{fmt_runs(runs, 0)}; CPU {fmt_runs(runs, 1)} s)",
             f"CPU {min(r[1] for r in runs):.1f} s, wall {min(r[0] for r in runs):.1f} s")]


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=3,
                    help="interleaved runs of each path, best reported (default 3)")
    ap.add_argument("--baseline-epochs", type=int, default=96,
                    help="numpy geometry: epochs evenly spread over the day (default 96)")
    ap.add_argument("--baseline-points", type=int, default=2048,
                    help="numpy baseline: random grid cells (default 2048)")
    ap.add_argument("--numpy-block", type=int, default=12288,
                    help="numpy geometry: point-epochs per vectorised call (default 12288)")
    ap.add_argument("--seed", type=int, default=0, help="seed of the random cells")
    ap.add_argument("--cap", action="store_true",
                    help="also time the 0.1 deg south-polar cap day (product path)")
    ap.add_argument("--cap-repeat", type=int, default=1, help="cap runs with --cap")
    ap.add_argument("--write-doc", action="store_true", help=f"write {DOC.name}")
    args = ap.parse_args(argv)
    load0 = os.getloadavg()[0]

    runs, base, ds, loaded = measure(args)
    rows = ratio_rows(runs, base)
    notes = [base.checks(product_stats(ds, base.n_p)), "", base.representativeness(ds), "",
             band_costs(base)]
    if args.cap:
        ds = None
        rows += cap_rows(loaded, args.cap_repeat)
    from perfdoc import machine_header

    rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
    header = machine_header("bench_coverage_global.py", argv or sys.argv[1:], load0)
    text = "\n".join([header.replace("`.venv/bin/python", "`PYTHONPATH=src .venv/bin/python"),
                      "", "| step | best |", "|---|---|", *[f"| {a} | {b} |" for a, b in rows],
                      "", *notes, "", f"Peak resident memory of the bench process: {rss:.0f} MB."])
    print(text)
    if args.write_doc:
        write_doc(text)


def write_doc(text: str) -> None:
    """Replace this benchmark's section of docs/performance_coverage.md."""
    from perfdoc import write_section

    write_section(START, END, f"{START}\n{text}\n{END}", DOC)


if __name__ == "__main__":
    main()
