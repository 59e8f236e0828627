//! Materials as data: a name, an equation of state and its parameters, and a source.
//!
//! Built-in Tillotson sets: polycarbonate from Table 1 of Okamoto et al. (2020) (after
//! Sugita & Schultz 2003), and the common sets of the literature (basalt, granite,
//! water ice from Benz & Asphaug 1999; iron from Tillotson 1962 via Melosh 1989), as
//! also tabulated in SWIFT's planetary EOS. Users add or override materials in a TOML
//! file of `[[material]]` tables, in labelled units:
//!
//! ```toml
//! [[material]]
//! name = "my_rock"
//! eos = "tillotson"          # or "ideal_gas" with `gamma`
//! source = "where the numbers come from"
//! rho0_kg_m3 = 2700.0
//! a = 0.5
//! b = 1.5
//! A_gpa = 26.7
//! B_gpa = 26.7
//! E0_mj_kg = 487.0
//! alpha = 5.0
//! beta = 5.0
//! Eiv_mj_kg = 4.72
//! Ecv_mj_kg = 18.2
//! # c_min_m_s = 3000.0      # optional sound-speed floor; default sqrt(A/rho0)
//! ```

use ejecta_kernels::eos::{Eos, IdealGas, Tillotson};
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// What can go wrong with a material definition.
#[derive(Debug, thiserror::Error)]
pub enum MaterialError {
    /// A named material is neither built in nor loaded.
    #[error("unknown material '{name}' (known: {known})")]
    Unknown {
        /// The name asked for.
        name: String,
        /// The names that exist.
        known: String,
    },
    /// A parameter is missing or out of range.
    #[error("material '{material}': {key} {reason}")]
    Invalid {
        /// The material's name.
        material: String,
        /// The offending key.
        key: &'static str,
        /// Why it is rejected.
        reason: String,
    },
    /// A second, different definition under a name already taken.
    #[error("material '{name}' is already defined ({what}) with other parameters: give yours another name")]
    Redefined {
        /// The name.
        name: String,
        /// Where the first definition comes from.
        what: &'static str,
    },
    /// The file cannot be read.
    #[error("cannot read materials file {path}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The OS error.
        source: std::io::Error,
    },
    /// The materials file is not valid TOML of the expected shape.
    #[error("materials file {path}: {message}")]
    Parse {
        /// The file.
        path: PathBuf,
        /// The parser's message.
        message: String,
    },
}

/// A material: a name, its equation of state, and where the parameters come from.
#[derive(Clone, Debug, PartialEq)]
pub struct Material {
    /// The name configs refer to.
    pub name: String,
    /// Equation of state, SI parameters.
    pub eos: Eos,
    /// Citation of the parameters.
    pub source: String,
}

impl Material {
    /// Reference density (kg/m^3): `rho0` of a Tillotson material; `None` for a gas.
    pub fn rho0(&self) -> Option<f64> {
        self.eos.rho0()
    }
}

/// A material as written in TOML, labelled units; validated by [`MaterialSpec::build`].
#[derive(Clone, Debug, Default, Deserialize, Serialize, PartialEq)]
#[serde(deny_unknown_fields)]
#[allow(non_snake_case)]
pub struct MaterialSpec {
    /// Name.
    pub name: String,
    /// `"tillotson"` or `"ideal_gas"`.
    pub eos: String,
    /// Citation.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub source: Option<String>,
    /// Tillotson `rho0` (kg/m^3).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub rho0_kg_m3: Option<f64>,
    /// Tillotson `a`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub a: Option<f64>,
    /// Tillotson `b`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub b: Option<f64>,
    /// Tillotson `A` (GPa).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub A_gpa: Option<f64>,
    /// Tillotson `B` (GPa).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub B_gpa: Option<f64>,
    /// Tillotson `E0` (MJ/kg).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub E0_mj_kg: Option<f64>,
    /// Tillotson `alpha`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub alpha: Option<f64>,
    /// Tillotson `beta`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub beta: Option<f64>,
    /// Tillotson `Eiv` (MJ/kg).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub Eiv_mj_kg: Option<f64>,
    /// Tillotson `Ecv` (MJ/kg).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub Ecv_mj_kg: Option<f64>,
    /// Optional sound-speed floor (m/s); default `sqrt(A/rho0)`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub c_min_m_s: Option<f64>,
    /// Ideal-gas adiabatic index.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub gamma: Option<f64>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct MaterialsFile {
    material: Vec<MaterialSpec>,
}

