//! Layout files, the `ylgs layout` commands, and the weld journal surviving
//! a process killed mid-record.

use std::io::{BufRead, BufReader, Write};
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};

use ylgs::layout::journal::{Journal, WeldRecord};

use crate::support;
use support::{run_ok, ylgs};

fn tmp(name: &str) -> PathBuf {
    support::tmp("layout-test", name)
}

fn check(text: &[u8]) -> (bool, serde_json::Value) {
    let p = tmp(&format!("f{}.csv", text.len()));
    std::fs::write(&p, text).unwrap();
    let out = ylgs()
        .args(["layout", "check", "--json"])
        .arg(&p)
        .output()
        .unwrap();
    (
        out.status.success(),
        serde_json::from_slice(&out.stdout).unwrap(),
    )
}

#[test]
fn odd_but_valid_files_import_with_the_right_count() {
    let (ok, v) =
        check(b"\xef\xbb\xbfHOLE;X_MM;Y_MM;DIAMETER\n1;0;0;19\n2;30;0;19\n3;60;0;19\n4;90;0;19\n");
    assert!(ok, "{v}");
    assert_eq!(v["holes"], 4);
    let (ok, v) = check(b"# plate 12\n# inches\n\nIndex\tX [in]\tY [in]\tRow\tCol\n1\t0\t0\t1\t1\n\n# row 2\n2\t1.5\t0\t1\t2\n3\t3\t0\t1\t3\n");
    assert!(ok, "{v}");
    assert_eq!(v["holes"], 3);
    // No diameter: a warning, not an error.
    assert_eq!(v["warnings"].as_array().unwrap().len(), 1);
}

#[test]
fn invalid_files_are_rejected_with_the_right_line() {
    for (text, line, column, needle) in [
        (
            &b"id,x,y\n1,0,0\n2,zz,1\n"[..],
            3,
            Some(2),
            "x: expected a number",
        ),
        (
            b"# header next\nid,x,y\n1,0,0\n1,5,5\n",
            4,
            Some(1),
            "duplicate hole id \"1\" (first on line 3)",
        ),
        (b"id,x,dia\n1,0,19\n", 1, None, "no y column"),
        (b"id,x,y\n", 1, None, "empty"),
        (b"id;x;y\n1;0;0\n2;1\n", 3, None, "2 fields"),
    ] {
        let (ok, v) = check(text);
        assert!(!ok, "{v}");
        let e = &v["errors"][0];
        assert_eq!(e["line"], line, "{v}");
        assert_eq!(e["column"].as_u64(), column.map(|c: u64| c), "{v}");
        assert!(e["message"].as_str().unwrap().contains(needle), "{v}");
    }
}

#[test]
fn shipped_layouts_import() {
    for (name, n) in [
        ("mock-plate.csv", 95),
        ("hx-1000.csv", 1015),
        ("hx-10000.csv", 10009),
    ] {
        let p = Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("layouts")
            .join(name);
        let (l, w) = ylgs::layout::csv_io::read_layout(&p).unwrap();
        assert_eq!(l.holes.len(), n, "{name}");
        assert!(w.is_empty(), "{name}: {w:?}");
    }
}

#[test]
fn generate_then_report_round_trip() {
    let csv = tmp("gen.csv");
    run_ok(
        ylgs()
            .args(["layout", "generate", "rings", "--rings", "2", "--out"])
            .arg(&csv),
    );
    let (l, _) = ylgs::layout::csv_io::read_layout(&csv).unwrap();
    assert_eq!(l.holes.len(), 1 + 6 + 13);
    let jp = tmp("gen.jsonl");
    std::fs::remove_file(&jp).ok();
    let (mut j, _) = Journal::open(&jp).unwrap();
    j.append(WeldRecord {
        layout: Some(l.identity()),
        ..record("2", 0)
    })
    .unwrap();
    drop(j);
    let out = run_ok(
        ylgs()
            .args(["layout", "report", "--layout"])
            .arg(&csv)
            .arg("--journal")
            .arg(&jp),
    );
    let text = String::from_utf8(out.stdout).unwrap();
    assert_eq!(text.lines().count(), 21);
    assert!(text.lines().nth(2).unwrap().starts_with("1,2,"), "{text}");
    assert!(text.lines().nth(2).unwrap().contains(",1,"), "{text}");
    let out = ylgs()
        .args(["layout", "report", "--layout"])
        .arg(&csv)
        .args(["--journal", "/no/such.jsonl"])
        .output()
        .unwrap();
    assert_eq!(
        String::from_utf8_lossy(&out.stderr).trim(),
        "ylgs: weld journal /no/such.jsonl does not exist"
    );
}

