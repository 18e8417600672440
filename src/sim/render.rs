//! The simulated camera's renderer: a static background (plate, holes,
//! and beyond them a real photograph, `sim/backdrop`) ray-cast once through the true distorted lens, the torch ray-cast
//! each frame inside its bounding box with adaptive supersampling at edges,
//! additive light (laser spot, glints, arc and flashlight blooms, flare),
//! haze, then the sensor: exposure, gain, shot and read noise, 12-bit
//! saturation and an sRGB-like tone curve to 8-bit BGR; optionally a Bayer
//! colour filter array demosaiced by the camera and an MJPG link.

use nalgebra::{Point2, Point3, Vector3};
use rayon::prelude::*;

use super::hash::{mix64, unit, value_noise};
use super::scene::{Hit, Material, Plate, SceneView, TorchModel};
use crate::devices::Image;
use crate::geometry::CameraModel;

/// Electrons collected from radiance 1.0 at the reference exposure (a dim,
/// short-exposure welding set-up: white paper at about 30 % of full well).
const ELECTRONS_PER_UNIT: f32 = 3500.0;
/// Full-well capacity, electrons.
const FULL_WELL_E: f32 = 10_000.0;
/// Read noise, electrons RMS.
const READ_NOISE_E: f32 = 6.0;
/// Ambient and co-located direct light.
const AMBIENT: f32 = 0.35;
const DIRECT: f32 = 0.65;
/// Material id used for "no torch here".
const NONE_ID: u8 = 255;

/// A Gaussian light blob added on the image (spot, glint, bloom).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Blob {
    /// Centre on the image, px.
    pub center: Point2<f64>,
    /// Gaussian standard deviation, px.
    pub sigma_px: f64,
    /// Peak radiance per channel, linear RGB.
    pub peak_rgb: [f32; 3],
}

/// The laser spot as the camera sees it: a saturated core in a red halo.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SpotLook {
    /// Centre of the spot on the image, px.
    pub center: Point2<f64>,
    /// Standard deviation of the saturated core, px.
    pub core_sigma_px: f64,
    /// Standard deviation of the red halo around it, px.
    pub halo_sigma_px: f64,
    /// Core peak radiance (well above saturation for a good return).
    pub core_peak: f32,
}

impl SpotLook {
    /// The spot as two blobs to add: the core, then the halo.
    pub fn blobs(&self) -> [Blob; 2] {
        [
            Blob {
                center: self.center,
                sigma_px: self.core_sigma_px,
                peak_rgb: [self.core_peak, self.core_peak * 0.82, self.core_peak * 0.8],
            },
            Blob {
                center: self.center,
                sigma_px: self.halo_sigma_px,
                peak_rgb: [
                    self.core_peak * 0.3,
                    self.core_peak * 0.03,
                    self.core_peak * 0.025,
                ],
            },
        ]
    }
}

/// Low-resolution transmission field of welding fume (0 = opaque, 1 = clear).
#[derive(Debug, Clone, PartialEq)]
pub struct Haze {
    /// Field cells across.
    pub cols: usize,
    /// Field cells down.
    pub rows: usize,
    /// Transmission of each cell, row by row (0 = opaque, 1 = clear).
    pub transmission: Vec<f32>,
    /// Radiance of the fume's scattered light.
    pub airlight: f32,
}

/// Everything that changes from frame to frame.
#[derive(Debug, Clone, Default)]
pub struct FrameInputs {
    /// Frame sequence number (with `seed`, picks this frame's noise).
    pub seq: u64,
    /// The run's random seed.
    pub seed: u64,
    /// The laser spot, when the beam lands in view.
    pub spot: Option<SpotLook>,
    /// Other additive light: glints, blooms, flare ghosts.
    pub blobs: Vec<Blob>,
    /// Welding fume in front of the scene, if any.
    pub haze: Option<Haze>,
    /// Multiplier on scene light (an arc lights the whole scene).
    pub scene_light: f32,
    /// Exposure relative to the reference 4 ms, times linear gain.
    pub exposure_gain: f32,
    /// Analog gain (linear) from the sensor's electrons to the ADC's full scale.
    pub gain: f32,
    /// Whether shot and read noise are drawn.
    pub noise: bool,
}

