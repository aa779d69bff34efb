"""TDM of the dynamic filter's links (lunanav.studies.tdm_links): a two-way ground pass against
a hand computation of the light-time solution, the crosslink, the run's files and their round
trip."""

from __future__ import annotations

import numpy as np
import pytest
from jplephem.spk import SPK

import lunanav
from lunanav.core.constants import C_MPS, GM_EARTH_M3S2, GM_SUN_M3S2, R_MOON_M
from lunanav.core.data import de421_path
from lunanav.core.ephemeris import default_ephemeris
from lunanav.core.epochs import Epoch
from lunanav.geometry.groundstations import station_states
from lunanav.results.tdm import read_tdm, tdm_text, write_tdm
from lunanav.scenario.load import validate_scenario_dict
from lunanav.studies.tdm_links import (
    crosslink_segments,
    ground_segments,
    hermite_states,
    uplink_segments,
)
from lunanav.studies.trade.load import load_study
from lunanav.studies.trade.run import run_study
from lunanav.studies.trade.tasks import study_tasks

T0 = Epoch.from_string("2026-06-08T02:48:53 UTC")
KERNEL = None  # DE421 read directly with jplephem (the _kernel fixture)


@pytest.fixture(scope="module", autouse=True)
def _kernel():
    global KERNEL
    KERNEL = SPK.open(str(de421_path()))
    yield
    KERNEL.close()


def _shapiro(xa, xb, bodies):
    rho = np.linalg.norm(xb - xa)
    return sum(2 * gm / C_MPS**2 * np.log((np.linalg.norm(xa - p) + np.linalg.norm(xb - p) + rho)
                                          / (np.linalg.norm(xa - p) + np.linalg.norm(xb - p) - rho))
               for p, gm in bodies)


def _moon_ssb(t_r, dt):
    """The Moon's barycentric position [m] at t_r + dt, DE421 read directly with jplephem, the
    Julian date split as (whole, fraction + dt / 86400): a TDB second count of 8e8 s resolves
    only 1.2e-7 s, i.e. 3.6 mm at the Moon's 30 km/s (which would be the hand's noise)."""
    jd1, jd2 = Epoch.from_tdb_s([t_r]).jd_tdb()
    f = jd2[0] + dt / 86400.0
    return 1000.0 * (KERNEL[0, 3].compute(jd1[0], f) + KERNEL[3, 301].compute(jd1[0], f))


def _hand_two_way(t_r, r_sc, station):
    """Two-way range of a spacecraft at rest at r_sc in MOON_ICRF, by hand: every position
    barycentric (x_MOON_ICRF(t) + x_Moon/SSB(t), `_moon_ssb` at each time, no expansion of the
    Moon's motion), each leg's light time iterated to convergence, the Shapiro delay of the
    Sun and the Earth (at t_r)."""
    eph = default_ephemeris()

    def st(dt):  # station at t_r + dt, barycentric
        return station_states(Epoch.from_tdb_s([t_r + dt]), station, eph)[0][0, 0] + \
            _moon_ssb(t_r, dt)

    def sc(dt):
        return r_sc + _moon_ssb(t_r, dt)

    e_r = Epoch.from_tdb_s([t_r])
    m_r = _moon_ssb(t_r, 0.0)
    bodies = [(eph.position_m("SUN", e_r)[0] + m_r, GM_SUN_M3S2),
              (eph.position_m("EARTH", e_r)[0] + m_r, GM_EARTH_M3S2)]
    x_r, tau_d = st(0.0), 0.0
    for _ in range(20):
        tau_d = (np.linalg.norm(x_r - sc(-tau_d)) + _shapiro(sc(-tau_d), x_r, bodies)) / C_MPS
    x_b, tau_u = sc(-tau_d), tau_d
    for _ in range(20):
        tau_u = (np.linalg.norm(x_b - st(-tau_d - tau_u))
                 + _shapiro(st(-tau_d - tau_u), x_b, bodies)) / C_MPS
    return 0.5 * C_MPS * (tau_d + tau_u)


