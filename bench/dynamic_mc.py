"""Monte Carlo of the scenario-level dynamic filter on the bundled scenarios.

For each bundled scenario with dynamic users (single spacecraft; a crosslinked pair is not
run), `lunanav run`'s Monte Carlo (`lunanav.dynamic_montecarlo`, the actual orbit EKF on
measurements simulated from every source the user has) with N runs: prints per user the 6-D
orbit NEES run average with the filter's own and with the reported (consider) covariance, the
3-D position NEES, their chi-square bounds and share of epochs inside, the NIS share inside,
and RMS / reported sigma for the 3-D position and the clock. Numbers for docs/validation.md.

Run:  .venv/bin/python bench/dynamic_mc.py [SCENARIO ...] [--runs N]
(default: ground-od-llo-quiet ground-od-llo-noisy lcns-llo-dynamic weak-gnss-llo
weak-gnss-nrho, 20 runs; about 10 min on 2 cores).
"""

from __future__ import annotations

import sys
import time

from lunanav.pipeline import run_scenario
from lunanav.scenario import bundled_scenarios, read_toml, validate_scenario_dict

DEFAULT = ("ground-od-llo-quiet", "ground-od-llo-noisy", "lcns-llo-dynamic", "weak-gnss-llo",
           "weak-gnss-nrho")


def main(argv: list[str]) -> None:
    runs = 20
    if "--runs" in argv:
        i = argv.index("--runs")
        runs = int(argv[i + 1])
        argv = argv[:i] + argv[i + 2:]
    names = argv or list(DEFAULT)
    print(f"| scenario | user | sources | batch s | NEES 6-D own / reported [bounds] | inside "
          f"own / reported | NEES pos [bounds], inside | NIS inside | RMS/sigma pos 3-D | "
          f"RMS/sigma clock | s |")
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    for name in names:
        path = bundled_scenarios()[name]
        data = read_toml(path)[1]
        data["filter"]["monte_carlo_runs"] = runs
        loaded = validate_scenario_dict(data, file=str(path), base_dir=path.parent)
        t0 = time.perf_counter()
        res = run_scenario(loaded)
        secs = time.perf_counter() - t0
        sources = dict(zip(res.precision.user.values, res.precision.sources.values))
        for r in res.monte_carlo_rows:
            if r["status"] != "ok":
                print(f"| {name} | {r['user']} | {sources.get(r['user'], '')} | | "
                      f"{r['status']} | | | | | | |")
                continue
            print(f"| {name} | {r['user']} | {sources[r['user']]} | {r['batch_init_s']:g} | "
                  f"{r['nees_mean']:.1f} / "
                  f"{r['nees_consider_mean']:.1f} [{r['nees_bound_lo']:.2f}, "
                  f"{r['nees_bound_hi']:.2f}] | {r['nees_fraction_inside']:.0%} / "
                  f"{r['nees_consider_fraction_inside']:.0%} | "
                  f"{r.get('nees_pos_mean', float('nan')):.2f} "
                  f"[{r.get('nees_pos_bound_lo', float('nan')):.2f}, "
                  f"{r.get('nees_pos_bound_hi', float('nan')):.2f}], "
                  f"{r.get('nees_pos_fraction_inside', float('nan')):.0%} | "
                  f"{r['nis_fraction_inside']:.0%} | {r['rms_over_sigma_pos_3d']:.2f} | "
                  f"{r['rms_over_sigma_clock']:.2f} | {secs:.0f} |", flush=True)


if __name__ == "__main__":
    main(sys.argv[1:])
