//! # extender-core
//!
//! The per-sample half of extender, in pure Rust (no Python anywhere in the
//! dependency tree, so the real-time binary links nothing it does not need):
//!
//! - [`format`]: the controller file (format 1), parsed and validated;
//!   [`bounded_read`], [`strict_json`]: capped reads of user-named files and a
//!   bounded JSON reader that refuses duplicate keys;
//! - [`controller`]: the discrete state-space controller stepped at 1 kHz;
//! - [`rls`], [`estimator`], [`plant`], [`integrate`]: Potter RLS, the force
//!   estimator of Eqs. 4-8, the link of Eq. 2 and its fixed-step integrator;
//! - [`sim`], [`runtime`], [`safety`], [`timing`], [`filters`], [`udp`]: the
//!   extender simulator and the 1 kHz loop (binary `extender-rt`);
//! - [`lti_plant`], [`lti_loop`]: a user's discrete LTI plant (the plant file)
//!   and the controller run against it, wired by channel name (`--plant lti:`).
//!
//! Design happens in Python (`python/extender`); the controller file is the only
//! contract between the two halves.

pub mod bounded_read;
pub mod closed_loop;
pub mod controller;
pub mod estimator;
pub mod file_envelope;
pub mod filters;
pub mod format;
pub mod integrate;
pub mod io;
pub mod lti_loop;
pub mod lti_plant;
pub mod plant;
pub mod rls;
pub mod runtime;
pub mod safety;
pub mod sim;
pub mod strict_json;
#[cfg(any(test, feature = "testing"))]
pub mod testing;
pub mod timing;
pub mod udp;

pub use controller::Controller;
pub use format::{ControllerFile, FormatError};
