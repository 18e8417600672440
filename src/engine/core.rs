//! The engine's state on its thread and its loop: commands, a frame (or a
//! heartbeat when none comes), device health, alarms, the snapshot.

use std::collections::VecDeque;
use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant, SystemTime};

use arc_swap::ArcSwapOption;
use crossbeam_channel::{Receiver, Sender};

use super::alarms::{AlarmBoard, AlarmKind};
use super::book::{HoleBook, HoleUnderTip, tolerance_mm};
use super::health::{DeviceBoard, DeviceRole, RoleError, Transition};
use super::pipeline::{Estimate, FrameOutput, Pipeline, Scheme};
use super::welds;
use super::ylgs::LoopState;
use super::{
    CameraView, Command, EngineSetup, Event, FrameTiming, Readings, Session, Snapshot,
    StationFacts, TipView, Tracking, WorkProgress,
};
use crate::calibration::jobs::{Job, JobResult, SimTechnician};
use crate::config::DeviceKind;
use crate::devices::{DeviceError, Frame};
use crate::layout::journal::{Journal, RecordContext};
use crate::record::clips::ClipLayout;
use crate::station::Station;

/// How long the camera is waited for before a heartbeat snapshot.
const FRAME_WAIT: Duration = Duration::from_millis(100);
/// The spot missing this long while the loop aims is an alarm.
const SPOT_LOST_AFTER: Duration = Duration::from_secs(1);
/// Estimates kept for weld attribution.
const HISTORY: usize = 1200;
/// How much of the nozzle's axis the live view draws up from the tip, mm.
const NOZZLE_DRAWN_MM: f64 = 80.0;
/// How long an estimate is shown once newer ones (of other schemes) come.
const TIP_SHOWN_FOR: std::time::Duration = std::time::Duration::from_millis(900);

