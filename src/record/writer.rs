//! The recorder thread's side: MCAP parts with zstd chunks, their schemas,
//! channels, attachments and metadata records, and rotation by size or
//! station time.

use std::collections::BTreeMap;
use std::fs::File;
use std::io::BufWriter;
use std::path::PathBuf;
use std::sync::atomic::Ordering;
use std::sync::mpsc::Receiver;

use super::{Message, RecordError, RecordOptions, Shared, Topic, part_path, proto, tape};

/// Uncompressed bytes per chunk: at 30 fps about a second of a session, so
/// a file cut off loses at most that.
const CHUNK_BYTES: u64 = 1 << 20;
/// Quality of the JPEG the recorder codes when a camera gives raw pixels.
const RAW_JPEG_QUALITY: i32 = 90;

/// The JSON Schema of a JSON channel (what Foxglove and other readers show).
fn json_schema(topic: Topic) -> &'static str {
    match topic {
        Topic::Image => "",
        Topic::CameraStatus => {
            r#"{"title":"ylgs.CameraCall","type":"object","properties":{"call":{"type":"string","enum":["next_frame","set_exposure","set_gain_db"]},"error":{"type":["object","null"]}},"required":["call"]}"#
        }
        Topic::Rangefinder => {
            r#"{"title":"ylgs.RangeCall","type":"object","properties":{"call":{"type":"string","enum":["single_shot","next_reading","set_continuous","burst","cancel_burst","current_fault"]},"result":{},"error":{"type":["object","null"]}},"required":["call"]}"#
        }
        Topic::Galvo => {
            r#"{"title":"ylgs.GalvoCall","type":"object","properties":{"call":{"type":"string","enum":["command","state","latest_state","current_fault"]},"codes":{"type":"array","items":{"type":"integer"}},"result":{},"error":{"type":["object","null"]}},"required":["call"]}"#
        }
        Topic::Estimate => {
            r#"{"title":"ylgs.Estimate","type":"object","properties":{"seq":{"type":"integer"},"scheme":{"type":["string","null"]},"tip_mm":{"type":["array","null"],"items":{"type":"number"}},"tip_in_plate_mm":{"type":["array","null"],"items":{"type":"number"}},"sigma_mm":{"type":["number","null"]},"hole":{"type":["string","null"]},"arc":{"type":"boolean"},"locked":{"type":"boolean"}},"required":["seq"]}"#
        }
        Topic::Detections => {
            r#"{"title":"ylgs.Detections","type":"object","properties":{"seq":{"type":"integer"},"stickers":{"type":["array","null"]},"tags":{"type":"array"},"spot":{"type":["array","null"]},"target":{"type":["array","null"]}},"required":["seq"]}"#
        }
        Topic::Events => {
            r#"{"title":"ylgs.Event","type":"object","properties":{"event":{"type":"string"}},"required":["event"]}"#
        }
        Topic::Commands => {
            r#"{"title":"ylgs.Command","type":"object","properties":{"command":{"type":"string"},"replayed":{"type":"boolean"}},"required":["command"]}"#
        }
    }
}

/// One part being written.
pub(super) struct Part {
    writer: mcap::Writer<BufWriter<File>>,
    path: PathBuf,
    index: u64,
    recording_id: String,
    channels: [u16; 8],
    started_ns: Option<u64>,
    frames: u64,
    messages: u64,
    recoded_frames: u64,
}

fn mcap_err(path: &std::path::Path) -> impl Fn(mcap::McapError) -> RecordError + '_ {
    move |e| RecordError::Mcap {
        path: path.to_path_buf(),
        message: e.to_string(),
    }
}

