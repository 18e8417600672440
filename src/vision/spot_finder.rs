//! The engine's laser-spot detector: the shipped YOLO model when ONNX
//! Runtime and the model file are present, the classic detector otherwise
//! (and for any frame on which inference fails).

use std::path::{Path, PathBuf};

use super::classic::ClassicDetector;
use super::spot::{Roi, SpotDetection};
use super::yolo::{YoloDetector, YoloParams};
use crate::frame::Image;

pub use crate::config::SpotChoice;

/// The shipped model: `DEFAULT_SPOT_MODEL` under the working directory, else
/// beside the executable's project (`target/<profile>/ylgs` → the root).
pub fn default_model_path() -> Option<PathBuf> {
    let rel = Path::new(super::DEFAULT_SPOT_MODEL);
    if rel.is_file() {
        return Some(rel.to_path_buf());
    }
    let exe = std::env::current_exe().ok()?;
    exe.parent()?
        .ancestors()
        .take(4)
        .map(|d| d.join(rel))
        .find(|p| p.is_file())
}

/// The spot detector asked for cannot be used.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SpotFinderError {
    /// `yolo` was asked for and there is no model.
    #[error("spot detector yolo: {0}")]
    NoModel(String),
    /// `yolo` was asked for and the model does not load.
    #[error("spot detector yolo: {0}")]
    Yolo(String),
}

/// A spot detector for tracking ROIs.
pub enum SpotFinder {
    /// The YOLO model, with the classic detector as a fall-back per inference.
    Yolo {
        /// The loaded model.
        detector: Box<YoloDetector>,
        /// The model file.
        model: PathBuf,
        /// Failed inferences so far (each fell back to classic).
        failures: u64,
        /// The fall-back detector.
        classic: ClassicDetector,
    },
    /// The classic detector only.
    Classic {
        /// The detector.
        detector: ClassicDetector,
        /// Why YOLO is not in use (`None`: classic was asked for).
        reason: Option<String>,
    },
}

impl std::fmt::Debug for SpotFinder {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.describe())
    }
}

impl SpotFinder {
    /// The detector for `choice`; `model` overrides the shipped model.
    /// `Yolo` that cannot load is an error; `Auto` falls back to classic
    /// and says why.
    pub fn new(choice: SpotChoice, model: Option<&Path>) -> Result<Self, SpotFinderError> {
        if choice == SpotChoice::Classic {
            return Ok(Self::classic(None));
        }
        let path = match model.map(Path::to_path_buf).or_else(default_model_path) {
            Some(p) => p,
            None => {
                let why = format!("no trained model at {}", super::DEFAULT_SPOT_MODEL);
                return match choice {
                    SpotChoice::Yolo => Err(SpotFinderError::NoModel(why)),
                    _ => Ok(Self::classic(Some(why))),
                };
            }
        };
        match YoloDetector::load(&path, YoloParams::default()) {
            Ok(d) => Ok(Self::Yolo {
                detector: Box::new(d),
                model: path,
                failures: 0,
                classic: ClassicDetector::default(),
            }),
            Err(e) if choice == SpotChoice::Auto => Ok(Self::classic(Some(crate::util::chain(&e)))),
            Err(e) => Err(SpotFinderError::Yolo(crate::util::chain(&e))),
        }
    }

    /// The classic detector.
    pub fn classic(reason: Option<String>) -> Self {
        Self::Classic {
            detector: ClassicDetector::default(),
            reason,
        }
    }

    /// One line for the status bar and logs: "spot detector: " and [`Self::name`].
    pub fn describe(&self) -> String {
        format!("spot detector: {}", self.name())
    }

    /// The detector ("YOLO (laser-spot.onnx)", "classic (why)"), for a
    /// field already named after the spot detector.
    pub fn name(&self) -> String {
        match self {
            Self::Yolo { model, .. } => format!(
                "YOLO ({})",
                model.file_name().map_or_else(
                    || model.display().to_string(),
                    |n| n.to_string_lossy().into_owned()
                )
            ),
            Self::Classic { reason: None, .. } => "classic".to_owned(),
            Self::Classic {
                reason: Some(r), ..
            } => format!("classic ({r})"),
        }
    }

    /// Whether the YOLO model is in use.
    pub fn is_yolo(&self) -> bool {
        matches!(self, Self::Yolo { .. })
    }

    /// The ROI side the detector works best with: YOLO's input size (the
    /// model sees the image at native resolution), else `default`.
    pub fn roi_side(&self, default: u32) -> u32 {
        match self {
            Self::Yolo { detector, .. } => detector.input_hw.0.max(detector.input_hw.1) as u32,
            Self::Classic { .. } => default,
        }
    }

    /// Spots inside `roi`, best first.
    pub fn detect_roi(&mut self, img: &Image, roi: Roi) -> Vec<SpotDetection> {
        let mut dets = match self {
            Self::Yolo {
                detector,
                failures,
                classic,
                ..
            } => match detector.detect_roi(img, roi) {
                Ok(d) => d,
                Err(e) => {
                    *failures += 1;
                    if *failures == 1 {
                        tracing::warn!(
                            "YOLO spot detection failed ({e}); classic used instead",
                            e = crate::util::Chain(&e)
                        );
                    }
                    classic.detect_roi(img, roi)
                }
            },
            Self::Classic { detector, .. } => detector.detect_roi(img, roi),
        };
        dets.sort_by(|a, b| b.score.total_cmp(&a.score));
        dets
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn classic_when_asked_and_a_clear_error_for_a_missing_model() {
        let c = SpotFinder::new(SpotChoice::Classic, None).unwrap();
        assert!(!c.is_yolo());
        assert_eq!(c.describe(), "spot detector: classic");
        let missing = Path::new("/nonexistent/spot.onnx");
        let err = SpotFinder::new(SpotChoice::Yolo, Some(missing)).unwrap_err();
        assert!(err.to_string().contains("/nonexistent/spot.onnx"), "{err}");
        let auto = SpotFinder::new(SpotChoice::Auto, Some(missing)).unwrap();
        assert!(!auto.is_yolo());
        assert!(
            auto.describe().starts_with("spot detector: classic ("),
            "{}",
            auto.describe()
        );
    }
}
