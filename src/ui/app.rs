//! The top-level eframe application and the native window: the operator
//! view (live picture with overlays, hole map, status bar, scheme selector)
//! and the engineer's panels (events, error plot, layout import), with the
//! settings kept by eframe's storage.

use std::collections::VecDeque;
use std::time::Instant;

use serde::{Deserialize, Serialize};

use super::context::ViewerContext;
use super::error_plot::ErrorPlot;
use super::event_log::EventLog;
use super::hole_map::HoleMapView;
use super::layout_import::LayoutImport;
use super::live_view::LiveView;
use super::overlays::Overlays;
use super::settings_panel::{SettingsAction, SettingsPanel};
use super::status::StationInfo;
use super::wizard::Wizard;
use crate::config::StationConfig;
use crate::engine::{self, Command, EngineHandle, EvaluationRequest};
use crossbeam_channel::Sender;

/// The side panel's pages.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
pub enum Tab {
    /// The tube sheet's holes: welded, under the tip, next, last.
    #[default]
    HoleMap,
    /// The engine's events, newest first.
    Events,
    /// Error against distance: an evaluation beside the paper's, and the live history.
    ErrorPlot,
    /// Import a tube-sheet layout file.
    Layout,
    /// The calibrations in force and the calibration wizards.
    Calibration,
    /// Each device's state and readings.
    Devices,
    /// The station file's settings, editable and saved.
    Settings,
    /// Shown only when a plant link (Modbus, MQTT) runs.
    Plant,
}

impl Tab {
    /// Every page, in the order of their tabs and keys (F1–F7).
    pub const ALL: [Tab; 7] = [
        Tab::HoleMap,
        Tab::Events,
        Tab::ErrorPlot,
        Tab::Layout,
        Tab::Calibration,
        Tab::Devices,
        Tab::Settings,
    ];

    /// The tab's title.
    pub fn title(self) -> &'static str {
        match self {
            Tab::HoleMap => "Hole map",
            Tab::Events => "Events",
            Tab::ErrorPlot => "Error plot",
            Tab::Layout => "Layout",
            Tab::Calibration => "Calibration",
            Tab::Devices => "Devices",
            Tab::Settings => "Settings",
            Tab::Plant => "Plant",
        }
    }

    /// Its name on the command line (`hole-map`, `error-plot`, …).
    pub fn name(self) -> &'static str {
        match self {
            Tab::HoleMap => "hole-map",
            Tab::Events => "events",
            Tab::ErrorPlot => "error-plot",
            Tab::Layout => "layout",
            Tab::Calibration => "calibration",
            Tab::Devices => "devices",
            Tab::Settings => "settings",
            Tab::Plant => "plant",
        }
    }

    /// The page of a command-line name.
    pub fn from_name(name: &str) -> Option<Tab> {
        Self::ALL.into_iter().find(|t| t.name() == name)
    }
}

/// What the app remembers between runs (eframe storage).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct Settings {
    /// Which overlays the live view draws.
    pub overlays: Overlays,
    /// The side panel's page shown.
    pub tab: Tab,
    /// Dark theme (`false`: the light theme for a bright shop).
    pub dark: bool,
    /// Layout files imported lately, newest first.
    pub recent_layouts: Vec<String>,
    /// The evaluation result shown in the error plot (empty: the last one
    /// the window ran, kept in the user's data directory).
    pub eval_json: String,
}

impl Default for Settings {
    fn default() -> Self {
        Self {
            overlays: Overlays::default(),
            tab: Tab::HoleMap,
            dark: true,
            recent_layouts: Vec::new(),
            eval_json: String::new(),
        }
    }
}

