//! The device panel: camera, galvo and rangefinder state from the latest
//! snapshot, and device problems.

use crate::devices::RangeStatus;
use crate::engine::Snapshot;

/// Draws the device state of a snapshot.
pub fn show(ui: &mut egui::Ui, snap: &Snapshot) {
    ui.heading(&snap.station_name);
    egui::Grid::new("devices")
        .num_columns(2)
        .striped(true)
        .show(ui, |ui| {
            ui.label("Camera");
            ui.label(format!(
                "frame {} · {:.1} s · {:.0} fps",
                snap.frame.seq,
                snap.frame.timestamp.as_secs_f64(),
                snap.fps
            ));
            ui.end_row();
            ui.label("Galvo");
            match &snap.galvo {
                Some(g) => ui.label(format!(
                    "X {} Y {} · {}",
                    g.commanded.x,
                    g.commanded.y,
                    if g.settled { "settled" } else { "moving" }
                )),
                None => ui.colored_label(egui::Color32::LIGHT_RED, "lost"),
            };
            ui.end_row();
            ui.label("Range");
            match &snap.range {
                Some(r) => match (r.status, r.distance_mm) {
                    (RangeStatus::Ok, Some(d)) => {
                        ui.label(format!("{d:.1} mm (raw) · strength {}", r.strength))
                    }
                    (s, _) => ui.label(format!("{s:?}")),
                },
                None => ui.colored_label(egui::Color32::LIGHT_RED, "lost"),
            };
            ui.end_row();
            ui.label("Stage time");
            ui.label(format!("{:.2} ms", snap.frame_ms));
            ui.end_row();
        });
    for h in &snap.health {
        ui.colored_label(egui::Color32::LIGHT_RED, h);
    }
    ui.separator();
    ui.label("Click the picture to steer the laser spot there (nominal calibration, plate depth).");
    ui.label("Tip localization is not running yet: this view shows the raw station.");
}
