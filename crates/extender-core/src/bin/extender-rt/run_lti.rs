//! `run --plant lti:FILE`: the controller against the user's discrete LTI plant.

use super::args::{run_samples, RunArgs};
use super::loop_setup::{baseline, open_log, safety_from_flags, start, start_probe};
use super::summary::{json_summary, print_summary, Finished};
use extender_core::lti_loop::{
    lti_csv_columns, run_lti_loop, LtiCsvLog, LtiLoop, LtiOptions, LtiSink, Signal,
};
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
    let samples = run_samples(a.duration, dt, "--controller dt", a.realtime)?;
    if a.log.is_some() {
        // The column names, before the file is created (a refused run leaves it as it was).
        lti_csv_columns(&plant, file).map_err(|e| e.to_string())?;
    }
    let log_file = match &a.log {
        Some(log) => Some(open_log(
            log,
            &[
                ("--controller", a.controller.as_deref()),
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
    // Streamed to the file as the run goes (`LtiCsvLog`: its buffer allocated here,
    // rows formatted into it between samples), never held for the whole run.
    let log_err = |e: String| {
        let p = a.log.as_deref().unwrap_or(Path::new(""));
        format!("--log `{}`: {e}", p.display())
    };
    let mut log = match log_file {
        Some(f) => Some(LtiCsvLog::new(f, &plant, file).map_err(|e| log_err(e.to_string()))?),
        None => None,
    };
    let logref = log.as_mut().map(|l| l as &mut dyn LtiSink);
    let probe = start_probe(a)?;
    let stats = run_lti_loop(&mut lp, &lcfg, logref, stop);
    let probe = probe.and_then(|p| p.stop());
    if let Some(l) = log {
        l.finish().map_err(|e| log_err(e.to_string()))?;
    }
    let baseline = baseline(a, lcfg.period_ns, samples, stop);
    let run = Finished {
        stats,
        baseline,
        setup,
        realtime: a.realtime,
        udp: None,
        probe,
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
    // A non-finite final output is no value: null in JSON, `n/a` in the text, and
    // both say why (`final_outputs_note`), the same way.
    let note = final_outputs_note(plant, lp, run);
    let outputs: serde_json::Map<String, serde_json::Value> = plant
        .outputs
        .iter()
        .zip(lp.outputs())
        .map(|(c, v)| {
            let v = if v.is_finite() {
                (*v).into()
            } else {
                serde_json::Value::Null
            };
            (c.name.clone(), v)
        })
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
        "final_outputs_note": note,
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
            .map(|(c, v)| {
                if v.is_finite() {
                    format!("{} {v:.6} {}", c.name, c.unit)
                } else {
                    format!("{} n/a {}", c.name, c.unit)
                }
            })
            .collect();
        println!("final outputs  {}", finals.join(", "));
        if let Some(n) = note {
            println!("               {n}");
        }
    }
}

/// Why some final outputs are not reported (None when all are finite): which
/// ones were non-finite, and the trip that stopped the loop, if any.
fn final_outputs_note(plant: &PlantFile, lp: &LtiLoop, run: &Finished) -> Option<String> {
    let bad: Vec<String> = plant
        .outputs
        .iter()
        .zip(lp.outputs())
        .filter(|(_, v)| !v.is_finite())
        .map(|(c, v)| format!("`{}` ({v})", c.name))
        .collect();
    if bad.is_empty() {
        return None;
    }
    let trip = match run.stats.latched {
        Some((f, k)) => format!("; the run tripped {} at sample {k}", f.name()),
        None => String::new(),
    };
    Some(format!(
        "not finite, so not reported: {}{trip}",
        bad.join(", ")
    ))
}
