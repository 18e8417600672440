//! Fusion of a target pixel with a measured laser range into a 3D point in
//! the camera frame: the paper's formula, the exact ray–sphere solution, and
//! the information-weighted fusion of several estimates.

use nalgebra::{Matrix3, Point2, Point3, Vector3};

use super::camera::CameraModel;
use super::{GeometryError, Result, ensure_finite};

/// A fused 3D point in the camera frame with its first-order covariance (mm²).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Fused {
    /// The fused point, camera frame, mm.
    pub point_in_cam: Point3<f64>,
    /// Its covariance, camera frame, mm².
    pub covariance: Matrix3<f64>,
}

impl Fused {
    /// Square root of the covariance's trace: a scalar 1σ radius, mm.
    pub fn sigma_mm(&self) -> f64 {
        crate::geometry::metrics::sigma_radius(&self.covariance)
    }
}

/// Measurement noise that the covariance propagates.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FusionNoise {
    /// Standard deviation of the target pixel, each axis, px.
    pub pixel_sigma_px: f64,
    /// Standard deviation of the range, mm.
    pub range_sigma_mm: f64,
}

/// First-order covariance of `f(u, v, d)` by central differences.
fn propagate<F>(
    f: F,
    pixel: &Point2<f64>,
    range_mm: f64,
    noise: FusionNoise,
) -> Result<Matrix3<f64>>
where
    F: Fn(&Point2<f64>, f64) -> Result<Point3<f64>>,
{
    let hp = 1e-3; // px
    let hd = 1e-3; // mm
    let du = (f(&Point2::new(pixel.x + hp, pixel.y), range_mm)?
        - f(&Point2::new(pixel.x - hp, pixel.y), range_mm)?)
        / (2.0 * hp);
    let dv = (f(&Point2::new(pixel.x, pixel.y + hp), range_mm)?
        - f(&Point2::new(pixel.x, pixel.y - hp), range_mm)?)
        / (2.0 * hp);
    let dd = (f(pixel, range_mm + hd)? - f(pixel, range_mm - hd)?) / (2.0 * hd);
    let sp2 = noise.pixel_sigma_px * noise.pixel_sigma_px;
    let sd2 = noise.range_sigma_mm * noise.range_sigma_mm;
    Ok(du * du.transpose() * sp2 + dv * dv.transpose() * sp2 + dd * dd.transpose() * sd2)
}

/// The paper's point (§3.6): `X=(u−cx)D/fx, Y=(v−cy)D/fy, Z=D` on the
/// undistorted pixel, treating the slant range as depth.
fn paper_point(cam: &CameraModel, pixel: &Point2<f64>, range_mm: f64) -> Result<Point3<f64>> {
    let n = cam.undistort_normalized(pixel)?;
    Ok(Point3::new(n.x * range_mm, n.y * range_mm, range_mm))
}

/// The paper's fusion formula, with its first-order covariance.
pub fn fuse_paper(
    cam: &CameraModel,
    pixel: &Point2<f64>,
    range_mm: f64,
    noise: FusionNoise,
) -> Result<Fused> {
    ensure_finite("range", &[range_mm])?;
    if range_mm <= 0.0 {
        return Err(GeometryError::OutOfDomain("range must be positive"));
    }
    let point_in_cam = paper_point(cam, pixel, range_mm)?;
    let covariance = propagate(|p, d| paper_point(cam, p, d), pixel, range_mm, noise)?;
    Ok(Fused {
        point_in_cam,
        covariance,
    })
}

