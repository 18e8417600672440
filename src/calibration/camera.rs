//! Camera intrinsics by Zhang's method, from chessboard views
//! (`findChessboardCorners` + `cornerSubPix`, then `calibrateCameraExtended`)
//! or ChArUco views (`calibration::charuco`): each parameter's standard
//! deviation, each view's reprojection error with why a view was not used,
//! rejection of outlier views with a re-fit, a refusal below
//! [`MIN_VIEWS`] usable views, and a coverage report of where the corners
//! fell in the image.

use std::path::{Path, PathBuf};

use opencv::core::{Mat, Point2f, Point3f, Size, TermCriteria, Vector};
use opencv::prelude::*;
use serde::{Deserialize, Serialize};

pub use super::board::{Board, CameraCalError, CharucoMarkers};
use super::charuco;
use super::fit::{Detection, Fit, FitInput, FitOutput, fit_criteria, fit_of};
pub use super::fit::{IntrinsicsStd, View, std_correction};
use super::uncertainty::{self, IntrinsicsCovariance, PosedView, UncertaintyMap};
use crate::geometry::CameraModel;
use crate::vision::image_io;

pub use super::sim_views::sim_views;

/// Coverage grid size (columns × rows) of the report.
pub const COVERAGE_GRID: (usize, usize) = (8, 6);

/// Fewest usable views a calibration accepts by default.
pub const MIN_VIEWS: usize = 10;

/// Fewest views Zhang's method can solve with at all.
pub const MIN_VIEWS_POSSIBLE: usize = 3;

/// One view in the report: its file (or name), corners found, its RMS
/// reprojection error in the final fit, and whether it was used.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ViewReport {
    /// The image's file name (or a generated view's name).
    pub file: String,
    /// Board corners found in it.
    pub corners: usize,
    /// RMS reprojection error, px (`None` where no board was found).
    pub error_px: Option<f64>,
    /// Whether the final fit used it.
    pub used: bool,
    /// Why it was not used.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub reason: Option<String>,
}

/// The result of a camera calibration.
#[derive(Debug, Clone, Serialize)]
pub struct CameraCalibration {
    /// The fitted intrinsics and distortion.
    pub camera: CameraModel,
    /// The board the views show.
    pub board: Board,
    /// RMS reprojection error over the views used, px.
    pub rms_px: f64,
    /// Standard deviation of each intrinsic parameter.
    pub std: IntrinsicsStd,
    /// Every view, used or not, in file-name order.
    pub per_view: Vec<ViewReport>,
    /// The intrinsics' covariance (fx fy cx cy k1 k2 p1 p2 k3), row by row,
    /// from the fit's Jacobian.
    pub covariance: Option<Box<[[f64; 9]; 9]>>,
    /// The predicted pixel error across the image.
    pub uncertainty: Option<UncertaintyMap>,
    /// The views the final fit used, by name.
    pub views_used: Vec<String>,
    /// RMS reprojection error of each used view, px, in `views_used` order.
    pub per_view_rms_px: Vec<f64>,
    /// Views dropped as outliers, and images where no board was found.
    pub rejected_views: Vec<String>,
    /// Images in which no board was found.
    pub no_board: Vec<String>,
    /// Fraction of coverage-grid cells holding at least one corner.
    pub coverage: f64,
    /// Corner counts per coverage cell, row by row.
    pub coverage_grid: Vec<Vec<usize>>,
}

impl CameraCalibration {
    /// The worst view used: name and RMS error.
    pub fn worst_view(&self) -> Option<(&str, f64)> {
        self.views_used
            .iter()
            .zip(&self.per_view_rms_px)
            .max_by(|a, b| a.1.total_cmp(b.1))
            .map(|(n, e)| (n.as_str(), *e))
    }
}

/// Expands `DIR` (its .jpg/.jpeg/.png/.bmp files) or a glob pattern, sorted.
pub fn list_images(spec: &str) -> Result<Vec<PathBuf>, CameraCalError> {
    let p = Path::new(spec);
    let mut out: Vec<PathBuf> = if p.is_dir() {
        std::fs::read_dir(p)
            .map_err(|e| {
                CameraCalError::Input(format!(
                    "cannot read folder {spec}: {e}",
                    e = crate::util::Chain(&e)
                ))
            })?
            .filter_map(|e| e.ok().map(|e| e.path()))
            .filter(|f| {
                f.extension().and_then(|x| x.to_str()).is_some_and(|x| {
                    matches!(
                        x.to_ascii_lowercase().as_str(),
                        "jpg" | "jpeg" | "png" | "bmp"
                    )
                })
            })
            .collect()
    } else {
        glob::glob(spec)
            .map_err(|e| {
                CameraCalError::Input(format!(
                    "--images: {spec:?} is not a folder or a valid pattern ({e})",
                    e = crate::util::Chain(&e)
                ))
            })?
            .filter_map(Result::ok)
            .collect()
    };
    out.sort();
    if out.is_empty() {
        return Err(CameraCalError::Input(format!(
            "--images: no image files match {spec:?}"
        )));
    }
    Ok(out)
}

