//! Rangefinder calibration (§3.6): a robust fit of `Z = k·Z_meas + b` to
//! (reference, reading) pairs — iteratively reweighted least squares with
//! Huber weights — after rejecting readings outside 100–10 000 mm. Where
//! the pairs are dense enough, the fit also looks for the cyclic error of a
//! phase-measuring rangefinder (a sinusoid in the reading, its period
//! searched) and keeps it only where it is significant.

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
    /// Scale of the correction: distance = `k` · reading + `b_mm` (+ the
    /// cyclic term, when there is one).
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
    /// The cyclic error found in the pairs and corrected, when one was
    /// significant.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub cyclic: Option<CyclicError>,
}

/// A phase-measuring rangefinder's cyclic error as fitted: the correction
/// adds `sin_mm·sin(2π (r − r₀)/P) + cos_mm·cos(2π (r − r₀)/P)` at reading
/// `r`, period `P`, the phase counted from the pairs' mean reading `r₀` (so
/// the coefficients hardly trade off against the period).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct CyclicError {
    /// Period `P` in the reading, mm.
    pub period_mm: f64,
    /// The reading `r₀` the phase is counted from, mm.
    pub centre_mm: f64,
    /// The sine term's coefficient, mm.
    pub sin_mm: f64,
    /// The cosine term's coefficient, mm.
    pub cos_mm: f64,
    /// The covariance of (`sin_mm`, `cos_mm`, `period_mm`), mm²: the period
    /// is fitted too, and over a span of two or three periods it is the
    /// least certain of the three.
    pub covariance: [[f64; 3]; 3],
}

impl CyclicError {
    /// The correction's cyclic part at a reading, mm.
    pub fn at(&self, reading_mm: f64) -> f64 {
        let (s, c) = cyclic_basis(reading_mm, self.wave());
        self.sin_mm * s + self.cos_mm * c
    }

    /// Its amplitude, mm.
    pub fn amplitude_mm(&self) -> f64 {
        self.sin_mm.hypot(self.cos_mm)
    }

    /// Its period and phase origin.
    pub fn wave(&self) -> Wave {
        Wave {
            period_mm: self.period_mm,
            centre_mm: self.centre_mm,
        }
    }

    /// σ of (`sin_mm`, `cos_mm`, `period_mm`), mm.
    pub fn std_mm(&self) -> [f64; 3] {
        std::array::from_fn(|i| self.covariance[i][i].max(0.0).sqrt())
    }
}

/// A raw reading corrected by `k`, `b` and a cyclic term, mm (the range
/// calibration's correction, and the engine's under a moved calibration).
pub fn corrected_mm(k: f64, b_mm: f64, cyclic: Option<&CyclicError>, reading_mm: f64) -> f64 {
    k * reading_mm + b_mm + cyclic.map_or(0.0, |c| c.at(reading_mm))
}

/// A period and the reading its phase is counted from, mm.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Wave {
    /// The period, mm.
    pub period_mm: f64,
    /// The phase's origin, mm.
    pub centre_mm: f64,
}

