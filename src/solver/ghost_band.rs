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
//!
//! Only the particles of the slab within [`GhostBand::depth`] of the plane take part:
//! no band reaches beyond it, and a particle beyond it has a reach `h_i - d_i` too
//! short to widen a band (its cells' largest `h`, the margin's scale, is taken over the
//! slab too: the motion the margin covers is that of the particles near the plane). The
//! check before each step then looks at the slab (14% of the 1e4 half domain's
//! particles at 2.0 us) instead of the whole store.

use crate::neighbours::BlockPairs;
use crate::particles::Particles;
use ejecta_kernels::simd::LANES;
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
    cell: f32,
    origin: [f32; 2],
    dims: [usize; 2],
    /// Per cell: the largest `h_i - d_i` of the slab's particles of the cell and the
    /// margin's rings around it, plus the margin's `h` times their largest `h` (m;
    /// `-inf` where none).
    top: Vec<f32>,
    /// The simulated particles within [`GhostBand::depth`] of the plane (on it
    /// included), by ascending store index, in the pieces the scan made them.
    slab: Vec<Vec<Site>>,
}

/// A particle of a band's slab: its store index, coordinates along the plane, distance
/// to it and smoothing length, held together for the passes over the slab.
#[derive(Clone, Copy)]
struct Site {
    k: u32,
    c: [f32; 2],
    d: f32,
    h: f32,
}

/// The lowest and highest coordinates along a plane of a set of particles.
type Bounds = ([f32; 2], [f32; 2]);

/// The bounds of no particle.
const EMPTY: Bounds = ([f32::INFINITY; 2], [f32::NEG_INFINITY; 2]);

/// `b` grown to hold the coordinates `c`.
fn grow(b: Bounds, c: [f32; 2]) -> Bounds {
    union(b, (c, c))
}

/// The bounds that hold both `a` and `b`.
fn union((lo, hi): Bounds, (lo2, hi2): Bounds) -> Bounds {
    ([lo[0].min(lo2[0]), lo[1].min(lo2[1])], [hi[0].max(hi2[0]), hi[1].max(hi2[1])])
}

/// The coordinates along the plane normal to `axis` (0: x = 0, 1: y = 0), and the
/// distance to it.
#[inline(always)]
fn split(p: &Particles, k: usize, axis: usize) -> ([f32; 2], f32) {
    if axis == 0 { ([p.y[k], p.z[k]], p.x[k]) } else { ([p.x[k], p.z[k]], p.y[k]) }
}

impl GhostBand {
    /// How far from the plane a particle can lie within a band with `margin` (m):
    /// `h_j + (h_i - d_i) + margin.h h <= (2 + margin.h) h_max`. A particle `i` beyond it
    /// reaches `h_i - d_i < -(1 + margin.h) h_max` across the plane, and a band that its
    /// reach set would end before the plane: it changes no particle's band.
    fn depth(h_max: f32, margin: Margin) -> f32 {
        (2.0 + margin.h) * h_max
    }

