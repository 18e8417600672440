//! Scheme III's closed loop (§3.4): for each fiducial in turn, a calibrated
//! open-loop first move puts the spot near the target pixel; then, frame by
//! frame, the spot is found, its pixel error turned into a code correction
//! through the inverse galvo model (proportional + integral); the spot is
//! settled when the error stays under 0.5 px for two frames; then the range
//! is read and fused with the target pixel into a 3D point — exactly, and by
//! the paper's formula for comparison.

use std::time::Duration;

use nalgebra::{Point2, Point3};

use crate::calibration::set::CalibrationSet;
use crate::devices::{DeviceError, Frame};
use crate::geometry::fusion::{FusionNoise, fuse_exact, fuse_paper};
use crate::geometry::{BeamRay, Fused, GalvoCodes, GalvoModel};
use crate::station::Station;
use crate::vision::spot::Roi;
use crate::vision::spot_finder::SpotFinder;

/// Settings of the loop.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LoopParams {
    /// Settled when the spot is this close to the target…
    pub settle_px: f64,
    /// …for this many consecutive frames.
    pub settle_frames: u32,
    pub kp: f64,
    pub ki: f64,
    /// Side of the square the spot is searched in, px.
    pub roi_px: u32,
    /// Range readings per fix (median).
    pub shots: usize,
    /// Frames before a target is given up for this cycle.
    pub max_frames: u32,
    /// Frames the camera delivers after a command that were exposed before it.
    pub latency_frames: u64,
    /// A fix whose depth departs from the predicted one by more than this
    /// fraction is refused (the beam found another surface).
    pub plausible_fraction: f64,
    /// Fixes older than this are dropped from the cycle.
    pub max_fix_age: Duration,
}

fn p_max_age(p: &LoopParams) -> Duration {
    p.max_fix_age
}

impl Default for LoopParams {
    fn default() -> Self {
        Self {
            settle_px: 0.5,
            settle_frames: 2,
            kp: 0.7,
            ki: 0.1,
            roi_px: 96,
            shots: 5,
            max_frames: 12,
            latency_frames: 0,
            plausible_fraction: 0.15,
            max_fix_age: Duration::from_millis(400),
        }
    }
}

/// One fiducial measured: its pixel, the range and the fused points.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FiducialFix {
    pub index: usize,
    pub pixel: Point2<f64>,
    /// Corrected optical path, mm.
    pub range_mm: f64,
    /// The beam as the calibrated galvo model has it, and the path outside
    /// the head along it (mm) with its standard deviation.
    pub beam: BeamRay,
    pub outside_mm: f64,
    pub outside_sigma_mm: f64,
    pub exact: Fused,
    pub paper: Fused,
    /// Frames from the first move to the settled spot.
    pub lock_frames: u32,
    pub at: Duration,
}

/// What the loop is doing, for the snapshot.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LoopState {
    pub target: Option<Point2<f64>>,
    pub spot: Option<Point2<f64>>,
    pub codes: Option<GalvoCodes>,
    pub locked: bool,
}

/// The loop.
#[derive(Debug)]
pub struct YlgsLoop {
    pub params: LoopParams,
    detector: SpotFinder,
    target: usize,
    codes: Option<GalvoCodes>,
    commanded_seq: u64,
    good: u32,
    frames: u32,
    integral: [f64; 2],
    depth: Vec<Option<f64>>,
    fixes: Vec<Option<FiducialFix>>,
    state: LoopState,
    /// The current fiducial's pixel taken before the spot reached it: the
    /// spot on a sticker moves the sticker's centroid, and a target that
    /// follows the spot would chase it.
    frozen: Option<(usize, Point2<f64>)>,
}

fn codes_at(
    galvo: &GalvoModel,
    cal: &CalibrationSet,
    px: &Point2<f64>,
    depth: f64,
) -> Option<GalvoCodes> {
    let ray = cal.camera.pixel_to_ray(px).ok()?;
    let p = Point3::from(ray.into_inner() * (depth / ray.z.max(1e-6)));
    galvo.codes_for_target_in_cam(&p).ok()
}

