//! The extender link of the paper's Eq. 2 as a simulator:
//!
//! E u = J q̈ + D q̇ + Mg sin q + C sgn(q̇) + F_ex,
//!
//! with Karnopp stick-slip static friction up to F_s^max, an incremental encoder
//! (quantised angle), an external force given per sample or as a callback, and a
//! fixed-step RK4 integrator with substeps. Deterministic: no clocks, no RNG.
//!
//! # The Karnopp API (stable; the coupled simulator in `sim/` uses it)
//!
//! Forces are at the link (N m, or N at the grip with lever arm 1, as the paper
//! does); `drive` is **everything except the link's own forces**:
//! `drive = E u − F_ex` (plus any force of a body coupled to the link). The
//! link's own forces are J q̈, D q̇, Mg sin q and friction.
//!
//! - [`link_acceleration`]`(p, extra_inertia, q, qd, drive, stuck)` → q̈ (rad/s²).
//!   `extra_inertia` (kg m²) is added to J, for a body moving rigidly with the
//!   link (the human arm at the grip), so link + human + environment integrate as
//!   one state. While `stuck`, q̈ = 0 as long as static friction can hold the net
//!   force |drive − Mg sin q| ≤ F_b; otherwise the link breaks away.
//! - [`update_stuck`]`(p, q, qd_prev, qd, drive, stuck, v_stick)` → the new stuck
//!   flag, evaluated **between** integration steps: a sliding link sticks when its
//!   velocity crosses zero (or |q̇| < `v_stick`) while the net force is within
//!   F_b; a stuck link stays stuck while the net force is within F_b. When it
//!   returns `true`, the caller sets q̇ = 0.
//! - [`breakaway_force`]`(p)` = F_b = max(F_s^max, C): a link at rest with a net
//!   force below C cannot start moving whatever F_s^max is, so F_b is the static
//!   limit actually used.
//!
//! Usage per substep h (this is what [`LinkSim::step`] does):
//! ```
//! use extender_core::plant::{link_acceleration, update_stuck, LinkParams};
//! use extender_core::integrate::rk4_step;
//! let p = LinkParams::table1();
//! let (mut x, mut stuck) = ([0.3f64, 0.0], true);
//! let drive = 118.0 * 0.3; // E u with u = 0.3 V, no external force
//! for _ in 0..100 {
//!     let f = |_t: f64, s: &[f64; 2]| [s[1], link_acceleration(&p, 0.0, s[0], s[1], drive, stuck)];
//!     let qd_prev = x[1];
//!     x = rk4_step(f, 0.0, &x, 1e-4);
//!     stuck = update_stuck(&p, x[0], qd_prev, x[1], drive, stuck, 1e-6);
//!     if stuck { x[1] = 0.0; }
//! }
//! // 35.4 N m against Mg sin(0.3) = 10.3 N m: the link broke away and rises.
//! assert!(!stuck && x[1] > 0.0);
//! ```
//!
//! # Encoder
//! [`Encoder::harmonic_drive`] is the default: a 2000-line motor encoder read in
//! quadrature (×4) behind a 50:1 harmonic drive, 400 000 counts per link
//! revolution (1.57e-5 rad per count). Angles are truncated to whole counts
//! (floor), as an incremental counter does.

use crate::integrate::rk4_step;
use thiserror::Error;

/// Invalid link, encoder or simulation parameters; names the field and the value.
#[derive(Debug, Error, PartialEq)]
pub enum PlantError {
    /// A parameter is outside its allowed range.
    #[error("{field} is {value}; expected {expected}")]
    Invalid {
        /// The offending field.
        field: &'static str,
        /// Its value.
        value: f64,
        /// What was expected.
        expected: &'static str,
    },
    /// Two inputs of different length.
    #[error("{field} has length {got}; expected {expected} (the length of u)")]
    Length {
        /// The offending field.
        field: &'static str,
        /// Its length.
        got: usize,
        /// Required length.
        expected: usize,
    },
}

/// Parameters of one link (paper Eq. 2 and Table 1), SI at the link.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LinkParams {
    /// Inertia J of link and motor, N m s²/rad (kg m²).
    pub j: f64,
    /// Viscous friction D, N m s/rad.
    pub d: f64,
    /// Gravity torque amplitude Mg, N m (torque Mg sin q).
    pub mg: f64,
    /// Coulomb friction C, N m.
    pub c: f64,
    /// Voltage-to-torque gain E = K_t N / R, N m/V.
    pub e: f64,
    /// Static (stiction) friction limit F_s^max, N m (0: no stiction beyond C).
    pub fs_max: f64,
}

