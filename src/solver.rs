//! The SPH solver: rates, kick-drift-kick integrator, time step, diagnostics
//! (PHYSICS.md sections 1 and 3).
//!
//! One step, global `dt`:
//!
//! ```text
//! v, u, rho, h  += rates dt/2            (kick to the half step, kept in *_half)
//! x             += v_half dt             (drift)
//! v, u, rho, h   = half + old rates dt/2 (prediction at the full step)
//! P, c           = EOS(rho, u)           (on the predicted state)
//! rates          = forces(x, predicted state)
//! v, u, rho, h   = half + new rates dt/2 (kick)
//! ```
//!
//! with `dh/dt = -(h / (3 rho)) drho/dt` and `h` clamped to `[h_min, h_max]` times each
//! particle's `h0`. The pressure entering the forces is floored at `pressure_floor`
//! (no tension); the stored `p` is the EOS value, and `p_peak` its running maximum.

use crate::config::SphSection;
use crate::neighbours::BlockPairs;
use crate::order::Orderer;
use crate::particles::Particles;
use crate::setup::Setup;
use ejecta_kernels::eos::Eos;
use ejecta_kernels::pair::{
    PairLanes, PairParticle, PairRatesLanes, Viscosity, accumulate_pair_simd,
};
use ejecta_kernels::simd::{LANES, Vf, load, store, tail_mask};
use ejecta_kernels::timestep::Timestep;
use rayon::prelude::*;

/// Largest supported block, in SIMD vectors of i-particles.
pub const MAX_BLOCK_VECTORS: usize = 8;

/// A run stopped by a non-finite value.
#[derive(Debug, thiserror::Error, PartialEq)]
#[error("non-finite {field} of particle id {id} at step {step} (t = {t_us:.4} us)")]
pub struct NonFinite {
    /// Step at which it appeared.
    pub step: u64,
    /// Simulated time (us).
    pub t_us: f64,
    /// Particle id.
    pub id: u32,
    /// Field name.
    pub field: &'static str,
}

/// Numerical parameters, SI.
#[derive(Clone, Copy, Debug)]
pub struct Params {
    /// Viscosity.
    pub visc: Viscosity,
    /// Time-step criterion.
    pub timestep: Timestep,
    /// `h` clamp relative to `h0`.
    pub h_min_factor: f32,
    /// `h` clamp relative to `h0`.
    pub h_max_factor: f32,
    /// Tension floor (Pa).
    pub pressure_floor: f32,
    /// Ejecta speed threshold (m/s).
    pub ejecta_speed: f64,
    /// Particles per block.
    pub block_size: usize,
    /// Steps between re-sorts.
    pub sort_interval: u64,
}

impl Params {
    /// From the `[sph]` section.
    pub fn from_config(s: &SphSection) -> Self {
        Params {
            visc: Viscosity {
                alpha: s.alpha as f32,
                beta: s.beta as f32,
                eps: 0.01,
            },
            timestep: Timestep {
                c_cfl: s.c_cfl as f32,
                c_acc: s.c_acc as f32,
                alpha: s.alpha as f32,
                beta: s.beta as f32,
            },
            h_min_factor: s.h_min_factor as f32,
            h_max_factor: s.h_max_factor as f32,
            pressure_floor: (s.pressure_floor_gpa * 1e9) as f32,
            ejecta_speed: s.ejecta_speed_km_s * 1e3,
            block_size: s.block_size,
            sort_interval: s.sort_interval as u64,
        }
    }
}

/// Global sums and extremes after a step (f64 sums).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Diagnostics {
    /// Kinetic energy (J).
    pub e_kin: f64,
    /// Internal energy (J).
    pub e_int: f64,
    /// Momentum (kg m/s).
    pub momentum: [f64; 3],
    /// Total mass (kg).
    pub mass: f64,
    /// Largest EOS pressure (Pa).
    pub p_max: f64,
    /// Particles above `z = 0` moving up faster than the ejecta threshold.
    pub n_ejecta: u64,
    /// Whether every sum is finite.
    pub finite: bool,
}

impl Diagnostics {
    /// Total energy (J).
    pub fn e_tot(&self) -> f64 {
        self.e_kin + self.e_int
    }
}

