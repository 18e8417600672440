//! The torch's attitude while the arc burns, and each weld judged against
//! the weld procedure. Each frame's tip in force gives a work angle and a
//! standoff on the calibrated plate ([`crate::geometry::attitude`]); when
//! the arc goes out, the arc's summary ([`WeldAttitude`]) is what the
//! weld's record carries, with the procedure's verdict. A weld named while
//! its arc still burns waits here for the arc to go out.

use std::path::Path;
use std::time::Duration;

use nalgebra::{Isometry3, Point3, Vector3};

use super::alarms::AlarmKind;
use super::arc::ArcEdge;
use super::output::Estimate;
use super::welds::NamedWeld;
use crate::geometry::attitude::{self, WithSigma};
use crate::layout::journal::ClipRef;
use crate::layout::procedure::{OverArc, Procedure, ProcedureError, WeldAttitude, WeldQuality};
use crate::record::clips::ClipError;

/// A weld's clip as the recorder answered (none without clips).
pub(super) type ClipAnswer = Option<Result<ClipRef, ClipError>>;

/// A weld ready to record: its data and verdict attached, and the alarm
/// of a weld outside the procedure.
pub(super) struct Judged {
    /// The weld, its record's and event's quality filled in.
    pub weld: NamedWeld,
    /// Its clip.
    pub clip: ClipAnswer,
    /// Raised when the weld ended outside the procedure.
    pub alarm: Option<(AlarmKind, String)>,
}

/// The arc in progress, the procedure in force and the welds waiting for
/// their arc to go out.
pub(super) struct WeldJudge {
    arc: ArcAttitude,
    procedure: Option<std::sync::Arc<Procedure>>,
    waiting: Vec<(NamedWeld, ClipAnswer)>,
}

impl WeldJudge {
    /// For a camera at `fps`, with no procedure yet.
    pub fn new(fps: f64) -> Self {
        Self {
            arc: ArcAttitude::new(fps),
            procedure: None,
            waiting: Vec::new(),
        }
    }

    /// (Re)loads the procedure of `calib_dir`; on an error the station
    /// judges no weld (the caller raises the alarm).
    pub fn load_procedure(&mut self, calib_dir: &Path) -> Result<(), ProcedureError> {
        let loaded = Procedure::load_from(calib_dir);
        self.procedure = loaded
            .as_ref()
            .ok()
            .cloned()
            .flatten()
            .map(std::sync::Arc::new);
        loaded.map(|_| ())
    }

    /// The procedure in force.
    pub fn procedure(&self) -> Option<std::sync::Arc<Procedure>> {
        self.procedure.clone()
    }

    /// An arc edge: the welds whose arc went out, judged.
    pub fn on_edge(&mut self, edge: ArcEdge) -> Vec<Judged> {
        let was_burning = self.arc.burning_since().is_some();
        self.arc.on_edge(edge);
        match edge {
            // Summarised or not (no frame of it had a tip), the arc is out;
            // a strike while one burned ended that one.
            ArcEdge::Stopped(_) => self.release(),
            ArcEdge::Started(_) if was_burning => self.release(),
            ArcEdge::Started(_) | ArcEdge::None => Vec::new(),
        }
    }

    /// A frame's tip in force while the arc burns.
    pub fn observe(&mut self, tip: &Estimate, cam_from_plate: &Isometry3<f64>) {
        self.arc.observe(tip, cam_from_plate);
    }

    /// A named weld (with its clip): judged now when its arc is out, or
    /// kept until it goes out.
    pub fn take(&mut self, weld: NamedWeld, clip: ClipAnswer) -> Option<Judged> {
        if self.arc.burning_since() == Some(weld.at) {
            self.waiting.push((weld, clip));
            return None;
        }
        Some(self.judge(weld, clip))
    }

    /// The station stops at `now`: the arc in progress ends, and every
    /// waiting weld is judged on what came.
    pub fn finish(&mut self, now: Duration) -> Vec<Judged> {
        self.arc.end(now);
        self.release()
    }

