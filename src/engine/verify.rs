//! The daily verification (`ylgs calibrate verify`): does the calibrated
//! station still measure the plate where its calibrations say it is?
//!
//! Next to each of N layout holes spread over the sheet the check picks a
//! point of bare plate (the point near the hole farthest from every hole's
//! rim, on the side towards the layout's middle), aims the beam at it
//! through the galvo model, ranges it (median of `shots`), finds the spot
//! in a frame exposed after the beam came to rest, and fuses spot pixel and
//! range into a 3D point M (the exact ray–sphere solution, as the engine
//! does). Where the calibrations say that beam lands is B: the galvo
//! model's beam for the codes sent, met with the plate plane of the plate
//! calibration. The hole's residual is |M − B|, mm (its in-plane and
//! normal parts in the plate frame are reported too): a galvo model that
//! points or ranges from the wrong place, a range correction gone off, a
//! camera or a plate that moved all open it.
//!
//! **The tolerance.** Each point's residual has a predicted covariance,
//! the sum of
//! - the calibrations' own uncertainty: `SystematicModel` (camera
//!   intrinsics covariance, galvo parameter covariance, range σ(k), σ(b)
//!   and correlation) recomputes M and B from the same observations (spot
//!   pixel, raw range, codes) under each calibration moved ±1σ along each
//!   of its directions;
//! - the plate calibration's σ of the plate's depth along its normal
//!   (`plate_depth_std_mm`), which moves B along the beam;
//! - the measurement noise: the median range's σ (the engine's noise
//!   model: σ(r) measured by the range calibration) and the spot
//!   centroid's σ ([`SPOT_SIGMA_PX`]), each carried into M.
//!
//! A point's predicted σ is √(trace C): the RMS of its 3D residual when
//! every stated uncertainty is right. The tolerance is `k_sigma` (3 by
//! default) times the largest σ of the points measured, one number for
//! all holes, printed beside the residuals. The camera's moves are not
//! carried into the plate pose it was fitted with (their correlation
//! would lower the prediction), so the tolerance errs wide. A check that
//! measured fewer than half the points it planned FAILs.

use nalgebra::{Isometry3, Matrix3, Point2, Point3, Vector3};
use serde::Serialize;

use super::noise::NoiseModel;
use super::torch::TorchGeometry;
use super::uncertainty::{CalibratedModel, Depends, SystematicModel};
use crate::calibration::measure::{frame_after, spot_near, steer_and_range};
use crate::calibration::set::CalibrationSet;
use crate::config::StationConfig;
use crate::devices::DeviceError;
use crate::geometry::{GalvoCodes, fusion};
use crate::layout::Layout;
use crate::station::Station;
use crate::vision::classic::ClassicDetector;

/// σ of the laser spot's centroid on the plate, px (the red-excess
/// subpixel centroid on a 3–6 px core; the galvo fit's pixel residuals,
/// 0.2 px RMS on the simulated station, hold the model's error as well).
pub const SPOT_SIGMA_PX: f64 = 0.25;

/// Why a verification could not be run.
#[derive(Debug, thiserror::Error)]
pub enum VerifyError {
    /// A device failed.
    #[error(transparent)]
    Device(#[from] DeviceError),
    /// The check cannot be planned (named in the message).
    #[error("verification: {0}")]
    Plan(String),
    /// A calibration the check rests on is not from its own file.
    #[error("cannot verify: {0}")]
    NotCalibrated(String),
}

/// The job's name in the engine's progress, prompt and failure events
/// (the wizard's Verification page follows those).
pub const JOB: &str = "verification";

/// The calibrations the check rests on: each must come from its own file.
const NEEDS: [&str; 4] = ["camera", "range", "galvo", "plate"];

/// Refuses a check on calibrations that are not from their own files in
/// `calib_dir` (nominal values or a `.bak`): it would verify nothing.
pub fn ready(cal: &CalibrationSet, calib_dir: &std::path::Path) -> Result<(), VerifyError> {
    for p in cal.provenance.iter().filter(|p| NEEDS.contains(&p.name)) {
        if let Some(problem) = &p.problem {
            return Err(VerifyError::NotCalibrated(problem.clone()));
        }
        if p.file.is_none() {
            return Err(VerifyError::NotCalibrated(format!(
                "no {} calibration in {} (expected {}); calibrate the station first",
                p.name,
                calib_dir.display(),
                p.expected.display()
            )));
        }
    }
    Ok(())
}

/// What to measure.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct VerifyPlan {
    /// Holes to check (2–64).
    pub holes: usize,
    /// Range readings per point (median).
    pub shots: usize,
    /// The tolerance in predicted σ.
    pub k_sigma: f64,
    /// Side of the square the spot is searched in, px.
    pub roi_px: u32,
}

