"""Numerical orbit propagation under a `ForceModel`, behind the `Propagator` protocol.

    NumericalPropagator(force_model, epoch0).propagate(pos0_m (N,3), vel0_mps (N,3), t_s (T,))
        -> pos (T, N, 3), vel (T, N, 3)       (MOON_ICRF, t_s = TDB seconds after epoch0)

(`frame="MOON_ME_AT_EPOCH"` takes and returns states in that inertial frame instead.)

Integrator (backend "numba", the default): Dormand & Prince DOP853, 8th order with a
7th-order dense output, a line-by-line compiled port of scipy's `DOP853` (same Butcher
tableau from `scipy.integrate._ivp.dop853_coefficients`, same error norm, same step-size
control and first-step choice), with the force model compiled into the right-hand side. The
whole integration, including the dense output onto `t_s`, runs without returning to Python.
Each satellite is integrated separately (its own step sizes; `stacked=True` integrates the
6N state in one solve, which measured slower because every satellite then takes the steps
of whichever is at periapsis: see docs/performance.md). The error norm covers the orbit state
only; the state-transition matrix of `propagate_with_stm` rides along on the same steps.

backend "scipy" runs `scipy.integrate.solve_ivp` with any of its methods ("DOP853", "RK45",
"Radau", ...) on the same compiled right-hand side (cross-check, and implicit methods).

Tolerances: `rtol` (relative), `atol` (absolute, m, on positions) and `atol_vel_mps`
(absolute, m/s, on velocities; default atol * 1e-3 s^-1). Defaults rtol 1e-11, atol 1e-6 m,
1e-9 m/s. A single scipy-style atol of 1e-6 on the velocities too would dominate the
velocity error control (rtol |v| ~ 1e-8 m/s) and cost ~100 m over 30 days on the ELFO
(measured, docs/performance.md).

Variational equations (`propagate_with_stm`): Phi' = [[0, I], [G, 0]] Phi, Phi(0) = I, with
G = d a / d r by central differences of the total acceleration (step 1e-5 |r|, relative error
~1e-10); there are no velocity-dependent forces in the model.
"""

from __future__ import annotations

from functools import cache

import numba as nb
import numpy as np

from lunanav.core.epochs import Epoch
from lunanav.core.frames import rotation_to_icrf
from lunanav.orbits.forces import _NCOL, ForceModel, accel_kernel
from lunanav.orbits.propagation import check_propagate_inputs


@cache
def dop853_tableau() -> tuple[np.ndarray, ...]:
    """(A (16, 16), B (12,), C (16,), E3 (13,), E5 (13,), D (4, 16)): scipy's DOP853 Butcher
    tableau, read on the first propagation (not at import: scipy.integrate costs 0.3-0.8 s of
    every command's start-up, docs/performance.md)."""
    # lazy: importing the submodule runs scipy.integrate's __init__ (solve_ivp, BVP, quadpack)
    from scipy.integrate._ivp import dop853_coefficients as dop

    return tuple(np.ascontiguousarray(getattr(dop, k), dtype=np.float64)
                 for k in ("A", "B", "C", "E3", "E5", "D"))

_SAFETY, _MIN_FACTOR, _MAX_FACTOR = 0.9, 0.2, 10.0
_ERR_EXP = -1.0 / 8.0  # -1 / (error estimator order 7 + 1)
STATUS = {0: "ok", 1: "step size became too small", 2: "non-finite state"}
SCIPY_METHODS = ("RK23", "RK45", "DOP853", "Radau", "BDF", "LSODA")
INERTIAL_FRAMES = ("MOON_ICRF", "MOON_ME_AT_EPOCH", "MOON_OP")


# ---------------------------------------------------------------------------------------------
# compiled right-hand side and integrator
# ---------------------------------------------------------------------------------------------


