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
//! the run's `h0`. Where blocks of particles allow two or three times the smallest
//! step, a two-level cycle replaces two or three such steps: those blocks take one
//! step, the others two or three ([`Solver::advance`]). The pressure entering the forces is floored at `pressure_floor`
//! (no tension); the stored `p` is the EOS value, and `p_peak` its running maximum.

mod density;
mod diagnostics;
mod ghost_band;
mod mirror;
mod pairs;
mod passes;
mod reach;
mod schedule;

use crate::config::{ContinuityForm, DensityMethod, EnergyEquation, InitialDensity, SphSection};
use crate::integrate::{self, CH};
use crate::neighbours::{BlockPairs, Motion};
use crate::order::Orderer;
use crate::particles::Particles;
use crate::setup::Setup;
pub use diagnostics::Diagnostics;
use ejecta_kernels::eos::Eos;
use ejecta_kernels::pair::{Continuity, PairParams, Viscosity, balsara_factor};
use ejecta_kernels::simd::{LANES, Vf, load, tail_mask};
use ejecta_kernels::timestep::Timestep;
use mirror::Mirror;
pub use mirror::Planes;
use pairs::{PairScratch, PairSource, for_each_pair, pair_source};
use passes::{DivCurlPass, rates_pass};
use rayon::prelude::*;
use schedule::{Resort, smallest};
use std::time::Instant;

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
    /// Initial smoothing length of every particle (m): `eta (m/rho)^(1/3)` of the
    /// lattice, the same in every body ([`Setup::h0`]).
    pub h0: f32,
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
    /// Steps between kernel-sum re-initialisations of a continuity density
    /// ([`Solver::reinit_density`]); 0 is never.
    pub reinit_steps: u64,
}

impl Params {
    /// The clamp of `h` (m): `[h_min_factor, h_max_factor] h0`.
    pub fn h_clamp(&self) -> (f32, f32) {
        (self.h_min_factor * self.h0, self.h_max_factor * self.h0)
    }

    /// From the `[sph]` section, for particles of initial smoothing length `h0` (m).
    pub fn from_config(s: &SphSection, h0: f32) -> Self {
        // `eps` keeps `mu` finite for particles at one place (Monaghan 1992).
        let visc = Viscosity { alpha: s.alpha as f32, beta: s.beta as f32, eps: 0.01 };
        Params {
            pair: PairParams {
                visc,
                u_self_weight: match s.energy_equation {
                    EnergyEquation::Symmetric => 0.5,
                    EnergyEquation::Asymmetric => 1.0,
                },
                continuity: match s.continuity {
                    ContinuityForm::Hybrid => Continuity::Hybrid,
                    ContinuityForm::Volume => Continuity::Volume,
                    ContinuityForm::Standard => Continuity::Standard,
                },
                conductivity: s.conductivity as f32,
                balsara: s.balsara,
            },
            density: s.density,
            initial_density: s.initial_density,
            eta: s.eta as f32,
            h0,
            timestep: Timestep { c_cfl: s.c_cfl as f32, c_acc: s.c_acc as f32, visc },
            h_min_factor: s.h_min_factor as f32,
            h_max_factor: s.h_max_factor as f32,
            pressure_floor: (s.pressure_floor_gpa * 1e9) as f32,
            ejecta_speed: s.ejecta_speed_km_s * 1e3,
            block_size: s.block_size,
            sort_interval: s.sort_interval as u64,
            two_level: s.two_level_steps,
            reinit_steps: s.density_reinit_steps,
        }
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
    /// With mirror planes, the check of the ghosts before each step (their refresh is
    /// counted in the pass it follows, their remaking in the sort).
    pub mirror: f64,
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
    /// With mirror planes, the ghosts of the particles near them.
    mirror: Option<Mirror>,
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

/// Where a solver starts ([`Solver::from_setup`]).
pub enum Start {
    /// The set-up's particles (from [`Setup::build`], possibly edited: an energy
    /// deposit, velocities) at the set-up's start time and step 0.
    Initial(Particles),
    /// A state read back from a snapshot of a run of the same set-up, at time `t` (s)
    /// and step `step`.
    Resume {
        /// The particles, with their stored rates.
        p: Particles,
        /// Simulated time (s).
        t: f64,
        /// Steps taken.
        step: u64,
    },
}

/// A state that is not one of the set-up's.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum StartError {
    /// Another particle count.
    #[error("{got} particles, and the config's set-up has {want}: not a state of this config")]
    Count {
        /// In the state.
        got: usize,
        /// In the set-up.
        want: usize,
    },
    /// A material index the set-up does not have.
    #[error("particle at index {at} has material index {index}: the config's material indices are 0..{materials}")]
    Material {
        /// Storage index.
        at: usize,
        /// Its material index.
        index: u8,
        /// Materials of the set-up.
        materials: usize,
    },
    /// A value no state of a run holds: the columns of a snapshot carry no checksum.
    #[error("particle id {id} has {field} = {value}, which no run reaches: the snapshot is damaged")]
    Value {
        /// Its id.
        id: u32,
        /// The field.
        field: &'static str,
        /// The value.
        value: f32,
    },
    /// An id out of range or repeated.
    #[error("particle at index {at} has id {id}: ids must be 0..{n}, each once")]
    Id {
        /// Storage index.
        at: usize,
        /// Its id.
        id: u32,
        /// Particles.
        n: usize,
    },
}

impl Solver {
    /// Builds the particles of `setup` and starts from them ([`Solver::from_setup`]).
    pub fn new(setup: &Setup, sph: &SphSection) -> Self {
        Self::from_setup(setup, sph, Start::Initial(setup.build(sph.eta))).expect("the set-up's own particles")
    }

