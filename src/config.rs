//! Run configuration: TOML in labelled units (`_mm`, `_km_s`, `_us`, `_gpa`, `_mj_kg`),
//! every key known (`deny_unknown_fields`), every value validated with an error that
//! names the key.
//!
//! A config describes either the paper's impact geometry in an `[impact]` table, or a
//! list of general `[[body]]` tables on a lattice of given spacing (the verification
//! cases), or both. Materials are named from the built-in library, a `--materials` file,
//! or inline `[[material]]` tables.

use crate::physics::materials::{MaterialLibrary, MaterialSpec};
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// What is wrong with a config.
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    /// The file cannot be read.
    #[error("cannot read config {path}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The OS error.
        source: std::io::Error,
    },
    /// Not TOML, an unknown key, or a value of the wrong type.
    #[error("config {path}: {message}")]
    Parse {
        /// The file.
        path: PathBuf,
        /// The parser's message, with the line.
        message: String,
    },
    /// A value out of range.
    #[error("key {key}: {reason}")]
    Invalid {
        /// The key, dotted (`impact.angle_deg`).
        key: String,
        /// Why.
        reason: String,
    },
    /// A material problem.
    #[error(transparent)]
    Material(#[from] crate::physics::materials::MaterialError),
    /// A value or material problem in the file `path`.
    #[error("config {path}: {problem}")]
    In {
        /// The file.
        path: PathBuf,
        /// What is wrong (its message; not a `source`, so that it is printed once).
        problem: Box<ConfigError>,
    },
}

fn invalid(key: impl Into<String>, reason: impl Into<String>) -> ConfigError {
    ConfigError::Invalid { key: key.into(), reason: reason.into() }
}

/// `v` if finite, else the error naming `key`.
fn finite(key: &str, v: f64) -> Result<f64, ConfigError> {
    if v.is_finite() { Ok(v) } else { Err(invalid(key, format!("must be a finite number, got {v}"))) }
}

/// `v` if finite and positive, else the error naming `key`.
fn positive(key: &str, v: f64) -> Result<f64, ConfigError> {
    if finite(key, v)? > 0.0 { Ok(v) } else { Err(invalid(key, format!("must be positive, got {v}"))) }
}

/// `v` if finite and in `[lo, hi]`, else the error naming `key` and the range.
fn within(key: &str, v: f64, lo: f64, hi: f64) -> Result<f64, ConfigError> {
    if (lo..=hi).contains(&finite(key, v)?) {
        Ok(v)
    } else {
        Err(invalid(key, format!("must be in [{lo}, {hi}], got {v}")))
    }
}

/// Every component of `v` finite.
fn finite3(key: &str, v: &[f64; 3]) -> Result<(), ConfigError> {
    for (axis, c) in v.iter().enumerate() {
        finite(&format!("{key}[{axis}]"), *c)?;
    }
    Ok(())
}

/// A whole run.
#[derive(Clone, Debug, Deserialize, Serialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct Config {
    /// Times.
    pub run: RunSection,
    /// SPH parameters.
    #[serde(default)]
    pub sph: SphSection,
    /// Output cadence.
    #[serde(default)]
    pub output: OutputSection,
    /// The paper's impact geometry (projectile sphere on a half-sphere target).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub impact: Option<ImpactSection>,
    /// Lattice spacing for `[[body]]` lists (an `[impact]` derives it from `n_imp`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub lattice: Option<LatticeSection>,
    /// General bodies.
    #[serde(default, rename = "body", skip_serializing_if = "Vec::is_empty")]
    pub bodies: Vec<BodySpec>,
    /// Mirror planes: simulate one side of them.
    #[serde(default, skip_serializing_if = "SymmetrySection::is_empty")]
    pub symmetry: SymmetrySection,
    /// Inline materials (added to the built-in library; a name already taken must keep its definition).
    #[serde(default, rename = "material", skip_serializing_if = "Vec::is_empty")]
    pub materials: Vec<MaterialSpec>,
}

/// `[symmetry]`: mirror planes (docs/physics.md section 4).
#[derive(Clone, Debug, Default, Deserialize, Serialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct SymmetrySection {
    /// `"x"` (the plane x = 0) and/or `"y"` (y = 0): the run simulates the side
    /// `x >= 0` / `y >= 0` and its files hold the full domain.
    pub planes: Vec<String>,
}

