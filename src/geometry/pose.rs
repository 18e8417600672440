//! A rigid body's pose from everything the station observes at once —
//! fiducial pixels (camera) and laser ranges along calibrated beams to the
//! body's planar face — each weighted by its noise: maximum likelihood by
//! Levenberg–Marquardt, with the pose's first-order covariance. The camera
//! fixes the directions to the fiducials well and their depth poorly; the
//! ranges fix the depth; together they beat either alone.

use nalgebra::{
    DMatrix, DVector, Isometry3, Matrix3, Matrix6, Point3, Translation3, Unit, UnitQuaternion,
    Vector2, Vector3,
};

use super::{GeometryError, Result, ensure_finite};

/// A fiducial seen by the camera: its position on the body and where it
/// was seen, as an undistorted normalized image point (`x/z`, `y/z`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PixelObservation {
    /// The fiducial in the body frame, mm.
    pub point_in_body: Point3<f64>,
    /// Where it was seen: undistorted normalized image point (`x/z`, `y/z`).
    pub normalized: Vector2<f64>,
    /// Standard deviation of each coordinate, normalized units (px / f).
    pub sigma: f64,
}

/// A range measured along a beam that hit the body's face plane.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RangeObservation {
    /// Where the beam leaves the scan head, camera frame, mm.
    pub beam_origin_in_cam: Point3<f64>,
    /// Unit beam direction, camera frame.
    pub beam_dir_in_cam: Unit<Vector3<f64>>,
    /// Distance from the beam origin to the face, mm.
    pub range_mm: f64,
    /// Standard deviation of the range, mm.
    pub sigma_mm: f64,
}

/// The body's face: a plane in the body frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FaceInBody {
    /// A point on the face, body frame, mm.
    pub point: Point3<f64>,
    /// Unit face normal, body frame.
    pub normal: Unit<Vector3<f64>>,
}

/// A fitted pose.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PoseFit {
    /// The body frame's pose in the camera frame.
    pub cam_from_body: Isometry3<f64>,
    /// Covariance of (rotation vector about the camera axes, rad;
    /// translation, mm), perturbations applied on the left.
    pub covariance: Matrix6<f64>,
    /// Root mean square of the whitened residuals (≈ 1 when the stated
    /// noise is right and the model fits).
    pub whitened_rms: f64,
}

impl PoseFit {
    /// A body point in the camera frame with its first-order covariance.
    pub fn point_with_covariance(
        &self,
        point_in_body: &Point3<f64>,
    ) -> (Point3<f64>, Matrix3<f64>) {
        let p = self.cam_from_body.transform_point(point_in_body);
        // d(p)/d(ω) = −[p − t]×, d(p)/d(τ) = I for a left perturbation.
        let r = p.coords - self.cam_from_body.translation.vector;
        let mut j = nalgebra::Matrix3x6::zeros();
        j.fixed_view_mut::<3, 3>(0, 0)
            .copy_from(&(-r.cross_matrix()));
        j.fixed_view_mut::<3, 3>(0, 3)
            .copy_from(&Matrix3::identity());
        (p, j * self.covariance * j.transpose())
    }

    /// A body direction (unit) in the camera frame with its first-order
    /// covariance (components of the unit vector).
    pub fn direction_with_covariance(
        &self,
        dir_in_body: &Vector3<f64>,
    ) -> (Vector3<f64>, Matrix3<f64>) {
        let d = self.cam_from_body.rotation * dir_in_body.normalize();
        let rot = self.covariance.fixed_view::<3, 3>(0, 0).into_owned();
        (d, direction_covariance(&rot, &d))
    }
}

/// The covariance of a body direction `dir_in_cam` (a unit vector, camera
/// frame) under a rotation covariance `rotation_cov` (rotation vector
/// about the camera axes, rad², left perturbation): `[d]× Σ [d]×ᵀ`.
pub fn direction_covariance(
    rotation_cov: &Matrix3<f64>,
    dir_in_cam: &Vector3<f64>,
) -> Matrix3<f64> {
    let d = dir_in_cam.cross_matrix();
    d * rotation_cov * d.transpose()
}

