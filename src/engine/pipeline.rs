//! One frame through every scheme: colour stickers → PnP (I), ArUco tags →
//! PnP (II), the YLGS closed loop on the fiducials with exact and paper
//! fusion (III), and the ArUco pose with its depth corrected by the ranges
//! (fused); each scheme's tip filtered; the arc trigger; stage timings.

use std::time::Instant;

use nalgebra::{Isometry3, Point2, Point3};
use opencv::core::{Point2d, Point3d, Vector};

use super::arc::{ArcEdge, ArcParams, ArcTrigger};
use super::cycle::Cycle;
pub use super::error::PipelineError;
use super::filter::{MeasurementCovariance, PoseFilter, PoseMeasurement};
use super::health::RoleError;
use super::motion::RestDetector;
use super::noise::NoiseModel;
pub use super::output::{Estimate, FrameOutput, LaserMeasurement};
use super::rest_batch::{DRIFT_PX, RestBatch, signed_s};
use super::torch::TorchGeometry;
use super::uncertainty::{
    BodyPoint, Depends, Sighting, SystematicModel, observations, range_observation,
};
use super::ylgs::{FiducialFix, LoopParams, YlgsLoop};
use crate::calibration::set::CalibrationSet;
use crate::calibration::tool::order_fiducials;
use crate::config::StationConfig;
use crate::devices::{Frame, Image};
use crate::geometry::pivoting::PivotingFit;
use crate::geometry::pose::{PoseFit, PoseSensitivity, fit_pose, range_to_face};
pub use crate::kinds::Scheme;

/// The largest reprojection RMS, px, of a colour-sticker pose that is
/// accepted: on real photographs every sticker centroid found lies within
/// 1 px of its truth (docs/RESULTS.md, "ArUco and colour markers on real
/// photographs"), so a labelling of the four that fits worse than twice
/// that is the wrong one.
const STICKER_FIT_RMS_PX: f64 = 2.0;
/// How far, px, a sticker may move between frames and still be matched to
/// the one seen last when one of the four is hidden: 11 mm at 1.2 m (f =
/// 1603 px), a hand moving at 0.3 m/s between two frames at 30 fps; a
/// faster move, or a blob further off, is not trusted to be that sticker.
const STICKER_TRACK_PX: f64 = 15.0;
/// The tip filters' acceleration noise density, mm/s² (`PoseFilter`'s
/// process noise): a welder's hand starts and stops the tip at a few
/// hundred mm/s² (`filter::AXIS_ACCEL_PER_S2`, the axis's own density,
/// was derived from this value).
const TIP_ACCEL_MM_S2: f64 = 400.0;
/// How near, px, the sticker under the laser spot must be seen to the
/// pixel it had before the spot arrived (the spot pulls its centroid by a
/// few px): a third of the stickers' closest spacing in the image at the
/// farthest station distance (56 mm at 1.5 m, f = 1610 px: 60 px), so a
/// neighbour is never taken for it.
const LASERED_STICKER_PX: f64 = 20.0;
/// A sticker that moved more than this between two frames, px, means the
/// torch moved and the laser cycle restarts: 2.2 mm at 1.2 m (f = 1603
/// px), well above the
/// centroids' frame-to-frame jitter (below 1 px, docs/RESULTS.md) and the
/// rest hold's micro-motion.
const TORCH_MOVED_PX: f64 = 3.0;
use crate::station::Station;
use crate::vision::aruco::{ArucoDetector, ArucoMarker, solve_pnp};
use crate::vision::color::{self, ColorParams};
use crate::vision::spot_finder::SpotFinder;

/// What scheme I found: every blue blob, the stickers in the torch frame's
/// order (all seen), and the colour pose.
type ColourStage = (
    Vec<Point2<f64>>,
    Option<Vec<Point2<f64>>>,
    Option<Isometry3<f64>>,
);

