//! The particle store: a structure of arrays, one `Vec` per field, kept in Morton order.
//!
//! One table ([`FIELDS`]) names every field with its type, unit and whether snapshots
//! carry it; the same macro generates the struct, the table, and the permutation that
//! re-sorts every field at once. Adding a field is one line.

use bytemuck::Pod;
use rayon::prelude::*;

/// Element type of a field.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Dtype {
    /// 32-bit float.
    F32,
    /// 32-bit unsigned.
    U32,
    /// 8-bit unsigned.
    U8,
}

impl Dtype {
    /// Name as in numpy (`<f4`, `<u4`, `u1`).
    pub fn numpy(self) -> &'static str {
        match self {
            Dtype::F32 => "<f4",
            Dtype::U32 => "<u4",
            Dtype::U8 => "u1",
        }
    }
    /// Short name (`f32`, `u32`, `u8`).
    pub fn name(self) -> &'static str {
        match self {
            Dtype::F32 => "f32",
            Dtype::U32 => "u32",
            Dtype::U8 => "u8",
        }
    }
    /// Bytes per element.
    pub fn size(self) -> usize {
        match self {
            Dtype::F32 | Dtype::U32 => 4,
            Dtype::U8 => 1,
        }
    }
}

/// Rust types that can be particle fields.
pub trait FieldType: Pod + Default + Send + Sync {
    /// The matching [`Dtype`].
    const DTYPE: Dtype;
}
impl FieldType for f32 {
    const DTYPE: Dtype = Dtype::F32;
}
impl FieldType for u32 {
    const DTYPE: Dtype = Dtype::U32;
}
impl FieldType for u8 {
    const DTYPE: Dtype = Dtype::U8;
}

/// One row of the field table.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct FieldInfo {
    /// Name (the physics symbol).
    pub name: &'static str,
    /// Element type.
    pub dtype: Dtype,
    /// SI unit.
    pub unit: &'static str,
    /// Whether snapshots carry it.
    pub in_snapshot: bool,
}

/// The speed (m/s) of a particle at height `z` (m) with velocity `v` (m/s) if it is
/// ejecta, `None` otherwise: above the pre-impact surface `z = 0`, moving up
/// (`v_z > 0`, so that the incoming projectile is not counted) and faster than `v_min`
/// (m/s). The one definition behind the log's `n_ejecta` and every analysis.
#[inline]
pub fn ejecta_speed(z: f32, v: [f32; 3], v_min: f64) -> Option<f64> {
    let [vx, vy, vz] = v.map(|c| c as f64);
    let v2 = vx * vx + vy * vy + vz * vz;
    (z > 0.0 && vz > 0.0 && v2 > v_min * v_min).then(|| v2.sqrt())
}

