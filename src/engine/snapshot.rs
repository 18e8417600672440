//! What the engine publishes: a small per-frame [`Snapshot`] and the
//! station's [`StationFacts`] that change rarely, shared behind an `Arc`
//! from one snapshot to the next until one of them changes.

use std::sync::Arc;
use std::time::{Duration, SystemTime};

use nalgebra::{Matrix2, Point2, Point3};

use super::alarms::Alarm;
use super::book::{HoleMapState, HoleUnderTip};
use super::health::{DeviceRole, DeviceStatus};
use super::pipeline::{Estimate, Scheme};
use super::stats::{FlowSummary, LoopSummary};
use super::verify::VerificationStatus;
use super::ylgs::LoopState;
use crate::calibration::guided::GuidedStatus;
use crate::calibration::set::CalibrationStatus;
use crate::devices::{Frame, GalvoState, RangeReading};
use crate::geometry::attitude::Attitude;
use crate::layout::procedure::Procedure;
use crate::record::RecordingStatus;
use crate::record::play::ReplayStatus;
use crate::vision::aruco::ArucoMarker;

/// What the engine publishes after each frame, and as a heartbeat at
/// least every 100 ms when no frame comes.
#[derive(Debug, Clone)]
pub struct Snapshot {
    /// +1 per published snapshot (a heartbeat), wrapping.
    pub seq: u64,
    /// Station time of this snapshot: the frame's timestamp, or when no
    /// frame came, the last one's plus the wall time since.
    pub clock: Duration,
    /// What changes rarely: the same `Arc` as the previous snapshot's
    /// until one of them changes.
    pub facts: Arc<StationFacts>,
    /// The alarms listed now: the same `Arc` as the previous snapshot's
    /// until one is raised, cleared or acknowledged.
    pub alarms: Arc<[Alarm]>,
    /// The camera's newest frame, how fresh it is, and the frame rate.
    pub camera: CameraView,
    /// The other devices' newest readings.
    pub readings: Readings,
    /// Time the engine spent on this frame.
    pub timing: FrameTiming,
    /// Transient problems of this frame (a refused aim), one line each.
    pub notes: Vec<String>,
    /// The tip in force and what the camera and the loop saw.
    pub tracking: Tracking,
    /// The hole under the tip now.
    pub candidate: Option<HoleUnderTip>,
    /// The layout's hole map and the welds recorded.
    pub work: WorkProgress,
    /// The recording, the window's replay and the guided capture, each
    /// while one runs.
    pub session: Session,
}

/// The station's facts that change rarely (a restart, a Save, a device
/// lost or back, a scheme chosen, a verification recorded): the engine
/// builds a new one only when one of them changed.
#[derive(Debug, Clone, PartialEq)]
pub struct StationFacts {
    /// The station file's name.
    pub station_name: String,
    /// The spot detector in use ("YOLO (laser-spot.onnx)").
    pub spot_detector: String,
    /// The scheme in force.
    pub scheme: Scheme,
    /// Each role's device and typed state.
    pub devices: Vec<DeviceStatus>,
    /// The calibrations in force (the engine's, current after a Save).
    pub calibration: CalibrationStatus,
    /// The weld procedure in force (`calib/procedure.toml`), if one.
    pub procedure: Option<Arc<Procedure>>,
    /// The journal's last verification (`ylgs calibrate verify`) and how
    /// long a PASS holds.
    pub verification: VerificationStatus,
}

/// The camera's newest frame, and the frames as they came.
#[derive(Debug, Clone, Default)]
pub struct CameraView {
    /// The newest frame, if any came; see `fresh`.
    pub frame: Option<Frame>,
    /// The frame arrived for this snapshot (false: it is stale).
    pub fresh: bool,
    /// When the newest frame arrived (wall clock).
    pub received: Option<SystemTime>,
    /// Frames per second over the last second.
    pub fps: f64,
    /// The camera's frames: taken, dropped, and their latency.
    pub flow: FlowSummary,
}

/// The galvo's and the rangefinder's newest readings.
#[derive(Debug, Clone, Copy, Default)]
pub struct Readings {
    /// The rangefinder's newest reading.
    pub range: Option<RangeReading>,
    /// The galvo's newest state.
    pub galvo: Option<GalvoState>,
}

