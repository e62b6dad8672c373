//! The tool's planar task coordinates (x, z, θ) and their Jacobian, for an arm whose
//! joints all turn about the world's y axis (the x-z plane of examples/arm3.urdf, the
//! task space of `python/extender/arm`: x, z in m, θ the tool's rotation about +y, rad).
//!
//! Forward kinematics composes the joint placements (world ← joint i = world ← joint
//! i−1 · placement_i · Rot(axis_i, q_i)); a revolute joint's Jacobian column is
//! (ω_i × (p_tool − p_i), ω_i) with ω_i its world axis (Featherstone 2008, ch. 4), of
//! which the planar rows (v_x, v_z, ω_y) are kept. Hand-written (a few lines over the
//! poses the URDF reader already builds); on a chain whose placements all turn about
//! y, the same from x-z poses (`planar::PlanarTool`, chosen at construction). Checked against central differences of the
//! position (`arm_loop::tests`) and the planar closed form of arm3's tool position
//! (`tests/test_arm_runtime.py`). Buffers are made once: no allocation per call.

use super::error::{element, ArmError};
use super::planar::PlanarTool;
use super::spatial::Pose;
use super::urdf::ArmDescription;
use nalgebra::{Rotation3, Unit, Vector3};

/// Task coordinates and their Jacobian at one state.
#[derive(Debug, Clone)]
pub struct TaskState {
    /// (x, z, θ) of the tool: m, m, rad.
    pub x: [f64; 3],
    /// Their rates: m/s, m/s, rad/s.
    pub xd: [f64; 3],
    /// The Jacobian, one column [∂x, ∂z, ∂θ]/∂q_i per joint.
    pub jac: Vec<[f64; 3]>,
}

/// Forward kinematics of a planar arm (every joint axis along the world's ±y at q = 0).
#[derive(Debug, Clone)]
pub struct PlanarKinematics {
    desc: ArmDescription,
    /// World axes' sign along y, per joint (+1 or −1).
    sign: Vec<f64>,
    /// Joint origins in the world at the last call, m.
    origin: Vec<Vector3<f64>>,
    /// The same on x-z poses where the chain and its tool are planar (`planar`).
    planar: Option<PlanarTool>,
    use_planar: bool,
}

impl PlanarKinematics {
    /// Checks the arm is planar (every joint axis along the world's y); `file` names
    /// the model in errors.
    pub fn new(desc: &ArmDescription, file: &str) -> Result<Self, ArmError> {
        let n = desc.joints.len();
        let mut world = Pose::identity();
        let mut sign = Vec::with_capacity(n);
        for j in &desc.joints {
            world = world.compose(&j.placement);
            let a = world.rot * j.axis;
            if (a.y.abs() - 1.0).abs() > 1e-9 {
                return Err(element(
                    file,
                    format!("<joint name=\"{}\">/<axis>", j.name),
                    format!(
                        "turns about world ({:.3}, {:.3}, {:.3}) at q = 0; expected the y axis (the runtime's task space is the x-z plane)",
                        a.x, a.y, a.z
                    ),
                ));
            }
            sign.push(a.y.signum());
        }
        let mut kin = PlanarKinematics {
            desc: desc.clone(),
            sign,
            origin: vec![Vector3::zeros(); n],
            planar: None,
            use_planar: false,
        };
        // the planar path's constant pitch: the general path's θ at q = 0
        let mut at0 = kin.state();
        kin.eval(&vec![0.0; n], &vec![0.0; n], &mut at0);
        kin.planar = PlanarTool::of(desc, at0.x[2]);
        kin.use_planar = kin.planar.is_some();
        Ok(kin)
    }

    /// Whether the planar path evaluates (the chain and its tool are planar and the
    /// path is on).
    pub fn is_planar(&self) -> bool {
        self.use_planar
    }

    /// Turns the planar path on (where it applies) or off; returns
    /// [`PlanarKinematics::is_planar`].
    pub fn set_planar(&mut self, on: bool) -> bool {
        self.use_planar = on && self.planar.is_some();
        self.use_planar
    }

    /// A state buffer for this arm.
    pub fn state(&self) -> TaskState {
        TaskState {
            x: [0.0; 3],
            xd: [0.0; 3],
            jac: vec![[0.0; 3]; self.desc.joints.len()],
        }
    }

    /// The number of joints.
    pub fn dof(&self) -> usize {
        self.desc.joints.len()
    }

    /// (x, z, θ), their rates and the Jacobian at (q, dq) into `out` (lengths unchecked:
    /// q, dq hold one value per joint).
    pub fn eval(&mut self, q: &[f64], dq: &[f64], out: &mut TaskState) {
        if let (Some(p), true) = (&self.planar, self.use_planar) {
            p.eval(q, dq, &mut out.x, &mut out.xd, &mut out.jac);
            return;
        }
        let mut world = Pose::identity();
        let mut theta = 0.0;
        for (i, j) in self.desc.joints.iter().enumerate() {
            let r = Rotation3::from_axis_angle(&Unit::new_unchecked(j.axis), q[i]);
            world = world.compose(&Pose {
                rot: j.placement.rot * r.matrix(),
                pos: j.placement.pos,
            });
            self.origin[i] = world.pos;
            theta += self.sign[i] * q[i];
        }
        let tool = world.compose(&self.desc.tool.1);
        // θ: the tool's rotation about +y, the sum of the signed joint angles plus the
        // fixed placements' own pitch (read from the tool's rotation at the end).
        let pitch = tool.rot[(0, 2)].atan2(tool.rot[(0, 0)]);
        let wrap = (pitch - theta + std::f64::consts::PI).rem_euclid(2.0 * std::f64::consts::PI)
            - std::f64::consts::PI;
        out.x = [tool.pos.x, tool.pos.z, theta + wrap];
        out.xd = [0.0; 3];
        let cols = out.jac.iter_mut().zip(&self.sign).zip(&self.origin).zip(dq);
        for (((col, &sign), origin), &rate) in cols {
            let v = Vector3::new(0.0, sign, 0.0).cross(&(tool.pos - origin));
            *col = [v.x, v.z, sign];
            for (xd, c) in out.xd.iter_mut().zip(col.iter()) {
                *xd += c * rate;
            }
        }
    }
}