macro_rules! particle_fields {
    ($( $name:ident : $ty:ty, $unit:literal, $snap:literal, $doc:literal; )*) => {
        /// All particles, one `Vec` per field (see [`FIELDS`]).
        #[derive(Clone, Debug, Default, PartialEq)]
        pub struct Particles {
            $( #[doc = $doc] pub $name: Vec<$ty>, )*
        }

        /// The field table: name, type, unit, snapshot flag, in declaration order.
        pub const FIELDS: &[FieldInfo] = &[
            $( FieldInfo { name: stringify!($name), dtype: <$ty as FieldType>::DTYPE, unit: $unit, in_snapshot: $snap }, )*
        ];

        impl Particles {
            /// `n` particles with every field zero.
            pub fn zeroed(n: usize) -> Self {
                Self { $( $name: vec![<$ty>::default(); n], )* }
            }

            /// Reorders every field so that new index `k` holds old index `perm[k]`,
            /// through one reusable scratch buffer; released scratch fields
            /// ([`Particles::release_step_scratch`]) are left out.
            pub fn permute(&mut self, perm: &[u32], scratch: &mut Vec<u32>) {
                $( if !self.$name.is_empty() { permute_field(&mut self.$name, perm, scratch); } )*
            }

            /// Frees the fields snapshots do not carry: the integrator's half-step
            /// values and `p_rho2`, written by each step before it reads them and dead
            /// between steps. A re-sort runs in their place
            /// ([`Particles::restore_step_scratch`] gives them back).
            pub fn release_step_scratch(&mut self) {
                $( if !$snap { self.$name = Vec::new(); } )*
            }

            /// The fields [`Particles::release_step_scratch`] freed, zero, for `n`
            /// particles (zeroed pages: memory is touched only where a step writes).
            pub fn restore_step_scratch(&mut self) {
                let n = self.len();
                $( if !$snap { self.$name = vec![<$ty>::default(); n]; } )*
            }

            /// Keeps the particles `idx`, in that order (released fields stay empty).
            pub fn select(&mut self, idx: &[u32]) {
                $( if !self.$name.is_empty() {
                    self.$name = idx.par_iter().map(|&k| self.$name[k as usize]).collect();
                } )*
            }

            /// Appends a copy of each particle of `idx` (released fields stay empty).
            pub fn append_copies(&mut self, idx: &[u32]) {
                $( if !self.$name.is_empty() {
                    let copies: Vec<$ty> = idx.iter().map(|&k| self.$name[k as usize]).collect();
                    self.$name.extend(copies);
                } )*
            }

            /// The bytes of field `name`, in the store's current order.
            pub fn field_bytes(&self, name: &str) -> Option<&[u8]> {
                match name {
                    $( stringify!($name) => Some(bytemuck::cast_slice(&self.$name)), )*
                    _ => None,
                }
            }

            /// Mutable bytes of field `name`.
            pub fn field_bytes_mut(&mut self, name: &str) -> Option<&mut [u8]> {
                match name {
                    $( stringify!($name) => Some(bytemuck::cast_slice_mut(&mut self.$name)), )*
                    _ => None,
                }
            }
        }
    };
}

particle_fields! {
    x: f32, "m", true, "Position x (m).";
    y: f32, "m", true, "Position y (m).";
    z: f32, "m", true, "Position z (m).";
    vx: f32, "m/s", true, "Velocity x (m/s).";
    vy: f32, "m/s", true, "Velocity y (m/s).";
    vz: f32, "m/s", true, "Velocity z (m/s).";
    ax: f32, "m/s^2", true, "Acceleration x (m/s^2).";
    ay: f32, "m/s^2", true, "Acceleration y (m/s^2).";
    az: f32, "m/s^2", true, "Acceleration z (m/s^2).";
    rho: f32, "kg/m^3", true, "Density (kg/m^3).";
    drho: f32, "kg/m^3/s", true, "Density rate (kg/m^3/s).";
    u: f32, "J/kg", true, "Specific internal energy (J/kg).";
    du: f32, "J/kg/s", true, "Energy rate (J/kg/s).";
    h: f32, "m", true, "Smoothing length (m).";
    p: f32, "Pa", true, "Pressure from the EOS, before the tension floor (Pa).";
    c: f32, "m/s", true, "Sound speed (m/s).";
    p_peak: f32, "Pa", true, "Highest pressure reached so far (Pa).";
    m: f32, "kg", true, "Mass (kg).";
    mu_max: f32, "m/s", true, "max_j |mu_ij| of the last force evaluation (m/s).";
    vx_half: f32, "m/s", false, "Half-step velocity x of the integrator (m/s).";
    vy_half: f32, "m/s", false, "Half-step velocity y (m/s).";
    vz_half: f32, "m/s", false, "Half-step velocity z (m/s).";
    u_half: f32, "J/kg", false, "Half-step energy (J/kg).";
    rho_half: f32, "kg/m^3", false, "Half-step density (kg/m^3).";
    h_half: f32, "m", false, "Half-step smoothing length (m).";
    p_rho2: f32, "m^5/(kg s^2)", false, "P/rho^2 with the floored pressure, for the pair loop.";
    id: u32, "", true, "Particle id: its index in creation order (and in snapshots).";
    mat: u8, "", true, "Material index into the run's material list.";
}

fn permute_field<T: FieldType>(field: &mut Vec<T>, perm: &[u32], scratch: &mut Vec<u32>) {
    let n = field.len();
    debug_assert_eq!(perm.len(), n);
    match bytemuck::try_cast_vec::<u32, T>(std::mem::take(scratch)) {
        // A 4-byte field: gather into the scratch buffer and swap the two, so that the
        // field's old buffer becomes the next scratch. Copying back instead took 28-35
        // against 22-23 ms for the 29 fields at n_imp = 1e4.
        Ok(mut tmp) => {
            tmp.resize(n, T::default());
            tmp.par_iter_mut().zip(perm.par_iter()).for_each(|(t, &p)| *t = field[p as usize]);
            std::mem::swap(field, &mut tmp);
            *scratch = bytemuck::cast_vec(tmp);
        }
        // A narrower field (u8): gather into the front of the scratch buffer, copy back.
        Err((_, mut buf)) => {
            let tmp = gather_into(field, perm, &mut buf);
            field.copy_from_slice(tmp);
            *scratch = buf;
        }
    }
}

/// The store index of each id `0..n` in `ids` (0 for an id the store lacks; ids `n` and
/// above, such as mirror ghosts', left out).
pub fn slots(ids: &[u32], n: usize) -> Vec<u32> {
    let mut slot = vec![0u32; n];
    for (k, &id) in ids.iter().enumerate() {
        if let Some(s) = slot.get_mut(id as usize) {
            *s = k as u32;
        }
    }
    slot
}

/// `src[idx[k]]` for every `k`, gathered in parallel into the front of `buf` (resized to
/// `idx.len()` words), which holds any field type: each is at most 4 bytes with
/// alignment at most 4.
pub fn gather_into<'b, T: FieldType>(src: &[T], idx: &[u32], buf: &'b mut Vec<u32>) -> &'b mut [T] {
    let n = idx.len();
    buf.resize(n, 0);
    let out = &mut bytemuck::cast_slice_mut::<u32, T>(buf.as_mut_slice())[..n];
    out.par_iter_mut().zip(idx.par_iter()).for_each(|(o, &k)| *o = src[k as usize]);
    out
}

