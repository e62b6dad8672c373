//! A serial arm of revolute joints (the paper's 3-DOF prototype, Sec. 4.4, and any
//! other): its URDF, rigid-body dynamics and a fixed-step simulator, in pure Rust.
//!
//! Layers, each using only those before it: [`error`], [`spatial`] (poses, spatial
//! inertias) → [`urdf`] (the reader) → [`planar`] (the same on a planar chain's fixed-size buffers) →
//! [`model`] (RNEA, CRBA, forward dynamics, choosing the path at load) →
//! [`sim`] (RK4 with joint damping), [`kinematics`] (the tool's planar x, z, θ and Jacobian); [`model_file`] (← model, urdf): the JSON model file
//! `extender design-arm` writes. Conventions are pinocchio's: the root link is
//! fixed to the world, gravity is 9.81 m/s² along the world's −z, torques in N m,
//! angles in rad. Checked against pinocchio in `tests/test_arm.py`.

pub mod error;
pub mod kinematics;
pub mod model;
pub mod model_file;
pub mod planar;
pub mod sim;
pub mod spatial;
pub mod urdf;

#[cfg(test)]
mod tests;

pub use error::ArmError;
pub use model::ArmModel;
pub use sim::ArmSim;
