//! The calibration report (`ylgs calibrate report`, and the wizard's Save):
//! for each calibration of a calibration folder (camera, range, galvo,
//! plate, tool) its numbers with their standard deviations where the file
//! holds them, or "not calibrated"; the camera's per-view errors, its
//! coverage map and projection-uncertainty map as pictures, a residual
//! plot and what it changed against its `.bak`; the station file and every
//! calibration file with its SHA-256; the date. The same content is
//! [`CalibrationReport`] (serialized for `--json`) and its PDF ([`pdf()`]).
//! A file that does not read is an error naming the file.

use std::path::{Path, PathBuf};

use serde::Serialize;

use super::pdf::{self, Color, Document, Flow, Typeface};
use crate::calibration::camera::ViewReport;
use crate::calibration::change::{self, CameraChange};
use crate::calibration::files::{self, CalibFileError};
use crate::calibration::galvo::GalvoCalibration;
use crate::calibration::plate::PlateCalibration;
use crate::calibration::range::RangeCalibration;
use crate::calibration::set;
use crate::calibration::tool::ToolCalibration;
use crate::calibration::uncertainty::{self, IntrinsicsCovariance, UncertaintyMap};
use crate::util::FileIdentity;

/// The calibrations of a folder, in the report's order.
pub const NAMES: [&str; 5] = ["camera", "range", "galvo", "plate", "tool"];

/// The report could not be made or written.
#[derive(Debug, thiserror::Error)]
pub enum CalibrationReportError {
    /// A calibration file is malformed (the message names it).
    #[error(transparent)]
    File(#[from] CalibFileError),
    /// A file could not be read for its SHA-256.
    #[error("cannot read {}", .path.display())]
    Read {
        /// The file.
        path: std::path::PathBuf,
        /// What the OS said.
        source: std::io::Error,
    },
    /// The station's settings could not be written out for their SHA-256.
    #[error("cannot write out the station's settings")]
    Station(#[from] toml::ser::Error),
    /// The PDF could not be drawn.
    #[error(transparent)]
    Pdf(#[from] pdf::PdfError),
    /// The report file could not be written.
    #[error("cannot write the calibration report {}", .path.display())]
    Write {
        /// The report file.
        path: std::path::PathBuf,
        /// What the OS said.
        source: std::io::Error,
    },
}

/// The station the calibrations belong to: its name and its file.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct StationEntry {
    /// The station's name (from its file).
    pub name: String,
    /// The station file as given (or a description of the settings in
    /// force) and the SHA-256 of its bytes.
    pub file: FileIdentity,
}

impl StationEntry {
    /// The settings in force (no file at hand: the engine's): named by the
    /// station's name, with the SHA-256 of their TOML.
    pub fn of_config(
        config: &crate::config::StationConfig,
    ) -> Result<Self, CalibrationReportError> {
        let text = toml::to_string_pretty(config)?;
        Ok(Self {
            name: config.name.clone(),
            file: FileIdentity::of_bytes(
                format!("the settings in force of station {} (as TOML)", config.name),
                text.as_bytes(),
            ),
        })
    }
}

/// One number of a calibration.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Param {
    /// What it is ("fx", "translation x").
    pub name: String,
    /// Its value, in `unit`.
    pub value: f64,
    /// Its standard deviation, in `unit`, where the file holds it.
    pub std: Option<f64>,
    /// Its unit ("px", "mm", "" for a pure number).
    pub unit: &'static str,
}

impl Param {
    fn new(name: impl Into<String>, value: f64, std: Option<f64>, unit: &'static str) -> Self {
        Self {
            name: name.into(),
            value,
            std,
            unit,
        }
    }
}

/// Whether a calibration is in the folder.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum EntryStatus {
    /// Its file is there and reads.
    Calibrated,
    /// Its file is not there.
    NotCalibrated,
}

