//! The device tape: what each device call on the engine thread returned,
//! as the recorder writes it (`/camera/image`, `/camera/status`,
//! `/rangefinder`, `/galvo`) and as the replay devices give it back. The
//! recording wrappers forward every call to the real (or simulated) device
//! and hand its outcome to the recorder.

use std::time::Duration;

use serde::{Deserialize, Serialize};

use super::{Recorder, Topic};
use crate::devices::{
    Camera, DeviceError, Frame, Galvo, GalvoLimits, GalvoState, RangeReading, RangeStatus,
    Rangefinder,
};
use crate::geometry::GalvoCodes;

/// A [`DeviceError`] as recorded.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum ErrorRec {
    /// [`DeviceError::Disconnected`].
    Disconnected {
        /// The device's name.
        device: String,
    },
    /// [`DeviceError::Timeout`].
    Timeout {
        /// The device's name.
        device: String,
        /// How long the call waited, ns.
        timeout_ns: u64,
    },
    /// [`DeviceError::OutOfRange`].
    OutOfRange {
        /// The device's name.
        device: String,
        /// What was out of range.
        what: String,
        /// The value and its range.
        detail: String,
    },
    /// [`DeviceError::Failed`].
    Failed {
        /// The device's name.
        device: String,
        /// What went wrong.
        message: String,
    },
}

impl From<&DeviceError> for ErrorRec {
    fn from(e: &DeviceError) -> Self {
        match e {
            DeviceError::Disconnected { device } => Self::Disconnected {
                device: device.clone(),
            },
            DeviceError::Timeout { device, timeout } => Self::Timeout {
                device: device.clone(),
                timeout_ns: ns(*timeout),
            },
            DeviceError::OutOfRange {
                device,
                what,
                detail,
            } => Self::OutOfRange {
                device: device.clone(),
                what: (*what).to_owned(),
                detail: detail.clone(),
            },
            DeviceError::Failed { device, message } => Self::Failed {
                device: device.clone(),
                message: message.clone(),
            },
        }
    }
}

impl ErrorRec {
    /// The device error again (an out-of-range quantity the engine does not
    /// name is called a "value").
    pub fn to_error(&self) -> DeviceError {
        match self {
            Self::Disconnected { device } => DeviceError::Disconnected {
                device: device.clone(),
            },
            Self::Timeout { device, timeout_ns } => DeviceError::Timeout {
                device: device.clone(),
                timeout: Duration::from_nanos(*timeout_ns),
            },
            Self::OutOfRange {
                device,
                what,
                detail,
            } => DeviceError::OutOfRange {
                device: device.clone(),
                what: match what.as_str() {
                    "galvo angle" => "galvo angle",
                    "exposure" => "exposure",
                    "gain" => "gain",
                    _ => "value",
                },
                detail: detail.clone(),
            },
            Self::Failed { device, message } => DeviceError::Failed {
                device: device.clone(),
                message: message.clone(),
            },
        }
    }
}

/// A duration in whole nanoseconds (saturating).
pub fn ns(d: Duration) -> u64 {
    u64::try_from(d.as_nanos()).unwrap_or(u64::MAX)
}

/// A [`RangeReading`] as recorded.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ReadingRec {
    /// Raw distance, mm (`null` unless the status is `Ok`).
    pub distance_mm: Option<f64>,
    /// Signal strength, device units.
    pub strength: u16,
    /// `Ok`, `WeakSignal`, `Saturated`, `OutOfWindow`, `NoTarget`.
    pub status: StatusRec,
    /// Measurement time, station clock, ns.
    pub t_ns: u64,
}

/// [`RangeStatus`] as recorded.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum StatusRec {
    /// A valid distance.
    Ok,
    /// Too weak.
    WeakSignal,
    /// Saturated.
    Saturated,
    /// Outside the window.
    OutOfWindow,
    /// No return.
    NoTarget,
}

impl From<&RangeReading> for ReadingRec {
    fn from(r: &RangeReading) -> Self {
        Self {
            distance_mm: r.distance_mm,
            strength: r.strength,
            status: match r.status {
                RangeStatus::Ok => StatusRec::Ok,
                RangeStatus::WeakSignal => StatusRec::WeakSignal,
                RangeStatus::Saturated => StatusRec::Saturated,
                RangeStatus::OutOfWindow => StatusRec::OutOfWindow,
                RangeStatus::NoTarget => StatusRec::NoTarget,
            },
            t_ns: ns(r.timestamp),
        }
    }
}

