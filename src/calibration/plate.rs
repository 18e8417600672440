//! Plate registration: the plate plane from laser-ranged points (plane fit),
//! hole centres detected in the image and laid onto that plane, the layout
//! registered to them (RANSAC + Kuhn–Munkres, `layout::registration`), then
//! `cam_from_plate` refined by Levenberg–Marquardt on the holes'
//! reprojection error and the ranged points' distance to the plate.

use nalgebra::{
    DMatrix, DVector, Isometry2, Isometry3, Matrix6, Point2, Point3, Translation3, UnitQuaternion,
    Vector3, Vector6,
};
use serde::{Deserialize, Serialize};

use crate::devices::DeviceError;
use crate::geometry::plane::Plane;
use crate::geometry::{CameraModel, GalvoModel};
use crate::layout::Layout;
use crate::layout::index::HoleIndex;
use crate::layout::registration::{RegistrationParams, register};
use crate::station::Station;
use crate::vision::holes::{self, HoleParams};

use super::files::FieldProblem;
use super::galvo::{N_PARAMS as GALVO_PARAMS, perturbed};
use super::measure::{Ranger, Sighting, frame_after, fused_point};
use super::range::RangeCalibration;

/// Why plate registration failed.
#[derive(Debug, thiserror::Error)]
pub enum PlateCalError {
    /// A device (camera, galvo, rangefinder) failed.
    #[error(transparent)]
    Device(#[from] DeviceError),
    /// The registration did not converge or found too little (named in the message).
    #[error("plate registration: {0}")]
    Failed(String),
}

/// What a plate pose's stated σ is made of.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum SigmaSource {
    /// The fit's own noise (the holes' pixels, the ranged points' scatter).
    Fit,
    /// The camera intrinsics' covariance.
    Camera,
    /// The range correction's σ(k), σ(b), their correlation and the cyclic term's covariance.
    Range,
    /// The galvo model's parameter covariance.
    Galvo,
}

impl SigmaSource {
    /// Its name, as in the file.
    pub fn name(self) -> &'static str {
        match self {
            SigmaSource::Fit => "fit",
            SigmaSource::Camera => "camera",
            SigmaSource::Range => "range",
            SigmaSource::Galvo => "galvo",
        }
    }
}

/// One source's share of the plate pose's σ.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SigmaPart {
    /// Where it comes from.
    pub source: SigmaSource,
    /// Its σ of the translation, camera frame, mm.
    pub translation_std_mm: [f64; 3],
    /// Its σ of the rotation about the plate's own axes, degrees.
    pub rotation_std_deg: [f64; 3],
}

impl SigmaPart {
    fn of(source: SigmaSource, cov: &Matrix6<f64>) -> Self {
        let (rotation_std_deg, translation_std_mm) = std_of(cov);
        Self {
            source,
            translation_std_mm,
            rotation_std_deg,
        }
    }
}

/// The plate calibration file (`calib/plate.toml`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PlateCalibration {
    /// Version of this file's layout ([`super::files::SCHEMA_VERSION`]).
    pub schema_version: u32,
    /// When it was made, RFC 3339 (UTC).
    pub created: String,
    /// Plate (layout) origin in the camera frame, mm.
    pub translation_mm: [f64; 3],
    /// Rotation of the plate frame (z towards the camera), roll-pitch-yaw, degrees.
    pub rotation_deg: [f64; 3],
    /// RMS reprojection error of the matched holes, px.
    pub rms_px: f64,
    /// RMS distance of the ranged points from the fitted plane, mm.
    pub plane_rms_mm: f64,
    /// Detected holes matched to the layout.
    pub holes_matched: usize,
    /// Points on the plate ranged through the galvo.
    pub points_ranged: usize,
    /// Standard deviation of the rotation about the plate's own x, y, z
    /// axes, degrees: the fit's noise (from its Jacobian) and the
    /// calibrations in [`Self::sigma_budget`]; in older files, without a
    /// budget, the fit's noise alone; absent in older still.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub rotation_std_deg: Option<[f64; 3]>,
    /// Standard deviation of the translation, camera frame, mm, made up as
    /// [`Self::rotation_std_deg`] is.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub translation_std_mm: Option<[f64; 3]>,
    /// What the σ above is made of, source by source: the fit's own noise
    /// and each calibration the pose rests on that states its uncertainty.
    /// Empty in older files, whose σ is the fit's noise alone.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub sigma_budget: Vec<SigmaPart>,
    /// The calibrations the pose rests on that state no uncertainty, or
    /// along one of whose directions the pose could not be refitted: their
    /// error (or that part of it) is missing from the σ.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub sigma_missing: Vec<SigmaSource>,
}

