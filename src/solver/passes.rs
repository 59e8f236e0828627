//! The passes over the pairs ([`PairPass`]): rates (continuity, momentum, energy,
//! max |mu|), velocity divergence and curl for the Balsara switch, and the kernel sum.

use super::pairs::{PairPass, PairScratch, PairSource, for_each_pair};
use crate::neighbours::BlockPairs;
use ejecta_kernels::kernel::w_simd;
use ejecta_kernels::pair::{
    PairLanes, PairParams, PairSums, accumulate_density_simd, accumulate_div_curl_simd, accumulate_pair_simd,
    accumulate_pairs_simd,
};
use ejecta_kernels::simd::{Vf, load};

/// [`for_each_pair`] of the [`RatesPass`] for the energy form and options of `pp`,
/// each with its own compiled pair loop.
pub(super) fn rates_pass(
    blocks: &BlockPairs,
    src: PairSource,
    pp: PairParams,
    skip_still: bool,
    outputs: [&mut [f32]; 6],
    active: Option<&[bool]>,
    scratch: &mut PairScratch,
) -> (u64, u64) {
    match (pp.symmetric_energy(), pp.extras()) {
        (true, false) => {
            for_each_pair(blocks, &RatesPass::<true, false> { src, pp, skip_still }, outputs, active, scratch)
        }
        (false, false) => {
            for_each_pair(blocks, &RatesPass::<false, false> { src, pp, skip_still }, outputs, active, scratch)
        }
        (true, true) => {
            for_each_pair(blocks, &RatesPass::<true, true> { src, pp, skip_still }, outputs, active, scratch)
        }
        (false, true) => {
            for_each_pair(blocks, &RatesPass::<false, true> { src, pp, skip_still }, outputs, active, scratch)
        }
    }
}

/// The rates pass: continuity, momentum, energy and max |mu| ([`accumulate_pair_simd`]),
/// for the energy form `SYMMETRIC_U` ([`PairParams::symmetric_energy`]) and the options
/// `EXTRAS` ([`PairParams::extras`]: the energies and Balsara factors in lanes).
pub(super) struct RatesPass<'a, const SYMMETRIC_U: bool, const EXTRAS: bool> {
    pub(super) src: PairSource<'a>,
    pp: PairParams,
    /// Skip the pairs of still blocks ([`PairPass::still`]); off to time every pair
    /// ([`Solver::skip_still`]) and to test the skip.
    skip_still: bool,
}

impl<const SYMMETRIC_U: bool, const EXTRAS: bool> PairPass<6> for RatesPass<'_, SYMMETRIC_U, EXTRAS> {
    type Sums = PairSums;
    const MAX: [bool; 6] = [false, false, false, false, false, true];

    fn source(&self) -> &PairSource<'_> {
        &self.src
    }

    fn lanes(&self, s: usize) -> PairLanes {
        let lanes = self.src.lanes(s).with_factors(self.pp);
        if !EXTRAS {
            return lanes;
        }
        let balsara = if self.pp.balsara { load(self.src.balsara, s, 1.0) } else { Vf::ONE };
        PairLanes { u: load(self.src.u, s, 0.0), balsara, ..lanes }
    }

    #[inline(always)]
    fn pair(&self, i: &PairLanes, j: &PairLanes, mask: Vf, si: &mut PairSums, sj: &mut PairSums) {
        accumulate_pair_simd::<SYMMETRIC_U, EXTRAS>(i, j, mask, self.pp, si, sj);
    }

    #[inline(always)]
    fn pairs<const K: usize>(
        &self,
        is: [&PairLanes; K],
        j: &PairLanes,
        masks: [Vf; K],
        sums: [&mut PairSums; K],
        sj: &mut PairSums,
    ) {
        accumulate_pairs_simd::<SYMMETRIC_U, EXTRAS, K>(is, j, masks, self.pp, sums, sj);
    }

    fn finish_lanes(&self, i: &PairLanes, sums: &PairSums) -> [Vf; 6] {
        let r = sums.rates(i, self.pp);
        [r.drho, r.ax, r.ay, r.az, r.du, r.mu_max]
    }

    #[inline(always)]
    fn finish_one(&self, partners: &PairLanes, k: usize, sums: &PairSums) -> [f32; 6] {
        let r = sums.rates_of_one(partners.rho.as_array()[k], partners.p_rho2.as_array()[k], self.pp);
        [r.drho, r.ax, r.ay, r.az, r.du, r.mu_max]
    }

    /// The common velocity of particles that all have zero (floored) pressure: between
    /// two such runs with equal velocities `v_ij = 0`, so `mu_ij = Pi_ij = 0` and every
    /// term of [`accumulate_pair_simd`] is `0 * F`. Early in an impact most of the target
    /// is at rest with zero pressure: at n_imp = 1e4, 94% of the particles at contact,
    /// 53% at 0.4 us, 17% at 1.0 us and none from 1.6 us on.
    fn still(&self, r: std::ops::Range<usize>) -> Option<[f32; 3]> {
        if !self.skip_still {
            return None;
        }
        let s = &self.src;
        still_velocity(s.p_rho2, [s.vx, s.vy, s.vz], r)
    }
}

