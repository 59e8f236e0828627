//! What a step reports: global sums and extremes ([`Diagnostics`]), the first
//! non-finite value ([`NonFinite`]), and the pair counts of the benchmarks.

use super::reach::lanes_after;
use super::{NonFinite, Solver};
use crate::integrate::{CH, all_finite};
use crate::particles::ejecta_speed;
use ejecta_kernels::simd::{LANES, Vf, load, tail_mask};
use rayon::prelude::*;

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

impl Solver {
    /// Pairs within reach (`r < h_i + h_j`, each pair once, self pairs excluded) and
    /// the lane slots the symmetric pair loop spends on them (i-vectors times the
    /// partners that pass the box test), for the lane efficiency: for benchmarks. Each
    /// partner vector is tested in lanes (scalar pair by pair, it took longer than the
    /// bench's steps).
    pub fn count_pairs(&self) -> (u64, u64) {
        let p = &self.p;
        let b = &self.blocks;
        (0..b.n_blocks())
            .into_par_iter()
            .map(|blk| {
                let range = b.range(blk);
                let (mut hits, mut slots) = (0u64, 0u64);
                for &jb in b.neighbours(blk) {
                    let jr = b.range(jb as usize);
                    for js in jr.clone().step_by(LANES) {
                        let jmask = tail_mask(jr.end - js).to_bitmask();
                        let [jx, jy, jz, jh] = [&p.x, &p.y, &p.z, &p.h].map(|f| load(f, js, 0.0));
                        for (s, vb) in range.clone().step_by(LANES).zip(b.vector_boxes(blk)) {
                            let reached = vb.reaches(jx, jy, jz, jh).to_bitmask() & jmask & lanes_after(s, js);
                            slots += (LANES as u32 * reached.count_ones()) as u64;
                        }
                        for i in range.clone() {
                            let d = |f: &[f32], v: Vf| Vf::splat(f[i]) - v;
                            let (dx, dy, dz) = (d(&p.x, jx), d(&p.y, jy), d(&p.z, jz));
                            let reach = Vf::splat(p.h[i]) + jh;
                            let within = (dx * dx + dy * dy + dz * dz).simd_lt(reach * reach).to_bitmask();
                            hits += (within & jmask & lanes_after(i, js)).count_ones() as u64;
                        }
                    }
                }
                (hits, slots)
            })
            .reduce(|| (0, 0), |a, c| (a.0 + c.0, a.1 + c.1))
    }

