//! The layout in force and what has been welded on it: the hole index for
//! matching, each hole's welded flag (shared with the snapshot, replaced
//! only when it changes), the next and the last welded hole.

use std::collections::HashMap;
use std::sync::Arc;

use crate::layout::index::{HoleIndex, MatchOutcome, MatchParams, match_hole};
use crate::layout::journal::Journal;
use crate::layout::{Hole, Layout};

/// The hole map's data: the layout and the welded flags are shared and
/// replaced only when they change (a weld, a new layout).
#[derive(Debug, Clone)]
pub struct HoleMapState {
    /// The layout in force.
    pub layout: Arc<Layout>,
    /// By hole index.
    pub welded: Arc<Vec<bool>>,
    /// The first hole of the welding sequence not yet welded.
    pub next: Option<usize>,
    /// The hole of this layout welded last.
    pub last_welded: Option<usize>,
}

impl HoleMapState {
    /// How many holes are welded.
    pub fn welded_count(&self) -> usize {
        self.welded.iter().filter(|w| **w).count()
    }
}

/// The hole under a tip.
#[derive(Debug, Clone, PartialEq)]
pub struct HoleUnderTip {
    /// Its index in the layout.
    pub index: usize,
    /// Its id.
    pub id: String,
    /// The tip's distance from its centre in the plate plane, mm.
    pub distance_mm: f64,
}

/// Why no hole is under a tip.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum NoHole {
    /// No layout is loaded.
    #[error("no layout loaded")]
    NoLayout,
    /// Two holes are about equally near.
    #[error("tip between two holes ({distance_mm:.1} mm from the nearer)")]
    Ambiguous {
        /// Distance to the nearest centre, mm.
        distance_mm: f64,
    },
    /// The tip is outside every hole's gate.
    #[error("{reason}")]
    NotMatched {
        /// Distance to the nearest centre, mm.
        distance_mm: f64,
        /// Why, as a sentence for the operator.
        reason: String,
    },
}

/// The positional tolerance of a hole: a quarter of its diameter (so that
/// the 2σ ellipse stays inside the bore), 2.5 mm when the layout gives none.
pub fn tolerance_mm(hole: &Hole) -> f64 {
    if hole.diameter_mm > 0.0 {
        hole.diameter_mm / 4.0
    } else {
        2.5
    }
}

/// The layout in force and what has been welded on it.
pub struct HoleBook {
    pub(crate) layout: Arc<Layout>,
    index: HoleIndex,
    welded: Arc<Vec<bool>>,
    next: Option<usize>,
    last: Option<usize>,
}

impl HoleBook {
    /// A layout with the journal's welds marked on it.
    pub fn new(layout: Layout, journal: Option<&Journal>) -> Self {
        let index = HoleIndex::new(&layout);
        let by_id: HashMap<&str, usize> = layout
            .holes
            .iter()
            .enumerate()
            .map(|(i, h)| (h.id.as_str(), i))
            .collect();
        let mut welded = vec![false; layout.holes.len()];
        let mut last = None;
        for r in journal.map(|j| j.records()).unwrap_or_default() {
            if let Some(&i) = by_id.get(r.hole_id.as_str()) {
                welded[i] = true;
                last = Some(i);
            }
        }
        let mut book = Self {
            layout: Arc::new(layout),
            index,
            welded: Arc::new(welded),
            next: None,
            last,
        };
        book.next = book.find_next();
        book
    }

    fn find_next(&self) -> Option<usize> {
        (0..self.layout.holes.len())
            .filter(|&i| !self.welded[i])
            .min_by_key(|&i| self.layout.holes[i].sequence)
    }

    /// Whether hole `i` is welded already.
    pub fn is_welded(&self, i: usize) -> bool {
        self.welded.get(i).copied().unwrap_or(false)
    }

    /// The hole at `i`.
    pub fn hole(&self, i: usize) -> Option<&Hole> {
        self.layout.holes.get(i)
    }

    /// Marks hole `i` welded.
    pub fn mark_welded(&mut self, i: usize) {
        if let Some(w) = Arc::make_mut(&mut self.welded).get_mut(i) {
            *w = true;
        }
        self.last = Some(i);
        self.next = self.find_next();
    }

    /// The hole under a point of the plate plane (plate frame, mm).
    pub fn hole_at(&self, x_mm: f64, y_mm: f64) -> Result<HoleUnderTip, NoHole> {
        let params = MatchParams::default();
        let m = match_hole(&self.layout, &self.index, x_mm, y_mm, params);
        match m.hole() {
            Some(i) => Ok(HoleUnderTip {
                index: i,
                id: self.layout.holes[i].id.clone(),
                distance_mm: m.distance_mm,
            }),
            None if m.outcome == MatchOutcome::Ambiguous => Err(NoHole::Ambiguous {
                distance_mm: m.distance_mm,
            }),
            None => Err(NoHole::NotMatched {
                distance_mm: m.distance_mm,
                reason: self.why_not_matched(&m, params),
            }),
        }
    }

    /// Why a match named no hole, in a sentence for the operator.
    fn why_not_matched(&self, m: &crate::layout::index::HoleMatch, params: MatchParams) -> String {
        let nearest = m.nearest.and_then(|i| self.layout.holes.get(i));
        match (m.outcome, nearest) {
            (MatchOutcome::EmptyLayout, _) | (_, None) => "the layout has no holes".to_owned(),
            (_, Some(h)) => format!(
                "tip {:.1} mm from the centre of hole {}, outside its gate (radius + {:.1} mm)",
                m.distance_mm, h.id, params.tolerance_mm
            ),
        }
    }

    /// The hole map's data.
    pub fn state(&self) -> HoleMapState {
        HoleMapState {
            layout: self.layout.clone(),
            welded: self.welded.clone(),
            next: self.next,
            last_welded: self.last,
        }
    }
}