impl SymmetrySection {
    fn is_empty(&self) -> bool {
        self.planes.is_empty()
    }
}

/// `[run]`.
#[derive(Clone, Debug, Deserialize, Serialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct RunSection {
    /// Start time (us); the paper starts at -0.2 us (first contact is t = 0).
    #[serde(default = "default_t_start")]
    pub t_start_us: f64,
    /// End time (us).
    pub t_end_us: f64,
}

fn default_t_start() -> f64 {
    -0.2
}

/// Where density comes from.
#[derive(Clone, Copy, Debug, Default, Deserialize, Serialize, PartialEq, Eq)]
#[serde(rename_all = "snake_case")]
pub enum DensityMethod {
    /// Integrated `drho/dt` (docs/physics.md section 1), from the start `initial_density`.
    #[default]
    Continuity,
    /// `rho_i = sum_j m_j W(r_ij, h_i)` each step, with `h_i = eta (m_i/rho_i)^(1/3)`:
    /// for gas tests, where a continuity density can fall below zero in a blast cavity.
    Summation,
}

/// The form of the continuity equation (with `density = "continuity"`).
#[derive(Clone, Copy, Debug, Default, Deserialize, Serialize, PartialEq, Eq)]
#[serde(rename_all = "snake_case")]
pub enum ContinuityForm {
    /// `drho_i/dt = sum_j m_j (rho_i/rho_j)^k v_ij . grad W` with `k = 0` where the pair
    /// closes and `k = 1` where it opens (docs/physics.md): the kernel sum's derivative in
    /// compression, the volume form's decay in expansion.
    #[default]
    Hybrid,
    /// `drho_i/dt = rho_i sum_j (m_j/rho_j) v_ij . grad W` (`-rho div v`): an expanding
    /// particle's density decays, never reaches zero; over-compresses behind a strong
    /// shock.
    Volume,
    /// `drho_i/dt = sum_j m_j v_ij . grad W` (docs/physics.md): runs the density of sparse
    /// vapour to zero at n_imp = 1e5 once `h` sits at its clamp.
    Standard,
}

/// Where a continuity density starts.
#[derive(Clone, Copy, Debug, Default, Deserialize, Serialize, PartialEq, Eq)]
#[serde(rename_all = "snake_case")]
pub enum InitialDensity {
    /// Each particle's kernel sum as a share of the fullest sum among the particles of
    /// its kind (material, mass, `h0` and body density), times the body density, with
    /// `h` scaled as `rho^(-1/3)` (`solver::Solver::from_setup`): a free-surface
    /// particle starts at the density its neighbours give it, so that a contact that
    /// closes from a gap reaches full density when the bodies touch, not before.
    #[default]
    KernelSum,
    /// The body density everywhere: a free-surface particle starts as full as an
    /// interior one, and the kernel overlap of a body that arrives later counts as
    /// compression.
    Uniform,
}

/// How a pair's work is split in the energy equation (both conserve energy exactly).
#[derive(Clone, Copy, Debug, Default, Deserialize, Serialize, PartialEq, Eq)]
#[serde(rename_all = "snake_case")]
pub enum EnergyEquation {
    /// `1/2 (P_i/rho_i^2 + P_j/rho_j^2)`: the paper's code family.
    #[default]
    Symmetric,
    /// `P_i/rho_i^2` only: never cools a cold particle next to a hot one.
    Asymmetric,
}

