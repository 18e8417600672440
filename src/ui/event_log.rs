//! The event log: the engine's events as they arrive, newest first.

use std::collections::VecDeque;

use super::context::ViewerContext;
use crate::engine::Event;

/// Lines kept.
const KEEP: usize = 500;

/// The log's lines.
#[derive(Debug, Default)]
pub struct EventLog {
    lines: VecDeque<String>,
}

/// One line for an event.
pub fn describe(e: &Event) -> String {
    match e {
        Event::ArcStart { at_s } => format!("{at_s:8.2} s  arc on"),
        Event::ArcStop { at_s } => format!("{at_s:8.2} s  arc off"),
        Event::WeldRecorded {
            at_s,
            hole,
            sigma_mm,
            scheme,
            distance_mm,
            ..
        } => format!(
            "{at_s:8.2} s  weld recorded: hole {hole} ({distance_mm:.1} mm from its centre, σ {sigma_mm:.1} mm, {scheme})"
        ),
        Event::WeldUnattributed { at_s, reason } => {
            format!("{at_s:8.2} s  weld NOT attributed: {reason}")
        }
        Event::DeviceLost {
            device,
            name,
            message,
        } => format!("{device} lost ({name}): {message}"),
        Event::Calibration {
            uncalibrated,
            problems,
        } => {
            if uncalibrated.is_empty() {
                "calibration in force: every calibration from its file".to_owned()
            } else {
                format!("calibration in force: {}", problems.join("; "))
            }
        }
        Event::Alarm { change, alarm } => format!("alarm {change:?}: {}", alarm.message),
        Event::StationRestarted { station } => format!("station {station} restarted"),
        Event::RestartFailed { reason } => format!("station restart refused: {reason}"),
        Event::DeviceBack { device } => format!("device back: {device}"),
        Event::CalibrationProgress {
            job,
            stage,
            done,
            total,
        } => format!("calibration {job}: {stage} {done}/{total}"),
        Event::CalibrationPrompt { job, text } => format!("calibration {job}: {text}"),
        Event::CalibrationFinished {
            job,
            pass,
            threshold,
            measured,
            ..
        } => format!(
            "calibration {job}: {} ({})",
            if *pass { "PASS" } else { "FAIL" },
            crate::calibration::jobs::verdict(measured, threshold)
        ),
        Event::CalibrationFailed { job, reason } => format!("calibration {job} stopped: {reason}"),
        Event::CalibrationSaved { job, path, report } => match report {
            Some(r) => format!("calibration {job} saved to {path}; report {r}"),
            None => format!("calibration {job} saved to {path}; no report"),
        },
        Event::VerificationFinished {
            result, recorded, ..
        } => format!(
            "verification: {}{}",
            if result.pass { "PASS" } else { "FAIL" },
            recorded.as_ref().map_or(String::new(), |(f, seq)| format!(
                ", recorded in {f} (line {seq})"
            ))
        ),
        Event::EvaluationProgress { total: 0, .. } => "evaluation started".to_owned(),
        Event::EvaluationProgress { done, total } => format!("evaluation: {done}/{total} trials"),
        Event::EvaluationFinished { seconds, .. } => {
            format!("evaluation finished in {seconds:.0} s: see the Error plot page")
        }
        Event::EvaluationFailed { reason } => format!("evaluation failed: {reason}"),
        Event::ReplayOpened { file } => format!("replay of {file} opened"),
        Event::ReplayFailed { reason, .. } => format!("replay refused: {reason}"),
        Event::ReplayClosed { file } => format!("replay of {file} closed: the live station"),
    }
}

impl EventLog {
    /// Logs an event (progress reports are not logged line by line).
    pub fn log(&mut self, e: &Event) {
        let progress = matches!(e, Event::CalibrationProgress { .. })
            || matches!(e, Event::EvaluationProgress { total, .. } if *total > 0);
        if !progress {
            self.push(describe(e));
        }
    }

    /// Forgets every line (a replay that starts over).
    pub fn clear(&mut self) {
        self.lines.clear();
    }

    pub fn push(&mut self, line: String) {
        self.lines.push_front(line);
        self.lines.truncate(KEEP);
    }

    /// The page: the lines, newest first.
    pub fn show(&self, ui: &mut egui::Ui, _ctx: &ViewerContext<'_>) {
        if self.lines.is_empty() {
            ui.label("No events yet.");
        }
        egui::ScrollArea::vertical().show(ui, |ui| {
            for l in &self.lines {
                ui.monospace(l);
            }
        });
    }
}
