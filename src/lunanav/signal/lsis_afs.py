"""Navigation signals as specified: the LunaNet AFS (LSIS-AFS) and the ESA seed's BPSK(10).

LunaNet Augmented Forward Signal (LSIS-AFS Vol. A v1.0, NASA/ESA/JAXA 2025; the document was
not available offline: the values below are those quoted in issue 14 and are marked TBC where
the standard itself says TBC or where we could not check them):

    carrier          2492.028 MHz (= 2436 x 1.023 MHz), RHCP
    AFS-I (data)     BPSK(1): 1.023 Mchip/s, 500 symbol/s  -> symbol length 2 ms
    AFS-Q (pilot)    BPSK(5): 5.115 Mchip/s, no data
    I/Q power split  equal power (0.5 / 0.5) - ASSUMPTION (TBC), a parameter
    received power   -160 dBW min .. -147 dBW max at the lunar surface (TBC), taken to be at
                     the output of a 0 dBic RHCP antenna, as GNSS ICDs specify (ASSUMPTION)

ESA seed "lcns-bpsk10" (ESA LCNS lander study, Table 2 and Table 3): one BPSK(10) signal,
10.23 Mchip/s, carrier 2.491 GHz, all the power in one component, coherent integration 20 ms
(the seed models it like a pilot: no data-bit limit).

Tracking noise. The receiver tracks one channel: the pilot, the data, or both combined. Each
component carries its share of the total C/N0 (C/N0_k = C/N0 + 10 log10 p_k) and is tracked
with the DLL/FLL formulas of :mod:`lunanav.signal.noise` (seed eqs. 20-21, Kaplan & Hegarty)
at its own chip length c / f_chip. The coherent integration time is limited by the symbol
length on a data channel (T_i <= 1 / R_sym = 2 ms for AFS-I) and not limited on a pilot (the
user's T_i, default 20 ms as the seed's Table 3). "combined" fuses independent data and pilot
estimates (thermal noise on I and Q is independent) by inverse variance:
sigma = (sigma_p^-2 + sigma_d^-2)^(-1/2).

SISE specifications (:data:`SISE_SPECS`): values as quoted in issue 14 (LSIS: <= 40 m,
<= 1 cm/s, 95 %, TBC; Moonlight IOC 20 m 95 %, FOC 10 m 95 %; LCRNS 13.43 m 3 sigma). They
are read as range-domain (1-D, along the line of sight) errors, the quantity lunanav's
:mod:`lunanav.signal.sise` maps onto each pseudorange (u^T Sigma_orb u + sigma_clk^2). The
model's 1 sigma is value / q with q = 1.95996 for a 95 % 1-D Gaussian (q = 2.79548 if a
spec is a 3-D 95 % radius with equal per-axis sigma, q = 3 for "3 sigma").
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from lunanav.core.errors import LunanavError
from lunanav.signal.linkbudget import free_space_loss_db
from lunanav.signal.noise import TrackingLoops, dll_sigma_m, fll_sigma_mps
from lunanav.signal.sise import SiseModel

__all__ = [
    "CHANNELS",
    "LCNS_BPSK10",
    "LSIS_AFS",
    "SIGNALS",
    "SISE_SPECS",
    "SignalComponent",
    "SignalSpec",
    "SiseSpec",
    "coherent_integration_s",
    "component_cn0_dbhz",
    "received_power_check",
    "received_power_dbw",
    "tracking_loops",
    "tracking_noise",
]

CHANNELS = ("pilot", "data", "combined")


@dataclass(frozen=True)
class SignalComponent:
    """One component: chip rate [chip/s], symbol rate [symbol/s] (None: pilot), share of the
    total power [-], and its modulation name."""

    name: str
    modulation: str
    chip_rate_hz: float
    power_fraction: float
    symbol_rate_sps: float | None = None

    def __post_init__(self):
        if not self.chip_rate_hz > 0:
            raise LunanavError(f"signal component {self.name}: chip_rate_hz must be > 0")
        if not 0 < self.power_fraction <= 1:
            raise LunanavError(f"signal component {self.name}: power_fraction must be in (0, 1]")
        if self.symbol_rate_sps is not None and not self.symbol_rate_sps > 0:
            raise LunanavError(f"signal component {self.name}: symbol_rate_sps must be > 0")

    @property
    def is_pilot(self) -> bool:
        return self.symbol_rate_sps is None

    @property
    def coherent_limit_s(self) -> float | None:
        """Longest coherent integration without a data-bit transition: 1 / R_sym (None: pilot)."""
        return None if self.symbol_rate_sps is None else 1.0 / self.symbol_rate_sps


@dataclass(frozen=True)
class SignalSpec:
    """A navigation signal: carrier [Hz], components, polarisation, received-power window at
    the lunar surface [dBW] (None where not specified) and the source of every number."""

    name: str
    carrier_hz: float
    components: tuple[SignalComponent, ...]
    polarisation: str = "RHCP"
    min_received_power_dbw: float | None = None
    max_received_power_dbw: float | None = None
    source: str = ""
    assumptions: tuple[str, ...] = field(default_factory=tuple)

    def __post_init__(self):
        total = sum(c.power_fraction for c in self.components)
        if not self.components or abs(total - 1.0) > 1e-9:
            raise LunanavError(f"signal {self.name}: component power fractions must sum to 1, "
                               f"got {total:g}")

    def component(self, channel: str) -> SignalComponent:
        """The pilot or the data component (a single-component signal serves both)."""
        if channel not in ("pilot", "data"):
            raise LunanavError(f"unknown channel {channel!r}: allowed {', '.join(CHANNELS)}")
        want_pilot = channel == "pilot"
        for comp in self.components:
            if comp.is_pilot == want_pilot:
                return comp
        if len(self.components) == 1:
            return self.components[0]
        raise LunanavError(f"signal {self.name} has no {channel} component")


def lsis_afs(iq_power_split: float = 0.5) -> SignalSpec:
    """The LSIS-AFS preset; `iq_power_split` = share of the total power on AFS-I (data)."""
    return SignalSpec(
        name="lsis-afs",
        carrier_hz=2492.028e6,
        components=(
            SignalComponent("AFS-I", "BPSK(1)", 1.023e6, iq_power_split, symbol_rate_sps=500.0),
            SignalComponent("AFS-Q", "BPSK(5)", 5.115e6, 1.0 - iq_power_split),
        ),
        min_received_power_dbw=-160.0,
        max_received_power_dbw=-147.0,
        source="LSIS-AFS Vol. A v1.0 (2025) as quoted in issue 14: 2492.028 MHz, AFS-I BPSK(1) "
               "500 sym/s, AFS-Q BPSK(5) pilot, RHCP, -160..-147 dBW at the surface (TBC)",
        assumptions=(f"I/Q power split {iq_power_split:g}/{1 - iq_power_split:g} (TBC)",
                     "received power referred to a 0 dBic RHCP antenna"),
    )


LSIS_AFS = lsis_afs()
LCNS_BPSK10 = SignalSpec(
    name="lcns-bpsk10",
    carrier_hz=2.491e9,
    components=(SignalComponent("BPSK(10)", "BPSK(10)", 10.23e6, 1.0),),
    source="ESA LCNS lander navigation study (seed), Table 2 (11.5 dBW EIRP, BPSK(10), "
           "2.491 GHz) and Table 3 (T_i 20 ms, B_L 0.5 Hz, d 1 chip)",
    assumptions=("no data-bit limit on coherent integration (the seed's Table 3 uses 20 ms)",),
)
SIGNALS = {"lsis-afs": LSIS_AFS, "lcns-bpsk10": LCNS_BPSK10}


def coherent_integration_s(component: SignalComponent, requested_ti_s: float) -> float:
    """T_i used on `component`: min(requested, 1 / R_sym) on data, the request on a pilot."""
    if not requested_ti_s > 0:
        raise LunanavError(f"coherent integration time must be > 0 s, got {requested_ti_s}")
    limit = component.coherent_limit_s
    return requested_ti_s if limit is None else min(requested_ti_s, limit)


def component_cn0_dbhz(total_cn0_dbhz, component: SignalComponent) -> np.ndarray:
    """C/N0 of one component: total C/N0 + 10 log10(power fraction) [dBHz]."""
    return np.asarray(total_cn0_dbhz, dtype=float) + 10.0 * np.log10(component.power_fraction)


def tracking_loops(spec: SignalSpec, channel: str, ti_s: float = 0.020, bl_hz: float = 0.5,
                   d_chips: float = 1.0, **kwargs) -> TrackingLoops:
    """noise.TrackingLoops for the pilot or data channel of `spec`: its chip rate, the carrier,
    T_i limited as in :func:`coherent_integration_s`; other TrackingLoops fields via kwargs."""
    comp = spec.component(channel)
    return TrackingLoops(bl_hz=bl_hz, ti_s=coherent_integration_s(comp, ti_s), d_chips=d_chips,
                         chip_rate_hz=comp.chip_rate_hz, carrier_hz=spec.carrier_hz, **kwargs)


def tracking_noise(total_cn0_dbhz, spec: SignalSpec = LSIS_AFS, channel: str = "pilot",
                   ti_s: float = 0.020, bl_hz: float = 0.5, d_chips: float = 1.0,
                   **kwargs) -> tuple[np.ndarray, np.ndarray]:
    """(sigma_pseudorange_m, sigma_rate_mps) for the tracked channel; any shape of C/N0
    (typically (T, U, S)), NaN where C/N0 is NaN. `total_cn0_dbhz` is the whole signal's."""
    if channel not in CHANNELS:
        raise LunanavError(f"unknown channel {channel!r}: allowed {', '.join(CHANNELS)}")
    if channel == "combined" and len(spec.components) == 1:
        channel = "pilot"  # one component: nothing to combine
    if channel == "combined":
        (pr_p, rr_p), (pr_d, rr_d) = (
            tracking_noise(total_cn0_dbhz, spec, ch, ti_s, bl_hz, d_chips, **kwargs)
            for ch in ("pilot", "data"))
        # inverse-variance fusion of independent estimates
        return (1.0 / np.sqrt(pr_p**-2 + pr_d**-2), 1.0 / np.sqrt(rr_p**-2 + rr_d**-2))
    loops = tracking_loops(spec, channel, ti_s, bl_hz, d_chips, **kwargs)
    cn0 = component_cn0_dbhz(total_cn0_dbhz, spec.component(channel))
    return dll_sigma_m(cn0, loops), fll_sigma_mps(cn0, loops)