@nb.njit(cache=True)
def _rhs(t, y, dy, nsat, blk, stm, tau0, fargs, pbuf, abuf, row, col0, col1, rhon):
    """dy/dt for nsat blocks [r, v, (Phi row-major 6x6 if stm)] at t seconds after epoch0."""
    for k in range(nsat):
        o = k * blk
        pbuf[k, 0] = y[o]
        pbuf[k, 1] = y[o + 1]
        pbuf[k, 2] = y[o + 2]
    npts = nsat
    if stm:
        for k in range(nsat):
            o = k * blk
            h = 1e-5 * np.sqrt(y[o] ** 2 + y[o + 1] ** 2 + y[o + 2] ** 2)
            for j in range(3):
                base = nsat + 6 * k + 2 * j
                for i in range(3):
                    pbuf[base, i] = y[o + i]
                    pbuf[base + 1, i] = y[o + i]
                pbuf[base, j] += h
                pbuf[base + 1, j] -= h
        npts = 7 * nsat
    accel_kernel(tau0 + t, pbuf[:npts], abuf[:npts], *fargs, row, col0, col1, rhon)
    for k in range(nsat):
        o = k * blk
        for i in range(3):
            dy[o + i] = y[o + 3 + i]
            dy[o + 3 + i] = abuf[k, i]
        if stm:
            h = 1e-5 * np.sqrt(y[o] ** 2 + y[o + 1] ** 2 + y[o + 2] ** 2)
            g = np.empty((3, 3))
            for j in range(3):
                base = nsat + 6 * k + 2 * j
                for i in range(3):
                    g[i, j] = (abuf[base, i] - abuf[base + 1, i]) / (2.0 * h)
            p = o + 6  # Phi[i, j] at y[p + 6 i + j]
            for i in range(3):
                for j in range(6):
                    dy[p + 6 * i + j] = y[p + 6 * (i + 3) + j]
                    acc = 0.0
                    for m in range(3):
                        acc += g[i, m] * y[p + 6 * m + j]
                    dy[p + 6 * (i + 3) + j] = acc


@nb.njit(cache=True)
def _err_scale_norm(v, scale, nsat, blk):
    """Sum over the orbit-state components (6 per block) of (v / scale)^2."""
    acc = 0.0
    for k in range(nsat):
        o = k * blk
        for i in range(6):
            x = v[o + i] / scale[o + i]
            acc += x * x
    return acc


