//! Torch tool (nozzle) calibration: the paper's method (three fiducials and
//! a measured tip D give `G = (u, v, w)`) and pivot calibration (the torch
//! turned about its fixed tip), with the file they are saved in.

use nalgebra::{Isometry3, Point3};
use serde::{Deserialize, Serialize};

use crate::geometry::GeometryError;
use crate::geometry::torch::{PivotFit, TorchFrame, pivot_calibration};

/// The tool calibration file (`calib/tool.toml`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ToolCalibration {
    pub schema_version: u32,
    /// Tip in the torch frame, mm.
    pub tip_in_torch_mm: [f64; 3],
    /// "paper" or "pivot".
    pub method: String,
    /// RMS of the fit (pivot) or 0 for the direct method, mm.
    pub rms_mm: f64,
    pub samples: usize,
}

/// The paper's method: fiducials A, B, C and a measured tip D (one pose).
pub fn paper_method(
    a: &Point3<f64>,
    b: &Point3<f64>,
    c: &Point3<f64>,
    tip: &Point3<f64>,
) -> Result<ToolCalibration, GeometryError> {
    let g = TorchFrame::from_fiducials(a, b, c)?.nozzle_offset(tip);
    Ok(ToolCalibration {
        schema_version: super::files::SCHEMA_VERSION,
        tip_in_torch_mm: [g.x, g.y, g.z],
        method: "paper".into(),
        rms_mm: 0.0,
        samples: 1,
    })
}

/// Pivot calibration from torch poses turned about the fixed tip.
pub fn pivot(poses: &[Isometry3<f64>]) -> Result<(ToolCalibration, PivotFit), GeometryError> {
    let fit = pivot_calibration(poses)?;
    let t = fit.tip_in_torch;
    Ok((
        ToolCalibration {
            schema_version: super::files::SCHEMA_VERSION,
            tip_in_torch_mm: [t.x, t.y, t.z],
            method: "pivot".into(),
            rms_mm: fit.rms_mm,
            samples: poses.len(),
        },
        fit,
    ))
}
