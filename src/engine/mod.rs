//! The localization engine: a named thread that owns the station's devices,
//! runs every camera frame through the pipeline (schemes I–III and fused),
//! attributes welds to holes at arc start, keeps each device role's typed
//! state and the alarms, publishes the latest [`Snapshot`] lock-free for
//! the UI (after every frame, and at least every 100 ms when none comes),
//! sends [`Event`]s on a channel and takes typed [`Command`]s — including
//! [`Command::Restart`], so that only the engine ever opens devices. It
//! never waits on the UI; it wakes it through a repaint callback.

pub mod alarms;
pub mod arc;
pub mod book;
pub mod calibrate;
mod clips;
mod commands;
mod core;
pub mod cycle;
pub mod error;
pub mod eval_report;
pub mod evaluation;
pub mod filter;
pub mod guided;
pub mod health;
pub mod motion;
pub mod noise;
pub mod output;
pub mod pipeline;
mod replay;
pub mod rest_batch;
pub mod search;
mod snapshot;
pub mod stats;
pub mod torch;
pub mod uncertainty;
pub mod verify;
mod weld_quality;
mod welds;
pub mod ylgs;

use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::thread::JoinHandle;

use arc_swap::ArcSwapOption;
use crossbeam_channel::{Receiver, Sender};
use nalgebra::Point2;
use serde::Serialize;

use crate::calibration::jobs::{Job, SimTechnician};
use crate::calibration::set::CalibrationSet;
use crate::config::StationConfig;
use crate::geometry::GalvoCodes;
use crate::layout::Layout;
use crate::layout::journal::{Journal, RecordContext};
use crate::station::{Station, StationError};

pub use alarms::{Alarm, AlarmChange, AlarmKind};
pub use book::{HoleMapState, HoleUnderTip};
pub use evaluation::{EvaluateFn, EvaluationError, EvaluationParams, EvaluationRequest};
pub use guided::GuidedCommand;
pub use health::{DeviceRole, DeviceState, DeviceStatus};
use pipeline::{Pipeline, Scheme};
pub use snapshot::{
    CameraView, FrameTiming, Readings, Session, Snapshot, StationFacts, TipView, Tracking,
    WorkProgress,
};

