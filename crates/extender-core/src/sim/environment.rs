//! The environment the grip meets: free space, a spring, a wire, a wall.

use super::error::{invalid, SimError};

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
