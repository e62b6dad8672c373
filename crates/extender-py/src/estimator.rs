//! Binds `extender_core::estimator` (force estimator of Eqs. 4-8, batch regressors).

use crate::convert::value_error;
use crate::errors::bad_arg;
use crate::rls::contiguous;
use extender_core::estimator::{self, DeadZone, EstimatorConfig};
use extender_core::plant::PlantError;
use numpy::{PyArray1, PyArray2, PyArrayMethods, PyReadonlyArrayDyn, PyUntypedArrayMethods};
use pyo3::prelude::*;
use pyo3::types::PyDict;

pub(crate) fn plant_error(e: PlantError) -> PyErr {
    value_error(e)
}

fn lookahead(l: i64) -> PyResult<usize> {
    usize::try_from(l).map_err(|_| bad_arg("lookahead", l, "an integer in 1..=32 (samples)"))
}

pub(crate) fn dead_zone(name: &str) -> PyResult<DeadZone> {
    DeadZone::from_name(name)
        .ok_or_else(|| bad_arg("dead_zone", format!("{name:?}"), DeadZone::EXPECTED))
}

/// 1-D float data of a numpy array, named for errors.
pub(crate) fn vector(name: &str, a: &PyReadonlyArrayDyn<'_, f64>) -> PyResult<Vec<f64>> {
    if a.ndim() != 1 {
        return Err(bad_arg(
            &format!("{name}.shape"),
            format!("{:?}", a.shape()),
            "(N,)",
        ));
    }
    Ok(contiguous(a))
}

fn finite(name: &str, v: f64) -> PyResult<f64> {
    if v.is_finite() {
        Ok(v)
    } else {
        Err(bad_arg(name, v, "a finite value"))
    }
}

/// External-force estimator of the link: Eq. 5 with the dead zone of Eqs. 7-8.
#[derive(Debug)]
#[pyclass(module = "extender._core")]
pub struct ForceEstimator {
    inner: estimator::ForceEstimator,
    cfg: EstimatorConfig,
}

#[pymethods]
impl ForceEstimator {
    #[new]
    #[pyo3(signature = (J, D, Mg, C, E, dt = 1e-3, cutoff = 50.0, delta = 0.005, fs_max = 0.0, lookahead = 2, dead_zone = "paper"))]
    #[allow(non_snake_case, clippy::too_many_arguments)]
    fn new(
        J: f64,
        D: f64,
        Mg: f64,
        C: f64,
        E: f64,
        dt: f64,
        cutoff: f64,
        delta: f64,
        fs_max: f64,
        lookahead: i64,
        dead_zone: &str,
    ) -> PyResult<Self> {
        let cfg = EstimatorConfig {
            dt,
            cutoff,
            delta,
            lookahead: self::lookahead(lookahead)?,
        };
        let inner = estimator::ForceEstimator::new(
            &cfg,
            [J, D, Mg, C],
            E,
            fs_max,
            self::dead_zone(dead_zone)?,
        )
        .map_err(plant_error)?;
        Ok(ForceEstimator { inner, cfg })
    }

    /// One sample (u in V, q in rad) -> estimated external force (N m) for the
    /// sample `lookahead` steps earlier.
    fn update(&mut self, u: f64, q: f64) -> PyResult<f64> {
        let (u, q) = (finite("u", u)?, finite("q", q)?);
        Ok(self.inner.update(u, q))
    }

    /// Runs whole records u (V) and q (rad) in Rust; returns the estimates (N m).
    fn run<'py>(
        &mut self,
        py: Python<'py>,
        u: PyReadonlyArrayDyn<'py, f64>,
        q: PyReadonlyArrayDyn<'py, f64>,
    ) -> PyResult<Bound<'py, PyArray1<f64>>> {
        let (u, q) = (vector("u", &u)?, vector("q", &q)?);
        if u.len() != q.len() {
            return Err(bad_arg(
                "q",
                format!("of length {}", q.len()),
                &format!("length {} (the length of u)", u.len()),
            ));
        }
        for (name, data) in [("u", &u), ("q", &q)] {
            if let Some((k, v)) = data.iter().enumerate().find(|(_, v)| !v.is_finite()) {
                return Err(bad_arg(&format!("{name}[{k}]"), v, "finite samples"));
            }
        }
        let inner = &mut self.inner;
        let out = py.allow_threads(|| inner.run(&u, &q));
        Ok(PyArray1::from_vec(py, out))
    }

    /// Forgets the filter history.
    fn reset(&mut self) {
        self.inner.reset();
    }

    /// Samples by which each estimate lags its input (the velocity look-ahead L).
    #[getter]
    fn lookahead(&self) -> usize {
        self.cfg.lookahead
    }
    /// Sample period, s.
    #[getter]
    fn dt(&self) -> f64 {
        self.cfg.dt
    }
}

