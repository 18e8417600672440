//! The station calibrations as jobs that drive the devices — rangefinder,
//! galvo, plate, tool — shared by `ylgs calibrate` and the GUI's wizards:
//! each runs with a `Technician` (who moves the plate or the torch when
//! asked: the simulator's scenario, a prompt on stdin, or the wizard's
//! Continue button) and reports progress; the result carries its pass/fail
//! threshold, a summary and the file it would be saved as. Nothing is
//! written here: saving is the caller's decision.

use std::path::Path;

use nalgebra::Point2;
use opencv::core::Mat;

use super::camera::{self, Board, CameraCalibration};
use super::files::{self, CalibFileError, now_rfc3339};
use super::galvo::{self, GalvoCalibration, RasterPlan};
use super::measure::Ranger;
use super::plate::{self, PlateCalibration, PlateInputs, PlatePlan};
use super::range::{self, RangeCalibration};
use super::set::{self, CalibrationSet};
pub use super::technician::{Technician, TechnicianError};
use super::tool::{self, ToolCalibration};
use crate::config::StationConfig;
use crate::devices::DeviceError;
use crate::layout::Hole;
use crate::station::Station;

/// Why a calibration job stopped.
#[derive(Debug, thiserror::Error)]
pub enum JobError {
    /// A step the technician was asked for did not happen (or they cancelled).
    #[error(transparent)]
    Technician(#[from] TechnicianError),
    /// A device (camera, galvo, rangefinder) failed.
    #[error(transparent)]
    Device(#[from] DeviceError),
    /// An OpenCV call on a live frame failed.
    #[error(transparent)]
    OpenCv(#[from] opencv::Error),
    /// The camera calibration failed.
    #[error(transparent)]
    Camera(#[from] camera::CameraCalError),
    /// The rangefinder fit failed.
    #[error(transparent)]
    Range(#[from] range::RangeCalError),
    /// The galvo calibration failed.
    #[error(transparent)]
    Galvo(#[from] galvo::GalvoCalError),
    /// The plate registration failed.
    #[error(transparent)]
    Plate(#[from] plate::PlateCalError),
    /// The tool calibration failed.
    #[error(transparent)]
    Tool(#[from] tool::ToolCalError),
    /// The live capture did not collect enough distinct views in time.
    #[error(
        "only {got} of {wanted} views in {} minutes: move the board to new parts of the picture", LIVE_CAPTURE_TIMEOUT.as_secs() / 60
    )]
    TooFewLiveViews {
        /// Views captured.
        got: usize,
        /// Views asked for.
        wanted: usize,
    },
    /// Too few rangefinder readings at one reference distance.
    #[error(
        "only {got} of {shots} readings at {reference_mm:.0} mm: is the target in the beam?",
        shots = RANGE_SHOTS
    )]
    TooFewReadings {
        /// Readings with a distance.
        got: usize,
        /// The reference distance, mm.
        reference_mm: f64,
    },
    /// A pivot calibration was asked for with fewer than 4 poses.
    #[error("pivot calibration needs 4 or more poses, found {0}")]
    TooFewPoses(usize),
    /// The hole named for the tool calibration is not in the layout.
    #[error("no hole {0:?} in the station's layout")]
    NoSuchHole(String),
    /// The station's layout has no hole to rest the nozzle in.
    #[error("the station's layout has no holes")]
    NoHoles,
}

/// Coverage grid of the live capture (cells across, down): the camera
/// report's.
const COVERAGE: (usize, usize) = camera::COVERAGE_GRID;
/// How long the live capture waits for its views.
const LIVE_CAPTURE_TIMEOUT: std::time::Duration = std::time::Duration::from_secs(600);

/// Live chessboard capture: a view is taken when the board is found, has
/// held still since the last frame (mean corner motion < 1 px) and covers
/// a coverage cell no earlier view covered.
fn capture_views(
    station: &mut Station,
    n: usize,
    board: &Board,
    tech: &mut dyn Technician,
    progress: Progress<'_>,
) -> Result<Vec<(std::path::PathBuf, Mat)>, JobError> {
    let mut views = Vec::new();
    let mut covered = vec![false; COVERAGE.0 * COVERAGE.1];
    let mut last: Option<Vec<(f32, f32)>> = None;
    let deadline = std::time::Instant::now() + LIVE_CAPTURE_TIMEOUT;
    while views.len() < n {
        tech.keep_going()?;
        if std::time::Instant::now() > deadline {
            return Err(JobError::TooFewLiveViews {
                got: views.len(),
                wanted: n,
            });
        }
        let frame = station
            .camera
            .next_frame(std::time::Duration::from_secs(2))?;
        let bgr = crate::vision::image_io::to_mat(&frame.image)?;
        let mut gray = Mat::default();
        opencv::imgproc::cvt_color_def(&bgr, &mut gray, opencv::imgproc::COLOR_BGR2GRAY)?;
        let Some(corners) = camera::board_corners(&gray, board)? else {
            last = None;
            continue;
        };
        let pts: Vec<(f32, f32)> = corners.iter().map(|p| (p.x, p.y)).collect();
        let still = last.as_ref().is_some_and(|l| {
            l.len() == pts.len()
                && l.iter()
                    .zip(&pts)
                    .map(|(a, b)| ((a.0 - b.0).powi(2) + (a.1 - b.1).powi(2)).sqrt())
                    .sum::<f32>()
                    / (pts.len() as f32)
                    < 1.0
        });
        last = Some(pts.clone());
        let (w, h) = (frame.image.width as f32, frame.image.height as f32);
        let cells: Vec<usize> = pts
            .iter()
            .map(|(x, y)| {
                let cx = ((x / w) * COVERAGE.0 as f32).clamp(0.0, COVERAGE.0 as f32 - 1.0) as usize;
                let cy = ((y / h) * COVERAGE.1 as f32).clamp(0.0, COVERAGE.1 as f32 - 1.0) as usize;
                cy * COVERAGE.0 + cx
            })
            .collect();
        if still && cells.iter().any(|c| !covered[*c]) {
            for c in cells {
                covered[c] = true;
            }
            views.push((
                std::path::PathBuf::from(format!("live-view-{:02}", views.len() + 1)),
                gray,
            ));
            progress("views captured", views.len(), n);
            last = None;
        }
    }
    Ok(views)
}

fn run_camera(
    station: &mut Station,
    set: &CalibrationSet,
    n: usize,
    board: &Board,
    tech: &mut dyn Technician,
    progress: Progress<'_>,
) -> Result<JobResult, JobError> {
    progress("views", 0, n);
    let views = match tech.board_views(n, board) {
        Some(v) => v?,
        None => capture_views(station, n, board, tech, progress)?,
    };
    progress("fitting the lens", n, n);
    let cal = camera::calibrate_grays(views, board)?;
    Ok(camera_result(set, cal))
}

/// A camera calibration as a job's result: the verdict against
/// [`CAMERA_RMS_PX`], its summary with what it changes against the lens
/// in force (`set`).
pub fn camera_result(set: &CalibrationSet, cal: CameraCalibration) -> JobResult {
    // Before Save: what the new lens changes against the one in force,
    // above the per-view lines.
    let change = super::change::camera_change(
        &set.camera,
        set.camera_covariance.as_ref(),
        &cal.camera,
        cal.covariance.as_deref(),
    );
    let mut summary = camera_summary(&cal);
    let at = summary
        .iter()
        .position(|l| l == PER_VIEW_HEADING)
        .unwrap_or(summary.len());
    summary.splice(at..at, change.lines());
    let mut extra = serde_json::Map::new();
    if let Ok(v) = serde_json::to_value(change) {
        extra.insert("change".into(), v);
    }
    JobResult {
        pass: cal.rms_px <= CAMERA_RMS_PX,
        threshold: "RMS ≤ 0.5 px".into(),
        measured: format!("RMS {:.3} px", cal.rms_px),
        summary,
        calibration: Calibration::Camera(Box::new(cal)),
        extra,
    }
}

/// Largest RMS reprojection error a camera calibration passes with, px.
pub const CAMERA_RMS_PX: f64 = 0.5;

/// Heading of the per-view lines in a camera job's summary.
pub const PER_VIEW_HEADING: &str = "per-view errors:";

/// The lines a camera calibration is reported with: the lens and its
/// standard deviations, RMS, worst view, coverage map, then every view.
pub fn camera_summary(cal: &CameraCalibration) -> Vec<String> {
    let c = &cal.camera;
    let s = &cal.std;
    let used = cal.per_view.iter().filter(|v| v.used).count();
    let mut summary = vec![
        format!(
            "fx {:.2} ± {:.2}  fy {:.2} ± {:.2}  cx {:.2} ± {:.2}  cy {:.2} ± {:.2}",
            c.fx, s.fx, c.fy, s.fy, c.cx, s.cx, c.cy, s.cy
        ),
        format!("dist {:.5?}", c.dist),
        format!(
            "  ±  [{:.5}, {:.5}, {:.5}, {:.5}, {:.5}]",
            s.k1, s.k2, s.p1, s.p2, s.k3
        ),
        format!(
            "RMS {:.4} px over {} of {} views, coverage {:.0} %",
            cal.rms_px,
            used,
            cal.per_view.len(),
            cal.coverage * 100.0
        ),
    ];
    if let Some((name, e)) = cal.worst_view() {
        summary.push(format!("worst view {name}: {e:.3} px"));
    }
    summary.push("coverage map (corners per cell):".into());
    for row in &cal.coverage_grid {
        summary.push(
            row.iter()
                .map(|n| {
                    if *n == 0 {
                        "   .".to_owned()
                    } else {
                        format!("{n:4}")
                    }
                })
                .collect::<Vec<_>>()
                .join(""),
        );
    }
    if let Some(u) = &cal.uncertainty {
        summary.push(format!(
            "projection uncertainty (1σ, worst direction): {:.3} px at the centre, {:.3} px at worst; map:",
            u.centre_px, u.worst_px
        ));
        for row in &u.sigma_px {
            summary.push(row.iter().map(|s| format!("{s:5.2}")).collect::<String>());
        }
    }
    summary.push(PER_VIEW_HEADING.into());
    for v in &cal.per_view {
        let error = v
            .error_px
            .map_or_else(|| "    –   ".to_owned(), |e| format!("{e:6.3} px"));
        let status = match (&v.reason, v.used) {
            (_, true) => "used".to_owned(),
            (Some(r), false) => format!("rejected: {r}"),
            (None, false) => "rejected".to_owned(),
        };
        summary.push(format!(
            "{}  {error}  {} corners  {status}",
            v.file, v.corners
        ));
    }
    summary
}

/// Which calibration.
#[derive(Debug, Clone, PartialEq)]
pub enum Job {
    /// Camera intrinsics from chessboard or ChArUco views.
    Camera {
        /// Views to take (or render).
        views: usize,
        /// The board shown.
        board: Board,
    },
    /// The rangefinder's linear correction from reference distances.
    Range,
    /// The galvo model from a raster on the plate at several distances.
    Galvo {
        /// Plate distances from the camera, mm.
        distances_mm: Vec<f64>,
        /// The raster at each distance.
        plan: RasterPlan,
    },
    /// The plate's pose in the camera frame from its holes and ranged points.
    Plate,
    /// The tip in the torch frame, from poses of the torch resting in a hole.
    Tool {
        /// Pivot (solves for the tip) or the paper's method (tip = hole centre).
        pivot: bool,
        /// Torch poses to measure.
        poses: usize,
        /// The hole the nozzle rests in; default the one nearest the centre.
        hole: Option<String>,
        /// Range readings per fiducial (their median is used).
        shots: usize,
    },
}

impl Job {
    /// The default camera job: 24 views of the recommended 13 × 7, 40 mm board.
    pub fn camera() -> Self {
        Job::Camera {
            views: 24,
            board: Board::chessboard(13, 7, 40.0),
        }
    }

    /// The default galvo job (three plate distances, 11 × 9 raster).
    pub fn galvo() -> Self {
        Job::Galvo {
            distances_mm: vec![900.0, 1200.0, 1500.0],
            plan: RasterPlan::default(),
        }
    }

    /// The default tool job: pivot calibration over 24 poses.
    pub fn tool_pivot() -> Self {
        Job::Tool {
            pivot: true,
            poses: 24,
            hole: None,
            shots: 30,
        }
    }

    /// Its name ("camera", "range", "galvo", "plate", "tool"), as on the command line.
    pub fn name(&self) -> &'static str {
        match self {
            Job::Camera { .. } => "camera",
            Job::Range => "range",
            Job::Galvo { .. } => "galvo",
            Job::Plate => "plate",
            Job::Tool { .. } => "tool",
        }
    }

    /// The calibrations this one builds on.
    pub fn needs(&self) -> &'static [&'static str] {
        match self {
            Job::Camera { .. } | Job::Range => &[],
            Job::Galvo { .. } => &["camera", "range"],
            Job::Plate => &["camera", "range", "galvo"],
            Job::Tool { .. } => &["camera", "range", "galvo", "plate"],
        }
    }
}

/// A calibration ready to be saved.
#[derive(Debug, Clone)]
pub enum Calibration {
    /// Camera intrinsics (`camera.yaml`).
    Camera(Box<CameraCalibration>),
    /// The rangefinder correction (`range.toml`).
    Range(RangeCalibration),
    /// The galvo model (`galvo.toml`).
    Galvo(GalvoCalibration),
    /// The plate's pose (`plate.toml`).
    Plate(PlateCalibration),
    /// The torch's tip and fiducials (`tool.toml`).
    Tool(ToolCalibration),
}

impl Calibration {
    /// Its file name in the calibration folder.
    pub fn file_name(&self) -> &'static str {
        match self {
            Calibration::Camera(_) => set::CAMERA_FILE,
            Calibration::Range(_) => set::RANGE_FILE,
            Calibration::Galvo(_) => set::GALVO_FILE,
            Calibration::Plate(_) => set::PLATE_FILE,
            Calibration::Tool(_) => set::TOOL_FILE,
        }
    }

    /// Writes it (temporary file, read back, previous kept as `.bak`).
    pub fn write(&self, path: &Path) -> Result<(), CalibFileError> {
        match self {
            Calibration::Camera(c) => files::write_camera_yaml(path, c),
            Calibration::Range(c) => files::write_toml(path, c),
            Calibration::Galvo(c) => files::write_toml(path, c),
            Calibration::Plate(c) => files::write_toml(path, c),
            Calibration::Tool(c) => files::write_toml(path, c),
        }
    }

    /// Its contents as JSON, for `--json` output.
    pub fn to_json(&self) -> serde_json::Value {
        match self {
            Calibration::Camera(c) => serde_json::to_value(c),
            Calibration::Range(c) => serde_json::to_value(c),
            Calibration::Galvo(c) => serde_json::to_value(c),
            Calibration::Plate(c) => serde_json::to_value(c),
            Calibration::Tool(c) => serde_json::to_value(c),
        }
        .unwrap_or(serde_json::Value::Null)
    }
}

/// What a finished job found.
#[derive(Debug, Clone)]
pub struct JobResult {
    /// The calibration, ready to be saved.
    pub calibration: Calibration,
    /// Whether it meets `threshold`.
    pub pass: bool,
    /// The threshold it was judged against, in words, with its numbers.
    pub threshold: String,
    /// What was measured of the quantities the threshold judges, in the
    /// same words and units (`RMS 0.72 px`).
    pub measured: String,
    /// Human-readable result lines.
    pub summary: Vec<String>,
    /// Extra facts for `--json` output.
    pub extra: serde_json::Map<String, serde_json::Value>,
}

impl JobResult {
    /// The verdict's numbers: what was measured against the threshold.
    pub fn against_threshold(&self) -> String {
        verdict(&self.measured, &self.threshold)
    }
}

/// "measured …; threshold …": how every calibration states its verdict's
/// numbers (the CLI, the wizard, the event log).
pub fn verdict(measured: &str, threshold: &str) -> String {
    format!("measured {measured}; threshold {threshold}")
}

/// Progress: (stage, done, total).
pub type Progress<'a> = &'a mut dyn FnMut(&str, usize, usize);

/// Runs `job` on the station with the calibrations in force.
pub fn run(
    job: &Job,
    station: &mut Station,
    config: &StationConfig,
    set: &CalibrationSet,
    tech: &mut dyn Technician,
    progress: Progress<'_>,
) -> Result<JobResult, JobError> {
    match job {
        Job::Camera { views, board } => run_camera(station, set, *views, board, tech, progress),
        Job::Range => run_range(station, config, tech, progress),
        Job::Galvo { distances_mm, plan } => {
            run_galvo(station, set, distances_mm, plan, tech, progress)
        }
        Job::Plate => run_plate(station, config, set, tech, progress),
        Job::Tool {
            pivot,
            poses,
            hole,
            shots,
        } => run_tool(
            station,
            config,
            set,
            ToolPlan {
                pivot: *pivot,
                poses: *poses,
                hole: hole.as_deref(),
                shots: *shots,
            },
            tech,
            progress,
        ),
    }
}

/// Reference distances the technician sets for the rangefinder fit, mm.
pub const RANGE_REFERENCES_MM: [f64; 7] = [900.0, 1000.0, 1100.0, 1200.0, 1300.0, 1400.0, 1500.0];

/// Single readings taken at each reference distance of the range fit.
const RANGE_SHOTS: usize = 15;

/// Reference/reading pairs on a live station: the technician sets the
/// plate at each reference distance, [`RANGE_SHOTS`] readings there give
/// the pair (their median) and one reading's σ (their robust scatter).
fn measure_pairs_live(
    station: &mut Station,
    tech: &mut dyn Technician,
    progress: Progress<'_>,
) -> Result<range::RangePairs, JobError> {
    let mut out = range::RangePairs {
        reference: Some("the technician's reference distances".into()),
        ..range::RangePairs::default()
    };
    for (i, reference) in RANGE_REFERENCES_MM.iter().enumerate() {
        tech.place_plate(*reference)?;
        let mut readings: Vec<f64> = Vec::new();
        for _ in 0..RANGE_SHOTS {
            let r = station
                .rangefinder
                .single_shot(std::time::Duration::from_millis(500))?;
            readings.extend(r.distance_mm);
        }
        if readings.len() < 5 {
            return Err(JobError::TooFewReadings {
                got: readings.len(),
                reference_mm: *reference,
            });
        }
        if let Some(s) = range::robust_sigma(&readings) {
            out.shot_sigma_mm.push([*reference, s]);
        }
        if let Some(m) = crate::geometry::metrics::middle_reading(&mut readings) {
            out.pairs.push((*reference, m));
        }
        progress("ranging", i + 1, RANGE_REFERENCES_MM.len());
    }
    Ok(out)
}

fn run_range(
    station: &mut Station,
    config: &crate::config::StationConfig,
    tech: &mut dyn Technician,
    progress: Progress<'_>,
) -> Result<JobResult, JobError> {
    let measured = match tech.range_pairs() {
        Some(p) => p?,
        None => measure_pairs_live(station, tech, progress)?,
    };
    let mut cal = range::fit(&measured.pairs)?;
    cal.shot_sigma_mm = measured.shot_sigma_mm;
    // The pass threshold follows from the rangefinder's class: four times
    // the σ of a median of RANGE_SHOTS readings at the farthest reference.
    let class = config.rangefinder.noise;
    let far = RANGE_REFERENCES_MM.iter().copied().fold(0.0, f64::max);
    let median_sigma = 1.2533 * class.datasheet_sigma_mm(far) / (RANGE_SHOTS as f64).sqrt();
    let limit_mm = 4.0 * median_sigma;
    let mut summary = vec![format!(
        "k {:.6}  b {:.3} mm  RMS {:.3} mm  worst {:.3} mm  ({} pairs, {} rejected)",
        cal.k, cal.b_mm, cal.rms_mm, cal.worst_mm, cal.pairs_used, cal.pairs_rejected
    )];
    if let (Some(ks), Some(bs)) = (cal.k_std, cal.b_std_mm) {
        summary.push(format!("σ(k) {ks:.2e}  σ(b) {bs:.3} mm"));
    }
    summary.push(match &cal.cyclic {
        Some(c) => format!(
            "cyclic error corrected: {:.2} mm amplitude, period {:.1} ± {:.1} mm (σ of its terms {:.2}, {:.2} mm)",
            c.amplitude_mm(),
            c.period_mm,
            c.std_mm()[2],
            c.std_mm()[0],
            c.std_mm()[1]
        ),
        None => "cyclic error: none significant in the pairs".to_string(),
    });
    if !cal.shot_sigma_mm.is_empty() {
        let list: Vec<String> = cal
            .shot_sigma_mm
            .iter()
            .map(|[r, s]| format!("{s:.2} mm at {r:.0}"))
            .collect();
        summary.push(format!("one reading's σ: {}", list.join(", ")));
    }
    if let Some(r) = &measured.reference {
        summary.push(format!("references: {r}"));
    }
    summary.push(format!(
        "threshold: RMS ≤ {limit_mm:.2} mm = 4 × σ of a {RANGE_SHOTS}-reading median at {far:.0} mm for a {} rangefinder ({:.2} mm per reading)",
        class.name(),
        class.datasheet_sigma_mm(far)
    ));
    Ok(JobResult {
        pass: cal.rms_mm <= limit_mm,
        threshold: format!("RMS ≤ {limit_mm:.2} mm"),
        measured: format!("RMS {:.3} mm", cal.rms_mm),
        summary,
        calibration: Calibration::Range(cal),
        extra: Default::default(),
    })
}

fn run_galvo(
    station: &mut Station,
    set: &CalibrationSet,
    distances_mm: &[f64],
    plan: &RasterPlan,
    tech: &mut dyn Technician,
    progress: Progress<'_>,
) -> Result<JobResult, JobError> {
    let mut place = |d: f64| tech.place_plate(d);
    let mut report = |d: f64, i: usize, n: usize| {
        progress(&format!("raster, plate at {d:.0} mm"), i, n);
    };
    let run = galvo::run(
        station,
        &set.camera,
        &set.range,
        &set.galvo,
        distances_mm,
        plan,
        &mut place,
        &mut report,
    )?;
    let cal = GalvoCalibration::from_fit(&run.fit, now_rfc3339());
    let mut extra = serde_json::Map::new();
    extra.insert("rejected".into(), run.fit.samples_rejected.into());
    extra.insert("missed".into(), run.missed.into());
    Ok(JobResult {
        pass: run.fit.rms_px <= 0.5,
        threshold: "RMS ≤ 0.5 px".into(),
        measured: format!("RMS {:.3} px", run.fit.rms_px),
        summary: vec![
            format!(
                "{} raster points used ({} rejected as outliers, {} without spot or range)",
                run.fit.samples_used, run.fit.samples_rejected, run.missed
            ),
            format!(
                "residual RMS {:.3} px ({:.3} mm), worst {:.3} px",
                run.fit.rms_px, run.fit.rms_mm, run.fit.worst_px
            ),
            format!(
                "head at {:.2?} mm, rotation {:.4?}°, mirrors {:.3} mm apart, skew {:.5} rad",
                cal.translation_mm, cal.rotation_deg, cal.mirror_separation_mm, cal.axis_skew_rad
            ),
            galvo_std_line(&cal),
        ],
        calibration: Calibration::Galvo(cal),
        extra,
    })
}

/// The galvo fit's standard deviations in words (from its covariance, the
/// Levenberg–Marquardt problem's Jacobian).
fn galvo_std_line(cal: &GalvoCalibration) -> String {
    let Some(cov) = &cal.parameter_covariance else {
        return "  ±  not determined (the fit's Jacobian is singular)".into();
    };
    let sd: Vec<f64> = (0..cov.len()).map(|k| cov[k][k].max(0.0).sqrt()).collect();
    let at = |k: usize| sd.get(k).copied().unwrap_or(f64::NAN);
    format!(
        "  ±  head rotation [{:.4}, {:.4}, {:.4}]°, translation [{:.3}, {:.3}, {:.3}] mm, mirrors {:.3} mm, skew {:.5} rad, x zero {:.2} codes (σ)",
        at(0).to_degrees(),
        at(1).to_degrees(),
        at(2).to_degrees(),
        at(3),
        at(4),
        at(5),
        at(6),
        at(7),
        at(8)
    )
}

/// The plate's plane RMS never needs to exceed this for an mm-class
/// rangefinder, mm (the limit before it followed the class).
const PLANE_RMS_FLOOR_MM: f64 = 2.0;

fn run_plate(
    station: &mut Station,
    config: &StationConfig,
    set: &CalibrationSet,
    tech: &mut dyn Technician,
    progress: Progress<'_>,
) -> Result<JobResult, JobError> {
    tech.clear_plate()?;
    let layout = config.plate.layout.build();
    let plan = PlatePlan::default();
    let nominal = config.plate.cam_from_plate();
    let fit = plate::run(
        station,
        &PlateInputs {
            camera: &set.camera,
            range: &set.range,
            galvo: &set.galvo,
            camera_covariance: set.camera_covariance.as_ref(),
            galvo_covariance: set.galvo_covariance.as_deref(),
            layout: &layout,
            nominal,
        },
        &plan,
        progress,
    )?;
    // The plane's residuals are ranges: 4 σ of a median of the plan's
    // readings at the plate for the rangefinder's class, and never below
    // the 2 mm a flat plate and an mm-class rangefinder leave.
    let class = config.rangefinder.noise;
    let depth = nominal.translation.vector.norm();
    let median_sigma = 1.2533 * class.datasheet_sigma_mm(depth) / (plan.shots.max(1) as f64).sqrt();
    let plane_limit_mm = (4.0 * median_sigma).max(PLANE_RMS_FLOOR_MM);
    let cal = fit.to_file(now_rfc3339());
    let mut extra = serde_json::Map::new();
    extra.insert("holes_detected".into(), fit.holes_detected.into());
    extra.insert("worst_px".into(), fit.worst_px.into());
    Ok(JobResult {
        pass: fit.rms_px <= 0.5 && fit.plane_rms_mm <= plane_limit_mm && fit.pairs.len() >= 6,
        threshold: format!(
            "hole RMS ≤ 0.5 px, plane RMS ≤ {plane_limit_mm:.2} mm ({} rangefinder), 6 or more holes",
            class.name()
        ),
        measured: format!(
            "hole RMS {:.3} px, plane RMS {:.3} mm, {} holes",
            fit.rms_px,
            fit.plane_rms_mm,
            fit.pairs.len()
        ),
        summary: vec![
            format!(
                "{} holes detected, {} matched to the layout ({} holes); {} ranged points",
                fit.holes_detected,
                fit.pairs.len(),
                layout.holes.len(),
                fit.points.len()
            ),
            format!(
                "hole RMS {:.3} px (worst {:.3}), plane RMS {:.3} mm",
                fit.rms_px, fit.worst_px, fit.plane_rms_mm
            ),
            format!(
                "plate at {:.2?} mm, rotation {:.4?}°",
                cal.translation_mm, cal.rotation_deg
            ),
            match (fit.translation_std_mm, fit.rotation_std_deg) {
                (Some(t), Some(r)) => format!(
                    "  ±  translation {t:.3?} mm, rotation about the plate's axes {r:.4?}° (σ: the fit's noise and the calibrations it rests on)"
                ),
                _ => "  ±  not determined (the pose fit's Jacobian is singular)".into(),
            },
        ]
        .into_iter()
        .chain(plate_sigma_budget_line(&fit))
        .chain(plate_sigma_missing_line(&fit.sigma_missing))
        .collect(),
        calibration: Calibration::Plate(cal),
        extra,
    })
}

/// The plate σ by source, one line: each source's translation σ (the
/// root sum of squares over the three axes) and rotation σ; none when the
/// σ is not determined.
fn plate_sigma_budget_line(fit: &plate::PlateFit) -> Option<String> {
    if fit.translation_std_mm.is_none() || fit.sigma_budget.is_empty() {
        return None;
    }
    let rss = |v: [f64; 3]| v.iter().map(|x| x * x).sum::<f64>().sqrt();
    let parts: Vec<String> = fit
        .sigma_budget
        .iter()
        .map(|p| {
            format!(
                "{} {:.3} mm {:.4}°",
                p.source.name(),
                rss(p.translation_std_mm),
                rss(p.rotation_std_deg)
            )
        })
        .collect();
    Some(format!(
        "  σ by source (translation, rotation): {}",
        parts.join(", ")
    ))
}

/// The calibrations whose error (or part of it) the plate σ does not
/// carry, one line (none when it carries every one).
fn plate_sigma_missing_line(missing: &[plate::SigmaSource]) -> Option<String> {
    (!missing.is_empty()).then(|| {
        let names: Vec<&str> = missing.iter().map(|s| s.name()).collect();
        format!(
            "  the σ leaves out the {} calibration{} (no uncertainty stated, or a direction the pose could not follow)",
            names.join(", "),
            if names.len() > 1 { "s" } else { "" }
        )
    })
}

/// The tool calibration's pass limits, from the noise of one measured
/// fiducial: the median of `shots` readings of the rangefinder's class at
/// the plate's depth along the beam, and the sticker centroid's measured
/// scatter (averaged over the frames) across it.
struct ToolLimits {
    point_sigma_mm: f64,
    layout_mm: f64,
    pivot_mm: f64,
}

impl ToolLimits {
    /// Three σ of a fiducial for its layout; the tip's lever (≈ 2.5 × the
    /// fiducial base) on the pivot.
    fn new(
        config: &StationConfig,
        set: &CalibrationSet,
        depth_mm: f64,
        shots: usize,
        sticker_sigma_px: Option<f64>,
    ) -> Self {
        let range = 1.2533 * config.rangefinder.noise.datasheet_sigma_mm(depth_mm)
            / (shots.max(1) as f64).sqrt();
        let lateral = sticker_sigma_px.unwrap_or(0.0) / (tool::CENTROID_FRAMES as f64).sqrt()
            * depth_mm
            / set.camera.fx;
        let point_sigma_mm = (range * range + 2.0 * lateral * lateral).sqrt();
        Self {
            point_sigma_mm,
            layout_mm: 3.0 * point_sigma_mm,
            pivot_mm: 3.0 * 2.5 * point_sigma_mm,
        }
    }

