//! The symmetric pair loop shared by every pass over the pairs ([`for_each_pair`]):
//! blocks in tiles, i-particles in SIMD lanes, partners broadcast to the vectors
//! they reach, partner sums for later tiles exported and added in tile order.

use super::reach::{BoxLanes, ReachBits, lanes_after, ones, vectors_before};
use crate::neighbours::{BlockPairs, MAX_BLOCK_VECTORS, VectorBox, split_at_starts};
use ejecta_kernels::pair::PairLanes;
use ejecta_kernels::simd::{LANES, Vf, load, tail_mask};
use rayon::prelude::*;

/// Tiles of the symmetric pair loop for `nb` blocks: contiguous runs of blocks, each
/// worked through by one thread in a fixed order. A count set by the blocks alone (not
/// by the threads) makes every sum come out the same whatever the number of threads.
/// A tile of at least [`TILE_BLOCKS`] blocks keeps its rows for later tiles small beside
/// the particles (a tile's boundary shrinks against its volume); from 64 tiles on, more
/// would split the work no better and hold more rows.
pub(super) fn tile_count(nb: usize) -> usize {
    (nb / TILE_BLOCKS).clamp(MIN_TILES, 64).min(nb).max(1)
}

/// The fewest blocks a tile holds once there are [`MIN_TILES`] tiles. The rows take 30
/// bytes a simulated particle in 64 tiles of the n_imp = 1e4 half domain at 2.0 us
/// (5,214 blocks) and 11 in 10, where the store takes 118 (`ejecta bench`, Zen 3):
/// with 512 the mirrored 1e4 runs hold at most 139 (half) and 149 (quarter) bytes a
/// simulated particle over their 26 snapshot states, against 166 and 201 with 64 tiles,
/// at the same speed on two threads. From 32,768 blocks on (n_imp = 1e5 and above) the
/// count is 64.
const TILE_BLOCKS: usize = 512;

/// The fewest tiles, so that small cases still spread over the threads.
const MIN_TILES: usize = 4;

/// The i-vectors a partner reaches are evaluated `GROUP` at a time
/// ([`PairPass::pairs`]). On the AVX2 Zen 2 machine 2 took 0.96 of the time of one at a
/// time (pair pass at 3.8 us); 3 and 4 took 1.05 and 1.06, evaluating more vectors with
/// no lane in the support.
pub(super) const GROUP: usize = 2;

/// Particles in the largest block.
pub(super) const MAX_BLOCK: usize = MAX_BLOCK_VECTORS * LANES;

