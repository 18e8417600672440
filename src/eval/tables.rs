//! `ylgs eval`: the paper's evaluation (§4.4, Tables 3–5) on the simulated
//! station. For each condition, distance group (0.9–1.5 m), position (left,
//! centre, right) and repetition, the torch is held still with its nozzle
//! resting on the tube sheet for one second of frames; every scheme runs on
//! the same rendered frames and its filtered estimate at the end is compared
//! with the truth. The engine never sees the truth; only this module does.

use std::collections::BTreeMap;
use std::time::Duration;

use nalgebra::{Point2, Point3};
use rand::{RngExt, SeedableRng};

use super::EvalError;
use crate::calibration::set::CalibrationSet;
use crate::config::{Condition, StationConfig};
pub use crate::engine::eval_report::{
    AttitudeTrial, ConditionSummary, EvalReport, Group, PlateCheck, Protocol, SchemeTable, Trial,
};
use crate::engine::pipeline::{Estimate, Pipeline, Scheme};
use crate::engine::{EvaluationError, EvaluationParams};
use crate::geometry::metrics::{Consistency, ErrorStats};
use crate::station;

/// What to evaluate.
#[derive(Debug, Clone, PartialEq)]
pub struct EvalParams {
    /// Repetitions per condition, distance and position.
    pub reps: usize,
    /// Seed of the simulator and of the torch poses.
    pub seed: u64,
    /// The scene conditions to run.
    pub conditions: Vec<Condition>,
    /// Plate distances along the optical axis, m (the paper's groups: 0.9–1.5).
    pub distances_m: Vec<f64>,
    /// Frames the torch is held still for.
    pub hold_frames: usize,
    /// Which reading of a trial is compared with the truth.
    pub protocol: Protocol,
    /// How the torch moves while held (`None`: the station file's
    /// `[sim.realism] hold`).
    pub hold: Option<crate::config::Hold>,
}

impl Default for EvalParams {
    fn default() -> Self {
        Self {
            reps: 3,
            seed: 1,
            // The paper's §4.4 compares the schemes "under varying
            // environmental conditions": lab light, flashlight glare, arc
            // glare and fume, pooled per distance group.
            conditions: Condition::ALL.to_vec(),
            distances_m: vec![0.9, 1.0, 1.1, 1.2, 1.3, 1.4, 1.5],
            hold_frames: 30,
            protocol: Protocol::Filtered,
            hold: None,
        }
    }
}

impl AttitudeTrial {
    /// From the estimate's axis and covariance (camera frame) on the
    /// calibrated plate, and the true axis on the true plate.
    fn new(
        estimate: &Estimate,
        cal_cam_from_plate: &nalgebra::Isometry3<f64>,
        true_axis_in_cam: &nalgebra::Vector3<f64>,
        true_cam_from_plate: &nalgebra::Isometry3<f64>,
    ) -> Self {
        use crate::geometry::attitude::{angle_between_deg, axis_nees, work_angle_rad};
        let a = estimate.attitude_on(cal_cam_from_plate);
        let true_in_plate = true_cam_from_plate.inverse().rotation * true_axis_in_cam;
        Self {
            work_angle_truth_deg: work_angle_rad(&true_in_plate).to_degrees(),
            work_angle_deg: a.work_angle_deg.value,
            work_angle_sigma_deg: a.work_angle_deg.sigma,
            axis_error_deg: angle_between_deg(&estimate.axis_in_cam, true_axis_in_cam),
            axis_nees: axis_nees(
                &estimate.axis_in_cam,
                &estimate.axis_covariance,
                true_axis_in_cam,
            ),
        }
    }
}

impl Trial {
    /// The error (estimate − truth, mm) with its covariance (mm²), when the
    /// scheme gave both.
    fn error_with_covariance(&self) -> Option<(nalgebra::Vector3<f64>, nalgebra::Matrix3<f64>)> {
        let est = self.estimate_mm?;
        let c = self.covariance_mm2?;
        let e = Point3::from(est) - Point3::from(self.truth_mm);
        Some((e, nalgebra::Matrix3::from_fn(|i, j| c[i][j])))
    }
}

