//! A station job's progress as the wizard pages draw it: what it does now,
//! a bar, the technician's prompt with Continue, and Cancel. A leaf of
//! `ui`, shared by the calibration and verification pages.

use crate::engine::Command;

/// Draws a running job's progress; pushes Continue or Cancel to `out`
/// when clicked.
pub fn show(
    ui: &mut egui::Ui,
    stage: &str,
    done: usize,
    total: usize,
    prompt: Option<&str>,
    out: &mut Vec<Command>,
) {
    ui.label(format!("Now: {stage}"));
    let f = if total > 0 {
        done as f32 / total as f32
    } else {
        0.0
    };
    ui.add(egui::ProgressBar::new(f).show_percentage());
    if let Some(p) = prompt {
        ui.strong(p);
        if ui.button("Continue").clicked() {
            out.push(Command::Continue);
        }
    }
    if ui.button("Cancel").clicked() {
        out.push(Command::CancelCalibration);
    }
}
