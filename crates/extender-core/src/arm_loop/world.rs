//! The simulated arm, the person holding its handle and the environment its tool
//! touches, integrated together by RK4 (every force re-evaluated at each stage).
//!
//! - The arm: [`ArmModel`]'s forward dynamics (RNEA + CRBA + Cholesky) with each
//!   joint's URDF damping; the joint torques τ are held over a sample (a D/A converter).
//! - The person: the 3 × 3 impedance of `examples/arm3.toml`'s `[human]`, diagonal in
//!   (x, z, θ): M_h ẍ_h + D_h ẋ_h + K_h (x_h − x₀) = f_int(t) − f_h, where x_h is
//!   the person's hand and f_int the intention (`--human`, along `--push`); M_h, D_h,
//!   K_h from the model file's `human` (the design config's `[human]`), else
//!   [`Person::arm3`]. The hand holds the handle through the force sensor, a stiff
//!   spring-damper (grip: 300 kN/m, 1 kN s/m; 3 kN m/rad, 10 N m s/rad):
//!   f_h = K_g (x_h − x) + D_g (ẋ_h − ẋ) is what the sensor reads and what the arm
//!   feels. The design takes the grip as rigid (the person's impedance acts on the
//!   handle itself, problem.py), so the grip must be stiff enough for its mode to stay
//!   out of the controller's band: with pose 0's controller the linearized loop has
//!   unstable poles at 45 ± 119j rad/s with a 20 kN/m grip (damping K_g/300 s) and
//!   25 ± 246j with 100 kN/m, and the design's poles (slowest −0.0012 1/s) at 300 kN/m
//!   and 1 MN/m, continuous and sampled alike (tools/arm_loop_poles.py). The grip's
//!   fastest mode (≈ 5.7e3 1/s) wants RK4 steps of ≤ 0.25 ms: 4 substeps per sample.
//!   Measured against 16 substeps over 2 s of a 20 N push into a 12.5 kN/m spring
//!   (`tests::four_rk4_substeps_hold_the_sixteen_substep_trajectory`): 1 and 2
//!   substeps diverge (RK4's real-axis limit h |λ| ≤ 2.79), 3 hold q to 4.4e-8 rad and
//!   f_h to 1.9e-4 N, 4 to 4.6e-9 rad and 2.0e-5 N. Four are kept (a 2× stability
//!   margin where three leave 1.5×); each substep is cheap on the planar dynamics and
//!   kinematics (`arm::planar`).
//!   A finite grip keeps the person's mass out of the arm's mass matrix, so the arm's
//!   forward dynamics stay the URDF's.
//! - The environment ([`ArmEnvironment`]): a spring at the tool in the x-z plane, or
//!   a wire (a unilateral spring along a direction), anchored at the tool's start.
//!
//! Per step nothing is allocated: every buffer is made in [`ArmWorld::new`].

use super::{ArmFrame, ArmIo, ArmTruth, MAX_JOINTS};
use crate::arm::kinematics::{PlanarKinematics, TaskState};
use crate::arm::{ArmError, ArmModel};
use crate::io::IoError;
use crate::sim::HumanProfile;

/// The environment at the tool, anchored at the tool's start position x₀ (x-z plane).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum ArmEnvironment {
    /// Nothing.
    Free,
    /// f_e = −k P (x − x₀): isotropic in x-z (`normal` None) or along a unit normal
    /// (P = n nᵀ), N/m.
    Spring {
        /// Stiffness, N/m.
        k: f64,
        /// The unit direction (n_x, n_z), or None for both axes.
        normal: Option<[f64; 2]>,
    },
    /// A wire along the unit direction n: taut (f_e = −k (d − slack) n) only when the
    /// tool has moved d = nᵀ(x − x₀) > slack along it, slack otherwise.
    Wire {
        /// Stiffness when taut, N/m.
        k: f64,
        /// The unit direction (n_x, n_z).
        dir: [f64; 2],
        /// Slack, m.
        slack: f64,
    },
}

/// What `--env` accepts for an arm, in words.
pub const ARM_ENV_EXPECTED: &str =
    "free | spring:K_N_PER_M[:NX:NZ] | wire:K_N_PER_M:NX:NZ[:SLACK_M] (K >= 0, (NX, NZ) a direction in the x-z plane, normalised)";

fn unit(nx: f64, nz: f64) -> Option<[f64; 2]> {
    let r = nx.hypot(nz);
    (r.is_finite() && r > 1e-12).then(|| [nx / r, nz / r])
}

