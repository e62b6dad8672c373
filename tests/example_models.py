"""Models of the examples, loaded as the tests need them (examples/ is not a package)."""

from __future__ import annotations

import importlib.util
from pathlib import Path

from extender import uncertain as U

ROOT = Path(__file__).resolve().parents[1]


def own_plant() -> U.UncertainPlant:
    """The generalized plant of examples/own_plant.py (inputs r, n, u; outputs e_p, e_u, y)."""
    spec = importlib.util.spec_from_file_location("own_plant", ROOT / "examples" / "own_plant.py")
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod.model()  # type: ignore[no-any-return]