/// The calibrated plate `cal` (with its stated σ) against the true pose.
pub fn plate_check(cal: &CalibrationSet, truth: &nalgebra::Isometry3<f64>) -> PlateCheck {
    let c = &cal.cam_from_plate;
    let t = c.translation.vector - truth.translation.vector;
    let r = (truth.rotation.inverse() * c.rotation)
        .scaled_axis()
        .map(f64::to_degrees);
    let translation_error_mm = [t.x, t.y, t.z];
    let rotation_error_deg = [r.x, r.y, r.z];
    let normalized_error_sq_mean = cal.plate_pose_std.map(|(rs, ts)| {
        let z = |e: &[f64; 3], s: &[f64; 3]| -> f64 {
            e.iter().zip(s).map(|(e, s)| (e / s).powi(2)).sum()
        };
        (z(&rotation_error_deg, &rs) + z(&translation_error_mm, &ts)) / 6.0
    });
    PlateCheck {
        translation_error_mm,
        translation_std_mm: cal.plate_pose_std.map(|p| p.1),
        rotation_error_deg,
        rotation_std_deg: cal.plate_pose_std.map(|p| p.0),
        normalized_error_sq_mean,
    }
}

const POSITIONS: [(&str, f64); 3] = [("left", -110.0), ("centre", 0.0), ("right", 110.0)];

/// Runs the evaluation on the station `config` with the calibrations `cal`.
pub fn run(
    config: &StationConfig,
    cal: &CalibrationSet,
    params: &EvalParams,
    progress: &mut dyn FnMut(usize, usize),
) -> Result<EvalReport, EvalError> {
    let mut c = config.clone();
    c.sim.realtime = false;
    c.sim.seed = params.seed;
    if let Some(hold) = params.hold {
        c.sim.realism.hold = hold;
    }
    let opened = station::open(c.clone())?;
    let (Some(truth), Some(control)) = (opened.truth, opened.control) else {
        return Err(EvalError::NotSimulated("evaluation"));
    };
    // The plate where it was calibrated, before the trials move it.
    let plate = truth
        .parameters()
        .map(|p| plate_check(cal, &p.cam_from_plate));
    let mut st = opened.station;
    let mut pipeline = Pipeline::new(&c, cal.clone())?;
    let spot_detector = pipeline.spot_detector_name();
    let noise = pipeline.noise_lines();
    let mut rng = rand_pcg::Pcg64::seed_from_u64(params.seed ^ 0x6576_616c);
    let total = total_trials(params);
    let mut done = 0;
    let mut trials = Vec::new();
    let mut loop_stats = crate::engine::stats::LoopStats::default();
    for &cond in &params.conditions {
        control.set_condition(cond);
        for &d in &params.distances_m {
            control.place_plate(d * 1000.0)?;
            for (pos, x) in POSITIONS {
                for rep in 0..params.reps {
                    let rpy = [
                        rng.random_range(-0.12..0.12),
                        rng.random_range(-0.12..0.12),
                        rng.random_range(-0.15..0.15),
                    ];
                    let y = rng.random_range(-15.0..15.0);
                    control.hold_tip_on_plate(&Point2::new(x, y), rpy)?;
                    pipeline.reset();
                    let first = hold(&mut pipeline, &mut st, params, &mut loop_stats)?;
                    for (k, scheme) in Scheme::ALL.into_iter().enumerate() {
                        let estimate = match params.protocol {
                            Protocol::Filtered => pipeline.estimate(scheme),
                            Protocol::Paper => first[k],
                        };
                        // The truth at the estimate's own frame: a held
                        // torch moves (`--hold hand`).
                        let tip = match estimate {
                            Some(e) => truth.tip_at(e.at),
                            None => truth.snapshot().and_then(|s| s.tip_in_cam),
                        }
                        .ok_or(EvalError::Scene("the simulator lost the torch"))?;
                        trials.push(Trial {
                            scheme: scheme.name(),
                            condition: cond.name(),
                            distance_m: d,
                            position: pos,
                            rep,
                            truth_mm: [tip.x, tip.y, tip.z],
                            estimate_mm: estimate
                                .map(|e| [e.tip_in_cam.x, e.tip_in_cam.y, e.tip_in_cam.z]),
                            covariance_mm2: estimate.map(|e| {
                                let c = e.covariance;
                                [0, 1, 2].map(|i| [0, 1, 2].map(|j| c[(i, j)]))
                            }),
                            attitude: estimate.and_then(|e| {
                                let plate = truth.parameters()?.cam_from_plate;
                                let axis = truth.nozzle_axis_at(e.at)?;
                                Some(AttitudeTrial::new(&e, &cal.cam_from_plate, &axis, &plate))
                            }),
                        });
                    }
                    done += 1;
                    progress(done, total);
                }
            }
        }
    }
    Ok(EvalReport {
        schemes: tables(&trials),
        trials,
        reps: params.reps,
        seed: params.seed,
        conditions: params.conditions.iter().map(|c| c.name()).collect(),
        hold_frames: params.hold_frames,
        protocol: params.protocol,
        hold: c.sim.realism.hold,
        realism: c.sim.realism,
        noise,
        spot_detector,
        loop_stats: loop_stats.summary(),
        plate,
    })
}