impl Default for VerifyPlan {
    fn default() -> Self {
        Self {
            holes: 8,
            shots: 60,
            k_sigma: 3.0,
            roi_px: 96,
        }
    }
}

/// One hole's check.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct PointCheck {
    /// The hole next to which the plate was measured.
    pub hole_id: String,
    /// The point aimed at, plate frame, mm.
    pub aim_in_plate_mm: [f64; 2],
    /// The measured point M, plate frame, mm.
    pub measured_in_plate_mm: [f64; 3],
    /// |M − B|, mm.
    pub residual_mm: f64,
    /// Its part in the plate's plane, mm.
    pub in_plane_mm: f64,
    /// Its part along the plate's normal (signed: towards the camera), mm.
    pub normal_mm: f64,
    /// The residual's predicted σ (√trace of its covariance), mm.
    pub sigma_mm: f64,
    /// Its parts, mm (√trace of each): each calibration that states its
    /// uncertainty, the plate's depth, the range noise, the spot centroid.
    pub sigma_parts_mm: Vec<(String, f64)>,
    /// The spot as seen, px.
    pub spot_px: [f64; 2],
}

/// A hole that could not be measured, and why.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Missed {
    /// The hole.
    pub hole_id: String,
    /// Why (one sentence).
    pub reason: String,
}

/// The verification's result.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Verification {
    /// Each measured hole.
    pub points: Vec<PointCheck>,
    /// Each hole planned but not measured.
    pub missed: Vec<Missed>,
    /// Holes planned.
    pub planned: usize,
    /// RMS of the residuals, mm.
    pub rms_mm: f64,
    /// The largest residual: hole and mm.
    pub worst: Option<(String, f64)>,
    /// The largest predicted σ of a point, mm.
    pub sigma_mm: f64,
    /// The tolerance every residual is held to, mm (`k_sigma` × `sigma_mm`).
    pub tolerance_mm: f64,
    /// The tolerance in σ.
    pub k_sigma: f64,
    /// Every residual within the tolerance, and at least half the points measured.
    pub pass: bool,
    /// Why it failed, in one sentence (`None` on a PASS).
    pub reason: Option<String>,
}

/// The station's side of the check: what it is checked against.
pub struct VerifyInputs<'a> {
    /// The station file.
    pub config: &'a StationConfig,
    /// The calibrations in force.
    pub cal: &'a CalibrationSet,
    /// The plate's layout (the one the plate calibration registered).
    pub layout: &'a Layout,
}

/// A point to measure: the hole and the bare plate point next to it.
#[derive(Debug, Clone, PartialEq)]
struct Target {
    hole: usize,
    aim: Point2<f64>,
}

/// What one point's measurement saw.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Observation {
    codes: GalvoCodes,
    raw_mm: f64,
    spot: Point2<f64>,
}

/// Runs the check on a station whose view of the plate is clear.
pub fn run(
    station: &mut Station,
    inputs: &VerifyInputs<'_>,
    plan: &VerifyPlan,
    progress: &mut dyn FnMut(&str, usize, usize),
) -> Result<Verification, VerifyError> {
    if !(2..=64).contains(&plan.holes) {
        return Err(VerifyError::Plan(format!(
            "expected 2–64 holes to check, found {}",
            plan.holes
        )));
    }
    let targets = plan_targets(inputs, plan.holes)?;
    let geom = TorchGeometry::new(&inputs.config.torch, inputs.cal).map_err(|e| {
        VerifyError::Plan(format!(
            "the torch geometry: {e}",
            e = crate::util::Chain(&e)
        ))
    })?;
    let systematic = SystematicModel::new(inputs.cal, &geom);
    let noise = NoiseModel::new(inputs.config, inputs.cal);
    let detector = ClassicDetector::default();
    let mut points = Vec::new();
    let mut missed = Vec::new();
    for (i, t) in targets.iter().enumerate() {
        let hole_id = inputs.layout.holes[t.hole].id.clone();
        progress("ranging the plate next to the holes", i + 1, targets.len());
        match measure(station, inputs, plan, &detector, t)? {
            Ok(obs) => match check(inputs, &systematic, &noise, plan, t, &obs) {
                Some(p) => points.push(PointCheck { hole_id, ..p }),
                None => missed.push(Missed {
                    hole_id,
                    reason: "the spot and range give no point on the beam".into(),
                }),
            },
            Err(why) => missed.push(Missed {
                hole_id,
                reason: crate::util::chain(&why),
            }),
        }
    }
    Ok(verdict(points, missed, targets.len(), plan.k_sigma))
}

