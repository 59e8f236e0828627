//! Densities from the kernel sum: the `summation` method, the `kernel_sum` start of a
//! continuity density, and its periodic re-initialisation (docs/physics.md section 1).

use super::pairs::{PairSource, for_each_pair, pair_source};
use super::passes::{DensityPass, still_velocity};
use super::{CH, Solver};
use crate::neighbours::split_at_starts;
use rayon::prelude::*;
use std::time::Instant;

/// Above the round-off of an f32 kernel sum over an interior particle's ~60 neighbours
/// (1.2e-6 of the f64 lattice sum on the planar case, tested), below which a kernel-sum
/// share counts as full ([`Solver::start_from_kernel_sum`]).
pub(super) const FULL_SHARE_TOLERANCE: f32 = 1e-5;

impl Solver {
    /// The kernel sums `S_i = sum_j m_j W(r_ij, h_ij)` (self included) of the current
    /// positions, into `rho_half`.
    pub(super) fn kernel_sums(&mut self) {
        self.build_blocks();
        self.kernel_sums_of(None);
    }

    /// [`Solver::kernel_sums`] of the blocks flagged in `blocks` only (all without; the
    /// others' `rho_half` stays), the list built.
    fn kernel_sums_of(&mut self, blocks: Option<&[bool]>) {
        let clock = Instant::now();
        let active = self.output_blocks(blocks);
        let p = &mut self.p;
        // The density term does not read `rho`.
        let pass = DensityPass { src: pair_source!(p, &p.rho) };
        for_each_pair(&self.blocks, &pass, [&mut p.rho_half[..]], active.as_deref(), &mut self.pair_scratch);
        self.timings.rates += clock.elapsed().as_secs_f64();
    }

    /// The blocks whose kernel sums a re-initialisation takes: all but those that are
    /// still with every partner block, at one velocity ([`still_velocity`]: no pressure,
    /// the same velocity to the bit). Velocities equal to the bit are those no force has
    /// changed since the start (in an impact: the target ahead of the shock, the
    /// projectile before contact), so such a neighbourhood has moved as one rigid piece
    /// and its sums are the ones it started with, which the kernel-sum start made its
    /// densities (the re-initialisation's fixed point): they would keep them to the bit.
    fn disturbed_blocks(&self) -> Vec<bool> {
        let (p, blocks) = (&self.p, &self.blocks);
        let still: Vec<Option<[f32; 3]>> = (0..blocks.n_blocks())
            .into_par_iter()
            .map(|b| still_velocity(&p.p_rho2, [&p.vx, &p.vy, &p.vz], blocks.range(b)))
            .collect();
        let mut disturbed: Vec<bool> = still.iter().map(Option::is_none).collect();
        // Each block pair is listed once, under its first block: both are marked.
        for a in 0..blocks.n_blocks() {
            for &b in blocks.neighbours(a) {
                if still[b as usize] != still[a] {
                    disturbed[a] = true;
                    disturbed[b as usize] = true;
                }
            }
        }
        disturbed
    }

    /// Kernel-sum density `rho_i = sum_j m_j W(r_ij, h_ij)` (self included), then
    /// `h_i = eta (m_i/rho_i)^(1/3)` within the clamp: the `summation` density method.
    pub(super) fn compute_density(&mut self) {
        self.kernel_sums();
        let clock = Instant::now();
        let p = &mut self.p;
        // `rho_half` is the integrator's, and a kernel-sum density does not read it.
        std::mem::swap(&mut p.rho, &mut p.rho_half);
        let eta = self.params.eta;
        let (lo, hi) = self.params.h_clamp();
        (p.h.par_chunks_mut(CH), p.rho.par_chunks(CH), p.m.par_chunks(CH)).into_par_iter().for_each(|(h, rho, m)| {
            for k in 0..h.len() {
                h[k] = (eta * (m[k] / rho[k]).cbrt()).clamp(lo, hi);
            }
        });
        self.refresh_ghosts();
        self.timings.rates += clock.elapsed().as_secs_f64();
    }

