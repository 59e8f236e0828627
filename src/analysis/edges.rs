//! Survey lines and edge velocities (paper section 3.2, Figs. 9-10).
//!
//! A survey line is a ray from the impact point at angle `alpha` from the target
//! surface, measured from the downstream direction `-X` towards `+Z`: its direction in
//! the X-Z plane is `(-cos alpha, sin alpha)`, so 90 degrees is vertical and angles
//! above 90 lean upstream. The edge distance on a line is the middle of its farthest
//! crossing of the one-pixel-thick contour; the length of that crossing (the overlap of
//! the ray and the outline) is its uncertainty. Edge velocities are weighted
//! least-squares slopes of distance against time (weights `1/sigma^2`), with the
//! slope's standard error `sqrt(S / (S Sxx - Sx^2))`.

use super::image::{Edge, Fov};
use std::collections::HashSet;

/// Where the line `s (dx, dz)` goes from pixel `b` to its diagonal neighbour `p`: the
/// distance along it and the pixels it passes through there, the one whose column or
/// row it enters first, or both at their shared corner.
fn between(fov: &Fov, (dx, dz): (f64, f64), b: (u32, u32), p: (u32, u32)) -> (f64, [Option<(u32, u32)>; 2]) {
    let s_column = (fov.x0 + b.0.max(p.0) as f64 * fov.px()) / dx;
    let s_row = (fov.z1 - b.1.max(p.1) as f64 * fov.pz()) / dz;
    let (new_column, new_row) = ((p.0, b.1), (b.0, p.1));
    let pixels = if (s_column - s_row).abs() < 1e-9 * fov.px().min(fov.pz()) {
        [Some(new_column), Some(new_row)]
    } else if s_column < s_row {
        [Some(new_column), None]
    } else {
        [Some(new_row), None]
    };
    (0.5 * (s_column + s_row), pixels)
}

/// Distance (m) and uncertainty (m) of the edge along the survey line at `angle_deg`,
/// or `None` if the ray never meets the contour inside the field of view.
pub fn edge_distance(edge: &Edge, fov: &Fov, angle_deg: f64) -> Option<(f64, f64)> {
    let on: HashSet<(u32, u32)> = edge.contour.iter().copied().collect();
    let (dx, dz) = (-angle_deg.to_radians().cos(), angle_deg.to_radians().sin());
    let step = 0.05 * fov.px().min(fov.pz());
    // A ray from inside the field leaves it within its diagonal (and a non-finite angle
    // or field has no ray at all): the walk is bounded either way.
    let reach = (fov.x1 - fov.x0).hypot(fov.z1 - fov.z0) + fov.x0.abs().max(fov.x1.abs()) + fov.z1.abs();
    if !(dx.is_finite() && dz.is_finite() && step > 0.0 && reach.is_finite()) {
        return None;
    }
    let mut s = 0.0;
    let mut run: Option<(f64, f64)> = None; // the current run of samples on the contour
    let mut last: Option<(f64, f64)> = None; // the farthest finished (or current) run
    let mut before: Option<(u32, u32)> = None; // the previous sample's pixel
    let across = (fov.px() / dx.abs()).min(fov.pz() / dz.abs()); // the line's length through a pixel
    loop {
        let (x, z) = (s * dx, s * dz);
        let inside = x >= fov.x0 && x < fov.x1 && z >= fov.z0 && z < fov.z1;
        let pixel = fov.pixel(x, z);
        // Between two samples in diagonal neighbours the line passes through one of the
        // corner's other two pixels, or through the corner itself, and no sample lands
        // there. The traced contour is 8-connected, so such a pixel can be the contour's
        // own step: a 45 or 135 degree line from the impact point, which lies on a
        // pixel corner, passes through a corner at every step, and would cross a
        // diagonal step of the contour unseen. A crossing there counts as one through a
        // pixel of the contour, the length `across` about where it happens.
        let skipped = match (before, pixel) {
            (Some(b), Some(p)) if b.0 != p.0 && b.1 != p.1 => Some(between(fov, (dx, dz), b, p)),
            _ => None,
        };
        let hit = if pixel.is_some_and(|p| on.contains(&p)) {
            Some((s, s))
        } else {
            skipped
                .filter(|(_, pixels)| pixels.iter().flatten().any(|q| on.contains(q)))
                .map(|(c, _)| (c - 0.5 * across, c + 0.5 * across))
        };
        before = pixel;
        match (hit, run) {
            (Some(h), None) => run = Some(h),
            (Some(h), Some((a, b))) => run = Some((a.min(h.0), b.max(h.1))),
            (None, Some(r)) => {
                last = Some(r);
                run = None;
            }
            (None, None) => {}
        }
        if s > reach
            || (!inside
                && s > 0.0
                && (x < fov.x0 - fov.px() || x > fov.x1 + fov.px() || z > fov.z1 + fov.pz() || z < fov.z0 - fov.pz()))
        {
            break;
        }
        s += step;
    }
    let (a, b) = run.or(last)?;
    Some((0.5 * (a + b), (b - a + step).max(step)))
}

