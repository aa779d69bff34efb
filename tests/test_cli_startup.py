"""The command line starts without the numeric stack: `lunanav --help` and `lunanav validate`
import neither numba, xarray, matplotlib, scipy, spiceypy nor dask (checked in sys.modules at
exit, not timed: a test on wall time would depend on the machine's load), and the literal
option defaults of `lunanav.cli.defaults` equal the physics defaults they stand for.

Issue 15 (start-up): a plain `lunanav validate` builds no typer app and imports no other
command's module, and no erfa for a scenario without Earth stations; its output and exit code
equal the typer command's; a command imports only its own command-group module; every CLI
module is light at import."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
from cli_probe import probe_env as _env
from cli_probe import run_cli_probe, top_level

import lunanav

HEAVY = ("numba", "xarray", "matplotlib", "scipy", "spiceypy", "dask", "distributed", "netCDF4",
         "astropy")
SRC = Path(lunanav.__file__).resolve().parents[1]
def _probe(*args: str) -> tuple[int, set[str], set[str], str]:
    """(exit code, top-level packages, lunanav modules, stdout) of `lunanav ARGS`."""
    res, modules = run_cli_probe(*args)
    return (res.returncode, top_level(modules), {m for m in modules if m.startswith("lunanav")},
            res.stdout)


def _modules_after(*args: str) -> tuple[int, set[str], str]:
    code, modules, _, out = _probe(*args)
    return code, modules, out


@pytest.mark.parametrize("args", [("--help",), ("trajectory", "descent", "--help"),
                                  ("validate", "lcns-south-pole")])
def test_fast_commands_import_no_numeric_stack(args):
    code, modules, out = _modules_after(*args)
    assert code == 0, out
    assert not modules & set(HEAVY), sorted(modules & set(HEAVY))
    if args[0] == "validate":
        assert out.startswith("ok: ")


def test_import_lunanav_is_cheap_and_the_api_is_lazy():
    code = ("import sys, lunanav; assert 'numpy' not in sys.modules; "
            "f = lunanav.run; assert 'lunanav.api' in sys.modules; print(f.__module__)")
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         env={**os.environ, "PYTHONPATH": str(SRC)}, timeout=300)
    assert res.returncode == 0 and res.stdout.strip() == "lunanav.api", res.stderr


def test_literal_defaults_equal_the_physics_defaults():
    from dataclasses import asdict

    from lunanav.cli import defaults as D
    from lunanav.orbits.trajectories import braking as b
    from lunanav.orbits.trajectories.descent import LanderParameters
    from lunanav.scenario import preflight
    from lunanav.studies.optimise_inputs import DEFAULT_FREE
    from lunanav.studies.trajectory_products.braking import BRAKING_IGNITION_UTC
    from lunanav.studies.trajectory_products.descent import DESCENT_TOUCHDOWN_UTC

    assert (D.BRAKING_THRUST_N, D.BRAKING_ISP_S, D.BRAKING_MASS_KG, D.BRAKING_SPEED_MPS,
            D.BRAKING_STOP_SPEED_MPS, D.BRAKING_FUEL_FRACTION_CAP) == (
        b.SEED_THRUST_N, b.SEED_ISP_S, b.SEED_MASS_KG, b.SEED_SPEED_MPS,
        b.SEED_STOP_SPEED_MPS, b.SEED_FUEL_FRACTION_CAP)
    assert D.BRAKING_ALTITUDE_KM == b.SEED_ALTITUDE_M / 1e3
    assert D.BRAKING_IGNITION_UTC == BRAKING_IGNITION_UTC
    assert D.DESCENT_TOUCHDOWN_UTC == DESCENT_TOUCHDOWN_UTC
    lander = asdict(LanderParameters())
    in_km = {"orbit_altitude_m": "ORBIT_ALTITUDE_KM",
             "periselene_altitude_m": "PERISELENE_ALTITUDE_KM"}
    for name, value in lander.items():
        if name in in_km:
            assert getattr(D, "LANDER_" + in_km[name]) == value / 1e3, name
        else:
            assert getattr(D, "LANDER_" + name.upper()) == value, name
    assert D.MAX_NRHO_DAYS == preflight.MAX_NRHO_DAYS
    assert D.MAX_REVOLUTIONS == preflight.MAX_REVOLUTIONS
    assert D.OPTIMISE_FREE == DEFAULT_FREE


COMMAND_MODULES = {"lunanav.cli." + m for m in
                   ("run", "coverage", "dynamics", "optimise", "trade", "trajectory", "timescales")}


def test_validate_runs_without_typer_other_commands_or_erfa():
    """The quick path: no typer, no rich, no app, no command-group module; a scenario without
    Earth stations or trajectory files imports no erfa and no OEM reader."""
    code, modules, lunanav_modules, out = _probe("validate", "lcns-south-pole")
    assert code == 0 and out.startswith("ok: "), out
    assert not modules & {"typer", "rich", "erfa", "numba", "scipy", "xarray"}, sorted(modules)
    assert not lunanav_modules & (COMMAND_MODULES | {"lunanav.cli.app"}), sorted(lunanav_modules)
    assert "lunanav.orbits.oem" not in lunanav_modules
    assert "lunanav.geometry.groundstations" not in lunanav_modules


@pytest.mark.parametrize("command, module", [("run", "run"), ("coverage", "coverage"),
                                             ("trade", "trade"), ("propagate", "dynamics")])
def test_a_command_imports_only_its_own_command_module(command, module):
    code, modules, lunanav_modules, out = _probe(command, "--help")
    assert code == 0, out
    assert lunanav_modules & COMMAND_MODULES == {f"lunanav.cli.{module}"}, sorted(lunanav_modules)
    assert not modules & set(HEAVY), sorted(modules & set(HEAVY))


APP_PROBE = """
import sys
from lunanav.cli.app import run_app
run_app(sys.argv[1:])
"""
ENTRY = "from lunanav.cli.main import main; main()"


@pytest.mark.parametrize("args", [
    ("lcns-south-pole",), ("no-such-scenario",), ("lcns-vs-walker24",),
    ("lcns-south-pole", "--max-memory-gb", "1e-9"), ("lcns-south-pole", "--max-memory-gb=0.5"),
    ("{bad}",), ("{missing}",)])
def test_quick_validate_prints_what_the_typer_command_prints(args, tmp_path):
    """Same stdout, stderr and exit code from the quick path (`main`) as from the typer app."""
    bad = tmp_path / "bad.toml"
    bad.write_text("[scenario]\nname = 3\n", encoding="utf-8")
    args = [a.format(bad=bad, missing=tmp_path / "missing.toml") for a in args]
    results = [subprocess.run([sys.executable, "-c", code, "validate", *args],
                              capture_output=True, text=True, env=_env(), timeout=300)
               for code in (ENTRY, APP_PROBE)]
    quick, app = ((r.returncode, r.stdout, r.stderr) for r in results)
    assert quick == app
    assert quick[0] in (0, 2) and (quick[1].startswith("ok: ") or quick[2].startswith("error: "))


def test_quick_args_takes_only_the_plain_forms():
    from lunanav.cli.validate import quick_args

    assert quick_args(["validate", "x.toml"]) == ("x.toml", None)
    assert quick_args(["validate", "x", "--max-memory-gb", "2.5"]) == ("x", 2.5)
    assert quick_args(["validate", "x", "--max-memory-gb=1e-3"]) == ("x", 1e-3)
    for typer_parses in (["validate"], ["validate", "--help"], ["validate", "x", "--help"],
                         ["validate", "x", "--max-memory-gb"], ["run", "x"], [],
                         ["validate", "x", "--max-memory-gb", "abc"],
                         ["validate", "x", "--max-memory-gb", "nan"],
                         ["validate", "x", "--max-memory-gb", "1_0"],
                         ["validate", "x", "y"]):
        assert quick_args(typer_parses) is None, typer_parses


def test_lazy_command_table_matches_the_modules():
    """Every command the modules register is in the lazy table, in the order `--help` lists
    (typer: commands before groups), and the app builds each of them."""
    import importlib

    import typer

    from lunanav.cli.app import app

    commands, groups = [], []
    for module in dict.fromkeys(app.info.cls.lazy.values()):
        sub = typer.Typer()
        importlib.import_module(f"lunanav.cli.{module}").register(sub)
        commands += [c.name for c in sub.registered_commands]
        groups += [g.name for g in sub.registered_groups]
    assert list(app.info.cls.lazy) == commands + groups
    group = typer.main.get_group(app)
    assert group.list_commands(None) == ["scenarios", "validate", *commands, *groups]
    assert all(group.get_command(None, name) is not None for name in commands + groups)


@pytest.mark.parametrize("module", ["main", "app", "common", "output", "validate",
                                    "lazy_commands", "chunk_options", "defaults",
                                    *(m.rsplit(".", 1)[1] for m in sorted(COMMAND_MODULES))])
def test_cli_modules_are_light_at_import(module):
    code = (f"import sys, lunanav.cli.{module}; "
            "print(sorted({m.split('.')[0] for m in sys.modules}))")
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         env=_env(), timeout=300)
    assert res.returncode == 0, res.stderr
    loaded = set(json.loads(res.stdout.replace("'", '"')))
    assert not loaded & {*HEAVY, "numpy", "pydantic"}, sorted(loaded & {*HEAVY, "numpy"})

