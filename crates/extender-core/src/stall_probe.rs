//! A stall probe: a low-priority thread on another CPU that spins reading the monotonic
//! clock and records every gap longer than a threshold, so that a real-time run's
//! overruns can be told apart: a gap the probe saw while the guest kernel did not switch
//! it out is a stall of its whole virtual CPU (the hypervisor ran something else), and
//! an overrun of the loop that coincides with one is a guest-wide stall, not the loop's.
//!
//! Why the context-switch count: a low-priority probe on a busy CPU is also switched
//! out by the guest's own scheduler, and that gap says nothing about the hypervisor.
//! `getrusage(RUSAGE_THREAD)` counts the thread's voluntary and involuntary switches;
//! a gap over which the count did not move was spent "running" as far as the guest
//! knows, so the time went to the host (or to interrupts on that CPU). The count is read
//! after every clock read and a gap is marked switched if it changed then or at the next
//! read (a switch on the syscall's return path is counted by the next call): doubtful
//! gaps count as not observed, never as stalls.
//!
//! A stall of the loop's own virtual CPU alone (the host deschedules one vCPU at a time:
//! on the development VM the loop's 100 ms stalls and the probe's were seconds apart) is
//! not seen by the probe's clock, but the guest kernel accounts it as *steal time* of
//! that CPU (KVM's steal clock), which `/proc/stat` shows per CPU in clock ticks
//! (10 ms). The probe reads it every [`STEAL_POLL_NS`], so an overrun whose lateness
//! the loop CPU's steal time covers (to a tick) is the host's too.
//!
//! Hand-written (no crate does this): a few clock reads and `getrusage` calls, the gaps
//! in a buffer preallocated before the run (later gaps are counted only).

use crate::runtime::OverrunEvent;
use crate::timing::{now_ns, pin_to_cpu, Setup};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::thread::JoinHandle;

/// One gap between two clock reads of the probe, CLOCK_MONOTONIC ns.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Gap {
    /// The read before the gap, ns.
    pub start_ns: u64,
    /// The read after it, ns.
    pub end_ns: u64,
    /// The guest switched the probe out during the gap (so it is no evidence of a stall).
    pub switched: bool,
}

impl Gap {
    /// Length, ns.
    pub fn len_ns(&self) -> u64 {
        self.end_ns - self.start_ns
    }
}

/// How the probe runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ProbeConfig {
    /// The CPU to pin the probe to (another than the loop's).
    pub cpu: usize,
    /// Its nice value (-20..=19; 19 the lowest priority, so it takes only idle time).
    pub nice: i32,
    /// Gaps longer than this are recorded, ns.
    pub threshold_ns: u64,
    /// How many gaps (and steal samples) are kept one by one.
    pub capacity: usize,
    /// The loop's CPU, whose steal time the probe samples (`None`: not sampled).
    pub loop_cpu: Option<usize>,
}

/// The steal time of the loop's CPU at one instant.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct StealSample {
    /// When it was read, ns.
    pub t_ns: u64,
    /// The loop CPU's steal time so far, ns (whole clock ticks).
    pub steal_ns: u64,
}

/// How often the probe reads `/proc/stat`: every 5 ms (a read costs ~50 µs of the
/// probe's CPU, 1 %; the counter moves in 10 ms ticks anyway).
pub const STEAL_POLL_NS: u64 = 5_000_000;

/// Default gap threshold: 200 µs, a fifth of the loop's period (shorter gaps cannot
/// make a 1 ms loop overrun; the guest's timer interrupts and tick work are ~10 µs).
pub const DEFAULT_THRESHOLD_NS: u64 = 200_000;
/// Default number of gaps kept (24 bytes each: 1.5 MiB).
pub const DEFAULT_CAPACITY: usize = 65_536;

