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
