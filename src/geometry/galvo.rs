//! Dual-mirror galvanometer beam model: mechanical angles → beam ray in the
//! galvo frame and back (closed form), the f-θ mapping, and 16-bit codes.
//!
//! Galvo frame G: origin at the pivot of the second (Y) mirror, z the exit
//! direction at zero deflection, x horizontal, y vertical. The beam meets the
//! X mirror first; the mirrors are `e` apart along the beam. A mirror turned
//! by θ deflects the beam by 2θ (optical angle).

use nalgebra::{Isometry3, Point3, Unit, Vector3};
use serde::{Deserialize, Serialize};

use super::{GeometryError, Result, ensure_finite};

/// Mechanical mirror angles, radians.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct MirrorAngles {
    /// X mirror angle, rad.
    pub x_rad: f64,
    /// Y mirror angle, rad.
    pub y_rad: f64,
}

/// The beam leaving the scan head, in the frame named by the function that
/// returned it (`beam_in_galvo`, `beam_in_cam`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BeamRay {
    /// Where the beam leaves the Y mirror.
    pub origin: Point3<f64>,
    /// Unit direction of the beam.
    pub direction: Unit<Vector3<f64>>,
    /// Path length from the X mirror to the exit point, mm: the part of the
    /// rangefinder's path inside the head that varies with the X angle.
    pub internal_path_mm: f64,
}

impl BeamRay {
    /// The point at `length_mm` along the beam from its exit point.
    pub fn at(&self, length_mm: f64) -> Point3<f64> {
        self.origin + self.direction.into_inner() * length_mm
    }

    /// The same beam expressed in another frame: `to_from_this` maps this
    /// ray's frame into the new one.
    pub fn transformed(&self, to_from_this: &Isometry3<f64>) -> BeamRay {
        BeamRay {
            origin: to_from_this.transform_point(&self.origin),
            direction: Unit::new_unchecked(to_from_this.transform_vector(&self.direction)),
            internal_path_mm: self.internal_path_mm,
        }
    }
}

/// Geometry of the scan head.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct GalvoGeometry {
    /// Distance between the X and Y mirrors along the beam, mm.
    pub mirror_separation_mm: f64,
    /// Non-orthogonality of the axes: the X deflection leaks into the Y
    /// deflection by this factor (optical `ay' = ay + skew·ax`).
    #[serde(default)]
    pub axis_skew_rad: f64,
}

impl GalvoGeometry {
    /// The beam for the given mechanical angles.
    pub fn beam_in_galvo(&self, angles: MirrorAngles) -> Result<BeamRay> {
        ensure_finite("mirror angles", &[angles.x_rad, angles.y_rad])?;
        let ax = 2.0 * angles.x_rad;
        let ay = 2.0 * angles.y_rad + self.axis_skew_rad * ax;
        if ax.abs() >= std::f64::consts::FRAC_PI_2 || ay.abs() >= std::f64::consts::FRAC_PI_2 {
            return Err(GeometryError::OutOfDomain(
                "mirror angle deflects the beam by 90° or more",
            ));
        }
        let e = self.mirror_separation_mm;
        let tx = ax.tan();
        // After the X mirror the beam's x-slope, relative to its path length
        // in the Y mirror's plane of incidence, is tan(ax); the Y mirror keeps it.
        let direction = Unit::new_normalize(Vector3::new(tx, ay.sin(), ay.cos()));
        Ok(BeamRay {
            origin: Point3::new(e * tx, 0.0, 0.0),
            direction,
            internal_path_mm: e / ax.cos(),
        })
    }

    /// The mechanical angles whose beam passes through `target_in_galvo`.
    pub fn angles_for_target(&self, target_in_galvo: &Point3<f64>) -> Result<MirrorAngles> {
        ensure_finite("galvo target", target_in_galvo.coords.as_slice())?;
        let p = target_in_galvo;
        if p.z <= 0.0 {
            return Err(GeometryError::OutOfDomain(
                "target lies behind the scan head",
            ));
        }
        let ay = p.y.atan2(p.z);
        let in_plane = (p.y * p.y + p.z * p.z).sqrt();
        let ax = (p.x / (self.mirror_separation_mm + in_plane)).atan();
        Ok(MirrorAngles {
            x_rad: ax / 2.0,
            y_rad: (ay - self.axis_skew_rad * ax) / 2.0,
        })
    }
}

/// A pair of 16-bit galvo command codes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
pub struct GalvoCodes {
    /// X axis code.
    pub x: u16,
    /// Y axis code.
    pub y: u16,
}

impl GalvoCodes {
    /// Both axes at mid range.
    pub const CENTER: GalvoCodes = GalvoCodes { x: 32768, y: 32768 };
}

/// The whole steering model: scan-head geometry, per-axis code maps and
/// the head's pose in the camera frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GalvoModel {
    /// Pose of the scan head's frame in the camera frame.
    pub cam_from_galvo: Isometry3<f64>,
    /// Mirror separation and axis skew.
    pub geometry: GalvoGeometry,
    /// The x axis's code-to-angle map.
    pub x_map: GalvoCodeMap,
    /// The y axis's code-to-angle map.
    pub y_map: GalvoCodeMap,
}

