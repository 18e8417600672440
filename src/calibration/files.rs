//! Calibration files: camera intrinsics as OpenCV FileStorage YAML (written
//! and read by OpenCV itself, with each intrinsic's standard deviation,
//! every view's error and the coverage grid when the calibration had them; ROS `camera_info`
//! YAML and files without those fields are read too), the other
//! calibrations as TOML with a `schema_version`. Writes are atomic (a temp
//! file renamed into place) and keep the previous file as `.bak`; a corrupt
//! file gets an error naming the file and field and never replaces a good one.

use std::path::{Path, PathBuf};

use opencv::core::{FileNode, FileStorage, Mat};
use opencv::prelude::*;
use serde::Serialize;
use serde::de::DeserializeOwned;

use super::camera::{CameraCalibration, IntrinsicsStd, ViewReport};
use crate::geometry::CameraModel;

/// A calibration file could not be read or written.
#[derive(Debug, thiserror::Error)]
pub enum CalibFileError {
    /// The file is missing, unreadable or not the expected format.
    #[error("{path}: {message}")]
    Invalid {
        /// The file.
        path: String,
        /// What is wrong, and what was expected.
        message: String,
    },
    /// One field holds a value out of its range or of the wrong kind.
    #[error("{path}: field `{field}`: {message}")]
    Field {
        /// The file.
        path: String,
        /// The field's name in the file.
        field: &'static str,
        /// What is wrong, and what was expected.
        message: String,
    },
    /// The file could not be written (or read back after writing).
    #[error("cannot write {path}: {message}")]
    Write {
        /// The file.
        path: String,
        /// The underlying failure.
        message: String,
    },
}

/// A value of a calibration file out of its range: the field and what
/// was expected (the file is named where it is reported).
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("field `{field}`: {message}")]
pub struct FieldProblem {
    /// The field's name in the file.
    pub field: &'static str,
    /// What is wrong, and what was expected.
    pub message: String,
}

impl FieldProblem {
    /// The problem with `field`.
    pub fn new(field: &'static str, message: String) -> Self {
        Self { field, message }
    }
}

/// Current schema of the TOML calibration files.
pub const SCHEMA_VERSION: u32 = 1;

fn temp_sibling(path: &Path) -> PathBuf {
    let name = path
        .file_name()
        .map_or_else(|| "calib".into(), |n| n.to_string_lossy().into_owned());
    // Keep the extension: OpenCV picks the format from it.
    path.with_file_name(format!(".tmp-{}-{name}", std::process::id()))
}

/// Removes a temp file that did not read back; the write's own error is
/// what the caller reports, so a failure here is only logged.
fn discard(tmp: &Path) {
    if let Err(e) = std::fs::remove_file(tmp) {
        tracing::warn!(
            "cannot remove the temporary file {}: {e}",
            tmp.display(),
            e = crate::util::Chain(&e)
        );
    }
}

/// Moves a finished temp file into place, keeping the previous file as `.bak`.
fn commit(tmp: &Path, path: &Path) -> Result<(), CalibFileError> {
    let fail = |e: std::io::Error| CalibFileError::Write {
        path: path.display().to_string(),
        message: crate::util::chain(&e),
    };
    if path.is_file() {
        let bak = PathBuf::from(format!("{}.bak", path.display()));
        std::fs::copy(path, &bak).map_err(fail)?;
    }
    std::fs::File::open(tmp)
        .and_then(|f| f.sync_all())
        .map_err(fail)?;
    std::fs::rename(tmp, path).map_err(fail)
}

