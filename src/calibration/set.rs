//! The calibrations in force: each one loaded from the calibration folder
//! (`calib/` by default), falling back to its `.bak` when the file is
//! corrupt and to the station file's nominal values when there is none,
//! with where it came from, its age and its quality.

use std::path::{Path, PathBuf};

use nalgebra::{Isometry3, Point3};
use serde::Serialize;

use super::files::{self, CalibFileError};
use super::galvo::GalvoCalibration;
use super::plate::PlateCalibration;
use super::range::RangeCalibration;
use super::tool::ToolCalibration;
use crate::config::StationConfig;
use crate::geometry::{CameraModel, GalvoModel};

/// The camera intrinsics' file name in the calibration folder.
pub const CAMERA_FILE: &str = "camera.yaml";
/// The rangefinder correction's file name in the calibration folder.
pub const RANGE_FILE: &str = "range.toml";
/// The galvo model's file name in the calibration folder.
pub const GALVO_FILE: &str = "galvo.toml";
/// The torch tool's file name in the calibration folder.
pub const TOOL_FILE: &str = "tool.toml";
/// The plate pose's file name in the calibration folder.
pub const PLATE_FILE: &str = "plate.toml";

/// Where one calibration in force came from.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Provenance {
    /// camera, range, galvo, tool or plate.
    pub name: &'static str,
    /// The file it was read from, or `None` for the station file's nominal values.
    pub file: Option<PathBuf>,
    /// The file it should come from (`calib/galvo.toml`).
    pub expected: PathBuf,
    /// When it was made, RFC 3339, if the file says.
    pub created: Option<String>,
    /// Its age at loading, seconds, if `created` parses.
    pub age_s: Option<u64>,
    /// Its quality in words ("RMS 0.13 px over 24 views").
    pub quality: String,
    /// Why the calibration file itself was not used (corrupt, wrong schema).
    pub problem: Option<String>,
    /// SHA-256 of the file's bytes as read (for the weld journal).
    pub sha256: Option<String>,
}

impl Provenance {
    /// One line for a status bar or `ylgs info`.
    pub fn line(&self) -> String {
        let source = match &self.file {
            Some(p) => p.display().to_string(),
            None => "nominal (station file, not calibrated)".into(),
        };
        let age = self
            .age_s
            .map(|s| format!(", {} old", human_age(s)))
            .unwrap_or_default();
        let problem = self
            .problem
            .as_ref()
            .map(|p| format!(" — {p}"))
            .unwrap_or_default();
        let quality = if self.quality.is_empty() {
            String::new()
        } else {
            format!(", {}", self.quality)
        };
        format!("{:<6} {source}{age}{quality}{problem}", self.name)
    }
}

fn human_age(s: u64) -> String {
    match s {
        0..120 => format!("{s} s"),
        120..7200 => format!("{} min", s / 60),
        7200..172_800 => format!("{} h", s / 3600),
        _ => format!("{} days", s / 86_400),
    }
}

/// Every calibration the engine uses.
#[derive(Debug, Clone, PartialEq)]
pub struct CalibrationSet {
    /// The camera intrinsics and distortion.
    pub camera: CameraModel,
    /// The camera intrinsics' covariance (fx fy cx cy k1 k2 p1 p2 k3, row
    /// by row) when the calibration file has it; `None` for nominal values
    /// and older files.
    pub camera_covariance: Option<[[f64; 9]; 9]>,
    /// The rangefinder correction.
    pub range: RangeCalibration,
    /// The galvo model (mount `cam_from_galvo`, geometry, code maps).
    pub galvo: GalvoModel,
    /// The galvo fit's parameter covariance (see
    /// [`crate::calibration::galvo::perturbed`]) when its file has it.
    pub galvo_covariance: Option<Vec<[f64; crate::calibration::galvo::N_PARAMS]>>,
    /// The torch tip in the torch frame, mm.
    pub tip_in_torch: Point3<f64>,
    /// What the tool calibration measured of its own uncertainty and of the
    /// sticker detector (all `None` before a tool calibration).
    pub tool_uncertainty: ToolUncertainty,
    /// The fiducial layout in the torch frame, once the tool is calibrated.
    pub fiducials_in_torch: Option<Vec<Point3<f64>>>,
    /// The ArUco tags as the tool calibration measured them (empty: the
    /// drawing's tags are used).
    pub tags_in_torch: Vec<super::tool::ToolTag>,
    /// How much longer a sticker reads than bare metal, mm, and its σ
    /// (the tool calibration's; `None`: not measured, taken as 0).
    pub sticker_range_bias_mm: Option<[f64; 2]>,
    /// σ of the plate's depth along its normal, mm: the plane fit's RMS
    /// over the square root of its ranged points (`None`: uncalibrated).
    pub plate_depth_std_mm: Option<f64>,
    /// The plate's pose: plate (layout) frame to camera frame, mm.
    pub cam_from_plate: Isometry3<f64>,
    /// The plate pose's stated σ: rotation about the plate's own axes
    /// (degrees), translation (camera frame, mm); `None`: uncalibrated, or
    /// a file that states none.
    pub plate_pose_std: Option<([f64; 3], [f64; 3])>,
    /// Where each calibration came from, one per name.
    pub provenance: Vec<Provenance>,
}