    /// Global sums (f64) over the particles: over fixed runs of particles in parallel,
    /// then the runs' sums in order, so that they come out the same bit for bit at
    /// any thread count and from run to run (rayon's adaptive splits sum in another
    /// order each run, which changes the log's last digits). With mirror planes, of the
    /// full domain: ghosts left out, each particle counted with its images
    /// ([`super::Planes::weight`]), and the momentum normal to a plane zero (an image's
    /// cancels its source's).
    pub fn diagnostics(&self) -> Diagnostics {
        const RUN: usize = 4096;
        let p = &self.p;
        let v_ej = self.params.ejecta_speed;
        let (planes, n_real) = (self.planes(), self.real_count() as u32);
        let zero = Diagnostics { finite: true, p_max: f64::MIN, ..Default::default() };
        let runs: Vec<Diagnostics> = (0..p.len().div_ceil(RUN))
            .into_par_iter()
            .map(|r| {
                (r * RUN..p.len().min((r + 1) * RUN)).fold(zero, |mut d, k| {
                    if p.id[k] >= n_real {
                        return d;
                    }
                    let w = planes.weight(p.x[k], p.y[k]);
                    let m = p.m[k] as f64 * w;
                    let v = [p.vx[k] as f64, p.vy[k] as f64, p.vz[k] as f64];
                    d.e_kin += 0.5 * m * (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]);
                    d.e_int += m * p.u[k] as f64;
                    for (axis, v) in v.into_iter().enumerate() {
                        d.momentum[axis] += if planes.has(axis) { 0.0 } else { m * v };
                    }
                    d.mass += m;
                    d.p_max = d.p_max.max(p.p[k] as f64);
                    let ejecta = ejecta_speed(p.z[k], [p.vx[k], p.vy[k], p.vz[k]], v_ej).is_some();
                    d.n_ejecta += ejecta as u64 * w as u64;
                    d
                })
            })
            .collect();
        let mut d = runs.into_iter().fold(zero, |a, b| Diagnostics {
            e_kin: a.e_kin + b.e_kin,
            e_int: a.e_int + b.e_int,
            momentum: std::array::from_fn(|k| a.momentum[k] + b.momentum[k]),
            mass: a.mass + b.mass,
            p_max: a.p_max.max(b.p_max),
            n_ejecta: a.n_ejecta + b.n_ejecta,
            finite: true,
        });
        d.finite =
            [d.e_kin, d.e_int, d.momentum[0], d.momentum[1], d.momentum[2], d.p_max].iter().all(|v| v.is_finite());
        d
    }

    /// Finds the first particle with a non-finite evolved field.
    pub(super) fn check_finite(&self) -> Result<(), NonFinite> {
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
            if let Some(k) = first_non_finite(f) {
                return Err(NonFinite { step: self.step, t_us: self.t * 1e6, id: p.id[k], field: name });
            }
        }
        Ok(())
    }
}

/// Index of the first non-finite value: a branch-free test per chunk (which the compiler
/// vectorizes; `position_first` per element cost 40 ms a step at 635k particles), then a
/// search inside the first bad chunk.
fn first_non_finite(f: &[f32]) -> Option<usize> {
    let chunk = f.par_chunks(CH).position_first(|c| !all_finite(c))?;
    let start = chunk * CH;
    f[start..].iter().position(|v| !v.is_finite()).map(|k| start + k)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::solver::smoke_after;

    /// The diagnostics are the same bit for bit on one, two and three threads.
    #[test]
    fn diagnostics_do_not_depend_on_the_thread_count() {
        let s = smoke_after(3);
        let on = |t: usize| rayon::ThreadPoolBuilder::new().num_threads(t).build().unwrap().install(|| s.diagnostics());
        let one = on(1);
        assert!(one.finite && one.e_kin > 0.0);
        for t in [2, 3] {
            assert_eq!(on(t), one, "{t} threads");
        }
    }

    /// The bench's pair count is every pair within reach, each once: against all
    /// pairs tested one by one, on the smoke impact after some steps (so the blocks
    /// hold moved particles and partial vectors).
    #[test]
    fn count_pairs_counts_every_pair_within_reach_once() {
        let s = smoke_after(5);
        let n = s.p.len();
        let want: u64 = (0..n).map(|i| (i + 1..n).filter(|&j| s.p.within_reach(i, j)).count() as u64).sum();
        let (hits, slots) = s.count_pairs();
        assert!(want > 1000, "{want} pairs: the case tests little");
        assert_eq!(hits, want);
        assert!(slots >= hits && slots % LANES as u64 == 0, "{slots} slots for {hits} pairs");
    }

    #[test]
    fn a_nan_stops_the_run_naming_step_id_and_field() {
        let mut s = smoke_after(1);
        let k = s.p.id.iter().position(|&id| id == 77).unwrap();
        s.p.u[k] = f32::NAN;
        // The first fine step after: the end of a step, or a cycle's first fine step.
        let step = s.step + 1;
        let e = s.advance(1.0).unwrap_err();
        assert_eq!(e.step, step);
        assert!(e.field == "u" || e.field == "p", "field {}", e.field);
        // The NaN spreads to neighbours within the step; the first reported is in
        // storage order, so check the message form rather than the exact id.
        assert!(e.to_string().contains(&format!("at step {step}")), "{e}");
    }
}
