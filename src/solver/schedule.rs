//! The time-step schedule: one global kick-drift-kick step or a two-level cycle
//! ([`Solver::advance`], [`choose_cycle`]), and when to re-sort ([`Resort`]).

use super::{NonFinite, Params, Solver};
use crate::config::DensityMethod;
use crate::integrate::{self, Kick, SlowStep, Stage};
use crate::neighbours::BlockPairs;
use ejecta_kernels::eos::Eos;
use std::time::Instant;

impl Solver {
    /// Advances one step of at most `dt_max` (s), or a cycle of fine steps, and returns
    /// the time advanced.
    ///
    /// The two-level scheme (`sph.two_level_steps`, continuity density): where some
    /// blocks of particles need a much smaller step than the rest (the hot contact zone
    /// early in an impact), the step allowed by each block is compared with a threshold
    /// `T` ([`choose_cycle`]). Blocks below it are fast and take `k` kick-drift-kick
    /// steps (`k` = 2 or 3), `d_1 = T/k` and then each `d_i <= d_1`; the others are slow
    /// and take one step of their sum, which every one of their particles allows
    /// (`dt_i >= T = k d_1`). Every particle drifts at every fine step, so the forces
    /// between fine steps see the whole state; they are evaluated for the fast blocks
    /// only, from all their pairs, while the slow blocks keep the rates of the cycle's
    /// start ([`SlowStep`]). A slow particle's first kick assumes every `d_i = d_1`;
    /// where the fast particles then allow less, its half-step values and its drift so
    /// far are corrected at the last fine step. The cycle's end is a full step for
    /// everybody. Otherwise (no threshold that saves work), one global step as in
    /// docs/physics.md.
    ///
    /// With `sph.density_reinit_steps = N`, a continuity density is re-initialised from
    /// the kernel sum ([`Solver::reinit_density`]) after each advance that takes the
    /// step count past a multiple of `N`: the state it leaves (and a snapshot or restart
    /// of it) is the re-initialised one, so a resumed run does the same.
    pub fn advance(&mut self, dt_max: f64) -> Result<f64, NonFinite> {
        let before = self.step;
        let dt = self.advance_steps(dt_max)?;
        let n = self.params.reinit_steps;
        if n > 0 && self.params.density == DensityMethod::Continuity && self.step / n > before / n {
            self.reinit_density();
        }
        Ok(dt)
    }

    /// One step or cycle of [`Solver::advance`].
    fn advance_steps(&mut self, dt_max: f64) -> Result<f64, NonFinite> {
        if self.resort.due(self.params.sort_interval) || self.ghosts_stale() {
            self.sort();
            if self.params.two_level {
                // The new partition's list, to weigh a two-level cycle.
                self.build_blocks();
            }
        }
        let clock = Instant::now();
        let bdt = self.block_timesteps(None);
        let dt_min = smallest(&bdt);
        // The kicks borrow the EOS table while the passes change the solver.
        let eos = self.eos.clone();
        let dt = dt_min.min(dt_max);
        let k = kick(&self.params, &eos, dt);
        let continuity = k.continuity;
        if continuity
            && self.params.two_level
            && self.blocks.has_list()
            && let Some((t, steps)) = choose_cycle(&bdt, self.blocks.pair_weights(), dt_min, dt_max)
        {
            let fast: Vec<bool> = bdt.iter().map(|&d| (d as f64) < t).collect();
            let d1 = t / steps as f64;
            self.last_dt = d1;
            return self.cycle(&fast, steps, d1, k.step(d1), clock);
        }
        self.last_dt = dt;
        // A ghost's own integration keeps it its source's image (mirror.rs).
        integrate::predict(&mut self.p, &k);
        self.timings.integrate += clock.elapsed().as_secs_f64();
        if !continuity {
            self.compute_density();
            self.update_eos(false);
        }
        self.compute_rates();
        let clock = Instant::now();
        let finite = integrate::close(&mut self.p, &k);
        self.end_fine_step(dt, finite, clock)?;
        Ok(dt)
    }