impl Particles {
    /// Number of particles.
    pub fn len(&self) -> usize {
        self.x.len()
    }

    /// Whether there are none.
    pub fn is_empty(&self) -> bool {
        self.x.is_empty()
    }

    /// Whether `i != j` interact: `|r_i - r_j| < h_i + h_j` (= 2 h_ij, the kernel support).
    pub fn within_reach(&self, i: usize, j: usize) -> bool {
        let d2 = (self.x[i] - self.x[j]).powi(2) + (self.y[i] - self.y[j]).powi(2) + (self.z[i] - self.z[j]).powi(2);
        let reach = self.h[i] + self.h[j];
        i != j && d2 < reach * reach
    }

    /// Bytes held per particle by the store (every field).
    pub fn bytes_per_particle() -> usize {
        FIELDS.iter().map(|f| f.dtype.size()).sum()
    }

    /// Bytes per particle of the step's scratch fields ([`Particles::release_step_scratch`]).
    pub fn step_scratch_bytes_per_particle() -> usize {
        FIELDS.iter().filter(|f| !f.in_snapshot).map(|f| f.dtype.size()).sum()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn permute_reorders_every_field() {
        let mut p = Particles::zeroed(5);
        for k in 0..5 {
            p.x[k] = k as f32;
            p.id[k] = 10 + k as u32;
            p.mat[k] = k as u8;
        }
        let perm = [4u32, 2, 0, 1, 3];
        p.permute(&perm, &mut Vec::new());
        assert_eq!(p.x, vec![4.0, 2.0, 0.0, 1.0, 3.0]);
        assert_eq!(p.id, vec![14, 12, 10, 11, 13]);
        assert_eq!(p.mat, vec![4, 2, 0, 1, 3]);
        assert_eq!(FIELDS.len(), 28);
        assert!(FIELDS.iter().all(|f| p.field_bytes(f.name).is_some()));
    }

    /// A sort without the step scratch moves every snapshot field and frees the rest.
    #[test]
    fn the_step_scratch_is_released_and_restored() {
        let mut p = Particles::zeroed(3);
        p.x = vec![1.0, 2.0, 3.0];
        p.vx_half = vec![7.0; 3];
        p.release_step_scratch();
        for f in FIELDS {
            assert_eq!(p.field_bytes(f.name).unwrap().is_empty(), !f.in_snapshot, "{}", f.name);
        }
        p.permute(&[2, 0, 1], &mut Vec::new());
        assert_eq!(p.x, vec![3.0, 1.0, 2.0]);
        p.restore_step_scratch();
        assert_eq!((p.vx_half.clone(), p.p_rho2.len()), (vec![0.0; 3], 3));
        assert_eq!(Particles::step_scratch_bytes_per_particle(), 28);
    }
}
