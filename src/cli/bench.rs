//! `ylgs bench`: per-stage timings on the simulated station.

use std::path::PathBuf;

use clap::Args;

use super::progress::Progress;

/// `ylgs bench`.
#[derive(Debug, Args)]
#[command(after_help = "Example:\n  ylgs bench --json --peer .cache/venv/bin/python")]
pub struct BenchArgs {
    /// Print `{"stages":{"sim_frame_ms",…,"layout_match_us",…},"details":{"spot_classic_ms":
    /// {"median_ms","p90_ms","runs"},"layout_match_us":{"median_us","p90_us","runs"},…},
    /// "machine","notes"}` (every key ends in its unit).
    #[arg(long)]
    json: bool,
    /// Timed runs per stage, after a warm-up. Two stages run fewer: the
    /// 100 000-hole layout import a tenth as many (at least 5, at most
    /// --runs) and the full-frame YOLO at most 60. Each stage's count is
    /// printed beside it (`runs` in the JSON).
    #[arg(long, default_value_t = 60,
          value_parser = clap::builder::RangedU64ValueParser::<usize>::new().range(1..))]
    runs: usize,
    /// Station file (default: the built-in simulated station).
    #[arg(long)]
    station: Option<PathBuf>,
    /// Folder of the calibrations in force for `engine_frame_ms` (a
    /// calibrated one times the propagation of their uncertainty too).
    #[arg(long, default_value = "calib")]
    calib_dir: PathBuf,
    /// Python with onnxruntime for the peer benchmark (e.g. .cache/venv/bin/python).
    #[arg(long)]
    peer: Option<PathBuf>,
}

/// Times every stage and prints the report.
pub fn run(args: BenchArgs) -> anyhow::Result<()> {
    let config = super::station_config(args.station.as_deref())?;
    let mut progress = Progress::new("bench");
    let report = crate::eval::bench::run(
        config,
        &args.calib_dir,
        args.runs,
        args.peer.as_deref(),
        &mut |stage, i, n| progress.update(stage, i, n),
    )?;
    drop(progress);
    if args.json {
        println!("{}", serde_json::to_string_pretty(&report)?);
    } else {
        println!("{}", report.machine);
        for (k, v) in &report.details {
            let u = if v.unit == "us" { "µs" } else { v.unit };
            println!(
                "{k:24} median {:8.3} {u}  p90 {:8.3} {u}  ({} runs)",
                v.median, v.p90, v.runs
            );
        }
        if let Some(r) = report.stages.get("yolo_roi_rust_over_python") {
            println!("YOLO ROI, Rust / Python onnxruntime: {r:.3}");
        }
        for n in &report.notes {
            println!("note: {n}");
        }
    }
    Ok(())
}
