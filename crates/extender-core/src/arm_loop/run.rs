//! The arm's loop body for the shared [`drive`]: read → pipeline → write, against any
//! [`ArmIo`]; a latched trip ends the run at its sample (the gravity torques written).

use super::log::ArmRecord;
use super::pipeline::{ArmPipeline, ArmSample};
use super::safety::Trip;
use super::{ArmFrame, ArmIo, ArmTruth};
use crate::runtime::{drive, LoopBody, LoopConfig, RecordSink, RunStats};
use crate::safety::{Fault, FaultCounts};
use std::sync::atomic::AtomicBool;

/// What an arm run measured: the shared statistics and the arm's trip and counters.
#[derive(Debug, Clone)]
pub struct ArmRunStats {
    /// Samples, timing, the one-joint counters.
    pub stats: RunStats,
    /// The latched trip with its joint.
    pub trip: Option<Trip>,
    /// Samples each joint's torque was clamped.
    pub saturated: Vec<u64>,
}

/// The loop body: the I/O, the pipeline and the log.
pub(crate) struct ArmLoop<'a, 'l, P> {
    io: &'a mut P,
    pipeline: &'a mut ArmPipeline,
    log: Option<&'a mut (dyn RecordSink<ArmRecord> + 'l)>,
    dt: f64,
    /// Real time only: a copy of the pipeline the warm-up steps (see `warm`).
    shadow: Option<ArmPipeline>,
    /// The last frame read (the shadow's input).
    last_frame: Option<ArmFrame>,
}

impl<P: ArmIo> LoopBody for ArmLoop<'_, '_, P> {
    type Out = (ArmSample, Option<ArmTruth>);

    fn trip_stop(&mut self) {
        self.pipeline.trip(Fault::Stop);
    }

    fn sample(&mut self, _missed: u64) -> Self::Out {
        let frame = match self.io.read() {
            Ok(f) => f,
            Err(_) => {
                self.pipeline.trip(Fault::Io);
                None
            }
        };
        if frame.is_some() {
            self.last_frame = frame;
        }
        let seq = frame.map_or(self.pipeline.samples(), |f| f.seq);
        let truth = if self.log.is_some() {
            self.io.truth()
        } else {
            None
        };
        let s = self.pipeline.step(frame);
        let n = self.pipeline.joints();
        if self.io.write(&s.tau[..n], seq).is_err() {
            self.pipeline.trip(Fault::Io);
        }
        (s, truth)
    }

    fn record(&mut self, (sample, truth): Self::Out) {
        if let Some(l) = self.log.as_deref_mut() {
            l.record(&ArmRecord {
                t: sample.k as f64 * self.dt,
                sample,
                truth,
            });
        }
    }

    fn finish(&mut self) {
        // The arm is held against gravity, not dropped: g(q) at the last pose.
        let mut hold = [0.0; super::MAX_JOINTS];
        let n = self.pipeline.joints();
        hold[..n].copy_from_slice(self.pipeline.hold_torques());
        let _ = self.io.write(&hold[..n], self.pipeline.samples());
    }

    fn safety(&self) -> (FaultCounts, Option<(Fault, u64)>) {
        let s = self.pipeline.safety();
        (*s.counts(), s.latched().map(|t| (t.fault, t.sample)))
    }

    fn done(&self) -> bool {
        self.pipeline.safety().latched().is_some()
    }

    /// The real pipeline's data touched (state-neutral), and one whole sample of the
    /// shadow pipeline on the last frame: after a sleep in which other processes ran
    /// on the CPU the sample's code is cache-cold too, and only running it brings it
    /// back (the data touch alone left the real-time p50 at 11-12 µs against 7 µs
    /// with no sleep at all, docs/realtime.md). The shadow is the pipeline cloned
    /// before the run and fed the real frames one sample late; its output goes nowhere.
    fn warm(&mut self) {
        self.io.warm();
        self.pipeline.warm();
        if let (Some(sh), Some(f)) = (self.shadow.as_mut(), self.last_frame) {
            std::hint::black_box(sh.step(Some(f)));
        }
    }
}

/// Runs the arm's pipeline against `io` for `cfg.samples` samples, to a trip or to a
/// stop request, one record per sample to `log` if given.
pub fn run_arm_loop<P: ArmIo>(
    io: &mut P,
    pipeline: &mut ArmPipeline,
    cfg: &LoopConfig,
    log: Option<&mut dyn RecordSink<ArmRecord>>,
    stop: &AtomicBool,
) -> ArmRunStats {
    if cfg.realtime {
        io.prepare_warm();
    }
    let shadow = cfg.realtime.then(|| pipeline.clone());
    let mut body = ArmLoop {
        io,
        pipeline,
        log,
        dt: cfg.period_ns as f64 * 1e-9,
        shadow,
        last_frame: None,
    };
    let stats = drive(&mut body, cfg, stop);
    ArmRunStats {
        stats,
        trip: pipeline_trip(body.pipeline),
        saturated: body.pipeline.safety().saturated().to_vec(),
    }
}

fn pipeline_trip(p: &ArmPipeline) -> Option<Trip> {
    p.safety().latched()
}