/// The tool calibration's uncertainty and the detector precision it measured.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct ToolUncertainty {
    /// σ of each coordinate of the tip in the torch frame, mm.
    pub tip_std_mm: Option<[f64; 3]>,
    /// σ of each coordinate of each fiducial of the layout, mm.
    pub fiducials_std_mm: Option<f64>,
    /// Frame-to-frame scatter of one sticker centroid coordinate, px.
    pub sticker_sigma_px: Option<f64>,
}

/// A file read, the `.bak` used in its place, or neither.
struct Loaded<T> {
    value: Option<(T, PathBuf)>,
    problem: Option<String>,
}

fn load_one<T>(path: &Path, read: impl Fn(&Path) -> Result<T, CalibFileError>) -> Loaded<T> {
    if !path.exists() {
        return Loaded {
            value: None,
            problem: None,
        };
    }
    match read(path) {
        Ok(v) => Loaded {
            value: Some((v, path.to_owned())),
            problem: None,
        },
        Err(e) => {
            let bak = PathBuf::from(format!("{}.bak", path.display()));
            match bak.exists().then(|| read(&bak)) {
                Some(Ok(v)) => Loaded {
                    value: Some((v, bak)),
                    problem: Some(format!(
                        "{e}; using the previous calibration",
                        e = crate::util::Chain(&e)
                    )),
                },
                _ => Loaded {
                    value: None,
                    problem: Some(format!(
                        "{e}; using nominal values",
                        e = crate::util::Chain(&e)
                    )),
                },
            }
        }
    }
}

/// Reads a camera file and checks it was made at the station camera's
/// resolution.
fn read_station_camera(
    p: &Path,
    config: &StationConfig,
) -> Result<files::CameraFile, CalibFileError> {
    let f = files::read_camera_yaml(p)?;
    if (f.camera.width, f.camera.height) != (config.camera.width, config.camera.height) {
        return Err(CalibFileError::Field {
            path: p.display().to_string(),
            field: "image_width",
            message: format!(
                "calibrated at {}×{} but the station's camera is {}×{}",
                f.camera.width, f.camera.height, config.camera.width, config.camera.height
            ),
        });
    }
    Ok(f)
}

/// Reads a TOML calibration and checks its values, naming the field.
pub fn read_checked<T: serde::de::DeserializeOwned>(
    path: &Path,
    check: impl Fn(&T) -> Result<(), files::FieldProblem>,
) -> Result<T, CalibFileError> {
    let v: T = files::read_toml(path)?;
    check(&v).map_err(|p| CalibFileError::Field {
        path: path.display().to_string(),
        field: p.field,
        message: p.message,
    })?;
    Ok(v)
}

fn age(created: Option<&str>, file: Option<&Path>) -> Option<u64> {
    created
        .and_then(files::age_of)
        .or_else(|| {
            let m = std::fs::metadata(file?).ok()?.modified().ok()?;
            std::time::SystemTime::now().duration_since(m).ok()
        })
        .map(|d| d.as_secs())
}

impl CalibrationSet {
    /// Each calibration in force and the SHA-256 of its file, as the weld
    /// journal and the verification records name them.
    pub fn journal_hashes(&self) -> Vec<crate::layout::journal::CalibrationHash> {
        self.provenance
            .iter()
            .map(|p| crate::layout::journal::CalibrationHash {
                name: p.name.to_owned(),
                file: p.file.as_ref().map(|f| f.display().to_string()),
                sha256: p.sha256.clone(),
            })
            .collect()
    }