/// The points aimed at: `n` holes whose centres the plate calibration puts
/// in the picture and in the galvo's reach, spread over the sheet
/// (farthest-point order from the hole farthest from the middle), each
/// with the bare plate point next to it.
fn plan_targets(inputs: &VerifyInputs<'_>, n: usize) -> Result<Vec<Target>, VerifyError> {
    let cal = inputs.cal;
    let cam = &cal.camera;
    let pose = cal.cam_from_plate;
    let margin = 40.0;
    let (w, h) = (f64::from(cam.width), f64::from(cam.height));
    let holes = &inputs.layout.holes;
    let reachable: Vec<usize> = (0..holes.len())
        .filter(|&i| {
            let p = pose.transform_point(&Point3::new(holes[i].x_mm, holes[i].y_mm, 0.0));
            let seen = cam.project(&p).is_ok_and(|q| {
                q.x > margin && q.y > margin && q.x < w - margin && q.y < h - margin
            });
            seen && cal.galvo.codes_for_target_in_cam(&p).is_ok()
        })
        .collect();
    if reachable.len() < n {
        return Err(VerifyError::Plan(format!(
            "{} holes are in the picture and the galvo's reach; {n} were asked for",
            reachable.len()
        )));
    }
    let centre = reachable.iter().fold(Vector3::zeros(), |a, &i| {
        a + Vector3::new(holes[i].x_mm, holes[i].y_mm, 0.0)
    }) / reachable.len() as f64;
    let middle = Point2::new(centre.x, centre.y);
    let at = |i: usize| Point2::new(holes[i].x_mm, holes[i].y_mm);
    let mut targets: Vec<Target> = Vec::new();
    let mut candidates = reachable;
    while targets.len() < n && !candidates.is_empty() {
        let far = |i: usize| {
            if targets.is_empty() {
                (at(i) - middle).norm()
            } else {
                targets
                    .iter()
                    .map(|t| (at(i) - at(t.hole)).norm())
                    .fold(f64::INFINITY, f64::min)
            }
        };
        let Some(k) = (0..candidates.len())
            .max_by(|&a, &b| far(candidates[a]).total_cmp(&far(candidates[b])))
        else {
            break;
        };
        let hole = candidates.swap_remove(k);
        if let Some(aim) = bare_point_next_to(inputs.layout, hole, &middle) {
            targets.push(Target { hole, aim });
        }
    }
    if targets.len() < n {
        return Err(VerifyError::Plan(format!(
            "only {} holes have bare plate next to them (2 mm clear of every rim); {n} were asked for",
            targets.len()
        )));
    }
    Ok(targets)
}

/// Clearance a ranged point keeps from every hole's rim, mm (the beam's
/// footprint at 1.5 m is about 1.7 mm across).
const CLEARANCE_MM: f64 = 2.0;