impl LinkParams {
    /// The identified elbow link of the paper's Table 1 (J = 4.48, D = 23.2,
    /// C = 14.54, Mg = 35.01, E = 118). The paper gives no F_s^max; 1.2 C is our choice.
    pub fn table1() -> Self {
        LinkParams {
            j: 4.48,
            d: 23.2,
            mg: 35.01,
            c: 14.54,
            e: 118.0,
            fs_max: 1.2 * 14.54,
        }
    }

    /// Checks every field: J, E > 0; D, C, F_s^max ≥ 0; Mg finite; all finite.
    pub fn validate(&self) -> Result<(), PlantError> {
        let check = |field: &'static str, value: f64, ok: bool, expected: &'static str| {
            if ok && value.is_finite() {
                Ok(())
            } else {
                Err(PlantError::Invalid {
                    field,
                    value,
                    expected,
                })
            }
        };
        check(
            "J",
            self.j,
            self.j > 0.0,
            "a finite value > 0 (N m s^2/rad)",
        )?;
        check(
            "D",
            self.d,
            self.d >= 0.0,
            "a finite value >= 0 (N m s/rad)",
        )?;
        check("Mg", self.mg, true, "a finite value (N m)")?;
        check("C", self.c, self.c >= 0.0, "a finite value >= 0 (N m)")?;
        check("E", self.e, self.e > 0.0, "a finite value > 0 (N m/V)")?;
        check(
            "fs_max",
            self.fs_max,
            self.fs_max >= 0.0,
            "a finite value >= 0 (N m)",
        )
    }
}

/// F_b = max(F_s^max, C), N m: the largest net force static friction holds.
#[inline]
pub fn breakaway_force(p: &LinkParams) -> f64 {
    p.fs_max.max(p.c)
}

/// Link acceleration q̈ (rad/s²) from Eq. 2 with Karnopp friction.
///
/// `drive` (N m) is every force but the link's own: E u − F_ex (and the force of
/// anything coupled). `extra_inertia` (kg m²) moves rigidly with the link and is
/// added to J. While `stuck` and |drive − Mg sin q| ≤ F_b, static friction holds
/// the link (q̈ = 0); a stuck link that breaks away, or a sliding link at exactly
/// q̇ = 0, starts with kinetic friction C opposing the net force.
#[inline]
pub fn link_acceleration(
    p: &LinkParams,
    extra_inertia: f64,
    q: f64,
    qd: f64,
    drive: f64,
    stuck: bool,
) -> f64 {
    let net = drive - p.mg * q.sin();
    let inertia = p.j + extra_inertia;
    if stuck || qd == 0.0 {
        if net.abs() <= breakaway_force(p) && (stuck || net.abs() <= p.c) {
            return 0.0;
        }
        return (net - p.d * qd - p.c * net.signum()) / inertia;
    }
    (net - p.d * qd - p.c * qd.signum()) / inertia
}

/// The stuck flag after a step (Karnopp), from the velocity before (`qd_prev`)
/// and after (`qd`) the step, rad/s, and the drive at its end (N m).
///
/// A sliding link sticks when q̇ changes sign (or |q̇| < `v_stick`, rad/s) while
/// |drive − Mg sin q| ≤ F_b; a stuck link stays stuck while that holds. On `true`
/// the caller sets q̇ = 0.
#[inline]
pub fn update_stuck(
    p: &LinkParams,
    q: f64,
    qd_prev: f64,
    qd: f64,
    drive: f64,
    stuck: bool,
    v_stick: f64,
) -> bool {
    let holds = (drive - p.mg * q.sin()).abs() <= breakaway_force(p);
    if stuck {
        return holds;
    }
    let crossed = qd_prev * qd <= 0.0 || qd.abs() < v_stick;
    crossed && holds
}

/// An incremental encoder on the link angle.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Encoder {
    /// Counts per link revolution (after gearing and quadrature); 0 = no quantisation.
    pub counts_per_rev: u64,
}

impl Encoder {
    /// 2000-line motor encoder × 4 (quadrature) × 50 (harmonic drive) = 400 000 counts/rev.
    pub fn harmonic_drive() -> Self {
        Encoder {
            counts_per_rev: 2000 * 4 * 50,
        }
    }

