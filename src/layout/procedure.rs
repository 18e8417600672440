//! The weld procedure: limits on the torch's work angle, standoff and arc
//! time (and the tip's distance from the hole's centre) that every weld is
//! judged against, and what a weld measured over its arc.
//!
//! The file is `procedure.toml` in the calibration folder (`calib/`):
//!
//! ```toml
//! name = "WPS-17 tube-to-tubesheet"
//! # A procedure's "35° ± 15°" is min 20, max 50.
//! work_angle_deg = { min = 20.0, max = 50.0 }
//! standoff_mm = { min = 1.5, max = 5.0 }
//! arc_s = { min = 1.5, max = 3.0 }
//! hole_tolerance_mm = 2.0
//! ```
//!
//! Every limit is optional; a weld is judged on the quantities that have
//! one. The value judged is the mean over the arc (the extremes are kept in
//! the record): a weld procedure states the attitude held, and a single
//! frame at the strike or the stop says little about it.

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::geometry::attitude::WithSigma;

/// The file name of the weld procedure in the calibration folder.
pub const PROCEDURE_FILE: &str = "procedure.toml";

/// A quantity's limits; either end may be open.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Limits {
    /// The smallest value within the procedure.
    #[serde(default)]
    pub min: Option<f64>,
    /// The largest value within the procedure.
    #[serde(default)]
    pub max: Option<f64>,
}

/// A weld procedure (`procedure.toml`).
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Procedure {
    /// The procedure's name (a WPS number), for the records.
    #[serde(default)]
    pub name: Option<String>,
    /// The work angle (nozzle axis against the plate normal), degrees.
    #[serde(default)]
    pub work_angle_deg: Option<Limits>,
    /// The tip's height above the plate, mm.
    #[serde(default)]
    pub standoff_mm: Option<Limits>,
    /// The arc's burning time, seconds.
    #[serde(default)]
    pub arc_s: Option<Limits>,
    /// The largest distance of the tip from the hole's centre, mm.
    #[serde(default)]
    pub hole_tolerance_mm: Option<f64>,
    /// SHA-256 of the file's bytes (set when read from a file), for the
    /// records judged against it.
    #[serde(skip)]
    pub sha256: Option<String>,
}

/// A quantity over a weld's arc.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct OverArc {
    /// The mean over the arc's frames.
    pub mean: f64,
    /// The smallest frame's value.
    pub min: f64,
    /// The largest frame's value.
    pub max: f64,
    /// The mean's 1σ: the frames' stated σ, averaged (the systematic part
    /// of each frame's σ does not average down over the arc).
    pub sigma: f64,
}

impl OverArc {
    /// Of `(value, sigma)` samples; `None` when there are none.
    pub fn of(samples: &[WithSigma]) -> Option<Self> {
        if samples.is_empty() {
            return None;
        }
        let n = samples.len() as f64;
        Some(Self {
            mean: samples.iter().map(|s| s.value).sum::<f64>() / n,
            min: samples
                .iter()
                .map(|s| s.value)
                .fold(f64::INFINITY, f64::min),
            max: samples
                .iter()
                .map(|s| s.value)
                .fold(f64::NEG_INFINITY, f64::max),
            sigma: samples.iter().map(|s| s.sigma).sum::<f64>() / n,
        })
    }
}

/// What the station measured of one weld's torch over its arc.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct WeldAttitude {
    /// The work angle, degrees.
    pub work_angle_deg: OverArc,
    /// The standoff, mm.
    pub standoff_mm: OverArc,
    /// The arc's burning time, s, with its σ (each edge is known to a frame).
    pub arc_s: WithSigma,
    /// The lean's mean azimuth in the layout's axes, degrees, when the torch
    /// leaned, with its σ.
    pub lean_azimuth_deg: Option<WithSigma>,
    /// The tip's speed along the plate while the arc burned, mm/s, with its σ.
    pub travel_speed_mm_s: Option<WithSigma>,
    /// The travel angle, degrees (push positive), when the tip travelled,
    /// with its σ.
    pub travel_angle_deg: Option<WithSigma>,
    /// Frames the quantities are over.
    pub frames: usize,
}