impl GalvoModel {
    /// Mechanical angles the codes command.
    pub fn angles(&self, codes: GalvoCodes) -> MirrorAngles {
        MirrorAngles {
            x_rad: self.x_map.angle_rad(codes.x),
            y_rad: self.y_map.angle_rad(codes.y),
        }
    }

    /// The beam for given angles, camera frame.
    pub fn beam_in_cam_for_angles(&self, angles: MirrorAngles) -> Result<BeamRay> {
        Ok(self
            .geometry
            .beam_in_galvo(angles)?
            .transformed(&self.cam_from_galvo))
    }

    /// The beam for given codes, camera frame.
    pub fn beam_in_cam(&self, codes: GalvoCodes) -> Result<BeamRay> {
        self.beam_in_cam_for_angles(self.angles(codes))
    }

    /// Mechanical angles that aim the beam through a camera-frame point.
    pub fn angles_for_target_in_cam(&self, target_in_cam: &Point3<f64>) -> Result<MirrorAngles> {
        let target_in_galvo = self.cam_from_galvo.inverse_transform_point(target_in_cam);
        self.geometry.angles_for_target(&target_in_galvo)
    }

    /// The same beams with the Y axis's zero code moved to `zero_code`.
    ///
    /// An offset of the Y zero code and a turn of the head about its x axis
    /// produce identical beams (the Y mirror's deflection is a rotation about
    /// that axis), so no measurement can tell them apart: calibration fixes
    /// the Y zero code (the gauge) and this re-expresses any model in it.
    pub fn with_y_zero_code(&self, zero_code: f64) -> GalvoModel {
        // θy_self = θy_new + (z_new − z_self)·g; the optical Y angle grows by
        // twice that, and a beam with ay + φ is the beam with ay turned by −φ
        // about the head's x axis.
        let phi = 2.0 * (zero_code - self.y_map.zero_code) * self.y_map.rad_per_code;
        let turn = nalgebra::UnitQuaternion::from_axis_angle(&Vector3::x_axis(), -phi);
        GalvoModel {
            cam_from_galvo: self.cam_from_galvo * Isometry3::from_parts(Default::default(), turn),
            y_map: GalvoCodeMap {
                zero_code,
                ..self.y_map
            },
            ..*self
        }
    }

    /// The nearest codes that aim the beam through a camera-frame point.
    pub fn codes_for_target_in_cam(&self, target_in_cam: &Point3<f64>) -> Result<GalvoCodes> {
        let a = self.angles_for_target_in_cam(target_in_cam)?;
        Ok(GalvoCodes {
            x: self.x_map.code(a.x_rad)?,
            y: self.y_map.code(a.y_rad)?,
        })
    }
}

/// f-θ lens mapping of the paper (§3.2): position `f·tan θ` on the work
/// plane for a deflection θ.
pub fn ftheta_position_mm(focal_mm: f64, theta_rad: f64) -> f64 {
    focal_mm * theta_rad.tan()
}

/// Inverse of [`ftheta_position_mm`].
pub fn ftheta_angle_rad(focal_mm: f64, position_mm: f64) -> f64 {
    (position_mm / focal_mm).atan()
}

/// Mapping between one axis's 16-bit command code and its mechanical angle.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct GalvoCodeMap {
    /// The code at zero angle (32768 for a symmetric ±10 V range).
    pub zero_code: f64,
    /// Mechanical radians per code step.
    pub rad_per_code: f64,
}

impl GalvoCodeMap {
    /// A symmetric map: code 0 ↔ −max, 65535 ↔ +max (mechanical).
    pub fn symmetric(max_mechanical_rad: f64) -> Self {
        Self {
            zero_code: 32768.0,
            rad_per_code: max_mechanical_rad / 32768.0,
        }
    }

    /// The angle a code commands.
    pub fn angle_rad(&self, code: u16) -> f64 {
        (f64::from(code) - self.zero_code) * self.rad_per_code
    }

