//! Rangefinder calibration (§3.6): a robust fit of `Z = k·Z_meas + b` to
//! (reference, reading) pairs — iteratively reweighted least squares with
//! Huber weights — after rejecting readings outside 100–10 000 mm.

use serde::{Deserialize, Serialize};

use crate::devices::RANGE_WINDOW_MM;

use super::files::FieldProblem;

/// The fitted correction and its quality.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RangeCalibration {
    /// Version of this file's layout ([`super::files::SCHEMA_VERSION`]).
    pub schema_version: u32,
    /// When it was made, RFC 3339 (UTC).
    #[serde(default)]
    pub created: String,
    /// Scale of the correction: distance = `k` · reading + `b_mm`.
    pub k: f64,
    /// Offset of the correction, mm.
    pub b_mm: f64,
    /// RMS residual of the pairs used, mm.
    pub rms_mm: f64,
    /// Largest residual of a pair used, mm.
    pub worst_mm: f64,
    /// Reference/reading pairs the fit used.
    pub pairs_used: usize,
    /// Pairs dropped as outliers or out of range.
    pub pairs_rejected: usize,
    /// Standard deviation of `k` from the fit (its residuals), when known.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub k_std: Option<f64>,
    /// Standard deviation of `b`, mm, when known.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub b_std_mm: Option<f64>,
    /// Correlation of `k` and `b` (−1…1), when known.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub kb_correlation: Option<f64>,
    /// The scatter of single raw readings measured at each reference
    /// distance: `[reference_mm, sigma_mm]` (robust: 1.4826 × MAD). Empty
    /// when the pairs were typed in.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub shot_sigma_mm: Vec<[f64; 2]>,
}

impl RangeCalibration {
    /// Checks the values a loaded file carries.
    pub fn validate(&self) -> Result<(), FieldProblem> {
        if !(self.k.is_finite() && (0.5..=2.0).contains(&self.k)) {
            return Err(FieldProblem::new(
                "k",
                format!("expected 0.5–2, found {}", self.k),
            ));
        }
        if !(self.b_mm.is_finite() && self.b_mm.abs() <= 500.0) {
            return Err(FieldProblem::new(
                "b_mm",
                format!("expected −500–500 mm, found {}", self.b_mm),
            ));
        }
        Ok(())
    }

    /// The corrected distance of a raw reading.
    pub fn correct(&self, reading_mm: f64) -> f64 {
        self.k * reading_mm + self.b_mm
    }
}

/// Why the fit failed.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum RangeCalError {
    #[error(
        "the range fit needs at least 3 pairs inside 100–10 000 mm spanning 50 mm or more; got {0} usable"
    )]
    /// Too few usable pairs (the count found).
    TooFew(usize),
}

/// Fits `reference = k·reading + b` robustly (Huber, δ = 3 mm).
pub fn fit(pairs: &[(f64, f64)]) -> Result<RangeCalibration, RangeCalError> {
    let usable: Vec<(f64, f64)> = pairs
        .iter()
        .copied()
        .filter(|(r, m)| r.is_finite() && m.is_finite() && RANGE_WINDOW_MM.contains(m))
        .collect();
    let rejected = pairs.len() - usable.len();
    let span = usable.iter().map(|p| p.1).fold(f64::NEG_INFINITY, f64::max)
        - usable.iter().map(|p| p.1).fold(f64::INFINITY, f64::min);
    if usable.len() < 3 || span < 50.0 {
        return Err(RangeCalError::TooFew(usable.len()));
    }
    let delta = 3.0;
    let (mut k, mut b) = (1.0, 0.0);
    let mut w = vec![1.0; usable.len()];
    for _ in 0..50 {
        let (mut sw, mut sx, mut sy, mut sxx, mut sxy) = (0.0, 0.0, 0.0, 0.0, 0.0);
        for ((r, m), wi) in usable.iter().zip(&w) {
            sw += wi;
            sx += wi * m;
            sy += wi * r;
            sxx += wi * m * m;
            sxy += wi * m * r;
        }
        let det = sw * sxx - sx * sx;
        if det.abs() < 1e-12 {
            break;
        }
        let nk = (sw * sxy - sx * sy) / det;
        let nb = (sy - nk * sx) / sw;
        let done = (nk - k).abs() < 1e-12 && (nb - b).abs() < 1e-9;
        (k, b) = (nk, nb);
        for ((r, m), wi) in usable.iter().zip(w.iter_mut()) {
            let e = (r - (k * m + b)).abs();
            *wi = if e <= delta { 1.0 } else { delta / e };
        }
        if done {
            break;
        }
    }
    let res: Vec<f64> = usable.iter().map(|(r, m)| r - (k * m + b)).collect();
    let (k_std, b_std, kb) = parameter_uncertainty(&usable, &w, &res);
    Ok(RangeCalibration {
        schema_version: super::files::SCHEMA_VERSION,
        created: super::files::now_rfc3339(),
        k,
        b_mm: b,
        rms_mm: (res.iter().map(|e| e * e).sum::<f64>() / res.len() as f64).sqrt(),
        worst_mm: res.iter().map(|e| e.abs()).fold(0.0, f64::max),
        pairs_used: usable.len(),
        pairs_rejected: rejected,
        k_std,
        b_std_mm: b_std,
        kb_correlation: kb,
        shot_sigma_mm: Vec::new(),
    })
}

