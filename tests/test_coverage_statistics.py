"""one_pass_statistics against the multi-pass statistics (grid_statistics.multi_pass_statistics),
numpy.percentile, hand-computed columns and a plain-Python brute force, and run_coverage end to
end with the multi-pass statistics swapped in."""

import math
import tomllib

import numpy as np
import pytest

from lunanav.scenario.load import validate_scenario_dict
from lunanav.signal import coverage_kernel as coverage
from lunanav.signal import grid_statistics
from lunanav.signal.antenna import TransmitBeam
from lunanav.signal.coverage_statistics import DOP_LIMITS, one_pass_statistics
from lunanav.signal.linkbudget import Payload, Receiver
from lunanav.studies import coverage as coverage_study

PAYLOAD = Payload(11.5, TransmitBeam(math.radians(30.0), 0.0), 2.491e9, 10.23e6)
RECEIVER = Receiver(1.0, 100.0, 30.0, 30.0)
DOPS = ("gdop", "pdop", "hdop", "vdop")


def grid_output(seed, n_t=60, n_s=12, n_p=150, mask_deg=5.0):
    """surface_grid_dop on random satellites (2500..12000 km radius) and random points."""
    rng = np.random.default_rng(seed)
    r = rng.uniform(2500e3, 12000e3, size=(n_t, n_s, 1))
    v = rng.normal(size=(n_t, n_s, 3))
    sat = r * v / np.linalg.norm(v, axis=-1, keepdims=True)
    lat, lon = np.arcsin(rng.uniform(-1, 1, n_p)), rng.uniform(-np.pi, np.pi, n_p)
    return coverage.surface_grid_dop(sat, lat, lon, math.radians(mask_deg), PAYLOAD, RECEIVER)


def assert_identical(got, want):
    assert list(got) == list(want)  # same keys, same order
    for key, val in want.items():
        assert got[key].dtype == val.dtype and got[key].shape == val.shape, key
        np.testing.assert_array_equal(got[key], val, err_msg=key)  # bit-equal, NaN at NaN


@pytest.mark.parametrize("dop_percentiles", [True, False])
@pytest.mark.parametrize("chunk", [1, 7, 64, 1000])
def test_equals_todays_chunk_statistics(dop_percentiles, chunk):
    out = grid_output(3)
    for key in (*DOPS, "tdop"):  # points 0 and 1 never have a fix
        out[key][:, :2] = np.nan
    out["n_tracked"][:, :2] = np.minimum(out["n_tracked"][:, :2], 3)
    fix = np.isfinite(out["pdop"])
    assert 0.2 < fix.mean() < 0.9 and fix.all(0).sum() < 140  # partial cover
    for pdop_max, limits in ((6.0, DOP_LIMITS), (2.5, (1.5, 4.0))):
        want = grid_statistics.multi_pass_statistics(out, 30.0, pdop_max, dop_percentiles, limits)
        got = one_pass_statistics(out, 30.0, pdop_max, dop_percentiles, limits, chunk=chunk)
        assert_identical(got, want)


def test_percentiles_equal_numpy_linear_with_ties_nans_and_short_columns():
    rng = np.random.default_rng(11)
    n_t, n_p = 97, 40
    vals = rng.lognormal(0.7, 0.6, (n_t, n_p))
    vals[:, :10] = np.round(vals[:, :10])  # heavy ties
    vals[rng.uniform(size=vals.shape) < 0.3] = np.nan
    vals[:, 10] = np.nan  # no fix
    vals[1:, 11] = np.nan  # one fix
    vals[2:, 12] = np.nan  # two fixes
    vals[:, 13] = 2.0  # all equal
    vals[:, 14] = np.abs(vals[:, 14]) * np.where(np.arange(n_t) % 3 == 0, -1.0, 1.0)  # sign
    vals[0, 15] = -0.0
    for v in (vals.astype(np.float32), (1e3 * vals).astype(np.float32)):
        dop = {k: v for k in DOPS} | {"n_tracked": np.where(np.isnan(v), 3, 6).astype(np.int8)}
        st = one_pass_statistics(dop, 60.0, 6.0, chunk=9)
        for p in range(n_p):
            col = v[:, p][np.isfinite(v[:, p])].astype(np.float64)
            want = np.percentile(col, [50, 95]) if col.size else [np.nan, np.nan]
            for key in DOPS:  # exact: the same order statistics, numpy's lerp rounding
                assert st[f"{key}_p50"][p] == want[0] or (col.size == 0
                                                          and np.isnan(st[f"{key}_p50"][p]))
                assert st[f"{key}_p95"][p] == want[1] or (col.size == 0
                                                          and np.isnan(st[f"{key}_p95"][p]))


