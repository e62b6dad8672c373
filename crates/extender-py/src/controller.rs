//! Binds `extender_core::controller` and the controller file loader.

use crate::convert::{batch_rows, floats, names_units};
use crate::errors::CoreError;
use extender_core::format::{ControllerFile, Matrix, StateSpaceMatrices};
use numpy::{PyArray1, PyArray2, PyArrayMethods, PyReadonlyArrayDyn, PyUntypedArrayMethods};
use pyo3::prelude::*;

/// A discrete state-space controller loaded from a controller file (format 1).
#[derive(Debug)]
#[pyclass(module = "extender._core")]
pub struct Controller {
    inner: extender_core::Controller,
    /// The validated file (the LTI loop wires channels by its names and units).
    pub(crate) file: ControllerFile,
}

pub(crate) fn matrix_to_py<'py>(
    py: Python<'py>,
    m: &Matrix,
) -> PyResult<Bound<'py, PyArray2<f64>>> {
    PyArray1::from_slice(py, &m.data).reshape([m.rows, m.cols])
}

pub(crate) type Abcd<'py> = (
    Bound<'py, PyArray2<f64>>,
    Bound<'py, PyArray2<f64>>,
    Bound<'py, PyArray2<f64>>,
    Bound<'py, PyArray2<f64>>,
);

pub(crate) fn ss_to_py<'py>(py: Python<'py>, ss: &StateSpaceMatrices) -> PyResult<Abcd<'py>> {
    Ok((
        matrix_to_py(py, &ss.a)?,
        matrix_to_py(py, &ss.b)?,
        matrix_to_py(py, &ss.c)?,
        matrix_to_py(py, &ss.d)?,
    ))
}

impl Controller {
    fn wrap(file: ControllerFile) -> Self {
        Controller {
            inner: extender_core::Controller::from_file(&file),
            file,
        }
    }
}

#[pymethods]
impl Controller {
    /// Loads and validates a controller file; raises ControllerFileError naming the field.
    #[staticmethod]
    fn from_file(path: std::path::PathBuf) -> PyResult<Self> {
        Ok(Self::wrap(
            ControllerFile::from_path(&path).map_err(CoreError::from)?,
        ))
    }

    /// Parses and validates controller-file JSON text.
    #[staticmethod]
    fn from_json(text: &str) -> PyResult<Self> {
        Ok(Self::wrap(
            ControllerFile::from_str(text).map_err(CoreError::from)?,
        ))
    }

    /// One sample: y (float or sequence of p floats) -> u (ndarray of m floats).
    fn step<'py>(
        &mut self,
        py: Python<'py>,
        y: &Bound<'py, PyAny>,
    ) -> PyResult<Bound<'py, PyArray1<f64>>> {
        let y = floats("y", y)?;
        let u = self.inner.step(&y).map_err(CoreError::from)?;
        Ok(PyArray1::from_slice(py, u))
    }

    /// Runs N samples in Rust: Y of shape (N, p) (or (N,) when p = 1) -> U of shape (N, m).
    fn run<'py>(
        &mut self,
        py: Python<'py>,
        ys: PyReadonlyArrayDyn<'py, f64>,
    ) -> PyResult<Bound<'py, PyArray2<f64>>> {
        let p = self.inner.inputs();
        let m = self.inner.outputs();
        let samples = batch_rows("Y", ys.shape(), p)?;
        // Borrow a C-contiguous array as is; copy any other layout once.
        let owned: Vec<f64>;
        let ys = match ys.as_slice() {
            Ok(slice) => slice,
            Err(_) => {
                owned = ys.as_array().iter().copied().collect();
                &owned
            }
        };
        let mut us = vec![0.0; samples * m];
        let inner = &mut self.inner;
        py.allow_threads(|| inner.run(ys, &mut us))
            .map_err(CoreError::from)?;
        PyArray1::from_vec(py, us).reshape([samples, m])
    }

    /// Anti-windup: the output actually applied after the last step (after any
    /// clamp downstream), to condition the state on (Hanus, or conditional
    /// integration; see `anti_windup`). A no-op after a faulted step.
    fn condition(&mut self, u_applied: &Bound<'_, PyAny>) -> PyResult<()> {
        let u = floats("u_applied", u_applied)?;
        self.inner.condition(&u).map_err(CoreError::from)?;
        Ok(())
    }

    /// Zero state and output; clears the fault count.
    fn reset(&mut self) {
        self.inner.reset();
    }

    /// The anti-windup `condition` applies: "hanus", "freeze" (conditional
    /// integration) or "none" (a static gain).
    #[getter]
    fn anti_windup(&self) -> &'static str {
        self.inner.anti_windup().name()
    }

    /// Controller order n (number of states).
    #[getter]
    fn order(&self) -> usize {
        self.inner.order()
    }
    /// Sample period, s.
    #[getter]
    fn dt(&self) -> f64 {
        self.inner.dt()
    }
    /// Number of inputs p (measurements).
    #[getter]
    fn inputs(&self) -> usize {
        self.inner.inputs()
    }
    /// Number of outputs m (commands).
    #[getter]
    fn outputs(&self) -> usize {
        self.inner.outputs()
    }
    /// Number of steps since the last reset that received a non-finite input or
    /// would have produced a non-finite output or state (the last good output was
    /// held and the state kept, as the runtime does before it trips).
    #[getter]
    fn faults(&self) -> u64 {
        self.inner.faults()
    }
    /// The controller's name from the file.
    #[getter]
    fn name(&self) -> String {
        self.file.name.clone()
    }
    /// How the discrete matrices were obtained.
    #[getter]
    fn discretization(&self) -> String {
        self.file.discretization.clone()
    }
    /// Input channel names and units, as (name, unit) pairs.
    #[getter]
    fn input_channels(&self) -> Vec<(String, String)> {
        names_units(&self.file.inputs)
    }
    /// Output channel names, units and saturation limits, as (name, unit, min, max).
    #[getter]
    fn output_channels(&self) -> Vec<(String, String, Option<f64>, Option<f64>)> {
        self.file
            .outputs
            .iter()
            .map(|c| (c.name.clone(), c.unit.clone(), c.min, c.max))
            .collect()
    }
    /// Loader warnings (e.g. spectral radius of A at or above 1).
    #[getter]
    fn warnings(&self) -> Vec<String> {
        self.file.warnings.clone()
    }
    /// The file's `design` metadata as a dict.
    #[getter]
    fn metadata<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        py.import("json")?
            .call_method1("loads", (self.file.design_json.as_str(),))
    }
    /// The current state x[k].
    #[getter]
    fn state<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        PyArray1::from_slice(py, self.inner.state())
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
            "Controller(name={:?}, order={}, inputs={}, outputs={}, dt={})",
            self.file.name,
            self.inner.order(),
            self.inner.inputs(),
            self.inner.outputs(),
            self.inner.dt()
        )
    }
}

pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<Controller>()
}
