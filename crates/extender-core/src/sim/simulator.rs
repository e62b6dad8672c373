//! The coupled extender simulator (link + human + environment + sensors) and
//! its settings; the model is in the [module docs](super).

use super::environment::Environment;
use super::error::{invalid, SimError};
use super::human::{HumanParams, HumanProfile};
use super::rng::XorShift64;
use crate::integrate::rk4_step;
use crate::io::{SensorFrame, Truth};
use crate::plant::{breakaway_force, link_acceleration, update_stuck, Encoder, LinkParams};

/// Settings of the [`Simulator`].
#[derive(Debug, Clone, PartialEq)]
pub struct ExtenderSimConfig {
    /// The link (Eq. 2, Table 1).
    pub link: LinkParams,
    /// The human arm (Eq. 1).
    pub human: HumanParams,
    /// The human's intention u_n(t).
    pub profile: HumanProfile,
    /// The environment.
    pub env: Environment,
    /// Encoder (counts_per_rev 0 = no quantisation).
    pub encoder: Encoder,
    /// Standard deviation of the force-sensor noise, N (0 = none).
    pub noise_std: f64,
    /// Analog bandwidth of the force sensor, rad/s (2nd-order Butterworth), or None.
    pub sensor_cutoff: Option<f64>,
    /// RNG seed of the sensor noise.
    pub seed: u64,
    /// Amplifier saturation, V.
    pub u_sat: f64,
    /// Sample period, s.
    pub dt: f64,
    /// RK4 substeps per sample.
    pub substeps: usize,
    /// Karnopp stick velocity band, rad/s.
    pub v_stick: f64,
    /// Initial grip position, m.
    pub q0: f64,
}

impl Default for ExtenderSimConfig {
    fn default() -> Self {
        ExtenderSimConfig {
            link: LinkParams::table1(),
            human: HumanParams::NOMINAL,
            profile: HumanProfile::Zero,
            env: Environment::Free,
            encoder: Encoder::harmonic_drive(),
            noise_std: 0.0,
            sensor_cutoff: None,
            seed: 1,
            u_sat: 10.0,
            dt: 1e-3,
            substeps: 4,
            v_stick: 1e-6,
            q0: 0.0,
        }
    }
}

impl ExtenderSimConfig {
    /// The linear case: no friction (C = F_s^max = 0), no gravity, no quantisation.
    pub fn linear(mut self) -> Self {
        self.link.c = 0.0;
        self.link.fs_max = 0.0;
        self.link.mg = 0.0;
        self.encoder = Encoder { counts_per_rev: 0 };
        self.u_sat = f64::INFINITY;
        self
    }

    /// Checks every part.
    pub fn validate(&self) -> Result<(), SimError> {
        self.link.validate()?;
        self.human.validate()?;
        self.profile.validate()?;
        self.env.validate()?;
        if !(self.noise_std >= 0.0 && self.noise_std.is_finite()) {
            return Err(invalid(
                "noise_std",
                self.noise_std,
                "a finite standard deviation >= 0 N",
            ));
        }
        if !(self.dt > 0.0 && self.dt.is_finite()) {
            return Err(invalid("dt", self.dt, "a finite period > 0 s"));
        }
        if let Some(wc) = self.sensor_cutoff {
            if !(wc > 0.0 && wc.is_finite()) {
                return Err(invalid("sensor_cutoff", wc, "a finite cutoff > 0 rad/s"));
            }
        }
        if self.u_sat.is_nan() || self.u_sat <= 0.0 {
            return Err(invalid(
                "u_sat",
                self.u_sat,
                "a saturation > 0 V (inf = none)",
            ));
        }
        if self.substeps == 0 || self.substeps > 10_000 {
            return Err(invalid(
                "substeps",
                self.substeps as f64,
                "an integer in 1..=10000",
            ));
        }
        if !(self.v_stick >= 0.0 && self.v_stick.is_finite()) {
            return Err(invalid(
                "v_stick",
                self.v_stick,
                "a finite velocity >= 0 rad/s",
            ));
        }
        if !self.q0.is_finite() {
            return Err(invalid("q0", self.q0, "a finite position (m)"));
        }
        Ok(())
    }
}

