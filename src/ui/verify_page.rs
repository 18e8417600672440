//! The calibration wizard's Verification page: the daily verification
//! (`engine::verify`) run on the engine thread (`Command::Verify`), with
//! its progress, Continue when it asks for a clear plate, Cancel; then
//! PASS or FAIL, the tolerance, each hole's residual in a table (the
//! largest highlighted and named, those over the tolerance marked), the
//! holes not measured, and where the record went in the journal.

use crate::engine::verify::{self, Verification, VerifyPlan};
use crate::engine::{Command, Event};

/// Where the page is.
#[derive(Debug, Clone, PartialEq, Default)]
pub enum VerifyStage {
    /// Nothing run yet.
    #[default]
    Ready,
    /// The engine checks the plate.
    Running {
        stage: String,
        done: usize,
        total: usize,
        prompt: Option<String>,
    },
    /// The check's result, and where its record went.
    Done {
        result: Box<Verification>,
        recorded: Option<(String, u64)>,
        note: Option<String>,
    },
    /// It could not run, or was cancelled.
    Stopped(String),
}

/// The page's state (it mirrors the engine's events; the engine runs the check).
#[derive(Debug, Clone, PartialEq)]
pub struct VerifyPage {
    /// Holes to check (2–64), spread over the sheet.
    pub holes: usize,
    /// Where the page is.
    pub stage: VerifyStage,
}

impl Default for VerifyPage {
    fn default() -> Self {
        Self {
            holes: VerifyPlan::default().holes,
            stage: VerifyStage::Ready,
        }
    }
}

impl VerifyPage {
    /// Whether an event belongs to the verification (a calibration event
    /// of job [`verify::JOB`], or its result).
    pub fn wants(e: &Event) -> bool {
        match e {
            Event::CalibrationProgress { job, .. }
            | Event::CalibrationPrompt { job, .. }
            | Event::CalibrationFailed { job, .. } => *job == verify::JOB,
            Event::VerificationFinished { .. } => true,
            _ => false,
        }
    }

    /// Follows the engine's verification events.
    pub fn on_event(&mut self, e: &Event) {
        match e {
            Event::CalibrationProgress {
                stage, done, total, ..
            } => {
                let prompt = match &self.stage {
                    VerifyStage::Running { prompt, .. } if *done == 0 => prompt.clone(),
                    _ => None,
                };
                self.stage = VerifyStage::Running {
                    stage: stage.clone(),
                    done: *done,
                    total: *total,
                    prompt,
                };
            }
            Event::CalibrationPrompt { text, .. } => {
                self.stage = VerifyStage::Running {
                    stage: "waiting for the technician".into(),
                    done: 0,
                    total: 0,
                    prompt: Some(text.clone()),
                };
            }
            Event::CalibrationFailed { reason, .. } => {
                self.stage = VerifyStage::Stopped(reason.clone());
            }
            Event::VerificationFinished {
                result,
                recorded,
                note,
            } => {
                self.stage = VerifyStage::Done {
                    result: result.clone(),
                    recorded: recorded.clone(),
                    note: note.clone(),
                };
            }
            _ => {}
        }
    }

    /// The command that starts a check; the page shows it running.
    pub fn start(&mut self) -> Command {
        self.stage = VerifyStage::Running {
            stage: "starting".into(),
            done: 0,
            total: 0,
            prompt: None,
        };
        Command::Verify(VerifyPlan {
            holes: self.holes,
            ..VerifyPlan::default()
        })
    }

    /// Draws the page; returns the commands for the engine.
    pub fn draw(&mut self, ui: &mut egui::Ui) -> Vec<Command> {
        let mut out = Vec::new();
        ui.label(
            "Daily verification: the laser ranges bare plate next to holes spread over the \
             sheet; each measured point is held against where the calibrations say the beam \
             lands. Clear the view of the plate first.",
        );
        if let VerifyStage::Running {
            stage,
            done,
            total,
            prompt,
        } = &self.stage
        {
            super::job_progress::show(ui, stage, *done, *total, prompt.as_deref(), &mut out);
            return out;
        }
        ui.horizontal(|ui| {
            let label = ui.label("Holes to check");
            ui.add(egui::DragValue::new(&mut self.holes).range(2..=64))
                .labelled_by(label.id);
            if ui.button("Run verification").clicked() {
                out.push(self.start());
            }
        });
        ui.separator();
        match &self.stage {
            VerifyStage::Stopped(r) => {
                ui.colored_label(super::theme::bad(ui), format!("Stopped: {r}"));
            }
            VerifyStage::Done {
                result,
                recorded,
                note,
            } => show_result(ui, result, recorded.as_ref(), note.as_deref()),
            _ => {}
        }
        out
    }
}

