//! The discrete state-space controller run at 1 kHz:
//!
//! x[k+1] = A x[k] + B y[k],   u[k] = sat(C x[k] + D y[k]).
//!
//! Storage: the state and the input share one buffer `z = [x; y]`. `[A B]` is
//! cut into blocks of [`RB`] rows (the last zero-padded), each stored
//! column-major, so the state update of a block is a sum of short axpy's
//! `acc += col_j · z_j` over fixed-size arrays the compiler keeps in vector
//! registers; two accumulators (even and odd columns) halve the dependency
//! chain. A row-wise dot product would need a horizontal sum per row, and a
//! plain column axpy over the whole state is bound by store-to-load latency. `[C D]` is row-major (m ≤ 16
//! short dot products). On x86-64 the kernel is compiled twice, for the
//! baseline and for AVX2+FMA, and the second is chosen at run time when the CPU
//! has it. Plain slices with this layout beat nalgebra's `gemv` at every order
//! of `benches/controller.rs` (measured in the same run; see the README table).
//! Everything is allocated in [`Controller::new`]; [`Controller::step`]
//! allocates nothing.
//!
//! # Anti-windup
//! When the voltage applied differs from the command (the file's limits, the
//! runtime's tighter u_max, the slew limit), [`Controller::condition`] moves the
//! state to what it would be had the controller produced the applied voltage:
//! Hanus conditioning (R. Hanus, M. Kinnaert, J.-L. Henrotte, "Conditioning
//! technique, a general anti-windup and bumpless transfer method", Automatica
//! 23(6), 1987). The measurement is replaced by the "realisable" one
//! y_r = y + D⁺ (u_applied − u), so that C x + D y_r = u_applied, and the state
//! advances with it: x⁺ = A x + B y_r = (A x + B y) + L (u_applied − u), L = B D⁺
//! (D⁺ = Dᵀ (D Dᵀ)⁻¹, a right inverse). While saturated the controller then runs
//! as x⁺ = (A − L C) x + L u_applied (+ (B − L D) y), so Hanus is used only when
//! D has full row rank and A − L C is Schur stable (the controller's zeros, for
//! p = m). Otherwise (a strictly proper or non-minimum-phase controller, and
//! Tustin's zeros at z = −1 of a strictly proper continuous design, which sit on
//! the unit circle) the fallback is conditional integration: on a clamped sample
//! the state update is dropped when it would push C x further past the limit,
//! kept when it brings it back. Either way nothing is allocated per step.

use crate::format::{ControllerFile, StateSpaceMatrices};
use thiserror::Error;

/// Errors from stepping a controller.
#[derive(Debug, Error, PartialEq)]
pub enum ControllerError {
    /// The measurement vector has the wrong length.
    #[error("y has length {got}; expected {expected} (the controller's input count)")]
    InputLength {
        /// Length given.
        got: usize,
        /// Length required.
        expected: usize,
    },
    /// The applied-output vector has the wrong length.
    #[error("u_applied has length {got}; expected {expected} (the controller's output count)")]
    OutputLength {
        /// Length given.
        got: usize,
        /// Length required.
        expected: usize,
    },
    /// A state vector has the wrong length, or a non-finite entry.
    #[error("x has length {got} or a non-finite entry; expected {expected} finite values (the controller's order)")]
    StateLength {
        /// Length given.
        got: usize,
        /// Length required.
        expected: usize,
    },
}

/// How [`Controller::condition`] keeps the state consistent with the applied output.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum AntiWindup {
    /// Hanus conditioning, x⁺ += B D⁺ (u_applied − u).
    Hanus,
    /// Conditional integration (D without full row rank, or A − B D⁺ C not Schur
    /// stable): on a clamped sample the state update is dropped if it would move
    /// C x further beyond the limit.
    Freeze,
    /// A static gain (no state to condition).
    None,
}

impl AntiWindup {
    /// Short stable name (reports).
    pub fn name(self) -> &'static str {
        match self {
            AntiWindup::Hanus => "hanus",
            AntiWindup::Freeze => "freeze",
            AntiWindup::None => "none",
        }
    }
}

