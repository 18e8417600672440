//! Recordings (`--record FILE.mcap`) and their replay: a reader nobody
//! here wrote (Python's `mcap` package, OpenCV for the images) reads every
//! message; `ylgs replay` names the same welds in the same order; a file cut
//! off mid-write still reads up to its last whole chunk; rotation makes
//! parts that are each a valid file.

use std::path::Path;

use serde_json::Value;

use crate::support::{self, calibrated_station, run_ok, tmp_dir, ylgs};

/// The JSON lines a command printed.
fn lines(out: &std::process::Output) -> Vec<Value> {
    String::from_utf8_lossy(&out.stdout)
        .lines()
        .filter_map(|l| serde_json::from_str(l).ok())
        .collect()
}

/// The holes of the `weld_recorded` lines, with their station times.
fn welds(lines: &[Value]) -> Vec<(String, f64)> {
    lines
        .iter()
        .filter(|v| v["event"] == "weld_recorded")
        .map(|v| {
            (
                v["hole"].as_str().unwrap().to_owned(),
                v["at_s"].as_f64().unwrap(),
            )
        })
        .collect()
}

/// What `tests/tools/read_mcap.py` found in a file.
fn python_read(py: &Path, file: &Path, stream: bool) -> Value {
    let mut cmd = std::process::Command::new(py);
    cmd.arg(support::repo("tests/tools/read_mcap.py")).arg(file);
    if stream {
        cmd.arg("--stream");
    }
    let out = run_ok(&mut cmd);
    serde_json::from_slice(&out.stdout).unwrap()
}

fn replay(file: &Path) -> std::process::Output {
    run_ok(ylgs().arg("replay").arg(file).args(["--json", "--fast"]))
}

#[test]
#[ignore = "end-to-end: make test runs it"]
fn a_recorded_run_reads_in_python_and_replays_to_the_same_welds() {
    let Some(py) =
        support::test_python("a_recorded_run_reads_in_python_and_replays_to_the_same_welds")
    else {
        return;
    };
    let cal = calibrated_station();
    let dir = tmp_dir("recording");
    let file = dir.join("session.mcap");
    let journal = dir.join("welds.jsonl");
    std::fs::remove_file(&journal).ok();
    let live = run_ok(
        ylgs()
            .args(["run", "--headless", "--fast", "--seconds", "30", "--json"])
            .args(["--calib-dir", cal.dir_str()])
            .arg("--record")
            .arg(&file)
            .arg("--journal")
            .arg(&journal),
    );
    let live = lines(&live);
    let live_welds = welds(&live);
    assert!(
        live_welds.len() >= 3,
        "a 30 s run welds a few holes: {live_welds:?}"
    );
    let summary = live.last().unwrap();
    let rec = &summary["recording"];
    assert_eq!(rec["drops"], 0, "{summary}");
    assert_eq!(rec["parts"], 1, "{summary}");
    // The journal names the recording.
    let journal_text = std::fs::read_to_string(&journal).unwrap();
    assert!(journal_text.contains("session.mcap"), "{journal_text}");

    let (total, images) = assert_python_reads(&py, &file, rec, live_welds.len());

    // The replay: the unchanged engine on the recorded device calls.
    let out = replay(&file);
    let rl = lines(&out);
    assert_eq!(
        welds(&rl),
        live_welds,
        "the replay's welds are the live run's, in order"
    );
    // Line for line, the same weld records (less the simulator's truth).
    let weld_lines = |v: &[Value]| -> Vec<Value> {
        v.iter()
            .filter(|l| l["event"] == "weld_recorded")
            .map(|l| {
                let mut l = l.clone();
                let o = l.as_object_mut().unwrap();
                o.remove("truth_hole");
                o.remove("truth_error_mm");
                l
            })
            .collect()
    };
    assert_eq!(weld_lines(&rl), weld_lines(&live), "bit for bit");
    let rs = rl.last().unwrap();
    assert_eq!(
        rs["replay"]["desyncs"], 0,
        "the engine took the recorded path: {rs}"
    );
    assert_eq!(rs["replay"]["frames"].as_u64(), Some(images), "{rs}");
    assert!(rs["replay"]["problem"].is_null(), "{rs}");

    // The frame at a time, as an image OpenCV reads.
    let png = dir.join("at.png");
    let out = run_ok(
        ylgs()
            .arg("replay")
            .arg(&file)
            .args(["--at", "12.5", "--out"])
            .arg(&png),
    );
    let v: Value = serde_json::from_slice(&out.stdout).unwrap();
    let at = v["at_s"].as_f64().unwrap();
    assert!((12.5..13.0).contains(&at), "{v}");
    let img = ylgs::vision::image_io::read_image(&png).unwrap();
    assert_eq!((img.width, img.height), (1280, 720));
    let out = ylgs()
        .arg("replay")
        .arg(&file)
        .args(["--at", "99", "--out"])
        .arg(&png)
        .output()
        .unwrap();
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("no frame at or after 99"));

    assert_a_cut_file_reads_up_to_the_cut(&py, &file, total, &live_welds);
}

