"""The old import paths of the modules that moved to :mod:`extender.paper`, for one release.

Release 0.2 moved everything that is the paper's (its models, design driver,
experiments, reproduction, results and figures) into :mod:`extender.paper`, so that
``import extender`` loads the toolbox alone. Code written against 0.1 keeps working:
``import extender.design`` (and the other old paths in :data:`MOVED`) gives the new
module itself (the same object, so monkeypatching and ``isinstance`` still work),
with a :class:`DeprecationWarning` that names the new path. The aliases go away in the
next release.
"""

from __future__ import annotations

import importlib
import importlib.abc
import importlib.machinery
import sys
import warnings
from types import ModuleType

__all__ = ["MOVED", "install", "moved_attribute"]

#: Old module path → new module path.
MOVED: dict[str, str] = {
    "extender.models": "extender.paper.models",
    "extender.design": "extender.paper.design",
    "extender.experiments": "extender.paper.experiments",
    "extender.reproduce": "extender.paper.reproduce",
    "extender.results": "extender.paper.results",
    "extender.plots_ident": "extender.paper.plots.ident",
    "extender.plots_experiments": "extender.paper.plots.experiments",
}


def _warn(old: str, new: str, stacklevel: int) -> None:
    warnings.warn(
        f"{old} moved to {new}; import it from there ({old} goes away in the next release)",
        DeprecationWarning,
        stacklevel=stacklevel,
    )


class _AliasFinder(importlib.abc.MetaPathFinder, importlib.abc.Loader):
    """Finds an old path of :data:`MOVED` and loads it as the new module, with a warning."""

    def __init__(self) -> None:
        self._specs: dict[str, importlib.machinery.ModuleSpec | None] = {}

    def find_spec(
        self, fullname: str, path: object = None, target: ModuleType | None = None
    ) -> importlib.machinery.ModuleSpec | None:
        if fullname not in MOVED:
            return None
        return importlib.machinery.ModuleSpec(fullname, self)

    def create_module(self, spec: importlib.machinery.ModuleSpec) -> ModuleType:
        # 3: this frame and _warn's; Python skips the import machinery's own frames
        _warn(spec.name, MOVED[spec.name], 3)
        # the new module itself, bound under the old name too. importlib keeps its
        # __name__ and __package__ but sets its __spec__ to the alias's, which
        # exec_module undoes (relative imports inside it check __spec__.parent)
        module = importlib.import_module(MOVED[spec.name])
        self._specs[module.__name__] = module.__spec__
        return module

    def exec_module(self, module: ModuleType) -> None:
        """Nothing to run (the new module is imported): give it back its own spec."""
        module.__spec__ = self._specs[module.__name__]


def moved_attribute(module: str, name: str, new_module: str) -> object:
    """``module.name``, which moved to ``new_module.name``: warn, then return it."""
    # 4: _warn, this function, the module's __getattr__, then the caller's line
    _warn(f"{module}.{name}", f"{new_module}.{name}", 4)
    return getattr(importlib.import_module(new_module), name)


def install() -> None:
    """Put the alias finder on ``sys.meta_path`` (once)."""
    if not any(isinstance(f, _AliasFinder) for f in sys.meta_path):
        sys.meta_path.append(_AliasFinder())