    fn describe(&self) -> String {
        format!(
            "limits from one fiducial's σ {:.2} mm (the rangefinder's class at the plate, the sticker scatter): layout 3 σ, pivot 7.5 σ",
            self.point_sigma_mm
        )
    }
}

struct ToolPlan<'a> {
    pivot: bool,
    poses: usize,
    hole: Option<&'a str>,
    shots: usize,
}

/// The tool fit of the measured poses: the pivot calibration (with the
/// stickers' range bias where the plate says where the hole is) or the
/// paper's method at the hole's centre; with the pivot point.
fn fit_tool(
    measured: &[Vec<nalgebra::Point3<f64>>],
    pivot: bool,
    set: &CalibrationSet,
    rest: &Hole,
) -> Result<(tool::ToolCalibration, Option<nalgebra::Point3<f64>>), JobError> {
    let rest_in_cam = set
        .cam_from_plate
        .transform_point(&nalgebra::Point3::new(rest.x_mm, rest.y_mm, 0.0));
    if !pivot {
        return Ok((
            tool::paper_method(measured, &rest_in_cam, now_rfc3339())?,
            None,
        ));
    }
    let (mut cal, fit) = tool::pivot(measured, now_rfc3339())?;
    if let Some(depth_sigma) = set.plate_depth_std_mm {
        let head = nalgebra::Point3::from(set.galvo.cam_from_galvo.translation.vector);
        cal.sticker_range_bias_mm =
            tool::sticker_range_bias(&fit, &rest_in_cam, &head, depth_sigma);
    }
    Ok((cal, Some(fit.pivot_in_world)))
}

