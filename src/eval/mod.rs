//! Experiments and benchmarks: per-stage timings (`ylgs bench`).

pub mod bench;
pub mod scaling;
pub mod tables;
pub mod timing;

use std::path::PathBuf;

/// An evaluation or a benchmark could not run.
#[derive(Debug, thiserror::Error)]
pub enum EvalError {
    /// The station could not be opened.
    #[error(transparent)]
    Station(#[from] crate::station::StationError),
    /// The simulator refused a scenario step.
    #[error(transparent)]
    Sim(#[from] crate::sim::SimError),
    /// The pipeline could not be set up.
    #[error(transparent)]
    Pipeline(#[from] crate::engine::pipeline::PipelineError),
    /// A device call failed.
    #[error(transparent)]
    Device(#[from] crate::devices::DeviceError),
    /// A device call of the pipeline failed.
    #[error(transparent)]
    Role(#[from] crate::engine::health::RoleError),
    /// A recording could not be written (the `record_ms` bench).
    #[error(transparent)]
    Record(#[from] crate::record::RecordError),
    /// The engine could not start.
    #[error(transparent)]
    Engine(#[from] crate::engine::EngineError),
    /// It needs the simulated station (it compares with its truth).
    #[error("{0} needs the simulated station (it compares with its truth)")]
    NotSimulated(&'static str),
    /// The simulated scene is not as the stage needs it.
    #[error("simulated scene: {0}")]
    Scene(&'static str),
    /// A file could not be written or read.
    #[error("{}", .path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// What the OS said.
        source: std::io::Error,
    },
    /// A layout file could not be written or read back.
    #[error("{}: {reason}", .path.display())]
    Layout {
        /// The file.
        path: PathBuf,
        /// Why.
        reason: String,
    },
    /// The Python onnxruntime peer failed.
    #[error("python peer {}: {reason}", .python.display())]
    Peer {
        /// The interpreter.
        python: PathBuf,
        /// Why.
        reason: String,
    },
    /// A galvo code could not be computed for the scene.
    #[error("galvo")]
    Geometry(#[from] crate::geometry::GeometryError),
}