impl ReadingRec {
    /// The reading again.
    pub fn to_reading(&self) -> RangeReading {
        RangeReading {
            distance_mm: self.distance_mm,
            strength: self.strength,
            status: match self.status {
                StatusRec::Ok => RangeStatus::Ok,
                StatusRec::WeakSignal => RangeStatus::WeakSignal,
                StatusRec::Saturated => RangeStatus::Saturated,
                StatusRec::OutOfWindow => RangeStatus::OutOfWindow,
                StatusRec::NoTarget => RangeStatus::NoTarget,
            },
            timestamp: Duration::from_nanos(self.t_ns),
        }
    }
}

/// One rangefinder call and what it returned (`/rangefinder`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "call", rename_all = "snake_case")]
pub enum RangeCall {
    /// [`Rangefinder::single_shot`].
    SingleShot {
        /// The reading or the error.
        result: Result<ReadingRec, ErrorRec>,
    },
    /// [`Rangefinder::next_reading`].
    NextReading {
        /// The reading or the error.
        result: Result<ReadingRec, ErrorRec>,
    },
    /// [`Rangefinder::set_continuous`].
    SetContinuous {
        /// On or off.
        on: bool,
        /// The error, if it failed.
        error: Option<ErrorRec>,
    },
    /// [`Rangefinder::burst`]: `result` is `null` while a threaded
    /// driver's burst is in flight.
    Burst {
        /// Shots asked for.
        shots: usize,
        /// The readings, the error, or nothing yet.
        result: Option<Result<Vec<ReadingRec>, ErrorRec>>,
    },
    /// [`Rangefinder::cancel_burst`].
    CancelBurst,
    /// [`Rangefinder::current_fault`].
    CurrentFault {
        /// The fault, if any.
        error: Option<ErrorRec>,
    },
}

/// [`GalvoState`] as recorded.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct StateRec {
    /// The codes last commanded, x and y.
    pub commanded: [u16; 2],
    /// Where the mirrors are, codes.
    pub position_codes: [f64; 2],
    /// At rest on the command.
    pub settled: bool,
}

impl From<&GalvoState> for StateRec {
    fn from(s: &GalvoState) -> Self {
        Self {
            commanded: [s.commanded.x, s.commanded.y],
            position_codes: s.position_codes,
            settled: s.settled,
        }
    }
}

impl StateRec {
    /// The state again.
    pub fn to_state(&self) -> GalvoState {
        GalvoState {
            commanded: GalvoCodes {
                x: self.commanded[0],
                y: self.commanded[1],
            },
            position_codes: self.position_codes,
            settled: self.settled,
        }
    }
}

/// One galvo call and what it returned (`/galvo`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "call", rename_all = "snake_case")]
pub enum GalvoCall {
    /// [`Galvo::command`].
    Command {
        /// The codes, x and y.
        codes: [u16; 2],
        /// The error, if it failed.
        error: Option<ErrorRec>,
    },
    /// [`Galvo::state`].
    State {
        /// The state or the error.
        result: Result<StateRec, ErrorRec>,
    },
    /// [`Galvo::latest_state`].
    LatestState {
        /// The state or the error.
        result: Result<StateRec, ErrorRec>,
    },
    /// [`Galvo::current_fault`].
    CurrentFault {
        /// The fault, if any.
        error: Option<ErrorRec>,
    },
}

/// One camera call other than a frame delivered (`/camera/status`); a
/// frame is a `/camera/image` message.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "call", rename_all = "snake_case")]
pub enum CameraCall {
    /// [`Camera::next_frame`] failed.
    NextFrame {
        /// The error.
        error: ErrorRec,
    },
    /// [`Camera::set_exposure`].
    SetExposure {
        /// The exposure asked for, ns.
        exposure_ns: u64,
        /// The error, if it failed.
        error: Option<ErrorRec>,
    },
    /// [`Camera::set_gain_db`].
    SetGainDb {
        /// The gain asked for, dB.
        gain_db: f64,
        /// The error, if it failed.
        error: Option<ErrorRec>,
    },
}

