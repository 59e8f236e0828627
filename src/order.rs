//! Morton (Z-order) ordering of the particle store.
//!
//! Keys are computed on the bounding cube of all particles (so ejecta that fly far stay
//! inside the key grid), radix-sorted with their indices, and one permutation is
//! applied to every field through a single scratch buffer.

use crate::particles::Particles;
use ejecta_kernels::morton::{MAX_COORD, keys_from_positions};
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

/// LSD radix sort of `keys` (using the low `bits` bits) carrying `vals`; 11-bit digits.
pub fn radix_sort(
    keys: &mut Vec<u64>,
    vals: &mut Vec<u32>,
    keys_tmp: &mut Vec<u64>,
    vals_tmp: &mut Vec<u32>,
    bits: u32,
) {
    const DIGIT: u32 = 11;
    let n = keys.len();
    keys_tmp.resize(n, 0);
    vals_tmp.resize(n, 0);
    let mut shift = 0;
    while shift < bits {
        let mut count = vec![0usize; 1 << DIGIT];
        let mask = (1u64 << DIGIT) - 1;
        for &k in keys.iter() {
            count[((k >> shift) & mask) as usize] += 1;
        }
        // A digit that is the same for every key changes nothing: skip the pass.
        if count.contains(&n) {
            shift += DIGIT;
            continue;
        }
        let mut sum = 0;
        for c in count.iter_mut() {
            let t = *c;
            *c = sum;
            sum += t;
        }
        for (&k, &v) in keys.iter().zip(vals.iter()) {
            let d = ((k >> shift) & mask) as usize;
            keys_tmp[count[d]] = k;
            vals_tmp[count[d]] = v;
            count[d] += 1;
        }
        std::mem::swap(keys, keys_tmp);
        std::mem::swap(vals, vals_tmp);
        shift += DIGIT;
    }
}

impl Orderer {
    /// Sorts every field of `p` by the Morton key of its position.
    pub fn sort(&mut self, p: &mut Particles) {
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
        p.permute(&self.perm, &mut self.scratch);
    }

    /// The Morton keys of the last sort, in the store's order.
    pub fn keys(&self) -> &[u64] {
        &self.keys
    }

    /// Bytes held per particle by the sort buffers.
    pub fn bytes_per_particle() -> usize {
        2 * 8 + 3 * 4
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use ejecta_kernels::morton::{encode, quantize};

    #[test]
    fn radix_matches_std_sort() {
        let mut state = 12345u64;
        let mut keys: Vec<u64> = (0..10_000)
            .map(|_| {
                state = state.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
                state >> 1
            })
            .collect();
        let mut vals: Vec<u32> = (0..keys.len() as u32).collect();
        let mut want: Vec<(u64, u32)> = keys.iter().copied().zip(vals.iter().copied()).collect();
        want.sort(); // stable on equal keys by index, as LSD radix is
        radix_sort(&mut keys, &mut vals, &mut Vec::new(), &mut Vec::new(), 63);
        let got: Vec<(u64, u32)> = keys.into_iter().zip(vals).collect();
        assert_eq!(got, want);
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
        Orderer::default().sort(&mut p);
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
}