/// One calibration of the folder.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Entry {
    /// camera, range, galvo, plate or tool.
    pub name: &'static str,
    /// Its file (where it is or would be).
    pub file: String,
    /// Whether it is there.
    pub status: EntryStatus,
    /// SHA-256 of the file's bytes.
    pub sha256: Option<String>,
    /// When it was made, as the file says (RFC 3339).
    pub created: Option<String>,
    /// Its numbers, with their standard deviations where the file holds them.
    pub params: Vec<Param>,
}

/// What the camera file holds beyond its numbers.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct CameraDetail {
    /// The image width the camera was calibrated at, px.
    pub image_width: u32,
    /// The image height, px.
    pub image_height: u32,
    /// Every view, with its RMS reprojection error, px.
    pub views: Vec<ViewReport>,
    /// Board corners per coverage cell, row by row (`None`: the file
    /// predates the coverage grid).
    pub coverage_grid: Option<Vec<Vec<usize>>>,
    /// The projection-uncertainty map, 1σ px (`None`: the file holds no
    /// covariance).
    pub uncertainty: Option<UncertaintyMap>,
    /// What this calibration changed against the one it replaced (its
    /// `.bak`, when there is one of the same image size).
    pub change_from_previous: Option<CameraChange>,
}

/// The calibration report of one folder.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct CalibrationReport {
    /// When it was made, RFC 3339 UTC.
    pub generated: String,
    /// The ylgs version that made it.
    pub ylgs_version: String,
    /// The calibration folder.
    pub calib_dir: String,
    /// The station.
    pub station: StationEntry,
    /// Each calibration in [`NAMES`] order.
    pub calibrations: Vec<Entry>,
    /// The camera's views and maps, when the camera is calibrated.
    pub camera: Option<CameraDetail>,
}

/// The SHA-256 of a file.
fn sha256_of(path: &Path) -> Result<String, CalibrationReportError> {
    FileIdentity::of_file(path)
        .map(|id| id.sha256)
        .map_err(|source| CalibrationReportError::Read {
            path: path.to_path_buf(),
            source,
        })
}

/// Reads the calibrations of `dir` into a report for `station`. A missing
/// file is "not calibrated"; a malformed one is an error naming it.
pub fn build(
    dir: &Path,
    station: StationEntry,
) -> Result<CalibrationReport, CalibrationReportError> {
    let mut calibrations = Vec::new();
    let mut camera = None;
    for name in NAMES {
        let path = dir.join(set::file_name(name));
        let mut entry = Entry {
            name,
            file: path.display().to_string(),
            status: EntryStatus::NotCalibrated,
            sha256: None,
            created: None,
            params: Vec::new(),
        };
        if path.exists() {
            let (created, params) = match name {
                "camera" => {
                    let (created, params, detail) = read_camera(&path)?;
                    camera = Some(detail);
                    (created, params)
                }
                "range" => range_params(&set::read_checked(&path, RangeCalibration::validate)?),
                "galvo" => galvo_params(&set::read_checked(&path, GalvoCalibration::validate)?),
                "plate" => plate_params(&set::read_checked(&path, PlateCalibration::validate)?),
                _ => tool_params(&set::read_checked(&path, ToolCalibration::validate)?),
            };
            entry.sha256 = Some(sha256_of(&path)?);
            entry.status = EntryStatus::Calibrated;
            entry.created = created;
            entry.params = params;
        }
        calibrations.push(entry);
    }
    Ok(CalibrationReport {
        generated: files::now_rfc3339(),
        ylgs_version: env!("CARGO_PKG_VERSION").to_owned(),
        calib_dir: dir.display().to_string(),
        station,
        calibrations,
        camera,
    })
}

/// When a calibration was made, and its numbers.
type Numbers = (Option<String>, Vec<Param>);

