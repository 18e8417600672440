//! The simulated scene: a tube-sheet plate with holes and a torch (body,
//! fiducial face with blue stickers and ArUco tags, nozzle), with ray
//! intersection for the renderer, the laser beam and the rangefinder.

use nalgebra::{Isometry3, Point2, Point3, Vector3};

use super::markers::{MarkerBits, marker_bits};
use crate::config::TorchConfig;
use crate::layout::Layout;
use crate::layout::index::HoleIndex;

/// Surface materials; the renderer maps them to colours.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Material {
    /// The tube sheet's face.
    Plate,
    /// The bright chamfer around a hole.
    HoleRim,
    /// The dark inside of a hole.
    Hole,
    /// The torch body.
    Body,
    /// The white label behind the tags.
    Label,
    /// A black module of an ArUco tag.
    TagBlack,
    /// A white module of an ArUco tag.
    TagWhite,
    /// A blue sticker on the fiducial face.
    Sticker,
    /// The brass nozzle.
    Nozzle,
}

impl Material {
    /// Linear RGB albedo.
    pub fn albedo(self) -> [f32; 3] {
        match self {
            Material::Plate => [0.40, 0.41, 0.43],
            Material::HoleRim => [0.62, 0.62, 0.63],
            Material::Hole => [0.025, 0.025, 0.028],
            Material::Body => [0.055, 0.055, 0.065],
            Material::Label => [0.86, 0.86, 0.83],
            Material::TagBlack => [0.04, 0.04, 0.04],
            Material::TagWhite => [0.86, 0.86, 0.83],
            Material::Sticker => [0.04, 0.20, 0.78],
            Material::Nozzle => [0.55, 0.40, 0.22],
        }
    }

    /// Reflectance at the laser's wavelength (drives the return strength).
    pub fn laser_reflectance(self) -> f64 {
        match self {
            Material::Plate => 0.45,
            Material::HoleRim => 0.6,
            Material::Hole => 0.01,
            Material::Body => 0.08,
            Material::Label | Material::TagWhite => 0.85,
            Material::TagBlack => 0.05,
            Material::Sticker => 0.35,
            Material::Nozzle => 0.5,
        }
    }

    /// Whether the surface is shiny metal (specular highlights).
    pub fn metallic(self) -> bool {
        matches!(self, Material::Nozzle | Material::Plate | Material::HoleRim)
    }
}

/// A ray–surface hit, camera frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Hit {
    /// Distance along the (unit) ray, mm.
    pub t: f64,
    /// The hit point, camera frame, mm.
    pub point: Point3<f64>,
    /// Unit surface normal, facing the ray's origin side.
    pub normal: Vector3<f64>,
    /// The material hit.
    pub material: Material,
    /// Plate coordinates of a plate hit (for textures).
    pub plate_xy: Option<Point2<f64>>,
}

/// A square ArUco tag on the torch face.
#[derive(Debug, Clone, PartialEq)]
pub struct TagPlacement {
    /// The marker's id in its dictionary.
    pub id: i32,
    /// The marker's bit pattern (from its dictionary and id).
    pub bits: MarkerBits,
    /// Centre on the face (torch x, y), mm.
    pub center: Point2<f64>,
    /// Outer side length (border included), mm.
    pub side_mm: f64,
    /// Turn of the tag on the face about its centre (as stuck on), rad.
    pub angle_rad: f64,
}

