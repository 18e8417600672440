//! ArUco marker bit patterns for the simulated torch, taken from OpenCV's
//! own dictionaries so the rendered tags are the real ones.

use opencv::core::Mat;
use opencv::prelude::*;

/// Cells of one marker including its one-cell black border: `cells[row][col]`
/// is true for white.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct MarkerBits {
    pub id: i32,
    pub cells: Vec<Vec<bool>>,
}

impl MarkerBits {
    /// Number of cells per side (border included).
    pub fn side(&self) -> usize {
        self.cells.len()
    }
}

/// The bits of marker `id` of OpenCV's DICT_6X6_250.
pub fn dict_6x6_250(id: i32) -> opencv::Result<MarkerBits> {
    let dict = opencv::aruco::get_predefined_dictionary(
        opencv::aruco::PREDEFINED_DICTIONARY_NAME::DICT_6X6_250,
    )?;
    let side = 8;
    let mut img = Mat::default();
    opencv::aruco::draw_marker(&dict, id, side, &mut img, 1)?;
    let mut cells = vec![vec![false; side as usize]; side as usize];
    for (r, row) in cells.iter_mut().enumerate() {
        for (c, cell) in row.iter_mut().enumerate() {
            *cell = *img.at_2d::<u8>(r as i32, c as i32)? > 127;
        }
    }
    Ok(MarkerBits { id, cells })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn markers_have_a_black_border_and_differ() {
        let a = dict_6x6_250(23).unwrap();
        let b = dict_6x6_250(40).unwrap();
        assert_eq!(a.side(), 8);
        for i in 0..8 {
            assert!(!a.cells[0][i] && !a.cells[7][i] && !a.cells[i][0] && !a.cells[i][7]);
        }
        assert_ne!(a.cells, b.cells);
    }
}
