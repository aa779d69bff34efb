"""Resource preflight: estimate peak memory from sizes alone, refuse above a limit.

Every command that allocates (and `validate`) calls one of the ``check_*`` functions before it
builds a grid. The estimate is computed from numbers only (epochs on every grid, users,
satellites, filter epochs, Monte Carlo runs, coverage cells, integration steps); nothing is
allocated to check. Above the limit the command stops with one line and exit code 2::

  error: s.toml: filter.step_s: 864,000,001 filter epochs need ~1.3 TB (limit 8 GB; --max-memory-gb)

The limit is half the memory available now (psutil; capped by the process's `ulimit -v` and
cgroup headroom), or ``--max-memory-gb``.

Per-item costs (bytes), measured with ``tracemalloc`` peaks of small real runs on lunanav
0.x (numpy float64 arrays), rounded up; ``tests/test_preflight.py`` checks the estimate of
small runs against their measured peak within a factor 0.3 .. 3:

- ``B_GEOMETRY_TUS = 200``: one (epoch, user, satellite) of the geometry stage (visibility,
  elevation, range, range rate, C/N0, tracked, line of sight, and the Dataset copies). Measured:
  lcns-south-pole with Walker 24 and 48 satellites, 4 users, 1441 / 2881 epochs: 198 and 194 B.
- ``B_SAT_TS = 150``: one (epoch, satellite) of the propagated states (position, velocity,
  frame rotation, MOON_ICRF copies).
- ``B_FILTER_TU = 500``: one (filter epoch, user) of the kinematic EKF (state, 4x4 covariance,
  gain, the 3-sigma series) on top of its geometry at the filter rate, B_GEOMETRY_TUS per
  satellite. Measured: lcns-llo (1 user, 5 satellites), 7201 / 14401 filter epochs: 1486 and
  1479 B per filter epoch = 5 x 200 + ~480.
- Streamed kinematic chain (``lunanav.scenario.stream``, no dynamic users or Monte Carlo):
  instead of B_FILTER_TU, one chunk of ~``CHUNK_ELEMENTS`` (epoch, user, satellite) values at
  ``B_STREAM_CHUNK_TUS = 550`` plus the kept precision series at ``B_STREAM_SERIES_TU = 200``
  per (filter epoch, user) (the results grid; every filter epoch only for a full series held
  in memory, `api.run` without an output folder) and, for the full series written to
  precision.nc as the run advances, the writer's bands (``series_writer_bytes``).
  Measured: docs/performance.md, "Streamed 1 Hz chain".
- ``B_DYNAMIC_TU = 4000``: one (filter epoch, user) of the dynamic filter (covariance and
  consider matrices per epoch, the measurement sets of every source), on top of its geometry.
  Measured: lcns-llo-dynamic (2 users, LCNS + ground), 361 / 1081 filter epochs: 5130 B per
  (filter epoch, user) = 5 x 200 + ~4100.
- ``B_MC_TU = 1500`` + ``B_MC_RUN_TU = 1500`` per run: one (filter epoch, user) of the
  kinematic Monte Carlo, above its covariance run. The truth deviations, noise draws and
  estimates of all runs are (run, epoch, 8) arrays, so the peak grows with the number of runs.
  Measured (kernels compiled beforehand): lcns-llo, 7201 filter epochs, 2 / 10 / 20 runs:
  40 / 120 / 222 MB peak, i.e. ~1400 B per (run, filter epoch) and ~1300 B per filter epoch.
  ``B_MC_DYNAMIC_TU = 5000`` + ``B_MC_DYNAMIC_RUN_TU = 800`` per run for the dynamic filter's
  Monte Carlo (truth orbits, the per-run orbit covariance blocks). Measured: lcns-llo-dynamic,
  721 filter epochs, 2 users, 2 / 12 runs: 12.1 / 23.0 MB, ~760 B per (run, filter epoch,
  user) and ~5 kB per (filter epoch, user) above the covariance run.
- ``B_CELL = 600`` + ``B_CELL_T = 12`` per epoch: one coverage grid cell (per-cell statistics,
  the per-epoch PDOP / tracked series of the point, the output dataset). Measured:
  lcns-south-pole, 37 epochs, 16,200 and 64,800 cells (2 and 1 deg): 1060 B per cell; the
  split between the per-cell and the per-epoch part is assumed (a float64 and an int32 per
  point and epoch), not measured.
- ``B_STEP = 400``: one integration/output step of a trajectory (state, derivatives, the
  OEM/CSV rows, the plot series). Measured: `braking_burn` RK4 at 0.1 / 0.05 / 0.025 s:
  280-290 B per step; the step count is bounded above by the burn that spends the capped fuel.
- ``BASE = 200 MB``: the interpreter, numpy/xarray, ephemeris and gravity field tables.

Long loops have documented upper bounds (here, used by the CLI options): `MAX_REVOLUTIONS`,
`MAX_NRHO_DAYS`, `MAX_SWEEP_CASES`.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass

import psutil

from lunanav.core.errors import LunanavError, ScenarioError
from lunanav.orbits.constellation import PRESETS

B_GEOMETRY_TUS = 200
B_SAT_TS = 150
B_FILTER_TU = 500
B_DYNAMIC_TU = 4000
B_MC_TU = 1500
B_MC_RUN_TU = 1500
B_MC_DYNAMIC_TU = 5000
B_MC_DYNAMIC_RUN_TU = 800
B_CELL = 600
B_CELL_T = 12
B_STEP = 400
BASE = 200e6

#: upper bounds of long loops (documented in the CLI options)
MAX_REVOLUTIONS = 100       # trajectory nrho --corrected --revolutions (6.5 d each: ~650 d)
MAX_NRHO_DAYS = 3650.0      # trajectory nrho --days
MAX_SWEEP_CASES = 10_000    # sweep --orbit-m x --clock-m cases

OPTION = "--max-memory-gb"


class ResourceError(ScenarioError):
    """The estimated peak memory exceeds the limit (one line, exit code 2)."""


@dataclass(frozen=True)
class Item:
    """One term of an estimate: the key (or option) that sets its size, what it counts, bytes."""

    key: str
    what: str
    bytes: float


def available_bytes() -> float:
    """Memory available now: the machine's (below), capped by what this process may still
    allocate: its address-space limit (`ulimit -v`, RLIMIT_AS) less what it maps already, and
    its cgroup's memory.max less memory.current. Without the cap an input estimated at 9 GB
    passed under `ulimit -v 8000000` and `run` died of a MemoryError traceback."""
    return min(machine_available_bytes(), process_headroom_bytes())


def process_headroom_bytes() -> float:
    """RLIMIT_AS less the mapped size, and cgroup v2 memory.max less memory.current (inf when
    unlimited or unknown)."""
    room = math.inf
    try:
        import resource  # POSIX only: imported where used

        soft, _ = resource.getrlimit(resource.RLIMIT_AS)
        if soft != resource.RLIM_INFINITY:
            room = max(float(soft) - float(psutil.Process().memory_info().vms), 0.0)
    except (ImportError, OSError, ValueError):  # pragma: no cover - not POSIX
        pass
    try:
        with open("/sys/fs/cgroup/memory.max", encoding="ascii") as fh:
            cap = fh.read().strip()
        if cap != "max":
            with open("/sys/fs/cgroup/memory.current", encoding="ascii") as fh:
                used = float(fh.read().strip())
            room = min(room, max(float(cap) - used, 0.0))
    except (OSError, ValueError):
        pass
    return room


def machine_available_bytes() -> float:
    """Memory available now (psutil, a declared dependency)."""
    return float(psutil.virtual_memory().available)


def limit_bytes(max_memory_gb: float | None = None) -> float:
    """The limit: `max_memory_gb` (GB = 1e9 bytes) when given, else half the available memory."""
    if max_memory_gb is None:
        env = os.environ.get("LUNANAV_MAX_MEMORY_GB")
        if env:
            max_memory_gb = check_limit_option(_env_float(env))
    if max_memory_gb is not None:
        return float(max_memory_gb) * 1e9
    return available_bytes() / 2.0


def _env_float(text: str) -> float:
    try:
        return float(text)
    except ValueError:
        raise LunanavError(f"LUNANAV_MAX_MEMORY_GB: {text[:40]!r} is not a number") from None


def check_limit_option(value: float | None) -> float | None:
    """--max-memory-gb must be a finite number > 0 (GB)."""
    if value is not None and not (math.isfinite(value) and value > 0):
        raise LunanavError(f"{OPTION}: {value:g} is out of range (allowed: a number of GB > 0)")
    return value


def gb_text(n_bytes: float) -> str:
    """'~19 GB', '~250 MB', '~1.3 TB' (decimal units)."""
    for unit, size in (("TB", 1e12), ("GB", 1e9), ("MB", 1e6)):
        if n_bytes >= size:
            v = n_bytes / size
            return f"{v:.2g} {unit}" if v < 10 or v >= 1e4 else f"{v:.0f} {unit}"
    return f"{max(n_bytes, 0) / 1e6:.2g} MB"


def total_bytes(items: list[Item]) -> float:
    return BASE + sum(i.bytes for i in items)


def refuse_above(items: list[Item], file: str, max_memory_gb: float | None = None) -> float:
    """ResourceError naming the largest term's key when the total exceeds the limit; the total."""
    total = total_bytes(items)
    limit = limit_bytes(check_limit_option(max_memory_gb))
    if total > limit:
        top = max(items, key=lambda i: i.bytes)
        raise ResourceError(file, top.key, f"{top.what} need ~{gb_text(total)} "
                            f"(limit {gb_text(limit).lstrip('~')}; {OPTION})")
    return total


