//! The YOLO laser-spot detector on ONNX Runtime: any Ultralytics
//! YOLOv8/YOLO11 detection export (input `[1,3,H,W]` RGB in 0–1, output
//! `[1, 4+nc, N]`, no NMS in the graph). Two modes: acquisition over the
//! whole frame (tiles at native resolution, or one letterboxed pass when the
//! model input is larger than the frame) and tracking on a square ROI.
//! Boxes are decoded, filtered by confidence and class, suppressed (NMS) and
//! their centres refined to subpixel precision.

use std::path::Path;

use ort::session::Session;
use ort::value::{TensorRef, ValueType};

use super::spot::{Roi, SpotDetection, nms, refine_centroid};
use crate::frame::Image;

/// Why the YOLO detector cannot run.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum YoloError {
    /// ONNX Runtime or the model could not be loaded.
    #[error("YOLO unavailable: {0}")]
    Unavailable(String),
    /// The model's input or output tensor is not a YOLO detection head's.
    #[error("model {path}: {what} has shape {actual:?}, expected {expected}")]
    Shape {
        /// The model file.
        path: String,
        /// Which tensor (`input` or `output`).
        what: &'static str,
        /// The shape expected.
        expected: &'static str,
        /// The shape found.
        actual: Vec<i64>,
    },
    /// Running the model failed.
    #[error("YOLO inference failed: {0}")]
    Inference(String),
}

/// Detector settings.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct YoloParams {
    /// Smallest confidence kept, 0–1.
    pub confidence: f32,
    /// Non-maximum suppression: boxes overlapping a better one by more than this IoU are dropped.
    pub iou: f64,
    /// Keep only this class (the laser is class 0); `None` keeps all.
    pub class: Option<usize>,
    /// ONNX Runtime intra-op threads.
    pub threads: usize,
}

impl Default for YoloParams {
    fn default() -> Self {
        Self {
            confidence: 0.25,
            iou: 0.45,
            class: Some(0),
            threads: 1,
        }
    }
}

/// A loaded model and its input geometry.
pub struct YoloDetector {
    session: Session,
    input_name: String,
    /// Model input height and width, px.
    pub input_hw: (usize, usize),
    /// Classes the model detects.
    pub classes: usize,
    /// The detector's settings.
    pub params: YoloParams,
    buf: Vec<f32>,
}

/// 8-bit value → 0–1 float.
fn unit_lut() -> &'static [f32; 256] {
    static LUT: std::sync::OnceLock<[f32; 256]> = std::sync::OnceLock::new();
    LUT.get_or_init(|| std::array::from_fn(|i| i as f32 / 255.0))
}

fn tensor_shape(t: &ValueType) -> Option<Vec<i64>> {
    match t {
        ValueType::Tensor { shape, .. } => Some(shape.iter().copied().collect()),
        _ => None,
    }
}

/// How a crop of the image maps onto the model input.
#[derive(Debug, Clone, Copy)]
struct Letterbox {
    x0: f64,
    y0: f64,
    w: usize,
    h: usize,
    scale: f64,
    pad_x: f64,
    pad_y: f64,
}

