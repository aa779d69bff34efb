"""Figures (matplotlib, Agg backend): DOP and satellites over time, C/N0 over time.

The layouts follow the ESA LCNS seed's Figures 3 and 5 (DOP left, number of satellites
right) so results can be compared side by side. Each function returns the written paths.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import xarray as xr

from lunanav.core.atomic import atomic_path
from lunanav.core.output_folder import safe_name, unique_stems
from lunanav.results.mpl import mdates, plt
from lunanav.results.terrain_plots import plot_horizons


def _stems(names) -> dict[str, str]:
    """File-name stems, distinct even where two names sanitise alike
    (lunanav.core.output_folder.unique_stems)."""
    return unique_stems([str(n) for n in names], safe_name)


def _save(fig, path: Path) -> Path:
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=110, format="png")
    plt.close(fig)
    return path


def _time_axis(ax):
    loc = mdates.AutoDateLocator()
    ax.xaxis.set_major_locator(loc)
    ax.xaxis.set_major_formatter(mdates.ConciseDateFormatter(loc))
    ax.set_xlabel("time (UTC)")
    ax.grid(True, alpha=0.3)


def plot_dop_and_satellites(ds: xr.Dataset, user: str, path: Path, dop_max: float = 20.0) -> Path:
    u = ds.sel(user=user)
    t = u["time"].values
    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(13, 4.5), constrained_layout=True)
    for name, style in (("gdop", "-"), ("pdop", "-"), ("hdop", "--"), ("vdop", "--"),
                        ("tdop", ":")):
        ax1.plot(t, u[name].values, style, lw=1, label=name.upper())
    ax1.set_ylim(0, dop_max)
    ax1.set_ylabel("dilution of precision")
    ax1.set_title(f"{user}: DOP ({u['dop_frame'].values!s})")
    ax1.legend(ncol=5, fontsize=8, loc="upper right")
    _time_axis(ax1)
    ax2.step(t, u["n_visible"].values, where="post", lw=2.5, alpha=0.35, color="tab:orange",
             label="visible")
    ax2.step(t, u["n_tracked"].values, where="post", lw=1.2, color="tab:blue", label="tracked")
    ax2.axhline(4, color="k", lw=0.6, ls=":")
    ax2.set_ylabel("number of satellites")
    ax2.set_ylim(-0.2, max(4, int(ds.sizes["satellite"])) + 0.5)
    ax2.set_title(f"{user}: satellites (fix needs >= 4 tracked)")
    ax2.legend(fontsize=8, loc="upper right")
    _time_axis(ax2)
    return _save(fig, path)


def plot_cn0(ds: xr.Dataset, user: str, path: Path) -> Path:
    u = ds.sel(user=user)
    t = u["time"].values
    fig, ax = plt.subplots(figsize=(10, 4.5), constrained_layout=True)
    for sat in ds["satellite"].values:
        ax.plot(t, u["cn0_dbhz"].sel(satellite=sat).values, lw=1, label=str(sat))
    thr = ds.attrs.get("tracking_threshold_dbhz")
    if thr is not None:
        ax.axhline(thr, color="k", ls="--", lw=0.8, label=f"tracking threshold {thr:g} dB-Hz")
    ax.set_ylabel("C/N0 (dB-Hz)")
    ax.set_title(f"{user}: C/N0 of visible satellites")
    ax.legend(ncol=3, fontsize=8, loc="upper right")
    _time_axis(ax)
    return _save(fig, path)


def plot_all(ds: xr.Dataset, out_dir: Path) -> list[Path]:
    out_dir = Path(out_dir)
    paths = []
    stems = _stems(ds["user"].values)
    for user in ds["user"].values:
        name = stems[str(user)]
        paths.append(plot_dop_and_satellites(ds, str(user), out_dir / f"dop_{name}.png"))
        paths.append(plot_cn0(ds, str(user), out_dir / f"cn0_{name}.png"))
    return paths + plot_horizons(ds, out_dir)  # [terrain] runs only





def solution_mask(u: xr.Dataset) -> np.ndarray:
    """Epochs with a navigation solution: a measurement update (kinematic filter: >= 4
    tracked; dynamic filter: from its first update on), i.e. ``fixed & ~no_update``; where
    the dataset has neither flag, every finite 3-D figure."""
    sol = np.isfinite(u["pos_3d_3sigma_m"].values)
    if "fixed" in u:
        sol &= u["fixed"].values.astype(bool)
    if "no_update" in u:
        sol &= ~u["no_update"].values.astype(bool)
    if "solution" in u:  # trade precision datasets carry the mask itself
        sol &= u["solution"].values.astype(bool)
    return sol


def _runs(flags: np.ndarray) -> list[tuple[int, int]]:
    """(start, stop) index pairs of the runs of True in a 1-D boolean array (stop exclusive)."""
    f = np.concatenate([[False], np.asarray(flags, bool), [False]]).astype(np.int8)
    d = np.diff(f)
    return list(zip(np.flatnonzero(d == 1).tolist(), np.flatnonzero(d == -1).tolist(), strict=True))


def shade_no_solution(ax, t: np.ndarray, solution: np.ndarray, label: str = "no solution"):
    """Grey spans over the epochs without a solution (each epoch stands for the step up to
    the next one), as one PolyCollection labelled `label`; None if there is none."""
    runs = _runs(~np.asarray(solution, bool))
    if not runs or t.size == 0:
        return None
    x = mdates.date2num(t)
    step = float(np.median(np.diff(x))) if x.size > 1 else 0.0
    ends = np.append(x[1:], x[-1] + step)
    spans = [(x[a], ends[b - 1] - x[a]) for a, b in runs]
    return ax.broken_barh(spans, (0.0, 1.0), transform=ax.get_xaxis_transform(),
                          facecolor="0.85", edgecolor="none", alpha=0.7, zorder=0, label=label)


def _precision_lines(ax, t, u, keys, solution: np.ndarray) -> None:
    """Each series as a solid line over the solution epochs (NaN gaps elsewhere) and, where
    the covariance is only propagated, as a thin dotted line of the same colour."""
    propagated = False
    for key, label in keys:
        v = u[key].values.astype(float)
        (line,) = ax.plot(t, np.where(solution, v, np.nan), lw=1, label=label)
        prop = np.where(~solution & np.isfinite(v), v, np.nan)
        if np.isfinite(prop).any():
            ax.plot(t, prop, lw=0.5, ls=":", color=line.get_color(),
                    label=None if propagated else "propagated covariance (no update)")
            propagated = True


def precision_figure(prec: xr.Dataset, user: str, title_extra: str = "",
                     window: tuple | None = None):
    """The figure of `plot_precision` (not saved): the precision while there is a solution,
    gaps shaded "no solution" (the seed's figures show no value there), the propagated
    covariance of the gaps as a thin dotted line."""
    u = prec.sel(user=user)
    if window is not None:
        u = u.sel(time=slice(*window))
    t = u["time"].values
    sol = solution_mask(u)
    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(13, 4.5), constrained_layout=True)
    _precision_lines(ax1, t, u, (("pos_h_3sigma_m", "horizontal"), ("pos_v_3sigma_m", "vertical"),
                                 ("pos_3d_3sigma_m", "3-D")), sol)
    ax1.set_yscale("log")
    ax1.set_ylabel("position precision, 3-sigma (m)")
    ax1.set_title(f"{user}: position precision{title_extra}")
    _precision_lines(ax2, t, u, (("vel_h_3sigma_mps", "horizontal"),
                                 ("vel_v_3sigma_mps", "vertical")), sol)
    ax2.set_yscale("log")
    ax2.set_ylabel("velocity precision, 3-sigma (m/s)")
    ax2.set_title(f"{user}: velocity precision{title_extra}")
    for ax in (ax1, ax2):
        shade_no_solution(ax, t, sol)
        ax.legend(fontsize=8, loc="upper right")
        _time_axis(ax)
    models = model_caption(prec.attrs)
    if models:
        fig.suptitle(models, fontsize=9)
    return fig


def model_caption(attrs) -> str:
    """The modelling choices a precision figure rests on, from precision.nc attributes:
    "SISE model white, kinematic filter process noise continuous, filter step 1 s" ("" when
    the dataset does not carry them)."""
    parts = []
    if "sise_model" in attrs:
        parts.append(f"SISE model {attrs['sise_model']}")
    if "process_noise_model" in attrs:
        parts.append(f"kinematic filter process noise {attrs['process_noise_model']}")
    if "filter_step_s" in attrs:
        parts.append(f"filter step {float(attrs['filter_step_s']):g} s")
    if "precision_step_s" in attrs:  # [output] precision_series = "decimated"
        parts.append(f"series kept every {float(attrs['precision_step_s']):g} s")
    return ", ".join(parts)


def plot_precision(prec: xr.Dataset, user: str, path: Path, title_extra: str = "",
                   window: tuple | None = None) -> Path:
    """3-sigma position (left) and velocity (right) precision, like the seed's Figures 4, 6, 9."""
    return _save(precision_figure(prec, user, title_extra, window), path)


def plot_precision_all(prec: xr.Dataset, out_dir: Path, zoom_s: float = 4 * 3600.0) -> list[Path]:
    """Full span per user, plus a zoom on the first `zoom_s` after the first fix for long runs."""
    stems = _stems(prec["user"].values)
    return [p for user in prec["user"].values
            for p in plot_user_precision(prec, str(user), stems[str(user)], out_dir, zoom_s)]


def plot_user_precision(prec: xr.Dataset, user: str, stem: str, out_dir: Path,
                        zoom_s: float = 4 * 3600.0) -> list[Path]:
    """One user's precision figures: precision_STEM.png over the full span and, for a run
    longer than 1.5 `zoom_s` with a fix, precision_zoom_STEM.png over the first `zoom_s` after
    the first fix (the one zoom rule, also for `lunanav.results.plot_jobs`)."""
    out_dir = Path(out_dir)
    paths = [plot_precision(prec, user, out_dir / f"precision_{stem}.png")]
    times = prec["time"].values
    span_s = (times[-1] - times[0]) / np.timedelta64(1, "s")
    fixed = np.isfinite(prec["pos_3d_3sigma_m"].sel(user=user).values)
    if span_s > 1.5 * zoom_s and fixed.any():
        t0 = times[np.argmax(fixed)]
        window = (t0, t0 + np.timedelta64(int(zoom_s), "s"))
        paths.append(plot_precision(prec, user, out_dir / f"precision_zoom_{stem}.png",
                                    f" (first {zoom_s / 3600:g} h)", window))
    return paths


def plot_sweep(sweep: xr.Dataset, user: str, path: Path, limit_m: float | None = 90.0) -> Path:
    """Landing precision against SISE orbit error, one line per clock error (seed Figure 10)."""
    fig, ax = plt.subplots(figsize=(8, 5), constrained_layout=True)
    s = sweep.sel(user=user)
    for clk in s["clock_m"].values:
        ax.plot(s["orbit_m"].values, s["pos_h_3sigma_m"].sel(clock_m=clk).values, "o-", lw=1.2,
                label=f"clock {clk:g} m")
    if limit_m is not None:
        ax.axhline(limit_m, color="r", ls="--", lw=1, label=f"ISECG GER-018 {limit_m:g} m")
    ax.set_xlabel("SISE orbit error, 1-sigma per axis (m)")
    ax.set_ylabel("horizontal position precision, 3-sigma (m)")
    ax.set_title(f"{user}: precision at {sweep.attrs.get('report_at', 'report time')}")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8, loc="upper left")
    return _save(fig, path)
