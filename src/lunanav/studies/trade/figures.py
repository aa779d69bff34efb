"""Figures of a trade study (matplotlib, Agg): architectures side by side per user.

- ``geometry_<user>.png``: PDOP and number of satellites tracked over the study grid;
- ``precision_<user>.png``: 3-sigma position (3-D and horizontal) over the first window at
  the first SISE case, with the position limits of the user's requirements;
- ``sise_<user>.png`` (two or more SISE cases): the deciding statistic of the 3-D position
  against the SISE case;
- ``coverage_<architecture>_global.png`` / ``_south.png`` (with coverage): availability,
  equirectangular and south-polar stereographic (`lunanav.results.maps`), the study's surface
  users marked.

`plot_study(results) -> {name: path}`; every number plotted is read from the datasets in
:class:`lunanav.studies.trade.run.TradeResults`.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from lunanav.core.output_folder import safe_name, unique_stems
from lunanav.geometry.grids import Site
from lunanav.results.maps import plot_global_map, plot_south_polar_map
from lunanav.results.mpl import plt
from lunanav.results.plots import _save, _time_axis
from lunanav.results.requirements import BY_ID
from lunanav.studies.trade.model import phase_of, requirement_ids_for
from lunanav.studies.trade.text import sise_model_text


def _colour(i: int) -> str:
    """The i-th colour of matplotlib's default cycle (read when the first figure is drawn)."""
    colours = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    return colours[i % len(colours)]


def plot_geometry(res, user: str, path: Path) -> Path:
    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(12, 4), constrained_layout=True)
    for i, arch in enumerate(res.study.architectures):
        ds = next((d for (a, _), d in res.geometry.items() if a == arch.name
                   and user in d["user"].values), None)
        if ds is None:
            continue
        u = ds.sel(user=user)
        label = arch.label or arch.name
        ax1.plot(u["time"].values, u["pdop"].values, lw=1.2, color=_colour(i), label=label)
        ax2.step(u["time"].values, u["n_tracked"].values, where="post", lw=1.2,
                 color=_colour(i), label=label)
    ax1.set_ylim(0, 20)
    ax1.set_ylabel("PDOP")
    ax1.set_title(f"{user}: PDOP (NaN = no fix)")
    ax2.axhline(4, color="k", lw=0.6, ls=":")
    ax2.set_ylabel("satellites tracked")
    ax2.set_title(f"{user}: satellites tracked (fix needs >= 4)")
    for ax in (ax1, ax2):
        _time_axis(ax)
        ax.legend(fontsize=8, loc="upper right")
    return _save(fig, path)


def _limits(res, user: str, quantities: tuple[str, ...]) -> list[tuple[str, float]]:
    phase = phase_of(res.study, user)
    ids = requirement_ids_for(res.study, phase)
    # only the user's own phase: a check_all requirement outside it (the landing GER-018 on
    # an orbiter) is no verdict there, and its line would read as one
    return [(i, BY_ID[i].limit) for i in ids
            if BY_ID[i].quantity in quantities and BY_ID[i].applies(phase)]