/// What the probe saw.
#[derive(Debug, Clone)]
pub struct ProbeReport {
    /// The settings it ran with.
    pub config: ProbeConfig,
    /// What the OS granted (the pin, the nice value).
    pub setup: Vec<(&'static str, Setup)>,
    /// The first [`ProbeConfig::capacity`] gaps, in time order.
    pub gaps: Vec<Gap>,
    /// Gaps past the capacity (counted only).
    pub dropped: u64,
    /// The loop CPU's steal time, sampled every [`STEAL_POLL_NS`] (empty if
    /// `/proc/stat` could not be read).
    pub steal: Vec<StealSample>,
    /// One clock tick of `/proc/stat`, ns (the steal time's resolution).
    pub tick_ns: u64,
    /// When it started and stopped watching, ns.
    pub span_ns: (u64, u64),
}

/// A running probe; [`StallProbe::stop`] ends it and returns its report.
#[derive(Debug)]
pub struct StallProbe {
    stop: Arc<AtomicBool>,
    handle: JoinHandle<ProbeReport>,
}

/// The calling thread's context switches so far (voluntary + involuntary).
fn switches() -> i64 {
    // SAFETY: rusage is plain data; getrusage writes at most its size.
    unsafe {
        let mut ru: libc::rusage = std::mem::zeroed();
        libc::getrusage(libc::RUSAGE_THREAD, &mut ru);
        ru.ru_nvcsw + ru.ru_nivcsw
    }
}

/// `nice` for the calling thread only (Linux: setpriority on the thread id).
fn set_thread_nice(nice: i32) -> Setup {
    // SAFETY: gettid has no arguments; setpriority takes plain integers.
    let rc = unsafe {
        let tid = libc::syscall(libc::SYS_gettid) as libc::id_t;
        libc::setpriority(libc::PRIO_PROCESS, tid, nice)
    };
    if rc == 0 {
        Setup::Ok(format!("probe at nice {nice}"))
    } else {
        Setup::Warning(format!(
            "probe nice {nice} not permitted ({})",
            std::io::Error::last_os_error()
        ))
    }
}

/// The probe's loop: clock, switch count, a gap past the threshold recorded.
fn watch(cfg: ProbeConfig, stop: &AtomicBool, setup: Vec<(&'static str, Setup)>) -> ProbeReport {
    let mut gaps: Vec<Gap> = Vec::with_capacity(cfg.capacity);
    let mut dropped = 0;
    let mut sw_prev = switches();
    let mut t_prev = now_ns();
    let start = t_prev;
    // the last gap recorded, marked switched if the count moves at the next read too
    let mut pending = false;
    let mut stat = cfg
        .loop_cpu
        .and_then(|c| StealReader::open(c, cfg.capacity));
    let mut next_poll = t_prev;
    while !stop.load(Ordering::Relaxed) {
        if let Some(r) = stat.as_mut().filter(|_| t_prev >= next_poll) {
            r.poll(t_prev);
            next_poll = t_prev + STEAL_POLL_NS;
            // the read's own time is not a gap (a stall inside it goes unseen)
            t_prev = now_ns();
            sw_prev = switches();
        }
        let t = now_ns();
        let sw = switches();
        let moved = sw != sw_prev;
        if pending {
            if moved {
                if let Some(g) = gaps.last_mut() {
                    g.switched = true;
                }
            }
            pending = false;
        }
        if t - t_prev > cfg.threshold_ns {
            let gap = Gap {
                start_ns: t_prev,
                end_ns: t,
                switched: moved,
            };
            if gaps.len() < gaps.capacity() {
                gaps.push(gap);
                pending = true;
            } else {
                dropped += 1;
            }
        }
        sw_prev = sw;
        t_prev = t;
    }
    ProbeReport {
        config: cfg,
        setup,
        gaps,
        dropped,
        steal: stat.map_or_else(Vec::new, |r| r.samples),
        tick_ns: clock_tick_ns(),
        span_ns: (start, now_ns()),
    }
}

/// One `/proc/stat` clock tick, ns (USER_HZ, 100 on Linux).
fn clock_tick_ns() -> u64 {
    // SAFETY: sysconf takes a constant and has no memory effects.
    let hz = unsafe { libc::sysconf(libc::_SC_CLK_TCK) };
    1_000_000_000 / hz.max(1) as u64
}

/// Reads one CPU's steal time from `/proc/stat` into preallocated buffers.
struct StealReader {
    file: std::fs::File,
    buf: Vec<u8>,
    prefix: Vec<u8>,
    tick_ns: u64,
    samples: Vec<StealSample>,
}

impl StealReader {
    fn open(cpu: usize, capacity: usize) -> Option<Self> {
        Some(StealReader {
            file: std::fs::File::open("/proc/stat").ok()?,
            buf: vec![0; 1 << 16],
            prefix: format!("cpu{cpu} ").into_bytes(),
            tick_ns: clock_tick_ns(),
            samples: Vec::with_capacity(capacity),
        })
    }

    fn poll(&mut self, t_ns: u64) {
        use std::io::{Read as _, Seek as _};
        if self.samples.len() == self.samples.capacity()
            || self.file.seek(std::io::SeekFrom::Start(0)).is_err()
        {
            return;
        }
        let mut len = 0;
        while len < self.buf.len() {
            match self.file.read(&mut self.buf[len..]) {
                Ok(0) | Err(_) => break,
                Ok(k) => len += k,
            }
        }
        if let Some(ticks) = steal_ticks(&self.buf[..len], &self.prefix) {
            self.samples.push(StealSample {
                t_ns,
                steal_ns: ticks * self.tick_ns,
            });
        }
    }
}

/// The steal field (the 8th number) of the `/proc/stat` line starting with `prefix`.
fn steal_ticks(text: &[u8], prefix: &[u8]) -> Option<u64> {
    let line = text
        .split(|&b| b == b'\n')
        .find(|l| l.starts_with(prefix))?;
    let field = line[prefix.len()..]
        .split(|&b| b == b' ')
        .filter(|f| !f.is_empty())
        .nth(7)?;
    std::str::from_utf8(field).ok()?.parse().ok()
}

impl StallProbe {
    /// Starts the probe thread (pinned to `cfg.cpu`, at `cfg.nice`); it watches until
    /// [`stop`](Self::stop). Fails only if the thread cannot be spawned.
    pub fn start(cfg: ProbeConfig) -> std::io::Result<Self> {
        let stop = Arc::new(AtomicBool::new(false));
        let flag = Arc::clone(&stop);
        let handle = std::thread::Builder::new()
            .name("stall-probe".into())
            .spawn(move || {
                let setup = vec![
                    ("probe_cpu", pin_to_cpu(cfg.cpu)),
                    ("probe_nice", set_thread_nice(cfg.nice)),
                ];
                watch(cfg, &flag, setup)
            })?;
        Ok(StallProbe { stop, handle })
    }

    /// Stops the probe and returns what it saw (`None` if its thread panicked).
    pub fn stop(self) -> Option<ProbeReport> {
        self.stop.store(true, Ordering::Relaxed);
        self.handle.join().ok()
    }
}

/// The CPU a probe runs on: the highest-numbered online CPU other than `loop_cpu`
/// (`None` on a single CPU). Not the affinity mask: the caller's thread is usually
/// pinned to the loop's CPU already.
pub fn other_cpu(loop_cpu: Option<usize>) -> Option<usize> {
    // SAFETY: sysconf takes a constant and has no memory effects.
    let online = unsafe { libc::sysconf(libc::_SC_NPROCESSORS_ONLN) };
    (0..online.max(0) as usize)
        .rev()
        .find(|&c| Some(c) != loop_cpu)
}

/// What an overrun coincided with.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum OverrunCause {
    /// The probe's CPU stalled (not switched out) over at least half of the loop's
    /// lateness: the whole guest stalled, the hypervisor's doing.
    GuestStall,
    /// The loop CPU's steal time rose by about the lateness (to a clock tick): the host
    /// took the loop's virtual CPU alone.
    VcpuSteal,
    /// The probe was watching and saw no such stall: the loop's own CPU or the loop.
    NotExplained,
    /// The probe was switched out (or not running) over the lateness: it cannot say.
    Unobserved,
}

impl OverrunCause {
    /// The JSON name.
    pub fn name(self) -> &'static str {
        match self {
            OverrunCause::GuestStall => "guest_stall",
            OverrunCause::VcpuSteal => "vcpu_steal",
            OverrunCause::NotExplained => "not_explained",
            OverrunCause::Unobserved => "unobserved",
        }
    }
}