fn read_camera(path: &Path) -> Result<(Option<String>, Vec<Param>, CameraDetail), CalibFileError> {
    let f = files::read_camera_yaml(path)?;
    let c = &f.camera;
    let std = f.std.map(|s| s.to_array());
    let sd = |i: usize| std.map(|s| s[i]);
    let mut params = vec![
        Param::new("fx", c.fx, sd(0), "px"),
        Param::new("fy", c.fy, sd(1), "px"),
        Param::new("cx", c.cx, sd(2), "px"),
        Param::new("cy", c.cy, sd(3), "px"),
    ];
    for (i, name) in ["k1", "k2", "p1", "p2", "k3"].into_iter().enumerate() {
        params.push(Param::new(name, c.dist[i], sd(4 + i), ""));
    }
    if let Some(e) = f.avg_reprojection_error {
        params.push(Param::new("RMS reprojection error", e, None, "px"));
    }
    let used = f.per_view.iter().filter(|v| v.used).count();
    params.push(Param::new("views used", used as f64, None, ""));
    params.push(Param::new(
        "views in all",
        f.per_view.len() as f64,
        None,
        "",
    ));
    let uncertainty = f.covariance.map(|rows| {
        let cov = IntrinsicsCovariance::from_fn(|r, col| rows[r][col]);
        uncertainty::uncertainty_map(c, &cov)
    });
    if let Some(u) = &uncertainty {
        params.push(Param::new(
            "uncertainty at the centre",
            u.centre_px,
            None,
            "px",
        ));
        params.push(Param::new(
            "uncertainty, worst cell",
            u.worst_px,
            None,
            "px",
        ));
    }
    let bak = PathBuf::from(format!("{}.bak", path.display()));
    let change_from_previous = files::read_camera_yaml(&bak)
        .ok()
        .filter(|old| (old.camera.width, old.camera.height) == (c.width, c.height))
        .map(|old| {
            change::camera_change(
                &old.camera,
                old.covariance.as_ref(),
                c,
                f.covariance.as_ref(),
            )
        });
    let detail = CameraDetail {
        change_from_previous,
        image_width: c.width,
        image_height: c.height,
        views: f.per_view.clone(),
        coverage_grid: f.coverage_grid.clone(),
        uncertainty,
    };
    Ok((f.calibration_time, params, detail))
}

fn range_params(r: &RangeCalibration) -> Numbers {
    let mut p = vec![
        Param::new("k", r.k, r.k_std, ""),
        Param::new("b", r.b_mm, r.b_std_mm, "mm"),
    ];
    if let Some(rho) = r.kb_correlation {
        p.push(Param::new("correlation of k and b", rho, None, ""));
    }
    if let Some(c) = &r.cyclic {
        let s = c.std_mm();
        p.push(Param::new("cyclic sine term", c.sin_mm, Some(s[0]), "mm"));
        p.push(Param::new("cyclic cosine term", c.cos_mm, Some(s[1]), "mm"));
        p.push(Param::new("cyclic period", c.period_mm, Some(s[2]), "mm"));
        p.push(Param::new("cyclic amplitude", c.amplitude_mm(), None, "mm"));
    }
    p.extend([
        Param::new("RMS", r.rms_mm, None, "mm"),
        Param::new("worst pair", r.worst_mm, None, "mm"),
        Param::new("pairs used", r.pairs_used as f64, None, ""),
        Param::new("pairs rejected", r.pairs_rejected as f64, None, ""),
    ]);
    (Some(r.created.clone()), p)
}

