//! The `ylgs` binary's command line, run as a user would: help, progress,
//! errors, the README's examples, the emulators' links.

use crate::support;

use std::io::BufRead;
use std::path::Path;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use support::{run_json, run_ok, tmp, ylgs};

fn stderr_of(cmd: &mut Command) -> (bool, String) {
    let out = cmd.output().unwrap();
    (
        out.status.success(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

#[test]
fn info_reports_real_opencv_and_onnx_runtime() {
    let out = ylgs().args(["info", "--json"]).output().unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert!(
        v["opencv"].as_str().unwrap().starts_with("OpenCV 4."),
        "{v}"
    );
    // make test exports ORT_DYLIB_PATH to the library from PyPI's wheel.
    assert!(
        v["onnx_runtime"]
            .as_str()
            .unwrap()
            .starts_with("ONNX Runtime loaded"),
        "{v}"
    );
}

#[test]
fn missing_onnx_runtime_is_reported_not_fatal() {
    let out = ylgs()
        .args(["info"])
        .env("ORT_DYLIB_PATH", "/nonexistent/libonnxruntime.so")
        .output()
        .unwrap();
    assert!(out.status.success());
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(
        text.contains("ONNX Runtime unavailable: ORT_DYLIB_PATH names /nonexistent"),
        "{text}"
    );
}

#[test]
fn unknown_subcommand_fails_with_a_message() {
    let out = ylgs().arg("frobnicate").output().unwrap();
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("frobnicate"));
}

#[test]
fn help_lists_the_choices_and_shows_an_example() {
    for (args, must) in [
        (
            &["emulate", "rangefinder", "--help"][..],
            &["benewake", "jrt", "ascii", "Example", "--link"][..],
        ),
        (
            &["run", "--help"],
            &[
                "ylgs_paper_formula",
                "fused",
                "Run without a window",
                "Example",
            ],
        ),
        (
            &["eval", "--help"],
            &["flashlight", "fume", "avg_rmse_mm", "Example"],
        ),
        (&["probe", "rangefinder", "--help"], &["jrt", "Example"]),
        (&["layout", "report", "--help"], &["plate frame", "Example"]),
    ] {
        let out = run_ok(ylgs().args(args));
        let text = String::from_utf8_lossy(&out.stdout);
        for m in must {
            assert!(
                text.contains(m),
                "`ylgs {}` lacks {m:?}:\n{text}",
                args.join(" ")
            );
        }
    }
}

#[test]
fn choices_are_checked_by_name_and_the_text_names_still_work() {
    let (ok, err) = stderr_of(ylgs().args(["run", "--headless", "--scheme", "paper"]));
    assert!(!ok);
    assert!(err.contains("invalid value 'paper' for '--scheme"), "{err}");
    assert!(err.contains("ylgs_paper_formula"), "{err}");
    let (ok, err) = stderr_of(ylgs().args(["eval", "--conditions", "lab,smoke"]));
    assert!(!ok);
    assert!(err.contains("invalid value 'smoke'"), "{err}");
    assert!(err.contains("flashlight"), "{err}");
    // The snake-case scheme name of existing scripts, on a short fast run.
    let out = run_ok(ylgs().args([
        "run",
        "--headless",
        "--fast",
        "--json",
        "--seconds",
        "0.5",
        "--scheme",
        "ylgs_paper_formula",
    ]));
    let text = String::from_utf8_lossy(&out.stdout);
    let tip = text
        .lines()
        .map(|l| serde_json::from_str::<serde_json::Value>(l).unwrap())
        .find(|v| v["event"] == "tip")
        .unwrap_or_else(|| panic!("no tip line in {text}"));
    assert_eq!(tip["scheme"], "ylgs_paper_formula");
}

#[test]
fn a_missing_port_is_named_at_once() {
    for kind in ["rangefinder", "galvo"] {
        let t = Instant::now();
        let mut cmd = ylgs();
        cmd.args(["probe", kind, "--port", "/dev/nonexistent"]);
        if kind == "rangefinder" {
            // "At once": long before its timeout, whatever the load.
            cmd.args(["--timeout-s", "60"]);
        }
        let (ok, err) = stderr_of(&mut cmd);
        assert!(!ok);
        assert!(
            t.elapsed() < Duration::from_secs(10),
            "{kind}: the missing port was named only after {:?}",
            t.elapsed()
        );
        assert!(
            err.starts_with("ylgs: no such port: /dev/nonexistent"),
            "{err}"
        );
        assert_eq!(err.trim().lines().count(), 1, "{err}");
    }
}

#[test]
fn an_os_error_is_said_once() {
    let (ok, err) = stderr_of(ylgs().args(["info", "--station", "/nonexistent/station.toml"]));
    assert!(!ok);
    assert_eq!(
        err.trim(),
        "ylgs: cannot read /nonexistent/station.toml: No such file or directory (os error 2)"
    );
    let (ok, err) = stderr_of(ylgs().args([
        "run",
        "--headless",
        "--seconds",
        "1",
        "--journal",
        "/nonexistent/dir/welds.jsonl",
    ]));
    assert!(!ok);
    let last = err.trim().lines().last().unwrap_or_default();
    assert_eq!(last.matches("(os error 2)").count(), 1, "{err}");
    assert!(last.contains("/nonexistent/dir/welds.jsonl"), "{err}");
}

#[test]
fn the_window_without_a_display_says_so_in_one_sentence() {
    let (ok, err) = stderr_of(
        ylgs()
            .arg("gui")
            .env_remove("DISPLAY")
            .env_remove("WAYLAND_DISPLAY")
            .env_remove("WAYLAND_SOCKET"),
    );
    assert!(!ok);
    assert_eq!(err.trim().lines().count(), 1, "{err}");
    assert!(err.starts_with("ylgs: no display"), "{err}");
    assert!(!err.contains(".cargo") && !err.contains(".rs:"), "{err}");
}

/// Starts an emulator with `--link`, waits for its port, signals it and
/// checks that it exits and takes its link with it.
fn emulator_link_goes_with(signal: &str) {
    let link = tmp("cli", &format!("link-{signal}"));
    std::fs::remove_file(&link).ok();
    let mut child = ylgs()
        .args(["emulate", "galvo", "--link"])
        .arg(&link)
        .stdout(Stdio::piped())
        .spawn()
        .unwrap();
    let mut line = String::new();
    std::io::BufReader::new(child.stdout.take().unwrap())
        .read_line(&mut line)
        .unwrap();
    assert_eq!(
        std::fs::read_link(&link).unwrap(),
        Path::new(line.trim()),
        "the link points at the printed pty"
    );
    let status = Command::new("kill")
        .args([&format!("-{signal}"), &child.id().to_string()])
        .status()
        .unwrap();
    assert!(status.success());
    let mut exit = None;
    support::wait_for(
        &format!("the emulator to exit on SIG{signal}"),
        Duration::from_secs(30),
        || {
            exit = child.try_wait().unwrap();
            exit.is_some()
        },
    );
    let exit = exit.unwrap();
    assert!(exit.success(), "{exit:?}");
    assert!(
        std::fs::symlink_metadata(&link).is_err(),
        "SIG{signal} left {} behind",
        link.display()
    );
}

#[test]
fn an_emulator_removes_its_link_on_sigterm_and_sigint() {
    emulator_link_goes_with("TERM");
    emulator_link_goes_with("INT");
}

#[test]
fn the_readme_snapshot_shows_the_spot_the_stickers_and_the_tags() {
    // README: `ylgs snapshot --out f.png --time 5`, then the detectors on it.
    let f = tmp("cli", "snapshot.png");
    run_ok(ylgs().args(["snapshot", "--time", "5", "--out"]).arg(&f));
    let detect = |what: &str, key: &str| {
        let v = run_json(ylgs().args(["detect", what, "--json", "--image"]).arg(&f));
        v[key].as_array().unwrap().len()
    };
    assert_eq!(detect("spot", "detections"), 1, "one laser spot");
    assert_eq!(detect("color", "markers"), 4, "four blue stickers");
    assert_eq!(detect("aruco", "markers"), 2, "two ArUco tags");
    let v = run_json(
        ylgs()
            .args([
                "detect",
                "spot",
                "--detector",
                "classic",
                "--json",
                "--image",
            ])
            .arg(&f),
    );
    assert_eq!(v["detections"].as_array().unwrap().len(), 1, "{v}");
}

#[test]
fn progress_goes_to_stderr_and_stdout_stays_json() {
    let out_dir = tmp("cli", "dataset");
    std::fs::remove_dir_all(&out_dir).ok();
    let out = run_ok(
        ylgs()
            .args(["dataset", "--n", "3", "--size", "64", "--out"])
            .arg(&out_dir),
    );
    let summary: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(summary["images"], 3);
    let err = String::from_utf8_lossy(&out.stderr);
    // Not a terminal: plain lines, the last one at the end of the work.
    assert!(err.contains("dataset: images: 0/3"), "{err}");
    assert!(err.contains("dataset: images: 3/3"), "{err}");
    assert!(!err.contains('\r'), "no bar drawn off a terminal: {err:?}");
    std::fs::remove_dir_all(&out_dir).ok();
}

#[test]
fn eval_json_names_the_detector_once_and_reports_progress() {
    let out = run_ok(ylgs().args([
        "eval",
        "--reps",
        "1",
        "--conditions",
        "lab",
        "--distances",
        "1.0",
        "--json",
    ]));
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let detector = v["spot_detector"].as_str().unwrap();
    assert!(
        detector.starts_with("YOLO (") || detector.starts_with("classic"),
        "{detector}"
    );
    assert!(v["schemes"]["color"]["avg_rmse_mm"].is_number(), "{v}");
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("eval: trials: 3/3"), "{err}");
}

#[test]
fn the_weld_report_names_the_frame_of_each_column() {
    let csv = tmp("cli", "plate.csv");
    run_ok(
        ylgs()
            .args(["layout", "generate", "rings", "--rings", "1", "--out"])
            .arg(&csv),
    );
    let journal = tmp("cli", "welds.jsonl");
    std::fs::remove_file(&journal).ok();
    let (mut j, _) = ylgs::layout::journal::Journal::open(&journal).unwrap();
    j.append(ylgs::layout::journal::WeldRecord {
        hole_id: "1".into(),
        time: "2025-12-06T05:46:40.000Z".into(),
        station_time_s: None,
        job: None,
        operator: None,
        layout: None,
        station: None,
        calibrations: Vec::new(),
        tip_in_plate_mm: None,
        tip_in_cam_mm: [10.0, -5.0, 1200.0],
        distance_mm: None,
        sigma_mm: 0.8,
        scheme: "ylgs".into(),
        unverified: false,
        recording: None,
        note: None,
    })
    .unwrap();
    drop(j);
    let out = run_ok(
        ylgs()
            .args(["layout", "report", "--layout"])
            .arg(&csv)
            .arg("--journal")
            .arg(&journal),
    );
    let text = String::from_utf8(out.stdout).unwrap();
    let header = text.lines().next().unwrap();
    assert_eq!(
        header,
        "sequence,id,hole_x_plate_mm,hole_y_plate_mm,welds,first_weld_unix_s,\
         last_tip_x_cam_mm,last_tip_y_cam_mm,last_tip_z_cam_mm,last_sigma_mm,scheme"
    );
    assert!(text.contains(",10.00,-5.00,1200.00,0.80,ylgs"), "{text}");
    assert!(text.contains(",1,1765000000.000,"), "{text}");
}
