//! How the laser loop serves the job, measured frame by frame: the fix
//! latency (the torch comes to rest → the first laser estimate from fixes
//! all taken since), the time per fix and where it goes, and the share of
//! frames with the torch in view on which the laser estimate is fresh.

use std::collections::VecDeque;
use std::time::Duration;

use serde::Serialize;

use super::output::FrameOutput;
use super::ylgs::FixTiming;
use crate::kinds::Scheme;

/// A laser estimate is fresh this long after its frame (the operator view
/// greys it as held after that).
pub const FRESH_FOR: Duration = Duration::from_millis(500);
/// Samples kept per figure (the newest).
const KEEP: usize = 4096;

/// Median, 90th percentile and count of a figure, ms.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize)]
pub struct Spread {
    /// Median, ms (none without samples).
    pub median_ms: Option<f64>,
    /// 90th percentile, ms.
    pub p90_ms: Option<f64>,
    /// Samples.
    pub n: usize,
}

/// Medians of the parts of a fix, ms.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize)]
pub struct FixTimeMs {
    /// Command to the first frame after it.
    pub galvo_move: Option<f64>,
    /// That frame to the settled one.
    pub settle: Option<f64>,
    /// The spot detector's compute time over the fix.
    pub spot_detect: Option<f64>,
    /// The range burst.
    pub range_burst: Option<f64>,
    /// Command to the last reading.
    pub total: Option<f64>,
}

/// The loop's figures so far.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize)]
pub struct LoopSummary {
    /// The torch at rest → the first laser estimate (a range taken since the rest).
    pub fix_latency: Spread,
    /// The torch at rest → the first full cycle since the rest.
    pub cycle_latency: Spread,
    /// Rests that ended with no laser estimate.
    pub rests_without_fix: usize,
    /// Time per fix.
    pub fix_time_ms: FixTimeMs,
    /// Fixes made.
    pub fixes: usize,
    /// Of the frames with the torch in view, the share on which the
    /// operator's scheme has a fresh estimate (its filter updated within
    /// [`FRESH_FOR`]; for YLGS, from a fix or, moving, from the camera).
    pub fresh_share: Option<f64>,
    /// Of the frames with the torch in view, the share with a fresh laser
    /// estimate (a range in it).
    pub laser_share: Option<f64>,
    /// Laser cycles restarted because the torch moved (their fixes dropped).
    pub cycle_restarts: usize,
    /// Laser (YLGS) estimates made: fixes folded into the filter.
    pub laser_estimates: usize,
}

/// One rest episode: since when, and whether it has had its estimates.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Rest {
    since: Duration,
    fixed: bool,
    cycled: bool,
}

/// The running figures.
#[derive(Debug, Clone, Default)]
pub struct LoopStats {
    rest: Option<Rest>,
    fix_latency: VecDeque<Duration>,
    cycle_latency: VecDeque<Duration>,
    rests_without_fix: usize,
    timings: VecDeque<FixTiming>,
    fixes: usize,
    last_laser: Option<Duration>,
    last_update: Option<Duration>,
    in_view: u64,
    fresh: u64,
    laser_fresh: u64,
    cycle_restarts: usize,
    laser_estimates: usize,
    /// The quantiles of the samples, recomputed when a sample comes (a
    /// few times a second), not on every snapshot.
    quantiles: Quantiles,
}

/// The sorted figures of [`LoopSummary`].
#[derive(Debug, Clone, Copy, Default)]
struct Quantiles {
    fix_latency: Spread,
    cycle_latency: Spread,
    fix_time_ms: FixTimeMs,
}

fn push<T>(q: &mut VecDeque<T>, v: T) {
    q.push_back(v);
    while q.len() > KEEP {
        q.pop_front();
    }
}

fn ms(d: Duration) -> f64 {
    d.as_secs_f64() * 1000.0
}

/// The `q` quantile (0–1, nearest rank) of samples, ms.
fn quantile(samples: impl Iterator<Item = Duration>, q: f64) -> Option<f64> {
    let mut v: Vec<f64> = samples.map(ms).collect();
    if v.is_empty() {
        return None;
    }
    v.sort_by(f64::total_cmp);
    let k = ((v.len() - 1) as f64 * q).round() as usize;
    v.get(k).copied()
}