/// The devices as the recording starts (the `ylgs.devices` metadata
/// record): what the replay devices say of themselves.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DeviceFacts {
    /// The camera's name.
    pub camera: String,
    /// Its resolution, px.
    pub resolution: [u32; 2],
    /// Its exposure, ns.
    pub exposure_ns: u64,
    /// Its gain, dB.
    pub gain_db: f64,
    /// The galvo's name.
    pub galvo: String,
    /// Its largest mechanical angle, rad.
    pub max_mechanical_rad: f64,
    /// Its x code map: zero code and rad per code.
    pub x_map: [f64; 2],
    /// Its y code map.
    pub y_map: [f64; 2],
    /// The rangefinder's name.
    pub rangefinder: String,
}

impl DeviceFacts {
    /// The facts of a station's devices.
    pub fn of(camera: &dyn Camera, galvo: &dyn Galvo, rangefinder: &dyn Rangefinder) -> Self {
        let l = galvo.limits();
        let (w, h) = camera.resolution();
        Self {
            camera: camera.name().to_owned(),
            resolution: [w, h],
            exposure_ns: ns(camera.exposure()),
            gain_db: camera.gain_db(),
            galvo: galvo.name().to_owned(),
            max_mechanical_rad: l.max_mechanical_rad,
            x_map: [l.x_map.zero_code, l.x_map.rad_per_code],
            y_map: [l.y_map.zero_code, l.y_map.rad_per_code],
            rangefinder: rangefinder.name().to_owned(),
        }
    }

    /// The galvo's limits.
    pub fn limits(&self) -> GalvoLimits {
        GalvoLimits {
            max_mechanical_rad: self.max_mechanical_rad,
            x_map: crate::geometry::GalvoCodeMap {
                zero_code: self.x_map[0],
                rad_per_code: self.x_map[1],
            },
            y_map: crate::geometry::GalvoCodeMap {
                zero_code: self.y_map[0],
                rad_per_code: self.y_map[1],
            },
        }
    }
}

/// A camera whose frames and failures go to the recorder.
pub struct RecordingCamera {
    inner: Box<dyn Camera>,
    rec: Recorder,
}

impl RecordingCamera {
    /// Wraps a camera.
    pub fn new(inner: Box<dyn Camera>, rec: Recorder) -> Self {
        Self { inner, rec }
    }

    fn status(&self, call: &CameraCall) {
        self.rec
            .json(Topic::CameraStatus, self.rec.clock_ns(), call);
    }
}

impl Camera for RecordingCamera {
    fn name(&self) -> &str {
        self.inner.name()
    }

    fn resolution(&self) -> (u32, u32) {
        self.inner.resolution()
    }

    fn next_frame(&mut self, timeout: Duration) -> Result<Frame, DeviceError> {
        let r = self.inner.next_frame(timeout);
        match &r {
            Ok(f) => self.rec.frame(f),
            Err(e) => self.status(&CameraCall::NextFrame { error: e.into() }),
        }
        r
    }

    fn exposure(&self) -> Duration {
        self.inner.exposure()
    }

    fn set_exposure(&mut self, exposure: Duration) -> Result<(), DeviceError> {
        let r = self.inner.set_exposure(exposure);
        self.status(&CameraCall::SetExposure {
            exposure_ns: ns(exposure),
            error: r.as_ref().err().map(ErrorRec::from),
        });
        r
    }

    fn gain_db(&self) -> f64 {
        self.inner.gain_db()
    }

    fn set_gain_db(&mut self, gain_db: f64) -> Result<(), DeviceError> {
        let r = self.inner.set_gain_db(gain_db);
        self.status(&CameraCall::SetGainDb {
            gain_db,
            error: r.as_ref().err().map(ErrorRec::from),
        });
        r
    }
}

/// A galvo whose calls go to the recorder.
pub struct RecordingGalvo {
    inner: Box<dyn Galvo>,
    rec: Recorder,
}

impl RecordingGalvo {
    /// Wraps a galvo.
    pub fn new(inner: Box<dyn Galvo>, rec: Recorder) -> Self {
        Self { inner, rec }
    }

    fn log(&self, call: &GalvoCall) {
        self.rec.json(Topic::Galvo, self.rec.clock_ns(), call);
    }
}

fn state_result(r: &Result<GalvoState, DeviceError>) -> Result<StateRec, ErrorRec> {
    r.as_ref().map(StateRec::from).map_err(ErrorRec::from)
}

