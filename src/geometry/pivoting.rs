//! The pose track of a body turning about a fixed point — a torch whose
//! tip rests on the weld while the hand turns it — from observations taken
//! at different times: fiducial pixels and laser ranges, each at its own
//! instant. The pivot stays put and the attitude turns at a constant rate
//! (rad/s) over the window, so every frame of the rest adds to one estimate
//! of the pivot, however the body turns. Maximum likelihood by
//! Levenberg–Marquardt, with the first-order covariance of the pivot and a
//! first-order answer to "where would the pivot be, had the observations
//! been these instead" (what a calibration's error moves it by).

use nalgebra::{
    DMatrix, DVector, Isometry3, Matrix3, Point3, SMatrix, Translation3, UnitQuaternion, Vector3,
};

use super::pose::{FaceInBody, PixelObservation, RangeObservation, range_to_face};
use super::{GeometryError, Result, ensure_finite};

/// Parameters: the pose at the reference instant as a left perturbation
/// (rotation vector, rad; translation, mm) and the turn rate (rad/s,
/// camera axes).
const N: usize = 9;
/// Finite-difference steps, one per parameter.
const STEPS: [f64; N] = [1e-6, 1e-6, 1e-6, 1e-4, 1e-4, 1e-4, 1e-6, 1e-6, 1e-6];

/// A pixel observation made `dt_s` seconds from the reference instant
/// (negative: before it).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TimedPixel {
    /// The observation.
    pub obs: PixelObservation,
    /// Its time from the reference instant, s.
    pub dt_s: f64,
}

/// A range observation made `dt_s` seconds from the reference instant.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TimedRange {
    /// The observation.
    pub obs: RangeObservation,
    /// Its time from the reference instant, s.
    pub dt_s: f64,
}

/// A fitted pivoting track.
#[derive(Debug, Clone, PartialEq)]
pub struct PivotingFit {
    /// The body's pose at the reference instant.
    pub cam_from_body: Isometry3<f64>,
    /// The turn rate about the pivot, camera axes, rad/s.
    pub rate_rad_s: Vector3<f64>,
    /// The pivot, camera frame, mm.
    pub pivot_in_cam: Point3<f64>,
    /// The pivot's covariance from the observations' noise, mm².
    pub pivot_covariance: Matrix3<f64>,
    /// Root mean square of the whitened residuals (≈ 1 when the stated
    /// noise is right and the body did pivot).
    pub whitened_rms: f64,
    /// Whitened residuals at the fit, observation order (pixels x, y;
    /// then ranges).
    residuals: DVector<f64>,
    /// Their Jacobian over the parameters at the fit.
    jacobian: DMatrix<f64>,
    /// The parameters' covariance, (JᵀJ)⁻¹.
    param_covariance: SMatrix<f64, N, N>,
}

/// `start` moved by the left perturbation `d` = (rotation vector, translation).
fn perturbed(start: &Isometry3<f64>, d: &[f64]) -> Isometry3<f64> {
    let rot = UnitQuaternion::from_scaled_axis(Vector3::new(d[0], d[1], d[2]));
    Isometry3::from_parts(
        Translation3::from(start.translation.vector + Vector3::new(d[3], d[4], d[5])),
        rot * start.rotation,
    )
}

/// The pose `dt_s` from the reference instant of a body at `at_ref` then,
/// turning about `pivot_in_body` at `rate` (rad/s, camera axes).
fn pose_at(
    at_ref: &Isometry3<f64>,
    pivot_in_body: &Point3<f64>,
    rate: &Vector3<f64>,
    dt_s: f64,
) -> Isometry3<f64> {
    let pivot = at_ref.transform_point(pivot_in_body);
    let rotation = UnitQuaternion::from_scaled_axis(rate * dt_s) * at_ref.rotation;
    let origin = pivot.coords - rotation * pivot_in_body.coords;
    Isometry3::from_parts(Translation3::from(origin), rotation)
}

/// The evidence of a track: observations, the face the ranges hit, the
/// pivot, and how fast a hand turns the body (the turn rate's prior σ,
/// rad/s, about zero: a track of a frame or two does not show its turn).
#[derive(Debug, Clone, Copy)]
pub struct Track<'a> {
    /// The pixel observations.
    pub pixels: &'a [TimedPixel],
    /// The range observations.
    pub ranges: &'a [TimedRange],
    /// The face the ranges hit.
    pub face: &'a FaceInBody,
    /// The pivot in the body frame, mm.
    pub pivot_in_body: &'a Point3<f64>,
    /// The turn rate's prior σ about zero, rad/s.
    pub rate_sigma_rad_s: f64,
}

