//! The arm's rigid-body dynamics: RNEA, CRBA, forward dynamics (Featherstone 2008).
//!
//! `M(q) ddq + b(q, dq) = tau`, with b = C(q, dq) dq + g(q): [`ArmModel::bias`] is the
//! recursive Newton-Euler algorithm at ddq = 0 (ch. 5.3), [`ArmModel::gravity`] the same
//! at dq = ddq = 0, [`ArmModel::mass_matrix`] the composite-rigid-body algorithm (ch. 6.2)
//! and [`ArmModel::forward_dynamics`] solves M ddq = tau − b by Cholesky (in place,
//! hand-written: see `cholesky_solve_in_place`). Joint damping and friction are not in
//! these (as in pinocchio's rnea, crba and aba); the simulator ([`super::sim`]) adds them. Every call works in buffers the
//! model owns, so after construction nothing allocates.

use super::error::ArmError;
use super::planar::PlanarChain;
use super::spatial::{cross_force, Inertia, Pose};
use super::urdf::{self, ArmDescription};
use crate::bounded_read::read_capped;
use nalgebra::{DMatrix, Rotation3, Unit, Vector3};
use std::path::Path;

/// The largest URDF read, bytes (a 3-joint arm is ~4 kB).
pub const URDF_CAP: u64 = 4 << 20;

/// Standard gravity as pinocchio's default: 9.81 m/s² along −z of the world.
pub const GRAVITY: [f64; 3] = [0.0, 0.0, -9.81];

#[derive(Debug, Clone)]
struct Work {
    pose: Vec<Pose>,
    force: Vec<(Vector3<f64>, Vector3<f64>)>,
    composite: Vec<Inertia>,
    mass: DMatrix<f64>,
}

/// A serial arm of revolute joints with its dynamics.
///
/// Two paths compute the same quantities: the general 3-D one (any chain) and, for a
/// chain whose joints all turn about parallel axes ([`PlanarChain::of`]: every axis
/// ±y, every placement a rotation about y), the planar one on fixed-size buffers
/// (`planar`), chosen at construction; [`ArmModel::set_planar`] turns it off (the
/// benches' and tests' reference).
#[derive(Debug, Clone)]
pub struct ArmModel {
    desc: ArmDescription,
    gravity: Vector3<f64>,
    work: Work,
    planar: Option<PlanarChain>,
    use_planar: bool,
}

fn check(field: &'static str, x: &[f64], n: usize) -> Result<(), ArmError> {
    if x.len() != n {
        return Err(ArmError::Argument {
            field,
            value: format!("of length {}", x.len()),
            expected: format!("{n} values, one per joint"),
        });
    }
    if let Some(v) = x.iter().find(|v| !v.is_finite()) {
        return Err(ArmError::Argument {
            field,
            value: format!("{x:?} (holds {v})"),
            expected: "finite values".into(),
        });
    }
    Ok(())
}

impl ArmModel {
    /// The model of a parsed arm, with pinocchio's default gravity.
    pub fn new(desc: ArmDescription) -> Self {
        let n = desc.joints.len();
        let zero = (Vector3::zeros(), Vector3::zeros());
        let work = Work {
            pose: vec![Pose::identity(); n],
            force: vec![zero; n],
            composite: vec![Inertia::zero(); n],
            mass: DMatrix::zeros(n, n),
        };
        let planar = PlanarChain::of(&desc);
        ArmModel {
            desc,
            gravity: Vector3::from(GRAVITY),
            work,
            use_planar: planar.is_some(),
            planar,
        }
    }

    /// Whether the planar path computes the dynamics (the chain is planar and the path
    /// is on).
    pub fn is_planar(&self) -> bool {
        self.use_planar
    }

    /// Turns the planar path on (where the chain is planar) or off (the general 3-D
    /// path for every call); returns [`ArmModel::is_planar`].
    pub fn set_planar(&mut self, on: bool) -> bool {
        self.use_planar = on && self.planar.is_some();
        self.use_planar
    }

