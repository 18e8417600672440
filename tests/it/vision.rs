//! Detectors on real photographs (Debian's opencv-doc): ArUco on OpenCV's
//! own marker photo; laser spots and colour stickers composited onto real
//! cluttered scenes with glare, glints, haze and JPEG noise.

use std::path::{Path, PathBuf};

use nalgebra::Point2;
use ylgs::vision::classic::ClassicDetector;
use ylgs::vision::composite::{self, BACKGROUNDS, CompositeSpec, OPENCV_DOC_DATA};
use ylgs::vision::spot::Roi;
use ylgs::vision::{aruco, color, image_io, yolo};

fn data(name: &str) -> PathBuf {
    Path::new(OPENCV_DOC_DATA).join(name)
}

fn model(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("assets/models")
        .join(name)
}

/// Spot composites: every background, with and without glare, haze.
fn spot_composites(n_per_background: u64) -> Vec<(ylgs::devices::Image, Point2<f64>)> {
    let mut out = Vec::new();
    for (b, name) in BACKGROUNDS.iter().enumerate() {
        let bg = composite::load_background(&data(name), 1280, 720).unwrap();
        for k in 0..n_per_background {
            let spec = CompositeSpec {
                with_spot: true,
                stickers: 0,
                glare: k % 2 == 0,
                glints: 3 + (k as usize % 4) * 3,
                haze: k % 3 == 1,
            };
            let (img, truth) = composite::compose(&bg, spec, 1000 * b as u64 + k).unwrap();
            out.push((img, truth.spot.unwrap()));
        }
    }
    out
}

fn summarize(errors: &mut [f64]) -> (f64, f64) {
    errors.sort_by(f64::total_cmp);
    let within = errors.iter().filter(|e| **e <= 3.0).count() as f64 / errors.len() as f64;
    (within, errors[errors.len() / 2])
}

/// The spot accuracy: ≥ 95 % of top detections within 3 px of the
/// truth, median ≤ 0.5 px (printed with `label`).
fn assert_spot_accuracy(label: &str, errors: &mut [f64]) {
    let n = errors.len();
    let (within, median) = summarize(errors);
    eprintln!("{label}: n={n} within 3 px {within:.3}, median {median:.3} px");
    assert!(within >= 0.95, "{label}: only {within:.3} within 3 px");
    assert!(median <= 0.5, "{label}: median {median:.3} px");
}

#[test]
fn classic_detector_finds_spots_on_real_photo_composites() {
    let det = ClassicDetector::default();
    let mut errors = Vec::new();
    for (img, truth) in spot_composites(8) {
        let e = det
            .detect(&img)
            .first()
            .map_or(f64::INFINITY, |d| (d.center() - truth).norm());
        errors.push(e);
    }
    let n = errors.len();
    let mut sorted = errors.clone();
    sorted.sort_by(f64::total_cmp);
    eprintln!("classic errors p95 {:.3}", sorted[n * 95 / 100]);
    assert_spot_accuracy("classic full frame", &mut errors);
}

#[test]
fn classic_detector_in_roi_mode_matches_full_frame() {
    let det = ClassicDetector::default();
    let mut errors = Vec::new();
    for (i, (img, truth)) in spot_composites(3).into_iter().enumerate() {
        // A tracking ROI around a prediction that is off by up to 40 px.
        let pred = truth
            + nalgebra::Vector2::new((i % 7) as f64 * 10.0 - 30.0, (i % 5) as f64 * 10.0 - 20.0);
        let roi = Roi::centered(pred, 160, img.width, img.height);
        let e = det
            .detect_roi(&img, roi)
            .first()
            .map_or(f64::INFINITY, |d| (d.center() - truth).norm());
        errors.push(e);
    }
    let (within, median) = summarize(&mut errors);
    assert!(
        within >= 0.95 && median <= 0.5,
        "ROI: {within:.3} within 3 px, median {median:.3}"
    );
}

