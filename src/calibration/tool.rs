//! Torch tool (nozzle) calibration: the paper's method (three fiducials and
//! a measured tip D give `G = (u, v, w)`) and pivot calibration (the torch
//! turned about its fixed tip), both on fiducials the station measures
//! itself — the four stickers found by colour and ranged by the laser —
//! with the file they are saved in.
//!
//! Torch frame: `TorchFrame::from_fiducials(F0, F1, F2)` of the stickers
//! ordered by their angle about their centroid in the image, starting at the
//! top left and turning clockwise on screen (image y points down). The
//! order holds while the torch is turned less than 45° about the view axis.

use nalgebra::{Isometry3, Point2, Point3};
use serde::{Deserialize, Serialize};

use crate::devices::DeviceError;
use crate::geometry::CameraModel;
use crate::geometry::GeometryError;
use crate::geometry::torch::{PivotFit, TorchFrame, fit_rigid, pivot_calibration};
use crate::station::Station;
use crate::vision::aruco::{ArucoDetector, ArucoMarker};
use crate::vision::color::{self, ColorParams};

use super::files::FieldProblem;
use super::measure::{Ranger, frame_after};
use super::technician::TechnicianError;

/// The tool calibration file (`calib/tool.toml`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ToolCalibration {
    /// Version of this file's layout ([`super::files::SCHEMA_VERSION`]).
    pub schema_version: u32,
    /// When it was made, RFC 3339 (UTC).
    pub created: String,
    /// "paper" or "pivot".
    pub method: String,
    /// Tip G in the torch frame, mm.
    pub tip_in_torch_mm: [f64; 3],
    /// The fiducials (sticker centres) in the torch frame, in frame order, mm.
    pub fiducials_in_torch_mm: Vec<[f64; 3]>,
    /// RMS of the pivot fit (0 for the paper's one-pose method), mm.
    pub rms_mm: f64,
    /// RMS of the fiducials about their rigid layout over the poses, mm.
    pub layout_rms_mm: f64,
    /// Torch poses the fit used.
    pub poses: usize,
    /// Standard deviation of each coordinate of the tip, mm (from the fit's
    /// residuals), when known.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub tip_std_mm: Option<[f64; 3]>,
    /// Standard deviation of each fiducial coordinate of the layout, mm
    /// (the layout RMS over √poses), when known.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub fiducials_std_mm: Option<f64>,
    /// The sticker detector's measured precision: the frame-to-frame
    /// scatter of one sticker centroid on the still torch, px.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub sticker_sigma_px: Option<f64>,
    /// How much longer the rangefinder reads on a sticker than on the bare
    /// metal the range calibration used, mm, with its σ: the pivot point
    /// (found through the stickers' ranges) against the resting hole's
    /// centre (found through the plate's), along the beam. `None`: not
    /// measured (the paper's method, or no plate calibration).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub sticker_range_bias_mm: Option<[f64; 2]>,
    /// The ArUco tags as stuck on, measured from the pivot views (none in
    /// files from before they were measured).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub tags: Vec<ToolTag>,
}

/// One ArUco tag as the tool calibration measured it in the torch frame.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ToolTag {
    /// Marker id.
    pub id: i32,
    /// Its corners in the torch frame, in ArUco's order, mm.
    pub corners_in_torch_mm: [[f64; 3]; 4],
    /// Standard error of each corner coordinate (pooled over the corners), mm.
    pub std_mm: f64,
    /// Views the tag was seen in.
    pub views: usize,
    /// RMS of the corners' reprojection over those views, px.
    pub rms_px: f64,
}

impl ToolCalibration {
    /// The tip G in the torch frame, mm.
    pub fn tip_in_torch(&self) -> Point3<f64> {
        Point3::from(self.tip_in_torch_mm)
    }

    /// The fiducials in the torch frame, in frame order, mm.
    pub fn fiducials_in_torch(&self) -> Vec<Point3<f64>> {
        self.fiducials_in_torch_mm
            .iter()
            .map(|p| Point3::from(*p))
            .collect()
    }

