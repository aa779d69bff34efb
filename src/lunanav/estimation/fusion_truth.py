"""Nonlinear truth for the fused landing filter's Monte Carlo (issue 13, section 2).

The covariance recursion of :func:`lunanav.estimation.fusion.fusion_covariance` (``record``)
supplies the gains; this module supplies a truth and a navigation solution that are not the
filter's linear model, N runs at once (arrays (N, ...)):

1. True IMU outputs from the reference trajectory (the user's positions / velocities, T
   epochs, MOON_ICRF) and its attitude history C_k (body -> ICRF, body z along the nominal
   specific force, :func:`lunanav.estimation.fusion.fusion_geometry`), per step k -> k+1:

       w_b = Log(C_k^T C_k+1) / dt                         (constant body rate over the step)
       f_b = (C_k Exp(w_b dt / 2))^T ((v_k+1 - v_k) / dt - g(r_k + v_k dt / 2))
       g(r) = -GM r / |r|^3                                (point-mass Moon: the gravity of
                                                            the bundled descent's model)

   f_b is defined so that the mechanisation below with perfect sensors reproduces v_k+1
   exactly; the position then follows the trapezoid rule, whose drift over the reference
   (:func:`mechanisation_drift_m`) is the only difference between a perfect-sensor strapdown
   solution and the reference trajectory: 2e-8 m on a constant-velocity descent, within
   a n^3 dt^3 / 12 per step on a circular orbit (tested), up to 0.89 m (0.13 m at touchdown)
   over the bundled descent at 1 Hz, whose thrust changes step-wise (|f| up to 8.5 m/s^2).
2. The outputs corrupted by :func:`lunanav.estimation.imu.simulate_imu` (biases, scale
   factor, VRW / ARW, per run).
3. Strapdown mechanisation in MOON_ICRF (Titterton & Weston 2004, Section 3.6; Savage 1998):

       C^_k+1 = C^_k Exp(w~_c dt)
       v^_k+1 = v^_k + dt (C^_k Exp(w~_c dt / 2) f~_c + g(r^_k + v^_k dt / 2))
       r^_k+1 = r^_k + dt (v^_k + v^_k+1) / 2

   with the IMU outputs compensated by the estimated sensor errors: f~_c = (f~ - b^_a) /
   (1 + s^_a), w~_c = w~ - b^_g. Without an IMU the navigation predicts with constant
   velocity plus the known nominal input u_k = x_nom,k - F x_nom,k-1 (the seed's model
   standing in for an IMU-aided prediction) and the truth is the reference plus the
   filter's random-acceleration process, exactly as :mod:`lunanav.estimation.montecarlo`.
4. Measurements of the TRUE state with the filter's noise variances: LCNS pseudorange
   |r^s - r| + c and rate u . (v^s - v) + c', the altimeter's slant range by the ray march
   to the DEM from the true position along the true boresight (the nadir, or the body-fixed
   boresight turned by the true attitude), the DEM height above the ground, the velocimeter
   beams; the predicted values are the same functions of the navigation state (a body
   boresight turned by the computed attitude C^: the pointing error is the attitude error).
   The terrain error b_t (true ground minus DEM, Gauss-Markov as the filter's state) enters
   the altimeter as s = s_DEM(r) - b_t / cos(i) and the height as g(r) - b_t; the receiver
   clock is the random walk of the filter's clock model.
5. The error-state filter: residuals nu = z - z^(nav) processed sequentially with the
   recorded gains, dx = dx + K_i (nu_i - h_i dx) (dx: the change of the error e, as in the
   linear recursion e <- e + K nu); the navigation is corrected (closed loop: r^ += dr,
   v^ += dv, C^ = Exp(-dpsi) C^, b^ -= db for the residual sensor errors, clock and terrain
   bias += ...) and the error state reset to zero.

Errors (estimate minus truth; sensor errors as residual = true minus estimated), the state of
:class:`lunanav.estimation.fusion.Layout`: dr, dv, psi with C^ = Exp(-psi) C, b_a - b^_a,
b_g - b^_g, s_a - s^_a, clock, b^_t - b_t. NEES = e^T P^-1 e with the recorded posterior P.

Still linear: the gains and covariances, Phi and H evaluated along the reference trajectory
(a linearised filter around the reference, not re-linearised per run at its own estimate);
the terrain error as an additive height offset of the DEM.
"""

from __future__ import annotations

import numpy as np

