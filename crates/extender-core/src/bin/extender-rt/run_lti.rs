//! `run --plant lti:FILE`: the controller against the user's discrete LTI plant.

use super::args::{samples_of, RunArgs};
use super::loop_setup::{baseline, open_log, safety_from_flags, start};
use super::summary::{json_summary, print_summary, Finished};
use extender_core::lti_loop::{run_lti_loop, write_lti_csv, LtiLog, LtiLoop, LtiOptions, Signal};
use extender_core::lti_plant::PlantFile;
use extender_core::runtime::LoopConfig;
use extender_core::ControllerFile;
use std::io::Write as _;
use std::path::Path;

/// `run --plant lti:FILE`: the controller against a plant file (module docs).
pub(super) fn cmd_run_lti(a: &RunArgs, file: &ControllerFile, path: &Path) -> Result<(), String> {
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
    let (spin_us, setup, stop) = start(a);
    let lcfg = LoopConfig {
        samples,
        realtime: a.realtime,
        spin_ns: spin_us * 1000,
        period_ns: (dt * 1e9).round() as u64,
    };
    let mut log = LtiLog::with_capacity(&lp, if a.log.is_some() { samples as usize } else { 0 });
    let logref = if a.log.is_some() {
        Some(&mut log)
    } else {
        None
    };
    let stats = run_lti_loop(&mut lp, &lcfg, logref, stop);
    let baseline = baseline(a, lcfg.period_ns, samples, stop);
    if let (Some(log_path), Some(f)) = (&a.log, log_file) {
        let mut w = std::io::BufWriter::new(f);
        write_lti_csv(&mut w, &log, &plant, file)
            .map_err(|e| format!("--log `{}`: {e}", log_path.display()))?;
    }
    let run = Finished {
        stats,
        baseline,
        setup,
        realtime: a.realtime,
        udp: None,
    };
    report(a, path, dt, &plant, &lp, &run);
    Ok(())
}

/// Why the LTI run has no force estimator (text and JSON reports).
const LTI_ESTIMATOR_NOTE: &str =
    "none: the extender's force estimator (Eqs. 4-8) needs the extender's link; a generic LTI plant has none";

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

/// The LTI run's report: the JSON object (`--json`) or the text summary, each
/// with the plant's description and final outputs.
fn report(a: &RunArgs, path: &Path, dt: f64, plant: &PlantFile, lp: &LtiLoop, run: &Finished) {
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
        let mut v = json_summary(run);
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
        print_summary(run, dt);
        let finals: Vec<String> = plant
            .outputs
            .iter()
            .zip(lp.outputs())
            .map(|(c, v)| format!("{} {v:.6} {}", c.name, c.unit))
            .collect();
        println!("final outputs  {}", finals.join(", "));
    }
}
