"""Compiled (numba) time loops of the kinematic EKF (:mod:`lunanav.estimation.ekf`).

:func:`covariance_kernel` is the covariance analysis (filter covariance P_f and, with consider
SISE, the actual-error covariance P_ee with its cross-covariance P_ec, see the ekf module
docstring for the equations) and :func:`ekf_state_kernel` the state-estimate filter with NIS
and NEES; both loop over users / runs and epochs, processing the measurements as sequential
scalar Joseph updates (:func:`_scalar_joseph`), on the fixed 8-state layout
[r (3), v (3), dt, dtdot] of eq. 5. Inputs are C-contiguous read-only float64 arrays (one
compiled signature, see ``ekf._ro``). The two kernels are kept whole (one time loop each, with
its scratch buffers allocated once): splitting them would add a call per user and epoch.
"""

from __future__ import annotations

import functools

import numba as nb
import numpy as np

__all__ = ["concurrent_launches_safe", "covariance_kernel", "ekf_state_kernel"]


@nb.njit(cache=True, parallel=True)
def _launch(n):
    total = 0
    for i in nb.prange(n):
        total += i
    return total


@functools.cache  # the layer is chosen once per process
def concurrent_launches_safe() -> bool:
    """Whether numba's threading layer takes parallel kernels launched from several Python
    threads at once: "omp" and "tbb" do, "workqueue" does not (it aborts; numba's docs,
    "The Threading Layers"). The layer is chosen at the first parallel launch, made here."""
    _launch(2)
    return nb.threading_layer() in ("omp", "tbb")


@nb.njit(cache=True)
def _predict(P, dt, qd):
    """In place: P <- F P F^T + Q_d, F of eq. 17, Q_d (8, 8) (:func:`process_noise`)."""
    for j in range(8):  # F P (rows)
        for i in range(3):
            P[i, j] += dt * P[i + 3, j]
        P[6, j] += dt * P[7, j]
    for i in range(8):  # (F P) F^T (columns)
        for j in range(3):
            P[i, j] += dt * P[i, j + 3]
        P[i, 6] += dt * P[i, 7]
    for i in range(8):
        for j in range(8):
            P[i, j] += qd[i, j]


@nb.njit(cache=True)
def _predict_cross(Pec, dt, phi):
    """In place: P_ec <- phi F P_ec."""
    nc = Pec.shape[1]
    for j in range(nc):
        for i in range(3):
            Pec[i, j] = phi * (Pec[i, j] + dt * Pec[i + 3, j])
        for i in range(3, 6):
            Pec[i, j] = phi * Pec[i, j]
        Pec[6, j] = phi * (Pec[6, j] + dt * Pec[7, j])
        Pec[7, j] = phi * Pec[7, j]


@nb.njit(cache=True)
def _scalar_joseph(P, h, r, g, k):
    """Scalar Joseph update in place; fills g = P h and the gain k = g / s; returns s.

    P = (I - k h) P (I - k h)^T + k r k^T = P - k g^T - g k^T + (h g + r) k k^T.
    """
    hg = 0.0
    for i in range(8):
        acc = 0.0
        for j in range(8):
            acc += P[i, j] * h[j]
        g[i] = acc
    for i in range(8):
        hg += h[i] * g[i]
    s = hg + r  # innovation variance h P h^T + r
    for i in range(8):
        k[i] = g[i] / s  # k = P h^T / s  (eq. 15)
    for i in range(8):
        for j in range(i, 8):
            v = P[i, j] - k[i] * g[j] - g[i] * k[j] + s * k[i] * k[j]  # eq. 16, scalar
            P[i, j] = v
            P[j, i] = v
    return s


@nb.njit(cache=True)
def _consider_update(Pee, Pec, h, r, k, cidx, ccoef, cvar, ge, a, hpec):
    """Actual-error update for one scalar with filter gain k (see module docstring).

    m has 4 nonzeros: indices cidx, coefficients ccoef, consider variances there cvar.
    """
    nc = Pec.shape[1]
    hge = 0.0
    for i in range(8):
        acc = 0.0
        for j in range(8):
            acc += Pee[i, j] * h[j]
        ge[i] = acc
        hge += h[i] * acc
    ha = 0.0
    for i in range(8):
        acc = 0.0
        for q in range(4):
            acc += ccoef[q] * Pec[i, cidx[q]]
        a[i] = acc  # a = P_ec m
        ha += h[i] * acc
    for i in range(8):
        a[i] -= k[i] * ha  # A a = a - k (h a)
    for c in range(nc):
        acc = 0.0
        for j in range(8):
            acc += h[j] * Pec[j, c]
        hpec[c] = acc  # h P_ec
    for i in range(8):
        for j in range(i, 8):
            # P_ee = A P_ee A^T + r k k^T + (A a) k^T + k (A a)^T
            v = (Pee[i, j] - k[i] * ge[j] - ge[i] * k[j] + (hge + r) * k[i] * k[j]
                 + a[i] * k[j] + k[i] * a[j])
            Pee[i, j] = v
            Pee[j, i] = v
    for i in range(8):
        for c in range(nc):
            Pec[i, c] -= k[i] * hpec[c]  # A P_ec
        for q in range(4):
            Pec[i, cidx[q]] += k[i] * ccoef[q] * cvar[q]  # + k (P_cc m)^T