from lunanav.core.constants import GM_MOON_M3S2
from lunanav.core.errors import LunanavError
from lunanav.estimation.altimeter import (
    altimeter_range_m,
    altimeter_terrain_bias_partial,
    velocimeter_beams,
)
from lunanav.estimation.fusion import OMEGA_MOON_RADPS, Layout, altimeter_direction_me
from lunanav.estimation.imu import simulate_imu
from lunanav.geometry.terrain_ray import height_above_terrain_m, height_gradient

__all__ = ["mechanisation_drift_m", "nonlinear_monte_carlo", "strapdown_step", "true_imu"]


def gravity_mps2(pos_m: np.ndarray) -> np.ndarray:
    """Point-mass lunar gravity g = -GM r / |r|^3 (..., 3)."""
    r = np.asarray(pos_m, float)
    return -GM_MOON_M3S2 * r / np.linalg.norm(r, axis=-1, keepdims=True) ** 3


def _exp(rotvec: np.ndarray) -> np.ndarray:
    """Exp([theta x]) (..., 3, 3) of rotation vectors (..., 3)."""
    from scipy.spatial.transform import Rotation  # lazy: scipy.spatial ~0.25 s at start-up

    th = np.asarray(rotvec, float)
    return Rotation.from_rotvec(th.reshape(-1, 3)).as_matrix().reshape(th.shape + (3,))


def _log(C: np.ndarray) -> np.ndarray:
    """Rotation vector (..., 3) of rotation matrices (..., 3, 3)."""
    from scipy.spatial.transform import Rotation  # lazy, as in _exp

    C = np.asarray(C, float)
    return Rotation.from_matrix(C.reshape(-1, 3, 3)).as_rotvec().reshape(C.shape[:-1])


def true_imu(t_s, pos_m, vel_mps, body_to_icrf):
    """Error-free body specific force f_b and rate w_b (K = T - 1, 3) of the reference
    trajectory over each step (see the module, item 1)."""
    t = np.asarray(t_s, float)
    r, v, C = (np.asarray(x, float) for x in (pos_m, vel_mps, body_to_icrf))
    dt = np.diff(t)[:, None]
    w_b = _log(np.einsum("kji,kjl->kil", C[:-1], C[1:])) / dt
    C_mid = C[:-1] @ _exp(0.5 * w_b * dt)
    a = (v[1:] - v[:-1]) / dt - gravity_mps2(r[:-1] + 0.5 * v[:-1] * dt)
    return np.einsum("kji,kj->ki", C_mid, a), w_b


def strapdown_step(r, v, C, f_b, w_b, dt_s: float):
    """One mechanisation step (see the module, item 3), arrays (..., 3) and (..., 3, 3)."""
    C_mid = C @ _exp(0.5 * w_b * dt_s)
    v_new = v + dt_s * (np.einsum("...ij,...j->...i", C_mid, f_b)
                        + gravity_mps2(r + 0.5 * dt_s * v))
    return r + 0.5 * dt_s * (v + v_new), v_new, C @ _exp(w_b * dt_s)


def mechanisation_drift_m(t_s, pos_m, vel_mps, body_to_icrf) -> np.ndarray:
    """|r^ - r| (T,) of the perfect-sensor strapdown solution started on the reference."""
    f_b, w_b = true_imu(t_s, pos_m, vel_mps, body_to_icrf)
    r, v, C = pos_m[0], vel_mps[0], body_to_icrf[0]
    out = np.zeros(len(t_s))
    for k, dt in enumerate(np.diff(np.asarray(t_s, float))):
        r, v, C = strapdown_step(r, v, C, f_b[k], w_b[k], float(dt))
        out[k + 1] = np.linalg.norm(r - pos_m[k + 1])
    return out


def _draw(rng, Q: np.ndarray, n_runs: int) -> np.ndarray:
    """(N, m) samples of N(0, Q) (Q positive semi-definite)."""
    w, V = np.linalg.eigh(0.5 * (Q + Q.T))
    return rng.standard_normal((n_runs, len(w))) @ (V * np.sqrt(np.clip(w, 0.0, None))).T


