//! Guided camera capture, on any camera: the technician takes one view at a
//! time; a blurred or moving view is refused with the reason; every view
//! kept is listed with its reprojection error in a fit redone at once after
//! each view taken, removed or undone; the coverage grid and the
//! projection-uncertainty map of that fit, and a target box (with a tilt
//! hint) where the next view adds the most coverage or takes the most
//! uncertainty away. The views kept are written with the result.

use std::path::{Path, PathBuf};

use nalgebra::Point3;
use opencv::core::{Mat, Point2f, Rect, Size, Vector};
use opencv::prelude::*;
use serde::Serialize;

use super::board::{Board, CameraCalError};
use super::camera::{self, COVERAGE_GRID, CameraCalibration, MIN_VIEWS_POSSIBLE};
use super::fit::{Detection, IntrinsicsStd, View};
use super::sim_views::{self, BoardPose};
use super::uncertainty::UncertaintyMap;
use crate::config::PlateConfig;
use crate::geometry::CameraModel;

/// Widest edges a view is kept with, px ([`edge_width_px`]). Measured on
/// the simulated station's 1280 × 720 views of the 13 × 7, 40 mm
/// chessboard (`cargo test --release --lib guided::tests::blur_threshold
/// -- --nocapture`, 2026-12-25): the planner's 8 sharp views gave
/// 1.66–1.84 px, the same views smeared by a 3 px hand movement during
/// the exposure 2.74–3.11 px, by 6 px ([`HAND_SHAKE_PX`]) 4.14–4.80 px;
/// the threshold is the geometric mean of the sharp views' widest and the
/// 3 px smear's narrowest. (The variance of the Laplacian does not separate them: it
/// grows with the number of edges in the box, so a far board's 3 px smear
/// (3 124 grey levels²) outscored a near board's sharp view (3 016).)
pub const MAX_EDGE_WIDTH_PX: f64 = 2.25;

/// Most mean corner motion between the frame before and the view taken, px
/// (a live camera): the live capture's "held still" (`calibration::jobs`).
pub const MAX_MOTION_PX: f64 = 1.0;

/// How far the simulated technician's hand moves during an exposure when
/// asked to shake, px (a 6 px smear: a slow hand at 1/30 s).
pub const HAND_SHAKE_PX: f64 = 6.0;

/// Tilt the target asks for, degrees (less where the board would leave
/// the picture).
const TARGET_TILT_DEG: f64 = 30.0;

/// Where the next view should go: a box in the image (px) and how to tilt
/// the board there.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct TargetBox {
    /// Top-left corner of the box, px.
    pub min_px: [f64; 2],
    /// Bottom-right corner of the box, px.
    pub max_px: [f64; 2],
    /// How to tilt the board, in words ("tilt ≈30°, the right edge away").
    pub tilt_hint: String,
    /// Why there ("6 of 12 cells there have no corner yet").
    pub why: String,
}

/// One view kept, with its error in the current fit.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct GuidedView {
    /// Its name ("view-03").
    pub name: String,
    /// Board corners found in it.
    pub corners: usize,
    /// How wide its board's edges are, px ([`edge_width_px`]).
    pub edge_width_px: f64,
    /// RMS reprojection error in the current fit, px (`None`: no fit yet).
    pub error_px: Option<f64>,
    /// Whether the fit used it (false: an outlier).
    pub used: bool,
}

/// What the wizard shows of a guided capture.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct GuidedStatus {
    /// The image size, px.
    pub width_px: u32,
    /// The image size, px.
    pub height_px: u32,
    /// The views kept, in the order taken.
    pub views: Vec<GuidedView>,
    /// RMS reprojection error of the current fit, px.
    pub rms_px: Option<f64>,
    /// Each intrinsic's standard deviation in the current fit.
    pub std: Option<IntrinsicsStd>,
    /// Corner counts per cell of [`COVERAGE_GRID`], row by row.
    pub coverage_grid: Vec<Vec<usize>>,
    /// The current fit's projection-uncertainty map.
    pub uncertainty: Option<UncertaintyMap>,
    /// Where the next view should go.
    pub target: Option<TargetBox>,
    /// Why the last shot was refused (cleared by the next one kept).
    pub refused: Option<String>,
    /// Why there is no fit yet.
    pub fit_note: Option<String>,
    /// The station is simulated: its technician takes the views.
    pub simulated: bool,
}