/// A discrete state-space controller with output saturation and a fault counter.
#[derive(Debug, Clone)]
pub struct Controller {
    n: usize,
    p: usize,
    m: usize,
    dt: f64,
    /// `[A B]` in row blocks of `RB`: `ab_blocks[(b * w + j) * RB + k] = [A B][b RB + k][j]`.
    ab_blocks: Vec<f64>,
    /// `[C D]`, m rows of n + p, row-major.
    cd: Vec<f64>,
    /// `[x; y]`, length n + p.
    z: Vec<f64>,
    /// Next state, length n rounded up to a multiple of `RB`.
    x_next: Vec<f64>,
    /// Last output (held on a fault), length m.
    u: Vec<f64>,
    /// Last output before the file's limits (C x + D y), length m.
    u_raw: Vec<f64>,
    u_min: Vec<f64>,
    u_max: Vec<f64>,
    faults: u64,
    fault_latched: bool,
    anti_windup: AntiWindup,
    /// Hanus gain L = B D⁺, n × m column-major (empty unless `Hanus`).
    aw_gain: Vec<f64>,
    /// State before the last step (filled only for `Freeze`), length n.
    x_prev: Vec<f64>,
    /// The last step ran and its outputs can be conditioned.
    conditionable: bool,
    /// Use the AVX2+FMA build of the kernel (detected once in `new`; off when
    /// [`KERNEL_ENV`] is `baseline`).
    simd: bool,
}

impl Controller {
    /// Builds a controller from discrete matrices, period `dt` (s) and optional
    /// per-output saturation limits (`None` = unbounded on that side).
    pub fn new(ss: &StateSpaceMatrices, dt: f64, limits: &[(Option<f64>, Option<f64>)]) -> Self {
        let (n, p, m) = (ss.order(), ss.inputs(), ss.outputs());
        let w = n + p;
        let blocks = n.div_ceil(RB);
        let entry = |i: usize, j: usize| match (i < n, j < n) {
            (false, _) => 0.0,
            (true, true) => ss.a.data[i * n + j],
            (true, false) => ss.b.data[i * p + (j - n)],
        };
        let mut ab_blocks = Vec::with_capacity(blocks * w * RB);
        for b in 0..blocks {
            for j in 0..w {
                ab_blocks.extend((0..RB).map(|k| entry(b * RB + k, j)));
            }
        }
        let mut cd = Vec::with_capacity(m * w);
        for i in 0..m {
            cd.extend_from_slice(&ss.c.data[i * n..(i + 1) * n]);
            cd.extend_from_slice(&ss.d.data[i * p..(i + 1) * p]);
        }
        let lim = |i: usize| limits.get(i).copied().unwrap_or((None, None));
        let (anti_windup, aw_gain) = hanus_gain(ss);
        Controller {
            n,
            p,
            m,
            dt,
            ab_blocks,
            cd,
            z: vec![0.0; w],
            x_next: vec![0.0; blocks * RB],
            u: vec![0.0; m],
            u_raw: vec![0.0; m],
            u_min: (0..m)
                .map(|i| lim(i).0.unwrap_or(f64::NEG_INFINITY))
                .collect(),
            u_max: (0..m).map(|i| lim(i).1.unwrap_or(f64::INFINITY)).collect(),
            faults: 0,
            fault_latched: false,
            x_prev: vec![
                0.0;
                if anti_windup == AntiWindup::Freeze {
                    n
                } else {
                    0
                }
            ],
            anti_windup,
            aw_gain,
            conditionable: false,
            simd: simd_available(),
        }
    }

    /// Builds the controller a file describes, with the file's output limits.
    pub fn from_file(file: &ControllerFile) -> Self {
        let limits: Vec<_> = file.outputs.iter().map(|c| (c.min, c.max)).collect();
        Self::new(&file.discrete, file.dt, &limits)
    }

