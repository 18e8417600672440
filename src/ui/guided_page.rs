//! The camera wizard's guided capture: where the next view goes (the box
//! is also drawn on the live view), why a shot was refused, every view
//! kept with its reprojection error and a Remove button, Undo, the fit's
//! RMS and standard deviations, and the coverage heatmap and the
//! projection-uncertainty map drawn with the target on them. It shows the
//! engine's status from the snapshot and sends `Command::Guided` steps.

use egui::{Color32, Rect, Stroke, Vec2};

use crate::calibration::camera::MIN_VIEWS;
use crate::calibration::guided::{GuidedStatus, TargetBox};
use crate::engine::{Command, GuidedCommand};

/// Width of each map, points.
const MAP_WIDTH: f32 = 300.0;

/// Draws the guided capture; pushes its commands to `out`.
pub fn show(ui: &mut egui::Ui, g: &GuidedStatus, out: &mut Vec<Command>) {
    ui.heading(format!("Guided capture — views kept: {}", g.views.len()));
    if let Some(t) = &g.target {
        ui.label(format!(
            "Next view: inside the yellow box on the live view, {} ({}).",
            t.tilt_hint, t.why
        ));
    }
    if let Some(r) = &g.refused {
        ui.colored_label(super::theme::bad(ui), format!("Refused: {r}"));
    }
    buttons(ui, g, out);
    match (g.rms_px, &g.std) {
        (Some(rms), Some(s)) => {
            ui.monospace(format!(
                "RMS {rms:.4} px over {} views; σ fx {:.2} fy {:.2} cx {:.2} cy {:.2} px",
                g.views.len(),
                s.fx,
                s.fy,
                s.cx,
                s.cy
            ));
        }
        _ => {
            if let Some(n) = &g.fit_note {
                ui.label(format!("No fit yet: {n}."));
            }
        }
    }
    ui.horizontal(|ui| {
        ui.vertical(|ui| {
            ui.label("Coverage (corners per cell)");
            coverage_map(ui, g);
        });
        ui.vertical(|ui| match &g.uncertainty {
            Some(u) => {
                let least = u
                    .sigma_px
                    .iter()
                    .flatten()
                    .copied()
                    .filter(|s| s.is_finite())
                    .fold(u.worst_px, f64::min);
                ui.label(format!(
                    "Projection uncertainty (1σ px, {least:.3} dark to {:.3} yellow; {:.3} at the centre)",
                    u.worst_px, u.centre_px
                ));
                let span = (u.worst_px - least).max(1e-9);
                map(ui, g, &u.sigma_px, |s| (s - least) / span, |s| format!("{s:.2}"));
            }
            None => {
                ui.label("Projection uncertainty: after the first fit");
            }
        });
    });
    views(ui, g, out);
}

/// Take, Take shaken (simulated), Undo, Finish, Cancel.
fn buttons(ui: &mut egui::Ui, g: &GuidedStatus, out: &mut Vec<Command>) {
    ui.horizontal(|ui| {
        if ui.button("Take view").clicked() {
            out.push(Command::Guided(GuidedCommand::Take));
        }
        if g.simulated
            && ui
                .button("Take view (hand shaking)")
                .on_hover_text("The simulated technician's hand moves during the exposure")
                .clicked()
        {
            out.push(Command::Guided(GuidedCommand::TakeShaken));
        }
        if ui
            .add_enabled(!g.views.is_empty(), egui::Button::new("Undo last view"))
            .clicked()
        {
            out.push(Command::Guided(GuidedCommand::Undo));
        }
        let enough = g.views.len() >= MIN_VIEWS && g.rms_px.is_some();
        if ui
            .add_enabled(enough, egui::Button::new("Finish"))
            .on_disabled_hover_text(format!("{MIN_VIEWS} views at least"))
            .clicked()
        {
            out.push(Command::Guided(GuidedCommand::Finish));
        }
        if ui.button("Cancel capture").clicked() {
            out.push(Command::Guided(GuidedCommand::Cancel));
        }
    });
}

