"""A serial extender arm (the paper's 3-DOF prototype, Sec. 4.4, or any planar arm).

- :class:`ArmModel`: the rigid-body model in Rust (the runtime's), from a URDF;
- :class:`PinocchioArm`, :class:`ArmLinearization`: the same arm in pinocchio (the
  ``arm`` extra), its tool Jacobian and its linearization about a pose;
- :class:`HumanImpedance`, :func:`joint_stiffness`, :func:`contact_stiffness`: the
  person and the environment at the tool, mapped into joint space;
- :class:`Workspace`, :func:`inverse_kinematics`: the tool's box the schedule is verified
  on, and the joint angles of a tool pose.
"""

from __future__ import annotations

from .impedance import HumanImpedance, contact_stiffness, joint_stiffness
from .pinocchio_arm import ArmLinearization, PinocchioArm
from .problem import ArmProblem
from .rigid import ArmModel
from .workspace import Workspace, inverse_kinematics

__all__ = [
    "ArmLinearization",
    "ArmModel",
    "ArmProblem",
    "HumanImpedance",
    "PinocchioArm",
    "Workspace",
    "contact_stiffness",
    "inverse_kinematics",
    "joint_stiffness",
]
