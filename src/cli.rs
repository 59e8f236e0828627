//! The `ejecta` command line: a thin layer that parses arguments and calls the library.
//!
//! Every failure prints one line, `error: ...`, naming what is wrong, and exits non-zero.

use crate::config::Config;
use crate::hugoniot::{self, HugoniotState};
use crate::materials::{Material, MaterialLibrary};
use crate::run::{self, RunOptions};
use crate::setup::Setup;
use anyhow::{Context, Result, bail};
use clap::{Parser, Subcommand};
use std::io::Write;
use std::path::PathBuf;
use std::process::ExitCode;

/// SPH simulations of hypervelocity impacts and the analysis of their ejecta.
#[derive(Parser, Debug)]
#[command(name = "ejecta", version, about)]
pub struct Cli {
    /// Extra materials: a TOML file of [[material]] tables (repeatable).
    #[arg(long, global = true, value_name = "FILE")]
    materials: Vec<PathBuf>,
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand, Debug)]
enum Command {
    /// Pressure and sound speed of a material at given densities and energies (CSV).
    Eos {
        /// Material name (see `ejecta materials`).
        material: String,
        /// Densities in kg/m^3, comma-separated.
        #[arg(
            long = "rho-kg-m3",
            value_name = "R[,R...]",
            value_delimiter = ',',
            required = true,
            allow_negative_numbers = true
        )]
        rho: Vec<f64>,
        /// Specific internal energies in MJ/kg, comma-separated (one, or one per density).
        #[arg(
            long = "u-mj-kg",
            value_name = "U[,U...]",
            value_delimiter = ',',
            required = true,
            allow_negative_numbers = true
        )]
        u: Vec<f64>,
    },
    /// Shocked states on the Hugoniot of a material at rest (CSV).
    Hugoniot {
        /// Material name (see `ejecta materials`).
        material: String,
        /// Particle velocities in km/s.
        #[arg(long = "up-km-s", value_delimiter = ',', allow_negative_numbers = true, group = "input")]
        up: Vec<f64>,
        /// Shock pressures in GPa (solves the inverse u_pH(P)).
        #[arg(long = "p-gpa", value_delimiter = ',', allow_negative_numbers = true, group = "input")]
        p: Vec<f64>,
        /// Same-material planar impact speeds in km/s (u_p = v/2).
        #[arg(long = "impact-km-s", value_delimiter = ',', allow_negative_numbers = true, group = "input")]
        impact: Vec<f64>,
        /// Initial density in kg/m^3 (default: the material's rho0; needed for a gas).
        #[arg(long = "rho0-kg-m3")]
        rho0: Option<f64>,
    },
    /// List the known materials and their parameters.
    Materials,
    /// Simulate a config: writes RUN/config.toml and RUN/log.csv.
    Run {
        /// The run config (TOML), e.g. configs/oblique45-v3.56-n1e4.toml.
        config: PathBuf,
        /// The run directory.
        #[arg(long, value_name = "DIR")]
        out: PathBuf,
        /// Replace an existing run directory.
        #[arg(long)]
        force: bool,
        /// Stop at this simulated time (us).
        #[arg(long = "until-us", value_name = "T", allow_negative_numbers = true)]
        until_us: Option<f64>,
        /// Worker threads (default: all cores).
        #[arg(long)]
        threads: Option<usize>,
        /// Continue the run in --out from its last complete snapshot.
        #[arg(long, conflicts_with = "force")]
        resume: bool,
    },
    /// Print a snapshot's or history's header, statistics, or particles.
    Inspect {
        /// A snapshot (RUN/snapshots/snap_NNNNN.ejs) or history (RUN/history.ejh) file.
        file: PathBuf,
        /// The header and column offsets as JSON.
        #[arg(long)]
        json: bool,
        /// Min / max / mean of every field per material.
        #[arg(long)]
        stats: bool,
        /// Print these particles (ids, comma-separated).
        #[arg(long, value_delimiter = ',')]
        ids: Vec<u32>,
    },
    /// Time series of particles across every snapshot of a run (CSV).
    Track {
        /// The run directory.
        run: PathBuf,
        /// Particle ids, comma-separated.
        #[arg(long, value_delimiter = ',', required = true)]
        ids: Vec<u32>,
        /// Fields, comma-separated.
        #[arg(long, value_delimiter = ',', default_value = "x,y,z,vx,vy,vz,p,rho")]
        fields: Vec<String>,
        /// Read RUN/history.ejh (every frame) instead of the snapshots.
        #[arg(long)]
        history: bool,
    },
    /// Write a run's snapshots as VTK (.vtu per snapshot + run.pvd) under RUN/vtk/.
    Export {
        /// The run directory.
        run: PathBuf,
        /// Output format.
        #[arg(long, value_enum, default_value = "vtk")]
        format: ExportFormat,
        /// Only the snapshots at these times (us).
        #[arg(long = "t-us", value_delimiter = ',', allow_negative_numbers = true)]
        t_us: Vec<f64>,
    },
    /// The paper's analysis of a run: CSV and PNG under RUN/analysis/.
    Analyze {
        #[command(subcommand)]
        what: Analyze,
    },
    /// Measure whole-step throughput and memory of a config (name=value lines).
    Bench {
        /// The run config (TOML).
        config: PathBuf,
        /// Timed steps.
        #[arg(long, default_value_t = 10)]
        steps: u64,
        /// Untimed steps first.
        #[arg(long, default_value_t = 2)]
        warmup: u64,
        /// Worker threads (default: all cores).
        #[arg(long)]
        threads: Option<usize>,
        /// Print one JSON object instead.
        #[arg(long)]
        json: bool,
    },
}