    /// A cycle of `steps` fine steps ([`Solver::advance`]): the blocks flagged in `fast`
    /// take steps of `d1` (the step of `first`) and then of at most `d1` each, the
    /// others one step of their sum ([`SlowStep`]). Returns the sum.
    fn cycle(&mut self, fast: &[bool], steps: usize, d1: f64, first: Kick, clock: Instant) -> Result<f64, NonFinite> {
        let slow = SlowStep::new(first, steps, d1);
        let stages = runs(&self.blocks, fast, (None, Some(first)), (None, Some(slow.start(d1))));
        integrate::pass(&mut self.p, &stages);
        self.refresh_ghosts();
        self.timings.integrate += clock.elapsed().as_secs_f64();
        let (mut before, mut d, mut step) = (0.0, d1, first);
        for fine in 2..=steps {
            // The fast blocks' forces, with the slow blocks' predicted state as partners.
            self.compute_rates_of(Some(fast));
            let clock = Instant::now();
            let next_d = d1.min(smallest(&self.block_timesteps(Some(fast))));
            before += d;
            let next = first.step(next_d);
            let slow_kick = slow.then(before, next_d, fine == steps);
            let stages = runs(&self.blocks, fast, (Some(step), Some(next)), (None, Some(slow_kick)));
            let finite = integrate::pass(&mut self.p, &stages);
            self.refresh_ghosts();
            self.end_fine_step(d, finite, clock)?;
            (d, step) = (next_d, next);
        }
        self.compute_rates();
        let clock = Instant::now();
        let tau = before + d;
        let stages = runs(&self.blocks, fast, (Some(step), None), (Some(first.step(tau)), None));
        let finite = integrate::pass(&mut self.p, &stages);
        // Within the cycle a ghost's own integration may differ from its source's, and
        // its state is copied after each pass; after the last, its integrator's fields
        // too, so that the global steps after the cycle keep it an exact image.
        self.refresh_integrated();
        self.end_fine_step(d, finite, clock)?;
        Ok(tau)
    }

    /// Counts a fine step of `dt` (s) whose pass reported `finite` and began at
    /// `clock`; a non-finite pass is traced to its particle and field.
    fn end_fine_step(&mut self, dt: f64, finite: bool, clock: Instant) -> Result<(), NonFinite> {
        self.t += dt;
        self.step += 1;
        let checked = if finite { Ok(()) } else { self.check_finite() };
        self.timings.integrate += clock.elapsed().as_secs_f64();
        checked
    }
}

/// The smallest of the blocks' allowed steps (s).
pub(super) fn smallest(bdt: &[f32]) -> f64 {
    bdt.iter().copied().fold(f32::INFINITY, f32::min) as f64
}

/// The runs of consecutive `blocks` of one kind, fast (flagged in `fast`) or slow, each
/// with its kind's (close, predict).
pub(super) fn runs<'a>(blocks: &BlockPairs, fast: &[bool], f: KickPair<'a>, s: KickPair<'a>) -> Vec<Stage<'a>> {
    let mut stages: Vec<Stage> = Vec::new();
    for (b, &is_fast) in fast.iter().enumerate() {
        let end = blocks.range(b).end;
        let (close, predict) = if is_fast { f } else { s };
        match stages.last_mut() {
            Some(last) if fast[b - 1] == is_fast => last.end = end,
            _ => stages.push(Stage { end, close, predict }),
        }
    }
    stages
}

/// The (close, predict) of one kind of run in a pass ([`Stage`]).
pub(super) type KickPair<'a> = (Option<Kick<'a>>, Option<Kick<'a>>);

/// Share of a step's wall time in the pair loop (n_imp = 1e4: 0.105-0.115 of
/// 0.12-0.135 s); a cycle's partial passes pay the rest (lists, integration) about in
/// full (their integration passes are whole, and a list outgrown there is rebuilt).
pub(super) const PAIR_SHARE: f64 = 0.85;

/// The most fine steps a cycle takes. A slow block's step is then at most 3 times its
/// fast neighbours', within the factor of 4 that Saitoh & Makino (2009) found safe at
/// shocks. Early in the 1e5 run the bulk allows 2.5-4 times the smallest step.
pub(super) const MAX_CYCLE_STEPS: usize = 3;

