//! Torch frame from fiducials (the paper's three-point construction §3.5),
//! nozzle offset and re-localization, least-squares rigid fit (Kabsch with
//! the reflection guard), pivot calibration and sphere fit.

use nalgebra::{
    DMatrix, DVector, Isometry3, Matrix3, Point3, Rotation3, Translation3, UnitQuaternion, Vector3,
};

use super::{GeometryError, Result, ensure_finite};

/// Smallest |AB × AC| relative to |AB||AC| accepted as non-collinear.
const MIN_SINE: f64 = 1e-6;

/// The orthonormal torch frame built from fiducials A, B, C:
/// `e1 = AB/|AB|`, `e3 = AB×AC/|AB×AC|`, `e2 = e3×e1`, origin A.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TorchFrame {
    /// Pose of the torch frame in the frame the fiducials were given in.
    pub world_from_torch: Isometry3<f64>,
}

impl TorchFrame {
    /// Builds the frame; collinear or coincident fiducials are refused.
    pub fn from_fiducials(a: &Point3<f64>, b: &Point3<f64>, c: &Point3<f64>) -> Result<Self> {
        for p in [a, b, c] {
            ensure_finite("fiducial", p.coords.as_slice())?;
        }
        let ab = b - a;
        let ac = c - a;
        let cross = ab.cross(&ac);
        let scale = ab.norm() * ac.norm();
        if scale <= 0.0 || cross.norm() <= MIN_SINE * scale {
            return Err(GeometryError::Degenerate("torch fiducials are collinear"));
        }
        let e1 = ab.normalize();
        let e3 = cross.normalize();
        let e2 = e3.cross(&e1);
        let rot = Rotation3::from_basis_unchecked(&[e1, e2, e3]);
        Ok(Self {
            world_from_torch: Isometry3::from_parts(
                Translation3::from(a.coords),
                UnitQuaternion::from_rotation_matrix(&rot),
            ),
        })
    }

    /// The nozzle offset `G = (AD·e1, AD·e2, AD·e3)` of a measured tip D.
    pub fn nozzle_offset(&self, tip_in_world: &Point3<f64>) -> Point3<f64> {
        self.world_from_torch.inverse_transform_point(tip_in_world)
    }

    /// Re-localizes the tip: `tip = R·G + A`.
    pub fn tip(&self, nozzle_offset: &Point3<f64>) -> Point3<f64> {
        self.world_from_torch.transform_point(nozzle_offset)
    }
}

/// Result of a least-squares rigid fit.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RigidFit {
    /// Maps model points onto measured points.
    pub measured_from_model: Isometry3<f64>,
    /// Root-mean-square distance of fitted model points to measured ones, mm.
    pub rms_mm: f64,
}

/// Kabsch/Umeyama rigid fit (no scale) of `model` onto `measured`, N ≥ 3,
/// with the reflection guard. Collinear configurations are refused.
pub fn fit_rigid(model: &[Point3<f64>], measured: &[Point3<f64>]) -> Result<RigidFit> {
    if model.len() != measured.len() {
        return Err(GeometryError::Degenerate(
            "model and measured point sets differ in length",
        ));
    }
    if model.len() < 3 {
        return Err(GeometryError::TooFewPoints {
            what: "rigid fit",
            needed: 3,
            got: model.len(),
        });
    }
    for p in model.iter().chain(measured) {
        ensure_finite("rigid-fit point", p.coords.as_slice())?;
    }
    let n = model.len() as f64;
    let cm = model.iter().fold(Vector3::zeros(), |s, p| s + p.coords) / n;
    let cs = measured.iter().fold(Vector3::zeros(), |s, p| s + p.coords) / n;
    let mut h = Matrix3::zeros();
    for (m, s) in model.iter().zip(measured) {
        h += (m.coords - cm) * (s.coords - cs).transpose();
    }
    let svd = h.svd(true, true);
    let (Some(u), Some(v_t)) = (svd.u, svd.v_t) else {
        return Err(GeometryError::Degenerate("rigid-fit SVD failed"));
    };
    let sv = svd.singular_values;
    let mut sorted = [sv[0], sv[1], sv[2]];
    sorted.sort_by(|a, b| b.total_cmp(a));
    if sorted[0] <= 0.0 || sorted[1] <= MIN_SINE * sorted[0] {
        return Err(GeometryError::Degenerate("rigid-fit points are collinear"));
    }
    let v = v_t.transpose();
    let d = (v * u.transpose()).determinant().signum();
    let fix = Matrix3::from_diagonal(&Vector3::new(1.0, 1.0, d));
    let r = v * fix * u.transpose();
    let rot = UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(r));
    let t = cs - rot * cm;
    let iso = Isometry3::from_parts(Translation3::from(t), rot);
    let sq: f64 = model
        .iter()
        .zip(measured)
        .map(|(m, s)| (iso.transform_point(m) - s).norm_squared())
        .sum();
    Ok(RigidFit {
        measured_from_model: iso,
        rms_mm: (sq / n).sqrt(),
    })
}

