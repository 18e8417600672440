//! `ylgs calibrate report`: the PDF of a calibration folder reads back
//! with Poppler's `pdftotext` (the camera file's fx, "not calibrated" for
//! what is missing, each file's SHA-256) and renders with `pdftoppm` into
//! pages that hold coloured pictures (the coverage and uncertainty maps, the
//! residual plot); `--json` has the same content; a malformed file is one
//! sentence naming it.

use std::path::{Path, PathBuf};
use std::process::Command;

use opencv::prelude::*;
use ylgs::calibration::files;
use ylgs::calibration::jobs::{Technician, TechnicianError};
use ylgs::report::calibration::number;

use crate::support::{self, run_json, run_ok, ylgs};

const DATA: &str = "/usr/share/doc/opencv-doc/examples/data";

/// A fresh folder of this test file's.
fn fresh_dir(tag: &str) -> PathBuf {
    let dir = support::tmp("calibration-report", tag);
    std::fs::remove_dir_all(&dir).ok();
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

/// `pdftotext -layout` of a PDF.
fn pdftotext(pdf: &Path) -> String {
    let out = run_ok(Command::new("pdftotext").arg("-layout").arg(pdf).arg("-"));
    String::from_utf8(out.stdout).unwrap()
}

/// Page `page` rendered by `pdftoppm -png` at 72 dpi (1 px per point),
/// read back as a BGR image.
fn render_png(pdf: &Path, page: usize) -> opencv::core::Mat {
    let prefix = pdf.with_extension(format!("page{page}"));
    let p = page.to_string();
    run_ok(
        Command::new("pdftoppm")
            .args(["-png", "-r", "72", "-f", &p, "-l", &p, "-singlefile"])
            .arg(pdf)
            .arg(&prefix),
    );
    let png = format!("{}.png", prefix.display());
    let img = opencv::imgcodecs::imread(&png, opencv::imgcodecs::IMREAD_COLOR).unwrap();
    assert!(img.rows() > 0, "{png} did not render");
    img
}

/// The coloured pixels (not white, grey or black) in rows `y0..y1` of an
/// image, and how many distinct colours they take.
fn coloured_pixels(img: &opencv::core::Mat, (y0, y1): (i32, i32)) -> (usize, usize) {
    let mut count = 0;
    let mut colours = std::collections::BTreeSet::new();
    for y in y0..y1.min(img.rows()) {
        for x in 0..img.cols() {
            let p = img.at_2d::<opencv::core::Vec3b>(y, x).unwrap();
            let (lo, hi) = (p.0.iter().min().unwrap(), p.0.iter().max().unwrap());
            if hi - lo > 60 {
                count += 1;
                colours.insert((p[0] / 8, p[1] / 8, p[2] / 8));
            }
        }
    }
    (count, colours.len())
}

/// `ylgs calibrate report` of `dir` into `dir/report.pdf`, with its JSON.
fn report(dir: &Path) -> (PathBuf, serde_json::Value) {
    let pdf = dir.join("report.pdf");
    let v = run_json(
        ylgs()
            .args(["calibrate", "report", "--json", "--calib-dir"])
            .arg(dir)
            .arg("--out")
            .arg(&pdf),
    );
    assert!(std::fs::read(&pdf).unwrap().starts_with(b"%PDF-"));
    (pdf, v)
}

/// `pdftotext -layout` of one page.
fn page_text(pdf: &Path, page: usize) -> String {
    let p = page.to_string();
    let out = run_ok(
        Command::new("pdftotext")
            .args(["-layout", "-f", &p, "-l", &p])
            .arg(pdf)
            .arg("-"),
    );
    String::from_utf8(out.stdout).unwrap()
}

/// Checks that the camera page draws its maps and residual plot.
fn assert_camera_pictures(pdf: &Path) {
    let pages = pdftotext(pdf).matches('\u{c}').count();
    let page = (1..=pages)
        .find(|&p| page_text(pdf, p).contains("coverage and projection uncertainty"))
        .unwrap_or_else(|| panic!("no page of {} holds the maps", pdf.display()));
    let img = render_png(pdf, page);
    // The two maps sit in the page's top third: many coloured pixels, in
    // many shades (a ramp, not one fill); the residual plot's bars below.
    let third = img.rows() / 3;
    let (count, shades) = coloured_pixels(&img, (0, third));
    assert!(count > 10_000, "{count} coloured pixels in the maps");
    assert!(shades >= 8, "{shades} shades in the maps");
    let (bars, _) = coloured_pixels(&img, (third, 2 * third));
    assert!(bars > 500, "{bars} coloured pixels in the residual plot");
}

#[test]
fn a_camera_only_folder_reports_fx_its_maps_and_the_rest_not_calibrated() {
    let dir = fresh_dir("camera-only");
    run_ok(
        ylgs()
            .args(["calibrate", "camera", "--images"])
            .arg(format!("{DATA}/left[0-9]*.jpg"))
            .args(["--board", "9x6", "--square-mm", "25", "--out"])
            .arg(dir.join("camera.yaml")),
    );
    let cam = files::read_camera_yaml(&dir.join("camera.yaml")).unwrap();
    assert!(
        cam.coverage_grid.is_some(),
        "the camera file keeps its coverage"
    );
    let (pdf, v) = report(&dir);
    let text = pdftotext(&pdf);
    let fx = number(cam.camera.fx);
    assert!(text.contains(&fx), "fx {fx} not in:\n{text}");
    assert!(text.matches("not calibrated").count() >= 4, "{text}");
    let sha = ylgs::util::sha256_hex(&std::fs::read(dir.join("camera.yaml")).unwrap());
    assert!(text.contains(&sha), "{text}");
    // The JSON: the same numbers, σ on every intrinsic, the views and maps.
    let entries = v["calibrations"].as_array().unwrap();
    assert_eq!(entries.len(), 5);
    assert_eq!(entries[0]["status"], "calibrated");
    assert_eq!(entries[0]["sha256"], sha.as_str());
    assert!(entries[1..].iter().all(|e| e["status"] == "not_calibrated"));
    let params = entries[0]["params"].as_array().unwrap();
    assert_eq!(params[0]["name"], "fx");
    assert_eq!(params[0]["value"].as_f64(), Some(cam.camera.fx));
    assert!(params[..9].iter().all(|p| p["std"].as_f64().unwrap() > 0.0));
    assert_eq!(v["camera"]["views"].as_array().unwrap().len(), 13);
    assert!(v["camera"]["uncertainty"]["worst_px"].as_f64().unwrap() > 0.0);
    assert!(v["station"]["file"]["sha256"].as_str().unwrap().len() == 64);
    assert_camera_pictures(&pdf);
    assert!(v["camera"]["change_from_previous"].is_null());
    // Calibrated again on fewer views: the report says what changed
    // against the previous calibration, kept as camera.yaml.bak.
    run_ok(
        ylgs()
            .args(["calibrate", "camera", "--images"])
            .arg(format!("{DATA}/left0[1-9].jpg"))
            .args([
                "--board",
                "9x6",
                "--square-mm",
                "25",
                "--min-views",
                "5",
                "--out",
            ])
            .arg(dir.join("camera.yaml")),
    );
    assert!(dir.join("camera.yaml.bak").is_file());
    let (pdf, v) = report(&dir);
    let change = &v["camera"]["change_from_previous"];
    assert!(
        change["fx_percent"].as_f64().unwrap().abs() < 2.0,
        "{change}"
    );
    assert!(
        change["uncertainty_before_px"].as_f64().unwrap() > 0.0,
        "{change}"
    );
    let text = pdftotext(&pdf);
    assert!(
        text.contains("change from the previous calibration"),
        "{text}"
    );
    assert!(text.contains("Δfx"), "{text}");
}

#[test]
fn a_malformed_calibration_file_is_one_sentence_naming_it() {
    let dir = fresh_dir("malformed");
    std::fs::write(
        dir.join("galvo.toml"),
        "schema_version = 1\ncreated = \"2026-",
    )
    .unwrap();
    let out = ylgs()
        .args(["calibrate", "report", "--calib-dir"])
        .arg(&dir)
        .arg("--out")
        .arg(dir.join("r.pdf"))
        .output()
        .unwrap();
    assert!(!out.status.success());
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(stderr.trim().lines().count(), 1, "{stderr}");
    assert!(
        stderr.starts_with(&format!("ylgs: {}", dir.join("galvo.toml").display())),
        "{stderr}"
    );
    assert!(!dir.join("r.pdf").exists());
    // A garbled camera file too.
    std::fs::remove_file(dir.join("galvo.toml")).unwrap();
    std::fs::write(
        dir.join("camera.yaml"),
        "%YAML:1.0\n---\nimage_width: [1, 2\n",
    )
    .unwrap();
    let out = ylgs()
        .args(["calibrate", "report", "--json", "--calib-dir"])
        .arg(&dir)
        .output()
        .unwrap();
    assert!(!out.status.success());
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(stderr.contains("camera.yaml"), "{stderr}");
    assert!(
        stderr.trim().lines().last().unwrap().starts_with("ylgs: "),
        "{stderr}"
    );
}

#[test]
#[ignore = "end-to-end: make test runs it"]
fn the_calibrated_station_reports_every_calibration_with_its_sigma() {
    let station = support::calibrated_station();
    let dir = station.copy("calibration-report-station");
    let (pdf, v) = report(&dir);
    let text = pdftotext(&pdf);
    let cam = files::read_camera_yaml(&dir.join("camera.yaml")).unwrap();
    let fx = number(cam.camera.fx);
    assert!(text.contains(&fx), "fx {fx} not in:\n{text}");
    assert!(!text.contains("not calibrated"), "{text}");
    for e in v["calibrations"].as_array().unwrap() {
        assert_eq!(e["status"], "calibrated", "{e}");
        let file = Path::new(e["file"].as_str().unwrap());
        let sha = ylgs::util::sha256_hex(&std::fs::read(file).unwrap());
        assert_eq!(e["sha256"], sha.as_str());
        assert!(text.contains(&sha), "{} sha256 not in the PDF", e["name"]);
        // Every fit of the chain states some σ.
        let params = e["params"].as_array().unwrap();
        assert!(
            params.iter().any(|p| p["std"].as_f64().is_some()),
            "{}: no σ in {params:?}",
            e["name"]
        );
    }
    assert_camera_pictures(&pdf);
}

/// The technician of the camera job: opencv-doc's chessboard photographs.
struct Photographs;

impl Technician for Photographs {
    fn place_plate(&mut self, _: f64) -> Result<(), TechnicianError> {
        Ok(())
    }
    fn clear_plate(&mut self) -> Result<(), TechnicianError> {
        Ok(())
    }
    fn hold_tip(
        &mut self,
        _: &ylgs::layout::Hole,
        _: usize,
        _: usize,
        _: [f64; 3],
    ) -> Result<(), TechnicianError> {
        Ok(())
    }
    fn range_pairs(
        &mut self,
    ) -> Option<Result<ylgs::calibration::range::RangePairs, TechnicianError>> {
        None
    }
    fn board_views(
        &mut self,
        _: usize,
        _: &ylgs::calibration::camera::Board,
    ) -> Option<Result<Vec<(PathBuf, opencv::core::Mat)>, TechnicianError>> {
        let files =
            ylgs::calibration::camera::list_images(&format!("{DATA}/left[0-9]*.jpg")).unwrap();
        let grays = files
            .into_iter()
            .map(|f| {
                let m = opencv::imgcodecs::imread(
                    f.to_str().unwrap(),
                    opencv::imgcodecs::IMREAD_GRAYSCALE,
                )
                .unwrap();
                (f, m)
            })
            .collect();
        Some(Ok(grays))
    }
}

/// Before Save, the camera job's verdict says what it changes against the
/// calibration in force (here OpenCV's own of the same photographs, which
/// holds no covariance): Δfx in %, the principal point's move, a point at
/// 1.2 m, the uncertainty before (unknown) and after.
#[test]
fn the_camera_verdict_states_what_it_changes_against_the_calibration_in_force() {
    use ylgs::calibration::jobs::{self, Job, PER_VIEW_HEADING};
    let config = ylgs::config::StationConfig::default_sim().unwrap();
    let mut set = ylgs::calibration::set::CalibrationSet::nominal(&config);
    set.camera = files::read_camera_yaml(Path::new(&format!("{DATA}/left_intrinsics.yml")))
        .unwrap()
        .camera;
    set.camera_covariance = None;
    let mut station = ylgs::station::Station::of_still_fakes(config.clone(), (640, 480), 1200.0);
    let job = Job::Camera {
        views: 13,
        board: ylgs::calibration::camera::Board::parse("9x6", 25.0).unwrap(),
    };
    let r = jobs::run(
        &job,
        &mut station,
        &config,
        &set,
        &mut Photographs,
        &mut |_, _, _| {},
    )
    .unwrap();
    let at = r
        .summary
        .iter()
        .position(|l| l == "against the calibration in force:");
    let views = r.summary.iter().position(|l| l == PER_VIEW_HEADING);
    assert!(at.is_some() && at < views, "{:#?}", r.summary);
    let c = &r.extra["change"];
    assert!(c["fx_percent"].as_f64().unwrap().abs() < 0.5, "{c}");
    let pp = c["principal_point_px"].as_array().unwrap();
    assert!(pp.iter().all(|v| v.as_f64().unwrap().abs() < 2.0), "{c}");
    assert!(c["move_at_1200_mm"].as_f64().unwrap() > 0.0, "{c}");
    assert!(c["uncertainty_before_px"].is_null(), "{c}");
    assert!(c["uncertainty_after_px"].as_f64().unwrap() > 0.0, "{c}");
}
