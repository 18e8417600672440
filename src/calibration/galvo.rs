//! Galvo calibration: raster the scan head over a grid of codes with the
//! plate at two or more distances, detect the spot and read the range at each
//! code, then fit the beam model of `geometry::galvo` (head pose in the
//! camera frame, mirror separation, per-axis gain, X offset, axis skew) by
//! Levenberg–Marquardt on the spot's reprojection error.
//!
//! Gauge: an offset of the Y zero code and a turn of the head about its x
//! axis give identical beams, so the Y zero code stays at its nominal value
//! and the pose absorbs it (`GalvoModel::with_y_zero_code`).

use nalgebra::{DVector, Isometry3, Point2, Translation3, UnitQuaternion, Vector3};
use serde::{Deserialize, Serialize};

use crate::devices::DeviceError;
use crate::geometry::{CameraModel, GalvoCodeMap, GalvoCodes, GalvoGeometry, GalvoModel};
use crate::station::Station;
use crate::vision::classic::ClassicDetector;

use super::files::FieldProblem;
use super::measure::{frame_after, spot_near, steer_and_range};
use super::range::RangeCalibration;
use super::technician::TechnicianError;

/// One raster point: the codes, where the camera saw the spot, the range.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct GalvoSample {
    /// The 16-bit codes the galvo was commanded to.
    pub codes: GalvoCodes,
    /// Detected spot centre, px.
    pub spot_px: [f64; 2],
    /// Corrected optical path (inside the head + outside), mm.
    pub range_mm: f64,
}

