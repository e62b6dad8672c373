//! Binds `extender_core::sim::simulate_closed_loop` (the extender simulator run
//! through the runtime's pipeline at full speed). Conversions only.

use crate::errors::bad_arg;
use extender_core::closed_loop;
use extender_core::estimator::EstimatorConfig;
use extender_core::format::{Matrix, StateSpaceMatrices};
use extender_core::plant::{Encoder, LinkParams};
use extender_core::runtime::{LogRecord, PipelineConfig};
use extender_core::safety::SafetyConfig;
use extender_core::sim::{Environment, ExtenderSimConfig, HumanParams, HumanProfile, Injection};
use numpy::{PyArray1, PyReadonlyArray2, PyUntypedArrayMethods};
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use pyo3::types::PyDict;

type Link = (f64, f64, f64, f64, f64, f64);

fn matrix(name: &str, m: &PyReadonlyArray2<'_, f64>) -> PyResult<Matrix> {
    let (rows, cols) = (m.shape()[0], m.shape()[1]);
    let data: Vec<f64> = m.as_array().iter().copied().collect();
    if let Some(v) = data.iter().find(|v| !v.is_finite()) {
        return Err(bad_arg(name, v, "finite entries"));
    }
    Ok(Matrix { rows, cols, data })
}

fn to_link(l: Link) -> LinkParams {
    LinkParams {
        j: l.0,
        d: l.1,
        mg: l.2,
        c: l.3,
        e: l.4,
        fs_max: l.5,
    }
}

fn value_error(e: impl std::fmt::Display) -> PyErr {
    PyValueError::new_err(e.to_string())
}

fn non_negative(name: &str, v: i64) -> PyResult<u64> {
    u64::try_from(v).map_err(|_| bad_arg(name, v, "an integer >= 0"))
}

