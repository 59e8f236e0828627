//! Neighbour search without per-particle lists.
//!
//! Blocks are the leaves of the octree implied by the sorted Morton keys: maximal runs of
//! at most `B` particles sharing a key prefix, so each block is a compact cell (fixed
//! runs of `B` straddle jumps of the Z curve and make boxes ~3x larger: measured lane
//! efficiency 4% against 9%+ with cells). The partition is made at each re-sort; every
//! block's bounding box and largest `h` are recomputed each step from the positions. A
//! block pair list (CSR) gives, for each block `I`, every block `J >= I` whose box lies
//! within `hmax_I + hmax_J + s_I + s_J` of its own: the largest `2 h_ij = h_i + h_j`
//! any of their pairs can have, widened by skins `s` that cover a few steps of the
//! blocks' motion, so no pair within reach is missed until a block outgrows its skin;
//! the list is then rebuilt (a Verlet list of blocks). The pairs are found by a dual
//! descent of a binary tree of merged boxes built over the blocks in Morton order: a
//! node pair out of reach is dropped with everything under it, so the search is about
//! linear in the blocks (a descent per block from the root cost 12 ms a step at
//! n_imp = 1e4) and follows the particles wherever they fly (no fixed grid).

use ejecta_kernels::simd::{LANES, Vf, load, max_lane, min_lane, tail_mask};
use rayon::prelude::*;

/// Largest supported block, in SIMD vectors of i-particles: 256 particles at either
/// lane width.
pub const MAX_BLOCK_VECTORS: usize = 256 / LANES;

/// A box of the block tree: a block's, or the merged boxes under a node. Its `hmax` is
/// the largest `h` under it (in the tree, plus the block's skin).
type Node = VectorBox;

impl Node {
    fn merge(a: &Node, b: &Node) -> Node {
        Node {
            lo: [a.lo[0].min(b.lo[0]), a.lo[1].min(b.lo[1]), a.lo[2].min(b.lo[2])],
            hi: [a.hi[0].max(b.hi[0]), a.hi[1].max(b.hi[1]), a.hi[2].max(b.hi[2])],
            hmax: a.hmax.max(b.hmax),
        }
    }

    /// Squared distance between two boxes (0 if they overlap).
    fn dist2(&self, o: &Node) -> f32 {
        let mut d2 = 0.0;
        for k in 0..3 {
            let gap = (o.lo[k] - self.hi[k]).max(self.lo[k] - o.hi[k]).max(0.0);
            d2 += gap * gap;
        }
        d2
    }

    /// Whether some particle of `o` can reach one of this box's: their boxes lie within
    /// the sum of their `hmax`.
    pub fn reaches_box(&self, o: &Node) -> bool {
        let reach = self.hmax + o.hmax;
        self.dist2(o) < reach * reach
    }

    /// How far this block has outgrown its state at `built`: the distance its box
    /// reaches out of the box then, plus the growth of its largest `h`. While every
    /// block's is within its skin `s`, an unlisted pair of blocks `A`, `B` (boxes then
    /// at least `hmax_A + hmax_B + s_A + s_B` apart) has boxes now at least
    /// `hmax_A + hmax_B + s_A + s_B - g_A - g_B` apart (`g` the box growth), which is at
    /// least the largest `h_i + h_j` of their particles now: no pair within reach is
    /// missed.
    fn outgrown(&self, built: &Node) -> f32 {
        let mut d2 = 0.0;
        for k in 0..3 {
            let out = (built.lo[k] - self.lo[k]).max(self.hi[k] - built.hi[k]).max(0.0);
            d2 += out * out;
        }
        d2.sqrt() + (self.hmax - built.hmax).max(0.0)
    }
}

/// Bounding box and largest `h` of one vector of a block: up to [`LANES`] consecutive
/// particles from the block's start on (the pair loop's i-vectors and partner groups).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct VectorBox {
    /// Lower corner (m).
    pub lo: [f32; 3],
    /// Upper corner (m).
    pub hi: [f32; 3],
    /// Largest `h` (m).
    pub hmax: f32,
}

