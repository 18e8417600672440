//! Store and forward: every journal record not yet acknowledged by the
//! broker is a file in the outbox folder next to the journal
//! (`j.jsonl.outbox/`), written atomically (never half-written), sent
//! again after each reconnect, and removed only when the broker has
//! acknowledged it (QoS 1 PUBACK). [`JournalTail`] fills it from the
//! journal's complete lines; a cursor file there says how far, so that a
//! crash between the journal and the outbox loses nothing (a record may
//! then be sent twice: consumers deduplicate by record id).

use std::collections::BTreeMap;
use std::io::{Read, Seek, SeekFrom};
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

/// The outbox folder or the journal could not be used.
#[derive(Debug, thiserror::Error)]
pub enum OutboxError {
    /// A file of the outbox, or the journal, could not be read or written.
    #[error("{}", .path.display())]
    Io {
        /// The file or folder.
        path: PathBuf,
        /// Why.
        source: std::io::Error,
    },
}

fn io_err(path: &Path) -> impl FnOnce(std::io::Error) -> OutboxError + '_ {
    move |source| OutboxError::Io {
        path: path.to_path_buf(),
        source,
    }
}

/// One record waiting for the broker's acknowledgement.
#[derive(Debug, Clone, PartialEq)]
pub struct Pending {
    /// Its order (the journal line number, or a time for engine events).
    pub seq: u64,
    /// Its record id (what consumers deduplicate by).
    pub record_id: String,
    /// The message: the record as JSON with `record_id`.
    pub payload: Vec<u8>,
}

/// The outbox folder, with its pending records in memory.
#[derive(Debug)]
pub struct Outbox {
    dir: PathBuf,
    pending: BTreeMap<u64, Pending>,
}

/// The outbox folder of a journal: `<journal>.outbox` beside it.
pub fn outbox_dir_for(journal: &Path) -> PathBuf {
    let mut name = journal.file_name().unwrap_or_default().to_os_string();
    name.push(".outbox");
    journal.with_file_name(name)
}

fn entry_name(seq: u64) -> String {
    format!("{seq:020}.json")
}

impl Outbox {
    /// Opens (creating) an outbox folder and reads what waits in it.
    pub fn open(dir: &Path) -> Result<Self, OutboxError> {
        std::fs::create_dir_all(dir).map_err(io_err(dir))?;
        let mut pending = BTreeMap::new();
        for entry in std::fs::read_dir(dir).map_err(io_err(dir))? {
            let entry = entry.map_err(io_err(dir))?;
            let name = entry.file_name().to_string_lossy().into_owned();
            let Some(seq) = name
                .strip_suffix(".json")
                .filter(|s| s.len() == 20)
                .and_then(|s| s.parse::<u64>().ok())
            else {
                continue; // the cursor, temporary files of an interrupted write
            };
            let path = entry.path();
            let payload = std::fs::read(&path).map_err(io_err(&path))?;
            let record_id = serde_json::from_slice::<serde_json::Value>(&payload)
                .ok()
                .and_then(|v| {
                    v.get("record_id")
                        .and_then(|r| r.as_str())
                        .map(str::to_owned)
                });
            match record_id {
                Some(record_id) => {
                    pending.insert(
                        seq,
                        Pending {
                            seq,
                            record_id,
                            payload,
                        },
                    );
                }
                None => tracing::warn!(
                    "{}: not an outbox message (no record_id); left in place",
                    path.display()
                ),
            }
        }
        Ok(Self {
            dir: dir.to_path_buf(),
            pending,
        })
    }

    /// The folder.
    pub fn dir(&self) -> &Path {
        &self.dir
    }

    /// Keeps a record until it is acknowledged (atomic write, fsynced).
    pub fn put(&mut self, p: Pending) -> Result<(), OutboxError> {
        let path = self.dir.join(entry_name(p.seq));
        crate::util::write_atomic(&path, &p.payload).map_err(io_err(&path))?;
        self.sync_dir()?;
        self.pending.insert(p.seq, p);
        Ok(())
    }

    /// The broker acknowledged record `seq`: forget it.
    pub fn remove(&mut self, seq: u64) -> Result<(), OutboxError> {
        let path = self.dir.join(entry_name(seq));
        match std::fs::remove_file(&path) {
            Ok(()) => {}
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => {}
            Err(e) => return Err(io_err(&path)(e)),
        }
        self.sync_dir()?;
        self.pending.remove(&seq);
        Ok(())
    }