    /// The planar chain when its path is on, with gravity's (x, z) (gravity along y
    /// moves no planar joint: see `planar`).
    #[inline(always)]
    fn planar(&self, with_gravity: bool) -> Option<(&PlanarChain, [f64; 2])> {
        let g = if with_gravity {
            [self.gravity.x, self.gravity.z]
        } else {
            [0.0; 2]
        };
        match (&self.planar, self.use_planar) {
            (Some(p), true) => Some((p, g)),
            _ => None,
        }
    }

    /// Reads a URDF file (at most [`URDF_CAP`] bytes); errors name the file and element.
    pub fn from_urdf(path: &Path) -> Result<Self, ArmError> {
        let bytes = read_capped(path, URDF_CAP)?;
        let file = path.display().to_string();
        let text = std::str::from_utf8(&bytes).map_err(|e| ArmError::Xml {
            file: file.clone(),
            message: format!("not UTF-8: {e}"),
        })?;
        let mut model = Self::new(urdf::parse(text, &file)?);
        model.crba_into(&vec![0.0; model.dof()]);
        if model.work.mass.clone().cholesky().is_none() {
            return Err(super::error::element(&file, "<robot>", "has a mass matrix at q = 0 that is not positive definite; expected every moving link to have inertia about its joint's axis"));
        }
        Ok(model)
    }

    /// The arm as read from its URDF.
    pub fn description(&self) -> &ArmDescription {
        &self.desc
    }

    /// The number of joints.
    pub fn dof(&self) -> usize {
        self.desc.joints.len()
    }

    /// The world's gravity, m/s².
    pub fn gravity_vector(&self) -> [f64; 3] {
        self.gravity.into()
    }

    /// Sets the world's gravity, m/s² (e.g. zero for an arm in a horizontal plane).
    pub fn set_gravity(&mut self, g: [f64; 3]) -> Result<(), ArmError> {
        check("gravity", &g, 3)?;
        self.gravity = Vector3::from(g);
        Ok(())
    }

    fn poses(&mut self, q: &[f64]) {
        for (i, j) in self.desc.joints.iter().enumerate() {
            let r = Rotation3::from_axis_angle(&Unit::new_unchecked(j.axis), q[i]);
            self.work.pose[i] = Pose {
                rot: j.placement.rot * r.matrix(),
                pos: j.placement.pos,
            };
        }
    }

    /// RNEA into `tau` (unchecked lengths): `None` for dq or ddq is zero, gravity is
    /// on when `with_gravity`.
    pub(crate) fn rnea_into(
        &mut self,
        q: &[f64],
        dq: Option<&[f64]>,
        ddq: Option<&[f64]>,
        with_gravity: bool,
        tau: &mut [f64],
    ) {
        if let Some((p, g)) = self.planar(with_gravity) {
            p.rnea(q, dq, ddq, g, tau);
            return;
        }
        self.poses(q);
        let n = self.dof();
        let g = if with_gravity {
            -self.gravity
        } else {
            Vector3::zeros()
        };
        // the base's acceleration is −g: gravity enters as a fictitious upward acceleration
        let (mut wp, mut vp, mut awp, mut avp) =
            (Vector3::zeros(), Vector3::zeros(), Vector3::zeros(), g);
        for i in 0..n {
            let (u, x, body) = (
                self.desc.joints[i].axis,
                self.work.pose[i],
                self.desc.joints[i].body,
            );
            let (dqi, ddqi) = (dq.map_or(0.0, |d| d[i]), ddq.map_or(0.0, |d| d[i]));
            let (w0, v) = x.motion_to_child(&wp, &vp);
            let w = w0 + u * dqi;
            let (aw0, av0) = x.motion_to_child(&awp, &avp);
            // a_i = X a_parent + S ddq + v_i × S dq (the motion cross product with (u dq, 0))
            let (aw, av) = (aw0 + u * ddqi + w.cross(&u) * dqi, av0 + v.cross(&u) * dqi);
            let (hn, hf) = body.apply(&w, &v);
            let (in_, if_) = body.apply(&aw, &av);
            let (cn, cf) = cross_force(&w, &v, &hn, &hf);
            self.work.force[i] = (in_ + cn, if_ + cf);
            (wp, vp, awp, avp) = (w, v, aw, av);
        }
        for i in (0..n).rev() {
            let (fn_, ff) = self.work.force[i];
            tau[i] = self.desc.joints[i].axis.dot(&fn_);
            if i > 0 {
                let (pn, pf) = self.work.pose[i].force_to_parent(&fn_, &ff);
                self.work.force[i - 1].0 += pn;
                self.work.force[i - 1].1 += pf;
            }
        }
    }

