//! `ylgs calibrate camera|range|galvo|tool|plate`: each procedure on the
//! configured station (the simulator by default), with progress on stderr,
//! a pass/fail check against its threshold, and the result saved into the
//! calibration folder (atomically, previous file kept as `.bak`); and
//! `verify` and `report` (their own files).

use std::path::{Path, PathBuf};

use anyhow::Context;
use clap::{Args, Subcommand};

use crate::calibration::camera;
use crate::calibration::files;
use crate::calibration::galvo::RasterPlan;
use crate::calibration::jobs::{self, Job};
use crate::calibration::set::{self, CalibrationSet};

pub use super::station_setup::StationArgs;
use super::station_setup::{CliTechnician, config_of, open_station};

/// What to do with the result.
#[derive(Debug, Args)]
pub struct SaveArgs {
    /// Save into the calibration folder.
    #[arg(long)]
    save: bool,
    /// Save to this file instead (implies --save).
    #[arg(long)]
    out: Option<PathBuf>,
    /// Save even when the result fails its quality threshold.
    #[arg(long)]
    force: bool,
    /// Print the result as one JSON object (the fitted values, their σ,
    /// `"pass"` and `"saved"`) instead of text.
    #[arg(long)]
    json: bool,
}

impl SaveArgs {
    fn target(&self, st: &StationArgs, name: &str) -> Option<PathBuf> {
        self.out
            .clone()
            .or_else(|| self.save.then(|| st.calib_dir.join(name)))
    }
}

/// `ylgs calibrate camera`.
#[derive(Debug, Args)]
pub struct CameraArgs {
    /// A folder of images or a glob pattern.
    #[arg(long, required_unless_present = "sim")]
    images: Option<String>,
    /// Calibrate on the simulated station: it renders the board's views.
    #[arg(long, conflicts_with = "images")]
    sim: bool,
    /// Views to render with --sim.
    #[arg(long, default_value_t = 24)]
    views: usize,
    /// Chessboard inner corners, COLSxROWS.
    #[arg(long, default_value = "9x6", conflicts_with = "charuco")]
    board: String,
    /// A ChArUco board instead: its squares, COLSxROWS, as OpenCV's
    /// `CharucoBoard` counts them (7x5 has 6×4 inner corners).
    #[arg(long, requires = "marker_mm")]
    charuco: Option<String>,
    /// Side of the board's squares, mm.
    #[arg(long, default_value_t = 25.0)]
    square_mm: f64,
    /// Side of the ChArUco markers, mm.
    #[arg(long)]
    marker_mm: Option<f64>,
    /// Dictionary of the ChArUco markers (`DICT_6X6_250`, …).
    #[arg(long, default_value = "DICT_6X6_250")]
    dict: String,
    /// Fewest usable views accepted (at least 3).
    #[arg(long, default_value_t = camera::MIN_VIEWS)]
    min_views: usize,
    #[command(flatten)]
    station: StationArgs,
    #[command(flatten)]
    save: SaveArgs,
}

