//! Initial conditions (docs/physics.md section 4; paper section 2.2, Table 2).
//!
//! Equal-mass particles on a face-centred cubic lattice of cube side `a` (sites at
//! `origin + (a/2)(i, j, k)` with `i + j + k` even: four per cube), `m = rho a^3 / 4`,
//! `h0 = eta (m/rho)^(1/3)`. The paper's impact: a sphere of `n_imp` particles,
//! `a = (4 V_p / n_imp)^(1/3)`, whose centre is at `(0, 0, r_p)` at `t = 0` and moves
//! along `d = (-cos theta, 0, -sin theta)`; the run starts earlier, the centre moved
//! back along `-d` by `v_i |t_start|`. The target is a half sphere, flat face up, whose
//! top lattice plane lies `a/4` below `z = 0` with a site under the impact point.

use crate::config::{Config, Shape};
use crate::particles::Particles;
use crate::physics::materials::{Material, MaterialLibrary};
use crate::solver::Planes;
use ejecta_kernels::kernel::{SUPPORT, w};
use glam::DVec3;

/// A body ready to fill: SI units, material resolved.
#[derive(Clone, Debug)]
pub struct Body {
    /// Label.
    pub name: String,
    /// Shape.
    pub shape: Shape,
    /// Index into [`Setup::materials`].
    pub mat: u8,
    /// Centre (sphere, half-sphere) or lower corner (box), m.
    pub lo: DVec3,
    /// Upper corner (box), m.
    pub hi: DVec3,
    /// Radius (sphere, half-sphere), m.
    pub radius: f64,
    /// A lattice site, m.
    pub origin: DVec3,
    /// Velocity, m/s.
    pub velocity: DVec3,
    /// Specific internal energy, J/kg.
    pub u: f64,
    /// Density, kg/m^3.
    pub rho: f64,
}

/// The resolved initial conditions of a run.
#[derive(Clone, Debug)]
pub struct Setup {
    /// FCC cube side `a` (m).
    pub spacing: f64,
    /// The run's materials; particle field `mat` indexes this list.
    pub materials: Vec<Material>,
    /// Bodies, in id order (the particles of body 0 come first).
    pub bodies: Vec<Body>,
    /// Start time (s).
    pub t_start: f64,
    /// End time (s).
    pub t_end: f64,
    /// Impact speed (m/s) when the run is an `[impact]`.
    pub impact_speed: Option<f64>,
    /// Projectile direction `d` when the run is an `[impact]`.
    pub impact_direction: Option<DVec3>,
    /// Mirror planes: only the sites with `x >= 0` (plane x) and `y >= 0` (plane y) are
    /// particles, the rest their images ([`Planes`]).
    pub planes: Planes,
}

impl Body {
    fn contains(&self, p: DVec3) -> bool {
        match self.shape {
            Shape::Sphere => (p - self.lo).length_squared() <= self.radius * self.radius,
            Shape::HalfSphere => p.z <= self.lo.z && (p - self.lo).length_squared() <= self.radius * self.radius,
            Shape::Box => p.cmpge(self.lo).all() && p.cmple(self.hi).all(),
        }
    }

    fn bounds(&self) -> (DVec3, DVec3) {
        match self.shape {
            Shape::Sphere | Shape::HalfSphere => (self.lo - self.radius, self.lo + self.radius),
            Shape::Box => (self.lo, self.hi),
        }
    }

    /// Its volume (m^3).
    fn volume(&self) -> f64 {
        let ball = 4.0 / 3.0 * std::f64::consts::PI * self.radius.powi(3);
        match self.shape {
            Shape::Sphere => ball,
            Shape::HalfSphere => 0.5 * ball,
            Shape::Box => (self.hi - self.lo).max(DVec3::ZERO).element_product(),
        }
    }

    /// Visits every lattice site inside the body, in a fixed order.
    pub fn for_each_site(&self, a: f64, mut f: impl FnMut(DVec3)) {
        let half = 0.5 * a;
        let (lo, hi) = self.bounds();
        let i_lo = ((lo - self.origin) / half).floor();
        let i_hi = ((hi - self.origin) / half).ceil();
        for k in i_lo.z as i64..=i_hi.z as i64 {
            for j in i_lo.y as i64..=i_hi.y as i64 {
                for i in i_lo.x as i64..=i_hi.x as i64 {
                    if (i + j + k).rem_euclid(2) != 0 {
                        continue;
                    }
                    let p = self.origin + half * DVec3::new(i as f64, j as f64, k as f64);
                    if self.contains(p) {
                        f(p);
                    }
                }
            }
        }
    }
}

