//! The element-wise passes of a step: the kick, drift and prediction before the rates,
//! and the closing kick after them, each with the EOS of the state it makes.
//!
//! Each pass is one sweep over the particles in chunks (rayon over chunks, SIMD within),
//! so that a field is read from memory once a pass rather than once for every update
//! that uses it: the store at n_imp = 1e4 is 90 MB and does not stay in a 32 MB cache.
//! Separate sweeps per update (kick, drift, predict, EOS, peak pressure, finite check)
//! read or write a whole field about 90 times a step; the two passes about 55 times.

use crate::neighbours::split_at_starts;
use crate::particles::Particles;
use ejecta_kernels::continuity::{log_density_step_simd, self_density_simd};
use ejecta_kernels::eos::Eos;
use ejecta_kernels::simd::{LANES, Vf, load, store};
use rayon::prelude::*;

/// Particles per chunk of the element-wise passes (a multiple of [`LANES`]).
pub const CH: usize = 4096;

/// What a pass needs besides the particles: the coefficients of one particle's step
/// and the physics shared by all.
///
/// A step of length `tau` is `hdt = pred = tau/2`, `dt = tau` ([`Kick::step`]). A slow
/// particle on a cycle of the solver's two-level scheme takes the other forms
/// ([`SlowStep`]).
#[derive(Clone, Copy)]
pub struct Kick<'a> {
    /// First kick (s): from the closed state to the half step, or with `from_half` a
    /// correction of the half-step values already taken.
    pub hdt: f32,
    /// Drift (s) with the half-step velocity.
    pub dt: f32,
    /// Kick (s) from the half-step values to the end of the step: the prediction
    /// (old rates) and the closing kick (new rates).
    pub pred: f32,
    /// Whether the first kick starts from the half-step values instead of the closed state.
    pub from_half: bool,
    /// Extra drift `a x_acc` (s^2): with `from_half`, the part of the drift already taken
    /// with the half-step velocity that the first kick corrects.
    pub x_acc: f32,
    /// Whether the rates are kept for a later kick: `drho` is re-expressed at the
    /// predicted `rho`, so that its log rate `drho/rho` stays the one it was computed with.
    pub keep_rates: bool,
    /// Lower clamp of `h` (m).
    pub hmin: f32,
    /// Upper clamp of `h` (m).
    pub hmax: f32,
    /// Whether `rho` and `h` follow the continuity equation (else the kernel sum sets them).
    pub continuity: bool,
    /// EOS per material index.
    pub eos: &'a [Eos],
    /// Pressure floor (Pa) of the `P/rho^2` that enters the forces (no tension).
    pub floor: f32,
}

impl<'a> Kick<'a> {
    /// The physics of a pass, with no step yet ([`Kick::step`] gives one).
    pub fn new(hmin: f32, hmax: f32, continuity: bool, eos: &'a [Eos], floor: f32) -> Self {
        let (hdt, dt, pred, x_acc) = (0.0, 0.0, 0.0, 0.0);
        Kick { hdt, dt, pred, from_half: false, x_acc, keep_rates: false, hmin, hmax, continuity, eos, floor }
    }

    /// The same physics with an ordinary kick-drift-kick step of `tau` (s).
    pub fn step(self, tau: f64) -> Self {
        let (hdt, dt) = ((0.5 * tau) as f32, tau as f32);
        Kick { hdt, dt, pred: hdt, from_half: false, x_acc: 0.0, keep_rates: false, ..self }
    }
}

/// The passes of a slow particle through a cycle of the two-level scheme: one step of
/// `tau` while the fast blocks take fine steps `d_1, ..., d_k` (`tau` their sum), with
/// the rates of the cycle's start until its end.
///
/// The first kick assumes `tau = assumed` (`k d_1`, every fine step as long as the
/// first). Each fine step drifts the particle with its half-step velocity and predicts
/// its state at the step's end from the kept rates (the partner state of the fast
/// blocks' forces there). The last fine step corrects the first kick to `tau/2` and
/// the drift already taken by the change of velocity, so that the particle ends where
/// one step of `tau` takes it.
#[derive(Clone, Copy)]
pub struct SlowStep<'a> {
    first: Kick<'a>,
    assumed: f64,
}

