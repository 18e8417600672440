//! The simulated scene's far background: a real photograph (a cluttered
//! bench from Debian's opencv-doc, one of the composites' photos) on a wall
//! behind the plate, seen through the true lens and dimmed to a shop's
//! light. Loaded once per process; where the photo is not installed the
//! renderer says so once and draws its procedural clutter instead.

use std::path::PathBuf;
use std::sync::OnceLock;

use nalgebra::Vector3;

use crate::vision::composite::OPENCV_DOC_DATA;
use crate::vision::image_io;

/// The photo: a desk with a pencil, a lighter, a coin and a cap; low
/// saturation, so it does not mimic the torch's blue stickers.
pub const PHOTO: &str = "stuff.jpg";

/// Mean linear radiance the photo is scaled to (a dim shop behind the
/// lit plate; the procedural clutter averages about the same).
const MEAN_RADIANCE: f32 = 0.13;

/// The photo spans this much more than the camera's field of view.
const MARGIN: f64 = 1.1;

/// A photograph in linear light, ready to sample by ray direction.
#[derive(Debug)]
pub struct Backdrop {
    width: usize,
    height: usize,
    /// Linear RGB per pixel, scaled to [`MEAN_RADIANCE`].
    rgb: Vec<[f32; 3]>,
}

/// Where the photo is installed.
pub fn photo_path() -> PathBuf {
    PathBuf::from(OPENCV_DOC_DATA).join(PHOTO)
}

/// The backdrop, loaded on first use; `None` (said once, in the log) when
/// the photo cannot be read.
pub fn shared() -> Option<&'static Backdrop> {
    static BACKDROP: OnceLock<Option<Backdrop>> = OnceLock::new();
    BACKDROP
        .get_or_init(|| match Backdrop::load() {
            Ok(b) => Some(b),
            Err(e) => {
                tracing::warn!(
                    "simulator background: {e}; drawing procedural clutter instead \
                     (the photo comes with Debian's opencv-doc: scripts/setup.sh installs it)",
                    e = crate::util::Chain(&e)
                );
                None
            }
        })
        .as_ref()
}

impl Backdrop {
    /// Reads the photo and converts it to linear light.
    pub fn load() -> Result<Self, image_io::ImageIoError> {
        let img = image_io::read_image(&photo_path())?;
        let lut: Vec<f32> = (0..256).map(|i| (i as f32 / 255.0).powf(2.2)).collect();
        let mut rgb: Vec<[f32; 3]> = img
            .data
            .chunks_exact(3)
            .map(|p| [lut[p[2] as usize], lut[p[1] as usize], lut[p[0] as usize]])
            .collect();
        let n = rgb.len().max(1) as f32;
        let mean = rgb.iter().map(|p| (p[0] + p[1] + p[2]) / 3.0).sum::<f32>() / n;
        let gain = MEAN_RADIANCE / mean.max(1e-3);
        for p in &mut rgb {
            *p = p.map(|c| c * gain);
        }
        Ok(Self {
            width: img.width as usize,
            height: img.height as usize,
            rgb,
        })
    }

    /// Radiance along `dir` (camera frame) for a camera whose field of view
    /// is `fov_tan` wide in tangent units (width / fx): the photo, centred
    /// on the optical axis, spans the field of view with a margin.
    pub fn sample(&self, dir: &Vector3<f64>, fov_tan: f64) -> [f32; 3] {
        let z = dir.z.max(1e-3);
        let px_per_tan = self.width as f64 / (MARGIN * fov_tan);
        let u = self.width as f64 / 2.0 + dir.x / z * px_per_tan - 0.5;
        let v = self.height as f64 / 2.0 + dir.y / z * px_per_tan - 0.5;
        let u = u.clamp(0.0, (self.width - 1) as f64);
        let v = v.clamp(0.0, (self.height - 1) as f64);
        let (x0, y0) = (u.floor() as usize, v.floor() as usize);
        let (x1, y1) = ((x0 + 1).min(self.width - 1), (y0 + 1).min(self.height - 1));
        let (fx, fy) = ((u - x0 as f64) as f32, (v - y0 as f64) as f32);
        let at = |x: usize, y: usize| self.rgb[y * self.width + x];
        let (a, b, c, d) = (at(x0, y0), at(x1, y0), at(x0, y1), at(x1, y1));
        [0, 1, 2].map(|k| {
            (a[k] * (1.0 - fx) + b[k] * fx) * (1.0 - fy) + (c[k] * (1.0 - fx) + d[k] * fx) * fy
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_photo_fills_the_view_at_the_shop_light() {
        let b = Backdrop::load().unwrap();
        assert!(b.width >= 320 && b.height >= 240);
        // Centre, corners: inside the photo, with its own (varied) colours.
        let samples: Vec<[f32; 3]> = [(0.0, 0.0), (-0.4, -0.22), (0.4, 0.22), (0.2, -0.1)]
            .iter()
            .map(|(x, y)| b.sample(&Vector3::new(*x, *y, 1.0), 0.8))
            .collect();
        let spread = samples
            .iter()
            .map(|s| s[1])
            .fold((f32::MAX, f32::MIN), |(lo, hi), g| (lo.min(g), hi.max(g)));
        assert!(spread.1 - spread.0 > 0.01, "a flat backdrop: {samples:?}");
        let mean = b
            .rgb
            .iter()
            .map(|p| (p[0] + p[1] + p[2]) / 3.0)
            .sum::<f32>()
            / b.rgb.len() as f32;
        assert!((mean - MEAN_RADIANCE).abs() < 1e-3);
    }
}
