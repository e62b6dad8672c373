//! # extender-core
//!
//! The per-sample half of extender, in pure Rust (no Python anywhere in the
//! dependency tree, so the real-time binary links nothing it does not need).
//!
//! Modules in layers, each importing only the ones above it in this list (no
//! module imports one below it, so there is no circle):
//!
//! - [`bounded_read`], [`strict_json`], [`integrate`], [`filters`], [`timing`],
//!   [`rls`], [`io`]: capped reads of user-named files, a bounded JSON reader
//!   that refuses duplicate keys, the RK4 step, the Fs/Ef filters, clocks and
//!   histograms, Potter RLS, and what crosses the loop/plant boundary (sensor
//!   frames, [`io::PlantIo`], I/O errors and plant failures);
//! - [`file_envelope`] → [`format`](mod@format), [`lti_plant`]: what the controller file and
//!   the plant file share (loader, caps, header, matrices, errors), then each file
//!   (format 1) and the LTI plant it describes;
//! - [`controller`] (← format): the discrete state-space controller stepped at 1 kHz;
//! - [`plant`] (← integrate), [`estimator`] (← plant), [`safety`] (← filters):
//!   the link of Eq. 2, the force estimator of Eqs. 4-8, the safety layer;
//! - [`sim`] (← plant, io): the extender simulator (human, environment,
//!   simulator, in-process [`io::PlantIo`] with fault injection);
//! - [`runtime`] (← controller, estimator, safety, io): the pipeline and the
//!   1 kHz loop (binary `extender-rt`); [`lti_loop`] (← runtime, lti_plant): the
//!   controller against a plant file, wired by channel name (`--plant lti:`);
//! - [`udp`] (`protocol` ← io; `client` ← protocol, io; `server` ← protocol,
//!   sim, io): the authenticated UDP bridge to hardware or a served simulator;
//! - [`closed_loop`] (← runtime, sim): the simulator closed through the pipeline
//!   at full speed, with its setup from raw settings (`extender._core`);
//! - [`arm_loop`] (← arm, runtime, controller, estimator, sim's human profiles): the
//!   n-joint arm loop (`--plant arm:`), driven by the runtime's shared loop;
//! - `testing` (tests and the `testing` feature only): shared fixtures.
//!
//! The binary `extender-rt` (`src/bin/extender-rt/`: flags, one file per
//! subcommand) and the PyO3 crate `extender-py` (conversions only) sit on top.
//! Design happens in Python (`python/extender`); the controller file is the only
//! contract between the two halves.

pub mod arm;
pub mod arm_loop;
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
pub mod stall_probe;
pub mod strict_json;
#[cfg(any(test, feature = "testing"))]
pub mod testing;
pub mod timing;
pub mod udp;

pub use controller::Controller;
pub use format::{ControllerFile, FormatError};
