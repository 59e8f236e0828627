//! Which partners can reach which i-vectors of a block: the box test of a block's
//! vectors in lanes ([`BoxLanes`]) and the bit matrix of partner lanes per vector
//! ([`ReachBits`]) that the pair loop walks.

use crate::neighbours::{MAX_BLOCK_VECTORS, VectorBox};
use ejecta_kernels::simd::{LANES, Vf};

/// Lane sets of [`BoxLanes`]: one vector box per lane.
pub(super) const BOX_SETS: usize = MAX_BLOCK_VECTORS.div_ceil(LANES);

/// The boxes of up to [`LANES`] vectors (one block's), one per lane, to test a box
/// against all of them at once.
pub(super) struct BoxLanes {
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
    pub(super) fn of(boxes: &[VectorBox]) -> Self {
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
    pub(super) fn reaching(&self, w: &VectorBox) -> u32 {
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
pub(super) struct ReachBits([u8; 32]);

const _: () = assert!(MAX_BLOCK_VECTORS * LANES == 8 * 32, "one byte per vector and 8 lanes");

impl ReachBits {
    /// Vector `v` is reached by the partner lanes `m`.
    #[inline]
    pub(super) fn set(&mut self, v: usize, m: u32) {
        for g in 0..LANES / 8 {
            self.0[g * MAX_BLOCK_VECTORS + v] = (m >> (8 * g)) as u8;
        }
    }

    /// The partner lanes that reach vector `v`.
    #[inline]
    pub(super) fn of(&self, v: usize) -> u32 {
        (0..LANES / 8).fold(0, |m, g| m | (self.0[g * MAX_BLOCK_VECTORS + v] as u32) << (8 * g))
    }

    /// For each partner lane `k`, the vectors (bits) it reaches; `lanes` holds every
    /// lane that reaches one, and the others are left empty.
    #[inline]
    pub(super) fn transposed(&self, lanes: u32) -> [u32; LANES] {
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
pub(super) fn lanes_after(i: usize, js: usize) -> u32 {
    !((1u64 << (i + 1).saturating_sub(js).min(LANES)) - 1) as u32
}

/// The vectors (bits) of a block that start before its particle at offset `at`: the
/// twin of [`lanes_after`] seen from the partner.
pub(super) fn vectors_before(at: usize) -> u32 {
    ((1u64 << at.div_ceil(LANES)) - 1) as u32
}

/// The indices of the set bits of `m`, lowest first.
pub(super) fn ones(mut m: u32) -> impl Iterator<Item = usize> {
    std::iter::from_fn(move || {
        (m != 0).then(|| {
            let k = m.trailing_zeros() as usize;
            m &= m - 1;
            k
        })
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use ejecta_kernels::simd::load;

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
}
