"""Multi-user summary figures: one PNG per quantity, readable from 1 to 1,000+ users.

Each figure has two panels over time (UTC):

- left, the distribution across users: the 5-95 % and 25-75 % percentile bands and the median
  (numpy's "linear" percentile, `percentile_bands`), plus up to three named users as thin
  lines (by default the best, the median and the worst user by the 95th percentile of the
  quantity over time, `pick_named_users`);
- right, a user x time heat map of the same quantity (grey where it has no value: no fix, no
  tracked satellite, no solution).

Quantities (`SPECS`): PDOP, HDOP and VDOP; the number of tracked satellites with the share of
users that have a fix; the weakest tracked C/N0 of each user (the link that limits its ranging
noise, NaN where nothing is tracked); and, where the precision dataset is there, the horizontal
and vertical 3-sigma position and horizontal 3-sigma velocity over the epochs with a solution
(`plots.solution_mask`). The inputs are the datasets `lunanav run` writes (results.nc
(time, user[, satellite]) at the scenario step, precision.nc (time, user) at the filter step).

Long series are reduced to at most `max_points` time blocks before drawing: each user's WORST
value in the block (max for DOP and precision, min for satellites and C/N0; `block_worst`),
then the percentiles across users of those block values, so an outage or a spike is never
averaged away. At the 60 s results step a day is 1,441 epochs and is drawn unreduced.

The statistics are computed in the calling process (numpy, vectorised over users); what
crosses to a drawing worker is a small `SummaryData` (a few MB for 1,000 users), drawn by
`render_summary`. Parallel drawing, the per-user figure jobs and the `--plots` policy are in
`lunanav.results.plot_jobs`. Every PNG is written atomically (`lunanav.core.atomic`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import xarray as xr

from lunanav.core.atomic import atomic_path
from lunanav.core.errors import LunanavError
from lunanav.results.mpl import mcolors, mdates, mticker, plt
from lunanav.results.plots import model_caption, solution_mask
from lunanav.results.series_file import iter_user_blocks

#: percentiles of the bands (lower outer, lower inner, median, upper inner, upper outer)
BAND_PERCENTILES = (5.0, 25.0, 50.0, 75.0, 95.0)
#: time blocks drawn at most (a 1 Hz day, 86,401 epochs, becomes 1,440 blocks of 61 s)
MAX_POINTS = 1500
#: user names on the heat map's axis up to this many users, else the user index
MAX_NAMED_ROWS = 25


@dataclass(frozen=True)
class QuantitySpec:
    """How one quantity is summarised and drawn."""

    key: str              # file stem: summary_<key>.png
    label: str            # axis label, with the unit
    worst: str            # "max" or "min": which block value is the worst one
    log: bool = False     # logarithmic colour scale and y axis
    vmax: float | None = None  # upper limit of the y axis and the colour scale
    step: bool = False    # integer-valued (drawn as steps, discrete colours)


SPECS = {
    "pdop": QuantitySpec("pdop", "PDOP", "max", vmax=20.0),
    "hdop": QuantitySpec("hdop", "HDOP", "max", vmax=20.0),
    "vdop": QuantitySpec("vdop", "VDOP", "max", vmax=20.0),
    "n_tracked": QuantitySpec("n_tracked", "satellites tracked", "min", step=True),
    "cn0_weakest_tracked_dbhz": QuantitySpec("cn0_weakest_tracked_dbhz",
                                             "weakest tracked C/N0 (dB-Hz)", "min"),
    "pos_h_3sigma_m": QuantitySpec("pos_h_3sigma_m", "horizontal position, 3-sigma (m)", "max",
                                   log=True),
    "pos_v_3sigma_m": QuantitySpec("pos_v_3sigma_m", "vertical position, 3-sigma (m)", "max",
                                   log=True),
    "vel_h_3sigma_mps": QuantitySpec("vel_h_3sigma_mps", "horizontal velocity, 3-sigma (m/s)",
                                     "max", log=True),
}
RESULT_KEYS = ("pdop", "hdop", "vdop", "n_tracked", "cn0_weakest_tracked_dbhz")
PRECISION_KEYS = ("pos_h_3sigma_m", "pos_v_3sigma_m", "vel_h_3sigma_mps")


@dataclass
class SummaryData:
    """What a worker needs to draw one summary figure (small: blocks, not epochs)."""

    spec: QuantitySpec
    time: np.ndarray                 # (block,) datetime64[ns], start of each block
    bands: np.ndarray                # (len(BAND_PERCENTILES), block), NaN where no user has one
    heat: np.ndarray                 # (user, block) float32
    users: list[str]
    named: dict[str, np.ndarray]     # user name -> (block,) series
    title: str
    caption: str = ""
    hline: tuple[float, str] | None = None   # (value, label) on the left panel
    share: np.ndarray | None = None  # (block,) share of users with a fix (right-hand axis)
    extra: dict = field(default_factory=dict)


# ---------------------------------------------------------------------------------------------
# statistics (numpy, no plotting)


def percentile_bands(values: np.ndarray, q=BAND_PERCENTILES) -> np.ndarray:
    """Percentiles over the last axis ignoring NaN, numpy's "linear" method
    (x[lo] + (x[hi] - x[lo]) * frac at rank (n - 1) q / 100), vectorised over the leading
    axes: values (time, user) -> (len(q), time); NaN where a row has no finite value (no
    warning, unlike np.nanpercentile on an all-NaN row)."""
    v = np.sort(np.asarray(values, dtype=float), axis=-1)  # NaN sort last
    n = np.isfinite(v).sum(axis=-1)
    out = np.full((len(q),) + v.shape[:-1], np.nan)
    ok = n > 0
    if not ok.any():
        return out
    last = np.maximum(n - 1, 0)
    for i, qi in enumerate(q):
        rank = last * (float(qi) / 100.0)
        lo = np.floor(rank).astype(np.int64)
        hi = np.minimum(lo + 1, last)
        frac = rank - lo
        a = np.take_along_axis(v, lo[..., None], axis=-1)[..., 0]
        b = np.take_along_axis(v, hi[..., None], axis=-1)[..., 0]
        out[i] = np.where(ok, a + (b - a) * frac, np.nan)
    return out


def block_worst(values: np.ndarray, k: int, worst: str) -> np.ndarray:
    """Blocks of `k` consecutive epochs along axis 0 reduced to their worst finite value
    (np.fmax / np.fmin ignore NaN; an all-NaN block stays NaN); the last block may be short.
    values (time, ...) -> (ceil(time / k), ...)."""
    if worst not in ("max", "min"):
        raise LunanavError(f"block_worst: worst must be 'max' or 'min', not {worst!r}")
    v = np.asarray(values, dtype=float)
    if k <= 1:
        return v
    nb = math.ceil(v.shape[0] / k)
    pad = np.full((nb * k - v.shape[0],) + v.shape[1:], np.nan)
    blocks = np.concatenate([v, pad]).reshape((nb, k) + v.shape[1:])
    return (np.fmax if worst == "max" else np.fmin).reduce(blocks, axis=1)


def block_size(n_epochs: int, max_points: int = MAX_POINTS) -> int:
    """Epochs per block so that at most `max_points` blocks are drawn."""
    return max(1, math.ceil(n_epochs / max(int(max_points), 1)))


def weakest_tracked_cn0(ds: xr.Dataset) -> np.ndarray:
    """(time, user) lowest C/N0 among each user's tracked satellites, NaN where none."""
    cn0 = np.where(ds["tracked"].values.astype(bool), ds["cn0_dbhz"].values, np.nan)
    return np.fmin.reduce(cn0, axis=-1) if cn0.shape[-1] else np.full(cn0.shape[:-1], np.nan)