    /// Checks the values a loaded file carries.
    pub fn validate(&self) -> Result<(), FieldProblem> {
        if !self.tip_in_torch_mm.iter().all(|v| v.is_finite()) {
            return Err(FieldProblem::new(
                "tip_in_torch_mm",
                "expected finite numbers".into(),
            ));
        }
        if self.fiducials_in_torch_mm.len() < 3
            || !self
                .fiducials_in_torch_mm
                .iter()
                .flatten()
                .all(|v| v.is_finite())
        {
            return Err(FieldProblem::new(
                "fiducials_in_torch_mm",
                "expected three or more finite points".into(),
            ));
        }
        if !matches!(self.method.as_str(), "paper" | "pivot") {
            return Err(FieldProblem::new(
                "method",
                format!("expected \"paper\" or \"pivot\", found {:?}", self.method),
            ));
        }
        let sound = |t: &ToolTag| {
            let corners = t
                .corners_in_torch_mm
                .iter()
                .flatten()
                .all(|v| v.is_finite());
            corners && t.std_mm.is_finite() && t.std_mm >= 0.0
        };
        if let Some(t) = self.tags.iter().find(|t| !sound(t)) {
            return Err(FieldProblem::new(
                "tags",
                format!("tag {}: expected finite corners and a σ ≥ 0", t.id),
            ));
        }
        if self
            .sticker_range_bias_mm
            .is_some_and(|[b, s]| !(b.is_finite() && s.is_finite() && s >= 0.0))
        {
            return Err(FieldProblem::new(
                "sticker_range_bias_mm",
                "expected a finite bias and a σ ≥ 0".into(),
            ));
        }
        Ok(())
    }
}