/// `[sph]`.
#[derive(Clone, Debug, Deserialize, Serialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct SphSection {
    /// `h0 = eta (m/rho)^(1/3)`.
    pub eta: f64,
    /// Lower clamp of `h` in units of each particle's `h0`.
    pub h_min_factor: f64,
    /// Upper clamp of `h` in units of `h0`.
    pub h_max_factor: f64,
    /// Viscosity `alpha` (paper `a1`).
    pub alpha: f64,
    /// Viscosity `beta` (paper `a2`).
    pub beta: f64,
    /// Courant number.
    pub c_cfl: f64,
    /// Acceleration time-step coefficient.
    pub c_acc: f64,
    /// Pressures below this (GPa) are raised to it before the force (no tension).
    pub pressure_floor_gpa: f64,
    /// Speed above which a particle above `z = 0` moving up counts as ejecta (km/s).
    pub ejecta_speed_km_s: f64,
    /// Particles per neighbour block (a multiple of the SIMD lane count).
    pub block_size: usize,
    /// Most steps between Morton re-sorts; sooner once the order has decayed by the
    /// cost of a sort (see `solver::Resort`).
    pub sort_interval: usize,
    /// Whether blocks of particles that allow two or three times the smallest step take
    /// one step while the others take two or three (`solver::Solver::advance`); continuity density only,
    /// `summation` always takes global steps.
    pub two_level_steps: bool,
    /// `"continuity"` (default) or `"summation"` (gas tests).
    pub density: DensityMethod,
    /// `"symmetric"` (default) or `"asymmetric"`.
    pub energy_equation: EnergyEquation,
    /// `"hybrid"` (default), `"volume"` or `"standard"`.
    pub continuity: ContinuityForm,
    /// `"kernel_sum"` (default) or `"uniform"`: where a continuity density starts.
    pub initial_density: InitialDensity,
    /// Artificial conductivity coefficient `alpha_u` (Price 2008); 0 (default) is off.
    pub conductivity: f64,
    /// The Balsara (1995) switch on the viscosity (default off).
    pub balsara: bool,
    /// Steps between kernel-sum re-initialisations of a continuity density
    /// (`solver::Solver::reinit_density`); 0 is never.
    pub density_reinit_steps: u64,
}

impl Default for SphSection {
    fn default() -> Self {
        Self {
            eta: 1.2,
            h_min_factor: 0.5,
            h_max_factor: 3.0,
            alpha: 1.0,
            beta: 2.0,
            c_cfl: 0.3,
            c_acc: 0.25,
            pressure_floor_gpa: 0.0,
            ejecta_speed_km_s: 0.5,
            block_size: 256,
            sort_interval: 100,
            two_level_steps: true,
            density: DensityMethod::Continuity,
            energy_equation: EnergyEquation::Symmetric,
            continuity: ContinuityForm::Hybrid,
            initial_density: InitialDensity::KernelSum,
            conductivity: 0.0,
            balsara: false,
            density_reinit_steps: 0,
        }
    }
}

/// `[output]`.
#[derive(Clone, Debug, Deserialize, Serialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct OutputSection {
    /// Simulated time between snapshots (us); the camera's frame interval.
    pub snapshot_interval_us: f64,
    /// The fields the snapshots hold; without (the default) every field, so that each
    /// snapshot is also a restart point. With a list, the full state goes to one
    /// restart file, `RUN/restart.ejs`, every `restart_interval_us` and at the end.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub fields: Option<Vec<String>>,
    /// With `fields`: simulated time between restart files (us).
    pub restart_interval_us: f64,
    /// The particle histories (`history.ejh`).
    pub history: HistorySection,
}

impl Default for OutputSection {
    fn default() -> Self {
        Self { snapshot_interval_us: 0.2, fields: None, restart_interval_us: 1.0, history: HistorySection::default() }
    }
}

impl OutputSection {
    /// Snapshots every how many outputs a restart file is written (with `fields`).
    pub fn restart_every(&self) -> usize {
        ((self.restart_interval_us / self.snapshot_interval_us).round() as usize).max(1)
    }
}

/// `[output.history]`: which particles get a frame every `every_steps` steps. The
/// selection is made on the initial state: `ids` if given, else every particle that
/// passes the optional `body`, `material` and box filters, then every `stride`-th.
#[derive(Clone, Debug, Deserialize, Serialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct HistorySection {
    /// Steps between frames; 0 writes no history.
    pub every_steps: u64,
    /// Explicit particle ids (overrides the filters).
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub ids: Vec<u32>,
    /// Only particles of this body (`projectile`, `target`, or a `[[body]]` name).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub body: Option<String>,
    /// Only particles of this material.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub material: Option<String>,
    /// `[[x0, x1], [y0, y1], [z0, z1]]` in mm (inf allowed).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub box_mm: Option<[[f64; 2]; 3]>,
    /// The same box in lattice layers (a/2, the spacing of lattice planes).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub box_layers: Option<[[f64; 2]; 3]>,
    /// Keep every `stride`-th selected particle.
    pub stride: usize,
}