def pick_named_users(heat: np.ndarray, users: list[str], worst: str, n: int = 3) -> list[str]:
    """Up to `n` users to draw by name: the best, the median and the worst by the 95th
    percentile (for 'max' quantities; 5th for 'min') of their block values; users without a
    value are left out; all users when there are no more than `n`."""
    if len(users) <= n:
        return list(users)
    score = percentile_bands(heat, (95.0 if worst == "max" else 5.0,))[0]
    have = np.flatnonzero(np.isfinite(score))
    if have.size == 0:
        return []
    order = have[np.argsort(score[have], kind="stable")]
    if worst == "min":
        order = order[::-1]  # best (highest) first
    picks = [order[0], order[len(order) // 2], order[-1]][:n]
    return [users[i] for i in dict.fromkeys(int(p) for p in picks)]


def summarise(t: np.ndarray, values: np.ndarray, users, spec: QuantitySpec, title: str,
              max_points: int = MAX_POINTS, named: list[str] | None = None,
              **fields) -> SummaryData:
    """SummaryData of a (time, user) quantity: block-worst values, bands across users,
    named users (`named`, else `pick_named_users`)."""
    values = np.asarray(values, dtype=float)
    users = [str(u) for u in users]
    if values.shape != (len(t), len(users)):
        raise LunanavError(f"summary '{spec.key}': values have shape {values.shape}, expected "
                           f"(time, user) = ({len(t)}, {len(users)})")
    k = block_size(len(t), max_points)
    return summarise_heat(t, block_worst(values, k, spec.worst), k, users, spec, title, named,
                          **fields)


def summarise_heat(t: np.ndarray, heat: np.ndarray, k: int, users: list[str],
                   spec: QuantitySpec, title: str, named: list[str] | None = None,
                   **fields) -> SummaryData:
    """`summarise` from the block-worst values `heat` (blocks of `k` epochs, user)."""
    names = pick_named_users(heat.T, users, spec.worst) if named is None else list(named)
    unknown = [u for u in names if u not in users]
    if unknown:
        raise LunanavError(f"summary '{spec.key}': unknown user(s) {unknown}")
    idx = {u: i for i, u in enumerate(users)}
    return SummaryData(spec=spec, time=np.asarray(t)[::k], bands=percentile_bands(heat),
                       heat=heat.T.astype(np.float32), users=users,
                       named={u: heat[:, idx[u]] for u in names}, title=title,
                       extra={"reduced": k > 1, "epochs_per_block": k}, **fields)


def results_summaries(ds: xr.Dataset, keys=RESULT_KEYS, max_points: int = MAX_POINTS,
                      named: list[str] | None = None) -> list[SummaryData]:
    """SummaryData of results.nc quantities (DOP: NaN where there is no fix, as stored)."""
    t, users = ds["time"].values, ds["user"].values
    name = ds.attrs.get("scenario_name", "")
    k = block_size(len(t), max_points)
    out = []
    for key in keys:
        spec = SPECS[key]
        fields: dict = {}
        if key == "cn0_weakest_tracked_dbhz":
            values = weakest_tracked_cn0(ds)
            thr = ds.attrs.get("tracking_threshold_dbhz")
            if thr is not None:
                fields["hline"] = (float(thr), f"tracking threshold {float(thr):g} dB-Hz")
        else:
            values = ds[key].values
        if key == "n_tracked":
            fields["hline"] = (4.0, "fix needs >= 4")
            fix = ds["fix"].values.astype(float).mean(axis=1)[:, None]
            fields["share"] = block_worst(fix, k, "min")[:, 0]
        frames = sorted({str(f) for f in np.atleast_1d(ds["dop_frame"].values)}) \
            if key.endswith("dop") and "dop_frame" in ds.coords else []
        caption = f"DOP frame: {', '.join(frames)}" if frames else ""
        out.append(summarise(t, values, users, spec, f"{name}: {spec.label}, {len(users)} users",
                             max_points, named, caption=caption, **fields))
    return out


def precision_summaries(prec: xr.Dataset, keys=PRECISION_KEYS, max_points: int = MAX_POINTS,
                        named: list[str] | None = None) -> list[SummaryData]:
    """SummaryData of precision.nc 3-sigma figures over the epochs with a solution."""
    t, users = prec["time"].values, [str(u) for u in prec["user"].values]
    keys = [k for k in keys if k in prec]
    k = block_size(len(t), max_points)
    needed = [v for v in (*keys, "pos_3d_3sigma_m", "fixed", "no_update", "solution") if v in prec]
    heats: dict[str, list] = {key: [] for key in keys}
    for block in iter_user_blocks(prec, list(dict.fromkeys(needed))):  # a file: by users
        sol = solution_mask(block)
        for key in keys:  # block_worst is per user: the blocks' columns side by side
            heats[key].append(block_worst(np.where(sol, block[key].values, np.nan), k,
                                          SPECS[key].worst))
        del block, sol  # before the next block is read
    out = []
    for key in keys:
        spec = SPECS[key]
        out.append(summarise_heat(t, np.concatenate(heats[key], axis=1), k, users, spec,
                                  f"{spec.label}, {len(users)} users (with a solution)",
                                  named, caption=model_caption(prec.attrs)))
    return out


# ---------------------------------------------------------------------------------------------
# drawing (runs in a worker process or in the caller)


def _time_axis(ax) -> None:
    loc = mdates.AutoDateLocator()
    ax.xaxis.set_major_locator(loc)
    ax.xaxis.set_major_formatter(mdates.ConciseDateFormatter(loc))
    ax.set_xlabel("time (UTC)")


def _bands_panel(ax, d: SummaryData) -> None:
    t, b, s = d.time, d.bands, d.spec
    kw = {"step": "post"} if s.step else {}
    ax.fill_between(t, b[0], b[4], color="tab:blue", alpha=0.18, lw=0, label="5-95 % of users",
                    **kw)
    ax.fill_between(t, b[1], b[3], color="tab:blue", alpha=0.35, lw=0, label="25-75 %", **kw)
    draw = ax.step if s.step else ax.plot
    extra = {"where": "post"} if s.step else {}
    draw(t, b[2], color="tab:blue", lw=1.4, label="median", **extra)
    for (name, series), color in zip(d.named.items(), ("tab:green", "tab:orange", "tab:red"),
                                     strict=False):
        draw(t, series, color=color, lw=0.8, alpha=0.9, label=name, **extra)
    if d.hline is not None:
        ax.axhline(d.hline[0], color="k", ls="--", lw=0.8, label=d.hline[1])
    if s.log:
        ax.set_yscale("log")
    if s.vmax is not None:
        ax.set_ylim(0, s.vmax)
    if s.step:
        ax.yaxis.set_major_locator(mticker.MaxNLocator(integer=True))
    if d.share is not None:
        ax2 = ax.twinx()
        ax2.plot(t, d.share, color="0.3", lw=0.8, ls=":", label="share of users with a fix")
        ax2.set_ylim(0, 1.05)
        ax2.set_ylabel("share of users with a fix")
        ax2.legend(fontsize=7, loc="lower right")
    ax.set_ylabel(s.label)
    ax.set_title("across users (worst value per time block)" if d.extra.get("reduced")
                 else "across users")
    ax.legend(fontsize=7, loc="upper left", ncol=2)
    ax.grid(True, alpha=0.3)
    _time_axis(ax)


def _heat_norm(d: SummaryData):
    finite = d.heat[np.isfinite(d.heat)]
    if finite.size == 0:
        return mcolors.Normalize(0.0, 1.0)
    lo, hi = float(finite.min()), float(finite.max())
    if d.spec.vmax is not None:
        hi = min(hi, d.spec.vmax) if hi > lo else d.spec.vmax
    if d.spec.log and lo > 0:
        return mcolors.LogNorm(lo, max(hi, lo * 1.0001))
    if d.spec.step:
        return mcolors.BoundaryNorm(np.arange(math.floor(lo) - 0.5, math.ceil(hi) + 1.0), 256)
    return mcolors.Normalize(lo, hi if hi > lo else lo + 1.0)


def _heat_panel(fig, ax, d: SummaryData) -> None:
    x = mdates.date2num(d.time)
    step = float(np.median(np.diff(x))) if x.size > 1 else 1.0 / 1440.0
    cmap = plt.get_cmap("viridis_r" if d.spec.worst == "max" else "viridis").with_extremes(
        bad="0.85")
    n = len(d.users)
    im = ax.imshow(np.ma.masked_invalid(d.heat), aspect="auto", origin="lower",
                   interpolation="nearest", cmap=cmap, norm=_heat_norm(d),
                   extent=(x[0], x[-1] + step, -0.5, n - 0.5))
    ax.xaxis_date()
    if n <= MAX_NAMED_ROWS:
        ax.set_yticks(range(n), d.users, fontsize=7 if n > 10 else 8)
    else:
        ax.set_ylabel("user (index in the dataset)")
    fig.colorbar(im, ax=ax, label=d.spec.label, extend="max" if d.spec.vmax else "neither")
    ax.set_title("per user (grey: no value)")
    _time_axis(ax)


def summary_figure(d: SummaryData):
    """The figure of one SummaryData (not saved)."""
    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(14, 4.8), constrained_layout=True)
    _bands_panel(ax1, d)
    _heat_panel(fig, ax2, d)
    fig.suptitle(d.title + (f"\n{d.caption}" if d.caption else ""), fontsize=10)
    return fig


def render_summary(d: SummaryData, path: Path) -> Path:
    """Draw and write one summary PNG atomically; the path."""
    fig = summary_figure(d)
    try:
        with atomic_path(Path(path)) as tmp:
            fig.savefig(tmp, dpi=110, format="png")
    finally:
        plt.close(fig)
    return Path(path)


def summary_paths(data: list[SummaryData], out_dir: Path) -> list[Path]:
    """out_dir / summary_<key>.png for each SummaryData."""
    return [Path(out_dir) / f"summary_{d.spec.key}.png" for d in data]
