//! The full extender simulator: the link of Eq. 2 ([`crate::plant`]) coupled
//! with the human arm (Eq. 1) and an environment, with the human-force sensor,
//! the amplifier's voltage saturation and the encoder.
//!
//! # Model (SI at the grip, lever arm 1 as the paper does: x = q)
//!
//! ```text
//! E u_m = J q̈ + D q̇ + Mg sin q + C sgn(q̇) + F_ex,   F_ex = f_e − f_h      (Eq. 2)
//! f_h   = u_n(t) − H(s) x,  H(s) = Hm s² + Hd s + Hk s/(s + 0.2)            (Eq. 1)
//! u_m   = clamp(u, ±u_sat)                                                 (amplifier)
//! ```
//!
//! The environment resists (f_e > 0 opposes positive motion), the human pushes.
//! The human's mass moves with the grip, so Hm is integrated jointly with J:
//! `(J + Hm) q̈ = E u_m + u_n − Hd q̇ − Hk w − f_e − (D q̇ + Mg sin q + friction)`,
//! through [`link_acceleration`] with `extra_inertia = Hm`. The human "spring"
//! Hk s/(s + 0.2) is realised with one state ξ: ξ̇ = 0.2 (x − ξ), w = x − ξ
//! (so w = s/(s + 0.2) x, and the spring washes out at DC as the paper's does).
//!
//! Energy: with u_n = 0 the arm is passive, with storage ½ Hm q̇² + ½ Hk w²:
//! the power the grip puts into it is Hm q̈ q̇ + Hd q̇² + Hk w (ẇ + 0.2 w), i.e.
//! d/dt(storage) + Hd q̇² + 0.2 Hk w² ≥ d/dt(storage). The tests check this balance.
//!
//! Environments (stiffness k N/m, damping c N s/m, offset x0 m):
//! - free space: f_e = 0;
//! - spring (bilateral): f_e = k (x − x0) + c ẋ;
//! - wire (unilateral, only pulls): slack for x ≤ x0; taut beyond, f_e =
//!   max(0, k (x − x0) + c ẋ) — it never pushes (the paper's Fig. 10 tension spring);
//! - contact at an offset: a wall at x0 on the side x0 lies (x0 ≥ 0: pushes back
//!   for x > x0; x0 < 0: for x < x0), f_e = ±max(0, k·penetration ± c ẋ): it
//!   never pulls the grip into the wall.
//!   The clamp keeps both unilateral models passive (storage ½ k pen²).
//!
//! The force sensor reports f_h + noise (seeded Gaussian); an optional analog
//! 2nd-order Butterworth models a sensor with its own bandwidth. The paper's Fs
//! (Sec. 4.2.5) is a digital filter on the host ("these filters are digital
//! filters on the host computer"), so by default it is applied in the runtime
//! ([`crate::runtime`]), not here: set `sensor_cutoff` only for a sensor that
//! is itself band-limited. The encoder quantises the angle ([`Encoder`]).
//!
//! Integration: classical RK4 ([`crate::integrate::rk4_step`]) with `substeps`
//! per sample; u is held over the sample (zero-order hold, as the DAC does);
//! u_n(t) is evaluated at every stage. Karnopp friction is resolved between
//! substeps ([`update_stuck`]). Everything is on the stack: a step allocates nothing.

use crate::integrate::rk4_step;
use crate::plant::{
    breakaway_force, link_acceleration, update_stuck, Encoder, LinkParams, PlantError,
};
use crate::runtime::{IoError, PlantIo, SensorFrame, Truth};
use thiserror::Error;

/// Why a simulator could not be built.
#[derive(Debug, Error, PartialEq)]
pub enum SimError {
    /// A parameter is outside its range.
    #[error("{field} is {value}; expected {expected}")]
    Invalid {
        /// The parameter.
        field: &'static str,
        /// Its value.
        value: f64,
        /// What is accepted.
        expected: String,
    },
    /// The link parameters were rejected.
    #[error(transparent)]
    Link(#[from] PlantError),
    /// A textual specification (CLI) could not be parsed.
    #[error("{field} is `{value}`; expected {expected}")]
    Spec {
        /// The option, e.g. "--env".
        field: &'static str,
        /// The text given.
        value: String,
        /// The accepted forms.
        expected: &'static str,
    },
}

fn invalid(field: &'static str, value: f64, expected: impl Into<String>) -> SimError {
    SimError::Invalid {
        field,
        value,
        expected: expected.into(),
    }
}

/// The human arm of Eq. 1: H(s) = hm s² + hd s + hk s/(s + 0.2).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HumanParams {
    /// Mass Hm, N s²/m (kg); nominal 2.5, range ±20 % (Sec. 4.2.2).
    pub hm: f64,
    /// Damping Hd, N s/m; nominal 50, range ±30 %.
    pub hd: f64,
    /// Spring gain Hk of Hk s/(s + 0.2), N/m; nominal 60, range ±30 %.
    pub hk: f64,
}

