//! The per-sample pipeline and the loop that runs it:
//! read → estimate → control → safety → write.
//!
//! One implementation, behind the [`PlantIo`] trait, drives both the in-process
//! simulator ([`crate::sim::SimIo`]) and hardware over UDP ([`crate::udp::UdpIo`]),
//! so what is tested in simulation is the code that runs on the machine.
//!
//! The controller's measurement is the one-measurement `y` of
//! docs/interconnection.md:
//!
//! ```text
//! y = Fs f_h − α Ef f_e
//! ```
//!
//! The environment force is not measured (the point of the paper is a
//! force-sensorless environment channel). The estimator (Eq. 5, filtered by Ef,
//! Eq. 13) returns the total external force F̂_ex ≈ Ef (f_e − f_h) (Eq. 2 with
//! F_ex = f_e − f_h: the environment resists, the human pushes). Adding back the
//! measured human force through the same Ef recovers the environment force:
//! f̂_e = F̂_ex + Ef f_h ≈ Ef f_e. With a two-input controller the measurement is
//! the two-measurement option `[Fs f_h; Ef f_e]`, here `[Fs f_h; f̂_e]`.
//!
//! Per sample nothing is allocated: filters, estimator and controller own fixed
//! state, and the log is a [`RecordSink`]: a `Vec` reserved for the whole run
//! before it starts (in-memory runs, capped by [`MAX_LOG_BYTES`]), or a
//! [`CsvLog`] streaming rows to a file through a buffer allocated before the run.

use crate::estimator::{DeadZone, Ef4, EstimatorConfig, ForceEstimator, MAX_LOOKAHEAD};
use crate::filters::{butterworth2, ef4, Sos};
use crate::plant::{LinkParams, PlantError};
use crate::safety::{Fault, FaultCounts, Safety, SafetyConfig};
use crate::timing::{now_ns, Histogram, PeriodicTimer};
use crate::Controller;
use std::io::Write as _;
use std::sync::atomic::{AtomicBool, Ordering};
use thiserror::Error;

pub use crate::io::{IoError, PlantIo, SensorFrame, Truth};

/// What the estimator stage returns, both for the same instant and through the
/// same filter Ef, so that their sum is the environment-force estimate.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct ForceEstimate {
    /// F̂_ex ≈ Ef (f_e − f_h), N (Eq. 5).
    pub f_ex_hat: f64,
    /// Ef f_h: the measured human force through Ef, aligned with `f_ex_hat`, N.
    pub f_h_ef: f64,
}

/// The estimator stage: per sample, the voltage applied over the last period
/// (V), the measured angle (rad) and human force (N) in.
pub trait ExternalForceEstimator {
    /// One sample.
    fn estimate(&mut self, u_prev: f64, q: f64, f_h: f64) -> ForceEstimate;
    /// Back to the initial state.
    fn reset_estimator(&mut self);
}

/// An estimator that knows no link: F̂_ex = 0, and Ef f_h by a Tustin Ef
/// (for pipeline tests).
#[derive(Debug, Clone, Copy)]
pub struct NoEstimator {
    ef: Sos<2>,
}

impl NoEstimator {
    /// With Ef at `cutoff` rad/s, period `dt` s.
    pub fn new(cutoff: f64, dt: f64) -> Self {
        NoEstimator {
            ef: ef4(cutoff, dt),
        }
    }
}

impl ExternalForceEstimator for NoEstimator {
    fn estimate(&mut self, _u: f64, _q: f64, f_h: f64) -> ForceEstimate {
        ForceEstimate {
            f_ex_hat: 0.0,
            f_h_ef: self.ef.step(f_h),
        }
    }
    fn reset_estimator(&mut self) {
        self.ef.reset();
    }
}

/// The link's [`ForceEstimator`] (Eqs. 4-8) plus the measured human force
/// through the same exact Ef discretisation ([`Ef4`], first-order hold, as
/// the estimator treats the smooth angle), delayed by the same look-ahead.
///
/// Timing: `ForceEstimator::update(u_k, q_k)` wants the voltage that will be
/// held from t_k, which is only known after the controller has run on this
/// sample. So sample k feeds (u_{k−1}, q_{k−1}, f_h,{k−1}): exact alignment, at
/// the price of one more sample of delay (F̂ is for t_{k−1−L}).
#[derive(Debug, Clone)]
pub struct LinkEstimator {
    est: ForceEstimator,
    ef: Ef4,
    x: nalgebra::SVector<f64, 4>,
    ring: [f64; MAX_LOOKAHEAD + 2],
    lag: usize,
    k: usize,
    prev: Option<(f64, f64)>,
    f_prev: f64,
}

impl LinkEstimator {
    /// The estimator for link parameters `link` (X̂ = [J, D, Mg, C], E, F_s^max).
    pub fn new(
        cfg: &EstimatorConfig,
        link: &LinkParams,
        dead_zone: DeadZone,
    ) -> Result<Self, PlantError> {
        link.validate()?;
        Ok(LinkEstimator {
            est: ForceEstimator::new(
                cfg,
                [link.j, link.d, link.mg, link.c],
                link.e,
                link.fs_max,
                dead_zone,
            )?,
            ef: Ef4::new(cfg.cutoff, cfg.dt)?,
            x: nalgebra::SVector::zeros(),
            ring: [0.0; MAX_LOOKAHEAD + 2],
            lag: cfg.lookahead,
            k: 0,
            prev: None,
            f_prev: 0.0,
        })
    }
}

impl LinkEstimator {
    /// The filtered acceleration q̈* = s² E_f q behind the last estimate, rad/s² (for
    /// the arm's coupling terms, `arm_loop::pipeline`).
    pub fn filtered_acceleration(&self) -> f64 {
        self.est.last().a[0]
    }
}

