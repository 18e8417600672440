//! The top-level eframe application and the native window.

use super::live_view::LiveView;
use super::status::StationInfo;
use crate::engine::{self, Command, EngineHandle};
use crate::station::{self, StationConfig};

/// The operator application. It renders the engine's latest snapshot and
/// sends commands; it owns no device or engine state.
pub struct YlgsApp {
    info: StationInfo,
    engine: Option<EngineHandle>,
    /// Why no station runs, when none does.
    problem: Option<String>,
    live: LiveView,
    aim_depth_mm: f64,
}

impl YlgsApp {
    /// An app without a running station.
    pub fn new(info: StationInfo) -> Self {
        Self {
            info,
            engine: None,
            problem: None,
            live: LiveView::default(),
            aim_depth_mm: 1200.0,
        }
    }

    /// An app showing a running engine.
    pub fn with_engine(info: StationInfo, engine: EngineHandle, aim_depth_mm: f64) -> Self {
        Self {
            engine: Some(engine),
            aim_depth_mm,
            ..Self::new(info)
        }
    }

    /// An app that explains why the station could not start.
    pub fn with_problem(info: StationInfo, problem: String) -> Self {
        Self {
            problem: Some(problem),
            ..Self::new(info)
        }
    }

    /// Gives back the engine (tests, shutdown).
    pub fn into_engine(self) -> Option<EngineHandle> {
        self.engine
    }

    /// Draws the whole window into `ui`.
    pub fn show(&mut self, ui: &mut egui::Ui) {
        egui::Panel::top("title_bar").show(ui, |ui| {
            ui.horizontal(|ui| {
                ui.heading("YLGS");
                ui.label("torch-tip localization station");
            });
        });
        let snap = self.engine.as_ref().and_then(EngineHandle::latest);
        egui::Panel::right("side")
            .default_size(340.0)
            .show(ui, |ui| {
                if let Some(s) = &snap {
                    super::device_panel::show(ui, s);
                    ui.separator();
                }
                ui.heading("Build");
                for line in self.info.lines() {
                    ui.label(line);
                }
            });
        egui::CentralPanel::default().show(ui, |ui| match (&snap, &self.problem) {
            (Some(s), _) => {
                if let Some(px) = self.live.show(ui, s)
                    && let Some(e) = &self.engine
                {
                    e.send(Command::AimAtPixel {
                        pixel: px,
                        depth_mm: self.aim_depth_mm,
                    });
                }
            }
            (None, Some(p)) => {
                ui.colored_label(
                    egui::Color32::LIGHT_RED,
                    format!("The station could not start: {p}"),
                );
            }
            (None, None) if self.engine.is_some() => {
                ui.label("Waiting for the first camera frame…");
            }
            (None, None) => {
                ui.label("No station is running: there is no camera picture to show.");
            }
        });
    }
}

impl eframe::App for YlgsApp {
    fn ui(&mut self, ui: &mut egui::Ui, _frame: &mut eframe::Frame) {
        self.show(ui);
    }
}

/// Opens the native window titled "YLGS" on the given station and runs
/// until it is closed.
pub fn run_native(mut info: StationInfo, config: StationConfig) -> anyhow::Result<()> {
    let options = eframe::NativeOptions {
        viewport: egui::ViewportBuilder::default()
            .with_title("YLGS")
            .with_inner_size([1400.0, 860.0]),
        renderer: eframe::Renderer::Wgpu,
        ..Default::default()
    };
    info.station = Some(config.name.clone());
    let depth = config.plate.distance_mm;
    eframe::run_native(
        "YLGS",
        options,
        Box::new(move |cc| {
            let ctx = cc.egui_ctx.clone();
            let app = match station::open(config) {
                Ok(opened) => {
                    match engine::start(opened.station, Box::new(move || ctx.request_repaint())) {
                        Ok(e) => YlgsApp::with_engine(info, e, depth),
                        Err(e) => YlgsApp::with_problem(info, format!("engine thread: {e}")),
                    }
                }
                Err(e) => YlgsApp::with_problem(info, e),
            };
            Ok(Box::new(app))
        }),
    )
    .map_err(|e| anyhow::anyhow!("could not open the window: {e}"))
}
