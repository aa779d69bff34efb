"""Coverage maps (matplotlib, Agg): global equirectangular and south-polar stereographic.

Both draw a (lat, lon) variable of a ``coverage_study.run_coverage`` dataset cell by cell
(``pcolormesh`` on the cell edges ``lat_bounds``/``lon_bounds``, so nothing is interpolated)
with a colour bar in the variable's units and the named ``grids.SITES`` marked and labelled.

South-polar stereographic projection (implemented here, no cartopy): the sphere is projected
from the north pole onto the plane tangent at the south pole,

    theta = pi/2 + lat                (angular distance from the south pole)
    rho   = 2 R tan(theta / 2)        (true scale at the pole, conformal)
    x = rho sin(lon),  y = rho cos(lon)

so the 0 deg meridian points up and 90 deg E to the right, the usual orientation of a south
polar map seen from above the pole (as EPSG:3031 for the Earth). x, y in km.

matplotlib is imported on the first map (the `lunanav.results.mpl` proxies, as the other
figure modules), not with this module: `lunanav coverage --no-plots` never imports it. The
DOP colour bars label their decades "10⁰ 10¹ 10²" in plain text (Unicode superscripts)
instead of matplotlib's mathtext "$10^{0}$": the same labels, without the mathtext parser
(about a tenth of a map's drawing time).
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import xarray as xr

from lunanav.core.atomic import atomic_path
from lunanav.core.constants import DEG, R_MOON_M
from lunanav.geometry.grids import SITES, Site
from lunanav.results.mpl import mcolors, mticker, plt

# Colour scales per variable: (colormap, vmin, vmax, scale, label template). DOPs use a
# logarithmic scale fixed at 1..100 so maps of different architectures compare directly.
_STYLES = {
    "availability": ("viridis", 0.0, 100.0, 100.0,
                     "availability: epochs with a fix and PDOP <= {pdop_max:g} [%]"),
    "fix_share": ("viridis", 0.0, 100.0, 100.0, "epochs with a fix (>= 4 tracked) [%]"),
    "pdop_p95": ("magma_r", 1.0, 100.0, 1.0,
                 "PDOP, 95th percentile over epochs with a fix [-] (grey: never a fix)"),
    "pdop_p50": ("magma_r", 1.0, 100.0, 1.0,
                 "PDOP, median over epochs with a fix [-] (grey: never a fix)"),
    "max_outage_s": ("magma", 0.0, None, 1.0 / 3600.0, "longest outage [h]"),
    "mean_in_view": ("viridis", 0.0, None, 1.0, "mean number of satellites tracked [-]"),
}
# Label offsets (points) cycled over the sites, so that close sites do not overprint.
_LABEL_OFFSETS = [(6, 6), (6, -12), (-8, 10), (-8, -14), (10, 0), (-10, 0)]
_SUPERSCRIPT = str.maketrans("-0123456789", "⁻⁰¹²³⁴⁵⁶⁷⁸⁹")


def decade_label(value: float, _pos=None) -> str:
    """'10⁰', '10¹', '10⁻¹' for an exact power of ten, '' otherwise (the minor ticks): what
    matplotlib's LogFormatterSciNotation writes with mathtext, as plain text."""
    if not (value > 0.0 and math.isfinite(value)):
        return ""
    exponent = round(math.log10(value))
    if not math.isclose(value, 10.0 ** exponent, rel_tol=1e-9):
        return ""
    return "10" + str(exponent).translate(_SUPERSCRIPT)


def south_polar_stereographic(lat_rad, lon_rad, radius_m: float = R_MOON_M):
    """(x_km, y_km) of the south-polar stereographic projection (see module doc)."""
    lat = np.asarray(lat_rad, dtype=float)
    lon = np.asarray(lon_rad, dtype=float)
    rho = 2.0 * radius_m * np.tan(0.5 * (0.5 * np.pi + lat)) / 1e3
    return rho * np.sin(lon), rho * np.cos(lon)


def _edges(ds: xr.Dataset, dim: str) -> np.ndarray:
    b = ds[f"{dim}_bounds"].values
    return np.concatenate([b[:, 0], b[-1:, 1]])


