//! Recursive least squares with Potter's square-root covariance update.
//!
//! What it is for: identifying the link parameters X = [J D Mg C]ᵀ of the
//! paper's Eq. 4 sample by sample (Sec. 3.1: "we used Potter's algorithm").
//! The covariance P is never formed during the recursion; its factor W
//! (P = W Wᵀ) is updated instead, so P stays symmetric and positive
//! semidefinite by construction, whatever the conditioning of the data. The
//! conventional update ([`ConventionalRls`]) subtracts two nearly equal
//! matrices and loses both on ill-conditioned data; it is here only to show that.
//!
//! # The maths
//! Model y_k = a_kᵀ θ + v_k, var v_k = r. With forgetting λ ∈ (0, 1] the
//! estimate after N samples minimises
//! Σ_k λ^(N−k) (y_k − a_kᵀ θ)² / r + λ^N (θ − θ₀)ᵀ P₀⁻¹ (θ − θ₀),
//! so P_N = (Σ_k λ^(N−k) a_k a_kᵀ / r + λ^N P₀⁻¹)⁻¹.
//!
//! Potter's measurement update (J. E. Potter, "New statistical formulas", MIT
//! Instrumentation Lab. Space Guidance Analysis Memo 40, 1963; as given in
//! G. J. Bierman, *Factorization Methods for Discrete Sequential Estimation*,
//! Academic Press 1977, Ch. V), with the forgetting applied to the factor first:
//!
//! W̄ = W / √λ,  f = W̄ᵀ a,  α = r + fᵀ f,  γ = 1 / (α + √(α r)),
//! K = W̄ f / α,  θ ← θ + K (y − aᵀ θ),  W ← W̄ − γ (W̄ f) fᵀ.
//!
//! Check: (I − γ f fᵀ)² = I − f fᵀ / α, so W Wᵀ = P̄ − P̄ a aᵀ P̄ / (r + aᵀ P̄ a)
//! with P̄ = P/λ: the conventional update, in a form that cannot go indefinite.
//! Hand-written: no maintained Rust crate provides a square-root RLS.
//!
//! # Guards (nothing overflows, nothing goes NaN silently)
//! - Regressors with max |a_i| > 1e32 are rescaled by a power of two c:
//!   (a, y, r) → (c a, c y, c² r) is the same weighted least-squares problem,
//!   so the update is unchanged while fᵀf stays far from overflow.
//! - Covariance windup under forgetting (λ < 1 with unexcited directions, where
//!   P grows by 1/λ per sample: λ = 0.99 overflows after ~70 000 samples) is
//!   bounded by a **trace bound**: on a step where forgetting would lift
//!   trace P = ‖W‖_F² above n·p0 (the prior's trace) the factor is not
//!   inflated (s = 1 for that step). Forgetting can restore the prior's
//!   uncertainty, never exceed it. (Directional forgetting would keep forgetting
//!   the excited directions too, at the cost of an eigen/projection per step.)
//! - p0 ≤ 1e100 and n ≤ 1024 are checked at construction.
//! - An update whose α = r + fᵀf is not finite and positive, or whose θ would
//!   become non-finite, is skipped: θ and W are kept, the skip is counted
//!   (`skipped()`) and NaN is returned as the prior error.
//!
//! [`PotterRls`] is fixed size (nalgebra `SMatrix`, stack only) for the 1 kHz
//! path; [`DynPotterRls`] is the same algorithm sized at run time (for Python).
//!
//! ```
//! use extender_core::rls::PotterRls;
//! use nalgebra::SVector;
//! let mut rls = PotterRls::<2>::new(1.0, 1e6, 1.0).unwrap();
//! for k in 0..50 {
//!     let a = SVector::<f64, 2>::new(1.0, k as f64 * 0.1);
//!     rls.update(&a, 3.0 - 2.0 * a[1]);
//! }
//! assert!((rls.theta()[0] - 3.0).abs() < 1e-5 && (rls.theta()[1] + 2.0).abs() < 1e-5);
//! ```

use nalgebra::{DMatrix, DVector, SMatrix, SVector};
use thiserror::Error;

/// Invalid RLS settings or data; names the field and the value.
#[derive(Debug, Error, PartialEq)]
pub enum RlsError {
    /// A setting is outside its range.
    #[error("{field} is {value}; expected {expected}")]
    Invalid {
        /// The offending field.
        field: &'static str,
        /// Its value.
        value: f64,
        /// What was expected.
        expected: &'static str,
    },
    /// Data of the wrong length.
    #[error("{field} has length {got}; expected {expected}")]
    Length {
        /// The offending field.
        field: &'static str,
        /// Its length.
        got: usize,
        /// Required length.
        expected: usize,
    },
    /// A non-finite value in the data.
    #[error("{field}[{index}] is {value}; expected finite values")]
    NonFinite {
        /// The offending field.
        field: &'static str,
        /// Index of the first bad value.
        index: usize,
        /// The value.
        value: f64,
    },
}