/// Why a galvo calibration failed.
#[derive(Debug, thiserror::Error)]
pub enum GalvoCalError {
    /// A device (camera, galvo, rangefinder) failed.
    #[error(transparent)]
    Device(#[from] DeviceError),
    /// Too few usable raster points to fit the model to.
    #[error("galvo fit needs at least {needed} raster points with a spot and a range; got {got}")]
    TooFew {
        /// Fewest points the fit accepts.
        needed: usize,
        /// Points with a spot and a range.
        got: usize,
    },
    /// The least-squares fit itself failed (named in the message).
    #[error("galvo fit")]
    Fit(#[from] crate::geometry::lm::LmError),
    /// The plan or a step of the procedure was refused (named in the message).
    #[error("{0}")]
    Input(String),
    /// Moving the plate to the next distance did not happen (or was cancelled).
    #[error(transparent)]
    Technician(#[from] TechnicianError),
}

/// The fitted model and its quality.
#[derive(Debug, Clone, PartialEq)]
pub struct GalvoFit {
    /// The fitted galvo model (mount, geometry, code maps).
    pub model: GalvoModel,
    /// RMS reprojection error of the predicted spots, px.
    pub rms_px: f64,
    /// Largest reprojection error of a used sample, px.
    pub worst_px: f64,
    /// RMS distance of the predicted spot from the camera ray through the
    /// detected one, mm.
    pub rms_mm: f64,
    /// Raster samples the final fit used.
    pub samples_used: usize,
    /// Samples dropped as outliers.
    pub samples_rejected: usize,
    /// Covariance of the fitted parameters (the departures
    /// [`perturbed`] takes, in its order) from the fit's Jacobian and its
    /// residual variance; `None` when it is singular.
    pub covariance: Option<Vec<[f64; N_PARAMS]>>,
}

/// The galvo calibration file (`calib/galvo.toml`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GalvoCalibration {
    /// Version of this file's layout ([`super::files::SCHEMA_VERSION`]).
    pub schema_version: u32,
    /// When it was made, RFC 3339 (UTC).
    pub created: String,
    /// Head origin in the camera frame, mm.
    pub translation_mm: [f64; 3],
    /// Head rotation, roll-pitch-yaw about x, y, z, degrees (as the station file).
    pub rotation_deg: [f64; 3],
    /// Distance between the X and Y mirrors along the beam, mm.
    pub mirror_separation_mm: f64,
    /// Non-orthogonality of the mirror axes, rad (see [`GalvoGeometry`]).
    pub axis_skew_rad: f64,
    /// X axis code at zero mechanical angle.
    pub x_zero_code: f64,
    /// X axis mechanical radians per code step.
    pub x_rad_per_code: f64,
    /// Y axis code at zero mechanical angle.
    pub y_zero_code: f64,
    /// Y axis mechanical radians per code step.
    pub y_rad_per_code: f64,
    /// RMS reprojection error of the fit, px.
    pub rms_px: f64,
    /// Largest reprojection error of a used sample, px.
    pub worst_px: f64,
    /// RMS distance of the predicted spots from the detected rays, mm.
    pub rms_mm: f64,
    /// Raster samples the fit used.
    pub samples: usize,
    /// Covariance of the fit's parameters, row by row, in the order
    /// rotation vector (rad) ×3, translation (mm) ×3, mirror separation
    /// (mm), axis skew (rad), x zero (codes), x gain, y gain (relative);
    /// absent in older files.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub parameter_covariance: Option<Vec<[f64; N_PARAMS]>>,
}

impl GalvoCalibration {
    /// The file's contents for a fit made at `created` (RFC 3339).
    pub fn from_fit(fit: &GalvoFit, created: String) -> Self {
        let m = &fit.model;
        let (translation_mm, rotation_deg) = crate::geometry::pose_to_mm_deg(&m.cam_from_galvo);
        Self {
            schema_version: super::files::SCHEMA_VERSION,
            created,
            translation_mm,
            rotation_deg,
            mirror_separation_mm: m.geometry.mirror_separation_mm,
            axis_skew_rad: m.geometry.axis_skew_rad,
            x_zero_code: m.x_map.zero_code,
            x_rad_per_code: m.x_map.rad_per_code,
            y_zero_code: m.y_map.zero_code,
            y_rad_per_code: m.y_map.rad_per_code,
            rms_px: fit.rms_px,
            worst_px: fit.worst_px,
            rms_mm: fit.rms_mm,
            samples: fit.samples_used,
            parameter_covariance: fit.covariance.clone(),
        }
    }

    /// The galvo model the file describes.
    pub fn model(&self) -> GalvoModel {
        GalvoModel {
            cam_from_galvo: crate::geometry::pose_from_mm_deg(
                self.translation_mm,
                self.rotation_deg,
            ),
            geometry: GalvoGeometry {
                mirror_separation_mm: self.mirror_separation_mm,
                axis_skew_rad: self.axis_skew_rad,
            },
            x_map: GalvoCodeMap {
                zero_code: self.x_zero_code,
                rad_per_code: self.x_rad_per_code,
            },
            y_map: GalvoCodeMap {
                zero_code: self.y_zero_code,
                rad_per_code: self.y_rad_per_code,
            },
        }
    }

    /// Checks the values a loaded file carries.
    pub fn validate(&self) -> Result<(), FieldProblem> {
        let finite = |field: &'static str, v: &[f64]| {
            if v.iter().all(|x| x.is_finite()) {
                Ok(())
            } else {
                Err(FieldProblem::new(
                    field,
                    "expected finite numbers".to_owned(),
                ))
            }
        };
        finite("translation_mm", &self.translation_mm)?;
        finite("rotation_deg", &self.rotation_deg)?;
        let positive = |field: &'static str, v: f64| {
            if v.is_finite() && v > 0.0 {
                Ok(())
            } else {
                Err(FieldProblem::new(
                    field,
                    format!("expected a positive number, found {v}"),
                ))
            }
        };
        positive("mirror_separation_mm", self.mirror_separation_mm)?;
        positive("x_rad_per_code", self.x_rad_per_code)?;
        positive("y_rad_per_code", self.y_rad_per_code)?;
        for (field, v) in [
            ("x_zero_code", self.x_zero_code),
            ("y_zero_code", self.y_zero_code),
        ] {
            if !(0.0..=65535.0).contains(&v) {
                return Err(FieldProblem::new(
                    field,
                    format!("expected 0–65535, found {v}"),
                ));
            }
        }
        finite("axis_skew_rad", &[self.axis_skew_rad])
    }
}

/// Free parameters, as departures from the starting model.
pub const N_PARAMS: usize = 11;
/// Finite-difference steps: rotation (rad) ×3, translation (mm) ×3,
/// separation (mm), skew (rad), X zero (codes), X gain, Y gain (relative).
const STEPS: [f64; N_PARAMS] = [
    1e-6, 1e-6, 1e-6, 1e-3, 1e-3, 1e-3, 1e-3, 1e-6, 1e-2, 1e-6, 1e-6,
];

/// `model` moved by the parameter departures `p` (the fit's parameters, in
/// the order of [`GalvoCalibration::parameter_covariance`]).
pub fn perturbed(model: &GalvoModel, p: &[f64; N_PARAMS]) -> GalvoModel {
    model_from(model, p)
}