    /// CRBA into the model's mass-matrix buffer (unchecked length).
    fn crba_into(&mut self, q: &[f64]) {
        self.poses(q);
        self.crba_at_poses();
    }

    /// CRBA at the joint poses already computed (by `poses`, or an RNEA at the same q).
    fn crba_at_poses(&mut self) {
        let n = self.dof();
        for i in 0..n {
            self.work.composite[i] = self.desc.joints[i].body;
        }
        for i in (1..n).rev() {
            let up = self.work.composite[i].to_parent(&self.work.pose[i]);
            self.work.composite[i - 1] = self.work.composite[i - 1].add(&up);
        }
        for i in 0..n {
            let u = self.desc.joints[i].axis;
            let (mut fn_, mut ff) = self.work.composite[i].apply(&u, &Vector3::zeros());
            self.work.mass[(i, i)] = u.dot(&fn_);
            for j in (0..i).rev() {
                (fn_, ff) = self.work.pose[j + 1].force_to_parent(&fn_, &ff);
                let mij = self.desc.joints[j].axis.dot(&fn_);
                self.work.mass[(i, j)] = mij;
                self.work.mass[(j, i)] = mij;
            }
        }
    }

    /// The joint-space mass matrix M(q), kg m², row-major into `out` (n × n).
    pub fn mass_matrix(&mut self, q: &[f64], out: &mut [f64]) -> Result<(), ArmError> {
        let n = self.dof();
        check("q", q, n)?;
        check_out(out, n * n)?;
        if let Some((p, _)) = self.planar(false) {
            p.mass_matrix(q, out);
            return Ok(());
        }
        self.crba_into(q);
        for r in 0..n {
            for c in 0..n {
                out[r * n + c] = self.work.mass[(r, c)];
            }
        }
        Ok(())
    }

    /// The bias torques b(q, dq) = C(q, dq) dq + g(q), N m.
    pub fn bias(&mut self, q: &[f64], dq: &[f64], out: &mut [f64]) -> Result<(), ArmError> {
        let n = self.dof();
        check("q", q, n)?;
        check("dq", dq, n)?;
        check_out(out, n)?;
        self.bias_into(q, dq, out);
        Ok(())
    }

    pub(crate) fn bias_into(&mut self, q: &[f64], dq: &[f64], out: &mut [f64]) {
        self.rnea_into(q, Some(dq), None, true, out);
    }

    /// The gravity torques g(q), N m.
    pub fn gravity(&mut self, q: &[f64], out: &mut [f64]) -> Result<(), ArmError> {
        let n = self.dof();
        check("q", q, n)?;
        check_out(out, n)?;
        self.rnea_into(q, None, None, true, out);
        Ok(())
    }

    /// Inverse dynamics tau = M ddq + b, N m.
    pub fn rnea(
        &mut self,
        q: &[f64],
        dq: &[f64],
        ddq: &[f64],
        out: &mut [f64],
    ) -> Result<(), ArmError> {
        let n = self.dof();
        check("q", q, n)?;
        check("dq", dq, n)?;
        check("ddq", ddq, n)?;
        check_out(out, n)?;
        self.rnea_into(q, Some(dq), Some(ddq), true, out);
        Ok(())
    }

