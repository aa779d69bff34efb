"""The fused kernel (lunanav.signal.coverage_fused.surface_grid_statistics) against the two-step
path it replaces, one_pass_statistics(surface_grid_dop(...)), bit for bit: random constellations
(satellites low and far, both hemispheres), several work-item and sub-block sizes, points with
no fix, dop_percentiles both ways, other DOP limits, a shell height; and run_coverage /
run_coverage_points end to end against the two-step path swapped in."""

import math

import numpy as np
import pytest

from lunanav.scenario.load import load_scenario
from lunanav.signal.antenna import TransmitBeam
from lunanav.signal.coverage_fused import (
    surface_grid_statistics,
    surface_grid_statistics_terrain,
)
from lunanav.signal.coverage_kernel import surface_grid_dop
from lunanav.signal.coverage_statistics import DOP_LIMITS, one_pass_statistics
from lunanav.signal.coverage_terrain_kernel import surface_grid_dop_terrain
from lunanav.signal.linkbudget import Payload, Receiver
from lunanav.studies import coverage as coverage_study

PAYLOAD = Payload(11.5, TransmitBeam(math.radians(30.0), 0.0), 2.491e9, 10.23e6)
RECEIVER = Receiver(1.0, 100.0, 30.0, 30.0)


def two_step(sat, lat, lon, mask, payload, receiver, step_s, pdop_max, dop_percentiles=True,
             dop_limits=DOP_LIMITS, height_m=0.0, chunk=128, stats_chunk=64):
    """Today's path: the (T, P) DOP arrays, then their statistics."""
    dop = surface_grid_dop(sat, lat, lon, mask, payload, receiver, chunk=chunk,
                           height_m=height_m)
    return one_pass_statistics(dop, step_s, pdop_max, dop_percentiles, dop_limits,
                               chunk=stats_chunk)


def constellation(seed, n_t=50, n_s=10, n_p=300, r_lo=2500e3, r_hi=12000e3):
    """Random satellites over the northern hemisphere (the far south never has a fix)."""
    rng = np.random.default_rng(seed)
    r = rng.uniform(r_lo, r_hi, size=(n_t, n_s, 1))
    v = rng.normal(size=(n_t, n_s, 3))
    v[..., 2] = np.abs(v[..., 2]) + 0.3
    sat = r * v / np.linalg.norm(v, axis=-1, keepdims=True)
    lat, lon = np.arcsin(rng.uniform(-1, 1, n_p)), rng.uniform(-np.pi, np.pi, n_p)
    return sat, lat, lon


def assert_identical(got, want):
    assert list(got) == list(want)  # same keys, same order
    for key, val in want.items():
        assert got[key].dtype == val.dtype and got[key].shape == val.shape, key
        np.testing.assert_array_equal(got[key], val, err_msg=key)  # bit-equal, NaN at NaN


@pytest.mark.parametrize("seed", [1, 2, 3])
@pytest.mark.parametrize("chunk,stats_chunk", [(1, 1), (7, 3), (128, 64), (50, 64), (1000, 17)])
def test_fused_equals_two_step(seed, chunk, stats_chunk):
    sat, lat, lon = constellation(seed)
    mask = math.radians(5.0)
    want = two_step(sat, lat, lon, mask, PAYLOAD, RECEIVER, 30.0, 6.0)
    # partial cover: some points never with a fix, others part of the time
    fix_share = want["fix_share"]
    assert (fix_share == 0.0).any() and ((fix_share > 0.0) & (fix_share < 1.0)).any()
    assert np.isnan(want["pdop_p50"]).any() and np.isnan(want["gdop_mean"]).any()
    for pct in (True, False):
        got = surface_grid_statistics(sat, lat, lon, mask, PAYLOAD, RECEIVER, 30.0, 6.0, pct,
                                      chunk=chunk, stats_chunk=stats_chunk)
        assert_identical(got, two_step(sat, lat, lon, mask, PAYLOAD, RECEIVER, 30.0, 6.0, pct))


def test_fused_equals_two_step_other_settings():
    """Per-point masks (one negative: the occultation branch), other limits and pdop_max, a
    shell height, a wide beam, far satellites."""
    sat, lat, lon = constellation(7, n_t=40, n_s=14, n_p=200, r_lo=3000e3, r_hi=60000e3)
    mask = np.radians(np.linspace(-2.0, 15.0, lat.size))
    wide = Payload(11.5, TransmitBeam(math.radians(80.0), 0.0), 2.491e9, 10.23e6)
    for payload, height_m, limits, pdop_max in ((PAYLOAD, 0.0, (1.5, 4.0), 2.5),
                                                (wide, 20e3, DOP_LIMITS, 6.0)):
        m = np.maximum(mask, 0.0) if height_m else mask
        want = two_step(sat, lat, lon, m, payload, RECEIVER, 10.0, pdop_max, True, limits,
                        height_m)
        got = surface_grid_statistics(sat, lat, lon, m, payload, RECEIVER, 10.0, pdop_max,
                                      True, limits, height_m, chunk=33, stats_chunk=8)
        assert_identical(got, want)