/// `(sin, cos)` of a reading's phase on a wave.
pub fn cyclic_basis(reading_mm: f64, wave: Wave) -> (f64, f64) {
    (std::f64::consts::TAU * (reading_mm - wave.centre_mm) / wave.period_mm).sin_cos()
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
        if let Some(c) = &self.cyclic {
            if !(c.period_mm.is_finite() && (10.0..=5000.0).contains(&c.period_mm)) {
                return Err(FieldProblem::new(
                    "cyclic.period_mm",
                    format!("expected 10–5000 mm, found {}", c.period_mm),
                ));
            }
            if !(c.centre_mm.is_finite() && RANGE_WINDOW_MM.contains(&c.centre_mm)) {
                return Err(FieldProblem::new(
                    "cyclic.centre_mm",
                    format!("expected 100–10 000 mm, found {}", c.centre_mm),
                ));
            }
            if ![c.sin_mm, c.cos_mm]
                .iter()
                .all(|v| v.is_finite() && v.abs() <= 50.0)
            {
                return Err(FieldProblem::new(
                    "cyclic",
                    "expected sin_mm and cos_mm within ±50 mm".to_string(),
                ));
            }
            let diagonal_ok = (0..3).all(|i| c.covariance[i][i] >= 0.0);
            if !diagonal_ok || !c.covariance.iter().flatten().all(|v| v.is_finite()) {
                return Err(FieldProblem::new(
                    "cyclic.covariance",
                    "expected a finite covariance with a non-negative diagonal".to_string(),
                ));
            }
        }
        Ok(())
    }

    /// The corrected distance of a raw reading.
    pub fn correct(&self, reading_mm: f64) -> f64 {
        corrected_mm(self.k, self.b_mm, self.cyclic.as_ref(), reading_mm)
    }

    /// The covariance of the correction's parameters, in the order k, b
    /// (mm), then the cyclic term's `sin_mm`, `cos_mm` and `period_mm`
    /// (zero rows without a cyclic term); the cyclic block is taken as
    /// uncorrelated with k and b (nearly orthogonal to the linear part over
    /// the ≥ 1.5 periods the fit asks for). `None` when the fit states no
    /// σ(k) and σ(b).
    pub fn parameter_covariance(&self) -> Option<nalgebra::DMatrix<f64>> {
        let (Some(sk), Some(sb)) = (self.k_std, self.b_std_mm) else {
            return None;
        };
        let rho = self.kb_correlation.unwrap_or(0.0).clamp(-1.0, 1.0);
        let mut m = nalgebra::DMatrix::zeros(5, 5);
        m[(0, 0)] = sk * sk;
        m[(1, 1)] = sb * sb;
        m[(0, 1)] = rho * sk * sb;
        m[(1, 0)] = m[(0, 1)];
        if let Some(c) = &self.cyclic {
            for (i, row) in c.covariance.iter().enumerate() {
                for (j, v) in row.iter().enumerate() {
                    m[(2 + i, 2 + j)] = *v;
                }
            }
        }
        Some(m)
    }

    /// This correction with its parameters moved by `d`, in the order of
    /// [`Self::parameter_covariance`] (the cyclic part only where there is
    /// a cyclic term).
    pub fn moved(&self, d: &[f64; 5]) -> Self {
        let mut out = self.clone();
        out.k += d[0];
        out.b_mm += d[1];
        if let Some(c) = out.cyclic.as_mut() {
            c.sin_mm += d[2];
            c.cos_mm += d[3];
            c.period_mm += d[4];
        }
        out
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

/// The shortest period searched for a cyclic error, mm (four samples a
/// period at the simulated technician's 10 mm steps).
const CYCLIC_MIN_PERIOD_MM: f64 = 40.0;
/// The longest period searched, as a fraction of the readings' span: over
/// fewer than 1.5 periods a sinusoid trades off against `k` and `b`.
const CYCLIC_MAX_PERIOD_OF_SPAN: f64 = 1.0 / 1.5;
/// The pairs needed before a cyclic error is looked for.
const CYCLIC_MIN_PAIRS: usize = 24;
/// The chance of a false cyclic term the significance test allows, over
/// all the periods searched.
const CYCLIC_FALSE_ALARM: f64 = 0.01;

/// The squared Wald statistic (2 degrees of freedom) a cyclic term must
/// reach to be kept: [`CYCLIC_FALSE_ALARM`] over the independent periods a
/// span holds between the shortest and longest searched, `span·(1/Pmin −
/// 1/Pmax)` of them (each `e^(−W/2)`). A 600 mm rail holds about 14: 14.5.
fn cyclic_min_wald(span_mm: f64, longest_mm: f64) -> f64 {
    let independent = (span_mm * (1.0 / CYCLIC_MIN_PERIOD_MM - 1.0 / longest_mm)).max(1.0);
    2.0 * (independent / CYCLIC_FALSE_ALARM).ln()
}

/// One robust fit's result: the coefficients (k, b, then the cyclic sine
/// and cosine terms when a period is given), the Huber weights, the
/// residuals and the parameters' covariance (`None`: no degree of freedom).
struct RobustFit {
    coef: Vec<f64>,
    weights: Vec<f64>,
    residuals: Vec<f64>,
    cov: Option<nalgebra::DMatrix<f64>>,
}

/// A design row: the reading, 1, and the cyclic basis at `period`.
fn design_row(reading_mm: f64, wave: Option<Wave>) -> Vec<f64> {
    let mut row = vec![reading_mm, 1.0];
    if let Some(p) = wave {
        let (s, c) = cyclic_basis(reading_mm, p);
        row.extend([s, c]);
    }
    row
}

/// Weighted least squares of `reference` on the design rows (`None`: singular).
fn weighted_solve(
    usable: &[(f64, f64)],
    w: &[f64],
    wave: Option<Wave>,
) -> Option<(Vec<f64>, nalgebra::DMatrix<f64>)> {
    let n = if wave.is_some() { 4 } else { 2 };
    let mut ata = nalgebra::DMatrix::<f64>::zeros(n, n);
    let mut atb = nalgebra::DVector::<f64>::zeros(n);
    for ((r, m), wi) in usable.iter().zip(w) {
        let row = design_row(*m, wave);
        for i in 0..n {
            atb[i] += wi * row[i] * r;
            for j in 0..n {
                ata[(i, j)] += wi * row[i] * row[j];
            }
        }
    }
    let inv = ata.try_inverse()?;
    let coef = &inv * atb;
    Some((coef.iter().copied().collect(), inv))
}

/// Iteratively reweighted least squares with Huber weights (δ = 3 mm).
fn robust_fit(usable: &[(f64, f64)], wave: Option<Wave>) -> Option<RobustFit> {
    let delta = 3.0;
    let mut w = vec![1.0; usable.len()];
    let mut coef: Vec<f64> = Vec::new();
    let mut inv = None;
    let residuals = |coef: &[f64]| -> Vec<f64> {
        usable
            .iter()
            .map(|(r, m)| {
                let row = design_row(*m, wave);
                r - row.iter().zip(coef).map(|(a, c)| a * c).sum::<f64>()
            })
            .collect()
    };
    for _ in 0..50 {
        let (next, next_inv) = weighted_solve(usable, &w, wave)?;
        let done = !coef.is_empty()
            && (next[0] - coef[0]).abs() < 1e-12
            && next[1..]
                .iter()
                .zip(&coef[1..])
                .all(|(a, b)| (a - b).abs() < 1e-9);
        coef = next;
        inv = Some(next_inv);
        for (e, wi) in residuals(&coef).iter().zip(w.iter_mut()) {
            *wi = if e.abs() <= delta {
                1.0
            } else {
                delta / e.abs()
            };
        }
        if done {
            break;
        }
    }
    let res = residuals(&coef);
    // The residual variance from the inliers (full Huber weight): the
    // down-weighted outliers say nothing of the noise.
    let inliers: Vec<f64> = res
        .iter()
        .zip(&w)
        .filter(|(_, wi)| **wi >= 1.0)
        .map(|(e, _)| e * e)
        .collect();
    let dof = inliers.len().saturating_sub(coef.len());
    let cov = inv.filter(|_| dof > 0).map(|inv| {
        let s2 = inliers.iter().sum::<f64>() / dof as f64;
        inv * s2
    });
    Some(RobustFit {
        coef,
        weights: w,
        residuals: res,
        cov,
    })
}

/// The best cyclic fit over the searched periods, when its term is
/// significant ([`cyclic_min_wald`]); `None` otherwise.
fn search_cyclic(usable: &[(f64, f64)], span_mm: f64) -> Option<(Wave, RobustFit)> {
    if usable.len() < CYCLIC_MIN_PAIRS {
        return None;
    }
    let longest = span_mm * CYCLIC_MAX_PERIOD_OF_SPAN;
    if longest <= CYCLIC_MIN_PERIOD_MM {
        return None;
    }
    // The linear fit's weights fix the outliers for the search.
    let linear = robust_fit(usable, None)?;
    let centre_mm = usable.iter().map(|p| p.1).sum::<f64>() / usable.len() as f64;
    let wave = |period_mm: f64| Wave {
        period_mm,
        centre_mm,
    };
    let cost_at = |p: f64| -> f64 {
        weighted_solve(usable, &linear.weights, Some(wave(p))).map_or(f64::INFINITY, |(coef, _)| {
            usable
                .iter()
                .zip(&linear.weights)
                .map(|((r, m), w)| {
                    let row = design_row(*m, Some(wave(p)));
                    let e = r - row.iter().zip(&coef).map(|(a, c)| a * c).sum::<f64>();
                    w * e * e
                })
                .sum()
        })
    };
    // A step keeps the phase across the span within ~0.05 rad at the
    // shortest period (0.05 % on a 600 mm rail).
    let step = 1.0 + (0.05 / std::f64::consts::TAU) * CYCLIC_MIN_PERIOD_MM / span_mm;
    let mut best = (f64::INFINITY, CYCLIC_MIN_PERIOD_MM);
    let mut p = CYCLIC_MIN_PERIOD_MM;
    while p <= longest {
        let c = cost_at(p);
        if c < best.0 {
            best = (c, p);
        }
        p *= step;
    }
    // Golden-section refinement within one step either side.
    let (mut lo, mut hi) = (best.1 / step, best.1 * step);
    let g = 0.618_033_988_75;
    for _ in 0..30 {
        let (a, b) = (hi - g * (hi - lo), lo + g * (hi - lo));
        if cost_at(a) < cost_at(b) {
            hi = b;
        } else {
            lo = a;
        }
    }
    let period = wave(0.5 * (lo + hi));
    let fit = robust_fit(usable, Some(period))?;
    let cov = fit.cov.as_ref()?;
    let sub = nalgebra::Matrix2::new(cov[(2, 2)], cov[(2, 3)], cov[(3, 2)], cov[(3, 3)]);
    let v = nalgebra::Vector2::new(fit.coef[2], fit.coef[3]);
    let wald = (v.transpose() * sub.try_inverse()? * v)[(0, 0)];
    (wald >= cyclic_min_wald(span_mm, longest)).then_some((period, fit))
}

/// The covariance of (k, b, sin, cos, period) of a cyclic fit at its
/// solution: the Gauss–Newton normal matrix with the period's column
/// (the model is nonlinear in it), the Huber weights and the inliers'
/// residual variance.
fn cyclic_covariance(
    usable: &[(f64, f64)],
    fit: &RobustFit,
    wave: Wave,
) -> Option<nalgebra::DMatrix<f64>> {
    let period_mm = wave.period_mm;
    let (sin_mm, cos_mm) = (fit.coef[2], fit.coef[3]);
    let mut jtj = nalgebra::DMatrix::<f64>::zeros(5, 5);
    let (mut ss, mut inliers) = (0.0, 0usize);
    for (((_, m), w), e) in usable.iter().zip(&fit.weights).zip(&fit.residuals) {
        let (s, c) = cyclic_basis(*m, wave);
        let arm = m - wave.centre_mm;
        let d_period =
            -std::f64::consts::TAU * arm / (period_mm * period_mm) * (sin_mm * c - cos_mm * s);
        let row = [*m, 1.0, s, c, d_period];
        for i in 0..5 {
            for j in 0..5 {
                jtj[(i, j)] += w * row[i] * row[j];
            }
        }
        if *w >= 1.0 {
            ss += e * e;
            inliers += 1;
        }
    }
    let dof = inliers.checked_sub(5).filter(|d| *d > 0)?;
    Some(jtj.try_inverse()? * (ss / dof as f64))
}

/// Fits `reference = k·reading + b` robustly (Huber, δ = 3 mm), with a
/// cyclic term where the pairs show one.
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
    let (period, mut fit) = match search_cyclic(&usable, span) {
        Some((p, f)) => (Some(p), f),
        None => (
            None,
            robust_fit(&usable, None).ok_or(RangeCalError::TooFew(usable.len()))?,
        ),
    };
    if let Some(c) = period.and_then(|p| cyclic_covariance(&usable, &fit, p)) {
        fit.cov = Some(c);
    }
    let cov = fit.cov.clone();
    let std = |i: usize| {
        cov.as_ref()
            .map(|c| c[(i, i)].sqrt())
            .filter(|v| v.is_finite())
    };
    let corr = |i: usize, j: usize| {
        cov.as_ref()
            .map(|c| c[(i, j)] / (c[(i, i)] * c[(j, j)]).sqrt())
            .filter(|r| r.is_finite())
    };
    let cyclic = period.map(|w| CyclicError {
        period_mm: w.period_mm,
        centre_mm: w.centre_mm,
        sin_mm: fit.coef[2],
        cos_mm: fit.coef[3],
        covariance: std::array::from_fn(|i| {
            std::array::from_fn(|j| {
                cov.as_ref()
                    .and_then(|c| c.get((2 + i, 2 + j)).copied())
                    .unwrap_or(0.0)
            })
        }),
    });
    let res = &fit.residuals;
    Ok(RangeCalibration {
        schema_version: super::files::SCHEMA_VERSION,
        created: super::files::now_rfc3339(),
        k: fit.coef[0],
        b_mm: fit.coef[1],
        rms_mm: (res.iter().map(|e| e * e).sum::<f64>() / res.len() as f64).sqrt(),
        worst_mm: res.iter().map(|e| e.abs()).fold(0.0, f64::max),
        pairs_used: usable.len(),
        pairs_rejected: rejected,
        k_std: std(0),
        b_std_mm: std(1),
        kb_correlation: corr(0, 1),
        shot_sigma_mm: Vec::new(),
        cyclic,
    })
}

