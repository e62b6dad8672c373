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
//! through [`crate::plant::link_acceleration`] with `extra_inertia = Hm`. The human "spring"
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
//! (`runtime.rs`), not here: set `sensor_cutoff` only for a sensor that
//! is itself band-limited. The encoder quantises the angle ([`crate::plant::Encoder`]).
//!
//! Integration: classical RK4 ([`crate::integrate::rk4_step`]) with `substeps`
//! per sample; u is held over the sample (zero-order hold, as the DAC does);
//! u_n(t) is evaluated at every stage. Karnopp friction is resolved between
//! substeps ([`crate::plant::update_stuck`]). Everything is on the stack: a step allocates nothing.
//!
//! Files: [`human`] (Eq. 1 and the intent profiles), [`environment`] (what the
//! grip meets), [`simulator`] (the coupled model and its settings), [`sim_io`]
//! (the simulator behind [`crate::io::PlantIo`], with fault injection), [`rng`]
//! (the seeded noise), [`error`]. Each imports its siblings directly (this file
//! only re-exports); all sit on [`crate::plant`] and [`crate::io`]; none knows
//! the runtime.

pub mod environment;
pub mod error;
pub mod human;
pub mod rng;
pub mod sim_io;
pub mod simulator;

pub use environment::Environment;
pub(crate) use error::invalid;
pub use error::SimError;
pub use human::{HumanParams, HumanProfile};
pub use rng::XorShift64;
pub use sim_io::{Injection, SimIo};
pub use simulator::{ExtenderSimConfig, Simulator};

#[cfg(test)]
mod tests;
