//! The full domain of a run with mirror planes, as its snapshots and histories hold it.
//!
//! A run with mirror planes simulates the particles of the kept side (`x >= 0`,
//! `y >= 0`; ids `0..n` body by body, as the set-up builds them). Its files hold the
//! whole body, so that every reader sees the domain of a run without planes: body by
//! body, the rows are the body's simulated particles in id order, then for each image
//! ([`Planes::images`]: about `x = 0`, about `y = 0`, about both) the body's particles
//! off that image's planes, in id order, mirrored. A particle on a plane is its own
//! image there and has one row. The row is the particle's id in the files (the **full
//! id**); a body's rows are contiguous, as `RUN/bodies.toml` records them.
//!
//! Without planes a row is the particle itself: the full id is the id.

use crate::io::snapshot::Snapshot;
use crate::particles::Particles;
use crate::solver::Planes;

/// The fields with a component along axis 0 (x) or 1 (y), which an image negates.
const MIRRORED: [(&str, usize); 6] = [("x", 0), ("vx", 0), ("ax", 0), ("y", 1), ("vy", 1), ("ay", 1)];

/// The axis along which field `name` has a component, if it is one of [`MIRRORED`].
pub fn mirrored_axis(name: &str) -> Option<usize> {
    MIRRORED.iter().find(|(f, _)| *f == name).map(|&(_, a)| a)
}

/// The map between simulated and full ids: per body, its simulated and its full count.
#[derive(Clone, Debug, PartialEq)]
pub struct FullDomain {
    planes: Planes,
    simulated: Vec<usize>,
    full: Vec<usize>,
}

impl FullDomain {
    /// The full domain of bodies with `simulated` particles each, the one at id `k`
    /// lying on the planes `on_plane(k)` (a bit mask of axes).
    pub fn new(planes: Planes, simulated: &[usize], on_plane: impl Fn(usize) -> u8) -> Self {
        let mut first = 0;
        let full = simulated
            .iter()
            .map(|&n| {
                let ids = first..first + n;
                first += n;
                n + image_count(planes, ids, &on_plane)
            })
            .collect();
        FullDomain { planes, simulated: simulated.to_vec(), full }
    }

    /// The domain of `n` particles without mirror planes: every full id its own.
    pub fn whole(n: usize) -> Self {
        FullDomain { planes: Planes::NONE, simulated: vec![n], full: vec![n] }
    }

    /// The full domain of the store `p` (simulated ids `0..n`, then any ghosts), whose
    /// bodies have `simulated` particles each.
    pub fn of_store(planes: Planes, simulated: &[usize], p: &Particles) -> Self {
        let slot = crate::particles::slots(&p.id, simulated.iter().sum());
        Self::new(planes, simulated, |id| on_plane(planes, p, slot[id] as usize))
    }

    /// The full domain of a file's rows, whose positions `x` and `y` are given in row
    /// order (as a snapshot holds them), of bodies with `simulated` particles each, or
    /// why the rows are not that (with planes; without, the solver's start checks the
    /// count).
    fn of_rows(planes: Planes, simulated: &[usize], x: &[f32], y: &[f32]) -> Result<Self, String> {
        let mut counts = Vec::with_capacity(simulated.len());
        let mut first = 0;
        for &ns in simulated {
            let own = first..first + ns;
            if own.end > x.len() {
                break;
            }
            let images = image_count(planes, own, |k| on_plane_at(planes, x[k], y[k]));
            counts.push(ns + images);
            first += ns + images;
        }
        // Without planes every count passes here: the solver's start checks it.
        if !planes.is_empty() && (counts.len() < simulated.len() || first != x.len()) {
            let n: usize = simulated.iter().sum();
            return Err(format!(
                "{} particles, and the config's set-up simulates {n} on the kept side of the mirror planes {}: \
                 not a state of this config",
                x.len(),
                planes.names()
            ));
        }
        Ok(FullDomain { planes, simulated: simulated.to_vec(), full: counts })
    }

    /// The simulated particles of snapshot `snap` of a run of bodies with `simulated`
    /// particles each, with their simulated ids, and the full domain they stand for;
    /// or why the file is not such a state. Only each body's own rows (its first) are
    /// read, so a resume holds the simulated particles, never the full domain's copy
    /// (at n_imp = 1e6 a resume through that copy peaked at 9.8 GiB, the run at 4.2;
    /// with the rows only and each column's pages dropped, 4.0 GiB).
    /// Without planes, every row.
    pub fn read_simulated(snap: &Snapshot, planes: Planes, simulated: &[usize]) -> Result<(Self, Particles), String> {
        let (x, y) = (snap.f32("x").map_err(|e| e.to_string())?, snap.f32("y").map_err(|e| e.to_string())?);
        let domain = Self::of_rows(planes, simulated, x, y)?;
        if planes.is_empty() {
            return Ok((domain, snap.to_particles().map_err(|e| e.to_string())?));
        }
        let mut rows = Vec::with_capacity(simulated.len());
        let mut f = 0;
        for (&ns, &nf) in domain.simulated.iter().zip(&domain.full) {
            rows.push(f..f + ns);
            f += nf;
        }
        let p = snap.to_particles_rows(&rows).map_err(|e| e.to_string())?;
        Ok((domain, renumber(&rows, p)?))
    }

