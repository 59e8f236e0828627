//! A small deterministic random generator for the lane-by-lane tests (no dependency),
//! and the paper's pair parameters.

use crate::pair::{Continuity, PairParams, Viscosity};

/// SplitMix64: good enough to scatter test inputs, reproducible across runs.
pub struct Rng(u64);

impl Rng {
    pub fn new(seed: u64) -> Self {
        Self(seed)
    }

    pub fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }

    /// Uniform in `[lo, hi)`.
    pub fn uniform(&mut self, lo: f64, hi: f64) -> f64 {
        lo + (hi - lo) * ((self.next_u64() >> 11) as f64 / (1u64 << 53) as f64)
    }
}

/// Relative difference with an absolute floor `scale` for values near zero.
pub fn rel_diff(a: f64, b: f64, scale: f64) -> f64 {
    (a - b).abs() / a.abs().max(b.abs()).max(scale)
}

/// The paper's viscosity (alpha = 1, beta = 2, eps = 0.01), the symmetric energy
/// equation and the hybrid continuity form: the defaults of the `[sph]` config.
pub fn paper_params() -> PairParams {
    PairParams {
        visc: Viscosity { alpha: 1.0, beta: 2.0, eps: 0.01 },
        u_self_weight: 0.5,
        continuity: Continuity::Hybrid,
        conductivity: 0.0,
        balsara: false,
    }
}
