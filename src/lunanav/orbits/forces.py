"""Forces on a lunar orbiter in MOON_ICRF: Moon gravity field, Earth/Sun third body, SRP.

Accelerations are in m/s^2 on (N, 3) positions in metres, Moon-centred, ICRF axes.

- Moon: `lunanav.orbits.gravity.SphericalHarmonicField` (degree 0 = point mass), evaluated in
  MOON_PA: r_pa = R^T r, a = R a_pa with R = rotation MOON_PA -> MOON_ICRF.
- Third body b at r_b (relative to the Moon): the direct attraction minus the Moon's own
  acceleration towards b (the indirect term, the Moon-centred frame is not inertial),
      a = GM_b ((r_b - r)/|r_b - r|^3 - r_b/|r_b|^3),
  evaluated without cancellation with Battin's f(q) (Battin 1999, sec. 8.4):
      q = r.(r - 2 r_b)/|r_b|^2,  f(q) = q (3 + 3q + q^2) / (1 + (1 + q)^(3/2)),
      a = -GM_b/|r_b - r|^3 (r + f(q) r_b).
- Solar radiation pressure (cannonball): a = -nu P_sun (1 AU/|d|)^2 Cr (A/m) d/|d|,
  d = r_sun - r, P_sun = 4.56e-6 N/m^2 at 1 AU, nu = visible fraction of the solar disc
  with a conical (penumbra, Montenbruck & Gill 2000 sec. 3.4.2) or cylindrical Moon and
  Earth shadow (the two fractions multiply).

`ForceModel` precomputes the Earth and Sun positions and the MOON_PA rotation on a uniform
TDB grid (default 1200 s) and evaluates piecewise cubics from then on (positions: not-a-knot
cubic spline; rotation: cubic Hermite from R and dR). Interpolation errors, checked in
tests/test_forces.py, are below 1 mm for the bodies and 1e-12 rad for the rotation at the
default step. All evaluation is compiled (numba); `kernel_args` feeds numerical.py.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numba as nb
import numpy as np

from lunanav.core.constants import GM_EARTH_M3S2, GM_SUN_M3S2, R_MOON_M
from lunanav.core.ephemeris import default_ephemeris
from lunanav.core.epochs import Epoch
from lunanav.core.frames import rotation_to_icrf
from lunanav.orbits.gravity import SphericalHarmonicField, sh_point

AU_M = 149_597_870_700.0  # IAU 2012
P_SUN_1AU_NPM2 = 4.56e-6  # solar radiation pressure at 1 AU, N/m^2
R_SUN_M = 695_700e3  # IAU 2015 nominal solar radius
R_EARTH_M = 6_378_137.0  # equatorial radius (shadow cylinder / cone)
THIRD_BODIES = ("EARTH", "SUN")
SHADOW_MODELS = ("conical", "cylindrical", "none")
_GM_BODY = {"EARTH": GM_EARTH_M3S2, "SUN": GM_SUN_M3S2}
_NCOL = 15  # table columns: Earth xyz, Sun xyz, R (row-major 3x3)


# ---------------------------------------------------------------------------------------------
# compiled point functions
# ---------------------------------------------------------------------------------------------


@nb.njit(cache=True)
def third_body_point(rx, ry, rz, bx, by, bz, gm):
    """Battin's form of GM ((r_b - r)/|r_b - r|^3 - r_b/|r_b|^3) for one point."""
    b2 = bx * bx + by * by + bz * bz
    q = (rx * (rx - 2.0 * bx) + ry * (ry - 2.0 * by) + rz * (rz - 2.0 * bz)) / b2
    f = q * (3.0 + 3.0 * q + q * q) / (1.0 + (1.0 + q) ** 1.5)
    dx, dy, dz = bx - rx, by - ry, bz - rz
    d2 = dx * dx + dy * dy + dz * dz
    k = -gm / (d2 * np.sqrt(d2))
    return k * (rx + f * bx), k * (ry + f * by), k * (rz + f * bz)


