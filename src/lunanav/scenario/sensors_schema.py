"""The [sensors] section of a scenario file (issue 13 section 2): the lander's or rover's
sensors beside LCNS (lunanav.estimation.fusion; docs/terrain_and_sensors.md)."""

from __future__ import annotations

from typing import Literal

from pydantic import Field

from lunanav.scenario.schema_base import _Model


class ImuTableSpec(_Model):
    """A user IMU, datasheet units (1 sigma per axis); tau None: a random constant."""

    name: str = Field("custom", min_length=1)
    accel_bias_ug: float = Field(ge=0, le=1e6)
    accel_scale_factor_ppm: float = Field(0.0, ge=0, le=1e5)
    vrw_ug_per_sqrt_hz: float = Field(ge=0, le=1e6)
    gyro_bias_deg_per_h: float = Field(ge=0, le=1e5)
    arw_deg_per_sqrt_h: float = Field(ge=0, le=100)
    accel_bias_tau_s: float | None = Field(None, gt=0, le=1e9)
    gyro_bias_tau_s: float | None = Field(None, gt=0, le=1e9)


class AltimeterSensorSpec(_Model):
    """Radar altimeter along its boresight to the DEM (defaults: lunanav.estimation.altimeter):
    "nadir" the local vertical (pointing known), "body" fixed in the lander's body, along -z
    (the thrust axis) tilted by off_axis_deg towards body +x, turned by the attitude."""

    sigma_m: float = Field(0.5, ge=0, le=1e4)
    sigma_fraction: float = Field(0.005, ge=0, le=0.5)
    max_range_m: float = Field(30e3, gt=0, le=1e6)
    boresight: Literal["nadir", "body"] = "nadir"
    off_axis_deg: float = Field(0.0, ge=0, lt=80, description="body boresight's angle from "
                                "-z (the thrust axis) towards +x")


class HeightAidingSensorSpec(_Model):
    """DEM height constraint: the antenna this high above the DEM (a rover; a lander on the
    ground), sigma of the mast / suspension; the DEM error is [sensors] sigma_dem_m."""

    height_above_terrain_m: float = Field(0.0, ge=0, le=1e3)
    sigma_mast_m: float = Field(0.1, ge=0, le=1e3)
    tolerance_m: float = Field(0.5, gt=0, le=1e3, description="a moving user is on the ground "
                               "where its height above the DEM is within this of the mast")
    linearisation: Literal["statistical", "reference"] = Field(
        "reference", description="statistical: the DEM's representation error in the "
        "variance, the row once per its correlation time (lunanav.estimation.height_aiding); "
        "reference (the default): the gradient at the reference, mast sigma only, every epoch")


class VelocimeterSensorSpec(_Model):
    """Doppler velocimeter: beams canted from the body -z axis at equal azimuths."""

    beams: int = Field(3, ge=1, le=6)
    cant_deg: float = Field(20.0, ge=0, lt=90)
    sigma_mps: float = Field(0.02, ge=0, le=100)
    sigma_fraction: float = Field(0.002, ge=0, le=0.5)
    max_range_m: float = Field(5000.0, gt=0, le=1e5, description="used below this height "
                               "above the DEM")
    second_order: bool = Field(False, description="the beams' second-order term (velocity "
                               "error x attitude error) in their variance: consistent from "
                               "the first fix (lunanav.estimation.fusion)")


def sensors_dem(m) -> tuple[str, float | None]:
    """(DEM, its 1-sigma or None) that [sensors] uses: its own `dem` / `sigma_dem_m`, else the
    [terrain] section's (one DEM for the horizon masks and the altimeter), else the bundled."""
    s, t = m.sensors, m.terrain
    if s.dem is not None or t is None:
        return s.dem or "bundled", s.sigma_dem_m
    return t.dem, s.sigma_dem_m if s.sigma_dem_m is not None else t.sigma_m


class SensorsSection(_Model):
    imu: str | ImuTableSpec | None = Field(None, description="preset name or a table")
    imu_scale_factor: bool = True
    initial_attitude_deg: float = Field(0.05, gt=0, le=180, description="1 sigma per axis")
    altimeter: AltimeterSensorSpec | None = None
    height_aiding: HeightAidingSensorSpec | None = None
    velocimeter: VelocimeterSensorSpec | None = None
    dem: str | None = Field(None, min_length=1, description='"bundled" or a GeoTIFF path '
                            '(default: the [terrain] DEM if there is one, else "bundled")')
    sigma_dem_m: float | None = Field(None, gt=0, le=1e4, description="DEM 1 sigma (default: "
                                      "the DEM's own, 100 m for the bundled grid)")
    terrain_correlation_m: float | None = Field(None, gt=0, le=1e7, description="DEM error "
                                                "correlation distance (default: one pixel)")
    users: list[str] | None = Field(None, description="users that carry them (default: all)")