# ---------------------------------------------------------------------------------------------
# sizes of a scenario (numbers only)


def n_epochs(duration_s: float, step_s: float) -> int:
    """Epochs of `Epoch.grid(start, duration_s, step_s)`, without building it."""
    return int(math.floor(duration_s / step_s * (1.0 + 1e-12) + 1e-9)) + 1


def n_satellites(m) -> int:
    """Satellites of the scenario's constellation (a preset's size, the Walker total, the list),
    less the excluded ones."""
    c = m.constellation
    if c.walker is not None:
        n = c.walker.total
    elif c.satellites is not None:
        n = len(c.satellites)
    else:
        n = len(PRESETS[c.preset].names) if c.preset in PRESETS else 1
    return max(n - len(set(c.exclude)), 1)


# Typical sizes (a day at 60 s, a day of 1 Hz filter epochs, 24 satellites, 10 users): the
# size furthest above its typical value names the key in the refusal.
TYPICAL = {"epochs": 1441, "filter epochs": 86401, "satellites": 24, "users": 10,
           "Monte Carlo runs": 100, "coverage cells": 64800}


def _culprit(sizes: list[tuple[str, int, str]]) -> tuple[str, str]:
    """(key, '1,234 what') of the size furthest above its typical value."""
    key, n, what = max(sizes, key=lambda x: x[1] / TYPICAL[x[2]])
    return key, f"{n:,} {what}"


