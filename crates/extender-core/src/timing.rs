//! Timing of the 1 kHz loop: the monotonic clock, a periodic timer on absolute
//! deadlines, real-time process setup, and preallocated µs histograms.
//!
//! Why absolute deadlines: a relative `sleep(period)` adds the compute time and the
//! wake-up latency to every cycle and drifts (0.3 s behind after 5 s on the
//! development VM, `docs/realtime.md`). `clock_nanosleep(TIMER_ABSTIME)`
//! on CLOCK_MONOTONIC wakes relative to a fixed grid, so errors do not accumulate.
//! The kernel's wake-up itself costs ~100 µs on that VM; sleeping to
//! `deadline - spin` and spinning on the clock for the rest removes it, at the
//! price of burning the spin margin of CPU each cycle (a setting, default 0).
//!
//! Overruns: when a cycle wakes more than one period late, the timer skips ahead
//! to the next deadline still in the future and counts the deadlines missed (as
//! ros2_control's controller manager does), instead of running a burst of
//! catch-up cycles with stale data.

use std::fmt;

/// Nanoseconds on CLOCK_MONOTONIC.
#[inline]
pub fn now_ns() -> u64 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: `ts` is a valid, writable timespec; CLOCK_MONOTONIC always exists on Linux.
    unsafe { libc::clock_gettime(libc::CLOCK_MONOTONIC, &mut ts) };
    ts.tv_sec as u64 * 1_000_000_000 + ts.tv_nsec as u64
}

/// Sleeps until the absolute CLOCK_MONOTONIC time `t_ns` (retries on EINTR unless
/// `stop` says to give up).
fn sleep_until_ns(t_ns: u64, stop: &dyn Fn() -> bool) {
    let ts = libc::timespec {
        tv_sec: (t_ns / 1_000_000_000) as libc::time_t,
        tv_nsec: (t_ns % 1_000_000_000) as libc::c_long,
    };
    loop {
        // SAFETY: `ts` is a valid timespec; a null `rem` is allowed with TIMER_ABSTIME.
        let rc = unsafe {
            libc::clock_nanosleep(
                libc::CLOCK_MONOTONIC,
                libc::TIMER_ABSTIME,
                &ts,
                std::ptr::null_mut(),
            )
        };
        if rc != libc::EINTR || stop() {
            return;
        }
    }
}

/// What one [`PeriodicTimer::wait`] observed.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Wake {
    /// Time woken, ns (CLOCK_MONOTONIC).
    pub now_ns: u64,
    /// How late the wake-up was against the deadline, ns (0 if early).
    pub late_ns: u64,
    /// Deadlines skipped because the loop was more than one period late.
    pub missed: u64,
}

/// The least time left before a deadline for [`PeriodicTimer::wait_warm`] to warm the
/// loop, ns: a warm-up costs a few µs (one sample's reads without its writes), so with
/// 50 µs left it cannot push the wake-up past the deadline.
pub const WARM_MARGIN_NS: u64 = 50_000;

/// Touches `bytes` of the calling thread's stack once (before a real-time loop), so
/// that its pages are mapped (and locked, after `mlockall(MCL_FUTURE)`) before the
/// first deadline instead of faulting inside a timed sample.
#[inline(never)]
pub fn prefault_stack() {
    let mut buf = [0u8; PREFAULT_STACK_BYTES];
    // one write per 4 KiB page; black_box keeps the writes
    for i in (0..buf.len()).step_by(4096) {
        buf[i] = 1;
    }
    std::hint::black_box(&mut buf);
}

/// How much stack [`prefault_stack`] touches: 256 KiB, far more than a sample uses
/// (its records are a few KiB) and far less than the 8 MiB main-thread stack.
pub const PREFAULT_STACK_BYTES: usize = 256 * 1024;

/// A periodic timer on absolute deadlines with an optional final spin.
#[derive(Debug, Clone)]
pub struct PeriodicTimer {
    period_ns: u64,
    spin_ns: u64,
    next_ns: u64,
    overruns: u64,
}

