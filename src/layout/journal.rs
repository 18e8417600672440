//! The weld journal: append-only JSON Lines, each record flushed and fsynced
//! before the weld counts as recorded, replayed at start. A torn last line
//! (power cut mid-write) is reported, kept aside in a `.torn` file and cut
//! off; every earlier record is kept. Version-2 records are hash-chained
//! ([`chain`]): each names the layout, station and calibrations it was made
//! with and carries the SHA-256 of the line before it. Version-1 lines (no
//! `v` field) are still read, as unchained records.

pub mod chain;

use crate::kinds::Scheme;
use std::collections::HashMap;
use std::fs::{File, OpenOptions};
use std::io::Write;
use std::path::{Path, PathBuf};
use std::time::{Duration, SystemTime};

use serde::{Deserialize, Serialize};

use super::Layout;
use crate::util::FileIdentity;

pub use chain::{ChainProblem, ChainReport, ChainStatus, verify_bytes};

/// The version of the records this build writes.
pub const JOURNAL_VERSION: u32 = 2;

/// One calibration in force when a record was made.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct CalibrationHash {
    /// camera, range, galvo, tool or plate.
    pub name: String,
    /// The file it was read from; `None` when the station file's nominal
    /// values were in force.
    pub file: Option<String>,
    /// SHA-256 of that file's bytes.
    pub sha256: Option<String>,
}

/// Where in a recording a weld is.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RecordingRef {
    /// The recording file.
    pub file: String,
    /// The weld's log time in it (the devices' clock), seconds.
    pub time_s: f64,
}

/// A weld's clip (`--weld-clips`): an MCAP recording of the seconds
/// around its arc start.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct ClipRef {
    /// The clip's file, as the station wrote it.
    pub file: String,
    /// SHA-256 of the clip's bytes.
    pub sha256: String,
}

/// One welded hole (a journal line of kind `weld`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct WeldRecord {
    /// The hole's id in the layout.
    pub hole_id: String,
    /// When the weld was recorded, ISO 8601 UTC (`2026-12-16T09:30:12.345Z`).
    pub time: String,
    /// The arc start on the station's (devices') clock, seconds.
    #[serde(default)]
    pub station_time_s: Option<f64>,
    #[serde(default)]
    /// The job.
    pub job: Option<String>,
    #[serde(default)]
    /// The operator.
    pub operator: Option<String>,
    /// The layout the hole was named in: file name and SHA-256 of its bytes.
    #[serde(default)]
    pub layout: Option<FileIdentity>,
    #[serde(default)]
    /// The station's name.
    pub station: Option<String>,
    /// Each calibration in force.
    #[serde(default)]
    pub calibrations: Vec<CalibrationHash>,
    /// The tip in the plate frame W, mm.
    #[serde(default)]
    pub tip_in_plate_mm: Option<[f64; 3]>,
    /// The tip in the camera frame, mm.
    pub tip_in_cam_mm: [f64; 3],
    /// Distance of the tip from the hole's centre in the plate plane, mm.
    #[serde(default)]
    pub distance_mm: Option<f64>,
    /// 1σ uncertainty of the tip, mm.
    pub sigma_mm: f64,
    /// The scheme that measured the tip (`ylgs`, `aruco`, …).
    pub scheme: Scheme,
    /// The station ran on a nominal or fallback calibration.
    #[serde(default)]
    pub unverified: bool,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    /// Where in a recording the weld is, if one was being made.
    pub recording: Option<RecordingRef>,
    /// The weld's clip, if clips were kept (records without one, as every
    /// record written before clips existed, read as `None`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub clip: Option<ClipRef>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    /// Free text.
    pub note: Option<String>,
    /// The torch over the arc and the weld procedure's verdict.
    #[serde(flatten)]
    pub quality: Box<super::procedure::WeldQuality>,
}

/// A version-1 line: `{"hole_id","time_unix_s","tip_mm","sigma_mm","scheme"}`.
#[derive(Debug, Clone, Deserialize)]
struct WeldRecordV1 {
    hole_id: String,
    time_unix_s: f64,
    tip_mm: [f64; 3],
    sigma_mm: f64,
    scheme: Scheme,
    #[serde(default)]
    note: Option<String>,
}