impl HumanParams {
    /// The nominal arm of Eq. 1 / Eq. 11.
    pub const NOMINAL: HumanParams = HumanParams {
        hm: 2.5,
        hd: 50.0,
        hk: 60.0,
    };
    /// The washout pole of the spring term, rad/s (Eq. 1).
    pub const SPRING_POLE: f64 = 0.2;

    /// Checks each parameter lies in the paper's range (Sec. 4.2.2: 20 %, 30 %, 30 %).
    pub fn validate(&self) -> Result<(), SimError> {
        let n = Self::NOMINAL;
        for (field, v, nom, rel) in [
            ("hm", self.hm, n.hm, 0.2),
            ("hd", self.hd, n.hd, 0.3),
            ("hk", self.hk, n.hk, 0.3),
        ] {
            let (lo, hi) = (nom * (1.0 - rel), nom * (1.0 + rel));
            if !(v.is_finite() && v >= lo - 1e-12 && v <= hi + 1e-12) {
                return Err(invalid(
                    field,
                    v,
                    format!(
                        "a value in [{lo}, {hi}] (nominal {nom} ± {}%, paper Sec. 4.2.2)",
                        rel * 100.0
                    ),
                ));
            }
        }
        Ok(())
    }
}

impl Default for HumanParams {
    fn default() -> Self {
        Self::NOMINAL
    }
}

/// The human's intentional force u_n(t), N.
#[derive(Debug, Clone, PartialEq)]
pub enum HumanProfile {
    /// No intention (a "sleeping" human: passive impedance only).
    Zero,
    /// amp·sin(omega t), N and rad/s.
    Sine {
        /// Amplitude, N.
        amp: f64,
        /// Frequency, rad/s.
        omega: f64,
    },
    /// 0 before `t0`, `amp` from `t0` on (N, s).
    Step {
        /// Amplitude, N.
        amp: f64,
        /// Start time, s.
        t0: f64,
    },
    /// Minimum-jerk reach from 0 to `amp` over [t0, t0 + duration]:
    /// amp·(10τ³ − 15τ⁴ + 6τ⁵), τ = (t − t0)/duration (Flash & Hogan 1985).
    Reach {
        /// Final force, N.
        amp: f64,
        /// Start, s.
        t0: f64,
        /// Duration, s.
        duration: f64,
    },
    /// A table of (t s, u_n N), linearly interpolated and held at both ends.
    Table {
        /// Times, s, strictly increasing.
        t: Vec<f64>,
        /// Forces, N.
        u: Vec<f64>,
    },
}

impl HumanProfile {
    /// u_n(t), N.
    #[inline]
    pub fn at(&self, t: f64) -> f64 {
        match self {
            HumanProfile::Zero => 0.0,
            HumanProfile::Sine { amp, omega } => amp * (omega * t).sin(),
            HumanProfile::Step { amp, t0 } => {
                if t >= *t0 {
                    *amp
                } else {
                    0.0
                }
            }
            HumanProfile::Reach { amp, t0, duration } => {
                let tau = ((t - t0) / duration).clamp(0.0, 1.0);
                amp * tau * tau * tau * (10.0 - 15.0 * tau + 6.0 * tau * tau)
            }
            HumanProfile::Table { t: ts, u } => {
                // Binary search: O(log n), no allocation.
                let i = ts.partition_point(|&x| x <= t);
                if i == 0 {
                    u[0]
                } else if i >= ts.len() {
                    u[ts.len() - 1]
                } else {
                    let (t0, t1) = (ts[i - 1], ts[i]);
                    u[i - 1] + (u[i] - u[i - 1]) * (t - t0) / (t1 - t0)
                }
            }
        }
    }

