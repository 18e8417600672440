//! A constant-velocity Kalman filter on the tip (camera frame, mm): the
//! state is the position and velocity, with white-acceleration process
//! noise and the full 3 × 3 covariance of each measurement, so that a
//! measurement precise in depth and loose across (or the reverse) keeps
//! that shape.
//!
//! Each measurement's covariance comes in two parts: a random part (pixel
//! and range noise, independent from one measurement to the next), which the
//! filter averages down, and a systematic part (what the calibrations'
//! uncertainty moves, the same on every frame), which no averaging removes.
//! The estimate's covariance is the filtered random part plus the latest
//! systematic part.

use std::time::Duration;

use nalgebra::{Matrix3, Matrix6, Point3, Vector3, Vector6};

/// A measurement's covariance, camera frame, mm².
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MeasurementCovariance {
    /// Noise independent between measurements (averages down).
    pub random: Matrix3<f64>,
    /// Error shared by every measurement (calibration), not averaged.
    pub systematic: Matrix3<f64>,
}

impl MeasurementCovariance {
    /// A measurement whose whole covariance is random.
    pub fn random(random: Matrix3<f64>) -> Self {
        Self {
            random,
            systematic: Matrix3::zeros(),
        }
    }

    /// Random and systematic together: the covariance of one measurement.
    pub fn total(&self) -> Matrix3<f64> {
        self.random + self.systematic
    }
}

/// The track: (position, velocity) and its covariance.
type Track = (Vector6<f64>, Matrix6<f64>);

/// The filter.
#[derive(Debug, Clone, PartialEq)]
pub struct TipFilter {
    state: Option<Track>,
    /// The systematic covariance of the latest accepted measurement, mm².
    systematic: Matrix3<f64>,
    last: Duration,
    /// Acceleration noise density, mm/s².
    pub accel_mm_s2: f64,
    /// Measurements whose innovation's Mahalanobis distance exceeds this
    /// are refused…
    pub gate_sigma: f64,
    /// …unless this many in a row are: then the track restarts from the
    /// newest (the first measurement may have been the outlier).
    pub restart_after: u32,
    refused: u32,
}

/// Velocity variance of a new track, (mm/s)².
const NEW_TRACK_VELOCITY_VAR: f64 = 1e4;

impl TipFilter {
    /// A filter with no track yet, acceleration noise density `accel_mm_s2` (mm/s²).
    pub fn new(accel_mm_s2: f64) -> Self {
        Self {
            state: None,
            systematic: Matrix3::zeros(),
            last: Duration::ZERO,
            accel_mm_s2,
            gate_sigma: 6.0,
            restart_after: 3,
            refused: 0,
        }
    }

    /// Forgets the track; the next measurement starts a new one.
    pub fn reset(&mut self) {
        self.state = None;
        self.refused = 0;
    }

    /// When the filter last took a measurement (station clock).
    pub fn last_update(&self) -> Duration {
        self.last
    }

    /// The estimate at the last update and its covariance (mm²): the
    /// filtered random part plus the systematic part.
    pub fn estimate(&self) -> Option<(Point3<f64>, Matrix3<f64>)> {
        let (x, p) = self.state.as_ref()?;
        let position = p.fixed_view::<3, 3>(0, 0).into_owned();
        Some((
            Point3::new(x[0], x[1], x[2]),
            symmetric(&(position + self.systematic)),
        ))
    }