impl ArmEnvironment {
    /// Parses `--env` for an arm ([`ARM_ENV_EXPECTED`]); the error names the value.
    pub fn parse(spec: &str) -> Result<Self, String> {
        let bad = || format!("--env is `{spec}`; expected {ARM_ENV_EXPECTED}");
        let mut parts = spec.split(':');
        let kind = parts.next().unwrap_or("");
        let nums: Result<Vec<f64>, _> = parts.map(str::parse::<f64>).collect();
        let nums = nums.map_err(|_| bad())?;
        if nums.iter().any(|v| !v.is_finite()) || nums.first().is_some_and(|k| *k < 0.0) {
            return Err(bad());
        }
        match (kind, nums.as_slice()) {
            ("free", []) => Ok(ArmEnvironment::Free),
            ("spring", [k]) => Ok(ArmEnvironment::Spring {
                k: *k,
                normal: None,
            }),
            ("spring", [k, nx, nz]) => Ok(ArmEnvironment::Spring {
                k: *k,
                normal: Some(unit(*nx, *nz).ok_or_else(bad)?),
            }),
            ("wire", [k, nx, nz, rest @ ..]) if rest.len() <= 1 => {
                let slack = rest.first().copied().unwrap_or(0.0);
                if slack < 0.0 {
                    return Err(bad());
                }
                Ok(ArmEnvironment::Wire {
                    k: *k,
                    dir: unit(*nx, *nz).ok_or_else(bad)?,
                    slack,
                })
            }
            _ => Err(bad()),
        }
    }

    /// The force on the tool at displacement `d` = x − x₀ (x, z), N.
    #[inline]
    pub fn force(&self, d: [f64; 2]) -> [f64; 2] {
        match *self {
            ArmEnvironment::Free => [0.0; 2],
            ArmEnvironment::Spring { k, normal: None } => [-k * d[0], -k * d[1]],
            ArmEnvironment::Spring { k, normal: Some(n) } => {
                let s = -k * (n[0] * d[0] + n[1] * d[1]);
                [s * n[0], s * n[1]]
            }
            ArmEnvironment::Wire { k, dir: n, slack } => {
                let along = n[0] * d[0] + n[1] * d[1];
                let s = if along > slack {
                    -k * (along - slack)
                } else {
                    0.0
                };
                [s * n[0], s * n[1]]
            }
        }
    }
}

/// The person at the handle: a diagonal impedance in (x, z, θ) and an intention.
#[derive(Debug, Clone)]
pub struct Person {
    /// Mass: kg, kg, kg m².
    pub mass: [f64; 3],
    /// Damping: N s/m, N s/m, N m s/rad.
    pub damping: [f64; 3],
    /// Stiffness about the hand's start: N/m, N/m, N m/rad.
    pub stiffness: [f64; 3],
    /// The intention's magnitude over time, N (the `--human` profile).
    pub profile: HumanProfile,
    /// The unit direction of the intended force in (x, z).
    pub push: [f64; 2],
}

impl Person {
    /// The `[human]` table of examples/arm3.toml (the paper's 2.5 kg, 50 N s/m on x
    /// and z) with a profile along `push`: the default where a model file has no
    /// `human`.
    pub fn arm3(profile: HumanProfile, push: [f64; 2]) -> Self {
        Person {
            mass: [2.5, 2.5, 0.01],
            damping: [50.0, 50.0, 0.5],
            stiffness: [200.0, 200.0, 5.0],
            profile,
            push,
        }
    }
}

/// The simulated world's settings.
#[derive(Debug, Clone)]
pub struct ArmWorldConfig {
    /// The person at the handle.
    pub person: Person,
    /// The environment at the tool.
    pub env: ArmEnvironment,
    /// RK4 steps per sample (the sample's torques held).
    pub substeps: usize,
    /// Grip (force sensor) stiffness: N/m, N/m, N m/rad.
    pub grip_k: [f64; 3],
    /// Grip damping: N s/m, N s/m, N m s/rad.
    pub grip_d: [f64; 3],
}

impl ArmWorldConfig {
    /// The grip's default stiffness (module docs): N/m, N/m, N m/rad.
    pub const GRIP_K: [f64; 3] = [3.0e5, 3.0e5, 3.0e3];
    /// The grip's default damping: N s/m, N s/m, N m s/rad.
    pub const GRIP_D: [f64; 3] = [1.0e3, 1.0e3, 10.0];