fn galvo_params(g: &GalvoCalibration) -> Numbers {
    // σ from the fit's covariance, in its parameter order (see
    // `GalvoCalibration::parameter_covariance`).
    let sd = |i: usize| {
        g.parameter_covariance
            .as_ref()
            .and_then(|c| c.get(i))
            .map(|row| row[i].max(0.0).sqrt())
    };
    let mut p = Vec::new();
    for (i, axis) in ["x", "y", "z"].into_iter().enumerate() {
        p.push(Param::new(
            format!("translation {axis}"),
            g.translation_mm[i],
            sd(3 + i),
            "mm",
        ));
    }
    for (i, axis) in ["roll (x)", "pitch (y)", "yaw (z)"].into_iter().enumerate() {
        let std = sd(i).map(f64::to_degrees);
        p.push(Param::new(
            format!("rotation {axis}"),
            g.rotation_deg[i],
            std,
            "deg",
        ));
    }
    p.extend([
        Param::new("mirror separation", g.mirror_separation_mm, sd(6), "mm"),
        Param::new("axis skew", g.axis_skew_rad, sd(7), "rad"),
        Param::new("x zero code", g.x_zero_code, sd(8), "code"),
        Param::new(
            "x gain",
            g.x_rad_per_code,
            sd(9).map(|s| s * g.x_rad_per_code),
            "rad/code",
        ),
        Param::new("y zero code", g.y_zero_code, None, "code"),
        Param::new(
            "y gain",
            g.y_rad_per_code,
            sd(10).map(|s| s * g.y_rad_per_code),
            "rad/code",
        ),
        Param::new("RMS", g.rms_px, None, "px"),
        Param::new("worst sample", g.worst_px, None, "px"),
        Param::new("RMS from the rays", g.rms_mm, None, "mm"),
        Param::new("samples", g.samples as f64, None, ""),
    ]);
    (Some(g.created.clone()), p)
}

fn plate_params(c: &PlateCalibration) -> Numbers {
    let mut p = Vec::new();
    for (i, axis) in ["x", "y", "z"].into_iter().enumerate() {
        p.push(Param::new(
            format!("translation {axis}"),
            c.translation_mm[i],
            c.translation_std_mm.map(|s| s[i]),
            "mm",
        ));
    }
    for (i, axis) in ["roll (x)", "pitch (y)", "yaw (z)"].into_iter().enumerate() {
        p.push(Param::new(
            format!("rotation {axis}"),
            c.rotation_deg[i],
            None,
            "deg",
        ));
    }
    // The plane's distance from the camera along its normal, and its σ
    // (the plane fit's RMS over the square root of its points).
    let pose = c.cam_from_plate();
    let normal = pose.rotation * nalgebra::Vector3::z();
    let depth = normal.dot(&pose.translation.vector).abs();
    let depth_std = c.plane_rms_mm / (c.points_ranged.max(1) as f64).sqrt();
    p.extend([
        Param::new(
            "plane distance along its normal",
            depth,
            Some(depth_std),
            "mm",
        ),
        Param::new("RMS of the holes", c.rms_px, None, "px"),
        Param::new("RMS of the plane", c.plane_rms_mm, None, "mm"),
        Param::new("holes matched", c.holes_matched as f64, None, ""),
        Param::new("points ranged", c.points_ranged as f64, None, ""),
    ]);
    // What the translation's σ is made of (root sum of squares over x, y, z).
    for part in &c.sigma_budget {
        let rss = part
            .translation_std_mm
            .iter()
            .map(|v| v * v)
            .sum::<f64>()
            .sqrt();
        p.push(Param::new(
            format!("translation σ from the {}", part.source.name()),
            rss,
            None,
            "mm",
        ));
    }
    (Some(c.created.clone()), p)
}

fn tool_params(t: &ToolCalibration) -> Numbers {
    let mut p = Vec::new();
    for (i, axis) in ["x", "y", "z"].into_iter().enumerate() {
        p.push(Param::new(
            format!("tip {axis}"),
            t.tip_in_torch_mm[i],
            t.tip_std_mm.map(|s| s[i]),
            "mm",
        ));
    }
    for (i, f) in t.fiducials_in_torch_mm.iter().enumerate() {
        for (k, axis) in ["x", "y", "z"].into_iter().enumerate() {
            p.push(Param::new(
                format!("fiducial {} {axis}", i + 1),
                f[k],
                t.fiducials_std_mm,
                "mm",
            ));
        }
    }
    if let Some([bias, std]) = t.sticker_range_bias_mm {
        p.push(Param::new("sticker range bias", bias, Some(std), "mm"));
    }
    if let Some(s) = t.sticker_sigma_px {
        p.push(Param::new("sticker centroid scatter", s, None, "px"));
    }
    p.extend([
        Param::new("RMS", t.rms_mm, None, "mm"),
        Param::new("RMS of the layout", t.layout_rms_mm, None, "mm"),
        Param::new("poses", t.poses as f64, None, ""),
        Param::new("ArUco tags measured", t.tags.len() as f64, None, ""),
    ]);
    (Some(format!("{} ({} method)", t.created, t.method)), p)
}