    /// Controller order n.
    pub fn order(&self) -> usize {
        self.n
    }
    /// Number of inputs p (measurements).
    pub fn inputs(&self) -> usize {
        self.p
    }
    /// Number of outputs m (commands).
    pub fn outputs(&self) -> usize {
        self.m
    }
    /// Sample period, s.
    pub fn dt(&self) -> f64 {
        self.dt
    }
    /// Number of steps that received a non-finite input or produced a non-finite
    /// output or state (the last good output was held).
    pub fn faults(&self) -> u64 {
        self.faults
    }
    /// The anti-windup in use (see the module documentation).
    pub fn anti_windup(&self) -> AntiWindup {
        self.anti_windup
    }
    /// The last output before the file's limits, C x + D y.
    pub fn raw_output(&self) -> &[f64] {
        &self.u_raw
    }
    /// True once any step faulted (cleared by [`reset`](Self::reset)).
    pub fn fault_latched(&self) -> bool {
        self.fault_latched
    }
    /// The current state x[k].
    pub fn state(&self) -> &[f64] {
        &self.z[..self.n]
    }
    /// The last output u.
    pub fn output(&self) -> &[f64] {
        &self.u
    }

    /// The output equations' rows: row i is [C_i D_i] (n + p entries), m rows, row-major.
    pub fn output_rows(&self) -> &[f64] {
        &self.cd
    }

    /// Sets the state x[k] (length n, finite): a scheduled bank's switch puts the
    /// incoming controller's state where its output continues the outgoing one's
    /// (`arm_loop::schedule`). The next [`step`](Self::step) starts from it.
    pub fn set_state(&mut self, x: &[f64]) -> Result<(), ControllerError> {
        if x.len() != self.n || !x.iter().all(|v| v.is_finite()) {
            return Err(ControllerError::StateLength {
                got: x.len(),
                expected: self.n,
            });
        }
        self.z[..self.n].copy_from_slice(x);
        self.conditionable = false;
        Ok(())
    }

    /// Zero state, zero output, faults cleared.
    pub fn reset(&mut self) {
        self.z.fill(0.0);
        self.u.fill(0.0);
        self.u_raw.fill(0.0);
        self.faults = 0;
        self.fault_latched = false;
        self.conditionable = false;
    }

    /// Reads every matrix and vector a [`step`](Self::step) reads and returns their
    /// sum (meaningless: it is for `std::hint::black_box`), so that a real-time loop
    /// can bring them into cache before its deadline (`arm_loop`'s warm-up).
    pub fn touch(&self) -> f64 {
        let mats = self.ab_blocks.iter().chain(&self.cd).chain(&self.z);
        mats.chain(&self.u_min).chain(&self.u_max).sum()
    }

