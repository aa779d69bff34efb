"""The checks of a scenario that need more than the schema: time strings against the ephemeris
and Moon orientation span, presets, excluded satellites, the filter and its sources, files.

The modules that only some scenarios need (Earth orientation and the station table: erfa;
trajectory files: the OEM and CSV readers) are imported by the check that uses them, so
`lunanav validate` of a scenario without them does not pay for them.

`physical_checks` runs them in a fixed order (the first problem is the one reported), each a
`ScenarioError` naming the file and the key.
"""

from __future__ import annotations

import datetime as dt
import difflib
import math

from lunanav.core.ephemeris import default_ephemeris
from lunanav.core.epochs import Epoch, whole_steps
from lunanav.core.errors import ScenarioError
from lunanav.core.frames import moon_orientation_span
from lunanav.orbits.constellation import PRESETS
from lunanav.scenario.constellation import build_constellation
from lunanav.scenario.schema import (
    DYNAMIC_PHASES,
    LoadedScenario,
    OrbitUserSpec,
    Scenario,
    TrajectoryUserSpec,
    trajectory_frame,
    user_sources,
)
from lunanav.scenario.sensors_checks import check_sensors
from lunanav.scenario.standards_checks import check_standards_keys
from lunanav.scenario.terrain_checks import check_terrain

CLOCK_SOURCES = ("lcns", "weak_gnss", "uplink")  # one-way: a random-walk clock in the state


def _data_span(eph):
    """Intersection of the ephemeris span and the Moon orientation (PCK) span."""
    (e0, e1), (p0, p1) = eph.span, moon_orientation_span()
    return (e0 if e0.tdb_s[0] >= p0.tdb_s[0] else p0), (e1 if e1.tdb_s[0] <= p1.tdb_s[0] else p1)


def physical_checks(loaded: LoadedScenario) -> None:
    """Checks that need more than the schema: time strings, ephemeris span, files, presets."""
    file, m = loaded.source, loaded.model
    start, end, (lo, hi) = _check_time_grid(file, m)
    _check_constellation(loaded, lo, hi)
    _check_filter_grid(file, m, start, end)
    _check_dynamic_keys(file, m)
    check_standards_keys(file, m)  # issue 14: signal channel, named clock
    if m.filter is not None:
        _check_filter(file, m, end, hi)
    if m.sources is not None:
        _check_sources(file, m)
        _check_iers(file, m, start, end)
    _check_trajectory_files(loaded, start)
    check_sensors(loaded)  # [sensors] (issue 13 section 2)
    check_terrain(loaded)


def _check_time_grid(file: str, m: Scenario):
    """scenario.start parses, and the grid lies within the ephemeris and Moon orientation data;
    (start, end, data span)."""
    try:
        start = Epoch.from_string(m.scenario.start)
    except ValueError as exc:
        raise ScenarioError(file, "scenario.start", str(exc),
                            'ISO time with a scale, e.g. "2026-06-11T15:00:00 UTC"') from None
    eph = default_ephemeris()
    end = start.offset(m.scenario.duration_s)
    lo, hi = _data_span(eph)
    if not (lo.tdb_s[0] <= start.tdb_s[0] and end.tdb_s[0] <= hi.tdb_s[0]):
        raise ScenarioError(
            file, "scenario.start",
            "the time grid lies outside the span of the ephemeris and Moon orientation data",
            f"{lo.utc_iso(0)[0]} .. {hi.utc_iso(0)[0]}",
        )
    return start, end, (lo, hi)


def _check_constellation(loaded: LoadedScenario, lo, hi) -> None:
    """Elements' epochs within the data span, a known preset, excluded names that exist."""
    file, m = loaded.source, loaded.model
    c = m.constellation
    epoch_keys = [("constellation.epoch", c.epoch)] + [
        (f"users[{i}].epoch", u.epoch) for i, u in enumerate(m.users)
        if isinstance(u, OrbitUserSpec)
    ]
    for key, text in epoch_keys:
        if text is None:
            continue
        try:
            at = Epoch.from_string(text)
        except ValueError as exc:
            raise ScenarioError(file, key, str(exc)) from None
        if not (lo.tdb_s[0] <= at.tdb_s[0] <= hi.tdb_s[0]):
            raise ScenarioError(file, key, "lies outside the ephemeris and Moon orientation data",
                                f"{lo.utc_iso(0)[0]} .. {hi.utc_iso(0)[0]}")
    if c.preset is not None and c.preset not in PRESETS:
        hint = difflib.get_close_matches(c.preset, list(PRESETS), n=1)
        raise ScenarioError(
            file, "constellation.preset",
            f"unknown preset '{c.preset}'" + (f"; did you mean '{hint[0]}'?" if hint else ""),
            ", ".join(PRESETS),
        )
    if c.exclude:
        names = build_constellation(loaded, apply_exclude=False).names  # the built set's names
        for j, name in enumerate(c.exclude):
            if name not in names:
                raise ScenarioError(file, f"constellation.exclude[{j}]",
                                    f"no satellite named '{name}'", ", ".join(names))
        if len(set(c.exclude)) >= len(names):
            raise ScenarioError(file, "constellation.exclude", "excludes every satellite")


