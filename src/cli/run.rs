//! `ylgs run --headless`: the engine without a window, tip estimates and
//! events as lines on standard output.

use std::path::{Path, PathBuf};

use clap::Args;

use super::station_config;
use crate::engine::pipeline::Scheme;

/// `ylgs run`.
#[derive(Debug, Args)]
#[command(
    after_help = "Example:\n  ylgs run --headless --seconds 40 --json --layout layouts/mock-plate.csv \
                        --journal welds.jsonl --job J-1 --operator ana\n  \
                        ylgs run --headless --fast --seconds 30 --record s.mcap --journal w.jsonl\n  \
                        ylgs journal verify welds.jsonl\n  \
                        ylgs report --layout layouts/mock-plate.csv --journal welds.jsonl --out report.pdf"
)]
pub struct RunArgs {
    /// Run without a window (required: the window is plain `ylgs`).
    #[arg(long)]
    headless: bool,
    /// Stop after this many seconds of station time.
    #[arg(long, default_value_t = 40.0)]
    seconds: f64,
    /// The localization scheme whose tip is reported.
    #[arg(long, value_enum, default_value_t = Scheme::Ylgs)]
    scheme: Scheme,
    /// Print one JSON object per line: the tip twice a second
    /// (`{"event":"tip","at_s","tip_mm":[x,y,z] in the camera frame,"sigma_mm","hole",…}`),
    /// every engine event (`"event"` names it; welds on the simulator add `"truth_hole"`)
    /// and a last `{"event":"summary","seconds","welds","welds_matching_truth","plant"}`
    /// with the laser loop's figures (`fix_latency_ms`, `fix_time_ms`, `fresh_share`, …)
    /// (default: the same objects as text after the station time).
    #[arg(long)]
    json: bool,
    /// The journal, the layout, the job and the operator.
    #[command(flatten)]
    record: super::journal::RecordArgs,
    /// Simulated station only: run its clock as fast as the engine goes.
    #[arg(long)]
    fast: bool,
    /// Station file (default: the built-in simulated station).
    #[arg(long)]
    station: Option<PathBuf>,
    /// Folder of the calibrations in force (missing files: nominal values, with a warning).
    #[arg(long, default_value = "calib")]
    calib_dir: PathBuf,
    #[command(flatten)]
    plant: super::plant::PlantFlags,
    #[command(flatten)]
    recording: super::recording::RecordFlags,
}

/// Runs the engine headless (the window is plain `ylgs`).
pub fn run(args: RunArgs) -> anyhow::Result<()> {
    let RunArgs {
        headless,
        seconds,
        scheme,
        json,
        record,
        fast,
        station,
        calib_dir,
        plant,
        recording,
    } = args;
    if !headless {
        anyhow::bail!("`ylgs run` needs --headless (the window is plain `ylgs`)");
    }
    headless_run(
        seconds, scheme, json, &record, fast, station, &calib_dir, &plant, &recording,
    )
}