def scenario_items(m, cells: int = 0, series_to_file: bool = True) -> list[Item]:
    """The terms of a scenario's peak memory (`Scenario` model), optionally with `cells`
    coverage cells on the scenario grid. `series_to_file`: a streamed full precision series
    goes to precision.nc as the run advances (`lunanav run`, `api.run` with an output
    folder); False: it is held in memory (`api.run` without one)."""
    sc = m.scenario
    n_t = n_epochs(sc.duration_s, sc.step_s)
    n_s, n_u = n_satellites(m), len(m.users)
    c = m.constellation
    sat_key = ("constellation.walker.total" if c.walker is not None else
               "constellation.satellites" if c.satellites is not None else "constellation.preset")
    sats, users = (sat_key, n_s, "satellites"), ("users", n_u, "users")
    items = [Item(*_culprit([("scenario.step_s", n_t, "epochs"), sats, users]),
                  float(n_t) * (n_u * n_s * B_GEOMETRY_TUS + n_s * B_SAT_TS))]
    f = m.filter
    if f is not None and streamed(m):
        items.append(streamed_item(m, n_t, n_s, n_u, sats, users, series_to_file))
    elif f is not None:
        n_f = n_epochs(sc.duration_s, f.step_s)
        per = B_DYNAMIC_TU if f.model == "dynamic" else B_FILTER_TU
        filt = ("filter.step_s", n_f, "filter epochs")
        items.append(Item(*_culprit([filt, sats, users]),
                          float(n_f) * n_u * (n_s * B_GEOMETRY_TUS + per)))
        if f.monte_carlo_runs:  # the runs' series are held together: grows with their number
            base, run = ((B_MC_DYNAMIC_TU, B_MC_DYNAMIC_RUN_TU) if f.model == "dynamic"
                         else (B_MC_TU, B_MC_RUN_TU))
            runs = ("filter.monte_carlo_runs", f.monte_carlo_runs, "Monte Carlo runs")
            items.append(Item(*_culprit([filt, users, runs]),
                              float(n_f) * n_u * (base + run * f.monte_carlo_runs)))
    if cells:
        items.append(Item(*_culprit([("--grid-deg", cells, "coverage cells"),
                                     ("scenario.step_s", n_t, "epochs"), sats]),
                          float(cells) * (B_CELL + B_CELL_T * n_t)))
    return items