/// A running simulation.
pub struct Solver {
    /// The particles, in Morton order.
    pub p: Particles,
    /// Equation of state per material index.
    pub eos: Vec<Eos>,
    /// Parameters.
    pub params: Params,
    /// Simulated time (s).
    pub t: f64,
    /// Steps taken.
    pub step: u64,
    /// Neighbour blocks and lists of the last force evaluation.
    pub blocks: BlockPairs,
    orderer: Orderer,
}

impl Solver {
    /// Builds the particles of `setup`, sorts them and evaluates the initial rates.
    pub fn new(setup: &Setup, sph: &SphSection) -> Self {
        let p = setup.build(sph.eta);
        Self::from_particles(
            p,
            setup.materials.iter().map(|m| m.eos).collect(),
            Params::from_config(sph),
            setup.t_start,
            0,
        )
    }

    /// Wraps an existing particle state (e.g. read back from a snapshot) at time `t`
    /// and step `step`, and evaluates the rates.
    pub fn from_particles(p: Particles, eos: Vec<Eos>, params: Params, t: f64, step: u64) -> Self {
        let mut s = Solver {
            p,
            eos,
            params,
            t,
            step,
            blocks: BlockPairs::default(),
            orderer: Orderer::default(),
        };
        s.orderer.sort(&mut s.p);
        s.update_eos();
        s.compute_rates();
        s.update_peak_pressure();
        s
    }

    /// Pressure, sound speed and the floored `P/rho^2` of every particle (SIMD, rayon).
    fn update_eos(&mut self) {
        let p = &mut self.p;
        let eos = &self.eos;
        let floor = Vf::splat(self.params.pressure_floor);
        const CHUNK: usize = 64 * LANES;
        (
            p.p.par_chunks_mut(CHUNK),
            p.c.par_chunks_mut(CHUNK),
            p.p_rho2.par_chunks_mut(CHUNK),
        )
            .into_par_iter()
            .enumerate()
            .for_each(|(ci, (pp, cc, pr))| {
                let base = ci * CHUNK;
                for s in (0..pp.len()).step_by(LANES) {
                    let g = base + s;
                    let rho = load(&p.rho, g, 1.0);
                    let u = load(&p.u, g, 0.0);
                    let end = (g + LANES).min(p.mat.len());
                    let mats = &p.mat[g..end];
                    let (mut pv, mut cv) =
                        eos[mats[0] as usize].pressure_and_sound_speed_simd(rho, u);
                    if mats.iter().any(|&m| m != mats[0]) {
                        let mut mf = [f32::NAN; LANES];
                        mats.iter().enumerate().for_each(|(k, &m)| mf[k] = m as f32);
                        let mf = Vf::new(mf);
                        for (m, e) in eos.iter().enumerate().skip(1) {
                            let sel = mf.simd_eq(Vf::splat(m as f32));
                            if sel.any() {
                                let (pm, cm) = e.pressure_and_sound_speed_simd(rho, u);
                                pv = sel.select(pm, pv);
                                cv = sel.select(cm, cv);
                            }
                        }
                    }
                    store(pv, pp, s);
                    store(cv, cc, s);
                    store(pv.max(floor) / (rho * rho), pr, s);
                }
            });
    }

    fn update_peak_pressure(&mut self) {
        self.p
            .p_peak
            .par_iter_mut()
            .zip(self.p.p.par_iter())
            .for_each(|(pk, &p)| *pk = pk.max(p));
    }