#[test]
#[ignore = "end-to-end: make test runs it"]
fn rotation_by_time_makes_parts_that_are_each_a_valid_file_and_replay_as_one() {
    let Some(py) = support::test_python("rotation_by_time_makes_parts_that_are_each_a_valid_file")
    else {
        return;
    };
    let dir = tmp_dir("recording-parts");
    for f in std::fs::read_dir(&dir).unwrap() {
        std::fs::remove_file(f.unwrap().path()).ok();
    }
    let file = dir.join("r.mcap");
    let nocal = dir.join("no-calib");
    let live = run_ok(
        ylgs()
            .args(["run", "--headless", "--fast", "--seconds", "5", "--json"])
            .arg("--calib-dir")
            .arg(&nocal)
            .arg("--record")
            .arg(&file)
            .args(["--record-split-s", "1.5"]),
    );
    let live = lines(&live);
    let parts = live.last().unwrap()["recording"]["parts"].as_u64().unwrap();
    assert!(parts >= 3, "5 s split every 1.5 s: {parts} parts");
    let mut images = 0;
    for k in 0..parts {
        let p = ylgs::record::part_path(&file, k);
        assert!(p.is_file(), "{}", p.display());
        let v = python_read(&py, &p, false);
        let n = v["topics"]["/camera/image"].as_u64().unwrap_or(0);
        assert!(n > 0, "part {k} holds frames: {v}");
        assert_eq!(v["metadata"]["ylgs.session"]["part"], k.to_string(), "{v}");
        assert!(
            v["attachments"]
                .as_array()
                .unwrap()
                .iter()
                .any(|a| a == "station.toml"),
            "{v}"
        );
        images += n;
    }
    let out = replay(&file);
    let rs = lines(&out).last().cloned().unwrap();
    assert_eq!(rs["replay"]["parts"].as_u64(), Some(parts), "{rs}");
    assert_eq!(rs["replay"]["frames"].as_u64(), Some(images), "{rs}");
    assert_eq!(rs["replay"]["desyncs"], 0, "{rs}");
}

#[test]
fn replay_refuses_a_file_that_is_not_a_recording_in_one_sentence() {
    let dir = tmp_dir("recording-bad");
    let bad = dir.join("not.mcap");
    std::fs::write(&bad, b"this is not an MCAP file").unwrap();
    let out = ylgs().arg("replay").arg(&bad).output().unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(err.trim().lines().count(), 1, "{err}");
    assert!(err.contains("not.mcap"), "{err}");
    let out = ylgs()
        .args(["replay", "/nonexistent/x.mcap"])
        .output()
        .unwrap();
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("/nonexistent/x.mcap"));
}

/// Python's reader on a whole recording: every message, the images through
/// the file's own protobuf schema and OpenCV, the JSON channels, the
/// attachments and metadata. Returns (messages, images).
fn assert_python_reads(py: &Path, file: &Path, rec: &Value, welds: usize) -> (u64, u64) {
    let v = python_read(py, file, false);
    let topics = v["topics"].as_object().unwrap();
    let total: u64 = topics.values().map(|n| n.as_u64().unwrap()).sum();
    assert_eq!(Some(total), v["summary_messages"].as_u64(), "{v}");
    assert_eq!(
        rec["messages"].as_u64(),
        Some(total + 1),
        "every message and the devices' record: {v}"
    );
    let images = topics["/camera/image"].as_u64().unwrap();
    assert!(images >= 100, "{v}");
    assert_eq!(v["images_decoded"].as_u64(), Some(images), "{v}");
    assert_eq!(v["image_shape"], serde_json::json!([720, 1280, 3]), "{v}");
    assert_eq!(
        v["schemas"]["/camera/image"][0], "foxglove.CompressedImage",
        "{v}"
    );
    assert_eq!(v["compression"], serde_json::json!(["zstd"]), "{v}");
    assert_eq!(v["json_errors"], 0, "{v}");
    for t in [
        "/events",
        "/rangefinder",
        "/galvo",
        "/engine/estimate",
        "/detections",
    ] {
        assert!(
            topics.get(t).and_then(Value::as_u64).unwrap_or(0) > 0,
            "{t}: {v}"
        );
    }
    let events: Vec<&str> = v["events"]
        .as_array()
        .unwrap()
        .iter()
        .filter_map(Value::as_str)
        .collect();
    assert_eq!(events.first(), Some(&"calibration"), "{events:?}");
    let recorded_welds = events.iter().filter(|e| **e == "weld_recorded").count();
    assert_eq!(recorded_welds, welds, "{events:?}");
    let att: Vec<&str> = v["attachments"]
        .as_array()
        .unwrap()
        .iter()
        .filter_map(Value::as_str)
        .collect();
    for a in [
        "station.toml",
        "layout.csv",
        "calib/camera.yaml",
        "calib/galvo.toml",
    ] {
        assert!(att.contains(&a), "{a} attached: {att:?}");
    }
    let meta = &v["metadata"]["ylgs.recording"];
    assert_eq!(meta["drops"], "0", "{v}");
    assert_eq!(
        meta["frames"].as_str().map(|s| s.parse::<u64>().unwrap()),
        Some(images),
        "{v}"
    );
    assert!(
        meta["image_source"]
            .as_str()
            .unwrap()
            .contains("not re-encoded"),
        "{v}"
    );

    (total, images)
}

