//! `baseline-sleep`: the OS's own timing, without the loop.

use super::args::samples_of;
use super::summary::pct_json;
use extender_core::runtime::install_stop_handler;
use extender_core::timing;
use std::sync::atomic::Ordering;

pub(super) fn cmd_baseline(duration: f64, json: bool) -> Result<(), String> {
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
