//! The window's replay, owned by the live engine: [`Command::OpenReplay`]
//! opens a recording's replay devices and runs a second engine on them
//! (the unchanged engine, as `ylgs replay` runs it) beside the live
//! station, which goes on working (its welds journaled, the plant link fed).
//! The window shows the replaying engine's snapshots through the
//! [`ReplayLink`]; play, pause, speed and a frame forward go to its camera's
//! play control, and a step or seek back replays from the start, fast, to
//! the frame wanted (the engine's state at a frame is what the frames before
//! made it: there are no keyframes).

use std::path::{Path, PathBuf};
use std::sync::Arc;

use super::core::Engine;
use super::pipeline::{Pipeline, Scheme};
use super::{Command, EngineHandle, EngineSetup, Event, ReplayControl, ReplayLink, start_with};
use crate::calibration::set::CalibrationSet;
use crate::record::play::PlayFeed;
use crate::record::replay::Tape;
use crate::record::session::ReplaySession;

/// A replay the live engine runs for the window.
pub(super) struct ReplayRun {
    /// The replaying engine, held: dropping it stops the engine.
    _engine: EngineHandle,
    feed: PlayFeed,
    generation: u64,
}

/// Starts an engine on a recording's replay devices, its camera obeying
/// `feed`.
fn start_replay(file: &Path, feed: &PlayFeed) -> Result<EngineHandle, String> {
    let session = ReplaySession::open(file).map_err(|e| e.to_string())?;
    let cal = CalibrationSet::load(&session.calib_dir, &session.config);
    ReplaySession::remove_calibrations(&session.calib_dir);
    let pipeline = Pipeline::new(&session.config, cal).map_err(|e| e.to_string())?;
    let scheme = session
        .scheme
        .as_deref()
        .and_then(|n| Scheme::ALL.into_iter().find(|s| s.name() == n))
        .unwrap_or(Scheme::Ylgs);
    let tape = Tape::new(session.source);
    let (camera, galvo, rangefinder) =
        tape.devices_with(&session.header.devices, false, Some(feed.clone()));
    let station = crate::station::Station {
        config: session.config,
        camera: Box::new(camera),
        galvo: Box::new(galvo),
        rangefinder: Box::new(rangefinder),
    };
    let recorded = tape.clone();
    start_with(
        station,
        EngineSetup {
            pipeline,
            scheme,
            layout: Some(session.layout),
            journal: None,
            calib_dir: session.calib_dir,
            sim_technician: None,
            record: crate::layout::journal::RecordContext {
                job: session.header.session.get("job").cloned(),
                operator: session.header.session.get("operator").cloned(),
                recording: Some(file.display().to_string()),
            },
            recorder: None,
            command_source: Some(Box::new(move || {
                recorded
                    .commands_before_next_frame()
                    .iter()
                    .filter_map(|b| serde_json::from_slice(b).ok())
                    .filter_map(|v| Command::from_recorded(&v))
                    .collect()
            })),
            replay: Some(feed.clone()),
        },
        Box::new(|| {}),
    )
    .map_err(|e| e.to_string())
}

impl Engine {
    /// Opens a replay for the window (a running one stops first): paused
    /// on its first frame, or run fast to frame `to`.
    pub(super) fn open_replay(&mut self, file: &Path, to: Option<u64>, playing: bool, speed: f64) {
        let restart = self.replay_run.is_some();
        self.replay_run = None;
        self.replay_link.store(None);
        let feed = PlayFeed::new(file, playing, speed, Some(to.unwrap_or(1)));
        let started = if file.is_file() {
            start_replay(file, &feed)
        } else {
            Err(format!(
                "recording {}: no such file (expected an .mcap recording)",
                file.display()
            ))
        };
        let handle = match started {
            Ok(h) => h,
            Err(reason) => {
                self.emit(Event::ReplayFailed {
                    file: file.display().to_string(),
                    reason,
                });
                return;
            }
        };
        if let Err(e) = feed.scan_in_background() {
            tracing::warn!("{e}");
        }
        self.replay_generation += 1;
        self.replay_link.store(Some(Arc::new(ReplayLink {
            file: file.to_path_buf(),
            generation: self.replay_generation,
            snapshot: handle.snapshot.clone(),
            commands: handle.sender(),
            events: handle.events().clone(),
        })));
        self.replay_run = Some(ReplayRun {
            _engine: handle,
            feed,
            generation: self.replay_generation,
        });
        if !restart {
            self.emit(Event::ReplayOpened {
                file: file.display().to_string(),
            });
        }
    }

    /// Stops the window's replay; the window shows the live station.
    pub(super) fn leave_replay(&mut self) {
        self.replay_link.store(None);
        if let Some(run) = self.replay_run.take() {
            let file = run.feed.file().display().to_string();
            drop(run);
            self.emit(Event::ReplayClosed { file });
        }
    }

    /// Play, pause, speed, a frame forward, or a step or seek (back:
    /// replayed from the start to that frame).
    pub(super) fn control_replay(&mut self, c: ReplayControl, notes: &mut Vec<String>) {
        let Some(run) = &self.replay_run else {
            notes.push("no recording is being replayed".into());
            return;
        };
        let feed = &run.feed;
        let now = feed.frame();
        let back_to = |n: u64| (n < now).then_some(n.max(1));
        match c {
            ReplayControl::Play => feed.set_playing(true),
            ReplayControl::Pause => feed.set_playing(false),
            ReplayControl::Speed(s) => feed.set_speed(s),
            ReplayControl::Step => feed.step(),
            ReplayControl::StepBack => self.replay_from_start(now.saturating_sub(1), false),
            ReplayControl::Seek(n) => match back_to(n) {
                Some(n) => {
                    let playing = feed.playing();
                    self.replay_from_start(n, playing);
                }
                None => feed.run_to(n),
            },
        }
    }

    fn replay_from_start(&mut self, to: u64, playing: bool) {
        let Some(run) = &self.replay_run else { return };
        let file: PathBuf = run.feed.file().to_path_buf();
        let speed = run.feed.speed();
        tracing::debug!("replay {} from its start to frame {to}", run.generation);
        self.open_replay(&file, Some(to.max(1)), playing, speed);
    }
}