    /// One sample: returns u[k] and advances the state.
    ///
    /// A non-finite entry in `y`, or a step whose output would be non-finite
    /// (overflow of a diverging controller), leaves the state untouched, holds
    /// the last good output, latches the fault flag and counts the fault, so a
    /// NaN can never reach the motor. (A state that overflowed in the previous
    /// step makes this step's output non-finite: from then on every step faults
    /// and holds until [`reset`](Self::reset).)
    #[inline]
    pub fn step(&mut self, y: &[f64]) -> Result<&[f64], ControllerError> {
        if y.len() != self.p {
            return Err(ControllerError::InputLength {
                got: y.len(),
                expected: self.p,
            });
        }
        self.conditionable = false;
        if !y.iter().all(|v| v.is_finite()) {
            return Ok(self.fault());
        }
        let n = self.n;
        self.z[n..].copy_from_slice(y);
        let (ab, cd, z) = (&self.ab_blocks, &self.cd, &self.z);
        let (x_next, u) = (&mut self.x_next, &mut self.u);
        #[cfg(target_arch = "x86_64")]
        if self.simd {
            // SAFETY: `simd` is true only when the CPU reports AVX2 and FMA.
            unsafe { kernel_avx2(ab, cd, z, x_next, u) }
        } else {
            kernel::<false>(ab, cd, z, x_next, u);
        }
        #[cfg(not(target_arch = "x86_64"))]
        kernel::<false>(ab, cd, z, x_next, u);
        // Only u is checked (a check of x_next costs as much as the rest of the step
        // at order 12): a non-finite state shows in the next u = C x + D y anyway,
        // since ∞·0 and NaN·c are NaN. That step then faults and holds, and so does
        // every later one (the state stays as it was): latched until `reset`.
        if !self.u.iter().all(|v| v.is_finite()) {
            // The kernel wrote u: put back the last good (clamped) output.
            self.u.copy_from_slice(&self.u_raw);
            for (ui, (lo, hi)) in self.u.iter_mut().zip(self.u_min.iter().zip(&self.u_max)) {
                *ui = ui.clamp(*lo, *hi);
            }
            return Ok(self.fault());
        }
        self.u_raw.copy_from_slice(&self.u);
        for (ui, (lo, hi)) in self.u.iter_mut().zip(self.u_min.iter().zip(&self.u_max)) {
            *ui = ui.clamp(*lo, *hi);
        }
        if self.anti_windup == AntiWindup::Freeze {
            self.x_prev.copy_from_slice(&self.z[..n]);
        }
        self.z[..n].copy_from_slice(&self.x_next[..n]);
        self.conditionable = true;
        Ok(&self.u)
    }

    fn fault(&mut self) -> &[f64] {
        self.faults += 1;
        self.fault_latched = true;
        &self.u
    }

    /// Anti-windup: tells the controller the output actually applied after its
    /// last [`step`](Self::step) (after every clamp and slew limit downstream) and
    /// conditions the state on it (Hanus, or the conditional-integration fallback;
    /// see the module documentation). A no-op when the applied output equals the
    /// unclamped command, after a faulted step, or with a non-finite `u_applied`.
    #[inline]
    pub fn condition(&mut self, u_applied: &[f64]) -> Result<(), ControllerError> {
        if u_applied.len() != self.m {
            return Err(ControllerError::OutputLength {
                got: u_applied.len(),
                expected: self.m,
            });
        }
        if !self.conditionable || !u_applied.iter().all(|v| v.is_finite()) {
            return Ok(());
        }
        self.conditionable = false;
        let n = self.n;
        match self.anti_windup {
            AntiWindup::None => {}
            AntiWindup::Hanus => {
                for (j, (ua, ur)) in u_applied.iter().zip(&self.u_raw).enumerate() {
                    let d = ua - ur;
                    if d != 0.0 {
                        let col = &self.aw_gain[j * n..(j + 1) * n];
                        for (x, l) in self.z[..n].iter_mut().zip(col) {
                            *x += l * d;
                        }
                    }
                }
            }
            AntiWindup::Freeze => {
                // Conditional integration: on a clamped sample keep the new state only
                // if it moves every clamped output's C x back toward its limit (so the
                // state never winds further out, and is never stuck outside either).
                let w = n + self.p;
                let mut keep = true;
                for (j, (ua, ur)) in u_applied.iter().zip(&self.u_raw).enumerate() {
                    let out = ur - ua; // > 0: clamped from above
                    if out != 0.0 {
                        let c = &self.cd[j * w..j * w + n];
                        let new: f64 = c.iter().zip(&self.z[..n]).map(|(a, b)| a * b).sum();
                        let old: f64 = c.iter().zip(&self.x_prev).map(|(a, b)| a * b).sum();
                        if (new - old) * out > 0.0 {
                            keep = false;
                        }
                    }
                }
                if !keep {
                    self.z[..n].copy_from_slice(&self.x_prev);
                }
            }
        }
        Ok(())
    }

