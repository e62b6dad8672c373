//! Sensorless external-force estimation (paper Sec. 3, Eqs. 3-8 and 13).
//!
//! What it is for: from the motor voltage u and the encoder angle q alone,
//! (a) build the filtered regressors of Eq. 4 for identifying X = [J D Mg C]ᵀ,
//! and (b) estimate the external force F̂_ex = E u* − A* X̂ (Eq. 5) at 1 kHz with
//! the static-friction dead zone while the link is at rest (Eqs. 7-8).
//!
//! # Filters (Eq. 4, Eq. 13)
//! Every signal goes once through the same fourth-order low-pass
//! E_f(s) = 1/(s/ω_c + 1)⁴ (ω_c = 50 rad/s in the paper). It is realised as a
//! chain of four first-order lags, x₁' = ω_c(w − x₁), x_i' = ω_c(x_{i−1} − x_i),
//! whose outputs give E_f w = x₄, s E_f w = ω_c(x₃ − x₄) and
//! s² E_f w = ω_c²(x₂ − 2x₃ + x₄) exactly (E_f has relative degree 4), so
//! q̈* = s²E_f q, q̇* = s E_f q, (sin q)* and sω* come from one filter each and
//! no signal is differentiated numerically.
//!
//! Discretisation: **exact**, by the matrix exponential (nalgebra `exp`), with
//! the hold that each signal really has between samples. The voltage u comes
//! from a D/A converter and is piecewise constant, so u's chain uses zero-order
//! hold: E u*(t_k) is then exactly E_f applied to the applied voltage. The
//! angle is a smooth signal, so the q-derived chains use first-order (triangle)
//! hold, exact for a piecewise-linear input (error O((ω h)²/12), 8e-4 at
//! 100 rad/s and 1 kHz, and no phase error). Using ZOH for q as well would delay
//! A* by half a sample against E u*; at 100 rad/s that phase error (0.05 rad)
//! times J ω² is as large as the damping term D ω and biases D. Tustin has the
//! same O(h²) accuracy but warps frequency and is not exact for the held u.
//!
//! # Velocity for sω (Eq. 6)
//! sω must switch when the true q̇ changes sign; the filtered q̇* lags by about
//! 4/ω_c = 80 ms, far more than the regressor column it switches. So sω uses a
//! **centred** difference v_k = (q_{k+L} − q_{k−L}) / (2 L h), which has no delay
//! at t_k. Online this needs L samples of look-ahead, so the estimator processes
//! sample k − L when sample k arrives: F̂ is L h late (2 ms by default), in
//! exchange for a sω aligned with its column. The band δ (rad/s) must exceed
//! the difference's quantisation, (counts resolution) / (2 L h).
//!
//! # Dead zone (Eqs. 7-8), derived from Eq. 2
//! The paper's Eqs. 7-8 carry signs inconsistent with Eq. 2. From Eq. 2 at rest
//! (q̇ = q̈ = 0, friction static): E u = Mg sin q + F_s + F_ex with
//! |F_s| ≤ F_s^max. With F_m = E u − Mg sin q (the force gravity leaves
//! unexplained), F_ex = F_m − F_s ∈ [F_m − F_s^max, F_m + F_s^max]. Filtered,
//! the residual of Eq. 5 while sω = 0 is F_ex* + F_s* with |F_s*| ≤ F_s^max
//! (E_f has unit DC gain and a positive impulse response), and it tends to
//! F_m as q̈*, q̇* decay; so the dead zone acts on that residual:
//! - [`DeadZone::Paper`] (Eq. 8 with signs from Eq. 2): F̂ = F_m if
//!   |F_m| > F_s^max, else 0;
//! - [`DeadZone::Continuous`]: the smallest force consistent with rest,
//!   F̂ = F_m − F_s^max sgn F_m if |F_m| > F_s^max, else 0.
//!
//! # Identification samples
//! While the link sticks, Eq. 3 does not hold (static friction is not C sω);
//! through the filter that error persists for a while. [`link_regressors`]
//! marks a sample usable only when the filtered indicator of rest (runs of
//! sω = 0 longer than `min_rest` samples, and "unknown" before the record starts)
//! is below `rest_tolerance`. Brief passes of |q̇| < δ while moving are not rest:
//! their error is a short ±C doublet whose filtered effect is negligible.