def _check_filter_grid(file: str, m: Scenario, start, end) -> None:
    """filter.step_s divides scenario.step_s; filter.report_at lies on the time grid."""
    if m.filter is not None:
        n = whole_steps(m.scenario.step_s, m.filter.step_s)
        if n is None or n < 1:  # 1e300 s: the ratio rounds to 0
            raise ScenarioError(
                file, "filter.step_s",
                f"{m.filter.step_s:g} s does not divide scenario.step_s ({m.scenario.step_s:g} s)",
                "a step that divides scenario.step_s, e.g. 1 s",
            )
    if m.filter is not None and m.filter.report_at is not None:
        try:
            at = Epoch.from_string(m.filter.report_at)
        except ValueError as exc:
            raise ScenarioError(file, "filter.report_at", str(exc)) from None
        t = at.elapsed_s(start)[0]
        if not (0.0 <= t <= m.scenario.duration_s):
            raise ScenarioError(file, "filter.report_at", "lies outside the scenario time grid",
                                f"{start.utc_iso()[0]} .. {end.utc_iso()[0]}")


def _check_dynamic_keys(file: str, m: Scenario) -> None:
    """[sources], users' own sources and the dynamic [filter] keys need model = "dynamic"."""
    dynamic = m.filter is not None and m.filter.model == "dynamic"
    if m.sources is not None and not dynamic:
        raise ScenarioError(file, "sources", "the measurement sources need the dynamic filter",
                            '[filter] model = "dynamic" (with [sise]), or no [sources] table')
    for i, u in enumerate(m.users):
        own = getattr(u, "sources", None)
        if own is None:
            continue
        if not dynamic:
            raise ScenarioError(file, f"users[{i}].sources", "applies to the dynamic filter only",
                                '[filter] model = "dynamic"')
        if u.phase not in DYNAMIC_PHASES:
            raise ScenarioError(file, f"users[{i}].sources",
                                f"user '{u.name}' has phase '{u.phase}': it keeps the kinematic "
                                "LCNS filter", "sources only on users with phase orbit or nrho")
        if m.sources is None:  # no [sources] table: LCNS only
            for j, name in enumerate(own):
                if name != "lcns":
                    raise ScenarioError(file, f"users[{i}].sources[{j}]",
                                        f"source '{name}' is not enabled (no [sources] table)",
                                        "lcns, or add a [sources] table")
    if m.filter is not None and not dynamic:
        for key in ("sigma_a_mps2", "dynamics", "predict_s", "sigma_a_predict_mps2",
                    "consider_gain", "batch_init_s", "receiver_clock", "inter_system_bias_m",
                    "shared_clock_noise"):
            if key in m.filter.model_fields_set:
                raise ScenarioError(file, f"filter.{key}", 'applies to the dynamic filter only',
                                    'filter.model = "dynamic"')


def _check_filter(file: str, m: Scenario, end, hi) -> None:
    """[filter]: settle_s, batch start, the shared clock, the prediction, the error model."""
    f = m.filter
    if f.settle_s >= m.scenario.duration_s:
        raise ScenarioError(file, "filter.settle_s",
                            f"{f.settle_s:g} s leaves no epoch for the summary statistics",
                            f"0 <= settle_s < scenario.duration_s ({m.scenario.duration_s:g} s)")
    if f.batch_init_s > 0:
        _check_batch_init(file, m)
    if f.receiver_clock == "shared":
        _check_shared_clock(file, m)
    for key in ("inter_system_bias_m", "shared_clock_noise"):
        if key in f.model_fields_set and f.receiver_clock != "shared":
            raise ScenarioError(file, f"filter.{key}",
                                "has no effect with one clock per source",
                                'filter.receiver_clock = "shared"')
    if f.sigma_a_predict_mps2 is not None and f.predict_s == 0:
        raise ScenarioError(file, "filter.sigma_a_predict_mps2",
                            "has no effect without a prediction", "set filter.predict_s > 0")
    if f.predict_s > 0 and end.offset(f.predict_s).tdb_s[0] > hi.tdb_s[0]:
        raise ScenarioError(file, "filter.predict_s",
                            "the prediction ends outside the span of the ephemeris and Moon "
                            "orientation data", f"an end before {hi.utc_iso(0)[0]}")
    if f.model == "dynamic" and f.error_model != "white":
        raise ScenarioError(file, "filter.error_model",
                            f"'{f.error_model}' is not available in the dynamic filter",
                            'white (or filter.model = "kinematic")')