@nb.njit(cache=True)
def shadow_point(sx, sy, sz, dx, dy, dz, r_occ, r_sun, mode):
    """Visible fraction of the solar disc, 0..1. s: satellite relative to the occulting body,
    d: Sun relative to the satellite; mode 1 cylindrical, 2 conical, else 1."""
    ns = np.sqrt(sx * sx + sy * sy + sz * sz)
    nd = np.sqrt(dx * dx + dy * dy + dz * dz)
    proj = (sx * dx + sy * dy + sz * dz) / nd  # s along the Sun direction
    if mode == 1:
        if proj >= 0.0:
            return 1.0
        perp2 = ns * ns - proj * proj
        return 0.0 if perp2 < r_occ * r_occ else 1.0
    if mode != 2:
        return 1.0
    if ns <= r_occ:
        return 0.0
    a = np.arcsin(min(r_sun / nd, 1.0))  # apparent radius of the Sun
    b = np.arcsin(r_occ / ns)  # apparent radius of the occulting body
    cosc = -proj / ns
    cosc = min(1.0, max(-1.0, cosc))
    c = np.arccos(cosc)  # separation of the two discs
    if c >= a + b:
        return 1.0
    if c <= b - a:
        return 0.0
    if c <= a - b:
        return 1.0 - (b * b) / (a * a)
    x = (c * c + a * a - b * b) / (2.0 * c)
    y = np.sqrt(max(a * a - x * x, 0.0))
    area = a * a * np.arccos(min(1.0, x / a)) + b * b * np.arccos(min(1.0, (c - x) / b)) - c * y
    return 1.0 - area / (np.pi * a * a)


@nb.njit(cache=True)
def interp_row(tab, h, tau, out):
    """Evaluate the piecewise cubic table (K, 15, 4) at tau (seconds from the first node)."""
    k = tab.shape[0]
    i = int(np.floor(tau / h))
    if i < 0:
        i = 0
    elif i >= k:
        i = k - 1
    dt = tau - i * h
    for j in range(tab.shape[1]):
        c = tab[i, j]
        out[j] = ((c[0] * dt + c[1]) * dt + c[2]) * dt + c[3]


@nb.njit(cache=True)
def accel_kernel(tau, pos, out, gm, radius, ct, st, ta, tb, td, nmax, mmax, tab, h, rot_mode,
                 rot_fixed, gm_e, gm_s, srp_k, shadow_mode, occ_moon, occ_earth, r_moon_sh,
                 row, col0, col1, rhon):
    """Total acceleration at table time tau for the points pos (N, 3) -> out (N, 3).

    rot_mode: 0 no rotation (central field), 1 interpolated MOON_PA, 2 the fixed matrix.
    gm_e, gm_s: 0 switches the body off; srp_k = P_sun AU^2 Cr A/m (0: no SRP).
    """
    interp_row(tab, h, tau, row)
    ex, ey, ez = row[0], row[1], row[2]
    sx, sy, sz = row[3], row[4], row[5]
    if rot_mode == 1:
        r00, r01, r02 = row[6], row[7], row[8]
        r10, r11, r12 = row[9], row[10], row[11]
        r20, r21, r22 = row[12], row[13], row[14]
    else:
        r00, r01, r02 = rot_fixed[0, 0], rot_fixed[0, 1], rot_fixed[0, 2]
        r10, r11, r12 = rot_fixed[1, 0], rot_fixed[1, 1], rot_fixed[1, 2]
        r20, r21, r22 = rot_fixed[2, 0], rot_fixed[2, 1], rot_fixed[2, 2]
    for i in range(pos.shape[0]):
        x, y, z = pos[i, 0], pos[i, 1], pos[i, 2]
        if rot_mode == 0:
            _, ax, ay, az = sh_point(x, y, z, gm, radius, ct, st, ta, tb, td, nmax, mmax,
                                     col0, col1, rhon)
        else:
            # r_pa = R^T r ; a = R a_pa
            px = r00 * x + r10 * y + r20 * z
            py = r01 * x + r11 * y + r21 * z
            pz = r02 * x + r12 * y + r22 * z
            _, bx, by, bz = sh_point(px, py, pz, gm, radius, ct, st, ta, tb, td, nmax, mmax,
                                     col0, col1, rhon)
            ax = r00 * bx + r01 * by + r02 * bz
            ay = r10 * bx + r11 * by + r12 * bz
            az = r20 * bx + r21 * by + r22 * bz
        if gm_e != 0.0:
            bx, by, bz = third_body_point(x, y, z, ex, ey, ez, gm_e)
            ax += bx
            ay += by
            az += bz
        if gm_s != 0.0:
            bx, by, bz = third_body_point(x, y, z, sx, sy, sz, gm_s)
            ax += bx
            ay += by
            az += bz
        if srp_k != 0.0:
            dx, dy, dz = sx - x, sy - y, sz - z
            nu = 1.0
            if occ_moon:
                nu *= shadow_point(x, y, z, dx, dy, dz, r_moon_sh, R_SUN_M, shadow_mode)
            if occ_earth and nu > 0.0:
                nu *= shadow_point(x - ex, y - ey, z - ez, dx, dy, dz, R_EARTH_M, R_SUN_M,
                                   shadow_mode)
            d2 = dx * dx + dy * dy + dz * dz
            k = -nu * srp_k / (d2 * np.sqrt(d2))
            ax += k * dx
            ay += k * dy
            az += k * dz
        out[i, 0] = ax
        out[i, 1] = ay
        out[i, 2] = az