/// Finds the board's inner corners (subpixel) in one grey image.
pub fn find_corners(gray: &Mat, board: &Board) -> Result<Option<Vector<Point2f>>, CameraCalError> {
    let mut corners = Vector::<Point2f>::new();
    let flags =
        opencv::calib3d::CALIB_CB_ADAPTIVE_THRESH + opencv::calib3d::CALIB_CB_NORMALIZE_IMAGE;
    let found = opencv::calib3d::find_chessboard_corners(
        gray,
        Size::new(board.cols, board.rows),
        &mut corners,
        flags,
    )?;
    if !found {
        return Ok(None);
    }
    let criteria = TermCriteria::new(
        opencv::core::TermCriteria_COUNT + opencv::core::TermCriteria_EPS,
        30,
        0.001,
    )?;
    opencv::imgproc::corner_sub_pix(
        gray,
        &mut corners,
        Size::new(11, 11),
        Size::new(-1, -1),
        criteria,
    )?;
    Ok(Some(corners))
}

/// The corners of any board (chessboard or ChArUco) in one grey image,
/// when the view is usable.
pub fn board_corners(gray: &Mat, board: &Board) -> Result<Option<Vector<Point2f>>, CameraCalError> {
    Ok(match detect(Path::new("live"), gray, board)? {
        Detection::Found(v) => Some(v.corners),
        Detection::Unusable(_) => None,
    })
}

/// What one grey image gives: its view, or why it is not usable.
pub(super) fn detect(path: &Path, gray: &Mat, board: &Board) -> Result<Detection, CameraCalError> {
    if board.charuco.is_some() {
        return charuco::detect(path, gray, board);
    }
    Ok(match find_corners(gray, board)? {
        Some(corners) => Detection::Found(View {
            path: path.to_path_buf(),
            corners,
            ids: Vector::new(),
        }),
        None => Detection::Unusable("no board found".into()),
    })
}

fn to_gray(path: &Path) -> Result<Mat, CameraCalError> {
    let img = image_io::read_image(path)?;
    let bgr = image_io::to_mat(&img)?;
    let mut gray = Mat::default();
    opencv::imgproc::cvt_color_def(&bgr, &mut gray, opencv::imgproc::COLOR_BGR2GRAY)?;
    Ok(gray)
}

fn fit_chessboard(views: &[&View], board: &Board, size: Size) -> Result<Fit, CameraCalError> {
    let object: Vector<Vector<Point3f>> = views.iter().map(|_| board.object_points()).collect();
    let image: Vector<Vector<Point2f>> = views.iter().map(|v| v.corners.clone()).collect();
    let mut o = FitOutput::default();
    let rms = opencv::calib3d::calibrate_camera_extended(
        &object,
        &image,
        size,
        &mut o.k,
        &mut o.dist,
        &mut o.rvecs,
        &mut o.tvecs,
        &mut o.std_intrinsics,
        &mut o.std_extrinsics,
        &mut o.per_view,
        0,
        fit_criteria()?,
    )?;
    let input = FitInput {
        size,
        points: views.iter().map(|v| v.corners.len()).sum(),
        views: views.len(),
    };
    fit_of(o, rms, &input)
}

/// The board-frame points of a view's corners.
fn object_points_of(v: &View, board: &Board) -> Result<Vector<Point3f>, CameraCalError> {
    if board.charuco.is_some() {
        charuco::object_points(board, &v.ids)
    } else {
        Ok(board.object_points())
    }
}

/// The intrinsics' covariance and the projection-uncertainty map of a fit.
fn uncertainty_of(
    fit: &Fit,
    used: &[&View],
    board: &Board,
) -> Result<(IntrinsicsCovariance, UncertaintyMap), CameraCalError> {
    let objects = used
        .iter()
        .map(|v| object_points_of(v, board))
        .collect::<Result<Vec<_>, _>>()?;
    let posed = used
        .iter()
        .zip(&objects)
        .enumerate()
        .map(|(i, (v, object))| {
            Ok(PosedView {
                object,
                image: &v.corners,
                rvec: fit.rvecs.get(i)?,
                tvec: fit.tvecs.get(i)?,
            })
        })
        .collect::<Result<Vec<_>, opencv::Error>>()?;
    let cov = uncertainty::intrinsics_covariance(&posed, &fit.k, &fit.dist)?;
    Ok((cov, uncertainty::uncertainty_map(&fit.camera, &cov)))
}