    /// Rebuilds the neighbour lists and evaluates drho/dt, dv/dt, du/dt, max |mu|.
    fn compute_rates(&mut self) {
        let bs = self.params.block_size;
        self.blocks
            .build_parallel(&self.p.x, &self.p.y, &self.p.z, &self.p.h, bs);
        let p = &mut self.p;
        let blocks = &self.blocks;
        let visc = self.params.visc;
        let src = PairSource {
            x: &p.x,
            y: &p.y,
            z: &p.z,
            vx: &p.vx,
            vy: &p.vy,
            vz: &p.vz,
            h: &p.h,
            m: &p.m,
            rho: &p.rho,
            p_rho2: &p.p_rho2,
            c: &p.c,
        };
        (
            p.drho.par_chunks_mut(bs),
            p.ax.par_chunks_mut(bs),
            p.ay.par_chunks_mut(bs),
            p.az.par_chunks_mut(bs),
            p.du.par_chunks_mut(bs),
            p.mu_max.par_chunks_mut(bs),
        )
            .into_par_iter()
            .enumerate()
            .for_each(|(b, (drho, ax, ay, az, du, mu))| {
                let range = blocks.range(b);
                let nv = range.len().div_ceil(LANES);
                let mut iv = [PairLanes::default(); MAX_BLOCK_VECTORS];
                let mut acc = [PairRatesLanes::default(); MAX_BLOCK_VECTORS];
                let mut masks = [Vf::ZERO; MAX_BLOCK_VECTORS];
                for v in 0..nv {
                    let s = range.start + v * LANES;
                    iv[v] = src.lanes(s);
                    masks[v] = tail_mask(range.end - s);
                }
                for &jb in blocks.neighbours(b) {
                    for j in blocks.range(jb as usize) {
                        let jl = PairLanes::splat(&src.particle(j));
                        for v in 0..nv {
                            accumulate_pair_simd(&iv[v], &jl, masks[v], visc, &mut acc[v]);
                        }
                    }
                }
                for (v, a) in acc.iter().take(nv).enumerate() {
                    let s = v * LANES;
                    store(a.drho, drho, s);
                    store(a.ax, ax, s);
                    store(a.ay, ay, s);
                    store(a.az, az, s);
                    store(a.du, du, s);
                    store(a.mu_max, mu, s);
                }
            });
    }

    /// The time step allowed by every particle (s): CFL and acceleration criteria.
    pub fn timestep(&self) -> f64 {
        let p = &self.p;
        let ts = self.params.timestep;
        const CHUNK: usize = 256 * LANES;
        (0..p.len().div_ceil(CHUNK))
            .into_par_iter()
            .map(|ci| {
                let mut best = Vf::splat(f32::INFINITY);
                let end = ((ci + 1) * CHUNK).min(p.len());
                for s in (ci * CHUNK..end).step_by(LANES) {
                    let (ax, ay, az) = (
                        load(&p.ax, s, 0.0),
                        load(&p.ay, s, 0.0),
                        load(&p.az, s, 0.0),
                    );
                    let a = (ax * ax + ay * ay + az * az).sqrt();
                    let dt = ts.particle_dt_simd(
                        load(&p.h, s, 1.0),
                        load(&p.c, s, 1.0),
                        load(&p.mu_max, s, 0.0),
                        a,
                        tail_mask(end - s),
                    );
                    best = best.min(dt);
                }
                best.to_array().iter().fold(f32::INFINITY, |a, &b| a.min(b))
            })
            .reduce(|| f32::INFINITY, f32::min) as f64
    }

