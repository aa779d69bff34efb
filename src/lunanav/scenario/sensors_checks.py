"""The one-line checks of [sensors] (issue 13 section 2) and which users carry them.

Kept free of the numeric stack (no scipy, numba, rasterio) so that `lunanav validate` starts
fast; the run is `lunanav.scenario.sensors`.
"""

from __future__ import annotations

from pathlib import Path

from lunanav.core.errors import ScenarioError
from lunanav.scenario.schema import DYNAMIC_PHASES, LoadedScenario
from lunanav.scenario.sensors_schema import sensors_dem

#: the keys of lunanav.estimation.imu.IMU_PRESETS (equal: tests/test_sensors_scenario.py)
IMU_PRESET_NAMES = ("ln-200s", "tactical-mems", "navigation-grade")


def sensor_user_indices(loaded: LoadedScenario) -> list[int]:
    """Users that carry [sensors]: its ``users`` list, else every kinematic user."""
    m = loaded.model
    dyn = m.filter is not None and m.filter.model == "dynamic"
    names = m.sensors.users
    return [j for j, u in enumerate(m.users) if (names is None or u.name in names)
            and not (dyn and u.phase in DYNAMIC_PHASES)]


def check_sensors(loaded: LoadedScenario) -> None:
    """One-line ScenarioErrors for [sensors] (called from `lunanav.scenario.checks`)."""
    file, m = loaded.source, loaded.model
    s = m.sensors
    if s is None:
        return
    f = m.filter
    if f is None:
        raise ScenarioError(file, "sensors", "the sensors feed the covariance analysis",
                            "add a [filter] and a [sise] section")
    if f.error_model != "white" or f.init != "initial_sigma":
        raise ScenarioError(file, "sensors", "the fused filter takes white SISE and P0 from "
                            "initial_sigma", 'filter.error_model = "white", '
                            'filter.init = "initial_sigma"')
    if isinstance(s.imu, str) and s.imu not in IMU_PRESET_NAMES:
        raise ScenarioError(file, "sensors.imu", f"unknown IMU {s.imu!r}",
                            ", ".join(IMU_PRESET_NAMES) + " or a table")
    names = [u.name for u in m.users]
    for name in s.users or []:
        if name not in names:
            raise ScenarioError(file, "sensors.users", f"no user named {name!r}",
                                ", ".join(names))
    if not sensor_user_indices(loaded):
        raise ScenarioError(file, "sensors.users", "no kinematic user carries the sensors",
                            "users of the kinematic filter")
    dem, _ = sensors_dem(loaded.model)
    if dem != "bundled" and not Path(loaded.resolve(dem)).is_file():
        raise ScenarioError(file, "sensors.dem" if s.dem else "terrain.dem", f"no file {dem!r}",
                            '"bundled" or the path of a GeoTIFF DEM')
    ha = s.height_aiding
    for j in sensor_user_indices(loaded) if ha is not None else []:
        u = m.users[j]
        if u.kind == "surface" and abs(u.height_m - ha.height_above_terrain_m) > ha.tolerance_m:
            raise ScenarioError(file, "sensors.height_aiding.height_above_terrain_m",
                                f"surface user {u.name!r} stands {u.height_m:g} m above the DEM",
                                f"its height_m ({u.height_m:g}) within tolerance_m")
    if s.altimeter is not None and s.altimeter.boresight == "nadir" \
            and s.altimeter.off_axis_deg != 0.0:
        raise ScenarioError(file, "sensors.altimeter.off_axis_deg", "needs a body boresight",
                            'boresight = "body", or off_axis_deg = 0 for "nadir"')
    if all(x is None for x in (s.imu, s.altimeter, s.height_aiding, s.velocimeter)):
        raise ScenarioError(file, "sensors", "names no sensor",
                            "imu, altimeter, height_aiding, velocimeter")