/// Image options shared by the analysis subcommands.
#[derive(clap::Args, Debug)]
struct ImageArgs {
    /// Camera field of view in the X-Z plane, mm: x0,x1,z0,z1 (400 x 250 pixels).
    #[arg(
        long = "fov-mm",
        value_delimiter = ',',
        allow_negative_numbers = true,
        num_args = 1,
        default_value = "-30,20,0,31.25"
    )]
    fov_mm: Vec<f64>,
    /// Binarization threshold Gamma: a pixel is white where its count exceeds it.
    #[arg(long, default_value_t = 3)]
    gamma: u32,
}

impl ImageArgs {
    fn fov(&self) -> Result<crate::analysis::image::Fov> {
        let f = &self.fov_mm;
        if f.len() != 4 || !(f[0] < f[1] && f[2] < f[3]) || f.iter().any(|v| !v.is_finite()) {
            bail!("--fov-mm must be x0,x1,z0,z1 with x0 < x1 and z0 < z1, got {f:?}");
        }
        Ok(crate::analysis::image::Fov {
            x0: f[0] * 1e-3,
            x1: f[1] * 1e-3,
            z0: f[2] * 1e-3,
            z1: f[3] * 1e-3,
            nx: 400,
            nz: 250,
        })
    }
}

#[derive(Subcommand, Debug)]
enum Analyze {
    /// Projected X-Z image, binary, closed-and-opened image and the apparent edge.
    Image {
        /// The run directory.
        run: PathBuf,
        /// Time of the snapshot (us).
        #[arg(long = "t-us", allow_negative_numbers = true)]
        t_us: f64,
        #[command(flatten)]
        img: ImageArgs,
    },
    /// Edge distance along survey lines against time, and the edge velocities.
    Edges {
        /// The run directory.
        run: PathBuf,
        /// Survey-line angles from the surface, from -X (degrees).
        #[arg(long, value_delimiter = ',', default_value = "15,30,45,60,75,90,105,120,135")]
        angles: Vec<f64>,
        /// Snapshot times (us), at least two.
        #[arg(long = "t-us", value_delimiter = ',', default_value = "2.0,2.2,2.4,2.6,2.8,3.0")]
        t_us: Vec<f64>,
        #[command(flatten)]
        img: ImageArgs,
    },
    /// Normalized cross-correlation of two binary images (PNG files, or two runs at --t-us).
    Ncc {
        /// Two PNG files, or two run directories with --t-us.
        a: PathBuf,
        /// The second image or run.
        b: PathBuf,
        /// For runs: the snapshot time (us).
        #[arg(long = "t-us", allow_negative_numbers = true)]
        t_us: Option<f64>,
        #[command(flatten)]
        img: ImageArgs,
    },
    /// Edge particles with v_ej/v_i, theta, phi, component; cumulative ejecta mass.
    Velocities {
        /// The run directory.
        run: PathBuf,
        /// Time of the edge (us).
        #[arg(long = "t-us", allow_negative_numbers = true, default_value_t = 3.0)]
        t_us: f64,
        /// Ejecta speed threshold (km/s).
        #[arg(long = "v-min-km-s", default_value_t = 0.5)]
        v_min: f64,
        #[command(flatten)]
        img: ImageArgs,
    },
    /// Ejection velocity against peak pressure with the Hugoniot lines.
    PeakPressure {
        /// The run directory.
        run: PathBuf,
        /// Ejecta speed threshold (km/s).
        #[arg(long = "v-min-km-s", default_value_t = 0.5)]
        v_min: f64,
    },
}