/// The plate point near hole `i` farthest from every rim (searched on
/// rings around it, on the side towards `middle`), when it is at least
/// [`CLEARANCE_MM`] clear.
fn bare_point_next_to(layout: &Layout, i: usize, middle: &Point2<f64>) -> Option<Point2<f64>> {
    let hole = &layout.holes[i];
    let c = Point2::new(hole.x_mm, hole.y_mm);
    let r = hole.diameter_mm.max(0.0) / 2.0;
    let nearest = layout
        .holes
        .iter()
        .enumerate()
        .filter(|&(j, _)| j != i)
        .map(|(_, h)| (Point2::new(h.x_mm, h.y_mm) - c).norm())
        .fold(f64::INFINITY, f64::min);
    let reach = if nearest.is_finite() {
        nearest
    } else {
        r + 10.0
    };
    let near: Vec<(Point2<f64>, f64)> = layout
        .holes
        .iter()
        .map(|h| (Point2::new(h.x_mm, h.y_mm), h.diameter_mm.max(0.0) / 2.0))
        .filter(|(p, rj)| (p - c).norm() <= reach * 2.0 + rj + r)
        .collect();
    let inward = middle - c;
    let mut best: Option<(Point2<f64>, f64)> = None;
    for ring in 1..=6 {
        let rho = r + (reach - r) * f64::from(ring) / 6.0;
        for k in 0..24 {
            let a = f64::from(k) * std::f64::consts::TAU / 24.0;
            let q = c + Vector3::new(a.cos(), a.sin(), 0.0).xy() * rho;
            if inward.norm() > 1e-9 && (q - c).dot(&inward) < 0.0 {
                continue;
            }
            let clear = near
                .iter()
                .map(|(p, rj)| (q - p).norm() - rj)
                .fold(f64::INFINITY, f64::min);
            if best.is_none_or(|(_, b)| clear > b) {
                best = Some((q, clear));
            }
        }
    }
    best.filter(|(_, clear)| *clear >= CLEARANCE_MM)
        .map(|(q, _)| q)
}

/// Why one verification point was not measured.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum Unmeasured {
    /// The galvo model has no codes for the aim point.
    #[error("the galvo cannot aim there")]
    OutOfReach,
    /// Too few of the range readings asked for came back.
    #[error("fewer than half of {shots} range readings came back")]
    FewReadings {
        /// Readings asked for.
        shots: usize,
    },
    /// The aim point projects behind the camera.
    #[error("the point is behind the camera")]
    BehindCamera,
    /// No spot was found where the beam should land.
    #[error("no laser spot within {half_roi_px} px of ({x:.0}, {y:.0})")]
    NoSpot {
        /// Half the search region's side, px.
        half_roi_px: u32,
        /// The predicted spot, px.
        x: f64,
        /// The predicted spot, px.
        y: f64,
    },
}

/// Aims, ranges and finds the spot for one target; a point not measured
/// is `Ok(Err(why))`.
fn measure(
    station: &mut Station,
    inputs: &VerifyInputs<'_>,
    plan: &VerifyPlan,
    detector: &ClassicDetector,
    t: &Target,
) -> Result<Result<Observation, Unmeasured>, VerifyError> {
    let cal = inputs.cal;
    let aim = cal
        .cam_from_plate
        .transform_point(&Point3::new(t.aim.x, t.aim.y, 0.0));
    let Ok(codes) = cal.galvo.codes_for_target_in_cam(&aim) else {
        return Ok(Err(Unmeasured::OutOfReach));
    };
    let Some(shot) = steer_and_range(station, codes, plan.shots)? else {
        return Ok(Err(Unmeasured::FewReadings { shots: plan.shots }));
    };
    let frame = frame_after(station, shot.at_rest_since)?;
    let Ok(predicted) = cal.camera.project(&aim) else {
        return Ok(Err(Unmeasured::BehindCamera));
    };
    match spot_near(detector, &frame, predicted, plan.roi_px) {
        Some(spot) => Ok(Ok(Observation {
            codes,
            raw_mm: shot.raw_mm,
            spot,
        })),
        None => Ok(Err(Unmeasured::NoSpot {
            half_roi_px: plan.roi_px / 2,
            x: predicted.x,
            y: predicted.y,
        })),
    }
}

/// M − B (camera frame, mm) under a calibration model, from the same
/// observation: `raw_mm` and `spot` as measured.
fn residual_under(
    m: &CalibratedModel,
    cam_from_plate: &Isometry3<f64>,
    obs: &Observation,
    raw_mm: f64,
    spot: &Point2<f64>,
) -> Option<Vector3<f64>> {
    let beam = m.galvo.beam_in_cam(obs.codes).ok()?;
    let outside = m.corrected_range_mm(raw_mm) - beam.internal_path_mm;
    let measured = fusion::exact_point(&m.camera, spot, outside, &beam.origin).ok()?;
    let landed = beam_on_plate(cam_from_plate, &beam.origin, &beam.direction)?;
    Some(measured - landed)
}

/// Where a ray meets the plate plane (camera frame).
fn beam_on_plate(
    cam_from_plate: &Isometry3<f64>,
    origin: &Point3<f64>,
    direction: &Vector3<f64>,
) -> Option<Point3<f64>> {
    let n = cam_from_plate.rotation * Vector3::z();
    let o = Point3::from(cam_from_plate.translation.vector);
    let denom = direction.dot(&n);
    if denom.abs() < 1e-9 {
        return None;
    }
    let s = (o - origin).dot(&n) / denom;
    (s > 0.0).then(|| origin + direction * s)
}

