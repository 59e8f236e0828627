//! Mirror symmetry about the planes `x = 0` and `y = 0` (docs/physics.md section 4).
//!
//! A run with mirror planes holds the particles of one side (`x >= 0`, `y >= 0`), ids
//! `0..n_real`. Each one near a plane gets a ghost per image (about `y = 0`, about
//! `x = 0`, and about both where both are planes): a copy with the position, velocity,
//! acceleration and half-step velocity components normal to the plane reflected, and
//! the id `n_real * image + id`. Ghosts are ordinary particles of the store for the
//! pair passes (the symmetric loop adds a pair's terms to both particles; what a ghost
//! gathers is thrown away), and a ghost is at every moment its source's mirror image,
//! to the bit. Its rates are copied from its source after every rates pass. Its state
//! is copied after the passes that do not act alike on both (a density or EOS pass,
//! whose pair sums a ghost does not gather, and a two-level cycle's integration, where
//! a ghost's block and its source's may take different kicks). A global step's
//! integration needs no copy: it acts on each particle alone, and from mirrored
//! values it computes mirrored values exactly (IEEE arithmetic rounds `-a` to
//! `-round(a)`, so negated inputs give negated sums and products), so the ghost's own
//! integration keeps it its source's image. The set of ghosts is made at each re-sort,
//! for the particles within reach of a simulated particle across a plane, with a margin
//! of [`SKIN`] ([`GhostBand`]); a particle that comes within the margin [`ALARM`]
//! without a ghost asks for the next re-sort.
//!
//! A particle on a plane (its coordinate exactly 0, as lattice sites on it are made)
//! is its own image: it has no ghost there, and its velocity and acceleration normal
//! to the plane are held at zero, the symmetric solution that f32 sums in another order
//! would leave by round-off.

use super::ghost_band::{GhostBand, Margin};
use crate::neighbours::BlockPairs;
use crate::particles::Particles;
use rayon::prelude::*;

/// The skin of the ghosts' band: one of the largest `h` along the plane nearby, beyond
/// the reach of a pair across it, covers a particle's motion until the next re-sort,
/// and a second ring of cells the motion of the large-`h` particles whose reach sets
/// the band (fast ejecta at the `h` clamp cross a cell of `2 h_max` in tens of steps;
/// with one ring, each crossing asks for a re-sort).
const SKIN: Margin = Margin { h: 1.0, cells: 2 };

/// A particle without a ghost within this margin asks for a re-sort; it is still more
/// than a step's motion (`c_cfl h`) from where pairs are missed.
const ALARM: Margin = Margin { h: 0.5, cells: 1 };

/// Mirror planes: bit 0 the plane `x = 0`, bit 1 the plane `y = 0`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Planes(pub u8);

impl Planes {
    /// No plane: the full domain.
    pub const NONE: Planes = Planes(0);

    /// The planes named in `names` ("x", "y"), or the name that is not one.
    pub fn parse(names: &[String]) -> Result<Planes, String> {
        names.iter().try_fold(Planes::NONE, |p, n| match n.as_str() {
            "x" => Ok(Planes(p.0 | 1)),
            "y" => Ok(Planes(p.0 | 2)),
            _ => Err(format!("a mirror plane is \"x\" (x = 0) or \"y\" (y = 0), got \"{n}\"")),
        })
    }

    /// The planes as a config names them (`["x", "y"]`), `[]` for none.
    pub fn names(self) -> String {
        let names: Vec<&str> = (0..2).filter(|&a| self.has(a)).map(|a| ["\"x\"", "\"y\""][a]).collect();
        format!("[{}]", names.join(", "))
    }

    /// The share of a body's sites on the kept side of the planes: a half per plane.
    pub fn share(self) -> f64 {
        0.5f64.powi(self.0.count_ones() as i32)
    }

    /// Whether there is no plane.
    pub fn is_empty(self) -> bool {
        self.0 == 0
    }

    /// Whether `axis` (0 = x, 1 = y) is normal to a plane.
    pub fn has(self, axis: usize) -> bool {
        (self.0 >> axis) & 1 == 1
    }

