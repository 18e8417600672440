//! Known-answer tests: the geometry camera model against OpenCV's own
//! `projectPoints` and `undistortPoints` on a strongly distorted camera.

use nalgebra::{Point2, Point3};
use opencv::core::{self, Mat, Point2d, Point3d, TermCriteria, Vector};
use ylgs::geometry::CameraModel;

fn strongly_distorted() -> CameraModel {
    CameraModel {
        fx: 812.4,
        fy: 809.7,
        cx: 655.2,
        cy: 351.9,
        dist: [-0.38, 0.19, 0.0021, -0.0013, -0.051],
        width: 1280,
        height: 720,
    }
}

fn k_mat(cam: &CameraModel) -> Mat {
    Mat::from_slice_2d(&[
        [cam.fx, 0.0, cam.cx],
        [0.0, cam.fy, cam.cy],
        [0.0, 0.0, 1.0],
    ])
    .unwrap()
}

fn grid_points() -> Vec<Point3<f64>> {
    let mut pts = Vec::new();
    for i in -6i32..=6 {
        for j in -4i32..=4 {
            let z = 900.0 + 50.0 * f64::from((i + j).rem_euclid(7));
            pts.push(Point3::new(
                f64::from(i) * 0.075 * z,
                f64::from(j) * 0.07 * z,
                z,
            ));
        }
    }
    pts
}

#[test]
fn projection_matches_opencv_project_points() {
    let cam = strongly_distorted();
    let pts = grid_points();
    let object: Vector<Point3d> = pts.iter().map(|p| Point3d::new(p.x, p.y, p.z)).collect();
    let zeros: Vector<f64> = Vector::from_slice(&[0.0, 0.0, 0.0]);
    let dist: Vector<f64> = Vector::from_slice(&cam.dist);
    let mut image: Vector<Point2d> = Vector::new();
    let mut jac = Mat::default();
    opencv::calib3d::project_points(
        &object,
        &zeros,
        &zeros,
        &k_mat(&cam),
        &dist,
        &mut image,
        &mut jac,
        0.0,
    )
    .unwrap();
    assert_eq!(image.len(), pts.len());
    for (p, cv) in pts.iter().zip(image.iter()) {
        let ours = cam.project(p).unwrap();
        assert!(
            (ours.x - cv.x).abs() < 1e-9 && (ours.y - cv.y).abs() < 1e-9,
            "{ours:?} vs {cv:?}"
        );
    }
}

#[test]
fn undistortion_matches_opencv_undistort_points() {
    let cam = strongly_distorted();
    let pixels: Vec<Point2<f64>> = grid_points()
        .iter()
        .map(|p| cam.project(p).unwrap())
        .collect();
    let src: Vector<Point2d> = pixels.iter().map(|p| Point2d::new(p.x, p.y)).collect();
    let dist: Vector<f64> = Vector::from_slice(&cam.dist);
    let mut dst: Vector<Point2d> = Vector::new();
    let criteria = TermCriteria::new(
        core::TermCriteria_COUNT + core::TermCriteria_EPS,
        500,
        1e-15,
    )
    .unwrap();
    opencv::calib3d::undistort_points_iter(
        &src,
        &mut dst,
        &k_mat(&cam),
        &dist,
        &core::no_array(),
        &k_mat(&cam),
        criteria,
    )
    .unwrap();
    let mut worst: f64 = 0.0;
    for (px, cv) in pixels.iter().zip(dst.iter()) {
        let ours = cam.undistort_pixel(px).unwrap();
        worst = worst.max((ours.x - cv.x).hypot(ours.y - cv.y));
        // Ours re-distorts onto the input to 1e-6 px by construction; check it.
        let n = cam.undistort_normalized(px).unwrap();
        let back = cam.project(&Point3::new(n.x, n.y, 1.0)).unwrap();
        assert!((back - px).norm() < 1e-6);
    }
    assert!(worst < 1e-4, "largest difference from OpenCV {worst} px");
}