/// `ylgs run --headless`: tip estimates twice a second and every event, one
/// JSON object per line; on the simulated station each weld event also
/// carries `truth_hole` (for evaluation; the engine never sees it).
#[allow(clippy::too_many_arguments)]
fn headless_run(
    seconds: f64,
    scheme: Scheme,
    json: bool,
    record: &super::journal::RecordArgs,
    fast: bool,
    station: Option<PathBuf>,
    calib_dir: &Path,
    plant_flags: &super::plant::PlantFlags,
    recording: &super::recording::RecordFlags,
) -> anyhow::Result<()> {
    use crate::engine::{self, EngineSetup, pipeline::Pipeline};
    if !(seconds > 0.0 && seconds <= 86_400.0) {
        anyhow::bail!("--seconds: expected 0–86400, found {seconds}");
    }
    let mut config = station_config(station.as_deref())?;
    if fast {
        config.sim.realtime = false;
    }
    let cal = crate::calibration::set::CalibrationSet::load(calib_dir, &config);
    for p in &cal.provenance {
        if p.file.is_none() {
            eprintln!(
                "warning: no {} calibration in {}; nominal values",
                p.name,
                calib_dir.display()
            );
        }
    }
    let layout = super::journal::run_layout(record, config.plate.layout.build())?;
    let plant_options = super::plant::options(
        plant_flags,
        &config,
        station.as_deref(),
        record.journal.as_deref(),
    )?;
    let journal = match &record.journal {
        Some(p) => Some(super::journal::open_for(p, &layout)?),
        None => None,
    };
    let facts = super::recording::SessionFacts {
        station: station.as_deref(),
        station_name: &config.name,
        cal: &cal,
        layout: &layout,
        layout_file: record.layout.as_deref(),
        scheme: scheme.name(),
        job: record.job.as_deref(),
        operator: record.operator.as_deref(),
    };
    let recorder = match super::recording::options(recording, &facts)? {
        Some(o) => Some(crate::record::start(o)?),
        None => None,
    };
    let mut context = super::journal::record_context(record);
    context.recording = recording.record.as_ref().map(|p| p.display().to_string());
    let pipeline = Pipeline::new(&config, cal).map_err(anyhow::Error::msg)?;
    let opened = crate::station::open(config).map_err(anyhow::Error::msg)?;
    let truth = opened.truth;
    let (recorder, recorder_thread) = recorder.unzip();
    let mut handle = engine::start_with(
        opened.station,
        EngineSetup {
            pipeline,
            scheme,
            layout: Some(layout),
            journal,
            calib_dir: calib_dir.to_path_buf(),
            sim_technician: None,
            record: context,
            recorder,
            command_source: None,
            replay: None,
        },
        Box::new(|| {}),
    )?;
    let link = super::plant::start(&mut handle, plant_options)?;
    let session = print_session(handle, json, truth.as_ref(), &|t| t >= seconds)?;
    let plant = link.map(|l| l.stop(std::time::Duration::from_secs(3)));
    let recording = match recorder_thread {
        Some(r) => Some(r.finish()?),
        None => None,
    };
    let mut summary = serde_json::json!({
        "event": "summary", "seconds": seconds, "welds": session.tally.welds,
        "welds_matching_truth": if truth.is_some() { Some(session.tally.right) } else { None },
        "plant": plant,
    });
    if let Some(r) = recording {
        summary["recording"] = serde_json::to_value(r)?;
    }
    session.summarize(&mut summary, truth.is_some());
    println!("{summary}");
    Ok(())
}

/// What a headless session printed, for its summary line.
pub(super) struct Session {
    tally: WeldTally,
    loop_stats: Option<(
        crate::engine::stats::LoopSummary,
        crate::engine::stats::FlowSummary,
    )>,
    /// The station time of the last snapshot, s.
    pub last_t: f64,
}

impl Session {
    /// The welds' and the laser loop's figures on the summary line.
    pub(super) fn summarize(&self, summary: &mut serde_json::Value, simulated: bool) {
        summary["welds"] = self.tally.welds.into();
        self.tally.add_to(summary, simulated);
        if let Some((l, f)) = &self.loop_stats {
            add_loop_stats(summary, l);
            add_flow(summary, f);
        }
    }
}