fn fit(views: &[&View], board: &Board, size: Size) -> Result<Fit, CameraCalError> {
    if board.charuco.is_some() {
        charuco::fit(views, board, size)
    } else {
        fit_chessboard(views, board, size)
    }
}

/// Calibrates from image files, refusing fewer than [`MIN_VIEWS`] usable views.
pub fn calibrate(images: &[PathBuf], board: &Board) -> Result<CameraCalibration, CameraCalError> {
    calibrate_files(images, board, MIN_VIEWS)
}

/// Calibrates from image files, refusing fewer than `min_views` usable views.
pub fn calibrate_files(
    images: &[PathBuf],
    board: &Board,
    min_views: usize,
) -> Result<CameraCalibration, CameraCalError> {
    let grays = images
        .iter()
        .map(|p| Ok((p.clone(), to_gray(p)?)))
        .collect::<Result<Vec<_>, CameraCalError>>()?;
    calibrate_views(grays, board, min_views)
}

/// Calibrates from named grey images, refusing fewer than [`MIN_VIEWS`].
pub fn calibrate_grays(
    images: Vec<(PathBuf, Mat)>,
    board: &Board,
) -> Result<CameraCalibration, CameraCalError> {
    calibrate_views(images, board, MIN_VIEWS)
}

/// The usable views of the images, and a report line for each one that is not.
fn detect_all(
    images: Vec<(PathBuf, Mat)>,
    board: &Board,
) -> Result<(Vec<View>, Vec<ViewReport>, Size), CameraCalError> {
    let mut views = Vec::new();
    let mut unusable = Vec::new();
    let mut size: Option<Size> = None;
    for (p, gray) in images {
        let s = gray.size()?;
        if let Some(first) = size
            && first != s
        {
            return Err(CameraCalError::Input(format!(
                "{} is {}×{}, but the first image is {}×{}; all views must come from one camera mode",
                p.display(),
                s.width,
                s.height,
                first.width,
                first.height
            )));
        }
        size = Some(s);
        match detect(&p, &gray, board)? {
            Detection::Found(v) => views.push(v),
            Detection::Unusable(reason) => unusable.push(ViewReport {
                file: p.display().to_string(),
                corners: 0,
                error_px: None,
                used: false,
                reason: Some(reason),
            }),
        }
    }
    let size = size.ok_or_else(|| CameraCalError::Input("no images".into()))?;
    Ok((views, unusable, size))
}

/// The reasons of the views not used, counted: " (not used: 12 no board
/// found, 1 outlier)"; empty when all were used.
fn reasons(reports: &[ViewReport]) -> String {
    let mut counts: Vec<(String, usize)> = Vec::new();
    for r in reports.iter().filter(|r| !r.used) {
        let key = r
            .reason
            .as_deref()
            .unwrap_or("not used")
            .split(':')
            .next()
            .unwrap_or_default()
            .to_owned();
        match counts.iter_mut().find(|(k, _)| *k == key) {
            Some((_, n)) => *n += 1,
            None => counts.push((key, 1)),
        }
    }
    if counts.is_empty() {
        return String::new();
    }
    let list: Vec<String> = counts.iter().map(|(k, n)| format!("{n} {k}")).collect();
    format!(" (not used: {})", list.join(", "))
}

/// Calibrates from named grey images: detection, a first fit, outlier views
/// (well above the typical per-view error) dropped and the lens re-fitted;
/// fewer than `min_views` usable views are refused.
pub fn calibrate_views(
    images: Vec<(PathBuf, Mat)>,
    board: &Board,
    min_views: usize,
) -> Result<CameraCalibration, CameraCalError> {
    let total = images.len();
    let (views, unusable, size) = detect_all(images, board)?;
    calibrate_detected(&views, unusable, size, board, min_views, total)
}