impl Default for HistorySection {
    /// The X-Z cross-section (the lattice plane y = 0) down to 15 layers below the
    /// surface: the near-surface particles of the paper's Figs. 15 and S16.
    fn default() -> Self {
        Self {
            every_steps: 1,
            ids: Vec::new(),
            body: None,
            material: None,
            box_mm: None,
            box_layers: Some([[f64::NEG_INFINITY, f64::INFINITY], [-0.5, 0.5], [-15.0, f64::INFINITY]]),
            stride: 1,
        }
    }
}

/// `[impact]`: the geometry of the paper's section 2.2.
#[derive(Clone, Debug, Deserialize, Serialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct ImpactSection {
    /// Projectile material.
    #[serde(default = "default_material")]
    pub projectile_material: String,
    /// Target material.
    #[serde(default = "default_material")]
    pub target_material: String,
    /// Projectile radius (mm).
    #[serde(default = "default_rp")]
    pub projectile_radius_mm: f64,
    /// Target half-sphere radius (mm).
    #[serde(default = "default_rt")]
    pub target_radius_mm: f64,
    /// Impact speed (km/s).
    pub speed_km_s: f64,
    /// Impact angle from the surface (degrees, in (0, 90]).
    pub angle_deg: f64,
    /// Particles in the projectile; sets the lattice `a = (4 V_p / n_imp)^(1/3)`.
    pub n_imp: f64,
    /// Centre of the target's flat face (mm); default origin (90 deg) or `(-d_p, 0, 0)`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub target_centre_mm: Option<[f64; 3]>,
}

fn default_material() -> String {
    "polycarbonate".into()
}
fn default_rp() -> f64 {
    2.4
}
fn default_rt() -> f64 {
    12.0
}

/// `[lattice]`.
#[derive(Clone, Debug, Deserialize, Serialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct LatticeSection {
    /// FCC cube side `a` (mm); four particles per cube.
    pub spacing_mm: f64,
}

/// The shape of a body.
#[derive(Clone, Copy, Debug, Deserialize, Serialize, PartialEq, Eq)]
#[serde(rename_all = "snake_case")]
pub enum Shape {
    /// Ball of `radius_mm` about `centre_mm`.
    Sphere,
    /// Lower half of a ball: flat face up at `centre_mm`.
    HalfSphere,
    /// Axis-aligned box from `min_mm` to `max_mm`.
    Box,
}

/// `[[body]]`.
#[derive(Clone, Debug, Deserialize, Serialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct BodySpec {
    /// Label (used in messages).
    pub name: String,
    /// Shape.
    pub shape: Shape,
    /// Material name.
    pub material: String,
    /// Centre (sphere, half-sphere), mm.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub centre_mm: Option<[f64; 3]>,
    /// Radius (sphere, half-sphere), mm.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub radius_mm: Option<f64>,
    /// Lower corner (box), mm.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub min_mm: Option<[f64; 3]>,
    /// Upper corner (box), mm.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub max_mm: Option<[f64; 3]>,
    /// A lattice site (mm); default: the centre (sphere), `a/4` below the flat face
    /// (half-sphere), `a/4` inside the lower corner (box).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub lattice_origin_mm: Option<[f64; 3]>,
    /// Initial velocity (km/s).
    #[serde(default)]
    pub velocity_km_s: [f64; 3],
    /// Initial specific internal energy (MJ/kg).
    #[serde(default)]
    pub u_mj_kg: f64,
    /// Initial density (kg/m^3); default the material's `rho0` (required for a gas).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub rho_kg_m3: Option<f64>,
}

