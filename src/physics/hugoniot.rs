//! Rankine-Hugoniot jump from rest for any equation of state (docs/physics.md section 2).
//!
//! From `(rho0, u0 = 0, P0 = 0)` and particle velocity `u_p`, the shocked state obeys
//! (mass, momentum, energy):
//!
//! ```text
//! rho = rho0 U_s / (U_s - u_p),   P = rho0 U_s u_p,   u = u_p^2 / 2
//! ```
//!
//! Eliminating `U_s = u_p rho / (rho - rho0)`, the density is the root of
//! `g(rho) = P(rho, u_p^2/2) - rho0 rho u_p^2 / (rho - rho0)`, which tends to `-inf` as
//! `rho -> rho0+`. We scan `mu = rho/rho0 - 1` on a logarithmic grid for the first sign
//! change (the weakest shock: the physical branch) and bisect it to machine precision.
//! The inverse `u_pH(P)` bisects `u_p` on the monotonic `P(u_p)`. Both return an error,
//! never a silently unconverged value.

use ejecta_kernels::eos::Eos;

/// One shocked state, SI units.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct HugoniotState {
    /// Particle velocity (m/s).
    pub up: f64,
    /// Shock velocity (m/s).
    pub us: f64,
    /// Pressure (Pa).
    pub p: f64,
    /// Density (kg/m^3).
    pub rho: f64,
    /// Specific internal energy (J/kg).
    pub u: f64,
}

/// Why a Hugoniot state could not be found.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum HugoniotError {
    /// The input is not a positive finite number.
    #[error("{what} must be positive and finite, got {value}")]
    BadInput {
        /// Which input.
        what: &'static str,
        /// Its value.
        value: f64,
    },
    /// No root was bracketed in the search range.
    #[error("no Hugoniot state found for {what} = {value} (searched rho/rho0 up to {max_compression})")]
    NotBracketed {
        /// Which input.
        what: &'static str,
        /// Its value.
        value: f64,
        /// Largest compression tried.
        max_compression: f64,
    },
}

const MU_MIN: f64 = 1e-12;
const MU_MAX: f64 = 1e4;
const SCAN_POINTS: usize = 800;
const BISECTIONS: usize = 200;

fn check(what: &'static str, value: f64) -> Result<f64, HugoniotError> {
    if value.is_finite() && value > 0.0 { Ok(value) } else { Err(HugoniotError::BadInput { what, value }) }
}

/// The shocked state for particle velocity `up` (m/s), from rest at density `rho0`.
pub fn state_from_particle_velocity(eos: &Eos, rho0: f64, up: f64) -> Result<HugoniotState, HugoniotError> {
    let rho0 = check("reference density", rho0)?;
    let up = check("particle velocity", up)?;
    let u = 0.5 * up * up;
    let g = |mu: f64| {
        let rho = rho0 * (1.0 + mu);
        eos.pressure_from_density_energy(rho, u) - rho0 * rho * up * up / (rho - rho0)
    };
    let ratio = (MU_MAX / MU_MIN).powf(1.0 / SCAN_POINTS as f64);
    let mut lo = MU_MIN;
    let mut g_lo = g(lo);
    let mut bracket = None;
    for _ in 0..SCAN_POINTS {
        let hi = lo * ratio;
        let g_hi = g(hi);
        if g_lo < 0.0 && g_hi >= 0.0 {
            bracket = Some((lo, hi));
            break;
        }
        (lo, g_lo) = (hi, g_hi);
    }
    let (mut a, mut b) = bracket.ok_or(HugoniotError::NotBracketed {
        what: "particle velocity",
        value: up,
        max_compression: 1.0 + MU_MAX,
    })?;
    for _ in 0..BISECTIONS {
        let m = 0.5 * (a + b);
        if m <= a || m >= b {
            break;
        }
        if g(m) < 0.0 { a = m } else { b = m }
    }
    let mu = 0.5 * (a + b);
    let rho = rho0 * (1.0 + mu);
    let us = up * rho / (rho - rho0);
    Ok(HugoniotState { up, us, p: rho0 * us * up, rho, u })
}

/// Same-material planar impact at speed `v`: the state at `u_p = v/2`.
pub fn planar_impact(eos: &Eos, rho0: f64, v: f64) -> Result<HugoniotState, HugoniotError> {
    check("impact speed", v)?;
    state_from_particle_velocity(eos, rho0, 0.5 * v)
}

