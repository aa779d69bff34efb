"""[sensors] end to end: the keys and their one-line errors, the bundled lcns-landing-fusion and
lcns-rover-dem, the outputs (precision.nc flags and assumptions, the figure, the Monte Carlo
row), and that a scenario without [sensors] is unchanged."""

import tomllib

import numpy as np
import pytest

from lunanav.core.errors import ScenarioError
from lunanav.scenario.load import load_scenario, resolve_scenario_path, validate_scenario_dict
from lunanav.scenario.run import run_scenario


def _dict(name):
    path = resolve_scenario_path(name)
    return tomllib.loads(path.read_text()), path


def _load(d, path):
    return validate_scenario_dict(d, str(path), path.parent)


def _short_rover(**sensors):
    d, path = _dict("lcns-rover-dem")
    d["scenario"]["duration_s"] = 1800
    d["sensors"].update(sensors)
    return d, path


@pytest.mark.parametrize("change, key", [
    (lambda d: d["sensors"].update(imu="ln-2000"), "sensors.imu"),
    (lambda d: d["sensors"].update(gyro="x"), "sensors.gyro"),
    (lambda d: d["sensors"]["height_aiding"].update(height_above_terrain_m=5.0),
     "sensors.height_aiding.height_above_terrain_m"),
    (lambda d: d["sensors"].update(users=["nobody"]), "sensors.users"),
    (lambda d: d["sensors"].update(dem="missing.tif"), "sensors.dem"),
    (lambda d: d["filter"].update(error_model="bias"), "sensors"),
    (lambda d: d["sensors"].update(sigma_dem_m=-1.0), "sensors.sigma_dem_m"),
    (lambda d: d["sensors"]["height_aiding"].update(linearisation="taylor"),
     "sensors.height_aiding.linearisation"),
    (lambda d: d["sensors"].update(velocimeter={"second_order": "maybe"}),
     "sensors.velocimeter.second_order"),
])
def test_bad_sensor_keys_give_one_line_errors(change, key):
    d, path = _dict("lcns-rover-dem")
    change(d)
    with pytest.raises(ScenarioError) as exc:
        _load(d, path)
    assert "\n" not in str(exc.value) and key in str(exc.value)
    assert str(path) in str(exc.value)


def test_bundled_sensor_scenarios_validate():
    for name in ("lcns-landing-fusion", "lcns-rover-dem"):
        m = load_scenario(name).model
        assert m.sensors is not None


def test_rover_height_aiding_end_to_end(tmp_path):
    d, path = _short_rover()
    res = run_scenario(_load(d, path))
    prec = res.precision.sel(user="rover")
    fixed = prec["fixed"].values
    used = prec["height_aiding_used"].values[fixed]
    # the row once per the representation error's correlation time (the first fix at once)
    assert fixed.any() and used[0] and 3 < used.sum() < fixed.sum()
    assert str(prec["sensors"].values) == "LCNS + DEM height aiding"
    assert "sigma 100 m" in res.precision.attrs["sensors_dem"]
    assert "statistical linearisation" in res.precision.attrs["sensors_height_aiding"]
    # against LCNS alone on the same geometry: the DEM constraint never hurts
    d2, _ = _short_rover()
    d2.pop("sensors")
    base = run_scenario(_load(d2, path)).precision.sel(user="rover")
    assert "sensors" not in base.coords  # no [sensors]: today's outputs
    ok = fixed & np.isfinite(base["pos_v_3sigma_m"].values)
    assert np.all(prec["pos_v_3sigma_m"].values[ok] <= base["pos_v_3sigma_m"].values[ok] + 1e-6)
    # the terrain-bias state: a parked rover cannot beat the DEM's 100 m (3 sigma 300 m) by
    # much beyond LCNS's own vertical information
    assert prec["terrain_bias_3sigma_m"].values[-1] > 0.5 * prec["pos_v_3sigma_m"].values[-1]


def test_the_reference_height_model_is_named_in_the_output():
    """linearisation = "reference" (the default) also says what it leaves out."""
    d, path = _short_rover()
    d["sensors"]["height_aiding"]["linearisation"] = "reference"
    res = run_scenario(_load(d, path))
    attr = res.precision.attrs["sensors_height_aiding"]
    assert "linearised at the reference" in attr and "no DEM representation error" in attr
    used = res.precision.sel(user="rover")["height_aiding_used"].values
    fixed = res.precision.sel(user="rover")["fixed"].values
    assert np.array_equal(used[fixed], np.ones(fixed.sum(), bool))  # every epoch with a fix


