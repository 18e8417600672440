//! The systematic part of a tip estimate's covariance: what the
//! calibrations' own uncertainty moves the tip by. Every calibration in
//! force that states its uncertainty (the camera's intrinsics covariance,
//! the galvo fit's parameter covariance, the range fit's σ(k), σ(b) and
//! their correlation, the tool's tip and fiducial σ) gives 1σ directions in
//! its parameter space; the estimate is recomputed from the same
//! observations with the calibration moved each way along each direction
//! (central differences: first order, through the pose fit), and the
//! moves add up to the covariance. It does not average down over frames:
//! the filter keeps it apart from the measurement noise.

use nalgebra::{
    DMatrix, Isometry3, Matrix3, Matrix6, Point2, Point3, SMatrix, SVector, Vector3, Vector6,
};

use super::torch::TorchGeometry;
use super::ylgs::FiducialFix;
use crate::calibration::galvo::{N_PARAMS as GALVO_PARAMS, perturbed};
use crate::calibration::range::CyclicError;
use crate::calibration::set::CalibrationSet;
use crate::geometry::metrics::square_root_columns;
use crate::geometry::pose::{PixelObservation, RangeObservation};
use crate::geometry::{CameraModel, GalvoModel};

/// The calibrated quantities an estimate depends on.
#[derive(Debug, Clone, PartialEq)]
pub struct CalibratedModel {
    /// The camera's intrinsics.
    pub camera: CameraModel,
    /// The beam model.
    pub galvo: GalvoModel,
    /// The range correction `k·reading + b`: k.
    pub range_k: f64,
    /// The range correction's `b`, mm.
    pub range_b_mm: f64,
    /// The range correction's cyclic term, when the range fit found one.
    pub range_cyclic: Option<CyclicError>,
    /// How much longer a sticker reads than bare metal, mm (subtracted).
    pub sticker_bias_mm: f64,
    /// The fiducials in the torch frame, mm.
    pub fiducials: Vec<Point3<f64>>,
    /// Each tag's corners in the torch frame (as [`TorchGeometry::tags`]), mm.
    pub tags: Vec<[Point3<f64>; 4]>,
    /// The tip in the torch frame, mm.
    pub tip: Point3<f64>,
    /// Where the nozzle leaves the body, torch frame, mm (the drawing's).
    pub nozzle_base: Point3<f64>,
}

impl CalibratedModel {
    /// The model the calibrations in force and the torch geometry give.
    pub fn new(cal: &CalibrationSet, geom: &TorchGeometry) -> Self {
        Self {
            camera: cal.camera,
            galvo: cal.galvo,
            range_k: cal.range.k,
            range_b_mm: cal.range.b_mm,
            range_cyclic: cal.range.cyclic,
            sticker_bias_mm: cal.sticker_bias_in_force_mm(),
            fiducials: geom.fiducials.clone(),
            tags: geom.tags.iter().map(|t| t.corners).collect(),
            tip: geom.tip,
            nozzle_base: geom.nozzle_base,
        }
    }

    /// The nozzle's axis in the torch frame: the unit vector from where it
    /// leaves the body to the tip.
    pub fn nozzle_axis(&self) -> Vector3<f64> {
        (self.tip - self.nozzle_base).normalize()
    }

    /// A raw reading corrected by the range calibration under this model,
    /// mm (the sticker bias not subtracted).
    pub fn corrected_range_mm(&self, reading_mm: f64) -> f64 {
        crate::calibration::range::corrected_mm(
            self.range_k,
            self.range_b_mm,
            self.range_cyclic.as_ref(),
            reading_mm,
        )
    }
}

/// One 1σ direction in a calibration's parameters.
#[derive(Debug, Clone, PartialEq)]
enum Direction {
    /// fx fy cx cy k1 k2 p1 p2 k3.
    Camera([f64; 9]),
    Galvo([f64; GALVO_PARAMS]),
    /// k, b and the cyclic term's sine and cosine coefficients and
    /// period (mm).
    Range {
        dk: f64,
        db_mm: f64,
        dcyclic_mm: [f64; 3],
    },
    /// The sticker range bias, mm.
    StickerBias(f64),
    Fiducial {
        index: usize,
        delta: Vector3<f64>,
    },
    /// A tag moved as a whole: shifted, turned (a rotation vector about
    /// its centre) and scaled about its centre.
    Tag {
        index: usize,
        shift: Vector3<f64>,
        turn: Vector3<f64>,
        scale: f64,
    },
    Tip(Vector3<f64>),
}