    fn release(&mut self) -> Vec<Judged> {
        let waiting = std::mem::take(&mut self.waiting);
        waiting.into_iter().map(|(w, c)| self.judge(w, c)).collect()
    }

    fn judge(&self, mut weld: NamedWeld, clip: ClipAnswer) -> Judged {
        let ended = self.arc.ended(weld.at);
        let attitude = ended.and_then(|e| e.attitude);
        let quality = WeldQuality::judged(
            attitude.as_ref(),
            ended.map(|e| e.arc_s),
            self.procedure.as_deref(),
            Some(weld.hole.distance_mm),
        );
        let alarm = (quality.within_procedure == Some(false)).then(|| {
            let why: Vec<String> = quality
                .outside_procedure
                .iter()
                .map(ToString::to_string)
                .collect();
            (
                AlarmKind::OutsideProcedure {
                    hole: weld.hole.id.clone(),
                },
                format!(
                    "hole {} welded outside the procedure: {}",
                    weld.hole.id,
                    why.join("; ")
                ),
            )
        });
        if let Some(r) = weld.record.as_mut() {
            if attitude.is_none() {
                let missing = "no torch attitude over the arc";
                r.note = Some(match r.note.take() {
                    Some(note) => format!("{note}; {missing}"),
                    None => missing.to_owned(),
                });
            }
            *r.quality = quality.clone();
        }
        if let super::Event::WeldRecorded { quality: q, .. } = &mut weld.event {
            **q = quality;
        }
        Judged { weld, clip, alarm }
    }
}

/// One arc's frames so far.
#[derive(Debug, Clone, Default)]
struct Burning {
    started: Duration,
    work: Vec<WithSigma>,
    standoff: Vec<WithSigma>,
    /// Each estimate's lean azimuth σ, degrees (when it leaned).
    lean_sigma_deg: Vec<f64>,
    /// Each estimate's in-plane tip σ, mm.
    tip_sigma_mm: Vec<f64>,
    /// The tip on the plate with its estimate's time, s, for the travel.
    path: Vec<(f64, Point3<f64>)>,
    /// The axes on the plate, summed (their mean's direction).
    axis_sum: Vector3<f64>,
    /// The newest estimate taken, so that one held over frames counts once.
    last_estimate_at: Option<Duration>,
}

/// An arc that went out: when it struck, how long it burned, and the
/// torch over it (none when no estimate of it had a tip).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EndedArc {
    /// The strike, station clock.
    pub started: Duration,
    /// How long it burned, s.
    pub arc_s: WithSigma,
    /// The torch over it.
    pub attitude: Option<WeldAttitude>,
}

/// Arcs kept after they went out, for welds whose record waits longer (a
/// clip may come seconds after the next arc).
const RECENT_ARCS: usize = 16;

/// The arc in progress and the recent ones that went out.
#[derive(Debug, Clone)]
pub struct ArcAttitude {
    burning: Option<Burning>,
    ended: std::collections::VecDeque<EndedArc>,
    /// σ of an arc's length: each edge is found on a frame, so each is
    /// uniform over a frame period (T²/12 each, two edges).
    arc_sigma_s: f64,
}

impl ArcAttitude {
    /// For a camera at `fps` frames per second.
    pub fn new(fps: f64) -> Self {
        let period_s = if fps > 0.0 { 1.0 / fps } else { 0.0 };
        Self {
            burning: None,
            ended: std::collections::VecDeque::new(),
            arc_sigma_s: period_s / 6f64.sqrt(),
        }
    }

    /// An arc edge: a strike starts an arc (ending one still burning: a
    /// restarted pipeline strikes again); a stop ends it.
    pub fn on_edge(&mut self, edge: ArcEdge) {
        match edge {
            ArcEdge::Started(at) => {
                self.end(at);
                self.burning = Some(Burning {
                    started: at,
                    ..Burning::default()
                });
            }
            ArcEdge::Stopped(at) => self.end(at),
            ArcEdge::None => {}
        }
    }

