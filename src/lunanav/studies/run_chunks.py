"""`lunanav run --scheduler`: a scenario's users split into chunks, each chunk run as a sweep
task (:func:`lunanav.studies.sweeps.run_tasks`: `run_scenario` on the scenario with that
subset of the users), and the per-user datasets merged along ``user`` into the results.nc /
precision.nc / CSV / plots / report a single-process run writes.

Users are independent in the kinematic chain: the satellites' states do not depend on them,
each user's geometry, link budget, tracking, DOP and kinematic EKF use only that user's
track. Where something couples users, or depends on a user's index in the list, a split
would change the answer, and `check_split` refuses it in one line:

- ``[filter] monte_carlo_runs > 0``: the runs of user j are seeded with ``seed + j``, the
  index in the full list (a chunk would re-use the first users' seeds);
- ``[filter] model = "dynamic"`` and ``[sources]`` other than LCNS alone: the dynamic
  filter groups users (crosslinks between them, shared ground-station passes);
- ``[sensors]`` and ``[terrain]``: per-user stages outside the checked chain (IMU fusion; the
  DEM horizons and their run-wide attributes);
- ``--tdm``: the first Monte Carlo run's measurements are not kept by the tasks.

The merge is checked as well: every variable without a ``user`` dimension (satellite states,
time) must be equal in every chunk, and every dataset attribute equal, except those that
summarise all users, recomputed from the merged variables (the received-power fractions) or
set from the full scenario (its text and source); anything else that differs stops the merge
with one line instead of writing a wrong file.
"""

from __future__ import annotations

import numpy as np
import xarray as xr

from lunanav.core.errors import LunanavError
from lunanav.scenario.preflight import (
    B_GEOMETRY_TUS,
    B_STREAM_SERIES_TU,
    n_epochs,
    n_satellites,
    scenario_items,
    total_bytes,
)
from lunanav.scenario.run import ScenarioResults, run_scenario
from lunanav.studies.chunked import (
    ChunkOptionError,
    ChunkPlan,
    file_hashes,
    loaded_from_spec,
    local_threads,
    plan_chunks,
    scenario_spec,
    worker_limit_bytes,
)
from lunanav.studies.sweeps import ClusterOptions, SweepReport, run_tasks
from lunanav.studies.task import SweepError, make_task

#: prefix of the precision dataset's names inside a chunk's stored dataset
PREFIX = "precision__"
#: attributes summarising every user: recomputed after the merge or set from the scenario
_RUN_WIDE = ("scenario_toml", "scenario_source", "received_power_fraction_below",
             "received_power_fraction_above")


def check_split(loaded, tdm: bool = False) -> None:
    """ChunkOptionError (one line) where the users of `loaded` cannot run apart."""
    m, f = loaded.model, loaded.model.filter
    src = m.sources
    why = None
    if f is not None and f.monte_carlo_runs > 0:
        why = ("filter.monte_carlo_runs > 0: each user's Monte Carlo runs are seeded by its "
               "index in the users list (seed + j)")
    elif f is not None and f.model == "dynamic":
        why = "filter.model = \"dynamic\": the dynamic filter groups users"
    elif src is not None and (not src.lcns or any(
            getattr(src, n) is not None for n in ("ground", "weak_gnss", "uplink", "crosslink"))):
        why = "[sources] other than LCNS alone: those sources couple or group users"
    elif m.sensors is not None:
        why = "[sensors]: the IMU/altimeter fusion is not split by user"
    elif m.terrain is not None:
        why = "[terrain]: the DEM horizons and their run-wide attributes are not split by user"
    elif tdm:
        why = "--tdm: the tasks do not keep the Monte Carlo measurements"
    if why is not None:
        raise ChunkOptionError(f"{loaded.source}: --scheduler: {why} (allowed: run without "
                               "--scheduler)")


def _total(m, users) -> float:
    return total_bytes(scenario_items(m.model_copy(update={"users": users})))


def run_plan(loaded, scheduler: str, workers: int, chunks: int | None = None,
             chunk_users: int | None = None, worker_memory_gb: float | None = None) -> ChunkPlan:
    """The chunk plan of a run's users (preflight numbers; nothing is allocated): a task's
    memory is the preflight estimate of the scenario with that many users."""
    m = loaded.model
    n_u = len(m.users)
    one = _total(m, m.users[:1])
    per_user = (_total(m, m.users) - one) / (n_u - 1) if n_u > 1 else one - total_bytes([])
    fixed = max(one - total_bytes([]) - per_user, 0.0)
    n_t, n_s = n_epochs(m.scenario.duration_s, m.scenario.step_s), n_satellites(m)
    merge = float(n_t) * n_u * n_s * B_GEOMETRY_TUS  # the merged results.nc arrays
    if m.filter is not None:  # and the kept precision series
        n_f = n_epochs(m.scenario.duration_s, m.filter.step_s)
        kept = n_f if m.output.precision_series == "full" else n_t
        merge += float(kept) * n_u * B_STREAM_SERIES_TU
    return plan_chunks("users", n_u, per_user, fixed, _total(m, m.users), merge,
                       worker_limit_bytes(scheduler, workers, worker_memory_gb), workers,
                       chunks, chunk_users, "--chunk-users")


