//! `ylgs calibrate report`: the calibration report of a calibration folder
//! as a PDF, and its content as JSON.

use std::path::PathBuf;

use clap::Args;

use crate::report::calibration::{self, StationEntry};
use crate::util::FileIdentity;

use super::station_setup::StationArgs;

/// `ylgs calibrate report --calib-dir DIR --out FILE.pdf [--json]`.
#[derive(Debug, Args)]
pub struct CalibReportArgs {
    /// The PDF to write (needed unless --json).
    #[arg(long, required_unless_present = "json")]
    pub out: Option<PathBuf>,
    /// Print the report's content as one JSON object (`{"generated",
    /// "station","calibrations":[{"name","status","sha256","params"}],
    /// "camera":{"views","coverage_grid","uncertainty"}}`).
    #[arg(long)]
    pub json: bool,
    #[command(flatten)]
    pub station: StationArgs,
}

/// The station of `--station` (its file), or the built-in simulated one.
fn station_entry(st: &StationArgs) -> anyhow::Result<StationEntry> {
    let config = super::station_setup::config_of(st)?;
    let file = match &st.station {
        Some(p) => FileIdentity::of_file(p).map_err(|e| {
            anyhow::anyhow!(
                "cannot read {}: {e}",
                p.display(),
                e = crate::util::Chain(&e)
            )
        })?,
        None => FileIdentity::of_bytes(
            format!("built-in ({})", crate::config::DEFAULT_STATION),
            crate::config::DEFAULT_SIM_TOML.as_bytes(),
        ),
    };
    Ok(StationEntry {
        name: config.name,
        file,
    })
}

/// Runs `ylgs calibrate report`.
pub fn run(a: &CalibReportArgs) -> anyhow::Result<()> {
    if let Some(out) = &a.out {
        let pdf = out
            .extension()
            .is_some_and(|e| e.eq_ignore_ascii_case("pdf"));
        if !pdf {
            anyhow::bail!(
                "--out: expected a file name ending in .pdf, found {}",
                out.display()
            );
        }
    }
    let station = station_entry(&a.station)?;
    let dir = &a.station.calib_dir;
    let report = match &a.out {
        Some(out) => calibration::write_pdf(dir, station, out)?,
        None => calibration::build(dir, station)?,
    };
    if a.json {
        println!("{}", serde_json::to_string(&report)?);
        return Ok(());
    }
    for e in &report.calibrations {
        let state = match e.status {
            calibration::EntryStatus::Calibrated => "calibrated",
            calibration::EntryStatus::NotCalibrated => "not calibrated",
        };
        println!("{:<6} {state:<14} {}", e.name, e.file);
    }
    if let Some(out) = &a.out {
        println!("wrote {}", out.display());
    }
    Ok(())
}
