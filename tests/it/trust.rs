//! A station you can trust at a glance (issue 19), end to end through the
//! binary: an absent camera is reported lost at once and the engine keeps
//! publishing; a corrupt calibration is named in the first JSON line and
//! every weld it records is unverified.

use crate::support;

use std::path::Path;
use std::process::Stdio;
use std::time::Duration;

use serde_json::Value;

const STATION: &str = include_str!("../../calib/sim-station.toml");

/// Runs `ylgs run --headless --json` with `args`; every stdout line with the
/// wall time it arrived (since the first line), and the exit status.
fn headless(args: &[&str]) -> (Vec<(Duration, Value)>, std::process::ExitStatus) {
    let mut run = support::JsonLines::spawn(
        support::ylgs()
            .args(["run", "--headless", "--json"])
            .args(args)
            .stderr(Stdio::null()),
    );
    let lines: Vec<(Duration, Value)> = run.lines.iter().collect();
    let t0 = lines.first().map_or(Duration::ZERO, |l| l.0);
    let lines = lines.into_iter().map(|(t, v)| (t - t0, v)).collect();
    (lines, run.child.wait().unwrap())
}

fn event(v: &Value) -> &str {
    v["event"].as_str().unwrap_or("")
}

#[test]
#[ignore = "end-to-end: make test runs it"]
fn an_absent_camera_is_lost_at_once_and_the_engine_keeps_publishing() {
    let station = support::tmp("trust-camera", "station.toml");
    std::fs::write(
        &station,
        STATION.replace(
            "camera = \"sim\"",
            "camera = \"opencv\"\ncamera_source = \"/nonexistent/cam.avi\"",
        ),
    )
    .unwrap();
    let calib = support::tmp("trust-camera", "calib");
    let (lines, status) = headless(&[
        "--seconds",
        "5",
        "--station",
        station.to_str().unwrap(),
        "--calib-dir",
        calib.to_str().unwrap(),
    ]);
    assert!(status.success(), "{status:?}");
    // Measured in the station's own time (`at_s`), not in when the lines
    // reached this test: a loaded machine delays the pipe, not the engine.
    let at_s = |v: &Value| v["at_s"].as_f64();
    let k_lost = lines
        .iter()
        .position(|(_, v)| event(v) == "device_lost" && v["device"] == "camera")
        .unwrap_or_else(|| panic!("no device_lost for the camera: {lines:?}"));
    let lost = &lines[k_lost];
    let before = lines[..k_lost]
        .iter()
        .filter_map(|(_, v)| at_s(v))
        .fold(0.0, f64::max);
    assert!(
        before < 2.0,
        "the camera was said lost only after {before} s of the run"
    );
    assert!(
        lost.1["message"]
            .as_str()
            .unwrap()
            .contains("/nonexistent/cam.avi"),
        "{}",
        lost.1
    );
    // A line at least once a second until the end.
    let periodic: Vec<f64> = lines
        .iter()
        .filter(|(_, v)| matches!(event(v), "tip" | "heartbeat"))
        .filter_map(|(_, v)| at_s(v))
        .collect();
    assert!(periodic.len() >= 5, "{periodic:?}");
    for w in periodic.windows(2) {
        assert!(
            w[1] - w[0] <= 1.0,
            "a gap of {} s between lines: {periodic:?}",
            w[1] - w[0]
        );
    }
    let heartbeat = lines
        .iter()
        .rev()
        .find(|(_, v)| event(v) == "heartbeat")
        .unwrap();
    assert_eq!(heartbeat.1["devices"]["camera"]["state"], "reconnecting");
    assert_eq!(heartbeat.1["devices"]["galvo"]["state"], "simulated");
    assert_eq!(lines.last().map(|(_, v)| event(v)), Some("summary"));
}

fn copy_calibrations(from: &Path, to: &Path) {
    std::fs::create_dir_all(to).unwrap();
    for f in [
        "camera.yaml",
        "range.toml",
        "galvo.toml",
        "tool.toml",
        "plate.toml",
    ] {
        let src = from.join(f);
        if src.exists() {
            std::fs::copy(&src, to.join(f)).unwrap();
        }
    }
}

#[test]
#[ignore = "end-to-end: make test runs it"]
fn a_corrupt_galvo_calibration_is_named_first_and_its_welds_are_unverified() {
    let calib = support::tmp("trust-galvo", "calib");
    copy_calibrations(Path::new("calib"), &calib);
    std::fs::write(calib.join("galvo.toml"), "schema_version = 1\n[mount\n").unwrap();
    let (lines, status) = headless(&[
        "--fast",
        "--seconds",
        "12",
        "--calib-dir",
        calib.to_str().unwrap(),
    ]);
    assert!(status.success(), "{status:?}");
    let first = &lines[0].1;
    assert_eq!(event(first), "calibration", "{first}");
    let names: Vec<&str> = first["uncalibrated"]
        .as_array()
        .unwrap()
        .iter()
        .filter_map(Value::as_str)
        .collect();
    assert!(names.contains(&"galvo"), "{first}");
    assert!(
        first["problems"].to_string().contains("galvo.toml"),
        "{first}"
    );
    let welds: Vec<&Value> = lines
        .iter()
        .map(|(_, v)| v)
        .filter(|v| event(v) == "weld_recorded")
        .collect();
    assert!(!welds.is_empty(), "no weld in 12 s of station time");
    assert!(welds.iter().all(|w| w["unverified"] == true), "{welds:?}");
    assert!(
        lines
            .iter()
            .any(|(_, v)| event(v) == "alarm" && v["kind"] == "uncalibrated"),
        "no uncalibrated alarm"
    );
}