impl From<WeldRecordV1> for WeldRecord {
    fn from(r: WeldRecordV1) -> Self {
        let at = Duration::try_from_secs_f64(r.time_unix_s).unwrap_or_default();
        Self {
            hole_id: r.hole_id,
            time: iso8601(SystemTime::UNIX_EPOCH + at),
            station_time_s: None,
            job: None,
            operator: None,
            layout: None,
            station: None,
            calibrations: Vec::new(),
            tip_in_plate_mm: None,
            tip_in_cam_mm: r.tip_mm,
            distance_mm: None,
            sigma_mm: r.sigma_mm,
            scheme: r.scheme,
            unverified: false,
            recording: None,
            clip: None,
            note: r.note,
            quality: Default::default(),
        }
    }
}

/// The residual of one hole in a verification.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct HoleResidual {
    /// The hole measured.
    pub hole_id: String,
    /// Measured minus layout centre, plate plane, mm.
    pub residual_mm: f64,
}

/// A check of the station against the plate (a journal line of kind
/// `verification`): holes measured with the laser and compared with the layout.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct VerificationRecord {
    /// ISO 8601 UTC.
    pub time: String,
    #[serde(default)]
    /// The station that measured.
    pub station: Option<String>,
    #[serde(default)]
    /// Who ran the check.
    pub operator: Option<String>,
    #[serde(default)]
    /// The layout the holes belong to.
    pub layout: Option<FileIdentity>,
    #[serde(default)]
    /// Each calibration in force.
    pub calibrations: Vec<CalibrationHash>,
    /// Every residual within the tolerance.
    pub pass: bool,
    /// The tolerance the residuals were held to, mm.
    pub tolerance_mm: f64,
    #[serde(default)]
    /// RMS of the residuals, mm.
    pub rms_mm: Option<f64>,
    #[serde(default)]
    /// The largest residual, mm.
    pub worst_mm: Option<f64>,
    #[serde(default)]
    /// Each hole's residual.
    pub holes: Vec<HoleResidual>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    /// Free text.
    pub note: Option<String>,
}

/// What a journal line holds, by its `kind`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum Entry {
    /// A welded hole.
    Weld(WeldRecord),
    /// A check of the station against the plate.
    Verification(VerificationRecord),
    /// A kind this build does not know (written by a newer one): kept in the
    /// chain, ignored otherwise.
    #[serde(other)]
    Other,
}

/// What the station knows about the welds it is recording besides the
/// weld itself: who, what job, and the recording in progress. The engine
/// fills the rest (hole, tip, layout, station, calibrations in force and
/// whether they are trusted) at each arc start.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct RecordContext {
    /// The job, as the operator or PLC named it.
    pub job: Option<String>,
    /// The operator.
    pub operator: Option<String>,
    /// The recording being written, if any (its log time is the weld's
    /// station time).
    pub recording: Option<String>,
}

/// The facts of one weld the engine measured.
#[derive(Debug, Clone, PartialEq)]
pub struct WeldFacts {
    /// The hole named.
    pub hole_id: String,
    /// The arc start on the station's clock.
    pub station_time: Duration,
    /// The layout in force.
    pub layout: Option<FileIdentity>,
    /// The station's name.
    pub station: String,
    /// Each calibration in force.
    pub calibrations: Vec<CalibrationHash>,
    /// The tip in the plate frame W, mm.
    pub tip_in_plate_mm: [f64; 3],
    /// The tip in the camera frame, mm.
    pub tip_in_cam_mm: [f64; 3],
    /// Distance from the hole's centre in the plate plane, mm.
    pub distance_mm: f64,
    /// 1σ of the tip, mm.
    pub sigma_mm: f64,
    /// The scheme that measured the tip.
    pub scheme: Scheme,
    /// The station runs on a nominal or fallback calibration.
    pub unverified: bool,
}