impl SphSection {
    fn validate(&self) -> Result<(), ConfigError> {
        // The neighbour count grows as eta^3 and as h_max_factor^3: beyond these bounds a
        // step holds thousands of neighbours per particle and the run does not end.
        within("sph.eta", self.eta, 0.8, 3.0)?;
        positive("sph.h_min_factor", self.h_min_factor)?;
        within("sph.h_max_factor", self.h_max_factor, 1.0, 10.0)?;
        if self.h_min_factor > 1.0 || self.h_max_factor < 1.0 {
            return Err(invalid("sph.h_min_factor", "the clamp [h_min_factor, h_max_factor] must contain 1"));
        }
        for (k, v) in [
            ("sph.alpha", self.alpha),
            ("sph.beta", self.beta),
            ("sph.ejecta_speed_km_s", self.ejecta_speed_km_s),
            ("sph.conductivity", self.conductivity),
        ] {
            if finite(k, v)? < 0.0 {
                return Err(invalid(k, format!("must be >= 0, got {v}")));
            }
        }
        // A Courant factor above 1 is unstable.
        positive("sph.c_cfl", self.c_cfl)?;
        within("sph.c_cfl", self.c_cfl, 0.0, 1.0)?;
        positive("sph.c_acc", self.c_acc)?;
        within("sph.c_acc", self.c_acc, 0.0, 1.0)?;
        finite("sph.pressure_floor_gpa", self.pressure_floor_gpa)?;
        let lanes = ejecta_kernels::simd::LANES;
        let most = lanes * crate::neighbours::MAX_BLOCK_VECTORS;
        if self.block_size == 0 || !self.block_size.is_multiple_of(lanes) || self.block_size > most {
            return Err(invalid(
                "sph.block_size",
                format!("must be a multiple of {lanes} from {lanes} to {most}, got {}", self.block_size),
            ));
        }
        if self.sort_interval == 0 {
            return Err(invalid("sph.sort_interval", "must be at least 1"));
        }
        if self.density_reinit_steps > 0 && self.density == DensityMethod::Summation {
            return Err(invalid(
                "sph.density_reinit_steps",
                "re-initialises a continuity density; summation density has none",
            ));
        }
        Ok(())
    }
}

impl HistorySection {
    /// Checks the selection against the config's body `names` and materials.
    fn validate(&self, names: &[&str], lib: &MaterialLibrary) -> Result<(), ConfigError> {
        if self.stride == 0 {
            return Err(invalid("output.history.stride", "must be at least 1"));
        }
        if self.box_mm.is_some() && self.box_layers.is_some() {
            return Err(invalid("output.history.box_mm", "give box_mm or box_layers, not both"));
        }
        for (key, b) in [("output.history.box_mm", self.box_mm), ("output.history.box_layers", self.box_layers)] {
            for r in b.iter().flatten() {
                if r[0].is_nan() || r[1].is_nan() || r[0] > r[1] {
                    return Err(invalid(key, format!("each range must be [low, high] with low <= high, got {r:?}")));
                }
            }
        }
        if let Some(m) = &self.material {
            lib.get(m).map_err(|e| invalid("output.history.material", e.to_string()))?;
        }
        if let Some(b) = &self.body
            && !names.contains(&b.as_str())
        {
            return Err(invalid("output.history.body", format!("no body '{b}' (bodies: {})", names.join(", "))));
        }
        Ok(())
    }
}

impl ImpactSection {
    /// Checks the impact and fills the target centre's default.
    fn validate(&mut self, lib: &MaterialLibrary) -> Result<(), ConfigError> {
        for (key, name) in [
            ("impact.projectile_material", &self.projectile_material),
            ("impact.target_material", &self.target_material),
        ] {
            let m = lib.get(name).map_err(|e| invalid(key, e.to_string()))?;
            if m.rho0().is_none() {
                return Err(invalid(key, format!("'{}' has no reference density (a gas)", m.name)));
            }
        }
        positive("impact.projectile_radius_mm", self.projectile_radius_mm)?;
        positive("impact.target_radius_mm", self.target_radius_mm)?;
        positive("impact.speed_km_s", self.speed_km_s)?;
        let angle = finite("impact.angle_deg", self.angle_deg)?;
        if !(angle > 0.0 && angle <= 90.0) {
            return Err(invalid("impact.angle_deg", format!("must be in (0, 90], got {angle}")));
        }
        if finite("impact.n_imp", self.n_imp)? < 100.0 {
            return Err(invalid("impact.n_imp", format!("must be at least 100, got {}", self.n_imp)));
        }
        let centre = self.target_centre_mm.unwrap_or(if angle == 90.0 {
            [0.0; 3]
        } else {
            [-2.0 * self.projectile_radius_mm, 0.0, 0.0]
        });
        finite3("impact.target_centre_mm", &centre)?;
        self.target_centre_mm = Some(centre);
        Ok(())
    }
}