/// [`fit_tool`], then, where the stickers' ranges read significantly long
/// against bare metal, the same fit of the fiducials as they measure
/// without that bias: the torch's geometry (layout, tip, and the tags
/// carried onto its face) is then the one the engine's corrected ranges
/// see. The bias kept is the whole one, against the raw readings. Returns
/// the fiducials the fit used.
fn fit_unbiased(
    raw: &[Vec<nalgebra::Point3<f64>>],
    pivot: bool,
    set: &CalibrationSet,
    rest: &Hole,
) -> Result<FittedTool, JobError> {
    let (cal, pivot_point_first) = fit_tool(raw, pivot, set, rest)?;
    let bias = tool::bias_in_force_mm(cal.sticker_range_bias_mm);
    if bias == 0.0 {
        return Ok((raw.to_vec(), cal, pivot_point_first));
    }
    let head = nalgebra::Point3::from(set.galvo.cam_from_galvo.translation.vector);
    let corrected = tool::without_range_bias(raw, &head, bias);
    let (mut again, pivot_point) = fit_tool(&corrected, pivot, set, rest)?;
    let total = again.sticker_range_bias_mm.map(|[b, s]| [bias + b, s]);
    if tool::bias_in_force_mm(total) == 0.0 {
        // The refit's σ would leave the bias unapplied by the engine while
        // the geometry was fitted without it: keep the first fit.
        return Ok((raw.to_vec(), cal, pivot_point_first));
    }
    again.sticker_range_bias_mm = total;
    Ok((corrected, again, pivot_point))
}