/// The torch in its own frame T: origin at the centre of the fiducial face,
/// x along the face, y down the face, z out of the face (towards the viewer).
/// The body is a box behind the face.
#[derive(Debug, Clone, PartialEq)]
pub struct TorchModel {
    /// Half sizes of the body box, mm; the box spans z ∈ [−2·half.z, 0].
    pub body_half_mm: Vector3<f64>,
    /// Centres of the blue stickers on the face, mm.
    pub stickers: Vec<Point2<f64>>,
    /// Radius of each sticker, mm.
    pub sticker_radius_mm: f64,
    /// The ArUco tags on the face.
    pub tags: Vec<TagPlacement>,
    /// White label behind the tags: half sizes (x, y), mm.
    pub label_half_mm: [f64; 2],
    /// Nozzle axis from the body to the tip, torch frame, and its radius.
    pub nozzle_start: Point3<f64>,
    /// The nozzle tip, torch frame, mm.
    pub tip: Point3<f64>,
    /// Radius of the nozzle, mm.
    pub nozzle_radius_mm: f64,
    /// How far the face bows out at its centre, mm (0: flat): the face's
    /// height is `bow·(1 − (x/hx)²)(1 − (y/hy)²)` over the body's half sizes.
    pub bow_mm: f64,
}

impl TorchModel {
    /// The torch of a face drawing (the station file's `[torch]`): its
    /// stickers and tags on a 130 × 80 mm face, a white label under the
    /// tags with one module of quiet zone around them; the nozzle ends at
    /// `tip` (the true tool offset) below and behind the face.
    pub fn from_drawing(drawing: &TorchConfig, tip: Point3<f64>) -> Result<Self, super::SimError> {
        let tags = drawing
            .tags
            .iter()
            .map(|t| {
                let bits = marker_bits(&drawing.aruco_dictionary, t.id)?;
                Ok(TagPlacement {
                    id: t.id,
                    bits,
                    center: Point2::new(t.center_mm[0], t.center_mm[1]),
                    side_mm: t.side_mm,
                    angle_rad: 0.0,
                })
            })
            .collect::<Result<Vec<_>, super::SimError>>()?;
        let label_half_mm = tags.iter().fold([0.0f64; 2], |acc, t| {
            let reach = t.side_mm / 2.0 + t.side_mm / t.bits.side() as f64;
            [
                acc[0].max(t.center.x.abs() + reach),
                acc[1].max(t.center.y.abs() + reach),
            ]
        });
        Ok(Self {
            body_half_mm: Vector3::new(65.0, 40.0, 20.0),
            stickers: drawing
                .stickers_mm
                .iter()
                .map(|p| Point2::new(p[0], p[1]))
                .collect(),
            sticker_radius_mm: 6.0,
            tags,
            label_half_mm,
            nozzle_start: Point3::from(drawing.nozzle_base_mm),
            tip,
            nozzle_radius_mm: 8.0,
            bow_mm: 0.0,
        })
    }

    /// A tag's corners in the torch frame as built (turned, on the bowed
    /// face), in ArUco's order as an upright torch shows them, mm.
    pub fn tag_corners(&self, tag: &TagPlacement) -> [Point3<f64>; 4] {
        let h = tag.side_mm / 2.0;
        let (c, s) = (tag.angle_rad.cos(), tag.angle_rad.sin());
        [(-h, h), (h, h), (h, -h), (-h, -h)].map(|(dx, dy)| {
            let x = tag.center.x + c * dx - s * dy;
            let y = tag.center.y + s * dx + c * dy;
            Point3::new(x, y, self.face_height_mm(x, y))
        })
    }

    /// The face's height above the torch frame's z = 0 at (x, y), mm.
    pub fn face_height_mm(&self, x: f64, y: f64) -> f64 {
        let (hx, hy) = (self.body_half_mm.x, self.body_half_mm.y);
        let fx = (1.0 - (x / hx).powi(2)).max(0.0);
        let fy = (1.0 - (y / hy).powi(2)).max(0.0);
        self.bow_mm * fx * fy
    }

    /// The sticker centres in the torch frame (on the face, z = 0).
    pub fn sticker_points(&self) -> Vec<Point3<f64>> {
        self.stickers
            .iter()
            .map(|p| Point3::new(p.x, p.y, self.face_height_mm(p.x, p.y)))
            .collect()
    }

