//! Composites for testing detectors on real photographs: a real scene is
//! dimmed, and laser spots, glare blooms, glints, haze, blue stickers and
//! JPEG noise are added with known truth. Light is added in linear units.

use std::path::Path;

use nalgebra::Point2;
use opencv::core::{Mat, Size, Vector};
use rand::{RngExt, SeedableRng};
use rand_pcg::Pcg64;

use super::image_io::{self, ImageIoError, from_mat, to_mat};
use crate::frame::Image;

/// Real photographs shipped by Debian's opencv-doc package.
pub const OPENCV_DOC_DATA: &str = "/usr/share/doc/opencv-doc/examples/data";

/// Scenes from opencv-doc used as backgrounds (cluttered, varied).
pub const BACKGROUNDS: [&str; 12] = [
    "building.jpg",
    "fruits.jpg",
    "home.jpg",
    "baboon.jpg",
    "aero3.jpg",
    "board.jpg",
    "stuff.jpg",
    "messi5.jpg",
    "orange.jpg",
    "apple.jpg",
    "butterfly.jpg",
    "graf1.png",
];

/// What was drawn into a composite.
#[derive(Debug, Clone, PartialEq)]
pub struct CompositeTruth {
    /// The spot's centre, px, when one was drawn.
    pub spot: Option<Point2<f64>>,
    /// σ of the spot's red halo, px (0 without a spot).
    pub halo_sigma_px: f64,
    /// Centres of the blue sticker discs drawn, px.
    pub stickers: Vec<Point2<f64>>,
}

/// A linear-light canvas.
pub struct Canvas {
    /// Width, px.
    pub width: usize,
    /// Height, px.
    pub height: usize,
    /// Linear RGB per pixel.
    pub rgb: Vec<[f32; 3]>,
}

impl Canvas {
    /// From an 8-bit BGR image (gamma 2.2 undone).
    pub fn from_image(img: &Image) -> Self {
        let lut: Vec<f32> = (0..256).map(|i| (i as f32 / 255.0).powf(2.2)).collect();
        Self {
            width: img.width as usize,
            height: img.height as usize,
            rgb: img
                .data
                .chunks_exact(3)
                .map(|p| [lut[p[2] as usize], lut[p[1] as usize], lut[p[0] as usize]])
                .collect(),
        }
    }

    /// Back to 8-bit BGR, clipping (saturation) at 1.
    pub fn to_image(&self) -> Image {
        let mut img = Image::new(self.width as u32, self.height as u32);
        for (p, out) in self.rgb.iter().zip(img.data.chunks_exact_mut(3)) {
            let q = |v: f32| (255.0 * v.clamp(0.0, 1.0).powf(1.0 / 2.2) + 0.5) as u8;
            out[0] = q(p[2]);
            out[1] = q(p[1]);
            out[2] = q(p[0]);
        }
        img
    }

    /// Multiplies every pixel's light by `f` (exposure).
    pub fn scale(&mut self, f: f32) {
        for p in &mut self.rgb {
            *p = p.map(|v| v * f);
        }
    }

    /// Adds a Gaussian blob of peak `rgb` at `c`.
    pub fn add_gaussian(&mut self, c: Point2<f64>, sigma: f64, rgb: [f32; 3]) {
        let reach = (sigma * 4.5).max(2.0);
        let x0 = (c.x - reach).floor().max(0.0) as usize;
        let y0 = (c.y - reach).floor().max(0.0) as usize;
        let x1 = ((c.x + reach).ceil().max(0.0) as usize + 1).min(self.width);
        let y1 = ((c.y + reach).ceil().max(0.0) as usize + 1).min(self.height);
        let inv = 1.0 / (2.0 * sigma * sigma);
        for y in y0..y1 {
            for x in x0..x1 {
                let g = (-((x as f64 - c.x).powi(2) + (y as f64 - c.y).powi(2)) * inv).exp() as f32;
                let p = &mut self.rgb[y * self.width + x];
                for k in 0..3 {
                    p[k] += rgb[k] * g;
                }
            }
        }
    }

    /// Paints an anti-aliased disc (4×4 supersampled) of colour `rgb`.
    pub fn paint_disc(&mut self, c: Point2<f64>, radius: f64, rgb: [f32; 3]) {
        let x0 = (c.x - radius - 1.0).floor().max(0.0) as usize;
        let y0 = (c.y - radius - 1.0).floor().max(0.0) as usize;
        let x1 = ((c.x + radius + 2.0) as usize).min(self.width);
        let y1 = ((c.y + radius + 2.0) as usize).min(self.height);
        for y in y0..y1 {
            for x in x0..x1 {
                let mut cover = 0.0;
                for sy in 0..4 {
                    for sx in 0..4 {
                        let px = x as f64 + (f64::from(sx) + 0.5) / 4.0 - 0.5;
                        let py = y as f64 + (f64::from(sy) + 0.5) / 4.0 - 0.5;
                        if (px - c.x).hypot(py - c.y) <= radius {
                            cover += 1.0 / 16.0;
                        }
                    }
                }
                let p = &mut self.rgb[y * self.width + x];
                for k in 0..3 {
                    p[k] = p[k] * (1.0 - cover) + rgb[k] * cover;
                }
            }
        }
    }
}

/// Loads a background photo resized to `width`×`height`.
pub fn load_background(path: &Path, width: i32, height: i32) -> Result<Image, ImageIoError> {
    let img = image_io::read_image(path)?;
    resize(&img, width, height).map_err(|e| ImageIoError::Read {
        path: path.display().to_string(),
        reason: crate::util::chain(&e),
    })
}

