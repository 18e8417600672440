//! The evidence of one rest of the torch, for Scheme III: every frame's
//! fiducial and tag corner pixels since the tip came to rest, each at its
//! own instant, and every laser fix made since. The YLGS estimate is one
//! fit of all of it as a torch turning about its resting tip
//! (`geometry::pivoting`): the hand turns the torch while it welds, the
//! tip stays on the weld. Each range is used once and each frame's pixels
//! count for what they are, so the estimate's covariance is that of the
//! evidence, not of a filter that would count one range again per frame.
//!
//! The batch starts over when the tip moves: a frame's pixels leave the
//! track's prediction by more than [`DRIFT_PX`], or a new range disagrees
//! with the track (a move along the camera's axis, which pixels barely
//! show); and when the arc strikes (the pipeline says so).

use std::collections::VecDeque;
use std::time::Duration;

use nalgebra::{Isometry3, Point2, Vector2, Vector3};

use super::uncertainty::{BodyPoint, CalibratedModel, Sighting, range_observation};
use super::ylgs::FiducialFix;
use crate::geometry::pivoting::{PivotingFit, TimedPixel, TimedRange, Track, fit_pivoting};
use crate::geometry::pose::{FaceInBody, PixelObservation};

/// A frame's pixels this far from where the track puts them (their
/// median): the tip moved (about 2 mm at 1.2 m; the hand's tremor moves
/// it by half a millimetre within a tenth of a second, and that is noise).
pub const DRIFT_PX: f64 = 3.0;
/// Before the first fit of a rest, a pixel this far from where the rest's
/// first frame saw it: the torch moved (the hand turns the torch by a few
/// pixels a second about its resting tip).
pub const UNFITTED_DRIFT_PX: f64 = 3.0;
/// The newest frames kept (about a second at the camera's rate).
pub const MAX_FRAMES: usize = 30;
/// The newest fixes kept (a few cycles over every fiducial).
pub const MAX_FIXES: usize = 24;
/// How fast a hand turns the torch about its resting tip, 1σ, rad/s (the
/// prior of the turn rate, which a rest of a frame or two does not show):
/// a welder's wrist turns a few degrees a second; 0.2 rad/s is 11°/s.
pub const TURN_RATE_SIGMA_RAD_S: f64 = 0.2;
/// A rest's pixels are trusted as this many frames at most: pixel errors
/// are not all independent from frame to frame (blur, a tag's print, the
/// tremor), so a rest is trusted at most four times more than a frame in σ.
pub const FRAMES_TRUSTED: f64 = 16.0;

/// The evidence since the torch came to rest.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct RestBatch {
    frames: VecDeque<(Duration, Vec<Sighting>)>,
    fixes: Vec<FiducialFix>,
}

impl RestBatch {
    /// Forgets everything (the torch moved or left the view).
    pub fn clear(&mut self) {
        self.frames.clear();
        self.fixes.clear();
    }

    /// Adds one frame's sightings (the oldest frame goes beyond
    /// [`MAX_FRAMES`]). Before the rest has a fit, a pixel more than
    /// [`UNFITTED_DRIFT_PX`] from the first frame's means the torch moved:
    /// the batch starts over from this frame, and `true` is returned.
    pub fn observe(&mut self, seen: &[Sighting], now: Duration, fitted: bool) -> bool {
        let moved = !fitted
            && self.frames.front().is_some_and(|(_, first)| {
                seen.iter().any(|(point, px, _)| {
                    first
                        .iter()
                        .find(|s| s.0 == *point)
                        .is_some_and(|s| (s.1 - px).norm() > UNFITTED_DRIFT_PX)
                })
            });
        if moved {
            self.clear();
        }
        self.frames.push_back((now, seen.to_vec()));
        if self.frames.len() > MAX_FRAMES {
            self.frames.pop_front();
        }
        moved
    }

    /// Adds a fix (the oldest goes beyond [`MAX_FIXES`]).
    pub fn add_fix(&mut self, fix: FiducialFix) {
        self.fixes.push(fix);
        if self.fixes.len() > MAX_FIXES {
            self.fixes.remove(0);
        }
    }

    /// Starts over with one frame's sightings and one fix (the fix
    /// disagreed with the rest of the batch: the tip moved).
    pub fn restart_with(&mut self, seen: &[Sighting], now: Duration, fix: FiducialFix) {
        self.clear();
        self.frames.push_back((now, seen.to_vec()));
        self.add_fix(fix);
    }

    /// The fixes since the rest began, oldest first.
    pub fn fixes(&self) -> &[FiducialFix] {
        &self.fixes
    }

    /// How many frames the rest holds.
    pub fn frame_count(&self) -> usize {
        self.frames.len()
    }

