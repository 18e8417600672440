//! Weld clips (`--weld-clips DIR`): the recorder thread keeps a ring of
//! the session's newest messages (a few seconds of station time), and for
//! each weld the engine names it cuts the seconds around the arc start out
//! of it into a small MCAP recording of its own — the same channels,
//! attachments and metadata as a whole recording, so `ylgs replay CLIP`
//! and the window's replay play it. The clip is written and hashed on the
//! `ylgs-clips` thread; the engine gets back its file and SHA-256 for the
//! weld's journal record.

use std::collections::{BTreeMap, VecDeque};
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::mpsc::Receiver;
use std::thread::JoinHandle;
use std::time::Duration;

use crossbeam_channel::Sender;

use super::part::{Item, Part};
use super::{Attachment, RecordError, RecordOptions, Shared, Topic, tape};
use crate::kinds::Scheme;

/// Seconds of station time the ring keeps beyond a clip's own span (the
/// engine asks for a clip about a second after the arc start, later when
/// the recorder's queue was full).
const RING_MARGIN: Duration = Duration::from_secs(6);

/// Where clips go and how long they are.
#[derive(Debug, Clone, PartialEq)]
pub struct ClipOptions {
    /// The folder the clips are written into (created if missing).
    pub dir: PathBuf,
    /// Station time kept before the arc start.
    pub before: Duration,
    /// Station time kept after the arc start.
    pub after: Duration,
}

/// What the engine asks a clip of: one weld.
#[derive(Debug, Clone, PartialEq)]
pub struct ClipRequest {
    /// The engine's token for the weld, given back with the clip.
    pub id: u64,
    /// The arc start on the station clock, ns.
    pub arc_start_ns: u64,
    /// The hole the weld was attributed to.
    pub hole: String,
    /// The layout in force (it replaces the recording's `layout.csv`
    /// attachment): its file name, SHA-256 and CSV bytes.
    pub layout: Option<ClipLayout>,
}

/// The layout in force when a weld was named.
#[derive(Debug, Clone, PartialEq)]
pub struct ClipLayout {
    /// The layout's file name (or generated name).
    pub file: String,
    /// Its identity's SHA-256.
    pub sha256: String,
    /// The layout as CSV.
    pub csv: Vec<u8>,
}

/// A clip written: its file and the SHA-256 of its bytes.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ClipFile {
    /// The clip's path.
    pub file: PathBuf,
    /// SHA-256 of the file's bytes, hex.
    pub sha256: String,
}

/// The answer to a [`ClipRequest`].
#[derive(Debug, Clone)]
pub struct ClipDone {
    /// The request's token.
    pub id: u64,
    /// The clip, or why there is none.
    pub result: Result<ClipFile, ClipError>,
}

/// Why a weld has no clip.
#[derive(Debug, Clone, thiserror::Error)]
pub enum ClipError {
    /// Writing the clip failed (the error names the file).
    #[error(transparent)]
    Write(Arc<RecordError>),
    /// The clip writer stopped before it wrote the clip.
    #[error("{}: the clip writer stopped", .path.display())]
    WriterStopped {
        /// The clip's file.
        path: PathBuf,
    },
    /// The clip did not come within the time a weld waits for it.
    #[error("the clip was not written within {} s", .within.as_secs())]
    NotWritten {
        /// How long the weld waited.
        within: Duration,
    },
}

/// What the `ylgs-clips` thread writes.
struct Job {
    request: ClipRequest,
    path: PathBuf,
    items: Vec<Item>,
    attachments: Vec<Attachment>,
    session: BTreeMap<String, String>,
    devices: Option<tape::DeviceFacts>,
}

/// The recorder thread's side of the clips: the ring, the requests
/// waiting for their last second, the writer thread.
pub(super) struct Clipper {
    options: ClipOptions,
    ring: VecDeque<Item>,
    newest_frame_ns: Option<u64>,
    /// The scheme in force at the ring's oldest message (none: the
    /// session did not say).
    scheme: Option<Scheme>,
    pending: Vec<ClipRequest>,
    jobs: Option<std::sync::mpsc::Sender<Box<Job>>>,
    thread: Option<JoinHandle<()>>,
    done: Sender<ClipDone>,
}