impl Galvo for RecordingGalvo {
    fn name(&self) -> &str {
        self.inner.name()
    }

    fn limits(&self) -> GalvoLimits {
        self.inner.limits()
    }

    fn command(&mut self, codes: GalvoCodes) -> Result<(), DeviceError> {
        let r = self.inner.command(codes);
        self.log(&GalvoCall::Command {
            codes: [codes.x, codes.y],
            error: r.as_ref().err().map(ErrorRec::from),
        });
        r
    }

    fn state(&mut self) -> Result<GalvoState, DeviceError> {
        let r = self.inner.state();
        self.log(&GalvoCall::State {
            result: state_result(&r),
        });
        r
    }

    fn latest_state(&mut self) -> Result<GalvoState, DeviceError> {
        let r = self.inner.latest_state();
        self.log(&GalvoCall::LatestState {
            result: state_result(&r),
        });
        r
    }

    fn current_fault(&self) -> Option<DeviceError> {
        let r = self.inner.current_fault();
        self.log(&GalvoCall::CurrentFault {
            error: r.as_ref().map(ErrorRec::from),
        });
        r
    }
}

/// A rangefinder whose calls go to the recorder.
pub struct RecordingRangefinder {
    inner: Box<dyn Rangefinder>,
    rec: Recorder,
}

impl RecordingRangefinder {
    /// Wraps a rangefinder.
    pub fn new(inner: Box<dyn Rangefinder>, rec: Recorder) -> Self {
        Self { inner, rec }
    }

    /// Logs a call at the time of its newest reading (the station clock
    /// when it has none).
    fn log(&self, call: &RangeCall, t_ns: Option<u64>) {
        let t = t_ns.unwrap_or_else(|| self.rec.clock_ns());
        self.rec.json(Topic::Rangefinder, t, call);
    }
}

fn reading_result(r: &Result<RangeReading, DeviceError>) -> Result<ReadingRec, ErrorRec> {
    r.as_ref().map(ReadingRec::from).map_err(ErrorRec::from)
}

impl Rangefinder for RecordingRangefinder {
    fn name(&self) -> &str {
        self.inner.name()
    }

    fn single_shot(&mut self, timeout: Duration) -> Result<RangeReading, DeviceError> {
        let r = self.inner.single_shot(timeout);
        let t = r.as_ref().ok().map(|x| ns(x.timestamp));
        self.log(
            &RangeCall::SingleShot {
                result: reading_result(&r),
            },
            t,
        );
        r
    }

    fn set_continuous(&mut self, on: bool) -> Result<(), DeviceError> {
        let r = self.inner.set_continuous(on);
        let error = r.as_ref().err().map(ErrorRec::from);
        self.log(&RangeCall::SetContinuous { on, error }, None);
        r
    }

    fn next_reading(&mut self, timeout: Duration) -> Result<RangeReading, DeviceError> {
        let r = self.inner.next_reading(timeout);
        let t = r.as_ref().ok().map(|x| ns(x.timestamp));
        self.log(
            &RangeCall::NextReading {
                result: reading_result(&r),
            },
            t,
        );
        r
    }

    fn burst(
        &mut self,
        shots: usize,
        timeout: Duration,
    ) -> Option<Result<Vec<RangeReading>, DeviceError>> {
        let r = self.inner.burst(shots, timeout);
        let t = r
            .as_ref()
            .and_then(|x| x.as_ref().ok())
            .and_then(|v| v.last())
            .map(|x| ns(x.timestamp));
        let result = r.as_ref().map(|x| {
            x.as_ref()
                .map(|v| v.iter().map(ReadingRec::from).collect())
                .map_err(ErrorRec::from)
        });
        self.log(&RangeCall::Burst { shots, result }, t);
        r
    }

    fn cancel_burst(&mut self) {
        self.inner.cancel_burst();
        self.log(&RangeCall::CancelBurst, None);
    }

    fn latest_reading(&self) -> Option<RangeReading> {
        self.inner.latest_reading()
    }

    fn current_fault(&self) -> Option<DeviceError> {
        let r = self.inner.current_fault();
        self.log(
            &RangeCall::CurrentFault {
                error: r.as_ref().map(ErrorRec::from),
            },
            None,
        );
        r
    }
}
