//! One SPH pair: continuity, momentum and energy rates with artificial viscosity
//! (Monaghan 1992, Eqs. 2.8, 3.2, 4.1; docs/physics.md section 1).
//!
//! For particle `i` and neighbour `j`, with `h_ij = (h_i + h_j)/2`,
//! `grad_i W_ij = F(r_ij, h_ij) r_ij` ([`crate::kernel::grad_factor`]):
//!
//! ```text
//! drho_i/dt += m_j (rho_i/rho_j)^k v_ij . grad_i W_ij
//! dv_i/dt   -= m_j (P_i/rho_i^2 + P_j/rho_j^2 + Pi_ij) grad_i W_ij
//! du_i/dt   += m_j (w P_i/rho_i^2 + (1 - w) P_j/rho_j^2 + Pi_ij/2) v_ij . grad_i W_ij
//! mu_ij  = h_ij (v_ij . r_ij) / (r_ij^2 + eps h_ij^2)  if v_ij . r_ij < 0, else 0
//! Pi_ij  = (-alpha cbar_ij mu_ij + beta mu_ij^2) / rhobar_ij
//! ```
//!
//! `k = 0` is the standard continuity equation (docs/physics.md), the time derivative of
//! the kernel sum at fixed `h`; `k = 1` the volume form `drho_i/dt = -rho_i (div v)_i` with
//! the SPH divergence `sum_j (m_j/rho_j) v_ji . grad W` (Monaghan 1992, section 2.4): its
//! relative rate does not grow as `rho_i` falls, so a particle expanding among denser
//! neighbours cannot run its density to zero, which the standard form does once `h` sits
//! at its clamp (n_imp = 1e5 at 1.26 us: a vapour particle went from 11 to 0 kg/m^3 in ten
//! steps at a constant `drho/dt`). Across a shock front the volume form over-compresses:
//! the particle behind the front takes its less dense partners ahead at `rho_i/rho_j > 1`,
//! by more the stronger the shock. [`Continuity::Hybrid`] (the default) takes `k = 0` for
//! a closing pair (`v_ij . r_ij < 0`) and `k = 1` for an opening one: the kernel sum's
//! derivative in compression, the volume form's decay in expansion; the weight changes
//! where `v_ij . r_ij = 0`, where the term is zero, so the rate is continuous. A cluster
//! expanding together can still run its density down (the rate grows as the neighbours'
//! `rho_j` fall): the integrator floors the density at the kernel's self term
//! (`crate::continuity::self_density_simd`).
//!
//! `w = 1/2` is the symmetric energy equation of the paper's code family (docs/physics.md);
//! `w = 1` the asymmetric form `du_i/dt = (P_i/rho_i^2) drho_i/dt + viscous heating`.
//! Both conserve energy pair by pair (the two halves of a pair add up to the work of
//! its force); the asymmetric one never cools a cold particle next to a hot one, which
//! the symmetric one does (it drives `u < 0` at the edge of a point blast).
//!
//! Two options, off in the paper's configs: the Balsara (1995) switch multiplies `Pi_ij`
//! by `(f_i + f_j)/2`, `f = |div v| / (|div v| + |curl v| + 1e-4 c/h)` (each particle's
//! factor from [`accumulate_div_curl`]), so that shear alone is not damped; artificial
//! conductivity (Price 2008) adds
//!
//! ```text
//! du_i/dt += m_j alpha_u v_sig (u_i - u_j) (dW/dr)_ij / rhobar_ij,   v_sig = sqrt(|P_i - P_j| / rhobar_ij)
//! ```
//!
//! which moves heat down its gradient where the pressure jumps (a wall-heated layer, a
//! contact) and conserves energy pair by pair.
//!
//! The pressures entering here are already floored by the caller (no tension).

use crate::kernel::{SHAPE_SCALE, SUPPORT, grad_factor, grad_shape_of_q_simd, w, w_simd};
use crate::simd::{SEPARATE_DIVISIONS, Vf, max_lane, sum8};

// The support test of the pair kernels is written as `r < h_i + h_j`.
const _: () = assert!(SUPPORT == 2.0);

/// Artificial-viscosity parameters (paper: `alpha = a1 = 1`, `beta = a2 = 2`).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Viscosity {
    /// Linear (bulk) coefficient.
    pub alpha: f32,
    /// Quadratic (von Neumann-Richtmyer) coefficient.
    pub beta: f32,
    /// Softening `eps` of `r^2 + eps h^2` (0.01).
    pub eps: f32,
}

/// Pair-interaction parameters.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PairParams {
    /// Artificial viscosity.
    pub visc: Viscosity,
    /// Share `w` of particle i's own `P_i/rho_i^2` in its energy equation: 1/2
    /// symmetric (default, the paper's form), 1 asymmetric.
    pub u_self_weight: f32,
    /// The continuity term's weight.
    pub continuity: Continuity,
    /// Conductivity coefficient `alpha_u` (0: off).
    pub conductivity: f32,
    /// Whether the viscosity takes the particles' Balsara factors.
    pub balsara: bool,
}

/// The weight `(rho_i/rho_j)^k` of the continuity term `m_j (rho_i/rho_j)^k v_ij . grad_i W_ij`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Continuity {
    /// `k = 0`.
    Standard,
    /// `k = 1`.
    Volume,
    /// `k = 0` where the pair closes (`v_ij . r_ij < 0`), 1 where it opens.
    Hybrid,
}

impl Continuity {
    /// The weight of a pair closing at `v_ij . r_ij = vr` between densities `rho_i`, `rho_j`.
    #[inline]
    pub fn weight(self, vr: f32, rho_i: f32, rho_j: f32) -> f32 {
        match self {
            Continuity::Standard => 1.0,
            Continuity::Hybrid if vr < 0.0 => 1.0,
            Continuity::Volume | Continuity::Hybrid => rho_i / rho_j,
        }
    }

    /// Whether the sums carry `m/rho` for the partners (`g` of [`PairLanes`]) rather than `m`.
    #[inline]
    fn partner_volume(self) -> bool {
        self != Continuity::Standard
    }

    /// Whether a particle's continuity sum is multiplied by its own density at the end
    /// ([`PairSums::rates`]): the volume form's `rho_i sum_j (m_j/rho_j) ...`; the hybrid
    /// applies `rho_i` per opening pair instead.
    #[inline]
    fn times_own_density(self) -> bool {
        self == Continuity::Volume
    }
}

impl PairParams {
    /// Whether the energy equation is the symmetric one (`w = 1/2`), whose pair term
    /// is half the work of the pair's force, `m_j q_ij v_ij . r_ij / 2`
    /// ([`accumulate_pair_simd`]'s `SYMMETRIC_U`).
    #[inline]
    pub fn symmetric_energy(&self) -> bool {
        self.u_self_weight == 0.5
    }