/// What a frame gave the snapshot; kept for the heartbeats that follow.
#[derive(Debug, Clone, Default)]
pub(super) struct FrameView {
    frame: Option<Frame>,
    received: Option<SystemTime>,
    at: Option<Instant>,
    tip: Option<Estimate>,
    candidate: Option<HoleUnderTip>,
    stickers: Option<Vec<nalgebra::Point2<f64>>>,
    tags: Vec<crate::vision::aruco::ArucoMarker>,
    loop_state: Option<LoopState>,
    arc_on: bool,
    timings: Vec<(&'static str, f64)>,
    frame_ms: f64,
}

/// The engine's state on its thread.
pub(super) struct Engine {
    pub(super) station: Station,
    pub(super) pipeline: Pipeline,
    pub(super) scheme: Scheme,
    pub(super) holes: Option<HoleBook>,
    pub(super) journal: Option<Journal>,
    pub(super) events: Sender<Event>,
    /// Recent estimates of the active scheme, for weld attribution.
    pub(super) history: VecDeque<Estimate>,
    last_welded: Option<String>,
    /// Whether the last weld recorded was within the weld procedure.
    last_weld_within_procedure: Option<bool>,
    pub(super) welded: usize,
    pub(super) devices: DeviceBoard,
    pub(super) alarms: AlarmBoard,
    pub(super) calib_dir: PathBuf,
    pub(super) sim_technician: Option<SimTechnician>,
    /// A job asked for, run after the commands of this frame.
    pub(super) job: Option<Job>,
    /// A verification asked for, run after the commands of this frame.
    pub(super) verify: Option<super::verify::VerifyPlan>,
    /// A finished job's result awaiting Save or Discard.
    pub(super) finished: Option<(&'static str, JobResult)>,
    /// The guided camera capture, while one runs (and after Finish, until
    /// its result is saved or discarded).
    pub(super) guided: Option<super::guided::GuidedCapture>,
    /// Commands that arrived during a job, handled after it.
    pub(super) deferred: Vec<Command>,
    /// What each journal record carries besides the weld.
    pub(super) record: RecordContext,
    /// The evaluation thread, while one runs.
    pub(super) evaluation: super::evaluation::EvaluationRunner,
    /// Snapshots published.
    seq: u64,
    /// Frame arrival times over the last second.
    arrivals: VecDeque<Instant>,
    view: FrameView,
    started: Instant,
    /// When the loop last saw the spot (or stopped needing it).
    spot_seen: Instant,
    /// The calibrations in force, as last announced (not rebuilt per frame).
    calibration: crate::calibration::set::CalibrationStatus,
    /// The galvo state read by the last health poll.
    galvo_state: Option<crate::devices::GalvoState>,
    /// How the laser loop serves the job.
    stats: super::stats::LoopStats,
    /// The camera's frames as they came.
    flow: super::stats::FrameFlow,
    /// An arc struck whose weld is named once its window has passed.
    weld_window: super::welds::WeldWindow,
    /// The session's recorder, if it is recorded.
    pub(super) recorder: Option<crate::record::Recorder>,
    /// Commands besides the channel's (a replay's).
    pub(super) command_source: Option<super::CommandSource>,
    /// Welds waiting for their clips (`--weld-clips`).
    clips: super::clips::ClipWaits,
    /// The arc's torch attitude, the weld procedure, and the welds waiting
    /// for their arc to go out.
    judge: super::weld_quality::WeldJudge,
    /// The replay this engine runs for the window, if one.
    pub(super) window_replay: super::replay::WindowReplay,
    /// This engine replays for the window: its play control.
    replay: Option<crate::record::play::PlayFeed>,
    /// The journal's last verification, as last read.
    pub(super) verification: super::verify::VerificationStatus,
    /// Without a weld journal: the station file's `[verification]
    /// journal`, once it exists (the window's verifications go there).
    pub(super) verification_journal: Option<Journal>,
    /// When the journal was last looked at for new verifications.
    verification_polled: Option<Instant>,
    /// The spot detector in use, in words (as of the last pipeline built).
    spot_detector: String,
    /// The station's facts as last published (replaced when one changes).
    facts: Arc<StationFacts>,
    /// The alarms as last published (replaced when they change).
    published_alarms: Arc<[super::Alarm]>,
}

/// How often the journal is looked at for lines another writer appended
/// (a verification run beside the station).
const VERIFICATION_POLL: Duration = Duration::from_secs(2);

/// The devices' names and whether each role is simulated.
pub(super) fn device_board(station: &Station) -> DeviceBoard {
    let d = &station.config.devices;
    DeviceBoard::new([
        (
            DeviceRole::Camera,
            station.camera.name().to_owned(),
            d.camera == DeviceKind::Sim,
        ),
        (
            DeviceRole::Galvo,
            station.galvo.name().to_owned(),
            d.galvo == DeviceKind::Sim,
        ),
        (
            DeviceRole::Rangefinder,
            station.rangefinder.name().to_owned(),
            d.rangefinder == DeviceKind::Sim,
        ),
    ])
}

impl Engine {
    pub fn new(station: Station, setup: EngineSetup, events: Sender<Event>) -> Self {
        let mut pipeline = setup.pipeline;
        let calibration = pipeline.calibration_status();
        pipeline.run_loop = setup.scheme.uses_laser();
        let records = setup.journal.as_ref().map(|j| j.records());
        let welded = records.as_ref().map_or(0, |r| r.len());
        let last_welded = records
            .as_ref()
            .and_then(|r| r.last().map(|r| r.hole_id.clone()));
        let station = match &setup.recorder {
            Some(r) => r.wrap(station),
            None => station,
        };
        let station_fps = station.config.camera.fps;
        let spot_detector = pipeline.spot_detector();
        let devices = device_board(&station);
        let verification = super::verify::VerificationStatus::default();
        let facts = Arc::new(StationFacts {
            station_name: station.config.name.clone(),
            spot_detector: spot_detector.clone(),
            scheme: setup.scheme,
            devices: devices.statuses().to_vec(),
            calibration: calibration.clone(),
            procedure: None,
            verification: verification.clone(),
        });
        Self {
            devices,
            station,
            pipeline,
            scheme: setup.scheme,
            holes: setup
                .layout
                .map(|l| HoleBook::new(l, setup.journal.as_ref())),
            journal: setup.journal,
            events,
            history: VecDeque::new(),
            last_welded,
            last_weld_within_procedure: None,
            welded,
            alarms: AlarmBoard::default(),
            calib_dir: setup.calib_dir,
            sim_technician: setup.sim_technician,
            job: None,
            verify: None,
            finished: None,
            guided: None,
            deferred: Vec::new(),
            record: setup.record,
            evaluation: Default::default(),
            seq: 0,
            arrivals: VecDeque::new(),
            flow: super::stats::FrameFlow::default(),
            view: FrameView::default(),
            started: Instant::now(),
            spot_seen: Instant::now(),
            calibration,
            galvo_state: None,
            stats: super::stats::LoopStats::default(),
            weld_window: super::welds::WeldWindow::default(),
            recorder: setup.recorder,
            command_source: setup.command_source,
            clips: super::clips::ClipWaits::default(),
            judge: super::weld_quality::WeldJudge::new(station_fps),
            window_replay: super::replay::WindowReplay::new(Arc::new(ArcSwapOption::empty())),
            replay: setup.replay,
            verification,
            verification_journal: None,
            verification_polled: None,
            spot_detector,
            facts,
            published_alarms: Arc::new([]),
        }
    }

