"""The arm (examples/arm3.urdf and a general chain): the Rust rigid-body model against
pinocchio, the simulator against scipy's adaptive integrator, the Jacobian mappings against
finite differences, and the URDF errors.

Tolerances: M, b, g, rnea and forward dynamics agree with pinocchio to 1e-9 relative to the
reference's largest entry (the issue's bound; both are exact recursive algorithms in double
precision, measured ~1e-15). The RK4 simulator at 1 ms steps agrees with scipy's DOP853 at
rtol 1e-12 to 1e-7 rad over 1 s (RK4's global error O(h⁴) with h = 1 ms, on a motion of
~1 rad/s). Finite differences use a central step of 1e-6 (truncation ~1e-12, rounding
~1e-10), checked to 1e-6 relative.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from extender.arm import ArmModel, HumanImpedance, contact_stiffness, joint_stiffness

ROOT = Path(__file__).resolve().parents[1]
ARM3 = ROOT / "examples" / "arm3.urdf"
REL = 1e-9

# A chain that exercises what arm3 does not: axes along x, y, z and a skew one, rotated
# joint origins and inertial frames, products of inertia, a massive link welded by a fixed
# joint between two moving ones, a continuous joint.
GENERAL = """<?xml version="1.0"?>
<robot name="general">
  <link name="base"><inertial><mass value="9"/>
    <inertia ixx="1" ixy="0" ixz="0" iyy="1" iyz="0" izz="1"/></inertial></link>
  <joint name="j1" type="revolute"><parent link="base"/><child link="l1"/>
    <origin xyz="0.1 -0.05 0.2" rpy="0.3 -0.2 0.5"/><axis xyz="0 0 1"/>
    <limit lower="-3" upper="3" effort="50" velocity="3"/></joint>
  <link name="l1"><inertial>
    <origin xyz="0.12 0.03 -0.02" rpy="0.4 0.1 -0.3"/><mass value="2.5"/>
    <inertia ixx="0.02" ixy="0.001" ixz="-0.002" iyy="0.03" iyz="0.0015" izz="0.025"/>
  </inertial></link>
  <joint name="weld" type="fixed"><parent link="l1"/><child link="l1b"/>
    <origin xyz="0.2 0 0.05" rpy="0 0.7 0"/></joint>
  <link name="l1b"><inertial><origin xyz="0.02 0.01 0" rpy="0 0 0"/><mass value="0.8"/>
    <inertia ixx="0.004" ixy="0" ixz="0.0005" iyy="0.003" iyz="0" izz="0.005"/>
  </inertial></link>
  <joint name="j2" type="continuous"><parent link="l1b"/><child link="l2"/>
    <origin xyz="0.05 0.1 0" rpy="-0.6 0 0.2"/><axis xyz="1 0 0"/></joint>
  <link name="l2"><inertial><origin xyz="0.1 -0.04 0.06" rpy="0 0 0"/><mass value="1.7"/>
    <inertia ixx="0.011" ixy="-0.002" ixz="0.001" iyy="0.014" iyz="0.0008" izz="0.009"/>
  </inertial></link>
  <joint name="j3" type="revolute"><parent link="l2"/><child link="l3"/>
    <origin xyz="0.25 0 0.03" rpy="0 0 0"/><axis xyz="0.3 0.8 -0.52"/>
    <limit lower="-2" upper="2" effort="20" velocity="4"/></joint>
  <link name="l3"><inertial><origin xyz="0.08 0.02 0.01" rpy="0.2 0.3 0.4"/><mass value="0.9"/>
    <inertia ixx="0.003" ixy="0.0002" ixz="0" iyy="0.004" iyz="0.0001" izz="0.0035"/>
  </inertial></link>