    /// Whether the conductivity or the Balsara switch is on ([`accumulate_pair_simd`]'s
    /// `EXTRAS`).
    #[inline]
    pub fn extras(&self) -> bool {
        self.conductivity != 0.0 || self.balsara
    }
}

/// The state of one particle as the pair interaction needs it.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct PairParticle {
    /// Position (m).
    pub x: f32,
    /// Position (m).
    pub y: f32,
    /// Position (m).
    pub z: f32,
    /// Velocity (m/s).
    pub vx: f32,
    /// Velocity (m/s).
    pub vy: f32,
    /// Velocity (m/s).
    pub vz: f32,
    /// Smoothing length (m).
    pub h: f32,
    /// Mass (kg).
    pub m: f32,
    /// Density (kg/m^3).
    pub rho: f32,
    /// `P / rho^2` with the floored pressure (m^5/(kg s^2)).
    pub p_rho2: f32,
    /// Sound speed (m/s).
    pub c: f32,
    /// Specific internal energy (J/kg), for the conductivity.
    pub u: f32,
    /// Balsara factor `f` (with [`PairParams::balsara`]).
    pub balsara: f32,
}

/// Accumulated rates of one particle.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct PairRates {
    /// `drho/dt` (kg/m^3/s).
    pub drho: f32,
    /// `dvx/dt` (m/s^2).
    pub ax: f32,
    /// `dvy/dt` (m/s^2).
    pub ay: f32,
    /// `dvz/dt` (m/s^2).
    pub az: f32,
    /// `du/dt` (J/kg/s).
    pub du: f32,
    /// `max_j |mu_ij|` (m/s), for the time step.
    pub mu_max: f32,
}

/// Adds the contribution of neighbour `j` to the rates of `i` (zero outside `2 h_ij`).
#[inline]
pub fn accumulate_pair(i: &PairParticle, j: &PairParticle, pp: PairParams, acc: &mut PairRates) {
    let visc = pp.visc;
    let (dx, dy, dz) = (i.x - j.x, i.y - j.y, i.z - j.z);
    let r2 = dx * dx + dy * dy + dz * dz;
    let h = 0.5 * (i.h + j.h);
    if r2 >= (SUPPORT * h) * (SUPPORT * h) {
        return;
    }
    let f = grad_factor(r2.sqrt(), h);
    let (dvx, dvy, dvz) = (i.vx - j.vx, i.vy - j.vy, i.vz - j.vz);
    let vr = dvx * dx + dvy * dy + dvz * dz;
    let mu = if vr < 0.0 { h * vr / (r2 + visc.eps * h * h) } else { 0.0 };
    let cbar = 0.5 * (i.c + j.c);
    let rhobar = 0.5 * (i.rho + j.rho);
    let mut pi = (-visc.alpha * cbar * mu + visc.beta * mu * mu) / rhobar;
    if pp.balsara {
        pi *= 0.5 * (i.balsara + j.balsara);
    }
    let v_dot_grad = f * vr;
    let coef = j.m * (i.p_rho2 + j.p_rho2 + pi) * f;
    let w = pp.u_self_weight;
    acc.drho += j.m * v_dot_grad * pp.continuity.weight(vr, i.rho, j.rho);
    acc.ax -= coef * dx;
    acc.ay -= coef * dy;
    acc.az -= coef * dz;
    acc.du += j.m * (w * i.p_rho2 + (1.0 - w) * j.p_rho2 + 0.5 * pi) * v_dot_grad;
    if pp.conductivity != 0.0 {
        let (p_i, p_j) = (i.p_rho2 * i.rho * i.rho, j.p_rho2 * j.rho * j.rho);
        let v_sig = ((p_i - p_j).abs() / rhobar).sqrt();
        acc.du += j.m * pp.conductivity * v_sig * (i.u - j.u) * f * r2.sqrt() / rhobar;
    }
    acc.mu_max = acc.mu_max.max(mu.abs());
}

/// A lane-width batch of [`PairParticle`]s (one field per SIMD vector), with the two
/// per-particle factors of the symmetric kernel ([`PairLanes::with_factors`]).
#[derive(Clone, Copy, Debug, Default)]
pub struct PairLanes {
    /// Position (m).
    pub x: Vf,
    /// Position (m).
    pub y: Vf,
    /// Position (m).
    pub z: Vf,
    /// Velocity (m/s).
    pub vx: Vf,
    /// Velocity (m/s).
    pub vy: Vf,
    /// Velocity (m/s).
    pub vz: Vf,
    /// Smoothing length (m).
    pub h: Vf,
    /// Mass (kg).
    pub m: Vf,
    /// Density (kg/m^3).
    pub rho: Vf,
    /// `P / rho^2` (floored pressure).
    pub p_rho2: Vf,
    /// Sound speed (m/s).
    pub c: Vf,
    /// `g`: the continuity weight this particle gives its partners, `m/rho` (volume and
    /// hybrid forms) or `m` (standard).
    pub g: Vf,
    /// `(1 - w) P/rho^2`: the share of its pressure this particle gives its partners'
    /// energy equations.
    pub pw: Vf,
    /// Specific internal energy (the conductivity's; zero where it is off).
    pub u: Vf,
    /// Balsara factor (read with [`PairParams::balsara`] only).
    pub balsara: Vf,
}

impl PairLanes {
    /// Every lane set to the one particle `p` (broadcast); factors left at zero.
    #[inline]
    pub fn splat(p: &PairParticle) -> Self {
        Self {
            x: Vf::splat(p.x),
            y: Vf::splat(p.y),
            z: Vf::splat(p.z),
            vx: Vf::splat(p.vx),
            vy: Vf::splat(p.vy),
            vz: Vf::splat(p.vz),
            h: Vf::splat(p.h),
            m: Vf::splat(p.m),
            rho: Vf::splat(p.rho),
            p_rho2: Vf::splat(p.p_rho2),
            c: Vf::splat(p.c),
            g: Vf::ZERO,
            pw: Vf::ZERO,
            u: Vf::splat(p.u),
            balsara: Vf::splat(p.balsara),
        }
    }

    /// Lane `k` of every field in every lane: one partner of a vector of partners,
    /// factors included, broadcast. The pair loop takes each vector of partners (with
    /// its factors) once and broadcasts from it: one division per vector, not one per
    /// broadcast, and every field read through one base address.
    #[inline(always)]
    pub fn lane(&self, k: usize) -> Self {
        let at = |v: &Vf| Vf::splat(v.as_array()[k]);
        Self {
            x: at(&self.x),
            y: at(&self.y),
            z: at(&self.z),
            vx: at(&self.vx),
            vy: at(&self.vy),
            vz: at(&self.vz),
            h: at(&self.h),
            m: at(&self.m),
            rho: at(&self.rho),
            p_rho2: at(&self.p_rho2),
            c: at(&self.c),
            g: at(&self.g),
            pw: at(&self.pw),
            u: at(&self.u),
            balsara: at(&self.balsara),
        }
    }

