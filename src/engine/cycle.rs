//! The two schemes a finished laser cycle (every fiducial ranged) feeds,
//! each with its covariance propagated rather than assumed:
//!
//! - the paper's method: its fusion formula for each fix, then the rigid
//!   fit of the fiducials to those points. The random part carries each
//!   fused point's covariance through the rigid fit to the tip; the
//!   systematic part also holds the formula's approximation (its tip
//!   against the exact points' tip);
//! - fused: the ArUco pose rescaled so the fiducials sit at the depths their
//!   ranges give. The random part carries the ArUco pose fit's covariance,
//!   each range's σ and each fix pixel's σ through the rescaling.
//!
//! Both by central differences along each input's 1σ directions (first
//! order; no pose refit), and both get their systematic part from
//! [`SystematicModel`] like YLGS: the estimate recomputed under each
//! calibration direction.

use nalgebra::{
    Isometry3, Matrix3, Matrix6, Point3, SMatrix, SVector, Translation3, UnitQuaternion, Vector3,
    Vector6,
};

use super::filter::{MeasurementCovariance, PoseMeasurement};
use super::uncertainty::{CalibratedModel, Depends, Sighting, SystematicModel, observations};
use super::ylgs::FiducialFix;
use crate::geometry::fusion::{FusionNoise, fuse_exact, fuse_paper};
use crate::geometry::pose::{FaceInBody, PoseFit, PoseSensitivity};
use crate::geometry::torch::fit_rigid;

/// Largest RMS (mm) of a rigid fit of fused points: beyond it one fiducial
/// ranged another surface.
pub const MAX_RIGID_RMS_MM: f64 = 3.0;
/// How far (as a fraction) the fixes' depth ratios may spread about their
/// median and still name one scale for the ArUco pose.
const SCALE_AGREEMENT: f64 = 0.01;
/// The scales accepted for the ArUco pose: beyond them the tags or the
/// ranges are wrong, not the depth.
const SCALE_RANGE: std::ops::Range<f64> = 0.8..1.25;

/// What a finished cycle's estimate is computed from.
pub struct Cycle<'a> {
    /// The cycle's fixes, one per fiducial.
    pub fixes: &'a [FiducialFix],
    /// The learned sticker centroid σ, px.
    pub sticker_px: f64,
}

/// The covariance of `f(δ)` over `±columns` (central differences); a
/// column along which `f` fails counts as nothing.
fn spread<T, const N: usize>(
    columns: impl IntoIterator<Item = T>,
    f: impl Fn(&T, f64) -> Option<SVector<f64, N>>,
) -> SMatrix<f64, N, N> {
    columns
        .into_iter()
        .fold(SMatrix::zeros(), |acc, c| match (f(&c, 1.0), f(&c, -1.0)) {
            (Some(p), Some(m)) => {
                let half = (p - m) / 2.0;
                acc + half * half.transpose()
            }
            _ => acc,
        })
}

/// The tip and the nozzle axis of the torch at `pose` under a model, as one
/// vector (tip mm, then the axis's components).
fn tip_and_axis(m: &CalibratedModel, pose: &Isometry3<f64>) -> Vector6<f64> {
    let tip = pose.transform_point(&m.tip);
    let axis = pose.rotation * m.nozzle_axis();
    Vector6::new(tip.x, tip.y, tip.z, axis.x, axis.y, axis.z)
}

/// The tip's and the axis's covariances of a [`tip_and_axis`] spread.
fn split(joint: &Matrix6<f64>) -> (Matrix3<f64>, Matrix3<f64>) {
    (
        joint.fixed_view::<3, 3>(0, 0).into_owned(),
        joint.fixed_view::<3, 3>(3, 3).into_owned(),
    )
}

/// The columns `√λ v` of a symmetric 3×3 covariance.
fn root_columns(cov: &Matrix3<f64>) -> Vec<Vector3<f64>> {
    let eig = cov.symmetric_eigen();
    (0..3)
        .filter(|&i| eig.eigenvalues[i] > 0.0 && eig.eigenvalues[i].is_finite())
        .map(|i| eig.eigenvectors.column(i) * eig.eigenvalues[i].sqrt())
        .collect()
}

