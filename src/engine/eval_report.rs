//! The evaluation's report as it travels from the evaluation (`eval`,
//! above the engine) through the engine's events to the window: typed,
//! and serialized by serde as `ylgs eval --json` prints it. The
//! evaluation itself fills it; these are its types only.

use std::collections::BTreeMap;

use serde::Serialize;

use crate::geometry::metrics::Consistency;

/// Which estimate of a trial is compared with the truth.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, clap::ValueEnum)]
#[serde(rename_all = "snake_case")]
pub enum Protocol {
    /// The filtered estimate at the end of the hold (what the station shows).
    #[default]
    Filtered,
    /// One reading per trial, as the paper takes it: each scheme's first
    /// complete measurement after the hold starts, unfiltered.
    Paper,
}

impl Protocol {
    /// Its name on the command line and in the report.
    pub fn name(self) -> &'static str {
        match self {
            Protocol::Filtered => "filtered",
            Protocol::Paper => "paper",
        }
    }
}

/// One trial's outcome for one scheme.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Trial {
    /// The scheme's name (`color`, `aruco`, `ylgs`, …).
    pub scheme: &'static str,
    /// The scene condition's name.
    pub condition: &'static str,
    /// Plate distance of the trial's group, m.
    pub distance_m: f64,
    /// Where the torch was held: `left`, `centre` or `right`.
    pub position: &'static str,
    /// Repetition number, from 0.
    pub rep: usize,
    /// The true nozzle tip in the camera frame (`tip_in_cam`), mm.
    pub truth_mm: [f64; 3],
    /// `None` when the scheme produced no estimate.
    pub estimate_mm: Option<[f64; 3]>,
    /// The estimate's covariance as the engine reported it, camera frame,
    /// mm² (row-major), with the estimate.
    pub covariance_mm2: Option<[[f64; 3]; 3]>,
    /// The torch's attitude, estimated against true, with the estimate.
    pub attitude: Option<AttitudeTrial>,
}

/// One trial's torch attitude: the estimate's nozzle axis on the
/// calibrated plate against the true axis on the true plate.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct AttitudeTrial {
    /// The true work angle, degrees.
    pub work_angle_truth_deg: f64,
    /// The estimate's work angle, degrees.
    pub work_angle_deg: f64,
    /// Its σ as the engine states it, degrees.
    pub work_angle_sigma_deg: f64,
    /// The angle between the estimated and the true nozzle axis, degrees.
    pub axis_error_deg: f64,
    /// The axis's normalized error squared over the two directions a unit
    /// vector can move in (ideal mean 2).
    pub axis_nees: Option<f64>,
}

/// One distance group of one scheme.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Group {
    /// Plate distance of the group, m.
    pub distance_m: f64,
    /// The paper's RMSE over the three axes, mm.
    pub rmse_mm: f64,
    /// The paper's MAE over the three axes, mm.
    pub mae_mm: f64,
    /// Largest 3D Euclidean error, mm.
    pub max_mm: f64,
    /// Mean 3D Euclidean error, mm.
    pub mean_euclidean_mm: f64,
    /// Trials with an estimate.
    pub n: usize,
    /// Trials without an estimate.
    pub failures: usize,
}