    /// Angle per count, rad (0 when not quantised).
    pub fn resolution(&self) -> f64 {
        if self.counts_per_rev == 0 {
            0.0
        } else {
            std::f64::consts::TAU / self.counts_per_rev as f64
        }
    }

    /// The angle the encoder reports for the true angle `q` (rad): whole counts, floor.
    #[inline]
    pub fn quantise(&self, q: f64) -> f64 {
        let r = self.resolution();
        if r == 0.0 {
            q
        } else {
            (q / r).floor() * r
        }
    }
}

/// Simulation settings of [`LinkSim`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SimConfig {
    /// Sample period, s (u and the external-force table are held over it).
    pub dt: f64,
    /// RK4 substeps per sample (≥ 1).
    pub substeps: usize,
    /// Velocity below which a sliding link may stick, rad/s (Karnopp band).
    pub v_stick: f64,
}

impl Default for SimConfig {
    fn default() -> Self {
        SimConfig {
            dt: 1e-3,
            substeps: 10,
            v_stick: 1e-6,
        }
    }
}

impl SimConfig {
    /// Checks dt > 0, substeps ≥ 1, v_stick ≥ 0.
    pub fn validate(&self) -> Result<(), PlantError> {
        if !(self.dt > 0.0 && self.dt.is_finite()) {
            return Err(PlantError::Invalid {
                field: "dt",
                value: self.dt,
                expected: "a finite value > 0 (s)",
            });
        }
        if self.substeps == 0 {
            return Err(PlantError::Invalid {
                field: "substeps",
                value: 0.0,
                expected: "an integer >= 1",
            });
        }
        if !(self.v_stick >= 0.0 && self.v_stick.is_finite()) {
            return Err(PlantError::Invalid {
                field: "v_stick",
                value: self.v_stick,
                expected: "a finite value >= 0 (rad/s)",
            });
        }
        Ok(())
    }
}

/// One recorded sample of a link simulation (at the start of the sample period).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LinkSample {
    /// Time, s.
    pub t: f64,
    /// True angle, rad.
    pub q: f64,
    /// True velocity, rad/s.
    pub qd: f64,
    /// Encoder reading, rad.
    pub q_meas: f64,
    /// External force at this instant, N m.
    pub f_ex: f64,
    /// Whether static friction holds the link.
    pub stuck: bool,
}

/// The link of Eq. 2, stepped one sample at a time.
#[derive(Debug, Clone)]
pub struct LinkSim {
    p: LinkParams,
    enc: Encoder,
    cfg: SimConfig,
    t: f64,
    x: [f64; 2],
    stuck: bool,
}

impl LinkSim {
    /// A link at angle `q0` (rad), velocity `qd0` (rad/s), time 0. A link starting
    /// at rest starts stuck (static friction decides whether it moves).
    pub fn new(
        p: LinkParams,
        enc: Encoder,
        cfg: SimConfig,
        q0: f64,
        qd0: f64,
    ) -> Result<Self, PlantError> {
        p.validate()?;
        cfg.validate()?;
        finite([("q0", q0), ("qd0", qd0)])?;
        Ok(LinkSim {
            p,
            enc,
            cfg,
            t: 0.0,
            x: [q0, qd0],
            stuck: qd0 == 0.0,
        })
    }

    /// Time, s.
    pub fn time(&self) -> f64 {
        self.t
    }
    /// True (angle rad, velocity rad/s).
    pub fn state(&self) -> (f64, f64) {
        (self.x[0], self.x[1])
    }
    /// Whether static friction holds the link.
    pub fn stuck(&self) -> bool {
        self.stuck
    }
    /// Encoder reading of the current angle, rad.
    pub fn measure(&self) -> f64 {
        self.enc.quantise(self.x[0])
    }