    /// Advances one step of at most `dt_max` (s) and returns the step taken.
    pub fn advance(&mut self, dt_max: f64) -> Result<f64, NonFinite> {
        let dt = self.timestep().min(dt_max);
        let (hdt, fdt) = (0.5 * dt as f32, dt as f32);
        let (hmin, hmax) = (self.params.h_min_factor, self.params.h_max_factor);
        if self.step.is_multiple_of(self.params.sort_interval) && self.step > 0 {
            self.orderer.sort(&mut self.p);
        }
        {
            let p = &mut self.p;
            // Kick to the half step, drift, predict the full-step velocity.
            (
                p.x.par_iter_mut(),
                p.y.par_iter_mut(),
                p.z.par_iter_mut(),
                p.vx.par_iter_mut(),
                p.vy.par_iter_mut(),
                p.vz.par_iter_mut(),
                p.vx_half.par_iter_mut(),
                p.vy_half.par_iter_mut(),
                p.vz_half.par_iter_mut(),
                p.ax.par_iter(),
                p.ay.par_iter(),
                p.az.par_iter(),
            )
                .into_par_iter()
                .for_each(|(x, y, z, vx, vy, vz, hx, hy, hz, ax, ay, az)| {
                    *hx = *vx + ax * hdt;
                    *hy = *vy + ay * hdt;
                    *hz = *vz + az * hdt;
                    *x += *hx * fdt;
                    *y += *hy * fdt;
                    *z += *hz * fdt;
                    *vx = *hx + ax * hdt;
                    *vy = *hy + ay * hdt;
                    *vz = *hz + az * hdt;
                });
            (p.u.par_iter_mut(), p.u_half.par_iter_mut(), p.du.par_iter())
                .into_par_iter()
                .for_each(|(u, uh, du)| {
                    *uh = *u + du * hdt;
                    *u = *uh + du * hdt;
                });
            (
                p.rho.par_iter_mut(),
                p.rho_half.par_iter_mut(),
                p.h.par_iter_mut(),
                p.h_half.par_iter_mut(),
                p.drho.par_iter(),
                p.h0.par_iter(),
            )
                .into_par_iter()
                .for_each(|(rho, rh, h, hh, drho, h0)| {
                    let dh = -(*h / (3.0 * *rho)) * drho;
                    *rh = *rho + drho * hdt;
                    *hh = (*h + dh * hdt).clamp(hmin * h0, hmax * h0);
                    *rho = *rh + drho * hdt;
                    *h = (*hh + dh * hdt).clamp(hmin * h0, hmax * h0);
                });
        }
        self.update_eos();
        self.compute_rates();
        {
            let p = &mut self.p;
            (
                p.vx.par_iter_mut(),
                p.vy.par_iter_mut(),
                p.vz.par_iter_mut(),
                p.vx_half.par_iter(),
                p.vy_half.par_iter(),
                p.vz_half.par_iter(),
                p.ax.par_iter(),
                p.ay.par_iter(),
                p.az.par_iter(),
            )
                .into_par_iter()
                .for_each(|(vx, vy, vz, hx, hy, hz, ax, ay, az)| {
                    *vx = hx + ax * hdt;
                    *vy = hy + ay * hdt;
                    *vz = hz + az * hdt;
                });
            (p.u.par_iter_mut(), p.u_half.par_iter(), p.du.par_iter())
                .into_par_iter()
                .for_each(|(u, uh, du)| *u = uh + du * hdt);
            (
                p.rho.par_iter_mut(),
                p.rho_half.par_iter(),
                p.h.par_iter_mut(),
                p.h_half.par_iter(),
                p.drho.par_iter(),
                p.h0.par_iter(),
            )
                .into_par_iter()
                .for_each(|(rho, rh, h, hh, drho, h0)| {
                    // dh/dt at the predicted state, consistent with the kick of rho.
                    let dh = -(*h / (3.0 * *rho)) * drho;
                    *rho = rh + drho * hdt;
                    *h = (hh + dh * hdt).clamp(hmin * h0, hmax * h0);
                });
        }
        self.update_eos();
        self.update_peak_pressure();
        self.t += dt;
        self.step += 1;
        self.check_finite()?;
        Ok(dt)
    }

    /// Global sums (f64) over the particles.
    pub fn diagnostics(&self) -> Diagnostics {
        let p = &self.p;
        let v_ej2 = self.params.ejecta_speed * self.params.ejecta_speed;
        let zero = || Diagnostics {
            finite: true,
            p_max: f64::MIN,
            ..Default::default()
        };
        (0..p.len())
            .into_par_iter()
            .fold(zero, |mut d, k| {
                let m = p.m[k] as f64;
                let (vx, vy, vz) = (p.vx[k] as f64, p.vy[k] as f64, p.vz[k] as f64);
                let v2 = vx * vx + vy * vy + vz * vz;
                d.e_kin += 0.5 * m * v2;
                d.e_int += m * p.u[k] as f64;
                d.momentum[0] += m * vx;
                d.momentum[1] += m * vy;
                d.momentum[2] += m * vz;
                d.mass += m;
                d.p_max = d.p_max.max(p.p[k] as f64);
                if p.z[k] > 0.0 && vz > 0.0 && v2 > v_ej2 {
                    d.n_ejecta += 1;
                }
                d
            })
            .reduce(zero, |a, b| {
                let mut d = Diagnostics {
                    e_kin: a.e_kin + b.e_kin,
                    e_int: a.e_int + b.e_int,
                    momentum: [0.0; 3],
                    mass: a.mass + b.mass,
                    p_max: a.p_max.max(b.p_max),
                    n_ejecta: a.n_ejecta + b.n_ejecta,
                    finite: true,
                };
                for k in 0..3 {
                    d.momentum[k] = a.momentum[k] + b.momentum[k];
                }
                d.finite = [
                    d.e_kin,
                    d.e_int,
                    d.momentum[0],
                    d.momentum[1],
                    d.momentum[2],
                    d.p_max,
                ]
                .iter()
                .all(|v| v.is_finite());
                d
            })
    }

