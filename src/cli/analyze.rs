//! `ejecta analyze`: the paper's analysis of a run, CSV and PNG under `RUN/analysis/`.

use anyhow::{Context, Result, bail};
use clap::Subcommand;
use ejecta::physics::materials::MaterialLibrary;
use std::io::Write;
use std::path::PathBuf;

/// Image options shared by the analysis subcommands.
#[derive(clap::Args, Debug)]
pub struct ImageArgs {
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
    fn fov(&self) -> Result<ejecta::analysis::image::Fov> {
        let f = &self.fov_mm;
        if f.len() != 4 || !(f[0] < f[1] && f[2] < f[3]) || f.iter().any(|v| !v.is_finite()) {
            bail!("--fov-mm must be x0,x1,z0,z1 with x0 < x1 and z0 < z1, got {f:?}");
        }
        Ok(ejecta::analysis::image::Fov {
            x0: f[0] * 1e-3,
            x1: f[1] * 1e-3,
            z0: f[2] * 1e-3,
            z1: f[3] * 1e-3,
            nx: 400,
            nz: 250,
        })
    }
}

/// The options of `analyze edges`.
#[derive(clap::Args, Debug)]
pub struct EdgesArgs {
    /// The run directory (omit with --frames).
    pub run: Option<PathBuf>,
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
}

#[derive(Subcommand, Debug)]
pub enum Analyze {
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
    Edges(EdgesArgs),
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
    /// Peak pressure along the target's surface through the impact point, downrange, at the last snapshot.
    Surface {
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

pub fn analyze(what: Analyze, lib: &MaterialLibrary, out: &mut impl Write) -> Result<()> {
    use ejecta::analysis::report;
    let clock = std::time::Instant::now();
    let files = match what {
        Analyze::Image { run, t_us, img } => report::image(&open_run(&run, lib)?, t_us, &img.fov()?, img.gamma)?,
        Analyze::Edges(args) => edges(args, lib, out)?,
        Analyze::Ncc { a, b, t_us, img } => {
            let r = match t_us {
                Some(t) => {
                    let fov = img.fov()?;
                    let edge = |dir: &PathBuf| -> Result<::image::GrayImage> {
                        let s = open_run(dir, lib)?.at(t)?;
                        let edge = report::snapshot_edge(&s, &fov, img.gamma)?.1;
                        if edge.contour.is_empty() {
                            bail!("{}: {}", dir.display(), report::no_edge(t, img.gamma));
                        }
                        Ok(edge.processed)
                    };
                    report::ncc_of(&edge(&a)?, &edge(&b)?, "ncc")?
                }
                None => {
                    if let Some(dir) = [&a, &b].into_iter().find(|p| p.is_dir()) {
                        bail!(
                            "{} is a run directory: give --t-us to compare two runs' images at that time",
                            dir.display()
                        );
                    }
                    report::ncc_of(&report::load_binary(&a)?, &report::load_binary(&b)?, "ncc")?
                }
            };
            writeln!(out, "{r:.6}")?;
            Vec::new()
        }
        Analyze::Velocities { run, t_us, v_min, img } => {
            report::velocities(&open_run(&run, lib)?, t_us, &img.fov()?, img.gamma, v_min * 1e3)?
        }
        Analyze::Histories { run, ids, fastest, eq1 } => {
            if !eq1.is_empty() {
                if eq1.len() != 4 || eq1.iter().any(|v| !(v.is_finite() && *v > 0.0)) {
                    bail!("--eq1 takes four positive numbers: P_root_gpa,dt_us,rho_kg_m3,L_mm");
                }
                let dv = report::eq1_velocity_boost(eq1[0] * 1e9, eq1[1] * 1e-6, eq1[2], eq1[3] * 1e-3);
                writeln!(out, "eq1_dv_km_s={:.4}", dv / 1e3)?;
            }
            let (files, chosen) = report::histories(&open_run(&run, lib)?, &ids, fastest)?;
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
            vec![report::slice(&open_run(&run, lib)?, t_us, &field, zoom, view == "xy")?]
        }
        Analyze::Pressure { run } => report::pressure(&open_run(&run, lib)?)?,
        Analyze::Surface { run } => ejecta::analysis::surface::surface_peak(&open_run(&run, lib)?)?,
        Analyze::PeakPressure { run, v_min } => report::peak_pressure(&open_run(&run, lib)?, v_min * 1e3)?,
    };
    for f in &files {
        eprintln!("wrote {}", f.display());
    }
    eprintln!("analysis took {:.2} s", clock.elapsed().as_secs_f64());
    Ok(())
}

/// `analyze edges` of a run or of laboratory frames; prints the velocities per line.
fn edges(a: EdgesArgs, lib: &MaterialLibrary, out: &mut impl Write) -> Result<Vec<PathBuf>> {
    use ejecta::analysis::report;
    let EdgesArgs { run, angles, t_us, img, frames, background, impact_px, mm_per_px, out: dir, compare, sph_gamma } =
        a;
    if let Some(bad) = angles.iter().find(|a| !(0.0..=180.0).contains(*a)) {
        bail!("--angles: each survey line is 0 to 180 degrees from the surface (from -X), got {bad}");
    }
    if let Some(bad) = impact_px.iter().find(|v| !v.is_finite()) {
        bail!("--impact-px must be two finite pixel coordinates, got {bad}");
    }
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
            let (files, lines) = report::edges(&open_run(&run, lib)?, &angles, &t_us, &img.fov()?, img.gamma)?;
            print(out, &lines)?;
            Ok(files)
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
                let (_, sph) = report::edges(&open_run(&run, lib)?, &angles, &t_us, &img.fov()?, sph_gamma)?;
                files.extend(report::write_compare(&dir, &lines, &sph)?);
            }
            Ok(files)
        }
        _ => bail!("give either a RUN directory or --frames (with --background, --impact-px, --mm-per-px)"),
    }
}

/// Opens a run for analysis, warning of snapshots that are damaged (the analysis uses
/// the others).
fn open_run(dir: &std::path::Path, lib: &MaterialLibrary) -> Result<ejecta::analysis::Run> {
    let run = ejecta::analysis::Run::open(dir, lib)?;
    for (_, why) in &run.damaged {
        eprintln!("warning: left out: {why}");
    }
    Ok(run)
}
