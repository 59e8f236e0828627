//! The SPH solver: rates, kick-drift-kick integrator, time step, diagnostics
//! (docs/physics.md sections 1 and 3).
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
//! (the element-wise parts in two passes over the particles, [`crate::integrate`]),
//! with `dh/dt = -(h / (3 rho)) drho/dt` and `h` clamped to `[h_min, h_max]` times each
//! particle's `h0`. Where blocks of particles allow two or three times the smallest
//! step, a two-level cycle replaces two or three such steps: those blocks take one
//! step, the others two or three ([`Solver::advance`]). The pressure entering the forces is floored at `pressure_floor`
//! (no tension); the stored `p` is the EOS value, and `p_peak` its running maximum.

use crate::config::{ContinuityForm, DensityMethod, EnergyEquation, InitialDensity, SphSection};
use crate::integrate::{self, CH, Kick, SlowStep, Stage, all_finite};
use crate::neighbours::{BlockPairs, Motion, VectorBox, split_at_starts};
use crate::order::Orderer;
use crate::particles::Particles;
use crate::setup::Setup;
use ejecta_kernels::eos::Eos;
use ejecta_kernels::kernel::w_simd;
use ejecta_kernels::pair::{
    PairLanes, PairParams, PairSums, Viscosity, accumulate_density_simd, accumulate_div_curl_simd,
    accumulate_pair_simd, accumulate_pairs_simd, balsara_factor,
};
#[cfg(test)]
use ejecta_kernels::pair::{PairRates, accumulate_pair};
use ejecta_kernels::simd::{LANES, Vf, load, tail_mask};
use ejecta_kernels::timestep::Timestep;
use rayon::prelude::*;
use std::time::Instant;

/// Largest supported block, in SIMD vectors of i-particles: 256 particles at either
/// lane width.
pub const MAX_BLOCK_VECTORS: usize = 256 / LANES;

/// Lane sets of [`BoxLanes`]: one vector box per lane.
const BOX_SETS: usize = MAX_BLOCK_VECTORS.div_ceil(LANES);

/// Above the round-off of an f32 kernel sum over an interior particle's ~60 neighbours
/// (1.2e-6 of the f64 lattice sum on the planar case, tested), below which a kernel-sum
/// share counts as full ([`Solver::start_from_kernel_sum`]).
const FULL_SHARE_TOLERANCE: f32 = 1e-5;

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
    /// Viscosity and energy-equation form.
    pub pair: PairParams,
    /// Continuity or kernel-sum density.
    pub density: DensityMethod,
    /// Where a continuity density starts.
    pub initial_density: InitialDensity,
    /// `eta` of `h = eta (m/rho)^(1/3)` (summation density).
    pub eta: f32,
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
    /// Most steps between re-sorts ([`Resort`] decides sooner ones).
    pub sort_interval: u64,
    /// Whether particles whose blocks allow it take cycles of fine steps ([`Solver::advance`]).
    pub two_level: bool,
}

