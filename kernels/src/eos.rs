//! Equations of state: Tillotson (1962) and the ideal gas.
//!
//! Tillotson, with `eta = rho/rho0`, `mu = eta - 1`, `omega = 1 + u/(E0 eta^2)`,
//! `z = 1/eta - 1` (Melosh 1989, Eqs. AII.3-AII.5; docs/physics.md section 2):
//!
//! ```text
//! compressed or cold:  P_c = (a + b/omega) rho u + A mu + B mu^2
//! hot expanded:        P_e = a rho u + (b rho u/omega + A mu exp(-beta z)) exp(-alpha z^2)
//! rho >= rho0 or u <= Eiv -> P_c;  rho < rho0 and u >= Ecv -> P_e;
//! otherwise P = ((u - Eiv) P_e + (Ecv - u) P_c) / (Ecv - Eiv)
//! ```
//!
//! The sound speed is `c^2 = dP/drho|_u + (P/rho^2) dP/du|_rho` from the analytic
//! derivatives of each branch, evaluated on the raw pressure (no floor); in the hybrid
//! region the derivatives of the blend `P_c + w (P_e - P_c)`, whose `dP/du` includes
//! the weight's own `dw/du = 1/(Ecv - Eiv)`; then floored at `c2_min`
//! (default `A/rho0`, as in SWIFT). Note `dP_c/drho` contains `(A + 2 B mu)/rho0`,
//! not `/rho`: a known slip in some published implementations.
//!
//! A specific energy below zero (which the symmetric energy equation can give a cold
//! particle next to a hot one) enters the Tillotson forms as zero, the cold curve: the
//! evolved energy is left as it is (energy stays conserved), and the forms never come
//! near their pole at `omega = 0`, `u = -E0 eta^2`.
//!
//! The scalar functions work in `f64` and are the reference (the Hugoniot solver needs
//! their precision); the `_simd` twins work in `f32` lanes for the particle loop.

use crate::simd::Vf;

/// Tillotson parameters in SI units (kg/m^3, Pa, J/kg).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Tillotson {
    /// Reference density `rho0` (kg/m^3).
    pub rho0: f64,
    /// Dimensionless `a`.
    pub a: f64,
    /// Dimensionless `b`.
    pub b: f64,
    /// Bulk-modulus-like `A` (Pa).
    pub big_a: f64,
    /// Nonlinear compression `B` (Pa).
    pub big_b: f64,
    /// Energy scale `E0` (J/kg).
    pub e0: f64,
    /// Expanded-state exponent `alpha`.
    pub alpha: f64,
    /// Expanded-state exponent `beta`.
    pub beta: f64,
    /// Specific energy of incipient vaporization `Eiv` (J/kg).
    pub e_iv: f64,
    /// Specific energy of complete vaporization `Ecv` (J/kg).
    pub e_cv: f64,
    /// Floor on the squared sound speed (m^2/s^2); `A/rho0` by default.
    pub c2_min: f64,
}

/// Ideal gas `P = (gamma - 1) rho u`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct IdealGas {
    /// Adiabatic index.
    pub gamma: f64,
}

/// One equation of state of a material.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Eos {
    /// Tillotson (1962).
    Tillotson(Tillotson),
    /// Ideal gas.
    IdealGas(IdealGas),
}

/// Pressure and its partial derivatives on one branch.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Branch {
    /// Pressure (Pa).
    pub p: f64,
    /// `dP/drho` at constant `u` (m^2/s^2).
    pub dp_drho: f64,
    /// `dP/du` at constant `rho` (kg/m^3).
    pub dp_du: f64,
}

impl Branch {
    /// `c^2 = dP/drho + P/rho^2 dP/du`, unfloored.
    pub fn c2(&self, rho: f64) -> f64 {
        self.dp_drho + self.p / (rho * rho) * self.dp_du
    }
}

impl Tillotson {
    /// The compressed/cold branch `P_c` with its analytic derivatives.
    pub fn compressed_branch(&self, rho: f64, u: f64) -> Branch {
        let eta = rho / self.rho0;
        let mu = eta - 1.0;
        let omega = 1.0 + u / (self.e0 * eta * eta);
        let g = self.a + self.b / omega;
        // d(1/omega)/drho = 2 (omega - 1) / (omega^2 rho); d(1/omega)/du = -(omega-1)/(omega^2 u)
        let w1 = (omega - 1.0) / (omega * omega);
        Branch {
            p: g * rho * u + self.big_a * mu + self.big_b * mu * mu,
            dp_drho: g * u + 2.0 * self.b * u * w1 + (self.big_a + 2.0 * self.big_b * mu) / self.rho0,
            dp_du: rho * (g - self.b * w1),
        }
    }