def _style(ds: xr.Dataset, var: str):
    pdop_max = float(ds.attrs.get("pdop_max", float("nan")))
    base = var.removesuffix("_no_terrain")  # coverage --terrain: the same scale without
    if base in _STYLES:
        cmap, lo, hi, scale, label = _STYLES[base]
        label = label if base == var else label.replace(" [", ", without terrain [", 1)
        return cmap, lo, hi, scale, label.format(pdop_max=pdop_max)
    if var.endswith("_terrain_change"):  # coverage --terrain: with - without, diverging
        vals = ds[var].values
        lim = float(np.nanmax(np.abs(vals))) if np.isfinite(vals).any() else 1.0
        scale = 100.0 if var.startswith("availability") else 1.0
        lim = max(lim * scale, 1e-9)
        unit = "%" if scale == 100.0 else ds[var].attrs.get("units", "")
        return ("RdBu", -lim, lim, scale,
                f"{var.removesuffix('_terrain_change')}: with terrain - without [{unit}]")
    units = ds[var].attrs.get("units", "")
    return "viridis", None, None, 1.0, f"{ds[var].attrs.get('long_name', var)} [{units}]"


def _mesh_kwargs(ds: xr.Dataset, var: str):
    cmap_name, lo, hi, scale, label = _style(ds, var)
    data = np.ma.masked_invalid(ds[var].values * scale)
    cmap = plt.get_cmap(cmap_name).with_extremes(bad="0.8")  # grey: NaN (never a fix)
    if hi is None:
        finite = data.compressed()
        hi = float(finite.max()) if finite.size and finite.max() > (lo or 0.0) else 1.0
    if var.startswith(("pdop", "gdop", "hdop", "vdop")):
        norm = mcolors.LogNorm(vmin=lo or 1.0, vmax=hi)
        return data, {"cmap": cmap, "norm": norm, "shading": "flat"}, label, "max"
    return data, {"cmap": cmap, "vmin": lo, "vmax": hi, "shading": "flat"}, label, "neither"


def _title(ds: xr.Dataset, what: str) -> str:
    a = ds.attrs
    return (f"{a.get('scenario', '')} [{a.get('constellation_source', '')}]: {what}\n"
            f"{a.get('n_satellites', '?')} satellites, "
            f"{a.get('start_utc', '')[:16]} .. {a.get('stop_utc', '')[:16]} UTC, "
            f"step {a.get('step_s', float('nan')):g} s, "
            f"mask {a.get('elevation_mask_deg', float('nan')):g} deg" + (
                f"; terrain: {a['terrain_dem']} DEM ({a['terrain_dem_resolution_m']:.0f} m), "
                f"{a['terrain_n_azimuth']} azimuths to {a['terrain_max_distance_km']:g} km, "
                f"{a['terrain_observer_height_m']:g} m above the DEM"
                if "terrain_dem" in a else ""))


def _mark_sites(ax, pts: list[tuple[str, float, float]]) -> None:
    for k, (name, x, y) in enumerate(pts):
        ax.plot(x, y, marker="*", ms=11, mfc="white", mec="black", mew=0.8, ls="none", zorder=5,
                clip_on=False)
        ax.annotate(name, (x, y), xytext=_LABEL_OFFSETS[k % len(_LABEL_OFFSETS)],
                    textcoords="offset points", fontsize=8, zorder=6, annotation_clip=False,
                    ha="left" if _LABEL_OFFSETS[k % len(_LABEL_OFFSETS)][0] >= 0 else "right",
                    bbox={"boxstyle": "round,pad=0.15", "fc": "white", "ec": "none", "alpha": 0.8})


def _colorbar(fig, mesh, ax, label: str, extend: str) -> None:
    cbar = fig.colorbar(mesh, ax=ax, label=label, shrink=0.85, extend=extend)
    if type(mesh.norm).__name__ == "LogNorm":  # decades as plain text, not mathtext
        cbar.formatter = mticker.FuncFormatter(decade_label)
        cbar.update_ticks()


def _save(fig, path: Path) -> Path:
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=110, format="png")
    plt.close(fig)
    return Path(path)


def plot_global_map(ds: xr.Dataset, var: str, path: Path,
                    sites: dict[str, Site] | None = None) -> Path:
    """Equirectangular map of `var` (lat, lon) with the sites marked; returns `path`."""
    sites = SITES if sites is None else sites
    data, kw, label, extend = _mesh_kwargs(ds, var)
    lon_e, lat_e = _edges(ds, "lon"), _edges(ds, "lat")
    fig, ax = plt.subplots(figsize=(11, 6), constrained_layout=True)
    mesh = ax.pcolormesh(lon_e, lat_e, data, **kw)
    ax.set_aspect("equal")
    ax.set_xticks(np.arange(math.ceil(lon_e[0] / 60.0) * 60.0, lon_e[-1] + 1e-9, 60.0))
    ax.set_yticks(np.arange(math.ceil(lat_e[0] / 30.0) * 30.0, lat_e[-1] + 1e-9, 30.0))
    ax.set_xlim(lon_e[0], lon_e[-1])  # after the ticks, which would widen the limits
    ax.set_ylim(lat_e[0], lat_e[-1])
    ax.grid(True, color="white", alpha=0.4, lw=0.5)
    ax.set_xlabel("longitude, MOON_ME [deg E]")
    ax.set_ylabel("latitude, MOON_ME [deg N]")
    inside = []
    for n, s in sites.items():
        lon = lon_e[0] + (s.lon_deg - lon_e[0]) % 360.0  # the site's longitude in the grid's range
        if lat_e[0] <= s.lat_deg <= lat_e[-1] and lon <= lon_e[-1]:
            inside.append((n, lon, s.lat_deg))
    _mark_sites(ax, inside)
    _colorbar(fig, mesh, ax, label, extend)
    ax.set_title(_title(ds, f"{var} (equirectangular)"), fontsize=10)
    return _save(fig, path)