impl MaterialSpec {
    /// Validates the spec and converts it to SI.
    pub fn build(&self) -> Result<Material, MaterialError> {
        let invalid =
            |key: &'static str, reason: String| MaterialError::Invalid { material: self.name.clone(), key, reason };
        let need = |key: &'static str, v: Option<f64>| v.ok_or_else(|| invalid(key, "is missing".into()));
        let finite = |key: &'static str, v: f64| {
            if v.is_finite() { Ok(v) } else { Err(invalid(key, format!("must be finite, got {v}"))) }
        };
        let positive = |key: &'static str, v: Option<f64>| {
            let v = finite(key, need(key, v)?)?;
            if v > 0.0 { Ok(v) } else { Err(invalid(key, format!("must be positive, got {v}"))) }
        };
        let non_negative = |key: &'static str, v: Option<f64>| {
            let v = finite(key, need(key, v)?)?;
            if v >= 0.0 { Ok(v) } else { Err(invalid(key, format!("must be >= 0, got {v}"))) }
        };
        if self.name.trim().is_empty() {
            return Err(invalid("name", "must not be empty".into()));
        }
        let eos = match self.eos.as_str() {
            "tillotson" => {
                if self.gamma.is_some() {
                    return Err(invalid("gamma", "belongs to eos = \"ideal_gas\", not tillotson".into()));
                }
                let rho0 = positive("rho0_kg_m3", self.rho0_kg_m3)?;
                let big_a = positive("A_gpa", self.A_gpa)? * 1e9;
                let e_iv = non_negative("Eiv_mj_kg", self.Eiv_mj_kg)? * 1e6;
                let e_cv = positive("Ecv_mj_kg", self.Ecv_mj_kg)? * 1e6;
                if e_iv >= e_cv {
                    return Err(invalid(
                        "Eiv_mj_kg",
                        format!("must be below Ecv_mj_kg ({} >= {})", e_iv / 1e6, e_cv / 1e6),
                    ));
                }
                let c2_min = match self.c_min_m_s {
                    Some(c) => positive("c_min_m_s", Some(c))?.powi(2),
                    None => big_a / rho0,
                };
                Eos::Tillotson(Tillotson {
                    rho0,
                    a: non_negative("a", self.a)?,
                    b: non_negative("b", self.b)?,
                    big_a,
                    big_b: non_negative("B_gpa", self.B_gpa)? * 1e9,
                    e0: positive("E0_mj_kg", self.E0_mj_kg)? * 1e6,
                    alpha: non_negative("alpha", self.alpha)?,
                    beta: non_negative("beta", self.beta)?,
                    e_iv,
                    e_cv,
                    c2_min,
                })
            }
            "ideal_gas" => {
                let gamma = finite("gamma", need("gamma", self.gamma)?)?;
                if gamma <= 1.0 {
                    return Err(invalid("gamma", format!("must be > 1, got {gamma}")));
                }
                Eos::IdealGas(IdealGas { gamma })
            }
            other => {
                return Err(invalid("eos", format!("must be \"tillotson\" or \"ideal_gas\", got \"{other}\"")));
            }
        };
        Ok(Material { name: self.name.clone(), eos, source: self.source.clone().unwrap_or_default() })
    }
}

