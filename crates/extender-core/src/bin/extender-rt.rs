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
//! With `--plant lti:G.json` the controller runs against the user's discrete LTI
//! plant (a plant file, `docs/plant-format.md`), wired by channel name
//! ([`extender_core::lti_loop`]), at the controller's own period, with the same
//! safety layer and timing report; the extender's force estimator and its
//! `--env/--human/--alpha/--force-trip` settings do not apply there.

use clap::{Args, Parser, Subcommand};
use extender_core::estimator::{DeadZone, EstimatorConfig};
use extender_core::lti_loop::{run_lti_loop, write_lti_csv, LtiLog, LtiLoop, LtiOptions, Signal};
use extender_core::lti_plant::PlantFile;
use extender_core::plant::{Encoder, LinkParams};
use extender_core::runtime::{
    check_alpha, install_stop_handler, run_loop, write_csv, LinkEstimator, LogRecord, LoopConfig,
    Pipeline, PipelineConfig, PlantIo, RunStats, ALPHA_EXPECTED,
};
use extender_core::safety::{SafetyConfig, WATCHDOG_SAMPLES_MAX};
use extender_core::sim::{
    Environment, ExtenderSimConfig, HumanParams, HumanProfile, SimIo, Simulator,
};
use extender_core::timing::{self, BaselineStats, Percentiles, RealtimeRequest, Setup};
use extender_core::udp::{bind_server, serve, Auth, ServeOptions, UdpConfig, UdpIo, UdpStats};
use extender_core::{Controller, ControllerFile};
use std::io::Write as _;
use std::net::{SocketAddr, ToSocketAddrs};
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::sync::atomic::Ordering;
use std::time::Duration;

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

/// The simulated plant (used by `run --plant sim` and by `plant-server`).
#[derive(Debug, Args, Clone)]
struct SimArgs {
    /// Environment: free | spring:K[:C[:X0]] | wire:K[:X0[:C]] | contact:K:X0[:C] (N/m, N s/m, m).
    #[arg(long, default_value = "spring:4000")]
    env: String,
    /// Human intention u_n(t): zero | sine:AMP:OMEGA | step:AMP[:T0] | reach:AMP:DURATION[:T0] | table:FILE.csv (N, rad/s, s).
    #[arg(long, default_value = "sine:20:6")]
    human: String,
    /// Human arm mass Hm, kg (Eq. 1; 2.0..=3.0).
    #[arg(long, default_value_t = 2.5)]
    hm: f64,
    /// Human arm damping Hd, N s/m (35..=65).
    #[arg(long, default_value_t = 50.0)]
    hd: f64,
    /// Human arm spring Hk of Hk s/(s+0.2), N/m (42..=78).
    #[arg(long, default_value_t = 60.0)]
    hk: f64,
    /// Force-sensor noise standard deviation, N.
    #[arg(long, default_value_t = 0.2)]
    noise: f64,
    /// Seed of the sensor noise.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// RK4 substeps per 1 ms sample.
    #[arg(long, default_value_t = 4)]
    substeps: usize,
    /// Amplifier saturation, V.
    #[arg(long, default_value_t = 10.0)]
    u_sat: f64,
    /// Encoder counts per link revolution (0: no quantisation).
    #[arg(long, default_value_t = 400_000)]
    counts_per_rev: u64,
    /// No friction and no gravity (the linear plant).
    #[arg(long)]
    frictionless: bool,
}

impl SimArgs {
    fn config(&self) -> Result<ExtenderSimConfig, String> {
        let mut link = LinkParams::table1();
        if self.frictionless {
            link.c = 0.0;
            link.fs_max = 0.0;
            link.mg = 0.0;
        }
        let cfg = ExtenderSimConfig {
            link,
            human: HumanParams {
                hm: self.hm,
                hd: self.hd,
                hk: self.hk,
            },
            profile: HumanProfile::parse(&self.human).map_err(|e| e.to_string())?,
            env: Environment::parse(&self.env).map_err(|e| e.to_string())?,
            encoder: Encoder {
                counts_per_rev: self.counts_per_rev,
            },
            noise_std: self.noise,
            seed: self.seed,
            substeps: self.substeps,
            u_sat: self.u_sat,
            ..Default::default()
        };
        cfg.validate().map_err(|e| e.to_string())?;
        Ok(cfg)
    }
}

