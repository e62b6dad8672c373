//! Binds `extender_core::closed_loop` (the extender simulator run through the
//! runtime's pipeline at full speed). Conversions only.

use crate::convert::{put_run_summary, value_error};
use crate::errors::bad_arg;
use extender_core::closed_loop::ClosedLoopSettings;
use extender_core::format::{Matrix, StateSpaceMatrices};
use extender_core::io::Truth;
use extender_core::plant::LinkParams;
use extender_core::runtime::LogRecord;
use extender_core::safety::{DetectorSettings, SafetyConfig};
use extender_core::sim::{HumanParams, Injection};
use numpy::{PyArray1, PyReadonlyArray2, PyUntypedArrayMethods};
use pyo3::prelude::*;
use pyo3::types::PyDict;

type Link = (f64, f64, f64, f64, f64, f64);

/// A float column of the output dict: its name and how to read it off a record.
type Column<R> = (&'static str, fn(&R) -> f64);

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
    let ss = StateSpaceMatrices {
        a: matrix("A", &a)?,
        b: matrix("B", &b)?,
        c: matrix("C", &c)?,
        d: matrix("D", &d)?,
    };
    // Loop-behaviour detectors: None keeps the core's documented default (one place).
    let detectors = DetectorSettings {
        sat_window_s,
        sat_fraction,
        osc_cutoff_hz,
        osc_window_s,
        osc_rms_fraction,
        growth_factor,
        growth_samples,
    };
    let settings = ClosedLoopSettings {
        ss,
        dt,
        limits,
        samples,
        env: env.to_owned(),
        human: human.to_owned(),
        human_table,
        alpha,
        seed,
        noise_std,
        human_params: HumanParams { hm, hd, hk },
        link: to_link(link),
        est_link: est_link.map(to_link),
        counts_per_rev,
        substeps,
        u_sat,
        sensor_cutoff,
        q0,
        safety: SafetyConfig {
            u_max,
            slew_v_per_s: slew,
            force_trip,
            f_sensor_max,
            watchdog_samples,
            ..detectors.apply(SafetyConfig::default())
        },
        fs_cutoff,
        lookahead,
        delta,
        dead_zone: dead_zone.to_owned(),
        injection: Injection {
            nan_at,
            silence_from,
            drop_prob,
            delay,
            seed: drop_seed,
            bias,
            bias_from,
        },
        anti_windup,
    };
    let (log, stats) = py.allow_threads(|| settings.run()).map_err(value_error)?;
    let out = PyDict::new(py);
    put_columns(&out, &log)?;
    put_run_summary(&out, &stats)?;
    Ok(out)
}

/// The per-sample columns of the log, in the dict order Python has always seen.
fn put_columns(out: &Bound<'_, PyDict>, log: &[LogRecord]) -> PyResult<()> {
    let py = out.py();
    let samples: [Column<LogRecord>; 9] = [
        ("t", |r| r.t),
        ("q", |r| r.sample.q),
        ("f_h_meas", |r| r.sample.f_h),
        ("f_h_filt", |r| r.sample.f_h_filt),
        ("f_ex_hat", |r| r.sample.f_ex_hat),
        ("f_e_hat", |r| r.sample.f_e_hat),
        ("y", |r| r.sample.y),
        ("u_cmd", |r| r.sample.u_cmd),
        ("u", |r| r.sample.u),
    ];
    for (name, f) in samples {
        out.set_item(name, PyArray1::from_vec(py, log.iter().map(f).collect()))?;
    }
    let fresh: Vec<bool> = log.iter().map(|r| r.sample.fresh).collect();
    out.set_item("fresh", PyArray1::from_vec(py, fresh))?;
    let fault: Vec<u8> = log.iter().map(|r| r.sample.fault).collect();
    out.set_item("fault", PyArray1::from_vec(py, fault))?;
    // Ground truth: NaN where the plant reported none.
    let truth: [Column<Truth>; 6] = [
        ("q_true", |t| t.q),
        ("qd_true", |t| t.qd),
        ("f_h", |t| t.f_h),
        ("f_e", |t| t.f_e),
        ("u_n", |t| t.u_n),
        ("u_motor", |t| t.u_motor),
    ];
    for (name, f) in truth {
        let col = log.iter().map(|r| r.truth.as_ref().map_or(f64::NAN, f));
        out.set_item(name, PyArray1::from_vec(py, col.collect()))?;
    }
    Ok(())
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
