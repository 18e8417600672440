//! Laser-spot detections, square regions of interest, and the subpixel
//! refinement shared by both spot detectors.

use nalgebra::Point2;
use serde::Serialize;

use crate::frame::Image;

/// One detected spot: centre (refined, px), box size, confidence 0–1.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct SpotDetection {
    /// Centre x, px.
    pub x: f64,
    /// Centre y, px.
    pub y: f64,
    /// Box width, px.
    pub w: f64,
    /// Box height, px.
    pub h: f64,
    /// Confidence, 0–1.
    pub score: f64,
}

impl SpotDetection {
    /// The centre as a point, px.
    pub fn center(&self) -> Point2<f64> {
        Point2::new(self.x, self.y)
    }
}

/// A square region of an image: top-left corner and side, px.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Roi {
    /// Left column, px.
    pub x0: u32,
    /// Top row, px.
    pub y0: u32,
    /// Side, px.
    pub size: u32,
}

impl Roi {
    /// A square of `size` centred on `center`, moved to lie inside the image
    /// (and shrunk if the image is smaller).
    pub fn centered(center: Point2<f64>, size: u32, width: u32, height: u32) -> Self {
        let size = size.min(width).min(height);
        let half = f64::from(size) / 2.0;
        let clamp =
            |c: f64, extent: u32| (c - half).round().clamp(0.0, f64::from(extent - size)) as u32;
        Self {
            x0: clamp(center.x, width),
            y0: clamp(center.y, height),
            size,
        }
    }
}

/// Linear light of an 8-bit value (undoes a gamma-2.2 tone curve).
pub fn linear(v: u8) -> f64 {
    LINEAR.get_or_init(|| (0..256).map(|i| (f64::from(i) / 255.0).powf(2.2)).collect())[v as usize]
}

static LINEAR: std::sync::OnceLock<Vec<f64>> = std::sync::OnceLock::new();

/// Intensity-weighted centroid of the spot near `approx`. Weights are the
/// linear red excess, red light minus the brighter of green and blue (white
/// texture and glare weigh nothing; the red halo, symmetric about the
/// clipped core, carries the centre), above the window's border level, in a
/// window of `radius` px; re-centred three times. `None` if nothing stands out.
pub fn refine_centroid(img: &Image, approx: Point2<f64>, radius: f64) -> Option<Point2<f64>> {
    let (w, h) = (f64::from(img.width), f64::from(img.height));
    let mut c = approx;
    for _ in 0..3 {
        let x0 = (c.x - radius).floor().max(0.0) as u32;
        let y0 = (c.y - radius).floor().max(0.0) as u32;
        let x1 = ((c.x + radius).ceil().min(w - 1.0)) as u32;
        let y1 = ((c.y + radius).ceil().min(h - 1.0)) as u32;
        if x1 <= x0 + 1 || y1 <= y0 + 1 {
            return None;
        }
        let red = |x: u32, y: u32| {
            linear(img.data[(y as usize * img.width as usize + x as usize) * 3 + 2])
        };
        // Border level: median of the window's edge pixels.
        let mut edge: Vec<f64> = (x0..=x1)
            .flat_map(|x| [red(x, y0), red(x, y1)])
            .chain((y0..=y1).flat_map(|y| [red(x0, y), red(x1, y)]))
            .collect();
        edge.sort_by(f64::total_cmp);
        let bg = edge[edge.len() / 2];
        let r2 = radius * radius;
        let (mut sw, mut sx, mut sy) = (0.0, 0.0, 0.0);
        for y in y0..=y1 {
            for x in x0..=x1 {
                let (dx, dy) = (f64::from(x) - c.x, f64::from(y) - c.y);
                if dx * dx + dy * dy > r2 {
                    continue;
                }
                let v = (red(x, y) - bg).max(0.0);
                sw += v;
                sx += v * f64::from(x);
                sy += v * f64::from(y);
            }
        }
        if sw <= 1e-6 {
            return None;
        }
        c = Point2::new(sx / sw, sy / sw);
    }
    Some(c)
}