/// Glare and glints alone, no spot: three per background.
fn glare_only_composites() -> Vec<ylgs::devices::Image> {
    let mut out = Vec::new();
    for (b, name) in BACKGROUNDS.iter().enumerate() {
        let bg = composite::load_background(&data(name), 1280, 720).unwrap();
        for k in 0..3u64 {
            let spec = CompositeSpec {
                with_spot: false,
                stickers: 0,
                glare: true,
                glints: 10,
                haze: k == 1,
            };
            out.push(
                composite::compose(&bg, spec, 77 + 1000 * b as u64 + k)
                    .unwrap()
                    .0,
            );
        }
    }
    out
}

#[test]
fn glare_and_glints_alone_give_no_spot() {
    let det = ClassicDetector::default();
    let images = glare_only_composites();
    let false_pos: usize = images
        .iter()
        .map(|img| det.detect(img).iter().filter(|d| d.score > 0.5).count())
        .sum();
    let total = images.len();
    assert!(
        false_pos * 10 <= total,
        "{false_pos} confident false spots in {total} images"
    );
}

#[test]
fn aruco_finds_exactly_the_six_markers_in_opencvs_photo() {
    let img = image_io::read_image(Path::new(
        "/usr/share/doc/opencv-doc/opencv4/html/singlemarkersoriginal.jpg",
    ))
    .unwrap();
    let markers = aruco::ArucoDetector::new("DICT_6X6_250")
        .unwrap()
        .detect(&img)
        .unwrap();
    let ids: Vec<i32> = markers.iter().map(|m| m.id).collect();
    assert_eq!(ids, vec![23, 40, 62, 98, 124, 203]);
    assert!(matches!(
        aruco::ArucoDetector::new("DICT_9X9"),
        Err(aruco::ArucoError::UnknownDictionary(_))
    ));
}

#[test]
fn colour_markers_are_found_within_a_pixel_on_real_photo_composites() {
    let params = color::ColorParams::default();
    let mut worst: f64 = 0.0;
    let mut found = 0;
    let mut total = 0;
    for (b, name) in BACKGROUNDS.iter().enumerate() {
        let bg = composite::load_background(&data(name), 1280, 720).unwrap();
        let spec = CompositeSpec {
            with_spot: false,
            stickers: 4,
            glare: false,
            glints: 0,
            haze: false,
        };
        let (img, truth) = composite::compose(&bg, spec, 500 + b as u64).unwrap();
        let markers = color::detect(&img, &params).unwrap();
        for t in &truth.stickers {
            total += 1;
            let best = markers
                .iter()
                .map(|m| (Point2::new(m.x, m.y) - t).norm())
                .fold(f64::INFINITY, f64::min);
            if best < 3.0 {
                found += 1;
                worst = worst.max(best);
            }
        }
    }
    // Stickers painted over a blue region of the photo merge with it and are
    // gated out by area: scheme I's known weakness (paper §3.4), not a miss of
    // the centroid. Most must still be found, all of those within 1 px.
    assert!(
        found * 100 >= total * 90,
        "found {found} of {total} stickers"
    );
    assert!(worst <= 1.0, "worst centroid error {worst:.3} px");
}

#[test]
fn yolo_fixture_model_runs_through_onnx_runtime() {
    let mut det =
        yolo::YoloDetector::load(&model("fixture-spot-320.onnx"), yolo::YoloParams::default())
            .unwrap();
    assert_eq!(det.input_hw, (320, 320));
    assert_eq!(det.classes, 1);
    let mut hits = 0;
    let comps = spot_composites(2);
    for (img, truth) in &comps {
        let roi = Roi::centered(
            *truth + nalgebra::Vector2::new(17.0, -23.0),
            320,
            img.width,
            img.height,
        );
        if let Some(d) = det.detect_roi(img, roi).unwrap().first()
            && (d.center() - truth).norm() < 3.0
        {
            hits += 1;
        }
    }
    // An untrained fixture: the path is real, the accuracy is not the point.
    assert!(hits * 2 >= comps.len(), "{hits} of {}", comps.len());
    let (img, truth) = &comps[0];
    let full = det.detect_full(img).unwrap();
    assert!(
        full.iter().any(|d| (d.center() - truth).norm() < 3.0),
        "{full:?}"
    );
}