impl Direction {
    /// The calibration this direction belongs to.
    fn source(&self) -> Source {
        match self {
            Direction::Camera(_) => Source::Camera,
            Direction::Galvo(_) => Source::Galvo,
            Direction::Range { .. } => Source::Range,
            Direction::StickerBias(_) => Source::StickerBias,
            Direction::Fiducial { .. } => Source::Stickers,
            Direction::Tag { .. } => Source::Tags,
            Direction::Tip(_) => Source::Tip,
        }
    }

    fn apply(&self, m: &CalibratedModel, sign: f64) -> CalibratedModel {
        let mut out = m.clone();
        match self {
            Direction::Camera(d) => out.camera = m.camera.moved(&d.map(|v| sign * v)),
            Direction::Galvo(d) => out.galvo = perturbed(&m.galvo, &d.map(|v| sign * v)),
            Direction::Range {
                dk,
                db_mm,
                dcyclic_mm,
            } => {
                out.range_k += sign * dk;
                out.range_b_mm += sign * db_mm;
                if let Some(c) = out.range_cyclic.as_mut() {
                    c.sin_mm += sign * dcyclic_mm[0];
                    c.cos_mm += sign * dcyclic_mm[1];
                    c.period_mm += sign * dcyclic_mm[2];
                }
            }
            Direction::StickerBias(s) => out.sticker_bias_mm += sign * s,
            Direction::Fiducial { index, delta } => {
                if let Some(f) = out.fiducials.get_mut(*index) {
                    *f += sign * delta;
                }
            }
            Direction::Tag {
                index,
                shift,
                turn,
                scale,
            } => {
                if let Some(corners) = out.tags.get_mut(*index) {
                    let centre = corners.iter().fold(Vector3::zeros(), |a, c| a + c.coords) / 4.0;
                    let r = nalgebra::Rotation3::from_scaled_axis(sign * turn);
                    for c in corners.iter_mut() {
                        let arm = r * (c.coords - centre) * (1.0 + sign * scale);
                        *c = Point3::from(centre + arm + sign * shift);
                    }
                }
            }
            Direction::Tip(d) => out.tip += sign * d,
        }
        out
    }
}

/// Where a systematic error comes from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
pub enum Source {
    /// The camera's intrinsics.
    Camera,
    /// The galvo's beam model.
    Galvo,
    /// The range correction.
    Range,
    /// The sticker-versus-metal range bias.
    StickerBias,
    /// The sticker layout (measured, or the face drawing's tolerance).
    Stickers,
    /// The tags as stuck on (the drawing's tolerance).
    Tags,
    /// The tool calibration's tip.
    Tip,
}

/// Which parts of the calibrations an estimate depends on.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Depends {
    /// The galvo and the range fit (the laser schemes).
    pub laser: bool,
    /// The fiducial layout (the schemes that use the stickers).
    pub fiducials: bool,
}

/// The calibrations' 1σ directions, computed once per calibration set.
#[derive(Debug, Clone, PartialEq)]
pub struct SystematicModel {
    nominal: CalibratedModel,
    directions: Vec<(Direction, Depends)>,
    /// The calibrations that state no uncertainty (their error is missing
    /// from every systematic covariance), by name.
    pub unstated: Vec<&'static str>,
}

impl Depends {
    /// Camera and tool only (ArUco; also the tag of directions every
    /// scheme feels).
    pub const CAMERA: Depends = Depends {
        laser: false,
        fiducials: false,
    };
    /// The laser's calibrations too (no stickers).
    pub const LASER: Depends = Depends {
        laser: true,
        fiducials: false,
    };
    /// The sticker layout too (no laser).
    pub const STICKERS: Depends = Depends {
        laser: false,
        fiducials: true,
    };
    /// Everything (YLGS).
    pub const LASER_AND_STICKERS: Depends = Depends {
        laser: true,
        fiducials: true,
    };
}