    /// A frame with the arc on: the tip in force, on the plate. An
    /// estimate from before the strike, or one already taken (the tip in
    /// force is held over frames), is not counted again.
    pub fn observe(&mut self, tip: &Estimate, cam_from_plate: &Isometry3<f64>) {
        let Some(b) = self.burning.as_mut() else {
            return;
        };
        if tip.at < b.started || b.last_estimate_at.is_some_and(|t| tip.at <= t) {
            return;
        }
        b.last_estimate_at = Some(tip.at);
        let a = tip.attitude_on(cam_from_plate);
        b.work.push(a.work_angle_deg);
        b.standoff.push(a.standoff_mm);
        b.lean_sigma_deg.extend(a.lean_azimuth_deg.map(|l| l.sigma));
        let plate_from_cam = cam_from_plate.inverse();
        // The tip's σ along the plate (either in-plane axis, pooled).
        let r = plate_from_cam.rotation.to_rotation_matrix().into_inner();
        let c = r * tip.covariance * r.transpose();
        b.tip_sigma_mm
            .push(((c[(0, 0)] + c[(1, 1)]) / 2.0).max(0.0).sqrt());
        b.path.push((
            tip.at.as_secs_f64(),
            plate_from_cam.transform_point(&tip.tip_in_cam),
        ));
        b.axis_sum += plate_from_cam.rotation * tip.axis_in_cam;
    }

    /// When the arc in progress struck, if one burns.
    pub fn burning_since(&self) -> Option<Duration> {
        self.burning.as_ref().map(|b| b.started)
    }

    /// The arc struck at `started`, once it went out.
    pub fn ended(&self, started: Duration) -> Option<&EndedArc> {
        self.ended.iter().rev().find(|e| e.started == started)
    }

    /// Ends the arc in progress at `at` (it went out, or the station
    /// stopped); nothing when none burns.
    pub fn end(&mut self, at: Duration) {
        let Some(b) = self.burning.take() else {
            return;
        };
        let arc_s = WithSigma {
            value: at.saturating_sub(b.started).as_secs_f64(),
            sigma: self.arc_sigma_s,
        };
        self.ended.push_back(EndedArc {
            started: b.started,
            arc_s,
            attitude: Self::summary(&b, arc_s),
        });
        while self.ended.len() > RECENT_ARCS {
            self.ended.pop_front();
        }
    }