impl BodySpec {
    /// Checks body `k` (its keys are named `body[k].key`).
    fn validate(&self, k: usize, lib: &MaterialLibrary) -> Result<(), ConfigError> {
        let key = |f: &str| format!("body[{k}].{f}");
        let m = lib.get(&self.material).map_err(|e| invalid(key("material"), e.to_string()))?;
        if self.rho_kg_m3.is_none() && m.rho0().is_none() {
            return Err(invalid(key("rho_kg_m3"), format!("is required: material '{}' is a gas", m.name)));
        }
        if let Some(r) = self.rho_kg_m3 {
            positive(&key("rho_kg_m3"), r)?;
        }
        if finite(&key("u_mj_kg"), self.u_mj_kg)? < 0.0 {
            return Err(invalid(key("u_mj_kg"), format!("must be >= 0, got {}", self.u_mj_kg)));
        }
        finite3(&key("velocity_km_s"), &self.velocity_km_s)?;
        if let Some(o) = &self.lattice_origin_mm {
            finite3(&key("lattice_origin_mm"), o)?;
        }
        match self.shape {
            Shape::Sphere | Shape::HalfSphere => {
                let r = self.radius_mm.ok_or_else(|| invalid(key("radius_mm"), "is required for this shape"))?;
                positive(&key("radius_mm"), r)?;
                let c = self.centre_mm.ok_or_else(|| invalid(key("centre_mm"), "is required for this shape"))?;
                finite3(&key("centre_mm"), &c)?;
            }
            Shape::Box => {
                let lo = self.min_mm.ok_or_else(|| invalid(key("min_mm"), "is required for a box"))?;
                let hi = self.max_mm.ok_or_else(|| invalid(key("max_mm"), "is required for a box"))?;
                for axis in 0..3 {
                    if finite(&key("min_mm"), lo[axis])? >= finite(&key("max_mm"), hi[axis])? {
                        return Err(invalid(key("max_mm"), format!("must exceed min_mm on axis {axis}")));
                    }
                }
            }
        }
        Ok(())
    }
}

impl Config {
    /// Reads and validates a config file; the built-in materials plus `extra` are known.
    pub fn load(path: &Path, library: &MaterialLibrary) -> Result<(Config, MaterialLibrary), ConfigError> {
        let text = std::fs::read_to_string(path).map_err(|source| ConfigError::Io { path: path.to_owned(), source })?;
        Self::parse(&text, path, library)
    }

    /// Parses and validates config text (`path` is for messages).
    pub fn parse(text: &str, path: &Path, library: &MaterialLibrary) -> Result<(Config, MaterialLibrary), ConfigError> {
        let mut cfg: Config = toml::from_str(text).map_err(|e| {
            let line = e.span().map(|s| text[..s.start].lines().count().max(1));
            let message = e.message().trim().replace('\n', " ");
            ConfigError::Parse {
                path: path.to_owned(),
                message: match line {
                    Some(l) => format!("line {l}: {message}"),
                    None => message,
                },
            }
        })?;
        let in_file = |e: ConfigError| ConfigError::In { path: path.to_owned(), problem: Box::new(e) };
        let mut lib = library.clone();
        lib.add_specs(&cfg.materials).map_err(|e| in_file(e.into()))?;
        cfg.validate(&lib).map_err(in_file)?;
        Ok((cfg, lib))
    }