    /// The images: each non-empty set of planes, as a bit mask.
    pub fn images(self) -> impl Iterator<Item = u8> {
        (1..=3u8).filter(move |k| k & !self.0 == 0)
    }

    /// How many particles of the full domain a particle at `(x, y)` stands for: itself
    /// and its images off the planes it does not lie on.
    pub fn weight(self, x: f32, y: f32) -> f64 {
        let side = |axis: usize, c: f32| if self.has(axis) && c != 0.0 { 2.0 } else { 1.0 };
        side(0, x) * side(1, y)
    }
}

/// The fields of `p` with a component along `axis`: position, velocity, acceleration
/// and half-step velocity (empty while released for a sort).
fn components(p: &mut Particles, axis: usize) -> [&mut Vec<f32>; 4] {
    match axis {
        0 => [&mut p.x, &mut p.vx, &mut p.ax, &mut p.vx_half],
        _ => [&mut p.y, &mut p.vy, &mut p.ay, &mut p.vy_half],
    }
}

/// Reflects particle `k` of `p` in the planes of `image`.
fn reflect(p: &mut Particles, k: usize, image: u8) {
    for axis in 0..2 {
        if Planes(image).has(axis) {
            for f in components(p, axis) {
                if let Some(v) = f.get_mut(k) {
                    *v = -*v;
                }
            }
        }
    }
}

/// The ghosts of a run with mirror planes ([`Planes`]).
#[derive(Debug)]
pub(super) struct Mirror {
    planes: Planes,
    /// Particles of the kept side: ids `0..n_real`.
    n_real: u32,
    /// Store indices of the ghosts in the current order, and of their sources with the
    /// ghosts' images (their planes, as a bit mask) in the top bits ([`tagged`]).
    ghosts: Vec<u32>,
    sources: Vec<u32>,
    /// Store indices of particles on a plane, with the axes of the planes they lie on
    /// in the top bits.
    on_plane: Vec<u32>,
}

/// Bits of a store index in [`Mirror`]'s lists; the two above hold a set of planes.
const INDEX_BITS: u32 = 30;

/// A store index below `2^INDEX_BITS` with the planes `planes` in the top bits.
fn tagged(k: usize, planes: u8) -> u32 {
    k as u32 | (planes as u32) << INDEX_BITS
}

/// The store index and the planes of a [`tagged`] entry.
fn untagged(t: u32) -> (usize, u8) {
    ((t & ((1 << INDEX_BITS) - 1)) as usize, (t >> INDEX_BITS) as u8)
}

impl Mirror {
    /// The ghosts for the planes of `planes` of a store of `n_real` particles.
    pub(super) fn new(planes: Planes, n_real: usize) -> Self {
        let (ghosts, sources, on_plane) = Default::default();
        Mirror { planes, n_real: n_real as u32, ghosts, sources, on_plane }
    }

    /// Particles of the kept side.
    pub(super) fn n_real(&self) -> usize {
        self.n_real as usize
    }

    /// The planes.
    pub(super) fn planes(&self) -> Planes {
        self.planes
    }

    /// The image a ghost's id stands for (its planes, as a bit mask).
    fn image_of(&self, id: u32) -> u8 {
        (id / self.n_real) as u8
    }

    /// Ghosts held now.
    pub(super) fn n_ghosts(&self) -> usize {
        self.ghosts.len()
    }

    /// Bytes held by the index of the ghosts and of the particles on a plane.
    pub(super) fn bytes(&self) -> usize {
        (self.ghosts.capacity() + self.sources.capacity() + self.on_plane.capacity()) * 4
    }

