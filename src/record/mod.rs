//! Recordings: the session on disk as MCAP (docs/protocols/recording.md).
//!
//! A bounded recorder thread (`ylgs-recorder`) writes what the engine
//! thread hands it — every device call's outcome (the camera link's own
//! JPEG bytes as `foxglove.CompressedImage`, range readings, galvo
//! commands and states), the engine's estimates, detections and events —
//! into zstd-compressed chunks, with the station file, the calibrations and
//! the layout attached. A full queue drops the message and counts it; the
//! engine never waits for the disk. [`replay`] plays a recording back
//! through replay devices that implement the device traits.
//!
//! In the layers it sits between `engine` (which feeds it) and `station`
//! (whose devices it wraps); it knows nothing of the engine's types.

pub mod clips;
mod part;
pub mod play;
pub mod proto;
pub mod replay;
pub mod session;
pub mod tape;
mod writer;

use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, AtomicUsize, Ordering};
use std::sync::mpsc::{Receiver, SyncSender, TrySendError};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;

use serde::Serialize;

use crate::frame::{Frame, Image};
use crate::station::Station;

/// Messages waiting for the recorder thread at most.
const QUEUE: usize = 512;
/// Frames waiting for the recorder thread at most (a raw frame is megabytes).
const QUEUED_FRAMES: usize = 16;

/// A recording could not be written or read.
#[derive(Debug, thiserror::Error)]
pub enum RecordError {
    /// A file could not be created, written or read.
    #[error("recording {path}")]
    Io {
        /// The file.
        path: PathBuf,
        /// What the OS said.
        source: std::io::Error,
    },
    /// The MCAP library refused a record.
    #[error("recording {path}: {message}")]
    Mcap {
        /// The file.
        path: PathBuf,
        /// What the library said.
        message: String,
    },
    /// The file is not a recording this station can replay.
    #[error("recording {path}: {message}")]
    Invalid {
        /// The file.
        path: PathBuf,
        /// What is wrong, in one sentence.
        message: String,
    },
    /// The recorder thread could not start, or it stopped.
    #[error("the recorder thread: {0}")]
    Thread(String),
}

/// The channels of a recording.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Topic {
    /// `/camera/image`: `foxglove.CompressedImage` (protobuf).
    Image,
    /// `/camera/status`: camera calls other than a frame (JSON).
    CameraStatus,
    /// `/rangefinder`: every rangefinder call (JSON).
    Rangefinder,
    /// `/galvo`: every galvo command and state read (JSON).
    Galvo,
    /// `/engine/estimate`: the tip in force after each frame (JSON).
    Estimate,
    /// `/detections`: stickers, tags and the laser spot of each frame (JSON).
    Detections,
    /// `/events`: the engine's events, as `ylgs run --json` prints them.
    Events,
    /// `/commands`: the commands the engine handled (aims, scheme changes,
    /// acknowledgements, …), before the frame they preceded.
    Commands,
}

impl Topic {
    /// Every channel, in channel-id order.
    pub const ALL: [Topic; 8] = [
        Topic::Image,
        Topic::CameraStatus,
        Topic::Rangefinder,
        Topic::Galvo,
        Topic::Estimate,
        Topic::Detections,
        Topic::Events,
        Topic::Commands,
    ];

    /// The channel's topic.
    pub fn name(self) -> &'static str {
        match self {
            Topic::Image => "/camera/image",
            Topic::CameraStatus => "/camera/status",
            Topic::Rangefinder => "/rangefinder",
            Topic::Galvo => "/galvo",
            Topic::Estimate => "/engine/estimate",
            Topic::Detections => "/detections",
            Topic::Events => "/events",
            Topic::Commands => "/commands",
        }
    }

    /// The topic's channel, by name.
    pub fn from_name(name: &str) -> Option<Topic> {
        Self::ALL.into_iter().find(|t| t.name() == name)
    }

    fn index(self) -> usize {
        Self::ALL.iter().position(|t| *t == self).unwrap_or(0)
    }
}