def test_two_way_ground_pass_against_hand_light_time(tmp_path):
    """A spacecraft at rest 2000 km from the Moon's centre towards the Earth, seen from
    Cebreros (DSA-2) and Malargue (DSA-3): RANGE = c (t_r - t_t) / 2 and DOPPLER_INTEGRATED
    = (rho(t_r) - rho(t_r - 60 s)) / 60 s from the hand solution, to 0.1 mm (measured 12 um:
    two_way expands the Moon's motion and the Earth orientation over the light time) and
    1e-6 m/s (measured 1.8e-7 m/s; Table 5's noise is 3e-4 m/s)."""
    grid = T0.tdb_s[0] + np.arange(0.0, 7200.0 + 1, 60.0)
    earth = default_ephemeris().position_m("EARTH", T0)[0]
    r_sc = 2000e3 * earth / np.linalg.norm(earth)
    pos, vel = np.tile(r_sc, (grid.size, 1)), np.zeros((grid.size, 3))
    segs = ground_segments(grid, pos, vel, "sc", ["DSA-1", "DSA-2", "DSA-3"], stride=5,
                           elevation_mask_deg=5.0)
    assert segs
    n_dop = 0
    for seg in segs:
        st, user = seg.participants
        assert user == "sc" and seg.path == (1, 2, 1)
        has_dop = "DOPPLER_INTEGRATED" in seg.observations
        assert seg.meta == ({"INTEGRATION_INTERVAL": "60", "INTEGRATION_REF": "END"}
                            if has_dop else {})
        ep, rng = seg.observations["RANGE"]
        for k in (0, len(ep) - 1):
            t = float(ep.tdb_s[k])
            assert rng[k] == pytest.approx(_hand_two_way(t, r_sc, st), abs=1e-4)
            # a 384 000 km range differs from the geometric one by the motion over ~1.3 s
            assert abs(rng[k] - np.linalg.norm(station_states(ep[[k]], st)[0][0, 0] - r_sc)
                       ) < 3e3
        if has_dop:
            ep_d, dop = seg.observations["DOPPLER_INTEGRATED"]
            t = float(ep_d.tdb_s[0])
            want = (_hand_two_way(t, r_sc, st) - _hand_two_way(t - 60.0, r_sc, st)) / 60.0
            assert dop[0] == pytest.approx(want, abs=1e-6)
            n_dop += 1
        # round trip of the written file, byte for byte
        f = write_tdm(tmp_path / f"{st}.tdm", [seg], creation_date="2026-12-17T20:00:00.000",
                      message_id="x")
        msg = read_tdm(f)
        assert tdm_text(msg.segments, creation_date=msg.header["CREATION_DATE"],
                        message_id="x") == f.read_text()
        np.testing.assert_allclose(msg.segments[0].observations["RANGE"][1], rng, rtol=1e-14)
    assert n_dop >= 1


def _hand_one_way(t_r, r_sc, station):
    """One-way uplink range c (t_r - t_t) of a spacecraft at rest at r_sc (MOON_ICRF), by hand
    in the barycentric frame as _hand_two_way, without Shapiro (the filter's model has none)."""
    x_rx, tau = r_sc + _moon_ssb(t_r, 0.0), 0.0
    for _ in range(20):
        x_st = (station_states(Epoch.from_tdb_s([t_r - tau]), station)[0][0, 0]
                + _moon_ssb(t_r, -tau))
        tau = np.linalg.norm(x_rx - x_st) / C_MPS
    return C_MPS * tau