/// Whitened residuals of every observation for parameters `p` about
/// `start`, then the rate's prior.
fn residuals(start: &Isometry3<f64>, p: &[f64], track: &Track<'_>) -> Option<DVector<f64>> {
    let Track {
        pixels,
        ranges,
        face,
        pivot_in_body,
        rate_sigma_rad_s,
    } = *track;
    let at_ref = perturbed(start, &p[..6]);
    let rate = Vector3::new(p[6], p[7], p[8]);
    let mut r = Vec::with_capacity(pixels.len() * 2 + ranges.len());
    // One pose per instant (a frame's pixels come together).
    let mut iso = pose_at(&at_ref, pivot_in_body, &rate, 0.0);
    let mut iso_dt = 0.0;
    for t in pixels {
        if t.dt_s != iso_dt {
            iso = pose_at(&at_ref, pivot_in_body, &rate, t.dt_s);
            iso_dt = t.dt_s;
        }
        let q = iso.transform_point(&t.obs.point_in_body);
        if q.z <= 1e-6 {
            return None;
        }
        r.push((q.x / q.z - t.obs.normalized.x) / t.obs.sigma);
        r.push((q.y / q.z - t.obs.normalized.y) / t.obs.sigma);
    }
    for t in ranges {
        let iso = pose_at(&at_ref, pivot_in_body, &rate, t.dt_s);
        r.push((range_to_face(&iso, face, &t.obs)? - t.obs.range_mm) / t.obs.sigma_mm);
    }
    r.extend(p[6..].iter().map(|w| w / rate_sigma_rad_s));
    Some(DVector::from_vec(r))
}

fn check_inputs(track: &Track<'_>) -> Result<()> {
    let (pixels, ranges) = (track.pixels, track.ranges);
    if track.rate_sigma_rad_s.is_nan() || track.rate_sigma_rad_s <= 0.0 {
        return Err(GeometryError::OutOfDomain(
            "turn rate sigma must be positive",
        ));
    }
    for t in pixels {
        ensure_finite("pixel observation", t.obs.normalized.as_slice())?;
        ensure_finite("pixel observation", t.obs.point_in_body.coords.as_slice())?;
        ensure_finite("pixel observation time", &[t.dt_s])?;
        if t.obs.sigma.is_nan() || t.obs.sigma <= 0.0 {
            return Err(GeometryError::OutOfDomain("pixel sigma must be positive"));
        }
    }
    for t in ranges {
        ensure_finite(
            "range observation",
            &[t.obs.range_mm, t.obs.sigma_mm, t.dt_s],
        )?;
        if t.obs.sigma_mm.is_nan() || t.obs.sigma_mm <= 0.0 {
            return Err(GeometryError::OutOfDomain("range sigma must be positive"));
        }
    }
    let count = pixels.len() * 2 + ranges.len();
    if count < N + 3 {
        return Err(GeometryError::TooFewPoints {
            what: "pivoting track fit (residuals)",
            needed: N + 3,
            got: count,
        });
    }
    Ok(())
}

/// Fits the track from `start` (the pose at the reference instant) and a
/// first guess of the turn rate (rad/s; zero will do). Needs a dozen
/// residuals and observations that determine the pose and its turn.
pub fn fit_pivoting(
    start: &Isometry3<f64>,
    rate_start: &Vector3<f64>,
    track: &Track<'_>,
) -> Result<PivotingFit> {
    check_inputs(track)?;
    let f = |p: &[f64]| residuals(start, p, track);
    let mut p0 = [0.0; N];
    p0[6..].copy_from_slice(rate_start.as_slice());
    let p = super::lm::minimize(f, &p0, &STEPS)
        .map_err(|_| GeometryError::Degenerate("pivoting track fit did not converge"))?;
    let cam_from_body = perturbed(start, &p[..6]);
    let rate_rad_s = Vector3::new(p[6], p[7], p[8]);
    let mut about = [0.0; N];
    about[6..].copy_from_slice(rate_rad_s.as_slice());
    let g = |e: &[f64]| residuals(&cam_from_body, e, track);
    let (Some(jacobian), Some(r)) = (super::lm::jacobian(g, &about, &STEPS), g(&about)) else {
        return Err(GeometryError::Degenerate(
            "pivoting track fit left the camera's front",
        ));
    };
    let info: SMatrix<f64, N, N> = (jacobian.transpose() * &jacobian)
        .fixed_view::<N, N>(0, 0)
        .into_owned();
    let Some(param_covariance) = info.try_inverse() else {
        return Err(GeometryError::Degenerate(
            "the observations do not determine the pose and its turn",
        ));
    };
    let pivot_in_cam = cam_from_body.transform_point(track.pivot_in_body);
    let jp = pivot_jacobian(&cam_from_body, &pivot_in_cam);
    let pivot_covariance = jp * param_covariance * jp.transpose();
    Ok(PivotingFit {
        cam_from_body,
        rate_rad_s,
        pivot_in_cam,
        pivot_covariance,
        whitened_rms: (r.norm_squared() / r.len() as f64).sqrt(),
        residuals: r,
        jacobian,
        param_covariance,
    })
}