/// An image resized to `width`×`height` (area interpolation).
pub fn resize(img: &Image, width: i32, height: i32) -> opencv::Result<Image> {
    let mat = to_mat(img)?;
    let mut out = Mat::default();
    opencv::imgproc::resize(
        &mat,
        &mut out,
        Size::new(width, height),
        0.0,
        0.0,
        opencv::imgproc::INTER_AREA,
    )?;
    from_mat(&out)
}

/// JPEG round trip at `quality`.
pub fn jpeg(img: &Image, quality: i32) -> opencv::Result<Image> {
    decode_jpeg(&encode_jpeg(img, quality)?)
}

/// The JPEG bytes of an image at `quality` (OpenCV's encoder, 4:2:0 chroma).
pub fn encode_jpeg(img: &Image, quality: i32) -> opencv::Result<Vec<u8>> {
    let mat = to_mat(img)?;
    let mut buf = Vector::<u8>::new();
    let params = Vector::from_slice(&[opencv::imgcodecs::IMWRITE_JPEG_QUALITY, quality]);
    opencv::imgcodecs::imencode(".jpg", &mat, &mut buf, &params)?;
    Ok(buf.as_slice().to_vec())
}

/// A JPEG decoded to BGR by OpenCV (the same pixels for the same bytes,
/// whoever decodes them).
pub fn decode_jpeg(bytes: &[u8]) -> opencv::Result<Image> {
    use opencv::prelude::MatTraitConst;
    let buf = Vector::<u8>::from_slice(bytes);
    let dec = opencv::imgcodecs::imdecode(&buf, opencv::imgcodecs::IMREAD_COLOR)?;
    if dec.empty() {
        return Err(opencv::Error::new(
            opencv::core::StsBadArg,
            "not a decodable JPEG image".to_owned(),
        ));
    }
    from_mat(&dec)
}

/// Options of one composite.
#[derive(Debug, Clone, Copy)]
pub struct CompositeSpec {
    /// Whether to draw a laser spot.
    pub with_spot: bool,
    /// How many blue sticker discs to draw.
    pub stickers: usize,
    /// Whether to add one or two broad glare blooms.
    pub glare: bool,
    /// How many pinpoint specular glints to add.
    pub glints: usize,
    /// Whether to add fume haze (lower contrast).
    pub haze: bool,
}

/// A dim cluttered real scene with the requested additions; deterministic
/// in `seed`. Spots: a saturated 2–4 px core in a red halo of σ 2–6 px.
pub fn compose(
    background: &Image,
    spec: CompositeSpec,
    seed: u64,
) -> opencv::Result<(Image, CompositeTruth)> {
    let mut rng = Pcg64::seed_from_u64(seed);
    let mut c = Canvas::from_image(background);
    c.scale(rng.random_range(0.12..0.45));
    let (w, h) = (c.width as f64, c.height as f64);
    let margin = 40.0f64.min(w.min(h) / 8.0);
    let pick = |rng: &mut Pcg64| {
        Point2::new(
            rng.random_range(margin..w - margin),
            rng.random_range(margin..h - margin),
        )
    };
    let mut stickers = Vec::new();
    for _ in 0..spec.stickers {
        let p = pick(&mut rng);
        let r = rng.random_range(5.0..10.0);
        let v = rng.random_range(0.4..1.0);
        c.paint_disc(p, r, [0.02 * v, 0.12 * v, 0.7 * v]);
        stickers.push(p);
    }
    let spot = spec.with_spot.then(|| pick(&mut rng));
    if spec.glare {
        for _ in 0..rng.random_range(1..3) {
            let p = pick(&mut rng);
            let s = rng.random_range(15.0..60.0);
            let k = rng.random_range(1.5..6.0);
            c.add_gaussian(p, s, [k, k * 0.98, k * 0.95]);
            c.add_gaussian(p, s * 3.0, [0.15 * k, 0.15 * k, 0.15 * k]);
        }
    }
    for _ in 0..spec.glints {
        let p = pick(&mut rng);
        let k = rng.random_range(1.0..8.0);
        c.add_gaussian(p, rng.random_range(0.5..1.0), [k, k, k]);
    }
    let mut halo_sigma_px = 0.0;
    if let Some(p) = spot {
        let core = rng.random_range(0.7..1.3);
        let halo = rng.random_range(2.0..6.0);
        halo_sigma_px = halo;
        let k = rng.random_range(3.0..25.0);
        c.add_gaussian(
            p,
            core,
            [
                k,
                k * rng.random_range(0.6..0.95),
                k * rng.random_range(0.55..0.9),
            ],
        );
        let hr = rng.random_range(0.2..0.5) * k.min(8.0);
        c.add_gaussian(
            p,
            halo,
            [
                hr,
                hr * rng.random_range(0.02..0.15),
                hr * rng.random_range(0.02..0.12),
            ],
        );
    }
    if spec.haze {
        let t = rng.random_range(0.45..0.8);
        let air = rng.random_range(0.15..0.4);
        for p in &mut c.rgb {
            *p = p.map(|v| v * t + air * (1.0 - t));
        }
    }
    let img = jpeg(&c.to_image(), rng.random_range(80..96))?;
    Ok((
        img,
        CompositeTruth {
            spot,
            halo_sigma_px,
            stickers,
        },
    ))
}