    /// `person`, 4 substeps, the grip of the module docs.
    pub fn new(person: Person, env: ArmEnvironment) -> Self {
        ArmWorldConfig {
            person,
            env,
            substeps: 4,
            grip_k: Self::GRIP_K,
            grip_d: Self::GRIP_D,
        }
    }

    fn validate(&self) -> Result<(), ArmError> {
        let p = &self.person;
        let pos = |field: &'static str, v: &[f64; 3], strict: bool| {
            if v.iter()
                .all(|x| x.is_finite() && (*x > 0.0 || (!strict && *x == 0.0)))
            {
                Ok(())
            } else {
                Err(ArmError::Argument {
                    field,
                    value: format!("{v:?}"),
                    expected: if strict {
                        "three finite values > 0".into()
                    } else {
                        "three finite values >= 0".into()
                    },
                })
            }
        };
        pos("person mass", &p.mass, true)?;
        pos("person damping", &p.damping, false)?;
        pos("person stiffness", &p.stiffness, false)?;
        pos("grip stiffness", &self.grip_k, true)?;
        pos("grip damping", &self.grip_d, false)?;
        if !(1..=64).contains(&self.substeps) {
            return Err(ArmError::Argument {
                field: "substeps",
                value: self.substeps.to_string(),
                expected: "1..=64 RK4 steps per sample".into(),
            });
        }
        if unit(p.push[0], p.push[1]).is_none() {
            return Err(ArmError::Argument {
                field: "push",
                value: format!("{:?}", p.push),
                expected: "a direction (NX, NZ) in the x-z plane, not zero".into(),
            });
        }
        Ok(())
    }
}

/// State layout: q (n), dq (n), hand x_h (3), hand rate ẋ_h (3).
#[derive(Debug, Clone)]
struct Stages {
    x: Vec<f64>,
    stage: Vec<f64>,
    k: [Vec<f64>; 4],
    net: Vec<f64>,
    ddq: Vec<f64>,
    task: TaskState,
}

/// The arm, the person and the environment, stepped one sample at a time.
#[derive(Debug, Clone)]
pub struct ArmWorld {
    model: ArmModel,
    kin: PlanarKinematics,
    cfg: ArmWorldConfig,
    damping: Vec<f64>,
    x0: [f64; 3],
    push: [f64; 2],
    n: usize,
    s: Stages,
    t: f64,
    /// At the last sample: the grip force f_h, the environment force f_e.
    f_h: [f64; 3],
    f_e: [f64; 3],
}

impl ArmWorld {
    /// The arm at rest at `q0` (rad), the person's hand at the handle, relaxed.
    pub fn new(
        model: ArmModel,
        kin: PlanarKinematics,
        q0: &[f64],
        cfg: ArmWorldConfig,
    ) -> Result<Self, ArmError> {
        cfg.validate()?;
        let n = model.dof();
        if n > MAX_JOINTS || kin.dof() != n || q0.len() != n {
            return Err(ArmError::Argument {
                field: "q0",
                value: format!("of length {} for a {n}-joint model", q0.len()),
                expected: format!("one angle per joint, at most {MAX_JOINTS} joints"),
            });
        }
        let mut kin = kin;
        let mut task = kin.state();
        kin.eval(q0, &vec![0.0; n], &mut task);
        let dim = 2 * n + 6;
        let mut x = vec![0.0; dim];
        x[..n].copy_from_slice(q0);
        x[2 * n..2 * n + 3].copy_from_slice(&task.x);
        let z = || vec![0.0; dim];
        let push = unit(cfg.person.push[0], cfg.person.push[1]).unwrap_or([1.0, 0.0]);
        Ok(ArmWorld {
            damping: model
                .description()
                .joints
                .iter()
                .map(|j| j.damping)
                .collect(),
            model,
            kin,
            x0: task.x,
            push,
            n,
            s: Stages {
                x,
                stage: z(),
                k: [z(), z(), z(), z()],
                net: vec![0.0; n],
                ddq: vec![0.0; n],
                task,
            },
            cfg,
            t: 0.0,
            f_h: [0.0; 3],
            f_e: [0.0; 3],
        })
    }

    /// Joint angles, rad.
    pub fn q(&self) -> &[f64] {
        &self.s.x[..self.n]
    }

    /// Joint speeds, rad/s.
    pub fn dq(&self) -> &[f64] {
        &self.s.x[self.n..2 * self.n]
    }

    /// Time, s.
    pub fn time(&self) -> f64 {
        self.t
    }

    /// The tool's start (x, z, θ): the environment's anchor and the person's rest.
    pub fn x0(&self) -> [f64; 3] {
        self.x0
    }

