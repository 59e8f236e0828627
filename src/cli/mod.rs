//! The `ejecta` command line: a thin layer that parses arguments, calls the library
//! and prints its results.
//!
//! Every failure prints one line, `error: ...`, naming what is wrong, and exits non-zero.

mod analyze;
mod bench;
mod csv;
mod inspect;
mod progress;
mod tables;
mod validate;

use analyze::Analyze;
use anyhow::{Context, Result, bail};
use clap::{CommandFactory, FromArgMatches, Parser, Subcommand};
use ejecta::config::Config;
use ejecta::physics::materials::MaterialLibrary;
use ejecta::run::RunOptions;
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
        /// Go on although the estimated output (snapshots) exceeds the free disk.
        #[arg(long)]
        force_disk: bool,
        /// Go on although the estimated memory exceeds what the system has available.
        #[arg(long)]
        force_memory: bool,
    },
    /// Print a snapshot's or history's header, statistics, or particles.
    Inspect {
        /// A snapshot (RUN/snapshots/snap_NNNNN.ejs) or history (RUN/history.ejh) file,
        /// or a run directory (its bodies, snapshots and state).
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
        /// Compare every column with its checksum (of the snapshot, or of every snapshot
        /// of a run directory); exits with an error naming each damaged column.
        #[arg(long)]
        verify: bool,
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
        /// runs, needs --runs OBLIQUE,VERTICAL), symmetry (finished runs without and with
        /// mirror planes compared, needs --runs FULL,MIRRORED[,FULL,MIRRORED]), or all
        /// (the cases that run their own simulations: planar, contact, sedov, noh).
        #[arg(default_value = "all", value_parser = ["planar", "contact", "sedov", "noh", "resolution", "findings", "symmetry", "all"])]
        case: String,
        /// For resolution, findings and symmetry: run directories (see the case).
        #[arg(long, value_delimiter = ',')]
        runs: Vec<PathBuf>,
        /// For resolution: the comparison time (us).
        #[arg(long = "t-us", default_value_t = 3.0)]
        t_us: f64,
        /// Small particle counts (the CI version).
        #[arg(long)]
        quick: bool,
        /// Report directory (default: docs/validation, where that directory exists, as
        /// in the repository).
        #[arg(long)]
        out: Option<PathBuf>,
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
        /// Simulate the kept side of these mirror planes only (x, y; comma-separated), with
        /// ghosts beside them: what a half (y) or quarter (x,y) domain holds and costs.
        /// Without, the config's `[symmetry] planes`.
        #[arg(long, value_delimiter = ',', value_name = "PLANE[,PLANE]")]
        planes: Vec<String>,
    },
}

/// Formats of `ejecta export`.
#[derive(Clone, Copy, Debug, clap::ValueEnum)]
enum ExportFormat {
    /// VTK XML unstructured grid (.vtu) + ParaView collection (.pvd).
    Vtk,
}

/// The command line, every subcommand taking negative numbers as values, so that
/// `--gamma -1` is told what is wrong with -1 rather than that it is an unknown flag.
fn command() -> clap::Command {
    fn negative(c: clap::Command) -> clap::Command {
        c.allow_negative_numbers(true).mut_subcommands(negative)
    }
    negative(Cli::command())
}

/// Parses the process arguments and runs; the exit code says whether it worked.
pub fn main() -> ExitCode {
    let cli = match command().try_get_matches().and_then(|m| Cli::from_arg_matches(&m)) {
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
        // A run stopped by Ctrl-C or SIGTERM: 128 + SIGINT, as shells report it.
        Err(e) if e.downcast_ref::<Stopped>().is_some() => {
            eprintln!("{e}");
            ExitCode::from(130)
        }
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
        Command::Eos { material, rho, u } => tables::eos_table(&mut out, lib.get(&material)?, &rho, &u),
        Command::Hugoniot { material, up, p, impact, rho0 } => {
            tables::hugoniot_table(&mut out, lib.get(&material)?, rho0, &up, &p, &impact)
        }
        Command::Materials => tables::materials_table(&mut out, &lib),
        Command::Run { config, out: dir, force, until_us, threads, resume, force_disk, force_memory } => {
            set_threads(threads)?;
            let (cfg, lib) = Config::load(&config, &lib)?;
            if let Some(t) = until_us
                && !(t.is_finite() && t > cfg.run.t_start_us)
            {
                bail!("--until-us must be a finite time after the run's start ({} us), got {t}", cfg.run.t_start_us);
            }
            let opts = RunOptions { out: dir.clone(), force, until_us, resume, force_disk, force_memory };
            match progress::run_with_progress(&cfg, &lib, opts)? {
                progress::Finished::AtEnd => Ok(()),
                progress::Finished::Stopped { t_us } => Err(Stopped(format!(
                    "stopped by a signal at t = {t_us:.4} us, the state written: continue with `ejecta run {} --out {} \
                     --resume`",
                    config.display(),
                    dir.display()
                ))
                .into()),
            }
        }
        Command::Inspect { file, json, stats, ids, verify } => {
            if verify {
                inspect::verify(&mut out, &file)
            } else {
                inspect::inspect(&mut out, &file, json, stats, &ids)
            }
        }
        Command::Track { run, ids, fields, history } => inspect::track(&mut out, &run, &ids, &fields, history),
        Command::Validate { case, quick, out: dir, runs, t_us } => {
            let dir = validate::report_dir(dir)?;
            validate::validate(&mut out, &case, quick, &dir, &runs, t_us)
        }
        Command::Analyze { what } => analyze::analyze(what, &lib, &mut out),
        Command::Export { run, format: ExportFormat::Vtk, t_us } => {
            let pvd = ejecta::io::export::export_vtk(&run, &t_us)?;
            eprintln!("wrote {}", pvd.display());
            Ok(())
        }
        Command::Bench { config, steps, warmup, threads, json, record, from, all_pairs, planes } => {
            set_threads(threads)?;
            let (cfg, lib) = Config::load(&config, &lib)?;
            let opts = bench::Options { steps, warmup, json, record, from, all_pairs, planes };
            bench::bench(&mut out, &config, &cfg, &lib, opts)
        }
    }
}

/// A run that a signal stopped before its end, with what to do next.
#[derive(Debug)]
struct Stopped(String);

impl std::fmt::Display for Stopped {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.0)
    }
}

impl std::error::Error for Stopped {}

/// The most worker threads `--threads` takes.
const MAX_THREADS: usize = 1024;

fn set_threads(threads: Option<usize>) -> Result<()> {
    if let Some(n) = threads {
        // Each thread is an OS thread with its own stack: far more than cores only
        // slows the pair loop, and tens of thousands take the system minutes to make.
        if !(1..=MAX_THREADS).contains(&n) {
            bail!("--threads must be 1 to {MAX_THREADS}, got {n}");
        }
        rayon::ThreadPoolBuilder::new().num_threads(n).build_global().context("--threads")?;
    }
    Ok(())
}