/// The per-frame processing and its state.
pub struct Pipeline {
    /// The calibrations in use.
    pub cal: CalibrationSet,
    /// The torch geometry (fiducials and tip, torch frame) from the calibrations.
    pub geom: TorchGeometry,
    color: ColorParams,
    aruco: ArucoDetector,
    ylgs: YlgsLoop,
    filters: Vec<PoseFilter>,
    arc: ArcTrigger,
    /// Run the galvo loop (a laser scheme is selected, or evaluation).
    pub run_loop: bool,
    /// The stickers of the last frame, in the torch frame's order.
    last_stickers: Option<Vec<Point2<f64>>>,
    /// Where the torch's markers were on the last frame (their bounding
    /// box, px): the next frame searches there first (§3.6).
    search: super::search::SearchRegion,
    /// The loop's targets on the last frame.
    last_targets: Option<Vec<Point2<f64>>>,
    /// Schemes updated on the frame in progress.
    updated: Vec<Scheme>,
    /// The measurement noise learned from the calibrations.
    noise: NoiseModel,
    /// The calibrations' uncertainty, as directions to recompute along.
    systematic: SystematicModel,
    /// Whether the torch rests, from its pixels.
    rest: RestDetector,
    /// The laser measurement taken on the frame in progress.
    laser: Option<LaserMeasurement>,
    /// The cycle was restarted on the frame in progress.
    cycle_restarted: bool,
    /// When the last fix was folded into the YLGS estimate, station clock.
    last_fix_at: Option<std::time::Duration>,
    /// The evidence of the rest in progress, for YLGS.
    batch: RestBatch,
    /// The track last fitted to it, and the instant it is of.
    batch_fit: Option<(std::time::Duration, PivotingFit)>,
}
/// Largest whitened residual RMS of an accepted YLGS pose (≈ 1 expected).
const MAX_WHITENED_RMS: f64 = 4.0;
/// Tag corners enough for YLGS to leave the stickers out (two tags).
const MIN_CORNERS_WITHOUT_STICKERS: usize = 8;
/// With no fix folded in for this long, the YLGS estimate follows the
/// camera alone (the torch moves faster than the spot settles).
const CAMERA_ONLY_AFTER: std::time::Duration = std::time::Duration::from_millis(300);
/// A new range agrees with the rest's pose within this many σ…
const RANGE_AGREE_SIGMA: f64 = 4.0;
/// …of the fix's σ and this floor (the hand's tremor), mm.
const RANGE_AGREE_FLOOR_MM: f64 = 0.5;

fn pnp(
    cal: &CalibrationSet,
    object: &[Point3<f64>],
    image: &[Point2<f64>],
    method: i32,
) -> Option<Isometry3<f64>> {
    let o: Vector<Point3d> = object.iter().map(|p| Point3d::new(p.x, p.y, p.z)).collect();
    let i: Vector<Point2d> = image.iter().map(|p| Point2d::new(p.x, p.y)).collect();
    let pose = solve_pnp(&o, &i, &cal.camera, method).ok()?;
    // In front of the camera and the face turned towards it.
    (pose.translation.vector.z > 0.0).then_some(pose)
}

impl Pipeline {
    /// The pipeline of a station with the calibrations `cal` in force.
    pub fn new(config: &StationConfig, cal: CalibrationSet) -> Result<Self, PipelineError> {
        let geom = TorchGeometry::new(&config.torch, &cal)?;
        let aruco = ArucoDetector::new(&geom.dictionary)?;
        let noise = NoiseModel::new(config, &cal);
        let systematic = SystematicModel::new(&cal, &geom);
        let spot = SpotFinder::new(
            config.vision.spot_detector,
            config.vision.spot_model.as_deref(),
        )?;
        Ok(Self {
            cal,
            geom,
            color: ColorParams::default(),
            aruco,
            ylgs: YlgsLoop::new(LoopParams::default(), spot, noise.clone()),
            filters: Scheme::ALL
                .iter()
                .map(|_| PoseFilter::new(TIP_ACCEL_MM_S2))
                .collect(),
            arc: ArcTrigger::new(ArcParams::default()),
            run_loop: true,
            last_stickers: None,
            search: Default::default(),
            last_targets: None,
            updated: Vec::new(),
            noise,
            systematic,
            rest: RestDetector::default(),
            laser: None,
            cycle_restarted: false,
            last_fix_at: None,
            batch: RestBatch::default(),
            batch_fit: None,
        })
    }