    /// Advances one sample period with voltage `u` (V) held, and the external
    /// force `f_ex(t, q, qd)` (N m) evaluated at every RK4 stage. Returns the
    /// sample at the start of the period. Allocates nothing.
    pub fn step<F: FnMut(f64, f64, f64) -> f64>(&mut self, u: f64, mut f_ex: F) -> LinkSample {
        let sample = LinkSample {
            t: self.t,
            q: self.x[0],
            qd: self.x[1],
            q_meas: self.measure(),
            f_ex: f_ex(self.t, self.x[0], self.x[1]),
            stuck: self.stuck,
        };
        let h = self.cfg.dt / self.cfg.substeps as f64;
        let eu = self.p.e * u;
        for i in 0..self.cfg.substeps {
            let t0 = self.t + i as f64 * h;
            let stuck = self.stuck;
            let p = &self.p;
            let rhs = |t: f64, s: &[f64; 2]| {
                [
                    s[1],
                    link_acceleration(p, 0.0, s[0], s[1], eu - f_ex(t, s[0], s[1]), stuck),
                ]
            };
            let qd_prev = self.x[1];
            self.x = rk4_step(rhs, t0, &self.x, h);
            let drive = eu - f_ex(t0 + h, self.x[0], self.x[1]);
            self.stuck = update_stuck(
                &self.p,
                self.x[0],
                qd_prev,
                self.x[1],
                drive,
                stuck,
                self.cfg.v_stick,
            );
            if self.stuck {
                self.x[1] = 0.0;
            }
        }
        // Time from the sample count, not by accumulation: no drift over long runs.
        self.t = (self.t / self.cfg.dt).round() * self.cfg.dt + self.cfg.dt;
        sample
    }
}

/// A whole run: one sample per element of `u` (V), external force `f_ex(t, q,
/// qd)` (N m). Returns the samples at t = 0, dt, ….
pub fn simulate<F: FnMut(f64, f64, f64) -> f64>(
    p: LinkParams,
    enc: Encoder,
    cfg: SimConfig,
    q0: f64,
    qd0: f64,
    u: &[f64],
    mut f_ex: F,
) -> Result<Vec<LinkSample>, PlantError> {
    if let Some((k, &v)) = u.iter().enumerate().find(|(_, v)| !v.is_finite()) {
        let _ = k;
        return Err(PlantError::Invalid {
            field: "u",
            value: v,
            expected: "finite voltages (V)",
        });
    }
    let mut sim = LinkSim::new(p, enc, cfg, q0, qd0)?;
    Ok(u.iter().map(|&uk| sim.step(uk, &mut f_ex)).collect())
}

/// An external force given as a table (one value per sample, held) or a linear
/// spring F_ex = k (q − q0) (a load on the link: positive opposes positive q).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum ExternalForce<'a> {
    /// No external force.
    None,
    /// One value per sample, N m, held over the sample period.
    Table(&'a [f64]),
    /// Spring of stiffness `k` (N m/rad) with rest angle `q0` (rad).
    Spring {
        /// Stiffness, N m/rad.
        k: f64,
        /// Rest angle, rad.
        q0: f64,
    },
}

/// [`simulate`] with an [`ExternalForce`]; checks the table length and the spring.
pub fn simulate_with(
    p: LinkParams,
    enc: Encoder,
    cfg: SimConfig,
    q0: f64,
    qd0: f64,
    u: &[f64],
    f_ex: ExternalForce<'_>,
) -> Result<Vec<LinkSample>, PlantError> {
    match f_ex {
        ExternalForce::None => simulate(p, enc, cfg, q0, qd0, u, |_, _, _| 0.0),
        ExternalForce::Table(tab) => {
            if tab.len() != u.len() {
                return Err(PlantError::Length {
                    field: "f_ex",
                    got: tab.len(),
                    expected: u.len(),
                });
            }
            if let Some(&v) = tab.iter().find(|v| !v.is_finite()) {
                return Err(PlantError::Invalid {
                    field: "f_ex",
                    value: v,
                    expected: "finite forces (N m)",
                });
            }
            let dt = cfg.dt;
            let n = tab.len();
            // Index from the sample's start time; the small offset keeps stage
            // times at the end of a period in that period.
            simulate(p, enc, cfg, q0, qd0, u, move |t, _, _| {
                let k = ((t / dt) * (1.0 - 1e-12)).floor() as usize;
                tab[k.min(n - 1)]
            })
        }
        ExternalForce::Spring { k, q0: rest } => {
            finite([("spring_k", k), ("spring_q0", rest)])?;
            simulate(p, enc, cfg, q0, qd0, u, move |_, q, _| k * (q - rest))
        }
    }
}