/// Prints the engine's tips (twice a second of station time) and events as
/// lines until `done(station time)`, then stops the engine and prints the
/// events its stop brought (shared by `ylgs run` and `ylgs replay`).
pub(super) fn print_session(
    handle: crate::engine::EngineHandle,
    json: bool,
    truth: Option<&crate::sim::GroundTruth>,
    done: &dyn Fn(f64) -> bool,
) -> anyhow::Result<Session> {
    let mut next_tip = 0.0;
    let mut tally = WeldTally::default();
    let mut last_seq = (0u64, std::time::Instant::now());
    let mut loop_stats = None;
    loop {
        let snap = handle.latest();
        let t = snap.as_ref().map_or(0.0, |s| s.clock.as_secs_f64());
        while let Ok(e) = handle.events().try_recv() {
            let mut v = serde_json::to_value(&e)?;
            tally.on_event(&e, &mut v, truth);
            emit_line(json, t, &v);
        }
        if let Some(s) = &snap {
            loop_stats = Some((s.tracking.loop_stats, s.camera.flow));
            if s.seq != last_seq.0 {
                last_seq = (s.seq, std::time::Instant::now());
            } else if last_seq.1.elapsed() > std::time::Duration::from_secs(5) {
                anyhow::bail!("the engine published nothing for 5 s; it stopped");
            }
            if t >= next_tip {
                next_tip = t + 0.5;
                emit_line(json, t, &tip_line(s, t));
            }
        }
        if done(t) {
            break;
        }
        std::thread::sleep(std::time::Duration::from_millis(5));
    }
    // The engine names a weld struck just before the stop as it stops:
    // its events are read after the engine thread has ended, until the
    // stream closes (the plant link's tap copies them on its own thread)
    // or stays quiet for 200 ms.
    let events = handle.events().clone();
    let t = handle.latest().map_or(0.0, |s| s.clock.as_secs_f64());
    drop(handle);
    while let Ok(e) = events.recv_timeout(std::time::Duration::from_millis(200)) {
        let mut v = serde_json::to_value(&e)?;
        tally.on_event(&e, &mut v, truth);
        emit_line(json, t, &v);
    }
    Ok(Session {
        tally,
        loop_stats,
        last_t: t,
    })
}

/// The welds of a run, for its summary line.
#[derive(Debug, Default)]
struct WeldTally {
    welds: usize,
    right: usize,
    unattributed: usize,
    by_scheme: std::collections::BTreeMap<&'static str, usize>,
    sigma_mm: Vec<f64>,
    truth_error_mm: Vec<f64>,
}

/// How far into an arc the truth is asked which hole burns, s: the strike
/// is found on the first bright frame, so a frame later the arc surely
/// burns (30 fps).
const TRUTH_AFTER_STRIKE_S: f64 = 0.034;

impl WeldTally {
    /// Counts a weld event; on the simulator, adds to its line the hole
    /// being welded (`truth_hole`) and the estimate's distance from the
    /// true tip at the estimate's time (`truth_error_mm`).
    fn on_event(
        &mut self,
        e: &crate::engine::Event,
        v: &mut serde_json::Value,
        truth: Option<&crate::sim::GroundTruth>,
    ) {
        use crate::engine::Event;
        match e {
            Event::WeldRecorded {
                at_s,
                hole,
                tip_mm,
                sigma_mm,
                scheme,
                estimate_at_s,
                ..
            } => {
                self.welds += 1;
                *self.by_scheme.entry(scheme.name()).or_default() += 1;
                self.sigma_mm.push(*sigma_mm);
                // The hole welded at the strike (the record comes when the
                // arc goes out), a frame into the arc.
                let struck =
                    std::time::Duration::from_secs_f64(at_s.max(0.0) + TRUTH_AFTER_STRIKE_S);
                let th = truth.and_then(|g| g.welding_hole_at(struck));
                if th.as_deref() == Some(hole.as_str()) {
                    self.right += 1;
                }
                if truth.is_some() {
                    v["truth_hole"] = th.map_or(serde_json::Value::Null, serde_json::Value::from);
                }
                let at = std::time::Duration::from_secs_f64(estimate_at_s.max(0.0));
                if let Some(true_tip) = truth.and_then(|g| g.tip_at(at)) {
                    let err = (nalgebra::Point3::from(*tip_mm) - true_tip).norm();
                    self.truth_error_mm.push(err);
                    v["truth_error_mm"] = serde_json::Value::from(err);
                }
            }
            Event::WeldUnattributed { .. } => self.unattributed += 1,
            _ => {}
        }
    }