    /// The nearest code to an angle; angles beyond the code range are refused.
    pub fn code(&self, angle_rad: f64) -> Result<u16> {
        ensure_finite("galvo angle", &[angle_rad])?;
        let c = (angle_rad / self.rad_per_code + self.zero_code).round();
        if !(0.0..=65535.0).contains(&c) {
            return Err(GeometryError::OutOfDomain(
                "angle is beyond the galvo's 16-bit code range",
            ));
        }
        // In range and integral by the checks above.
        Ok(c as u16)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_relative_eq;
    use proptest::prelude::*;

    const HEAD: GalvoGeometry = GalvoGeometry {
        mirror_separation_mm: 12.0,
        axis_skew_rad: 0.0,
    };

    #[test]
    fn zero_angles_give_the_optical_axis() {
        let ray = HEAD.beam_in_galvo(MirrorAngles::default()).unwrap();
        assert_relative_eq!(ray.origin, Point3::origin());
        assert_relative_eq!(ray.direction.into_inner(), Vector3::z());
        assert_relative_eq!(ray.internal_path_mm, 12.0);
    }

    #[test]
    fn plane_hit_matches_the_classic_two_mirror_formula() {
        // On the plane z = d: y = d·tan(2θy), x = (sqrt(d² + y²) + e)·tan(2θx).
        let a = MirrorAngles {
            x_rad: 0.07,
            y_rad: -0.05,
        };
        let ray = HEAD.beam_in_galvo(a).unwrap();
        let d = 1200.0;
        let s = (d - ray.origin.z) / ray.direction.z;
        let hit = ray.at(s);
        let y = d * (2.0 * a.y_rad).tan();
        let x = ((d * d + y * y).sqrt() + 12.0) * (2.0 * a.x_rad).tan();
        assert_relative_eq!(hit.x, x, epsilon = 1e-9);
        assert_relative_eq!(hit.y, y, epsilon = 1e-9);
    }

    #[test]
    fn ftheta_mapping_round_trips() {
        let x = ftheta_position_mm(160.0, 0.1);
        assert_relative_eq!(x, 160.0 * 0.1f64.tan());
        assert_relative_eq!(ftheta_angle_rad(160.0, x), 0.1, epsilon = 1e-15);
    }

    #[test]
    fn codes_quantize_and_refuse_out_of_range() {
        let map = GalvoCodeMap::symmetric(0.35);
        assert_eq!(map.code(0.0).unwrap(), 32768);
        let step = map.rad_per_code;
        assert_eq!(map.code(10.4 * step).unwrap(), 32778);
        assert_relative_eq!(map.angle_rad(32778), 10.0 * step, epsilon = 1e-15);
        assert!(map.code(0.36).is_err());
        assert!(map.code(f64::NAN).is_err());
        assert_eq!(map.code(map.angle_rad(0)).unwrap(), 0);
        assert_eq!(map.code(map.angle_rad(65535)).unwrap(), 65535);
    }

    /// A mounted head with skewed axes and a Y gain 1 % off, its Y zero at
    /// `y_zero_code`.
    fn skewed_model(y_zero_code: f64) -> GalvoModel {
        GalvoModel {
            cam_from_galvo: Isometry3::new(
                Vector3::new(80.0, 40.0, 10.0),
                Vector3::new(0.01, -0.02, 0.005),
            ),
            geometry: GalvoGeometry {
                mirror_separation_mm: 11.0,
                axis_skew_rad: 0.004,
            },
            x_map: GalvoCodeMap::symmetric(0.22),
            y_map: GalvoCodeMap {
                zero_code: y_zero_code,
                rad_per_code: 0.22 / 32768.0 * 1.01,
            },
        }
    }

    #[test]
    fn model_codes_aim_through_a_camera_point_despite_skew_and_mount() {
        let model = skewed_model(32800.0);
        let target = Point3::new(-150.0, 90.0, 1200.0);
        let codes = model.codes_for_target_in_cam(&target).unwrap();
        let ray = model.beam_in_cam(codes).unwrap();
        let miss = (target - ray.origin).cross(&ray.direction).norm();
        // One code step is ~13 µrad optical: ≤ 0.03 mm of miss at 1.2 m.
        assert!(miss < 0.03, "miss {miss} mm");
    }

    #[test]
    fn moving_the_y_zero_code_keeps_every_beam() {
        let model = skewed_model(32810.0);
        let moved = model.with_y_zero_code(32768.0);
        assert_eq!(moved.y_map.zero_code, 32768.0);
        for codes in [(0u16, 0u16), (32768, 32768), (60000, 9000), (12000, 50000)] {
            let codes = GalvoCodes {
                x: codes.0,
                y: codes.1,
            };
            let (a, b) = (
                model.beam_in_cam(codes).unwrap(),
                moved.beam_in_cam(codes).unwrap(),
            );
            assert_relative_eq!(a.origin, b.origin, epsilon = 1e-9);
            assert_relative_eq!(
                a.direction.into_inner(),
                b.direction.into_inner(),
                epsilon = 1e-12
            );
        }
        // A real change, not the identity.
        assert!(
            moved
                .cam_from_galvo
                .rotation
                .angle_to(&model.cam_from_galvo.rotation)
                > 1e-4
        );
    }

    proptest! {
        #[test]
        fn target_to_angles_to_ray_passes_through_target(
            x in -500.0f64..500.0, y in -400.0f64..400.0, z in 300.0f64..2000.0
        ) {
            let target = Point3::new(x, y, z);
            let a = HEAD.angles_for_target(&target).unwrap();
            let ray = HEAD.beam_in_galvo(a).unwrap();
            let to_target = target - ray.origin;
            let miss = to_target.cross(&ray.direction).norm();
            prop_assert!(miss < 1e-9 * z);
            prop_assert!(to_target.dot(&ray.direction) > 0.0);
        }
    }
}
