//! Pure math of the station: camera model, range fusion, galvo beam model and
//! dynamics, torch frames and rigid fits, planes and error metrics.
//!
//! Everything here takes values and returns values: no I/O, no devices, no
//! OpenCV handles. Lengths are millimetres, angles radians, frames are named
//! in identifiers (`cam_from_galvo`, `point_in_cam`).

pub mod camera;
pub mod dynamics;
pub mod fusion;
pub mod galvo;
pub mod metrics;
pub mod plane;
pub mod torch;

pub use camera::CameraModel;
pub use fusion::{Fused, fuse_exact, fuse_information, fuse_paper};
pub use galvo::{BeamRay, GalvoCodeMap, GalvoCodes, GalvoGeometry, GalvoModel, MirrorAngles};
pub use metrics::ErrorStats;
pub use plane::Plane;
pub use torch::{RigidFit, TorchFrame};

/// Why a geometric computation could not produce a meaningful result.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum GeometryError {
    /// An input held NaN or infinity.
    #[error("{what} is not a finite number")]
    NonFinite { what: &'static str },
    /// Fewer inputs than the computation needs.
    #[error("{what} needs at least {needed} points, got {got}")]
    TooFewPoints {
        what: &'static str,
        needed: usize,
        got: usize,
    },
    /// The configuration does not determine the answer (collinear points, …).
    #[error("degenerate input: {0}")]
    Degenerate(&'static str),
    /// A ray does not meet the surface it was intersected with.
    #[error("no intersection: {0}")]
    NoIntersection(&'static str),
    /// A point lies behind the camera or outside the model's valid domain.
    #[error("out of domain: {0}")]
    OutOfDomain(&'static str),
    /// An iterative solver did not reach its tolerance.
    #[error("{what} did not converge after {iterations} iterations")]
    NotConverged {
        what: &'static str,
        iterations: usize,
    },
}

/// Result alias for geometry computations.
pub type Result<T> = std::result::Result<T, GeometryError>;

/// Returns `Err(NonFinite)` unless every value is finite.
pub(crate) fn ensure_finite(what: &'static str, values: &[f64]) -> Result<()> {
    if values.iter().all(|v| v.is_finite()) {
        Ok(())
    } else {
        Err(GeometryError::NonFinite { what })
    }
}
