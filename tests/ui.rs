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
    let before = engine.latest().unwrap().galvo.unwrap().commanded;
    let mut app = YlgsApp::with_engine(info(), engine, 1200.0);
    {
        let mut harness = Harness::builder()
            .with_size(egui::vec2(1400.0, 860.0))
            .build_ui(|ui| app.show(ui));
        harness.run();
        // The picture centre lies left of the galvo (mounted 85 mm to the right).
        harness.get_by_role(egui::accesskit::Role::Image).click();
        harness.run();
    }
    let engine = app.into_engine().unwrap();
    for _ in 0..200 {
        let now = engine.latest().unwrap().galvo.unwrap().commanded;
        if now != before {
            assert!(
                now.x < before.x,
                "aimed left of centre: {now:?} vs {before:?}"
            );
            return;
        }
        std::thread::sleep(std::time::Duration::from_millis(10));
    }
    panic!("the galvo command never changed");
}
