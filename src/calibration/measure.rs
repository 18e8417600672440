//! Measurement steps shared by the device-driven calibrations: steer the
//! galvo and wait for it, take a median range, take the first frame exposed
//! after a time, find the spot near a predicted pixel, and range a 3D point
//! seen at a pixel with the calibrated galvo.

use std::time::Duration;

use nalgebra::{Point2, Point3};

use crate::devices::{DeviceError, Frame};
use crate::geometry::{CameraModel, GalvoCodes, GalvoModel, fusion};
use crate::station::Station;
use crate::vision::classic::ClassicDetector;
use crate::vision::spot::Roi;

use super::range::RangeCalibration;

const TIMEOUT: Duration = Duration::from_millis(500);

/// Readings that must be taken before the galvo has to report settled.
const SETTLE_SHOTS: usize = 40;

/// A median range taken with the galvo at rest.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RangedShot {
    /// Median of the valid raw readings, mm.
    pub raw_mm: f64,
    /// Valid readings of those taken.
    pub valid: usize,
    /// Time of the first reading taken at rest (station clock).
    pub at_rest_since: Duration,
}

/// Commands `codes`, waits until the galvo reports settled, then takes
/// `shots` readings and returns their median (`None` when fewer than half
/// came back valid: a hole, an edge, no surface).
pub fn steer_and_range(
    station: &mut Station,
    codes: GalvoCodes,
    shots: usize,
) -> Result<Option<RangedShot>, DeviceError> {
    station.galvo.command(codes)?;
    // The station clock advances while the rangefinder measures: wait on it.
    let mut settled = false;
    for _ in 0..SETTLE_SHOTS {
        station.rangefinder.single_shot(TIMEOUT)?;
        if station.galvo.state()?.settled {
            settled = true;
            break;
        }
    }
    if !settled {
        return Err(DeviceError::Failed {
            device: station.galvo.name().to_owned(),
            message: format!("did not settle on codes ({}, {})", codes.x, codes.y),
        });
    }
    let mut values = Vec::with_capacity(shots);
    let mut at_rest_since = None;
    for _ in 0..shots.max(1) {
        let r = station.rangefinder.single_shot(TIMEOUT)?;
        at_rest_since.get_or_insert(r.timestamp);
        values.extend(r.distance_mm);
    }
    if values.len() * 2 < shots.max(1) {
        return Ok(None);
    }
    let Some(raw_mm) = crate::geometry::metrics::middle_reading(&mut values) else {
        return Ok(None);
    };
    Ok(Some(RangedShot {
        raw_mm,
        valid: values.len(),
        at_rest_since: at_rest_since.unwrap_or_default(),
    }))
}

/// The first frame exposed at or after `t` (older buffered frames are dropped).
pub fn frame_after(station: &mut Station, t: Duration) -> Result<Frame, DeviceError> {
    for _ in 0..10 {
        let frame = station.camera.next_frame(Duration::from_secs(2))?;
        if frame.timestamp >= t {
            return Ok(frame);
        }
    }
    Err(DeviceError::Failed {
        device: station.camera.name().to_owned(),
        message: "no fresh frame after ten tries".into(),
    })
}

/// The strongest spot inside a square ROI around a predicted pixel.
pub fn spot_near(
    detector: &ClassicDetector,
    frame: &Frame,
    predicted: Point2<f64>,
    roi_px: u32,
) -> Option<Point2<f64>> {
    let img = &frame.image;
    let roi = Roi::centered(predicted, roi_px, img.width, img.height);
    detector
        .detect_roi(img, roi)
        .into_iter()
        .max_by(|a, b| a.score.total_cmp(&b.score))
        .map(|d| d.center())
}

/// What the point-ranging step needs: the calibrations in force.
#[derive(Debug, Clone, Copy)]
pub struct Ranger<'a> {
    /// The camera intrinsics in force.
    pub camera: &'a CameraModel,
    /// The rangefinder correction in force.
    pub range: &'a RangeCalibration,
    /// The galvo model in force.
    pub galvo: &'a GalvoModel,
    /// Readings per median.
    pub shots: usize,
}

/// A surface point ranged through the galvo, with what it was computed
/// from (so that it can be computed again under moved calibrations).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Sighting {
    /// The pixel it was seen at.
    pub pixel: Point2<f64>,
    /// The galvo codes of the last reading.
    pub codes: GalvoCodes,
    /// The median raw reading there, mm.
    pub raw_mm: f64,
    /// The point (exact fusion), camera frame, mm.
    pub point: Point3<f64>,
}

/// The point a raw reading at `codes` gives with the ray of `pixel`, under
/// the calibrations `camera`, `range` and `galvo` (exact fusion), camera
/// frame, mm; `Ok(None)` where the ray does not reach that range from the
/// beam's origin, an error where the galvo model has no beam for `codes`.
pub fn fused_point(
    camera: &CameraModel,
    range: &RangeCalibration,
    galvo: &GalvoModel,
    pixel: &Point2<f64>,
    codes: GalvoCodes,
    raw_mm: f64,
) -> Result<Option<Point3<f64>>, crate::geometry::GeometryError> {
    let beam = galvo.beam_in_cam(codes)?;
    let outside = range.correct(raw_mm) - beam.internal_path_mm;
    Ok(fusion::exact_point(camera, pixel, outside, &beam.origin).ok())
}

impl Ranger<'_> {
    /// Ranges the surface seen at `pixel`: aims the beam at the camera ray's
    /// point at `depth_guess_mm`, measures, and re-aims at the ranged depth
    /// until it moves less than 0.5 mm. Returns the 3D point (exact fusion)
    /// or `None` when the beam found no surface there.
    pub fn point_at_pixel(
        &self,
        station: &mut Station,
        pixel: &Point2<f64>,
        depth_guess_mm: f64,
    ) -> Result<Option<Point3<f64>>, DeviceError> {
        Ok(self
            .sight_at_pixel(station, pixel, depth_guess_mm)?
            .map(|s| s.point))
    }

    /// [`Self::point_at_pixel`], with the codes and the raw reading the
    /// point was computed from.
    pub fn sight_at_pixel(
        &self,
        station: &mut Station,
        pixel: &Point2<f64>,
        depth_guess_mm: f64,
    ) -> Result<Option<Sighting>, DeviceError> {
        let device = station.galvo.name().to_owned();
        let bad = |e: crate::geometry::GeometryError| DeviceError::OutOfRange {
            device: device.clone(),
            what: "ranging target",
            detail: crate::util::chain(&e),
        };
        let ray = self.camera.pixel_to_ray(pixel).map_err(bad)?;
        let mut depth = depth_guess_mm;
        let mut sighting = None;
        for _ in 0..4 {
            let target = Point3::from(ray.into_inner() * (depth / ray.z.max(1e-6)));
            let codes = self.galvo.codes_for_target_in_cam(&target).map_err(bad)?;
            let Some(shot) = steer_and_range(station, codes, self.shots)? else {
                return Ok(None);
            };
            let fused = fused_point(
                self.camera,
                self.range,
                self.galvo,
                pixel,
                codes,
                shot.raw_mm,
            );
            let Some(p) = fused.map_err(bad)? else {
                return Ok(None);
            };
            let moved = (p.z - depth).abs();
            depth = p.z;
            sighting = Some(Sighting {
                pixel: *pixel,
                codes,
                raw_mm: shot.raw_mm,
                point: p,
            });
            if moved < 0.5 {
                break;
            }
        }
        Ok(sighting)
    }
}
