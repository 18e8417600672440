//! `ylgs bench`: per-stage timings as medians over many runs after a
//! warm-up, reported as `{"stages": {"sim_frame_ms": …}}`. Every key names
//! its unit: a stage's name ends in it (`_ms`, `_us`) and so do its
//! details (`{"median_ms","p90_ms","runs"}`, `{"median_us",…}`).

use std::collections::BTreeMap;
use std::path::Path;
use std::time::{Duration, Instant};

use nalgebra::{Point2, Point3};
use serde::Serialize;

use super::EvalError;
use super::timing::ms_timing;
pub use super::timing::{StageTiming, time_stage};
use crate::config::StationConfig;
use crate::devices::Image;
use crate::sim::SimWorld;
use crate::station;
use crate::vision::aruco::ArucoDetector;
use crate::vision::classic::ClassicDetector;
use crate::vision::color::{self, ColorParams};
use crate::vision::spot::Roi;
use crate::vision::yolo::{YoloDetector, YoloParams};

/// The whole report.
#[derive(Debug, Clone, Serialize)]
pub struct BenchReport {
    /// Median per stage in the unit its name ends with (the stable contract;
    /// `yolo_roi_rust_over_python` is a ratio).
    pub stages: BTreeMap<String, f64>,
    /// Per stage: median, 90th percentile and runs.
    pub details: BTreeMap<String, StageTiming>,
    /// Time against size of the layout import and the journal replay.
    pub curves: super::scaling::SizeCurves,
    /// OS, architecture and thread count of the machine that ran it.
    pub machine: String,
    /// Stages skipped or substituted, and why.
    pub notes: Vec<String>,
}

/// The fixture model the YOLO stages fall back to while no trained model ships.
pub const FIXTURE_MODEL: &str = "assets/models/fixture-spot-320.onnx";

fn machine() -> String {
    let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
    format!(
        "{} {}, {cores} threads",
        std::env::consts::OS,
        std::env::consts::ARCH
    )
}

/// Runs every stage on the simulated station (and, with `peer`, the Python
/// onnxruntime peer on the same model and ROI); `progress(stage, i, n)`
/// after each group of stages.
pub fn run(
    mut config: StationConfig,
    calib_dir: &Path,
    runs: usize,
    peer: Option<&Path>,
    progress: &mut dyn FnMut(&str, usize, usize),
) -> Result<BenchReport, EvalError> {
    config.sim.realtime = false;
    let mut details = BTreeMap::new();
    let mut notes = Vec::new();
    let groups = 3 + crate::config::Condition::ALL.len();
    progress("detectors", 0, groups);
    vision_stages(&config, runs, peer, &mut details, &mut notes)?;
    progress("layout and journal", 1, groups);
    layout_stages(runs, &mut details)?;
    let mut curves = super::scaling::SizeCurves::default();
    super::scaling::layout_import_stages(runs, &mut details, &mut curves)?;
    super::scaling::journal_replay_stages(runs, &mut details, &mut curves)?;
    progress("engine frame", 2, groups);
    engine_stage(&config, calib_dir, runs, &mut details, &mut notes)?;
    let sample = station_stage(
        &config,
        calib_dir,
        runs.clamp(3, STATION_WINDOWS),
        &mut details,
        &mut notes,
    )?;
    record_stage(&config, runs, &mut details, &mut notes)?;
    if let Some(snap) = sample {
        plant_stage(runs, &snap, &mut details);
    }
    for (i, condition) in crate::config::Condition::ALL.into_iter().enumerate() {
        progress(&format!("sim frame, {}", condition.name()), 3 + i, groups);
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
            return Err(e.into());
        }
        let name = if condition == crate::config::Condition::Lab {
            "sim_frame_ms".to_owned()
        } else {
            format!("sim_frame_{}_ms", condition.name())
        };
        details.insert(name, timing);
    }
    progress("done", groups, groups);
    let mut stages: BTreeMap<String, f64> =
        details.iter().map(|(k, v)| (k.clone(), v.median)).collect();
    if let Some(l) = details.get("latency_ms").and_then(|l| l.p95) {
        stages.insert("latency_p95_ms".into(), l);
    }
    if let (Some(rust), Some(py)) = (
        details.get("spot_yolo_roi_ms"),
        details.get("peer_python_ort_roi_ms"),
    ) {
        stages.insert("yolo_roi_rust_over_python".into(), rust.median / py.median);
    }
    if let (Some(rust), Some(py)) = (
        details.get("spot_yolo_roi_ms"),
        details.get("peer_python_ort_default_roi_ms"),
    ) {
        stages.insert(
            "yolo_roi_rust_over_python_default".into(),
            rust.median / py.median,
        );
    }
    Ok(BenchReport {
        stages,
        details,
        curves,
        machine: machine(),
        notes,
    })
}