/// What happened, in order.
#[derive(Debug, Clone, PartialEq, Serialize)]
#[serde(tag = "event", rename_all = "snake_case")]
pub enum Event {
    /// The calibrations in force (at start, after a Save or a restart).
    Calibration {
        /// Calibrations not from their own file (nominal values or the
        /// previous `.bak`): the station is uncalibrated.
        uncalibrated: Vec<&'static str>,
        /// Why, one line each, naming the file.
        problems: Vec<String>,
    },
    /// The arc struck.
    ArcStart {
        /// Station time, s.
        at_s: f64,
    },
    /// The arc went out.
    ArcStop {
        /// Station time, s.
        at_s: f64,
    },
    /// A weld was attributed to a hole and journaled.
    WeldRecorded {
        /// Station time, s.
        at_s: f64,
        /// The hole's id.
        hole: String,
        /// The hole's index in the layout.
        hole_index: usize,
        /// The tip, camera frame, mm.
        tip_mm: [f64; 3],
        /// The tip's 1σ radius, mm.
        sigma_mm: f64,
        /// The scheme of the estimate.
        scheme: Scheme,
        /// Distance from the hole centre, mm.
        distance_mm: f64,
        /// The station ran on nominal calibration values.
        unverified: bool,
        /// The capture time of the frame the estimate follows, station clock, s.
        estimate_at_s: f64,
        /// Which estimate named the hole, in words (also the journal's note).
        named_by: String,
        /// The weld's clip file (`--weld-clips`), when one was written.
        #[serde(skip_serializing_if = "Option::is_none")]
        clip: Option<String>,
        /// The torch over the arc and the weld procedure's verdict.
        #[serde(flatten)]
        quality: Box<crate::layout::procedure::WeldQuality>,
    },
    /// An arc struck but no hole could be named.
    WeldUnattributed {
        /// Station time, s.
        at_s: f64,
        /// Why.
        reason: String,
    },
    /// A device role stopped answering.
    DeviceLost {
        /// camera, galvo or rangefinder.
        device: DeviceRole,
        /// The device's own name.
        name: String,
        /// The error.
        message: String,
    },
    /// A device role answers again.
    DeviceBack {
        /// camera, galvo or rangefinder.
        device: DeviceRole,
    },
    /// An alarm was raised, cleared or acknowledged.
    Alarm {
        /// What happened to it.
        change: AlarmChange,
        /// The alarm.
        #[serde(flatten)]
        alarm: Alarm,
    },
    /// The station was reopened with new settings.
    StationRestarted {
        /// The station file's name.
        station: String,
    },
    /// A restart was refused; the station runs as before.
    RestartFailed {
        /// Why.
        reason: String,
    },
    /// A calibration job's progress.
    CalibrationProgress {
        /// The job.
        job: &'static str,
        /// Its stage.
        stage: String,
        /// Steps done.
        done: usize,
        /// Steps in all.
        total: usize,
    },
    /// The job needs the technician: do this, then Continue.
    CalibrationPrompt {
        /// The job.
        job: &'static str,
        /// What to do.
        text: String,
    },
    /// The job finished; its result waits to be saved or discarded.
    CalibrationFinished {
        /// The job.
        job: &'static str,
        /// It meets its threshold.
        pass: bool,
        /// The threshold, in words.
        threshold: String,
        /// What was measured of the quantities the threshold judges.
        measured: String,
        /// The result, in lines.
        summary: Vec<String>,
    },
    /// The job stopped (an error, or cancelled); nothing was changed.
    CalibrationFailed {
        /// The job.
        job: &'static str,
        /// Why.
        reason: String,
    },
    /// The result was written (the previous file kept as `.bak`) and is in force.
    CalibrationSaved {
        /// The job.
        job: &'static str,
        /// The file written.
        path: String,
        /// The calibration report written with it (`None`: it could not
        /// be written, and a `calibration_report_not_written` alarm says why).
        report: Option<String>,
    },
    /// The daily verification finished, PASS or FAIL (its progress,
    /// prompts and a stop are the calibration events of job
    /// [`verify::JOB`]).
    VerificationFinished {
        /// Its result.
        result: Box<verify::Verification>,
        /// Where its record was appended: the journal's file and line
        /// (`None`: no journal is configured, or the append failed).
        recorded: Option<(String, u64)>,
        /// Why the record was not appended, when that failed.
        note: Option<String>,
    },
    /// An evaluation's progress (0 of 0 as it starts).
    EvaluationProgress {
        /// Trials done.
        done: usize,
        /// Trials in all.
        total: usize,
    },
    /// An evaluation finished.
    EvaluationFinished {
        /// Its report, as `ylgs eval --json` prints it.
        #[serde(serialize_with = "eval_report::as_json_value")]
        report: Box<eval_report::EvalReport>,
        /// How long it ran, s.
        seconds: f64,
    },
    /// An evaluation could not run or stopped.
    EvaluationFailed {
        /// Why.
        reason: String,
    },
    /// The window shows a recording's replay (the live station runs on).
    ReplayOpened {
        /// The recording.
        file: String,
    },
    /// A recording could not be replayed; the window shows what it showed.
    ReplayFailed {
        /// The recording.
        file: String,
        /// Why, in one sentence.
        reason: String,
    },
    /// The window left the replay and shows the live station again.
    ReplayClosed {
        /// The recording.
        file: String,
    },
}

/// The window's control of a replay ([`Command::Replay`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum ReplayControl {
    /// Play at the speed set.
    Play,
    /// Pause on the frame shown.
    Pause,
    /// Play at this many times the recorded pace (0.25–4).
    Speed(f64),
    /// One frame forward (and pause).
    Step,
    /// One frame back: replayed from the start, fast, to the frame before.
    StepBack,
    /// To this frame (1-based): forward fast from here, backward replayed
    /// from the start.
    Seek(u64),
}