/// Finite-difference steps of the pose's parameters: rotation vector
/// (rad), translation (mm).
const STEPS: [f64; 6] = [1e-6, 1e-6, 1e-6, 1e-4, 1e-4, 1e-4];

/// How a fitted pose moves when its observations change a little (the
/// model they are read under is perturbed by a calibration's σ): one
/// Gauss–Newton step from the fit, which is the first-order answer of
/// refitting (the implicit-function theorem at the optimum), for one
/// evaluation of the residuals instead of a Levenberg–Marquardt run.
#[derive(Debug, Clone, PartialEq)]
pub struct PoseSensitivity {
    cam_from_body: Isometry3<f64>,
    /// −(JᵀJ)⁻¹Jᵀ at the fit: 6 × the residuals.
    gain: DMatrix<f64>,
    /// The whitened residuals at the fit.
    at_fit: DVector<f64>,
}

impl PoseSensitivity {
    /// At `fit`, the fit of these observations. `None` when its residuals
    /// cannot be evaluated there.
    pub fn new(
        fit: &PoseFit,
        pixels: &[PixelObservation],
        ranges: &[RangeObservation],
        face: &FaceInBody,
    ) -> Option<Self> {
        let g = |e: &[f64]| residuals(&perturbed(&fit.cam_from_body, e), pixels, ranges, face);
        let j = super::lm::jacobian(g, &[0.0; 6], &STEPS)?;
        let at_fit = g(&[0.0; 6])?;
        Some(Self {
            cam_from_body: fit.cam_from_body,
            gain: -(DMatrix::from_column_slice(6, 6, fit.covariance.as_slice()) * j.transpose()),
            at_fit,
        })
    }

    /// The pose the fit moves to when the same points are observed as
    /// `pixels` and `ranges` (same order and count), to first order.
    pub fn refit(
        &self,
        pixels: &[PixelObservation],
        ranges: &[RangeObservation],
        face: &FaceInBody,
    ) -> Option<Isometry3<f64>> {
        let r = residuals(&self.cam_from_body, pixels, ranges, face)?;
        if r.len() != self.at_fit.len() {
            return None;
        }
        let d = &self.gain * (r - &self.at_fit);
        Some(perturbed(&self.cam_from_body, d.as_slice()))
    }
}

/// `start` moved by the left perturbation `d` = (rotation vector, translation).
fn perturbed(start: &Isometry3<f64>, d: &[f64]) -> Isometry3<f64> {
    let rot = UnitQuaternion::from_scaled_axis(Vector3::new(d[0], d[1], d[2]));
    let centre = start.translation.vector;
    Isometry3::from_parts(
        Translation3::from(centre + Vector3::new(d[3], d[4], d[5])),
        rot * start.rotation,
    )
}

/// Whitened residuals of every observation for the pose `iso`.
fn residuals(
    iso: &Isometry3<f64>,
    pixels: &[PixelObservation],
    ranges: &[RangeObservation],
    face: &FaceInBody,
) -> Option<DVector<f64>> {
    let mut r = Vec::with_capacity(pixels.len() * 2 + ranges.len());
    for o in pixels {
        let p = iso.transform_point(&o.point_in_body);
        if p.z <= 1e-6 {
            return None;
        }
        r.push((p.x / p.z - o.normalized.x) / o.sigma);
        r.push((p.y / p.z - o.normalized.y) / o.sigma);
    }
    for o in ranges {
        r.push((range_to_face(iso, face, o)? - o.range_mm) / o.sigma_mm);
    }
    Some(DVector::from_vec(r))
}

/// The distance along a range observation's beam from its origin to the
/// face of a body at `cam_from_body`, mm; `None` when the beam runs along
/// the face.
pub fn range_to_face(
    cam_from_body: &Isometry3<f64>,
    face: &FaceInBody,
    beam: &RangeObservation,
) -> Option<f64> {
    let normal = cam_from_body.rotation * face.normal.into_inner();
    let on_face = cam_from_body.transform_point(&face.point);
    let cos = normal.dot(&beam.beam_dir_in_cam);
    if cos.abs() < 1e-3 {
        return None;
    }
    Some(normal.dot(&(on_face - beam.beam_origin_in_cam)) / cos)
}

