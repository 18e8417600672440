//! The calibration board (a chessboard or a ChArUco board, parsed from
//! the technician's words) and why a camera calibration fails: the types
//! the camera fit, the ChArUco detector, the simulated views and the
//! technician's devices share.

use opencv::core::{Point3f, Vector};
use serde::Serialize;

use crate::vision::image_io;

/// Why a camera calibration failed.
#[derive(Debug, thiserror::Error)]
pub enum CameraCalError {
    /// The views or the board given are not usable as such (named in the message).
    #[error("{0}")]
    Input(String),
    #[error(
        "only {usable} of {total} views of the {board} are usable, and at least {needed} are needed{why}: take more views, over the whole picture"
    )]
    /// Too few views with the board found to calibrate with.
    TooFewViews {
        /// Views in which the whole board (or enough ChArUco corners) was found.
        usable: usize,
        /// Views given.
        total: usize,
        /// Fewest usable views accepted.
        needed: usize,
        /// The board, in words ([`Board::describe`]).
        board: String,
        /// The reasons the others were not used, counted ("" when all were).
        why: String,
    },
    /// An OpenCV call failed.
    #[error("OpenCV")]
    OpenCv(#[from] opencv::Error),
    /// A view could not be read or converted.
    #[error(transparent)]
    Image(#[from] image_io::ImageIoError),
}

/// The markers of a ChArUco board: their side and OpenCV dictionary.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct CharucoMarkers {
    /// Side of each ArUco marker, mm.
    pub marker_mm: f64,
    /// One of [`crate::vision::aruco::DICTIONARIES`].
    pub dictionary: &'static str,
}

/// A calibration board: a chessboard of `cols` × `rows` inner corners with
/// squares of `square_mm`, or, with `charuco`, a ChArUco board of
/// (`cols` + 1) × (`rows` + 1) squares with markers in its white squares.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Board {
    /// Inner corners across.
    pub cols: i32,
    /// Inner corners down.
    pub rows: i32,
    /// Side of one square, mm.
    pub square_mm: f64,
    /// The markers when it is a ChArUco board; `None` for a plain chessboard.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub charuco: Option<CharucoMarkers>,
}

fn parse_pair(
    s: &str,
    flag: &str,
    what: &str,
    range: std::ops::RangeInclusive<i32>,
) -> Result<(i32, i32), CameraCalError> {
    let bad = || {
        CameraCalError::Input(format!(
            "{flag}: expected COLSxROWS with {}–{} {what} each, such as 9x6, found {s:?}",
            range.start(),
            range.end()
        ))
    };
    let (c, r) = s.split_once(['x', 'X']).ok_or_else(bad)?;
    let parse = |v: &str| v.trim().parse::<i32>().ok().filter(|n| range.contains(n));
    match (parse(c), parse(r)) {
        (Some(c), Some(r)) => Ok((c, r)),
        _ => Err(bad()),
    }
}

fn positive(v: f64, flag: &str) -> Result<f64, CameraCalError> {
    if v > 0.0 && v.is_finite() {
        Ok(v)
    } else {
        Err(CameraCalError::Input(format!(
            "{flag}: expected a positive size, found {v}"
        )))
    }
}

impl Board {
    /// A chessboard of `cols` × `rows` inner corners.
    pub fn chessboard(cols: i32, rows: i32, square_mm: f64) -> Self {
        Self {
            cols,
            rows,
            square_mm,
            charuco: None,
        }
    }

    /// Parses a chessboard's inner corners, `9x6`.
    pub fn parse(s: &str, square_mm: f64) -> Result<Self, CameraCalError> {
        let (cols, rows) = parse_pair(s, "--board", "inner corners", 2..=100)?;
        Ok(Self::chessboard(
            cols,
            rows,
            positive(square_mm, "--square-mm")?,
        ))
    }

    /// Parses a ChArUco board: `7x5` squares (as OpenCV's `CharucoBoard`
    /// counts them), square and marker sides, dictionary name.
    pub fn parse_charuco(
        s: &str,
        square_mm: f64,
        marker_mm: f64,
        dictionary: &str,
    ) -> Result<Self, CameraCalError> {
        let (sx, sy) = parse_pair(s, "--charuco", "squares", 3..=100)?;
        let square_mm = positive(square_mm, "--square-mm")?;
        let marker_mm = positive(marker_mm, "--marker-mm")?;
        if marker_mm >= square_mm {
            return Err(CameraCalError::Input(format!(
                "--marker-mm: a marker must be smaller than its square ({square_mm} mm), found {marker_mm}"
            )));
        }
        let dictionary = crate::vision::aruco::dictionary_index(dictionary)
            .ok()
            .and_then(|i| crate::vision::aruco::DICTIONARIES.get(i as usize))
            .ok_or_else(|| {
                CameraCalError::Input(format!(
                    "--dict: unknown ArUco dictionary {dictionary:?}; expected one of {}",
                    crate::vision::aruco::DICTIONARIES.join(", ")
                ))
            })?;
        Ok(Self {
            cols: sx - 1,
            rows: sy - 1,
            square_mm,
            charuco: Some(CharucoMarkers {
                marker_mm,
                dictionary,
            }),
        })
    }

    /// Squares across and down (inner corners + 1).
    pub fn squares(&self) -> (i32, i32) {
        (self.cols + 1, self.rows + 1)
    }

    /// The board in words.
    pub fn describe(&self) -> String {
        match &self.charuco {
            None => format!(
                "{}×{} chessboard (inner corners, {} mm squares)",
                self.cols, self.rows, self.square_mm
            ),
            Some(m) => {
                let (sx, sy) = self.squares();
                format!(
                    "{sx}×{sy} ChArUco board ({} mm squares, {} mm {} markers)",
                    self.square_mm, m.marker_mm, m.dictionary
                )
            }
        }
    }

    /// The chessboard's inner corners in the board frame, row by row.
    pub(super) fn object_points(&self) -> Vector<Point3f> {
        (0..self.rows)
            .flat_map(|r| (0..self.cols).map(move |c| (r, c)))
            .map(|(r, c)| {
                Point3f::new(
                    c as f32 * self.square_mm as f32,
                    r as f32 * self.square_mm as f32,
                    0.0,
                )
            })
            .collect()
    }
}