/// The point on the camera ray `s·r̂` at distance `range_mm` from the beam
/// origin `o` (camera frame): `s = r̂·o + sqrt((r̂·o)² − |o|² + D²)`.
pub fn exact_point(
    cam: &CameraModel,
    pixel: &Point2<f64>,
    range_mm: f64,
    beam_origin_in_cam: &Point3<f64>,
) -> Result<Point3<f64>> {
    let ray = cam.pixel_to_ray(pixel)?;
    let o = beam_origin_in_cam.coords;
    let ro = ray.dot(&o);
    let disc = ro * ro - o.norm_squared() + range_mm * range_mm;
    if disc < 0.0 {
        return Err(GeometryError::NoIntersection(
            "the camera ray never comes within the measured range of the beam origin",
        ));
    }
    let s = ro + disc.sqrt();
    if s <= 0.0 {
        return Err(GeometryError::OutOfDomain(
            "the ranged point would lie behind the camera",
        ));
    }
    Ok(Point3::from(ray.into_inner() * s))
}

/// The exact fusion with its first-order covariance.
pub fn fuse_exact(
    cam: &CameraModel,
    pixel: &Point2<f64>,
    range_mm: f64,
    beam_origin_in_cam: &Point3<f64>,
    noise: FusionNoise,
) -> Result<Fused> {
    ensure_finite("range", &[range_mm])?;
    ensure_finite("beam origin", beam_origin_in_cam.coords.as_slice())?;
    if range_mm <= 0.0 {
        return Err(GeometryError::OutOfDomain("range must be positive"));
    }
    let point_in_cam = exact_point(cam, pixel, range_mm, beam_origin_in_cam)?;
    let covariance = propagate(
        |p, d| exact_point(cam, p, d, beam_origin_in_cam),
        pixel,
        range_mm,
        noise,
    )?;
    Ok(Fused {
        point_in_cam,
        covariance,
    })
}