impl<'a> SlowStep<'a> {
    /// The slow step of a cycle whose first fine step is `first` (its physics and its
    /// step `d_1`) and which assumes `k` fine steps of `d_1`.
    pub fn new(first: Kick<'a>, k: usize, d1: f64) -> Self {
        SlowStep { first, assumed: k as f64 * d1 }
    }

    /// The first fine step's pass (of `d1`): a kick to the middle of a step of
    /// `assumed`, a drift of `d1`, the prediction at `d1`; the rates are kept.
    pub fn start(&self, d1: f64) -> Kick<'a> {
        let half = 0.5 * self.assumed;
        Kick { hdt: half as f32, dt: d1 as f32, pred: (d1 - half) as f32, keep_rates: true, ..self.first }
    }

    /// A later fine step's pass, of `d` and starting `before` (s) after the cycle's
    /// start: with `last`, the step's end, and the first kick and drift corrected.
    pub fn then(&self, before: f64, d: f64, last: bool) -> Kick<'a> {
        let elapsed = before + d;
        // The first kick took assumed/2 of a step that is `elapsed` long.
        let (c, pred) = match last {
            true => (0.5 * (d - (self.assumed - before)), 0.5 * elapsed),
            false => (0.0, elapsed - 0.5 * self.assumed),
        };
        Kick {
            hdt: c as f32,
            dt: d as f32,
            pred: pred as f32,
            from_half: true,
            x_acc: (c * before) as f32,
            keep_rates: !last,
            ..self.first
        }
    }
}

/// What a pass does to the particles before `end` (and after the previous stage's end):
/// first, with `close`, the closing kick of the step they are in (with its EOS, peak
/// pressure and finite check); then, with `predict`, the start of their next step.
#[derive(Clone, Copy)]
pub struct Stage<'a> {
    /// End of the run of particles (exclusive).
    pub end: usize,
    /// The step to close.
    pub close: Option<Kick<'a>>,
    /// The step to start.
    pub predict: Option<Kick<'a>>,
}

/// Pressure and sound speed of lanes of materials `mats` (one per lane, the first
/// `mats.len()` lanes; the rest take the first lane's material).
#[inline]
fn eos_lanes(eos: &[Eos], rho: Vf, u: Vf, mats: &[u8]) -> (Vf, Vf) {
    let first = mats[0] as usize;
    let (mut pv, mut cv) = eos[first].pressure_and_sound_speed_simd(rho, u);
    if mats.iter().any(|&m| m != mats[0]) {
        let mut mf = [f32::NAN; LANES];
        mats.iter().enumerate().for_each(|(k, &m)| mf[k] = m as f32);
        let mf = Vf::new(mf);
        // Every other material, material 0 included when the first lane is not of it.
        for (m, e) in eos.iter().enumerate().filter(|&(m, _)| m != first) {
            let sel = mf.simd_eq(Vf::splat(m as f32));
            if sel.any() {
                let (pm, cm) = e.pressure_and_sound_speed_simd(rho, u);
                pv = sel.select(pm, pv);
                cv = sel.select(cm, cv);
            }
        }
    }
    (pv, cv)
}

/// `P/rho^2` with the pressure floored at `floor`.
#[inline]
fn p_rho2(p: Vf, rho: Vf, floor: f32) -> Vf {
    p.max(Vf::splat(floor)) / (rho * rho)
}

/// `h` within `[hmin, hmax]`.
#[inline]
fn clamp_h(h: Vf, hmin: f32, hmax: f32) -> Vf {
    h.max(Vf::splat(hmin)).min(Vf::splat(hmax))
}

