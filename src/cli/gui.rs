//! `ylgs gui` (and plain `ylgs`): the operator window.

use std::path::{Path, PathBuf};

use clap::Args;

use crate::ui::{self, StationInfo};

/// `ylgs gui`.
#[derive(Debug, Default, Args)]
pub struct GuiArgs {
    /// Station file (default: the built-in simulated station).
    #[arg(long)]
    station: Option<PathBuf>,
    /// Import this layout CSV at start (as the Layout page would).
    #[arg(long)]
    layout: Option<PathBuf>,
    /// Log the UI frame time (median and worst) every this many seconds.
    #[arg(long)]
    frame_log_s: Option<f64>,
}

/// Opens the window on the station.
pub fn run(args: GuiArgs) -> anyhow::Result<()> {
    let config = super::station_config(args.station.as_deref())?;
    let mut info = StationInfo::probe();
    info.calibration =
        crate::calibration::set::CalibrationSet::load(Path::new("calib"), &config).provenance;
    ui::run_native(
        info,
        config,
        ui::StartOptions {
            layout: args.layout,
            frame_log_s: args.frame_log_s,
        },
    )
}