impl RecordContext {
    /// The journal record of a weld, stamped now.
    pub fn weld_record(&self, w: WeldFacts) -> WeldRecord {
        let station_time_s = w.station_time.as_secs_f64();
        WeldRecord {
            hole_id: w.hole_id,
            time: iso8601(SystemTime::now()),
            station_time_s: Some(station_time_s),
            job: self.job.clone(),
            operator: self.operator.clone(),
            layout: w.layout,
            station: Some(w.station),
            calibrations: w.calibrations,
            tip_in_plate_mm: Some(w.tip_in_plate_mm),
            tip_in_cam_mm: w.tip_in_cam_mm,
            distance_mm: Some(w.distance_mm),
            sigma_mm: w.sigma_mm,
            scheme: w.scheme,
            unverified: w.unverified,
            recording: self.recording.as_ref().map(|file| RecordingRef {
                file: file.clone(),
                time_s: station_time_s,
            }),
            clip: None,
            note: None,
            quality: Default::default(),
        }
    }
}

/// An ISO 8601 UTC time as seconds since the Unix epoch.
pub fn unix_s(iso: &str) -> Option<f64> {
    humantime::parse_rfc3339(iso)
        .ok()?
        .duration_since(SystemTime::UNIX_EPOCH)
        .ok()
        .map(|d| d.as_secs_f64())
}

/// A time as ISO 8601 UTC with milliseconds.
pub fn iso8601(t: SystemTime) -> String {
    humantime::format_rfc3339_millis(t).to_string()
}

/// Journal I/O failed.
#[derive(Debug, thiserror::Error)]
pub enum JournalError {
    /// Reading or writing the file failed.
    #[error("weld journal {}", .path.display())]
    Io {
        /// The journal.
        path: PathBuf,
        /// What failed.
        source: std::io::Error,
    },
    /// A record could not be encoded as JSON.
    #[error("weld journal {}: cannot encode the record: {message}", .path.display())]
    Encode {
        /// The journal.
        path: PathBuf,
        /// Why.
        message: String,
    },
}

/// What replaying the journal found.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct ReplayReport {
    /// Weld records read.
    pub records: usize,
    /// A torn last line: its 1-based line number and where its bytes were kept.
    pub torn_tail: Option<(usize, PathBuf)>,
    /// Complete lines that are not records: (line, why). They stay in the file.
    pub corrupt_lines: Vec<(usize, String)>,
}

impl ReplayReport {
    /// One line per finding, for the event log.
    pub fn messages(&self, path: &Path) -> Vec<String> {
        let mut out = Vec::new();
        if let Some((line, saved)) = &self.torn_tail {
            out.push(format!(
                "{}: line {line} was cut off mid-write (power loss?); it was ignored and kept in {}",
                path.display(),
                saved.display()
            ));
        }
        for (line, why) in &self.corrupt_lines {
            out.push(format!(
                "{}: line {line} is not a weld record ({why}); it was skipped",
                path.display()
            ));
        }
        out
    }
}

/// The progress of a layout's welding.
#[derive(Debug, Clone, PartialEq)]
pub struct Progress {
    /// Holes welded at least once.
    pub welded: usize,
    /// Holes in the layout.
    pub total: usize,
    /// The newest weld record.
    pub last: Option<WeldRecord>,
    /// Index into the layout of the next hole in sequence not yet welded.
    pub next: Option<usize>,
}

/// A journal's records, read without changing the file.
#[derive(Debug, Clone, Default)]
pub struct Contents {
    welds: Vec<WeldRecord>,
    /// The 1-based line of each weld record.
    weld_lines: Vec<usize>,
    verifications: Vec<VerificationRecord>,
    counts: HashMap<String, usize>,
    /// Non-blank complete lines (the next record's `seq` is this + 1).
    lines: u64,
    /// Complete lines, blank ones included (the next record's line is this + 1).
    file_lines: usize,
    /// SHA-256 of the last non-blank complete line.
    last_sha256: Option<String>,
    /// Where the complete lines end (a torn tail starts here).
    complete_len: usize,
    report: ReplayReport,
}

