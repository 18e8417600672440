//! One camera fit's inputs and outputs (the views found, OpenCV's
//! matrices, each intrinsic's standard deviation), shared by the
//! chessboard fit (`calibration::camera`) and the ChArUco fit
//! (`calibration::charuco`).

use std::path::PathBuf;

use opencv::core::{Mat, Point2f, Size, TermCriteria, Vector};
use opencv::prelude::*;
use serde::{Deserialize, Serialize};

use super::board::CameraCalError;
use crate::geometry::CameraModel;

/// The corners found in one image (`ids`: the ChArUco corner ids; empty
/// for a chessboard, whose corners are all there, in order).
#[derive(Debug, Clone)]
pub struct View {
    /// The image it came from (or a generated view's name).
    pub path: PathBuf,
    /// The corners found, subpixel, px.
    pub corners: Vector<Point2f>,
    /// The ChArUco ids of `corners`; empty for a chessboard.
    pub ids: Vector<i32>,
}

/// What one image gave.
pub(super) enum Detection {
    Found(View),
    /// Not usable, and why.
    Unusable(String),
}

/// Standard deviations of the intrinsics (px; distortion unitless), from
/// OpenCV's `calibrateCameraExtended` (or its ChArUco equivalent), with
/// OpenCV 4.6's residual count corrected (see [`std_correction`]).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct IntrinsicsStd {
    /// Of the focal length along x, px.
    pub fx: f64,
    /// Of the focal length along y, px.
    pub fy: f64,
    /// Of the principal point's x, px.
    pub cx: f64,
    /// Of the principal point's y, px.
    pub cy: f64,
    /// Of the first radial distortion coefficient.
    pub k1: f64,
    /// Of the second radial distortion coefficient.
    pub k2: f64,
    /// Of the first tangential distortion coefficient.
    pub p1: f64,
    /// Of the second tangential distortion coefficient.
    pub p2: f64,
    /// Of the third radial distortion coefficient.
    pub k3: f64,
}

impl IntrinsicsStd {
    /// In OpenCV's order: fx fy cx cy k1 k2 p1 p2 k3.
    pub fn to_array(&self) -> [f64; 9] {
        [
            self.fx, self.fy, self.cx, self.cy, self.k1, self.k2, self.p1, self.p2, self.k3,
        ]
    }

    /// From OpenCV's order.
    pub fn from_slice(v: &[f64]) -> Option<Self> {
        let v: [f64; 9] = v.get(..9)?.try_into().ok()?;
        Some(Self {
            fx: v[0],
            fy: v[1],
            cx: v[2],
            cy: v[3],
            k1: v[4],
            k2: v[5],
            p1: v[6],
            p2: v[7],
            k3: v[8],
        })
    }
}

/// One fit: the lens, its RMS and per-view errors, the standard
/// deviations, and OpenCV's matrices and view poses.
pub(super) struct Fit {
    pub camera: CameraModel,
    pub rms: f64,
    pub per_view: Vec<f64>,
    pub std: IntrinsicsStd,
    pub k: Mat,
    pub dist: Mat,
    pub rvecs: Vector<Mat>,
    pub tvecs: Vector<Mat>,
}

/// The termination criteria of every fit.
pub(super) fn fit_criteria() -> Result<TermCriteria, opencv::Error> {
    TermCriteria::new(
        opencv::core::TermCriteria_COUNT + opencv::core::TermCriteria_EPS,
        100,
        f64::EPSILON,
    )
}

/// Parameters of a fit (OpenCV's default model: fx fy cx cy k1 k2 p1 p2
/// k3) besides the six of each view's pose.
const INTRINSICS: usize = 9;

/// The factor that corrects OpenCV < 4.7's standard deviations: it divided
/// the squared residuals by (points − parameters) where the residuals are
/// two per point, (2·points − parameters) (opencv/opencv#19803, fixed in
/// 4.7 by #22992).
pub fn std_correction(points: usize, views: usize) -> f64 {
    let fixed = (
        opencv::core::get_version_major(),
        opencv::core::get_version_minor(),
    ) >= (4, 7);
    let k = (INTRINSICS + 6 * views) as f64;
    let n = points as f64;
    if fixed || n <= k {
        1.0
    } else {
        ((n - k) / (2.0 * n - k)).sqrt()
    }
}

/// What a fit saw: image size, points and views.
pub(super) struct FitInput {
    pub size: Size,
    pub points: usize,
    pub views: usize,
}

/// OpenCV's outputs of a fit.
#[derive(Default)]
pub(super) struct FitOutput {
    pub k: Mat,
    pub dist: Mat,
    pub rvecs: Vector<Mat>,
    pub tvecs: Vector<Mat>,
    pub std_intrinsics: Mat,
    pub std_extrinsics: Mat,
    pub per_view: Mat,
}

/// Reads OpenCV's outputs of a fit.
pub(super) fn fit_of(out: FitOutput, rms: f64, input: &FitInput) -> Result<Fit, CameraCalError> {
    let FitOutput {
        k,
        dist,
        rvecs,
        tvecs,
        std_intrinsics: std,
        per_view,
        ..
    } = out;
    let size = input.size;
    let d: Vec<f64> = (0..5)
        .map(|i| dist.at::<f64>(i).copied().unwrap_or(0.0))
        .collect();
    let correction = std_correction(input.points, input.views);
    let s: Vec<f64> = (0..INTRINSICS as i32)
        .map(|i| std.at::<f64>(i).copied().unwrap_or(f64::NAN) * correction)
        .collect();
    let per_view: Vec<f64> = (0..per_view.total() as i32)
        .map(|i| per_view.at::<f64>(i).copied())
        .collect::<Result<_, _>>()?;
    Ok(Fit {
        camera: CameraModel {
            fx: *k.at_2d::<f64>(0, 0)?,
            fy: *k.at_2d::<f64>(1, 1)?,
            cx: *k.at_2d::<f64>(0, 2)?,
            cy: *k.at_2d::<f64>(1, 2)?,
            dist: [d[0], d[1], d[2], d[3], d[4]],
            width: size.width as u32,
            height: size.height as u32,
        },
        rms,
        per_view,
        std: IntrinsicsStd::from_slice(&s).ok_or_else(|| {
            CameraCalError::Input("OpenCV returned no standard deviations".into())
        })?,
        k,
        dist,
        rvecs,
        tvecs,
    })
}