    /// Folds in a measurement `z` taken at `t`; returns false when it was
    /// gated out.
    pub fn update(&mut self, t: Duration, z: &Point3<f64>, r: &MeasurementCovariance) -> bool {
        let Some((x, p)) = self.state.as_ref() else {
            self.start(t, z, r);
            return true;
        };
        let dt = t.saturating_sub(self.last).as_secs_f64();
        let mut f = Matrix6::identity();
        f.fixed_view_mut::<3, 3>(0, 3)
            .copy_from(&(Matrix3::identity() * dt));
        let q = self.accel_mm_s2 * self.accel_mm_s2;
        let mut qm = Matrix6::zeros();
        qm.fixed_view_mut::<3, 3>(0, 0)
            .copy_from(&(Matrix3::identity() * (q * dt.powi(4) / 4.0)));
        qm.fixed_view_mut::<3, 3>(0, 3)
            .copy_from(&(Matrix3::identity() * (q * dt.powi(3) / 2.0)));
        qm.fixed_view_mut::<3, 3>(3, 0)
            .copy_from(&(Matrix3::identity() * (q * dt.powi(3) / 2.0)));
        qm.fixed_view_mut::<3, 3>(3, 3)
            .copy_from(&(Matrix3::identity() * (q * dt * dt)));
        let xp = f * x;
        let pp = f * p * f.transpose() + qm;
        let innov = z.coords - xp.fixed_rows::<3>(0).into_owned();
        // The gate sees the whole covariance: a systematic shift between
        // calibrations is not an outlier.
        let s_gate = pp.fixed_view::<3, 3>(0, 0).into_owned() + r.random;
        let inside = nalgebra::Cholesky::new(s_gate)
            .is_some_and(|c| innov.dot(&c.solve(&innov)) <= self.gate_sigma.powi(2));
        if !inside {
            self.refused += 1;
            if self.refused >= self.restart_after {
                self.reset();
                self.start(t, z, r);
                return true;
            }
            return false;
        }
        let Some(s_inv) = s_gate.try_inverse() else {
            return false;
        };
        self.refused = 0;
        // H = [I 0]: the gain is P Hᵀ S⁻¹.
        let pht = pp.fixed_view::<6, 3>(0, 0).into_owned();
        let k = pht * s_inv;
        let x_new = xp + k * innov;
        let mut h = nalgebra::Matrix3x6::zeros();
        h.fixed_view_mut::<3, 3>(0, 0)
            .copy_from(&Matrix3::identity());
        let p_new = (Matrix6::identity() - k * h) * pp;
        self.state = Some((x_new, symmetric6(&p_new)));
        self.systematic = r.systematic;
        self.last = t;
        true
    }

    fn start(&mut self, t: Duration, z: &Point3<f64>, r: &MeasurementCovariance) {
        let mut p = Matrix6::zeros();
        p.fixed_view_mut::<3, 3>(0, 0).copy_from(&r.random);
        p.fixed_view_mut::<3, 3>(3, 3)
            .copy_from(&(Matrix3::identity() * NEW_TRACK_VELOCITY_VAR));
        let mut x = Vector6::zeros();
        x.fixed_rows_mut::<3>(0).copy_from(&z.coords);
        self.state = Some((x, p));
        self.systematic = r.systematic;
        self.last = t;
    }
}

/// One pose measurement for a scheme's filters: the tip (mm) and the
/// nozzle axis (its unit vector's components), each with its covariance,
/// camera frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PoseMeasurement {
    /// The tip, camera frame, mm.
    pub tip: Point3<f64>,
    /// Its covariance, mm².
    pub tip_cov: MeasurementCovariance,
    /// The nozzle axis (unit, body → tip), camera frame.
    pub axis: Vector3<f64>,
    /// Its covariance (components of the unit vector).
    pub axis_cov: MeasurementCovariance,
}

/// Acceleration noise density of the nozzle axis's components, 1/s²: the
/// tip's 400 mm/s² over the ~100 mm from the face to the tip, a turning
/// hand's angular acceleration in rad/s².
const AXIS_ACCEL_PER_S2: f64 = 4.0;

/// Added to the axis's random covariance (components², about 0.006° σ):
/// far below any measured one, only to keep it full rank.
const AXIS_COV_FLOOR: f64 = 1e-8;

/// A scheme's filters: the tip's and the nozzle axis's, fed together (the
/// axis takes what the tip's gate lets through).
#[derive(Debug, Clone, PartialEq)]
pub struct PoseFilter {
    tip: TipFilter,
    axis: TipFilter,
}

/// A filtered pose: the tip and the nozzle axis with their covariances
/// (filtered random part plus the latest systematic part), camera frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FilteredPose {
    /// The tip, mm.
    pub tip: Point3<f64>,
    /// Its covariance, mm².
    pub tip_cov: Matrix3<f64>,
    /// The nozzle axis, unit.
    pub axis: Vector3<f64>,
    /// Its covariance (components of the unit vector).
    pub axis_cov: Matrix3<f64>,
}

impl PoseFilter {
    /// Filters with no track yet; the tip's acceleration noise density
    /// `accel_mm_s2` (mm/s²).
    pub fn new(accel_mm_s2: f64) -> Self {
        let mut axis = TipFilter::new(AXIS_ACCEL_PER_S2);
        axis.gate_sigma = f64::INFINITY;
        Self {
            tip: TipFilter::new(accel_mm_s2),
            axis,
        }
    }

    /// Forgets both tracks.
    pub fn reset(&mut self) {
        self.tip.reset();
        self.axis.reset();
    }

    /// When the tip's filter last took a measurement (station clock).
    pub fn last_update(&self) -> Duration {
        self.tip.last_update()
    }

