"""The coverage kernel's packed per-point rows (issue 15 target 5, round 2 of the pair loop).

`coverage_kernel._grid_block` runs its body (`_block_body`) with the block's sums and point
arrays in rows of the constant stride `_ROW` where the block has at most `_ROW` points (so that
LLVM merges the pair loops' runtime alias checks) and of stride m otherwise. The stride only
moves where a value is stored, so: the body bit-identical for strides m, `_ROW` and larger;
the kernel bit-identical to the reference kernel (tests/coverage_kernel_reference.py, every
pair through the full test) for block sizes around `_ROW`, in Z-order, with per-point masks
on both sides of zero (the flag-free and the flagged pair loops).
"""

from __future__ import annotations

import math

import coverage_kernel_reference as ref
import numpy as np
import pytest
from test_coverage import PAYLOAD, RECEIVER
from test_coverage_sweep import _grid, _orbits

from lunanav.signal import coverage_kernel as ck
from lunanav.signal.coverage_cull import compact_order

DEG = math.pi / 180.0


def _bits(a: np.ndarray) -> np.ndarray:
    """The raw bytes (NaN payloads and signed zeros included)."""
    return np.ascontiguousarray(a).view(np.uint8)


@pytest.mark.parametrize("chunk", [127, 128, 129, 200])
def test_kernel_bit_identical_around_the_row_stride(chunk):
    rng = np.random.default_rng(chunk)
    sat = _orbits(rng, 60, 12, r_lo=1.85e6, r_hi=2.5e7, ecc=0.1)
    lat, lon = _grid(4.0)
    perm = compact_order(lat, lon)
    lat, lon = lat[perm], lon[perm]
    mask = rng.uniform(-3.0, 12.0, lat.size) * DEG  # negative masks: the flagged loop
    for m in (mask, 5.0 * DEG):  # per-point masks; one mask >= 0 (the flag-free loop)
        got = ck.surface_grid_dop(sat, lat, lon, m, PAYLOAD, RECEIVER, chunk=chunk)
        want = ref.surface_grid_dop(sat, lat, lon, m, PAYLOAD, RECEIVER, chunk=chunk)
        for key in want:
            np.testing.assert_array_equal(_bits(got[key]), _bits(want[key]), err_msg=key)
        assert np.isfinite(want["pdop"]).mean() > 0.05
    assert lat.size % chunk != 0  # a partial last block too


def test_block_body_independent_of_the_row_stride():
    rng = np.random.default_rng(4)
    sat = _orbits(rng, 40, 24, r_lo=1.85e6, r_hi=2.5e7)
    lat, lon = _grid(8.0)
    lat, lon = lat[:90], lon[:90]
    mask = rng.uniform(-2.0, 10.0, lat.size) * DEG
    args = ck.grid_kernel_inputs(sat, lat, lon, mask, PAYLOAD, RECEIVER)
    n_t, m = sat.shape[0], lat.size
    outs = []
    for row in (m, ck._ROW, 3 * ck._ROW + 5):
        out = [np.zeros((n_t, m), np.int8)] + [np.zeros((n_t, m), np.float32) for _ in range(5)]
        ck._block_body(0, m, row, *args, *out, 0)
        outs.append(out)
    assert m < ck._ROW
    for out in outs[1:]:
        for a, b in zip(outs[0], out, strict=True):
            np.testing.assert_array_equal(_bits(a), _bits(b))
    assert (outs[0][0] >= 4).mean() > 0.05
