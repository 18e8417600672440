//! The hole map: the tube-sheet layout to scale, each hole coloured by its
//! state (welded, not yet, the candidate under the tip, next in sequence),
//! the last welded hole's index large, progress; zoom (wheel), pan (drag),
//! fit (double-click or the button). Holes outside the view are skipped and
//! labels are drawn only when they are large enough to read, so a
//! 10 000-hole sheet stays smooth.

use egui::{Align2, Color32, FontId, Pos2, Sense, Stroke, Vec2};

use super::context::ViewerContext;
use crate::engine::HoleMapState;

/// Fill of a welded hole.
pub const WELDED: Color32 = Color32::from_rgb(60, 170, 90);
/// Fill of a hole not yet welded.
pub const OPEN: Color32 = Color32::from_rgb(95, 100, 110);
/// Fill of the hole under the tip.
pub const CANDIDATE: Color32 = Color32::from_rgb(255, 200, 40);
/// Fill of the next hole in the welding sequence.
pub const NEXT: Color32 = Color32::from_rgb(80, 150, 255);
/// Fill of the hole welded last (and its id in the header).
pub const LAST: Color32 = Color32::from_rgb(255, 90, 60);

/// The map's view: centre of the view in plate mm and pixels per mm.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HoleMapView {
    /// Centre of the view, plate frame, mm.
    pub center_mm: Vec2,
    /// Zoom: screen points per plate millimetre.
    pub px_per_mm: f32,
    /// Fit the layout into the panel on the next frame.
    pub fit: bool,
}

impl Default for HoleMapView {
    fn default() -> Self {
        Self {
            center_mm: Vec2::ZERO,
            px_per_mm: 1.0,
            fit: true,
        }
    }
}

/// What the map drew, for tests and the frame timer.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct HoleMapStats {
    /// Holes drawn (inside the panel).
    pub drawn: usize,
    /// Hole ids drawn (large enough to read).
    pub labels: usize,
}

/// One frame of the map of `state` (`candidate` under the tip) in a
/// `size` window, laid out and tessellated into triangles as a screen
/// would get it, without one (the
/// `ylgs bench` stage `hole_map_frame_<n>_ms`). Returns what was drawn and
/// the triangles' vertex count.
pub fn headless_frame(
    ctx: &egui::Context,
    view: &mut HoleMapView,
    state: &HoleMapState,
    candidate: Option<usize>,
    size: Vec2,
) -> (HoleMapStats, usize) {
    let input = egui::RawInput {
        screen_rect: Some(egui::Rect::from_min_size(Pos2::ZERO, size)),
        ..Default::default()
    };
    let mut stats = HoleMapStats::default();
    let out = ctx.run_ui(input, |ui| {
        stats = view.show(ui, state, candidate);
    });
    let primitives = ctx.tessellate(out.shapes, out.pixels_per_point);
    let vertices = primitives
        .iter()
        .map(|p| match &p.primitive {
            egui::epaint::Primitive::Mesh(m) => m.vertices.len(),
            egui::epaint::Primitive::Callback(_) => 0,
        })
        .sum();
    (stats, vertices)
}

impl HoleMapView {
    /// The page: the map of the snapshot's layout, or why there is none.
    pub fn page(&mut self, ui: &mut egui::Ui, ctx: &ViewerContext<'_>) {
        let snap = ctx.snapshot;
        match snap.and_then(|s| s.work.holes.as_ref()) {
            Some(h) => {
                let candidate = snap.and_then(|s| s.candidate.as_ref()).map(|c| c.index);
                self.show(ui, h, candidate);
            }
            None => {
                ui.label("No layout loaded: import one on the Layout page.");
            }
        }
    }

    /// Draws the map of `state` filling `ui`'s remaining space, the hole
    /// at index `candidate` under the tip.
    pub fn show(
        &mut self,
        ui: &mut egui::Ui,
        state: &HoleMapState,
        candidate: Option<usize>,
    ) -> HoleMapStats {
        self.header(ui, state);
        legend(ui);
        let size = ui.available_size().max(Vec2::splat(50.0));
        let (response, painter) = ui.allocate_painter(size, Sense::click_and_drag());
        let rect = response.rect;
        painter.rect_filled(rect, 4.0, ui.visuals().extreme_bg_color);
        self.navigate(ui, &response, state);
        let painter = painter.with_clip_rect(rect);
        let stats = self.draw_holes(&painter, rect, state, candidate);
        if state.layout.holes.is_empty() {
            painter.text(
                rect.center(),
                Align2::CENTER_CENTER,
                "the layout has no holes",
                FontId::proportional(14.0),
                Color32::GRAY,
            );
        }
        stats
    }