/// A recording cut off mid-write (as by kill -9) still reads up to the
/// cut, in Python's streaming reader and in `ylgs replay`.
fn assert_a_cut_file_reads_up_to_the_cut(
    py: &Path,
    file: &Path,
    total: u64,
    live_welds: &[(String, f64)],
) {
    let cut = file.with_file_name("cut.mcap");
    let bytes = std::fs::read(file).unwrap();
    std::fs::write(&cut, &bytes[..bytes.len() * 3 / 5]).unwrap();
    let s = python_read(py, &cut, true);
    let n = s["messages"].as_u64().unwrap();
    assert!(s["error"].is_string(), "the reader meets the cut: {s}");
    assert!(n > total / 3 && n < total, "{s} of {total}");
    assert!(s["images"].as_u64().unwrap() > 100, "{s}");
    let out = replay(&cut);
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("cut off"), "{err}");
    let cut_welds = welds(&lines(&out));
    assert!(
        !cut_welds.is_empty() && cut_welds.len() < live_welds.len(),
        "{cut_welds:?}"
    );
    assert_eq!(
        cut_welds[..],
        live_welds[..cut_welds.len()],
        "the cut replay's welds are the live run's first"
    );
}

#[test]
fn commands_sent_during_a_recording_are_replayed_before_the_same_frame() {
    use ylgs::engine::{Command, pipeline::Scheme};
    let dir = tmp_dir("recording-commands");
    let file = dir.join("commands.mcap");
    let (rec, thread) = ylgs::record::start(ylgs::record::RecordOptions {
        path: Some(file.clone()),
        max_bytes: None,
        split_ns: None,
        attachments: vec![ylgs::record::Attachment {
            name: "station.toml".into(),
            media_type: "application/toml".into(),
            data: ylgs::config::DEFAULT_SIM_TOML.as_bytes().to_vec(),
        }],
        session: vec![("scheme".into(), "ylgs".into())],
        clips: None,
    })
    .unwrap();
    let mut config = ylgs::config::StationConfig::default_sim().unwrap();
    config.sim.realtime = false;
    let engine =
        ylgs::engine::launch_recorded(config, dir.join("no-calib"), Box::new(|| {}), Some(rec))
            .unwrap();
    let at = |s: f64| {
        support::wait_for("station time", std::time::Duration::from_secs(60), || {
            engine.latest().is_some_and(|x| x.clock.as_secs_f64() >= s)
        });
    };
    at(1.5);
    engine.send(Command::SelectScheme(Scheme::Aruco));
    at(3.0);
    engine.send(Command::AcknowledgeAlarms);
    engine.send(Command::SelectScheme(Scheme::Ylgs));
    at(4.5);
    drop(engine);
    thread
        .finish_within(std::time::Duration::from_secs(10))
        .unwrap();
    let out = replay(&file);
    let l = lines(&out);
    let rs = l.last().unwrap();
    // Off the laser loop and back: without the commands the replayed
    // engine would make other galvo and rangefinder calls.
    assert_eq!(rs["replay"]["desyncs"], 0, "{rs}");
    let schemes: Vec<&str> = l
        .iter()
        .filter(|v| v["event"] == "tip")
        .filter_map(|v| v["scheme"].as_str())
        .collect();
    assert!(schemes.contains(&"aruco"), "{schemes:?}");
    assert_eq!(schemes.last(), Some(&"ylgs"), "{schemes:?}");
}