    /// With the factors `g` and `pw` of [`accumulate_pair_simd`] for parameters `pp`.
    #[inline]
    pub fn with_factors(self, pp: PairParams) -> Self {
        let g = if pp.continuity.partner_volume() { self.m / self.rho } else { self.m };
        Self { g, pw: Vf::splat(1.0 - pp.u_self_weight) * self.p_rho2, ..self }
    }
}

/// Accumulated rates in lanes (lane `k` belongs to the particle in lane `k`).
#[derive(Clone, Copy, Debug, Default)]
pub struct PairRatesLanes {
    /// `drho/dt`.
    pub drho: Vf,
    /// `dvx/dt`.
    pub ax: Vf,
    /// `dvy/dt`.
    pub ay: Vf,
    /// `dvz/dt`.
    pub az: Vf,
    /// `du/dt`.
    pub du: Vf,
    /// `max |mu|`.
    pub mu_max: Vf,
}

/// Sums over neighbours `b` of a particle `a` from which its rates follow
/// ([`PairSums::rates`]): each pair term splits into a factor of `a`, applied once at the
/// end, and a sum over `b`, so that one evaluation of a pair serves both particles.
///
/// ```text
/// g  = sum_b g'_b fvr                 drho_a = rho_a g (volume form), g (the others)
/// m  = sum_b m_b fvr                  du_a   = w (P_a/rho_a^2) m + u
/// u  = sum_b m_b fvr (pw_b + Pi/2)    dv_a   = -sum_b m_b q (r_a - r_b)
/// fvr = F(r, h_ab) v_ab . r_ab        q      = (P_a/rho_a^2 + P_b/rho_b^2 + Pi) F
/// ```
///
/// With the symmetric energy equation (`w = 1/2`, [`PairParams::symmetric_energy`])
/// the energy term is half the work of the force, `du_a = u/2` with
/// `u = sum_b m_b q v_ab . r_ab`, and `m` stays zero: one FMA a side instead of two
/// products, an FMA and two additions.
///
/// `g'_b` is `g_b` of [`PairLanes`], but for the hybrid form `m_b` where the pair closes
/// and `rho_a g_b` where it opens.
///
/// The sums hold `F / SHAPE_SCALE` ([`grad_shape_of_q_simd`]); the rates apply the
/// constant once.
#[derive(Clone, Copy, Debug, Default)]
pub struct PairSums {
    /// Continuity sum.
    pub g: Vf,
    /// Mass-weighted `v . grad W` sum.
    pub m: Vf,
    /// Energy sum.
    pub u: Vf,
    /// `dvx/dt`.
    pub ax: Vf,
    /// `dvy/dt`.
    pub ay: Vf,
    /// `dvz/dt`.
    pub az: Vf,
    /// `max |mu|`.
    pub mu_max: Vf,
}

impl PairSums {
    /// The rates of the particles `p` in lanes from their sums.
    #[inline]
    pub fn rates(&self, p: &PairLanes, pp: PairParams) -> PairRatesLanes {
        let scale = Vf::splat(SHAPE_SCALE);
        let g = if pp.continuity.times_own_density() { p.rho * self.g } else { self.g };
        PairRatesLanes {
            drho: g * scale,
            ax: self.ax * scale,
            ay: self.ay * scale,
            az: self.az * scale,
            du: if pp.symmetric_energy() {
                Vf::splat(0.5 * SHAPE_SCALE) * self.u
            } else {
                (Vf::splat(pp.u_self_weight) * p.p_rho2 * self.m + self.u) * scale
            },
            mu_max: self.mu_max,
        }
    }

    /// The rates of the one particle of density `rho` and `P/rho^2` `p_rho2` whose sums
    /// are spread over the lanes.
    #[inline]
    pub fn rates_of_one(&self, rho: f32, p_rho2: f32, pp: PairParams) -> PairRates {
        let [g, m, u, ax, ay, az, _, _] = sum8([self.g, self.m, self.u, self.ax, self.ay, self.az, Vf::ZERO, Vf::ZERO]);
        let g = if pp.continuity.times_own_density() { rho * g } else { g };
        PairRates {
            drho: g * SHAPE_SCALE,
            ax: ax * SHAPE_SCALE,
            ay: ay * SHAPE_SCALE,
            az: az * SHAPE_SCALE,
            du: if pp.symmetric_energy() {
                0.5 * SHAPE_SCALE * u
            } else {
                (pp.u_self_weight * p_rho2 * m + u) * SHAPE_SCALE
            },
            mu_max: max_lane(self.mu_max),
        }
    }
}

/// SIMD twin of [`accumulate_pair`], symmetric: the pair of lane `k` is evaluated once
/// and adds to the sums of both particles, `si` for `i[k]` and `sj` for `j[k]`
/// ([`PairSums`]; `i` and `j` need their [`PairLanes::with_factors`]). Lanes whose
/// `mask` is false, or outside `2 h_ij`, add nothing, provided they hold finite values
/// (the drivers pad batches with finite particles). Either side may be a broadcast.
/// `SYMMETRIC_U` must be [`PairParams::symmetric_energy`] and `EXTRAS`
/// [`PairParams::extras`] (constants, so that the pair loop compiles once per energy
/// form, and the paper's configs run without the options' work).
#[inline]
pub fn accumulate_pair_simd<const SYMMETRIC_U: bool, const EXTRAS: bool>(
    i: &PairLanes,
    j: &PairLanes,
    mask: Vf,
    pp: PairParams,
    si: &mut PairSums,
    sj: &mut PairSums,
) {
    let s = Support::of(i, j, mask);
    // No lane in the support: every term below would be zero. A quarter of the calls
    // of the pair loop at n_imp = 1e4 (the box tests are conservative) end here.
    if s.any() {
        pair_terms::<SYMMETRIC_U, EXTRAS>(i, j, &s, pp, si, sj);
    }
}

/// [`accumulate_pair_simd`] of `K` i-vectors against one `j`, in order: the same sums
/// in the same order, the same bits. All `K` are evaluated where any has a lane in the
/// support, in one stretch of code without the branch of each call (on the AVX2 Zen 2
/// machine, fewer mispredicted branches paid for the extra work at `K = 2`). A vector
/// with no lane in the support then adds exactly nothing: its gradient factor and `mu`
/// are selected to zero, so every term is a zero added to a sum that is never `-0`
/// (the sums start at `+0`) and `mu_max` takes the max with `+0`.
#[inline]
pub fn accumulate_pairs_simd<const SYMMETRIC_U: bool, const EXTRAS: bool, const K: usize>(
    is: [&PairLanes; K],
    j: &PairLanes,
    masks: [Vf; K],
    pp: PairParams,
    sums: [&mut PairSums; K],
    sj: &mut PairSums,
) {
    let supports: [Support; K] = std::array::from_fn(|k| Support::of(is[k], j, masks[k]));
    if supports.iter().any(Support::any) {
        for ((i, s), si) in is.into_iter().zip(&supports).zip(sums) {
            pair_terms::<SYMMETRIC_U, EXTRAS>(i, j, s, pp, si, sj);
        }
    }
}