/// The verdict, the tolerance, the residual table, the holes missed and
/// where the record went.
fn show_result(
    ui: &mut egui::Ui,
    v: &Verification,
    recorded: Option<&(String, u64)>,
    note: Option<&str>,
) {
    let (word, colour) = if v.pass {
        ("PASS", super::theme::good(ui))
    } else {
        ("FAIL", super::theme::bad(ui))
    };
    ui.label(egui::RichText::new(word).size(28.0).strong().color(colour));
    if let Some(r) = &v.reason {
        ui.colored_label(colour, r);
    }
    ui.label(format!(
        "Tolerance {:.2} mm ({} × the largest predicted σ, {:.2} mm); RMS {:.2} mm; \
         {} of {} holes measured",
        v.tolerance_mm,
        v.k_sigma,
        v.sigma_mm,
        v.rms_mm,
        v.points.len(),
        v.planned
    ));
    if let Some((hole, mm)) = &v.worst {
        ui.strong(format!("Largest: hole {hole}, {mm:.2} mm"));
    }
    residual_table(ui, v);
    for m in &v.missed {
        ui.colored_label(
            super::theme::bad(ui),
            format!("hole {}: not measured: {}", m.hole_id, m.reason),
        );
    }
    match recorded {
        Some((file, seq)) => {
            ui.label(format!("Recorded in {file} (line {seq})."));
        }
        None if note.is_none() => {
            ui.label(
                "Not recorded: no journal is configured (the station file's \
                 [verification] journal).",
            );
        }
        None => {}
    }
    if let Some(n) = note {
        ui.colored_label(super::theme::bad(ui), n);
    }
}

/// Each hole's residual beside its parts and σ; the largest row
/// highlighted, rows over the tolerance marked.
fn residual_table(ui: &mut egui::Ui, v: &Verification) {
    let worst = v.worst.as_ref().map(|w| w.0.as_str());
    egui::ScrollArea::vertical().show(ui, |ui| {
        egui::Grid::new("verification-residuals")
            .striped(true)
            .num_columns(6)
            .show(ui, |ui| {
                for h in [
                    "Hole",
                    "Residual, mm",
                    "In plane, mm",
                    "Normal, mm",
                    "σ, mm",
                    "",
                ] {
                    ui.strong(h);
                }
                ui.end_row();
                for p in &v.points {
                    let over = p.residual_mm > v.tolerance_mm;
                    let largest = worst == Some(p.hole_id.as_str());
                    let colour = if over {
                        Some(super::theme::bad(ui))
                    } else if largest {
                        Some(super::theme::warn(ui))
                    } else {
                        None
                    };
                    let cell = |ui: &mut egui::Ui, text: String| {
                        let t = egui::RichText::new(text).monospace();
                        let t = if largest { t.strong() } else { t };
                        ui.label(match colour {
                            Some(c) => t.color(c),
                            None => t,
                        });
                    };
                    cell(ui, p.hole_id.clone());
                    cell(ui, format!("{:.3}", p.residual_mm));
                    cell(ui, format!("{:.3}", p.in_plane_mm));
                    cell(ui, format!("{:+.3}", p.normal_mm));
                    cell(ui, format!("{:.3}", p.sigma_mm));
                    let flag = match (largest, over) {
                        (true, true) => "largest, over",
                        (true, false) => "largest",
                        (false, true) => "over",
                        (false, false) => "",
                    };
                    cell(ui, flag.to_owned());
                    ui.end_row();
                }
            });
    });
}
