"""[terrain] in a scenario run (issue 13): DEM horizon masks of the surface users.

Once per run, for every static surface user, the terrain elevation per azimuth is marched over
the DEM (`lunanav.geometry.terrain.horizon_mask`: great circles out to ``max_distance_km``,
spherical Moon with its curvature, no refraction). Satellites whose elevation is below the
horizon at their azimuth (linear between the mask's azimuths) are removed from ``visible``
before tracking, on top of the elevation mask:

    terrain_blocked = visible_without_terrain & (el < horizon(az))
    visible         = visible_without_terrain & ~terrain_blocked

The observer is ``height_above_terrain_m`` above the DEM for users that set it (their position
is on the DEM too, `lunanav.scenario.build.surface_height_m`); a user left on the sphere
(``height_m``) looks from that point, lifted to the DEM surface where the DEM stands above it
(an observer under the ground would see nothing). The smooth-Moon occultation of a masked user
below the 1737.4 km sphere is tested against the sphere through the user
(`occultation_radius`): the DEM horizon, which holds the Moon's curvature, replaces the limb.
Orbit and trajectory users (a descent, a low orbit) have no fixed mask: every visible line of
sight is marched from the user's position at its epoch (lunanav.scenario.terrain_moving,
``[terrain] trajectory_users``, default true).
"""

from __future__ import annotations

import weakref
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from lunanav.core.constants import DEG, R_MOON_M
from lunanav.geometry.terrain import HorizonMask, horizon_mask, local_az_el
from lunanav.geometry.terrain_los import dem_max_height_m
from lunanav.scenario.build import build_terrain, surface_height_m
from lunanav.scenario.schema import LoadedScenario, SurfaceUserSpec
from lunanav.scenario.terrain_checks import terrain_on
from lunanav.scenario.terrain_moving import moving_users

_HORIZONS: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


@dataclass(frozen=True)
class SurfaceHorizons:
    """Horizon masks of the surface users: ``users`` (K,) indices into the scenario's users,
    ``mask`` with K sites in that order, and the DEM that made them."""

    users: np.ndarray
    mask: HorizonMask
    dem_name: str
    dem_source: str
    pixel_m: float
    sigma_m: float


def surface_horizons(loaded: LoadedScenario) -> SurfaceHorizons | None:
    """The surface users' horizon masks (None when [terrain] is off), computed once per
    loaded scenario."""
    if not terrain_on(loaded):
        return None
    if loaded in _HORIZONS:
        return _HORIZONS[loaded]
    t, dem = loaded.model.terrain, build_terrain(loaded)
    idx = [i for i, u in enumerate(loaded.model.users) if isinstance(u, SurfaceUserSpec)]
    specs = [loaded.model.users[i] for i in idx]
    lat = np.array([u.lat_deg for u in specs]) * DEG
    lon = np.array([u.lon_deg for u in specs]) * DEG
    # observer above the DEM: height_above_terrain_m, or the sphere height lifted to the DEM
    h_dem = dem.height_m(lat, lon) if specs else np.zeros(0)
    h_user = np.array([surface_height_m(loaded, u) for u in specs])
    above = np.maximum(h_user - h_dem, 0.0)
    mask = horizon_mask(dem, lat, lon, above, n_azimuth=t.n_azimuth,
                        max_distance_m=t.max_distance_km * 1e3)
    source = "bundled" if t.dem == "bundled" else str(Path(t.dem).name)
    out = SurfaceHorizons(np.array(idx, dtype=int), mask, dem.name, source,
                          float(dem.pixel_m), float(dem.sigma_m))
    _HORIZONS[loaded] = out
    return out


def occultation_radius(hz: SurfaceHorizons | None, user_pos_m: np.ndarray):
    """(U,) radius of the smooth Moon in each user's occultation test, or None (terrain off):
    R_MOON_M, except for the masked surface users below the sphere, whose sphere passes
    through the user (their terrain horizon, marched over the DEM with the Moon's curvature
    to max_distance, takes the place of the smooth limb)."""
    if hz is None or user_pos_m.shape[0] == 0:
        return None
    radius = np.full(user_pos_m.shape[1], R_MOON_M)
    r_user = np.linalg.norm(user_pos_m[0, hz.users], axis=-1)
    radius[hz.users] = np.minimum(R_MOON_M, r_user)
    return radius