impl Part {
    /// Creates part `index`: header, schemas, channels, the session's
    /// metadata and the attachments.
    pub(super) fn create(
        options: &RecordOptions,
        index: u64,
        recording_id: &str,
    ) -> Result<Self, RecordError> {
        let path = part_path(&options.path, index);
        let file = File::create(&path).map_err(|source| RecordError::Io {
            path: path.clone(),
            source,
        })?;
        let opts = mcap::WriteOptions::new()
            .compression(Some(mcap::Compression::Zstd))
            .chunk_size(Some(CHUNK_BYTES))
            .profile("")
            .library(concat!("ylgs ", env!("CARGO_PKG_VERSION")));
        let e = mcap_err(&path);
        let mut writer = mcap::Writer::with_options(BufWriter::new(file), opts).map_err(&e)?;
        let mut channels = [0u16; 8];
        for t in Topic::ALL {
            let (schema, encoding) = match t {
                Topic::Image => (
                    writer
                        .add_schema(proto::SCHEMA_NAME, "protobuf", &proto::descriptor_set())
                        .map_err(&e)?,
                    "protobuf",
                ),
                _ => {
                    let s = json_schema(t);
                    let name = s
                        .split("\"title\":\"")
                        .nth(1)
                        .and_then(|r| r.split('"').next())
                        .unwrap_or("ylgs.Json");
                    (
                        writer
                            .add_schema(name, "jsonschema", s.as_bytes())
                            .map_err(&e)?,
                        "json",
                    )
                }
            };
            channels[t.index()] = writer
                .add_channel(schema, t.name(), encoding, &BTreeMap::new())
                .map_err(&e)?;
        }
        let mut session: BTreeMap<String, String> = options.session.iter().cloned().collect();
        session.insert("recording_id".into(), recording_id.to_owned());
        session.insert("part".into(), index.to_string());
        writer
            .write_metadata(&mcap::records::Metadata {
                name: "ylgs.session".into(),
                metadata: session,
            })
            .map_err(&e)?;
        for a in &options.attachments {
            writer
                .attach(&mcap::Attachment {
                    log_time: 0,
                    create_time: 0,
                    name: a.name.clone(),
                    media_type: a.media_type.clone(),
                    data: std::borrow::Cow::Borrowed(&a.data),
                })
                .map_err(&e)?;
        }
        drop(e);
        Ok(Self {
            writer,
            path,
            index,
            recording_id: recording_id.to_owned(),
            channels,
            started_ns: None,
            frames: 0,
            messages: 0,
            recoded_frames: 0,
        })
    }

    fn write(&mut self, topic: Topic, seq: u32, t_ns: u64, data: &[u8]) -> Result<(), RecordError> {
        self.started_ns.get_or_insert(t_ns);
        self.writer
            .write_to_known_channel(
                &mcap::records::MessageHeader {
                    channel_id: self.channels[topic.index()],
                    sequence: seq,
                    log_time: t_ns,
                    publish_time: t_ns,
                },
                data,
            )
            .map_err(mcap_err(&self.path))?;
        self.messages += 1;
        Ok(())
    }

    fn devices(&mut self, facts: &tape::DeviceFacts) -> Result<(), RecordError> {
        let json = serde_json::to_string(facts).map_err(|e| RecordError::Invalid {
            path: self.path.clone(),
            message: e.to_string(),
        })?;
        self.writer
            .write_metadata(&mcap::records::Metadata {
                name: "ylgs.devices".into(),
                metadata: BTreeMap::from([("json".to_owned(), json)]),
            })
            .map_err(mcap_err(&self.path))
    }

    /// Whether a frame at `t_ns` starts the next part.
    fn due(&self, t_ns: u64, options: &RecordOptions) -> bool {
        let by_time = match (options.split_ns, self.started_ns) {
            (Some(split), Some(t0)) => t_ns.saturating_sub(t0) >= split,
            _ => false,
        };
        let by_size = options
            .max_bytes
            .is_some_and(|max| std::fs::metadata(&self.path).is_ok_and(|m| m.len() >= max));
        (by_time || by_size) && self.frames > 0
    }