/// d(pivot)/d(parameters): −[p − t]× for the rotation, I for the
/// translation, nothing for the rate (it turns about the pivot).
fn pivot_jacobian(cam_from_body: &Isometry3<f64>, pivot: &Point3<f64>) -> SMatrix<f64, 3, N> {
    let lever = pivot.coords - cam_from_body.translation.vector;
    let mut j = SMatrix::<f64, 3, N>::zeros();
    j.fixed_view_mut::<3, 3>(0, 0)
        .copy_from(&(-lever.cross_matrix()));
    j.fixed_view_mut::<3, 3>(0, 3)
        .copy_from(&Matrix3::identity());
    j
}

impl PivotingFit {
    /// The body's pose `dt_s` seconds from the reference instant.
    pub fn pose_at(&self, pivot_in_body: &Point3<f64>, dt_s: f64) -> Isometry3<f64> {
        pose_at(&self.cam_from_body, pivot_in_body, &self.rate_rad_s, dt_s)
    }

    /// A body direction (unit) at the reference instant, camera frame, with
    /// its covariance from the observations' noise.
    pub fn direction_with_covariance(
        &self,
        dir_in_body: &Vector3<f64>,
    ) -> (Vector3<f64>, Matrix3<f64>) {
        let d = self.cam_from_body.rotation * dir_in_body.normalize();
        let rot = self.param_covariance.fixed_view::<3, 3>(0, 0).into_owned();
        (d, super::pose::direction_covariance(&rot, &d))
    }

    /// Where the pivot would be (camera frame, mm) had the observations
    /// been `track`'s (the same observations in the same order, as another
    /// calibration reads them): one Gauss–Newton step from this fit, first order. `None`
    /// when they are not the fit's observations or leave the camera's front.
    pub fn pivot_if(&self, track: &Track<'_>) -> Option<Point3<f64>> {
        self.pose_if(track)
            .map(|p| p.transform_point(track.pivot_in_body))
    }

    /// The body's pose at the reference instant had the observations been
    /// `track`'s (as [`Self::pivot_if`]).
    pub fn pose_if(&self, track: &Track<'_>) -> Option<Isometry3<f64>> {
        let mut about = [0.0; N];
        about[6..].copy_from_slice(self.rate_rad_s.as_slice());
        let r = residuals(&self.cam_from_body, &about, track)?;
        if r.len() != self.residuals.len() {
            return None;
        }
        let change = r - &self.residuals;
        let step: DVector<f64> = -(self.jacobian.transpose() * change);
        let step = SMatrix::<f64, N, 1>::from_iterator(step.iter().copied());
        let dp = self.param_covariance * step;
        Some(perturbed(&self.cam_from_body, &dp.as_slice()[..6]))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Unit, Vector2};

    const FACE: FaceInBody = FaceInBody {
        point: Point3::new(0.0, 0.0, 0.0),
        normal: Unit::new_unchecked(Vector3::new(0.0, 0.0, 1.0)),
    };

    fn track_of<'a>(pixels: &'a [TimedPixel], ranges: &'a [TimedRange]) -> Track<'a> {
        Track {
            pixels,
            ranges,
            face: &FACE,
            pivot_in_body: &PIVOT,
            rate_sigma_rad_s: 0.5,
        }
    }

    /// The pivot (a torch's tip) in the body frame.
    const PIVOT: Point3<f64> = Point3::new(0.0, 125.0, -60.0);

    fn truth() -> Isometry3<f64> {
        Isometry3::from_parts(
            Translation3::new(30.0, -20.0, 1200.0),
            UnitQuaternion::from_euler_angles(3.0_f64.to_radians(), 170.0_f64.to_radians(), 0.1),
        )
    }

