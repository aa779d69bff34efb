"""`lunanav run ... --tdm`: the simulated LCNS measurements of a run as CCSDS TDM files
(503.0-B-2, KVN; `lunanav.results.tdm`), one file per participant pair (satellite -> user).

Written into `<out>/tdm/`:

- `noise-free/<satellite>_<user>.tdm`: one-way pseudorange (RANGE, km, PATH 1,2) and
  pseudorange rate (DOPPLER_INSTANTANEOUS, km/s) at the scenario's epochs where the user
  tracks the satellite: the geometric range and range rate of results.nc (receiver clock
  offset zero, no light time: the states are instantaneous, as in the covariance analysis).
- `monte-carlo-run-1/...` with a kinematic Monte Carlo ([filter] monte_carlo_runs > 0): the
  first run's simulated measurements of `lunanav.estimation.montecarlo` (truth with the
  receiver clock random walk, SISE of the error model, DLL/FLL noise of the tracked channel),
  at the same epochs (the filter grid subsampled to the scenario's). Users without a kinematic
  Monte Carlo (dynamic filter, no fix) have no file there.

Dynamic users with [sources.ground] / [sources.uplink] / [sources.crosslink]
(`lunanav.studies.tdm_links`): also `noise-free/<station>_<user>.tdm` (two-way range and
counted Doppler, PATH 1,2,1; the one-way uplink, PATH 1,2, as a second segment of the same
file) and `noise-free/<user A>_<user B>.tdm` (two-way crosslink), at the sources' sample epochs
on the filter grid; with a dynamic Monte Carlo, its first run in `monte-carlo-run-1/`.

TIME_SYSTEM = UTC (the time coordinate of results.nc).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from lunanav.core.epochs import Epoch
from lunanav.core.output_folder import safe_name, unique_stems
from lunanav.results.tdm import segments_from_measurements, write_tdm
from lunanav.scenario.dynamic import dynamic_user_indices
from lunanav.scenario.schema import user_sources
from lunanav.studies.tdm_links import monte_carlo_segments, run_link_segments


def write_run_tdm(loaded, ds, out: Path, first_run: dict | None = None,
                  filter_run=None, root: Path | None = None,
                  first_links: dict | None = None) -> list[Path]:
    """Write the TDM files of a run's results dataset `ds` (and of the Monte Carlo's first run:
    user index -> (pseudorange m, rate m/s) (T, S); with the FilterRun `filter_run`, the
    dynamic users' ground and crosslink links, and with `first_links` the dynamic Monte
    Carlo's first run) into `root` (default out/tdm); returns their paths. `ds` None: the
    links only."""
    root = Path(out) / "tdm" if root is None else Path(root)
    written = [] if ds is None else _write_lcns(loaded, ds, root, first_run)
    if filter_run is not None:
        written += _write_links(loaded, filter_run, root, first_links)
    return written


def _write_lcns(loaded, ds, root: Path, first_run: dict | None) -> list[Path]:
    epoch = Epoch.from_tdb_s(ds["tdb_s"].values)
    sats = [str(s) for s in ds["satellite"].values]
    users = [str(u) for u in ds["user"].values]
    trk = ds["tracked"].values.astype(bool)
    rng_m = np.where(trk, ds["range_m"].values, np.nan)
    rate = np.where(trk, ds["range_rate_mps"].values, np.nan)
    sets = {"noise-free": (rng_m, rate, "noise-free")}
    if first_run:
        pr, rr = np.full_like(rng_m, np.nan), np.full_like(rate, np.nan)
        for j, (p, r) in first_run.items():
            pr[:, j], rr[:, j] = p, r
        f = loaded.model.filter
        sets["monte-carlo-run-1"] = (pr, rr, f"Monte Carlo run 1 of {f.monte_carlo_runs}, "
                                     f"seed {f.seed} + user index")
    stems = unique_stems([f"{s}_{u}" for s in sats for u in users], safe_name)
    written = []
    for folder, (r, rr, label) in sets.items():
        for seg in segments_from_measurements(epoch, sats, users, r, rr, path=(1, 2),
                                              time_system="UTC", noise=label):
            tx, rx = seg.participants
            path = root / folder / f"{stems[f'{tx}_{rx}']}.tdm"
            path.parent.mkdir(parents=True, exist_ok=True)
            written.append(write_tdm(path, [seg], message_id=f"{loaded.model.scenario.name}"
                                     f"-{folder}-{tx}-{rx}"))
    return written


def _write_links(loaded, run, root: Path, first_links: dict | None = None) -> list[Path]:
    """noise-free/<participant 1>_<participant 2>.tdm of the ground and crosslink segments;
    monte-carlo-run-1/ of the dynamic Monte Carlo's first run (LCNS, ground, crosslink)."""
    sets = {"noise-free": run_link_segments(loaded, run, dynamic_user_indices(loaded),
                                            user_sources)}
    if first_links:
        f = loaded.model.filter
        sets["monte-carlo-run-1"] = monte_carlo_segments(
            run, [u.name for u in loaded.model.users], first_links,
            f"Monte Carlo run 1 of {f.monte_carlo_runs}, seed {f.seed} + first user index "
            "of the filter group", lcns_stride=round(loaded.model.scenario.step_s / f.step_s))
    written = []
    for folder, segs in sets.items():
        pairs: dict[tuple, list] = {}  # a station's two-way and uplink: one file, two segments
        for seg in segs:
            pairs.setdefault(seg.participants, []).append(seg)
        stems = unique_stems(["_".join(p) for p in pairs], safe_name)
        for (tx, rx), group in pairs.items():
            path = root / folder / f"{stems[f'{tx}_{rx}']}.tdm"
            path.parent.mkdir(parents=True, exist_ok=True)
            written.append(write_tdm(path, group, message_id=f"{loaded.model.scenario.name}"
                                     f"-{folder}-{tx}-{rx}"))
    return written