    /// The welds' figures on the summary line.
    fn add_to(&self, summary: &mut serde_json::Value, simulated: bool) {
        let laser = ["ylgs", "fused"]
            .iter()
            .filter_map(|s| self.by_scheme.get(s))
            .sum::<usize>();
        summary["welds_unattributed"] = self.unattributed.into();
        summary["welds_by_scheme"] = serde_json::json!(self.by_scheme);
        summary["laser_weld_share"] =
            serde_json::json!((self.welds > 0).then(|| laser as f64 / self.welds as f64));
        summary["weld_sigma_median_mm"] = serde_json::json!(median(&self.sigma_mm));
        if simulated {
            summary["truth_error_median_mm"] = serde_json::json!(median(&self.truth_error_mm));
        }
    }
}

/// The median of values (none when empty).
fn median(v: &[f64]) -> Option<f64> {
    crate::geometry::metrics::median(&mut v.to_vec())
}

/// The laser loop's figures on the summary line.
fn add_loop_stats(summary: &mut serde_json::Value, l: &crate::engine::stats::LoopSummary) {
    summary["fix_latency_ms"] = serde_json::json!(l.fix_latency.median_ms);
    summary["fix_latency_p90_ms"] = serde_json::json!(l.fix_latency.p90_ms);
    summary["fix_latency_n"] = l.fix_latency.n.into();
    summary["rests_without_fix"] = l.rests_without_fix.into();
    summary["cycle_latency_ms"] = serde_json::json!(l.cycle_latency.median_ms);
    summary["fix_time_ms"] = serde_json::json!(l.fix_time_ms);
    summary["fixes"] = l.fixes.into();
    summary["fresh_share"] = serde_json::json!(l.fresh_share);
    summary["laser_share"] = serde_json::json!(l.laser_share);
    summary["cycle_restarts"] = l.cycle_restarts.into();
    summary["laser_estimates"] = l.laser_estimates.into();
}

/// The camera's frames on the summary line: taken, dropped (and their
/// share of what the camera took), and the latency from exposure to the
/// published estimate.
fn add_flow(summary: &mut serde_json::Value, f: &crate::engine::stats::FlowSummary) {
    summary["frames"] = f.frames.into();
    summary["frames_dropped"] = f.dropped.into();
    let taken = f.frames + f.dropped;
    summary["dropped_share"] =
        serde_json::json!((taken > 0).then(|| f.dropped as f64 / taken as f64));
    summary["latency_ms"] = serde_json::json!({
        "median": f.latency_median_ms,
        "p95": f.latency_p95_ms,
    });
}

/// Prints one JSON line (with the station time first in text mode).
fn emit_line(json: bool, t: f64, v: &serde_json::Value) {
    if json {
        println!("{v}");
    } else {
        println!("{t:.2} s  {v}");
    }
}

/// The periodic line: the tip when frames arrive, a heartbeat with each
/// device's state when they do not.
fn tip_line(s: &crate::engine::Snapshot, t: f64) -> serde_json::Value {
    let devices: serde_json::Map<String, serde_json::Value> = s
        .facts
        .devices
        .iter()
        .map(|d| {
            let state = serde_json::to_value(&d.state).unwrap_or_default();
            (d.role.name().to_owned(), state)
        })
        .collect();
    if !s.camera.fresh {
        return serde_json::json!({
            "event": "heartbeat",
            "at_s": t,
            "devices": devices,
            "alarms": s.alarms.len(),
        });
    }
    serde_json::json!({
        "event": "tip",
        "at_s": t,
        "scheme": s.facts.scheme.name(),
        "tip_mm": s.tip().map(|e| [e.tip_in_cam.x, e.tip_in_cam.y, e.tip_in_cam.z]),
        "tip_in_plate_mm": s.tip_in_plate().map(|p| [p.x, p.y, p.z]),
        "sigma_mm": s.sigma_mm(),
        "hole": s.candidate_hole(),
        "arc": s.tracking.arc_on,
        "fps": s.camera.fps,
        "frame_ms": s.timing.frame_ms,
        "alarms": s.alarms.len(),
    })
}
