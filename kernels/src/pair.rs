//! One SPH pair: continuity, momentum and energy rates with artificial viscosity
//! (Monaghan 1992, Eqs. 2.8, 3.2, 4.1; PHYSICS.md section 1).
//!
//! For particle `i` and neighbour `j`, with `h_ij = (h_i + h_j)/2`,
//! `grad_i W_ij = F(r_ij, h_ij) r_ij` ([`crate::kernel::grad_factor`]):
//!
//! ```text
//! drho_i/dt += m_j v_ij . grad_i W_ij
//! dv_i/dt   -= m_j (P_i/rho_i^2 + P_j/rho_j^2 + Pi_ij) grad_i W_ij
//! du_i/dt   += 1/2 m_j (P_i/rho_i^2 + P_j/rho_j^2 + Pi_ij) v_ij . grad_i W_ij
//! mu_ij  = h_ij (v_ij . r_ij) / (r_ij^2 + eps h_ij^2)  if v_ij . r_ij < 0, else 0
//! Pi_ij  = (-alpha cbar_ij mu_ij + beta mu_ij^2) / rhobar_ij
//! ```
//!
//! The pressures entering here are already floored by the caller (no tension).

use crate::kernel::{SUPPORT, grad_factor, grad_factor_simd};
use crate::simd::Vf;

/// Artificial-viscosity parameters (paper: `alpha = a1 = 1`, `beta = a2 = 2`).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Viscosity {
    /// Linear (bulk) coefficient.
    pub alpha: f32,
    /// Quadratic (von Neumann-Richtmyer) coefficient.
    pub beta: f32,
    /// Softening `eps` of `r^2 + eps h^2` (0.01).
    pub eps: f32,
}

impl Default for Viscosity {
    fn default() -> Self {
        Self { alpha: 1.0, beta: 2.0, eps: 0.01 }
    }
}

/// The state of one particle as the pair interaction needs it.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct PairParticle {
    /// Position (m).
    pub x: f32,
    /// Position (m).
    pub y: f32,
    /// Position (m).
    pub z: f32,
    /// Velocity (m/s).
    pub vx: f32,
    /// Velocity (m/s).
    pub vy: f32,
    /// Velocity (m/s).
    pub vz: f32,
    /// Smoothing length (m).
    pub h: f32,
    /// Mass (kg).
    pub m: f32,
    /// Density (kg/m^3).
    pub rho: f32,
    /// `P / rho^2` with the floored pressure (m^5/(kg s^2)).
    pub p_rho2: f32,
    /// Sound speed (m/s).
    pub c: f32,
}

/// Accumulated rates of one particle.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct PairRates {
    /// `drho/dt` (kg/m^3/s).
    pub drho: f32,
    /// `dvx/dt` (m/s^2).
    pub ax: f32,
    /// `dvy/dt` (m/s^2).
    pub ay: f32,
    /// `dvz/dt` (m/s^2).
    pub az: f32,
    /// `du/dt` (J/kg/s).
    pub du: f32,
    /// `max_j |mu_ij|` (m/s), for the time step.
    pub mu_max: f32,
}

/// Adds the contribution of neighbour `j` to the rates of `i` (zero outside `2 h_ij`).
#[inline]
pub fn accumulate_pair(i: &PairParticle, j: &PairParticle, visc: Viscosity, acc: &mut PairRates) {
    let (dx, dy, dz) = (i.x - j.x, i.y - j.y, i.z - j.z);
    let r2 = dx * dx + dy * dy + dz * dz;
    let h = 0.5 * (i.h + j.h);
    if r2 >= (SUPPORT * h) * (SUPPORT * h) {
        return;
    }
    let f = grad_factor(r2.sqrt(), h);
    let (dvx, dvy, dvz) = (i.vx - j.vx, i.vy - j.vy, i.vz - j.vz);
    let vr = dvx * dx + dvy * dy + dvz * dz;
    let mu = if vr < 0.0 { h * vr / (r2 + visc.eps * h * h) } else { 0.0 };
    let cbar = 0.5 * (i.c + j.c);
    let rhobar = 0.5 * (i.rho + j.rho);
    let pi = (-visc.alpha * cbar * mu + visc.beta * mu * mu) / rhobar;
    let v_dot_grad = f * vr;
    let coef = j.m * (i.p_rho2 + j.p_rho2 + pi) * f;
    acc.drho += j.m * v_dot_grad;
    acc.ax -= coef * dx;
    acc.ay -= coef * dy;
    acc.az -= coef * dz;
    acc.du += 0.5 * coef * vr;
    acc.mu_max = acc.mu_max.max(mu.abs());
}

/// A lane-width batch of [`PairParticle`]s (one field per SIMD vector).
#[derive(Clone, Copy, Debug, Default)]
pub struct PairLanes {
    /// Position (m).
    pub x: Vf,
    /// Position (m).
    pub y: Vf,
    /// Position (m).
    pub z: Vf,
    /// Velocity (m/s).
    pub vx: Vf,
    /// Velocity (m/s).
    pub vy: Vf,
    /// Velocity (m/s).
    pub vz: Vf,
    /// Smoothing length (m).
    pub h: Vf,
    /// Mass (kg).
    pub m: Vf,
    /// Density (kg/m^3).
    pub rho: Vf,
    /// `P / rho^2` (floored pressure).
    pub p_rho2: Vf,
    /// Sound speed (m/s).
    pub c: Vf,
}

