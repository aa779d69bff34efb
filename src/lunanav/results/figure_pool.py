"""Drawing figures in other processes: the start context, the worker set-up, and
`FigureWorker`, one drawing process started ahead of the figures it will draw.

The processes are started with the 'forkserver' context ('spawn' where there is none; never
'fork', which copies a multi-threaded parent: numba's thread pool), with the Agg backend
(`init_worker`). This module imports no matplotlib: the workers do, the caller need not.

`FigureWorker` exists for `lunanav coverage`: started when the command starts, its process
imports matplotlib and `lunanav.results.maps` (`warm_module`) while this process computes
the states and the statistics, then draws the maps while this one writes coverage.nc and
the summary. Its files are reported to the active output folder by the caller once drawn
(the worker has none), as `lunanav.results.plot_jobs.draw_figures` does.
"""

from __future__ import annotations

import importlib
import multiprocessing
import os
from concurrent.futures import Future, ProcessPoolExecutor
from typing import Any, Callable


def start_context():
    """'forkserver' where the platform has it, else 'spawn' (never 'fork')."""
    methods = multiprocessing.get_all_start_methods()
    return multiprocessing.get_context("forkserver" if "forkserver" in methods else "spawn")


def init_worker() -> None:
    """Each drawing worker: the Agg backend (no display), before any figure."""
    os.environ["MPLBACKEND"] = "Agg"
    import matplotlib  # lazy: workers only

    matplotlib.use("Agg")


def _warm(module: str) -> str:
    importlib.import_module(module)
    return module


class FigureWorker:
    """One drawing process, started now and warmed by importing `warm_module` in it.

    `submit(func, *args)` runs `func(*args)` there (module-level function, picklable
    arguments) and returns a Future; `close()` (or the context manager's exit) waits for the
    submitted work and ends the process (`cancel=True`: drops what has not started).
    """

    def __init__(self, warm_module: str = "lunanav.results.maps"):
        self._pool = ProcessPoolExecutor(max_workers=1, mp_context=start_context(),
                                         initializer=init_worker)
        self._pool.submit(_warm, warm_module)  # starts the process: imports while we compute

    def submit(self, func: Callable[..., Any], *args) -> Future:
        return self._pool.submit(func, *args)

    def close(self, cancel: bool = False) -> None:
        self._pool.shutdown(wait=True, cancel_futures=cancel)

    def __enter__(self) -> FigureWorker:
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        self.close(cancel=exc_type is not None)
