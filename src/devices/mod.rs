//! Device traits the engine talks to — camera, galvo, rangefinder — and
//! the frame and reading types they produce. Each device has a simulated
//! implementation (`sim`) and a real driver (`camera`, `serial`).

pub mod camera;
pub mod emulate;
pub mod protocol;
pub mod serial;

use std::sync::Arc;
use std::time::Duration;

use crate::geometry::{GalvoCodeMap, GalvoCodes, MirrorAngles};

/// Why a device call failed.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum DeviceError {
    #[error("{device} is disconnected")]
    Disconnected { device: String },
    #[error("{device} did not answer within {timeout:?}")]
    Timeout { device: String, timeout: Duration },
    #[error("{device}: {what} is out of range ({detail})")]
    OutOfRange {
        device: String,
        what: &'static str,
        detail: String,
    },
    #[error("{device}: {message}")]
    Failed { device: String, message: String },
}

/// An 8-bit BGR image (OpenCV's channel order), row-major, no padding.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Image {
    pub width: u32,
    pub height: u32,
    /// `width * height * 3` bytes, B G R per pixel.
    pub data: Vec<u8>,
}

impl Image {
    /// A black image.
    pub fn new(width: u32, height: u32) -> Self {
        Self {
            width,
            height,
            data: vec![0; width as usize * height as usize * 3],
        }
    }

    /// The B, G, R bytes of a pixel (x, y), or `None` outside the image.
    pub fn pixel(&self, x: u32, y: u32) -> Option<[u8; 3]> {
        if x >= self.width || y >= self.height {
            return None;
        }
        let i = (y as usize * self.width as usize + x as usize) * 3;
        Some([self.data[i], self.data[i + 1], self.data[i + 2]])
    }

    /// The part of the image in the rectangle (clamped to the image).
    pub fn crop(&self, x0: u32, y0: u32, width: u32, height: u32) -> Image {
        let x0 = x0.min(self.width);
        let y0 = y0.min(self.height);
        let w = width.min(self.width - x0);
        let h = height.min(self.height - y0);
        let mut data = Vec::with_capacity(w as usize * h as usize * 3);
        for y in y0..y0 + h {
            let start = (y as usize * self.width as usize + x0 as usize) * 3;
            data.extend_from_slice(&self.data[start..start + w as usize * 3]);
        }
        Image {
            width: w,
            height: h,
            data,
        }
    }

    /// Mean of all channels, 0–255.
    pub fn mean_luminance(&self) -> f64 {
        if self.data.is_empty() {
            return 0.0;
        }
        self.data.iter().map(|&v| u64::from(v)).sum::<u64>() as f64 / self.data.len() as f64
    }
}

/// One camera frame, shared (never copied per consumer).
#[derive(Debug, Clone)]
pub struct Frame {
    /// Consecutive frame number since the camera opened.
    pub seq: u64,
    /// Capture time on the station clock (since the station started).
    pub timestamp: Duration,
    pub image: Arc<Image>,
}

/// A camera.
pub trait Camera: Send {
    /// A name for messages ("sim camera", "/dev/video0").
    fn name(&self) -> &str;
    /// Image size in pixels.
    fn resolution(&self) -> (u32, u32);
    /// Waits for the next frame, at most `timeout`.
    fn next_frame(&mut self, timeout: Duration) -> Result<Frame, DeviceError>;
    fn exposure(&self) -> Duration;
    fn set_exposure(&mut self, exposure: Duration) -> Result<(), DeviceError>;
    /// Analogue gain, dB.
    fn gain_db(&self) -> f64;
    fn set_gain_db(&mut self, gain_db: f64) -> Result<(), DeviceError>;
}

/// Mechanical limits and nominal code maps of a galvo.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GalvoLimits {
    /// Largest mechanical angle each way, per axis, rad.
    pub max_mechanical_rad: f64,
    /// The nominal maps used to convert angle commands to codes.
    pub x_map: GalvoCodeMap,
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
    fn name(&self) -> &str;
    fn limits(&self) -> GalvoLimits;
    /// Commands both axes.
    fn command(&mut self, codes: GalvoCodes) -> Result<(), DeviceError>;
    /// Commands mechanical angles through the nominal code maps.
    fn command_angles(&mut self, angles: MirrorAngles) -> Result<(), DeviceError> {
        let limits = self.limits();
        let out_of_range = |e: crate::geometry::GeometryError| DeviceError::OutOfRange {
            device: self.name().to_owned(),
            what: "galvo angle",
            detail: e.to_string(),
        };
        let codes = GalvoCodes {
            x: limits.x_map.code(angles.x_rad).map_err(out_of_range)?,
            y: limits.y_map.code(angles.y_rad).map_err(out_of_range)?,
        };
        self.command(codes)
    }
    /// The commanded and the actual state.
    fn state(&mut self) -> Result<GalvoState, DeviceError>;
}

/// Status of one range reading.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
pub enum RangeStatus {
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
    pub status: RangeStatus,
    /// Measurement time on the station clock.
    pub timestamp: Duration,
}

/// The rangefinder's accepted window, mm (paper §3.6).
pub const RANGE_WINDOW_MM: std::ops::RangeInclusive<f64> = 100.0..=10_000.0;

/// A laser rangefinder.
pub trait Rangefinder: Send {
    fn name(&self) -> &str;
    /// Takes one measurement now.
    fn single_shot(&mut self, timeout: Duration) -> Result<RangeReading, DeviceError>;
    /// Switches continuous measurement on or off.
    fn set_continuous(&mut self, on: bool) -> Result<(), DeviceError>;
    /// In continuous mode: the newest reading not yet returned, waiting at
    /// most `timeout` for one.
    fn next_reading(&mut self, timeout: Duration) -> Result<RangeReading, DeviceError>;
}