use crate::plant::PlantError;
use nalgebra::{SMatrix, SVector};

type V4 = SVector<f64, 4>;
type M4 = SMatrix<f64, 4, 4>;

/// Largest supported velocity look-ahead L, samples.
pub const MAX_LOOKAHEAD: usize = 32;
/// Ring buffer length: a power of two ≥ 2 L + 1.
const RING: usize = 128;

/// Eq. 6: sω(q̇) = 0 for |q̇| < δ, sgn(q̇) otherwise.
#[inline]
pub fn sw(qd: f64, delta: f64) -> f64 {
    if qd.abs() < delta {
        0.0
    } else {
        qd.signum()
    }
}

/// The exact discretisation of E_f(s) = 1/(s/ω_c + 1)⁴ at step h, with the
/// output rows of E_f, s E_f and s² E_f.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Ef4 {
    /// State transition e^{A h}.
    pub phi: M4,
    /// ZOH input vector ∫₀ʰ e^{Aτ} dτ B.
    pub g0: V4,
    /// FOH ramp vector (1/h) ∫₀ʰ e^{A(h−τ)} τ dτ B.
    pub g1: V4,
    /// Output rows: E_f, s E_f, s² E_f.
    pub c: [V4; 3],
}

fn invalid(field: &'static str, value: f64, expected: &'static str) -> PlantError {
    PlantError::Invalid {
        field,
        value,
        expected,
    }
}

impl Ef4 {
    /// Discretises exactly: exp of the augmented matrix [[A, B, 0], [0, 0, 1], [0, 0, 0]]·h.
    pub fn new(cutoff: f64, dt: f64) -> Result<Self, PlantError> {
        if !(cutoff > 0.0 && cutoff.is_finite()) {
            return Err(invalid("cutoff", cutoff, "a finite value > 0 (rad/s)"));
        }
        if !(dt > 0.0 && dt.is_finite()) {
            return Err(invalid("dt", dt, "a finite value > 0 (s)"));
        }
        let w = cutoff;
        let mut m = SMatrix::<f64, 6, 6>::zeros();
        for i in 0..4 {
            m[(i, i)] = -w * dt;
            if i > 0 {
                m[(i, i - 1)] = w * dt;
            }
        }
        m[(0, 4)] = w * dt;
        m[(4, 5)] = dt;
        let e = m.exp();
        let phi = e.fixed_view::<4, 4>(0, 0).into_owned();
        let g0 = e.fixed_view::<4, 1>(0, 4).into_owned();
        let g1 = e.fixed_view::<4, 1>(0, 5).into_owned() / dt;
        let c = [
            V4::new(0.0, 0.0, 0.0, 1.0),
            V4::new(0.0, 0.0, w, -w),
            V4::new(0.0, w * w, -2.0 * w * w, w * w),
        ];
        Ok(Ef4 { phi, g0, g1, c })
    }

    /// ZOH step: state at t_{k+1} from the state at t_k and the held input w_k.
    #[inline]
    pub fn zoh(&self, x: &V4, w: f64) -> V4 {
        self.phi * x + self.g0 * w
    }

    /// FOH step: state at t_{k+1} from the state and input at t_k and the input at t_{k+1}.
    #[inline]
    pub fn foh(&self, x: &V4, w_prev: f64, w: f64) -> V4 {
        self.phi * x + self.g0 * w_prev + self.g1 * (w - w_prev)
    }
}

/// Which dead zone acts while sω = 0 (see the module docs).
///
/// [`DeadZone::Paper`] is the one the runtime and the simulator use. In contact the
/// residual sits far outside ±F_s^max, and there Eq. 8 passes it on unchanged, so the
/// estimate is continuous when sω toggles between 0 and ±1 around q̇ ≈ 0.
/// [`DeadZone::Continuous`] subtracts F_s^max while sω = 0 and not while moving: every
/// toggle is a step of F_s^max in F̂. At the grip that is α F_s^max = 1.7 N in the
/// measurement, a kick that starts stick-slip limit cycles with high-gain controllers.
/// Measured on the spring experiment at 0.5 rad/s, the force error of one μ design went
/// from 16.5 % (continuous) to 12.2 % (Eq. 8).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum DeadZone {
    /// Eq. 8 with signs from Eq. 2: F_m outside ±F_s^max, 0 inside.
    Paper,
    /// Minimum-magnitude force consistent with rest: F_m ∓ F_s^max outside, 0 inside.
    Continuous,
}

