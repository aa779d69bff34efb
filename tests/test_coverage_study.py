"""run_coverage against a brute-force computation (visibility.evaluate + dop.compute_dop in
MOON_ICRF, statistics in plain Python), chunking, dataset layout, physical checks, maps."""

from __future__ import annotations

import math
import tomllib

import numpy as np
import pytest

from lunanav.core.constants import R_MOON_M
from lunanav.core.frames import enu_axes, rotation_to_icrf
from lunanav.geometry.dop import compute_dop
from lunanav.geometry.grids import MOON_AREA_M2, SITES, polar_cap
from lunanav.results.maps import south_polar_stereographic
from lunanav.scenario.build import build_payload, build_receiver
from lunanav.scenario.load import validate_scenario_dict
from lunanav.scenario.run import compute_states
from lunanav.signal.grid_statistics import DOP_LIMITS
from lunanav.signal.visibility import evaluate, local_los
from lunanav.studies import coverage as coverage_study
from lunanav.studies.coverage import (
    CHUNK_BYTES,
    STATISTICS,
    coverage_inputs,
    default_chunk_points,
    point_statistics,
    run_coverage,
    run_coverage_points,
    summary,
)

SCENARIO = """
[scenario]
name = "cov-{preset}"
start = "2026-06-11T15:00:00 UTC"
duration_s = {duration}
step_s = {step}

[constellation]
preset = "{preset}"

[payload]
eirp_dbw = 11.5
beam_half_angle_deg = 30.0
frequency_hz = 2.491e9
chip_rate_hz = 10.23e6

[receiver]
noise_figure_db = 1.0
antenna_noise_temperature_k = 150.0
tracking_threshold_dbhz = 30.0
acquisition_threshold_dbhz = 30.0
elevation_mask_deg = 5.0

[[users]]
name = "south-pole"
kind = "surface"
lat_deg = -89.5
lon_deg = 0.0
"""


def scenario(preset="lcns-5", duration=7200, step=300):
    text = SCENARIO.format(preset=preset, duration=duration, step=step)
    return validate_scenario_dict(tomllib.loads(text), file=f"<{preset}>", text=text)


def brute_force(loaded, lat_deg, lon_deg, pdop_max):
    """Surface users at (lat, lon) in MOON_ICRF through evaluate + compute_dop, then each
    statistic by its definition, point by point in plain Python."""
    states = compute_states(loaded)
    R, dR = rotation_to_icrf("MOON_ME", states.epochs)  # r_icrf = R r_me
    lat, lon = np.radians(lat_deg), np.radians(lon_deg)
    axes_me = enu_axes(lat, lon)  # (P, 3, 3) rows E, N, U
    r_me = R_MOON_M * axes_me[:, 2, :]
    pos = np.einsum("tij,pj->tpi", R, r_me)
    vel = np.einsum("tij,pj->tpi", dR, r_me)
    axes = np.einsum("tij,pkj->tpki", R, axes_me)  # rows rotated into MOON_ICRF
    mask = np.full(lat.size, math.radians(loaded.model.receiver.elevation_mask_deg))
    vis = evaluate(states.sat_pos_m, states.sat_vel_mps, pos, vel, axes, mask,
                   build_payload(loaded), build_receiver(loaded))
    dop = compute_dop(local_los(vis.los_unit, axes), vis.tracked)
    step = loaded.model.scenario.step_s
    out = {k: [] for k in STATISTICS}
    n_t = len(states.epochs)
    for p in range(lat.size):
        pd = [float(x) for x in dop.pdop[:, p]]
        ok = [math.isfinite(x) and x <= pdop_max for x in pd]
        longest = run = 0
        for flag in ok:
            run = 0 if flag else run + 1
            longest = max(longest, run)
        out["availability"].append(sum(ok) / n_t)
        out["max_outage_s"].append(min(longest, n_t - 1) * step)  # capped at the span
        fixes = [t for t in range(n_t) if math.isfinite(pd[t])]
        for key in ("pdop", "gdop", "hdop", "vdop"):
            vals = getattr(dop, key)[fixes, p]
            for q in (50, 95):
                out[f"{key}_p{q}"].append(np.percentile(vals, q) if fixes else math.nan)
        out["fix_share"].append(len(fixes) / n_t)
        n = [int(x) for x in dop.n_tracked[:, p]]
        out["mean_in_view"].append(sum(n) / n_t)
        out["min_in_view"].append(min(n))
        for key in ("gdop", "pdop", "hdop", "vdop"):  # mean over the fixes
            vals = [float(getattr(dop, key)[t, p]) for t in fixes]
            out[f"{key}_mean"].append(sum(vals) / len(vals) if vals else math.nan)
        for key in ("gdop", "pdop"):  # share of all epochs with a fix and DOP <= limit
            vals = [float(getattr(dop, key)[t, p]) for t in fixes]
            out[f"{key}_below_share"].append([sum(v <= lim for v in vals) / n_t
                                              for lim in DOP_LIMITS])
    return {k: np.array(v, dtype=float) for k, v in out.items()}