impl PeriodicTimer {
    /// A timer whose first deadline is one period from now.
    pub fn new(period_ns: u64, spin_ns: u64) -> Self {
        let period_ns = period_ns.max(1);
        PeriodicTimer {
            period_ns,
            spin_ns: spin_ns.min(period_ns),
            next_ns: now_ns() + period_ns,
            overruns: 0,
        }
    }

    /// Period, ns.
    pub fn period_ns(&self) -> u64 {
        self.period_ns
    }

    /// Total deadlines missed so far.
    pub fn overruns(&self) -> u64 {
        self.overruns
    }

    /// The next deadline, ns.
    pub fn next_deadline_ns(&self) -> u64 {
        self.next_ns
    }

    /// Waits for the next deadline: sleeps to `deadline - spin`, spins to the
    /// deadline, then advances the deadline by one period, or skips ahead to the
    /// first deadline in the future if this one was missed by more than a period.
    pub fn wait(&mut self, stop: &dyn Fn() -> bool) -> Wake {
        self.wait_warm(stop, &mut || {})
    }

    /// [`wait`](Self::wait), calling `warm` once in the spin, [`WARM_MARGIN_NS`] before
    /// the deadline (as late as is safe, so that interrupts in the spin have little time
    /// to evict what it brought in; skipped if the sleep woke later than that): the loop's own code and data
    /// are cache-cold after a sleep in which other processes ran on the CPU, and the
    /// first touch of them costs inside the timed window (the 3-joint loop's compute
    /// p50 was 13 µs in real time against 9 µs free-running, docs/realtime.md).
    pub fn wait_warm(&mut self, stop: &dyn Fn() -> bool, warm: &mut dyn FnMut()) -> Wake {
        let deadline = self.next_ns;
        let before = now_ns();
        if before + self.spin_ns < deadline {
            sleep_until_ns(deadline - self.spin_ns, stop);
        }
        let mut now = now_ns();
        if now + WARM_MARGIN_NS < deadline {
            // warm as late as it can safely be: less time for interrupts to evict it
            while now + WARM_MARGIN_NS < deadline {
                now = now_ns();
            }
            warm();
            now = now_ns();
        }
        // Spin on the clock itself, without `spin_loop()` (x86 PAUSE): in a KVM guest
        // a tight PAUSE loop triggers pause-loop exiting and the host may deschedule
        // the vCPU, the opposite of what the spin is for.
        while now < deadline {
            now = now_ns();
        }
        let late = now - deadline;
        let missed = late / self.period_ns;
        self.overruns += missed;
        self.next_ns = deadline + (missed + 1) * self.period_ns;
        Wake {
            now_ns: now,
            late_ns: late,
            missed,
        }
    }
}

/// Result of one real-time setup step.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Setup {
    /// Applied.
    Ok(String),
    /// Not permitted or failed; the loop keeps running without it.
    Warning(String),
}

impl fmt::Display for Setup {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Setup::Ok(s) => write!(f, "ok: {s}"),
            Setup::Warning(s) => write!(f, "warning: {s}"),
        }
    }
}

fn errno_text() -> String {
    std::io::Error::last_os_error().to_string()
}

/// `SCHED_FIFO` at `priority` (1-99) for the calling thread.
pub fn set_fifo_priority(priority: i32) -> Setup {
    // SAFETY: sched_get_priority_* take a policy constant and have no memory effects.
    let (lo, hi) = unsafe {
        (
            libc::sched_get_priority_min(libc::SCHED_FIFO),
            libc::sched_get_priority_max(libc::SCHED_FIFO),
        )
    };
    if priority < lo || priority > hi {
        return Setup::Warning(format!(
            "rt-priority is {priority}; expected {lo}..={hi}; running at normal priority"
        ));
    }
    let param = libc::sched_param {
        sched_priority: priority,
    };
    // SAFETY: pid 0 is the calling thread; `param` is a valid sched_param.
    let rc = unsafe { libc::sched_setscheduler(0, libc::SCHED_FIFO, &param) };
    if rc == 0 {
        Setup::Ok(format!("SCHED_FIFO priority {priority}"))
    } else {
        Setup::Warning(format!(
            "SCHED_FIFO priority {priority} not permitted ({}); running at normal priority \
             (needs root or CAP_SYS_NICE / an rtprio limit)",
            errno_text()
        ))
    }
}

