//! What one frame produced: each scheme's estimate, the markers seen, the
//! galvo loop's state and the laser measurement the filter took (the
//! pipeline writes it, the statistics and the engine read it).

use std::time::Duration;

use nalgebra::{Matrix3, Point2, Point3, Vector3};

use super::arc::ArcEdge;
use super::motion::Motion;
use super::ylgs::{FiducialFix, FixTiming, LoopState};
use crate::kinds::Scheme;
use crate::vision::aruco::ArucoMarker;

/// The laser (YLGS) measurement a frame's filter took.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LaserMeasurement {
    /// Fixes (ranged fiducials) in it.
    pub fixes: usize,
    /// Every fiducial ranged (a full cycle).
    pub complete: bool,
    /// The newest fix's last reading, station clock: the estimate counts
    /// for a rest once it holds a fix made since the rest began.
    pub newest_fix_at: Duration,
}

/// One scheme's tip estimate.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Estimate {
    /// The scheme that made it.
    pub scheme: Scheme,
    /// The filtered nozzle tip, camera frame, mm.
    pub tip_in_cam: Point3<f64>,
    /// Its covariance, camera frame, mm².
    pub covariance: Matrix3<f64>,
    /// The filtered nozzle axis (unit, from the body to the tip), camera
    /// frame: the torch's attitude.
    pub axis_in_cam: Vector3<f64>,
    /// Its covariance (components of the unit vector), camera frame.
    pub axis_covariance: Matrix3<f64>,
    /// Capture time of the frame it follows, station clock (zero outside a frame).
    pub at: std::time::Duration,
}

impl Estimate {
    /// The torch's attitude this estimate gives on the plate at
    /// `cam_from_plate` (work angle, lean, standoff, each with its σ).
    pub fn attitude_on(
        &self,
        cam_from_plate: &nalgebra::Isometry3<f64>,
    ) -> crate::geometry::attitude::Attitude {
        use crate::geometry::attitude::{attitude, in_plate};
        let (axis, axis_cov, tip, tip_cov) = in_plate(
            &cam_from_plate.inverse(),
            &self.axis_in_cam,
            &self.axis_covariance,
            &self.tip_in_cam,
            &self.covariance,
        );
        attitude(&axis, &axis_cov, &tip, &tip_cov)
    }
}

/// What one frame produced.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct FrameOutput {
    /// Sticker pixels in frame order, when all were seen.
    pub stickers: Option<Vec<Point2<f64>>>,
    /// The ArUco tags seen on this frame.
    pub tags: Vec<ArucoMarker>,
    /// The galvo loop's state after this frame.
    pub loop_state: LoopState,
    /// Fixes of a YLGS cycle finished on this frame.
    pub fixes: Option<Vec<FiducialFix>>,
    /// Each scheme's filtered estimate after this frame.
    pub filtered: Vec<Estimate>,
    /// Schemes whose filter took a measurement on this frame.
    pub updated: Vec<Scheme>,
    /// An arc edge found on this frame (struck or stopped).
    pub arc: ArcEdge,
    /// Whether the arc burns on this frame.
    pub arc_on: bool,
    /// Stage timings, ms.
    pub timings: Vec<(&'static str, f64)>,
    /// Where the time of a fix made on this frame went.
    pub fix_timing: Option<FixTiming>,
    /// The laser (YLGS) measurement the filter took on this frame.
    pub laser: Option<LaserMeasurement>,
    /// The torch's motion from the camera's pose track.
    pub motion: Motion,
    /// The torch was seen (its stickers matched or an ArUco pose found).
    pub torch_in_view: bool,
    /// The laser cycle in progress was restarted on this frame (the torch
    /// moved: its fixes no longer belong to one pose).
    pub cycle_restarted: bool,
}

impl FrameOutput {
    /// A frame that produced nothing.
    pub fn empty() -> Self {
        Self::default()
    }
}
