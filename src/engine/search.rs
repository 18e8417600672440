//! Where the colour and ArUco detectors look on a frame (§3.6): around the
//! markers' last bounding box with a margin. While markers are missing the
//! margin grows frame by frame, and the whole frame is searched at most
//! once every [`FULL_FRAME_EVERY`] frames, so a torch hidden under the arc
//! or out of view does not cost a full-frame search on every frame.

/// Margin around the markers' last bounding box, px (a hand moves the
/// torch a few tens of pixels between frames at 30 fps).
pub const ROI_MARGIN_PX: f64 = 80.0;
/// Each frame with a marker missing doubles the margin, at most this many
/// times (80 px → 1280 px: the whole of a 1280×720 frame).
pub const MAX_GROWTH_STEPS: u32 = 4;
/// While markers are missing, the whole frame is searched at most once in
/// this many frames (6 full searches a second at 30 fps; the region's
/// growth covers the frames between).
pub const FULL_FRAME_EVERY: u64 = 5;

/// A search rectangle in the image: x0, y0, width, height, px.
pub type Rect = (u32, u32, u32, u32);

/// This frame's search: the region first, the whole frame only if allowed.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Plan {
    /// The region around the markers' last box (`None` before any was seen).
    pub region: Option<Rect>,
    /// Whether a detector that finds too few markers in the region (or has
    /// none) may search the whole frame.
    pub full_allowed: bool,
}

/// The search state carried from frame to frame.
#[derive(Debug, Clone, Default)]
pub struct SearchRegion {
    /// The markers' bounding box (x0, y0, x1, y1) where they were last seen.
    last_box: Option<[f64; 4]>,
    /// Frames in a row with a marker missing.
    misses: u32,
    /// Frames planned.
    frame: u64,
    /// The frame of the last full-frame search.
    last_full: Option<u64>,
}

impl SearchRegion {
    /// The plan for the next frame of `width`×`height` px.
    pub fn plan(&mut self, width: u32, height: u32) -> Plan {
        self.frame += 1;
        let full_due = self
            .last_full
            .is_none_or(|f| self.frame >= f + FULL_FRAME_EVERY);
        let margin = ROI_MARGIN_PX * f64::from(1u32 << self.misses.min(MAX_GROWTH_STEPS));
        Plan {
            region: self.last_box.map(|b| around(b, margin, width, height)),
            full_allowed: full_due && (self.misses > 0 || self.last_box.is_none()),
        }
    }

    /// The whole frame was searched on this frame.
    pub fn searched_full(&mut self) {
        self.last_full = Some(self.frame);
    }

    /// What this frame's detectors saw: every marker point, and whether
    /// every marker was found. Nothing seen keeps the last box.
    pub fn update(&mut self, points: &[[f64; 2]], complete: bool) {
        if let Some(b) = bounding_box(points) {
            self.last_box = Some(b);
        }
        self.misses = if complete && !points.is_empty() {
            0
        } else {
            self.misses.saturating_add(1)
        };
    }
}

/// The bounding box (x0, y0, x1, y1) of points, if any.
fn bounding_box(points: &[[f64; 2]]) -> Option<[f64; 4]> {
    let first = points.first()?;
    Some(
        points
            .iter()
            .fold([first[0], first[1], first[0], first[1]], |b, p| {
                [
                    b[0].min(p[0]),
                    b[1].min(p[1]),
                    b[2].max(p[0]),
                    b[3].max(p[1]),
                ]
            }),
    )
}

/// The rectangle of a box grown by `margin` px, clipped to the image.
fn around(b: [f64; 4], margin: f64, width: u32, height: u32) -> Rect {
    let (w, h) = (f64::from(width), f64::from(height));
    let x0 = (b[0] - margin).clamp(0.0, w);
    let y0 = (b[1] - margin).clamp(0.0, h);
    let x1 = (b[2] + margin).clamp(0.0, w);
    let y1 = (b[3] + margin).clamp(0.0, h);
    (x0 as u32, y0 as u32, (x1 - x0) as u32, (y1 - y0) as u32)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_first_frame_searches_everywhere_and_a_found_torch_only_its_region() {
        let mut s = SearchRegion::default();
        let p = s.plan(1280, 720);
        assert_eq!(p.region, None);
        assert!(p.full_allowed);
        s.searched_full();
        s.update(&[[600.0, 300.0], [700.0, 380.0]], true);
        let p = s.plan(1280, 720);
        assert_eq!(p.region, Some((520, 220, 260, 240)));
        assert!(
            !p.full_allowed,
            "every marker was found: no full-frame search"
        );
    }

    #[test]
    fn a_lost_torch_widens_the_region_step_by_step_and_searches_the_frame_every_fifth() {
        let mut s = SearchRegion::default();
        s.plan(1280, 720);
        s.searched_full();
        s.update(&[[600.0, 300.0], [700.0, 380.0]], true);
        let mut widths = Vec::new();
        let mut full = Vec::new();
        for k in 0..12 {
            let p = s.plan(1280, 720);
            widths.push(p.region.map_or(0, |r| r.2));
            if p.full_allowed {
                full.push(k);
                s.searched_full();
            }
            s.update(&[], false);
        }
        assert_eq!(&widths[..6], &[260, 420, 740, 1280, 1280, 1280]);
        assert_eq!(
            full,
            vec![4, 9],
            "at most one full-frame search in five frames"
        );
    }

    #[test]
    fn a_partial_sighting_moves_the_region_and_keeps_it_growing() {
        let mut s = SearchRegion::default();
        s.plan(1280, 720);
        s.update(&[[100.0, 100.0], [140.0, 120.0]], true);
        s.plan(1280, 720);
        s.update(&[[900.0, 500.0]], false);
        let p = s.plan(1280, 720);
        assert_eq!(p.region, Some((740, 340, 320, 320)));
        assert!(
            p.full_allowed,
            "a marker is missing and no full search was made yet"
        );
    }
}