/// Fits the pose from `start` (e.g. a rigid fit of fused points, or PnP).
/// Needs at least six residuals and a pose the observations determine.
pub fn fit_pose(
    start: &Isometry3<f64>,
    pixels: &[PixelObservation],
    ranges: &[RangeObservation],
    face: &FaceInBody,
) -> Result<PoseFit> {
    for o in pixels {
        ensure_finite("pixel observation", o.normalized.as_slice())?;
        ensure_finite("pixel observation", o.point_in_body.coords.as_slice())?;
        if o.sigma.is_nan() || o.sigma <= 0.0 {
            return Err(GeometryError::OutOfDomain("pixel sigma must be positive"));
        }
    }
    for o in ranges {
        ensure_finite("range observation", &[o.range_mm, o.sigma_mm])?;
        if o.sigma_mm.is_nan() || o.sigma_mm <= 0.0 {
            return Err(GeometryError::OutOfDomain("range sigma must be positive"));
        }
    }
    let count = pixels.len() * 2 + ranges.len();
    if count < 6 {
        return Err(GeometryError::TooFewPoints {
            what: "pose fit (residuals)",
            needed: 6,
            got: count,
        });
    }
    let f = |d: &[f64]| residuals(&perturbed(start, d), pixels, ranges, face);
    let steps = STEPS;
    let d = super::lm::minimize(f, &[0.0; 6], &steps)
        .map_err(|_| GeometryError::Degenerate("pose fit did not converge"))?;
    let cam_from_body = perturbed(start, &d);
    let g = |e: &[f64]| residuals(&perturbed(&cam_from_body, e), pixels, ranges, face);
    let (Some(j), Some(r)) = (super::lm::jacobian(g, &[0.0; 6], &steps), g(&[0.0; 6])) else {
        return Err(GeometryError::Degenerate(
            "pose fit left the camera's front",
        ));
    };
    let info: Matrix6<f64> = (j.transpose() * &j).fixed_view::<6, 6>(0, 0).into_owned();
    let Some(covariance) = info.try_inverse() else {
        return Err(GeometryError::Degenerate(
            "the observations do not determine the pose",
        ));
    };
    Ok(PoseFit {
        cam_from_body,
        covariance,
        whitened_rms: (r.norm_squared() / count as f64).sqrt(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    /// A 104 × 56 mm face of four fiducials, 1.2 m away and turned.
    fn scene(pose: &Isometry3<f64>) -> (Vec<PixelObservation>, Vec<RangeObservation>, FaceInBody) {
        let face = FaceInBody {
            point: Point3::origin(),
            normal: Vector3::z_axis(),
        };
        let corners = [(-52.0, -28.0), (52.0, -28.0), (52.0, 28.0), (-52.0, 28.0)];
        let origin = Point3::new(85.0, 35.0, 5.0);
        let mut pixels = Vec::new();
        let mut ranges = Vec::new();
        for (x, y) in corners {
            let point_in_body = Point3::new(x, y, 0.0);
            let p = pose.transform_point(&point_in_body);
            pixels.push(PixelObservation {
                point_in_body,
                normalized: Vector2::new(p.x / p.z, p.y / p.z),
                sigma: 0.1 / 1600.0,
            });
            ranges.push(RangeObservation {
                beam_origin_in_cam: origin,
                beam_dir_in_cam: Unit::new_normalize(p - origin),
                range_mm: (p - origin).norm(),
                sigma_mm: 1.0,
            });
        }
        (pixels, ranges, face)
    }

    fn truth() -> Isometry3<f64> {
        Isometry3::from_parts(
            Translation3::new(30.0, -20.0, 1200.0),
            UnitQuaternion::from_euler_angles(3.0_f64.to_radians(), 170.0_f64.to_radians(), 0.1),
        )
    }

    #[test]
    fn exact_observations_give_the_true_pose_from_a_nearby_start() {
        let truth = truth();
        let (pixels, ranges, face) = scene(&truth);
        let start = perturbed(&truth, &[0.02, -0.01, 0.015, 4.0, -3.0, 12.0]);
        let fit = fit_pose(&start, &pixels, &ranges, &face).unwrap();
        let e = fit.cam_from_body.inverse() * truth;
        assert!(e.translation.vector.norm() < 1e-6, "{e:?}");
        assert!(e.rotation.angle() < 1e-9);
        assert!(fit.whitened_rms < 1e-6);
    }

    #[test]
    fn ranges_shrink_the_depth_uncertainty_of_pixels_alone() {
        let truth = truth();
        let (pixels, ranges, face) = scene(&truth);
        let both = fit_pose(&truth, &pixels, &ranges, &face).unwrap();
        let camera_only = fit_pose(&truth, &pixels, &[], &face).unwrap();
        let tip = Point3::new(0.0, 125.0, -60.0);
        let (_, c_both) = both.point_with_covariance(&tip);
        let (_, c_cam) = camera_only.point_with_covariance(&tip);
        assert!(c_both[(2, 2)] < 0.5 * c_cam[(2, 2)], "{c_both} vs {c_cam}");
    }

    #[test]
    fn too_few_observations_are_refused() {
        let (pixels, _, face) = scene(&truth());
        assert!(matches!(
            fit_pose(&truth(), &pixels[..2], &[], &face),
            Err(GeometryError::TooFewPoints { .. })
        ));
    }

    proptest! {
        #[test]
        fn the_covariance_predicts_the_tip_error(seed in 0u64..40) {
            // One noisy draw: the tip error stays within 5σ of the stated covariance.
            let truth = truth();
            let (mut pixels, mut ranges, face) = scene(&truth);
            let mut s = seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) | 1;
            let mut noise = || {
                s ^= s << 13; s ^= s >> 7; s ^= s << 17;
                ((s >> 11) as f64 / (1u64 << 53) as f64 - 0.5) * 3.46 // unit variance
            };
            for p in &mut pixels {
                p.normalized += Vector2::new(noise(), noise()) * p.sigma;
            }
            for r in &mut ranges {
                r.range_mm += noise() * r.sigma_mm;
            }
            let fit = fit_pose(&truth, &pixels, &ranges, &face).unwrap();
            let tip = Point3::new(0.0, 125.0, -60.0);
            let (p, c) = fit.point_with_covariance(&tip);
            let e = p - truth.transform_point(&tip);
            let m = e.dot(&(c.try_inverse().unwrap() * e));
            prop_assert!(m < 25.0 * 3.0, "Mahalanobis² {m}");
        }
    }

    #[test]
    fn the_linearized_refit_matches_a_refit_of_slightly_moved_observations() {
        let truth = truth();
        let (pixels, ranges, face) = scene(&truth);
        let fit = fit_pose(&truth, &pixels, &ranges, &face).unwrap();
        let sens = PoseSensitivity::new(&fit, &pixels, &ranges, &face).unwrap();
        // About a σ: the points shifted by up to 0.18 px (their σ is 0.1 px),
        // the ranges by 0.2 mm (σ 1 mm). First order: 5 % off a
        // refit here (the depth of a four-point face is the nonlinear part).
        let moved_px: Vec<PixelObservation> = pixels
            .iter()
            .enumerate()
            .map(|(k, o)| PixelObservation {
                normalized: o.normalized + Vector2::new(0.1, -0.05 * k as f64) / 1600.0,
                ..*o
            })
            .collect();
        let moved_r: Vec<RangeObservation> = ranges
            .iter()
            .map(|o| RangeObservation {
                range_mm: o.range_mm + 0.2,
                ..*o
            })
            .collect();
        let refit = fit_pose(&fit.cam_from_body, &moved_px, &moved_r, &face).unwrap();
        let linear = sens.refit(&moved_px, &moved_r, &face).unwrap();
        let tip = Point3::new(0.0, 160.0, -40.0);
        let (a, b, c) = (
            fit.cam_from_body.transform_point(&tip),
            refit.cam_from_body.transform_point(&tip),
            linear.transform_point(&tip),
        );
        let moved = (b - a).norm();
        assert!(moved > 0.01, "the observations moved the tip {moved} mm");
        assert!(
            (c - b).norm() < 0.08 * moved,
            "refit {b:?}, linearized {c:?}, from {a:?}"
        );
        let same = sens.refit(&pixels, &ranges, &face).unwrap();
        let e = same.inverse() * fit.cam_from_body;
        assert!(e.translation.vector.norm() < 1e-12 && e.rotation.angle() < 1e-12);
    }
}