/// The fiducials a tool fit used, the calibration and the pivot point.
type FittedTool = (
    Vec<Vec<nalgebra::Point3<f64>>>,
    tool::ToolCalibration,
    Option<nalgebra::Point3<f64>>,
);

fn run_tool(
    station: &mut Station,
    config: &StationConfig,
    set: &CalibrationSet,
    plan: ToolPlan<'_>,
    tech: &mut dyn Technician,
    progress: Progress<'_>,
) -> Result<JobResult, JobError> {
    let ToolPlan {
        pivot,
        poses,
        hole,
        shots,
    } = plan;
    if pivot && poses < 4 {
        return Err(JobError::TooFewPoses(poses));
    }
    let layout = config.plate.layout.build();
    let rest = match hole {
        Some(id) => layout
            .holes
            .iter()
            .find(|h| h.id == id)
            .ok_or_else(|| JobError::NoSuchHole(id.to_owned()))?,
        None => layout
            .holes
            .iter()
            .min_by(|a, b| a.x_mm.hypot(a.y_mm).total_cmp(&b.x_mm.hypot(b.y_mm)))
            .ok_or(JobError::NoHoles)?,
    }
    .clone();
    let attitudes = tool::pivot_attitudes(poses);
    let mut place = |i: usize| tech.hold_tip(&rest, i, poses, attitudes[i]);
    let ranger = Ranger {
        camera: &set.camera,
        range: &set.range,
        galvo: &set.galvo,
        shots,
    };
    // The face stands in front of the plate by about the nozzle's reach
    // (its tip rests on the plate, the torch leans): aiming at the plate's
    // depth put one beam past the face's edge on some stations.
    let plate_depth = set.cam_from_plate.translation.vector.z;
    let reach = config.nozzle_offset().coords.norm();
    let mut report = |i: usize, n: usize| progress("poses", i, n);
    let pose_plan = tool::PosePlan {
        drawn_stickers: &config.torch.stickers_mm,
        first_depth_mm: plate_depth - 0.8 * reach,
        poses,
        needed: if pivot { 4 } else { 1 },
        aruco_dictionary: Some(&config.torch.aruco_dictionary),
    };
    let poses_measured = tool::measure_poses(station, &ranger, pose_plan, &mut place, &mut report)?;
    let (measured, mut cal, pivot_point) =
        fit_unbiased(&poses_measured.fiducials, pivot, set, &rest)?;
    let measured = &measured;
    cal.sticker_sigma_px = poses_measured.sticker_sigma_px;
    // The tags as stuck on, from the same poses (seen at half of them or more).
    let layout = tool::fit_layout(measured)?;
    cal.tags = tool::measure_tags(
        &set.camera,
        &layout,
        &poses_measured.tags,
        measured.len().div_ceil(2),
    );
    let mut summary = vec![
        format!(
            "{} method, {} poses measured, nozzle resting in hole {}",
            cal.method, cal.poses, rest.id
        ),
        format!(
            "tip in the torch frame {:.2?} mm; fiducial layout RMS {:.3} mm; fit RMS {:.3} mm",
            cal.tip_in_torch_mm, cal.layout_rms_mm, cal.rms_mm
        ),
    ];
    if let Some(p) = pivot_point {
        summary.push(format!(
            "pivot point {:.2?} mm (camera frame)",
            [p.x, p.y, p.z]
        ));
    }
    let mut extra = serde_json::Map::new();
    extra.insert("hole".into(), rest.id.clone().into());
    extra.insert(
        "pivot_in_cam_mm".into(),
        pivot_point.map_or(serde_json::Value::Null, |p| {
            serde_json::json!([p.x, p.y, p.z])
        }),
    );
    let limits = ToolLimits::new(config, set, plate_depth, shots, cal.sticker_sigma_px);
    summary.push(limits.describe());
    if let Some(s) = cal.sticker_sigma_px {
        summary.push(format!("sticker centroid σ {s:.3} px per frame (measured)"));
    }
    if let Some([b, s]) = cal.sticker_range_bias_mm {
        summary.push(format!(
            "a sticker reads {b:+.2} ± {s:.2} mm against bare metal (the pivot point against hole {}'s centre, along the beam)",
            rest.id
        ));
    }
    for t in &cal.tags {
        summary.push(format!(
            "tag {}: measured at {} poses, corner σ {:.3} mm, reprojection RMS {:.2} px",
            t.id, t.views, t.std_mm, t.rms_px
        ));
    }
    Ok(JobResult {
        pass: cal.layout_rms_mm <= limits.layout_mm && cal.rms_mm <= limits.pivot_mm,
        threshold: format!(
            "fiducial layout RMS ≤ {:.2} mm, pivot RMS ≤ {:.2} mm",
            limits.layout_mm, limits.pivot_mm
        ),
        measured: format!(
            "fiducial layout RMS {:.3} mm, pivot RMS {:.3} mm",
            cal.layout_rms_mm, cal.rms_mm
        ),
        summary,
        calibration: Calibration::Tool(cal),
        extra,
    })
}

