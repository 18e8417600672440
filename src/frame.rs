//! Camera images and frames: the pixels every detector, the simulator and
//! the drivers share. A bottom module: it uses nothing of the crate.

use std::sync::Arc;
use std::time::{Duration, Instant};

/// An 8-bit BGR image (OpenCV's channel order), row-major, no padding.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Image {
    /// Width, px.
    pub width: u32,
    /// Height, px.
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
    /// The image, shared (the snapshot and the pipeline hold the same one).
    pub image: Arc<Image>,
    /// The camera link's own JPEG bytes the image was decoded from (an
    /// MJPG link, the simulated camera's included), shared; `None` when the
    /// camera gave raw pixels. A recording stores these, not a re-encoding.
    pub jpeg: Option<Arc<[u8]>>,
    /// When the exposure began on this host's monotonic clock, for the
    /// station's latency (exposure → published estimate); `None` when the
    /// source cannot say (a replayed frame).
    pub exposed_at: Option<Instant>,
}