/// Commands to the engine.
#[derive(Debug, Clone, PartialEq)]
pub enum Command {
    /// Steer the beam through this pixel at the given depth (pauses the loop).
    AimAtPixel {
        /// The pixel.
        pixel: Point2<f64>,
        /// The depth along its ray, mm.
        depth_mm: f64,
    },
    /// Steer the beam to these codes (pauses the loop).
    AimCodes(GalvoCodes),
    /// Use this scheme from now on.
    SelectScheme(Scheme),
    /// Work on this layout from now on (already checked by its reader).
    LoadLayout(Layout),
    /// Acknowledge every alarm.
    AcknowledgeAlarms,
    /// Close the devices and open the station again with this file.
    Restart(Box<StationConfig>),
    /// Run a calibration job (tracking pauses until it ends).
    Calibrate(Job),
    /// The technician did what the job asked.
    Continue,
    /// Stop the calibration job.
    CancelCalibration,
    /// Save the finished job's result (`force`: even if it failed its threshold).
    SaveCalibration {
        /// Save even a failed result.
        force: bool,
    },
    /// Drop the finished job's result.
    DiscardCalibration,
    /// A step of the guided camera capture (tracking goes on).
    Guided(GuidedCommand),
    /// Run the daily verification on the engine's devices (tracking
    /// pauses until it ends) and append its record to the station's journal.
    Verify(verify::VerifyPlan),
    /// Run an evaluation on its own thread (tracking goes on), with
    /// progress and the report as events.
    RunEvaluation(EvaluationRequest),
    /// Replay this recording for the window beside the live station (the
    /// engine opens the replay devices and runs a second engine on them).
    OpenReplay(PathBuf),
    /// Stop the window's replay: the window shows the live station.
    LeaveReplay,
    /// Play, pause, step or seek the window's replay.
    Replay(ReplayControl),
    /// Stop the engine.
    Stop,
}

impl Command {
    /// The command as a recording's `/commands` message: the ones a replay
    /// gives the engine again in full, the others named only
    /// (`"replayed": false`).
    pub fn recorded(&self) -> serde_json::Value {
        use serde_json::json;
        match self {
            Command::AimAtPixel { pixel, depth_mm } => {
                json!({"command": "aim_at_pixel", "pixel": [pixel.x, pixel.y], "depth_mm": depth_mm, "replayed": true})
            }
            Command::AimCodes(c) => {
                json!({"command": "aim_codes", "codes": [c.x, c.y], "replayed": true})
            }
            Command::SelectScheme(s) => {
                json!({"command": "select_scheme", "scheme": s.name(), "replayed": true})
            }
            Command::AcknowledgeAlarms => {
                json!({"command": "acknowledge_alarms", "replayed": true})
            }
            Command::LoadLayout(l) => {
                let id = l.identity();
                json!({"command": "load_layout", "layout": id.file, "sha256": id.sha256, "replayed": false})
            }
            Command::Restart(c) => {
                json!({"command": "restart", "station": c.name, "replayed": false})
            }
            Command::Calibrate(j) => {
                json!({"command": "calibrate", "job": j.name(), "replayed": false})
            }
            Command::Continue => json!({"command": "continue", "replayed": false}),
            Command::CancelCalibration => {
                json!({"command": "cancel_calibration", "replayed": false})
            }
            Command::SaveCalibration { force } => {
                json!({"command": "save_calibration", "force": force, "replayed": false})
            }
            Command::DiscardCalibration => {
                json!({"command": "discard_calibration", "replayed": false})
            }
            Command::Guided(g) => {
                json!({"command": "guided", "step": g.name(), "replayed": false})
            }
            Command::Verify(p) => {
                json!({"command": "verify", "holes": p.holes, "replayed": false})
            }
            Command::RunEvaluation(_) => json!({"command": "run_evaluation", "replayed": false}),
            Command::OpenReplay(p) => {
                json!({"command": "open_replay", "file": p.display().to_string(), "replayed": false})
            }
            Command::LeaveReplay => json!({"command": "leave_replay", "replayed": false}),
            Command::Replay(c) => {
                json!({"command": "replay", "control": format!("{c:?}"), "replayed": false})
            }
            Command::Stop => json!({"command": "stop", "replayed": false}),
        }
    }