    /// The cells of the plane normal to `axis` for the simulated particles of `p` (ids
    /// below `n_real`) within [`GhostBand::depth`] of it, `2 h_max` wide, with a margin
    /// of `margin`. With `boxes`, blocks whose vector boxes hold the current positions
    /// ([`BlockPairs::has_boxes`], and no particle moved since their update), the
    /// vectors whose box lies beyond the depth are passed over unread.
    pub(super) fn new(
        p: &Particles,
        n_real: u32,
        axis: usize,
        h_max: f32,
        margin: Margin,
        boxes: Option<&BlockPairs>,
    ) -> Self {
        let depth = Self::depth(h_max, margin);
        let normal = if axis == 0 { &p.x } else { &p.y };
        // The slab's sites of the particles `range`, and their extent along the plane.
        let collect = |range: std::ops::Range<usize>, (sites, bounds): &mut (Vec<Site>, Bounds)| {
            for (k, (&d, &id)) in range.clone().zip(normal[range.clone()].iter().zip(&p.id[range])) {
                if d < depth && id < n_real {
                    let c = split(p, k, axis).0;
                    sites.push(Site { k: k as u32, c, d, h: p.h[k] });
                    *bounds = grow(*bounds, c);
                }
            }
        };
        let new_piece = || (Vec::new(), EMPTY);
        // One pass over the store in pieces (in store order), or over the near vectors.
        let pieces: Vec<(Vec<Site>, Bounds)> = match boxes.filter(|b| b.has_boxes(p.len())) {
            Some(bp) => (0..bp.n_blocks())
                .into_par_iter()
                .with_min_len(64)
                .fold(new_piece, |mut piece, b| {
                    let range = bp.range(b);
                    for (v, vb) in bp.vector_boxes(b).iter().enumerate() {
                        let s = range.start + v * LANES;
                        if vb.lo[axis] < depth {
                            collect(s..(s + LANES).min(range.end), &mut piece);
                        }
                    }
                    piece
                })
                .collect(),
            None => {
                let piece = 1 << 14;
                (0..p.len().div_ceil(piece))
                    .into_par_iter()
                    .map(|i| {
                        let mut out = new_piece();
                        collect(i * piece..((i + 1) * piece).min(p.len()), &mut out);
                        out
                    })
                    .collect()
            }
        };
        let (lo, hi) = pieces.iter().fold(EMPTY, |a, (_, b)| union(a, *b));
        let slab: Vec<Vec<Site>> = pieces.into_iter().map(|(s, _)| s).collect();
        let extent = (hi[0] - lo[0]).max(hi[1] - lo[1]).max(0.0);
        let cell = (2.0 * h_max).max(extent / MAX_CELLS as f32).max(f32::MIN_POSITIVE);
        let dims = [0, 1].map(|d| (((hi[d] - lo[d]).max(0.0) / cell) as usize + 1).min(MAX_CELLS + 1));
        let mut band = GhostBand { cell, origin: lo, dims, top: Vec::new(), slab: Vec::new() };
        let cells = dims[0] * dims[1];
        let empty = || (vec![f32::NEG_INFINITY; cells], vec![0.0f32; cells]);
        // A grid for each piece of the fold over the scan's pieces.
        let (reach, h) = slab
            .par_iter()
            .fold(empty, |grids, sites| {
                sites.iter().fold(grids, |(mut r, mut h), s| {
                    let at = band.index(band.cell_of(s.c));
                    r[at] = r[at].max(s.h - s.d);
                    h[at] = h[at].max(s.h);
                    (r, h)
                })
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
        band.slab = slab;
        band
    }

    /// The store indices of the particles off the plane on the kept side and within
    /// the band, ascending.
    pub(super) fn members(&self) -> Vec<u32> {
        let within = |s: &Site| s.d > 0.0 && s.d < s.h + self.top[self.index(self.cell_of(s.c))];
        self.slab.par_iter().flat_map_iter(|sites| sites.iter().filter(|s| within(s)).map(|s| s.k)).collect()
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
        let bands = [0.0, 1.0].map(|h| GhostBand::new(&p, 6, 1, 1.0, Margin { h, cells: 1 }, None).members());
        let within = |k: u32, skin: f32| bands[skin as usize].contains(&k);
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
        let within =
            |cells: usize| GhostBand::new(&p, 2, 1, 1.0, Margin { h: 0.0, cells }, None).members().contains(&1);
        assert_eq!([within(1), within(2)], [false, true]);
    }

    /// Every particle with a partner across the plane (`|r_i - r_j'| < h_i + h_j`) is
    /// in the exact band (no margin, one ring): a random cloud with `h` from 0.05 to 1,
    /// most of it beyond the slab, whose large-`h` particles take no part.
    #[test]
    fn the_band_holds_every_particle_with_a_partner_across_the_plane() {
        let n = 2000;
        let mut p = Particles::zeroed(n);
        let mut state = 0x9e37_79b9_7f4a_7c15u64;
        let mut uniform = || {
            state = state.wrapping_mul(6_364_136_223_846_793_005).wrapping_add(1_442_695_040_888_963_407);
            (state >> 40) as f32 / (1u64 << 24) as f32
        };
        for k in 0..n {
            (p.x[k], p.z[k], p.y[k]) = (10.0 * uniform(), 10.0 * uniform(), 10.0 * uniform().powi(2));
            (p.h[k], p.id[k]) = (0.05 + 0.95 * uniform().powi(3), k as u32);
        }
        let h_max = p.h.iter().copied().fold(0.0, f32::max);
        let band = GhostBand::new(&p, n as u32, 1, h_max, Margin { h: 0.0, cells: 1 }, None);
        let slab: usize = band.slab.iter().map(Vec::len).sum();
        assert!(slab < n / 2, "the slab is the part near the plane: {slab}");
        let members = band.members();
        let partner = |j: usize| {
            (0..n).any(|i| {
                let (dx, dy, dz) = (p.x[i] - p.x[j], p.y[i] + p.y[j], p.z[i] - p.z[j]);
                (dx * dx + dy * dy + dz * dz).sqrt() < p.h[i] + p.h[j]
            })
        };
        let needing: Vec<u32> = (0..n).filter(|&j| partner(j)).map(|j| j as u32).collect();
        assert!(needing.len() > 50, "{} particles with a partner across", needing.len());
        let missed: Vec<&u32> = needing.iter().filter(|j| !members.contains(j)).collect();
        assert!(missed.is_empty(), "particles with a partner across the plane outside the band: {missed:?}");
        assert!(members.len() < 2 * needing.len(), "the band is near the exact reach: {} members", members.len());
    }
}
