//! Ejection velocities, directions and masses (paper sections 3.3-4, Figs. 11-14, S15).
//!
//! Ejecta: particles above the pre-impact surface moving up faster than a threshold
//! (500 m/s by default; [`crate::particles::ejecta_speed`]). Elevation `theta = atan2(v_z, sqrt(v_x^2 + v_y^2))` from the
//! surface; azimuth `phi = atan2(v_y, -v_x)`, so `phi = 0` is downstream (`-X`) and
//! `phi = 90` is `+Y`, in (-180, 180].

use crate::physics::hugoniot;
use ejecta_kernels::eos::Eos;

/// `(theta, phi)` in degrees of a velocity.
pub fn direction_deg(vx: f64, vy: f64, vz: f64) -> (f64, f64) {
    let theta = vz.atan2((vx * vx + vy * vy).sqrt()).to_degrees();
    let mut phi = vy.atan2(-vx).to_degrees();
    if phi <= -180.0 {
        phi += 360.0;
    }
    (theta, phi)
}

/// Edge component of the 45-degree, 3.56 km/s case at 3.0 us (paper section 3.3):
/// component 1 for `X <= -20 mm`, the kink for `-20 < X <= -15 mm`, component 2 beyond.
pub fn component(x: f64) -> &'static str {
    if x <= -20e-3 {
        "1"
    } else if x <= -15e-3 {
        "kink"
    } else {
        "2"
    }
}

/// The cumulative mass above each speed: for speeds sorted descending, `(v, M(>= v))`
/// with `M` normalized by `norm`; one point per particle.
pub fn cumulative_mass(speeds_masses: &mut [(f64, f64)], norm: f64) -> Vec<(f64, f64)> {
    speeds_masses.sort_by(|a, b| b.0.total_cmp(&a.0));
    let mut sum = 0.0;
    speeds_masses
        .iter()
        .map(|&(v, m)| {
            sum += m;
            (v, sum / norm)
        })
        .collect()
}

/// The lines of Fig. 14 against pressure: `sqrt(2) u_pH(P)` and `2 u_pH(P)` (m/s) at
/// each pressure (Pa), from the library's Hugoniot.
pub fn hugoniot_lines(eos: &Eos, rho0: f64, pressures: &[f64]) -> Vec<(f64, f64, f64)> {
    pressures
        .iter()
        .filter_map(|&p| hugoniot::state_from_pressure(eos, rho0, p).ok().map(|s| (p, 2f64.sqrt() * s.up, 2.0 * s.up)))
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::physics::materials::MaterialLibrary;

    #[test]
    fn angle_conventions() {
        let close = |a: (f64, f64), b: (f64, f64)| (a.0 - b.0).abs() < 1e-9 && (a.1 - b.1).abs() < 1e-9;
        assert!(close(direction_deg(-1.0, 0.0, 0.0), (0.0, 0.0)), "downstream -X: phi 0");
        assert!(close(direction_deg(0.0, 1.0, 0.0), (0.0, 90.0)), "+Y: phi 90");
        assert!(close(direction_deg(1.0, 0.0, 0.0), (0.0, 180.0)), "upstream +X: phi 180, not -180");
        assert!(close(direction_deg(0.0, -1.0, 0.0), (0.0, -90.0)));
        assert!((direction_deg(0.0, 0.0, 1.0).0 - 90.0).abs() < 1e-9, "+Z: theta 90");
        // The four examples of Fig. 12(a): (theta, phi) = (30, +-45), (30, +-135).
        for (th, ph) in [(30.0f64, 45.0f64), (30.0, -45.0), (30.0, 135.0), (30.0, -135.0)] {
            let (t, p) = (th.to_radians(), ph.to_radians());
            let v = (-p.cos() * t.cos(), p.sin() * t.cos(), t.sin());
            assert!(close(direction_deg(v.0, v.1, v.2), (th, ph)), "({th}, {ph})");
        }
        // More: 45 degrees up, downstream and to +Y.
        assert!(close(direction_deg(-1.0, 0.0, 1.0), (45.0, 0.0)));
        assert!(close(direction_deg(-1.0, 1.0, 2f64.sqrt()), (45.0, 45.0)));
        assert!(close(direction_deg(1.0, -1.0, 0.0), (0.0, -135.0)));
    }

    #[test]
    fn cumulative_mass_is_the_exact_step_function() {
        let mut v = vec![(1.0, 2.0), (3.0, 1.0), (2.0, 1.0), (3.0, 0.5)];
        let c = cumulative_mass(&mut v, 2.0);
        assert_eq!(c, vec![(3.0, 0.5), (3.0, 0.75), (2.0, 1.25), (1.0, 2.25)]);
    }

    #[test]
    fn hugoniot_lines_invert_the_hugoniot() {
        let m = MaterialLibrary::builtin().get("polycarbonate").unwrap().clone();
        let rho0 = m.rho0().unwrap();
        for up in [300.0, 1000.0, 2500.0] {
            let p = hugoniot::state_from_particle_velocity(&m.eos, rho0, up).unwrap().p;
            let (_, s2, two) = hugoniot_lines(&m.eos, rho0, &[p])[0];
            assert!((two / 2.0 - up).abs() < 1e-6 * up);
            assert!((s2 / 2f64.sqrt() - up).abs() < 1e-6 * up);
        }
    }
}