/// The standard deviations of `k` and `b` and their correlation, from the
/// weighted fit's normal equations and its residual variance; `None`s when
/// too few pairs leave no degree of freedom.
fn parameter_uncertainty(
    usable: &[(f64, f64)],
    w: &[f64],
    res: &[f64],
) -> (Option<f64>, Option<f64>, Option<f64>) {
    if usable.len() <= 2 {
        return (None, None, None);
    }
    // The residual variance from the inliers (full Huber weight): the
    // down-weighted outliers say nothing of the noise.
    let (mut sw, mut sx, mut sxx, mut srr, mut inliers) = (0.0, 0.0, 0.0, 0.0, 0usize);
    for (((_, m), wi), e) in usable.iter().zip(w).zip(res) {
        sw += wi;
        sx += wi * m;
        sxx += wi * m * m;
        if *wi >= 1.0 {
            srr += e * e;
            inliers += 1;
        }
    }
    let det = sw * sxx - sx * sx;
    if det.abs() < 1e-12 || inliers <= 2 {
        return (None, None, None);
    }
    let s2 = srr / (inliers - 2) as f64;
    // (XᵀWX)⁻¹ for the columns (reading, 1).
    let var_k = s2 * sw / det;
    let var_b = s2 * sxx / det;
    let cov_kb = -s2 * sx / det;
    let corr = cov_kb / (var_k * var_b).sqrt();
    (
        Some(var_k.sqrt()),
        Some(var_b.sqrt()),
        corr.is_finite().then_some(corr),
    )
}

/// The median of readings (`None` when there are none), mm.
fn median(readings: &[f64]) -> Option<f64> {
    let mut v = readings.to_vec();
    v.sort_by(f64::total_cmp);
    v.get(v.len() / 2).copied()
}

/// The robust scatter (1.4826 × median absolute deviation) of readings, mm.
pub fn robust_sigma(readings: &[f64]) -> Option<f64> {
    if readings.len() < 3 {
        return None;
    }
    let mut v = readings.to_vec();
    v.sort_by(f64::total_cmp);
    let median = v[v.len() / 2];
    let mut dev: Vec<f64> = v.iter().map(|x| (x - median).abs()).collect();
    dev.sort_by(f64::total_cmp);
    Some(1.4826 * dev[dev.len() / 2])
}

