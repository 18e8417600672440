//! Replay in the window: the play control the replay camera obeys (play,
//! pause, a frame at a time, speed, run fast to a frame) and what the
//! window shows of it — where the replay is, and the recording's timeline
//! (every frame's time, the welds and alarms), read once by streaming on
//! the `ylgs-replay-scan` thread (`record::replay::scan_in_background`).

use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Condvar, Mutex};
use std::time::{Duration, Instant};

use arc_swap::ArcSwapOption;
use serde::Serialize;

/// Slowest and fastest replay speeds.
pub const SPEEDS: [f64; 5] = [0.25, 0.5, 1.0, 2.0, 4.0];

/// A mark on the timeline.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Mark {
    /// Station time, s.
    pub at_s: f64,
    /// A weld (`true`) or an alarm raised.
    pub weld: bool,
    /// The hole welded, or the alarm's message.
    pub label: String,
}

/// The recording's frames and marks.
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct Timeline {
    /// Each frame's station time, ns, in order.
    pub frames_ns: Vec<u64>,
    /// The welds and alarms recorded.
    pub marks: Vec<Mark>,
}

impl Timeline {
    /// The 1-based frame shown at station time `t_ns` (the last at or before it).
    pub fn frame_at(&self, t_ns: u64) -> u64 {
        self.frames_ns.partition_point(|&t| t <= t_ns).max(1) as u64
    }
}

/// Where a replay stands, for the window (in its snapshots).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ReplayStatus {
    /// The recording played.
    pub file: String,
    /// Frames shown so far (the frame on screen, 1-based; 0 before the first).
    pub frame: u64,
    /// The station time of the frame on screen, s.
    pub at_s: f64,
    /// Playing (false: paused).
    pub playing: bool,
    /// The speed, 0.25–4 × the recorded pace.
    pub speed: f64,
    /// Running fast to this frame (a seek, or a step back replayed from the start).
    pub seeking_to: Option<u64>,
    /// The recording has no more frames.
    pub finished: bool,
    /// The recording's frames and marks, once read.
    pub timeline: Option<Arc<Timeline>>,
}

#[derive(Debug, Clone)]
struct PlayState {
    playing: bool,
    speed: f64,
    /// Frames to give while paused.
    steps: u64,
    /// Give frames at once up to this one (1-based).
    fast_until: Option<u64>,
    /// Pace anchor: (wall time, station time ns) of the frame that started
    /// the present run at the present speed.
    anchor: Option<(Instant, u64)>,
}

/// The play control shared by the window's replay camera and the engine
/// that owns it (commands change it; the camera waits on it).
#[derive(Clone)]
pub struct PlayFeed {
    file: PathBuf,
    state: Arc<(Mutex<PlayState>, Condvar)>,
    shown: Arc<AtomicU64>,
    shown_ns: Arc<AtomicU64>,
    finished: Arc<AtomicBool>,
    timeline: Arc<ArcSwapOption<Timeline>>,
}

impl std::fmt::Debug for PlayFeed {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("PlayFeed")
            .field("file", &self.file)
            .finish()
    }
}

/// What the replay camera may do now.
pub(super) enum Go {
    /// Give the next frame now.
    Now,
    /// Give it at this wall time (paced).
    At(Instant),
    /// Paused: give nothing.
    Wait,
}

impl PlayFeed {
    /// A control for `file`: paused at its start unless `playing`; frames
    /// given at once up to `fast_until`.
    pub fn new(file: &Path, playing: bool, speed: f64, fast_until: Option<u64>) -> Self {
        Self {
            file: file.to_path_buf(),
            state: Arc::new((
                Mutex::new(PlayState {
                    playing,
                    speed: clamp_speed(speed),
                    steps: 0,
                    fast_until,
                    anchor: None,
                }),
                Condvar::new(),
            )),
            shown: Arc::new(AtomicU64::new(0)),
            shown_ns: Arc::new(AtomicU64::new(0)),
            finished: Arc::new(AtomicBool::new(false)),
            timeline: Arc::new(ArcSwapOption::empty()),
        }
    }

    fn change(&self, f: impl FnOnce(&mut PlayState)) {
        let (lock, cv) = &*self.state;
        if let Ok(mut s) = lock.lock() {
            f(&mut s);
            s.anchor = None;
        }
        cv.notify_all();
    }

    /// Play or pause.
    pub fn set_playing(&self, playing: bool) {
        self.change(|s| s.playing = playing);
    }

    /// Play at `speed` × the recorded pace (clamped to 0.25–4).
    pub fn set_speed(&self, speed: f64) {
        self.change(|s| s.speed = clamp_speed(speed));
    }

    /// One more frame while paused.
    pub fn step(&self) {
        self.change(|s| {
            s.playing = false;
            s.steps += 1;
        });
    }

    /// Frames at once up to frame `n` (1-based), then as before.
    pub fn run_to(&self, n: u64) {
        self.change(|s| {
            s.steps = 0;
            s.fast_until = Some(n);
        });
    }

