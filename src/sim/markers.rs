//! ArUco marker bit patterns for the simulated torch and ChArUco boards,
//! taken from OpenCV's own dictionaries and board layout so the rendered
//! tags and boards are the real ones.

pub use crate::vision::aruco::MarkerBits;

/// The bits of marker `id` of one of OpenCV's predefined dictionaries, by
/// name (`DICT_6X6_250`).
pub fn marker_bits(dictionary: &str, id: i32) -> Result<MarkerBits, super::SimError> {
    crate::vision::aruco::marker_bits(dictionary, id).map_err(|e| super::SimError::Marker {
        dictionary: dictionary.to_owned(),
        id,
        reason: crate::util::chain(&e),
    })
}

/// One marker of a ChArUco board in the plate frame W (mm; z towards the
/// camera, origin at the board's centre): its bits and the W positions of
/// its top-left corner and of its image x and y directions (unit vectors,
/// as the printed marker is read).
#[derive(Debug, Clone, PartialEq)]
pub struct PlacedMarker {
    /// The marker's cells with their black border (`true`: white).
    pub bits: MarkerBits,
    /// Its top-left corner in W, mm.
    pub origin: [f64; 2],
    /// Unit vector in W along the marker's image x.
    pub along_x: [f64; 2],
    /// Unit vector in W along the marker's image y.
    pub along_y: [f64; 2],
    /// Side of the marker, mm.
    pub side_mm: f64,
}

/// A ChArUco board laid out as OpenCV 4.6's `CharucoBoard` lays it out:
/// `squares` (across, down), the marker in each white square (`None`: a
/// black square), square by square, row-major from W's top-left.
#[derive(Debug, Clone, PartialEq)]
pub struct CharucoLayout {
    /// Squares across and down.
    pub squares: (i32, i32),
    /// Side of one square, mm.
    pub square_mm: f64,
    /// Each square's marker (`None`: a black square), row-major.
    pub cells: Vec<Option<PlacedMarker>>,
}

impl CharucoLayout {
    /// The board's layout from OpenCV itself.
    pub fn new(
        squares: (i32, i32),
        square_mm: f64,
        marker_mm: f64,
        dictionary: &str,
    ) -> Result<Self, super::SimError> {
        use super::SimError::Board;
        use opencv::prelude::*;
        let index = crate::vision::aruco::dictionary_index(dictionary)
            .map_err(|e| Board(crate::util::chain(&e)))?;
        let fail = |e: opencv::Error| {
            Board(format!(
                "{squares:?} squares: {e}",
                e = crate::util::Chain(&e)
            ))
        };
        let dict = opencv::aruco::get_predefined_dictionary_i32(index).map_err(fail)?;
        let board = opencv::aruco::CharucoBoard::create(
            squares.0,
            squares.1,
            square_mm as f32,
            marker_mm as f32,
            &dict,
        )
        .map_err(fail)?;
        let (w, h) = (
            f64::from(squares.0) * square_mm,
            f64::from(squares.1) * square_mm,
        );
        let corners: Vec<Vec<[f64; 2]>> = board
            .obj_points()
            .iter()
            .map(|m| m.iter().map(|p| [f64::from(p.x), f64::from(p.y)]).collect())
            .collect();
        // OpenCV 4.6 reads its boards with y up (a marker's corners run
        // clockwise with y up); later versions with y down. W has y up
        // as the camera sees it: flip a y-down layout.
        let y_down = corners.first().is_some_and(|c| {
            let (e1, e3) = (sub(c[1], c[0]), sub(c[3], c[0]));
            e1[0] * e3[1] - e1[1] * e3[0] > 0.0
        });
        let to_w = |p: [f64; 2]| {
            let y = if y_down { h - p[1] } else { p[1] };
            [p[0] - w / 2.0, y - h / 2.0]
        };
        let mut cells = vec![None; (squares.0 * squares.1) as usize];
        for (c, id) in corners.iter().zip(board.ids().iter()) {
            let [o, x1, y1] = [to_w(c[0]), to_w(c[1]), to_w(c[3])];
            let side = marker_mm;
            let unit = |a: [f64; 2]| [a[0] / side, a[1] / side];
            let centre = [(o[0] + to_w(c[2])[0]) / 2.0, (o[1] + to_w(c[2])[1]) / 2.0];
            let (i, j) = (
                ((centre[0] + w / 2.0) / square_mm).floor() as i32,
                ((h / 2.0 - centre[1]) / square_mm).floor() as i32,
            );
            if !(0..squares.0).contains(&i) || !(0..squares.1).contains(&j) {
                return Err(Board(format!("marker {id} lies outside its board")));
            }
            cells[(j * squares.0 + i) as usize] = Some(PlacedMarker {
                bits: marker_bits(dictionary, id)?,
                origin: o,
                along_x: unit(sub(x1, o)),
                along_y: unit(sub(y1, o)),
                side_mm: side,
            });
        }
        Ok(Self {
            squares,
            square_mm,
            cells,
        })
    }

