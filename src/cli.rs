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
        /// Replace an existing run directory (only one ejecta wrote, or an empty one;
        /// files a run does not write are kept).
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
    /// Verification cases: a Markdown report with figures (docs/validation/ by default).
    Validate {
        /// The case: planar (planar impacts at 1-5 km/s against the Hugoniot), contact
        /// (planar flyers that close a gap before they strike), sedov (Sedov-Taylor
        /// blast), noh (Noh implosion), resolution (finished runs of one impact
        /// compared, needs --runs LOW,HIGH), findings (the paper's findings on finished
        /// runs, needs --runs OBLIQUE,VERTICAL), or all (the cases that run their own
        /// simulations: planar, contact, sedov, noh).
        #[arg(default_value = "all", value_parser = ["planar", "contact", "sedov", "noh", "resolution", "findings", "all"])]
        case: String,
        /// For resolution and findings: run directories (see the case).
        #[arg(long, value_delimiter = ',')]
        runs: Vec<PathBuf>,
        /// For resolution: the comparison time (us).
        #[arg(long = "t-us", default_value_t = 3.0)]
        t_us: f64,
        /// Small particle counts (the CI version).
        #[arg(long)]
        quick: bool,
        /// Report directory.
        #[arg(long, default_value = "docs/validation")]
        out: PathBuf,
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
        /// Append the figures to this CSV and redraw FILE.png: step time against
        /// particle count over every recorded case.
        #[arg(long, value_name = "FILE")]
        record: Option<PathBuf>,
        /// Start from this snapshot of a run of CONFIG instead of the initial state
        /// (a run spends most of its steps after the impact).
        #[arg(long, value_name = "SNAPSHOT")]
        from: Option<PathBuf>,
        /// Evaluate the pairs of still blocks too (the same results): times the pair
        /// loop where most pairs are still and skipped, such as at the start.
        #[arg(long)]
        all_pairs: bool,
    },
}

