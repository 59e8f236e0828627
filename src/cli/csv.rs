//! Results printed as CSV on stdout: one [`CsvRow`] impl per result type, one writer.

use anyhow::Result;
use ejecta::analysis::resolution::{Findings, RunFigures};
use ejecta::analysis::symmetry::SymmetryPair;
use ejecta::physics::hugoniot::HugoniotState;
use ejecta::validate::contact::ContactResult;
use ejecta::validate::noh::{NohPoint, NohResult};
use ejecta::validate::{PlanarResult, SedovPoint, SedovResult};
use std::io::Write;

/// A result that prints as one CSV row under a fixed header.
pub trait CsvRow {
    /// The header line, column names with their units.
    const HEADER: &'static str;
    /// The row, without its line end.
    fn row(&self) -> String;
}

/// Writes the header and a row per item.
pub fn write<R: CsvRow>(out: &mut impl Write, rows: impl IntoIterator<Item = R>) -> Result<()> {
    writeln!(out, "{}", R::HEADER)?;
    for r in rows {
        writeln!(out, "{}", r.row())?;
    }
    Ok(())
}

impl CsvRow for &HugoniotState {
    const HEADER: &'static str = "up_km_s,us_km_s,p_gpa,rho_kg_m3,u_mj_kg";
    fn row(&self) -> String {
        format!("{:.6},{:.6},{:.6},{:.3},{:.6}", self.up / 1e3, self.us / 1e3, self.p / 1e9, self.rho, self.u / 1e6)
    }
}

impl CsvRow for &RunFigures {
    const HEADER: &'static str =
        "particles,ncc,v_max_over_vi,n_vi,m_vi,m_2vi,target_2vi,m_target_2vi,downstream,upstream,p_peak_gpa";
    fn row(&self) -> String {
        format!(
            "{},{:.4},{:.4},{},{:.4e},{:.4e},{},{:.4e},{:.4e},{:.4e},{:.3}",
            self.particles,
            self.ncc,
            self.v_max,
            self.n_vi,
            self.m_vi,
            self.m_2vi,
            self.target_2vi,
            self.m_target_2vi,
            self.downstream,
            self.upstream,
            self.p_peak.0 / 1e9
        )
    }
}

impl CsvRow for &SymmetryPair {
    const HEADER: &'static str = "particles,ncc_min,m_1kms_full,m_1kms_mirrored,m_vi_full,m_vi_mirrored,worst_p_max,worst_p_q999,wall_s_full,wall_s_mirrored,pass";
    fn row(&self) -> String {
        let (pm, pq) = self.worst_pressure();
        format!(
            "{},{:.4},{:.4e},{:.4e},{:.4e},{:.4e},{:.4e},{:.4e},{:.1},{:.1},{}",
            self.particles[1],
            self.ncc_min,
            self.m_1kms[0],
            self.m_1kms[1],
            self.m_vi[0],
            self.m_vi[1],
            pm,
            pq,
            self.wall_s[0],
            self.wall_s[1],
            self.pass()
        )
    }
}

impl CsvRow for &Findings {
    const HEADER: &'static str =
        "faster_than_vi,mass_faster_than_vi,target_2vi,downstream,upstream,azimuth_spread,azimuth_sd";
    fn row(&self) -> String {
        format!(
            "{},{:.4e},{},{:.4e},{:.4e},{:.4},{:.4}",
            self.faster_than_vi.0,
            self.faster_than_vi.1,
            self.target_2vi,
            self.down_up.0,
            self.down_up.1,
            self.azimuth.1,
            self.azimuth.2
        )
    }
}

impl CsvRow for &PlanarResult {
    const HEADER: &'static str = "v_km_s,p_sph_gpa,p_hugoniot_gpa,us_sph_km_s,us_hugoniot_km_s,wall_s";
    fn row(&self) -> String {
        format!(
            "{:.1},{:.4},{:.4},{:.4},{:.4},{:.1}",
            self.v / 1e3,
            self.end.p / 1e9,
            self.hugoniot.p / 1e9,
            self.us / 1e3,
            self.hugoniot.us / 1e3,
            self.wall_s
        )
    }
}

impl CsvRow for &ContactResult {
    const HEADER: &'static str = "contact_v_n_km_s,v_t_km_s,p_hugoniot_gpa,p_first_gpa,p_second_gpa,p_surface_gpa,\
                                  p_deep_gpa,p_early_gpa,u_first_over_u_h,wall_s";
    fn row(&self) -> String {
        format!(
            "{:.2},{:.2},{:.4},{:.4},{:.4},{:.4},{:.4},{:.4},{:.4},{:.1}",
            self.case.v_n / 1e3,
            self.case.v_t / 1e3,
            self.hugoniot.p / 1e9,
            self.p_first / 1e9,
            self.p_second / 1e9,
            self.p_surface / 1e9,
            self.p_deep / 1e9,
            self.p_early / 1e9,
            self.u_first / self.u_hugoniot(),
            self.wall_s
        )
    }
}

/// A time of a Sedov run, with the run's energy drift, wall time and formulation
/// ([`SedovForm`](ejecta::validate::SedovForm): 0 the case's own, 1 the impact configs',
/// 2 those with the kernel-sum re-initialisation).
impl CsvRow for (&SedovPoint, &SedovResult) {
    const HEADER: &'static str = "sedov_t_ms,r_exact_m,r_sph_m,peak_rho_ratio,energy_drift,wall_s,form";
    fn row(&self) -> String {
        let (p, r) = self;
        let (t, form) = (p.t * 1e3, r.form as u8);
        format!("{t:.3},{:.5},{:.5},{:.3},{:.3e},{:.1},{form}", p.r_exact, p.r_sph, p.peak, r.energy_drift, r.wall_s)
    }
}

/// A value to 3 decimals, `nan` where there is none.
fn number(v: Option<f64>) -> String {
    v.map_or("nan".into(), |v| format!("{v:.3}"))
}

/// A time of a Noh run, with the run's energy drift, wall time and formulation (0: the
/// case's own, 1: the impact default with conductivity, 2: that with the kernel-sum
/// re-initialisation).
impl CsvRow for (&NohPoint, &NohResult) {
    const HEADER: &'static str = "noh_t_s,r_exact_m,r_sph_m,plateau_rho,peak_rho,inflow_error,inner_speed,energy_drift,wall_s,h_shocked_m,form,plateau_lowest,plateau_highest";
    fn row(&self) -> String {
        let (p, r) = self;
        format!(
            "{:.3},{:.5},{:.5},{},{:.3},{:.4},{:.4},{:.3e},{:.1},{:.5},{},{},{}",
            p.t,
            p.r_exact,
            p.r_sph,
            number(p.plateau.map(|q| q.mean)),
            p.peak,
            p.inflow_error,
            p.inner_speed,
            r.energy_drift,
            r.wall_s,
            p.h_shocked,
            r.form as u8,
            number(p.plateau.map(|q| q.lowest)),
            number(p.plateau.map(|q| q.highest))
        )
    }
}