fn spread(q: &VecDeque<Duration>) -> Spread {
    Spread {
        median_ms: quantile(q.iter().copied(), 0.5),
        p90_ms: quantile(q.iter().copied(), 0.9),
        n: q.len(),
    }
}

impl LoopStats {
    /// Folds in one frame's output, captured at `at` (station clock), with
    /// the operator's scheme.
    pub fn on_frame(&mut self, o: &FrameOutput, at: Duration, scheme: Scheme) {
        let samples = (
            self.timings.len(),
            self.fix_latency.len(),
            self.cycle_latency.len(),
        );
        let fixes = self.fixes;
        self.fold(o, at, scheme);
        let now = (
            self.timings.len(),
            self.fix_latency.len(),
            self.cycle_latency.len(),
        );
        if now != samples || self.fixes != fixes {
            self.quantiles = self.quantiles();
        }
    }

    /// [`Self::on_frame`] without the quantiles.
    fn fold(&mut self, o: &FrameOutput, at: Duration, scheme: Scheme) {
        if let Some(t) = o.fix_timing {
            self.fixes += 1;
            push(&mut self.timings, t);
        }
        self.cycle_restarts += usize::from(o.cycle_restarted);
        self.laser_estimates += usize::from(o.laser.is_some());
        let m = o.motion;
        match (self.rest, m.still.then_some(m.rest_since).flatten()) {
            (Some(r), Some(since)) if r.since == since => {}
            (r, now) => {
                if r.is_some_and(|r| !r.fixed) {
                    self.rests_without_fix += 1;
                }
                self.rest = now.map(|since| Rest {
                    since,
                    fixed: false,
                    cycled: false,
                });
            }
        }
        if let Some(l) = o.laser {
            self.last_laser = Some(at);
            if let Some(r) = self.rest.as_mut()
                && l.newest_fix_at >= r.since
            {
                let latency = at.saturating_sub(r.since);
                if !r.fixed {
                    r.fixed = true;
                    push(&mut self.fix_latency, latency);
                }
                if l.complete && !r.cycled {
                    r.cycled = true;
                    push(&mut self.cycle_latency, latency);
                }
            }
        }
        if o.updated.contains(&scheme) {
            self.last_update = Some(at);
        }
        if o.torch_in_view {
            self.in_view += 1;
            let fresh = |t: Option<Duration>| t.is_some_and(|t| at.saturating_sub(t) <= FRESH_FOR);
            self.fresh += u64::from(fresh(self.last_update));
            self.laser_fresh += u64::from(fresh(self.last_laser));
        }
    }

    /// The quantiles of the samples kept.
    fn quantiles(&self) -> Quantiles {
        let part = |f: fn(&FixTiming) -> Duration| quantile(self.timings.iter().map(f), 0.5);
        Quantiles {
            fix_latency: spread(&self.fix_latency),
            cycle_latency: spread(&self.cycle_latency),
            fix_time_ms: FixTimeMs {
                galvo_move: part(|t| t.galvo_move),
                settle: part(|t| t.settle),
                spot_detect: part(|t| t.spot_detect),
                range_burst: part(|t| t.range_burst),
                total: part(FixTiming::total),
            },
        }
    }

    /// The figures so far.
    pub fn summary(&self) -> LoopSummary {
        let q = self.quantiles;
        LoopSummary {
            fix_latency: q.fix_latency,
            cycle_latency: q.cycle_latency,
            rests_without_fix: self.rests_without_fix,
            fix_time_ms: q.fix_time_ms,
            fixes: self.fixes,
            fresh_share: (self.in_view > 0).then(|| self.fresh as f64 / self.in_view as f64),
            laser_share: (self.in_view > 0).then(|| self.laser_fresh as f64 / self.in_view as f64),
            cycle_restarts: self.cycle_restarts,
            laser_estimates: self.laser_estimates,
        }
    }
}

/// Frames between two recomputations of the flow's latency quantiles.
const FLOW_REFRESH_FRAMES: u64 = 30;

