//! The arm's per-sample record and its CSV log (per-joint columns), streamed through
//! the one-joint runtime's [`CsvRows`] (a buffer made before the run, no allocation
//! per row).

use super::pipeline::ArmSample;
use super::ArmTruth;
use crate::runtime::{CsvRows, RecordSink};

/// One row of the arm's log.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct ArmRecord {
    /// Time, s (k dt).
    pub t: f64,
    /// What the pipeline computed.
    pub sample: ArmSample,
    /// The simulated world's truth at t (None off a simulator).
    pub truth: Option<ArmTruth>,
}

/// The CSV header for `n` joints: per joint i `q{i},tau_h{i},tau_e_hat{i},tau_e_true{i},
/// y{i},u{i},tau{i},dq_true{i}`, then the handle force, the environment force on the tool
/// (true and estimated), the tool position and the active controller's pose index
/// (`pose`: 0 without a schedule).
pub fn csv_header(n: usize) -> String {
    let mut h = String::from("t,fresh,fault,fault_joint");
    for i in 0..n {
        for c in [
            "q",
            "tau_h",
            "tau_e_hat",
            "tau_e_true",
            "y",
            "u",
            "tau",
            "dq_true",
        ] {
            h.push_str(&format!(",{c}{i}"));
        }
    }
    h.push_str(
        ",fh_x,fh_z,fh_t,fe_x_true,fe_z_true,fe_x_hat,fe_z_hat,fe_t_hat,x_true,z_true,theta_true,pose",
    );
    h
}

fn write_row<W: std::io::Write>(w: &mut W, n: usize, r: &ArmRecord) -> std::io::Result<()> {
    let s = &r.sample;
    write!(
        w,
        "{},{},{},{}",
        r.t,
        u8::from(s.fresh),
        s.fault,
        s.fault_joint
    )?;
    for i in 0..n {
        write!(w, ",{},{},{}", s.q[i], s.tau_h[i], s.tau_e_hat[i])?;
        match r.truth {
            Some(t) => write!(w, ",{}", t.tau_e[i])?,
            None => write!(w, ",")?,
        }
        write!(w, ",{},{},{}", s.y[i], s.u[i], s.tau[i])?;
        match r.truth {
            Some(t) => write!(w, ",{}", t.dq[i])?,
            None => write!(w, ",")?,
        }
    }
    write!(w, ",{},{},{}", s.f_h[0], s.f_h[1], s.f_h[2])?;
    match r.truth {
        Some(t) => write!(w, ",{},{}", t.f_e[0], t.f_e[1])?,
        None => write!(w, ",,")?,
    }
    write!(w, ",{},{},{}", s.f_e_hat[0], s.f_e_hat[1], s.f_e_hat[2])?;
    match r.truth {
        Some(t) => write!(w, ",{},{},{}", t.x[0], t.x[1], t.x[2])?,
        None => write!(w, ",,,")?,
    }
    writeln!(w, ",{}", s.pose)
}

/// The arm's CSV log, streamed as the run goes.
#[derive(Debug)]
pub struct ArmCsvLog<W: std::io::Write> {
    rows: CsvRows<W>,
    n: usize,
}

impl<W: std::io::Write> ArmCsvLog<W> {
    /// The log of an `n`-joint run, its header buffered.
    pub fn new(w: W, n: usize) -> Self {
        ArmCsvLog {
            rows: CsvRows::new(w, &csv_header(n)),
            n,
        }
    }

    /// Flushes; the rows written, or the first error.
    pub fn finish(self) -> std::io::Result<u64> {
        self.rows.finish()
    }
}

impl<W: std::io::Write> RecordSink<ArmRecord> for ArmCsvLog<W> {
    fn record(&mut self, r: &ArmRecord) {
        let n = self.n;
        self.rows.row(|w| write_row(w, n, r));
    }
}

/// Per-joint figures of a run, kept as it goes (fixed size), optionally passing each
/// record on to a log.
#[derive(Debug, Default)]
pub struct ArmTally<'l> {
    /// Samples seen.
    pub samples: u64,
    /// Smallest and largest angle per joint, rad.
    pub q_range: [(f64, f64); super::MAX_JOINTS],
    /// Largest |τ| written per joint, N m.
    pub tau_abs_max: [f64; super::MAX_JOINTS],
    /// Σ (τ̂_e − τ_e)² per joint (samples with truth), N² m².
    pub err_sq: [f64; super::MAX_JOINTS],
    /// Largest |τ_e| per joint, N m.
    pub tau_e_abs_max: [f64; super::MAX_JOINTS],
    /// Σ |f̂_e − f_e|² over x, z (samples with truth), N².
    pub cart_err_sq: f64,
    /// Largest |f_e| (x, z), N.
    pub f_e_abs_max: f64,
    /// Samples with truth.
    pub truth_samples: u64,
    /// Where each record goes next.
    pub next: Option<&'l mut dyn RecordSink<ArmRecord>>,
}

impl std::fmt::Debug for dyn RecordSink<ArmRecord> + '_ {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("RecordSink<ArmRecord>")
    }
}

impl<'l> ArmTally<'l> {
    /// An empty tally passing records on to `next`.
    pub fn new(next: Option<&'l mut dyn RecordSink<ArmRecord>>) -> Self {
        ArmTally {
            q_range: [(f64::INFINITY, f64::NEG_INFINITY); super::MAX_JOINTS],
            next,
            ..Default::default()
        }
    }

    /// RMS of τ̂_e − τ_e per joint, N m (None without truth).
    pub fn rms_error(&self, i: usize) -> Option<f64> {
        (self.truth_samples > 0).then(|| (self.err_sq[i] / self.truth_samples as f64).sqrt())
    }

    /// RMS of |f̂_e − f_e| in x-z, N (None without truth).
    pub fn cartesian_rms_error(&self) -> Option<f64> {
        (self.truth_samples > 0).then(|| (self.cart_err_sq / self.truth_samples as f64).sqrt())
    }
}

impl RecordSink<ArmRecord> for ArmTally<'_> {
    fn record(&mut self, r: &ArmRecord) {
        let s = &r.sample;
        self.samples += 1;
        for i in 0..super::MAX_JOINTS {
            let (lo, hi) = self.q_range[i];
            self.q_range[i] = (lo.min(s.q[i]), hi.max(s.q[i]));
            self.tau_abs_max[i] = self.tau_abs_max[i].max(s.tau[i].abs());
        }
        if let Some(t) = r.truth {
            self.truth_samples += 1;
            for i in 0..super::MAX_JOINTS {
                self.err_sq[i] += (s.tau_e_hat[i] - t.tau_e[i]).powi(2);
                self.tau_e_abs_max[i] = self.tau_e_abs_max[i].max(t.tau_e[i].abs());
            }
            self.cart_err_sq +=
                (s.f_e_hat[0] - t.f_e[0]).powi(2) + (s.f_e_hat[1] - t.f_e[1]).powi(2);
            self.f_e_abs_max = self.f_e_abs_max.max(t.f_e[0].hypot(t.f_e[1]));
        }
        if let Some(n) = self.next.as_deref_mut() {
            n.record(r);
        }
    }
}
