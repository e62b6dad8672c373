//! Conversions more than one binding needs: Python arguments into core values,
//! and a run's summary into a dict.

use crate::errors::bad_arg;
use extender_core::format::Channel;
use extender_core::runtime::RunStats;
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use pyo3::types::PyDict;

/// Any core error as a `ValueError` with its message.
pub(crate) fn value_error(e: impl std::fmt::Display) -> PyErr {
    PyValueError::new_err(e.to_string())
}

/// A float or a sequence of floats as a vector (`name` for the error).
pub(crate) fn floats(name: &str, v: &Bound<'_, PyAny>) -> PyResult<Vec<f64>> {
    match v.extract::<f64>() {
        Ok(x) => Ok(vec![x]),
        Err(_) => v.extract().map_err(|_| {
            bad_arg(
                name,
                v.get_type()
                    .name()
                    .map(|n| n.to_string())
                    .unwrap_or_default(),
                "a float or a sequence of floats",
            )
        }),
    }
}

/// The number of rows N of a batch argument of shape (N, `width`), or (N,) when
/// `width` is 1; `name` is the argument's (e.g. `U`).
pub(crate) fn batch_rows(name: &str, shape: &[usize], width: usize) -> PyResult<usize> {
    match shape {
        [n] if width == 1 => Ok(*n),
        [n, cols] if *cols == width => Ok(*n),
        _ => Err(bad_arg(
            &format!("{name}.shape"),
            format!("{shape:?}"),
            &format!("(N, {width}){}", if width == 1 { " or (N,)" } else { "" }),
        )),
    }
}

/// The safety summary of a run: fault counts by name, the latched fault and its
/// sample, and the wall time.
pub(crate) fn put_run_summary(out: &Bound<'_, PyDict>, stats: &RunStats) -> PyResult<()> {
    let faults = PyDict::new(out.py());
    for (k, v) in stats.faults.entries() {
        faults.set_item(k, v)?;
    }
    out.set_item("faults", faults)?;
    out.set_item("latched", stats.latched.map(|(f, _)| f.name()))?;
    out.set_item("latched_at", stats.latched.map(|(_, k)| k))?;
    out.set_item("wall_s", stats.wall_s)
}

/// Channels as (name, unit) pairs.
pub(crate) fn names_units(channels: &[Channel]) -> Vec<(String, String)> {
    channels
        .iter()
        .map(|c| (c.name.clone(), c.unit.clone()))
        .collect()
}
