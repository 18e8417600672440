//! The status bar: each device (connected / lost), camera rate, engine
//! time per stage, the scheme in force, the calibration in force and its
//! age, and the arc indicator.

use crate::engine::Snapshot;

/// Draws the bar for `snap` (and the calibration lines of the build info).
pub fn show(ui: &mut egui::Ui, snap: &Snapshot, calibration: &[String]) {
    ui.horizontal_wrapped(|ui| {
        let lost = |name: &str| snap.health.iter().any(|h| h.starts_with(name));
        for (role, ok) in [
            ("camera", true),
            ("galvo", snap.galvo.is_some() && !lost("galvo")),
            ("rangefinder", snap.range.is_some()),
        ] {
            let color = if ok {
                egui::Color32::from_rgb(80, 200, 120)
            } else {
                egui::Color32::from_rgb(240, 80, 70)
            };
            let (r, _) = ui.allocate_exact_size(egui::Vec2::splat(10.0), egui::Sense::hover());
            ui.painter().circle_filled(r.center(), 5.0, color);
            ui.label(format!("{role} {}", if ok { "connected" } else { "LOST" }));
        }
        ui.separator();
        ui.label(format!("{:.0} fps", snap.fps));
        ui.separator();
        let stages: Vec<String> = snap
            .timings
            .iter()
            .map(|(n, ms)| format!("{n} {ms:.1}"))
            .collect();
        ui.label(format!(
            "engine {:.1} ms ({})",
            snap.frame_ms,
            stages.join(" · ")
        ));
        ui.separator();
        ui.label(format!("scheme {}", snap.scheme.name()));
        ui.label(&snap.spot_detector);
        ui.separator();
        let arc = if snap.arc_on {
            egui::RichText::new(" ARC ON ")
                .strong()
                .background_color(egui::Color32::from_rgb(255, 140, 0))
                .color(egui::Color32::BLACK)
        } else {
            egui::RichText::new(" arc off ")
        };
        ui.label(arc);
    });
    if !calibration.is_empty() {
        ui.horizontal_wrapped(|ui| {
            ui.label("Calibration:");
            for c in calibration {
                ui.small(c);
            }
        });
    }
}
