//! The status bar: each device role's typed state (connected, simulated,
//! reconnecting or lost since a time), camera rate, engine time per stage,
//! the scheme in force, the arc indicator, and the calibrations in force
//! (the engine's, so current after a Save).

use crate::engine::{DeviceState, DeviceStatus, Snapshot};

/// Green for a device that answers, amber while reconnecting, red when
/// lost (in the shades of the theme in force).
pub fn state_color(ui: &egui::Ui, state: &DeviceState) -> egui::Color32 {
    match state {
        DeviceState::Simulated | DeviceState::Connected => super::theme::good(ui),
        DeviceState::Reconnecting { .. } => super::theme::warn(ui),
        DeviceState::Lost { .. } => super::theme::bad(ui),
    }
}

/// A wall-clock time as local HH:MM:SS (UTC when the offset is unknown).
pub fn clock_time(t: std::time::SystemTime) -> String {
    let s = t
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_secs());
    format!("{:02}:{:02}:{:02}", (s / 3600) % 24, (s / 60) % 60, s % 60)
}

/// One role's state in words ("camera LOST since 14:03:05: …").
pub fn state_text(d: &DeviceStatus) -> String {
    let role = d.role.name();
    match &d.state {
        DeviceState::Simulated => format!("{role} simulated"),
        DeviceState::Connected => format!("{role} connected"),
        DeviceState::Reconnecting { since, .. } => {
            format!("{role} RECONNECTING since {}", clock_time(*since))
        }
        DeviceState::Lost { since, .. } => format!("{role} LOST since {}", clock_time(*since)),
    }
}

/// Draws the bar for `snap`.
pub fn show(ui: &mut egui::Ui, snap: &Snapshot) {
    ui.horizontal_wrapped(|ui| {
        for d in &snap.facts.devices {
            let (r, _) = ui.allocate_exact_size(egui::Vec2::splat(10.0), egui::Sense::hover());
            let color = state_color(ui, &d.state);
            ui.painter().circle_filled(r.center(), 5.0, color);
            let text = egui::RichText::new(state_text(d));
            let label = match d.state {
                DeviceState::Simulated | DeviceState::Connected => ui.label(text),
                _ => ui.label(text.strong().color(color)),
            };
            if let Some(reason) = d.state.reason() {
                label.on_hover_text(format!("{}: {reason}", d.name));
            }
        }
        ui.separator();
        ui.label(format!("{:.0} fps", snap.camera.fps));
        ui.separator();
        let stages: Vec<String> = snap
            .timing
            .stages
            .iter()
            .map(|(n, ms)| format!("{n} {ms:.1}"))
            .collect();
        if stages.is_empty() {
            ui.label(format!("engine {:.1} ms", snap.timing.frame_ms));
        } else {
            ui.label(format!(
                "engine {:.1} ms ({})",
                snap.timing.frame_ms,
                stages.join(" · ")
            ));
        }
        ui.separator();
        ui.label(format!("scheme {}", snap.facts.scheme.name()));
        ui.label(&snap.facts.spot_detector);
        ui.separator();
        let arc = if snap.tracking.arc_on {
            egui::RichText::new(" ARC ON ")
                .strong()
                .background_color(egui::Color32::from_rgb(255, 140, 0))
                .color(egui::Color32::BLACK)
        } else {
            egui::RichText::new(" arc off ")
        };
        ui.label(arc);
        if let Some(r) = &snap.session.recording {
            ui.separator();
            recording_label(ui, r);
        }
        if let Some(r) = &snap.session.replay {
            ui.separator();
            let name = std::path::Path::new(&r.file)
                .file_name()
                .map_or_else(|| r.file.clone(), |n| n.to_string_lossy().into_owned());
            ui.label(
                egui::RichText::new(format!("REPLAY {name}"))
                    .strong()
                    .color(egui::Color32::from_rgb(120, 180, 255)),
            )
            .on_hover_text(format!("{}: the live station runs on behind it", r.file));
        }
    });
    // One line cut at the window's width; every line on hover.
    let lines = snap.facts.calibration.lines.join("  ·  ");
    ui.add(
        egui::Label::new(egui::RichText::new(format!("Calibration: {lines}")).small()).truncate(),
    )
    .on_hover_text(snap.facts.calibration.lines.join("\n"));
}

/// The recording in progress: REC, the part's file, its size and the
/// messages dropped (in the warning colour when any were).
fn recording_label(ui: &mut egui::Ui, r: &crate::record::RecordingStatus) {
    let name = std::path::Path::new(&r.file)
        .file_name()
        .map_or_else(|| r.file.clone(), |n| n.to_string_lossy().into_owned());
    let clips = r.clips.map(|n| format!("{n} weld clips · "));
    let text = if r.file.is_empty() {
        format!("{}{} dropped", clips.unwrap_or_default(), r.drops)
    } else {
        format!(
            "REC {name} · {:.1} MB · {}{} dropped",
            r.bytes as f64 / 1e6,
            clips.unwrap_or_default(),
            r.drops
        )
    };
    let mut rich = egui::RichText::new(text).strong();
    if r.drops > 0 || r.error.is_some() {
        rich = rich.color(ui.visuals().warn_fg_color);
    }
    let label = ui.label(rich);
    if let Some(e) = &r.error {
        label.on_hover_text(format!("the recorder stopped: {e}"));
    } else {
        label.on_hover_text(format!(
            "{} · {} messages · {} part(s)",
            r.file, r.messages, r.parts
        ));
    }
}

/// The red banner of a station not on its own calibration files, naming
/// each file, the reason and what is used instead; nothing when calibrated.
pub fn calibration_banner(ui: &mut egui::Ui, snap: &Snapshot) {
    let gaps = &snap.facts.calibration.uncalibrated;
    if gaps.is_empty() {
        return;
    }
    egui::Frame::new()
        .fill(egui::Color32::from_rgb(180, 30, 30))
        .inner_margin(6.0)
        .show(ui, |ui| {
            ui.set_width(ui.available_width());
            ui.label(
                egui::RichText::new("UNCALIBRATED — welds are recorded as unverified")
                    .strong()
                    .size(18.0)
                    .color(egui::Color32::WHITE),
            );
            for g in gaps {
                let line = format!("{}: {} — {}", g.name, g.file.display(), g.reason);
                ui.label(egui::RichText::new(line).color(egui::Color32::WHITE));
            }
        });
}

fn now_unix_s() -> f64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0.0, |d| d.as_secs_f64())
}

/// The station needs a verification now (see [`verification_banner`]).
pub fn needs_verification(snap: &Snapshot) -> bool {
    snap.facts.verification.alarm(now_unix_s()).is_some()
}

/// The window's warning while the station needs a verification (its
/// journal holds none, the last PASS is older than the interval, or the
/// last check failed): the alarm's sentence; nothing otherwise.
pub fn verification_banner(ui: &mut egui::Ui, snap: &Snapshot) {
    let Some(message) = snap.facts.verification.alarm(now_unix_s()) else {
        return;
    };
    egui::Frame::new()
        .fill(egui::Color32::from_rgb(190, 110, 0))
        .inner_margin(6.0)
        .show(ui, |ui| {
            ui.set_width(ui.available_width());
            ui.label(
                egui::RichText::new(format!("NOT VERIFIED — {message}"))
                    .strong()
                    .size(16.0)
                    .color(egui::Color32::WHITE),
            );
        });
}
