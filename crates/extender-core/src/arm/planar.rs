//! The dynamics of a planar chain on the stack: every joint turns about the y axis of
//! its own frame and every placement is a rotation about y, so each body moves in its
//! frame's x-z plane (examples/arm3.urdf). [`super::model::ArmModel`] picks this path
//! at load when [`PlanarChain::of`] finds the chain planar, and keeps the general
//! 3-D path (`spatial`) for every other arm.
//!
//! Exact, not an approximation: with ω = ω e_y and v in the x-z plane (Featherstone
//! 2008, ch. 2 in 3-vector form), the joint torque τ_i = s_i n_y and the x-z forces
//! that reach it depend only on (ω_y, v_x, v_z), on each body's mass, first moment
//! (h_x, h_z) and inertia I_yy, and on the placements' x-z translations and y
//! rotations; the out-of-plane moments and forces (n_x, n_z, f_y: the joints'
//! constraint reactions) and any gravity along y never feed back into them. So the
//! spatial products of `spatial` reduce to the 3-vectors (n_y, f_x, f_z) and
//! (ω_y, v_x, v_z) and 2-D rotations: the same RNEA (ch. 5.3), CRBA (ch. 6.2) and
//! Cholesky solve, in a few dozen flops per body, on fixed-size arrays (no allocation,
//! no bounds the compiler cannot see). Checked against the general path to 1e-12
//! (`arm::tests`) and against pinocchio (`tests/test_arm.py`).
//!
//! Hand-written: no library has a planar RNEA over our URDF chain (pinocchio's is
//! C++ and 3-D); the algorithm is the general path's, specialised.

use super::urdf::ArmDescription;

/// The longest chain the planar path takes (fixed-size buffers); longer chains use the
/// general path.
pub const PLANAR_MAX: usize = 8;

/// A planar rigid transform, child → parent: x_p = R x_c + p in (x, z) coordinates,
/// R = [[r00, r02], [r20, r22]] (the 3-D rotation about y, restricted to x-z).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
struct Pose2 {
    r00: f64,
    r02: f64,
    r20: f64,
    r22: f64,
    px: f64,
    pz: f64,
}

impl Pose2 {
    /// This placement composed with the joint's rotation Ry(angle) given as (sin, cos).
    #[inline(always)]
    fn turned(&self, s: f64, c: f64) -> Pose2 {
        // Ry(θ) restricted to x-z is [[c, s], [−s, c]]
        Pose2 {
            r00: self.r00 * c - self.r02 * s,
            r02: self.r00 * s + self.r02 * c,
            r20: self.r20 * c - self.r22 * s,
            r22: self.r20 * s + self.r22 * c,
            px: self.px,
            pz: self.pz,
        }
    }

    /// A planar motion (ω, v_x, v_z) of the parent in the child frame: (ω, Rᵀ(v + ω × p)).
    #[inline(always)]
    fn motion_to_child(&self, m: [f64; 3]) -> [f64; 3] {
        // (ω e_y) × p = (ω p_z, ·, −ω p_x)
        let (tx, tz) = (m[1] + m[0] * self.pz, m[2] - m[0] * self.px);
        [
            m[0],
            self.r00 * tx + self.r20 * tz,
            self.r02 * tx + self.r22 * tz,
        ]
    }

    /// A planar force (n_y, f_x, f_z) in the child frame in the parent frame:
    /// (n + (p × R f)_y, R f).
    #[inline(always)]
    fn force_to_parent(&self, f: [f64; 3]) -> [f64; 3] {
        let (fx, fz) = (
            self.r00 * f[1] + self.r02 * f[2],
            self.r20 * f[1] + self.r22 * f[2],
        );
        [f[0] + self.pz * fx - self.px * fz, fx, fz]
    }
}

/// A body's planar spatial inertia about its frame's origin: mass, first moment
/// (h_x, h_z) = m (c_x, c_z) and the rotational inertia about y, I_yy.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
struct Inertia2 {
    m: f64,
    hx: f64,
    hz: f64,
    iyy: f64,
}

impl Inertia2 {
    /// The momentum (n_y, f_x, f_z) of the motion (ω, v_x, v_z): the y and x-z rows of
    /// `Inertia::apply` (n = I ω + h × v, f = m v − h × ω).
    #[inline(always)]
    fn apply(&self, m: [f64; 3]) -> [f64; 3] {
        [
            self.iyy * m[0] + self.hz * m[1] - self.hx * m[2],
            self.m * m[1] + self.hz * m[0],
            self.m * m[2] - self.hx * m[0],
        ]
    }