    /// The grip force f_h and the environment force f_e at the current state: N, N, N m.
    pub fn forces(&self) -> ([f64; 3], [f64; 3]) {
        (self.f_h, self.f_e)
    }

    /// The model (for g(q) and M(q)).
    pub fn model_mut(&mut self) -> &mut ArmModel {
        &mut self.model
    }

    /// The tool's task state at the current state (x, ẋ, J).
    pub fn task(&mut self) -> &TaskState {
        let n = self.n;
        let (q, dq) = self.s.x.split_at(n);
        self.kin.eval(q, &dq[..n], &mut self.s.task);
        &self.s.task
    }

    /// The environment's torques Jᵀ f_e at the current state, N m, into `out`.
    pub fn tau_e(&mut self, out: &mut [f64]) {
        let f = self.f_e;
        let jac = &self.task().jac;
        for (o, c) in out.iter_mut().zip(jac) {
            *o = c[0] * f[0] + c[1] * f[1] + c[2] * f[2];
        }
    }

    /// Forces at the stage state `x` (time `t`): grip and environment into `f_h`, `f_e`.
    fn forces_at(&mut self, which: usize, t: f64) -> ([f64; 3], [f64; 3]) {
        let n = self.n;
        let x = if which == 0 { &self.s.x } else { &self.s.stage };
        self.kin.eval(&x[..n], &x[n..2 * n], &mut self.s.task);
        let (xh, vh) = (&x[2 * n..2 * n + 3], &x[2 * n + 3..]);
        let tk = &self.s.task;
        let mut f_h = [0.0; 3];
        for a in 0..3 {
            f_h[a] =
                self.cfg.grip_k[a] * (xh[a] - tk.x[a]) + self.cfg.grip_d[a] * (vh[a] - tk.xd[a]);
        }
        let fe = self
            .cfg
            .env
            .force([tk.x[0] - self.x0[0], tk.x[1] - self.x0[1]]);
        let _ = t;
        (f_h, [fe[0], fe[1], 0.0])
    }

    /// The state derivative at `stage` (or the state) into k[slot].
    fn derivative(
        &mut self,
        which: usize,
        slot: usize,
        t: f64,
        tau: &[f64],
    ) -> Result<(), ArmError> {
        let n = self.n;
        let (f_h, f_e) = self.forces_at(which, t);
        let f = [f_h[0] + f_e[0], f_h[1] + f_e[1], f_h[2] + f_e[2]];
        let x = if which == 0 { &self.s.x } else { &self.s.stage };
        for i in 0..n {
            let c = self.s.task.jac[i];
            self.s.net[i] =
                tau[i] - self.damping[i] * x[n + i] + c[0] * f[0] + c[1] * f[1] + c[2] * f[2];
        }
        self.model
            .forward_into(&x[..n], &x[n..2 * n], &self.s.net, &mut self.s.ddq)?;
        let x = if which == 0 { &self.s.x } else { &self.s.stage };
        let p = &self.cfg.person;
        let u_n = p.profile.at(t);
        let f_int = [u_n * self.push[0], u_n * self.push[1], 0.0];
        let k = &mut self.s.k[slot];
        k[..n].copy_from_slice(&x[n..2 * n]);
        k[n..2 * n].copy_from_slice(&self.s.ddq);
        for a in 0..3 {
            let (xh, vh) = (x[2 * n + a], x[2 * n + 3 + a]);
            k[2 * n + a] = vh;
            k[2 * n + 3 + a] =
                (f_int[a] - p.damping[a] * vh - p.stiffness[a] * (xh - self.x0[a]) - f_h[a])
                    / p.mass[a];
        }
        Ok(())
    }

    /// Evaluates the dynamics once at the current state into the first RK4 stage's
    /// scratch (which the next [`step`](Self::step) overwrites before reading), so
    /// that the model's code and data are in cache when a real-time sample steps the
    /// world: the results of every later call are the same to the bit (a test).
    pub fn warm(&mut self) {
        let zero = [0.0; MAX_JOINTS];
        let _ = self.derivative(0, 0, self.t, &zero[..self.n]);
    }