/// One trial's hold: `params.hold_frames` frames through the pipeline;
/// each scheme's first complete measurement (the paper protocol's). YLGS
/// is complete, as the paper formula and fused are, once every fiducial
/// was ranged (a cycle), with its laser in the estimate: before a fix its
/// camera-only estimate is ArUco's pose.
fn hold(
    pipeline: &mut Pipeline,
    st: &mut crate::station::Station,
    params: &EvalParams,
    loop_stats: &mut crate::engine::stats::LoopStats,
) -> Result<Vec<Option<Estimate>>, EvalError> {
    let mut first: Vec<Option<Estimate>> = vec![None; Scheme::ALL.len()];
    let mut cycle_done = false;
    for _ in 0..params.hold_frames {
        let frame = st.camera.next_frame(Duration::from_secs(2))?;
        let out = pipeline.process(st, &frame)?;
        loop_stats.on_frame(&out, frame.timestamp, Scheme::Ylgs);
        cycle_done |= out.fixes.is_some();
        for (k, scheme) in Scheme::ALL.into_iter().enumerate() {
            let complete = scheme != Scheme::Ylgs || (cycle_done && out.laser.is_some());
            if first[k].is_none() && out.updated.contains(&scheme) && complete {
                first[k] = pipeline.estimate(scheme);
            }
        }
    }
    Ok(first)
}

/// The evaluation as the engine runs it for the window
/// ([`crate::engine::Command::RunEvaluation`]): the station file's seed,
/// its report.
pub fn evaluate(
    config: &StationConfig,
    cal: &CalibrationSet,
    request: &EvaluationParams,
    progress: &mut dyn FnMut(usize, usize),
) -> Result<EvalReport, EvaluationError> {
    let params = EvalParams {
        reps: request.reps,
        seed: config.sim.seed,
        conditions: request.conditions.clone(),
        distances_m: request.distances_m.clone(),
        ..EvalParams::default()
    };
    run(config, cal, &params, progress).map_err(|e| EvaluationError::Run(crate::util::chain(&e)))
}

fn total_trials(params: &EvalParams) -> usize {
    params.conditions.len() * params.distances_m.len() * POSITIONS.len() * params.reps
}

/// (estimate, truth) pairs and the count of trials without an estimate.
type PairsAndFailures = (Vec<(Point3<f64>, Point3<f64>)>, usize);

/// One scheme's trials pooled by `key`: (estimate, truth) pairs and failures.
fn pooled<K: Ord>(
    trials: &[Trial],
    scheme: &str,
    key: impl Fn(&Trial) -> K,
) -> BTreeMap<K, PairsAndFailures> {
    let mut out: BTreeMap<K, PairsAndFailures> = BTreeMap::new();
    for t in trials.iter().filter(|t| t.scheme == scheme) {
        let e = out.entry(key(t)).or_default();
        match t.estimate_mm {
            Some(est) => e.0.push((Point3::from(est), Point3::from(t.truth_mm))),
            None => e.1 += 1,
        }
    }
    out
}