    /// The `kernel_sum` start of a continuity density ([`InitialDensity::KernelSum`]):
    /// `rho_i = rho_i min(1, S_i / S_full)` with `S_i = sum_j m_j W(r_ij, h_ij)` (self
    /// included, every body's particles) and `S_full` the sum at an interior site of
    /// the particle's own lattice ([`crate::setup::fcc_kernel_sum`]), and `h_i` scaled
    /// by `(rho_old/rho_new)^(1/3)` within the clamp, except with
    /// `sph.density_reinit_steps`, where `h_i` stays `h0` so that the start is the
    /// re-initialisation's fixed point ([`Solver::reinit_density`]). A share within
    /// [`FULL_SHARE_TOLERANCE`] of one counts as one, so that interior particles keep
    /// their density to the bit, and a body at rest stays at zero pressure and its
    /// blocks still.
    pub(super) fn start_from_kernel_sum(&mut self) {
        self.kernel_sums();
        let clock = Instant::now();
        let p = &mut self.p;
        // Kinds of particles (mass, density) are few: one full sum each.
        let mut full: Vec<([u32; 2], f32)> = Vec::new();
        let h0 = self.params.h0;
        let (hmin, hmax) = self.params.h_clamp();
        // With re-initialisations, the start is their fixed point: the sums at `h0`.
        let scale_h = self.params.reinit_steps == 0;
        for k in 0..p.len() {
            let key = [p.m[k], p.rho[k]].map(f32::to_bits);
            let s_full = match full.iter().find(|(c, _)| *c == key) {
                Some(&(_, s)) => s,
                None => {
                    let s = crate::setup::fcc_kernel_sum(p.m[k] as f64, p.rho[k] as f64, h0 as f64) as f32;
                    full.push((key, s));
                    s
                }
            };
            let share = p.rho_half[k] / s_full;
            if share < 1.0 - FULL_SHARE_TOLERANCE {
                p.rho[k] *= share;
                if scale_h {
                    p.h[k] = (p.h[k] / share.cbrt()).clamp(hmin, hmax);
                }
            }
        }
        self.refresh_ghosts();
        self.timings.rates += clock.elapsed().as_secs_f64();
    }

    /// The density that the kernel sum of the current positions gives each particle,
    /// `S_i rho_lattice / S_lattice` (in `rho_half`, which is free between steps):
    /// `S_lattice` is the sum at an interior site of the set-up's FCC lattice
    /// ([`crate::setup::fcc_kernel_sum`]) of density `rho_lattice`. Every body is
    /// filled with one lattice spacing, so the ratio (1.002 at eta = 1.2, the lattice
    /// sum's bias) is one number for all. Where a continuity density has drifted from
    /// the positions, this is the density they imply (docs/decisions.md: the Noh
    /// plateau).
    pub fn kernel_sum_density(&mut self) -> &[f32] {
        self.kernel_sums();
        let per_sum = self.density_per_sum();
        self.p.rho_half.par_iter_mut().for_each(|s| *s *= per_sum);
        &self.p.rho_half
    }

    /// `rho_lattice / S_lattice` of [`Solver::kernel_sum_density`].
    fn density_per_sum(&self) -> f32 {
        let (h0, eta) = (self.params.h0 as f64, self.params.eta as f64);
        // Per unit mass, the lattice's number density.
        let rho_lattice = (eta / h0).powi(3);
        (rho_lattice / crate::setup::fcc_kernel_sum(1.0, rho_lattice, h0)) as f32
    }