# The streamed kinematic chain (lunanav.scenario.stream): one chunk of about CHUNK_ELEMENTS
# (filter epoch, user, satellite) values live at a time, plus the precision series it keeps.
# B_STREAM_SERIES_TU: one (filter epoch, user) of the kept series (8 float64 3-sigma series,
# n_tracked, two flags: 74 B; 122 B with the formal_* series) and its NetCDF write. Measured
# (bench/bench_scale.py, lcns-south-pole + 1 Hz EKF, 24 h, full series): 10 users 0.61 GB,
# 100 users 1.89 GB peak RSS; this gives 0.43 and 2.47 GB.
B_STREAM_SERIES_TU = 200
CHUNK_ELEMENTS = 500_000  # lunanav.scenario.stream.CHUNK_ELEMENTS
# one live (epoch, user, satellite) value of a chunk with its temporaries (visibility, C/N0,
# line of sight, tracking, the per-thread blocks): 100 users, 4000-epoch chunks, decimated
# series: 1.40 GB peak = BASE + results grid + 2e6 values x ~530 B
B_STREAM_CHUNK_TUS = 550


def streamed(m) -> bool:
    """`lunanav.scenario.stream.streamable` on the model: kinematic filter, LCNS, no MC."""
    f, src = m.filter, m.sources
    if any(getattr(m, name, None) is not None for name in ("terrain", "sensors")):
        return False  # lunanav.scenario.stream.UNSTREAMED_SECTIONS
    return (f is not None and f.model != "dynamic" and f.monte_carlo_runs == 0
            and (src is None or src.lcns))