    /// The sticker range bias the engine subtracts from a sticker's range,
    /// mm: the tool calibration's, where it is significant (beyond 2σ of
    /// its own measurement); else 0 (its σ still counts, as a systematic
    /// direction).
    pub fn sticker_bias_in_force_mm(&self) -> f64 {
        super::tool::bias_in_force_mm(self.sticker_range_bias_mm)
    }

    /// The station file's nominal values, nothing calibrated.
    pub fn nominal(config: &StationConfig) -> Self {
        let range = RangeCalibration {
            schema_version: files::SCHEMA_VERSION,
            created: String::new(),
            k: config.rangefinder.k,
            b_mm: config.rangefinder.b_mm,
            rms_mm: 0.0,
            worst_mm: 0.0,
            pairs_used: 0,
            pairs_rejected: 0,
            k_std: None,
            b_std_mm: None,
            kb_correlation: None,
            shot_sigma_mm: Vec::new(),
            cyclic: None,
        };
        let provenance = ["camera", "range", "galvo", "tool", "plate"]
            .into_iter()
            .map(|name| Provenance {
                name,
                file: None,
                expected: PathBuf::from(file_name(name)),
                created: None,
                age_s: None,
                quality: String::new(),
                problem: None,
                sha256: None,
            })
            .collect();
        Self {
            camera: config.camera.model(),
            camera_covariance: None,
            range,
            galvo: config.galvo.model(),
            galvo_covariance: None,
            tip_in_torch: config.nozzle_offset(),
            tool_uncertainty: ToolUncertainty::default(),
            fiducials_in_torch: None,
            tags_in_torch: Vec::new(),
            sticker_range_bias_mm: None,
            plate_depth_std_mm: None,
            cam_from_plate: config.plate.cam_from_plate(),
            plate_pose_std: None,
            provenance,
        }
    }

    /// Loads what `dir` holds over the nominal values. Never fails: a
    /// missing file leaves the nominal value, a corrupt one its `.bak` (or
    /// the nominal value), and the reason is kept in `provenance`.
    pub fn load(dir: &Path, config: &StationConfig) -> Self {
        let mut set = Self::nominal(config);
        let mut prov = Vec::new();
        let mut record =
            |name, file: Option<PathBuf>, created: Option<String>, quality, problem| {
                let age_s = age(created.as_deref(), file.as_deref());
                let sha256 = file
                    .as_deref()
                    .and_then(|f| std::fs::read(f).ok())
                    .map(|b| crate::util::sha256_hex(&b));
                prov.push(Provenance {
                    name,
                    file,
                    expected: dir.join(file_name(name)),
                    created,
                    age_s,
                    quality,
                    problem,
                    sha256,
                });
            };

        let cam = load_one(&dir.join(CAMERA_FILE), |p| read_station_camera(p, config));
        let (file, created, quality) = match cam.value {
            Some((f, path)) => {
                set.camera = f.camera;
                set.camera_covariance = f.covariance;
                let mut q = f
                    .avg_reprojection_error
                    .map(|e| format!("RMS {e:.3} px"))
                    .unwrap_or_default();
                if let Some(s) = &f.std {
                    q.push_str(&format!(", fx ± {:.2} px", s.fx));
                }
                (Some(path), f.calibration_time, q)
            }
            None => (None, None, String::new()),
        };
        record("camera", file, created, quality, cam.problem);

        let range = load_one(&dir.join(RANGE_FILE), |p| {
            read_checked(p, RangeCalibration::validate)
        });
        let (file, created, quality) = match range.value {
            Some((r, path)) => {
                set.range = r.clone();
                let q = format!("RMS {:.2} mm over {} pairs", r.rms_mm, r.pairs_used);
                (Some(path), Some(r.created), q)
            }
            None => (None, None, String::new()),
        };
        record("range", file, created, quality, range.problem);

        let galvo = load_one(&dir.join(GALVO_FILE), |p| {
            read_checked(p, GalvoCalibration::validate)
        });
        let (file, created, quality) = match galvo.value {
            Some((g, path)) => {
                set.galvo = g.model();
                set.galvo_covariance.clone_from(&g.parameter_covariance);
                let q = format!(
                    "RMS {:.3} px / {:.3} mm over {} points",
                    g.rms_px, g.rms_mm, g.samples
                );
                (Some(path), Some(g.created), q)
            }
            None => (None, None, String::new()),
        };
        record("galvo", file, created, quality, galvo.problem);

        let tool = load_one(&dir.join(TOOL_FILE), |p| {
            read_checked(p, ToolCalibration::validate)
        });
        let (file, created, quality) = match tool.value {
            Some((t, path)) => {
                set.tip_in_torch = t.tip_in_torch();
                set.fiducials_in_torch = Some(t.fiducials_in_torch());
                set.tags_in_torch.clone_from(&t.tags);
                set.sticker_range_bias_mm = t.sticker_range_bias_mm;
                set.tool_uncertainty = ToolUncertainty {
                    tip_std_mm: t.tip_std_mm,
                    fiducials_std_mm: t.fiducials_std_mm,
                    sticker_sigma_px: t.sticker_sigma_px,
                };
                let q = format!(
                    "{} method, {} poses, RMS {:.2} mm",
                    t.method, t.poses, t.rms_mm
                );
                (Some(path), Some(t.created), q)
            }
            None => (None, None, String::new()),
        };
        record("tool", file, created, quality, tool.problem);

        let plate = load_one(&dir.join(PLATE_FILE), |p| {
            read_checked(p, PlateCalibration::validate)
        });
        let (file, created, quality) = match plate.value {
            Some((c, path)) => {
                set.cam_from_plate = c.cam_from_plate();
                set.plate_depth_std_mm =
                    Some(c.plane_rms_mm / (c.points_ranged.max(1) as f64).sqrt());
                set.plate_pose_std = c.rotation_std_deg.zip(c.translation_std_mm);
                let q = format!(
                    "{} holes, RMS {:.3} px, plane {:.2} mm",
                    c.holes_matched, c.rms_px, c.plane_rms_mm
                );
                (Some(path), Some(c.created), q)
            }
            None => (None, None, String::new()),
        };
        record("plate", file, created, quality, plate.problem);

        set.provenance = prov;
        set
    }