    /// The closing `ylgs.recording` metadata record, then the summary.
    fn close(mut self, shared: &Shared, next: bool) -> Result<u64, RecordError> {
        let image_source = if self.recoded_frames == 0 {
            "the camera link's own JPEG bytes, not re-encoded".to_owned()
        } else {
            format!(
                "{} of {} frames JPEG-coded by the recorder at quality {RAW_JPEG_QUALITY} (the camera gave raw pixels)",
                self.recoded_frames, self.frames
            )
        };
        let meta = BTreeMap::from([
            ("recording_id".to_owned(), self.recording_id.clone()),
            ("part".to_owned(), self.index.to_string()),
            ("frames".to_owned(), self.frames.to_string()),
            ("messages".to_owned(), self.messages.to_string()),
            (
                "drops".to_owned(),
                shared.drops.load(Ordering::Relaxed).to_string(),
            ),
            ("image_source".to_owned(), image_source),
            ("next_part".to_owned(), next.to_string()),
        ]);
        let e = mcap_err(&self.path);
        self.writer
            .write_metadata(&mcap::records::Metadata {
                name: "ylgs.recording".into(),
                metadata: meta,
            })
            .map_err(&e)?;
        self.writer.finish().map_err(&e)?;
        drop(e);
        drop(self.writer);
        Ok(std::fs::metadata(&self.path).map_or(0, |m| m.len()))
    }
}

/// The thread's loop: every message into the current part, a new part when
/// one is due, the last part closed when the engine's side is gone.
pub(super) fn run(
    first: Part,
    rx: &Receiver<Message>,
    options: &RecordOptions,
    shared: &Shared,
) -> Result<(), RecordError> {
    let mut part = first;
    let mut done_bytes = 0u64;
    let mut facts: Option<tape::DeviceFacts> = None;
    set_file(shared, &part.path);
    shared.parts.store(1, Ordering::Relaxed);
    for m in rx.iter() {
        match m {
            Message::Frame {
                t_ns,
                seq,
                jpeg,
                raw,
            } => {
                shared.queued_frames.fetch_sub(1, Ordering::Relaxed);
                if part.due(t_ns, options) {
                    let next = part.index + 1;
                    let id = part.recording_id.clone();
                    done_bytes += part.close(shared, true)?;
                    part = Part::create(options, next, &id)?;
                    if let Some(f) = &facts {
                        part.devices(f)?;
                    }
                    set_file(shared, &part.path);
                    shared.parts.store(next + 1, Ordering::Relaxed);
                }
                let bytes: std::borrow::Cow<[u8]> = match &jpeg {
                    Some(b) => std::borrow::Cow::Borrowed(b),
                    None => {
                        part.recoded_frames += 1;
                        match crate::vision::composite::encode_jpeg(&raw, RAW_JPEG_QUALITY) {
                            Ok(b) => std::borrow::Cow::Owned(b),
                            Err(_) => {
                                shared.drops.fetch_add(1, Ordering::Relaxed);
                                continue;
                            }
                        }
                    }
                };
                let msg = proto::CompressedImage {
                    timestamp_ns: t_ns,
                    frame_id: "camera",
                    data: &bytes,
                    format: "jpeg",
                }
                .encode();
                part.write(Topic::Image, seq as u32, t_ns, &msg)?;
                part.frames += 1;
            }
            Message::Json { topic, t_ns, data } => part.write(topic, 0, t_ns, &data)?,
            Message::Devices(f) => {
                part.devices(&f)?;
                facts = Some(f);
            }
        }
        shared.messages.fetch_add(1, Ordering::Relaxed);
        if part.messages.is_multiple_of(64) {
            let open = std::fs::metadata(&part.path).map_or(0, |m| m.len());
            shared.bytes.store(done_bytes + open, Ordering::Relaxed);
        }
    }
    done_bytes += part.close(shared, false)?;
    shared.bytes.store(done_bytes, Ordering::Relaxed);
    Ok(())
}

fn set_file(shared: &Shared, path: &std::path::Path) {
    if let Ok(mut f) = shared.file.lock() {
        *f = path.display().to_string();
    }
}
