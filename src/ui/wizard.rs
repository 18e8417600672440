//! The calibration wizard (the technician): pick a calibration, read what
//! to do, run it on the station with a progress bar, answer its prompts
//! (Continue) or cancel at any point, see its residuals against the pass
//! threshold (the camera's with every view's error), then save (the previous file kept as `.bak`) or discard.
//! The camera also has a guided capture (`ui/guided_page`): one view at a
//! time, where the engine's target box says, each listed with its error.
//! Numbered steps; nothing is written until Save. Its Verification page
//! (`ui/verify_page`) runs the daily verification.

use super::context::ViewerContext;
use super::verify_page::VerifyPage;
use crate::calibration::guided::GuidedStatus;
use crate::calibration::jobs::{Job, PER_VIEW_HEADING};
use crate::engine::{Command, Event, GuidedCommand};

/// The calibrations the wizard offers, with what the technician prepares.
pub const CHOICES: [(&str, &str); 6] = [
    (
        "Camera",
        "Hold the 13 × 7, 40 mm chessboard in view and move it: a view is taken each time it is still and covers new parts of the picture (24 views; 10 usable ones at least). The lens is then fitted; each parameter's uncertainty, the coverage map and every view's error are shown. Guided capture: take the views one at a time where the box on the live view says; a blurred view is refused, each view is listed with its error and can be removed.",
    ),
    (
        "Rangefinder",
        "Known distances: the laser is ranged against references 0.9–1.5 m away and k, b fitted.",
    ),
    (
        "Galvo",
        "Automatic raster: the plate is set at 0.9, 1.2 and 1.5 m; at each the spot is stepped over an 11 × 9 grid and the beam model fitted.",
    ),
    (
        "Plate",
        "Clear the view of the plate: its plane is ranged and its holes matched to the layout.",
    ),
    (
        "Tool (pivot)",
        "Rest the nozzle in the hole nearest the centre and tilt the torch about it, 24 poses.",
    ),
    (
        "Tool (paper)",
        "The paper's method: rest the nozzle in the hole nearest the centre, 8 poses; the tip is that hole's centre.",
    ),
];

fn job_of(choice: usize) -> Job {
    match choice {
        0 => Job::camera(),
        1 => Job::Range,
        2 => Job::galvo(),
        3 => Job::Plate,
        5 => Job::Tool {
            pivot: false,
            poses: 8,
            hole: None,
            shots: 30,
        },
        _ => Job::tool_pivot(),
    }
}

/// Where the wizard is.
#[derive(Debug, Clone, PartialEq, Default)]
pub enum Stage {
    #[default]
    Choose,
    Running {
        stage: String,
        done: usize,
        total: usize,
        prompt: Option<String>,
    },
    Result {
        pass: bool,
        /// The measured values against the threshold, in words.
        threshold: String,
        summary: Vec<String>,
        /// Why a save did not happen (the result stays on screen).
        note: Option<String>,
    },
    /// Saved: the file, and the calibration report written with it
    /// (`None`: it could not be, and an alarm says why).
    Saved(String, Option<String>),
    Stopped(String),
}

/// The wizard's pages: the calibrations, and the daily verification.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum WizardPage {
    #[default]
    Calibrate,
    Verification,
}

/// The wizard's state (it mirrors the engine's events; the engine owns the job).
#[derive(Debug, Default)]
pub struct Wizard {
    pub choice: usize,
    pub stage: Stage,
    /// The page shown.
    pub page: WizardPage,
    /// The Verification page.
    pub verification: VerifyPage,
}

impl Wizard {
    /// Opens the Verification page and starts a check (the command
    /// returned goes to the engine).
    pub fn start_verification(&mut self) -> Command {
        self.page = WizardPage::Verification;
        self.verification.start()
    }

    /// Follows the engine's calibration and verification events.
    pub fn on_event(&mut self, e: &Event) {
        if VerifyPage::wants(e) {
            self.verification.on_event(e);
            return;
        }
        match e {
            Event::CalibrationProgress {
                stage, done, total, ..
            } => {
                self.stage = Stage::Running {
                    stage: stage.clone(),
                    done: *done,
                    total: *total,
                    prompt: None,
                }
            }
            Event::CalibrationPrompt { text, .. } => match &mut self.stage {
                Stage::Running { prompt, .. } => *prompt = Some(text.clone()),
                _ => {
                    self.stage = Stage::Running {
                        stage: "waiting for the technician".into(),
                        done: 0,
                        total: 0,
                        prompt: Some(text.clone()),
                    }
                }
            },
            Event::CalibrationFinished {
                pass,
                threshold,
                measured,
                summary,
                ..
            } => {
                self.stage = Stage::Result {
                    pass: *pass,
                    threshold: crate::calibration::jobs::verdict(measured, threshold),
                    summary: summary.clone(),
                    note: None,
                }
            }
            Event::CalibrationFailed { reason, .. } => match &mut self.stage {
                // A refused or failed save keeps the result on screen.
                Stage::Result { note, .. } => *note = Some(reason.clone()),
                _ => self.stage = Stage::Stopped(reason.clone()),
            },
            Event::CalibrationSaved { path, report, .. } => {
                self.stage = Stage::Saved(path.clone(), report.clone());
            }
            _ => {}
        }
    }