/// Largest prior covariance scale p0: beyond it the prior carries no information
/// anyway, and W Wᵀ (W = √p0 I) would come within reach of f64 overflow.
pub const P0_MAX: f64 = 1e100;

/// Largest number of parameters of [`DynPotterRls`]: W is n × n f64 (8 MiB at
/// 1024), and every update costs O(n²); a larger n is a mistake, not a model.
pub const N_MAX: usize = 1024;

/// Checks λ ∈ (0, 1], p0 ∈ (0, 1e100], r > 0 (all finite).
pub fn check_settings(forgetting: f64, p0: f64, noise_variance: f64) -> Result<(), RlsError> {
    if !(forgetting > 0.0 && forgetting <= 1.0) {
        return Err(RlsError::Invalid {
            field: "forgetting",
            value: forgetting,
            expected: "a value in (0, 1]",
        });
    }
    if !(p0 > 0.0 && p0 <= P0_MAX) {
        return Err(RlsError::Invalid {
            field: "p0",
            value: p0,
            expected: "a value in (0, 1e100]",
        });
    }
    if !(noise_variance > 0.0 && noise_variance.is_finite()) {
        return Err(RlsError::Invalid {
            field: "noise_variance",
            value: noise_variance,
            expected: "a finite value > 0",
        });
    }
    Ok(())
}

/// Regressors with max |a_i| above this are rescaled (a, y, r) → (c a, c y, c² r),
/// c a power of two: the update is invariant under that scaling (the same
/// weighted least squares), and fᵀf can no longer overflow. Below it nothing is
/// rescaled, so ordinary data gives bit-for-bit the unscaled update.
const SCALE_ABOVE: f64 = 1e32;

/// Potter's update on column-major storage (n = θ.len(), W is n × n), with the
/// forgetting scale s = 1/√λ fused into the passes (no separate W *= s):
/// W̄ = s W, f = s Wᵀa, W̄ f = s W f, W ← s W − γ (W̄ f) fᵀ. Returns the prior
/// error, or `None` when the sample was skipped (state untouched).
///
/// Guards, in order (why: issue of silent NaN/overflow):
/// 1. huge regressors are rescaled (see [`SCALE_ABOVE`]);
/// 2. covariance windup: forgetting is suspended (s = 1) on a step where it
///    would lift trace P = ‖W‖_F² above `trace_max` (the prior's n·p0: forgetting
///    may restore the initial uncertainty, never exceed it). Unexcited directions
///    then stop growing at the prior instead of by 1/λ per sample forever;
/// 3. α = r + fᵀf not finite and > 0, or a θ that would become non-finite
///    (an error y − aᵀθ near overflow): the sample is skipped.
///
/// Plain loops: at n = 4 about 2x faster than the same nalgebra expression chain
/// (benches/rls.rs); with slice lengths known at the call site the compiler
/// unrolls them.
#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn potter_step(
    w: &mut [f64],
    theta: &mut [f64],
    f: &mut [f64],
    wf: &mut [f64],
    a: &[f64],
    y: f64,
    s_forget: f64,
    r: f64,
    trace_max: f64,
    tr_est: &mut f64,
) -> Option<f64> {
    let n = theta.len();
    let amax = a.iter().fold(0.0f64, |m, v| m.max(v.abs()));
    // c = 2^-k: exact scaling, no rounding of a or y.
    let c = if amax > SCALE_ABOVE {
        (-(amax.log2().ceil())).exp2()
    } else {
        1.0
    };
    let (y, r) = if c != 1.0 { (y * c, r * c * c) } else { (y, r) };
    let e = y - a
        .iter()
        .zip(theta.iter())
        .map(|(ai, ti)| c * ai * ti)
        .sum::<f64>();
    // Only forgetting can wind P up; λ = 1 skips all of this. `tr_est` is an upper
    // bound of trace P (a measurement update only lowers it, forgetting multiplies
    // it by 1/λ), so the exact ‖W‖_F² (n² squares) is computed only when the bound
    // says the limit may be near: rarely, unless P sits at the limit.
    let s = if s_forget != 1.0 && trace_max.is_finite() {
        let s2 = s_forget * s_forget;
        let mut est = *tr_est * s2;
        if est > trace_max {
            let mut acc = [0.0f64; 4];
            let mut chunks = w.chunks_exact(4);
            for c in &mut chunks {
                for k in 0..4 {
                    acc[k] += c[k] * c[k];
                }
            }
            let rest: f64 = chunks.remainder().iter().map(|v| v * v).sum();
            let tr = (acc[0] + acc[1]) + (acc[2] + acc[3]) + rest;
            est = tr * s2;
            if est > trace_max {
                *tr_est = tr;
                1.0
            } else {
                *tr_est = est;
                s_forget
            }
        } else {
            *tr_est = est;
            s_forget
        }
    } else {
        s_forget
    };
    let mut ff = 0.0;
    for (j, fj) in f.iter_mut().enumerate() {
        let col = &w[j * n..(j + 1) * n];
        *fj = s * c * col.iter().zip(a).map(|(wij, ai)| wij * ai).sum::<f64>();
        ff += *fj * *fj;
    }
    let alpha = r + ff;
    if !(alpha > 0.0 && alpha.is_finite()) {
        return None;
    }
    let (inv_alpha, gamma) = if alpha < 1e150 {
        // One division for both 1/α and γ = 1/(α + √(α r)): d = 1/(α (α + √(α r))).
        let sum = alpha + (alpha * r).sqrt();
        let d = 1.0 / (alpha * sum);
        (d * sum, d * alpha)
    } else {
        // α² would overflow: two divisions, and √α √r for √(α r).
        (1.0 / alpha, 1.0 / (alpha + alpha.sqrt() * r.sqrt()))
    };
    wf.iter_mut().for_each(|v| *v = 0.0);
    for (j, fj) in f.iter().enumerate() {
        let col = &w[j * n..(j + 1) * n];
        for (v, wij) in wf.iter_mut().zip(col) {
            *v += wij * fj;
        }
    }
    let k = e * inv_alpha;
    let mut ok = k.is_finite();
    for (t, v) in theta.iter().zip(wf.iter_mut()) {
        *v *= s;
        ok &= (*t + k * *v).is_finite();
    }
    if !ok {
        return None;
    }
    for (t, v) in theta.iter_mut().zip(wf.iter()) {
        *t += k * *v;
    }
    for (j, fj) in f.iter().enumerate() {
        let g = gamma * fj;
        let col = &mut w[j * n..(j + 1) * n];
        for (wij, v) in col.iter_mut().zip(wf.iter()) {
            *wij = s * *wij - g * v;
        }
    }
    Some(e / c)
}