    /// Material of the face at face coordinates (x, y).
    fn face_material(&self, x: f64, y: f64) -> Material {
        let r2 = self.sticker_radius_mm * self.sticker_radius_mm;
        if self
            .stickers
            .iter()
            .any(|s| (x - s.x) * (x - s.x) + (y - s.y) * (y - s.y) <= r2)
        {
            return Material::Sticker;
        }
        for tag in &self.tags {
            let h = tag.side_mm / 2.0;
            // The point in the tag's own axes (the tag turned by its angle).
            let (c, s) = (tag.angle_rad.cos(), tag.angle_rad.sin());
            let (dx, dy) = (x - tag.center.x, y - tag.center.y);
            let (lx, ly) = (c * dx + s * dy, -s * dx + c * dy);
            // Seen from the front (z towards the viewer), torch +y is up: rows
            // run from the top (largest y) down, so the tag is not mirrored.
            let (u, v) = (lx + h, h - ly);
            if (0.0..tag.side_mm).contains(&u) && (0.0..tag.side_mm).contains(&v) {
                let n = tag.bits.side();
                let cell = tag.side_mm / n as f64;
                let (c, r) = ((u / cell) as usize, (v / cell) as usize);
                return if tag.bits.cells[r.min(n - 1)][c.min(n - 1)] {
                    Material::TagWhite
                } else {
                    Material::TagBlack
                };
            }
        }
        if x.abs() <= self.label_half_mm[0] && y.abs() <= self.label_half_mm[1] {
            return Material::Label;
        }
        Material::Body
    }

    /// Nearest intersection with a ray given in the torch frame (unit direction).
    pub fn intersect_local(
        &self,
        o: &Point3<f64>,
        d: &Vector3<f64>,
    ) -> Option<(f64, Vector3<f64>, Material)> {
        let mut best: Option<(f64, Vector3<f64>, Material)> = None;
        if let Some((mut t, n)) = self.intersect_box(o, d) {
            let mut p = o + d * t;
            let m = if n.z > 0.5 {
                // A bowed face: one step from the flat face to its height.
                if self.bow_mm != 0.0 && d.z.abs() > 1e-6 {
                    t += self.face_height_mm(p.x, p.y) / d.z;
                    p = o + d * t;
                }
                self.face_material(p.x, p.y)
            } else {
                Material::Body
            };
            best = Some((t, n, m));
        }
        if let Some((t, n)) = self.intersect_nozzle(o, d)
            && best.is_none_or(|b| t < b.0)
        {
            best = Some((t, n, Material::Nozzle));
        }
        best
    }

    fn intersect_box(&self, o: &Point3<f64>, d: &Vector3<f64>) -> Option<(f64, Vector3<f64>)> {
        let c = Vector3::new(0.0, 0.0, -self.body_half_mm.z);
        let h = self.body_half_mm;
        let (mut t0, mut t1) = (f64::NEG_INFINITY, f64::INFINITY);
        let mut axis = 0;
        let mut sign = 1.0;
        for i in 0..3 {
            let oc = o[i] - c[i];
            if d[i].abs() < 1e-12 {
                if oc.abs() > h[i] {
                    return None;
                }
                continue;
            }
            let inv = 1.0 / d[i];
            let (mut a, mut b) = ((-h[i] - oc) * inv, (h[i] - oc) * inv);
            let mut s = -1.0;
            if a > b {
                std::mem::swap(&mut a, &mut b);
                s = 1.0;
            }
            if a > t0 {
                t0 = a;
                axis = i;
                sign = s;
            }
            t1 = t1.min(b);
            if t0 > t1 {
                return None;
            }
        }
        if t0 <= 1e-9 {
            return None;
        }
        let mut n = Vector3::zeros();
        n[axis] = sign;
        Some((t0, n))
    }