def test_uplink_against_hand_one_way_light_time():
    """One-way uplink RANGE (PATH 1,2, station -> spacecraft) against the hand solution to
    0.1 mm (measured 15 um); DOPPLER_INSTANTANEOUS against the hand range's central difference
    (+-1 s) to 1e-4 m/s (measured up to 3.5e-5 m/s; a third of the 0.3 mm/s noise).
    (A one-way leg solved in MOON_ICRF would be off by the Moon's ~1 km/s x 1.3 s.)"""
    grid = T0.tdb_s[0] + np.arange(0.0, 7200.0 + 1, 60.0)
    earth = default_ephemeris().position_m("EARTH", T0)[0]
    r_sc = 2000e3 * earth / np.linalg.norm(earth)
    pos, vel = np.tile(r_sc, (grid.size, 1)), np.zeros((grid.size, 3))
    segs = uplink_segments(T0, grid - grid[0], pos, vel, "sc", ["DSA-1", "DSA-2", "DSA-3"],
                           stride=10, elevation_mask_deg=5.0)
    assert segs
    for seg in segs:
        st, user = seg.participants
        assert user == "sc" and seg.path == (1, 2)
        ep, rng = seg.observations["RANGE"]
        _, rate = seg.observations["DOPPLER_INSTANTANEOUS"]
        t = float(ep.tdb_s[0])
        assert rng[0] == pytest.approx(_hand_one_way(t, r_sc, st), abs=1e-4)
        want = (_hand_one_way(t + 1.0, r_sc, st) - _hand_one_way(t - 1.0, r_sc, st)) / 2.0
        assert rate[0] == pytest.approx(want, abs=1e-4)


def test_hermite_interpolation_is_exact_for_cubics():
    t = np.array([0.0, 60.0, 120.0])
    f = lambda x: np.stack([x**3, 2 * x**2 - x, 5.0 + 0 * x], -1)  # noqa: E731
    df = lambda x: np.stack([3 * x**2, 4 * x - 1, 0 * x], -1)  # noqa: E731
    at = hermite_states(t, f(t), df(t))
    tq = np.array([1.3, 59.0, 61.7, 118.2])
    p, v = at(tq)
    np.testing.assert_allclose(p, f(tq), rtol=1e-12, atol=1e-9)
    np.testing.assert_allclose(v, df(tq), rtol=1e-12, atol=1e-9)


def test_crosslink_segment_hand_values_and_moon_blocking():
    """Straight-line users: RANGE |r_A - r_B|, DOPPLER_INSTANTANEOUS its time derivative
    (central difference of the hand range); the epoch where the Moon blocks is left out."""
    t = T0.tdb_s[0] + np.arange(4) * 60.0
    pa = np.array([[3e6, 0, 0], [3e6, 1e5, 0], [-3e6, 0, 0], [3e6, 3e5, 0]])
    pb = np.array([[3e6, 5e5, 2e5]] * 4, dtype=float)
    va, vb = np.array([[0, 1e3, 0]] * 4, float), np.zeros((4, 3))
    (seg,) = crosslink_segments(t, pa, va, pb, vb, ["A", "B"])
    assert seg.participants == ("A", "B") and seg.path == (1, 2, 1)
    ep, rng = seg.observations["RANGE"]
    np.testing.assert_allclose(ep.tdb_s, t[[0, 1, 3]], atol=1e-6)  # epoch 2: behind the Moon
    np.testing.assert_allclose(rng, np.linalg.norm(pa - pb, axis=-1)[[0, 1, 3]], rtol=1e-15)
    rho = lambda dt: np.linalg.norm(pa[0] + va[0] * dt - pb[0])  # noqa: E731
    _, rate = seg.observations["DOPPLER_INSTANTANEOUS"]
    assert rate[0] == pytest.approx((rho(1e-3) - rho(-1e-3)) / 2e-3, abs=1e-6)
    assert np.linalg.norm(pa[2]) > R_MOON_M  # blocked by the Moon, not inside it


SCENARIO = """
[scenario]
name = "tdm-links"
start = "2026-06-08T02:48:53 UTC"
duration_s = 7200
step_s = 600

[constellation]
preset = "lcns-5"

[[users]]
name = "llo-a"
kind = "orbit"
sma_km = 1837.4
ecc = 0.0
inc_deg = 90.0
raan_deg = 141.0
frame = "MOON_ME_AT_EPOCH"

[[users]]
name = "elfo-b"
kind = "orbit"
sma_km = 6000.0
ecc = 0.5
inc_deg = 60.0
raan_deg = 10.0
frame = "MOON_ME_AT_EPOCH"

[filter]
process_noise_model = "continuous"
model = "dynamic"
step_s = 60
sigma_a_mps2 = 1e-7
initial_sigma = { pos_3d_m = 1000.0, vel_3d_mps = 1.0 }
monte_carlo_runs = 2

[sources]
lcns = false

[sources.ground]
step_s = 300

[sources.uplink]
step_s = 600

[sources.crosslink]
users = ["llo-a", "elfo-b"]
step_s = 120
"""