def streamed_item(m, n_t: int, n_s: int, n_u: int, sats, users,
                  series_to_file: bool = True) -> Item:
    """The streamed filter chain: a chunk's geometry at B_STREAM_CHUNK_TUS per value (the chunk is
    at most 4096 epochs and at least 64) and the kept precision series: the results grid
    ("decimated", or "full" written to precision.nc as the run advances, with the writer's
    bands, `series_writer_bytes`) or every filter epoch ("full" held in memory)."""
    sc, f = m.scenario, m.filter
    n_f = n_epochs(sc.duration_s, f.step_s)
    chunk = min(4096, max(64, CHUNK_ELEMENTS // max(1, n_u * n_s)), n_f)
    full = m.output.precision_series == "full"
    kept = n_f if full and not series_to_file else n_t
    writer = series_writer_bytes(n_f, n_u) if full and series_to_file else 0.0
    filt = ("filter.step_s", n_f, "filter epochs")
    # the satellites' states on the whole filter grid (`stream` propagates them once, up
    # front), at the scenario grid's B_SAT_TS per satellite-epoch
    sat_states = float(n_f) * n_s * B_SAT_TS
    return Item(*_culprit([filt, sats, users]),
                float(chunk) * n_u * n_s * B_STREAM_CHUNK_TUS
                + float(kept) * n_u * B_STREAM_SERIES_TU + writer + sat_states)


# issue 15: the full series written to precision.nc as the run advances
# (lunanav.results.series_file, not imported here: `lunanav validate` stays light): per
# variable one time band of netCDF-C's default chunks live (filled, deflated, refilled).
# The kinematic series: 9 float64 (3-sigma, time transfer), n_tracked int64, two int8 flags.
SERIES_ITEMSIZES = (8,) * 10 + (1, 1)
SERIES_CHUNK_BYTES = 16 * 1024 * 1024  # lunanav.results.series_file.DEFAULT_CHUNK_BYTES
SERIES_LIVE_BANDS = 1.0  # one buffer per variable, reused band after band


def series_band_bytes(n_time: int, n_user: int, itemsize: int) -> int:
    """`lunanav.results.series_file.band_bytes`: one chunk's rows for every user, each
    dimension cut into k = ceil(sqrt(n_time n_user itemsize / 16 MiB)) pieces."""
    k = max(1, math.ceil(math.sqrt(n_time * n_user * itemsize / SERIES_CHUNK_BYTES)))
    return math.ceil(n_time / k) * n_user * itemsize


def series_writer_bytes(n_time: int, n_user: int) -> float:
    """The writer's live bands: two per variable of the kinematic series."""
    return SERIES_LIVE_BANDS * sum(series_band_bytes(n_time, n_user, s) for s in SERIES_ITEMSIZES)


def check_scenario(loaded, max_memory_gb: float | None = None, cells: int = 0,
                   series_to_file: bool = True) -> float:
    """Refuse a loaded scenario whose estimated peak exceeds the limit; the estimate (bytes).
    `series_to_file`: as `scenario_items`."""
    return refuse_above(scenario_items(loaded.model, cells, series_to_file), loaded.source,
                        max_memory_gb)


def coverage_cells(grid_deg: float, lat_min: float = -90.0, lat_max: float = 90.0,
                   lon_min: float = -180.0, lon_max: float = 180.0) -> int:
    """Cells of `grids.latlon_grid` (rows x columns, rounded up), from the numbers only."""
    rows = math.ceil((lat_max - lat_min) / grid_deg - 1e-9)
    cols = math.ceil((lon_max - lon_min) / grid_deg - 1e-9)
    return max(rows, 1) * max(cols, 1)


def check_steps(n_steps: float, option: str, what: str, max_memory_gb: float | None = None,
                where: str = "lunanav") -> float:
    """Refuse an integration of `n_steps` steps (trajectory commands) above the limit."""
    n = float(n_steps)
    count = f"{n:,.0f}" if n < 1e15 else f"{n:.3g}"
    return refuse_above([Item(option, f"{count} {what}", n * B_STEP)], where, max_memory_gb)


def study_items(study) -> list[Item]:
    """The largest task of a trade study (tasks run one per worker): its scenario's terms."""
    m = study.model
    t = m.time
    n_u = max((len(us.users) for us in study.user_sets), default=1)
    n_t = n_epochs(t.duration_s, t.step_s)
    n_s, sat_key = 1, "architectures"
    for i, arch in enumerate(m.architectures):
        c = arch.constellation
        if isinstance(c.get("walker"), dict):
            k = int(c["walker"].get("total", 1))
        elif isinstance(c.get("satellites"), list):
            k = len(c["satellites"])
        else:
            p = PRESETS.get(c.get("preset"))
            k = len(p.names) if p is not None else 1
        if k > n_s:
            n_s, sat_key = k, f"architectures[{i}].constellation"
    sats, users = (sat_key, n_s, "satellites"), ("users", n_u, "users")
    items = [Item(*_culprit([("time.step_s", n_t, "epochs"), sats, users]),
                  float(n_t) * (n_u * n_s * B_GEOMETRY_TUS + n_s * B_SAT_TS))]
    if study.filter is not None and study.windows:
        fstep = float(study.filter.get("step_s", 1.0))
        n_f = n_epochs(max(w.duration_s for w in study.windows), fstep)
        dyn = any(a.filter.get("model", study.filter.get("model")) == "dynamic"
                  for a in m.architectures)
        per = B_DYNAMIC_TU if dyn else B_FILTER_TU
        items.append(Item(*_culprit([("filter.step_s", n_f, "filter epochs"), sats, users]),
                          float(n_f) * n_u * (n_s * B_GEOMETRY_TUS + per)))
    if m.coverage is not None:
        cells = coverage_cells(m.coverage.grid_deg)
        items.append(Item(*_culprit([("coverage.grid_deg", cells, "coverage cells"),
                                     ("time.step_s", n_t, "epochs")]),
                          float(cells) * (B_CELL + B_CELL_T * n_t)))
    return items


def check_study(study, max_memory_gb: float | None = None, workers: int = 1) -> float:
    """Refuse a study whose largest task (times the workers running at once) exceeds the limit."""
    items = [Item(i.key, i.what, i.bytes * max(workers, 1)) for i in study_items(study)]
    return refuse_above(items, study.source, max_memory_gb)