/// One continuity step of `dt` from `(rho, h)` at the rate `drho`
/// ([`log_density_step_simd`]), `h` clamped to `[hmin, hmax]` and, where it sits at
/// `hmax`, `rho` floored at the kernel's self term ([`self_density_simd`]) of the
/// masses `m` (loaded from `m` at `s` only then). Below `hmax`, `h^3 rho` keeps the
/// value `eta^3 m` or more that the start and every step give it, so the density is
/// at least `pi eta^3` times the self term there: the floor cannot bind, and a vector
/// without a particle at `hmax` skips it (at n_imp = 1e4 every one: `h` never reaches
/// the clamp).
#[inline]
fn density_step(rho: Vf, h: Vf, drho: Vf, dt: f32, m: (&[f32], usize), k: &Kick) -> (Vf, Vf) {
    let (r, hk) = log_density_step_simd(rho, h, drho, Vf::splat(dt));
    let hk = clamp_h(hk, k.hmin, k.hmax);
    let at_max = hk.simd_ge(Vf::splat(k.hmax));
    if !at_max.any() {
        return (r, hk);
    }
    let floor = self_density_simd(load(m.0, m.1, 0.0), hk);
    (at_max.select(r.max(floor), r), hk)
}

/// One chunk of every field the element-wise passes touch.
struct Chunk<'a> {
    x: [&'a mut [f32]; 3],
    v: [&'a mut [f32]; 3],
    v_half: [&'a mut [f32]; 3],
    a: [&'a [f32]; 3],
    u: &'a mut [f32],
    u_half: &'a mut [f32],
    du: &'a [f32],
    rho: &'a mut [f32],
    rho_half: &'a mut [f32],
    h: &'a mut [f32],
    h_half: &'a mut [f32],
    drho: &'a mut [f32],
    p: &'a mut [f32],
    c: &'a mut [f32],
    p_rho2: &'a mut [f32],
    p_peak: &'a mut [f32],
    m: &'a [f32],
    mat: &'a [u8],
}

/// The particles cut into chunks starting at `starts` (ending with the particle count).
fn chunks_at<'a>(p: &'a mut Particles, starts: &[u32]) -> Vec<Chunk<'a>> {
    let n_chunks = starts.len() - 1;
    let cut = |f: &'a mut [f32]| split_at_starts(f, starts).into_iter();
    let mut x = [cut(&mut p.x), cut(&mut p.y), cut(&mut p.z)];
    let mut v = [cut(&mut p.vx), cut(&mut p.vy), cut(&mut p.vz)];
    let mut vh = [cut(&mut p.vx_half), cut(&mut p.vy_half), cut(&mut p.vz_half)];
    let mut a = [cut(&mut p.ax), cut(&mut p.ay), cut(&mut p.az)];
    let (mut u, mut uh, mut du) = (cut(&mut p.u), cut(&mut p.u_half), cut(&mut p.du));
    let (mut rho, mut rh) = (cut(&mut p.rho), cut(&mut p.rho_half));
    let (mut h, mut hh) = (cut(&mut p.h), cut(&mut p.h_half));
    let (mut drho, mut m) = (cut(&mut p.drho), cut(&mut p.m));
    let mut mat = split_at_starts(&mut p.mat, starts).into_iter();
    let (mut pp, mut c) = (cut(&mut p.p), cut(&mut p.c));
    let (mut pr, mut pk) = (cut(&mut p.p_rho2), cut(&mut p.p_peak));
    fn next<I: Iterator>(it: &mut I) -> I::Item {
        it.next().expect("every field has the same length")
    }
    (0..n_chunks)
        .map(|_| Chunk {
            x: x.each_mut().map(next),
            v: v.each_mut().map(next),
            v_half: vh.each_mut().map(next),
            a: a.each_mut().map(|f| &*next(f)),
            u: next(&mut u),
            u_half: next(&mut uh),
            du: &*next(&mut du),
            rho: next(&mut rho),
            rho_half: next(&mut rh),
            h: next(&mut h),
            h_half: next(&mut hh),
            drho: next(&mut drho),
            p: next(&mut pp),
            c: next(&mut c),
            p_rho2: next(&mut pr),
            p_peak: next(&mut pk),
            m: &*next(&mut m),
            mat: &*next(&mut mat),
        })
        .collect()
}

/// The particles cut into chunks of [`CH`].
fn chunks(p: &mut Particles) -> Vec<Chunk<'_>> {
    let n = p.len();
    let starts: Vec<u32> = (0..n).step_by(CH).chain([n]).map(|k| k as u32).collect();
    chunks_at(p, &starts)
}