/// Thresholds tried by [`choose_cycle`] per unit of `dt_min`:
/// `T/dt_min = 1 + k/CYCLE_BINS`, `k = 1..=(MAX_CYCLE_STEPS - 1) CYCLE_BINS`.
pub(super) const CYCLE_BINS: usize = 64;

/// A cycle is taken only if its estimated cost per unit of simulated time is below
/// this share of the global step's (the estimate is rough).
pub(super) const CYCLE_GAIN: f64 = 0.95;

/// The threshold `T` (s) and fine-step count `k` of a cycle ([`Solver::advance`]), if
/// one saves work: blocks whose smallest allowed step `bdt` is below `T` are fast (`k`
/// steps of at most `T/k`), the rest slow (one step). `k` is the fewest steps that keep
/// `T/k <= dt_min`, so every fast step is allowed; within a `k`, a larger `T` would
/// only add fast blocks. The cost of a cycle, in global steps, is a full step plus
/// `k - 1` times the pairs `pairs` (block, block, weight) that touch a fast block and
/// the rest of a step, against the `T/dt_min` global steps it replaces. `T` stays
/// within `dt_max`, the time to the next output.
pub(super) fn choose_cycle(
    bdt: &[f32],
    pairs: impl Iterator<Item = (usize, usize, f64)>,
    dt_min: f64,
    dt_max: f64,
) -> Option<(f64, usize)> {
    if !(dt_min.is_finite() && dt_min > 0.0) {
        return None;
    }
    let bins = (MAX_CYCLE_STEPS - 1) * CYCLE_BINS;
    let mut weight_below = vec![0.0f64; bins];
    let mut total = 0.0;
    for (a, b, w) in pairs {
        total += w;
        let k = ((bdt[a].min(bdt[b]) as f64 / dt_min - 1.0) * CYCLE_BINS as f64) as usize;
        if k < bins {
            weight_below[k] += w;
        }
    }
    if total <= 0.0 {
        return None;
    }
    let mut best: Option<(f64, f64, usize)> = None;
    let mut fast = 0.0;
    for (k, w) in weight_below.iter().enumerate() {
        fast += w;
        let t = dt_min * (1.0 + (k + 1) as f64 / CYCLE_BINS as f64);
        if t > dt_max {
            break;
        }
        let steps = 2 + k / CYCLE_BINS;
        let partial = (1.0 - PAIR_SHARE) + PAIR_SHARE * fast / total;
        let cost = (1.0 + (steps - 1) as f64 * partial) * dt_min / t;
        if cost < CYCLE_GAIN && best.is_none_or(|(c, _, _)| cost < c) {
            best = Some((cost, t, steps));
        }
    }
    best.map(|(_, t, steps)| (t, steps))
}

/// The integrator's parameters for a step of `dt` (s).
pub(super) fn kick<'a>(params: &Params, eos: &'a [Eos], dt: f64) -> Kick<'a> {
    let continuity = params.density == DensityMethod::Continuity;
    let (hmin, hmax) = params.h_clamp();
    Kick::new(hmin, hmax, continuity, eos, params.pressure_floor).step(dt)
}

/// When to re-sort: once the pair loop's extra work since the last sort, summed over
/// the steps, would have paid for a sort (a rent-or-buy rule), or after `sort_interval`
/// steps. The extra work of a pass is its growth in kernel calls over the first pass
/// after the sort, a count that does not depend on timing or threads, so the schedule
/// is reproducible. The order decays slowly: from the 1e4 run's state at 2.2 us, 40
/// steps without a sort added 0.5% of kernel calls, while a sort costs about 0.4 of a
/// pair loop (48 against 115 ms): at that rate the rule alone would wait about 80 steps,
/// and on the 1e4 run the cap of 100 steps decides.
#[derive(Clone, Copy, Debug, Default)]
pub(super) struct Resort {
    /// Kernel calls of the first pass after the sort (0 before it).
    calls0: u64,
    /// Extra pair-loop work since the sort, in whole passes.
    debt: f64,
    /// Passes since the sort.
    passes: u64,
}

/// A sort's cost in pair-loop passes (measured at n_imp = 1e4; both scale with N).
pub(super) const SORT_COST_PASSES: f64 = 0.4;

