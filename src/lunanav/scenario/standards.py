"""Issue 14 in the scenario chain: the signal preset and tracked channel, the SISE preset, the
named receiver clock, the received-power check and the time scale of the outputs.

Each function turns the scenario keys into the objects of the numeric stages
(`lunanav.signal.lsis_afs`, `lunanav.signal.clocks`, `lunanav.core.lunar_time`) or into output
attributes; `lunanav.scenario.build`, `.checks` and `.run` call them with a line each. With none
of the keys set, every function returns today's objects (the seed's BPSK(10), the [sise] 1-sigma
values, the [filter] process noise), so existing scenarios give the same outputs.
Numbers and their sources: docs/standards.md.
"""

from __future__ import annotations

import numpy as np

from lunanav.core.constants import BOLTZMANN_DBW_PER_K_HZ, C_MPS, DAY_S, GM_MOON_M3S2
from lunanav.scenario.schema import LoadedScenario
from lunanav.signal.antenna import DEFAULT_RECEIVE_PATTERN, GainPattern
from lunanav.signal.clocks import (
    CLOCKS,
    eccentricity_correction_s,
    orbit_rate_vs_surface,
    time_transfer_error_ns,
)
from lunanav.signal.lsis_afs import (
    SIGNALS,
    SISE_SPECS,
    SignalSpec,
    coherent_integration_s,
    lsis_afs,
    received_power_check,
)
from lunanav.signal.noise import CombinedLoops, TrackingLoops
from lunanav.signal.sise import SiseModel

# every output dataset's time coordinate is UTC (datetime64); tdb_s is TDB (SPICE ET)
OUTPUT_TIME_SCALE = "UTC"


def signal_spec(loaded: LoadedScenario) -> SignalSpec | None:
    """The [payload] signal preset (lsis-afs with its iq_power_split), None without one."""
    p = loaded.model.payload
    if p.signal is None:
        return None
    if p.signal == "lsis-afs" and p.iq_power_split is not None:
        return lsis_afs(p.iq_power_split)
    return SIGNALS[p.signal]


def carrier_and_chip_rate_hz(loaded: LoadedScenario) -> tuple[float, float]:
    """Carrier [Hz] for the link budget and the chip rate of the (first) component [Hz]."""
    spec, p = signal_spec(loaded), loaded.model.payload
    if spec is None:
        return p.frequency_hz, p.chip_rate_hz
    return spec.carrier_hz, spec.components[0].chip_rate_hz


def channel_loops(loaded: LoadedScenario, base: TrackingLoops) -> TrackingLoops | CombinedLoops:
    """The loops of the tracked channel: `base` (the [receiver] loops) unchanged without a
    signal preset; else the component's chip rate, its C/N0 share (10 log10 p) and T_i limited
    to the symbol length on a data channel; "combined": pilot and data fused."""
    spec = signal_spec(loaded)
    if spec is None:
        return base
    channel = loaded.model.receiver.channel or "pilot"
    if channel == "combined" and len(spec.components) == 1:
        channel = "pilot"  # one component: nothing to combine (as lsis_afs.tracking_noise)
    chans = ("pilot", "data") if channel == "combined" else (channel,)
    parts = []
    for ch in chans:
        comp = spec.component(ch)
        parts.append(TrackingLoops(
            bl_hz=base.bl_hz, ti_s=coherent_integration_s(comp, base.ti_s),
            d_chips=base.d_chips, chip_rate_hz=comp.chip_rate_hz, carrier_hz=spec.carrier_hz,
            wavelength_m=base.wavelength_m, f_switch_dbhz=base.f_switch_dbhz,
            cn0_offset_db=10.0 * np.log10(comp.power_fraction)))
    return parts[0] if len(parts) == 1 else CombinedLoops(tuple(parts))


