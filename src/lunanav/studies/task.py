"""Tasks of a sweep: a module-level function and a small JSON-able spec, and their ids.

    id = sha256(canonical JSON of {"fn": "module:qualname", "spec": spec})[:20]

so the same task in a later run, on another machine or scheduler, has the same id, and a
changed spec has a new one (see :mod:`lunanav.studies.sweeps`).
"""

from __future__ import annotations

import hashlib
import json
from collections import OrderedDict
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from importlib import import_module
from pathlib import Path
from typing import Any

import numpy as np

from lunanav.core.errors import LunanavError


class SweepError(LunanavError):
    """Tasks of a sweep failed (the finished ones are kept in the store), or a bad option."""


def _plain(value: Any) -> Any:
    """numpy scalars/arrays and tuples -> plain JSON types (for canonical JSON)."""
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, Path):
        return str(value)
    raise TypeError(f"task specs must be JSON-able; got {type(value).__name__}")


def canonical_json(obj: Any) -> str:
    """Sorted keys, no spaces, floats as repr (exact round trip); NaN allowed."""
    return json.dumps(obj, sort_keys=True, separators=(",", ":"), default=_plain,
                      ensure_ascii=True, allow_nan=True)


def function_path(fn: Callable) -> str:
    """'module:qualname' of a module-level function (what workers import)."""
    module, qual = getattr(fn, "__module__", None), getattr(fn, "__qualname__", "")
    if not module or "<" in qual or module == "__main__":
        raise SweepError(
            f"task functions must be importable module-level functions, got {module}:{qual} "
            "(no lambdas, nested functions or __main__)")
    return f"{module}:{qual}"


def resolve_function(path: str) -> Callable:
    module, _, qual = path.partition(":")
    obj: Any = import_module(module)
    for part in qual.split("."):
        obj = getattr(obj, part)
    return obj


def inputs_sha256(fn_path: str, spec: Mapping) -> str:
    """sha256 (hex) of the canonical JSON of function and spec: what a task computes from."""
    return hashlib.sha256(canonical_json({"fn": fn_path, "spec": spec}).encode()).hexdigest()


def task_id(fn_path: str, spec: Mapping) -> str:
    return inputs_sha256(fn_path, spec)[:20]


@dataclass(frozen=True)
class Task:
    """One unit of work: `fn(spec)`. `spec_json` is the canonical JSON the function gets
    (parsed), so serial and distributed runs see exactly the same plain-typed input."""

    fn_path: str
    spec_json: str
    label: str = ""
    id: str = field(default="", compare=False)

    @property
    def spec(self) -> dict:
        return json.loads(self.spec_json)

    @property
    def inputs_sha256(self) -> str:
        return inputs_sha256(self.fn_path, self.spec)


def make_task(fn: Callable, spec: Mapping, label: str = "") -> Task:
    path = function_path(fn)
    spec_json = canonical_json(spec)
    tid = task_id(path, json.loads(spec_json))
    return Task(path, spec_json, label or tid, tid)


class TaskCache:
    """Per-process LRU cache of what the tasks of one sweep share (a worker runs many tasks
    of one study or grid), keyed by the canonical JSON of the inputs that decide the value."""

    def __init__(self, size: int):
        self.size = size
        self._items: OrderedDict[str, Any] = OrderedDict()

    def get(self, key: Any, compute: Callable[[], Any]) -> Any:
        """The value cached under `key`, or `compute()` stored under it (the least recently
        used value beyond `size` dropped)."""
        k = canonical_json(key)
        if k in self._items:
            self._items.move_to_end(k)
            return self._items[k]
        value = self._items[k] = compute()
        while len(self._items) > self.size:
            self._items.popitem(last=False)
        return value
