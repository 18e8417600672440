//! The evidence of one rest of the torch, for Scheme III: every fiducial
//! and tag corner pixel seen since the torch came to rest (their means),
//! and every laser fix made since. The YLGS estimate is one pose fit of all
//! of it, each range used once and each pixel's noise averaged honestly, so
//! its covariance is that of the evidence, not of a filter that would count
//! one range again on every frame.
//!
//! The batch starts over when the torch moves: a pixel leaves its mean by
//! more than [`DRIFT_PX`], or a new range disagrees with the pose of the
//! batch (a move along the camera's axis, which pixels barely show).

use std::time::Duration;

use nalgebra::{Point2, Vector2};

use super::uncertainty::{BodyPoint, Sighting};
use super::ylgs::FiducialFix;

/// A pixel this far from its mean since the rest began: the torch moved.
pub const DRIFT_PX: f64 = 1.5;
/// When it moved, the fixes of this last moment are kept (the hand turns
/// the torch slowly about its tip while it welds).
pub const KEEP_ON_DRIFT: Duration = Duration::from_millis(400);
/// The newest fixes kept (a few cycles over every fiducial).
pub const MAX_FIXES: usize = 12;
/// A mean pixel's σ is at least this share of one frame's: pixel errors
/// are not all independent from frame to frame (blur, a tag's print, the
/// tremor), so a mean is trusted at most four times more than a frame.
pub const MEAN_SIGMA_FLOOR: f64 = 0.25;

/// One body point's pixels since the rest began.
#[derive(Debug, Clone, PartialEq)]
struct Mean {
    point: BodyPoint,
    sum: Vector2<f64>,
    n: u32,
    sigma_px: f64,
}

impl Mean {
    fn mean(&self) -> Point2<f64> {
        Point2::from(self.sum / f64::from(self.n.max(1)))
    }
}

/// The evidence since the torch came to rest.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct RestBatch {
    means: Vec<Mean>,
    fixes: Vec<FiducialFix>,
}

impl RestBatch {
    /// Forgets everything (the torch moved or left the view).
    pub fn clear(&mut self) {
        self.means.clear();
        self.fixes.clear();
    }

    /// Adds one frame's sightings. When one of them has left its mean by
    /// more than [`DRIFT_PX`] the torch moved: the batch starts over from
    /// this frame, and `true` is returned.
    pub fn observe(&mut self, seen: &[Sighting], now: Duration) -> bool {
        let moved = seen.iter().any(|(point, px, _)| {
            self.means
                .iter()
                .find(|m| m.point == *point)
                .is_some_and(|m| (m.mean() - px).norm() > DRIFT_PX)
        });
        if moved {
            self.means.clear();
            self.fixes.retain(|f| f.at + KEEP_ON_DRIFT >= now);
        }
        for (point, px, sigma_px) in seen {
            match self.means.iter_mut().find(|m| m.point == *point) {
                Some(m) => {
                    m.sum += px.coords;
                    m.n += 1;
                }
                None => self.means.push(Mean {
                    point: *point,
                    sum: px.coords,
                    n: 1,
                    sigma_px: *sigma_px,
                }),
            }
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
    /// disagreed with the rest of the batch: the torch moved).
    pub fn restart_with(&mut self, seen: &[Sighting], fix: FiducialFix) {
        self.clear();
        self.observe(seen, fix.at);
        self.add_fix(fix);
    }

    /// The fixes since the rest began, oldest first.
    pub fn fixes(&self) -> &[FiducialFix] {
        &self.fixes
    }

    /// Each body point's mean pixel with the σ of a mean of its frames
    /// (no less than [`MEAN_SIGMA_FLOOR`] of a frame's).
    pub fn sightings(&self) -> Vec<Sighting> {
        self.means
            .iter()
            .map(|m| {
                let sigma = m.sigma_px / f64::from(m.n.max(1)).sqrt();
                (m.point, m.mean(), sigma.max(m.sigma_px * MEAN_SIGMA_FLOOR))
            })
            .collect()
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
    fn pixels_are_averaged_until_the_torch_moves() {
        let mut b = RestBatch::default();
        for k in 0..4 {
            let jitter = if k % 2 == 0 { 0.3 } else { -0.3 };
            assert!(!b.observe(&seen(jitter), Duration::ZERO));
        }
        let s = b.sightings();
        assert_eq!(s.len(), 2);
        assert!((s[0].1.x - 100.0).abs() < 1e-9, "{s:?}");
        // Four frames: the σ of their mean is half a frame's.
        assert!((s[0].2 - 0.1).abs() < 1e-12);
        // Two pixels off the mean: moved, the batch starts over.
        assert!(b.observe(&seen(2.0), Duration::ZERO));
        let s = b.sightings();
        assert!((s[0].1.x - 102.0).abs() < 1e-9 && (s[0].2 - 0.2).abs() < 1e-12);
    }
}