/// `engine_frame_ms`: one frame through the whole pipeline (colour, ArUco,
/// the YLGS loop's spot detection, galvo command, ranging and fusion, the
/// filters, and the propagation of every calibration's stated
/// uncertainty), the torch held still, on the calibrations in `calib_dir`;
/// the simulator's rendering is not timed. A note says which calibrations
/// state no uncertainty (their propagation is then not timed).
fn engine_stage(
    config: &StationConfig,
    calib_dir: &Path,
    runs: usize,
    details: &mut BTreeMap<String, StageTiming>,
    notes: &mut Vec<String>,
) -> Result<(), EvalError> {
    let opened = station::open(config.clone())?;
    let control = opened
        .control
        .ok_or(EvalError::NotSimulated("the engine bench"))?;
    let mut st = opened.station;
    control.hold_tip_on_plate(&Point2::new(0.0, 0.0), [0.05, -0.05, 0.1])?;
    let cal = crate::calibration::set::CalibrationSet::load(calib_dir, config);
    let mut pipeline = crate::engine::pipeline::Pipeline::new(config, cal)?;
    let unstated = pipeline.unstated_uncertainty();
    notes.push(if unstated.is_empty() {
        format!(
            "engine_frame_ms: the calibrations in {} state every uncertainty; its propagation is timed",
            calib_dir.display()
        )
    } else {
        format!(
            "engine_frame_ms: in {}, no uncertainty stated by {}: its propagation is not timed (calibrate first: scripts/calibrate-sim.sh)",
            calib_dir.display(),
            unstated.join(", ")
        )
    });
    let mut ms = Vec::new();
    for i in 0..runs.max(1) + 5 {
        let frame = st.camera.next_frame(Duration::from_secs(5))?;
        let t = Instant::now();
        pipeline.process(&mut st, &frame)?;
        if i >= 5 {
            ms.push(t.elapsed().as_secs_f64() * 1000.0);
        }
    }
    details.insert("engine_frame_ms".into(), ms_timing(ms));
    Ok(())
}

/// The most one-second windows `station_fps` counts (`--runs` of them, at
/// least 3), after [`STATION_WARMUP`].
const STATION_WINDOWS: usize = 10;
/// The station's start (the detectors' first runs, the first fixes), not timed.
const STATION_WARMUP: Duration = Duration::from_secs(2);

/// `station_fps` and `latency_ms`: the station of `config` (the simulated
/// one by default) in real time, as `ylgs run --headless` runs it, with the
/// calibrations in `calib_dir` and no window: the frames the engine
/// publishes in each of `windows` seconds (median and 90th percentile),
/// and the time from a frame's exposure to the snapshot published for it
/// (its `runs` are the frames). Returns the station's last snapshot (what
/// [`plant_stage`] samples).
fn station_stage(
    config: &StationConfig,
    calib_dir: &Path,
    windows: usize,
    details: &mut BTreeMap<String, StageTiming>,
    notes: &mut Vec<String>,
) -> Result<Option<std::sync::Arc<crate::engine::Snapshot>>, EvalError> {
    use crate::engine::{self, EngineSetup, pipeline::Pipeline};
    let mut config = config.clone();
    config.sim.realtime = true;
    let cal = crate::calibration::set::CalibrationSet::load(calib_dir, &config);
    let pipeline = Pipeline::new(&config, cal)?;
    let layout = config.plate.layout.build();
    let opened = station::open(config)?;
    let handle = engine::start_with(
        opened.station,
        EngineSetup {
            layout: Some(layout),
            ..EngineSetup::new(
                pipeline,
                crate::engine::pipeline::Scheme::Ylgs,
                calib_dir.to_path_buf(),
            )
        },
        Box::new(|| {}),
    )?;
    let frames = || handle.latest().map_or(0, |s| s.camera.flow.frames);
    std::thread::sleep(STATION_WARMUP);
    let mut per_second = Vec::new();
    let (mut last, mut at) = (frames(), Instant::now());
    let start = handle.latest().map(|s| s.camera.flow);
    while per_second.len() < windows {
        std::thread::sleep(Duration::from_millis(5));
        if at.elapsed() >= Duration::from_secs(1) {
            let now = frames();
            per_second.push((now - last) as f64 / at.elapsed().as_secs_f64());
            (last, at) = (now, Instant::now());
        }
    }
    let last = handle.latest();
    let flow = last.as_ref().map(|s| s.camera.flow).unwrap_or_default();
    drop(handle);
    let mut fps = ms_timing(per_second);
    fps.unit = "fps";
    details.insert("station_fps".into(), fps);
    let dropped = flow.dropped - start.map_or(0, |s| s.dropped);
    let taken = flow.frames - start.map_or(0, |s| s.frames) + dropped;
    notes.push(format!(
        "station_fps: {taken} frames from the camera in {windows} s, {dropped} dropped ({:.1} %)",
        100.0 * dropped as f64 / taken.max(1) as f64
    ));
    if let (Some(median), Some(p95)) = (flow.latency_median_ms, flow.latency_p95_ms) {
        details.insert(
            "latency_ms".into(),
            StageTiming {
                median,
                p90: flow.latency_p90_ms.unwrap_or(f64::NAN),
                p95: Some(p95),
                runs: flow.frames as usize,
                unit: "ms",
            },
        );
    }
    Ok(last)
}

