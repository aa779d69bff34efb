"""Filter consistency statistics: NEES, and chi-square bounds on run averages of NEES and NIS.

    NEES = e^T P^-1 e    (e = x_hat - x_true, n states: chi2(n) for a consistent filter)
    NIS  = r^T S^-1 r    (r the innovation, S = H P^- H^T + R, m scalar measurements: chi2(m))

Over N independent runs, N times the run average of a chi2(dof) statistic is chi2(N dof): a
filter is consistent at an epoch when the run average lies inside the two-sided ``confidence``
bounds chi2.ppf([a/2, 1 - a/2], N dof) / N, a = 1 - confidence (Bar-Shalom, Li & Kirubarajan
2001, Sec. 5.4). One implementation for the kinematic Monte Carlo (`montecarlo`), the dynamic
one (`dynamic_montecarlo`) and the ground-OD force-mismatch study (`od_consistency`).
"""

from __future__ import annotations

import numpy as np

__all__ = ["chi2_bounds", "fraction_inside", "nees"]


def chi2_bounds(dof_per_run, n_runs: int, confidence: float = 0.95):
    """Two-sided bounds on the N-run average of a chi2(dof) statistic: chi2.ppf(., N dof) / N."""
    from scipy.stats import chi2  # lazy: scipy.stats costs ~0.5 s, only consistency checks

    dof = np.asarray(dof_per_run, dtype=float) * n_runs
    a = (1.0 - confidence) / 2.0
    return chi2.ppf(a, dof) / n_runs, chi2.ppf(1.0 - a, dof) / n_runs


def nees(err, P) -> np.ndarray:
    """e^T P^-1 e over leading axes: err (..., n), P (..., n, n) (broadcast over err's leading
    axes); NaN where P is not finite and positive definite."""
    err = np.asarray(err, dtype=float)
    P = np.asarray(P, dtype=float)
    if err.ndim == 1:  # one state vector: a batch of one
        return nees(err[None], P[None])[0]
    P = np.broadcast_to(P, err.shape[:-1] + P.shape[-2:])  # e.g. one P per epoch for N runs
    out = np.full(err.shape[:-1], np.nan)
    ok = np.all(np.isfinite(P), axis=(-2, -1))
    ok[ok] = np.linalg.eigvalsh(P[ok])[..., 0] > 0  # positive definite
    if ok.any():
        out[..., ok] = np.einsum("...i,...i->...", err[..., ok, :],
                                 np.linalg.solve(P[ok], err[..., ok, :, None])[..., 0])
    return out


def fraction_inside(mean, lo, hi, epochs) -> float:
    """Share of the statistics' epochs whose run average is inside [lo, hi]; an epoch whose
    average is NaN (a run without a positive-definite covariance there) counts as outside."""
    if not epochs.any():
        return np.nan
    with np.errstate(invalid="ignore"):
        inside = (mean >= lo) & (mean <= hi)
    return float(np.mean(inside[epochs]))
