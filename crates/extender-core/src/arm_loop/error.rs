//! Why the arm's pipeline (or its controller bank) could not be built.

use thiserror::Error;

/// Why the arm's pipeline could not be built.
#[derive(Debug, Error, PartialEq)]
pub enum ArmPipelineError {
    /// The controller's channel counts do not match the model's joints.
    #[error("{file}: the controller maps {inputs} inputs to {outputs} outputs; expected {joints} and {joints} (one torque error in and one torque out per joint of the {joints}-joint model)")]
    Joints {
        /// The controller file (or its name).
        file: String,
        /// Its inputs.
        inputs: usize,
        /// Its outputs.
        outputs: usize,
        /// The model's joints.
        joints: usize,
    },
    /// A setting is out of range.
    #[error("{field} is {value}; expected {expected}")]
    Invalid {
        /// The setting.
        field: &'static str,
        /// What was given.
        value: String,
        /// What is accepted.
        expected: String,
    },
}