impl Chunk<'_> {
    /// `v, u, rho, h = half-step value + rate pred`, with `dh/dt = -(h/(3 rho)) drho/dt`
    /// at the current `h, rho`: the prediction (old rates) and the closing kick (new
    /// rates). Without continuity `rho` and `h` stay. With `keep_rates`, `drho` is
    /// re-expressed at the new `rho` (same log rate).
    fn kick_from_half(&mut self, k: &Kick) {
        let kdt = k.pred;
        for axis in 0..3 {
            let (v, vh, a) = (&mut *self.v[axis], &*self.v_half[axis], self.a[axis]);
            v.iter_mut().zip(vh).zip(a).for_each(|((v, &vh), &a)| *v = vh + a * kdt);
        }
        let (u, uh, du) = (&mut *self.u, &*self.u_half, self.du);
        u.iter_mut().zip(uh).zip(du).for_each(|((u, &uh), &du)| *u = uh + du * kdt);
        if k.continuity {
            for s in (0..self.rho.len()).step_by(LANES) {
                // The log rate belongs to the state the rates were computed at (rho, h).
                let (r_half, r_now) = (load(self.rho_half, s, 1.0), load(self.rho, s, 1.0));
                let rate = load(self.drho, s, 0.0) * r_half / r_now;
                let (r, hk) = density_step(r_half, load(self.h_half, s, 1.0), rate, kdt, (self.m, s), k);
                if k.keep_rates {
                    store(load(self.drho, s, 0.0) * r / r_now, self.drho, s);
                }
                store(r, self.rho, s);
                store(hk, self.h, s);
            }
        }
    }

    /// Pressure, sound speed and `P/rho^2` floored at `floor` of the chunk, and with
    /// `peak` the peak pressure.
    fn eos(&mut self, eos: &[Eos], floor: f32, peak: bool) {
        for s in (0..self.rho.len()).step_by(LANES) {
            let rho = load(self.rho, s, 1.0);
            let mats = &self.mat[s..(s + LANES).min(self.mat.len())];
            let (pv, cv) = eos_lanes(eos, rho, load(self.u, s, 0.0), mats);
            store(pv, self.p, s);
            store(cv, self.c, s);
            store(p_rho2(pv, rho, floor), self.p_rho2, s);
            if peak {
                store(load(self.p_peak, s, f32::MIN).max(pv), self.p_peak, s);
            }
        }
    }

    /// Kick to the half step, drift, and predict the full step from the old rates;
    /// with continuity density, also the EOS of the prediction. Each update is its own
    /// loop over the chunk (which stays in the cache): one loop over every field at
    /// once measures slower, its ~25 streams sharing the low address bits.
    fn predict(&mut self, k: &Kick) {
        let (hdt, dt, x_acc) = (k.hdt, k.dt, k.x_acc);
        for axis in 0..3 {
            let (x, vh, v, a) = (&mut *self.x[axis], &mut *self.v_half[axis], &*self.v[axis], self.a[axis]);
            if k.from_half {
                for ((x, vh), &a) in x.iter_mut().zip(vh.iter_mut()).zip(a) {
                    *vh += a * hdt;
                    *x += a * x_acc + *vh * dt;
                }
            } else {
                for (((x, vh), &v), &a) in x.iter_mut().zip(vh.iter_mut()).zip(v).zip(a) {
                    *vh = v + a * hdt;
                    *x += *vh * dt;
                }
            }
        }
        let (uh, u, du) = (&mut *self.u_half, &*self.u, self.du);
        match k.from_half {
            true => uh.iter_mut().zip(du).for_each(|(uh, &du)| *uh += du * hdt),
            false => uh.iter_mut().zip(u).zip(du).for_each(|((uh, &u), &du)| *uh = u + du * hdt),
        }
        for s in (0..self.rho.len()).step_by(LANES) {
            let (rho, drho, m) = (load(self.rho, s, 1.0), load(self.drho, s, 0.0), (self.m, s));
            let (r, hk) = match k.from_half {
                // The log rate drho/rho at the half-step density.
                true => {
                    let r_half = load(self.rho_half, s, 1.0);
                    density_step(r_half, load(self.h_half, s, 1.0), drho * r_half / rho, hdt, m, k)
                }
                false => density_step(rho, load(self.h, s, 1.0), drho, hdt, m, k),
            };
            store(r, self.rho_half, s);
            store(hk, self.h_half, s);
        }
        self.kick_from_half(k);
        if k.continuity {
            self.eos(k.eos, k.floor, false);
        }
    }

    /// The closing kick with the new rates, the EOS of the new state and its peak
    /// pressure; returns whether every evolved field of the chunk is finite.
    fn close(&mut self, k: &Kick) -> bool {
        self.kick_from_half(k);
        self.eos(k.eos, k.floor, true);
        let fields = [&*self.x[0], &*self.x[1], &*self.x[2], &*self.v[0], &*self.v[1], &*self.v[2]];
        fields.into_iter().chain([&*self.rho, &*self.u, &*self.h, &*self.p, &*self.c]).all(all_finite)
    }
}