/// A number to about 7 significant digits (whole numbers as such).
pub fn number(v: f64) -> String {
    if !v.is_finite() {
        return "—".into();
    }
    if v == v.trunc() && v.abs() < 1e9 {
        return format!("{v:.0}");
    }
    let mag = v.abs().log10().floor();
    if !(-3.0..9.0).contains(&mag) {
        return format!("{v:.6e}");
    }
    let decimals = (6.0 - mag).clamp(0.0, 9.0) as usize;
    format!("{v:.decimals$}")
}

/// A standard deviation to two significant digits.
pub fn sigma(v: f64) -> String {
    if !v.is_finite() {
        return "—".into();
    }
    if v == 0.0 {
        return "0".into();
    }
    let mag = v.abs().log10().floor();
    if !(-3.0..9.0).contains(&mag) {
        return format!("{v:.1e}");
    }
    let decimals = (1.0 - mag).clamp(0.0, 9.0) as usize;
    format!("{v:.decimals$}")
}

/// The report's file name for a calibration made at `stamp` (RFC 3339):
/// `report-2026-12-25T08-30-00Z.pdf` (no colons, for every file system).
pub fn file_name_for(stamp: &str) -> String {
    let safe: String = stamp
        .chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() || c == '-' {
                c
            } else {
                '-'
            }
        })
        .collect();
    format!("report-{safe}.pdf")
}

/// Builds the report of `dir` and writes its PDF to `out`.
pub fn write_pdf(
    dir: &Path,
    station: StationEntry,
    out: &Path,
) -> Result<CalibrationReport, CalibrationReportError> {
    let report = build(dir, station)?;
    let bytes = pdf(&report)?;
    crate::util::write_atomic(out, &bytes).map_err(|source| CalibrationReportError::Write {
        path: out.to_path_buf(),
        source,
    })?;
    Ok(report)
}

/// Where the wizard's Save writes the report: next to the calibration
/// files, named by the time of the calibration.
pub fn path_in(dir: &Path, stamp: &str) -> PathBuf {
    dir.join(file_name_for(stamp))
}

const MARGIN: f32 = 40.0;
/// Used views and the maps' low end.
const BLUE: Color = Color(40, 90, 190);
/// Rejected views.
const ORANGE: Color = Color(235, 140, 20);
/// "not calibrated".
const RED: Color = Color(190, 0, 0);

/// The report as a PDF: identities and every calibration's numbers, then
/// the camera's maps, residual plot and views.
pub fn pdf(r: &CalibrationReport) -> Result<Vec<u8>, CalibrationReportError> {
    let mut doc = Document::new(pdf::A4, "Calibration report");
    let mut flow = Flow::new(&mut doc, MARGIN);
    header(&mut flow, r);
    let change = r.camera.as_ref().and_then(|c| c.change_from_previous);
    for e in &r.calibrations {
        section(&mut flow, e);
        if let (Some(change), "camera") = (&change, e.name) {
            flow.gap(4.0);
            let head = "change from the previous calibration (camera.yaml.bak):";
            flow.line(8.0, Typeface::Sans, head);
            for l in change.lines().iter().skip(1) {
                flow.line(7.5, Typeface::Mono, l);
            }
        }
    }
    if let Some(c) = &r.camera {
        flow.new_page();
        camera_pictures(&mut flow, c);
        views_table(&mut flow, c);
    }
    Ok(doc.finish()?)
}

fn header(flow: &mut Flow<'_>, r: &CalibrationReport) {
    flow.line(16.0, Typeface::Sans, "Calibration report");
    flow.gap(4.0);
    let mut lines = vec![
        format!("Generated    {} by ylgs {}", r.generated, r.ylgs_version),
        format!("Folder       {}", r.calib_dir),
        format!("Station      {}", r.station.name),
        format!("  file       {}", r.station.file.file),
        format!("  sha256     {}", r.station.file.sha256),
    ];
    for e in &r.calibrations {
        lines.push(format!("{:<12} {}", e.name, e.file));
        lines.push(match &e.sha256 {
            Some(s) => format!("  sha256     {s}"),
            None => "             not calibrated".into(),
        });
    }
    for l in &lines {
        flow.paragraph(7.5, Typeface::Mono, Color::BLACK, l, "             ");
    }
}

