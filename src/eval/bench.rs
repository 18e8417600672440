//! `ylgs bench`: per-stage timings as medians over many runs after a
//! warm-up, reported as `{"stages": {"sim_frame_ms": …}}`.

use std::collections::BTreeMap;
use std::time::{Duration, Instant};

use serde::Serialize;

use crate::station::{self, StationConfig};

/// One stage's timing.
#[derive(Debug, Clone, Serialize)]
pub struct StageTiming {
    pub median_ms: f64,
    pub p90_ms: f64,
    pub runs: usize,
}

/// The whole report.
#[derive(Debug, Clone, Serialize)]
pub struct BenchReport {
    /// Median per stage, ms (the stable contract).
    pub stages: BTreeMap<String, f64>,
    pub details: BTreeMap<String, StageTiming>,
    pub machine: String,
}

/// Times `f` `runs` times after `warmup` calls.
pub fn time_stage(warmup: usize, runs: usize, mut f: impl FnMut()) -> StageTiming {
    for _ in 0..warmup {
        f();
    }
    let mut ms: Vec<f64> = (0..runs.max(1))
        .map(|_| {
            let t = Instant::now();
            f();
            t.elapsed().as_secs_f64() * 1000.0
        })
        .collect();
    ms.sort_by(f64::total_cmp);
    StageTiming {
        median_ms: ms[ms.len() / 2],
        p90_ms: ms[(ms.len() * 9 / 10).min(ms.len() - 1)],
        runs: ms.len(),
    }
}

fn machine() -> String {
    let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
    format!(
        "{} {}, {cores} threads",
        std::env::consts::OS,
        std::env::consts::ARCH
    )
}

/// Runs every stage on the simulated station.
pub fn run(mut config: StationConfig, runs: usize) -> Result<BenchReport, String> {
    config.sim.realtime = false;
    let mut details = BTreeMap::new();
    for condition in crate::station::Condition::ALL {
        let mut c = config.clone();
        c.sim.condition = condition;
        let opened = station::open(c)?;
        let mut camera = opened.station.camera;
        let mut err = None;
        let timing = time_stage(5, runs, || {
            if let Err(e) = camera.next_frame(Duration::from_secs(5)) {
                err = Some(e);
            }
        });
        if let Some(e) = err {
            return Err(e.to_string());
        }
        let name = if condition == crate::station::Condition::Lab {
            "sim_frame_ms".to_owned()
        } else {
            format!("sim_frame_{}_ms", condition.name())
        };
        details.insert(name, timing);
    }
    Ok(BenchReport {
        stages: details
            .iter()
            .map(|(k, v)| (k.clone(), v.median_ms))
            .collect(),
        details,
        machine: machine(),
    })
}
