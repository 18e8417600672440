//! How well a camera calibration knows its lens: the full covariance of the
//! intrinsics (fx fy cx cy k1 k2 p1 p2 k3) from the fit's Jacobian (OpenCV's
//! `projectPoints` derivatives, each view's pose marginalized out by its
//! Schur complement, the residual variance over 2·points − parameters), and
//! the projection-uncertainty map: the predicted 1σ pixel error, in its
//! worst direction, of a point fixed in the camera frame, over a grid of the
//! image, as mrcal draws it. mrcal also lets the camera frame turn to absorb
//! part of the change; this map does not, so it is an upper bound.

use nalgebra::{DMatrix, Matrix2, Point2, SMatrix, SVector};
use opencv::core::{Mat, Point2f, Point3f, Vector};
use opencv::prelude::*;
use serde::Serialize;

use super::board::CameraCalError;
use crate::geometry::CameraModel;

/// The intrinsics' covariance, OpenCV's order: fx fy cx cy k1 k2 p1 p2 k3.
pub type IntrinsicsCovariance = SMatrix<f64, 9, 9>;

/// Cells of the uncertainty map (across, down).
pub const MAP_GRID: (usize, usize) = (16, 9);

/// The projection-uncertainty map: 1σ px at the centre of each cell.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct UncertaintyMap {
    /// Cells across.
    pub cols: usize,
    /// Cells down.
    pub rows: usize,
    /// Row by row, px.
    pub sigma_px: Vec<Vec<f64>>,
    /// At the image centre, px.
    pub centre_px: f64,
    /// The largest over the grid, px.
    pub worst_px: f64,
}

/// One view of a fit: its object and image points and its pose.
pub(super) struct PosedView<'a> {
    pub object: &'a Vector<Point3f>,
    pub image: &'a Vector<Point2f>,
    pub rvec: Mat,
    pub tvec: Mat,
}

fn dmatrix(m: &Mat) -> Result<DMatrix<f64>, CameraCalError> {
    let mut m64 = Mat::default();
    m.convert_to_def(&mut m64, opencv::core::CV_64F)?;
    let (rows, cols) = (m64.rows() as usize, m64.cols() as usize);
    let cont = m64.try_clone()?;
    Ok(DMatrix::from_row_slice(
        rows,
        cols,
        cont.data_typed::<f64>()?,
    ))
}