impl Clipper {
    /// Starts the `ylgs-clips` writer thread.
    pub(super) fn start(
        options: ClipOptions,
        scheme: Option<Scheme>,
        done: Sender<ClipDone>,
        shared: Arc<Shared>,
    ) -> Result<Self, RecordError> {
        std::fs::create_dir_all(&options.dir).map_err(|source| RecordError::Io {
            path: options.dir.clone(),
            source,
        })?;
        let (tx, rx) = std::sync::mpsc::channel::<Box<Job>>();
        let done2 = done.clone();
        let thread = std::thread::Builder::new()
            .name("ylgs-clips".into())
            .spawn(move || write_jobs(&rx, &done2, &shared))
            .map_err(|e| RecordError::Thread(crate::util::chain(&e)))?;
        Ok(Self {
            options,
            ring: VecDeque::new(),
            newest_frame_ns: None,
            scheme,
            pending: Vec::new(),
            jobs: Some(tx),
            thread: Some(thread),
            done,
        })
    }

    /// A message the recorder handled, into the ring (the oldest beyond
    /// the ring's span out); clips whose last second came are cut.
    pub(super) fn push(
        &mut self,
        item: Item,
        record: &RecordOptions,
        devices: Option<&tape::DeviceFacts>,
    ) {
        if item.topic == Topic::Image {
            self.newest_frame_ns = Some(item.t_ns);
        }
        self.ring.push_back(item);
        let span = self.options.before + self.options.after + RING_MARGIN;
        let keep_from = self
            .newest_frame_ns
            .unwrap_or(0)
            .saturating_sub(super::tape::ns(span));
        while self.ring.front().is_some_and(|i| i.t_ns < keep_from) {
            if let Some(old) = self.ring.pop_front()
                && let Some(s) = selected_scheme(&old)
            {
                self.scheme = Some(s);
            }
        }
        self.cut(false, record, devices);
    }

    /// A weld's clip, cut once a frame past its end has come.
    pub(super) fn request(
        &mut self,
        r: ClipRequest,
        record: &RecordOptions,
        devices: Option<&tape::DeviceFacts>,
    ) {
        self.pending.push(r);
        self.cut(false, record, devices);
    }

    /// Cuts the clips that are due (`all`: every one, with what came: the
    /// station stops).
    pub(super) fn cut(
        &mut self,
        all: bool,
        record: &RecordOptions,
        devices: Option<&tape::DeviceFacts>,
    ) {
        let after = super::tape::ns(self.options.after);
        let newest = self.newest_frame_ns;
        let (due, waiting): (Vec<_>, Vec<_>) = std::mem::take(&mut self.pending)
            .into_iter()
            .partition(|r| all || newest.is_some_and(|t| t > r.arc_start_ns + after));
        self.pending = waiting;
        for r in due {
            let job = Box::new(self.job(r, record, devices));
            let sent = self.jobs.as_ref().map(|tx| tx.send(job));
            if let Some(Err(e)) = sent {
                let j = e.0;
                self.done
                    .send(ClipDone {
                        id: j.request.id,
                        result: Err(ClipError::WriterStopped {
                            path: j.path.clone(),
                        }),
                    })
                    .ok();
            }
        }
    }