/// Mg sin q near a reference angle q₀ by the angle-addition formula,
/// sin q = sin q₀ cos δ + cos q₀ sin δ with δ = q − q₀ and the Taylor series of
/// cos δ to δ⁶ and sin δ to δ⁷ (truncation < 1e-15 for |δ| < 0.05 rad; beyond,
/// `sin` itself). One `sin_cos` per sample instead of a `sin` per RK4 stage: the
/// link moves far less than 0.05 rad in 1 ms (that would be 50 rad/s).
#[derive(Debug, Clone, Copy)]
pub(super) struct Gravity {
    mg: f64,
    q0: f64,
    s0: f64,
    c0: f64,
}

impl Gravity {
    pub(super) fn around(mg: f64, q0: f64) -> Self {
        let (s0, c0) = if mg == 0.0 { (0.0, 1.0) } else { q0.sin_cos() };
        Gravity { mg, q0, s0, c0 }
    }

    #[inline]
    pub(super) fn torque(&self, q: f64) -> f64 {
        if self.mg == 0.0 {
            return 0.0;
        }
        let d = q - self.q0;
        if d.abs() >= 0.05 {
            return self.mg * q.sin();
        }
        let d2 = d * d;
        let sd = d * (1.0 - d2 / 6.0 * (1.0 - d2 / 20.0 * (1.0 - d2 / 42.0)));
        let cd = 1.0 - d2 / 2.0 * (1.0 - d2 / 12.0 * (1.0 - d2 / 30.0));
        self.mg * (self.s0 * cd + self.c0 * sd)
    }
}

/// State: q, q̇, ξ (human spring washout), sensor filter (2 states).
const NX: usize = 5;

/// The coupled extender simulator, stepped one sample at a time.
#[derive(Debug, Clone)]
pub struct Simulator {
    cfg: ExtenderSimConfig,
    /// The link with Mg = 0: gravity is added to the drive by [`Gravity`].
    link0: LinkParams,
    /// (sin, cos) of ω h/2 for a sine intention (h the substep), else (0, 1).
    half_turn: (f64, f64),
    pub(super) x: [f64; NX],
    stuck: bool,
    k: u64,
    u_prev: f64,
    rng: XorShift64,
    frame: SensorFrame,
    truth: Truth,
}

impl Simulator {
    /// A simulator at rest at q0 (the link starts stuck if it has static friction).
    pub fn new(cfg: ExtenderSimConfig) -> Result<Self, SimError> {
        cfg.validate()?;
        let mut s = Simulator {
            link0: LinkParams {
                mg: 0.0,
                ..cfg.link
            },
            half_turn: match cfg.profile {
                HumanProfile::Sine { omega, .. } => {
                    (omega * cfg.dt / cfg.substeps as f64 / 2.0).sin_cos()
                }
                _ => (0.0, 1.0),
            },
            x: [cfg.q0, 0.0, cfg.q0, 0.0, 0.0],
            stuck: breakaway_force(&cfg.link) > 0.0,
            k: 0,
            u_prev: 0.0,
            rng: XorShift64::new(cfg.seed),
            frame: SensorFrame {
                seq: 0,
                t_ns: 0,
                q: 0.0,
                f_h: 0.0,
            },
            truth: Truth::default(),
            cfg,
        };
        s.sample_outputs();
        Ok(s)
    }

    /// Settings.
    pub fn config(&self) -> &ExtenderSimConfig {
        &self.cfg
    }
    /// Time, s.
    pub fn time(&self) -> f64 {
        self.k as f64 * self.cfg.dt
    }
    /// Samples stepped.
    pub fn samples(&self) -> u64 {
        self.k
    }
    /// Full state [q, q̇, ξ, sensor filter ×2].
    pub fn state(&self) -> &[f64; NX] {
        &self.x
    }
    /// Whether static friction holds the link.
    pub fn stuck(&self) -> bool {
        self.stuck
    }
    /// The current sensor frame (encoder angle, human-force sensor with noise).
    pub fn frame(&self) -> SensorFrame {
        self.frame
    }
    /// The current ground truth.
    pub fn truth(&self) -> Truth {
        self.truth
    }