    /// Runs a batch: `ys` holds N samples of p inputs row-major, `us` receives
    /// N samples of m outputs row-major.
    pub fn run(&mut self, ys: &[f64], us: &mut [f64]) -> Result<(), ControllerError> {
        let (p, m) = (self.p, self.m);
        if p == 0 || ys.len() % p != 0 {
            return Err(ControllerError::InputLength {
                got: ys.len(),
                expected: p,
            });
        }
        let samples = ys.len() / p;
        if us.len() != samples * m {
            return Err(ControllerError::InputLength {
                got: us.len() / m.max(1),
                expected: samples,
            });
        }
        for (y, u) in ys.chunks_exact(p).zip(us.chunks_exact_mut(m)) {
            u.copy_from_slice(self.step(y)?);
        }
        Ok(())
    }
}

/// Chooses the anti-windup and computes Hanus's L = B D⁺ (n × m, column-major).
/// Runs once at construction (eigenvalues of an n × n matrix: fine off the hot path).
fn hanus_gain(ss: &StateSpaceMatrices) -> (AntiWindup, Vec<f64>) {
    use nalgebra::DMatrix;
    let (n, p, m) = (ss.order(), ss.inputs(), ss.outputs());
    if n == 0 {
        return (AntiWindup::None, Vec::new());
    }
    let a = DMatrix::from_row_slice(n, n, &ss.a.data);
    let b = DMatrix::from_row_slice(n, p, &ss.b.data);
    let c = DMatrix::from_row_slice(m, n, &ss.c.data);
    let d = DMatrix::from_row_slice(m, p, &ss.d.data);
    if m == 0 || m > p {
        return (AntiWindup::Freeze, Vec::new());
    }
    // D⁺ = Dᵀ (D Dᵀ)⁻¹ needs D of full row rank: its smallest singular value must be
    // well above rounding of ‖D‖ (else L is rounding noise amplified).
    // Bounded iterations everywhere here: nalgebra's plain `svd`/`complex_eigenvalues`
    // iterate until convergence, and a 69-state D-K controller (α 0.2, 0-100 kN/m) never
    // converged: the loader hung. Non-convergence means "no Hanus", not a hang.
    let Some(svd) = d.clone().try_svd(false, false, f64::EPSILON, 10_000) else {
        return (AntiWindup::Freeze, Vec::new());
    };
    let sv = svd.singular_values;
    let (smax, smin) = (sv.max(), sv.min());
    let full_rank = smin > 1e-9 * smax.max(f64::MIN_POSITIVE);
    if !full_rank || smax == 0.0 {
        return (AntiWindup::Freeze, Vec::new());
    }
    let Some(ddt_inv) = (&d * d.transpose()).try_inverse() else {
        return (AntiWindup::Freeze, Vec::new());
    };
    let l = &b * d.transpose() * ddt_inv;
    let acl = &a - &l * &c;
    let Some(schur) = nalgebra::linalg::Schur::try_new(acl, f64::EPSILON, 100 * n.max(10)) else {
        return (AntiWindup::Freeze, Vec::new());
    };
    let rho = schur
        .complex_eigenvalues()
        .iter()
        .map(|z| z.norm())
        .fold(0.0, f64::max);
    // Strictly inside the unit circle with a margin for rounding: a conditioned
    // controller on the circle would hold its windup forever.
    let stable = rho < 1.0 - 1e-9; // false for NaN too
    if !stable || l.iter().any(|v| !v.is_finite()) {
        return (AntiWindup::Freeze, Vec::new());
    }
    // nalgebra is column-major: L's columns are contiguous, as `condition` reads them.
    (AntiWindup::Hanus, l.as_slice().to_vec())
}

/// The environment variable that keeps every controller on the plain kernel (no fused
/// multiply-adds) when it is `baseline`: a fused multiply-add rounds once where `c + a*b`
/// rounds twice, so an AVX2+FMA CPU and one without would step the same controller to
/// different last bits. `extender.reproducible` sets it with its other pins.
pub const KERNEL_ENV: &str = "EXTENDER_RUNTIME_KERNEL";

/// Whether [`KERNEL_ENV`] asks for the plain kernel.
#[cfg_attr(not(target_arch = "x86_64"), allow(dead_code))]
fn baseline_requested() -> bool {
    std::env::var_os(KERNEL_ENV).is_some_and(|v| v == "baseline")
}