impl YoloDetector {
    /// Loads a model; checks the ONNX Runtime library and the model's shapes.
    pub fn load(model: &Path, params: YoloParams) -> Result<Self, YoloError> {
        let env = super::runtime::environment()
            .map_err(|e| YoloError::Unavailable(crate::util::chain(&e)))?;
        if !model.is_file() {
            return Err(YoloError::Unavailable(format!(
                "model {} does not exist",
                model.display()
            )));
        }
        let session = Session::builder(env)
            .and_then(|b| {
                b.with_optimization_level(ort::session::builder::GraphOptimizationLevel::All)
                    .map_err(Into::into)
            })
            .and_then(|b| b.with_inter_threads(1).map_err(Into::into))
            .and_then(|b| b.with_intra_threads(params.threads).map_err(Into::into))
            // No spin-waiting between runs: on a two-core station the spare
            // intra-op thread would spin on the core the renderer and the
            // engine need (docs/PERFORMANCE.md, "ONNX Runtime's threads").
            .and_then(|b| b.with_intra_op_spinning(false).map_err(Into::into))
            .and_then(|b| b.with_inter_op_spinning(false).map_err(Into::into))
            .and_then(|mut b| b.commit_from_file(model))
            .map_err(|e| {
                YoloError::Unavailable(format!(
                    "cannot load {}: {e}",
                    model.display(),
                    e = crate::util::Chain(&e)
                ))
            })?;
        let path = model.display().to_string();
        let input = session
            .inputs()
            .first()
            .ok_or_else(|| YoloError::Unavailable(format!("model {path} has no input")))?;
        let ishape = tensor_shape(input.dtype()).unwrap_or_default();
        let input_name = input.name().to_owned();
        if ishape.len() != 4 || ishape[1] != 3 || !(ishape[0] == 1 || ishape[0] == -1) {
            return Err(YoloError::Shape {
                path,
                what: "input",
                expected: "[1, 3, H, W]",
                actual: ishape,
            });
        }
        // Dynamic spatial size: run at 320 (the tracking ROI).
        let dim = |d: i64| if d > 0 { d as usize } else { 320 };
        let input_hw = (dim(ishape[2]), dim(ishape[3]));
        let output = session
            .outputs()
            .first()
            .ok_or_else(|| YoloError::Unavailable(format!("model {path} has no output")))?;
        let oshape = tensor_shape(output.dtype()).unwrap_or_default();
        if oshape.len() != 3 || oshape[1] < 5 || (oshape[2] > 0 && oshape[2] < oshape[1]) {
            return Err(YoloError::Shape {
                path,
                what: "output",
                expected: "[1, 4+nc, N] (Ultralytics detection export without NMS)",
                actual: oshape,
            });
        }
        let classes = (oshape[1] - 4) as usize;
        Ok(Self {
            session,
            input_name,
            input_hw,
            classes,
            params,
            buf: Vec::new(),
        })
    }

    /// Tracking mode: detections inside a square ROI.
    pub fn detect_roi(&mut self, img: &Image, roi: Roi) -> Result<Vec<SpotDetection>, YoloError> {
        let lb = self.letterbox(
            f64::from(roi.x0),
            f64::from(roi.y0),
            roi.size as usize,
            roi.size as usize,
        );
        let mut dets = self.run_crop(img, lb)?;
        dets = nms(dets, self.params.iou);
        Ok(self.refine(img, dets))
    }

    /// Acquisition mode: the whole frame.
    pub fn detect_full(&mut self, img: &Image) -> Result<Vec<SpotDetection>, YoloError> {
        let (mh, mw) = self.input_hw;
        let (w, h) = (img.width as usize, img.height as usize);
        let mut dets = Vec::new();
        if mw >= w && mh >= h {
            let lb = self.letterbox(0.0, 0.0, w, h);
            dets = self.run_crop(img, lb)?;
        } else {
            let overlap = 32;
            let starts = |extent: usize, tile: usize| -> Vec<usize> {
                if extent <= tile {
                    return vec![0];
                }
                let step = tile - overlap;
                let mut v: Vec<usize> = (0..)
                    .map(|i| i * step)
                    .take_while(|s| s + tile < extent)
                    .collect();
                v.push(extent - tile);
                v
            };
            let (tw, th) = (mw.min(w), mh.min(h));
            for y0 in starts(h, th) {
                for x0 in starts(w, tw) {
                    let lb = self.letterbox(x0 as f64, y0 as f64, tw, th);
                    dets.extend(self.run_crop(img, lb)?);
                }
            }
        }
        dets = nms(dets, self.params.iou);
        Ok(self.refine(img, dets))
    }

    fn letterbox(&self, x0: f64, y0: f64, w: usize, h: usize) -> Letterbox {
        let (mh, mw) = self.input_hw;
        let scale = (mw as f64 / w as f64).min(mh as f64 / h as f64);
        Letterbox {
            x0,
            y0,
            w,
            h,
            scale,
            pad_x: (mw as f64 - w as f64 * scale) / 2.0,
            pad_y: (mh as f64 - h as f64 * scale) / 2.0,
        }
    }