/// The parameters' covariance at `model`: s²(JᵀJ)⁻¹ with the Jacobian of
/// the pixel residuals by central differences and s² their variance per
/// degree of freedom.
fn parameter_covariance(
    camera: &CameraModel,
    model: &GalvoModel,
    samples: &[GalvoSample],
) -> Option<Vec<[f64; N_PARAMS]>> {
    let r0 = residuals_at(camera, model, samples, &[0.0; N_PARAMS])?;
    let m = r0.len();
    if m <= N_PARAMS {
        return None;
    }
    let mut j = nalgebra::DMatrix::zeros(m, N_PARAMS);
    for k in 0..N_PARAMS {
        let mut plus = [0.0; N_PARAMS];
        let mut minus = [0.0; N_PARAMS];
        plus[k] = STEPS[k];
        minus[k] = -STEPS[k];
        let rp = residuals_at(camera, model, samples, &plus)?;
        let rm = residuals_at(camera, model, samples, &minus)?;
        j.set_column(k, &((rp - rm) / (2.0 * STEPS[k])));
    }
    let s2 = r0.norm_squared() / (m - N_PARAMS) as f64;
    let inv = (j.transpose() * &j).try_inverse()?;
    let rows: Vec<[f64; N_PARAMS]> = (0..N_PARAMS)
        .map(|a| std::array::from_fn(|b| s2 * inv[(a, b)]))
        .collect();
    rows.iter().flatten().all(|v| v.is_finite()).then_some(rows)
}

fn model_from(start: &GalvoModel, p: &[f64]) -> GalvoModel {
    let turn = UnitQuaternion::from_scaled_axis(Vector3::new(p[0], p[1], p[2]));
    GalvoModel {
        cam_from_galvo: Isometry3::from_parts(
            Translation3::from(
                start.cam_from_galvo.translation.vector + Vector3::new(p[3], p[4], p[5]),
            ),
            start.cam_from_galvo.rotation * turn,
        ),
        geometry: GalvoGeometry {
            mirror_separation_mm: start.geometry.mirror_separation_mm + p[6],
            axis_skew_rad: start.geometry.axis_skew_rad + p[7],
        },
        x_map: GalvoCodeMap {
            zero_code: start.x_map.zero_code + p[8],
            rad_per_code: start.x_map.rad_per_code * (1.0 + p[9]),
        },
        y_map: GalvoCodeMap {
            zero_code: start.y_map.zero_code,
            rad_per_code: start.y_map.rad_per_code * (1.0 + p[10]),
        },
    }
}

/// Where the model puts the spot of a sample: the point at the measured
/// range along the predicted beam, projected.
fn predicted_pixel(
    camera: &CameraModel,
    model: &GalvoModel,
    s: &GalvoSample,
) -> Option<(Point2<f64>, nalgebra::Point3<f64>)> {
    let beam = model.beam_in_cam(s.codes).ok()?;
    let p = beam.at(s.range_mm - beam.internal_path_mm);
    camera.project(&p).ok().map(|px| (px, p))
}

fn residuals_at(
    camera: &CameraModel,
    start: &GalvoModel,
    samples: &[GalvoSample],
    p: &[f64],
) -> Option<DVector<f64>> {
    let model = model_from(start, p);
    let mut r = DVector::zeros(2 * samples.len());
    for (i, s) in samples.iter().enumerate() {
        let (px, _) = predicted_pixel(camera, &model, s)?;
        r[2 * i] = px.x - s.spot_px[0];
        r[2 * i + 1] = px.y - s.spot_px[1];
    }
    Some(r)
}

fn solve(
    camera: &CameraModel,
    start: &GalvoModel,
    samples: &[GalvoSample],
) -> Result<GalvoModel, GalvoCalError> {
    let p = crate::geometry::lm::minimize(
        |p| residuals_at(camera, start, samples, p),
        &[0.0; N_PARAMS],
        &STEPS,
    )
    .map_err(GalvoCalError::Fit)?;
    Ok(model_from(start, &p))
}

/// Per-sample reprojection error (px) and ray distance (mm) under a model.
fn errors(
    camera: &CameraModel,
    model: &GalvoModel,
    samples: &[GalvoSample],
) -> Vec<Option<(f64, f64)>> {
    samples
        .iter()
        .map(|s| {
            let (px, p) = predicted_pixel(camera, model, s)?;
            let seen = Point2::new(s.spot_px[0], s.spot_px[1]);
            let ray = camera.pixel_to_ray(&seen).ok()?.into_inner();
            let off = p.coords - ray * p.coords.dot(&ray);
            Some(((px - seen).norm(), off.norm()))
        })
        .collect()
}