fn analyze(what: Analyze, lib: &MaterialLibrary, out: &mut impl Write) -> Result<()> {
    use crate::analysis::{Run, report};
    let clock = std::time::Instant::now();
    let files = match what {
        Analyze::Image { run, t_us, img } => report::image(&Run::open(&run, lib)?, t_us, &img.fov()?, img.gamma)?,
        Analyze::Edges { run, angles, t_us, img } => {
            let (files, lines) = report::edges(&Run::open(&run, lib)?, &angles, &t_us, &img.fov()?, img.gamma)?;
            writeln!(out, "angle_deg,v_km_s,v_err_km_s")?;
            for l in lines {
                match l.fit {
                    Some(f) => writeln!(out, "{},{:.4},{:.4}", l.angle, f.slope / 1e3, f.slope_err / 1e3)?,
                    None => writeln!(out, "{},,", l.angle)?,
                }
            }
            files
        }
        Analyze::Ncc { a, b, t_us, img } => {
            let r = match t_us {
                Some(t) => {
                    let fov = img.fov()?;
                    let edge = |dir: &PathBuf| -> Result<::image::GrayImage> {
                        let s = Run::open(dir, lib)?.at(t)?;
                        Ok(report::snapshot_edge(&s, &fov, img.gamma)?.1.processed)
                    };
                    report::ncc_of(&edge(&a)?, &edge(&b)?, "ncc")?
                }
                None => report::ncc_of(&report::load_binary(&a)?, &report::load_binary(&b)?, "ncc")?,
            };
            writeln!(out, "{r:.6}")?;
            Vec::new()
        }
        Analyze::Velocities { run, t_us, v_min, img } => {
            report::velocities(&Run::open(&run, lib)?, t_us, &img.fov()?, img.gamma, v_min * 1e3)?
        }
        Analyze::PeakPressure { run, v_min } => report::peak_pressure(&Run::open(&run, lib)?, v_min * 1e3)?,
    };
    for f in &files {
        eprintln!("wrote {}", f.display());
    }
    eprintln!("analysis took {:.2} s", clock.elapsed().as_secs_f64());
    Ok(())
}

/// Formats of `ejecta export`.
#[derive(Clone, Copy, Debug, clap::ValueEnum)]
enum ExportFormat {
    /// VTK XML unstructured grid (.vtu) + ParaView collection (.pvd).
    Vtk,
}