/// `mlockall(MCL_CURRENT | MCL_FUTURE)`: no page faults in the loop.
pub fn lock_memory() -> Setup {
    // SAFETY: mlockall takes flags only.
    let rc = unsafe { libc::mlockall(libc::MCL_CURRENT | libc::MCL_FUTURE) };
    if rc == 0 {
        Setup::Ok("memory locked (mlockall)".into())
    } else {
        Setup::Warning(format!(
            "mlockall failed ({}); pages may fault in the loop (raise `ulimit -l` or run as root)",
            errno_text()
        ))
    }
}

/// Pins the calling thread to `cpu`.
pub fn pin_to_cpu(cpu: usize) -> Setup {
    if cpu >= libc::CPU_SETSIZE as usize {
        return Setup::Warning(format!(
            "cpu is {cpu}; expected < {}; not pinned",
            libc::CPU_SETSIZE
        ));
    }
    // SAFETY: cpu_set_t is plain data; CPU_ZERO/CPU_SET write inside it (cpu < CPU_SETSIZE).
    let rc = unsafe {
        let mut set: libc::cpu_set_t = std::mem::zeroed();
        libc::CPU_ZERO(&mut set);
        libc::CPU_SET(cpu, &mut set);
        libc::sched_setaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &set)
    };
    if rc == 0 {
        Setup::Ok(format!("pinned to CPU {cpu}"))
    } else {
        Setup::Warning(format!(
            "pinning to CPU {cpu} failed ({}); not pinned",
            errno_text()
        ))
    }
}

/// What `extender-rt --realtime` asks of the OS. Each `None` takes the default of
/// [`RealtimeRequest::defaults`]; the measured good configuration (issue notes: a
/// 20 s idle run with spin 400 µs, SCHED_FIFO 50, a pinned CPU and mlockall had 0
/// overruns and p99 jitter 1 µs, against 14-29 overruns per 10 s without them).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct RealtimeRequest {
    /// Spin margin before each deadline, µs.
    pub spin_us: u64,
    /// SCHED_FIFO priority.
    pub priority: i32,
    /// CPU to pin the loop to (`None`: no CPU is available to pin to).
    pub cpu: Option<usize>,
    /// Lock all memory.
    pub mlock: bool,
}

/// Default spin margin of `--realtime`, µs: 400 µs of busy-wait before each 1 ms
/// deadline absorbs the scheduler's wake-up latency (tens to hundreds of µs).
pub const DEFAULT_SPIN_US: u64 = 400;
/// Default SCHED_FIFO priority of `--realtime`: 50, the middle of 1-99, above
/// ordinary RT threads (IRQ threads run at 50 too, the kernel's default) and
/// below the kernel's watchdogs at 99.
pub const DEFAULT_RT_PRIORITY: i32 = 50;

impl RealtimeRequest {
    /// The good configuration, with explicit choices where given.
    pub fn defaults(spin_us: Option<u64>, priority: Option<i32>, cpu: Option<usize>) -> Self {
        RealtimeRequest {
            spin_us: spin_us.unwrap_or(DEFAULT_SPIN_US),
            priority: priority.unwrap_or(DEFAULT_RT_PRIORITY),
            cpu: cpu.or_else(default_rt_cpu),
            mlock: true,
        }
    }

