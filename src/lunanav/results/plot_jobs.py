"""Which figures a run draws (`plot_plan`, the `--plots auto|per-user|summary|none` policy) and
drawing them in parallel (`draw_figures`).

Policy (`plot_plan(n_users, mode)`):

- ``auto`` (default): per-user figures (`lunanav.results.plots`, 2 to 4 PNGs per user) up to
  `PER_USER_MAX_USERS` (5) users, else only the summary figures
  (`lunanav.results.summary_plots`, one PNG per quantity whatever the number of users);
- ``per-user``: per-user figures for every user, plus the summary figures when there are more
  than `PER_USER_MAX_USERS` users;
- ``summary``: only the summary figures (also for one user);
- ``none``: no figures (what `--no-plots` does today).

`figure_jobs` turns a plan into `FigureJob`s (module-level function + arguments: picklable), and
`draw_figures` draws them in a `concurrent.futures.ProcessPoolExecutor` of at most
`os.cpu_count()` workers started with the 'forkserver' context ('spawn' where there is none;
never 'fork', which copies a multi-threaded parent), the Agg backend in every worker; one job,
or `max_workers=1`, draws serially in the calling process. A per-user job carries only its
user's slice of the datasets, and jobs are submitted a few at a time, so memory stays bounded
for thousands of users. The files are the same whichever path draws them.
"""

from __future__ import annotations

import itertools
import os
from collections.abc import Iterable, Iterator
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable

import xarray as xr

from lunanav.core.atomic import active_folder
from lunanav.core.errors import LunanavError
from lunanav.core.output_folder import unique_stems
from lunanav.results import plots, summary_plots
from lunanav.results.figure_pool import init_worker as _init_worker
from lunanav.results.figure_pool import start_context as _context

#: `auto` draws per-user figures up to this many users, summary figures above
PER_USER_MAX_USERS = 5
PLOT_MODES = ("auto", "per-user", "summary", "none")
#: fewer jobs than this are drawn serially: starting a worker (a fresh interpreter importing
#: matplotlib, xarray and lunanav) costs several figures' time. Measured on the loaded 2-core
#: bench machine (docs/performance_scale.md): 8 summary figures 8.9 s serial, 12.6 s on 2
#: workers; 40 per-user figures 151 s serial, 85 s on 2 workers.
MIN_PARALLEL_JOBS = 12
#: jobs in flight per worker (bounds the memory of queued arguments)
_IN_FLIGHT_PER_WORKER = 2


@dataclass(frozen=True)
class PlotPlan:
    """Which kinds of figure to draw."""

    per_user: bool
    summary: bool

    @property
    def any(self) -> bool:
        return self.per_user or self.summary


def plot_plan(n_users: int, mode: str = "auto",
              per_user_max_users: int = PER_USER_MAX_USERS) -> PlotPlan:
    """The figures of a run with `n_users` users under `mode` (see the module docstring)."""
    if mode not in PLOT_MODES:
        raise LunanavError(f"--plots must be one of {', '.join(PLOT_MODES)}, not {mode!r}")
    if int(n_users) != n_users or n_users < 0:
        raise LunanavError(f"plot_plan: n_users must be a whole number >= 0, not {n_users!r}")
    many = n_users > per_user_max_users
    if mode == "none" or n_users == 0:
        return PlotPlan(False, False)
    if mode == "summary":
        return PlotPlan(False, True)
    if mode == "per-user":
        return PlotPlan(True, many)
    return PlotPlan(not many, many)  # auto


def resolve_plot_mode(plots: bool | str | None, scenario_mode: str = "auto") -> str:
    """The mode of a run: a mode given (`--plots MODE`, `api.run(plots=MODE)`) wins; True or
    None (not given) is the scenario's ``[output] plots`` (default "auto"); False is "none"
    (`--no-plots`). LunanavError naming the allowed values for anything else."""
    if plots is None or plots is True:
        plots = scenario_mode
    elif plots is False:
        plots = "none"
    if not isinstance(plots, str) or plots not in PLOT_MODES:
        raise LunanavError(f"--plots must be one of {', '.join(PLOT_MODES)}, not {plots!r}")
    return plots


@dataclass(frozen=True)
class FigureJob:
    """One unit of drawing: `func(*args)` returns the path (or list of paths) it wrote."""

    func: Callable[..., Any]
    args: tuple


