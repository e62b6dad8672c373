//! The seeded noise of the simulator and of the fault injection.

/// A small, deterministic PRNG: xorshift64* (Vigna 2016, "An experimental
/// exploration of Marsaglia's xorshift generators"), with Box-Muller normals.
/// Hand-written: the sensor noise needs only a seeded stream, not the rand crate.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct XorShift64 {
    s: u64,
    spare: Option<f64>,
}

impl XorShift64 {
    /// A generator from `seed` (0 is remapped: the state must be non-zero).
    pub fn new(seed: u64) -> Self {
        // SplitMix64 scramble of the seed, so nearby seeds give unrelated streams.
        let mut z = seed.wrapping_add(0x9E37_79B9_7F4A_7C15);
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^= z >> 31;
        XorShift64 {
            s: if z == 0 { 0x2545_F491_4F6C_DD1D } else { z },
            spare: None,
        }
    }
    /// Next 64 random bits.
    #[inline]
    pub fn next_u64(&mut self) -> u64 {
        self.s ^= self.s >> 12;
        self.s ^= self.s << 25;
        self.s ^= self.s >> 27;
        self.s.wrapping_mul(0x2545_F491_4F6C_DD1D)
    }
    /// Uniform in (0, 1).
    #[inline]
    pub fn uniform(&mut self) -> f64 {
        ((self.next_u64() >> 11) as f64 + 0.5) / (1u64 << 53) as f64
    }
    /// Standard normal (Box-Muller, both values used).
    #[inline]
    pub fn normal(&mut self) -> f64 {
        if let Some(v) = self.spare.take() {
            return v;
        }
        let (u1, u2) = (self.uniform(), self.uniform());
        let r = (-2.0 * u1.ln()).sqrt();
        let a = std::f64::consts::TAU * u2;
        self.spare = Some(r * a.sin());
        r * a.cos()
    }
}
