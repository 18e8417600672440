//! The error plot (egui_plot): RMSE and MAE against distance per scheme
//! from a `ylgs eval --json` result, with the paper's Tables 3–5 as dashed
//! reference series; and a live timeline of the tip's 1σ uncertainty.

use std::collections::VecDeque;

use egui_plot::{Legend, Line, LineStyle, Plot, PlotPoints};

use crate::eval::tables::PAPER;

/// Seconds of uncertainty history kept.
const TIMELINE_S: f64 = 60.0;

/// The distance groups of the paper's tables, m.
const PAPER_DISTANCES_M: [f64; 7] = [0.9, 1.0, 1.1, 1.2, 1.3, 1.4, 1.5];

/// One scheme's curve from an evaluation: (distance m, RMSE mm, MAE mm).
#[derive(Debug, Clone, PartialEq)]
pub struct SchemeCurve {
    pub scheme: String,
    pub points: Vec<(f64, f64, f64)>,
}

/// Reads the curves of a `ylgs eval --json` result.
pub fn parse_eval(text: &str) -> Result<Vec<SchemeCurve>, String> {
    let v: serde_json::Value = serde_json::from_str(text).map_err(|e| format!("not JSON ({e})"))?;
    let schemes = v["schemes"]
        .as_object()
        .ok_or("no \"schemes\" object: is this the output of `ylgs eval --json`?")?;
    let mut out = Vec::new();
    for (name, s) in schemes {
        let groups = s["groups"]
            .as_array()
            .ok_or_else(|| format!("scheme {name}: no \"groups\" list"))?;
        let mut points = Vec::new();
        for (k, g) in groups.iter().enumerate() {
            let field = |f: &str| {
                g[f].as_f64()
                    .ok_or_else(|| format!("scheme {name}, group {}: no number \"{f}\"", k + 1))
            };
            // A group where every trial failed has no error to plot.
            if g["n"].as_u64() == Some(0) {
                continue;
            }
            points.push((field("distance_m")?, field("rmse_mm")?, field("mae_mm")?));
        }
        out.push(SchemeCurve {
            scheme: name.clone(),
            points,
        });
    }
    Ok(out)
}

/// The plot's state: the loaded evaluation and the live history.
#[derive(Debug, Default)]
pub struct ErrorPlot {
    pub path: String,
    pub curves: Vec<SchemeCurve>,
    pub problem: Option<String>,
    /// (engine time s, tip 1σ mm).
    sigma: VecDeque<(f64, f64)>,
}

impl ErrorPlot {
    /// Loads an evaluation result from `self.path`.
    pub fn load(&mut self) {
        match std::fs::read_to_string(&self.path)
            .map_err(|e| format!("cannot read {}: {e}", self.path))
            .and_then(|t| parse_eval(&t).map_err(|e| format!("{}: {e}", self.path)))
        {
            Ok(c) => {
                self.curves = c;
                self.problem = None;
            }
            Err(e) => self.problem = Some(e),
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

    pub fn show(&mut self, ui: &mut egui::Ui) {
        ui.horizontal(|ui| {
            let name = ui.label("Evaluation (ylgs eval --json):");
            ui.text_edit_singleline(&mut self.path).labelled_by(name.id);
            if ui.button("Load").clicked() {
                self.load();
            }
        });
        if let Some(p) = &self.problem {
            ui.colored_label(egui::Color32::LIGHT_RED, p);
        }
        ui.label(format!(
            "RMSE against distance: {} evaluated scheme(s); dashed: the paper's Tables 3–5.",
            self.curves.len()
        ));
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
                        Line::new(format!("paper {name}"), PlotPoints::from(pts))
                            .style(LineStyle::dashed_loose()),
                    );
                }
                for c in curves {
                    let pts: Vec<[f64; 2]> = c.points.iter().map(|p| [p.0, p.1]).collect();
                    plot.line(Line::new(c.scheme.clone(), PlotPoints::from(pts)).width(2.0));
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
        assert_eq!(c[0].scheme, "ylgs");
        assert_eq!(c[0].points, vec![(0.9, 0.5, 0.4)]);
        let e = parse_eval(r#"{"schemes": {"ylgs": {"groups": [{"n": 3}]}}}"#).unwrap_err();
        assert_eq!(e, "scheme ylgs, group 1: no number \"distance_m\"");
        assert!(parse_eval("{}").unwrap_err().contains("ylgs eval --json"));
    }
}