    /// Before a sort: drops the ghosts, brings a particle that round-off put on the
    /// far side back (reflected, as its image would come), and makes a ghost for each
    /// image of a particle within the band of each of the image's planes.
    pub(super) fn remake(&mut self, p: &mut Particles) {
        let keep: Vec<u32> = (0..p.len() as u32).filter(|&k| p.id[k as usize] < self.n_real).collect();
        if keep.len() < p.len() {
            p.select(&keep);
        }
        for k in 0..p.len() {
            let far = (0..2).filter(|&a| self.planes.has(a) && coord(p, k, a) < 0.0);
            let image = far.fold(0u8, |m, a| m | 1 << a);
            if image != 0 {
                reflect(p, k, image);
            }
        }
        let (within, members) = self.within_bands(p, SKIN, None);
        let mut sources = Vec::new();
        let mut ids = Vec::new();
        for image in self.planes.images() {
            for k in Self::within_image(&within, &members, image).collect::<Vec<_>>() {
                sources.push(k);
                ids.push(self.n_real * image as u32 + p.id[k as usize]);
            }
        }
        let first = p.len();
        p.append_copies(&sources);
        for (g, &id) in (first..p.len()).zip(&ids) {
            reflect(p, g, self.image_of(id));
            p.id[g] = id;
        }
    }

    /// After a sort: where each ghost's source is, and which particles lie on a plane.
    /// The lists are held at their length (the ghosts' count is known from the store).
    pub(super) fn index(&mut self, p: &Particles) {
        let slot = crate::particles::slots(&p.id, self.n_real as usize);
        let n = p.len() - self.n_real as usize;
        assert!(p.len() < 1 << INDEX_BITS, "a store of {} particles exceeds the mirror's index", p.len());
        (self.ghosts, self.sources) = (Vec::with_capacity(n), Vec::with_capacity(n));
        self.on_plane.clear();
        for (k, &id) in p.id.iter().enumerate() {
            if id >= self.n_real {
                self.ghosts.push(k as u32);
                self.sources.push(tagged(slot[(id % self.n_real) as usize] as usize, self.image_of(id)));
            } else {
                let on = (0..2).filter(|&a| self.planes.has(a) && coord(p, k, a) == 0.0);
                let axes = on.fold(0u8, |m, a| m | 1 << a);
                if axes != 0 {
                    self.on_plane.push(tagged(k, axes));
                }
            }
        }
        self.on_plane.shrink_to_fit();
    }

    /// Makes every ghost's state its source's image again, after holding the particles
    /// on a plane there: the fields that a pass over the particles changes and that
    /// anything but the ghost's own integration reads (the pair passes, the time step
    /// and the bands). The rest is the ghost's own: its rates come from
    /// [`Mirror::refresh_rates`], its mass, material and id from its making, and its
    /// half-step values and peak pressure are written by its own integration and read
    /// by nothing else. The results are the same bits as with every field copied; the
    /// 1e4 quarter domain's integration passes at 2.0 us take 3.4-4.1 against 4.5 ms a
    /// step (Zen 3, docs/decisions.md).
    pub(super) fn refresh(&self, p: &mut Particles) {
        self.hold_on_plane(p);
        let Particles { x, y, z, vx, vy, vz, h, rho, u, p: pressure, c, p_rho2, .. } = p;
        let fields = [
            (x, Some(0)),
            (y, Some(1)),
            (z, None),
            (vx, Some(0)),
            (vy, Some(1)),
            (vz, None),
            (h, None),
            (rho, None),
            (u, None),
            (pressure, None),
            (c, None),
            (p_rho2, None),
        ];
        self.copy_fields(fields);
    }

    /// [`Mirror::refresh`] and the integrator's own fields (the half-step values and
    /// `drho`, which a slow block's kick re-expresses): after the last pass of a
    /// two-level cycle, where a ghost's block and its source's may take different
    /// kicks, so that the global steps after the cycle start from exact images
    /// ([`Mirror`]).
    pub(super) fn refresh_integrated(&self, p: &mut Particles) {
        self.refresh(p);
        let Particles { vx_half, vy_half, vz_half, u_half, rho_half, h_half, drho, .. } = p;
        let fields = [
            (vx_half, Some(0)),
            (vy_half, Some(1)),
            (vz_half, None),
            (u_half, None),
            (rho_half, None),
            (h_half, None),
            (drho, None),
        ];
        self.copy_fields(fields);
    }