/// A file attached to the recording (station file, calibrations, layout).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Attachment {
    /// Its name in the recording (`station.toml`, `calib/galvo.toml`, `layout.csv`).
    pub name: String,
    /// Its media type.
    pub media_type: String,
    /// Its bytes.
    pub data: Vec<u8>,
}

/// What to record and where.
#[derive(Debug, Clone)]
pub struct RecordOptions {
    /// The first part's file (`run.mcap`; later parts `run-001.mcap`, …);
    /// none when only weld clips are kept.
    pub path: Option<PathBuf>,
    /// Start a new part once a part's file reaches this many bytes.
    pub max_bytes: Option<u64>,
    /// Start a new part after this much station time, ns.
    pub split_ns: Option<u64>,
    /// Files attached to every part.
    pub attachments: Vec<Attachment>,
    /// Facts written into every part's `ylgs.session` metadata record
    /// (station, layout identity, job, …).
    pub session: Vec<(String, String)>,
    /// Keep a clip of each weld (`--weld-clips`).
    pub clips: Option<clips::ClipOptions>,
}

/// How a recording goes, for the status bar and the run's summary.
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct RecordingStatus {
    /// The part being written.
    pub file: String,
    /// Parts started (1 before any rotation).
    pub parts: u64,
    /// Messages written.
    pub messages: u64,
    /// Messages dropped because the recorder fell behind (or stopped).
    pub drops: u64,
    /// Bytes written to finished parts and the open part so far.
    pub bytes: u64,
    /// Why the recorder stopped, if it failed.
    pub error: Option<String>,
    /// Weld clips written, when clips are kept (`--weld-clips`).
    pub clips: Option<u64>,
}

/// Counters shared by the engine's side and the recorder thread.
#[derive(Debug, Default)]
struct Shared {
    drops: AtomicU64,
    messages: AtomicU64,
    bytes: AtomicU64,
    parts: AtomicU64,
    queued_frames: AtomicUsize,
    clock_ns: AtomicU64,
    clips: AtomicU64,
    clips_on: std::sync::atomic::AtomicBool,
    file: Mutex<String>,
    error: Mutex<Option<String>>,
}

/// One message for the recorder thread.
enum Message {
    Frame {
        t_ns: u64,
        seq: u64,
        jpeg: Option<Arc<[u8]>>,
        raw: Arc<Image>,
    },
    Json {
        topic: Topic,
        t_ns: u64,
        data: Vec<u8>,
    },
    /// The devices' facts, written once per part as metadata.
    Devices(tape::DeviceFacts),
    /// Cut a weld's clip once its seconds have come.
    Clip(clips::ClipRequest),
    /// Cut every clip asked for now, with what came (the station stops).
    FlushClips,
}

/// The engine's side of a recording: cheap to clone, never blocks.
#[derive(Clone)]
pub struct Recorder {
    tx: SyncSender<Message>,
    shared: Arc<Shared>,
    /// The clips written, when weld clips are kept.
    clips: Option<crossbeam_channel::Receiver<clips::ClipDone>>,
}

impl std::fmt::Debug for Recorder {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Recorder")
            .field("status", &self.status())
            .finish()
    }
}

impl Recorder {
    fn send(&self, m: Message) -> bool {
        match self.tx.try_send(m) {
            Ok(()) => true,
            Err(TrySendError::Full(_) | TrySendError::Disconnected(_)) => {
                self.shared.drops.fetch_add(1, Ordering::Relaxed);
                false
            }
        }
    }

