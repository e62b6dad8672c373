//! `run --plant sim` and `run --plant udp:HOST:PORT`: the extender's loop (force
//! estimator, Fs/Ef filters, controller, safety) against the in-process
//! simulator or a plant over UDP.

use super::args::{auth_from, resolve, run_samples, RunArgs, AMPLIFIER_RANGE_V};
use super::loop_setup::{baseline, open_log, safety_from_flags, start, start_probe};
use super::summary::{json_summary, print_summary, Finished, UdpReport};
use extender_core::estimator::{DeadZone, EstimatorConfig};
use extender_core::runtime::{
    check_alpha, check_extender_channels, run_loop, CsvLog, LinkEstimator, LogRecord, LoopConfig,
    Pipeline, PipelineConfig, PlantIo, RecordSink, RunStats,
};
use extender_core::sim::{ExtenderSimConfig, SimIo, Simulator};
use extender_core::udp::{Auth, UdpConfig, UdpIo};
use extender_core::{Controller, ControllerFile};
use std::path::Path;
use std::sync::atomic::AtomicBool;
use std::time::Duration;

/// The extender's period, s (the paper's 1 kHz).
const DT: f64 = 1e-3;

/// `run` against the extender (the controller file is loaded; `--plant` is not
/// `lti:`). Every flag is checked before the loop starts.
pub(super) fn cmd_run_extender(a: &RunArgs, file: &ControllerFile) -> Result<(), String> {
    if !a.inputs.is_empty() {
        return Err(format!(
            "--input is `{}`; expected it only with --plant lti:FILE (the extender's inputs are --env and --human)",
            a.inputs[0]
        ));
    }
    // The controller's channels must be the extender's (forces in N, volts out),
    // by the rule of python/extender/compat.py (`check_extender_channels`).
    check_extender_channels(&file.name, &file.inputs, &file.outputs)
        .map_err(|e| format!("--controller: {e}"))?;
    let samples = run_samples(a.duration, DT, "the extender's period", a.realtime)?;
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
                ("--controller", a.controller.as_deref()),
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
    let auth = auth_from(a.key.as_deref())?;
    let (mut pipeline, sim_cfg) = extender_pipeline(a, file, u_max)?;
    let (spin_us, setup, stop) = start(a);
    let lcfg = LoopConfig {
        samples,
        realtime: a.realtime,
        spin_ns: spin_us * 1000,
        period_ns: 1_000_000,
    };
    // The log is streamed to the file as the run goes (`CsvLog`: a buffer allocated
    // here, rows formatted into it between samples), never held for the whole run.
    let log_err = |e: std::io::Error| {
        let path = a.log.as_deref().unwrap_or(Path::new(""));
        format!("--log `{}`: {e}", path.display())
    };
    let mut log = log_file.map(CsvLog::new).transpose().map_err(log_err)?;
    let logref = log.as_mut().map(|l| l as &mut dyn RecordSink<LogRecord>);
    let plant = Plant { sim_cfg, auth };
    let probe = start_probe(a)?;
    let (stats, udp) = plant.run(a, &mut pipeline, &lcfg, logref, stop)?;
    let probe = probe.and_then(|p| p.stop());
    // Flush the log even after a stop request or a trip.
    if let Some(l) = log {
        l.finish().map_err(log_err)?;
    }
    let baseline = baseline(a, 1_000_000, samples, stop);
    let kind = if udp.is_some() { "udp" } else { "sim" };
    let run = Finished {
        stats,
        baseline,
        setup,
        realtime: a.realtime,
        udp,
        probe,
    };
    if a.json {
        let mut v = json_summary(&run);
        v["plant"] = serde_json::json!({ "kind": kind });
        println!("{v}");
    } else {
        print_summary(&run, DT);
    }
    Ok(())
}

/// The pipeline from the flags and the controller, and the simulator settings
/// (whose link the estimator assumes).
fn extender_pipeline(
    a: &RunArgs,
    file: &ControllerFile,
    u_max: f64,
) -> Result<(Pipeline<LinkEstimator>, ExtenderSimConfig), String> {
    let controller = Controller::from_file(file);
    let safety = safety_from_flags(a, u_max, a.slew.unwrap_or(20_000.0))?;
    check_alpha(a.alpha).map_err(|e| format!("--alpha is {}; expected {}", e.value, e.expected))?;
    let cfg = PipelineConfig {
        alpha: a.alpha,
        dt: DT,
        safety,
        ..Default::default()
    };
    let sim_cfg = a.sim.config()?;
    // The estimator assumes the identified link (Table 1), whatever the plant. Eq. 8's
    // dead zone, not the continuous one: see `DeadZone` on why in contact.
    let est = LinkEstimator::new(&EstimatorConfig::default(), &sim_cfg.link, DeadZone::Paper)
        .map_err(|e| e.to_string())?;
    let pipeline = Pipeline::new(cfg, controller, est).map_err(|e| format!("--controller: {e}"))?;
    Ok((pipeline, sim_cfg))
}

/// The plant of `--plant sim` or `--plant udp:` with what it needs.
struct Plant {
    sim_cfg: ExtenderSimConfig,
    auth: Auth,
}

impl Plant {
    /// Runs the loop against the plant `--plant` names; the UDP client's report
    /// with it when the plant is remote.
    fn run(
        self,
        a: &RunArgs,
        pipeline: &mut Pipeline<LinkEstimator>,
        lcfg: &LoopConfig,
        logref: Option<&mut dyn RecordSink<LogRecord>>,
        stop: &AtomicBool,
    ) -> Result<(RunStats, Option<UdpReport>), String> {
        if a.plant == "sim" {
            let mut io = SimIo::new(Simulator::new(self.sim_cfg).map_err(|e| e.to_string())?);
            Ok((run_loop(&mut io, pipeline, lcfg, logref, stop), None))
        } else if let Some(addr) = a.plant.strip_prefix("udp:") {
            let peer = resolve(addr, "--plant udp:")?;
            let ucfg = udp_config(a, self.auth)?;
            // The handshake (hello, retried) completes before the loop starts, so
            // frame 0 is there for the first deadline.
            let mut io = UdpIo::connect(peer, ucfg).map_err(|e| format!("--plant: {e}"))?;
            let st = run_loop(&mut io, pipeline, lcfg, logref, stop);
            let udp = (*io.stats(), io.failure().map(|f| f.to_string()));
            drop_io(io);
            Ok((st, Some(udp)))
        } else {
            Err(format!(
                "--plant is `{}`; expected sim, udp:HOST:PORT or lti:FILE.json",
                a.plant
            ))
        }
    }
}

/// The UDP client's settings from `--udp-wait-ms` and `--udp-dead-ms`.
pub(super) fn udp_config(a: &RunArgs, auth: Auth) -> Result<UdpConfig, String> {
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
    Ok(UdpConfig {
        wait,
        auth,
        dead_after: Duration::from_secs_f64(a.udp_dead_ms / 1000.0),
        ..Default::default()
    })
}

fn drop_io<P: PlantIo>(io: P) {
    drop(io);
}