/// A weld's torch data and its verdict, as its journal record carries them
/// (each absent from records written before they existed, and from welds
/// with no attitude measured).
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct WeldQuality {
    /// The work angle over the arc, degrees.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub work_angle_deg: Option<OverArc>,
    /// The standoff over the arc, mm.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub standoff_mm: Option<OverArc>,
    /// The arc's burning time, s.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub arc_s: Option<WithSigma>,
    /// The lean's mean azimuth in the layout's axes, degrees.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub lean_azimuth_deg: Option<WithSigma>,
    /// The tip's speed along the plate while the arc burned, mm/s.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub travel_speed_mm_s: Option<WithSigma>,
    /// The travel angle, degrees (push positive), when the tip travelled.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub travel_angle_deg: Option<WithSigma>,
    /// Whether the weld was within the weld procedure (absent: no procedure
    /// in force, or nothing measured to judge).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub within_procedure: Option<bool>,
    /// Each quantity outside the procedure.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub outside_procedure: Vec<Departure>,
    /// The procedure judged against, by name.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub procedure: Option<String>,
    /// SHA-256 of the procedure file judged against: an edited file shows.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub procedure_sha256: Option<String>,
}

impl WeldQuality {
    /// A weld judged against `procedure` (none: not judged) on what was
    /// measured of it: its attitude over the arc, else only the arc's time
    /// (no estimate had a tip) and the tip's distance from the hole.
    pub fn judged(
        attitude: Option<&WeldAttitude>,
        arc_s: Option<WithSigma>,
        procedure: Option<&Procedure>,
        distance_mm: Option<f64>,
    ) -> Self {
        let arc_s = attitude.map(|a| a.arc_s).or(arc_s);
        let outside = procedure.map(|p| {
            p.judge_values(
                attitude.map(|a| a.work_angle_deg.mean),
                attitude.map(|a| a.standoff_mm.mean),
                arc_s.map(|a| a.value),
                distance_mm,
            )
        });
        Self {
            work_angle_deg: attitude.map(|a| a.work_angle_deg),
            standoff_mm: attitude.map(|a| a.standoff_mm),
            arc_s,
            lean_azimuth_deg: attitude.and_then(|a| a.lean_azimuth_deg),
            travel_speed_mm_s: attitude.and_then(|a| a.travel_speed_mm_s),
            travel_angle_deg: attitude.and_then(|a| a.travel_angle_deg),
            within_procedure: outside.as_ref().map(Vec::is_empty),
            outside_procedure: outside.unwrap_or_default(),
            procedure: procedure.map(|p| p.name.clone().unwrap_or_else(|| PROCEDURE_FILE.into())),
            procedure_sha256: procedure.and_then(|p| p.sha256.clone()),
        }
    }
}

/// One quantity outside the procedure.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Departure {
    /// The quantity: `work_angle_deg`, `standoff_mm`, `arc_s` or `distance_mm`.
    pub quantity: String,
    /// Its value (the mean over the arc).
    pub value: f64,
    /// The limit it passed.
    pub limit: f64,
    /// By how much, in the quantity's unit (positive).
    pub by: f64,
}

impl std::fmt::Display for Departure {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let side = if self.value > self.limit {
            "above"
        } else {
            "below"
        };
        write!(
            f,
            "{} {:.1} is {:.1} {side} {:.1}",
            self.quantity, self.value, self.by, self.limit
        )
    }
}

/// Why the weld procedure cannot be used.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ProcedureError {
    /// The file could not be read.
    #[error("cannot read the weld procedure {path}: {reason}")]
    Read {
        /// The file.
        path: PathBuf,
        /// The operating system's reason.
        reason: String,
    },
    /// The file is not a procedure.
    #[error("the weld procedure {path}, line {line}: {reason}")]
    Invalid {
        /// The file.
        path: PathBuf,
        /// The line (from 1).
        line: usize,
        /// What was expected.
        reason: String,
    },
}

impl Procedure {
    /// The procedure in `calib_dir`, `None` when there is no file.
    pub fn load_from(calib_dir: &Path) -> Result<Option<Self>, ProcedureError> {
        let path = calib_dir.join(PROCEDURE_FILE);
        match std::fs::read_to_string(&path) {
            Ok(text) => {
                let mut p = Self::parse(&text, &path)?;
                p.sha256 = Some(crate::util::sha256_hex(text.as_bytes()));
                Ok(Some(p))
            }
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(None),
            Err(e) => Err(ProcedureError::Read {
                path,
                reason: crate::util::chain(&e),
            }),
        }
    }

