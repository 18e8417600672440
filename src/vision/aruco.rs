//! The ArUco detector (scheme II): OpenCV 4.6's contrib `aruco` module with
//! subpixel corner refinement, any predefined dictionary by name, and marker
//! pose by `solvePnP` (IPPE_SQUARE).

use nalgebra::{Isometry3, Point2, Translation3, UnitQuaternion, Vector3};
use opencv::core::{Mat, Point2f, Point3d, Ptr, Vector};
use opencv::prelude::*;
use serde::Serialize;

use super::image_io::to_mat;
use crate::frame::Image;
use crate::geometry::CameraModel;

/// Dictionary names OpenCV 4.6 predefines, in its enum order.
pub const DICTIONARIES: [&str; 21] = [
    "DICT_4X4_50",
    "DICT_4X4_100",
    "DICT_4X4_250",
    "DICT_4X4_1000",
    "DICT_5X5_50",
    "DICT_5X5_100",
    "DICT_5X5_250",
    "DICT_5X5_1000",
    "DICT_6X6_50",
    "DICT_6X6_100",
    "DICT_6X6_250",
    "DICT_6X6_1000",
    "DICT_7X7_50",
    "DICT_7X7_100",
    "DICT_7X7_250",
    "DICT_7X7_1000",
    "DICT_ARUCO_ORIGINAL",
    "DICT_APRILTAG_16h5",
    "DICT_APRILTAG_25h9",
    "DICT_APRILTAG_36h10",
    "DICT_APRILTAG_36h11",
];

/// Why ArUco detection failed.
#[derive(Debug, thiserror::Error)]
pub enum ArucoError {
    /// The station names a dictionary OpenCV does not have.
    #[error("unknown ArUco dictionary {0:?}; expected one of {list}", list = DICTIONARIES.join(", "))]
    UnknownDictionary(String),
    /// OpenCV failed.
    #[error("OpenCV")]
    OpenCv(#[from] opencv::Error),
}

/// One marker: id, centre and corners (OpenCV order: top-left, top-right,
/// bottom-right, bottom-left of the marker), px.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ArucoMarker {
    /// Marker id in its dictionary.
    pub id: i32,
    /// Centre (mean of the corners), px.
    pub center: [f64; 2],
    /// The four corners in OpenCV order, px.
    pub corners: [[f64; 2]; 4],
}

/// Cells of one marker including its one-cell black border: `cells[row][col]`
/// is true for white.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct MarkerBits {
    /// Marker id in its dictionary.
    pub id: i32,
    /// `cells[row][col]`, true for white, border included.
    pub cells: Vec<Vec<bool>>,
}

impl MarkerBits {
    /// Number of cells per side (border included).
    pub fn side(&self) -> usize {
        self.cells.len()
    }
}

/// The bits of marker `id` of one of OpenCV's predefined dictionaries, by
/// name (`DICT_6X6_250`).
pub fn marker_bits(dictionary: &str, id: i32) -> Result<MarkerBits, ArucoError> {
    let index = dictionary_index(dictionary)?;
    let dict = opencv::aruco::get_predefined_dictionary_i32(index)?;
    bits_of(&dict, id)
}

/// OpenCV's index of a predefined dictionary named as in [`DICTIONARIES`]
/// (any case): the one lookup the detector, the calibration boards and the
/// simulator share.
pub fn dictionary_index(name: &str) -> Result<i32, ArucoError> {
    DICTIONARIES
        .iter()
        .position(|d| d.eq_ignore_ascii_case(name))
        .map(|i| i as i32)
        .ok_or_else(|| ArucoError::UnknownDictionary(name.to_owned()))
}

fn bits_of(dict: &Ptr<opencv::aruco::Dictionary>, id: i32) -> Result<MarkerBits, ArucoError> {
    let side = dict.marker_size() + 2;
    let mut img = Mat::default();
    opencv::aruco::draw_marker(dict, id, side, &mut img, 1)?;
    let n = side as usize;
    let mut cells = vec![vec![false; n]; n];
    for (r, row) in cells.iter_mut().enumerate() {
        for (c, cell) in row.iter_mut().enumerate() {
            *cell = *img.at_2d::<u8>(r as i32, c as i32)? > 127;
        }
    }
    Ok(MarkerBits { id, cells })
}

/// A detector for one dictionary.
pub struct ArucoDetector {
    dictionary: Ptr<opencv::aruco::Dictionary>,
    params: Ptr<opencv::aruco::DetectorParameters>,
}

