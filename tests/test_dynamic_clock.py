"""[receiver] clock in the dynamic filter (issue 14): the named power-law clock's Q replaces
the receiver clock random walk of every one-way source; unnamed, today's noise; the
time-transfer error and the timing requirements for dynamic users."""

from __future__ import annotations

import numpy as np
import pytest
import xarray as xr

import lunanav
from lunanav.api import load_scenario
from lunanav.core.constants import C_MPS
from lunanav.core.ephemeris import default_ephemeris
from lunanav.core.epochs import Epoch
from lunanav.core.errors import ScenarioError
from lunanav.estimation.links.ground import llo_state
from lunanav.estimation.links.uplink import OneWayUplink
from lunanav.estimation.od_measurements import LcnsMeasurements, SharedClock
from lunanav.scenario.dynamic import filter_groups, group_filter
from lunanav.scenario.run import prepare_filter_run
from lunanav.signal.clocks import CLOCKS

DYN = "lcns-llo-dynamic"  # two LLO users: LCNS, LCNS + ground (dynamic filter)
SHORT = {"scenario.duration_s": 600.0, "filter.settle_s": 0.0}
LONGER = {"scenario.duration_s": 1200.0, "filter.settle_s": 0.0}


def _clock_links(overrides):
    sc = load_scenario(DYN, {**SHORT, **overrides})
    run = prepare_filter_run(sc)
    out = []
    for group in filter_groups(sc):
        gf = group_filter(sc, run, group, default_ephemeris())
        clocked = [lk.model for lk in gf.links  # one-way sources: (clock_m, drift_mps) first
                   if tuple(getattr(lk.model, "inner", lk.model).param_names[:2])
                   == ("clock_m", "drift_mps")]
        assert len(clocked) == len(gf.clocks)
        out += clocked
    return out


def _closed_form(name, dt):
    """c^2 [[h0/2 T + 2 pi^2 h-2 T^3/3, 2 pi^2 h-2 T^2/2], [., 2 pi^2 h-2 T]] (Brown & Hwang
    1997 sec. 9.3; Zucca & Tavella 2005), written out here from the h coefficients."""
    c = CLOCKS[name]
    qx, qy = c.h0 / 2.0, 2.0 * np.pi**2 * c.h_m2
    return C_MPS**2 * np.array([[qx * dt + qy * dt**3 / 3, qy * dt**2 / 2],
                                [qy * dt**2 / 2, qy * dt]])


@pytest.mark.parametrize("name", ["ocxo", "csac", "rafs"])
def test_named_clock_q_is_the_closed_form(name):
    models = _clock_links({"receiver.clock": name})
    assert models  # the LCNS source of each user carries a receiver clock
    for mdl in models:
        for dt in (10.0, 60.0, 600.0):
            F, Q = mdl.param_transition(dt)
            np.testing.assert_allclose(Q[:2, :2], _closed_form(name, dt), rtol=1e-12, atol=0)
            np.testing.assert_array_equal(F[:2, :2], [[1.0, dt], [0.0, 1.0]])


def test_unnamed_clock_keeps_todays_noise():
    """No [receiver] clock: the seed's per-step random walk of [filter] process_noise
    (100 m, 1 m/s per step: Q = diag(100^2, 1^2) dt^2)."""
    for mdl in _clock_links({}):
        assert mdl.clock_q is None
        _, Q = mdl.param_transition(10.0)
        np.testing.assert_array_equal(Q[:2, :2], np.diag([100.0**2, 1.0**2]) * 10.0**2)


def test_shared_and_uplink_clock_keys_clash_with_a_named_clock():
    with pytest.raises(ScenarioError, match="filter.shared_clock_noise.clock_m"):
        load_scenario(DYN, {**SHORT, "receiver.clock": "ocxo",
                            "filter.shared_clock_noise.clock_m": 1.0})


def test_time_transfer_and_timing_requirements_for_dynamic_users(tmp_path):
    sc = load_scenario(DYN, {**LONGER, "receiver.clock": "ocxo"})
    res = lunanav.run(sc, tmp_path, plots=False)
    prec = xr.open_dataset(tmp_path / "precision.nc")
    tt = prec["time_transfer_3sigma_ns"].values
    np.testing.assert_allclose(tt, prec["clock_3sigma_m"].values / C_MPS * 1e9, rtol=1e-12)
    assert np.isfinite(tt[-1]).all()
    assert prec.attrs["clock_model"] == "ocxo"
    rows = {(r["user"], r["requirement"]) for r in res.compliance}
    for user in ("llo-lcns", "llo-lcns-ground"):
        assert {(user, "MOONLIGHT-TIME"), (user, "GT-TIME-0.01MS")} <= rows
    # the named clock changes the dynamic filter's clock estimate (OCXO vs the seed's walk)
    base = lunanav.run(load_scenario(DYN, LONGER), tmp_path / "b", plots=False)
    assert base is not None
    tt0 = xr.open_dataset(tmp_path / "b" / "precision.nc")["time_transfer_3sigma_ns"].values
    assert np.all(tt[-1] < tt0[-1])


def test_shared_clock_and_uplink_take_the_named_clock():
    """The shared receiver clock (two one-way models, an inter-system bias) and the uplink's
    spacecraft clock: with clock_q set, their clock block is the named clock's Q; the bias
    stays constant."""
    t = np.arange(5) * 10.0
    one = lambda: LcnsMeasurements(t, np.zeros((5, 1, 3)), np.zeros((5, 1, 3)),  # noqa: E731
                                   np.ones((5, 1), bool), 1.0, 0.1)
    shared = SharedClock([one(), one()], clock_noise=(0.5, 0.05))
    q = CLOCKS["csac"].process_noise_m
    shared.clock_q = q
    F, Q = shared.param_transition(30.0)
    np.testing.assert_allclose(Q[:2, :2], _closed_form("csac", 30.0), rtol=1e-12)
    assert Q[2, 2] == 0.0 and F[2, 2] == 1.0  # isb_1_m constant
    p0, v0 = llo_state()
    up = OneWayUplink(Epoch.from_string("2026-06-11T15:00:00 UTC"), t, np.tile(p0, (5, 1)),
                      np.tile(v0, (5, 1)))
    up.clock_q = CLOCKS["uso"].process_noise_m
    F, Q = up.param_transition(60.0)
    np.testing.assert_allclose(Q[:2, :2], _closed_form("uso", 60.0), rtol=1e-12)
    np.testing.assert_array_equal(F[:2, :2], [[1.0, 60.0], [0.0, 1.0]])