    /// Every [`VERIFICATION_POLL`] (and at start): the journal's lines
    /// another writer appended read in, the last verification's status
    /// taken from it, and the `unverified` alarm held on while the
    /// station needs a verification.
    pub fn poll_verification(&mut self) {
        if self
            .verification_polled
            .is_some_and(|t| t.elapsed() < VERIFICATION_POLL)
        {
            return;
        }
        self.verification_polled = Some(Instant::now());
        let hours = self.station.config.verification.interval_h;
        if self.journal.is_none()
            && self.verification_journal.is_none()
            && let Some(p) = &self.station.config.verification.journal
            && p.is_file()
        {
            match Journal::open(p) {
                Ok((j, _)) => self.verification_journal = Some(j),
                Err(e) => tracing::warn!("{e}", e = crate::util::Chain(&e)),
            }
        }
        if let Some(j) = self.journal.as_mut().or(self.verification_journal.as_mut()) {
            if let Err(e) = j.refresh() {
                tracing::warn!("{e}", e = crate::util::Chain(&e));
            }
            let records = j.contents().verifications();
            self.verification = super::verify::VerificationStatus::from_records(records, hours);
        }
        let now = SystemTime::now()
            .duration_since(SystemTime::UNIX_EPOCH)
            .map_or(0.0, |d| d.as_secs_f64());
        let message = self.verification.alarm(now);
        self.hold_alarm(AlarmKind::Unverified, message.is_some(), || {
            message.unwrap_or_default()
        });
    }

    /// Sends an event, if there is one.
    pub fn emit_some(&self, e: Option<Event>) {
        if let Some(e) = e {
            self.emit(e);
        }
    }

    pub fn emit(&self, e: Event) {
        if let Some(r) = &self.recorder {
            r.json(crate::record::Topic::Events, r.clock_ns(), &e);
        }
        // Nobody listening (the window closed) is not an error.
        self.events.send(e).ok();
    }