    /// Applies the priority, the pin and the memory lock; each item is reported
    /// as granted (`Setup::Ok`) or not (`Setup::Warning`, the loop runs without it).
    pub fn apply(&self) -> Vec<(&'static str, Setup)> {
        let mut out = Vec::with_capacity(4);
        if self.mlock {
            out.push(("mlock", lock_memory()));
        }
        match self.cpu {
            Some(c) => out.push(("cpu", pin_to_cpu(c))),
            None => out.push((
                "cpu",
                Setup::Warning("no CPU in the affinity mask to pin to; not pinned".into()),
            )),
        }
        out.push(("sched_fifo", set_fifo_priority(self.priority)));
        out.push((
            "spin",
            Setup::Ok(format!("spin {} µs before each deadline", self.spin_us)),
        ));
        out
    }
}

/// The CPU `--realtime` pins to by default: the highest-numbered CPU this process
/// may run on (CPU 0 usually takes most interrupts and housekeeping); `None` if
/// the affinity mask cannot be read.
pub fn default_rt_cpu() -> Option<usize> {
    // SAFETY: cpu_set_t is plain data; sched_getaffinity writes at most its size.
    unsafe {
        let mut set: libc::cpu_set_t = std::mem::zeroed();
        if libc::sched_getaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &mut set) != 0 {
            return None;
        }
        (0..libc::CPU_SETSIZE as usize)
            .rev()
            .find(|&c| libc::CPU_ISSET(c, &set))
    }
}

/// A histogram of durations in whole µs, preallocated: bins of 1 µs up to
/// `max_us`, one overflow bin, and the exact maximum. Recording allocates nothing.
#[derive(Debug, Clone)]
pub struct Histogram {
    bins: Vec<u64>,
    overflow: u64,
    count: u64,
    max_ns: u64,
    sum_ns: u128,
}

/// Percentiles of a [`Histogram`], µs.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Percentiles {
    /// Median, µs.
    pub p50: f64,
    /// 99th percentile, µs.
    pub p99: f64,
    /// 99.9th percentile, µs.
    pub p999: f64,
    /// Maximum, µs (exact, not binned).
    pub max: f64,
    /// Mean, µs.
    pub mean: f64,
    /// Number of samples.
    pub count: u64,
}

impl Histogram {
    /// A histogram with 1 µs bins on `[0, max_us)`.
    pub fn new(max_us: usize) -> Self {
        Histogram {
            bins: vec![0; max_us.max(1)],
            overflow: 0,
            count: 0,
            max_ns: 0,
            sum_ns: 0,
        }
    }

    /// Records one duration, ns.
    #[inline]
    pub fn record_ns(&mut self, ns: u64) {
        let us = (ns / 1000) as usize;
        match self.bins.get_mut(us) {
            Some(b) => *b += 1,
            None => self.overflow += 1,
        }
        self.count += 1;
        self.max_ns = self.max_ns.max(ns);
        self.sum_ns += ns as u128;
    }

    /// Number of samples recorded.
    pub fn count(&self) -> u64 {
        self.count
    }

    /// The `q`-quantile (0..=1), µs, as the upper edge of the bin holding it
    /// (so a reported p99 of 3 means "99 % of samples were below 3 µs"); the
    /// overflow bin reports the exact maximum.
    pub fn quantile_us(&self, q: f64) -> f64 {
        if self.count == 0 {
            return 0.0;
        }
        let rank = ((q * self.count as f64).ceil() as u64).clamp(1, self.count);
        let mut seen = 0;
        for (i, b) in self.bins.iter().enumerate() {
            seen += b;
            if seen >= rank {
                return ((i + 1) as f64)
                    .min(self.max_ns as f64 / 1000.0)
                    .max(i as f64);
            }
        }
        self.max_ns as f64 / 1000.0
    }

    /// p50, p99, p99.9, max and mean, µs.
    pub fn percentiles(&self) -> Percentiles {
        Percentiles {
            p50: self.quantile_us(0.5),
            p99: self.quantile_us(0.99),
            p999: self.quantile_us(0.999),
            max: self.max_ns as f64 / 1000.0,
            mean: if self.count == 0 {
                0.0
            } else {
                self.sum_ns as f64 / self.count as f64 / 1000.0
            },
            count: self.count,
        }
    }
}