/// The kernel sum `sum_j m W(r_j, h)` (self included) at a site of an unbounded FCC
/// lattice of particles of mass `m` at density `rho` (cube side `(4 m / rho)^(1/3)`,
/// the lattice [`Setup::build`] fills bodies with): the kernel sum of an interior
/// particle, against which the `kernel_sum` start of a continuity density measures a
/// free-surface particle's deficit (`solver::Solver::from_setup`).
pub fn fcc_kernel_sum(m: f64, rho: f64, h: f64) -> f64 {
    let half = 0.5 * (4.0 * m / rho).cbrt();
    let reach = (SUPPORT as f64 * h / half).ceil() as i64;
    let mut sum = 0.0;
    for k in -reach..=reach {
        for j in -reach..=reach {
            for i in -reach..=reach {
                if (i + j + k).rem_euclid(2) == 0 {
                    let r = half * ((i * i + j * j + k * k) as f64).sqrt();
                    sum += w(r as f32, h as f32) as f64;
                }
            }
        }
    }
    m * sum
}

fn mm(v: [f64; 3]) -> DVec3 {
    DVec3::from_array(v) * 1e-3
}

impl Setup {
    /// Resolves a validated config against its material library.
    pub fn from_config(cfg: &Config, lib: &MaterialLibrary) -> Setup {
        let mut materials: Vec<Material> = Vec::new();
        let mat_index = |materials: &mut Vec<Material>, name: &str| -> u8 {
            if let Some(k) = materials.iter().position(|m| m.name == name) {
                return k as u8;
            }
            materials.push(lib.get(name).expect("validated config names known materials").clone());
            (materials.len() - 1) as u8
        };
        let t_start = cfg.run.t_start_us * 1e-6;
        let mut bodies = Vec::new();
        let mut spacing = cfg.lattice.as_ref().map(|l| l.spacing_mm * 1e-3);
        let (mut impact_speed, mut impact_direction) = (None, None);
        if let Some(imp) = &cfg.impact {
            let rp = imp.projectile_radius_mm * 1e-3;
            let v = imp.speed_km_s * 1e3;
            let theta = imp.angle_deg.to_radians();
            // cos(pi/2) is 6e-17 in f64: a vertical impact is made exactly vertical, so
            // that its lattice is its own mirror image about x = 0 to the bit.
            let cos = if imp.angle_deg == 90.0 { 0.0 } else { theta.cos() };
            let d = DVec3::new(-cos, 0.0, -theta.sin());
            let vp = 4.0 / 3.0 * std::f64::consts::PI * rp.powi(3);
            let a = (4.0 * vp / imp.n_imp).cbrt();
            spacing = Some(a);
            // At t = 0 the sphere touches z = 0 at the origin; at t_start (< 0) it is
            // |t_start| v earlier along its path (config validation keeps t_start <= 0).
            let centre = DVec3::new(0.0, 0.0, rp) + d * v * t_start;
            let pm = mat_index(&mut materials, &imp.projectile_material);
            let rho_p = materials[pm as usize].rho0().expect("validated: solid");
            bodies.push(Body {
                name: "projectile".into(),
                shape: Shape::Sphere,
                mat: pm,
                lo: centre,
                hi: centre,
                radius: rp,
                origin: centre,
                velocity: d * v,
                u: 0.0,
                rho: rho_p,
            });
            let tm = mat_index(&mut materials, &imp.target_material);
            let rho_t = materials[tm as usize].rho0().expect("validated: solid");
            let tc = mm(imp.target_centre_mm.expect("validated: resolved"));
            bodies.push(Body {
                name: "target".into(),
                shape: Shape::HalfSphere,
                mat: tm,
                lo: tc,
                hi: tc,
                radius: imp.target_radius_mm * 1e-3,
                origin: DVec3::new(0.0, 0.0, tc.z - 0.25 * a),
                velocity: DVec3::ZERO,
                u: 0.0,
                rho: rho_t,
            });
            impact_speed = Some(v);
            impact_direction = Some(d);
        }
        let a = spacing.expect("validated: a lattice spacing exists");
        for b in &cfg.bodies {
            let mat = mat_index(&mut materials, &b.material);
            let rho = b.rho_kg_m3.or(materials[mat as usize].rho0()).expect("validated: density known");
            let (lo, hi, radius) = match b.shape {
                Shape::Sphere | Shape::HalfSphere => {
                    let c = mm(b.centre_mm.expect("validated"));
                    (c, c, b.radius_mm.expect("validated") * 1e-3)
                }
                Shape::Box => (mm(b.min_mm.expect("validated")), mm(b.max_mm.expect("validated")), 0.0),
            };
            let origin = match (b.lattice_origin_mm, b.shape) {
                (Some(o), _) => mm(o),
                (None, Shape::Sphere) => lo,
                (None, Shape::HalfSphere) => lo - DVec3::new(0.0, 0.0, 0.25 * a),
                (None, Shape::Box) => lo + 0.25 * a,
            };
            bodies.push(Body {
                name: b.name.clone(),
                shape: b.shape,
                mat,
                lo,
                hi,
                radius,
                origin,
                velocity: DVec3::from_array(b.velocity_km_s) * 1e3,
                u: b.u_mj_kg * 1e6,
                rho,
            });
        }
        Setup {
            spacing: a,
            materials,
            bodies,
            t_start,
            t_end: cfg.run.t_end_us * 1e-6,
            impact_speed,
            impact_direction,
            planes: Planes::NONE,
        }
    }

