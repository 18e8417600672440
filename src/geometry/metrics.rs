//! Error metrics with the paper's definitions (§4.2): per-point RMSE and MAE
//! over the three axes, the maximum, and the 3D Euclidean error; grouped
//! statistics (e.g. per distance group).

use std::collections::BTreeMap;

use nalgebra::Point3;
use serde::Serialize;

/// One estimate and its truth.
pub type Pair = (Point3<f64>, Point3<f64>);

/// Statistics of a set of estimate/truth pairs, mm.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct ErrorStats {
    /// `sqrt(mean((dx² + dy² + dz²)/3))` — the paper's RMSE.
    pub rmse_mm: f64,
    /// `mean((|dx| + |dy| + |dz|)/3)` — the paper's MAE.
    pub mae_mm: f64,
    /// Largest 3D Euclidean error.
    pub max_mm: f64,
    /// Mean 3D Euclidean error.
    pub mean_euclidean_mm: f64,
    /// Number of pairs.
    pub n: usize,
}

impl ErrorStats {
    /// Statistics of the pairs, or `None` for an empty set or a non-finite value.
    pub fn from_pairs(pairs: &[Pair]) -> Option<Self> {
        if pairs.is_empty() {
            return None;
        }
        let mut sq = 0.0;
        let mut abs = 0.0;
        let mut max: f64 = 0.0;
        let mut eu = 0.0;
        for (est, truth) in pairs {
            let d = est - truth;
            if !d.iter().all(|v| v.is_finite()) {
                return None;
            }
            sq += d.norm_squared() / 3.0;
            abs += (d.x.abs() + d.y.abs() + d.z.abs()) / 3.0;
            max = max.max(d.norm());
            eu += d.norm();
        }
        let n = pairs.len() as f64;
        Some(Self {
            rmse_mm: (sq / n).sqrt(),
            mae_mm: abs / n,
            max_mm: max,
            mean_euclidean_mm: eu / n,
            n: pairs.len(),
        })
    }
}

/// How well a set of covariances describes the errors they came with: the
/// fraction of 3D errors inside the 1σ, 2σ and 3σ ellipsoids and the mean
/// NEES (normalized estimation error squared, `eᵀ Σ⁻¹ e`). For a consistent
/// 3D Gaussian these are 0.199, 0.739, 0.971 and 3.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Consistency {
    /// Fraction with NEES ≤ 1.
    pub within_1sigma: f64,
    /// Fraction with NEES ≤ 4.
    pub within_2sigma: f64,
    /// Fraction with NEES ≤ 9.
    pub within_3sigma: f64,
    /// Mean NEES (ideal 3).
    pub nees_mean: f64,
    /// Errors counted (those with a positive-definite covariance).
    pub nees_n: usize,
}

/// The scalar 1σ radius of a 3D covariance, in the covariance's unit
/// (mm for mm²): √trace, the σ the operator and the records show.
pub fn sigma_radius(covariance: &nalgebra::Matrix3<f64>) -> f64 {
    covariance.trace().max(0.0).sqrt()
}

/// The median of `values` (sorted in place; NaNs sort last): the middle
/// value, or the mean of the two middle ones for an even count; `None`
/// when empty. For statistics of a figure (errors, times).
pub fn median(values: &mut [f64]) -> Option<f64> {
    values.sort_by(f64::total_cmp);
    let n = values.len();
    match n {
        0 => None,
        _ if n % 2 == 1 => Some(values[n / 2]),
        _ => Some((values[n / 2 - 1] + values[n / 2]) / 2.0),
    }
}

/// The middle reading of `values` (sorted in place; NaNs sort last): one
/// of the readings themselves, the upper of the two middle ones for an
/// even count, as a rangefinder's median filter gives it; `None` when
/// empty. For a burst of readings of one quantity.
pub fn middle_reading(values: &mut [f64]) -> Option<f64> {
    values.sort_by(f64::total_cmp);
    values.get(values.len() / 2).copied()
}

/// The columns `√λ v` of a covariance's eigen-decomposition, whose outer
/// products add up to it: the 1σ directions along which a calibration is
/// moved to carry its uncertainty into what it computes (negative
/// eigenvalues of a rounded matrix dropped).
pub fn square_root_columns(cov: &nalgebra::DMatrix<f64>) -> Vec<Vec<f64>> {
    let eig = cov.clone().symmetric_eigen();
    (0..cov.nrows())
        .filter(|&i| eig.eigenvalues[i] > 0.0 && eig.eigenvalues[i].is_finite())
        .map(|i| {
            let s = eig.eigenvalues[i].sqrt();
            eig.eigenvectors.column(i).iter().map(|v| v * s).collect()
        })
        .collect()
}

/// The NEES `eᵀ Σ⁻¹ e` of an error `e` (mm) under its covariance (mm²);
/// `None` when the covariance is not positive definite.
pub fn nees(error: &nalgebra::Vector3<f64>, covariance: &nalgebra::Matrix3<f64>) -> Option<f64> {
    let chol = nalgebra::Cholesky::new(*covariance)?;
    let v = error.dot(&chol.solve(error));
    v.is_finite().then_some(v)
}