    /// Records a camera frame (its link's JPEG bytes when it has them);
    /// its time becomes the station clock of the messages that follow.
    pub fn frame(&self, f: &Frame) {
        let t_ns = tape::ns(f.timestamp);
        self.shared.clock_ns.store(t_ns, Ordering::Relaxed);
        if self.shared.queued_frames.load(Ordering::Relaxed) >= QUEUED_FRAMES {
            self.shared.drops.fetch_add(1, Ordering::Relaxed);
            return;
        }
        self.shared.queued_frames.fetch_add(1, Ordering::Relaxed);
        let sent = self.send(Message::Frame {
            t_ns,
            seq: f.seq,
            jpeg: f.jpeg.clone(),
            raw: f.image.clone(),
        });
        if !sent {
            self.shared.queued_frames.fetch_sub(1, Ordering::Relaxed);
        }
    }

    /// Records a JSON message on a channel at station time `t_ns`.
    pub fn json<T: Serialize + ?Sized>(&self, topic: Topic, t_ns: u64, value: &T) {
        match serde_json::to_vec(value) {
            Ok(data) => {
                self.send(Message::Json { topic, t_ns, data });
            }
            Err(_) => {
                self.shared.drops.fetch_add(1, Ordering::Relaxed);
            }
        }
    }

    /// The station clock as the recording knows it: the newest frame's time, ns.
    pub fn clock_ns(&self) -> u64 {
        self.shared.clock_ns.load(Ordering::Relaxed)
    }

    /// Whether each weld gets a clip (`--weld-clips`).
    pub fn keeps_clips(&self) -> bool {
        self.clips.is_some()
    }

    /// Asks for a weld's clip without waiting; a full queue gives the
    /// request back (ask again on a later frame).
    pub fn request_clip(&self, r: clips::ClipRequest) -> Result<(), clips::ClipRequest> {
        match self.tx.try_send(Message::Clip(r)) {
            Ok(()) => Ok(()),
            Err(
                TrySendError::Full(Message::Clip(r)) | TrySendError::Disconnected(Message::Clip(r)),
            ) => Err(r),
            Err(_) => Ok(()),
        }
    }

    /// Every clip asked for is cut now with what came (the station stops;
    /// this waits for room in the queue).
    pub fn flush_clips(&self) {
        // A recorder that stopped has nothing to flush.
        self.tx.send(Message::FlushClips).ok();
    }

    /// The clips written (or failed) since the last call.
    pub fn clips_done(&self) -> Vec<clips::ClipDone> {
        self.clips
            .as_ref()
            .map(|rx| rx.try_iter().collect())
            .unwrap_or_default()
    }

    /// Waits up to `limit` for the next clip written.
    pub fn clip_done_within(&self, limit: std::time::Duration) -> Option<clips::ClipDone> {
        self.clips.as_ref()?.recv_timeout(limit).ok()
    }

    /// Where the recording stands.
    pub fn status(&self) -> RecordingStatus {
        status(&self.shared)
    }

    /// The station with each device wrapped so that every call's outcome
    /// is recorded (and the devices' facts written first).
    pub fn wrap(&self, station: Station) -> Station {
        let facts = tape::DeviceFacts::of(&*station.camera, &*station.galvo, &*station.rangefinder);
        self.send(Message::Devices(facts));
        Station {
            config: station.config,
            camera: Box::new(tape::RecordingCamera::new(station.camera, self.clone())),
            galvo: Box::new(tape::RecordingGalvo::new(station.galvo, self.clone())),
            rangefinder: Box::new(tape::RecordingRangefinder::new(
                station.rangefinder,
                self.clone(),
            )),
        }
    }
}

fn status(s: &Shared) -> RecordingStatus {
    RecordingStatus {
        file: s.file.lock().map(|f| f.clone()).unwrap_or_default(),
        parts: s.parts.load(Ordering::Relaxed),
        messages: s.messages.load(Ordering::Relaxed),
        drops: s.drops.load(Ordering::Relaxed),
        bytes: s.bytes.load(Ordering::Relaxed),
        error: s.error.lock().ok().and_then(|e| e.clone()),
        clips: s
            .clips_on
            .load(Ordering::Relaxed)
            .then(|| s.clips.load(Ordering::Relaxed)),
    }
}