impl PlateCalibration {
    /// The plate's pose: plate (layout) frame to camera frame, mm.
    pub fn cam_from_plate(&self) -> Isometry3<f64> {
        crate::geometry::pose_from_mm_deg(self.translation_mm, self.rotation_deg)
    }

    /// Checks the values a loaded file carries.
    pub fn validate(&self) -> Result<(), FieldProblem> {
        if !self.translation_mm.iter().all(|v| v.is_finite()) {
            return Err(FieldProblem::new(
                "translation_mm",
                "expected finite numbers".into(),
            ));
        }
        if !self.rotation_deg.iter().all(|v| v.is_finite()) {
            return Err(FieldProblem::new(
                "rotation_deg",
                "expected finite numbers".into(),
            ));
        }
        if self.translation_mm[2] <= 0.0 {
            return Err(FieldProblem::new(
                "translation_mm",
                "the plate must lie in front of the camera (z > 0)".into(),
            ));
        }
        Ok(())
    }
}

/// A registration and its quality.
#[derive(Debug, Clone, PartialEq)]
pub struct PlateFit {
    /// The plate's pose: plate (layout) frame to camera frame, mm.
    pub cam_from_plate: Isometry3<f64>,
    /// RMS reprojection error of the matched holes, px.
    pub rms_px: f64,
    /// Largest reprojection error of a matched hole, px.
    pub worst_px: f64,
    /// RMS distance of the ranged points from the fitted plane, mm.
    pub plane_rms_mm: f64,
    /// (detected hole, layout index) pairs used.
    pub pairs: Vec<(usize, usize)>,
    /// Holes the detector found in the picture.
    pub holes_detected: usize,
    /// The ranged points on the plate, camera frame, mm.
    pub points: Vec<Point3<f64>>,
    /// Standard deviation of the rotation about the plate's own axes, deg
    /// (`None`: not determined).
    pub rotation_std_deg: Option<[f64; 3]>,
    /// Standard deviation of the translation, camera frame, mm.
    pub translation_std_mm: Option<[f64; 3]>,
    /// The σ source by source ([`PlateCalibration::sigma_budget`]).
    pub sigma_budget: Vec<SigmaPart>,
    /// The calibrations that state no uncertainty.
    pub sigma_missing: Vec<SigmaSource>,
}

impl PlateFit {
    /// The file's contents for this fit made at `created` (RFC 3339).
    pub fn to_file(&self, created: String) -> PlateCalibration {
        let (translation_mm, rotation_deg) = crate::geometry::pose_to_mm_deg(&self.cam_from_plate);
        PlateCalibration {
            schema_version: super::files::SCHEMA_VERSION,
            created,
            translation_mm,
            rotation_deg,
            rms_px: self.rms_px,
            plane_rms_mm: self.plane_rms_mm,
            holes_matched: self.pairs.len(),
            points_ranged: self.points.len(),
            rotation_std_deg: self.rotation_std_deg,
            translation_std_mm: self.translation_std_mm,
            sigma_budget: self.sigma_budget.clone(),
            sigma_missing: self.sigma_missing.clone(),
        }
    }
}

/// The measurement plan.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PlatePlan {
    /// Grid of ranged points around the image centre (cols, rows).
    pub grid: (usize, usize),
    /// Half extent of that grid, px.
    pub half_extent_px: f64,
    /// Readings per point.
    pub shots: usize,
    /// Registration tolerance, mm.
    pub tolerance_mm: f64,
}