/// A fitted edge velocity.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Fit {
    /// Slope (m/s).
    pub slope: f64,
    /// Standard error of the slope (m/s).
    pub slope_err: f64,
    /// Intercept (m).
    pub intercept: f64,
    /// Points used.
    pub n: usize,
}

/// Weighted least squares `d = intercept + slope t` with weights `1/sigma^2`;
/// `None` with fewer than two points or degenerate times.
pub fn weighted_fit(t: &[f64], d: &[f64], sigma: &[f64]) -> Option<Fit> {
    let (mut s, mut sx, mut sy, mut sxx, mut sxy) = (0.0, 0.0, 0.0, 0.0, 0.0);
    for k in 0..t.len() {
        let w = 1.0 / (sigma[k] * sigma[k]);
        s += w;
        sx += w * t[k];
        sy += w * d[k];
        sxx += w * t[k] * t[k];
        sxy += w * t[k] * d[k];
    }
    let delta = s * sxx - sx * sx;
    if t.len() < 2 || delta <= 0.0 || !delta.is_finite() {
        return None;
    }
    Some(Fit {
        slope: (s * sxy - sx * sy) / delta,
        slope_err: (s / delta).sqrt(),
        intercept: (sxx * sy - sx * sxy) / delta,
        n: t.len(),
    })
}

#[cfg(test)]
mod tests {
    use super::super::image::{binarize, edge_from_binary, project};
    use super::*;
    use ::image::{GrayImage, Luma};

    #[test]
    fn weighted_fit_recovers_a_line_and_its_error() {
        let t = [1.0, 2.0, 3.0, 4.0, 5.0];
        let d: Vec<f64> = t.iter().map(|x| 2.0 + 3.0 * x).collect();
        let f = weighted_fit(&t, &d, &[0.1; 5]).unwrap();
        assert!((f.slope - 3.0).abs() < 1e-12 && (f.intercept - 2.0).abs() < 1e-12);
        // Equal weights: sigma_slope = sigma / sqrt(sum (t - tbar)^2) = 0.1 / sqrt(10).
        assert!((f.slope_err - 0.1 / 10f64.sqrt()).abs() < 1e-12);
        // A point with a huge uncertainty barely counts.
        let mut d2 = d.clone();
        d2[4] += 100.0;
        let f = weighted_fit(&t, &d2, &[0.1, 0.1, 0.1, 0.1, 1e6]).unwrap();
        assert!((f.slope - 3.0).abs() < 1e-6);
        assert!(weighted_fit(&[1.0], &[1.0], &[1.0]).is_none());
    }

    struct Rng(u64);
    impl Rng {
        fn next(&mut self) -> f64 {
            self.0 = self.0.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            (self.0 >> 11) as f64 / (1u64 << 53) as f64
        }
    }

    /// Particles on a hemispherical shell (z > 0) of radius `r`, thickness 0.2 mm.
    fn shell(rng: &mut Rng, r: f64, n: usize) -> (Vec<f32>, Vec<f32>) {
        let (mut x, mut z) = (Vec::with_capacity(n), Vec::with_capacity(n));
        for _ in 0..n {
            let cz = rng.next(); // uniform on the hemisphere: cos(polar) uniform in [0, 1)
            let phi = 2.0 * std::f64::consts::PI * rng.next();
            let s = (1.0 - cz * cz).sqrt();
            let rr = r - 0.2e-3 * rng.next();
            x.push((rr * s * phi.cos()) as f32);
            z.push((rr * cz) as f32);
        }
        (x, z)
    }