    /// Makes every ghost's rates (`drho`, `a`, `du`, `mu_max`: what a rates pass
    /// writes) its source's image again, after holding the particles on a plane there.
    pub(super) fn refresh_rates(&self, p: &mut Particles) {
        self.hold_on_plane(p);
        let Particles { drho, ax, ay, az, du, mu_max, .. } = p;
        self.copy_fields([(drho, None), (ax, Some(0)), (ay, Some(1)), (az, None), (du, None), (mu_max, None)]);
    }

    /// [`Mirror::copy_from_sources`] for each of `fields` (a field and the axis of its
    /// component, if a vector's), the fields in parallel; a field released for a sort
    /// (empty, as `p_rho2` is then) is left out.
    fn copy_fields<const N: usize>(&self, fields: [(&mut Vec<f32>, Option<usize>); N]) {
        fields.into_par_iter().filter(|(f, _)| !f.is_empty()).for_each(|(f, axis)| self.copy_from_sources(f, axis));
    }

    /// Copies a per-particle value of the store (the Balsara factor) from each source
    /// to its ghosts.
    pub(super) fn refresh_values(&self, values: &mut [f32]) {
        self.copy_from_sources(values, None);
    }

    /// `f` of each ghost from its source's, negated where the ghost's image reflects
    /// the component along `axis`.
    fn copy_from_sources(&self, f: &mut [f32], axis: Option<usize>) {
        for (&g, &t) in self.ghosts.iter().zip(&self.sources) {
            let (s, image) = untagged(t);
            let flip = axis.is_some_and(|a| Planes(image).has(a));
            f[g as usize] = if flip { -f[s] } else { f[s] };
        }
    }

    /// Holds the velocity, acceleration and half-step velocity of the particles on a
    /// plane at zero normal to it.
    fn hold_on_plane(&self, p: &mut Particles) {
        for &t in &self.on_plane {
            let (k, axes) = untagged(t);
            for axis in (0..2).filter(|&a| Planes(axes).has(a)) {
                let [_, v, a, vh] = components(p, axis);
                for f in [v, a, vh] {
                    if let Some(x) = f.get_mut(k) {
                        *x = 0.0;
                    }
                }
            }
        }
    }

    /// Whether a particle without a ghost has come within the band of a plane with the
    /// margin [`ALARM`]: the particles that close need as many ghosts of each image as
    /// they have. `boxes`: the blocks, whose vector boxes let the scan pass over the
    /// particles far from the planes where they hold the current positions (at the
    /// start of a step: the last pass that moved particles was followed by a rates
    /// pass, which updates them).
    pub(super) fn stale(&self, p: &Particles, boxes: &BlockPairs) -> bool {
        let (within, members) = self.within_bands(p, ALARM, Some(boxes));
        self.planes.images().any(|image| {
            let need = Self::within_image(&within, &members, image).count();
            let have = (self.sources.par_iter())
                .with_min_len(1 << 14)
                .filter(|&&t| {
                    let (s, i) = untagged(t);
                    i == image && within[s] & image == image
                })
                .count();
            need > have
        })
    }

    /// For each particle of `p`, the planes (a bit mask of axes) in whose ghosts' band
    /// with `margin` it lies ([`GhostBand`], from the simulated particles), and per
    /// plane the store indices of the particles in its band, ascending (empty for an
    /// axis without a plane).
    fn within_bands(&self, p: &Particles, margin: Margin, boxes: Option<&BlockPairs>) -> (Vec<u8>, [Vec<u32>; 2]) {
        let h_max = largest_h(p);
        let band = |a: usize| match self.planes.has(a) {
            true => GhostBand::new(p, self.n_real, a, h_max, margin, boxes).members(),
            false => Vec::new(),
        };
        let members: [Vec<u32>; 2] = rayon::join(|| band(0), || band(1)).into();
        // In pieces of the store, each from the members within it (they ascend).
        let piece = 1 << 14;
        let mut within = vec![0u8; p.len()];
        within.par_chunks_mut(piece).enumerate().for_each(|(c, w)| {
            let (lo, hi) = ((c * piece) as u32, (c * piece + w.len()) as u32);
            for (a, m) in members.iter().enumerate() {
                let from = m.partition_point(|&k| k < lo);
                m[from..].iter().take_while(|&&k| k < hi).for_each(|&k| w[(k - lo) as usize] |= 1 << a);
            }
        });
        (within, members)
    }

