//! The extender simulator closed through the runtime's pipeline at full speed
//! (`extender._core.simulate_closed_loop`): the same [`run_loop`] as
//! `extender-rt run --plant sim`, set up from raw matrices and settings.
//!
//! Sits on top of [`crate::runtime`] and [`crate::sim`]; nothing below imports it.

use crate::estimator::{DeadZone, EstimatorConfig};
use crate::format::StateSpaceMatrices;
use crate::plant::{Encoder, LinkParams, PlantError};
use crate::runtime::{
    check_log_size, run_loop, LinkEstimator, LogRecord, LogSizeError, LoopConfig, Pipeline,
    PipelineConfig, PipelineError, RunStats, EXTENDER_LOG_COLUMNS,
};
use crate::safety::SafetyConfig;
use crate::sim::{
    invalid, Environment, ExtenderSimConfig, HumanParams, HumanProfile, Injection, SimError, SimIo,
    Simulator,
};
use crate::Controller;
use std::sync::atomic::AtomicBool;
use thiserror::Error;

/// Why a closed-loop simulation could not start.
#[derive(Debug, Error)]
pub enum ClosedLoopError {
    /// Simulator settings.
    #[error(transparent)]
    Sim(#[from] SimError),
    /// Pipeline settings or controller shape.
    #[error(transparent)]
    Pipeline(#[from] PipelineError),
    /// Estimator settings.
    #[error(transparent)]
    Estimator(#[from] PlantError),
    /// The record would exceed `MAX_LOG_BYTES`.
    #[error(transparent)]
    LogSize(#[from] LogSizeError),
    /// An integer or a name of [`ClosedLoopSettings`] outside its range.
    #[error("{field} is {value}; expected {expected}")]
    Argument {
        /// The setting, as the Python keyword names it.
        field: &'static str,
        /// The value given.
        value: String,
        /// What is accepted.
        expected: &'static str,
    },
}

/// The estimator of a closed-loop run: the link it assumes (the identified X̂; the
/// plant's own link for a perfect identification), its filters and its dead zone.
#[derive(Debug, Clone, Copy)]
pub struct EstimatorSetup {
    /// Link parameters the estimator assumes.
    pub link: LinkParams,
    /// Filter, sω band and look-ahead settings.
    pub cfg: EstimatorConfig,
    /// The static-friction dead zone (Eqs. 7-8).
    pub dead_zone: DeadZone,
}

/// A closed-loop run at full speed: the same [`run_loop`] as
/// `extender-rt run --plant sim`, with the link estimator built from `estimator`.
pub fn simulate_closed_loop(
    controller: Controller,
    pipeline: PipelineConfig,
    plant: ExtenderSimConfig,
    estimator: EstimatorSetup,
    injection: Injection,
    samples: u64,
) -> Result<(Vec<LogRecord>, RunStats), ClosedLoopError> {
    injection.validate()?;
    // Before anything is allocated: the record is reserved for the whole run.
    check_log_size(samples, EXTENDER_LOG_COLUMNS)?;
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
    let stop = AtomicBool::new(false);
    let stats = run_loop(&mut io, &mut p, &cfg, Some(&mut log), &stop);
    Ok((log, stats))
}

/// A controller from raw discrete matrices, with their shapes checked first
/// (`Controller::new` trusts its input; files are checked by the loader).
pub fn controller_from_matrices(
    ss: &StateSpaceMatrices,
    dt: f64,
    limits: &[(Option<f64>, Option<f64>)],
) -> Result<Controller, SimError> {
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
    check_limits(limits)?;
    Ok(Controller::new(ss, dt, limits))
}

/// Output limits (min, max) as the controller clamps to them: each given bound
/// finite, and min <= max when both are. `f64::clamp` panics on a NaN bound (a
/// Rust panic across the FFI): refused here, naming the output and the side.
pub fn check_limits(limits: &[(Option<f64>, Option<f64>)]) -> Result<(), SimError> {
    for (i, (lo, hi)) in limits.iter().enumerate() {
        for (side, v) in [("min", lo), ("max", hi)] {
            if let Some(v) = v {
                if !v.is_finite() {
                    return Err(SimError::Spec {
                        field: "limits",
                        value: format!("{v} for the {side} of output {i}"),
                        expected: "finite bounds (None: unbounded on that side)",
                    });
                }
            }
        }
        if let (Some(lo), Some(hi)) = (lo, hi) {
            if lo > hi {
                return Err(SimError::Spec {
                    field: "limits",
                    value: format!("min {lo} > max {hi} for output {i}"),
                    expected: "min <= max for every output",
                });
            }
        }
    }
    Ok(())
}

/// Everything a closed-loop run takes, as `extender._core.simulate_closed_loop`
/// receives it: raw matrices, spec strings (`env`, `human`, `dead_zone`) and
/// integers not yet range-checked. [`ClosedLoopSettings::run`] checks them in
/// the binding's historical order (so a call with several bad arguments reports
/// the same one) and runs the loop.
#[derive(Debug, Clone)]
pub struct ClosedLoopSettings {
    /// The controller's discrete matrices.
    pub ss: StateSpaceMatrices,
    /// Sample period of the controller, the plant and the pipeline, s.
    pub dt: f64,
    /// Saturation limits (min, max) of each controller output.
    pub limits: Vec<(Option<f64>, Option<f64>)>,
    /// Number of samples to run.
    pub samples: i64,
    /// Environment spec ([`Environment::parse`]).
    pub env: String,
    /// Human profile spec ([`HumanProfile::parse`]), unless `human_table` is given.
    pub human: String,
    /// A human profile as a table (t, u_n), in place of `human`.
    pub human_table: Option<(Vec<f64>, Vec<f64>)>,
    /// Force feedback ratio α.
    pub alpha: f64,
    /// Seed of the sensor noise.
    pub seed: u64,
    /// Standard deviation of the force-sensor noise, N.
    pub noise_std: f64,
    /// The human arm of Eq. 1.
    pub human_params: HumanParams,
    /// The plant's link.
    pub link: LinkParams,
    /// The link the estimator assumes; the plant's own when `None`.
    pub est_link: Option<LinkParams>,
    /// Encoder counts per revolution (0: no quantisation).
    pub counts_per_rev: i64,
    /// RK4 substeps per sample.
    pub substeps: i64,
    /// Amplifier saturation, V.
    pub u_sat: f64,
    /// Cut-off of a band-limited force sensor, if any.
    pub sensor_cutoff: Option<f64>,
    /// Initial angle, rad.
    pub q0: f64,
    /// Safety limits of the pipeline.
    pub safety: SafetyConfig,
    /// Cut-off of the Fs/Ef filters, rad/s.
    pub fs_cutoff: f64,
    /// Look-ahead of the estimator, samples.
    pub lookahead: usize,
    /// sω band of the estimator.
    pub delta: f64,
    /// Dead-zone name ([`DeadZone::from_name`]).
    pub dead_zone: String,
    /// Faults injected between the simulator and the pipeline.
    pub injection: Injection,
    /// Anti-windup on the controller.
    pub anti_windup: bool,
}

impl ClosedLoopSettings {
    /// Checks the settings and runs the loop ([`simulate_closed_loop`]).
    pub fn run(self) -> Result<(Vec<LogRecord>, RunStats), ClosedLoopError> {
        let controller = controller_from_matrices(&self.ss, self.dt, &self.limits)?;
        let profile = match self.human_table {
            Some((t, u)) => {
                let p = HumanProfile::Table { t, u };
                p.validate()?;
                p
            }
            None => HumanProfile::parse(&self.human)?,
        };
        let plant = ExtenderSimConfig {
            link: self.link,
            human: self.human_params,
            profile,
            env: Environment::parse(&self.env)?,
            encoder: Encoder {
                counts_per_rev: integer("counts_per_rev", self.counts_per_rev, "an integer >= 0")?,
            },
            noise_std: self.noise_std,
            sensor_cutoff: self.sensor_cutoff,
            seed: self.seed,
            u_sat: self.u_sat,
            dt: self.dt,
            substeps: integer("substeps", self.substeps, "an integer >= 1")?,
            q0: self.q0,
            ..Default::default()
        };
        let pipeline = PipelineConfig {
            alpha: self.alpha,
            dt: self.dt,
            fs_cutoff: self.fs_cutoff,
            safety: self.safety,
            anti_windup: self.anti_windup,
        };
        let dead_zone =
            DeadZone::from_name(&self.dead_zone).ok_or_else(|| ClosedLoopError::Argument {
                field: "dead_zone",
                value: format!("{:?}", self.dead_zone),
                expected: DeadZone::EXPECTED,
            })?;
        let samples = integer("samples", self.samples, "an integer >= 0")?;
        let estimator = EstimatorSetup {
            link: self.est_link.unwrap_or(self.link),
            cfg: EstimatorConfig {
                dt: self.dt,
                lookahead: self.lookahead,
                delta: self.delta,
                ..Default::default()
            },
            dead_zone,
        };
        simulate_closed_loop(
            controller,
            pipeline,
            plant,
            estimator,
            self.injection,
            samples,
        )
    }
}

/// A non-negative integer setting in the type the run needs.
fn integer<T: TryFrom<i64>>(
    field: &'static str,
    value: i64,
    expected: &'static str,
) -> Result<T, ClosedLoopError> {
    T::try_from(value).map_err(|_| ClosedLoopError::Argument {
        field,
        value: value.to_string(),
        expected,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::format::Matrix;

    fn static_gain() -> StateSpaceMatrices {
        let m = |rows, cols, data: Vec<f64>| Matrix { rows, cols, data };
        StateSpaceMatrices {
            a: m(0, 0, vec![]),
            b: m(0, 1, vec![]),
            c: m(1, 0, vec![]),
            d: m(1, 1, vec![0.01]),
        }
    }

    #[test]
    fn non_finite_or_crossed_limits_are_an_error_not_a_panic() {
        let ss = static_gain();
        for (lim, want) in [
            ((None, Some(f64::NAN)), "NaN for the max of output 0"),
            ((Some(f64::NAN), None), "NaN for the min of output 0"),
            ((Some(f64::INFINITY), None), "inf for the min of output 0"),
            ((Some(1.0), Some(-1.0)), "min 1 > max -1 for output 0"),
        ] {
            let e = controller_from_matrices(&ss, 1e-3, &[lim])
                .unwrap_err()
                .to_string();
            assert!(e.starts_with("limits is `") && e.contains(want), "{e}");
        }
        assert!(controller_from_matrices(&ss, 1e-3, &[(Some(-1.0), None)]).is_ok());
    }

    #[test]
    fn a_run_beyond_the_log_cap_is_refused_before_it_starts() {
        let e = simulate_closed_loop(
            controller_from_matrices(&static_gain(), 1e-3, &[]).unwrap(),
            PipelineConfig::default(),
            ExtenderSimConfig::default(),
            EstimatorSetup {
                link: LinkParams::table1(),
                cfg: EstimatorConfig::default(),
                dead_zone: DeadZone::Paper,
            },
            Injection::default(),
            10_000_000_000,
        )
        .unwrap_err();
        assert!(matches!(e, ClosedLoopError::LogSize(_)), "{e}");
    }
}
