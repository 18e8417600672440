//! What the engine knows of its own measurement noise. Nothing here is the
//! simulator's: the range σ comes from the scatter the range calibration
//! measured at each reference distance (else the rangefinder class the
//! station file names, as its datasheet states it), the sticker detector's
//! pixel σ from the scatter the tool calibration measured on the still
//! torch. What no calibration has measured is a stated prior, and
//! [`NoiseModel::lines`] says which is which.

use crate::calibration::set::CalibrationSet;
use crate::config::{RangeNoise, StationConfig};

/// Where a noise figure comes from.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum NoiseSource {
    /// Measured by a calibration.
    Measured,
    /// The device's datasheet class in the station file.
    Datasheet,
    /// A stated prior: nothing has measured it yet.
    Prior,
}

impl NoiseSource {
    fn words(self) -> &'static str {
        match self {
            NoiseSource::Measured => "measured",
            NoiseSource::Datasheet => "datasheet",
            NoiseSource::Prior => "prior, not measured",
        }
    }
}

/// One raw range reading's σ over range: `σ² = a² + (c·r)²`.
#[derive(Debug, Clone, Copy, PartialEq)]
struct RangeSigma {
    floor_mm: f64,
    fraction: f64,
}

/// The sticker centroid σ before a tool calibration measures it, px: a
/// blob of ~100 px under sensor noise and MJPG blocks (the tool
/// calibration's own measurement replaces it).
const PRIOR_STICKER_SIGMA_PX: f64 = 0.25;
/// An ArUco corner's σ (OpenCV's subpixel corner refinement), px.
const PRIOR_CORNER_SIGMA_PX: f64 = 0.5;

/// The noise figures the estimators weight their measurements with.
#[derive(Debug, Clone, PartialEq)]
pub struct NoiseModel {
    range: RangeSigma,
    range_source: NoiseSource,
    class: RangeNoise,
    /// σ of one sticker centroid coordinate on one frame, px.
    pub sticker_sigma_px: f64,
    sticker_source: NoiseSource,
    /// σ of one ArUco corner coordinate, px.
    pub corner_sigma_px: f64,
    corner_source: NoiseSource,
}

impl NoiseModel {
    /// The model of a station with the calibrations `cal` in force.
    pub fn new(config: &StationConfig, cal: &CalibrationSet) -> Self {
        let class = config.rangefinder.noise;
        let (range, range_source) = match fit_range_sigma(&cal.range.shot_sigma_mm) {
            Some(r) => (r, NoiseSource::Measured),
            None => (class_sigma(class), NoiseSource::Datasheet),
        };
        let (sticker_sigma_px, sticker_source) = match cal.tool_uncertainty.sticker_sigma_px {
            Some(s) if s.is_finite() && s > 0.0 => (s, NoiseSource::Measured),
            _ => (PRIOR_STICKER_SIGMA_PX, NoiseSource::Prior),
        };
        let (corner_sigma_px, corner_source) = match measured_corner_sigma_px(&cal.tags_in_torch) {
            Some(s) => (s, NoiseSource::Measured),
            None => (PRIOR_CORNER_SIGMA_PX, NoiseSource::Prior),
        };
        Self {
            range,
            range_source,
            class,
            sticker_sigma_px,
            sticker_source,
            corner_sigma_px,
            corner_source,
        }
    }

    /// σ of one raw reading at `range_mm`, mm.
    pub fn range_shot_sigma_mm(&self, range_mm: f64) -> f64 {
        self.range.floor_mm.hypot(self.range.fraction * range_mm)
    }

    /// σ of the median of `n` readings at `range_mm`, mm (the median's
    /// efficiency: 1.2533 σ/√n).
    pub fn range_median_sigma_mm(&self, range_mm: f64, n: usize) -> f64 {
        1.2533 * self.range_shot_sigma_mm(range_mm) / (n.max(1) as f64).sqrt()
    }

    /// One line per figure, with its source (the Devices page, the log).
    pub fn lines(&self) -> Vec<String> {
        vec![
            format!(
                "range σ {:.2} mm at 1.2 m per reading ({}; {} rangefinder)",
                self.range_shot_sigma_mm(1200.0),
                self.range_source.words(),
                self.class.name()
            ),
            format!(
                "sticker centroid σ {:.3} px ({})",
                self.sticker_sigma_px,
                self.sticker_source.words()
            ),
            format!(
                "ArUco corner σ {:.2} px ({})",
                self.corner_sigma_px,
                self.corner_source.words()
            ),
        ]
    }
}

