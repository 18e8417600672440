//! The error plot (egui_plot): "Run evaluation" asks the engine to run the
//! paper's evaluation on its own thread (a progress bar while it runs);
//! ours is plotted as solid lines beside the paper's Tables 3–5 (dashed, in
//! the same colour per scheme), and the last result is kept in a file under
//! the user's data directory and shown again at the next start. A saved
//! `ylgs eval --json` result can be loaded too. Below: a live timeline of
//! the tip's 1σ uncertainty.

use std::collections::VecDeque;
use std::path::PathBuf;

use egui::Color32;
use egui_plot::{Legend, Line, LineStyle, Plot, PlotPoints};

use super::context::ViewerContext;
use crate::config::Condition;
use crate::engine::eval_report::EvalReport;
use crate::engine::{Command, EvaluationParams, EvaluationRequest, Event};
use crate::eval::tables::PAPER;
use crate::kinds::Scheme;

/// Seconds of uncertainty history kept.
const TIMELINE_S: f64 = 60.0;

/// The distance groups of the paper's tables, m.
const PAPER_DISTANCES_M: [f64; 7] = [0.9, 1.0, 1.1, 1.2, 1.3, 1.4, 1.5];

/// One scheme's curve from an evaluation: (distance m, RMSE mm, MAE mm).
#[derive(Debug, Clone, PartialEq)]
pub struct SchemeCurve {
    /// The scheme.
    pub scheme: Scheme,
    /// (distance m, RMSE mm, MAE mm) per distance group.
    pub points: Vec<(f64, f64, f64)>,
}

/// What is wrong with an evaluation result.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum EvalFileError {
    /// Not JSON at all.
    #[error("not JSON ({0})")]
    NotJson(String),
    /// JSON, but not an evaluation.
    #[error("no \"schemes\" object: is this the output of `ylgs eval --json`?")]
    NoSchemes,
    /// A scheme the station does not know.
    #[error("unknown scheme {0:?}")]
    UnknownScheme(String),
    /// A scheme without its groups.
    #[error("scheme {0}: no \"groups\" list")]
    NoGroups(Scheme),
    /// A group without one of its numbers.
    #[error("scheme {scheme}, group {group}: no number \"{field}\"")]
    NoNumber {
        /// The scheme.
        scheme: Scheme,
        /// The group, from 1.
        group: usize,
        /// The missing field.
        field: &'static str,
    },
}

/// Reads the curves of a `ylgs eval --json` result.
pub fn parse_eval(text: &str) -> Result<Vec<SchemeCurve>, EvalFileError> {
    let v: serde_json::Value =
        serde_json::from_str(text).map_err(|e| EvalFileError::NotJson(crate::util::chain(&e)))?;
    curves(&v)
}

/// The curves of an evaluation report (the JSON of `ylgs eval --json`).
pub fn curves(v: &serde_json::Value) -> Result<Vec<SchemeCurve>, EvalFileError> {
    let schemes = v["schemes"].as_object().ok_or(EvalFileError::NoSchemes)?;
    let mut out = Vec::new();
    for (name, s) in schemes {
        let scheme =
            Scheme::parse(name).ok_or_else(|| EvalFileError::UnknownScheme(name.clone()))?;
        let groups = s["groups"]
            .as_array()
            .ok_or(EvalFileError::NoGroups(scheme))?;
        let mut points = Vec::new();
        for (k, g) in groups.iter().enumerate() {
            let field = |f: &'static str| {
                g[f].as_f64().ok_or_else(|| EvalFileError::NoNumber {
                    scheme,
                    group: k + 1,
                    field: f,
                })
            };
            // A group where every trial failed has no error to plot.
            if g["n"].as_u64() == Some(0) {
                continue;
            }
            points.push((field("distance_m")?, field("rmse_mm")?, field("mae_mm")?));
        }
        out.push(SchemeCurve { scheme, points });
    }
    Ok(out)
}

