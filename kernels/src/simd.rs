//! The one place the SIMD lane width is chosen.
//!
//! `f32x16` maps to one AVX-512 register when the crate is built with
//! `-C target-cpu=native` on an AVX-512 machine, and to two AVX2 registers (or arrays)
//! elsewhere; every function in this crate is written against [`Vf`] and [`LANES`] only.

/// The SIMD type of particle fields.
pub type Vf = wide::f32x16;

/// Number of `f32` lanes in [`Vf`].
pub const LANES: usize = 16;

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
}