    /// The clip of one request: the messages from the first frame at or
    /// after `before` the arc start up to the last before the first frame
    /// past `after` it, in the order they were recorded.
    fn job(
        &self,
        r: ClipRequest,
        record: &RecordOptions,
        devices: Option<&tape::DeviceFacts>,
    ) -> Job {
        let from = r
            .arc_start_ns
            .saturating_sub(super::tape::ns(self.options.before));
        let to = r.arc_start_ns + super::tape::ns(self.options.after);
        let start = self
            .ring
            .iter()
            .position(|i| i.topic == Topic::Image && i.t_ns >= from)
            .unwrap_or(self.ring.len());
        let end = self
            .ring
            .iter()
            .skip(start)
            .position(|i| i.topic == Topic::Image && i.t_ns > to)
            .map_or(self.ring.len(), |n| start + n);
        let mut scheme = self.scheme;
        for i in self.ring.iter().take(start) {
            if let Some(s) = selected_scheme(i) {
                scheme = Some(s);
            }
        }
        let items: Vec<Item> = self
            .ring
            .iter()
            .skip(start)
            .take(end - start)
            .cloned()
            .collect();
        let mut session: BTreeMap<String, String> = record.session.iter().cloned().collect();
        let s = |x: u64| format!("{:.3}", x as f64 / 1e9);
        session.insert("scheme".into(), scheme.map_or("", Scheme::name).into());
        session.insert("clip_hole".into(), r.hole.clone());
        session.insert("clip_arc_start_s".into(), s(r.arc_start_ns));
        session.insert(
            "clip_before_s".into(),
            s(super::tape::ns(self.options.before)),
        );
        session.insert(
            "clip_after_s".into(),
            s(super::tape::ns(self.options.after)),
        );
        let mut attachments = record.attachments.clone();
        if let Some(l) = &r.layout {
            attachments.retain(|a| a.name != "layout.csv");
            attachments.push(Attachment {
                name: "layout.csv".into(),
                media_type: "text/csv".into(),
                data: l.csv.clone(),
            });
            session.insert("layout_source".into(), "file".into());
            session.insert("layout_file".into(), l.file.clone());
            session.insert("layout_sha256".into(), l.sha256.clone());
        }
        Job {
            path: clip_path(&self.options.dir, &r.hole, r.arc_start_ns),
            request: r,
            items,
            attachments,
            session,
            devices: devices.cloned(),
        }
    }

    /// Cuts every clip still waiting and waits for the writer to finish them.
    pub(super) fn finish(mut self, record: &RecordOptions, devices: Option<&tape::DeviceFacts>) {
        self.cut(true, record, devices);
        self.jobs = None;
        if let Some(t) = self.thread.take()
            && t.join().is_err()
        {
            tracing::error!("the clip writer thread panicked");
        }
    }
}

/// The scheme a recorded `select_scheme` command put in force.
fn selected_scheme(item: &Item) -> Option<Scheme> {
    if item.topic != Topic::Commands {
        return None;
    }
    let v: serde_json::Value = serde_json::from_slice(&item.data).ok()?;
    (v.get("command")?.as_str()? == "select_scheme")
        .then(|| v.get("scheme")?.as_str().and_then(Scheme::parse))
        .flatten()
}

/// `DIR/weld-<UTC time>-<hole>-<arc start>s.mcap`, the hole's id made safe
/// for a file name.
fn clip_path(dir: &Path, hole: &str, arc_start_ns: u64) -> PathBuf {
    let safe: String = hole
        .chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() || c == '-' || c == '_' {
                c
            } else {
                '_'
            }
        })
        .collect();
    let utc = humantime::format_rfc3339_millis(std::time::SystemTime::now())
        .to_string()
        .replace([':', '-', '.'], "");
    let at = arc_start_ns as f64 / 1e9;
    let base = format!("weld-{utc}-{safe}-{at:.2}s");
    let mut path = dir.join(format!("{base}.mcap"));
    let mut n = 1;
    while path.exists() {
        path = dir.join(format!("{base}-{n}.mcap"));
        n += 1;
    }
    path
}

/// The `ylgs-clips` thread: each job into its file, hashed, answered.
fn write_jobs(rx: &Receiver<Box<Job>>, done: &Sender<ClipDone>, shared: &Shared) {
    for job in rx.iter() {
        let id = job.request.id;
        let result = write_clip(&job, shared).map_err(|e| ClipError::Write(Arc::new(e)));
        if result.is_ok() {
            shared
                .clips
                .fetch_add(1, std::sync::atomic::Ordering::Relaxed);
        }
        // The engine may have stopped waiting (it journals without the clip).
        done.send(ClipDone { id, result }).ok();
    }
}