/// Whether every value is finite (branch-free, so that the compiler vectorizes it).
pub fn all_finite(f: &[f32]) -> bool {
    f.iter().fold(true, |ok, v| ok & v.is_finite())
}

/// Pressure, sound speed and `P/rho^2` floored at `floor` (Pa) of every particle, and
/// with `peak` the peak pressure: the EOS on its own, where no pass includes it.
pub fn eos(p: &mut Particles, eos: &[Eos], floor: f32, peak: bool) {
    chunks(p).into_par_iter().for_each(|mut c| c.eos(eos, floor, peak));
}

/// The first pass of a step: kick to the half step, drift, predict the full step
/// from the old rates, and (continuity density) the EOS of the prediction.
pub fn predict(p: &mut Particles, k: &Kick) {
    pass(p, &[Stage { end: p.len(), close: None, predict: Some(*k) }]);
}

/// The last pass of a step: the closing kick, the EOS and the peak pressure; returns
/// whether every evolved field is finite.
pub fn close(p: &mut Particles, k: &Kick) -> bool {
    pass(p, &[Stage { end: p.len(), close: Some(*k), predict: None }])
}

/// One pass over runs of particles, each with its own [`Stage`] (the stages' ends
/// increase to the particle count); returns whether every closed run is finite.
pub fn pass(p: &mut Particles, stages: &[Stage]) -> bool {
    let mut starts = vec![0u32];
    let mut which = Vec::new();
    for (k, st) in stages.iter().enumerate() {
        let begin = *starts.last().expect("starts at 0") as usize;
        for s in (begin..st.end).step_by(CH) {
            starts.push((s + CH).min(st.end) as u32);
            which.push(k);
        }
    }
    assert_eq!(*starts.last().expect("starts at 0") as usize, p.len(), "the stages cover every particle");
    chunks_at(p, &starts)
        .into_par_iter()
        .zip(which)
        .map(|(mut c, k)| {
            let st = &stages[k];
            let finite = st.close.is_none_or(|kc| c.close(&kc));
            if let Some(kp) = st.predict {
                c.predict(&kp);
            }
            finite
        })
        .reduce(|| true, |a, b| a & b)
}

