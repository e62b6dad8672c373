"""The installed package's version, in a module of its own so that any layer can read it
without importing the package facade (``extender/__init__``), which imports everything."""

from __future__ import annotations

from importlib.metadata import PackageNotFoundError, version

try:
    __version__ = version("extender")
except PackageNotFoundError:  # pragma: no cover - running from a source tree
    __version__ = "0.0.0"

__all__ = ["__version__"]
