"""The per-point statistics kernel (coverage_statistics._stats_block: group transposition, one
row pass, histogram + marked gather selection) against the kernel it replaced
(`coverage_statistics_reference`, main 89540ab), bit for bit: random rows with NaNs, ties,
constant rows, all-NaN and single-value points, signed zeros and negative values (the
quickselect fallback), infinities, subnormals and a 60-decade range, every number of epochs
from 1 to 40 and 1441, several block sizes, `dop_percentiles` both ways; the real walker-24
day on slices of the global 1-degree grid (unfused and fused); numpy.percentile ("linear")
on random data; and run_coverage end to end with the previous statistics swapped in."""

import math
import tomllib

import coverage_statistics_reference as ref
import numpy as np
import pytest

from lunanav.geometry.grids import latlon_grid
from lunanav.scenario.load import load_scenario, validate_scenario_dict
from lunanav.signal.antenna import TransmitBeam
from lunanav.signal.coverage_fused import surface_grid_statistics
from lunanav.signal.coverage_kernel import surface_grid_dop
from lunanav.signal.coverage_statistics import one_pass_statistics
from lunanav.signal.linkbudget import Payload, Receiver
from lunanav.studies import coverage as coverage_study

DOPS = ("gdop", "pdop", "hdop", "vdop")


def assert_identical(got, want):
    assert list(got) == list(want)  # same keys, same order
    for key, val in want.items():
        assert got[key].dtype == val.dtype and got[key].shape == val.shape, key
        np.testing.assert_array_equal(got[key], val, err_msg=key)  # bit-equal, NaN at NaN


def column(rng, kind, n_t):
    """One point's float64 values of a given kind (NaN = no fix)."""
    x = rng.lognormal(0.8, 0.5, n_t)
    if kind == "ties":
        x = np.round(x * 2.0) / 2.0
    elif kind == "constant":
        x[:] = 2.5
    elif kind == "nan":
        x[:] = np.nan
    elif kind == "one":
        x[1:] = np.nan
    elif kind == "signed":  # negative values and -0.0: the quickselect fallback
        x[::3] *= -1.0
        x[1::5] = -0.0
    elif kind == "zeros":  # +0.0 among positive values, -0.0 alone in a second row
        x[::4] = 0.0
    elif kind == "inf":
        x[::7] = np.inf
        x[3::11] = -np.inf
    elif kind == "wide":  # 60 decades and subnormals
        x = 10.0 ** rng.uniform(-30, 30, n_t)
        x[::9] = 1e-42
    elif kind == "close":  # a few float32 steps apart: one bin, many ties
        x = 3.0 + rng.integers(0, 4, n_t) * 2.0**-22
    if kind not in ("nan", "one", "constant"):
        x[rng.uniform(size=n_t) < rng.uniform(0.0, 0.6)] = np.nan
    return x


KINDS = ("smooth", "ties", "constant", "nan", "one", "signed", "zeros", "inf", "wide", "close")


def random_dops(seed, n_t, n_p):
    """(T, P) float32 DOP arrays with every kind of column, each DOP kind its own column
    kind and NaN pattern; n_tracked int8."""
    rng = np.random.default_rng(seed)
    out = {}
    for key in DOPS:
        cols = [column(rng, KINDS[rng.integers(len(KINDS))], n_t) for _ in range(n_p)]
        out[key] = np.stack(cols, axis=1).astype(np.float32)
    out["n_tracked"] = rng.integers(0, 12, (n_t, n_p)).astype(np.int8)
    return out


@pytest.mark.parametrize("n_t", [*range(1, 41), 97, 1441])
def test_random_rows_equal_previous_kernel(n_t):
    dop = random_dops(n_t, n_t, 90)
    for pct in (True, False):
        for chunk in (1, 7, 64):
            got = one_pass_statistics(dop, 60.0, 6.0, pct, chunk=chunk)
            assert_identical(got, ref.one_pass_statistics_reference(dop, 60.0, 6.0, pct,
                                                                    chunk=chunk))


def test_each_kind_of_row_equals_previous_kernel():
    n_t = 1441
    rng = np.random.default_rng(5)
    cols = [column(rng, k, n_t) for k in KINDS for _ in range(8)]
    v = np.stack(cols, axis=1).astype(np.float32)
    dop = {k: v for k in DOPS} | {"n_tracked": np.full(v.shape, 5, dtype=np.int8)}
    got = one_pass_statistics(dop, 60.0, 6.0, chunk=13)
    assert_identical(got, ref.one_pass_statistics_reference(dop, 60.0, 6.0, chunk=13))
    assert np.isnan(got["pdop_p50"][24:32]).all() and np.isfinite(got["pdop_p95"][:24]).all()


