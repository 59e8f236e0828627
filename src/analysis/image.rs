//! Projected images and the apparent edge (paper section 2.3 and Text S2).
//!
//! Particles are counted in the cells of a camera field of view in the X-Z plane
//! (400 x 250 by default, like the camera's detector), along the line of sight Y. The
//! image is binarized (`B = 255` where the count exceeds Gamma), closed then opened with
//! a 3x3 square, and the largest 8-connected block kept; its outer contour, traced by
//! `imageproc`'s border following (Suzuki & Abe 1985, as OpenCV's `findContours`), is
//! the apparent edge. Row 0 of every image is the top of the field of view.

use ::image::{GrayImage, Luma, Rgb, RgbImage};
use imageproc::contours::{BorderType, find_contours};
use imageproc::distance_transform::Norm;
use imageproc::morphology::{close, open};
use imageproc::region_labelling::{Connectivity, connected_components};

/// A field of view in the X-Z plane, metres, and its pixel grid.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Fov {
    /// Left edge (m).
    pub x0: f64,
    /// Right edge (m).
    pub x1: f64,
    /// Bottom (m).
    pub z0: f64,
    /// Top (m).
    pub z1: f64,
    /// Pixels across.
    pub nx: u32,
    /// Pixels down.
    pub nz: u32,
}

impl Fov {
    /// The default: X from -30 to 20 mm, Z from 0 to 31.25 mm, 400 x 250 square pixels
    /// of 0.125 mm.
    pub fn paper() -> Fov {
        Fov { x0: -30e-3, x1: 20e-3, z0: 0.0, z1: 31.25e-3, nx: 400, nz: 250 }
    }

    /// Pixel width (m).
    pub fn px(&self) -> f64 {
        (self.x1 - self.x0) / self.nx as f64
    }

    /// Pixel height (m).
    pub fn pz(&self) -> f64 {
        (self.z1 - self.z0) / self.nz as f64
    }

    /// The pixel `(column, row)` holding `(x, z)`, if inside.
    pub fn pixel(&self, x: f64, z: f64) -> Option<(u32, u32)> {
        if x < self.x0 || x >= self.x1 || z < self.z0 || z >= self.z1 {
            return None;
        }
        let c = ((x - self.x0) / self.px()) as u32;
        let r = ((self.z1 - z) / self.pz()) as u32;
        Some((c.min(self.nx - 1), r.min(self.nz - 1)))
    }

    /// Centre `(x, z)` of pixel `(column, row)`, m.
    pub fn centre(&self, c: f64, r: f64) -> (f64, f64) {
        (self.x0 + (c + 0.5) * self.px(), self.z1 - (r + 0.5) * self.pz())
    }
}

/// Particle counts per pixel (row-major, `nz` rows of `nx`).
pub fn project(x: &[f32], z: &[f32], fov: &Fov) -> Vec<u32> {
    let mut counts = vec![0u32; (fov.nx * fov.nz) as usize];
    for (&xi, &zi) in x.iter().zip(z) {
        if let Some((c, r)) = fov.pixel(xi as f64, zi as f64) {
            counts[(r * fov.nx + c) as usize] += 1;
        }
    }
    counts
}

/// `255` where `value > gamma`, else 0.
pub fn binarize(values: &[u32], nx: u32, nz: u32, gamma: u32) -> GrayImage {
    GrayImage::from_fn(nx, nz, |c, r| Luma([if values[(r * nx + c) as usize] > gamma { 255 } else { 0 }]))
}

/// The images of the edge pipeline and the traced edge.
pub struct Edge {
    /// After binarization.
    pub binary: GrayImage,
    /// After the 3x3 closing then opening.
    pub processed: GrayImage,
    /// The largest 8-connected block.
    pub block: GrayImage,
    /// Outer contour of the block: pixel `(column, row)` points.
    pub contour: Vec<(u32, u32)>,
}

