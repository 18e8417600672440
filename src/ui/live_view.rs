//! The live camera view: one texture reused every frame (its pixels
//! replaced in place, the RGB buffer reused), scaled to fit, with the
//! overlays on top; a click asks the engine to steer the beam there.

use egui::{ColorImage, TextureHandle, TextureOptions};
use nalgebra::Point2;

use super::overlays::Overlays;
use crate::engine::Snapshot;

/// Live view state: the texture and the frame it shows.
#[derive(Default)]
pub struct LiveView {
    texture: Option<TextureHandle>,
    shown_seq: Option<u64>,
    rgb: Vec<u8>,
}

impl LiveView {
    /// Draws the latest frame; returns the image pixel the user clicked.
    pub fn show(
        &mut self,
        ui: &mut egui::Ui,
        snap: &Snapshot,
        overlays: &Overlays,
    ) -> Option<Point2<f64>> {
        let frame = snap.camera.frame.as_ref()?;
        let img = &frame.image;
        if self.shown_seq != Some(frame.seq) {
            self.rgb.clear();
            self.rgb.reserve(img.data.len());
            for px in img.data.chunks_exact(3) {
                self.rgb.extend_from_slice(&[px[2], px[1], px[0]]);
            }
            let color = ColorImage::from_rgb([img.width as usize, img.height as usize], &self.rgb);
            match &mut self.texture {
                Some(t) => t.set(color, TextureOptions::LINEAR),
                None => {
                    self.texture = Some(ui.ctx().load_texture(
                        "live-view",
                        color,
                        TextureOptions::LINEAR,
                    ))
                }
            }
            self.shown_seq = Some(frame.seq);
        }
        let texture = self.texture.as_ref()?;
        let avail = ui.available_size();
        let aspect = img.width as f32 / img.height as f32;
        let size = if avail.x / avail.y > aspect {
            egui::vec2(avail.y * aspect, avail.y)
        } else {
            egui::vec2(avail.x, avail.x / aspect)
        };
        // A stale frame is greyed and says since when (a replay's frame
        // stays while it is paused: that is not stale).
        let tint = if snap.camera.fresh || is_recent(snap) || snap.session.replay.is_some() {
            egui::Color32::WHITE
        } else {
            egui::Color32::from_gray(90)
        };
        let response = ui.add(
            egui::Image::new(texture)
                .fit_to_exact_size(size)
                .tint(tint)
                .sense(egui::Sense::click()),
        );
        overlays.paint(ui.painter(), response.rect, snap);
        if tint != egui::Color32::WHITE {
            let since = snap
                .camera
                .received
                .map(super::status_bar::clock_time)
                .unwrap_or_default();
            ui.painter().text(
                response.rect.center(),
                egui::Align2::CENTER_CENTER,
                format!("NO NEW FRAME since {since}"),
                egui::FontId::proportional(36.0),
                egui::Color32::from_rgb(255, 90, 80),
            );
        }
        if response.clicked()
            && let Some(pos) = response.interact_pointer_pos()
        {
            let r = response.rect;
            let u = (pos.x - r.min.x) / r.width() * img.width as f32;
            let v = (pos.y - r.min.y) / r.height() * img.height as f32;
            return Some(Point2::new(f64::from(u) - 0.5, f64::from(v) - 0.5));
        }
        None
    }
}

/// The frame is less than half a second old (a heartbeat between frames).
fn is_recent(snap: &Snapshot) -> bool {
    snap.camera
        .received
        .and_then(|t| t.elapsed().ok())
        .is_some_and(|d| d < std::time::Duration::from_millis(500))
}