#[cfg(test)]
mod tests {
    use super::*;
    use ejecta_kernels::eos::IdealGas;

    /// `n` particles with shock-like positions, velocities, rates and densities, of the
    /// two materials of [`two_materials`] mixed within SIMD vectors.
    fn sample(n: usize) -> Particles {
        let mut p = Particles::zeroed(n);
        let f = |k: usize, a: f32, b: f32| a + b * ((k as f32) * 0.37).sin().abs();
        for k in 0..n {
            (p.x[k], p.y[k], p.z[k]) = (f(k, -1e-3, 2e-3), f(k + 1, 0.0, 1e-3), f(k + 2, -2e-3, 1e-3));
            (p.vx[k], p.vy[k], p.vz[k]) = (f(k, -3e3, 6e3), f(k + 3, -1e3, 2e3), f(k + 4, -2e3, 1e3));
            (p.ax[k], p.ay[k], p.az[k]) = (f(k, -1e12, 2e12), f(k + 5, -1e11, 2e11), f(k + 6, -1e12, 1e12));
            (p.u[k], p.du[k]) = (f(k, 0.0, 1e6), f(k + 7, -1e13, 3e13));
            (p.rho[k], p.drho[k]) = (f(k, 1000.0, 800.0), f(k + 8, -1e11, 2e11));
            p.h[k] = f(k, 0.8e-4, 0.4e-4);
            p.mat[k] = (k % 3 == 0) as u8;
            p.p_peak[k] = f(k, 0.0, 1e9);
            // A mass whose self term m W(0, h) at the tests' h clamp (150 um) is 2,075
            // kg/m^3 (h stays below the clamp here; a test that raises it meets the floor).
            p.m[k] = 2.2e-8;
        }
        p
    }

    /// Polycarbonate (Tillotson) and an ideal gas.
    fn two_materials() -> [Eos; 2] {
        let pc = crate::physics::materials::MaterialLibrary::builtin().get("polycarbonate").unwrap().eos;
        [pc, Eos::IdealGas(IdealGas { gamma: 5.0 / 3.0 })]
    }

    /// Sets the rates of particles `r` to those of `p` scaled by `s`, as a force pass
    /// would replace them.
    fn new_rates(q: &mut Particles, p: &Particles, r: std::ops::Range<usize>, s: f32) {
        for k in r {
            (q.ax[k], q.ay[k], q.az[k]) = (s * p.ay[k], s * p.az[k], s * p.ax[k]);
            (q.du[k], q.drho[k]) = (s * p.du[k], -s * p.drho[k]);
        }
    }