/// Why the simulated reference pairs could not be measured.
#[derive(Debug, thiserror::Error)]
pub enum SimPairsError {
    /// The simulator could not be built from the station file.
    #[error(transparent)]
    Sim(#[from] crate::sim::SimError),
    /// The nominal galvo model cannot aim at a point on the plate.
    #[error(transparent)]
    Aim(#[from] crate::geometry::GeometryError),
}

/// Reference/reading pairs with what was measured beside them: one raw
/// reading's scatter at each reference distance, and where the references
/// came from.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct RangePairs {
    /// (reference_mm, reading_mm).
    pub pairs: Vec<(f64, f64)>,
    /// `[reference_mm, sigma_mm]`: the robust σ of repeated raw readings
    /// at one aim of each reference distance (empty when not measured).
    pub shot_sigma_mm: Vec<[f64; 2]>,
    /// The reference instrument and its stated class, in words.
    pub reference: Option<String>,
}

/// The stated class of the simulated technician's reference instrument: a
/// handheld laser distance meter of ±1.0 mm at 2σ (ISO 16331-1's typical
/// class), so σ 0.5 mm. The fit is told this class; the draw stays hidden.
pub const SIM_REFERENCE_SIGMA_MM: f64 = 0.5;

/// Raw readings taken at one aim of each reference distance for the shot σ
/// (as [`crate::calibration::jobs`] takes them on a live station).
const SIM_SHOTS: usize = 15;

/// Reference/reading pairs measured on the simulated station: the plate is
/// set at 900–1500 mm, the beam aimed (with the nominal galvo model) between
/// the holes of the first ring, and each aim's median of 15 readings paired with the reference
/// distance a technician's distance meter gives along the beam: the
/// simulator's true optical path plus that meter's own error, drawn from
/// its stated class ([`SIM_REFERENCE_SIGMA_MM`]; none on a noiseless
/// station). At the first aim of each distance, the 15 raw readings also
/// measure the shot σ. Aims that land in a hole give no pair.
pub fn sim_pairs(base: &crate::config::StationConfig) -> Result<RangePairs, SimPairsError> {
    use nalgebra::Point3;
    use rand::SeedableRng;
    let mut meter = rand_pcg::Pcg64::seed_from_u64(base.sim.seed ^ 0x7265_6665_7265_6e63);
    let mut meter_error = || -> f64 {
        if !base.sim.noise {
            return 0.0;
        }
        let n: f64 = rand_distr::Distribution::sample(&rand_distr::StandardNormal, &mut meter);
        SIM_REFERENCE_SIGMA_MM * n
    };
    let mut out = RangePairs {
        reference: Some(format!(
            "the simulated technician's laser distance meter along the beam, σ {SIM_REFERENCE_SIGMA_MM} mm (stated class)"
        )),
        ..RangePairs::default()
    };
    let nominal = base.galvo.model();
    let mut c = base.clone();
    c.sim.realtime = false;
    // One station, its plate carried from distance to distance: a world
    // built per distance replayed the same rangefinder draws at each, so
    // one gross error landed on the same aim seven times.
    let mut w = crate::sim::SimWorld::new(&c)?;
    w.torch_hidden = true;
    for (step, distance) in (900..=1500).step_by(100).enumerate() {
        w.place_plate(f64::from(distance))?;
        let cam_from_plate = w.config.plate.cam_from_plate();
        for k in 0..12 {
            // Between holes of the first ring (pitch 45 mm): bare metal.
            let a = std::f64::consts::TAU * (f64::from(k) + 0.5) / 6.0 + 0.1 * step as f64;
            let target =
                cam_from_plate.transform_point(&Point3::new(22.0 * a.cos(), 22.0 * a.sin(), 0.0));
            let codes = nominal.codes_for_target_in_cam(&target)?;
            w.command_galvo(codes);
            // Each pair is the median of a burst, as on a live station.
            let shots: Vec<f64> = (0..SIM_SHOTS)
                .filter_map(|_| w.measure_range().distance_mm)
                .collect();
            if out.shot_sigma_mm.len() == step
                && let Some(s) = robust_sigma(&shots)
            {
                out.shot_sigma_mm.push([f64::from(distance), s]);
            }
            let reference = w.beam_truth().and_then(|b| b.optical_path_mm);
            if let (Some(m), Some(t)) = (median(&shots), reference) {
                out.pairs.push((t + meter_error(), m));
            }
        }
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn recovers_k_and_b_despite_outliers_and_window() {
        let (k, b) = (1.0042, -6.5);
        let mut pairs: Vec<(f64, f64)> = (0..40)
            .map(|i| {
                let reading = 500.0 + 100.0 * f64::from(i);
                let noise = 0.8 * (f64::from(i) * 1.7).sin();
                (k * reading + b + noise, reading)
            })
            .collect();
        pairs[7].0 += 250.0; // multipath outlier
        pairs[21].0 -= 180.0;
        pairs.push((50.0, 40.0)); // below the window
        let c = fit(&pairs).unwrap();
        assert!((c.k - k).abs() < 0.0005, "k {}", c.k);
        assert!((c.b_mm - b).abs() < 0.6, "b {}", c.b_mm);
        assert_eq!((c.pairs_used, c.pairs_rejected), (40, 1));
        // The residuals are ~0.6 mm RMS over 500–4400 mm readings.
        let (ks, bs) = (c.k_std.unwrap(), c.b_std_mm.unwrap());
        assert!(ks > 1e-6 && ks < 1e-3, "k σ {ks}");
        assert!(bs > 0.05 && bs < 1.0, "b σ {bs}");
        assert!(c.kb_correlation.unwrap() < -0.5, "k and b trade off");
        assert!(fit(&pairs[..2]).is_err());
    }

    #[test]
    fn the_robust_scatter_ignores_an_outlier() {
        let r = [100.0, 101.0, 99.0, 100.5, 99.5, 100.0, 5000.0];
        let s = robust_sigma(&r).unwrap();
        assert!(s > 0.3 && s < 1.2, "{s}");
        assert!(robust_sigma(&r[..2]).is_none());
    }

    /// The shot σ is measured from the readings: scaling the simulator's
    /// noise (which nothing of the engine reads) scales it, and the
    /// rangefinder class the station file names does not.
    #[test]
    fn the_shot_sigma_follows_the_simulated_noise_not_the_class() {
        let mut config = crate::config::StationConfig::default_sim().unwrap();
        let at = |p: &RangePairs, r: f64| {
            p.shot_sigma_mm
                .iter()
                .find(|s| s[0] == r)
                .map(|s| s[1])
                .unwrap()
        };
        let quiet = sim_pairs(&config).unwrap();
        assert_eq!(quiet.shot_sigma_mm.len(), 7, "{quiet:?}");
        config.sim.range_noise_scale = 3.0;
        let loud = sim_pairs(&config).unwrap();
        let ratios: Vec<f64> = [900.0, 1200.0, 1500.0]
            .iter()
            .map(|&r| at(&loud, r) / at(&quiet, r))
            .collect();
        let mut sorted = ratios.clone();
        sorted.sort_by(f64::total_cmp);
        assert!(
            (2.2..3.8).contains(&sorted[1]),
            "σ ratios {ratios:?} for a 3× noisier rangefinder"
        );
        // The references carry the meter's error: the fit's residuals see it.
        let c = fit(&quiet.pairs).unwrap();
        assert!(c.rms_mm > 0.0 && c.b_std_mm.is_some());
    }

    #[test]
    fn recovers_the_simulators_hidden_bias() {
        let mut config = crate::config::StationConfig::default_sim().unwrap();
        // The linear part alone: the cyclic error and the footprint are not
        // linear, and a `k, b` fit over 900–1500 mm takes a part of them
        // (0.9 mm of b on this station; their effect on the tip is
        // measured in docs/RESULTS.md).
        config.sim.realism = crate::config::RealismConfig::OFF;
        let truth = crate::sim::params::TrueParameters::from_config(&config);
        let c = fit(&sim_pairs(&config).unwrap().pairs).unwrap();
        // Hidden: reading = (D − b)/k, so D = k·reading + b.
        assert!(
            (c.k / truth.range_k - 1.0).abs() < 0.001,
            "k {} vs {}",
            c.k,
            truth.range_k
        );
        assert!(
            (c.b_mm - truth.range_b_mm).abs() < 0.5,
            "b {} vs {}",
            c.b_mm,
            truth.range_b_mm
        );
    }
}