class _DemFrame:
    """MOON_ICRF <-> the DEM's body-fixed frame at one epoch, with the radial lowering of the
    trajectory onto the DEM (:func:`lunanav.estimation.fusion.fusion_geometry`)."""

    def __init__(self, terrain, R: np.ndarray, offset_m: float):
        self.terrain, self.R, self.off = terrain, R, offset_m

    def me(self, r_icrf):
        r_me = np.einsum("ji,nj->ni", self.R, r_icrf)
        return r_me * (1.0 + self.off / np.linalg.norm(r_me, axis=-1, keepdims=True))

    def altimeter(self, r_icrf, b_t, spec, C):
        """Slant range along the boresight (the nadir, or C d_body) to the ground b_t above
        the DEM; below the DEM the range is continued linearly, s = -g / (grad g . d) (a
        signed range)."""
        x = self.me(r_icrf)
        d = altimeter_direction_me(spec, C, self.R, x)
        s = altimeter_range_m(self.terrain, x, d, spec)
        under = s == 0.0
        if np.any(under):
            grad = height_gradient(self.terrain, x[under])
            s[under] = -height_above_terrain_m(self.terrain, x[under]) / np.einsum(
                "ni,ni->n", grad, d[under])
        ok = np.isfinite(s)
        out = np.full(len(s), np.nan)
        out[ok] = s[ok] + altimeter_terrain_bias_partial(self.terrain, x[ok], d[ok], s[ok]) \
            * b_t[ok]
        return out

    def height(self, r_icrf, b_t):
        return height_above_terrain_m(self.terrain, self.me(r_icrf)) - b_t


def _predicted(ctx, k, nav, s_idx, which):
    """Measurement values (N, m) of a state (truth or navigation) in the rows' order."""
    r, v, C, clk, b_t = nav["r"], nav["v"], nav["C"], nav["clk"], nav["bt"]
    parts = []
    if np.any(which == 0):
        rs, vs = ctx["sat_pos"][k, s_idx], ctx["sat_vel"][k, s_idx]
        los = rs[None] - r[:, None]
        rho = np.linalg.norm(los, axis=-1)
        u = los / rho[..., None]
        parts += [rho + clk[:, 0:1],
                  np.einsum("nsi,nsi->ns", u, vs[None] - v[:, None]) + clk[:, 1:2]]
    dem = ctx["dem"][k] if ctx["dem"] is not None else None
    if np.any(which == 1):
        parts.append(dem.altimeter(r, b_t, ctx["spec"].altimeter, C)[:, None])
    if np.any(which == 2):
        parts.append(dem.height(r, b_t)[:, None])
    if np.any(which == 3):
        w = ctx["omega"][k]
        beams = velocimeter_beams(ctx["spec"].velocimeter, C)  # (N, B, 3)
        parts.append(np.einsum("nbi,ni->nb", beams, v - np.cross(w, r)))
    return np.concatenate(parts, axis=1)


def _linear_indices(lay) -> np.ndarray:
    """The states whose truth follows the filter's own linear model: the receiver clock and
    the terrain bias, and without an IMU the kinematic random-acceleration deviation."""
    idx = list(lay.kin) if not lay.imu else [lay.clk, lay.clk + 1]
    return np.asarray(idx + ([lay.bias] if lay.bias is not None else []))


def _truth_at(lay, k, xl, pos, vel, C):
    """Truth state (N runs) at epoch k: the reference (plus the linear deviation without an
    IMU), the reference attitude, the clock and terrain bias."""
    N = len(xl)
    r, v = np.broadcast_to(pos[k], (N, 3)), np.broadcast_to(vel[k], (N, 3))
    if not lay.imu:
        r, v = r + xl[:, 0:3], v + xl[:, 3:6]
    bt = xl[:, lay.bias] if lay.bias is not None else np.zeros(N)
    return {"r": r, "v": v, "C": np.broadcast_to(C[k], (N, 3, 3)),
            "clk": xl[:, lay.clk:lay.clk + 2], "bt": bt}


def _start(spec, lay, P0, k0, t, pos, vel, C, rng, N):
    """Truth deviation, IMU outputs and the navigation state at the first fix: nav = truth +
    e0, e0 ~ N(0, P0) for position, velocity, attitude; sensor, clock and terrain errors
    drawn in the truth (estimates start at zero)."""
    xl = np.zeros((N, lay.n))
    for idx in ([lay.clk, lay.clk + 1], [lay.bias] if lay.bias is not None else []):
        if idx:
            xl[:, idx] = _draw(rng, P0[np.ix_(idx, idx)], N)
    e0 = _draw(rng, P0, N)
    truth = _truth_at(lay, k0, xl, pos, vel, C)
    nav = {"r": truth["r"] + e0[:, 0:3], "v": truth["v"] + e0[:, 3:6], "C": truth["C"].copy(),
           "clk": np.zeros((N, 2)), "bt": np.zeros(N)}
    imu = None
    if lay.imu:
        nav["C"] = _exp(-e0[:, 6:9]) @ truth["C"]
        nav.update(ba=np.zeros((N, 3)), bg=np.zeros((N, 3)), sa=np.zeros((N, 3)))
        if len(t) - k0 > 1:
            f_b, w_b = true_imu(t[k0:], pos[k0:], vel[k0:], C[k0:])
            dt = float(t[k0 + 1] - t[k0])
        else:  # one epoch: only the turn-on errors matter
            f_b, w_b, dt = np.zeros((1, 3)), np.zeros((1, 3)), 1.0
        shape = (N,) + f_b.shape
        fm, wm, b_a, b_g, s_a = simulate_imu(spec.imu, np.broadcast_to(f_b, shape),
                                             np.broadcast_to(w_b, shape), dt, rng)
        if not spec.imu_scale_factor:  # the filter carries no scale factor: none in the truth
            fm, s_a = fm - np.broadcast_to(f_b, shape) * s_a, np.zeros_like(s_a)
        imu = {"f": fm, "w": wm, "ba": b_a, "bg": b_g, "sa": s_a[:, 0]}
    return xl, nav, imu


