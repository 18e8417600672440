//! Why the engine's pipeline cannot be set up: the error the pipeline and
//! the torch model share.

/// The pipeline could not be set up.
#[derive(Debug, thiserror::Error)]
pub enum PipelineError {
    /// The tool calibration's fiducials cannot be fitted to the drawing.
    #[error("the tool calibration's fiducials do not fit the torch drawing: {0}")]
    ToolFit(String),
    /// The tool calibration belongs to another torch.
    #[error(
        "the tool calibration's fiducials are {rms_mm:.1} mm RMS from the torch drawing in the station file: is this the right torch?"
    )]
    WrongTorch {
        /// RMS distance between the calibrated and the drawn fiducials, mm.
        rms_mm: f64,
    },
    /// The ArUco detector could not be made for the torch's dictionary.
    #[error("ArUco detector")]
    Aruco(#[from] crate::vision::aruco::ArucoError),
    /// The spot detector asked for cannot be loaded.
    #[error(transparent)]
    Spot(#[from] crate::vision::spot_finder::SpotFinderError),
}