/// One point's residual and its predicted σ.
fn check(
    inputs: &VerifyInputs<'_>,
    systematic: &SystematicModel,
    noise: &NoiseModel,
    plan: &VerifyPlan,
    t: &Target,
    obs: &Observation,
) -> Option<PointCheck> {
    let pose = inputs.cal.cam_from_plate;
    let nominal = systematic.nominal();
    let at = |raw: f64, spot: &Point2<f64>| residual_under(nominal, &pose, obs, raw, spot);
    let r = at(obs.raw_mm, &obs.spot)?;
    let mut parts: Vec<(String, Matrix3<f64>)> = systematic
        .budget(Depends::LASER, |m| {
            residual_under(m, &pose, obs, obs.raw_mm, &obs.spot).map(Point3::from)
        })
        .into_iter()
        .map(|(source, c)| (format!("{source:?}").to_lowercase(), c))
        .collect();
    // Measurement noise: the median range and the spot centroid, each
    // moved by its σ (central differences).
    let range_sigma = noise.range_median_sigma_mm(obs.raw_mm, plan.shots) / nominal.range_k;
    let spread = |plus: Option<Vector3<f64>>, minus: Option<Vector3<f64>>| {
        let (p, m) = (plus?, minus?);
        let half = (p - m) / 2.0;
        Some(half * half.transpose())
    };
    if let Some(c) = spread(
        at(obs.raw_mm + range_sigma, &obs.spot),
        at(obs.raw_mm - range_sigma, &obs.spot),
    ) {
        parts.push(("range noise".into(), c));
    }
    let mut spot = Matrix3::zeros();
    for d in [Vector3::x(), Vector3::y()] {
        let shift = d.xy() * SPOT_SIGMA_PX;
        if let Some(c) = spread(
            at(obs.raw_mm, &(obs.spot + shift)),
            at(obs.raw_mm, &(obs.spot - shift)),
        ) {
            spot += c;
        }
    }
    parts.push(("spot centroid".into(), spot));
    // The plate's depth: B moves along the beam.
    if let Some(depth) = inputs.cal.plate_depth_std_mm
        && let Ok(beam) = nominal.galvo.beam_in_cam(obs.codes)
    {
        let n = pose.rotation * Vector3::z();
        let u = beam.direction.into_inner();
        let along = u.dot(&n);
        if along.abs() > 1e-6 {
            let shift = u * (depth / along);
            parts.push(("plate depth".into(), shift * shift.transpose()));
        }
    }
    let cov = parts.iter().fold(Matrix3::zeros(), |a, (_, c)| a + c);
    let in_plate = pose.rotation.inverse() * r;
    let landed_plate = {
        let beam = nominal.galvo.beam_in_cam(obs.codes).ok()?;
        beam_on_plate(&pose, &beam.origin, &beam.direction)?
    };
    let m_plate = pose.inverse_transform_point(&(landed_plate + r));
    Some(PointCheck {
        hole_id: String::new(),
        aim_in_plate_mm: [t.aim.x, t.aim.y],
        measured_in_plate_mm: [m_plate.x, m_plate.y, m_plate.z],
        residual_mm: r.norm(),
        in_plane_mm: in_plate.xy().norm(),
        normal_mm: in_plate.z,
        sigma_mm: crate::geometry::metrics::sigma_radius(&cov),
        sigma_parts_mm: parts
            .iter()
            .filter(|(_, c)| c.trace() > 1e-12)
            .map(|(name, c)| (name.clone(), crate::geometry::metrics::sigma_radius(c)))
            .collect(),
        spot_px: [obs.spot.x, obs.spot.y],
    })
}