def draw_user_figures(ds: xr.Dataset, prec: xr.Dataset | None, user: str, stem: str,
                      out_dir: Path, zoom_s: float = 4 * 3600.0) -> list[Path]:
    """The per-user figures of `plots.plot_all` and `plots.plot_precision_all` for one user
    (same file names, given the stem those functions would give it)."""
    out_dir = Path(out_dir)
    paths = [plots.plot_dop_and_satellites(ds, user, out_dir / f"dop_{stem}.png"),
             plots.plot_cn0(ds, user, out_dir / f"cn0_{stem}.png")]
    if prec is None:
        return paths
    return paths + plots.plot_user_precision(prec, user, stem, out_dir, zoom_s)


def per_user_jobs(ds: xr.Dataset, prec: xr.Dataset | None, out_dir: Path) -> Iterator[FigureJob]:
    """One job per user, each with only that user's slice of the datasets (lazily)."""
    names = [str(u) for u in ds["user"].values]
    stems = unique_stems(names, plots.safe_name)
    for i, user in enumerate(names):
        sub = ds.isel(user=[i])
        psub = prec.sel(user=[user]) if prec is not None else None
        yield FigureJob(draw_user_figures, (sub, psub, user, stems[user], Path(out_dir)))


def summary_jobs(ds: xr.Dataset, prec: xr.Dataset | None, out_dir: Path,
                 max_points: int = summary_plots.MAX_POINTS,
                 named: list[str] | None = None) -> list[FigureJob]:
    """One job per summary quantity; the statistics are computed here, the drawing in the job."""
    data = summary_plots.results_summaries(ds, max_points=max_points, named=named)
    if prec is not None:
        data += summary_plots.precision_summaries(prec, max_points=max_points, named=named)
    return [FigureJob(summary_plots.render_summary, (d, p))
            for d, p in zip(data, summary_plots.summary_paths(data, out_dir), strict=True)]


def figure_jobs(ds: xr.Dataset, prec: xr.Dataset | None, out_dir: Path,
                mode: str = "auto") -> Iterator[FigureJob]:
    """The jobs of `plot_plan(number of users, mode)`: summary jobs first, then per user."""
    plan = plot_plan(int(ds.sizes["user"]), mode)
    if plan.summary:
        yield from summary_jobs(ds, prec, out_dir)
    if plan.per_user:
        yield from per_user_jobs(ds, prec, out_dir)


def _flat(result) -> list[Path]:
    return [Path(p) for p in result] if isinstance(result, list | tuple) else [Path(result)]


def draw_figures(jobs: Iterable[FigureJob], max_workers: int | None = None,
                 min_parallel_jobs: int = MIN_PARALLEL_JOBS) -> list[Path]:
    """Run the jobs, in parallel over min(max_workers, os.cpu_count()) processes; serially in
    this process for one worker or fewer than `min_parallel_jobs` (at least 2) jobs. The
    written paths, in job order."""
    cap = os.cpu_count() or 1
    workers = cap if max_workers is None else min(int(max_workers), cap)
    if workers < 1:
        raise LunanavError(f"draw_figures: max_workers must be >= 1, not {max_workers!r}")
    it = iter(jobs)
    first = [j for _, j in zip(range(max(int(min_parallel_jobs), 2)), it, strict=False)]
    if workers == 1 or len(first) < max(int(min_parallel_jobs), 2):
        return [p for job in itertools.chain(first, it) for p in _flat(job.func(*job.args))]
    results: dict[int, list[Path]] = {}
    folder = active_folder()  # the workers' files, reported here (the workers have none)

    def collect(f) -> None:
        paths = results[pending.pop(f)] = _flat(f.result())
        for p in paths if folder is not None else ():
            folder.wrote(p)

    with ProcessPoolExecutor(max_workers=workers, mp_context=_context(),
                             initializer=_init_worker) as pool:
        pending: dict = {}
        for n, job in enumerate(itertools.chain(first, it)):
            pending[pool.submit(job.func, *job.args)] = n
            while len(pending) >= workers * _IN_FLIGHT_PER_WORKER:
                done, _ = wait(pending, return_when=FIRST_COMPLETED)
                for f in done:
                    collect(f)
        for f in list(pending):
            collect(f)
    return [p for n in sorted(results) for p in results[n]]