def test_hand_built_columns():
    nan = np.nan
    pdop = np.array([
        # outage at start (3) | outage at end (2) | never a fix | always ok | PDOP > max inside
        [nan, 2.0, nan, 1.5, 2.0],
        [nan, 2.5, nan, 1.6, 9.0],
        [nan, 3.0, nan, 1.7, 9.5],
        [2.0, nan, nan, 1.8, 3.0],
        [4.0, 3.5, nan, 1.9, 10.0],
        [5.0, nan, nan, 2.0, 11.0],
        [3.0, nan, nan, 2.1, 2.0],
    ], dtype=np.float32)
    n_tracked = np.where(np.isnan(pdop), 3, 5).astype(np.int8)
    n_tracked[0, 3] = 7
    dop = {"gdop": 2.0 * pdop, "pdop": pdop, "hdop": 0.5 * pdop, "vdop": 0.75 * pdop,
           "n_tracked": n_tracked}
    st = one_pass_statistics(dop, 60.0, 6.0, dop_limits=(3.0, 10.0))
    np.testing.assert_allclose(st["availability"], [4 / 7, 4 / 7, 0.0, 1.0, 3 / 7], rtol=1e-15)
    # longest unavailable runs 3, 2, 7 (capped at the 6-step = 360 s span), 0, 2 epochs
    np.testing.assert_array_equal(st["max_outage_s"], [180.0, 120.0, 360.0, 0.0, 120.0])
    # column 0 fixes [2, 4, 5, 3]: median (3 + 4) / 2 = 3.5; p95 at 0.95 * 3 = 2.85 -> 4.85
    assert st["pdop_p50"][0] == pytest.approx(3.5, abs=1e-12)
    assert st["pdop_p95"][0] == pytest.approx(4.85, abs=1e-6)  # float32 4, 5: 4 + 0.85
    assert st["gdop_p50"][0] == pytest.approx(7.0, abs=1e-12)  # scaled column
    assert np.isnan(st["pdop_p50"][2]) and np.isnan(st["vdop_p95"][2])
    np.testing.assert_allclose(st["fix_share"], [4 / 7, 4 / 7, 0.0, 1.0, 1.0], rtol=1e-15)
    np.testing.assert_array_equal(st["min_in_view"], [3, 3, 3, 5, 5])
    assert st["min_in_view"].dtype == np.int16
    assert st["mean_in_view"][3] == pytest.approx((7 + 6 * 5) / 7, abs=1e-12)
    assert st["pdop_mean"][0] == pytest.approx(3.5, abs=1e-12)  # (2 + 4 + 5 + 3) / 4
    assert st["hdop_mean"][4] == pytest.approx(0.5 * 46.5 / 7, abs=1e-6)
    assert np.isnan(st["gdop_mean"][2])
    # column 4 PDOP [2, 9, 9.5, 3, 10, 11, 2]: <= 3 at 3 epochs, <= 10 at 6; GDOP = 2 PDOP
    np.testing.assert_allclose(st["pdop_below_share"][4], [3 / 7, 6 / 7], rtol=1e-15)
    np.testing.assert_allclose(st["gdop_below_share"][4], [0.0, 3 / 7], rtol=1e-15)


