"""matplotlib for the figure modules, imported on first use (Agg backend).

    from lunanav.results.mpl import mcolors, mdates, plt, mticker

Each name is a proxy for the matplotlib module of that name: its first attribute access
imports matplotlib, selects the Agg backend and imports the module; later accesses go to the
module. So importing a figure module costs nothing (matplotlib.pyplot alone is 0.3-0.5 s of a
command's start-up, docs/performance.md), and `--no-plots` runs import no matplotlib.
"""

from __future__ import annotations

import sys
from types import ModuleType

_AGG_SELECTED = []  # non-empty once the first proxy has selected the Agg backend


def _load(name: str) -> ModuleType:
    import matplotlib  # lazy: only when a figure is drawn (see module doc)

    if not _AGG_SELECTED:  # once, as the figure modules' `matplotlib.use("Agg")` at import did
        matplotlib.use("Agg")
        _AGG_SELECTED.append(True)
    import matplotlib.colors  # noqa: F401  # lazy, as above
    import matplotlib.dates  # noqa: F401  # lazy, as above
    import matplotlib.pyplot  # noqa: F401  # lazy, as above
    import matplotlib.ticker  # noqa: F401  # lazy, as above

    return sys.modules[name]


class LazyModule:
    """Attribute access forwarded to the module `name`, imported on the first access."""

    __slots__ = ("_name", "_module")

    def __init__(self, name: str):
        self._name = name
        self._module: ModuleType | None = None

    def __getattr__(self, attr: str):
        module = self._module
        if module is None:
            module = self._module = _load(self._name)
        return getattr(module, attr)

    def __repr__(self) -> str:
        state = "imported" if self._module is not None else "not imported yet"
        return f"<lazy module {self._name} ({state})>"


plt = LazyModule("matplotlib.pyplot")
mdates = LazyModule("matplotlib.dates")
mcolors = LazyModule("matplotlib.colors")
mticker = LazyModule("matplotlib.ticker")