impl VectorBox {
    /// The box of the particles `s..e` (`s < e <= s + LANES`) of the fields
    /// `[x, y, z, h]`, in lanes: the lanes past `e` repeat particle `s`.
    pub fn of(f: [&[f32]; 4], s: usize, e: usize) -> Self {
        let valid = tail_mask(e - s);
        let [x, y, z, h] = f.map(|f| valid.select(load(f, s, 0.0), Vf::splat(f[s])));
        VectorBox {
            lo: [min_lane(x), min_lane(y), min_lane(z)],
            hi: [max_lane(x), max_lane(y), max_lane(z)],
            hmax: max_lane(h),
        }
    }

    /// The union of `boxes` (at least one), with their largest `hmax`.
    pub fn union(boxes: &[VectorBox]) -> VectorBox {
        boxes[1..].iter().fold(boxes[0], |u, b| Node::merge(&u, b))
    }

    /// Lanes whose particle lies within `hmax + h_j` of the box: those that can reach
    /// one of the vector's particles.
    #[inline]
    pub fn reaches(&self, x: Vf, y: Vf, z: Vf, h: Vf) -> Vf {
        let gap = |v: Vf, a: usize| (Vf::splat(self.lo[a]) - v).fast_max(v - Vf::splat(self.hi[a])).fast_max(Vf::ZERO);
        let (gx, gy, gz) = (gap(x, 0), gap(y, 1), gap(z, 2));
        let reach = Vf::splat(self.hmax) + h;
        (gx * gx + gy * gy + gz * gz).simd_lt(reach * reach)
    }
}

/// What a pair list is built to outlast: the particles' velocities, over `horizon`
/// (s). A block's skin is `horizon` times its fastest particle's speed plus
/// [`H_SKIN`] of its largest `h`.
#[derive(Clone, Copy)]
pub struct Motion<'a> {
    /// Velocity components per particle (m/s).
    pub v: [&'a [f32]; 3],
    /// Time (s).
    pub horizon: f32,
}

/// The share of a block's largest `h` added to its skin, for the growth of `h` in
/// expanding material (and a list that outlasts a few steps of particles at rest).
const H_SKIN: f32 = 0.02;

/// Blocks and their pair list.
#[derive(Clone, Debug, Default)]
pub struct BlockPairs {
    /// Largest block.
    pub block_size: usize,
    /// Number of particles.
    pub n: usize,
    /// First particle of each block, plus `n` at the end.
    pub starts: Vec<u32>,
    /// CSR offsets into [`BlockPairs::list`], one per block plus one.
    pub offsets: Vec<u32>,
    /// Neighbour block indices.
    pub list: Vec<u32>,
    levels: Vec<Vec<Node>>,
    /// The blocks' boxes and largest `h` when the list was built.
    built: Vec<Node>,
    /// The blocks' skins (m): the list holds every pair of blocks within their
    /// reach plus both skins, so it stays complete while no block has outgrown
    /// its box by more than its skin ([`Node::outgrown`]).
    skins: Vec<f32>,
    /// The boxes of every block's vectors, in block order, made with the blocks'
    /// boxes at each update (one sweep of the positions for both).
    vectors: Vec<VectorBox>,
    /// Index of each block's first vector box, plus the end.
    first_vector: Vec<u32>,
    /// Whether `vectors` are the boxes of the current partition (made by an update
    /// since the last [`BlockPairs::partition`]).
    boxed: bool,
    /// Lists built (for the benchmarks).
    pub builds: u64,
}

impl BlockPairs {
    /// Number of blocks.
    pub fn n_blocks(&self) -> usize {
        self.starts.len().saturating_sub(1)
    }

    /// Particle index range of block `b`.
    pub fn range(&self, b: usize) -> std::ops::Range<usize> {
        self.starts[b] as usize..self.starts[b + 1] as usize
    }

    /// Partitions particles with sorted Morton `keys` into octree cells of at most
    /// `block_size` particles.
    pub fn partition(&mut self, keys: &[u64], block_size: usize) {
        fn split(keys: &[u64], s: usize, e: usize, level: u32, cap: usize, out: &mut Vec<u32>) {
            if e - s <= cap {
                out.push(s as u32);
                return;
            }
            if level == 0 {
                // Identical keys: chunk them.
                out.extend((s..e).step_by(cap).map(|k| k as u32));
                return;
            }
            let shift = 3 * (level - 1);
            let mut a = s;
            for child in 0..8u64 {
                let b = a + keys[a..e].partition_point(|&k| (k >> shift) & 7 <= child);
                if b > a {
                    split(keys, a, b, level - 1, cap, out);
                }
                a = b;
            }
        }
        self.block_size = block_size;
        self.n = keys.len();
        self.starts.clear();
        // The list belongs to the old partition.
        self.offsets.clear();
        self.list.clear();
        if self.n > 0 {
            split(keys, 0, self.n, ejecta_kernels::morton::BITS_PER_AXIS, block_size, &mut self.starts);
        }
        self.starts.push(self.n as u32);
        self.boxed = false;
        self.first_vector.clear();
        self.first_vector.push(0);
        for w in self.starts.windows(2) {
            let last = self.first_vector[self.first_vector.len() - 1];
            self.first_vector.push(last + (w[1] - w[0]).div_ceil(LANES as u32));
        }
    }