    /// This inertia about the parent's origin (`Inertia::to_parent`'s I_yy and x-z h:
    /// the translation's y and h_y cancel out of I_yy).
    #[inline(always)]
    fn to_parent(&self, x: &Pose2) -> Inertia2 {
        let (rhx, rhz) = (
            x.r00 * self.hx + x.r02 * self.hz,
            x.r20 * self.hx + x.r22 * self.hz,
        );
        Inertia2 {
            m: self.m,
            hx: rhx + self.m * x.px,
            hz: rhz + self.m * x.pz,
            iyy: self.iyy
                + 2.0 * (x.px * rhx + x.pz * rhz)
                + self.m * (x.px * x.px + x.pz * x.pz),
        }
    }

    #[inline(always)]
    fn add(&self, o: &Inertia2) -> Inertia2 {
        Inertia2 {
            m: self.m + o.m,
            hx: self.hx + o.hx,
            hz: self.hz + o.hz,
            iyy: self.iyy + o.iyy,
        }
    }
}

/// The force cross product (ω, v) ×* (n, f), planar rows: ((v × f)_y, ω × f).
#[inline(always)]
fn cross_force(m: [f64; 3], f: [f64; 3]) -> [f64; 3] {
    [m[2] * f[1] - m[1] * f[2], m[0] * f[2], -m[0] * f[1]]
}

/// A planar chain's constants and its per-call buffers.
#[derive(Debug, Clone, PartialEq)]
pub struct PlanarChain {
    n: usize,
    /// Each joint's axis sign: the axis is s e_y, s = ±1.
    sign: [f64; PLANAR_MAX],
    placement: [Pose2; PLANAR_MAX],
    body: [Inertia2; PLANAR_MAX],
    pose: [Pose2; PLANAR_MAX],
    force: [[f64; 3]; PLANAR_MAX],
    mass: [[f64; PLANAR_MAX]; PLANAR_MAX],
}

impl PlanarChain {
    /// The chain's planar form, or None when it is not planar (an axis not exactly ±y
    /// in its joint frame, a placement rotation not exactly about y) or longer than
    /// [`PLANAR_MAX`]. Exact zeros are asked for, so the planar path computes the same
    /// products as the general one (to rounding).
    pub fn of(desc: &ArmDescription) -> Option<PlanarChain> {
        let n = desc.joints.len();
        if n == 0 || n > PLANAR_MAX {
            return None;
        }
        let mut c = PlanarChain {
            n,
            sign: [0.0; PLANAR_MAX],
            placement: [Pose2::default(); PLANAR_MAX],
            body: [Inertia2::default(); PLANAR_MAX],
            pose: [Pose2::default(); PLANAR_MAX],
            force: [[0.0; 3]; PLANAR_MAX],
            mass: [[0.0; PLANAR_MAX]; PLANAR_MAX],
        };
        for (i, j) in desc.joints.iter().enumerate() {
            let (a, r) = (j.axis, j.placement.rot);
            let axis_y = a.x == 0.0 && a.z == 0.0 && a.y.abs() == 1.0;
            let about_y = r[(1, 1)] == 1.0
                && r[(0, 1)] == 0.0
                && r[(2, 1)] == 0.0
                && r[(1, 0)] == 0.0
                && r[(1, 2)] == 0.0;
            if !(axis_y && about_y) {
                return None;
            }
            c.sign[i] = a.y;
            let p = j.placement.pos;
            c.placement[i] = Pose2 {
                r00: r[(0, 0)],
                r02: r[(0, 2)],
                r20: r[(2, 0)],
                r22: r[(2, 2)],
                px: p.x,
                pz: p.z,
            };
            let b = &j.body;
            c.body[i] = Inertia2 {
                m: b.mass,
                hx: b.h.x,
                hz: b.h.z,
                iyy: b.ibar[(1, 1)],
            };
        }
        Some(c)
    }

    /// The number of joints.
    pub fn dof(&self) -> usize {
        self.n
    }

    /// Each joint's pose in its parent at q (one sin-cos per joint).
    #[inline(always)]
    fn poses(&mut self, q: &[f64]) {
        for i in 0..self.n {
            let (s, c) = (self.sign[i] * q[i]).sin_cos();
            self.pose[i] = self.placement[i].turned(s, c);
        }
    }