    /// What waits, oldest first.
    pub fn pending(&self) -> impl Iterator<Item = &Pending> {
        self.pending.values()
    }

    /// How many wait.
    pub fn len(&self) -> usize {
        self.pending.len()
    }

    /// Nothing waits.
    pub fn is_empty(&self) -> bool {
        self.pending.is_empty()
    }

    /// The newest sequence number kept.
    pub fn last_seq(&self) -> Option<u64> {
        self.pending.keys().next_back().copied()
    }

    fn sync_dir(&self) -> Result<(), OutboxError> {
        #[cfg(unix)]
        std::fs::File::open(&self.dir)
            .and_then(|d| d.sync_all())
            .map_err(io_err(&self.dir))?;
        Ok(())
    }
}

/// How far the journal has been copied into the outbox.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
struct Cursor {
    /// Bytes of the journal consumed (always at a line's end).
    offset: u64,
    /// Lines consumed.
    lines: u64,
    /// Added to line numbers for the outbox's order (grows when the
    /// journal was replaced, so that older records still waiting keep
    /// their place).
    #[serde(default)]
    base: u64,
}

/// Reads a journal's new complete lines into outbox messages.
#[derive(Debug)]
pub struct JournalTail {
    journal: PathBuf,
    cursor_file: PathBuf,
    cursor: Cursor,
    /// The station's topic level (record ids of version-1 journals).
    station: String,
}

/// The cursor's file in the outbox folder.
const CURSOR_FILE: &str = "cursor.json";

impl JournalTail {
    /// Starts where the outbox's cursor says (the journal's start when none).
    pub fn open(journal: &Path, outbox: &Outbox, station: &str) -> Self {
        let cursor_file = outbox.dir().join(CURSOR_FILE);
        let cursor = std::fs::read(&cursor_file)
            .ok()
            .and_then(|b| serde_json::from_slice(&b).ok())
            .unwrap_or_default();
        Self {
            journal: journal.to_path_buf(),
            cursor_file,
            cursor,
            station: station.to_owned(),
        }
    }

    /// Copies the journal's new complete lines into the outbox (each as a
    /// message with its record id), then advances the cursor. Returns how
    /// many records were added.
    pub fn poll(&mut self, outbox: &mut Outbox) -> Result<usize, OutboxError> {
        let path = self.journal.clone();
        let mut f = match std::fs::File::open(&path) {
            Ok(f) => f,
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(0),
            Err(e) => return Err(io_err(&path)(e)),
        };
        let len = f.metadata().map_err(io_err(&path))?.len();
        if len < self.cursor.offset {
            tracing::warn!(
                "{}: the journal is shorter than the outbox's cursor (replaced?); \
                 sending it again from its start (consumers deduplicate by record id)",
                path.display()
            );
            self.cursor = Cursor {
                base: outbox
                    .last_seq()
                    .unwrap_or(0)
                    .max(self.cursor.base + self.cursor.lines),
                ..Cursor::default()
            };
        }
        if len == self.cursor.offset {
            return Ok(0);
        }
        f.seek(SeekFrom::Start(self.cursor.offset))
            .map_err(io_err(&path))?;
        let mut data = Vec::new();
        f.take(len - self.cursor.offset)
            .read_to_end(&mut data)
            .map_err(io_err(&path))?;
        let Some(end) = data.iter().rposition(|&b| b == b'\n') else {
            return Ok(0); // a line being written
        };
        let mut added = 0;
        let mut line_no = self.cursor.lines;
        for line in data[..end].split(|&b| b == b'\n') {
            line_no += 1;
            if line.iter().all(u8::is_ascii_whitespace) {
                continue;
            }
            match self.message(line, line_no) {
                Some(p) => {
                    outbox.put(p)?;
                    added += 1;
                }
                None => tracing::warn!(
                    "{}: line {line_no} is not a JSON object; not sent to the plant",
                    path.display()
                ),
            }
        }
        self.cursor = Cursor {
            offset: self.cursor.offset + end as u64 + 1,
            lines: line_no,
            base: self.cursor.base,
        };
        let bytes = serde_json::to_vec(&self.cursor).unwrap_or_default();
        crate::util::write_atomic(&self.cursor_file, &bytes).map_err(io_err(&self.cursor_file))?;
        Ok(added)
    }