    /// The hot expanded branch `P_e` with its analytic derivatives.
    pub fn expanded_branch(&self, rho: f64, u: f64) -> Branch {
        let eta = rho / self.rho0;
        let mu = eta - 1.0;
        let z = 1.0 / eta - 1.0;
        let omega = 1.0 + u / (self.e0 * eta * eta);
        let w1 = (omega - 1.0) / (omega * omega);
        let ea = (-self.alpha * z * z).exp();
        let eb = (-self.beta * z).exp();
        let inner = self.b * rho * u / omega + self.big_a * mu * eb;
        // dz/drho = -(z + 1)/rho
        let dz = -(z + 1.0) / rho;
        let d_inner =
            self.b * u / omega + 2.0 * self.b * u * w1 + self.big_a * (eb / self.rho0 - mu * self.beta * eb * dz);
        Branch {
            p: self.a * rho * u + inner * ea,
            dp_drho: self.a * u + d_inner * ea + inner * ea * (-2.0 * self.alpha * z * dz),
            dp_du: self.a * rho + self.b * rho * (1.0 / omega - w1) * ea,
        }
    }

    /// Weight of the expanded branch: 0 when compressed or cold, 1 when hot expanded,
    /// linear in `u` between `Eiv` and `Ecv`.
    pub fn expanded_weight(&self, rho: f64, u: f64) -> f64 {
        if rho >= self.rho0 { 0.0 } else { ((u - self.e_iv) / (self.e_cv - self.e_iv)).clamp(0.0, 1.0) }
    }

    /// Pressure `P(rho, u)` in Pa (no tension floor).
    pub fn pressure_from_density_energy(&self, rho: f64, u: f64) -> f64 {
        self.pressure_and_c2(rho, u).0
    }

    /// Pressure (Pa, no floor) and squared sound speed (m^2/s^2, floored at `c2_min`),
    /// of `u` raised to zero ([`Tillotson`]'s cold floor).
    pub fn pressure_and_c2(&self, rho: f64, u: f64) -> (f64, f64) {
        let u = u.max(0.0);
        let we = self.expanded_weight(rho, u);
        let c = self.compressed_branch(rho, u);
        if we == 0.0 {
            return (c.p, c.c2(rho).max(self.c2_min));
        }
        let e = self.expanded_branch(rho, u);
        let dwe = if we < 1.0 { 1.0 / (self.e_cv - self.e_iv) } else { 0.0 };
        let blend = Branch {
            p: c.p + we * (e.p - c.p),
            dp_drho: c.dp_drho + we * (e.dp_drho - c.dp_drho),
            dp_du: c.dp_du + we * (e.dp_du - c.dp_du) + dwe * (e.p - c.p),
        };
        (blend.p, blend.c2(rho).max(self.c2_min))
    }