fn record(id: &str, k: usize) -> WeldRecord {
    WeldRecord {
        hole_id: id.into(),
        time: format!("2026-12-16T09:{:02}:{:02}.000Z", k / 60, k % 60),
        station_time_s: Some(k as f64 * 4.5),
        job: Some("J-1".into()),
        operator: Some("ana".into()),
        layout: None,
        station: Some("simulated station".into()),
        calibrations: Vec::new(),
        tip_in_plate_mm: Some([k as f64, 2.0, 0.5]),
        tip_in_cam_mm: [k as f64, 2.0, 1200.0],
        distance_mm: Some(0.8),
        sigma_mm: 0.8,
        scheme: ylgs::kinds::Scheme::Ylgs,
        unverified: false,
        recording: None,
        clip: None,
        note: Some("x".repeat(200)),
        quality: Default::default(),
    }
}

/// The child side of the crash test: appends records, reporting each one
/// only after it is fsynced, then writes half a record and waits to be killed.
#[test]
fn journal_crash_child() {
    let Ok(path) = std::env::var("YLGS_JOURNAL_CHILD") else {
        return;
    };
    let (mut j, _) = Journal::open(Path::new(&path)).unwrap();
    let mut stdout = std::io::stdout();
    for k in 0..25 {
        j.append(record(&(k + 1).to_string(), k)).unwrap();
        writeln!(stdout, "synced {k}").unwrap();
        stdout.flush().unwrap();
    }
    // Half a record, then the power goes.
    let mut line = serde_json::to_vec(&record("26", 25)).unwrap();
    line.truncate(line.len() / 2);
    let mut f = std::fs::OpenOptions::new()
        .append(true)
        .open(&path)
        .unwrap();
    f.write_all(&line).unwrap();
    f.sync_data().unwrap();
    writeln!(stdout, "partial").unwrap();
    stdout.flush().unwrap();
    std::thread::sleep(std::time::Duration::from_secs(60));
}

#[test]
fn every_fsynced_record_survives_a_kill_mid_record() {
    let path = tmp("crash.jsonl");
    std::fs::remove_file(&path).ok();
    let mut child = Command::new(std::env::current_exe().unwrap())
        .args([
            "--exact",
            "layout::journal_crash_child",
            "--nocapture",
            "--test-threads=1",
        ])
        .env("YLGS_JOURNAL_CHILD", &path)
        .stdout(Stdio::piped())
        .spawn()
        .unwrap();
    let reader = BufReader::new(child.stdout.take().unwrap());
    let mut synced = 0;
    for line in reader.lines() {
        let line = line.unwrap();
        // The test harness may print its own text before ours on a line.
        if line.contains("synced ") {
            synced += 1;
        }
        if line.ends_with("partial") {
            break;
        }
    }
    child.kill().unwrap(); // SIGKILL: no destructors, no flushing
    child.wait().unwrap();
    assert_eq!(synced, 25);
    let (j, replay) = Journal::open(&path).unwrap();
    assert_eq!(j.records().len(), 25, "every fsynced record survives");
    for (k, r) in j.records().iter().enumerate() {
        assert_eq!(r, &record(&(k + 1).to_string(), k));
    }
    let (line, saved) = replay.torn_tail.expect("the torn record is reported");
    assert_eq!(line, 26);
    assert!(std::fs::metadata(saved).unwrap().len() > 0);
    assert!(replay.corrupt_lines.is_empty());
}
