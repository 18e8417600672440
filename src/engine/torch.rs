//! The torch as the engine knows it, in the torch frame F of the tool
//! calibration (the sticker frame of `calibration::tool`): the fiducials,
//! the tip, and the ArUco tags' corners carried over from the face drawing
//! in the station file. Uncalibrated, F is the face frame itself.

use nalgebra::{Isometry3, Point2, Point3, Vector3};

use super::error::PipelineError;
use crate::calibration::set::CalibrationSet;
use crate::calibration::tool::order_fiducials;
use crate::config::TorchConfig;
use crate::geometry::pose::FaceInBody;
use crate::geometry::torch::fit_rigid;

/// A tool calibration whose fiducials are further than this from the
/// station file's torch drawing (RMS after the best rigid fit, mm) belongs
/// to another torch: ten times the stickers' ±0.3 mm placement tolerance
/// (docs/SIMULATOR.md), far beyond what a calibration of the drawn torch
/// measures (0.4 mm layout RMS, docs/RESULTS.md).
const WRONG_TORCH_RMS_MM: f64 = 3.0;

/// One tag: id and its corners in F, in the order ArUco reports them.
#[derive(Debug, Clone, PartialEq)]
pub struct TagGeometry {
    /// ArUco marker id.
    pub id: i32,
    /// Corners in F, mm.
    pub corners: [Point3<f64>; 4],
}

/// Fiducials, tip and tags in the torch frame F.
#[derive(Debug, Clone, PartialEq)]
pub struct TorchGeometry {
    /// Sticker centres in F, in the tool calibration's order: the face
    /// drawing fitted onto the calibrated layout.
    pub fiducials: Vec<Point3<f64>>,
    /// The nozzle tip in F, mm.
    pub tip: Point3<f64>,
    /// Where the nozzle leaves the body in F, mm: the drawing's, carried
    /// into F (the tool calibration measures the tip, not the nozzle's
    /// root).
    pub nozzle_base: Point3<f64>,
    /// The ArUco tags on the face.
    pub tags: Vec<TagGeometry>,
    /// The fiducial face (stickers and tags lie on it), in F.
    pub face: FaceInBody,
    /// OpenCV ArUco dictionary of the tags (`DICT_6X6_250`).
    pub dictionary: String,
    /// Whether fiducials and tip come from a tool calibration.
    pub calibrated: bool,
    /// σ of each fiducial coordinate in F (x, y in the face, z out of it), mm.
    pub fiducial_sigma_mm: [f64; 3],
    /// σ of each tag's placement: (centre mm, turn rad, print scale).
    pub tag_sigma: TagSigma,
    /// Whether the tags' corners are the tool calibration's measurement
    /// (as stuck on) rather than the drawing's.
    pub tags_measured: bool,
    /// Whether the stickers' places in the face are the tool calibration's
    /// measurement (as built) rather than the drawing's.
    pub fiducials_measured: bool,
}

/// The 1σ of a tag as stuck on against the drawing (uniform tolerances: t/√3).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TagSigma {
    /// Of the centre, each in-face coordinate, mm.
    pub centre_mm: f64,
    /// Of the turn about the face normal, rad.
    pub turn_rad: f64,
    /// Of the print scale (a fraction).
    pub scale: f64,
}

/// The face drawing's stickers in the order an upright torch shows them
/// (face x runs right-to-left on screen, y downwards).
fn drawn_in_view_order(config: &TorchConfig) -> Vec<Point3<f64>> {
    let seen: Vec<Point2<f64>> = config
        .stickers_mm
        .iter()
        .map(|p| Point2::new(-p[0], p[1]))
        .collect();
    order_fiducials(&seen)
        .into_iter()
        .map(|i| Point3::new(config.stickers_mm[i][0], config.stickers_mm[i][1], 0.0))
        .collect()
}

