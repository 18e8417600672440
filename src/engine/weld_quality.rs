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
use crate::geometry::attitude::{self, Attitude, WithSigma};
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
        self.arc.on_edge(edge);
        match edge {
            // Summarised or not (no frame of it had a tip), the arc is out.
            ArcEdge::Stopped(_) => self.release(),
            ArcEdge::Started(_) | ArcEdge::None => Vec::new(),
        }
    }

    /// A frame's tip in force while the arc burns.
    pub fn observe(&mut self, at: Duration, tip: &Estimate, cam_from_plate: &Isometry3<f64>) {
        self.arc.observe(at, tip, cam_from_plate);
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
        let attitude = self
            .arc
            .last()
            .filter(|(start, _)| *start == weld.at)
            .map(|(_, a)| *a);
        let distance = Some(weld.hole.distance_mm);
        let quality = match &attitude {
            Some(a) => WeldQuality::judged(a, self.procedure.as_deref(), distance),
            None => WeldQuality::default(),
        };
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
                let note = r.note.take().unwrap_or_default();
                r.note = Some(format!("{note}; no torch attitude over the arc"));
            }
            *r.quality = quality.clone();
        }
        if let super::Event::WeldRecorded { quality: q, .. } = &mut weld.event {
            **q = quality;
        }
        Judged { weld, clip, alarm }
    }
}

/// The attitude of an estimate on the plate at `cam_from_plate`.
pub fn of_estimate(e: &Estimate, cam_from_plate: &Isometry3<f64>) -> Attitude {
    let (axis, axis_cov, tip, tip_cov) = attitude::in_plate(
        &cam_from_plate.inverse(),
        &e.axis_in_cam,
        &e.axis_covariance,
        &e.tip_in_cam,
        &e.covariance,
    );
    attitude::attitude(&axis, &axis_cov, &tip, &tip_cov)
}

/// One arc's frames so far.
#[derive(Debug, Clone, Default)]
struct Burning {
    started: Duration,
    work: Vec<WithSigma>,
    standoff: Vec<WithSigma>,
    /// The tip on the plate with its time, s, for the travel.
    path: Vec<(f64, Point3<f64>)>,
    /// The axes on the plate, summed (their mean's direction).
    axis_sum: Vector3<f64>,
}

/// The arc in progress and the last one that went out.
#[derive(Debug, Clone)]
pub struct ArcAttitude {
    burning: Option<Burning>,
    last: Option<(Duration, WeldAttitude)>,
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
            last: None,
            arc_sigma_s: period_s / 6f64.sqrt(),
        }
    }

    /// An arc edge: a strike starts an arc; a stop ends it and returns its
    /// start and summary (also kept as [`Self::last`]).
    pub fn on_edge(&mut self, edge: ArcEdge) -> Option<(Duration, WeldAttitude)> {
        match edge {
            ArcEdge::Started(at) => {
                self.burning = Some(Burning {
                    started: at,
                    ..Burning::default()
                });
                None
            }
            ArcEdge::Stopped(at) => self.end(at),
            ArcEdge::None => None,
        }
    }

    /// A frame with the arc on: its tip in force, on the plate.
    pub fn observe(&mut self, at: Duration, tip: &Estimate, cam_from_plate: &Isometry3<f64>) {
        let Some(b) = self.burning.as_mut() else {
            return;
        };
        let a = of_estimate(tip, cam_from_plate);
        b.work.push(a.work_angle_deg);
        b.standoff.push(a.standoff_mm);
        let plate_from_cam = cam_from_plate.inverse();
        b.path.push((
            at.as_secs_f64(),
            plate_from_cam.transform_point(&tip.tip_in_cam),
        ));
        b.axis_sum += plate_from_cam.rotation * tip.axis_in_cam;
    }

    /// When the arc in progress struck, if one burns.
    pub fn burning_since(&self) -> Option<Duration> {
        self.burning.as_ref().map(|b| b.started)
    }

    /// The last arc that went out: its start and summary.
    pub fn last(&self) -> Option<&(Duration, WeldAttitude)> {
        self.last.as_ref()
    }

    /// Ends the arc in progress at `at` (it went out, or the station
    /// stopped): its start and summary, `None` when no arc burned or no
    /// frame of it had a tip.
    pub fn end(&mut self, at: Duration) -> Option<(Duration, WeldAttitude)> {
        let b = self.burning.take()?;
        self.last = self.summary(&b, at).map(|s| (b.started, s));
        self.last
    }

    fn summary(&self, b: &Burning, stopped: Duration) -> Option<WeldAttitude> {
        let work_angle_deg = OverArc::of(&b.work)?;
        let standoff_mm = OverArc::of(&b.standoff)?;
        let mean_axis = b.axis_sum.try_normalize(1e-12)?;
        let travel = attitude::travel(&b.path, &mean_axis);
        let lean = attitude::attitude(
            &mean_axis,
            &nalgebra::Matrix3::zeros(),
            &Point3::origin(),
            &nalgebra::Matrix3::zeros(),
        )
        .lean_azimuth_deg
        .map(|l| l.value);
        Some(WeldAttitude {
            work_angle_deg,
            standoff_mm,
            arc_s: WithSigma {
                value: stopped.saturating_sub(b.started).as_secs_f64(),
                sigma: self.arc_sigma_s,
            },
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

    fn estimate(tip_in_plate: Point3<f64>, tilt_deg: f64) -> Estimate {
        let t = tilt_deg.to_radians();
        Estimate {
            scheme: Scheme::Ylgs,
            tip_in_cam: tip_in_plate,
            covariance: Matrix3::identity() * 0.01,
            axis_in_cam: Vector3::new(t.sin(), 0.0, -t.cos()),
            axis_covariance: Matrix3::identity() * 1e-6,
            at: Duration::ZERO,
        }
    }

    #[test]
    fn an_arc_is_summarised_when_it_goes_out() {
        let plate = Isometry3::identity();
        let mut a = ArcAttitude::new(30.0);
        a.observe(Duration::ZERO, &estimate(Point3::origin(), 5.0), &plate);
        assert!(a.burning_since().is_none(), "no arc: nothing is kept");
        a.on_edge(ArcEdge::Started(Duration::from_secs(10)));
        for (k, tilt) in [10.0, 12.0, 14.0].into_iter().enumerate() {
            let at = Duration::from_millis(10_000 + 500 * k as u64);
            a.observe(at, &estimate(Point3::new(0.0, 0.0, 3.0), tilt), &plate);
        }
        assert_eq!(a.burning_since(), Some(Duration::from_secs(10)));
        let (start, w) = a
            .on_edge(ArcEdge::Stopped(Duration::from_secs(12)))
            .unwrap();
        assert_eq!(start, Duration::from_secs(10));
        assert!((w.work_angle_deg.mean - 12.0).abs() < 1e-9);
        assert!((w.work_angle_deg.min - 10.0).abs() < 1e-9);
        assert!((w.work_angle_deg.max - 14.0).abs() < 1e-9);
        assert!((w.standoff_mm.mean - 3.0).abs() < 1e-12);
        assert!((w.arc_s.value - 2.0).abs() < 1e-12);
        assert!((w.arc_s.sigma - 1.0 / 30.0 / 6f64.sqrt()).abs() < 1e-12);
        assert_eq!(w.frames, 3);
        // The axis leans towards +x: the body towards −x.
        assert!((w.lean_azimuth_deg.unwrap().abs() - 180.0).abs() < 1e-6);
        assert_eq!(w.travel_angle_deg, None, "the tip did not travel");
        assert_eq!(a.last().map(|l| l.0), Some(start));
        assert!(a.burning_since().is_none());
    }
}
