//! Why a simulator (or a closed-loop run) could not be built.

use crate::plant::PlantError;
use thiserror::Error;

/// Why a simulator could not be built.
#[derive(Debug, Error, PartialEq)]
pub enum SimError {
    /// A parameter is outside its range.
    #[error("{field} is {value}; expected {expected}")]
    Invalid {
        /// The parameter.
        field: &'static str,
        /// Its value.
        value: f64,
        /// What is accepted.
        expected: String,
    },
    /// The link parameters were rejected.
    #[error(transparent)]
    Link(#[from] PlantError),
    /// A textual specification (CLI) could not be parsed.
    #[error("{field} is `{value}`; expected {expected}")]
    Spec {
        /// The option, e.g. "--env".
        field: &'static str,
        /// The text given.
        value: String,
        /// The accepted forms.
        expected: &'static str,
    },
}

pub(crate) fn invalid(field: &'static str, value: f64, expected: impl Into<String>) -> SimError {
    SimError::Invalid {
        field,
        value,
        expected: expected.into(),
    }
}
