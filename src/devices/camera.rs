//! The real camera: OpenCV `VideoCapture` on a V4L2 index or device path,
//! a video file or a stream URL, with resolution, FOURCC (MJPG), frame
//! rate, manual exposure and gain (welding needs short exposures). A device
//! that stops delivering is reported and reopened with backoff; a video
//! file plays as a camera at its own frame rate, looping at its end.

use std::sync::Arc;
use std::time::{Duration, Instant};

use opencv::core::Mat;
use opencv::prelude::*;
use opencv::videoio::{self, VideoCapture};

use super::{Camera, DeviceError, Frame, Image};
use crate::vision::image_io::from_mat;

/// What to open.
#[derive(Debug, Clone, PartialEq)]
pub enum CameraSource {
    /// A V4L2 index (`0` for /dev/video0).
    Index(i32),
    /// A device path, a video file or a URL.
    Path(String),
}

impl CameraSource {
    /// `0`, `/dev/video2`, `clip.avi`, `rtsp://…`.
    pub fn parse(s: &str) -> Self {
        match s.parse::<i32>() {
            Ok(i) => CameraSource::Index(i),
            Err(_) => CameraSource::Path(s.to_owned()),
        }
    }

    fn is_file(&self) -> bool {
        matches!(self, CameraSource::Path(p) if std::path::Path::new(p).is_file()
            && !p.starts_with("/dev/"))
    }

    fn describe(&self) -> String {
        match self {
            CameraSource::Index(i) => format!("camera {i} (/dev/video{i})"),
            CameraSource::Path(p) => p.clone(),
        }
    }
}

/// Capture settings asked of the device (it may not honour all).
#[derive(Debug, Clone, PartialEq)]
pub struct CaptureSettings {
    /// Image width, px.
    pub width: u32,
    /// Image height, px.
    pub height: u32,
    /// Frame rate, Hz.
    pub fps: f64,
    /// e.g. `MJPG`; `None` keeps the device's.
    pub fourcc: Option<String>,
    /// Exposure time.
    pub exposure: Duration,
    /// Analogue gain, dB.
    pub gain_db: f64,
}

/// A camera through OpenCV.
pub struct OpenCvCamera {
    source: CameraSource,
    name: String,
    settings: CaptureSettings,
    cap: Option<VideoCapture>,
    started: Instant,
    seq: u64,
    /// A file's own frame period, and when its next frame is due.
    file_period: Option<Duration>,
    next_due: Instant,
    retry_at: Instant,
    retry_wait: Duration,
    mat: Mat,
    /// Why opening failed at start, for the first `next_frame`.
    pending: Option<DeviceError>,
}

impl OpenCvCamera {
    /// Opens the source now; a device that is absent is an error naming it.
    pub fn open(source: CameraSource, settings: CaptureSettings) -> Result<Self, DeviceError> {
        let mut c = Self::closed(source, settings);
        c.connect()?;
        Ok(c)
    }

    /// Opens the source if it is there; otherwise the camera starts lost,
    /// and each [`Camera::next_frame`] says why while it retries with backoff.
    pub fn new(source: CameraSource, settings: CaptureSettings) -> Self {
        let mut c = Self::closed(source, settings);
        if let Err(e) = c.connect() {
            c.retry_at = Instant::now() + c.retry_wait;
            c.pending = Some(e);
        }
        c
    }

    fn closed(source: CameraSource, settings: CaptureSettings) -> Self {
        Self {
            name: source.describe(),
            source,
            settings,
            cap: None,
            started: Instant::now(),
            seq: 0,
            file_period: None,
            next_due: Instant::now(),
            retry_at: Instant::now(),
            retry_wait: Duration::from_millis(200),
            mat: Mat::default(),
            pending: None,
        }
    }

    fn lost(&self, why: &str) -> DeviceError {
        DeviceError::Failed {
            device: self.name.clone(),
            message: why.to_owned(),
        }
    }

    fn connect(&mut self) -> Result<(), DeviceError> {
        if let CameraSource::Path(p) = &self.source
            && !p.contains("://")
            && !p.starts_with("/dev/")
            && !std::path::Path::new(p).exists()
        {
            return Err(self.lost("cannot open: no such file"));
        }
        let fail =
            |e: opencv::Error| self.lost(&format!("cannot open: {e}", e = crate::util::Chain(&e)));
        let mut cap = match &self.source {
            CameraSource::Index(i) => VideoCapture::new(*i, videoio::CAP_ANY).map_err(fail)?,
            CameraSource::Path(p) => VideoCapture::from_file(p, videoio::CAP_ANY).map_err(fail)?,
        };
        if !cap.is_opened().unwrap_or(false) {
            return Err(self.lost("cannot open (no such device or file, or no codec for it)"));
        }
        if self.source.is_file() {
            let fps = cap.get(videoio::CAP_PROP_FPS).unwrap_or(0.0);
            let fps = if fps > 0.0 { fps } else { self.settings.fps };
            self.file_period = Some(Duration::from_secs_f64(1.0 / fps.max(1.0)));
        } else {
            // Settings a device may refuse; what it does is what it does.
            let s = &self.settings;
            if let Some(f) = &s.fourcc {
                let c: Vec<char> = f.chars().collect();
                if let [a, b, cc, d] = c[..]
                    && let Ok(code) = videoio::VideoWriter::fourcc(a, b, cc, d)
                {
                    set_or_log(
                        &mut cap,
                        videoio::CAP_PROP_FOURCC,
                        f64::from(code),
                        "fourcc",
                    );
                }
            }
            set_or_log(
                &mut cap,
                videoio::CAP_PROP_FRAME_WIDTH,
                f64::from(s.width),
                "width",
            );
            set_or_log(
                &mut cap,
                videoio::CAP_PROP_FRAME_HEIGHT,
                f64::from(s.height),
                "height",
            );
            set_or_log(&mut cap, videoio::CAP_PROP_FPS, s.fps, "frame rate");
            Self::apply_exposure(&mut cap, s.exposure);
            set_or_log(&mut cap, videoio::CAP_PROP_GAIN, s.gain_db, "gain");
        }
        self.cap = Some(cap);
        self.retry_wait = Duration::from_millis(200);
        Ok(())
    }

