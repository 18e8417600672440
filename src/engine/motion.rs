//! Whether the torch rests, from the camera's pose track: the largest
//! displacement of the fiducials' pixels between frames (the one under the
//! laser spot left out: its centroid is held), scaled to a 30 fps frame.
//! Calm for two frames is rest (from the first of them); a step above the
//! leave threshold ends it (hysteresis), and a fast step says the torch is
//! moving fast. A few frames without the torch hold the state.

use std::time::Duration;

use nalgebra::Point2;

/// Below this per-frame displacement (px at 30 fps) a frame is calm.
const CALM_PX: f64 = 1.0;
/// Calm frames in a row before the torch rests.
const CALM_FRAMES: u32 = 2;
/// Above this per-frame displacement (px at 30 fps) the rest ends.
const LEAVE_PX: f64 = 2.0;
/// Above this per-frame displacement (px at 30 fps) the torch moves fast.
const FAST_PX: f64 = 8.0;
/// Frames without the torch that hold the state before it is forgotten.
const HOLD_FRAMES: u32 = 3;
/// The frame period displacements are scaled to.
const REFERENCE_PERIOD: Duration = Duration::from_micros(33_333);

/// The torch's motion after one frame.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Motion {
    /// The torch rests.
    pub still: bool,
    /// Since when it rests, station clock.
    pub rest_since: Option<Duration>,
    /// It came to rest on this frame.
    pub rest_began: bool,
    /// It moved fast on this frame.
    pub fast: bool,
    /// Its largest fiducial displacement on this frame, px at 30 fps.
    pub speed_px: Option<f64>,
}

/// The detector's state.
#[derive(Debug, Clone, Default)]
pub struct RestDetector {
    last: Option<(Duration, Vec<Point2<f64>>)>,
    calm: u32,
    calm_since: Option<Duration>,
    missing: u32,
    motion: Motion,
}

impl RestDetector {
    /// Forgets the track.
    pub fn reset(&mut self) {
        *self = Self::default();
    }

    /// The motion as of the last frame.
    pub fn motion(&self) -> Motion {
        self.motion
    }

    /// One frame at `at`: the fiducials' pixels (frame order) when the
    /// torch is seen, and the one to leave out (under the spot).
    pub fn observe(
        &mut self,
        at: Duration,
        targets: Option<&[Point2<f64>]>,
        skip: Option<usize>,
    ) -> Motion {
        self.motion.rest_began = false;
        self.motion.fast = false;
        self.motion.speed_px = None;
        let Some(now) = targets else {
            self.missing += 1;
            if self.missing > HOLD_FRAMES {
                self.reset();
            }
            return self.motion;
        };
        self.missing = 0;
        let speed = self.last.as_ref().and_then(|(t0, before)| {
            let dt = at.checked_sub(*t0).filter(|d| !d.is_zero())?;
            (before.len() == now.len()).then_some(())?;
            let step = now
                .iter()
                .zip(before)
                .enumerate()
                .filter(|(k, _)| Some(*k) != skip)
                .map(|(_, (a, b))| (a - b).norm())
                .fold(0.0, f64::max);
            Some(step * REFERENCE_PERIOD.as_secs_f64() / dt.as_secs_f64())
        });
        let prev_at = self.last.as_ref().map(|l| l.0);
        self.last = Some((at, now.to_vec()));
        let Some(speed) = speed else {
            return self.motion;
        };
        self.motion.speed_px = Some(speed);
        self.motion.fast = speed > FAST_PX;
        if speed < CALM_PX {
            if self.calm == 0 {
                self.calm_since = prev_at.or(Some(at));
            }
            self.calm += 1;
        } else {
            self.calm = 0;
        }
        if self.motion.still && speed > LEAVE_PX {
            self.motion.still = false;
            self.motion.rest_since = None;
        } else if !self.motion.still && self.calm >= CALM_FRAMES {
            self.motion.still = true;
            self.motion.rest_since = self.calm_since;
            self.motion.rest_began = true;
        }
        self.motion
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn at(ms: u64) -> Duration {
        Duration::from_millis(ms)
    }

    fn pts(x: f64) -> Vec<Point2<f64>> {
        vec![Point2::new(x, 0.0), Point2::new(x + 50.0, 0.0)]
    }

    #[test]
    fn rest_starts_after_two_calm_frames_and_ends_on_a_step() {
        let mut d = RestDetector::default();
        let mut x = 0.0;
        for k in 0..5 {
            x += 5.0;
            assert!(!d.observe(at(33 * k), Some(&pts(x)), None).still);
        }
        let m = d.observe(at(33 * 5), Some(&pts(x + 0.2)), None);
        assert!(!m.still);
        let m = d.observe(at(33 * 6), Some(&pts(x + 0.3)), None);
        assert!(m.still && m.rest_began);
        assert_eq!(m.rest_since, Some(at(33 * 4)));
        // Tremor and the held sticker under the spot do not end it.
        let mut moved = pts(x + 0.5);
        moved[1].x += 30.0;
        let m = d.observe(at(33 * 7), Some(&moved), Some(1));
        assert!(m.still && !m.rest_began);
        // Two frames without the torch hold it; more forget it.
        assert!(d.observe(at(33 * 8), None, None).still);
        assert!(d.observe(at(33 * 9), None, None).still);
        let m = d.observe(at(33 * 10), Some(&pts(x + 30.0)), None);
        assert!(!m.still && m.fast);
    }
}