/// Information-weighted fusion of independent estimates of one point.
/// Covariances must be positive definite; a singular one is refused.
pub fn fuse_information(estimates: &[Fused]) -> Result<Fused> {
    if estimates.is_empty() {
        return Err(GeometryError::TooFewPoints {
            what: "estimate fusion",
            needed: 1,
            got: 0,
        });
    }
    let mut info = Matrix3::zeros();
    let mut info_mean = Vector3::zeros();
    for e in estimates {
        ensure_finite("estimate", e.point_in_cam.coords.as_slice())?;
        let inv = e.covariance.try_inverse().ok_or(GeometryError::Degenerate(
            "an estimate has a singular covariance",
        ))?;
        info += inv;
        info_mean += inv * e.point_in_cam.coords;
    }
    let covariance = info.try_inverse().ok_or(GeometryError::Degenerate(
        "the fused information is singular",
    ))?;
    Ok(Fused {
        point_in_cam: Point3::from(covariance * info_mean),
        covariance,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_relative_eq;
    use proptest::prelude::*;

    const NOISE: FusionNoise = FusionNoise {
        pixel_sigma_px: 0.3,
        range_sigma_mm: 1.0,
    };

    fn cam() -> CameraModel {
        CameraModel {
            fx: 1603.0,
            fy: 1603.0,
            cx: 640.0,
            cy: 360.0,
            dist: [-0.12, 0.05, 0.0004, -0.0003, 0.0],
            width: 1280,
            height: 720,
        }
    }

    #[test]
    fn paper_formula_is_exact_on_axis_without_offset() {
        let c = cam();
        let px = c.project(&Point3::new(0.0, 0.0, 1200.0)).unwrap();
        let f = fuse_paper(&c, &px, 1200.0, NOISE).unwrap();
        assert_relative_eq!(f.point_in_cam.z, 1200.0, epsilon = 1e-9);
        // Depth variance equals the range variance on axis.
        assert_relative_eq!(f.covariance[(2, 2)], 1.0, epsilon = 1e-6);
    }

    #[test]
    fn paper_error_grows_with_off_axis_angle_as_derived() {
        // Beam from the camera centre: paper error = D (sec θ − 1) along the ray.
        let c = CameraModel::pinhole(1603.0, 1603.0, 640.0, 360.0, 1280, 720);
        let d = 1200.0;
        let mut last = -1.0;
        for deg in [0.0f64, 5.0, 10.0, 15.0, 20.0] {
            let theta = deg.to_radians();
            let truth = Point3::new(d * theta.sin(), 0.0, d * theta.cos());
            let px = c.project(&truth).unwrap();
            let f = fuse_paper(&c, &px, d, NOISE).unwrap();
            let err = (f.point_in_cam - truth).norm();
            assert_relative_eq!(err, d * (1.0 / theta.cos() - 1.0), epsilon = 1e-6);
            assert!(err > last);
            last = err;
        }
    }

    #[test]
    fn paper_error_grows_with_beam_offset_as_derived() {
        // On-axis target, beam origin offset b sideways: the measured range is
        // sqrt(Z² + b²) and the paper takes it as depth: error = sqrt(Z²+b²) − Z.
        let c = CameraModel::pinhole(1603.0, 1603.0, 640.0, 360.0, 1280, 720);
        let z = 1000.0;
        let truth = Point3::new(0.0, 0.0, z);
        let px = c.project(&truth).unwrap();
        let mut last = -1.0;
        for b in [0.0, 25.0, 50.0, 100.0, 200.0] {
            let origin = Point3::new(b, 0.0, 0.0);
            let range = (truth - origin).norm();
            let paper = fuse_paper(&c, &px, range, NOISE).unwrap();
            let err = (paper.point_in_cam - truth).norm();
            assert_relative_eq!(err, (z * z + b * b).sqrt() - z, epsilon = 1e-6);
            assert!(err > last);
            last = err;
            let exact = fuse_exact(&c, &px, range, &origin, NOISE).unwrap();
            assert!((exact.point_in_cam - truth).norm() < 1e-6);
        }
    }

    #[test]
    fn exact_fusion_reports_a_ray_that_cannot_reach_the_range() {
        let c = cam();
        let px = Point2::new(640.0, 360.0);
        let origin = Point3::new(500.0, 0.0, 0.0);
        assert!(matches!(
            fuse_exact(&c, &px, 100.0, &origin, NOISE),
            Err(GeometryError::NoIntersection(_))
        ));
        assert!(matches!(
            fuse_exact(&c, &px, f64::NAN, &origin, NOISE),
            Err(GeometryError::NonFinite { .. })
        ));
    }

    #[test]
    fn information_fusion_weights_by_covariance() {
        let a = Fused {
            point_in_cam: Point3::new(0.0, 0.0, 1000.0),
            covariance: Matrix3::identity(),
        };
        let b = Fused {
            point_in_cam: Point3::new(0.0, 0.0, 1004.0),
            covariance: Matrix3::identity() * 3.0,
        };
        let f = fuse_information(&[a, b]).unwrap();
        assert_relative_eq!(f.point_in_cam.z, 1001.0, epsilon = 1e-9);
        assert_relative_eq!(f.covariance[(0, 0)], 0.75, epsilon = 1e-12);
        let singular = Fused {
            covariance: Matrix3::zeros(),
            ..a
        };
        assert!(fuse_information(&[singular]).is_err());
        assert!(fuse_information(&[]).is_err());
    }

    proptest! {
        #[test]
        fn exact_fusion_recovers_a_point_from_pixel_and_true_range(
            x in -600.0f64..600.0, y in -300.0f64..300.0, z in 900.0f64..1500.0,
            ox in -150.0f64..150.0, oy in -150.0f64..150.0, oz in -50.0f64..50.0,
        ) {
            let c = cam();
            let truth = Point3::new(x, y, z);
            let origin = Point3::new(ox, oy, oz);
            let px = c.project(&truth).unwrap();
            let range = (truth - origin).norm();
            let f = fuse_exact(&c, &px, range, &origin, NOISE).unwrap();
            prop_assert!((f.point_in_cam - truth).norm() < 1e-6);
            prop_assert!(f.covariance.iter().all(|v| v.is_finite()));
            prop_assert!(f.covariance.symmetric_eigenvalues().iter().all(|e| *e > -1e-9));
        }
    }
}
