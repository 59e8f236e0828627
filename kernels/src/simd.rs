//! The one place the SIMD lane width is chosen.
//!
//! The width follows the build's target: `f32x16`, one AVX-512 register, when the crate
//! is built for AVX-512 (`-C target-cpu=native` on an AVX-512 machine), and `f32x8`,
//! one AVX2 register, otherwise. On an AVX2 machine `f32x16` is a pair of registers, and
//! the pair kernel's state no longer fits the 16 of them: measured on a Zen 1 machine,
//! a quarter of the pair loop's time went to spills. Every function in this crate is
//! written against [`Vf`] and [`LANES`] only.
//!
//! `--cfg ejecta_lanes16` (in `RUSTFLAGS`) forces 16 lanes on any machine, so that
//! the AVX-512 build's lane logic can be tested on one without AVX-512 (slowly: the
//! horizontal sums then take the portable path).

#[cfg(any(all(target_arch = "x86_64", target_feature = "avx512f"), ejecta_lanes16))]
mod width {
    /// The SIMD type of particle fields.
    pub type Vf = wide::f32x16;
    /// Number of `f32` lanes in [`Vf`].
    pub const LANES: usize = 16;
}

#[cfg(not(any(all(target_arch = "x86_64", target_feature = "avx512f"), ejecta_lanes16)))]
mod width {
    /// The SIMD type of particle fields.
    pub type Vf = wide::f32x8;
    /// Number of `f32` lanes in [`Vf`].
    pub const LANES: usize = 8;
}

pub use width::{LANES, Vf};

/// Whether the pair kernel takes its reciprocals by one division each (true at 8
/// lanes) or all three from one division and seven multiplications (at 16). Measured:
/// on the Zen 4 AVX-512 machine the one division gained about 4% of the pair loop
/// (docs/decisions.md); on the Zen 1 AVX2 machine, whose kernel is bound by its two 128-bit
/// multiply pipes while the divider idles, three divisions gained 3-8%.
pub const SEPARATE_DIVISIONS: bool = LANES == 8;

/// Lane indices `0, 1, ..., LANES - 1` as floats, for building tail masks.
fn lane_index() -> Vf {
    let mut idx = [0.0f32; LANES];
    for (k, v) in idx.iter_mut().enumerate() {
        *v = k as f32;
    }
    Vf::new(idx)
}

/// Mask whose first `n_valid` lanes are true (all bits set) and the rest false.
#[inline]
pub fn tail_mask(n_valid: usize) -> Vf {
    lane_index().simd_lt(Vf::splat(n_valid as f32))
}

/// Loads `LANES` values of `s` starting at `start`; lanes past the end of `s` get `fill`.
#[inline]
pub fn load(s: &[f32], start: usize, fill: f32) -> Vf {
    if let Some(full) = s.get(start..start + LANES) {
        // The common case: one unaligned vector load, no copy through the stack.
        return Vf::new(full.try_into().unwrap_or([fill; LANES]));
    }
    let mut a = [fill; LANES];
    let end = s.len().min(start + LANES);
    if start < end {
        a[..end - start].copy_from_slice(&s[start..end]);
    }
    Vf::new(a)
}

/// Stores the first `min(LANES, s.len() - start)` lanes of `v` into `s[start..]`.
#[inline]
pub fn store(v: Vf, s: &mut [f32], start: usize) {
    if let Some(full) = s.get_mut(start..start + LANES) {
        full.copy_from_slice(&v.to_array());
        return;
    }
    let end = s.len().min(start + LANES);
    if start < end {
        s[start..end].copy_from_slice(&v.to_array()[..end - start]);
    }
}