    /// A recorded command the replay gives the engine again (`None` for
    /// the ones it does not: layouts, restarts, calibrations, evaluations).
    pub fn from_recorded(v: &serde_json::Value) -> Option<Command> {
        let xy = |k: &str| -> Option<[f64; 2]> {
            let a = v.get(k)?.as_array()?;
            Some([a.first()?.as_f64()?, a.get(1)?.as_f64()?])
        };
        match v.get("command")?.as_str()? {
            "aim_at_pixel" => {
                let [x, y] = xy("pixel")?;
                Some(Command::AimAtPixel {
                    pixel: Point2::new(x, y),
                    depth_mm: v.get("depth_mm")?.as_f64()?,
                })
            }
            "aim_codes" => {
                let [x, y] = xy("codes")?;
                Some(Command::AimCodes(GalvoCodes {
                    x: u16::try_from(x as i64).ok()?,
                    y: u16::try_from(y as i64).ok()?,
                }))
            }
            "select_scheme" => {
                let name = v.get("scheme")?.as_str()?;
                Scheme::ALL
                    .into_iter()
                    .find(|s| s.name() == name)
                    .map(Command::SelectScheme)
            }
            "acknowledge_alarms" => Some(Command::AcknowledgeAlarms),
            _ => None,
        }
    }
}

/// Commands from elsewhere than the channel, taken at the start of each
/// loop before the channel's (a replay's recorded commands).
pub type CommandSource = Box<dyn FnMut() -> Vec<Command> + Send>;

