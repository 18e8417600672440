//! Calibration on real data: camera intrinsics from opencv-doc's chessboard
//! photographs against OpenCV's own published result, calibration files read
//! and written through OpenCV's FileStorage, and the calibrate CLI.

use std::path::{Path, PathBuf};

use ylgs::calibration::{camera, files};

const DATA: &str = "/usr/share/doc/opencv-doc/examples/data";

fn left_images() -> Vec<PathBuf> {
    camera::list_images(&format!("{DATA}/left[0-9][0-9].jpg")).unwrap()
}

use crate::support;

fn tmp(name: &str) -> PathBuf {
    support::tmp("calib-test", name)
}

#[test]
fn real_chessboards_agree_with_opencvs_own_calibration() {
    let images = left_images();
    assert!(images.len() >= 13);
    let board = camera::Board::parse("9x6", 25.0).unwrap();
    let cal = camera::calibrate(&images, &board).unwrap();
    // OpenCV's result on these views, shipped beside them.
    let reference = files::read_camera_yaml(Path::new(&format!("{DATA}/left_intrinsics.yml")))
        .unwrap()
        .camera;
    let c = cal.camera;
    for (ours, theirs, name) in [(c.fx, reference.fx, "fx"), (c.fy, reference.fy, "fy")] {
        assert!(
            (ours / theirs - 1.0).abs() < 0.005,
            "{name}: {ours} vs OpenCV {theirs}"
        );
    }
    assert!(
        (c.cx - reference.cx).abs() < 2.0 && (c.cy - reference.cy).abs() < 2.0,
        "{c:?} vs {reference:?}"
    );
    assert!(cal.rms_px < 0.5, "RMS {}", cal.rms_px);
    assert!(cal.coverage > 0.5, "coverage {}", cal.coverage);
    // left02 (1.18 px in OpenCV's own per-view errors) is the outlier view.
    assert!(
        cal.rejected_views.iter().any(|v| v.ends_with("left02.jpg")),
        "{:?}",
        cal.rejected_views
    );
}

#[test]
fn written_intrinsics_are_opencv_filestorage_and_read_back() {
    let images = left_images();
    let board = camera::Board::parse("9x6", 25.0).unwrap();
    let cal = camera::calibrate_files(&images[..6], &board, 5).unwrap();
    let out = tmp("camera.yml");
    files::write_camera_yaml(&out, &cal).unwrap();
    let text = std::fs::read_to_string(&out).unwrap();
    assert!(text.starts_with("%YAML:1.0"), "{text}");
    assert!(text.contains("camera_matrix: !!opencv-matrix"));
    assert!(text.contains("std_deviations_intrinsics: !!opencv-matrix"));
    let back = files::read_camera_yaml(&out).unwrap();
    assert!((back.camera.fx - cal.camera.fx).abs() < 1e-6);
    assert_eq!(back.camera.dist.len(), 5);
    // The standard deviations and every view come back as written.
    let std = back.std.expect("std_deviations_intrinsics read back");
    for (a, b) in std.to_array().iter().zip(cal.std.to_array()) {
        assert!(
            (a - b).abs() <= 1e-9 * b.abs().max(1e-12),
            "{std:?} vs {:?}",
            cal.std
        );
    }
    assert_eq!(back.per_view.len(), 6);
    for (a, b) in back.per_view.iter().zip(&cal.per_view) {
        assert_eq!(
            (&a.file, a.corners, a.used, &a.reason),
            (&b.file, b.corners, b.used, &b.reason)
        );
        assert!((a.error_px.unwrap() - b.error_px.unwrap()).abs() < 1e-9);
    }
    // A second write keeps the first as .bak.
    files::write_camera_yaml(&out, &cal).unwrap();
    assert!(PathBuf::from(format!("{}.bak", out.display())).is_file());
    // A file from before (OpenCV's own, without them) still loads.
    let old = files::read_camera_yaml(Path::new(&format!("{DATA}/left_intrinsics.yml"))).unwrap();
    assert!(old.std.is_none() && old.per_view.is_empty());
}

