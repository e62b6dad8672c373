//! Binds `extender_core::lti_plant` (the plant file and the LTI plant) and
//! `extender_core::lti_loop::simulate_lti` (a controller against it). Conversions only.

use crate::controller::{ss_to_py, Abcd, Controller};
use crate::convert::{batch_rows, floats, names_units, put_run_summary, value_error};
use crate::errors::{bad_arg, CoreError, LoopMismatchError};
use extender_core::format::FileKind;
use extender_core::lti_loop::{self, LtiLoopError, LtiOptions, Signal};
use extender_core::lti_plant::{LtiPlantError, PlantFile};
use extender_core::safety::{DetectorSettings, SafetyConfig};
use numpy::{PyArray1, PyArray2, PyArrayMethods, PyReadonlyArrayDyn, PyUntypedArrayMethods};
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use pyo3::types::PyDict;

fn plant_error(e: LtiPlantError) -> PyErr {
    value_error(e)
}

/// A discrete LTI plant loaded from a plant file (format 1).
#[derive(Debug)]
#[pyclass(module = "extender._core")]
pub struct LtiPlant {
    inner: extender_core::lti_plant::LtiPlant,
    file: PlantFile,
}

impl LtiPlant {
    fn wrap(file: PlantFile) -> Self {
        LtiPlant {
            inner: extender_core::lti_plant::LtiPlant::from_file(&file),
            file,
        }
    }
}

#[pymethods]
impl LtiPlant {
    /// Loads and validates a plant file; raises PlantFileError naming the field.
    #[staticmethod]
    fn from_file(path: std::path::PathBuf) -> PyResult<Self> {
        Ok(Self::wrap(
            PlantFile::from_path(&path).map_err(|e| CoreError::file(e, FileKind::Plant))?,
        ))
    }

    /// Parses and validates plant-file JSON text.
    #[staticmethod]
    fn from_json(text: &str) -> PyResult<Self> {
        Ok(Self::wrap(
            PlantFile::from_str(text).map_err(|e| CoreError::file(e, FileKind::Plant))?,
        ))
    }

    /// One sample: u (float or sequence of m floats) -> y[k] (ndarray of p floats);
    /// the state advances to x[k+1].
    fn step<'py>(
        &mut self,
        py: Python<'py>,
        u: &Bound<'py, PyAny>,
    ) -> PyResult<Bound<'py, PyArray1<f64>>> {
        let u = floats("u", u)?;
        let y = self.inner.step(&u).map_err(plant_error)?;
        Ok(PyArray1::from_slice(py, y))
    }

    /// Runs N samples in Rust: U of shape (N, m) (or (N,) when m = 1) -> Y of shape (N, p).
    fn run<'py>(
        &mut self,
        py: Python<'py>,
        us: PyReadonlyArrayDyn<'py, f64>,
    ) -> PyResult<Bound<'py, PyArray2<f64>>> {
        let (m, p) = (self.inner.inputs(), self.inner.outputs());
        let samples = batch_rows("U", us.shape(), m)?;
        let us: Vec<f64> = us.as_array().iter().copied().collect();
        let mut ys = vec![0.0; samples * p];
        let inner = &mut self.inner;
        py.allow_threads(|| inner.run(&us, &mut ys))
            .map_err(plant_error)?;
        PyArray1::from_vec(py, ys).reshape([samples, p])
    }

    /// Back to the file's initial state x0.
    fn reset(&mut self) {
        self.inner.reset();
    }

    /// Plant order n.
    #[getter]
    fn order(&self) -> usize {
        self.inner.order()
    }
    /// Sample period, s.
    #[getter]
    fn dt(&self) -> f64 {
        self.file.dt
    }
    /// Number of inputs m.
    #[getter]
    fn inputs(&self) -> usize {
        self.inner.inputs()
    }
    /// Number of outputs p.
    #[getter]
    fn outputs(&self) -> usize {
        self.inner.outputs()
    }
    /// The plant's name from the file.
    #[getter]
    fn name(&self) -> String {
        self.file.name.clone()
    }
    /// How the discrete matrices were obtained.
    #[getter]
    fn discretization(&self) -> String {
        self.file.discretization.clone()
    }
    /// Input channels as (name, unit) pairs.
    #[getter]
    fn input_channels(&self) -> Vec<(String, String)> {
        names_units(&self.file.inputs)
    }
    /// Output channels as (name, unit) pairs.
    #[getter]
    fn output_channels(&self) -> Vec<(String, String)> {
        names_units(&self.file.outputs)
    }
    /// Loader warnings (an open-loop unstable A).
    #[getter]
    fn warnings(&self) -> Vec<String> {
        self.file.warnings.clone()
    }
    /// The current state x[k].
    #[getter]
    fn state<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        PyArray1::from_slice(py, self.inner.state())
    }
    /// The initial state x0 from the file.
    #[getter]
    fn x0<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        PyArray1::from_slice(py, &self.file.x0)
    }
    /// The file's `design` metadata as a dict.
    #[getter]
    fn metadata<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        py.import("json")?
            .call_method1("loads", (self.file.design_json.as_str(),))
    }
    /// Discrete matrices (A, B, C, D) at period dt.
    #[getter]
    fn discrete<'py>(&self, py: Python<'py>) -> PyResult<Abcd<'py>> {
        ss_to_py(py, &self.file.discrete)
    }
    /// Continuous matrices (A, B, C, D) if the file stores them, else None.
    #[getter]
    fn continuous<'py>(&self, py: Python<'py>) -> PyResult<Option<Abcd<'py>>> {
        self.file
            .continuous
            .as_ref()
            .map(|ss| ss_to_py(py, ss))
            .transpose()
    }

    fn __repr__(&self) -> String {
        format!(
            "LtiPlant(name={:?}, order={}, inputs={}, outputs={}, dt={})",
            self.file.name,
            self.inner.order(),
            self.inner.inputs(),
            self.inner.outputs(),
            self.file.dt
        )
    }
}