/// Per scheme, per distance group: the paper's statistics.
pub fn tables(trials: &[Trial]) -> BTreeMap<&'static str, SchemeTable> {
    let mut out = BTreeMap::new();
    for scheme in Scheme::ALL {
        let by_d = pooled(trials, scheme.name(), |t| {
            (t.distance_m * 1000.0).round() as i64
        });
        let groups: Vec<Group> = by_d
            .iter()
            .map(|(d, (pairs, failures))| {
                let s = ErrorStats::from_pairs(pairs);
                Group {
                    distance_m: *d as f64 / 1000.0,
                    rmse_mm: s.map_or(f64::NAN, |s| s.rmse_mm),
                    mae_mm: s.map_or(f64::NAN, |s| s.mae_mm),
                    max_mm: s.map_or(f64::NAN, |s| s.max_mm),
                    mean_euclidean_mm: s.map_or(f64::NAN, |s| s.mean_euclidean_mm),
                    n: pairs.len(),
                    failures: *failures,
                }
            })
            .collect();
        let k = groups.len().max(1) as f64;
        let avg = |f: fn(&Group) -> f64| groups.iter().map(f).sum::<f64>() / k;
        out.insert(
            scheme.name(),
            SchemeTable {
                avg_rmse_mm: avg(|g| g.rmse_mm),
                avg_mae_mm: avg(|g| g.mae_mm),
                avg_euclidean_mm: avg(|g| g.mean_euclidean_mm),
                avg_rms_3d_mm: avg(|g| g.rmse_mm * 3f64.sqrt()),
                groups,
                by_condition: by_condition(trials, scheme.name()),
                consistency: Consistency::from_errors(
                    trials
                        .iter()
                        .filter(|t| t.scheme == scheme.name())
                        .filter_map(Trial::error_with_covariance),
                ),
                ..attitude_figures(trials, scheme.name())
            },
        );
    }
    out
}

/// A table holding only a scheme's attitude figures (the rest empty).
fn attitude_figures(trials: &[Trial], scheme: &str) -> SchemeTable {
    let a: Vec<AttitudeTrial> = trials
        .iter()
        .filter(|t| t.scheme == scheme)
        .filter_map(|t| t.attitude)
        .collect();
    let mean = |v: Vec<f64>| (!v.is_empty()).then(|| v.iter().sum::<f64>() / v.len() as f64);
    let work_sq = a
        .iter()
        .map(|t| (t.work_angle_deg - t.work_angle_truth_deg).powi(2))
        .collect();
    let nees_work = a
        .iter()
        .filter(|t| t.work_angle_sigma_deg > 0.0)
        .map(|t| {
            (t.work_angle_deg - t.work_angle_truth_deg).powi(2) / t.work_angle_sigma_deg.powi(2)
        })
        .collect();
    SchemeTable {
        groups: Vec::new(),
        avg_rmse_mm: f64::NAN,
        avg_mae_mm: f64::NAN,
        avg_euclidean_mm: f64::NAN,
        avg_rms_3d_mm: f64::NAN,
        by_condition: BTreeMap::new(),
        consistency: None,
        work_angle_rmse_deg: mean(work_sq).map(f64::sqrt),
        axis_rms_error_deg: mean(a.iter().map(|t| t.axis_error_deg.powi(2)).collect())
            .map(f64::sqrt),
        axis_nees_mean: mean(a.iter().filter_map(|t| t.axis_nees).collect()),
        work_angle_nees_mean: mean(nees_work),
    }
}

/// One scheme's statistics per condition, all distance groups pooled.
fn by_condition(trials: &[Trial], scheme: &str) -> BTreeMap<&'static str, ConditionSummary> {
    pooled(trials, scheme, |t| t.condition)
        .into_iter()
        .map(|(c, (pairs, failures))| {
            let s = ErrorStats::from_pairs(&pairs);
            let summary = ConditionSummary {
                rmse_mm: s.map_or(f64::NAN, |s| s.rmse_mm),
                mae_mm: s.map_or(f64::NAN, |s| s.mae_mm),
                max_mm: s.map_or(f64::NAN, |s| s.max_mm),
                n: pairs.len(),
                failures,
            };
            (c, summary)
        })
        .collect()
}