def brute_force(dop, step_s, pdop_max, limits):
    """Each statistic by its definition, point by point, in plain Python floats."""
    n_t, n_p = dop["pdop"].shape
    out = {}
    for p in range(n_p):
        col = {k: [float(x) for x in dop[k][:, p]] for k in DOPS}
        fix = [math.isfinite(x) for x in col["pdop"]]
        ok = [f and x <= pdop_max for f, x in zip(fix, col["pdop"], strict=True)]
        longest = run = 0
        for flag in ok:
            run = 0 if flag else run + 1
            longest = max(longest, run)
        row = {"availability": sum(ok) / n_t, "max_outage_s": min(longest, n_t - 1) * step_s,
               "fix_share": sum(fix) / n_t}
        n = [int(x) for x in dop["n_tracked"][:, p]]
        row["mean_in_view"], row["min_in_view"] = sum(n) / n_t, min(n)
        for k in DOPS:
            fixes = sorted(x for x in col[k] if math.isfinite(x))
            for q in (50, 95):  # Hyndman & Fan type 7 from the sorted values
                h = (len(fixes) - 1) * q / 100.0
                lo = math.floor(h)
                hi = min(lo + 1, len(fixes) - 1)
                row[f"{k}_p{q}"] = (fixes[lo] + (h - lo) * (fixes[hi] - fixes[lo])
                                    if fixes else math.nan)
            row[f"{k}_mean"] = sum(fixes) / len(fixes) if fixes else math.nan
        for k in ("gdop", "pdop"):
            row[f"{k}_below_share"] = [sum(f and x <= lim for f, x in zip(fix, col[k],
                                                                          strict=True)) / n_t
                                       for lim in limits]
        for key, val in row.items():
            out.setdefault(key, []).append(val)
    return {k: np.array(v, dtype=float) for k, v in out.items()}


def test_matches_plain_python_brute_force():
    out = grid_output(8, n_t=45, n_s=10, n_p=60)
    limits = (2.0, 3.0, 8.0)
    st = one_pass_statistics(out, 20.0, 4.0, dop_limits=limits, chunk=16)
    ref = brute_force(out, 20.0, 4.0, limits)
    assert set(ref) == set(st)
    for key, val in ref.items():
        # percentile lerp and float64 sums in another order: equal to 1e-12 relative
        np.testing.assert_allclose(st[key], val, rtol=1e-12, atol=0.0, equal_nan=True,
                                   err_msg=key)


SCENARIO = """
[scenario]
name = "cov-lcns5"
start = "2026-06-11T15:00:00 UTC"
duration_s = 21600
step_s = 600

[constellation]
preset = "lcns-5"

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


def test_run_coverage_with_one_pass_statistics_is_unchanged(monkeypatch):
    """run_coverage (one-pass statistics) equals run_coverage with the multi-pass statistics."""
    loaded = validate_scenario_dict(tomllib.loads(SCENARIO), file="<lcns-5>", text=SCENARIO)
    inputs = coverage_study.coverage_inputs(loaded)
    want = coverage_study.run_coverage(loaded, 20.0, 6.0, chunk_points=50, inputs=inputs)
    def multi_pass(sat, lat, lon, mask, payload, receiver, step_s, pdop_max, pct, limits, h):
        dop = coverage.surface_grid_dop(sat, lat, lon, mask, payload, receiver, height_m=h)
        return grid_statistics.multi_pass_statistics(dop, step_s, pdop_max, pct, limits)

    monkeypatch.setattr(coverage_study, "surface_grid_statistics", multi_pass)
    got = coverage_study.run_coverage(loaded, 20.0, 6.0, chunk_points=50, inputs=inputs)
    assert set(got.data_vars) == set(want.data_vars)
    assert all(np.array_equal(got.attrs[k], v) for k, v in want.attrs.items())
    for key in want.data_vars:
        assert got[key].dtype == want[key].dtype, key
        np.testing.assert_array_equal(got[key].values, want[key].values, err_msg=key)
    assert 0.0 < float(got["availability"].mean()) < 1.0  # a case with outages


def test_rejects_bad_input():
    out = grid_output(1, n_t=3, n_p=4)
    with pytest.raises(ValueError, match="lacks"):
        one_pass_statistics({"pdop": out["pdop"]}, 60.0, 6.0)
    with pytest.raises(ValueError, match=r"\(T, P\)"):
        one_pass_statistics({**out, "vdop": out["vdop"][:2]}, 60.0, 6.0)
    with pytest.raises(ValueError, match="float32"):
        one_pass_statistics({**out, "gdop": out["gdop"].astype(float)}, 60.0, 6.0)
    with pytest.raises(ValueError, match="no epochs"):
        one_pass_statistics({k: v[:0] for k, v in out.items()}, 60.0, 6.0)
    with pytest.raises(ValueError, match="step_s"):
        one_pass_statistics(out, 0.0, 6.0)
    with pytest.raises(ValueError, match="pdop_max"):
        one_pass_statistics(out, 60.0, float("nan"))
    with pytest.raises(ValueError, match="DOP limits"):
        one_pass_statistics(out, 60.0, 6.0, dop_limits=(0.0,))
    with pytest.raises(ValueError, match="chunk"):
        one_pass_statistics(out, 60.0, 6.0, chunk=0)