/// Writes camera intrinsics in OpenCV's FileStorage YAML.
pub fn write_camera_yaml(path: &Path, cal: &CameraCalibration) -> Result<(), CalibFileError> {
    let fail = |e: opencv::Error| CalibFileError::Write {
        path: path.display().to_string(),
        message: crate::util::chain(&e),
    };
    let tmp = temp_sibling(path);
    let c = &cal.camera;
    {
        let mut fs = FileStorage::new(&tmp, opencv::core::FileStorage_Mode::WRITE as i32, "")
            .map_err(fail)?;
        fs.write_i32("image_width", c.width as i32).map_err(fail)?;
        fs.write_i32("image_height", c.height as i32)
            .map_err(fail)?;
        let k = Mat::from_slice_2d(&[[c.fx, 0.0, c.cx], [0.0, c.fy, c.cy], [0.0, 0.0, 1.0]])
            .map_err(fail)?;
        fs.write_mat("camera_matrix", &k).map_err(fail)?;
        let d = Mat::from_slice_2d(&c.dist.map(|v| [v])).map_err(fail)?;
        fs.write_mat("distortion_coefficients", &d).map_err(fail)?;
        fs.write_f64("avg_reprojection_error", cal.rms_px)
            .map_err(fail)?;
        let per: Vec<[f64; 1]> = cal.per_view_rms_px.iter().map(|v| [*v]).collect();
        if !per.is_empty() {
            let m = Mat::from_slice_2d(&per).map_err(fail)?;
            fs.write_mat("per_view_reprojection_errors", &m)
                .map_err(fail)?;
        }
        fs.write_i32("nframes", cal.views_used.len() as i32)
            .map_err(fail)?;
        let std = Mat::from_slice_2d(&cal.std.to_array().map(|v| [v])).map_err(fail)?;
        fs.write_mat("std_deviations_intrinsics", &std)
            .map_err(fail)?;
        if let Some(cov) = &cal.covariance {
            let m = Mat::from_slice_2d(cov.as_slice()).map_err(fail)?;
            fs.write_mat("covariance_intrinsics", &m).map_err(fail)?;
        }
        fs.write_str("board", &cal.board.describe()).map_err(fail)?;
        write_coverage(&mut fs, &cal.coverage_grid).map_err(fail)?;
        write_views(&mut fs, &cal.per_view).map_err(fail)?;
        fs.write_str("calibration_time", &now_rfc3339())
            .map_err(fail)?;
        fs.release().map_err(fail)?;
    }
    // What OpenCV wrote must read back before it replaces anything.
    if let Err(e) = read_camera_yaml(&tmp) {
        discard(&tmp);
        return Err(CalibFileError::Write {
            path: path.display().to_string(),
            message: format!(
                "the new file did not read back ({e}); the old one is kept",
                e = crate::util::Chain(&e)
            ),
        });
    }
    commit(&tmp, path)
}

/// The coverage grid (corners per cell, row by row) as an integer matrix
/// `coverage_grid`; nothing when it is empty.
fn write_coverage(fs: &mut FileStorage, grid: &[Vec<usize>]) -> Result<(), opencv::Error> {
    let rows: Vec<Vec<i32>> = grid
        .iter()
        .map(|r| {
            r.iter()
                .map(|&n| i32::try_from(n).unwrap_or(i32::MAX))
                .collect()
        })
        .collect();
    if rows.is_empty() || rows[0].is_empty() || rows.iter().any(|r| r.len() != rows[0].len()) {
        return Ok(());
    }
    let m = Mat::from_slice_2d(&rows)?;
    fs.write_mat("coverage_grid", &m)
}

/// The coverage grid a file holds (`None` in files written before it was
/// kept).
fn read_coverage(fs: &FileStorage, p: &str) -> Result<Option<Vec<Vec<usize>>>, CalibFileError> {
    let bad = |message: String| CalibFileError::Field {
        path: p.to_owned(),
        field: "coverage_grid",
        message,
    };
    let node = top_node(fs, p, "coverage_grid")?;
    if node.is_none().unwrap_or(true) {
        return Ok(None);
    }
    let m = node
        .mat()
        .map_err(|e| bad(format!("expected an integer matrix ({})", e.message)))?;
    let mut m32 = Mat::default();
    m.convert_to_def(&mut m32, opencv::core::CV_32S)
        .map_err(|e| bad(e.message))?;
    let (rows, cols) = (m32.rows().max(0) as usize, m32.cols().max(0) as usize);
    let cont = m32.try_clone().map_err(|e| bad(e.message))?;
    let v = cont.data_typed::<i32>().map_err(|e| bad(e.message))?;
    if rows == 0 || cols == 0 || v.len() != rows * cols || v.iter().any(|&n| n < 0) {
        return Err(bad("expected a matrix of corner counts (0 or more)".into()));
    }
    Ok(Some(
        v.chunks(cols)
            .map(|r| r.iter().map(|&n| n as usize).collect())
            .collect(),
    ))
}