/// Every (field, value) finite, or the first that is not, named.
fn finite<const N: usize>(fields: [(&'static str, f64); N]) -> Result<(), PlantError> {
    match fields.into_iter().find(|(_, v)| !v.is_finite()) {
        None => Ok(()),
        Some((field, value)) => Err(PlantError::Invalid {
            field,
            value,
            expected: "a finite value",
        }),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The link with the harmonic drive's encoder and no external force, from
    /// (q0, qd0), driven by `u`.
    fn unforced(p: LinkParams, q0: f64, qd0: f64, u: &[f64]) -> Vec<LinkSample> {
        simulate(
            p,
            Encoder::harmonic_drive(),
            SimConfig::default(),
            q0,
            qd0,
            u,
            |_, _, _| 0.0,
        )
        .unwrap()
    }

    fn frictionless() -> LinkParams {
        LinkParams {
            j: 2.0,
            d: 3.0,
            mg: 0.0,
            c: 0.0,
            e: 10.0,
            fs_max: 0.0,
        }
    }

    /// Linear link (Mg = C = 0) under a constant drive: closed form
    /// q(t) = (F/D)(t − τ(1 − e^{−t/τ})), τ = J/D; RK4 at h = 0.1 ms to 1e-9 rad.
    #[test]
    fn linear_step_response_matches_closed_form() {
        let p = frictionless();
        let cfg = SimConfig {
            dt: 1e-3,
            substeps: 10,
            v_stick: 0.0,
        };
        let u = vec![0.5; 2001];
        let out = simulate(
            p,
            Encoder { counts_per_rev: 0 },
            cfg,
            0.0,
            0.0,
            &u,
            |_, _, _| 0.0,
        )
        .unwrap();
        let (f, tau) = (p.e * 0.5, p.j / p.d);
        for s in out.iter().step_by(100) {
            let exact = f / p.d * (s.t - tau * (1.0 - (-s.t / tau).exp()));
            assert!(
                (s.q - exact).abs() < 1e-9,
                "t {} q {} exact {}",
                s.t,
                s.q,
                exact
            );
        }
    }

    /// Static friction holds the link while |E u − Mg sin q| ≤ F_b and releases above.
    #[test]
    fn stiction_holds_then_breaks_away() {
        let p = LinkParams::table1();
        let q0: f64 = 0.4;
        let hold = p.mg * q0.sin();
        let fb = breakaway_force(&p);
        let below = vec![(hold + 0.95 * fb) / p.e; 500];
        let out = unforced(p, q0, 0.0, &below);
        assert!(out.iter().all(|s| s.stuck && s.q == q0));
        let above = vec![(hold + 1.05 * fb) / p.e; 500];
        let out = unforced(p, q0, 0.0, &above);
        assert!(out.last().unwrap().q > q0 && !out.last().unwrap().stuck);
    }

    /// A sliding link with no drive comes to rest and sticks (energy is dissipated
    /// by D and C; with Mg sin q small against F_b it cannot restart).
    #[test]
    fn sliding_link_sticks() {
        let p = LinkParams::table1();
        let u = vec![0.0; 3000];
        let out = unforced(p, 0.1, 1.0, &u);
        let last = out.last().unwrap();
        assert!(last.stuck && last.qd == 0.0);
    }

    #[test]
    fn encoder_quantises_to_counts() {
        let e = Encoder::harmonic_drive();
        let r = e.resolution();
        assert!((r - std::f64::consts::TAU / 400_000.0).abs() < 1e-18);
        assert_eq!(e.quantise(2.5 * r), 2.0 * r);
        assert_eq!(e.quantise(-0.5 * r), -r);
    }

    #[test]
    fn validation_names_the_field() {
        let mut p = LinkParams::table1();
        p.j = 0.0;
        assert!(p.validate().unwrap_err().to_string().starts_with("J is 0"));
        p = LinkParams::table1();
        p.fs_max = f64::NAN;
        assert!(p.validate().unwrap_err().to_string().contains("fs_max"));
    }

    #[test]
    fn deterministic() {
        let p = LinkParams::table1();
        let u: Vec<f64> = (0..2000)
            .map(|k| 0.2 + 0.2 * (k as f64 * 0.01).sin())
            .collect();
        let run = || {
            simulate_with(
                p,
                Encoder::harmonic_drive(),
                SimConfig::default(),
                0.5,
                0.0,
                &u,
                ExternalForce::Spring { k: 50.0, q0: 0.4 },
            )
            .unwrap()
        };
        let (a, b) = (run(), run());
        assert_eq!(a, b);
    }
}