@nb.njit(cache=True)
def _integrate(y0, t_out, t_end, rtol, atol, max_step, first_step, nsat, blk, stm, tau0, fargs,
               out, A, B, C, E3, E5, D, npts_max, ncoef):
    """DOP853 from t = 0 to t_end; states at the sorted times t_out (all on t_end's side of 0)
    into out (M, n). atol (n,): absolute tolerance per component. The error norm and the first
    step use the orbit-state components only. Returns (status, nfev, nsteps, nrejected,
    t reached)."""
    n = y0.size
    m_out = t_out.size
    pbuf = np.empty((npts_max, 3))
    abuf = np.empty((npts_max, 3))
    row = np.empty(15)
    col0 = np.empty(ncoef)
    col1 = np.empty(ncoef)
    rhon = np.empty(ncoef)
    K = np.zeros((16, n))
    F = np.empty((7, n))
    ytmp = np.empty(n)
    y = y0.copy()
    y_new = np.empty(n)
    f = np.empty(n)
    scale = np.empty(n)
    nerr = 6 * nsat
    direction = 1.0 if t_end >= 0.0 else -1.0
    t = 0.0
    _rhs(t, y, f, nsat, blk, stm, tau0, fargs, pbuf, abuf, row, col0, col1, rhon)
    nfev = 1
    nsteps = 0
    nrej = 0
    iout = 0
    while iout < m_out and direction * t_out[iout] <= 0.0:
        out[iout, :] = y
        iout += 1
    if t_end == 0.0 or iout == m_out:
        return 0, nfev, nsteps, nrej, t
    # first step (scipy.integrate._ivp.common.select_initial_step, order 7)
    interval = abs(t_end)
    if first_step > 0.0:
        h_abs = min(first_step, interval)
    else:
        for i in range(n):
            scale[i] = atol[i] + abs(y[i]) * rtol
        d0 = np.sqrt(_err_scale_norm(y, scale, nsat, blk) / nerr)
        d1 = np.sqrt(_err_scale_norm(f, scale, nsat, blk) / nerr)
        h0 = 1e-6 if (d0 < 1e-5 or d1 < 1e-5) else 0.01 * d0 / d1
        h0 = min(h0, interval)
        for i in range(n):
            ytmp[i] = y[i] + h0 * direction * f[i]
        _rhs(h0 * direction, ytmp, K[1], nsat, blk, stm, tau0, fargs, pbuf, abuf, row, col0,
             col1, rhon)
        nfev += 1
        for i in range(n):
            ytmp[i] = K[1, i] - f[i]
        d2 = np.sqrt(_err_scale_norm(ytmp, scale, nsat, blk) / nerr) / h0
        if d1 <= 1e-15 and d2 <= 1e-15:
            h1 = max(1e-6, h0 * 1e-3)
        else:
            h1 = (0.01 / max(d1, d2)) ** (1.0 / 8.0)
        h_abs = min(100.0 * h0, h1, interval, max_step)
    while direction * (t - t_end) < 0.0:
        min_step = 10.0 * abs(np.nextafter(t, direction * np.inf) - t)
        if h_abs > max_step:
            h_abs = max_step
        elif h_abs < min_step:
            h_abs = min_step
        accepted = False
        rejected = False
        t_new = t
        h = 0.0
        while not accepted:
            if h_abs < min_step:
                return 1, nfev, nsteps, nrej, t
            h = h_abs * direction
            t_new = t + h
            if direction * (t_new - t_end) > 0.0:
                t_new = t_end
            h = t_new - t
            h_abs = abs(h)
            K[0, :] = f
            for s in range(1, 12):
                for i in range(n):
                    acc = 0.0
                    for j in range(s):
                        acc += A[s, j] * K[j, i]
                    ytmp[i] = y[i] + h * acc
                _rhs(t + C[s] * h, ytmp, K[s], nsat, blk, stm, tau0, fargs, pbuf, abuf, row,
                     col0, col1, rhon)
            for i in range(n):
                acc = 0.0
                for j in range(12):
                    acc += B[j] * K[j, i]
                y_new[i] = y[i] + h * acc
            _rhs(t + h, y_new, K[12], nsat, blk, stm, tau0, fargs, pbuf, abuf, row, col0, col1,
                 rhon)
            nfev += 12
            finite = True
            for i in range(n):
                scale[i] = atol[i] + max(abs(y[i]), abs(y_new[i])) * rtol
                if not np.isfinite(y_new[i]):
                    finite = False
            if not finite:
                return 2, nfev, nsteps, nrej, t
            for i in range(n):
                e5 = 0.0
                e3 = 0.0
                for j in range(13):
                    e5 += E5[j] * K[j, i]
                    e3 += E3[j] * K[j, i]
                ytmp[i] = e5
                F[0, i] = e3  # scratch
            err5 = _err_scale_norm(ytmp, scale, nsat, blk)
            err3 = _err_scale_norm(F[0], scale, nsat, blk)
            if err5 == 0.0 and err3 == 0.0:
                error_norm = 0.0
            else:
                error_norm = h_abs * err5 / np.sqrt((err5 + 0.01 * err3) * nerr)
            if error_norm < 1.0:
                if error_norm == 0.0:
                    factor = _MAX_FACTOR
                else:
                    factor = min(_MAX_FACTOR, _SAFETY * error_norm**_ERR_EXP)
                if rejected:
                    factor = min(1.0, factor)
                h_abs *= factor
                accepted = True
            else:
                h_abs *= max(_MIN_FACTOR, _SAFETY * error_norm**_ERR_EXP)
                rejected = True
                nrej += 1
        nsteps += 1
        # dense output for the requested times in (t, t_new]
        if iout < m_out and direction * (t_out[iout] - t_new) <= 0.0:
            for s in range(13, 16):
                for i in range(n):
                    acc = 0.0
                    for j in range(s):
                        acc += A[s, j] * K[j, i]
                    ytmp[i] = y[i] + h * acc
                _rhs(t + C[s] * h, ytmp, K[s], nsat, blk, stm, tau0, fargs, pbuf, abuf, row,
                     col0, col1, rhon)
            nfev += 3
            for i in range(n):
                dlt = y_new[i] - y[i]
                F[0, i] = dlt
                F[1, i] = h * K[0, i] - dlt
                F[2, i] = 2.0 * dlt - h * (K[12, i] + K[0, i])
                for r in range(4):
                    acc = 0.0
                    for j in range(16):
                        acc += D[r, j] * K[j, i]
                    F[3 + r, i] = h * acc
            while iout < m_out and direction * (t_out[iout] - t_new) <= 0.0:
                x = (t_out[iout] - t) / h
                for i in range(n):
                    v = 0.0
                    for r in range(6, -1, -1):  # reversed(F), alternating x and 1 - x
                        v += F[r, i]
                        v *= x if (6 - r) % 2 == 0 else 1.0 - x
                    out[iout, i] = y[i] + v
                iout += 1
        t = t_new
        for i in range(n):
            y[i] = y_new[i]
            f[i] = K[12, i]
    return 0, nfev, nsteps, nrej, t