/// A paper table: scheme, per-group (RMSE, MAE, max), the "Average" row.
pub type PaperTable = (Scheme, [[f64; 3]; 7], [f64; 3]);

/// The paper's Tables 3–5 (RMSE, MAE, maximum per distance group 0.9–1.5 m,
/// and its "Average" row), mm, as printed.
pub const PAPER: [PaperTable; 3] = [
    (
        Scheme::Color,
        [
            [6.27, 6.87, 9.34],
            [5.54, 5.16, 8.95],
            [7.07, 6.60, 10.16],
            [8.51, 7.79, 12.86],
            [8.45, 7.93, 11.58],
            [10.78, 10.51, 15.12],
            [13.54, 12.97, 17.20],
        ],
        [8.59, 8.26, 12.17],
    ),
    (
        Scheme::Aruco,
        [
            [4.66, 4.22, 7.19],
            [4.92, 4.51, 8.45],
            [5.40, 5.07, 7.38],
            [5.96, 5.56, 9.53],
            [6.32, 6.05, 9.25],
            [7.75, 7.32, 10.87],
            [8.64, 8.24, 11.12],
        ],
        [6.24, 5.85, 9.11],
    ),
    (
        Scheme::Ylgs,
        [
            [3.19, 2.92, 5.64],
            [3.76, 3.45, 5.18],
            [4.01, 3.87, 4.51],
            [4.63, 4.24, 6.73],
            [5.13, 4.79, 5.49],
            [5.82, 5.31, 7.38],
            [6.79, 6.46, 7.02],
        ],
        [4.76, 4.43, 5.99],
    ),
];

/// The consistency of each scheme's covariance with its errors, as a table.
fn consistency_markdown(report: &EvalReport) -> String {
    let mut s = String::from(
        "### accuracy and uncertainty (consistent σ: 0.20, 0.74, 0.97 within 1σ, 2σ, 3σ; NEES 3)\n\n\
         | scheme | RMSE per axis (mm) | 3D RMS (mm) | within 1σ | within 2σ | within 3σ | mean NEES | n |\n\
         | --- | --- | --- | --- | --- | --- | --- | --- |\n",
    );
    for (name, table) in &report.schemes {
        let acc = format!(
            "| {name} | {:.2} | {:.2} |",
            table.avg_rmse_mm, table.avg_rms_3d_mm
        );
        match &table.consistency {
            Some(c) => {
                s += &format!(
                    "{acc} {:.2} | {:.2} | {:.2} | {:.2} | {} |\n",
                    c.within_1sigma, c.within_2sigma, c.within_3sigma, c.nees_mean, c.nees_n
                );
            }
            None => s += &format!("{acc} | | | | 0 |\n"),
        }
    }
    s + "\n"
}

/// The laser loop's figures as a paragraph of the evaluation.
fn loop_line(l: &crate::engine::stats::LoopSummary) -> String {
    let ms = |v: Option<f64>| v.map_or("–".to_owned(), |v| format!("{v:.0} ms"));
    let share = |v: Option<f64>| v.map_or("–".to_owned(), |f| format!("{:.0} %", f * 100.0));
    format!(
        "Laser loop: fix latency (rest → first laser estimate) median {}, p90 {} over {} rests ({} without a fix); {} fixes of {} each; fresh share {} (with a range: {}).\n\n",
        ms(l.fix_latency.median_ms),
        ms(l.fix_latency.p90_ms),
        l.fix_latency.n,
        l.rests_without_fix,
        l.fixes,
        ms(l.fix_time_ms.total),
        share(l.fresh_share),
        share(l.laser_share)
    )
}