def test_percentiles_equal_numpy_linear():
    """p50/p95 equal numpy.percentile (method "linear") of each point's finite values as
    float64, exactly (same order statistics, numpy's own lerp rounding)."""
    dop = random_dops(77, 1441, 120)
    st = one_pass_statistics(dop, 60.0, 6.0, chunk=17)
    for key in DOPS:
        for p in range(120):
            col = dop[key][:, p].astype(np.float64)
            col = col[np.isfinite(col)]
            want = np.percentile(col, [50, 95]) if col.size else [np.nan, np.nan]
            got = [st[f"{key}_p50"][p], st[f"{key}_p95"][p]]
            np.testing.assert_array_equal(got, want, err_msg=f"{key} point {p}")


@pytest.fixture(scope="module")
def walker_day():
    """The walker-24 constellation with the lcns-south-pole payload and receiver, one day at
    60 s (1441 epochs), and slices of the global 1-degree grid (equator, south cap, north)."""
    text = load_scenario("lcns-south-pole").text.replace('preset = "lcns-5"',
                                                         'preset = "walker-24"')
    loaded = validate_scenario_dict(tomllib.loads(text), file="<walker-24>", text=text)
    inputs = coverage_study.coverage_inputs(loaded)
    pts = latlon_grid(1.0).points()
    mid = pts.lat_rad.size // 2
    idx = np.r_[0:200, mid - 200:mid + 200, pts.lat_rad.size - 100:pts.lat_rad.size]
    return inputs, pts.lat_rad[idx], pts.lon_rad[idx]


def test_real_global_grid_chunk_equals_previous_kernel(walker_day):
    inputs, lat, lon = walker_day
    args = (inputs.sat_pos_me, lat, lon, inputs.elevation_mask_rad, inputs.payload,
            inputs.receiver)
    dop = surface_grid_dop(*args)
    assert dop["pdop"].shape == (1441, 700)
    for pct in (True, False):
        want = ref.one_pass_statistics_reference(dop, inputs.step_s, 6.0, pct)
        assert_identical(one_pass_statistics(dop, inputs.step_s, 6.0, pct), want)
        fused = surface_grid_statistics(*args, inputs.step_s, 6.0, pct)
        assert_identical(fused, want)
        assert_identical(ref.surface_grid_statistics_reference(*args, inputs.step_s, 6.0, pct),
                         want)
    assert np.isfinite(want["pdop_p95"]).all()  # walker-24: a fix everywhere


@pytest.mark.parametrize("chunk,stats_chunk", [(1, 1), (7, 3), (128, 64), (300, 100)])
def test_fused_equals_previous_fused(chunk, stats_chunk):
    """The product's fused path against the fused path with the previous statistics, random
    satellites over one hemisphere (points without a fix, partial cover)."""
    rng = np.random.default_rng(chunk)
    n_t, n_s, n_p = 80, 10, 300
    r = rng.uniform(2500e3, 12000e3, size=(n_t, n_s, 1))
    v = rng.normal(size=(n_t, n_s, 3))
    v[..., 2] = np.abs(v[..., 2]) + 0.3
    sat = r * v / np.linalg.norm(v, axis=-1, keepdims=True)
    lat, lon = np.arcsin(rng.uniform(-1, 1, n_p)), rng.uniform(-np.pi, np.pi, n_p)
    payload = Payload(11.5, TransmitBeam(math.radians(30.0), 0.0), 2.491e9, 10.23e6)
    args = (sat, lat, lon, math.radians(5.0), payload, Receiver(1.0, 100.0, 30.0, 30.0),
            30.0, 6.0)
    for pct in (True, False):
        got = surface_grid_statistics(*args, pct, chunk=chunk, stats_chunk=stats_chunk)
        want = ref.surface_grid_statistics_reference(*args, pct, chunk=chunk,
                                                     stats_chunk=stats_chunk)
        assert_identical(got, want)
    assert 0.0 < np.isfinite(want["pdop_p50"]).mean() < 1.0


@pytest.mark.parametrize("dop_percentiles", [True, False])
def test_run_coverage_unchanged(monkeypatch, dop_percentiles):
    """run_coverage's dataset (every variable, attrs) equals the one with the previous
    statistics swapped in."""
    loaded = load_scenario("lcns-south-pole")
    inputs = coverage_study.coverage_inputs(loaded)
    kw = {"grid_deg": 15.0, "chunk_points": 50, "inputs": inputs,
          "dop_percentiles": dop_percentiles}
    got = coverage_study.run_coverage(loaded, **kw)
    monkeypatch.setattr(coverage_study, "surface_grid_statistics",
                        ref.surface_grid_statistics_reference)
    want = coverage_study.run_coverage(loaded, **kw)
    assert list(got.data_vars) == list(want.data_vars)
    assert all(np.array_equal(got.attrs[k], v) for k, v in want.attrs.items())
    for key in want.data_vars:
        assert got[key].dtype == want[key].dtype, key
        np.testing.assert_array_equal(got[key].values, want[key].values, err_msg=key)
