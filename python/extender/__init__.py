"""extender: robust, force-sensorless control of human power extenders.

Design (mu-synthesis, in Python) -> controller file -> 1 kHz runtime (Rust).

``import extender`` loads the toolbox alone: the robust-control tools
(:mod:`extender.robust`, :mod:`extender.uncertain`), export and the controller and plant
files, identification, and the runtime's simulation. The paper's models, design,
experiments and reproduction live in :mod:`extender.paper` (docs/architecture.md).
"""

from __future__ import annotations

from . import _moved, arm, ident, robust, uncertain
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
from ._version import __version__
from .arm.design import ArmDesign, PoseDesign, design_arm
from .arm.schedule import CellCheck, ScheduleCheck, verify_schedule
from .arm.switching import (
    DwellCertificate,
    PairSwitching,
    SwitchingCheck,
    dwell_certificate,
    hysteresis_dwell,
    verify_switching,
)
from .arm_experiments import arm_experiments, run_arm
from .export import (
    ControllerPoleWarning,
    discretize,
    export_controller,
    export_plant,
    load_controller,
    load_plant,
)
from .simulate import LtiSimResult, SimResult, simulate

_moved.install()


__all__ = [
    "ArmDesign",
    "CellCheck",
    "Controller",
    "arm",
    "arm_experiments",
    "ControllerFileError",
    "ControllerPoleWarning",
    "ExtenderError",
    "ForceEstimator",
    "LoopMismatchError",
    "LtiPlant",
    "LtiSimResult",
    "PlantFileError",
    "PoseDesign",
    "PotterRls",
    "ScheduleCheck",
    "SimResult",
    "__version__",
    "design_arm",
    "discretize",
    "export_controller",
    "export_plant",
    "ident",
    "load_controller",
    "load_plant",
    "robust",
    "run_arm",
    "simulate",
    "simulate_link",
    "sweep",
    "uncertain",
    "verify_schedule",
    "verify_switching",
    "dwell_certificate",
    "hysteresis_dwell",
    "DwellCertificate",
    "PairSwitching",
    "SwitchingCheck",
]


def __getattr__(name: str) -> object:
    """Names that moved (``ExtenderProblem`` to :mod:`extender.paper`), and ``sweep``,
    imported on first use (it brings Dask's option tables, not needed by the rest)."""
    if name == "ExtenderProblem":
        return _moved.moved_attribute(__name__, name, "extender.paper")
    if name == "paper":  # ``import extender; extender.paper.…`` without importing it first
        import importlib

        return importlib.import_module(".paper", __name__)
    if name == "sweep":
        from .sweeps import sweep

        return sweep
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
