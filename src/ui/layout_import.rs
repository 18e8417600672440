//! Layout import: a CSV path typed, picked in a file dialog (rfd) or dropped
//! on the window; the file is read and checked (`layout::csv_io`) and its
//! problems listed by line; recent files are kept with the settings.

use std::path::Path;

use super::context::ViewerContext;
use crate::engine::Command;
use crate::layout::Layout;
use crate::layout::csv_io::{LayoutIssue, read_layout};

/// Recent files kept.
const RECENT: usize = 8;

/// The import panel's state.
#[derive(Debug, Default)]
pub struct LayoutImport {
    /// The file to import, as typed or picked.
    pub path: String,
    /// One line per problem of the last import ("line 3, column 2: …").
    pub problems: Vec<String>,
    /// What the last import did.
    pub message: Option<String>,
}

/// One problem of a layout file as the panel lists it ("line 3, column 2: …").
fn issue_line(issue: &LayoutIssue) -> String {
    match (issue.line, issue.column) {
        (0, _) => issue.message.clone(),
        (l, Some(c)) => format!("line {l}, column {c}: {}", issue.message),
        (l, None) => format!("line {l}: {}", issue.message),
    }
}

impl LayoutImport {
    /// Imports `self.path`; returns the layout to hand to the engine.
    pub fn run(&mut self, recent: &mut Vec<String>) -> Option<Layout> {
        let path = self.path.trim().to_owned();
        match read_layout(Path::new(&path)) {
            Ok((layout, warnings)) => {
                self.message = Some(format!(
                    "{path}: {} holes imported{}",
                    layout.holes.len(),
                    if warnings.is_empty() {
                        String::new()
                    } else {
                        format!(", {} warning(s)", warnings.len())
                    }
                ));
                self.problems = warnings.iter().map(issue_line).collect();
                recent.retain(|r| *r != path);
                recent.insert(0, path);
                recent.truncate(RECENT);
                Some(layout)
            }
            Err(e) => {
                self.message = Some(format!("{path}: not imported"));
                self.problems = e.errors.iter().map(issue_line).collect();
                None
            }
        }
    }

    /// The panel: a layout imported on this frame goes to the engine
    /// ([`Command::LoadLayout`]); returns a line for the event log.
    pub fn show(
        &mut self,
        ui: &mut egui::Ui,
        ctx: &ViewerContext<'_>,
        recent: &mut Vec<String>,
    ) -> Option<String> {
        let mut go = false;
        ui.horizontal(|ui| {
            let name = ui.label("Layout CSV");
            let edit = ui
                .add(
                    egui::TextEdit::singleline(&mut self.path)
                        .hint_text("path to a layout CSV, or drop the file on the window"),
                )
                .labelled_by(name.id);
            go |= edit.lost_focus() && ui.input(|i| i.key_pressed(egui::Key::Enter));
            if ui.button("Browse…").clicked()
                && let Some(p) = rfd::FileDialog::new()
                    .add_filter("layout CSV", &["csv", "txt"])
                    .pick_file()
            {
                self.path = p.display().to_string();
                go = true;
            }
            go |= ui.button("Import").clicked();
        });
        // A file dropped anywhere on the window (a recording is replayed instead).
        if let Some(p) = ui.input(|i| {
            i.raw
                .dropped_files
                .iter()
                .map(|f| f.path().to_path_buf())
                .find(|p| !is_recording(p))
        }) {
            self.path = p.display().to_string();
            go = true;
        }
        if !recent.is_empty() {
            ui.horizontal_wrapped(|ui| {
                ui.label("Recent:");
                for r in recent.clone() {
                    if ui.small_button(&r).clicked() {
                        self.path = r;
                        go = true;
                    }
                }
            });
        }
        let imported = if go { self.run(recent) } else { None };
        if let Some(m) = &self.message {
            ui.label(m);
        }
        for p in &self.problems {
            ui.colored_label(super::theme::bad(ui), p);
        }
        let layout = imported?;
        let line = format!(
            "layout {} loaded ({} holes)",
            layout.name,
            layout.holes.len()
        );
        ctx.send(Command::LoadLayout(layout));
        Some(line)
    }
}

/// Whether a file is a recording (`.mcap`), to replay rather than import.
pub fn is_recording(path: &std::path::Path) -> bool {
    path.extension()
        .is_some_and(|e| e.eq_ignore_ascii_case("mcap"))
}