impl TorchGeometry {
    /// From the calibrations in force and the face drawing.
    pub fn new(config: &TorchConfig, cal: &CalibrationSet) -> Result<Self, PipelineError> {
        let drawn = drawn_in_view_order(config);
        let uniform = |t: f64| t.abs() / 3f64.sqrt();
        let drawing_sigma = uniform(config.sticker_tolerance_mm);
        let mut fiducial_sigma_mm = [drawing_sigma; 3];
        let mut fiducials_measured = false;
        let (f_from_face, fiducials, calibrated) = match &cal.fiducials_in_torch {
            Some(f) if f.len() == drawn.len() => {
                let fit = fit_rigid(&drawn, f)
                    .map_err(|e| PipelineError::ToolFit(crate::util::chain(&e)))?;
                if fit.rms_mm > WRONG_TORCH_RMS_MM {
                    return Err(PipelineError::WrongTorch { rms_mm: fit.rms_mm });
                }
                let placed = match cal.tool_uncertainty.fiducials_std_mm {
                    // The measured layout is surer than the drawing: each
                    // sticker where the calibration found it in the face,
                    // on the face's plane (its height off the plane is the
                    // ranges' and far less sure than its place in it).
                    Some(s) if s < drawing_sigma => {
                        fiducials_measured = true;
                        fiducial_sigma_mm = [s, s, drawing_sigma];
                        let normal = fit.measured_from_model.rotation * Vector3::z();
                        let origin = fit.measured_from_model.transform_point(&Point3::origin());
                        f.iter()
                            .map(|p| p - normal * (p - origin).dot(&normal))
                            .collect()
                    }
                    // The drawing carried into F: exactly planar (as the
                    // face is), within the calibration's noise of the
                    // measured layout.
                    _ => drawn
                        .iter()
                        .map(|p| fit.measured_from_model.transform_point(p))
                        .collect(),
                };
                (fit.measured_from_model, placed, true)
            }
            _ => (Isometry3::identity(), drawn, false),
        };
        // The tags as the tool calibration measured them, when it measured
        // every tag of the drawing (their σ from the measurement); else the
        // drawing's, with the drawing's tolerances.
        let measured: Option<Vec<TagGeometry>> = calibrated
            .then(|| {
                config
                    .tags
                    .iter()
                    .map(|t| {
                        let m = cal.tags_in_torch.iter().find(|m| m.id == t.id)?;
                        Some(TagGeometry {
                            id: t.id,
                            corners: m.corners_in_torch_mm.map(Point3::from),
                        })
                    })
                    .collect()
            })
            .flatten();
        let tag_sigma = match &measured {
            Some(_) => {
                let std = cal
                    .tags_in_torch
                    .iter()
                    .map(|t| t.std_mm)
                    .fold(0.0, f64::max);
                let half_diagonal = config
                    .tags
                    .iter()
                    .map(|t| t.side_mm / std::f64::consts::SQRT_2)
                    .fold(f64::INFINITY, f64::min);
                TagSigma {
                    centre_mm: std,
                    turn_rad: std / half_diagonal,
                    scale: std / half_diagonal,
                }
            }
            None => TagSigma {
                centre_mm: uniform(config.tag_tolerance_mm),
                turn_rad: uniform(config.tag_turn_tolerance_deg).to_radians(),
                scale: uniform(config.tag_scale_tolerance),
            },
        };
        let tags_measured = measured.is_some();
        let drawn_tags = config
            .tags
            .iter()
            .map(|t| {
                let h = t.side_mm / 2.0;
                let [cx, cy] = t.center_mm;
                // ArUco's corner order as the face shows it (upright torch).
                let c = [(-h, h), (h, h), (h, -h), (-h, -h)].map(|(dx, dy)| {
                    f_from_face.transform_point(&Point3::new(cx + dx, cy + dy, 0.0))
                });
                TagGeometry {
                    id: t.id,
                    corners: c,
                }
            })
            .collect();
        let tags = measured.unwrap_or(drawn_tags);
        Ok(Self {
            fiducials,
            tip: cal.tip_in_torch,
            nozzle_base: f_from_face.transform_point(&Point3::from(config.nozzle_base_mm)),
            tags,
            face: FaceInBody {
                point: f_from_face.transform_point(&Point3::origin()),
                normal: f_from_face.rotation * Vector3::z_axis(),
            },
            dictionary: config.aruco_dictionary.clone(),
            calibrated,
            fiducial_sigma_mm,
            tag_sigma,
            tags_measured,
            fiducials_measured,
        })
    }
}
