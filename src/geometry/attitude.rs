//! The welding quantities of a torch pose, each with its first-order σ:
//! work angle, the lean's azimuth, standoff, and, along the tip's path
//! while the arc burns, travel angle and travel speed.
//!
//! Frames: the plate frame P of the plate calibration has its x and y along
//! the layout's axes and z out of the plate (towards the camera); its origin
//! is on the plate's surface. The nozzle axis is a unit vector from the
//! torch body to the tip, so a torch held straight into the plate has
//! `axis_in_plate = (0, 0, −1)`.
//!
//! ```text
//!        z (plate normal)
//!        ↑      body
//!        |     /
//!        | θ  /  nozzle axis (body → tip)
//!        |   /
//!        |  /
//!   ─────●───────────→ x, y (layout)    θ: work angle; the body leans
//!       tip (standoff above z = 0)       towards the azimuth φ in x–y
//! ```
//!
//! Angles are degrees in the results (what a procedure states), radians
//! inside; lengths mm; speeds mm/s.

use nalgebra::{Isometry3, Matrix2x3, Matrix3, Point3, RowVector3, Vector3};

/// Below this work angle (degrees) the lean's azimuth is not defined and
/// the work angle's σ comes from the tangent plane, not its gradient.
pub const UPRIGHT_DEG: f64 = 1.0;

/// A quantity with its 1σ.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct WithSigma {
    /// The value (in the quantity's unit).
    pub value: f64,
    /// Its standard deviation (same unit).
    pub sigma: f64,
}

/// The torch's attitude against the plate at one instant.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Attitude {
    /// The nozzle axis against the plate normal, degrees: 0 when the
    /// torch is perpendicular to the plate.
    pub work_angle_deg: WithSigma,
    /// Where the body leans, around the normal from the layout's x axis
    /// towards its y axis, degrees in (−180, 180]; `None` for a torch
    /// within [`UPRIGHT_DEG`] of upright.
    pub lean_azimuth_deg: Option<WithSigma>,
    /// The tip's height above the plate's surface, mm.
    pub standoff_mm: WithSigma,
}

/// The nozzle axis and the tip in the plate frame, from camera-frame
/// estimates and their covariances (camera frame; the axis's covariance is
/// that of the unit vector's components). Returns
/// `(axis_in_plate, its covariance, tip_in_plate, its covariance)`.
pub fn in_plate(
    plate_from_cam: &Isometry3<f64>,
    axis_in_cam: &Vector3<f64>,
    axis_cov_in_cam: &Matrix3<f64>,
    tip_in_cam: &Point3<f64>,
    tip_cov_in_cam: &Matrix3<f64>,
) -> (Vector3<f64>, Matrix3<f64>, Point3<f64>, Matrix3<f64>) {
    let r = plate_from_cam.rotation.to_rotation_matrix().into_inner();
    (
        r * axis_in_cam.normalize(),
        r * axis_cov_in_cam * r.transpose(),
        plate_from_cam.transform_point(tip_in_cam),
        r * tip_cov_in_cam * r.transpose(),
    )
}

/// The work angle of a nozzle axis in the plate frame, radians.
pub fn work_angle_rad(axis_in_plate: &Vector3<f64>) -> f64 {
    let a = axis_in_plate.normalize();
    (-a.z).clamp(-1.0, 1.0).acos()
}

/// The attitude of the nozzle axis and tip (plate frame) with the σ of
/// each quantity from their covariances, to first order.
pub fn attitude(
    axis_in_plate: &Vector3<f64>,
    axis_cov: &Matrix3<f64>,
    tip_in_plate: &Point3<f64>,
    tip_cov: &Matrix3<f64>,
) -> Attitude {
    let a = axis_in_plate.normalize();
    let theta = work_angle_rad(&a);
    let sin = theta.sin();
    let work_sigma = if theta.to_degrees() < UPRIGHT_DEG {
        // Near upright the angle is the tangent tilt's length: its σ is
        // that of the tilt's two components, pooled.
        let t = tangent_basis(&a);
        ((t * axis_cov * t.transpose()).trace() / 2.0)
            .max(0.0)
            .sqrt()
    } else {
        // θ grows along the tangent e_θ = (ẑ − a_z a)/|…| (the direction
        // that takes the axis away from −ẑ); σ_θ is the axis's spread along
        // it (a unit vector moves only across itself).
        let e = (Vector3::z() - a * a.z) / sin;
        (e.transpose() * axis_cov * e)[(0, 0)].max(0.0).sqrt()
    };
    // The body leans opposite the axis: towards −(a_x, a_y).
    let (lx, ly) = (-a.x, -a.y);
    let h2 = lx * lx + ly * ly;
    let lean_azimuth_deg = (theta.to_degrees() >= UPRIGHT_DEG).then(|| {
        let phi = ly.atan2(lx);
        // φ = atan2(−a_y, −a_x): dφ/da = (a_y, −a_x, 0)/h² (up to its
        // sign, which the variance does not see).
        let g = RowVector3::new(a.y, -a.x, 0.0) / h2;
        let var = (g * axis_cov * g.transpose())[(0, 0)];
        WithSigma {
            value: phi.to_degrees(),
            sigma: var.max(0.0).sqrt().to_degrees(),
        }
    });
    Attitude {
        work_angle_deg: WithSigma {
            value: theta.to_degrees(),
            sigma: work_sigma.to_degrees(),
        },
        lean_azimuth_deg,
        standoff_mm: WithSigma {
            value: tip_in_plate.z,
            sigma: tip_cov[(2, 2)].max(0.0).sqrt(),
        },
    }
}

