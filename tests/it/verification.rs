//! The daily verification (`ylgs calibrate verify`) on the calibrated
//! simulated station: it PASSes; with `galvo.toml`'s translation moved by
//! 3 mm it FAILs and names the largest residual; each run appends a
//! chained `verification` record that `ylgs journal verify` accepts, and
//! the station's window reads it back (the kittests in `ui`).

use std::path::Path;
use std::process::Output;

use serde_json::Value;

use crate::support::{calibrated_station, tmp, tmp_dir, ylgs};

/// `ylgs calibrate verify --json --calib-dir DIR --journal J`: its exit
/// status and its JSON.
fn verify(calib: &Path, journal: &Path) -> (Output, Value) {
    let out = ylgs()
        .args(["calibrate", "verify", "--json", "--calib-dir"])
        .arg(calib)
        .arg("--journal")
        .arg(journal)
        .output()
        .unwrap();
    let v = serde_json::from_slice(&out.stdout).unwrap_or_else(|e| {
        panic!(
            "stdout is not JSON ({e}): {} / {}",
            String::from_utf8_lossy(&out.stdout),
            String::from_utf8_lossy(&out.stderr)
        )
    });
    (out, v)
}

/// Moves `galvo.toml`'s `translation_mm[axis]` by `mm` in place.
fn move_galvo(dir: &Path, axis: usize, mm: f64) {
    let path = dir.join("galvo.toml");
    let text = std::fs::read_to_string(&path).unwrap();
    let mut doc: toml::Table = text.parse().unwrap();
    let t = doc["translation_mm"].as_array_mut().unwrap();
    let v = t[axis].as_float().unwrap();
    t[axis] = toml::Value::Float(v + mm);
    std::fs::write(&path, toml::to_string(&doc).unwrap()).unwrap();
}

fn journal_verify(journal: &Path) -> Value {
    let out = ylgs()
        .args(["journal", "verify", "--json"])
        .arg(journal)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "ylgs journal verify: {}",
        String::from_utf8_lossy(&out.stdout)
    );
    serde_json::from_slice(&out.stdout).unwrap()
}

#[test]
#[ignore = "end-to-end: make test runs it"]
fn verify_passes_on_the_calibrated_station_and_fails_with_the_galvo_moved_3_mm() {
    let station = calibrated_station();
    let journal = tmp("verify", "welds.jsonl");
    std::fs::remove_file(&journal).ok();
    let (out, pass) = verify(&station.dir, &journal);
    assert!(out.status.success(), "{pass}");
    assert_eq!(pass["pass"], true, "{pass}");
    let points = pass["points"].as_array().unwrap();
    assert_eq!(points.len(), 8, "the default checks 8 holes: {pass}");
    let tol = pass["tolerance_mm"].as_f64().unwrap();
    // The tolerance follows from the stated uncertainty: k × the largest σ.
    let sigma = pass["sigma_mm"].as_f64().unwrap();
    assert!(
        (tol - 3.0 * sigma).abs() < 1e-9 && tol > 0.3 && tol < 3.0,
        "{pass}"
    );
    for p in points {
        assert!(p["residual_mm"].as_f64().unwrap() <= tol, "{p}");
        assert!(!p["sigma_parts_mm"].as_array().unwrap().is_empty(), "{p}");
    }
    // The holes are spread over the sheet, not clustered.
    let xs: Vec<f64> = points
        .iter()
        .map(|p| p["aim_in_plate_mm"][0].as_f64().unwrap())
        .collect();
    let span =
        xs.iter().copied().fold(f64::MIN, f64::max) - xs.iter().copied().fold(f64::MAX, f64::min);
    assert!(span > 100.0, "aim points span only {span} mm in x: {xs:?}");
    // The galvo's mount moved 3 mm: FAIL, exit 1, the largest named.
    let moved = station.copy("verify-moved");
    move_galvo(&moved, 0, 3.0);
    let (out, fail) = verify(&moved, &journal);
    assert_eq!(out.status.code(), Some(1), "{fail}");
    assert_eq!(fail["pass"], false, "{fail}");
    let worst = &fail["worst"];
    let worst_mm = worst["residual_mm"].as_f64().unwrap();
    assert!(worst_mm > fail["tolerance_mm"].as_f64().unwrap(), "{fail}");
    assert!(worst_mm > 2.0 && worst_mm < 6.0, "{fail}");
    let hole = worst["hole_id"].as_str().unwrap();
    let reason = fail["reason"].as_str().unwrap();
    assert!(reason.contains(&format!("hole {hole}'s")), "{reason}");
    // Both records are chained in the journal, the failure naming its hole.
    let report = journal_verify(&journal);
    assert_eq!(
        (report["status"].as_str(), report["chained"].as_u64()),
        (Some("verified"), Some(2)),
        "{report}"
    );
    let lines: Vec<Value> = std::fs::read_to_string(&journal)
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    assert_eq!(lines[0]["kind"], "verification");
    assert_eq!(
        (lines[0]["pass"].as_bool(), lines[1]["pass"].as_bool()),
        (Some(true), Some(false))
    );
    assert_eq!(lines[1]["worst_mm"].as_f64(), Some(worst_mm));
    assert!(
        lines[1]["holes"]
            .as_array()
            .unwrap()
            .iter()
            .any(|h| h["hole_id"] == hole)
    );
    assert_eq!(lines[1]["calibrations"].as_array().unwrap().len(), 5);
}

#[test]
fn verify_refuses_a_station_without_its_calibrations_and_bad_flags() {
    let dir = tmp_dir("verify-none");
    let none = dir.join("calib-none");
    let out = ylgs()
        .args(["calibrate", "verify", "--calib-dir"])
        .arg(&none)
        .output()
        .unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("cannot verify: no camera calibration in")
            && err.contains("calibrate the station first"),
        "{err}"
    );
    let out = ylgs()
        .args(["calibrate", "verify", "--holes", "1"])
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("--holes: expected 2–64, found 1"), "{err}");
    let bad = dir.join("station.toml");
    let good = std::fs::read_to_string(crate::support::repo("calib/sim-station.toml")).unwrap();
    std::fs::write(&bad, format!("{good}\n[verification]\ninterval_h = -1\n")).unwrap();
    let out = ylgs()
        .args(["calibrate", "verify", "--station"])
        .arg(&bad)
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("`verification.interval_h`: expected hours"),
        "{err}"
    );
}
