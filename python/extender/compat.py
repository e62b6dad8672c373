"""Does a controller fit the loop it is about to run in? Channels, units and period.

What it is for: a controller file says what it measures and what it commands (channel
names and units) and at which period it was discretised. Running it in a loop that
feeds it something else gives a confident wrong answer, not an error: a position → force
controller against the extender (which measures forces in N and commands volts) just
saturates every sample, and a dt = 0.01 s controller stepped every 1 ms runs ten times too
fast. :func:`check_extender_controller` refuses both, naming the controller's channels
and the loop's, the way ``extender-rt`` refuses a controller whose period is not its own.
"""

from __future__ import annotations

import math
from typing import Any

__all__ = ["EXTENDER_INPUTS", "EXTENDER_OUTPUTS", "LOOP_DT", "check_extender_controller"]

#: The runtime's sampling period, s (1 kHz).
LOOP_DT = 1e-3

#: What the extender loop feeds a controller: one combined force measurement
#: y = Fs f_h − α f̂_e, or the two forces [Fs f_h, f̂_e]; all in N.
EXTENDER_INPUTS = (("force measurement", "N"),)

#: What the extender loop expects back: the motor amplifier's voltage command, V.
EXTENDER_OUTPUTS = (("motor voltage", "V"),)


def _describe(channels: list[tuple[Any, ...]]) -> str:
    return ", ".join(f"{c[0]} [{c[1] or 'no unit'}]" for c in channels) or "none"


def check_extender_controller(ctrl: Any, *, dt: float = LOOP_DT) -> None:
    """Refuse a controller that does not fit the extender's 1 kHz loop.

    Checks, in order: the period (``ctrl.dt`` must equal ``dt`` to 1e-9 relative), the
    number of inputs (1 or 2) and outputs (1), and the units the file declares: inputs in
    N, the output in V. A channel without a unit is accepted (the file says nothing).

    Raises
    ------
    ValueError
        Naming the controller's channels (or period) and what the extender loop has.

    Examples
    --------
    >>> import control, os, tempfile
    >>> from extender import export_controller
    >>> p = os.path.join(tempfile.mkdtemp(), "k.json")
    >>> k = export_controller(control.tf([2.0], [1.0, 1.0]), p, dt=0.01)
    >>> check_extender_controller(k)
    Traceback (most recent call last):
    ...
    ValueError: controller 'extender-controller' has dt = 0.01 s (100 Hz), but the extender loop runs at 1000 Hz (dt = 0.001 s): export it with dt=0.001
    """  # noqa: E501
    name = getattr(ctrl, "name", "") or "controller"
    if not math.isclose(float(ctrl.dt), dt, rel_tol=1e-9, abs_tol=0.0):
        raise ValueError(
            f"controller {name!r} has dt = {ctrl.dt:g} s ({1 / ctrl.dt:g} Hz), but the extender "
            f"loop runs at {1 / dt:g} Hz (dt = {dt:g} s): export it with dt={dt:g}"
        )
    ins = [tuple(c) for c in ctrl.input_channels]
    outs = [tuple(c) for c in ctrl.output_channels]
    want = (
        f"the extender loop measures {_describe(list(EXTENDER_INPUTS))} (1 channel, or 2: "
        f"[Fs f_h, f̂_e] in N) and commands {_describe(list(EXTENDER_OUTPUTS))}"
    )
    # The same rule as extender-rt's `run --plant sim|udp:` (extender_core::runtime::
    # check_extender_channels, crates/extender-core/src/runtime.rs): change both together.
    bad_in = [c for c in ins if c[1] and c[1] != "N"]
    bad_out = [c for c in outs if c[1] and c[1] != "V"]
    if len(ins) not in (1, 2) or len(outs) != 1 or bad_in or bad_out:
        raise ValueError(
            f"controller {name!r} maps {_describe(ins)} to {_describe(outs)}, but {want}; "
            "it is not a controller for this plant"
        )
