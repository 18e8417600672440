//! What the calibration commands share: the station and calibration
//! folder arguments, opening the station for a calibration, and the
//! technician at the command line (`ylgs calibrate …`, `ylgs calibrate
//! verify`). A leaf of `cli`, so that the commands do not use each other.

use std::io::BufRead;
use std::path::PathBuf;

use clap::Args;

use crate::calibration::camera;
use crate::calibration::jobs::{SimTechnician, Technician, TechnicianError};
use crate::calibration::range;
use crate::config::StationConfig;
use crate::station::{self, OpenedStation};

/// Where the station and its calibrations are.
#[derive(Debug, Args)]
pub struct StationArgs {
    /// Station file (default: the built-in simulated station).
    #[arg(long)]
    pub(super) station: Option<PathBuf>,
    /// Folder of the calibrations in force; results are saved here.
    #[arg(long, default_value = "calib")]
    pub(super) calib_dir: PathBuf,
}

pub(super) fn config_of(st: &StationArgs) -> anyhow::Result<StationConfig> {
    super::station_config(st.station.as_deref())
}

/// Opens the station for a calibration: a simulated one runs as fast as it
/// can (nothing waits on its clock) with the torch out of view.
pub(super) fn open_station(config: &StationConfig) -> anyhow::Result<OpenedStation> {
    let mut c = config.clone();
    c.sim.realtime = false;
    let opened = station::open(c).map_err(anyhow::Error::msg)?;
    if let Some(ctl) = &opened.control {
        ctl.set_torch_hidden(true);
    }
    Ok(opened)
}

/// Asks the technician to do something and waits for Enter.
fn prompt(what: &str) -> Result<(), TechnicianError> {
    super::progress::suspend(|| {
        eprintln!("{what}, then press Enter (Ctrl-C to cancel).");
        let mut line = String::new();
        std::io::stdin()
            .lock()
            .read_line(&mut line)
            .map_err(TechnicianError::Answer)?;
        Ok(())
    })
}

/// The technician at the command line: the simulator's scenario on a
/// simulated station, otherwise a prompt on stdin for each step.
pub(super) struct CliTechnician {
    sim: Option<SimTechnician>,
    /// Reference pairs from `--pairs`.
    pub(super) pairs: Option<Vec<(f64, f64)>>,
}

impl CliTechnician {
    pub(super) fn new(opened: &OpenedStation, config: &StationConfig) -> Self {
        Self {
            sim: opened.control.clone().map(|control| SimTechnician {
                control,
                config: config.clone(),
            }),
            pairs: None,
        }
    }
}

impl Technician for CliTechnician {
    fn place_plate(&mut self, distance_mm: f64) -> Result<(), TechnicianError> {
        match &mut self.sim {
            Some(s) => s.place_plate(distance_mm),
            None => prompt(&format!(
                "Set the plate square to the camera at about {distance_mm:.0} mm"
            )),
        }
    }

    fn clear_plate(&mut self) -> Result<(), TechnicianError> {
        match &mut self.sim {
            Some(s) => s.clear_plate(),
            None => prompt("Clear the view of the plate (no torch in front of it)"),
        }
    }

    fn hold_tip(
        &mut self,
        hole: &crate::layout::Hole,
        index: usize,
        total: usize,
        attitude: [f64; 3],
    ) -> Result<(), TechnicianError> {
        match &mut self.sim {
            Some(s) => s.hold_tip(hole, index, total, attitude),
            None => prompt(&format!(
                "Pose {}/{total}: rest the nozzle in hole {} and tilt the torch a different way",
                index + 1,
                hole.id
            )),
        }
    }

    fn board_views(
        &mut self,
        n: usize,
        board: &camera::Board,
    ) -> Option<Result<Vec<(PathBuf, opencv::core::Mat)>, TechnicianError>> {
        self.sim.as_mut().and_then(|s| s.board_views(n, board))
    }

    fn range_pairs(&mut self) -> Option<Result<range::RangePairs, TechnicianError>> {
        if let Some(p) = self.pairs.take() {
            return Some(Ok(range::RangePairs {
                pairs: p,
                reference: Some("the pairs file (reference_mm, reading_mm)".into()),
                ..range::RangePairs::default()
            }));
        }
        self.sim.as_mut().and_then(Technician::range_pairs)
    }
}