/// The settings and counters both Potter filters carry: λ (and 1/√λ), p0, r,
/// the trace bound of forgetting, its running estimate and the skip count.
#[derive(Debug, Clone, Copy)]
struct Tuning {
    lambda: f64,
    inv_sqrt_lambda: f64,
    p0: f64,
    r: f64,
    skipped: u64,
    trace_max: f64,
    /// Upper bound of trace P (see `potter_step`).
    tr_est: f64,
}

impl Tuning {
    /// Checked settings for n parameters; the trace bound defaults to n·p0.
    fn new(n: usize, forgetting: f64, p0: f64, noise_variance: f64) -> Self {
        Tuning {
            lambda: forgetting,
            inv_sqrt_lambda: 1.0 / forgetting.sqrt(),
            p0,
            r: noise_variance,
            skipped: 0,
            trace_max: n as f64 * p0,
            tr_est: n as f64 * p0,
        }
    }

    /// A sample that could not be used: counted, and its prior error is NaN.
    fn skip(&mut self) -> f64 {
        self.skipped += 1;
        f64::NAN
    }

    /// Back to P = p0·I (trace n·p0), nothing skipped.
    fn reset(&mut self, n: usize) {
        self.skipped = 0;
        self.tr_est = n as f64 * self.p0;
    }
}

/// Potter square-root RLS of fixed size N (stack only; `update` allocates nothing).
#[derive(Debug, Clone)]
pub struct PotterRls<const N: usize> {
    theta: SVector<f64, N>,
    w: SMatrix<f64, N, N>,
    t: Tuning,
}

impl<const N: usize> PotterRls<N> {
    /// θ = 0, P = p0·I; forgetting λ ∈ (0, 1], measurement-noise variance r > 0.
    pub fn new(forgetting: f64, p0: f64, noise_variance: f64) -> Result<Self, RlsError> {
        check_settings(forgetting, p0, noise_variance)?;
        if N == 0 {
            return Err(RlsError::Invalid {
                field: "n",
                value: 0.0,
                expected: "at least one parameter",
            });
        }
        Ok(PotterRls {
            theta: SVector::zeros(),
            w: SMatrix::identity() * p0.sqrt(),
            t: Tuning::new(N, forgetting, p0, noise_variance),
        })
    }

    /// One measurement y = aᵀθ + v; returns the prior error y − aᵀθ (before the update).
    /// A sample that cannot be used (non-finite data, or an update that would
    /// overflow) leaves θ and W unchanged, is counted in [`Self::skipped`] and
    /// returns NaN.
    #[inline]
    pub fn update(&mut self, a: &SVector<f64, N>, y: f64) -> f64 {
        let (mut f, mut wf) = ([0.0; N], [0.0; N]);
        let out = potter_step(
            self.w.as_mut_slice(),
            self.theta.as_mut_slice(),
            &mut f,
            &mut wf,
            a.as_slice(),
            y,
            self.t.inv_sqrt_lambda,
            self.t.r,
            self.t.trace_max,
            &mut self.t.tr_est,
        );
        out.unwrap_or_else(|| self.t.skip())
    }