/// A signal from Python: a spec string (`step:0.01`) or one value per sample.
#[derive(FromPyObject)]
enum SignalArg {
    Spec(String),
    Samples(Vec<f64>),
}

fn loop_error(e: LtiLoopError) -> PyErr {
    match e {
        // settings and signals are the caller's arguments, not a mismatch of the two files
        LtiLoopError::Setting { .. }
        | LtiLoopError::BadSignal { .. }
        | LtiLoopError::NotExogenous { .. }
        | LtiLoopError::NoBound { .. }
        | LtiLoopError::LogSize(_)
        | LtiLoopError::LogColumns { .. } => PyValueError::new_err(e.to_string()),
        _ => LoopMismatchError::new_err(e.to_string()),
    }
}

/// Runs the controller against the plant at full speed (`extender_core::lti_loop`);
/// returns a dict of per-sample arrays, the safety summary and the timing.
#[pyfunction]
#[pyo3(signature = (
    controller, plant, *, samples, inputs = None, u_max = None, slew = None,
    sat_window_s = None, sat_fraction = None, osc_cutoff_hz = None, osc_window_s = None,
    osc_rms_fraction = None, growth_factor = None, growth_samples = None, anti_windup = true
))]
#[allow(clippy::too_many_arguments)]
fn simulate_lti<'py>(
    py: Python<'py>,
    controller: PyRef<'py, Controller>,
    plant: PyRef<'py, LtiPlant>,
    samples: i64,
    inputs: Option<Vec<(String, SignalArg)>>,
    u_max: Option<f64>,
    slew: Option<f64>,
    sat_window_s: Option<f64>,
    sat_fraction: Option<f64>,
    osc_cutoff_hz: Option<f64>,
    osc_window_s: Option<f64>,
    osc_rms_fraction: Option<f64>,
    growth_factor: Option<f64>,
    growth_samples: Option<u32>,
    anti_windup: bool,
) -> PyResult<Bound<'py, PyDict>> {
    let n = u64::try_from(samples).map_err(|_| bad_arg("samples", samples, "an integer >= 0"))?;
    let mut signals = Vec::new();
    for (name, arg) in inputs.unwrap_or_default() {
        let sig = match arg {
            SignalArg::Spec(spec) => Signal::parse(&spec)
                .map_err(|exp| bad_arg(&format!("inputs[{name:?}]"), format!("{spec:?}"), exp))?,
            SignalArg::Samples(v) => Signal::Samples(v),
        };
        signals.push((name, sig));
    }
    // None keeps the core's documented defaults (one place: LtiOptions / SafetyConfig).
    let d = LtiOptions::default();
    let detectors = DetectorSettings {
        sat_window_s,
        sat_fraction,
        osc_cutoff_hz,
        osc_window_s,
        osc_rms_fraction,
        growth_factor,
        growth_samples,
    };
    let opts = LtiOptions {
        u_max,
        safety: SafetyConfig {
            slew_v_per_s: slew.unwrap_or(d.safety.slew_v_per_s),
            ..detectors.apply(d.safety)
        },
        anti_windup,
    };
    let (cfile, pfile) = (&controller.file, &plant.file);
    let (log, stats) = py
        .allow_threads(|| lti_loop::simulate_lti(cfile, pfile, &opts, signals, n))
        .map_err(loop_error)?;
    let rows = log.t.len();
    let (p, m, mc) = (pfile.outputs.len(), pfile.inputs.len(), cfile.outputs.len());
    let out = PyDict::new(py);
    out.set_item("t", PyArray1::from_slice(py, &log.t))?;
    out.set_item(
        "y",
        PyArray1::from_slice(py, &log.outputs).reshape([rows, p])?,
    )?;
    out.set_item(
        "u",
        PyArray1::from_slice(py, &log.inputs).reshape([rows, m])?,
    )?;
    out.set_item(
        "u_cmd",
        PyArray1::from_slice(py, &log.commands).reshape([rows, mc])?,
    )?;
    out.set_item("fault", PyArray1::from_slice(py, &log.fault))?;
    put_run_summary(&out, &stats)?;
    let c = stats.compute.percentiles();
    let timing = PyDict::new(py);
    timing.set_item("p50", c.p50)?;
    timing.set_item("p99", c.p99)?;
    timing.set_item("max", c.max)?;
    timing.set_item("mean", c.mean)?;
    out.set_item("compute_us", timing)?;
    out.set_item("overruns", stats.overruns)?;
    Ok(out)
}

pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<LtiPlant>()?;
    m.add_function(wrap_pyfunction!(simulate_lti, m)?)
}