/// The simulated technician: the simulator's scenario moves the plate and
/// the torch (the engine never sees its ground truth).
pub struct SimTechnician {
    /// The simulator's scenario handle (moves the plate and the torch).
    pub control: crate::sim::SimControl,
    /// The station file, for the rendered views and reference pairs.
    pub config: StationConfig,
}

impl SimTechnician {
    /// The simulator's view of `board` held at `pose`; `shake_px`: the
    /// hand moves that far during the exposure (a motion blur along x).
    pub fn board_view_at(
        &self,
        board: &Board,
        pose: &super::sim_views::BoardPose,
        shake_px: f64,
    ) -> Result<Mat, camera::CameraCalError> {
        let gray = super::sim_views::render_view(&self.config, board, pose)?;
        if shake_px > 0.0 {
            Ok(super::guided::motion_blur(&gray, shake_px)?)
        } else {
            Ok(gray)
        }
    }
}

impl Technician for SimTechnician {
    fn place_plate(&mut self, distance_mm: f64) -> Result<(), TechnicianError> {
        Ok(self.control.place_plate(distance_mm)?)
    }

    fn clear_plate(&mut self) -> Result<(), TechnicianError> {
        Ok(())
    }

    fn hold_tip(
        &mut self,
        hole: &Hole,
        _index: usize,
        _total: usize,
        attitude: [f64; 3],
    ) -> Result<(), TechnicianError> {
        Ok(self
            .control
            .hold_tip_on_plate(&Point2::new(hole.x_mm, hole.y_mm), attitude)?)
    }

    fn range_pairs(&mut self) -> Option<Result<range::RangePairs, TechnicianError>> {
        Some(range::sim_pairs(&self.config).map_err(TechnicianError::from))
    }

    fn board_views(
        &mut self,
        n: usize,
        board: &Board,
    ) -> Option<Result<Vec<(std::path::PathBuf, Mat)>, TechnicianError>> {
        Some(camera::sim_views(&self.config, n, board).map_err(TechnicianError::from))
    }
}