#[test]
fn ros_camera_info_is_read_and_corrupt_files_name_the_field() {
    let ros = tmp("ros.yaml");
    std::fs::write(
        &ros,
        "image_width: 1280\nimage_height: 720\ncamera_name: cam\ncamera_matrix:\n  rows: 3\n  cols: 3\n  data: [1600.0, 0.0, 640.0, 0.0, 1601.0, 360.0, 0.0, 0.0, 1.0]\ndistortion_model: plumb_bob\ndistortion_coefficients:\n  rows: 1\n  cols: 5\n  data: [-0.1, 0.05, 0.001, 0.0, 0.0]\n",
    )
    .unwrap();
    let c = files::read_camera_yaml(&ros).unwrap().camera;
    assert_eq!((c.width, c.fx, c.fy, c.cy), (1280, 1600.0, 1601.0, 360.0));
    assert_eq!(c.dist[0], -0.1);
    let bad = tmp("bad.yaml");
    std::fs::write(&bad, "image_width: 1280\nimage_height: 720\ncamera_matrix:\n  data: [1, 2, 3]\ndistortion_coefficients:\n  data: [0, 0, 0, 0]\n").unwrap();
    let e = files::read_camera_yaml(&bad).unwrap_err().to_string();
    assert_eq!(
        e,
        format!(
            "{}: field `camera_matrix`: expected 9 numbers (3×3), found 3",
            bad.display()
        )
    );
    let e = files::read_camera_yaml(Path::new("/no/cam.yml"))
        .unwrap_err()
        .to_string();
    assert_eq!(e, "/no/cam.yml: no such file");
}

#[test]
fn calibrate_camera_cli_prints_the_json_contract() {
    let out_file = tmp("cli-camera.yml");
    let v = support::run_json(
        support::ylgs()
            .args([
                "calibrate",
                "camera",
                "--images",
                &format!("{DATA}/left[0-9]*.jpg"),
                "--board",
                "9x6",
                "--square-mm",
                "25",
                "--json",
                "--out",
            ])
            .arg(&out_file),
    );
    for k in ["fx", "fy", "cx", "cy", "rms_px"] {
        assert!(v[k].as_f64().unwrap() > 0.0, "{k} in {v}");
    }
    for k in ["fx", "fy", "cx", "cy", "k1", "k2", "p1", "p2", "k3"] {
        assert!(v["std"][k].as_f64().unwrap() > 0.0, "std.{k} in {v}");
    }
    assert_eq!(v["dist"].as_array().unwrap().len(), 5);
    assert!(v["views_used"].as_u64().unwrap() >= 10);
    // Every image has its line: file, error, used or why not.
    let per_view = v["per_view"].as_array().unwrap();
    assert_eq!(per_view.len(), 13);
    let left02 = per_view
        .iter()
        .find(|p| p["file"].as_str().unwrap().ends_with("left02.jpg"))
        .unwrap();
    assert_eq!(left02["used"], false);
    assert!(left02["error_px"].as_f64().unwrap() > 1.0, "{left02}");
    assert!(
        left02["reason"].as_str().unwrap().starts_with("outlier"),
        "{left02}"
    );
    assert!(
        per_view
            .iter()
            .filter(|p| p["used"] == true)
            .all(|p| p["error_px"].as_f64().unwrap() < 0.5)
    );
    assert!(out_file.is_file());
    // Fewer than 10 usable views are refused, saying why.
    let out = support::ylgs()
        .args([
            "calibrate",
            "camera",
            "--images",
            &format!("{DATA}/left0[1-8].jpg"),
            "--board",
            "9x6",
        ])
        .output()
        .unwrap();
    assert!(!out.status.success());
    assert_eq!(
        String::from_utf8_lossy(&out.stderr).trim(),
        "ylgs: only 8 of 8 views of the 9×6 chessboard (inner corners, 25 mm squares) are usable, \
         and at least 10 are needed: take more views, over the whole picture"
    );
    let out = support::ylgs()
        .args(["calibrate", "camera", "--images", "/no/such/*.jpg"])
        .output()
        .unwrap();
    assert_eq!(
        String::from_utf8_lossy(&out.stderr).trim(),
        "ylgs: --images: no image files match \"/no/such/*.jpg\""
    );
    let out = support::ylgs()
        .args(["calibrate", "camera", "--images", DATA, "--board", "9by6"])
        .output()
        .unwrap();
    assert!(String::from_utf8_lossy(&out.stderr).contains("--board: expected COLSxROWS"));
}