impl ArucoDetector {
    /// A detector for a dictionary by name (e.g. `DICT_6X6_250`).
    pub fn new(dictionary: &str) -> Result<Self, ArucoError> {
        let dictionary =
            opencv::aruco::get_predefined_dictionary_i32(dictionary_index(dictionary)?)?;
        let mut params = opencv::aruco::DetectorParameters::create()?;
        params.set_corner_refinement_method(opencv::aruco::CORNER_REFINE_SUBPIX);
        params.set_corner_refinement_win_size(4);
        params.set_corner_refinement_max_iterations(50);
        params.set_corner_refinement_min_accuracy(0.01);
        Ok(Self { dictionary, params })
    }

    /// Finds the markers, sorted by id.
    pub fn detect(&self, img: &Image) -> Result<Vec<ArucoMarker>, ArucoError> {
        let bgr = to_mat(img)?;
        let mut gray = Mat::default();
        opencv::imgproc::cvt_color_def(&bgr, &mut gray, opencv::imgproc::COLOR_BGR2GRAY)?;
        let mut corners: Vector<Vector<Point2f>> = Vector::new();
        let mut ids: Vector<i32> = Vector::new();
        let mut rejected: Vector<Vector<Point2f>> = Vector::new();
        opencv::aruco::detect_markers(
            &gray,
            &self.dictionary,
            &mut corners,
            &mut ids,
            &self.params,
            &mut rejected,
        )?;
        let mut out: Vec<ArucoMarker> = ids
            .iter()
            .zip(corners.iter())
            .filter(|(_, c)| c.len() == 4)
            .map(|(id, c)| {
                let pts: Vec<[f64; 2]> =
                    c.iter().map(|p| [f64::from(p.x), f64::from(p.y)]).collect();
                let center = [
                    pts.iter().map(|p| p[0]).sum::<f64>() / 4.0,
                    pts.iter().map(|p| p[1]).sum::<f64>() / 4.0,
                ];
                ArucoMarker {
                    id,
                    center,
                    corners: [pts[0], pts[1], pts[2], pts[3]],
                }
            })
            .collect();
        // Corners from lines through the tag's edges (see `edges`).
        for m in &mut out {
            let c = m.corners.map(|p| Point2::new(p[0], p[1]));
            if let Some(r) = super::edges::refine_square_corners(img, &c) {
                m.corners = r.map(|p| [p.x, p.y]);
                m.center = [
                    r.iter().map(|p| p.x).sum::<f64>() / 4.0,
                    r.iter().map(|p| p.y).sum::<f64>() / 4.0,
                ];
            }
        }
        out.sort_by_key(|m| m.id);
        Ok(out)
    }
}

/// Pose of a square marker of side `side_mm` in the camera frame
/// (`solvePnP` IPPE_SQUARE; marker frame: origin at its centre, x right,
/// y up, z out of the marker, as OpenCV defines it).
pub fn marker_pose(
    corners: &[Point2<f64>; 4],
    side_mm: f64,
    cam: &CameraModel,
) -> Result<Isometry3<f64>, ArucoError> {
    let h = side_mm / 2.0;
    let object: Vector<Point3d> = Vector::from_slice(&[
        Point3d::new(-h, h, 0.0),
        Point3d::new(h, h, 0.0),
        Point3d::new(h, -h, 0.0),
        Point3d::new(-h, -h, 0.0),
    ]);
    let image: Vector<opencv::core::Point2d> = corners
        .iter()
        .map(|p| opencv::core::Point2d::new(p.x, p.y))
        .collect();
    solve_pnp(&object, &image, cam, opencv::calib3d::SOLVEPNP_IPPE_SQUARE)
}

/// `solvePnP` wrapper: pose of the object frame in the camera frame.
pub fn solve_pnp(
    object: &Vector<Point3d>,
    image: &Vector<opencv::core::Point2d>,
    cam: &CameraModel,
    flags: i32,
) -> Result<Isometry3<f64>, ArucoError> {
    let k = Mat::from_slice_2d(&[
        [cam.fx, 0.0, cam.cx],
        [0.0, cam.fy, cam.cy],
        [0.0, 0.0, 1.0],
    ])?;
    let dist: Vector<f64> = Vector::from_slice(&cam.dist);
    let mut rvec = Mat::default();
    let mut tvec = Mat::default();
    opencv::calib3d::solve_pnp(object, image, &k, &dist, &mut rvec, &mut tvec, false, flags)?;
    let r = Vector3::new(
        *rvec.at::<f64>(0)?,
        *rvec.at::<f64>(1)?,
        *rvec.at::<f64>(2)?,
    );
    let t = Vector3::new(
        *tvec.at::<f64>(0)?,
        *tvec.at::<f64>(1)?,
        *tvec.at::<f64>(2)?,
    );
    Ok(Isometry3::from_parts(
        Translation3::from(t),
        UnitQuaternion::from_scaled_axis(r),
    ))
}