/// Every view as a sequence of maps: `file`, `corners`, `error_px` (where
/// the board was found), `used` (1 or 0) and `reason` (where not used).
fn write_views(fs: &mut FileStorage, views: &[ViewReport]) -> Result<(), opencv::Error> {
    fs.start_write_struct("per_view", opencv::core::FileNode_SEQ, "")?;
    for v in views {
        fs.start_write_struct(
            "",
            opencv::core::FileNode_MAP | opencv::core::FileNode_FLOW,
            "",
        )?;
        fs.write_str("file", &v.file)?;
        fs.write_i32("corners", v.corners as i32)?;
        if let Some(e) = v.error_px {
            fs.write_f64("error_px", e)?;
        }
        fs.write_i32("used", i32::from(v.used))?;
        if let Some(r) = &v.reason {
            fs.write_str("reason", r)?;
        }
        fs.end_write_struct()?;
    }
    fs.end_write_struct()
}

/// The views of a file's `per_view` sequence (empty where it has none).
fn read_views(node: &FileNode, path: &str) -> Result<Vec<ViewReport>, CalibFileError> {
    let bad = |message: String| CalibFileError::Field {
        path: path.to_owned(),
        field: "per_view",
        message,
    };
    let err = |e: opencv::Error| bad(crate::util::chain(&e));
    if node.is_none().map_err(err)? {
        return Ok(Vec::new());
    }
    if !node.is_seq().map_err(err)? {
        return Err(bad("expected a sequence of views".into()));
    }
    let present = |n: &FileNode| n.is_none().map(|none| !none).unwrap_or(false);
    (0..node.size().map_err(err)?)
        .map(|i| {
            let v = node.at(i as i32).map_err(err)?;
            let field = |name: &str| v.get(name).map_err(err);
            let file = field("file")?;
            if !file.is_string().map_err(err)? {
                return Err(bad(format!("view {}: `file` missing", i + 1)));
            }
            let error = field("error_px")?;
            let reason = field("reason")?;
            Ok(ViewReport {
                file: file.to_string().map_err(err)?,
                corners: field("corners")?.to_i32().map_err(err)?.max(0) as usize,
                error_px: if present(&error) {
                    Some(error.real().map_err(err)?)
                } else {
                    None
                },
                used: field("used")?.to_i32().map_err(err)? != 0,
                reason: if present(&reason) {
                    Some(reason.to_string().map_err(err)?)
                } else {
                    None
                },
            })
        })
        .collect()
}

/// The current time as RFC 3339 (UTC, whole seconds): the `created` stamp.
pub fn now_rfc3339() -> String {
    humantime::format_rfc3339_seconds(std::time::SystemTime::now()).to_string()
}

/// Age of an RFC 3339 stamp, or `None` when it does not parse.
pub fn age_of(stamp: &str) -> Option<std::time::Duration> {
    let t = humantime::parse_rfc3339_weak(stamp.trim()).ok()?;
    std::time::SystemTime::now().duration_since(t).ok()
}

/// Camera intrinsics read from a file.
#[derive(Debug, Clone, PartialEq)]
pub struct CameraFile {
    /// The intrinsics and distortion.
    pub camera: CameraModel,
    /// The RMS reprojection error the file records, px.
    pub avg_reprojection_error: Option<f64>,
    /// When it was made, if the file says (OpenCV's tools write this too).
    pub calibration_time: Option<String>,
    /// Standard deviations of the intrinsics (files written before they
    /// were kept have none).
    pub std: Option<IntrinsicsStd>,
    /// Every view of the calibration (empty in older files).
    pub per_view: Vec<ViewReport>,
    /// The intrinsics' covariance (fx fy cx cy k1 k2 p1 p2 k3), row by row.
    pub covariance: Option<[[f64; 9]; 9]>,
    /// Board corners per coverage cell, row by row (older files have none).
    pub coverage_grid: Option<Vec<Vec<usize>>>,
}

fn node_numbers(
    node: &FileNode,
    path: &str,
    field: &'static str,
) -> Result<Vec<f64>, CalibFileError> {
    let bad = |message: String| CalibFileError::Field {
        path: path.to_owned(),
        field,
        message,
    };
    let err = |e: opencv::Error| bad(crate::util::chain(&e));
    if node.is_none().map_err(err)? {
        return Err(bad("missing".into()));
    }
    // An OpenCV matrix (!!opencv-matrix) …
    if let Ok(m) = node.mat()
        && !m.empty()
    {
        let mut m64 = Mat::default();
        m.convert_to_def(&mut m64, opencv::core::CV_64F)
            .map_err(err)?;
        let cont = m64.try_clone().map_err(err)?;
        return Ok(cont.data_typed::<f64>().map_err(err)?.to_vec());
    }
    // … or a ROS-style map with a `data` list.
    let data = if node.is_map().map_err(err)? {
        node.get("data").map_err(err)?
    } else {
        node.clone()
    };
    if !data.is_seq().map_err(err)? {
        return Err(bad("expected a matrix or a list of numbers".into()));
    }
    (0..data.size().map_err(err)?)
        .map(|i| data.at(i as i32).and_then(|n| n.real()).map_err(err))
        .collect()
}

