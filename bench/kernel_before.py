"""The coverage kernel and fused kernel of an earlier commit, importable next to today's.

`load(rev)` writes `git show REV:src/lunanav/signal/coverage_kernel.py` and `coverage_fused.py`
into a cache folder under the names `before_coverage_kernel_<rev>` / `before_coverage_fused_<rev>`
(the fused module's import of the kernel rewritten to the old copy; everything else, e.g. the
statistics, is today's package) and imports them, so a bench can time the kernel before and
after its change interleaved in one process (bench_coverage_fused.py --before REV).
"""

from __future__ import annotations

import importlib
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
CACHE = Path.home() / ".cache" / "lunanav-bench-before"


def load(rev: str):
    """(kernel module, fused module) of commit `rev`."""
    sha = subprocess.run(["git", "rev-parse", "--short=10", rev], cwd=ROOT, check=True,
                         capture_output=True, text=True).stdout.strip()
    CACHE.mkdir(parents=True, exist_ok=True)
    kname, fname = f"before_coverage_kernel_{sha}", f"before_coverage_fused_{sha}"
    for name, path in ((kname, "coverage_kernel.py"), (fname, "coverage_fused.py")):
        text = subprocess.run(["git", "show", f"{sha}:src/lunanav/signal/{path}"], cwd=ROOT,
                              check=True, capture_output=True, text=True).stdout
        text = text.replace("from lunanav.signal.coverage_kernel import",
                            f"from {kname} import")
        target = CACHE / f"{name}.py"
        if not target.exists() or target.read_text() != text:
            target.write_text(text)
    if str(CACHE) not in sys.path:
        sys.path.insert(0, str(CACHE))
    return importlib.import_module(kname), importlib.import_module(fname)