    fn run_crop(&mut self, img: &Image, lb: Letterbox) -> Result<Vec<SpotDetection>, YoloError> {
        let (mh, mw) = self.input_hw;
        let plane = mh * mw;
        self.buf.clear();
        self.buf.resize(3 * plane, 114.0 / 255.0);
        let stride = img.width as usize;
        let inv = 1.0 / lb.scale;
        // Nearest source column for each model column (None: padding).
        let src = |m: usize, pad: f64, extent: usize, origin: f64, limit: usize| -> Option<usize> {
            let s = (m as f64 + 0.5 - pad) * inv - 0.5;
            if s < -0.5 || s >= extent as f64 - 0.5 {
                return None;
            }
            let v = (origin + s.round().clamp(0.0, extent as f64 - 1.0)) as usize;
            (v < limit).then_some(v)
        };
        let cols: Vec<Option<usize>> = (0..mw)
            .map(|mx| src(mx, lb.pad_x, lb.w, lb.x0, img.width as usize))
            .collect();
        let to_f = unit_lut();
        for my in 0..mh {
            let Some(iy) = src(my, lb.pad_y, lb.h, lb.y0, img.height as usize) else {
                continue;
            };
            let row = &img.data[iy * stride * 3..(iy + 1) * stride * 3];
            let (r_out, rest) = self.buf[my * mw..].split_at_mut(plane);
            let (g_out, b_out) = rest.split_at_mut(plane);
            for (mx, c) in cols.iter().enumerate() {
                if let Some(ix) = *c {
                    let i = ix * 3;
                    r_out[mx] = to_f[row[i + 2] as usize];
                    g_out[mx] = to_f[row[i + 1] as usize];
                    b_out[mx] = to_f[row[i] as usize];
                }
            }
        }
        let tensor = TensorRef::from_array_view(([1usize, 3, mh, mw], &self.buf[..]))
            .map_err(|e| YoloError::Inference(crate::util::chain(&e)))?;
        let outputs = self
            .session
            .run(ort::inputs![self.input_name.as_str() => tensor])
            .map_err(|e| YoloError::Inference(crate::util::chain(&e)))?;
        let (shape, data) = outputs[0]
            .try_extract_tensor::<f32>()
            .map_err(|e| YoloError::Inference(crate::util::chain(&e)))?;
        let dims: Vec<i64> = shape.iter().copied().collect();
        if dims.len() != 3 || dims[1] as usize != 4 + self.classes {
            return Err(YoloError::Inference(format!(
                "output has shape {dims:?}, expected [1, {}, N]",
                4 + self.classes
            )));
        }
        let n = dims[2] as usize;
        let at = |row: usize, i: usize| data[row * n + i];
        let mut dets = Vec::new();
        for i in 0..n {
            let (mut best, mut best_c) = (f32::MIN, 0);
            for c in 0..self.classes {
                let s = at(4 + c, i);
                if s > best {
                    best = s;
                    best_c = c;
                }
            }
            if best < self.params.confidence || self.params.class.is_some_and(|c| c != best_c) {
                continue;
            }
            let to_img_x = |v: f32| (f64::from(v) - lb.pad_x) / lb.scale + lb.x0;
            let to_img_y = |v: f32| (f64::from(v) - lb.pad_y) / lb.scale + lb.y0;
            dets.push(SpotDetection {
                x: to_img_x(at(0, i)),
                y: to_img_y(at(1, i)),
                w: f64::from(at(2, i)) / lb.scale,
                h: f64::from(at(3, i)) / lb.scale,
                score: f64::from(best),
            });
        }
        Ok(dets)
    }

    /// Refines the centres of the best few detections (the engine uses the
    /// top one); the rest keep their box centres.
    fn refine(&self, img: &Image, dets: Vec<SpotDetection>) -> Vec<SpotDetection> {
        dets.into_iter()
            .enumerate()
            .map(|(i, d)| {
                if i >= 8 {
                    return d;
                }
                let radius = (d.w.max(d.h) / 2.0).clamp(3.0, 12.0);
                match refine_centroid(img, d.center(), radius) {
                    Some(c) if (c - d.center()).norm() <= radius => SpotDetection {
                        x: c.x,
                        y: c.y,
                        ..d
                    },
                    _ => d,
                }
            })
            .collect()
    }
}