/// Runs the closed loop; returns a dict of per-sample arrays and the fault summary.
#[pyfunction]
#[pyo3(signature = (
    a, b, c, d, dt, limits, *, samples, env = "free", human = "zero", human_table = None,
    alpha = 0.1, seed = 1, noise_std = 0.0, hm = 2.5, hd = 50.0, hk = 60.0,
    link = (4.48, 23.2, 35.01, 14.54, 118.0, 1.2 * 14.54), est_link = None,
    counts_per_rev = 400_000, substeps = 4, u_sat = 10.0, sensor_cutoff = None, q0 = 0.0,
    u_max = 10.0, slew = 20_000.0, force_trip = 800.0, f_sensor_max = 2000.0, watchdog_samples = 20,
    fs_cutoff = 50.0, lookahead = 2, delta = 0.005, dead_zone = "paper",
    nan_at = None, silence_from = None, drop_prob = 0.0, delay = 0, drop_seed = 7, bias = 0.0, bias_from = 0,
    sat_window_s = None, sat_fraction = None, osc_cutoff_hz = None, osc_window_s = None,
    osc_rms_fraction = None, growth_factor = None, growth_samples = None, anti_windup = true
))]
#[allow(clippy::too_many_arguments)]
fn simulate_closed_loop<'py>(
    py: Python<'py>,
    a: PyReadonlyArray2<'py, f64>,
    b: PyReadonlyArray2<'py, f64>,
    c: PyReadonlyArray2<'py, f64>,
    d: PyReadonlyArray2<'py, f64>,
    dt: f64,
    limits: Vec<(Option<f64>, Option<f64>)>,
    samples: i64,
    env: &str,
    human: &str,
    human_table: Option<(Vec<f64>, Vec<f64>)>,
    alpha: f64,
    seed: u64,
    noise_std: f64,
    hm: f64,
    hd: f64,
    hk: f64,
    link: Link,
    est_link: Option<Link>,
    counts_per_rev: i64,
    substeps: i64,
    u_sat: f64,
    sensor_cutoff: Option<f64>,
    q0: f64,
    u_max: f64,
    slew: f64,
    force_trip: f64,
    f_sensor_max: f64,
    watchdog_samples: u32,
    fs_cutoff: f64,
    lookahead: usize,
    delta: f64,
    dead_zone: &str,
    nan_at: Option<u64>,
    silence_from: Option<u64>,
    drop_prob: f64,
    delay: usize,
    drop_seed: u64,
    bias: f64,
    bias_from: u64,
    sat_window_s: Option<f64>,
    sat_fraction: Option<f64>,
    osc_cutoff_hz: Option<f64>,
    osc_window_s: Option<f64>,
    osc_rms_fraction: Option<f64>,
    growth_factor: Option<f64>,
    growth_samples: Option<u32>,
    anti_windup: bool,
) -> PyResult<Bound<'py, PyDict>> {
    // Loop-behaviour detectors: None keeps the core's documented default (one place).
    let dflt = SafetyConfig::default();
    let ss = StateSpaceMatrices {
        a: matrix("A", &a)?,
        b: matrix("B", &b)?,
        c: matrix("C", &c)?,
        d: matrix("D", &d)?,
    };
    let controller =
        closed_loop::controller_from_matrices(&ss, dt, &limits).map_err(value_error)?;
    let profile = match human_table {
        Some((t, u)) => {
            let p = HumanProfile::Table { t, u };
            p.validate().map_err(value_error)?;
            p
        }
        None => HumanProfile::parse(human).map_err(value_error)?,
    };
    let plant = ExtenderSimConfig {
        link: to_link(link),
        human: HumanParams { hm, hd, hk },
        profile,
        env: Environment::parse(env).map_err(value_error)?,
        encoder: Encoder {
            counts_per_rev: non_negative("counts_per_rev", counts_per_rev)?,
        },
        noise_std,
        sensor_cutoff,
        seed,
        u_sat,
        dt,
        substeps: usize::try_from(substeps)
            .map_err(|_| bad_arg("substeps", substeps, "an integer >= 1"))?,
        q0,
        ..Default::default()
    };
    let pipeline = PipelineConfig {
        alpha,
        dt,
        fs_cutoff,
        safety: SafetyConfig {
            u_max,
            slew_v_per_s: slew,
            force_trip,
            f_sensor_max,
            watchdog_samples,
            sat_window_s: sat_window_s.unwrap_or(dflt.sat_window_s),
            sat_fraction: sat_fraction.unwrap_or(dflt.sat_fraction),
            osc_cutoff_hz: osc_cutoff_hz.unwrap_or(dflt.osc_cutoff_hz),
            osc_window_s: osc_window_s.unwrap_or(dflt.osc_window_s),
            osc_rms_fraction: osc_rms_fraction.unwrap_or(dflt.osc_rms_fraction),
            growth_factor: growth_factor.unwrap_or(dflt.growth_factor),
            growth_samples: growth_samples.unwrap_or(dflt.growth_samples),
            ..dflt
        },
        anti_windup,
    };
    let est_cfg = EstimatorConfig {
        dt,
        lookahead,
        delta,
        ..Default::default()
    };
    let injection = Injection {
        nan_at,
        silence_from,
        drop_prob,
        delay,
        seed: drop_seed,
        bias,
        bias_from,
    };
    let dead_zone = crate::estimator::dead_zone(dead_zone)?;
    let n = non_negative("samples", samples)?;
    let estimator = closed_loop::EstimatorSetup {
        link: to_link(est_link.unwrap_or(link)),
        cfg: est_cfg,
        dead_zone,
    };
    let (log, stats) = py
        .allow_threads(|| {
            closed_loop::simulate_closed_loop(controller, pipeline, plant, estimator, injection, n)
        })
        .map_err(value_error)?;
    let out = PyDict::new(py);
    let col = |f: &dyn Fn(&LogRecord) -> f64| PyArray1::from_vec(py, log.iter().map(f).collect());
    let truth = |f: &dyn Fn(&extender_core::runtime::Truth) -> f64| {
        PyArray1::from_vec(
            py,
            log.iter()
                .map(|r| r.truth.as_ref().map_or(f64::NAN, f))
                .collect(),
        )
    };
    out.set_item("t", col(&|r| r.t))?;
    out.set_item("q", col(&|r| r.sample.q))?;
    out.set_item("f_h_meas", col(&|r| r.sample.f_h))?;
    out.set_item("f_h_filt", col(&|r| r.sample.f_h_filt))?;
    out.set_item("f_ex_hat", col(&|r| r.sample.f_ex_hat))?;
    out.set_item("f_e_hat", col(&|r| r.sample.f_e_hat))?;
    out.set_item("y", col(&|r| r.sample.y))?;
    out.set_item("u_cmd", col(&|r| r.sample.u_cmd))?;
    out.set_item("u", col(&|r| r.sample.u))?;
    out.set_item(
        "fresh",
        PyArray1::from_vec(
            py,
            log.iter().map(|r| r.sample.fresh).collect::<Vec<bool>>(),
        ),
    )?;
    out.set_item(
        "fault",
        PyArray1::from_vec(py, log.iter().map(|r| r.sample.fault).collect::<Vec<u8>>()),
    )?;
    out.set_item("q_true", truth(&|t| t.q))?;
    out.set_item("qd_true", truth(&|t| t.qd))?;
    out.set_item("f_h", truth(&|t| t.f_h))?;
    out.set_item("f_e", truth(&|t| t.f_e))?;
    out.set_item("u_n", truth(&|t| t.u_n))?;
    out.set_item("u_motor", truth(&|t| t.u_motor))?;
    let faults = PyDict::new(py);
    for (k, v) in stats.faults.entries() {
        faults.set_item(k, v)?;
    }
    out.set_item("faults", faults)?;
    out.set_item("latched", stats.latched.map(|(f, _)| f.name()))?;
    out.set_item("latched_at", stats.latched.map(|(_, k)| k))?;
    out.set_item("wall_s", stats.wall_s)?;
    Ok(out)
}

/// Fault codes of the per-sample `fault` array, as (name, code) pairs.
#[pyfunction]
fn fault_codes() -> Vec<(&'static str, u8)> {
    use extender_core::safety::Fault;
    Fault::ALL.iter().map(|f| (f.name(), *f as u8)).collect()
}

/// Checks the force feedback ratio α by the core's one rule (0 < α ≤ 1); raises
/// ValueError naming `alpha`, the value and what is accepted.
#[pyfunction]
fn check_alpha(alpha: f64) -> PyResult<()> {
    extender_core::runtime::check_alpha(alpha).map_err(value_error)
}

pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_function(wrap_pyfunction!(simulate_closed_loop, m)?)?;
    m.add_function(wrap_pyfunction!(fault_codes, m)?)?;
    m.add_function(wrap_pyfunction!(check_alpha, m)?)
}