#[test]
#[ignore = "end-to-end: make test runs it"]
fn each_weld_writes_a_clip_the_journal_names_and_the_clip_replays_to_that_hole() {
    let cal = calibrated_station();
    let dir = tmp_dir("recording-clips");
    let clips = dir.join("clips");
    std::fs::remove_dir_all(&clips).ok();
    let journal = dir.join("welds.jsonl");
    std::fs::remove_file(&journal).ok();
    let live = run_ok(
        ylgs()
            .args(["run", "--headless", "--fast", "--seconds", "12", "--json"])
            .args(["--calib-dir", cal.dir_str()])
            .arg("--journal")
            .arg(&journal)
            .arg("--weld-clips")
            .arg(&clips),
    );
    let live = lines(&live);
    let live_welds = welds(&live);
    assert!(live_welds.len() >= 2, "12 s weld two holes: {live_welds:?}");
    // Each journal record names its clip, whose bytes hash to the record's SHA-256.
    let text = std::fs::read_to_string(&journal).unwrap();
    let records: Vec<Value> = text
        .lines()
        .map(|l| serde_json::from_str::<Value>(l).unwrap())
        .filter(|v| v["kind"] == "weld")
        .collect();
    assert_eq!(records.len(), live_welds.len(), "{text}");
    for (r, (hole, _)) in records.iter().zip(&live_welds) {
        assert_eq!(r["hole_id"], hole.as_str());
        let file = std::path::PathBuf::from(r["clip"]["file"].as_str().unwrap());
        let bytes = std::fs::read(&file).unwrap();
        assert_eq!(
            r["clip"]["sha256"].as_str().unwrap(),
            ylgs::util::sha256_hex(&bytes),
            "{}",
            file.display()
        );
    }
    let n = std::fs::read_dir(&clips).unwrap().count();
    assert_eq!(n, live_welds.len(), "one clip per weld");
    let summary = live.last().unwrap();
    assert_eq!(summary["recording"]["clips"], live_welds.len(), "{summary}");
    // The chain still verifies with the clip fields in it.
    run_ok(ylgs().args(["journal", "verify"]).arg(&journal));
    // Replaying the second weld's clip names that weld's hole, once.
    let clip = records[1]["clip"]["file"].as_str().unwrap();
    // A reader nobody here wrote opens the clip: its frames, its weld's seconds.
    if let Some(py) = support::test_python("each_weld_writes_a_clip (Python's mcap reader)") {
        let v = python_read(&py, Path::new(clip), false);
        let frames = v["topics"]["/camera/image"].as_u64().unwrap_or(0);
        assert!((60..=100).contains(&frames), "3 s at 30 fps: {v}");
        assert_eq!(
            v["metadata"]["ylgs.session"]["clip_hole"],
            live_welds[1].0.as_str(),
            "{v}"
        );
    }
    let out = replay(Path::new(clip));
    let replayed = welds(&lines(&out));
    assert_eq!(replayed.len(), 1, "{replayed:?}");
    assert_eq!(replayed[0].0, live_welds[1].0, "the clip replays its weld");
    assert!(
        (replayed[0].1 - live_welds[1].1).abs() < 0.1,
        "at its arc start: {replayed:?} vs {live_welds:?}"
    );
    // The report lists the clips.
    let csv = dir.join("report.csv");
    let layout = dir.join("layout.csv");
    std::fs::write(
        &layout,
        ylgs::layout::csv_io::layout_csv(
            &ylgs::config::StationConfig::default_sim()
                .unwrap()
                .plate
                .layout
                .build(),
        )
        .unwrap(),
    )
    .unwrap();
    let report = ylgs()
        .args(["report", "--layout"])
        .arg(&layout)
        .arg("--journal")
        .arg(&journal)
        .arg("--out")
        .arg(&csv)
        .output()
        .unwrap();
    let report_text = std::fs::read_to_string(&csv).unwrap_or_default();
    assert!(
        report_text.contains(clip),
        "{report_text}\n{}",
        String::from_utf8_lossy(&report.stderr)
    );
}

#[test]
fn the_window_refuses_to_replay_a_file_that_is_not_a_recording_in_one_sentence() {
    use ylgs::engine::{Command, Event};
    let dir = tmp_dir("recording-bad-window");
    let bad = dir.join("layout.mcap");
    std::fs::write(&bad, b"id,x_mm,y_mm\n1,0,0\n").unwrap();
    let mut config = ylgs::config::StationConfig::default_sim().unwrap();
    config.sim.realtime = false;
    let engine = ylgs::engine::launch(config, dir.join("no-calib"), Box::new(|| {})).unwrap();
    for file in [bad.clone(), dir.join("missing.mcap")] {
        engine.send(Command::OpenReplay(file.clone()));
        let reason = loop {
            match engine
                .events()
                .recv_timeout(std::time::Duration::from_secs(30))
                .unwrap()
            {
                Event::ReplayFailed { reason, .. } => break reason,
                Event::ReplayOpened { file } => panic!("{file} opened"),
                _ => {}
            }
        };
        assert!(reason.contains(&file.display().to_string()), "{reason}");
        assert!(!reason.contains('\n'), "{reason}");
        assert!(
            engine.replay().is_none(),
            "the window shows the live station"
        );
    }
    assert!(engine.latest().is_some_and(|s| s.session.replay.is_none()));
}