impl Params {
    /// From the `[sph]` section.
    pub fn from_config(s: &SphSection) -> Self {
        Params {
            pair: PairParams {
                visc: Viscosity { alpha: s.alpha as f32, beta: s.beta as f32, eps: 0.01 },
                u_self_weight: match s.energy_equation {
                    EnergyEquation::Symmetric => 0.5,
                    EnergyEquation::Asymmetric => 1.0,
                },
                drho_volume: match s.continuity {
                    ContinuityForm::Volume => 1.0,
                    ContinuityForm::Standard => 0.0,
                },
                conductivity: s.conductivity as f32,
                balsara: s.balsara,
            },
            density: s.density,
            initial_density: s.initial_density,
            eta: s.eta as f32,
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
            two_level: s.two_level_steps,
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

/// Wall time spent in each part of the step (s), accumulated since the solver started.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct StepTimings {
    /// Morton re-sorts.
    pub sort: f64,
    /// Block and pair-list builds.
    pub neighbours: f64,
    /// The pair loop.
    pub rates: f64,
    /// EOS evaluations.
    pub eos: f64,
    /// Kicks, drift, time step, checks.
    pub integrate: f64,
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
    /// Where the time went.
    pub timings: StepTimings,
    /// Force evaluations so far: particles whose rates a pass computed.
    pub particle_updates: u64,
    /// Kernel calls of the rate passes so far, those skipped as still included.
    pub kernel_calls: u64,
    /// Kernel calls skipped as still ([`PairPass::still`]).
    pub still_calls: u64,
    /// Leave out the pairs of still blocks (default). Their terms are exactly zero, so
    /// the results are the same bits either way: off only to time every pair.
    pub skip_still: bool,
    orderer: Orderer,
    resort: Resort,
    /// The current (fine) step (s), 0 before the first: what the pair list's skins are
    /// sized by.
    last_dt: f64,
    /// The pair loop's buffers kept between passes.
    pair_scratch: PairScratch,
    /// With the Balsara switch, each particle's factor (store order, made before every
    /// rates pass) and the divergence and curl sums it comes from; empty without.
    balsara: BalsaraFactors,
}

/// The Balsara switch's per-particle state ([`Solver::update_balsara`]).
#[derive(Default)]
struct BalsaraFactors {
    factor: Vec<f32>,
    div_curl: [Vec<f32>; 4],
}

/// The steps of the current length a pair list's skins are sized to outlast (a list
/// is rebuilt when a block outgrows its skin, whatever this says). Rebuilding the
/// list is most of the neighbour search (at n_imp = 1e5 late in the run, 0.09-0.15 s
/// of the descent against 0.006 s for the boxes).
const LIST_STEPS: f64 = 4.0;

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

    /// Wraps a particle state of `setup` read back from a snapshot at time `t` and step
    /// `step`, keeping its stored rates (they are the ones the uninterrupted run would
    /// use for its next kick), so that a resumed run continues the same trajectory.
    pub fn resume(setup: &Setup, sph: &SphSection, p: Particles, t: f64, step: u64) -> Self {
        let eos = setup.materials.iter().map(|m| m.eos).collect();
        let mut s = Self::wrap(p, eos, Params::from_config(sph), t, step);
        s.sort();
        // The pair list weighs a first two-level cycle, as in the uninterrupted run.
        s.build_blocks();
        s.update_eos(false);
        s
    }

    fn wrap(p: Particles, eos: Vec<Eos>, params: Params, t: f64, step: u64) -> Self {
        Solver {
            p,
            eos,
            params,
            t,
            step,
            blocks: BlockPairs::default(),
            timings: StepTimings::default(),
            particle_updates: 0,
            kernel_calls: 0,
            still_calls: 0,
            skip_still: true,
            orderer: Orderer::default(),
            resort: Resort::default(),
            last_dt: 0.0,
            pair_scratch: PairScratch::default(),
            balsara: BalsaraFactors::default(),
        }
    }

    /// Wraps an initial particle state at time `t` and step `step`, and evaluates the
    /// rates (after the kernel-sum density, with that method).
    pub fn from_particles(p: Particles, eos: Vec<Eos>, params: Params, t: f64, step: u64) -> Self {
        let mut s = Self::wrap(p, eos, params, t, step);
        s.sort();
        match (s.params.density, s.params.initial_density) {
            (DensityMethod::Summation, _) => s.compute_density(),
            (DensityMethod::Continuity, InitialDensity::KernelSum) => s.start_from_kernel_sum(),
            (DensityMethod::Continuity, InitialDensity::Uniform) => {}
        }
        // compute_rates leaves p as it is, so its peak can be taken first.
        s.update_eos(true);
        s.compute_rates();
        s
    }

    /// Pressure, sound speed and the floored `P/rho^2` of every particle, and with
    /// `peak` the peak pressure ([`integrate::eos`]).
    fn update_eos(&mut self, peak: bool) {
        let clock = Instant::now();
        integrate::eos(&mut self.p, &self.eos, self.params.pressure_floor, peak);
        self.timings.eos += clock.elapsed().as_secs_f64();
    }

    /// Re-sorts the store in Morton order and re-partitions the neighbour blocks.
    fn sort(&mut self) {
        let clock = Instant::now();
        self.resort = Resort::default();
        self.orderer.sort_in_blocks(&mut self.p, &mut self.blocks, self.params.block_size);
        self.timings.sort += clock.elapsed().as_secs_f64();
    }

    /// Updates the block boxes and pair list ([`Solver::build_blocks`]) and evaluates
    /// drho/dt, dv/dt, du/dt and max |mu| (symmetric pair loop, SIMD lanes, rayon over
    /// tiles).
    fn compute_rates(&mut self) {
        let calls = self.compute_rates_of(None);
        self.resort.after_pass(calls);
    }

    /// [`Solver::compute_rates`] for the blocks flagged in `active` only (all without),
    /// from all their pairs; the other blocks keep their rates. Returns the kernel calls.
    fn compute_rates_of(&mut self, active: Option<&[bool]>) -> u64 {
        self.build_blocks();
        if self.params.pair.balsara {
            self.update_balsara();
        }
        let clock = Instant::now();
        let p = &mut self.p;
        let src = PairSource { u: &p.u, balsara: &self.balsara.factor, ..pair_source!(p, &p.rho) };
        let outputs = [&mut p.drho[..], &mut p.ax, &mut p.ay, &mut p.az, &mut p.du, &mut p.mu_max];
        let (pp, skip_still) = (self.params.pair, self.skip_still);
        let (calls, still) = rates_pass(&self.blocks, src, pp, skip_still, outputs, active, &mut self.pair_scratch);
        self.kernel_calls += calls;
        self.still_calls += still;
        self.particle_updates += match active {
            None => p.len() as u64,
            Some(f) => (0..f.len()).filter(|&b| f[b]).map(|b| self.blocks.range(b).len() as u64).sum(),
        };
        self.timings.rates += clock.elapsed().as_secs_f64();
        calls
    }

    /// The Balsara factor of every particle from the divergence and curl of the current
    /// state ([`balsara_factor`]): over all blocks, also for a pass over some, since the
    /// factors of the others would be those of an earlier order of the store.
    fn update_balsara(&mut self) {
        let clock = Instant::now();
        let (p, b) = (&self.p, &mut self.balsara);
        let n = p.len();
        b.div_curl.iter_mut().for_each(|f| f.resize(n, 0.0));
        let pass = DivCurlPass { src: pair_source!(p, &p.rho) };
        let [d, cx, cy, cz] = &mut b.div_curl;
        for_each_pair(&self.blocks, &pass, [&mut d[..], cx, cy, cz], None, &mut self.pair_scratch);
        b.factor.resize(n, 1.0);
        let dc = &b.div_curl;
        b.factor.par_iter_mut().enumerate().with_min_len(CH).for_each(|(k, f)| {
            *f = balsara_factor([dc[0][k], dc[1][k], dc[2][k], dc[3][k]], p.c[k], p.h[k]);
        });
        self.timings.rates += clock.elapsed().as_secs_f64();
    }

    /// The blocks' boxes, and the pair list kept or rebuilt ([`BlockPairs::update`])
    /// to outlast about [`LIST_STEPS`] steps of the last length.
    fn build_blocks(&mut self) {
        let clock = Instant::now();
        let p = &self.p;
        let motion = Motion { v: [&p.vx, &p.vy, &p.vz], horizon: (LIST_STEPS * self.last_dt) as f32 };
        self.blocks.update(&p.x, &p.y, &p.z, &p.h, motion);
        self.timings.neighbours += clock.elapsed().as_secs_f64();
    }

    /// The kernel sums `S_i = sum_j m_j W(r_ij, h_ij)` (self included) of the current
    /// positions, into `rho_half`.
    fn kernel_sums(&mut self) {
        self.build_blocks();
        let clock = Instant::now();
        let p = &mut self.p;
        // The density term does not read `rho`.
        let pass = DensityPass { src: pair_source!(p, &p.rho) };
        for_each_pair(&self.blocks, &pass, [&mut p.rho_half[..]], None, &mut self.pair_scratch);
        self.timings.rates += clock.elapsed().as_secs_f64();
    }

    /// Kernel-sum density `rho_i = sum_j m_j W(r_ij, h_ij)` (self included), then
    /// `h_i = eta (m_i/rho_i)^(1/3)` within the clamp: the `summation` density method.
    fn compute_density(&mut self) {
        self.kernel_sums();
        let clock = Instant::now();
        let p = &mut self.p;
        // `rho_half` is the integrator's, and a kernel-sum density does not read it.
        std::mem::swap(&mut p.rho, &mut p.rho_half);
        let (eta, hmin, hmax) = (self.params.eta, self.params.h_min_factor, self.params.h_max_factor);
        (p.h.par_chunks_mut(CH), p.rho.par_chunks(CH), p.m.par_chunks(CH), p.h0.par_chunks(CH))
            .into_par_iter()
            .for_each(|(h, rho, m, h0)| {
                for k in 0..h.len() {
                    h[k] = (eta * (m[k] / rho[k]).cbrt()).clamp(hmin * h0[k], hmax * h0[k]);
                }
            });
        self.timings.rates += clock.elapsed().as_secs_f64();
    }

    /// The `kernel_sum` start of a continuity density ([`InitialDensity::KernelSum`]):
    /// `rho_i = rho_i min(1, S_i / S_full)` with `S_i = sum_j m_j W(r_ij, h_ij)` (self
    /// included, every body's particles) and `S_full` the sum at an interior site of
    /// the particle's own lattice ([`crate::setup::fcc_kernel_sum`]), and `h_i` scaled
    /// by `(rho_old/rho_new)^(1/3)` within the clamp. A share within
    /// [`FULL_SHARE_TOLERANCE`] of one counts as one, so that interior particles keep
    /// their density to the bit, and a body at rest stays at zero pressure and its
    /// blocks still.
    fn start_from_kernel_sum(&mut self) {
        self.kernel_sums();
        let clock = Instant::now();
        let p = &mut self.p;
        // Kinds of particles (mass, density, h0) are few: one full sum each.
        let mut full: Vec<([u32; 3], f32)> = Vec::new();
        let (hmin, hmax) = (self.params.h_min_factor, self.params.h_max_factor);
        for k in 0..p.len() {
            let key = [p.m[k], p.rho[k], p.h0[k]].map(f32::to_bits);
            let s_full = match full.iter().find(|(c, _)| *c == key) {
                Some(&(_, s)) => s,
                None => {
                    let s = crate::setup::fcc_kernel_sum(p.m[k] as f64, p.rho[k] as f64, p.h0[k] as f64) as f32;
                    full.push((key, s));
                    s
                }
            };
            let share = p.rho_half[k] / s_full;
            if share < 1.0 - FULL_SHARE_TOLERANCE {
                p.rho[k] *= share;
                p.h[k] = (p.h[k] / share.cbrt()).clamp(hmin * p.h0[k], hmax * p.h0[k]);
            }
        }
        self.timings.rates += clock.elapsed().as_secs_f64();
    }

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

    /// Bytes held between passes by the pair loop: its rows of partner sums and the
    /// blocks' stillness.
    pub fn pair_loop_bytes(&self) -> usize {
        self.pair_scratch.bytes()
    }

    /// The time step allowed by every particle (s): CFL and acceleration criteria.
    pub fn timestep(&self) -> f64 {
        smallest(&self.block_timesteps(None))
    }

    /// The smallest step allowed within each block (s); `+inf` for blocks not flagged
    /// in `only`.
    fn block_timesteps(&self, only: Option<&[bool]>) -> Vec<f32> {
        let p = &self.p;
        let ts = self.params.timestep;
        (0..self.blocks.n_blocks())
            .into_par_iter()
            .map(|b| {
                let mut best = Vf::splat(f32::INFINITY);
                let r = self.blocks.range(b);
                if only.is_none_or(|f| f[b]) {
                    for s in r.clone().step_by(LANES) {
                        let (ax, ay, az) = (load(&p.ax, s, 0.0), load(&p.ay, s, 0.0), load(&p.az, s, 0.0));
                        let a = (ax * ax + ay * ay + az * az).sqrt();
                        let dt = ts.particle_dt_simd(
                            load(&p.h, s, 1.0),
                            load(&p.c, s, 1.0),
                            load(&p.mu_max, s, 0.0),
                            a,
                            tail_mask(r.end - s),
                        );
                        best = best.min(dt);
                    }
                }
                best.to_array().iter().fold(f32::INFINITY, |a, &b| a.min(b))
            })
            .collect()
    }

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
    pub fn advance(&mut self, dt_max: f64) -> Result<f64, NonFinite> {
        if self.resort.due(self.params.sort_interval) {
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
            self.end_fine_step(d, finite, clock)?;
            (d, step) = (next_d, next);
        }
        self.compute_rates();
        let clock = Instant::now();
        let tau = before + d;
        let stages = runs(&self.blocks, fast, (Some(step), None), (Some(first.step(tau)), None));
        let finite = integrate::pass(&mut self.p, &stages);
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

    /// Global sums (f64) over the particles: over fixed runs of particles in parallel,
    /// then the runs' sums in order, so that they come out the same bit for bit at
    /// any thread count and from run to run (rayon's adaptive splits summed in a
    /// different order each run, which changed the log's last digits).
    pub fn diagnostics(&self) -> Diagnostics {
        const RUN: usize = 4096;
        let p = &self.p;
        let v_ej2 = self.params.ejecta_speed * self.params.ejecta_speed;
        let zero = Diagnostics { finite: true, p_max: f64::MIN, ..Default::default() };
        let runs: Vec<Diagnostics> = (0..p.len().div_ceil(RUN))
            .into_par_iter()
            .map(|r| {
                (r * RUN..p.len().min((r + 1) * RUN)).fold(zero, |mut d, k| {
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

/// The smallest of the blocks' allowed steps (s).
fn smallest(bdt: &[f32]) -> f64 {
    bdt.iter().copied().fold(f32::INFINITY, f32::min) as f64
}

/// The runs of consecutive `blocks` of one kind, fast (flagged in `fast`) or slow, each
/// with its kind's (close, predict).
fn runs<'a>(blocks: &BlockPairs, fast: &[bool], f: KickPair<'a>, s: KickPair<'a>) -> Vec<Stage<'a>> {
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
type KickPair<'a> = (Option<Kick<'a>>, Option<Kick<'a>>);

/// Share of a step's wall time in the pair loop (n_imp = 1e4: 0.105-0.115 of
/// 0.12-0.135 s); a cycle's partial passes pay the rest (lists, integration) about in
/// full (their integration passes are whole, and a list outgrown there is rebuilt).
const PAIR_SHARE: f64 = 0.85;

/// The most fine steps a cycle takes. A slow block's step is then at most 3 times its
/// fast neighbours', within the factor of 4 that Saitoh & Makino (2009) found safe at
/// shocks. Early in the 1e5 run the bulk allows 2.5-4 times the smallest step.
const MAX_CYCLE_STEPS: usize = 3;

/// Thresholds tried by [`choose_cycle`] per unit of `dt_min`:
/// `T/dt_min = 1 + k/CYCLE_BINS`, `k = 1..=(MAX_CYCLE_STEPS - 1) CYCLE_BINS`.
const CYCLE_BINS: usize = 64;

/// A cycle is taken only if its estimated cost per unit of simulated time is below
/// this share of the global step's (the estimate is rough).
const CYCLE_GAIN: f64 = 0.95;

/// The threshold `T` (s) and fine-step count `k` of a cycle ([`Solver::advance`]), if
/// one saves work: blocks whose smallest allowed step `bdt` is below `T` are fast (`k`
/// steps of at most `T/k`), the rest slow (one step). `k` is the fewest steps that keep
/// `T/k <= dt_min`, so every fast step is allowed; within a `k`, a larger `T` would
/// only add fast blocks. The cost of a cycle, in global steps, is a full step plus
/// `k - 1` times the pairs `pairs` (block, block, weight) that touch a fast block and
/// the rest of a step, against the `T/dt_min` global steps it replaces. `T` stays
/// within `dt_max`, the time to the next output.
fn choose_cycle(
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
fn kick<'a>(params: &Params, eos: &'a [Eos], dt: f64) -> Kick<'a> {
    let continuity = params.density == DensityMethod::Continuity;
    Kick::new(params.h_min_factor, params.h_max_factor, continuity, eos, params.pressure_floor).step(dt)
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
struct Resort {
    /// Kernel calls of the first pass after the sort (0 before it).
    calls0: u64,
    /// Extra pair-loop work since the sort, in whole passes.
    debt: f64,
    /// Passes since the sort.
    passes: u64,
}

/// A sort's cost in pair-loop passes (measured at n_imp = 1e4; both scale with N).
const SORT_COST_PASSES: f64 = 0.4;

impl Resort {
    fn after_pass(&mut self, calls: u64) {
        if self.calls0 == 0 {
            self.calls0 = calls.max(1);
        } else {
            self.debt += (calls as f64 / self.calls0 as f64 - 1.0).max(0.0);
        }
        self.passes += 1;
    }

    fn due(&self, max_passes: u64) -> bool {
        self.debt >= SORT_COST_PASSES || self.passes >= max_passes
    }
}

/// Tiles of the symmetric pair loop: contiguous runs of blocks, each worked through by
/// one thread in a fixed order. A fixed count (not one per thread) makes every sum come
/// out the same whatever the number of threads.
const TILES: usize = 64;

/// The i-vectors a partner reaches are evaluated `GROUP` at a time
/// ([`PairPass::pairs`]). On the AVX2 Zen 2 machine 2 took 0.96 of the time of one at a
/// time (pair pass at 3.8 us); 3 and 4 took 1.05 and 1.06, evaluating more vectors with
/// no lane in the support.
const GROUP: usize = 2;

/// Particles in the largest block.
const MAX_BLOCK: usize = MAX_BLOCK_VECTORS * LANES;

/// One symmetric pass over the pairs: what is evaluated per pair and how the sums of a
/// particle become its `N` outputs.
///
/// Particles in lanes, whether an i-vector, a vector of partners or one partner
/// broadcast from it ([`PairLanes::lane`]), are [`PairLanes`] in every pass.
trait PairPass<const N: usize>: Sync {
    /// Per-lane sums.
    type Sums: Copy + Default;
    /// Outputs combined by `max`, not by sum.
    const MAX: [bool; N];
    /// The particles (positions and `h` for the box tests).
    fn source(&self) -> &PairSource<'_>;
    /// The i-vector, or vector of partners, starting at particle `s` (padded past the
    /// end).
    fn lanes(&self, s: usize) -> PairLanes;
    /// Adds the pairs `(i[k], j[k])` of the lanes in `mask` to both particles' sums.
    fn pair(&self, i: &PairLanes, j: &PairLanes, mask: Vf, si: &mut Self::Sums, sj: &mut Self::Sums);
    /// [`PairPass::pair`] for each of `is` in turn (or together, to the same bits).
    #[inline(always)]
    fn pairs<const K: usize>(
        &self,
        is: [&PairLanes; K],
        j: &PairLanes,
        masks: [Vf; K],
        sums: [&mut Self::Sums; K],
        sj: &mut Self::Sums,
    ) {
        for ((i, m), si) in is.into_iter().zip(masks).zip(sums) {
            self.pair(i, j, m, si, sj);
        }
    }
    /// The outputs of the i-vector `i` from its sums.
    fn finish_lanes(&self, i: &PairLanes, sums: &Self::Sums) -> [Vf; N];
    /// The outputs of the partner in lane `k` of `partners` from its sums spread over
    /// the lanes.
    fn finish_one(&self, partners: &PairLanes, k: usize, sums: &Self::Sums) -> [f32; N];
    /// `Some(v)` where every pair between particles of `r` and of another run with the
    /// same `Some(v)` adds exactly zero to every sum (such pairs are skipped).
    fn still(&self, r: std::ops::Range<usize>) -> Option<[f32; 3]>;
}

/// Adds (or, for `MAX` fields, takes the max of) `vals` into `out` at `at`.
#[inline]
fn combine<const N: usize>(out: &mut [&mut [f32]; N], at: usize, vals: [&[f32]; N], max: [bool; N]) {
    for ((o, v), m) in out.iter_mut().zip(vals).zip(max) {
        let o = &mut o[at..at + v.len()];
        if m {
            o.iter_mut().zip(v).for_each(|(o, &v)| *o = o.max(v));
        } else {
            o.iter_mut().zip(v).for_each(|(o, &v)| *o += v);
        }
    }
}

/// The symmetric pair loop of the density and rate passes: every pair within reach is
/// evaluated once and adds to both particles, half the kernel work of a loop that
/// visits each pair from both sides.
///
/// Block `A` takes its neighbour blocks `B >= A` (in `A` itself only the pairs `i < j`).
/// Its i-particles sit in SIMD lanes, each i-vector with its own box; the particles of
/// `B` are tested against the boxes in lanes, and each one that can reach a vector is
/// broadcast once to all the vectors it can reach, its own sums gathered in lanes and
/// reduced once. Partner sums for blocks of the same tile are added directly; those for
/// other tiles are kept per block and added after every tile is done, in tile order,
/// so the result does not depend on the schedule. Pairs of two blocks with the same
/// [`PairPass::still`] are not evaluated. The vector boxes of `blocks` must be those of
/// the current positions ([`BlockPairs::update`] since the last drift), as every pass
/// makes sure. Returns the kernel calls, those of the skipped pairs included, and the
/// skipped ones.
fn for_each_pair<P: PairPass<N>, const N: usize>(
    blocks: &BlockPairs,
    pass: &P,
    mut outputs: [&mut [f32]; N],
    active: Option<&[bool]>,
    scratch: &mut PairScratch,
) -> (u64, u64) {
    let nb = blocks.n_blocks();
    scratch.still.clear();
    scratch.still.par_extend((0..nb).into_par_iter().map(|b| pass.still(blocks.range(b))));
    let (pool, still) = (&mut scratch.rows, &scratch.still[..]);
    let nt = TILES.min(nb).max(1);
    let bounds: Vec<usize> = (0..=nt).map(|t| t * nb / nt).collect();
    let tile_starts: Vec<u32> = bounds.iter().map(|&b| blocks.starts[b]).collect();
    fn per_tile<'a, const N: usize>(outputs: &'a mut [&mut [f32]; N], starts: &[u32]) -> Vec<[&'a mut [f32]; N]> {
        let mut per_field = outputs.each_mut().map(|f| split_at_starts(f, starts).into_iter());
        (1..starts.len()).map(|_| per_field.each_mut().map(|f| f.next().expect("one slice per tile"))).collect()
    }
    pool.resize_with(nt, Vec::new);
    let exports: Vec<Exports> = per_tile(&mut outputs, &tile_starts)
        .into_par_iter()
        .zip(pool.par_iter_mut())
        .enumerate()
        .map(|(t, (mut out, buf))| {
            let tile = bounds[t]..bounds[t + 1];
            let exports = Exports::of_tile(blocks, tile.clone(), N, active, std::mem::take(buf));
            tile_pairs(blocks, pass, &mut out, tile, tile_starts[t] as usize, Skips { active, still }, exports)
        })
        .collect();
    per_tile(&mut outputs, &tile_starts).into_par_iter().enumerate().for_each(|(t, mut out)| {
        let base = tile_starts[t] as usize;
        // Only earlier tiles export to this one (partners are later blocks).
        for e in &exports[..t] {
            let lo = e.blocks.partition_point(|&b| (b as usize) < bounds[t]);
            let hi = e.blocks.partition_point(|&b| (b as usize) < bounds[t + 1]);
            for (k, &jb) in e.blocks[lo..hi].iter().enumerate() {
                let jr = blocks.range(jb as usize);
                let vals = &e.sums[e.offsets[lo + k] as usize..e.offsets[lo + k + 1] as usize];
                let rows: [&[f32]; N] = std::array::from_fn(|f| &vals[f * jr.len()..(f + 1) * jr.len()]);
                combine(&mut out, jr.start - base, rows, P::MAX);
            }
        }
    });
    let calls = exports.iter().map(|e| (e.calls, e.still_calls)).fold((0, 0), |a, c| (a.0 + c.0, a.1 + c.1));
    pool.iter_mut().zip(exports).for_each(|(buf, e)| *buf = e.sums);
    calls
}

/// Whether block `b` takes its outputs in a pass over the `active` blocks (all without).
fn is_active(active: Option<&[bool]>, b: usize) -> bool {
    active.is_none_or(|f| f[b])
}

/// What the pair loop keeps from pass to pass: buffers that, allocated afresh, came
/// zeroed from the system by page faults every pass.
#[derive(Default)]
struct PairScratch {
    /// Rows of partner sums for later tiles, one buffer per tile ([`Exports::of_tile`]).
    rows: Vec<Vec<f32>>,
    /// [`PairPass::still`] of each block.
    still: Vec<Option<[f32; 3]>>,
}

impl PairScratch {
    /// Bytes held.
    fn bytes(&self) -> usize {
        self.rows.iter().map(|r| r.capacity() * 4).sum::<usize>()
            + self.still.capacity() * std::mem::size_of::<Option<[f32; 3]>>()
    }
}

/// The pairs a pass leaves out: those without an `active` block (none without), and
/// those between two blocks with the same [`PairPass::still`].
#[derive(Clone, Copy)]
struct Skips<'a> {
    active: Option<&'a [bool]>,
    still: &'a [Option<[f32; 3]>],
}

/// The pairs of the blocks `tile` (one tile of [`for_each_pair`]) into `out`, whose
/// slices start at particle `base`; returns what the tile owes to later tiles. With
/// `active`, only the pairs that touch an active block, and only active blocks'
/// outputs (the others are left as they are).
#[inline(never)]
fn tile_pairs<P: PairPass<N>, const N: usize>(
    blocks: &BlockPairs,
    pass: &P,
    out: &mut [&mut [f32]; N],
    tile: std::ops::Range<usize>,
    base: usize,
    skips: Skips,
    mut exports: Exports,
) -> Exports {
    let active = skips.active;
    let (b0, b1) = (tile.start, tile.end);
    let pos = pass.source();
    for b in tile.clone().filter(|&b| is_active(active, b)) {
        let r = blocks.range(b);
        out.iter_mut().for_each(|f| f[r.start - base..r.end - base].fill(0.0));
    }
    let mut jbuf = [[0.0f32; MAX_BLOCK]; N];
    // Per-block state, set for the block's `nv` vectors only (clearing all
    // MAX_BLOCK_VECTORS entries per block was 6% of the pass's instructions).
    let mut iv = [PairLanes::default(); MAX_BLOCK_VECTORS];
    let mut acc = [P::Sums::default(); MAX_BLOCK_VECTORS];
    let mut masks = [Vf::ZERO; MAX_BLOCK_VECTORS];
    for a in b0..b1 {
        let a_active = is_active(active, a);
        if !a_active && !blocks.neighbours(a).iter().any(|&jb| is_active(active, jb as usize)) {
            continue;
        }
        let range = blocks.range(a);
        let nv = range.len().div_ceil(LANES);
        for v in 0..nv {
            let s = range.start + v * LANES;
            iv[v] = pass.lanes(s);
            acc[v] = P::Sums::default();
            masks[v] = tail_mask(range.end - s);
        }
        let boxes = blocks.vector_boxes(a);
        let lanes = BoxLanes::of(boxes);
        for &jb in blocks.neighbours(a) {
            let jb_active = is_active(active, jb as usize);
            if !a_active && !jb_active {
                continue;
            }
            let jr = blocks.range(jb as usize);
            let same = jb as usize == a;
            // Every pair adds exactly zero: only its kernel calls are counted, as the
            // re-sort rule's measure of the order's decay ([`Resort`]).
            let inert = skips.still[a].is_some() && skips.still[a] == skips.still[jb as usize];
            if jb_active && !inert {
                jbuf.iter_mut().for_each(|row| row[..jr.len()].fill(0.0));
            }
            for (js, jbox) in jr.clone().step_by(LANES).zip(blocks.vector_boxes(jb as usize)) {
                // The vectors whose boxes come within reach of the partners' box: only
                // they can pass the partners' own test below.
                let near = lanes.reaching(jbox);
                if near == 0 {
                    continue;
                }
                let jmask = tail_mask(jr.end - js);
                let (jx, jy, jz) = (load(pos.x, js, 0.0), load(pos.y, js, 0.0), load(pos.z, js, 0.0));
                let jh = load(pos.h, js, 0.0);
                let mut bits = ReachBits::default();
                let mut any = 0u32;
                for v in ones(near) {
                    let m = (boxes[v].reaches(jx, jy, jz, jh) & jmask).to_bitmask();
                    bits.set(v, m);
                    any |= m;
                }
                if inert {
                    // The calls the loop below would make: in `A` itself, only the
                    // partners `j > s` of the vector starting at `s`.
                    let calls: u32 = ones(near)
                        .map(|v| {
                            let s = range.start + v * LANES;
                            (bits.of(v) & if same { lanes_after(s, js) } else { u32::MAX }).count_ones()
                        })
                        .sum();
                    exports.calls += calls as u64;
                    exports.still_calls += calls as u64;
                    continue;
                }
                let reached = bits.transposed(any);
                let partners = pass.lanes(js);
                while any != 0 {
                    let k = any.trailing_zeros() as usize;
                    any &= any - 1;
                    let j = js + k;
                    let jl = partners.lane(k);
                    let mut sj = P::Sums::default();
                    // In `A` itself, only the vectors that start before `j`, and in them
                    // the lanes before `j`.
                    let vs = if same { reached[k] & vectors_before(j - range.start) } else { reached[k] };
                    let mask_of = |v: usize| {
                        let s = range.start + v * LANES;
                        if same { masks[v] & tail_mask(j - s) } else { masks[v] }
                    };
                    // GROUP vectors a time, in order: the same sums in the same order.
                    let mut left = vs;
                    while left.count_ones() as usize >= GROUP {
                        let vg: [usize; GROUP] = std::array::from_fn(|_| {
                            let v = left.trailing_zeros() as usize;
                            left &= left - 1;
                            v
                        });
                        let sums = acc.get_disjoint_mut(vg).expect("distinct vectors");
                        pass.pairs(vg.map(|v| &iv[v]), &jl, vg.map(mask_of), sums, &mut sj);
                    }
                    for v in ones(left) {
                        pass.pair(&iv[v], &jl, mask_of(v), &mut acc[v], &mut sj);
                    }
                    exports.calls += vs.count_ones() as u64;
                    // A partner block that takes no outputs (a partial pass) drops them.
                    if jb_active {
                        for (row, x) in jbuf.iter_mut().zip(pass.finish_one(&partners, k, &sj)) {
                            row[j - jr.start] = x;
                        }
                    }
                }
            }
            if !jb_active || inert {
                continue;
            }
            let vals = jbuf.each_ref().map(|row| &row[..jr.len()]);
            if (b0..b1).contains(&(jb as usize)) {
                combine(out, jr.start - base, vals, P::MAX);
            } else {
                let mut rows = exports.rows(jb).chunks_mut(jr.len());
                let mut rows: [&mut [f32]; N] = std::array::from_fn(|_| rows.next().expect("N rows"));
                combine(&mut rows, 0, vals, P::MAX);
            }
        }
        if a_active {
            for (v, sums) in acc.iter().take(nv).enumerate() {
                let s = range.start + v * LANES;
                let lanes = pass.finish_lanes(&iv[v], sums).map(|x| x.to_array());
                let n = (range.end - s).min(LANES);
                combine(out, s - base, lanes.each_ref().map(|l| &l[..n]), P::MAX);
            }
        }
    }
    exports
}

/// The partner sums a tile owes to the blocks of later tiles: one dense run of `N`
/// rows per block, found by binary search.
struct Exports {
    /// The (active) later-tile blocks that neighbour a block of the tile, sorted.
    blocks: Vec<u32>,
    /// Offsets of their runs in `sums`, plus the end.
    offsets: Vec<u32>,
    sums: Vec<f32>,
    /// Kernel calls made by the tile, those skipped as still included.
    calls: u64,
    /// Kernel calls skipped as still.
    still_calls: u64,
}

impl Exports {
    /// The rows for the `active` blocks (all without) of later tiles, zeroed, in the
    /// memory of `sums`: a buffer kept from pass to pass, since fresh rows (5 MB a pass
    /// at n_imp = 1e4) came from the system each time, zeroed by page faults (64% of
    /// the faults of a run, about 5,000 a step).
    fn of_tile(
        bp: &BlockPairs,
        tile: std::ops::Range<usize>,
        n: usize,
        active: Option<&[bool]>,
        mut sums: Vec<f32>,
    ) -> Self {
        let end = tile.end;
        let mut blocks: Vec<u32> = tile
            .flat_map(|a| bp.neighbours(a).iter().copied())
            .filter(|&b| b as usize >= end && is_active(active, b as usize))
            .collect();
        blocks.sort_unstable();
        blocks.dedup();
        let mut offsets = Vec::with_capacity(blocks.len() + 1);
        let mut total = 0u32;
        offsets.push(0);
        for &b in &blocks {
            total += (n * bp.range(b as usize).len()) as u32;
            offsets.push(total);
        }
        sums.clear();
        sums.resize(total as usize, 0.0);
        Exports { blocks, offsets, sums, calls: 0, still_calls: 0 }
    }

    /// The rows of block `b`.
    fn rows(&mut self, b: u32) -> &mut [f32] {
        let k = self.blocks.binary_search(&b).expect("a later-tile neighbour");
        &mut self.sums[self.offsets[k] as usize..self.offsets[k + 1] as usize]
    }
}

/// [`for_each_pair`] of the [`RatesPass`] for the energy form and options of `pp`,
/// each with its own compiled pair loop.
fn rates_pass(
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
struct RatesPass<'a, const SYMMETRIC_U: bool, const EXTRAS: bool> {
    src: PairSource<'a>,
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
        let v = [s.vx[r.start], s.vy[r.start], s.vz[r.start]];
        r.into_iter().all(|k| s.p_rho2[k] == 0.0 && [s.vx[k], s.vy[k], s.vz[k]] == v).then_some(v)
    }
}

/// The velocity divergence and curl pass ([`accumulate_div_curl_simd`]), for the
/// Balsara switch.
struct DivCurlPass<'a> {
    src: PairSource<'a>,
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
struct DensityPass<'a> {
    src: PairSource<'a>,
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

/// The boxes of up to [`LANES`] vectors (one block's), one per lane, to test a box
/// against all of them at once.
struct BoxLanes {
    lo: [[Vf; 3]; BOX_SETS],
    hi: [[Vf; 3]; BOX_SETS],
    hmax: [Vf; BOX_SETS],
    /// Lane sets in use.
    sets: usize,
    /// The union of the boxes, with their largest `hmax`.
    union: VectorBox,
}

impl BoxLanes {
    /// The boxes of one block (at least one). Lanes past `boxes.len()` hold empty boxes
    /// (`lo > hi` at `f32::MAX`), which reach nothing.
    fn of(boxes: &[VectorBox]) -> Self {
        let mut lanes = BoxLanes {
            lo: [[Vf::ZERO; 3]; BOX_SETS],
            hi: [[Vf::ZERO; 3]; BOX_SETS],
            hmax: [Vf::ZERO; BOX_SETS],
            sets: boxes.len().div_ceil(LANES),
            union: VectorBox::union(boxes),
        };
        for (set, boxes) in boxes.chunks(LANES).enumerate() {
            let (mut lo, mut hi, mut hmax) = ([[f32::MAX; LANES]; 3], [[f32::MIN; LANES]; 3], [0.0; LANES]);
            for (v, b) in boxes.iter().enumerate() {
                for a in 0..3 {
                    (lo[a][v], hi[a][v]) = (b.lo[a], b.hi[a]);
                }
                hmax[v] = b.hmax;
            }
            (lanes.lo[set], lanes.hi[set], lanes.hmax[set]) = (lo.map(Vf::new), hi.map(Vf::new), Vf::new(hmax));
        }
        lanes
    }

    /// The vectors (bits) whose box comes within `hmax + w.hmax` of `w`. A particle in
    /// `w` that passes [`VectorBox::reaches`] of a vector's box passes this too: each
    /// gap here is at most that particle's, by the same operations, and rounding is
    /// monotonic.
    #[inline]
    fn reaching(&self, w: &VectorBox) -> u32 {
        // First the union of the boxes, by the same operations: where it is out of
        // reach, so is every box in it (each gap there is at most that box's, and the
        // reach at least its), and the lane sets' tests are skipped.
        if !self.union.reaches_box(w) {
            return 0;
        }
        let mut bits = 0;
        for set in 0..self.sets {
            let (lo, hi) = (&self.lo[set], &self.hi[set]);
            let gap = |a: usize| (lo[a] - Vf::splat(w.hi[a])).fast_max(Vf::splat(w.lo[a]) - hi[a]).fast_max(Vf::ZERO);
            let (gx, gy, gz) = (gap(0), gap(1), gap(2));
            let reach = self.hmax[set] + Vf::splat(w.hmax);
            bits |= (gx * gx + gy * gy + gz * gz).simd_lt(reach * reach).to_bitmask() << (set * LANES);
        }
        bits
    }
}

/// The partner lanes (bits) that reach each vector of a block, for one vector of
/// partners, as a bit matrix in bytes that transposes by vector shifts and sign masks:
/// byte `g * MAX_BLOCK_VECTORS + v` holds bits `8 g .. 8 g + 8` of vector `v`'s lanes.
/// The transpose replaced a loop over the set bits, which took 7.5% of the pair pass
/// on the AVX2 machine.
#[derive(Default)]
struct ReachBits([u8; 32]);

const _: () = assert!(MAX_BLOCK_VECTORS * LANES == 8 * 32, "one byte per vector and 8 lanes");

impl ReachBits {
    /// Vector `v` is reached by the partner lanes `m`.
    #[inline]
    fn set(&mut self, v: usize, m: u32) {
        for g in 0..LANES / 8 {
            self.0[g * MAX_BLOCK_VECTORS + v] = (m >> (8 * g)) as u8;
        }
    }

    /// The partner lanes that reach vector `v`.
    #[inline]
    fn of(&self, v: usize) -> u32 {
        (0..LANES / 8).fold(0, |m, g| m | (self.0[g * MAX_BLOCK_VECTORS + v] as u32) << (8 * g))
    }

    /// For each partner lane `k`, the vectors (bits) it reaches; `lanes` holds every
    /// lane that reaches one, and the others are left empty.
    #[inline]
    fn transposed(&self, lanes: u32) -> [u32; LANES] {
        let b: wide::u16x16 = bytemuck::cast(self.0);
        let mut t = [0u32; LANES];
        for s in 0..8 {
            if lanes & (0x0101_0101 << s) == 0 {
                continue;
            }
            // Bit `s` of every byte to its top bit (16-bit shifts carry nothing into it).
            let top = bytemuck::cast::<wide::u16x16, wide::u8x32>(b << (7 - s) as u32).to_bitmask() as u64;
            for g in 0..LANES / 8 {
                t[8 * g + s] = (top >> (g * MAX_BLOCK_VECTORS) & ((1 << MAX_BLOCK_VECTORS) - 1)) as u32;
            }
        }
        t
    }
}

/// The lanes (bits) of the vector of partners starting at `js` that come after
/// particle `i`: all if `js > i`, none if `i` is at or past its last lane.
fn lanes_after(i: usize, js: usize) -> u32 {
    !((1u64 << (i + 1).saturating_sub(js).min(LANES)) - 1) as u32
}

/// The vectors (bits) of a block that start before its particle at offset `at`: the
/// twin of [`lanes_after`] seen from the partner.
fn vectors_before(at: usize) -> u32 {
    ((1u64 << at.div_ceil(LANES)) - 1) as u32
}

/// The indices of the set bits of `m`, lowest first.
fn ones(mut m: u32) -> impl Iterator<Item = usize> {
    std::iter::from_fn(move || {
        (m != 0).then(|| {
            let k = m.trailing_zeros() as usize;
            m &= m - 1;
            k
        })
    })
}

/// A [`PairSource`] over the particles `$p` with density slice `$rho`, borrowing field by
/// field so that the passes can write other fields of `$p` meanwhile.
macro_rules! pair_source {
    ($p:ident, $rho:expr) => {
        PairSource {
            x: &$p.x,
            y: &$p.y,
            z: &$p.z,
            vx: &$p.vx,
            vy: &$p.vy,
            vz: &$p.vz,
            h: &$p.h,
            m: &$p.m,
            rho: $rho,
            p_rho2: &$p.p_rho2,
            c: &$p.c,
            u: &[],
            balsara: &[],
        }
    };
}
use pair_source;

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
    /// Energies, read by the rates pass with its options only (else empty).
    u: &'a [f32],
    /// Balsara factors, read with the switch only (else empty).
    balsara: &'a [f32],
}

impl<'a> PairSource<'a> {
    #[cfg(test)]
    fn of(p: &'a Particles) -> Self {
        pair_source!(p, &p.rho)
    }

    #[cfg(test)]
    fn particle(&self, j: usize) -> ejecta_kernels::pair::PairParticle {
        ejecta_kernels::pair::PairParticle {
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
            u: self.u.get(j).copied().unwrap_or(0.0),
            balsara: self.balsara.get(j).copied().unwrap_or(1.0),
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
            ..Default::default()
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::Config;
    use crate::materials::MaterialLibrary;
    use std::path::Path;

    /// The byte-matrix transpose against setting bits one by one, for masks of every
    /// lane pattern over random sets of vectors (a pseudo-random sequence, fixed seed).
    #[test]
    fn reach_bits_transpose_matches_bit_by_bit() {
        let mut seed = 0x9e37_79b9_7f4a_7c15u64;
        let mut next = move || {
            seed ^= seed << 13;
            seed ^= seed >> 7;
            seed ^= seed << 17;
            seed
        };
        for _ in 0..2000 {
            let mut bits = ReachBits::default();
            let (mut want, mut any) = ([0u32; LANES], 0u32);
            for v in 0..MAX_BLOCK_VECTORS {
                if next() % 3 == 0 {
                    continue;
                }
                let m = (next() & ((1 << LANES) - 1)) as u32;
                bits.set(v, m);
                assert_eq!(bits.of(v), m, "vector {v}");
                any |= m;
                for k in ones(m) {
                    want[k] |= 1 << v;
                }
            }
            assert_eq!(bits.transposed(any), want);
        }
    }

    /// The smoke impact after `steps` steps.
    fn smoke_after(steps: usize) -> Solver {
        let text = std::fs::read_to_string("configs/smoke.toml").unwrap();
        let (cfg, lib) = Config::parse(&text, Path::new("smoke.toml"), &MaterialLibrary::builtin()).unwrap();
        let mut s = Solver::new(&Setup::from_config(&cfg, &lib), &cfg.sph);
        for _ in 0..steps {
            s.advance(1.0).unwrap();
        }
        s
    }

    /// The kernel-sum start on the planar case (a flyer slab touching a target slab,
    /// a = 0.1 mm): particles farther than 2h from every free face keep their density
    /// and `h` to the bit, with kernel sums within 2e-6 of the f64 lattice sum; the
    /// flyer's top plane, away from the sides, takes the half-lattice share of the sum
    /// (the sites at or below its plane over all sites, f64 on the lattice) to f32
    /// round-off, with `h` scaled by the share's cube root.
    #[test]
    fn the_kernel_sum_start_keeps_the_interior_and_gives_a_free_face_its_share() {
        let text = std::fs::read_to_string("configs/planar-pc-v2.toml").unwrap();
        let (cfg, lib) = Config::parse(&text, Path::new("planar.toml"), &MaterialLibrary::builtin()).unwrap();
        let setup = Setup::from_config(&cfg, &lib);
        let s = Solver::new(&setup, &cfg.sph);
        let (a, p) = (setup.spacing, &s.p);
        let (rho0, h0) = (p.rho.iter().copied().fold(0.0, f32::max), p.h0[0]);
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

    /// `skip_still = false` evaluates the still pairs too, with the same results.
    #[test]
    fn steps_with_and_without_the_still_skip_are_the_same_bits() {
        let run = |skip: bool| {
            let mut s = smoke_after(0);
            s.skip_still = skip;
            let (still0, calls0) = (s.still_calls, s.kernel_calls);
            for _ in 0..5 {
                s.advance(1.0).unwrap();
            }
            let bits = [&s.p.x, &s.p.vz, &s.p.u, &s.p.rho].map(|f| f.iter().map(|v| v.to_bits()).collect::<Vec<_>>());
            (bits, s.still_calls - still0, s.kernel_calls - calls0)
        };
        let (skipped, all) = (run(true), run(false));
        assert!(skipped.1 > 0 && all.1 == 0, "still calls {} and {}", skipped.1, all.1);
        assert_eq!(skipped.2, all.2, "the same calls counted");
        assert!(skipped.0 == all.0, "the states differ");
    }

    /// The test of whole vector boxes ([`BoxLanes::reaching`]) may only drop vectors
    /// that no partner of the group reaches by [`VectorBox::reaches`], the pair loop's
    /// own test; and it must drop some, or it would be no filter.
    #[test]
    fn the_box_test_of_vectors_keeps_every_partner_in_reach() {
        let mut seed = 7u64;
        let mut uniform = move || {
            seed = seed.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            (seed >> 40) as f32 / (1u64 << 24) as f32
        };
        let (mut kept, mut dropped, mut reached) = (0, 0, 0);
        for _ in 0..400 {
            // The vectors of one block in a unit cube (eight corners, twice or four
            // times), then one partner group: a small cluster somewhere near it.
            let n = (MAX_BLOCK_VECTORS + 1) * LANES;
            let centre = [0, 1, 2].map(|_| 1.4 * uniform() - 0.2);
            let particle = |k: usize, uniform: &mut dyn FnMut() -> f32| {
                let (base, spread) = match k < n - LANES {
                    true => ([0, 1, 2].map(|a| ((k / LANES) >> a & 1) as f32 * 0.5), 0.25),
                    false => (centre, 0.1),
                };
                [
                    base[0] + spread * uniform(),
                    base[1] + spread * uniform(),
                    base[2] + spread * uniform(),
                    0.02 + 0.1 * uniform(),
                ]
            };
            let rows: Vec<[f32; 4]> = (0..n).map(|k| particle(k, &mut uniform)).collect();
            let f: Vec<Vec<f32>> = (0..4).map(|a| rows.iter().map(|r| r[a]).collect()).collect();
            let fields = [&f[0][..], &f[1], &f[2], &f[3]];
            let boxes: Vec<VectorBox> =
                (0..MAX_BLOCK_VECTORS).map(|v| VectorBox::of(fields, v * LANES, (v + 1) * LANES)).collect();
            let js = n - LANES;
            let jbox = VectorBox::of(fields, js, n);
            let near = BoxLanes::of(&boxes).reaching(&jbox);
            assert_eq!(BoxLanes::of(&boxes[..5]).reaching(&jbox), near & 0b11111, "lanes past the boxes reach nothing");
            for (v, b) in boxes.iter().enumerate() {
                let [x, y, z, h] = fields.map(|f| load(f, js, 0.0));
                let bits = b.reaches(x, y, z, h);
                let within = near >> v & 1 == 1;
                assert!(within || bits.to_bitmask() == 0, "vector {v} dropped, but a partner reaches it");
                reached += (bits.to_bitmask() != 0) as u32;
                kept += within as u32;
                dropped += !within as u32;
            }
        }
        assert!(dropped > 500 && reached > 500, "{dropped} dropped, {reached} reached: the case tests little");
        assert!(kept >= reached);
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

    /// The symmetric loop's sums are made in a fixed order (tiles, then exports in tile
    /// order): one thread and three give the same bits.
    #[test]
    fn rates_do_not_depend_on_the_thread_count() {
        let mut s = smoke_after(5);
        // Blocks small enough for the smoke case to span every tile.
        s.params.block_size = 64;
        s.sort();
        assert!(s.blocks.n_blocks() > TILES, "the case must span every tile");
        let rates = |threads: usize, s: &mut Solver| {
            let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap();
            pool.install(|| s.compute_rates());
            [&s.p.drho, &s.p.ax, &s.p.ay, &s.p.az, &s.p.du, &s.p.mu_max]
                .map(|f| f.iter().map(|v| v.to_bits()).collect::<Vec<_>>())
        };
        let one = rates(1, &mut s);
        assert_eq!(rates(3, &mut s), one);
    }

    /// A pass over some blocks only (a cycle's partial pass) gives those blocks the rates of
    /// the full pass, bit for bit: their pairs are the same and are summed in the same
    /// order; the other blocks keep what they had.
    #[test]
    fn a_pass_over_some_blocks_gives_them_the_full_pass_rates() {
        let mut s = smoke_after(5);
        s.params.block_size = 64;
        s.sort();
        s.compute_rates();
        let bits = |s: &Solver| {
            [&s.p.drho, &s.p.ax, &s.p.ay, &s.p.az, &s.p.du, &s.p.mu_max]
                .map(|f| f.iter().map(|v| v.to_bits()).collect::<Vec<_>>())
        };
        let full = bits(&s);
        let active: Vec<bool> = (0..s.blocks.n_blocks()).map(|b| b % 3 == 1).collect();
        for f in [&mut s.p.drho, &mut s.p.ax, &mut s.p.ay, &mut s.p.az, &mut s.p.du, &mut s.p.mu_max] {
            f.fill(7.0);
        }
        let updates = s.particle_updates;
        s.compute_rates_of(Some(&active));
        let part = bits(&s);
        let mut in_active = 0;
        for (b, &on) in active.iter().enumerate() {
            for i in s.blocks.range(b) {
                for (f, (got, want)) in part.iter().zip(&full).enumerate() {
                    let want = if on { want[i] } else { 7.0f32.to_bits() };
                    assert_eq!(got[i], want, "field {f} of particle {i} in block {b} (active {on})");
                }
                in_active += on as u64;
            }
        }
        assert_eq!(s.particle_updates - updates, in_active);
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
