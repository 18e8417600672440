//! What a new camera calibration changes against the one in force, before
//! it is saved: Δfx in %, the principal point's move in px, how far the
//! change moves the point a pixel sees at 1.2 m (mm, the largest over the
//! image), and the projection uncertainty before and after (px).

use nalgebra::Point2;
use serde::Serialize;

use super::uncertainty::{self, IntrinsicsCovariance};
use crate::geometry::CameraModel;

/// The distance the point's move is stated at, mm.
pub const AT_MM: f64 = 1200.0;

/// Cells across and down the image at whose centres the move is
/// evaluated (the uncertainty map's: the image's very corners, which no
/// board view reaches, are extrapolation).
const GRID: (usize, usize) = (16, 9);

/// A new camera calibration against the one in force.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct CameraChange {
    /// (new fx / old fx − 1) · 100, %.
    pub fx_percent: f64,
    /// The principal point's move (new − old), x and y, px.
    pub principal_point_px: [f64; 2],
    /// The largest distance, over the centres of a 16 × 9 grid of the
    /// image, between the points at depth [`AT_MM`] the old and the new
    /// calibration put on one pixel's ray, mm.
    pub move_at_1200_mm: f64,
    /// The same at the image centre, mm.
    pub move_at_centre_mm: f64,
    /// The in-force calibration's worst projection uncertainty, 1σ px
    /// (`None`: it holds no covariance, e.g. nominal values).
    pub uncertainty_before_px: Option<f64>,
    /// The new calibration's worst projection uncertainty, 1σ px.
    pub uncertainty_after_px: Option<f64>,
}

/// The point at depth `z_mm` on the ray `camera` puts through `pixel`.
fn point_at(
    camera: &CameraModel,
    pixel: &Point2<f64>,
    z_mm: f64,
) -> Option<nalgebra::Vector3<f64>> {
    let ray = camera.pixel_to_ray(pixel).ok()?.into_inner();
    (ray.z > 1e-9).then(|| ray * (z_mm / ray.z))
}

/// The worst cell of a covariance's uncertainty map, px.
fn worst_px(camera: &CameraModel, cov: Option<&[[f64; 9]; 9]>) -> Option<f64> {
    let rows = cov?;
    let cov = IntrinsicsCovariance::from_fn(|r, c| rows[r][c]);
    let w = uncertainty::uncertainty_map(camera, &cov).worst_px;
    w.is_finite().then_some(w)
}

/// What `new` (with its covariance) changes against `old` (the
/// calibration in force, with its covariance where it has one).
pub fn camera_change(
    old: &CameraModel,
    old_cov: Option<&[[f64; 9]; 9]>,
    new: &CameraModel,
    new_cov: Option<&[[f64; 9]; 9]>,
) -> CameraChange {
    let (w, h) = (f64::from(new.width), f64::from(new.height));
    let moved = |px: Point2<f64>| match (point_at(old, &px, AT_MM), point_at(new, &px, AT_MM)) {
        (Some(a), Some(b)) => (a - b).norm(),
        _ => 0.0,
    };
    let (cols, rows) = GRID;
    let mut worst = 0.0f64;
    for r in 0..rows {
        for c in 0..cols {
            let px = Point2::new(
                (c as f64 + 0.5) * w / cols as f64 - 0.5,
                (r as f64 + 0.5) * h / rows as f64 - 0.5,
            );
            worst = worst.max(moved(px));
        }
    }
    CameraChange {
        fx_percent: (new.fx / old.fx - 1.0) * 100.0,
        principal_point_px: [new.cx - old.cx, new.cy - old.cy],
        move_at_1200_mm: worst,
        move_at_centre_mm: moved(Point2::new((w - 1.0) / 2.0, (h - 1.0) / 2.0)),
        uncertainty_before_px: worst_px(old, old_cov),
        uncertainty_after_px: worst_px(new, new_cov),
    }
}

impl CameraChange {
    /// The change in lines, for the wizard's verdict and the command line.
    pub fn lines(&self) -> Vec<String> {
        let u = |v: Option<f64>| v.map_or("unknown".to_owned(), |v| format!("{v:.3} px"));
        let [dx, dy] = self.principal_point_px;
        vec![
            "against the calibration in force:".into(),
            format!(
                "  Δfx {:+.3} %, principal point moved {:.2} px ({dx:+.2}, {dy:+.2})",
                self.fx_percent,
                dx.hypot(dy)
            ),
            format!(
                "  a point at {:.1} m moves up to {:.2} mm ({:.2} mm at the centre)",
                AT_MM / 1000.0,
                self.move_at_1200_mm,
                self.move_at_centre_mm
            ),
            format!(
                "  uncertainty (worst, 1σ) {} before, {} after",
                u(self.uncertainty_before_px),
                u(self.uncertainty_after_px)
            ),
        ]
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_longer_focal_length_moves_the_edge_not_the_centre() {
        let old = CameraModel::pinhole(1000.0, 1000.0, 640.0, 360.0, 1280, 720);
        let same = camera_change(&old, None, &old, None);
        assert_eq!(same.fx_percent, 0.0);
        assert!(same.move_at_1200_mm < 1e-9);
        let mut new = old;
        new.fx = 1010.0;
        new.fy = 1010.0;
        new.cx = 641.0;
        let c = camera_change(&old, None, &new, None);
        assert!((c.fx_percent - 1.0).abs() < 1e-9);
        assert_eq!(c.principal_point_px, [1.0, 0.0]);
        // At the corner cell's centre (719 mm, 383 mm off the axis at
        // 1.2 m) 1 % of f and the pixel are 9.1 mm; at the centre, the
        // pixel's 1.2 mm.
        assert!((9.0..9.3).contains(&c.move_at_1200_mm), "{c:?}");
        assert!((c.move_at_centre_mm - 1.2).abs() < 0.1, "{c:?}");
        assert!(c.uncertainty_before_px.is_none());
        assert_eq!(c.lines().len(), 4);
    }
}
