//! `ylgs eval`: the paper's Tables 3–5 on the simulated station.

use std::path::{Path, PathBuf};

use anyhow::Context;
use clap::Args;

use super::{print_json_or, station_config};
use crate::station::Condition;

/// `ylgs eval`.
#[derive(Debug, Args)]
pub struct EvalArgs {
    /// Repetitions per distance group and position.
    #[arg(long, default_value_t = 3)]
    reps: usize,
    /// The simulated station's seed (its hidden truth and the trials'
    /// poses); default: the station file's `[sim] seed`. Another seed is
    /// another station, which needs its own calibration.
    #[arg(long)]
    seed: Option<u64>,
    /// Conditions, comma-separated: lab, flashlight, arc, fume (pooled
    /// per distance group, as the paper's "varying environmental conditions").
    #[arg(long, default_value = "lab,flashlight,arc,fume")]
    conditions: String,
    /// Distance groups, m, comma-separated.
    #[arg(long, default_value = "0.9,1.0,1.1,1.2,1.3,1.4,1.5")]
    distances: String,
    #[arg(long)]
    json: bool,
    /// Write every trial (truth and estimate per scheme) as CSV here.
    #[arg(long)]
    csv: Option<PathBuf>,
    #[arg(long)]
    station: Option<PathBuf>,
    /// Folder of the calibrations in force.
    #[arg(long, default_value = "calib")]
    calib_dir: PathBuf,
}

/// Runs the evaluation and prints its tables.
pub fn run(args: EvalArgs) -> anyhow::Result<()> {
    let EvalArgs {
        reps,
        seed,
        conditions,
        distances,
        json,
        csv,
        station,
        calib_dir,
    } = args;
    eval(
        reps,
        seed,
        &conditions,
        &distances,
        json,
        csv,
        station,
        &calib_dir,
    )
}

#[allow(clippy::too_many_arguments)]
fn eval(
    reps: usize,
    seed: Option<u64>,
    conditions: &str,
    distances: &str,
    json: bool,
    csv: Option<PathBuf>,
    station: Option<PathBuf>,
    calib_dir: &Path,
) -> anyhow::Result<()> {
    use crate::eval::tables;
    if !(1..=100).contains(&reps) {
        anyhow::bail!("--reps: expected 1–100, found {reps}");
    }
    let conditions = conditions
        .split(',')
        .map(|c| {
            Condition::parse(c.trim()).with_context(|| {
                format!("--conditions: expected lab, flashlight, arc or fume, found {c:?}")
            })
        })
        .collect::<anyhow::Result<Vec<_>>>()?;
    let distances_m = distances
        .split(',')
        .map(|d| {
            d.trim()
                .parse::<f64>()
                .ok()
                .filter(|v| (0.3..=5.0).contains(v))
                .with_context(|| format!("--distances: expected metres 0.3–5, found {d:?}"))
        })
        .collect::<anyhow::Result<Vec<_>>>()?;
    let config = station_config(station.as_deref())?;
    let seed = match seed {
        Some(s) if s != config.sim.seed => {
            eprintln!(
                "warning: --seed {s} simulates another station than the station file's (seed {}); \
                 the calibration in {} must come from that station (`[sim] seed = {s}`)",
                config.sim.seed,
                calib_dir.display()
            );
            s
        }
        Some(s) => s,
        None => config.sim.seed,
    };
    let cal = crate::calibration::set::CalibrationSet::load(calib_dir, &config);
    for p in &cal.provenance {
        if p.file.is_none() {
            eprintln!(
                "warning: no {} calibration in {}; using nominal values (run `ylgs calibrate … --save`)",
                p.name,
                calib_dir.display()
            );
        }
    }
    let params = tables::EvalParams {
        reps,
        seed,
        conditions,
        distances_m,
        ..tables::EvalParams::default()
    };
    let started = std::time::Instant::now();
    let report = tables::run(&config, &cal, &params, &mut |i, n| {
        if i == n || i % 7 == 0 {
            eprintln!("eval: {i}/{n}");
        }
    })
    .map_err(anyhow::Error::msg)?;
    eprintln!("eval: the closed loop used the {}", report.spot_detector);
    if let Some(p) = &csv {
        crate::util::write_atomic(p, &tables::csv(&report)?)
            .with_context(|| format!("cannot write {}", p.display()))?;
    }
    let v = serde_json::to_value(&report)?;
    print_json_or(json, &v, || {
        print!("{}", tables::markdown(&report));
        println!(
            "{} trials in {:.0} s",
            report.trials.len() / 5,
            started.elapsed().as_secs_f64()
        );
    })
}