    /// Parses a procedure's text (`path` names it in errors).
    pub fn parse(text: &str, path: &Path) -> Result<Self, ProcedureError> {
        let invalid = |line: usize, reason: String| ProcedureError::Invalid {
            path: path.to_path_buf(),
            line,
            reason,
        };
        let p: Procedure = toml::from_str(text).map_err(|e| {
            let line = e.span().map_or(1, |s| {
                text[..s.start.min(text.len())].matches('\n').count() + 1
            });
            invalid(line, e.message().to_owned())
        })?;
        let line_of = |key: &str| {
            text.lines()
                .position(|l| l.trim_start().starts_with(key))
                .map_or(1, |i| i + 1)
        };
        for (key, limits) in [
            ("work_angle_deg", p.work_angle_deg),
            ("standoff_mm", p.standoff_mm),
            ("arc_s", p.arc_s),
        ] {
            let finite = limits.is_none_or(|l| {
                l.min.is_none_or(f64::is_finite) && l.max.is_none_or(f64::is_finite)
            });
            if !finite {
                return Err(invalid(
                    line_of(key),
                    format!("{key}: expected finite numbers for min and max"),
                ));
            }
            if let Some(Limits {
                min: Some(lo),
                max: Some(hi),
            }) = limits
                && lo > hi
            {
                return Err(invalid(
                    line_of(key),
                    format!("{key}: min {lo} is above max {hi}; expected min ≤ max"),
                ));
            }
        }
        if p.hole_tolerance_mm.is_some_and(|t| t.is_nan() || t <= 0.0) {
            return Err(invalid(
                line_of("hole_tolerance_mm"),
                "hole_tolerance_mm: expected a distance above 0 mm".into(),
            ));
        }
        Ok(p)
    }

    /// Each quantity of `w` (and the tip's distance from its hole's centre,
    /// when known) outside its limits; empty when the weld is within the
    /// procedure.
    pub fn judge(&self, w: &WeldAttitude, distance_mm: Option<f64>) -> Vec<Departure> {
        self.judge_values(
            Some(w.work_angle_deg.mean),
            Some(w.standoff_mm.mean),
            Some(w.arc_s.value),
            distance_mm,
        )
    }