/// One calibration: its heading, when it was made, its numbers.
fn section(flow: &mut Flow<'_>, e: &Entry) {
    flow.gap(8.0);
    let title = format!("{}{}", e.name[..1].to_uppercase(), &e.name[1..]);
    flow.line(12.0, Typeface::Sans, &title);
    if e.status == EntryStatus::NotCalibrated {
        let text = format!("not calibrated (no {})", e.file);
        flow.paragraph(9.0, Typeface::Sans, RED, &text, "    ");
        return;
    }
    if let Some(c) = &e.created {
        flow.line(8.0, Typeface::Sans, &format!("made {c}"));
    }
    flow.line(
        7.5,
        Typeface::Mono,
        &format!("{:<28} {:>18}   {:<10} {}", "", "value", "σ", "unit"),
    );
    for p in &e.params {
        let std = p
            .std
            .map_or_else(String::new, |s| format!("± {}", sigma(s)));
        let row = format!(
            "{:<28} {:>18}   {:<10} {}",
            p.name,
            number(p.value),
            std,
            p.unit
        );
        flow.line(7.5, Typeface::Mono, &row);
    }
}

/// A colour of the blue–green–yellow ramp at `t` in 0–1.
pub fn ramp(t: f64) -> Color {
    const STOPS: [(f64, f64, f64); 4] = [
        (40.0, 90.0, 190.0),
        (30.0, 160.0, 160.0),
        (120.0, 200.0, 70.0),
        (250.0, 220.0, 40.0),
    ];
    let t = if t.is_finite() {
        t.clamp(0.0, 1.0)
    } else {
        0.0
    };
    let x = t * (STOPS.len() - 1) as f64;
    let i = (x.floor() as usize).min(STOPS.len() - 2);
    let f = x - i as f64;
    let (a, b) = (STOPS[i], STOPS[i + 1]);
    let mix = |p: f64, q: f64| (p + (q - p) * f).round().clamp(0.0, 255.0) as u8;
    Color(mix(a.0, b.0), mix(a.1, b.1), mix(a.2, b.2))
}

/// A grid of values drawn as filled cells in `(x, y, w, h)`: `None` cells
/// white, the rest on [`ramp`] from `lo` to `hi`.
fn grid_picture(
    page: &mut pdf::Page,
    cells: &[Vec<Option<f64>>],
    (lo, hi): (f64, f64),
    b: (f32, f32, f32, f32),
) {
    let rows = cells.len();
    let cols = cells.iter().map(Vec::len).max().unwrap_or(0);
    if rows == 0 || cols == 0 {
        return;
    }
    let (cw, ch) = (b.2 / cols as f32, b.3 / rows as f32);
    for (r, row) in cells.iter().enumerate() {
        for (c, v) in row.iter().enumerate() {
            let fill = match v {
                Some(v) if v.is_finite() => ramp((v - lo) / (hi - lo).max(1e-12)),
                Some(_) => Color::LIGHT,
                None => Color::WHITE,
            };
            let rect = (b.0 + c as f32 * cw, b.1 + r as f32 * ch, cw, ch);
            page.rect(rect, Some(fill), None);
        }
    }
    page.rect(b, None, Some((Color::GREY, 0.5)));
}

/// A colour bar under a picture, its ends labelled `(low, high)`.
fn color_bar(page: &mut pdf::Page, x: f32, y: f32, w: f32, (low, high): (&str, &str)) {
    const STEPS: usize = 24;
    let sw = w / STEPS as f32;
    for i in 0..STEPS {
        let t = (i as f64 + 0.5) / STEPS as f64;
        page.rect((x + i as f32 * sw, y, sw, 6.0), Some(ramp(t)), None);
    }
    page.text(x, y + 15.0, 7.0, Typeface::Sans, low);
    let rw = high.chars().count() as f32 * 7.0 * pdf::SANS_ADVANCE;
    page.text(x + w - rw, y + 15.0, 7.0, Typeface::Sans, high);
}