/// Image options shared by the analysis subcommands.
#[derive(clap::Args, Debug)]
struct ImageArgs {
    /// Camera field of view in the X-Z plane, mm: x0,x1,z0,z1 (400 x 250 pixels).
    #[arg(
        long = "fov-mm",
        value_delimiter = ',',
        allow_hyphen_values = true,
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
    /// Edge distance along survey lines against time, and the edge velocities, of a run
    /// or of laboratory frames (--frames, --background, --impact-px, --mm-per-px).
    Edges {
        /// The run directory (omit with --frames).
        run: Option<PathBuf>,
        /// Survey-line angles from the surface, from -X (degrees).
        #[arg(long, value_delimiter = ',', default_value = "15,30,45,60,75,90,105,120,135")]
        angles: Vec<f64>,
        /// Snapshot or frame times (us), at least two.
        #[arg(long = "t-us", value_delimiter = ',', default_value = "2.0,2.2,2.4,2.6,2.8,3.0")]
        t_us: Vec<f64>,
        #[command(flatten)]
        img: ImageArgs,
        /// Laboratory frames (8-bit PNG), one per --t-us.
        #[arg(long, value_delimiter = ',', requires_all = ["background", "impact_px", "mm_per_px"])]
        frames: Vec<PathBuf>,
        /// The background frame taken before the shot (subtracted, absolute difference).
        #[arg(long)]
        background: Option<PathBuf>,
        /// Impact point in the frames: column,row (pixels from the top-left corner).
        #[arg(long = "impact-px", value_delimiter = ',')]
        impact_px: Vec<f64>,
        /// Frame scale (mm per pixel).
        #[arg(long = "mm-per-px")]
        mm_per_px: Option<f64>,
        /// Out directory for --frames (default: ./analysis).
        #[arg(long)]
        out: Option<PathBuf>,
        /// With --frames: also measure this run (at the same times and angles, with
        /// --sph-gamma) and compare the velocities per survey line.
        #[arg(long)]
        compare: Option<PathBuf>,
        /// Gamma of the simulation images for --compare.
        #[arg(long = "sph-gamma", default_value_t = 3)]
        sph_gamma: u32,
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
    /// Velocity, acceleration and pressure against time of history particles.
    Histories {
        /// The run directory.
        run: PathBuf,
        /// Particle ids (must be in the history selection); default: the fastest ones
        /// that end faster than 2 u_pH(P_peak).
        #[arg(long, value_delimiter = ',')]
        ids: Vec<u32>,
        /// How many particles the default selection takes.
        #[arg(long, default_value_t = 6)]
        fastest: usize,
        /// Eq. 1 estimate dv = P_root dt / (rho L): P_root (GPa), dt (us), rho (kg/m^3), L (mm).
        #[arg(long, value_delimiter = ',', num_args = 1)]
        eq1: Vec<f64>,
    },
    /// The X-Z cross-section coloured by a field, or (--view xy) the ejecta from above.
    Slice {
        /// The run directory.
        run: PathBuf,
        /// Time of the snapshot (us).
        #[arg(long = "t-us", allow_negative_numbers = true)]
        t_us: f64,
        /// Field to colour by (any snapshot field; p and p_peak in GPa).
        #[arg(long, default_value = "p")]
        field: String,
        /// Window x0,x1,z0,z1 in mm (x0,x1,y0,y1 for --view xy).
        #[arg(long = "zoom-mm", value_delimiter = ',', allow_hyphen_values = true)]
        zoom_mm: Vec<f64>,
        /// xz (cross-section) or xy (ejecta projected from above).
        #[arg(long, default_value = "xz", value_parser = ["xz", "xy"])]
        view: String,
    },
    /// Highest pressure, its 99.9th percentile and the highest peak pressure per snapshot.
    Pressure {
        /// The run directory.
        run: PathBuf,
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
        Analyze::Edges {
            run,
            angles,
            t_us,
            img,
            frames,
            background,
            impact_px,
            mm_per_px,
            out: dir,
            compare,
            sph_gamma,
        } => {
            let print = |out: &mut dyn Write, lines: &[report::LineResult]| -> Result<()> {
                writeln!(out, "angle_deg,v_km_s,v_err_km_s")?;
                for l in lines {
                    match l.fit {
                        Some(f) => writeln!(out, "{},{:.4},{:.4}", l.angle, f.slope / 1e3, f.slope_err / 1e3)?,
                        None => writeln!(out, "{},,", l.angle)?,
                    }
                }
                Ok(())
            };
            match (run, frames.is_empty()) {
                (Some(run), true) => {
                    let (files, lines) = report::edges(&Run::open(&run, lib)?, &angles, &t_us, &img.fov()?, img.gamma)?;
                    print(out, &lines)?;
                    files
                }
                (None, false) => {
                    if frames.len() != t_us.len() {
                        bail!("--frames has {} files but --t-us has {} times", frames.len(), t_us.len());
                    }
                    let scale = mm_per_px.filter(|s| s.is_finite() && *s > 0.0);
                    let Some(scale) = scale else { bail!("--mm-per-px must be a positive number") };
                    if impact_px.len() != 2 {
                        bail!("--impact-px must be column,row");
                    }
                    let bg_path = background.expect("clap requires --background with --frames");
                    let gray = |p: &PathBuf| -> Result<::image::GrayImage> {
                        Ok(::image::open(p).with_context(|| p.display().to_string())?.to_luma8())
                    };
                    let bg = gray(&bg_path)?;
                    let imgs: Vec<(f64, ::image::GrayImage)> =
                        frames.iter().zip(&t_us).map(|(p, &t)| Ok((t * 1e-6, gray(p)?))).collect::<Result<_>>()?;
                    let (_, lines) =
                        report::lab_edges(&imgs, &bg, (impact_px[0], impact_px[1]), scale * 1e-3, img.gamma, &angles)?;
                    let dir = dir.unwrap_or_else(|| PathBuf::from("analysis"));
                    std::fs::create_dir_all(&dir).with_context(|| dir.display().to_string())?;
                    let mut files = report::write_survey(&dir, "exp_", &lines)?;
                    print(out, &lines)?;
                    if let Some(run) = compare {
                        let (_, sph) = report::edges(&Run::open(&run, lib)?, &angles, &t_us, &img.fov()?, sph_gamma)?;
                        files.extend(report::write_compare(&dir, &lines, &sph)?);
                    }
                    files
                }
                _ => bail!("give either a RUN directory or --frames (with --background, --impact-px, --mm-per-px)"),
            }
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
        Analyze::Histories { run, ids, fastest, eq1 } => {
            if !eq1.is_empty() {
                if eq1.len() != 4 || eq1.iter().any(|v| !(v.is_finite() && *v > 0.0)) {
                    bail!("--eq1 takes four positive numbers: P_root_gpa,dt_us,rho_kg_m3,L_mm");
                }
                let dv = report::eq1_velocity_boost(eq1[0] * 1e9, eq1[1] * 1e-6, eq1[2], eq1[3] * 1e-3);
                writeln!(out, "eq1_dv_km_s={:.4}", dv / 1e3)?;
            }
            let (files, chosen) = report::histories(&Run::open(&run, lib)?, &ids, fastest)?;
            writeln!(out, "ids={}", chosen.iter().map(|i| i.to_string()).collect::<Vec<_>>().join(","))?;
            files
        }
        Analyze::Slice { run, t_us, field, zoom_mm, view } => {
            let zoom = match zoom_mm.len() {
                0 => None,
                4 if zoom_mm[0] < zoom_mm[1] && zoom_mm[2] < zoom_mm[3] => {
                    Some([zoom_mm[0], zoom_mm[1], zoom_mm[2], zoom_mm[3]])
                }
                _ => bail!("--zoom-mm must be x0,x1,z0,z1 with x0 < x1 and z0 < z1"),
            };
            vec![report::slice(&Run::open(&run, lib)?, t_us, &field, zoom, view == "xy")?]
        }
        Analyze::Pressure { run } => report::pressure(&Run::open(&run, lib)?)?,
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
        Command::Validate { case, quick, out: dir, runs, t_us } => {
            let all = case == "all";
            if case == "resolution" {
                let (path, figs) =
                    crate::resolution::resolution_report(&dir, &runs, t_us).map_err(anyhow::Error::msg)?;
                writeln!(out, "particles,ncc,v_max_over_vi,m_vi,m_2vi,target_2vi,downstream,upstream,p_peak_gpa")?;
                for f in &figs {
                    writeln!(
                        out,
                        "{},{:.4},{:.4},{:.4e},{:.4e},{},{:.4e},{:.4e},{:.3}",
                        f.particles,
                        f.ncc,
                        f.v_max,
                        f.m_vi,
                        f.m_2vi,
                        f.target_2vi,
                        f.downstream,
                        f.upstream,
                        f.p_peak.0 / 1e9
                    )?;
                }
                eprintln!("wrote {}", path.display());
                return Ok(());
            }
            if case == "findings" {
                let [oblique, vertical] = runs.as_slice() else {
                    bail!(
                        "findings needs --runs OBLIQUE,VERTICAL (two finished impact runs), got {} directories",
                        runs.len()
                    );
                };
                let (path, f) =
                    crate::resolution::findings_report(&dir, oblique, vertical).map_err(anyhow::Error::msg)?;
                writeln!(
                    out,
                    "faster_than_vi,mass_faster_than_vi,target_2vi,downstream,upstream,azimuth_spread,azimuth_sd"
                )?;
                writeln!(
                    out,
                    "{},{:.4e},{},{:.4e},{:.4e},{:.4},{:.4}",
                    f.faster_than_vi.0,
                    f.faster_than_vi.1,
                    f.target_2vi,
                    f.down_up.0,
                    f.down_up.1,
                    f.azimuth.1,
                    f.azimuth.2
                )?;
                eprintln!("wrote {}", path.display());
                return Ok(());
            }
            if all || case == "planar" {
                let (path, results) = crate::validate::planar_report(&dir, quick).map_err(anyhow::Error::msg)?;
                writeln!(out, "v_km_s,p_sph_gpa,p_hugoniot_gpa,us_sph_km_s,us_hugoniot_km_s,wall_s")?;
                for r in &results {
                    writeln!(
                        out,
                        "{:.1},{:.4},{:.4},{:.4},{:.4},{:.1}",
                        r.v / 1e3,
                        r.end.p / 1e9,
                        r.hugoniot.p / 1e9,
                        r.us / 1e3,
                        r.hugoniot.us / 1e3,
                        r.wall_s
                    )?;
                }
                eprintln!("wrote {}", path.display());
            }
            if all || case == "contact" {
                let (path, results) =
                    crate::validate::contact::contact_report(&dir, quick).map_err(anyhow::Error::msg)?;
                writeln!(
                    out,
                    "contact_v_n_km_s,v_t_km_s,p_hugoniot_gpa,p_first_gpa,p_surface_gpa,p_deep_gpa,p_early_gpa,u_first_over_u_h,wall_s"
                )?;
                for r in &results {
                    writeln!(
                        out,
                        "{:.2},{:.2},{:.4},{:.4},{:.4},{:.4},{:.4},{:.4},{:.1}",
                        r.case.v_n / 1e3,
                        r.case.v_t / 1e3,
                        r.hugoniot.p / 1e9,
                        r.p_first / 1e9,
                        r.p_surface / 1e9,
                        r.p_deep / 1e9,
                        r.p_early / 1e9,
                        r.u_first / r.u_hugoniot(),
                        r.wall_s
                    )?;
                }
                eprintln!("wrote {}", path.display());
            }
            if all || case == "sedov" {
                let (path, r) = crate::validate::sedov_report(&dir, quick).map_err(anyhow::Error::msg)?;
                writeln!(out, "sedov_t_ms,r_exact_m,r_sph_m,peak_rho_ratio,energy_drift,wall_s")?;
                for p in &r.points {
                    writeln!(
                        out,
                        "{:.3},{:.5},{:.5},{:.3},{:.3e},{:.1}",
                        p.t * 1e3,
                        p.r_exact,
                        p.r_sph,
                        p.peak,
                        r.energy_drift,
                        r.wall_s
                    )?;
                }
                eprintln!("wrote {}", path.display());
            }
            if all || case == "noh" {
                let (path, r) = crate::validate::noh_report(&dir, quick).map_err(anyhow::Error::msg)?;
                writeln!(
                    out,
                    "noh_t_s,r_exact_m,r_sph_m,plateau_rho,peak_rho,inflow_error,inner_speed,energy_drift,wall_s"
                )?;
                for p in &r.points {
                    writeln!(
                        out,
                        "{:.3},{:.5},{:.5},{:.3},{:.3},{:.4},{:.4},{:.3e},{:.1}",
                        p.t,
                        p.r_exact,
                        p.r_sph,
                        p.plateau,
                        p.peak,
                        p.inflow_error,
                        p.inner_speed,
                        r.energy_drift,
                        r.wall_s
                    )?;
                }
                eprintln!("wrote {}", path.display());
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
        Command::Bench { config, steps, warmup, threads, json, record, from, all_pairs } => {
            set_threads(threads)?;
            let (cfg, lib) = Config::load(&config, &lib)?;
            if steps == 0 {
                bail!("--steps must be at least 1");
            }
            let start = match &from {
                Some(path) => {
                    let snap = crate::snapshot::Snapshot::open(path)?;
                    let p = snap.to_particles().with_context(|| format!("{}", path.display()))?;
                    Some((p, snap.header.time_s, snap.header.step))
                }
                None => None,
            };
            let report = crate::bench::bench(&cfg, &lib, warmup, steps, start, all_pairs).map_err(|e| match &from {
                Some(f) => anyhow::anyhow!("--from {}: {e}", f.display()),
                None => anyhow::anyhow!(e),
            })?;
            let lines = report.lines();
            if json {
                let body: Vec<String> = lines.iter().map(|(k, v)| format!("\"{k}\": {v}")).collect();
                writeln!(out, "{{{}}}", body.join(", "))?;
            } else {
                for (k, v) in lines {
                    writeln!(out, "{k}={v}")?;
                }
            }
            if let Some(csv) = record {
                let png = crate::bench::record(&csv, &config.display().to_string(), &report)?;
                eprintln!("recorded in {}, plot {}", csv.display(), png.display());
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