/// The overlap of [a0, a1) and [b0, b1), ns.
fn overlap(a: (u64, u64), b: (u64, u64)) -> u64 {
    a.1.min(b.1).saturating_sub(a.0.max(b.0))
}

/// Classifies one overrun against the probe's gaps (sorted by time). The loop's
/// lateness is [deadline, wake): a guest stall if clean gaps cover at least half of it,
/// else unobserved if switched gaps (or the probe's absence) cover at least half of the
/// rest, else not explained.
pub fn classify(ev: &OverrunEvent, report: &ProbeReport) -> OverrunCause {
    let late = (ev.deadline_ns, ev.wake_ns);
    let len = late.1 - late.0;
    // outside the probe's span counts as unobserved
    let watched = overlap(late, report.span_ns);
    let first = report.gaps.partition_point(|g| g.end_ns <= late.0);
    let (mut clean, mut switched) = (0, 0);
    for g in report.gaps[first..]
        .iter()
        .take_while(|g| g.start_ns < late.1)
    {
        let o = overlap(late, (g.start_ns, g.end_ns));
        if g.switched {
            switched += o;
        } else {
            clean += o;
        }
    }
    if 2 * clean >= len {
        OverrunCause::GuestStall
    } else if stolen(ev, report) {
        OverrunCause::VcpuSteal
    } else if 2 * (switched + (len - watched)) >= len - clean {
        OverrunCause::Unobserved
    } else {
        OverrunCause::NotExplained
    }
}