# Trajectory files that passed `_check_trajectory_files` in this process, by (user, resolved
# path, mtime_ns, size, frame, start TDB s, duration s): a trade study checks every
# architecture's scenario with the same files, and each parse of a 1 Hz CSV is ~50 ms.
_TRAJECTORY_CHECKED: set[tuple] = set()
_TRAJECTORY_CHECKED_MAX = 256


def _check_trajectory_files(loaded: LoadedScenario, start) -> None:
    """Trajectory users' files exist, parse, and cover the scenario's time span."""
    file, m = loaded.source, loaded.model
    for i, u in enumerate(m.users):
        if isinstance(u, TrajectoryUserSpec):
            p = loaded.resolve(u.file)
            if not p.is_file():
                raise ScenarioError(file, f"users[{i}].file", f"trajectory file not found: {p}")
            st = p.stat()
            key = (u.name, str(p.resolve()), st.st_mtime_ns, st.st_size, trajectory_frame(u),
                   float(start.tdb_s[0]), float(m.scenario.duration_s))
            if key in _TRAJECTORY_CHECKED:  # the same file, unchanged, for the same span
                continue
            # Parse it now (DataFileError names file and line) and check that it covers the
            # scenario's time span, so `validate` catches what `run` would.
            ends = Epoch.grid(start, m.scenario.duration_s, m.scenario.duration_s)
            from lunanav.orbits.users import trajectory_user_from_file  # trajectory users only

            trajectory_user_from_file(u.name, p, trajectory_frame(u)).track(ends, start)
            if len(_TRAJECTORY_CHECKED) >= _TRAJECTORY_CHECKED_MAX:
                _TRAJECTORY_CHECKED.clear()
            _TRAJECTORY_CHECKED.add(key)


def _check_batch_init(file: str, m: Scenario) -> None:
    """[filter] batch_init_s: a batch has no process noise, so it cannot fit a random-walk
    clock (one-way sources); it must leave epochs for the EKF."""
    f = m.filter
    if f.monte_carlo_runs == 0:
        raise ScenarioError(file, "filter.batch_init_s",
                            "has no effect without a Monte Carlo (it starts each run's filter)",
                            "set filter.monte_carlo_runs > 0, or leave batch_init_s out")
    last_s = math.floor(m.scenario.duration_s / f.step_s + 1e-9) * f.step_s  # last filter epoch
    if f.batch_init_s > last_s - f.step_s:
        raise ScenarioError(file, "filter.batch_init_s",
                            f"{f.batch_init_s:g} s leaves no epoch for the filter",
                            f"0 <= batch_init_s <= {last_s - f.step_s:g} s (one filter step "
                            "before the last epoch)")
    src = m.sources
    if src is not None and src.crosslink is not None:
        raise ScenarioError(file, "filter.batch_init_s",
                            f"the crosslinked users {' and '.join(src.crosslink.users)} are one "
                            "joint filter, which has no batch start", "batch_init_s = 0")
    for i, u in enumerate(m.users):
        if u.phase not in DYNAMIC_PHASES:
            continue
        clocks = _one_way_sources(m, u)
        if clocks:
            raise ScenarioError(file, "filter.batch_init_s",
                                f"user '{u.name}' uses {', '.join(clocks)}: a one-way source's "
                                "random-walk clock cannot be fitted by a batch without process "
                                "noise", "batch_init_s = 0, or users with two-way sources only "
                                f"(ground), e.g. users[{i}].sources = [\"ground\"]")


def _one_way_sources(m: Scenario, u) -> list[str]:
    """The one-way (own receiver clock) sources enabled for user u."""
    return [n for n in user_sources(m, u) if n in CLOCK_SOURCES]


def _check_shared_clock(file: str, m: Scenario) -> None:
    """receiver_clock = "shared" needs a user in orbit with two or more one-way sources."""
    if not any(u.phase in DYNAMIC_PHASES and len(_one_way_sources(m, u)) >= 2 for u in m.users):
        raise ScenarioError(file, "filter.receiver_clock",
                            "'shared' has no effect: no user in orbit has two or more one-way "
                            "sources", "per_source, or let a user in orbit use two of lcns, "
                            "weak_gnss, uplink (enabled in [sources] and not narrowed away by "
                            "its users[i].sources)")


