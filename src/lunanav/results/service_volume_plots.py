"""The service-volume figure (matplotlib, Agg): per shell, the zonal mean and least share of
the day that counts for a coverage requirement against latitude, with the requirement's
least share; the title states the requirement, the grid and the time span."""

from __future__ import annotations

from pathlib import Path

import xarray as xr

from lunanav.core.atomic import atomic_path
from lunanav.results.mpl import plt
from lunanav.results.requirements import COVERAGE_BY_ID


def plot_service_volume(ds: xr.Dataset, out: Path, rid: str = "LCRNS-GDOP6-40") -> Path:
    """`service_volume_<rid>.png`: share vs latitude per shell (mean solid, least dashed)."""
    req = COVERAGE_BY_ID[rid]
    var = f"{req.dop}_below_share" if req.dop else "fix_share"
    share = ds[var].sel(dop_limit=req.dop_max) if req.dop else ds[var]
    fig, ax = plt.subplots(figsize=(7.5, 4.5))
    for k, h in enumerate(ds["shell_km"].values):
        s = share.sel(shell_km=h)
        line, = ax.plot(ds["lat"].values, s.mean("lon").values, label=f"{h:g} km mean")
        ax.plot(ds["lat"].values, s.min("lon").values, "--", color=line.get_color(),
                label="dashed: least over longitude" if k == 0 else None)
    ax.axhline(req.min_share, color="k", lw=1.0, label=f"required {req.min_share:.0%}")
    cond = f"{req.dop.upper()} <= {req.dop_max:g}" if req.dop else "a fix"
    span_h = (ds.attrs["n_epochs"] - 1) * ds.attrs["step_s"] / 3600.0
    ax.set_title(f"{rid}: share of {span_h:g} h with >= {req.min_tracked} signals and {cond}\n"
                 f"{ds.attrs['scenario']}, {ds.attrs['grid_deg']:g} deg cells, mask "
                 f"{ds.attrs['shell_elevation_mask']}\nEIRP {ds.attrs['payload_eirp_dbw']:g} "
                 f"dBW, tracking >= {ds.attrs['tracking_threshold_dbhz']:g} dB-Hz, elements "
                 f"{ds.attrs.get('constellation_elements_frame', '')}", fontsize=8)
    ax.set_xlabel("latitude (MOON_ME), deg")
    ax.set_ylabel("share of the span")
    ax.set_ylim(-0.02, 1.02)
    ax.grid(alpha=0.3)
    ax.legend(loc="upper left", fontsize=7, ncol=2)
    path = Path(out) / f"service_volume_{rid}.png"
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=110, format="png")
    plt.close(fig)
    return path