/// The separation of a pair of lanes and whether it is in the support.
#[derive(Clone, Copy)]
struct Support {
    dx: Vf,
    dy: Vf,
    dz: Vf,
    r2: Vf,
    h_sum: Vf,
    h_sum2: Vf,
    inside: Vf,
}

impl Support {
    #[inline(always)]
    fn of(i: &PairLanes, j: &PairLanes, mask: Vf) -> Self {
        let (dx, dy, dz) = (i.x - j.x, i.y - j.y, i.z - j.z);
        let r2 = dz.mul_add(dz, dy.mul_add(dy, dx * dx));
        let h_sum = i.h + j.h;
        let h_sum2 = h_sum * h_sum;
        // r < SUPPORT h with SUPPORT = 2: r^2 < (h_i + h_j)^2.
        let inside = mask & r2.simd_lt(h_sum2);
        Support { dx, dy, dz, r2, h_sum, h_sum2, inside }
    }

    #[inline(always)]
    fn any(&self) -> bool {
        self.inside.to_bitmask() != 0
    }
}

/// The terms of [`accumulate_pair_simd`] for the pairs `s` describes.
#[inline(always)]
fn pair_terms<const SYMMETRIC_U: bool, const EXTRAS: bool>(
    i: &PairLanes,
    j: &PairLanes,
    s: &Support,
    pp: PairParams,
    si: &mut PairSums,
    sj: &mut PairSums,
) {
    debug_assert_eq!(SYMMETRIC_U, pp.symmetric_energy(), "the energy form of the sums");
    debug_assert_eq!(EXTRAS, pp.extras(), "the options of the sums");
    let visc = pp.visc;
    let half = Vf::splat(0.5);
    let Support { dx, dy, dz, r2, h_sum, h_sum2, inside } = *s;
    let (dvx, dvy, dvz) = (i.vx - j.vx, i.vy - j.vy, i.vz - j.vz);
    // Not fused: v.r cancels for grazing pairs, and the scalar twin rounds it this way.
    let vr = dvx * dx + dvy * dy + dvz * dz;
    // The pair sums `h_i + h_j = 2 h`, `rho_i + rho_j = 2 rhobar` and `c_i + c_j =
    // 2 cbar` stand for the means, with the factors of 2 in the constants: every one is
    // exact.
    let rho_sum = i.rho + j.rho;
    // The reciprocals 1/h, 1/r^2 (for 2/q = 2h r / r^2 where q >= 1) and the
    // viscosity's 1/((r^2 + eps h^2) 2 rhobar) need only r^2 and h, so they run beside
    // the square root instead of after it. By one division each, or, where that is
    // slower ([`SEPARATE_DIVISIONS`]), all from one division of their product, with
    // max(r^2, h^2) for r^2 there: every factor positive, so lanes outside the support
    // stay finite too. The product is at least 2 eps rhobar h^5, inside f32's normal
    // range in SI units for h above about 0.3 um even at rhobar = 1e-3 kg/m^3 (the
    // paper's runs have h of 30 to 220 um). `1/r^2` is infinite only at r = 0, where
    // q < 1 and the blend discards its lane.
    let den = Vf::splat(0.25 * visc.eps).mul_add(h_sum2, r2) * rho_sum;
    let r = r2.sqrt();
    // `-mu/(2 rhobar)` before its selection, and `2/max(q, 1)`.
    let (inv_h, neg_mu_rho2, two_over_q1) = if SEPARATE_DIVISIONS {
        let (inv_h, inv_den, inv_r2) = (Vf::splat(2.0) / h_sum, Vf::splat(-0.5) / den, Vf::ONE / r2);
        (inv_h, (h_sum * vr) * inv_den, (h_sum * r) * inv_r2)
    } else {
        let h = half * h_sum;
        let r2m = r2.fast_max(h * h);
        let (den_r2m, h_r2m, h_den) = (den * r2m, h * r2m, h * den);
        let inv = Vf::ONE / (h * den_r2m);
        (den_r2m * inv, -(h * vr) * (h_r2m * inv), (h_sum * r) * (h_den * inv))
    };
    let f = grad_shape_of_q_simd(r * inv_h, inv_h, two_over_q1);
    let f = inside.select(f, Vf::ZERO);
    // mu/(2 rhobar) for approaching pairs inside the support (|mu| = h |v.r| / (r^2 +
    // eps h^2)), and Pi = (beta mu + alpha cbar) mu/rhobar = (2 beta mu + alpha (c_i +
    // c_j)) mu/(2 rhobar).
    let mu_rho2 = (inside & vr.simd_lt(Vf::ZERO)).select(neg_mu_rho2, Vf::ZERO);
    let mu = mu_rho2 * rho_sum;
    let c_sum = i.c + j.c;
    let pi = Vf::splat(2.0 * visc.beta).mul_add(mu, Vf::splat(visc.alpha) * c_sum) * mu_rho2;
    let pi = if EXTRAS && pp.balsara { pi * (half * (i.balsara + j.balsara)) } else { pi };
    let fvr = f * vr;
    if EXTRAS {
        // Conductivity: m_j alpha_u v_sig (u_i - u_j) F r / rhobar into the energy sums,
        // scaled as they are (twice for the symmetric form's half).
        let (p_i, p_j) = (i.p_rho2 * i.rho * i.rho, j.p_rho2 * j.rho * j.rho);
        let v_sig = (Vf::splat(2.0) * (p_i - p_j).abs() / rho_sum).sqrt();
        let scale = if SYMMETRIC_U { 4.0 } else { 2.0 } * pp.conductivity;
        let k = Vf::splat(scale) * v_sig * (i.u - j.u) * f * r / rho_sum;
        si.u = j.m.mul_add(k, si.u);
        sj.u = i.m.mul_neg_add(k, sj.u);
    }
    let q = (i.p_rho2 + j.p_rho2 + pi) * f;
    let (qi, qj) = (j.m * q, i.m * q);
    if SYMMETRIC_U {
        si.u = qi.mul_add(vr, si.u);
        sj.u = qj.mul_add(vr, sj.u);
    } else {
        let half_pi = half * pi;
        let (mfv_i, mfv_j) = (i.m * fvr, j.m * fvr);
        si.m += mfv_j;
        si.u = mfv_j.mul_add(j.pw + half_pi, si.u);
        sj.m += mfv_i;
        sj.u = mfv_i.mul_add(i.pw + half_pi, sj.u);
    }
    let (gj, gi) = if pp.continuity == Continuity::Hybrid {
        let closing = vr.simd_lt(Vf::ZERO);
        (closing.select(j.m, j.g * i.rho), closing.select(i.m, i.g * j.rho))
    } else {
        (j.g, i.g)
    };
    si.g = gj.mul_add(fvr, si.g);
    si.ax = qi.mul_neg_add(dx, si.ax);
    si.ay = qi.mul_neg_add(dy, si.ay);
    si.az = qi.mul_neg_add(dz, si.az);
    si.mu_max = si.mu_max.fast_max(mu);
    sj.g = gi.mul_add(fvr, sj.g);
    sj.ax = qj.mul_add(dx, sj.ax);
    sj.ay = qj.mul_add(dy, sj.ay);
    sj.az = qj.mul_add(dz, sj.az);
    sj.mu_max = sj.mu_max.fast_max(mu);
}