#[derive(Debug, Args)]
struct RunArgs {
    /// Controller file (format 1, from extender.export_controller).
    #[arg(long)]
    controller: PathBuf,
    /// Plant: sim | udp:HOST:PORT | lti:FILE.json (a plant file from extender.export_plant).
    #[arg(long, default_value = "sim")]
    plant: String,
    /// With --plant lti: the signal driving an exogenous plant input, NAME=SPEC with SPEC
    /// zero | const:V | step:AMP[:T0] | sine:AMP:OMEGA (the input's unit, s, rad/s);
    /// repeat for several inputs; inputs not given are 0.
    #[arg(long = "input", value_name = "NAME=SPEC")]
    inputs: Vec<String>,
    #[command(flatten)]
    sim: SimArgs,
    /// Force feedback ratio α, in (0, 1] (the human feels α times the environment force).
    #[arg(long, default_value_t = 0.1, allow_negative_numbers = true, value_parser = parse_alpha)]
    alpha: f64,
    /// Duration, s.
    #[arg(long, default_value_t = 10.0)]
    duration: f64,
    /// Write the per-sample log as CSV.
    #[arg(long)]
    log: Option<PathBuf>,
    /// Run on absolute 1 ms deadlines (else as fast as possible). By itself it also
    /// spins the last 400 µs, asks for SCHED_FIFO 50, pins to the last allowed CPU
    /// and locks memory, wherever the OS permits (the setup output says what was granted).
    #[arg(long)]
    realtime: bool,
    /// Spin on the clock for the last N µs before each deadline (0..=1000; --realtime: 400).
    #[arg(long, value_parser = clap::value_parser!(u64).range(0..=1000))]
    spin_us: Option<u64>,
    /// SCHED_FIFO priority (1-99; --realtime: 50).
    #[arg(long, value_parser = clap::value_parser!(i32).range(1..=99))]
    rt_priority: Option<i32>,
    /// Pin the loop thread to this CPU (--realtime: the last CPU of the affinity mask).
    #[arg(long)]
    cpu: Option<usize>,
    /// Lock memory (mlockall; --realtime does it by default).
    #[arg(long)]
    mlock: bool,
    /// Print one JSON object instead of the text summary.
    #[arg(long)]
    json: bool,
    /// Also measure a naive thread::sleep(1 ms) loop for the same duration.
    #[arg(long)]
    baseline_sleep: bool,
    /// Output limit of the safety layer: for the extender a voltage in (0, 10] V (the
    /// amplifier's input range; default 10); with --plant lti: a bound in each controller
    /// output's unit (default: the controller file's own limits).
    #[arg(long, allow_negative_numbers = true, value_parser = parse_u_max)]
    u_max: Option<f64>,
    /// Slew-rate limit, per second (> 0; inf disables it): V/s for the extender (default
    /// 20000); with --plant lti: the controller output's unit per s (default: none).
    #[arg(long, allow_negative_numbers = true, value_parser = parse_slew)]
    slew: Option<f64>,
    /// Over-force trip, N, in (0, 2000] (2000 N: the force sensor's range).
    #[arg(long, default_value_t = 800.0, allow_negative_numbers = true, value_parser = parse_force_trip)]
    force_trip: f64,
    /// Samples without a sensor frame before the watchdog trips (1..=1000).
    #[arg(long, default_value_t = 20,
          value_parser = clap::value_parser!(u32).range(1..=WATCHDOG_SAMPLES_MAX as i64))]
    watchdog_samples: u32,
    /// Sustained-saturation trip: time constant of the saturation-duty average, s.
    #[arg(long, default_value_t = SafetyConfig::default().sat_window_s, allow_negative_numbers = true)]
    sat_window: f64,
    /// Sustained-saturation trip: duty above which it trips (> 1 disables).
    #[arg(long, default_value_t = SafetyConfig::default().sat_fraction, allow_negative_numbers = true)]
    sat_fraction: f64,
    /// Oscillation trip: lower edge of the band no human produces, Hz.
    #[arg(long, default_value_t = SafetyConfig::default().osc_cutoff_hz, allow_negative_numbers = true)]
    osc_cutoff: f64,
    /// Oscillation trip: time constant of the mean square, s.
    #[arg(long, default_value_t = SafetyConfig::default().osc_window_s, allow_negative_numbers = true)]
    osc_window: f64,
    /// Oscillation trip: RMS above the cutoff, as a fraction of --u-max (inf disables).
    #[arg(long, default_value_t = SafetyConfig::default().osc_rms_fraction, allow_negative_numbers = true)]
    osc_rms: f64,
    /// Controller-growth trip: unclamped command beyond this factor x --u-max ... (inf disables).
    #[arg(long, default_value_t = SafetyConfig::default().growth_factor, allow_negative_numbers = true)]
    growth_factor: f64,
    /// ... for this many samples in a row.
    #[arg(long, default_value_t = SafetyConfig::default().growth_samples)]
    growth_samples: u32,
    /// Without --realtime, how long a UDP read waits for a frame, ms.
    #[arg(long, default_value_t = 20.0)]
    udp_wait_ms: f64,
    /// Pre-shared key file for HMAC-SHA256 over every UDP datagram (at least 32
    /// bytes; required when the plant is not on loopback).
    #[arg(long)]
    key: Option<PathBuf>,
    /// A UDP plant silent for this long is taken as dead: the run trips and
    /// stops waiting, ms.
    #[arg(long, default_value_t = 1000.0)]
    udp_dead_ms: f64,
}

