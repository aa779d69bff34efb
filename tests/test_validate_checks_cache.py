"""The trajectory-file check of `lunanav.scenario.checks` parses a file once per process for the
same user, file contents (mtime, size), frame and time span: a trade study validates every
architecture's scenario with the same files. The results are the same as without the cache:
a file changed after a passing check is parsed and refused again, and a failing file is refused
every time."""

from __future__ import annotations

import os

import pytest

from lunanav.core.errors import DataFileError
from lunanav.orbits import users
from lunanav.scenario import checks
from lunanav.scenario.load import validate_scenario_dict

HEADER = "time,x_m,y_m,z_m,vx_mps,vy_mps,vz_mps\n"
COVERS_1H = (HEADER + "2026-06-11T14:59:00 UTC,1837400,0,0,0,1633,0\n"
             "2026-06-11T16:01:00 UTC,1837000,20000,0,0,1633,0\n")
COVERS_10MIN = (HEADER + "2026-06-11T15:00:00 UTC,1837400,0,0,0,1633,0\n"
                "2026-06-11T15:10:00 UTC,1837000,20000,0,0,1633,0\n")


def _scenario(base: dict) -> dict:
    user = {"name": "d", "kind": "trajectory", "file": "traj.csv", "frame": "MOON_ICRF"}
    return {**base, "users": [user]}


@pytest.fixture
def base():
    return {"scenario": {"name": "t", "start": "2026-06-11T15:00:00 UTC", "duration_s": 3600.0,
                         "step_s": 60.0},
            "constellation": {"preset": "lcns-5"}}


@pytest.fixture
def parses(monkeypatch):
    """Count the trajectory-file parses of the check."""
    calls = []
    real = users.trajectory_user_from_file

    def counted(*args, **kwargs):
        calls.append(args[1])
        return real(*args, **kwargs)

    monkeypatch.setattr(users, "trajectory_user_from_file", counted)
    monkeypatch.setattr(checks, "_TRAJECTORY_CHECKED", set())
    return calls


def test_a_passing_file_is_parsed_once_for_the_same_span(tmp_path, base, parses):
    (tmp_path / "traj.csv").write_text(COVERS_1H, encoding="utf-8")
    for _ in range(3):
        validate_scenario_dict(_scenario(base), file="case.toml", base_dir=tmp_path)
    assert len(parses) == 1
    longer = {**base, "scenario": {**base["scenario"], "duration_s": 1800.0}}
    validate_scenario_dict(_scenario(longer), file="case.toml", base_dir=tmp_path)
    assert len(parses) == 2  # another span: checked again


def test_a_changed_file_is_checked_again_and_refused(tmp_path, base, parses):
    csv = tmp_path / "traj.csv"
    csv.write_text(COVERS_1H, encoding="utf-8")
    validate_scenario_dict(_scenario(base), file="case.toml", base_dir=tmp_path)
    csv.write_text(COVERS_10MIN, encoding="utf-8")
    st = csv.stat()
    os.utime(csv, ns=(st.st_atime_ns, st.st_mtime_ns + 1_000_000))  # a new mtime even if fast
    with pytest.raises(DataFileError) as info:  # the grid runs 1 h, the file now 10 min
        validate_scenario_dict(_scenario(base), file="case.toml", base_dir=tmp_path)
    assert "outside the trajectory's span" in str(info.value) and "traj.csv" in str(info.value)


def test_a_failing_file_is_refused_every_time(tmp_path, base, parses):
    (tmp_path / "traj.csv").write_text(COVERS_10MIN, encoding="utf-8")
    messages = set()
    for _ in range(2):
        with pytest.raises(DataFileError) as info:
            validate_scenario_dict(_scenario(base), file="case.toml", base_dir=tmp_path)
        messages.add(str(info.value))
    assert len(parses) == 2 and len(messages) == 1
