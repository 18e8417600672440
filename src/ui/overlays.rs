//! Overlays on the live view, each toggleable: the laser spot and its
//! search box, the loop's target pixel, the markers (stickers with their
//! order, tags with ids and edges), the tip crosshair with its 2σ ellipse
//! and the nozzle's axis up from it, and the galvo lock state; during a
//! guided camera capture, always, the box where the next view goes with its
//! tilt hint.

use egui::{Color32, Painter, Pos2, Rect, Stroke, Vec2};
use serde::{Deserialize, Serialize};

use crate::engine::Snapshot;

/// Which overlays are drawn (saved with the settings).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(default)]
pub struct Overlays {
    /// The detected laser spot.
    pub spot: bool,
    /// The pixel the galvo aims at.
    pub target: bool,
    /// The torch's fiducial stickers and markers found.
    pub markers: bool,
    /// The tip's crosshair with its 2σ pixel ellipse.
    pub tip: bool,
    /// Whether the galvo is locked on the spot or still seeking.
    pub lock: bool,
}

impl Default for Overlays {
    fn default() -> Self {
        Self {
            spot: true,
            target: true,
            markers: true,
            tip: true,
            lock: true,
        }
    }
}

/// Search box half size around the spot (the loop's ROI), image px.
const SPOT_BOX_PX: f32 = 40.0;

impl Overlays {
    /// The toggles, as checkboxes.
    pub fn menu(&mut self, ui: &mut egui::Ui) {
        ui.checkbox(&mut self.spot, "Laser spot");
        ui.checkbox(&mut self.target, "Target pixel");
        ui.checkbox(&mut self.markers, "Markers");
        ui.checkbox(&mut self.tip, "Tip crosshair");
        ui.checkbox(&mut self.lock, "Galvo lock");
    }

    /// Draws the overlays of `snap` over the picture shown in `rect`.
    pub fn paint(&self, painter: &Painter, rect: Rect, snap: &Snapshot) {
        let Some(frame) = &snap.camera.frame else {
            return;
        };
        let img = &frame.image;
        let to = ImageToScreen {
            min: rect.min,
            sx: rect.width() / img.width.max(1) as f32,
            sy: rect.height() / img.height.max(1) as f32,
        };
        let painter = painter.with_clip_rect(rect);
        if self.markers {
            paint_markers(&painter, &to, snap);
        }
        let ls = &snap.tracking.loop_state;
        if self.target
            && let Some(t) = ls.target
        {
            let c = to.at(t.x, t.y);
            let s = Stroke::new(1.5, Color32::from_rgb(255, 0, 255));
            painter.line_segment([c - Vec2::new(8.0, 8.0), c + Vec2::new(8.0, 8.0)], s);
            painter.line_segment([c - Vec2::new(8.0, -8.0), c + Vec2::new(8.0, -8.0)], s);
        }
        if self.spot
            && let Some(p) = ls.spot
        {
            let c = to.at(p.x, p.y);
            let s = Stroke::new(1.5, Color32::from_rgb(255, 80, 80));
            painter.circle_stroke(c, 6.0, s);
            let half = Vec2::new(SPOT_BOX_PX * to.sx, SPOT_BOX_PX * to.sy);
            painter.rect_stroke(
                Rect::from_center_size(c, half * 2.0),
                0.0,
                Stroke::new(1.0, Color32::from_rgba_unmultiplied(255, 80, 80, 140)),
                egui::StrokeKind::Middle,
            );
        }
        if self.tip
            && let Some(tip) = &snap.tracking.tip
            && let Some((px, cov)) = &tip.pixel
        {
            if let Some(up) = &tip.nozzle_pixel {
                let s = Stroke::new(2.0, Color32::from_rgb(0, 220, 255));
                painter.line_segment([to.at(px.x, px.y), to.at(up.x, up.y)], s);
            }
            paint_tip(&painter, &to, px, cov);
        }
        if let Some(t) = snap.session.guided.as_ref().and_then(|g| g.target.as_ref()) {
            paint_guided_target(&painter, &to, t);
        }
        if self.lock {
            let (text, color) = if ls.locked {
                ("LOCKED", Color32::from_rgb(80, 220, 120))
            } else {
                ("SEEKING", Color32::from_rgb(255, 170, 60))
            };
            painter.text(
                rect.min + Vec2::new(10.0, 10.0),
                egui::Align2::LEFT_TOP,
                format!("galvo {text}"),
                egui::FontId::proportional(16.0),
                color,
            );
        }
    }
}

