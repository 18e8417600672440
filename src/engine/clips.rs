//! Weld clips on the engine's side (`--weld-clips`): a named weld waits
//! for its clip — the recorder cuts the seconds around the arc start out
//! of its ring once they have passed — and is journaled with the clip's
//! file and SHA-256. With the default 1 s after the arc start the clip's
//! seconds have passed when the weld is named, so a weld waits only for
//! the clip's writing; a clip that does not come within [`CLIP_WAIT`] is
//! noted in the record, which is journaled without it.

use std::collections::BTreeMap;
use std::time::{Duration, Instant};

use super::core::Engine;
use super::welds::NamedWeld;
use crate::layout::journal::ClipRef;
use crate::record::clips::{ClipDone, ClipLayout, ClipRequest};

/// How long a weld waits for its clip (wall clock) before it is journaled
/// without one.
const CLIP_WAIT: Duration = Duration::from_secs(10);

/// A weld waiting for its clip.
pub(super) struct ClipWait {
    id: u64,
    weld: NamedWeld,
    /// The request, until the recorder's queue took it.
    request: Option<ClipRequest>,
    asked: Instant,
}

/// The welds waiting for clips, in the order they were named, and the
/// answers come so far.
#[derive(Default)]
pub(super) struct ClipWaits {
    waits: Vec<ClipWait>,
    answers: BTreeMap<u64, Result<ClipRef, String>>,
    next_id: u64,
}

impl Engine {
    /// Asks the recorder for a named weld's clip; the weld waits for it.
    pub(super) fn ask_clip(&mut self, weld: NamedWeld) {
        let id = self.clips.next_id;
        self.clips.next_id += 1;
        let layout = self.holes.as_ref().map(|b| {
            let identity = b.layout.identity();
            ClipLayout {
                file: identity.file,
                sha256: identity.sha256,
                csv: crate::layout::csv_io::layout_csv(&b.layout).unwrap_or_default(),
            }
        });
        let request = ClipRequest {
            id,
            arc_start_ns: crate::record::tape::ns(weld.at),
            hole: weld.hole.id.clone(),
            layout,
        };
        self.clips.waits.push(ClipWait {
            id,
            weld,
            request: Some(request),
            asked: Instant::now(),
        });
        self.poll_clips();
    }

    /// Sends the requests the queue had no room for, takes the clips
    /// written, and records the welds whose clip came (or waited too long),
    /// in the order they were named.
    pub(super) fn poll_clips(&mut self) {
        let Some(rec) = self.recorder.clone() else {
            return;
        };
        for w in &mut self.clips.waits {
            if let Some(r) = w.request.take()
                && let Err(back) = rec.request_clip(r)
            {
                w.request = Some(back);
            }
        }
        self.take_answers(rec.clips_done());
        while let Some(w) = self.clips.waits.first() {
            let id = w.id;
            let answer = match self.clips.answers.remove(&id) {
                Some(a) => a,
                None if w.asked.elapsed() > CLIP_WAIT => Err(format!(
                    "the clip was not written within {} s",
                    CLIP_WAIT.as_secs()
                )),
                None => break,
            };
            let w = self.clips.waits.remove(0);
            if let Err(why) = &answer {
                tracing::warn!("weld clip of hole {}: {why}", w.weld.hole.id);
            }
            self.record_weld(w.weld, Some(answer));
        }
    }

    fn take_answers(&mut self, done: Vec<ClipDone>) {
        for d in done {
            let answer = d.result.map(|c| ClipRef {
                file: c.file.display().to_string(),
                sha256: c.sha256,
            });
            self.clips.answers.insert(d.id, answer);
        }
    }

    /// The station stops: every clip asked for is cut with what came, and
    /// each waiting weld is recorded with its clip (or without, after
    /// [`CLIP_WAIT`]).
    pub(super) fn finish_clips(&mut self) {
        let Some(rec) = self.recorder.clone().filter(|r| r.keeps_clips()) else {
            return;
        };
        let deadline = Instant::now() + CLIP_WAIT;
        while self.clips.waits.iter().any(|w| w.request.is_some()) && Instant::now() < deadline {
            self.poll_clips();
            std::thread::sleep(Duration::from_millis(5));
        }
        rec.flush_clips();
        while !self.clips.waits.is_empty() {
            let left = deadline.saturating_duration_since(Instant::now());
            match rec.clip_done_within(left) {
                Some(d) => self.take_answers(vec![d]),
                None => {
                    for w in &mut self.clips.waits {
                        w.asked = Instant::now() - CLIP_WAIT - Duration::from_millis(1);
                    }
                }
            }
            self.poll_clips();
        }
    }
}
