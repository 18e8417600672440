//! Scheme III's closed loop (§3.4): for each fiducial in turn, a calibrated
//! open-loop first move puts the spot near the target pixel; then, frame by
//! frame, the spot is found, its pixel error turned into a code correction
//! through the inverse galvo model (proportional + integral); the spot is
//! settled when the error stays under 0.5 px for two frames; then the range
//! is read and fused with the target pixel into a 3D point — exactly, and by
//! the paper's formula for comparison.

use std::time::Duration;

use nalgebra::{Point2, Point3};

use super::health::RoleError;
use crate::calibration::set::CalibrationSet;
use crate::devices::{Frame, RangeReading};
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
    /// Proportional gain on the code error (target codes minus spot codes).
    pub kp: f64,
    /// Integral gain on the summed code error.
    pub ki: f64,
    /// The integral sums the code error only while the spot is this close
    /// to the target, px: the codes already integrate each step, so an
    /// integral of a large open-loop error winds up and overshoots (a
    /// station whose first move lands 17 px off never settled).
    pub integral_zone_px: f64,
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
            integral_zone_px: 3.0,
            roi_px: 96,
            shots: 5,
            max_frames: 12,
            latency_frames: 0,
            plausible_fraction: 0.15,
            max_fix_age: Duration::from_millis(400),
        }
    }
}

/// Where one fix's time went: the galvo's move (command to the first frame
/// after it), the settle (that frame to the settled one), the range burst
/// (the settled frame to the burst's last reading), all on the station
/// clock; and the spot detector's compute time over the fix's frames.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct FixTiming {
    /// From the first command to the first frame processed after it.
    pub galvo_move: Duration,
    /// From that frame to the frame the spot was settled on.
    pub settle: Duration,
    /// The spot detector's compute time summed over the fix's frames.
    pub spot_detect: Duration,
    /// From the settled frame to the burst's last reading.
    pub range_burst: Duration,
}

impl FixTiming {
    /// Command to the last reading (the detector's time runs inside it).
    pub fn total(&self) -> Duration {
        self.galvo_move + self.settle + self.range_burst
    }
}

/// The stamps of the fix in progress, for its [`FixTiming`].
#[derive(Debug, Clone, Copy, PartialEq, Default)]
struct FixClock {
    commanded: Option<Duration>,
    first_frame: Option<Duration>,
    settled: Option<Duration>,
    detect: Duration,
}

impl FixClock {
    fn timing(&self, last_reading: Duration) -> FixTiming {
        let commanded = self.commanded.unwrap_or(last_reading);
        let first = self.first_frame.unwrap_or(commanded);
        let settled = self.settled.unwrap_or(first);
        FixTiming {
            galvo_move: first.saturating_sub(commanded),
            settle: settled.saturating_sub(first),
            spot_detect: self.detect,
            range_burst: last_reading.saturating_sub(settled),
        }
    }
}

/// One fiducial measured: its pixel, the range and the fused points.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FiducialFix {
    /// Which fiducial (index into the torch geometry's fiducials).
    pub index: usize,
    /// The fiducial's pixel the spot was steered to, px.
    pub pixel: Point2<f64>,
    /// The galvo codes the spot settled at.
    pub codes: GalvoCodes,
    /// The median raw reading of the burst, before the range calibration, mm.
    pub reading_mm: f64,
    /// Corrected optical path, mm.
    pub range_mm: f64,
    /// The beam as the calibrated galvo model has it, camera frame.
    pub beam: BeamRay,
    /// The path outside the head along the beam, mm.
    pub outside_mm: f64,
    /// Standard deviation of `outside_mm`, mm.
    pub outside_sigma_mm: f64,
    /// The point fused exactly (beam origin off the camera centre), camera frame.
    pub exact: Fused,
    /// The point fused with the paper's formula, camera frame.
    pub paper: Fused,
    /// Frames from the first move to the settled spot.
    pub lock_frames: u32,
    /// Time of the last range reading of the burst, station clock.
    pub at: Duration,
    /// Where the fix's time went.
    pub timing: FixTiming,
}

/// What the loop is doing, for the snapshot.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct LoopState {
    /// The pixel the spot is steered to, px.
    pub target: Option<Point2<f64>>,
    /// Where the spot was found on the last frame, px.
    pub spot: Option<Point2<f64>>,
    /// The galvo codes last commanded.
    pub codes: Option<GalvoCodes>,
    /// Whether the spot is settled on the target.
    pub locked: bool,
}

