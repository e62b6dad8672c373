//! What both runs (`--plant sim|udp:` and `--plant lti:`) do around their loop:
//! the real-time setup, the safety flags, the log file checks and the baseline.

use super::args::{safety_flag, RunArgs};
use extender_core::runtime::install_stop_handler;
use extender_core::safety::SafetyConfig;
use extender_core::stall_probe::{self, ProbeConfig, StallProbe};
use extender_core::timing::{self, BaselineStats, RealtimeRequest, Setup};
use std::path::Path;
use std::sync::atomic::{AtomicBool, Ordering};

/// What `--realtime` (or the individual flags) asked of the OS, and what was granted.
pub(super) fn realtime_setup(a: &RunArgs) -> (u64, Vec<(&'static str, Setup)>) {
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
pub(super) fn safety_from_flags(
    a: &RunArgs,
    u_max: f64,
    slew: f64,
) -> Result<SafetyConfig, String> {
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
/// The real-time setup (its warnings printed) and the stop handler, in that
/// order, just before a loop starts: (spin µs, setup report, stop flag).
pub(super) fn start(a: &RunArgs) -> (u64, Vec<(&'static str, Setup)>, &'static AtomicBool) {
    let (spin_us, setup) = realtime_setup(a);
    let stop = install_stop_handler();
    for (_, s) in &setup {
        if let Setup::Warning(w) = s {
            eprintln!("extender-rt: warning: {w}");
        }
    }
    (spin_us, setup, stop)
}

/// `--stall-probe`: the probe on a CPU other than the loop's, started just before the
/// loop (`None` without the flag). Refused without `--realtime` or without a second CPU.
pub(super) fn start_probe(a: &RunArgs) -> Result<Option<StallProbe>, String> {
    let Some(nice) = a.stall_probe else {
        return Ok(None);
    };
    if !a.realtime {
        return Err(format!("--stall-probe {nice} applies to a --realtime run (it explains overruns); expected --realtime with it"));
    }
    let loop_cpu = a.cpu.or_else(timing::default_rt_cpu);
    let cpu = stall_probe::other_cpu(loop_cpu).ok_or_else(|| {
        format!("--stall-probe: no CPU other than the loop's ({loop_cpu:?}) in this process's affinity mask; expected at least two CPUs")
    })?;
    let cfg = ProbeConfig {
        cpu,
        nice,
        threshold_ns: stall_probe::DEFAULT_THRESHOLD_NS,
        capacity: stall_probe::DEFAULT_CAPACITY,
        loop_cpu,
    };
    let probe = StallProbe::start(cfg).map_err(|e| format!("--stall-probe: {e}"))?;
    Ok(Some(probe))
}

/// `--baseline-sleep`: a plain sleep loop of the same period and length after
/// the run, unless a stop was requested.
pub(super) fn baseline(
    a: &RunArgs,
    period_ns: u64,
    samples: u64,
    stop: &AtomicBool,
) -> Option<BaselineStats> {
    if a.baseline_sleep && !stop.load(Ordering::Relaxed) {
        Some(timing::baseline_sleep_loop(period_ns, samples, &|| {
            stop.load(Ordering::Relaxed)
        }))
    } else {
        None
    }
}

/// Checks `--log` before the run and opens it: not a directory, not one of the
/// run's input files (same device and inode, so links and `./K.json` spellings
/// are caught), in an existing directory.
pub(super) fn open_log(
    path: &Path,
    inputs: &[(&str, Option<&Path>)],
) -> Result<std::fs::File, String> {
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