    /// Manual exposure (V4L2: auto-exposure mode 1 = manual, exposure in
    /// units of 100 µs).
    fn apply_exposure(cap: &mut VideoCapture, exposure: Duration) {
        set_or_log(cap, videoio::CAP_PROP_AUTO_EXPOSURE, 1.0, "manual exposure");
        set_or_log(
            cap,
            videoio::CAP_PROP_EXPOSURE,
            exposure.as_secs_f64() * 10_000.0,
            "exposure",
        );
    }

    fn disconnect(&mut self, why: &str) -> DeviceError {
        self.cap = None;
        self.retry_at = Instant::now() + self.retry_wait;
        self.retry_wait = (self.retry_wait * 2).min(Duration::from_secs(5));
        self.lost(why)
    }
}

impl Camera for OpenCvCamera {
    fn name(&self) -> &str {
        &self.name
    }

    fn resolution(&self) -> (u32, u32) {
        (self.settings.width, self.settings.height)
    }

    fn next_frame(&mut self, timeout: Duration) -> Result<Frame, DeviceError> {
        if let Some(e) = self.pending.take() {
            return Err(e);
        }
        if self.cap.is_none() {
            if Instant::now() < self.retry_at {
                return Err(DeviceError::Disconnected {
                    device: self.name.clone(),
                });
            }
            if let Err(e) = self.connect() {
                self.retry_at = Instant::now() + self.retry_wait;
                self.retry_wait = (self.retry_wait * 2).min(Duration::from_secs(5));
                return Err(e);
            }
        }
        if let Some(period) = self.file_period {
            // A file plays at its own rate.
            let now = Instant::now();
            if self.next_due > now {
                let wait = self.next_due - now;
                if wait > timeout {
                    return Err(DeviceError::Timeout {
                        device: self.name.clone(),
                        timeout,
                    });
                }
                std::thread::sleep(wait);
            }
            self.next_due = self.next_due.max(now) + period;
        }
        let Some(cap) = self.cap.as_mut() else {
            return Err(self.lost("disconnected"));
        };
        let mut ok = cap.read(&mut self.mat).unwrap_or(false);
        if !ok && self.file_period.is_some() {
            // The end of the file: play it again.
            set_or_log(cap, videoio::CAP_PROP_POS_FRAMES, 0.0, "rewind");
            ok = cap.read(&mut self.mat).unwrap_or(false);
        }
        if !ok || self.mat.empty() {
            return Err(self.disconnect("delivered no frame"));
        }
        let image: Image = match from_mat(&self.mat) {
            Ok(i) if self.mat.channels() == 3 => i,
            _ => return Err(self.lost("frames are not 8-bit colour images")),
        };
        self.settings.width = image.width;
        self.settings.height = image.height;
        self.seq += 1;
        Ok(Frame {
            seq: self.seq,
            timestamp: self.started.elapsed(),
            image: Arc::new(image),
            jpeg: None,
            // The driver's read returned now: the exposure began no later.
            exposed_at: Some(std::time::Instant::now()),
        })
    }

    fn exposure(&self) -> Duration {
        self.settings.exposure
    }

    fn set_exposure(&mut self, exposure: Duration) -> Result<(), DeviceError> {
        self.settings.exposure = exposure;
        if let Some(cap) = self.cap.as_mut() {
            Self::apply_exposure(cap, exposure);
        }
        Ok(())
    }

    fn gain_db(&self) -> f64 {
        self.settings.gain_db
    }

    fn set_gain_db(&mut self, gain_db: f64) -> Result<(), DeviceError> {
        self.settings.gain_db = gain_db;
        if let Some(cap) = self.cap.as_mut() {
            set_or_log(cap, videoio::CAP_PROP_GAIN, gain_db, "gain");
        }
        Ok(())
    }
}
/// Sets a capture property that a device may refuse: a refusal is logged at
/// debug level (what the device does is what it does), an OpenCV error as a
/// warning; neither stops the camera.
fn set_or_log(cap: &mut VideoCapture, property: i32, value: f64, what: &str) {
    match cap.set(property, value) {
        Ok(true) => {}
        Ok(false) => tracing::debug!("camera: the device refused the {what} setting ({value})"),
        Err(e) => tracing::warn!(
            "camera: setting the {what} to {value} failed: {e}",
            e = crate::util::Chain(&e)
        ),
    }
}