    /// The line above the map: the hole welded last in large type, the
    /// progress, and the Fit button.
    fn header(&mut self, ui: &mut egui::Ui, state: &HoleMapState) {
        ui.horizontal(|ui| {
            ui.label(egui::RichText::new("Last welded").strong());
            let last = state
                .last_welded
                .and_then(|i| state.layout.holes.get(i))
                .map_or("—".to_owned(), |h| h.id.clone());
            ui.label(egui::RichText::new(last).size(40.0).strong().color(LAST));
            ui.separator();
            ui.label(
                egui::RichText::new(format!(
                    "{} / {}",
                    state.welded_count(),
                    state.layout.holes.len()
                ))
                .size(22.0),
            )
            .on_hover_text("holes welded / holes in the layout");
            ui.separator();
            if ui.button("Fit").clicked() {
                self.fit = true;
            }
        });
    }

    /// Fit (asked for, or a double click), pan (drag) and zoom (scroll).
    fn navigate(&mut self, ui: &egui::Ui, response: &egui::Response, state: &HoleMapState) {
        let rect = response.rect;
        if self.fit || response.double_clicked() {
            let r = state.layout.extent_radius_mm().max(10.0) as f32;
            self.center_mm = Vec2::ZERO;
            self.px_per_mm = 0.95 * rect.width().min(rect.height()) / (2.0 * r);
            self.fit = false;
        }
        if response.dragged() {
            self.center_mm -= response.drag_delta() / self.px_per_mm * Vec2::new(1.0, -1.0);
        }
        if response.hovered() {
            let scroll = ui.input(|i| i.smooth_scroll_delta.y);
            if scroll != 0.0 {
                self.px_per_mm = (self.px_per_mm * (scroll / 200.0).exp()).clamp(0.01, 200.0);
            }
        }
    }

    /// Every hole inside `rect` in its state's colour, with its id where it
    /// is large enough to read.
    fn draw_holes(
        &self,
        painter: &egui::Painter,
        rect: egui::Rect,
        state: &HoleMapState,
        candidate: Option<usize>,
    ) -> HoleMapStats {
        // Plate x to the right, plate y up.
        let to_screen = |x: f64, y: f64| -> Pos2 {
            rect.center()
                + Vec2::new(
                    (x as f32 - self.center_mm.x) * self.px_per_mm,
                    -(y as f32 - self.center_mm.y) * self.px_per_mm,
                )
        };
        let mut stats = HoleMapStats::default();
        let visible = rect.expand(20.0);
        for (i, h) in state.layout.holes.iter().enumerate() {
            let p = to_screen(h.x_mm, h.y_mm);
            if !visible.contains(p) {
                continue;
            }
            let d = if h.diameter_mm > 0.0 {
                h.diameter_mm
            } else {
                10.0
            };
            let r = (d as f32 / 2.0 * self.px_per_mm).max(1.5);
            painter.circle_filled(p, r, fill_of(state, candidate, i));
            if candidate == Some(i) {
                painter.circle_stroke(p, r + 3.0, Stroke::new(2.0, CANDIDATE));
            }
            stats.drawn += 1;
            if r >= 9.0 {
                painter.text(
                    p,
                    Align2::CENTER_CENTER,
                    &h.id,
                    FontId::proportional((r * 0.8).min(14.0)),
                    Color32::BLACK,
                );
                stats.labels += 1;
            }
        }
        stats
    }
}

/// The colours' legend.
fn legend(ui: &mut egui::Ui) {
    ui.horizontal(|ui| {
        for (c, name) in [
            (WELDED, "welded"),
            (OPEN, "not welded"),
            (CANDIDATE, "under the tip"),
            (NEXT, "next in sequence"),
            (LAST, "last welded"),
        ] {
            let (r, _) = ui.allocate_exact_size(Vec2::splat(10.0), Sense::hover());
            ui.painter().circle_filled(r.center(), 5.0, c);
            ui.small(name);
        }
    });
}

/// Hole `i`'s fill: last welded, under the tip (`candidate`), welded,
/// next, or open.
fn fill_of(state: &HoleMapState, candidate: Option<usize>, i: usize) -> Color32 {
    let welded = state.welded.get(i).copied().unwrap_or(false);
    if state.last_welded == Some(i) {
        LAST
    } else if candidate == Some(i) {
        CANDIDATE
    } else if welded {
        WELDED
    } else if state.next == Some(i) {
        NEXT
    } else {
        OPEN
    }
}
