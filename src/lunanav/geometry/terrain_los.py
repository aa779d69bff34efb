"""Terrain blocking of one line of sight from a user above the DEM (a descent, a low orbit):
the horizon seen from altitude, ray by ray (issue 13).

A static surface user's horizon is marched once per azimuth (lunanav.geometry.terrain
.horizon_mask). A moving user's horizon changes every epoch, so each (epoch, user, satellite)
line of sight is tested on its own, with the same equation: the ray leaves the observer at
distance r_o from the Moon's centre with elevation el (about the local vertical of the
sphere) along azimuth az; a terrain sample at ground angle theta along the great circle in
that azimuth, height h_p on the DEM, is seen at elevation

    el_p = atan2((R + h_p) cos(theta) - r_o, (R + h_p) sin(theta))

and blocks the ray when el_p > el (the same test as the surface mask, spherical Moon R, no
refraction; the ground track of a straight ray in the vertical plane is that great circle).

Where the march stops. The ray's distance from the centre at ground angle theta is
rho(theta) = r_o cos(el) / cos(el + theta); its lowest point is r_o cos(el) for el < 0 (r_o
for el >= 0). Terrain no higher than H_max (the DEM's highest point) can block only where
rho <= R + H_max, i.e. theta <= theta_max = acos(r_o cos(el) / (R + H_max)) - el; a ray whose
lowest point is above R + H_max is never blocked and is not marched (the smooth-Moon
occultation test alone decides it). So no altitude cut-off is needed, and none would be
right: from altitude h above the sphere only the lines of sight within

    band = acos(R / r_o) - acos((R + H_max) / r_o)

above the smooth limb can be blocked, and only those are marched. Over the bundled DEM
(H_max = 10.55 km) the band is 3.4 deg at 15 km altitude, 1.04 deg at 100 km, 0.29 deg at
1000 km (:func:`terrain_band_deg`): from altitude the terrain is never "below the limb", it
lifts the limb by up to that band. An
observer inside the DEM (a trajectory point under a crest) is lifted to the DEM surface, as
the surface users are.
"""

from __future__ import annotations

import numpy as np

from lunanav.core.frames import xyz_to_latlon

__all__ = ["dem_max_height_m", "los_terrain_blocked", "terrain_band_deg"]


def dem_max_height_m(terrain) -> float:
    """The DEM's highest point above the sphere, m (a raster with a fallback: the higher)."""
    h = float(np.nanmax(terrain.height_grid_m))
    fallback = getattr(terrain, "fallback", None)
    return h if fallback is None else max(h, dem_max_height_m(fallback))


def terrain_band_deg(altitude_m, h_max_m: float, radius_m: float) -> np.ndarray:
    """Width (deg) of the band above the smooth limb where terrain of height up to h_max can
    block, seen from ``altitude_m`` above the sphere (NaN below h_max: everywhere)."""
    r = radius_m + np.asarray(altitude_m, float)
    with np.errstate(invalid="ignore"):
        band = np.arccos(radius_m / r) - np.arccos((radius_m + h_max_m) / r)
    return np.where(r > radius_m + h_max_m, np.degrees(band), np.nan)


def los_terrain_blocked(terrain, pos_m: np.ndarray, los_unit: np.ndarray,
                        step_m: float | None = None, h_max_m: float | None = None,
                        chunk_points: int = 2_000_000) -> np.ndarray:
    """True where the DEM hides the line of sight ``los_unit`` (P, 3) from ``pos_m`` (P, 3),
    both in the DEM's body-fixed frame (m). Samples every ``step_m`` of ground distance
    (default half the DEM spacing) up to theta_max (see the module)."""
    pos = np.asarray(pos_m, float).reshape(-1, 3)
    los = np.asarray(los_unit, float).reshape(-1, 3)
    R = terrain.radius_m
    H = dem_max_height_m(terrain) if h_max_m is None else float(h_max_m)
    step = 0.5 * terrain.pixel_m if step_m is None else float(step_m)
    r_o = np.linalg.norm(pos, axis=-1)
    up = pos / r_o[:, None]
    lat, lon, _ = xyz_to_latlon(pos, R)
    r_o = np.maximum(r_o, R + terrain.height_m(lat, lon))  # lifted out of the ground
    sin_el = np.clip(np.einsum("pi,pi->p", los, up), -1.0, 1.0)
    el = np.arcsin(sin_el)
    lowest = np.where(el < 0.0, r_o * np.cos(el), r_o)
    out = np.zeros(len(pos), bool)
    cand = np.flatnonzero(lowest <= R + H)
    if not cand.size:
        return out
    theta_max = np.arccos(np.minimum(1.0, r_o[cand] * np.cos(el[cand]) / (R + H))) - el[cand]
    horiz = los[cand] - sin_el[cand, None] * up[cand]
    norm = np.linalg.norm(horiz, axis=-1, keepdims=True)
    horiz = np.where(norm > 1e-12, horiz / np.maximum(norm, 1e-300), _any_perpendicular(
        up[cand]))
    n_theta = max(1, int(np.ceil(theta_max.max() * R / step)))
    theta = step / R * np.arange(1, n_theta + 1)
    per = max(1, chunk_points // n_theta)
    for s in range(0, cand.size, per):
        c = slice(s, s + per)
        u, h = up[cand[c]], horiz[c]
        p = (np.cos(theta)[None, :, None] * u[:, None, :]
             + np.sin(theta)[None, :, None] * h[:, None, :])  # (n, K, 3) unit
        la = np.arcsin(np.clip(p[..., 2], -1.0, 1.0))
        lo = np.arctan2(p[..., 1], p[..., 0])
        rp = R + terrain.height_m(la, lo).reshape(la.shape)
        el_p = np.arctan2(rp * np.cos(theta) - r_o[cand[c], None], rp * np.sin(theta))
        el_p = np.where(np.isfinite(el_p) & (theta[None] <= theta_max[c, None]), el_p, -np.inf)
        out[cand[c]] = el_p.max(axis=1) > el[cand[c]]
    return out


def _any_perpendicular(u: np.ndarray) -> np.ndarray:
    """A unit vector perpendicular to each row of u (for a vertical line of sight)."""
    a = np.where(np.abs(u[:, 2:3]) < 0.9, [[0.0, 0.0, 1.0]], [[1.0, 0.0, 0.0]])
    v = np.cross(u, a)
    return v / np.linalg.norm(v, axis=-1, keepdims=True)