/// One symmetric pass over the pairs: what is evaluated per pair and how the sums of a
/// particle become its `N` outputs.
///
/// Particles in lanes, whether an i-vector, a vector of partners or one partner
/// broadcast from it ([`PairLanes::lane`]), are [`PairLanes`] in every pass.
pub(super) trait PairPass<const N: usize>: Sync {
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
pub(super) fn combine<const N: usize>(out: &mut [&mut [f32]; N], at: usize, vals: [&[f32]; N], max: [bool; N]) {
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
pub(super) fn for_each_pair<P: PairPass<N>, const N: usize>(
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
    let nt = tile_count(nb);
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
pub(super) fn is_active(active: Option<&[bool]>, b: usize) -> bool {
    active.is_none_or(|f| f[b])
}

/// What the pair loop keeps from pass to pass: buffers that, allocated afresh, came
/// zeroed from the system by page faults every pass.
#[derive(Default)]
pub(super) struct PairScratch {
    /// Rows of partner sums for later tiles, one buffer per tile ([`Exports::of_tile`]).
    rows: Vec<Vec<f32>>,
    /// [`PairPass::still`] of each block.
    still: Vec<Option<[f32; 3]>>,
}

impl PairScratch {
    /// Bytes held.
    pub(super) fn bytes(&self) -> usize {
        self.rows.iter().map(|r| r.capacity() * 4).sum::<usize>()
            + self.still.capacity() * std::mem::size_of::<Option<[f32; 3]>>()
    }
}

/// The pairs a pass leaves out: those without an `active` block (none without), and
/// those between two blocks with the same [`PairPass::still`].
#[derive(Clone, Copy)]
pub(super) struct Skips<'a> {
    active: Option<&'a [bool]>,
    still: &'a [Option<[f32; 3]>],
}

/// The pairs of the blocks `tile` (one tile of [`for_each_pair`]) into `out`, whose
/// slices start at particle `base`; returns what the tile owes to later tiles. With
/// `active`, only the pairs that touch an active block, and only active blocks'
/// outputs (the others are left as they are).
#[inline(never)]
pub(super) fn tile_pairs<P: PairPass<N>, const N: usize>(
    blocks: &BlockPairs,
    pass: &P,
    out: &mut [&mut [f32]; N],
    tile: std::ops::Range<usize>,
    base: usize,
    skips: Skips,
    mut exports: Exports,
) -> Exports {
    let t = Tile::<P, N> { blocks, pass, skips, tile, base };
    for b in t.tile.clone().filter(|&b| is_active(skips.active, b)) {
        let r = blocks.range(b);
        out.iter_mut().for_each(|f| f[r.start - base..r.end - base].fill(0.0));
    }
    let mut jbuf = [[0.0f32; MAX_BLOCK]; N];
    let mut ib = IBlock::<P::Sums>::default();
    for a in t.tile.clone() {
        let a_active = is_active(skips.active, a);
        if !a_active && !blocks.neighbours(a).iter().any(|&jb| is_active(skips.active, jb as usize)) {
            continue;
        }
        ib.load(pass, blocks.range(a));
        let lanes = BoxLanes::of(blocks.vector_boxes(a));
        for &jb in blocks.neighbours(a) {
            t.partner_block(a, jb as usize, &mut ib, &lanes, out, &mut jbuf, &mut exports);
        }
        if a_active {
            for (v, sums) in ib.acc.iter().take(ib.nv).enumerate() {
                let s = ib.range.start + v * LANES;
                let lanes = pass.finish_lanes(&ib.iv[v], sums).map(|x| x.to_array());
                let n = (ib.range.end - s).min(LANES);
                combine(out, s - base, lanes.each_ref().map(|l| &l[..n]), P::MAX);
            }
        }
    }
    exports
}

/// What the blocks of one tile's pass share ([`tile_pairs`]).
struct Tile<'a, P, const N: usize> {
    blocks: &'a BlockPairs,
    pass: &'a P,
    skips: Skips<'a>,
    /// The tile's blocks.
    tile: std::ops::Range<usize>,
    /// The first particle of the tile's output slices.
    base: usize,
}

/// The i-side of the block being worked: its vectors in lanes, their sums and tail
/// masks, set for the block's `nv` vectors only (clearing all [`MAX_BLOCK_VECTORS`]
/// entries per block is 6% of the pass's instructions).
struct IBlock<S> {
    range: std::ops::Range<usize>,
    nv: usize,
    iv: [PairLanes; MAX_BLOCK_VECTORS],
    acc: [S; MAX_BLOCK_VECTORS],
    masks: [Vf; MAX_BLOCK_VECTORS],
}

impl<S: Copy + Default> Default for IBlock<S> {
    fn default() -> Self {
        IBlock {
            range: 0..0,
            nv: 0,
            iv: [PairLanes::default(); MAX_BLOCK_VECTORS],
            acc: [S::default(); MAX_BLOCK_VECTORS],
            masks: [Vf::ZERO; MAX_BLOCK_VECTORS],
        }
    }
}

impl<S: Copy + Default> IBlock<S> {
    /// The particles of `range` in lanes, with zero sums.
    #[inline(always)]
    fn load<P: PairPass<N, Sums = S>, const N: usize>(&mut self, pass: &P, range: std::ops::Range<usize>) {
        self.nv = range.len().div_ceil(LANES);
        for v in 0..self.nv {
            let s = range.start + v * LANES;
            self.iv[v] = pass.lanes(s);
            self.acc[v] = S::default();
            self.masks[v] = tail_mask(range.end - s);
        }
        self.range = range;
    }
}

/// The partner block of a pair of blocks, seen from the i-block.
struct JBlock {
    range: std::ops::Range<usize>,
    /// The i-block itself: only its pairs `i < j`.
    same: bool,
    /// It takes outputs in this pass.
    active: bool,
    /// Both blocks are still alike ([`PairPass::still`]): every pair adds exactly zero
    /// and only its kernel calls are counted, as the re-sort rule's measure of the
    /// order's decay ([`super::Resort`]).
    inert: bool,
}

impl<P: PairPass<N>, const N: usize> Tile<'_, P, N> {
    /// The pairs of blocks `a` (loaded in `ib`, its vector boxes in `lanes`) and `jb`:
    /// both sides' sums, the partner's into `out` when it is in the tile, else into
    /// its rows of `exports`.
    #[inline(always)]
    #[allow(clippy::too_many_arguments)]
    fn partner_block(
        &self,
        a: usize,
        jb: usize,
        ib: &mut IBlock<P::Sums>,
        lanes: &BoxLanes,
        out: &mut [&mut [f32]; N],
        jbuf: &mut [[f32; MAX_BLOCK]; N],
        exports: &mut Exports,
    ) {
        let still = self.skips.still;
        let j = JBlock {
            range: self.blocks.range(jb),
            same: jb == a,
            active: is_active(self.skips.active, jb),
            inert: still[a].is_some() && still[a] == still[jb],
        };
        if !j.active && !is_active(self.skips.active, a) {
            return;
        }
        let jr = j.range.clone();
        if j.active && !j.inert {
            jbuf.iter_mut().for_each(|row| row[..jr.len()].fill(0.0));
        }
        let boxes = self.blocks.vector_boxes(a);
        for (js, jbox) in jr.clone().step_by(LANES).zip(self.blocks.vector_boxes(jb)) {
            // The vectors whose boxes come within reach of the partners' box: only
            // they can pass the partners' own test.
            let near = lanes.reaching(jbox);
            if near != 0 {
                self.partner_vector(ib, boxes, &j, js, near, jbuf, exports);
            }
        }
        if !j.active || j.inert {
            return;
        }
        let vals = jbuf.each_ref().map(|row| &row[..jr.len()]);
        if self.tile.contains(&jb) {
            combine(out, jr.start - self.base, vals, P::MAX);
        } else {
            let mut rows = exports.rows(jb as u32).chunks_mut(jr.len());
            let mut rows: [&mut [f32]; N] = std::array::from_fn(|_| rows.next().expect("N rows"));
            combine(&mut rows, 0, vals, P::MAX);
        }
    }