/// What the command line asks of the window at start.
#[derive(Debug, Clone, Default)]
pub struct StartOptions {
    /// A layout CSV to import.
    pub layout: Option<std::path::PathBuf>,
    /// Log the UI frame time every this many seconds.
    pub frame_log_s: Option<f64>,
    /// The plant link to start beside the engine (Modbus, MQTT).
    pub plant: crate::plant::PlantOptions,
    /// Open on this page.
    pub page: Option<Tab>,
    /// Dark (true) or light theme.
    pub dark: Option<bool>,
    /// Ask the engine for an evaluation at start (as "Run evaluation").
    pub run_eval: bool,
    /// Open the calibration wizard's Verification page and run a check
    /// at start (as "Run verification").
    pub run_verify: bool,
    /// Start the camera wizard's guided capture at start and take this
    /// many views, then a shaken one (for scripts/screenshot.sh).
    pub guided_views: Option<usize>,
    /// Record the session (`ylgs gui --record`): the engine feeds it.
    pub recorder: Option<crate::record::Recorder>,
    /// Replay this recording at start (`ylgs gui --replay`).
    pub replay: Option<std::path::PathBuf>,
    /// And go to this frame of it.
    pub replay_frame: Option<u64>,
}

/// UI frames whose time the frame timer keeps.
const TIMER_FRAMES: usize = 240;

/// The operator application. It renders the engine's latest snapshot and
/// sends commands; it owns no device or engine state.
pub struct YlgsApp {
    info: StationInfo,
    engine: Option<EngineHandle>,
    /// Commands to the engine (to nowhere without one).
    commands: Sender<Command>,
    /// Why no station runs, when none does.
    problem: Option<String>,
    live: LiveView,
    aim_depth_mm: f64,
    /// What is remembered between runs.
    pub settings: Settings,
    hole_map: HoleMapView,
    events: EventLog,
    /// The replay's events while the window replays (the live ones stay in
    /// `events`), and the replay run they are of.
    replay_events: EventLog,
    replay_generation: Option<u64>,
    plot: ErrorPlot,
    import: LayoutImport,
    wizard: Wizard,
    settings_panel: SettingsPanel,
    /// The station the window runs (a copy for the settings page).
    config: Option<StationConfig>,
    /// Recent UI frame times, ms (the app's own frame timer).
    frame_ms: VecDeque<f64>,
    /// Log the frame time every this often, and when it was last logged.
    frame_log: Option<(std::time::Duration, Instant)>,
    /// The plant link beside the engine, when one is configured.
    plant: Option<crate::plant::PlantLink>,
    /// The themes are installed and the window fitted to the screen.
    styled: bool,
    window: WindowFit,
}

impl YlgsApp {
    /// An app without a running station.
    pub fn new(info: StationInfo) -> Self {
        let (commands, _nowhere) = crossbeam_channel::unbounded();
        Self {
            info,
            engine: None,
            commands,
            problem: None,
            live: LiveView::default(),
            aim_depth_mm: 1200.0,
            settings: Settings::default(),
            hole_map: HoleMapView::default(),
            events: EventLog::default(),
            replay_events: EventLog::default(),
            replay_generation: None,
            plot: ErrorPlot::new(super::error_plot::default_store()),
            import: LayoutImport::default(),
            wizard: Wizard::default(),
            settings_panel: SettingsPanel::default(),
            config: None,
            frame_ms: VecDeque::new(),
            frame_log: None,
            plant: None,
            styled: false,
            window: WindowFit::default(),
        }
    }