def _check_iers(file: str, m: Scenario, start, end) -> None:
    """Earth stations (ground, uplink) need UT1-UTC and polar motion at every epoch of the
    grid: the bundled IERS table (lunanav.core.earth_orientation) is not extrapolated, so
    `validate` refuses a grid beyond it instead of the run failing after the geometry."""
    src = m.sources
    keys = [k for k in ("ground", "uplink") if getattr(src, k) is not None]
    if not keys:
        return
    from lunanav.core.earth_orientation import iers_span_utc_mjd  # erfa: Earth stations only

    lo, hi = iers_span_utc_mjd()
    # MJD on TAI (within 37 s of UTC), as earth.earth_orientation_parameters checks it
    mjd = [float(e.tai_s[0]) / 86400.0 + 51544.5 for e in (start, end)]
    if lo <= mjd[0] and mjd[1] <= hi:
        return
    day = [(dt.datetime(1858, 11, 17) + dt.timedelta(days=v)).date().isoformat() for v in (lo, hi)]
    raise ScenarioError(file, f"sources.{keys[0]}",
                        "the time grid reaches beyond the bundled Earth-orientation (IERS) "
                        "table that the Earth stations need",
                        f"a grid within {day[0]} .. {day[1]} UTC (MJD {lo:.0f} .. {hi:.0f}); "
                        "update astropy-iers-data for later dates")


def _check_sources(file: str, m: Scenario) -> None:
    """[sources]: station names, crosslink users in orbit, sample intervals on the filter grid."""
    src, f = m.sources, m.filter
    for name, spec in (("ground", src.ground), ("weak_gnss", src.weak_gnss),
                       ("uplink", src.uplink), ("crosslink", src.crosslink)):
        if spec is None:
            continue
        if whole_steps(spec.step_s, f.step_s) is None:
            raise ScenarioError(file, f"sources.{name}.step_s",
                                f"{spec.step_s:g} s is not a multiple of filter.step_s "
                                f"({f.step_s:g} s)", "a multiple of filter.step_s")
    if src.ground is not None and src.ground.doppler_count_s > src.ground.step_s:
        raise ScenarioError(file, "sources.ground.doppler_count_s",
                            f"a {src.ground.doppler_count_s:g} s count overlaps the next sample "
                            f"({src.ground.step_s:g} s apart): the Doppler would not be "
                            "independent",
                            "doppler_count_s <= sources.ground.step_s")
    from lunanav.geometry.groundstations import STATIONS  # erfa: Earth stations only

    for name, spec in (("ground", src.ground), ("uplink", src.uplink)):
        names = spec.stations if spec is not None else []
        for j, st in enumerate(names):
            if st in names[:j]:
                raise ScenarioError(file, f"sources.{name}.stations[{j}]",
                                    f"names station '{st}' twice", "each station once")
            if st not in STATIONS:
                hint = difflib.get_close_matches(st.upper(), list(STATIONS), n=1)
                raise ScenarioError(file, f"sources.{name}.stations[{j}]",
                                    f"unknown station '{st}'"
                                    + (f"; did you mean '{hint[0]}'?" if hint else ""),
                                    ", ".join(STATIONS))
    if src.crosslink is not None:
        phases = {u.name: u.phase for u in m.users}
        a, b = src.crosslink.users
        if a == b:
            raise ScenarioError(file, "sources.crosslink.users", "names the same user twice",
                                "two different users in orbit")
        for j, name in enumerate((a, b)):
            if name not in phases:
                raise ScenarioError(file, f"sources.crosslink.users[{j}]",
                                    f"no user named '{name}'", ", ".join(phases))
            if phases[name] not in DYNAMIC_PHASES:
                raise ScenarioError(file, f"sources.crosslink.users[{j}]",
                                    f"user '{name}' has phase '{phases[name]}': the crosslink "
                                    "filter estimates orbits", "users with phase orbit or nrho")
    for i, u in enumerate(m.users):
        for j, name in enumerate(getattr(u, "sources", None) or []):
            on = src.lcns if name == "lcns" else getattr(src, name) is not None
            if not on:
                raise ScenarioError(file, f"users[{i}].sources[{j}]",
                                    f"source '{name}' is not enabled in [sources]",
                                    "sources enabled in [sources]")
    if not (src.lcns or src.ground or src.weak_gnss or src.uplink or src.crosslink):
        raise ScenarioError(file, "sources", "no measurement source left (lcns = false and "
                            "no ground, weak_gnss, uplink or crosslink)",
                            "lcns = true, or a [sources.ground] / [sources.weak_gnss] / "
                            "[sources.uplink] / [sources.crosslink] table")
