//! Morton (Z-order) ordering of the particle store.
//!
//! Keys are computed on the bounding cube of all particles (so ejecta that fly far stay
//! inside the key grid), radix-sorted with their indices, and one permutation is
//! applied to every field through a single scratch buffer.

use crate::neighbours::{BlockPairs, split_at_starts};
use crate::particles::Particles;
use ejecta_kernels::morton::{MAX_COORD, keys_from_positions};
use ejecta_kernels::simd::LANES;
use rayon::prelude::*;

/// Reusable buffers for re-sorting.
#[derive(Default, Debug)]
pub struct Orderer {
    keys: Vec<u64>,
    keys_tmp: Vec<u64>,
    perm: Vec<u32>,
    perm_tmp: Vec<u32>,
    scratch: Vec<u32>,
}

/// Bounding box `(lo, hi)` of the positions.
pub fn bounding_box(x: &[f32], y: &[f32], z: &[f32]) -> ([f32; 3], [f32; 3]) {
    let axis = |s: &[f32]| {
        s.par_iter()
            .fold(|| (f32::MAX, f32::MIN), |(lo, hi), &v| (lo.min(v), hi.max(v)))
            .reduce(|| (f32::MAX, f32::MIN), |a, b| (a.0.min(b.0), a.1.max(b.1)))
    };
    let (bx, by, bz) = (axis(x), axis(y), axis(z));
    ([bx.0, by.0, bz.0], [bx.1, by.1, bz.1])
}

/// LSD radix sort of `keys` (using the low `bits` bits) carrying `vals`; 11-bit digits,
/// in parallel: each pass counts digits per part of the input (rayon), and each part
/// scatters into its own runs of the output, laid out digit by digit and within a digit
/// part by part, so the sort is stable and its result does not depend on the number of
/// parts. A digit that is the same for every key is skipped.
pub fn radix_sort(
    keys: &mut Vec<u64>,
    vals: &mut Vec<u32>,
    keys_tmp: &mut Vec<u64>,
    vals_tmp: &mut Vec<u32>,
    bits: u32,
) {
    const DIGIT: u32 = 11;
    const RADIX: usize = 1 << DIGIT;
    let n = keys.len();
    keys_tmp.resize(n, 0);
    vals_tmp.resize(n, 0);
    // One part per thread (each scattering into 2048 runs; more parts only add write
    // streams), of at least 64k keys, so that counting a part outweighs splitting the
    // output. On one thread this is the serial sort.
    let part = n.div_ceil(rayon::current_num_threads()).max(1 << 16);
    let mask = (RADIX - 1) as u64;
    let mut shift = 0;
    while shift < bits {
        let digit = |k: u64| ((k >> shift) & mask) as usize;
        let counts: Vec<Vec<usize>> = keys
            .par_chunks(part)
            .map(|c| {
                let mut count = vec![0usize; RADIX];
                c.iter().for_each(|&k| count[digit(k)] += 1);
                count
            })
            .collect();
        if (0..RADIX).any(|d| counts.iter().map(|c| c[d]).sum::<usize>() == n) {
            shift += DIGIT;
            continue;
        }
        // Output runs: digit-major, part-minor; `runs[p][d]` is part p's run of digit d.
        let mut runs: Vec<Vec<(&mut [u64], &mut [u32])>> = (0..counts.len()).map(|_| Vec::new()).collect();
        let (mut kt, mut vt) = (&mut keys_tmp[..], &mut vals_tmp[..]);
        for d in 0..RADIX {
            for (p, count) in counts.iter().enumerate() {
                let (k, krest) = std::mem::take(&mut kt).split_at_mut(count[d]);
                let (v, vrest) = std::mem::take(&mut vt).split_at_mut(count[d]);
                runs[p].push((k, v));
                (kt, vt) = (krest, vrest);
            }
        }
        keys.par_chunks(part).zip(vals.par_chunks(part)).zip(runs).for_each(|((ks, vs), mut runs)| {
            let mut at = vec![0usize; RADIX];
            for (&k, &v) in ks.iter().zip(vs) {
                let d = digit(k);
                let (rk, rv) = &mut runs[d];
                rk[at[d]] = k;
                rv[at[d]] = v;
                at[d] += 1;
            }
        });
        std::mem::swap(keys, keys_tmp);
        std::mem::swap(vals, vals_tmp);
        shift += DIGIT;
    }
}