</robot>
"""

# A planar chain unlike arm3 (the Rust planar path: every axis ±y, every placement a
# rotation about y): joint origins off the plane and pitched, an axis along −y, inertial
# frames turned out of the plane (products of inertia), a fixed weld pitched about y.
PLANAR = """<?xml version="1.0"?>
<robot name="planar">
  <link name="base"/>
  <joint name="j1" type="revolute"><parent link="base"/><child link="l1"/>
    <origin xyz="0.1 -0.05 0.2" rpy="0 0.4 0"/><axis xyz="0 1 0"/>
    <limit lower="-3" upper="3" effort="50" velocity="3"/></joint>
  <link name="l1"><inertial>
    <origin xyz="0.12 0.03 -0.02" rpy="0.4 0.1 -0.3"/><mass value="2.5"/>
    <inertia ixx="0.02" ixy="0.001" ixz="-0.002" iyy="0.03" iyz="0.0015" izz="0.025"/>
  </inertial></link>
  <joint name="weld" type="fixed"><parent link="l1"/><child link="l1b"/>
    <origin xyz="0.2 0.02 0.05" rpy="0 0.7 0"/></joint>
  <link name="l1b"><inertial><origin xyz="0.02 0.01 0" rpy="0 0 0"/><mass value="0.8"/>
    <inertia ixx="0.004" ixy="0" ixz="0.0005" iyy="0.003" iyz="0" izz="0.005"/>
  </inertial></link>
  <joint name="j2" type="revolute"><parent link="l1b"/><child link="l2"/>
    <origin xyz="0.05 0.1 -0.1" rpy="0 -1.2 0"/><axis xyz="0 -1 0"/>
    <limit lower="-3" upper="3" effort="50" velocity="3"/></joint>
  <link name="l2"><inertial><origin xyz="0.1 -0.04 0.06" rpy="0 0 0"/><mass value="1.7"/>
    <inertia ixx="0.011" ixy="-0.002" ixz="0.001" iyy="0.014" iyz="0.0008" izz="0.009"/>
  </inertial></link>
  <joint name="j3" type="revolute"><parent link="l2"/><child link="l3"/>
    <origin xyz="0.25 0 0.03" rpy="0 0 0"/><axis xyz="0 1 0"/>
    <limit lower="-2" upper="2" effort="20" velocity="4"/></joint>
  <link name="l3"><inertial><origin xyz="0.08 0.02 0.01" rpy="0.2 0.3 0.4"/><mass value="0.9"/>
    <inertia ixx="0.003" ixy="0.0002" ixz="0" iyy="0.004" iyz="0.0001" izz="0.0035"/>
  </inertial></link>
</robot>
"""


@pytest.fixture(scope="module")
def general_urdf(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("urdf") / "general.urdf"
    path.write_text(GENERAL)
    return path


@pytest.fixture(scope="module")
def planar_urdf(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("urdf") / "planar.urdf"
    path.write_text(PLANAR)
    return path


def _rel(a: np.ndarray, ref: np.ndarray) -> float:
    return float(np.abs(a - ref).max() / max(np.abs(ref).max(), 1e-300))


@pytest.mark.parametrize("which", ["arm3", "general", "planar"])
def test_dynamics_match_pinocchio(which: str, general_urdf: Path, planar_urdf: Path) -> None:
    """M (CRBA), b and rnea (RNEA), g and aba at 20 seeded random states, 1e-9 relative.

    arm3 and PLANAR run on the Rust planar path, GENERAL on the 3-D one."""
    pin = pytest.importorskip("pinocchio")
    path = {"arm3": ARM3, "general": general_urdf, "planar": planar_urdf}[which]
    arm = ArmModel.from_urdf(path)
    model = pin.buildModelFromUrdf(str(path))
    data = model.createData()
    assert arm.dof == model.nv == 3
    rng = np.random.default_rng(2025)
    worst = 0.0
    for _ in range(20):
        q, dq, ddq, tau = (rng.uniform(-2.5, 2.5, 3) for _ in range(4))
        qp = pin.integrate(model, pin.neutral(model), q)  # a continuous joint is (cos, sin)
        M = np.array(pin.crba(model, data, qp))
        M = np.triu(M) + np.triu(M, 1).T
        checks = [
            (arm.mass_matrix(q), M),
            (arm.bias(q, dq), pin.rnea(model, data, qp, dq, np.zeros(3))),
            (arm.gravity(q), pin.computeGeneralizedGravity(model, data, qp)),
            (arm.rnea(q, dq, ddq), pin.rnea(model, data, qp, dq, ddq)),
            (arm.forward_dynamics(q, dq, tau), pin.aba(model, data, qp, dq, tau)),
        ]
        for ours, ref in checks:
            worst = max(worst, _rel(ours, np.asarray(ref)))
    assert worst < REL, worst


def test_gravity_setter_and_zero_gravity() -> None:
    arm = ArmModel.from_urdf(ARM3)
    assert arm.gravity_vector == (0.0, 0.0, -9.81)
    arm.gravity_vector = (0.0, 0.0, 0.0)
    assert np.all(arm.gravity([0.4, -0.2, 0.1]) == 0.0)
    with pytest.raises(ValueError, match="gravity"):
        arm.gravity_vector = (0.0, float("nan"), 0.0)


def test_simulator_matches_scipy() -> None:
    """RK4 at 1 ms against DOP853 on pinocchio-independent dynamics (the Rust model's own
    forward dynamics, checked above against pinocchio) plus the URDF's joint damping."""
    from scipy.integrate import solve_ivp

    arm = ArmModel.from_urdf(ARM3)
    D = np.array([lim[4] for lim in arm.limits])
    q0 = np.array([0.3, -0.4, 0.2])
    tau = np.array([5.0, -2.0, 0.5])  # held: the arm swings down under gravity

    def f(_t: float, x: np.ndarray) -> np.ndarray:
        q, dq = x[:3], x[3:]
        return np.concatenate([dq, arm.forward_dynamics(q, dq, tau - D * dq)])

    ref = solve_ivp(
        f, (0.0, 1.0), np.concatenate([q0, np.zeros(3)]), method="DOP853", rtol=1e-12, atol=1e-12
    )
    qs, dqs = arm.simulate(q0, np.tile(tau, (1000, 1)), dt=1e-3)
    assert qs.shape == (1001, 3)
    assert np.abs(qs[-1] - ref.y[:3, -1]).max() < 1e-7
    assert np.abs(dqs[-1] - ref.y[3:, -1]).max() < 1e-6
    assert np.abs(qs[-1] - q0).max() > 0.3  # it moved: the check is not of a resting arm