/// Velocity divergence and curl terms of neighbour `j` (zero outside `2 h_ij`), the SPH
/// estimates with volume weights:
///
/// ```text
/// div v_i  = -sum_j (m_j/rho_j) v_ij . grad_i W_ij
/// curl v_i =  sum_j (m_j/rho_j) v_ij x grad_i W_ij
/// ```
///
/// into `acc = [div, curl_x, curl_y, curl_z]`: the Balsara switch's inputs.
#[inline]
pub fn accumulate_div_curl(i: &PairParticle, j: &PairParticle, acc: &mut [f32; 4]) {
    let (dx, dy, dz) = (i.x - j.x, i.y - j.y, i.z - j.z);
    let r2 = dx * dx + dy * dy + dz * dz;
    let h = 0.5 * (i.h + j.h);
    if r2 >= (SUPPORT * h) * (SUPPORT * h) || r2 == 0.0 {
        return;
    }
    let wf = -j.m / j.rho * grad_factor(r2.sqrt(), h);
    let (vx, vy, vz) = (i.vx - j.vx, i.vy - j.vy, i.vz - j.vz);
    acc[0] += wf * (vx * dx + vy * dy + vz * dz);
    acc[1] -= wf * (vy * dz - vz * dy);
    acc[2] -= wf * (vz * dx - vx * dz);
    acc[3] -= wf * (vx * dy - vy * dx);
}

/// SIMD twin of [`accumulate_div_curl`], symmetric: the pair's terms are the same seen
/// from both sides (`v_ji` and `grad_j W_ji` both change sign), weighted by the other's
/// volume; lanes whose `mask` is false add nothing.
#[inline]
pub fn accumulate_div_curl_simd(i: &PairLanes, j: &PairLanes, mask: Vf, si: &mut [Vf; 4], sj: &mut [Vf; 4]) {
    let (dx, dy, dz) = (i.x - j.x, i.y - j.y, i.z - j.z);
    let r2 = dx * dx + dy * dy + dz * dz;
    let h = Vf::splat(0.5) * (i.h + j.h);
    let reach = Vf::splat(SUPPORT) * h;
    let inside = mask & r2.simd_lt(reach * reach) & r2.simd_gt(Vf::ZERO);
    let f = inside.select(-crate::kernel::grad_factor_simd(r2.sqrt(), h), Vf::ZERO);
    let (vx, vy, vz) = (i.vx - j.vx, i.vy - j.vy, i.vz - j.vz);
    let terms = [vx * dx + vy * dy + vz * dz, vz * dy - vy * dz, vx * dz - vz * dx, vy * dx - vx * dy];
    let (wi, wj) = (f * j.m / j.rho, f * i.m / i.rho);
    for k in 0..4 {
        si[k] = wi.mul_add(terms[k], si[k]);
        sj[k] = wj.mul_add(terms[k], sj[k]);
    }
}

/// The Balsara (1995) factor `|div v| / (|div v| + |curl v| + 1e-4 c/h)` from the sums
/// of [`accumulate_div_curl`]; one where all three vanish (no flow to judge).
#[inline]
pub fn balsara_factor(div_curl: [f32; 4], c: f32, h: f32) -> f32 {
    let div = div_curl[0].abs();
    let curl = (div_curl[1] * div_curl[1] + div_curl[2] * div_curl[2] + div_curl[3] * div_curl[3]).sqrt();
    let den = div + curl + 1e-4 * c / h;
    if den > 0.0 { div / den } else { 1.0 }
}

/// Kernel-sum density term: adds `m_j W(r_ij, h_ij)` to `rho` (zero outside `2 h_ij`;
/// the self pair adds `m_i W(0, h_i)`).
#[inline]
pub fn accumulate_density(i: &PairParticle, j: &PairParticle, rho: &mut f32) {
    let r2 = (i.x - j.x).powi(2) + (i.y - j.y).powi(2) + (i.z - j.z).powi(2);
    let h = 0.5 * (i.h + j.h);
    if r2 < (SUPPORT * h) * (SUPPORT * h) {
        *rho += j.m * w(r2.sqrt(), h);
    }
}