impl Contents {
    /// Parses a journal's bytes (every complete line; a torn tail is only noted).
    pub fn parse(data: &[u8]) -> Self {
        let mut c = Self::default();
        let complete = data.iter().rposition(|&b| b == b'\n').map_or(0, |i| i + 1);
        c.complete_len = complete;
        c.file_lines = data[..complete].iter().filter(|&&b| b == b'\n').count();
        for (i, line) in data[..complete].split(|&b| b == b'\n').enumerate() {
            if line.iter().all(u8::is_ascii_whitespace) {
                continue;
            }
            c.lines += 1;
            c.last_sha256 = Some(crate::util::sha256_hex(line));
            match chain::parse_line(line) {
                Ok(chain::Parsed::V1(r)) => c.push_weld(r, i + 1),
                Ok(chain::Parsed::V2(_, Entry::Weld(r))) => c.push_weld(r, i + 1),
                Ok(chain::Parsed::V2(_, Entry::Verification(v))) => c.verifications.push(v),
                Ok(chain::Parsed::V2(_, Entry::Other)) => {}
                Err(why) => c
                    .report
                    .corrupt_lines
                    .push((i + 1, crate::util::chain(&why))),
            }
        }
        if complete < data.len() {
            let line = 1 + data[..complete].iter().filter(|&&b| b == b'\n').count();
            c.report.torn_tail = Some((line, PathBuf::new()));
        }
        c.report.records = c.welds.len();
        c
    }

    /// Reads a journal file without changing it.
    pub fn read(path: &Path) -> Result<(Self, Vec<u8>), JournalError> {
        let data = std::fs::read(path).map_err(|source| JournalError::Io {
            path: path.to_path_buf(),
            source,
        })?;
        Ok((Self::parse(&data), data))
    }

    fn push_weld(&mut self, r: WeldRecord, line: usize) {
        *self.counts.entry(r.hole_id.clone()).or_insert(0) += 1;
        self.welds.push(r);
        self.weld_lines.push(line);
    }

    /// The weld records, in order.
    pub fn records(&self) -> &[WeldRecord] {
        &self.welds
    }

    /// The verification records, in order.
    pub fn verifications(&self) -> &[VerificationRecord] {
        &self.verifications
    }

    /// What reading found (corrupt lines; a torn tail, with no saved copy).
    pub fn replay_report(&self) -> &ReplayReport {
        &self.report
    }

    /// How many times a hole was welded.
    pub fn weld_count(&self, hole_id: &str) -> usize {
        self.counts.get(hole_id).copied().unwrap_or(0)
    }

    /// The first weld record written against another layout than `layout`
    /// (its line and the layout it names). Version-1 records name none and
    /// are not counted.
    pub fn other_layout(&self, layout: &FileIdentity) -> Option<(usize, &FileIdentity)> {
        self.welds
            .iter()
            .zip(&self.weld_lines)
            .find_map(|(r, &line)| {
                r.layout
                    .as_ref()
                    .filter(|l| l.sha256 != layout.sha256)
                    .map(|l| (line, l))
            })
    }
}

/// What one append wrote: the record's id and line, for consumers that
/// publish or deduplicate records (MQTT), and the hole's earlier welds.
#[derive(Debug, Clone, PartialEq)]
pub struct Appended {
    /// The record id (a UUID, unique and never changed).
    pub id: String,
    /// The record's position in the journal (1-based).
    pub seq: u64,
    /// The line as written, without its newline (JSON).
    pub line: String,
    /// How many times the hole had been welded before (0 for a verification).
    pub welds_before: usize,
}

/// An open weld journal.
pub struct Journal {
    path: PathBuf,
    file: File,
    contents: Contents,
    /// The file's length as last read or written: a longer file holds
    /// lines another writer appended (`ylgs calibrate verify` beside a
    /// running station), read in before the next append.
    known_len: u64,
}

