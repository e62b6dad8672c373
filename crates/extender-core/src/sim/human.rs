//! The human arm of Eq. 1 and the intentional force u_n(t) it applies.

use super::error::{invalid, SimError};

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
            // a trailing start time is optional (0 s): the last field when present
            ("step", n @ (2 | 3)) => HumanProfile::Step {
                amp: num(1)?,
                t0: if n == 3 { num(2)? } else { 0.0 },
            },
            ("reach", n @ (3 | 4)) => HumanProfile::Reach {
                amp: num(1)?,
                duration: num(2)?,
                t0: if n == 4 { num(3)? } else { 0.0 },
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