def _propagate(spec, lay, Phi, Qd, j, dt, xl, nav, imu, rng, nominal):
    """Truth deviation and navigation from epoch k-1 to k (j = k-1-k0: the IMU sample;
    ``nominal`` the reference [r, v] (2, 6) at k-1 and k)."""
    L = _linear_indices(lay)
    xl[:, L] = xl[:, L] @ Phi[np.ix_(L, L)].T + _draw(rng, Qd[np.ix_(L, L)], len(xl))
    c = slice(lay.clk, lay.clk + 2)
    nav["clk"] = nav["clk"] @ Phi[c, c].T
    if lay.bias is not None:
        nav["bt"] = nav["bt"] * Phi[lay.bias, lay.bias]
    if not lay.imu:  # x^ <- F x^ + u, u = x_nom,k - F x_nom,k-1 (the known nominal input)
        F = Phi[0:6, 0:6]
        x = np.concatenate([nav["r"], nav["v"]], axis=1) @ F.T + (nominal[1] - F @ nominal[0])
        nav["r"], nav["v"] = x[:, 0:3], x[:, 3:6]
        return
    f_c = (imu["f"][:, j] - nav["ba"]) / (1.0 + nav["sa"])
    w_c = imu["w"][:, j] - nav["bg"]
    nav["r"], nav["v"], nav["C"] = strapdown_step(nav["r"], nav["v"], nav["C"], f_c, w_c, dt)
    nav["ba"] = nav["ba"] * np.exp(-dt / spec.imu.accel_bias_tau_s)
    nav["bg"] = nav["bg"] * np.exp(-dt / spec.imu.gyro_bias_tau_s)


def _noise_var(ctx, k, var, which):
    """The sensors' noise variances of the rows: the filter's, except its linearisation
    terms, which the truth has from the nonlinear models themselves: the height row's DEM
    representation term (lunanav.estimation.height_aiding: there only the mast's sigma^2) and
    the velocimeter's second-order term (there the beams' own noise)."""
    spec, var = ctx["spec"], np.array(var, float)
    if spec.height_aiding is not None:
        var[which == 2] = spec.height_aiding.sigma_mast_m**2
    if spec.velocimeter is not None and np.any(which == 3):
        var[which == 3] = ctx["geo"].vel_var[k]
    return var


def _update(ctx, k, truth, nav, step, lay, rng):
    """Sequential error-state update with the recorded gains, closed-loop correction of the
    navigation. Returns the NIS of the epoch (N,) (sum of nu^2 / S over its rows)."""
    H, var, which, K, S = step
    N = len(nav["r"])
    if not len(var):
        return np.full(N, np.nan)
    s_idx = np.flatnonzero(ctx["tracked"][k])
    both = {key: np.concatenate([truth[key], nav[key]]) for key in truth}  # one ray march
    z_all = _predicted(ctx, k, both, s_idx, which)
    z = z_all[:N] + np.sqrt(_noise_var(ctx, k, var, which)) \
        * rng.standard_normal((N, len(var)))
    nu0 = z - z_all[N:]
    nu0 = np.where(np.isfinite(nu0), nu0, 0.0)  # no return from one of the two: no update
    dx, nis = np.zeros((N, lay.n)), np.zeros(N)
    for i in range(len(var)):
        innov = nu0[:, i] - dx @ H[i]
        nis += innov**2 / S[i]
        dx += innov[:, None] * K[i][None]
    # dx = K nu is the change of the error e (e <- e + dx, as the linear recursion):
    # r^ += dr, C^ = Exp(-dpsi) C^ (C^ = Exp(-psi) C), and the residual sensor errors
    # b - b^ change by db: b^ -= db
    nav["r"], nav["v"] = nav["r"] + dx[:, 0:3], nav["v"] + dx[:, 3:6]
    nav["clk"] = nav["clk"] + dx[:, lay.clk:lay.clk + 2]
    if lay.bias is not None:
        nav["bt"] = nav["bt"] + dx[:, lay.bias]
    if lay.imu:
        nav["C"] = _exp(-dx[:, 6:9]) @ nav["C"]
        nav["ba"], nav["bg"] = nav["ba"] - dx[:, 9:12], nav["bg"] - dx[:, 12:15]
        if lay.n_nav == 18:
            nav["sa"] = nav["sa"] - dx[:, 15:18]
    return nis