    /// Every force except the link's own (and the human's inertia), N: the
    /// `drive` of [`link_acceleration`].
    #[inline]
    /// `gravity` = Mg sin q (N m): it is moved into the drive so that the link
    /// functions see Mg = 0 and the sine is evaluated once per sample ([`Gravity`]);
    /// the net force they compare with F_b is unchanged.
    fn drive(
        cfg: &ExtenderSimConfig,
        eu: f64,
        u_n: f64,
        gravity: f64,
        x: &[f64; NX],
    ) -> (f64, f64, f64) {
        let h = &cfg.human;
        let f_h_static = u_n - h.hd * x[1] - h.hk * (x[0] - x[2]);
        let f_e = cfg.env.force(x[0], x[1]);
        (eu + f_h_static - f_e - gravity, f_h_static, f_e)
    }

    #[inline]
    #[allow(clippy::too_many_arguments)]
    fn rhs(
        cfg: &ExtenderSimConfig,
        link0: &LinkParams,
        g: &Gravity,
        eu: f64,
        stuck: bool,
        u_n: f64,
        x: &[f64; NX],
    ) -> [f64; NX] {
        let (drive, f_h_static, _) = Self::drive(cfg, eu, u_n, g.torque(x[0]), x);
        let qdd = link_acceleration(link0, cfg.human.hm, x[0], x[1], drive, stuck);
        let f_h = f_h_static - cfg.human.hm * qdd;
        // Sensor filter states: ωc²/(s² + √2 ωc s + ωc²) in controllable form.
        let (s1d, s2d) = match cfg.sensor_cutoff {
            Some(wc) => (
                x[4],
                wc * wc * (f_h - x[3]) - std::f64::consts::SQRT_2 * wc * x[4],
            ),
            None => (0.0, 0.0),
        };
        [
            x[1],
            qdd,
            HumanParams::SPRING_POLE * (x[0] - x[2]),
            s1d,
            s2d,
        ]
    }

    /// Sensor and truth at the current state; the forces use the voltage of the
    /// interval that just ended (the left limit at the sample instant).
    fn sample_outputs(&mut self) {
        let cfg = &self.cfg;
        let t = self.time();
        let u_m = self.u_prev.clamp(-cfg.u_sat, cfg.u_sat);
        let u_n = cfg.profile.at(t);
        let gravity = cfg.link.mg * self.x[0].sin();
        let (drive, f_h_static, f_e) = Self::drive(cfg, cfg.link.e * u_m, u_n, gravity, &self.x);
        let qdd = link_acceleration(
            &self.link0,
            cfg.human.hm,
            self.x[0],
            self.x[1],
            drive,
            self.stuck,
        );
        let f_h = f_h_static - cfg.human.hm * qdd;
        let sensed = if cfg.sensor_cutoff.is_some() {
            self.x[3]
        } else {
            f_h
        };
        let noise = if cfg.noise_std > 0.0 {
            cfg.noise_std * self.rng.normal()
        } else {
            0.0
        };
        self.frame = SensorFrame {
            seq: self.k,
            t_ns: (t * 1e9).round() as u64,
            q: cfg.encoder.quantise(self.x[0]),
            f_h: sensed + noise,
        };
        self.truth = Truth {
            q: self.x[0],
            qd: self.x[1],
            f_h,
            f_e,
            u_n,
            u_motor: u_m,
        };
    }