@nb.njit(cache=True)
def _rows(rs, vs, ru, vu, hp, hr):
    """Fill eq. 9 rows hp (pseudorange) and hr (rate); return u (3,)."""
    d0 = rs[0] - ru[0]
    d1 = rs[1] - ru[1]
    d2 = rs[2] - ru[2]
    rho = np.sqrt(d0 * d0 + d1 * d1 + d2 * d2)
    u0, u1, u2 = d0 / rho, d1 / rho, d2 / rho
    w0 = vs[0] - vu[0]
    w1 = vs[1] - vu[1]
    w2 = vs[2] - vu[2]
    wu = w0 * u0 + w1 * u1 + w2 * u2
    for i in range(8):
        hp[i] = 0.0
        hr[i] = 0.0
    hp[0], hp[1], hp[2], hp[6] = -u0, -u1, -u2, 1.0  # [-u^T, 0, 1, 0]
    hr[0] = -(w0 - wu * u0) / rho  # -(dv - (dv.u)u)^T / rho
    hr[1] = -(w1 - wu * u1) / rho
    hr[2] = -(w2 - wu * u2) / rho
    hr[3], hr[4], hr[5], hr[7] = -u0, -u1, -u2, 1.0  # [.., -u^T, 0, 1]
    return u0, u1, u2, rho, wu


@nb.njit(cache=True)
def _chol_inverse(N, out):
    """out = N^-1 for SPD 8x8 N via Cholesky; returns False if N is not (numerically) PD."""
    n = 8
    L = np.zeros((n, n))
    for j in range(n):
        s = N[j, j]
        for q in range(j):
            s -= L[j, q] * L[j, q]
        if not (s > 1e-12 * abs(N[j, j])) or not (N[j, j] > 0):
            return False
        L[j, j] = np.sqrt(s)
        for i in range(j + 1, n):
            t = N[i, j]
            for q in range(j):
                t -= L[i, q] * L[j, q]
            L[i, j] = t / L[j, j]
    Li = np.zeros((n, n))  # inverse of L (lower triangular)
    for i in range(n):
        Li[i, i] = 1.0 / L[i, i]
        for j in range(i):
            t = 0.0
            for q in range(j, i):
                t -= L[i, q] * Li[q, j]
            Li[i, j] = t / L[i, i]
    for i in range(n):  # N^-1 = L^-T L^-1
        for j in range(i, n):
            t = 0.0
            for q in range(j, n):
                t += Li[q, i] * Li[q, j]
            out[i, j] = t
            out[j, i] = t
    return True


@nb.njit(cache=True)
def _local(P, axes, out):
    """Variances in local axes: [pos_h, pos_v, pos_3d, vel_h, vel_v, vel_3d, clock, drift]."""
    for blk in range(2):
        o = 3 * blk
        v0 = 0.0
        v1 = 0.0
        v2 = 0.0
        for i in range(3):
            for j in range(3):
                pij = P[o + i, o + j]
                v0 += axes[0, i] * pij * axes[0, j]
                v1 += axes[1, i] * pij * axes[1, j]
                v2 += axes[2, i] * pij * axes[2, j]
        out[o + 0] = v0 + v1
        out[o + 1] = v2
        out[o + 2] = P[o, o] + P[o + 1, o + 1] + P[o + 2, o + 2]
    out[6] = P[6, 6]
    out[7] = P[7, 7]


