"""`lunanav validate`: check a scenario or trade-study file as the run would, without running.

`validate(scenario, max_memory_gb)` returns the 'ok' line or raises the one `LunanavError`
that says what is wrong. Light on purpose: it imports typer and rich nowhere, so that
`lunanav.cli.main` can run `lunanav validate NAME [--max-memory-gb X]` without building the
command line (`quick_args`); any other form goes through typer (`lunanav.cli.app`).
"""

from __future__ import annotations

import re
from pathlib import Path

# a plain decimal number, which typer's float option reads as float() does (anything else,
# "nan", "1_0", " 5", goes to typer, which accepts or refuses it as it always has)
_NUMBER = re.compile(r"[+-]?(\d+\.?\d*|\.\d+)([eE][+-]?\d+)?")


def quick_args(args: list[str]) -> tuple[str, float | None] | None:
    """(scenario, max_memory_gb) for `validate SCENARIO [--max-memory-gb X]` written plainly (a
    scenario not starting with '-', X a float); None for anything else (help, other options,
    a bad number: typer parses and reports those)."""
    if len(args) < 2 or args[0] != "validate" or args[1].startswith("-"):
        return None
    rest = args[2:]
    if not rest:
        return args[1], None
    if len(rest) == 1 and rest[0].startswith("--max-memory-gb="):
        rest = ["--max-memory-gb", rest[0].split("=", 1)[1]]
    if len(rest) != 2 or rest[0] != "--max-memory-gb" or not _NUMBER.fullmatch(rest[1]):
        return None
    return args[1], float(rest[1])


def _is_bundled_study(name: str) -> bool:
    # the trade-study loader imports the trade machinery (xarray): only for a study
    from lunanav.studies.trade.load import bundled_studies

    return name in bundled_studies()


def validate(scenario: str, max_memory_gb: float | None) -> str:
    """The 'ok: ...' line of a valid scenario or study file (a path or a bundled name)."""
    from lunanav.scenario.load import (
        bundled_scenarios,
        load_scenario,
        read_toml,
        validate_scenario_dict,
    )
    from lunanav.scenario.preflight import check_scenario, check_study

    path = Path(scenario)
    # parsed once (a large file was parsed three times)
    parsed = read_toml(path) if path.suffix == ".toml" and path.is_file() else None
    if parsed is not None:  # a file (a bundled name has no .toml suffix)
        is_study = "study" in parsed[1] and "scenario" not in parsed[1]
    else:
        is_study = scenario not in bundled_scenarios() and _is_bundled_study(scenario)
    if is_study:
        # the trade-study model imports the trade machinery (xarray): only for a study
        from lunanav.studies.trade.load import load_study, study_from_dict

        study = (study_from_dict(parsed[1], file=str(path), base_dir=path.parent,
                                 text=parsed[0]) if parsed is not None else load_study(scenario))
        check_study(study, max_memory_gb)
        t = study.model.time
        return (f"ok: {study.source}: trade study '{study.name}', "
                f"{len(study.architectures)} architecture(s), {len(study.users)} user(s), "
                f"{t.duration_s:g} s at {t.step_s:g} s")
    loaded = (validate_scenario_dict(parsed[1], file=str(path), base_dir=path.parent,
                                     text=parsed[0]) if parsed is not None
              else load_scenario(scenario))
    check_scenario(loaded, max_memory_gb)
    m = loaded.model
    return (f"ok: {loaded.source}: '{m.scenario.name}', {len(m.users)} user(s), "
            f"{m.scenario.duration_s:g} s at {m.scenario.step_s:g} s")