def test_energy_conserved_without_damping_or_gravity(tmp_path: Path) -> None:
    """No damping, no gravity, no torque: kinetic energy ½ dqᵀ M dq stays (RK4 at 1 ms
    stays within 1e-7 relative over 2 s on this motion)."""
    text = ARM3.read_text().replace('damping="2.0"', 'damping="0"')
    text = text.replace('damping="1.5"', 'damping="0"').replace('damping="0.5"', 'damping="0"')
    path = tmp_path / "undamped.urdf"
    path.write_text(text)
    arm = ArmModel.from_urdf(path)
    arm.gravity_vector = (0.0, 0.0, 0.0)
    assert all(lim[4] == 0.0 for lim in arm.limits)
    # start with a speed: simulate from rest then kick with one sample of torque
    tau = np.zeros((2000, 3))
    tau[0] = [40.0, -30.0, 5.0]
    qs, dqs = arm.simulate([0.1, 0.5, -0.3], tau, dt=1e-3)
    energy = [0.5 * dq @ arm.mass_matrix(q) @ dq for q, dq in zip(qs[1:], dqs[1:], strict=True)]
    assert energy[0] > 0.01
    drift = float(np.ptp(energy) / energy[0])
    assert drift < 1e-7, drift


def test_pinocchio_arm_jacobian_gravity_and_linearization() -> None:
    pytest.importorskip("pinocchio")
    from extender.arm import PinocchioArm

    arm = PinocchioArm(ARM3)
    q = np.array([0.3, 0.2, 0.1])
    h = 1e-6
    E = np.eye(3)
    fd_J = np.column_stack(
        [(arm.tool_pose(q + h * e) - arm.tool_pose(q - h * e)) / (2 * h) for e in E]
    )
    fd_G = np.column_stack([(arm.gravity(q + h * e) - arm.gravity(q - h * e)) / (2 * h) for e in E])
    lin = arm.linearize(q)
    assert _rel(lin.J, fd_J) < 1e-6
    assert _rel(lin.G, fd_G) < 1e-6
    # the planar arm: θ = q1 + q2 + q3, and the outstretched reach is 0.74 m
    assert np.allclose(lin.J[2], 1.0)
    assert np.allclose(arm.tool_pose(np.zeros(3)), [0.74, 0.0, 0.0])
    # the state space's A against a finite difference of the nonlinear dynamics
    rust = ArmModel.from_urdf(ARM3)
    g0 = rust.gravity(q)

    def xdot(x: np.ndarray) -> np.ndarray:
        qq, dq = x[:3], x[3:]
        return np.concatenate([dq, rust.forward_dynamics(qq, dq, g0 - lin.D @ dq)])

    x0 = np.concatenate([q, np.zeros(3)])
    A_fd = np.column_stack([(xdot(x0 + h * e) - xdot(x0 - h * e)) / (2 * h) for e in np.eye(6)])
    ss = lin.state_space()
    assert _rel(np.asarray(ss.A), A_fd) < 1e-6
    assert np.allclose(np.asarray(ss.B)[3:], np.linalg.inv(lin.M))