def plot_precision(res, user: str, path: Path) -> Path | None:
    case = res.study.sise_cases[0][0]
    fig, ax = plt.subplots(figsize=(10, 4.5), constrained_layout=True)
    drawn = False
    for i, arch in enumerate(res.study.architectures):
        ds = next((d for (a, _, w), d in res.precision.items() if a == arch.name and w == "w0"
                   and user in d["user"].values), None)
        if ds is None:
            continue
        u = ds.sel(user=user, sise=case)
        label = arch.label or arch.name
        t = u["time"].values
        # gaps where there is no solution (no measurement update), as in the seed's figures;
        # the propagated 3-D covariance there as a thin dotted line
        sol = u["solution"].values.astype(bool) if "solution" in u else np.ones(t.size, bool)
        v3, vh = u["pos_3d_3sigma_m"].values, u["pos_h_3sigma_m"].values
        ax.plot(t, np.where(sol, v3, np.nan), lw=1.3, color=_colour(i), label=f"{label}: 3-D")
        ax.plot(t, np.where(sol, vh, np.nan), lw=0.9, ls="--", color=_colour(i),
                label=f"{label}: horizontal")
        if (~sol & np.isfinite(v3)).any():
            ax.plot(t, np.where(sol, np.nan, v3), lw=0.5, ls=":", color=_colour(i),
                    label=f"{label}: propagated, no solution")
        drawn = True
    if not drawn:
        plt.close(fig)
        return None
    for j, (rid, lim) in enumerate(_limits(res, user, ("pos_3d_3sigma_m", "pos_h_3sigma_m"))):
        ax.axhline(lim, color="0.3", lw=0.7, ls=":")
        ax.annotate(f"{rid} {lim:g} m", (0.005, lim), xycoords=("axes fraction", "data"),
                    fontsize=7, va="bottom", color="0.3")
    ax.set_yscale("log")
    ax.set_ylabel("position 3-sigma (m)")
    pnm = sorted({str(d.attrs["process_noise_model"]) for d in res.precision.values()
                  if "process_noise_model" in d.attrs})
    pn = f", kinematic process noise {'/'.join(pnm)}" if pnm else ""
    ax.set_title(f"{user}: position precision, SISE {case}, window w0 (gaps: no solution)\n"
                 f"SISE model {sise_model_text(dict(res.study.sise_cases)[case])}{pn}",
                 fontsize=10)
    _time_axis(ax)
    # below the axes: with five or more architectures an inside legend hides the curves
    n = len(ax.get_legend_handles_labels()[0])
    fig.set_size_inches(10, 4.5 + 0.16 * ((n + 1) // 2))  # room for the legend's rows
    ax.legend(fontsize=7, loc="upper center", bbox_to_anchor=(0.5, -0.12), ncol=2)
    return _save(fig, path)


def plot_sise(res, user: str, path: Path) -> Path | None:
    s = res.summary
    if "sise" not in s.dims or s.sizes["sise"] < 2:
        return None
    stat = res.study.statistic_for(phase_of(res.study, user))
    swept = res.study.sise_swept
    j = list(s["user"].values).index(user)
    fig, ax = plt.subplots(figsize=(8, 4.5), constrained_layout=True)
    if len(swept) == 1 and f"sise_{swept[0]}" in s.coords:  # one numeric SISE key
        x = s[f"sise_{swept[0]}"].values
        xlabel = f"SISE {swept[0]}"
    else:
        x = np.arange(s.sizes["sise"])
        xlabel = "SISE case"
        ax.set_xticks(x, list(s["sise"].values), rotation=30, ha="right", fontsize=7)
    for i, arch in enumerate(s["architecture"].values):
        y = s[f"pos_3d_3sigma_m_{stat}"].values[i, :, 0, j]
        ax.plot(x, y, "o-", color=_colour(i), label=str(s["architecture_label"].values[i]))
    for rid, lim in _limits(res, user, ("pos_3d_3sigma_m",)):
        ax.axhline(lim, color="0.3", lw=0.7, ls=":")
        ax.annotate(f"{rid} {lim:g} m", (0.005, lim), xycoords=("axes fraction", "data"),
                    fontsize=7, va="bottom", color="0.3")
    ax.set_yscale("log")
    ax.set_xlabel(xlabel)
    ax.set_ylabel(f"position 3-D 3-sigma, {stat} (m)")
    ax.set_title(f"{user}: sensitivity to the signal-in-space error (window w0)")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8, loc="upper left")
    return _save(fig, path)


def arch_stems(res) -> dict[str, str]:
    """File-name stems of the architectures, distinct even where names sanitise alike."""
    return unique_stems([a.name for a in res.study.architectures] + list(res.coverage), safe_name)


def coverage_maps(res, arch: str, out: Path) -> dict[str, Path]:
    """Availability maps of one architecture: `lunanav.results.maps` (equirectangular and
    south-polar stereographic, the study's surface users marked)."""
    name = arch_stems(res)[arch]
    cov = res.coverage[arch]
    sites = {u["name"]: Site(u["name"], float(u["lat_deg"]), float(u["lon_deg"]), "study user")
             for u in res.study.users if u["kind"] == "surface"}
    written = {f"coverage_{name}_global": plot_global_map(
        cov, "availability", out / f"coverage_{name}_global.png", sites=sites)}
    if np.any(cov["lat"].values <= -60.0):
        written[f"coverage_{name}_south"] = plot_south_polar_map(
            cov, "availability", out / f"coverage_{name}_south.png", -60.0, sites=sites)
    return written


def plot_study(res) -> dict[str, Path]:
    out = res.out_dir / "plots"
    written: dict[str, Path] = {}
    users = [u["name"] for u in res.study.users]
    stems = unique_stems(users, safe_name)
    for user in users:
        name = stems[user]
        written[f"geometry_{name}"] = plot_geometry(res, user, out / f"geometry_{name}.png")
        if res.precision:
            p = plot_precision(res, user, out / f"precision_{name}.png")
            if p is not None:
                written[f"precision_{name}"] = p
            p = plot_sise(res, user, out / f"sise_{name}.png")
            if p is not None:
                written[f"sise_{name}"] = p
    for arch in res.coverage:
        written.update(coverage_maps(res, arch, out))
    return written
