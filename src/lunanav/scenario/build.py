"""Scenario sections -> domain objects: the one place where specs become the objects of the
numeric stages and km/deg become m/rad (the constellation: `lunanav.scenario.constellation`).

Payload and receiver (link budget), propagators and force models, user tracks and their
elevation masks, the kinematic filter's configuration, the LCNS SISE and the tracking loops.
`lunanav.scenario.run` and `lunanav.scenario.dynamic` both build from here.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from lunanav.core.constants import DEG, GM_MOON_M3S2
from lunanav.core.epochs import Epoch
from lunanav.core.frames import rotation_to_icrf
from lunanav.estimation.altimeter import AltimeterSpec, VelocimeterSpec, body_boresight
from lunanav.estimation.fusion import FusionSpec
from lunanav.estimation.height_aiding import HeightAidingSpec
from lunanav.estimation.imu import (
    DEG_PER_H,
    DEG_PER_SQRT_H,
    MICRO_G,
    MICRO_G_PER_SQRT_HZ,
    ImuSpec,
    imu_preset,
)
from lunanav.estimation.precision import FilterConfig, InitialSigma, ProcessNoise
from lunanav.geometry.terrain import bundled_terrain
from lunanav.geometry.terrain_load import load_dem
from lunanav.geometry.terrain_raster import read_raster_terrain
from lunanav.orbits.forces import ForceModel, SrpModel
from lunanav.orbits.numerical import NumericalPropagator
from lunanav.orbits.propagation import KeplerPropagator
from lunanav.orbits.users import OrbitUser, SurfaceUser, trajectory_user_from_file
from lunanav.scenario.schema import (
    LoadedScenario,
    OrbitUserSpec,
    SurfaceUserSpec,
    TrajectoryUserSpec,
    trajectory_frame,
)
from lunanav.scenario.sensors_schema import sensors_dem
from lunanav.scenario.standards import (
    carrier_and_chip_rate_hz,
    channel_loops,
    clock_process_noise,
    sise_from_preset,
)
from lunanav.signal.antenna import DEFAULT_RECEIVE_PATTERN, GainPattern, TransmitBeam
from lunanav.signal.linkbudget import Payload, Receiver
from lunanav.signal.noise import CombinedLoops, TrackingLoops
from lunanav.signal.sise import SiseModel


def build_payload(loaded: LoadedScenario) -> Payload:
    p = loaded.model.payload
    carrier_hz, chip_rate_hz = carrier_and_chip_rate_hz(loaded)  # [payload] signal preset
    return Payload(
        eirp_dbw=p.eirp_dbw,
        beam=TransmitBeam(p.beam_half_angle_deg * DEG, gain_dbi=p.tx_gain_dbi),
        frequency_hz=carrier_hz,
        chip_rate_hz=chip_rate_hz,
    )


def build_receiver(loaded: LoadedScenario) -> Receiver:
    r = loaded.model.receiver
    pattern = (
        GainPattern(r.antenna_pattern.off_boresight_deg, r.antenna_pattern.gain_dbi)
        if r.antenna_pattern is not None
        else DEFAULT_RECEIVE_PATTERN
    )
    return Receiver(
        noise_figure_db=r.noise_figure_db,
        antenna_noise_temperature_k=r.antenna_noise_temperature_k,
        tracking_threshold_dbhz=r.tracking_threshold_dbhz,
        acquisition_threshold_dbhz=r.acquisition_threshold_dbhz,
        pattern=pattern,
        other_losses_db=r.other_losses_db,
    )


def build_propagator(kind: str, force_model, epoch0: Epoch, frame: str):
    """The propagator a scenario asks for, behind the one `Propagator` interface."""
    if kind == "kepler":
        return KeplerPropagator(GM_MOON_M3S2)
    fm = force_model
    return NumericalPropagator(build_force_model(fm), epoch0, rtol=fm.rtol, atol=fm.atol_m,
                               frame=frame)


def build_force_model(fm):
    """`ForceModel` of a [*.force_model] / [filter.dynamics] table (ForceModelSpec)."""
    return ForceModel(
        degree=fm.degree, order=fm.order, third_bodies=tuple(fm.third_bodies),
        srp=(SrpModel(cr=fm.srp_cr, area_to_mass_m2pkg=fm.srp_area_to_mass_m2pkg)
             if fm.srp else None),
    )


def build_user_tracks(loaded: LoadedScenario, epochs: Epoch, epoch0: Epoch):
    """User tracks and per-user elevation masks (surface default from [receiver]).

    Orbit and trajectory users have no terrain horizon: unless they set their own mask, only
    the Moon and the antenna pattern limit what they see (mask -90 deg).
    """
    tracks, masks = [], []
    me_rotation = None  # MOON_ME -> MOON_ICRF on `epochs`: one for every surface site
    for u in loaded.model.users:
        mask_deg, ref_epoch = -90.0, epoch0
        if isinstance(u, SurfaceUserSpec):
            model = SurfaceUser(u.name, u.lat_deg * DEG, u.lon_deg * DEG,
                                surface_height_m(loaded, u))
            mask_deg = loaded.model.receiver.elevation_mask_deg
        elif isinstance(u, OrbitUserSpec):
            ref_epoch = Epoch.from_string(u.epoch) if u.epoch else epoch0  # elements' epoch
            model = OrbitUser(
                u.name, u.sma_km * 1e3, u.ecc, u.inc_deg * DEG, u.raan_deg * DEG,
                u.argp_deg * DEG, u.ta_deg * DEG, frame=u.frame,
                propagator=build_propagator(u.propagator, u.force_model, ref_epoch, u.frame),
            )
        elif isinstance(u, TrajectoryUserSpec):
            model = trajectory_user_from_file(u.name, loaded.resolve(u.file), trajectory_frame(u))
        else:  # pragma: no cover - the schema admits no other kind
            raise TypeError(type(u))
        if u.elevation_mask_deg is not None:
            mask_deg = u.elevation_mask_deg
        if isinstance(model, SurfaceUser):
            me_rotation = me_rotation or rotation_to_icrf("MOON_ME", epochs)
            tracks.append(model.track(epochs, ref_epoch, me_rotation))
        else:
            tracks.append(model.track(epochs, ref_epoch))
        masks.append(mask_deg * DEG)
    return tracks, np.array(masks)


def build_terrain(loaded: LoadedScenario):
    """The DEM of an enabled [terrain] section (None when off): the bundled grid, or a user
    GeoTIFF (CRS from the file) with the bundled grid where the raster has no data."""
    t = loaded.model.terrain
    if t is None or not t.enabled:
        return None
    if t.dem == "bundled":
        return bundled_terrain() if t.sigma_m is None else load_dem(None, t.sigma_m)
    return load_dem(str(loaded.resolve(t.dem)), t.sigma_m)


def surface_height_m(loaded: LoadedScenario, u: SurfaceUserSpec) -> float:
    """Height above the 1737.4 km sphere of a surface user: height_m, or the DEM height plus
    height_above_terrain_m when the user stands on the [terrain] DEM."""
    if u.height_above_terrain_m is None:
        return u.height_m
    dem = build_terrain(loaded)
    return float(dem.height_m(u.lat_deg * DEG, u.lon_deg * DEG)) + u.height_above_terrain_m


def filter_config(loaded: LoadedScenario) -> FilterConfig:
    f = loaded.model.filter
    return FilterConfig(
        step_s=f.step_s,
        # [receiver] clock (named): its h0 / h-2 replace the clock densities
        process_noise=ProcessNoise(**{**f.process_noise.model_dump(),
                                      **clock_process_noise(loaded)}),
        initial_sigma=InitialSigma(**f.initial_sigma.model_dump()),
        error_model=f.error_model, init=f.init, aod_s=f.aod_s, tau_s=f.tau_s,
        process_noise_model=f.process_noise_model,
    )


def sise_model(loaded: LoadedScenario, **override) -> SiseModel:
    """The LCNS SISE of [sise] (defaults when the section is left out: lcns = false)."""
    sise = loaded.model.sise
    keys = ("orbit_m", "orbit_rate_mps", "clock_m", "clock_drift_mps")
    base = sise_from_preset(loaded, SiseModel(**(  # [sise] preset: the specification's sigma
        {k: getattr(sise, k) for k in keys} if sise is not None else {})))
    return SiseModel(**{**{k: getattr(base, k) for k in keys}, **override})


def tracking_loops(loaded: LoadedScenario) -> TrackingLoops | CombinedLoops:
    """The loops of the tracked channel ([payload] signal, [receiver] channel)."""
    r, p = loaded.model.receiver, loaded.model.payload
    return channel_loops(loaded, TrackingLoops(
        bl_hz=r.loop_bandwidth_hz, ti_s=r.coherent_integration_s,
        d_chips=r.early_late_spacing_chips, chip_rate_hz=p.chip_rate_hz,
        carrier_hz=p.frequency_hz, wavelength_m=r.wavelength_m,
        f_switch_dbhz=r.fll_factor_switch_dbhz,
    ))


# ---- [sensors] (issue 13 section 2) ---------------------------------------------------------
def sensor_terrain(loaded: LoadedScenario):
    """The DEM of [sensors]: the bundled grid, or a user GeoTIFF (the bundled grid outside it),
    with [sensors] sigma_dem_m as its error when given."""
    dem, sigma_m = sensors_dem(loaded.model)  # its own DEM, else [terrain]'s, else bundled
    if dem == "bundled":
        terrain = bundled_terrain()
        return terrain if sigma_m is None else replace(terrain, sigma_m=sigma_m)
    kw = {} if sigma_m is None else {"sigma_m": sigma_m}
    return read_raster_terrain(loaded.resolve(dem), fallback=bundled_terrain(), **kw)


def build_imu(spec) -> ImuSpec | None:
    """[sensors] imu: a preset name or a table in datasheet units -> ImuSpec (SI)."""
    if spec is None or isinstance(spec, str):
        return None if spec is None else imu_preset(spec)
    inf = float("inf")
    return ImuSpec(spec.name, spec.accel_bias_ug * MICRO_G, spec.accel_scale_factor_ppm,
                   spec.vrw_ug_per_sqrt_hz * MICRO_G_PER_SQRT_HZ,
                   spec.gyro_bias_deg_per_h * DEG_PER_H, spec.arw_deg_per_sqrt_h * DEG_PER_SQRT_H,
                   spec.accel_bias_tau_s or inf, spec.gyro_bias_tau_s or inf,
                   source="scenario [sensors] imu table")


def fusion_spec(loaded: LoadedScenario, terrain) -> FusionSpec:
    """[sensors] -> FusionSpec (SI), the DEM error from ``terrain``."""
    s = loaded.model.sensors
    alt = None if s.altimeter is None else AltimeterSpec(
        s.altimeter.sigma_m, s.altimeter.sigma_fraction, s.altimeter.max_range_m,
        boresight_body=None if s.altimeter.boresight == "nadir"
        else body_boresight(s.altimeter.off_axis_deg * DEG))
    ha = s.height_aiding
    aiding = None if ha is None else HeightAidingSpec(ha.height_above_terrain_m, None,
                                                      ha.sigma_mast_m, ha.linearisation)
    vel, vel_range, second = None, 5000.0, False
    if s.velocimeter is not None:
        vm = s.velocimeter
        az = 2 * np.pi * np.arange(vm.beams) / vm.beams
        c = vm.cant_deg * DEG
        beams = tuple((np.sin(c) * np.cos(a), np.sin(c) * np.sin(a), -np.cos(c)) for a in az)
        vel, vel_range = VelocimeterSpec(beams, vm.sigma_mps, vm.sigma_fraction), vm.max_range_m
        second = vm.second_order
    return FusionSpec(build_imu(s.imu), s.imu_scale_factor, s.initial_attitude_deg * DEG, alt,
                      aiding, float(terrain.sigma_m), s.terrain_correlation_m,
                      ha.tolerance_m if ha is not None else 0.5, vel, vel_range,
                      velocimeter_second_order=second)