@pytest.fixture(scope="module")
def links_run(tmp_path_factory):
    d = tmp_path_factory.mktemp("links")
    (d / "s.toml").write_text(SCENARIO)
    out = d / "out"
    lunanav.run(lunanav.load_scenario(str(d / "s.toml")), out, plots=False, tdm=True)
    lunanav.run(lunanav.load_scenario(str(d / "s.toml")), d / "plain", plots=False)
    return out


def test_run_writes_ground_and_crosslink_files(links_run):
    files = {f.stem: f for f in (links_run / "tdm" / "noise-free").glob("*.tdm")}
    ground = [k for k in files if k.startswith("DSA-")]
    assert ground and "llo-a_elfo-b" in files
    paths = set()
    for stem in [*ground, "llo-a_elfo-b"]:
        msg = read_tdm(files[stem])
        assert tdm_text(msg.segments, creation_date=msg.header["CREATION_DATE"],
                        message_id=msg.header["MESSAGE_ID"]) == files[stem].read_text()
        # a station's two-way link and its uplink: one file per pair, a segment per link
        assert [s.path for s in msg.segments] in ([(1, 2, 1)], [(1, 2, 1), (1, 2)], [(1, 2)])
        for seg in msg.segments:
            assert "_".join(seg.participants) == stem
            paths.add(seg.path)
            ep, _ = seg.observations["RANGE"]
            step = {"llo-a_elfo-b": 120.0}.get(stem, 300.0 if seg.path == (1, 2, 1) else 600.0)
            r = np.mod(ep.tdb_s - T0.tdb_s[0], step)  # the source's sample epochs (1 us: TDB)
            assert np.all(np.minimum(r, step - r) < 1e-5)
    assert paths == {(1, 2, 1), (1, 2)}
    seg = read_tdm(files[ground[0]]).segments[0]
    assert set(seg.observations) == {"RANGE", "DOPPLER_INTEGRATED"}
    rng = seg.observations["RANGE"][1]
    assert np.all((rng > 3.5e8) & (rng < 4.2e8))  # Earth - Moon distance


STUDY = '''
[study]
name = "tdm-trade"
description = "test"

[time]
start = "2026-06-08T02:48:53 UTC"
duration_s = 3600
step_s = 600

[[architectures]]
name = "lcns-5"
constellation = { preset = "lcns-5" }

[[architectures]]
name = "ground"
constellation = { preset = "lcns-5" }
filter = { model = "dynamic", sigma_a_mps2 = 1e-7 }
sources = { lcns = false, ground = { step_s = 300 } }

[[users]]
name = "llo"
kind = "orbit"
sma_km = 1837.4
inc_deg = 90.0
raan_deg = 141.0

[filter]
step_s = 60.0
initial_sigma = { pos_3d_m = 1000.0, vel_3d_mps = 1.0 }

[sise]
orbit_m = 15.0
'''


def _matched(nf, mc, key_nf, key_mc):
    """Monte Carlo values minus the noise-free ones moved to the Monte Carlo's epochs (the
    ground model's tag t_b + rho/c is ~1.3 s after the sample epoch: + rate x dt)."""
    e0, v0 = nf[key_nf]
    e1, v1 = mc[key_mc]
    i = np.abs(e0.tdb_s[None, :] - e1.tdb_s[:, None]).argmin(axis=1)
    dt = e1.tdb_s - e0.tdb_s[i]
    rate = mc["DOPPLER_INSTANTANEOUS"][1] if key_mc == "RANGE" else 0.0
    ok = np.abs(dt) < 2.0
    return (v1 - (v0[i] + rate * dt))[ok], dt[ok]


