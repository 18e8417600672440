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
    /// Timed runs per stage, after a warm-up. Some stages run fewer: the
    /// layout import, journal replay and hole-map frame of n thousand
    /// items 10/n as many (at least 3), the full-frame YOLO at most 60,
    /// and `station_fps` at most 10 one-second windows; `latency_ms`
    /// counts the frames of those windows. Each stage's count is printed
    /// beside it (`runs` in the JSON).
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
    /// Also draw time against size of the layout import, the journal
    /// replay and the hole map's frame into this PNG file (log-log).
    #[arg(long, value_name = "FILE.png")]
    plot: Option<PathBuf>,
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
    let mut report = report;
    hole_map_stages(args.runs, &mut report)?;
    progress.update("replay", 1, 1);
    replay_stage(&args, &mut report)?;
    drop(progress);
    if let Some(path) = &args.plot {
        plot_curves(path, &report.curves)
            .map_err(|e| anyhow::anyhow!("--plot {}: {e:#}", path.display()))?;
    }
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
            println!("YOLO ROI, Rust / Python onnxruntime (the Rust session's settings): {r:.3}");
        }
        if let Some(r) = report.stages.get("yolo_roi_rust_over_python_default") {
            println!("YOLO ROI, Rust / Python onnxruntime (onnxruntime's defaults): {r:.3}");
        }
        for n in &report.notes {
            println!("note: {n}");
        }
    }
    Ok(())
}

/// Hole-map sizes timed, holes (about: the sheet is a disc).
const HOLE_MAP_SIZES: [usize; 3] = [10_000, 100_000, 1_000_000];
/// The window the hole map is drawn into, points.
const HOLE_MAP_WINDOW: egui::Vec2 = egui::vec2(1600.0, 900.0);

/// `hole_map_frame_<n>_ms`: one UI frame of the hole map, fitted to a
/// 1600×900 window, every hole on it, laid out and tessellated (the
/// window's GPU upload is not timed: it has no screen here). It lives here,
/// above both the evaluation and the UI.
fn hole_map_stages(
    runs: usize,
    report: &mut crate::eval::bench::BenchReport,
) -> anyhow::Result<()> {
    use crate::engine::HoleMapState;
    use crate::ui::hole_map::{HoleMapView, headless_frame};
    for size in HOLE_MAP_SIZES {
        let layout = std::sync::Arc::new(crate::eval::scaling::layout_of_size(size));
        let n = layout.holes.len();
        let state = HoleMapState {
            welded: std::sync::Arc::new((0..n).map(|i| i % 3 == 0).collect()),
            next: Some(1),
            last_welded: Some(0),
            layout,
        };
        let ctx = egui::Context::default();
        let mut view = HoleMapView::default();
        let mut drawn = 0;
        let t =
            crate::eval::bench::time_stage(3, crate::eval::scaling::runs_for(runs, size), || {
                drawn = headless_frame(&ctx, &mut view, &state, Some(n / 2), HOLE_MAP_WINDOW)
                    .0
                    .drawn;
            });
        if drawn != n {
            anyhow::bail!("hole map bench: {drawn} of {n} holes drawn in the fitted view");
        }
        let name = crate::eval::scaling::stage_name("hole_map_frame", size);
        report
            .curves
            .hole_map_frame
            .push(crate::eval::scaling::SizePoint {
                size: n,
                median_ms: t.median,
            });
        report.stages.insert(name.clone(), t.median);
        report.details.insert(name, t);
    }
    Ok(())
}