/// Built-in Tillotson sets: (name, source, rho0, a, b, A GPa, B GPa, E0, alpha, beta, Eiv, Ecv),
/// energies in MJ/kg.
type Row = (&'static str, &'static str, f64, f64, f64, f64, f64, f64, f64, f64, f64, f64);
const BUILTIN: [Row; 5] = [
    (
        "polycarbonate",
        "Okamoto et al. (2020) Table 1, after Sugita & Schultz (2003)",
        1194.0,
        0.5,
        1.0,
        9.2,
        6.9,
        2.0,
        5.0,
        5.0,
        0.28,
        1.3,
    ),
    (
        "basalt",
        "Benz & Asphaug (1999), Icarus 142, 5, Table II",
        2700.0,
        0.5,
        1.5,
        26.7,
        26.7,
        487.0,
        5.0,
        5.0,
        4.72,
        18.2,
    ),
    (
        "granite",
        "Benz & Asphaug (1999), Icarus 142, 5, Table II",
        2680.0,
        0.5,
        1.3,
        18.0,
        18.0,
        16.0,
        5.0,
        5.0,
        3.5,
        18.0,
    ),
    (
        "iron",
        "Tillotson (1962), as in Melosh (1989) Table AII.3",
        7800.0,
        0.5,
        1.5,
        128.0,
        105.0,
        9.5,
        5.0,
        5.0,
        2.4,
        8.67,
    ),
    (
        "water_ice",
        "Benz & Asphaug (1999), Icarus 142, 5, Table II",
        917.0,
        0.3,
        0.1,
        9.47,
        9.47,
        10.0,
        10.0,
        5.0,
        0.773,
        3.04,
    ),
];

/// The materials a run or a calculator can name.
#[derive(Clone, Debug)]
pub struct MaterialLibrary {
    materials: Vec<Material>,
    /// The first `builtin` materials are the built-in ones.
    builtin: usize,
    /// The definitions of the others, as given.
    specs: Vec<MaterialSpec>,
}

impl MaterialLibrary {
    /// The built-in set.
    pub fn builtin() -> Self {
        let materials = BUILTIN
            .iter()
            .map(|&(name, source, rho0, a, b, big_a, big_b, e0, alpha, beta, e_iv, e_cv)| {
                MaterialSpec {
                    name: name.into(),
                    eos: "tillotson".into(),
                    source: Some(source.into()),
                    rho0_kg_m3: Some(rho0),
                    a: Some(a),
                    b: Some(b),
                    A_gpa: Some(big_a),
                    B_gpa: Some(big_b),
                    E0_mj_kg: Some(e0),
                    alpha: Some(alpha),
                    beta: Some(beta),
                    Eiv_mj_kg: Some(e_iv),
                    Ecv_mj_kg: Some(e_cv),
                    ..Default::default()
                }
                .build()
                .expect("built-in materials are valid")
            })
            .collect::<Vec<_>>();
        Self { builtin: materials.len(), materials, specs: Vec::new() }
    }

    /// Adds the materials of `specs`; a name already taken is refused unless its
    /// definition is the same.
    pub fn add_specs(&mut self, specs: &[MaterialSpec]) -> Result<(), MaterialError> {
        for spec in specs {
            let m = spec.build()?;
            match self.materials.iter().position(|x| x.name == m.name) {
                // The same definition again (a run's own materials on resume): nothing to add.
                Some(k) if self.materials[k] == m => {}
                Some(k) => {
                    let what = if k < self.builtin { "built in" } else { "by an earlier [[material]]" };
                    return Err(MaterialError::Redefined { name: m.name, what });
                }
                None => {
                    self.materials.push(m);
                    self.specs.push(spec.clone());
                }
            }
        }
        Ok(())
    }

    /// Adds the materials of a TOML file of `[[material]]` tables.
    pub fn load_file(&mut self, path: &Path) -> Result<(), MaterialError> {
        let text =
            std::fs::read_to_string(path).map_err(|source| MaterialError::Io { path: path.to_owned(), source })?;
        let file: MaterialsFile = toml::from_str(&text)
            .map_err(|e| MaterialError::Parse { path: path.to_owned(), message: e.message().to_owned() })?;
        self.add_specs(&file.material)
    }

    /// The definition of `name` as given, for a material that is not built in.
    pub fn spec(&self, name: &str) -> Option<&MaterialSpec> {
        self.specs.iter().find(|s| s.name == name)
    }

    /// The material called `name`.
    pub fn get(&self, name: &str) -> Result<&Material, MaterialError> {
        self.materials
            .iter()
            .find(|m| m.name == name)
            .ok_or_else(|| MaterialError::Unknown { name: name.into(), known: self.names().join(", ") })
    }

    /// All names, in order.
    pub fn names(&self) -> Vec<&str> {
        self.materials.iter().map(|m| m.name.as_str()).collect()
    }

