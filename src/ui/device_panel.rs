//! The device panel: camera, galvo and rangefinder state from the latest
//! snapshot, and device problems.

use super::context::ViewerContext;
use super::status::StationInfo;
use crate::devices::RangeStatus;
use crate::engine::Snapshot;

/// The page: the devices of the latest snapshot, then the build's facts.
pub fn show(ui: &mut egui::Ui, ctx: &ViewerContext<'_>, info: &StationInfo) {
    if let Some(s) = ctx.snapshot {
        devices(ui, s);
        ui.separator();
    }
    ui.heading("Build");
    for line in info.lines() {
        ui.label(line);
    }
}

/// Draws the device state of a snapshot.
fn devices(ui: &mut egui::Ui, snap: &Snapshot) {
    ui.heading(&snap.facts.station_name);
    egui::Grid::new("devices")
        .num_columns(2)
        .striped(true)
        .show(ui, |ui| {
            for d in &snap.facts.devices {
                ui.label(d.role.name());
                let text = match d.state.reason() {
                    Some(r) => format!("{} · {} · {r}", d.name, super::status_bar::state_text(d)),
                    None => format!("{} · {}", d.name, super::status_bar::state_text(d)),
                };
                ui.colored_label(super::status_bar::state_color(ui, &d.state), text);
                ui.end_row();
            }
            ui.label("Camera");
            match &snap.camera.frame {
                Some(f) => ui.label(format!(
                    "frame {} · {:.1} s · {:.0} fps",
                    f.seq,
                    f.timestamp.as_secs_f64(),
                    snap.camera.fps
                )),
                None => ui.colored_label(super::theme::bad(ui), "no frame yet"),
            };
            ui.end_row();
            ui.label("Galvo");
            match &snap.readings.galvo {
                Some(g) => ui.label(format!(
                    "X {} Y {} · {}",
                    g.commanded.x,
                    g.commanded.y,
                    if g.settled { "settled" } else { "moving" }
                )),
                None => ui.colored_label(super::theme::bad(ui), "lost"),
            };
            ui.end_row();
            ui.label("Range");
            match &snap.readings.range {
                Some(r) => match (r.status, r.distance_mm) {
                    (RangeStatus::Ok, Some(d)) => {
                        ui.label(format!("{d:.1} mm (raw) · strength {}", r.strength))
                    }
                    (s, _) => ui.label(format!("{s:?}")),
                },
                None => ui.colored_label(super::theme::bad(ui), "lost"),
            };
            ui.end_row();
            ui.label("Stage time");
            ui.label(format!("{:.2} ms", snap.timing.frame_ms));
            ui.end_row();
        });
    for h in &snap.notes {
        ui.colored_label(super::theme::bad(ui), h);
    }
    ui.separator();
    egui::Grid::new("tip")
        .num_columns(2)
        .striped(true)
        .show(ui, |ui| {
            ui.label("Scheme");
            ui.label(snap.facts.scheme.name());
            ui.end_row();
            ui.label("Tip");
            match snap.tip() {
                Some(t) => ui.label(format!(
                    "{:.1}, {:.1}, {:.1} mm ± {:.1}",
                    t.tip_in_cam.x,
                    t.tip_in_cam.y,
                    t.tip_in_cam.z,
                    crate::geometry::metrics::sigma_radius(&t.covariance)
                )),
                None => ui.label("—"),
            };
            ui.end_row();
            ui.label("Laser");
            ui.label(if snap.tracking.loop_state.locked {
                "locked"
            } else {
                "seeking"
            });
            ui.end_row();
            ui.label("Arc");
            ui.label(if snap.tracking.arc_on { "ON" } else { "off" });
            ui.end_row();
            ui.label("Hole under the tip");
            ui.label(snap.candidate_hole().unwrap_or("—"));
            ui.end_row();
            ui.label("Last welded");
            ui.strong(snap.work.last_welded.as_deref().unwrap_or("—"));
            ui.end_row();
            ui.label("Progress");
            ui.label(format!("{} / {}", snap.work.welds, snap.total_holes()));
            ui.end_row();
        });
    ui.label("Click the picture to steer the laser spot there (pauses the tracking loop).");
}