/// The median of readings (`None` when there are none), mm.
fn median(readings: &[f64]) -> Option<f64> {
    crate::geometry::metrics::middle_reading(&mut readings.to_vec())
}

/// The robust scatter (1.4826 × median absolute deviation) of readings, mm.
pub fn robust_sigma(readings: &[f64]) -> Option<f64> {
    if readings.len() < 3 {
        return None;
    }
    let median = median(readings)?;
    let mut dev: Vec<f64> = readings.iter().map(|x| (x - median).abs()).collect();
    Some(1.4826 * crate::geometry::metrics::middle_reading(&mut dev)?)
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
/// (as `calibration::jobs` takes them on a live station).
const SIM_SHOTS: usize = 15;

/// Reference/reading pairs measured on the simulated station: the plate is
/// stepped along a rail from 900 to 1500 mm in 10 mm steps (dense enough to
/// see a cyclic error of 40 mm period or more), the beam aimed (with the
/// nominal galvo model) between the holes of the first ring, four aims a
/// step, and each aim's median of 15 readings paired with the reference
/// distance a technician's distance meter gives along the beam: the
/// simulator's true optical path plus that meter's own error, drawn from
/// its stated class ([`SIM_REFERENCE_SIGMA_MM`]; none on a noiseless
/// station). At the first aim of every 100 mm, the 15 raw readings also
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
    for (step, distance) in (900..=1500).step_by(10).enumerate() {
        w.place_plate(f64::from(distance))?;
        let cam_from_plate = w.config.plate.cam_from_plate();
        let sigma_here = distance % 100 == 0;
        for k in 0..4 {
            // Between holes of the first ring (pitch 45 mm): bare metal.
            let a = std::f64::consts::TAU * (f64::from(k) + 0.5) / 6.0 + 0.1 * (step % 7) as f64;
            let target =
                cam_from_plate.transform_point(&Point3::new(22.0 * a.cos(), 22.0 * a.sin(), 0.0));
            let codes = nominal.codes_for_target_in_cam(&target)?;
            w.command_galvo(codes);
            // Each pair is the median of a burst, as on a live station.
            let shots: Vec<f64> = (0..SIM_SHOTS)
                .filter_map(|_| w.measure_range().distance_mm)
                .collect();
            if sigma_here
                && out
                    .shot_sigma_mm
                    .last()
                    .is_none_or(|l| l[0] != f64::from(distance))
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

    /// Pairs along a 10 mm rail with a 0.7 mm Gaussian pair noise (seeded).
    fn rail(cyclic: impl Fn(f64) -> f64) -> Vec<(f64, f64)> {
        use rand::SeedableRng;
        let mut rng = rand_pcg::Pcg64::seed_from_u64(7);
        let (k, b) = (1.0031, -4.2);
        (0..244)
            .map(|i| {
                let reading = 900.0 + 10.0 * f64::from(i / 4);
                let n: f64 =
                    rand_distr::Distribution::sample(&rand_distr::StandardNormal, &mut rng);
                (k * reading + b + cyclic(reading) + 0.7 * n, reading)
            })
            .collect()
    }

    #[test]
    fn finds_and_corrects_a_cyclic_error() {
        let truth = |r: f64| 0.45 * (std::f64::consts::TAU * r / 237.0 + 1.1).sin();
        let c = fit(&rail(truth)).unwrap();
        let cyc = c
            .cyclic
            .expect("a 0.45 mm cyclic error over 600 mm is significant");
        assert!((cyc.period_mm - 237.0).abs() < 5.0, "{cyc:?}");
        assert!((cyc.amplitude_mm() - 0.45).abs() < 0.15, "{cyc:?}");
        let [s_sin, _, s_period] = cyc.std_mm();
        assert!(s_sin > 0.02 && s_sin < 0.2, "{cyc:?}");
        assert!(s_period > 0.5 && s_period < 20.0, "{cyc:?}");
        // The correction follows the truth to within the fit's noise.
        let worst = (900..=1500)
            .map(|r| {
                let r = f64::from(r);
                (c.correct(r) - (1.0031 * r - 4.2 + truth(r))).abs()
            })
            .fold(0.0, f64::max);
        assert!(worst < 0.3, "worst {worst}");
        // Without a cyclic error, none is claimed.
        let plain = fit(&rail(|_| 0.0)).unwrap();
        assert!(plain.cyclic.is_none(), "{:?}", plain.cyclic);
        assert!((plain.k - 1.0031).abs() < 2e-4 && (plain.b_mm + 4.2).abs() < 0.3);
    }

    /// The simulated rail's pairs show the simulator's hidden cyclic error,
    /// and the fit's term undoes it (the reading runs long by the error, so
    /// the correction is its negative) to within a few σ.
    #[test]
    fn finds_the_simulators_cyclic_error() {
        for seed in [2, 3] {
            let mut config = crate::config::StationConfig::default_sim().unwrap();
            config.sim.seed = seed;
            let physics = crate::sim::realism::RangePhysics::new(&config.sim.realism, seed);
            let (a, period, phase) = physics.cyclic.unwrap();
            let pairs = sim_pairs(&config).unwrap().pairs;
            let c = fit(&pairs).unwrap();
            let cyc = c
                .cyclic
                .unwrap_or_else(|| panic!("seed {seed}: none found"));
            assert!(
                (cyc.period_mm / period - 1.0).abs() < 0.08,
                "seed {seed}: {cyc:?} vs {period}"
            );
            // The truth at a reading: the error of the path it measures.
            let truth = |r: f64| {
                let path = c.k * r + c.b_mm;
                -a * (std::f64::consts::TAU * path / period + phase).sin()
            };
            let rms = |f: &dyn Fn(f64) -> f64| {
                let n = (900..=1500).step_by(5).count() as f64;
                ((900..=1500)
                    .step_by(5)
                    .map(|r| f(f64::from(r)).powi(2))
                    .sum::<f64>()
                    / n)
                    .sqrt()
            };
            let left = rms(&|r| cyc.at(r) - truth(r));
            let uncorrected = rms(&|r| truth(r));
            // The fit's own σ of its correction (its covariance carried
            // to each reading) accounts for what is left.
            let stated = rms(&|r| {
                let (sn, cs) = cyclic_basis(r, cyc.wave());
                let arm = r - cyc.centre_mm;
                let p = cyc.period_mm;
                let d_period =
                    -std::f64::consts::TAU * arm / (p * p) * (cyc.sin_mm * cs - cyc.cos_mm * sn);
                let j = [sn, cs, d_period];
                let mut v = 0.0;
                for (a, row) in j.iter().zip(&cyc.covariance) {
                    for (b, c) in j.iter().zip(row) {
                        v += a * b * c;
                    }
                }
                v.sqrt()
            });
            assert!(
                left < 3.0 * stated,
                "seed {seed}: {left} mm left, σ {stated} mm stated"
            );
            eprintln!(
                "seed {seed}: left {left:.3} of {uncorrected:.3} mm RMS, σ {stated:.3} stated"
            );
            assert!(
                left < 0.5 * uncorrected,
                "seed {seed}: {left} mm RMS left of {uncorrected} ({cyc:?})"
            );
        }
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