fn simd_available() -> bool {
    #[cfg(target_arch = "x86_64")]
    {
        !baseline_requested()
            && std::arch::is_x86_feature_detected!("avx2")
            && std::arch::is_x86_feature_detected!("fma")
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        false
    }
}

/// Rows per block of the state update: two AVX vectors of f64.
const RB: usize = 8;

#[inline(always)]
fn madd<const FMA: bool>(a: f64, b: f64, c: f64) -> f64 {
    if FMA {
        a.mul_add(b, c)
    } else {
        c + a * b
    }
}

/// `x_next = [A B] z` (blocked axpy's) and `u = [C D] z` (row dots).
/// `FMA` selects fused multiply-adds, which are only fast where the CPU has them.
#[inline(always)]
fn kernel<const FMA: bool>(
    ab_blocks: &[f64],
    cd: &[f64],
    z: &[f64],
    x_next: &mut [f64],
    u: &mut [f64],
) {
    let w = z.len();
    for (xb, block) in x_next
        .chunks_exact_mut(RB)
        .zip(ab_blocks.chunks_exact(w * RB))
    {
        let mut even = [0.0f64; RB];
        let mut odd = [0.0f64; RB];
        let mut pairs = block.chunks_exact(2 * RB);
        for (cols, zj) in (&mut pairs).zip(z.chunks_exact(2)) {
            let (c0, c1) = cols.split_at(RB);
            for k in 0..RB {
                even[k] = madd::<FMA>(c0[k], zj[0], even[k]);
                odd[k] = madd::<FMA>(c1[k], zj[1], odd[k]);
            }
        }
        if let (Some(&zl), last) = (z.get(w - 1), pairs.remainder()) {
            if last.len() == RB {
                for k in 0..RB {
                    even[k] = madd::<FMA>(last[k], zl, even[k]);
                }
            }
        }
        for k in 0..RB {
            xb[k] = even[k] + odd[k];
        }
    }
    for (ui, row) in u.iter_mut().zip(cd.chunks_exact(w)) {
        *ui = dot::<FMA>(row, z);
    }
}

/// The same kernel compiled for AVX2+FMA.
///
/// # Safety
/// The CPU must support AVX2 and FMA.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn kernel_avx2(ab_blocks: &[f64], cd: &[f64], z: &[f64], x_next: &mut [f64], u: &mut [f64]) {
    kernel::<true>(ab_blocks, cd, z, x_next, u);
}

