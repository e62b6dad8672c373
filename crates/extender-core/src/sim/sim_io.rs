//! The in-process simulator behind [`PlantIo`], with injected faults.

use super::error::{invalid, SimError};
use super::rng::XorShift64;
use super::simulator::Simulator;
use crate::io::{IoError, PlantIo, SensorFrame, Truth};

/// Faults injected between the simulator and the pipeline, for tests of the
/// safety paths (a perfect in-process plant has none).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Injection {
    /// Replace the angle of the frame at this sample by NaN.
    pub nan_at: Option<u64>,
    /// From this sample on, no frame arrives at all.
    pub silence_from: Option<u64>,
    /// Probability that a frame is lost.
    pub drop_prob: f64,
    /// Frames arrive this many samples late (0..=15).
    pub delay: usize,
    /// Seed of the drop decisions.
    pub seed: u64,
    /// Add this to the measured human force from `bias_from` on, N (over-force tests).
    pub bias: f64,
    /// Sample from which `bias` applies.
    pub bias_from: u64,
}

impl Default for Injection {
    fn default() -> Self {
        Injection {
            nan_at: None,
            silence_from: None,
            drop_prob: 0.0,
            delay: 0,
            seed: 7,
            bias: 0.0,
            bias_from: 0,
        }
    }
}

impl Injection {
    /// Checks drop_prob ∈ [0, 1], delay ≤ 15 samples, a finite bias.
    pub fn validate(&self) -> Result<(), SimError> {
        if !(0.0..=1.0).contains(&self.drop_prob) {
            return Err(invalid(
                "drop_prob",
                self.drop_prob,
                "a probability in [0, 1]",
            ));
        }
        if self.delay >= DELAY_SLOTS {
            return Err(invalid("delay", self.delay as f64, "0..=15 samples"));
        }
        if !self.bias.is_finite() {
            return Err(invalid("bias", self.bias, "a finite force (N)"));
        }
        Ok(())
    }
}

const DELAY_SLOTS: usize = 16;

/// The in-process simulator behind [`PlantIo`]: `read` returns the current
/// frame, `write` applies the voltage and advances one sample.
#[derive(Debug, Clone)]
pub struct SimIo {
    sim: Simulator,
    inj: Injection,
    rng: XorShift64,
    queue: [Option<SensorFrame>; DELAY_SLOTS],
}

impl SimIo {
    /// A perfect link between the simulator and the pipeline.
    pub fn new(sim: Simulator) -> Self {
        Self::with_injection(sim, Injection::default())
    }
    /// With injected faults (delay is capped at 15 samples).
    pub fn with_injection(sim: Simulator, mut inj: Injection) -> Self {
        inj.delay = inj.delay.min(DELAY_SLOTS - 1);
        SimIo {
            sim,
            rng: XorShift64::new(inj.seed),
            inj,
            queue: [None; DELAY_SLOTS],
        }
    }
    /// The simulator.
    pub fn simulator(&self) -> &Simulator {
        &self.sim
    }
}

impl PlantIo for SimIo {
    fn read(&mut self) -> Result<Option<SensorFrame>, IoError> {
        let k = self.sim.samples();
        let mut f = self.sim.frame();
        if self.inj.nan_at == Some(k) {
            f.q = f64::NAN;
        }
        if k >= self.inj.bias_from {
            f.f_h += self.inj.bias;
        }
        let lost = self.inj.silence_from.is_some_and(|s| k >= s)
            || (self.inj.drop_prob > 0.0 && self.rng.uniform() < self.inj.drop_prob);
        // A ring of DELAY_SLOTS frames: this sample's frame goes in at k, the one
        // sent `delay` samples ago comes out.
        let slot = (k as usize) % DELAY_SLOTS;
        self.queue[slot] = if lost { None } else { Some(f) };
        if (k as usize) < self.inj.delay {
            return Ok(None);
        }
        let out = (k as usize - self.inj.delay) % DELAY_SLOTS;
        Ok(self.queue[out].take())
    }

    fn write(&mut self, u: f64, _seq: u64) -> Result<(), IoError> {
        self.sim.step(u);
        Ok(())
    }

    fn truth(&self) -> Option<Truth> {
        Some(self.sim.truth())
    }
}
