//! Reference solutions of the gas verification cases, computed here (not tabulated).
//!
//! **Sedov-Taylor point blast** (Sedov 1959; Landau & Lifshitz, Fluid Mechanics §106):
//! energy `E` released at a point in gas of density `rho1` at rest and zero pressure
//! drives a strong spherical shock at `R(t) = xi0 (E t^2 / rho1)^(1/5)`. Behind it the
//! flow is self-similar in `eta = r/R`; with the shock speed `D = dR/dt = 2R/(5t)`,
//!
//! ```text
//! v = D eta V(eta),   rho = rho1 G(eta),   c^2 = D^2 eta^2 Z(eta),   P = rho c^2 / gamma
//! ```
//!
//! Mass, momentum and entropy conservation give three linear equations for the
//! derivatives with respect to `s = ln eta` (`'` below):
//!
//! ```text
//! (V - 1) G'/G + V'                         = -3 V
//! (Z/gamma) G'/G + (V - 1) V' + Z'/gamma    = 5V/2 - V^2 - 2Z/gamma
//! (V - 1)(1 - gamma) G'/G + (V - 1) Z'/Z    = 5 - 2V
//! ```
//!
//! integrated inward from the strong-shock jump `V = 2/(gamma+1)`,
//! `G = (gamma+1)/(gamma-1)`, `Z = 2 gamma (gamma-1)/(gamma+1)^2` at `eta = 1` (RK4 in
//! `s`). The energy integral fixes `xi0`:
//! `1 = (16 pi / 25) xi0^5 \int_0^1 G eta^4 (V^2/2 + Z/(gamma (gamma-1))) d eta`.
//!
//! **Noh implosion** (Noh 1987): gas of density `rho0` and zero pressure streaming at
//! speed `v0` towards the origin. In 3D the shock moves out at `v0 (gamma-1)/2`
//! (`t/3` for `gamma = 5/3`, `v0 = 1`); inside it the gas is at rest with density
//! `rho0 ((gamma+1)/(gamma-1))^3` (64 for `gamma = 5/3`); outside it
//! `rho = rho0 (1 + v0 t / r)^2`.

/// The Sedov-Taylor similarity solution for one `gamma`.
#[derive(Clone, Debug)]
pub struct Sedov {
    /// Adiabatic index.
    pub gamma: f64,
    /// `R = xi0 (E t^2 / rho1)^(1/5)`.
    pub xi0: f64,
    /// Samples from the shock inward: `eta, V, G, Z` (eta decreasing from 1).
    samples: Vec<[f64; 4]>,
}

impl Sedov {
    /// Integrates the similarity equations for `gamma > 1`.
    pub fn new(gamma: f64) -> Self {
        let g = gamma;
        let rhs = |y: [f64; 3]| -> Option<[f64; 3]> {
            let [v, _, z] = y;
            // Unknowns a = G'/G, b = V', c = Z'.
            let m = [[v - 1.0, 1.0, 0.0], [z / g, v - 1.0, 1.0 / g], [(v - 1.0) * (1.0 - g), 0.0, (v - 1.0) / z]];
            let r = [-3.0 * v, 2.5 * v - v * v - 2.0 * z / g, 5.0 - 2.0 * v];
            let det = det3(&m);
            if det.abs() < 1e-300 || !det.is_finite() {
                return None;
            }
            let col = |k: usize| {
                let mut mk = m;
                for row in 0..3 {
                    mk[row][k] = r[row];
                }
                det3(&mk) / det
            };
            let (a, b, c) = (col(0), col(1), col(2));
            // y = (V, ln G, Z).
            Some([b, a, c])
        };
        let mut y = [2.0 / (g + 1.0), ((g + 1.0) / (g - 1.0)).ln(), 2.0 * g * (g - 1.0) / (g + 1.0).powi(2)];
        let mut s = 0.0f64;
        let ds = -1e-4;
        let mut samples = vec![[1.0, y[0], y[1].exp(), y[2]]];
        // Down to eta = e^-8 (3e-4): the centre holds no mass or energy to speak of.
        while s > -8.0 {
            let step = |y: [f64; 3], k: [f64; 3], f: f64| [y[0] + f * k[0], y[1] + f * k[1], y[2] + f * k[2]];
            let Some(k1) = rhs(y) else { break };
            let Some(k2) = rhs(step(y, k1, 0.5 * ds)) else { break };
            let Some(k3) = rhs(step(y, k2, 0.5 * ds)) else { break };
            let Some(k4) = rhs(step(y, k3, ds)) else { break };
            let next: [f64; 3] = std::array::from_fn(|i| y[i] + ds / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]));
            if next.iter().any(|v| !v.is_finite()) {
                break;
            }
            y = next;
            s += ds;
            samples.push([s.exp(), y[0], y[1].exp(), y[2]]);
        }
        // Energy integral by the trapezoid rule over the samples.
        let integrand = |p: &[f64; 4]| p[2] * p[0].powi(4) * (0.5 * p[1] * p[1] + p[3] / (g * (g - 1.0)));
        let integral: f64 =
            samples.windows(2).map(|w| 0.5 * (integrand(&w[0]) + integrand(&w[1])) * (w[0][0] - w[1][0])).sum();
        let xi0 = (25.0 / (16.0 * std::f64::consts::PI * integral)).powf(0.2);
        Sedov { gamma, xi0, samples }
    }

    /// Shock radius (m) at time `t` (s) for energy `e` (J) in gas of density `rho1`.
    pub fn shock_radius(&self, e: f64, rho1: f64, t: f64) -> f64 {
        self.xi0 * (e * t * t / rho1).powf(0.2)
    }

    /// Density, radial velocity and pressure (SI) at radius `r` and time `t`.
    pub fn state(&self, e: f64, rho1: f64, t: f64, r: f64) -> (f64, f64, f64) {
        let big_r = self.shock_radius(e, rho1, t);
        let eta = r / big_r;
        if eta >= 1.0 {
            return (rho1, 0.0, 0.0);
        }
        let d = 0.4 * big_r / t;
        // Samples run in decreasing eta; find the bracketing pair.
        let k = self.samples.partition_point(|p| p[0] > eta).clamp(1, self.samples.len() - 1);
        let (a, b) = (&self.samples[k - 1], &self.samples[k]);
        let f = if a[0] > b[0] { (a[0] - eta) / (a[0] - b[0]) } else { 0.0 };
        let lerp = |i: usize| a[i] + f * (b[i] - a[i]);
        let (v, g, z) = (lerp(1), lerp(2), lerp(3));
        let rho = rho1 * g;
        (rho, d * eta * v, rho * d * d * eta * eta * z / self.gamma)
    }
}