def received_power_dbw(range_m, frequency_hz: float, eirp_dbw, tx_gain_dbi=0.0,
                       other_losses_db=0.0, rx_gain_dbic=0.0) -> np.ndarray:
    """Received signal power P_r = EIRP + G_tx - L_fs(d, f) - L_other + G_rx [dBW]
    (G_rx = 0 dBic: the reference antenna of a received-power specification)."""
    return (np.asarray(eirp_dbw, dtype=float) + tx_gain_dbi
            - free_space_loss_db(range_m, frequency_hz) - other_losses_db + rx_gain_dbic)


def received_power_check(power_dbw, spec: SignalSpec = LSIS_AFS) -> dict[str, np.ndarray]:
    """Masks against the spec's window: 'below' (P < min), 'above' (P > max), 'within'.
    NaN or -inf power (not visible, outside the beam) is in none of them."""
    p = np.asarray(power_dbw, dtype=float)
    seen = np.isfinite(p)
    lo = -np.inf if spec.min_received_power_dbw is None else spec.min_received_power_dbw
    hi = np.inf if spec.max_received_power_dbw is None else spec.max_received_power_dbw
    below = seen & (p < lo)
    above = seen & (p > hi)
    return {"below": below, "above": above, "within": seen & ~below & ~above}


@dataclass(frozen=True)
class SiseSpec:
    """A SISE specification: position [m] and velocity [m/s] bound at `probability` (or
    `sigmas` for an n-sigma bound) in `dimension` dimensions (1: range domain)."""

    name: str
    position_m: float
    velocity_mps: float | None
    probability: float | None = 0.95
    sigmas: float | None = None
    dimension: int = 1
    status: str = "TBC"
    source: str = ""

    def __post_init__(self):
        if (self.probability is None) == (self.sigmas is None):
            raise LunanavError(f"SISE spec {self.name}: give exactly one of probability, sigmas")
        if self.dimension not in (1, 2, 3):
            raise LunanavError(f"SISE spec {self.name}: dimension must be 1, 2 or 3")

    @property
    def quantile(self) -> float:
        """q such that bound = q sigma: sqrt(chi2_k^-1(P)) (1.95996 for 95 % 1-D), or n."""
        if self.sigmas is not None:
            return float(self.sigmas)
        from scipy.stats import chi2  # lazy: scipy.stats costs ~0.5 s of every import

        return float(np.sqrt(chi2.ppf(self.probability, self.dimension)))

    @property
    def sigma_position_m(self) -> float:
        """1 sigma per dimension [m] = bound / q."""
        return self.position_m / self.quantile

    @property
    def sigma_velocity_mps(self) -> float | None:
        return None if self.velocity_mps is None else self.velocity_mps / self.quantile

    def to_sise_model(self, clock_share: float = 0.5, default_velocity_mps: float = 0.0,
                      ) -> SiseModel:
        """lunanav SiseModel whose range-domain variance (isotropic orbit + clock) equals
        sigma^2: clock variance = share sigma^2, orbit per-axis variance = (1 - share) sigma^2;
        the same split for the rate. Missing velocity spec -> `default_velocity_mps` (1 sigma)."""
        if not 0 <= clock_share <= 1:
            raise LunanavError("clock_share must be in [0, 1]")
        s = self.sigma_position_m
        v = self.sigma_velocity_mps
        v = default_velocity_mps if v is None else v
        return SiseModel(orbit_m=s * np.sqrt(1 - clock_share), clock_m=s * np.sqrt(clock_share),
                         orbit_rate_mps=v * np.sqrt(1 - clock_share),
                         clock_drift_mps=v * np.sqrt(clock_share))


SISE_SPECS = {
    "lsis": SiseSpec("lsis", 40.0, 0.01, probability=0.95, status="TBC",
                     source="LSIS (LunaNet SIS standard) as quoted in issue 14"),
    "moonlight-ioc": SiseSpec("moonlight-ioc", 20.0, None, probability=0.95, status="target",
                              source="ESA Moonlight initial operational capability, issue 14"),
    "moonlight-foc": SiseSpec("moonlight-foc", 10.0, None, probability=0.95, status="target",
                              source="ESA Moonlight full operational capability, issue 14"),
    "lcrns": SiseSpec("lcrns", 13.43, None, probability=None, sigmas=3.0, status="spec",
                      source="NASA LCRNS SISE 13.43 m (3 sigma), issue 14"),
}