/// Two unit vectors orthogonal to `a` (rows), spanning its tangent plane.
fn tangent_basis(a: &Vector3<f64>) -> Matrix2x3<f64> {
    let helper = if a.x.abs() < 0.9 {
        Vector3::x()
    } else {
        Vector3::y()
    };
    let u = a.cross(&helper).normalize();
    let v = a.cross(&u);
    Matrix2x3::from_rows(&[u.transpose(), v.transpose()])
}

/// The angle between two axes, degrees.
pub fn angle_between_deg(a: &Vector3<f64>, b: &Vector3<f64>) -> f64 {
    a.normalize()
        .dot(&b.normalize())
        .clamp(-1.0, 1.0)
        .acos()
        .to_degrees()
}

/// The normalized estimation error squared of an axis estimate against the
/// true axis, over the two directions the unit vector can move in: ≈ 2 on
/// average when the covariance is right. `None` when the covariance is
/// singular in the tangent plane.
pub fn axis_nees(
    estimate: &Vector3<f64>,
    covariance: &Matrix3<f64>,
    truth: &Vector3<f64>,
) -> Option<f64> {
    let a = estimate.normalize();
    let t = tangent_basis(&a);
    let e = t * (truth.normalize() - a);
    let c = t * covariance * t.transpose();
    let inv = c.try_inverse()?;
    Some((e.transpose() * inv * e)[(0, 0)])
}

/// Below this speed (mm/s) along the plate the tip is taken as still and
/// no travel angle is stated: the tremor of a hand resting the nozzle in a
/// hole moves it by about 0.3 mm at a few hertz (docs/SIMULATOR.md), far
/// less than this over a weld.
pub const MIN_TRAVEL_MM_S: f64 = 1.0;

/// The tip's travel over a weld: its speed along the plate, and, when it
/// moves, the nozzle's lean along the travel direction; each with its σ.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Travel {
    /// The tip's mean velocity along the plate, mm/s: its net move from the
    /// first point to the last over the time between (a weld that returns
    /// to its start reads 0).
    pub speed_mm_s: WithSigma,
    /// The nozzle axis against the normal in the plane of the normal and
    /// the travel direction, degrees: positive when the tip leads the body
    /// (pushing), negative when it trails (dragging). `None` when the tip
    /// moves slower than [`MIN_TRAVEL_MM_S`].
    pub travel_angle_deg: Option<WithSigma>,
}

