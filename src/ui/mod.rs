//! The eframe operator application: one panel, wizard or widget per file.

pub mod alarm_strip;
mod app;
pub mod context;
mod device_panel;
pub mod error_plot;
mod event_log;
mod guided_page;
pub mod hole_map;
mod job_progress;
pub mod layout_import;
mod live_view;
pub mod operator_view;
pub mod overlays;
mod plant_page;
mod replay_bar;
mod scheme_selector;
mod settings_panel;
mod status;
pub mod status_bar;
pub mod theme;
mod verify_page;
mod wizard;

pub use app::{Settings, StartOptions, Tab, YlgsApp, run_native};
pub use context::ViewerContext;
pub use status::StationInfo;