/// Where the window keeps the last evaluation it ran: `eval.json` in the
/// user's data directory (eframe's, beside its settings).
pub fn default_store() -> Option<PathBuf> {
    eframe::storage_dir("YLGS").map(|d| d.join("eval.json"))
}

/// The evaluation "Run evaluation" asks for: one repetition per position
/// under lab light at the nearest, middle and farthest of the paper's
/// distances (9 trials: well under a minute beside the running station);
/// `ylgs eval` runs the full one (252 trials).
pub fn quick_request() -> EvaluationParams {
    EvaluationParams {
        reps: 1,
        conditions: vec![Condition::Lab],
        distances_m: vec![0.9, 1.2, 1.5],
    }
}

/// A scheme's colour: ours solid and the paper's dashed in the same one.
fn scheme_color(scheme: Scheme) -> Color32 {
    match scheme {
        Scheme::Color => Color32::from_rgb(230, 120, 20),
        Scheme::Aruco => Color32::from_rgb(30, 160, 70),
        Scheme::Ylgs => Color32::from_rgb(40, 110, 230),
        Scheme::Fused => Color32::from_rgb(170, 60, 200),
        Scheme::YlgsPaperFormula => Color32::from_rgb(128, 128, 128),
    }
}

/// The plot's state: the evaluation shown, one running, the live history.
#[derive(Debug, Default)]
pub struct ErrorPlot {
    /// The result file shown (or to load).
    pub path: String,
    /// The curves of the evaluation shown, one per scheme.
    pub curves: Vec<SchemeCurve>,
    /// Why the evaluation could not be loaded or run, when it could not.
    pub problem: Option<String>,
    /// What "Run evaluation" asks for.
    pub request: Option<EvaluationParams>,
    /// Where a finished evaluation is kept (default: [`default_store`]).
    pub store: Option<PathBuf>,
    /// Trials done and in all, while an evaluation runs.
    pub running: Option<(usize, usize)>,
    /// The shown result in words (conditions, trials, time).
    pub about: Option<String>,
    /// (engine time s, tip 1σ mm).
    sigma: VecDeque<(f64, f64)>,
}

/// A report's parameters in words.
fn describe(report: &serde_json::Value, seconds: Option<f64>) -> String {
    let conditions: Vec<&str> = report["conditions"]
        .as_array()
        .map(|a| a.iter().filter_map(|c| c.as_str()).collect())
        .unwrap_or_default();
    let mut s = format!(
        "{} repetition(s), {}; {}",
        report["reps"].as_u64().unwrap_or(0),
        conditions.join(", "),
        report["spot_detector"].as_str().unwrap_or("")
    );
    if let Some(t) = seconds {
        s += &format!("; ran in {t:.0} s");
    }
    s
}

impl ErrorPlot {
    /// A plot that keeps the evaluations it runs in `store`.
    pub fn new(store: Option<PathBuf>) -> Self {
        Self {
            store,
            ..Self::default()
        }
    }

    /// Loads an evaluation result from `self.path`.
    pub fn load(&mut self) {
        let read = std::fs::read_to_string(&self.path)
            .map_err(|e| format!("cannot read {}: {e}", self.path, e = crate::util::Chain(&e)))
            .and_then(|t| {
                let v: serde_json::Value = serde_json::from_str(&t).map_err(|e| {
                    format!(
                        "{}: {}",
                        self.path,
                        EvalFileError::NotJson(crate::util::chain(&e))
                    )
                })?;
                let c = curves(&v)
                    .map_err(|e| format!("{}: {e}", self.path, e = crate::util::Chain(&e)))?;
                Ok((v, c))
            });
        match read {
            Ok((v, c)) => {
                self.about = Some(describe(&v, None));
                self.curves = c;
                self.problem = None;
            }
            Err(e) => self.problem = Some(e),
        }
    }

