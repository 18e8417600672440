//! Nonlinear least squares for the calibrations and the pose fit: a
//! residual function of a parameter vector, handed to the `levenberg-marquardt` crate with a
//! central-difference Jacobian (one step size per parameter).

use levenberg_marquardt::{LeastSquaresProblem, LevenbergMarquardt};
use nalgebra::storage::Owned;
use nalgebra::{DMatrix, DVector, Dyn};

/// A problem given by its residuals; `None` means "not defined here".
struct Numeric<'a, F: Fn(&[f64]) -> Option<DVector<f64>>> {
    residuals: F,
    steps: &'a [f64],
    params: DVector<f64>,
}

impl<F: Fn(&[f64]) -> Option<DVector<f64>>> LeastSquaresProblem<f64, Dyn, Dyn> for Numeric<'_, F> {
    type ResidualStorage = Owned<f64, Dyn>;
    type JacobianStorage = Owned<f64, Dyn, Dyn>;
    type ParameterStorage = Owned<f64, Dyn>;

    fn set_params(&mut self, x: &DVector<f64>) {
        self.params.copy_from(x);
    }

    fn params(&self) -> DVector<f64> {
        self.params.clone()
    }

    fn residuals(&self) -> Option<DVector<f64>> {
        (self.residuals)(self.params.as_slice())
    }

    fn jacobian(&self) -> Option<DMatrix<f64>> {
        jacobian(&self.residuals, self.params.as_slice(), self.steps)
    }
}

/// The residuals' Jacobian at `params` by central differences, one step
/// per parameter; `None` where the residuals are not defined.
pub fn jacobian(
    residuals: impl Fn(&[f64]) -> Option<DVector<f64>>,
    params: &[f64],
    steps: &[f64],
) -> Option<DMatrix<f64>> {
    let mut p = params.to_vec();
    let mut columns = Vec::with_capacity(steps.len());
    for (k, h) in steps.iter().enumerate() {
        let x = p[k];
        p[k] = x + h;
        let plus = residuals(&p)?;
        p[k] = x - h;
        let minus = residuals(&p)?;
        p[k] = x;
        columns.push((plus - minus) / (2.0 * h));
    }
    Some(DMatrix::from_columns(&columns))
}

/// The solver stopped short of a minimum, and the reason it gives.
#[derive(Debug, PartialEq, thiserror::Error)]
#[error("Levenberg–Marquardt stopped: {0:?}")]
pub struct LmError(pub levenberg_marquardt::TerminationReason);

/// Minimizes the squared residuals from `start`; `steps` (one per
/// parameter) are the finite-difference steps. Returns the parameters, or
/// why the solver stopped short.
pub fn minimize(
    residuals: impl Fn(&[f64]) -> Option<DVector<f64>>,
    start: &[f64],
    steps: &[f64],
) -> Result<Vec<f64>, LmError> {
    let problem = Numeric {
        residuals,
        steps,
        params: DVector::from_column_slice(start),
    };
    let (solved, report) = LevenbergMarquardt::new()
        .with_patience(200)
        .minimize(problem);
    if !report.termination.was_successful() {
        return Err(LmError(report.termination));
    }
    Ok(solved.params.as_slice().to_vec())
}

/// The parameters' covariance at the solution `at`: s²(JᵀJ)⁻¹ with the
/// Jacobian of `residuals` by central differences (`steps`, one per
/// parameter) and s² the residuals' variance per degree of freedom.
/// `None`: no more residuals than parameters, a residual not defined
/// near `at`, or the parameters not determined (JᵀJ singular).
pub fn covariance_at(
    residuals: impl Fn(&[f64]) -> Option<DVector<f64>>,
    at: &[f64],
    steps: &[f64],
) -> Option<DMatrix<f64>> {
    let r0 = residuals(at)?;
    let (m, n) = (r0.len(), at.len());
    if m <= n || steps.len() != n {
        return None;
    }
    let mut j = DMatrix::zeros(m, n);
    for (k, step) in steps.iter().enumerate() {
        let (mut plus, mut minus) = (at.to_vec(), at.to_vec());
        plus[k] += step;
        minus[k] -= step;
        let d = (residuals(&plus)? - residuals(&minus)?) / (2.0 * step);
        j.set_column(k, &d);
    }
    let s2 = r0.norm_squared() / (m - n) as f64;
    let cov = (j.transpose() * &j).try_inverse()? * s2;
    cov.iter().all(|v| v.is_finite()).then_some(cov)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_covariance_of_a_line_fit_is_the_textbook_one() {
        // y = a + b·x with residual noise: σ_b² = s² / Σ(x − x̄)².
        let xs: Vec<f64> = (0..10).map(f64::from).collect();
        let noise = [0.1, -0.2, 0.05, 0.15, -0.1, 0.0, 0.2, -0.15, 0.1, -0.05];
        let ys: Vec<f64> = xs
            .iter()
            .zip(noise)
            .map(|(x, e)| 1.0 + 2.0 * x + e)
            .collect();
        let r = |p: &[f64]| {
            Some(DVector::from_iterator(
                xs.len(),
                xs.iter().zip(&ys).map(|(x, y)| p[0] + p[1] * x - y),
            ))
        };
        let p = minimize(r, &[0.0, 0.0], &[1e-6, 1e-6]).unwrap();
        let cov = covariance_at(r, &p, &[1e-6, 1e-6]).unwrap();
        let rss: f64 = r(&p).unwrap().norm_squared();
        let sxx: f64 = xs.iter().map(|x| (x - 4.5).powi(2)).sum();
        let expected = rss / 8.0 / sxx;
        assert!(
            (cov[(1, 1)] - expected).abs() < 1e-6 * expected.max(1e-12) + 1e-9,
            "{cov} vs {expected}"
        );
        assert!(
            covariance_at(r, &p, &[1e-6]).is_none(),
            "a step per parameter is needed"
        );
    }

    #[test]
    fn fits_a_known_exponential() {
        // y = a·exp(b·x) with a = 2, b = −0.3, sampled without noise.
        let xs: Vec<f64> = (0..20).map(f64::from).collect();
        let ys: Vec<f64> = xs.iter().map(|x| 2.0 * (-0.3 * x).exp()).collect();
        let r = |p: &[f64]| {
            Some(DVector::from_iterator(
                xs.len(),
                xs.iter().zip(&ys).map(|(x, y)| p[0] * (p[1] * x).exp() - y),
            ))
        };
        let p = minimize(r, &[1.0, 0.0], &[1e-6, 1e-6]).unwrap();
        assert!(
            (p[0] - 2.0).abs() < 1e-6 && (p[1] + 0.3).abs() < 1e-6,
            "{p:?}"
        );
    }
}
