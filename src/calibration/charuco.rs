//! ChArUco boards through OpenCV 4.6's contrib `aruco`: the markers are
//! detected (subpixel corners), the chessboard corners between them are
//! interpolated (`interpolateCornersCharuco`, which refines them with
//! `cornerSubPix`), and the lens is fitted with
//! `calibrateCameraCharucoExtended`. A view showing only part of the board
//! counts as long as its corners are not all on one line.

use std::path::Path;

use opencv::core::{Mat, Point2f, Point3f, Ptr, Size, Vector};
use opencv::prelude::*;

use super::board::{Board, CameraCalError};
use super::fit::{Detection, Fit, FitInput, FitOutput, View, fit_criteria, fit_of};

/// Fewest ChArUco corners a view needs to be used.
pub const MIN_CORNERS: usize = 6;

/// Half-size of the window that refines the marker corners (OpenCV 4.6's
/// default of 5 lets it reach the chessboard corner next to the marker).
const MARKER_REFINE_WIN_PX: i32 = 2;

fn dictionary_index(name: &str) -> Result<i32, CameraCalError> {
    crate::vision::aruco::dictionary_index(name)
        .map_err(|e| CameraCalError::Input(crate::util::chain(&e)))
}

/// OpenCV's board for `board` (which must be a ChArUco board).
pub fn opencv_board(board: &Board) -> Result<Ptr<opencv::aruco::CharucoBoard>, CameraCalError> {
    let markers = board.charuco.ok_or_else(|| {
        CameraCalError::Input(format!("{} is not a ChArUco board", board.describe()))
    })?;
    let dictionary =
        opencv::aruco::get_predefined_dictionary_i32(dictionary_index(markers.dictionary)?)?;
    let (sx, sy) = board.squares();
    Ok(opencv::aruco::CharucoBoard::create(
        sx,
        sy,
        board.square_mm as f32,
        markers.marker_mm as f32,
        &dictionary,
    )?)
}

/// Finds the markers and interpolates the ChArUco corners in one grey image.
pub(super) fn detect(path: &Path, gray: &Mat, board: &Board) -> Result<Detection, CameraCalError> {
    let mut cv_board = opencv_board(board)?;
    let dictionary = cv_board.dictionary();
    let mut params = opencv::aruco::DetectorParameters::create()?;
    // Marker corners only seed the ChArUco corners (which
    // `interpolateCornersCharuco` refines itself), and a marker corner lies
    // (square - marker) / 2 per axis from its square's corner (4 mm on a
    // 30/22 mm board). OpenCV 4.6's default 5 px window (11 x 11) reaches
    // that saddle on a small or far board and snaps the marker corner onto
    // it: the interpolated corner starts px away and its own cornerSubPix
    // window, sized by the distance to that marker corner, shrinks to 1 px,
    // so it stays there (issue 31). A 2 px window keeps the saddle out
    // while the gap is over 2 px.
    params.set_corner_refinement_method(opencv::aruco::CORNER_REFINE_SUBPIX);
    params.set_corner_refinement_win_size(MARKER_REFINE_WIN_PX);
    let mut marker_corners: Vector<Vector<Point2f>> = Vector::new();
    let mut marker_ids: Vector<i32> = Vector::new();
    let mut rejected: Vector<Vector<Point2f>> = Vector::new();
    opencv::aruco::detect_markers(
        gray,
        &dictionary,
        &mut marker_corners,
        &mut marker_ids,
        &params,
        &mut rejected,
    )?;
    if marker_ids.is_empty() {
        return Ok(Detection::Unusable("no ChArUco markers found".into()));
    }
    let mut corners: Vector<Point2f> = Vector::new();
    let mut ids: Vector<i32> = Vector::new();
    opencv::aruco::interpolate_corners_charuco(
        &marker_corners,
        &marker_ids,
        gray,
        &cv_board,
        &mut corners,
        &mut ids,
        &opencv::core::no_array(),
        &opencv::core::no_array(),
        2,
    )?;
    if ids.len() < MIN_CORNERS {
        return Ok(Detection::Unusable(format!(
            "too few ChArUco corners: {} from {} markers, {MIN_CORNERS} needed",
            ids.len(),
            marker_ids.len()
        )));
    }
    if opencv::aruco::test_charuco_corners_collinear(&cv_board, &ids)? {
        return Ok(Detection::Unusable(format!(
            "ChArUco corners on one line: {} corners",
            ids.len()
        )));
    }
    Ok(Detection::Found(View {
        path: path.to_path_buf(),
        corners,
        ids,
    }))
}

/// Fits the lens to ChArUco views with `calibrateCameraCharucoExtended`.
pub(super) fn fit(views: &[&View], board: &Board, size: Size) -> Result<Fit, CameraCalError> {
    let cv_board = opencv_board(board)?;
    let corners: Vector<Vector<Point2f>> = views.iter().map(|v| v.corners.clone()).collect();
    let ids: Vector<Vector<i32>> = views.iter().map(|v| v.ids.clone()).collect();
    let mut o = FitOutput::default();
    let rms = opencv::aruco::calibrate_camera_charuco_extended(
        &corners,
        &ids,
        &cv_board,
        size,
        &mut o.k,
        &mut o.dist,
        &mut o.rvecs,
        &mut o.tvecs,
        &mut o.std_intrinsics,
        &mut o.std_extrinsics,
        &mut o.per_view,
        0,
        fit_criteria()?,
    )?;
    let input = FitInput {
        size,
        points: views.iter().map(|v| v.corners.len()).sum(),
        views: views.len(),
    };
    fit_of(o, rms, &input)
}

/// The board-frame points of ChArUco corners `ids`.
pub(super) fn object_points(
    board: &Board,
    ids: &Vector<i32>,
) -> Result<Vector<Point3f>, CameraCalError> {
    let all = opencv_board(board)?.chessboard_corners();
    ids.iter()
        .map(|id| {
            usize::try_from(id)
                .ok()
                .and_then(|i| all.get(i).ok())
                .ok_or_else(|| {
                    CameraCalError::Input(format!("no ChArUco corner {id} on the board"))
                })
        })
        .collect()
}
