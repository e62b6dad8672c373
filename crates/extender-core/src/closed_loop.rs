//! The extender simulator closed through the runtime's pipeline at full speed
//! (`extender._core.simulate_closed_loop`): the same [`run_loop`] as
//! `extender-rt run --plant sim`, set up from raw matrices and settings.
//!
//! Sits on top of [`crate::runtime`] and [`crate::sim`]; nothing below imports it.

use crate::estimator::{DeadZone, EstimatorConfig};
use crate::format::StateSpaceMatrices;
use crate::plant::{LinkParams, PlantError};
use crate::runtime::{
    run_loop, LinkEstimator, LogRecord, LoopConfig, Pipeline, PipelineConfig, PipelineError,
    RunStats,
};
use crate::sim::{invalid, ExtenderSimConfig, Injection, SimError, SimIo, Simulator};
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
    for (i, (lo, hi)) in limits.iter().enumerate() {
        if let (Some(lo), Some(hi)) = (lo, hi) {
            if lo > hi || lo.is_nan() || hi.is_nan() {
                return Err(invalid("limits", i as f64, "min <= max for every output"));
            }
        }
    }
    Ok(Controller::new(ss, dt, limits))
}
