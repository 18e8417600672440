//! The scheme selector: which localization scheme is in force.

use crate::engine::pipeline::Scheme;

/// The schemes an operator chooses between, with their labels.
pub const CHOICES: [(Scheme, &str); 4] = [
    (Scheme::Color, "Colour"),
    (Scheme::Aruco, "ArUco"),
    (Scheme::Ylgs, "YLGS"),
    (Scheme::Fused, "Fused"),
];

/// Draws the choices; returns the scheme the operator picked, if changed.
pub fn show(ui: &mut egui::Ui, current: Scheme) -> Option<Scheme> {
    let mut picked = None;
    ui.label("Scheme");
    for (s, label) in CHOICES {
        if ui.selectable_label(current == s, label).clicked() && current != s {
            picked = Some(s);
        }
    }
    picked
}