    fn intersect_nozzle(&self, o: &Point3<f64>, d: &Vector3<f64>) -> Option<(f64, Vector3<f64>)> {
        let a = self.nozzle_start;
        let axis_v = self.tip - a;
        let len = axis_v.norm();
        let w = axis_v / len;
        let r = self.nozzle_radius_mm;
        let m = o - a;
        let (dd, dm) = (d.dot(&w), m.dot(&w));
        let (dp, mp) = (d - w * dd, m - w * dm);
        let qa = dp.norm_squared();
        let mut best: Option<(f64, Vector3<f64>)> = None;
        if qa > 1e-12 {
            let qb = 2.0 * dp.dot(&mp);
            let qc = mp.norm_squared() - r * r;
            let disc = qb * qb - 4.0 * qa * qc;
            if disc >= 0.0 {
                let t = (-qb - disc.sqrt()) / (2.0 * qa);
                let s = dm + t * dd;
                if t > 1e-9 && (0.0..=len).contains(&s) {
                    let p = m + d * t;
                    best = Some((t, (p - w * s).normalize()));
                }
            }
        }
        // End cap at the tip.
        if dd.abs() > 1e-12 {
            let t = (len - dm) / dd;
            if t > 1e-9 && best.is_none_or(|b| t < b.0) {
                let p = m + d * t;
                if (p - w * len).norm() <= r {
                    best = Some((t, w));
                }
            }
        }
        best
    }
}

/// The plate: a disc of radius `radius_mm` in the plane z = 0 of its frame W,
/// with the layout's holes.
#[derive(Debug, Clone)]
pub struct Plate {
    /// Pose of the plate frame W in the camera frame.
    pub cam_from_plate: Isometry3<f64>,
    /// Radius of the plate disc, mm.
    pub radius_mm: f64,
    /// The holes (plate frame, mm); fixed at [`Plate::new`] (the hole index
    /// is built from them).
    layout: Layout,
    /// Width of the bright chamfer around each hole, mm.
    rim_mm: f64,
    /// A chessboard calibration target instead of the tube sheet.
    pub board: Option<crate::config::ChessboardConfig>,
    /// The markers of a ChArUco target (`board` gives its squares).
    pub charuco: Option<super::markers::CharucoLayout>,
    /// The holes' centres in an R*-tree, so that a material lookup (every
    /// plate pixel of the background, every beam sample) tests the few
    /// holes within reach, not all.
    hole_index: HoleIndex,
    /// The largest hole radius plus the rim, mm: how far a hole reaches.
    hole_reach_mm: f64,
}

impl Plate {
    /// The holes (plate frame, mm).
    pub fn layout(&self) -> &Layout {
        &self.layout
    }

    /// A plate of radius `radius_mm` at `cam_from_plate`, with the layout's
    /// holes (each with a bright chamfer `rim_mm` wide), or a calibration
    /// `board` (with its ChArUco markers) instead.
    pub fn new(
        cam_from_plate: Isometry3<f64>,
        radius_mm: f64,
        layout: Layout,
        rim_mm: f64,
        board: Option<crate::config::ChessboardConfig>,
        charuco: Option<super::markers::CharucoLayout>,
    ) -> Self {
        let hole_index = HoleIndex::new(&layout);
        let hole_reach_mm = layout
            .holes
            .iter()
            .map(|h| h.diameter_mm / 2.0 + rim_mm)
            .fold(0.0, f64::max);
        Self {
            cam_from_plate,
            radius_mm,
            layout,
            rim_mm,
            board,
            charuco,
            hole_index,
            hole_reach_mm,
        }
    }

    /// Material of the chessboard target: squares centred on W's origin, a
    /// one-square white margin, nothing beyond.
    fn board_material(
        b: &crate::config::ChessboardConfig,
        charuco: Option<&super::markers::CharucoLayout>,
        q: &Point2<f64>,
    ) -> Option<Material> {
        let s = b.square_mm;
        let (nx, ny) = (f64::from(b.cols + 1), f64::from(b.rows + 1));
        let (u, v) = (q.x / s + nx / 2.0, q.y / s + ny / 2.0);
        if u < -1.0 || v < -1.0 || u >= nx + 1.0 || v >= ny + 1.0 {
            return None;
        }
        if u < 0.0 || v < 0.0 || u >= nx || v >= ny {
            return Some(Material::Label);
        }
        if let Some(layout) = charuco {
            return Some(match layout.white_at(q.x, q.y) {
                Some(false) => Material::TagBlack,
                _ => Material::Label,
            });
        }
        Some(if (u.floor() as i64 + v.floor() as i64) % 2 == 0 {
            Material::TagBlack
        } else {
            Material::Label
        })
    }

