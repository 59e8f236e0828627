//! How far from a mirror plane a particle needs a ghost: the reach of the particles
//! near it across the plane, cell by cell along the plane.
//!
//! A simulated particle `i` and the image `j'` of particle `j` across a plane interact
//! only if `|r_i - r_j'| < h_i + h_j`. Their distance is at least `d_i + d_j` (the
//! distances to the plane) and at least their distance along the plane, so `j` needs
//! a ghost only if `d_j < h_j + (h_i - d_i)` for a particle `i` within `2 h_max` of it
//! along the plane. Cells of `2 h_max` along the plane hold the largest `h_i - d_i` and
//! the largest `h` of their particles; the band of `j` is `h_j` plus the largest
//! `h_i - d_i` of its cell and the eight around it (the exact reach), plus a
//! [`Margin`] for the motion until the next re-sort. In the dense target the band is
//! a few `h0`; near the ejecta, whose `h` grows, it widens with them.

use crate::particles::Particles;
use rayon::prelude::*;

/// At most this many cells along each of the plane's two directions: beyond, the cells
/// grow (a wider, still correct, band).
const MAX_CELLS: usize = 256;

/// What a band adds to the exact reach: `h` times the local largest smoothing length
/// (for a particle's motion towards the plane) and `cells` rings of cells around a
/// particle's own (1 is exact; more covers the motion of the large-`h` particles whose
/// reach widens the band, across cells along the plane).
#[derive(Clone, Copy, Debug)]
pub(super) struct Margin {
    pub h: f32,
    pub cells: usize,
}

/// The cells along one plane.
pub(super) struct GhostBand {
    axis: usize,
    cell: f32,
    origin: [f32; 2],
    dims: [usize; 2],
    /// Per cell: the largest `h_i - d_i` of the simulated particles of the cell and the
    /// margin's rings around it, plus the margin's `h` times their largest `h` (m;
    /// `-inf` where none).
    top: Vec<f32>,
}

/// The coordinates along the plane normal to `axis` (0: x = 0, 1: y = 0), and the
/// distance to it.
#[inline(always)]
fn split(p: &Particles, k: usize, axis: usize) -> ([f32; 2], f32) {
    if axis == 0 { ([p.y[k], p.z[k]], p.x[k]) } else { ([p.x[k], p.z[k]], p.y[k]) }
}

impl GhostBand {
    /// The cells of the plane normal to `axis` for the simulated particles of `p` (ids
    /// below `n_real`), `2 h_max` wide, with a margin of `margin`.
    pub(super) fn new(p: &Particles, n_real: u32, axis: usize, h_max: f32, margin: Margin) -> Self {
        let real = |k: &usize| p.id[*k] < n_real;
        let (lo, hi) = (0..p.len())
            .into_par_iter()
            .with_min_len(1 << 14)
            .filter(real)
            .map(|k| split(p, k, axis).0)
            .fold_with(([f32::INFINITY; 2], [f32::NEG_INFINITY; 2]), |(lo, hi), c| {
                ([lo[0].min(c[0]), lo[1].min(c[1])], [hi[0].max(c[0]), hi[1].max(c[1])])
            })
            .reduce(
                || ([f32::INFINITY; 2], [f32::NEG_INFINITY; 2]),
                |a, b| ([a.0[0].min(b.0[0]), a.0[1].min(b.0[1])], [a.1[0].max(b.1[0]), a.1[1].max(b.1[1])]),
            );
        let extent = (hi[0] - lo[0]).max(hi[1] - lo[1]).max(0.0);
        let cell = (2.0 * h_max).max(extent / MAX_CELLS as f32).max(f32::MIN_POSITIVE);
        let dims = [0, 1].map(|d| (((hi[d] - lo[d]).max(0.0) / cell) as usize + 1).min(MAX_CELLS + 1));
        let mut band = GhostBand { axis, cell, origin: lo, dims, top: Vec::new() };
        let cells = dims[0] * dims[1];
        let empty = || (vec![f32::NEG_INFINITY; cells], vec![0.0f32; cells]);
        // A few grids a thread: each piece of the fold makes one.
        let piece = (p.len() / (4 * rayon::current_num_threads())).max(1 << 14);
        let (reach, h) = (0..p.len())
            .into_par_iter()
            .with_min_len(piece)
            .filter(real)
            .fold(empty, |(mut r, mut h), k| {
                let (c, d) = split(p, k, axis);
                let at = band.index(band.cell_of(c));
                r[at] = r[at].max(p.h[k] - d);
                h[at] = h[at].max(p.h[k]);
                (r, h)
            })
            .reduce(empty, |(mut r, mut h), (r2, h2)| {
                r.iter_mut().zip(&r2).for_each(|(a, &b)| *a = a.max(b));
                h.iter_mut().zip(&h2).for_each(|(a, &b)| *a = a.max(b));
                (r, h)
            });
        band.top = (0..cells)
            .map(|at| {
                let [a, b] = [at / dims[1], at % dims[1]];
                let (mut r, mut hh) = (f32::NEG_INFINITY, 0.0f32);
                let n = margin.cells;
                for i in a.saturating_sub(n)..(a + n + 1).min(dims[0]) {
                    for j in b.saturating_sub(n)..(b + n + 1).min(dims[1]) {
                        r = r.max(reach[i * dims[1] + j]);
                        hh = hh.max(h[i * dims[1] + j]);
                    }
                }
                r + margin.h * hh
            })
            .collect();
        band
    }