    /// One line per calibration.
    pub fn lines(&self) -> Vec<String> {
        self.provenance.iter().map(Provenance::line).collect()
    }

    /// What is calibrated, what runs on a previous file, and what runs on
    /// nominal values, with the file and the reason.
    pub fn status(&self) -> CalibrationStatus {
        let mut st = CalibrationStatus {
            lines: self.lines(),
            uncalibrated: Vec::new(),
        };
        for p in &self.provenance {
            let fallback = match &p.file {
                None => Fallback::Nominal,
                Some(f) if f != &p.expected => Fallback::Backup(f.clone()),
                Some(_) => continue,
            };
            st.uncalibrated.push(CalibrationGap {
                name: p.name,
                file: p.expected.clone(),
                reason: p
                    .problem
                    .clone()
                    .unwrap_or_else(|| format!("no {}; nominal values", p.expected.display())),
                fallback,
            });
        }
        st
    }
}

/// The file a calibration is saved in.
pub fn file_name(name: &str) -> &'static str {
    match name {
        "camera" => CAMERA_FILE,
        "range" => RANGE_FILE,
        "galvo" => GALVO_FILE,
        "tool" => TOOL_FILE,
        _ => PLATE_FILE,
    }
}

/// A calibration not in force from its own file.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct CalibrationGap {
    /// camera, range, galvo, tool or plate.
    pub name: &'static str,
    /// The file it should come from.
    pub file: PathBuf,
    /// Why it does not (missing, or what is wrong with it).
    pub reason: String,
    /// What is used instead.
    pub fallback: Fallback,
}

/// What a calibration not in force from its own file is replaced by.
#[derive(Debug, Clone, PartialEq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Fallback {
    /// The station file's nominal values.
    Nominal,
    /// The previous calibration, kept as `.bak` when it was replaced.
    Backup(PathBuf),
}

/// The calibrations in force, as the snapshot and the banner show them.
#[derive(Debug, Clone, PartialEq, Default, Serialize)]
pub struct CalibrationStatus {
    /// One line per calibration (file, age, quality).
    pub lines: Vec<String>,
    /// Calibrations not in force from their own file (missing or corrupt:
    /// on nominal values or the previous `.bak`): the station is
    /// uncalibrated and its welds are unverified.
    pub uncalibrated: Vec<CalibrationGap>,
}

impl CalibrationStatus {
    /// True when any calibration is not in force from its own file.
    pub fn is_uncalibrated(&self) -> bool {
        !self.uncalibrated.is_empty()
    }
}