    fn recovered_speeds(noise: usize) -> Vec<f64> {
        let fov = Fov::paper();
        let speed = 8000.0; // m/s, so 8 mm per us
        let times: Vec<f64> = (0..6).map(|k| 1.0e-6 + 0.2e-6 * k as f64).collect();
        let angles = [15.0, 30.0, 45.0, 60.0, 75.0, 90.0, 105.0, 120.0, 135.0];
        let mut rng = Rng(42);
        let mut per_angle = vec![(Vec::new(), Vec::new(), Vec::new()); angles.len()];
        for &t in &times {
            let (mut x, mut z) = shell(&mut rng, speed * t, 250_000);
            for _ in 0..noise {
                x.push((fov.x0 + (fov.x1 - fov.x0) * rng.next()) as f32);
                z.push((fov.z0 + (fov.z1 - fov.z0) * rng.next()) as f32);
            }
            let edge = edge_from_binary(binarize(&project(&x, &z, &fov), fov.nx, fov.nz, 3));
            for (k, &a) in angles.iter().enumerate() {
                let (d, s) = edge_distance(&edge, &fov, a).expect("the shell crosses every line");
                per_angle[k].0.push(t);
                per_angle[k].1.push(d);
                per_angle[k].2.push(s);
            }
        }
        per_angle.iter().map(|(t, d, s)| weighted_fit(t, d, s).unwrap().slope / speed).collect()
    }

    /// A block whose outer contour is a staircase across the 45 and 135 degree lines,
    /// which pass through pixel corners: each line crosses it at a corner between two
    /// of its pixels, and finds the edge there, not at the impact point.
    #[test]
    fn a_line_through_pixel_corners_meets_a_diagonal_contour() {
        let fov = Fov::paper();
        // The pixels at column and row offsets i, j >= 1 from the impact point (on
        // either side) with i + j <= 41: a roof whose slopes are staircases.
        let binary = GrayImage::from_fn(fov.nx, fov.nz, |c, r| {
            let (x, z) = fov.centre(c as f64, r as f64);
            Luma([if (x.abs() + z) / fov.px() < 40.5 { 255 } else { 0 }])
        });
        let edge = edge_from_binary(binary);
        // The lines meet the staircase at the corner 20 pixels along each axis.
        let exact = 20.0 * fov.px() * 2f64.sqrt();
        for angle in [45.0, 135.0] {
            let (d, s) = edge_distance(&edge, &fov, angle).expect("the roof crosses the line");
            assert!((d - exact).abs() < 0.5 * fov.px(), "{angle} deg: {d} m against {exact} m");
            assert!(s >= fov.px() && s < 3.0 * fov.px(), "{angle} deg: uncertainty {s} m");
        }
    }

    /// A hemispherical shell expanding at 8 km/s: every survey line gives its speed
    /// within 2%, and within 5% with noise particles below the threshold.
    #[test]
    fn expanding_shell_speed_is_recovered_on_every_line() {
        for (k, r) in recovered_speeds(0).iter().enumerate() {
            assert!((r - 1.0).abs() < 0.02, "line {k}: ratio {r}");
        }
        // 20,000 noise particles over 100,000 pixels: 0.2 per pixel, below Gamma = 3.
        for (k, r) in recovered_speeds(20_000).iter().enumerate() {
            assert!((r - 1.0).abs() < 0.05, "line {k} with noise: ratio {r}");
        }
    }

    /// A survey line at a non-finite angle, or in a field with a non-finite corner (an
    /// impact point given as NaN), has no edge; the walk along it ends (it looped).
    #[test]
    fn a_nan_angle_or_field_gives_no_edge_and_ends() {
        let fov = Fov::paper();
        let mut rng = Rng(7);
        let (x, z) = shell(&mut rng, 10e-3, 50_000);
        let edge = edge_from_binary(binarize(&project(&x, &z, &fov), fov.nx, fov.nz, 3));
        assert!(edge_distance(&edge, &fov, 45.0).is_some(), "the shell has an edge");
        for angle in [f64::NAN, f64::INFINITY] {
            assert_eq!(edge_distance(&edge, &fov, angle), None, "angle {angle}");
        }
        let bad = Fov { x0: f64::NAN, ..Fov::paper() };
        assert_eq!(edge_distance(&edge, &bad, 45.0), None);
    }
}
