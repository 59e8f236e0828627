//! M4 cubic-spline smoothing kernel in 3D (Monaghan 1992, Eq. 2.6; Monaghan & Lattanzio 1985).
//!
//! With `q = r/h` and `sigma = 1/(pi h^3)`, support `2h`:
//!
//! ```text
//! W     = sigma (1 - 1.5 q^2 + 0.75 q^3)     0 <= q < 1
//!       = sigma 0.25 (2 - q)^3               1 <= q < 2
//! dW/dr = (sigma/h) (-3 q + 2.25 q^2)        0 <= q < 1
//!       = (sigma/h) (-0.75 (2 - q)^2)        1 <= q < 2
//! ```
//!
//! The pair loop needs `grad_i W = (dW/dr / r) r_ij`; [`grad_factor`] returns
//! `dW/dr / r`, which is finite at `r = 0` (the self pair then contributes nothing).

use crate::simd::Vf;
use std::f32::consts::PI;

/// Kernel support in units of `h`.
pub const SUPPORT: f32 = 2.0;

/// Kernel value `W(r, h)` in 1/m^3.
#[inline]
pub fn w(r: f32, h: f32) -> f32 {
    let q = r / h;
    let sigma = 1.0 / (PI * h * h * h);
    if q < 1.0 {
        sigma * (1.0 - 1.5 * q * q + 0.75 * q * q * q)
    } else if q < 2.0 {
        let t = 2.0 - q;
        sigma * 0.25 * t * t * t
    } else {
        0.0
    }
}

/// Radial derivative `dW/dr` in 1/m^4.
#[inline]
pub fn dw_dr(r: f32, h: f32) -> f32 {
    let q = r / h;
    let sigma_h = 1.0 / (PI * h * h * h * h);
    if q < 1.0 {
        sigma_h * (-3.0 * q + 2.25 * q * q)
    } else if q < 2.0 {
        let t = 2.0 - q;
        sigma_h * (-0.75 * t * t)
    } else {
        0.0
    }
}

/// `(dW/dr) / r` in 1/m^5, so that `grad_i W_ij = grad_factor * (r_i - r_j)`.
#[inline]
pub fn grad_factor(r: f32, h: f32) -> f32 {
    let q = r / h;
    let sigma_h2 = 1.0 / (PI * h * h * h * h * h);
    if q < 1.0 {
        sigma_h2 * (-3.0 + 2.25 * q)
    } else if q < 2.0 {
        let t = 2.0 - q;
        sigma_h2 * (-0.75 * t * t / q)
    } else {
        0.0
    }
}

/// SIMD twin of [`w`].
#[inline]
pub fn w_simd(r: Vf, h: Vf) -> Vf {
    let q = r / h;
    let sigma = Vf::splat(1.0 / PI) / (h * h * h);
    let inner = Vf::ONE - Vf::splat(1.5) * q * q + Vf::splat(0.75) * q * q * q;
    let t = (Vf::splat(2.0) - q).max(Vf::ZERO);
    let outer = Vf::splat(0.25) * t * t * t;
    sigma * q.simd_lt(Vf::ONE).select(inner, outer)
}

/// SIMD twin of [`dw_dr`].
#[inline]
pub fn dw_dr_simd(r: Vf, h: Vf) -> Vf {
    let q = r / h;
    let h2 = h * h;
    let sigma_h = Vf::splat(1.0 / PI) / (h2 * h2);
    let inner = q * (Vf::splat(-3.0) + Vf::splat(2.25) * q);
    let t = (Vf::splat(2.0) - q).max(Vf::ZERO);
    let outer = Vf::splat(-0.75) * t * t;
    sigma_h * q.simd_lt(Vf::ONE).select(inner, outer)
}

/// SIMD twin of [`grad_factor`].
#[inline]
pub fn grad_factor_simd(r: Vf, h: Vf) -> Vf {
    let inv_h = Vf::ONE / h;
    let q = r * inv_h;
    Vf::splat(SHAPE_SCALE) * grad_shape_of_q_simd(q, inv_h, Vf::splat(2.0) / q.fast_max(Vf::ONE))
}

/// The constant factor of [`grad_factor`]: `grad_factor = SHAPE_SCALE * shape` with the
/// shape of [`grad_shape_of_q_simd`].
pub const SHAPE_SCALE: f32 = -0.375 / PI;