/// One scheme's table.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct SchemeTable {
    /// Per distance group, nearest first.
    pub groups: Vec<Group>,
    /// RMSE averaged over the distance groups, mm.
    pub avg_rmse_mm: f64,
    /// MAE averaged over the distance groups, mm.
    pub avg_mae_mm: f64,
    /// Mean Euclidean error averaged over the distance groups, mm.
    pub avg_euclidean_mm: f64,
    /// The 3D RMS error (√(mean |e|²), √3 × the per-axis RMSE) averaged
    /// over the distance groups, mm.
    pub avg_rms_3d_mm: f64,
    /// Per condition, over all its distance groups.
    pub by_condition: BTreeMap<&'static str, ConditionSummary>,
    /// Whether the covariances the scheme reported describe its errors:
    /// `within_1sigma`, `within_2sigma`, `within_3sigma` (0.20, 0.74, 0.97
    /// for a consistent 3D Gaussian) and `nees_mean` (ideal 3), over every
    /// trial with an estimate.
    #[serde(flatten)]
    pub consistency: Option<Consistency>,
    /// RMS of the work angle's error over the trials, degrees (the
    /// estimate on the calibrated plate against the truth).
    pub work_angle_rmse_deg: Option<f64>,
    /// RMS of the angle between the estimated and the true nozzle axis,
    /// degrees.
    pub axis_rms_error_deg: Option<f64>,
    /// Mean NEES of the nozzle axis over its two directions (ideal 2).
    pub axis_nees_mean: Option<f64>,
    /// Mean squared work-angle error over its stated variance (ideal 1).
    pub work_angle_nees_mean: Option<f64>,
}

/// One scheme under one condition, all distance groups pooled.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ConditionSummary {
    /// The paper's RMSE over the three axes, mm.
    pub rmse_mm: f64,
    /// The paper's MAE over the three axes, mm.
    pub mae_mm: f64,
    /// Largest 3D Euclidean error, mm.
    pub max_mm: f64,
    /// Trials with an estimate.
    pub n: usize,
    /// Trials without an estimate.
    pub failures: usize,
}

/// The plate calibration in force against the simulator's true plate: its
/// error beside the σ it states, parameter by parameter.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct PlateCheck {
    /// Calibrated minus true translation, camera frame, mm.
    pub translation_error_mm: [f64; 3],
    /// The stated σ of the translation, mm.
    pub translation_std_mm: Option<[f64; 3]>,
    /// The calibrated rotation against the true one, about the plate's own
    /// axes (a rotation vector), degrees.
    pub rotation_error_deg: [f64; 3],
    /// The stated σ of the rotation, degrees.
    pub rotation_std_deg: Option<[f64; 3]>,
    /// The mean over the six parameters of (error / σ)²: about 1 over many
    /// stations when the stated σ is honest (one station is one draw).
    pub normalized_error_sq_mean: Option<f64>,
}

/// The whole evaluation.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct EvalReport {
    /// Each scheme's table, by scheme name.
    pub schemes: BTreeMap<&'static str, SchemeTable>,
    /// Every trial (not serialised: the tables summarise them).
    #[serde(skip)]
    pub trials: Vec<Trial>,
    /// Repetitions per condition, distance and position.
    pub reps: usize,
    /// Seed the evaluation ran with.
    pub seed: u64,
    /// The conditions that ran, by name.
    pub conditions: Vec<&'static str>,
    /// Frames the torch was held still for in each trial.
    pub hold_frames: usize,
    /// Which reading of each trial was compared with the truth.
    pub protocol: Protocol,
    /// How the torch moved while held: `rest`, `hand` or `off`.
    pub hold: crate::config::Hold,
    /// Whether each effect of the simulator's realism was on.
    pub realism: crate::config::RealismConfig,
    /// The noise figures the engine used and where each came from.
    pub noise: Vec<String>,
    /// The closed loop's spot detector (YOLO and its model, or the classic
    /// fall-back with the reason).
    pub spot_detector: String,
    /// How the laser loop served the held torch: the fix latency from rest
    /// to the first complete cycle, the time per fix, the fresh share.
    pub loop_stats: super::stats::LoopSummary,
    /// The plate calibration against the true plate (`None`: the truth
    /// has no plate pose).
    pub plate: Option<PlateCheck>,
}

/// Serializes a report through its JSON value (whose keys are sorted), so
/// that an event carries the same JSON as when the report travelled as a
/// `serde_json::Value`.
pub(super) fn as_json_value<R: Serialize, S: serde::Serializer>(
    report: &R,
    serializer: S,
) -> Result<S::Ok, S::Error> {
    use serde::ser::Error;
    serde_json::to_value(report)
        .map_err(S::Error::custom)?
        .serialize(serializer)
}