@nb.njit(cache=True, parallel=True, nogil=True)
def covariance_kernel(dt, sat_pos, sat_vel, user_pos, user_vel, user_axes, tracked,
                      var_pr_rx, var_rr_rx, var_c, phi, consider, qd, P0, init_wls,
                      min_sats, store_full, out_var, out_var_f, out_no_update, out_fixed,
                      out_P, out_Pf, st_Pf, st_Pee, st_Pec, st_fixed):
    # Users are independent: a parallel loop over them (each thread its own buffers); nogil:
    # the streamed chain also runs it on blocks of users from several Python threads at once,
    # each with numba's thread count 1 (lunanav.scenario.stream._block_chain). The
    # filter state (st_*: Pf, Pee, Pec, fixed per user) is read at the start and written back
    # at the end, so consecutive time chunks continue one filter (lunanav.scenario.stream).
    T, S = sat_pos.shape[0], sat_pos.shape[1]
    U = user_pos.shape[1]
    nc = 8 * S if consider else 1
    for uu in nb.prange(U):
        Pf = st_Pf[uu].copy()  # filter's (white-assumption) covariance
        Pee = st_Pee[uu].copy()  # actual error covariance (consider)
        Pec = st_Pec[uu].copy()  # cross covariance error / SISE
        N = np.zeros((8, 8))
        g = np.zeros(8)
        k = np.zeros(8)
        ge = np.zeros(8)
        a = np.zeros(8)
        hpec = np.zeros(nc)
        loc = np.zeros(8)
        cidx = np.zeros(4, dtype=np.int64)
        ccoef = np.zeros(4)
        cvar = np.zeros(4)
        Hbuf = np.zeros((2 * S, 8))
        rbuf = np.zeros(2 * S)
        ubuf = np.zeros((S, 3))
        fixed = st_fixed[uu]
        for kk in range(T):
            if fixed:
                _predict(Pf, dt, qd)  # eq. 14
                if consider:
                    _predict(Pee, dt, qd)
                    _predict_cross(Pec, dt, phi[kk])
            m = 0
            for s in range(S):
                if tracked[kk, uu, s]:
                    m += 1
            updated = False
            if m >= min_sats:
                # rows of eq. 9 and filter variances r = r_rx + m^T P_cc m (eq. 12)
                j = 0
                for s in range(S):
                    if tracked[kk, uu, s]:
                        u0, u1, u2, _, _ = _rows(sat_pos[kk, s], sat_vel[kk, s],
                                                    user_pos[kk, uu], user_vel[kk, uu],
                                                    Hbuf[j], Hbuf[j + 1])
                        ubuf[s, 0], ubuf[s, 1], ubuf[s, 2] = u0, u1, u2
                        rbuf[j] = (var_pr_rx[kk, uu, s] + u0 * u0 * var_c[s, 0]
                                   + u1 * u1 * var_c[s, 1] + u2 * u2 * var_c[s, 2] + var_c[s, 6])
                        rbuf[j + 1] = (var_rr_rx[kk, uu, s] + u0 * u0 * var_c[s, 3]
                                       + u1 * u1 * var_c[s, 4] + u2 * u2 * var_c[s, 5]
                                       + var_c[s, 7])
                        j += 2
                do_update = True
                if not fixed:
                    if init_wls:
                        for p in range(8):
                            for q in range(8):
                                N[p, q] = 0.0
                        for jj in range(2 * m):  # N = H^T W H
                            for p in range(8):
                                hjp = Hbuf[jj, p] / rbuf[jj]
                                for q in range(8):
                                    N[p, q] += hjp * Hbuf[jj, q]
                        if _chol_inverse(N, Pf):
                            fixed = True
                            do_update = False  # this epoch's data are in the WLS solution
                            if consider:
                                for p in range(8):
                                    for q in range(8):
                                        Pee[p, q] = Pf[p, q]
                                    for c in range(nc):
                                        Pec[p, c] = 0.0
                                j = 0
                                for s in range(S):
                                    if tracked[kk, uu, s]:
                                        for typ in range(2):
                                            for p in range(8):  # G column = P_f h / r
                                                acc = 0.0
                                                for q in range(8):
                                                    acc += Pf[p, q] * Hbuf[j + typ, q]
                                                gp = acc / rbuf[j + typ]
                                                base = 8 * s + 3 * typ
                                                for l in range(3):  # -u on dr / drdot
                                                    Pec[p, base + l] -= (gp * ubuf[s, l]
                                                                         * var_c[s, 3 * typ + l])
                                                Pec[p, 8 * s + 6 + typ] += gp * var_c[s, 6 + typ]
                                        j += 2
                    else:
                        for p in range(8):
                            for q in range(8):
                                Pf[p, q] = P0[uu, p, q]
                                Pee[p, q] = P0[uu, p, q]
                            for c in range(nc):
                                Pec[p, c] = 0.0
                        fixed = True
                if fixed and do_update:
                    j = 0
                    for s in range(S):
                        if tracked[kk, uu, s]:
                            for typ in range(2):
                                _scalar_joseph(Pf, Hbuf[j + typ], rbuf[j + typ], g, k)
                                if consider:
                                    base = 8 * s + 3 * typ
                                    for l in range(3):
                                        cidx[l] = base + l
                                        ccoef[l] = -ubuf[s, l]
                                        cvar[l] = var_c[s, 3 * typ + l]
                                    cidx[3] = 8 * s + 6 + typ
                                    ccoef[3] = 1.0
                                    cvar[3] = var_c[s, 6 + typ]
                                    _consider_update(Pee, Pec, Hbuf[j + typ], rbuf[j + typ], k,
                                                     cidx, ccoef, cvar, ge, a, hpec)
                            j += 2
                    updated = True
                elif fixed:
                    updated = True  # WLS initialisation epoch
            out_no_update[kk, uu] = not updated
            out_fixed[kk, uu] = fixed
            if fixed:
                _local(Pf, user_axes[kk, uu], loc)
                for q in range(8):
                    out_var_f[kk, uu, q] = loc[q]
                if consider:
                    _local(Pee, user_axes[kk, uu], loc)
                    for q in range(8):
                        out_var[kk, uu, q] = loc[q]
                if store_full:
                    for p in range(8):
                        for q in range(8):
                            out_Pf[kk, uu, p, q] = Pf[p, q]
                            out_P[kk, uu, p, q] = Pee[p, q] if consider else Pf[p, q]
            else:
                for q in range(8):
                    out_var_f[kk, uu, q] = np.nan
                    out_var[kk, uu, q] = np.nan
                if store_full:
                    for p in range(8):
                        for q in range(8):
                            out_Pf[kk, uu, p, q] = np.nan
                            out_P[kk, uu, p, q] = np.nan
        st_Pf[uu] = Pf
        st_Pee[uu] = Pee
        st_Pec[uu] = Pec
        st_fixed[uu] = fixed