impl Resort {
    pub(super) fn after_pass(&mut self, calls: u64) {
        if self.calls0 == 0 {
            self.calls0 = calls.max(1);
        } else {
            self.debt += (calls as f64 / self.calls0 as f64 - 1.0).max(0.0);
        }
        self.passes += 1;
    }

    pub(super) fn due(&self, max_passes: u64) -> bool {
        self.debt >= SORT_COST_PASSES || self.passes >= max_passes
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The re-sort rule: steady work waits for the step cap; growing work re-sorts once
    /// the growth summed over the passes reaches a sort's cost.
    #[test]
    fn resort_when_the_extra_work_would_have_paid_for_a_sort() {
        let mut r = Resort::default();
        r.after_pass(1000);
        for _ in 0..98 {
            r.after_pass(1000);
            assert!(!r.due(100));
        }
        r.after_pass(990); // less work than after the sort owes nothing
        assert_eq!(r.debt, 0.0);
        assert!(r.due(100), "the cap of 100 passes");
        // 2% more calls each pass: 0.02 + 0.04 + ... reaches 0.4 at the 6th pass after
        // the first (0.42), not at the 5th (0.30).
        let mut r = Resort::default();
        r.after_pass(1000);
        for k in 1..=6 {
            r.after_pass(1000 + 20 * k);
            assert_eq!(r.due(100), k == 6, "pass {k}, debt {}", r.debt);
        }
    }

    /// The cycle threshold: none where every block allows the same step, or where the
    /// next output comes too soon for a cycle to gain; where a few blocks need a third of
    /// the others' step, `T = 2 dt_min` (the fast blocks' steps at their limit). Where
    /// 40% of the blocks allow 1.6 dt_min, making them fast costs more than the shorter
    /// cycle that leaves them slow: `T` just below 1.6 dt_min.
    #[test]
    fn a_cycle_is_chosen_only_where_it_saves_work() {
        let n = 100;
        // A chain of blocks, each paired with itself and the next, equal weights.
        let pairs = || (0..n).flat_map(|a| [(a, a, 1.0), (a, (a + 1).min(n - 1), 1.0)]);
        let uniform = vec![1e-9f32; n];
        assert_eq!(choose_cycle(&uniform, pairs(), 1e-9, 1.0), None);
        // A few hot blocks in a bulk that allows 2.2 times their step: two fine steps
        // (three of T/3 pay from a bulk at about 2.4 dt_min on).
        let mut hot = vec![2.2e-9f32; n];
        hot[10] = 1e-9;
        hot[11] = 1.5e-9;
        let (t, steps) = choose_cycle(&hot, pairs(), 1e-9, 1.0).expect("a cycle");
        assert_eq!(steps, 2);
        assert!((t - 2e-9).abs() < 1e-18, "T = {t:e}");
        assert_eq!(choose_cycle(&hot, pairs(), 1e-9, 1.1e-9), None, "the output is due first");
        // A bulk that allows 3.5 times: three fine steps, as far as the bulk allows
        // (T = 3 dt_min, or just below where the f32 step rounds under it).
        let mut hotter = hot.clone();
        hotter.iter_mut().filter(|d| **d > 2e-9).for_each(|d| *d = 3.5e-9);
        let (t, steps) = choose_cycle(&hotter, pairs(), 1e-9, 1.0).expect("a cycle");
        assert_eq!(steps, 3);
        assert!((t - 3e-9).abs() < 1e-18, "T = {t:e}");
        // The output due at 2.5 dt_min: three fine steps of T/3 still save more than two.
        let (t, steps) = choose_cycle(&hotter, pairs(), 1e-9, 2.5e-9).expect("a cycle");
        assert_eq!(steps, 3);
        assert!(t > 2.48e-9 && t <= 2.5e-9, "T = {t:e}");
        // 40% of the blocks allow 1.6 dt_min, the rest 2: T stops below the 40%.
        let mut warm = vec![2e-9f32; n];
        warm[..2 * n / 5].iter_mut().for_each(|d| *d = 1.6e-9);
        warm[0] = 1e-9;
        let (t, steps) = choose_cycle(&warm, pairs(), 1e-9, 1.0).expect("a cycle");
        assert_eq!(steps, 2);
        assert!(t > 1.55e-9 && t <= 1.6e-9, "T = {t:e}");
    }
}
