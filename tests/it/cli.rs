//! The `ylgs` binary's command line, run as a user would: help, progress,
//! errors, the README's examples, the emulators' links.

use crate::support;

use std::path::Path;
use std::process::Command;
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
    let (mut child, pty) = support::emulator(&["galvo", "--link", link.to_str().unwrap()]);
    assert_eq!(
        std::fs::read_link(&link).unwrap(),
        Path::new(&pty),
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

/// A journal of one weld of hole "1" (σ `sigma_mm`) on a one-ring layout
/// generated into the folder of `tag`: (layout, journal).
fn one_weld(tag: &str, sigma_mm: f64) -> (std::path::PathBuf, std::path::PathBuf) {
    let csv = tmp(tag, "plate.csv");
    run_ok(
        ylgs()
            .args(["layout", "generate", "rings", "--rings", "1", "--out"])
            .arg(&csv),
    );
    let (layout, _) = ylgs::layout::csv_io::read_layout(&csv).unwrap();
    let journal = tmp(tag, "welds.jsonl");
    std::fs::remove_file(&journal).ok();
    let (mut j, _) = ylgs::layout::journal::Journal::open(&journal).unwrap();
    j.append(ylgs::layout::journal::WeldRecord {
        hole_id: "1".into(),
        time: "2025-12-06T05:46:40.000Z".into(),
        station_time_s: None,
        job: None,
        operator: None,
        layout: Some(layout.identity()),
        station: None,
        calibrations: Vec::new(),
        tip_in_plate_mm: None,
        tip_in_cam_mm: [10.0, -5.0, 1200.0],
        distance_mm: Some(0.4),
        sigma_mm,
        scheme: ylgs::kinds::Scheme::Aruco,
        unverified: false,
        recording: None,
        clip: None,
        note: None,
        quality: Default::default(),
    })
    .unwrap();
    (csv, journal)
}

#[test]
fn one_weld_report_with_its_documented_columns_and_an_alias() {
    let (layout, journal) = one_weld("cli-report", 0.8);
    let csv = tmp("cli-report", "report.csv");
    let out = run_ok(
        ylgs()
            .arg("report")
            .arg("--layout")
            .arg(&layout)
            .arg("--journal")
            .arg(&journal)
            .arg("--out")
            .arg(&csv),
    );
    let said = String::from_utf8_lossy(&out.stdout);
    assert!(said.contains("7 holes: 1 welded, 6 missing"), "{said}");
    let text = std::fs::read_to_string(&csv).unwrap();
    let header = text.lines().next().unwrap();
    let columns = "sequence,id,x_mm,y_mm,diameter_mm,state,welds,first_weld,last_weld,\
                   distance_mm,sigma_mm,scheme,why,clips,work_angle_deg,standoff_mm,arc_s,\
                   within_procedure,outside_procedure";
    assert_eq!(header, columns);
    assert!(
        text.lines()
            .nth(1)
            .unwrap()
            .starts_with("0,1,0.000,0.000,19.000,welded,1,"),
        "{text}"
    );
    // Every column is documented.
    let doc = std::fs::read_to_string(support::repo("docs/protocols/report.md")).unwrap();
    for c in columns.split(',') {
        assert!(
            doc.contains(&format!("`{c}`")),
            "{c} is not in docs/protocols/report.md"
        );
    }
    // `ylgs layout report` is the same command: the same CSV (on stdout
    // without --out), and it is not listed beside `check` and `generate`.
    let alias = run_ok(
        ylgs()
            .args(["layout", "report", "--layout"])
            .arg(&layout)
            .arg("--journal")
            .arg(&journal),
    );
    assert_eq!(String::from_utf8_lossy(&alias.stdout), text);
    let help = run_ok(ylgs().args(["layout", "--help"]));
    assert!(!String::from_utf8_lossy(&help.stdout).contains("report  "));
}

#[test]
fn the_pdf_says_why_a_hole_is_suspect_as_the_csv_does() {
    let (layout, journal) = one_weld("cli-suspect", 2.5);
    let csv = tmp("cli-suspect", "report.csv");
    let pdf = tmp("cli-suspect", "report.pdf");
    for out in [&csv, &pdf] {
        let said = run_ok(
            ylgs()
                .arg("report")
                .arg("--layout")
                .arg(&layout)
                .arg("--journal")
                .arg(&journal)
                .arg("--out")
                .arg(out),
        );
        let said = String::from_utf8_lossy(&said.stdout);
        assert!(
            said.contains("Suspect: 1 with the tip's σ above the 2 mm tolerance"),
            "{said}"
        );
    }
    let rows = std::fs::read_to_string(&csv).unwrap();
    assert!(
        rows.lines().nth(1).unwrap().ends_with(
            ",suspect,1,2025-12-06T05:46:40.000Z,2025-12-06T05:46:40.000Z,0.40,2.50,aruco,σ 2.50 mm,,,,,,"
        ),
        "{rows}"
    );
    let text = run_ok(Command::new("pdftotext").arg("-layout").arg(&pdf).arg("-"));
    let text = String::from_utf8_lossy(&text.stdout);
    assert!(text.contains("Suspect: 1 with the tip"), "{text}");
    let row = text
        .lines()
        .find(|l| l.contains("suspect") && l.contains("aruco"))
        .unwrap_or_else(|| panic!("no suspect row in {text}"));
    assert!(row.contains("σ 2.50 mm"), "{row}");
}

#[test]
fn a_layout_that_cannot_be_read_is_one_sentence() {
    let out = ylgs()
        .args(["layout", "check", "nope.csv"])
        .output()
        .unwrap();
    assert!(!out.status.success());
    assert!(
        out.stdout.is_empty(),
        "{}",
        String::from_utf8_lossy(&out.stdout)
    );
    assert_eq!(
        String::from_utf8_lossy(&out.stderr).trim(),
        "ylgs: cannot read the layout nope.csv: No such file or directory (os error 2)"
    );
    // Where a command reads the layout, the same cause without "line 0".
    let (ok, err) =
        stderr_of(ylgs().args(["report", "--layout", "nope.csv", "--journal", "j.jsonl"]));
    assert!(!ok);
    assert_eq!(
        err.trim(),
        "ylgs: nope.csv: cannot read the file: No such file or directory (os error 2)"
    );
}

#[test]
fn info_names_a_calibration_folder_that_is_not_there() {
    let (ok, err) = stderr_of(ylgs().args(["info", "--calib-dir", "/does/not/exist"]));
    assert!(!ok);
    assert_eq!(err.trim().lines().count(), 1, "{err}");
    assert!(
        err.starts_with("ylgs: calibration folder /does/not/exist does not exist"),
        "{err}"
    );
    // The default folder missing (a fresh clone): said, and info goes on.
    let empty = support::tmp_dir("cli-no-calib");
    let out = run_ok(ylgs().arg("info").current_dir(&empty));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("warning: calibration folder calib does not exist"),
        "{err}"
    );
    assert!(String::from_utf8_lossy(&out.stdout).contains("Calibration in force"));
}