    fn summary(b: &Burning, arc_s: WithSigma) -> Option<WeldAttitude> {
        let work_angle_deg = OverArc::of(&b.work)?;
        let standoff_mm = OverArc::of(&b.standoff)?;
        let mean_axis = b.axis_sum.try_normalize(1e-12)?;
        let mean = |v: &[f64]| (!v.is_empty()).then(|| v.iter().sum::<f64>() / v.len() as f64);
        let travel = attitude::travel(
            &b.path,
            &mean_axis,
            mean(&b.tip_sigma_mm).unwrap_or(0.0),
            work_angle_deg.sigma,
        );
        let lean = attitude::attitude(
            &mean_axis,
            &nalgebra::Matrix3::zeros(),
            &Point3::origin(),
            &nalgebra::Matrix3::zeros(),
        )
        .lean_azimuth_deg
        .map(|l| WithSigma {
            value: l.value,
            sigma: mean(&b.lean_sigma_deg).unwrap_or(0.0),
        });
        Some(WeldAttitude {
            work_angle_deg,
            standoff_mm,
            arc_s,
            lean_azimuth_deg: lean,
            travel_speed_mm_s: travel.map(|t| t.speed_mm_s),
            travel_angle_deg: travel.and_then(|t| t.travel_angle_deg),
            frames: b.work.len(),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::kinds::Scheme;
    use nalgebra::Matrix3;

    fn estimate(tip_in_plate: Point3<f64>, tilt_deg: f64, at_ms: u64) -> Estimate {
        let t = tilt_deg.to_radians();
        Estimate {
            scheme: Scheme::Ylgs,
            tip_in_cam: tip_in_plate,
            covariance: Matrix3::identity() * 0.01,
            axis_in_cam: Vector3::new(t.sin(), 0.0, -t.cos()),
            axis_covariance: Matrix3::identity() * 1e-6,
            at: Duration::from_millis(at_ms),
        }
    }

    #[test]
    fn an_arc_is_summarised_when_it_goes_out_each_estimate_once() {
        let plate = Isometry3::identity();
        let s = Duration::from_secs;
        let mut a = ArcAttitude::new(30.0);
        a.observe(&estimate(Point3::origin(), 5.0, 0), &plate);
        assert!(a.burning_since().is_none(), "no arc: nothing is kept");
        a.on_edge(ArcEdge::Started(s(10)));
        // An estimate from before the strike, held as the tip in force.
        a.observe(&estimate(Point3::origin(), 80.0, 9_800), &plate);
        for (k, tilt) in [10.0, 12.0, 14.0].into_iter().enumerate() {
            let e = estimate(Point3::new(0.0, 0.0, 3.0), tilt, 10_000 + 500 * k as u64);
            // Each held over two frames counts once.
            a.observe(&e, &plate);
            a.observe(&e, &plate);
        }
        assert_eq!(a.burning_since(), Some(s(10)));
        a.on_edge(ArcEdge::Stopped(s(12)));
        let e = *a.ended(s(10)).unwrap();
        let w = e.attitude.unwrap();
        assert!((w.work_angle_deg.mean - 12.0).abs() < 1e-9);
        assert!((w.work_angle_deg.min - 10.0).abs() < 1e-9);
        assert!((w.work_angle_deg.max - 14.0).abs() < 1e-9);
        assert!((w.standoff_mm.mean - 3.0).abs() < 1e-12);
        assert!((w.arc_s.value - 2.0).abs() < 1e-12 && e.arc_s == w.arc_s);
        assert!((w.arc_s.sigma - 1.0 / 30.0 / 6f64.sqrt()).abs() < 1e-12);
        assert_eq!(w.frames, 3);
        // The axis leans towards +x: the body towards −x.
        let lean = w.lean_azimuth_deg.unwrap();
        assert!((lean.value.abs() - 180.0).abs() < 1e-6 && lean.sigma > 0.0);
        let speed = w.travel_speed_mm_s.unwrap();
        assert!(speed.value.abs() < 1e-12 && speed.sigma > 0.0);
        assert_eq!(w.travel_angle_deg, None, "the tip did not travel");
        assert!(a.burning_since().is_none());
    }

    #[test]
    fn recent_arcs_stay_findable_and_one_without_a_tip_keeps_its_time() {
        let mut a = ArcAttitude::new(30.0);
        let s = Duration::from_secs;
        // No estimate during the arc: its time is known, its attitude not.
        a.on_edge(ArcEdge::Started(s(1)));
        a.on_edge(ArcEdge::Stopped(s(3)));
        // A strike while one burns (a restarted pipeline) ends that one.
        a.on_edge(ArcEdge::Started(s(5)));
        a.on_edge(ArcEdge::Started(s(6)));
        a.on_edge(ArcEdge::Stopped(s(8)));
        let first = a.ended(s(1)).unwrap();
        assert!(first.attitude.is_none());
        assert!((first.arc_s.value - 2.0).abs() < 1e-12);
        assert!((a.ended(s(5)).unwrap().arc_s.value - 1.0).abs() < 1e-12);
        assert!(a.ended(s(6)).is_some());
        for k in 0..RECENT_ARCS as u64 {
            a.on_edge(ArcEdge::Started(s(10 + 2 * k)));
            a.on_edge(ArcEdge::Stopped(s(11 + 2 * k)));
        }
        assert!(a.ended(s(1)).is_none(), "only the recent arcs are kept");
    }
}
