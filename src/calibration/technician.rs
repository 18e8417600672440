//! The person (or the simulator's scenario) a calibration job asks to move
//! the plate and the torch: the `Technician` trait and why a step of theirs
//! did not happen (`TechnicianError`).

use std::path::PathBuf;

use opencv::core::Mat;

use super::board::{Board, CameraCalError};
use super::range::SimPairsError;
use crate::layout::Hole;

/// Why a step the technician was asked for did not happen.
#[derive(Debug, thiserror::Error)]
pub enum TechnicianError {
    /// The technician cancelled the job (the wizard's Cancel or Stop, or
    /// the window closed).
    #[error("cancelled by the technician; nothing was changed")]
    Cancelled,
    /// The answer to a prompt on the terminal could not be read.
    #[error("cannot read the answer")]
    Answer(#[source] std::io::Error),
    /// The simulator refused to move the plate or the torch.
    #[error(transparent)]
    Sim(#[from] crate::sim::SimError),
    /// The simulated chessboard views could not be rendered.
    #[error(transparent)]
    Views(#[from] CameraCalError),
    /// The simulated reference pairs could not be measured.
    #[error(transparent)]
    Pairs(#[from] SimPairsError),
}

/// Who does what the procedures cannot: moving the plate and the torch.
/// Each call returns when the step is done, or `Err` to stop the job.
pub trait Technician {
    /// Set the plate square to the camera at about `distance_mm`.
    fn place_plate(&mut self, distance_mm: f64) -> Result<(), TechnicianError>;
    /// Clear the view of the plate (no torch in front of it).
    fn clear_plate(&mut self) -> Result<(), TechnicianError>;
    /// Rest the nozzle in `hole` for pose `index` of `total`, tilted by
    /// `attitude` (roll, pitch, yaw, rad; a person tilts it "a different way").
    fn hold_tip(
        &mut self,
        hole: &Hole,
        index: usize,
        total: usize,
        attitude: [f64; 3],
    ) -> Result<(), TechnicianError>;
    /// Reference distances with readings for the rangefinder fit (mm, mm),
    /// and the shot σ measured beside them, when the technician has them
    /// (the simulator does); `None`: measure them.
    fn range_pairs(&mut self) -> Option<Result<super::range::RangePairs, TechnicianError>>;
    /// Chessboard views the technician supplies (the simulator renders
    /// them); `None`: capture them from the live camera.
    fn board_views(
        &mut self,
        n: usize,
        board: &Board,
    ) -> Option<Result<Vec<(PathBuf, Mat)>, TechnicianError>>;
    /// Between live captures: a chance to stop (`Err`).
    fn keep_going(&mut self) -> Result<(), TechnicianError> {
        Ok(())
    }
}