impl DeadZone {
    /// The names [`DeadZone::from_name`] accepts, for error messages.
    pub const EXPECTED: &'static str = "'paper' or 'continuous'";

    /// The dead zone of a setting (`"paper"` or `"continuous"`).
    pub fn from_name(name: &str) -> Option<Self> {
        match name {
            "paper" => Some(DeadZone::Paper),
            "continuous" => Some(DeadZone::Continuous),
            _ => None,
        }
    }
}

/// Settings shared by the estimator and the batch regressors.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EstimatorConfig {
    /// Sample period h, s.
    pub dt: f64,
    /// Cut-off ω_c of E_f, rad/s (paper: 50).
    pub cutoff: f64,
    /// Insensitive band δ of sω, rad/s (Eq. 6).
    pub delta: f64,
    /// Half-width L of the centred velocity difference, samples (1..=32).
    pub lookahead: usize,
}

impl Default for EstimatorConfig {
    fn default() -> Self {
        EstimatorConfig {
            dt: 1e-3,
            cutoff: 50.0,
            delta: 0.005,
            lookahead: 2,
        }
    }
}

impl EstimatorConfig {
    /// Checks every field.
    pub fn validate(&self) -> Result<(), PlantError> {
        Ef4::new(self.cutoff, self.dt)?;
        if !(self.delta >= 0.0 && self.delta.is_finite()) {
            return Err(invalid("delta", self.delta, "a finite value >= 0 (rad/s)"));
        }
        if !(1..=MAX_LOOKAHEAD).contains(&self.lookahead) {
            return Err(invalid(
                "lookahead",
                self.lookahead as f64,
                "an integer in 1..=32 (samples)",
            ));
        }
        Ok(())
    }
}

/// One filtered sample of Eq. 4, for time t_m.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FilteredSample {
    /// E u* (N m).
    pub eu: f64,
    /// A* = [q̈*, q̇*, (sin q)*, sω*].
    pub a: [f64; 4],
    /// Raw sω(q̇) at t_m from the centred difference (−1, 0 or 1).
    pub sw: f64,
    /// Centred-difference velocity at t_m, rad/s.
    pub v: f64,
    /// The (unfiltered) angle at t_m, rad.
    pub q: f64,
    /// The (unfiltered) voltage at t_m, V.
    pub u: f64,
}

/// The filter pipeline of Eq. 4 with L samples of look-ahead: fed (u_k, q_k),
/// it returns the filtered sample for t_{k−L}. Fixed-size, allocation-free.
#[derive(Debug, Clone)]
pub struct Pipeline {
    f: Ef4,
    e: f64,
    delta: f64,
    l: usize,
    q_ring: [f64; RING],
    u_ring: [f64; RING],
    k: usize,
    /// Filter states, one column per channel: [q, sin q, sω, u].
    x: M4,
    inv_span: f64,
    prev: [f64; 3],
    started: bool,
}

impl Pipeline {
    /// A pipeline for motor gain `e` (N m/V).
    pub fn new(cfg: &EstimatorConfig, e: f64) -> Result<Self, PlantError> {
        cfg.validate()?;
        if !(e > 0.0 && e.is_finite()) {
            return Err(invalid("E", e, "a finite value > 0 (N m/V)"));
        }
        Ok(Pipeline {
            f: Ef4::new(cfg.cutoff, cfg.dt)?,
            e,
            delta: cfg.delta,
            l: cfg.lookahead,
            q_ring: [0.0; RING],
            u_ring: [0.0; RING],
            k: 0,
            x: M4::zeros(),
            inv_span: 1.0 / (2.0 * cfg.lookahead as f64 * cfg.dt),
            prev: [0.0; 3],
            started: false,
        })
    }

    /// Forgets all history (the next sample re-initialises at rest).
    pub fn reset(&mut self) {
        self.started = false;
        self.k = 0;
    }