/// SIMD twin of [`accumulate_density`], symmetric: lane `k` adds `m_j W` to `rho_i`
/// and `m_i W` to `rho_j`; lanes whose `mask` is false add nothing.
#[inline]
pub fn accumulate_density_simd(i: &PairLanes, j: &PairLanes, mask: Vf, rho_i: &mut Vf, rho_j: &mut Vf) {
    let (dx, dy, dz) = (i.x - j.x, i.y - j.y, i.z - j.z);
    let r2 = dx * dx + dy * dy + dz * dz;
    let h = Vf::splat(0.5) * (i.h + j.h);
    let reach = Vf::splat(SUPPORT) * h;
    let inside = mask & r2.simd_lt(reach * reach);
    let wij = inside.select(w_simd(r2.sqrt(), h), Vf::ZERO);
    *rho_i += j.m * wij;
    *rho_j += i.m * wij;
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::simd::{LANES, tail_mask};
    use crate::testutil::{Rng, paper_params, rel_diff};

    /// A random particle near the origin with shock-like velocities and pressures.
    fn random_particle(rng: &mut Rng) -> PairParticle {
        let h = rng.uniform(0.8e-4, 1.2e-4) as f32;
        let rho = rng.uniform(900.0, 2500.0) as f32;
        let p = rng.uniform(-1e8, 2e10) as f32;
        PairParticle {
            x: rng.uniform(-2e-4, 2e-4) as f32,
            y: rng.uniform(-2e-4, 2e-4) as f32,
            z: rng.uniform(-2e-4, 2e-4) as f32,
            vx: rng.uniform(-3e3, 3e3) as f32,
            vy: rng.uniform(-3e3, 3e3) as f32,
            vz: rng.uniform(-3e3, 3e3) as f32,
            h,
            m: rng.uniform(0.5e-9, 2e-9) as f32,
            rho,
            p_rho2: p / (rho * rho),
            c: rng.uniform(2e3, 6e3) as f32,
            u: rng.uniform(0.0, 5e6) as f32,
            balsara: rng.uniform(0.0, 1.0) as f32,
        }
    }

    /// The parameters of a trial: both energy forms, the three continuity forms, and the
    /// options (conductivity, the Balsara switch) off, each alone, and both.
    fn trial_params(trial: usize) -> PairParams {
        PairParams {
            u_self_weight: if trial.is_multiple_of(2) { 0.5 } else { 1.0 },
            continuity: [Continuity::Standard, Continuity::Volume, Continuity::Hybrid][trial % 3],
            conductivity: if trial % 5 >= 3 { 1.0 } else { 0.0 },
            balsara: trial % 5 == 2 || trial % 5 == 4,
            ..paper_params()
        }
    }

    /// Momentum: m_i a_i(j) = -m_j a_j(i). Energy: m_i du_i + m_j du_j
    /// + m_i v_i.a_i + m_j v_j.a_j = 0. Both to f32 round-off (a few ulps of the terms).
    #[test]
    fn pair_conserves_momentum_and_energy() {
        let mut rng = Rng::new(3);
        let mut tested = 0;
        for trial in 0..5000 {
            let visc = trial_params(trial);
            let (pi, pj) = (random_particle(&mut rng), random_particle(&mut rng));
            let (mut ri, mut rj) = (PairRates::default(), PairRates::default());
            accumulate_pair(&pi, &pj, visc, &mut ri);
            accumulate_pair(&pj, &pi, visc, &mut rj);
            if ri.ax == 0.0 && ri.ay == 0.0 && ri.az == 0.0 {
                continue;
            }
            tested += 1;
            let fi = [ri.ax * pi.m, ri.ay * pi.m, ri.az * pi.m];
            let fj = [rj.ax * pj.m, rj.ay * pj.m, rj.az * pj.m];
            let fscale = fi.iter().map(|v| v.abs()).fold(0.0, f32::max) as f64;
            for k in 0..3 {
                assert!(
                    ((fi[k] + fj[k]) as f64).abs() <= 8.0 * f32::EPSILON as f64 * fscale,
                    "momentum not antisymmetric: {fi:?} vs {fj:?}"
                );
            }
            let work_i = (pi.vx * fi[0] + pi.vy * fi[1] + pi.vz * fi[2]) as f64;
            let work_j = (pj.vx * fj[0] + pj.vy * fj[1] + pj.vz * fj[2]) as f64;
            let heat = (pi.m * ri.du + pj.m * rj.du) as f64;
            let scale = work_i.abs().max(work_j.abs()).max(heat.abs());
            assert!(
                (work_i + work_j + heat).abs() <= 64.0 * f32::EPSILON as f64 * scale,
                "energy not conserved: work {work_i} + {work_j}, heat {heat}"
            );
            assert_eq!(ri.mu_max, rj.mu_max);
            // Continuity: m_j (rho_i/rho_j)^k v_ij.grad W is symmetric up to those factors
            // (v_ij.r_ij the same for both).
            let vr =
                (pi.vx - pj.vx) * (pi.x - pj.x) + (pi.vy - pj.vy) * (pi.y - pj.y) + (pi.vz - pj.vz) * (pi.z - pj.z);
            let fi = pj.m * visc.continuity.weight(vr, pi.rho, pj.rho);
            let fj = pi.m * visc.continuity.weight(vr, pj.rho, pi.rho);
            assert!(rel_diff((ri.drho / fi) as f64, (rj.drho / fj) as f64, 1e-30) < 1e-5);
        }
        assert!(tested > 1000, "too few interacting pairs ({tested})");
    }

    /// Both ways against the scalar density term, masked tail included (1e-5 relative:
    /// f32 round-off of up to 16 positive terms summed in another order).
    #[test]
    fn density_simd_matches_scalar() {
        let mut rng = Rng::new(11);
        for trial in 0..2000 {
            let i = random_particle(&mut rng);
            let js: Vec<PairParticle> = (0..LANES).map(|_| random_particle(&mut rng)).collect();
            let n_valid = trial % (LANES + 1);
            let mut lanes = PairLanes::default();
            macro_rules! fill { ($($f:ident),*) => {$( lanes.$f = Vf::new(std::array::from_fn(|k| js[k].$f)); )*}; }
            fill!(x, y, z, vx, vy, vz, h, m, rho, p_rho2, c);
            let (mut got_i, mut got_j) = (Vf::ZERO, Vf::ZERO);
            accumulate_density_simd(&PairLanes::splat(&i), &lanes, tail_mask(n_valid), &mut got_i, &mut got_j);
            let mut want_i = 0.0f32;
            for (k, j) in js.iter().enumerate() {
                let mut want_j = 0.0f32;
                if k < n_valid {
                    accumulate_density(&i, j, &mut want_i);
                    accumulate_density(j, &i, &mut want_j);
                }
                let got = got_j.to_array()[k];
                assert!(rel_diff(got as f64, want_j as f64, 1e-30) < 1e-5, "trial {trial} lane {k}: {got} vs {want_j}");
            }
            let got: f32 = got_i.to_array().iter().sum();
            assert!(rel_diff(got as f64, want_i as f64, 1e-30) < 1e-5, "trial {trial}: {got} vs {want_i}");
        }
    }

    /// On a lattice in the linear flow `v = G r`, the SPH divergence and curl of an
    /// interior particle are those of `G` (trace, and the antisymmetric part) to 2% (the
    /// kernel-gradient sum's error on a cubic lattice at h = 1.2 a); the SIMD twin gives
    /// the same sums to 1e-5 of their scale; the factor is near one for compression and
    /// near zero for rotation.
    #[test]
    fn div_curl_of_a_linear_flow() {
        let g = [[-3.0f32, 1.0, 0.5], [-1.0, -2.0, 2.0], [0.5, -2.0, 1.0]];
        let a = 1e-4f32;
        let mut ps = Vec::new();
        for i in -3i32..=3 {
            for j in -3i32..=3 {
                for k in -3i32..=3 {
                    let r = [i as f32 * a, j as f32 * a, k as f32 * a];
                    let v: [f32; 3] = std::array::from_fn(|d| (0..3).map(|e| g[d][e] * r[e]).sum::<f32>() * 1e7);
                    ps.push(PairParticle {
                        x: r[0],
                        y: r[1],
                        z: r[2],
                        vx: v[0],
                        vy: v[1],
                        vz: v[2],
                        h: 1.2 * a,
                        m: 1e-9,
                        rho: 1e-9 / (a * a * a),
                        ..Default::default()
                    });
                }
            }
        }
        let centre = ps[ps.len() / 2];
        let mut acc = [0.0f32; 4];
        for p in &ps {
            accumulate_div_curl(&centre, p, &mut acc);
        }
        let div = (g[0][0] + g[1][1] + g[2][2]) * 1e7;
        let curl = [g[2][1] - g[1][2], g[0][2] - g[2][0], g[1][0] - g[0][1]].map(|c| c * 1e7);
        let scale = 8e7f64;
        assert!(((acc[0] - div) as f64).abs() < 0.02 * scale, "div {} vs {div}", acc[0]);
        for k in 0..3 {
            assert!(((acc[k + 1] - curl[k]) as f64).abs() < 0.02 * scale, "curl {k}: {} vs {}", acc[k + 1], curl[k]);
        }
        // SIMD, both sides, against the scalar sums of the same pairs.
        let mut si = [Vf::ZERO; 4];
        let mut want_j = vec![[0.0f32; 4]; ps.len()];
        let c = PairLanes::splat(&centre);
        for (n, chunk) in ps.chunks(LANES).enumerate() {
            let mut l = PairLanes::default();
            macro_rules! fill { ($($f:ident),*) => {$( l.$f = Vf::new(std::array::from_fn(|k| chunk.get(k).map_or(1.0, |p| p.$f))); )*}; }
            fill!(x, y, z, vx, vy, vz, h, m, rho);
            let mut sj = [Vf::ZERO; 4];
            accumulate_div_curl_simd(&c, &l, tail_mask(chunk.len()), &mut si, &mut sj);
            for (k, p) in chunk.iter().enumerate() {
                accumulate_div_curl(p, &centre, &mut want_j[n * LANES + k]);
                for f in 0..4 {
                    let got = sj[f].to_array()[k];
                    assert!(((got - want_j[n * LANES + k][f]) as f64).abs() < 1e-5 * scale, "j side {f}");
                }
            }
        }
        for f in 0..4 {
            let got: f32 = si[f].to_array().iter().sum();
            assert!(((got - acc[f]) as f64).abs() < 1e-5 * scale, "i side {f}: {got} vs {}", acc[f]);
        }
        let (c, h) = (3e3, 1.2 * a);
        assert!(balsara_factor([-1e8, 0.0, 0.0, 0.0], c, h) > 0.99);
        assert!(balsara_factor([0.0, 1e8, 0.0, 0.0], c, h) < 0.01);
        assert_eq!(balsara_factor([0.0; 4], 0.0, h), 1.0);
    }

    /// The asymmetric form heats i only through its own pressure and the viscosity:
    /// a cold particle (P_i = 0) receding from a hot one gains no energy and loses none.
    #[test]
    fn asymmetric_energy_never_cools_a_cold_particle() {
        let mut rng = Rng::new(9);
        for _ in 0..2000 {
            let (mut pi, pj) = (random_particle(&mut rng), random_particle(&mut rng));
            pi.p_rho2 = 0.0;
            let pp = PairParams { u_self_weight: 1.0, ..paper_params() };
            let mut ri = PairRates::default();
            accumulate_pair(&pi, &pj, pp, &mut ri);
            assert!(ri.du >= 0.0, "cold particle cooled: du = {}", ri.du);
        }
    }

    /// Magnitudes of the five summed rate terms of the pair `a`, `b` under `pp` as if the
    /// pair sat at the peak of the kernel gradient: each term is proportional to
    /// `grad_factor`, whose f32 error is a few ulps of its peak `3/(pi h^5)` (the
    /// cancellation in `(2 - q)^2` near the edge). The energy's magnitude adds the
    /// conductivity's share to the rest, since the two can cancel.
    fn lifted(a: &PairParticle, b: &PairParticle, pp: PairParams) -> [f64; 5] {
        let (mut one, mut plain) = (PairRates::default(), PairRates::default());
        accumulate_pair(a, b, pp, &mut one);
        accumulate_pair(a, b, PairParams { conductivity: 0.0, ..pp }, &mut plain);
        let h = 0.5 * (a.h + b.h);
        let r = ((a.x - b.x).powi(2) + (a.y - b.y).powi(2) + (a.z - b.z).powi(2)).sqrt();
        let f = grad_factor(r, h) as f64;
        let f_peak = 3.0 / (std::f64::consts::PI * (h as f64).powi(5));
        let lift = if f != 0.0 { f_peak / f.abs() } else { 0.0 };
        let du = plain.du.abs() as f64 + (one.du as f64 - plain.du as f64).abs();
        [one.drho.abs() as f64, one.ax.abs() as f64, one.ay.abs() as f64, one.az.abs() as f64, du].map(|v| v * lift)
    }

    fn assert_rates_close(got: [f32; 6], want: &PairRates, scale: [f64; 5], what: &str) {
        let want_v = [want.drho, want.ax, want.ay, want.az, want.du];
        for k in 0..5 {
            assert!(
                (got[k] as f64 - want_v[k] as f64).abs() <= 1e-5 * scale[k].max(1e-30),
                "{what} component {k}: {} vs {}",
                got[k],
                want_v[k]
            );
        }
        assert!(
            rel_diff(got[5] as f64, want.mu_max as f64, 1e-30) < 1e-5,
            "{what} mu_max: {} vs {}",
            got[5],
            want.mu_max
        );
    }

    /// The symmetric SIMD kernel against the scalar reference both ways, as the pair
    /// loop calls it (i in lanes, j broadcast): lane `k` of i's rates is
    /// `accumulate_pair(i_k, j)`, and the lane totals of j's sums give the sum over `k`
    /// of `accumulate_pair(j, i_k)`. Random masks cover the tail. Tolerance: 1e-5 of the
    /// terms' magnitudes at the kernel-gradient peak (a few f32 ulps per term, 16 terms).
    #[test]
    fn simd_matches_scalar_both_ways() {
        let mut rng = Rng::new(5);
        for trial in 0..3000 {
            let pp = trial_params(trial);
            let j: PairParticle = random_particle(&mut rng);
            let is: Vec<PairParticle> = (0..LANES).map(|_| random_particle(&mut rng)).collect();
            let n_valid = trial % (LANES + 1);
            let mut lanes = PairLanes::default();
            macro_rules! fill {
                ($($f:ident),*) => {$(
                    let mut a = [0.0f32; LANES];
                    for k in 0..LANES { a[k] = is[k].$f; }
                    // Lanes past the tail hold an interacting particle (j itself moved a
                    // little): only the mask can hide them.
                    for v in a.iter_mut().skip(n_valid) { *v = j.$f * 1.001; }
                    lanes.$f = Vf::new(a);
                )*};
            }
            fill!(x, y, z, vx, vy, vz, h, m, rho, p_rho2, c, u, balsara);
            let il = lanes.with_factors(pp);
            let jl = if trial % 2 == 0 {
                PairLanes::splat(&j).with_factors(pp)
            } else {
                // As the pair loop takes it: one lane of a vector of partners.
                let k = trial % LANES;
                let mut ps: Vec<PairParticle> = (0..LANES).map(|_| random_particle(&mut rng)).collect();
                ps[k] = j;
                lanes_of(&ps, 0.0, pp).lane(k)
            };
            let (mut si, mut sj) = (PairSums::default(), PairSums::default());
            let mask = tail_mask(n_valid);
            match (pp.symmetric_energy(), pp.extras()) {
                (true, false) => accumulate_pair_simd::<true, false>(&il, &jl, mask, pp, &mut si, &mut sj),
                (false, false) => accumulate_pair_simd::<false, false>(&il, &jl, mask, pp, &mut si, &mut sj),
                (true, true) => accumulate_pair_simd::<true, true>(&il, &jl, mask, pp, &mut si, &mut sj),
                (false, true) => accumulate_pair_simd::<false, true>(&il, &jl, mask, pp, &mut si, &mut sj),
            }
            let ri = si.rates(&il, pp);
            let lanes_of = |v: Vf| v.to_array();
            let ri = [ri.drho, ri.ax, ri.ay, ri.az, ri.du, ri.mu_max].map(lanes_of);
            let mut want_j = PairRates::default();
            let mut scale_j = [0.0f64; 5];
            for (k, i) in is.iter().enumerate() {
                let mut want_i = PairRates::default();
                if k < n_valid {
                    accumulate_pair(i, &j, pp, &mut want_i);
                    scale_j.iter_mut().zip(lifted(&j, i, pp)).for_each(|(s, v)| *s += v);
                    accumulate_pair(&j, i, pp, &mut want_j);
                }
                let got = std::array::from_fn(|f| ri[f][k]);
                assert_rates_close(got, &want_i, lifted(i, &j, pp), &format!("trial {trial} lane {k} (i side)"));
            }
            let rj = sj.rates_of_one(j.rho, j.p_rho2, pp);
            let got = [rj.drho, rj.ax, rj.ay, rj.az, rj.du, rj.mu_max];
            assert_rates_close(got, &want_j, scale_j, &format!("trial {trial} (j side)"));
        }
    }

    /// Random particles in lanes, moved by `dx` along x, with their factors.
    fn random_lanes(rng: &mut Rng, pp: PairParams, dx: f32) -> PairLanes {
        let ps: Vec<PairParticle> = (0..LANES).map(|_| random_particle(rng)).collect();
        lanes_of(&ps, dx, pp)
    }

    /// The particles `ps` in lanes, moved by `dx` along x, with their factors.
    fn lanes_of(ps: &[PairParticle], dx: f32, pp: PairParams) -> PairLanes {
        let f = |g: fn(&PairParticle) -> f32| Vf::new(std::array::from_fn(|k| g(&ps[k])));
        PairLanes {
            x: f(|p| p.x) + Vf::splat(dx),
            y: f(|p| p.y),
            z: f(|p| p.z),
            vx: f(|p| p.vx),
            vy: f(|p| p.vy),
            vz: f(|p| p.vz),
            h: f(|p| p.h),
            m: f(|p| p.m),
            rho: f(|p| p.rho),
            p_rho2: f(|p| p.p_rho2),
            c: f(|p| p.c),
            u: f(|p| p.u),
            balsara: f(|p| p.balsara),
            ..Default::default()
        }
        .with_factors(pp)
    }

    /// A lane of a vector of partners with its factors is, bit for bit, that partner
    /// broadcast and given its factors in every lane.
    #[test]
    fn a_lane_of_partners_is_the_broadcast_partner() {
        fn bits(l: &PairLanes) -> Vec<[u32; LANES]> {
            [l.x, l.y, l.z, l.vx, l.vy, l.vz, l.h, l.m, l.rho, l.p_rho2, l.c, l.g, l.pw, l.u, l.balsara]
                .map(|v| v.to_array().map(f32::to_bits))
                .to_vec()
        }
        let mut rng = Rng::new(8);
        for trial in 0..200 {
            let pp = trial_params(trial);
            let ps: Vec<PairParticle> = (0..LANES).map(|_| random_particle(&mut rng)).collect();
            let partners = lanes_of(&ps, 0.0, pp);
            for (k, p) in ps.iter().enumerate() {
                assert_eq!(bits(&partners.lane(k)), bits(&PairLanes::splat(p).with_factors(pp)), "lane {k}");
            }
        }
    }

    /// Two i-vectors evaluated together give the bits of two calls in turn, also where
    /// one of them has no lane in the support (evaluated anyway: it must add exactly
    /// nothing), on sums that already hold a pair.
    #[test]
    fn pairs_of_two_are_the_bits_of_two_calls() {
        fn bits(s: &PairSums) -> [[u32; LANES]; 7] {
            [s.g, s.m, s.u, s.ax, s.ay, s.az, s.mu_max].map(|v| v.to_array().map(f32::to_bits))
        }
        fn check<const S: bool, const E: bool>(
            rng: &mut Rng,
            pp: PairParams,
            far: [f32; 2],
            masks: [Vf; 2],
        ) -> [bool; 2] {
            let j = random_lanes(rng, pp, 0.0).lane(0);
            let i = far.map(|dx| random_lanes(rng, pp, dx));
            // Sums holding one pair already, from another partner.
            let other = random_lanes(rng, pp, 0.0).lane(LANES - 1);
            let mut start = [PairSums::default(); 3];
            let [s1, s2, sj] = &mut start;
            for (k, s) in [s1, s2].into_iter().enumerate() {
                let near = PairLanes { x: i[k].x - Vf::splat(far[k]), ..i[k] };
                accumulate_pair_simd::<S, E>(&near, &other, tail_mask(LANES), pp, s, sj);
            }
            let [mut a1, mut a2, mut aj] = start;
            accumulate_pair_simd::<S, E>(&i[0], &j, masks[0], pp, &mut a1, &mut aj);
            accumulate_pair_simd::<S, E>(&i[1], &j, masks[1], pp, &mut a2, &mut aj);
            let [mut b1, mut b2, mut bj] = start;
            accumulate_pairs_simd::<S, E, 2>([&i[0], &i[1]], &j, masks, pp, [&mut b1, &mut b2], &mut bj);
            assert_eq!((bits(&a1), bits(&a2), bits(&aj)), (bits(&b1), bits(&b2), bits(&bj)));
            std::array::from_fn(|k| Support::of(&i[k], &j, masks[k]).any())
        }
        let mut rng = Rng::new(21);
        let mut one_empty = 0;
        for trial in 0..3000 {
            let pp = trial_params(trial);
            // One vector or neither 1 mm away (outside every support).
            let far = match trial % 3 {
                0 => [1e-3, 0.0],
                1 => [0.0, 1e-3],
                _ => [0.0, 0.0],
            };
            let masks = [tail_mask(trial % (LANES + 1)), tail_mask(LANES - trial % 4)];
            let inside = match (pp.symmetric_energy(), pp.extras()) {
                (true, false) => check::<true, false>(&mut rng, pp, far, masks),
                (false, false) => check::<false, false>(&mut rng, pp, far, masks),
                (true, true) => check::<true, true>(&mut rng, pp, far, masks),
                (false, true) => check::<false, true>(&mut rng, pp, far, masks),
            };
            one_empty += (inside[0] != inside[1]) as usize;
        }
        assert!(one_empty > 1000, "only {one_empty} trials with one vector out of the support");
    }
}