    /// Whether the pair list belongs to the current partition (it is dropped by
    /// [`BlockPairs::partition`] until the next build).
    pub fn has_list(&self) -> bool {
        self.n_blocks() > 0 && self.offsets.len() == self.n_blocks() + 1
    }

    /// The boxes of block `b`'s vectors at the last update.
    pub fn vector_boxes(&self, b: usize) -> &[VectorBox] {
        &self.vectors[self.first_vector[b] as usize..self.first_vector[b + 1] as usize]
    }

    /// Whether the vector boxes belong to the current partition of `n` particles: an
    /// update has made them since the last [`BlockPairs::partition`]. They hold the
    /// positions of that update.
    pub fn has_boxes(&self, n: usize) -> bool {
        self.boxed && self.n == n
    }

    /// Bytes of the pair list and the vector boxes.
    pub fn bytes(&self) -> usize {
        (self.list.capacity() + self.offsets.capacity() + self.first_vector.capacity()) * 4
            + self.vectors.capacity() * std::mem::size_of::<VectorBox>()
    }

    /// Each listed block pair `(a, b)` once, with the product of the block sizes: a
    /// rough measure of the work of its pair loop.
    pub fn pair_weights(&self) -> impl Iterator<Item = (usize, usize, f64)> + '_ {
        (0..self.n_blocks()).flat_map(move |a| {
            let na = self.range(a).len() as f64;
            self.neighbours(a).iter().map(move |&b| (a, b as usize, na * self.range(b as usize).len() as f64))
        })
    }

    /// The neighbour blocks of block `b` from `b` on (`b` itself first): each block
    /// pair is listed once, under its first block, as the symmetric pair loop takes it.
    pub fn neighbours(&self, b: usize) -> &[u32] {
        &self.list[self.offsets[b] as usize..self.offsets[b + 1] as usize]
    }

    /// Brings the pair list up to the current positions, on the partition of the last
    /// [`BlockPairs::partition`]: the blocks' boxes are recomputed, and the list is
    /// kept while it still holds every pair within reach (no block has outgrown its
    /// skin), else rebuilt with new skins for `motion`. Returns whether it was rebuilt.
    /// Runs in parallel (rayon) over blocks.
    pub fn update(&mut self, x: &[f32], y: &[f32], z: &[f32], h: &[f32], motion: Motion) -> bool {
        let leaves = self.leaves(x, y, z, h);
        let holds = self.has_list()
            && (0..leaves.len()).into_par_iter().all(|b| leaves[b].outgrown(&self.built[b]) <= self.skins[b]);
        if !holds {
            self.rebuild(leaves, motion);
        }
        !holds
    }

    /// [`BlockPairs::update`] that always builds a new list.
    pub fn rebuild_list(&mut self, x: &[f32], y: &[f32], z: &[f32], h: &[f32], motion: Motion) {
        let leaves = self.leaves(x, y, z, h);
        self.rebuild(leaves, motion);
    }

    /// The blocks' current boxes and largest `h`, merged from their vectors' boxes,
    /// which are kept ([`BlockPairs::vector_boxes`]).
    fn leaves(&mut self, x: &[f32], y: &[f32], z: &[f32], h: &[f32]) -> Vec<Node> {
        assert_eq!(self.n, x.len(), "partition() must follow a change of particle count");
        let nv = self.first_vector.last().map_or(0, |&n| n as usize);
        self.vectors.resize(nv, VectorBox::default());
        self.boxed = true;
        let starts = &self.starts;
        split_at_starts(&mut self.vectors, &self.first_vector).into_par_iter().enumerate().for_each(|(b, out)| {
            let (start, end) = (starts[b] as usize, starts[b + 1] as usize);
            for (v, o) in out.iter_mut().enumerate() {
                let s = start + v * LANES;
                *o = VectorBox::of([x, y, z, h], s, end.min(s + LANES));
            }
        });
        (0..self.n_blocks()).into_par_iter().map(|b| VectorBox::union(self.vector_boxes(b))).collect()
    }

    /// A new list from the blocks' current boxes `leaves`, with skins for `motion`.
    fn rebuild(&mut self, leaves: Vec<Node>, motion: Motion) {
        let nb = leaves.len();
        let [vx, vy, vz] = motion.v;
        self.skins = (0..nb)
            .into_par_iter()
            .map(|b| {
                let v2 = self.range(b).map(|k| vx[k] * vx[k] + vy[k] * vy[k] + vz[k] * vz[k]).fold(0.0, f32::max);
                motion.horizon * v2.sqrt() + H_SKIN * leaves[b].hmax
            })
            .collect();
        self.levels.clear();
        self.levels.push(leaves.iter().zip(&self.skins).map(|(l, s)| Node { hmax: l.hmax + s, ..*l }).collect());
        self.built = leaves;
        while self.levels.last().is_some_and(|l| l.len() > 1) {
            let prev = self.levels.last().unwrap();
            let next: Vec<Node> =
                prev.chunks(2).map(|c| if c.len() == 2 { Node::merge(&c[0], &c[1]) } else { c[0] }).collect();
            self.levels.push(next);
        }
        let top = self.levels.len() - 1;
        let pairs = if nb == 0 { Vec::new() } else { self_pairs(&self.levels, top, 0) };
        // CSR by first block, each row in ascending order.
        let mut count = vec![0u32; nb + 1];
        for &(a, _) in &pairs {
            count[a as usize + 1] += 1;
        }
        for k in 0..nb {
            count[k + 1] += count[k];
        }
        self.offsets.clone_from(&count);
        self.list.clear();
        self.list.resize(pairs.len(), 0);
        for &(a, b) in &pairs {
            self.list[count[a as usize] as usize] = b;
            count[a as usize] += 1;
        }
        for a in 0..nb {
            let (s, e) = (self.offsets[a] as usize, self.offsets[a + 1] as usize);
            self.list[s..e].sort_unstable();
        }
        self.builds += 1;
    }
}