impl Default for PlatePlan {
    fn default() -> Self {
        Self {
            grid: (5, 4),
            half_extent_px: 240.0,
            shots: 7,
            tolerance_mm: 4.0,
        }
    }
}

/// The calibrations plate registration uses.
#[derive(Debug, Clone, Copy)]
pub struct PlateInputs<'a> {
    /// The camera intrinsics in force.
    pub camera: &'a CameraModel,
    /// The rangefinder correction in force.
    pub range: &'a RangeCalibration,
    /// The galvo model in force.
    pub galvo: &'a GalvoModel,
    /// The camera intrinsics' covariance (fx fy cx cy k1 k2 p1 p2 k3), when
    /// the camera calibration states it.
    pub camera_covariance: Option<&'a [[f64; 9]; 9]>,
    /// The galvo model's parameter covariance, when its fit states it.
    pub galvo_covariance: Option<&'a [[f64; GALVO_PARAMS]]>,
    /// The plate's hole layout, plate frame.
    pub layout: &'a Layout,
    /// The expected pose (the station file's), to pick among symmetric fits.
    pub nominal: Isometry3<f64>,
}

/// Runs the procedure on a station whose view of the plate is clear.
pub fn run(
    station: &mut Station,
    inputs: &PlateInputs<'_>,
    plan: &PlatePlan,
    progress: &mut dyn FnMut(&str, usize, usize),
) -> Result<PlateFit, PlateCalError> {
    let fail = |m: String| PlateCalError::Failed(m);
    let cam = inputs.camera;
    // 1. Ranged points → plane.
    let (sightings, last_t) = range_grid(station, inputs, plan, progress)?;
    let total = plan.grid.0 * plan.grid.1;
    let all: Vec<Point3<f64>> = sightings.iter().map(|s| s.point).collect();
    let plane = robust_plane(&all).ok_or_else(|| {
        fail(format!(
            "{} of {} ranged points came back; at least 3 on a plane are needed",
            all.len(),
            total
        ))
    })?;
    let sightings: Vec<Sighting> = sightings
        .into_iter()
        .filter(|s| plane.signed_distance(&s.point).abs() <= 3.0)
        .collect();
    let points: Vec<Point3<f64>> = sightings.iter().map(|s| s.point).collect();
    // 2. Holes in a fresh frame, laid on the plane.
    let frame = frame_after(station, last_t)?;
    let blobs = holes::detect(&frame.image, &HoleParams::default())
        .map_err(|e| fail(format!("hole detection: {e}", e = crate::util::Chain(&e))))?;
    progress("finding holes", 1, 1);
    let on_plane = holes_on_plane(cam, inputs.layout, &plane, &blobs);
    if on_plane.len() > inputs.layout.holes.len() {
        return Err(fail(format!(
            "{} hole-like blobs found on the plate but the layout has only {} holes: \
             is this the right layout?",
            on_plane.len(),
            inputs.layout.holes.len()
        )));
    }
    let (start, pairs) = register_on_plane(inputs, plan, &plane, &on_plane)?;
    progress("registering the layout", 1, 1);
    // 3. The pose refined on the holes' pixels and the ranged points.
    let obs: Vec<(Point2<f64>, Point3<f64>)> = pairs
        .iter()
        .map(|&(bi, hi)| {
            let h = &inputs.layout.holes[hi];
            (blobs[bi].center(), Point3::new(h.x_mm, h.y_mm, 0.0))
        })
        .collect();
    let pose = refine(cam, start, &obs, &points)?;
    let uncertainty = PoseUncertainty::of(inputs, &pose, &obs, &sightings);
    let px_err: Vec<f64> = obs
        .iter()
        .filter_map(|(seen, p)| {
            cam.project(&pose.transform_point(p))
                .ok()
                .map(|q| (q - seen).norm())
        })
        .collect();
    let n = px_err.len().max(1) as f64;
    let dist: Vec<f64> = points
        .iter()
        .map(|p| pose.inverse_transform_point(p).z)
        .collect();
    let (rotation_std_deg, translation_std_mm) = uncertainty.total().as_ref().map(std_of).unzip();
    Ok(PlateFit {
        cam_from_plate: pose,
        rms_px: (px_err.iter().map(|e| e * e).sum::<f64>() / n).sqrt(),
        worst_px: px_err.iter().copied().fold(0.0, f64::max),
        plane_rms_mm: (dist.iter().map(|e| e * e).sum::<f64>() / dist.len().max(1) as f64).sqrt(),
        pairs,
        holes_detected: blobs.len(),
        points,
        rotation_std_deg,
        translation_std_mm,
        sigma_budget: uncertainty.budget(),
        sigma_missing: uncertainty.missing,
    })
}