impl Orderer {
    /// Sorts every field of `p` by Morton key, partitions `blocks` on the sorted keys
    /// ([`BlockPairs::partition`], at most `block_size` particles each), and within each
    /// block orders the particles so that every run of [`LANES`] is a compact cluster
    /// ([`compact_lanes`]); one permutation moves all fields.
    pub fn sort_in_blocks(&mut self, p: &mut Particles, blocks: &mut BlockPairs, block_size: usize) {
        self.sort_keys(p);
        blocks.partition(&self.keys, block_size);
        split_at_starts(&mut self.perm, &blocks.starts)
            .into_par_iter()
            .for_each(|block| compact_lanes(block, [&p.x, &p.y, &p.z]));
        p.permute(&self.perm, &mut self.scratch);
    }

    /// Morton keys of `p` sorted, with the permutation that sorts them.
    fn sort_keys(&mut self, p: &Particles) {
        let n = p.len();
        let (lo, hi) = bounding_box(&p.x, &p.y, &p.z);
        let side = (0..3).map(|k| hi[k] - lo[k]).fold(0.0f32, f32::max).max(f32::MIN_POSITIVE);
        let inv_cell = MAX_COORD as f32 / side;
        self.keys.resize(n, 0);
        let chunk = 4096;
        self.keys.par_chunks_mut(chunk).enumerate().for_each(|(c, keys)| {
            let s = c * chunk;
            let e = s + keys.len();
            keys_from_positions(&p.x[s..e], &p.y[s..e], &p.z[s..e], lo, inv_cell, keys);
        });
        self.perm.clear();
        self.perm.extend(0..n as u32);
        radix_sort(&mut self.keys, &mut self.perm, &mut self.keys_tmp, &mut self.perm_tmp, 63);
    }

    /// Frees the sort buffers: a sort allocates them in the place of the store's step
    /// scratch ([`Particles::release_step_scratch`]), so that a run holds one or the
    /// other, never both.
    pub fn release(&mut self) {
        *self = Orderer::default();
    }

    /// Bytes per particle of the sort buffers while a sort runs.
    pub fn bytes_per_particle() -> usize {
        2 * 8 + 3 * 4
    }
}

/// Reorders the particle indices `idx` of one block so that each run of [`LANES`]
/// (the i-vectors of the pair loop) is a compact cluster: recursive median splits on
/// the longest axis of the bounding box, cut at multiples of [`LANES`]. Consecutive
/// Morton keys straddle the octree sub-cells of a block that is not a multiple of
/// [`LANES`] and make elongated vectors: at n_imp = 1e4 their boxes measured
/// 3.2 x 2.4 x 1.7 spacings against about 1.5 for a compact cluster of 16.
pub fn compact_lanes(idx: &mut [u32], pos: [&[f32]; 3]) {
    if idx.len() <= LANES {
        return;
    }
    let mut lo = [f32::MAX; 3];
    let mut hi = [f32::MIN; 3];
    for &k in idx.iter() {
        for a in 0..3 {
            lo[a] = lo[a].min(pos[a][k as usize]);
            hi[a] = hi[a].max(pos[a][k as usize]);
        }
    }
    let axis = (0..3).max_by(|&a, &b| (hi[a] - lo[a]).total_cmp(&(hi[b] - lo[b]))).expect("three axes");
    let cut = idx.len().div_ceil(LANES) / 2 * LANES;
    let c = pos[axis];
    idx.select_nth_unstable_by(cut, |&a, &b| c[a as usize].total_cmp(&c[b as usize]));
    let (left, right) = idx.split_at_mut(cut);
    compact_lanes(left, pos);
    compact_lanes(right, pos);
}

