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
//! Cholesky solve, in a few dozen flops per body, on stack arrays sized by the joint
//! count as a const generic (no allocation; loops the compiler unrolls). Checked against the general path to 1e-12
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
    fn to_parent(self, x: &Pose2) -> Inertia2 {
        let (rhx, rhz) = (
            x.r00 * self.hx + x.r02 * self.hz,
            x.r20 * self.hx + x.r22 * self.hz,
        );
        Inertia2 {
            m: self.m,
            hx: rhx + self.m * x.px,
            hz: rhz + self.m * x.pz,
            iyy: self.iyy + 2.0 * (x.px * rhx + x.pz * rhz) + self.m * (x.px * x.px + x.pz * x.pz),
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

/// A planar chain's constants (placements, axis signs, bodies), made once at load.
#[derive(Debug, Clone, PartialEq)]
pub struct PlanarChain {
    n: usize,
    /// Each joint's axis sign: the axis is s e_y, s = ±1.
    sign: [f64; PLANAR_MAX],
    placement: [Pose2; PLANAR_MAX],
    body: [Inertia2; PLANAR_MAX],
}

/// Calls `$f::<N>` with N the chain's joint count (a compile-time loop bound for the
/// compiler to unroll and to drop bounds checks on the fixed-size locals).
macro_rules! by_dof {
    ($self:ident, $f:ident($($arg:expr),*)) => {
        match $self.n {
            1 => $self.$f::<1>($($arg),*),
            2 => $self.$f::<2>($($arg),*),
            3 => $self.$f::<3>($($arg),*),
            4 => $self.$f::<4>($($arg),*),
            5 => $self.$f::<5>($($arg),*),
            6 => $self.$f::<6>($($arg),*),
            7 => $self.$f::<7>($($arg),*),
            _ => $self.$f::<PLANAR_MAX>($($arg),*),
        }
    };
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
    fn poses<const N: usize>(&self, q: &[f64]) -> [Pose2; N] {
        let q = &q[..N];
        let mut pose = [Pose2::default(); N];
        for i in 0..N {
            let (s, c) = (self.sign[i] * q[i]).sin_cos();
            pose[i] = self.placement[i].turned(s, c);
        }
        pose
    }

    /// RNEA into `tau` (lengths unchecked, ≥ n): `dq`, `ddq` None for zero; `g` the
    /// world's gravity (x, z), m/s², or zeros.
    pub fn rnea(
        &self,
        q: &[f64],
        dq: Option<&[f64]>,
        ddq: Option<&[f64]>,
        g: [f64; 2],
        tau: &mut [f64],
    ) {
        by_dof!(self, rnea_n(q, dq, ddq, g, tau));
    }

    fn rnea_n<const N: usize>(
        &self,
        q: &[f64],
        dq: Option<&[f64]>,
        ddq: Option<&[f64]>,
        g: [f64; 2],
        tau: &mut [f64],
    ) {
        let pose = self.poses::<N>(q);
        let zero = [0.0; N];
        let dq = dq.map_or(&zero[..], |d| &d[..N]);
        let ddq = ddq.map_or(&zero[..], |d| &d[..N]);
        self.rnea_at::<N>(&pose, dq, ddq, g, &mut tau[..N]);
    }

    /// The RNEA's passes at the poses `pose` (Featherstone 2008, Table 5.1).
    #[inline(always)]
    fn rnea_at<const N: usize>(
        &self,
        pose: &[Pose2; N],
        dq: &[f64],
        ddq: &[f64],
        g: [f64; 2],
        tau: &mut [f64],
    ) {
        let (dq, ddq, tau) = (&dq[..N], &ddq[..N], &mut tau[..N]);
        let mut force = [[0.0; 3]; N];
        // the base's acceleration is −g (gravity as a fictitious upward acceleration)
        let (mut v, mut a) = ([0.0; 3], [0.0, -g[0], -g[1]]);
        for i in 0..N {
            let (x, s, body) = (&pose[i], self.sign[i], &self.body[i]);
            let mut vi = x.motion_to_child(v);
            let mut ai = x.motion_to_child(a);
            // a_i = X a_p + S ddq + v_i × S dq: (ω e_y) × (s e_y) = 0, v × (s e_y) =
            // (−v_z s, ·, v_x s), with v the linear velocity (the joint turns ω only)
            let sdq = s * dq[i];
            ai[0] += s * ddq[i];
            ai[1] -= vi[2] * sdq;
            ai[2] += vi[1] * sdq;
            vi[0] += sdq;
            let (h, ia) = (body.apply(vi), body.apply(ai));
            let c = cross_force(vi, h);
            force[i] = [ia[0] + c[0], ia[1] + c[1], ia[2] + c[2]];
            (v, a) = (vi, ai);
        }
        for i in (0..N).rev() {
            let f = force[i];
            tau[i] = self.sign[i] * f[0];
            if i > 0 {
                let p = pose[i].force_to_parent(f);
                let fp = &mut force[i - 1];
                fp[0] += p[0];
                fp[1] += p[1];
                fp[2] += p[2];
            }
        }
    }

    /// CRBA at the poses `pose` (Featherstone 2008, Table 6.2): M(q), symmetric.
    #[inline(always)]
    fn crba_at<const N: usize>(&self, pose: &[Pose2; N]) -> [[f64; N]; N] {
        let mut comp = [Inertia2::default(); N];
        comp.copy_from_slice(&self.body[..N]);
        for i in (1..N).rev() {
            let up = comp[i].to_parent(&pose[i]);
            comp[i - 1] = comp[i - 1].add(&up);
        }
        let mut mass = [[0.0; N]; N];
        for i in 0..N {
            let s = self.sign[i];
            let mut f = comp[i].apply([s, 0.0, 0.0]);
            mass[i][i] = s * f[0];
            for j in (0..i).rev() {
                f = pose[j + 1].force_to_parent(f);
                let mij = self.sign[j] * f[0];
                mass[i][j] = mij;
                mass[j][i] = mij;
            }
        }
        mass
    }

    /// M(q), row-major into `out` (n × n, unchecked).
    pub fn mass_matrix(&self, q: &[f64], out: &mut [f64]) {
        by_dof!(self, mass_matrix_n(q, out));
    }

    fn mass_matrix_n<const N: usize>(&self, q: &[f64], out: &mut [f64]) {
        let mass = self.crba_at::<N>(&self.poses::<N>(q));
        for (o, row) in out[..N * N].chunks_exact_mut(N).zip(&mass) {
            o.copy_from_slice(row);
        }
    }

    /// ddq = M⁻¹ (tau − b(q, dq)) into `out`; false when M(q) is not positive definite.
    /// One set of poses serves the RNEA and the CRBA.
    pub fn forward(
        &self,
        q: &[f64],
        dq: &[f64],
        tau: &[f64],
        g: [f64; 2],
        out: &mut [f64],
    ) -> bool {
        by_dof!(self, forward_n(q, dq, tau, g, out))
    }

    fn forward_n<const N: usize>(
        &self,
        q: &[f64],
        dq: &[f64],
        tau: &[f64],
        g: [f64; 2],
        out: &mut [f64],
    ) -> bool {
        let pose = self.poses::<N>(q);
        let (tau, out) = (&tau[..N], &mut out[..N]);
        self.rnea_at::<N>(&pose, dq, &[0.0; N], g, out);
        for (o, t) in out.iter_mut().zip(tau) {
            *o = t - *o;
        }
        let mut mass = self.crba_at::<N>(&pose);
        cholesky_solve::<N>(&mut mass, out)
    }
}

/// Solves M x = b in place by Cholesky (M's lower triangle becomes L;
/// `model::cholesky_solve_in_place`'s algorithm, Golub & Van Loan Alg. 4.2.1) on an
/// N × N array. False if a pivot is ≤ 0 or not finite.
#[inline(always)]
#[allow(clippy::needless_range_loop)] // the textbook's index form, row j against row i
fn cholesky_solve<const N: usize>(m: &mut [[f64; N]; N], b: &mut [f64]) -> bool {
    let b = &mut b[..N];
    for j in 0..N {
        let mut d = m[j][j];
        for k in 0..j {
            d -= m[j][k] * m[j][k];
        }
        if !(d > 0.0 && d.is_finite()) {
            return false;
        }
        let d = d.sqrt();
        m[j][j] = d;
        for i in j + 1..N {
            let mut v = m[i][j];
            for k in 0..j {
                v -= m[i][k] * m[j][k];
            }
            m[i][j] = v / d;
        }
    }
    for i in 0..N {
        let mut v = b[i];
        for k in 0..i {
            v -= m[i][k] * b[k];
        }
        b[i] = v / m[i][i];
    }
    for i in (0..N).rev() {
        let mut v = b[i];
        for k in i + 1..N {
            v -= m[k][i] * b[k];
        }
        b[i] = v / m[i][i];
    }
    true
}

/// The tool's planar task coordinates on a planar chain: (x, z, θ), their rates and the
/// Jacobian, as `kinematics::PlanarKinematics` computes them in 3-D, from the x-z
/// poses (θ = Σ s_i q_i plus the placements' constant pitch).
#[derive(Debug, Clone, PartialEq)]
pub struct PlanarTool {
    chain: PlanarChain,
    tool: Pose2,
    /// The tool's pitch at q = 0, wrapped to [−π, π) as `PlanarKinematics` wraps it:
    /// on a planar chain the pitch less Σ s_i q_i is this constant at every q.
    pitch0: f64,
}

impl PlanarTool {
    /// The planar form of the chain and its tool (None unless both are planar).
    /// `pitch0` is the tool's wrapped pitch at q = 0.
    pub fn of(desc: &ArmDescription, pitch0: f64) -> Option<PlanarTool> {
        let chain = PlanarChain::of(desc)?;
        let r = desc.tool.1.rot;
        let about_y = r[(1, 1)] == 1.0
            && r[(0, 1)] == 0.0
            && r[(2, 1)] == 0.0
            && r[(1, 0)] == 0.0
            && r[(1, 2)] == 0.0;
        let p = desc.tool.1.pos;
        about_y.then_some(PlanarTool {
            chain,
            tool: Pose2 {
                r00: r[(0, 0)],
                r02: r[(0, 2)],
                r20: r[(2, 0)],
                r22: r[(2, 2)],
                px: p.x,
                pz: p.z,
            },
            pitch0,
        })
    }

    /// (x, z, θ) into `x`, their rates into `xd`, the Jacobian's columns into `jac`
    /// (lengths unchecked: q, dq and jac hold one entry per joint).
    pub fn eval(
        &self,
        q: &[f64],
        dq: &[f64],
        x: &mut [f64; 3],
        xd: &mut [f64; 3],
        jac: &mut [[f64; 3]],
    ) {
        let c = &self.chain;
        by_dof!(c, tool_n(&self.tool, self.pitch0, q, dq, x, xd, jac));
    }
}

impl PlanarChain {
    #[allow(clippy::too_many_arguments)] // the task state's three outputs, unpacked
    fn tool_n<const N: usize>(
        &self,
        tool: &Pose2,
        pitch0: f64,
        q: &[f64],
        dq: &[f64],
        x: &mut [f64; 3],
        xd: &mut [f64; 3],
        jac: &mut [[f64; 3]],
    ) {
        let pose = self.poses::<N>(q);
        let (q, dq, jac) = (&q[..N], &dq[..N], &mut jac[..N]);
        // world ← joint i frames: R_w R_i, R_w p_i + p_w (the joint origins p_w)
        let mut world = Pose2 {
            r00: 1.0,
            r22: 1.0,
            ..Pose2::default()
        };
        let mut origin = [[0.0; 2]; N];
        let mut theta = 0.0;
        for i in 0..N {
            world = world.compose(&pose[i]);
            origin[i] = [world.px, world.pz];
            theta += self.sign[i] * q[i];
        }
        let t = world.compose(tool);
        *x = [t.px, t.pz, theta + pitch0];
        *xd = [0.0; 3];
        for i in 0..N {
            // (s e_y) × (p_tool − p_i) = (s d_z, ·, −s d_x); ω_y = s
            let s = self.sign[i];
            let col = [s * (t.pz - origin[i][1]), -s * (t.px - origin[i][0]), s];
            for a in 0..3 {
                xd[a] += col[a] * dq[i];
            }
            jac[i] = col;
        }
    }
}

impl Pose2 {
    /// `self * other`: other's child in self's parent.
    #[inline(always)]
    fn compose(&self, o: &Pose2) -> Pose2 {
        Pose2 {
            r00: self.r00 * o.r00 + self.r02 * o.r20,
            r02: self.r00 * o.r02 + self.r02 * o.r22,
            r20: self.r20 * o.r00 + self.r22 * o.r20,
            r22: self.r20 * o.r02 + self.r22 * o.r22,
            px: self.r00 * o.px + self.r02 * o.pz + self.px,
            pz: self.r20 * o.px + self.r22 * o.pz + self.pz,
        }
    }
}
