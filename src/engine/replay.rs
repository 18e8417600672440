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

use arc_swap::ArcSwapOption;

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

/// Why a replay could not start (each names the recording or says what
/// in it is wrong).
#[derive(Debug, thiserror::Error)]
enum ReplayError {
    /// The file does not exist.
    #[error("recording {}: no such file (expected an .mcap recording)", .0.display())]
    NoFile(PathBuf),
    /// The recording cannot be read.
    #[error(transparent)]
    Recording(#[from] crate::record::RecordError),
    /// The recorded station's pipeline cannot be set up.
    #[error(transparent)]
    Pipeline(#[from] super::pipeline::PipelineError),
    /// The replaying engine could not start.
    #[error(transparent)]
    Engine(#[from] super::EngineError),
}

/// Starts an engine on a recording's replay devices, its camera obeying
/// `feed`.
fn start_replay(file: &Path, feed: &PlayFeed) -> Result<EngineHandle, ReplayError> {
    if !file.is_file() {
        return Err(ReplayError::NoFile(file.to_path_buf()));
    }
    let session = ReplaySession::open(file)?;
    let cal = CalibrationSet::load(&session.calib_dir, &session.config);
    ReplaySession::remove_calibrations(&session.calib_dir);
    let pipeline = Pipeline::new(&session.config, cal)?;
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
    .map_err(ReplayError::from)
}

/// The window's replay, as the live engine owns it: the link the window
/// reads, the replaying engine, and how many replays were started. Each
/// call returns the events it makes, for the engine to send.
pub(super) struct WindowReplay {
    /// Where the window finds the replay.
    pub link: Arc<ArcSwapOption<ReplayLink>>,
    run: Option<ReplayRun>,
    /// Replays started (each step back starts one).
    generation: u64,
}

impl WindowReplay {
    /// No replay yet; the window reads it through `link`.
    pub(super) fn new(link: Arc<ArcSwapOption<ReplayLink>>) -> Self {
        Self {
            link,
            run: None,
            generation: 0,
        }
    }

    /// Opens a replay for the window (a running one stops first): paused
    /// on its first frame, or run fast to frame `to`.
    pub(super) fn open(
        &mut self,
        file: &Path,
        to: Option<u64>,
        playing: bool,
        speed: f64,
    ) -> Option<Event> {
        let restart = self.run.is_some();
        self.run = None;
        self.link.store(None);
        let feed = PlayFeed::new(file, playing, speed, Some(to.unwrap_or(1)));
        let handle = match start_replay(file, &feed) {
            Ok(h) => h,
            Err(e) => {
                return Some(Event::ReplayFailed {
                    file: file.display().to_string(),
                    reason: crate::util::chain(&e),
                });
            }
        };
        if let Err(e) = crate::record::replay::scan_in_background(&feed) {
            tracing::warn!("{e}", e = crate::util::Chain(&e));
        }
        self.generation += 1;
        self.link.store(Some(Arc::new(ReplayLink {
            file: file.to_path_buf(),
            generation: self.generation,
            snapshot: handle.snapshot.clone(),
            commands: handle.sender(),
            events: handle.events().clone(),
        })));
        self.run = Some(ReplayRun {
            _engine: handle,
            feed,
            generation: self.generation,
        });
        (!restart).then(|| Event::ReplayOpened {
            file: file.display().to_string(),
        })
    }

    /// Stops the window's replay; the window shows the live station.
    pub(super) fn leave(&mut self) -> Option<Event> {
        self.link.store(None);
        let run = self.run.take()?;
        let file = run.feed.file().display().to_string();
        drop(run);
        Some(Event::ReplayClosed { file })
    }

    /// Play, pause, speed, a frame forward, or a step or seek (back:
    /// replayed from the start to that frame).
    pub(super) fn control(&mut self, c: ReplayControl, notes: &mut Vec<String>) -> Option<Event> {
        let Some(run) = &self.run else {
            notes.push("no recording is being replayed".into());
            return None;
        };
        let feed = &run.feed;
        let now = feed.frame();
        let back_to = |n: u64| (n < now).then_some(n.max(1));
        match c {
            ReplayControl::Play => feed.set_playing(true),
            ReplayControl::Pause => feed.set_playing(false),
            ReplayControl::Speed(s) => feed.set_speed(s),
            ReplayControl::Step => feed.step(),
            ReplayControl::StepBack => return self.restart_at(now.saturating_sub(1), false),
            ReplayControl::Seek(n) => match back_to(n) {
                Some(n) => {
                    let playing = feed.playing();
                    return self.restart_at(n, playing);
                }
                None => feed.run_to(n),
            },
        }
        None
    }

    fn restart_at(&mut self, to: u64, playing: bool) -> Option<Event> {
        let run = self.run.as_ref()?;
        let file: PathBuf = run.feed.file().to_path_buf();
        let speed = run.feed.speed();
        tracing::debug!("replay {} from its start to frame {to}", run.generation);
        self.open(&file, Some(to.max(1)), playing, speed)
    }
}
