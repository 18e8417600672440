//! The replay bar, shown while the window replays a recording: REPLAY and
//! the file, step back, play/pause, step forward, the speed (0.25–4×), the
//! timeline with the welds and alarms marked (click or drag to seek), the
//! frame shown, and Leave replay. Every control is a command to the live
//! engine that owns the replay ([`Command::Replay`]).

use crate::engine::{Command, ReplayControl};
use crate::record::play::{ReplayStatus, SPEEDS, Timeline};

/// The bar; commands go through `send`.
pub fn show(ui: &mut egui::Ui, status: &ReplayStatus, send: &dyn Fn(Command)) {
    let name = std::path::Path::new(&status.file)
        .file_name()
        .map_or_else(|| status.file.clone(), |n| n.to_string_lossy().into_owned());
    ui.horizontal_wrapped(|ui| {
        ui.label(
            egui::RichText::new(format!(" REPLAY {name} "))
                .strong()
                .color(egui::Color32::BLACK)
                .background_color(egui::Color32::from_rgb(120, 180, 255)),
        )
        .on_hover_text(format!(
            "{}: the live station runs on behind the replay",
            status.file
        ));
        let ctl = |c: ReplayControl| send(Command::Replay(c));
        if ui
            .button("Step back")
            .on_hover_text("one frame back (replayed from the start, fast)")
            .clicked()
        {
            ctl(ReplayControl::StepBack);
        }
        let (text, c) = if status.playing {
            ("Pause", ReplayControl::Pause)
        } else {
            ("Play", ReplayControl::Play)
        };
        if ui.button(text).clicked() {
            ctl(c);
        }
        if ui
            .button("Step forward")
            .on_hover_text("one frame forward")
            .clicked()
        {
            ctl(ReplayControl::Step);
        }
        let mut speed = status.speed;
        egui::ComboBox::from_label("speed")
            .selected_text(format!("{speed}×"))
            .show_ui(ui, |ui| {
                for s in SPEEDS {
                    ui.selectable_value(&mut speed, s, format!("{s}×"));
                }
            });
        if speed != status.speed {
            ctl(ReplayControl::Speed(speed));
        }
        ui.label(position(status));
        if ui.button("Leave replay").clicked() {
            send(Command::LeaveReplay);
        }
    });
    match &status.timeline {
        Some(t) if !t.frames_ns.is_empty() => {
            if let Some(frame) = timeline(ui, t, status) {
                ctl_seek(send, frame);
            }
        }
        _ => {
            ui.label("reading the recording's timeline…");
        }
    }
}

fn ctl_seek(send: &dyn Fn(Command), frame: u64) {
    send(Command::Replay(ReplayControl::Seek(frame)));
}

/// `frame 12 / 300 · 2.40 s`, and what the replay is doing.
fn position(s: &ReplayStatus) -> String {
    let total = s
        .timeline
        .as_ref()
        .map_or_else(|| "…".to_owned(), |t| t.frames_ns.len().to_string());
    let mut text = format!("frame {} / {total} · {:.2} s", s.frame, s.at_s);
    if let Some(n) = s.seeking_to.filter(|&n| n > s.frame) {
        text.push_str(&format!(" · seeking to frame {n}…"));
    } else if s.finished {
        text.push_str(" · end of the recording");
    }
    text
}

/// The timeline: the recording's span, the welds (green, with the hole)
/// and alarms (red) at their times, the frame shown; a click or a drag's
/// end gives the frame to seek to.
fn timeline(ui: &mut egui::Ui, t: &Timeline, s: &ReplayStatus) -> Option<u64> {
    let (first, last) = (t.frames_ns[0], t.frames_ns[t.frames_ns.len() - 1]);
    let span = (last.saturating_sub(first)).max(1) as f32;
    let size = egui::vec2(ui.available_width(), 34.0);
    let (rect, response) = ui.allocate_exact_size(size, egui::Sense::click_and_drag());
    let track = rect.shrink2(egui::vec2(8.0, 0.0));
    let x_of = |ns: u64| track.left() + track.width() * (ns.saturating_sub(first) as f32 / span);
    let p = ui.painter_at(rect);
    let weak = super::theme::weak(ui);
    let mid = rect.center().y + 4.0;
    p.line_segment(
        [
            egui::pos2(track.left(), mid),
            egui::pos2(track.right(), mid),
        ],
        egui::Stroke::new(3.0, weak),
    );
    for m in &t.marks {
        let x = x_of((m.at_s * 1e9) as u64);
        let (color, top) = if m.weld {
            (super::theme::good(ui), rect.top() + 11.0)
        } else {
            (super::theme::bad(ui), mid - 6.0)
        };
        p.line_segment(
            [egui::pos2(x, top), egui::pos2(x, rect.bottom() - 2.0)],
            egui::Stroke::new(2.0, color),
        );
        if m.weld {
            p.text(
                egui::pos2(x, rect.top()),
                egui::Align2::CENTER_TOP,
                &m.label,
                egui::FontId::proportional(10.0),
                color,
            );
        }
    }
    let head = x_of((s.at_s * 1e9) as u64);
    let text = ui.visuals().strong_text_color();
    p.line_segment(
        [
            egui::pos2(head, rect.top() + 10.0),
            egui::pos2(head, rect.bottom()),
        ],
        egui::Stroke::new(2.5, text),
    );
    let ns_at = |x: f32| {
        let f = ((x - track.left()) / track.width()).clamp(0.0, 1.0);
        first + (f64::from(f) * f64::from(span)) as u64
    };
    if let Some(pos) = response.hover_pos() {
        let near = t
            .marks
            .iter()
            .find(|m| (x_of((m.at_s * 1e9) as u64) - pos.x).abs() < 4.0);
        let tip = match near {
            Some(m) if m.weld => format!("{:.2} s: weld, hole {}", m.at_s, m.label),
            Some(m) => format!("{:.2} s: alarm, {}", m.at_s, m.label),
            None => format!("{:.2} s", ns_at(pos.x) as f64 / 1e9),
        };
        response.clone().on_hover_text(tip);
    }
    let done = response.clicked() || response.drag_stopped();
    let pos = response.interact_pointer_pos().filter(|_| done)?;
    Some(t.frame_at(ns_at(pos.x)))
}
