//! Weld clips on the engine's side (`--weld-clips`): a named weld waits
//! for its clip — the recorder cuts the seconds around the arc start out
//! of its ring once they have passed — and is journaled with the clip's
//! file and SHA-256. With the default 1 s after the arc start the clip's
//! seconds have passed when the weld is named, so a weld waits only for
//! the clip's writing; a clip that does not come within [`CLIP_WAIT`] is
//! noted in the record, which is journaled without it.

use std::collections::BTreeMap;
use std::time::{Duration, Instant};

use super::welds::NamedWeld;
use crate::layout::journal::ClipRef;
use crate::record::Recorder;
use crate::record::clips::{ClipDone, ClipError, ClipLayout, ClipRequest};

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
    answers: BTreeMap<u64, Result<ClipRef, ClipError>>,
    next_id: u64,
}

/// A weld whose clip came (or will not come), ready to be recorded.
pub(super) type ClipAnswered = (NamedWeld, Result<ClipRef, ClipError>);

impl ClipWaits {
    /// Asks the recorder for a named weld's clip (the layout in force
    /// travels with it); the weld waits for it. Returns the welds now
    /// ready to record, in the order they were named.
    pub(super) fn ask(
        &mut self,
        weld: NamedWeld,
        layout: Option<ClipLayout>,
        rec: &Recorder,
    ) -> Vec<ClipAnswered> {
        let id = self.next_id;
        self.next_id += 1;
        let request = ClipRequest {
            id,
            arc_start_ns: crate::record::tape::ns(weld.at),
            hole: weld.hole.id.clone(),
            layout,
        };
        self.waits.push(ClipWait {
            id,
            weld,
            request: Some(request),
            asked: Instant::now(),
        });
        self.poll(rec)
    }

    /// Sends the requests the queue had no room for, takes the clips
    /// written, and returns the welds whose clip came (or waited too
    /// long), in the order they were named.
    pub(super) fn poll(&mut self, rec: &Recorder) -> Vec<ClipAnswered> {
        for w in &mut self.waits {
            if let Some(r) = w.request.take()
                && let Err(back) = rec.request_clip(r)
            {
                w.request = Some(back);
            }
        }
        self.take_answers(rec.clips_done());
        let mut ready = Vec::new();
        while let Some(w) = self.waits.first() {
            let id = w.id;
            let answer = match self.answers.remove(&id) {
                Some(a) => a,
                None if w.asked.elapsed() > CLIP_WAIT => {
                    Err(ClipError::NotWritten { within: CLIP_WAIT })
                }
                None => break,
            };
            let w = self.waits.remove(0);
            if let Err(why) = &answer {
                tracing::warn!(
                    "weld clip of hole {}: {why}",
                    w.weld.hole.id,
                    why = crate::util::Chain(&why)
                );
            }
            ready.push((w.weld, answer));
        }
        ready
    }

    fn take_answers(&mut self, done: Vec<ClipDone>) {
        for d in done {
            let answer = d.result.map(|c| ClipRef {
                file: c.file.display().to_string(),
                sha256: c.sha256,
            });
            self.answers.insert(d.id, answer);
        }
    }

    /// The station stops: every clip asked for is cut with what came, and
    /// every waiting weld is returned with its clip (or without, after
    /// [`CLIP_WAIT`]).
    pub(super) fn finish(&mut self, rec: &Recorder) -> Vec<ClipAnswered> {
        let mut ready = Vec::new();
        if !rec.keeps_clips() {
            return ready;
        }
        let deadline = Instant::now() + CLIP_WAIT;
        while self.waits.iter().any(|w| w.request.is_some()) && Instant::now() < deadline {
            ready.extend(self.poll(rec));
            std::thread::sleep(Duration::from_millis(5));
        }
        rec.flush_clips();
        while !self.waits.is_empty() {
            let left = deadline.saturating_duration_since(Instant::now());
            match rec.clip_done_within(left) {
                Some(d) => self.take_answers(vec![d]),
                None => {
                    for w in &mut self.waits {
                        w.asked = Instant::now() - CLIP_WAIT - Duration::from_millis(1);
                    }
                }
            }
            ready.extend(self.poll(rec));
        }
        ready
    }
}