/// `record_ms`: what recording costs the engine thread per frame (`--record`):
/// the frame handed to the recorder thread and a frame's worth of JSON
/// messages (estimate, detections, two galvo and two rangefinder calls)
/// serialized and queued, into a real recording in the temporary folder.
fn record_stage(
    config: &StationConfig,
    runs: usize,
    details: &mut BTreeMap<String, StageTiming>,
    notes: &mut Vec<String>,
) -> Result<(), EvalError> {
    use crate::record::{RecordOptions, Topic};
    let opened = station::open(config.clone())?;
    let mut camera = opened.station.camera;
    let path = std::env::temp_dir().join(format!("ylgs-bench-{}.mcap", std::process::id()));
    let (rec, thread) = crate::record::start(RecordOptions {
        path: Some(path.clone()),
        max_bytes: None,
        split_ns: None,
        attachments: Vec::new(),
        session: Vec::new(),
        clips: None,
    })?;
    let frames: Vec<_> = (0..8)
        .map(|_| camera.next_frame(Duration::from_secs(5)))
        .collect::<Result<_, _>>()?;
    let estimate = serde_json::json!({"seq": 1, "scheme": "ylgs", "tip_mm": [1.5, 2.5, 1200.25],
        "tip_in_plate_mm": [10.125, -4.5, 12.0], "sigma_mm": 0.65, "hole": "17", "arc": true, "locked": true});
    let detections = serde_json::json!({"seq": 1, "stickers": [[600.5, 300.25], [650.0, 310.5], [620.25, 350.0]],
        "tags": [], "spot": [612.5, 322.0], "target": [611.0, 321.5], "codes": [31000, 33000]});
    let galvo = serde_json::json!({"call": "latest_state", "result": {"Ok": {"commanded": [31000, 33000],
        "position_codes": [31000.25, 32999.5], "settled": true}}});
    let range = serde_json::json!({"call": "burst", "shots": 3, "result": {"Ok": [
        {"distance_mm": 1201.25, "strength": 3000, "status": "Ok", "t_ns": 1000}]}});
    let mut ms = Vec::new();
    for i in 0..runs.max(1) + 5 {
        let f = &frames[i % frames.len()];
        let t0 = Instant::now();
        let t = crate::record::tape::ns(f.timestamp);
        rec.frame(f);
        rec.json(Topic::Estimate, t, &estimate);
        rec.json(Topic::Detections, t, &detections);
        for _ in 0..2 {
            rec.json(Topic::Galvo, t, &galvo);
            rec.json(Topic::Rangefinder, t, &range);
        }
        if i >= 5 {
            ms.push(t0.elapsed().as_secs_f64() * 1000.0);
        }
        // Frames come at most this often (the camera's 33 ms would be real;
        // 5 ms keeps the bench short), so the recorder thread keeps up.
        std::thread::sleep(Duration::from_millis(5));
    }
    let drops = rec.status().drops;
    drop(rec);
    let status = thread.finish()?;
    std::fs::remove_file(&path).ok();
    notes.push(format!(
        "record_ms: {} messages recorded, {drops} dropped ({:.1} MB)",
        status.messages,
        status.bytes as f64 / 1e6
    ));
    details.insert("record_ms".into(), ms_timing(ms));
    Ok(())
}