/// The common velocity of the particles `r` where every one has zero (floored)
/// pressure `p_rho2` and the same velocity `v` ([`RatesPass::still`]).
pub(super) fn still_velocity(p_rho2: &[f32], v: [&[f32]; 3], r: std::ops::Range<usize>) -> Option<[f32; 3]> {
    let at = |k: usize| [v[0][k], v[1][k], v[2][k]];
    let v0 = at(r.start);
    r.into_iter().all(|k| p_rho2[k] == 0.0 && at(k) == v0).then_some(v0)
}

/// The velocity divergence and curl pass ([`accumulate_div_curl_simd`]), for the
/// Balsara switch.
pub(super) struct DivCurlPass<'a> {
    pub(super) src: PairSource<'a>,
}

impl PairPass<4> for DivCurlPass<'_> {
    type Sums = [Vf; 4];
    const MAX: [bool; 4] = [false; 4];

    fn source(&self) -> &PairSource<'_> {
        &self.src
    }

    fn lanes(&self, s: usize) -> PairLanes {
        self.src.lanes(s)
    }

    #[inline(always)]
    fn pair(&self, i: &PairLanes, j: &PairLanes, mask: Vf, si: &mut [Vf; 4], sj: &mut [Vf; 4]) {
        accumulate_div_curl_simd(i, j, mask, si, sj);
    }

    fn finish_lanes(&self, _: &PairLanes, sums: &[Vf; 4]) -> [Vf; 4] {
        *sums
    }

    #[inline(always)]
    fn finish_one(&self, _: &PairLanes, _: usize, sums: &[Vf; 4]) -> [f32; 4] {
        sums.map(|v| v.reduce_add())
    }

    /// The common velocity of the run: between two runs with equal velocities every
    /// term is `0 * F`.
    fn still(&self, r: std::ops::Range<usize>) -> Option<[f32; 3]> {
        let s = &self.src;
        let v = [s.vx[r.start], s.vy[r.start], s.vz[r.start]];
        r.into_iter().all(|k| [s.vx[k], s.vy[k], s.vz[k]] == v).then_some(v)
    }
}

/// The kernel-sum density pass ([`accumulate_density_simd`]), self term included.
pub(super) struct DensityPass<'a> {
    pub(super) src: PairSource<'a>,
}