    /// One sample of `dt` s with the joint torques `tau` (N m) held: `substeps` RK4
    /// steps. Fails on a wrong length, a non-finite torque or a pose where M(q) is
    /// not positive definite.
    pub fn step(&mut self, tau: &[f64], dt: f64) -> Result<(), ArmError> {
        if tau.len() != self.n || tau.iter().any(|v| !v.is_finite()) {
            return Err(ArmError::Argument {
                field: "tau",
                value: format!("{tau:?}"),
                expected: format!("{} finite torques, N m", self.n),
            });
        }
        if !(dt > 0.0 && dt.is_finite()) {
            return Err(ArmError::Argument {
                field: "dt",
                value: format!("{dt}"),
                expected: "a step > 0 s".into(),
            });
        }
        let h = dt / self.cfg.substeps as f64;
        for _ in 0..self.cfg.substeps {
            for (slot, a) in [(0usize, 0.0), (1, 0.5), (2, 0.5), (3, 1.0)] {
                if slot > 0 {
                    let (k, st, x) = (&self.s.k[slot - 1], &mut self.s.stage, &self.s.x);
                    for ((s, xi), ki) in st.iter_mut().zip(x).zip(k) {
                        *s = xi + a * h * ki;
                    }
                }
                self.derivative(usize::from(slot > 0), slot, self.t + a * h, tau)?;
            }
            let k = &self.s.k;
            for (i, xi) in self.s.x.iter_mut().enumerate() {
                *xi += h / 6.0 * (k[0][i] + 2.0 * k[1][i] + 2.0 * k[2][i] + k[3][i]);
            }
            self.t += h;
        }
        let (f_h, f_e) = self.forces_at(0, self.t);
        (self.f_h, self.f_e) = (f_h, f_e);
        Ok(())
    }
}

/// The world as the loop's plant: frames of the encoders and the handle's sensor,
/// torques held for one sample, the world's truth for the log. A failed step (a
/// non-finite torque cannot reach it: the pipeline checks) is an I/O error.
#[derive(Debug, Clone)]
pub struct ArmSimIo {
    world: ArmWorld,
    dt: f64,
    seq: u64,
    tau_e: [f64; MAX_JOINTS],
    /// The torques of the last write (the shadow's input), N m.
    last_tau: [f64; MAX_JOINTS],
    /// A copy of the world stepped in the warm-up (real time only, see `warm`).
    shadow: Option<Box<ArmWorld>>,
}

impl ArmSimIo {
    /// The world sampled every `dt` s.
    pub fn new(world: ArmWorld, dt: f64) -> Self {
        ArmSimIo {
            world,
            dt,
            seq: 0,
            tau_e: [0.0; MAX_JOINTS],
            last_tau: [0.0; MAX_JOINTS],
            shadow: None,
        }
    }

    /// The world.
    pub fn world(&self) -> &ArmWorld {
        &self.world
    }
}

impl ArmIo for ArmSimIo {
    fn read(&mut self) -> Result<Option<ArmFrame>, IoError> {
        let mut q = [0.0; MAX_JOINTS];
        let n = self.world.n;
        q[..n].copy_from_slice(self.world.q());
        Ok(Some(ArmFrame {
            seq: self.seq,
            q,
            f_h: self.world.f_h,
        }))
    }

    fn write(&mut self, tau: &[f64], _seq: u64) -> Result<(), IoError> {
        let k = tau.len().min(MAX_JOINTS);
        self.last_tau[..k].copy_from_slice(&tau[..k]);
        self.world.step(tau, self.dt).map_err(|e| IoError::Socket {
            op: "step the simulated arm".into(),
            source: std::io::Error::other(e.to_string()),
        })?;
        self.seq += 1;
        let n = self.world.n;
        let mut t = [0.0; MAX_JOINTS];
        self.world.tau_e(&mut t[..n]);
        self.tau_e = t;
        Ok(())
    }

    fn prepare_warm(&mut self) {
        self.shadow = Some(Box::new(self.world.clone()));
    }

    /// The world's dynamics evaluated once (its data in cache), and a whole sample of
    /// the shadow world stepped with the last torques: the step's code (16 dynamics
    /// evaluations, the RK4 sums) runs once before the deadline, on the shadow's state,
    /// never the world's.
    fn warm(&mut self) {
        self.world.warm();
        if let Some(s) = self.shadow.as_mut() {
            let _ = s.step(&self.last_tau[..self.world.n], self.dt);
        }
    }

    fn truth(&self) -> Option<ArmTruth> {
        let n = self.world.n;
        let mut dq = [0.0; MAX_JOINTS];
        dq[..n].copy_from_slice(self.world.dq());
        Some(ArmTruth {
            dq,
            tau_e: self.tau_e,
            f_e: self.world.f_e,
            x: self.world.s.task.x,
        })
    }
}