/// The recorder thread; [`RecorderThread::finish`] waits for it to close the file.
pub struct RecorderThread {
    join: JoinHandle<Result<(), RecordError>>,
    shared: Arc<Shared>,
}

impl RecorderThread {
    /// Waits until every [`Recorder`] is gone (the engine stopped) and the
    /// last part is closed; its status then.
    pub fn finish(self) -> Result<RecordingStatus, RecordError> {
        let r = self
            .join
            .join()
            .map_err(|_| RecordError::Thread("it panicked".into()))?;
        r.map(|()| status(&self.shared))
    }

    /// [`RecorderThread::finish`], giving up after `limit` (a window that
    /// kept its engine: the file then lacks its summary, readable up to its
    /// last chunk).
    pub fn finish_within(self, limit: std::time::Duration) -> Result<RecordingStatus, RecordError> {
        let t0 = std::time::Instant::now();
        while !self.join.is_finished() {
            if t0.elapsed() > limit {
                return Err(RecordError::Thread(format!(
                    "it did not close the recording within {limit:?}"
                )));
            }
            std::thread::sleep(std::time::Duration::from_millis(20));
        }
        self.finish()
    }
}

/// Creates the first part (when a file is recorded), starts the clips'
/// writer (when clips are kept) and the recorder thread.
pub fn start(options: RecordOptions) -> Result<(Recorder, RecorderThread), RecordError> {
    let (tx, rx) = std::sync::mpsc::sync_channel(QUEUE);
    let shared = Arc::new(Shared::default());
    shared
        .clips_on
        .store(options.clips.is_some(), Ordering::Relaxed);
    let first = match &options.path {
        Some(p) => Some(part::Part::create(
            &options,
            p,
            0,
            &uuid::Uuid::new_v4().to_string(),
        )?),
        None => None,
    };
    let (clipper, clips_rx) = match &options.clips {
        Some(c) => {
            let (done_tx, done_rx) = crossbeam_channel::unbounded();
            let scheme = options
                .session
                .iter()
                .find(|(k, _)| k == "scheme")
                .and_then(|(_, v)| crate::kinds::Scheme::parse(v));
            let clipper = clips::Clipper::start(c.clone(), scheme, done_tx, shared.clone())?;
            (Some(clipper), Some(done_rx))
        }
        None => (None, None),
    };
    let s2 = shared.clone();
    let join = std::thread::Builder::new()
        .name("ylgs-recorder".into())
        .spawn(move || {
            let sink = writer::Sink::new(first, clipper, &options, &s2);
            let r = writer::run(sink, &rx);
            if let Err(e) = &r
                && let Ok(mut slot) = s2.error.lock()
            {
                *slot = Some(crate::util::chain(&e));
            }
            drain(&rx, &s2);
            r
        })
        .map_err(|e| RecordError::Thread(crate::util::chain(&e)))?;
    Ok((
        Recorder {
            tx,
            shared: shared.clone(),
            clips: clips_rx,
        },
        RecorderThread { join, shared },
    ))
}

/// After a failure: every message still coming is a drop.
fn drain(rx: &Receiver<Message>, shared: &Shared) {
    for m in rx.iter() {
        if matches!(m, Message::Frame { .. }) {
            shared.queued_frames.fetch_sub(1, Ordering::Relaxed);
        }
        shared.drops.fetch_add(1, Ordering::Relaxed);
    }
}

/// The file of part `index` of a recording whose first part is `first`
/// (`run.mcap`, `run-001.mcap`, …).
pub fn part_path(first: &Path, index: u64) -> PathBuf {
    if index == 0 {
        return first.to_path_buf();
    }
    let stem = first
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_default();
    let ext = first
        .extension()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_else(|| "mcap".into());
    first.with_file_name(format!("{stem}-{index:03}.{ext}"))
}