/// PASS or FAIL: every residual within k × the largest predicted σ, and at
/// least half the planned points measured.
fn verdict(
    points: Vec<PointCheck>,
    missed: Vec<Missed>,
    planned: usize,
    k_sigma: f64,
) -> Verification {
    let n = points.len();
    let rms_mm = if n == 0 {
        0.0
    } else {
        (points.iter().map(|p| p.residual_mm.powi(2)).sum::<f64>() / n as f64).sqrt()
    };
    let worst = points
        .iter()
        .max_by(|a, b| a.residual_mm.total_cmp(&b.residual_mm))
        .map(|p| (p.hole_id.clone(), p.residual_mm));
    let sigma_mm = points.iter().map(|p| p.sigma_mm).fold(0.0, f64::max);
    let tolerance_mm = k_sigma * sigma_mm;
    let over: Vec<&PointCheck> = points
        .iter()
        .filter(|p| p.residual_mm > tolerance_mm)
        .collect();
    let reason = if n * 2 < planned || n == 0 {
        Some(format!(
            "only {n} of {planned} points were measured ({})",
            missed
                .iter()
                .map(|m| format!("hole {}: {}", m.hole_id, m.reason))
                .collect::<Vec<_>>()
                .join("; ")
        ))
    } else if let (Some((hole, mm)), false) = (&worst, over.is_empty()) {
        Some(format!(
            "{} of {n} residuals exceed the tolerance of {tolerance_mm:.2} mm; the largest is \
             hole {hole}'s, {mm:.2} mm",
            over.len()
        ))
    } else {
        None
    };
    Verification {
        points,
        missed,
        planned,
        rms_mm,
        worst,
        sigma_mm,
        tolerance_mm,
        k_sigma,
        pass: reason.is_none(),
        reason,
    }
}

impl Verification {
    /// The journal record of this check, stamped now.
    pub fn record(
        &self,
        inputs: &VerifyInputs<'_>,
        operator: Option<String>,
    ) -> crate::layout::journal::VerificationRecord {
        use crate::layout::journal::{HoleResidual, VerificationRecord, iso8601};
        VerificationRecord {
            time: iso8601(std::time::SystemTime::now()),
            station: Some(inputs.config.name.clone()),
            operator,
            layout: Some(inputs.layout.identity()),
            calibrations: inputs.cal.journal_hashes(),
            pass: self.pass,
            tolerance_mm: self.tolerance_mm,
            rms_mm: Some(self.rms_mm),
            worst_mm: self.worst.as_ref().map(|w| w.1),
            holes: self
                .points
                .iter()
                .map(|p| HoleResidual {
                    hole_id: p.hole_id.clone(),
                    residual_mm: p.residual_mm,
                })
                .collect(),
            note: self.reason.clone(),
        }
    }

    /// The result in lines for the technician: each hole's residual beside
    /// the tolerance, the RMS, the largest, PASS or FAIL.
    pub fn lines(&self) -> Vec<String> {
        let mut out = vec![format!(
            "{} points measured next to {} planned holes; tolerance {:.2} mm \
             ({} × the largest predicted σ, {:.2} mm)",
            self.points.len(),
            self.planned,
            self.tolerance_mm,
            self.k_sigma,
            self.sigma_mm
        )];
        for p in &self.points {
            let flag = if p.residual_mm > self.tolerance_mm {
                "  over"
            } else {
                ""
            };
            out.push(format!(
                "hole {:>6}: residual {:.2} mm (in plane {:.2}, normal {:+.2}; σ {:.2}) \
                 ≤ {:.2} mm?{flag}",
                p.hole_id, p.residual_mm, p.in_plane_mm, p.normal_mm, p.sigma_mm, self.tolerance_mm
            ));
        }
        for m in &self.missed {
            out.push(format!("hole {:>6}: not measured: {}", m.hole_id, m.reason));
        }
        out.push(format!("RMS {:.2} mm", self.rms_mm));
        if let Some((hole, mm)) = &self.worst {
            out.push(format!("largest: hole {hole}, {mm:.2} mm"));
        }
        if let Some(r) = &self.reason {
            out.push(format!("FAIL: {r}"));
        }
        out
    }
}

/// The station's last verification as the journal holds it, in the
/// snapshot: the window's warning, the alarm and the operator view read it.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct VerificationStatus {
    /// The engine records to a journal (without one nothing is known).
    pub journal: bool,
    /// The newest verification record: when (seconds since the Unix
    /// epoch), whether it passed, its largest residual and tolerance, mm.
    pub last: Option<LastVerification>,
    /// The newest PASS, seconds since the Unix epoch.
    pub last_pass_unix_s: Option<f64>,
    /// How long a PASS holds, s (`[verification] interval_h`).
    pub interval_s: f64,
}