    /// [`Self::judge`] on the values measured (a quantity not measured is
    /// not judged).
    pub fn judge_values(
        &self,
        work_angle_deg: Option<f64>,
        standoff_mm: Option<f64>,
        arc_s: Option<f64>,
        distance_mm: Option<f64>,
    ) -> Vec<Departure> {
        let mut out = Vec::new();
        let checks = [
            ("work_angle_deg", self.work_angle_deg, work_angle_deg),
            ("standoff_mm", self.standoff_mm, standoff_mm),
            ("arc_s", self.arc_s, arc_s),
        ];
        for (quantity, limits, value) in checks {
            let (Some(l), Some(value)) = (limits, value) else {
                continue;
            };
            let limit = match (l.min, l.max) {
                (Some(lo), _) if value < lo => lo,
                (_, Some(hi)) if value > hi => hi,
                _ => continue,
            };
            out.push(Departure {
                quantity: quantity.into(),
                value,
                limit,
                by: (value - limit).abs(),
            });
        }
        if let (Some(tol), Some(d)) = (self.hole_tolerance_mm, distance_mm)
            && d > tol
        {
            out.push(Departure {
                quantity: "distance_mm".into(),
                value: d,
                limit: tol,
                by: d - tol,
            });
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn weld(work_deg: f64, standoff_mm: f64, arc_s: f64) -> WeldAttitude {
        let over = |v: f64| OverArc {
            mean: v,
            min: v - 1.0,
            max: v + 1.0,
            sigma: 0.3,
        };
        WeldAttitude {
            work_angle_deg: over(work_deg),
            standoff_mm: over(standoff_mm),
            arc_s: WithSigma {
                value: arc_s,
                sigma: 0.01,
            },
            lean_azimuth_deg: None,
            travel_speed_mm_s: None,
            travel_angle_deg: None,
            frames: 60,
        }
    }

    const TEXT: &str = "name = \"WPS-17\"\nwork_angle_deg = { min = 20.0, max = 50.0 }\n\
                        standoff_mm = { max = 5.0 }\narc_s = { min = 1.5 }\nhole_tolerance_mm = 2.0\n";

    #[test]
    fn a_weld_inside_every_limit_is_within_and_each_departure_is_named() {
        let p = Procedure::parse(TEXT, Path::new("procedure.toml")).unwrap();
        assert!(p.judge(&weld(35.0, 3.0, 2.0), Some(0.5)).is_empty());
        let out = p.judge(&weld(60.0, 6.5, 1.0), Some(2.5));
        let names: Vec<&str> = out.iter().map(|d| d.quantity.as_str()).collect();
        assert_eq!(
            names,
            ["work_angle_deg", "standoff_mm", "arc_s", "distance_mm"]
        );
        assert!((out[0].by - 10.0).abs() < 1e-12 && out[0].limit == 50.0);
        assert!((out[2].by - 0.5).abs() < 1e-12 && out[2].limit == 1.5);
        assert_eq!(out[0].to_string(), "work_angle_deg 60.0 is 10.0 above 50.0");
        // A quantity without limits is not judged.
        let none = Procedure::default();
        assert!(none.judge(&weld(89.0, 40.0, 0.1), Some(9.0)).is_empty());
    }

    #[test]
    fn a_weld_without_an_attitude_is_judged_on_its_arc_and_distance() {
        let p = Procedure::parse(TEXT, Path::new("procedure.toml")).unwrap();
        let arc = WithSigma {
            value: 1.0,
            sigma: 0.01,
        };
        let q = WeldQuality::judged(None, Some(arc), Some(&p), Some(2.5));
        assert_eq!(q.within_procedure, Some(false));
        let names: Vec<&str> = q
            .outside_procedure
            .iter()
            .map(|d| d.quantity.as_str())
            .collect();
        assert_eq!(names, ["arc_s", "distance_mm"]);
        assert_eq!((q.work_angle_deg, q.arc_s), (None, Some(arc)));
        // Nothing judged without a procedure.
        let free = WeldQuality::judged(None, Some(arc), None, Some(2.5));
        assert_eq!(free.within_procedure, None);
        assert!(free.outside_procedure.is_empty());
    }

    #[test]
    fn a_bad_file_names_its_line_and_what_was_expected() {
        let path = Path::new("calib/procedure.toml");
        let typo = "name = \"x\"\nwork_angle = { max = 15.0 }\n";
        let e = Procedure::parse(typo, path).unwrap_err().to_string();
        assert!(
            e.starts_with("the weld procedure calib/procedure.toml, line 2:"),
            "{e}"
        );
        assert!(e.contains("work_angle"), "{e}");
        let swapped = "standoff_mm = { min = 5.0, max = 1.0 }\n";
        let e = Procedure::parse(swapped, path).unwrap_err().to_string();
        assert!(
            e.contains("line 1") && e.contains("expected min ≤ max"),
            "{e}"
        );
        let nan = "arc_s = { min = nan }\n";
        let e = Procedure::parse(nan, path).unwrap_err().to_string();
        assert!(e.contains("expected finite numbers"), "{e}");
        let wrong_type = "arc_s = { min = \"two\" }\n";
        let e = Procedure::parse(wrong_type, path).unwrap_err().to_string();
        assert!(e.contains("line 1"), "{e}");
    }

    #[test]
    fn a_missing_file_is_no_procedure() {
        let dir = std::env::temp_dir().join(format!("ylgs-proc-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        assert_eq!(Procedure::load_from(&dir).unwrap(), None);
        std::fs::write(dir.join(PROCEDURE_FILE), TEXT).unwrap();
        let p = Procedure::load_from(&dir).unwrap().unwrap();
        assert_eq!(p.sha256, Some(crate::util::sha256_hex(TEXT.as_bytes())));
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn over_arc_summarises_the_frames() {
        let s = [1.0, 3.0, 2.0].map(|v| WithSigma {
            value: v,
            sigma: 0.5,
        });
        let o = OverArc::of(&s).unwrap();
        assert_eq!((o.mean, o.min, o.max, o.sigma), (2.0, 1.0, 3.0, 0.5));
        assert!(OverArc::of(&[]).is_none());
    }
}