/// Result of a pivot calibration.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PivotFit {
    /// The fixed tip in the torch frame.
    pub tip_in_torch: Point3<f64>,
    /// The fixed pivot point in the world (camera) frame.
    pub pivot_in_world: Point3<f64>,
    /// RMS of `R_i·tip + t_i − pivot` over the poses, mm.
    pub rms_mm: f64,
    /// Standard deviation of each coordinate of `tip_in_torch`, mm, from
    /// the least squares' residual variance; `None` with no redundancy.
    pub tip_std_mm: Option<[f64; 3]>,
    /// Standard deviation of each coordinate of `pivot_in_world`, mm (as
    /// `tip_std_mm`).
    pub pivot_std_mm: Option<[f64; 3]>,
}

/// Pivot calibration: the torch turned about its fixed tip. Solves
/// `R_i·p_t + t_i = p_w` for p_t and p_w by linear least squares.
pub fn pivot_calibration(world_from_torch: &[Isometry3<f64>]) -> Result<PivotFit> {
    let n = world_from_torch.len();
    if n < 3 {
        return Err(GeometryError::TooFewPoints {
            what: "pivot calibration",
            needed: 3,
            got: n,
        });
    }
    let mut a = DMatrix::zeros(3 * n, 6);
    let mut b = DVector::zeros(3 * n);
    for (i, pose) in world_from_torch.iter().enumerate() {
        let r = pose.rotation.to_rotation_matrix().into_inner();
        let t = pose.translation.vector;
        ensure_finite("pivot pose", t.as_slice())?;
        a.view_mut((3 * i, 0), (3, 3)).copy_from(&r);
        a.view_mut((3 * i, 3), (3, 3))
            .copy_from(&(-Matrix3::identity()));
        b.rows_mut(3 * i, 3).copy_from(&(-t));
    }
    let svd = a.clone().svd(true, true);
    let sv = &svd.singular_values;
    let max = sv.max();
    if max <= 0.0 || sv.min() <= 1e-6 * max {
        return Err(GeometryError::Degenerate(
            "pivot poses do not rotate about two or more axes",
        ));
    }
    let x = svd
        .solve(&b, 1e-12)
        .map_err(|_| GeometryError::Degenerate("pivot least squares failed"))?;
    let residual = &a * &x - &b;
    // Covariance s²(AᵀA)⁻¹ with s² the residual variance per equation.
    let dof = 3 * n - 6;
    let inverse = (dof > 0)
        .then(|| (a.transpose() * &a).try_inverse())
        .flatten();
    let s2 = residual.norm_squared() / dof.max(1) as f64;
    let std_of = |k: usize| {
        inverse
            .as_ref()
            .map(|inv| [0, 1, 2].map(|i| (s2 * inv[(k + i, k + i)]).max(0.0).sqrt()))
    };
    let (tip_std_mm, pivot_std_mm) = (std_of(0), std_of(3));
    Ok(PivotFit {
        tip_in_torch: Point3::new(x[0], x[1], x[2]),
        pivot_in_world: Point3::new(x[3], x[4], x[5]),
        rms_mm: (residual.norm_squared() / n as f64).sqrt(),
        tip_std_mm,
        pivot_std_mm,
    })
}