/// Filtered regressors of Eq. 4 for a record: dict of eu (N,), A (N, 4), sw,
/// v (rad/s), rest (bool), usable (bool).
#[pyfunction]
#[pyo3(signature = (u, q, dt, E, *, cutoff = 50.0, delta = 0.005, lookahead = 2, min_rest = 10, rest_tolerance = 1e-3))]
#[allow(non_snake_case, clippy::too_many_arguments)]
fn link_regressors<'py>(
    py: Python<'py>,
    u: PyReadonlyArrayDyn<'py, f64>,
    q: PyReadonlyArrayDyn<'py, f64>,
    dt: f64,
    E: f64,
    cutoff: f64,
    delta: f64,
    lookahead: i64,
    min_rest: i64,
    rest_tolerance: f64,
) -> PyResult<Bound<'py, PyDict>> {
    let (u, q) = (vector("u", &u)?, vector("q", &q)?);
    let cfg = EstimatorConfig {
        dt,
        cutoff,
        delta,
        lookahead: self::lookahead(lookahead)?,
    };
    let min_rest = usize::try_from(min_rest)
        .map_err(|_| bad_arg("min_rest", min_rest, "an integer >= 0 (samples)"))?;
    let r = py
        .allow_threads(|| estimator::link_regressors(&cfg, E, &u, &q, min_rest, rest_tolerance))
        .map_err(plant_error)?;
    let n = r.eu.len();
    let a: Vec<f64> = r.a.iter().flatten().copied().collect();
    let d = PyDict::new(py);
    d.set_item("eu", PyArray1::from_vec(py, r.eu))?;
    d.set_item("A", PyArray1::from_vec(py, a).reshape([n, 4])?)?;
    d.set_item("sw", PyArray1::from_vec(py, r.sw))?;
    d.set_item("v", PyArray1::from_vec(py, r.v))?;
    d.set_item("rest", PyArray1::from_vec(py, r.rest))?;
    d.set_item("usable", PyArray1::from_vec(py, r.usable))?;
    Ok(d)
}

/// The discrete filter E_f = 1/(s/cutoff + 1)^4 at step dt: (Phi, g0, g1, C) with
/// C's rows E_f, s E_f, s^2 E_f (for tests against scipy).
#[pyfunction]
#[allow(clippy::type_complexity)]
fn filter_matrices<'py>(
    py: Python<'py>,
    cutoff: f64,
    dt: f64,
) -> PyResult<(
    Bound<'py, PyArray2<f64>>,
    Bound<'py, PyArray1<f64>>,
    Bound<'py, PyArray1<f64>>,
    Bound<'py, PyArray2<f64>>,
)> {
    let f = estimator::Ef4::new(cutoff, dt).map_err(plant_error)?;
    let phi: Vec<f64> = (0..16).map(|k| f.phi[(k / 4, k % 4)]).collect();
    let c: Vec<f64> = (0..12).map(|k| f.c[k / 4][k % 4]).collect();
    Ok((
        PyArray1::from_vec(py, phi).reshape([4, 4])?,
        PyArray1::from_slice(py, f.g0.as_slice()),
        PyArray1::from_slice(py, f.g1.as_slice()),
        PyArray1::from_vec(py, c).reshape([3, 4])?,
    ))
}

pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<ForceEstimator>()?;
    m.add_function(wrap_pyfunction!(link_regressors, m)?)?;
    m.add_function(wrap_pyfunction!(filter_matrices, m)?)?;
    Ok(())
}