    /// The calibrations in force, as an event (first at start).
    pub fn announce_calibration(&mut self) {
        let st = self.pipeline.calibration_status();
        self.calibration = st.clone();
        self.spot_detector = self.pipeline.spot_detector();
        let problems = st
            .uncalibrated
            .iter()
            .map(|g| format!("{}: {}", g.name, g.reason))
            .collect();
        self.emit(Event::Calibration {
            uncalibrated: st.uncalibrated.iter().map(|g| g.name).collect(),
            problems,
        });
        let names: Vec<&str> = st.uncalibrated.iter().map(|g| g.name).collect();
        self.hold_alarm(AlarmKind::Uncalibrated, !names.is_empty(), || {
            format!(
                "uncalibrated: {} not from its own file; welds are unverified",
                names.join(", ")
            )
        });
        let procedure = self.judge.load_procedure(&self.calib_dir);
        self.hold_alarm(AlarmKind::ProcedureUnreadable, procedure.is_err(), || {
            procedure
                .err()
                .map(|e| {
                    format!(
                        "{e}; no weld is judged against a procedure",
                        e = crate::util::Chain(&e)
                    )
                })
                .unwrap_or_default()
        });
    }

    /// Holds a condition alarm on or off, with an event when it changes;
    /// `message` is called only when the alarm is raised.
    pub fn hold_alarm(&mut self, kind: AlarmKind, active: bool, message: impl FnOnce() -> String) {
        if let Some((alarm, change)) = self.alarms.hold(kind, active, message, SystemTime::now()) {
            self.emit(Event::Alarm { change, alarm });
        }
    }

    /// Raises an occurrence alarm.
    pub fn occur_alarm(&mut self, kind: AlarmKind, message: String) {
        let alarm = self.alarms.occur(kind, message, SystemTime::now());
        self.emit(Event::Alarm {
            change: super::AlarmChange::Raised,
            alarm,
        });
    }

    /// Records one call's outcome for a role, with events and alarms.
    pub fn observe(&mut self, role: DeviceRole, outcome: Result<(), &DeviceError>) {
        match self.devices.observe(role, outcome, SystemTime::now()) {
            Some(Transition::Lost { role, reason }) => {
                let name = self
                    .devices
                    .statuses()
                    .iter()
                    .find(|d| d.role == role)
                    .map(|d| d.name.clone())
                    .unwrap_or_default();
                self.emit(Event::DeviceLost {
                    device: role,
                    name,
                    message: reason.clone(),
                });
                self.hold_alarm(AlarmKind::DeviceLost { device: role }, true, || {
                    format!("{} lost: {reason}", role.name())
                });
            }
            Some(Transition::Back { role }) => {
                self.emit(Event::DeviceBack { device: role });
                self.hold_alarm(AlarmKind::DeviceLost { device: role }, false, String::new);
            }
            None => {}
        }
    }

    pub fn run(
        &mut self,
        out: &ArcSwapOption<Snapshot>,
        commands: &Receiver<Command>,
        stop: &AtomicBool,
        repaint: &dyn Fn(),
    ) {
        self.announce_calibration();
        self.poll_verification();
        let mut last_publish: Option<Instant> = None;
        while !stop.load(Ordering::Relaxed) {
            let mut notes = Vec::new();
            if !self.handle_commands(commands, &mut notes) {
                break;
            }
            if let Some(job) = self.job.take() {
                self.run_job(&job, commands);
                continue;
            }
            if let Some(plan) = self.verify.take() {
                self.run_verification(&plan, commands);
                continue;
            }
            let asked = Instant::now();
            let fresh = match self.station.camera.next_frame(FRAME_WAIT) {
                Ok(frame) => {
                    self.observe(DeviceRole::Camera, Ok(()));
                    self.on_frame(frame, &mut notes);
                    true
                }
                Err(e) => {
                    if !matches!(e, DeviceError::Timeout { .. }) {
                        self.observe(DeviceRole::Camera, Err(&e));
                    }
                    false
                }
            };
            self.poll_devices(None);
            if let Some(rec) = self.recorder.clone() {
                for (weld, clip) in self.clips.poll(&rec) {
                    self.record_weld(weld, Some(clip));
                }
            }
            self.poll_verification();
            let due = last_publish.is_none_or(|t| t.elapsed() >= FRAME_WAIT);
            if fresh || due {
                if fresh && let Some(at) = self.view.frame.as_ref().and_then(|f| f.exposed_at) {
                    self.flow.on_published(at.elapsed());
                }
                out.store(Some(Arc::new(self.snapshot(fresh, notes))));
                last_publish = Some(Instant::now());
                repaint();
            }
            if !fresh {
                // A camera that fails at once must not spin the loop.
                let spent = asked.elapsed();
                if spent < Duration::from_millis(20) {
                    std::thread::sleep(Duration::from_millis(20) - spent);
                }
            }
        }
        // A weld struck just before the stop is named from what came.
        if let Some(at) = self.weld_window.take_pending() {
            self.name_weld(at);
        }
        if let Some(rec) = self.recorder.clone() {
            for (weld, clip) in self.clips.finish(&rec) {
                self.record_weld(weld, Some(clip));
            }
        }
        // The arc in progress ends at the last frame (not the wall clock:
        // a replay ends it at the same instant).
        let now = self.clock(true);
        for judged in self.judge.finish(now) {
            self.record_judged(judged);
        }
    }