    /// The kernel-sum re-initialisation of a continuity density
    /// (`sph.density_reinit_steps`): `rho_i` becomes [`Solver::kernel_sum_density`],
    /// with `h_i` scaled by `(rho_old/rho_new)^(1/3)` within the clamp, then the EOS
    /// (and peak pressure) and the rates of the new state. A change within
    /// [`FULL_SHARE_TOLERANCE`] keeps the old density (the f32 sum's round-off), so
    /// that a body at rest keeps it to the bit: with the option on, the `kernel_sum`
    /// start leaves every `h` at `h0`, so its densities are the sums this takes. (With
    /// the start's scaled `h` at a free face, the sum at the larger `h` is another,
    /// 6.6e-4 more at 2.3 h0 from a face of the planar case, and the contact case's
    /// surfaces carry 0.3 GPa before they meet: docs/decisions.md.) The blocks still
    /// with every partner ([`Solver::disturbed_blocks`]) keep their densities without a
    /// sum.
    pub(super) fn reinit_density(&mut self) {
        self.build_blocks();
        // Without the still skip (timing every pair, testing it), every block.
        let disturbed = self.skip_still.then(|| self.disturbed_blocks());
        self.kernel_sums_of(disturbed.as_deref());
        let clock = Instant::now();
        let (hmin, hmax) = self.params.h_clamp();
        let per_sum = self.density_per_sum();
        let p = &mut self.p;
        let starts = &self.blocks.starts;
        let [rho, h, sums] = [&mut p.rho, &mut p.h, &mut p.rho_half].map(|f| split_at_starts(f, starts));
        (rho, h, sums).into_par_iter().enumerate().for_each(|(b, (rho, h, sums))| {
            if disturbed.as_ref().is_some_and(|d| !d[b]) {
                return;
            }
            for k in 0..rho.len() {
                let new = sums[k] * per_sum;
                if (new / rho[k] - 1.0).abs() >= FULL_SHARE_TOLERANCE {
                    h[k] = (h[k] * (rho[k] / new).cbrt()).clamp(hmin, hmax);
                    rho[k] = new;
                }
            }
        });
        self.timings.rates += clock.elapsed().as_secs_f64();
        self.update_eos(true);
        // The next kick's rates of the new state: those of the old density break the
        // step's pairwise energy balance (+2.1e-3 over the Sedov case against +4.5e-4).
        self.compute_rates();
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::Config;
    use crate::physics::materials::MaterialLibrary;
    use crate::setup::Setup;
    use std::path::Path;

    /// The kernel-sum start on the planar case (a flyer slab touching a target slab,
    /// a = 0.1 mm): particles farther than 2h from every free face keep their density
    /// and `h` to the bit, with kernel sums within 2e-6 of the f64 lattice sum; the
    /// flyer's top plane, away from the sides, takes the half-lattice share of the sum
    /// (the sites at or below its plane over all sites, f64 on the lattice) to f32
    /// round-off, with `h` scaled by the share's cube root.
    #[test]
    fn the_kernel_sum_start_keeps_the_interior_and_gives_a_free_face_its_share() {
        let text = std::fs::read_to_string("configs/verify/planar.toml").unwrap();
        let (cfg, lib) = Config::parse(&text, Path::new("planar.toml"), &MaterialLibrary::builtin()).unwrap();
        let setup = Setup::from_config(&cfg, &lib);
        let s = Solver::new(&setup, &cfg.sph);
        let (a, p) = (setup.spacing, &s.p);
        let (rho0, h0) = (p.rho.iter().copied().fold(0.0, f32::max), s.params.h0);
        let reach = 2.0 * h0 as f64;
        // The lattice share of a site on a free plane (f64): sites at or below it.
        let half = 0.5 * a;
        let n = (reach / half).ceil() as i64;
        let (mut below, mut all) = (0.0, 0.0);
        for k in -n..=n {
            for j in -n..=n {
                for i in -n..=n {
                    if (i + j + k).rem_euclid(2) == 0 {
                        let r = half * ((i * i + j * j + k * k) as f64).sqrt();
                        let w = ejecta_kernels::kernel::w(r as f32, h0) as f64;
                        all += w;
                        below += if k <= 0 { w } else { 0.0 };
                    }
                }
            }
        }
        let share = below / all;
        let full = crate::setup::fcc_kernel_sum(p.m[0] as f64, rho0 as f64, h0 as f64);
        let (mut interior, mut top, mut worst) = (0, 0, 0.0f64);
        for k in 0..p.len() {
            let (x, y, z) = (p.x[k] as f64, p.y[k] as f64, p.z[k] as f64);
            let side = 1.2e-3 - x.abs().max(y.abs());
            if side > reach && z > -1.6e-3 + reach && z < 0.8e-3 - reach {
                assert_eq!((p.rho[k].to_bits(), p.h[k].to_bits()), (rho0.to_bits(), h0.to_bits()), "interior {k}");
                worst = worst.max((p.rho_half[k] as f64 / full - 1.0).abs());
                interior += 1;
            } else if side > reach && z > 0.8e-3 - 0.5 * half {
                assert!(
                    (p.rho[k] as f64 / rho0 as f64 - share).abs() < 1e-5,
                    "top {k}: {} vs {share}",
                    p.rho[k] / rho0
                );
                assert!(((p.h[k] / h0) as f64 - share.powf(-1.0 / 3.0)).abs() < 1e-5, "top {k}: h {}", p.h[k] / h0);
                top += 1;
            }
        }
        assert!(interior > 1000 && top > 50, "{interior} interior and {top} top particles");
        assert!(worst < 2e-6, "interior kernel sums {worst:e} from the lattice sum");
        assert!((0.5..0.8).contains(&share), "a free plane's share {share}");
    }

    /// The re-initialisation on the planar case with `density_reinit_steps` (the
    /// kernel-sum start leaves `h` at `h0`): uncompressed, every particle, free faces
    /// included, keeps its density and `h` to the bit (the start is its fixed point);
    /// compressed by 1.5% in every direction (positions scaled by 0.985, density and `h`
    /// kept), more than 2 h0 from the free faces the kernel sum of the pair loop gives
    /// the f64 lattice sum of the compressed lattice (times the set-up lattice's density
    /// per sum) to f32 round-off, within 1% of the compression 0.985^-3, with `h` scaled
    /// by the cube root of the density ratio.
    #[test]
    fn the_reinitialisation_gives_a_compressed_interior_its_kernel_sum() {
        let text = std::fs::read_to_string("configs/verify/planar.toml").unwrap();
        let (cfg, lib) = Config::parse(&text, Path::new("planar.toml"), &MaterialLibrary::builtin()).unwrap();
        let setup = Setup::from_config(&cfg, &lib);
        for scale in [1.0f32, 0.985] {
            let sph = crate::config::SphSection { density_reinit_steps: 10, ..cfg.sph.clone() };
            let mut s = Solver::new(&setup, &sph);
            // Positions scaled by hand, without a velocity: the still skip would take the
            // lattice at rest for a rigid one and keep its densities.
            s.skip_still = false;
            let (h0, eta) = (s.params.h0, s.params.eta);
            let reach = 2.0 * h0 as f64;
            let interior = |x: f32, y: f32, z: f32| {
                let side = 1.2e-3 - (x as f64).abs().max((y as f64).abs());
                side > reach && (z as f64) > -1.6e-3 + reach && (z as f64) < 0.8e-3 - reach
            };
            let before: Vec<(bool, u32, u32)> = (0..s.p.len())
                .map(|k| (interior(s.p.x[k], s.p.y[k], s.p.z[k]), s.p.rho[k].to_bits(), s.p.h[k].to_bits()))
                .collect();
            for c in [&mut s.p.x, &mut s.p.y, &mut s.p.z] {
                c.iter_mut().for_each(|v| *v *= scale);
            }
            s.reinit_density();
            let rho_lattice = (eta as f64 / h0 as f64).powi(3);
            let per_sum = rho_lattice / crate::setup::fcc_kernel_sum(1.0, rho_lattice, h0 as f64);
            let mut n = 0;
            for (k, &(inside, rho_bits, h_bits)) in before.iter().enumerate() {
                if scale == 1.0 {
                    let now = (s.p.rho[k].to_bits(), s.p.h[k].to_bits());
                    assert_eq!(now, (rho_bits, h_bits), "particle {k} at rest (interior {inside})");
                    continue;
                }
                if !inside {
                    continue;
                }
                n += 1;
                let (rho0, h_old) = (f32::from_bits(rho_bits) as f64, f32::from_bits(h_bits) as f64);
                let compressed = rho0 / (scale as f64).powi(3);
                let m = s.p.m[k] as f64;
                let want = per_sum * crate::setup::fcc_kernel_sum(m, compressed, h0 as f64);
                let rho = s.p.rho[k] as f64;
                assert!((rho / want - 1.0).abs() < 1e-5, "particle {k}: {rho} against the lattice's {want}");
                assert!((rho / compressed - 1.0).abs() < 0.01, "particle {k}: {rho} against {compressed}");
                let h = s.p.h[k] as f64;
                assert!((h / (h_old * (rho0 / rho).cbrt()) - 1.0).abs() < 1e-6, "particle {k}: h {h}");
            }
            assert!(scale == 1.0 || n > 1000, "{n} interior particles");
        }
    }

    /// The re-initialisation leaves out the blocks still with all their partners
    /// ([`Solver::disturbed_blocks`]) and changes nothing by it: the smoke impact
    /// re-initialised every 2 steps takes 12 advances to the same bits with and without
    /// the still skip, and most of its blocks (of 32 particles) are left out at the first
    /// (by the 9th step every block of the small case is disturbed).
    #[test]
    fn the_reinitialisation_skips_still_neighbourhoods_to_the_same_bits() {
        let run = |skip: bool| {
            let text = std::fs::read_to_string("configs/smoke.toml").unwrap();
            let (cfg, lib) = Config::parse(&text, Path::new("smoke.toml"), &MaterialLibrary::builtin()).unwrap();
            let sph = crate::config::SphSection { density_reinit_steps: 2, ..cfg.sph.clone() };
            let mut s = Solver::new(&Setup::from_config(&cfg, &lib), &sph);
            s.skip_still = skip;
            s.params.block_size = 32;
            s.sort();
            let mut left_out = 0.0f64;
            for _ in 0..12 {
                s.advance(1.0).unwrap();
                let d = s.disturbed_blocks();
                left_out = left_out.max(d.iter().filter(|&&d| !d).count() as f64 / d.len() as f64);
            }
            let bits =
                [&s.p.x, &s.p.vz, &s.p.u, &s.p.rho, &s.p.h].map(|f| f.iter().map(|v| v.to_bits()).collect::<Vec<_>>());
            (bits, s.step, left_out)
        };
        let (skipped, all) = (run(true), run(false));
        assert_eq!(skipped.1, all.1, "the same steps");
        assert!(skipped.0 == all.0, "the states differ");
        assert!(skipped.2 > 0.5, "{:.3} of the blocks left out at most", skipped.2);
    }

    /// A block set moving (one particle's velocity changed, in the target at rest)
    /// disturbs itself and every block paired with it, those that list it as well as
    /// those it lists, and no other that was still.
    #[test]
    fn a_moving_block_disturbs_its_partners_on_both_sides_of_the_list() {
        let mut s = crate::solver::smoke_after(0);
        s.params.block_size = 32;
        s.sort();
        s.build_blocks();
        let before = s.disturbed_blocks();
        let nb = s.blocks.n_blocks();
        // A still block in the middle of the store, with partners before and after it.
        let lists = |a: usize, b: usize| s.blocks.neighbours(a).contains(&(b as u32));
        let k = (nb / 2..nb)
            .find(|&k| !before[k] && (0..k).any(|a| lists(a, k)) && s.blocks.neighbours(k).len() > 1)
            .expect("a still block with partners on both sides");
        let at = s.blocks.range(k).start;
        s.p.vx[at] += 1.0;
        let after = s.disturbed_blocks();
        for b in 0..nb {
            let partner = b == k || lists(b, k) || lists(k, b);
            assert_eq!(after[b], before[b] || partner, "block {b} (partner of {k}: {partner})");
        }
    }
}