/// Markdown tables, one per scheme, ours beside the paper's where it has one.
pub fn markdown(report: &EvalReport) -> String {
    let mut s = format!(
        "Conditions {}; {} repetition(s) per group and position, seed {}; protocol {}; hold {}; spot detector: {}.\n\nNoise: {}.\n\n",
        report.conditions.join(", "),
        report.reps,
        report.seed,
        report.protocol.name(),
        report.hold.name(),
        report.spot_detector,
        report.noise.join("; ")
    );
    s += &loop_line(&report.loop_stats);
    if let Some(p) = &report.plate {
        s += &plate_line(p);
    }
    if report.conditions.len() > 1 {
        s += "### by condition (all distance groups pooled)\n\n| scheme |";
        for c in &report.conditions {
            s += &format!(" {c} RMSE (mm) | {c} failures |");
        }
        s += "\n| --- |";
        s += &" --- | --- |".repeat(report.conditions.len());
        s += "\n";
        for (name, table) in &report.schemes {
            s += &format!("| {name} |");
            for c in &report.conditions {
                match table.by_condition.get(c) {
                    Some(x) => {
                        s += &format!(
                            " {:.2} | {} of {} |",
                            x.rmse_mm,
                            x.failures,
                            x.n + x.failures
                        )
                    }
                    None => s += " | |",
                }
            }
            s += "\n";
        }
        s += "\n";
    }
    s += &consistency_markdown(report);
    for (name, table) in &report.schemes {
        let paper = PAPER.iter().find(|p| p.0.name() == *name);
        s += &format!(
            "### {name}\n\n| distance (m) | RMSE (mm) | MAE (mm) | max (mm) | mean 3D (mm) | n | failures |"
        );
        if paper.is_some() {
            s += " paper RMSE | paper MAE |";
        }
        s += "\n| --- | --- | --- | --- | --- | --- | --- |";
        if paper.is_some() {
            s += " --- | --- |";
        }
        s += "\n";
        for g in &table.groups {
            s += &format!(
                "| {:.1} | {:.2} | {:.2} | {:.2} | {:.2} | {} | {} |",
                g.distance_m, g.rmse_mm, g.mae_mm, g.max_mm, g.mean_euclidean_mm, g.n, g.failures
            );
            if let Some(p) = paper {
                let k = ((g.distance_m - 0.9) * 10.0).round();
                match (k >= 0.0).then(|| p.1.get(k as usize)).flatten() {
                    Some([r, m, _]) => s += &format!(" {r:.2} | {m:.2} |"),
                    None => s += " | |",
                }
            }
            s += "\n";
        }
        s += &format!(
            "| **average** | **{:.2}** | **{:.2}** | | {:.2} | | |",
            table.avg_rmse_mm, table.avg_mae_mm, table.avg_euclidean_mm
        );
        if let Some(p) = paper {
            s += &format!(" {:.2} | {:.2} |", p.2[0], p.2[1]);
        }
        s += "\n\n";
    }
    s
}

/// The plate calibration's error beside its stated σ, one paragraph.
fn plate_line(p: &PlateCheck) -> String {
    let sd = |s: Option<[f64; 3]>, digits: usize| {
        s.map_or("not stated".to_owned(), |s| format!("σ {:.digits$?}", s))
    };
    format!(
        "Plate calibration against the true plate: translation off by {:.3?} mm ({}), rotation by {:.4?}° ({}); mean (error/σ)² {}.\n\n",
        p.translation_error_mm,
        sd(p.translation_std_mm, 3),
        p.rotation_error_deg,
        sd(p.rotation_std_deg, 4),
        p.normalized_error_sq_mean
            .map_or("—".to_owned(), |v| format!("{v:.2}"))
    )
}