def run_users_task(spec: dict) -> xr.Dataset:
    """`run_scenario` of the spec's scenario, whose users are those of one chunk (users
    [u0, u1) of the full list): results.nc's dataset, with the precision dataset's
    variables, coordinates (time renamed) and attributes under PREFIX."""
    res = run_scenario(loaded_from_spec(spec))
    if res.precision is None:
        return res.results
    prec = res.precision.rename({k: PREFIX + k for k in res.precision.variables if k != "user"})
    prec.attrs = {}
    ds = xr.merge([res.results, prec], compat="identical", join="exact", combine_attrs="override")
    ds.attrs = {**res.results.attrs,
                **{PREFIX + k: v for k, v in res.precision.attrs.items()}}
    return ds


def _equal(a, b) -> bool:
    """Attribute values equal (arrays element by element, NaN equal to NaN)."""
    x, y = np.asarray(a), np.asarray(b)
    if x.shape != y.shape:
        return False
    if x.dtype.kind in "fc" and y.dtype.kind in "fc":
        return bool(np.array_equal(x, y, equal_nan=True))
    return bool(np.all(x == y))


def _same_attrs(parts: list[xr.Dataset], what: str) -> dict:
    """The attributes of the chunks, checked equal except the run-wide ones."""
    first = parts[0].attrs
    for i, p in enumerate(parts[1:], 1):
        for k in set(first) | set(p.attrs):
            if k in _RUN_WIDE:
                continue
            if not _equal(first.get(k), p.attrs.get(k)):
                raise SweepError(f"{what}: attribute {k!r} differs between user chunks 0 and "
                                 f"{i}: the users are coupled through it (allowed: run "
                                 "without --scheduler)")
    return dict(first)


def _widen_strings(ds: xr.Dataset) -> tuple[xr.Dataset, list[str]]:
    """Fixed-width strings along ``user`` as objects: xr.concat keeps the first chunk's width
    (a chunk of names "u0".."u9" would cut "u10" to "u1"); the names of those variables."""
    names = [k for k, v in ds.variables.items() if "user" in v.dims and v.dtype.kind in "US"]
    return ds.assign_coords({k: ds[k].astype(object) for k in names if k in ds.coords}).assign(
        {k: ds[k].astype(object) for k in names if k not in ds.coords}), names


def _concat(parts: list[xr.Dataset], what: str) -> xr.Dataset:
    attrs = _same_attrs(parts, what)
    widened = [_widen_strings(p) for p in parts]
    strings = sorted({k for _, names in widened for k in names})
    try:
        ds = xr.concat([p for p, _ in widened], dim="user", data_vars="minimal",
                       coords="minimal", compat="equals", join="exact",
                       combine_attrs="override")
    except ValueError as exc:
        raise SweepError(f"{what}: the user chunks do not merge ({exc}); allowed: run "
                         "without --scheduler") from None
    for k in strings:  # back to fixed width, now the longest name's (as one process has it)
        ds[k] = ds[k].astype(str)
    ds.attrs = attrs
    return ds


def merge_chunks(loaded, parts: list[xr.Dataset]) -> ScenarioResults:
    """The per-chunk datasets (in user order) -> the run's results and precision."""
    res_parts, prec_parts = [], []
    for p in parts:
        prec = [k for k in p.variables if k.startswith(PREFIX)]
        r = p.drop_vars(prec)
        r.attrs = {k: v for k, v in p.attrs.items() if not k.startswith(PREFIX)}
        res_parts.append(r)
        if prec:
            q = p.drop_vars([k for k in p.variables if k not in prec and k != "user"])
            q = q.rename({k: k[len(PREFIX):] for k in prec})
            q.attrs = {k[len(PREFIX):]: v for k, v in p.attrs.items() if k.startswith(PREFIX)}
            prec_parts.append(q)
    results = _concat(res_parts, "results.nc")
    results.attrs.update(scenario_toml=loaded.text, scenario_source=loaded.source)
    if "received_power_window_dbw" in results.attrs:  # shares of all visible (t, u, s)
        n = max(int(np.isfinite(results["received_power_dbw"].values).sum()), 1)
        for side in ("below", "above"):
            results.attrs[f"received_power_fraction_{side}"] = float(
                results[f"received_power_{side}_spec"].values.sum() / n)
    precision = _concat(prec_parts, "precision.nc") if prec_parts else None
    return ScenarioResults(results, precision)


def run_chunked(loaded, store_dir, plan: ChunkPlan, scheduler: str = "local",
                workers: int = 2, resume: bool = True, progress: bool = False,
                cluster: ClusterOptions | None = None,
                notify=None) -> tuple[ScenarioResults, SweepReport]:
    """run_scenario's results, computed in chunks of users as sweep tasks in `store_dir`."""
    check_split(loaded)
    base = scenario_spec(loaded)
    if not isinstance(base["scenario"].get("users"), list) or \
            len(base["scenario"]["users"]) != len(loaded.model.users):
        raise LunanavError(f"{loaded.source}: users: not a list of [[users]] tables")
    tasks = []
    for u0, u1 in plan.ranges():  # a chunk's spec holds its own users only: its id does not
        # change when another chunk's users do
        sub = {**base["scenario"], "users": base["scenario"]["users"][u0:u1]}
        tasks.append(make_task(run_users_task, {
            **base, "scenario": sub, "files": file_hashes(sub, base["base_dir"]),
            "users": [u0, u1]}, f"users {u0}..{u1 - 1}"))
    with local_threads(scheduler, workers):
        report = run_tasks(tasks, store_dir, scheduler=scheduler, n_workers=workers,
                           resume=resume, progress=progress, name="run", desc="user chunks",
                           cluster=cluster, notify=notify)
    res = merge_chunks(loaded, [report.store.load(t.id) for t in tasks])
    res.results.attrs.update(chunks=plan.n_chunks, chunk_users=plan.size,
                             chunk_scheduler=report.scheduler)
    return res, report
