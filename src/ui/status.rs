//! What this build and machine provide, probed once at start and shown in
//! the window and by `ylgs info`.

use serde::Serialize;

/// Facts about the running build, each probed for real.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct StationInfo {
    /// This build's version (`CARGO_PKG_VERSION`).
    pub version: String,
    /// OpenCV version string reported by the linked library.
    pub opencv: String,
    /// Where ONNX Runtime was loaded from, or why it is unavailable.
    pub onnx_runtime: String,
    /// The station the window drives; `None` until a station is configured.
    pub station: Option<String>,
    /// The calibrations in force (file or nominal, age, quality).
    pub calibration: Vec<crate::calibration::set::Provenance>,
}

impl StationInfo {
    /// Probes OpenCV and ONNX Runtime.
    pub fn probe() -> Self {
        let opencv = match opencv::core::get_version_string() {
            Ok(v) => format!("OpenCV {v}"),
            Err(e) => format!("OpenCV unavailable: {e}", e = crate::util::Chain(&e)),
        };
        Self {
            version: env!("CARGO_PKG_VERSION").to_owned(),
            opencv,
            onnx_runtime: crate::vision::runtime::status_line(),
            station: None,
            calibration: Vec::new(),
        }
    }

    /// Human-readable lines.
    pub fn lines(&self) -> Vec<String> {
        let mut lines = vec![
            format!("YLGS {}", self.version),
            self.opencv.clone(),
            self.onnx_runtime.clone(),
            match &self.station {
                Some(s) => format!("Station: {s}"),
                None => "Station: none configured".to_owned(),
            },
        ];
        if !self.calibration.is_empty() {
            lines.push("Calibration in force:".to_owned());
            lines.extend(self.calibration.iter().map(|p| format!("  {}", p.line())));
        }
        lines
    }
}