/// A fix's range as the model corrects it, outside the head, mm.
fn outside_mm(m: &CalibratedModel, f: &FiducialFix) -> Option<(f64, Point3<f64>)> {
    let beam = m.galvo.beam_in_cam(f.codes).ok()?;
    let outside = m.corrected_range_mm(f.reading_mm) - m.sticker_bias_mm - beam.internal_path_mm;
    Some((outside, beam.origin))
}

impl Cycle<'_> {
    fn noise(&self, f: &FiducialFix) -> FusionNoise {
        FusionNoise {
            pixel_sigma_px: self.sticker_px,
            range_sigma_mm: f.outside_sigma_mm,
        }
    }

    /// The paper formula's points under a model.
    fn paper_points(&self, m: &CalibratedModel) -> Option<Vec<Point3<f64>>> {
        self.fixes
            .iter()
            .map(|f| {
                let (outside, _) = outside_mm(m, f)?;
                let p = fuse_paper(&m.camera, &f.pixel, outside, self.noise(f)).ok()?;
                Some(p.point_in_cam)
            })
            .collect()
    }

    /// The rigid fit of the model's fiducials to `measured`: the torch's
    /// pose and the fit's RMS, mm.
    fn rigid_pose(
        &self,
        m: &CalibratedModel,
        measured: &[Point3<f64>],
    ) -> Option<(Isometry3<f64>, f64)> {
        let model: Vec<Point3<f64>> = self
            .fixes
            .iter()
            .map(|f| m.fiducials.get(f.index).copied())
            .collect::<Option<_>>()?;
        let fit = fit_rigid(&model, measured).ok()?;
        Some((fit.measured_from_model, fit.rms_mm))
    }

    /// The paper's method: its tip and nozzle axis with their covariances,
    /// `None` when a fiducial ranged another surface (the rigid fit's RMS
    /// above [`MAX_RIGID_RMS_MM`]).
    pub fn paper(&self, sys: &SystematicModel) -> Option<PoseMeasurement> {
        // Under the calibrations in force, each fix already holds its
        // formula point with its covariance, and its exact point.
        let m = sys.nominal();
        let points: Vec<Point3<f64>> = self.fixes.iter().map(|f| f.paper.point_in_cam).collect();
        let (pose, rms) = self.rigid_pose(m, &points)?;
        if rms > MAX_RIGID_RMS_MM {
            return None;
        }
        let columns: Vec<(usize, Vector3<f64>)> = self
            .fixes
            .iter()
            .enumerate()
            .flat_map(|(i, f)| {
                root_columns(&f.paper.covariance)
                    .into_iter()
                    .map(move |c| (i, c))
            })
            .collect();
        let (random, axis_random) = split(&spread(columns, |(i, c), sign| {
            let mut moved = points.clone();
            moved[*i] += sign * c;
            self.rigid_pose(m, &moved).map(|p| tip_and_axis(m, &p.0))
        }));
        let (calibrations, axis_calibrations) = sys
            .pose_covariance(Depends::LASER_AND_STICKERS, |m| {
                self.rigid_pose(m, &self.paper_points(m)?).map(|p| p.0)
            });
        // The formula's own approximation (it ignores the beam's origin
        // and takes the range along the pixel's ray): what the exact
        // ray–sphere points move the tip by, from the same observations.
        let exact: Vec<Point3<f64>> = self.fixes.iter().map(|f| f.exact.point_in_cam).collect();
        let here = tip_and_axis(m, &pose);
        let (approximation, axis_approximation) =
            self.rigid_pose(m, &exact)
                .map_or((Matrix3::zeros(), Matrix3::zeros()), |(p, _)| {
                    let d = here - tip_and_axis(m, &p);
                    split(&(d * d.transpose()))
                });
        Some(measurement(
            &here,
            MeasurementCovariance {
                random,
                systematic: calibrations + approximation,
            },
            MeasurementCovariance {
                random: axis_random,
                systematic: axis_calibrations + axis_approximation,
            },
        ))
    }

    /// The exact fused points under a model, each fix's pixel moved by
    /// `pixel_move` and its range by `range_move` (index, amount).
    fn exact_points(
        &self,
        m: &CalibratedModel,
        pixel_move: Option<(usize, nalgebra::Vector2<f64>)>,
        range_move: Option<(usize, f64)>,
    ) -> Option<Vec<Point3<f64>>> {
        self.fixes
            .iter()
            .enumerate()
            .map(|(i, f)| {
                let (mut outside, origin) = outside_mm(m, f)?;
                let mut pixel = f.pixel;
                if let Some((j, d)) = pixel_move
                    && j == i
                {
                    pixel += d;
                }
                if let Some((j, d)) = range_move
                    && j == i
                {
                    outside += d;
                }
                let p = fuse_exact(&m.camera, &pixel, outside, &origin, self.noise(f)).ok()?;
                Some(p.point_in_cam)
            })
            .collect()
    }

    /// The median depth scale of the ranged points against the pose's
    /// fiducials, and whether the fixes agree on it.
    fn scale(
        &self,
        m: &CalibratedModel,
        pose: &Isometry3<f64>,
        ranged: &[Point3<f64>],
    ) -> Option<(f64, bool)> {
        let mut ratios: Vec<f64> = self
            .fixes
            .iter()
            .zip(ranged)
            .map(|(f, p)| {
                let predicted = pose.transform_point(m.fiducials.get(f.index)?);
                Some(p.coords.norm() / predicted.coords.norm())
            })
            .collect::<Option<_>>()?;
        ratios.sort_by(f64::total_cmp);
        let s = *ratios.get(ratios.len() / 2)?;
        let agree = ratios.iter().all(|r| (r - s).abs() < SCALE_AGREEMENT);
        Some((s, agree))
    }

    /// The pose with its translation scaled by the depth scale (the body
    /// keeps its size).
    fn rescaled_pose(
        &self,
        m: &CalibratedModel,
        pose: &Isometry3<f64>,
        ranged: &[Point3<f64>],
    ) -> Option<Isometry3<f64>> {
        let (s, _) = self.scale(m, pose, ranged)?;
        Some(Isometry3::from_parts(
            Translation3::from(pose.translation.vector * s),
            pose.rotation,
        ))
    }

    /// Fused: the ArUco pose fit (`aruco`, from the tag corners `corners`)
    /// rescaled to the ranged depths, with its covariances; `None` when the
    /// fixes do not agree on one plausible scale.
    pub fn fused(
        &self,
        sys: &SystematicModel,
        aruco: &PoseFit,
        corners: &[Sighting],
        face: &FaceInBody,
    ) -> Option<PoseMeasurement> {
        let m = sys.nominal();
        let pose = aruco.cam_from_body;
        let ranged: Vec<Point3<f64>> = self.fixes.iter().map(|f| f.exact.point_in_cam).collect();
        // Only ranges that form the torch's rigid shape.
        if self.rigid_pose(m, &ranged)?.1 > MAX_RIGID_RMS_MM {
            return None;
        }
        let (s, agree) = self.scale(m, &pose, &ranged)?;
        if !agree || !SCALE_RANGE.contains(&s) {
            return None;
        }
        let here = tip_and_axis(m, &self.rescaled_pose(m, &pose, &ranged)?);
        let (random, axis_random) = split(&self.fused_random(m, aruco, &ranged));
        // The tags' pose moves with the camera or the tags only, to first
        // order (one Gauss–Newton step from the fit, not a refit).
        let (pixels, _) = observations(m, corners, &[])?;
        let sensitivity = PoseSensitivity::new(aruco, &pixels, &[], face)?;
        let (systematic, axis_systematic) =
            sys.pose_covariance(Depends::LASER_AND_STICKERS, |model| {
                let pose = if model.camera == m.camera && model.tags == m.tags {
                    pose
                } else {
                    sensitivity.refit(&observations(model, corners, &[])?.0, &[], face)?
                };
                let ranged = self.exact_points(model, None, None)?;
                self.rescaled_pose(model, &pose, &ranged)
            });
        Some(measurement(
            &here,
            MeasurementCovariance { random, systematic },
            MeasurementCovariance {
                random: axis_random,
                systematic: axis_systematic,
            },
        ))
    }

    /// Fused's random part (tip and axis jointly): the pose fit's
    /// covariance, each range's σ and each fix pixel's σ.
    fn fused_random(
        &self,
        m: &CalibratedModel,
        aruco: &PoseFit,
        ranged: &[Point3<f64>],
    ) -> Matrix6<f64> {
        let pose = aruco.cam_from_body;
        let eig = aruco.covariance.symmetric_eigen();
        let pose_columns: Vec<Vector6<f64>> = (0..6)
            .filter(|&i| eig.eigenvalues[i] > 0.0 && eig.eigenvalues[i].is_finite())
            .map(|i| eig.eigenvectors.column(i) * eig.eigenvalues[i].sqrt())
            .collect();
        let at = |p: Option<Isometry3<f64>>| p.map(|p| tip_and_axis(m, &p));
        let from_pose = spread(pose_columns, |d, sign| {
            let d = d * sign;
            let rot = UnitQuaternion::from_scaled_axis(Vector3::new(d[0], d[1], d[2]));
            let moved = Isometry3::from_parts(
                Translation3::from(pose.translation.vector + Vector3::new(d[3], d[4], d[5])),
                rot * pose.rotation,
            );
            at(self.rescaled_pose(m, &moved, ranged))
        });
        let n = self.fixes.len();
        let from_ranges = spread(0..n, |i, sign| {
            let sigma = self.fixes[*i].outside_sigma_mm;
            let moved = self.exact_points(m, None, Some((*i, sign * sigma)))?;
            at(self.rescaled_pose(m, &pose, &moved))
        });
        let pixel_moves = (0..n).flat_map(|i| {
            [
                (i, nalgebra::Vector2::new(self.sticker_px, 0.0)),
                (i, nalgebra::Vector2::new(0.0, self.sticker_px)),
            ]
        });
        let from_pixels = spread(pixel_moves, |(i, d), sign| {
            let moved = self.exact_points(m, Some((*i, d * sign)), None)?;
            at(self.rescaled_pose(m, &pose, &moved))
        });
        from_pose + from_ranges + from_pixels
    }
}

/// A pose measurement from a [`tip_and_axis`] vector and its covariances.
fn measurement(
    v: &Vector6<f64>,
    tip_cov: MeasurementCovariance,
    axis_cov: MeasurementCovariance,
) -> PoseMeasurement {
    PoseMeasurement {
        tip: Point3::new(v[0], v[1], v[2]),
        tip_cov,
        axis: Vector3::new(v[3], v[4], v[5]),
        axis_cov,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn spread_of_a_linear_map_is_its_covariance() {
        // f(δ) = A δ over the columns of a covariance gives A Σ Aᵀ.
        let cov = Matrix3::new(4.0, 1.0, 0.0, 1.0, 2.0, 0.5, 0.0, 0.5, 1.0);
        let a = Matrix3::new(1.0, 2.0, 0.0, 0.0, 1.0, -1.0, 3.0, 0.0, 1.0);
        let out = spread(root_columns(&cov), |c, sign| Some(a * c * sign));
        let want = a * cov * a.transpose();
        assert!((out - want).abs().max() < 1e-9, "{out} vs {want}");
        // A column along which the estimate fails counts as nothing.
        let none = spread(root_columns(&cov), |_, _| None::<Vector3<f64>>);
        assert_eq!(none, Matrix3::zeros());
    }
}