@pytest.fixture(scope="module")
def lcns_30deg():
    # 6 h at 10 min (37 epochs): from 15:00 UTC the first 2 h have no PDOP <= 6 anywhere
    loaded = scenario(duration=21600, step=600)
    return loaded, run_coverage(loaded, 30.0, 6.0)


@pytest.mark.parametrize("pdop_max", [6.0, 20.0])
def test_matches_brute_force_on_a_30_degree_grid(lcns_30deg, pdop_max):
    loaded, ds = lcns_30deg
    if pdop_max != 6.0:
        ds = run_coverage(loaded, 30.0, pdop_max, sites={})
    lat2, lon2 = np.meshgrid(ds["lat"].values, ds["lon"].values, indexing="ij")
    ref = brute_force(loaded, lat2.ravel(), lon2.ravel(), pdop_max)
    got = {k: ds[k].values.ravel() for k in STATISTICS}
    # the comparison means something: partial availability, outages, fixes and no fixes
    av = ref["availability"]
    assert np.sum((av > 0) & (av < 1)) >= 5 and np.sum(av == 0) >= 10
    assert np.sum(np.isfinite(ref["pdop_p95"])) >= 10
    # exact: availability and longest outage (same decisions), number in view
    np.testing.assert_array_equal(got["availability"], av)
    np.testing.assert_array_equal(got["max_outage_s"], ref["max_outage_s"])
    np.testing.assert_array_equal(got["fix_share"], ref["fix_share"])
    np.testing.assert_array_equal(got["min_in_view"], ref["min_in_view"])
    np.testing.assert_allclose(got["mean_in_view"], ref["mean_in_view"], rtol=0, atol=1e-12)
    # DOP percentiles within 1e-3 (float32 kernel outputs), NaN where never a fix
    for key in ("pdop_p50", "pdop_p95", "gdop_p50", "gdop_p95", "hdop_p50", "hdop_p95",
                "vdop_p50", "vdop_p95"):
        np.testing.assert_array_equal(np.isnan(got[key]), np.isnan(ref[key]), err_msg=key)
        ok = np.isfinite(ref[key])
        np.testing.assert_allclose(got[key][ok], ref[key][ok], rtol=0, atol=1e-3, err_msg=key)
    # mean DOPs over the fixes: within 1e-3 (float32 kernel DOPs); shares below each limit
    # exact (the same decisions), and non-trivial
    for key in ("gdop_mean", "pdop_mean", "hdop_mean", "vdop_mean"):
        np.testing.assert_array_equal(np.isnan(got[key]), np.isnan(ref[key]), err_msg=key)
        ok = np.isfinite(ref[key])
        np.testing.assert_allclose(got[key][ok], ref[key][ok], rtol=1e-6, atol=1e-3, err_msg=key)
    for key in ("gdop_below_share", "pdop_below_share"):
        np.testing.assert_array_equal(ds[key].values.reshape(-1, len(DOP_LIMITS)), ref[key],
                                      err_msg=key)
    share5 = ref["gdop_below_share"][:, DOP_LIMITS.index(5.0)]
    assert np.sum((share5 > 0) & (share5 < 1)) >= 3


def test_sites_match_brute_force(lcns_30deg):
    loaded, ds = lcns_30deg
    names = list(ds["site"].values)
    # every named site, then the scenario's own surface user (89.5 S, not the pole itself)
    assert names == [*SITES, "south-pole (scenario)"]
    assert ds["site_lat"].values[-1] == -89.5
    ref = brute_force(loaded, ds["site_lat"].values, ds["site_lon"].values, 6.0)
    np.testing.assert_array_equal(ds["site_availability"].values, ref["availability"])
    np.testing.assert_array_equal(ds["site_max_outage_s"].values, ref["max_outage_s"])
    ok = np.isfinite(ref["pdop_p95"])
    assert ok[names.index("south-pole")] and not ok[names.index("marius-hills")]
    np.testing.assert_allclose(ds["site_pdop_p95"].values[ok], ref["pdop_p95"][ok], atol=1e-3)