    /// The cycles of `solver::Solver::advance` through [`pass`], with runs that cut
    /// chunks: the fast run takes its ordinary steps bit for bit; the slow run takes
    /// one step of their sum, whether every fine step is as long as the first or a
    /// later one is shorter (its first kick and drift then corrected). The slow run
    /// regroups the same operations (`x + v d_1 + v d_2` for `x + v (d_1 + d_2)`, several
    /// `exp` for one), so it matches within a few f32 roundings: 1e-6 of each field's
    /// largest value.
    #[test]
    fn a_cycle_is_fine_steps_for_the_fast_run_and_one_step_for_the_slow() {
        let (n, split) = (2 * CH + CH / 2 + 3, CH + 100);
        let p = sample(n);
        let eos = two_materials();
        let base = Kick { floor: -1e8, ..test_kick(&eos) };
        let cycles: [&[f64]; 5] =
            [&[1e-9, 1e-9], &[1e-9, 0.7e-9], &[1e-9, 1e-9, 1e-9], &[1e-9, 0.8e-9, 0.6e-9], &[1e-9, 1e-9, 0.5e-9]];
        for d in cycles {
            let first = base.step(d[0]);
            let slow = SlowStep::new(first, d.len(), d[0]);
            let stage = |close, predict, slow_close, slow_predict| {
                [Stage { end: split, close, predict }, Stage { end: n, close: slow_close, predict: slow_predict }]
            };
            // The rates of each force pass: the fast run's at every fine step, the
            // slow run's at the end only.
            let scale = |k: usize| 0.9 + 0.1 * k as f32;
            let mut q = p.clone();
            pass(&mut q, &stage(None, Some(first), None, Some(slow.start(d[0]))));
            let mut before = 0.0;
            for k in 1..d.len() {
                new_rates(&mut q, &p, 0..split, scale(k));
                before += d[k - 1];
                let kick = slow.then(before, d[k], k + 1 == d.len());
                assert!(pass(&mut q, &stage(Some(base.step(d[k - 1])), Some(base.step(d[k])), None, Some(kick))));
            }
            new_rates(&mut q, &p, 0..n, scale(d.len()));
            let whole = base.step(before + d[d.len() - 1]);
            assert!(pass(&mut q, &stage(Some(base.step(d[d.len() - 1])), None, Some(whole), None)));
            // Fast: ordinary steps with the same rates.
            let mut r = p.clone();
            for (k, &dk) in d.iter().enumerate() {
                predict(&mut r, &base.step(dk));
                new_rates(&mut r, &p, 0..n, scale(k + 1));
                assert!(close(&mut r, &base.step(dk)));
            }
            // Slow: one ordinary step of their sum.
            let mut g = p.clone();
            predict(&mut g, &whole);
            new_rates(&mut g, &p, 0..n, scale(d.len()));
            assert!(close(&mut g, &whole));
            let fields = |p: &Particles, i: usize| {
                [
                    p.x[i],
                    p.y[i],
                    p.z[i],
                    p.vx[i],
                    p.vy[i],
                    p.vz[i],
                    p.u[i],
                    p.rho[i],
                    p.h[i],
                    p.vx_half[i],
                    p.u_half[i],
                    p.rho_half[i],
                    p.h_half[i],
                ]
            };
            for i in 0..split {
                assert_eq!(fields(&q, i), fields(&r, i), "fast particle {i}, steps {d:?}");
                assert_eq!((q.p[i], q.c[i], q.p_peak[i]), (r.p[i], r.c[i], r.p_peak[i]), "fast particle {i}");
            }
            // Relative to each field's largest value (positions and velocities cross 0).
            let mut largest = [0.0f32; 13];
            for i in split..n {
                largest.iter_mut().zip(fields(&g, i)).for_each(|(s, b)| *s = s.max(b.abs()));
            }
            for i in split..n {
                for (k, (a, b)) in fields(&q, i).into_iter().zip(fields(&g, i)).enumerate() {
                    assert!(
                        (a - b).abs() <= 1e-6 * largest[k],
                        "slow particle {i}, field {k}: {a} vs {b}, steps {d:?}"
                    );
                }
            }
        }
    }