    /// Feeds sample k; returns the filtered sample for t_{k−L}. The first
    /// sample initialises every filter at steady state (the link at rest at q₀
    /// with u₀ held), and the history before it as constant.
    #[inline]
    pub fn push(&mut self, u: f64, q: f64) -> FilteredSample {
        let l = self.l;
        if !self.started {
            self.q_ring = [q; RING];
            self.u_ring = [u; RING];
            let s = q.sin();
            self.x = M4::from_columns(&[V4::repeat(q), V4::repeat(s), V4::zeros(), V4::repeat(u)]);
            self.prev = [q, s, 0.0];
            self.k = 0;
            self.started = true;
        }
        self.k = (self.k + 1) & (RING - 1);
        self.q_ring[self.k] = q;
        self.u_ring[self.k] = u;
        let at = |back: usize| (self.k + RING - back) & (RING - 1);
        // Sample m = k − L: the centred difference needs q_{m+L} = q_k and q_{m−L}.
        let qm = self.q_ring[at(l)];
        let um = self.u_ring[at(l)];
        let v = (q - self.q_ring[at(2 * l)]) * self.inv_span;
        let swm = sw(v, self.delta);
        let sm = qm.sin();
        // u chain: its state is at t_m (inputs up to u_{m−1}); read E_f u (= x₄) first.
        let eu = self.e * self.x[(3, 3)];
        // All four chains in one 4×4 product: the q-derived ones by FOH from
        // t_{m−1} to t_m, the u chain by ZOH with u_m held (ramp 0).
        let [p0, p1, p2] = self.prev;
        let w0 = SMatrix::<f64, 1, 4>::new(p0, p1, p2, um);
        let dw = SMatrix::<f64, 1, 4>::new(qm - p0, sm - p1, swm - p2, 0.0);
        self.x = self.f.phi * self.x + self.f.g0 * w0 + self.f.g1 * dw;
        self.prev = [qm, sm, swm];
        let c = &self.f.c;
        let xq = self.x.column(0);
        FilteredSample {
            eu,
            a: [c[2].dot(&xq), c[1].dot(&xq), self.x[(3, 1)], self.x[(3, 2)]],
            sw: swm,
            v,
            q: qm,
            u: um,
        }
    }
}

/// The online force estimator: Eq. 5 with the dead zone of Eqs. 7-8.
#[derive(Debug, Clone)]
pub struct ForceEstimator {
    pipe: Pipeline,
    x: [f64; 4],
    fs_max: f64,
    dead_zone: DeadZone,
    last: FilteredSample,
}

impl ForceEstimator {
    /// `x` = [J, D, Mg, C] (the identified X̂ of Eq. 4), `e` = E (N m/V),
    /// `fs_max` = F_s^max (N m, ≥ 0).
    pub fn new(
        cfg: &EstimatorConfig,
        x: [f64; 4],
        e: f64,
        fs_max: f64,
        dead_zone: DeadZone,
    ) -> Result<Self, PlantError> {
        for (field, value) in [("J", x[0]), ("D", x[1]), ("Mg", x[2]), ("C", x[3])] {
            if !value.is_finite() {
                return Err(invalid(field, value, "a finite value"));
            }
        }
        if !(fs_max >= 0.0 && fs_max.is_finite()) {
            return Err(invalid("fs_max", fs_max, "a finite value >= 0 (N m)"));
        }
        Ok(ForceEstimator {
            pipe: Pipeline::new(cfg, e)?,
            x,
            fs_max,
            dead_zone,
            last: FilteredSample {
                eu: 0.0,
                a: [0.0; 4],
                sw: 0.0,
                v: 0.0,
                q: 0.0,
                u: 0.0,
            },
        })
    }

    /// One sample (u_k in V, q_k in rad) → F̂_ex (N m) for t_{k−L}. Non-finite
    /// inputs are the caller's to reject (the Python layer does).
    #[inline]
    pub fn update(&mut self, u: f64, q: f64) -> f64 {
        let s = self.pipe.push(u, q);
        self.last = s;
        let x = &self.x;
        // Eq. 5: F̂ = E u* − A* X̂.
        let f = s.eu - (s.a[0] * x[0] + s.a[1] * x[1] + s.a[2] * x[2] + s.a[3] * x[3]);
        if s.sw != 0.0 {
            return f;
        }
        // Eqs. 7-8 (derived from Eq. 2): at rest the residual is F_ex + F_s, |F_s| ≤ F_s^max.
        if f.abs() <= self.fs_max {
            0.0
        } else {
            match self.dead_zone {
                DeadZone::Paper => f,
                DeadZone::Continuous => f - self.fs_max * f.signum(),
            }
        }
    }