/// `ylgs calibrate …`.
#[derive(Debug, Subcommand)]
pub enum CalibrateCommand {
    /// Camera intrinsics from chessboard or ChArUco views:
    /// `{"fx","fy","cx","cy","dist","std","per_view","rms_px","views_used",…}`.
    #[command(after_help = "Examples:\n  \
        ylgs calibrate camera --images '/usr/share/doc/opencv-doc/examples/data/left[0-9]*.jpg' \
        --board 9x6 --square-mm 25 --out left-camera.yaml --json\n  \
        ylgs calibrate camera --sim --views 24 --board 13x7 --square-mm 40 --save")]
    Camera(CameraArgs),
    /// Rangefinder `Z = k·Z_meas + b`: from a CSV of `reference_mm,reading_mm`
    /// pairs, or measured on the simulated station against its reference.
    #[command(after_help = "Examples:\n  \
        ylgs calibrate range --save\n  \
        ylgs calibrate range --pairs pairs.csv --out range.toml --json")]
    Range {
        /// A CSV of `reference_mm,reading_mm` pairs measured at the station
        /// (a header line and `#` comments allowed) instead of measuring.
        #[arg(long)]
        pairs: Option<PathBuf>,
        #[command(flatten)]
        station: StationArgs,
        #[command(flatten)]
        save: SaveArgs,
    },
    /// Galvo beam model: raster with the plate at two or more distances, fit.
    #[command(after_help = "Example:\n  \
        ylgs calibrate galvo --distances 900,1200,1500 --grid 11x9 --save")]
    Galvo {
        /// Plate distances, mm, comma-separated.
        #[arg(long, default_value = "900,1200,1500")]
        distances: String,
        /// Raster points, COLSxROWS.
        #[arg(long, default_value = "11x9")]
        grid: String,
        /// Half widths of the raster in optical angle, degrees (x,y).
        #[arg(long, default_value = "9,8")]
        half_angle_deg: String,
        /// Range readings per raster point (median).
        #[arg(long, default_value_t = 5)]
        shots: usize,
        #[command(flatten)]
        station: StationArgs,
        #[command(flatten)]
        save: SaveArgs,
    },
    /// Plate pose: ranged plane + detected holes registered to the layout.
    #[command(after_help = "Example:\n  ylgs calibrate plate --save --json")]
    Plate {
        #[command(flatten)]
        station: StationArgs,
        #[command(flatten)]
        save: SaveArgs,
    },
    /// Torch tool: the nozzle tip in the torch frame (pivot or the paper's method).
    #[command(after_help = "Examples:\n  \
        ylgs calibrate tool --save\n  \
        ylgs calibrate tool --method paper --poses 8 --save")]
    Tool {
        /// pivot (the torch turned about its resting tip: solves for the tip)
        /// or paper (tip D known: the hole's centre from the plate calibration).
        #[arg(long, default_value = "pivot")]
        method: String,
        /// Torch poses to measure.
        #[arg(long)]
        poses: Option<usize>,
        /// Hole the nozzle rests in (default: the one nearest the layout centre).
        #[arg(long)]
        hole: Option<String>,
        /// Range readings per fiducial (median).
        #[arg(long, default_value_t = 30)]
        shots: usize,
        #[command(flatten)]
        station: StationArgs,
        #[command(flatten)]
        save: SaveArgs,
    },
    /// Daily verification: the laser ranges bare plate next to N holes
    /// spread over the sheet, each point is compared with where the
    /// calibrations put it (the galvo's beam on the plate calibration's
    /// plane); PASS when every residual is within k × the largest σ the
    /// calibrations' stated uncertainty and the measurement noise predict.
    /// The result is appended to the weld journal as a chained
    /// `verification` record. Exit 0 on PASS, 1 on FAIL.
    #[command(
        after_help = "Defaults: 8 holes, 60 readings per point (the median's noise under the calibrations' own), k = 3; the journal         is --journal, else the station file's [verification] journal, else none (the         result is then only printed).\n\nExamples:\n  \
        ylgs calibrate verify --journal welds.jsonl\n  \
        ylgs calibrate verify --holes 12 --json --journal welds.jsonl --operator ana"
    )]
    Verify(super::verify::VerifyArgs),
    /// The calibration report of a calibration folder: each calibration's
    /// numbers with their standard deviations (or "not calibrated"), the
    /// camera's per-view errors, coverage and uncertainty maps and residual
    /// plot, the station and calibration files with their SHA-256, and the
    /// date, as a PDF (and as JSON with --json). A malformed file is an
    /// error naming it.
    #[command(after_help = "Examples:\n  \
        ylgs calibrate report --calib-dir calib --out calibration-report.pdf\n  \
        ylgs calibrate report --calib-dir calib --json")]
    Report(super::calib_report::CalibReportArgs),
}
/// Saves when asked, unless the result failed its threshold (and not
/// forced); `verdict` gives the measured values and the threshold.
fn save_checked(
    save: &SaveArgs,
    target: Option<PathBuf>,
    pass: bool,
    verdict: &str,
    write: impl FnOnce(&Path) -> Result<(), files::CalibFileError>,
) -> anyhow::Result<Option<PathBuf>> {
    let Some(path) = target else {
        return Ok(None);
    };
    if !pass && !save.force {
        anyhow::bail!(
            "the result fails its threshold ({verdict}); {} was not changed (use --force to save anyway)",
            path.display()
        );
    }
    if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).with_context(|| format!("cannot create {}", dir.display()))?;
    }
    write(&path)?;
    Ok(Some(path))
}