/// Every view kept: its error, corners, edge width and a Remove button.
fn views(ui: &mut egui::Ui, g: &GuidedStatus, out: &mut Vec<Command>) {
    egui::ScrollArea::vertical()
        .id_salt("guided-views")
        .show(ui, |ui| {
            egui::Grid::new("guided-view-list")
                .striped(true)
                .show(ui, |ui| {
                    for h in ["view", "error", "corners", "edges", ""] {
                        ui.strong(h);
                    }
                    ui.end_row();
                    for (i, v) in g.views.iter().enumerate() {
                        ui.monospace(&v.name);
                        let error = match (v.error_px, v.used) {
                            (Some(e), true) => format!("{e:.3} px"),
                            (Some(e), false) => format!("{e:.3} px (outlier)"),
                            (None, _) => "–".to_owned(),
                        };
                        ui.monospace(error);
                        ui.monospace(v.corners.to_string());
                        ui.monospace(format!("{:.2} px", v.edge_width_px));
                        if ui.button(format!("Remove {}", v.name)).clicked() {
                            out.push(Command::Guided(GuidedCommand::Remove(i)));
                        }
                        ui.end_row();
                    }
                });
        });
}

fn coverage_map(ui: &mut egui::Ui, g: &GuidedStatus) {
    let most = g
        .coverage_grid
        .iter()
        .flatten()
        .copied()
        .max()
        .unwrap_or(0)
        .max(1) as f64;
    let cells: Vec<Vec<f64>> = g
        .coverage_grid
        .iter()
        .map(|r| r.iter().map(|n| *n as f64).collect())
        .collect();
    map(ui, g, &cells, |n| n / most, |n| format!("{n:.0}"));
}

/// A heat colour for `t` in 0…1: dark blue, through green, to yellow.
fn heat(t: f64) -> Color32 {
    let t = t.clamp(0.0, 1.0) as f32;
    let lerp = |a: f32, b: f32, s: f32| (a + (b - a) * s) as u8;
    if t < 0.5 {
        let s = t * 2.0;
        Color32::from_rgb(
            lerp(20.0, 30.0, s),
            lerp(30.0, 170.0, s),
            lerp(110.0, 90.0, s),
        )
    } else {
        let s = (t - 0.5) * 2.0;
        Color32::from_rgb(
            lerp(30.0, 250.0, s),
            lerp(170.0, 220.0, s),
            lerp(90.0, 40.0, s),
        )
    }
}

/// A grid of cells over the picture's shape, coloured by `scale` (0…1),
/// each labelled, with the target box on top.
fn map(
    ui: &mut egui::Ui,
    g: &GuidedStatus,
    cells: &[Vec<f64>],
    scale: impl Fn(f64) -> f64,
    label: impl Fn(f64) -> String,
) {
    let aspect = g.height_px.max(1) as f32 / g.width_px.max(1) as f32;
    let (rect, _) = ui.allocate_exact_size(
        Vec2::new(MAP_WIDTH, MAP_WIDTH * aspect),
        egui::Sense::hover(),
    );
    let painter = ui.painter_at(rect);
    let rows = cells.len().max(1);
    for (r, row) in cells.iter().enumerate() {
        let cols = row.len().max(1);
        let (cw, ch) = (rect.width() / cols as f32, rect.height() / rows as f32);
        for (c, v) in row.iter().enumerate() {
            let cell = Rect::from_min_size(
                rect.min + Vec2::new(c as f32 * cw, r as f32 * ch),
                Vec2::new(cw, ch),
            );
            let fill = if v.is_finite() {
                heat(scale(*v))
            } else {
                Color32::DARK_GRAY
            };
            painter.rect_filled(cell.shrink(0.5), 0.0, fill);
            if cols <= 8 {
                painter.text(
                    cell.center(),
                    egui::Align2::CENTER_CENTER,
                    label(*v),
                    egui::FontId::monospace(10.0),
                    Color32::WHITE,
                );
            }
        }
    }
    if let Some(t) = &g.target {
        paint_target(&painter, rect, g, t);
    }
}

fn paint_target(painter: &egui::Painter, rect: Rect, g: &GuidedStatus, t: &TargetBox) {
    let (sx, sy) = (
        rect.width() / g.width_px.max(1) as f32,
        rect.height() / g.height_px.max(1) as f32,
    );
    let at = |p: [f64; 2]| rect.min + Vec2::new(p[0] as f32 * sx, p[1] as f32 * sy);
    painter.rect_stroke(
        Rect::from_min_max(at(t.min_px), at(t.max_px)),
        2.0,
        Stroke::new(2.0, Color32::from_rgb(255, 220, 40)),
        egui::StrokeKind::Middle,
    );
}
