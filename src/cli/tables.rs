//! The calculators' tables: EOS, Hugoniot states, materials (CSV on stdout).

use super::csv;
use anyhow::{Context, Result, bail};
use ejecta::physics::hugoniot::{self, HugoniotState};
use ejecta::physics::materials::{Material, MaterialLibrary};
use std::io::Write;

pub fn eos_table(out: &mut impl Write, m: &Material, rho: &[f64], u_mj: &[f64]) -> Result<()> {
    if u_mj.len() != 1 && u_mj.len() != rho.len() {
        bail!("--u-mj-kg has {} values; give one, or one per density ({} in --rho-kg-m3)", u_mj.len(), rho.len());
    }
    for &r in rho {
        if !(r.is_finite() && r > 0.0) {
            bail!("--rho-kg-m3: density must be positive, got {r}");
        }
    }
    for &u in u_mj {
        if !(u.is_finite() && u >= 0.0) {
            bail!("--u-mj-kg: specific energy must be >= 0, got {u}");
        }
    }
    let mut rows = Vec::with_capacity(rho.len());
    for (k, &r) in rho.iter().enumerate() {
        let u = u_mj[if u_mj.len() == 1 { 0 } else { k }] * 1e6;
        let (p, c) = m.eos.pressure_and_sound_speed(r, u);
        if !(p.is_finite() && c.is_finite()) {
            bail!(
                "rho = {r:e} kg/m^3, u = {u:e} J/kg is beyond what the EOS of '{}' can evaluate (p = {p:e}, c = {c:e})",
                m.name
            );
        }
        rows.push(format!("{r},{u},{p:.6e},{c:.6}"));
    }
    writeln!(out, "rho_kg_m3,u_j_kg,p_pa,c_m_s")?;
    for row in rows {
        writeln!(out, "{row}")?;
    }
    Ok(())
}

pub fn hugoniot_table(
    out: &mut impl Write,
    m: &Material,
    rho0: Option<f64>,
    up_km_s: &[f64],
    p_gpa: &[f64],
    impact_km_s: &[f64],
) -> Result<()> {
    let rho0 = match (rho0, m.rho0()) {
        (Some(r), _) => r,
        (None, Some(r)) => r,
        (None, None) => bail!("material '{}' has no reference density: give --rho0-kg-m3", m.name),
    };
    if !(rho0.is_finite() && rho0 > 0.0) {
        bail!("--rho0-kg-m3: the density at rest must be positive, got {rho0}");
    }
    let states: Vec<HugoniotState> = if !up_km_s.is_empty() {
        up_km_s
            .iter()
            .map(|&v| hugoniot::state_from_particle_velocity(&m.eos, rho0, v * 1e3).context("--up-km-s"))
            .collect::<Result<_>>()?
    } else if !p_gpa.is_empty() {
        p_gpa
            .iter()
            .map(|&p| hugoniot::state_from_pressure(&m.eos, rho0, p * 1e9).context("--p-gpa"))
            .collect::<Result<_>>()?
    } else if !impact_km_s.is_empty() {
        impact_km_s
            .iter()
            .map(|&v| hugoniot::planar_impact(&m.eos, rho0, v * 1e3).context("--impact-km-s"))
            .collect::<Result<_>>()?
    } else {
        bail!("give one of --up-km-s, --p-gpa or --impact-km-s");
    };
    csv::write(out, &states)
}

pub fn materials_table(out: &mut impl Write, lib: &MaterialLibrary) -> Result<()> {
    use ejecta_kernels::eos::Eos;
    writeln!(
        out,
        "name,eos,rho0_kg_m3,a,b,A_gpa,B_gpa,E0_mj_kg,alpha,beta,Eiv_mj_kg,Ecv_mj_kg,c_min_m_s,gamma,source"
    )?;
    for m in lib.iter() {
        match m.eos {
            Eos::Tillotson(t) => writeln!(
                out,
                "{},tillotson,{},{},{},{},{},{},{},{},{},{},{:.1},,\"{}\"",
                m.name,
                t.rho0,
                t.a,
                t.b,
                t.big_a / 1e9,
                t.big_b / 1e9,
                t.e0 / 1e6,
                t.alpha,
                t.beta,
                t.e_iv / 1e6,
                t.e_cv / 1e6,
                t.c2_min.sqrt(),
                m.source
            )?,
            Eos::IdealGas(g) => writeln!(out, "{},ideal_gas,,,,,,,,,,,,{},\"{}\"", m.name, g.gamma, m.source)?,
        }
    }
    Ok(())
}