/// Levels at and above this one are split between rayon tasks (a node there spans at
/// least 2^PARALLEL_LEVEL blocks).
const PARALLEL_LEVEL: usize = 6;

/// The children of node `idx` of level `lvl` (`lvl >= 1`) that exist.
fn children(levels: &[Vec<Node>], lvl: usize, idx: usize) -> impl Iterator<Item = usize> {
    let below = levels[lvl - 1].len();
    [2 * idx, 2 * idx + 1].into_iter().filter(move |&c| c < below)
}

/// The block pairs `(a, b)`, `a <= b`, within reach under node `idx` of level `lvl`;
/// nodes at and above [`PARALLEL_LEVEL`] split their work between rayon tasks.
fn self_pairs(levels: &[Vec<Node>], lvl: usize, idx: usize) -> Vec<(u32, u32)> {
    let mut out = Vec::new();
    if lvl < PARALLEL_LEVEL {
        self_into(levels, lvl, idx, &mut out);
        return out;
    }
    match children(levels, lvl, idx).collect::<Vec<_>>()[..] {
        [c, d] => {
            let ((x, y), z) = rayon::join(
                || rayon::join(|| self_pairs(levels, lvl - 1, c), || self_pairs(levels, lvl - 1, d)),
                || cross_pairs(levels, (lvl - 1, c), (lvl - 1, d)),
            );
            out = x;
            out.extend(y);
            out.extend(z);
        }
        [c] => out = self_pairs(levels, lvl - 1, c),
        _ => unreachable!("a node has one or two children"),
    }
    out
}

/// [`self_pairs`] on one thread, appending to `out`.
fn self_into(levels: &[Vec<Node>], lvl: usize, idx: usize, out: &mut Vec<(u32, u32)>) {
    if lvl == 0 {
        out.push((idx as u32, idx as u32));
        return;
    }
    let (c, d) = (2 * idx, 2 * idx + 1);
    self_into(levels, lvl - 1, c, out);
    if d < levels[lvl - 1].len() {
        self_into(levels, lvl - 1, d, out);
        cross_into(levels, (lvl - 1, c), (lvl - 1, d), out);
    }
}