/// The newest verification record's facts.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct LastVerification {
    /// When it was made, seconds since the Unix epoch.
    pub unix_s: f64,
    /// It passed.
    pub pass: bool,
    /// Its largest residual, mm.
    pub worst_mm: Option<f64>,
    /// The hole of the largest residual.
    pub worst_hole: Option<String>,
    /// Its tolerance, mm.
    pub tolerance_mm: f64,
}

/// What the operator is told.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Verified {
    /// The last verification passed this many seconds ago, within the interval.
    Fresh(f64),
    /// The last PASS is this many seconds old, older than the interval.
    Stale(f64),
    /// The last verification failed (this many seconds ago).
    Failed(f64),
    /// The journal holds no verification.
    Never,
    /// No journal: nothing is known.
    NoJournal,
}

impl Default for VerificationStatus {
    fn default() -> Self {
        Self {
            journal: false,
            last: None,
            last_pass_unix_s: None,
            interval_s: 8.0 * 3600.0,
        }
    }
}

impl VerificationStatus {
    /// The status of a journal's verification records (oldest first).
    pub fn from_records(
        records: &[crate::layout::journal::VerificationRecord],
        interval_h: f64,
    ) -> Self {
        use crate::layout::journal::unix_s;
        let last = records.last().and_then(|r| {
            Some(LastVerification {
                unix_s: unix_s(&r.time)?,
                pass: r.pass,
                worst_mm: r.worst_mm,
                worst_hole: r
                    .holes
                    .iter()
                    .max_by(|a, b| a.residual_mm.total_cmp(&b.residual_mm))
                    .map(|h| h.hole_id.clone()),
                tolerance_mm: r.tolerance_mm,
            })
        });
        Self {
            journal: true,
            last,
            last_pass_unix_s: records
                .iter()
                .rev()
                .find(|r| r.pass)
                .and_then(|r| unix_s(&r.time)),
            interval_s: interval_h * 3600.0,
        }
    }

    /// The state at `now_unix_s`.
    pub fn state(&self, now_unix_s: f64) -> Verified {
        if !self.journal {
            return Verified::NoJournal;
        }
        let age = |t: f64| (now_unix_s - t).max(0.0);
        match (&self.last, self.last_pass_unix_s) {
            (Some(l), _) if !l.pass => Verified::Failed(age(l.unix_s)),
            (_, Some(t)) if age(t) > self.interval_s => Verified::Stale(age(t)),
            (_, Some(t)) => Verified::Fresh(age(t)),
            _ => Verified::Never,
        }
    }

    /// The alarm's sentence when the station needs a verification (with a
    /// journal: never verified, the last PASS too old, or the last failed).
    pub fn alarm(&self, now_unix_s: f64) -> Option<String> {
        let hours = self.interval_s / 3600.0;
        match self.state(now_unix_s) {
            Verified::Fresh(_) | Verified::NoJournal => None,
            Verified::Never => Some(
                "not verified: the journal holds no verification; run ylgs calibrate verify".into(),
            ),
            Verified::Stale(age) => Some(format!(
                "not verified: the last PASS was {} ago, longer than {hours} h; run ylgs calibrate verify",
                age_text(age)
            )),
            Verified::Failed(age) => {
                let worst = self.last.as_ref().map_or(String::new(), |l| {
                    match (&l.worst_hole, l.worst_mm) {
                        (Some(h), Some(mm)) => {
                            format!(" (hole {h}: {mm:.2} mm against {:.2} mm)", l.tolerance_mm)
                        }
                        _ => String::new(),
                    }
                });
                Some(format!(
                    "not verified: the last verification, {} ago, FAILED{worst}",
                    age_text(age)
                ))
            }
        }
    }
}