    /// Samples skipped since construction or [`Self::reset`].
    pub fn skipped(&self) -> u64 {
        self.t.skipped
    }

    /// Sets the trace bound of forgetting (default n·p0; ∞ turns it off, which
    /// gives the exact exponentially weighted least squares, windup included).
    pub fn with_trace_bound(mut self, bound: f64) -> Result<Self, RlsError> {
        self.t.trace_max = check_trace_bound(bound)?;
        Ok(self)
    }
    /// The trace bound of forgetting.
    pub fn trace_bound(&self) -> f64 {
        self.t.trace_max
    }

    /// Current estimate θ.
    pub fn theta(&self) -> &SVector<f64, N> {
        &self.theta
    }
    /// Forgetting factor λ.
    pub fn forgetting(&self) -> f64 {
        self.t.lambda
    }
    /// The square-root factor W (P = W Wᵀ).
    pub fn factor(&self) -> &SMatrix<f64, N, N> {
        &self.w
    }
    /// The covariance P = W Wᵀ (symmetric PSD by construction).
    pub fn covariance(&self) -> SMatrix<f64, N, N> {
        self.w * self.w.transpose()
    }
    /// Back to θ = 0, P = p0·I.
    pub fn reset(&mut self) {
        self.theta = SVector::zeros();
        self.w = SMatrix::identity() * self.t.p0.sqrt();
        self.t.reset(N);
    }
}

/// Potter square-root RLS sized at run time (same algorithm as [`PotterRls`]).
/// Buffers are allocated in `new`; `update` allocates nothing.
#[derive(Debug, Clone)]
pub struct DynPotterRls {
    theta: DVector<f64>,
    w: DMatrix<f64>,
    f: DVector<f64>,
    wf: DVector<f64>,
    t: Tuning,
}

/// Checks a trace bound: > 0 (∞ allowed: no bound).
fn check_trace_bound(bound: f64) -> Result<f64, RlsError> {
    if bound > 0.0 {
        Ok(bound)
    } else {
        Err(RlsError::Invalid {
            field: "trace_bound",
            value: bound,
            expected: "a trace > 0 (inf: no bound)",
        })
    }
}

impl DynPotterRls {
    /// n ∈ 1..=[`N_MAX`] parameters, θ = 0, P = p0·I; forgetting λ ∈ (0, 1], noise variance r > 0.
    pub fn new(n: usize, forgetting: f64, p0: f64, noise_variance: f64) -> Result<Self, RlsError> {
        if n == 0 || n > N_MAX {
            return Err(RlsError::Invalid {
                field: "n",
                value: n as f64,
                expected: "an integer in 1..=1024 (number of parameters)",
            });
        }
        check_settings(forgetting, p0, noise_variance)?;
        Ok(DynPotterRls {
            theta: DVector::zeros(n),
            w: DMatrix::identity(n, n) * p0.sqrt(),
            f: DVector::zeros(n),
            wf: DVector::zeros(n),
            t: Tuning::new(n, forgetting, p0, noise_variance),
        })
    }

    /// Sets the trace bound of forgetting (default n·p0; ∞ turns it off, which
    /// gives the exact exponentially weighted least squares, windup included).
    pub fn with_trace_bound(mut self, bound: f64) -> Result<Self, RlsError> {
        self.t.trace_max = check_trace_bound(bound)?;
        Ok(self)
    }
    /// The trace bound of forgetting.
    pub fn trace_bound(&self) -> f64 {
        self.t.trace_max
    }

    /// Samples skipped (an update that would overflow; θ and W kept) since
    /// construction or [`Self::reset`].
    pub fn skipped(&self) -> u64 {
        self.t.skipped
    }

    /// Number of parameters.
    pub fn n(&self) -> usize {
        self.theta.len()
    }

    /// One measurement (`a` of length n); returns the prior error y − aᵀθ (NaN for
    /// a skipped sample, counted in [`Self::skipped`]).
    pub fn update(&mut self, a: &[f64], y: f64) -> Result<f64, RlsError> {
        let n = self.n();
        if a.len() != n {
            return Err(RlsError::Length {
                field: "a",
                got: a.len(),
                expected: n,
            });
        }
        if let Some((index, &value)) = a.iter().enumerate().find(|(_, v)| !v.is_finite()) {
            return Err(RlsError::NonFinite {
                field: "a",
                index,
                value,
            });
        }
        if !y.is_finite() {
            return Err(RlsError::NonFinite {
                field: "y",
                index: 0,
                value: y,
            });
        }
        Ok(self.update_unchecked(a, y))
    }