    /// A kick with the tests' physics and no step yet.
    fn test_kick(eos: &[Eos]) -> Kick<'_> {
        Kick::new(0.5e-4, 1.5e-4, true, eos, 0.0)
    }

    /// The two passes against the leapfrog written out particle by particle (f32, the
    /// same operations): kick, drift, predict, close, EOS of two materials
    /// mixed within one SIMD vector, peak pressure. Bit-identical, since every lane does
    /// the scalar operations in the same order; over 2.5 chunks, so that chunk edges
    /// and a tail are crossed.
    #[test]
    fn passes_match_the_scalar_leapfrog() {
        let n = 2 * CH + CH / 2 + 3;
        let mut p = sample(n);
        // h 128-192 um: most particles at the clamp (150 um), some of them on the floor.
        p.h.iter_mut().for_each(|h| *h *= 1.6);
        let eos = two_materials();
        let k = Kick { floor: -1e8, ..test_kick(&eos) }.step(1e-9);
        let mut q = p.clone();
        predict(&mut q, &k);
        assert!(close(&mut q, &k));
        let clamp = |h: f32| h.max(k.hmin).min(k.hmax);
        // The log step's exp is the SIMD one in both (the scalar exp rounds differently).
        let log_density_step = |rho: f32, h: f32, drho: f32, dt: f32| {
            let (r, h) = log_density_step_simd(Vf::splat(rho), Vf::splat(h), Vf::splat(drho), Vf::splat(dt));
            (r.to_array()[0], h.to_array()[0])
        };
        let floored = |rho: f32, m: f32, h: f32| match h >= k.hmax {
            true => rho.max(self_density_simd(Vf::splat(m), Vf::splat(h)).to_array()[0]),
            false => rho,
        };
        let mut n_floored = 0;
        for i in 0..n {
            let r = &p;
            let (mut x, mut v) = ([0.0f32; 3], [0.0f32; 3]);
            for (d, (xs, vs, a)) in
                [(&r.x, &r.vx, &r.ax), (&r.y, &r.vy, &r.ay), (&r.z, &r.vz, &r.az)].into_iter().enumerate()
            {
                let vh = vs[i] + a[i] * k.hdt;
                x[d] = xs[i] + vh * k.dt;
                // Predicted, then closed with the same rates (the passes do not touch them).
                v[d] = vh + a[i] * k.hdt;
            }
            let uh = r.u[i] + r.du[i] * k.hdt;
            let (rh, hh) = log_density_step(r.rho[i], r.h[i], r.drho[i], k.hdt);
            let hh = clamp(hh);
            let rh = floored(rh, r.m[i], hh);
            let (mut rho, mut h) = (r.rho[i], r.h[i]);
            for _ in 0..2 {
                let (rn, hn) = log_density_step(rh, hh, r.drho[i] * rh / rho, k.hdt);
                (rho, h) = (floored(rn, r.m[i], clamp(hn)), clamp(hn));
            }
            n_floored += (rho == floored(0.0, r.m[i], h)) as usize;
            let u = uh + r.du[i] * k.hdt;
            let (pv, cv) = eos[r.mat[i] as usize].pressure_and_sound_speed_simd(Vf::splat(rho), Vf::splat(u));
            let (pv, cv) = (pv.to_array()[0], cv.to_array()[0]);
            let got = [q.x[i], q.y[i], q.z[i], q.vx[i], q.vy[i], q.vz[i], q.u[i], q.rho[i], q.h[i], q.p[i], q.c[i]];
            let want = [x[0], x[1], x[2], v[0], v[1], v[2], u, rho, h, pv, cv];
            assert_eq!(got, want, "particle {i}");
            assert_eq!(q.p_rho2[i], pv.max(k.floor) / (rho * rho), "particle {i}");
            assert_eq!(q.p_peak[i], p.p_peak[i].max(pv), "particle {i}");
            assert_eq!((q.rho_half[i], q.h_half[i], q.u_half[i]), (rh, hh, uh), "particle {i}");
        }
        assert!(n_floored > 100 && n_floored < n / 2, "{n_floored} of {n} particles at the floor");
    }

    /// A non-finite value anywhere in an evolved field is reported by the closing pass.
    #[test]
    fn close_reports_a_non_finite_field() {
        let mut p = Particles::zeroed(CH + 5);
        p.rho.fill(1000.0);
        p.rho_half.fill(1000.0);
        p.h.fill(1e-4);
        p.h_half.fill(1e-4);
        let eos = [Eos::IdealGas(IdealGas { gamma: 1.4 })];
        let k = test_kick(&eos).step(1e-9);
        assert!(close(&mut p.clone(), &k));
        p.vy_half[CH + 2] = f32::INFINITY;
        assert!(!close(&mut p, &k));
    }
}