def sise_from_preset(loaded: LoadedScenario, sise: SiseModel) -> SiseModel:
    """[sise] preset: orbit/clock 1-sigma from the specification (bound / q, split by
    clock_share); the rates from the spec where it bounds velocity, else the section's."""
    s = loaded.model.sise
    if s is None or s.preset is None:
        return sise
    spec = SISE_SPECS[s.preset]
    m = spec.to_sise_model(s.clock_share)
    if spec.velocity_mps is None:
        return SiseModel(orbit_m=m.orbit_m, clock_m=m.clock_m,
                         orbit_rate_mps=sise.orbit_rate_mps, clock_drift_mps=sise.clock_drift_mps)
    return m


def clock_process_noise(loaded: LoadedScenario) -> dict[str, float]:
    """[receiver] clock -> the kinematic filter's clock densities {clock_m, drift_mps}.

    The continuous model of `lunanav.estimation.ekf.process_noise` gives the clock pair
    Q = [[s_c^2 T + s_d^2 T^3/3, s_d^2 T^2/2], [., s_d^2 T]]; the power-law clock's
    Q = c^2 [[q_x T + q_y T^3/3, q_y T^2/2], [., q_y T]] with q_x = h0/2, q_y = 2 pi^2 h-2
    (`lunanav.signal.clocks`, Brown & Hwang 1997 sec. 9.3), so s_c = c sqrt(h0/2) m/sqrt(s) and
    s_d = c sqrt(2 pi^2 h-2) m/s/sqrt(s) make them equal (flicker FM h-1 dropped). Empty
    without a named clock."""
    name = loaded.model.receiver.clock
    if name is None:
        return {}
    clk = CLOCKS[name]
    return {"clock_m": C_MPS * np.sqrt(clk.h0 / 2.0),
            "drift_mps": C_MPS * np.sqrt(2.0 * np.pi**2 * clk.h_m2)}


def dynamic_clock_q(loaded: LoadedScenario):
    """[receiver] clock -> the dynamic filter's receiver clock Q(|dt|) (2, 2) [m^2, m^2/s,
    m^2/s^2] of (offset m, drift m/s): `ClockModel.process_noise_m`, the exact two-state form
    c^2 [[q_x T + q_y T^3/3, q_y T^2/2], [., q_y T]], q_x = h0/2, q_y = 2 pi^2 h-2 (Brown &
    Hwang 1997 sec. 9.3; flicker h-1 dropped). None without a named clock (today's noise)."""
    name = loaded.model.receiver.clock
    return None if name is None else CLOCKS[name].process_noise_m


def apply_named_clock(loaded: LoadedScenario, models) -> None:
    """Give the one-way measurement models of a dynamic user (LCNS, weak GNSS, uplink, or the
    shared clock; `Sampled` wrappers by their inner model) the named clock's Q: their clock
    random walk (``clock_noise``, ``shared_clock_noise``, ``clock_walk_m``) is then unused."""
    q = dynamic_clock_q(loaded)
    if q is None:
        return
    for mdl in models:
        getattr(mdl, "inner", mdl).clock_q = q


def received_power_dbw(loaded: LoadedScenario, cn0_dbhz, elevation_deg, t_sys_k: float):
    """Received power at a 0 dBic reference antenna [dBW] (T,U,S), NaN where not visible:
    P = C/N0 + 10 log10(k T_sys) - G_rx(90 deg - elevation) + L_other, i.e. the link budget's
    EIRP + G_tx(off-nadir) - L_fs (`lunanav.signal.linkbudget.cn0_dbhz`) without the receive
    antenna's pattern and the receiver's losses."""
    r = loaded.model.receiver
    pattern = (GainPattern(r.antenna_pattern.off_boresight_deg, r.antenna_pattern.gain_dbi)
               if r.antenna_pattern is not None else DEFAULT_RECEIVE_PATTERN)
    cn0 = np.asarray(cn0_dbhz, dtype=float)
    seen = np.isfinite(cn0)
    off_bs = np.radians(90.0 - np.where(seen, elevation_deg, 0.0))
    p = (cn0 + BOLTZMANN_DBW_PER_K_HZ + 10.0 * np.log10(t_sys_k)
         - pattern.gain_dbi(off_bs) + r.other_losses_db)
    return np.where(seen, p, np.nan)


