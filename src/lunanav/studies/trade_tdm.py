"""`lunanav trade STUDY --tdm`: each task's simulated measurements as CCSDS TDM files, through
the writer of `lunanav run --tdm` (`lunanav.studies.tdm_export`, `lunanav.results.tdm`).

    OUT/tdm/<architecture>/<user set>/noise-free/<satellite>_<user>.tdm
        the geometry task's LCNS one-way pseudorange / Doppler (the scenario grid)
    OUT/tdm/<architecture>/<user set>/<window>/noise-free/<station>_<user>.tdm, <A>_<B>.tdm
        the precision task's dynamic users: two-way ground range / Doppler, uplink, crosslinks
        (`lunanav.studies.tdm_links`) on its filter grid (the SISE cases share one set: the
        noise-free measurements do not depend on the SISE)

Noise-free only (the trade's precision tasks are covariance analyses: no Monte Carlo draws).
The files are written after the tasks, in this process; the link files recompute the true
states of the window's filter grid (no signal chain).
"""

from __future__ import annotations

from pathlib import Path
from types import SimpleNamespace

from lunanav.core.epochs import Epoch
from lunanav.core.output_folder import safe_name
from lunanav.scenario.dynamic import dynamic_user_indices
from lunanav.scenario.load import validate_scenario_dict
from lunanav.scenario.run import compute_states
from lunanav.studies.tdm_export import write_run_tdm

__all__ = ["write_trade_tdm"]


def _loaded(spec: dict):
    return validate_scenario_dict(spec["scenario"], file=spec.get("source", "<study task>"))


def _filter_states(loaded):
    """The true states on the filter grid (what the link segments read of a FilterRun)."""
    sc, f = loaded.model.scenario, loaded.model.filter
    epochs = Epoch.grid(Epoch.from_string(sc.start), sc.duration_s, f.step_s)
    return SimpleNamespace(states=compute_states(loaded, epochs))


def write_trade_tdm(tasks, geometry: dict, out_dir: Path) -> list[Path]:
    """TDM files of a study's tasks (`StudyTasks`) and their geometry datasets
    ((architecture, user set) -> results dataset); returns their paths."""
    root = Path(out_dir) / "tdm"
    written = []
    for (a, s), task in tasks.geometry.items():
        written += write_run_tdm(_loaded(task.spec), geometry[(a, s)], out_dir,
                                 root=root / safe_name(a) / safe_name(s))
    done = set()
    for (a, s, _case, w), task in tasks.precision.items():
        if (a, s, w) in done:
            continue
        done.add((a, s, w))
        loaded = _loaded(task.spec)
        src = loaded.model.sources
        if (not dynamic_user_indices(loaded) or src is None
                or (src.ground is None and src.crosslink is None and src.uplink is None)):
            continue
        written += write_run_tdm(loaded, None, out_dir, filter_run=_filter_states(loaded),
                                 root=root / safe_name(a) / safe_name(s) / safe_name(w))
    return written