def test_joint_stiffness_is_the_energy_of_a_contact() -> None:
    """½ δqᵀ (Jᵀ K_x J) δq equals the spring energy ½ δxᵀ K_x δx of the real (nonlinear)
    tool displacement to second order: checked at ε = 1e-4 to 1e-3 relative."""
    pytest.importorskip("pinocchio")
    from extender.arm import PinocchioArm

    arm = PinocchioArm(ARM3)
    q = np.array([0.4, 0.6, -0.2])
    K_x = contact_stiffness(4000.0, [np.cos(0.3), np.sin(0.3)])
    K_q = joint_stiffness(K_x, arm.jacobian(q))
    d = np.array([0.3, -0.7, 0.5])
    eps = 1e-4
    dx = arm.tool_pose(q + eps * d) - arm.tool_pose(q)
    assert np.isclose(0.5 * dx @ K_x @ dx, 0.5 * eps**2 * d @ K_q @ d, rtol=1e-3)
    assert np.linalg.matrix_rank(K_q) == 1
    h = HumanImpedance(
        M=np.diag([2.0, 2.0, 0.01]), D=np.diag([20.0, 20.0, 0.5]), K=np.diag([200.0, 200.0, 5.0])
    )
    assert np.allclose(h.joint_space(arm.jacobian(q))[2], joint_stiffness(h.K, arm.jacobian(q)))


def _bad(tmp_path: Path, text: str) -> Path:
    path = tmp_path / "bad.urdf"
    path.write_text(text)
    return path


ARM3_TEXT = ARM3.read_text()


@pytest.mark.parametrize(
    ("text", "match"),
    [
        # a moving link without <inertial>
        (
            ARM3_TEXT.replace(
                '<link name="hand">\n    <inertial>', '<link name="hand">\n    <nothing>'
            ).replace(
                "</inertial>\n  </link>\n\n  <!-- the handle",
                "</nothing>\n  </link>\n\n  <!-- the handle",
            ),
            r'<link name="hand">.*no <inertial>.*`wrist`',
        ),
        # an <inertial> without its <inertia>
        (
            ARM3_TEXT.replace(
                '<inertia ixx="0.0008" ixy="0" ixz="0" iyy="0.0016" iyz="0" izz="0.0016"/>', ""
            ),
            r'<link name="hand">/<inertial>: no <inertia',
        ),
        # a closed chain: the forearm is also the child of a second joint
        (
            ARM3_TEXT.replace(
                "</robot>",
                '<joint name="loop" type="revolute"><parent link="hand"/>'
                '<child link="forearm"/><limit lower="-1" upper="1" effort="1" velocity="1"/>'
                "</joint></robot>",
            ),
            r'<link name="forearm">.*`elbow` and `loop`: a closed chain',
        ),
        # a prismatic joint
        (
            ARM3_TEXT.replace('name="elbow" type="revolute"', 'name="elbow" type="prismatic"'),
            r'<joint name="elbow">: type="prismatic" is not supported',
        ),
        # a branch
        (
            ARM3_TEXT.replace(
                "</robot>",
                '<link name="extra"/><joint name="side" type="fixed">'
                '<parent link="forearm"/><child link="extra"/></joint></robot>',
            ),
            r'<link name="forearm">: is the parent of 2 joints',
        ),
        # a malformed number
        (
            ARM3_TEXT.replace('<mass value="3.0"/>', '<mass value="three"/>'),
            r'<link name="forearm">/<inertial>/<mass>: value="three"',
        ),
        # a revolute joint without a range
        (
            ARM3_TEXT.replace('lower="-2.4" upper="2.4"', 'lower="1" upper="-1"'),
            r'<joint name="elbow">/<limit>: lower=1 upper=-1',
        ),
        ("<robot name='x'><link name='a'/>", r"not a well-formed URDF"),
    ],
)
def test_bad_urdf_names_file_and_element(tmp_path: Path, text: str, match: str) -> None:
    path = _bad(tmp_path, text)
    with pytest.raises(ValueError, match=match) as err:
        ArmModel.from_urdf(path)
    assert str(path) in str(err.value)


def test_bad_arguments() -> None:
    arm = ArmModel.from_urdf(ARM3)
    with pytest.raises(ValueError, match=r"q is of length 2; expected 3 values"):
        arm.mass_matrix([0.0, 0.0])
    with pytest.raises(ValueError, match=r"dq is .*(?i:nan).*expected finite"):
        arm.bias([0.0, 0.0, 0.0], [0.0, float("nan"), 0.0])
    with pytest.raises(ValueError, match=r"q has shape \(1, 3\)"):
        arm.gravity([[0.0, 0.0, 0.0]])
    with pytest.raises(ValueError, match=r"tau is of shape \[4, 2\]"):
        arm.simulate([0.0, 0.0, 0.0], np.zeros((4, 2)), dt=1e-3)
    with pytest.raises(FileNotFoundError):
        ArmModel.from_urdf(ROOT / "examples" / "no_such.urdf")
    with pytest.raises(ValueError, match="k_e is -1"):
        contact_stiffness(-1.0, [1.0, 0.0])
    with pytest.raises(ValueError, match="expected a symmetric"):
        HumanImpedance(
            M=np.array([[1.0, 2.0, 0], [0, 1.0, 0], [0, 0, 1.0]]), D=np.eye(3), K=np.eye(3)
        )
