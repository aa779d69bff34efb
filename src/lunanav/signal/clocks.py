"""Clock models from power-law coefficients (h0, h-1, h-2) and relativistic clock effects.

Power law (one-sided PSD of the fractional frequency y, IEEE Std 1139-2008):

    S_y(f) = h0 + h_-1 / f + h_-2 / f^2                  white FM, flicker FM, random-walk FM

Allan variance (Barnes et al. 1971; Riley, NIST SP 1065, 2008, Table 3 with f_h >> 1/tau):

    sigma_y^2(tau) = h0 / (2 tau) + 2 ln2 h_-1 + (2 pi^2 / 3) h_-2 tau                   (1)

Two-state clock (phase x [s], frequency y [-]), x' = y + w_x, y' = w_y, white w_x, w_y with
spectral densities q_x = h0 / 2 and q_y = 2 pi^2 h_-2 (Brown & Hwang 1997, sec. 9.3; Zucca &
Tavella 2005, IEEE TUFFC 52, 289). Exact discrete process noise over dt:

    F = [[1, dt], [0, 1]]
    Q = [[q_x dt + q_y dt^3 / 3, q_y dt^2 / 2], [q_y dt^2 / 2, q_y dt]]                   (2)

Flicker FM has no finite-state form. ``flicker="brown-hwang"`` adds Brown & Hwang's
approximation 2 h_-1 dt^2 to Q_xx (it gives the right Allan variance floor at tau = dt only);
the default ``"ignore"`` drops it (say so in outputs). Multiply x by c for metres of range.

Named clock classes (:data:`CLOCKS`): the TCXO, OCXO and rubidium rows are the widely used
table of Brown & Hwang (1997), Table 9.1 (not available offline: quoted from the common
reproduction, marked as such). CSAC, USO, RAFS and MiniRAFS are converted here from their
datasheet / specification Allan deviation points with :func:`h_from_adev` (each source is in
the preset's ``source``; the point values were not re-checked against the datasheets offline
and are marked ``(TBC)``).

Relativity of an orbiting clock (IS-GPS-200 sec. 20.3.3.3.3.1; Ashby 2003, Living Rev. Rel.):

    dt_ecc = 2 sqrt(mu a) e sin E / c^2     periodic term: proper time lags by dt_ecc  (3)
    proper rate vs the central body's coordinate time: -(3 mu / (2 a)) / c^2 (mean)
    a surface clock (non-rotating sphere R):             -(mu / R) / c^2
    orbiter - surface: (mu / R - 3 mu / (2 a)) / c^2, zero at a = 1.5 R                    (4)
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from functools import partial

import numpy as np

from lunanav.core.constants import C_MPS, DAY_S, GM_MOON_M3S2, R_MOON_M
from lunanav.core.errors import LunanavError

__all__ = [
    "CLOCKS",
    "ClockModel",
    "adev",
    "clock_process_noise",
    "eccentricity_correction_s",
    "h_from_adev",
    "orbit_rate_vs_surface",
    "overlapping_adev",
    "simulate_clock",
    "time_transfer_error_ns",
]

_FLICKER = ("ignore", "brown-hwang")
_C2 = C_MPS**2


@dataclass(frozen=True)
class ClockModel:
    """Power-law clock: h0 [s], h_m1 (h_-1) [-], h_m2 (h_-2) [1/s]; name and source."""

    name: str
    h0: float
    h_m1: float
    h_m2: float
    source: str = ""

    def __post_init__(self):
        for k in ("h0", "h_m1", "h_m2"):
            v = getattr(self, k)
            if not (np.isfinite(v) and v >= 0):
                raise LunanavError(f"clock {self.name!r}: {k} must be finite and >= 0, got {v}")

    def adev(self, tau_s) -> np.ndarray:
        """Allan deviation sigma_y(tau), eq. (1)."""
        return adev(tau_s, self.h0, self.h_m1, self.h_m2)

    def process_noise(self, dt_s, flicker: str = "ignore") -> np.ndarray:
        """Q(dt) of eq. (2) [s^2, s, 1] for the state (x [s], y [-]); (..., 2, 2)."""
        return clock_process_noise(dt_s, self.h0, self.h_m1, self.h_m2, flicker)

    def process_noise_m(self, dt_s, flicker: str = "ignore") -> np.ndarray:
        """Q(dt) for the state (c x [m], c y [m/s]): c^2 Q."""
        return _C2 * self.process_noise(dt_s, flicker)


def adev(tau_s, h0: float, h_m1: float, h_m2: float) -> np.ndarray:
    """sigma_y(tau) = sqrt(h0/(2 tau) + 2 ln2 h_-1 + (2 pi^2/3) h_-2 tau), eq. (1)."""
    tau = np.asarray(tau_s, dtype=float)
    if np.any(tau <= 0):
        raise LunanavError("adev: tau_s must be > 0")
    var = h0 / (2.0 * tau) + 2.0 * np.log(2.0) * h_m1 + (2.0 * np.pi**2 / 3.0) * h_m2 * tau
    return np.sqrt(var)


def h_from_adev(tau_s, adev_values) -> tuple[float, float, float]:
    """(h0, h_-1, h_-2) fitted to Allan deviation points by non-negative least squares on
    sigma^2 = h0/(2 tau) + 2 ln2 h_-1 + (2 pi^2/3) h_-2 tau, each point weighted 1/sigma^2
    (relative error). Exact when given three points of a power-law clock."""
    tau = np.asarray(tau_s, dtype=float)
    sig = np.asarray(adev_values, dtype=float)
    if tau.shape != sig.shape or tau.ndim != 1 or tau.size < 1:
        raise LunanavError("h_from_adev: tau_s and adev_values must be 1-D of the same length")
    if np.any(tau <= 0) or np.any(sig <= 0):
        raise LunanavError("h_from_adev: tau_s and adev_values must be > 0")
    A = np.column_stack([1.0 / (2.0 * tau), np.full_like(tau, 2.0 * np.log(2.0)),
                         (2.0 * np.pi**2 / 3.0) * tau]) / sig[:, None] ** 2
    from scipy.optimize import nnls  # lazy: scipy.optimize costs ~0.3 s of every import

    h, _ = nnls(A, np.ones_like(tau))
    return float(h[0]), float(h[1]), float(h[2])


def clock_process_noise(dt_s, h0: float, h_m1: float, h_m2: float,
                        flicker: str = "ignore") -> np.ndarray:
    """Discrete process noise Q(dt) of the 2-state clock, eq. (2); dt any shape -> (..., 2, 2).

    q_x = h0/2, q_y = 2 pi^2 h_-2; flicker="brown-hwang" adds 2 h_-1 dt^2 to Q_xx."""
    if flicker not in _FLICKER:
        raise LunanavError(f"unknown flicker option {flicker!r}: allowed {', '.join(_FLICKER)}")
    dt = np.asarray(dt_s, dtype=float)
    if np.any(dt < 0):
        raise LunanavError("clock_process_noise: dt_s must be >= 0")
    qx, qy = h0 / 2.0, 2.0 * np.pi**2 * h_m2
    Q = np.empty(dt.shape + (2, 2))
    Q[..., 0, 0] = qx * dt + qy * dt**3 / 3.0
    if flicker == "brown-hwang":
        Q[..., 0, 0] += 2.0 * h_m1 * dt**2
    Q[..., 0, 1] = Q[..., 1, 0] = qy * dt**2 / 2.0
    Q[..., 1, 1] = qy * dt
    return Q


def simulate_clock(clock: ClockModel, dt_s: float, n: int, rng: np.random.Generator,
                   x0_s: float = 0.0, y0: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """(x [s], y [-]) of n samples dt_s apart: x_k+1 = F x_k + w_k, w ~ N(0, Q(dt)) of eq. (2)
    (white FM and random-walk FM only: flicker is not simulated)."""
    if not (dt_s > 0 and n >= 1):
        raise LunanavError("simulate_clock: dt_s must be > 0 and n >= 1")
    Q = clock.process_noise(dt_s)
    # 2x2 Cholesky Q = L L^T that also takes a singular Q (h0 = 0 or h_-2 = 0)
    l11 = np.sqrt(Q[0, 0])
    l21 = Q[1, 0] / l11 if l11 > 0 else 0.0
    L = np.array([[l11, 0.0], [l21, np.sqrt(max(Q[1, 1] - l21**2, 0.0))]])
    w = rng.standard_normal((n - 1, 2)) @ L.T
    y = y0 + np.concatenate([[0.0], np.cumsum(w[:, 1])])
    # x_k+1 = x_k + y_k dt + w_x,k
    x = x0_s + np.concatenate([[0.0], np.cumsum(y[:-1] * dt_s + w[:, 0])])
    return x, y


def overlapping_adev(x_s, dt_s: float, m) -> np.ndarray:
    """Overlapping Allan deviation from phase data x (NIST SP 1065 eq. 11) at tau = m dt:
    sigma^2 = sum (x_i+2m - 2 x_i+m + x_i)^2 / (2 (N - 2m) tau^2)."""
    x = np.asarray(x_s, dtype=float)
    out = []
    for mm in np.atleast_1d(m).astype(int):
        d = x[2 * mm:] - 2.0 * x[mm:-mm] + x[: -2 * mm]
        out.append(np.sqrt(np.mean(d**2) / (2.0 * (mm * dt_s) ** 2)))
    return np.array(out)


def eccentricity_correction_s(a_m, e, ecc_anomaly_rad, mu_m3s2: float = GM_MOON_M3S2):
    """Periodic relativistic clock term of an eccentric orbit, eq. (3): 2 sqrt(mu a) e sin E / c^2
    [s]. The orbiting clock's proper time lags its mean (secular) rate by this amount, so it
    is added to the clock's reading to correct it; it equals -dt_r of IS-GPS-200
    (dt_r = F e sqrt(A) sin E, F = -2 sqrt(mu)/c^2)."""
    return 2.0 * np.sqrt(mu_m3s2 * np.asarray(a_m, dtype=float)) * np.asarray(e) * np.sin(
        ecc_anomaly_rad) / _C2


def orbit_rate_vs_surface(a_m, mu_m3s2: float = GM_MOON_M3S2, r_surface_m: float = R_MOON_M):
    """Mean fractional rate of an orbiting clock minus a surface clock, eq. (4):
    (mu/R - 3 mu/(2 a)) / c^2 [-] (times DAY_S for s/day). Earth tides, the Moon's rotation
    (1e-16) and J2 are not included."""
    a = np.asarray(a_m, dtype=float)
    if np.any(a <= 0):
        raise LunanavError("orbit_rate_vs_surface: a_m must be > 0")
    return (mu_m3s2 / r_surface_m - 1.5 * mu_m3s2 / a) / _C2


def time_transfer_error_ns(clock_bias_sigma_m, k: float = 3.0) -> np.ndarray:
    """Receiver time-transfer error [ns] at k sigma from the filter's clock-bias sigma [m]:
    k sigma / c (the scale, e.g. LRT or TCL, is the one the clock states are referred to)."""
    return k * np.asarray(clock_bias_sigma_m, dtype=float) / C_MPS * 1e9


def _from_points(name: str, tau, sig, source: str) -> ClockModel:
    h0, h1, h2 = h_from_adev(tau, sig)
    return ClockModel(name, h0, h1, h2, source)


class _ClockTable(Mapping):
    """name -> ClockModel, in the order given; a row given as `partial(_from_points, ...)` is
    fitted on its first access, not at import (scipy.optimize, for `h_from_adev`, costs
    0.2-0.3 s of every command's start-up: docs/performance.md). Same values as fitting at
    import: the fit is the same call on the same points."""

    def __init__(self, rows: dict):
        self._rows = dict(rows)

    def __getitem__(self, name: str) -> ClockModel:
        row = self._rows[name]
        if isinstance(row, partial):
            row = self._rows[name] = row()
        return row

    def __iter__(self):
        return iter(self._rows)

    def __len__(self) -> int:
        return len(self._rows)

    def __repr__(self) -> str:
        return f"CLOCKS({', '.join(self._rows)})"


#: Named clock classes (see the module docstring for the status of each source).
CLOCKS: Mapping[str, ClockModel] = _ClockTable({
    "tcxo": ClockModel("tcxo", 2e-19, 7e-21, 2e-20,
                       "Brown & Hwang 1997 Table 9.1, compensated crystal (quoted, TBC)"),
    "ocxo": ClockModel("ocxo", 8e-20, 2e-21, 4e-23,
                       "Brown & Hwang 1997 Table 9.1, ovenized crystal (quoted, TBC)"),
    "rubidium": ClockModel("rubidium", 2e-20, 7e-24, 4e-29,
                           "Brown & Hwang 1997 Table 9.1, rubidium (quoted, TBC)"),
    "csac": partial(_from_points, "csac", [1.0, 10.0, 100.0, DAY_S],
                    [3e-10, 1e-10, 3e-11, 1e-11],
                    "Microchip SA.45s CSAC datasheet: ADEV 3e-10 @1 s, 1e-10 @10 s, "
                    "3e-11 @100 s; 1e-11 @1 d assumed (TBC)"),
    "uso": partial(_from_points, "uso", [1.0, 10.0, 100.0, DAY_S],
                   [2e-13, 2e-13, 2e-13, 1e-12],
                   "deep-space USO class (e.g. LRO/GRAIL-type quartz USO): 2e-13 "
                   "flicker floor 1-100 s, 1e-12 @1 d (assumption, TBC)"),
    "rafs": partial(_from_points, "rafs", [1.0, 100.0, 1e4, DAY_S],
                    [5e-12, 5e-13, 5e-14, 3e-14],
                    "Galileo RAFS specification: 5e-12/sqrt(tau), flicker floor 3e-14 "
                    "(quoted, TBC)"),
    "minirafs": partial(_from_points, "minirafs", [1.0, 100.0, 1e4, DAY_S],
                        [1e-11, 1e-12, 1e-13, 5e-14],
                        "miniaturised RAFS class proposed for lunar navigation "
                        "satellites: 1e-11/sqrt(tau), floor 5e-14 (assumption, TBC)"),
})