    /// Checks finiteness, durations and the table's ordering.
    pub fn validate(&self) -> Result<(), SimError> {
        let fin = |field: &'static str, v: f64| {
            if v.is_finite() {
                Ok(())
            } else {
                Err(invalid(field, v, "a finite value"))
            }
        };
        match self {
            HumanProfile::Zero => Ok(()),
            HumanProfile::Sine { amp, omega } => {
                fin("human.amp", *amp)?;
                fin("human.omega", *omega)
            }
            HumanProfile::Step { amp, t0 } => {
                fin("human.amp", *amp)?;
                fin("human.t0", *t0)
            }
            HumanProfile::Reach { amp, t0, duration } => {
                fin("human.amp", *amp)?;
                fin("human.t0", *t0)?;
                if !(*duration > 0.0 && duration.is_finite()) {
                    return Err(invalid(
                        "human.duration",
                        *duration,
                        "a finite duration > 0 s",
                    ));
                }
                Ok(())
            }
            HumanProfile::Table { t, u } => {
                if t.is_empty() || t.len() != u.len() {
                    return Err(invalid(
                        "human.table",
                        t.len() as f64,
                        format!("as many times as forces ({}), at least 1", u.len()),
                    ));
                }
                for (i, w) in t.windows(2).enumerate() {
                    if w[1].partial_cmp(&w[0]) != Some(std::cmp::Ordering::Greater) {
                        return Err(invalid(
                            "human.table.t",
                            w[1],
                            format!("strictly increasing times (row {})", i + 1),
                        ));
                    }
                }
                for &v in t.iter().chain(u) {
                    fin("human.table", v)?;
                }
                Ok(())
            }
        }
    }

    /// Parses the CLI form: `zero`, `sine:AMP:OMEGA`, `step:AMP[:T0]`,
    /// `reach:AMP:DURATION[:T0]`, `table:FILE.csv` (rows `t,u_n`; a header line is skipped).
    pub fn parse(spec: &str) -> Result<Self, SimError> {
        const EXPECTED: &str = "zero | sine:AMP_N:OMEGA_RAD_S | step:AMP_N[:T0_S] | reach:AMP_N:DURATION_S[:T0_S] | table:FILE.csv";
        let bad = || SimError::Spec {
            field: "--human",
            value: spec.to_string(),
            expected: EXPECTED,
        };
        let parts: Vec<&str> = spec.split(':').collect();
        let num = |i: usize| -> Result<f64, SimError> {
            parts
                .get(i)
                .and_then(|s| s.trim().parse::<f64>().ok())
                .ok_or_else(bad)
        };
        let p = match (parts[0], parts.len()) {
            ("zero", 1) => HumanProfile::Zero,
            ("sine", 3) => HumanProfile::Sine {
                amp: num(1)?,
                omega: num(2)?,
            },
            ("step", 2) => HumanProfile::Step {
                amp: num(1)?,
                t0: 0.0,
            },
            ("step", 3) => HumanProfile::Step {
                amp: num(1)?,
                t0: num(2)?,
            },
            ("reach", 3) => HumanProfile::Reach {
                amp: num(1)?,
                duration: num(2)?,
                t0: 0.0,
            },
            ("reach", 4) => HumanProfile::Reach {
                amp: num(1)?,
                duration: num(2)?,
                t0: num(3)?,
            },
            ("table", n) if n >= 2 => {
                let path = &spec["table:".len()..];
                // Capped read of a regular file: a FIFO or /dev/zero is refused at once.
                let bytes = crate::bounded_read::read_capped(
                    std::path::Path::new(path),
                    crate::format::MAX_FILE_BYTES,
                )
                .map_err(|e| SimError::Spec {
                    field: "--human",
                    value: format!("{spec} ({e})"),
                    expected: "a readable CSV file of rows `t,u_n` (at most 64 MiB)",
                })?;
                let text = String::from_utf8(bytes).map_err(|e| SimError::Spec {
                    field: "--human",
                    value: format!("{spec} (not UTF-8 text: {e})"),
                    expected: "a CSV file of rows `t,u_n`",
                })?;
                let (mut t, mut u) = (Vec::new(), Vec::new());
                for (i, line) in text.lines().enumerate() {
                    let line = line.trim();
                    if line.is_empty() || line.starts_with('#') {
                        continue;
                    }
                    let mut it = line.split(',').map(|s| s.trim().parse::<f64>());
                    match (it.next(), it.next()) {
                        (Some(Ok(a)), Some(Ok(b))) => {
                            t.push(a);
                            u.push(b);
                        }
                        _ if i == 0 => continue, // header
                        _ => {
                            return Err(SimError::Spec {
                                field: "--human",
                                value: format!("{path} line {}: `{line}`", i + 1),
                                expected: "rows of two numbers `t,u_n` (s, N)",
                            })
                        }
                    }
                }
                HumanProfile::Table { t, u }
            }
            _ => return Err(bad()),
        };
        p.validate()?;
        Ok(p)
    }
}

/// The environment the grip meets; f_e > 0 resists positive motion.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Environment {
    /// Free space.
    Free,
    /// Bilateral spring-damper about `x0`.
    Spring {
        /// Stiffness, N/m.
        k: f64,
        /// Damping, N s/m.
        c: f64,
        /// Rest position, m.
        x0: f64,
    },
    /// A wire, slack up to `x0`, that only pulls.
    Wire {
        /// Stiffness when taut, N/m.
        k: f64,
        /// Damping when taut, N s/m.
        c: f64,
        /// Slack length (position where it becomes taut), m.
        x0: f64,
    },
    /// A wall at `x0` on its own side of the origin, that only pushes.
    Contact {
        /// Contact stiffness, N/m.
        k: f64,
        /// Contact damping, N s/m.
        c: f64,
        /// Wall position, m.
        x0: f64,
    },
}