@nb.njit(cache=True)
def _third_body_many(pos, body, gm, out):
    for i in range(pos.shape[0]):
        out[i, 0], out[i, 1], out[i, 2] = third_body_point(
            pos[i, 0], pos[i, 1], pos[i, 2], body[i, 0], body[i, 1], body[i, 2], gm)


@nb.njit(cache=True)
def _shadow_many(sat_rel, sun_rel, r_occ, mode, out):
    for i in range(sat_rel.shape[0]):
        out[i] = shadow_point(sat_rel[i, 0], sat_rel[i, 1], sat_rel[i, 2], sun_rel[i, 0],
                              sun_rel[i, 1], sun_rel[i, 2], r_occ, R_SUN_M, mode)


# ---------------------------------------------------------------------------------------------
# public array functions
# ---------------------------------------------------------------------------------------------


def _points(pos_m) -> np.ndarray:
    pos = np.ascontiguousarray(pos_m, dtype=np.float64)
    if pos.ndim != 2 or pos.shape[1] != 3:
        raise ValueError(f"positions must have shape (N, 3), got {pos.shape}")
    return pos


def point_mass_acceleration(pos_m, gm_m3s2: float) -> np.ndarray:
    """-GM r / |r|^3, (N, 3)."""
    pos = _points(pos_m)
    r = np.linalg.norm(pos, axis=1, keepdims=True)
    return -gm_m3s2 * pos / r**3


def third_body_acceleration(pos_m, body_pos_m, gm_m3s2: float) -> np.ndarray:
    """Perturbation of a body at `body_pos_m` ((3,) or (N, 3), Moon-centred) on points (N, 3),
    with the indirect term, by Battin's f(q) (no cancellation for |r| << |r_b|)."""
    pos = _points(pos_m)
    body = np.ascontiguousarray(np.broadcast_to(np.asarray(body_pos_m, dtype=float), pos.shape))
    out = np.empty_like(pos)
    _third_body_many(pos, body, float(gm_m3s2), out)
    return out


def shadow_fraction(pos_m, sun_pos_m, occultor_pos_m, occultor_radius_m: float,
                    model: str = "conical") -> np.ndarray:
    """Visible fraction of the solar disc (N,) for satellites at `pos_m` (N, 3) with the Sun
    at `sun_pos_m` and an occulting sphere at `occultor_pos_m` ((3,) or (N, 3)), all in the same
    frame; `model` 'conical' (umbra + penumbra), 'cylindrical' (0 or 1) or 'none'."""
    pos = _points(pos_m)
    if model not in SHADOW_MODELS:
        raise ValueError(f"unknown shadow model {model!r}: allowed {', '.join(SHADOW_MODELS)}")
    mode = {"cylindrical": 1, "conical": 2, "none": 0}[model]
    sun = np.broadcast_to(np.asarray(sun_pos_m, dtype=float), pos.shape)
    occ = np.broadcast_to(np.asarray(occultor_pos_m, dtype=float), pos.shape)
    out = np.empty(pos.shape[0])
    _shadow_many(np.ascontiguousarray(pos - occ), np.ascontiguousarray(sun - pos),
                 float(occultor_radius_m), mode, out)
    return out