def add_received_power(loaded: LoadedScenario, ds, t_sys_k: float) -> None:
    """results.nc with a signal preset that has a received-power window: received_power_dbw
    (T,U,S), the masks below/above, and the fraction of visible (t,u,s) outside (attrs)."""
    spec = signal_spec(loaded)
    if spec is None or spec.min_received_power_dbw is None:
        return
    p = received_power_dbw(loaded, ds["cn0_dbhz"].values, ds["elevation_deg"].values, t_sys_k)
    chk = received_power_check(p, spec)
    tus = ("time", "user", "satellite")
    ds["received_power_dbw"] = (tus, p, {
        "units": "dBW", "long_name": "received power at a 0 dBic RHCP reference antenna "
        "(EIRP + G_tx - L_fs), NaN where not visible"})
    ds["received_power_below_spec"] = (tus, chk["below"], {
        "long_name": f"visible and below {spec.min_received_power_dbw:g} dBW"})
    ds["received_power_above_spec"] = (tus, chk["above"], {
        "long_name": f"visible and above {spec.max_received_power_dbw:g} dBW"})
    n = max(int(np.isfinite(p).sum()), 1)
    ds.attrs.update({
        "received_power_window_dbw": f"{spec.min_received_power_dbw:g} .. "
                                     f"{spec.max_received_power_dbw:g} (TBC)",
        "received_power_fraction_below": float(chk["below"].sum() / n),
        "received_power_fraction_above": float(chk["above"].sum() / n),
        "received_power_reference": "0 dBic RHCP antenna, before [receiver] other_losses_db "
                                    "(assumption, docs/standards.md)",
    })


def signal_attrs(loaded: LoadedScenario) -> dict:
    """results.nc / precision.nc attributes: the signal, tracked channel and its loops."""
    spec = signal_spec(loaded)
    out = {"time_scale": OUTPUT_TIME_SCALE}
    if spec is not None:
        r = loaded.model.receiver
        comps = "; ".join(f"{c.name} {c.modulation} {c.chip_rate_hz / 1e6:g} Mchip/s "
                          f"{c.power_fraction:g} of the power"
                          + ("" if c.is_pilot else f", {c.symbol_rate_sps:g} sym/s")
                          for c in spec.components)
        out.update({
            "signal": spec.name, "signal_carrier_hz": spec.carrier_hz,
            "signal_eirp_dbw": float(loaded.model.payload.eirp_dbw),
            "signal_components": comps, "signal_polarisation": spec.polarisation,
            "signal_source": spec.source, "signal_assumptions": "; ".join(spec.assumptions),
            "tracked_channel": r.channel or "pilot",
            "tracking_noise": "seed eqs. 20-21 per component at its chip rate and C/N0 share; "
                              "T_i <= symbol length on data; combined = inverse-variance fusion",
        })
    return out


def filter_attrs(loaded: LoadedScenario) -> dict:
    """precision.nc attributes: SISE preset (1-sigma conversion) and the receiver clock."""
    out = {"time_scale": OUTPUT_TIME_SCALE}
    s = loaded.model.sise
    if s is not None and s.preset is not None:
        spec = SISE_SPECS[s.preset]
        bound = (f"{spec.sigmas:g} sigma" if spec.sigmas is not None
                 else f"{spec.probability:.0%} ({spec.dimension}-D)")
        out.update({
            "sise_preset": spec.name, "sise_spec_position_m": spec.position_m,
            "sise_spec_bound": bound, "sise_quantile": spec.quantile,
            "sise_sigma_1d_m": spec.sigma_position_m, "sise_clock_share": s.clock_share,
            "sise_conversion": "range-domain 1-sigma = bound / q; orbit per axis "
                               "sqrt(1 - clock_share) sigma, clock sqrt(clock_share) sigma",
            "sise_spec_source": f"{spec.source} ({spec.status})"})
        if spec.velocity_mps is not None:
            out["sise_sigma_1d_mps"] = spec.sigma_velocity_mps
    clk = loaded.model.receiver.clock
    if clk is not None:
        c = CLOCKS[clk]
        q = clock_process_noise(loaded)
        out.update({"clock_model": clk, "clock_h0": c.h0, "clock_h_m1": c.h_m1,
                    "clock_h_m2": c.h_m2, "clock_source": c.source,
                    "clock_process_noise": f"clock {q['clock_m']:.4g} m/sqrt(s), drift "
                    f"{q['drift_mps']:.4g} m/s/sqrt(s) (h0, h-2; flicker h-1 dropped)"})
    return out