impl Environment {
    /// f_e(x, ẋ), N.
    #[inline]
    pub fn force(&self, x: f64, xd: f64) -> f64 {
        match *self {
            Environment::Free => 0.0,
            Environment::Spring { k, c, x0 } => k * (x - x0) + c * xd,
            Environment::Wire { k, c, x0 } => {
                if x > x0 {
                    (k * (x - x0) + c * xd).max(0.0)
                } else {
                    0.0
                }
            }
            Environment::Contact { k, c, x0 } => {
                if x0 >= 0.0 {
                    if x > x0 {
                        (k * (x - x0) + c * xd).max(0.0)
                    } else {
                        0.0
                    }
                } else if x < x0 {
                    -(k * (x0 - x) - c * xd).max(0.0)
                } else {
                    0.0
                }
            }
        }
    }

    /// Stored elastic energy, J (½ k · deflection²; 0 when slack).
    pub fn energy(&self, x: f64) -> f64 {
        match *self {
            Environment::Free => 0.0,
            Environment::Spring { k, x0, .. } => 0.5 * k * (x - x0).powi(2),
            Environment::Wire { k, x0, .. } => 0.5 * k * (x - x0).max(0.0).powi(2),
            Environment::Contact { k, x0, .. } => {
                let pen = if x0 >= 0.0 {
                    (x - x0).max(0.0)
                } else {
                    (x0 - x).max(0.0)
                };
                0.5 * k * pen * pen
            }
        }
    }

    /// Checks k ≥ 0, c ≥ 0, x0 finite.
    pub fn validate(&self) -> Result<(), SimError> {
        match *self {
            Environment::Free => Ok(()),
            Environment::Spring { k, c, x0 }
            | Environment::Wire { k, c, x0 }
            | Environment::Contact { k, c, x0 } => {
                if !(k >= 0.0 && k.is_finite()) {
                    return Err(invalid("env.k", k, "a finite stiffness >= 0 N/m"));
                }
                if !(c >= 0.0 && c.is_finite()) {
                    return Err(invalid("env.c", c, "a finite damping >= 0 N s/m"));
                }
                if !x0.is_finite() {
                    return Err(invalid("env.x0", x0, "a finite position (m)"));
                }
                Ok(())
            }
        }
    }

    /// Parses the CLI form: `free`, `spring:K[:C[:X0]]`, `wire:K[:X0[:C]]`, `contact:K:X0[:C]`
    /// (K N/m, C N s/m, X0 m).
    pub fn parse(spec: &str) -> Result<Self, SimError> {
        const EXPECTED: &str =
            "free | spring:K_N_PER_M[:C_NS_PER_M[:X0_M]] | wire:K[:X0_M[:C]] | contact:K:X0_M[:C]";
        let bad = || SimError::Spec {
            field: "--env",
            value: spec.to_string(),
            expected: EXPECTED,
        };
        let parts: Vec<&str> = spec.split(':').collect();
        let num = |i: usize, default: Option<f64>| -> Result<f64, SimError> {
            match parts.get(i) {
                Some(s) => s.trim().parse::<f64>().map_err(|_| bad()),
                None => default.ok_or_else(bad),
            }
        };
        let e = match (parts[0], parts.len()) {
            ("free", 1) => Environment::Free,
            ("spring", 2..=4) => Environment::Spring {
                k: num(1, None)?,
                c: num(2, Some(0.0))?,
                x0: num(3, Some(0.0))?,
            },
            ("wire", 2..=4) => Environment::Wire {
                k: num(1, None)?,
                x0: num(2, Some(0.0))?,
                c: num(3, Some(0.0))?,
            },
            ("contact", 3..=4) => Environment::Contact {
                k: num(1, None)?,
                x0: num(2, None)?,
                c: num(3, Some(0.0))?,
            },
            _ => return Err(bad()),
        };
        e.validate()?;
        Ok(e)
    }
}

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

/// A small, deterministic PRNG: xorshift64* (Vigna 2016, "An experimental
/// exploration of Marsaglia's xorshift generators"), with Box-Muller normals.
/// Hand-written: the sensor noise needs only a seeded stream, not the rand crate.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct XorShift64 {
    s: u64,
    spare: Option<f64>,
}

