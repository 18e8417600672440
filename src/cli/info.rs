//! `ylgs info`: what this build and machine provide, and the calibrations in force.

use std::path::PathBuf;

use clap::Args;

use crate::ui::StationInfo;

/// `ylgs info`.
#[derive(Debug, Args)]
#[command(after_help = "Example:\n  ylgs info --json --calib-dir calib")]
pub struct InfoArgs {
    /// Print `{"version","opencv","onnx_runtime","station","calibration":[{"name","file",
    /// "created","age_s","quality","problem"}]}` instead of text.
    #[arg(long)]
    json: bool,
    /// Station file (default: the built-in simulated station).
    #[arg(long)]
    station: Option<PathBuf>,
    /// Folder of the calibrations in force (default: calib; a folder given
    /// that does not exist is an error).
    #[arg(long)]
    calib_dir: Option<PathBuf>,
}

/// The calibration folder of `ylgs info` when none is given.
const DEFAULT_CALIB_DIR: &str = "calib";

/// Prints the build facts and the calibrations in force.
pub fn run(args: InfoArgs) -> anyhow::Result<()> {
    let config = super::station_config(args.station.as_deref())?;
    let mut info = StationInfo::probe();
    info.station = Some(config.name.clone());
    let dir = args
        .calib_dir
        .clone()
        .unwrap_or_else(|| PathBuf::from(DEFAULT_CALIB_DIR));
    if !dir.is_dir() {
        let what = if dir.exists() {
            "is not a folder"
        } else {
            "does not exist"
        };
        if args.calib_dir.is_some() {
            anyhow::bail!(
                "calibration folder {} {what} (give the folder `ylgs calibrate … --save` wrote into)",
                dir.display()
            );
        }
        eprintln!(
            "warning: calibration folder {} {what}: every calibration below is nominal \
             (`ylgs calibrate … --save` writes it)",
            dir.display()
        );
    }
    let set = crate::calibration::set::CalibrationSet::load(&dir, &config);
    info.calibration = set.provenance;
    if args.json {
        println!("{}", serde_json::to_string_pretty(&info)?);
    } else {
        for line in info.lines() {
            println!("{line}");
        }
    }
    Ok(())
}