def time_transfer_3sigma_ns(clock_3sigma_m) -> np.ndarray:
    """Receiver time-transfer error [ns, 3 sigma] = 3 sigma_b / c (clock bias in metres)."""
    return time_transfer_error_ns(np.asarray(clock_3sigma_m, dtype=float) / 3.0, k=3.0)


def add_filter_outputs(loaded: LoadedScenario, ds) -> None:
    """precision.nc: the attributes of :func:`filter_attrs` and `time_transfer_3sigma_ns`."""
    ds.attrs.update(filter_attrs(loaded))
    ds["time_transfer_3sigma_ns"] = (("time", "user"), time_transfer_3sigma_ns(
        ds["clock_3sigma_m"].values), {"units": "ns", "long_name": "receiver time-transfer "
        "error, 3-sigma (clock bias / c) against the constellation's time scale (LRT/TCL "
        "when the system time is lunar; docs/standards.md)"})


def add_satellite_clock_relativity(loaded: LoadedScenario, ds) -> None:
    """results.nc with a signal preset: the relativistic terms of each satellite's clock from
    its osculating two-body orbit about the Moon (MOON_ICRF states):

        1/a = 2/r - v^2/mu,  e sin E = r.v / sqrt(mu a),  e cos E = 1 - r/a
        periodic (eccentricity) term 2 sqrt(mu a) e sin E / c^2 (= 2 r.v / c^2)
        mean rate against a surface clock (mu/R - 3 mu/(2a)) / c^2

    (`lunanav.signal.clocks`, eqs. 3-4; IS-GPS-200's F term for the Moon)."""
    if signal_spec(loaded) is None:
        return
    r_vec, v_vec = ds["sat_pos_m"].values, ds["sat_vel_mps"].values
    r = np.linalg.norm(r_vec, axis=-1)
    a = 1.0 / (2.0 / r - np.sum(v_vec**2, axis=-1) / GM_MOON_M3S2)
    bound = a > 0  # hyperbolic states have no periodic term of this form
    a_ok = np.where(bound, a, np.nan)
    esin = np.sum(r_vec * v_vec, axis=-1) / np.sqrt(GM_MOON_M3S2 * a_ok)
    ecos = 1.0 - r / a_ok
    e, E = np.hypot(esin, ecos), np.arctan2(esin, ecos)
    ts = ("time", "satellite")
    ds["sat_clock_eccentricity_ns"] = (ts, eccentricity_correction_s(a_ok, e, E) * 1e9, {
        "units": "ns", "long_name": "periodic relativistic clock term 2 sqrt(mu a) e sin E / "
        "c^2 of the osculating lunar orbit (to add to the satellite clock's reading)"})
    ds["sat_clock_rate_vs_surface_us_per_day"] = (
        ts, orbit_rate_vs_surface(np.where(bound, a, np.inf)) * DAY_S * 1e6 * np.where(
            bound, 1.0, np.nan), {"units": "us/day", "long_name": "mean rate of the satellite "
                                  "clock minus a clock on the 1737.4 km sphere (mu/R - 3 mu/2a)"
                                  " / c^2, osculating a"})