    fn update_unchecked(&mut self, a: &[f64], y: f64) -> f64 {
        let out = potter_step(
            self.w.as_mut_slice(),
            self.theta.as_mut_slice(),
            self.f.as_mut_slice(),
            self.wf.as_mut_slice(),
            a,
            y,
            self.t.inv_sqrt_lambda,
            self.t.r,
            self.t.trace_max,
            &mut self.t.tr_est,
        );
        out.unwrap_or_else(|| self.t.skip())
    }

    /// [`Self::fit`] for n = N known at compile time (state copied to the stack and back).
    fn fit_fixed<const N: usize>(&mut self, a: &[f64], y: &[f64]) -> Vec<f64> {
        let mut fixed = PotterRls::<N> {
            theta: SVector::from_column_slice(self.theta.as_slice()),
            w: SMatrix::from_column_slice(self.w.as_slice()),
            t: self.t,
        };
        let out = a
            .chunks_exact(N)
            .zip(y)
            .map(|(row, &yk)| fixed.update(&SVector::from_column_slice(row), yk))
            .collect();
        self.theta.copy_from_slice(fixed.theta.as_slice());
        self.w.copy_from_slice(fixed.w.as_slice());
        self.t = fixed.t;
        out
    }

    /// Runs every row of `a` (row-major, N × n) with `y` (length N); returns the
    /// prior errors. Checks all data before the first update (no partial fit).
    pub fn fit(&mut self, a: &[f64], y: &[f64]) -> Result<Vec<f64>, RlsError> {
        let n = self.n();
        if a.len() != y.len() * n {
            return Err(RlsError::Length {
                field: "A",
                got: a.len(),
                expected: y.len() * n,
            });
        }
        if let Some((index, &value)) = a.iter().enumerate().find(|(_, v)| !v.is_finite()) {
            return Err(RlsError::NonFinite {
                field: "A",
                index,
                value,
            });
        }
        if let Some((index, &value)) = y.iter().enumerate().find(|(_, v)| !v.is_finite()) {
            return Err(RlsError::NonFinite {
                field: "y",
                index,
                value,
            });
        }
        // Small n (the link has 4): monomorphised, unrolled kernels.
        Ok(match n {
            1 => self.fit_fixed::<1>(a, y),
            2 => self.fit_fixed::<2>(a, y),
            3 => self.fit_fixed::<3>(a, y),
            4 => self.fit_fixed::<4>(a, y),
            5 => self.fit_fixed::<5>(a, y),
            6 => self.fit_fixed::<6>(a, y),
            _ => a
                .chunks_exact(n)
                .zip(y)
                .map(|(row, &yk)| self.update_unchecked(row, yk))
                .collect(),
        })
    }

    /// Current estimate θ.
    pub fn theta(&self) -> &[f64] {
        self.theta.as_slice()
    }
    /// The covariance P = W Wᵀ.
    pub fn covariance(&self) -> DMatrix<f64> {
        &self.w * self.w.transpose()
    }
    /// The square-root factor W.
    pub fn factor(&self) -> &DMatrix<f64> {
        &self.w
    }
    /// Forgetting factor λ.
    pub fn forgetting(&self) -> f64 {
        self.t.lambda
    }
    /// Initial covariance scale p0.
    pub fn p0(&self) -> f64 {
        self.t.p0
    }
    /// Measurement-noise variance r.
    pub fn noise_variance(&self) -> f64 {
        self.t.r
    }
    /// Back to θ = 0, P = p0·I.
    pub fn reset(&mut self) {
        let n = self.n();
        self.theta.fill(0.0);
        self.w = DMatrix::identity(n, n) * self.t.p0.sqrt();
        self.t.reset(n);
    }
}

/// Conventional (textbook) RLS: K = P a / (λ r + aᵀ P a), P ← (I − K aᵀ) P / λ.
/// Kept only to show, in the tests, what the square-root form avoids: this
/// update loses symmetry and positive semidefiniteness on ill-conditioned data.
#[derive(Debug, Clone)]
pub struct ConventionalRls<const N: usize> {
    theta: SVector<f64, N>,
    p: SMatrix<f64, N, N>,
    lambda: f64,
    r: f64,
}