impl PairLanes {
    /// Every lane set to the one particle `p` (broadcast).
    #[inline]
    pub fn splat(p: &PairParticle) -> Self {
        Self {
            x: Vf::splat(p.x),
            y: Vf::splat(p.y),
            z: Vf::splat(p.z),
            vx: Vf::splat(p.vx),
            vy: Vf::splat(p.vy),
            vz: Vf::splat(p.vz),
            h: Vf::splat(p.h),
            m: Vf::splat(p.m),
            rho: Vf::splat(p.rho),
            p_rho2: Vf::splat(p.p_rho2),
            c: Vf::splat(p.c),
        }
    }
}

/// Accumulated rates in lanes (lane `k` belongs to the i-particle in lane `k`).
#[derive(Clone, Copy, Debug, Default)]
pub struct PairRatesLanes {
    /// `drho/dt`.
    pub drho: Vf,
    /// `dvx/dt`.
    pub ax: Vf,
    /// `dvy/dt`.
    pub ay: Vf,
    /// `dvz/dt`.
    pub az: Vf,
    /// `du/dt`.
    pub du: Vf,
    /// `max |mu|`.
    pub mu_max: Vf,
}

/// SIMD twin of [`accumulate_pair`]: lane `k` adds the contribution of `j[k]` to the
/// rates of `i[k]`. Lanes whose `mask` is false, or outside `2 h_ij`, add nothing,
/// provided they hold finite values (the drivers pad batches with finite particles).
/// Either side may be a broadcast ([`PairLanes::splat`]).
#[inline]
pub fn accumulate_pair_simd(i: &PairLanes, j: &PairLanes, mask: Vf, visc: Viscosity, acc: &mut PairRatesLanes) {
    let half = Vf::splat(0.5);
    let (dx, dy, dz) = (i.x - j.x, i.y - j.y, i.z - j.z);
    let r2 = dx * dx + dy * dy + dz * dz;
    let h = half * (i.h + j.h);
    let reach = Vf::splat(SUPPORT) * h;
    let inside = mask & r2.simd_lt(reach * reach);
    let f = inside.select(grad_factor_simd(r2.sqrt(), h), Vf::ZERO);
    let (dvx, dvy, dvz) = (i.vx - j.vx, i.vy - j.vy, i.vz - j.vz);
    let vr = dvx * dx + dvy * dy + dvz * dz;
    let mu = h * vr / (r2 + Vf::splat(visc.eps) * h * h);
    let mu = (inside & vr.simd_lt(Vf::ZERO)).select(mu, Vf::ZERO);
    let cbar = half * (i.c + j.c);
    let rhobar = half * (i.rho + j.rho);
    let pi = (Vf::splat(visc.beta) * mu - Vf::splat(visc.alpha) * cbar) * mu / rhobar;
    let coef = j.m * (i.p_rho2 + j.p_rho2 + pi) * f;
    acc.drho += j.m * f * vr;
    acc.ax -= coef * dx;
    acc.ay -= coef * dy;
    acc.az -= coef * dz;
    acc.du += half * coef * vr;
    acc.mu_max = acc.mu_max.max(mu.abs());
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::simd::{LANES, tail_mask};
    use crate::testutil::{Rng, rel_diff};

    /// A random particle near the origin with shock-like velocities and pressures.
    fn random_particle(rng: &mut Rng) -> PairParticle {
        let h = rng.uniform(0.8e-4, 1.2e-4) as f32;
        let rho = rng.uniform(900.0, 2500.0) as f32;
        let p = rng.uniform(-1e8, 2e10) as f32;
        PairParticle {
            x: rng.uniform(-2e-4, 2e-4) as f32,
            y: rng.uniform(-2e-4, 2e-4) as f32,
            z: rng.uniform(-2e-4, 2e-4) as f32,
            vx: rng.uniform(-3e3, 3e3) as f32,
            vy: rng.uniform(-3e3, 3e3) as f32,
            vz: rng.uniform(-3e3, 3e3) as f32,
            h,
            m: rng.uniform(0.5e-9, 2e-9) as f32,
            rho,
            p_rho2: p / (rho * rho),
            c: rng.uniform(2e3, 6e3) as f32,
        }
    }

    /// Momentum: m_i a_i(j) = -m_j a_j(i). Energy: m_i du_i + m_j du_j
    /// + m_i v_i.a_i + m_j v_j.a_j = 0. Both to f32 round-off (a few ulps of the terms).
    #[test]
    fn pair_conserves_momentum_and_energy() {
        let mut rng = Rng::new(3);
        let visc = Viscosity::default();
        let mut tested = 0;
        for _ in 0..5000 {
            let (pi, pj) = (random_particle(&mut rng), random_particle(&mut rng));
            let (mut ri, mut rj) = (PairRates::default(), PairRates::default());
            accumulate_pair(&pi, &pj, visc, &mut ri);
            accumulate_pair(&pj, &pi, visc, &mut rj);
            if ri.ax == 0.0 && ri.ay == 0.0 && ri.az == 0.0 {
                continue;
            }
            tested += 1;
            let fi = [ri.ax * pi.m, ri.ay * pi.m, ri.az * pi.m];
            let fj = [rj.ax * pj.m, rj.ay * pj.m, rj.az * pj.m];
            let fscale = fi.iter().map(|v| v.abs()).fold(0.0, f32::max) as f64;
            for k in 0..3 {
                assert!(
                    ((fi[k] + fj[k]) as f64).abs() <= 8.0 * f32::EPSILON as f64 * fscale,
                    "momentum not antisymmetric: {fi:?} vs {fj:?}"
                );
            }
            let work_i = (pi.vx * fi[0] + pi.vy * fi[1] + pi.vz * fi[2]) as f64;
            let work_j = (pj.vx * fj[0] + pj.vy * fj[1] + pj.vz * fj[2]) as f64;
            let heat = (pi.m * ri.du + pj.m * rj.du) as f64;
            let scale = work_i.abs().max(work_j.abs()).max(heat.abs());
            assert!(
                (work_i + work_j + heat).abs() <= 64.0 * f32::EPSILON as f64 * scale,
                "energy not conserved: work {work_i} + {work_j}, heat {heat}"
            );
            assert_eq!(ri.mu_max, rj.mu_max);
            // Continuity: m_j v_ij.grad W is symmetric up to the masses.
            assert!(rel_diff((ri.drho / pj.m) as f64, (rj.drho / pi.m) as f64, 1e-30) < 1e-5);
        }
        assert!(tested > 1000, "too few interacting pairs ({tested})");
    }

    /// Lane by lane against the scalar reference, with random masks so the masked tail
    /// is covered (i broadcast, j in lanes). Tolerance: 1e-5 of the sum of the terms'
    /// magnitudes at the kernel-gradient peak (a few f32 ulps per term, 16 terms).
    #[test]
    fn simd_matches_scalar() {
        let mut rng = Rng::new(5);
        let visc = Viscosity::default();
        for trial in 0..3000 {
            let i: PairParticle = random_particle(&mut rng);
            let js: Vec<PairParticle> = (0..LANES).map(|_| random_particle(&mut rng)).collect();
            let n_valid = trial % (LANES + 1);
            let mut lanes = PairLanes::default();
            macro_rules! fill {
                ($($f:ident),*) => {$(
                    let mut a = [0.0f32; LANES];
                    for k in 0..LANES { a[k] = js[k].$f; }
                    // Lanes past the tail hold an interacting particle (i itself moved a
                    // little): only the mask can hide them.
                    for v in a.iter_mut().skip(n_valid) { *v = i.$f * 1.001; }
                    lanes.$f = Vf::new(a);
                )*};
            }
            fill!(x, y, z, vx, vy, vz, h, m, rho, p_rho2, c);
            let mut acc = PairRatesLanes::default();
            accumulate_pair_simd(&PairLanes::splat(&i), &lanes, tail_mask(n_valid), visc, &mut acc);
            let sum = |a: Vf| a.to_array().iter().map(|&v| v as f64).sum::<f64>();
            let mut reference = PairRates::default();
            let mut scale = [0.0f64; 5];
            for j in js.iter().take(n_valid) {
                let mut one = PairRates::default();
                accumulate_pair(&i, j, visc, &mut one);
                // Each term is proportional to grad_factor, whose f32 error is a few ulps
                // of its peak 3/(pi h^5) (the cancellation in (2 - q)^2 near the edge).
                // Scale every term as if it sat at that peak.
                let h = 0.5 * (i.h + j.h);
                let r = ((i.x - j.x).powi(2) + (i.y - j.y).powi(2) + (i.z - j.z).powi(2)).sqrt();
                let f = grad_factor(r, h) as f64;
                let f_peak = 3.0 / (std::f64::consts::PI * (h as f64).powi(5));
                let lift = if f != 0.0 { f_peak / f.abs() } else { 0.0 };
                for (s, v) in scale.iter_mut().zip([one.drho, one.ax, one.ay, one.az, one.du]) {
                    *s += v.abs() as f64 * lift;
                }
                accumulate_pair(&i, j, visc, &mut reference);
            }
            let got = [sum(acc.drho), sum(acc.ax), sum(acc.ay), sum(acc.az), sum(acc.du)];
            let want = [reference.drho, reference.ax, reference.ay, reference.az, reference.du];
            for k in 0..5 {
                assert!(
                    (got[k] - want[k] as f64).abs() <= 1e-5 * scale[k].max(1e-30),
                    "trial {trial} component {k}: {} vs {}",
                    got[k],
                    want[k]
                );
            }
            let mu_simd = acc.mu_max.to_array().iter().fold(0.0f32, |a, &b| a.max(b));
            assert!(rel_diff(mu_simd as f64, reference.mu_max as f64, 1e-30) < 1e-5);
        }
    }
}