    /// [`ForceEstimator::update`] over a batch of samples (u and q of one length;
    /// finite, as for `update`): F̂_ex per sample.
    pub fn run(&mut self, u: &[f64], q: &[f64]) -> Vec<f64> {
        u.iter().zip(q).map(|(&a, &b)| self.update(a, b)).collect()
    }

    /// The filtered sample behind the last estimate.
    pub fn last(&self) -> &FilteredSample {
        &self.last
    }

    /// Forgets the filter history.
    pub fn reset(&mut self) {
        self.pipe.reset();
    }
}

/// Filtered regressors of a whole record, aligned with the input samples.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Regressors {
    /// E u*, N m (the left-hand side of Eq. 4).
    pub eu: Vec<f64>,
    /// A*, one row [q̈*, q̇*, (sin q)*, sω*] per sample.
    pub a: Vec<[f64; 4]>,
    /// Raw sω at each sample.
    pub sw: Vec<f64>,
    /// Centred-difference velocity, rad/s.
    pub v: Vec<f64>,
    /// Whether the sample belongs to a rest run (sω = 0 for ≥ `min_rest` samples).
    pub rest: Vec<bool>,
    /// Whether the sample obeys Eq. 4 well enough for identification.
    pub usable: Vec<bool>,
}

/// Builds E u* and A* for every sample of (u, q) (Eq. 4), with the rest and
/// usable masks (module docs). Same pipeline as [`ForceEstimator`], run with
/// the look-ahead flushed, so sample m is aligned with t_m.
pub fn link_regressors(
    cfg: &EstimatorConfig,
    e: f64,
    u: &[f64],
    q: &[f64],
    min_rest: usize,
    rest_tolerance: f64,
) -> Result<Regressors, PlantError> {
    if u.len() != q.len() {
        return Err(PlantError::Length {
            field: "q",
            got: q.len(),
            expected: u.len(),
        });
    }
    for (field, data) in [("u", u), ("q", q)] {
        if let Some(&v) = data.iter().find(|v| !v.is_finite()) {
            return Err(invalid(field, v, "finite samples"));
        }
    }
    if !(rest_tolerance > 0.0 && rest_tolerance.is_finite()) {
        return Err(invalid(
            "rest_tolerance",
            rest_tolerance,
            "a finite value > 0",
        ));
    }
    let mut pipe = Pipeline::new(cfg, e)?;
    let n = u.len();
    let l = cfg.lookahead;
    let mut out = Regressors {
        eu: Vec::with_capacity(n),
        a: Vec::with_capacity(n),
        sw: Vec::with_capacity(n),
        v: Vec::with_capacity(n),
        rest: vec![false; n],
        usable: vec![false; n],
    };
    if n == 0 {
        return Ok(out);
    }
    // Feed the record, then L copies of the last sample to flush the look-ahead.
    for k in 0..n + l {
        let j = k.min(n - 1);
        let s = pipe.push(u[j], q[j]);
        if k >= l {
            out.eu.push(s.eu);
            out.a.push(s.a);
            out.sw.push(s.sw);
            out.v.push(s.v);
        }
    }
    // Rest runs: sω = 0 for at least min_rest consecutive samples.
    let mut k = 0;
    while k < n {
        if out.sw[k] == 0.0 {
            let start = k;
            while k < n && out.sw[k] == 0.0 {
                k += 1;
            }
            if k - start >= min_rest.max(1) {
                out.rest[start..k].iter_mut().for_each(|r| *r = true);
            }
        } else {
            k += 1;
        }
    }
    // Contamination: E_f applied to the rest indicator, with the time before the
    // record counted as rest (unknown initial state). The last L samples used
    // padded look-ahead and are not usable either.
    let f = Ef4::new(cfg.cutoff, cfg.dt)?;
    let mut z = V4::repeat(1.0);
    let mut prev = 1.0;
    for k in 0..n {
        let w = if out.rest[k] { 1.0 } else { 0.0 };
        z = f.foh(&z, prev, w);
        prev = w;
        out.usable[k] = !out.rest[k] && f.c[0].dot(&z) < rest_tolerance && k + l < n;
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::plant::{simulate_with, Encoder, ExternalForce, LinkParams, SimConfig};

    fn fact(n: u32) -> f64 {
        (1..=n).product::<u32>() as f64
    }

    /// ω_c of [`sweep`], rad/s.
    const SWEEP_WC: f64 = 50.0;

    /// E_f at ω_c = [`SWEEP_WC`], h = 1 ms over samples 0..=400: `check(f, x, k, t)`
    /// sees each state x[k] before `advance(f, x, t, h)` steps it.
    fn sweep(
        advance: impl Fn(&Ef4, &V4, f64, f64) -> V4,
        mut check: impl FnMut(&Ef4, &V4, usize, f64),
    ) {
        let (w, h) = (SWEEP_WC, 1e-3);
        let f = Ef4::new(w, h).unwrap();
        let mut x = V4::zeros();
        for k in 0..=400 {
            let t = k as f64 * h;
            check(&f, &x, k, t);
            x = advance(&f, &x, t, h);
        }
    }

    /// Step response of E_f (ZOH is exact for a step): 1 − e^{−x} Σ_{j<4} x^j/j!,
    /// x = ω_c t; and its derivative, the impulse response ω_c x³ e^{−x}/3!.
    /// Tolerance 1e-12: only the rounding of the matrix exponential remains.
    #[test]
    fn zoh_step_is_exact() {
        let w = SWEEP_WC;
        sweep(
            |f, x, _, _| f.zoh(x, 1.0),
            |f, x, k, t| {
                let xx = w * t;
                let step =
                    1.0 - (-xx).exp() * (0..4).map(|j| xx.powi(j) / fact(j as u32)).sum::<f64>();
                let imp = w * xx.powi(3) * (-xx).exp() / 6.0;
                assert!((f.c[0].dot(x) - step).abs() < 1e-12, "k {k}");
                assert!((f.c[1].dot(x) - imp).abs() < 1e-10 * w, "k {k}");
            },
        );
    }

    /// FOH is exact for a ramp w = t: E_f t = t − (1/ω_c) Σ_{j<4}(1 − e^{−x} Σ_{i≤j} x^i/i!),
    /// s E_f t = the step response, s² E_f t = the impulse response (1e-11).
    #[test]
    fn foh_ramp_is_exact() {
        let w = SWEEP_WC;
        sweep(
            |f, x, t, h| f.foh(x, t, t + h),
            |f, x, k, t| {
                let xx = w * t;
                let partial = |j: i32| (0..=j).map(|i| xx.powi(i) / fact(i as u32)).sum::<f64>();
                let ramp = t - (0..4).map(|j| 1.0 - (-xx).exp() * partial(j)).sum::<f64>() / w;
                let step = 1.0 - (-xx).exp() * partial(3);
                let imp = w * xx.powi(3) * (-xx).exp() / 6.0;
                assert!((f.c[0].dot(x) - ramp).abs() < 1e-11, "k {k}");
                assert!((f.c[1].dot(x) - step).abs() < 1e-11, "k {k}");
                assert!((f.c[2].dot(x) - imp).abs() < 1e-9 * w, "k {k}");
            },
        );
    }

    #[test]
    fn sw_band() {
        assert_eq!(sw(0.004, 0.005), 0.0);
        assert_eq!(sw(-0.005, 0.005), -1.0);
        assert_eq!(sw(2.0, 0.005), 1.0);
    }

    /// The estimator with the true parameters on a link moving freely
    /// (sinusoidal drive, F_ex = 0, encoder quantised, never sticking): the
    /// residual must stay below 0.6 N m (1.5 % of the 41 N m drive). What is
    /// left is sω switching: within the band δ the regressor says 0 where the
    /// truth is ±C, and the acceleration jumps by 2C/J at a reversal, so the
    /// band is crossed asymmetrically (measured: 0.44 N m peak, 0.15 rms with
    /// L = 2, δ = 0.005; 0.66 / 0.26 with L = 5).
    #[test]
    fn free_motion_estimates_near_zero() {
        let p = LinkParams {
            fs_max: 0.0,
            ..LinkParams::table1()
        };
        let n = 6000;
        let u: Vec<f64> = (0..n)
            .map(|k| 0.15 + 0.35 * (k as f64 * 1e-3 * 12.0).sin())
            .collect();
        let sim = simulate_with(
            p,
            Encoder::harmonic_drive(),
            SimConfig::default(),
            0.5,
            0.0,
            &u,
            ExternalForce::None,
        )
        .unwrap();
        let q: Vec<f64> = sim.iter().map(|s| s.q_meas).collect();
        let cfg = EstimatorConfig::default();
        let mut est =
            ForceEstimator::new(&cfg, [p.j, p.d, p.mg, p.c], p.e, 0.0, DeadZone::Paper).unwrap();
        let fhat: Vec<f64> = u
            .iter()
            .zip(&q)
            .map(|(&uk, &qk)| est.update(uk, qk))
            .collect();
        let worst = fhat[1000..].iter().fold(0.0f64, |m, v| m.max(v.abs()));
        assert!(worst < 0.6, "worst |F_hat| {worst}");
    }

    /// In contact (|F_m| ≫ F_s^max) with q̇ wandering across ±δ, Eq. 8 keeps the
    /// estimate continuous, while the continuous dead zone steps by F_s^max at every
    /// toggle of sω: the step that excites stick-slip in closed loop (see `DeadZone`).
    #[test]
    fn eq8_is_continuous_across_sw_toggles_in_contact() {
        let p = LinkParams::table1();
        let cfg = EstimatorConfig::default();
        let q0: f64 = 0.3;
        // u holds F_m = E u − Mg sin q ≈ 200 N m, far outside ±F_s^max = 17.4 N m.
        let u = (200.0 + p.mg * q0.sin()) / p.e;
        // q̇ peaks at 0.01 rad/s, twice δ: sω toggles 4 times per period.
        let q: Vec<f64> = (0..4000)
            .map(|k| q0 + 1e-3 * (k as f64 * 1e-3 * 10.0).sin())
            .collect();
        let max_step = |dz: DeadZone| {
            let mut est =
                ForceEstimator::new(&cfg, [p.j, p.d, p.mg, p.c], p.e, p.fs_max, dz).unwrap();
            let f: Vec<f64> = q.iter().map(|&qk| est.update(u, qk)).collect();
            f[1000..]
                .windows(2)
                .fold(0.0f64, |m, w| m.max((w[1] - w[0]).abs()))
        };
        let paper = max_step(DeadZone::Paper);
        let continuous = max_step(DeadZone::Continuous);
        // Eq. 8: only the filtered regressors move F̂. The largest is C sω*, whose
        // per-sample change after a toggle is C times E_f's step response slope
        // (0.18 N m measured); 5 % of F_s^max bounds it with room, 18× below the step.
        assert!(paper < 0.05 * p.fs_max, "Eq. 8 step {paper} N m");
        assert!(
            continuous > 0.9 * p.fs_max,
            "continuous step {continuous} N m"
        );
    }

    /// Batch regressors equal the online pipeline shifted by L (bit-for-bit).
    #[test]
    fn batch_equals_online() {
        let cfg = EstimatorConfig::default();
        let u: Vec<f64> = (0..500).map(|k| (k as f64 * 0.02).sin()).collect();
        let q: Vec<f64> = (0..500).map(|k| 0.3 * (k as f64 * 0.013).cos()).collect();
        let r = link_regressors(&cfg, 118.0, &u, &q, 10, 1e-3).unwrap();
        let mut pipe = Pipeline::new(&cfg, 118.0).unwrap();
        for k in 0..500 {
            let s = pipe.push(u[k], q[k]);
            if k >= cfg.lookahead {
                assert_eq!(s.a, r.a[k - cfg.lookahead]);
                assert_eq!(s.eu, r.eu[k - cfg.lookahead]);
            }
        }
        assert!(!r.usable[0] && !r.usable[499]);
    }

    #[test]
    fn bad_input_names_the_field() {
        let cfg = EstimatorConfig::default();
        let e = link_regressors(&cfg, 118.0, &[0.0; 3], &[0.0; 2], 10, 1e-3).unwrap_err();
        assert!(e.to_string().starts_with("q has length 2"));
        let e = link_regressors(&cfg, 118.0, &[0.0, f64::NAN], &[0.0; 2], 10, 1e-3).unwrap_err();
        assert!(e.to_string().starts_with("u is NaN"));
        let bad = EstimatorConfig {
            cutoff: -1.0,
            ..cfg
        };
        assert!(bad
            .validate()
            .unwrap_err()
            .to_string()
            .starts_with("cutoff is -1"));
    }
}