impl SystematicModel {
    /// The directions of every calibration in `cal` that states its
    /// uncertainty, of the fiducial layout (`geom.fiducial_sigma_mm`) and of
    /// the tags' tolerances (`geom.tag_sigma`).
    pub fn new(cal: &CalibrationSet, geom: &TorchGeometry) -> Self {
        let mut directions = Vec::new();
        let mut unstated = Vec::new();
        match &cal.camera_covariance {
            Some(c) => {
                let m = DMatrix::from_fn(9, 9, |i, j| c[i][j]);
                for col in square_root_columns(&m) {
                    let d: [f64; 9] = std::array::from_fn(|k| col[k]);
                    directions.push((Direction::Camera(d), Depends::CAMERA));
                }
            }
            None => unstated.push("camera"),
        }
        match &cal.galvo_covariance {
            Some(rows) => {
                let m = DMatrix::from_fn(GALVO_PARAMS, GALVO_PARAMS, |i, j| rows[i][j]);
                for col in square_root_columns(&m) {
                    let d: [f64; GALVO_PARAMS] = std::array::from_fn(|k| col[k]);
                    directions.push((Direction::Galvo(d), Depends::LASER));
                }
            }
            None => unstated.push("galvo"),
        }
        Self::range_directions(cal, &mut directions, &mut unstated);
        if let Some([_, s]) = cal.sticker_range_bias_mm
            && s > 0.0
        {
            directions.push((Direction::StickerBias(s), Depends::LASER));
        }
        let t = cal.tool_uncertainty;
        match t.tip_std_mm {
            Some(s) => {
                for (k, v) in s.iter().enumerate() {
                    let mut d = Vector3::zeros();
                    d[k] = *v;
                    directions.push((Direction::Tip(d), Depends::CAMERA));
                }
            }
            None => unstated.push("tool"),
        }
        for index in 0..geom.fiducials.len() {
            for (k, s) in geom.fiducial_sigma_mm.iter().enumerate() {
                if *s > 0.0 {
                    let mut delta = Vector3::zeros();
                    delta[k] = *s;
                    directions.push((Direction::Fiducial { index, delta }, Depends::STICKERS));
                }
            }
        }
        Self::tag_directions(geom, &mut directions);
        Self {
            nominal: CalibratedModel::new(cal, geom),
            directions,
            unstated,
        }
    }

    /// Each tag's 1σ moves within its tolerance: two shifts in the face,
    /// a turn about its normal and a scale (the tags are used by every
    /// scheme that sees them, so they depend on nothing else).
    fn tag_directions(geom: &TorchGeometry, directions: &mut Vec<(Direction, Depends)>) {
        let n = geom.face.normal.into_inner();
        let a = if n.x.abs() < 0.9 {
            Vector3::x()
        } else {
            Vector3::y()
        };
        let u = n.cross(&a).normalize();
        let v = n.cross(&u);
        let t = geom.tag_sigma;
        let zero = Vector3::zeros();
        for index in 0..geom.tags.len() {
            let moves = [
                (u * t.centre_mm, zero, 0.0),
                (v * t.centre_mm, zero, 0.0),
                (zero, n * t.turn_rad, 0.0),
                (zero, zero, t.scale),
            ];
            for (shift, turn, scale) in moves {
                if shift.norm() + turn.norm() + scale.abs() > 0.0 {
                    let d = Direction::Tag {
                        index,
                        shift,
                        turn,
                        scale,
                    };
                    directions.push((d, Depends::CAMERA));
                }
            }
        }
    }

    fn range_directions(
        cal: &CalibrationSet,
        directions: &mut Vec<(Direction, Depends)>,
        unstated: &mut Vec<&'static str>,
    ) {
        let Some(m) = cal.range.parameter_covariance() else {
            unstated.push("range");
            return;
        };
        for col in square_root_columns(&m) {
            directions.push((
                Direction::Range {
                    dk: col[0],
                    db_mm: col[1],
                    dcyclic_mm: [col[2], col[3], col[4]],
                },
                Depends::LASER,
            ));
        }
    }