    /// Material at plate coordinates, or `None` off the disc.
    pub fn material_at(&self, q: &Point2<f64>) -> Option<Material> {
        if let Some(b) = &self.board {
            return Self::board_material(b, self.charuco.as_ref(), q);
        }
        if q.x.hypot(q.y) > self.radius_mm {
            return None;
        }
        // In layout order, as a scan of every hole would find them.
        let mut near = self.hole_index.within(q.x, q.y, self.hole_reach_mm);
        near.sort_unstable_by_key(|&(i, _)| i);
        for h in near.iter().filter_map(|&(i, _)| self.layout.holes.get(i)) {
            let d = (q.x - h.x_mm).hypot(q.y - h.y_mm);
            let r = h.diameter_mm / 2.0;
            if d <= r {
                return Some(Material::Hole);
            }
            if d <= r + self.rim_mm {
                return Some(Material::HoleRim);
            }
        }
        Some(Material::Plate)
    }

    /// Intersects a camera-frame ray with the plate plane; returns the hit on
    /// the disc (holes included, as material `Hole`).
    pub fn intersect(&self, o: &Point3<f64>, d: &Vector3<f64>) -> Option<Hit> {
        let lo = self.cam_from_plate.inverse_transform_point(o);
        let ld = self.cam_from_plate.inverse_transform_vector(d);
        if ld.z.abs() < 1e-12 {
            return None;
        }
        let t = -lo.z / ld.z;
        if t <= 1e-9 {
            return None;
        }
        let p = lo + ld * t;
        let q = Point2::new(p.x, p.y);
        let material = self.material_at(&q)?;
        let mut normal = self.cam_from_plate.rotation * Vector3::z();
        if normal.dot(d) > 0.0 {
            normal = -normal;
        }
        Some(Hit {
            t,
            point: o + d * t,
            normal,
            material,
            plate_xy: Some(q),
        })
    }
}

/// Plate plus a torch at a pose.
#[derive(Debug, Clone, Copy)]
pub struct SceneView<'a> {
    /// The plate.
    pub plate: &'a Plate,
    /// The torch model (drawn at `cam_from_torch`).
    pub torch: &'a TorchModel,
    /// `None` when no torch is in the scene.
    pub cam_from_torch: Option<Isometry3<f64>>,
}