    /// Folds in a measurement taken at `t`; false when the tip's gate
    /// refused it (the axis is not fed then either).
    pub fn update(&mut self, t: Duration, m: &PoseMeasurement) -> bool {
        if !self.tip.update(t, &m.tip, &m.tip_cov) {
            return false;
        }
        // A unit vector's covariance has no part along itself: a floor
        // keeps the filter's innovation covariance invertible.
        let floor = Matrix3::identity() * AXIS_COV_FLOOR;
        let axis_cov = MeasurementCovariance {
            random: m.axis_cov.random + floor,
            systematic: m.axis_cov.systematic,
        };
        self.axis.update(t, &Point3::from(m.axis), &axis_cov);
        true
    }

    /// The filtered pose, when both filters hold a track.
    pub fn estimate(&self) -> Option<FilteredPose> {
        let (tip, tip_cov) = self.tip.estimate()?;
        let (axis, axis_cov) = self.axis.estimate()?;
        let norm = axis.coords.norm();
        if norm <= 0.0 {
            return None;
        }
        // The unit axis moves only across itself: the covariance of the
        // normalised vector is the tangent part, scaled.
        let axis = axis.coords / norm;
        let across = Matrix3::identity() - axis * axis.transpose();
        Some(FilteredPose {
            tip,
            tip_cov,
            axis,
            axis_cov: across * axis_cov * across / (norm * norm),
        })
    }
}

fn symmetric(m: &Matrix3<f64>) -> Matrix3<f64> {
    (m + m.transpose()) * 0.5
}

fn symmetric6(m: &Matrix6<f64>) -> Matrix6<f64> {
    (m + m.transpose()) * 0.5
}

/// The covariance of a point known to `sigma_mm` along each axis.
pub fn isotropic(sigma_mm: f64) -> Matrix3<f64> {
    Matrix3::from_diagonal(&Vector3::repeat(sigma_mm * sigma_mm))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn random(sigma: f64) -> MeasurementCovariance {
        MeasurementCovariance::random(isotropic(sigma))
    }

    #[test]
    fn a_still_tip_converges_to_the_mean_and_outliers_are_gated() {
        let mut f = TipFilter::new(50.0);
        let r = random(2.0);
        let truth = Point3::new(10.0, -20.0, 1200.0);
        for k in 0..60u32 {
            let wobble = if k % 2 == 0 { 1.5 } else { -1.5 };
            let z = Point3::new(truth.x + wobble, truth.y - wobble, truth.z + wobble);
            assert!(f.update(Duration::from_millis(33 * u64::from(k)), &z, &r));
        }
        let (est, cov) = f.estimate().unwrap();
        assert!((est - truth).norm() < 0.5, "{est:?}");
        assert!(cov[(0, 0)] < 4.0);
        let wild = Point3::new(truth.x + 80.0, truth.y, truth.z);
        assert!(!f.update(Duration::from_millis(33 * 61), &wild, &r));
        // A first measurement that was the outlier does not hold the track.
        let mut g = TipFilter::new(50.0);
        assert!(g.update(Duration::ZERO, &wild, &r));
        let mut accepted = 0;
        for k in 1..10u64 {
            if g.update(Duration::from_millis(33 * k), &truth, &r) {
                accepted += 1;
            }
        }
        assert!(accepted >= 6);
        assert!((g.estimate().unwrap().0 - truth).norm() < 1.0);
    }

    #[test]
    fn the_systematic_part_is_not_averaged_away_and_the_shape_is_kept() {
        let mut f = TipFilter::new(10.0);
        // Precise in depth (z), loose across, tilted 45° in x–z.
        let c = std::f64::consts::FRAC_1_SQRT_2;
        let rot = Matrix3::new(c, 0.0, -c, 0.0, 1.0, 0.0, c, 0.0, c);
        let random = rot * Matrix3::from_diagonal(&Vector3::new(4.0, 4.0, 0.04)) * rot.transpose();
        let r = MeasurementCovariance {
            random,
            systematic: isotropic(0.5),
        };
        let z = Point3::new(0.0, 0.0, 1000.0);
        for k in 0..100u64 {
            assert!(f.update(Duration::from_millis(33 * k), &z, &r));
        }
        let (_, cov) = f.estimate().unwrap();
        // The random part shrank far below one measurement's…
        let filtered = cov - isotropic(0.5);
        assert!(filtered.trace() < random.trace() / 5.0, "{filtered}");
        // …the systematic part stayed whole…
        assert!(cov.symmetric_eigenvalues().min() >= 0.25 - 1e-9);
        // …and the correlation between x and z survived.
        assert!(
            filtered[(0, 2)].abs() > 0.1 * filtered[(0, 0)],
            "{filtered}"
        );
    }
}