def test_rover_monte_carlo_row_and_figure(tmp_path):
    from lunanav.results.sensor_plots import plot_sensor_precision_all

    d, path = _short_rover(sigma_dem_m=3.0)
    d["filter"]["monte_carlo_runs"] = 40
    res = run_scenario(_load(d, path))
    row = next(r for r in res.monte_carlo_rows if r["user"] == "rover")
    assert row["filter"].startswith("fused") and row["status"] == "ok"
    # the nonlinear Monte Carlo (lunanav.estimation.fusion_truth): with the DEM's
    # representation term in the height row (the bilinear 3.8 km grid over the Connecting
    # Ridge is not a plane over the rover's wander) the filter is consistent again; without it
    # (linearisation = "reference") NEES ~ 3000 against 7.7-10.4 (docs/validation.md)
    assert row["verdict"] == "consistent"
    assert row["nees_bound_lo"] < row["nees_mean"] < row["nees_bound_hi"]
    assert row["nees_fraction_inside"] >= 0.9 and row["nis_fraction_inside"] >= 0.9
    assert "nonlinear" in res.monte_carlo.attrs["sensors"]
    paths = plot_sensor_precision_all(res.precision, tmp_path)
    assert [p.name for p in paths] == ["precision_sensors_rover.png"]
    assert paths[0].stat().st_size > 10_000


def test_trade_sensors_axis_builds_the_sensor_tables():
    """The bundled lander-sensors study: the same constellation in every architecture, only
    the scenario's [sensors] table differs (none = the seed's filter)."""
    from lunanav.studies.trade.load import load_study

    study = load_study("lander-sensors")
    archs = {a.name: a for a in study.model.architectures}
    sise = {"orbit_m": 15.0, "orbit_rate_mps": 0.15, "clock_m": 10.0, "clock_drift_mps": 0.1}
    tables = {n: study.scenario_dict(a, ("lander",), sise) for n, a in archs.items()}
    assert "sensors" not in tables["lcns-only"]
    assert tables["lcns-imu"]["sensors"] == {"imu": "ln-200s"}
    assert set(tables["lcns-imu-altimeter"]["sensors"]) == {"imu", "altimeter", "height_aiding"}
    assert len({str(t["constellation"]) for t in tables.values()}) == 1


def _geotiff(path, slope):
    """A 60 km south-polar stereographic tile (the LOLA LDEM_80S layout, Moon sphere) with
    heights 500 m + slope * x, 200 m pixels."""
    import rasterio
    from rasterio.transform import Affine

    crs = "+proj=stere +lat_0=-90 +lon_0=0 +k=1 +x_0=0 +y_0=0 +R=1737400 +units=m +no_defs"
    n, px, half = 300, 200.0, 30e3
    x = -half + px * (np.arange(n) + 0.5)
    z = np.broadcast_to(500.0 + slope * x, (n, n)).astype(np.float32)
    with rasterio.open(path, "w", driver="GTiff", width=n, height=n, count=1, dtype="float32",
                       crs=crs, transform=Affine(px, 0.0, -half, 0.0, -px, half)) as dst:
        dst.write(z, 1)
    return path


def test_user_geotiff_dem_and_its_slope_pull_the_horizontal(tmp_path):
    """[sensors] dem = a user GeoTIFF (read with rasterio, CRS from the file): the rover near
    the pole uses it (its name and sigma in precision.nc); on a 0.2 slope the height
    constraint also constrains the horizontal, on a flat tile it does not."""
    out = {}
    for slope in (0.0, 0.2):
        d, path = _short_rover(dem=str(_geotiff(tmp_path / f"dem{slope}.tif", slope)),
                               sigma_dem_m=3.0)
        d["users"][0].update(lat_deg=-89.9, lon_deg=0.0)
        prec = run_scenario(_load(d, path)).precision
        assert f"dem{slope}" in prec.attrs["sensors_dem"] and "sigma 3 m" in \
            prec.attrs["sensors_dem"]
        out[slope] = prec.sel(user="rover")["pos_h_3sigma_m"].values[-1]
    assert out[0.2] < out[0.0] - 1.0  # measured: 85.2 m against 88.7 m (3-sigma)


def test_preset_names_of_the_light_checks_are_the_presets():
    from lunanav.estimation.imu import IMU_PRESETS
    from lunanav.scenario.sensors_checks import IMU_PRESET_NAMES

    assert IMU_PRESET_NAMES == tuple(IMU_PRESETS)


def test_sise_override_reaches_the_fused_filter():
    """A SISE sweep (FilterRun.analyse with another SiseModel) changes the fused users too."""
    from lunanav.scenario.build import sise_model
    from lunanav.scenario.run import prepare_filter_run

    d, path = _short_rover()
    loaded = _load(d, path)
    run = prepare_filter_run(loaded)
    small = run.analyse(loaded, sise_model(loaded, orbit_m=1.0))["pos_h_3sigma_m"][-1, 0]
    large = run.analyse(loaded, sise_model(loaded, orbit_m=100.0))["pos_h_3sigma_m"][-1, 0]
    assert large > 2 * small
