"""Radar altimeter and Doppler velocimeter measurement models against the DEM terrain.

Everything is in the DEM's body-fixed frame (MOON_ME), m and m/s; the caller rotates the
filter's MOON_ICRF state (r_me = R r_icrf, v_me = R (v_icrf - w x r_icrf)) and the
Jacobians back (H_icrf = H_me R for position).

Altimeter (slant range along the boresight to the terrain, not to the sphere):

    z = s(r, d) + e,   s: first crossing of r + s d with the DEM (lunanav.geometry.terrain_ray)
    H_r = ds/dr = -grad g^T / (grad g . d),  H_d = s H_r,  H_psi = H_d [d x]

    with the attitude error of lunanav.estimation.imu (C^ = (I - [psi x]) C: the computed
    boresight is d - psi x d = d + [d x] psi). Variance (per measurement):

    var = sigma_0^2 + (k s)^2 + (sigma_dem / (u . d))^2

    sigma_0 + k s: the sensor (constant plus proportional to range); sigma_dem: the DEM's
    height error, mapped into slant range through the incidence on the local vertical u.

Doppler velocimeter (3-4 beams b_i, unit, body frame, pointing at the ground; the measured
quantity is the approach speed along the beam, -d(range_i)/dt):

    z_i = b_i^T v + e_i,   b_i = C b_i,body,  v: velocity relative to the surface (MOON_ME)
    H_v = b_i^T,  H_psi = -(b_i x v)^T     (z^ - z = b^T dv + (d + [d x] psi - d)^T v)
    var_i = sigma_v0^2 + (k_v |v|)^2

Default accuracies are assumptions of the right order for landing radars (e.g. the Mars
Science Lab Terminal Descent Sensor, Pollard & Sadowy 2005, IEEE Aerospace Conf.; NASA's
Navigation Doppler Lidar, Amzajerdian et al. 2016): see docs/terrain_and_sensors.md.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from lunanav.core.errors import LunanavError
from lunanav.core.frames import xyz_to_latlon
from lunanav.geometry.terrain_ray import ray_range_jacobians, ray_terrain_range_m


@dataclass(frozen=True)
class AltimeterSpec:
    """Radar altimeter: 1-sigma constant and proportional range noise, maximum range, DEM
    error (None: the terrain's ``sigma_m``), boresight: None = the local nadir (pointing
    known), else a body-frame unit vector (:func:`body_boresight`) that the lander's attitude
    turns, so that the attitude error enters the range (H_psi). Defaults are assumptions."""

    sigma_m: float = 0.5
    sigma_fraction: float = 0.005
    max_range_m: float = 30e3
    sigma_dem_m: float | None = None
    boresight_body: tuple | None = None

    def __post_init__(self) -> None:
        if not (self.sigma_m >= 0 and self.sigma_fraction >= 0 and self.max_range_m > 0):
            raise LunanavError("altimeter: sigma_m, sigma_fraction >= 0 and max_range_m > 0")
        if self.boresight_body is not None and not np.isclose(
                np.linalg.norm(self.boresight_body), 1.0):
            raise LunanavError("altimeter: boresight_body must be a unit vector")


def body_boresight(off_axis_rad: float) -> tuple:
    """Body-frame boresight along -z (against the thrust axis z, the descent attitude of
    lunanav.estimation.fusion) tilted by ``off_axis_rad`` towards +x: (sin a, 0, -cos a)."""
    return (float(np.sin(off_axis_rad)), 0.0, float(-np.cos(off_axis_rad)))


@dataclass(frozen=True)
class VelocimeterSpec:
    """Doppler velocimeter: beams (B, 3) in the body frame (normalised), 1-sigma constant and
    proportional noise per beam. Default: three beams 20 deg off the -z body axis at
    azimuths 0/120/240 deg (the three-velocity-beam layout of the Apollo LM landing radar
    and of NASA's NDL; the cant angle is an assumption)."""

    beams_body: tuple = tuple(map(tuple, (
        [np.sin(np.radians(20)) * np.cos(a), np.sin(np.radians(20)) * np.sin(a),
         -np.cos(np.radians(20))] for a in np.radians([0.0, 120.0, 240.0]))))
    sigma_mps: float = 0.02
    sigma_fraction: float = 0.002

    def unit_beams(self) -> np.ndarray:
        b = np.asarray(self.beams_body, dtype=float)
        if b.ndim != 2 or b.shape[1] != 3 or not 1 <= b.shape[0] <= 6:
            raise LunanavError(f"velocimeter: beams must be (B, 3) with 1..6 beams, got "
                               f"{b.shape}")
        return b / np.linalg.norm(b, axis=1, keepdims=True)


def _skew(v):
    z = np.zeros_like(v[..., 0])
    return np.stack([np.stack([z, -v[..., 2], v[..., 1]], -1),
                     np.stack([v[..., 2], z, -v[..., 0]], -1),
                     np.stack([-v[..., 1], v[..., 0], z], -1)], -2)


def altimeter_range_m(terrain, pos_m: np.ndarray, boresight: np.ndarray,
                      spec: AltimeterSpec = AltimeterSpec(), step_m: float | None = None):
    """True slant range (...,) from body-fixed ``pos_m`` (..., 3) along unit ``boresight``
    (..., 3) to the DEM; NaN beyond ``spec.max_range_m`` (no return)."""
    return ray_terrain_range_m(terrain, pos_m, boresight, spec.max_range_m, step_m)


def altimeter_jacobians(terrain, pos_m, boresight, range_m, delta_m: float | None = None):
    """(H_r (..., 3), H_d (..., 3), H_psi (..., 3)) of the slant range (see the module)."""
    H_r, H_d = ray_range_jacobians(terrain, pos_m, boresight, range_m, delta_m)
    H_psi = np.einsum("...i,...ij->...j", H_d, _skew(np.asarray(boresight, float)))
    return H_r, H_d, H_psi


def _cos_incidence(terrain, pos_m, boresight, range_m) -> np.ndarray:
    """|u . d| with u the local vertical of the sphere at the terrain hit."""
    s = np.asarray(range_m, float)
    d = np.asarray(boresight, float)
    lat, lon, _ = xyz_to_latlon(np.asarray(pos_m, float) + s[..., None] * d, terrain.radius_m)
    up = np.stack([np.cos(lat) * np.cos(lon), np.cos(lat) * np.sin(lon), np.sin(lat)], -1)
    return np.abs(np.einsum("...i,...i->...", up, d))


def altimeter_variance_m2(terrain, pos_m, boresight, range_m,
                          spec: AltimeterSpec = AltimeterSpec(),
                          include_dem: bool = True) -> np.ndarray:
    """var = sigma_0^2 + (k s)^2 + (sigma_dem / |u . d|)^2, m^2 (u: vertical at the hit).

    ``include_dem=False`` leaves out the DEM term, for a filter that carries the DEM error
    under the footprint as a state (see :func:`altimeter_terrain_bias_partial`)."""
    s = np.asarray(range_m, float)
    var = spec.sigma_m**2 + (spec.sigma_fraction * s) ** 2
    if not include_dem:
        return var
    sigma_dem = terrain.sigma_m if spec.sigma_dem_m is None else spec.sigma_dem_m
    return var + (sigma_dem / _cos_incidence(terrain, pos_m, boresight, s)) ** 2


def altimeter_terrain_bias_partial(terrain, pos_m, boresight, range_m) -> np.ndarray:
    """d(range)/d(b) = -1 / |u . d| for a terrain-bias state b = true ground minus DEM under
    the footprint, m/m: ground b higher shortens the slant range by b / cos(incidence).
    The DEM error is correlated between samples over the same ground, so a filter should
    carry b (random constant or Gauss-Markov over the DEM spacing, sigma = sigma_dem) rather
    than add sigma_dem as white noise."""
    return -1.0 / _cos_incidence(terrain, pos_m, boresight, range_m)


def velocimeter_beams(spec: VelocimeterSpec, body_to_frame: np.ndarray) -> np.ndarray:
    """Beam unit vectors in the frame of ``body_to_frame`` C (..., 3, 3): (..., B, 3)."""
    return np.einsum("...ij,bj->...bi", np.asarray(body_to_frame, float), spec.unit_beams())


def velocimeter_measurement(beams: np.ndarray, vel_mps: np.ndarray) -> np.ndarray:
    """z_i = b_i . v, m/s (..., B): approach speed along each beam (v relative to ground)."""
    return np.einsum("...bi,...i->...b", beams, np.asarray(vel_mps, float))


def velocimeter_jacobians(beams: np.ndarray, vel_mps: np.ndarray):
    """(H_v (..., B, 3) = b_i^T, H_psi (..., B, 3) = -(b_i x v)^T)."""
    v = np.asarray(vel_mps, float)
    return beams.copy(), -np.cross(beams, v[..., None, :])


def velocimeter_variance_m2s2(spec: VelocimeterSpec, vel_mps: np.ndarray) -> np.ndarray:
    """var_i = sigma_v0^2 + (k_v |v|)^2 per beam, (m/s)^2, shape (..., B)."""
    speed = np.linalg.norm(np.asarray(vel_mps, float), axis=-1)
    n_beams = spec.unit_beams().shape[0]
    var = spec.sigma_mps**2 + (spec.sigma_fraction * speed) ** 2
    return np.repeat(np.asarray(var)[..., None], n_beams, axis=-1)
