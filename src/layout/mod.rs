//! Tube-sheet hole layouts: holes, CSV import and export, generators, the
//! spatial index and hole matching, plate registration, and the crash-safe
//! weld journal with its report.

pub mod csv_io;
pub mod generate;
pub mod index;
pub mod journal;
pub mod procedure;
pub mod registration;

use serde::{Deserialize, Serialize};

/// One hole of a tube sheet, plate coordinates (mm, plate frame W).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Hole {
    /// The hole's id as the layout file gives it (`A12`, `37`).
    pub id: String,
    /// Centre x, plate frame, mm.
    pub x_mm: f64,
    /// Centre y, plate frame, mm.
    pub y_mm: f64,
    /// Hole diameter, mm (0 when the layout gives none).
    pub diameter_mm: f64,
    /// Position in the prescribed welding sequence (0-based).
    pub sequence: usize,
    /// Row number, when the layout gives one.
    #[serde(default)]
    pub row: Option<i64>,
    /// Column number, when the layout gives one.
    #[serde(default)]
    pub col: Option<i64>,
}

/// A tube-sheet layout: its holes in welding-sequence order.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct Layout {
    /// The layout's name (the file's stem, or the generator's).
    pub name: String,
    /// The holes, in welding-sequence order.
    pub holes: Vec<Hole>,
    /// The file it was read from and the SHA-256 of its bytes (`None` for a
    /// generated layout; see [`Layout::identity`]).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub source: Option<crate::util::FileIdentity>,
}

impl Layout {
    /// The layout's identity, as the weld journal records it: the file it
    /// was read from, or for a generated layout its name and the SHA-256 of
    /// its CSV export (the bytes `ylgs layout generate` writes), so that a
    /// layout file holding the same CSV is the same layout.
    pub fn identity(&self) -> crate::util::FileIdentity {
        if let Some(s) = &self.source {
            return s.clone();
        }
        let csv = csv_io::layout_csv(self).unwrap_or_default();
        crate::util::FileIdentity::of_bytes(format!("generated: {}", self.name), &csv)
    }

    /// Radius of the smallest centred circle holding every hole, mm.
    pub fn extent_radius_mm(&self) -> f64 {
        self.holes
            .iter()
            .map(|h| h.x_mm.hypot(h.y_mm) + h.diameter_mm / 2.0)
            .fold(0.0, f64::max)
    }
}
