//! `ylgs bench`: per-stage timings on the simulated station.

use std::path::PathBuf;

use clap::Args;

/// `ylgs bench`.
#[derive(Debug, Args)]
pub struct BenchArgs {
    #[arg(long)]
    json: bool,
    /// Timed runs per stage (after a warm-up).
    #[arg(long, default_value_t = 60)]
    runs: usize,
    #[arg(long)]
    station: Option<PathBuf>,
    /// Python with onnxruntime for the peer benchmark (e.g. .cache/venv/bin/python).
    #[arg(long)]
    peer: Option<PathBuf>,
}

/// Times every stage and prints the report.
pub fn run(args: BenchArgs) -> anyhow::Result<()> {
    let config = super::station_config(args.station.as_deref())?;
    let report = crate::eval::bench::run(config, args.runs.max(50), args.peer.as_deref())
        .map_err(anyhow::Error::msg)?;
    if args.json {
        println!("{}", serde_json::to_string_pretty(&report)?);
    } else {
        println!("{}", report.machine);
        for (k, v) in &report.details {
            println!(
                "{k:24} median {:8.3} ms  p90 {:8.3} ms  ({} runs)",
                v.median_ms, v.p90_ms, v.runs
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