/// Ranges the plan's grid of pixels around the image centre: the points
/// that came back (camera frame, mm, with their readings) and the station time of the last
/// reading (the hole picture must be newer).
fn range_grid(
    station: &mut Station,
    inputs: &PlateInputs<'_>,
    plan: &PlatePlan,
    progress: &mut dyn FnMut(&str, usize, usize),
) -> Result<(Vec<Sighting>, std::time::Duration), PlateCalError> {
    let cam = inputs.camera;
    let ranger = Ranger {
        camera: cam,
        range: inputs.range,
        galvo: inputs.galvo,
        shots: plan.shots,
    };
    let (cols, rows) = plan.grid;
    let centre = Point2::new(f64::from(cam.width) / 2.0, f64::from(cam.height) / 2.0);
    let mut points = Vec::new();
    let total = cols * rows;
    let mut last_t = std::time::Duration::ZERO;
    for j in 0..rows {
        for i in 0..cols {
            let f = |k: usize, n: usize| {
                if n < 2 {
                    0.0
                } else {
                    2.0 * k as f64 / (n - 1) as f64 - 1.0
                }
            };
            let px = Point2::new(
                centre.x + f(i, cols) * plan.half_extent_px,
                centre.y + f(j, rows) * plan.half_extent_px * 0.75,
            );
            let depth = inputs.nominal.translation.vector.z;
            if let Some(s) = ranger.sight_at_pixel(station, &px, depth)? {
                points.push(s);
            }
            progress("ranging the plate", j * cols + i + 1, total);
        }
    }
    if let Ok(s) = station
        .rangefinder
        .single_shot(std::time::Duration::from_millis(500))
    {
        last_t = s.timestamp;
    }
    Ok((points, last_t))
}

/// The whole holes (not cut by the image border) of about the layout's
/// diameter, laid on the plane: (blob index, point in the plane's 2D frame, mm).
fn holes_on_plane(
    cam: &CameraModel,
    layout: &Layout,
    plane: &Plane,
    blobs: &[holes::HoleBlob],
) -> Vec<(usize, Point2<f64>)> {
    let origin = Point3::origin();
    let mut diameters: Vec<f64> = layout
        .holes
        .iter()
        .map(|h| h.diameter_mm)
        .filter(|d| *d > 0.0)
        .collect();
    diameters.sort_by(f64::total_cmp);
    let diameter_mm = diameters.get(diameters.len() / 2).copied();
    let (w, h) = (f64::from(cam.width), f64::from(cam.height));
    blobs
        .iter()
        .enumerate()
        .filter_map(|(k, b)| {
            // Whole holes only: not cut by the image border.
            let c = b.center();
            let margin = b.major_px / 2.0 + 2.0;
            if c.x < margin || c.y < margin || c.x > w - margin || c.y > h - margin {
                return None;
            }
            let ray = cam.pixel_to_ray(&c).ok()?;
            let p = plane.intersect_ray(&origin, &ray).ok()?;
            // The size a hole of the layout's diameter has at that depth.
            if let Some(d) = diameter_mm {
                let expected = d * cam.fx / p.coords.norm();
                if (b.major_px / expected - 1.0).abs() > 0.3 {
                    return None;
                }
            }
            Some((k, plane.to_plane_2d(&p)))
        })
        .collect()
}