    /// The one way a solver is assembled: the EOS of `setup`'s materials, the
    /// parameters of `sph`, and the particles of `start`, sorted.
    ///
    /// An initial state gets its starting density ([`InitialDensity`], or the kernel
    /// sum with that method), its EOS with the peak pressure, and its rates. A resumed
    /// state keeps its stored rates (they are the ones the uninterrupted run would use
    /// for its next kick), so that it continues the same trajectory; it comes from a
    /// file, so it is checked against the set-up first (count, materials, ids).
    pub fn from_setup(setup: &Setup, sph: &SphSection, start: Start) -> Result<Self, StartError> {
        let eos = setup.materials.iter().map(|m| m.eos).collect();
        let params = Params::from_config(sph, setup.h0(sph.eta));
        let mirror = (!setup.planes.is_empty()).then(|| Mirror::new(setup.planes, setup.count().iter().sum()));
        match start {
            Start::Initial(p) => Ok(Self::start(p, eos, params, setup.t_start, mirror)),
            Start::Resume { p, t, step } => {
                check_state(&p, setup)?;
                let mut s = Self::wrap(p, eos, params, t, step, mirror);
                s.sort();
                // The pair list weighs a first two-level cycle, as in the uninterrupted run.
                s.build_blocks();
                s.update_eos(false);
                Ok(s)
            }
        }
    }

    fn wrap(p: Particles, eos: Vec<Eos>, params: Params, t: f64, step: u64, mirror: Option<Mirror>) -> Self {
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
            mirror,
        }
    }

    /// An initial state at time `t`, step 0: its starting density, EOS and rates.
    fn start(p: Particles, eos: Vec<Eos>, params: Params, t: f64, mirror: Option<Mirror>) -> Self {
        let mut s = Self::wrap(p, eos, params, t, 0, mirror);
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
        self.refresh_ghosts();
        self.timings.eos += clock.elapsed().as_secs_f64();
    }

