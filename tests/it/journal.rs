//! The evidence chain end to end: a headless run that welds on the mock
//! plate writes a version-2 journal; `ylgs journal verify` passes it and
//! names the line after one byte is changed, a line removed or two lines
//! swapped; `ylgs report` writes a PDF that Poppler's `pdftotext` reads
//! back (every welded hole, the counts) and `pdftoppm` renders with the
//! hole map in the states' colours; a journal of another layout is refused.

use crate::support;

use std::path::{Path, PathBuf};
use std::process::Command;

use support::{run_ok, tmp, ylgs};

/// SHA-256 of a file by coreutils' `sha256sum`.
fn sha256sum(p: &Path) -> String {
    let out = run_ok(Command::new("sha256sum").arg(p));
    String::from_utf8_lossy(&out.stdout)
        .split_whitespace()
        .next()
        .unwrap()
        .to_owned()
}

fn verify(p: &Path) -> (Option<i32>, serde_json::Value, String) {
    let out = ylgs()
        .args(["journal", "verify", "--json"])
        .arg(p)
        .output()
        .unwrap();
    let v = serde_json::from_slice(&out.stdout).unwrap_or_default();
    (
        out.status.code(),
        v,
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

/// `pdftotext -layout` of a PDF.
fn pdftotext(pdf: &Path) -> String {
    let out = run_ok(Command::new("pdftotext").arg("-layout").arg(pdf).arg("-"));
    String::from_utf8(out.stdout).unwrap()
}

/// The first page rendered by `pdftoppm` as (width, height, RGB bytes).
fn render_first_page(pdf: &Path) -> (usize, usize, Vec<u8>) {
    let prefix = pdf.with_extension("page1");
    run_ok(
        Command::new("pdftoppm")
            .args(["-r", "60", "-f", "1", "-l", "1", "-singlefile"])
            .arg(pdf)
            .arg(&prefix),
    );
    // pdftoppm names its file PREFIX.ppm.
    let ppm = std::fs::read(format!("{}.ppm", prefix.display())).unwrap();
    // Binary PPM: "P6\n<w> <h>\n255\n" then RGB.
    let mut fields = Vec::new();
    let mut i = 0;
    while fields.len() < 4 {
        while ppm[i].is_ascii_whitespace() {
            i += 1;
        }
        let start = i;
        while !ppm[i].is_ascii_whitespace() {
            i += 1;
        }
        fields.push(String::from_utf8_lossy(&ppm[start..i]).into_owned());
    }
    assert_eq!(fields[0], "P6");
    let (w, h): (usize, usize) = (fields[1].parse().unwrap(), fields[2].parse().unwrap());
    (w, h, ppm[i + 1..].to_vec())
}

/// Pixels within 12 of an RGB colour.
fn pixels_near(rgb: &[u8], c: [u8; 3]) -> usize {
    rgb.chunks_exact(3)
        .filter(|p| (0..3).all(|k| p[k].abs_diff(c[k]) <= 12))
        .count()
}

#[test]
#[ignore = "end-to-end: make test runs it"]
fn a_run_journal_verifies_tampering_is_named_and_the_report_reads_back() {
    let layout = support::repo("layouts/mock-plate.csv");
    let layout_sha = sha256sum(&layout);
    let (journal, welds, text) = run_and_read_journal(&layout, &layout_sha);
    let tampered = verify_and_tamper(&journal, &text);
    let pdf = tmp("journal-e2e", "r.pdf");
    let counts = check_pdf_text(&layout, &layout_sha, &journal, &welds, &pdf);
    check_pdf_hole_map(&pdf, &counts);
    check_csv_and_unverified(&layout, &journal, &tampered);
    check_other_layout_refused(&layout_sha, &journal);
}

/// A 14 s headless run on the mock plate: its journal, the weld events it
/// printed, and the journal's text, each record checked against its event.
fn run_and_read_journal(
    layout: &Path,
    layout_sha: &str,
) -> (PathBuf, Vec<serde_json::Value>, String) {
    let journal = tmp("journal-e2e", "j.jsonl");
    std::fs::remove_file(&journal).ok();
    let calib = tmp("journal-e2e", "calib-none");
    let out = run_ok(
        ylgs()
            .args(["run", "--headless", "--fast", "--seconds", "14", "--json"])
            .args(["--job", "J-42", "--operator", "ana"])
            .arg("--layout")
            .arg(layout)
            .arg("--journal")
            .arg(&journal)
            .arg("--calib-dir")
            .arg(&calib),
    );
    let welds: Vec<serde_json::Value> = String::from_utf8_lossy(&out.stdout)
        .lines()
        .filter_map(|l| serde_json::from_str::<serde_json::Value>(l).ok())
        .filter(|v| v["event"] == "weld_recorded")
        .collect();
    assert!(welds.len() >= 3, "{} welds in 14 s", welds.len());
    let text = std::fs::read_to_string(&journal).unwrap();
    let lines: Vec<&str> = text.lines().collect();
    assert_eq!(lines.len(), welds.len(), "every weld is in the journal");
    for (l, w) in lines.iter().zip(&welds) {
        let r: serde_json::Value = serde_json::from_str(l).unwrap();
        assert_eq!(
            (r["v"].as_u64(), r["kind"].as_str()),
            (Some(2), Some("weld"))
        );
        assert_eq!(r["hole_id"], w["hole"]);
        assert_eq!(r["layout"]["sha256"], layout_sha);
        assert_eq!(
            (r["job"].as_str(), r["operator"].as_str()),
            (Some("J-42"), Some("ana"))
        );
        assert_eq!(r["unverified"], true, "nominal calibrations are in force");
        assert!(
            r["tip_in_plate_mm"]
                .as_array()
                .is_some_and(|a| a.len() == 3)
        );
        assert!(r["distance_mm"].as_f64().unwrap() >= 0.0);
        assert_eq!(r["calibrations"].as_array().unwrap().len(), 5);
    }

    (journal, welds, text)
}

/// The journal verifies; a changed byte, a removed line and two swapped
/// lines are each named at line 2. Returns the byte-changed copy.
fn verify_and_tamper(journal: &Path, text: &str) -> PathBuf {
    let lines: Vec<&str> = text.lines().collect();
    // Verify, then tamper three ways.
    let (code, v, _) = verify(journal);
    assert_eq!(
        (code, v["status"].as_str()),
        (Some(0), Some("verified")),
        "{v}"
    );
    let tampered = tmp("journal-e2e", "tampered.jsonl");
    let mut bytes = text.as_bytes().to_vec();
    let at = lines[0].len() + 1 + lines[1].find("\"sigma_mm\":").unwrap() + 11;
    bytes[at] = if bytes[at] == b'1' { b'2' } else { b'1' };
    std::fs::write(&tampered, &bytes).unwrap();
    let (code, v, stderr) = verify(&tampered);
    assert_eq!(code, Some(1), "{v}");
    assert_eq!(v["first_bad_line"], 2, "{v}");
    assert!(stderr.contains("line 2"), "{stderr}");
    let mut removed: Vec<&str> = lines.clone();
    removed.remove(1);
    let removed_path = tmp("journal-e2e", "removed.jsonl");
    std::fs::write(&removed_path, removed.join("\n") + "\n").unwrap();
    let (code, v, _) = verify(&removed_path);
    assert_eq!(
        (code, v["first_bad_line"].as_u64()),
        (Some(1), Some(2)),
        "{v}"
    );
    let mut swapped: Vec<&str> = lines.clone();
    swapped.swap(1, 2);
    let swapped_path = tmp("journal-e2e", "swapped.jsonl");
    std::fs::write(&swapped_path, swapped.join("\n") + "\n").unwrap();
    let (code, v, _) = verify(&swapped_path);
    assert_eq!(
        (code, v["first_bad_line"].as_u64()),
        (Some(1), Some(2)),
        "{v}"
    );

    tampered
}

/// `ylgs report` to a PDF: the summary's chain and counts, and the text
/// `pdftotext` reads back (counts, job, operator, hash, one row per hole).
/// Returns the summary's counts.
fn check_pdf_text(
    layout: &Path,
    layout_sha: &str,
    journal: &Path,
    welds: &[serde_json::Value],
    pdf: &Path,
) -> serde_json::Value {
    let out = run_ok(
        ylgs()
            .args(["report", "--json", "--layout"])
            .arg(layout)
            .arg("--journal")
            .arg(journal)
            .arg("--out")
            .arg(pdf),
    );
    let summary: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(summary["chain"]["status"], "verified", "{summary}");
    let c = &summary["counts"];
    assert_eq!(c["holes"], 95);
    assert_eq!(c["welds"].as_u64(), Some(welds.len() as u64));
    let text = pdftotext(pdf);
    let counts = format!(
        "95 holes: {} welded, {} missing, {} welded twice, {} suspect",
        c["welded"], c["missing"], c["welded_twice"], c["suspect"]
    );
    assert!(text.contains(&counts), "{counts:?} not in\n{text}");
    assert!(text.contains("J-42") && text.contains("ana"), "{text}");
    assert!(text.contains(layout_sha), "the layout's hash is printed");
    let welded: std::collections::BTreeSet<&str> =
        welds.iter().map(|w| w["hole"].as_str().unwrap()).collect();
    // Table rows: sequence, id, state, welds, …
    let rows: Vec<Vec<&str>> = text
        .lines()
        .map(|l| l.split_whitespace().collect::<Vec<_>>())
        .filter(|f| {
            f.len() >= 4
                && f[0].parse::<usize>().is_ok()
                && ["welded", "missing", "twice", "suspect"].contains(&f[2])
        })
        .collect();
    assert_eq!(rows.len(), 95, "one row per hole");
    for id in &welded {
        let row = rows.iter().find(|f| f[1] == *id);
        let row = row.unwrap_or_else(|| panic!("no row for hole {id} in\n{text}"));
        assert_ne!(row[2], "missing", "{row:?}");
        assert!(row[3].parse::<usize>().unwrap() >= 1, "{row:?}");
    }
    let missing_rows = rows.iter().filter(|f| f[2] == "missing").count();
    assert_eq!(missing_rows as u64, c["missing"].as_u64().unwrap());
    c.clone()
}

/// The first page renders with the hole map: each hole in its state's
/// colour (a hole is about 17 px across at 60 dpi).
fn check_pdf_hole_map(pdf: &Path, c: &serde_json::Value) {
    let (w, h, rgb) = render_first_page(pdf);
    assert!(w > 400 && h > 600, "{w}×{h}");
    for (state, colour) in [
        ("welded", [60, 170, 90]),
        ("missing", [232, 232, 232]),
        ("welded_twice", [205, 50, 50]),
        ("suspect", [240, 165, 20]),
    ] {
        let n = c[state].as_u64().unwrap() as usize;
        let px = pixels_near(&rgb, colour);
        assert!(
            px >= 100 * n,
            "{n} {state} holes but {px} pixels of their colour"
        );
    }
}

/// CSV: one row per hole; a broken chain still reports, marked unverified.
fn check_csv_and_unverified(layout: &Path, journal: &Path, tampered: &Path) {
    // CSV: one row per hole.
    let csv = tmp("journal-e2e", "r.csv");
    run_ok(
        ylgs()
            .arg("report")
            .arg("--layout")
            .arg(layout)
            .arg("--journal")
            .arg(journal)
            .arg("--out")
            .arg(&csv),
    );
    let rows = std::fs::read_to_string(&csv).unwrap();
    assert_eq!(rows.lines().count(), 1 + 95);

    // A broken chain still reports, marked unverified.
    let pdf2 = tmp("journal-e2e", "tampered.pdf");
    let out = run_ok(
        ylgs()
            .arg("report")
            .arg("--layout")
            .arg(layout)
            .arg("--journal")
            .arg(tampered)
            .arg("--out")
            .arg(&pdf2),
    );
    assert!(String::from_utf8_lossy(&out.stderr).contains("UNVERIFIED"));
    let text2 = pdftotext(&pdf2);
    assert!(
        text2.contains("UNVERIFIED") && text2.contains("line 2"),
        "{text2}"
    );
}

/// A journal of another layout is refused by both report commands, naming
/// both files and both hashes.
fn check_other_layout_refused(layout_sha: &str, journal: &Path) {
    let other = support::repo("layouts/hx-1000.csv");
    let out = ylgs()
        .arg("report")
        .arg("--layout")
        .arg(&other)
        .arg("--journal")
        .arg(journal)
        .arg("--out")
        .arg(tmp("journal-e2e", "x.pdf"))
        .output()
        .unwrap();
    assert!(!out.status.success());
    let e = String::from_utf8_lossy(&out.stderr);
    assert_eq!(e.lines().count(), 1, "{e}");
    for needle in [
        "mock-plate.csv".to_owned(),
        "hx-1000.csv".to_owned(),
        layout_sha.to_owned(),
        sha256sum(&other),
    ] {
        assert!(e.contains(&needle), "{needle} not in {e}");
    }
    let out = ylgs()
        .args(["layout", "report", "--layout"])
        .arg(&other)
        .arg("--journal")
        .arg(journal)
        .output()
        .unwrap();
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("refusing"));
}

#[test]
fn a_version_1_journal_is_read_and_reported_unchained() {
    let j = tmp("journal-v1", "v1.jsonl");
    std::fs::write(
        &j,
        "{\"hole_id\":\"1\",\"time_unix_s\":1765000000.0,\"tip_mm\":[1.0,2.0,1200.0],\"sigma_mm\":0.6,\"scheme\":\"ylgs\"}\n\
         {\"hole_id\":\"3\",\"time_unix_s\":1765000030.0,\"tip_mm\":[9.0,2.0,1200.0],\"sigma_mm\":0.7,\"scheme\":\"ylgs\"}\n",
    )
    .unwrap();
    let (code, v, stderr) = verify(&j);
    assert_eq!(
        (code, v["status"].as_str()),
        (Some(2), Some("unchained")),
        "{v}"
    );
    assert!(stderr.contains("unchained"), "{stderr}");
    let csv = tmp("journal-v1", "r.csv");
    let out = run_ok(
        ylgs()
            .arg("report")
            .arg("--layout")
            .arg(support::repo("layouts/mock-plate.csv"))
            .arg("--journal")
            .arg(&j)
            .arg("--out")
            .arg(&csv),
    );
    assert!(String::from_utf8_lossy(&out.stderr).contains("UNVERIFIED"));
    let rows = std::fs::read_to_string(&csv).unwrap();
    assert!(rows.lines().nth(1).unwrap().starts_with("0,1,"), "{rows}");
    assert!(
        rows.lines()
            .nth(1)
            .unwrap()
            .contains(",welded,1,2025-12-06T05:46:40.000Z,"),
        "{rows}"
    );
    // Bad input: a report file name that is neither PDF nor CSV.
    let out = ylgs()
        .args(["report", "--layout", "x.csv", "--journal"])
        .arg(&j)
        .args(["--out", "r.txt"])
        .output()
        .unwrap();
    assert_eq!(
        String::from_utf8_lossy(&out.stderr).trim(),
        "ylgs: --out: expected a file name ending in .pdf or .csv, found r.txt"
    );
}

/// A journal written before the scheme became a typed field (main a7b46fb,
/// `ylgs run --headless --fast --seconds 16 --layout layouts/mock-plate.csv
/// --journal …`) still verifies, and its welds read back into a report.
#[test]
fn a_journal_written_by_an_earlier_main_still_verifies_and_reports() {
    let fixture = support::repo("tests/fixtures/journal-main-a7b46fb.jsonl");
    let (code, v, err) = verify(&fixture);
    assert_eq!(code, Some(0), "{err}");
    assert_eq!(v["status"], "verified", "{v}");
    assert_eq!(v["chained"], 4, "{v}");
    let csv = tmp("journal-fixture", "r.csv");
    run_ok(
        ylgs()
            .args(["report", "--layout"])
            .arg(support::repo("layouts/mock-plate.csv"))
            .arg("--journal")
            .arg(&fixture)
            .arg("--out")
            .arg(&csv),
    );
    let text = std::fs::read_to_string(&csv).unwrap();
    assert!(text.contains("ylgs"), "{text}");
}
