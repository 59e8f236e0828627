//! The continuity equation integrated in log form over one step.
//!
//! `d ln rho/dt = drho/rho` with the rate held over the step, and `h ~ rho^(-1/3)`, give
//!
//! ```text
//! rho' = rho exp(x),   h' = h exp(-x/3),   x = (drho/rho) dt
//! ```
//!
//! so `rho` stays positive. The linear update `rho + drho dt` does not: a sparse ejecta
//! particle whose neighbours recede loses over 35% of its density per step, and at
//! n_imp = 1e5 one went below zero at 1.26 us, where the Tillotson pressure is NaN.

use crate::simd::Vf;

/// One step of length `dt` from `(rho, h)` with the rate `drho` taken at that density.
#[inline]
pub fn log_density_step(rho: f32, h: f32, drho: f32, dt: f32) -> (f32, f32) {
    let x = drho / rho * dt;
    (rho * x.exp(), h * (-x / 3.0).exp())
}

/// SIMD twin of [`log_density_step`] (the integrator's hot loop: two scalar `exp` per
/// particle and pass cost about 12 ms a step at 635k particles on 2 threads).
#[inline]
pub fn log_density_step_simd(rho: Vf, h: Vf, drho: Vf, dt: Vf) -> (Vf, Vf) {
    let x = drho / rho * dt;
    (rho * x.exp(), h * (x * Vf::splat(-1.0 / 3.0)).exp())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::simd::LANES;
    use crate::testutil::{Rng, rel_diff};

    /// An expansion that would take the linear update below zero stays positive, with
    /// `h rho^(1/3)` held fixed; a small step matches the linear update.
    #[test]
    fn stays_positive_and_keeps_h_rho_third() {
        let (rho, h) = (1200.0f32, 1e-4f32);
        let (r, hh) = log_density_step(rho, h, -1200.0 * 3e9, 1e-9);
        assert!(r > 0.0 && r < 0.06 * rho, "rho {r}");
        assert!(((hh * r.cbrt()) / (h * rho.cbrt()) - 1.0).abs() < 1e-5);
        let (r, _) = log_density_step(rho, h, 1e9, 1e-9);
        assert!((r - (rho + 1.0)).abs() < 1e-3, "small step {r}");
    }

    /// Lane by lane against the scalar step over compressions and expansions up to a
    /// factor e^3 per step (2e-6 relative: a few ulps of `exp`).
    #[test]
    fn simd_matches_scalar() {
        let mut rng = Rng::new(17);
        for _ in 0..500 {
            let rho: [f32; LANES] = std::array::from_fn(|_| rng.uniform(1.0, 1e4) as f32);
            let h: [f32; LANES] = std::array::from_fn(|_| rng.uniform(1e-5, 1e-3) as f32);
            let x: [f32; LANES] = std::array::from_fn(|_| rng.uniform(-3.0, 3.0) as f32);
            let dt = 1e-9f32;
            let drho: [f32; LANES] = std::array::from_fn(|k| x[k] * rho[k] / dt);
            let (r, hh) = log_density_step_simd(Vf::new(rho), Vf::new(h), Vf::new(drho), Vf::splat(dt));
            let (r, hh) = (r.to_array(), hh.to_array());
            for k in 0..LANES {
                let (wr, wh) = log_density_step(rho[k], h[k], drho[k], dt);
                assert!(rel_diff(r[k] as f64, wr as f64, 1e-30) < 2e-6, "rho {} vs {wr}", r[k]);
                assert!(rel_diff(hh[k] as f64, wh as f64, 1e-30) < 2e-6, "h {} vs {wh}", hh[k]);
            }
        }
    }
}