impl ExternalForceEstimator for LinkEstimator {
    #[inline]
    fn estimate(&mut self, u_prev: f64, q: f64, f_h: f64) -> ForceEstimate {
        let n = self.ring.len();
        let (q_prev, f_h_prev) = match self.prev.replace((q, f_h)) {
            Some(p) => p,
            None => {
                // First sample: start every filter at rest at the first measurement.
                self.ring = [f_h; MAX_LOOKAHEAD + 2];
                self.x = nalgebra::SVector::repeat(f_h);
                self.f_prev = f_h;
                (q, f_h)
            }
        };
        let f_ex_hat = self.est.update(u_prev, q_prev);
        // Ef f_h at t_{k−1−L}: push f_h,{k−1}, filter the sample L back.
        self.k = (self.k + 1) % n;
        self.ring[self.k] = f_h_prev;
        let fm = self.ring[(self.k + n - self.lag) % n];
        self.x = self.ef.foh(&self.x, self.f_prev, fm);
        self.f_prev = fm;
        ForceEstimate {
            f_ex_hat,
            f_h_ef: self.ef.c[0].dot(&self.x),
        }
    }

    fn reset_estimator(&mut self) {
        self.est.reset();
        self.prev = None;
        self.k = 0;
    }
}

/// α outside its range; `expected` says what is accepted.
#[derive(Debug, Error, PartialEq)]
#[error("alpha is {value}; expected {expected}")]
pub struct AlphaError {
    /// Value given.
    pub value: f64,
    /// What is accepted.
    pub expected: &'static str,
}

/// What [`check_alpha`] accepts, in words (error messages of every front end).
pub const ALPHA_EXPECTED: &str =
    "a force feedback ratio in (0, 1] (the human feels alpha times the environment force)";

/// The one rule for the force feedback ratio α, used by the pipeline, `extender-rt
/// --alpha` and (through the PyO3 layer) Python's `simulate` and design config.
///
/// 0 < α ≤ 1: the paper feeds the estimated environment force back to the operator
/// "at some scaled down ratio" (Sec. 1), i.e. the human's force is amplified 1/α
/// times (α = 0.1: ten times, Sec. 4.4.1); "the larger α is, the more the human
/// feels the interaction" (Sec. 2.1). α = 0 feeds nothing back (no amplification
/// ratio at all), α < 0 would push the human into the environment, α > 1 would
/// attenuate rather than amplify. NaN and ±∞ fail the comparison.
pub fn check_alpha(alpha: f64) -> Result<(), AlphaError> {
    if alpha > 0.0 && alpha <= 1.0 {
        Ok(())
    } else {
        Err(AlphaError {
            value: alpha,
            expected: ALPHA_EXPECTED,
        })
    }
}

/// Settings of the pipeline.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PipelineConfig {
    /// Force feedback ratio α (paper Sec. 2.1; 0.1 in the design), in (0, 1]
    /// ([`check_alpha`]).
    pub alpha: f64,
    /// Sample period, s.
    pub dt: f64,
    /// Cutoff of the force-sensor Butterworth Fs, rad/s (Sec. 4.2.5: 50).
    pub fs_cutoff: f64,
    /// Safety limits.
    pub safety: SafetyConfig,
    /// Condition the controller's state on the applied voltage
    /// ([`Controller::condition`]); off only to show what windup does.
    pub anti_windup: bool,
}

impl Default for PipelineConfig {
    fn default() -> Self {
        PipelineConfig {
            alpha: 0.1,
            dt: 1e-3,
            fs_cutoff: 50.0,
            safety: SafetyConfig::default(),
            anti_windup: true,
        }
    }
}

/// Everything one sample produced.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Sample {
    /// Sample index.
    pub k: u64,
    /// Whether a new frame arrived this sample.
    pub fresh: bool,
    /// Angle used (last good measurement), rad.
    pub q: f64,
    /// Raw human force used, N.
    pub f_h: f64,
    /// Fs-filtered human force, N.
    pub f_h_filt: f64,
    /// Estimator output F̂_ex, N.
    pub f_ex_hat: f64,
    /// Environment-force estimate f̂_e = F̂_ex + Ef f_h, N.
    pub f_e_hat: f64,
    /// Controller input y (first channel), N.
    pub y: f64,
    /// Controller command before the safety layer, V.
    pub u_cmd: f64,
    /// Voltage written, V.
    pub u: f64,
    /// Code of the latched fault (0 = none; see [`Fault`]).
    pub fault: u8,
}

/// The per-sample pipeline: estimator, filters, controller and safety.
#[derive(Debug, Clone)]
pub struct Pipeline<E> {
    cfg: PipelineConfig,
    controller: Controller,
    estimator: E,
    fs: Sos<1>,
    safety: Safety,
    y: [f64; 2],
    last_seq: Option<u64>,
    q: f64,
    f_h: f64,
    u_applied: f64,
    k: u64,
}

/// Why a pipeline could not be built.
#[derive(Debug, Error, PartialEq)]
pub enum PipelineError {
    /// The controller's shape does not fit the pipeline.
    #[error("controller has {inputs} inputs and {outputs} outputs; expected 1 or 2 inputs (y, or [Fs f_h; Ef f_e]) and 1 output (V)")]
    Shape {
        /// Inputs p.
        inputs: usize,
        /// Outputs m.
        outputs: usize,
    },
    /// The controller's period differs from the loop's.
    #[error("controller dt is {got} s; expected {expected} s (the loop period)")]
    Period {
        /// Controller period, s.
        got: f64,
        /// Loop period, s.
        expected: f64,
    },
    /// A setting is out of range.
    #[error("{field} is {value}; expected {expected}")]
    Invalid {
        /// Setting name.
        field: &'static str,
        /// Value given.
        value: f64,
        /// What is accepted.
        expected: &'static str,
    },
}