impl PairPass<1> for DensityPass<'_> {
    type Sums = Vf;
    const MAX: [bool; 1] = [false];

    fn source(&self) -> &PairSource<'_> {
        &self.src
    }

    fn lanes(&self, s: usize) -> PairLanes {
        self.src.lanes(s)
    }

    #[inline(always)]
    fn pair(&self, i: &PairLanes, j: &PairLanes, mask: Vf, si: &mut Vf, sj: &mut Vf) {
        accumulate_density_simd(i, j, mask, si, sj);
    }

    fn finish_lanes(&self, i: &PairLanes, sums: &Vf) -> [Vf; 1] {
        [*sums + i.m * w_simd(Vf::ZERO, i.h)]
    }

    #[inline(always)]
    fn finish_one(&self, _: &PairLanes, _: usize, sums: &Vf) -> [f32; 1] {
        [sums.reduce_add()]
    }

    /// None: the kernel sum is not zero for particles at rest.
    fn still(&self, _: std::ops::Range<usize>) -> Option<[f32; 3]> {
        None
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::solver::pairs::pair_source;
    use crate::solver::{Solver, smoke_after};
    use ejecta_kernels::pair::{PairRates, accumulate_pair};
    use rayon::prelude::*;

    /// The SIMD pair loop (blocks, box pre-filter, lanes) against the scalar kernel over
    /// all pairs, on the smoke impact after 20 steps (shocked, moving, two bodies).
    /// Tolerance per particle and rate: 1e-4 of the sum of the magnitudes of its pair
    /// terms. Summing ~50 f32 terms in another order errs by at most ~50 * 6e-8 = 3e-6
    /// of that sum; one missed or doubled neighbour shifts the rate by ~1/50 of it.
    #[test]
    fn simd_rates_match_the_scalar_kernel_over_all_pairs() {
        rates_match_the_scalar_kernel(&mut smoke_after(20));
    }

    /// [`simd_rates_match_the_scalar_kernel_over_all_pairs`] with conductivity and the
    /// Balsara switch (the pair loop's `EXTRAS` variant), and the divergence and curl
    /// behind the Balsara factors against the scalar sums over all pairs (the same
    /// tolerance).
    #[test]
    fn simd_rates_with_the_options_match_the_scalar_kernel_over_all_pairs() {
        let mut s = smoke_after(20);
        (s.params.pair.conductivity, s.params.pair.balsara) = (1.0, true);
        rates_match_the_scalar_kernel(&mut s);
        let src = PairSource::of(&s.p);
        let n = s.p.len();
        let dc = &s.balsara.div_curl;
        let mut tested = 0;
        for i in 0..n {
            let (mut want, mut mag) = ([0.0f32; 4], [0.0f32; 4]);
            for j in (0..n).filter(|&j| j != i) {
                let mut one = [0.0f32; 4];
                ejecta_kernels::pair::accumulate_div_curl(&src.particle(i), &src.particle(j), &mut one);
                (0..4).for_each(|k| (want[k], mag[k]) = (want[k] + one[k], mag[k] + one[k].abs()));
            }
            for (k, got) in dc.iter().map(|f| f[i]).enumerate() {
                assert!((got - want[k]).abs() <= 1e-4 * mag[k], "div/curl {k} of {i}: {got} vs {}", want[k]);
            }
            tested += (mag[0] > 0.0) as usize;
        }
        assert!(tested > n / 4, "only {tested} particles with a velocity gradient");
        let f = &s.balsara.factor;
        assert!(f.iter().any(|&v| v < 0.5) && f.iter().any(|&v| v > 0.5), "the factors do not vary");
    }

    /// The rates of `s`'s pass against the scalar kernel summed over all pairs.
    fn rates_match_the_scalar_kernel(s: &mut Solver) {
        // The stored rates belong to the state before the closing kick: recompute them
        // from the state both paths now read.
        s.compute_rates();
        let src = PairSource { u: &s.p.u, balsara: &s.balsara.factor, ..PairSource::of(&s.p) };
        let visc = s.params.pair;
        let n = s.p.len();
        // Per particle: the rates and the sums of the magnitudes of their pair terms.
        let want: Vec<(PairRates, PairRates)> = (0..n)
            .into_par_iter()
            .map(|i| {
                let pi = src.particle(i);
                let (mut acc, mut mag) = (PairRates::default(), PairRates::default());
                for j in (0..n).filter(|&j| j != i) {
                    let mut one = PairRates::default();
                    accumulate_pair(&pi, &src.particle(j), visc, &mut one);
                    acc.drho += one.drho;
                    acc.ax += one.ax;
                    acc.ay += one.ay;
                    acc.az += one.az;
                    acc.du += one.du;
                    acc.mu_max = acc.mu_max.max(one.mu_max);
                    mag.drho += one.drho.abs();
                    mag.ax += one.ax.abs();
                    mag.ay += one.ay.abs();
                    mag.az += one.az.abs();
                    mag.du += one.du.abs();
                    mag.mu_max = acc.mu_max;
                }
                (acc, mag)
            })
            .collect();
        let p = &s.p;
        type Field<'a> = (&'static str, &'a [f32], fn(&PairRates) -> f32);
        let fields: [Field; 6] = [
            ("drho", &p.drho, |r| r.drho),
            ("ax", &p.ax, |r| r.ax),
            ("ay", &p.ay, |r| r.ay),
            ("az", &p.az, |r| r.az),
            ("du", &p.du, |r| r.du),
            ("mu_max", &p.mu_max, |r| r.mu_max),
        ];
        for (name, got, of) in fields {
            assert!(want.iter().any(|(w, _)| of(w) != 0.0), "{name}: all zero, the case tests nothing");
            for (i, (w, mag)) in want.iter().enumerate() {
                let err = (got[i] - of(w)).abs();
                assert!(
                    err <= 1e-4 * of(mag),
                    "{name} of particle {i}: SIMD {} against scalar {} (terms sum to {})",
                    got[i],
                    of(w),
                    of(mag)
                );
            }
        }
    }

    /// Skipping the pairs between still blocks of equal velocity changes no bit of any
    /// rate, nor the kernel calls counted for the re-sort rule. Five steps into the
    /// smoke impact a quarter of the blocks are still (the target ahead of the shock,
    /// the projectile); one of them is then given a pressure and another a velocity,
    /// which must end their stillness.
    #[test]
    fn skipping_still_pairs_changes_no_rate() {
        let mut s = smoke_after(2);
        let still_blocks = |s: &Solver| {
            let pass = RatesPass::<true, false> { src: PairSource::of(&s.p), pp: s.params.pair, skip_still: true };
            (0..s.blocks.n_blocks()).filter(|&b| pass.still(s.blocks.range(b)).is_some()).collect::<Vec<_>>()
        };
        let before = still_blocks(&s);
        let share = before.len() as f64 / s.blocks.n_blocks() as f64;
        assert!((0.1..0.9).contains(&share), "{share} of the blocks still: the case needs both kinds");
        let (b1, b2) = (before[before.len() / 3], before[2 * before.len() / 3]);
        let (k1, k2) = (s.blocks.range(b1).start, s.blocks.range(b2).start);
        s.p.p_rho2[k1] = 1e3;
        s.p.vx[k2] += 1.0;
        let after = still_blocks(&s);
        assert!(!after.contains(&b1) && !after.contains(&b2) && after.len() == before.len() - 2);
        let rates = |s: &mut Solver, skip_still: bool| {
            let p = &mut s.p;
            let out = [&mut p.drho[..], &mut p.ax, &mut p.ay, &mut p.az, &mut p.du, &mut p.mu_max];
            let src = pair_source!(p, &p.rho);
            let (calls, _) = rates_pass(&s.blocks, src, s.params.pair, skip_still, out, None, &mut s.pair_scratch);
            let bits = [&p.drho, &p.ax, &p.ay, &p.az, &p.du, &p.mu_max]
                .map(|f| f.iter().map(|v| v.to_bits()).collect::<Vec<_>>());
            (bits, calls)
        };
        let (all, calls_all) = rates(&mut s, false);
        let (skipped, calls_skipped) = rates(&mut s, true);
        assert!(all[1][k1] != 0 && all[1][k2] != 0, "the changed particles feel no force");
        assert_eq!(calls_skipped, calls_all);
        for (f, (a, b)) in all.iter().zip(&skipped).enumerate() {
            assert!(a == b, "field {f} differs");
        }
    }
}