/// The coverage and the uncertainty maps side by side, then the residual plot.
fn camera_pictures(flow: &mut Flow<'_>, c: &CameraDetail) {
    flow.line(
        12.0,
        Typeface::Sans,
        "Camera: coverage and projection uncertainty",
    );
    let (page_w, _) = pdf::A4;
    let w = (page_w - 2.0 * MARGIN - 20.0) / 2.0;
    let aspect = f64::from(c.image_height) / f64::from(c.image_width.max(1));
    let h = (f64::from(w) * aspect) as f32;
    let (_, top) = flow.reserve(h + 48.0);
    let x0 = flow.margin();
    let x1 = x0 + w + 20.0;
    let page = flow.page();
    page.text(
        x0,
        top + 9.0,
        8.0,
        Typeface::Sans,
        "board corners per cell (white: none)",
    );
    page.text(
        x1,
        top + 9.0,
        8.0,
        Typeface::Sans,
        "predicted 1σ error of a point, px",
    );
    let b0 = (x0, top + 14.0, w, h);
    let b1 = (x1, top + 14.0, w, h);
    match &c.coverage_grid {
        Some(g) => {
            let max = g.iter().flatten().copied().max().unwrap_or(0) as f64;
            let cells: Vec<Vec<Option<f64>>> = g
                .iter()
                .map(|r| r.iter().map(|&n| (n > 0).then_some(n as f64)).collect())
                .collect();
            grid_picture(page, &cells, (0.0, max), b0);
            let high = format!("{max} corners");
            color_bar(page, x0, top + 20.0 + h, w, ("0 corners", &high));
        }
        None => page.text(x0, top + 30.0, 8.0, Typeface::Sans, "not in this file"),
    }
    match &c.uncertainty {
        Some(u) => {
            let cells: Vec<Vec<Option<f64>>> = u
                .sigma_px
                .iter()
                .map(|r| r.iter().map(|&v| Some(v)).collect())
                .collect();
            // From the best cell to the worst, so that the shape shows.
            let best = u
                .sigma_px
                .iter()
                .flatten()
                .copied()
                .fold(f64::INFINITY, f64::min);
            let best = if best.is_finite() { best } else { 0.0 };
            grid_picture(page, &cells, (best, u.worst_px), b1);
            let (low, high) = (format!("{best:.3} px"), format!("{:.3} px", u.worst_px));
            color_bar(page, x1, top + 20.0 + h, w, (&low, &high));
        }
        None => page.text(
            x1,
            top + 30.0,
            8.0,
            Typeface::Sans,
            "no covariance in this file",
        ),
    }
    flow.gap(6.0);
    residual_plot(flow, &c.views);
}