impl YlgsLoop {
    pub fn new(params: LoopParams, detector: SpotFinder) -> Self {
        Self {
            params,
            detector,
            target: 0,
            codes: None,
            commanded_seq: 0,
            good: 0,
            frames: 0,
            integral: [0.0; 2],
            depth: Vec::new(),
            fixes: Vec::new(),
            state: LoopState {
                target: None,
                spot: None,
                codes: None,
                locked: false,
            },
            frozen: None,
        }
    }

    /// The fiducial the spot is on (or heading to) and its clean pixel.
    pub fn lasered(&self) -> Option<(usize, Point2<f64>)> {
        self.frozen
    }

    /// The spot detector the loop uses.
    pub fn detector(&self) -> &SpotFinder {
        &self.detector
    }

    pub fn state(&self) -> LoopState {
        self.state
    }

    /// Forgets the cycle in progress (the torch left, the scheme changed).
    pub fn reset(&mut self) {
        self.target = 0;
        self.codes = None;
        self.frozen = None;
        self.fixes.clear();
        self.depth.clear();
        self.state = LoopState {
            target: None,
            spot: None,
            codes: None,
            locked: false,
        };
    }

    fn command(
        &mut self,
        station: &mut Station,
        codes: GalvoCodes,
        seq: u64,
    ) -> Result<(), DeviceError> {
        station.galvo.command(codes)?;
        self.codes = Some(codes);
        self.commanded_seq = seq;
        self.state.codes = Some(codes);
        Ok(())
    }

    fn next_target(&mut self, n: usize) {
        self.target = (self.target + 1) % n;
        self.codes = None;
        self.frozen = None;
        self.good = 0;
        self.frames = 0;
        self.integral = [0.0; 2];
    }