/// Whether the loop CPU's steal time rose over the overrun by at least half its
/// lateness, less a tick (the counter's resolution), and by one tick at least: read
/// between the last sample before the deadline and the first one a tick after the
/// wake-up (the guest accounts steal time at its next tick on that CPU).
fn stolen(ev: &OverrunEvent, report: &ProbeReport) -> bool {
    let st = &report.steal;
    let i = st.partition_point(|s| s.t_ns <= ev.deadline_ns);
    let j = st.partition_point(|s| s.t_ns < ev.wake_ns + 2 * report.tick_ns);
    if i == 0 || j >= st.len() {
        return false;
    }
    let rise = st[j].steal_ns - st[i - 1].steal_ns;
    let late = ev.wake_ns - ev.deadline_ns;
    rise >= report.tick_ns && 2 * (rise + report.tick_ns) >= late
}

/// Counts of [`classify`] over a run's logged overrun events.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Attribution {
    /// Overrun events (wake-ups more than a period late) logged and classified.
    pub events: u64,
    /// Deadlines missed in those events (their `missed` summed).
    pub missed: u64,
    /// Deadlines missed in guest-stall events.
    pub guest_stall: u64,
    /// Deadlines missed in events the loop CPU's steal time covers.
    pub vcpu_steal: u64,
    /// Deadlines missed in events the probe saw no stall for.
    pub not_explained: u64,
    /// Deadlines missed in events the probe could not observe.
    pub unobserved: u64,
}

/// Classifies every event (missed deadlines counted, as the run's `overruns` are).
pub fn attribute(events: &[OverrunEvent], report: &ProbeReport) -> Attribution {
    let mut a = Attribution::default();
    for ev in events {
        a.events += 1;
        a.missed += ev.missed;
        match classify(ev, report) {
            OverrunCause::GuestStall => a.guest_stall += ev.missed,
            OverrunCause::VcpuSteal => a.vcpu_steal += ev.missed,
            OverrunCause::NotExplained => a.not_explained += ev.missed,
            OverrunCause::Unobserved => a.unobserved += ev.missed,
        }
    }
    a
}

#[cfg(test)]
mod tests {
    use super::*;

    fn report(gaps: &[(u64, u64, bool)]) -> ProbeReport {
        ProbeReport {
            config: ProbeConfig {
                cpu: 0,
                nice: 19,
                threshold_ns: DEFAULT_THRESHOLD_NS,
                capacity: 16,
                loop_cpu: Some(1),
            },
            setup: Vec::new(),
            gaps: gaps
                .iter()
                .map(|&(s, e, sw)| Gap {
                    start_ns: s,
                    end_ns: e,
                    switched: sw,
                })
                .collect(),
            dropped: 0,
            steal: Vec::new(),
            tick_ns: 10_000_000,
            span_ns: (0, 100_000_000),
        }
    }

    fn late(deadline_ns: u64, wake_ns: u64) -> OverrunEvent {
        OverrunEvent {
            deadline_ns,
            wake_ns,
            missed: (wake_ns - deadline_ns) / 1_000_000,
        }
    }