impl<const N: usize> ConventionalRls<N> {
    /// θ = 0, P = p0·I.
    pub fn new(forgetting: f64, p0: f64, noise_variance: f64) -> Result<Self, RlsError> {
        check_settings(forgetting, p0, noise_variance)?;
        Ok(ConventionalRls {
            theta: SVector::zeros(),
            p: SMatrix::identity() * p0,
            lambda: forgetting,
            r: noise_variance,
        })
    }
    /// One measurement; returns the prior error.
    pub fn update(&mut self, a: &SVector<f64, N>, y: f64) -> f64 {
        let e = y - a.dot(&self.theta);
        let pa = self.p * a;
        let k = pa / (self.lambda * self.r + a.dot(&pa));
        self.theta += k * e;
        self.p = (SMatrix::<f64, N, N>::identity() - k * a.transpose()) * self.p / self.lambda;
        e
    }
    /// Current estimate θ.
    pub fn theta(&self) -> &SVector<f64, N> {
        &self.theta
    }
    /// The covariance as propagated (not re-symmetrised).
    pub fn covariance(&self) -> &SMatrix<f64, N, N> {
        &self.p
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    /// Weighted batch reference: P = (Σ λ^(N−k) a aᵀ/r + λ^N P0⁻¹)⁻¹,
    /// θ = P Σ λ^(N−k) a y / r (θ0 = 0), solved by nalgebra's Cholesky.
    fn batch(
        rows: &[[f64; 4]],
        y: &[f64],
        lambda: f64,
        p0: f64,
        r: f64,
    ) -> (SVector<f64, 4>, SMatrix<f64, 4, 4>) {
        let nn = rows.len() as i32;
        let mut info = SMatrix::<f64, 4, 4>::identity() * (lambda.powi(nn) / p0);
        let mut rhs = SVector::<f64, 4>::zeros();
        for (k, (row, &yk)) in rows.iter().zip(y).enumerate() {
            let a = SVector::<f64, 4>::from_row_slice(row);
            let wgt = lambda.powi(nn - 1 - k as i32) / r;
            info += a * a.transpose() * wgt;
            rhs += a * (yk * wgt);
        }
        let ch = info.cholesky().unwrap();
        (ch.solve(&rhs), ch.inverse())
    }

    fn lcg(seed: u64) -> impl FnMut() -> f64 {
        let mut s = seed;
        move || {
            s = s
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            ((s >> 11) as f64 / (1u64 << 53) as f64) - 0.5
        }
    }

    fn data(n: usize, seed: u64) -> (Vec<[f64; 4]>, Vec<f64>) {
        let mut rnd = lcg(seed);
        let truth = [4.48, 23.2, 35.01, 14.54];
        let rows: Vec<[f64; 4]> = (0..n).map(|_| [rnd(), rnd(), rnd(), rnd()]).collect();
        let y = rows
            .iter()
            .map(|r| r.iter().zip(truth).map(|(a, t)| a * t).sum::<f64>() + 0.01 * rnd())
            .collect();
        (rows, y)
    }

    fn rel(a: f64, b: f64) -> f64 {
        (a - b).abs() / b.abs().max(1e-300)
    }

    /// θ and P against the weighted batch solution with the prior, λ = 1 and λ < 1.
    /// Tolerance 1e-8 relative (θ) and 1e-6 relative to ‖P‖ (P): a few hundred
    /// updates of O(ε) rounding each, amplified by cond(P) ≲ 1e2.
    #[test]
    fn matches_weighted_batch() {
        for &(lambda, r) in &[(1.0, 1.0), (0.99, 1.0), (0.95, 0.3)] {
            let (rows, y) = data(400, 7);
            // The exact weighted LS, so no trace bound (its P rises above the prior in
            // directions the first samples leave unexcited).
            let mut rls = PotterRls::<4>::new(lambda, 1e6, r)
                .unwrap()
                .with_trace_bound(f64::INFINITY)
                .unwrap();
            for (row, &yk) in rows.iter().zip(&y) {
                rls.update(&SVector::from_row_slice(row), yk);
            }
            let (theta, p) = batch(&rows, &y, lambda, 1e6, r);
            for i in 0..4 {
                assert!(
                    rel(rls.theta()[i], theta[i]) < 1e-8,
                    "lambda {lambda}: theta[{i}]"
                );
            }
            let err = (rls.covariance() - p).abs().max() / p.abs().max();
            assert!(err < 1e-6, "lambda {lambda}: P rel err {err}");
        }
    }

    /// The dynamic version is the same algorithm: equal to the fixed one to 1e-12.
    #[test]
    fn dynamic_equals_fixed() {
        let (rows, y) = data(300, 11);
        let mut fixed = PotterRls::<4>::new(0.98, 1e4, 0.5).unwrap();
        let mut dynm = DynPotterRls::new(4, 0.98, 1e4, 0.5).unwrap();
        for (row, &yk) in rows.iter().zip(&y) {
            let e1 = fixed.update(&SVector::from_row_slice(row), yk);
            let e2 = dynm.update(row, yk).unwrap();
            assert!((e1 - e2).abs() <= 1e-12 * e1.abs().max(1.0));
        }
        for i in 0..4 {
            assert!(rel(dynm.theta()[i], fixed.theta()[i]) < 1e-12);
        }
    }

    fn is_psd_symmetric(p: &SMatrix<f64, 4, 4>) -> (bool, f64, f64) {
        let asym = (p - p.transpose()).abs().max() / p.abs().max();
        let sym = (p + p.transpose()) * 0.5;
        let min_eig = sym.symmetric_eigenvalues().min();
        (
            p.iter().all(|v| v.is_finite()) && asym < 1e-12 && min_eig >= -1e-12 * p.abs().max(),
            asym,
            min_eig,
        )
    }

    /// Ill-conditioned regressors (two columns collinear to 1e-7, one scaled by
    /// 1e-4), 10^5 updates, λ = 0.999, large p0: Potter's P stays finite,
    /// symmetric and PSD; the conventional update does not.
    #[test]
    fn ill_conditioned_potter_stays_psd_conventional_does_not() {
        let mut rnd = lcg(3);
        let mut potter = PotterRls::<4>::new(0.999, 1e8, 1.0).unwrap();
        let mut conv = ConventionalRls::<4>::new(0.999, 1e8, 1.0).unwrap();
        let mut conv_failed = false;
        for k in 0..100_000 {
            let x = rnd();
            let a = SVector::<f64, 4>::new(x, x + 1e-7 * rnd(), 1e-4 * rnd(), 1.0);
            let y = 2.0 * a[0] - a[1] + 3.0 * a[3];
            potter.update(&a, y);
            conv.update(&a, y);
            // Checked every 50 updates (eigenvalues are the cost of this test).
            if k % 50 != 49 {
                continue;
            }
            if !is_psd_symmetric(conv.covariance()).0 {
                conv_failed = true;
            }
            let (ok, asym, eig) = is_psd_symmetric(&potter.covariance());
            assert!(
                ok,
                "Potter lost symmetry/PSD after {k} updates: asym {asym}, min eig {eig}"
            );
        }
        assert!(
            conv_failed,
            "conventional RLS kept symmetry and PSD: the data is not hard enough"
        );
    }

    #[test]
    fn rejects_bad_settings() {
        assert!(PotterRls::<4>::new(0.0, 1.0, 1.0)
            .unwrap_err()
            .to_string()
            .starts_with("forgetting is 0"));
        assert!(PotterRls::<4>::new(1.5, 1.0, 1.0).is_err());
        assert!(PotterRls::<4>::new(1.0, -1.0, 1.0).is_err());
        assert!(DynPotterRls::new(0, 1.0, 1.0, 1.0)
            .unwrap_err()
            .to_string()
            .starts_with("n is 0"));
        let mut d = DynPotterRls::new(2, 1.0, 1.0, 1.0).unwrap();
        assert!(d.update(&[1.0], 1.0).is_err());
        assert!(d.fit(&[1.0, f64::NAN], &[1.0]).is_err());
        assert_eq!(d.theta(), &[0.0, 0.0]);
    }

    /// 1e6 updates at λ = 0.99 with a regressor that excites one direction only
    /// (the others unexcited): without a bound P's unexcited block grows as
    /// 0.99^-k and overflows after ~70 000 updates. With the trace bound P stays
    /// finite, PSD, trace ≤ n p0 (+ rounding 1e-9 relative), and the estimator
    /// still learns the excited parameter, then all four once excited.
    #[test]
    fn forgetting_windup_is_bounded_over_1e6_updates() {
        let p0 = 1e3;
        let mut rls = PotterRls::<4>::new(0.99, p0, 1.0).unwrap();
        let a = SVector::<f64, 4>::new(1.0, 0.0, 0.0, 0.0);
        for _ in 0..1_000_000 {
            rls.update(&a, 2.0);
        }
        let p = rls.covariance();
        let tr = p.trace();
        assert!(p.iter().all(|v| v.is_finite()), "P not finite");
        assert!(tr <= 4.0 * p0 * (1.0 + 1e-9), "trace {tr}");
        assert!(is_psd_symmetric(&p).0);
        // Noise-free y = 2: converges as p0/(1 + k p0) once forgetting is suspended.
        assert!((rls.theta()[0] - 2.0).abs() < 1e-6, "{:?}", rls.theta());
        assert_eq!(rls.skipped(), 0);
        let (rows, y) = data(2000, 5);
        for (row, &yk) in rows.iter().zip(&y) {
            rls.update(&SVector::from_row_slice(row), yk);
        }
        let truth = [4.48, 23.2, 35.01, 14.54];
        for (i, t) in truth.iter().enumerate() {
            assert!(
                rel(rls.theta()[i], *t) < 1e-2,
                "theta[{i}] = {}",
                rls.theta()[i]
            );
        }
    }

    /// |a| ≈ 1e40 (rescaled): the update equals the one on the plain data with
    /// r / 1e80 (the same least squares), to 1e-6 relative; and |a| = 1e200 (where
    /// fᵀf overflowed and θ, W went NaN) leaves θ and P finite.
    #[test]
    fn huge_regressors_are_rescaled_not_lost() {
        let (rows, y) = data(50, 9);
        let mut h = PotterRls::<4>::new(1.0, 1e6, 1.0).unwrap();
        for (row, &yk) in rows.iter().zip(&y) {
            h.update(&(SVector::from_row_slice(row) * 1e200), yk * 1e200);
        }
        assert!(h.theta().iter().all(|v| v.is_finite()));
        assert!(h.covariance().iter().all(|v| v.is_finite()));
        // r / 1e400 underflows to 0: exact data; P collapses, later samples are
        // counted skips rather than NaN.
        assert!(rel(h.theta()[0], 4.48) < 1e-2, "{:?}", h.theta());
        let big = 1e40;
        let mut a = PotterRls::<4>::new(1.0, 1e6, 1.0).unwrap();
        for (row, &yk) in rows.iter().zip(&y) {
            let e = a.update(&(SVector::from_row_slice(row) * big), yk * big);
            assert!(e.is_finite());
        }
        // Reference: plain data, r scaled down by big² (a big·a, y big·y, r are the
        // same problem as a, y, r / big²).
        let mut b = PotterRls::<4>::new(1.0, 1e6, 1.0 / (big * big)).unwrap();
        for (row, &yk) in rows.iter().zip(&y) {
            b.update(&SVector::from_row_slice(row), yk);
        }
        assert_eq!(a.skipped(), 0);
        for i in 0..4 {
            assert!(a.theta()[i].is_finite());
            assert!(rel(a.theta()[i], b.theta()[i]) < 1e-6, "theta[{i}]");
        }
        assert!(a.covariance().iter().all(|v| v.is_finite()));
    }

    /// An error y − aᵀθ at the edge of overflow cannot be used: skipped and counted,
    /// θ and W unchanged; p0 beyond 1e100 and absurd n are refused.
    #[test]
    fn overflowing_update_is_a_counted_skip_and_sizes_are_bounded() {
        let mut rls = PotterRls::<2>::new(1.0, 1e100, 1.0).unwrap();
        let a0 = SVector::<f64, 2>::new(1.0, 0.0);
        assert!(rls.update(&a0, f64::MAX).is_finite()); // θ₀ ≈ f64::MAX
        let before = (rls.theta().clone_owned(), rls.factor().clone_owned());
        let e = rls.update(&a0, -f64::MAX); // e = −MAX − θ₀ = −∞
        assert!(e.is_nan());
        assert_eq!(rls.skipped(), 1);
        assert_eq!(
            (rls.theta().clone_owned(), rls.factor().clone_owned()),
            before
        );
        assert!(rls.theta().iter().all(|v| v.is_finite()));
        // p0 = 1e100 still learns: two exact equations fix θ.
        let mut rls = PotterRls::<2>::new(1.0, 1e100, 1.0).unwrap();
        rls.update(&SVector::<f64, 2>::new(1.0, 1.0), 3.0);
        rls.update(&SVector::<f64, 2>::new(1.0, -1.0), 1.0);
        assert!((rls.theta()[0] - 2.0).abs() < 1e-6 && (rls.theta()[1] - 1.0).abs() < 1e-6);
        assert!(PotterRls::<2>::new(1.0, 1e300, 1.0)
            .unwrap_err()
            .to_string()
            .starts_with("p0 is 1000000000000000"));
        for n in [100_000usize, usize::MAX] {
            let e = DynPotterRls::new(n, 1.0, 1.0, 1.0).unwrap_err().to_string();
            assert!(e.contains("expected an integer in 1..=1024"), "{e}");
        }
    }

    proptest! {
        /// For any data and λ, Potter's P equals the batch inverse (rel. 1e-6 of ‖P‖)
        /// and stays exactly symmetric-PSD.
        #[test]
        fn prop_covariance_is_batch_inverse(seed in 0u64..10_000, lambda in 0.9f64..=1.0, n in 5usize..60) {
            let (rows, y) = data(n, seed);
            let mut rls = PotterRls::<4>::new(lambda, 100.0, 1.0)
                .unwrap()
                .with_trace_bound(f64::INFINITY)
                .unwrap();
            for (row, &yk) in rows.iter().zip(&y) {
                rls.update(&SVector::from_row_slice(row), yk);
            }
            let (_, p) = batch(&rows, &y, lambda, 100.0, 1.0);
            let err = (rls.covariance() - p).abs().max() / p.abs().max();
            prop_assert!(err < 1e-6, "err {}", err);
            prop_assert!(is_psd_symmetric(&rls.covariance()).0);
        }
    }
}