    /// The calibrations as they are in force.
    pub fn nominal(&self) -> &CalibratedModel {
        &self.nominal
    }

    /// The covariance (mm²) of `estimate` (the tip, camera frame) over the
    /// calibrations' uncertainty, for an estimate that `depends` on what it
    /// says. A direction along which the estimate cannot be recomputed
    /// counts as nothing.
    pub fn covariance(
        &self,
        depends: Depends,
        estimate: impl Fn(&CalibratedModel) -> Option<Point3<f64>>,
    ) -> Matrix3<f64> {
        self.budget(depends, estimate)
            .iter()
            .fold(Matrix3::zeros(), |a, (_, c)| a + c)
    }

    /// [`Self::covariance`] by the calibration it comes from (each source
    /// that has a direction `depends` on, in [`Source`] order).
    pub fn budget(
        &self,
        depends: Depends,
        estimate: impl Fn(&CalibratedModel) -> Option<Point3<f64>>,
    ) -> Vec<(Source, Matrix3<f64>)> {
        self.spread(depends, |m| estimate(m).map(|p| p.coords))
    }

    /// The covariances of the tip (mm²) and of the nozzle axis (its unit
    /// vector's components) of the torch pose `pose` gives under each
    /// model, camera frame: [`Self::covariance`] for both at the cost of one.
    pub fn pose_covariance(
        &self,
        depends: Depends,
        pose: impl Fn(&CalibratedModel) -> Option<Isometry3<f64>>,
    ) -> (Matrix3<f64>, Matrix3<f64>) {
        let joint = self
            .spread(depends, |m| {
                let p = pose(m)?;
                let tip = p.transform_point(&m.tip);
                let axis = p.rotation * m.nozzle_axis();
                Some(Vector6::new(tip.x, tip.y, tip.z, axis.x, axis.y, axis.z))
            })
            .iter()
            .fold(Matrix6::zeros(), |a, (_, c)| a + c);
        (
            joint.fixed_view::<3, 3>(0, 0).into_owned(),
            joint.fixed_view::<3, 3>(3, 3).into_owned(),
        )
    }

    /// The spread of `estimate` over every direction `depends` on, by source.
    fn spread<const N: usize>(
        &self,
        depends: Depends,
        estimate: impl Fn(&CalibratedModel) -> Option<SVector<f64, N>>,
    ) -> Vec<(Source, SMatrix<f64, N, N>)> {
        let mut parts: Vec<(Source, SMatrix<f64, N, N>)> = Vec::new();
        for (d, needs) in &self.directions {
            if (needs.laser && !depends.laser) || (needs.fiducials && !depends.fiducials) {
                continue;
            }
            let (Some(plus), Some(minus)) = (
                estimate(&d.apply(&self.nominal, 1.0)),
                estimate(&d.apply(&self.nominal, -1.0)),
            ) else {
                continue;
            };
            let half = (plus - minus) / 2.0;
            let source = d.source();
            match parts.iter_mut().find(|(s, _)| *s == source) {
                Some((_, c)) => *c += half * half.transpose(),
                None => parts.push((source, half * half.transpose())),
            }
        }
        parts.sort_by_key(|(s, _)| *s);
        parts
    }
}

/// A fix's range as the pose fit takes it under a model: the corrected
/// reading less the path inside the head, along the model's beam for the
/// fix's codes, with the fix's σ.
pub fn range_observation(model: &CalibratedModel, fix: &FiducialFix) -> Option<RangeObservation> {
    let beam = model.galvo.beam_in_cam(fix.codes).ok()?;
    let range_mm = model.corrected_range_mm(fix.reading_mm) - model.sticker_bias_mm;
    Some(RangeObservation {
        beam_origin_in_cam: beam.origin,
        beam_dir_in_cam: beam.direction,
        range_mm: range_mm - beam.internal_path_mm,
        sigma_mm: fix.outside_sigma_mm,
    })
}