    /// All materials, in order.
    pub fn iter(&self) -> impl Iterator<Item = &Material> {
        self.materials.iter()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn builtins_are_valid_and_polycarbonate_matches_table_1() {
        let lib = MaterialLibrary::builtin();
        assert_eq!(lib.names(), ["polycarbonate", "basalt", "granite", "iron", "water_ice"]);
        let Eos::Tillotson(t) = lib.get("polycarbonate").unwrap().eos else { panic!("not tillotson") };
        assert_eq!((t.rho0, t.a, t.b, t.big_a, t.big_b), (1194.0, 0.5, 1.0, 9.2e9, 6.9e9));
        assert_eq!((t.e0, t.alpha, t.beta, t.e_iv, t.e_cv), (2.0e6, 5.0, 5.0, 0.28e6, 1.3e6));
        assert_eq!(t.c2_min, t.big_a / t.rho0);
    }

    #[test]
    fn errors_name_the_material_and_key() {
        let mut spec =
            MaterialSpec { name: "rock".into(), eos: "tillotson".into(), rho0_kg_m3: Some(-1.0), ..Default::default() };
        let e = spec.build().unwrap_err().to_string();
        assert!(e.contains("'rock'") && e.contains("rho0_kg_m3") && e.contains("positive"), "{e}");
        spec.rho0_kg_m3 = Some(2000.0);
        let e = spec.build().unwrap_err().to_string();
        assert!(e.contains("A_gpa") && e.contains("missing"), "{e}");
        let lib = MaterialLibrary::builtin();
        let mut bad = lib.clone();
        let err = bad
            .add_specs(&[MaterialSpec {
                Eiv_mj_kg: Some(2.0),
                Ecv_mj_kg: Some(1.0),
                name: "x".into(),
                ..tillotson_spec_like("x")
            }])
            .unwrap_err()
            .to_string();
        assert!(err.contains("Eiv_mj_kg") && err.contains("below Ecv"), "{err}");
        let e = lib.get("unobtainium").unwrap_err().to_string();
        assert!(e.contains("unobtainium") && e.contains("polycarbonate"), "{e}");
    }

    fn tillotson_spec_like(name: &str) -> MaterialSpec {
        MaterialSpec {
            name: name.into(),
            eos: "tillotson".into(),
            rho0_kg_m3: Some(3000.0),
            a: Some(0.5),
            b: Some(1.5),
            A_gpa: Some(100.0),
            B_gpa: Some(50.0),
            E0_mj_kg: Some(10.0),
            alpha: Some(5.0),
            beta: Some(5.0),
            Eiv_mj_kg: Some(3.0),
            Ecv_mj_kg: Some(10.0),
            ..Default::default()
        }
    }

    /// A file adds its materials; one that would replace a built-in (or an earlier
    /// definition) under its name with other parameters is refused, naming it, while
    /// the same definition again (a run's own materials on resume) is accepted.
    #[test]
    fn file_adds_and_refuses_to_redefine() {
        let dir = std::env::temp_dir().join(format!("ejecta-mat-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("m.toml");
        std::fs::write(&path, "[[material]]\nname = \"air\"\neos = \"ideal_gas\"\ngamma = 1.4\n").unwrap();
        let mut lib = MaterialLibrary::builtin();
        lib.load_file(&path).unwrap();
        assert_eq!(lib.get("air").unwrap().eos, Eos::IdealGas(IdealGas { gamma: 1.4 }));
        lib.load_file(&path).unwrap();
        assert_eq!(lib.names().len(), MaterialLibrary::builtin().names().len() + 1, "the same air again adds nothing");
        std::fs::write(&path, "[[material]]\nname = \"basalt\"\neos = \"ideal_gas\"\ngamma = 1.3\n").unwrap();
        let e = lib.load_file(&path).unwrap_err().to_string();
        assert!(e.contains("'basalt'") && e.contains("built in"), "{e}");
        std::fs::write(&path, "[[material]]\nname = \"air\"\neos = \"ideal_gas\"\ngamma = 1.3\n").unwrap();
        let e = lib.load_file(&path).unwrap_err().to_string();
        assert!(e.contains("'air'") && e.contains("earlier"), "{e}");
        std::fs::write(&path, "[[material]]\nname = \"x\"\neos = \"ideal_gas\"\ngama = 1.4\n").unwrap();
        let e = lib.load_file(&path).unwrap_err().to_string();
        assert!(e.contains("m.toml") && e.contains("gama"), "{e}");
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