/// An age for the operator: "40 s", "12 min", "2 h", "3 d".
pub fn age_text(s: f64) -> String {
    if s < 90.0 {
        format!("{:.0} s", s.max(0.0))
    } else if s < 90.0 * 60.0 {
        format!("{:.0} min", s / 60.0)
    } else if s < 48.0 * 3600.0 {
        format!("{:.0} h", s / 3600.0)
    } else {
        format!("{:.0} d", s / 86400.0)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::layout::journal::{VerificationRecord, iso8601, unix_s};

    fn rec(pass: bool, ago_s: u64) -> VerificationRecord {
        let t = std::time::SystemTime::now() - std::time::Duration::from_secs(ago_s);
        VerificationRecord {
            time: iso8601(t),
            station: None,
            operator: None,
            layout: None,
            calibrations: Vec::new(),
            pass,
            tolerance_mm: 1.5,
            rms_mm: Some(0.5),
            worst_mm: Some(if pass { 0.9 } else { 3.1 }),
            holes: vec![crate::layout::journal::HoleResidual {
                hole_id: "R3C4".into(),
                residual_mm: if pass { 0.9 } else { 3.1 },
            }],
            note: None,
        }
    }

    fn now() -> f64 {
        unix_s(&iso8601(std::time::SystemTime::now())).unwrap()
    }

    #[test]
    fn a_fresh_pass_a_stale_one_a_failure_and_none() {
        let fresh = VerificationStatus::from_records(&[rec(true, 7200)], 8.0);
        assert!(matches!(fresh.state(now()), Verified::Fresh(a) if (a - 7200.0).abs() < 5.0));
        assert_eq!(fresh.alarm(now()), None);
        let stale = VerificationStatus::from_records(&[rec(true, 9 * 3600)], 8.0);
        assert!(matches!(stale.state(now()), Verified::Stale(_)));
        let m = stale.alarm(now()).unwrap();
        assert!(m.contains("9 h ago, longer than 8 h"), "{m}");
        // A failure after a pass: failed, naming the hole.
        let failed = VerificationStatus::from_records(&[rec(true, 600), rec(false, 60)], 8.0);
        assert!(matches!(failed.state(now()), Verified::Failed(_)));
        let m = failed.alarm(now()).unwrap();
        assert!(
            m.contains("FAILED (hole R3C4: 3.10 mm against 1.50 mm)"),
            "{m}"
        );
        assert_eq!(
            failed.last_pass_unix_s.map(|t| (now() - t).round()),
            Some(600.0)
        );
        // A pass after a failure clears it.
        let again = VerificationStatus::from_records(&[rec(false, 600), rec(true, 60)], 8.0);
        assert!(matches!(again.state(now()), Verified::Fresh(_)));
        let none = VerificationStatus::from_records(&[], 8.0);
        assert_eq!(none.state(now()), Verified::Never);
        assert!(none.alarm(now()).is_some());
        let unknown = VerificationStatus::default();
        assert_eq!(unknown.state(now()), Verified::NoJournal);
        assert_eq!(unknown.alarm(now()), None);
    }

    #[test]
    fn ages_read_as_an_operator_says_them() {
        assert_eq!(age_text(40.0), "40 s");
        assert_eq!(age_text(720.0), "12 min");
        assert_eq!(age_text(7300.0), "2 h");
        assert_eq!(age_text(3.0 * 86400.0), "3 d");
    }

    fn layout() -> Layout {
        let holes = (0..30)
            .map(|i| crate::layout::Hole {
                id: format!("H{i}"),
                x_mm: f64::from(i % 6) * 32.0,
                y_mm: f64::from(i / 6) * 32.0,
                diameter_mm: 25.0,
                sequence: i as usize,
                row: None,
                col: None,
            })
            .collect();
        Layout {
            name: "grid".into(),
            holes,
            source: None,
        }
    }

    #[test]
    fn the_bare_point_next_to_a_hole_clears_every_rim() {
        let l = layout();
        let middle = Point2::new(80.0, 64.0);
        for i in 0..l.holes.len() {
            let q = bare_point_next_to(&l, i, &middle).unwrap();
            let clear = l
                .holes
                .iter()
                .map(|h| (Point2::new(h.x_mm, h.y_mm) - q).norm() - 12.5)
                .fold(f64::INFINITY, f64::min);
            // A square pitch of 32 mm with 25 mm holes: the gap's middle
            // between four holes clears each rim by 32/√2 − 12.5 ≈ 10.1 mm.
            assert!(clear > 9.0, "hole {i}: {q} clears by {clear}");
            let h = &l.holes[i];
            // Within the nearest neighbour's distance (the search's reach).
            assert!((Point2::new(h.x_mm, h.y_mm) - q).norm() <= 32.0 + 1e-9);
        }
        // Holes so wide that the gaps between four are under 2 mm
        // (22.6 mm from each centre, 22 mm radius): none.
        let mut tight = l.clone();
        for h in &mut tight.holes {
            h.diameter_mm = 44.0;
        }
        assert_eq!(bare_point_next_to(&tight, 7, &middle), None);
    }
}