/// Renders frames of one static scene through one camera.
pub struct Renderer {
    camera: CameraModel,
    width: usize,
    height: usize,
    /// Unit ray through each pixel centre, true (distorted) lens.
    rays: Vec<[f32; 3]>,
    background: Vec<[f32; 3]>,
    scratch: Vec<[f32; 3]>,
    tone: Vec<u8>,
    /// Regions of `scratch` that differ from `background` (x0, y0, x1, y1).
    dirty: Vec<(usize, usize, usize, usize)>,
    /// Shot+read noise σ (electrons) by signal, 1024 bins over the full well.
    sigma_lut: Vec<f32>,
    /// 65 536 standard-normal samples, indexed by 16-bit slices of a pixel hash.
    gauss: Vec<f32>,
    sensor: SensorFormat,
    /// The raw colour-filter-array frame (Bayer sensors only).
    /// Raw 12-bit photosite values of the colour filter array (linear).
    mosaic: Vec<u16>,
    /// The MJPG link's bytes of the last frame rendered (none for raw frames).
    jpeg: Option<std::sync::Arc<[u8]>>,
}

/// What the camera's sensor and link do to a frame after exposure.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct SensorFormat {
    /// A colour-filter-array sensor (RGGB) demosaiced by the camera, as
    /// every single-chip colour camera; off renders full RGB per pixel.
    pub bayer: bool,
    /// JPEG quality of the MJPG link (1–100); 0 delivers raw frames.
    pub mjpg_quality: u8,
}

/// Linear radiance of a shaded hit seen along `dir`.
fn shade(hit: &Hit, dir: &Vector3<f64>, texture_seed: u64) -> [f32; 3] {
    let cos = hit.normal.dot(dir).abs() as f32;
    let mut albedo = hit.material.albedo();
    if let (Material::Plate, Some(q)) = (hit.material, hit.plate_xy) {
        // Brushed steel: streaks along the plate's x.
        let streak = value_noise(texture_seed, q.x * 0.04, q.y * 1.5) as f32;
        let mottled = value_noise(texture_seed ^ 0x55, q.x * 0.01, q.y * 0.01) as f32;
        let f = 0.88 + 0.12 * streak + 0.08 * (mottled - 0.5);
        albedo = albedo.map(|a| a * f);
    }
    let light = AMBIENT + DIRECT * cos;
    let spec = if hit.material.metallic() {
        let strength = if hit.material == Material::Nozzle {
            1.6
        } else {
            0.25
        };
        strength * cos.powi(60)
    } else {
        0.0
    };
    albedo.map(|a| a * light + spec)
}

/// The unit ray at a sub-pixel position, bilinear in a per-pixel ray table.
fn bilinear_ray(rays: &[[f32; 3]], width: usize, height: usize, x: f64, y: f64) -> Vector3<f64> {
    let x = x.clamp(0.0, (width - 1) as f64);
    let y = y.clamp(0.0, (height - 1) as f64);
    let (x0, y0) = (x.floor() as usize, y.floor() as usize);
    let (x1, y1) = ((x0 + 1).min(width - 1), (y0 + 1).min(height - 1));
    let (fx, fy) = ((x - x0 as f64) as f32, (y - y0 as f64) as f32);
    let r = |xx: usize, yy: usize| rays[yy * width + xx];
    let (a, b, c, d) = (r(x0, y0), r(x1, y0), r(x0, y1), r(x1, y1));
    let v: [f32; 3] = [0, 1, 2].map(|k| {
        (a[k] * (1.0 - fx) + b[k] * fx) * (1.0 - fy) + (c[k] * (1.0 - fx) + d[k] * fx) * fy
    });
    Vector3::new(f64::from(v[0]), f64::from(v[1]), f64::from(v[2])).normalize()
}