    /// Follows the engine's evaluation events; a finished one is shown and
    /// kept in [`Self::store`].
    pub fn on_event(&mut self, e: &Event) {
        match e {
            Event::EvaluationProgress { done, total } => self.running = Some((*done, *total)),
            Event::EvaluationFailed { reason } => {
                self.running = None;
                self.problem = Some(reason.clone());
            }
            Event::EvaluationFinished { report, seconds } => {
                self.running = None;
                self.finished(report, *seconds);
            }
            _ => {}
        }
    }

    fn finished(&mut self, report: &EvalReport, seconds: f64) {
        // Shown and kept as the file `ylgs eval --json` writes, and read as
        // one is loaded.
        let report = match serde_json::to_value(report) {
            Ok(v) => v,
            Err(e) => {
                self.problem = Some(format!("the engine's report: {}", crate::util::Chain(&e)));
                return;
            }
        };
        match curves(&report) {
            Ok(c) => {
                self.curves = c;
                self.about = Some(describe(&report, Some(seconds)));
                self.problem = None;
            }
            Err(e) => {
                self.problem = Some(format!(
                    "the engine's report: {e}",
                    e = crate::util::Chain(&e)
                ));
                return;
            }
        }
        let Some(path) = self.store.clone() else {
            self.problem = Some("no user data directory: the result is not kept".into());
            return;
        };
        let written = serde_json::to_vec_pretty(&report)
            .map_err(|e| crate::util::chain(&e))
            .and_then(|bytes| {
                if let Some(dir) = path.parent() {
                    std::fs::create_dir_all(dir).map_err(|e| crate::util::chain(&e))?;
                }
                crate::util::write_atomic(&path, &bytes).map_err(|e| crate::util::chain(&e))
            });
        match written {
            Ok(()) => self.path = path.display().to_string(),
            Err(e) => {
                self.problem = Some(format!("cannot keep the result in {}: {e}", path.display()))
            }
        }
    }

    /// Adds one live sample of the tip uncertainty.
    pub fn record(&mut self, t_s: f64, sigma_mm: f64) {
        if self.sigma.back().is_some_and(|b| b.0 >= t_s) {
            return;
        }
        self.sigma.push_back((t_s, sigma_mm));
        while self.sigma.front().is_some_and(|f| t_s - f.0 > TIMELINE_S) {
            self.sigma.pop_front();
        }
    }

    /// Draws the page.
    pub fn show(&mut self, ui: &mut egui::Ui, ctx: &ViewerContext<'_>) {
        self.controls(ui, ctx);
        if let Some(p) = &self.problem {
            ui.colored_label(ui.visuals().error_fg_color, p);
        }
        self.summary(ui);
        let curves = &self.curves;
        let half = (ui.available_height() * 0.6).max(120.0);
        Plot::new("rmse_by_distance")
            .legend(Legend::default())
            .height(half)
            .x_axis_label("distance (m)")
            .y_axis_label("RMSE (mm)")
            .show(ui, |plot| {
                for (name, rows, _) in PAPER {
                    let pts: Vec<[f64; 2]> = PAPER_DISTANCES_M
                        .iter()
                        .zip(rows)
                        .map(|(d, r)| [*d, r[0]])
                        .collect();
                    plot.line(
                        Line::new(format!("paper: {name}"), PlotPoints::from(pts))
                            .color(scheme_color(name))
                            .style(LineStyle::dashed_loose()),
                    );
                }
                for c in curves {
                    let pts: Vec<[f64; 2]> = c.points.iter().map(|p| [p.0, p.1]).collect();
                    plot.line(
                        Line::new(format!("ours: {}", c.scheme), PlotPoints::from(pts))
                            .color(scheme_color(c.scheme))
                            .width(2.5),
                    );
                }
            });
        ui.label("Tip uncertainty (1σ, mm) over the last minute");
        let pts: Vec<[f64; 2]> = self.sigma.iter().map(|(t, s)| [*t, *s]).collect();
        Plot::new("sigma_timeline")
            .height(ui.available_height().max(80.0))
            .x_axis_label("time (s)")
            .show(ui, |plot| {
                plot.line(Line::new("tip σ", PlotPoints::from(pts)))
            });
    }