/// One frame's view of the torch: each body point seen, its pixel and the
/// pixel's σ (px).
pub type Sighting = (BodyPoint, Point2<f64>, f64);

/// The sightings as normalized image observations under a model.
fn pixel_observations(model: &CalibratedModel, seen: &[Sighting]) -> Option<Vec<PixelObservation>> {
    let f = model.camera.fx;
    seen.iter()
        .map(|(b, px, sigma_px)| {
            let point_in_body = b.in_body(model)?;
            Some(PixelObservation {
                point_in_body,
                normalized: model.camera.undistort_normalized(px).ok()?,
                sigma: sigma_px / f,
            })
        })
        .collect()
}

/// One frame's sightings and the ranges of `fixes` as the pose fit's
/// observations under a model.
pub fn observations(
    model: &CalibratedModel,
    seen: &[Sighting],
    fixes: &[FiducialFix],
) -> Option<(Vec<PixelObservation>, Vec<RangeObservation>)> {
    let pixels = pixel_observations(model, seen)?;
    let ranges: Vec<RangeObservation> = fixes
        .iter()
        .map(|fix| range_observation(model, fix))
        .collect::<Option<_>>()?;
    Some((pixels, ranges))
}

/// A camera-only pose observation: a body point (a fiducial of the model
/// by index, or a tag's corner) and its pixel.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum BodyPoint {
    /// The model's fiducial `i`.
    Fiducial(usize),
    /// Corner `corner` (ArUco's order) of the model's tag `tag`.
    TagCorner {
        /// Index into the model's tags.
        tag: usize,
        /// 0–3.
        corner: usize,
    },
}

impl BodyPoint {
    /// The point in the torch frame, mm, under a model (`None`: no such
    /// fiducial or tag).
    pub fn in_body(&self, model: &CalibratedModel) -> Option<Point3<f64>> {
        match self {
            BodyPoint::Fiducial(i) => model.fiducials.get(*i).copied(),
            BodyPoint::TagCorner { tag, corner } => model.tags.get(*tag)?.get(*corner).copied(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_linear_estimate_gets_exactly_its_propagated_covariance() {
        let config = crate::config::StationConfig::default_sim().unwrap();
        let mut cal = CalibrationSet::nominal(&config);
        cal.range.k_std = Some(1e-4);
        cal.range.b_std_mm = Some(0.5);
        cal.range.kb_correlation = Some(-0.8);
        cal.tool_uncertainty.tip_std_mm = Some([0.1, 0.2, 0.3]);
        let geom = TorchGeometry::new(&config.torch, &cal).unwrap();
        let mut geom = geom;
        geom.fiducial_sigma_mm = [0.0; 3];
        geom.tag_sigma = crate::engine::torch::TagSigma {
            centre_mm: 0.0,
            turn_rad: 0.0,
            scale: 0.0,
        };
        let sys = SystematicModel::new(&cal, &geom);
        assert_eq!(sys.unstated, vec!["camera", "galvo"]);
        // The tip moved along z by the range correction of a 1000 mm
        // reading, and by the tip offset itself.
        let cov = sys.covariance(Depends::LASER, |m| {
            Some(Point3::new(
                m.tip.x,
                m.tip.y,
                m.tip.z + m.range_k * 1000.0 + m.range_b_mm,
            ))
        });
        let var_range = (1e-4f64 * 1000.0).powi(2) + 0.25 + 2.0 * -0.8 * 1e-4 * 1000.0 * 0.5;
        assert!((cov[(0, 0)] - 0.01).abs() < 1e-12);
        assert!((cov[(1, 1)] - 0.04).abs() < 1e-12);
        assert!((cov[(2, 2)] - (0.09 + var_range)).abs() < 1e-9, "{cov}");
        // A camera-only estimate ignores the laser's calibrations.
        let cam_only = sys.covariance(Depends::CAMERA, |m| {
            Some(m.tip + Vector3::z() * m.range_b_mm)
        });
        assert!((cam_only[(2, 2)] - 0.09).abs() < 1e-12);
    }
}
