//! Pinhole camera with Brown–Conrady distortion (k1 k2 p1 p2 k3), exactly as
//! OpenCV defines it: projection, point undistortion and pixel → ray.

use nalgebra::{Matrix2, Matrix2x3, Matrix3, Point2, Point3, Unit, Vector2, Vector3};
use serde::{Deserialize, Serialize};

use super::{GeometryError, Result, ensure_finite};

/// Intrinsics of one camera: focal lengths and principal point in pixels,
/// OpenCV's five distortion coefficients, and the image size.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct CameraModel {
    /// Focal length along x, px.
    pub fx: f64,
    /// Focal length along y, px.
    pub fy: f64,
    /// Principal point x, px.
    pub cx: f64,
    /// Principal point y, px.
    pub cy: f64,
    /// OpenCV order: k1, k2, p1, p2, k3.
    pub dist: [f64; 5],
    /// Image width, px.
    pub width: u32,
    /// Image height, px.
    pub height: u32,
}

/// Largest number of Newton steps `undistort_pixel` takes.
const UNDISTORT_MAX_ITERATIONS: usize = 50;
/// Convergence tolerance of `undistort_pixel`, in pixels.
const UNDISTORT_TOLERANCE_PX: f64 = 1e-7;

impl CameraModel {
    /// This camera with its intrinsics moved by `d`: fx, fy, cx, cy (px),
    /// then k1, k2, p1, p2, k3 (the order of the camera calibration's 9×9
    /// covariance).
    pub fn moved(&self, d: &[f64; 9]) -> Self {
        let mut out = *self;
        out.fx += d[0];
        out.fy += d[1];
        out.cx += d[2];
        out.cy += d[3];
        for (k, v) in out.dist.iter_mut().enumerate() {
            *v += d[4 + k];
        }
        out
    }

    /// A camera without distortion.
    pub fn pinhole(fx: f64, fy: f64, cx: f64, cy: f64, width: u32, height: u32) -> Self {
        Self {
            fx,
            fy,
            cx,
            cy,
            dist: [0.0; 5],
            width,
            height,
        }
    }

    /// The camera that a lens of `focal_mm` gives on a sensor with square
    /// pixels of `pixel_pitch_um`, principal point at the image centre.
    pub fn from_lens(focal_mm: f64, pixel_pitch_um: f64, width: u32, height: u32) -> Self {
        let f_px = focal_mm * 1000.0 / pixel_pitch_um;
        Self::pinhole(
            f_px,
            f_px,
            (f64::from(width) - 1.0) / 2.0,
            (f64::from(height) - 1.0) / 2.0,
            width,
            height,
        )
    }

    /// The intrinsic matrix K.
    pub fn k_matrix(&self) -> Matrix3<f64> {
        Matrix3::new(self.fx, 0.0, self.cx, 0.0, self.fy, self.cy, 0.0, 0.0, 1.0)
    }

    /// Checks that the parameters describe a usable camera.
    pub fn validate(&self) -> Result<()> {
        ensure_finite("camera intrinsics", &[self.fx, self.fy, self.cx, self.cy])?;
        ensure_finite("distortion coefficients", &self.dist)?;
        if self.fx <= 0.0 || self.fy <= 0.0 {
            return Err(GeometryError::OutOfDomain("focal lengths must be positive"));
        }
        Ok(())
    }