/// An initial plate pose (plate frame to camera frame, mm) and the
/// (blob index, layout index) pairs it rests on.
type Registered = (Isometry3<f64>, Vec<(usize, usize)>);

/// Registers the layout to the holes on the plane (the nominal pose as the
/// prior): the initial plate pose in the camera frame and the (blob index,
/// layout index) pairs.
fn register_on_plane(
    inputs: &PlateInputs<'_>,
    plan: &PlatePlan,
    plane: &Plane,
    on_plane: &[(usize, Point2<f64>)],
) -> Result<Registered, PlateCalError> {
    let measured: Vec<Point2<f64>> = on_plane.iter().map(|m| m.1).collect();
    // Prior: the nominal plate pose in the fitted plane's 2D frame.
    let plane_from_cam = plane.world_from_plane().inverse();
    let prior3 = plane_from_cam * inputs.nominal;
    let prior = Isometry2::new(
        prior3.translation.vector.xy(),
        (prior3.rotation * Vector3::x())
            .y
            .atan2((prior3.rotation * Vector3::x()).x),
    );
    let index = HoleIndex::new(inputs.layout);
    let reg = register(
        inputs.layout,
        &index,
        &measured,
        RegistrationParams {
            tolerance_mm: plan.tolerance_mm,
            prior: Some(prior),
            ..RegistrationParams::default()
        },
    )
    .map_err(|e| PlateCalError::Failed(crate::util::chain(&e)))?;
    // The 2D registration placed on the plane.
    let m = reg.measured_from_layout;
    let in_plane = Isometry3::from_parts(
        Translation3::new(m.translation.x, m.translation.y, 0.0),
        UnitQuaternion::from_axis_angle(&Vector3::z_axis(), m.rotation.angle()),
    );
    let start = plane.world_from_plane() * in_plane;
    let pairs = reg
        .pairs
        .iter()
        .map(|&(mi, hi)| (on_plane[mi].0, hi))
        .collect();
    Ok((start, pairs))
}

/// A plane through the points, refitted without those more than 3 mm off;
/// its normal faces the camera (the plate frame's z).
fn robust_plane(points: &[Point3<f64>]) -> Option<Plane> {
    let mut fit = Plane::fit(points, Vector3::x()).ok()?.plane;
    let close: Vec<Point3<f64>> = points
        .iter()
        .copied()
        .filter(|p| fit.signed_distance(p).abs() <= 3.0)
        .collect();
    if close.len() >= 3 && close.len() < points.len() {
        fit = Plane::fit(&close, Vector3::x()).ok()?.plane;
    }
    if fit.normal.dot(&fit.origin.coords) > 0.0 {
        fit = Plane::new(fit.origin, -fit.normal.into_inner(), Vector3::x()).ok()?;
    }
    Some(fit)
}

/// px of hole error worth one mm of ranged-point distance.
const PX_PER_MM: f64 = 0.3;

fn pose_from(start: &Isometry3<f64>, p: &[f64]) -> Isometry3<f64> {
    let turn = UnitQuaternion::from_scaled_axis(Vector3::new(p[0], p[1], p[2]));
    Isometry3::from_parts(
        Translation3::from(start.translation.vector + Vector3::new(p[3], p[4], p[5])),
        start.rotation * turn,
    )
}

/// Hole reprojection (px) and ranged points' distance to the plate (mm,
/// weighted by `PX_PER_MM`) under the pose `p` departs from `start` by.
fn residuals_at(
    camera: &CameraModel,
    start: &Isometry3<f64>,
    holes: &[(Point2<f64>, Point3<f64>)],
    points: &[Point3<f64>],
    p: &[f64],
) -> Option<DVector<f64>> {
    let pose = pose_from(start, p);
    let mut r = DVector::zeros(2 * holes.len() + points.len());
    for (i, (seen, w)) in holes.iter().enumerate() {
        let q = camera.project(&pose.transform_point(w)).ok()?;
        r[2 * i] = q.x - seen.x;
        r[2 * i + 1] = q.y - seen.y;
    }
    let base = 2 * holes.len();
    for (i, pt) in points.iter().enumerate() {
        r[base + i] = PX_PER_MM * pose.inverse_transform_point(pt).z;
    }
    Some(r)
}