def plot_south_polar_map(ds: xr.Dataset, var: str, path: Path, boundary_lat_deg: float = -60.0,
                         sites: dict[str, Site] | None = None) -> Path:
    """South-polar stereographic map of `var` over the cells south of `boundary_lat_deg`."""
    sites = SITES if sites is None else sites
    data, kw, label, extend = _mesh_kwargs(ds, var)
    lat_e, lon_e = _edges(ds, "lat"), _edges(ds, "lon")
    rows = np.nonzero(ds["lat"].values <= boundary_lat_deg)[0]
    if rows.size == 0:
        raise ValueError(f"the grid has no cells south of {boundary_lat_deg} deg")
    sel_e = lat_e[rows[0]: rows[-1] + 2]
    lat_g, lon_g = np.meshgrid(sel_e * DEG, lon_e * DEG, indexing="ij")
    x, y = south_polar_stereographic(lat_g, lon_g)
    fig, ax = plt.subplots(figsize=(8, 7.4), constrained_layout=True)
    mesh = ax.pcolormesh(x, y, data[rows[0]: rows[-1] + 1], **kw)
    rim = float(np.max(np.hypot(x, y)))
    # graticule: parallels every 10 deg, meridians every 30 deg
    t = np.linspace(0.0, 2.0 * np.pi, 361)
    for lat in np.arange(-80.0, boundary_lat_deg + 1e-9, 10.0):
        r = south_polar_stereographic(lat * DEG, 0.0)[1]
        ax.plot(r * np.sin(t), r * np.cos(t), color="white", lw=0.5, alpha=0.6)
        ax.text(0.0, -r, f"{lat:g}°", fontsize=7, color="0.2", ha="center", va="center",
                bbox={"boxstyle": "round,pad=0.1", "fc": "white", "ec": "none", "alpha": 0.7})
    for lon in np.arange(-150.0, 181.0, 30.0):
        xe, ye = south_polar_stereographic(np.array([-90.0, sel_e[-1]]) * DEG, lon * DEG)
        ax.plot(xe, ye, color="white", lw=0.5, alpha=0.6)
        xl, yl = 1.06 * xe[1], 1.06 * ye[1]
        ax.text(xl, yl, f"{lon:g}°", fontsize=7, ha="center", va="center", color="0.2")
    inside = []
    for n, s in sites.items():
        if s.lat_deg <= sel_e[-1]:
            sx, sy = south_polar_stereographic(s.lat_rad, s.lon_rad)
            inside.append((n, float(sx), float(sy)))
    _mark_sites(ax, inside)
    ax.set_aspect("equal")
    ax.set_xlim(-1.13 * rim, 1.13 * rim)
    ax.set_ylim(-1.13 * rim, 1.13 * rim)
    ax.set_xlabel("x [km] (polar stereographic, 90° E to the right)")
    ax.set_ylabel("y [km] (0° meridian up)")
    _colorbar(fig, mesh, ax, label, extend)
    ax.set_title(_title(ds, f"{var}, south of {sel_e[-1]:g}° (stereographic)"), fontsize=10)
    return _save(fig, path)


def plot_coverage_maps(ds: xr.Dataset, out: Path, variables=("availability", "pdop_p95"),
                       boundary_lat_deg: float = -60.0) -> list[Path]:
    """``<var>_global.png`` for each variable, and ``<var>_south_polar.png`` where the grid
    reaches south of `boundary_lat_deg` (else only the cells it has, if any south of 0)."""
    out = Path(out)
    written = []
    for var in variables:
        written.append(plot_global_map(ds, var, out / f"{var}_global.png"))
        lat = ds["lat"].values
        boundary = boundary_lat_deg if np.any(lat <= boundary_lat_deg) else (
            float(np.max(lat[lat < 0.0])) if np.any(lat < 0.0) else None)
        if boundary is not None:
            written.append(plot_south_polar_map(ds, var, out / f"{var}_south_polar.png",
                                                boundary))
    return written
