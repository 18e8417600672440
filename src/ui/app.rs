//! The top-level eframe application and the native window.

use super::status::StationInfo;

/// The operator application. It renders state it is given; it owns no
/// device or engine state.
pub struct YlgsApp {
    info: StationInfo,
}

impl YlgsApp {
    pub fn new(info: StationInfo) -> Self {
        Self { info }
    }

    /// Draws the whole window into `ui`.
    pub fn show(&mut self, ui: &mut egui::Ui) {
        egui::Panel::top("title_bar").show(ui, |ui| {
            ui.horizontal(|ui| {
                ui.heading("YLGS");
                ui.label("torch-tip localization station");
            });
        });
        egui::CentralPanel::default().show(ui, |ui| {
            ui.heading("Build");
            for line in self.info.lines() {
                ui.label(line);
            }
            ui.separator();
            if self.info.station.is_none() {
                ui.label(
                    "No station is running: there is no camera picture, range or tip \
                     estimate to show. The geometry core (camera model, range fusion, \
                     galvo model, torch frames, metrics) is built and tested.",
                );
            }
        });
    }
}

impl eframe::App for YlgsApp {
    fn ui(&mut self, ui: &mut egui::Ui, _frame: &mut eframe::Frame) {
        self.show(ui);
    }
}

/// Opens the native window titled "YLGS" and runs until it is closed.
pub fn run_native(info: StationInfo) -> anyhow::Result<()> {
    let options = eframe::NativeOptions {
        viewport: egui::ViewportBuilder::default()
            .with_title("YLGS")
            .with_inner_size([1280.0, 800.0]),
        renderer: eframe::Renderer::Wgpu,
        ..Default::default()
    };
    eframe::run_native(
        "YLGS",
        options,
        Box::new(move |_cc| Ok(Box::new(YlgsApp::new(info)))),
    )
    .map_err(|e| anyhow::anyhow!("could not open the window: {e}"))
}