    /// SIMD twin of [`Tillotson::pressure_and_c2`], returning `(P, c)` in `f32` lanes.
    #[inline]
    pub fn pressure_and_sound_speed_simd(&self, rho: Vf, u: Vf) -> (Vf, Vf) {
        let u = u.max(Vf::ZERO);
        let s = |x: f64| Vf::splat(x as f32);
        let (rho0, a, b) = (s(self.rho0), s(self.a), s(self.b));
        let (big_a, big_b, e0) = (s(self.big_a), s(self.big_b), s(self.e0));
        let inv_rho0 = s(1.0 / self.rho0);
        let eta = rho * inv_rho0;
        let mu = eta - Vf::ONE;
        let omega = Vf::ONE + u / (e0 * eta * eta);
        let inv_omega = Vf::ONE / omega;
        let w1 = (omega - Vf::ONE) * inv_omega * inv_omega;
        let two = Vf::splat(2.0);
        let rho_u = rho * u;
        let inv_rho2 = Vf::ONE / (rho * rho);

        // Compressed branch.
        let g = a + b * inv_omega;
        let pc = g * rho_u + big_a * mu + big_b * mu * mu;
        let dpc_drho = g * u + two * b * u * w1 + (big_a + two * big_b * mu) * inv_rho0;
        let dpc_du = rho * (g - b * w1);
        let c2c = dpc_drho + pc * inv_rho2 * dpc_du;

        // The expanded branch's weight: zero where compressed or below the incipient
        // vaporization energy, which in an impact is most of the particles; where every
        // lane has zero, the blend below would return the compressed branch's bits.
        let we = ((u - s(self.e_iv)) * s(1.0 / (self.e_cv - self.e_iv))).clamp(Vf::ZERO, Vf::ONE);
        let we = rho.simd_ge(rho0).select(Vf::ZERO, we);
        if we.simd_gt(Vf::ZERO).to_bitmask() == 0 {
            return (pc, c2c.max(s(self.c2_min)).sqrt());
        }

        // Expanded branch.
        let z = Vf::ONE / eta - Vf::ONE;
        let ea = (-s(self.alpha) * z * z).exp();
        let eb = (-s(self.beta) * z).exp();
        let inner = b * rho_u * inv_omega + big_a * mu * eb;
        let dz = -(z + Vf::ONE) / rho;
        let d_inner = b * u * inv_omega + two * b * u * w1 + big_a * (eb * inv_rho0 - mu * s(self.beta) * eb * dz);
        let pe = a * rho_u + inner * ea;
        let dpe_drho = a * u + d_inner * ea + inner * ea * (-two * s(self.alpha) * z * dz);
        let dpe_du = a * rho + b * rho * (inv_omega - w1) * ea;

        // The blend of the branches, with the weight's own `dwe/du` in `dP/du`.
        let hybrid = we.simd_gt(Vf::ZERO) & we.simd_lt(Vf::ONE);
        let dwe = hybrid.select(s(1.0 / (self.e_cv - self.e_iv)), Vf::ZERO);
        let p = pc + we * (pe - pc);
        let dp_drho = dpc_drho + we * (dpe_drho - dpc_drho);
        let dp_du = dpc_du + we * (dpe_du - dpc_du) + dwe * (pe - pc);
        let c2 = (dp_drho + p * inv_rho2 * dp_du).max(s(self.c2_min));
        (p, c2.sqrt())
    }
}

impl IdealGas {
    /// `P = (gamma - 1) rho u` (Pa).
    pub fn pressure_from_density_energy(&self, rho: f64, u: f64) -> f64 {
        (self.gamma - 1.0) * rho * u
    }

    /// Pressure and `c^2 = gamma P / rho = gamma (gamma - 1) u` (floored at 0).
    pub fn pressure_and_c2(&self, rho: f64, u: f64) -> (f64, f64) {
        let p = self.pressure_from_density_energy(rho, u);
        (p, (self.gamma * (self.gamma - 1.0) * u).max(0.0))
    }

    /// SIMD twin of [`IdealGas::pressure_and_c2`], returning `(P, c)`.
    #[inline]
    pub fn pressure_and_sound_speed_simd(&self, rho: Vf, u: Vf) -> (Vf, Vf) {
        let gm1 = Vf::splat((self.gamma - 1.0) as f32);
        let p = gm1 * rho * u;
        let c2 = Vf::splat((self.gamma * (self.gamma - 1.0)) as f32) * u;
        (p, c2.max(Vf::ZERO).sqrt())
    }
}

impl Eos {
    /// Pressure `P(rho, u)` in Pa, before any tension floor.
    pub fn pressure_from_density_energy(&self, rho: f64, u: f64) -> f64 {
        match self {
            Eos::Tillotson(t) => t.pressure_from_density_energy(rho, u),
            Eos::IdealGas(g) => g.pressure_from_density_energy(rho, u),
        }
    }

    /// Pressure (Pa, unfloored) and sound speed (m/s, after the `c^2` floor).
    pub fn pressure_and_sound_speed(&self, rho: f64, u: f64) -> (f64, f64) {
        let (p, c2) = match self {
            Eos::Tillotson(t) => t.pressure_and_c2(rho, u),
            Eos::IdealGas(g) => g.pressure_and_c2(rho, u),
        };
        (p, c2.sqrt())
    }

    /// SIMD twin of [`Eos::pressure_and_sound_speed`].
    #[inline]
    pub fn pressure_and_sound_speed_simd(&self, rho: Vf, u: Vf) -> (Vf, Vf) {
        match self {
            Eos::Tillotson(t) => t.pressure_and_sound_speed_simd(rho, u),
            Eos::IdealGas(g) => g.pressure_and_sound_speed_simd(rho, u),
        }
    }