#[derive(Debug, Args)]
struct ServeArgs {
    /// Address to listen on, e.g. 127.0.0.1:9000 (port 0: any free port); off
    /// loopback only with --key.
    #[arg(long)]
    listen: String,
    /// Pre-shared key file for HMAC-SHA256 over every datagram (at least 32 bytes).
    #[arg(long)]
    key: Option<PathBuf>,
    /// A session silent for this long may be taken over by a new hello, ms.
    #[arg(long, default_value_t = 1000.0)]
    session_timeout_ms: f64,
    /// Set the status fault bit in every frame after this many commands (fault tests).
    #[arg(long)]
    fault_after: Option<u64>,
    #[command(flatten)]
    sim: SimArgs,
    /// Fraction of sensor frames dropped (0..1).
    #[arg(long, default_value_t = 0.0)]
    drop: f64,
    /// Delay of every sensor frame, ms.
    #[arg(long, default_value_t = 0.0)]
    delay_ms: f64,
    /// Seed of the drop decisions.
    #[arg(long, default_value_t = 11)]
    drop_seed: u64,
    /// Stop answering after this many commands (watchdog tests).
    #[arg(long)]
    silence_after: Option<u64>,
    /// Exit when the first session ends.
    #[arg(long)]
    once: bool,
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
        Cmd::PlantServer(a) => cmd_serve(a),
        Cmd::BaselineSleep { duration, json } => cmd_baseline(duration, json),
    };
    match res {
        Ok(()) => 0,
        Err(e) => {
            eprintln!("extender-rt: error: {e}");
            2
        }
    }
}

/// `--alpha`: the core's one rule ([`check_alpha`]), shared with Python's `simulate`.
fn parse_alpha(s: &str) -> Result<f64, String> {
    let v: f64 = s
        .parse()
        .map_err(|_| format!("`{s}` is not a number; expected {ALPHA_EXPECTED}"))?;
    check_alpha(v).map_err(|e| format!("is {}; expected {}", e.value, e.expected))?;
    Ok(v)
}

/// A float flag in a range; the message names the value and the range (clap names the flag).
fn parse_in(s: &str, ok: impl Fn(f64) -> bool, expected: &str) -> Result<f64, String> {
    let v: f64 = s
        .parse()
        .map_err(|_| format!("`{s}` is not a number; expected {expected}"))?;
    if ok(v) {
        Ok(v)
    } else {
        Err(format!("is {v}; expected {expected}"))
    }
}

/// The amplifier's input range, V: the paper's servo amplifier takes ±10 V, and the
/// exported controllers are limited to it; a larger u_max would be no limit at all.
const AMPLIFIER_RANGE_V: f64 = 10.0;

/// What `--u-max` accepts, in words (the range depends on the plant).
const U_MAX_EXPECTED: &str = "a voltage in (0, 10] V (the amplifier's input range) for the \
extender, or a finite bound > 0 in the controller output's unit for --plant lti:";

fn parse_u_max(s: &str) -> Result<f64, String> {
    parse_in(s, |v| v > 0.0 && v.is_finite(), U_MAX_EXPECTED)
}

fn parse_slew(s: &str) -> Result<f64, String> {
    parse_in(
        s,
        |v| v > 0.0,
        "a slew rate > 0 V/s (per second in the output's unit for --plant lti:; inf disables the limit)",
    )
}

fn parse_force_trip(s: &str) -> Result<f64, String> {
    let max = SafetyConfig::default().f_sensor_max;
    parse_in(
        s,
        |v| v > 0.0 && v <= max,
        "a force in (0, 2000] N (the force sensor's range)",
    )
}

/// The `extender-rt` flag of a `SafetyConfig` field (for error messages).
fn safety_flag(field: &str) -> &'static str {
    match field {
        "u_max" => "--u-max",
        "slew_v_per_s" => "--slew",
        "force_trip" => "--force-trip",
        "watchdog_samples" => "--watchdog-samples",
        "sat_window_s" => "--sat-window",
        "sat_fraction" => "--sat-fraction",
        "osc_cutoff_hz" => "--osc-cutoff",
        "osc_window_s" => "--osc-window",
        "osc_rms_fraction" => "--osc-rms",
        "growth_factor" => "--growth-factor",
        "growth_samples" => "--growth-samples",
        _ => "a safety setting",
    }
}