/// The lane totals of eight vectors, `[v[0].reduce_add(), ..., v[7].reduce_add()]`, by a
/// transposing tree: with 16 lanes 23 permutes and adds for all eight where separate
/// reductions take about 64, with 8 lanes six horizontal adds, two permutes and an add
/// where they take about 40 (the symmetric pair loop reduces its partner sums once per
/// partner).
#[inline]
pub fn sum8(v: [Vf; 8]) -> [f32; 8] {
    #[cfg(all(target_arch = "x86_64", target_feature = "avx512f"))]
    {
        use safe_arch::{add_m512, cast_to_m512_from_m512i, cast_to_m512i_from_m512, m512, m512i, permute2_i32_m512i};
        // Adds the lanes `lo` of (a, b) to the lanes `hi` (indices 16.. pick from b).
        fn fold(a: m512, b: m512, lo: [i32; 16], hi: [i32; 16]) -> m512 {
            let (a, b) = (cast_to_m512i_from_m512(a), cast_to_m512i_from_m512(b));
            let pick = |idx: [i32; 16]| cast_to_m512_from_m512i(permute2_i32_m512i(a, m512i::from(idx), b));
            add_m512(pick(lo), pick(hi))
        }
        let m: [m512; 8] = bytemuck::cast(v);
        // 16 -> 8 lanes each: [a | b] in 8-lane halves.
        const L1: ([i32; 16], [i32; 16]) = (
            [0, 1, 2, 3, 4, 5, 6, 7, 16, 17, 18, 19, 20, 21, 22, 23],
            [8, 9, 10, 11, 12, 13, 14, 15, 24, 25, 26, 27, 28, 29, 30, 31],
        );
        let [ab, cd, ef, gh] = [(0, 1), (2, 3), (4, 5), (6, 7)].map(|(x, y)| fold(m[x], m[y], L1.0, L1.1));
        // 8 -> 4: [a | b | c | d] in 4-lane quarters.
        const L2: ([i32; 16], [i32; 16]) = (
            [0, 1, 2, 3, 8, 9, 10, 11, 16, 17, 18, 19, 24, 25, 26, 27],
            [4, 5, 6, 7, 12, 13, 14, 15, 20, 21, 22, 23, 28, 29, 30, 31],
        );
        let (abcd, efgh) = (fold(ab, cd, L2.0, L2.1), fold(ef, gh, L2.0, L2.1));
        // 4 -> 2, interleaving: [a a e e | b b f f | c c g g | d d h h].
        const L3: ([i32; 16], [i32; 16]) = (
            [0, 1, 16, 17, 4, 5, 20, 21, 8, 9, 24, 25, 12, 13, 28, 29],
            [2, 3, 18, 19, 6, 7, 22, 23, 10, 11, 26, 27, 14, 15, 30, 31],
        );
        let t = fold(abcd, efgh, L3.0, L3.1);
        // 2 -> 1: even lanes hold a, e, b, f, c, g, d, h.
        const L4: ([i32; 16], [i32; 16]) = (
            [0, 2, 4, 6, 8, 10, 12, 14, 0, 2, 4, 6, 8, 10, 12, 14],
            [1, 3, 5, 7, 9, 11, 13, 15, 1, 3, 5, 7, 9, 11, 13, 15],
        );
        let out: [f32; 16] = fold(t, t, L4.0, L4.1).into();
        [out[0], out[2], out[4], out[6], out[1], out[3], out[5], out[7]]
    }
    #[cfg(all(target_arch = "x86_64", target_feature = "avx", not(target_feature = "avx512f"), not(ejecta_lanes16)))]
    {
        use safe_arch::{add_horizontal_m256, add_m256, m256, permute2z_m256};
        // Pairs, then quads, of adjacent lanes: q0123 holds the four-lane sums of
        // v[0..4] in its 128-bit halves (low lanes 0-3, high lanes 4-7), q4567 those of v[4..8].
        let m: [m256; 8] = bytemuck::cast(v);
        let h = |a: usize| add_horizontal_m256(m[a], m[a + 1]);
        let (q0123, q4567) = (add_horizontal_m256(h(0), h(2)), add_horizontal_m256(h(4), h(6)));
        let lo = permute2z_m256::<0x20>(q0123, q4567);
        let hi = permute2z_m256::<0x31>(q0123, q4567);
        bytemuck::cast(add_m256(lo, hi))
    }
    #[cfg(any(
        not(all(target_arch = "x86_64", target_feature = "avx")),
        all(ejecta_lanes16, not(target_feature = "avx512f"))
    ))]
    {
        v.map(|x| x.reduce_add())
    }
}

/// The largest lane of `v` (a halving tree of plain maxima, which need not pass a NaN
/// on: the lanes are finite, and a NaN in a pair's terms reaches the solver's check of
/// the state after the step through the other rates of the pair).
#[inline]
pub fn max_lane(v: Vf) -> f32 {
    let [lo, hi]: [wide::f32x4; 2] = bytemuck::cast(to_f32x8(v, wide::f32x8::fast_max));
    lo.fast_max(hi).to_array().into_iter().fold(f32::MIN, f32::max)
}

/// The smallest lane of `v` (the twin of [`max_lane`]).
#[inline]
pub fn min_lane(v: Vf) -> f32 {
    let [lo, hi]: [wide::f32x4; 2] = bytemuck::cast(to_f32x8(v, wide::f32x8::fast_min));
    lo.fast_min(hi).to_array().into_iter().fold(f32::MAX, f32::min)
}

/// `v` folded to eight lanes by `op` of its halves (`v` itself where it has eight).
#[inline]
fn to_f32x8(v: Vf, op: fn(wide::f32x8, wide::f32x8) -> wide::f32x8) -> wide::f32x8 {
    let halves: [wide::f32x8; LANES / 8] = bytemuck::cast(v);
    halves.into_iter().reduce(op).expect("at least eight lanes")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn tail_mask_counts_lanes() {
        for n in 0..=LANES {
            let m = tail_mask(n).to_array();
            for (k, v) in m.iter().enumerate() {
                assert_eq!(v.to_bits() == u32::MAX, k < n, "n={n} lane={k}");
            }
        }
    }

    #[test]
    fn load_pads_and_store_clips() {
        let s: Vec<f32> = (0..5).map(|k| k as f32).collect();
        let v = load(&s, 2, -1.0).to_array();
        assert_eq!(&v[..3], &[2.0, 3.0, 4.0]);
        assert!(v[3..].iter().all(|&x| x == -1.0));
        let mut out = vec![0.0f32; 4];
        store(Vf::splat(7.0), &mut out, 1);
        assert_eq!(out, vec![0.0, 7.0, 7.0, 7.0]);
    }

    #[test]
    fn sum8_and_the_lane_extremes_match_scalar_folds() {
        let v: [Vf; 8] =
            std::array::from_fn(|k| Vf::new(std::array::from_fn(|l| ((k * LANES + l) as f32).sin() * 3.0)));
        let got = sum8(v);
        for (k, x) in v.iter().enumerate() {
            let want: f32 = x.to_array().iter().sum();
            assert!((got[k] - want).abs() <= 1e-5, "vector {k}: {} against {want}", got[k]);
            let want_max = x.to_array().iter().copied().fold(f32::MIN, f32::max);
            assert_eq!(max_lane(*x), want_max);
            let want_min = x.to_array().iter().copied().fold(f32::MAX, f32::min);
            assert_eq!(min_lane(*x), want_min);
        }
    }
}
