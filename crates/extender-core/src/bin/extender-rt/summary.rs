//! The run report: one JSON object (`--json`) or the text summary.

use extender_core::runtime::RunStats;
use extender_core::stall_probe::{attribute, classify, OverrunCause, ProbeReport};
use extender_core::timing::{BaselineStats, Percentiles, Setup};
use extender_core::udp::UdpStats;
use std::io::Write as _;

pub(super) fn pct_json(p: &Percentiles, with_tails: bool) -> serde_json::Value {
    if with_tails {
        serde_json::json!({"p50": p.p50, "p99": p.p99, "p999": p.p999, "max": p.max, "mean": p.mean})
    } else {
        serde_json::json!({"p50": p.p50, "p99": p.p99, "max": p.max, "mean": p.mean})
    }
}

/// What the UDP client saw, and why the plant failed if it did.
pub(super) type UdpReport = (UdpStats, Option<String>);

/// A finished loop, as both reports show it.
pub(super) struct Finished {
    pub(super) stats: RunStats,
    /// The `--baseline-sleep` loop after the run, if any.
    pub(super) baseline: Option<BaselineStats>,
    /// What the real-time setup asked for and got.
    pub(super) setup: Vec<(&'static str, Setup)>,
    pub(super) realtime: bool,
    /// The UDP client's report (`--plant udp:` only).
    pub(super) udp: Option<UdpReport>,
    /// The `--stall-probe` report, if any.
    pub(super) probe: Option<ProbeReport>,
}

impl Finished {
    fn parts(&self) -> Parts<'_> {
        (
            &self.stats,
            self.baseline.as_ref(),
            &self.setup,
            self.realtime,
            self.udp.as_ref(),
        )
    }
}

type Parts<'a> = (
    &'a RunStats,
    Option<&'a BaselineStats>,
    &'a [(&'static str, Setup)],
    bool,
    Option<&'a UdpReport>,
);

/// The report as one JSON object (`--json`); the caller adds `plant`.
pub(super) fn json_summary(run: &Finished) -> serde_json::Value {
    let (s, b, setup, realtime, udp) = run.parts();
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
    if let Some(p) = &run.probe {
        v["stall_probe"] = probe_json(p, s);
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

/// The report as text, `dt` the loop's period, s.
pub(super) fn print_summary(run: &Finished, dt: f64) {
    let (s, b, setup, realtime, udp) = run.parts();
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
    if let Some(p) = &run.probe {
        let _ = writeln!(
            o,
            "stall probe    {}",
            probe_json(p, s)["summary"].as_str().unwrap_or("")
        );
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

/// How many not-explained overruns the report lists one by one.
const NOT_EXPLAINED_LISTED: usize = 20;

/// The `--stall-probe` report: what the probe saw and each overrun's class.
fn probe_json(p: &ProbeReport, s: &RunStats) -> serde_json::Value {
    let clean = || p.gaps.iter().filter(|g| !g.switched);
    let stall_max = clean().map(|g| g.len_ns()).max().unwrap_or(0);
    let stall_total: u64 = clean().map(|g| g.len_ns()).sum();
    let switched: u64 = p
        .gaps
        .iter()
        .filter(|g| g.switched)
        .map(|g| g.len_ns())
        .sum();
    let span = (p.span_ns.1 - p.span_ns.0).max(1);
    let a = attribute(&s.overrun_events, p);
    let not_logged = s.overruns - a.missed;
    let listed: Vec<serde_json::Value> = s
        .overrun_events
        .iter()
        .filter(|e| classify(e, p) == OverrunCause::NotExplained)
        .take(NOT_EXPLAINED_LISTED)
        .map(|e| {
            serde_json::json!({
                "t_s": e.deadline_ns.saturating_sub(p.span_ns.0) as f64 * 1e-9,
                "late_us": (e.wake_ns - e.deadline_ns) as f64 * 1e-3,
                "missed": e.missed,
            })
        })
        .collect();
    let summary = format!(
        "CPU {} nice {}: {} stalls > {} µs (max {:.2} ms, total {:.1} ms), switched out {:.1} % of the run; overruns {}: guest stall {}, vCPU steal {}, not explained {}, unobserved {}{}",
        p.config.cpu,
        p.config.nice,
        clean().count(),
        p.config.threshold_ns / 1000,
        stall_max as f64 * 1e-6,
        stall_total as f64 * 1e-6,
        100.0 * switched as f64 / span as f64,
        s.overruns,
        a.guest_stall,
        a.vcpu_steal,
        a.not_explained,
        a.unobserved,
        if not_logged > 0 { format!(", not logged {not_logged}") } else { String::new() },
    );
    serde_json::json!({
        "cpu": p.config.cpu,
        "nice": p.config.nice,
        "threshold_us": p.config.threshold_ns as f64 * 1e-3,
        "setup": p.setup.iter().map(|(_, x)| x.to_string()).collect::<Vec<_>>(),
        "gaps": p.gaps.len(),
        "gaps_dropped": p.dropped,
        "stalls": clean().count(),
        "stall_max_us": stall_max as f64 * 1e-3,
        "stall_total_ms": stall_total as f64 * 1e-6,
        "switched_out_ms": switched as f64 * 1e-6,
        "watched_fraction": 1.0 - switched as f64 / span as f64,
        "steal_samples": p.steal.len(),
        "loop_cpu_steal_ms": p.steal.last().zip(p.steal.first()).map(|(l, f)| (l.steal_ns - f.steal_ns) as f64 * 1e-6),
        "steal_tick_ms": p.tick_ns as f64 * 1e-6,
        "overruns": {
            "total": s.overruns,
            "events": a.events,
            "guest_stall": a.guest_stall,
            "vcpu_steal": a.vcpu_steal,
            "not_explained": a.not_explained,
            "unobserved": a.unobserved,
            "not_logged": not_logged,
        },
        "not_explained_events": listed,
        "longest_stalls": longest_stalls(p),
        "summary": summary,
    })
}

/// The probe's longest stalls (not switched out), in time order: t_s from the probe's
/// start, len_us.
fn longest_stalls(p: &ProbeReport) -> Vec<serde_json::Value> {
    let mut clean: Vec<_> = p.gaps.iter().filter(|g| !g.switched).collect();
    clean.sort_by_key(|g| std::cmp::Reverse(g.len_ns()));
    clean.truncate(NOT_EXPLAINED_LISTED);
    clean.sort_by_key(|g| g.start_ns);
    clean
        .iter()
        .map(|g| {
            serde_json::json!({
                "t_s": (g.start_ns - p.span_ns.0) as f64 * 1e-9,
                "len_us": g.len_ns() as f64 * 1e-3,
            })
        })
        .collect()
}