def test_dataset_layout_and_settings(lcns_30deg):
    _, ds = lcns_30deg
    assert ds["availability"].dims == ("lat", "lon") and ds["availability"].shape == (6, 12)
    np.testing.assert_allclose(ds["lat"].values, [-75, -45, -15, 15, 45, 75])
    np.testing.assert_allclose(ds["lon"].values, np.arange(-165, 180, 30))
    np.testing.assert_allclose(ds["lat_bounds"].values[0], [-90, -60])
    assert ds["cell_area_m2"].sum() == pytest.approx(MOON_AREA_M2, rel=1e-12)
    for key in ("availability", "max_outage_s", "pdop_p50", "pdop_p95", "mean_in_view"):
        assert key in ds and "units" in ds[key].attrs
    assert ds["max_outage_s"].attrs["units"] == "s"
    a = ds.attrs
    assert (a["n_epochs"], a["step_s"], a["pdop_max"]) == (37, 600.0, 6.0)
    assert (a["elevation_mask_deg"], a["tracking_threshold_dbhz"]) == (5.0, 30.0)
    assert a["n_satellites"] == 5 and a["constellation"].startswith("LCNS-1")
    assert a["start_utc"].startswith("2026-06-11T15:00:00") and a["grid_deg"] == 30.0
    assert a["receiver_noise_figure_db"] == 1.0 and a["payload_eirp_dbw"] == 11.5
    # the link-budget terms that are lunanav's assumptions, named as in results.nc
    assert a["assumption_other_losses_db"].startswith("1 dB (not in the ESA seed's Table 2")
    assert a["assumption_rx_antenna_gain_dbi"].startswith("+5 dBi at zenith, -5 dBi at the horizon")
    # 150 + 290 (10^0.1 - 1)
    assert "T_sys = 225.1 K" in a["assumption_antenna_noise_temperature_k"]
    assert "Table 2" in a["link_budget_seed_terms"]
    # a never-available point's outage is the whole span ((T - 1) x step)
    assert ds["max_outage_s"].max() == 36 * 600.0


def test_chunking_changes_nothing_and_bounds_memory(monkeypatch):
    loaded = scenario(duration=3600, step=600)
    inputs = coverage_inputs(loaded)
    rng = np.random.default_rng(5)
    lat, lon = np.arcsin(rng.uniform(-1, 1, 97)), rng.uniform(-np.pi, np.pi, 97)
    whole = point_statistics(inputs, lat, lon, 6.0)
    sizes = []
    real = coverage_study.surface_grid_statistics

    def spy(sat, la, lo, *args, **kw):
        sizes.append(la.size)
        return real(sat, la, lo, *args, **kw)

    monkeypatch.setattr(coverage_study, "surface_grid_statistics", spy)
    parts = point_statistics(inputs, lat, lon, 6.0, chunk_points=16)
    assert sizes == [16] * 6 + [1]
    for key in STATISTICS:
        np.testing.assert_array_equal(parts[key], whole[key], err_msg=key)
    # without the GDOP/HDOP/VDOP percentiles: the rest unchanged
    core = point_statistics(inputs, lat, lon, 6.0, dop_percentiles=False)
    extra = {f"{k}dop_p{q}" for k in "ghv" for q in (50, 95)}
    assert set(core) == set(STATISTICS) - extra and len(extra) == 6
    for key in core:
        np.testing.assert_array_equal(core[key], whole[key], err_msg=key)
    # default chunk: the (T, chunk) outputs (21 bytes each) stay within CHUNK_BYTES
    for n_t in (25, 1441, 86401):
        c = default_chunk_points(n_t, 64800)
        assert 21 * n_t * c <= max(CHUNK_BYTES, 21 * n_t * 128) and c % 128 == 0 or c == 64800
    assert default_chunk_points(1441, 100) == 100


def test_run_coverage_rejects_bad_input():
    loaded = scenario(duration=600, step=300)
    for bad in (0.0, -1.0, 200.0):
        with pytest.raises(ValueError, match="step_deg"):
            run_coverage(loaded, bad)
    with pytest.raises(ValueError, match="pdop_max"):
        run_coverage(loaded, 30.0, 0.0)