    /// The mirror planes.
    pub fn planes(&self) -> Planes {
        self.planes
    }

    /// Simulated particles per body.
    pub fn simulated_counts(&self) -> &[usize] {
        &self.simulated
    }

    /// Full-domain particles per body.
    pub fn full_counts(&self) -> &[usize] {
        &self.full
    }

    /// Full-domain particles in all.
    pub fn n_full(&self) -> usize {
        self.full.iter().sum()
    }

    /// The body of simulated id `id` and its first simulated and first full id.
    fn body_of_simulated(&self, id: usize) -> Option<(usize, usize, usize)> {
        let (mut s, mut f) = (0, 0);
        for (b, (&ns, &nf)) in self.simulated.iter().zip(&self.full).enumerate() {
            if id < s + ns {
                return Some((b, s, f));
            }
            s += ns;
            f += nf;
        }
        None
    }

    /// The full id of simulated particle `id` (its own row, before its images').
    pub fn to_full(&self, id: u32) -> u32 {
        let (_, s, f) = self.body_of_simulated(id as usize).expect("a simulated id");
        (f + id as usize - s) as u32
    }

    /// The simulated id of full id `full`, or why there is none: the row is a mirror
    /// image (whose values are its source's, mirrored) or past the domain.
    pub fn to_simulated(&self, full: u32) -> Result<u32, String> {
        let (mut s, mut f) = (0, 0);
        for (&ns, &nf) in self.simulated.iter().zip(&self.full) {
            let k = full as usize;
            if k < f + ns {
                return Ok((s + k - f) as u32);
            }
            if k < f + nf {
                return Err(format!(
                    "id {full} is a mirror image (the run simulates the kept side of its planes; in this body \
                     ids {f} to {} are simulated, {} to {} their images)",
                    f + ns - 1,
                    f + ns,
                    f + nf - 1
                ));
            }
            s += ns;
            f += nf;
        }
        Err(format!("id {full} is not a particle of the run ({} particles)", self.n_full()))
    }

    /// The rows of the store `p` in full-id order: the store index of each row's
    /// source, and the row ranges that are images, with the image's planes.
    pub fn rows(&self, p: &Particles) -> Rows {
        let n: usize = self.simulated.iter().sum();
        let slot = crate::particles::slots(&p.id, n);
        let mut index = Vec::with_capacity(self.n_full());
        let mut images = Vec::new();
        let mut first = 0;
        for &ns in &self.simulated {
            let body = &slot[first..first + ns];
            first += ns;
            index.extend_from_slice(body);
            for image in self.planes.images() {
                let start = index.len();
                index.extend(body.iter().filter(|&&k| on_plane(self.planes, p, k as usize) & image == 0));
                images.push((start..index.len(), image));
            }
        }
        Rows { index, images }
    }
}

/// The particles `p` read from the file rows `rows`, with their simulated ids (their
/// place in `p`); refused where a row's id is not the row.
fn renumber(rows: &[std::ops::Range<usize>], mut p: Particles) -> Result<Particles, String> {
    let row_ids = rows.iter().flat_map(|r| r.start as u32..r.end as u32);
    if let Some((row, id)) = row_ids.zip(&p.id).find(|(row, id)| row != *id) {
        return Err(format!("the particle at row {row} has id {id}: a snapshot's ids are its rows, each once"));
    }
    for (k, id) in p.id.iter_mut().enumerate() {
        *id = k as u32;
    }
    Ok(p)
}

/// The images of the particles `ids`, the one at `k` lying on the planes `on_plane(k)`:
/// one per image whose planes it is off.
fn image_count(planes: Planes, ids: std::ops::Range<usize>, on_plane: impl Fn(usize) -> u8) -> usize {
    planes.images().map(|image| ids.clone().filter(|&k| on_plane(k) & image == 0).count()).sum()
}

/// The mirror planes that particle `k` of `p` lies on, as a bit mask of axes.
fn on_plane(planes: Planes, p: &Particles, k: usize) -> u8 {
    on_plane_at(planes, p.x[k], p.y[k])
}