    /// The calibrations in force, with the noise figures learned from them
    /// as further lines.
    pub fn calibration_status(&self) -> crate::calibration::set::CalibrationStatus {
        let mut st = self.cal.status();
        st.lines.extend(self.noise_lines());
        st
    }

    /// The noise figures in force and where each comes from, one per line,
    /// with the calibrations whose uncertainty is unknown.
    pub fn noise_lines(&self) -> Vec<String> {
        let mut lines = self.noise.lines();
        if !self.systematic.unstated.is_empty() {
            lines.push(format!(
                "no uncertainty stated by: {} (missing from every σ)",
                self.systematic.unstated.join(", ")
            ));
        }
        lines
    }

    /// The calibrations in force that state no uncertainty (their error is
    /// in no σ, and its propagation costs nothing per frame), by name.
    pub fn unstated_uncertainty(&self) -> &[&'static str] {
        &self.systematic.unstated
    }

    /// Which spot detector the closed loop uses, in one line.
    pub fn spot_detector(&self) -> String {
        self.ylgs.detector().describe()
    }

    /// The closed loop's spot detector, without the words "spot detector".
    pub fn spot_detector_name(&self) -> String {
        self.ylgs.detector().name()
    }

    /// Forgets the tracked state (a new static pose, a scheme change).
    pub fn reset(&mut self) {
        self.ylgs.reset();
        self.arc = ArcTrigger::new(self.arc.params);
        self.last_stickers = None;
        self.search = Default::default();
        self.last_targets = None;
        self.last_fix_at = None;
        self.batch.clear();
        self.batch_fit = None;
        self.rest.reset();
        for f in &mut self.filters {
            f.reset();
        }
    }

    /// The filtered estimate of a scheme, stamped with its filter's last
    /// update.
    pub fn estimate(&self, scheme: Scheme) -> Option<Estimate> {
        let f = &self.filters[scheme.index()];
        f.estimate().map(|p| Estimate {
            scheme,
            tip_in_cam: p.tip,
            covariance: p.tip_cov,
            axis_in_cam: p.axis,
            axis_covariance: p.axis_cov,
            at: f.last_update(),
        })
    }

    /// Puts the blue blobs in the torch frame's fiducial order and solves
    /// the pose. All four seen: each cyclic order (the blobs sorted by
    /// angle) is tried; a wrong start misfits the rectangle, and of the two
    /// that fit (a rectangle is symmetric) the one with the nozzle below the
    /// face wins — the torch is held nozzle-down. One hidden (the laser spot
    /// sits on it): the other three are matched to the last frame's and the
    /// hidden one keeps its last position.
    fn match_stickers(&self, seen: &[Point2<f64>]) -> Option<(Vec<Point2<f64>>, Isometry3<f64>)> {
        let n = self.geom.fiducials.len();
        let solve = |px: &[Point2<f64>]| -> Option<(f64, Isometry3<f64>)> {
            let pose = pnp(
                &self.cal,
                &self.geom.fiducials,
                px,
                opencv::calib3d::SOLVEPNP_IPPE,
            )?;
            let mut sq = 0.0;
            for (f, p) in self.geom.fiducials.iter().zip(px) {
                sq += (self.cal.camera.project(&pose.transform_point(f)).ok()? - p).norm_squared();
            }
            Some(((sq / n as f64).sqrt(), pose))
        };
        if seen.len() >= n {
            let px: Vec<Point2<f64>> = seen[..n].to_vec();
            let order = order_fiducials(&px);
            // (reprojection RMS, how far below the face the tip is, order, pose)
            type Fit = (f64, f64, Vec<Point2<f64>>, Isometry3<f64>);
            let mut fits: Vec<Fit> = Vec::new();
            for shift in 0..n {
                let cand: Vec<Point2<f64>> = (0..n).map(|k| px[order[(k + shift) % n]]).collect();
                if let Some((rms, pose)) = solve(&cand)
                    && rms < STICKER_FIT_RMS_PX
                {
                    let tip_v = self
                        .cal
                        .camera
                        .project(&pose.transform_point(&self.geom.tip))
                        .map_or(f64::NEG_INFINITY, |p| p.y);
                    let face_v = cand.iter().map(|p| p.y).sum::<f64>() / n as f64;
                    fits.push((rms, tip_v - face_v, cand, pose));
                }
            }
            return fits
                .into_iter()
                .max_by(|a, b| a.1.total_cmp(&b.1))
                .map(|f| (f.2, f.3));
        }
        let last = self.last_stickers.as_ref()?;
        if seen.len() + 1 != n {
            return None;
        }
        let mut px = last.clone();
        let mut used = vec![false; n];
        for s in seen {
            let (k, d) = last
                .iter()
                .enumerate()
                .filter(|(k, _)| !used[*k])
                .map(|(k, l)| (k, (l - s).norm()))
                .min_by(|a, b| a.1.total_cmp(&b.1))?;
            if d > STICKER_TRACK_PX {
                return None;
            }
            used[k] = true;
            px[k] = *s;
        }
        let (rms, pose) = solve(&px)?;
        (rms < STICKER_FIT_RMS_PX).then_some((px, pose))
    }