/// Image pixels (centres) to screen points over the picture's rectangle.
struct ImageToScreen {
    /// The picture's top-left corner on the screen.
    min: Pos2,
    /// Screen points per image pixel, across and down.
    sx: f32,
    sy: f32,
}

impl ImageToScreen {
    fn at(&self, x: f64, y: f64) -> Pos2 {
        self.min + Vec2::new((x as f32 + 0.5) * self.sx, (y as f32 + 0.5) * self.sy)
    }
}

/// The stickers with their order (F1…) and the tags with their ids and x edges.
fn paint_markers(painter: &Painter, to: &ImageToScreen, snap: &Snapshot) {
    let blue = Color32::from_rgb(90, 200, 255);
    if let Some(st) = &snap.tracking.stickers {
        for (k, p) in st.iter().enumerate() {
            let c = to.at(p.x, p.y);
            painter.circle_stroke(c, 9.0, Stroke::new(1.5, blue));
            painter.text(
                c + Vec2::new(11.0, -11.0),
                egui::Align2::LEFT_BOTTOM,
                format!("F{}", k + 1),
                egui::FontId::monospace(12.0),
                blue,
            );
        }
    }
    let green = Color32::from_rgb(120, 255, 120);
    for m in &snap.tracking.tags {
        let c: Vec<Pos2> = m.corners.iter().map(|c| to.at(c[0], c[1])).collect();
        painter.add(egui::Shape::closed_line(c.clone(), Stroke::new(1.5, green)));
        // The tag's x edge (first corner → second) drawn bold.
        painter.line_segment([c[0], c[1]], Stroke::new(3.0, Color32::RED));
        painter.text(
            to.at(m.center[0], m.center[1]),
            egui::Align2::CENTER_CENTER,
            format!("id {}", m.id),
            egui::FontId::monospace(12.0),
            green,
        );
    }
}

/// The guided capture's next target: its box and tilt hint.
fn paint_guided_target(
    painter: &Painter,
    to: &ImageToScreen,
    t: &crate::calibration::guided::TargetBox,
) {
    let colour = Color32::from_rgb(255, 220, 40);
    let rect = Rect::from_min_max(
        to.at(t.min_px[0] - 0.5, t.min_px[1] - 0.5),
        to.at(t.max_px[0] - 0.5, t.max_px[1] - 0.5),
    );
    painter.rect_stroke(
        rect,
        4.0,
        Stroke::new(3.0, colour),
        egui::StrokeKind::Middle,
    );
    painter.text(
        rect.left_top() + Vec2::new(6.0, 6.0),
        egui::Align2::LEFT_TOP,
        format!("next view: {}", t.tilt_hint),
        egui::FontId::proportional(16.0),
        colour,
    );
}

/// The tip's crosshair and the 2σ ellipse of its pixel covariance (px²).
fn paint_tip(
    painter: &Painter,
    to: &ImageToScreen,
    px: &nalgebra::Point2<f64>,
    cov: &nalgebra::Matrix2<f64>,
) {
    let c = to.at(px.x, px.y);
    let s = Stroke::new(2.0, Color32::YELLOW);
    painter.line_segment([c - Vec2::X * 14.0, c + Vec2::X * 14.0], s);
    painter.line_segment([c - Vec2::Y * 14.0, c + Vec2::Y * 14.0], s);
    let e = cov.symmetric_eigen();
    let (a, b) = (
        e.eigenvalues[0].max(0.0).sqrt(),
        e.eigenvalues[1].max(0.0).sqrt(),
    );
    let v = e.eigenvectors.column(0);
    let angle = v[1].atan2(v[0]);
    let points: Vec<Pos2> = (0..48)
        .map(|k| {
            let t = std::f64::consts::TAU * f64::from(k) / 48.0;
            let (x, y) = (2.0 * a * t.cos(), 2.0 * b * t.sin());
            let (cs, sn) = (angle.cos(), angle.sin());
            to.at(px.x + x * cs - y * sn, px.y + x * sn + y * cs)
        })
        .collect();
    painter.add(egui::Shape::closed_line(
        points,
        Stroke::new(1.0, Color32::YELLOW),
    ));
}