impl Journal {
    /// Opens (creating if needed) and replays a journal; a torn tail is
    /// moved into a `.torn-<time>` file and cut off.
    pub fn open(path: &Path) -> Result<(Self, ReplayReport), JournalError> {
        let io = |source| JournalError::Io {
            path: path.to_path_buf(),
            source,
        };
        let data = match std::fs::read(path) {
            Ok(d) => d,
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => Vec::new(),
            Err(e) => return Err(io(e)),
        };
        let mut contents = Contents::parse(&data);
        if let Some((line, _)) = contents.report.torn_tail.clone() {
            let complete = contents.complete_len;
            let saved = path.with_extension(format!(
                "torn-{}",
                SystemTime::now()
                    .duration_since(SystemTime::UNIX_EPOCH)
                    .map_or(0, |d| d.as_secs())
            ));
            std::fs::write(&saved, &data[complete..]).map_err(io)?;
            let f = OpenOptions::new().write(true).open(path).map_err(io)?;
            f.set_len(complete as u64).map_err(io)?;
            f.sync_all().map_err(io)?;
            contents.report.torn_tail = Some((line, saved));
        }
        let file = OpenOptions::new()
            .create(true)
            .append(true)
            .open(path)
            .map_err(io)?;
        let report = contents.report.clone();
        let known_len = contents.complete_len as u64;
        Ok((
            Self {
                path: path.to_path_buf(),
                file,
                contents,
                known_len,
            },
            report,
        ))
    }

    /// The journal's file.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Appends a weld record and returns once it is on disk (flushed and
    /// fsynced).
    pub fn append(&mut self, record: WeldRecord) -> Result<Appended, JournalError> {
        let hole = record.hole_id.clone();
        let before = self.contents.weld_count(&hole);
        let mut appended = self.write(&Entry::Weld(record.clone()))?;
        appended.welds_before = before;
        let line = self.contents.file_lines;
        self.contents.push_weld(record, line);
        Ok(appended)
    }

    /// Appends a verification record (fsynced).
    pub fn append_verification(
        &mut self,
        record: VerificationRecord,
    ) -> Result<Appended, JournalError> {
        let appended = self.write(&Entry::Verification(record.clone()))?;
        self.contents.verifications.push(record);
        Ok(appended)
    }

    /// Reads in the lines another writer appended since this journal last
    /// read or wrote; true when there were any. Under the file's lock, so
    /// a line being written is not read half.
    pub fn refresh(&mut self) -> Result<bool, JournalError> {
        let path = self.path.clone();
        let io = |source| JournalError::Io {
            path: path.clone(),
            source,
        };
        let len = self.file.metadata().map_err(io)?.len();
        if len == self.known_len {
            return Ok(false);
        }
        if let Err(e) = self.file.lock_shared() {
            return Err(io(e));
        }
        let read = self.reread();
        self.file.unlock().map_err(io)?;
        read.map(|_| true)
    }

    /// Parses the whole file again (the lock held).
    fn reread(&mut self) -> Result<(), JournalError> {
        let data = std::fs::read(&self.path).map_err(|source| JournalError::Io {
            path: self.path.clone(),
            source,
        })?;
        let contents = Contents::parse(&data);
        if contents.report.torn_tail.is_some() {
            return Err(JournalError::Io {
                path: self.path.clone(),
                source: std::io::Error::other(
                    "another writer left a partial last line; reopen the journal to set it aside",
                ),
            });
        }
        self.known_len = contents.complete_len as u64;
        self.contents = contents;
        Ok(())
    }

    /// Writes one chained line under the file's exclusive lock (after the
    /// lines another writer appended, chained to the last of them).
    fn write(&mut self, entry: &Entry) -> Result<Appended, JournalError> {
        let path = self.path.clone();
        let io = |source| JournalError::Io {
            path: path.clone(),
            source,
        };
        if let Err(e) = self.file.lock() {
            return Err(io(e));
        }
        let written = self.write_locked(entry);
        self.file.unlock().map_err(io)?;
        written
    }

    /// The whole line in one write, then fsync.
    fn write_locked(&mut self, entry: &Entry) -> Result<Appended, JournalError> {
        let len = self
            .file
            .metadata()
            .map_err(|source| JournalError::Io {
                path: self.path.clone(),
                source,
            })?
            .len();
        if len != self.known_len {
            self.reread()?;
        }
        let id = uuid::Uuid::new_v4().to_string();
        let seq = self.contents.lines + 1;
        let header = chain::Header {
            v: JOURNAL_VERSION,
            id: id.clone(),
            seq,
            prev_sha256: self.contents.last_sha256.clone(),
        };
        let line = chain::encode_line(&header, entry).map_err(|e| JournalError::Encode {
            path: self.path.clone(),
            message: crate::util::chain(&e),
        })?;
        let mut bytes = line.clone().into_bytes();
        bytes.push(b'\n');
        let io = |source| JournalError::Io {
            path: self.path.clone(),
            source,
        };
        self.file.write_all(&bytes).map_err(io)?;
        self.file.flush().map_err(io)?;
        self.file.sync_data().map_err(io)?;
        self.known_len += bytes.len() as u64;
        self.contents.lines = seq;
        self.contents.file_lines += 1;
        self.contents.last_sha256 = Some(crate::util::sha256_hex(line.as_bytes()));
        Ok(Appended {
            id,
            seq,
            line,
            welds_before: 0,
        })
    }