    /// Forward dynamics ddq = M(q)⁻¹ (tau − b(q, dq)), rad/s².
    pub fn forward_dynamics(
        &mut self,
        q: &[f64],
        dq: &[f64],
        tau: &[f64],
        out: &mut [f64],
    ) -> Result<(), ArmError> {
        let n = self.dof();
        check("q", q, n)?;
        check("dq", dq, n)?;
        check("tau", tau, n)?;
        check_out(out, n)?;
        self.forward_into(q, dq, tau, out)
    }

    /// Forward dynamics without length checks; `out` holds ddq. Fails only when M(q) is
    /// not positive definite (a body with no inertia about its joint's axis).
    pub(crate) fn forward_into(
        &mut self,
        q: &[f64],
        dq: &[f64],
        tau: &[f64],
        out: &mut [f64],
    ) -> Result<(), ArmError> {
        if let Some((p, g)) = self.planar(true) {
            if p.forward(q, dq, tau, g, out) {
                return Ok(());
            }
            return Err(not_positive_definite(q));
        }
        self.bias_into(q, dq, out);
        for (o, t) in out.iter_mut().zip(tau) {
            *o = t - *o;
        }
        self.crba_at_poses(); // the RNEA above computed the poses at this q
        if !cholesky_solve_in_place(&mut self.work.mass, out) {
            return Err(not_positive_definite(q));
        }
        Ok(())
    }
}

fn not_positive_definite(q: &[f64]) -> ArmError {
    ArmError::Argument {
        field: "q",
        value: format!("{q:?}"),
        expected: "a pose where the mass matrix is positive definite".into(),
    }
}

/// Solves M x = b for a symmetric positive definite M by Cholesky, in place: M's lower
/// triangle becomes L (M = L Lᵀ; the mass matrix is rebuilt by the next CRBA) and `b`
/// becomes x. False if M is not positive definite (a pivot ≤ 0 or not finite).
///
/// Hand-written rather than nalgebra's `Cholesky`: that one takes the matrix by value
/// (moved out of the buffer and back per call) and runs its generic dynamic-size
/// kernel; for the arm's n ≤ 6 the plain loops, on the matrix where CRBA left it, are
/// what the simulator's step spends its time in (`benches/arm.rs`). The algorithm is the
/// textbook one (Golub & Van Loan, Alg. 4.2.1), then L y = b and Lᵀ x = y.
#[inline]
fn cholesky_solve_in_place(m: &mut DMatrix<f64>, b: &mut [f64]) -> bool {
    let n = b.len();
    for j in 0..n {
        let mut d = m[(j, j)];
        for k in 0..j {
            d -= m[(j, k)] * m[(j, k)];
        }
        if !(d > 0.0 && d.is_finite()) {
            return false;
        }
        let d = d.sqrt();
        m[(j, j)] = d;
        for i in j + 1..n {
            let mut v = m[(i, j)];
            for k in 0..j {
                v -= m[(i, k)] * m[(j, k)];
            }
            m[(i, j)] = v / d;
        }
    }
    for i in 0..n {
        let mut v = b[i];
        for k in 0..i {
            v -= m[(i, k)] * b[k];
        }
        b[i] = v / m[(i, i)];
    }
    for i in (0..n).rev() {
        let mut v = b[i];
        for k in i + 1..n {
            v -= m[(k, i)] * b[k];
        }
        b[i] = v / m[(i, i)];
    }
    true
}

fn check_out(out: &[f64], n: usize) -> Result<(), ArmError> {
    if out.len() != n {
        return Err(ArmError::Argument {
            field: "out",
            value: format!("of length {}", out.len()),
            expected: format!("{n} values"),
        });
    }
    Ok(())
}