/// Parses the process arguments and runs; the exit code says whether it worked.
pub fn main() -> ExitCode {
    let cli = match Cli::try_parse() {
        Ok(cli) => cli,
        Err(e) => {
            use clap::error::ErrorKind;
            if matches!(e.kind(), ErrorKind::DisplayHelp | ErrorKind::DisplayVersion) {
                print!("{e}");
                return ExitCode::SUCCESS;
            }
            if e.kind() == ErrorKind::DisplayHelpOnMissingArgumentOrSubcommand {
                eprint!("{e}");
                return ExitCode::from(2);
            }
            // One line: clap's first line names the argument and the problem.
            let text = e.render().to_string();
            eprintln!("{}", text.lines().next().unwrap_or("error: bad command line"));
            return ExitCode::from(2);
        }
    };
    match run(cli) {
        Ok(()) => ExitCode::SUCCESS,
        // `ejecta ... | head` closing the pipe early is not an error.
        Err(e)
            if e.chain().any(|c| {
                c.downcast_ref::<std::io::Error>().is_some_and(|io| io.kind() == std::io::ErrorKind::BrokenPipe)
            }) =>
        {
            ExitCode::SUCCESS
        }
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::FAILURE
        }
    }
}

fn run(cli: Cli) -> Result<()> {
    let mut lib = MaterialLibrary::builtin();
    for path in &cli.materials {
        lib.load_file(path)?;
    }
    let mut out = std::io::stdout().lock();
    match cli.command {
        Command::Eos { material, rho, u } => eos_table(&mut out, lib.get(&material)?, &rho, &u),
        Command::Hugoniot { material, up, p, impact, rho0 } => {
            hugoniot_table(&mut out, lib.get(&material)?, rho0, &up, &p, &impact)
        }
        Command::Materials => materials_table(&mut out, &lib),
        Command::Run { config, out: dir, force, until_us, threads, resume } => {
            set_threads(threads)?;
            let (cfg, lib) = Config::load(&config, &lib)?;
            if let Some(t) = until_us
                && !t.is_finite()
            {
                bail!("--until-us must be a finite time, got {t}");
            }
            run_with_progress(&cfg, &lib, RunOptions { out: dir, force, until_us, resume })
        }
        Command::Inspect { file, json, stats, ids } if crate::inspect::is_history(&file) => {
            let h = crate::history::History::open(&file)?;
            if json {
                writeln!(out, "{}", serde_json::to_string_pretty(&crate::inspect::history_json(&h))?)?;
            } else if stats {
                bail!(
                    "{}: --stats is for snapshots; a history has per-frame values (use track --history)",
                    file.display()
                );
            } else if !ids.is_empty() {
                let fields: Vec<String> = crate::history::FIELDS.iter().map(|s| s.to_string()).collect();
                crate::inspect::track_history(&mut out, &h, &ids, &fields)?;
            } else {
                crate::inspect::print_history(&mut out, &h)?;
            }
            Ok(())
        }
        Command::Inspect { file, json, stats, ids } => {
            let snap = crate::snapshot::Snapshot::open(&file)?;
            if json {
                writeln!(out, "{}", serde_json::to_string_pretty(&crate::inspect::header_json(&snap))?)?;
            } else if stats {
                crate::inspect::print_stats(&mut out, &snap)?;
            } else if !ids.is_empty() {
                crate::inspect::print_particles(&mut out, &snap, &ids)?;
            } else {
                crate::inspect::print_header(&mut out, &snap)?;
            }
            Ok(())
        }
        Command::Analyze { what } => analyze(what, &lib, &mut out),
        Command::Export { run, format: ExportFormat::Vtk, t_us } => {
            let pvd = crate::export::export_vtk(&run, &t_us)?;
            eprintln!("wrote {}", pvd.display());
            Ok(())
        }
        Command::Track { run, ids, fields, history } => {
            if history {
                let h = crate::history::History::open(&run.join("history.ejh"))?;
                crate::inspect::track_history(&mut out, &h, &ids, &fields)?;
            } else {
                crate::inspect::track(&mut out, &run, &ids, &fields)?;
            }
            Ok(())
        }
        Command::Bench { config, steps, warmup, threads, json } => {
            set_threads(threads)?;
            let (cfg, lib) = Config::load(&config, &lib)?;
            if steps == 0 {
                bail!("--steps must be at least 1");
            }
            let report = crate::bench::bench(&cfg, &lib, warmup, steps);
            let lines = report.lines();
            if json {
                let body: Vec<String> = lines.iter().map(|(k, v)| format!("\"{k}\": {v}")).collect();
                writeln!(out, "{{{}}}", body.join(", "))?;
            } else {
                for (k, v) in lines {
                    writeln!(out, "{k}={v}")?;
                }
            }
            Ok(())
        }
    }
}

