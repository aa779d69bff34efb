"""`lunanav ARGS` in a fresh interpreter, and every module it had imported when it exited: the
one probe of the start-up tests (test_cli_startup, test_lazy_imports, test_coverage_outputs),
which check sys.modules rather than time (a timed test would depend on the machine's load)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import lunanav

SRC = Path(lunanav.__file__).resolve().parents[1]
# runs the command line as `lunanav ARGS` would, then prints the modules loaded
PROBE = """
import json, sys
from lunanav.cli.main import main
try:
    main(sys.argv[1:])
except SystemExit as exc:
    code = exc.code
print("MODULES=" + json.dumps(sorted(sys.modules)), file=sys.stderr)
sys.exit(code)
"""


def probe_env() -> dict:
    """This environment with the tested sources first on the path, Agg, a fixed width."""
    return {**os.environ, "PYTHONPATH": str(SRC) + os.pathsep + os.environ.get("PYTHONPATH", ""),
            "MPLBACKEND": "Agg", "COLUMNS": "100"}


def run_cli_probe(*args: str, timeout: float = 300) -> tuple[subprocess.CompletedProcess,
                                                                 set[str]]:
    """(the finished `lunanav ARGS`, the names of every module in its sys.modules at exit)."""
    res = subprocess.run([sys.executable, "-c", PROBE, *args], capture_output=True, text=True,
                         env=probe_env(), timeout=timeout)
    line = next(ln for ln in res.stderr.splitlines() if ln.startswith("MODULES="))
    return res, set(json.loads(line[len("MODULES="):]))


def top_level(modules: set[str]) -> set[str]:
    """The top-level packages of a set of module names."""
    return {m.split(".")[0] for m in modules}