fn det3(m: &[[f64; 3]; 3]) -> f64 {
    m[0][0] * (m[1][1] * m[2][2] - m[1][2] * m[2][1]) - m[0][1] * (m[1][0] * m[2][2] - m[1][2] * m[2][0])
        + m[0][2] * (m[1][0] * m[2][1] - m[1][1] * m[2][0])
}

/// The Noh solution: density (and the shock radius) at radius `r`, time `t`.
#[derive(Clone, Copy, Debug)]
pub struct Noh {
    /// Adiabatic index.
    pub gamma: f64,
    /// Initial density.
    pub rho0: f64,
    /// Inflow speed (m/s).
    pub v0: f64,
}

impl Noh {
    /// Shock radius at `t`: `v0 (gamma - 1)/2 t`.
    pub fn shock_radius(&self, t: f64) -> f64 {
        0.5 * (self.gamma - 1.0) * self.v0 * t
    }

    /// Post-shock density `rho0 ((gamma+1)/(gamma-1))^3`.
    pub fn plateau(&self) -> f64 {
        self.rho0 * ((self.gamma + 1.0) / (self.gamma - 1.0)).powi(3)
    }

    /// Density, radial velocity and pressure at `r`, `t`: at rest behind the shock with
    /// all the inflow's kinetic energy turned into heat (`u = v0^2/2`), cold inflow
    /// ahead of it.
    pub fn state(&self, t: f64, r: f64) -> (f64, f64, f64) {
        if r < self.shock_radius(t) {
            let rho = self.plateau();
            (rho, 0.0, (self.gamma - 1.0) * rho * 0.5 * self.v0 * self.v0)
        } else {
            (self.rho0 * (1.0 + self.v0 * t / r).powi(2), -self.v0, 0.0)
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Published constants: xi0 = 1.1517 for gamma = 5/3 and 1.0328 for 1.4
    /// (Kamm & Timmes 2007), to the 4 digits they give.
    #[test]
    fn sedov_constant_matches_the_literature() {
        assert!((Sedov::new(5.0 / 3.0).xi0 - 1.1517).abs() < 5e-4, "{}", Sedov::new(5.0 / 3.0).xi0);
        assert!((Sedov::new(1.4).xi0 - 1.0328).abs() < 5e-4, "{}", Sedov::new(1.4).xi0);
    }

    /// The profile: the strong-shock jump at the front, and the mass inside the shock
    /// equals the swept-up mass `4/3 pi R^3 rho1` (to 0.5%, the trapezoid rule).
    #[test]
    fn sedov_profile_conserves_the_swept_mass() {
        let s = Sedov::new(5.0 / 3.0);
        let (e, rho1, t) = (1.0, 1.0, 0.05);
        let r = s.shock_radius(e, rho1, t);
        let (rho, v, p) = s.state(e, rho1, t, r * (1.0 - 1e-9));
        let d = 0.4 * r / t;
        assert!((rho / 4.0 - 1.0).abs() < 1e-6);
        assert!((v / (0.75 * d) - 1.0).abs() < 1e-6);
        assert!((p / (0.75 * rho1 * d * d) - 1.0).abs() < 1e-6);
        let n = 4000;
        let mass: f64 = (0..n)
            .map(|k| {
                let rr = (k as f64 + 0.5) / n as f64 * r;
                4.0 * std::f64::consts::PI * rr * rr * s.state(e, rho1, t, rr).0 * r / n as f64
            })
            .sum();
        let swept = 4.0 / 3.0 * std::f64::consts::PI * r.powi(3) * rho1;
        assert!((mass / swept - 1.0).abs() < 5e-3, "mass {mass} vs swept {swept}");
    }

    #[test]
    fn noh_plateau_is_64_for_five_thirds() {
        let n = Noh { gamma: 5.0 / 3.0, rho0: 1.0, v0: 1.0 };
        assert!((n.plateau() - 64.0).abs() < 1e-9);
        assert!((n.shock_radius(0.6) - 0.2).abs() < 1e-12);
        assert!((n.state(0.6, 0.4).0 - 6.25).abs() < 1e-12);
        assert!((n.state(0.6, 0.1).2 - 64.0 / 3.0).abs() < 1e-9);
    }
}