impl<E: ExternalForceEstimator> Pipeline<E> {
    /// Builds the pipeline; checks the controller's shape and period.
    pub fn new(
        cfg: PipelineConfig,
        controller: Controller,
        estimator: E,
    ) -> Result<Self, PipelineError> {
        if !(controller.inputs() == 1 || controller.inputs() == 2) || controller.outputs() != 1 {
            return Err(PipelineError::Shape {
                inputs: controller.inputs(),
                outputs: controller.outputs(),
            });
        }
        if !(cfg.dt.is_finite() && cfg.dt > 0.0) {
            return Err(PipelineError::Invalid {
                field: "dt",
                value: cfg.dt,
                expected: "a finite period > 0 s",
            });
        }
        if (controller.dt() - cfg.dt).abs() > 1e-9 * cfg.dt {
            return Err(PipelineError::Period {
                got: controller.dt(),
                expected: cfg.dt,
            });
        }
        check_alpha(cfg.alpha).map_err(|e| PipelineError::Invalid {
            field: "alpha",
            value: cfg.alpha,
            expected: e.expected,
        })?;
        if !(cfg.fs_cutoff > 0.0 && cfg.fs_cutoff < std::f64::consts::PI / cfg.dt) {
            return Err(PipelineError::Invalid {
                field: "fs_cutoff",
                value: cfg.fs_cutoff,
                expected: "a cutoff in (0, π/dt) rad/s",
            });
        }
        cfg.safety.validate().map_err(|e| PipelineError::Invalid {
            field: e.field,
            value: e.value,
            expected: e.expected,
        })?;
        Ok(Pipeline {
            fs: butterworth2(cfg.fs_cutoff, cfg.dt),
            safety: Safety::new(cfg.safety, cfg.dt),
            cfg,
            controller,
            estimator,
            y: [0.0; 2],
            last_seq: None,
            q: 0.0,
            f_h: 0.0,
            u_applied: 0.0,
            k: 0,
        })
    }

    /// Settings.
    pub fn config(&self) -> &PipelineConfig {
        &self.cfg
    }
    /// The safety layer (latched fault, counters).
    pub fn safety(&self) -> &Safety {
        &self.safety
    }
    /// Latches a fault from outside the pipeline (I/O errors, stop requests).
    pub fn trip(&mut self, f: Fault) {
        self.safety.trip(f, self.k);
    }
    /// The controller.
    pub fn controller(&self) -> &Controller {
        &self.controller
    }
    /// Samples run.
    pub fn samples(&self) -> u64 {
        self.k
    }

    /// Back to the initial state (controller, estimator, filters, safety).
    pub fn reset(&mut self) {
        self.controller.reset();
        self.estimator.reset_estimator();
        self.fs.reset();
        self.safety.reset();
        self.last_seq = None;
        self.q = 0.0;
        self.f_h = 0.0;
        self.u_applied = 0.0;
        self.k = 0;
    }

    /// One sample. `frame` is what the I/O returned (None: nothing new),
    /// `missed` the timer's skipped cycles before this one.
    #[inline]
    pub fn step(&mut self, frame: Option<SensorFrame>, missed: u64) -> Sample {
        let k = self.k;
        self.k += 1;
        // A frame counts as fresh only if its sequence number moved forward
        // (duplicates and reordered UDP datagrams are stale).
        let frame = frame.filter(|f| self.last_seq.is_none_or(|s| f.seq > s));
        let fresh = frame.is_some();
        self.safety.frame(fresh, missed, k);
        if let Some(f) = frame {
            self.last_seq = Some(f.seq);
            // A bad value never reaches the filters: it trips and the last good
            // measurement is kept, so the states stay finite.
            if self.safety.sensors(f.q, f.f_h, k) {
                self.q = f.q;
                self.f_h = f.f_h;
            }
        }
        // Stale samples feed the held measurement (zero-order hold) so that every
        // discrete filter and the controller stay on the sample grid.
        let est = self.estimator.estimate(self.u_applied, self.q, self.f_h);
        let f_ex_hat = est.f_ex_hat;
        let f_h_filt = self.fs.step(self.f_h);
        // The environment force recovered from the total external-force estimate
        // and the measured human force: F̂_ex ≈ Ef (f_e − f_h), so
        // f̂_e = F̂_ex + Ef f_h ≈ Ef f_e (docs/interconnection.md's Ef f_e).
        let f_e_hat = f_ex_hat + est.f_h_ef;
        self.safety.forces(f_h_filt, f_e_hat, k);
        let two = self.controller.inputs() == 2;
        if two {
            // Two-measurement option: y = [Fs f_h; Ef f_e].
            self.y = [f_h_filt, f_e_hat];
        } else {
            // One measurement: y = Fs f_h − α Ef f_e (the controller's input).
            self.y[0] = f_h_filt - self.cfg.alpha * f_e_hat;
        }
        let (u_cmd, u_raw) = if self.safety.latched().is_some() {
            (0.0, 0.0)
        } else {
            let y = if two { &self.y[..] } else { &self.y[..1] };
            let faults = self.controller.faults();
            let u = match self.controller.step(y) {
                Ok(u) => u[0],
                Err(_) => f64::NAN, // cannot happen (shape checked in new); fails safe
            };
            if self.controller.faults() != faults {
                // The step faulted (non-finite output or state: the controller held its
                // last output); that must trip here, not run on a held command.
                (f64::NAN, f64::NAN)
            } else {
                (u, self.controller.raw_output()[0])
            }
        };
        let u = self.safety.output_raw(u_cmd, u_raw, k);
        if self.cfg.anti_windup && self.safety.latched().is_none() {
            // Anti-windup: the controller's next state is conditioned on what the
            // motor received (after u_max and the slew limit), see `Controller::condition`.
            let _ = self.controller.condition(&[u]);
        }
        self.u_applied = u;
        Sample {
            k,
            fresh,
            q: self.q,
            f_h: self.f_h,
            f_h_filt,
            f_ex_hat,
            f_e_hat,
            y: self.y[0],
            u_cmd,
            u,
            fault: self.safety.latched().map_or(0, |(f, _)| f as u8),
        }
    }
}