/// Reads intrinsics from OpenCV FileStorage YAML or ROS `camera_info` YAML.
pub fn read_camera_yaml(path: &Path) -> Result<CameraFile, CalibFileError> {
    let p = path.display().to_string();
    let fs = open_storage(path, &p)?;
    let camera = read_intrinsics(&fs, &p)?;
    let avg = fs
        .get_node("avg_reprojection_error")
        .ok()
        .filter(|n| !n.is_none().unwrap_or(true))
        .and_then(|n| n.real().ok());
    let calibration_time = fs
        .get_node("calibration_time")
        .ok()
        .filter(|n| n.is_string().unwrap_or(false))
        .and_then(|n| n.to_string().ok());
    let std = read_std(&fs, &p)?;
    let covariance = read_covariance(&fs, &p)?;
    let coverage_grid = read_coverage(&fs, &p)?;
    let views = top_node(&fs, &p, "per_view")?;
    Ok(CameraFile {
        coverage_grid,
        camera,
        avg_reprojection_error: avg,
        calibration_time,
        std,
        per_view: read_views(&views, &p)?,
        covariance,
    })
}

/// Opens a camera file in OpenCV's FileStorage, in memory (`p`: its path
/// in messages).
fn open_storage(path: &Path, p: &str) -> Result<FileStorage, CalibFileError> {
    if !path.is_file() {
        return Err(CalibFileError::Invalid {
            path: p.to_owned(),
            message: "no such file".into(),
        });
    }
    let text = std::fs::read_to_string(path).map_err(|e| CalibFileError::Invalid {
        path: p.to_owned(),
        message: format!("cannot read: {e}", e = crate::util::Chain(&e)),
    })?;
    // ROS camera_info files are plain YAML without OpenCV's `%YAML:1.0`
    // directive, which OpenCV's reader needs: add it, in memory.
    let trimmed = text.trim_start();
    let content =
        if trimmed.starts_with("%YAML") || trimmed.starts_with('<') || trimmed.starts_with('{') {
            text.clone()
        } else {
            format!("%YAML:1.0\n---\n{text}")
        };
    let flags =
        opencv::core::FileStorage_Mode::READ as i32 | opencv::core::FileStorage_Mode::MEMORY as i32;
    FileStorage::new(&content, flags, "").map_err(|e| CalibFileError::Invalid {
        path: p.to_owned(),
        message: format!(
            "not a YAML/XML file OpenCV can read ({})",
            e.message.lines().next().unwrap_or("")
        ),
    })
}

/// A top-level node of the file (OpenCV's "none" node when absent).
fn top_node(fs: &FileStorage, p: &str, name: &str) -> Result<FileNode, CalibFileError> {
    fs.get_node(name).map_err(|e| CalibFileError::Invalid {
        path: p.to_owned(),
        message: crate::util::chain(&e),
    })
}

/// The image size, camera matrix and distortion, checked.
fn read_intrinsics(fs: &FileStorage, p: &str) -> Result<CameraModel, CalibFileError> {
    let int = |field: &'static str| -> Result<u32, CalibFileError> {
        let n = fs.get_node(field).map_err(|e| CalibFileError::Field {
            path: p.to_owned(),
            field,
            message: crate::util::chain(&e),
        })?;
        let v = n.to_i32().unwrap_or(0);
        if n.is_none().unwrap_or(true) || v <= 0 {
            return Err(CalibFileError::Field {
                path: p.to_owned(),
                field,
                message: "missing or not a positive whole number".into(),
            });
        }
        Ok(v as u32)
    };
    let width = int("image_width")?;
    let height = int("image_height")?;
    let k = node_numbers(&top_node(fs, p, "camera_matrix")?, p, "camera_matrix")?;
    if k.len() != 9 {
        return Err(CalibFileError::Field {
            path: p.to_owned(),
            field: "camera_matrix",
            message: format!("expected 9 numbers (3×3), found {}", k.len()),
        });
    }
    let d_node = top_node(fs, p, "distortion_coefficients")?;
    let d = node_numbers(&d_node, p, "distortion_coefficients")?;
    if !(4..=8).contains(&d.len()) {
        return Err(CalibFileError::Field {
            path: p.to_owned(),
            field: "distortion_coefficients",
            message: format!(
                "expected 4 to 8 numbers (k1 k2 p1 p2 [k3 …]), found {}",
                d.len()
            ),
        });
    }
    let camera = CameraModel {
        fx: k[0],
        fy: k[4],
        cx: k[2],
        cy: k[5],
        dist: [d[0], d[1], d[2], d[3], d.get(4).copied().unwrap_or(0.0)],
        width,
        height,
    };
    camera.validate().map_err(|e| CalibFileError::Field {
        path: p.to_owned(),
        field: "camera_matrix",
        message: crate::util::chain(&e),
    })?;
    Ok(camera)
}

