//! `ylgs detect …` as scripts use it: the JSON contract and the errors.

use std::path::Path;

use crate::support::{self, ylgs, ylgs_json};
use ylgs::vision::composite::{self, CompositeSpec, OPENCV_DOC_DATA};

#[test]
fn detect_aruco_reports_ids_centres_and_corners() {
    let v = ylgs_json(&[
        "detect",
        "aruco",
        "--image",
        "/usr/share/doc/opencv-doc/opencv4/html/singlemarkersoriginal.jpg",
        "--json",
    ]);
    let markers = v["markers"].as_array().unwrap();
    let ids: Vec<i64> = markers.iter().map(|m| m["id"].as_i64().unwrap()).collect();
    assert_eq!(ids, vec![23, 40, 62, 98, 124, 203]);
    assert_eq!(markers[0]["corners"].as_array().unwrap().len(), 4);
    assert_eq!(markers[0]["center"].as_array().unwrap().len(), 2);
}

#[test]
fn detect_spot_finds_a_composited_spot_with_both_detectors() {
    let bg =
        composite::load_background(&Path::new(OPENCV_DOC_DATA).join("building.jpg"), 1280, 720)
            .unwrap();
    let spec = CompositeSpec {
        with_spot: true,
        stickers: 0,
        glare: true,
        glints: 6,
        haze: false,
    };
    let (img, truth) = composite::compose(&bg, spec, 4242).unwrap();
    let t = truth.spot.unwrap();
    let path = std::env::temp_dir().join(format!("ylgs-spot-{}.png", std::process::id()));
    ylgs::vision::image_io::write_image(&path, &img).unwrap();
    let p = path.to_str().unwrap();
    let v = ylgs_json(&[
        "detect",
        "spot",
        "--image",
        p,
        "--detector",
        "classic",
        "--json",
    ]);
    let d = &v["detections"][0];
    for k in ["x", "y", "w", "h", "score"] {
        assert!(d[k].is_f64(), "{k} missing in {v}");
    }
    assert!(v["elapsed_ms"].as_f64().unwrap() >= 0.0);
    let e = (d["x"].as_f64().unwrap() - t.x).hypot(d["y"].as_f64().unwrap() - t.y);
    assert!(e < 1.0, "classic off by {e} px");
    let model = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/assets/models/fixture-spot-320.onnx"
    );
    let v = ylgs_json(&[
        "detect",
        "spot",
        "--image",
        p,
        "--detector",
        "yolo",
        "--model",
        model,
        "--json",
    ]);
    assert_eq!(v["detector"], "yolo", "{v}");
    // Left to choose, with no model where it looks: classic, and it says so.
    let out = support::run_ok(
        support::ylgs()
            .args(["detect", "spot", "--image", p, "--json", "--model"])
            .arg(std::env::temp_dir().join("ylgs-no-such-model.onnx")),
    );
    let fell: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(fell["detector"], "classic", "{fell}");
    let note = fell["detector_note"].as_str().unwrap();
    assert!(note.contains("no YOLO model at"), "{note}");
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("using the classic detector"), "{err}");
    // The untrained fixture model: the contract and a real run, not accuracy
    // (that is tested in tests/vision.rs).
    for d in v["detections"].as_array().unwrap() {
        let (x, y) = (d["x"].as_f64().unwrap(), d["y"].as_f64().unwrap());
        assert!(
            (0.0..1280.0).contains(&x) && (0.0..720.0).contains(&y),
            "{d}"
        );
        assert!(d["score"].as_f64().unwrap() >= 0.25);
    }
    std::fs::remove_file(&path).ok();
}

#[test]
fn detect_errors_are_one_sentence() {
    let out = ylgs()
        .args(["detect", "spot", "--image", "/nonexistent.png"])
        .output()
        .unwrap();
    assert!(!out.status.success());
    assert_eq!(
        String::from_utf8_lossy(&out.stderr).trim(),
        "ylgs: cannot read image /nonexistent.png: no such file"
    );
    let out = ylgs()
        .args([
            "detect",
            "color",
            "--image",
            "/usr/share/doc/opencv-doc/examples/data/fruits.jpg",
            "--hsv",
            "1,2,3",
        ])
        .output()
        .unwrap();
    assert_eq!(
        String::from_utf8_lossy(&out.stderr).trim(),
        "ylgs: --hsv: expected six numbers H1,S1,V1,H2,S2,V2, found \"1,2,3\""
    );
    let out = ylgs()
        .args([
            "detect",
            "aruco",
            "--image",
            "/usr/share/doc/opencv-doc/examples/data/fruits.jpg",
            "--dict",
            "DICT_9X9",
        ])
        .output()
        .unwrap();
    assert!(
        String::from_utf8_lossy(&out.stderr)
            .starts_with("ylgs: unknown ArUco dictionary \"DICT_9X9\"")
    );
    let out = ylgs()
        .args([
            "detect",
            "spot",
            "--image",
            "/usr/share/doc/opencv-doc/examples/data/fruits.jpg",
            "--detector",
            "yolo",
            "--model",
            "/no/model.onnx",
        ])
        .output()
        .unwrap();
    assert_eq!(
        String::from_utf8_lossy(&out.stderr).trim(),
        "ylgs: YOLO unavailable: model /no/model.onnx does not exist"
    );
}

#[test]
fn detect_color_finds_stickers_on_a_real_photo() {
    let bg = composite::load_background(&Path::new(OPENCV_DOC_DATA).join("fruits.jpg"), 1280, 720)
        .unwrap();
    let spec = CompositeSpec {
        with_spot: false,
        stickers: 3,
        glare: false,
        glints: 0,
        haze: false,
    };
    let (img, truth) = composite::compose(&bg, spec, 9).unwrap();
    let path = std::env::temp_dir().join(format!("ylgs-color-{}.png", std::process::id()));
    ylgs::vision::image_io::write_image(&path, &img).unwrap();
    let v = ylgs_json(&[
        "detect",
        "color",
        "--image",
        path.to_str().unwrap(),
        "--json",
    ]);
    let markers = v["markers"].as_array().unwrap();
    for t in &truth.stickers {
        let best = markers
            .iter()
            .map(|m| (m["x"].as_f64().unwrap() - t.x).hypot(m["y"].as_f64().unwrap() - t.y))
            .fold(f64::INFINITY, f64::min);
        assert!(best < 1.0, "sticker at {t:?}: nearest marker {best} px");
    }
    std::fs::remove_file(&path).ok();
}