fn resolve(spec: &str, field: &str) -> Result<SocketAddr, String> {
    spec.to_socket_addrs()
        .map_err(|e| format!("{field} is `{spec}`; expected HOST:PORT ({e})"))?
        .next()
        .ok_or_else(|| format!("{field} is `{spec}`; expected HOST:PORT that resolves"))
}

/// Samples of period `dt` (s) in `duration` (s), at least one.
fn samples_of(duration: f64, dt: f64) -> Result<u64, String> {
    if !(duration > 0.0 && duration.is_finite() && duration <= 86_400.0) {
        return Err(format!(
            "--duration is {duration}; expected a duration in (0, 86400] s"
        ));
    }
    Ok((duration / dt).round().max(1.0) as u64)
}

/// What `--realtime` (or the individual flags) asked of the OS, and what was granted.
fn realtime_setup(a: &RunArgs) -> (u64, Vec<(&'static str, Setup)>) {
    // --realtime by itself does the good configuration; without it only what was asked.
    if a.realtime {
        let req = RealtimeRequest {
            mlock: true,
            ..RealtimeRequest::defaults(a.spin_us, a.rt_priority, a.cpu)
        };
        (req.spin_us, req.apply())
    } else {
        let mut setup = Vec::new();
        if a.mlock {
            setup.push(("mlock", timing::lock_memory()));
        }
        if let Some(cpu) = a.cpu {
            setup.push(("cpu", timing::pin_to_cpu(cpu)));
        }
        if let Some(p) = a.rt_priority {
            setup.push(("sched_fifo", timing::set_fifo_priority(p)));
        }
        (a.spin_us.unwrap_or(0), setup)
    }
}

/// The loop-behaviour settings of the safety layer from the flags (u_max and the
/// slew limit as given; the caller fills in their plant's defaults).
fn safety_from_flags(a: &RunArgs, u_max: f64, slew: f64) -> Result<SafetyConfig, String> {
    let safety = SafetyConfig {
        u_max,
        slew_v_per_s: slew,
        force_trip: a.force_trip,
        watchdog_samples: a.watchdog_samples,
        sat_window_s: a.sat_window,
        sat_fraction: a.sat_fraction,
        osc_cutoff_hz: a.osc_cutoff,
        osc_window_s: a.osc_window,
        osc_rms_fraction: a.osc_rms,
        growth_factor: a.growth_factor,
        growth_samples: a.growth_samples,
        ..Default::default()
    };
    // Settings are checked here, so that an error names the flag (the loop's own
    // check would name the field and blame it on --controller).
    safety.validate().map_err(|e| {
        format!(
            "{} is {}; expected {}",
            safety_flag(e.field),
            e.value,
            e.expected
        )
    })?;
    Ok(safety)
}

fn cmd_run(a: RunArgs) -> Result<(), String> {
    let file =
        ControllerFile::from_path(&a.controller).map_err(|e| format!("--controller: {e}"))?;
    for w in &file.warnings {
        eprintln!("extender-rt: warning: controller file: {w}");
    }
    if let Some(path) = a.plant.strip_prefix("lti:") {
        return cmd_run_lti(&a, &file, Path::new(path));
    }
    if !a.inputs.is_empty() {
        return Err(format!(
            "--input is `{}`; expected it only with --plant lti:FILE (the extender's inputs are --env and --human)",
            a.inputs[0]
        ));
    }
    let samples = samples_of(a.duration, 1e-3)?;
    let u_max = a.u_max.unwrap_or(AMPLIFIER_RANGE_V);
    if u_max > AMPLIFIER_RANGE_V {
        return Err(format!(
            "--u-max is {u_max}; expected a voltage in (0, 10] V (the amplifier's input range)"
        ));
    }
    // Before any work: a bad --log must not cost a run, nor overwrite an input.
    let log_file = match &a.log {
        Some(path) => {
            let table = a.sim.human.strip_prefix("table:").map(Path::new);
            let inputs = [
                ("--controller", Some(a.controller.as_path())),
                ("--key", a.key.as_deref()),
                ("--human table:", table),
            ];
            Some(open_log(path, &inputs)?)
        }
        None => None,
    };
    if a.key.is_some() && !a.plant.starts_with("udp:") {
        eprintln!("extender-rt: warning: --key is used only with --plant udp:HOST:PORT");
    }
    let auth = match &a.key {
        Some(path) => Auth::from_file(path).map_err(|e| e.to_string())?,
        None => Auth::none(),
    };
    let controller = Controller::from_file(&file);
    let dt = 1e-3;
    let safety = safety_from_flags(&a, u_max, a.slew.unwrap_or(20_000.0))?;
    check_alpha(a.alpha).map_err(|e| format!("--alpha is {}; expected {}", e.value, e.expected))?;
    let cfg = PipelineConfig {
        alpha: a.alpha,
        dt,
        safety,
        ..Default::default()
    };
    let sim_cfg = a.sim.config()?;
    // The estimator assumes the identified link (Table 1), whatever the plant. Eq. 8's
    // dead zone, not the continuous one: see `DeadZone` on why in contact.
    let est = LinkEstimator::new(&EstimatorConfig::default(), &sim_cfg.link, DeadZone::Paper)
        .map_err(|e| e.to_string())?;
    let mut pipeline =
        Pipeline::new(cfg, controller, est).map_err(|e| format!("--controller: {e}"))?;
    let (spin_us, setup) = realtime_setup(&a);
    let lcfg = LoopConfig {
        samples,
        realtime: a.realtime,
        spin_ns: spin_us * 1000,
        period_ns: 1_000_000,
    };

    let stop = install_stop_handler();
    for (_, s) in &setup {
        if let Setup::Warning(w) = s {
            eprintln!("extender-rt: warning: {w}");
        }
    }

    let mut log: Vec<LogRecord> =
        Vec::with_capacity(if a.log.is_some() { samples as usize } else { 0 });
    let logref = if a.log.is_some() {
        Some(&mut log)
    } else {
        None
    };
    let mut udp: Option<(UdpStats, Option<String>)> = None;
    let stats = if a.plant == "sim" {
        let mut io = SimIo::new(Simulator::new(sim_cfg).map_err(|e| e.to_string())?);
        run_loop(&mut io, &mut pipeline, &lcfg, logref, stop)
    } else if let Some(addr) = a.plant.strip_prefix("udp:") {
        let peer = resolve(addr, "--plant udp:")?;
        let wait = if a.realtime {
            Duration::ZERO
        } else {
            if !(a.udp_wait_ms >= 0.0 && a.udp_wait_ms <= 10_000.0) {
                return Err(format!(
                    "--udp-wait-ms is {}; expected 0..=10000 ms",
                    a.udp_wait_ms
                ));
            }
            Duration::from_secs_f64(a.udp_wait_ms / 1000.0)
        };
        if !(a.udp_dead_ms > 0.0 && a.udp_dead_ms <= 60_000.0) {
            return Err(format!(
                "--udp-dead-ms is {}; expected a bound in (0, 60000] ms",
                a.udp_dead_ms
            ));
        }
        let ucfg = UdpConfig {
            wait,
            auth,
            dead_after: Duration::from_secs_f64(a.udp_dead_ms / 1000.0),
            ..Default::default()
        };
        // The handshake (hello, retried) completes before the loop starts, so
        // frame 0 is there for the first deadline.
        let mut io = UdpIo::connect(peer, ucfg).map_err(|e| format!("--plant: {e}"))?;
        let st = run_loop(&mut io, &mut pipeline, &lcfg, logref, stop);
        udp = Some((*io.stats(), io.failure().map(|f| f.to_string())));
        drop_io(io);
        st
    } else {
        return Err(format!(
            "--plant is `{}`; expected sim, udp:HOST:PORT or lti:FILE.json",
            a.plant
        ));
    };
    let baseline = if a.baseline_sleep && !stop.load(Ordering::Relaxed) {
        Some(timing::baseline_sleep_loop(1_000_000, samples, &|| {
            stop.load(Ordering::Relaxed)
        }))
    } else {
        None
    };
    // Flush the log even after a stop request.
    if let (Some(path), Some(f)) = (&a.log, log_file) {
        let mut w = std::io::BufWriter::new(f);
        write_csv(&mut w, &log).map_err(|e| format!("--log `{}`: {e}", path.display()))?;
    }
    if a.json {
        let mut v = json_summary(&stats, baseline.as_ref(), &setup, a.realtime, udp.as_ref());
        v["plant"] = serde_json::json!({"kind": if udp.is_some() { "udp" } else { "sim" }});
        println!("{v}");
    } else {
        print_summary(
            &stats,
            baseline.as_ref(),
            &setup,
            a.realtime,
            udp.as_ref(),
            dt,
        );
    }
    Ok(())
}

/// `--input NAME=SPEC` flags as (name, signal).
fn parse_inputs(flags: &[String]) -> Result<Vec<(String, Signal)>, String> {
    flags
        .iter()
        .map(|f| {
            let (name, spec) = f
                .split_once('=')
                .ok_or_else(|| format!("--input is `{f}`; expected NAME=SPEC, e.g. r=step:0.01"))?;
            let sig = Signal::parse(spec)
                .map_err(|exp| format!("--input {name} is `{spec}`; expected {exp}"))?;
            Ok((name.trim().to_string(), sig))
        })
        .collect()
}

/// `run --plant lti:FILE`: the controller against a plant file (module docs).
fn cmd_run_lti(a: &RunArgs, file: &ControllerFile, path: &Path) -> Result<(), String> {
    let plant = PlantFile::from_path(path).map_err(|e| format!("--plant lti: {e}"))?;
    for w in &plant.warnings {
        eprintln!("extender-rt: warning: plant file: {w}");
    }
    if a.key.is_some() {
        eprintln!("extender-rt: warning: --key is used only with --plant udp:HOST:PORT");
    }
    let dt = file.dt;
    let samples = samples_of(a.duration, dt)?;
    let log_file = match &a.log {
        Some(log) => Some(open_log(
            log,
            &[
                ("--controller", Some(a.controller.as_path())),
                ("--plant lti:", Some(path)),
            ],
        )?),
        None => None,
    };
    // u_max: the flag, else each output's own limits (LtiOptions); the check of the
    // other settings needs some finite value meanwhile.
    let safety = safety_from_flags(a, a.u_max.unwrap_or(1.0), a.slew.unwrap_or(f64::INFINITY))?;
    let opts = LtiOptions {
        u_max: a.u_max,
        safety,
        anti_windup: true,
    };
    let signals = parse_inputs(&a.inputs)?;
    let mut lp = LtiLoop::new(file, &plant, &opts, signals).map_err(|e| e.to_string())?;
    let (spin_us, setup) = realtime_setup(a);
    let lcfg = LoopConfig {
        samples,
        realtime: a.realtime,
        spin_ns: spin_us * 1000,
        period_ns: (dt * 1e9).round() as u64,
    };
    let stop = install_stop_handler();
    for (_, s) in &setup {
        if let Setup::Warning(w) = s {
            eprintln!("extender-rt: warning: {w}");
        }
    }
    let mut log = LtiLog::with_capacity(&lp, if a.log.is_some() { samples as usize } else { 0 });
    let logref = if a.log.is_some() {
        Some(&mut log)
    } else {
        None
    };
    let stats = run_lti_loop(&mut lp, &lcfg, logref, stop);
    let baseline = if a.baseline_sleep && !stop.load(Ordering::Relaxed) {
        Some(timing::baseline_sleep_loop(
            lcfg.period_ns,
            samples,
            &|| stop.load(Ordering::Relaxed),
        ))
    } else {
        None
    };
    if let (Some(log_path), Some(f)) = (&a.log, log_file) {
        let mut w = std::io::BufWriter::new(f);
        write_lti_csv(&mut w, &log, &plant, file)
            .map_err(|e| format!("--log `{}`: {e}", log_path.display()))?;
    }
    let exo: Vec<String> = lp
        .exogenous()
        .map(|i| plant.inputs[i].name.clone())
        .collect();
    let outputs: serde_json::Map<String, serde_json::Value> = plant
        .outputs
        .iter()
        .zip(lp.outputs())
        .map(|(c, v)| (c.name.clone(), (*v).into()))
        .collect();
    let info = serde_json::json!({
        "kind": "lti",
        "path": path.display().to_string(),
        "name": plant.name,
        "dt": dt,
        "order": plant.discrete.order(),
        "inputs": plant.inputs.iter().map(|c| serde_json::json!({"name": c.name, "unit": c.unit})).collect::<Vec<_>>(),
        "outputs": plant.outputs.iter().map(|c| serde_json::json!({"name": c.name, "unit": c.unit})).collect::<Vec<_>>(),
        "exogenous": exo,
        "final_outputs": outputs,
        "estimator": serde_json::Value::Null,
        "estimator_note": LTI_ESTIMATOR_NOTE,
    });
    if a.json {
        let mut v = json_summary(&stats, baseline.as_ref(), &setup, a.realtime, None);
        v["plant"] = info;
        println!("{v}");
    } else {
        let mut o = std::io::stdout().lock();
        let _ = writeln!(
            o,
            "plant          lti `{}` ({}): order {}, dt {} s, exogenous inputs {}",
            plant.name,
            path.display(),
            plant.discrete.order(),
            dt,
            if exo.is_empty() {
                "none".into()
            } else {
                exo.join(", ")
            }
        );
        let _ = writeln!(o, "estimator      {LTI_ESTIMATOR_NOTE}");
        drop(o);
        print_summary(&stats, baseline.as_ref(), &setup, a.realtime, None, dt);
        let finals: Vec<String> = plant
            .outputs
            .iter()
            .zip(lp.outputs())
            .map(|(c, v)| format!("{} {v:.6} {}", c.name, c.unit))
            .collect();
        println!("final outputs  {}", finals.join(", "));
    }
    Ok(())
}

/// Why the LTI run has no force estimator (text and JSON reports).
const LTI_ESTIMATOR_NOTE: &str =
    "none: the extender's force estimator (Eqs. 4-8) needs the extender's link; a generic LTI plant has none";

/// Checks `--log` before the run and opens it: not a directory, not one of the
/// run's input files (same device and inode, so links and `./K.json` spellings
/// are caught), in an existing directory.
fn open_log(path: &Path, inputs: &[(&str, Option<&Path>)]) -> Result<std::fs::File, String> {
    use std::os::unix::fs::MetadataExt as _;
    let shown = path.display();
    if let Ok(m) = std::fs::metadata(path) {
        if m.is_dir() {
            return Err(format!(
                "--log `{shown}` is a directory; expected a file path for the CSV log"
            ));
        }
        for &(flag, input) in inputs {
            let Some(input) = input else { continue };
            if let Ok(im) = std::fs::metadata(input) {
                if (im.dev(), im.ino()) == (m.dev(), m.ino()) {
                    return Err(format!(
                        "--log `{shown}` is the same file as {flag} `{}`; expected another path (the log would overwrite it)",
                        input.display()
                    ));
                }
            }
        }
    }
    std::fs::File::create(path).map_err(|e| format!("--log `{shown}`: {e}"))
}

fn drop_io<P: PlantIo>(io: P) {
    drop(io);
}

fn pct_json(p: &Percentiles, with_tails: bool) -> serde_json::Value {
    if with_tails {
        serde_json::json!({"p50": p.p50, "p99": p.p99, "p999": p.p999, "max": p.max, "mean": p.mean})
    } else {
        serde_json::json!({"p50": p.p50, "p99": p.p99, "max": p.max, "mean": p.mean})
    }
}

fn json_summary(
    s: &RunStats,
    b: Option<&BaselineStats>,
    setup: &[(&'static str, Setup)],
    realtime: bool,
    udp: Option<&(UdpStats, Option<String>)>,
) -> serde_json::Value {
    let mut faults = serde_json::Map::new();
    faults.insert("latched".into(), s.latched.map(|(f, _)| f.name()).into());
    faults.insert("latched_at_sample".into(), s.latched.map(|(_, k)| k).into());
    faults.insert("reason".into(), s.latched.map(|(f, _)| f.describe()).into());
    for (k, v) in s.faults.entries() {
        faults.insert(k.into(), v.into());
    }
    // What the OS granted, item by item (--realtime asks for all of them).
    let granted: serde_json::Map<String, serde_json::Value> = setup
        .iter()
        .map(|(k, st)| (k.to_string(), matches!(st, Setup::Ok(_)).into()))
        .collect();
    let mut v = serde_json::json!({
        "samples": s.samples,
        "overruns": s.overruns,
        "realtime": realtime,
        "wall_s": s.wall_s,
        "jitter_us": pct_json(&s.jitter.percentiles(), true),
        "compute_us": pct_json(&s.compute.percentiles(), false),
        "faults": faults,
        "stopped": s.stopped,
        "setup": setup.iter().map(|(_, x)| x.to_string()).collect::<Vec<_>>(),
        "setup_granted": granted,
    });
    if let Some((u, failure)) = udp {
        v["udp"] = serde_json::json!({
            "frames": u.frames,
            "bad_datagrams": u.bad_datagrams,
            "bad_auth": u.bad_auth,
            "wrong_session": u.wrong_session,
            "stale": u.stale,
            "out_of_window": u.out_of_window,
            "resyncs": u.resyncs,
            "hellos": u.hellos,
            "plant_fault_frames": u.plant_fault_frames,
            "plant_failure": failure,
        });
    }
    if let Some(b) = b {
        v["baseline_sleep"] = serde_json::json!({
            "cycles": b.cycles,
            "period_error_us": pct_json(&b.period_error_us, true),
            "drift_ms": b.drift_ms,
            "missed": b.missed,
        });
    }
    v
}

fn print_summary(
    s: &RunStats,
    b: Option<&BaselineStats>,
    setup: &[(&'static str, Setup)],
    realtime: bool,
    udp: Option<&(UdpStats, Option<String>)>,
    dt: f64,
) {
    let j = s.jitter.percentiles();
    let c = s.compute.percentiles();
    let mut o = std::io::stdout().lock();
    for (k, st) in setup {
        let _ = writeln!(o, "setup {k:<11}{st}");
    }
    let _ = writeln!(
        o,
        "samples        {}{}",
        s.samples,
        if s.stopped {
            " (stopped by signal)"
        } else {
            ""
        }
    );
    let _ = writeln!(
        o,
        "wall time      {:.3} s ({:.0}x real time)",
        s.wall_s,
        s.samples as f64 * dt / s.wall_s.max(1e-12)
    );
    if realtime {
        let _ = writeln!(o, "overruns       {}", s.overruns);
        let _ = writeln!(
            o,
            "jitter (µs)    p50 {:.0}  p99 {:.0}  p99.9 {:.0}  max {:.1}",
            j.p50, j.p99, j.p999, j.max
        );
    } else {
        let _ = writeln!(o, "overruns       - (not real time)");
    }
    let _ = writeln!(
        o,
        "compute (µs)   p50 {:.0}  p99 {:.0}  max {:.1}",
        c.p50, c.p99, c.max
    );
    let latched = s.latched.map_or("none".to_string(), |(f, k)| {
        format!("{} at sample {k}: {}", f.name(), f.describe())
    });
    let _ = writeln!(o, "fault latched  {latched}");
    let events: Vec<String> = s
        .faults
        .entries()
        .iter()
        .map(|(k, v)| format!("{k} {v}"))
        .collect();
    let _ = writeln!(o, "events         {}", events.join(" "));
    if let Some((u, failure)) = udp {
        let _ = writeln!(
            o,
            "udp            frames {} bad_datagrams {} bad_auth {} wrong_session {} stale {} out_of_window {} resyncs {} hellos {} plant_fault_frames {}",
            u.frames, u.bad_datagrams, u.bad_auth, u.wrong_session, u.stale, u.out_of_window, u.resyncs, u.hellos, u.plant_fault_frames
        );
        if let Some(why) = failure {
            let _ = writeln!(o, "plant failure  {why}");
        }
    }
    if let Some(b) = b {
        let p = b.period_error_us;
        let _ = writeln!(
            o,
            "baseline sleep {} cycles: period error (µs) p50 {:.0} p99 {:.0} p99.9 {:.0} max {:.1}; drift {:.1} ms ({} deadlines)",
            b.cycles, p.p50, p.p99, p.p999, p.max, b.drift_ms, b.missed
        );
    }
}

fn cmd_baseline(duration: f64, json: bool) -> Result<(), String> {
    let n = samples_of(duration, 1e-3)?;
    let stop = install_stop_handler();
    let b = timing::baseline_sleep_loop(1_000_000, n, &|| stop.load(Ordering::Relaxed));
    if json {
        println!(
            "{}",
            serde_json::json!({"cycles": b.cycles, "period_error_us": pct_json(&b.period_error_us, true), "drift_ms": b.drift_ms, "missed": b.missed})
        );
    } else {
        let p = b.period_error_us;
        println!(
            "baseline sleep {} cycles: period error (µs) p50 {:.0} p99 {:.0} p99.9 {:.0} max {:.1}; drift {:.1} ms",
            b.cycles, p.p50, p.p99, p.p999, p.max, b.drift_ms
        );
    }
    Ok(())
}

fn cmd_serve(a: ServeArgs) -> Result<(), String> {
    let listen: SocketAddr = a.listen.parse().map_err(|_| {
        format!(
            "--listen is `{}`; expected IP:PORT such as 127.0.0.1:9000",
            a.listen
        )
    })?;
    if !(0.0..1.0).contains(&a.drop) {
        return Err(format!(
            "--drop is {}; expected a fraction in [0, 1)",
            a.drop
        ));
    }
    if !(a.delay_ms >= 0.0 && a.delay_ms <= 1000.0) {
        return Err(format!(
            "--delay-ms is {}; expected 0..=1000 ms",
            a.delay_ms
        ));
    }
    if !(a.session_timeout_ms > 0.0 && a.session_timeout_ms <= 3_600_000.0) {
        return Err(format!(
            "--session-timeout-ms is {}; expected a timeout in (0, 3600000] ms",
            a.session_timeout_ms
        ));
    }
    let auth = match &a.key {
        Some(path) => Auth::from_file(path).map_err(|e| e.to_string())?,
        None => Auth::none(),
    };
    let cfg = a.sim.config()?;
    let (sock, local) = bind_server(listen, auth.is_keyed()).map_err(|e| e.to_string())?;
    // The port line is how scripts find a port-0 server.
    println!("listening on {local}");
    let _ = std::io::stdout().flush();
    let opts = ServeOptions {
        drop_prob: a.drop,
        delay_ns: (a.delay_ms * 1e6) as u64,
        seed: a.drop_seed,
        silence_after: a.silence_after,
        fault_after: a.fault_after,
        once: a.once,
        auth,
        session_timeout_ns: (a.session_timeout_ms * 1e6) as u64,
        ..Default::default()
    };
    let stop = install_stop_handler();
    let st = serve(&sock, &cfg, &opts, stop).map_err(|e| e.to_string())?;
    println!(
        "served {} session(s): {} commands, {} frames sent, {} dropped, {} bad datagrams, \
         {} bad tags, {} hellos refused, {} wrong session, {} stale, {} out of window",
        st.sessions,
        st.commands,
        st.sent,
        st.dropped,
        st.bad,
        st.bad_auth,
        st.hello_refused,
        st.wrong_session,
        st.stale,
        st.out_of_window
    );
    Ok(())
}