/// Fits the beam model to raster samples, starting from `start` (the
/// nominal model). Samples whose error is far beyond the rest (a glint
/// taken for the spot, a multipath range) are dropped and the fit redone.
pub fn fit(
    camera: &CameraModel,
    start: &GalvoModel,
    samples: &[GalvoSample],
) -> Result<GalvoFit, GalvoCalError> {
    const NEEDED: usize = 12;
    if samples.len() < NEEDED {
        return Err(GalvoCalError::TooFew {
            needed: NEEDED,
            got: samples.len(),
        });
    }
    let mut used: Vec<GalvoSample> = samples.to_vec();
    let mut model = solve(camera, start, &used)?;
    for _ in 0..2 {
        let err = errors(camera, &model, &used);
        let mut norms: Vec<f64> = err.iter().flatten().map(|e| e.0).collect();
        norms.sort_by(f64::total_cmp);
        let median = norms.get(norms.len() / 2).copied().unwrap_or(0.0);
        let limit = (5.0 * median).max(1.0);
        let keep: Vec<GalvoSample> = used
            .iter()
            .zip(&err)
            .filter(|(_, e)| e.is_some_and(|e| e.0 <= limit))
            .map(|(s, _)| *s)
            .collect();
        if keep.len() == used.len() {
            break;
        }
        if keep.len() < NEEDED {
            return Err(GalvoCalError::TooFew {
                needed: NEEDED,
                got: keep.len(),
            });
        }
        used = keep;
        model = solve(camera, &model, &used)?;
    }
    let err: Vec<(f64, f64)> = errors(camera, &model, &used)
        .into_iter()
        .flatten()
        .collect();
    let n = err.len().max(1) as f64;
    Ok(GalvoFit {
        model,
        rms_px: (err.iter().map(|e| e.0 * e.0).sum::<f64>() / n).sqrt(),
        worst_px: err.iter().map(|e| e.0).fold(0.0, f64::max),
        rms_mm: (err.iter().map(|e| e.1 * e.1).sum::<f64>() / n).sqrt(),
        samples_used: used.len(),
        samples_rejected: samples.len() - used.len(),
        covariance: parameter_covariance(camera, &model, &used),
    })
}

/// The raster: a grid of beam directions (optical angles) around the
/// camera's view of the plate centre, aimed with the nominal model.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RasterPlan {
    /// Raster points across.
    pub cols: usize,
    /// Raster points down.
    pub rows: usize,
    /// Half widths of the grid in optical angle, x and y, degrees.
    pub half_angle_deg: [f64; 2],
    /// Pixel the grid is centred on (`None`: the image centre).
    pub centre_px: Option<[f64; 2]>,
    /// Readings per raster point (their median is used).
    pub shots: usize,
    /// Side of the square searched for the spot around its predicted pixel, px.
    pub roi_px: u32,
}

impl Default for RasterPlan {
    fn default() -> Self {
        Self {
            cols: 11,
            rows: 9,
            half_angle_deg: [9.0, 8.0],
            centre_px: None,
            shots: 5,
            roi_px: 160,
        }
    }
}

/// What one raster pass produced.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct RasterPass {
    /// The points with a spot seen and a range read.
    pub samples: Vec<GalvoSample>,
    /// Points with no range (a hole, off the plate) or no spot seen.
    pub missed: usize,
}