    /// Galvo and rangefinder health: their newest state without waiting,
    /// and the error the pipeline met on this frame, if any.
    fn poll_devices(&mut self, failed: Option<&RoleError>) {
        let galvo = self.station.galvo.latest_state();
        self.galvo_state = galvo.as_ref().ok().copied();
        let galvo_outcome = match (failed, &galvo) {
            (Some(f), _) if f.role == DeviceRole::Galvo => Err(f.error.clone()),
            (_, Err(e)) => Err(e.clone()),
            _ => Ok(()),
        };
        self.observe(DeviceRole::Galvo, galvo_outcome.as_ref().map(|_| ()));
        let range_outcome = match (failed, self.station.rangefinder.current_fault()) {
            (Some(f), _) if f.role == DeviceRole::Rangefinder => Err(f.error.clone()),
            (_, Some(e)) => Err(e),
            _ => Ok(()),
        };
        self.observe(DeviceRole::Rangefinder, range_outcome.as_ref().map(|_| ()));
    }

    /// One camera frame through the pipeline, attribution and alarms.
    fn on_frame(&mut self, frame: Frame, notes: &mut Vec<String>) {
        let t0 = Instant::now();
        if let Some(g) = &mut self.guided {
            g.see(&frame);
        }
        self.flow.on_frame(frame.seq);
        let output = match self.pipeline.process(&mut self.station, &frame) {
            Ok(o) => Some(o),
            Err(e) => {
                notes.push(crate::util::chain(&e));
                self.poll_devices(Some(&e));
                None
            }
        };
        let now = Instant::now();
        self.arrivals.push_back(now);
        while self
            .arrivals
            .front()
            .is_some_and(|t| now - *t > Duration::from_secs(1))
        {
            self.arrivals.pop_front();
        }
        let mut view = FrameView {
            frame: Some(frame),
            received: Some(SystemTime::now()),
            at: Some(now),
            ..FrameView::default()
        };
        if let Some(o) = output {
            self.fold_output(o, &mut view);
        }
        view.candidate = view
            .tip
            .and_then(|t| welds::hole_at(&t, self.holes.as_ref(), &self.pipeline.cal).ok());
        self.check_frame_alarms(&view);
        view.frame_ms = t0.elapsed().as_secs_f64() * 1000.0;
        self.record_frame(&view);
        self.view = view;
    }

