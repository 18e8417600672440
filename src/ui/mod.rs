//! The eframe operator application: one panel, wizard or widget per file.

mod app;
mod device_panel;
mod live_view;
mod status;

pub use app::{YlgsApp, run_native};
pub use status::StationInfo;
