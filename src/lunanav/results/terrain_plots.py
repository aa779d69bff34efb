"""Horizon figures of a run with [terrain] (issue 13): ``horizon_<site>.png``.

A sky plot per surface user with a DEM horizon mask: azimuth clockwise from North, the radius
the zenith angle (90 deg - elevation, zenith at the centre, the local horizontal plane on the
90 deg circle, below it outside). The terrain (below the mask) is shaded, the elevation mask
is dashed, and the satellites' sky tracks over the run are drawn over it: tracked, visible
but not tracked, and hidden by the terrain (``terrain_blocked``). The caption names the DEM,
its resolution, the reach of the march and the observer height: the assumptions that decide
the figure.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import xarray as xr

from lunanav.core.atomic import atomic_path
from lunanav.core.output_folder import safe_name, unique_stems
from lunanav.results.mpl import plt


def _save(fig, path: Path) -> Path:
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=110, format="png")
    plt.close(fig)
    return path


def _caption(ds: xr.Dataset, j: int) -> str:
    a = ds.attrs
    h = np.atleast_1d(a.get("terrain_observer_height_m", np.nan))
    users = [str(u) for u in ds["user"].values]
    masked = [u for u, ok in zip(users, np.isfinite(ds["horizon_elevation_deg"].values[:, 0]),
                                 strict=True) if ok]
    hh = h[masked.index(users[j])] if users[j] in masked and h.size == len(masked) else np.nan
    return (f"DEM {a.get('terrain_dem')} ({a.get('terrain_dem_resolution_m', np.nan):.0f} m "
            f"rows), march to {a.get('terrain_max_distance_km', np.nan):g} km every "
            f"{a.get('terrain_step_m', np.nan):.0f} m, {a.get('terrain_n_azimuth')} azimuths;\n"
            f"observer at {hh:+.0f} m from the 1737.4 km sphere (DEM + height above it); "
            "spherical Moon with curvature, no "
            "refraction")


def plot_horizon(ds: xr.Dataset, user: str, path: Path, mask_deg: float | None = None) -> Path:
    """Sky plot of one user's DEM horizon and the satellites' tracks (see the module)."""
    users = [str(u) for u in ds["user"].values]
    j = users.index(user)
    az = np.radians(ds["azimuth"].values)
    hz = ds["horizon_elevation_deg"].values[j]
    el = ds["elevation_deg"].values[:, j]
    saz = np.radians(ds["azimuth_deg"].values[:, j])
    tracked = ds["tracked"].values[:, j].astype(bool)  # (a file read back may hold int8)
    visible = ds["visible"].values[:, j].astype(bool)
    blocked = ds["terrain_blocked"].values[:, j].astype(bool)
    el_min = float(min(-5.0, np.floor(np.nanmin(hz)) - 2.0))
    r_max = 90.0 - el_min
    fig = plt.figure(figsize=(7.2, 8.2), constrained_layout=True)
    ax = fig.add_subplot(projection="polar")
    ax.set_theta_zero_location("N")
    ax.set_theta_direction(-1)
    ring = np.append(az, az[0] + 2 * np.pi)
    zen = 90.0 - np.append(hz, hz[0])
    ax.fill_between(ring, zen, r_max, color="saddlebrown", alpha=0.45, lw=0,
                    label="terrain (DEM horizon)")
    ax.plot(ring, zen, color="saddlebrown", lw=1.2)
    ax.plot(ring, np.full(ring.size, 90.0), color="k", lw=0.6, ls=":", label="0 deg")
    if mask_deg is not None:
        ax.plot(ring, np.full(ring.size, 90.0 - mask_deg), color="k", lw=0.8, ls="--",
                label=f"elevation mask {mask_deg:g} deg")
    up = el >= el_min
    ax.scatter(saz[up & ~visible & ~blocked], 90.0 - el[up & ~visible & ~blocked], s=1.5,
               color="0.6", label="not visible (mask, beam, Moon)")
    ax.scatter(saz[visible & ~tracked], 90.0 - el[visible & ~tracked], s=2, color="tab:orange",
               label="visible, not tracked")
    ax.scatter(saz[tracked], 90.0 - el[tracked], s=2, color="tab:blue", label="tracked")
    ax.scatter(saz[blocked], 90.0 - el[blocked], s=6, marker="x", color="tab:red",
               label=f"hidden by terrain ({int(blocked.sum())} epoch-satellite pairs)")
    ax.set_rmax(r_max)
    ticks = [e for e in (60, 30, 10, 0, -10, -20) if 90 - e <= r_max]
    ax.set_rticks([90 - e for e in ticks])
    ax.set_yticklabels([f"{e} deg" for e in ticks], fontsize=7)
    ax.set_title(f"{user}: terrain horizon and satellite sky tracks", fontsize=11)
    ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(-0.12, -0.04), ncol=2)
    fig.get_layout_engine().set(rect=(0, 0.04, 1, 0.96))  # room for the caption below
    fig.text(0.5, 0.004, _caption(ds, j), ha="center", va="bottom", fontsize=7)
    return _save(fig, path)


def plot_horizons(ds: xr.Dataset, out_dir: Path) -> list[Path]:
    """horizon_<user>.png for every user with a mask (none without [terrain])."""
    if "horizon_elevation_deg" not in ds:
        return []
    stems = unique_stems([str(u) for u in ds["user"].values], safe_name)
    masks_deg = ds["elevation_mask_deg"].values if "elevation_mask_deg" in ds else None
    paths = []
    for j, user in enumerate(str(u) for u in ds["user"].values):
        if not np.all(np.isfinite(ds["horizon_elevation_deg"].values[j])):
            continue
        mask = None if masks_deg is None else float(masks_deg[j])
        paths.append(plot_horizon(ds, user, Path(out_dir) / f"horizon_{stems[user]}.png", mask))
    return paths