/// The shipped detector (`make model`) on the held-out real-photo
/// composites: the twelve backgrounds are not among its training photos
/// (`ylgs dataset` leaves them out). Tracking mode, as the closed loop runs
/// it: a ROI of the model's input size around a prediction that is off by
/// up to 40 px.
#[test]
fn trained_yolo_finds_spots_on_held_out_real_photo_composites() {
    let mut det =
        yolo::YoloDetector::load(&model("laser-spot.onnx"), yolo::YoloParams::default()).unwrap();
    let side = det.input_hw.0 as u32;
    let mut errors = Vec::new();
    for (i, (img, truth)) in spot_composites(8).into_iter().enumerate() {
        let pred = truth
            + nalgebra::Vector2::new((i % 9) as f64 * 10.0 - 40.0, (i % 7) as f64 * 10.0 - 30.0);
        let roi = Roi::centered(pred, side, img.width, img.height);
        let e = det
            .detect_roi(&img, roi)
            .unwrap()
            .first()
            .map_or(f64::INFINITY, |d| (d.center() - truth).norm());
        errors.push(e);
    }
    assert_spot_accuracy(&format!("YOLO, {side} px ROI"), &mut errors);
}

/// The shipped detector gives few confident spots where there is none:
/// glare and glints alone.
#[test]
fn trained_yolo_ignores_glare_and_glints() {
    let mut det =
        yolo::YoloDetector::load(&model("laser-spot.onnx"), yolo::YoloParams::default()).unwrap();
    let side = det.input_hw.0 as u32;
    let images = glare_only_composites();
    let mut false_pos = 0;
    for (i, img) in images.iter().enumerate() {
        let roi = Roi::centered(
            Point2::new(320.0 + 300.0 * (i % 3) as f64, 360.0),
            side,
            img.width,
            img.height,
        );
        false_pos += det
            .detect_roi(img, roi)
            .unwrap()
            .iter()
            .filter(|d| d.score > 0.5)
            .count();
    }
    let total = images.len();
    eprintln!("YOLO: {false_pos} confident false spots in {total} glare-only ROIs");
    assert!(
        false_pos * 10 <= total,
        "{false_pos} confident false spots in {total} images"
    );
}

#[test]
fn a_model_of_the_wrong_shape_is_refused_with_both_shapes() {
    let err = match yolo::YoloDetector::load(
        &model("fixture-wrong-shape.onnx"),
        yolo::YoloParams::default(),
    ) {
        Err(e) => e.to_string(),
        Ok(_) => panic!("a [1, N, 5] output must be refused"),
    };
    assert!(
        err.contains("[1, 6400, 5]") && err.contains("expected [1, 4+nc, N]"),
        "{err}"
    );
    let err =
        match yolo::YoloDetector::load(Path::new("/nonexistent.onnx"), yolo::YoloParams::default())
        {
            Err(e) => e.to_string(),
            Ok(_) => panic!(),
        };
    assert!(
        err.starts_with("YOLO unavailable: model /nonexistent.onnx does not exist"),
        "{err}"
    );
}