    /// A journal line as the message on `PREFIX/weld`.
    fn message(&self, line: &[u8], line_no: u64) -> Option<Pending> {
        let serde_json::Value::Object(mut record) = serde_json::from_slice(line).ok()? else {
            return None;
        };
        let record_id = record_id(&record, &self.station, line_no);
        record.insert("record_id".into(), record_id.clone().into());
        record.insert("station".into(), self.station.clone().into());
        record.insert("journal_line".into(), line_no.into());
        Some(Pending {
            seq: self.cursor.base + line_no,
            record_id,
            payload: serde_json::to_vec(&record).ok()?,
        })
    }
}

/// A record's id: its own `id` (journal version 2), else
/// `<station>-<journal line number>` (version 1, whose lines never move:
/// the journal is append-only).
pub fn record_id(
    record: &serde_json::Map<String, serde_json::Value>,
    station: &str,
    line_no: u64,
) -> String {
    match record.get("id").and_then(|v| v.as_str()) {
        Some(id) if !id.is_empty() => id.to_owned(),
        _ => format!("{station}-{line_no}"),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::io::Write;

    fn temp(name: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("ylgs-outbox-{name}-{}", std::process::id()));
        std::fs::remove_dir_all(&d).ok();
        std::fs::create_dir_all(&d).unwrap();
        d
    }

    #[test]
    fn journal_lines_go_in_once_and_leave_only_when_removed() {
        let d = temp("tail");
        let j = d.join("j.jsonl");
        let dir = outbox_dir_for(&j);
        assert_eq!(dir, d.join("j.jsonl.outbox"));
        std::fs::write(
            &j,
            "{\"hole_id\":\"A1\"}\n\n{\"v\":2,\"id\":\"u-2\"}\n{\"hole_id\":\"A3\"",
        )
        .unwrap();
        let mut ob = Outbox::open(&dir).unwrap();
        let mut tail = JournalTail::open(&j, &ob, "s1");
        assert_eq!(
            tail.poll(&mut ob).unwrap(),
            2,
            "the torn third record waits"
        );
        let ids: Vec<_> = ob.pending().map(|p| (p.seq, p.record_id.clone())).collect();
        assert_eq!(ids, vec![(1, "s1-1".into()), (3, "u-2".into())]);
        let v: serde_json::Value =
            serde_json::from_slice(&ob.pending().next().unwrap().payload).unwrap();
        assert_eq!(v["hole_id"], "A1");
        assert_eq!(v["record_id"], "s1-1");
        assert_eq!(v["journal_line"], 1);
        assert_eq!(tail.poll(&mut ob).unwrap(), 0);
        let mut f = std::fs::OpenOptions::new().append(true).open(&j).unwrap();
        f.write_all(b"}\nnot json\n").unwrap();
        assert_eq!(tail.poll(&mut ob).unwrap(), 1);
        // A restart reads the cursor and the outbox again: nothing twice.
        let mut ob = Outbox::open(&dir).unwrap();
        let mut tail = JournalTail::open(&j, &ob, "s1");
        assert_eq!(ob.len(), 3);
        assert_eq!(tail.poll(&mut ob).unwrap(), 0);
        ob.remove(1).unwrap();
        ob.remove(1).unwrap();
        let ob = Outbox::open(&dir).unwrap();
        let seqs: Vec<u64> = ob.pending().map(|p| p.seq).collect();
        assert_eq!(seqs, vec![3, 4]);
        assert_eq!(ob.last_seq(), Some(4));
        std::fs::remove_dir_all(&d).ok();
    }

    #[test]
    fn a_replaced_journal_is_sent_again() {
        let d = temp("replaced");
        let j = d.join("j.jsonl");
        std::fs::write(&j, "{\"a\":1}\n{\"a\":2}\n").unwrap();
        let mut ob = Outbox::open(&outbox_dir_for(&j)).unwrap();
        let mut tail = JournalTail::open(&j, &ob, "s1");
        assert_eq!(tail.poll(&mut ob).unwrap(), 2);
        std::fs::write(&j, "{\"a\":9}\n").unwrap();
        assert_eq!(tail.poll(&mut ob).unwrap(), 1);
        let seqs: Vec<u64> = ob.pending().map(|p| p.seq).collect();
        assert_eq!(seqs, vec![1, 2, 3], "the old records still wait");
        std::fs::remove_dir_all(&d).ok();
    }
}