    /// The cell of in-plane coordinates `c`, clamped to the grid.
    #[inline(always)]
    fn cell_of(&self, c: [f32; 2]) -> [usize; 2] {
        [0, 1].map(|d| (((c[d] - self.origin[d]) / self.cell).max(0.0) as usize).min(self.dims[d] - 1))
    }

    #[inline(always)]
    fn index(&self, c: [usize; 2]) -> usize {
        c[0] * self.dims[1] + c[1]
    }

    /// Whether particle `k` of `p` is off the plane on the kept side and within its band.
    #[inline(always)]
    pub(super) fn within(&self, p: &Particles, k: usize) -> bool {
        let (c, d) = split(p, k, self.axis);
        d > 0.0 && d < p.h[k] + self.top[self.index(self.cell_of(c))]
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Along the plane y = 0: a row of small-h particles near x = 0 and, 10 m along x,
    /// a large-h particle on the plane. The band is the exact reach without a skin, and
    /// narrow in the small-h row, wide beside the large particle.
    #[test]
    fn the_band_follows_the_local_smoothing_lengths() {
        let mut p = Particles::zeroed(6);
        let sites = [
            (0.0f32, 0.0f32, 0.1f32),
            (0.0, 0.25, 0.1),
            (0.0, 0.45, 0.1),
            (10.0, 0.0, 1.0),
            (10.0, 1.5, 0.1),
            (10.0, 2.5, 0.1),
        ];
        for (k, (x, y, h)) in sites.into_iter().enumerate() {
            (p.x[k], p.y[k], p.h[k], p.id[k]) = (x, y, h, k as u32);
        }
        let bands = [0.0, 1.0].map(|h| GhostBand::new(&p, 6, 1, 1.0, Margin { h, cells: 1 }));
        let within = |k: usize, skin: f32| bands[skin as usize].within(&p, k);
        // Particle 1 and the image of particle 0's neighbour: 0.25 + 0 >= 0.1 + 0.1.
        assert_eq!([within(1, 0.0), within(1, 1.0), within(2, 1.0)], [false, true, false]);
        // Beside the large particle: 1.5 >= 1.0 + 0.1 apart from its image, but within
        // the skin of one large h; 2.5 beyond.
        assert_eq!([within(4, 0.0), within(4, 1.0), within(5, 1.0)], [false, true, false]);
        assert!(!within(0, 1.0) && !within(3, 1.0), "a particle on the plane has no ghost");
    }

    /// A second ring of cells: 4.5 m along the plane from a large-h particle on it
    /// (cells of 2 m from it: it is in cell 0, the small particle in cell 2), a small
    /// particle 0.5 m from the plane is beyond the exact band (cells 1-3) and within the
    /// band of two rings (cells 0-4), which takes the large particle's reach.
    #[test]
    fn a_second_ring_reaches_the_large_particle_two_cells_away() {
        let mut p = Particles::zeroed(2);
        for (k, (x, y, h)) in [(10.0f32, 0.0f32, 1.0f32), (14.5, 0.5, 0.1)].into_iter().enumerate() {
            (p.x[k], p.y[k], p.h[k], p.id[k]) = (x, y, h, k as u32);
        }
        let within = |cells: usize| GhostBand::new(&p, 2, 1, 1.0, Margin { h: 0.0, cells }).within(&p, 1);
        assert_eq!([within(1), within(2)], [false, true]);
    }
}