/// Keeps the best-scoring detections, dropping any whose box overlaps a
/// better one by more than `iou`, or whose centre lies inside a better
/// one's box (greedy non-maximum suppression). A laser spot is a point: a
/// box centred inside another is the same spot seen again, e.g. cut by
/// the edge of one of the full-frame search's overlapping tiles.
pub fn nms(mut dets: Vec<SpotDetection>, iou: f64) -> Vec<SpotDetection> {
    dets.sort_by(|a, b| b.score.total_cmp(&a.score));
    let mut kept: Vec<SpotDetection> = Vec::new();
    for d in dets {
        let centred_in =
            |k: &SpotDetection| (d.x - k.x).abs() <= k.w / 2.0 && (d.y - k.y).abs() <= k.h / 2.0;
        if kept.iter().all(|k| box_iou(k, &d) <= iou && !centred_in(k)) {
            kept.push(d);
        }
    }
    kept
}

/// Intersection over union of two centre-size boxes.
pub fn box_iou(a: &SpotDetection, b: &SpotDetection) -> f64 {
    let ix =
        ((a.x + a.w / 2.0).min(b.x + b.w / 2.0) - (a.x - a.w / 2.0).max(b.x - b.w / 2.0)).max(0.0);
    let iy =
        ((a.y + a.h / 2.0).min(b.y + b.h / 2.0) - (a.y - a.h / 2.0).max(b.y - b.h / 2.0)).max(0.0);
    let inter = ix * iy;
    let union = a.w * a.h + b.w * b.h - inter;
    if union <= 0.0 { 0.0 } else { inter / union }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn roi_stays_inside_the_image() {
        let r = Roi::centered(Point2::new(5.0, 700.0), 160, 1280, 720);
        assert_eq!((r.x0, r.y0, r.size), (0, 560, 160));
        let r = Roi::centered(Point2::new(640.0, 360.0), 1000, 1280, 720);
        assert_eq!((r.x0, r.y0, r.size), (280, 0, 720));
    }

    #[test]
    fn nms_keeps_the_best_of_overlapping_boxes() {
        let d = |x: f64, s: f64| SpotDetection {
            x,
            y: 10.0,
            w: 10.0,
            h: 10.0,
            score: s,
        };
        let kept = nms(vec![d(10.0, 0.5), d(11.0, 0.9), d(40.0, 0.3)], 0.5);
        assert_eq!(kept.len(), 2);
        assert_eq!(kept[0].score, 0.9);
        // A narrow box on the same centre (a tile's edge cut it) overlaps
        // less than the IoU limit but is the same spot.
        let cut = SpotDetection {
            w: 4.0,
            ..d(11.5, 0.6)
        };
        assert!(box_iou(&d(11.0, 0.9), &cut) < 0.5);
        assert_eq!(nms(vec![d(11.0, 0.9), cut], 0.5).len(), 1);
        assert!((box_iou(&d(0.0, 1.0), &d(0.0, 1.0)) - 1.0).abs() < 1e-12);
    }

    #[test]
    fn centroid_of_a_symmetric_blob_is_its_centre() {
        let mut img = Image::new(64, 64);
        let (cx, cy) = (30.3, 25.7);
        for y in 0..64u32 {
            for x in 0..64u32 {
                let r2 = (f64::from(x) - cx).powi(2) + (f64::from(y) - cy).powi(2);
                let v = (20.0 + 235.0 * (-r2 / 8.0).exp()) as u8;
                img.data[(y as usize * 64 + x as usize) * 3 + 2] = v;
            }
        }
        let c = refine_centroid(&img, Point2::new(29.0, 27.0), 7.0).unwrap();
        assert!((c - Point2::new(cx, cy)).norm() < 0.05, "{c:?}");
    }
}