    /// The frame's estimate and detections to the recorder, if recording.
    fn record_frame(&self, view: &FrameView) {
        let (Some(r), Some(f)) = (&self.recorder, &view.frame) else {
            return;
        };
        let t = crate::record::tape::ns(f.timestamp);
        let cal = &self.pipeline.cal;
        let tip = view.tip;
        let plate = tip.map(|e| cal.cam_from_plate.inverse_transform_point(&e.tip_in_cam));
        let ls = view.loop_state;
        let xy = |p: &nalgebra::Point2<f64>| [p.x, p.y];
        r.json(
            crate::record::Topic::Estimate,
            t,
            &serde_json::json!({
                "seq": f.seq,
                "scheme": tip.map(|e| e.scheme.name()),
                "tip_mm": tip.map(|e| [e.tip_in_cam.x, e.tip_in_cam.y, e.tip_in_cam.z]),
                "tip_in_plate_mm": plate.map(|p| [p.x, p.y, p.z]),
                "sigma_mm": tip.map(|e| crate::geometry::metrics::sigma_radius(&e.covariance)),
                "estimate_at_s": tip.map(|e| e.at.as_secs_f64()),
                "hole": view.candidate.as_ref().map(|c| c.id.clone()),
                "arc": view.arc_on,
                "locked": ls.is_some_and(|l| l.locked),
            }),
        );
        r.json(
            crate::record::Topic::Detections,
            t,
            &serde_json::json!({
                "seq": f.seq,
                "stickers": view.stickers.as_ref().map(|v| v.iter().map(xy).collect::<Vec<_>>()),
                "tags": view.tags.iter().map(|m| serde_json::json!({"id": m.id, "corners": m.corners})).collect::<Vec<_>>(),
                "spot": ls.and_then(|l| l.spot).map(|p| xy(&p)),
                "target": ls.and_then(|l| l.target).map(|p| xy(&p)),
                "codes": ls.and_then(|l| l.codes).map(|c| [c.x, c.y]),
            }),
        );
    }

    /// The tip in force and attribution history from a frame's output.
    fn fold_output(&mut self, o: FrameOutput, view: &mut FrameView) {
        // For attribution and for the operator: every estimate of the
        // scheme in force and of the camera-only fall-backs updated on
        // this frame (a hole is 19 mm across: ArUco's few mm do).
        if let Some(f) = &view.frame {
            self.stats.on_frame(&o, f.timestamp, self.scheme);
        }
        let fresh = |s: Scheme| o.updated.contains(&s);
        for s in [self.scheme, Scheme::Fused, Scheme::Aruco, Scheme::Color] {
            if fresh(s)
                && let Some(e) = o.filtered.iter().find(|e| e.scheme == s)
                && !self.history.iter().rev().take(4).any(|h| h == e)
            {
                self.history.push_back(*e);
            }
        }
        while self.history.len() > HISTORY {
            self.history.pop_front();
        }
        // The operator sees the most precise recent estimate that agrees
        // with the newest, as a weld would be attributed from now.
        let now = self.history.back().map(|e| e.at);
        let recent: Vec<Estimate> = match now {
            Some(now) => self
                .history
                .iter()
                .filter(|e| e.at + TIP_SHOWN_FOR >= now)
                .copied()
                .collect(),
            None => Vec::new(),
        };
        let tip = super::welds::most_precise_agreeing(&recent)
            .or_else(|| o.filtered.iter().find(|e| e.scheme == self.scheme).copied());
        let frame_at = view.frame.as_ref().map(|f| f.timestamp);
        self.on_arc_edge(o.arc, frame_at);
        if o.arc_on
            && let Some(t) = &tip
        {
            self.judge.observe(t, &self.pipeline.cal.cam_from_plate);
        }
        view.tip = tip;
        view.stickers = o.stickers;
        view.tags = o.tags;
        view.loop_state = Some(o.loop_state);
        view.arc_on = o.arc_on;
        view.timings = o.timings;
    }

    /// The spot-lost and σ alarms, from this frame.
    fn check_frame_alarms(&mut self, view: &FrameView) {
        let aiming = self.pipeline.run_loop && view.loop_state.is_some_and(|l| l.target.is_some());
        let spot = view.loop_state.is_some_and(|l| l.spot.is_some());
        if spot || !aiming {
            self.spot_seen = Instant::now();
        }
        let lost_for = self.spot_seen.elapsed();
        self.hold_alarm(AlarmKind::SpotLost, lost_for > SPOT_LOST_AFTER, || {
            format!("laser spot not found for {:.1} s", lost_for.as_secs_f64())
        });
        let over = match (&view.candidate, view.tip, &self.holes) {
            (Some(c), Some(t), Some(book)) if view.arc_on => book.hole(c.index).and_then(|h| {
                let sigma = crate::geometry::metrics::sigma_radius(&t.covariance);
                let tol = tolerance_mm(h);
                (sigma > tol).then(|| (h.id.clone(), sigma, tol))
            }),
            _ => None,
        };
        let active = over.is_some();
        self.hold_alarm(AlarmKind::SigmaAboveTolerance, active, || {
            over.map(|(id, s, t)| format!("σ {s:.1} mm above hole {id}'s tolerance {t:.1} mm"))
                .unwrap_or_default()
        });
    }