/// The trials as CSV.
pub fn csv(report: &EvalReport) -> Result<Vec<u8>, csv::Error> {
    let mut w = csv::Writer::from_writer(Vec::new());
    w.write_record([
        "scheme",
        "condition",
        "distance_m",
        "position",
        "rep",
        "truth_x",
        "truth_y",
        "truth_z",
        "est_x",
        "est_y",
        "est_z",
        "cov_xx",
        "cov_xy",
        "cov_xz",
        "cov_yy",
        "cov_yz",
        "cov_zz",
    ])?;
    for t in &report.trials {
        let e = t.estimate_mm.map(|e| e.map(|v| format!("{v:.3}")));
        let (ex, ey, ez) = match &e {
            Some([x, y, z]) => (x.clone(), y.clone(), z.clone()),
            None => (String::new(), String::new(), String::new()),
        };
        let cov: Vec<String> = [(0, 0), (0, 1), (0, 2), (1, 1), (1, 2), (2, 2)]
            .iter()
            .map(|(i, j)| {
                t.covariance_mm2
                    .map_or(String::new(), |c| format!("{:.5}", c[*i][*j]))
            })
            .collect();
        w.write_record(
            [
                t.scheme.to_owned(),
                t.condition.to_owned(),
                format!("{:.1}", t.distance_m),
                t.position.to_owned(),
                t.rep.to_string(),
                format!("{:.3}", t.truth_mm[0]),
                format!("{:.3}", t.truth_mm[1]),
                format!("{:.3}", t.truth_mm[2]),
                ex,
                ey,
                ez,
            ]
            .into_iter()
            .chain(cov),
        )?;
    }
    w.into_inner().map_err(|e| csv::Error::from(e.into_error()))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn trial(condition: &'static str, distance_m: f64, error_mm: Option<f64>) -> Trial {
        Trial {
            scheme: "color",
            condition,
            distance_m,
            position: "centre",
            rep: 0,
            truth_mm: [0.0, 0.0, 1000.0],
            estimate_mm: error_mm.map(|e| [0.0, 0.0, 1000.0 + e]),
            covariance_mm2: error_mm.map(|_| [[4.0, 0.0, 0.0], [0.0, 4.0, 0.0], [0.0, 0.0, 4.0]]),
            attitude: None,
        }
    }

    /// A report of `trials` under lab light and fume.
    fn report(trials: &[Trial]) -> EvalReport {
        EvalReport {
            schemes: tables(trials),
            trials: trials.to_vec(),
            reps: 1,
            seed: 1,
            conditions: vec!["lab", "fume"],
            hold_frames: 30,
            protocol: Protocol::Filtered,
            hold: crate::config::Hold::Rest,
            realism: crate::config::RealismConfig::ON,
            noise: Vec::new(),
            spot_detector: "classic".into(),
            loop_stats: Default::default(),
            plate: None,
        }
    }

    #[test]
    fn the_finished_event_carries_the_report_as_its_json_value_did() {
        let r = report(&[trial("lab", 0.9, Some(3.0)), trial("fume", 1.5, None)]);
        let event = crate::engine::Event::EvaluationFinished {
            report: Box::new(r.clone()),
            seconds: 1.5,
        };
        let value = serde_json::to_value(&r).unwrap();
        // What the event wrote when the report travelled as a JSON value.
        let before = serde_json::json!({
            "event": "evaluation_finished",
            "report": value,
            "seconds": 1.5,
        });
        assert_eq!(
            serde_json::to_string(&event).unwrap(),
            serde_json::to_string(&before).unwrap()
        );
    }

    #[test]
    fn conditions_are_pooled_per_group_and_summarised_apart() {
        let trials = [
            trial("lab", 0.9, Some(3.0)),
            trial("lab", 1.5, Some(3.0)),
            trial("fume", 0.9, Some(30.0)),
            trial("fume", 1.5, None),
        ];
        let t = &tables(&trials)["color"];
        // Per-axis RMSE of a 3 mm depth error: sqrt(9 / 3).
        let lab = &t.by_condition["lab"];
        assert!((lab.rmse_mm - 3f64.sqrt()).abs() < 1e-9);
        assert_eq!((lab.n, lab.failures), (2, 0));
        let fume = &t.by_condition["fume"];
        assert!((fume.rmse_mm - 300f64.sqrt()).abs() < 1e-9);
        assert_eq!((fume.n, fume.failures), (1, 1));
        // The 0.9 m group pools both conditions; the 1.5 m group counts the failure.
        assert_eq!((t.groups[0].n, t.groups[0].failures), (2, 0));
        assert!((t.groups[0].rmse_mm - ((9.0 + 900.0) / 6.0f64).sqrt()).abs() < 1e-9);
        assert_eq!((t.groups[1].n, t.groups[1].failures), (1, 1));
        let md = markdown(&report(&trials));
        assert!(
            md.contains("| color | 1.73 | 0 of 2 | 17.32 | 1 of 2 |"),
            "{md}"
        );
        assert!(md.contains("Laser loop: fix latency"), "{md}");
    }
}
