//! `extender-rt`: the 1 kHz loop of the extender (read → estimate → control →
//! safety → write) against the simulator or hardware over UDP, and the
//! simulator served over UDP for hardware-in-the-loop tests (protocol version 2,
//! `docs/udp-protocol.md`: session-bound, HMAC-SHA256 with `--key FILE`, which
//! is required off loopback).
//!
//! ```text
//! extender-rt run --controller K.json --plant sim --env spring:4000 --alpha 0.1 \
//!     --human sine:20:6 --duration 10 --log run.csv [--realtime] [--spin-us 400] \
//!     [--rt-priority 50 --cpu 1 --mlock] [--json] [--baseline-sleep]
//! extender-rt plant-server --listen 127.0.0.1:9000 --env spring:4000 --human sine:20:6 \
//!     [--key plant.key]
//! extender-rt run --controller K.json --plant udp:127.0.0.1:9000 [--key plant.key]
//! extender-rt run --controller K.json --plant lti:G.json --input r=step:0.01 \
//!     --duration 10 [--log run.csv] [--realtime] [--json]
//! ```
//!
//! With `--plant arm:MODEL.json` the controller runs the n-joint arm of a model file
//! (`extender design-arm`'s `arm_model.json`) held by a simulated person, against
//! `--env free|spring:K[:NX:NZ]|wire:K:NX:NZ[:SLACK]` at the tool, with per-joint force
//! estimators and safety ([`run_arm`], `extender_core::arm_loop`).
//!
//! With `--plant lti:G.json` the controller runs against the user's discrete LTI
//! plant (a plant file, `docs/plant-format.md`), wired by channel name
//! ([`extender_core::lti_loop`]), at the controller's own period, with the same
//! safety layer and timing report; the extender's force estimator and its
//! `--env/--human/--alpha/--force-trip` settings do not apply there.
//!
//! Files: this one holds the command line (flags and their parsers) and the
//! dispatch; one file per subcommand ([`run`] for `--plant sim|udp:`, [`run_lti`]
//! for `--plant lti:`, [`serve`], [`baseline`]), and what the two runs share
//! ([`loop_setup`], [`summary`]), on top of the flags ([`args`]). The submodules
//! name each other through `super::` (never `crate::`): the Python wheel compiles
//! this file as a module of its own crate. Nothing imports this file back.

mod args;
mod baseline;
mod loop_setup;
mod run;
mod run_arm;
mod run_lti;
mod serve;
mod summary;

use args::{RunArgs, ServeArgs};
use clap::{Parser, Subcommand};
use extender_core::ControllerFile;
use std::path::Path;
use std::process::ExitCode;

#[derive(Debug, Parser)]
#[command(
    name = "extender-rt",
    version,
    about = "The extender's 1 kHz real-time loop (simulator or UDP hardware bridge)"
)]
struct Cli {
    #[command(subcommand)]
    cmd: Cmd,
}

// The run flags are parsed once at start-up and never moved in the loop: their size
// does not matter, and boxing them would only add a pointer to every flag access.
#[allow(clippy::large_enum_variant)]
#[derive(Debug, Subcommand)]
enum Cmd {
    /// Run the loop against a plant and print timing and safety statistics.
    Run(RunArgs),
    /// Serve the simulator over UDP (loopback, or authenticated with --key) for hardware-in-the-loop tests.
    PlantServer(ServeArgs),
    /// Measure only the naive thread::sleep(1 ms) loop.
    BaselineSleep {
        /// Duration, s.
        #[arg(long, default_value_t = 5.0)]
        duration: f64,
        /// Print one JSON object.
        #[arg(long)]
        json: bool,
    },
}

fn main() -> ExitCode {
    ExitCode::from(run(std::env::args_os()))
}

/// The CLI on an explicit argument list (program name first); returns the exit status.
/// `main` calls it with the process's arguments, and the Python package's `extender-rt`
/// console script with its own (through `extender._core.rt_main`), so `pip install`
/// puts the same binary on PATH.
pub fn run<I, T>(args: I) -> u8
where
    I: IntoIterator<Item = T>,
    T: Into<std::ffi::OsString> + Clone,
{
    let cli = Cli::parse_from(args);
    let res = match cli.cmd {
        Cmd::Run(a) => cmd_run(a),
        Cmd::PlantServer(a) => serve::cmd_serve(a),
        Cmd::BaselineSleep { duration, json } => baseline::cmd_baseline(duration, json),
    };
    match res {
        Ok(()) => 0,
        Err(e) => {
            eprintln!("extender-rt: error: {e}");
            2
        }
    }
}
/// `run`: the controller file first (its warnings whatever the plant), then the
/// plant: an LTI plant file, or the extender (simulated or over UDP).
/// With `--plant arm:` the arm's command loads its controller(s) itself (one file, or
/// the model file's schedule).
fn cmd_run(a: RunArgs) -> Result<(), String> {
    if let Some(path) = a.plant.strip_prefix("arm:") {
        return run_arm::cmd_run_arm(&a, Path::new(path));
    }
    if a.schedule || a.schedule_margin.is_some() || a.io.is_some() {
        return Err(format!(
            "--schedule, --schedule-margin and --io apply to --plant arm:MODEL.json only; the plant is `{}`",
            a.plant
        ));
    }
    let path = a
        .controller
        .as_deref()
        .ok_or_else(|| format!("--controller K.json is required with --plant {}", a.plant))?;
    let file = load_controller(path, "--controller")?;
    if let Some(path) = a.plant.strip_prefix("lti:") {
        return run_lti::cmd_run_lti(&a, &file, Path::new(path));
    }
    run::cmd_run_extender(&a, &file)
}

/// A controller file, its warnings printed; errors start with `what`.
fn load_controller(path: &Path, what: &str) -> Result<ControllerFile, String> {
    let file = ControllerFile::from_path(path).map_err(|e| format!("{what}: {e}"))?;
    for w in &file.warnings {
        eprintln!(
            "extender-rt: warning: controller file {}: {w}",
            path.display()
        );
    }
    Ok(file)
}