    /// The particle count the bodies' volumes give (four sites per lattice cube),
    /// without visiting the lattice: within a few surface layers of [`Setup::count`],
    /// and finite and quick however fine the lattice.
    pub fn volume_count(&self) -> f64 {
        let per_site = self.spacing.powi(3) / 4.0;
        self.bodies.iter().map(|b| self.planes.share() * b.volume() / per_site).sum()
    }

    /// Particles per body, without building them.
    pub fn count(&self) -> Vec<usize> {
        self.bodies
            .iter()
            .map(|b| {
                let mut n = 0;
                b.for_each_site(self.spacing, |s| n += self.kept(s) as usize);
                n
            })
            .collect()
    }

    /// The initial smoothing length `h0 = eta (m/rho)^(1/3)` of every particle (m): with
    /// `m = rho a^3/4` on the lattice it is `eta (a^3/4)^(1/3)` in every body.
    pub fn h0(&self, eta: f64) -> f32 {
        let a = self.spacing;
        (eta * (a * a * a / 4.0).cbrt()) as f32
    }

    /// This set-up on the kept side of the mirror `planes`, or what makes it not its own
    /// mirror image about one of them: a body's centre or faces, its lattice origin (a
    /// site on the plane makes the lattice its own image) or its velocity off the plane.
    pub fn with_planes(mut self, planes: Planes) -> Result<Setup, String> {
        // A ghost's id is `n * image + id` with `image` up to 3: 4 n must fit in 32 bits.
        let kept = self.volume_count() * planes.share();
        if !planes.is_empty() && kept * 4.0 > u32::MAX as f64 {
            let most = u32::MAX / 4;
            return Err(format!(
                "about {kept:.3e} particles, and with mirror planes at most {most} (32-bit ghost ids)"
            ));
        }
        for axis in (0..2).filter(|&a| planes.has(a)) {
            let c = ["x", "y"][axis];
            for b in &self.bodies {
                let why = if b.lo[axis] != -b.hi[axis] {
                    let (lo, hi) = (b.lo[axis] * 1e3, b.hi[axis] * 1e3);
                    match b.shape {
                        Shape::Box => Some(format!("its faces are at {c} = {lo} and {hi} mm")),
                        _ => Some(format!("its centre is at {c} = {lo} mm")),
                    }
                } else if b.origin[axis] != 0.0 {
                    let at = b.origin[axis] * 1e3;
                    Some(format!("its lattice has a site at {c} = {at} mm, none at {c} = 0 (set lattice_origin_mm)"))
                } else if b.velocity[axis] != 0.0 {
                    Some(format!("it moves at v_{c} = {} km/s", b.velocity[axis] * 1e-3))
                } else {
                    None
                };
                if let Some(why) = why {
                    return Err(format!("body '{}' is not symmetric about the plane {c} = 0: {why}", b.name));
                }
            }
        }
        self.planes = planes;
        Ok(self)
    }

    /// Whether the site `s` is a particle: on the kept side of every mirror plane.
    fn kept(&self, s: DVec3) -> bool {
        !(self.planes.has(0) && s.x < 0.0 || self.planes.has(1) && s.y < 0.0)
    }

