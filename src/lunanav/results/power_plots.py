"""Figure of the received power against a signal specification's window (issue 14): per user,
each satellite's received power at a 0 dBic reference antenna over time, the window shaded,
and the assumptions that decide it in the caption (docs/standards.md section 6.2).
"""

from __future__ import annotations

from pathlib import Path

import xarray as xr

from lunanav.results.mpl import plt
from lunanav.results.plots import _save, _stems, _time_axis


def plot_received_power(ds: xr.Dataset, user: str, path: Path) -> Path:
    """received_power_dbw of `user` with the window of ds.attrs (results.nc of a run)."""
    u = ds.sel(user=user)
    t = u["time"].values
    lo, hi = (float(v) for v in ds.attrs["received_power_window_dbw"].split("(")[0].split(".."))
    fig, ax = plt.subplots(figsize=(10, 4.8), constrained_layout=True)
    ax.axhspan(lo, hi, color="tab:green", alpha=0.12, label=f"window {lo:g} .. {hi:g} dBW (TBC)")
    for sat in ds["satellite"].values:
        ax.plot(t, u["received_power_dbw"].sel(satellite=sat).values, lw=1, label=str(sat))
    ax.set_ylabel("received power (dBW)")
    ax.set_title(f"{user}: received power of {ds.attrs.get('signal', 'the signal')} "
                 f"(below the window: {ds.attrs['received_power_fraction_below']:.0%} of the "
                 "visible samples)\n"
                 f"EIRP {ds.attrs.get('signal_eirp_dbw', '')} dBW + transmit pattern - free-space "
                 "loss, at a 0 dBic RHCP antenna before receiver losses (assumption)", fontsize=9)
    ax.legend(ncol=3, fontsize=8, loc="upper right")
    _time_axis(ax)
    return _save(fig, path)


def plot_received_power_all(ds: xr.Dataset, out_dir: Path) -> list[Path]:
    """One figure per user when results.nc holds the received-power check; else none."""
    if "received_power_dbw" not in ds:
        return []
    stems = _stems(ds["user"].values)
    return [plot_received_power(ds, str(u), Path(out_dir) / f"received_power_{stems[str(u)]}.png")
            for u in ds["user"].values]