    /// The particles within the bands of every plane of `image`, ascending (as collected):
    /// the members of its first plane's band that lie in the others' too.
    fn within_image<'a>(
        within: &'a [u8],
        members: &'a [Vec<u32>; 2],
        image: u8,
    ) -> impl ParallelIterator<Item = u32> + 'a {
        let first = &members[image.trailing_zeros() as usize];
        first.par_iter().with_min_len(1 << 14).copied().filter(move |&k| within[k as usize] & image == image)
    }
}

/// The largest smoothing length of the store (m), which the bands are measured in.
fn largest_h(p: &Particles) -> f32 {
    p.h.par_iter().copied().reduce(|| 0.0, f32::max)
}

/// Coordinate `axis` (0 = x, 1 = y) of particle `k`.
#[inline]
fn coord(p: &Particles, k: usize, axis: usize) -> f32 {
    if axis == 0 { p.x[k] } else { p.y[k] }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A particle near the plane y = 0 gets one ghost, its mirror image; one far from
    /// it and one on it get none; a refresh makes the ghost the image of the changed
    /// source again.
    #[test]
    fn ghosts_are_images_of_their_sources() {
        let mut p = Particles::zeroed(3);
        p.h.fill(1.0);
        for (k, y) in [0.5f32, 10.0, 0.0].into_iter().enumerate() {
            p.y[k] = y;
            p.x[k] = k as f32;
            p.vy[k] = 2.0;
            p.id[k] = k as u32;
        }
        let mut m = Mirror::new(Planes(2), 3);
        m.remake(&mut p);
        assert_eq!(p.len(), 4);
        assert_eq!((p.y[3], p.vy[3], p.x[3], p.id[3]), (-0.5, -2.0, 0.0, 2 * 3));
        m.index(&p);
        assert_eq!(m.n_ghosts(), 1);
        p.u[0] = 7.0;
        p.y[0] = 0.25;
        m.refresh(&mut p);
        assert_eq!((p.u[3], p.y[3], p.id[3]), (7.0, -0.25, 6));
        assert_eq!(p.vy[2], 0.0, "a particle on the plane moves along it");
        assert!(!m.stale(&p, &BlockPairs::default()));
        p.y[1] = 1.0;
        assert!(m.stale(&p, &BlockPairs::default()), "a particle near the plane without a ghost");
        m.remake(&mut p);
        assert_eq!(p.len(), 5);
    }

    #[test]
    fn weights_count_the_images_off_the_planes() {
        let both = Planes(3);
        assert_eq!([both.weight(1.0, 1.0), both.weight(0.0, 1.0), both.weight(0.0, 0.0)], [4.0, 2.0, 1.0]);
        assert_eq!(Planes(2).weight(1.0, 0.0), 1.0);
        assert_eq!(both.images().collect::<Vec<_>>(), vec![1, 2, 3]);
        assert_eq!(Planes(2).images().collect::<Vec<_>>(), vec![2]);
    }

    /// Through global steps and two-level cycles, a ghost of the vertical smoke impact
    /// on its quarter domain (images about x = 0, y = 0 and both) stays its source's
    /// image to the bit in every field that the integrator evolves or reads (its peak
    /// pressure is its own, and read by nothing), with copies of its state only where
    /// the integration may differ (a cycle) and of its rates after each rates pass.
    #[test]
    fn ghosts_stay_exact_images_through_steps_and_cycles() {
        let mut s = quarter_smoke();
        let (mut global, mut cycles) = (0, 0);
        for _ in 0..60 {
            let before = s.step;
            s.advance(1.0).unwrap();
            if s.step == before + 1 {
                global += 1
            } else {
                cycles += 1
            }
            let m = s.mirror.as_ref().unwrap();
            let p = &s.p;
            let fields: [(&str, &Vec<f32>, Option<usize>); 23] = [
                ("x", &p.x, Some(0)),
                ("y", &p.y, Some(1)),
                ("z", &p.z, None),
                ("vx", &p.vx, Some(0)),
                ("vy", &p.vy, Some(1)),
                ("vz", &p.vz, None),
                ("vx_half", &p.vx_half, Some(0)),
                ("vy_half", &p.vy_half, Some(1)),
                ("vz_half", &p.vz_half, None),
                ("ax", &p.ax, Some(0)),
                ("ay", &p.ay, Some(1)),
                ("az", &p.az, None),
                ("u", &p.u, None),
                ("u_half", &p.u_half, None),
                ("rho", &p.rho, None),
                ("rho_half", &p.rho_half, None),
                ("h", &p.h, None),
                ("h_half", &p.h_half, None),
                ("drho", &p.drho, None),
                ("du", &p.du, None),
                ("p", &p.p, None),
                ("c", &p.c, None),
                ("p_rho2", &p.p_rho2, None),
            ];
            for (&g, &t) in m.ghosts.iter().zip(&m.sources) {
                let (src, image) = untagged(t);
                for (name, f, axis) in fields {
                    let flip = axis.is_some_and(|a| Planes(image).has(a));
                    let want = if flip { -f[src] } else { f[src] };
                    assert_eq!(
                        f[g as usize].to_bits(),
                        want.to_bits(),
                        "{name} of ghost {} at step {}",
                        p.id[g as usize],
                        s.step
                    );
                }
            }
        }
        assert!(global > 0 && cycles > 0, "{global} global steps and {cycles} cycles");
        let m = s.mirror.as_ref().unwrap();
        let images: std::collections::BTreeSet<u8> = m.sources.iter().map(|&t| untagged(t).1).collect();
        assert_eq!(images.into_iter().collect::<Vec<_>>(), [1, 2, 3], "ghosts of every image");
    }

    /// The vertical smoke impact on its quarter domain (planes x = 0 and y = 0).
    fn quarter_smoke() -> crate::solver::Solver {
        use crate::config::Config;
        use crate::physics::materials::MaterialLibrary;
        let text =
            std::fs::read_to_string("configs/smoke.toml").unwrap().replace("angle_deg = 45.0", "angle_deg = 90.0");
        let text = format!("{text}\n[symmetry]\nplanes = [\"x\", \"y\"]\n");
        let (cfg, lib) = Config::parse(&text, std::path::Path::new("smoke.toml"), &MaterialLibrary::builtin()).unwrap();
        let setup = crate::setup::Setup::from_config(&cfg, &lib).with_planes(cfg.planes()).unwrap();
        crate::solver::Solver::new(&setup, &cfg.sph)
    }

    /// At the start of each step the bands from the blocks' vector boxes (the far
    /// vectors passed over) hold the same particles as those from a scan of the whole
    /// store, for both planes, in small blocks that leave many vectors far from them.
    #[test]
    fn the_check_over_the_near_vectors_finds_the_bands_of_the_whole_store() {
        let mut s = quarter_smoke();
        s.params.block_size = 64;
        s.sort();
        let mut passed_over = 0;
        for _ in 0..30 {
            s.advance(1.0).unwrap();
            let m = s.mirror.as_ref().unwrap();
            assert!(s.blocks.has_boxes(s.p.len()), "the boxes of the current partition at step {}", s.step);
            let h_max = largest_h(&s.p);
            for axis in 0..2 {
                let band = |boxes| GhostBand::new(&s.p, m.n_real, axis, h_max, ALARM, boxes).members();
                assert_eq!(band(Some(&s.blocks)), band(None), "plane {axis} at step {}", s.step);
            }
            let depth = (2.0 + ALARM.h) * h_max;
            let far = (0..s.blocks.n_blocks()).flat_map(|b| s.blocks.vector_boxes(b)).filter(|v| v.lo[1] >= depth);
            passed_over += far.count();
        }
        assert!(passed_over > 0, "some vectors lie beyond the slab");
    }
}