#[cfg(test)]
mod tests {
    use super::*;
    use ejecta_kernels::morton::{encode, quantize};

    /// Random keys against the standard stable sort: full 63-bit keys, and keys of 20
    /// bits (many equal, so stability shows), over enough keys for several parts.
    #[test]
    fn radix_matches_std_sort() {
        for (n, shift) in [(10_000, 1), (300_000, 1), (300_000, 44)] {
            let mut state = 12345u64;
            let mut keys: Vec<u64> = (0..n)
                .map(|_| {
                    state = state.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
                    state >> shift
                })
                .collect();
            let mut vals: Vec<u32> = (0..keys.len() as u32).collect();
            let mut want: Vec<(u64, u32)> = keys.iter().copied().zip(vals.iter().copied()).collect();
            want.sort(); // stable on equal keys by index, as LSD radix is
            radix_sort(&mut keys, &mut vals, &mut Vec::new(), &mut Vec::new(), 63);
            let got: Vec<(u64, u32)> = keys.into_iter().zip(vals).collect();
            assert!(got == want, "{n} keys of {} bits", 64 - shift);
        }
    }

    #[test]
    fn sort_orders_by_key_and_keeps_particles_whole() {
        let n = 5000;
        let mut p = Particles::zeroed(n);
        for k in 0..n {
            let t = k as f32 * 0.37;
            p.x[k] = (t * 1.3).sin();
            p.y[k] = (t * 0.7).cos();
            p.z[k] = (t * 0.11).sin() * 2.0;
            p.id[k] = k as u32;
            p.vx[k] = p.x[k] * 10.0; // a field tied to the position
        }
        // Blocks of at most LANES particles: no run to compact, so the store is in
        // plain key order.
        Orderer::default().sort_in_blocks(&mut p, &mut BlockPairs::default(), LANES);
        let (lo, hi) = bounding_box(&p.x, &p.y, &p.z);
        let side = (0..3).map(|k| hi[k] - lo[k]).fold(0.0f32, f32::max);
        let inv = MAX_COORD as f32 / side;
        let key =
            |k: usize| encode(quantize(p.x[k], lo[0], inv), quantize(p.y[k], lo[1], inv), quantize(p.z[k], lo[2], inv));
        for k in 1..n {
            assert!(key(k - 1) <= key(k));
            assert_eq!(p.vx[k], p.x[k] * 10.0);
        }
        let mut ids = p.id.clone();
        ids.sort();
        assert_eq!(ids, (0..n as u32).collect::<Vec<_>>());
    }

    #[test]
    fn compact_lanes_makes_compact_runs_of_a_shuffled_grid() {
        // A 4 x 4 x 8 grid in a scrambled order: every run of 16 must come out as a
        // 2 x 2 x 4 or 2 x 4 x 2 (or 4 x 2 x 2) brick, extents summing to 5 spacings;
        // every run of 8 as a 2 x 2 x 2 cube, extents summing to 3.
        let n = 128usize;
        let site = |k: usize| [(k % 4) as f32, (k / 4 % 4) as f32, (k / 16) as f32];
        let (mut x, mut y, mut z) = (vec![0.0; n], vec![0.0; n], vec![0.0; n]);
        for k in 0..n {
            let s = site((k * 37 + 11) % n);
            (x[k], y[k], z[k]) = (s[0], s[1], s[2]);
        }
        let mut idx: Vec<u32> = (0..n as u32).collect();
        compact_lanes(&mut idx, [&x, &y, &z]);
        let mut sorted = idx.clone();
        sorted.sort();
        assert_eq!(sorted, (0..n as u32).collect::<Vec<_>>(), "not a permutation");
        for run in idx.chunks(LANES) {
            let ext: f32 = [&x, &y, &z]
                .iter()
                .map(|c| {
                    let v = run.iter().map(|&k| c[k as usize]);
                    v.clone().fold(f32::MIN, f32::max) - v.fold(f32::MAX, f32::min)
                })
                .sum();
            assert_eq!(ext, if LANES == 16 { 5.0 } else { 3.0 }, "run {run:?}");
        }
    }
}