/// Finite-difference steps of the pose's parameters: rotation vector
/// (rad) ×3, translation (mm) ×3.
const POSE_STEPS: [f64; 6] = [1e-6, 1e-6, 1e-6, 1e-3, 1e-3, 1e-3];

/// The pose parameters' covariance at the refined `pose` from the fit's
/// own noise: s²(JᵀJ)⁻¹ over the holes' pixels and the weighted ranged
/// points, in the order rotation about the plate's own axes (rad) ×3,
/// translation (camera frame, mm) ×3.
fn fit_covariance(
    camera: &CameraModel,
    pose: &Isometry3<f64>,
    holes: &[(Point2<f64>, Point3<f64>)],
    points: &[Point3<f64>],
) -> Option<Matrix6<f64>> {
    let cov = crate::geometry::lm::covariance_at(
        |p| residuals_at(camera, pose, holes, points, p),
        &[0.0; 6],
        &POSE_STEPS,
    )?;
    Some(Matrix6::from_fn(|i, j| cov[(i, j)]))
}

/// Each pose parameter's σ under a covariance in [`fit_covariance`]'s
/// order: the rotation about the plate's own axes (deg) and the
/// translation (camera frame, mm).
fn std_of(cov: &Matrix6<f64>) -> ([f64; 3], [f64; 3]) {
    let sd = |k: usize| cov[(k, k)].max(0.0).sqrt();
    (
        [sd(0), sd(1), sd(2)].map(f64::to_degrees),
        [sd(3), sd(4), sd(5)],
    )
}

/// A 1σ move of one calibration the plate pose rests on.
enum Move {
    Camera([f64; 9]),
    Galvo([f64; GALVO_PARAMS]),
    Range([f64; 5]),
}

impl Move {
    fn source(&self) -> SigmaSource {
        match self {
            Move::Camera(_) => SigmaSource::Camera,
            Move::Galvo(_) => SigmaSource::Galvo,
            Move::Range(_) => SigmaSource::Range,
        }
    }

    /// The calibrations moved by `sign` × this move.
    fn apply(
        &self,
        inputs: &PlateInputs<'_>,
        sign: f64,
    ) -> (CameraModel, RangeCalibration, GalvoModel) {
        let (mut camera, mut range, mut galvo) =
            (*inputs.camera, inputs.range.clone(), *inputs.galvo);
        match self {
            Move::Camera(d) => camera = camera.moved(&d.map(|v| sign * v)),
            Move::Galvo(d) => galvo = perturbed(&galvo, &d.map(|v| sign * v)),
            Move::Range(d) => range = range.moved(&d.map(|v| sign * v)),
        }
        (camera, range, galvo)
    }
}

/// The 1σ moves of every calibration in `inputs` that states its
/// uncertainty, and the sources that state none.
fn moves(inputs: &PlateInputs<'_>) -> (Vec<Move>, Vec<SigmaSource>) {
    use crate::geometry::metrics::square_root_columns;
    let (mut moves, mut missing) = (Vec::new(), Vec::new());
    match inputs.camera_covariance {
        Some(c) => moves.extend(
            square_root_columns(&DMatrix::from_fn(9, 9, |i, j| c[i][j]))
                .into_iter()
                .map(|col| Move::Camera(std::array::from_fn(|k| col[k]))),
        ),
        None => missing.push(SigmaSource::Camera),
    }
    match inputs.range.parameter_covariance() {
        Some(m) => moves.extend(
            square_root_columns(&m)
                .into_iter()
                .map(|col| Move::Range(std::array::from_fn(|k| col[k]))),
        ),
        None => missing.push(SigmaSource::Range),
    }
    match inputs.galvo_covariance {
        Some(rows) if rows.len() == GALVO_PARAMS => moves.extend(
            square_root_columns(&DMatrix::from_fn(GALVO_PARAMS, GALVO_PARAMS, |i, j| {
                rows[i][j]
            }))
            .into_iter()
            .map(|col| Move::Galvo(std::array::from_fn(|k| col[k]))),
        ),
        _ => missing.push(SigmaSource::Galvo),
    }
    (moves, missing)
}