    /// Frames every 40 ms for 0.8 s before the reference instant of a body
    /// turning at `rate` about `PIVOT`, with a range every 100 ms.
    fn track(
        rate: &Vector3<f64>,
        noise: &mut impl FnMut() -> f64,
    ) -> (Vec<TimedPixel>, Vec<TimedRange>) {
        let corners = [(-52.0, -28.0), (52.0, -28.0), (52.0, 28.0), (-52.0, 28.0)];
        let origin = Point3::new(85.0, 35.0, 5.0);
        let sigma = 0.3 / 1600.0;
        let (mut pixels, mut ranges) = (Vec::new(), Vec::new());
        for k in 0..20u32 {
            let dt_s = -0.04 * f64::from(k);
            let pose = pose_at(&truth(), &PIVOT, rate, dt_s);
            for (i, (x, y)) in corners.iter().enumerate() {
                let point_in_body = Point3::new(*x, *y, 0.0);
                let p = pose.transform_point(&point_in_body);
                pixels.push(TimedPixel {
                    obs: PixelObservation {
                        point_in_body,
                        normalized: Vector2::new(p.x / p.z, p.y / p.z)
                            + Vector2::new(noise(), noise()) * sigma,
                        sigma,
                    },
                    dt_s,
                });
                if k % 2 == 0 && (k / 2 % 4) as usize == i {
                    ranges.push(TimedRange {
                        obs: RangeObservation {
                            beam_origin_in_cam: origin,
                            beam_dir_in_cam: Unit::new_normalize(p - origin),
                            range_mm: (p - origin).norm() + noise() * 0.5,
                            sigma_mm: 0.5,
                        },
                        dt_s,
                    });
                }
            }
        }
        (pixels, ranges)
    }

    /// Uniform noise of unit variance (xorshift from `seed`).
    fn unit_noise(seed: u64) -> impl FnMut() -> f64 {
        let mut s = seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) | 1;
        move || {
            s ^= s << 13;
            s ^= s >> 7;
            s ^= s << 17;
            ((s >> 11) as f64 / (1u64 << 53) as f64 - 0.5) * 3.46
        }
    }

    #[test]
    fn a_turning_body_gives_its_pivot_and_rate() {
        let rate = Vector3::new(0.03, -0.04, 0.05);
        let (pixels, ranges) = track(&rate, &mut || 0.0);
        let start = perturbed(&truth(), &[0.01, -0.01, 0.01, 3.0, -2.0, 8.0]);
        let fit = fit_pivoting(&start, &Vector3::zeros(), &track_of(&pixels, &ranges)).unwrap();
        let want = truth().transform_point(&PIVOT);
        assert!((fit.pivot_in_cam - want).norm() < 1e-4, "{fit:?}");
        // The rate's prior (0.5 rad/s about zero) pulls it by a hair.
        assert!(
            (fit.rate_rad_s - rate).norm() < 1e-3,
            "{:?}",
            fit.rate_rad_s
        );
        // Exact observations: the prior's pull is the only residual left.
        assert!(fit.whitened_rms < 0.05, "{}", fit.whitened_rms);
    }

    #[test]
    fn the_first_order_shift_matches_a_refit() {
        let rate = Vector3::new(0.02, 0.03, -0.01);
        let (pixels, ranges) = track(&rate, &mut unit_noise(7));
        let fit = fit_pivoting(&truth(), &rate, &track_of(&pixels, &ranges)).unwrap();
        // Every range 0.4 mm longer (a range offset's error).
        let longer: Vec<TimedRange> = ranges
            .iter()
            .map(|t| {
                let mut t = *t;
                t.obs.range_mm += 0.4;
                t
            })
            .collect();
        let refit = fit_pivoting(&fit.cam_from_body, &rate, &track_of(&pixels, &longer)).unwrap();
        let first_order = fit.pivot_if(&track_of(&pixels, &longer)).unwrap();
        let moved = (refit.pivot_in_cam - fit.pivot_in_cam).norm();
        assert!(moved > 0.1, "the offset moves the pivot: {moved}");
        assert!((first_order - refit.pivot_in_cam).norm() < 0.01 * moved);
    }

    #[test]
    fn the_covariance_predicts_the_pivot_error() {
        let rate = Vector3::new(0.03, -0.02, 0.04);
        let mut total = 0.0;
        for seed in 1..=30u64 {
            let (pixels, ranges) = track(&rate, &mut unit_noise(seed));
            let fit = fit_pivoting(&truth(), &rate, &track_of(&pixels, &ranges)).unwrap();
            let e = fit.pivot_in_cam - truth().transform_point(&PIVOT);
            total += e.dot(&(fit.pivot_covariance.try_inverse().unwrap() * e));
        }
        // NEES of a 3D point: 3 on average (30 draws: well within 2…4.2).
        let nees = total / 30.0;
        assert!((2.0..4.2).contains(&nees), "NEES {nees}");
    }

    #[test]
    fn too_few_observations_are_refused() {
        let (pixels, _) = track(&Vector3::zeros(), &mut || 0.0);
        assert!(matches!(
            fit_pivoting(&truth(), &Vector3::zeros(), &track_of(&pixels[..4], &[])),
            Err(GeometryError::TooFewPoints { .. })
        ));
    }
}