    /// Whether W point (x, y) is white: the board is centred on W's origin;
    /// `None` outside the board.
    pub fn white_at(&self, x: f64, y: f64) -> Option<bool> {
        let s = self.square_mm;
        let (w, h) = (f64::from(self.squares.0) * s, f64::from(self.squares.1) * s);
        let (u, v) = ((x + w / 2.0) / s, (h / 2.0 - y) / s);
        if u < 0.0 || v < 0.0 || u >= f64::from(self.squares.0) || v >= f64::from(self.squares.1) {
            return None;
        }
        let cell = self.cells[(v as i32 * self.squares.0 + u as i32) as usize].as_ref();
        let Some(m) = cell else {
            return Some(false);
        };
        let d = [x - m.origin[0], y - m.origin[1]];
        let a = (d[0] * m.along_x[0] + d[1] * m.along_x[1]) / m.side_mm;
        let b = (d[0] * m.along_y[0] + d[1] * m.along_y[1]) / m.side_mm;
        if !(0.0..1.0).contains(&a) || !(0.0..1.0).contains(&b) {
            return Some(true);
        }
        let n = m.bits.side() as f64;
        Some(m.bits.cells[(b * n) as usize][(a * n) as usize])
    }
}

fn sub(a: [f64; 2], b: [f64; 2]) -> [f64; 2] {
    [a[0] - b[0], a[1] - b[1]]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn markers_have_a_black_border_and_differ() {
        let a = marker_bits("DICT_6X6_250", 23).unwrap();
        let b = marker_bits("DICT_6X6_250", 40).unwrap();
        assert_eq!(a.side(), 8);
        for i in 0..8 {
            assert!(!a.cells[0][i] && !a.cells[7][i] && !a.cells[i][0] && !a.cells[i][7]);
        }
        assert_ne!(a.cells, b.cells);
        assert_eq!(marker_bits("DICT_4X4_50", 3).unwrap().side(), 6);
        assert!(marker_bits("DICT_6X6_250", 400).is_err());
        assert!(marker_bits("DICT_9X9", 1).is_err());
    }

    #[test]
    fn charuco_layout_puts_markers_in_the_white_squares_as_opencv_does() {
        let b = CharucoLayout::new((7, 5), 30.0, 22.0, "DICT_6X6_250").unwrap();
        // 35 squares: 17 markers, the corner squares black (odd rows).
        assert_eq!(b.cells.iter().filter(|c| c.is_some()).count(), 17);
        assert!(b.cells[0].is_none() && b.cells[34].is_none());
        // Top-left square black, the one right of it white with marker 0's
        // black border 4 mm in.
        assert_eq!(b.white_at(-100.0, 70.0), Some(false));
        assert_eq!(b.white_at(-73.0, 70.0), Some(true));
        assert_eq!(b.white_at(-70.0, 70.0), Some(false));
        assert_eq!(b.white_at(-106.0, 0.0), None);
    }
}
