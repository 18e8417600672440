//! Reading and writing images through OpenCV's imgcodecs, with errors that
//! name the file.

use std::path::Path;

use opencv::core::{Mat, Vector};
use opencv::prelude::*;

use crate::frame::Image;

/// An image file could not be read or written.
#[derive(Debug, thiserror::Error)]
pub enum ImageIoError {
    /// The file could not be read or decoded.
    #[error("cannot read image {path}: {reason}")]
    Read {
        /// The image file.
        path: String,
        /// Why (OpenCV's or the file system's words).
        reason: String,
    },
    /// The file could not be encoded or written.
    #[error("cannot write image {path}: {reason}")]
    Write {
        /// The image file.
        path: String,
        /// Why (OpenCV's or the file system's words).
        reason: String,
    },
}

/// Wraps our BGR image as an OpenCV matrix (copying).
pub fn to_mat(image: &Image) -> opencv::Result<Mat> {
    let flat = Mat::from_slice(&image.data)?;
    let shaped = flat.reshape(3, image.height as i32)?;
    shaped.try_clone()
}

/// Copies an 8-bit, 3-channel OpenCV matrix into our image type.
pub fn from_mat(mat: &Mat) -> opencv::Result<Image> {
    let size = mat.size()?;
    let continuous = if mat.is_continuous() {
        mat.try_clone()?
    } else {
        mat.clone()
    };
    Ok(Image {
        width: size.width as u32,
        height: size.height as u32,
        data: continuous.data_bytes()?.to_vec(),
    })
}

/// Writes an image; the format follows the extension (png, jpg, …).
pub fn write_image(path: &Path, image: &Image) -> Result<(), ImageIoError> {
    let fail = |reason: String| ImageIoError::Write {
        path: path.display().to_string(),
        reason,
    };
    let mat = to_mat(image).map_err(|e| fail(crate::util::chain(&e)))?;
    let name = path
        .to_str()
        .ok_or_else(|| fail("the path is not UTF-8".into()))?;
    match opencv::imgcodecs::imwrite(name, &mat, &Vector::new()) {
        Ok(true) => Ok(()),
        Ok(false) => Err(fail(
            "OpenCV could not encode it (unknown extension or unwritable folder)".into(),
        )),
        Err(e) => Err(fail(crate::util::chain(&e))),
    }
}

/// Reads a colour image.
pub fn read_image(path: &Path) -> Result<Image, ImageIoError> {
    let fail = |reason: String| ImageIoError::Read {
        path: path.display().to_string(),
        reason,
    };
    if !path.is_file() {
        return Err(fail("no such file".into()));
    }
    let name = path
        .to_str()
        .ok_or_else(|| fail("the path is not UTF-8".into()))?;
    let mat = opencv::imgcodecs::imread(name, opencv::imgcodecs::IMREAD_COLOR)
        .map_err(|e| fail(crate::util::chain(&e)))?;
    if mat.empty() {
        return Err(fail("not an image OpenCV can decode".into()));
    }
    from_mat(&mat).map_err(|e| fail(crate::util::chain(&e)))
}