/// Each view's RMS reprojection error as a bar (blue: used, orange: not
/// used), with a scale on the left.
fn residual_plot(flow: &mut Flow<'_>, views: &[ViewReport]) {
    let errors: Vec<(f64, bool)> = views
        .iter()
        .filter_map(|v| v.error_px.map(|e| (e, v.used)))
        .collect();
    flow.line(12.0, Typeface::Sans, "Camera: residual of each view");
    if errors.is_empty() {
        flow.line(8.0, Typeface::Sans, "no views in this file");
        return;
    }
    let (page_w, _) = pdf::A4;
    let (plot_h, left) = (120.0f32, 36.0f32);
    flow.gap(6.0);
    let (_, top) = flow.reserve(plot_h + 34.0);
    let x0 = flow.margin() + left;
    let w = page_w - 2.0 * MARGIN - left;
    let max = errors.iter().map(|e| e.0).fold(0.0, f64::max).max(1e-6) * 1.1;
    let y_of = |v: f64| top + plot_h - (v / max) as f32 * plot_h;
    let page = flow.page();
    page.line(
        vec![(x0, top), (x0, top + plot_h), (x0 + w, top + plot_h)],
        Color::BLACK,
        0.6,
    );
    for k in 0..=4 {
        let v = max * f64::from(k) / 4.0;
        let y = y_of(v);
        page.line(vec![(x0 - 3.0, y), (x0, y)], Color::BLACK, 0.6);
        page.text(
            x0 - 34.0,
            y + 2.5,
            7.0,
            Typeface::Mono,
            &format!("{v:>5.3}"),
        );
    }
    let slot = w / errors.len() as f32;
    for (i, &(e, used)) in errors.iter().enumerate() {
        let y = y_of(e);
        let bar = (
            x0 + i as f32 * slot + slot * 0.15,
            y,
            slot * 0.7,
            top + plot_h - y,
        );
        page.rect(bar, Some(if used { BLUE } else { ORANGE }), None);
    }
    let caption = format!(
        "RMS reprojection error per view, px, views 1–{} in file order (blue: used, orange: not used)",
        errors.len()
    );
    page.text(x0, top + plot_h + 12.0, 7.0, Typeface::Sans, &caption);
}

/// Every view: its file, corners, error and whether it was used (and why not).
fn views_table(flow: &mut Flow<'_>, c: &CameraDetail) {
    flow.gap(8.0);
    flow.line(12.0, Typeface::Sans, "Camera: every view");
    let head = format!(
        "{:>4} {:>7} {:>9} {:<5} {}",
        "view", "corners", "error px", "used", "file, why not used"
    );
    flow.line(7.0, Typeface::Mono, &head);
    for (i, v) in c.views.iter().enumerate() {
        let err = v.error_px.map_or("—".to_owned(), |e| format!("{e:.4}"));
        let why = v
            .reason
            .as_deref()
            .map(|r| format!(" ({r})"))
            .unwrap_or_default();
        let row = format!(
            "{:>4} {:>7} {:>9} {:<5} {}{why}",
            i + 1,
            v.corners,
            err,
            if v.used { "yes" } else { "no" },
            v.file
        );
        let color = if v.used {
            Color::BLACK
        } else {
            Color(175, 105, 0)
        };
        flow.paragraph(
            7.0,
            Typeface::Mono,
            color,
            &row,
            "                            ",
        );
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn numbers_keep_their_digits_and_sigmas_two() {
        assert_eq!(number(1400.123456), "1400.123");
        assert_eq!(number(-0.123456789), "-0.1234568");
        assert_eq!(number(24.0), "24");
        assert_eq!(number(1.2e-5), "1.200000e-5");
        assert_eq!(sigma(0.51234), "0.51");
        assert_eq!(sigma(12.3), "12");
        assert_eq!(
            file_name_for("2026-12-25T08:30:00Z"),
            "report-2026-12-25T08-30-00Z.pdf"
        );
        assert_eq!(ramp(0.0), BLUE);
        assert_eq!(ramp(1.0), Color(250, 220, 40));
    }

    #[test]
    fn an_empty_folder_is_not_calibrated_and_still_a_pdf() {
        let dir = std::env::temp_dir().join(format!("ylgs-calrep-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let station = StationEntry {
            name: "sim".into(),
            file: FileIdentity::of_bytes("station.toml", b"x"),
        };
        let r = build(&dir, station).unwrap();
        assert!(
            r.calibrations
                .iter()
                .all(|e| e.status == EntryStatus::NotCalibrated)
        );
        assert_eq!(r.calibrations.len(), 5);
        assert!(r.camera.is_none());
        assert!(pdf(&r).unwrap().starts_with(b"%PDF-"));
        std::fs::write(dir.join("galvo.toml"), "schema_version = 1\ncreated = \"x").unwrap();
        let e = build(&dir, r.station.clone()).unwrap_err().to_string();
        assert!(e.contains("galvo.toml"), "{e}");
        std::fs::remove_dir_all(&dir).ok();
    }
}
