"""extender: robust, force-sensorless control of human power extenders.

Design (mu-synthesis, in Python) -> controller file -> 1 kHz runtime (Rust).
"""

from __future__ import annotations

from importlib.metadata import PackageNotFoundError, version

from . import ident, robust, uncertain
from ._core import (
    Controller,
    ControllerFileError,
    ExtenderError,
    ForceEstimator,
    LoopMismatchError,
    LtiPlant,
    PlantFileError,
    PotterRls,
    simulate_link,
)
from .export import discretize, export_controller, export_plant, load_controller, load_plant
from .models import ExtenderProblem
from .simulate import LtiSimResult, SimResult, simulate
from .sweeps import sweep

try:
    __version__ = version("extender")
except PackageNotFoundError:  # pragma: no cover - running from a source tree
    __version__ = "0.0.0"

__all__ = [
    "Controller",
    "ControllerFileError",
    "ExtenderError",
    "ExtenderProblem",
    "ForceEstimator",
    "LoopMismatchError",
    "LtiPlant",
    "LtiSimResult",
    "PlantFileError",
    "PotterRls",
    "SimResult",
    "__version__",
    "discretize",
    "export_controller",
    "export_plant",
    "ident",
    "load_controller",
    "load_plant",
    "robust",
    "simulate",
    "simulate_link",
    "sweep",
    "uncertain",
]
