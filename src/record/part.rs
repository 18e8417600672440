//! One MCAP part being written: zstd chunks, the schemas and channels,
//! the attachments and metadata records, and the messages as the recorder
//! wrote them (shared by the recorder thread and the weld clips).

use std::collections::BTreeMap;
use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::Ordering;

use super::{Attachment, RecordError, RecordOptions, Shared, Topic, part_path, proto, tape};

/// One message as the recorder wrote it (an image already a
/// `foxglove.CompressedImage`).
#[derive(Debug, Clone)]
pub(super) struct Item {
    pub topic: Topic,
    pub seq: u32,
    pub t_ns: u64,
    pub data: Arc<[u8]>,
}

/// Uncompressed bytes per chunk: at 30 fps about a second of a session, so
/// a file cut off loses at most that.
const CHUNK_BYTES: u64 = 1 << 20;
/// Quality of the JPEG the recorder codes when a camera gives raw pixels.
pub(super) const RAW_JPEG_QUALITY: i32 = 90;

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

/// The schemas and channels of every topic, in [`Topic::ALL`] order.
fn add_channels(writer: &mut mcap::Writer<BufWriter<File>>) -> Result<[u16; 8], mcap::McapError> {
    let mut channels = [0u16; 8];
    for t in Topic::ALL {
        let (schema, encoding) = match t {
            Topic::Image => (
                writer.add_schema(proto::SCHEMA_NAME, "protobuf", &proto::descriptor_set())?,
                "protobuf",
            ),
            _ => {
                let s = json_schema(t);
                let name = s
                    .split("\"title\":\"")
                    .nth(1)
                    .and_then(|r| r.split('"').next())
                    .unwrap_or("ylgs.Json");
                (writer.add_schema(name, "jsonschema", s.as_bytes())?, "json")
            }
        };
        channels[t.index()] = writer.add_channel(schema, t.name(), encoding, &BTreeMap::new())?;
    }
    Ok(channels)
}

/// One part being written.
pub(super) struct Part {
    pub(super) writer: mcap::Writer<BufWriter<File>>,
    pub(super) path: PathBuf,
    pub(super) index: u64,
    pub(super) recording_id: String,
    pub(super) channels: [u16; 8],
    pub(super) started_ns: Option<u64>,
    pub(super) frames: u64,
    pub(super) messages: u64,
    pub(super) recoded_frames: u64,
}

fn mcap_err(path: &std::path::Path) -> impl Fn(mcap::McapError) -> RecordError + '_ {
    move |e| RecordError::Mcap {
        path: path.to_path_buf(),
        message: crate::util::chain(&e),
    }
}

impl Part {
    /// Creates part `index` of a recording: header, schemas, channels,
    /// the session's metadata and the attachments.
    pub(super) fn create(
        options: &RecordOptions,
        first: &Path,
        index: u64,
        recording_id: &str,
    ) -> Result<Self, RecordError> {
        let mut session: BTreeMap<String, String> = options.session.iter().cloned().collect();
        session.insert("recording_id".into(), recording_id.to_owned());
        session.insert("part".into(), index.to_string());
        Self::create_at(
            &part_path(first, index),
            &options.attachments,
            session,
            index,
        )
    }

    /// Creates an MCAP file at `path` with the recording's schemas and
    /// channels, the `ylgs.session` record `session` and the attachments.
    pub(super) fn create_at(
        path: &Path,
        attachments: &[Attachment],
        session: BTreeMap<String, String>,
        index: u64,
    ) -> Result<Self, RecordError> {
        let path = path.to_path_buf();
        let recording_id = session.get("recording_id").cloned().unwrap_or_default();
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
        let channels = add_channels(&mut writer).map_err(&e)?;
        writer
            .write_metadata(&mcap::records::Metadata {
                name: "ylgs.session".into(),
                metadata: session,
            })
            .map_err(&e)?;
        for a in attachments {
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
            recording_id,
            channels,
            started_ns: None,
            frames: 0,
            messages: 0,
            recoded_frames: 0,
        })
    }

    /// A message as the recorder wrote it (a clip's).
    pub(super) fn write_item(&mut self, i: &Item) -> Result<(), RecordError> {
        self.write(i.topic, i.seq, i.t_ns, &i.data)?;
        if i.topic == Topic::Image {
            self.frames += 1;
        }
        Ok(())
    }

    pub(super) fn write(
        &mut self,
        topic: Topic,
        seq: u32,
        t_ns: u64,
        data: &[u8],
    ) -> Result<(), RecordError> {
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

    pub(super) fn devices(&mut self, facts: &tape::DeviceFacts) -> Result<(), RecordError> {
        let json = serde_json::to_string(facts).map_err(|e| RecordError::Invalid {
            path: self.path.clone(),
            message: crate::util::chain(&e),
        })?;
        self.writer
            .write_metadata(&mcap::records::Metadata {
                name: "ylgs.devices".into(),
                metadata: BTreeMap::from([("json".to_owned(), json)]),
            })
            .map_err(mcap_err(&self.path))
    }

    /// Whether a frame at `t_ns` starts the next part.
    pub(super) fn due(&self, t_ns: u64, options: &RecordOptions) -> bool {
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
    pub(super) fn close(mut self, shared: &Shared, next: bool) -> Result<u64, RecordError> {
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