/// The mirror planes that a particle at `(x, y)` lies on, as a bit mask of axes.
fn on_plane_at(planes: Planes, x: f32, y: f32) -> u8 {
    let on = |axis: usize, c: f32| if planes.has(axis) && c == 0.0 { 1 << axis } else { 0 };
    on(0, x) | on(1, y)
}

/// The rows of a full-domain file, as [`FullDomain::rows`] gives them.
#[derive(Debug)]
pub struct Rows {
    /// The store index of each row's source.
    pub index: Vec<u32>,
    /// Row ranges that are images, with the image's planes as a bit mask.
    pub images: Vec<(std::ops::Range<usize>, u8)>,
}

impl Rows {
    /// Negates the values of field `name` in the image rows of `values`, which hold
    /// rows `start..start + values.len()`, where the image reflects the field's axis.
    pub fn mirror(&self, name: &str, start: usize, values: &mut [f32]) {
        let Some(axis) = mirrored_axis(name) else { return };
        let end = start + values.len();
        for (r, image) in &self.images {
            if Planes(*image).has(axis) {
                let (lo, hi) = (r.start.clamp(start, end), r.end.clamp(start, end));
                values[lo - start..hi - start].iter_mut().for_each(|v| *v = -*v);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Two bodies in the half domain about y = 0: one particle on the plane, one off
    /// it each. Rows: the simulated particles, then the off-plane ones mirrored.
    #[test]
    fn rows_hold_each_body_then_its_images() {
        let mut p = Particles::zeroed(4);
        // Store order differs from id order.
        for (k, (id, y, vy)) in
            [(2u32, 0.0f32, 1.0f32), (0, 0.5, 2.0), (3, 0.25, 3.0), (1, 0.0, 4.0)].into_iter().enumerate()
        {
            p.id[k] = id;
            p.y[k] = y;
            p.vy[k] = vy;
        }
        let d = FullDomain::of_store(Planes(2), &[2, 2], &p);
        assert_eq!(d.full_counts(), &[3, 3]);
        let rows = d.rows(&p);
        // Body 0: ids 0, 1, image of 0; body 1: ids 2, 3, image of 3.
        assert_eq!(rows.index, vec![1, 3, 1, 0, 2, 2]);
        let mut vy: Vec<f32> = rows.index.iter().map(|&k| p.vy[k as usize]).collect();
        // Mirrored in two chunks, as a writer gathers them.
        let (a, b) = vy.split_at_mut(3);
        rows.mirror("vy", 0, a);
        rows.mirror("vy", 3, b);
        assert_eq!(vy, vec![2.0, 4.0, -2.0, 1.0, 3.0, -3.0]);
        rows.mirror("vx", 0, &mut vy);
        assert_eq!(vy[2], -2.0, "an image leaves the components along its plane");
        assert_eq!((d.to_full(2), d.to_full(1)), (3, 1));
        assert_eq!(d.to_simulated(4), Ok(3));
        assert!(d.to_simulated(5).unwrap_err().contains("mirror image"));
        assert!(d.to_simulated(6).unwrap_err().contains("not a particle"));
    }

    /// The simulated particles read back from a half-domain snapshot are the store
    /// written, with their ids; a file of another set-up, or whose ids are not its
    /// rows, is refused.
    #[test]
    fn read_simulated_takes_each_bodys_first_rows() {
        let mut p = Particles::zeroed(4);
        for (k, (y, u)) in [(0.5f32, 1.0f32), (0.0, 2.0), (0.25, 3.0), (0.0, 4.0)].into_iter().enumerate() {
            (p.id[k], p.y[k], p.u[k]) = (k as u32, y, u);
        }
        let d = FullDomain::of_store(Planes(2), &[2, 2], &p);
        let dir = std::env::temp_dir().join(format!("ejecta-fold-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("half.ejs");
        crate::io::snapshot::write_deferred(&path, &p, &d, 7, 1e-6, None).unwrap().finish().unwrap();
        let snap = Snapshot::open(&path).unwrap();
        assert_eq!(snap.header.n_particles, 6);
        let (back_d, back) = FullDomain::read_simulated(&snap, Planes(2), &[2, 2]).unwrap();
        assert_eq!(back_d, d);
        assert_eq!((back.id.clone(), back.y.clone(), back.u.clone()), (p.id.clone(), p.y.clone(), p.u.clone()));
        let err = FullDomain::read_simulated(&snap, Planes(2), &[2, 1]).unwrap_err();
        assert!(err.contains("6 particles") && err.contains("simulates 3"), "{err}");
        std::fs::remove_dir_all(&dir).unwrap();
        let mut damaged = Particles::zeroed(4);
        damaged.id = vec![0, 1, 3, 3];
        let err = renumber(&[0..2, 3..5], damaged).unwrap_err();
        assert!(err.contains("row 4 has id 3"), "{err}");
    }
}