/// Statistics of the naive baseline loop (`thread::sleep(period)` per cycle).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct BaselineStats {
    /// Cycles run.
    pub cycles: u64,
    /// Deviation of each cycle's length from the period, µs.
    pub period_error_us: Percentiles,
    /// Lateness of the last wake-up against the absolute grid start + k·period, ms.
    pub drift_ms: f64,
    /// Grid deadlines missed (the drift in whole periods).
    pub missed: u64,
}

/// The naive loop docs/realtime.md warns about, measured for comparison: sleeps
/// `period` relative to each wake-up for `cycles` cycles, doing no work.
pub fn baseline_sleep_loop(period_ns: u64, cycles: u64, stop: &dyn Fn() -> bool) -> BaselineStats {
    let mut hist = Histogram::new(20_000);
    let start = now_ns();
    let mut prev = start;
    let mut done = 0;
    for _ in 0..cycles {
        if stop() {
            break;
        }
        std::thread::sleep(std::time::Duration::from_nanos(period_ns));
        let now = now_ns();
        hist.record_ns((now - prev).abs_diff(period_ns));
        prev = now;
        done += 1;
    }
    let ideal = start + done * period_ns;
    let drift = prev.saturating_sub(ideal);
    BaselineStats {
        cycles: done,
        period_error_us: hist.percentiles(),
        drift_ms: drift as f64 / 1e6,
        missed: drift / period_ns.max(1),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn histogram_percentiles_of_a_uniform_ramp() {
        // 1000 samples at 0.5, 1.5, ..., 999.5 µs: the q-quantile is in bin
        // floor(1000 q - 1) +/- 1, reported as that bin's upper edge.
        let mut h = Histogram::new(2000);
        for i in 0..1000u64 {
            h.record_ns(i * 1000 + 500);
        }
        let p = h.percentiles();
        assert_eq!(p.p50, 500.0);
        assert_eq!(p.p99, 990.0);
        assert_eq!(p.p999, 999.0);
        assert_eq!(p.max, 999.5);
        assert!((p.mean - 500.0).abs() < 1e-9);
    }

    #[test]
    fn histogram_overflow_reports_the_exact_max() {
        let mut h = Histogram::new(10);
        for _ in 0..98 {
            h.record_ns(1_000);
        }
        h.record_ns(50_000);
        h.record_ns(70_000);
        let p = h.percentiles();
        assert_eq!(p.p50, 2.0);
        assert_eq!(p.max, 70.0);
        assert_eq!(h.quantile_us(1.0), 70.0);
        assert_eq!(Histogram::new(4).percentiles().p99, 0.0);
    }

    #[test]
    fn timer_skips_missed_deadlines_and_counts_them() {
        let period = 1_000_000;
        let mut t = PeriodicTimer::new(period, 0);
        // (A loaded machine may already miss this first deadline: count from here.)
        t.wait(&|| false);
        let o0 = t.overruns();
        // Stall for 3.5 periods: the next wait finds its deadline 2.5+ periods late.
        std::thread::sleep(std::time::Duration::from_micros(3_500));
        let before = t.next_deadline_ns();
        let w = t.wait(&|| false);
        assert!(w.missed >= 2, "missed {}", w.missed);
        assert_eq!(t.overruns(), o0 + w.missed);
        // The next deadline is on the original grid and in the future.
        let next = t.next_deadline_ns();
        assert_eq!((next - before) % period, 0);
        assert!(next > w.now_ns);
    }

    #[test]
    fn timer_keeps_the_grid_without_drift() {
        let period = 1_000_000;
        let mut t = PeriodicTimer::new(period, 50_000);
        let first = t.next_deadline_ns();
        for _ in 0..20 {
            t.wait(&|| false);
        }
        // 20 waits advance the deadline by 20 periods plus any skipped ones.
        let advanced = (t.next_deadline_ns() - first) / period;
        assert_eq!(advanced, 20 + t.overruns());
    }
}