    /// Reference density (kg/m^3); for an ideal gas, none (`None`).
    pub fn rho0(&self) -> Option<f64> {
        match self {
            Eos::Tillotson(t) => Some(t.rho0),
            Eos::IdealGas(_) => None,
        }
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use crate::simd::LANES;
    use crate::testutil::{Rng, rel_diff};

    /// Polycarbonate, Table 1 of Okamoto et al. (2020).
    pub fn polycarbonate() -> Tillotson {
        Tillotson {
            rho0: 1194.0,
            a: 0.5,
            b: 1.0,
            big_a: 9.2e9,
            big_b: 6.9e9,
            e0: 2.0e6,
            alpha: 5.0,
            beta: 5.0,
            e_iv: 0.28e6,
            e_cv: 1.3e6,
            c2_min: 9.2e9 / 1194.0,
        }
    }

    /// Continuity of P through rho = rho0 (at every u) and through u = Eiv, u = Ecv
    /// (at every rho < rho0): the jump across a boundary sampled at +-1e-9 relative
    /// must be of the size of the slope times the step, not a finite step.
    #[test]
    fn tillotson_is_continuous_across_boundaries() {
        let t = polycarbonate();
        let p_scale = t.big_a;
        for k in 0..200 {
            let u = k as f64 * 0.02 * t.e_cv;
            let d = 1e-9 * t.rho0;
            let jump =
                (t.pressure_from_density_energy(t.rho0 + d, u) - t.pressure_from_density_energy(t.rho0 - d, u)).abs();
            assert!(jump < 1e-6 * p_scale, "jump {jump} Pa at rho0, u={u}");
        }
        for k in 1..200 {
            let rho = t.rho0 * k as f64 / 200.0;
            for &ub in &[t.e_iv, t.e_cv] {
                let d = 1e-9 * ub;
                let jump =
                    (t.pressure_from_density_energy(rho, ub + d) - t.pressure_from_density_energy(rho, ub - d)).abs();
                assert!(jump < 1e-6 * p_scale, "jump {jump} Pa at u={ub}, rho={rho}");
            }
        }
    }

    /// Central finite differences of P against the analytic partials, in each region.
    #[test]
    fn tillotson_derivatives_match_finite_differences() {
        let t = polycarbonate();
        let mut rng = Rng::new(7);
        // (rho range, u range) of: compressed, cold expanded, hybrid, hot expanded.
        let regions = [
            (1.0, 3.0, 0.0, 5.0 * t.e_cv),
            (0.2, 1.0, 0.0, t.e_iv),
            (0.2, 1.0, t.e_iv, t.e_cv),
            (0.05, 1.0, t.e_cv, 20.0 * t.e_cv),
        ];
        for (ri, &(r0, r1, u0, u1)) in regions.iter().enumerate() {
            for _ in 0..500 {
                let rho = t.rho0 * rng.uniform(r0, r1);
                let u = rng.uniform(u0, u1);
                let (hr, hu) = (1e-6 * rho, 1e-6 * u.max(1e3));
                // Stay inside one region so the difference does not straddle a boundary.
                if (rho - t.rho0).abs() < 2.0 * hr
                    || (u - t.e_iv).abs() < 2.0 * hu
                    || (u - t.e_cv).abs() < 2.0 * hu
                    || u < 2.0 * hu
                {
                    continue;
                }
                let p = |r: f64, e: f64| t.pressure_from_density_energy(r, e);
                let dpdr = (p(rho + hr, u) - p(rho - hr, u)) / (2.0 * hr);
                let dpdu = (p(rho, u + hu) - p(rho, u - hu)) / (2.0 * hu);
                let we = t.expanded_weight(rho, u);
                let (c, e) = (t.compressed_branch(rho, u), t.expanded_branch(rho, u));
                // In the hybrid region dP/du also has the weight's own derivative.
                let dwe = if we > 0.0 && we < 1.0 { 1.0 / (t.e_cv - t.e_iv) } else { 0.0 };
                let an_r = we * e.dp_drho + (1.0 - we) * c.dp_drho;
                let an_u = we * e.dp_du + (1.0 - we) * c.dp_du + dwe * (e.p - c.p);
                let c2_fd = dpdr + p(rho, u) / (rho * rho) * dpdu;
                let c2_an = an_r + p(rho, u) / (rho * rho) * an_u;
                let c2_scale = t.big_a / t.rho0;
                assert!(rel_diff(dpdr, an_r, c2_scale) < 1e-3, "region {ri} dP/drho rho={rho} u={u}");
                assert!(rel_diff(dpdu, an_u, t.rho0) < 1e-3, "region {ri} dP/du rho={rho} u={u}");
                assert!(rel_diff(c2_fd, c2_an, c2_scale) < 1e-3, "region {ri} c2 rho={rho} u={u}");
                // The code's own c^2 (floored) against the differences of its own P.
                let (_, c2_code) = t.pressure_and_c2(rho, u);
                assert!(
                    rel_diff(c2_fd.max(t.c2_min), c2_code, c2_scale) < 1e-3,
                    "region {ri} code c2 {c2_code} against {c2_fd} rho={rho} u={u}"
                );
            }
        }
    }

    /// A negative energy is the cold curve's, in both twins, however far below the pole.
    #[test]
    fn negative_energy_is_the_cold_curve() {
        let t = polycarbonate();
        for &eta in &[0.5, 1.0, 1.7] {
            let rho = eta * t.rho0;
            let cold = t.pressure_and_c2(rho, 0.0);
            for &u in &[-1e3, -0.5 * t.e0 * eta * eta, -3.0 * t.e0 * eta * eta] {
                assert_eq!(t.pressure_and_c2(rho, u), cold, "eta {eta} u {u}");
                let (p, c) = t.pressure_and_sound_speed_simd(Vf::splat(rho as f32), Vf::splat(u as f32));
                let (p0, c0) = t.pressure_and_sound_speed_simd(Vf::splat(rho as f32), Vf::ZERO);
                assert_eq!((p.to_array(), c.to_array()), (p0.to_array(), c0.to_array()), "eta {eta} u {u}");
            }
        }
    }

    #[test]
    fn sound_speed_floor_applies() {
        let t = polycarbonate();
        // Strongly expanded cold state: raw c^2 is negative, the floor holds.
        let (_, c2) = t.pressure_and_c2(0.3 * t.rho0, 0.0);
        assert_eq!(c2, t.c2_min);
        // At the reference state c^2 = A/rho0 exactly (u = 0).
        let (p, c2) = t.pressure_and_c2(t.rho0, 0.0);
        assert_eq!(p, 0.0);
        assert!(rel_diff(c2, t.big_a / t.rho0, 1.0) < 1e-14);
    }

    #[test]
    fn ideal_gas_is_exact() {
        let g = IdealGas { gamma: 5.0 / 3.0 };
        let (p, c2) = g.pressure_and_c2(2.0, 3.0);
        assert_eq!(p, (5.0 / 3.0 - 1.0) * 2.0 * 3.0);
        assert!(rel_diff(c2, 5.0 / 3.0 * p / 2.0, 1.0) < 1e-15);
        let (ps, cs) = g.pressure_and_sound_speed_simd(Vf::splat(2.0), Vf::splat(3.0));
        assert!(rel_diff(ps.to_array()[0] as f64, p, 1.0) < 2e-7);
        assert!(rel_diff(cs.to_array()[0] as f64, c2.sqrt(), 1.0) < 2e-7);
    }

    /// SIMD f32 against the f64 reference over every region. Tolerance: `P` within
    /// 1e-5 of `max(|P|, A)` (f32 cancellation in `A mu` near rho0 and the f32 `exp`),
    /// `c` within 1e-5 relative.
    #[test]
    fn simd_matches_scalar() {
        let t = polycarbonate();
        let mut rng = Rng::new(11);
        for trial in 0..4000 {
            let mut rho = [0.0f32; LANES];
            let mut u = [0.0f32; LANES];
            // Every fourth batch is all below the incipient vaporization energy, the
            // batches that skip the expanded branch; the others mostly mix the regions.
            let u_max = if trial % 4 == 0 { 0.999 * t.e_iv } else { 4.0 * t.e_cv };
            for k in 0..LANES {
                rho[k] = (t.rho0 * rng.uniform(0.05, 3.0)) as f32;
                u[k] = rng.uniform(0.0, u_max) as f32;
            }
            let (ps, cs) = t.pressure_and_sound_speed_simd(Vf::new(rho), Vf::new(u));
            let (ps, cs) = (ps.to_array(), cs.to_array());
            for k in 0..LANES {
                let (p, c2) = t.pressure_and_c2(rho[k] as f64, u[k] as f64);
                assert!(rel_diff(ps[k] as f64, p, t.big_a) < 1e-5, "P rho={} u={}", rho[k], u[k]);
                assert!(rel_diff(cs[k] as f64, c2.sqrt(), 1.0) < 1e-5, "c rho={} u={}", rho[k], u[k]);
            }
        }
    }
}