/// Why a tool calibration failed.
#[derive(Debug, thiserror::Error)]
pub enum ToolCalError {
    /// A device (camera, galvo, rangefinder) failed.
    #[error(transparent)]
    Device(#[from] DeviceError),
    /// A fit (rigid layout, pivot) had no solution.
    #[error("tool calibration")]
    Geometry(#[from] GeometryError),
    /// Too few poses or fiducials measured, or a step refused (named in the message).
    #[error("tool calibration: {0}")]
    Failed(String),
    /// Putting the torch in the next pose did not happen (or was cancelled).
    #[error("tool calibration")]
    Technician(#[from] TechnicianError),
}

/// Orders sticker pixels by angle about their centroid, from the top left.
pub fn order_fiducials(pixels: &[Point2<f64>]) -> Vec<usize> {
    let n = pixels.len().max(1) as f64;
    let c = pixels
        .iter()
        .fold(Point2::origin(), |acc, p| acc + p.coords / n);
    let start = -0.75 * std::f64::consts::PI; // top left (image y down)
    let key = |p: &Point2<f64>| {
        let a = (p.y - c.y).atan2(p.x - c.x) - start;
        a.rem_euclid(std::f64::consts::TAU)
    };
    let mut idx: Vec<usize> = (0..pixels.len()).collect();
    idx.sort_by(|&a, &b| key(&pixels[a]).total_cmp(&key(&pixels[b])));
    idx
}

/// Frames over which each sticker centroid is averaged.
pub const CENTROID_FRAMES: usize = 8;

/// Finds the four stickers in fresh frames and ranges each: their 3D
/// centres in the camera frame, in frame order, or `None` when fewer than
/// four are seen or one cannot be ranged.
pub fn measure_fiducials(
    station: &mut Station,
    ranger: &Ranger<'_>,
    depth_guess_mm: f64,
    aruco: Option<&ArucoDetector>,
) -> Result<Option<MeasuredFiducials>, ToolCalError> {
    let t = station
        .rangefinder
        .single_shot(std::time::Duration::from_millis(500))?
        .timestamp;
    let frame = frame_after(station, t)?;
    let detect = |frame: &crate::devices::Frame| -> Result<Vec<Point2<f64>>, ToolCalError> {
        let mut markers = color::detect(&frame.image, &ColorParams::default()).map_err(|e| {
            ToolCalError::Failed(format!("colour detection: {e}", e = crate::util::Chain(&e)))
        })?;
        markers.truncate(4); // largest first
        Ok(markers.iter().map(|m| Point2::new(m.x, m.y)).collect())
    };
    let first = detect(&frame)?;
    if first.len() < 4 {
        return Ok(None);
    }
    let tags = match aruco {
        Some(a) => a.detect(&frame.image).map_err(|e| {
            ToolCalError::Failed(format!("ArUco detection: {e}", e = crate::util::Chain(&e)))
        })?,
        None => Vec::new(),
    };
    // Each centroid averaged over several frames of the still torch: one
    // frame's sensor noise and MJPG blocks move it by ~0.2 px.
    let mut sums: Vec<(Point2<f64>, f64)> = first.iter().map(|p| (*p, 1.0)).collect();
    let mut seen: Vec<Vec<Point2<f64>>> = first.iter().map(|p| vec![*p]).collect();
    for _ in 1..CENTROID_FRAMES {
        let frame = station
            .camera
            .next_frame(std::time::Duration::from_secs(2))?;
        for q in detect(&frame)? {
            if let Some(slot) = sums
                .iter_mut()
                .zip(&first)
                .find(|(_, p)| (q - **p).norm() < 3.0)
                .map(|(s, _)| s)
            {
                slot.0 += q.coords;
                slot.1 += 1.0;
            }
            if let Some(k) = first.iter().position(|p| (q - *p).norm() < 3.0) {
                seen[k].push(q);
            }
        }
    }
    let pixels: Vec<Point2<f64>> = sums
        .iter()
        .map(|(sum, n)| Point2::from(sum.coords / *n))
        .collect();
    let mut out = Vec::with_capacity(4);
    for i in order_fiducials(&pixels) {
        match ranger.point_at_pixel(station, &pixels[i], depth_guess_mm)? {
            Some(p) => out.push(p),
            None => return Ok(None),
        }
    }
    Ok(Some(MeasuredFiducials {
        points: out,
        tags,
        centroid_scatter: pooled_scatter(&seen),
    }))
}

/// The fiducials of one pose and how much their centroids moved between
/// the frames averaged.
#[derive(Debug, Clone, PartialEq)]
pub struct MeasuredFiducials {
    /// The fiducials in the camera frame, in frame order, mm.
    pub points: Vec<Point3<f64>>,
    /// The ArUco tags seen on the pose's first frame.
    pub tags: Vec<ArucoMarker>,
    /// (sum of squared deviations, degrees of freedom) of single centroid
    /// coordinates about their means, px².
    pub centroid_scatter: (f64, usize),
}

/// Pools the scatter of each track of centroids about its mean: (Σ squared
/// deviations of the x and y coordinates, degrees of freedom).
fn pooled_scatter(tracks: &[Vec<Point2<f64>>]) -> (f64, usize) {
    let mut ss = 0.0;
    let mut dof = 0;
    for t in tracks.iter().filter(|t| t.len() >= 2) {
        let n = t.len() as f64;
        let mean = t
            .iter()
            .fold(nalgebra::Vector2::zeros(), |a, p| a + p.coords)
            / n;
        ss += t
            .iter()
            .map(|p| (p.coords - mean).norm_squared())
            .sum::<f64>();
        dof += 2 * (t.len() - 1);
    }
    (ss, dof)
}

/// The σ of one centroid coordinate from pooled scatter, px.
pub fn scatter_sigma_px(scatter: (f64, usize)) -> Option<f64> {
    (scatter.1 > 0).then(|| (scatter.0 / scatter.1 as f64).sqrt())
}

/// Reorders `points` (in image angular order, so a cyclic shift away from
/// the reference order) to correspond to `reference`: the shift whose rigid
/// fit is tight and turns least. Turning matters because a symmetric
/// layout (a rectangle of stickers) fits equally well turned by 180°.
pub fn align_order(
    reference: &[Point3<f64>],
    points: &[Point3<f64>],
) -> Result<Vec<Point3<f64>>, ToolCalError> {
    let mut best: Option<(f64, Vec<Point3<f64>>)> = None;
    for shift in 0..points.len() {
        let mut cand = points.to_vec();
        cand.rotate_left(shift);
        let fit = fit_rigid(reference, &cand)?;
        let score = fit.rms_mm + 50.0 * fit.measured_from_model.rotation.angle();
        if best.as_ref().is_none_or(|b| score < b.0) {
            best = Some((score, cand));
        }
    }
    best.map(|b| b.1)
        .ok_or_else(|| ToolCalError::Failed("no fiducials to order".into()))
}

/// A rigid layout fitted to fiducials measured at several poses: the layout
/// in the torch frame and each pose (`cam_from_torch`).
#[derive(Debug, Clone, PartialEq)]
pub struct LayoutFit {
    /// The fiducials in the torch frame, mm.
    pub fiducials_in_torch: Vec<Point3<f64>>,
    /// Each pose: torch frame to camera frame, mm.
    pub cam_from_torch: Vec<Isometry3<f64>>,
    /// RMS of the measured fiducials about the fitted layout, mm.
    pub rms_mm: f64,
}

/// Fits one rigid fiducial layout to every pose (alternating: poses by
/// Kabsch, layout by averaging), expressed in the torch frame of its first
/// three fiducials.
pub fn fit_layout(poses: &[Vec<Point3<f64>>]) -> Result<LayoutFit, ToolCalError> {
    let first = poses
        .first()
        .ok_or_else(|| ToolCalError::Failed("no poses measured".into()))?;
    if first.len() < 3 || poses.iter().any(|p| p.len() != first.len()) {
        return Err(ToolCalError::Failed(
            "every pose needs the same three or more fiducials".into(),
        ));
    }
    let poses: Vec<Vec<Point3<f64>>> = poses
        .iter()
        .map(|p| align_order(first, p))
        .collect::<Result<_, _>>()?;
    let poses = &poses[..];
    let frame = TorchFrame::from_fiducials(&first[0], &first[1], &first[2])?;
    let mut layout: Vec<Point3<f64>> = first
        .iter()
        .map(|p| frame.world_from_torch.inverse_transform_point(p))
        .collect();
    for _ in 0..5 {
        let cams: Vec<Isometry3<f64>> = poses
            .iter()
            .map(|p| fit_rigid(&layout, p).map(|f| f.measured_from_model))
            .collect::<Result<Vec<_>, _>>()?;
        let n = poses.len() as f64;
        let mean: Vec<Point3<f64>> = (0..layout.len())
            .map(|i| {
                poses
                    .iter()
                    .zip(&cams)
                    .fold(Point3::origin(), |acc, (p, c)| {
                        acc + c.inverse_transform_point(&p[i]).coords / n
                    })
            })
            .collect();
        let f = TorchFrame::from_fiducials(&mean[0], &mean[1], &mean[2])?;
        layout = mean
            .iter()
            .map(|p| f.world_from_torch.inverse_transform_point(p))
            .collect();
    }
    let cams: Vec<Isometry3<f64>> = poses
        .iter()
        .map(|p| fit_rigid(&layout, p).map(|f| f.measured_from_model))
        .collect::<Result<Vec<_>, _>>()?;
    let mut sq = 0.0f64;
    let mut count = 0.0;
    for (p, c) in poses.iter().zip(&cams) {
        for (m, q) in layout.iter().zip(p) {
            sq += (c.transform_point(m) - q).norm_squared();
            count += 1.0;
        }
    }
    Ok(LayoutFit {
        fiducials_in_torch: layout,
        cam_from_torch: cams,
        rms_mm: (sq / count).sqrt(),
    })
}

fn file(
    method: &str,
    created: String,
    tip: &Point3<f64>,
    layout: &LayoutFit,
    rms_mm: f64,
    tip_std_mm: Option<[f64; 3]>,
) -> ToolCalibration {
    let poses = layout.cam_from_torch.len();
    ToolCalibration {
        schema_version: super::files::SCHEMA_VERSION,
        created,
        method: method.into(),
        tip_in_torch_mm: [tip.x, tip.y, tip.z],
        fiducials_in_torch_mm: layout
            .fiducials_in_torch
            .iter()
            .map(|p| [p.x, p.y, p.z])
            .collect(),
        rms_mm,
        layout_rms_mm: layout.rms_mm,
        poses,
        tip_std_mm,
        fiducials_std_mm: Some(layout.rms_mm / (poses.max(1) as f64).sqrt()),
        sticker_sigma_px: None,
        sticker_range_bias_mm: None,
        tags: Vec::new(),
    }
}

/// The sticker-versus-metal range bias (mm, σ mm): how far the pivot point
/// lies beyond the resting point `rest_in_cam` along the beam from
/// `beam_origin`; the range calibration's own `k, b` error moves both
/// alike and cancels. `rest_sigma_mm` is the resting point's σ along the
/// beam (the plate's depth).
pub fn sticker_range_bias(
    fit: &PivotFit,
    rest_in_cam: &Point3<f64>,
    beam_origin: &Point3<f64>,
    rest_sigma_mm: f64,
) -> Option<[f64; 2]> {
    let along = (fit.pivot_in_world - beam_origin).try_normalize(1e-9)?;
    let bias = (fit.pivot_in_world - rest_in_cam).dot(&along);
    let s = fit.pivot_std_mm?;
    let var = (0..3).map(|i| (s[i] * along[i]).powi(2)).sum::<f64>() + rest_sigma_mm.powi(2);
    Some([bias, var.sqrt()])
}

/// The part of a measured `[bias, σ]` that is corrected: all of it where it
/// is significant (beyond 2σ), else none, mm.
pub fn bias_in_force_mm(bias: Option<[f64; 2]>) -> f64 {
    match bias {
        Some([b, s]) if b.abs() > 2.0 * s => b,
        _ => 0.0,
    }
}

/// The fiducials of every pose as they would have been measured with each
/// sticker's range `bias_mm` shorter: each point moved back along its
/// camera ray (its pixel kept) to where the beam from `beam_origin` meets
/// the shorter range, camera frame, mm.
pub fn without_range_bias(
    poses: &[Vec<Point3<f64>>],
    beam_origin: &Point3<f64>,
    bias_mm: f64,
) -> Vec<Vec<Point3<f64>>> {
    poses
        .iter()
        .map(|pose| {
            pose.iter()
                .map(|p| {
                    let (Some(ray), Some(beam)) = (
                        p.coords.try_normalize(1e-9),
                        (p - beam_origin).try_normalize(1e-9),
                    ) else {
                        return *p;
                    };
                    let along = ray.dot(&beam);
                    if along.abs() < 0.5 {
                        return *p;
                    }
                    p - ray * (bias_mm / along)
                })
                .collect()
        })
        .collect()
}

/// Pivot calibration from fiducials measured at poses turned about the tip.
pub fn pivot(
    poses: &[Vec<Point3<f64>>],
    created: String,
) -> Result<(ToolCalibration, PivotFit), ToolCalError> {
    let layout = fit_layout(poses)?;
    let fit = pivot_calibration(&layout.cam_from_torch)?;
    Ok((
        file(
            "pivot",
            created,
            &fit.tip_in_torch,
            &layout,
            fit.rms_mm,
            fit.tip_std_mm,
        ),
        fit,
    ))
}

/// The paper's method: the tip rests at a known point D (camera frame) —
/// here a hole's centre from the plate calibration — while the fiducials
/// are measured; `G = (AD·e1, AD·e2, AD·e3)`, averaged over the poses (one
/// pose is the paper's procedure; more average the fiducial noise), with
/// the RMS scatter of the per-pose G.
pub fn paper_method(
    poses: &[Vec<Point3<f64>>],
    tip_in_cam: &Point3<f64>,
    created: String,
) -> Result<ToolCalibration, ToolCalError> {
    let layout = fit_layout(poses)?;
    let each: Vec<Point3<f64>> = layout
        .cam_from_torch
        .iter()
        .map(|c| c.inverse_transform_point(tip_in_cam))
        .collect();
    let n = each.len() as f64;
    let g = each
        .iter()
        .fold(Point3::origin(), |acc, p| acc + p.coords / n);
    let rms = (each.iter().map(|p| (p - g).norm_squared()).sum::<f64>() / n).sqrt();
    // Each axis's standard error of the mean, with two or more poses.
    let tip_std = (each.len() >= 2).then(|| {
        [0, 1, 2].map(|i| {
            let var = each.iter().map(|p| (p[i] - g[i]).powi(2)).sum::<f64>() / (n - 1.0);
            (var / n).sqrt()
        })
    });
    Ok(file("paper", created, &g, &layout, rms, tip_std))
}

/// What the poses measured.
#[derive(Debug, Clone, PartialEq)]
pub struct PoseMeasurements {
    /// The four fiducials at each usable pose (camera frame, mm).
    pub fiducials: Vec<Vec<Point3<f64>>>,
    /// The ArUco tags seen at each of those poses.
    pub tags: Vec<Vec<ArucoMarker>>,
    /// The frame-to-frame scatter of one sticker centroid on the still
    /// torch, px (`None` when no track gave one).
    pub sticker_sigma_px: Option<f64>,
}

/// A pose whose ranged stickers are farther than this from the drawing's
/// spacing is dropped: one beam missed its sticker (it ranged the plate
/// behind the torch's edge, or a hole), mm.
pub const LAYOUT_MISMATCH_MM: f64 = 5.0;

/// The largest difference between the measured stickers' pairwise
/// distances and the drawing's (mm), matching the two by sorted distance
/// (the order the image gives may differ from the drawing's).
pub fn layout_mismatch_mm(measured: &[Point3<f64>], drawn: &[[f64; 2]]) -> f64 {
    let pairwise = |d: &dyn Fn(usize, usize) -> f64, n: usize| {
        let mut v: Vec<f64> = (0..n)
            .flat_map(|i| (i + 1..n).map(move |j| (i, j)))
            .map(|(i, j)| d(i, j))
            .collect();
        v.sort_by(f64::total_cmp);
        v
    };
    if measured.len() != drawn.len() {
        return f64::INFINITY;
    }
    let m = pairwise(&|i, j| (measured[i] - measured[j]).norm(), measured.len());
    let d = pairwise(
        &|i, j| (drawn[i][0] - drawn[j][0]).hypot(drawn[i][1] - drawn[j][1]),
        drawn.len(),
    );
    m.iter()
        .zip(&d)
        .map(|(a, b)| (a - b).abs())
        .fold(0.0, f64::max)
}

/// What the tool calibration measures the poses with: the drawing's
/// stickers (to drop a pose whose beam missed one) and the first depth
/// guess of the face (later poses start from the one before).
#[derive(Debug, Clone, Copy)]
pub struct PosePlan<'a> {
    /// The face drawing's sticker centres, mm.
    pub drawn_stickers: &'a [[f64; 2]],
    /// The face's depth to aim the first pose's beams at, mm.
    pub first_depth_mm: f64,
    /// Poses to place.
    pub poses: usize,
    /// Poses that must see and range all four fiducials.
    pub needed: usize,
    /// The tags' dictionary (`None`: the tags are not measured).
    pub aruco_dictionary: Option<&'a str>,
}

/// Measures fiducials at `plan.poses` torch placements: `place(i)` puts the
/// torch in pose `i` (the simulator moves it; a technician is asked to).
/// Each pose aims its beams at the depth the pose before measured, and a
/// pose whose stickers do not match the drawing's spacing within
/// [`LAYOUT_MISMATCH_MM`] is dropped, with a warning on stderr.
pub fn measure_poses(
    station: &mut Station,
    ranger: &Ranger<'_>,
    plan: PosePlan<'_>,
    place: &mut dyn FnMut(usize) -> Result<(), TechnicianError>,
    progress: &mut dyn FnMut(usize, usize),
) -> Result<PoseMeasurements, ToolCalError> {
    let PosePlan {
        drawn_stickers,
        first_depth_mm,
        poses,
        needed,
        aruco_dictionary,
    } = plan;
    let aruco = aruco_dictionary
        .map(ArucoDetector::new)
        .transpose()
        .map_err(|e| {
            ToolCalError::Failed(format!("ArUco dictionary: {e}", e = crate::util::Chain(&e)))
        })?;
    let mut out = Vec::new();
    let mut tags = Vec::new();
    let mut scatter = (0.0, 0);
    let mut depth_guess_mm = first_depth_mm;
    for i in 0..poses {
        place(i)?;
        if let Some(f) = measure_fiducials(station, ranger, depth_guess_mm, aruco.as_ref())? {
            let mismatch = layout_mismatch_mm(&f.points, drawn_stickers);
            if mismatch > LAYOUT_MISMATCH_MM {
                eprintln!(
                    "tool calibration: pose {} dropped: its stickers are {mismatch:.1} mm off the drawing's spacing (limit {LAYOUT_MISMATCH_MM} mm; a beam missed its sticker)",
                    i + 1
                );
            } else {
                let n = f.points.len().max(1) as f64;
                depth_guess_mm = f.points.iter().map(|p| p.z).sum::<f64>() / n;
                out.push(f.points);
                tags.push(f.tags);
                scatter.0 += f.centroid_scatter.0;
                scatter.1 += f.centroid_scatter.1;
            }
        }
        progress(i + 1, poses);
    }
    if out.len() < needed.max(1) {
        return Err(ToolCalError::Failed(format!(
            "all four fiducials were measured at only {} of {poses} poses; {needed} or more are needed",
            out.len()
        )));
    }
    Ok(PoseMeasurements {
        fiducials: out,
        tags,
        sticker_sigma_px: scatter_sigma_px(scatter),
    })
}

/// Each tag as stuck on, in the torch frame: every corner seen at a pose is
/// carried along its camera ray onto the face (the plane of the measured
/// stickers) at that pose's fitted torch pose, and averaged over the poses.
/// Tags seen at fewer than `min_views` poses are left out.
pub fn measure_tags(
    camera: &CameraModel,
    layout: &LayoutFit,
    tags_per_pose: &[Vec<ArucoMarker>],
    min_views: usize,
) -> Vec<ToolTag> {
    let n = layout.fiducials_in_torch.len().max(1) as f64;
    let face_z = layout.fiducials_in_torch.iter().map(|p| p.z).sum::<f64>() / n;
    let mut seen: std::collections::BTreeMap<i32, Vec<[Point3<f64>; 4]>> = Default::default();
    for (pose, tags) in layout.cam_from_torch.iter().zip(tags_per_pose) {
        let eye = pose.inverse_transform_point(&Point3::origin());
        for m in tags {
            let corners = m.corners.map(|c| {
                let ray = camera.pixel_to_ray(&Point2::new(c[0], c[1])).ok()?;
                let d = pose.inverse_transform_vector(&ray.into_inner());
                (d.z.abs() > 1e-6).then(|| eye + d * ((face_z - eye.z) / d.z))
            });
            if let [Some(a), Some(b), Some(c), Some(d)] = corners {
                seen.entry(m.id).or_default().push([a, b, c, d]);
            }
        }
    }
    seen.into_iter()
        .filter(|(_, v)| v.len() >= min_views.max(2))
        .map(|(id, views)| tag_from_views(camera, layout, tags_per_pose, id, &views))
        .collect()
}

/// One tag's mean corners over its views, their standard error and the
/// reprojection RMS of the mean corners.
fn tag_from_views(
    camera: &CameraModel,
    layout: &LayoutFit,
    tags_per_pose: &[Vec<ArucoMarker>],
    id: i32,
    views: &[[Point3<f64>; 4]],
) -> ToolTag {
    let k = views.len() as f64;
    let mean: [Point3<f64>; 4] = std::array::from_fn(|c| {
        Point3::from(
            views
                .iter()
                .fold(nalgebra::Vector3::zeros(), |a, v| a + v[c].coords)
                / k,
        )
    });
    let ss: f64 = views
        .iter()
        .flat_map(|v| (0..4).map(move |c| (v[c] - mean[c]).norm_squared()))
        .sum();
    // Per coordinate: 4 corners × 2 free coordinates (each lies on the
    // face's plane) × (k − 1) degrees of freedom.
    let std_mm = (ss / (8.0 * (k - 1.0)) / k).sqrt();
    let mut sq = 0.0;
    let mut count = 0usize;
    for (pose, tags) in layout.cam_from_torch.iter().zip(tags_per_pose) {
        for m in tags.iter().filter(|m| m.id == id) {
            for (c, px) in mean.iter().zip(&m.corners) {
                if let Ok(p) = camera.project(&pose.transform_point(c)) {
                    sq += (p - Point2::new(px[0], px[1])).norm_squared();
                    count += 1;
                }
            }
        }
    }
    ToolTag {
        id,
        corners_in_torch_mm: mean.map(|p| [p.x, p.y, p.z]),
        std_mm,
        views: views.len(),
        rms_px: (sq / count.max(1) as f64).sqrt(),
    }
}

/// Pivot attitudes for the simulator (roll, pitch, yaw, rad): a cone of
/// tilts about the fixed tip with turns about the torch axis.
pub fn pivot_attitudes(n: usize) -> Vec<[f64; 3]> {
    (0..n)
        .map(|i| {
            if i == 0 {
                return [0.0, 0.0, 0.0];
            }
            let a = std::f64::consts::TAU * (i as f64) / (n - 1).max(1) as f64;
            [0.5 * a.cos(), 0.5 * a.sin(), 0.35 * (2.0 * a).sin()]
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_sticker_ranged_on_the_plate_does_not_match_the_drawing() {
        let drawn = [[-52.0, -28.0], [52.0, -28.0], [52.0, 28.0], [-52.0, 28.0]];
        // Measured in another order and another frame: still a match.
        let mut m: Vec<Point3<f64>> = [[52.0, 28.0], [-52.0, 28.0], [-52.0, -28.0], [52.0, -28.0]]
            .iter()
            .map(|p| Point3::new(p[0] + 100.0, p[1], 1100.0))
            .collect();
        assert!(layout_mismatch_mm(&m, &drawn) < 1e-9);
        // One sticker 159 mm too deep (the beam went past the face's edge).
        m[1].z += 159.0;
        assert!(layout_mismatch_mm(&m, &drawn) > LAYOUT_MISMATCH_MM);
        assert!(layout_mismatch_mm(&m[..3], &drawn).is_infinite());
    }
}