/// Rasters the galvo with the plate at `depth_mm`: at each grid point the
/// head is steered and settled, the range read, and the spot found in the
/// first frame exposed after the head came to rest. `progress(done, total)`
/// is called after each point.
pub fn raster(
    station: &mut Station,
    camera: &CameraModel,
    range: &RangeCalibration,
    nominal: &GalvoModel,
    depth_mm: f64,
    plan: &RasterPlan,
    progress: &mut dyn FnMut(usize, usize),
) -> Result<RasterPass, GalvoCalError> {
    if plan.cols < 2
        || plan.rows < 2
        || plan
            .half_angle_deg
            .iter()
            .any(|a| !(0.1..=40.0).contains(a))
    {
        return Err(GalvoCalError::Input(format!(
            "raster: expected at least 2×2 points within 0.1–40° each way, found {}×{} over ±{:?}°",
            plan.cols, plan.rows, plan.half_angle_deg
        )));
    }
    let detector = ClassicDetector::default();
    let centre = plan.centre_px.map_or_else(
        || {
            Point2::new(
                f64::from(camera.width) / 2.0,
                f64::from(camera.height) / 2.0,
            )
        },
        |c| Point2::new(c[0], c[1]),
    );
    let bad = |e: crate::geometry::GeometryError| {
        GalvoCalError::Input(format!("raster centre: {e}", e = crate::util::Chain(&e)))
    };
    let ray = camera.pixel_to_ray(&centre).map_err(bad)?;
    let target = nalgebra::Point3::from(ray.into_inner() * (depth_mm / ray.z.max(1e-6)));
    let middle = nominal.angles_for_target_in_cam(&target).map_err(bad)?;
    let total = plan.cols * plan.rows;
    let mut pass = RasterPass::default();
    for j in 0..plan.rows {
        for i in 0..plan.cols {
            let fx = 2.0 * i as f64 / (plan.cols - 1) as f64 - 1.0;
            let fy = 2.0 * j as f64 / (plan.rows - 1) as f64 - 1.0;
            // Mechanical angle = optical / 2.
            let angles = crate::geometry::MirrorAngles {
                x_rad: middle.x_rad + fx * plan.half_angle_deg[0].to_radians() / 2.0,
                y_rad: middle.y_rad + fy * plan.half_angle_deg[1].to_radians() / 2.0,
            };
            let codes = match (
                nominal.x_map.code(angles.x_rad),
                nominal.y_map.code(angles.y_rad),
            ) {
                (Ok(x), Ok(y)) => GalvoCodes { x, y },
                _ => {
                    pass.missed += 1;
                    continue;
                }
            };
            match raster_point(station, camera, range, nominal, &detector, codes, plan)? {
                Some(s) => pass.samples.push(s),
                None => pass.missed += 1,
            }
            progress(j * plan.cols + i + 1, total);
        }
    }
    Ok(pass)
}

fn raster_point(
    station: &mut Station,
    camera: &CameraModel,
    range: &RangeCalibration,
    nominal: &GalvoModel,
    detector: &ClassicDetector,
    codes: GalvoCodes,
    plan: &RasterPlan,
) -> Result<Option<GalvoSample>, GalvoCalError> {
    let Some(shot) = steer_and_range(station, codes, plan.shots)? else {
        return Ok(None);
    };
    let range_mm = range.correct(shot.raw_mm);
    let frame = frame_after(station, shot.at_rest_since)?;
    let guess = GalvoSample {
        codes,
        spot_px: [0.0, 0.0],
        range_mm,
    };
    let Some((predicted, _)) = predicted_pixel(camera, nominal, &guess) else {
        return Ok(None);
    };
    Ok(
        spot_near(detector, &frame, predicted, plan.roi_px).map(|spot| GalvoSample {
            spot_px: [spot.x, spot.y],
            ..guess
        }),
    )
}

/// The result of the whole procedure.
#[derive(Debug, Clone, PartialEq)]
pub struct GalvoRun {
    /// The model fitted to all samples.
    pub fit: GalvoFit,
    /// Every usable sample, all plate distances together.
    pub samples: Vec<GalvoSample>,
    /// Raster points with no spot or no range, all distances together.
    pub missed: usize,
}

/// The automatic procedure: for each plate distance, `place` puts the plate
/// there (the simulator moves it; on a real station the technician is asked
/// to), then the raster runs; finally the model is fitted to all samples.
#[allow(clippy::too_many_arguments)]
pub fn run(
    station: &mut Station,
    camera: &CameraModel,
    range: &RangeCalibration,
    nominal: &GalvoModel,
    distances_mm: &[f64],
    plan: &RasterPlan,
    place: &mut dyn FnMut(f64) -> Result<(), TechnicianError>,
    progress: &mut dyn FnMut(f64, usize, usize),
) -> Result<GalvoRun, GalvoCalError> {
    if distances_mm.len() < 2 {
        return Err(GalvoCalError::Input(format!(
            "galvo calibration needs the plate at two or more distances, found {}",
            distances_mm.len()
        )));
    }
    let mut samples = Vec::new();
    let mut missed = 0;
    for &d in distances_mm {
        place(d)?;
        let pass = raster(station, camera, range, nominal, d, plan, &mut |i, n| {
            progress(d, i, n)
        })?;
        samples.extend(pass.samples);
        missed += pass.missed;
    }
    let fit = fit(camera, nominal, &samples)?;
    Ok(GalvoRun {
        fit,
        samples,
        missed,
    })
}