def _errors(lay, truth, nav, imu, j) -> np.ndarray:
    """Error state (N, n): estimate minus truth; IMU errors as residual true - estimated."""
    e = np.zeros((len(nav["r"]), lay.n))
    e[:, 0:3], e[:, 3:6] = nav["r"] - truth["r"], nav["v"] - truth["v"]
    e[:, lay.clk:lay.clk + 2] = nav["clk"] - truth["clk"]
    if lay.bias is not None:
        e[:, lay.bias] = nav["bt"] - truth["bt"]
    if lay.imu:
        j = min(j, imu["ba"].shape[1] - 1)
        e[:, 6:9] = -_log(nav["C"] @ np.swapaxes(truth["C"], -1, -2))
        e[:, 9:12], e[:, 12:15] = imu["ba"][:, j] - nav["ba"], imu["bg"][:, j] - nav["bg"]
        if lay.n_nav == 18:
            e[:, 15:18] = imu["sa"] - nav["sa"]
    return e


def nonlinear_monte_carlo(spec, t_s, sat_pos, sat_vel, pos, vel, tracked, geo, cov, terrain,
                          me_to_icrf, ground_offset_m: float, n_runs: int, rng) -> dict:
    """N runs of the nonlinear truth and the error-state filter (see the module) of one user:
    ``cov`` the output of ``fusion_covariance(..., record=True)`` on the same inputs, ``geo``
    its FusionGeometry, ``me_to_icrf`` (T, 3, 3). Returns ``err`` (N, T, n), ``nees`` (N, T),
    ``nis`` (N, T), ``nis_dof`` (T,) as the linear Monte Carlo of fusion_covariance."""
    lay = Layout(spec)
    T, n, N = len(t_s), lay.n, int(n_runs)
    out = {"err": np.full((N, T, n), np.nan), "nees": np.full((N, T), np.nan),
           "nis": np.full((N, T), np.nan), "nis_dof": np.zeros(T, int)}
    if "steps" not in cov:
        raise LunanavError("nonlinear fusion Monte Carlo: needs fusion_covariance(..., "
                           "record=True)")
    live = [k for k in range(T) if cov["steps"][k] is not None]
    if not live or N < 1:
        return out
    k0, t = live[0], np.asarray(t_s, float)
    steps = np.diff(t[k0:])
    if len(steps) and np.ptp(steps) > 1e-6 * steps.max():
        raise LunanavError("nonlinear fusion Monte Carlo: the filter epochs must be uniform")
    R = np.asarray(me_to_icrf, float)
    ctx = {"sat_pos": sat_pos, "sat_vel": sat_vel, "tracked": tracked, "spec": spec, "geo": geo,
           "omega": OMEGA_MOON_RADPS * R[:, :, 2],
           "dem": None if terrain is None else [_DemFrame(terrain, R[k], ground_offset_m)
                                                for k in range(T)]}
    C = geo.body_to_icrf
    xl, nav, imu = _start(spec, lay, cov["P0"], k0, t, pos, vel, C, rng, N)
    for k in range(k0, T):
        if k > k0:
            nominal = np.concatenate([pos[k - 1:k + 1], vel[k - 1:k + 1]], axis=1)
            _propagate(spec, lay, cov["Phi"][k], cov["Qd"][k], k - 1 - k0,
                       float(t[k] - t[k - 1]), xl, nav, imu, rng, nominal)
        truth = _truth_at(lay, k, xl, pos, vel, C)
        nis = _update(ctx, k, truth, nav, cov["steps"][k], lay, rng)
        e = _errors(lay, truth, nav, imu, k - k0)
        out["err"][:, k] = e
        out["nees"][:, k] = np.einsum("ni,in->n", e, np.linalg.solve(cov["P_post"][k], e.T))
        out["nis"][:, k] = nis
        out["nis_dof"][k] = len(cov["steps"][k][1])
    return out