/// Dot product in four independent accumulators, so several multiply-adds are
/// in flight at once (a single running sum is latency-bound).
#[inline(always)]
fn dot<const FMA: bool>(a: &[f64], b: &[f64]) -> f64 {
    let mut acc = [0.0f64; 4];
    let (a4, a_rest) = a.split_at(a.len() - a.len() % 4);
    let (b4, b_rest) = b.split_at(a4.len());
    for (x, y) in a4.chunks_exact(4).zip(b4.chunks_exact(4)) {
        for k in 0..4 {
            acc[k] = madd::<FMA>(x[k], y[k], acc[k]);
        }
    }
    let mut s = (acc[0] + acc[1]) + (acc[2] + acc[3]);
    for (x, y) in a_rest.iter().zip(b_rest) {
        s += x * y;
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::format::Matrix;

    fn mat(rows: usize, cols: usize, data: &[f64]) -> Matrix {
        Matrix {
            rows,
            cols,
            data: data.to_vec(),
        }
    }

    fn first_order() -> Controller {
        // x+ = 0.5 x + y, u = x + 2 y
        let ss = StateSpaceMatrices {
            a: mat(1, 1, &[0.5]),
            b: mat(1, 1, &[1.0]),
            c: mat(1, 1, &[1.0]),
            d: mat(1, 1, &[2.0]),
        };
        Controller::new(&ss, 1e-3, &[(Some(-3.0), Some(3.0))])
    }

    #[test]
    fn steps_by_hand() {
        let mut k = first_order();
        assert_eq!(k.step(&[1.0]).unwrap(), &[2.0]); // x=0 -> u=2, x=1
        assert_eq!(k.step(&[0.0]).unwrap(), &[1.0]); // u=1, x=0.5
        assert_eq!(k.step(&[1.0]).unwrap(), &[2.5]); // u=0.5+2, x=1.25
        assert_eq!(k.step(&[1.0]).unwrap(), &[3.0]); // 1.25+2 saturates at 3
    }

    #[test]
    fn nan_holds_last_output_and_counts() {
        let mut k = first_order();
        k.step(&[1.0]).unwrap();
        let x = k.state().to_vec();
        assert_eq!(k.step(&[f64::NAN]).unwrap(), &[2.0]);
        assert_eq!(k.state(), &x[..]);
        assert_eq!(k.faults(), 1);
        assert!(k.fault_latched());
        k.reset();
        assert_eq!(k.faults(), 0);
        assert_eq!(k.state(), &[0.0]);
    }

    #[test]
    fn wrong_length_is_an_error() {
        let mut k = first_order();
        assert_eq!(
            k.step(&[1.0, 2.0]).unwrap_err(),
            ControllerError::InputLength {
                got: 2,
                expected: 1
            }
        );
    }

    #[test]
    fn dot_matches_naive_for_all_remainders() {
        for len in 0..11 {
            let a: Vec<f64> = (0..len).map(|i| i as f64 + 0.5).collect();
            let b: Vec<f64> = (0..len).map(|i| 1.0 / (i as f64 + 1.0)).collect();
            let naive: f64 = a.iter().zip(&b).map(|(x, y)| x * y).sum();
            assert!((dot::<false>(&a, &b) - naive).abs() <= 1e-12 * naive.abs().max(1.0));
            assert!((dot::<true>(&a, &b) - naive).abs() <= 1e-12 * naive.abs().max(1.0));
        }
    }

    fn ss1(a: f64, b: f64, c: f64, d: f64) -> StateSpaceMatrices {
        StateSpaceMatrices {
            a: mat(1, 1, &[a]),
            b: mat(1, 1, &[b]),
            c: mat(1, 1, &[c]),
            d: mat(1, 1, &[d]),
        }
    }

    /// Hanus: after conditioning, the state is exactly A x + B y_r with the
    /// realisable y_r = y + (u_applied − u)/D, i.e. the state the controller would
    /// have had if it had produced u_applied (by hand, first-order controller).
    #[test]
    fn hanus_state_is_the_realisable_one() {
        let mut k = first_order(); // x+ = 0.5 x + y, u = x + 2 y; A − B C/D = 0 (stable)
        assert_eq!(k.anti_windup(), AntiWindup::Hanus);
        k.step(&[1.0]).unwrap(); // u = 2, x = 1
        let u = k.step(&[1.0]).unwrap()[0]; // u = 1 + 2 = 3, x = 0.5 + 1 = 1.5
        assert_eq!((u, k.raw_output()[0], k.state()[0]), (3.0, 3.0, 1.5));
        k.condition(&[1.0]).unwrap(); // applied 1 V: y_r = 1 + (1 − 3)/2 = 0
        assert_eq!(k.state()[0], 0.5 * 1.0 + 0.0); // A x_prev + B y_r
                                                   // Idempotent: a second call (no new step) changes nothing.
        k.condition(&[0.0]).unwrap();
        assert_eq!(k.state()[0], 0.5);
        assert!(k.condition(&[0.0, 1.0]).is_err());
    }

    /// A PI (integrator x+ = x + y, u = x + y) held against a 1 V clamp for 1000
    /// samples: without conditioning the state winds up to ~1000 and the output
    /// stays saturated for ~1000 samples after the error reverses; with Hanus it
    /// leaves saturation in the first sample the unclamped law asks for less.
    #[test]
    fn integrator_windup_is_removed() {
        let pi = ss1(1.0, 1.0, 1.0, 1.0);
        let run = |condition: bool| {
            let mut k = Controller::new(&pi, 1e-3, &[]);
            let clamp = |u: f64| u.clamp(-1.0, 1.0);
            for _ in 0..1000 {
                let u = k.step(&[1.0]).unwrap()[0];
                if condition {
                    k.condition(&[clamp(u)]).unwrap();
                }
            }
            (0..5000)
                .position(|_| {
                    let u = k.step(&[-0.1]).unwrap()[0];
                    if condition {
                        k.condition(&[clamp(u)]).unwrap();
                    }
                    u.abs() < 1.0
                })
                .unwrap_or(usize::MAX)
        };
        let wound = run(false);
        let cond = run(true);
        assert!(wound > 900, "without anti-windup: {wound} samples");
        assert!(cond <= 10, "with Hanus: {cond} samples");
    }

    /// D = 0 (strictly proper) has no D⁺: conditional integration holds the state
    /// on a clamped sample and lets it move otherwise.
    #[test]
    fn strictly_proper_falls_back_to_freeze() {
        let mut k = Controller::new(&ss1(1.0, 1.0, 1.0, 0.0), 1e-3, &[]);
        assert_eq!(k.anti_windup(), AntiWindup::Freeze);
        k.step(&[2.0]).unwrap();
        k.condition(&[0.0]).unwrap(); // raw 0 = applied 0: not clamped
        assert_eq!(k.state(), &[2.0]);
        let u = k.step(&[2.0]).unwrap()[0]; // u = 2, x → 4
        assert_eq!(u, 2.0);
        k.condition(&[1.0]).unwrap(); // clamped from above, C x would grow: held at 2
        assert_eq!(k.state(), &[2.0]);
        k.step(&[-1.0]).unwrap(); // u = 2 still clamped, but x → 1 brings C x back
        k.condition(&[1.0]).unwrap();
        assert_eq!(k.state(), &[1.0]);
        // Non-minimum-phase: x+ = 0.5 x + y, u = 3 x + y → A − B C/D = −2.5: freeze.
        let k = Controller::new(&ss1(0.5, 1.0, 3.0, 1.0), 1e-3, &[]);
        assert_eq!(k.anti_windup(), AntiWindup::Freeze);
    }

    /// Large but finite states are not faults (a plain sum of them would overflow).
    #[test]
    fn large_finite_state_is_not_a_fault() {
        let mut k = Controller::new(&ss1(0.0, 1e300, 1e-300, 0.0), 1e-3, &[]);
        let mut k2 = Controller::new(
            &StateSpaceMatrices {
                a: mat(2, 2, &[0.0; 4]),
                b: mat(2, 1, &[1.5e308, 1.5e308]),
                c: mat(1, 2, &[0.0, 0.0]),
                d: mat(1, 1, &[0.0]),
            },
            1e-3,
            &[],
        );
        k.step(&[1.0]).unwrap();
        k2.step(&[1.0]).unwrap();
        assert_eq!((k.faults(), k2.faults()), (0, 0));
    }

    /// A diverging controller (x+ = 1e200 x + y) overflows: from the first
    /// non-finite output on, every step counts a fault and holds the last good
    /// output; `reset` clears it.
    #[test]
    fn nonfinite_output_or_state_holds_and_counts() {
        let mut k = Controller::new(&ss1(1e200, 1.0, 1.0, 0.0), 1e-3, &[]);
        let outs: Vec<f64> = (0..6).map(|_| k.step(&[1e200]).unwrap()[0]).collect();
        assert!(outs.iter().all(|u| u.is_finite()), "{outs:?}");
        // x1 = 1e200, x2 = 1e200·1e200 + 1e200 = ∞: u2 = ∞ is the first fault.
        assert_eq!(outs[..2], [0.0, 1e200]);
        assert!(outs[2..].iter().all(|&u| u == 1e200), "held: {outs:?}");
        assert_eq!(k.faults(), 4);
        k.reset();
        assert_eq!((k.faults(), k.step(&[1.0]).unwrap()[0]), (0, 0.0));
    }
}