/// A 1280×720 simulated frame with the torch in view and the spot on the
/// torch face, plus the true spot pixel.
fn vision_frame(config: &StationConfig) -> Result<(Image, Point2<f64>), EvalError> {
    let mut world = SimWorld::new(config)?;
    world.advance_to(Duration::from_secs_f64(0.9));
    let face = Point3::new(30.0, -10.0, 0.0);
    let target = world
        .torch_point_in_cam(&face)
        .ok_or(EvalError::Scene("no torch in the scene"))?;
    let codes = world.truth.galvo.codes_for_target_in_cam(&target)?;
    world.command_galvo(codes);
    world.advance_to(world.clock() + Duration::from_millis(3));
    let truth = world
        .beam_truth()
        .and_then(|b| b.spot_pixel)
        .ok_or(EvalError::Scene("the spot is not visible"))?;
    let frame = world.render_next_frame();
    Ok(((*frame.image).clone(), truth))
}

fn vision_stages(
    config: &StationConfig,
    runs: usize,
    peer: Option<&Path>,
    details: &mut BTreeMap<String, StageTiming>,
    notes: &mut Vec<String>,
) -> Result<(), EvalError> {
    let (img, spot) = vision_frame(config)?;
    let classic = ClassicDetector::default();
    let roi = Roi::centered(
        spot + nalgebra::Vector2::new(11.0, -7.0),
        160,
        img.width,
        img.height,
    );
    details.insert(
        "spot_classic_ms".into(),
        time_stage(10, runs, || {
            std::hint::black_box(classic.detect_roi(&img, roi));
        }),
    );
    details.insert(
        "spot_classic_full_ms".into(),
        time_stage(3, runs, || {
            std::hint::black_box(classic.detect(&img));
        }),
    );
    let params = ColorParams::default();
    details.insert(
        "color_ms".into(),
        time_stage(3, runs, || {
            std::hint::black_box(color::detect(&img, &params).ok());
        }),
    );
    match ArucoDetector::new("DICT_6X6_250") {
        Ok(det) => {
            details.insert(
                "aruco_ms".into(),
                time_stage(3, runs, || {
                    std::hint::black_box(det.detect(&img).ok());
                }),
            );
        }
        Err(e) => notes.push(format!("aruco: {e}", e = crate::util::Chain(&e))),
    }
    let model = if Path::new(crate::vision::DEFAULT_SPOT_MODEL).is_file() {
        Path::new(crate::vision::DEFAULT_SPOT_MODEL)
    } else {
        Path::new(FIXTURE_MODEL)
    };
    match YoloDetector::load(model, YoloParams::default()) {
        Ok(mut det) => {
            notes.push(format!("YOLO stages use {}", model.display()));
            let roi = Roi::centered(
                spot + nalgebra::Vector2::new(11.0, -7.0),
                det.input_hw.0 as u32,
                img.width,
                img.height,
            );
            details.insert(
                "spot_yolo_roi_ms".into(),
                time_stage(10, runs, || {
                    std::hint::black_box(det.detect_roi(&img, roi).ok());
                }),
            );
            details.insert(
                "spot_yolo_full_ms".into(),
                // Over a second a run on a 2-core machine: one warm-up.
                time_stage(1, runs.min(60), || {
                    std::hint::black_box(det.detect_full(&img).ok());
                }),
            );
            if let Some(python) = peer {
                for session in [PeerSession::Rust, PeerSession::Default] {
                    match python_peer(python, model, &img, roi, runs, session) {
                        Ok((full, run_only)) => {
                            details.insert(session.stage().into(), full);
                            details.insert(session.run_only_stage().into(), run_only);
                        }
                        Err(e) => notes.push(format!(
                            "python peer ({}): {e}",
                            session.arg(),
                            e = crate::util::Chain(&e)
                        )),
                    }
                }
            }
        }
        Err(e) => notes.push(crate::util::chain(&e)),
    }
    Ok(())
}

/// Which ONNX Runtime session settings the Python peer runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum PeerSession {
    /// The Rust detector's settings (one intra-op thread, no spin-waiting):
    /// the two sides differ only in their per-frame work around the call.
    Rust,
    /// onnxruntime's own defaults, as a Python program gets them (one
    /// intra-op thread per core, spin-waiting on).
    Default,
}

impl PeerSession {
    /// The `SESSION` argument of `scripts/ort_peer.py`.
    fn arg(self) -> &'static str {
        match self {
            PeerSession::Rust => "rust",
            PeerSession::Default => "default",
        }
    }

    /// The bench stage of the peer's whole per-frame work.
    fn stage(self) -> &'static str {
        match self {
            PeerSession::Rust => "peer_python_ort_roi_ms",
            PeerSession::Default => "peer_python_ort_default_roi_ms",
        }
    }

    /// The bench stage of the peer's inference call alone.
    fn run_only_stage(self) -> &'static str {
        match self {
            PeerSession::Rust => "peer_python_ort_run_only_ms",
            PeerSession::Default => "peer_python_ort_default_run_only_ms",
        }
    }
}