def test_monte_carlo_first_run_links(links_run):
    """monte-carlo-run-1/: the first dynamic run's simulated crosslink (noise-free + N(0, 1 m))
    and ground range (+ the run's range bias, station error, the Shapiro delay the filter's model
    leaves out, N(0, 2 m)), tagged at the receive epoch; the Monte Carlo's own results are the
    same as without --tdm (no extra random draws)."""
    nf_dir, mc_dir = links_run / "tdm" / "noise-free", links_run / "tdm" / "monte-carlo-run-1"
    nf = read_tdm(nf_dir / "llo-a_elfo-b.tdm").segments[0].observations
    mc = read_tdm(mc_dir / "llo-a_elfo-b.tdm").segments[0].observations
    d, dt = _matched(nf, mc, "RANGE", "RANGE")
    assert d.size == nf["RANGE"][1].size and np.all(dt == 0.0)
    assert np.all(np.abs(d) < 5.0) and 0.4 < d.std() < 2.0  # 1 m noise
    ground = sorted(p.name for p in mc_dir.glob("DSA-*.tdm"))
    checked = 0
    for name in ground:
        mc_seg, nf_seg = read_tdm(mc_dir / name).segments[0], read_tdm(nf_dir / name).segments[0]
        if nf_seg.path != (1, 2, 1):
            continue  # uplink only
        assert mc_seg.path == (1, 2, 1)
        mc, nf = mc_seg.observations, nf_seg.observations
        d, dt = _matched(nf, mc, "RANGE", "RANGE")
        assert d.size and np.all((dt > 1.2) & (dt < 1.4))  # downlink light time
        assert np.all(np.abs(d - d.mean()) < 10.0) and abs(d.mean()) < 60.0
        checked += 1
    assert checked
    a = (links_run / "montecarlo.csv").read_text()
    assert a == (links_run.parent / "plain" / "montecarlo.csv").read_text()


def test_trade_tdm_writes_each_tasks_files(tmp_path):
    """`lunanav trade --tdm`: the LCNS pairs of the geometry task under tdm/<arch>/<set>/ and
    the ground links of the dynamic architecture's precision task under .../<window>/, each
    equal to what `lunanav run --tdm` writes for the same scenario."""
    (tmp_path / "s.toml").write_text(STUDY, encoding="utf-8")
    st = load_study(tmp_path / "s.toml")
    res = run_study(st, tmp_path / "out", scheduler="serial", plots=False, report=False,
                    tdm=True)
    root = tmp_path / "out" / "tdm"
    tdm_files = sorted(p.relative_to(root) for p in root.rglob("*.tdm"))
    assert set(tdm_files) <= {p.relative_to(root) for p in res.files if p.suffix == ".tdm"}
    lcns = [p for p in tdm_files if p.parts[0] == "lcns-5"]
    ground = [p for p in tdm_files if p.parts[0] == "ground"]
    assert lcns and all(p.parts[2] == "noise-free" and p.stem.endswith("_llo") for p in lcns)
    assert ground and all(p.parts[3] == "noise-free" and p.stem.startswith("DSA-")
                          for p in ground)
    seg = read_tdm(root / ground[0]).segments[0]
    assert seg.path == (1, 2, 1) and seg.participants[1] == "llo"
    # the same scenario run on its own writes the same link values
    tasks = study_tasks(st)
    task = next(t for (a, *_), t in tasks.precision.items() if a == "ground")
    loaded = validate_scenario_dict(task.spec["scenario"], file="x")
    run = lunanav.run(loaded, tmp_path / "single", plots=False, tdm=True)
    assert run is not None
    same = read_tdm(tmp_path / "single" / "tdm" / "noise-free" / ground[0].name).segments[0]
    for key, (ep, val) in seg.observations.items():
        np.testing.assert_array_equal(val, same.observations[key][1])
        np.testing.assert_array_equal(ep.tdb_s, same.observations[key][0].tdb_s)