fn write_clip(job: &Job, shared: &Shared) -> Result<ClipFile, RecordError> {
    if !job.items.iter().any(|i| i.topic == Topic::Image) {
        return Err(RecordError::Invalid {
            path: job.path.clone(),
            message: "no frame of the weld's seconds was recorded (dropped, or before the start)"
                .into(),
        });
    }
    let mut session = job.session.clone();
    session.insert("recording_id".into(), uuid::Uuid::new_v4().to_string());
    session.insert("part".into(), "0".into());
    let mut part = Part::create_at(&job.path, &job.attachments, session, 0)?;
    if let Some(f) = &job.devices {
        part.devices(f)?;
    }
    for i in &job.items {
        part.write_item(i)?;
    }
    part.close(shared, false)?;
    let bytes = std::fs::read(&job.path).map_err(|source| RecordError::Io {
        path: job.path.clone(),
        source,
    })?;
    Ok(ClipFile {
        file: job.path.clone(),
        sha256: crate::util::sha256_hex(&bytes),
    })
}

#[cfg(test)]
mod tests {
    use std::time::Duration;

    use super::*;
    use crate::frame::{Frame, Image};

    /// The topics and log times of a clip's messages, in file order.
    fn messages(path: &Path) -> Vec<(String, u64)> {
        let bytes = std::fs::read(path).unwrap();
        mcap::MessageStream::new(&bytes)
            .unwrap()
            .map(|m| {
                let m = m.unwrap();
                (m.channel.topic.clone(), m.log_time)
            })
            .collect()
    }

    #[test]
    fn a_clip_holds_the_seconds_around_its_arc_start_and_hashes_to_its_sha256() {
        let dir = std::env::temp_dir().join(format!("ylgs-clips-unit-{}", std::process::id()));
        std::fs::remove_dir_all(&dir).ok();
        let (rec, thread) = super::super::start(RecordOptions {
            path: None,
            max_bytes: None,
            split_ns: None,
            attachments: Vec::new(),
            session: vec![("scheme".into(), "ylgs".into())],
            clips: Some(ClipOptions {
                dir: dir.clone(),
                before: Duration::from_millis(500),
                after: Duration::from_millis(300),
            }),
        })
        .unwrap();
        let image = Arc::new(Image::new(4, 4));
        let jpeg: Arc<[u8]> = Arc::from(&b"not a real jpeg"[..]);
        let ms = |n: u64| n * 1_000_000;
        // Frames every 100 ms from 0 to 3 s, an estimate after each.
        for k in 0..=30u64 {
            let t = Duration::from_millis(k * 100);
            rec.frame(&Frame {
                seq: k,
                timestamp: t,
                image: image.clone(),
                jpeg: Some(jpeg.clone()),
                exposed_at: None,
            });
            rec.json(Topic::Estimate, ms(k * 100), &serde_json::json!({"seq": k}));
            if k == 20 {
                let asked = rec.request_clip(ClipRequest {
                    id: 7,
                    arc_start_ns: ms(1500),
                    hole: "A/1".into(),
                    layout: None,
                });
                assert!(asked.is_ok());
            }
            // Room for the recorder thread (the queue holds 16 frames).
            std::thread::sleep(Duration::from_millis(2));
        }
        let done = rec.clip_done_within(Duration::from_secs(10)).unwrap();
        assert_eq!(done.id, 7);
        let clip = done.result.unwrap();
        assert!(clip.file.starts_with(&dir), "{}", clip.file.display());
        let name = clip
            .file
            .file_name()
            .unwrap()
            .to_string_lossy()
            .into_owned();
        assert!(name.contains("-A_1-1.50s"), "{name}");
        let bytes = std::fs::read(&clip.file).unwrap();
        assert_eq!(clip.sha256, crate::util::sha256_hex(&bytes));
        let m = messages(&clip.file);
        let frames: Vec<u64> = m
            .iter()
            .filter(|(t, _)| t == "/camera/image")
            .map(|(_, ns)| *ns)
            .collect();
        // 1.0 s to 1.8 s: 500 ms before the 1.5 s arc start, 300 ms after.
        assert_eq!(frames, (10..=18).map(|k| ms(k * 100)).collect::<Vec<_>>());
        assert_eq!(m.first().map(|(t, _)| t.as_str()), Some("/camera/image"));
        assert_eq!(m.len(), 18, "each frame with its estimate");
        drop(rec);
        let status = thread.finish().unwrap();
        assert_eq!(status.clips, Some(1));
        assert_eq!(status.file, "");
        std::fs::remove_dir_all(&dir).ok();
    }
}