/// The size curves as a log-log chart (PNG), with each stage's budget.
fn plot_curves(
    path: &std::path::Path,
    curves: &crate::eval::scaling::SizeCurves,
) -> anyhow::Result<()> {
    use plotters::prelude::*;
    // The chart's labels are laid out with egui's own font (no system fonts).
    plotters::style::register_font(
        "sans-serif",
        FontStyle::Normal,
        epaint_default_fonts::UBUNTU_LIGHT,
    )
    .map_err(|_| anyhow::anyhow!("the chart font does not load"))?;
    let series = [
        (
            "layout import: read, check, index (budget 3 s at 1 M)",
            &curves.layout_import,
            RED,
        ),
        (
            "journal replay: read, parse, hash (budget 1 s at 100 k)",
            &curves.journal_replay,
            BLUE,
        ),
        (
            "hole map UI frame: lay out, tessellate (budget 10 ms at 100 k)",
            &curves.hole_map_frame,
            GREEN,
        ),
    ];
    let ms = || series.iter().flat_map(|s| s.1.iter().map(|p| p.median_ms));
    let (lo, hi) = (
        ms().fold(f64::INFINITY, f64::min).max(1e-3),
        ms().fold(0.0, f64::max).max(1e-2),
    );
    let root = BitMapBackend::new(path, (900, 520)).into_drawing_area();
    root.fill(&WHITE)?;
    let mut chart = ChartBuilder::on(&root)
        .caption(
            "ylgs bench: time against size (medians)",
            ("sans-serif", 22),
        )
        .margin(14)
        .x_label_area_size(44)
        .y_label_area_size(64)
        .build_cartesian_2d(
            (500.0f64..2.0e6).log_scale(),
            (lo / 2.0..hi * 3.0).log_scale(),
        )?;
    chart
        .configure_mesh()
        .x_desc("holes in the layout, or weld records in the journal")
        .y_desc("median, ms")
        .x_label_formatter(&|x| match *x {
            x if x >= 1e6 => format!("{} M", (x / 1e6).round()),
            x if x >= 1e3 => format!("{} k", (x / 1e3).round()),
            x => format!("{x:.0}"),
        })
        .y_label_formatter(&|y| {
            if *y >= 1.0 {
                format!("{y:.0}")
            } else {
                format!("{y:.1}")
            }
        })
        .label_style(("sans-serif", 14))
        .draw()?;
    for (name, points, color) in series {
        let xy = |p: &crate::eval::scaling::SizePoint| (p.size as f64, p.median_ms);
        chart
            .draw_series(LineSeries::new(
                points.iter().map(xy),
                color.stroke_width(2),
            ))?
            .label(name)
            .legend(move |(x, y)| {
                PathElement::new(vec![(x, y), (x + 24, y)], color.stroke_width(2))
            });
        chart.draw_series(points.iter().map(|p| Circle::new(xy(p), 4, color.filled())))?;
    }
    for (size, budget_ms, color) in [
        (1.0e6, 3000.0, RED),
        (1.0e5, 1000.0, BLUE),
        (1.0e5, 10.0, GREEN),
    ] {
        chart.draw_series(std::iter::once(Cross::new(
            (size, budget_ms),
            7,
            color.stroke_width(2),
        )))?;
    }
    chart
        .configure_series_labels()
        .position(SeriesLabelPosition::UpperLeft)
        .label_font(("sans-serif", 14))
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .draw()?;
    root.present()?;
    Ok(())
}

/// Station time recorded for `replay_speed_x`, s.
const REPLAY_RECORDED_S: f64 = 20.0;

/// `replay_speed_x`: `ylgs replay FILE --json --fast` on a recording of
/// [`REPLAY_RECORDED_S`] of the station (`ylgs run --headless --fast
/// --record`, with the same station and calibrations), as seconds of
/// station time replayed per second of wall time, process start included:
/// the two commands are run as a user runs them.
fn replay_stage(
    args: &BenchArgs,
    report: &mut crate::eval::bench::BenchReport,
) -> anyhow::Result<()> {
    let exe = std::env::current_exe()?;
    let file = std::env::temp_dir().join(format!("ylgs-bench-replay-{}.mcap", std::process::id()));
    let mut record = std::process::Command::new(&exe);
    record.args(["run", "--headless", "--fast", "--seconds"]);
    record
        .arg(REPLAY_RECORDED_S.to_string())
        .arg("--record")
        .arg(&file);
    record.arg("--calib-dir").arg(&args.calib_dir);
    if let Some(s) = &args.station {
        record.arg("--station").arg(s);
    }
    let recorded = record.output()?;
    if !recorded.status.success() {
        anyhow::bail!(
            "replay_speed_x: the recording run failed: {}",
            String::from_utf8_lossy(&recorded.stderr).trim()
        );
    }
    let started = std::time::Instant::now();
    let replayed = std::process::Command::new(&exe)
        .arg("replay")
        .arg(&file)
        .args(["--json", "--fast"])
        .output()?;
    let wall_s = started.elapsed().as_secs_f64();
    // Best-effort cleanup of a temporary file.
    std::fs::remove_file(&file).ok();
    let summary = String::from_utf8_lossy(&replayed.stdout)
        .lines()
        .rev()
        .find_map(|l| serde_json::from_str::<serde_json::Value>(l).ok())
        .filter(|v| v["event"] == "summary");
    let seconds = summary.as_ref().and_then(|v| v["seconds"].as_f64());
    let (true, Some(seconds)) = (replayed.status.success(), seconds) else {
        anyhow::bail!(
            "replay_speed_x: ylgs replay gave no summary: {}",
            String::from_utf8_lossy(&replayed.stderr).trim()
        );
    };
    report
        .stages
        .insert("replay_speed_x".into(), seconds / wall_s);
    report.notes.push(format!(
        "replay_speed_x: {seconds:.1} s of a recording replayed in {wall_s:.1} s of wall time (ylgs replay --json --fast, process start included)"
    ));
    Ok(())
}