    /// The station clock now: the newest frame's time, or when frames
    /// stopped, that plus the wall time since (the engine's run time when
    /// none came).
    fn clock(&self, fresh: bool) -> Duration {
        match (&self.view.frame, self.view.at) {
            (Some(f), _) if fresh => f.timestamp,
            (Some(f), Some(at)) => f.timestamp + at.elapsed(),
            _ => self.started.elapsed(),
        }
    }

    /// The snapshot of now: the per-frame part built afresh, the station's
    /// facts and the alarms shared with the previous snapshot unless they
    /// changed.
    fn snapshot(&mut self, fresh: bool, notes: Vec<String>) -> Snapshot {
        self.seq = self.seq.wrapping_add(1);
        self.refresh_facts();
        if *self.published_alarms != *self.alarms.alarms() {
            self.published_alarms = self.alarms.alarms().into();
        }
        let v = &self.view;
        Snapshot {
            seq: self.seq,
            clock: self.clock(fresh),
            facts: self.facts.clone(),
            alarms: self.published_alarms.clone(),
            camera: CameraView {
                frame: v.frame.clone(),
                fresh,
                received: v.received,
                fps: self.arrivals.len() as f64,
                flow: self.flow.summary(),
            },
            readings: Readings {
                range: self.station.rangefinder.latest_reading(),
                galvo: self.galvo_state,
            },
            timing: FrameTiming {
                frame_ms: v.frame_ms,
                stages: v.timings.clone(),
            },
            notes,
            tracking: Tracking {
                tip: v.tip.map(|t| self.tip_view(t)),
                stickers: v.stickers.clone(),
                tags: v.tags.clone(),
                loop_state: v.loop_state.unwrap_or_default(),
                arc_on: v.arc_on,
                loop_stats: self.stats.summary(),
            },
            candidate: v.candidate.clone(),
            work: WorkProgress {
                holes: self.holes.as_ref().map(HoleBook::state),
                welds: self.welded,
                last_welded: self.last_welded.clone(),
                last_weld_within_procedure: self.last_weld_within_procedure,
            },
            session: Session {
                recording: self.recorder.as_ref().map(crate::record::Recorder::status),
                replay: self
                    .replay
                    .as_ref()
                    .map(crate::record::play::PlayFeed::status),
                guided: self.guided.as_ref().and_then(|g| g.status()),
            },
        }
    }

    /// The tip in force on the plate and in the image, with the
    /// calibration in force.
    fn tip_view(&self, t: Estimate) -> TipView {
        let cal = &self.pipeline.cal;
        let cam = &cal.camera;
        let pixel = cam.project(&t.tip_in_cam).ok().and_then(|px| {
            let cov = cam.project_covariance(&t.tip_in_cam, &t.covariance).ok()?;
            Some((px, cov))
        });
        let nozzle_pixel = cam
            .project(&(t.tip_in_cam - t.axis_in_cam * NOZZLE_DRAWN_MM))
            .ok();
        TipView {
            estimate: t,
            in_plate: cal.cam_from_plate.inverse_transform_point(&t.tip_in_cam),
            attitude: t.attitude_on(&cal.cam_from_plate),
            pixel,
            nozzle_pixel,
        }
    }