/// Background beyond the plate when the photo is missing: a dim,
/// cluttered shop of blocks.
fn clutter(dir: &Vector3<f64>, seed: u64) -> [f32; 3] {
    let (x, y) = (dir.x / dir.z.max(1e-3), dir.y / dir.z.max(1e-3));
    let cell = |s: f64| {
        let (cx, cy) = ((x * s).floor() as i64, (y * s * 1.7).floor() as i64);
        mix64(seed ^ (cx as u64).wrapping_mul(0x9E37) ^ (cy as u64).rotate_left(29))
    };
    let big = cell(3.0);
    let small = cell(11.0);
    let base = 0.05 + 0.22 * unit(big) as f32;
    let detail = 0.85 + 0.3 * unit(small) as f32;
    let tint = match big % 7 {
        0 => [0.7, 0.85, 1.25], // bluish grey cabinets
        1 => [1.2, 1.0, 0.7],   // warm
        2 => [0.9, 1.1, 0.9],
        _ => [1.0, 1.0, 1.0],
    };
    let n = 0.9 + 0.2 * value_noise(seed, x * 20.0, y * 20.0) as f32;
    [0, 1, 2].map(|c| base * detail * tint[c] * n)
}

/// Samples per side over a background pixel on a material edge: fine
/// enough that edge positions (chessboard corners, hole rims) are not
/// quantized at the 0.1 px level calibration cares about.
const EDGE_SUPERSAMPLING: usize = 8;

