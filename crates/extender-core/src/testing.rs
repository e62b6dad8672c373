//! Fixtures shared by the unit tests, the integration tests and the benches, so
//! that "the spring and the sine" or "a stable random controller" mean one thing
//! everywhere. Compiled only for tests and with the `testing` feature (which the
//! crate's own tests and benches enable through a dev-dependency on itself).

use crate::format::{FormatError, Matrix};
use crate::sim::{Environment, ExtenderSimConfig, HumanProfile};

/// The extender pushed by a sine (amplitude `amp` N, 6 rad/s) against a 4 kN/m
/// spring at the origin, with sensor noise `noise_std` N; other settings default.
pub fn spring_sine(amp: f64, noise_std: f64) -> ExtenderSimConfig {
    ExtenderSimConfig {
        env: Environment::Spring {
            k: 4000.0,
            c: 0.0,
            x0: 0.0,
        },
        profile: HumanProfile::Sine { amp, omega: 6.0 },
        noise_std,
        ..Default::default()
    }
}

/// The seed of [`Lcg`] the benches' controllers are drawn with.
pub const CONTROLLER_SEED: u64 = 0x2545_f491_4f6c_dd1d;

/// A deterministic 64-bit LCG (Knuth's MMIX constants): reproducible test data
/// without a rand dependency.
#[derive(Debug, Clone)]
pub struct Lcg {
    seed: u64,
}

impl Lcg {
    /// A generator starting at `seed`.
    pub fn new(seed: u64) -> Self {
        Lcg { seed }
    }

    /// The next value, uniform in [−0.5, 0.5) (the top 53 bits).
    pub fn centered(&mut self) -> f64 {
        self.seed = self
            .seed
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        ((self.seed >> 11) as f64 / (1u64 << 53) as f64) - 0.5
    }

    /// A `rows` × `cols` matrix of draws scaled by `scale`, filled row by row.
    pub fn matrix(&mut self, rows: usize, cols: usize, scale: f64) -> Matrix {
        Matrix {
            rows,
            cols,
            data: (0..rows * cols).map(|_| self.centered() * scale).collect(),
        }
    }
}

/// The scale that keeps a dense random n × n matrix of [`Lcg`] draws stable
/// (spectral radius < 0.9).
pub fn stable_scale(n: usize) -> f64 {
    0.9 / (n as f64).sqrt()
}

/// What a loader error points at: the field of an `Invalid`, the `near` of a
/// JSON syntax error (" (in field `A`)"); any other error fails the test.
pub fn field_of(err: FormatError) -> String {
    match err {
        FormatError::Invalid { field, .. } => field,
        FormatError::Json { near, .. } => near,
        other => panic!("unexpected error {other}"),
    }
}