    /// Builds the particles in id order (body by body), with `h = h0` ([`Setup::h0`]).
    pub fn build(&self, eta: f64) -> Particles {
        let n: usize = self.count().iter().sum();
        let mut p = Particles::zeroed(n);
        let a = self.spacing;
        let h = self.h0(eta);
        let mut k = 0;
        for b in &self.bodies {
            let m = b.rho * a * a * a / 4.0;
            b.for_each_site(a, |s| {
                if !self.kept(s) {
                    return;
                }
                p.x[k] = s.x as f32;
                p.y[k] = s.y as f32;
                p.z[k] = s.z as f32;
                p.vx[k] = b.velocity.x as f32;
                p.vy[k] = b.velocity.y as f32;
                p.vz[k] = b.velocity.z as f32;
                p.rho[k] = b.rho as f32;
                p.u[k] = b.u as f32;
                p.m[k] = m as f32;
                p.h[k] = h;
                p.id[k] = k as u32;
                p.mat[k] = b.mat;
                k += 1;
            });
        }
        debug_assert_eq!(k, n);
        p
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::path::Path;

    fn impact(n_imp: f64, angle: f64) -> Setup {
        let text =
            format!("[run]\nt_end_us = 4.8\n[impact]\nspeed_km_s = 3.56\nangle_deg = {angle}\nn_imp = {n_imp}\n");
        let lib = MaterialLibrary::builtin();
        let (cfg, lib) = Config::parse(&text, Path::new("t.toml"), &lib).unwrap();
        Setup::from_config(&cfg, &lib)
    }

    /// A box needs a lattice site on the plane and no speed across it to be its own
    /// mirror image; each lack is named.
    #[test]
    fn mirror_planes_need_a_symmetric_set_up() {
        let body = |extra: &str| {
            let text = format!(
                "[run]\nt_start_us = 0.0\nt_end_us = 0.1\n[lattice]\nspacing_mm = 0.1\n[[body]]\nname = \"slab\"\n\
                 shape = \"box\"\nmaterial = \"polycarbonate\"\nmin_mm = [-1.0, -1.0, -1.0]\nmax_mm = [1.0, 1.0, 0.0]\n{extra}"
            );
            let (cfg, lib) = Config::parse(&text, Path::new("t.toml"), &MaterialLibrary::builtin()).unwrap();
            Setup::from_config(&cfg, &lib)
        };
        let y = Planes(2);
        let err = body("").with_planes(y).unwrap_err();
        assert!(err.contains("'slab'") && err.contains("lattice_origin_mm"), "{err}");
        let on_plane = "lattice_origin_mm = [-0.975, 0.0, -0.975]\n";
        let kept = body(on_plane).with_planes(y).unwrap();
        let full = body(on_plane);
        let (k, f) = (kept.count()[0], full.count()[0]);
        // The lattice planes y = 0, +-a/2, ...: the kept side holds the plane y = 0 once.
        assert!(2 * k > f && 2 * k < f + f / 10, "{k} of {f}");
        assert!(kept.build(1.2).y.iter().all(|&y| y >= 0.0));
        let err = body(&format!("{on_plane}velocity_km_s = [0.0, 1.0, 0.0]\n")).with_planes(y).unwrap_err();
        assert!(err.contains("v_y = 1 km/s"), "{err}");
        let mut huge = body(on_plane);
        huge.spacing = 1e-6;
        let err = huge.with_planes(y).unwrap_err();
        assert!(err.contains("32-bit ghost ids"), "{err}");
    }

    /// Table 2 of the paper: 640,490 particles at n_imp = 1e4, 6,375,728 at 1e5.
    #[test]
    fn counts_match_table_2() {
        for (n_imp, total) in [(1e4, 640_490.0), (1e5, 6_375_728.0)] {
            let counts = impact(n_imp, 45.0).count();
            let n: usize = counts.iter().sum();
            assert!((n as f64 / total - 1.0).abs() < 0.02, "n_imp {n_imp}: {n} vs {total}");
            assert!((counts[0] as f64 / n_imp - 1.0).abs() < 0.02, "projectile {}", counts[0]);
        }
    }

    #[test]
    fn mass_velocity_and_geometry() {
        let s = impact(2000.0, 45.0);
        let p = s.build(1.2);
        let n_proj = s.count()[0];
        let rho0 = 1194.0;
        // Total mass = rho0 * (number of sites) * a^3/4, i.e. the lattice volume.
        let mass: f64 = p.m.iter().map(|&m| m as f64).sum();
        let want = rho0 * p.len() as f64 * s.spacing.powi(3) / 4.0;
        assert!((mass / want - 1.0).abs() < 1e-6);
        // Projectile centre-of-mass velocity = v_i d.
        let (mut mv, mut mp) = (DVec3::ZERO, 0.0);
        for k in 0..n_proj {
            mv += p.m[k] as f64 * DVec3::new(p.vx[k] as f64, p.vy[k] as f64, p.vz[k] as f64);
            mp += p.m[k] as f64;
        }
        let d = DVec3::new(-(45f64.to_radians().cos()), 0.0, -(45f64.to_radians().sin()));
        assert!((mv / mp - d * 3560.0).length() < 1e-3);
        // Target: every particle at or below -a/4; top plane exactly there.
        let top = p.z[n_proj..].iter().fold(f32::MIN, |a, &b| a.max(b)) as f64;
        assert!((top + 0.25 * s.spacing).abs() < 1e-9, "top plane at {top}");
        // Projectile entirely above the surface at t_start, lowest point about
        // v |t_start| sin(theta) above z = 0 (minus less than a lattice plane).
        let low = p.z[..n_proj].iter().fold(f32::MAX, |a, &b| a.min(b)) as f64;
        let gap = 3560.0 * 0.2e-6 * 45f64.to_radians().sin();
        assert!(low > gap - 0.5 * s.spacing && low < gap + s.spacing, "lowest {low}, gap {gap}");
    }
}