# ---------------------------------------------------------------------------------------------
# public propagator
# ---------------------------------------------------------------------------------------------


def _epoch_tdb_s(epoch0) -> float:
    if hasattr(epoch0, "tdb_s"):
        tdb = np.asarray(epoch0.tdb_s, dtype=float).ravel()
        if tdb.size != 1:
            raise ValueError(f"epoch0 must be a single epoch, got {tdb.size}")
        return float(tdb[0])
    return float(epoch0)


class NumericalPropagator:
    """Propagator (see `lunanav.orbits.propagation.Propagator`) integrating `force_model` from
    epoch0.

    force_model: `lunanav.orbits.forces.ForceModel`; epoch0: `lunanav.core.epochs.Epoch` (one
    instant) or TDB seconds past J2000. rtol, atol (m), atol_vel_mps (m/s, default atol * 1e-3):
    integrator tolerances.
    method: "DOP853" for the compiled backend; any `solve_ivp` method with backend="scipy".
    stacked: integrate all satellites in one 6N state (one step size for all) instead of one
    by one. max_step_s, first_step_s: step limits (first_step_s None = automatic).
    frame: the inertial frame of the states given and returned, MOON_ICRF (default) or
    MOON_ME_AT_EPOCH (MOON_ME axes frozen at epoch0: the constellation elements' frame, so
    `Constellation.states(t, NumericalPropagator(..., frame="MOON_ME_AT_EPOCH"))` works).
    After each call `last_stats` holds nfev, nsteps, nrejected (summed over satellites).
    """

    def __init__(self, force_model: ForceModel, epoch0, rtol: float = 1e-11, atol: float = 1e-6,
                 method: str = "DOP853", *, atol_vel_mps: float | None = None,
                 backend: str = "numba", stacked: bool = False,
                 max_step_s: float = np.inf, first_step_s: float | None = None,
                 frame: str = "MOON_ICRF"):
        if frame not in INERTIAL_FRAMES:
            raise ValueError(f"frame must be one of {', '.join(INERTIAL_FRAMES)} (inertial), got "
                             f"{frame!r}")
        if backend not in ("numba", "scipy"):
            raise ValueError(f"backend must be 'numba' or 'scipy', got {backend!r}")
        if backend == "numba" and method != "DOP853":
            raise ValueError(f"the numba backend implements DOP853 only, got {method!r} "
                             f"(use backend='scipy' for {', '.join(SCIPY_METHODS)})")
        if backend == "scipy" and method not in SCIPY_METHODS:
            raise ValueError(f"unknown solve_ivp method {method!r}: allowed "
                             f"{', '.join(SCIPY_METHODS)}")
        atol_vel_mps = 1e-3 * atol if atol_vel_mps is None else atol_vel_mps
        if not (rtol > 0 and atol > 0 and atol_vel_mps > 0):
            raise ValueError(f"rtol, atol and atol_vel_mps must be > 0, got {rtol}, {atol}, "
                             f"{atol_vel_mps}")
        if rtol < 100 * np.finfo(float).eps:
            raise ValueError(f"rtol={rtol} is below 100 machine epsilons (2.2e-14)")
        if not max_step_s > 0:
            raise ValueError(f"max_step_s must be > 0, got {max_step_s}")
        self.force_model = force_model
        self.tdb0_s = _epoch_tdb_s(epoch0)
        self.rtol, self.atol, self.atol_vel_mps = float(rtol), float(atol), float(atol_vel_mps)
        self.method, self.backend, self.stacked = method, backend, bool(stacked)
        self.max_step_s = float(max_step_s)
        self.first_step_s = first_step_s
        self.last_stats: dict[str, int] = {}
        self.frame = frame
        self._rot = None  # frame -> MOON_ICRF, constant; None for MOON_ICRF itself
        if frame in ("MOON_ME_AT_EPOCH", "MOON_OP"):  # axes frozen at epoch0
            ep0 = Epoch.from_tdb_s([self.tdb0_s])
            self._rot = rotation_to_icrf(frame, ep0, ep0)[0][0]

    def __repr__(self) -> str:
        return (f"NumericalPropagator({self.force_model!r}, tdb0={self.tdb0_s}, rtol={self.rtol}, "
                f"atol={self.atol}, atol_vel_mps={self.atol_vel_mps}, method={self.method}, "
                f"backend={self.backend})")

    # ---- protocol -------------------------------------------------------------------------
    def propagate(self, pos0_m, vel0_mps, t_s) -> tuple[np.ndarray, np.ndarray]:
        """States at `t_s` TDB seconds after epoch0 (any order, either sign): (T,N,3) x 2."""
        pos, vel, _ = self._run(pos0_m, vel0_mps, t_s, stm=False)
        return pos, vel

    def propagate_with_stm(self, pos0_m, vel0_mps, t_s):
        """(pos (T,N,3), vel (T,N,3), stm (T,N,6,6)): Phi = d x(t) / d x(0), x = (r, v)."""
        return self._run(pos0_m, vel0_mps, t_s, stm=True)

    # ---- implementation -------------------------------------------------------------------
    def _run(self, pos0_m, vel0_mps, t_s, stm: bool):
        pos0, vel0, t = check_propagate_inputs(pos0_m, vel0_mps, t_s)
        if self._rot is not None:  # r_icrf = R r_frame (R constant: inertial frame)
            pos0, vel0 = pos0 @ self._rot.T, vel0 @ self._rot.T
        nsat, m = pos0.shape[0], t.size
        blk = 42 if stm else 6
        y0 = np.zeros((nsat, blk))
        y0[:, 0:3], y0[:, 3:6] = pos0, vel0
        if stm:
            y0[:, 6:] = np.eye(6).ravel()
        out = np.empty((m, nsat, blk))
        self.last_stats = {"nfev": 0, "nsteps": 0, "nrejected": 0}
        if m == 0 or nsat == 0:
            return self._split(out, stm, self._rot)
        fm = self.force_model
        lo, hi = self.tdb0_s + min(t.min(), 0.0), self.tdb0_s + max(t.max(), 0.0)
        fm.prepare(lo, hi)
        groups = [np.arange(nsat)] if self.stacked else [np.array([k]) for k in range(nsat)]
        order = np.argsort(t, kind="stable")
        fwd = order[t[order] >= 0.0]
        bwd = order[t[order] < 0.0][::-1]  # decreasing times
        for idx in (fwd, bwd):
            if idx.size == 0:
                continue
            t_dir = t[idx]
            for g in groups:
                yg = y0[g].ravel()
                res = self._solve(yg, t_dir, len(g), blk, stm)
                out[idx[:, None], g[None, :], :] = res.reshape(len(idx), len(g), blk)
        return self._split(out, stm, self._rot)

    @staticmethod
    def _split(out, stm, rot):
        pos = np.ascontiguousarray(out[..., 0:3])
        vel = np.ascontiguousarray(out[..., 3:6])
        phi = out[..., 6:].reshape(out.shape[0], out.shape[1], 6, 6) if stm else None
        if rot is not None:  # back to the input frame: r_frame = R^T r_icrf
            pos, vel = pos @ rot, vel @ rot
            if stm:  # Phi_frame = T^T Phi_icrf T, T = diag(R, R)
                big = np.zeros((6, 6))
                big[:3, :3] = big[3:, 3:] = rot
                phi = np.einsum("ji,tnjk,kl->tnil", big, phi, big)
        return pos, vel, phi

    def _solve(self, y0: np.ndarray, t_out: np.ndarray, nsat: int, blk: int, stm: bool):
        fm = self.force_model
        tau0 = self.tdb0_s - fm.table_t0
        fargs = fm.kernel_args()
        ncoef = fm.field.degree + 2
        npts = 7 * nsat if stm else nsat
        t_end = float(t_out[-1])
        if t_end == 0.0:
            return np.tile(y0, (t_out.size, 1))
        atol = np.tile(np.r_[np.full(3, self.atol), np.full(3, self.atol_vel_mps),
                             np.full(blk - 6, 1e-9)], nsat)
        if self.backend == "numba":
            out = np.empty((t_out.size, y0.size))
            first = 0.0 if self.first_step_s is None else float(self.first_step_s)
            status, nfev, nsteps, nrej, t_reached = _integrate(
                y0, np.ascontiguousarray(t_out), t_end, self.rtol, atol, self.max_step_s,
                first, nsat, blk, stm, tau0, fargs, out, *dop853_tableau(), npts, ncoef)
            if status != 0:
                raise RuntimeError(
                    f"DOP853 failed ({STATUS[status]}) at t = {t_reached:.1f} s of {t_end:.1f} s "
                    "after epoch0; a collapsing step usually means the orbit entered the Moon, "
                    "where the field series diverges")
            self._count(nfev, nsteps, nrej)
            return out

        pbuf, abuf = np.empty((npts, 3)), np.empty((npts, 3))
        work = (np.empty(_NCOL), np.empty(ncoef), np.empty(ncoef), np.empty(ncoef))

        def fun(tt, yy):
            dy = np.empty_like(yy)
            _rhs(tt, yy, dy, nsat, blk, stm, tau0, fargs, pbuf, abuf, *work)
            return dy

        from scipy.integrate import solve_ivp  # lazy: the scipy backend only (see above)

        sol = solve_ivp(fun, (0.0, t_end), y0, method=self.method, t_eval=t_out, rtol=self.rtol,
                        atol=atol, max_step=self.max_step_s,
                        first_step=self.first_step_s)
        if not sol.success:
            raise RuntimeError(f"solve_ivp({self.method}) failed: {sol.message}")
        self._count(sol.nfev, len(sol.t), 0)
        return sol.y.T

    def _count(self, nfev, nsteps, nrej):
        s = self.last_stats
        s["nfev"] += int(nfev)
        s["nsteps"] += int(nsteps)
        s["nrejected"] += int(nrej)