impl Renderer {
    /// Prepares the lens rays and the static background.
    pub fn new(
        camera: CameraModel,
        plate: &Plate,
        texture_seed: u64,
        sensor: SensorFormat,
    ) -> Self {
        let (width, height) = (camera.width as usize, camera.height as usize);
        let rays: Vec<[f32; 3]> = (0..width * height)
            .into_par_iter()
            .map(|i| {
                let px = Point2::new((i % width) as f64, (i / width) as f64);
                let d = camera
                    .pixel_to_ray(&px)
                    .map_or(Vector3::z(), |r| r.into_inner());
                [d.x as f32, d.y as f32, d.z as f32]
            })
            .collect();
        let origin = Point3::origin();
        let backdrop = super::backdrop::shared();
        let fov_tan = f64::from(camera.width) / camera.fx;
        let sample = |d: &Vector3<f64>| -> (u8, [f32; 3]) {
            match (plate.intersect(&origin, d), backdrop) {
                (Some(hit), _) => (hit.material as u8, shade(&hit, d, texture_seed)),
                (None, Some(b)) => (NONE_ID, b.sample(d, fov_tan)),
                (None, None) => (NONE_ID, clutter(d, texture_seed)),
            }
        };
        let centre: Vec<(u8, [f32; 3])> = rays
            .par_iter()
            .map(|r| {
                sample(&Vector3::new(
                    f64::from(r[0]),
                    f64::from(r[1]),
                    f64::from(r[2]),
                ))
            })
            .collect();
        // Anti-alias material edges (holes, board squares, the plate rim):
        // supersampling where a neighbour's material differs.
        let ray_at = |x: f64, y: f64| bilinear_ray(&rays, width, height, x, y);
        let background: Vec<[f32; 3]> = (0..width * height)
            .into_par_iter()
            .map(|i| {
                let (x, y) = (i % width, i / width);
                let id = centre[i].0;
                let differs = (x > 0 && centre[i - 1].0 != id)
                    || (x + 1 < width && centre[i + 1].0 != id)
                    || (y > 0 && centre[i - width].0 != id)
                    || (y + 1 < height && centre[i + width].0 != id);
                if !differs {
                    return centre[i].1;
                }
                let mut acc = [0.0f32; 3];
                let n = EDGE_SUPERSAMPLING;
                let weight = 1.0 / (n * n) as f32;
                for sy in 0..n {
                    for sx in 0..n {
                        let fx = x as f64 + (sx as f64 + 0.5) / n as f64 - 0.5;
                        let fy = y as f64 + (sy as f64 + 0.5) / n as f64 - 0.5;
                        let c = sample(&ray_at(fx, fy)).1;
                        for k in 0..3 {
                            acc[k] += c[k] * weight;
                        }
                    }
                }
                acc
            })
            .collect();
        let tone = (0..4096)
            .map(|i| {
                let v = i as f32 / 4095.0;
                (255.0 * v.powf(1.0 / 2.2) + 0.5).min(255.0) as u8
            })
            .collect();
        // Box–Muller on hashed uniforms: a fixed table, same for every run.
        let gauss = (0..65_536u64)
            .map(|i| {
                let u1 = unit(mix64(i * 2 + 1)).max(1e-12);
                let u2 = unit(mix64(i * 2 + 2));
                ((-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()) as f32
            })
            .collect();
        let sigma_lut = (0..1024)
            .map(|i| ((i as f32 + 0.5) / 1024.0 * FULL_WELL_E + READ_NOISE_E * READ_NOISE_E).sqrt())
            .collect();
        Self {
            camera,
            width,
            height,
            gauss,
            sigma_lut,
            dirty: Vec::new(),
            scratch: background.clone(),
            rays,
            background,
            tone,
            sensor,
            mosaic: Vec::new(),
            jpeg: None,
        }
    }

    /// The camera the frames are rendered through.
    pub fn camera(&self) -> &CameraModel {
        &self.camera
    }

    /// The unit ray at a sub-pixel position (bilinear in the ray table).
    fn ray_at(&self, x: f64, y: f64) -> Vector3<f64> {
        bilinear_ray(&self.rays, self.width, self.height, x, y)
    }

    /// Pixel bounding box (x0, y0, x1, y1), exclusive ends, of the torch.
    fn torch_bbox(
        &self,
        torch: &TorchModel,
        pose: &nalgebra::Isometry3<f64>,
    ) -> Option<(usize, usize, usize, usize)> {
        let h = torch.body_half_mm;
        let mut pts = Vec::with_capacity(24);
        for sx in [-1.0, 1.0] {
            for sy in [-1.0, 1.0] {
                for z in [0.0, -2.0 * h.z] {
                    pts.push(Point3::new(sx * h.x, sy * h.y, z));
                }
            }
        }
        let r = torch.nozzle_radius_mm;
        for p in [torch.nozzle_start, torch.tip] {
            for d in [Vector3::x(), Vector3::y(), Vector3::z()] {
                pts.push(p + d * r);
                pts.push(p - d * r);
            }
        }
        let (mut x0, mut y0, mut x1, mut y1) = (f64::MAX, f64::MAX, f64::MIN, f64::MIN);
        for p in pts {
            let pc = pose.transform_point(&p);
            let px = self.camera.project(&pc).ok()?;
            x0 = x0.min(px.x);
            y0 = y0.min(px.y);
            x1 = x1.max(px.x);
            y1 = y1.max(px.y);
        }
        let margin = 3.0;
        let cl = |v: f64, hi: usize| v.clamp(0.0, hi as f64) as usize;
        let b = (
            cl(x0 - margin, self.width),
            cl(y0 - margin, self.height),
            cl(x1 + margin + 1.0, self.width),
            cl(y1 + margin + 1.0, self.height),
        );
        (b.0 < b.2 && b.1 < b.3).then_some(b)
    }

    fn render_torch(&mut self, scene: &SceneView, texture_seed: u64) {
        let Some(pose) = scene.cam_from_torch else {
            return;
        };
        let Some((x0, y0, x1, y1)) = self.torch_bbox(scene.torch, &pose) else {
            return;
        };
        let bw = x1 - x0;
        let local_origin = pose.inverse_transform_point(&Point3::origin());
        let to_cam = *pose.rotation.to_rotation_matrix().matrix();
        let to_torch = to_cam.transpose();
        let cast =
            |d: &Vector3<f64>| scene.intersect_torch_prepared(&local_origin, &to_torch, &to_cam, d);
        // Pass 1: one ray per pixel centre.
        let this = &*self;
        let centre: Vec<(u8, [f32; 3])> = (y0..y1)
            .into_par_iter()
            .flat_map_iter(|y| {
                (x0..x1).map(move |x| {
                    let r = this.rays[y * this.width + x];
                    let d = Vector3::new(f64::from(r[0]), f64::from(r[1]), f64::from(r[2]));
                    match cast(&d) {
                        Some(h) => (h.material as u8, shade(&h, &d, texture_seed)),
                        None => (NONE_ID, [0.0; 3]),
                    }
                })
            })
            .collect();
        // Pass 2: supersample 3×3 where a neighbour differs.
        let rows: Vec<Vec<Option<[f32; 3]>>> = (y0..y1)
            .into_par_iter()
            .map(|y| {
                let j = y - y0;
                (x0..x1)
                    .map(|x| {
                        let i = x - x0;
                        let id = centre[j * bw + i].0;
                        let differs =
                            [(0i64, -1i64), (0, 1), (-1, 0), (1, 0)]
                                .iter()
                                .any(|&(dx, dy)| {
                                    let (ni, nj) = (i as i64 + dx, j as i64 + dy);
                                    ni >= 0
                                        && nj >= 0
                                        && (ni as usize) < bw
                                        && (nj as usize) < (y1 - y0)
                                        && centre[nj as usize * bw + ni as usize].0 != id
                                });
                        if !differs {
                            return (id != NONE_ID).then_some(centre[j * bw + i].1);
                        }
                        let bg = this.background[y * this.width + x];
                        let mut acc = [0.0f32; 3];
                        for sy in 0..3 {
                            for sx in 0..3 {
                                let fx = x as f64 + (f64::from(sx) + 0.5) / 3.0 - 0.5;
                                let fy = y as f64 + (f64::from(sy) + 0.5) / 3.0 - 0.5;
                                let d = this.ray_at(fx, fy);
                                let c = cast(&d).map_or(bg, |h| shade(&h, &d, texture_seed));
                                for k in 0..3 {
                                    acc[k] += c[k];
                                }
                            }
                        }
                        Some(acc.map(|v| v / 9.0))
                    })
                    .collect()
            })
            .collect();
        self.dirty.push((x0, y0, x1, y1));
        for (j, row) in rows.into_iter().enumerate() {
            let base = (y0 + j) * self.width + x0;
            for (i, v) in row.into_iter().enumerate() {
                if let Some(v) = v {
                    self.scratch[base + i] = v;
                }
            }
        }
    }

    fn add_blob(&mut self, b: &Blob) {
        // Reach where the blob falls below 1e-3 of one grey level.
        let peak = b.peak_rgb.iter().fold(0.0f32, |m, v| m.max(*v)).max(1e-6);
        let reach = (b.sigma_px * (2.0 * f64::from(peak / 1e-3).ln()).max(1.0).sqrt()).max(2.0);
        let (cx, cy) = (b.center.x, b.center.y);
        let x0 = (cx - reach).floor().max(0.0) as usize;
        let y0 = (cy - reach).floor().max(0.0) as usize;
        let x1 = ((cx + reach).ceil().max(0.0) as usize + 1).min(self.width);
        let y1 = ((cy + reach).ceil().max(0.0) as usize + 1).min(self.height);
        if x0 >= x1 || y0 >= y1 {
            return;
        }
        self.dirty.push((x0, y0, x1, y1));
        // Separable: exp(−(dx² + dy²)/2σ²) = gx·gy.
        let inv = 1.0 / (2.0 * b.sigma_px * b.sigma_px);
        let gx: Vec<f32> = (x0..x1)
            .map(|x| (-(x as f64 - cx).powi(2) * inv).exp() as f32)
            .collect();
        for y in y0..y1 {
            let gy = (-(y as f64 - cy).powi(2) * inv).exp() as f32;
            let row = &mut self.scratch[y * self.width + x0..y * self.width + x1];
            let w = [b.peak_rgb[0] * gy, b.peak_rgb[1] * gy, b.peak_rgb[2] * gy];
            for (p, g) in row.iter_mut().zip(&gx) {
                p[0] += w[0] * g;
                p[1] += w[1] * g;
                p[2] += w[2] * g;
            }
        }
    }

    /// Renders one frame into `out` (resized if needed).
    pub fn render(
        &mut self,
        scene: &SceneView,
        inputs: &FrameInputs,
        texture_seed: u64,
        out: &mut Image,
    ) {
        // Restore only what the last frame changed.
        for (x0, y0, x1, y1) in std::mem::take(&mut self.dirty) {
            for y in y0..y1 {
                let r = y * self.width;
                self.scratch[r + x0..r + x1].copy_from_slice(&self.background[r + x0..r + x1]);
            }
        }
        self.render_torch(scene, texture_seed);
        if let Some(spot) = &inputs.spot {
            for b in spot.blobs() {
                self.add_blob(&b);
            }
        }
        for b in &inputs.blobs {
            self.add_blob(b);
        }
        if out.width as usize != self.width || out.height as usize != self.height {
            *out = Image::new(self.width as u32, self.height as u32);
        }
        let width = self.width;
        let height = self.height;
        let scale = inputs.scene_light * inputs.exposure_gain * ELECTRONS_PER_UNIT;
        let gain = inputs.gain;
        let noise = inputs.noise;
        let frame_key = mix64(inputs.seed ^ mix64(inputs.seq));
        let haze = inputs.haze.as_ref();
        let tone = &self.tone;
        let gauss = &self.gauss;
        let sigma_lut = &self.sigma_lut;
        let scratch = &self.scratch;
        let bayer = self.sensor.bayer;
        // Linear radiance of channel `c` (0 R, 1 G, 2 B) → an 8-bit value,
        // with shot and read noise drawn from the 16-bit slice `k` of `h`.
        // The 12-bit raw value the sensor's ADC reads (linear light).
        let raw = |l: f32, h: u64, k: usize| -> u16 {
            let mut e = (l * scale).max(0.0);
            if noise {
                let n = gauss[((h >> (16 * k)) & 0xFFFF) as usize];
                let bin = ((e * (1024.0 / FULL_WELL_E)) as usize).min(1023);
                e += sigma_lut[bin] * n;
            }
            let dn = (e.clamp(0.0, FULL_WELL_E) * gain / FULL_WELL_E).min(1.0);
            ((dn * 4095.0) as u16).min(4095)
        };
        let expose = |l: f32, h: u64, k: usize| -> u8 { tone[usize::from(raw(l, h, k))] };
        let mosaic = &mut self.mosaic;
        mosaic.resize(if bayer { width * height } else { 0 }, 0);
        let mut rows: Vec<(&mut [u16], &mut [u8])> = if bayer {
            mosaic.chunks_mut(width).map(|m| (m, &mut [][..])).collect()
        } else {
            out.data
                .chunks_mut(width * 3)
                .map(|r| (&mut [][..], r))
                .collect()
        };
        rows.par_iter_mut()
            .enumerate()
            .for_each(|(y, (mono, bgr))| {
                let src = &scratch[y * width..(y + 1) * width];
                // Haze row interpolation set-up.
                let hz = haze.map(|h| {
                    let gy = y as f32 / height as f32 * (h.rows - 1) as f32;
                    let r0 = (gy as usize).min(h.rows - 2);
                    (h, r0, gy - r0 as f32)
                });
                let row_key = mix64(frame_key ^ (y as u64));
                for x in 0..width {
                    let mut l = src[x];
                    if let Some((h, r0, fy)) = hz {
                        let gx = x as f32 / width as f32 * (h.cols - 1) as f32;
                        let c0 = (gx as usize).min(h.cols - 2);
                        let fx = gx - c0 as f32;
                        let t = |r: usize, c: usize| h.transmission[r * h.cols + c];
                        let tr = (t(r0, c0) * (1.0 - fx) + t(r0, c0 + 1) * fx) * (1.0 - fy)
                            + (t(r0 + 1, c0) * (1.0 - fx) + t(r0 + 1, c0 + 1) * fx) * fy;
                        l = l.map(|v| v * tr + h.airlight * (1.0 - tr));
                    }
                    // One hash per pixel: 16-bit indices into the normal table.
                    let h = if noise { mix64(row_key ^ x as u64) } else { 0 };
                    if bayer {
                        // RGGB colour filter array: one channel per photosite.
                        mono[x] = raw(l[bayer_channel(x, y)], h, 0);
                    } else {
                        // RGB radiance → BGR bytes.
                        for (k, &c) in [2usize, 1, 0].iter().enumerate() {
                            bgr[x * 3 + k] = expose(l[c], h, k);
                        }
                    }
                }
            });
        drop(rows);
        if bayer && let Err(e) = demosaic(&self.mosaic, width, height, &self.tone, out) {
            tracing::warn!(
                "simulated camera: demosaicing failed ({e}); frame left black",
                e = crate::util::Chain(&e)
            );
        }
        self.jpeg = None;
        if self.sensor.mjpg_quality > 0 {
            match mjpg_round_trip(out, self.sensor.mjpg_quality) {
                Ok((decoded, bytes)) => {
                    *out = decoded;
                    self.jpeg = Some(bytes.into());
                }
                Err(e) => {
                    tracing::warn!(
                        "simulated camera: MJPG coding failed ({e}); raw frame kept",
                        e = crate::util::Chain(&e)
                    )
                }
            }
        }
    }
}

/// The colour filter over photosite (x, y) of the RGGB mosaic: 0 R, 1 G, 2 B.
fn bayer_channel(x: usize, y: usize) -> usize {
    match (y % 2, x % 2) {
        (0, 0) => 0,
        (1, 1) => 2,
        _ => 1,
    }
}

/// A raw RGGB mosaic → 8-bit BGR as a camera's ISP does it: OpenCV's
/// bilinear demosaicing on the linear raw values, then the tone curve
/// (`tone`, indexed by the 12-bit value) that encodes the output.
fn demosaic(
    mosaic: &[u16],
    width: usize,
    height: usize,
    tone: &[u8],
    out: &mut Image,
) -> opencv::Result<()> {
    use opencv::prelude::*;
    let flat = opencv::core::Mat::from_slice(mosaic)?;
    let raw = flat.reshape(1, height as i32)?;
    let mut bgr = opencv::core::Mat::default();
    // OpenCV names Bayer patterns by the second row's second and third
    // pixels: RGGB starting at (0, 0) is its "BG".
    opencv::imgproc::cvt_color_def(&raw, &mut bgr, opencv::imgproc::COLOR_BayerBG2BGR)?;
    let values = bgr.data_typed::<opencv::core::Vec3w>()?;
    if values.len() * 3 != width * height * 3 || out.data.len() != width * height * 3 {
        return Err(opencv::Error::new(
            opencv::core::StsBadSize,
            format!(
                "demosaiced {} pixels, expected {}",
                values.len(),
                width * height
            ),
        ));
    }
    let last = tone.len() - 1;
    out.data
        .par_chunks_mut(width * 3)
        .zip(values.par_chunks(width))
        .for_each(|(row, vals)| {
            for (px, v) in row.chunks_exact_mut(3).zip(vals) {
                for k in 0..3 {
                    px[k] = tone[usize::from(v[k]).min(last)];
                }
            }
        });
    Ok(())
}

/// What a UVC camera's MJPG stream does to a frame: JPEG at `quality` with
/// 4:2:0 chroma, decoded by the host; the link's bytes with it.
fn mjpg_round_trip(img: &Image, quality: u8) -> opencv::Result<(Image, Vec<u8>)> {
    let bytes = crate::vision::composite::encode_jpeg(img, i32::from(quality))?;
    let decoded = crate::vision::composite::decode_jpeg(&bytes)?;
    Ok((decoded, bytes))
}

impl Renderer {
    /// The MJPG link's bytes of the frame rendered last (`None` when the
    /// link delivers raw frames or the coding failed).
    pub fn last_jpeg(&self) -> Option<std::sync::Arc<[u8]>> {
        self.jpeg.clone()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_rggb_mosaic_demosaics_to_its_colour() {
        let (w, h) = (16, 12);
        let rgb = [3200u16, 1600, 480];
        let mosaic: Vec<u16> = (0..w * h)
            .map(|i| rgb[bayer_channel(i % w, i / w)])
            .collect();
        // A linear tone curve to 8 bits: the raw value / 16.
        let tone: Vec<u8> = (0..4096).map(|v| (v / 16) as u8).collect();
        let mut out = Image::new(w as u32, h as u32);
        demosaic(&mosaic, w, h, &tone, &mut out).unwrap();
        let i = (6 * w + 7) * 3;
        assert_eq!(
            &out.data[i..i + 3],
            &[30, 100, 200],
            "BGR of a flat RGB patch, through the tone curve"
        );
    }
}