    /// Advances one sample with the voltage `u` (V) held; a non-finite `u` is
    /// treated as 0 V (an amplifier cannot output NaN). Allocates nothing.
    pub fn step(&mut self, u: f64) {
        let u = if u.is_finite() { u } else { 0.0 };
        let cfg = &self.cfg;
        let u_m = u.clamp(-cfg.u_sat, cfg.u_sat);
        let eu = cfg.link.e * u_m;
        let m = cfg.substeps;
        let h = cfg.dt / m as f64;
        let t0 = self.time();
        let can_stick = breakaway_force(&cfg.link) > 0.0;
        let link0 = &self.link0;
        let g = Gravity::around(cfg.link.mg, self.x[0]);
        // u_n(t) is needed at t, t + h/2 (twice) and t + h of every substep, and
        // again at t + h for the stick test: evaluate it once per stage time; a sine
        // advances by rotation (angle addition) instead of calling sin each time.
        let (sh, ch) = self.half_turn;
        let (mut sn, mut cs) = match cfg.profile {
            HumanProfile::Sine { omega, .. } => (omega * t0).sin_cos(),
            _ => (0.0, 1.0),
        };
        for i in 0..m {
            let ti = t0 + i as f64 * h;
            // The same expressions rk4_step uses for its stage times (exact equality).
            let (tm, te) = (ti + 0.5 * h, ti + h);
            let (u0, um, ue) = match cfg.profile {
                HumanProfile::Sine { amp, .. } => {
                    let (sm, cm) = (sn * ch + cs * sh, cs * ch - sn * sh);
                    let (se, ce) = (sm * ch + cm * sh, cm * ch - sm * sh);
                    let v = (amp * sn, amp * sm, amp * se);
                    (sn, cs) = (se, ce);
                    v
                }
                _ => (cfg.profile.at(ti), cfg.profile.at(tm), cfg.profile.at(te)),
            };
            let u_n = |t: f64| {
                if t == ti {
                    u0
                } else if t == tm {
                    um
                } else if t == te {
                    ue
                } else {
                    cfg.profile.at(t)
                }
            };
            let stuck = self.stuck;
            let qd_prev = self.x[1];
            self.x = rk4_step(
                |t, x: &[f64; NX]| Self::rhs(cfg, link0, &g, eu, stuck, u_n(t), x),
                ti,
                &self.x,
                h,
            );
            if !can_stick {
                continue; // no static or Coulomb friction: the link never sticks
            }
            let (drive, _, _) = Self::drive(cfg, eu, u_n(ti + h), g.torque(self.x[0]), &self.x);
            self.stuck = update_stuck(
                link0,
                self.x[0],
                qd_prev,
                self.x[1],
                drive,
                stuck,
                cfg.v_stick,
            );
            if self.stuck {
                self.x[1] = 0.0;
            }
        }
        self.k += 1;
        self.u_prev = u;
        self.sample_outputs();
    }

    /// Mechanical energy stored, J: kinetic (J + Hm) q̇²/2, gravity Mg(1 − cos q),
    /// the human spring Hk w²/2 and the environment's elastic energy.
    pub fn energy(&self) -> f64 {
        let c = &self.cfg;
        let w = self.x[0] - self.x[2];
        0.5 * (c.link.j + c.human.hm) * self.x[1].powi(2)
            + c.link.mg * (1.0 - self.x[0].cos())
            + 0.5 * c.human.hk * w * w
            + c.env.energy(self.x[0])
    }

    /// Power dissipated now, W: link and human damping, the washout of the human
    /// spring (0.2 Hk w²) and the environment's damping while it is engaged.
    pub fn dissipation(&self) -> f64 {
        let c = &self.cfg;
        let (q, qd) = (self.x[0], self.x[1]);
        let w = q - self.x[2];
        let f_e = c.env.force(q, qd);
        // Environment: power in minus the rate of its stored energy.
        let env_rate = match c.env {
            Environment::Free => 0.0,
            Environment::Spring { k, x0, .. } => k * (q - x0) * qd,
            Environment::Wire { k, x0, .. } => k * (q - x0).max(0.0) * qd,
            Environment::Contact { k, x0, .. } => {
                if x0 >= 0.0 {
                    k * (q - x0).max(0.0) * qd
                } else {
                    -k * (x0 - q).max(0.0) * qd
                }
            }
        };
        (c.link.d + c.human.hd) * qd * qd
            + HumanParams::SPRING_POLE * c.human.hk * w * w
            + (f_e * qd - env_rate)
            + c.link.c * qd.abs()
    }
}