/// The loop.
#[derive(Debug)]
pub struct YlgsLoop {
    /// The loop's settings.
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
    /// The spot is settled and a range burst is in flight.
    ranging: bool,
    /// The noise figures the fixes are weighted with.
    noise: super::noise::NoiseModel,
    /// The stamps of the fix in progress.
    clock: FixClock,
    /// The fix made on the frame in progress.
    made: Option<FiducialFix>,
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
    /// A loop at the first fiducial, with no codes commanded yet.
    pub fn new(params: LoopParams, detector: SpotFinder, noise: super::noise::NoiseModel) -> Self {
        Self {
            params,
            detector,
            noise,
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
            ranging: false,
            clock: FixClock::default(),
            made: None,
        }
    }

    /// The fix made on the last frame, if one was (taken once).
    pub fn take_fix(&mut self) -> Option<FiducialFix> {
        self.made.take()
    }

    /// The fiducial the spot is on (or heading to) and its clean pixel.
    pub fn lasered(&self) -> Option<(usize, Point2<f64>)> {
        self.frozen
    }

    /// The spot detector the loop uses.
    pub fn detector(&self) -> &SpotFinder {
        &self.detector
    }

    /// What the loop is doing now, for the snapshot.
    pub fn state(&self) -> LoopState {
        self.state
    }

    /// Forgets the cycle in progress (the torch left, the scheme changed).
    pub fn reset(&mut self) {
        self.ranging = false;
        self.target = 0;
        self.codes = None;
        self.frozen = None;
        self.fixes.clear();
        self.depth.clear();
        self.clock = FixClock::default();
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
        frame: &Frame,
    ) -> Result<(), RoleError> {
        let seq = frame.seq;
        station.galvo.command(codes).map_err(RoleError::galvo)?;
        if self.clock.commanded.is_none() {
            self.clock.commanded = Some(frame.timestamp);
        }
        self.codes = Some(codes);
        self.commanded_seq = seq;
        self.state.codes = Some(codes);
        Ok(())
    }

    fn next_target(&mut self, n: usize) {
        self.ranging = false;
        self.target = (self.target + 1) % n;
        self.codes = None;
        self.frozen = None;
        self.good = 0;
        self.frames = 0;
        self.integral = [0.0; 2];
        self.clock = FixClock::default();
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
    ) -> Result<Option<Vec<FiducialFix>>, RoleError> {
        let n = targets.len();
        if n < 3 || depth_hint.len() != n {
            self.reset();
            station.rangefinder.cancel_burst();
            return Ok(None);
        }
        self.prepare_cycle(frame, n);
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
        let Some(codes) = self.codes else {
            // Calibrated open-loop first move.
            match codes_at(&cal.galvo, cal, &t, depth) {
                Some(c) => self.command(station, c, frame)?,
                None => self.next_target(n),
            }
            self.state.locked = false;
            return Ok(None);
        };
        if frame.seq <= self.commanded_seq + self.params.latency_frames {
            return Ok(None);
        }
        self.frames += 1;
        if self.clock.first_frame.is_none() {
            self.clock.first_frame = Some(frame.timestamp);
        }
        if self.frames > self.params.max_frames {
            station.rangefinder.cancel_burst();
            self.next_target(n);
            return Ok(None);
        }
        if !self.ranging && !self.track(station, frame, t, depth, codes, n, cal)? {
            return Ok(None);
        }
        // Settled: range (the burst may take frames on a slow link; the aim
        // is held meanwhile), then fuse.
        if self.clock.settled.is_none() {
            self.clock.settled = Some(frame.timestamp);
        }
        self.state.locked = true;
        self.ranging = true;
        let p = self.params;
        let readings = match station
            .rangefinder
            .burst(p.shots.max(1), Duration::from_millis(100))
        {
            None => return Ok(None),
            Some(r) => r.map_err(RoleError::rangefinder)?,
        };
        self.ranging = false;
        let fix = self.fix_from(&readings, frame, t, codes, depth_hint[i], cal);
        if let Some(fix) = fix {
            self.made = Some(fix);
            self.fixes[i] = Some(fix);
            self.depth[i] = Some(fix.exact.point_in_cam.z);
        }
        self.next_target(n);
        // The next fiducial's open-loop move now, not a frame later.
        let j = self.target;
        let next_depth = self.depth[j].unwrap_or(depth_hint[j]);
        if let Some(c) = codes_at(&cal.galvo, cal, &targets[j], next_depth) {
            self.command(station, c, frame)?;
            self.frozen = Some((j, targets[j]));
        }
        if self.fixes.iter().all(Option::is_some) {
            let done: Vec<FiducialFix> = self.fixes.iter().flatten().copied().collect();
            self.fixes = vec![None; n];
            return Ok(Some(done));
        }
        Ok(None)
    }

    /// Sizes the cycle for `n` fiducials and drops fixes older than the
    /// loop's memory (they belong to another pose).
    fn prepare_cycle(&mut self, frame: &Frame, n: usize) {
        if self.fixes.len() != n {
            self.fixes = vec![None; n];
            self.depth = vec![None; n];
            self.target %= n;
        }
        for f in &mut self.fixes {
            if f.is_some_and(|f| frame.timestamp.saturating_sub(f.at) > p_max_age(&self.params)) {
                *f = None;
            }
        }
    }

