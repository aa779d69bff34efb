"""The plain numpy baselines of bench/bench_coverage_global.py compute what the product does.

The issue-15 ratio (">= 100x a plain numpy implementation") is only meaningful if the numpy
code it times makes the same tests and gives the same DOPs and statistics as the product's
kernel. Checked here on a small random subset of the benchmark's own case (walker-24, the
lcns-south-pole payload and receiver, the global 1-degree grid): satellites tracked identical
at every (epoch, cell), the same no-fix epochs, DOPs within the kernel's float32 output
rounding (relative 2^-24, doubled for the numpy side's own rounding), and the numpy statistics
equal to the product's one-pass statistics on the same DOP arrays. No timing is asserted.
"""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

import numpy as np
import pytest

from lunanav.signal.coverage_kernel import surface_grid_dop
from lunanav.signal.coverage_statistics import one_pass_statistics
from lunanav.studies import coverage as coverage_study

BENCH = Path(__file__).resolve().parents[1] / "bench" / "bench_coverage_global.py"


@pytest.fixture(scope="module")
def bench():
    sys.path.insert(0, str(BENCH.parent))  # the bench imports its sibling perfdoc lazily
    spec = importlib.util.spec_from_file_location("bench_coverage_global", BENCH)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.fixture(scope="module")
def case(bench):
    inputs = coverage_study.coverage_inputs(bench.scenario_with("walker-24"))
    pts = coverage_study.latlon_grid(1.0).points()
    idx, cells = bench.baseline_subset(inputs.sat_pos_me.shape[0], pts.lat_rad.size, 12, 96,
                                       seed=3)
    return inputs, pts.lat_rad[cells], pts.lon_rad[cells], idx


def test_subset_is_spread(bench):
    idx, cells = bench.baseline_subset(1441, 64800, 96, 2048, seed=0)
    assert idx[0] == 0 and idx[-1] == 1440 and idx.size == 96  # the whole day, both ends
    assert np.unique(cells).size == 2048 and np.all(np.diff(cells) > 0)
    lat_row = cells // 360  # lat-major grid, 180 rows: every latitude band is drawn from
    assert np.histogram(lat_row, bins=6, range=(0, 180))[0].min() > 2048 / 6 * 0.8


@pytest.mark.parametrize("name", ["lean", "library"])
def test_numpy_geometry_matches_kernel(bench, case, name):
    inputs, lat, lon, idx = case
    func = bench.NUMPY_PATHS[name][0]
    sat = inputs.sat_pos_me[idx]
    got = func(sat, inputs.step_s, lat, lon, inputs.elevation_mask_rad, inputs.payload,
               inputs.receiver, block=500)
    ker = surface_grid_dop(sat, lat, lon, inputs.elevation_mask_rad, inputs.payload,
                           inputs.receiver)
    np.testing.assert_array_equal(got["n_tracked"], ker["n_tracked"])
    assert got["n_tracked"].min() >= 4  # walker-24: a fix nearly everywhere, DOPs compared
    for key in ("gdop", "pdop", "hdop", "vdop"):
        np.testing.assert_array_equal(np.isnan(got[key]), np.isnan(ker[key]))
        good = np.isfinite(got[key]) & (got[key] <= 6.0)
        assert good.mean() > 0.9
        rel = np.abs(got[key][good] - ker[key][good]) / got[key][good]
        assert rel.max() <= 2.0 ** -23, key  # float32 output rounding (2^-24) + numpy's own


def test_numpy_statistics_match_product(bench, case):
    inputs, lat, lon, _ = case
    dop = surface_grid_dop(inputs.sat_pos_me, lat[:24], lon[:24], inputs.elevation_mask_rad,
                           inputs.payload, inputs.receiver)
    got = bench.numpy_statistics(dop, inputs.step_s, 6.0)
    ref = one_pass_statistics(dop, inputs.step_s, 6.0)
    assert set(got) <= set(ref) and {"gdop_p95", "hdop_p50", "vdop_p95"} <= set(got)
    for key, value in got.items():
        np.testing.assert_allclose(value, ref[key], rtol=0, atol=1e-12, err_msg=key)