    #[test]
    fn an_overrun_inside_a_clean_gap_is_a_guest_stall() {
        // the loop 3 ms late over [10, 13) ms; the probe stalled [9.9, 12.9) ms unswitched
        let r = report(&[(1_000_000, 1_300_000, true), (9_900_000, 12_900_000, false)]);
        let ev = late(10_000_000, 13_000_000);
        assert_eq!(classify(&ev, &r), OverrunCause::GuestStall);
        // the same gap, switched out: no evidence either way
        let r = report(&[(9_900_000, 12_900_000, true)]);
        assert_eq!(classify(&ev, &r), OverrunCause::Unobserved);
        // no gap at all while the probe watched: the loop's own
        assert_eq!(classify(&ev, &report(&[])), OverrunCause::NotExplained);
        // a short clean gap covering a third of the lateness is not enough
        let r = report(&[(10_000_000, 11_000_000, false)]);
        assert_eq!(classify(&ev, &r), OverrunCause::NotExplained);
    }

    #[test]
    fn outside_the_probe_span_is_unobserved_and_attribution_sums() {
        let r = report(&[(20_000_000, 22_000_000, false)]);
        let evs = [
            late(200_000_000, 202_000_000), // after the probe stopped
            late(20_000_000, 22_000_000),   // in a clean gap: 2 missed
            late(50_000_000, 53_500_000),   // nothing seen: 3 missed
        ];
        assert_eq!(classify(&evs[0], &r), OverrunCause::Unobserved);
        let a = attribute(&evs, &r);
        assert_eq!(a.events, 3);
        assert_eq!(a.missed, 7);
        assert_eq!((a.guest_stall, a.not_explained, a.unobserved), (2, 3, 2));
    }

    #[test]
    fn the_probe_runs_and_stops_with_sorted_gaps() {
        // nice 0 here (the test harness's threads compete with it): the mechanics only
        let cfg = ProbeConfig {
            cpu: crate::timing::default_rt_cpu().unwrap_or(0),
            nice: 0,
            threshold_ns: DEFAULT_THRESHOLD_NS,
            capacity: 1024,
            loop_cpu: Some(0),
        };
        let p = StallProbe::start(cfg).unwrap();
        std::thread::sleep(std::time::Duration::from_millis(50));
        let r = p.stop().unwrap();
        assert!(r.span_ns.1 > r.span_ns.0);
        assert!(r.gaps.windows(2).all(|w| w[0].end_ns <= w[1].start_ns));
        assert!(r.gaps.iter().all(|g| g.len_ns() > cfg.threshold_ns));
        assert_eq!(r.setup.len(), 2);
        // /proc/stat is read as the probe starts and every 5 ms after; steal never falls
        assert!(!r.steal.is_empty(), "no steal sample");
        assert!(r.steal.windows(2).all(|w| w[0].steal_ns <= w[1].steal_ns));
        assert_eq!(r.tick_ns, 10_000_000, "USER_HZ 100 on Linux");
    }

    #[test]
    fn steal_time_over_the_lateness_is_the_hosts() {
        // the loop 100 ms late over [20, 120) ms; steal time of its CPU read every 5 ms
        let ev = late(20_000_000, 120_000_000);
        let mut r = report(&[]);
        r.steal = (0..40u64)
            .map(|k| StealSample {
                t_ns: k * 5_000_000,
                // 10 ticks (100 ms) accounted at 125 ms, after the vCPU came back
                steal_ns: if k * 5 >= 125 {
                    200_000_000
                } else {
                    100_000_000
                },
            })
            .collect();
        assert_eq!(classify(&ev, &r), OverrunCause::VcpuSteal);
        // one tick is not enough for 100 ms
        for s in r.steal.iter_mut().filter(|s| s.steal_ns > 100_000_000) {
            s.steal_ns = 110_000_000;
        }
        assert_eq!(classify(&ev, &r), OverrunCause::NotExplained);
    }

    #[test]
    fn the_steal_field_is_the_eighth_number_of_its_cpu_line() {
        let text = b"cpu  1 2 3 4 5 6 7 99 0 0\ncpu0 10 20 30 40 50 60 70 42 0 0\ncpu1 1 1 1 1 1 1 1 7 0 0\n";
        assert_eq!(steal_ticks(text, b"cpu0 "), Some(42));
        assert_eq!(steal_ticks(text, b"cpu1 "), Some(7));
        assert_eq!(steal_ticks(text, b"cpu2 "), None);
    }
}
