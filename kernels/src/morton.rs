//! Morton (Z-order) keys: 21 bits per axis interleaved into a `u64` as
//! `... z1 y1 x1 z0 y0 x0` (as in SPH-EXA's cornerstone octree).
//!
//! Positions are quantized on a cube of side `2^21` cells; particles close in space get
//! close keys, so sorting by key makes neighbour loops cache-coherent.

use wide::u64x8;

/// Bits per axis.
pub const BITS_PER_AXIS: u32 = 21;

/// Largest quantized coordinate, `2^21 - 1`.
pub const MAX_COORD: u32 = (1 << BITS_PER_AXIS) - 1;

/// Lanes of the `u64` SIMD type used for keys.
pub const KEY_LANES: usize = 8;

const MASKS: [u64; 5] =
    [0x001f_0000_0000_ffff, 0x001f_0000_ff00_00ff, 0x100f_00f0_0f00_f00f, 0x10c3_0c30_c30c_30c3, 0x1249_2492_4924_9249];

/// Spreads the low 21 bits of `v` so that bit `k` lands on bit `3k`.
#[inline]
pub fn spread_bits(v: u32) -> u64 {
    let mut x = (v & MAX_COORD) as u64;
    x = (x | (x << 32)) & MASKS[0];
    x = (x | (x << 16)) & MASKS[1];
    x = (x | (x << 8)) & MASKS[2];
    x = (x | (x << 4)) & MASKS[3];
    x = (x | (x << 2)) & MASKS[4];
    x
}

/// Inverse of [`spread_bits`].
#[inline]
pub fn compact_bits(key: u64) -> u32 {
    let mut x = key & MASKS[4];
    x = (x | (x >> 2)) & MASKS[3];
    x = (x | (x >> 4)) & MASKS[2];
    x = (x | (x >> 8)) & MASKS[1];
    x = (x | (x >> 16)) & MASKS[0];
    x = (x | (x >> 32)) & MAX_COORD as u64;
    x as u32
}

/// Key of the quantized coordinates `(ix, iy, iz)`, each in `[0, 2^21)`.
#[inline]
pub fn encode(ix: u32, iy: u32, iz: u32) -> u64 {
    spread_bits(ix) | (spread_bits(iy) << 1) | (spread_bits(iz) << 2)
}

/// Coordinates of a key.
#[inline]
pub fn decode(key: u64) -> (u32, u32, u32) {
    (compact_bits(key), compact_bits(key >> 1), compact_bits(key >> 2))
}

#[inline]
fn spread_bits_simd(v: u64x8) -> u64x8 {
    let m = |k: usize| u64x8::splat(MASKS[k]);
    let mut x = v & u64x8::splat(MAX_COORD as u64);
    x = (x | (x << 32)) & m(0);
    x = (x | (x << 16)) & m(1);
    x = (x | (x << 8)) & m(2);
    x = (x | (x << 4)) & m(3);
    x = (x | (x << 2)) & m(4);
    x
}

/// SIMD twin of [`encode`] on [`KEY_LANES`] coordinate triples.
#[inline]
pub fn encode_simd(ix: u64x8, iy: u64x8, iz: u64x8) -> u64x8 {
    spread_bits_simd(ix) | (spread_bits_simd(iy) << 1) | (spread_bits_simd(iz) << 2)
}

/// Quantizes a coordinate onto the key grid: `floor((x - lo) * inv_cell)` clamped to
/// `[0, MAX_COORD]` (NaN maps to 0).
#[inline]
pub fn quantize(x: f32, lo: f32, inv_cell: f32) -> u32 {
    let q = ((x - lo) * inv_cell).floor();
    if q >= MAX_COORD as f32 {
        MAX_COORD
    } else if q > 0.0 {
        q as u32
    } else {
        0
    }
}

