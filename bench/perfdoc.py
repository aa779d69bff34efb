"""Shared by the benchmarks: write one benchmark's section of docs/performance.md.

Each benchmark owns the text between its `<!-- NAME:start -->` and `<!-- NAME:end -->`
markers; the section is replaced in place, or appended when the markers are absent.
"""

from __future__ import annotations

import datetime as dt
import os
import platform
from pathlib import Path

PERFORMANCE_MD = Path(__file__).resolve().parents[1] / "docs" / "performance.md"


def write_section(start: str, end: str, section: str, path: Path = PERFORMANCE_MD) -> Path:
    """Put `section` (which begins with `start` and ends with `end`) into the document."""
    doc = path.read_text(encoding="utf-8") if path.exists() else "# Performance\n"
    if start in doc and end in doc:
        head, rest = doc.split(start, 1)
        doc = head + section + rest.split(end, 1)[1]
    else:
        doc = doc.rstrip("\n") + "\n\n" + section + "\n"
    path.write_text(doc, encoding="utf-8")
    print(f"updated {path}")
    return path


def machine_header(script: str, args: list[str], load_at_start: float) -> str:
    """The first line of a section: date, machine, load average at the start and now, numpy
    and numba versions, and the command that wrote it."""
    import numba
    import numpy as np

    return (f"{dt.date.today().isoformat()}, {platform.machine()}, {os.cpu_count()} cores, "
            f"load average {load_at_start:.1f} at the start, {os.getloadavg()[0]:.1f} at the "
            f"end, numpy {np.__version__}, numba {numba.__version__}. Command: "
            f"`.venv/bin/python bench/{script} {' '.join(args)}`.")