/// One row of the run log.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct LogRecord {
    /// Time, s (k·dt).
    pub t: f64,
    /// What the pipeline computed.
    pub sample: Sample,
    /// Simulation ground truth at t_k (None when the plant does not know it).
    pub truth: Option<Truth>,
}

/// How the loop is timed.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LoopConfig {
    /// Number of samples to run.
    pub samples: u64,
    /// Wait for each period's deadline (else run as fast as possible).
    pub realtime: bool,
    /// Spin margin before each deadline, ns (realtime only).
    pub spin_ns: u64,
    /// Period, ns.
    pub period_ns: u64,
}

/// What a run measured.
#[derive(Debug, Clone)]
pub struct RunStats {
    /// Samples executed.
    pub samples: u64,
    /// Deadlines missed (realtime only).
    pub overruns: u64,
    /// Wake-up lateness against each deadline, µs (realtime only).
    pub jitter: Histogram,
    /// Time from wake-up to the write returning, µs.
    pub compute: Histogram,
    /// Safety counters.
    pub faults: FaultCounts,
    /// The latched fault and its sample, if any.
    pub latched: Option<(Fault, u64)>,
    /// The run ended early on a stop request.
    pub stopped: bool,
    /// Wall-clock duration, s.
    pub wall_s: f64,
    /// The overruns one by one (realtime only): the first [`OVERRUN_LOG`] of them, for
    /// matching against a stall probe ([`crate::stall_probe`]); later ones are counted
    /// in `overruns` only.
    pub overrun_events: Vec<OverrunEvent>,
}

/// One overrun: the deadline missed and when the loop woke, CLOCK_MONOTONIC ns.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct OverrunEvent {
    /// The deadline the loop should have woken at, ns.
    pub deadline_ns: u64,
    /// When it woke, ns (more than one period after `deadline_ns`).
    pub wake_ns: u64,
    /// Deadlines skipped at this wake-up.
    pub missed: u64,
}

/// How many overruns a run keeps one by one (preallocated: 4096 × 24 bytes).
pub const OVERRUN_LOG: usize = 4096;

static STOP: AtomicBool = AtomicBool::new(false);

extern "C" fn on_signal(_sig: libc::c_int) {
    // Only an atomic store: async-signal-safe.
    STOP.store(true, Ordering::SeqCst);
}

/// Installs SIGINT/SIGTERM handlers that set a flag the loop polls each sample
/// (the loop then writes 0 V, stops and the caller flushes the log). Returns the flag.
pub fn install_stop_handler() -> &'static AtomicBool {
    // SAFETY: sigaction with a handler that only stores to an AtomicBool; the
    // struct is zero-initialised (empty mask, no flags except SA_RESTART unset so
    // clock_nanosleep returns EINTR and the loop notices promptly).
    unsafe {
        let mut sa: libc::sigaction = std::mem::zeroed();
        sa.sa_sigaction = on_signal as extern "C" fn(libc::c_int) as usize;
        libc::sigemptyset(&mut sa.sa_mask);
        libc::sigaction(libc::SIGINT, &sa, std::ptr::null_mut());
        libc::sigaction(libc::SIGTERM, &sa, std::ptr::null_mut());
    }
    &STOP
}

/// Runs the pipeline against `io` for `cfg.samples` samples (or until `stop`),
/// handing one record per sample to `log` if given (a `Vec` must be reserved
/// first: it never grows in the loop). On exit 0 V is written once more.
pub fn run_loop<E: ExternalForceEstimator, P: PlantIo>(
    io: &mut P,
    pipeline: &mut Pipeline<E>,
    cfg: &LoopConfig,
    log: Option<&mut dyn RecordSink<LogRecord>>,
    stop: &AtomicBool,
) -> RunStats {
    let mut body = PipelineLoop {
        io,
        pipeline,
        log,
        dt: cfg.period_ns as f64 * 1e-9,
    };
    drive(&mut body, cfg, stop)
}

/// One sample of a loop and what is done around it, for [`drive`].
pub(crate) trait LoopBody {
    /// What a sample leaves for the log.
    type Out;
    /// A stop was requested: trip [`Fault::Stop`].
    fn trip_stop(&mut self);
    /// One sample (`missed`: deadlines missed before it, real time only).
    fn sample(&mut self, missed: u64) -> Self::Out;
    /// Logs the sample (outside the compute time).
    fn record(&mut self, out: Self::Out);
    /// After the last sample (before the wall time is taken).
    fn finish(&mut self) {}
    /// The safety counters and the latched fault, for the statistics.
    fn safety(&self) -> (FaultCounts, Option<(Fault, u64)>);
    /// Whether the run is over before its samples (the arm stops on a trip).
    fn done(&self) -> bool {
        false
    }
    /// Real time only, in the spin before a deadline: touch what the next sample will
    /// read (code and data) without changing any state the sample's result depends on.
    fn warm(&mut self) {}
}