/// The plate pose's covariance, source by source: the fit's own noise,
/// and what each calibration it rests on moves it by. Each calibration
/// that states its uncertainty is moved ±1σ along each of its
/// directions; the ranged points are fused again from their pixels, codes
/// and raw readings, the pose refitted from the same holes' pixels, and
/// the central differences add up to that source's covariance (first
/// order). These errors are one draw per station: they do not average down.
struct PoseUncertainty {
    parts: Vec<(SigmaSource, Matrix6<f64>)>,
    missing: Vec<SigmaSource>,
}

impl PoseUncertainty {
    fn of(
        inputs: &PlateInputs<'_>,
        pose: &Isometry3<f64>,
        holes: &[(Point2<f64>, Point3<f64>)],
        sightings: &[Sighting],
    ) -> Self {
        let points: Vec<Point3<f64>> = sightings.iter().map(|s| s.point).collect();
        let mut parts = Vec::new();
        if let Some(c) = fit_covariance(inputs.camera, pose, holes, &points) {
            parts.push((SigmaSource::Fit, c));
        }
        let (moves, mut missing) = moves(inputs);
        for m in &moves {
            let refit = |sign: f64| {
                let (camera, range, galvo) = m.apply(inputs, sign);
                let moved: Option<Vec<Point3<f64>>> = sightings
                    .iter()
                    .map(|s| {
                        fused_point(&camera, &range, &galvo, &s.pixel, s.codes, s.raw_mm)
                            .ok()
                            .flatten()
                    })
                    .collect();
                let p = refine(&camera, *pose, holes, &moved?).ok()?;
                Some(pose_delta(pose, &p))
            };
            let (Some(plus), Some(minus)) = (refit(1.0), refit(-1.0)) else {
                // A direction the pose cannot follow: its part is missing.
                if !missing.contains(&m.source()) {
                    missing.push(m.source());
                }
                continue;
            };
            let d = (plus - minus) / 2.0;
            let c = d * d.transpose();
            match parts.iter_mut().find(|(s, _)| *s == m.source()) {
                Some((_, acc)) => *acc += c,
                None => parts.push((m.source(), c)),
            }
        }
        Self { parts, missing }
    }

    /// The whole covariance (`None`: the fit's own part not determined).
    fn total(&self) -> Option<Matrix6<f64>> {
        self.parts
            .iter()
            .any(|(s, _)| *s == SigmaSource::Fit)
            .then(|| self.parts.iter().fold(Matrix6::zeros(), |a, (_, c)| a + c))
    }

    fn budget(&self) -> Vec<SigmaPart> {
        self.parts
            .iter()
            .map(|(s, c)| SigmaPart::of(*s, c))
            .collect()
    }
}

/// `moved` as the pose parameters of [`pose_from`] about `pose`: the
/// rotation vector in the plate's own axes (rad), the translation (mm).
fn pose_delta(pose: &Isometry3<f64>, moved: &Isometry3<f64>) -> Vector6<f64> {
    let turn = (pose.rotation.inverse() * moved.rotation).scaled_axis();
    let shift = moved.translation.vector - pose.translation.vector;
    Vector6::new(turn.x, turn.y, turn.z, shift.x, shift.y, shift.z)
}

fn refine(
    camera: &CameraModel,
    start: Isometry3<f64>,
    holes: &[(Point2<f64>, Point3<f64>)],
    points: &[Point3<f64>],
) -> Result<Isometry3<f64>, PlateCalError> {
    let p = crate::geometry::lm::minimize(
        |p| residuals_at(camera, &start, holes, points, p),
        &[0.0; 6],
        &POSE_STEPS,
    )
    .map_err(|e| {
        PlateCalError::Failed(format!("pose refinement: {e}", e = crate::util::Chain(&e)))
    })?;
    Ok(pose_from(&start, &p))
}
