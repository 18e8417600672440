//! Pure math of the station: camera model, range fusion, galvo beam model and
//! dynamics, torch frames and rigid fits, planes and error metrics.
//!
//! Everything here takes values and returns values: no I/O, no devices, no
//! OpenCV handles. Lengths are millimetres, angles radians, frames are named
//! in identifiers (`cam_from_galvo`, `point_in_cam`).

pub mod attitude;
pub mod camera;
pub mod dynamics;
pub mod fusion;
pub mod galvo;
pub mod lm;
pub mod metrics;
pub mod pivoting;
pub mod plane;
pub mod pose;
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
    NonFinite {
        /// The input, in words.
        what: &'static str,
    },
    /// Fewer inputs than the computation needs.
    #[error("{what} needs at least {needed} points, got {got}")]
    TooFewPoints {
        /// The computation, in words.
        what: &'static str,
        /// Points it needs.
        needed: usize,
        /// Points it was given.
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
        /// The solver, in words.
        what: &'static str,
        /// Iterations it ran.
        iterations: usize,
    },
}

/// Result alias for geometry computations.
pub type Result<T> = std::result::Result<T, GeometryError>;

/// A pose from a translation (mm) and roll-pitch-yaw about x, y, z
/// (degrees) — the form the station and calibration files write.
pub fn pose_from_mm_deg(
    translation_mm: [f64; 3],
    rotation_deg: [f64; 3],
) -> nalgebra::Isometry3<f64> {
    let [r, p, y] = rotation_deg.map(f64::to_radians);
    nalgebra::Isometry3::from_parts(
        nalgebra::Translation3::from(nalgebra::Vector3::from(translation_mm)),
        nalgebra::UnitQuaternion::from_euler_angles(r, p, y),
    )
}

/// The inverse of [`pose_from_mm_deg`].
pub fn pose_to_mm_deg(pose: &nalgebra::Isometry3<f64>) -> ([f64; 3], [f64; 3]) {
    let t = pose.translation.vector;
    let (r, p, y) = pose.rotation.euler_angles();
    ([t.x, t.y, t.z], [r, p, y].map(f64::to_degrees))
}

/// Returns `Err(NonFinite)` unless every value is finite.
pub(crate) fn ensure_finite(what: &'static str, values: &[f64]) -> Result<()> {
    if values.iter().all(|v| v.is_finite()) {
        Ok(())
    } else {
        Err(GeometryError::NonFinite { what })
    }
}

#[cfg(test)]
mod tests {
    #[test]
    fn file_poses_round_trip() {
        let pose = super::pose_from_mm_deg([85.0, -35.0, 5.0], [0.3, -12.0, 170.0]);
        let (t, r) = super::pose_to_mm_deg(&pose);
        let back = super::pose_from_mm_deg(t, r);
        assert!((back.translation.vector - pose.translation.vector).norm() < 1e-12);
        assert!(back.rotation.angle_to(&pose.rotation) < 1e-12);
        assert!((r[1] + 12.0).abs() < 1e-9);
    }
}
