"""Test helpers: a fresh typer app carrying one module's subcommands, as the real CLI does;
a short scenario whose one user flies a trajectory file (`{file}`)."""

from __future__ import annotations

import typer


def app_with(register) -> typer.Typer:
    """A typer group with only `register`'s commands (invoked by name, like `lunanav X`)."""
    app = typer.Typer(add_completion=False, pretty_exceptions_enable=False)

    @app.callback()
    def _root() -> None:  # a group, so the command is invoked by name as in the real CLI
        pass

    register(app)
    return app


# 10 min of LCNS-5 seen by one trajectory user; replace {file} with the trajectory's path
TRAJECTORY_SCENARIO = """
[scenario]
name = "t"
start = "2026-06-11T15:00:00 UTC"
duration_s = 600
step_s = 60

[constellation]
preset = "lcns-5"

[payload]
eirp_dbw = 11.5
beam_half_angle_deg = 30.0
frequency_hz = 2.491e9
chip_rate_hz = 10.23e6

[receiver]
noise_figure_db = 1.0
antenna_noise_temperature_k = 150.0
tracking_threshold_dbhz = 30.0
acquisition_threshold_dbhz = 30.0

[[users]]
name = "lander"
kind = "trajectory"
file = "{file}"
frame = "MOON_ICRF"
"""