def test_lcns5_favours_the_south():
    """LCNS ELFO apoapsides dwell over the south: south cap (lat <= -80) availability is
    higher than the north cap's (measured one day at 10 min, PDOP <= 6: 0.29 vs 0.00)."""
    loaded = scenario(duration=86400, step=600)
    inputs = coverage_inputs(loaded)
    south = run_coverage_points(loaded, polar_cap(-80.0, 60.0, "south"), inputs=inputs)
    north = run_coverage_points(loaded, polar_cap(80.0, 60.0, "north"), inputs=inputs)
    a_s = coverage_study.area_weighted(south, "availability")
    a_n = coverage_study.area_weighted(north, "availability")
    assert a_s > a_n + 0.2 and 0.2 < a_s < 0.4 and a_n < 0.01
    assert south["mean_in_view"].min() > north["mean_in_view"].max()
    assert south.attrs["grid"] == "south-cap" and south["availability"].dims == ("point",)


def test_walker24_near_global_availability():
    """24/3/1 polar Walker at 2 R_moon altitude: measured (one day at 10 min, 10 deg grid,
    PDOP <= 6) area-weighted mean availability 0.980, >= 0.9 on 90.0 % of the area, median
    PDOP p95 2.30, 7.06 satellites in view on average; the poles always covered (Pereira &
    Selva: > 98 % global GDOP <= 6 availability for such designs)."""
    loaded = scenario("walker-24", duration=86400, step=600)
    ds = run_coverage(loaded, 10.0, 6.0)
    s = summary(ds)
    assert s["mean_availability"] > 0.97 and s["area_share_good"] > 0.85
    assert s["cap_mean_availability"] > 0.99 and s["median_pdop_p95"] < 3.0
    assert 6.5 < coverage_study.area_weighted(ds, "mean_in_view") < 8.0
    assert ds.sel(site="south-pole")["site_availability"] > 0.99
    assert ds.sel(site="marius-hills")["site_availability"] > 0.9


def test_summary_on_a_region_without_the_cap():
    loaded = scenario(duration=1200, step=600)
    ds = run_coverage(loaded, 15.0, 6.0, lat_min=0.0, lat_max=30.0, lon_min=-60, lon_max=0,
                      sites={})
    s = summary(ds)
    assert "site" not in ds.dims and "sites" not in s
    assert ds["availability"].shape == (2, 4) and s["cap_cells"] == 0
    assert math.isnan(s["cap_mean_availability"])
    assert s["grid_area_m2"] == pytest.approx(
        R_MOON_M**2 * math.radians(60.0) * 0.5, rel=1e-12)  # R^2 dlon (sin 30 - sin 0)


def test_south_polar_stereographic_formula():
    x, y = south_polar_stereographic(-math.pi / 2, 0.3)
    assert x == pytest.approx(0.0, abs=1e-9) and y == pytest.approx(0.0, abs=1e-9)
    # rho = 2 R tan(theta / 2), theta = 30 deg from the pole at lat -60; 90 E to the right
    rho = 2.0 * R_MOON_M * math.tan(math.radians(15.0)) / 1e3
    x, y = south_polar_stereographic(math.radians(-60.0), math.radians(90.0))
    assert x == pytest.approx(rho, rel=1e-12) and y == pytest.approx(0.0, abs=1e-9)
    x, y = south_polar_stereographic(math.radians(-60.0), 0.0)  # 0 deg meridian up
    assert x == pytest.approx(0.0, abs=1e-9) and y == pytest.approx(rho, rel=1e-12)
    # conformal: near the pole scale ~ 1 (distances on the sphere = map distances)
    x, y = south_polar_stereographic(math.radians(-89.0), math.radians(45.0))
    assert math.hypot(x, y) == pytest.approx(R_MOON_M * math.radians(1.0) / 1e3, rel=1e-4)


def test_maps_written_for_global_and_regional_grids(lcns_30deg, tmp_path):
    from lunanav.results.maps import plot_coverage_maps, plot_south_polar_map

    _, ds = lcns_30deg
    paths = plot_coverage_maps(ds, tmp_path / "g")
    assert sorted(p.name for p in paths) == sorted(
        f"{v}_{k}.png" for v in ("availability", "pdop_p95") for k in ("global", "south_polar"))
    assert all(p.read_bytes()[:4] == b"\x89PNG" for p in paths)
    loaded = scenario(duration=1200, step=600)
    north = run_coverage(loaded, 15.0, 6.0, lat_min=0.0, lat_max=90.0, lon_min=0.0,
                         lon_max=360.0, sites={})
    assert [p.name for p in plot_coverage_maps(north, tmp_path / "n")] == [
        "availability_global.png", "pdop_p95_global.png"]  # no southern cells: no polar map
    with pytest.raises(ValueError, match="no cells south"):
        plot_south_polar_map(north, "availability", tmp_path / "x.png")