    fn feed(&mut self, scheme: Scheme, frame: &Frame, m: &PoseMeasurement) {
        if crate::devices::RANGE_WINDOW_MM.contains(&m.tip.z)
            && self.filters[scheme.index()].update(frame.timestamp, m)
        {
            self.updated.push(scheme);
        }
    }

    /// Processes one frame.
    pub fn process(
        &mut self,
        station: &mut Station,
        frame: &Frame,
    ) -> Result<FrameOutput, RoleError> {
        self.updated.clear();
        self.laser = None;
        self.cycle_restarted = false;
        let mut timings = Vec::new();
        let mut clock = Instant::now();
        let mut lap = |name: &'static str, timings: &mut Vec<(&'static str, f64)>| {
            let now = Instant::now();
            timings.push((name, (now - clock).as_secs_f64() * 1000.0));
            clock = now;
        };
        let arc = self.arc.feed(frame.timestamp, frame.image.mean_luminance());
        let arc_on = self.arc.is_on();
        lap("arc", &mut timings);
        // Search the torch's last region first; the whole frame only now
        // and then while markers are missing (§3.6, `search`).
        let plan = self.search.plan(frame.image.width, frame.image.height);
        let cropped = plan
            .region
            .map(|r| (frame.image.crop(r.0, r.1, r.2, r.3), (r.0, r.1)));
        let (seen, stickers, color_pose) =
            self.colour_stage(frame, cropped.as_ref(), plan.full_allowed);
        lap("color", &mut timings);
        let (tags, aruco_pose, aruco_fit, corners) =
            self.aruco_stage(frame, cropped.as_ref(), &seen, plan.full_allowed);
        lap("aruco", &mut timings);
        let stickers_seen = stickers.is_some();
        let camera_pose = aruco_pose.or(color_pose);
        let fixes = if self.run_loop {
            self.loop_stage(station, frame, stickers.clone(), camera_pose)?
        } else {
            None
        };
        let new_fix = self.ylgs.take_fix();
        if let Some(fx) = &fixes {
            self.fold_cycle(frame, fx, aruco_fit.as_ref().map(|f| (f, &corners[..])));
        }
        if self.run_loop
            && let Some(start) = camera_pose
        {
            // The tags' corners and the ranges when two tags are seen; the
            // stickers only without them (a sticker's centroid carries a
            // pose-dependent bias beyond its learned scatter, and its
            // drawing tolerance would dominate the tip's budget).
            let sightings = if corners.len() >= MIN_CORNERS_WITHOUT_STICKERS {
                corners
            } else {
                let mut s = self.sticker_sightings(stickers.as_deref().unwrap_or_default());
                s.extend(corners);
                s
            };
            // The welder strikes with the tip on the weld: the rest of the
            // weld starts there (the settle's last millimetres of descent,
            // along the camera's axis, stay out of it).
            if matches!(arc, ArcEdge::Started(_)) {
                self.batch.clear();
                self.batch_fit = None;
            }
            self.laser_stage(frame, &sightings, &start, new_fix.as_ref());
        }
        // The fix that completed a cycle: every fiducial ranged since the
        // cycle began.
        if fixes.is_some()
            && let Some(l) = self.laser.as_mut()
        {
            l.complete = true;
        }
        lap("ylgs", &mut timings);
        let filtered = Scheme::ALL
            .iter()
            .filter_map(|s| {
                self.estimate(*s).map(|mut e| {
                    e.at = frame.timestamp;
                    e
                })
            })
            .collect();
        Ok(FrameOutput {
            stickers,
            tags,
            loop_state: self.ylgs.state(),
            fixes,
            filtered,
            updated: std::mem::take(&mut self.updated),
            arc,
            arc_on,
            timings,
            fix_timing: new_fix.map(|f| f.timing),
            laser: self.laser.take(),
            motion: self.rest.motion(),
            torch_in_view: stickers_seen || aruco_pose.is_some(),
            cycle_restarted: self.cycle_restarted,
        })
    }

    /// Scheme I: the blue stickers (in the ROI first), in the torch
    /// frame's order, and the colour pose.
    fn colour_stage(
        &mut self,
        frame: &Frame,
        cropped: Option<&(Image, (u32, u32))>,
        full_allowed: bool,
    ) -> ColourStage {
        let n = self.geom.fiducials.len();
        let detect_colour = |img: &Image, off: (u32, u32)| -> Vec<Point2<f64>> {
            color::detect(img, &self.color)
                .map(|m| {
                    m.iter()
                        .map(|c| Point2::new(c.x + f64::from(off.0), c.y + f64::from(off.1)))
                        .collect()
                })
                .unwrap_or_default()
        };
        let mut seen = match cropped {
            Some((img, off)) => detect_colour(img, *off),
            None => Vec::new(),
        };
        if seen.len() + 1 < n && full_allowed {
            seen = detect_colour(&frame.image, (0, 0));
            self.search.searched_full();
        }
        // The sticker under the laser spot: its centroid is pulled by the
        // spot, so it keeps the pixel it had before the spot arrived.
        if let Some((_, clean)) = self.ylgs.lasered()
            && let Some(k) = (0..seen.len())
                .filter(|&k| (seen[k] - clean).norm() < LASERED_STICKER_PX)
                .min_by(|&a, &b| {
                    (seen[a] - clean)
                        .norm()
                        .total_cmp(&(seen[b] - clean).norm())
                })
        {
            seen[k] = clean;
        }
        let (stickers, color_pose) = match self.match_stickers(&seen) {
            Some((px, pose)) => (Some(px), Some(pose)),
            None => (None, None),
        };
        self.last_stickers.clone_from(&stickers);
        if let (Some(pose), Some(px)) = (color_pose, &stickers) {
            let seen = self.sticker_sightings(px);
            if let Some((_, m)) = self.tip_fit(&seen, &[], &pose, Depends::STICKERS, f64::INFINITY)
            {
                self.feed(Scheme::Color, frame, &m);
            }
        }
        (seen, stickers, color_pose)
    }

    /// Scheme II: the ArUco tags (in the ROI first) and their pose; sets
    /// the next frame's ROI around every marker seen.
    fn aruco_stage(
        &mut self,
        frame: &Frame,
        cropped: Option<&(Image, (u32, u32))>,
        seen: &[Point2<f64>],
        full_allowed: bool,
    ) -> (
        Vec<ArucoMarker>,
        Option<Isometry3<f64>>,
        Option<PoseFit>,
        Vec<Sighting>,
    ) {
        let expected = self.geom.tags.len();
        let mut tags = match cropped {
            Some((img, off)) => {
                let mut t = self.aruco.detect(img).unwrap_or_default();
                for m in &mut t {
                    for c in m.corners.iter_mut().chain(std::iter::once(&mut m.center)) {
                        c[0] += f64::from(off.0);
                        c[1] += f64::from(off.1);
                    }
                }
                t
            }
            None => Vec::new(),
        };
        if tags.len() < expected && full_allowed {
            tags = self.aruco.detect(&frame.image).unwrap_or_default();
            self.search.searched_full();
        }
        // The region for the next frame: around every marker seen now.
        let mut points: Vec<[f64; 2]> = seen.iter().map(|p| [p.x, p.y]).collect();
        points.extend(tags.iter().flat_map(|m| m.corners));
        let complete = seen.len() + 1 >= self.geom.fiducials.len() && tags.len() >= expected;
        self.search.update(&points, complete);
        let (mut obj, mut img, mut points) = (Vec::new(), Vec::new(), Vec::new());
        for m in &tags {
            if let Some(tag) = self.geom.tags.iter().position(|g| g.id == m.id) {
                obj.extend_from_slice(&self.geom.tags[tag].corners);
                img.extend(m.corners.iter().map(|c| Point2::new(c[0], c[1])));
                points.extend((0..4).map(|corner| BodyPoint::TagCorner { tag, corner }));
            }
        }
        let aruco_pose = if obj.len() >= 4 {
            pnp(&self.cal, &obj, &img, opencv::calib3d::SOLVEPNP_IPPE)
        } else {
            None
        };
        let sigma = self.noise.corner_sigma_px;
        let corners: Vec<Sighting> = points
            .iter()
            .zip(&img)
            .map(|(b, p)| (*b, *p, sigma))
            .collect();
        let mut aruco_fit = None;
        if let Some(pose) = aruco_pose
            && let Some((fit, m)) =
                self.tip_fit(&corners, &[], &pose, Depends::CAMERA, f64::INFINITY)
        {
            self.feed(Scheme::Aruco, frame, &m);
            aruco_fit = Some(fit);
        }
        (tags, aruco_pose, aruco_fit, corners)
    }

    /// Scheme III: the closed loop on the fiducials (the stickers' pixels,
    /// or the camera pose's projection of them).
    fn loop_stage(
        &mut self,
        station: &mut Station,
        frame: &Frame,
        stickers: Option<Vec<Point2<f64>>>,
        prior: Option<Isometry3<f64>>,
    ) -> Result<Option<Vec<FiducialFix>>, RoleError> {
        let targets: Option<Vec<Point2<f64>>> = stickers.or_else(|| {
            let pose = prior?;
            self.geom
                .fiducials
                .iter()
                .map(|f| self.cal.camera.project(&pose.transform_point(f)).ok())
                .collect()
        });
        let skip = self.ylgs.lasered().map(|(k, _)| k);
        self.rest.observe(frame.timestamp, targets.as_deref(), skip);
        // The torch moved since the last frame: the cycle restarts.
        if let (Some(now), Some(before)) = (&targets, &self.last_targets)
            && now.len() == before.len()
            && now
                .iter()
                .zip(before)
                .any(|(a, b)| (a - b).norm() > TORCH_MOVED_PX)
        {
            self.ylgs.restart_cycle();
            self.cycle_restarted = true;
        }
        self.last_targets.clone_from(&targets);
        let (Some(targets), Some(pose)) = (targets, prior) else {
            self.ylgs.reset();
            station.rangefinder.cancel_burst();
            return Ok(None);
        };
        let hints: Vec<f64> = self
            .geom
            .fiducials
            .iter()
            .map(|f| pose.transform_point(f).z)
            .collect();
        self.ylgs.step(station, frame, &targets, &hints, &self.cal)
    }

    /// Scheme III on this frame: the torch track from the evidence of the
    /// rest in progress ([`RestBatch`]: every frame's tag corners, or its
    /// stickers without them, since the tip came to rest or the arc
    /// struck, and every fix made since), as a
    /// torch turning about its resting tip (`geometry::pivoting`), refitted
    /// when a fix comes. One fix fixes the depth, so a laser estimate comes
    /// within a fix of the torch coming to rest. The filter takes the fit
    /// as it is (reset, then one update): a range is in every fit of its
    /// rest, so the filter must not average the fits as if each brought
    /// new evidence. With no fix in the rest for [`CAMERA_ONLY_AFTER`] (the
    /// torch moves faster than the spot settles), the pose from this
    /// frame's pixels alone, filtered as usual, its covariance saying so:
    /// the operator's scheme stays live.
    fn laser_stage(
        &mut self,
        frame: &Frame,
        seen: &[Sighting],
        start: &Isometry3<f64>,
        fix: Option<&FiducialFix>,
    ) {
        let now = frame.timestamp;
        if seen.len() < 3 {
            self.batch.clear();
            self.batch_fit = None;
            return;
        }
        if self.left_the_track(seen, now) {
            self.batch.clear();
            self.batch_fit = None;
        }
        if self.batch.observe(seen, now, self.batch_fit.is_some()) {
            self.batch_fit = None;
        }
        if let Some(f) = fix {
            if self.batch_agrees(f) {
                self.batch.add_fix(*f);
            } else {
                self.batch.restart_with(seen, now, *f);
                self.batch_fit = None;
            }
        }
        let due = self
            .last_fix_at
            .is_none_or(|t| now.saturating_sub(t) >= CAMERA_ONLY_AFTER);
        if self.batch.fixes().is_empty() {
            if due {
                self.camera_only_ylgs(frame, seen, start);
            }
            return;
        }
        if fix.is_none() && !due {
            return;
        }
        let fit = self.fit_batch(now, start).or_else(|| {
            // The rest does not hold together: start over from the newest fix.
            let newest = *fix?;
            self.batch.restart_with(seen, now, newest);
            self.batch_fit = None;
            self.fit_batch(now, start)
        });
        let Some((fit, m)) = fit else {
            self.batch.clear();
            self.batch_fit = None;
            return;
        };
        self.filters[Scheme::Ylgs.index()].reset();
        self.feed(Scheme::Ylgs, frame, &m);
        self.batch_fit = Some((now, fit));
        let fixes = self.batch.fixes();
        if let Some(newest) = fixes.last()
            && self.updated.contains(&Scheme::Ylgs)
        {
            self.last_fix_at = Some(now);
            self.laser = Some(LaserMeasurement {
                fixes: fixes.len(),
                complete: false,
                newest_fix_at: newest.at,
            });
        }
    }

    /// Whether this frame's pixels leave the rest's track (extrapolated to
    /// `now`) by more than [`DRIFT_PX`], as a median (one corner thrown by
    /// the glare is not a move): the tip moved.
    fn left_the_track(&self, seen: &[Sighting], now: std::time::Duration) -> bool {
        let Some((at, fit)) = &self.batch_fit else {
            return false;
        };
        let pose = fit.pose_at(&self.geom.tip, signed_s(now, *at));
        let mut off: Vec<f64> = seen
            .iter()
            .map(|(point, px, _)| {
                point
                    .in_body(self.systematic.nominal())
                    .and_then(|b| self.cal.camera.project(&pose.transform_point(&b)).ok())
                    .map_or(f64::INFINITY, |predicted| (predicted - px).norm())
            })
            .collect();
        off.sort_by(f64::total_cmp);
        off.get(off.len() / 2).is_some_and(|m| *m > DRIFT_PX)
    }

    /// The track of the rest's evidence at `now` with the tip's covariance
    /// (random from the fit, inflated by its whitened RMS where the tip
    /// did not hold quite still; systematic from the calibrations), if it
    /// fits within its noise.
    fn fit_batch(
        &self,
        now: std::time::Duration,
        start: &Isometry3<f64>,
    ) -> Option<(PivotingFit, PoseMeasurement)> {
        let (start, rate) = match &self.batch_fit {
            Some((at, f)) => (f.pose_at(&self.geom.tip, signed_s(now, *at)), f.rate_rad_s),
            None => (*start, nalgebra::Vector3::zeros()),
        };
        let model = self.systematic.nominal();
        let face = &self.geom.face;
        let evidence = self.batch.evidence(model, now)?;
        let fit = evidence
            .fit(model, &start, &rate, face)
            .filter(|f| f.whitened_rms <= MAX_WHITENED_RMS)?;
        let inflation = fit.whitened_rms.powi(2).max(1.0);
        let (axis, axis_random) = fit.direction_with_covariance(&model.nozzle_axis());
        let (tip_sys, axis_sys) = self
            .systematic
            .pose_covariance(Depends::LASER_AND_STICKERS, |m| {
                evidence.pose_if(&fit, m, face)
            });
        let m = PoseMeasurement {
            tip: fit.pivot_in_cam,
            tip_cov: MeasurementCovariance {
                random: fit.pivot_covariance * inflation,
                systematic: tip_sys,
            },
            axis,
            axis_cov: MeasurementCovariance {
                random: axis_random * inflation,
                systematic: axis_sys,
            },
        };
        Some((fit, m))
    }

    /// Whether a new fix's range agrees with the rest's track at the fix's
    /// instant (it does when there is none yet).
    fn batch_agrees(&self, fix: &FiducialFix) -> bool {
        let Some((at, fit)) = &self.batch_fit else {
            return true;
        };
        let Some(obs) = range_observation(self.systematic.nominal(), fix) else {
            return false;
        };
        let pose = fit.pose_at(&self.geom.tip, signed_s(fix.at, *at));
        range_to_face(&pose, &self.geom.face, &obs).is_some_and(|predicted| {
            (predicted - obs.range_mm).abs()
                <= RANGE_AGREE_SIGMA * obs.sigma_mm.hypot(RANGE_AGREE_FLOOR_MM)
        })
    }

    /// YLGS from this frame's pixels alone (no fix in the rest): the
    /// camera's pose, filtered as the camera schemes are.
    fn camera_only_ylgs(&mut self, frame: &Frame, seen: &[Sighting], start: &Isometry3<f64>) {
        if let Some((_, m)) = self.tip_fit(seen, &[], start, Depends::STICKERS, MAX_WHITENED_RMS) {
            self.feed(Scheme::Ylgs, frame, &m);
        }
    }

    /// A finished cycle (every fiducial ranged): the paper's method and
    /// fused ([`super::cycle`]).
    fn fold_cycle(
        &mut self,
        frame: &Frame,
        fixes: &[FiducialFix],
        aruco: Option<(&PoseFit, &[Sighting])>,
    ) {
        let cycle = Cycle {
            fixes,
            sticker_px: self.noise.sticker_sigma_px,
        };
        if let Some(m) = cycle.paper(&self.systematic) {
            self.feed(Scheme::YlgsPaperFormula, frame, &m);
        }
        if let Some((fit, corners)) = aruco
            && let Some(m) = cycle.fused(&self.systematic, fit, corners, &self.geom.face)
        {
            self.feed(Scheme::Fused, frame, &m);
        }
    }

    /// A tip from one pose fit of sightings and the ranges of `fixes`
    /// (none: the camera alone): the pose refined as maximum likelihood
    /// with its covariance (the random part), and what the calibrations'
    /// uncertainty moves it by (the systematic part). `None` when the fit
    /// fails or its whitened RMS exceeds `max_whitened_rms`.
    fn tip_fit(
        &self,
        seen: &[Sighting],
        fixes: &[FiducialFix],
        start: &Isometry3<f64>,
        depends: Depends,
        max_whitened_rms: f64,
    ) -> Option<(PoseFit, PoseMeasurement)> {
        let face = &self.geom.face;
        let nominal = self.systematic.nominal();
        let (pixels, ranges) = observations(nominal, seen, fixes)?;
        let fit = fit_pose(start, &pixels, &ranges, face)
            .ok()
            .filter(|f| f.whitened_rms <= max_whitened_rms)?;
        let (tip, random) = fit.point_with_covariance(&self.geom.tip);
        let (axis, axis_random) = fit.direction_with_covariance(&nominal.nozzle_axis());
        // Each calibration direction moves the observations; the pose
        // follows to first order (one Gauss–Newton step, not a refit).
        let sensitivity = PoseSensitivity::new(&fit, &pixels, &ranges, face)?;
        let (systematic, axis_systematic) = self.systematic.pose_covariance(depends, |m| {
            let (pixels, ranges) = observations(m, seen, fixes)?;
            sensitivity.refit(&pixels, &ranges, face)
        });
        let m = PoseMeasurement {
            tip,
            tip_cov: MeasurementCovariance { random, systematic },
            axis,
            axis_cov: MeasurementCovariance {
                random: axis_random,
                systematic: axis_systematic,
            },
        };
        Some((fit, m))
    }

    /// The stickers' pixels (frame order) as sightings with the learned
    /// centroid σ.
    fn sticker_sightings(&self, px: &[Point2<f64>]) -> Vec<Sighting> {
        let sigma = self.noise.sticker_sigma_px;
        px.iter()
            .enumerate()
            .map(|(i, p)| (BodyPoint::Fiducial(i), *p, sigma))
            .collect()
    }
}