@dataclass(frozen=True)
class SrpModel:
    """Cannonball solar radiation pressure. `area_to_mass_m2pkg` = A/m in m^2/kg."""

    cr: float = 1.3
    area_to_mass_m2pkg: float = 0.01
    shadow: str = "conical"
    occulting: tuple[str, ...] = ("MOON", "EARTH")

    def __post_init__(self) -> None:
        if self.shadow not in SHADOW_MODELS:
            raise ValueError(f"unknown shadow model {self.shadow!r}: allowed "
                             f"{', '.join(SHADOW_MODELS)}")
        bad = [b for b in self.occulting if b not in ("MOON", "EARTH")]
        if bad:
            raise ValueError(f"unknown occulting bodies {bad}: allowed MOON, EARTH")
        if not (self.cr >= 0 and self.area_to_mass_m2pkg >= 0):
            raise ValueError("cr and area_to_mass_m2pkg must be >= 0")

    @property
    def k(self) -> float:
        """P_sun AU^2 Cr A/m, so that |a| = nu k / |d|^2."""
        return P_SUN_1AU_NPM2 * AU_M**2 * self.cr * self.area_to_mass_m2pkg


def srp_acceleration(pos_m, sun_pos_m, srp: SrpModel, earth_pos_m=None) -> np.ndarray:
    """Cannonball SRP (N, 3) with the shadow of `srp.occulting` (Earth needs `earth_pos_m`)."""
    pos = _points(pos_m)
    sun = np.broadcast_to(np.asarray(sun_pos_m, dtype=float), pos.shape)
    nu = np.ones(pos.shape[0])
    if "MOON" in srp.occulting:
        nu *= shadow_fraction(pos, sun, np.zeros(3), R_MOON_M, srp.shadow)
    if "EARTH" in srp.occulting:
        if earth_pos_m is None:
            raise ValueError("the Earth shadow needs earth_pos_m")
        nu *= shadow_fraction(pos, sun, earth_pos_m, R_EARTH_M, srp.shadow)
    d = sun - pos
    dn = np.linalg.norm(d, axis=1, keepdims=True)
    return -(nu[:, None] * srp.k) * d / dn**3


# ---------------------------------------------------------------------------------------------
# force model
# ---------------------------------------------------------------------------------------------