impl XorShift64 {
    /// A generator from `seed` (0 is remapped: the state must be non-zero).
    pub fn new(seed: u64) -> Self {
        // SplitMix64 scramble of the seed, so nearby seeds give unrelated streams.
        let mut z = seed.wrapping_add(0x9E37_79B9_7F4A_7C15);
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^= z >> 31;
        XorShift64 {
            s: if z == 0 { 0x2545_F491_4F6C_DD1D } else { z },
            spare: None,
        }
    }
    /// Next 64 random bits.
    #[inline]
    pub fn next_u64(&mut self) -> u64 {
        self.s ^= self.s >> 12;
        self.s ^= self.s << 25;
        self.s ^= self.s >> 27;
        self.s.wrapping_mul(0x2545_F491_4F6C_DD1D)
    }
    /// Uniform in (0, 1).
    #[inline]
    pub fn uniform(&mut self) -> f64 {
        ((self.next_u64() >> 11) as f64 + 0.5) / (1u64 << 53) as f64
    }
    /// Standard normal (Box-Muller, both values used).
    #[inline]
    pub fn normal(&mut self) -> f64 {
        if let Some(v) = self.spare.take() {
            return v;
        }
        let (u1, u2) = (self.uniform(), self.uniform());
        let r = (-2.0 * u1.ln()).sqrt();
        let a = std::f64::consts::TAU * u2;
        self.spare = Some(r * a.sin());
        r * a.cos()
    }
}

/// Mg sin q near a reference angle q₀ by the angle-addition formula,
/// sin q = sin q₀ cos δ + cos q₀ sin δ with δ = q − q₀ and the Taylor series of
/// cos δ to δ⁶ and sin δ to δ⁷ (truncation < 1e-15 for |δ| < 0.05 rad; beyond,
/// `sin` itself). One `sin_cos` per sample instead of a `sin` per RK4 stage: the
/// link moves far less than 0.05 rad in 1 ms (that would be 50 rad/s).
#[derive(Debug, Clone, Copy)]
struct Gravity {
    mg: f64,
    q0: f64,
    s0: f64,
    c0: f64,
}

impl Gravity {
    fn around(mg: f64, q0: f64) -> Self {
        let (s0, c0) = if mg == 0.0 { (0.0, 1.0) } else { q0.sin_cos() };
        Gravity { mg, q0, s0, c0 }
    }

    #[inline]
    fn torque(&self, q: f64) -> f64 {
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
    x: [f64; NX],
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

/// Faults injected between the simulator and the pipeline, for tests of the
/// safety paths (a perfect in-process plant has none).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Injection {
    /// Replace the angle of the frame at this sample by NaN.
    pub nan_at: Option<u64>,
    /// From this sample on, no frame arrives at all.
    pub silence_from: Option<u64>,
    /// Probability that a frame is lost.
    pub drop_prob: f64,
    /// Frames arrive this many samples late (0..=15).
    pub delay: usize,
    /// Seed of the drop decisions.
    pub seed: u64,
    /// Add this to the measured human force from `bias_from` on, N (over-force tests).
    pub bias: f64,
    /// Sample from which `bias` applies.
    pub bias_from: u64,
}

impl Default for Injection {
    fn default() -> Self {
        Injection {
            nan_at: None,
            silence_from: None,
            drop_prob: 0.0,
            delay: 0,
            seed: 7,
            bias: 0.0,
            bias_from: 0,
        }
    }
}

impl Injection {
    /// Checks drop_prob ∈ [0, 1], delay ≤ 15 samples, a finite bias.
    pub fn validate(&self) -> Result<(), SimError> {
        if !(0.0..=1.0).contains(&self.drop_prob) {
            return Err(invalid(
                "drop_prob",
                self.drop_prob,
                "a probability in [0, 1]",
            ));
        }
        if self.delay >= DELAY_SLOTS {
            return Err(invalid("delay", self.delay as f64, "0..=15 samples"));
        }
        if !self.bias.is_finite() {
            return Err(invalid("bias", self.bias, "a finite force (N)"));
        }
        Ok(())
    }
}

const DELAY_SLOTS: usize = 16;

/// The in-process simulator behind [`PlantIo`]: `read` returns the current
/// frame, `write` applies the voltage and advances one sample.
#[derive(Debug, Clone)]
pub struct SimIo {
    sim: Simulator,
    inj: Injection,
    rng: XorShift64,
    queue: [Option<SensorFrame>; DELAY_SLOTS],
}

impl SimIo {
    /// A perfect link between the simulator and the pipeline.
    pub fn new(sim: Simulator) -> Self {
        Self::with_injection(sim, Injection::default())
    }
    /// With injected faults (delay is capped at 15 samples).
    pub fn with_injection(sim: Simulator, mut inj: Injection) -> Self {
        inj.delay = inj.delay.min(DELAY_SLOTS - 1);
        SimIo {
            sim,
            rng: XorShift64::new(inj.seed),
            inj,
            queue: [None; DELAY_SLOTS],
        }
    }
    /// The simulator.
    pub fn simulator(&self) -> &Simulator {
        &self.sim
    }
}

impl PlantIo for SimIo {
    fn read(&mut self) -> Result<Option<SensorFrame>, IoError> {
        let k = self.sim.samples();
        let mut f = self.sim.frame();
        if self.inj.nan_at == Some(k) {
            f.q = f64::NAN;
        }
        if k >= self.inj.bias_from {
            f.f_h += self.inj.bias;
        }
        let lost = self.inj.silence_from.is_some_and(|s| k >= s)
            || (self.inj.drop_prob > 0.0 && self.rng.uniform() < self.inj.drop_prob);
        // A ring of DELAY_SLOTS frames: this sample's frame goes in at k, the one
        // sent `delay` samples ago comes out.
        let slot = (k as usize) % DELAY_SLOTS;
        self.queue[slot] = if lost { None } else { Some(f) };
        if (k as usize) < self.inj.delay {
            return Ok(None);
        }
        let out = (k as usize - self.inj.delay) % DELAY_SLOTS;
        Ok(self.queue[out].take())
    }

