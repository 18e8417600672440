//! The simulated technician's board views: where a technician holds the
//! board (a view planner working from the station file's nominal lens, as a
//! person works from the live picture), and the simulator's rendering of
//! each view through its true (hidden) lens.
//!
//! The planner walks the board over a 3 × 3 grid of image regions, at
//! distances from the one where the board (with its white margin) just fills
//! the picture to 1.7 times that, tilted 8–38° in a random direction. Each
//! view is pushed towards its region only as far as the whole board stays
//! inside the picture with a 4 % border, and its line of sight stays within
//! 50° of the board's normal. A ChArUco board is also held running off the
//! picture's edge in every fourth view: partial views count for it.

use std::path::PathBuf;

use nalgebra::{Point3, Vector3};
use opencv::core::Mat;
use rand::{RngExt, SeedableRng};

use super::board::{Board, CameraCalError};
use crate::config::{ChessboardConfig, PlateConfig, StationConfig};
use crate::geometry::CameraModel;
use crate::vision::image_io;

/// Border kept free around a full board, as a fraction of the image size.
const BORDER: f64 = 0.03;
/// Steepest line of sight to the board, from its normal.
const MAX_OBLIQUITY_DEG: f64 = 50.0;
/// Smallest square a view may show, px.
const MIN_SQUARE_PX: f64 = 14.0;

/// One board pose: where the plate holder puts the board.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BoardPose {
    /// Distance of the board centre from the camera, mm.
    pub distance_mm: f64,
    /// Board centre offset from the optical axis (x, y), mm.
    pub offset_mm: [f64; 2],
    /// Board tilt about its x and y axes, degrees.
    pub tilt_deg: [f64; 2],
    /// Whether the board was meant to run off the picture.
    pub partial: bool,
}

impl BoardPose {
    /// The plate (the board's holder) at this pose.
    pub(super) fn plate(&self, base: &PlateConfig) -> PlateConfig {
        PlateConfig {
            distance_mm: self.distance_mm,
            offset_mm: self.offset_mm,
            tilt_deg: self.tilt_deg,
            ..base.clone()
        }
    }
}

/// Points along the outline of the board with its one-square white margin,
/// in the plate frame W.
pub(super) fn outline(board: &Board) -> Vec<Point3<f64>> {
    let (sx, sy) = board.squares();
    let hx = (f64::from(sx) + 2.0) * board.square_mm / 2.0;
    let hy = (f64::from(sy) + 2.0) * board.square_mm / 2.0;
    let n = 8;
    (0..n)
        .flat_map(|i| {
            let t = f64::from(i) / f64::from(n);
            let a = -1.0 + 2.0 * t;
            [
                Point3::new(a * hx, -hy, 0.0),
                Point3::new(hx, a * hy, 0.0),
                Point3::new(-a * hx, hy, 0.0),
                Point3::new(-hx, -a * hy, 0.0),
            ]
        })
        .collect()
}

/// Whether the whole board is in the picture (with the border) and not
/// seen too obliquely, through `camera`.
fn fits(
    camera: &CameraModel,
    base: &PlateConfig,
    pose: &BoardPose,
    outline: &[Point3<f64>],
) -> bool {
    let cam_from_plate = pose.plate(base).cam_from_plate();
    let centre = cam_from_plate.translation.vector;
    let normal = cam_from_plate.rotation * Vector3::z();
    let obliquity = normal.angle(&(-centre)).to_degrees();
    if obliquity > MAX_OBLIQUITY_DEG {
        return false;
    }
    let (w, h) = (f64::from(camera.width), f64::from(camera.height));
    outline.iter().all(|p| {
        camera
            .project(&cam_from_plate.transform_point(p))
            .is_ok_and(|q| {
                (BORDER * w..=(1.0 - BORDER) * w).contains(&q.x)
                    && (BORDER * h..=(1.0 - BORDER) * h).contains(&q.y)
            })
    })
}

/// The distances the planner holds the board at, mm: from where the board
/// with its margin just fills the usable picture square on, to 1.7 times
/// that (or where a square shrinks to [`MIN_SQUARE_PX`]).
pub(super) fn distance_range_mm(camera: &CameraModel, board: &Board) -> (f64, f64) {
    let (sx, sy) = board.squares();
    let (w, h) = (f64::from(camera.width), f64::from(camera.height));
    let near = f64::max(
        (f64::from(sx) + 2.0) * board.square_mm * camera.fx / ((1.0 - 2.0 * BORDER) * w),
        (f64::from(sy) + 2.0) * board.square_mm * camera.fy / ((1.0 - 2.0 * BORDER) * h),
    );
    let far = (1.7 * near)
        .min(camera.fx * board.square_mm / MIN_SQUARE_PX)
        .max(near);
    (near, far)
}