/// The loop both runs share: the stop check, the deadline wait in real time,
/// the jitter and compute histograms, and the statistics.
pub(crate) fn drive<B: LoopBody>(body: &mut B, cfg: &LoopConfig, stop: &AtomicBool) -> RunStats {
    let mut jitter = Histogram::new(20_000);
    let mut compute = Histogram::new(20_000);
    let stop_fn = || stop.load(Ordering::Relaxed);
    let mut events = Vec::with_capacity(if cfg.realtime { OVERRUN_LOG } else { 0 });
    if cfg.realtime {
        crate::timing::prefault_stack();
    }
    let mut timer = PeriodicTimer::new(cfg.period_ns, cfg.spin_ns);
    let wall0 = now_ns();
    let mut stopped = false;
    let mut done = 0;
    while done < cfg.samples {
        if stop_fn() {
            stopped = true;
            body.trip_stop();
            break;
        }
        let (t0, missed) = if cfg.realtime {
            let w = timer.wait_warm(&stop_fn, &mut || body.warm());
            jitter.record_ns(w.late_ns);
            if w.missed > 0 && events.len() < events.capacity() {
                events.push(OverrunEvent {
                    deadline_ns: w.now_ns - w.late_ns,
                    wake_ns: w.now_ns,
                    missed: w.missed,
                });
            }
            (w.now_ns, w.missed)
        } else {
            (now_ns(), 0)
        };
        let out = body.sample(missed);
        compute.record_ns(now_ns() - t0);
        body.record(out);
        done += 1;
        if body.done() {
            break;
        }
    }
    body.finish();
    let (faults, latched) = body.safety();
    RunStats {
        samples: done,
        overruns: timer.overruns(),
        jitter,
        compute,
        faults,
        latched,
        stopped,
        wall_s: (now_ns() - wall0) as f64 * 1e-9,
        overrun_events: events,
    }
}

/// The extender's loop: read → pipeline → write, against any [`PlantIo`].
struct PipelineLoop<'a, 'l, E, P> {
    io: &'a mut P,
    pipeline: &'a mut Pipeline<E>,
    log: Option<&'a mut (dyn RecordSink<LogRecord> + 'l)>,
    dt: f64,
}

impl<E: ExternalForceEstimator, P: PlantIo> LoopBody for PipelineLoop<'_, '_, E, P> {
    type Out = (Sample, Option<Truth>);

    fn trip_stop(&mut self) {
        self.pipeline.trip(Fault::Stop);
    }

    fn sample(&mut self, missed: u64) -> Self::Out {
        let frame = match self.io.read() {
            Ok(f) => f,
            Err(_) => {
                self.pipeline.trip(Fault::Io);
                None
            }
        };
        let seq = frame.map_or(self.pipeline.samples(), |f| f.seq);
        // Ground truth at t_k, before the write advances a simulated plant.
        let truth = if self.log.is_some() {
            self.io.truth()
        } else {
            None
        };
        let s = self.pipeline.step(frame, missed);
        if self.io.write(s.u, seq).is_err() {
            self.pipeline.trip(Fault::Io);
        }
        (s, truth)
    }

    fn record(&mut self, (s, truth): Self::Out) {
        if let Some(l) = self.log.as_deref_mut() {
            l.record(&LogRecord {
                t: s.k as f64 * self.dt,
                sample: s,
                truth,
            });
        }
    }

    fn finish(&mut self) {
        let _ = self.io.write(0.0, self.pipeline.samples());
    }

    fn safety(&self) -> (FaultCounts, Option<(Fault, u64)>) {
        (
            *self.pipeline.safety().counts(),
            self.pipeline.safety().latched(),
        )
    }
}

/// The CSV log's header (the extender's columns are fixed: no channel names).
pub const CSV_HEADER: &str =
    "t,fresh,q,f_h,f_h_filt,f_ex_hat,f_e_hat,y,u_cmd,u,fault,q_true,qd_true,f_h_true,f_e_true,u_n,u_motor";

/// One CSV line of a record (no allocation: numbers are formatted on the stack).
fn write_row<W: std::io::Write>(w: &mut W, r: &LogRecord) -> std::io::Result<()> {
    let s = &r.sample;
    write!(
        w,
        "{},{},{},{},{},{},{},{},{},{},{}",
        r.t,
        s.fresh as u8,
        s.q,
        s.f_h,
        s.f_h_filt,
        s.f_ex_hat,
        s.f_e_hat,
        s.y,
        s.u_cmd,
        s.u,
        s.fault
    )?;
    match r.truth {
        Some(t) => writeln!(
            w,
            ",{},{},{},{},{},{}",
            t.q, t.qd, t.f_h, t.f_e, t.u_n, t.u_motor
        ),
        None => writeln!(w, ",,,,,,"),
    }
}

/// Writes the log as CSV (header + one line per sample).
pub fn write_csv<W: std::io::Write>(w: &mut W, log: &[LogRecord]) -> std::io::Result<()> {
    writeln!(w, "{CSV_HEADER}")?;
    for r in log {
        write_row(w, r)?;
    }
    w.flush()
}

/// Where a loop hands each sample's record (outside the timed compute section).
/// Implementations must not allocate per record.
pub trait RecordSink<R> {
    /// One sample's record.
    fn record(&mut self, r: &R);
}

/// A reserved `Vec` keeps records up to its capacity and never grows (the loop
/// must not allocate): reserve it for the run (checked by [`check_log_size`]).
impl<R: Copy> RecordSink<R> for Vec<R> {
    fn record(&mut self, r: &R) {
        if self.len() < self.capacity() {
            self.push(*r);
        }
    }
}

/// Capacity of a streamed log's buffer, bytes (1 MiB: ~10 000 rows of the
/// extender's log, i.e. one `write(2)` every ~10 s at 1 kHz).
pub const LOG_BUFFER_BYTES: usize = 1 << 20;