    /// RNEA into `tau` (lengths unchecked, ≥ n): `dq`, `ddq` None for zero; `g` the
    /// world's gravity (x, z), m/s², or zeros. Leaves the poses at q for `crba`.
    pub fn rnea(
        &mut self,
        q: &[f64],
        dq: Option<&[f64]>,
        ddq: Option<&[f64]>,
        g: [f64; 2],
        tau: &mut [f64],
    ) {
        self.poses(q);
        let n = self.n;
        // the base's acceleration is −g (gravity as a fictitious upward acceleration)
        let (mut v, mut a) = ([0.0; 3], [0.0, -g[0], -g[1]]);
        for i in 0..n {
            let (x, s, body) = (&self.pose[i], self.sign[i], &self.body[i]);
            let (dqi, ddqi) = (dq.map_or(0.0, |d| d[i]), ddq.map_or(0.0, |d| d[i]));
            let mut vi = x.motion_to_child(v);
            let mut ai = x.motion_to_child(a);
            // a_i = X a_p + S ddq + v_i × S dq: (ω e_y) × (s e_y) = 0, v × (s e_y) =
            // (−v_z s, ·, v_x s), with v the linear velocity before the joint's turn
            ai[0] += s * ddqi;
            ai[1] -= vi[2] * s * dqi;
            ai[2] += vi[1] * s * dqi;
            vi[0] += s * dqi;
            let (h, ia) = (body.apply(vi), body.apply(ai));
            let c = cross_force(vi, h);
            self.force[i] = [ia[0] + c[0], ia[1] + c[1], ia[2] + c[2]];
            (v, a) = (vi, ai);
        }
        for i in (0..n).rev() {
            let f = self.force[i];
            tau[i] = self.sign[i] * f[0];
            if i > 0 {
                let p = self.pose[i].force_to_parent(f);
                let fp = &mut self.force[i - 1];
                fp[0] += p[0];
                fp[1] += p[1];
                fp[2] += p[2];
            }
        }
    }

    /// CRBA at the poses of the last `rnea` (or `poses`) into the mass buffer.
    fn crba_at_poses(&mut self) {
        let n = self.n;
        let mut comp = self.body;
        for i in (1..n).rev() {
            let up = comp[i].to_parent(&self.pose[i]);
            comp[i - 1] = comp[i - 1].add(&up);
        }
        for i in 0..n {
            let s = self.sign[i];
            let mut f = comp[i].apply([s, 0.0, 0.0]);
            self.mass[i][i] = s * f[0];
            for j in (0..i).rev() {
                f = self.pose[j + 1].force_to_parent(f);
                let mij = self.sign[j] * f[0];
                self.mass[i][j] = mij;
                self.mass[j][i] = mij;
            }
        }
    }

    /// M(q), row-major into `out` (n × n, unchecked).
    pub fn mass_matrix(&mut self, q: &[f64], out: &mut [f64]) {
        self.poses(q);
        self.crba_at_poses();
        let n = self.n;
        for r in 0..n {
            out[r * n..(r + 1) * n].copy_from_slice(&self.mass[r][..n]);
        }
    }

    /// ddq = M⁻¹ (tau − b(q, dq)) into `out`; false when M(q) is not positive definite.
    pub fn forward(
        &mut self,
        q: &[f64],
        dq: &[f64],
        tau: &[f64],
        g: [f64; 2],
        out: &mut [f64],
    ) -> bool {
        let n = self.n;
        self.rnea(q, Some(dq), None, g, out);
        for (o, t) in out[..n].iter_mut().zip(tau) {
            *o = t - *o;
        }
        self.crba_at_poses();
        cholesky_solve(&mut self.mass, n, &mut out[..n])
    }
}

/// Solves M x = b in place by Cholesky on the fixed-size buffer (M's lower triangle
/// becomes L; `model::cholesky_solve_in_place`'s algorithm, Golub & Van Loan Alg.
/// 4.2.1). False if a pivot is ≤ 0 or not finite.
#[inline(always)]
fn cholesky_solve(m: &mut [[f64; PLANAR_MAX]; PLANAR_MAX], n: usize, b: &mut [f64]) -> bool {
    for j in 0..n {
        let mut d = m[j][j];
        for k in 0..j {
            d -= m[j][k] * m[j][k];
        }
        if !(d > 0.0 && d.is_finite()) {
            return false;
        }
        let d = d.sqrt();
        m[j][j] = d;
        let inv = 1.0 / d;
        for i in j + 1..n {
            let mut v = m[i][j];
            for k in 0..j {
                v -= m[i][k] * m[j][k];
            }
            m[i][j] = v * inv;
        }
    }
    for i in 0..n {
        let mut v = b[i];
        for k in 0..i {
            v -= m[i][k] * b[k];
        }
        b[i] = v / m[i][i];
    }
    for i in (0..n).rev() {
        let mut v = b[i];
        for k in i + 1..n {
            v -= m[k][i] * b[k];
        }
        b[i] = v / m[i][i];
    }
    true
}