fn print_result(
    json: bool,
    mut v: serde_json::Value,
    pass: bool,
    saved: &Option<PathBuf>,
    text: impl FnOnce(),
) -> anyhow::Result<()> {
    v["pass"] = serde_json::Value::Bool(pass);
    v["saved"] = saved
        .as_ref()
        .map_or(serde_json::Value::Null, |p| p.display().to_string().into());
    super::print_json_or(json, &v, || {
        text();
        println!("{}", if pass { "PASS" } else { "FAIL" });
        if let Some(p) = saved {
            println!("wrote {}", p.display());
        }
    })
}

fn parse_list(s: &str, what: &str) -> anyhow::Result<Vec<f64>> {
    s.split(',')
        .map(|v| {
            v.trim().parse::<f64>().map_err(|_| {
                anyhow::anyhow!("{what}: expected numbers separated by commas, found {s:?}")
            })
        })
        .collect()
}

fn parse_grid(s: &str) -> anyhow::Result<(usize, usize)> {
    let bad = || anyhow::anyhow!("--grid: expected COLSxROWS such as 11x9, found {s:?}");
    let (a, b) = s.split_once(['x', 'X']).ok_or_else(bad)?;
    Ok((
        a.trim().parse().map_err(|_| bad())?,
        b.trim().parse().map_err(|_| bad())?,
    ))
}

pub fn calibrate(what: CalibrateCommand) -> anyhow::Result<()> {
    match what {
        CalibrateCommand::Camera(args) => calibrate_camera(&args),
        CalibrateCommand::Range {
            pairs,
            station,
            save,
        } => {
            let pairs = pairs.map(|p| read_pairs(&p)).transpose()?;
            run_job(&Job::Range, pairs, &station, &save)
        }
        CalibrateCommand::Galvo {
            distances,
            grid,
            half_angle_deg,
            shots,
            station,
            save,
        } => {
            let distances = parse_list(&distances, "--distances")?;
            let (cols, rows) = parse_grid(&grid)?;
            let half = parse_list(&half_angle_deg, "--half-angle-deg")?;
            let [hx, hy] = half[..] else {
                anyhow::bail!(
                    "--half-angle-deg: expected two numbers x,y, found {half_angle_deg:?}"
                );
            };
            let plan = RasterPlan {
                cols,
                rows,
                half_angle_deg: [hx, hy],
                shots,
                ..RasterPlan::default()
            };
            run_job(
                &Job::Galvo {
                    distances_mm: distances,
                    plan,
                },
                None,
                &station,
                &save,
            )
        }
        CalibrateCommand::Plate { station, save } => run_job(&Job::Plate, None, &station, &save),
        CalibrateCommand::Tool {
            method,
            poses,
            hole,
            shots,
            station,
            save,
        } => {
            let pivot = match method.as_str() {
                "pivot" => true,
                "paper" => false,
                _ => anyhow::bail!("--method: expected pivot or paper, found {method:?}"),
            };
            let poses = poses.unwrap_or(if pivot { 24 } else { 8 });
            if pivot && poses < 4 {
                anyhow::bail!("--poses: pivot calibration needs 4 or more, found {poses}");
            }
            let job = Job::Tool {
                pivot,
                poses,
                hole,
                shots,
            };
            run_job(&job, None, &station, &save)
        }
        CalibrateCommand::Verify(args) => super::verify::run(&args),
        CalibrateCommand::Report(args) => super::calib_report::run(&args),
    }
}

