"""Issue 11 sections 2-3, held-out style probes (bench/probe_campaign.py): defects found by the
hostile/careless-user campaign, each refused with exit code 2 and one line naming the file and
the key (or option), never a traceback, a hang or an allocation."""

from __future__ import annotations

import os

import pytest
from typer.testing import CliRunner

from lunanav.cli import app
from lunanav.scenario import MAX_FILE_BYTES

runner = CliRunner()


def cli(*args: str):
    res = runner.invoke(app, [str(a) for a in args])
    assert res.exception is None or isinstance(res.exception, SystemExit), res.exception
    return res.exit_code, res.output


def assert_one_line_error(rc: int, out: str, *words: str) -> str:
    lines = out.strip().splitlines()
    assert rc == 2, out
    assert len(lines) == 1 and lines[0].startswith("error: "), out
    for w in words:
        assert w in lines[0], (w, out)
    return lines[0]


# A FIFO blocked `validate` forever (read_text waits for a writer); /dev/zero raised
# MemoryError (a traceback) after reading gigabytes. Regular files only, of bounded size.
@pytest.mark.parametrize("command", [["validate"], ["run", "-o", "OUT"], ["propagate", "-o", "OUT"]])
def test_fifo_and_device_refused_without_reading(tmp_path, command):
    fifo = tmp_path / "s.toml"
    os.mkfifo(fifo)
    for f in (fifo, "/dev/zero"):
        args = [command[0], f] + [str(tmp_path / "o") if a == "OUT" else a for a in command[1:]]
        assert_one_line_error(*cli(*args), str(f), "not a regular file")


def test_oversized_file_refused_from_its_size(tmp_path):
    big = tmp_path / "big.toml"
    with open(big, "wb") as fh:  # sparse: no disk, and never read
        fh.truncate(MAX_FILE_BYTES + 1)
    line = assert_one_line_error(*cli("validate", big), "big.toml", f"{MAX_FILE_BYTES:,}")
    assert "too large" in line