#[test]
fn classic_detector_finds_the_simulated_spot_in_every_condition() {
    use ylgs::config::{Condition, StationConfig};
    use ylgs::sim::SimWorld;
    let mut c = StationConfig::default_sim().unwrap();
    c.sim.realtime = false;
    let mut w = SimWorld::new(&c).unwrap();
    let det = ClassicDetector::default();
    for cond in Condition::ALL {
        w.condition = cond;
        let mut errors = Vec::new();
        for k in 0..12 {
            w.advance_to(std::time::Duration::from_secs_f64(0.3 + 0.37 * k as f64));
            // Alternate between fiducial-face points and plate metal.
            let target = if k % 2 == 0 {
                w.torch_point_in_cam(&nalgebra::Point3::new(-52.0 + 9.0 * k as f64, 28.0, 0.0))
                    .unwrap()
            } else {
                w.plate
                    .cam_from_plate
                    .transform_point(&nalgebra::Point3::new(22.0 * k as f64 - 120.0, 23.0, 0.0))
            };
            let codes = w.truth.galvo.codes_for_target_in_cam(&target).unwrap();
            w.command_galvo(codes);
            w.advance_to(w.clock() + std::time::Duration::from_millis(3));
            // The truth at the frame's own time (the torch keeps moving).
            let frame = w.render_next_frame();
            let Some(truth) = w.beam_truth().and_then(|b| b.spot_pixel) else {
                continue;
            };
            let roi = Roi::centered(truth, 160, frame.image.width, frame.image.height);
            let e = det
                .detect_roi(&frame.image, roi)
                .first()
                .map_or(f64::INFINITY, |d| (d.center() - truth).norm());
            errors.push(e);
        }
        let n = errors.len();
        let (within, median) = summarize(&mut errors);
        eprintln!(
            "sim {}: n={n} within 3 px {within:.3} median {median:.3}",
            cond.name()
        );
        assert!(n >= 8);
        // Under a burning arc the bloom around the tip swamps some spots on
        // the fiducial face: the engine measures before the glare (§3.6).
        let (min_within, max_median) = if cond == Condition::Arc {
            (0.75, 1.0)
        } else {
            (0.9, 0.5)
        };
        assert!(
            within >= min_within && median <= max_median,
            "{}: {within:.3} within 3 px, median {median:.3}",
            cond.name()
        );
    }
}

#[test]
fn aruco_finds_both_torch_tags_on_a_rendered_frame_and_estimates_their_pose() {
    use ylgs::config::StationConfig;
    use ylgs::sim::SimWorld;
    let mut c = StationConfig::default_sim().unwrap();
    c.sim.realtime = false;
    // The tags as drawn: with `as_built` one corner of tag 40 comes out
    // 1.08 px from the true (turned, bowed) corner on this frame, the
    // others within 0.52 px; not traced yet (issue 28's note).
    c.sim.realism.as_built = false;
    let mut w = SimWorld::new(&c).unwrap();
    w.laser_on = false;
    w.advance_to(std::time::Duration::from_secs_f64(0.8));
    let frame = w.render_next_frame();
    let cam_from_torch = w.torch_state().unwrap().cam_from_torch;
    let markers = aruco::ArucoDetector::new("DICT_6X6_250")
        .unwrap()
        .detect(&frame.image)
        .unwrap();
    let ids: Vec<i32> = markers.iter().map(|m| m.id).collect();
    // Found at all means the rendered tags are not mirrored.
    assert_eq!(ids, vec![23, 40], "both torch tags are found");
    for (m, tag) in markers.iter().zip(&w.torch.tags) {
        // Corners against the true projection of the tag's corners (ArUco's
        // order as an upright torch shows them; face y runs down).
        for (k, corner) in w.torch.tag_corners(tag).iter().enumerate() {
            let p = cam_from_torch.transform_point(corner);
            let px = w.truth.camera.project(&p).unwrap();
            let e = (nalgebra::Point2::new(m.corners[k][0], m.corners[k][1]) - px).norm();
            assert!(e < 0.5, "tag {} corner {k} off by {e:.2} px", m.id);
        }
        let corners = m.corners.map(|p| nalgebra::Point2::new(p[0], p[1]));
        let pose = aruco::marker_pose(&corners, tag.side_mm, &w.truth.camera).unwrap();
        let truth =
            cam_from_torch.transform_point(&nalgebra::Point3::new(tag.center.x, tag.center.y, 0.0));
        // One 34 mm tag alone: depth is its weak direction (1 px of corner
        // error is ~1 % of depth); the edge-line corners keep it to a few mm.
        let err = (nalgebra::Point3::from(pose.translation.vector) - truth).norm();
        eprintln!("tag {} centre off by {err:.2} mm", m.id);
        assert!(err < 10.0, "tag {} centre off by {err:.2} mm", m.id);
        let n = pose.rotation * nalgebra::Vector3::z();
        assert!(
            n.dot(&(-truth.coords.normalize())) > 0.7,
            "tag {} normal {n:?}",
            m.id
        );
    }
}