    fn write(&mut self, u: f64, _seq: u64) -> Result<(), IoError> {
        self.sim.step(u);
        Ok(())
    }

    fn truth(&self) -> Option<Truth> {
        Some(self.sim.truth())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn linear(env: Environment, profile: HumanProfile) -> ExtenderSimConfig {
        ExtenderSimConfig {
            env,
            profile,
            substeps: 8,
            ..Default::default()
        }
        .linear()
    }

    /// Energy balance with u = 0, u_n = 0: E(t) + ∫ dissipation = E(0) (trapezoid
    /// rule on 0.1 ms samples). Tolerance, relative to E(0): 1e-5 for the smooth
    /// spring (quadrature error ~(ω dt)²/12 ≈ 2e-6); 1e-4 for the unilateral
    /// models, whose force and dissipation jump at each engage/release, where both
    /// the trapezoid rule and RK4 drop to first order (O(dt) per switch).
    #[test]
    fn passive_energy_balance() {
        for env in [
            Environment::Spring {
                k: 4000.0,
                c: 20.0,
                x0: 0.0,
            },
            Environment::Wire {
                k: 8000.0,
                c: 30.0,
                x0: 0.01,
            },
            Environment::Contact {
                k: 12500.0,
                c: 0.0,
                x0: -0.01,
            },
        ] {
            let mut cfg = linear(env, HumanProfile::Zero);
            // Fine samples: the unilateral models switch, and the trapezoid rule
            // over a switch is only first-order accurate.
            cfg.dt = 1e-4;
            cfg.substeps = 2;
            let mut sim = Simulator::new(cfg).unwrap();
            // Initial kinetic energy: a push from the previous sample.
            sim.x[1] = 0.3;
            sim.x[0] = 0.002;
            let e0 = sim.energy();
            let mut dissipated = 0.0;
            let mut p_prev = sim.dissipation();
            for _ in 0..30_000 {
                sim.step(0.0);
                let p = sim.dissipation();
                assert!(p >= -1e-9, "dissipation {p} < 0 for {env:?}");
                dissipated += 0.5 * (p + p_prev) * 1e-4;
                p_prev = p;
            }
            let balance = sim.energy() + dissipated;
            let tol = if matches!(env, Environment::Spring { .. }) {
                1e-5
            } else {
                1e-4
            };
            assert!(
                (balance - e0).abs() < tol * e0,
                "{env:?}: E0 {e0} vs {balance}"
            );
            assert!(sim.energy() < 0.2 * e0, "energy decays");
        }
    }

    /// The gravity series against `sin` (1e-15 relative to Mg, |δ| < 0.05 rad).
    #[test]
    fn gravity_series_matches_sin() {
        for &q0 in &[-2.0, -0.3, 0.0, 0.7, 3.0] {
            let g = Gravity::around(35.01, q0);
            for i in -100..=100 {
                let q = q0 + 0.06 * i as f64 / 100.0;
                let err = (g.torque(q) - 35.01 * f64::sin(q)).abs();
                assert!(err < 1e-15 * 35.01 * 4.0, "q0 {q0} q {q}: {err:e}");
            }
        }
    }

    /// Gravity stores Mg (1 − cos q): a swing with the human and a spring keeps
    /// E + ∫ dissipation constant (same quadrature as the passive test, 1e-5).
    #[test]
    fn energy_balance_with_gravity() {
        let mut cfg = linear(
            Environment::Spring {
                k: 500.0,
                c: 0.0,
                x0: 0.0,
            },
            HumanProfile::Zero,
        );
        cfg.link.mg = 35.01;
        cfg.dt = 1e-4;
        cfg.substeps = 2;
        cfg.q0 = 0.8;
        let mut sim = Simulator::new(cfg).unwrap();
        let e0 = sim.energy();
        let (mut dissipated, mut p_prev) = (0.0, sim.dissipation());
        for _ in 0..30_000 {
            sim.step(0.0);
            let p = sim.dissipation();
            dissipated += 0.5 * (p + p_prev) * 1e-4;
            p_prev = p;
        }
        let balance = sim.energy() + dissipated;
        assert!((balance - e0).abs() < 1e-5 * e0, "E0 {e0} vs {balance}");
        assert!(sim.state()[0].abs() < 0.8, "it swung down");
    }

    /// Static equilibrium under a constant intention: the washout removes the
    /// human spring at DC, so u_n = k_e x in a spring (closed form, 1e-6 N).
    #[test]
    fn static_equilibrium_in_a_spring() {
        let cfg = linear(
            Environment::Spring {
                k: 5000.0,
                c: 0.0,
                x0: 0.0,
            },
            HumanProfile::Step { amp: 20.0, t0: 0.0 },
        );
        let mut sim = Simulator::new(cfg).unwrap();
        for _ in 0..80_000 {
            sim.step(0.0);
        }
        let t = sim.truth();
        assert!((t.q - 20.0 / 5000.0).abs() < 1e-9, "{}", t.q);
        assert!((t.f_e - 20.0).abs() < 1e-5 && (t.f_h - 20.0).abs() < 1e-5);
    }

    #[test]
    fn unilateral_models_never_pull_or_push_the_wrong_way() {
        let w = Environment::Wire {
            k: 1000.0,
            c: 50.0,
            x0: 0.1,
        };
        assert_eq!(w.force(0.05, 1.0), 0.0);
        assert_eq!(
            w.force(0.11, -10.0),
            0.0,
            "fast release: slack, never pushes"
        );
        assert!((w.force(0.2, 0.0) - 100.0).abs() < 1e-12);
        let c = Environment::Contact {
            k: 1000.0,
            c: 0.0,
            x0: -0.1,
        };
        assert!((c.force(-0.2, 0.0) + 100.0).abs() < 1e-12);
        assert_eq!(c.force(0.0, 0.0), 0.0);
    }

    #[test]
    fn profiles() {
        let r = HumanProfile::Reach {
            amp: 10.0,
            t0: 1.0,
            duration: 2.0,
        };
        assert_eq!(r.at(0.5), 0.0);
        assert!(
            (r.at(2.0) - 5.0).abs() < 1e-12,
            "min-jerk is symmetric: half way at mid-time"
        );
        assert_eq!(r.at(4.0), 10.0);
        let t = HumanProfile::Table {
            t: vec![0.0, 1.0, 3.0],
            u: vec![0.0, 2.0, -2.0],
        };
        assert_eq!(
            (t.at(-1.0), t.at(0.5), t.at(2.0), t.at(9.0)),
            (0.0, 1.0, 0.0, -2.0)
        );
        assert!(HumanProfile::Table {
            t: vec![0.0, 0.0],
            u: vec![1.0, 2.0]
        }
        .validate()
        .is_err());
    }

    #[test]
    fn parsing_errors_name_the_option() {
        assert_eq!(
            Environment::parse("spring:4000").unwrap(),
            Environment::Spring {
                k: 4000.0,
                c: 0.0,
                x0: 0.0
            }
        );
        assert_eq!(
            Environment::parse("contact:1e4:0.02:5").unwrap(),
            Environment::Contact {
                k: 1e4,
                c: 5.0,
                x0: 0.02
            }
        );
        let e = Environment::parse("sprung:4000").unwrap_err().to_string();
        assert!(
            e.starts_with("--env is `sprung:4000`; expected free |"),
            "{e}"
        );
        assert!(Environment::parse("spring:-1")
            .unwrap_err()
            .to_string()
            .contains("env.k is -1"));
        assert_eq!(
            HumanProfile::parse("sine:10:6.5").unwrap(),
            HumanProfile::Sine {
                amp: 10.0,
                omega: 6.5
            }
        );
        assert!(HumanProfile::parse("sine:10")
            .unwrap_err()
            .to_string()
            .contains("--human"));
    }

    #[test]
    fn human_parameters_must_lie_in_their_ranges() {
        let mut h = HumanParams::NOMINAL;
        h.hm = 3.0;
        assert!(h.validate().is_ok());
        h.hm = 3.1;
        assert!(h
            .validate()
            .unwrap_err()
            .to_string()
            .starts_with("hm is 3.1; expected a value in [2, 3]"));
    }

    #[test]
    fn noise_is_seeded_and_normal() {
        let mut a = XorShift64::new(3);
        let mut b = XorShift64::new(3);
        let xs: Vec<f64> = (0..200_000).map(|_| a.normal()).collect();
        assert!(xs
            .iter()
            .zip((0..).map(|_| b.normal()))
            .all(|(x, y)| *x == y));
        let mean = xs.iter().sum::<f64>() / xs.len() as f64;
        let var = xs.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / xs.len() as f64;
        // Standard errors: 1/sqrt(N) = 0.0022 for the mean, sqrt(2/N) = 0.0032 for the variance; 5 sigma.
        assert!(
            mean.abs() < 0.011 && (var - 1.0).abs() < 0.016,
            "{mean} {var}"
        );
    }

    #[test]
    fn injection_delays_and_drops() {
        let sim = Simulator::new(linear(Environment::Free, HumanProfile::Zero)).unwrap();
        let mut io = SimIo::with_injection(
            sim,
            Injection {
                delay: 2,
                ..Default::default()
            },
        );
        assert_eq!(io.read().unwrap(), None);
        io.write(0.0, 0).unwrap();
        assert_eq!(io.read().unwrap(), None);
        io.write(0.0, 1).unwrap();
        assert_eq!(io.read().unwrap().map(|f| f.seq), Some(0));
        let sim = Simulator::new(linear(Environment::Free, HumanProfile::Zero)).unwrap();
        let mut io = SimIo::with_injection(
            sim,
            Injection {
                drop_prob: 0.05,
                ..Default::default()
            },
        );
        let mut lost = 0;
        for k in 0..20_000 {
            lost += io.read().unwrap().is_none() as u32;
            io.write(0.0, k).unwrap();
        }
        // Binomial(20000, 0.05): mean 1000, sd 31; 5 sd.
        assert!((845..1155).contains(&lost), "{lost}");
    }
}

/// Why a closed-loop simulation could not start.
#[derive(Debug, Error)]
pub enum ClosedLoopError {
    /// Simulator settings.
    #[error(transparent)]
    Sim(#[from] SimError),
    /// Pipeline settings or controller shape.
    #[error(transparent)]
    Pipeline(#[from] crate::runtime::PipelineError),
    /// Estimator settings.
    #[error(transparent)]
    Estimator(#[from] PlantError),
}

/// The estimator of a closed-loop run: the link it assumes (the identified X̂; the
/// plant's own link for a perfect identification), its filters and its dead zone.
#[derive(Debug, Clone, Copy)]
pub struct EstimatorSetup {
    /// Link parameters the estimator assumes.
    pub link: LinkParams,
    /// Filter, sω band and look-ahead settings.
    pub cfg: crate::estimator::EstimatorConfig,
    /// The static-friction dead zone (Eqs. 7-8).
    pub dead_zone: crate::estimator::DeadZone,
}

/// A closed-loop run at full speed: the same [`crate::runtime::run_loop`] as
/// `extender-rt run --plant sim`, with the link estimator built from `estimator`.
pub fn simulate_closed_loop(
    controller: crate::Controller,
    pipeline: crate::runtime::PipelineConfig,
    plant: ExtenderSimConfig,
    estimator: EstimatorSetup,
    injection: Injection,
    samples: u64,
) -> Result<(Vec<crate::runtime::LogRecord>, crate::runtime::RunStats), ClosedLoopError> {
    use crate::runtime::{run_loop, LinkEstimator, LoopConfig, Pipeline};
    injection.validate()?;
    let est = LinkEstimator::new(&estimator.cfg, &estimator.link, estimator.dead_zone)?;
    let mut p = Pipeline::new(pipeline, controller, est)?;
    let mut io = SimIo::with_injection(Simulator::new(plant)?, injection);
    let cfg = LoopConfig {
        samples,
        realtime: false,
        spin_ns: 0,
        period_ns: (pipeline.dt * 1e9).round() as u64,
    };
    let mut log = Vec::with_capacity(samples as usize);
    let stop = std::sync::atomic::AtomicBool::new(false);
    let stats = run_loop(&mut io, &mut p, &cfg, Some(&mut log), &stop);
    Ok((log, stats))
}

/// A controller from raw discrete matrices, with their shapes checked first
/// (`Controller::new` trusts its input; files are checked by the loader).
pub fn controller_from_matrices(
    ss: &crate::format::StateSpaceMatrices,
    dt: f64,
    limits: &[(Option<f64>, Option<f64>)],
) -> Result<crate::Controller, SimError> {
    let n = ss.a.rows;
    let p = ss.b.cols;
    let m = ss.c.rows;
    let shapes = [
        ("A", &ss.a, n, n),
        ("B", &ss.b, n, p),
        ("C", &ss.c, m, n),
        ("D", &ss.d, m, p),
    ];
    for (name, mat, r, c) in shapes {
        if mat.rows != r || mat.cols != c || mat.data.len() != r * c {
            return Err(SimError::Spec {
                field: "controller",
                value: format!(
                    "{name} of shape ({}, {}) with {} entries",
                    mat.rows,
                    mat.cols,
                    mat.data.len()
                ),
                expected: "A (n, n), B (n, p), C (m, n), D (m, p)",
            });
        }
    }
    if !(dt > 0.0 && dt.is_finite()) {
        return Err(invalid("dt", dt, "a finite period > 0 s"));
    }
    for (i, (lo, hi)) in limits.iter().enumerate() {
        if let (Some(lo), Some(hi)) = (lo, hi) {
            if lo > hi || lo.is_nan() || hi.is_nan() {
                return Err(invalid("limits", i as f64, "min <= max for every output"));
            }
        }
    }
    Ok(crate::Controller::new(ss, dt, limits))
}