    /// The blocks that take a pair pass's outputs: those of `active` (all without),
    /// less, with mirror planes, the blocks that hold ghosts only. A ghost's outputs
    /// are replaced by its source's in the refresh after the pass, so the pairs of two
    /// such blocks are not evaluated at all (at n_imp = 1e4 the ghosts are 16% of the
    /// half domain at 2 us, most of them beyond the reach of every simulated particle).
    fn output_blocks<'a>(&self, active: Option<&'a [bool]>) -> Option<std::borrow::Cow<'a, [bool]>> {
        let Some(m) = &self.mirror else { return active.map(std::borrow::Cow::Borrowed) };
        let (n_real, ids) = (m.n_real() as u32, &self.p.id);
        let blocks = &self.blocks;
        let mask = (0..blocks.n_blocks())
            .into_par_iter()
            .map(|b| active.is_none_or(|a| a[b]) && blocks.range(b).any(|k| ids[k] < n_real))
            .collect();
        Some(std::borrow::Cow::Owned(mask))
    }

    /// With mirror planes, makes every ghost's state its source's image again
    /// ([`Mirror::refresh`]): after a pass that changes particles and that a ghost does
    /// not follow alike, before anything reads them.
    fn refresh_ghosts(&mut self) {
        if let Some(m) = &self.mirror {
            m.refresh(&mut self.p);
        }
    }

    /// [`Solver::refresh_ghosts`] with the integrator's own fields
    /// ([`Mirror::refresh_integrated`]): after a two-level cycle's last integration pass.
    fn refresh_integrated(&mut self) {
        if let Some(m) = &self.mirror {
            m.refresh_integrated(&mut self.p);
        }
    }

    /// Whether a particle has come near a plane without a ghost ([`Mirror::stale`]).
    fn ghosts_stale(&mut self) -> bool {
        let clock = Instant::now();
        let stale = self.mirror.as_ref().is_some_and(|m| m.stale(&self.p, &self.blocks));
        self.timings.mirror += clock.elapsed().as_secs_f64();
        stale
    }

    /// Particles of the simulated domain (ids `0..n`), ghosts left out.
    pub fn real_count(&self) -> usize {
        self.mirror.as_ref().map_or(self.p.len(), Mirror::n_real)
    }

    /// Mirror ghosts held now.
    pub fn ghost_count(&self) -> usize {
        self.mirror.as_ref().map_or(0, Mirror::n_ghosts)
    }

    /// The mirror planes.
    pub fn planes(&self) -> Planes {
        self.mirror.as_ref().map_or(Planes::NONE, Mirror::planes)
    }

    /// Re-sorts the store in Morton order and re-partitions the neighbour blocks.
    fn sort(&mut self) {
        let clock = Instant::now();
        self.resort = Resort::default();
        // Between steps the step scratch is dead: the sort's buffers take its place.
        self.p.release_step_scratch();
        if let Some(m) = &mut self.mirror {
            m.remake(&mut self.p);
        }
        self.orderer.sort_in_blocks(&mut self.p, &mut self.blocks, self.params.block_size);
        self.orderer.release();
        self.p.restore_step_scratch();
        if let Some(m) = &mut self.mirror {
            m.index(&self.p);
        }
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
        let active = self.output_blocks(active);
        let active = active.as_deref();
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
        if let Some(m) = &self.mirror {
            m.refresh_rates(&mut self.p);
        }
        self.timings.rates += clock.elapsed().as_secs_f64();
        calls
    }

    /// The Balsara factor of every particle from the divergence and curl of the current
    /// state ([`balsara_factor`]): over all blocks, also for a pass over some, since the
    /// factors of the others would be those of an earlier order of the store.
    fn update_balsara(&mut self) {
        let clock = Instant::now();
        let active = self.output_blocks(None);
        let (p, b) = (&self.p, &mut self.balsara);
        let n = p.len();
        b.div_curl.iter_mut().for_each(|f| f.resize(n, 0.0));
        let pass = DivCurlPass { src: pair_source!(p, &p.rho) };
        let [d, cx, cy, cz] = &mut b.div_curl;
        for_each_pair(&self.blocks, &pass, [&mut d[..], cx, cy, cz], active.as_deref(), &mut self.pair_scratch);
        b.factor.resize(n, 1.0);
        let dc = &b.div_curl;
        b.factor.par_iter_mut().enumerate().with_min_len(CH).for_each(|(k, f)| {
            *f = balsara_factor([dc[0][k], dc[1][k], dc[2][k], dc[3][k]], p.c[k], p.h[k]);
        });
        if let Some(m) = &self.mirror {
            m.refresh_values(&mut b.factor);
        }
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

    /// Bytes held between passes by the pair loop: its rows of partner sums and the
    /// blocks' stillness.
    pub fn pair_loop_bytes(&self) -> usize {
        self.pair_scratch.bytes()
    }

    /// Bytes held by the mirror planes' index of ghosts and their sources (0 without
    /// planes).
    pub fn mirror_bytes(&self) -> usize {
        self.mirror.as_ref().map_or(0, Mirror::bytes)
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
}

/// `p` holds the set-up's particles: its count, material indices within the set-up's,
/// and ids `0..n` each once.
fn check_state(p: &Particles, setup: &Setup) -> Result<(), StartError> {
    let want: usize = setup.count().iter().sum();
    if p.len() != want {
        return Err(StartError::Count { got: p.len(), want });
    }
    let materials = setup.materials.len();
    if let Some(at) = p.mat.iter().position(|&m| m as usize >= materials) {
        return Err(StartError::Material { at, index: p.mat[at], materials });
    }
    let mut seen = vec![false; p.len()];
    for (at, &id) in p.id.iter().enumerate() {
        match seen.get_mut(id as usize) {
            Some(s) if !*s => *s = true,
            _ => return Err(StartError::Id { at, id, n: p.len() }),
        }
    }
    // The evolved fields and the stored rates the next kick uses must be finite, and
    // mass, density and smoothing lengths positive (p and c are recomputed).
    let fields: [(&'static str, &[f32], bool); 15] = [
        ("x", &p.x, false),
        ("y", &p.y, false),
        ("z", &p.z, false),
        ("vx", &p.vx, false),
        ("vy", &p.vy, false),
        ("vz", &p.vz, false),
        ("ax", &p.ax, false),
        ("ay", &p.ay, false),
        ("az", &p.az, false),
        ("drho", &p.drho, false),
        ("u", &p.u, false),
        ("du", &p.du, false),
        ("rho", &p.rho, true),
        ("h", &p.h, true),
        ("m", &p.m, true),
    ];
    for (field, values, positive) in fields {
        if let Some(k) = values.iter().position(|&v| !v.is_finite() || (positive && v <= 0.0)) {
            return Err(StartError::Value { id: p.id[k], field, value: values[k] });
        }
    }
    Ok(())
}

/// The smoke impact after `steps` steps.
#[cfg(test)]
fn smoke_after(steps: usize) -> Solver {
    use crate::config::Config;
    use crate::physics::materials::MaterialLibrary;
    let text = std::fs::read_to_string("configs/smoke.toml").unwrap();
    let (cfg, lib) = Config::parse(&text, std::path::Path::new("smoke.toml"), &MaterialLibrary::builtin()).unwrap();
    let mut s = Solver::new(&Setup::from_config(&cfg, &lib), &cfg.sph);
    for _ in 0..steps {
        s.advance(1.0).unwrap();
    }
    s
}

#[cfg(test)]
mod tests {
    use super::pairs::tile_count;
    use super::*;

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

    /// The symmetric loop's sums are made in a fixed order (tiles, then exports in tile
    /// order): one thread and three give the same bits.
    #[test]
    fn rates_do_not_depend_on_the_thread_count() {
        let mut s = smoke_after(5);
        // Blocks small enough for the smoke case to span several tiles.
        s.params.block_size = 64;
        s.sort();
        let nb = s.blocks.n_blocks();
        assert!(tile_count(nb) > 1 && nb >= 2 * tile_count(nb), "the case must span several tiles of blocks");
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
}
