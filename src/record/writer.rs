//! The recorder thread's side: it writes each message into the current
//! MCAP part (`record::part`), feeds the weld clips' ring, and rotates
//! parts by size or station time.

use std::sync::atomic::Ordering;
use std::sync::mpsc::Receiver;

use super::part::{Item, Part, RAW_JPEG_QUALITY};
use super::{Message, RecordError, RecordOptions, Shared, Topic, clips, proto, tape};

/// The recorder thread's state: the part being written (none when only
/// clips are kept), the clips' ring, the devices' facts.
pub(super) struct Sink<'a> {
    pub part: Option<Part>,
    pub clipper: Option<clips::Clipper>,
    pub options: &'a RecordOptions,
    pub shared: &'a Shared,
    done_bytes: u64,
    facts: Option<tape::DeviceFacts>,
}

impl<'a> Sink<'a> {
    pub(super) fn new(
        part: Option<Part>,
        clipper: Option<clips::Clipper>,
        options: &'a RecordOptions,
        shared: &'a Shared,
    ) -> Self {
        Self {
            part,
            clipper,
            options,
            shared,
            done_bytes: 0,
            facts: None,
        }
    }

    /// A new part when one is due at a frame of `t_ns`.
    fn rotate(&mut self, t_ns: u64) -> Result<(), RecordError> {
        let (Some(part), Some(first)) = (self.part.take(), &self.options.path) else {
            return Ok(());
        };
        if !part.due(t_ns, self.options) {
            self.part = Some(part);
            return Ok(());
        }
        let next = part.index + 1;
        let id = part.recording_id.clone();
        self.done_bytes += part.close(self.shared, true)?;
        let mut part = Part::create(self.options, first, next, &id)?;
        if let Some(f) = &self.facts {
            part.devices(f)?;
        }
        set_file(self.shared, &part.path);
        self.shared.parts.store(next + 1, Ordering::Relaxed);
        self.part = Some(part);
        Ok(())
    }

    /// One message into the part and the clips' ring.
    fn write(
        &mut self,
        topic: Topic,
        seq: u32,
        t_ns: u64,
        data: Vec<u8>,
    ) -> Result<(), RecordError> {
        if let Some(p) = self.part.as_mut() {
            p.write(topic, seq, t_ns, &data)?;
            if topic == Topic::Image {
                p.frames += 1;
            }
        }
        if let Some(c) = self.clipper.as_mut() {
            let item = Item {
                topic,
                seq,
                t_ns,
                data: data.into(),
            };
            c.push(item, self.options, self.facts.as_ref());
        }
        Ok(())
    }

    fn frame(
        &mut self,
        t_ns: u64,
        seq: u64,
        jpeg: Option<&[u8]>,
        raw: &crate::frame::Image,
    ) -> Result<(), RecordError> {
        self.rotate(t_ns)?;
        let bytes: std::borrow::Cow<[u8]> = match jpeg {
            Some(b) => std::borrow::Cow::Borrowed(b),
            None => {
                if let Some(p) = self.part.as_mut() {
                    p.recoded_frames += 1;
                }
                match crate::vision::composite::encode_jpeg(raw, RAW_JPEG_QUALITY) {
                    Ok(b) => std::borrow::Cow::Owned(b),
                    Err(_) => {
                        self.shared.drops.fetch_add(1, Ordering::Relaxed);
                        return Ok(());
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
        self.write(Topic::Image, seq as u32, t_ns, msg)
    }

    fn handle(&mut self, m: Message) -> Result<(), RecordError> {
        match m {
            Message::Frame {
                t_ns,
                seq,
                jpeg,
                raw,
            } => {
                self.shared.queued_frames.fetch_sub(1, Ordering::Relaxed);
                self.frame(t_ns, seq, jpeg.as_deref(), &raw)?;
            }
            Message::Json { topic, t_ns, data } => self.write(topic, 0, t_ns, data)?,
            Message::Devices(f) => {
                if let Some(p) = self.part.as_mut() {
                    p.devices(&f)?;
                }
                self.facts = Some(f);
            }
            Message::Clip(r) => {
                if let Some(c) = self.clipper.as_mut() {
                    c.request(r, self.options, self.facts.as_ref());
                }
            }
            Message::FlushClips => {
                if let Some(c) = self.clipper.as_mut() {
                    c.cut(true, self.options, self.facts.as_ref());
                }
            }
        }
        Ok(())
    }

    /// The clips still waiting cut, the last part closed.
    fn close(mut self) -> Result<(), RecordError> {
        if let Some(c) = self.clipper.take() {
            c.finish(self.options, self.facts.as_ref());
        }
        if let Some(p) = self.part.take() {
            self.done_bytes += p.close(self.shared, false)?;
        }
        self.shared.bytes.store(self.done_bytes, Ordering::Relaxed);
        Ok(())
    }
}

/// The thread's loop: every message into the current part (a new part
/// when one is due) and the clips' ring; the last part closed when the
/// engine's side is gone.
pub(super) fn run(mut sink: Sink<'_>, rx: &Receiver<Message>) -> Result<(), RecordError> {
    if let Some(p) = &sink.part {
        set_file(sink.shared, &p.path);
        sink.shared.parts.store(1, Ordering::Relaxed);
    }
    for m in rx.iter() {
        if let Err(e) = sink.handle(m) {
            // The clips still get their seconds before the failure.
            if let Some(c) = sink.clipper.take() {
                c.finish(sink.options, sink.facts.as_ref());
            }
            return Err(e);
        }
        sink.shared.messages.fetch_add(1, Ordering::Relaxed);
        if let Some(p) = &sink.part
            && p.messages.is_multiple_of(64)
        {
            let open = std::fs::metadata(&p.path).map_or(0, |m| m.len());
            sink.shared
                .bytes
                .store(sink.done_bytes + open, Ordering::Relaxed);
        }
    }
    sink.close()
}

fn set_file(shared: &Shared, path: &std::path::Path) {
    if let Ok(mut f) = shared.file.lock() {
        *f = path.display().to_string();
    }
}