/// The engine's time on the newest frame.
#[derive(Debug, Clone, Default)]
pub struct FrameTiming {
    /// Time the engine spent on this frame, ms.
    pub frame_ms: f64,
    /// Per-stage times of this frame, ms.
    pub stages: Vec<(&'static str, f64)>,
}

/// The tip in force and what the camera and the closed loop saw.
#[derive(Debug, Clone, Default)]
pub struct Tracking {
    /// The tip in force: the active scheme's filtered estimate, or when it
    /// was not updated on this frame the freshest of fused, ArUco, colour
    /// (its `scheme` says which).
    pub tip: Option<TipView>,
    /// Sticker pixels in frame order, when all were seen.
    pub stickers: Option<Vec<Point2<f64>>>,
    /// ArUco tags seen.
    pub tags: Vec<ArucoMarker>,
    /// The closed loop's state.
    pub loop_state: LoopState,
    /// The arc burns.
    pub arc_on: bool,
    /// How the laser loop serves the job so far.
    pub loop_stats: LoopSummary,
}

/// The tip in force, camera frame, and where it is on the plate and in
/// the image.
///
/// The plate position, the attitude and the pixels are computed once on
/// the engine thread, with the calibration in force for this frame (the
/// plate's pose, the camera model): the snapshot does not carry the
/// calibration set, so they are not derivable from another of its fields,
/// and no reader (the window at 60 Hz, the plant link, `ylgs run`)
/// projects the tip again.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TipView {
    /// The estimate, camera frame.
    pub estimate: Estimate,
    /// The tip in the plate frame, mm (z: standoff from the plate).
    pub in_plate: Point3<f64>,
    /// The torch's attitude on the plate: work angle, lean and standoff,
    /// each with its σ.
    pub attitude: Attitude,
    /// The tip seen in the image, and its 1σ pixel covariance.
    pub pixel: Option<(Point2<f64>, Matrix2<f64>)>,
    /// A point up the nozzle's axis from the tip, in the image (the live
    /// view draws the axis from the tip to it).
    pub nozzle_pixel: Option<Point2<f64>>,
}

/// The layout's hole map and the welds recorded.
#[derive(Debug, Clone, Default)]
pub struct WorkProgress {
    /// The layout and each hole's state, for the hole map.
    pub holes: Option<HoleMapState>,
    /// Welds recorded (this layout, journal included): a hole welded
    /// twice counts twice, unlike the hole map's welded holes.
    pub welds: usize,
    /// The hole of the last weld recorded, by id (the journal's last
    /// record at start, whatever its layout).
    pub last_welded: Option<String>,
    /// Whether the last weld recorded was within the weld procedure (none:
    /// no weld yet, or it was not judged).
    pub last_weld_within_procedure: Option<bool>,
}

/// What runs beside the station, each while it runs.
#[derive(Debug, Clone, Default)]
pub struct Session {
    /// The recording being written, if any: its file, messages and drops.
    pub recording: Option<RecordingStatus>,
    /// This engine replays a recording in the window: where it stands.
    pub replay: Option<ReplayStatus>,
    /// The guided camera capture in progress, if one: its views with their
    /// errors, coverage, uncertainty map and the next target.
    pub guided: Option<Arc<GuidedStatus>>,
}

impl Snapshot {
    /// The state of one role.
    pub fn device(&self, role: DeviceRole) -> Option<&DeviceStatus> {
        self.facts.devices.iter().find(|d| d.role == role)
    }

    /// The estimate of the tip in force, camera frame.
    pub fn tip(&self) -> Option<&Estimate> {
        self.tracking.tip.as_ref().map(|t| &t.estimate)
    }

    /// The tip in force in the plate frame, mm (z: standoff from the plate).
    pub fn tip_in_plate(&self) -> Option<Point3<f64>> {
        self.tracking.tip.map(|t| t.in_plate)
    }

    /// The torch's attitude on the plate from the tip in force.
    pub fn attitude(&self) -> Option<Attitude> {
        self.tracking.tip.map(|t| t.attitude)
    }

    /// The tip's 1σ radius, mm (√trace of its covariance).
    pub fn sigma_mm(&self) -> Option<f64> {
        self.tip()
            .map(|t| crate::geometry::metrics::sigma_radius(&t.covariance))
    }

    /// The hole under the tip now, by id.
    pub fn candidate_hole(&self) -> Option<&str> {
        self.candidate.as_ref().map(|c| c.id.as_str())
    }

    /// Holes in the layout (0 without one).
    pub fn total_holes(&self) -> usize {
        self.work.holes.as_ref().map_or(0, |h| h.layout.holes.len())
    }
}
