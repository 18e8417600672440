//! UI tests with egui_kittest: what the window shows.

use egui_kittest::Harness;
use egui_kittest::kittest::Queryable;
use ylgs::ui::{StationInfo, YlgsApp};

fn info() -> StationInfo {
    StationInfo {
        version: "0.1.0".into(),
        opencv: "OpenCV 4.6.0".into(),
        onnx_runtime: "ONNX Runtime unavailable: test".into(),
        station: None,
        calibration: Vec::new(),
    }
}

#[test]
fn window_shows_title_and_probed_facts() {
    let mut app = YlgsApp::new(info());
    let mut harness = Harness::new_ui(|ui| app.show(ui));
    harness.run();
    harness.get_by_label("YLGS");
    harness.get_by_label("OpenCV 4.6.0");
    harness.get_by_label("ONNX Runtime unavailable: test");
}

#[test]
fn without_a_station_the_window_says_so() {
    let mut app = YlgsApp::new(info());
    let mut harness = Harness::new_ui(|ui| app.show(ui));
    harness.run();
    harness.get_by_label("Station: none configured");
}

fn sim_engine() -> ylgs::engine::EngineHandle {
    let mut c = ylgs::station::StationConfig::default_sim().unwrap();
    c.sim.realtime = false;
    let opened = ylgs::station::open(c).unwrap();
    ylgs::engine::start(opened.station, Box::new(|| {})).unwrap()
}

fn wait_for_snapshot(e: &ylgs::engine::EngineHandle) {
    for _ in 0..500 {
        if e.latest().is_some() {
            return;
        }
        std::thread::sleep(std::time::Duration::from_millis(10));
    }
    panic!("no snapshot from the engine");
}

#[test]
fn live_station_shows_its_devices() {
    let engine = sim_engine();
    wait_for_snapshot(&engine);
    let mut app = YlgsApp::with_engine(info(), engine, 1200.0);
    let mut harness = Harness::builder()
        .with_size(egui::vec2(1400.0, 860.0))
        .build_ui(|ui| app.show(ui));
    harness.run();
    harness.get_by_label("simulated station");
    harness.get_by_label("Galvo");
    harness.get_by_label("Range");
}

#[test]
fn clicking_the_live_view_steers_the_galvo() {
    let engine = sim_engine();
    wait_for_snapshot(&engine);
    // Where a click on the picture centre must aim: the calibration in force
    // (calib/, nominal where empty), through the centre pixel at 1200 mm.
    let config = ylgs::station::StationConfig::default_sim().unwrap();
    let cal = ylgs::calibration::set::CalibrationSet::load(std::path::Path::new("calib"), &config);
    let ray = cal
        .camera
        .pixel_to_ray(&nalgebra::Point2::new(640.0, 360.0))
        .unwrap()
        .into_inner();
    let expected = cal
        .galvo
        .codes_for_target_in_cam(&nalgebra::Point3::from(ray * (1200.0 / ray.z)))
        .unwrap();
    let mut app = YlgsApp::with_engine(info(), engine, 1200.0);
    {
        let mut harness = Harness::builder()
            .with_size(egui::vec2(1400.0, 860.0))
            .build_ui(|ui| app.show(ui));
        harness.run();
        harness.get_by_role(egui::accesskit::Role::Image).click();
        harness.run();
    }
    let engine = app.into_engine().unwrap();
    let near = |c: ylgs::geometry::GalvoCodes| {
        (i32::from(c.x) - i32::from(expected.x)).abs() <= 60
            && (i32::from(c.y) - i32::from(expected.y)).abs() <= 60
    };
    for _ in 0..300 {
        let now = engine.latest().unwrap().galvo.unwrap().commanded;
        if near(now) {
            // The click paused the tracking loop: the aim stays.
            std::thread::sleep(std::time::Duration::from_millis(300));
            let later = engine.latest().unwrap().galvo.unwrap().commanded;
            assert_eq!(later, now, "the loop took the galvo back");
            return;
        }
        std::thread::sleep(std::time::Duration::from_millis(10));
    }
    panic!(
        "the galvo never aimed at the clicked pixel ({expected:?}); last {:?}",
        engine.latest().unwrap().galvo.unwrap().commanded
    );
}