    /// Whether it plays.
    pub fn playing(&self) -> bool {
        self.state.0.lock().map(|s| s.playing).unwrap_or(false)
    }

    /// Its speed.
    pub fn speed(&self) -> f64 {
        self.state.0.lock().map_or(1.0, |s| s.speed)
    }

    /// The frame on screen (1-based; 0 before the first).
    pub fn frame(&self) -> u64 {
        self.shown.load(Ordering::Relaxed)
    }

    /// The recording played.
    pub fn file(&self) -> &Path {
        &self.file
    }

    /// What the window shows of the replay.
    pub fn status(&self) -> ReplayStatus {
        let s = self.state.0.lock().ok().map(|s| s.clone());
        ReplayStatus {
            file: self.file.display().to_string(),
            frame: self.frame(),
            at_s: self.shown_ns.load(Ordering::Relaxed) as f64 / 1e9,
            playing: s.as_ref().is_some_and(|s| s.playing),
            speed: s.as_ref().map_or(1.0, |s| s.speed),
            seeking_to: s.and_then(|s| s.fast_until),
            finished: self.finished.load(Ordering::Relaxed),
            timeline: self.timeline.load_full(),
        }
    }

    /// The recording played, and the slot its timeline goes into once read
    /// (by `record::replay::scan_in_background`).
    pub(super) fn timeline_slot(&self) -> (PathBuf, Arc<ArcSwapOption<Timeline>>) {
        (self.file.clone(), self.timeline.clone())
    }

    /// Whether the camera may give the frame recorded at `t_ns` (the next
    /// one, `shown + 1`), and when.
    pub(super) fn go(&self, t_ns: u64) -> Go {
        let next = self.frame() + 1;
        let Ok(mut s) = self.state.0.lock() else {
            return Go::Now;
        };
        if let Some(n) = s.fast_until {
            if next <= n {
                return Go::Now;
            }
            s.fast_until = None;
            s.anchor = None;
        }
        if s.steps > 0 {
            s.steps -= 1;
            return Go::Now;
        }
        if !s.playing {
            return Go::Wait;
        }
        let (wall, t0) = *s.anchor.get_or_insert((Instant::now(), t_ns));
        let after = t_ns.saturating_sub(t0) as f64 / 1e9 / s.speed;
        Go::At(wall + Duration::from_secs_f64(after))
    }

    /// Waits for a change of the control, at most `limit`.
    pub(super) fn wait(&self, limit: Duration) {
        let (lock, cv) = &*self.state;
        if let Ok(g) = lock.lock() {
            // Woken early or timed out, the caller looks again.
            let _woken = cv.wait_timeout(g, limit);
        }
    }

    /// A frame was given.
    pub(super) fn shown(&self, t_ns: u64) {
        self.shown.fetch_add(1, Ordering::Relaxed);
        self.shown_ns.store(t_ns, Ordering::Relaxed);
    }

    /// The recording has no more frames.
    pub(super) fn set_finished(&self) {
        self.finished.store(true, Ordering::Relaxed);
    }
}

fn clamp_speed(speed: f64) -> f64 {
    if speed.is_finite() {
        speed.clamp(SPEEDS[0], SPEEDS[SPEEDS.len() - 1])
    } else {
        1.0
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn paused_it_gives_a_frame_per_step_and_runs_fast_to_a_frame() {
        let f = PlayFeed::new(Path::new("x.mcap"), false, 1.0, Some(2));
        for t in [10, 20] {
            assert!(matches!(f.go(t), Go::Now));
            f.shown(t);
        }
        assert!(matches!(f.go(30), Go::Wait), "paused after frame 2");
        f.step();
        assert!(matches!(f.go(30), Go::Now));
        f.shown(30);
        assert!(matches!(f.go(40), Go::Wait), "one frame per step");
        assert_eq!(f.status().frame, 3);
        assert!((f.status().at_s - 30e-9).abs() < 1e-15);
    }

    #[test]
    fn playing_it_paces_the_recorded_times_by_the_speed() {
        let f = PlayFeed::new(Path::new("x.mcap"), true, 2.0, None);
        let Go::At(first) = f.go(1_000_000_000) else {
            panic!("a playing replay paces")
        };
        f.shown(1_000_000_000);
        let Go::At(next) = f.go(2_000_000_000) else {
            panic!("a playing replay paces")
        };
        let gap = next.duration_since(first).as_secs_f64();
        assert!((gap - 0.5).abs() < 1e-6, "1 s at 2x: {gap}");
        f.set_speed(10.0);
        assert_eq!(f.speed(), 4.0, "at most 4x");
        f.set_playing(false);
        assert!(matches!(f.go(3_000_000_000), Go::Wait));
    }

    #[test]
    fn the_frame_at_a_time_is_the_last_at_or_before_it() {
        let t = Timeline {
            frames_ns: vec![100, 200, 300],
            marks: Vec::new(),
        };
        assert_eq!(t.frame_at(0), 1);
        assert_eq!(t.frame_at(250), 2);
        assert_eq!(t.frame_at(300), 3);
        assert_eq!(t.frame_at(9999), 3);
    }
}