    /// Finds the first particle with a non-finite evolved field.
    fn check_finite(&self) -> Result<(), NonFinite> {
        let p = &self.p;
        let fields: [(&'static str, &[f32]); 11] = [
            ("x", &p.x),
            ("y", &p.y),
            ("z", &p.z),
            ("vx", &p.vx),
            ("vy", &p.vy),
            ("vz", &p.vz),
            ("rho", &p.rho),
            ("u", &p.u),
            ("h", &p.h),
            ("p", &p.p),
            ("c", &p.c),
        ];
        for (name, f) in fields {
            if let Some(k) = f.par_iter().position_first(|v| !v.is_finite()) {
                return Err(NonFinite {
                    step: self.step,
                    t_us: self.t * 1e6,
                    id: p.id[k],
                    field: name,
                });
            }
        }
        Ok(())
    }
}

/// Borrowed particle fields the pair loop reads.
struct PairSource<'a> {
    x: &'a [f32],
    y: &'a [f32],
    z: &'a [f32],
    vx: &'a [f32],
    vy: &'a [f32],
    vz: &'a [f32],
    h: &'a [f32],
    m: &'a [f32],
    rho: &'a [f32],
    p_rho2: &'a [f32],
    c: &'a [f32],
}

impl PairSource<'_> {
    fn particle(&self, j: usize) -> PairParticle {
        PairParticle {
            x: self.x[j],
            y: self.y[j],
            z: self.z[j],
            vx: self.vx[j],
            vy: self.vy[j],
            vz: self.vz[j],
            h: self.h[j],
            m: self.m[j],
            rho: self.rho[j],
            p_rho2: self.p_rho2[j],
            c: self.c[j],
        }
    }

    /// Lanes starting at `s`; past the end, finite padding (results there are dropped).
    fn lanes(&self, s: usize) -> PairLanes {
        PairLanes {
            x: load(self.x, s, 0.0),
            y: load(self.y, s, 0.0),
            z: load(self.z, s, 0.0),
            vx: load(self.vx, s, 0.0),
            vy: load(self.vy, s, 0.0),
            vz: load(self.vz, s, 0.0),
            h: load(self.h, s, 1.0),
            m: load(self.m, s, 0.0),
            rho: load(self.rho, s, 1.0),
            p_rho2: load(self.p_rho2, s, 0.0),
            c: load(self.c, s, 0.0),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::Config;
    use crate::materials::MaterialLibrary;
    use std::path::Path;

    #[test]
    fn a_nan_stops_the_run_naming_step_id_and_field() {
        let text = std::fs::read_to_string("configs/smoke.toml").unwrap();
        let (cfg, lib) =
            Config::parse(&text, Path::new("smoke.toml"), &MaterialLibrary::builtin()).unwrap();
        let mut s = Solver::new(&Setup::from_config(&cfg, &lib), &cfg.sph);
        s.advance(1.0).unwrap();
        let k = s.p.id.iter().position(|&id| id == 77).unwrap();
        s.p.u[k] = f32::NAN;
        let e = s.advance(1.0).unwrap_err();
        assert_eq!(e.step, 2);
        assert!(e.field == "u" || e.field == "p", "field {}", e.field);
        // The NaN spreads to neighbours within the step; the first reported is in
        // storage order, so check the message form rather than the exact id.
        assert!(e.to_string().contains("at step 2"), "{e}");
    }
}