/// The travel of tip positions `path` (plate frame, time in s, in order)
/// with the mean nozzle axis over them, each end's in-plane position known
/// to `tip_sigma_mm` and the axis's tilt to `tilt_sigma_deg`. `None` with
/// fewer than two points or no time between them.
pub fn travel(
    path: &[(f64, Point3<f64>)],
    mean_axis_in_plate: &Vector3<f64>,
    tip_sigma_mm: f64,
    tilt_sigma_deg: f64,
) -> Option<Travel> {
    let (t0, p0) = path.first()?;
    let (t1, p1) = path.last()?;
    let dt = t1 - t0;
    if dt <= 0.0 {
        return None;
    }
    let along = Vector3::new(p1.x - p0.x, p1.y - p0.y, 0.0);
    let speed = along.norm() / dt;
    let travel_angle_deg = (speed >= MIN_TRAVEL_MM_S).then(|| {
        let dir = along.normalize();
        let a = mean_axis_in_plate.normalize();
        // Tip leads the body when the axis (body → tip) points along the
        // travel. Its σ: the axis's tilt σ (an angle of the axis against
        // the normal in one plane moves at most as its tilt does).
        WithSigma {
            value: a.dot(&dir).atan2(-a.z).to_degrees(),
            sigma: tilt_sigma_deg,
        }
    });
    Some(Travel {
        // The difference of two positions, each known to σ along the move.
        speed_mm_s: WithSigma {
            value: speed,
            sigma: std::f64::consts::SQRT_2 * tip_sigma_mm / dt,
        },
        travel_angle_deg,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Rotation3, Unit};
    use proptest::prelude::*;

    fn axis_at(theta_deg: f64, lean_deg: f64) -> Vector3<f64> {
        // Body leans towards `lean`: the axis (body → tip) points the other way.
        let (t, l) = (theta_deg.to_radians(), lean_deg.to_radians());
        Vector3::new(-t.sin() * l.cos(), -t.sin() * l.sin(), -t.cos())
    }

    #[test]
    fn an_upright_torch_has_no_work_angle_and_no_azimuth() {
        let a = attitude(
            &Vector3::new(0.0, 0.0, -1.0),
            &(Matrix3::identity() * 1e-4),
            &Point3::new(1.0, 2.0, 3.0),
            &(Matrix3::identity() * 0.25),
        );
        assert!(a.work_angle_deg.value.abs() < 1e-9);
        assert!(a.lean_azimuth_deg.is_none());
        assert!((a.standoff_mm.value - 3.0).abs() < 1e-12);
        assert!((a.standoff_mm.sigma - 0.5).abs() < 1e-12);
        // σ of a tilt of 0.01 per component: 0.01 rad.
        assert!((a.work_angle_deg.sigma - 0.01f64.to_degrees()).abs() < 1e-9);
    }

    proptest! {
        #[test]
        fn angles_come_back_and_their_sigma_matches_a_numeric_spread(
            theta in 3.0f64..70.0, lean in -170.0f64..170.0, s in 1e-3f64..2e-2,
        ) {
            let axis = axis_at(theta, lean);
            let a = attitude(&axis, &(Matrix3::identity() * s * s), &Point3::origin(), &Matrix3::zeros());
            prop_assert!((a.work_angle_deg.value - theta).abs() < 1e-9);
            let az = a.lean_azimuth_deg.unwrap();
            prop_assert!((az.value - lean).abs() < 1e-9);
            // A small turn of the axis about the lean plane's normal moves
            // θ by the turn: its σ is that of the axis across the plane.
            let dtheta = 1e-6;
            let moved = axis_at(theta + dtheta, lean);
            let d = (moved - axis).norm() / dtheta.to_radians();
            // An isotropic component σ s on a unit vector: σ_θ = s · |dâ/dθ| = s.
            prop_assert!((d - 1.0).abs() < 1e-3);
            prop_assert!((a.work_angle_deg.sigma - s.to_degrees()).abs() < 1e-6 * s.to_degrees() + 1e-9);
        }
    }

    #[test]
    fn the_plate_frame_carries_axis_and_tip() {
        let rot =
            Rotation3::from_axis_angle(&Unit::new_normalize(Vector3::new(1.0, 0.2, 0.0)), 0.3);
        let cam_from_plate = Isometry3::from_parts(
            nalgebra::Translation3::new(10.0, -20.0, 1200.0),
            nalgebra::UnitQuaternion::from_rotation_matrix(&rot),
        );
        let axis_in_plate = axis_at(12.0, 30.0);
        let tip_in_plate = Point3::new(45.0, 0.0, 3.0);
        let (a, _, t, _) = in_plate(
            &cam_from_plate.inverse(),
            &(cam_from_plate.rotation * axis_in_plate),
            &Matrix3::zeros(),
            &cam_from_plate.transform_point(&tip_in_plate),
            &Matrix3::zeros(),
        );
        assert!((a - axis_in_plate).norm() < 1e-12);
        assert!((t - tip_in_plate).norm() < 1e-9);
        assert!((work_angle_rad(&a).to_degrees() - 12.0).abs() < 1e-9);
    }

    #[test]
    fn travel_angle_is_signed_by_push_or_drag_and_absent_when_still() {
        // Moving +x at 5 mm/s; the body leans back (towards −x): the tip leads.
        let axis = axis_at(10.0, 180.0);
        let path = [
            (0.0, Point3::new(0.0, 0.0, 3.0)),
            (2.0, Point3::new(10.0, 0.0, 3.0)),
        ];
        let t = travel(&path, &axis, 0.5, 0.3).unwrap();
        assert!((t.speed_mm_s.value - 5.0).abs() < 1e-12);
        // Two ends each 0.5 mm over 2 s.
        assert!((t.speed_mm_s.sigma - 0.5 * 2f64.sqrt() / 2.0).abs() < 1e-12);
        let angle = t.travel_angle_deg.unwrap();
        assert!((angle.value - 10.0).abs() < 1e-9 && angle.sigma == 0.3);
        let drag = travel(&path, &axis_at(10.0, 0.0), 0.5, 0.3).unwrap();
        assert!((drag.travel_angle_deg.unwrap().value + 10.0).abs() < 1e-9);
        let still = [
            (0.0, Point3::new(0.0, 0.0, 3.0)),
            (2.0, Point3::new(0.3, 0.2, 3.0)),
        ];
        assert!(
            travel(&still, &axis, 0.5, 0.3)
                .unwrap()
                .travel_angle_deg
                .is_none()
        );
        assert!(travel(&path[..1], &axis, 0.5, 0.3).is_none());
    }

    #[test]
    fn axis_nees_of_a_one_sigma_error_is_about_one() {
        let a = axis_at(20.0, 40.0);
        let s = 0.01;
        let cov = Matrix3::identity() * s * s;
        let t = tangent_basis(&a);
        let truth = (a + t.row(0).transpose() * s).normalize();
        let nees = axis_nees(&a, &cov, &truth).unwrap();
        assert!((nees - 1.0).abs() < 1e-3, "{nees}");
        assert!((angle_between_deg(&a, &truth) - s.to_degrees()).abs() < 1e-4);
    }
}