    /// Finds the spot near the target and corrects the codes; true once
    /// the spot has been settled on the target for enough frames.
    #[allow(clippy::too_many_arguments)]
    fn track(
        &mut self,
        station: &mut Station,
        frame: &Frame,
        t: Point2<f64>,
        depth: f64,
        codes: GalvoCodes,
        n: usize,
        cal: &CalibrationSet,
    ) -> Result<bool, RoleError> {
        let p = self.params;
        let img = &frame.image;
        let side = self.detector.roi_side(p.roi_px);
        let roi = Roi::centered(t, side, img.width, img.height);
        let t0 = std::time::Instant::now();
        let spot = self
            .detector
            .detect_roi(img, roi)
            .first()
            .map(|d| d.center());
        self.clock.detect += t0.elapsed();
        self.state.spot = spot;
        let Some(s) = spot else {
            self.good = 0;
            return Ok(false);
        };
        let err = s - t;
        if err.norm() < p.settle_px {
            self.good += 1;
            self.integral = [0.0; 2];
            return Ok(self.good >= p.settle_frames);
        }
        self.good = 0;
        let (Some(ct), Some(cs)) = (
            codes_at(&cal.galvo, cal, &t, depth),
            codes_at(&cal.galvo, cal, &s, depth),
        ) else {
            self.next_target(n);
            return Ok(false);
        };
        let delta = [
            f64::from(ct.x) - f64::from(cs.x),
            f64::from(ct.y) - f64::from(cs.y),
        ];
        if err.norm() <= p.integral_zone_px {
            self.integral[0] += delta[0];
            self.integral[1] += delta[1];
        } else {
            self.integral = [0.0; 2];
        }
        let step = |c: u16, k: usize| {
            (f64::from(c) + p.kp * delta[k] + p.ki * self.integral[k])
                .round()
                .clamp(0.0, 65535.0) as u16
        };
        let next = GalvoCodes {
            x: step(codes.x, 0),
            y: step(codes.y, 1),
        };
        self.command(station, next, frame)?;
        self.state.locked = false;
        Ok(false)
    }

    /// The fiducial's fix from a settled spot's range burst: the median
    /// corrected range fused with the target pixel; `None` when too few
    /// readings came back or the depth is implausible (another surface).
    fn fix_from(
        &self,
        readings: &[RangeReading],
        frame: &Frame,
        t: Point2<f64>,
        codes: GalvoCodes,
        depth_hint: f64,
        cal: &CalibrationSet,
    ) -> Option<FiducialFix> {
        let p = self.params;
        let at = readings.last().map_or(frame.timestamp, |r| r.timestamp);
        let mut values: Vec<f64> = readings.iter().filter_map(|r| r.distance_mm).collect();
        if values.len() * 2 < p.shots.max(1) {
            return None;
        }
        let reading_mm = crate::geometry::metrics::middle_reading(&mut values)?;
        // The range on a sticker reads long against the bare metal the
        // range calibration used (the tool calibration measured by how much).
        let range_mm = cal.range.correct(reading_mm) - cal.sticker_bias_in_force_mm();
        let beam = cal.galvo.beam_in_cam(codes).ok()?;
        let outside = range_mm - beam.internal_path_mm;
        // The median's σ: the learned per-reading σ, scaled by the fit's k.
        let noise = FusionNoise {
            pixel_sigma_px: self.noise.sticker_sigma_px,
            range_sigma_mm: cal.range.k.abs()
                * self.noise.range_median_sigma_mm(reading_mm, values.len()),
        };
        let exact = fuse_exact(&cal.camera, &t, outside, &beam.origin, noise).ok()?;
        let paper = fuse_paper(&cal.camera, &t, outside, noise).ok()?;
        let z = exact.point_in_cam.z;
        let plausible = crate::devices::RANGE_WINDOW_MM.contains(&range_mm)
            && (z - depth_hint).abs() <= p.plausible_fraction * depth_hint;
        plausible.then_some(FiducialFix {
            index: self.target,
            pixel: t,
            codes,
            reading_mm,
            range_mm,
            beam,
            outside_mm: outside,
            outside_sigma_mm: noise.range_sigma_mm,
            exact,
            paper,
            lock_frames: self.frames,
            at,
            timing: self.clock.timing(at),
        })
    }

    /// Drops the fixes of the cycle in progress (the torch moved: they no
    /// longer belong to one pose); the loop keeps its place and depths.
    pub fn restart_cycle(&mut self) {
        for f in &mut self.fixes {
            *f = None;
        }
    }
}
