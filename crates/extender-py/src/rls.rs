//! Binds `extender_core::rls` (Potter square-root RLS, sized at run time).

use crate::convert::value_error;
use crate::errors::bad_arg;
use extender_core::rls::{DynPotterRls, N_MAX};
use numpy::{PyArray1, PyArray2, PyArrayMethods, PyReadonlyArrayDyn, PyUntypedArrayMethods};
use pyo3::prelude::*;

/// Contiguous f64 data of a numpy array (copied only when not C-contiguous).
pub(crate) fn contiguous(a: &PyReadonlyArrayDyn<'_, f64>) -> Vec<f64> {
    match a.as_slice() {
        Ok(s) => s.to_vec(),
        Err(_) => a.as_array().iter().copied().collect(),
    }
}

/// Recursive least squares with Potter's square-root covariance update.
/// An n × n array from its entries `at(i, j)`, row by row.
fn row_major<'py>(
    py: Python<'py>,
    n: usize,
    at: impl Fn(usize, usize) -> f64,
) -> PyResult<Bound<'py, PyArray2<f64>>> {
    let rows: Vec<f64> = (0..n * n).map(|k| at(k / n, k % n)).collect();
    PyArray1::from_vec(py, rows).reshape([n, n])
}

#[derive(Debug)]
#[pyclass(module = "extender._core")]
pub struct PotterRls {
    inner: DynPotterRls,
}

#[pymethods]
impl PotterRls {
    #[new]
    #[pyo3(signature = (n, forgetting = 1.0, p0 = 1e6, noise_variance = 1.0, trace_bound = None))]
    fn new(
        n: &Bound<'_, PyAny>,
        forgetting: f64,
        p0: f64,
        noise_variance: f64,
        trace_bound: Option<f64>,
    ) -> PyResult<Self> {
        // Checked here, before any allocation, on the Python integer itself (any size).
        let expected = "an integer in 1..=1024 (number of parameters)";
        let n_int: i128 = n.extract().map_err(|_| {
            bad_arg(
                "n",
                n.repr().map_or("?".into(), |r| r.to_string()),
                expected,
            )
        })?;
        if !(1..=N_MAX as i128).contains(&n_int) {
            return Err(bad_arg("n", n_int, expected));
        }
        let mut inner = DynPotterRls::new(n_int as usize, forgetting, p0, noise_variance)
            .map_err(value_error)?;
        if let Some(b) = trace_bound {
            inner = inner.with_trace_bound(b).map_err(value_error)?;
        }
        Ok(PotterRls { inner })
    }

    /// One measurement y = a·theta + v; returns the prior error y - a·theta
    /// (NaN for a sample skipped because its update would overflow; see `skipped`).
    fn update(&mut self, a: Vec<f64>, y: f64) -> PyResult<f64> {
        self.inner.update(&a, y).map_err(value_error)
    }

    /// Runs every row of A (N, n) with y (N,) in Rust; returns theta after the last.
    fn fit<'py>(
        &mut self,
        py: Python<'py>,
        a: PyReadonlyArrayDyn<'py, f64>,
        y: PyReadonlyArrayDyn<'py, f64>,
    ) -> PyResult<Bound<'py, PyArray1<f64>>> {
        let n = self.inner.n();
        let ashape = a.shape().to_vec();
        let yshape = y.shape().to_vec();
        let _rows = match (ashape.as_slice(), yshape.as_slice()) {
            ([r, c], [m]) if *c == n && r == m => *r,
            ([r], [m]) if n == 1 && r == m => *r,
            _ => {
                return Err(bad_arg(
                    "A.shape, y.shape",
                    format!("{ashape:?}, {yshape:?}"),
                    &format!("(N, {n}) and (N,)"),
                ))
            }
        };
        let (a, y) = (contiguous(&a), contiguous(&y));
        let inner = &mut self.inner;
        py.allow_threads(|| inner.fit(&a, &y))
            .map_err(value_error)?;
        Ok(PyArray1::from_slice(py, self.inner.theta()))
    }

    /// Back to theta = 0, P = p0 I.
    fn reset(&mut self) {
        self.inner.reset();
    }

    /// Current estimate theta, shape (n,).
    #[getter]
    fn theta<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        PyArray1::from_slice(py, self.inner.theta())
    }

    /// Covariance P = W W^T, shape (n, n).
    #[getter]
    fn covariance<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray2<f64>>> {
        let p = self.inner.covariance();
        // nalgebra is column-major; P is symmetric but transpose anyway for exactness.
        row_major(py, self.inner.n(), |i, j| p[(i, j)])
    }

    /// Square-root factor W (P = W W^T), shape (n, n).
    #[getter]
    fn factor<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray2<f64>>> {
        let w = self.inner.factor();
        row_major(py, self.inner.n(), |i, j| w[(i, j)])
    }

    /// Number of parameters.
    #[getter]
    fn n(&self) -> usize {
        self.inner.n()
    }
    /// Samples skipped since the last reset (their update would have overflowed;
    /// theta and the covariance were kept).
    #[getter]
    fn skipped(&self) -> u64 {
        self.inner.skipped()
    }
    /// Trace bound of forgetting: forgetting is suspended on a step that would lift
    /// trace P above it (default n·p0; inf: none).
    #[getter]
    fn trace_bound(&self) -> f64 {
        self.inner.trace_bound()
    }
    /// Forgetting factor lambda.
    #[getter]
    fn forgetting(&self) -> f64 {
        self.inner.forgetting()
    }
    /// Initial covariance scale p0.
    #[getter]
    fn p0(&self) -> f64 {
        self.inner.p0()
    }
    /// Measurement-noise variance r.
    #[getter]
    fn noise_variance(&self) -> f64 {
        self.inner.noise_variance()
    }

    fn __repr__(&self) -> String {
        format!(
            "PotterRls(n={}, forgetting={}, p0={}, noise_variance={})",
            self.inner.n(),
            self.inner.forgetting(),
            self.inner.p0(),
            self.inner.noise_variance()
        )
    }
}

pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<PotterRls>()
}