/// Least-squares sphere (algebraic fit) through ≥ 4 non-coplanar points:
/// returns centre and radius.
pub fn fit_sphere(points: &[Point3<f64>]) -> Result<(Point3<f64>, f64)> {
    if points.len() < 4 {
        return Err(GeometryError::TooFewPoints {
            what: "sphere fit",
            needed: 4,
            got: points.len(),
        });
    }
    // |p|² = 2 c·p + (r² − |c|²)
    let n = points.len();
    let mut a = DMatrix::zeros(n, 4);
    let mut b = DVector::zeros(n);
    for (i, p) in points.iter().enumerate() {
        ensure_finite("sphere point", p.coords.as_slice())?;
        a[(i, 0)] = 2.0 * p.x;
        a[(i, 1)] = 2.0 * p.y;
        a[(i, 2)] = 2.0 * p.z;
        a[(i, 3)] = 1.0;
        b[i] = p.coords.norm_squared();
    }
    let svd = a.svd(true, true);
    let sv = &svd.singular_values;
    if sv.min() <= 1e-9 * sv.max() {
        return Err(GeometryError::Degenerate("sphere points are coplanar"));
    }
    let x = svd
        .solve(&b, 1e-15)
        .map_err(|_| GeometryError::Degenerate("sphere least squares failed"))?;
    let c = Point3::new(x[0], x[1], x[2]);
    let r2 = x[3] + c.coords.norm_squared();
    if r2 <= 0.0 {
        return Err(GeometryError::Degenerate("sphere fit gave no real radius"));
    }
    Ok((c, r2.sqrt()))
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_relative_eq;
    use proptest::prelude::*;

    fn fiducials() -> [Point3<f64>; 4] {
        [
            Point3::new(0.0, 0.0, 0.0),
            Point3::new(90.0, 5.0, 0.0),
            Point3::new(10.0, 55.0, 3.0),
            Point3::new(70.0, 50.0, -4.0),
        ]
    }

    fn pose(rx: f64, ry: f64, rz: f64, t: Vector3<f64>) -> Isometry3<f64> {
        Isometry3::from_parts(
            Translation3::from(t),
            UnitQuaternion::from_euler_angles(rx, ry, rz),
        )
    }

    #[test]
    fn paper_construction_gives_the_known_frame() {
        let a = Point3::new(1.0, 2.0, 3.0);
        let f = TorchFrame::from_fiducials(
            &a,
            &Point3::new(3.0, 2.0, 3.0),
            &Point3::new(1.0, 5.0, 3.0),
        )
        .unwrap();
        // Axes align with the world: G equals AD.
        let d = Point3::new(4.0, -1.0, 10.0);
        assert_relative_eq!(
            f.nozzle_offset(&d),
            Point3::new(3.0, -3.0, 7.0),
            epsilon = 1e-12
        );
        assert_relative_eq!(f.tip(&Point3::new(3.0, -3.0, 7.0)), d, epsilon = 1e-12);
    }

    #[test]
    fn collinear_fiducials_are_refused() {
        let a = Point3::new(0.0, 0.0, 0.0);
        let r = TorchFrame::from_fiducials(
            &a,
            &Point3::new(1.0, 1.0, 1.0),
            &Point3::new(2.0, 2.0, 2.0),
        );
        assert!(matches!(r, Err(GeometryError::Degenerate(_))));
        assert!(fit_rigid(&[a, a, a], &[a, a, a]).is_err());
        assert!(matches!(
            fit_rigid(&[a, a], &[a, a]),
            Err(GeometryError::TooFewPoints { .. })
        ));
    }

    #[test]
    fn kabsch_never_returns_a_reflection() {
        // Mirror-image data: the best proper rotation, not a reflection.
        let model = fiducials();
        let measured: Vec<_> = model.iter().map(|p| Point3::new(-p.x, p.y, p.z)).collect();
        let fit = fit_rigid(&model, &measured).unwrap();
        let det = fit
            .measured_from_model
            .rotation
            .to_rotation_matrix()
            .matrix()
            .determinant();
        assert_relative_eq!(det, 1.0, epsilon = 1e-9);
        assert!(fit.rms_mm > 1.0);
    }

    #[test]
    fn pivot_calibration_recovers_tip_and_pivot() {
        let tip_in_torch = Point3::new(12.0, -8.0, 120.0);
        let pivot = Point3::new(100.0, -50.0, 1200.0);
        let poses: Vec<_> = [
            (0.0, 0.0, 0.0),
            (0.3, 0.0, 0.1),
            (0.0, 0.4, -0.2),
            (-0.3, 0.2, 0.5),
            (0.2, -0.3, 1.0),
        ]
        .iter()
        .map(|&(rx, ry, rz)| {
            let rot = UnitQuaternion::from_euler_angles(rx, ry, rz);
            let t = pivot.coords - rot * tip_in_torch.coords;
            Isometry3::from_parts(Translation3::from(t), rot)
        })
        .collect();
        let fit = pivot_calibration(&poses).unwrap();
        assert_relative_eq!(fit.tip_in_torch, tip_in_torch, epsilon = 1e-6);
        assert_relative_eq!(fit.pivot_in_world, pivot, epsilon = 1e-6);
        assert!(fit.rms_mm < 1e-6);
        // One rotation axis only cannot fix the tip along that axis.
        let same = vec![poses[0]; 4];
        assert!(pivot_calibration(&same).is_err());
    }

    #[test]
    fn sphere_fit_recovers_centre_and_radius() {
        let c = Point3::new(5.0, -3.0, 900.0);
        let pts: Vec<_> = [
            (0.1, 0.2),
            (1.0, 0.5),
            (2.0, 1.2),
            (3.0, 2.0),
            (4.0, 0.3),
            (5.0, 2.9),
        ]
        .iter()
        .map(|&(th, ph): &(f64, f64)| {
            c + Vector3::new(th.sin() * ph.cos(), th.sin() * ph.sin(), th.cos()) * 130.0
        })
        .collect();
        let (centre, r) = fit_sphere(&pts).unwrap();
        assert_relative_eq!(centre, c, epsilon = 1e-6);
        assert_relative_eq!(r, 130.0, epsilon = 1e-6);
        let flat: Vec<_> = (0..6)
            .map(|i| Point3::new(f64::from(i), f64::from(i * i), 0.0))
            .collect();
        assert!(fit_sphere(&flat).is_err());
    }

    proptest! {
        #[test]
        fn frame_construction_is_invariant_under_rigid_motion(
            rx in -3.0f64..3.0, ry in -1.5f64..1.5, rz in -3.0f64..3.0,
            tx in -1000.0f64..1000.0, ty in -1000.0f64..1000.0, tz in 0.0f64..2000.0,
        ) {
            let [a, b, c, _] = fiducials();
            let tip = Point3::new(30.0, -20.0, 130.0);
            let g = TorchFrame::from_fiducials(&a, &b, &c).unwrap().nozzle_offset(&tip);
            let m = pose(rx, ry, rz, Vector3::new(tx, ty, tz));
            let moved = TorchFrame::from_fiducials(
                &m.transform_point(&a), &m.transform_point(&b), &m.transform_point(&c)).unwrap();
            // Same offset at the new pose re-localizes the moved tip.
            prop_assert!((moved.tip(&g) - m.transform_point(&tip)).norm() < 1e-9);
            prop_assert!((moved.nozzle_offset(&m.transform_point(&tip)) - g).norm() < 1e-9);
        }

        #[test]
        fn kabsch_recovers_a_pose_within_a_noise_bound(
            rx in -3.0f64..3.0, ry in -1.5f64..1.5, rz in -3.0f64..3.0,
            tx in -500.0f64..500.0, tz in 500.0f64..1500.0,
            sigma in 0.0f64..0.5, seed in 0u64..1000,
        ) {
            let model = fiducials();
            let truth = pose(rx, ry, rz, Vector3::new(tx, 0.0, tz));
            // Deterministic bounded perturbation of amplitude sigma.
            let mut s = seed.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            let mut noise = || {
                s = s.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
                ((s >> 11) as f64 / (1u64 << 53) as f64 * 2.0 - 1.0) * sigma
            };
            let measured: Vec<_> = model.iter()
                .map(|p| truth.transform_point(p) + Vector3::new(noise(), noise(), noise()))
                .collect();
            let fit = fit_rigid(&model, &measured).unwrap();
            let tip = Point3::new(30.0, -20.0, 130.0);
            let err = (fit.measured_from_model.transform_point(&tip) - truth.transform_point(&tip)).norm();
            // A 130 mm lever over a ~90 mm marker span amplifies noise; the
            // bound scales with the perturbation amplitude.
            prop_assert!(err <= 1e-9 + 12.0 * sigma, "err {} sigma {}", err, sigma);
            prop_assert!(fit.rms_mm <= 1e-9 + 1.8 * sigma);
        }
    }
}
