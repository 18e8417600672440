//! `ylgs bench`'s stages of costs that grow with the work: a layout's
//! import (read, check, index) and a journal's replay (read, parse, hash
//! every line, count every hole) at several sizes, so that the time against
//! size can be plotted (`ylgs bench --plot`).

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::time::Duration;

use super::EvalError;
use super::timing::{StageTiming, time_stage};
use crate::layout::journal::{self, Entry, RecordContext, WeldFacts};
use crate::layout::{csv_io, generate, index};

/// Hole pitch of the generated layouts, mm (a tube sheet's 25 mm).
const PITCH_MM: f64 = 25.0;
/// Radius of the sheet that holds about 100 000 holes at [`PITCH_MM`]
/// (101 947), mm; other sizes scale it by the square root.
const RADIUS_100K_MM: f64 = 4200.0;
/// Layout sizes timed, holes (about: the sheet is a disc).
pub const LAYOUT_SIZES: [usize; 4] = [10_000, 100_000, 300_000, 1_000_000];
/// Journal sizes timed, weld records.
pub const JOURNAL_SIZES: [usize; 4] = [1_000, 10_000, 30_000, 100_000];

/// One point of a size curve.
#[derive(Debug, Clone, Copy, serde::Serialize)]
pub struct SizePoint {
    /// Holes or records.
    pub size: usize,
    /// Median time, ms.
    pub median_ms: f64,
}

/// The size curves: layout import and journal replay.
#[derive(Debug, Clone, Default, serde::Serialize)]
pub struct SizeCurves {
    /// Layout import (read + check + index) by holes.
    pub layout_import: Vec<SizePoint>,
    /// Journal replay (read + parse + hash + count) by weld records.
    pub journal_replay: Vec<SizePoint>,
    /// The hole map's UI frame (laid out and tessellated) by holes
    /// (measured by `cli/bench`, which sits above the UI).
    pub hole_map_frame: Vec<SizePoint>,
}

/// A temporary file removed when dropped.
struct TempFile(PathBuf);

impl Drop for TempFile {
    fn drop(&mut self) {
        // Best-effort cleanup of a temporary file.
        std::fs::remove_file(&self.0).ok();
    }
}

fn temp(name: &str) -> TempFile {
    TempFile(std::env::temp_dir().join(format!("ylgs-bench-{}-{name}", std::process::id())))
}

/// Runs for a stage of `size` items: fewer for the large ones (at least 3).
pub fn runs_for(runs: usize, size: usize) -> usize {
    (runs * 10_000 / size.max(1)).clamp(3, runs.max(3))
}

/// The stage's name for a size: `layout_import_100k_ms`, `…_1m_ms`.
pub fn stage_name(what: &str, size: usize) -> String {
    let n = if size >= 1_000_000 && size.is_multiple_of(1_000_000) {
        format!("{}m", size / 1_000_000)
    } else {
        format!("{}k", size / 1000)
    };
    format!("{what}_{n}_ms")
}

/// A triangular-pitch tube sheet of about `size` holes (a disc, so not
/// exactly), as every size stage draws it.
pub fn layout_of_size(size: usize) -> crate::layout::Layout {
    let radius = RADIUS_100K_MM * (size as f64 / 101_947.0).sqrt();
    generate::triangular_pitch(radius, PITCH_MM, 19.0)
}

/// `layout_import_<n>_ms` for every size of [`LAYOUT_SIZES`].
pub fn layout_import_stages(
    runs: usize,
    details: &mut BTreeMap<String, StageTiming>,
    curves: &mut SizeCurves,
) -> Result<(), EvalError> {
    for size in LAYOUT_SIZES {
        let layout = layout_of_size(size);
        let file = temp(&format!("layout-{size}.csv"));
        csv_io::write_layout(&file.0, &layout).map_err(|e| EvalError::Layout {
            path: file.0.clone(),
            reason: crate::util::chain(&e),
        })?;
        let mut err = None;
        let t = time_stage(1, runs_for(runs, size), || {
            match csv_io::read_layout(&file.0) {
                Ok((l, _)) => {
                    std::hint::black_box(index::HoleIndex::new(&l));
                }
                Err(e) => err = Some(crate::util::chain(&e)),
            }
        });
        if let Some(reason) = err {
            return Err(EvalError::Layout {
                path: file.0.clone(),
                reason,
            });
        }
        curves.layout_import.push(SizePoint {
            size: layout.holes.len(),
            median_ms: t.median,
        });
        details.insert(stage_name("layout_import", size), t);
    }
    Ok(())
}

