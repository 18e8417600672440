//! A stage's timing for `ylgs bench`: median and 90th percentile of many
//! runs after a warm-up, serialized with its unit in every key. A leaf of
//! `eval`: the bench and its size stages both use it.

use std::time::Instant;

use serde::Serialize;

/// One stage's timing, in `unit`.
#[derive(Debug, Clone)]
pub struct StageTiming {
    /// Median time of one run, in `unit`.
    pub median: f64,
    /// 90th percentile, in `unit`.
    pub p90: f64,
    /// 95th percentile, in `unit`, where the stage has one (`latency_ms`).
    pub p95: Option<f64>,
    /// Runs timed.
    pub runs: usize,
    /// "ms", "us" or "fps": the suffix of the stage's name and of these keys.
    pub unit: &'static str,
}

impl Serialize for StageTiming {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        use serde::ser::SerializeMap;
        let mut m = s.serialize_map(Some(3))?;
        m.serialize_entry(&format!("median_{}", self.unit), &self.median)?;
        m.serialize_entry(&format!("p90_{}", self.unit), &self.p90)?;
        if let Some(p95) = self.p95 {
            m.serialize_entry(&format!("p95_{}", self.unit), &p95)?;
        }
        m.serialize_entry("runs", &self.runs)?;
        m.end()
    }
}

/// Times `f` `runs` times after `warmup` calls.
pub fn time_stage(warmup: usize, runs: usize, mut f: impl FnMut()) -> StageTiming {
    for _ in 0..warmup {
        f();
    }
    let ms: Vec<f64> = (0..runs.max(1))
        .map(|_| {
            let t = Instant::now();
            f();
            t.elapsed().as_secs_f64() * 1000.0
        })
        .collect();
    ms_timing(ms)
}

/// The median and 90th percentile of timed samples, ms (at least one).
pub(super) fn ms_timing(mut ms: Vec<f64>) -> StageTiming {
    ms.sort_by(f64::total_cmp);
    let at = |q: usize| ms.get((ms.len() * q / 10).min(ms.len().saturating_sub(1)));
    StageTiming {
        median: at(5).copied().unwrap_or(f64::NAN),
        p90: at(9).copied().unwrap_or(f64::NAN),
        p95: None,
        runs: ms.len(),
        unit: "ms",
    }
}