    /// Checks every value and fills the derived defaults (the target centre).
    pub fn validate(&mut self, lib: &MaterialLibrary) -> Result<(), ConfigError> {
        finite("run.t_start_us", self.run.t_start_us)?;
        finite("run.t_end_us", self.run.t_end_us)?;
        if self.run.t_end_us <= self.run.t_start_us {
            return Err(invalid(
                "run.t_end_us",
                format!("must be after run.t_start_us ({} <= {})", self.run.t_end_us, self.run.t_start_us),
            ));
        }
        self.sph.validate()?;
        let planes = crate::solver::Planes::parse(&self.symmetry.planes).map_err(|e| invalid("symmetry.planes", e))?;
        if self.symmetry.planes.len() > planes.0.count_ones() as usize {
            return Err(invalid("symmetry.planes", "a plane is named twice"));
        }
        positive("output.snapshot_interval_us", self.output.snapshot_interval_us)?;
        positive("output.restart_interval_us", self.output.restart_interval_us)?;
        if let Some(fields) = &self.output.fields {
            let known: Vec<&str> = crate::io::snapshot::snapshot_fields().map(|f| f.name).collect();
            if fields.is_empty() {
                return Err(invalid("output.fields", "name at least one field (or leave the key out for all)"));
            }
            for (k, f) in fields.iter().enumerate() {
                if !known.contains(&f.as_str()) {
                    return Err(invalid("output.fields", format!("no field '{f}' (fields: {})", known.join(", "))));
                }
                if fields[..k].contains(f) {
                    return Err(invalid("output.fields", format!("'{f}' is named twice")));
                }
            }
        }
        let mut names: Vec<&str> = self.bodies.iter().map(|b| b.name.as_str()).collect();
        if self.impact.is_some() {
            names.extend(["projectile", "target"]);
        }
        self.output.history.validate(&names, lib)?;
        if self.impact.is_none() && self.bodies.is_empty() {
            return Err(invalid("impact", "the config needs an [impact] table or at least one [[body]]"));
        }
        if let Some(imp) = &mut self.impact {
            imp.validate(lib)?;
            // The set-up places the projectile |t_start| v_i before first contact.
            if self.run.t_start_us > 0.0 {
                return Err(invalid(
                    "run.t_start_us",
                    format!(
                        "an [impact] starts before first contact (t = 0): must be <= 0, got {}",
                        self.run.t_start_us
                    ),
                ));
            }
        }
        if !self.bodies.is_empty() {
            match &self.lattice {
                Some(l) => {
                    positive("lattice.spacing_mm", l.spacing_mm)?;
                }
                None if self.impact.is_none() => {
                    return Err(invalid("lattice.spacing_mm", "[[body]] lists need a [lattice] spacing_mm"));
                }
                None => {}
            }
        }
        for (k, b) in self.bodies.iter().enumerate() {
            b.validate(k, lib)?;
        }
        Ok(())
    }

    /// The config with every material it names that is not built in written inline
    /// (from `lib`, which read them from `--materials` files or inline tables), so that
    /// a run's stored config is all its readers and a resume need.
    pub fn self_contained(&self, lib: &MaterialLibrary) -> Config {
        let mut cfg = self.clone();
        let mut names: Vec<&str> = self.bodies.iter().map(|b| b.material.as_str()).collect();
        if let Some(imp) = &self.impact {
            names.extend([imp.projectile_material.as_str(), imp.target_material.as_str()]);
        }
        names.extend(self.output.history.material.as_deref());
        for name in names {
            if let Some(spec) = lib.spec(name)
                && !cfg.materials.iter().any(|m| m.name == name)
            {
                cfg.materials.push(spec.clone());
            }
        }
        cfg
    }

    /// The mirror planes of `[symmetry]`.
    pub fn planes(&self) -> crate::solver::Planes {
        crate::solver::Planes::parse(&self.symmetry.planes).expect("validated planes")
    }

    /// The resolved config as TOML (every default written out).
    pub fn to_toml(&self) -> String {
        toml::to_string(self).expect("config serializes")
    }