/// Keys of every position: `keys[k]` for `(x[k], y[k], z[k])` on the grid with corner
/// `lo` and `inv_cell` cells per metre. SIMD over [`KEY_LANES`], tail padded.
pub fn keys_from_positions(x: &[f32], y: &[f32], z: &[f32], lo: [f32; 3], inv_cell: f32, keys: &mut [u64]) {
    let n = keys.len();
    assert!(x.len() == n && y.len() == n && z.len() == n, "position and key slices differ in length");
    for start in (0..n).step_by(KEY_LANES) {
        let end = (start + KEY_LANES).min(n);
        let mut q = [[0u64; KEY_LANES]; 3];
        for k in start..end {
            q[0][k - start] = quantize(x[k], lo[0], inv_cell) as u64;
            q[1][k - start] = quantize(y[k], lo[1], inv_cell) as u64;
            q[2][k - start] = quantize(z[k], lo[2], inv_cell) as u64;
        }
        let key = encode_simd(u64x8::new(q[0]), u64x8::new(q[1]), u64x8::new(q[2])).to_array();
        keys[start..end].copy_from_slice(&key[..end - start]);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::testutil::Rng;

    #[test]
    fn round_trip_and_order() {
        let mut rng = Rng::new(13);
        for _ in 0..10000 {
            let c = [0; 3].map(|_: i32| (rng.next_u64() as u32) & MAX_COORD);
            assert_eq!(decode(encode(c[0], c[1], c[2])), (c[0], c[1], c[2]));
        }
        assert_eq!(encode(1, 0, 0), 1);
        assert_eq!(encode(0, 1, 0), 2);
        assert_eq!(encode(0, 0, 1), 4);
        assert_eq!(encode(MAX_COORD, MAX_COORD, MAX_COORD), (1u64 << 63) - 1);
        // Z-order: the octant of the top bit dominates everything below it.
        assert!(encode(0, 0, 1 << 20) > encode(MAX_COORD, MAX_COORD, (1 << 20) - 1));
    }

    #[test]
    fn simd_matches_scalar() {
        let mut rng = Rng::new(17);
        for _ in 0..2000 {
            let mut c = [[0u64; KEY_LANES]; 3];
            for axis in c.iter_mut() {
                axis.iter_mut().for_each(|v| *v = rng.next_u64() & MAX_COORD as u64);
            }
            let k = encode_simd(u64x8::new(c[0]), u64x8::new(c[1]), u64x8::new(c[2])).to_array();
            for l in 0..KEY_LANES {
                assert_eq!(k[l], encode(c[0][l] as u32, c[1][l] as u32, c[2][l] as u32));
            }
        }
        // The slice function, including a tail shorter than the lane count.
        let n = 3 * KEY_LANES + 5;
        let xs: Vec<f32> = (0..n).map(|_| rng.uniform(-1.0, 1.0) as f32).collect();
        let ys: Vec<f32> = (0..n).map(|_| rng.uniform(-1.0, 1.0) as f32).collect();
        let zs: Vec<f32> = (0..n).map(|_| rng.uniform(-1.0, 1.0) as f32).collect();
        let mut keys = vec![0u64; n];
        let inv_cell = MAX_COORD as f32 / 2.0;
        keys_from_positions(&xs, &ys, &zs, [-1.0; 3], inv_cell, &mut keys);
        for k in 0..n {
            let want = encode(
                quantize(xs[k], -1.0, inv_cell),
                quantize(ys[k], -1.0, inv_cell),
                quantize(zs[k], -1.0, inv_cell),
            );
            assert_eq!(keys[k], want);
        }
    }

    #[test]
    fn quantize_clamps() {
        assert_eq!(quantize(-5.0, 0.0, 1.0), 0);
        assert_eq!(quantize(f32::NAN, 0.0, 1.0), 0);
        assert_eq!(quantize(1e30, 0.0, 1.0), MAX_COORD);
        assert_eq!(quantize(2.5, 0.0, 1.0), 2);
    }
}