@nb.njit(cache=True)
def ekf_state_kernel(dt, sat_pos, sat_vel, z_pr, z_rr, var_pr, var_rr, u_ctrl, qd, k0, x0,
                     P0, update_at_k0, min_sats, x_true, out_x, out_Pdiag, out_nees, out_nis,
                     out_dof, out_updated):
    B, T, S = z_pr.shape[0], z_pr.shape[1], z_pr.shape[2]
    P = np.zeros((8, 8))
    x = np.zeros(8)
    xm = np.zeros(8)
    dx = np.zeros(8)
    hp = np.zeros(8)
    hr = np.zeros(8)
    g = np.zeros(8)
    k = np.zeros(8)
    Pi = np.zeros((8, 8))
    e = np.zeros(8)
    for b in range(B):
        for kk in range(T):
            out_dof[b, kk] = 0
            out_nis[b, kk] = np.nan
            out_updated[b, kk] = False
            if kk < k0:
                for q in range(8):
                    out_x[b, kk, q] = np.nan
                    out_Pdiag[b, kk, q] = np.nan
                out_nees[b, kk] = np.nan
                continue
            if kk == k0:
                for p in range(8):
                    x[p] = x0[b, p]
                    for q in range(8):
                        P[p, q] = P0[b, p, q]
            else:
                # predict: x- = F x + u_k, P- = F P F^T + Gamma Q Gamma^T (eqs. 14, 17)
                for i in range(3):
                    x[i] += dt * x[i + 3]
                x[6] += dt * x[7]
                for i in range(8):
                    x[i] += u_ctrl[kk, i]
                _predict(P, dt, qd)
            m = 0
            for s in range(S):
                if np.isfinite(z_pr[b, kk, s]) and np.isfinite(z_rr[b, kk, s]):
                    m += 1
            if m >= min_sats and (kk > k0 or update_at_k0):
                for i in range(8):
                    xm[i] = x[i]
                    dx[i] = 0.0
                nis = 0.0
                dof = 0
                for s in range(S):
                    if not (np.isfinite(z_pr[b, kk, s]) and np.isfinite(z_rr[b, kk, s])):
                        continue
                    _, _, _, rho, wu = _rows(sat_pos[b, kk, s], sat_vel[b, kk, s], xm[0:3],
                                                xm[3:6], hp, hr)
                    for typ in range(2):
                        if typ == 0:
                            h = hp
                            res = z_pr[b, kk, s] - (rho + xm[6])  # z - h(x-), eq. 1
                            r = var_pr[b, kk, s]
                        else:
                            h = hr
                            res = z_rr[b, kk, s] - (wu + xm[7])  # eq. 2
                            r = var_rr[b, kk, s]
                        for i in range(8):
                            res -= h[i] * dx[i]  # innovation at the fixed linearisation point
                        sv = _scalar_joseph(P, h, r, g, k)
                        for i in range(8):
                            dx[i] += k[i] * res
                        nis += res * res / sv
                        dof += 1
                for i in range(8):
                    x[i] = xm[i] + dx[i]
                out_nis[b, kk] = nis
                out_dof[b, kk] = dof
                out_updated[b, kk] = True
            for q in range(8):
                out_x[b, kk, q] = x[q]
                out_Pdiag[b, kk, q] = P[q, q]
                e[q] = x[q] - x_true[b, kk, q]
            if _chol_inverse(P, Pi):
                nees = 0.0
                for p in range(8):
                    for q in range(8):
                        nees += e[p] * Pi[p, q] * e[q]
                out_nees[b, kk] = nees
            else:
                out_nees[b, kk] = np.nan