/// Closing, opening, the largest block and its outer contour, from a binary image.
pub fn edge_from_binary(binary: GrayImage) -> Edge {
    let processed = open(&close(&binary, Norm::LInf, 1), Norm::LInf, 1);
    let labels = connected_components(&processed, Connectivity::Eight, Luma([0u8]));
    let mut sizes = std::collections::HashMap::<u32, usize>::new();
    for p in labels.pixels() {
        if p[0] != 0 {
            *sizes.entry(p[0]).or_default() += 1;
        }
    }
    let biggest = sizes.iter().max_by_key(|(l, n)| (**n, std::cmp::Reverse(**l))).map(|(l, _)| *l);
    let block = GrayImage::from_fn(processed.width(), processed.height(), |c, r| {
        Luma([if Some(labels.get_pixel(c, r)[0]) == biggest { 255 } else { 0 }])
    });
    let contour = find_contours::<u32>(&block)
        .into_iter()
        .filter(|c| c.border_type == BorderType::Outer)
        .max_by_key(|c| c.points.len())
        .map(|c| c.points.into_iter().map(|p| (p.x, p.y)).collect())
        .unwrap_or_default();
    Edge { binary, processed, block, contour }
}

/// The apparent edge drawn in red over the grey count image (counts scaled to `scale`).
pub fn overlay(values: &[u32], nx: u32, nz: u32, scale: u32, edge: &Edge) -> RgbImage {
    let mut img = RgbImage::from_fn(nx, nz, |c, r| {
        let v = (values[(r * nx + c) as usize] as f64 / scale.max(1) as f64).min(1.0);
        let g = (255.0 * (1.0 - v)) as u8;
        Rgb([g, g, g])
    });
    for &(c, r) in &edge.contour {
        img.put_pixel(c, r, Rgb([220, 20, 20]));
    }
    img
}

/// Normalized cross-correlation of two binary images (paper Eq. S2):
/// `R = sum(B1 B2) / sqrt(sum B1^2 sum B2^2)`; `None` if either is empty or the sizes differ.
pub fn ncc(a: &GrayImage, b: &GrayImage) -> Option<f64> {
    if a.dimensions() != b.dimensions() {
        return None;
    }
    let (mut ab, mut aa, mut bb) = (0.0f64, 0.0f64, 0.0f64);
    for (p, q) in a.pixels().zip(b.pixels()) {
        let (x, y) = (p[0] as f64, q[0] as f64);
        ab += x * y;
        aa += x * x;
        bb += y * y;
    }
    if aa == 0.0 || bb == 0.0 { None } else { Some(ab / (aa * bb).sqrt()) }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ncc_identical_disjoint_and_by_hand() {
        let a = GrayImage::from_fn(4, 4, |c, _| Luma([if c < 2 { 255 } else { 0 }]));
        let b = GrayImage::from_fn(4, 4, |c, _| Luma([if c >= 2 { 255 } else { 0 }]));
        assert_eq!(ncc(&a, &a), Some(1.0));
        assert_eq!(ncc(&a, &b), Some(0.0));
        // a: 8 white pixels; c: 4 of them plus 4 others -> R = 4 / sqrt(8 * 8) = 0.5.
        let c = GrayImage::from_fn(4, 4, |col, row| Luma([if (col == 1) || (col == 2 && row < 4) { 255 } else { 0 }]));
        assert_eq!(ncc(&a, &c), Some(0.5));
        assert_eq!(ncc(&a, &GrayImage::new(4, 4)), None);
    }

    #[test]
    fn pipeline_keeps_the_largest_block_and_traces_it() {
        let (nx, nz) = (60u32, 40u32);
        let mut v = vec![0u32; (nx * nz) as usize];
        // A 20x10 rectangle, an isolated pixel, and a small 3x3 blob.
        for r in 10..20 {
            for c in 10..30 {
                v[(r * nx + c) as usize] = 10;
            }
        }
        v[(35 * nx + 50) as usize] = 10;
        for r in 30..33 {
            for c in 40..43 {
                v[(r * nx + c) as usize] = 10;
            }
        }
        let e = edge_from_binary(binarize(&v, nx, nz, 3));
        assert_eq!(e.block.pixels().filter(|p| p[0] == 255).count(), 200);
        let (cmin, cmax) = (e.contour.iter().map(|p| p.0).min().unwrap(), e.contour.iter().map(|p| p.0).max().unwrap());
        let (rmin, rmax) = (e.contour.iter().map(|p| p.1).min().unwrap(), e.contour.iter().map(|p| p.1).max().unwrap());
        assert_eq!((cmin, cmax, rmin, rmax), (10, 29, 10, 19));
        assert_eq!(e.contour.len(), 2 * (20 + 10) - 4, "a closed one-pixel outline");
    }
}