/// `std` agrees with OpenCV's `calibrateCameraExtended` run by Python's
/// OpenCV (4.10, whose standard deviations count two residuals per point)
/// on the views ylgs used.
#[test]
fn intrinsics_std_agrees_with_pythons_opencv_on_the_same_views() {
    let Some(py) =
        support::test_python("intrinsics_std_agrees_with_pythons_opencv_on_the_same_views")
    else {
        return;
    };
    // left0*.jpg: 9 views, one an outlier (left02), so 8 are used.
    let v = support::run_json(support::ylgs().args([
        "calibrate",
        "camera",
        "--images",
        &format!("{DATA}/left0*.jpg"),
        "--board",
        "9x6",
        "--square-mm",
        "25",
        "--min-views",
        "8",
        "--json",
    ]));
    let used: Vec<&str> = v["per_view"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|p| p["used"] == true)
        .map(|p| p["file"].as_str().unwrap())
        .collect();
    assert_eq!(used.len(), 8, "{v}");
    let script = crate::support::repo("tests/tools/opencv_calibrate.py");
    let theirs = support::run_json(
        std::process::Command::new(py)
            .arg(script)
            .args(["9x6", "25"])
            .args(&used),
    );
    for k in ["fx", "fy", "cx", "cy", "k1", "k2", "p1", "p2", "k3"] {
        let (ours, py) = (
            v["std"][k].as_f64().unwrap(),
            theirs["std"][k].as_f64().unwrap(),
        );
        eprintln!("std {k}: ylgs {ours:.6}, Python OpenCV {py:.6}");
        assert!(
            (ours / py - 1.0).abs() < 0.3,
            "std {k}: ylgs {ours} vs OpenCV {py}"
        );
    }
    assert!((v["fx"].as_f64().unwrap() / theirs["fx"].as_f64().unwrap() - 1.0).abs() < 1e-3);
}

/// ChArUco views rendered by independent code (Python's OpenCV draws the
/// board; a known lens warps it; some views show part of the board).
#[test]
#[ignore = "end-to-end: make test runs it"]
fn charuco_views_from_independent_code_recover_the_known_camera() {
    let Some(py) =
        support::test_python("charuco_views_from_independent_code_recover_the_known_camera")
    else {
        return;
    };
    let dir = tmp("charuco-views");
    let script = crate::support::repo("tests/tools/charuco_views.py");
    support::run_ok(std::process::Command::new(py).arg(script).arg(&dir));
    let truth: serde_json::Value =
        serde_json::from_slice(&std::fs::read(dir.join("truth.json")).unwrap()).unwrap();
    let v = support::run_json(support::ylgs().args([
        "calibrate",
        "camera",
        "--images",
        &format!("{}/view-*.png", dir.display()),
        "--charuco",
        "7x5",
        "--square-mm",
        "30",
        "--marker-mm",
        "22",
        "--dict",
        "DICT_6X6_250",
        "--json",
    ]));
    let f = |v: &serde_json::Value, k: &str| v[k].as_f64().unwrap();
    eprintln!(
        "ChArUco: fx {} fy {} cx {} cy {} vs truth {} {} {} {}",
        f(&v, "fx"),
        f(&v, "fy"),
        f(&v, "cx"),
        f(&v, "cy"),
        f(&truth, "fx"),
        f(&truth, "fy"),
        f(&truth, "cx"),
        f(&truth, "cy")
    );
    for k in ["fx", "fy"] {
        assert!((f(&v, k) / f(&truth, k) - 1.0).abs() < 0.01, "{k}: {v}");
    }
    for k in ["cx", "cy"] {
        assert!((f(&v, k) - f(&truth, k)).abs() < 5.0, "{k}: {v}");
    }
    // The views that show only part of the board are used.
    let per_view = v["per_view"].as_array().unwrap();
    let partial: Vec<&serde_json::Value> = truth["views"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|t| t["partial"] == true)
        .map(|t| {
            per_view
                .iter()
                .find(|p| {
                    p["file"]
                        .as_str()
                        .unwrap()
                        .ends_with(t["file"].as_str().unwrap())
                })
                .unwrap()
        })
        .collect();
    assert!(partial.len() >= 4);
    // Every view is drawn from the known camera, so none may be thrown away
    // as an outlier (issue 31: at least 19 of the 20).
    let used = per_view.iter().filter(|p| p["used"] == true).count();
    assert_eq!(per_view.len(), 20, "{v}");
    assert!(used >= 19, "{used} of 20 views used: {v}");
    for p in partial {
        assert_eq!(p["used"], true, "{p}");
        assert!(p["corners"].as_u64().unwrap() < 24, "{p}");
    }
    assert!(f(&v, "rms_px") < 0.3, "{v}");
}