    /// The weld records, in order.
    pub fn records(&self) -> &[WeldRecord] {
        self.contents.records()
    }

    /// Everything read and written so far.
    pub fn contents(&self) -> &Contents {
        &self.contents
    }

    /// How many times a hole was welded.
    pub fn weld_count(&self, hole_id: &str) -> usize {
        self.contents.weld_count(hole_id)
    }

    /// Progress through a layout's sequence.
    pub fn progress(&self, layout: &Layout) -> Progress {
        let welded = layout
            .holes
            .iter()
            .filter(|h| self.weld_count(&h.id) > 0)
            .count();
        let mut order: Vec<usize> = (0..layout.holes.len()).collect();
        order.sort_by_key(|&i| layout.holes[i].sequence);
        Progress {
            welded,
            total: layout.holes.len(),
            last: self.records().last().cloned(),
            next: order
                .into_iter()
                .find(|&i| self.weld_count(&layout.holes[i].id) == 0),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    pub(super) fn rec(id: &str) -> WeldRecord {
        RecordContext {
            job: Some("J-7".into()),
            operator: Some("ana".into()),
            recording: None,
        }
        .weld_record(WeldFacts {
            hole_id: id.into(),
            station_time: Duration::from_millis(1500),
            layout: Some(FileIdentity::of_bytes("plate.csv", b"id,x,y\n1,0,0\n")),
            station: "sim".into(),
            calibrations: vec![CalibrationHash {
                name: "camera".into(),
                file: Some("calib/camera.yaml".into()),
                sha256: Some(crate::util::sha256_hex(b"cam")),
            }],
            tip_in_plate_mm: [0.5, -0.25, 1.0],
            tip_in_cam_mm: [1.0, 2.0, 1200.0],
            distance_mm: 0.56,
            sigma_mm: 0.5,
            scheme: crate::kinds::Scheme::Ylgs,
            unverified: false,
        })
    }

    pub(super) fn tmp(name: &str) -> PathBuf {
        let dir = std::env::temp_dir().join(format!("ylgs-journal-unit-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join(name);
        std::fs::remove_file(&path).ok();
        path
    }

    #[test]
    fn replay_rebuilds_state_and_a_torn_tail_is_set_aside() {
        let path = tmp("welds.jsonl");
        {
            let (mut j, r) = Journal::open(&path).unwrap();
            assert_eq!(r, ReplayReport::default());
            assert_eq!(j.append(rec("1")).unwrap().welds_before, 0);
            assert_eq!(j.append(rec("2")).unwrap().welds_before, 0);
            let third = j.append(rec("1")).unwrap(); // a second weld of hole 1
            assert_eq!((third.welds_before, third.seq), (1, 3));
        }
        let mut f = OpenOptions::new().append(true).open(&path).unwrap();
        f.write_all(b"{\"v\":2,\"id\":\"x\",\"seq\":4,\"prev_sh")
            .unwrap();
        drop(f);
        let (mut j, r) = Journal::open(&path).unwrap();
        assert_eq!(r.records, 3);
        let (line, saved) = r.torn_tail.clone().unwrap();
        assert_eq!(line, 4);
        assert_eq!(
            std::fs::read(&saved).unwrap(),
            b"{\"v\":2,\"id\":\"x\",\"seq\":4,\"prev_sh"
        );
        assert_eq!(j.weld_count("1"), 2);
        j.append(rec("3")).unwrap();
        drop(j);
        let (j, r) = Journal::open(&path).unwrap();
        assert_eq!((r.records, r.torn_tail), (4, None));
        assert_eq!(j.records()[3], rec_like(&j.records()[3], "3"));
        let layout = crate::layout::generate::circular_rings(1, 45.0, 19.0);
        let p = j.progress(&layout);
        assert_eq!((p.welded, p.total, p.next), (3, 7, Some(3)));
        // The chain is whole after the torn tail was cut off.
        let report = verify_bytes(&std::fs::read(&path).unwrap());
        assert_eq!(report.status, ChainStatus::Verified, "{report:?}");
        assert_eq!(report.chained, 4);
    }

    /// `r` with its time replaced by the one of a fresh `rec(id)`.
    fn rec_like(r: &WeldRecord, id: &str) -> WeldRecord {
        WeldRecord {
            time: r.time.clone(),
            ..rec(id)
        }
    }

    #[test]
    fn a_record_line_carries_every_field_and_reads_back() {
        let path = tmp("fields.jsonl");
        let (mut j, _) = Journal::open(&path).unwrap();
        let a = j.append(rec("7")).unwrap();
        let v: serde_json::Value = serde_json::from_str(&a.line).unwrap();
        assert_eq!(v["v"], 2);
        assert_eq!(v["kind"], "weld");
        assert_eq!(v["id"], a.id.as_str());
        assert_eq!(v["seq"], 1);
        assert!(v["prev_sha256"].is_null());
        assert_eq!(v["layout"]["file"], "plate.csv");
        assert_eq!(v["calibrations"][0]["name"], "camera");
        assert_eq!(v["tip_in_plate_mm"][1], -0.25);
        assert_eq!(v["tip_in_cam_mm"][2], 1200.0);
        assert_eq!(
            (v["job"].as_str(), v["operator"].as_str()),
            (Some("J-7"), Some("ana"))
        );
        assert_eq!(v["unverified"], false);
        assert!(v.get("recording").is_none());
        // ISO 8601 UTC, milliseconds.
        let t = v["time"].as_str().unwrap();
        assert!(t.ends_with('Z') && t.len() == 24, "{t}");
        assert!(humantime::parse_rfc3339(t).is_ok());
        let b = j.append(rec("8")).unwrap();
        assert_ne!(a.id, b.id);
        let v2: serde_json::Value = serde_json::from_str(&b.line).unwrap();
        assert_eq!(
            v2["prev_sha256"].as_str().unwrap(),
            crate::util::sha256_hex(a.line.as_bytes())
        );
        drop(j);
        let (j, _) = Journal::open(&path).unwrap();
        assert_eq!(j.records().len(), 2);
        assert_eq!(j.records()[0], rec_like(&j.records()[0], "7"));
    }

    #[test]
    fn version_1_lines_are_read_and_chained_records_follow_them() {
        let path = tmp("v1.jsonl");
        std::fs::write(
            &path,
            "{\"hole_id\":\"1\",\"time_unix_s\":1765000000.5,\"tip_mm\":[1.0,2.0,3.0],\"sigma_mm\":0.5,\"scheme\":\"ylgs\"}\n\
             {\"hole_id\":\"2\",\"time_unix_s\":1765000001.0,\"tip_mm\":[1.0,2.0,3.0],\"sigma_mm\":0.5,\"scheme\":\"aruco\"}\n",
        )
        .unwrap();
        let (mut j, r) = Journal::open(&path).unwrap();
        assert_eq!(r.records, 2);
        assert_eq!(j.records()[0].time, "2025-12-06T05:46:40.500Z");
        assert_eq!(j.records()[1].tip_in_cam_mm, [1.0, 2.0, 3.0]);
        assert_eq!(j.records()[1].layout, None);
        let report = verify_bytes(&std::fs::read(&path).unwrap());
        assert_eq!(
            (report.status, report.unchained, report.chained),
            (ChainStatus::Unchained, 2, 0)
        );
        // A new build appends chained records after the old ones.
        assert_eq!(j.append(rec("3")).unwrap().seq, 3);
        drop(j);
        let report = verify_bytes(&std::fs::read(&path).unwrap());
        assert_eq!(
            (report.status, report.unchained, report.chained),
            (ChainStatus::Verified, 2, 1),
            "{report:?}"
        );
    }

    #[test]
    fn kinds_coexist_and_an_unknown_kind_is_kept_in_the_chain() {
        let path = tmp("kinds.jsonl");
        let (mut j, _) = Journal::open(&path).unwrap();
        j.append(rec("1")).unwrap();
        let v = j
            .append_verification(VerificationRecord {
                time: iso8601(SystemTime::now()),
                station: Some("sim".into()),
                operator: None,
                layout: None,
                calibrations: Vec::new(),
                pass: true,
                tolerance_mm: 1.0,
                rms_mm: Some(0.3),
                worst_mm: Some(0.6),
                holes: vec![HoleResidual {
                    hole_id: "5".into(),
                    residual_mm: 0.6,
                }],
                note: None,
            })
            .unwrap();
        assert!(v.line.contains("\"kind\":\"verification\""));
        drop(j);
        // A newer build's kind, chained by hand.
        let data = std::fs::read(&path).unwrap();
        let prev = crate::util::sha256_hex(
            data[..data.len() - 1]
                .rsplit(|&b| b == b'\n')
                .next()
                .unwrap(),
        );
        let header = chain::Header {
            v: 2,
            id: "u".into(),
            seq: 3,
            prev_sha256: Some(prev),
        };
        let mut line = chain::encode_line(&header, &Entry::Other).unwrap();
        line = line.replace(
            "\"kind\":\"other\"",
            "\"kind\":\"shift_note\",\"text\":\"hi\"",
        );
        let line = chain::reseal(&line);
        let mut f = OpenOptions::new().append(true).open(&path).unwrap();
        writeln!(f, "{line}").unwrap();
        drop(f);
        let (j, r) = Journal::open(&path).unwrap();
        assert!(r.corrupt_lines.is_empty(), "{r:?}");
        assert_eq!(
            (j.records().len(), j.contents().verifications().len()),
            (1, 1)
        );
        let report = verify_bytes(&std::fs::read(&path).unwrap());
        assert_eq!((report.status, report.chained), (ChainStatus::Verified, 3));
    }

    #[test]
    fn two_writers_take_turns_and_the_chain_holds() {
        let path = tmp("two-writers.jsonl");
        std::fs::remove_file(&path).ok();
        let (mut station, _) = Journal::open(&path).unwrap();
        let (mut check, _) = Journal::open(&path).unwrap();
        station.append(rec("1")).unwrap();
        // The other writer appends after the station's line, chained to it.
        let v = VerificationRecord {
            time: iso8601(SystemTime::now()),
            station: None,
            operator: None,
            layout: None,
            calibrations: Vec::new(),
            pass: true,
            tolerance_mm: 1.0,
            rms_mm: None,
            worst_mm: None,
            holes: Vec::new(),
            note: None,
        };
        assert_eq!(check.append_verification(v).unwrap().seq, 2);
        // The station sees it before its next append, and chains after it.
        assert!(station.refresh().unwrap());
        assert!(!station.refresh().unwrap());
        assert_eq!(station.contents().verifications().len(), 1);
        assert_eq!(station.append(rec("2")).unwrap().seq, 3);
        assert_eq!(check.append(rec("3")).unwrap().seq, 4);
        let report = verify_bytes(&std::fs::read(&path).unwrap());
        assert_eq!(
            (report.status, report.chained),
            (ChainStatus::Verified, 4),
            "{report:?}"
        );
    }

    #[test]
    fn a_record_of_another_layout_is_found() {
        let path = tmp("layouts.jsonl");
        let (mut j, _) = Journal::open(&path).unwrap();
        j.append(rec("1")).unwrap();
        let mut other = rec("2");
        other.layout = Some(FileIdentity::of_bytes("other.csv", b"id,x,y\n9,1,1\n"));
        j.append(other).unwrap();
        let mine = FileIdentity::of_bytes("plate.csv", b"id,x,y\n1,0,0\n");
        let (line, l) = j.contents().other_layout(&mine).unwrap();
        assert_eq!((line, l.file.as_str()), (2, "other.csv"));
        let theirs = FileIdentity::of_bytes("x.csv", b"id,x,y\n9,1,1\n");
        assert_eq!(j.contents().other_layout(&theirs).unwrap().0, 1);
    }
}