/// The camera's frames as the engine took them: how many, how many the
/// camera dropped (gaps in its `seq`, which counts the sensor's frames),
/// and the latency from a frame's exposure to the snapshot published for it.
#[derive(Debug, Default)]
pub struct FrameFlow {
    last_seq: Option<u64>,
    latency: VecDeque<Duration>,
    summary: FlowSummary,
}

/// The frame flow so far.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize)]
pub struct FlowSummary {
    /// Frames the engine took.
    pub frames: u64,
    /// Frames the camera took that never reached the engine.
    pub dropped: u64,
    /// Exposure → published snapshot: median and 95th percentile, ms,
    /// over the newest frames (none when the camera gives no exposure time).
    pub latency_median_ms: Option<f64>,
    /// The 90th percentile, ms.
    pub latency_p90_ms: Option<f64>,
    /// The 95th percentile, ms.
    pub latency_p95_ms: Option<f64>,
}

impl FrameFlow {
    /// A frame taken with sensor number `seq`.
    pub fn on_frame(&mut self, seq: u64) {
        if let Some(last) = self.last_seq
            && seq > last
        {
            self.summary.dropped += seq - last - 1;
        }
        self.last_seq = Some(seq);
        self.summary.frames += 1;
    }

    /// A snapshot of a frame published `latency` after its exposure.
    pub fn on_published(&mut self, latency: Duration) {
        push(&mut self.latency, latency);
        if self.summary.latency_median_ms.is_none()
            || self.summary.frames.is_multiple_of(FLOW_REFRESH_FRAMES)
        {
            self.summary.latency_median_ms = quantile(self.latency.iter().copied(), 0.5);
            self.summary.latency_p90_ms = quantile(self.latency.iter().copied(), 0.9);
            self.summary.latency_p95_ms = quantile(self.latency.iter().copied(), 0.95);
        }
    }

    /// The figures so far.
    pub fn summary(&self) -> FlowSummary {
        self.summary
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::engine::motion::Motion;
    use crate::engine::output::LaserMeasurement;

    fn at(ms: u64) -> Duration {
        Duration::from_millis(ms)
    }

    fn frame(still_since: Option<u64>, laser: Option<(usize, u64)>) -> FrameOutput {
        let mut o = FrameOutput::empty();
        o.torch_in_view = true;
        o.motion = Motion {
            still: still_since.is_some(),
            rest_since: still_since.map(at),
            ..Motion::default()
        };
        o.laser = laser.map(|(fixes, newest)| LaserMeasurement {
            fixes,
            complete: fixes == 4,
            newest_fix_at: at(newest),
        });
        o
    }

    #[test]
    fn latency_counts_from_rest_to_the_first_estimate_of_fixes_since() {
        let mut s = LoopStats::default();
        s.on_frame(&frame(None, None), at(0), Scheme::Ylgs);
        s.on_frame(&frame(Some(100), None), at(133), Scheme::Ylgs);
        // Fixes from before the rest do not count.
        s.on_frame(&frame(Some(100), Some((4, 90))), at(166), Scheme::Ylgs);
        s.on_frame(&frame(Some(100), Some((2, 120))), at(200), Scheme::Ylgs);
        s.on_frame(&frame(Some(100), Some((4, 110))), at(300), Scheme::Ylgs);
        // A rest that ends without an estimate is counted as such.
        s.on_frame(&frame(None, None), at(400), Scheme::Ylgs);
        s.on_frame(&frame(Some(1000), None), at(1030), Scheme::Ylgs);
        s.on_frame(&frame(None, None), at(1300), Scheme::Ylgs);
        let m = s.summary();
        assert_eq!(m.fix_latency.median_ms, Some(100.0));
        assert_eq!(m.cycle_latency.median_ms, Some(200.0));
        assert_eq!(m.rests_without_fix, 1);
        // Fresh on the frames within 500 ms of a laser estimate.
        assert_eq!(m.laser_share, Some(4.0 / 8.0));
        // The filter took no update on these frames.
        assert_eq!(m.fresh_share, Some(0.0));
    }
}