/// Runs `scripts/ort_peer.py` on the same frame, ROI and model: the
/// timing of its whole per-frame work, and of its inference call alone.
fn python_peer(
    python: &Path,
    model: &Path,
    img: &Image,
    roi: Roi,
    runs: usize,
    session: PeerSession,
) -> Result<(StageTiming, StageTiming), EvalError> {
    let peer = |reason: String| EvalError::Peer {
        python: python.to_path_buf(),
        reason,
    };
    let frame = std::env::temp_dir().join(format!("ylgs-peer-{}.raw", std::process::id()));
    std::fs::write(&frame, &img.data).map_err(|source| EvalError::Io {
        path: frame.clone(),
        source,
    })?;
    let out = std::process::Command::new(python)
        .arg("scripts/ort_peer.py")
        .arg(model)
        .arg(&frame)
        .args([img.width, img.height, roi.x0, roi.y0, roi.size].map(|v| v.to_string()))
        .arg(runs.to_string())
        .arg(session.arg())
        .output()
        .map_err(|e| peer(format!("cannot run it: {e}", e = crate::util::Chain(&e))))?;
    // Best-effort cleanup of a temporary file.
    std::fs::remove_file(&frame).ok();
    if !out.status.success() {
        return Err(peer(String::from_utf8_lossy(&out.stderr).trim().to_owned()));
    }
    let v: serde_json::Value =
        serde_json::from_slice(&out.stdout).map_err(|e| peer(crate::util::chain(&e)))?;
    let timing = |key: &str| -> Result<StageTiming, EvalError> {
        let median = v[key]
            .as_f64()
            .ok_or_else(|| peer(format!("no {key} in its output")))?;
        Ok(StageTiming {
            median,
            p90: f64::NAN,
            p95: None,
            runs,
            unit: "ms",
        })
    };
    Ok((timing("median_ms")?, timing("run_only_ms")?))
}

/// Import + index of a 100 000-hole layout file, and one hole match.
fn layout_stages(
    runs: usize,
    details: &mut BTreeMap<String, StageTiming>,
) -> Result<(), EvalError> {
    use crate::layout::{generate, index};
    let layout = generate::triangular_pitch(4200.0, 25.0, 19.0);
    let idx = index::HoleIndex::new(&layout);
    let params = index::MatchParams::default();
    let mut k = 0usize;
    // 1000 matches per timed run: its milliseconds are µs per match.
    let t = time_stage(3, runs, || {
        for _ in 0..1000 {
            k = (k + 7919) % layout.holes.len();
            let h = &layout.holes[k];
            std::hint::black_box(index::match_hole(
                &layout,
                &idx,
                h.x_mm + 1.3,
                h.y_mm - 0.7,
                params,
            ));
        }
    });
    details.insert("layout_match_us".into(), StageTiming { unit: "us", ..t });
    Ok(())
}

/// `plant_sample_us`: the plant link's work per sample (20 a second, so at
/// most one per frame): the station status from a snapshot (the simulated
/// station's, as [`station_stage`] left it), the Modbus register image and
/// the MQTT status JSON. It runs on the plant's own threads; the engine's
/// only share is the event tap's copy of each event.
fn plant_stage(
    runs: usize,
    snap: &crate::engine::Snapshot,
    details: &mut BTreeMap<String, StageTiming>,
) {
    use crate::plant::view::StationStatus;
    // 1000 samples per timed run: its milliseconds are µs per sample.
    let t = time_stage(3, runs, || {
        for _ in 0..1000 {
            let st = StationStatus::from_snapshot(snap, true, "s1", 7);
            std::hint::black_box(st.input_registers());
            std::hint::black_box(serde_json::to_vec(&st).map(|v| v.len()).unwrap_or(0));
        }
    });
    details.insert("plant_sample_us".into(), StageTiming { unit: "us", ..t });
}

#[cfg(test)]
mod tests {
    use super::StageTiming;

    #[test]
    fn a_stage_timing_names_its_unit_in_its_keys() {
        let t = StageTiming {
            median: 3.9,
            p90: 4.5,
            p95: None,
            runs: 60,
            unit: "us",
        };
        let v = serde_json::to_value(&t).unwrap();
        assert_eq!(
            v,
            serde_json::json!({"median_us": 3.9, "p90_us": 4.5, "runs": 60})
        );
    }
}