    /// The vector of partners starting at `js` against the i-vectors `near` (whose
    /// boxes `boxes` come within its reach): each partner lane that reaches a vector
    /// by [`VectorBox::reaches`] is evaluated against the vectors it reaches, its sums
    /// into `jbuf` when its block takes outputs.
    #[inline(always)]
    #[allow(clippy::too_many_arguments)]
    fn partner_vector(
        &self,
        ib: &mut IBlock<P::Sums>,
        boxes: &[VectorBox],
        j: &JBlock,
        js: usize,
        near: u32,
        jbuf: &mut [[f32; MAX_BLOCK]; N],
        exports: &mut Exports,
    ) {
        let pos = self.pass.source();
        let jmask = tail_mask(j.range.end - js);
        let (jx, jy, jz) = (load(pos.x, js, 0.0), load(pos.y, js, 0.0), load(pos.z, js, 0.0));
        let jh = load(pos.h, js, 0.0);
        let mut bits = ReachBits::default();
        let mut any = 0u32;
        for v in ones(near) {
            let m = (boxes[v].reaches(jx, jy, jz, jh) & jmask).to_bitmask();
            bits.set(v, m);
            any |= m;
        }
        if j.inert {
            // The calls the partner lanes would make: in the i-block itself, only the
            // partners `j > s` of the vector starting at `s`.
            let calls: u32 = ones(near)
                .map(|v| {
                    let s = ib.range.start + v * LANES;
                    (bits.of(v) & if j.same { lanes_after(s, js) } else { u32::MAX }).count_ones()
                })
                .sum();
            exports.calls += calls as u64;
            exports.still_calls += calls as u64;
            return;
        }
        let reached = bits.transposed(any);
        let partners = self.pass.lanes(js);
        while any != 0 {
            let k = any.trailing_zeros() as usize;
            any &= any - 1;
            let jk = js + k;
            // In the i-block itself, only the vectors that start before `jk`.
            let vs = if j.same { reached[k] & vectors_before(jk - ib.range.start) } else { reached[k] };
            let sj = self.partner_lane(ib, j.same, &partners.lane(k), jk, vs);
            exports.calls += vs.count_ones() as u64;
            // A partner block that takes no outputs (a partial pass) drops them.
            if j.active {
                for (row, x) in jbuf.iter_mut().zip(self.pass.finish_one(&partners, k, &sj)) {
                    row[jk - j.range.start] = x;
                }
            }
        }
    }

