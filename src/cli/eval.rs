//! `ylgs eval`: the paper's Tables 3–5 on the simulated station.

use std::path::{Path, PathBuf};

use anyhow::Context;
use clap::Args;

use super::progress::Progress;
use super::{print_json_or, station_config};
use crate::config::Condition;
use crate::eval::tables;

/// `ylgs eval`.
#[derive(Debug, Args)]
#[command(after_help = "Example:\n  ylgs eval --reps 3 --json > eval.json\n  \
                        ylgs eval --reps 1 --conditions lab,arc --distances 0.9,1.5 --csv trials.csv")]
pub struct EvalArgs {
    /// Repetitions per distance group and position (1–100).
    #[arg(long, default_value_t = 3)]
    reps: usize,
    /// The simulated station's seed (its hidden truth and the trials'
    /// poses); default: the station file's `[sim] seed`. Another seed is
    /// another station, which needs its own calibration.
    #[arg(long)]
    seed: Option<u64>,
    /// Conditions, comma-separated (pooled per distance group, as the
    /// paper's "varying environmental conditions").
    #[arg(
        long,
        value_enum,
        value_delimiter = ',',
        default_value = "lab,flashlight,arc,fume"
    )]
    conditions: Vec<Condition>,
    /// Distance groups, m (0.3–5), comma-separated.
    #[arg(
        long,
        value_delimiter = ',',
        default_value = "0.9,1.0,1.1,1.2,1.3,1.4,1.5"
    )]
    distances: Vec<f64>,
    /// Print `{"schemes":{"ylgs":{"groups":[{"distance_m","rmse_mm","mae_mm","max_mm",
    /// "mean_euclidean_mm","n","failures"}],"avg_rmse_mm","avg_mae_mm","avg_euclidean_mm",
    /// "by_condition":{"lab":{"rmse_mm",…}}},…},"reps","seed","conditions","hold_frames",
    /// "spot_detector"}` instead of Markdown tables (`ylgs gui`'s error plot reads it).
    #[arg(long)]
    json: bool,
    /// Write every trial (truth and estimate per scheme) as CSV here.
    #[arg(long)]
    csv: Option<PathBuf>,
    /// Station file (default: the built-in simulated station).
    #[arg(long)]
    station: Option<PathBuf>,
    /// Folder of the calibrations in force.
    #[arg(long, default_value = "calib")]
    calib_dir: PathBuf,
    /// Which reading of a trial is compared with the truth: `filtered`
    /// (the filtered estimate after the hold) or `paper` (each scheme's
    /// first complete measurement after the hold starts, unfiltered; for
    /// the laser schemes, once every fiducial was ranged).
    #[arg(long, value_enum, default_value_t = tables::Protocol::Filtered)]
    protocol: tables::Protocol,
    /// How the torch moves while held: `rest` (the nozzle in the hole:
    /// micro-motion), `hand` (tremor and drift) or `off` (perfectly still);
    /// default: the station file's `[sim.realism] hold`.
    #[arg(long, value_enum)]
    hold: Option<crate::config::Hold>,
    /// Build this many simulated stations (seeds from --first-seed on),
    /// calibrate each with the full chain into its own folder under
    /// --work-dir, evaluate each, and report per station, the median and
    /// the worst (JSON: `{"stations":[{"seed",…}],"schemes" of the median
    /// station,"summary"}`). Takes about 10 minutes per station on 2 cores
    /// with --reps 1.
    #[arg(long, value_parser = clap::value_parser!(u64).range(1..=50))]
    stations: Option<u64>,
    /// The first station's seed (with --stations).
    #[arg(long, default_value_t = 2, requires = "stations")]
    first_seed: u64,
    /// Where --stations keeps each station's file and calibrations (kept
    /// between runs: a finished calibration is not redone).
    #[arg(long, default_value = "target/eval-stations", requires = "stations")]
    work_dir: PathBuf,
}

/// Runs the evaluation and prints its tables.
pub fn run(args: EvalArgs) -> anyhow::Result<()> {
    if !(1..=100).contains(&args.reps) {
        anyhow::bail!("--reps: expected 1–100, found {}", args.reps);
    }
    if let Some(d) = args.distances.iter().find(|d| !(0.3..=5.0).contains(*d)) {
        anyhow::bail!("--distances: expected metres 0.3–5, found {d}");
    }
    let config = station_config(args.station.as_deref())?;
    if let Some(n) = args.stations {
        let params = tables::EvalParams {
            reps: args.reps,
            conditions: args.conditions,
            distances_m: args.distances,
            protocol: args.protocol,
            hold: args.hold,
            ..tables::EvalParams::default()
        };
        return super::eval_stations::run(
            super::eval_stations::StationsPlan {
                stations: n,
                first_seed: args.first_seed,
                work_dir: &args.work_dir,
                base: &config,
                params,
            },
            args.json,
        );
    }
    let seed = station_seed(args.seed, config.sim.seed, &args.calib_dir);
    let cal = crate::calibration::set::CalibrationSet::load(&args.calib_dir, &config);
    for p in &cal.provenance {
        if p.file.is_none() {
            eprintln!(
                "warning: no {} calibration in {}; using nominal values (run `ylgs calibrate … --save`)",
                p.name,
                args.calib_dir.display()
            );
        }
    }
    let params = tables::EvalParams {
        reps: args.reps,
        seed,
        conditions: args.conditions,
        distances_m: args.distances,
        protocol: args.protocol,
        ..tables::EvalParams::default()
    };
    let started = std::time::Instant::now();
    let mut bar = Progress::new("eval");
    let report = tables::run(&config, &cal, &params, &mut |i, n| {
        bar.update("trials", i, n);
    })?;
    drop(bar);
    eprintln!(
        "eval: the closed loop's spot detector: {}",
        report.spot_detector
    );
    if let Some(p) = &args.csv {
        crate::util::write_atomic(p, &tables::csv(&report)?)
            .with_context(|| format!("cannot write {}", p.display()))?;
    }
    let v = serde_json::to_value(&report)?;
    print_json_or(args.json, &v, || {
        print!("{}", tables::markdown(&report));
        println!(
            "{} trials in {:.0} s",
            report.trials.len() / 5,
            started.elapsed().as_secs_f64()
        );
    })
}

/// The seed to simulate: `--seed`, warning when it is another station than
/// the station file's, else the file's.
fn station_seed(given: Option<u64>, file_seed: u64, calib_dir: &Path) -> u64 {
    match given {
        Some(s) if s != file_seed => {
            eprintln!(
                "warning: --seed {s} simulates another station than the station file's (seed {file_seed}); \
                 the calibration in {} must come from that station (`[sim] seed = {s}`)",
                calib_dir.display()
            );
            s
        }
        Some(s) => s,
        None => file_seed,
    }
}