/// The intrinsics' standard deviations, when the file has them.
fn read_std(fs: &FileStorage, p: &str) -> Result<Option<IntrinsicsStd>, CalibFileError> {
    let node = top_node(fs, p, "std_deviations_intrinsics")?;
    if node.is_none().unwrap_or(true) {
        return Ok(None);
    }
    let v = node_numbers(&node, p, "std_deviations_intrinsics")?;
    IntrinsicsStd::from_slice(&v)
        .map(Some)
        .ok_or_else(|| CalibFileError::Field {
            path: p.to_owned(),
            field: "std_deviations_intrinsics",
            message: format!(
                "expected 9 numbers (fx fy cx cy k1 k2 p1 p2 k3), found {}",
                v.len()
            ),
        })
}

/// The intrinsics' 9 × 9 covariance, when the file has it.
fn read_covariance(fs: &FileStorage, p: &str) -> Result<Option<[[f64; 9]; 9]>, CalibFileError> {
    let node = top_node(fs, p, "covariance_intrinsics")?;
    if node.is_none().unwrap_or(true) {
        return Ok(None);
    }
    let v = node_numbers(&node, p, "covariance_intrinsics")?;
    if v.len() != 81 {
        return Err(CalibFileError::Field {
            path: p.to_owned(),
            field: "covariance_intrinsics",
            message: format!("expected 81 numbers (9×9), found {}", v.len()),
        });
    }
    Ok(Some(std::array::from_fn(|r| {
        std::array::from_fn(|c| v[9 * r + c])
    })))
}

/// Writes a TOML calibration file atomically (with `.bak`); the new file
/// must read back as a `T` before it replaces the old one.
pub fn write_toml<T: Serialize + DeserializeOwned>(
    path: &Path,
    value: &T,
) -> Result<(), CalibFileError> {
    let fail = |message: String| CalibFileError::Write {
        path: path.display().to_string(),
        message,
    };
    let text = toml::to_string_pretty(value).map_err(|e| fail(crate::util::chain(&e)))?;
    let tmp = temp_sibling(path);
    std::fs::write(&tmp, text).map_err(|e| fail(crate::util::chain(&e)))?;
    if let Err(e) = read_toml::<T>(&tmp) {
        discard(&tmp);
        return Err(fail(format!(
            "the new file did not read back ({e}); the old one is kept",
            e = crate::util::Chain(&e)
        )));
    }
    commit(&tmp, path)
}

/// Reads a TOML calibration file, checking `schema_version`.
pub fn read_toml<T: DeserializeOwned>(path: &Path) -> Result<T, CalibFileError> {
    let p = path.display().to_string();
    let text = std::fs::read_to_string(path).map_err(|e| CalibFileError::Invalid {
        path: p.clone(),
        message: format!("cannot read: {e}", e = crate::util::Chain(&e)),
    })?;
    let table: toml::Table = toml::from_str(&text).map_err(|e| CalibFileError::Invalid {
        path: p.clone(),
        message: crate::util::chain(&e).trim().replace('\n', " "),
    })?;
    match table
        .get("schema_version")
        .and_then(toml::Value::as_integer)
    {
        Some(v) if v == i64::from(SCHEMA_VERSION) => {}
        Some(v) => {
            return Err(CalibFileError::Field {
                path: p,
                field: "schema_version",
                message: format!("expected {SCHEMA_VERSION}, found {v}"),
            });
        }
        None => {
            return Err(CalibFileError::Field {
                path: p,
                field: "schema_version",
                message: "missing".into(),
            });
        }
    }
    toml::from_str(&text).map_err(|e| CalibFileError::Invalid {
        path: p,
        message: crate::util::chain(&e).trim().replace('\n', " "),
    })
}