    /// One frame of the loop. `targets` are the fiducials' pixels (frame
    /// order), `depth_hint` their predicted depths (mm). Returns the fixes
    /// of a finished cycle: every fiducial measured once.
    pub fn step(
        &mut self,
        station: &mut Station,
        frame: &Frame,
        targets: &[Point2<f64>],
        depth_hint: &[f64],
        cal: &CalibrationSet,
    ) -> Result<Option<Vec<FiducialFix>>, DeviceError> {
        let n = targets.len();
        if n < 3 || depth_hint.len() != n {
            self.reset();
            return Ok(None);
        }
        if self.fixes.len() != n {
            self.fixes = vec![None; n];
            self.depth = vec![None; n];
            self.target %= n;
        }
        // Fixes older than the loop's memory belong to another pose.
        for f in &mut self.fixes {
            if f.is_some_and(|f| frame.timestamp.saturating_sub(f.at) > p_max_age(&self.params)) {
                *f = None;
            }
        }
        let i = self.target;
        let t = match self.frozen {
            Some((k, px)) if k == i && (px - targets[i]).norm() < 20.0 => px,
            _ => {
                self.frozen = Some((i, targets[i]));
                targets[i]
            }
        };
        let depth = self.depth[i].unwrap_or(depth_hint[i]);
        self.state.target = Some(t);
        let p = self.params;
        let Some(codes) = self.codes else {
            // Calibrated open-loop first move.
            match codes_at(&cal.galvo, cal, &t, depth) {
                Some(c) => self.command(station, c, frame.seq)?,
                None => self.next_target(n),
            }
            self.state.locked = false;
            return Ok(None);
        };
        if frame.seq <= self.commanded_seq + p.latency_frames {
            return Ok(None);
        }
        self.frames += 1;
        if self.frames > p.max_frames {
            self.next_target(n);
            return Ok(None);
        }
        let img = &frame.image;
        let side = self.detector.roi_side(p.roi_px);
        let roi = Roi::centered(t, side, img.width, img.height);
        let spot = self
            .detector
            .detect_roi(img, roi)
            .first()
            .map(|d| d.center());
        self.state.spot = spot;
        let Some(s) = spot else {
            self.good = 0;
            return Ok(None);
        };
        let err = s - t;
        if err.norm() < p.settle_px {
            self.good += 1;
            self.integral = [0.0; 2];
        } else {
            self.good = 0;
            let (Some(ct), Some(cs)) = (
                codes_at(&cal.galvo, cal, &t, depth),
                codes_at(&cal.galvo, cal, &s, depth),
            ) else {
                self.next_target(n);
                return Ok(None);
            };
            let delta = [
                f64::from(ct.x) - f64::from(cs.x),
                f64::from(ct.y) - f64::from(cs.y),
            ];
            self.integral[0] += delta[0];
            self.integral[1] += delta[1];
            let step = |c: u16, k: usize| {
                (f64::from(c) + p.kp * delta[k] + p.ki * self.integral[k])
                    .round()
                    .clamp(0.0, 65535.0) as u16
            };
            let next = GalvoCodes {
                x: step(codes.x, 0),
                y: step(codes.y, 1),
            };
            self.command(station, next, frame.seq)?;
            self.state.locked = false;
            return Ok(None);
        }
        if self.good < p.settle_frames {
            return Ok(None);
        }
        self.state.locked = true;
        // Settled: range and fuse.
        let mut values = Vec::with_capacity(p.shots);
        let mut at = frame.timestamp;
        for _ in 0..p.shots.max(1) {
            let r = station
                .rangefinder
                .single_shot(Duration::from_millis(100))?;
            at = r.timestamp;
            values.extend(r.distance_mm);
        }
        let lock_frames = self.frames;
        if values.len() * 2 < p.shots.max(1) {
            self.next_target(n);
            return Ok(None);
        }
        values.sort_by(f64::total_cmp);
        let range_mm = cal.range.correct(values[values.len() / 2]);
        let Ok(beam) = cal.galvo.beam_in_cam(codes) else {
            self.next_target(n);
            return Ok(None);
        };
        let outside = range_mm - beam.internal_path_mm;
        let noise = FusionNoise {
            pixel_sigma_px: 0.25,
            range_sigma_mm: (1.0 + 0.0005 * range_mm) / (values.len() as f64).sqrt(),
        };
        let fused = (
            fuse_exact(&cal.camera, &t, outside, &beam.origin, noise),
            fuse_paper(&cal.camera, &t, outside, noise),
        );
        let (Ok(exact), Ok(paper)) = fused else {
            self.next_target(n);
            return Ok(None);
        };
        let z = exact.point_in_cam.z;
        let plausible = crate::devices::RANGE_WINDOW_MM.contains(&range_mm)
            && (z - depth_hint[i]).abs() <= p.plausible_fraction * depth_hint[i];
        if plausible {
            self.fixes[i] = Some(FiducialFix {
                index: i,
                pixel: t,
                range_mm,
                beam,
                outside_mm: outside,
                outside_sigma_mm: noise.range_sigma_mm,
                exact,
                paper,
                lock_frames,
                at,
            });
            self.depth[i] = Some(z);
        }
        self.next_target(n);
        // The next fiducial's open-loop move now, not a frame later.
        let j = self.target;
        let next_depth = self.depth[j].unwrap_or(depth_hint[j]);
        if let Some(c) = codes_at(&cal.galvo, cal, &targets[j], next_depth) {
            self.command(station, c, frame.seq)?;
            self.frozen = Some((j, targets[j]));
        }
        if self.fixes.iter().all(Option::is_some) {
            let done: Vec<FiducialFix> = self.fixes.iter().flatten().copied().collect();
            self.fixes = vec![None; n];
            return Ok(Some(done));
        }
        Ok(None)
    }

    /// Drops the fixes of the cycle in progress (the torch moved: they no
    /// longer belong to one pose); the loop keeps its place and depths.
    pub fn restart_cycle(&mut self) {
        for f in &mut self.fixes {
            *f = None;
        }
    }
}