/// The intrinsics' covariance of a fit with camera matrix `k` and
/// distortion `dist` (5 coefficients) over its views.
pub(super) fn intrinsics_covariance(
    views: &[PosedView<'_>],
    k: &Mat,
    dist: &Mat,
) -> Result<IntrinsicsCovariance, CameraCalError> {
    let mut a = SMatrix::<f64, 9, 9>::zeros();
    let mut schur = SMatrix::<f64, 9, 9>::zeros();
    let (mut rss, mut residuals) = (0.0, 0usize);
    for v in views {
        let mut proj = Vector::<Point2f>::new();
        let mut jac = Mat::default();
        opencv::calib3d::project_points(
            v.object, &v.rvec, &v.tvec, k, dist, &mut proj, &mut jac, 0.0,
        )?;
        let j = dmatrix(&jac)?;
        if j.ncols() < 15 {
            return Err(CameraCalError::Input(format!(
                "projectPoints gave a {}-column Jacobian; 15 expected",
                j.ncols()
            )));
        }
        let je = j.columns(0, 6).into_owned();
        let ji = j.columns(6, 9).into_owned();
        let jtj_i: SMatrix<f64, 9, 9> =
            SMatrix::from_iterator((ji.transpose() * &ji).iter().copied());
        let b: SMatrix<f64, 9, 6> = SMatrix::from_iterator((ji.transpose() * &je).iter().copied());
        let d: SMatrix<f64, 6, 6> = SMatrix::from_iterator((je.transpose() * &je).iter().copied());
        let d_inv = d
            .try_inverse()
            .ok_or_else(|| CameraCalError::Input("a view's pose is not determined".into()))?;
        a += jtj_i;
        schur += b * d_inv * b.transpose();
        for (p, q) in proj.iter().zip(v.image.iter()) {
            rss += f64::from((p.x - q.x).powi(2) + (p.y - q.y).powi(2));
        }
        residuals += 2 * proj.len();
    }
    let params = 9 + 6 * views.len();
    if residuals <= params {
        return Err(CameraCalError::Input(format!(
            "{residuals} residuals cannot determine {params} parameters"
        )));
    }
    let sigma2 = rss / (residuals - params) as f64;
    let info = a - schur;
    let inv = info
        .try_inverse()
        .ok_or_else(|| CameraCalError::Input("the intrinsics are not determined".into()))?;
    Ok(inv * sigma2)
}

/// Derivatives of a pixel with respect to the intrinsics, for a point of
/// normalized (undistorted) coordinates `x`, `y`.
fn pixel_jacobian(camera: &CameraModel, x: f64, y: f64) -> SMatrix<f64, 2, 9> {
    let d = camera.distort_normalized(nalgebra::Vector2::new(x, y));
    let r2 = x * x + y * y;
    let (fx, fy) = (camera.fx, camera.fy);
    SMatrix::<f64, 2, 9>::from_row_slice(&[
        d.x,
        0.0,
        1.0,
        0.0,
        fx * x * r2,
        fx * x * r2 * r2,
        fx * 2.0 * x * y,
        fx * (r2 + 2.0 * x * x),
        fx * x * r2 * r2 * r2,
        0.0,
        d.y,
        0.0,
        1.0,
        fy * y * r2,
        fy * y * r2 * r2,
        fy * (r2 + 2.0 * y * y),
        fy * 2.0 * x * y,
        fy * y * r2 * r2 * r2,
    ])
}

/// 1σ px, in its worst direction, of the pixel of a point fixed in the
/// camera frame that the calibrated lens shows at `pixel`.
pub fn projection_sigma_px(
    camera: &CameraModel,
    cov: &IntrinsicsCovariance,
    pixel: &Point2<f64>,
) -> Option<f64> {
    let n = camera.undistort_normalized(pixel).ok()?;
    let j = pixel_jacobian(camera, n.x, n.y);
    let s: Matrix2<f64> = j * cov * j.transpose();
    let worst = s.symmetric_eigenvalues().max();
    (worst.is_finite() && worst >= 0.0).then(|| worst.sqrt())
}

/// The projection-uncertainty map of a calibration.
pub fn uncertainty_map(camera: &CameraModel, cov: &IntrinsicsCovariance) -> UncertaintyMap {
    let (cols, rows) = MAP_GRID;
    let (w, h) = (f64::from(camera.width), f64::from(camera.height));
    let sigma_px: Vec<Vec<f64>> = (0..rows)
        .map(|r| {
            (0..cols)
                .map(|c| {
                    let px = Point2::new(
                        (c as f64 + 0.5) * w / cols as f64 - 0.5,
                        (r as f64 + 0.5) * h / rows as f64 - 0.5,
                    );
                    projection_sigma_px(camera, cov, &px).unwrap_or(f64::NAN)
                })
                .collect()
        })
        .collect();
    let centre = Point2::new((w - 1.0) / 2.0, (h - 1.0) / 2.0);
    UncertaintyMap {
        cols,
        rows,
        worst_px: sigma_px.iter().flatten().copied().fold(0.0, f64::max),
        centre_px: projection_sigma_px(camera, cov, &centre).unwrap_or(f64::NAN),
        sigma_px,
    }
}

/// The diagonal's square roots: each intrinsic's standard deviation.
pub fn std_of(cov: &IntrinsicsCovariance) -> SVector<f64, 9> {
    cov.diagonal().map(|v| v.max(0.0).sqrt())
}