def test_fused_edge_cases_and_errors():
    sat, lat, lon = constellation(4, n_t=3, n_p=5)
    one = surface_grid_statistics(sat[:1], lat, lon, 0.1, PAYLOAD, RECEIVER, 60.0, 6.0)
    assert_identical(one, two_step(sat[:1], lat, lon, 0.1, PAYLOAD, RECEIVER, 60.0, 6.0))
    empty = surface_grid_statistics(sat, lat[:0], lon[:0], 0.1, PAYLOAD, RECEIVER, 60.0, 6.0)
    assert all(v.shape[0] == 0 for v in empty.values())
    for kw, msg in (({"step_s": 0.0}, "step_s"), ({"pdop_max": float("nan")}, "pdop_max"),
                    ({"dop_limits": (0.0,)}, "DOP limits"), ({"chunk": 0}, "chunk"),
                    ({"stats_chunk": 0}, "chunk")):
        args = {"step_s": 60.0, "pdop_max": 6.0, **kw}
        with pytest.raises(ValueError, match=msg):
            surface_grid_statistics(sat, lat, lon, 0.1, PAYLOAD, RECEIVER, **args)
    with pytest.raises(ValueError, match="no epochs"):
        surface_grid_statistics(sat[:0], lat, lon, 0.1, PAYLOAD, RECEIVER, 60.0, 6.0)
    with pytest.raises(ValueError, match="127"):
        surface_grid_statistics(np.ones((1, 128, 3)), lat, lon, 0.1, PAYLOAD, RECEIVER, 60.0,
                                6.0)


def _two_step_study(sat, lat, lon, mask, payload, receiver, step_s, pdop_max,
                    dop_percentiles=True, dop_limits=DOP_LIMITS, height_m=0.0):
    return two_step(sat, lat, lon, mask, payload, receiver, step_s, pdop_max, dop_percentiles,
                    dop_limits, height_m)


@pytest.mark.parametrize("dop_percentiles", [True, False])
def test_run_coverage_unchanged_by_fusion(monkeypatch, dop_percentiles):
    """run_coverage's dataset (every variable, attrs) with the fused kernel equals the one with
    today's two-step path swapped in."""
    loaded = load_scenario("lcns-south-pole")
    inputs = coverage_study.coverage_inputs(loaded)
    kw = {"grid_deg": 15.0, "chunk_points": 50, "inputs": inputs,
          "dop_percentiles": dop_percentiles}
    got = coverage_study.run_coverage(loaded, **kw)
    monkeypatch.setattr(coverage_study, "surface_grid_statistics", _two_step_study)
    want = coverage_study.run_coverage(loaded, **kw)
    assert list(got.data_vars) == list(want.data_vars)
    assert all(np.array_equal(got.attrs[k], v) for k, v in want.attrs.items())
    for key in want.data_vars:
        assert got[key].dtype == want[key].dtype, key
        np.testing.assert_array_equal(got[key].values, want[key].values, err_msg=key)
    assert 0.0 < float(got["availability"].mean()) < 1.0  # a case with outages


@pytest.mark.parametrize("chunk,stats_chunk", [(1, 1), (7, 3), (128, 64), (1000, 17)])
def test_fused_terrain_equals_two_step(chunk, stats_chunk):
    """The terrain variant against one_pass_statistics(surface_grid_dop_terrain(...))."""
    sat, lat, lon = constellation(9, n_t=30, n_s=10, n_p=150)
    rng = np.random.default_rng(9)
    az = 2 * np.pi * np.arange(36) / 36
    hz = np.radians(rng.uniform(0, 8, (lat.size, 1))
                    + 10 * np.sin(2 * az + rng.uniform(0, 6, (lat.size, 1))) ** 2)
    for mask_deg, pct in ((5.0, True), (-1.0, False)):
        mask = math.radians(mask_deg)
        dop = surface_grid_dop_terrain(sat, lat, lon, mask, hz, PAYLOAD, RECEIVER)
        want = one_pass_statistics(dop, 30.0, 6.0, pct)
        assert (want["fix_share"] == 0.0).any() and (want["fix_share"] > 0.0).any()
        got = surface_grid_statistics_terrain(sat, lat, lon, mask, hz, PAYLOAD, RECEIVER, 30.0,
                                              6.0, pct, chunk=chunk, stats_chunk=stats_chunk)
        assert_identical(got, want)
    empty = surface_grid_statistics_terrain(sat, lat[:0], lon[:0], 0.1, hz[:0], PAYLOAD,
                                            RECEIVER, 30.0, 6.0)
    assert all(v.shape[0] == 0 for v in empty.values())
    with pytest.raises(ValueError, match="horizon_rad"):
        surface_grid_statistics_terrain(sat, lat, lon, 0.1, hz[:3], PAYLOAD, RECEIVER, 30.0, 6.0)


def test_run_coverage_with_terrain_unchanged_by_fusion(monkeypatch):
    """run_coverage(..., terrain=...) with the fused terrain path equals the two steps."""
    from lunanav.studies.coverage_terrain import coverage_terrain

    loaded = load_scenario("lcns-south-pole")
    inputs = coverage_study.coverage_inputs(loaded)
    kw = {"grid_deg": 5.0, "lat_max": -80.0, "inputs": inputs, "chunk_points": 40,
          "terrain": coverage_terrain(loaded)}
    got = coverage_study.run_coverage(loaded, **kw)

    def two_step_terrain(sat, lat, lon, mask, horizon, payload, receiver, step_s, pdop_max,
                         dop_percentiles=True, dop_limits=DOP_LIMITS):
        dop = surface_grid_dop_terrain(sat, lat, lon, mask, horizon, payload, receiver)
        return one_pass_statistics(dop, step_s, pdop_max, dop_percentiles, dop_limits)

    monkeypatch.setattr(coverage_study, "surface_grid_statistics_terrain", two_step_terrain)
    want = coverage_study.run_coverage(loaded, **kw)
    assert list(got.data_vars) == list(want.data_vars)
    for key in want.data_vars:
        assert got[key].dtype == want[key].dtype, key
        np.testing.assert_array_equal(got[key].values, want[key].values, err_msg=key)