class ForceModel:
    """Total acceleration in MOON_ICRF at one TDB time: gravity field + third bodies + SRP.

    degree, order: truncation of GRGM1200A (degree 0 = point mass, no rotation needed).
    third_bodies: subset of ("EARTH", "SUN"). srp: `SrpModel` or None.
    ephemeris: `lunanav.core.ephemeris.Ephemeris` (created on first use when None).
    gm_m3s2: overrides the field's GM (default: the file header's, 4902.8001224453 km^3/s^2).
    table_step_s: node spacing of the Earth/Sun/rotation tables.
    static_field_tdb_s: if given, the MOON_PA orientation is frozen at that TDB instant (a
        non-rotating field: the energy is then an integral of motion; used in tests).
    """

    def __init__(self, degree: int = 0, order: int | None = None,
                 third_bodies: tuple[str, ...] | list[str] = THIRD_BODIES,
                 srp: SrpModel | None = None, ephemeris=None, *,
                 gravity_path: str | Path | None = None, gm_m3s2: float | None = None,
                 table_step_s: float = 1200.0, static_field_tdb_s: float | None = None):
        bodies = tuple(b.upper() for b in third_bodies)
        bad = [b for b in bodies if b not in THIRD_BODIES]
        if bad:
            raise ValueError(f"unknown third bodies {bad}: allowed {', '.join(THIRD_BODIES)}")
        if not table_step_s > 0:
            raise ValueError(f"table_step_s must be > 0, got {table_step_s}")
        self.field = SphericalHarmonicField(degree, order, gravity_path, gm_m3s2)
        self.third_bodies = bodies
        self.srp = srp
        self._ephemeris = ephemeris
        self.table_step_s = float(table_step_s)
        self.static_field_tdb_s = static_field_tdb_s
        self._needs_bodies = bool(bodies) or srp is not None
        self._rot_mode = 0 if self.field.degree == 0 else (1 if static_field_tdb_s is None else 2)
        self._rot_fixed = np.eye(3)
        if self._rot_mode == 2:
            self._rot_fixed = np.ascontiguousarray(self._pa_rotation(
                np.array([float(static_field_tdb_s)]))[0][0])
        self._tab = np.zeros((1, _NCOL, 4))
        self._tab_t0 = 0.0
        self._tab_t1 = 0.0
        self._tables_ready = not (self._needs_bodies or self._rot_mode == 1)
        n = self.field.degree + 2
        self._work = (np.empty(_NCOL), np.empty(n), np.empty(n), np.empty(n))

    def __repr__(self) -> str:
        srp = "none" if self.srp is None else f"Cr={self.srp.cr}, A/m={self.srp.area_to_mass_m2pkg}"
        return (f"ForceModel(degree={self.field.degree}, order={self.field.order}, third_bodies="
                f"{self.third_bodies}, srp={srp})")

    @property
    def gm_m3s2(self) -> float:
        """GM of the Moon used by the field (central term)."""
        return self.field.gm_m3s2

    @property
    def ephemeris(self):
        if self._ephemeris is None:
            self._ephemeris = default_ephemeris()
        return self._ephemeris

    # ---- tables ---------------------------------------------------------------------------
    @staticmethod
    def _pa_rotation(tdb_s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return rotation_to_icrf("MOON_PA", Epoch.from_tdb_s(tdb_s))

    def _exact_rows(self, tdb_s: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Earth (T,3), Sun (T,3), R (T,3,3) straight from the ephemeris and frames."""
        t = np.atleast_1d(np.asarray(tdb_s, dtype=float))
        zeros = np.zeros((len(t), 3))
        if self._needs_bodies:
            ep = Epoch.from_tdb_s(t)
            earth = self.ephemeris.position_m("EARTH", ep)
            sun = self.ephemeris.position_m("SUN", ep)
        else:
            earth = sun = zeros
        if self._rot_mode == 1:
            rot = self._pa_rotation(t)[0]
        else:
            rot = np.broadcast_to(self._rot_fixed, (len(t), 3, 3))
        return earth, sun, rot

    def covers(self, tdb_start_s: float, tdb_stop_s: float) -> bool:
        """True when the tables span [start, stop] (or none are needed)."""
        lo, hi = min(tdb_start_s, tdb_stop_s), max(tdb_start_s, tdb_stop_s)
        return self._tables_ready and (
            not (self._needs_bodies or self._rot_mode == 1)
            or (self._tab_t0 <= lo and hi <= self._tab_t1))

    def prepare(self, tdb_start_s: float, tdb_stop_s: float) -> None:
        """Tabulate Earth, Sun and the MOON_PA rotation over [start, stop] (TDB s past J2000,
        either order) plus three nodes each side. A no-op when already covered."""
        if self.covers(tdb_start_s, tdb_stop_s):
            return

        h = self.table_step_s
        lo, hi = min(tdb_start_s, tdb_stop_s), max(tdb_start_s, tdb_stop_s)
        k0 = np.floor(lo / h) - 3
        k1 = np.ceil(hi / h) + 3
        nodes = h * np.arange(k0, k1 + 1)
        # lazy: scipy.interpolate costs ~0.3 s of every import, used only for the tables
        from scipy.interpolate import CubicHermiteSpline, CubicSpline

        earth, sun, _ = self._exact_rows(nodes) if self._needs_bodies else (None, None, None)
        tab = np.zeros((len(nodes) - 1, _NCOL, 4))
        if self._needs_bodies:
            cs = CubicSpline(nodes, np.hstack([earth, sun]), axis=0)  # c: (4, K, 6)
            tab[:, 0:6, :] = np.transpose(cs.c, (1, 2, 0))
        if self._rot_mode == 1:
            rot, drot = self._pa_rotation(nodes)
            hs = CubicHermiteSpline(nodes, rot.reshape(-1, 9), drot.reshape(-1, 9), axis=0)
            tab[:, 6:15, :] = np.transpose(hs.c, (1, 2, 0))
        self._tab = np.ascontiguousarray(tab)
        self._tab_t0 = float(nodes[0])
        self._tab_t1 = float(nodes[-1])
        self._tables_ready = True

    def _ensure(self, tdb_s: float) -> None:
        if not self.covers(tdb_s, tdb_s):
            self.prepare(tdb_s - 86400.0, tdb_s + 86400.0)

    def kernel_args(self) -> tuple:
        """Arguments of `accel_kernel` after (tau, pos, out) and before the work arrays; tau is
        TDB seconds minus `table_t0`."""
        f = self.field
        srp = self.srp
        gm_e = _GM_BODY["EARTH"] if "EARTH" in self.third_bodies else 0.0
        gm_s = _GM_BODY["SUN"] if "SUN" in self.third_bodies else 0.0
        shadow = 0 if srp is None else {"none": 0, "cylindrical": 1, "conical": 2}[srp.shadow]
        return (*f.kernel_args(), self._tab, self.table_step_s, self._rot_mode, self._rot_fixed,
                gm_e, gm_s, 0.0 if srp is None else srp.k, shadow,
                srp is not None and "MOON" in srp.occulting,
                srp is not None and "EARTH" in srp.occulting, R_MOON_M)

    @property
    def table_t0(self) -> float:
        """TDB seconds past J2000 of the first table node."""
        return self._tab_t0

    # ---- evaluation -----------------------------------------------------------------------
    def acceleration(self, tdb_s: float, pos_icrf_m) -> np.ndarray:
        """Total acceleration (N, 3), m/s^2, at TDB `tdb_s` (s past J2000) for MOON_ICRF
        positions (N, 3), from the interpolation tables (built on demand)."""
        pos = _points(pos_icrf_m)
        tdb_s = float(tdb_s)
        self._ensure(tdb_s)
        out = np.empty_like(pos)
        accel_kernel(tdb_s - self._tab_t0, pos, out, *self.kernel_args(), *self._work)
        return out

    def acceleration_exact(self, tdb_s: float, pos_icrf_m) -> np.ndarray:
        """As `acceleration`, but Earth, Sun and the rotation come straight from the ephemeris
        and frames (no tables): the reference for the interpolation error."""
        pos = _points(pos_icrf_m)
        earth, sun, rot = (v[0] for v in self._exact_rows(np.array([float(tdb_s)])))
        acc = self.field.acceleration(pos @ rot) @ rot.T  # r_pa = R^T r (rows), a = R a_pa
        for body in self.third_bodies:
            acc += third_body_acceleration(pos, earth if body == "EARTH" else sun, _GM_BODY[body])
        if self.srp is not None:
            acc += srp_acceleration(pos, sun, self.srp, earth)
        return acc

    def gradient(self, tdb_s: float, pos_icrf_m, step_m: float | None = None) -> np.ndarray:
        """d a_i / d r_j (N, 3, 3), 1/s^2, by central differences (step 1e-5 |r|)."""
        pos = _points(pos_icrf_m)
        h = (1e-5 * np.linalg.norm(pos, axis=1) if step_m is None
             else np.full(pos.shape[0], float(step_m)))
        out = np.empty((pos.shape[0], 3, 3))
        for j in range(3):
            dp = np.zeros_like(pos)
            dp[:, j] = h
            out[:, :, j] = (self.acceleration(tdb_s, pos + dp)
                            - self.acceleration(tdb_s, pos - dp)) / (2 * h[:, None])
        return out

    def interpolated_rows(self, tdb_s) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(Earth (T,3), Sun (T,3), R (T,3,3)) from the tables, for checks and plots."""
        t = np.atleast_1d(np.asarray(tdb_s, dtype=float))
        self.prepare(t.min(), t.max())
        rows = np.empty((len(t), _NCOL))
        for i, ti in enumerate(t):
            interp_row(self._tab, self.table_step_s, ti - self._tab_t0, rows[i])
        rot = rows[:, 6:].reshape(-1, 3, 3) if self._rot_mode == 1 else np.broadcast_to(
            self._rot_fixed, (len(t), 3, 3))
        return rows[:, 0:3], rows[:, 3:6], rot
