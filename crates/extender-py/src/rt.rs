//! `extender._core.rt_main`: the `extender-rt` command line inside the wheel.
//!
//! The binary's source is compiled into the extension module as well (one file, two
//! crates), so `pip install` puts `extender-rt` on PATH as a console script that calls
//! this function, without shipping a second executable next to the wheel.

use pyo3::prelude::*;

#[allow(dead_code)] // its `main` is the binary's entry point, unused here
#[path = "../../extender-core/src/bin/extender-rt/main.rs"]
mod cli;

/// Run the `extender-rt` command line with `argv` (program name first); returns the exit
/// status. The GIL is released for the whole run (the real-time loop must not wait on it).
#[pyfunction]
fn rt_main(py: Python<'_>, argv: Vec<String>) -> u8 {
    py.allow_threads(|| cli::run(argv))
}

pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_function(wrap_pyfunction!(rt_main, m)?)
}
