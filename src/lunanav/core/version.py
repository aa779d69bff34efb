"""The package version (one place; `lunanav.__version__` re-exports it), and the identity of the
code itself, so results stored by one build are not reused by another."""

from __future__ import annotations

import hashlib
from functools import lru_cache
from pathlib import Path

__version__ = "0.1.0"

_PACKAGE_DIR = Path(__file__).resolve().parent.parent


@lru_cache(maxsize=1)
def code_sha256() -> str:
    """sha256 over the package's Python sources (relative path and bytes of every ``*.py``
    under ``lunanav/``, in sorted order): equal only for the same code, whatever the version
    string says. About 5 ms, once per process."""
    digest = hashlib.sha256()
    for path in sorted(_PACKAGE_DIR.rglob("*.py")):
        digest.update(path.relative_to(_PACKAGE_DIR).as_posix().encode() + b"\0")
        digest.update(path.read_bytes() + b"\0")
    return digest.hexdigest()


def code_identity() -> str:
    """``lunanav <version> (code <first 12 hex of code_sha256>)``: what a stored result names
    as the code that computed it."""
    return f"lunanav {__version__} (code {code_sha256()[:12]})"