impl SceneView<'_> {
    /// Nearest hit of the torch only, camera-frame ray with unit direction.
    pub fn intersect_torch(&self, o: &Point3<f64>, d: &Vector3<f64>) -> Option<Hit> {
        let pose = self.cam_from_torch?;
        let lo = pose.inverse_transform_point(o);
        let ld = pose.inverse_transform_vector(d);
        let (t, n, material) = self.torch.intersect_local(&lo, &ld)?;
        Some(Hit {
            t,
            point: o + d * t,
            normal: pose.rotation * n,
            material,
            plate_xy: None,
        })
    }

    /// Nearest torch hit of a ray from the camera centre, given the torch
    /// frame's view of the camera (`local_origin`, `torch_from_cam_rot`),
    /// which callers compute once per frame.
    pub fn intersect_torch_prepared(
        &self,
        local_origin: &Point3<f64>,
        torch_from_cam_rot: &nalgebra::Matrix3<f64>,
        cam_from_torch_rot: &nalgebra::Matrix3<f64>,
        d: &Vector3<f64>,
    ) -> Option<Hit> {
        let ld = torch_from_cam_rot * d;
        let (t, n, material) = self.torch.intersect_local(local_origin, &ld)?;
        Some(Hit {
            t,
            point: Point3::from(d * t),
            normal: cam_from_torch_rot * n,
            material,
            plate_xy: None,
        })
    }

    /// Nearest hit of anything, camera-frame ray with unit direction.
    pub fn intersect(&self, o: &Point3<f64>, d: &Vector3<f64>) -> Option<Hit> {
        let torch = self.intersect_torch(o, d);
        let plate = self.plate.intersect(o, d);
        match (torch, plate) {
            (Some(a), Some(b)) => Some(if a.t <= b.t { a } else { b }),
            (a, b) => a.or(b),
        }
    }

    /// Whether the camera (at the origin) sees `point` unoccluded.
    pub fn visible_from_camera(&self, point: &Point3<f64>) -> bool {
        let dist = point.coords.norm();
        let d = point.coords / dist;
        match self.intersect(&Point3::origin(), &d) {
            Some(h) => h.t >= dist - 0.05,
            None => true,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::StationConfig;

    fn torch() -> TorchModel {
        let drawing = StationConfig::default_sim().unwrap().torch;
        TorchModel::from_drawing(&drawing, Point3::new(0.0, 125.0, -60.0)).unwrap()
    }

    /// The indexed lookup names the same material as testing every hole, on
    /// a dense sweep of the default plate (rims and holes included).
    #[test]
    fn the_hole_index_finds_what_a_scan_of_every_hole_finds() {
        let c = StationConfig::default_sim().unwrap();
        let plate = Plate::new(
            Isometry3::identity(),
            c.plate.radius_mm,
            c.plate.layout.build(),
            1.2,
            None,
            None,
        );
        let scan = |q: &Point2<f64>| {
            if q.x.hypot(q.y) > plate.radius_mm {
                return None;
            }
            for h in &plate.layout.holes {
                let d = (q.x - h.x_mm).hypot(q.y - h.y_mm);
                if d <= h.diameter_mm / 2.0 {
                    return Some(Material::Hole);
                }
                if d <= h.diameter_mm / 2.0 + plate.rim_mm {
                    return Some(Material::HoleRim);
                }
            }
            Some(Material::Plate)
        };
        let (mut holes, mut rims) = (0, 0);
        let r = plate.radius_mm + 5.0;
        let steps = 700;
        for i in 0..=steps {
            for j in 0..=steps {
                let step = 2.0 * r / f64::from(steps);
                let q = Point2::new(-r + f64::from(i) * step, -r + f64::from(j) * step);
                let m = plate.material_at(&q);
                assert_eq!(m, scan(&q), "at {q:?}");
                holes += usize::from(m == Some(Material::Hole));
                rims += usize::from(m == Some(Material::HoleRim));
            }
        }
        assert!(
            holes > 1000 && rims > 1000,
            "{holes} hole and {rims} rim samples"
        );
    }

    #[test]
    fn face_shows_stickers_tags_and_label() {
        let t = torch();
        assert_eq!(t.face_material(-52.0, -28.0), Material::Sticker);
        assert_eq!(t.face_material(-21.0 - 16.0, -16.0), Material::TagBlack); // border
        assert_eq!(t.face_material(0.0, 0.0), Material::Label);
        assert_eq!(t.face_material(60.0, 0.0), Material::Body);
    }

    #[test]
    fn rays_hit_face_and_nozzle_tip() {
        let t = torch();
        let o = Point3::new(0.0, 0.0, 500.0);
        let (dist, n, m) = t.intersect_local(&o, &-Vector3::z()).unwrap();
        assert!((dist - 500.0).abs() < 1e-9 && n.z > 0.99 && m == Material::Label);
        // Along the nozzle axis from beyond the tip: hits the end cap at the tip.
        let axis = (t.tip - t.nozzle_start).normalize();
        let start = t.tip + axis * 300.0;
        let (dist, _, m) = t.intersect_local(&start, &-axis).unwrap();
        assert_eq!(m, Material::Nozzle);
        assert!((dist - 300.0).abs() < 1e-9);
    }
}
