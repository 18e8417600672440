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
        let img = &snap.frame.image;
        if self.shown_seq != Some(snap.frame.seq) {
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
            self.shown_seq = Some(snap.frame.seq);
        }
        let texture = self.texture.as_ref()?;
        let avail = ui.available_size();
        let aspect = img.width as f32 / img.height as f32;
        let size = if avail.x / avail.y > aspect {
            egui::vec2(avail.y * aspect, avail.y)
        } else {
            egui::vec2(avail.x, avail.x / aspect)
        };
        let response = ui.add(
            egui::Image::new(texture)
                .fit_to_exact_size(size)
                .sense(egui::Sense::click()),
        );
        overlays.paint(ui.painter(), response.rect, snap);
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