/// One ArUco corner coordinate's σ from the tool calibration's tags: their
/// corners' reprojection RMS over the pivot views (a 2D distance, so ÷√2
/// per coordinate), pooled over the tags by their views. It holds each
/// view's detector noise and what the view's pose fit left, as a frame of
/// the live torch has both; against corners averaged from the same views
/// it runs low by about √((k−1)/k) for k views (2 % at 24). `None` when no
/// tag was measured or the figure is implausible (outside 0.05–3 px).
fn measured_corner_sigma_px(tags: &[crate::calibration::tool::ToolTag]) -> Option<f64> {
    let (sum, n) = tags
        .iter()
        .filter(|t| t.rms_px.is_finite() && t.rms_px > 0.0 && t.views > 0)
        .fold((0.0, 0usize), |(s, n), t| {
            (s + t.rms_px * t.rms_px * t.views as f64, n + t.views)
        });
    let sigma = (n > 0).then(|| (sum / n as f64).sqrt() / std::f64::consts::SQRT_2)?;
    // Outside this band a tag was mis-fitted or mis-identified, not
    // measured: the prior stands.
    PLAUSIBLE_CORNER_SIGMA_PX.contains(&sigma).then_some(sigma)
}

/// The measured ArUco corner σ believed, px.
const PLAUSIBLE_CORNER_SIGMA_PX: std::ops::RangeInclusive<f64> = 0.05..=3.0;

/// The class's datasheet σ as `a² + (c·r)²` (its linear form at 1.2 m).
fn class_sigma(class: RangeNoise) -> RangeSigma {
    // Match the datasheet's σ(r) at 0.9 and 1.5 m with the quadrature form.
    let (r1, r2) = (900.0, 1500.0);
    let (s1, s2) = (class.datasheet_sigma_mm(r1), class.datasheet_sigma_mm(r2));
    quadrature_through(&[[r1, s1], [r2, s2]]).unwrap_or(RangeSigma {
        floor_mm: s2,
        fraction: 0.0,
    })
}

/// Fits `σ² = a² + c²r²` to measured `[range_mm, sigma_mm]` pairs (two or
/// more distinct ranges).
fn fit_range_sigma(points: &[[f64; 2]]) -> Option<RangeSigma> {
    let usable: Vec<[f64; 2]> = points
        .iter()
        .copied()
        .filter(|[r, s]| r.is_finite() && s.is_finite() && *r > 0.0 && *s > 0.0)
        .collect();
    if usable.len() < 2 {
        return None;
    }
    quadrature_through(&usable)
}

/// Least squares of `σ² = α + β r²` with α, β ≥ 0.
fn quadrature_through(points: &[[f64; 2]]) -> Option<RangeSigma> {
    let n = points.len() as f64;
    let (mut sx, mut sy, mut sxx, mut sxy) = (0.0, 0.0, 0.0, 0.0);
    for [r, s] in points {
        let (x, y) = (r * r, s * s);
        sx += x;
        sy += y;
        sxx += x * x;
        sxy += x * y;
    }
    let det = n * sxx - sx * sx;
    let (alpha, beta) = if det.abs() < 1e-9 * sxx.max(1.0) {
        (sy / n, 0.0)
    } else {
        let beta = (n * sxy - sx * sy) / det;
        let alpha = (sy - beta * sx) / n;
        if beta < 0.0 {
            (sy / n, 0.0)
        } else if alpha < 0.0 {
            (0.0, sxy / sxx)
        } else {
            (alpha, beta)
        }
    };
    (alpha.is_finite() && beta.is_finite()).then(|| RangeSigma {
        floor_mm: alpha.sqrt(),
        fraction: beta.sqrt(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_measured_scatter_wins_over_the_class_and_is_said() {
        let config = StationConfig::default_sim().unwrap();
        let mut cal = CalibrationSet::nominal(&config);
        let nominal = NoiseModel::new(&config, &cal);
        // mm-class datasheet: 1 mm + 0.05 % → 1.6 mm at 1.2 m.
        assert!((nominal.range_shot_sigma_mm(1200.0) - 1.6).abs() < 0.05);
        assert!(nominal.lines()[0].contains("datasheet"));
        assert!(nominal.lines()[1].contains("prior"));
        // A calibration that measured 3 mm + 0.2 % in quadrature.
        cal.range.shot_sigma_mm = [900.0, 1200.0, 1500.0]
            .iter()
            .map(|r| [*r, 3.0f64.hypot(0.002 * r)])
            .collect();
        cal.tool_uncertainty.sticker_sigma_px = Some(0.12);
        let learned = NoiseModel::new(&config, &cal);
        assert!((learned.range_shot_sigma_mm(1200.0) - 3.0f64.hypot(2.4)).abs() < 1e-6);
        assert!((learned.sticker_sigma_px - 0.12).abs() < 1e-12);
        assert!(learned.lines()[0].contains("measured"));
        assert!(learned.lines()[1].contains("measured"));
        // The median of 9 readings.
        let m = learned.range_median_sigma_mm(1200.0, 9);
        assert!((m - 1.2533 * 3.0f64.hypot(2.4) / 3.0).abs() < 1e-9);
    }

    #[test]
    fn a_paper_like_rangefinder_is_proportional_to_range() {
        let s = class_sigma(RangeNoise::PaperLike);
        assert!(s.floor_mm < 1e-6, "{s:?}");
        assert!((s.fraction - 0.005).abs() < 1e-9);
    }
}