    /// Draws the wizard and sends its commands to the engine.
    pub fn show(&mut self, ui: &mut egui::Ui, ctx: &ViewerContext<'_>) {
        ui.horizontal(|ui| {
            ui.selectable_value(&mut self.page, WizardPage::Calibrate, "Calibrate");
            ui.selectable_value(&mut self.page, WizardPage::Verification, "Verification");
        });
        ui.separator();
        let guided = ctx.snapshot.and_then(|s| s.session.guided.as_deref());
        let commands = match self.page {
            WizardPage::Calibrate => self.draw(ui, guided),
            WizardPage::Verification => self.verification.draw(ui),
        };
        for c in commands {
            ctx.send(c);
        }
    }

    /// Draws the wizard (`guided`: the engine's guided capture, while one
    /// runs); returns the commands for the engine.
    fn draw(&mut self, ui: &mut egui::Ui, guided: Option<&GuidedStatus>) -> Vec<Command> {
        let mut out = Vec::new();
        let step = |ui: &mut egui::Ui, n: u32, text: &str, now: bool| {
            let t = egui::RichText::new(format!("{n}. {text}"));
            ui.label(if now { t.strong() } else { t.weak() });
        };
        let at = match self.stage {
            Stage::Choose | Stage::Stopped(_) => 1,
            Stage::Running { .. } => 2,
            Stage::Result { .. } => 3,
            Stage::Saved(..) => 4,
        };
        step(ui, 1, "Choose the calibration and prepare", at == 1);
        step(ui, 2, "Run it on the station", at == 2);
        step(ui, 3, "Check the result against its threshold", at == 3);
        step(
            ui,
            4,
            "Save (the previous file is kept as .bak) or discard",
            at == 4,
        );
        ui.separator();
        if let Some(g) = guided
            && !matches!(self.stage, Stage::Running { .. } | Stage::Result { .. })
        {
            super::guided_page::show(ui, g, &mut out);
            return out;
        }
        match &self.stage {
            Stage::Choose | Stage::Stopped(_) | Stage::Saved(..) => {
                if let Stage::Stopped(r) = &self.stage {
                    ui.colored_label(super::theme::bad(ui), format!("Stopped: {r}"));
                }
                if let Stage::Saved(p, report) = &self.stage {
                    ui.colored_label(
                        super::theme::good(ui),
                        format!("Saved to {p}; it is in force."),
                    );
                    match report {
                        Some(r) => ui.label(format!("Calibration report: {r}")),
                        None => ui.colored_label(
                            super::theme::bad(ui),
                            "The calibration report was not written (see the alarm).",
                        ),
                    };
                }
                for (i, (name, _)) in CHOICES.iter().enumerate() {
                    ui.radio_value(&mut self.choice, i, *name);
                }
                ui.label(CHOICES[self.choice.min(CHOICES.len() - 1)].1);
                ui.horizontal(|ui| {
                    if ui.button("Start").clicked() {
                        out.push(Command::Calibrate(job_of(self.choice)));
                        self.stage = Stage::Running {
                            stage: "starting".into(),
                            done: 0,
                            total: 0,
                            prompt: None,
                        };
                    }
                    if self.choice == 0
                        && ui
                            .button("Guided capture")
                            .on_hover_text(
                                "Take the views one at a time, where the target box says",
                            )
                            .clicked()
                    {
                        out.push(Command::Guided(GuidedCommand::Start));
                        self.stage = Stage::Choose;
                    }
                });
            }
            Stage::Running {
                stage,
                done,
                total,
                prompt,
            } => {
                super::job_progress::show(ui, stage, *done, *total, prompt.as_deref(), &mut out);
            }
            Stage::Result {
                pass,
                threshold,
                summary,
                note,
            } => {
                let discard = result(ui, *pass, threshold, note.as_deref(), &mut out);
                if discard {
                    self.stage = Stage::Choose;
                } else {
                    show_summary(ui, summary);
                }
            }
        }
        out
    }
}

/// A job's result lines under the verdict, scrolled; a camera job's
/// per-view errors (after [`PER_VIEW_HEADING`]) in their own section.
fn show_summary(ui: &mut egui::Ui, summary: &[String]) {
    let split = summary
        .iter()
        .position(|l| l == PER_VIEW_HEADING)
        .unwrap_or(summary.len());
    egui::ScrollArea::vertical().show(ui, |ui| {
        for l in &summary[..split] {
            ui.monospace(l);
        }
        let views = summary.get(split + 1..).unwrap_or_default();
        if !views.is_empty() {
            egui::CollapsingHeader::new(format!("Per-view errors ({} views)", views.len()))
                .default_open(true)
                .show(ui, |ui| {
                    for l in views {
                        ui.monospace(l);
                    }
                });
        }
    });
}

/// A finished job's verdict: its note, pass or fail, Save or Discard
/// (pushed to `out`); true when discarded.
fn result(
    ui: &mut egui::Ui,
    pass: bool,
    threshold: &str,
    note: Option<&str>,
    out: &mut Vec<Command>,
) -> bool {
    if let Some(n) = note {
        ui.colored_label(super::theme::bad(ui), n);
    }
    if pass {
        ui.colored_label(super::theme::good(ui), format!("PASS ({threshold})"));
    } else {
        ui.colored_label(super::theme::bad(ui), format!("FAIL ({threshold})"));
    }
    let mut discard = false;
    ui.horizontal(|ui| {
        if pass && ui.button("Save").clicked() {
            out.push(Command::SaveCalibration { force: false });
        }
        if !pass && ui.button("Save anyway").clicked() {
            out.push(Command::SaveCalibration { force: true });
        }
        discard = ui.button("Discard").clicked();
    });
    if discard {
        out.push(Command::DiscardCalibration);
    }
    discard
}
