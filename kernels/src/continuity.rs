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
//!
//! Positive is not enough once `h` sits at its upper clamp: the SPH divergence of a
//! cluster of receding particles, `sum_j (m_j/rho_j) v_ji . grad W`, grows as their
//! densities fall, so the log rate grows without bound and the densities reach zero in
//! a finite time (n_imp = 1e6 at 1.65 us: a cluster of ejecta went from 1 to 6e-4 kg/m^3
//! in 40 steps, and `m_j/rho_j` overflowed). A kernel sum never falls below its own
//! term `m W(0, h)`, the density of a particle without neighbours; the integrator floors
//! `rho` there ([`self_density_simd`]).

use crate::kernel::w_simd;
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

/// The kernel sum's own term `m W(0, h)` (kg/m^3): the density of a particle of mass
/// `m` and smoothing length `h` without neighbours, the floor of the continuity density.
/// Where `h` follows `h rho^(1/3) = eta m^(1/3)` the density is `pi eta^3` (5.4 at
/// `eta = 1.2`) times it, so the floor binds only where `h` is held at its upper clamp.
#[inline]
pub fn self_density_simd(m: Vf, h: Vf) -> Vf {
    m * w_simd(Vf::ZERO, h)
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

    /// The floor is the self term of the kernel's normalisation, `m/(pi h^3)`.
    #[test]
    fn self_density_is_m_over_pi_h_cubed() {
        let (m, h) = (6.9e-11f32, 1.39e-4f32);
        let got = self_density_simd(Vf::splat(m), Vf::splat(h)).to_array()[0];
        let want = m as f64 / (std::f64::consts::PI * (h as f64).powi(3));
        assert!(rel_diff(got as f64, want, 1e-30) < 1e-6, "{got} vs {want}");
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