/// A chained journal of `n` weld records over the holes of a 10 000-hole
/// sheet, as the station writes it (each line sealed and chained).
fn write_journal(path: &Path, n: usize) -> Result<(), EvalError> {
    use std::io::Write;
    let io = |e: std::io::Error| EvalError::Io {
        path: path.to_path_buf(),
        source: e,
    };
    let context = RecordContext {
        job: Some("bench".into()),
        operator: Some("bench".into()),
        ..RecordContext::default()
    };
    let mut out = std::io::BufWriter::new(std::fs::File::create(path).map_err(io)?);
    let mut prev: Option<String> = None;
    for k in 0..n {
        let record = context.weld_record(WeldFacts {
            hole_id: format!("{}", k % 10_000),
            station_time: Duration::from_millis(k as u64 * 2500),
            layout: None,
            station: "bench station".into(),
            calibrations: Vec::new(),
            tip_in_plate_mm: [k as f64 * 0.25, -12.5, 3.0],
            tip_in_cam_mm: [10.0, 20.0, 1200.0 + k as f64 * 1e-3],
            distance_mm: 0.4,
            sigma_mm: 0.6,
            scheme: crate::kinds::Scheme::Ylgs,
            unverified: false,
        });
        let header = journal::chain::Header {
            v: journal::JOURNAL_VERSION,
            id: format!("bench-{k}"),
            seq: k as u64 + 1,
            prev_sha256: prev.take(),
        };
        let line = journal::chain::encode_line(&header, &Entry::Weld(record)).map_err(|e| {
            EvalError::Layout {
                path: path.to_path_buf(),
                reason: format!("cannot encode a record: {e}", e = crate::util::Chain(&e)),
            }
        })?;
        prev = Some(crate::util::sha256_hex(line.as_bytes()));
        writeln!(out, "{line}").map_err(io)?;
    }
    out.flush().map_err(io)
}

/// `journal_replay_<n>_ms` for every size of [`JOURNAL_SIZES`]: what the
/// station does with its journal when it starts (read, parse every line,
/// hash it, count each hole's welds).
pub fn journal_replay_stages(
    runs: usize,
    details: &mut BTreeMap<String, StageTiming>,
    curves: &mut SizeCurves,
) -> Result<(), EvalError> {
    for size in JOURNAL_SIZES {
        let file = temp(&format!("journal-{size}.jsonl"));
        write_journal(&file.0, size)?;
        let mut found = 0;
        let mut err = None;
        let t = time_stage(1, runs_for(runs, size), || {
            match journal::Contents::read(&file.0) {
                Ok((c, _)) => found = c.records().len(),
                Err(e) => err = Some(e),
            }
        });
        if let Some(e) = err {
            return Err(EvalError::Layout {
                path: file.0.clone(),
                reason: crate::util::chain(&e),
            });
        }
        if found != size {
            return Err(EvalError::Layout {
                path: file.0.clone(),
                reason: format!("{size} records written, {found} read back"),
            });
        }
        curves.journal_replay.push(SizePoint {
            size,
            median_ms: t.median,
        });
        details.insert(stage_name("journal_replay", size), t);
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn stage_names_carry_the_size_and_the_unit() {
        assert_eq!(
            stage_name("layout_import", 100_000),
            "layout_import_100k_ms"
        );
        assert_eq!(
            stage_name("layout_import", 1_000_000),
            "layout_import_1m_ms"
        );
        assert_eq!(stage_name("journal_replay", 1_000), "journal_replay_1k_ms");
    }

    #[test]
    fn a_written_journal_verifies_and_reads_back_every_record() {
        let file = temp("test-journal.jsonl");
        write_journal(&file.0, 50).unwrap();
        let data = std::fs::read(&file.0).unwrap();
        let report = journal::chain::verify_bytes(&data);
        assert!(report.problems.is_empty(), "{report:?}");
        assert_eq!((report.lines, report.chained), (50, 50));
        let (c, _) = journal::Contents::read(&file.0).unwrap();
        assert_eq!(c.records().len(), 50);
        assert_eq!(c.weld_count("7"), 1);
    }
}