/// The block pairs within reach between node `m` and the later node `n` ((level,
/// index) each; every block under `m` precedes every block under `n`).
fn cross_pairs(levels: &[Vec<Node>], m: (usize, usize), n: (usize, usize)) -> Vec<(u32, u32)> {
    let mut out = Vec::new();
    if m.0.max(n.0) >= PARALLEL_LEVEL && levels[m.0][m.1].reaches_box(&levels[n.0][n.1]) {
        // Split the higher node between two tasks.
        let (parts, other, split_m) = if m.0 >= n.0 { (m, n, true) } else { (n, m, false) };
        let kids: Vec<usize> = children(levels, parts.0, parts.1).collect();
        let pair = |c: usize| {
            let child = (parts.0 - 1, c);
            if split_m { cross_pairs(levels, child, other) } else { cross_pairs(levels, other, child) }
        };
        match kids[..] {
            [c] => out = pair(c),
            [c, d] => {
                let (x, y) = rayon::join(|| pair(c), || pair(d));
                out = x;
                out.extend(y);
            }
            _ => unreachable!("a node has one or two children"),
        }
    } else {
        cross_into(levels, m, n, &mut out);
    }
    out
}

/// [`cross_pairs`] on one thread, appending to `out`.
fn cross_into(levels: &[Vec<Node>], m: (usize, usize), n: (usize, usize), out: &mut Vec<(u32, u32)>) {
    if !levels[m.0][m.1].reaches_box(&levels[n.0][n.1]) {
        return;
    }
    match (m.0, n.0) {
        (0, 0) => out.push((m.1 as u32, n.1 as u32)),
        (lm, ln) if lm >= ln => {
            for c in children(levels, lm, m.1) {
                cross_into(levels, (lm - 1, c), n, out);
            }
        }
        (_, ln) => {
            for c in children(levels, ln, n.1) {
                cross_into(levels, m, (ln - 1, c), out);
            }
        }
    }
}