    /// The keys whose values differ from `other`'s, as `section.key: this -> other`
    /// (from the two TOML forms, so nested tables and arrays count by their lines).
    pub fn differences(&self, other: &Config) -> Vec<String> {
        fn keyed(text: &str) -> Vec<(String, String)> {
            let mut section = String::new();
            let mut out = Vec::new();
            for line in text.lines().map(str::trim).filter(|l| !l.is_empty()) {
                if line.starts_with('[') {
                    section = line.trim_matches(|c| c == '[' || c == ']').to_string();
                } else if let Some((k, v)) = line.split_once('=') {
                    out.push((format!("{section}.{}", k.trim()), v.trim().to_string()));
                }
            }
            out
        }
        let (a, b) = (keyed(&self.to_toml()), keyed(&other.to_toml()));
        let value = |kv: &[(String, String)], k: &str| kv.iter().find(|(key, _)| key == k).map(|(_, v)| v.clone());
        let mut keys: Vec<&String> = a.iter().chain(&b).map(|(k, _)| k).collect();
        keys.sort();
        keys.dedup();
        keys.into_iter()
            .filter_map(|k| {
                let (x, y) = (value(&a, k), value(&b, k));
                (x != y).then(|| {
                    let show = |v: Option<String>| v.unwrap_or_else(|| "(unset)".into());
                    format!("{k}: {} -> {}", show(x), show(y))
                })
            })
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn parse(text: &str) -> Result<Config, ConfigError> {
        Config::parse(text, Path::new("test.toml"), &MaterialLibrary::builtin()).map(|(c, _)| c)
    }

    const IMPACT: &str = "[run]\nt_end_us = 4.8\n[impact]\nspeed_km_s = 3.56\nangle_deg = 45\nn_imp = 1e4\n";
    const BODY: &str = "[run]\nt_end_us = 1\n[lattice]\nspacing_mm = 0.1\n[[body]]\nname = \"b\"\nshape = \"sphere\"\nmaterial = \"polycarbonate\"\n";

    /// A resume refused for a changed config names each changed key with both values.
    #[test]
    fn differences_name_each_changed_key() {
        let a = parse(IMPACT).unwrap();
        assert!(a.differences(&a).is_empty());
        let b = parse(&format!("{IMPACT}[sph]\nsort_interval = 10\n")).unwrap();
        let c = parse(&IMPACT.replace("3.56", "5.04")).unwrap();
        assert_eq!(b.differences(&a), vec!["sph.sort_interval: 10 -> 100".to_string()]);
        assert_eq!(a.differences(&c), vec!["impact.speed_km_s: 3.56 -> 5.04".to_string()]);
    }

    #[test]
    fn impact_defaults_resolve() {
        let c = parse(IMPACT).unwrap();
        assert_eq!(c.run.t_start_us, -0.2);
        let imp = c.impact.as_ref().unwrap();
        assert_eq!(imp.target_centre_mm, Some([-4.8, 0.0, 0.0]));
        assert_eq!(imp.projectile_material, "polycarbonate");
        // The resolved config parses back to itself.
        assert_eq!(parse(&c.to_toml()).unwrap(), c);
        let v = parse(&IMPACT.replace("45", "90")).unwrap();
        assert_eq!(v.impact.unwrap().target_centre_mm, Some([0.0; 3]));
    }

    #[test]
    fn errors_name_the_key() {
        let cases = [
            (IMPACT.replace("n_imp = 1e4", "n_imp = 1e4\nradius = 3"), "radius"),
            (IMPACT.replace("angle_deg = 45", "angle_deg = 0"), "impact.angle_deg"),
            (IMPACT.replace("angle_deg = 45", "angle_deg = 120"), "impact.angle_deg"),
            (IMPACT.replace("n_imp = 1e4", "n_imp = 10"), "impact.n_imp"),
            (IMPACT.replace("t_end_us = 4.8", "t_end_us = -1"), "run.t_end_us"),
            (
                IMPACT.replace("speed_km_s = 3.56", "speed_km_s = 3.56\nprojectile_radius_mm = -1"),
                "impact.projectile_radius_mm",
            ),
            (
                IMPACT.replace("speed_km_s = 3.56", "speed_km_s = 3.56\ntarget_material = \"cheese\""),
                "impact.target_material",
            ),
            ("[run]\nt_end_us = 1\n".to_string(), "impact"),
            (format!("{IMPACT}[output]\nfields = [\"x\", \"vq\"]\n"), "output.fields"),
            (format!("{IMPACT}[output]\nfields = [\"x\", \"x\"]\n"), "output.fields"),
            // A NaN centre or lattice origin would place no particle at all.
            (format!("{BODY}centre_mm = [nan, 0, 0]\nradius_mm = 1\n"), "body[0].centre_mm[0]"),
            (
                format!("{BODY}centre_mm = [0, 0, 0]\nradius_mm = 1\nlattice_origin_mm = [0, inf, 0]\n"),
                "body[0].lattice_origin_mm[1]",
            ),
        ];
        for (text, key) in cases {
            let e = parse(&text).unwrap_err().to_string();
            assert!(e.contains(key), "error {e:?} does not name {key}");
        }
    }

    #[test]
    fn bodies_need_a_lattice_and_valid_shapes() {
        let base = "[run]\nt_start_us = 0\nt_end_us = 1\n[[body]]\nname = \"slab\"\nshape = \"box\"\nmaterial = \"polycarbonate\"\nmin_mm = [0, 0, 0]\nmax_mm = [1, 1, 1]\n";
        let e = parse(base).unwrap_err().to_string();
        assert!(e.contains("lattice.spacing_mm"), "{e}");
        let ok = format!("{base}[lattice]\nspacing_mm = 0.1\n");
        parse(&ok).unwrap();
        let e = parse(&ok.replace("max_mm = [1, 1, 1]", "max_mm = [1, -1, 1]")).unwrap_err().to_string();
        assert!(e.contains("body[0].max_mm"), "{e}");
    }
}