fn calibrate_camera(a: &CameraArgs) -> anyhow::Result<()> {
    let board = match (&a.charuco, a.marker_mm) {
        (Some(squares), Some(marker_mm)) => {
            camera::Board::parse_charuco(squares, a.square_mm, marker_mm, &a.dict)?
        }
        _ => camera::Board::parse(&a.board, a.square_mm)?,
    };
    if a.min_views < camera::MIN_VIEWS_POSSIBLE {
        anyhow::bail!(
            "--min-views: Zhang's method needs at least {}, found {}",
            camera::MIN_VIEWS_POSSIBLE,
            a.min_views
        );
    }
    let cal = match (&a.images, a.sim) {
        (Some(spec), false) => {
            camera::calibrate_files(&camera::list_images(spec)?, &board, a.min_views)?
        }
        _ => {
            if !(1..=100).contains(&a.views) {
                anyhow::bail!("--views: expected 1–100, found {}", a.views);
            }
            let grays = camera::sim_views(&config_of(&a.station)?, a.views, &board)?;
            camera::calibrate_views(grays, &board, a.min_views)?
        }
    };
    let pass = cal.rms_px <= jobs::CAMERA_RMS_PX;
    let save = &a.save;
    let saved = save_checked(
        save,
        save.target(&a.station, set::CAMERA_FILE),
        pass,
        &jobs::verdict(
            &format!("RMS {:.3} px", cal.rms_px),
            &format!("RMS ≤ {} px", jobs::CAMERA_RMS_PX),
        ),
        |p| files::write_camera_yaml(p, &cal),
    )?;
    let c = &cal.camera;
    let v = serde_json::json!({
        "fx": c.fx, "fy": c.fy, "cx": c.cx, "cy": c.cy, "dist": c.dist,
        "std": cal.std, "per_view": cal.per_view, "board": board.describe(),
        "covariance": cal.covariance, "uncertainty": cal.uncertainty,
        "rms_px": cal.rms_px, "views_used": cal.views_used.len(),
        "views": cal.views_used, "per_view_rms_px": cal.per_view_rms_px,
        "rejected_views": cal.rejected_views, "no_board": cal.no_board,
        "coverage": cal.coverage, "image_width": c.width, "image_height": c.height,
    });
    print_result(save.json, v, pass, &saved, || {
        for line in jobs::camera_summary(&cal) {
            println!("{line}");
        }
    })
}
/// Runs a station job on the configured station and reports it.
fn run_job(
    job: &Job,
    pairs: Option<Vec<(f64, f64)>>,
    st: &StationArgs,
    save: &SaveArgs,
) -> anyhow::Result<()> {
    let config = config_of(st)?;
    let set = CalibrationSet::load(&st.calib_dir, &config);
    warn_nominal(&set, job.needs());
    let mut opened = open_station(&config)?;
    let mut tech = CliTechnician::new(&opened, &config);
    tech.pairs = pairs;
    let mut bar = super::progress::Progress::new(job.name());
    let mut progress = |stage: &str, i: usize, n: usize| bar.update(stage, i, n);
    let result = jobs::run(
        job,
        &mut opened.station,
        &config,
        &set,
        &mut tech,
        &mut progress,
    )?;
    drop(bar);
    let calibration = &result.calibration;
    let target = save.target(st, calibration.file_name());
    if !result.pass && !save.force && target.is_some() {
        // The save is refused below: say first what was measured.
        for line in &result.summary {
            eprintln!("{line}");
        }
    }
    let saved = save_checked(
        save,
        target,
        result.pass,
        &result.against_threshold(),
        |p| calibration.write(p),
    )?;
    let mut v = calibration.to_json();
    for (k, x) in &result.extra {
        v[k] = x.clone();
    }
    print_result(save.json, v, result.pass, &saved, || {
        for line in &result.summary {
            println!("{line}");
        }
    })
}

pub(super) fn warn_nominal(set: &CalibrationSet, needed: &[&str]) {
    for p in &set.provenance {
        if needed.contains(&p.name) {
            if p.file.is_none() {
                eprintln!(
                    "warning: no {} calibration in force; using the station file's nominal values",
                    p.name
                );
            }
            if let Some(problem) = &p.problem {
                eprintln!("warning: {problem}");
            }
        }
    }
}

/// Reads `reference_mm,reading_mm` lines (a header and `#` comments allowed).
fn read_pairs(path: &Path) -> anyhow::Result<Vec<(f64, f64)>> {
    let text =
        std::fs::read_to_string(path).with_context(|| format!("cannot read {}", path.display()))?;
    let mut out = Vec::new();
    for (i, line) in text.lines().enumerate() {
        let t = line.trim();
        if t.is_empty() || t.starts_with('#') {
            continue;
        }
        let f: Vec<&str> = t.split([',', ';', '\t']).map(str::trim).collect();
        let nums: Option<Vec<f64>> = f.iter().map(|v| v.parse().ok()).collect();
        match nums {
            Some(n) if n.len() == 2 => out.push((n[0], n[1])),
            _ if out.is_empty() && i == 0 => continue, // header
            _ => anyhow::bail!(
                "{}: line {}: expected two numbers reference_mm,reading_mm, found {t:?}",
                path.display(),
                i + 1
            ),
        }
    }
    Ok(out)
}