    /// Partner particle `jk` (broadcast in `jl`) against the i-vectors `vs`, `GROUP` a
    /// time in order (the same sums in the same order); returns its sums. In the
    /// i-block itself (`same`), only the lanes before `jk`.
    #[inline(always)]
    fn partner_lane(&self, ib: &mut IBlock<P::Sums>, same: bool, jl: &PairLanes, jk: usize, vs: u32) -> P::Sums {
        let start = ib.range.start;
        let masks = &ib.masks;
        let mask_of = |v: usize| if same { masks[v] & tail_mask(jk - (start + v * LANES)) } else { masks[v] };
        let mut sj = P::Sums::default();
        let mut left = vs;
        while left.count_ones() as usize >= GROUP {
            let vg: [usize; GROUP] = std::array::from_fn(|_| {
                let v = left.trailing_zeros() as usize;
                left &= left - 1;
                v
            });
            let sums = ib.acc.get_disjoint_mut(vg).expect("distinct vectors");
            self.pass.pairs(vg.map(|v| &ib.iv[v]), jl, vg.map(mask_of), sums, &mut sj);
        }
        for v in ones(left) {
            self.pass.pair(&ib.iv[v], jl, mask_of(v), &mut ib.acc[v], &mut sj);
        }
        sj
    }
}

/// The partner sums a tile owes to the blocks of later tiles: one dense run of `N`
/// rows per block, found by binary search.
pub(super) struct Exports {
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
pub(super) use pair_source;

/// Borrowed particle fields the pair loop reads.
pub(super) struct PairSource<'a> {
    pub(super) x: &'a [f32],
    pub(super) y: &'a [f32],
    pub(super) z: &'a [f32],
    pub(super) vx: &'a [f32],
    pub(super) vy: &'a [f32],
    pub(super) vz: &'a [f32],
    pub(super) h: &'a [f32],
    pub(super) m: &'a [f32],
    pub(super) rho: &'a [f32],
    pub(super) p_rho2: &'a [f32],
    pub(super) c: &'a [f32],
    /// Energies, read by the rates pass with its options only (else empty).
    pub(super) u: &'a [f32],
    /// Balsara factors, read with the switch only (else empty).
    pub(super) balsara: &'a [f32],
}

impl<'a> PairSource<'a> {
    #[cfg(test)]
    pub(super) fn of(p: &'a crate::particles::Particles) -> Self {
        pair_source!(p, &p.rho)
    }

    #[cfg(test)]
    pub(super) fn particle(&self, j: usize) -> ejecta_kernels::pair::PairParticle {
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
    pub(super) fn lanes(&self, s: usize) -> PairLanes {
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