/// The engine could not start.
#[derive(Debug, thiserror::Error)]
pub enum EngineError {
    /// The station's devices could not be opened.
    #[error(transparent)]
    Station(#[from] StationError),
    /// The detectors could not be set up.
    #[error(transparent)]
    Pipeline(#[from] pipeline::PipelineError),
    /// The engine thread could not start.
    #[error("cannot start the engine thread")]
    Thread(#[from] std::io::Error),
}

/// What the engine works with besides the devices.
pub struct EngineSetup {
    /// The per-frame processing, with the calibrations in force.
    pub pipeline: Pipeline,
    /// The scheme in force at start.
    pub scheme: Scheme,
    /// The layout in force at start.
    pub layout: Option<Layout>,
    /// Where welds are journaled.
    pub journal: Option<Journal>,
    /// Where calibrations are saved and reloaded from.
    pub calib_dir: PathBuf,
    /// On a simulated station: the scenario that moves the plate and the
    /// torch for calibration jobs (the technician's hands, not the truth).
    pub sim_technician: Option<SimTechnician>,
    /// Job, operator and the like, for each journal record.
    pub record: RecordContext,
    /// Where the session is recorded, if it is: the engine wraps its
    /// devices so that every call's outcome, and its own estimates,
    /// detections and events, go to the recorder thread.
    pub recorder: Option<crate::record::Recorder>,
    /// Commands to handle besides the channel's, asked for at the start of
    /// each loop (`ylgs replay`: the recorded ones, before their frame).
    /// An engine with a command source replays: of the channel's commands
    /// it takes only scheme changes and acknowledgements.
    pub command_source: Option<CommandSource>,
    /// The window's play control, when this engine replays for the window.
    pub replay: Option<crate::record::play::PlayFeed>,
}

impl EngineSetup {
    /// A live engine on `pipeline` with `scheme` in force, saving
    /// calibrations into `calib_dir`: no layout, journal, simulated
    /// technician, recorder or replay (set those fields as needed).
    pub fn new(pipeline: Pipeline, scheme: Scheme, calib_dir: PathBuf) -> Self {
        Self {
            pipeline,
            scheme,
            layout: None,
            journal: None,
            calib_dir,
            sim_technician: None,
            record: RecordContext::default(),
            recorder: None,
            command_source: None,
            replay: None,
        }
    }
}

/// Handle to a running engine.
pub struct EngineHandle {
    snapshot: Arc<ArcSwapOption<Snapshot>>,
    replay: Arc<ArcSwapOption<ReplayLink>>,
    commands: Sender<Command>,
    events: Receiver<Event>,
    stop: Arc<AtomicBool>,
    thread: Option<JoinHandle<()>>,
}

impl EngineHandle {
    /// The newest snapshot, if one was published.
    pub fn latest(&self) -> Option<Arc<Snapshot>> {
        self.snapshot.load_full()
    }

    /// Sends a command; a stopped engine ignores it.
    pub fn send(&self, c: Command) {
        // A stopped engine has dropped its receiver.
        self.commands.send(c).ok();
    }

    /// A sender for commands, for the pages of a UI.
    pub fn sender(&self) -> Sender<Command> {
        self.commands.clone()
    }

    /// The replay the window shows instead of the live station, if one
    /// runs ([`Command::OpenReplay`]).
    pub fn replay(&self) -> Option<Arc<ReplayLink>> {
        self.replay.load_full()
    }

    /// The event stream.
    pub fn events(&self) -> &Receiver<Event> {
        &self.events
    }

    /// A read-only view of the snapshots for a consumer beside the UI
    /// (the plant link); it never blocks the engine.
    pub fn feed(&self) -> SnapshotFeed {
        SnapshotFeed(self.snapshot.clone())
    }

    /// A second event stream for a consumer beside the UI (the plant
    /// link): from now on a named thread copies every event to it and to
    /// [`EngineHandle::events`].
    pub fn tap_events(&mut self) -> Result<Receiver<Event>, EngineError> {
        let (own_tx, own_rx) = crossbeam_channel::unbounded();
        let (tap_tx, tap_rx) = crossbeam_channel::unbounded();
        let upstream = std::mem::replace(&mut self.events, own_rx);
        std::thread::Builder::new()
            .name("ylgs-event-tap".into())
            .spawn(move || {
                for e in upstream.iter() {
                    // A consumer that has gone (its receiver dropped) is
                    // not an error: the other still gets its copy.
                    tap_tx.send(e.clone()).ok();
                    own_tx.send(e).ok();
                }
            })?;
        Ok(tap_rx)
    }
}

/// The window's side of a replay: the replaying engine's snapshots,
/// events and a sender for the commands it takes (scheme changes,
/// acknowledgements). Play, pause, step and seek go to the live engine
/// that owns it ([`Command::Replay`]).
pub struct ReplayLink {
    /// The recording replayed.
    pub file: PathBuf,
    /// +1 each time the replay starts over (a step back, a seek back): the
    /// window clears what it kept of the previous run (the event log).
    pub generation: u64,
    snapshot: Arc<ArcSwapOption<Snapshot>>,
    commands: Sender<Command>,
    events: Receiver<Event>,
}

impl ReplayLink {
    /// The replaying engine's newest snapshot.
    pub fn latest(&self) -> Option<Arc<Snapshot>> {
        self.snapshot.load_full()
    }

    /// A sender to the replaying engine.
    pub fn sender(&self) -> Sender<Command> {
        self.commands.clone()
    }

    /// The replaying engine's events.
    pub fn events(&self) -> &Receiver<Event> {
        &self.events
    }
}

/// The engine's latest snapshot, shared read-only (see [`EngineHandle::feed`]).
#[derive(Clone)]
pub struct SnapshotFeed(Arc<ArcSwapOption<Snapshot>>);

impl SnapshotFeed {
    /// The newest snapshot, if one was published.
    pub fn latest(&self) -> Option<Arc<Snapshot>> {
        self.0.load_full()
    }
}

impl Drop for EngineHandle {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        // The engine may have stopped already (the flag stops it otherwise).
        self.commands.send(Command::Stop).ok();
        if let Some(t) = self.thread.take()
            && t.join().is_err()
        {
            tracing::warn!("the engine thread panicked");
        }
    }
}

/// Opens the station a file describes and starts the engine on it with
/// the calibrations in `calib_dir` and the YLGS scheme (the window's
/// entry point: the UI never opens devices itself).
pub fn launch(
    config: StationConfig,
    calib_dir: PathBuf,
    repaint: Box<dyn Fn() + Send>,
) -> Result<EngineHandle, EngineError> {
    launch_recorded(config, calib_dir, repaint, None)
}

/// [`launch`], the session recorded by `recorder` when given.
pub fn launch_recorded(
    config: StationConfig,
    calib_dir: PathBuf,
    repaint: Box<dyn Fn() + Send>,
    recorder: Option<crate::record::Recorder>,
) -> Result<EngineHandle, EngineError> {
    let opened = crate::station::open(config.clone())?;
    let sim = opened
        .control
        .map(|control| SimTechnician { control, config });
    start_in(opened.station, sim, calib_dir, repaint, recorder)
}

/// Starts the engine on a station with the calibrations in force in
/// `calib/` (the station file's nominal values where none) and the
/// default scheme.
pub fn start(
    station: Station,
    sim_technician: Option<SimTechnician>,
    repaint: Box<dyn Fn() + Send>,
) -> Result<EngineHandle, EngineError> {
    start_in(
        station,
        sim_technician,
        PathBuf::from("calib"),
        repaint,
        None,
    )
}

fn start_in(
    station: Station,
    sim_technician: Option<SimTechnician>,
    calib_dir: PathBuf,
    repaint: Box<dyn Fn() + Send>,
    recorder: Option<crate::record::Recorder>,
) -> Result<EngineHandle, EngineError> {
    let cal = CalibrationSet::load(&calib_dir, &station.config);
    let mut layout = station.config.plate.layout.build();
    layout.source = Some(layout.identity());
    let pipeline = Pipeline::new(&station.config, cal)?;
    start_with(
        station,
        EngineSetup {
            pipeline,
            scheme: Scheme::Ylgs,
            layout: Some(layout),
            journal: None,
            calib_dir,
            sim_technician,
            record: RecordContext::default(),
            recorder,
            command_source: None,
            replay: None,
        },
        repaint,
    )
}

/// Starts the engine thread. `repaint` is called after each snapshot.
pub fn start_with(
    station: Station,
    setup: EngineSetup,
    repaint: Box<dyn Fn() + Send>,
) -> Result<EngineHandle, EngineError> {
    let snapshot = Arc::new(ArcSwapOption::empty());
    let replay = Arc::new(ArcSwapOption::empty());
    let (tx, rx) = crossbeam_channel::unbounded();
    let (etx, erx) = crossbeam_channel::unbounded();
    let stop = Arc::new(AtomicBool::new(false));
    let (s2, stop2, link) = (snapshot.clone(), stop.clone(), replay.clone());
    let name = if setup.command_source.is_some() {
        "ylgs-replay-engine"
    } else {
        "ylgs-engine"
    };
    let thread = std::thread::Builder::new()
        .name(name.into())
        .spawn(move || {
            let mut engine = core::Engine::new(station, setup, etx);
            engine.window_replay = replay::WindowReplay::new(link);
            engine.run(&s2, &rx, &stop2, &*repaint);
        })?;
    Ok(EngineHandle {
        snapshot,
        replay,
        commands: tx,
        events: erx,
        stop,
        thread: Some(thread),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_recorded_command_reads_back_as_itself_or_not_at_all() {
        let replayed = [
            Command::AimAtPixel {
                pixel: Point2::new(640.25, 360.5),
                depth_mm: 1200.125,
            },
            Command::AimCodes(GalvoCodes { x: 31000, y: 65535 }),
            Command::SelectScheme(Scheme::YlgsPaperFormula),
            Command::AcknowledgeAlarms,
        ];
        for c in replayed {
            let v = c.recorded();
            assert_eq!(v["replayed"], true, "{v}");
            assert_eq!(Command::from_recorded(&v), Some(c), "{v}");
        }
        for c in [
            Command::Continue,
            Command::DiscardCalibration,
            Command::Verify(verify::VerifyPlan::default()),
            Command::Stop,
        ] {
            let v = c.recorded();
            assert_eq!(v["replayed"], false, "{v}");
            assert_eq!(Command::from_recorded(&v), None, "{v}");
        }
        let bad = serde_json::json!({"command": "aim_codes", "codes": [70000, 1]});
        assert_eq!(Command::from_recorded(&bad), None);
    }
}
