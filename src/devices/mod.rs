//! Device traits the engine talks to — camera, galvo, rangefinder — and
//! the frame and reading types they produce. Each device has a simulated
//! implementation (`sim`) and a real driver (`camera`, `serial`).

pub mod camera;
pub mod fake;
pub mod protocol;
pub mod serial;
pub mod worker;

use std::time::Duration;

pub use crate::frame::{Frame, Image};
use crate::geometry::{GalvoCodeMap, GalvoCodes, MirrorAngles};

/// Why a device call failed.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum DeviceError {
    /// The device is gone (unplugged, port closed, capture failed).
    #[error("{device} is disconnected")]
    Disconnected {
        /// The device's name.
        device: String,
    },
    /// The device did not answer in time.
    #[error("{device} did not answer within {timeout:?}")]
    Timeout {
        /// The device's name.
        device: String,
        /// How long the call waited.
        timeout: Duration,
    },
    /// A command asked for more than the device can do.
    #[error("{device}: {what} is out of range ({detail})")]
    OutOfRange {
        /// The device's name.
        device: String,
        /// What was out of range ("galvo angle").
        what: &'static str,
        /// The value and the range it should be in.
        detail: String,
    },
    /// Any other failure the device or its driver reported.
    #[error("{device}: {message}")]
    Failed {
        /// The device's name.
        device: String,
        /// What went wrong.
        message: String,
    },
}

/// A camera.
pub trait Camera: Send {
    /// A name for messages ("sim camera", "/dev/video0").
    fn name(&self) -> &str;
    /// Image size in pixels.
    fn resolution(&self) -> (u32, u32);
    /// Waits for the next frame, at most `timeout`.
    fn next_frame(&mut self, timeout: Duration) -> Result<Frame, DeviceError>;
    /// Exposure time.
    fn exposure(&self) -> Duration;
    /// Sets the exposure time (the device may round it).
    fn set_exposure(&mut self, exposure: Duration) -> Result<(), DeviceError>;
    /// Analogue gain, dB.
    fn gain_db(&self) -> f64;
    /// Sets the analogue gain, dB.
    fn set_gain_db(&mut self, gain_db: f64) -> Result<(), DeviceError>;
}

/// Mechanical limits and nominal code maps of a galvo.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GalvoLimits {
    /// Largest mechanical angle each way, per axis, rad.
    pub max_mechanical_rad: f64,
    /// The nominal map of the x axis, used to convert angle commands to codes.
    pub x_map: GalvoCodeMap,
    /// The nominal map of the y axis.
    pub y_map: GalvoCodeMap,
}

/// What a galvo reports about itself.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GalvoState {
    /// The codes last commanded.
    pub commanded: GalvoCodes,
    /// The position the mirrors are at now, in codes (fractional while moving).
    pub position_codes: [f64; 2],
    /// True when both axes are within one code of the command and at rest.
    pub settled: bool,
}

/// A dual-axis galvanometer scanner.
pub trait Galvo: Send {
    /// A name for messages ("sim galvo", "/dev/ttyUSB1").
    fn name(&self) -> &str;
    /// Mechanical limits and nominal code maps.
    fn limits(&self) -> GalvoLimits;
    /// Commands both axes.
    fn command(&mut self, codes: GalvoCodes) -> Result<(), DeviceError>;
    /// Commands mechanical angles through the nominal code maps.
    fn command_angles(&mut self, angles: MirrorAngles) -> Result<(), DeviceError> {
        let limits = self.limits();
        let out_of_range = |e: crate::geometry::GeometryError| DeviceError::OutOfRange {
            device: self.name().to_owned(),
            what: "galvo angle",
            detail: crate::util::chain(&e),
        };
        let codes = GalvoCodes {
            x: limits.x_map.code(angles.x_rad).map_err(out_of_range)?,
            y: limits.y_map.code(angles.y_rad).map_err(out_of_range)?,
        };
        self.command(codes)
    }
    /// The commanded and the actual state.
    fn state(&mut self) -> Result<GalvoState, DeviceError>;
    /// The newest state known without waiting on the device (a threaded
    /// driver's last poll; by default a fresh [`Galvo::state`]).
    fn latest_state(&mut self) -> Result<GalvoState, DeviceError> {
        self.state()
    }
    /// The problem a threaded driver's last call or poll met (cleared by
    /// its next success); `None` for drivers that report errors only as
    /// call results.
    fn current_fault(&self) -> Option<DeviceError> {
        None
    }
}

/// Status of one range reading.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
pub enum RangeStatus {
    /// A valid distance.
    Ok,
    /// Return too weak to measure.
    WeakSignal,
    /// Receiver saturated.
    Saturated,
    /// Outside the 100–10 000 mm window.
    OutOfWindow,
    /// No return at all.
    NoTarget,
}

/// One rangefinder reading.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RangeReading {
    /// Raw (uncalibrated) distance, mm; `None` unless the status is `Ok`.
    pub distance_mm: Option<f64>,
    /// Signal strength in device units (0–65535).
    pub strength: u16,
    /// Whether the reading is valid, and why not.
    pub status: RangeStatus,
    /// Measurement time on the station clock.
    pub timestamp: Duration,
}

/// The rangefinder's accepted window, mm (paper §3.6).
pub const RANGE_WINDOW_MM: std::ops::RangeInclusive<f64> = 100.0..=10_000.0;

/// A laser rangefinder.
pub trait Rangefinder: Send {
    /// A name for messages ("sim rangefinder", "/dev/ttyUSB0").
    fn name(&self) -> &str;
    /// Takes one measurement now.
    fn single_shot(&mut self, timeout: Duration) -> Result<RangeReading, DeviceError>;
    /// Switches continuous measurement on or off.
    fn set_continuous(&mut self, on: bool) -> Result<(), DeviceError>;
    /// In continuous mode: the newest reading not yet returned, waiting at
    /// most `timeout` for one.
    fn next_reading(&mut self, timeout: Duration) -> Result<RangeReading, DeviceError>;
    /// `shots` readings for the current aim, without stalling the caller
    /// where the driver can help it. A synchronous device measures them now
    /// and returns `Some`. A threaded driver starts the burst at the first
    /// call and returns `None` until it has finished, then `Some` once (the
    /// next call starts a new burst).
    fn burst(
        &mut self,
        shots: usize,
        timeout: Duration,
    ) -> Option<Result<Vec<RangeReading>, DeviceError>> {
        Some(
            (0..shots.max(1))
                .map(|_| self.single_shot(timeout))
                .collect(),
        )
    }
    /// Forgets a burst in flight (the aim changed); its result is dropped.
    fn cancel_burst(&mut self) {}
    /// The newest reading this driver has taken, for display.
    fn latest_reading(&self) -> Option<RangeReading> {
        None
    }
    /// The problem a threaded driver's last call or idle poll met
    /// (cleared by its next success); `None` for drivers that report
    /// errors only as call results.
    fn current_fault(&self) -> Option<DeviceError> {
        None
    }
}