/// Splits `field` into the disjoint mutable slices of the runs starting at `starts`
/// (the last entry is the end).
pub fn split_at_starts<'a, T>(mut field: &'a mut [T], starts: &[u32]) -> Vec<&'a mut [T]> {
    let mut out = Vec::with_capacity(starts.len().saturating_sub(1));
    for w in starts.windows(2) {
        let (head, tail) = field.split_at_mut((w[1] - w[0]) as usize);
        out.push(head);
        field = tail;
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::order::Orderer;
    use crate::particles::Particles;
    use std::collections::BTreeSet;

    /// Every pair within `h_i + h_j` from the block lists, as (id_i, id_j) both ways.
    fn pairs_from_blocks(p: &Particles, bp: &BlockPairs) -> BTreeSet<(u32, u32)> {
        let mut s = BTreeSet::new();
        for b in 0..bp.n_blocks() {
            for i in bp.range(b) {
                for &jb in bp.neighbours(b) {
                    assert!(jb as usize >= b, "block {b} lists the earlier block {jb}");
                    for j in bp.range(jb as usize) {
                        if p.within_reach(i, j) {
                            s.insert((p.id[i], p.id[j]));
                            s.insert((p.id[j], p.id[i]));
                        }
                    }
                }
            }
        }
        s
    }

    fn brute_force(p: &Particles) -> BTreeSet<(u32, u32)> {
        let mut s = BTreeSet::new();
        for i in 0..p.len() {
            for j in 0..p.len() {
                if p.within_reach(i, j) {
                    s.insert((p.id[i], p.id[j]));
                }
            }
        }
        s
    }

    fn check(mut p: Particles, block_size: usize) {
        let mut ord = Orderer::default();
        let mut bp = BlockPairs::default();
        ord.sort_in_blocks(&mut p, &mut bp, block_size);
        assert!((0..bp.n_blocks()).all(|b| bp.range(b).len() <= block_size && !bp.range(b).is_empty()));
        let n = p.len();
        let zero = vec![0.0f32; n];
        let still = Motion { v: [&zero, &zero, &zero], horizon: 0.0 };
        assert!(bp.update(&p.x, &p.y, &p.z, &p.h, still), "a first list is built");
        let want = brute_force(&p);
        assert!(!want.is_empty());
        assert_eq!(pairs_from_blocks(&p, &bp), want);
        assert!(!bp.update(&p.x, &p.y, &p.z, &p.h, still), "nothing moved: the list is kept");
        // Move the particles by 0.3 h (as between re-sorts), beyond the skins of a
        // list built for particles at rest: it is rebuilt on the stale partition and
        // still finds every pair, because boxes follow the particles.
        let hmin = p.h.iter().copied().fold(f32::MAX, f32::min);
        let vx: Vec<f32> = (0..n).map(|k| (k as f32 * 0.7).sin()).collect();
        let vz: Vec<f32> = (0..n).map(|k| -(k as f32 * 1.3).cos()).collect();
        for k in 0..n {
            p.x[k] += 0.3 * vx[k] * p.h[k];
            p.z[k] += 0.3 * vz[k] * p.h[k];
        }
        let moving = Motion { v: [&vx, &zero, &vz], horizon: 0.5 * hmin };
        assert!(bp.update(&p.x, &p.y, &p.z, &p.h, moving), "moved beyond the skins");
        assert_eq!(pairs_from_blocks(&p, &bp), brute_force(&p));
        // Drifting for less than the horizon stays within every block's skin: the list
        // is kept, and it holds every pair within reach (the pairs have changed).
        let before = brute_force(&p);
        let drift = |p: &mut Particles, t: f32| {
            for k in 0..n {
                p.x[k] += t * vx[k];
                p.z[k] += t * vz[k];
            }
        };
        drift(&mut p, 0.9 * moving.horizon);
        let now = brute_force(&p);
        assert!(n < 100 || now != before, "the drift changes the pairs within reach");
        assert!(!bp.update(&p.x, &p.y, &p.z, &p.h, moving), "within the skins");
        assert_eq!(pairs_from_blocks(&p, &bp), now);
        // Further on, the blocks outgrow their skins and the list is rebuilt.
        drift(&mut p, 2.0 * moving.horizon);
        assert!(bp.update(&p.x, &p.y, &p.z, &p.h, moving), "beyond the skins");
        assert_eq!(pairs_from_blocks(&p, &bp), brute_force(&p));
    }

    #[test]
    fn random_particles_with_varying_h() {
        let mut state = 99u64;
        let mut rnd = || {
            state = state.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            (state >> 40) as f32 / (1u64 << 24) as f32
        };
        let n = 3000;
        let mut p = Particles::zeroed(n);
        for k in 0..n {
            // A dense clump plus a sparse halo (like ejecta), h from 0.01 to 0.1.
            let spread = if k % 5 == 0 { 4.0 } else { 1.0 };
            p.x[k] = (rnd() - 0.5) * spread;
            p.y[k] = (rnd() - 0.5) * spread;
            p.z[k] = (rnd() - 0.5) * spread;
            p.h[k] = 0.01 + 0.09 * rnd();
            p.id[k] = k as u32;
        }
        check(p.clone(), 16);
        check(p, 64);
    }

    /// A single block (the tree is one leaf) and no particles at all.
    #[test]
    fn one_block_and_none() {
        let mut p = Particles::zeroed(5);
        for k in 0..5 {
            p.x[k] = 0.1 * k as f32;
            p.h[k] = 0.1;
            p.id[k] = k as u32;
        }
        check(p, 64);
        let mut bp = BlockPairs::default();
        bp.partition(&[], 64);
        bp.update(&[], &[], &[], &[], Motion { v: [&[], &[], &[]], horizon: 0.0 });
        assert_eq!((bp.n_blocks(), bp.list.len()), (0, 0));
    }

    #[test]
    fn lattice_particles() {
        let a = 1.0f32;
        let mut p = Particles::zeroed(0);
        let mut id = 0;
        for k in 0..16 {
            for j in 0..16 {
                for i in 0..16 {
                    if (i + j + k) % 2 == 0 {
                        p.x.push(i as f32 * 0.5 * a);
                        p.y.push(j as f32 * 0.5 * a);
                        p.z.push(k as f32 * 0.5 * a);
                        // h grows along x: 0.5 to 1 lattice planes.
                        p.h.push(0.6 * a * (1.0 + i as f32 / 16.0));
                        p.id.push(id);
                        id += 1;
                    }
                }
            }
        }
        let n = p.x.len();
        let mut full = Particles::zeroed(n);
        full.x = p.x;
        full.y = p.y;
        full.z = p.z;
        full.h = p.h;
        full.id = p.id;
        check(full, 32);
    }
}