/// A CSV log streamed to `W` as the run goes, so a long run (a day at 1 kHz)
/// needs no memory for its log.
///
/// Hot path: the buffer ([`LOG_BUFFER_BYTES`]) is allocated in [`CsvLog::new`],
/// before the run; a row is formatted straight into it with `write!` (numbers on
/// the stack, nothing on the heap), after the sample's compute time is taken and
/// before the next deadline is waited for. When the buffer is full it is handed
/// to the OS with one `write(2)` (into the page cache; no allocation). The first
/// I/O error is kept, no further rows are written, and [`CsvLog::finish`]
/// reports it with the number of rows that made it.
#[derive(Debug)]
pub struct CsvLog<W: std::io::Write>(CsvRows<W>);

impl<W: std::io::Write> CsvLog<W> {
    /// Writes the header into the buffer and returns the log.
    pub fn new(w: W) -> std::io::Result<Self> {
        Ok(CsvLog(CsvRows::new(w, CSV_HEADER)))
    }

    /// Flushes what is buffered; the rows written, or the first error.
    pub fn finish(self) -> std::io::Result<u64> {
        self.0.finish()
    }
}

impl<W: std::io::Write> RecordSink<LogRecord> for CsvLog<W> {
    fn record(&mut self, r: &LogRecord) {
        self.0.row(|w| write_row(w, r));
    }
}

/// A CSV file written row by row as a run goes, shared by the extender's log
/// ([`CsvLog`]) and the LTI loop's (`lti_loop::LtiCsvLog`): a buffer of
/// [`LOG_BUFFER_BYTES`] allocated before the run and written out in one `write(2)`
/// when full (so a row costs no allocation), the first I/O error kept (no row after
/// it) and reported by [`CsvRows::finish`] with the number of rows that made it.
#[derive(Debug)]
pub struct CsvRows<W: std::io::Write> {
    // crate-visible for the tests of both logs, which read back what was written
    pub(crate) w: std::io::BufWriter<W>,
    error: Option<std::io::Error>,
    pub(crate) rows: u64,
}

impl<W: std::io::Write> CsvRows<W> {
    /// The file with its header line (`header`, without the newline) buffered.
    pub fn new(w: W, header: &str) -> Self {
        let mut w = std::io::BufWriter::with_capacity(LOG_BUFFER_BYTES, w);
        let error = writeln!(w, "{header}").err();
        CsvRows { w, error, rows: 0 }
    }

    /// Writes one row with `write`, unless an earlier write failed.
    pub fn row(&mut self, write: impl FnOnce(&mut std::io::BufWriter<W>) -> std::io::Result<()>) {
        if self.error.is_none() {
            match write(&mut self.w) {
                Ok(()) => self.rows += 1,
                Err(e) => self.error = Some(e),
            }
        }
    }

    /// Flushes what is buffered; the rows written, or the first error.
    pub fn finish(mut self) -> std::io::Result<u64> {
        if let Some(e) = self.error.take() {
            return Err(std::io::Error::new(
                e.kind(),
                format!("{e} (after {} rows)", self.rows),
            ));
        }
        self.w.flush()?;
        Ok(self.rows)
    }
}

/// Largest per-sample record an in-memory run may allocate, bytes (2 GiB):
/// samples × channels × 8. The same cap as Python's `extender.simulate.MAX_LOG_BYTES`
/// (python/extender/simulate.py), here so that direct `extender._core` callers
/// (`simulate_closed_loop`, `simulate_lti`) are refused before any allocation
/// rather than aborted by it.
pub const MAX_LOG_BYTES: u64 = 2 * 1024 * 1024 * 1024;

/// A run whose in-memory record would exceed [`MAX_LOG_BYTES`].
#[derive(Debug, Error, PartialEq)]
#[error("samples is {samples}: {samples} samples x {columns} channels x 8 bytes = {bytes} bytes of record; expected at most {max} bytes (MAX_LOG_BYTES, 2 GiB): run a shorter simulation")]
pub struct LogSizeError {
    /// Samples asked for.
    pub samples: u64,
    /// Channels per sample (8-byte columns).
    pub columns: u64,
    /// samples × columns × 8.
    pub bytes: u128,
    /// [`MAX_LOG_BYTES`].
    pub max: u64,
}

/// Refuses a record of `samples` × `columns` 8-byte values beyond [`MAX_LOG_BYTES`]
/// (checked u128 arithmetic, saturating: no overflow whatever the inputs).
pub fn check_log_size(samples: u64, columns: usize) -> Result<(), LogSizeError> {
    let bytes = (samples as u128)
        .checked_mul(columns as u128)
        .and_then(|v| v.checked_mul(8))
        .unwrap_or(u128::MAX);
    if bytes > MAX_LOG_BYTES as u128 {
        return Err(LogSizeError {
            samples,
            columns: columns as u64,
            bytes,
            max: MAX_LOG_BYTES,
        });
    }
    Ok(())
}

/// 8-byte columns of the extender loop's in-memory record as the binding returns
/// it (the same count as `_EXTENDER_COLUMNS` in python/extender/simulate.py).
pub const EXTENDER_LOG_COLUMNS: usize = 17;

/// A controller whose channels are not the extender loop's (see
/// [`check_extender_channels`]).
#[derive(Debug, Error, PartialEq)]
#[error("controller `{name}` maps {inputs} to {outputs}, but the extender loop measures force measurement [N] (1 channel, or 2: [Fs f_h, f_e_hat] in N) and commands motor voltage [V]; it is not a controller for this plant")]
pub struct ChannelMismatch {
    /// Controller name.
    pub name: String,
    /// The controller's inputs, as `name [unit]`.
    pub inputs: String,
    /// The controller's outputs, as `name [unit]`.
    pub outputs: String,
}