    /// Applies the distortion to a normalized image point (x/z, y/z).
    pub fn distort_normalized(&self, p: Vector2<f64>) -> Vector2<f64> {
        let [k1, k2, p1, p2, k3] = self.dist;
        let (x, y) = (p.x, p.y);
        let r2 = x * x + y * y;
        let radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3));
        Vector2::new(
            x * radial + 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x),
            y * radial + p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y,
        )
    }

    /// Jacobian of `distort_normalized` with respect to (x, y).
    fn distortion_jacobian(&self, p: Vector2<f64>) -> Matrix2<f64> {
        let [k1, k2, p1, p2, k3] = self.dist;
        let (x, y) = (p.x, p.y);
        let r2 = x * x + y * y;
        let radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3));
        // d(radial)/d(r2)
        let dradial = k1 + r2 * (2.0 * k2 + 3.0 * k3 * r2);
        let dr2dx = 2.0 * x;
        let dr2dy = 2.0 * y;
        let dxx = radial + x * dradial * dr2dx + 2.0 * p1 * y + p2 * (dr2dx + 4.0 * x);
        let dxy = x * dradial * dr2dy + 2.0 * p1 * x + p2 * dr2dy;
        let dyx = y * dradial * dr2dx + p1 * dr2dx + 2.0 * p2 * y;
        let dyy = radial + y * dradial * dr2dy + p1 * (dr2dy + 4.0 * y) + 2.0 * p2 * x;
        Matrix2::new(dxx, dxy, dyx, dyy)
    }

    /// Normalized (distorted) coordinates → pixel.
    fn pixel_of(&self, d: Vector2<f64>) -> Point2<f64> {
        Point2::new(self.fx * d.x + self.cx, self.fy * d.y + self.cy)
    }

    /// Projects a point in the camera frame (z forward) to a pixel,
    /// distortion included. Points on or behind the image plane are refused.
    pub fn project(&self, point_in_cam: &Point3<f64>) -> Result<Point2<f64>> {
        ensure_finite("point to project", point_in_cam.coords.as_slice())?;
        if point_in_cam.z <= 1e-9 {
            return Err(GeometryError::OutOfDomain("point is behind the camera"));
        }
        let n = Vector2::new(
            point_in_cam.x / point_in_cam.z,
            point_in_cam.y / point_in_cam.z,
        );
        Ok(self.pixel_of(self.distort_normalized(n)))
    }

    /// The image of a 3D uncertainty: the pixel covariance of a point with
    /// covariance `cov_in_cam` (mm²), to first order.
    pub fn project_covariance(
        &self,
        point_in_cam: &Point3<f64>,
        cov_in_cam: &Matrix3<f64>,
    ) -> Result<Matrix2<f64>> {
        let h = 1e-3 * point_in_cam.z.abs().max(1.0);
        let mut j = Matrix2x3::zeros();
        for k in 0..3 {
            let mut plus = *point_in_cam;
            let mut minus = *point_in_cam;
            plus[k] += h;
            minus[k] -= h;
            let d = (self.project(&plus)? - self.project(&minus)?) / (2.0 * h);
            j.set_column(k, &d);
        }
        Ok(j * cov_in_cam * j.transpose())
    }

    /// Projects without distortion (the ideal pinhole pixel).
    pub fn project_ideal(&self, point_in_cam: &Point3<f64>) -> Result<Point2<f64>> {
        ensure_finite("point to project", point_in_cam.coords.as_slice())?;
        if point_in_cam.z <= 1e-9 {
            return Err(GeometryError::OutOfDomain("point is behind the camera"));
        }
        Ok(Point2::new(
            self.fx * point_in_cam.x / point_in_cam.z + self.cx,
            self.fy * point_in_cam.y / point_in_cam.z + self.cy,
        ))
    }

    /// Removes the distortion of a pixel: returns the normalized, undistorted
    /// image point (x/z, y/z) whose distorted projection is `pixel` to within
    /// 1e-7 px (Newton iteration on the analytic Jacobian).
    pub fn undistort_normalized(&self, pixel: &Point2<f64>) -> Result<Vector2<f64>> {
        ensure_finite("pixel", pixel.coords.as_slice())?;
        let target = Vector2::new((pixel.x - self.cx) / self.fx, (pixel.y - self.cy) / self.fy);
        if self.dist.iter().all(|c| *c == 0.0) {
            return Ok(target);
        }
        let scale = Vector2::new(self.fx, self.fy);
        let mut p = target;
        for _ in 0..UNDISTORT_MAX_ITERATIONS {
            let residual = self.distort_normalized(p) - target;
            if residual.component_mul(&scale).norm() < UNDISTORT_TOLERANCE_PX {
                return Ok(p);
            }
            let step = self.distortion_jacobian(p).lu().solve(&residual).ok_or(
                GeometryError::OutOfDomain("pixel lies where the distortion model folds over"),
            )?;
            // Damp steps that would leave the region the model is valid in.
            let limit = 0.5 * (1.0 + p.norm());
            let step = if step.norm() > limit {
                step * (limit / step.norm())
            } else {
                step
            };
            p -= step;
            if !p.x.is_finite() || !p.y.is_finite() {
                break;
            }
        }
        Err(GeometryError::NotConverged {
            what: "undistortion",
            iterations: UNDISTORT_MAX_ITERATIONS,
        })
    }

    /// The undistorted pixel (ideal pinhole coordinates) of a distorted one.
    pub fn undistort_pixel(&self, pixel: &Point2<f64>) -> Result<Point2<f64>> {
        let n = self.undistort_normalized(pixel)?;
        Ok(Point2::new(
            self.fx * n.x + self.cx,
            self.fy * n.y + self.cy,
        ))
    }

    /// The unit ray in the camera frame through a (distorted) pixel.
    pub fn pixel_to_ray(&self, pixel: &Point2<f64>) -> Result<Unit<Vector3<f64>>> {
        let n = self.undistort_normalized(pixel)?;
        Ok(Unit::new_normalize(Vector3::new(n.x, n.y, 1.0)))
    }

    /// True when the pixel lies inside the image.
    pub fn contains(&self, pixel: &Point2<f64>) -> bool {
        pixel.x >= -0.5
            && pixel.y >= -0.5
            && pixel.x < f64::from(self.width) - 0.5
            && pixel.y < f64::from(self.height) - 0.5
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_relative_eq;

    #[test]
    fn a_lateral_millimetre_at_depth_z_is_f_over_z_pixels() {
        let cam = CameraModel::pinhole(1600.0, 1600.0, 640.0, 360.0, 1280, 720);
        let cov = Matrix3::from_diagonal(&Vector3::new(1.0, 4.0, 100.0));
        let c = cam
            .project_covariance(&Point3::new(0.0, 0.0, 1000.0), &cov)
            .unwrap();
        // On the axis depth does not move the pixel; x: 1.6 px per mm.
        assert_relative_eq!(c[(0, 0)], 1.6f64.powi(2), epsilon = 1e-6);
        assert_relative_eq!(c[(1, 1)], 4.0 * 1.6f64.powi(2), epsilon = 1e-6);
        assert_relative_eq!(c[(0, 1)], 0.0, epsilon = 1e-9);
    }
    use proptest::prelude::*;

    fn distorted() -> CameraModel {
        CameraModel {
            fx: 900.0,
            fy: 905.0,
            cx: 641.0,
            cy: 362.0,
            dist: [-0.32, 0.14, 0.0012, -0.0009, -0.03],
            width: 1280,
            height: 720,
        }
    }

    #[test]
    fn principal_point_projects_from_the_optical_axis() {
        let cam = distorted();
        let px = cam.project(&Point3::new(0.0, 0.0, 1000.0)).unwrap();
        assert_relative_eq!(px.x, cam.cx, epsilon = 1e-12);
        assert_relative_eq!(px.y, cam.cy, epsilon = 1e-12);
    }

    #[test]
    fn lens_of_the_paper_gives_the_expected_focal_length() {
        // 4.81 mm on 3 µm pixels: 1603.3 px.
        let cam = CameraModel::from_lens(4.81, 3.0, 1280, 720);
        assert_relative_eq!(cam.fx, 1_603.333_333, epsilon = 1e-5);
        assert_relative_eq!(cam.cx, 639.5, epsilon = 1e-12);
    }

    #[test]
    fn jacobian_matches_finite_differences() {
        let cam = distorted();
        let p = Vector2::new(0.31, -0.22);
        let j = cam.distortion_jacobian(p);
        let h = 1e-7;
        for (col, dp) in [Vector2::new(h, 0.0), Vector2::new(0.0, h)]
            .iter()
            .enumerate()
        {
            let num = (cam.distort_normalized(p + dp) - cam.distort_normalized(p - dp)) / (2.0 * h);
            assert_relative_eq!(num.x, j[(0, col)], epsilon = 1e-6);
            assert_relative_eq!(num.y, j[(1, col)], epsilon = 1e-6);
        }
    }

    #[test]
    fn points_behind_and_nan_are_refused() {
        let cam = distorted();
        assert!(matches!(
            cam.project(&Point3::new(0.0, 0.0, -5.0)),
            Err(GeometryError::OutOfDomain(_))
        ));
        assert!(matches!(
            cam.pixel_to_ray(&Point2::new(f64::NAN, 1.0)),
            Err(GeometryError::NonFinite { .. })
        ));
    }

    proptest! {
        #[test]
        fn project_then_unproject_round_trips(
            x in -0.55f64..0.55, y in -0.35f64..0.35, z in 100.0f64..10_000.0
        ) {
            let cam = distorted();
            let point = Point3::new(x * z, y * z, z);
            let px = cam.project(&point).unwrap();
            let ray = cam.pixel_to_ray(&px).unwrap();
            let back = cam.project(&Point3::from(ray.into_inner() * z)).unwrap();
            prop_assert!((back - px).norm() < 1e-6);
            let expected = point.coords.normalize();
            prop_assert!((ray.into_inner() - expected).norm() < 1e-9);
        }
    }
}