    /// An app showing a running engine.
    pub fn with_engine(info: StationInfo, engine: EngineHandle, aim_depth_mm: f64) -> Self {
        Self {
            commands: engine.sender(),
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

    /// Starts from saved settings; the error plot shows their result file,
    /// or else the last evaluation the window ran.
    pub fn with_settings(mut self, settings: Settings) -> Self {
        let kept = self.plot.store.as_ref().map(|p| p.display().to_string());
        self.plot.path = match kept {
            Some(k) if !std::path::Path::new(&settings.eval_json).is_file() => k,
            _ => settings.eval_json.clone(),
        };
        if std::path::Path::new(&self.plot.path).is_file() {
            self.plot.load();
        }
        self.settings = settings;
        self
    }

    /// Keeps the evaluations the window runs in this file instead of the
    /// user's data directory (tests, the screenshot script).
    pub fn with_eval_store(mut self, path: std::path::PathBuf) -> Self {
        self.plot.store = Some(path);
        self
    }

    /// What "Run evaluation" asks for instead of the quick evaluation
    /// (tests: a smaller one).
    pub fn with_eval_request(mut self, params: engine::EvaluationParams) -> Self {
        self.plot.request = Some(params);
        self
    }

    /// Applies the command line's start options.
    pub fn with_start(mut self, start: &StartOptions) -> Self {
        if let Some(p) = &start.layout {
            self.import.path = p.display().to_string();
            self.settings.tab = Tab::HoleMap;
            if let Some(layout) = self.import.run(&mut self.settings.recent_layouts) {
                self.send(Command::LoadLayout(layout));
            }
            for problem in &self.import.problems {
                self.events.push(problem.clone());
            }
        }
        if let Some(engine) = self.engine.as_mut() {
            match crate::plant::PlantLink::attach(engine, start.plant.clone()) {
                Ok(link) => self.plant = link,
                Err(e) => self.events.push(crate::util::chain(&e)),
            }
        }
        if let Some(tab) = start.page {
            self.settings.tab = tab;
        }
        if let Some(dark) = start.dark {
            self.settings.dark = dark;
        }
        if start.run_eval {
            self.send(Command::RunEvaluation(EvaluationRequest {
                params: super::error_plot::quick_request(),
                run: crate::eval::tables::evaluate,
            }));
            self.plot.running = Some((0, 0));
        }
        if start.run_verify {
            self.settings.tab = Tab::Calibration;
            let c = self.wizard.start_verification();
            self.send(c);
        }
        if let Some(n) = start.guided_views {
            self.settings.tab = Tab::Calibration;
            self.send(Command::Guided(engine::GuidedCommand::Start));
            for _ in 0..n {
                self.send(Command::Guided(engine::GuidedCommand::Take));
            }
            self.send(Command::Guided(engine::GuidedCommand::TakeShaken));
        }
        if let Some(p) = &start.replay {
            self.send(Command::OpenReplay(p.clone()));
            if let Some(n) = start.replay_frame {
                self.send(Command::Replay(engine::ReplayControl::Seek(n)));
            }
        }
        self.frame_log = start
            .frame_log_s
            .filter(|s| *s > 0.0)
            .map(|s| (std::time::Duration::from_secs_f64(s), Instant::now()));
        self
    }

    /// The station configuration the window runs (for the settings page).
    pub fn with_config(mut self, config: StationConfig) -> Self {
        self.config = Some(config);
        self
    }

    /// Stops the plant link and starts the one `config` asks for.
    fn restart_plant(&mut self, config: &StationConfig) {
        self.plant = None;
        let Some(engine) = self.engine.as_mut() else {
            return;
        };
        let started = crate::plant::PlantOptions::from_config(config, "the Settings page", None)
            .and_then(|o| crate::plant::PlantLink::attach(engine, o));
        match started {
            Ok(link) => {
                self.events.push(match &link {
                    Some(_) => "plant link restarted".to_owned(),
                    None => "plant link off".to_owned(),
                });
                self.plant = link;
            }
            Err(e) => self.events.push(crate::util::chain(&e)),
        }
    }

    /// Gives back the engine (tests, shutdown).
    pub fn into_engine(self) -> Option<EngineHandle> {
        self.engine
    }

    /// Median and slowest UI frame time over the recent frames, ms.
    pub fn frame_time_ms(&self) -> Option<(f64, f64)> {
        let mut v: Vec<f64> = self.frame_ms.iter().copied().collect();
        if v.is_empty() {
            return None;
        }
        v.sort_by(f64::total_cmp);
        Some((v[v.len() / 2], v[v.len() - 1]))
    }

    fn send(&self, c: Command) {
        if self.commands.send(c).is_err() {
            tracing::debug!("no engine takes commands: one was dropped");
        }
    }

    /// Draws the whole window into `ui`.
    pub fn show(&mut self, ui: &mut egui::Ui) {
        let started = Instant::now();
        if !self.styled {
            super::theme::install(ui.ctx());
            self.styled = true;
        }
        self.window.fit(ui.ctx());
        self.follow_events();
        self.open_dropped_recording(ui);
        // While a replay runs every page shows it: its snapshots, and the
        // commands the pages send go to the replaying engine.
        let link = self.engine.as_ref().and_then(EngineHandle::replay);
        let snap = match &link {
            Some(l) => l.latest(),
            None => self.engine.as_ref().and_then(EngineHandle::latest),
        };
        let commands = link
            .as_ref()
            .map_or_else(|| self.commands.clone(), |l| l.sender());
        let ctx = ViewerContext {
            snapshot: snap.as_deref(),
            commands: &commands,
        };
        self.shortcuts(ui, &ctx);
        self.title_bar(ui, &ctx);
        if let Some(r) = snap.as_ref().and_then(|s| s.session.replay.as_ref()) {
            let live = self.commands.clone();
            egui::Panel::top("replay_bar").show(ui, |ui| {
                super::replay_bar::show(ui, r, &|c| {
                    if live.send(c).is_err() {
                        tracing::debug!("no engine takes commands: one was dropped");
                    }
                });
            });
            // The replaying engine does not wake the window: it looks again.
            ui.ctx()
                .request_repaint_after(std::time::Duration::from_millis(30));
        }
        ui.ctx().set_theme(if self.settings.dark {
            egui::Theme::Dark
        } else {
            egui::Theme::Light
        });
        if let Some(s) = &snap {
            egui::Panel::bottom("status_bar").show(ui, |ui| {
                super::status_bar::show(ui, s);
            });
            if s.facts.calibration.is_uncalibrated() {
                egui::Panel::top("calibration_banner").show(ui, |ui| {
                    super::status_bar::calibration_banner(ui, s);
                });
            }
            if super::status_bar::needs_verification(s) {
                egui::Panel::top("verification_banner").show(ui, |ui| {
                    super::status_bar::verification_banner(ui, s);
                });
            }
            if let Some(t) = s.tip() {
                self.plot.record(
                    s.clock.as_secs_f64(),
                    crate::geometry::metrics::sigma_radius(&t.covariance),
                );
            }
        }
        let width = ui.available_width();
        egui::Panel::right("side")
            .default_size((width * 0.36).clamp(320.0, 560.0))
            .show(ui, |ui| {
                ui.horizontal_wrapped(|ui| {
                    for (k, tab) in Tab::ALL.into_iter().enumerate() {
                        ui.selectable_value(&mut self.settings.tab, tab, tab.title())
                            .on_hover_text(format!("F{}", k + 1));
                    }
                    if self.plant.is_some() {
                        ui.selectable_value(&mut self.settings.tab, Tab::Plant, "Plant");
                    }
                });
                ui.separator();
                self.side_page(ui, &ctx);
            });
        egui::CentralPanel::default().show(ui, |ui| self.central(ui, &ctx));
        self.time_frame(started, snap.as_deref());
    }

    /// The engine's events: the log, the wizard and the error plot follow
    /// them; a replay's go to the replay's log (started over with its run).
    fn follow_events(&mut self) {
        let Some(e) = &self.engine else { return };
        match e.replay() {
            Some(link) => {
                if self.replay_generation != Some(link.generation) {
                    self.replay_generation = Some(link.generation);
                    self.replay_events.clear();
                }
                for ev in link.events().try_iter() {
                    self.replay_events.log(&ev);
                }
            }
            None => self.replay_generation = None,
        }
        for ev in e.events().try_iter() {
            self.events.log(&ev);
            self.wizard.on_event(&ev);
            self.plot.on_event(&ev);
            if matches!(ev, engine::Event::EvaluationFinished { .. }) {
                self.settings.eval_json.clone_from(&self.plot.path);
            }
        }
    }

    /// The pages (F1–F7), the schemes (1–4, when no text field has the
    /// keyboard) and Acknowledge (F8).
    fn shortcuts(&mut self, ui: &egui::Ui, ctx: &ViewerContext<'_>) {
        let typing = ui.ctx().egui_wants_keyboard_input();
        let (tab, scheme, ack) = ui.input_mut(|i| {
            let none = egui::Modifiers::NONE;
            let tab = Tab::ALL
                .into_iter()
                .zip(PAGE_KEYS)
                .find(|(_, k)| i.consume_key(none, *k))
                .map(|(t, _)| t);
            let scheme = (!typing)
                .then(|| {
                    super::scheme_selector::CHOICES
                        .into_iter()
                        .zip(SCHEME_KEYS)
                        .find(|(_, k)| i.consume_key(none, *k))
                        .map(|((s, _), _)| s)
                })
                .flatten();
            (tab, scheme, i.consume_key(none, egui::Key::F8))
        });
        if let Some(t) = tab {
            self.settings.tab = t;
        }
        if let Some(s) = scheme
            && ctx.snapshot.is_some_and(|snap| snap.facts.scheme != s)
        {
            ctx.send(Command::SelectScheme(s));
        }
        if ack {
            ctx.send(Command::AcknowledgeAlarms);
        }
    }

    fn title_bar(&mut self, ui: &mut egui::Ui, ctx: &ViewerContext<'_>) {
        egui::Panel::top("title_bar").show(ui, |ui| {
            ui.horizontal_wrapped(|ui| {
                ui.heading("YLGS");
                ui.label("torch-tip localization station");
                ui.separator();
                self.file_menu(ui);
                if let Some(s) = ctx.snapshot
                    && let Some(pick) = super::scheme_selector::show(ui, s.facts.scheme)
                {
                    ctx.send(Command::SelectScheme(pick));
                }
                ui.separator();
                ui.menu_button("Overlays", |ui| self.settings.overlays.menu(ui));
                if ui
                    .selectable_label(self.settings.dark, "Dark")
                    .on_hover_text("dark or light theme (light: for a bright shop)")
                    .clicked()
                {
                    self.settings.dark = !self.settings.dark;
                }
                ui.menu_button("Keys", keys_help)
                    .response
                    .on_hover_text("keyboard shortcuts");
                if let Some((median, worst)) = self.frame_time_ms() {
                    ui.label(format!("UI {median:.1} ms (worst {worst:.1})"));
                }
            });
        });
    }

    /// File ▸ Open recording… (a dialog) and Leave replay.
    fn file_menu(&mut self, ui: &mut egui::Ui) {
        let replaying = self.replay_generation.is_some();
        ui.menu_button("File", |ui| {
            if ui
                .button("Open recording…")
                .on_hover_text("replay an .mcap recording or weld clip (or drop it on the window)")
                .clicked()
            {
                ui.close();
                if let Some(p) = rfd::FileDialog::new()
                    .add_filter("MCAP recording", &["mcap"])
                    .pick_file()
                {
                    self.send(Command::OpenReplay(p));
                }
            }
            if ui
                .add_enabled(replaying, egui::Button::new("Leave replay"))
                .clicked()
            {
                ui.close();
                self.send(Command::LeaveReplay);
            }
        });
    }

    /// An `.mcap` file dropped on the window is replayed.
    fn open_dropped_recording(&mut self, ui: &egui::Ui) {
        let dropped: Vec<std::path::PathBuf> = ui.input(|i| {
            i.raw
                .dropped_files
                .iter()
                .map(|f| f.path().to_path_buf())
                .filter(|p| super::layout_import::is_recording(p))
                .collect()
        });
        if let Some(p) = dropped.into_iter().next() {
            self.send(Command::OpenReplay(p));
        }
    }

    /// The live picture above the operator view and the alarm strip.
    fn central(&mut self, ui: &mut egui::Ui, ctx: &ViewerContext<'_>) {
        egui::Panel::bottom("operator")
            .resizable(false)
            .show(ui, |ui| {
                ui.add_space(2.0);
                super::alarm_strip::show(ui, ctx);
                ui.add_space(2.0);
                super::operator_view::show(ui, ctx);
            });
        match (ctx.snapshot, &self.problem) {
            (Some(s), _) if s.camera.frame.is_none() => {
                let why = s
                    .device(engine::DeviceRole::Camera)
                    .and_then(|d| d.state.reason())
                    .map_or("none has come yet".to_owned(), str::to_owned);
                ui.label(
                    egui::RichText::new(format!("No camera picture: {why}"))
                        .size(20.0)
                        .color(super::theme::warn(ui)),
                );
            }
            (Some(s), _) => {
                if let Some(px) = self.live.show(ui, s, &self.settings.overlays) {
                    ctx.send(Command::AimAtPixel {
                        pixel: px,
                        depth_mm: self.aim_depth_mm,
                    });
                }
            }
            (None, Some(p)) => {
                ui.colored_label(
                    super::theme::bad(ui),
                    format!("The station could not start: {p}"),
                );
            }
            (None, None) if self.engine.is_some() => {
                ui.label("Waiting for the first camera frame…");
            }
            (None, None) => {
                ui.label("No station is running: there is no camera picture to show.");
            }
        }
    }

    /// Keeps the UI frame time, and logs it when asked.
    fn time_frame(&mut self, started: Instant, snap: Option<&engine::Snapshot>) {
        self.frame_ms
            .push_back(started.elapsed().as_secs_f64() * 1000.0);
        while self.frame_ms.len() > TIMER_FRAMES {
            self.frame_ms.pop_front();
        }
        if let Some((every, last)) = &mut self.frame_log
            && last.elapsed() >= *every
        {
            *last = Instant::now();
            if let Some((median, worst)) = self.frame_time_ms() {
                let holes = snap.map_or(0, engine::Snapshot::total_holes);
                tracing::info!(
                    "UI frame time: median {median:.2} ms, worst {worst:.2} ms over the last {} frames ({holes} holes, tab {:?})",
                    self.frame_ms.len(),
                    self.settings.tab
                );
            }
        }
    }

    /// The page of the tab in force, with the same context for each.
    fn side_page(&mut self, ui: &mut egui::Ui, ctx: &ViewerContext<'_>) {
        match self.settings.tab {
            Tab::HoleMap => self.hole_map.page(ui, ctx),
            Tab::Events if self.replay_generation.is_some() => self.replay_events.show(ui, ctx),
            Tab::Events => self.events.show(ui, ctx),
            Tab::ErrorPlot => {
                self.plot.show(ui, ctx);
                self.settings.eval_json.clone_from(&self.plot.path);
            }
            Tab::Layout => {
                if let Some(line) = self.import.show(ui, ctx, &mut self.settings.recent_layouts) {
                    self.events.push(line);
                }
            }
            Tab::Calibration => self.wizard.show(ui, ctx),
            Tab::Settings => {
                if let Some(SettingsAction::Apply(c)) =
                    self.settings_panel.show(ui, ctx, self.config.as_ref())
                {
                    // The engine reopens the station; this is the copy shown.
                    let plant_changed = self
                        .config
                        .as_ref()
                        .is_none_or(|old| (&old.plc, &old.plant) != (&c.plc, &c.plant));
                    if plant_changed {
                        self.restart_plant(&c);
                    }
                    self.config = Some(*c);
                }
            }
            Tab::Plant => match &self.plant {
                Some(link) => super::plant_page::show(ui, &link.report()),
                None => {
                    ui.label("No plant link: start with --modbus or --mqtt, or set [plc] / [plant] in the station file.");
                }
            },
            Tab::Devices => super::device_panel::show(ui, ctx, &self.info),
        }
    }
}

/// The keys of the pages, in [`Tab::ALL`] order.
const PAGE_KEYS: [egui::Key; 7] = [
    egui::Key::F1,
    egui::Key::F2,
    egui::Key::F3,
    egui::Key::F4,
    egui::Key::F5,
    egui::Key::F6,
    egui::Key::F7,
];

/// The keys of the schemes, in the selector's order.
const SCHEME_KEYS: [egui::Key; 4] = [
    egui::Key::Num1,
    egui::Key::Num2,
    egui::Key::Num3,
    egui::Key::Num4,
];

/// The keyboard shortcuts, listed.
fn keys_help(ui: &mut egui::Ui) {
    egui::Grid::new("keys")
        .num_columns(2)
        .striped(true)
        .show(ui, |ui| {
            for (tab, key) in Tab::ALL.into_iter().zip(PAGE_KEYS) {
                ui.monospace(key.name());
                ui.label(format!("{} page", tab.title()));
                ui.end_row();
            }
            for ((_, name), key) in super::scheme_selector::CHOICES.into_iter().zip(SCHEME_KEYS) {
                ui.monospace(key.symbol_or_name());
                ui.label(format!(
                    "scheme {name} (when no text field is being edited)"
                ));
                ui.end_row();
            }
            ui.monospace("F8");
            ui.label("acknowledge every alarm");
            ui.end_row();
        });
}

/// Fits the window to the screen once its size is known: a window manager
/// maximizes it (asked at start); without one (a kiosk, Xvfb) it is sized
/// to the monitor, so that no fixed size overflows a small display.
#[derive(Debug, Default)]
struct WindowFit {
    started: Option<Instant>,
    done: bool,
}

/// Time given to a window manager to maximize the window.
const MAXIMIZE_WAIT: std::time::Duration = std::time::Duration::from_millis(600);
/// Without a monitor size by then (tests, headless), there is nothing to fit.
const MONITOR_WAIT: std::time::Duration = std::time::Duration::from_secs(5);

impl WindowFit {
    fn fit(&mut self, ctx: &egui::Context) {
        if self.done {
            return;
        }
        let waited = self.started.get_or_insert_with(Instant::now).elapsed();
        self.done = waited > MONITOR_WAIT;
        let (monitor, maximized, inner) = ctx.input(|i| {
            let v = i.viewport();
            (v.monitor_size, v.maximized, v.inner_rect)
        });
        let Some(monitor) = monitor.filter(|m| m.x > 0.0 && m.y > 0.0) else {
            return;
        };
        if maximized == Some(true) {
            self.done = true;
            return;
        }
        if waited < MAXIMIZE_WAIT {
            ctx.request_repaint_after(std::time::Duration::from_millis(100));
            return;
        }
        self.done = true;
        let fits =
            inner.is_some_and(|r| r.width() >= monitor.x - 1.0 && r.height() >= monitor.y - 1.0);
        if !fits {
            ctx.send_viewport_cmd(egui::ViewportCommand::OuterPosition(egui::Pos2::ZERO));
            ctx.send_viewport_cmd(egui::ViewportCommand::InnerSize(monitor));
        }
    }
}

impl eframe::App for YlgsApp {
    fn ui(&mut self, ui: &mut egui::Ui, _frame: &mut eframe::Frame) {
        self.show(ui);
    }

    fn save(&mut self, storage: &mut dyn eframe::Storage) {
        eframe::set_value(storage, eframe::APP_KEY, &self.settings);
    }
}

/// Opens the native window titled "YLGS" on the given station and runs
/// until it is closed.
pub fn run_native(
    mut info: StationInfo,
    config: StationConfig,
    start: StartOptions,
) -> anyhow::Result<()> {
    let options = eframe::NativeOptions {
        viewport: egui::ViewportBuilder::default()
            .with_title("YLGS")
            // A size that fits a 1366×768 display; maximized at start
            // (sized to the monitor where no window manager does it).
            .with_inner_size([1280.0, 720.0])
            .with_min_inner_size([900.0, 600.0])
            .with_maximized(true)
            .with_drag_and_drop(true),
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
            let settings: Settings = cc
                .storage
                .and_then(|s| eframe::get_value(s, eframe::APP_KEY))
                .unwrap_or_default();
            let kept = config.clone();
            let app = match engine::launch_recorded(
                config,
                std::path::PathBuf::from("calib"),
                Box::new(move || ctx.request_repaint()),
                start.recorder.clone(),
            ) {
                Ok(e) => YlgsApp::with_engine(info, e, depth),
                Err(e) => YlgsApp::with_problem(info, crate::util::chain(&e)),
            };
            Ok(Box::new(
                app.with_config(kept)
                    .with_settings(settings)
                    .with_start(&start),
            ))
        }),
    )
    .map_err(|e| anyhow::anyhow!("could not open the window: {e}", e = crate::util::Chain(&e)))
}