/// Does a controller's file fit the extender loop? 1 or 2 inputs in N, 1 output
/// in V; a channel without a unit is accepted (the file says nothing), and names
/// are free. The same rule as Python's `extender.compat.check_extender_controller`
/// (python/extender/compat.py): change both together.
pub fn check_extender_channels(
    name: &str,
    inputs: &[crate::format::Channel],
    outputs: &[crate::format::Channel],
) -> Result<(), ChannelMismatch> {
    let describe = |ch: &[crate::format::Channel]| {
        if ch.is_empty() {
            return "none".to_string();
        }
        ch.iter()
            .map(|c| {
                let unit = if c.unit.is_empty() {
                    "no unit"
                } else {
                    &c.unit
                };
                format!("{} [{unit}]", c.name)
            })
            .collect::<Vec<_>>()
            .join(", ")
    };
    let bad_in = inputs.iter().any(|c| !c.unit.is_empty() && c.unit != "N");
    let bad_out = outputs.iter().any(|c| !c.unit.is_empty() && c.unit != "V");
    if !(inputs.len() == 1 || inputs.len() == 2) || outputs.len() != 1 || bad_in || bad_out {
        return Err(ChannelMismatch {
            name: name.to_owned(),
            inputs: describe(inputs),
            outputs: describe(outputs),
        });
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::format::{Matrix, StateSpaceMatrices};

    /// Static gain controller u = g·y (no states).
    fn gain(g: f64, p: usize) -> Controller {
        let ss = StateSpaceMatrices {
            a: Matrix {
                rows: 0,
                cols: 0,
                data: vec![],
            },
            b: Matrix {
                rows: 0,
                cols: p,
                data: vec![],
            },
            c: Matrix {
                rows: 1,
                cols: 0,
                data: vec![],
            },
            d: Matrix {
                rows: 1,
                cols: p,
                data: vec![g; p],
            },
        };
        Controller::new(&ss, 1e-3, &[])
    }

    fn frame(seq: u64, q: f64, f_h: f64) -> Option<SensorFrame> {
        Some(SensorFrame {
            seq,
            t_ns: 0,
            q,
            f_h,
        })
    }

    fn pipeline(g: f64) -> Pipeline<NoEstimator> {
        let cfg = PipelineConfig {
            alpha: 1e-9, // as good as no force feedback: y = Fs f_h
            ..Default::default()
        };
        Pipeline::new(cfg, gain(g, 1), NoEstimator::new(50.0, 1e-3)).unwrap()
    }

    /// A constant human force `f_h` (N) at rest for `samples` samples (or to the
    /// first faulted one, `until_fault`); the last sample.
    fn hold_force(
        p: &mut Pipeline<NoEstimator>,
        samples: u64,
        f_h: f64,
        until_fault: bool,
    ) -> Sample {
        let mut s = Sample::default();
        for k in 0..samples {
            s = p.step(frame(k, 0.0, f_h), 0);
            if until_fault && s.fault != 0 {
                break;
            }
        }
        s
    }

    #[test]
    fn y_is_the_filtered_human_force_minus_alpha_fe() {
        // With α → 0 (1e-9) and a unit gain, u follows Fs f_h; a constant 1 N settles
        // to 1 − 1e-9 V (tolerance 1e-8: the α term plus rounding).
        let mut p = pipeline(1.0);
        let mut s = hold_force(&mut p, 2000, 1.0, false);
        assert!((s.u - 1.0).abs() < 1e-8 && (s.f_h_filt - 1.0).abs() < 1e-9);
        // α enters as y = Fs f_h − α (F̂_ex + Ef f_h): with no estimator, (1 − α) f_h.
        let mut p = Pipeline::new(
            PipelineConfig {
                alpha: 0.25,
                ..Default::default()
            },
            gain(1.0, 1),
            NoEstimator::new(50.0, 1e-3),
        )
        .unwrap();
        for k in 0..3000 {
            s = p.step(frame(k, 0.0, 2.0), 0);
        }
        assert!((s.y - 1.5).abs() < 1e-9, "{}", s.y);
    }

    #[test]
    fn nan_frame_gives_zero_volts_in_the_same_sample() {
        let mut p = pipeline(1.0);
        for k in 0..100 {
            p.step(frame(k, 0.0, 1.0), 0);
        }
        let s = p.step(frame(100, f64::NAN, 1.0), 0);
        assert_eq!(s.u, 0.0);
        assert_eq!(s.fault, Fault::SensorInvalid as u8);
        let s = p.step(frame(101, 0.0, 1.0), 0);
        assert_eq!(s.u, 0.0, "latched");
        assert!(s.f_h_filt.is_finite());
    }

    #[test]
    fn stale_frames_hold_then_trip_the_watchdog() {
        let mut p = pipeline(1.0);
        for k in 0..100 {
            p.step(frame(k, 0.0, 1.0), 0);
        }
        let n = p.safety().config().watchdog_samples as u64;
        for i in 0..n - 1 {
            let s = p.step(frame(99, 0.0, 1.0), 0); // repeated seq: stale
            assert!(!s.fresh && s.u > 0.5, "sample {i}: held");
        }
        let s = p.step(None, 0);
        assert_eq!((s.u, s.fault), (0.0, Fault::Watchdog as u8));
    }

    #[test]
    fn over_force_trips() {
        let mut p = pipeline(0.001);
        let s = hold_force(&mut p, 200, 1500.0, true);
        assert_eq!((s.u, s.fault), (0.0, Fault::OverForce as u8));
    }

    #[test]
    fn wrong_controller_shape_or_period_is_rejected() {
        let k3 = gain(1.0, 3);
        assert!(matches!(
            Pipeline::new(PipelineConfig::default(), k3, NoEstimator::new(50.0, 1e-3)),
            Err(PipelineError::Shape {
                inputs: 3,
                outputs: 1
            })
        ));
        let cfg = PipelineConfig {
            dt: 2e-3,
            ..Default::default()
        };
        assert!(matches!(
            Pipeline::new(cfg, gain(1.0, 1), NoEstimator::new(50.0, 1e-3)),
            Err(PipelineError::Period { .. })
        ));
    }

    #[test]
    fn streamed_csv_is_the_buffered_csv_and_keeps_every_row() {
        let mut p = pipeline(1.0);
        let recs: Vec<LogRecord> = (0..300)
            .map(|k| LogRecord {
                t: k as f64 * 1e-3,
                sample: p.step(frame(k, 0.0, 1.0), 0),
                truth: None,
            })
            .collect();
        let mut whole = Vec::new();
        write_csv(&mut whole, &recs).unwrap();
        let mut streamed = CsvLog::new(Vec::new()).unwrap();
        for r in &recs {
            streamed.record(r);
        }
        let rows = streamed.0.rows;
        let bytes = streamed.0.w.into_inner().unwrap();
        assert_eq!(rows, 300);
        assert_eq!(
            String::from_utf8(bytes).unwrap(),
            String::from_utf8(whole).unwrap()
        );
    }

    #[test]
    fn log_size_is_capped_before_any_allocation() {
        assert!(check_log_size(1000, EXTENDER_LOG_COLUMNS).is_ok());
        // 1e7 s at 1 kHz: 1e10 samples x 17 x 8 = 1.36e12 bytes.
        let e = check_log_size(10_000_000_000, EXTENDER_LOG_COLUMNS).unwrap_err();
        assert_eq!(e.bytes, 1_360_000_000_000);
        let m = e.to_string();
        assert!(
            m.contains("samples is 10000000000") && m.contains("2 GiB"),
            "{m}"
        );
        assert!(check_log_size(u64::MAX, usize::MAX).is_err(), "no overflow");
        // exactly at the cap is allowed
        assert!(check_log_size(MAX_LOG_BYTES / 8, 1).is_ok());
        assert!(check_log_size(MAX_LOG_BYTES / 8 + 1, 1).is_err());
    }

    #[test]
    fn extender_channels_follow_the_compat_rule() {
        let ch = |n: &str, u: &str| crate::format::Channel {
            name: n.into(),
            unit: u.into(),
            min: None,
            max: None,
        };
        assert!(check_extender_channels("k", &[ch("y", "N")], &[ch("u", "V")]).is_ok());
        assert!(check_extender_channels("k", &[ch("y", "")], &[ch("u", "")]).is_ok());
        assert!(
            check_extender_channels("k", &[ch("a", "N"), ch("b", "N")], &[ch("u", "V")]).is_ok()
        );
        let e = check_extender_channels("k", &[ch("f", "kN")], &[ch("valve_position", "mV")])
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("controller `k` maps f [kN] to valve_position [mV]")
                && e.contains("force measurement [N]")
                && e.contains("motor voltage [V]"),
            "{e}"
        );
        assert!(
            check_extender_channels("k", &[ch("y", "N")], &[ch("u", "V"), ch("v", "V")]).is_err()
        );
        assert!(check_extender_channels("k", &[], &[ch("u", "V")]).is_err());
    }

    /// Random 2-state controllers (stable or not), random frames including NaN,
    /// ±∞, huge and repeated sequence numbers: the written voltage never leaves
    /// [−u_max, u_max] and is never non-finite, whatever trips.
    mod prop {
        use super::*;
        use proptest::prelude::*;

        fn two_state(p: &[f64]) -> Controller {
            let m = |rows, cols, d: &[f64]| Matrix {
                rows,
                cols,
                data: d.to_vec(),
            };
            let ss = StateSpaceMatrices {
                a: m(2, 2, &p[0..4]),
                b: m(2, 1, &p[4..6]),
                c: m(1, 2, &p[6..8]),
                d: m(1, 1, &p[8..9]),
            };
            Controller::new(&ss, 1e-3, &[])
        }

        fn value() -> impl Strategy<Value = f64> {
            prop_oneof![
                -1e3f64..1e3,
                Just(f64::NAN),
                Just(f64::INFINITY),
                Just(f64::NEG_INFINITY),
                Just(1e300),
                Just(-1e300),
                -1e-3f64..1e-3,
            ]
        }

        proptest! {
            #![proptest_config(ProptestConfig::with_cases(64))]
            #[test]
            fn output_stays_bounded_and_finite(
                coeffs in proptest::collection::vec(-3.0f64..3.0, 9),
                gain in prop_oneof![Just(1.0), Just(1e6), Just(1e150)],
                frames in proptest::collection::vec((value(), value(), 0u64..4, any::<bool>()), 1..300),
                u_max in 0.1f64..10.0,
                alpha in 0.01f64..=1.0,
            ) {
                let mut c = coeffs.clone();
                c[8] *= gain;
                let cfg = PipelineConfig {
                    alpha,
                    safety: SafetyConfig { u_max, ..Default::default() },
                    ..Default::default()
                };
                let mut p = Pipeline::new(cfg, two_state(&c), NoEstimator::new(50.0, 1e-3)).unwrap();
                let mut seq = 0u64;
                for (q, f, step, none) in frames {
                    seq += step;
                    let fr = if none { None } else { frame(seq, q * 1e-3, f) };
                    let s = p.step(fr, 0);
                    prop_assert!(s.u.is_finite(), "u = {}", s.u);
                    prop_assert!(s.u.abs() <= u_max, "u = {} beyond {}", s.u, u_max);
                }
            }
        }
    }
}