#[test]
fn a_subcommand_that_does_not_exist_is_suggested_only_a_near_one() {
    let (ok, err) = stderr_of(ylgs().arg("playback"));
    assert!(!ok);
    assert!(err.contains("unrecognized subcommand 'playback'"), "{err}");
    assert!(!err.contains("plant") && !err.contains("similar"), "{err}");
    let (ok, err) = stderr_of(ylgs().arg("repot"));
    assert!(!ok);
    // `report` (and `replay`, as near) is suggested.
    assert!(
        err.contains("similar subcommand") && err.contains("'report'"),
        "{err}"
    );
    let (ok, err) = stderr_of(ylgs().args(["layout", "chek"]));
    assert!(!ok);
    assert!(err.contains("'check'"), "{err}");
}

#[test]
fn log_lines_have_no_colour_codes_when_stderr_is_a_file() {
    // No broker on port 9: the plant view warns that it retries, then
    // fails saying so.
    let (ok, err) = stderr_of(ylgs().args([
        "plant",
        "--mqtt",
        "mqtt://127.0.0.1:9/ylgs/+",
        "--seconds",
        "1.5",
    ]));
    assert!(!ok, "{err}");
    assert!(err.contains(" WARN ylgs::plant"), "{err}");
    assert!(!err.contains('\u{1b}'), "{err:?}");
}

#[test]
fn journal_verify_says_a_broken_chain_once() {
    let (_, journal) = one_weld("cli-verify", 0.8);
    let text = std::fs::read_to_string(&journal).unwrap();
    let tampered = tmp("cli-verify", "tampered.jsonl");
    std::fs::write(&tampered, text.replacen("aruco", "color", 1)).unwrap();
    let out = ylgs()
        .args(["journal", "verify"])
        .arg(&tampered)
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(1));
    let all = format!(
        "{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    assert_eq!(all.matches("chain broken at line 1").count(), 1, "{all}");
    // --json: the report on stdout, the sentence once on stderr.
    let out = ylgs()
        .args(["journal", "verify", "--json"])
        .arg(&tampered)
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(1));
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(err.trim().lines().count(), 1, "{err}");
    serde_json::from_slice::<serde_json::Value>(&out.stdout).unwrap();
}

#[test]
#[ignore = "end-to-end: make test runs it"]
fn bench_honours_runs_and_says_each_stage_count() {
    let v = run_json(ylgs().args(["bench", "--runs", "3", "--json"]));
    let details = v["details"].as_object().unwrap();
    assert!(details.len() >= 8, "{v}");
    // The simulated camera's own stage is among them, measured.
    let ms = v["stages"]["sim_frame_ms"].as_f64().unwrap();
    assert!(ms > 0.0 && ms.is_finite(), "{v}");
    for (stage, d) in details {
        // The peer times itself; the station's latency counts its frames.
        if stage.starts_with("peer_") || stage == "latency_ms" {
            continue;
        }
        assert_eq!(d["runs"], 3, "{stage}: {d}");
    }
    let (ok, err) = stderr_of(ylgs().args(["bench", "--runs", "0"]));
    assert!(!ok);
    assert!(err.contains("--runs"), "{err}");
}