    /// Run evaluation, its progress bar, and the file to load.
    fn controls(&mut self, ui: &mut egui::Ui, ctx: &ViewerContext<'_>) {
        ui.horizontal(|ui| {
            let can_run = ctx.snapshot.is_some() && self.running.is_none();
            let run = ui
                .add_enabled(can_run, egui::Button::new("Run evaluation"))
                .on_hover_text(
                    "the paper's evaluation on the simulated station, on the engine's side \
                     (9 trials: lab light at 0.9, 1.2 and 1.5 m; `ylgs eval` runs the full one)",
                )
                .on_disabled_hover_text("needs a running station; one evaluation at a time");
            if run.clicked() {
                let params = self.request.clone().unwrap_or_else(quick_request);
                ctx.send(Command::RunEvaluation(EvaluationRequest {
                    params,
                    run: crate::eval::tables::evaluate,
                }));
                self.running = Some((0, 0));
                self.problem = None;
            }
            if let Some((done, total)) = self.running {
                let f = if total > 0 {
                    done as f32 / total as f32
                } else {
                    0.0
                };
                ui.add(
                    egui::ProgressBar::new(f)
                        .text(format!("evaluating: {done} / {total} trials"))
                        .desired_width(ui.available_width().min(320.0)),
                );
            }
        });
        ui.horizontal(|ui| {
            let name = ui.label("Result file (ylgs eval --json):");
            ui.text_edit_singleline(&mut self.path).labelled_by(name.id);
            if ui.button("Load").clicked() {
                self.load();
            }
        });
    }

    /// Ours beside the paper's average RMSE, per scheme in the paper.
    fn summary(&self, ui: &mut egui::Ui) {
        ui.label(format!(
            "RMSE against distance: {} evaluated scheme(s), solid; dashed: the paper's Tables 3–5.",
            self.curves.len()
        ));
        if let Some(a) = &self.about {
            ui.small(a);
        }
        ui.horizontal_wrapped(|ui| {
            for (name, _, avg) in PAPER {
                let ours = self.curves.iter().find(|c| c.scheme == name).and_then(|c| {
                    (!c.points.is_empty())
                        .then(|| c.points.iter().map(|p| p.1).sum::<f64>() / c.points.len() as f64)
                });
                let ours = ours.map_or("—".to_owned(), |v| format!("{v:.2}"));
                ui.label(
                    egui::RichText::new(format!("{name}: ours {ours} mm · paper {:.2} mm", avg[0]))
                        .color(scheme_color(name)),
                );
                ui.separator();
            }
        });
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn reads_an_eval_result_and_names_what_is_missing() {
        let text = r#"{"schemes": {"ylgs": {"groups": [
            {"distance_m": 0.9, "rmse_mm": 0.5, "mae_mm": 0.4, "max_mm": 1.0, "n": 9},
            {"distance_m": 1.0, "rmse_mm": 0.0, "mae_mm": 0.0, "max_mm": 0.0, "n": 0}]}}}"#;
        let c = parse_eval(text).unwrap();
        assert_eq!(c[0].scheme, Scheme::Ylgs);
        assert_eq!(c[0].points, vec![(0.9, 0.5, 0.4)]);
        let e = parse_eval(r#"{"schemes": {"ylgs": {"groups": [{"n": 3}]}}}"#).unwrap_err();
        assert_eq!(
            e.to_string(),
            "scheme ylgs, group 1: no number \"distance_m\""
        );
        assert!(
            parse_eval("{}")
                .unwrap_err()
                .to_string()
                .contains("ylgs eval --json")
        );
    }
}