/// The inverse `u_pH(P)`: the shocked state whose pressure is `p` (Pa).
pub fn state_from_pressure(eos: &Eos, rho0: f64, p: f64) -> Result<HugoniotState, HugoniotError> {
    let p = check("pressure", p)?;
    let not_found = HugoniotError::NotBracketed { what: "pressure", value: p, max_compression: 1.0 + MU_MAX };
    // P(u_p) is increasing; grow the upper bracket by decades from 1 mm/s.
    let (mut lo, mut hi) = (1e-3, 1e-3);
    loop {
        let s = state_from_particle_velocity(eos, rho0, hi)?;
        if s.p >= p {
            break;
        }
        lo = hi;
        hi *= 10.0;
        if hi > 1e8 {
            return Err(not_found);
        }
    }
    if lo == hi {
        lo = 0.0;
    }
    for _ in 0..BISECTIONS {
        let m = 0.5 * (lo + hi);
        if m <= lo || m >= hi {
            break;
        }
        if state_from_particle_velocity(eos, rho0, m)?.p < p { lo = m } else { hi = m }
    }
    state_from_particle_velocity(eos, rho0, 0.5 * (lo + hi))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::physics::materials::MaterialLibrary;
    use ejecta_kernels::eos::IdealGas;

    fn polycarbonate() -> (Eos, f64) {
        let m = MaterialLibrary::builtin().get("polycarbonate").unwrap().clone();
        (m.eos, m.rho0().unwrap())
    }

    #[test]
    fn jump_conditions_hold() {
        let (eos, rho0) = polycarbonate();
        for &up in &[10.0, 300.0, 1000.0, 2500.0, 8000.0] {
            let s = state_from_particle_velocity(&eos, rho0, up).unwrap();
            // Mass and momentum by construction; the EOS must agree with the momentum P.
            let p_eos = eos.pressure_from_density_energy(s.rho, s.u);
            assert!((p_eos - s.p).abs() < 1e-9 * s.p, "up={up}: P_eos {p_eos} vs {}", s.p);
            assert!((s.rho * (s.us - s.up) - rho0 * s.us).abs() < 1e-9 * rho0 * s.us);
            assert!(s.us > s.up && s.rho > rho0);
        }
    }

    #[test]
    fn inverse_recovers_particle_velocity() {
        let (eos, rho0) = polycarbonate();
        for k in 1..40 {
            let up = 50.0 * k as f64 * 1.3f64.powi(k / 4);
            let p = state_from_particle_velocity(&eos, rho0, up).unwrap().p;
            let back = state_from_pressure(&eos, rho0, p).unwrap().up;
            assert!((back - up).abs() < 1e-6 * up, "up={up}: back {back}");
        }
    }

    #[test]
    fn ideal_gas_strong_shock_limit() {
        for &gamma in &[5.0 / 3.0, 1.4, 1.1] {
            let eos = Eos::IdealGas(IdealGas { gamma });
            let s = state_from_particle_velocity(&eos, 1.0, 100.0).unwrap();
            let want = (gamma + 1.0) / (gamma - 1.0);
            assert!((s.rho - want).abs() < 1e-9 * want, "gamma={gamma}: {} vs {want}", s.rho);
            // U_s = (gamma + 1)/2 u_p for a strong shock into cold gas.
            assert!((s.us - 0.5 * (gamma + 1.0) * 100.0).abs() < 1e-7 * s.us);
        }
    }

    /// The measured polycarbonate Hugoniot is close to U_s = 2.33 + 1.57 u_p km/s
    /// (LASL data); the Tillotson fit should stay within ~15% of it over 0.5-3 km/s.
    #[test]
    fn tillotson_is_close_to_measured_hugoniot() {
        let (eos, rho0) = polycarbonate();
        for &up in &[500.0, 1000.0, 2000.0, 3000.0] {
            let s = state_from_particle_velocity(&eos, rho0, up).unwrap();
            let lasl = 2330.0 + 1.57 * up;
            assert!((s.us / lasl - 1.0).abs() < 0.15, "up={up}: Us {} vs LASL {lasl}", s.us);
        }
    }

    #[test]
    fn bad_input_is_an_error() {
        let (eos, rho0) = polycarbonate();
        assert!(matches!(state_from_particle_velocity(&eos, rho0, -1.0), Err(HugoniotError::BadInput { .. })));
        assert!(matches!(state_from_pressure(&eos, rho0, f64::NAN), Err(HugoniotError::BadInput { .. })));
        assert!(state_from_pressure(&eos, rho0, 1e30).is_err());
    }
}