#[test]
#[ignore = "end-to-end: make test runs it"]
fn calibrate_range_cli_on_the_simulated_station() {
    let out_file = tmp("range.toml");
    let out = support::run_ok(
        support::ylgs()
            .args(["calibrate", "range", "--json", "--out"])
            .arg(&out_file),
    );
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert!((v["k"].as_f64().unwrap() - 1.0).abs() < 0.01);
    let back: ylgs::calibration::range::RangeCalibration = files::read_toml(&out_file).unwrap();
    // The file and the JSON say the same k (to the last bits of their
    // decimal printing).
    assert!((back.k - v["k"].as_f64().unwrap()).abs() < 1e-12);
    let bad = tmp("range-bad.toml");
    std::fs::write(&bad, "schema_version = 9\nk = 1.0\n").unwrap();
    let e = files::read_toml::<ylgs::calibration::range::RangeCalibration>(&bad)
        .unwrap_err()
        .to_string();
    assert!(
        e.ends_with("field `schema_version`: expected 1, found 9"),
        "{e}"
    );
}

#[test]
#[ignore = "end-to-end: make test runs it"]
fn camera_calibration_on_the_simulated_station_recovers_the_hidden_lens() {
    let config = ylgs::config::StationConfig::default_sim().unwrap();
    let truth = ylgs::sim::params::TrueParameters::from_config(&config).camera;
    let nominal = config.camera.model();
    // The board and view count `make run` calibrates with (a 9×6 board's
    // 14 views left the principal point 1 px off once the frames went
    // through the Bayer filter and MJPG).
    let board = camera::Board::parse("13x7", 40.0).unwrap();
    let views = camera::sim_views(&config, 24, &board).unwrap();
    let cal = camera::calibrate_grays(views, &board).unwrap();
    let c = cal.camera;
    eprintln!(
        "sim camera: fx {} (true {}, nominal {}), cx {} (true {}), rms {}",
        c.fx, truth.fx, nominal.fx, c.cx, truth.cx, cal.rms_px
    );
    assert!(
        cal.views_used.len() >= 10,
        "{} views used, no board in {:?}",
        cal.views_used.len(),
        cal.no_board
    );
    assert!(
        (c.fx / truth.fx - 1.0).abs() < 0.002 && (c.fy / truth.fy - 1.0).abs() < 0.002,
        "{c:?} vs {truth:?}"
    );
    assert!(
        (c.cx - truth.cx).abs() < 2.0 && (c.cy - truth.cy).abs() < 2.0,
        "{c:?} vs {truth:?}"
    );
    assert!(cal.rms_px < 0.5, "RMS {}", cal.rms_px);
    // The calibrated lens maps like the true one over the central 60 % of
    // the image, where the boards were seen (in the far corners k2 and k3
    // trade off against each other).
    for (u, v) in [
        (300.0, 180.0),
        (980.0, 540.0),
        (640.0, 360.0),
        (300.0, 540.0),
        (980.0, 180.0),
    ] {
        let px = nalgebra::Point2::new(u, v);
        let b = truth.pixel_to_ray(&px).unwrap();
        let back = c
            .project(&nalgebra::Point3::from(b.into_inner() * 1000.0))
            .unwrap();
        // The principal point is Zhang's least-determined parameter: allow 1 px.
        assert!(
            (back - px).norm() < 1.0,
            "the true ray at ({u},{v}) projects to {back:?} with the calibration"
        );
    }
}

/// The covariance ylgs builds from the fit's Jacobian gives back OpenCV's
/// standard deviations on its diagonal, and the projection-uncertainty map
/// grows from the centre, where the views were, to the corners.
#[test]
fn intrinsics_covariance_matches_opencvs_std_and_maps_the_uncertainty() {
    let board = camera::Board::parse("9x6", 25.0).unwrap();
    let cal = camera::calibrate(&left_images(), &board).unwrap();
    let cov = cal.covariance.as_ref().expect("a covariance");
    for (i, s) in cal.std.to_array().iter().enumerate() {
        let ours = cov[i][i].sqrt();
        assert!(
            (ours / s - 1.0).abs() < 0.05,
            "parameter {i}: {ours} vs OpenCV {s}"
        );
    }
    let map = cal.uncertainty.as_ref().expect("an uncertainty map");
    assert_eq!((map.cols, map.rows), (16, 9));
    let corner = map.sigma_px[0][0];
    eprintln!(
        "uncertainty: centre {} px, corner {corner} px, worst {} px",
        map.centre_px, map.worst_px
    );
    assert!(map.centre_px > 0.0 && map.centre_px < 1.0, "{map:?}");
    assert!(corner > map.centre_px && map.worst_px >= corner, "{map:?}");
}