    /// The rest's evidence as the pivoting fit takes it, times from `now`.
    pub fn evidence(&self, model: &CalibratedModel, now: Duration) -> Option<RestEvidence> {
        let scale = (self.frames.len() as f64 / FRAMES_TRUSTED).max(1.0).sqrt();
        let mut sightings = Vec::new();
        let mut normalized = Vec::new();
        let mut pixels = Vec::new();
        for (at, seen) in &self.frames {
            let dt_s = signed_s(*at, now);
            for s in seen {
                normalized.push(model.camera.undistort_normalized(&s.1).ok()?);
                sightings.push((s.0, s.2 * scale, dt_s));
                pixels.push(s.1);
            }
        }
        let fixes = self
            .fixes
            .iter()
            .map(|f| (*f, signed_s(f.at, now)))
            .collect();
        Some(RestEvidence {
            sightings,
            normalized,
            fixes,
            camera: model.camera,
            pixels,
        })
    }
}

/// `at − now` in seconds, negative for an instant before `now`.
pub fn signed_s(at: Duration, now: Duration) -> f64 {
    at.as_secs_f64() - now.as_secs_f64()
}

/// A rest's evidence, times from the instant of the estimate, with the
/// pixels' normalized points under the calibrations in force (computed
/// once: most calibration errors leave them as they are).
#[derive(Debug, Clone, PartialEq)]
pub struct RestEvidence {
    /// Each pixel's body point, its σ (px, inflated for a long rest) and
    /// its time, s.
    sightings: Vec<(BodyPoint, f64, f64)>,
    /// The pixels, undistorted and normalized under `camera`.
    normalized: Vec<Vector2<f64>>,
    /// Each fix with its time, s.
    fixes: Vec<(FiducialFix, f64)>,
    /// The camera model `normalized` is under.
    camera: crate::geometry::CameraModel,
    /// The pixels themselves, for another camera model.
    pixels: Vec<Point2<f64>>,
}

impl RestEvidence {
    /// The observations under a model.
    fn observations(&self, model: &CalibratedModel) -> Option<(Vec<TimedPixel>, Vec<TimedRange>)> {
        let f = model.camera.fx;
        let same_camera = model.camera == self.camera;
        let mut pixels = Vec::with_capacity(self.sightings.len());
        for (k, (point, sigma_px, dt_s)) in self.sightings.iter().enumerate() {
            let point_in_body = point.in_body(model)?;
            let normalized = if same_camera {
                *self.normalized.get(k)?
            } else {
                model
                    .camera
                    .undistort_normalized(self.pixels.get(k)?)
                    .ok()?
            };
            pixels.push(TimedPixel {
                obs: PixelObservation {
                    point_in_body,
                    normalized,
                    sigma: sigma_px / f,
                },
                dt_s: *dt_s,
            });
        }
        let ranges = self
            .fixes
            .iter()
            .map(|(fix, dt_s)| {
                range_observation(model, fix).map(|obs| TimedRange { obs, dt_s: *dt_s })
            })
            .collect::<Option<Vec<_>>>()?;
        Some((pixels, ranges))
    }

    /// The pivoting fit under a model from a start pose and turn rate.
    pub fn fit(
        &self,
        model: &CalibratedModel,
        start: &Isometry3<f64>,
        rate: &Vector3<f64>,
        face: &FaceInBody,
    ) -> Option<PivotingFit> {
        let (pixels, ranges) = self.observations(model)?;
        fit_pivoting(start, rate, &track(model, &pixels, &ranges, face)).ok()
    }

    /// Where `fit`'s torch would be under another model (first order).
    pub fn pose_if(
        &self,
        fit: &PivotingFit,
        model: &CalibratedModel,
        face: &FaceInBody,
    ) -> Option<Isometry3<f64>> {
        let (pixels, ranges) = self.observations(model)?;
        fit.pose_if(&track(model, &pixels, &ranges, face))
    }
}

/// The observations as a track pivoting about the model's tip.
fn track<'a>(
    model: &'a CalibratedModel,
    pixels: &'a [TimedPixel],
    ranges: &'a [TimedRange],
    face: &'a FaceInBody,
) -> Track<'a> {
    Track {
        pixels,
        ranges,
        face,
        pivot_in_body: &model.tip,
        rate_sigma_rad_s: TURN_RATE_SIGMA_RAD_S,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn seen(dx: f64) -> Vec<Sighting> {
        vec![
            (BodyPoint::Fiducial(0), Point2::new(100.0 + dx, 50.0), 0.2),
            (BodyPoint::Fiducial(1), Point2::new(140.0 + dx, 52.0), 0.2),
        ]
    }

    #[test]
    fn frames_are_kept_until_the_torch_moves() {
        let mut b = RestBatch::default();
        for k in 0..4 {
            let jitter = if k % 2 == 0 { 0.3 } else { -0.3 };
            assert!(!b.observe(&seen(jitter), Duration::from_millis(40 * k), false));
        }
        assert_eq!(b.frame_count(), 4);
        // Four pixels off the first frame before any fit: moved, the
        // batch starts over from this frame.
        assert!(b.observe(&seen(4.0), Duration::from_millis(200), false));
        assert_eq!(b.frame_count(), 1);
        // Once fitted, the track (not the first frame) says what moved.
        assert!(!b.observe(&seen(9.0), Duration::from_millis(240), true));
        assert_eq!(b.frame_count(), 2);
        for k in 0..40 {
            b.observe(&seen(9.0), Duration::from_millis(280 + 40 * k), true);
        }
        assert_eq!(b.frame_count(), MAX_FRAMES);
    }
}