/// Calibrates from views already detected (`unusable`: the images of the
/// `total` that gave none); see [`calibrate_views`].
pub(super) fn calibrate_detected(
    views: &[View],
    unusable: Vec<ViewReport>,
    size: Size,
    board: &Board,
    min_views: usize,
    total: usize,
) -> Result<CameraCalibration, CameraCalError> {
    let needed = min_views.max(MIN_VIEWS_POSSIBLE);
    let too_few = |usable: usize, reports: &[ViewReport]| CameraCalError::TooFewViews {
        usable,
        total,
        needed,
        board: board.describe(),
        why: reasons(reports),
    };
    if views.len() < needed {
        return Err(too_few(views.len(), &unusable));
    }
    let all: Vec<&View> = views.iter().collect();
    let first = fit(&all, board, size)?;
    let median =
        crate::geometry::metrics::middle_reading(&mut first.per_view.clone()).unwrap_or_default();
    let limit = (2.5 * median).max(median + 0.3);
    let first_errors = first.per_view.clone();
    let is_outlier: Vec<bool> = first_errors.iter().map(|e| *e > limit).collect();
    let keep: Vec<&View> = all
        .iter()
        .zip(&is_outlier)
        .filter(|(_, o)| !**o)
        .map(|(v, _)| *v)
        .collect();
    let (used, result) = if keep.len() < all.len() {
        let r = fit(&keep, board, size)?;
        (keep, r)
    } else {
        (all.clone(), first)
    };
    let per_view = report(
        &all,
        &used,
        &result.per_view,
        &first_errors,
        limit,
        unusable,
    );
    if used.len() < needed {
        return Err(too_few(used.len(), &per_view));
    }
    let (coverage, coverage_grid) = coverage(&used, size);
    let (covariance, uncertainty) = match uncertainty_of(&result, &used, board) {
        Ok((cov, map)) => (Some(Box::new(rows_of(&cov))), Some(map)),
        Err(e) => {
            tracing::warn!(
                "no projection-uncertainty map: {e}",
                e = crate::util::Chain(&e)
            );
            (None, None)
        }
    };
    Ok(CameraCalibration {
        covariance,
        uncertainty,
        camera: result.camera,
        board: *board,
        rms_px: result.rms,
        std: result.std,
        views_used: used.iter().map(|v| v.path.display().to_string()).collect(),
        per_view_rms_px: result.per_view,
        rejected_views: per_view
            .iter()
            .filter(|r| !r.used && r.error_px.is_some())
            .map(|r| r.file.clone())
            .collect(),
        no_board: per_view
            .iter()
            .filter(|r| r.error_px.is_none())
            .map(|r| r.file.clone())
            .collect(),
        per_view,
        coverage,
        coverage_grid,
    })
}

/// The report of every view: used views with their error in the final fit,
/// outliers with their error in the first fit, then the unusable images,
/// all in file order.
fn report(
    all: &[&View],
    used: &[&View],
    used_errors: &[f64],
    first_errors: &[f64],
    limit: f64,
    unusable: Vec<ViewReport>,
) -> Vec<ViewReport> {
    let mut out: Vec<ViewReport> = all
        .iter()
        .zip(first_errors)
        .map(|(v, first)| {
            let name = v.path.display().to_string();
            let at = used.iter().position(|u| std::ptr::eq(*u, *v));
            ViewReport {
                file: name,
                corners: v.corners.len(),
                error_px: Some(at.map_or(*first, |i| used_errors[i])),
                used: at.is_some(),
                reason: at
                    .is_none()
                    .then(|| format!("outlier: {first:.3} px, above {limit:.3} px")),
            }
        })
        .chain(unusable)
        .collect();
    out.sort_by(|a, b| a.file.cmp(&b.file));
    out
}

/// A covariance as rows.
fn rows_of(cov: &IntrinsicsCovariance) -> [[f64; 9]; 9] {
    std::array::from_fn(|r| std::array::from_fn(|c| cov[(r, c)]))
}

/// Corner counts per coverage cell ([`COVERAGE_GRID`]), and the fraction of
/// cells covered.
pub(super) fn coverage(used: &[&View], size: Size) -> (f64, Vec<Vec<usize>>) {
    let (gc, gr) = COVERAGE_GRID;
    let mut grid = vec![vec![0usize; gc]; gr];
    for v in used {
        for p in v.corners.iter() {
            let c = ((f64::from(p.x) / f64::from(size.width)) * gc as f64) as usize;
            let r = ((f64::from(p.y) / f64::from(size.height)) * gr as f64) as usize;
            grid[r.min(gr - 1)][c.min(gc - 1)] += 1;
        }
    }
    let covered = grid.iter().flatten().filter(|&&n| n > 0).count();
    (covered as f64 / (gc * gr) as f64, grid)
}