/// Why a guided capture's step failed.
#[derive(Debug, thiserror::Error)]
pub enum GuidedError {
    /// Detection or the fit failed.
    #[error(transparent)]
    Camera(#[from] CameraCalError),
    /// An OpenCV call failed.
    #[error("OpenCV")]
    OpenCv(#[from] opencv::Error),
    /// A view could not be written.
    #[error("cannot write the view {path}: {reason}")]
    Write {
        /// The file.
        path: PathBuf,
        /// Why.
        reason: String,
    },
    /// There is no view at this place of the list.
    #[error("no view {index} to remove: the capture holds {len} views")]
    NoSuchView {
        /// The index asked for.
        index: usize,
        /// Views held.
        len: usize,
    },
}

/// One view kept: its grey image and its corners.
struct Kept {
    view: View,
    gray: Mat,
    edge_width_px: f64,
}

/// A guided capture in progress.
pub struct GuidedSession {
    board: Board,
    /// The lens the targets are planned with (the one in force).
    nominal: CameraModel,
    plate: PlateConfig,
    kept: Vec<Kept>,
    taken: usize,
    target_pose: Option<BoardPose>,
    calibration: Option<CameraCalibration>,
    status: GuidedStatus,
}

/// The board's bounding box in the picture (the whole picture when the
/// corners span too little).
fn board_rect(size: Size, corners: &Vector<Point2f>) -> Rect {
    let (mut x0, mut y0, mut x1, mut y1) = (f32::MAX, f32::MAX, f32::MIN, f32::MIN);
    for p in corners.iter() {
        (x0, y0, x1, y1) = (x0.min(p.x), y0.min(p.y), x1.max(p.x), y1.max(p.y));
    }
    let clamp = |v: f32, hi: i32| (v.max(0.0) as i32).min(hi);
    let (x0, y0) = (clamp(x0, size.width - 1), clamp(y0, size.height - 1));
    let (x1, y1) = (clamp(x1, size.width), clamp(y1, size.height));
    if corners.is_empty() || x1 - x0 < 8 || y1 - y0 < 8 {
        Rect::new(0, 0, size.width, size.height)
    } else {
        Rect::new(x0, y0, x1 - x0, y1 - y0)
    }
}

/// Σ of the squared Sobel derivative of order `order` along x (`along_x`)
/// or y.
fn derivative_energy(roi: &Mat, along_x: bool, order: i32) -> Result<f64, opencv::Error> {
    let (dx, dy) = if along_x { (order, 0) } else { (0, order) };
    let mut d = Mat::default();
    opencv::imgproc::sobel_def(roi, &mut d, opencv::core::CV_64F, dx, dy)?;
    let mut sq = Mat::default();
    opencv::core::multiply_def(&d, &d, &mut sq)?;
    Ok(opencv::core::sum_elems(&sq)?[0])
}

/// How wide the board's edges are, px: along x and along y, √(Σ I′² / Σ I″²)
/// of the Sobel derivatives over the board's bounding box (a step edge
/// blurred to width w gives ∝ w, whatever its contrast and however many
/// edges the box holds), the wider of the two (a hand's motion smears one
/// direction).
pub fn edge_width_px(gray: &Mat, corners: &Vector<Point2f>) -> Result<f64, opencv::Error> {
    let rect = board_rect(gray.size()?, corners);
    let roi = Mat::roi(gray, rect)?.try_clone()?;
    let mut widest: f64 = 0.0;
    for along_x in [true, false] {
        let first = derivative_energy(&roi, along_x, 1)?;
        let second = derivative_energy(&roi, along_x, 2)?;
        let w = if second > 0.0 {
            (first / second).sqrt()
        } else {
            f64::INFINITY
        };
        widest = widest.max(w);
    }
    Ok(widest)
}

/// `gray` smeared along x by a hand that moves `length_px` during the exposure.
pub fn motion_blur(gray: &Mat, length_px: f64) -> Result<Mat, opencv::Error> {
    let k = (length_px.round() as i32).max(1);
    let mut out = Mat::default();
    opencv::imgproc::blur_def(gray, &mut out, Size::new(k, 1))?;
    Ok(out)
}

/// Mean distance between two corner sets of one board, px (`None`: not
/// the same corners).
fn mean_motion_px(a: &Vector<Point2f>, b: &Vector<Point2f>) -> Option<f64> {
    (a.len() == b.len() && !a.is_empty()).then(|| {
        a.iter()
            .zip(b.iter())
            .map(|(p, q)| f64::from((p.x - q.x).hypot(p.y - q.y)))
            .sum::<f64>()
            / a.len() as f64
    })
}

/// The tilt of a pose in words: which edge (or corner) of the board, as
/// the picture shows it, is farther from the camera.
fn tilt_hint(
    nominal: &CameraModel,
    plate: &PlateConfig,
    board: &Board,
    pose: &BoardPose,
) -> String {
    let cam_from_plate = pose.plate(plate).cam_from_plate();
    let (sx, sy) = board.squares();
    let (hx, hy) = (
        f64::from(sx) * board.square_mm / 2.0,
        f64::from(sy) * board.square_mm / 2.0,
    );
    let mid = [
        Point3::new(-hx, 0.0, 0.0),
        Point3::new(hx, 0.0, 0.0),
        Point3::new(0.0, -hy, 0.0),
        Point3::new(0.0, hy, 0.0),
    ]
    .map(|p| cam_from_plate.transform_point(&p));
    let shown = |p: &Point3<f64>| nominal.project(p).ok();
    let (Some(a), Some(b), Some(c), Some(d)) = (
        shown(&mid[0]),
        shown(&mid[1]),
        shown(&mid[2]),
        shown(&mid[3]),
    ) else {
        return "hold it square to the camera".into();
    };
    // Depth difference across the board, image left minus right, top minus bottom.
    let lr = if a.x < b.x {
        mid[0].z - mid[1].z
    } else {
        mid[1].z - mid[0].z
    };
    let tb = if c.y < d.y {
        mid[2].z - mid[3].z
    } else {
        mid[3].z - mid[2].z
    };
    let side = |v: f64, neg: &'static str, pos: &'static str| {
        if v.abs() < 0.15 * board.square_mm {
            None
        } else if v > 0.0 {
            Some(neg)
        } else {
            Some(pos)
        }
    };
    let tilt = pose.tilt_deg[0].hypot(pose.tilt_deg[1]);
    match (side(tb, "top", "bottom"), side(lr, "left", "right")) {
        (Some(v), Some(h)) => format!("tilt ≈{tilt:.0}°, the {v}-{h} corner away from the camera"),
        (Some(e), None) | (None, Some(e)) => {
            format!("tilt ≈{tilt:.0}°, the {e} edge away from the camera")
        }
        (None, None) => "hold it square to the camera".into(),
    }
}

impl GuidedSession {
    /// A capture of `board` views, its targets planned with the lens in
    /// force (`nominal`) and the station's plate holder.
    pub fn new(board: Board, nominal: CameraModel, plate: PlateConfig, simulated: bool) -> Self {
        let (gc, gr) = COVERAGE_GRID;
        let mut s = Self {
            board,
            plate,
            kept: Vec::new(),
            taken: 0,
            target_pose: None,
            calibration: None,
            status: GuidedStatus {
                width_px: nominal.width,
                height_px: nominal.height,
                views: Vec::new(),
                rms_px: None,
                std: None,
                coverage_grid: vec![vec![0; gc]; gr],
                uncertainty: None,
                target: None,
                refused: None,
                fit_note: Some(format!(
                    "the lens is fitted from {MIN_VIEWS_POSSIBLE} views on"
                )),
                simulated,
            },
            nominal,
        };
        s.plan_target();
        s
    }

    /// What the wizard shows.
    pub fn status(&self) -> &GuidedStatus {
        &self.status
    }

    /// The board.
    pub fn board(&self) -> &Board {
        &self.board
    }

    /// Where the simulated technician holds the board for the next view.
    pub fn target_pose(&self) -> Option<BoardPose> {
        self.target_pose
    }

    /// The current fit (from [`MIN_VIEWS_POSSIBLE`] views on).
    pub fn calibration(&self) -> Option<&CameraCalibration> {
        self.calibration.as_ref()
    }

    /// Offers a grey view (`previous`: the frame before it, for the motion
    /// check of a live camera): kept and the lens refitted, or refused with
    /// the reason in the status. Returns whether it was kept.
    pub fn offer(&mut self, gray: Mat, previous: Option<&Mat>) -> Result<bool, GuidedError> {
        let name = format!("view-{:02}", self.taken + 1);
        let view = match camera::detect(Path::new(&name), &gray, &self.board)? {
            Detection::Found(v) => v,
            Detection::Unusable(why) => {
                self.status.refused =
                    Some(format!("{why}: hold the whole board inside the picture"));
                return Ok(false);
            }
        };
        let sharp = edge_width_px(&gray, &view.corners)?;
        if sharp > MAX_EDGE_WIDTH_PX {
            self.status.refused = Some(format!(
                "blurred: the board's edges are {sharp:.2} px wide, more than {MAX_EDGE_WIDTH_PX:.2} px; hold the board still and in focus"
            ));
            return Ok(false);
        }
        if let Some(prev) = previous
            && let Some(before) = camera::board_corners(prev, &self.board)?
            && let Some(moved) = mean_motion_px(&before, &view.corners)
            && moved > MAX_MOTION_PX
        {
            self.status.refused = Some(format!(
                "moving: the board moved {moved:.1} px since the frame before (at most {MAX_MOTION_PX:.1} px); hold it still"
            ));
            return Ok(false);
        }
        self.taken += 1;
        self.kept.push(Kept {
            view,
            gray,
            edge_width_px: sharp,
        });
        self.status.refused = None;
        self.refit();
        Ok(true)
    }

    /// Shows why a shot could not be taken.
    pub fn refuse(&mut self, why: String) {
        self.status.refused = Some(why);
    }

    /// Removes the view at `index` (in the order taken) and refits.
    pub fn remove(&mut self, index: usize) -> Result<(), GuidedError> {
        if index >= self.kept.len() {
            return Err(GuidedError::NoSuchView {
                index,
                len: self.kept.len(),
            });
        }
        self.kept.remove(index);
        self.refit();
        Ok(())
    }

    /// Removes the last view taken and refits (nothing when none is held).
    pub fn undo(&mut self) {
        if self.kept.pop().is_some() {
            self.refit();
        }
    }

    /// Writes each view kept as `DIR/<name>.png`; returns the files.
    pub fn write_views(&self, dir: &Path) -> Result<Vec<PathBuf>, GuidedError> {
        let fail = |path: &Path, reason: String| GuidedError::Write {
            path: path.to_path_buf(),
            reason,
        };
        std::fs::create_dir_all(dir).map_err(|e| fail(dir, crate::util::chain(&e)))?;
        self.kept
            .iter()
            .map(|k| {
                let path = dir.join(format!("{}.png", k.view.path.display()));
                match opencv::imgcodecs::imwrite(&path, &k.gray, &Vector::new()) {
                    Ok(true) => Ok(path),
                    Ok(false) => Err(fail(&path, "OpenCV wrote nothing".into())),
                    Err(e) => Err(fail(&path, crate::util::chain(&e))),
                }
            })
            .collect()
    }

    /// The fit of the views kept, and the status that shows it.
    fn refit(&mut self) {
        let views: Vec<View> = self.kept.iter().map(|k| k.view.clone()).collect();
        let size = Size::new(self.nominal.width as i32, self.nominal.height as i32);
        let fit = camera::calibrate_detected(
            &views,
            Vec::new(),
            size,
            &self.board,
            MIN_VIEWS_POSSIBLE,
            views.len(),
        );
        let refs: Vec<&View> = views.iter().collect();
        self.status.coverage_grid = camera::coverage(&refs, size).1;
        let error_of = |name: &str| {
            fit.as_ref().ok().and_then(|c| {
                c.per_view
                    .iter()
                    .find(|r| r.file == name)
                    .map(|r| (r.error_px, r.used))
            })
        };
        self.status.views = self
            .kept
            .iter()
            .map(|k| {
                let name = k.view.path.display().to_string();
                let (error_px, used) = error_of(&name).unwrap_or((None, false));
                GuidedView {
                    corners: k.view.corners.len(),
                    edge_width_px: k.edge_width_px,
                    error_px,
                    used,
                    name,
                }
            })
            .collect();
        match fit {
            Ok(c) => {
                self.status.rms_px = Some(c.rms_px);
                self.status.std = Some(c.std);
                self.status.uncertainty = c.uncertainty.clone();
                self.status.fit_note = None;
                self.calibration = Some(c);
            }
            Err(e) => {
                self.status.rms_px = None;
                self.status.std = None;
                self.status.uncertainty = None;
                self.status.fit_note = Some(crate::util::chain(&e));
                self.calibration = None;
            }
        }
        self.plan_target();
    }

    /// The next target: of the planner's 3 × 3 regions of the picture, the
    /// one whose box holds the most coverage cells without a corner plus
    /// the most projection uncertainty (relative to the worst).
    fn plan_target(&mut self) {
        let edge = sim_views::outline(&self.board);
        let (near, far) = sim_views::distance_range_mm(&self.nominal, &self.board);
        let n = self.kept.len() as f64;
        // The view count walks distance and tilt direction (golden ratio and angle).
        let distance = near + (far - near) * (n * 0.618_034).fract();
        let phi = n * 2.399_963;
        let tilt = [TARGET_TILT_DEG * phi.cos(), TARGET_TILT_DEG * phi.sin()];
        let mut best: Option<(f64, BoardPose, [f64; 4], String)> = None;
        for v in [0.0, -1.0, 1.0] {
            for u in [0.0, -1.0, 1.0] {
                let pose = sim_views::place(
                    &self.nominal,
                    &self.plate,
                    &edge,
                    [u, v],
                    distance,
                    tilt,
                    false,
                );
                let Some(bbox) = self.box_of(&pose, &edge) else {
                    continue;
                };
                let (score, why) = self.score(&bbox);
                if best.as_ref().is_none_or(|b| score > b.0 + 1e-9) {
                    best = Some((score, pose, bbox, why));
                }
            }
        }
        self.target_pose = best.as_ref().map(|b| b.1);
        self.status.target = best.map(|(_, pose, b, why)| TargetBox {
            min_px: [b[0], b[1]],
            max_px: [b[2], b[3]],
            tilt_hint: tilt_hint(&self.nominal, &self.plate, &self.board, &pose),
            why,
        });
    }

    /// The board's box in the picture at `pose`: x0 y0 x1 y1, px.
    fn box_of(&self, pose: &BoardPose, edge: &[Point3<f64>]) -> Option<[f64; 4]> {
        let cam_from_plate = pose.plate(&self.plate).cam_from_plate();
        let mut b = [f64::MAX, f64::MAX, f64::MIN, f64::MIN];
        for p in edge {
            let q = self
                .nominal
                .project(&cam_from_plate.transform_point(p))
                .ok()?;
            b = [b[0].min(q.x), b[1].min(q.y), b[2].max(q.x), b[3].max(q.y)];
        }
        let (w, h) = (
            f64::from(self.nominal.width),
            f64::from(self.nominal.height),
        );
        Some([b[0].max(0.0), b[1].max(0.0), b[2].min(w), b[3].min(h)])
    }

    /// How much a view in `bbox` adds, and why, in words.
    fn score(&self, bbox: &[f64; 4]) -> (f64, String) {
        let (w, h) = (
            f64::from(self.nominal.width),
            f64::from(self.nominal.height),
        );
        let inside =
            |x: f64, y: f64| (bbox[0]..=bbox[2]).contains(&x) && (bbox[1]..=bbox[3]).contains(&y);
        let grid = &self.status.coverage_grid;
        let (mut cells, mut empty) = (0usize, 0usize);
        for (r, row) in grid.iter().enumerate() {
            for (c, n) in row.iter().enumerate() {
                let x = (c as f64 + 0.5) * w / row.len() as f64;
                let y = (r as f64 + 0.5) * h / grid.len() as f64;
                if inside(x, y) {
                    cells += 1;
                    empty += usize::from(*n == 0);
                }
            }
        }
        let coverage = empty as f64 / cells.max(1) as f64;
        let Some(u) = &self.status.uncertainty else {
            return (
                coverage,
                format!("{empty} of {cells} coverage cells there hold no corner yet"),
            );
        };
        let (mut sum, mut k) = (0.0, 0usize);
        for (r, row) in u.sigma_px.iter().enumerate() {
            for (c, s) in row.iter().enumerate() {
                let x = (c as f64 + 0.5) * w / u.cols as f64;
                let y = (r as f64 + 0.5) * h / u.rows as f64;
                if inside(x, y) && s.is_finite() {
                    sum += s;
                    k += 1;
                }
            }
        }
        let mean = sum / k.max(1) as f64;
        let relative = if u.worst_px > 0.0 {
            mean / u.worst_px
        } else {
            0.0
        };
        (
            coverage + relative,
            format!(
                "{empty} of {cells} coverage cells there hold no corner yet; the predicted error there is {mean:.3} px (worst {:.3} px)",
                u.worst_px
            ),
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::StationConfig;

    fn station() -> StationConfig {
        StationConfig::default_sim().unwrap()
    }

    fn session(config: &StationConfig) -> GuidedSession {
        GuidedSession::new(
            Board::chessboard(13, 7, 40.0),
            config.camera.model(),
            config.plate.clone(),
            true,
        )
    }

    /// A view at the session's target, rendered by the simulator.
    fn view_at_target(config: &StationConfig, s: &GuidedSession) -> Mat {
        let pose = s.target_pose().unwrap();
        sim_views::render_view(config, s.board(), &pose).unwrap()
    }

    #[test]
    fn blur_threshold() {
        let config = station();
        let board = Board::chessboard(13, 7, 40.0);
        let views = sim_views::sim_views(&config, 8, &board).unwrap();
        let mut sharp = Vec::new();
        let mut shaken = Vec::new();
        let mut slight = Vec::new();
        for (_, gray) in &views {
            let corners = camera::board_corners(gray, &board).unwrap().unwrap();
            sharp.push(edge_width_px(gray, &corners).unwrap());
            for (len, out) in [(HAND_SHAKE_PX, &mut shaken), (3.0, &mut slight)] {
                let b = motion_blur(gray, len).unwrap();
                out.push(edge_width_px(&b, &corners).unwrap());
            }
        }
        let range = |v: &[f64]| {
            (
                v.iter().copied().fold(f64::MAX, f64::min),
                v.iter().copied().fold(f64::MIN, f64::max),
            )
        };
        let (s, b, l) = (range(&sharp), range(&shaken), range(&slight));
        println!("sharp {s:?}, {HAND_SHAKE_PX} px blur {b:?}, 3 px blur {l:?}");
        assert!(s.1 < MAX_EDGE_WIDTH_PX, "a sharp view is refused: {s:?}");
        assert!(l.0 > MAX_EDGE_WIDTH_PX, "a 3 px smear passes: {l:?}");
        assert!(b.0 > MAX_EDGE_WIDTH_PX, "a shaken view passes: {b:?}");
    }

    #[test]
    fn a_shaken_view_is_refused_with_its_reason_and_a_sharp_one_kept() {
        let config = station();
        let mut s = session(&config);
        assert!(s.status().target.is_some(), "no first target");
        let gray = view_at_target(&config, &s);
        let blurred = motion_blur(&gray, HAND_SHAKE_PX).unwrap();
        assert!(!s.offer(blurred, None).unwrap());
        let why = s.status().refused.clone().unwrap();
        assert!(why.starts_with("blurred: the board's edges are "), "{why}");
        assert!(s.status().views.is_empty());
        assert!(s.offer(gray, None).unwrap());
        assert_eq!(s.status().views.len(), 1);
        assert_eq!(s.status().refused, None);
    }

    /// `gray` moved by `dx_px` along x.
    fn shifted(gray: &Mat, dx_px: f64) -> Mat {
        let m = Mat::from_slice_2d(&[[1.0, 0.0, dx_px], [0.0, 1.0, 0.0]]).unwrap();
        let mut out = Mat::default();
        let size = gray.size().unwrap();
        opencv::imgproc::warp_affine_def(gray, &mut out, &m, size).unwrap();
        out
    }

    #[test]
    fn a_board_that_moved_since_the_frame_before_is_refused() {
        let config = station();
        let mut s = session(&config);
        let gray = view_at_target(&config, &s);
        assert!(!s.offer(gray.clone(), Some(&shifted(&gray, 3.0))).unwrap());
        let why = s.status().refused.clone().unwrap();
        assert!(why.starts_with("moving: the board moved 3.0 px"), "{why}");
        // Still within the limit: kept.
        assert!(s.offer(gray.clone(), Some(&shifted(&gray, 0.5))).unwrap());
        assert_eq!(s.status().views.len(), 1);
    }

    #[test]
    fn the_target_moves_to_uncovered_parts_and_removal_refits() {
        let config = station();
        let mut s = session(&config);
        let mut targets = Vec::new();
        let mut covered = Vec::new();
        for _ in 0..5 {
            let t = s.status().target.clone().unwrap();
            targets.push([t.min_px, t.max_px].concat());
            let gray = view_at_target(&config, &s);
            assert!(s.offer(gray, None).unwrap(), "{:?}", s.status().refused);
            let grid = &s.status().coverage_grid;
            covered.push(grid.iter().flatten().filter(|n| **n > 0).count());
        }
        // Each target differs from the one before, and the views cover more.
        for w in targets.windows(2) {
            let moved = w[0]
                .iter()
                .zip(&w[1])
                .map(|(a, b)| (a - b).abs())
                .fold(0.0, f64::max);
            assert!(moved > 10.0, "{targets:?}");
        }
        assert!(covered[4] > covered[0], "{covered:?}");
        let st = s.status().clone();
        assert_eq!(st.views.len(), 5);
        assert!(st.views.iter().all(|v| v.error_px.is_some()), "{st:?}");
        let rms = st.rms_px.unwrap();
        assert!(st.uncertainty.is_some());
        s.remove(1).unwrap();
        assert_eq!(s.status().views.len(), 4);
        assert_eq!(s.status().views[1].name, "view-03");
        let after = s.status().rms_px.unwrap();
        assert!((after - rms).abs() > 1e-9, "the RMS did not change: {rms}");
        s.undo();
        assert_eq!(s.status().views.len(), 3);
        assert!(s.remove(7).is_err());
        let dir = std::env::temp_dir().join(format!("ylgs-guided-{}", std::process::id()));
        let files = s.write_views(&dir).unwrap();
        assert_eq!(files.len(), 3);
        assert!(files.iter().all(|f| f.is_file()));
        std::fs::remove_dir_all(&dir).ok();
    }
}