impl Consistency {
    /// The consistency of (error, covariance) pairs; `None` when none has a
    /// positive-definite covariance.
    pub fn from_errors(
        errors: impl IntoIterator<Item = (nalgebra::Vector3<f64>, nalgebra::Matrix3<f64>)>,
    ) -> Option<Self> {
        let values: Vec<f64> = errors
            .into_iter()
            .filter_map(|(e, c)| nees(&e, &c))
            .collect();
        if values.is_empty() {
            return None;
        }
        let n = values.len() as f64;
        let within = |k2: f64| values.iter().filter(|v| **v <= k2).count() as f64 / n;
        Some(Self {
            within_1sigma: within(1.0),
            within_2sigma: within(4.0),
            within_3sigma: within(9.0),
            nees_mean: values.iter().sum::<f64>() / n,
            nees_n: values.len(),
        })
    }
}

/// Statistics per group key (e.g. the distance group in mm), sorted by key.
pub fn grouped_stats<K: Ord + Copy>(
    samples: &[(K, Point3<f64>, Point3<f64>)],
) -> BTreeMap<K, ErrorStats> {
    let mut groups: BTreeMap<K, Vec<Pair>> = BTreeMap::new();
    for (k, e, t) in samples {
        groups.entry(*k).or_default().push((*e, *t));
    }
    groups
        .into_iter()
        .filter_map(|(k, v)| ErrorStats::from_pairs(&v).map(|s| (k, s)))
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn square_root_columns_rebuild_the_covariance() {
        let m = nalgebra::DMatrix::from_row_slice(2, 2, &[4.0, 1.2, 1.2, 1.0]);
        let cols = square_root_columns(&m);
        let mut back = nalgebra::DMatrix::zeros(2, 2);
        for c in &cols {
            let v = nalgebra::DVector::from_vec(c.clone());
            back += &v * v.transpose();
        }
        assert!((back - m).norm() < 1e-12);
    }

    #[test]
    fn gaussian_errors_under_their_own_covariance_are_consistent() {
        use rand::SeedableRng;
        use rand_distr::{Distribution, StandardNormal};
        let mut rng = rand_pcg::Pcg64::seed_from_u64(7);
        // An anisotropic covariance: σ = 0.3, 0.5 and 2 mm along rotated axes.
        let r = nalgebra::Rotation3::from_euler_angles(0.3, -0.5, 1.1);
        let l =
            r.matrix() * nalgebra::Matrix3::from_diagonal(&nalgebra::Vector3::new(0.3, 0.5, 2.0));
        let cov = l * l.transpose();
        let errors = (0..20_000).map(|_| {
            let z = nalgebra::Vector3::from_fn(|_, _| StandardNormal.sample(&mut rng));
            (l * z, cov)
        });
        let c = Consistency::from_errors(errors).unwrap();
        assert!((c.within_1sigma - 0.199).abs() < 0.01, "{c:?}");
        assert!((c.within_2sigma - 0.739).abs() < 0.01, "{c:?}");
        assert!((c.within_3sigma - 0.971).abs() < 0.005, "{c:?}");
        assert!((c.nees_mean - 3.0).abs() < 0.1, "{c:?}");
        // Twice the error: the ellipsoids hold fewer, the NEES is four times.
        let c2 = Consistency::from_errors([(
            nalgebra::Vector3::new(0.6, 0.0, 0.0),
            nalgebra::Matrix3::identity() * 0.09,
        )])
        .unwrap();
        assert!((c2.nees_mean - 4.0).abs() < 1e-9);
        assert_eq!(c2.within_2sigma, 1.0);
        assert_eq!(c2.within_1sigma, 0.0);
        assert!(
            Consistency::from_errors([(nalgebra::Vector3::x(), nalgebra::Matrix3::zeros())])
                .is_none()
        );
    }
    use approx::assert_relative_eq;

    #[test]
    fn paper_definitions_on_known_errors() {
        let t = Point3::new(0.0, 0.0, 1000.0);
        let pairs = [
            (Point3::new(3.0, 0.0, 1004.0), t),  // |d| = 5
            (Point3::new(0.0, -1.0, 1000.0), t), // |d| = 1
        ];
        let s = ErrorStats::from_pairs(&pairs).unwrap();
        assert_relative_eq!(
            s.rmse_mm,
            ((25.0 / 3.0 + 1.0 / 3.0) / 2.0f64).sqrt(),
            epsilon = 1e-12
        );
        assert_relative_eq!(s.mae_mm, (7.0 / 3.0 + 1.0 / 3.0) / 2.0, epsilon = 1e-12);
        assert_relative_eq!(s.max_mm, 5.0, epsilon = 1e-12);
        assert_relative_eq!(s.mean_euclidean_mm, 3.0, epsilon = 1e-12);
        assert!(ErrorStats::from_pairs(&[]).is_none());
        assert!(ErrorStats::from_pairs(&[(Point3::new(f64::NAN, 0.0, 0.0), t)]).is_none());
    }

    #[test]
    fn groups_are_kept_apart() {
        let t = Point3::origin();
        let samples = [
            (900, Point3::new(1.0, 1.0, 1.0), t),
            (1500, Point3::new(3.0, 3.0, 3.0), t),
            (900, Point3::new(-1.0, -1.0, -1.0), t),
        ];
        let g = grouped_stats(&samples);
        assert_eq!(g.len(), 2);
        assert_eq!(g[&900].n, 2);
        assert_relative_eq!(g[&900].rmse_mm, 1.0, epsilon = 1e-12);
        assert_relative_eq!(g[&1500].mae_mm, 3.0, epsilon = 1e-12);
    }
}