    /// The station's facts as a new `Arc` when one of them changed (compared
    /// in place: nothing is cloned while they stay the same).
    fn refresh_facts(&mut self) {
        let f = &*self.facts;
        let procedure = self.judge.procedure();
        let same = f.station_name == self.station.config.name
            && f.spot_detector == self.spot_detector
            && f.scheme == self.scheme
            && f.devices == self.devices.statuses()
            && f.calibration == self.calibration
            && match (&f.procedure, &procedure) {
                (Some(a), Some(b)) => Arc::ptr_eq(a, b),
                (None, None) => true,
                _ => false,
            }
            && f.verification == self.verification;
        if !same {
            self.facts = Arc::new(StationFacts {
                station_name: self.station.config.name.clone(),
                spot_detector: self.spot_detector.clone(),
                scheme: self.scheme,
                devices: self.devices.statuses().to_vec(),
                calibration: self.calibration.clone(),
                procedure,
                verification: self.verification.clone(),
            });
        }
    }

    /// An arc edge: the weld window says what to send and which weld to
    /// name.
    pub(super) fn on_arc_edge(&mut self, edge: super::arc::ArcEdge, frame_at: Option<Duration>) {
        for judged in self.judge.on_edge(edge) {
            self.record_judged(judged);
        }
        for step in self.weld_window.on_arc_edge(edge, frame_at) {
            match step {
                welds::ArcStep::Emit(e) => self.emit(e),
                welds::ArcStep::Name(at) => self.name_weld(at),
            }
        }
    }

    /// Names the weld struck at `at` and records it (with weld clips, once
    /// its clip came).
    pub(super) fn name_weld(&mut self, at: Duration) {
        let ctx = welds::WeldContext {
            history: &self.history,
            holes: self.holes.as_ref(),
            cal: &self.pipeline.cal,
            journal: self.journal.is_some().then_some(&self.record),
            station: &self.station.config.name,
            unverified: self.calibration.is_uncalibrated(),
        };
        let weld = match welds::name_weld(at, &ctx) {
            Ok(w) => w,
            Err(unnamed) => {
                if let Some((kind, message)) = unnamed.alarm {
                    self.occur_alarm(kind, message);
                }
                self.emit(unnamed.event);
                return;
            }
        };
        match self.recorder.clone().filter(|r| r.keeps_clips()) {
            Some(rec) => {
                let layout = self.holes.as_ref().map(|b| {
                    let identity = b.layout.identity();
                    ClipLayout {
                        file: identity.file,
                        sha256: identity.sha256,
                        csv: crate::layout::csv_io::layout_csv(&b.layout).unwrap_or_default(),
                    }
                });
                for (weld, clip) in self.clips.ask(weld, layout, &rec) {
                    self.record_weld(weld, Some(clip));
                }
            }
            None => self.record_weld(weld, None),
        }
    }

    /// Journals a named weld once its arc went out (judged against the
    /// procedure), counts it, marks its hole and says so.
    pub(super) fn record_weld(
        &mut self,
        weld: welds::NamedWeld,
        clip: super::weld_quality::ClipAnswer,
    ) {
        if let Some(judged) = self.judge.take(weld, clip) {
            self.record_judged(judged);
        }
    }

    fn record_judged(&mut self, judged: super::weld_quality::Judged) {
        let super::weld_quality::Judged { weld, clip, alarm } = judged;
        let verdict = match &weld.event {
            Event::WeldRecorded { quality, .. } => quality.within_procedure,
            _ => None,
        };
        match welds::record_weld(weld, clip, self.journal.as_mut(), self.holes.as_mut()) {
            Ok(recorded) => {
                if let Some((kind, message)) = recorded.alarm {
                    self.occur_alarm(kind, message);
                }
                self.welded += 1;
                self.last_welded = Some(recorded.hole.id.clone());
                self.last_weld_within_procedure = verdict;
                // Outside the procedure: said once the weld is on record.
                if let Some((kind, message)) = alarm {
                    self.occur_alarm(kind, message);
                }
                self.emit(recorded.event);
            }
            Err(unattributed) => self.emit(*unattributed),
        }
    }
}