fn set_threads(threads: Option<usize>) -> Result<()> {
    if let Some(n) = threads {
        if n == 0 {
            bail!("--threads must be at least 1");
        }
        rayon::ThreadPoolBuilder::new().num_threads(n).build_global().context("--threads")?;
    }
    Ok(())
}

/// Progress bar and one-line summaries on stderr.
struct BarReporter {
    bar: indicatif::ProgressBar,
    out: PathBuf,
    until_us: Option<f64>,
}

impl run::Reporter for BarReporter {
    fn start(&mut self, setup: &Setup, counts: &[usize]) {
        let n: usize = counts.iter().sum();
        let bodies: Vec<String> = setup.bodies.iter().zip(counts).map(|(b, c)| format!("{} {c}", b.name)).collect();
        let t_end = self.until_us.map_or(setup.t_end * 1e6, |u| u.min(setup.t_end * 1e6));
        self.bar.println(format!(
            "{}: {n} particles ({}), lattice a = {:.4} mm, t = {} .. {} us",
            self.out.display(),
            bodies.join(", "),
            setup.spacing * 1e3,
            setup.t_start * 1e6,
            t_end
        ));
    }

    fn step(&mut self, pr: &run::Progress) {
        let frac = (pr.t - pr.t_span.0) / (pr.t_span.1 - pr.t_span.0);
        self.bar.set_position((frac.clamp(0.0, 1.0) * 1e6) as u64);
        self.bar.set_message(format!(
            "t = {:.4} us, step {}, dt = {:.2} ns, {:.2e} particle-steps/s",
            pr.t * 1e6,
            pr.step,
            pr.dt * 1e9,
            pr.particle_steps_per_s
        ));
    }
}

fn run_with_progress(cfg: &Config, lib: &MaterialLibrary, opts: RunOptions) -> Result<()> {
    use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};
    let bar = ProgressBar::with_draw_target(Some(1_000_000), ProgressDrawTarget::stderr());
    bar.set_style(
        ProgressStyle::with_template("{bar:30} {msg} | {elapsed_precise} ETA {eta_precise}").expect("valid template"),
    );
    let mut reporter = BarReporter { bar, out: opts.out.clone(), until_us: opts.until_us };
    let summary = run::run(cfg, lib, &opts, &mut reporter);
    reporter.bar.finish_and_clear();
    let s = summary?;
    let drift = (s.last.e_tot() - s.first.e_tot()) / s.first.e_tot();
    eprintln!(
        "done: {} steps in {:.1} s ({:.3e} particle-steps/s), energy drift {:+.3e}, log {}",
        s.steps,
        s.wall_s,
        (s.steps as f64 * s.particles as f64) / s.wall_s,
        drift,
        opts.out.join("log.csv").display()
    );
    Ok(())
}

fn eos_table(out: &mut impl Write, m: &Material, rho: &[f64], u_mj: &[f64]) -> Result<()> {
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
    writeln!(out, "rho_kg_m3,u_j_kg,p_pa,c_m_s")?;
    for (k, &r) in rho.iter().enumerate() {
        let u = u_mj[if u_mj.len() == 1 { 0 } else { k }] * 1e6;
        let (p, c) = m.eos.pressure_and_sound_speed(r, u);
        writeln!(out, "{r},{u},{p:.6e},{c:.6}")?;
    }
    Ok(())
}

fn hugoniot_table(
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
    writeln!(out, "up_km_s,us_km_s,p_gpa,rho_kg_m3,u_mj_kg")?;
    for s in states {
        writeln!(out, "{:.6},{:.6},{:.6},{:.3},{:.6}", s.up / 1e3, s.us / 1e3, s.p / 1e9, s.rho, s.u / 1e6)?;
    }
    Ok(())
}

fn materials_table(out: &mut impl Write, lib: &MaterialLibrary) -> Result<()> {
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