/// [`grad_factor_simd`] without its constant [`SHAPE_SCALE`], from `q = r/h`, `1/h` and
/// `2/max(q, 1)`: `(8 - 6q) / h^5` for `q < 1`, `(2 - q)^2 (2/q) / h^5` for
/// `1 <= q < 2`, zero beyond. For callers that have the reciprocals already and apply
/// the constant once to sums of many pairs (the pair kernel, whose sums are linear in
/// the factor): seven multiplications instead of ten, where the pair kernel is bound by
/// its multiplications on a machine with two 128-bit FMA pipes. The shape is twice
/// `grad_factor / (-0.75/pi)`, so that the pair kernel can form `2/q = (h_i + h_j) r /
/// r^2` from the sum of the smoothing lengths without halving it; every factor of 2 is
/// exact.
#[inline]
pub fn grad_shape_of_q_simd(q: Vf, inv_h: Vf, two_over_q1: Vf) -> Vf {
    let inv_h2 = inv_h * inv_h;
    let inv_h5 = inv_h2 * inv_h2 * inv_h;
    let inner = q.mul_add(Vf::splat(-6.0), Vf::splat(8.0));
    let t = (Vf::splat(2.0) - q).fast_max(Vf::ZERO);
    // `two_over_q1 = 2/q` in the lanes that use `outer`; elsewhere the blend discards it.
    let outer = t * t * two_over_q1;
    q.simd_lt(Vf::ONE).select(inner, outer) * inv_h5
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::simd::LANES;
    use crate::testutil::{Rng, rel_diff};

    /// Integral of W over all space by radial quadrature (Simpson, 4000 intervals).
    #[test]
    fn normalization_is_one() {
        for &h in &[1e-4f32, 0.5, 3.0] {
            let n = 4000;
            let dr = SUPPORT * h / n as f32;
            let mut sum = 0.0f64;
            for k in 0..=n {
                let r = k as f32 * dr;
                let wgt = if k == 0 || k == n {
                    1.0
                } else if k % 2 == 1 {
                    4.0
                } else {
                    2.0
                };
                sum += wgt * 4.0 * std::f64::consts::PI * (r as f64).powi(2) * w(r, h) as f64;
            }
            let integral = sum * dr as f64 / 3.0;
            assert!((integral - 1.0).abs() < 1e-3, "h={h}: integral {integral}");
        }
    }

    #[test]
    fn gradient_matches_finite_differences() {
        let h = 1.3f64;
        // f64 central differences of the f32 kernel would be noise-limited; use a f64 copy
        // of the formula through the f32 function at a step large enough for f32 (1e-3 h).
        for k in 1..400 {
            let r = k as f64 * 0.005 * h;
            if (r / h - 1.0).abs() < 2e-3 {
                continue; // second derivative jumps at q = 1
            }
            let eps = 1e-3 * h;
            let fd = (w((r + eps) as f32, h as f32) as f64 - w((r - eps) as f32, h as f32) as f64) / (2.0 * eps);
            let an = dw_dr(r as f32, h as f32) as f64;
            let scale = 1e-2 / h.powi(4);
            assert!(rel_diff(fd, an, scale) < 2e-3, "r={r}: fd {fd} vs {an}");
            let gf = grad_factor(r as f32, h as f32) as f64 * r;
            assert!(rel_diff(gf, an, scale) < 1e-5, "grad_factor * r != dW/dr at r={r}");
        }
    }

    #[test]
    fn zero_at_and_beyond_support() {
        for &h in &[0.1f32, 1.0, 7.0] {
            for k in 0..50 {
                let r = SUPPORT * h * (1.0 + k as f32 * 0.1);
                assert_eq!(w(r, h), 0.0);
                assert_eq!(dw_dr(r, h), 0.0);
                assert_eq!(grad_factor(r, h), 0.0);
                let (rv, hv) = (Vf::splat(r), Vf::splat(h));
                assert!(w_simd(rv, hv).to_array().iter().all(|&x| x == 0.0));
                assert!(dw_dr_simd(rv, hv).to_array().iter().all(|&x| x == 0.0));
                assert!(grad_factor_simd(rv, hv).to_array().iter().all(|&x| x == 0.0));
            }
        }
    }

    /// Lane-by-lane comparison over random (r, h) covering q in [0, 2.5): 8 f32 ulps of
    /// the kernel's peak value (the SIMD form multiplies by a rounded 1/h up to five
    /// times and factors the polynomial differently).
    #[test]
    fn simd_matches_scalar() {
        let mut rng = Rng::new(1);
        for _ in 0..2000 {
            let mut r = [0.0f32; LANES];
            let mut h = [0.0f32; LANES];
            for k in 0..LANES {
                h[k] = rng.uniform(1e-4, 10.0) as f32;
                r[k] = (rng.uniform(0.0, 2.5) * h[k] as f64) as f32;
            }
            let (rv, hv) = (Vf::new(r), Vf::new(h));
            let ws = w_simd(rv, hv).to_array();
            let ds = dw_dr_simd(rv, hv).to_array();
            let gs = grad_factor_simd(rv, hv).to_array();
            for k in 0..LANES {
                let tol = 8.0 * f32::EPSILON as f64;
                let peak = 1.0 / (std::f64::consts::PI * (h[k] as f64).powi(3));
                let hk = h[k] as f64;
                assert!(rel_diff(ws[k] as f64, w(r[k], h[k]) as f64, peak) < tol);
                assert!(rel_diff(ds[k] as f64, dw_dr(r[k], h[k]) as f64, peak / hk) < tol);
                assert!(
                    rel_diff(gs[k] as f64, grad_factor(r[k], h[k]) as f64, 3.0 * peak / (hk * hk)) < tol,
                    "r={} h={} simd {} scalar {}",
                    r[k],
                    h[k],
                    gs[k],
                    grad_factor(r[k], h[k])
                );
            }
        }
    }
}
