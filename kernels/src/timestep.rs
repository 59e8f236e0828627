//! Global time-step criteria (docs/physics.md section 3; Monaghan 1992, section 10):
//!
//! ```text
//! dt_i = min( C_cfl h_i / (c_i + 1.2 (alpha c_i + beta max_j |mu_ij|)),
//!             C_acc sqrt(h_i / |a_i|) )
//! ```
//!
//! with `C_cfl = 0.3`, `C_acc = 0.25`. The step is the minimum over all particles.

use crate::pair::Viscosity;
use crate::simd::Vf;

/// Coefficients of the criterion.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Timestep {
    /// Courant number `C_cfl` (0.3).
    pub c_cfl: f32,
    /// Acceleration coefficient (0.25).
    pub c_acc: f32,
    /// The pair interaction's viscosity (its `alpha` and `beta` enter the signal speed).
    pub visc: Viscosity,
}

impl Timestep {
    /// Allowed step of one particle (s); `+inf` if it is at rest with zero sound speed.
    #[inline]
    pub fn particle_dt(&self, h: f32, c: f32, mu_max: f32, a_abs: f32) -> f32 {
        let signal = c + 1.2 * (self.visc.alpha * c + self.visc.beta * mu_max);
        let dt_cfl = self.c_cfl * h / signal;
        let dt_acc = self.c_acc * (h / a_abs).sqrt();
        dt_cfl.min(dt_acc)
    }

    /// SIMD twin of [`Timestep::particle_dt`]; lanes whose `mask` is false give `+inf`.
    #[inline]
    pub fn particle_dt_simd(&self, h: Vf, c: Vf, mu_max: Vf, a_abs: Vf, mask: Vf) -> Vf {
        let signal = c + Vf::splat(1.2) * (Vf::splat(self.visc.alpha) * c + Vf::splat(self.visc.beta) * mu_max);
        let dt_cfl = Vf::splat(self.c_cfl) * h / signal;
        let dt_acc = Vf::splat(self.c_acc) * (h / a_abs).sqrt();
        mask.select(dt_cfl.min(dt_acc), Vf::splat(f32::INFINITY))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::simd::{LANES, tail_mask};
    use crate::testutil::{Rng, rel_diff};

    #[test]
    fn limits_are_the_right_ones() {
        let t = Timestep { c_cfl: 0.3, c_acc: 0.25, visc: crate::testutil::paper_params().visc };
        // At rest with no acceleration: CFL only, 0.3 h / (2.2 c).
        let dt = t.particle_dt(1e-4, 3e3, 0.0, 0.0);
        assert!(rel_diff(dt as f64, 0.3e-4 / (2.2 * 3e3), 1.0) < 1e-6);
        // Huge acceleration: 0.25 sqrt(h/a).
        let dt = t.particle_dt(1e-4, 3e3, 0.0, 1e16);
        assert!(rel_diff(dt as f64, 0.25 * (1e-4f64 / 1e16).sqrt(), 1.0) < 1e-6);
    }

    #[test]
    fn simd_matches_scalar() {
        let t = Timestep { c_cfl: 0.3, c_acc: 0.25, visc: crate::testutil::paper_params().visc };
        let mut rng = Rng::new(9);
        for trial in 0..2000 {
            let draw = |rng: &mut Rng, lo: f64, hi: f64| {
                let mut a = [0.0f32; LANES];
                a.iter_mut().for_each(|v| *v = rng.uniform(lo, hi) as f32);
                a
            };
            let (h, c) = (draw(&mut rng, 1e-5, 1e-3), draw(&mut rng, 0.0, 8e3));
            let (mu, acc) = (draw(&mut rng, 0.0, 5e3), draw(&mut rng, 0.0, 1e13));
            let n = trial % (LANES + 1);
            let v = t.particle_dt_simd(Vf::new(h), Vf::new(c), Vf::new(mu), Vf::new(acc), tail_mask(n)).to_array();
            for k in 0..LANES {
                if k < n {
                    let s = t.particle_dt(h[k], c[k], mu[k], acc[k]);
                    assert!(rel_diff(v[k] as f64, s as f64, 1e-30) < 4.0 * f32::EPSILON as f64);
                } else {
                    assert_eq!(v[k], f32::INFINITY);
                }
            }
        }
    }
}