def apply_terrain(hz: SurfaceHorizons | None, visible: np.ndarray, los_unit: np.ndarray,
                  axes: np.ndarray) -> dict:
    """{"visible": visible with the terrain removed, "terrain_blocked", "azimuth_deg"} for
    one time chunk ((T, U, S); LOS and axes in the same frame); {} when terrain is off."""
    if hz is None:
        return {}
    az, el = local_az_el(los_unit, axes)
    blocked = np.zeros(visible.shape, dtype=bool)
    if hz.users.size:
        sub = np.ascontiguousarray(az[:, hz.users])
        blocked[:, hz.users] = el[:, hz.users] < hz.mask.elevation_at(sub)
    blocked &= visible
    return {"visible": visible & ~blocked, "terrain_blocked": blocked,
            "azimuth_deg": np.degrees(az)}


def run_attrs_terrain(loaded: LoadedScenario) -> dict:
    """The DEM behind a precision run's tracking (precision.nc attributes); {} without."""
    hz = surface_horizons(loaded)
    if hz is None:
        return {}
    return {"terrain_dem": hz.dem_source, "terrain_dem_resolution_m": hz.pixel_m,
            "terrain": "surface users' satellites below the DEM horizon removed before "
                       "tracking (results.nc: terrain_blocked, horizon_elevation_deg)"}


def terrain_outputs(loaded: LoadedScenario, ds, arrays: dict):
    """results.nc with terrain: terrain_blocked, azimuth_deg (time, user, satellite),
    horizon_elevation_deg (user, azimuth; NaN for users without a mask) and the attributes
    naming the DEM and the march. Returns ds unchanged when terrain is off."""
    hz = surface_horizons(loaded)
    if hz is None or "terrain_blocked" not in arrays:
        return ds
    t = loaded.model.terrain
    tus = ("time", "user", "satellite")
    n_users = ds.sizes["user"]
    horizon = np.full((n_users, hz.mask.az_rad.size), np.nan)
    horizon[hz.users] = np.degrees(hz.mask.elevation_rad)
    ds = ds.assign_coords(azimuth=("azimuth", np.degrees(hz.mask.az_rad), {
        "units": "deg", "long_name": "azimuth of the horizon mask, from North towards East"}))
    ds["terrain_blocked"] = (tus, arrays["terrain_blocked"], {
        "long_name": "visible without terrain but below the DEM horizon (removed from "
                     "visible before tracking)"})
    ds["azimuth_deg"] = (tus, arrays["azimuth_deg"], {
        "units": "deg", "long_name": "azimuth of the satellite, from North towards East"})
    ds["elevation_mask_deg"] = ("user", [
        (u.elevation_mask_deg if u.elevation_mask_deg is not None
         else loaded.model.receiver.elevation_mask_deg if isinstance(u, SurfaceUserSpec)
         else -90.0) for u in loaded.model.users], {
        "units": "deg", "long_name": "elevation mask (the terrain horizon applies on top)"})
    ds["horizon_elevation_deg"] = (("user", "azimuth"), horizon, {
        "units": "deg", "long_name": "terrain elevation angle per azimuth (DEM horizon mask); "
                                     "NaN for users without one (orbit, trajectory)"})
    ds.attrs.update({
        "terrain_dem": hz.dem_source,
        "terrain_dem_name": hz.dem_name,
        "terrain_dem_resolution_m": hz.pixel_m,
        "terrain_dem_sigma_m": hz.sigma_m,
        "terrain_max_distance_km": float(t.max_distance_km),
        "terrain_n_azimuth": int(t.n_azimuth),
        "terrain_step_m": float(hz.mask.step_m),
        "terrain_model": (
            "horizon = max over great-circle samples (every step_m, out to max_distance) of "
            "atan2((R+hp)cos(d/R) - (R+h), (R+hp)sin(d/R)); spherical Moon R = 1737.4 km with "
            "its curvature, no refraction, bilinear DEM; satellites below the horizon "
            "(linear between azimuths) removed from visible on top of the elevation mask; "
            "surface users only"),
        "terrain_observer_height_m": np.asarray(hz.mask.observer_height_m, dtype=float),
    })
    moving = moving_users(loaded)
    if moving.size:  # orbit / trajectory users: every line of sight marched (terrain_moving)
        dem = build_terrain(loaded)
        ds.attrs["terrain_model"] = ds.attrs["terrain_model"].replace(
            "surface users only", "and for the orbit / trajectory users every visible line of "
            "sight marched over the DEM from the user's position at its epoch (the same "
            "elevation test, great circle along its azimuth; only lines of sight passing below "
            "the DEM's highest point, lunanav.geometry.terrain_los)")
        ds.attrs["terrain_moving_users"] = ", ".join(loaded.model.users[i].name for i in moving)
        ds.attrs["terrain_dem_max_height_m"] = dem_max_height_m(dem)
    return ds