/// Where a technician holds the board for `n` views, planned with the
/// station file's nominal `camera`; deterministic for a seed.
pub fn plan_views(
    camera: &CameraModel,
    base: &PlateConfig,
    board: &Board,
    n: usize,
    seed: u64,
) -> Vec<BoardPose> {
    let mut rng = rand_pcg::Pcg64::seed_from_u64(seed ^ 0x0063_6865_7373);
    let edge = outline(board);
    let (near, far) = distance_range_mm(camera, board);
    let regions: Vec<(f64, f64)> = [0.0, -1.0, 1.0]
        .iter()
        .flat_map(|&v| [0.0, -1.0, 1.0].map(|u| (u, v)))
        .collect();
    (0..n)
        .map(|i| {
            let (u, v) = regions[i % regions.len()];
            let target = [
                u + rng.random_range(-0.2..0.2),
                v + rng.random_range(-0.2..0.2),
            ];
            let phi = rng.random_range(0.0..std::f64::consts::TAU);
            let tilt = rng.random_range(15.0..45.0);
            let distance = rng.random_range(near..=far);
            let partial = board.charuco.is_some() && i % 4 == 3;
            place(
                camera,
                base,
                &edge,
                target,
                distance,
                [tilt * phi.cos(), tilt * phi.sin()],
                partial,
            )
        })
        .collect()
}

/// The pose nearest `target` (picture fractions, −1…1 from the centre) that
/// keeps the board in view: farther and less tilted until it fits, then
/// slid towards the target as far as it still fits (a partial view goes
/// 35 % of the board's size further).
pub(super) fn place(
    camera: &CameraModel,
    base: &PlateConfig,
    edge: &[Point3<f64>],
    target: [f64; 2],
    mut distance_mm: f64,
    mut tilt_deg: [f64; 2],
    partial: bool,
) -> BoardPose {
    let (w, h) = (f64::from(camera.width), f64::from(camera.height));
    let at = |distance_mm: f64, tilt_deg: [f64; 2], lambda: f64| BoardPose {
        distance_mm,
        offset_mm: [
            lambda * target[0] * distance_mm * (w / 2.0) / camera.fx,
            lambda * target[1] * distance_mm * (h / 2.0) / camera.fy,
        ],
        tilt_deg,
        partial,
    };
    for _ in 0..20 {
        if fits(camera, base, &at(distance_mm, tilt_deg, 0.0), edge) {
            break;
        }
        distance_mm *= 1.05;
        tilt_deg = tilt_deg.map(|t| t * 0.9);
    }
    let (mut lo, mut hi) = (0.0, 1.0);
    if fits(camera, base, &at(distance_mm, tilt_deg, hi), edge) {
        lo = hi;
    } else {
        for _ in 0..24 {
            let mid = 0.5 * (lo + hi);
            if fits(camera, base, &at(distance_mm, tilt_deg, mid), edge) {
                lo = mid;
            } else {
                hi = mid;
            }
        }
    }
    let mut pose = at(distance_mm, tilt_deg, lo);
    if partial {
        let size = [
            edge.iter().map(|p| p.x).fold(0.0, f64::max) * 2.0,
            edge.iter().map(|p| p.y).fold(0.0, f64::max) * 2.0,
        ];
        let norm = target[0].hypot(target[1]).max(1e-9);
        for k in 0..2 {
            pose.offset_mm[k] += 0.35 * size[k] * target[k] / norm;
        }
    }
    pose
}

/// Grey board views of the simulated station: the board at `n` planned
/// poses, rendered by the simulator through its true (hidden) lens with the
/// torch out of view and the laser off.
pub fn sim_views(
    base: &StationConfig,
    n: usize,
    board: &Board,
) -> Result<Vec<(PathBuf, Mat)>, CameraCalError> {
    let poses = plan_views(&base.camera.model(), &base.plate, board, n, base.sim.seed);
    poses
        .iter()
        .enumerate()
        .map(|(i, pose)| {
            Ok((
                PathBuf::from(format!("sim-view-{i:02}")),
                render_view(base, board, pose)?,
            ))
        })
        .collect()
}

/// One grey view of the board held at `pose`, rendered by the simulator
/// through its true (hidden) lens, torch out of view, laser off.
pub fn render_view(
    base: &StationConfig,
    board: &Board,
    pose: &BoardPose,
) -> Result<Mat, CameraCalError> {
    let target = ChessboardConfig {
        cols: board.cols,
        rows: board.rows,
        square_mm: board.square_mm,
        charuco: board.charuco.map(|m| crate::config::CharucoMarkersConfig {
            marker_mm: m.marker_mm,
            dictionary: m.dictionary.to_owned(),
        }),
    };
    let mut c = base.clone();
    c.sim.realtime = false;
    c.plate = pose.plate(&base.plate);
    c.plate.board = Some(target);
    let mut w =
        crate::sim::SimWorld::new(&c).map_err(|e| CameraCalError::Input(crate::util::chain(&e)))?;
    w.torch_hidden = true;
    w.laser_on = false;
    let frame = w.render_next_frame();
    let bgr = image_io::to_mat(&frame.image)?;
    let mut gray = Mat::default();
    opencv::imgproc::cvt_color_def(&bgr, &mut gray, opencv::imgproc::COLOR_BGR2GRAY)?;
    Ok(gray)
}
