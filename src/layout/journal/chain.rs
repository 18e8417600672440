//! The journal's line format and its hash chain. A version-2 line is one
//! JSON object:
//!
//! ```text
//! {"v":2,"id":"<uuid>","seq":N,"prev_sha256":"<hex>"|null,"kind":"weld",…,"sha256":"<hex>"}
//! ```
//!
//! `kind` says what the rest holds (`weld`, `verification`; kinds this
//! build does not know are kept and skipped). `seq` is the line's position
//! among the journal's non-blank lines, `prev_sha256` the SHA-256 of the
//! previous non-blank line as written (`null` on the first), and the final
//! `sha256` the SHA-256 of the line without that field (the bytes before
//! `,"sha256":…` with the closing `}`). [`verify_bytes`] names the first line
//! that was edited, removed, inserted or reordered. What a chain cannot show
//! alone: the newest lines cut off, or a whole chain rewritten; a copy of the
//! newest record's hash held elsewhere (an MQTT consumer) shows both.

use serde::{Deserialize, Serialize};

use super::{Entry, WeldRecord, WeldRecordV1};
use crate::util::sha256_hex;

/// The fields every version-2 line starts with.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Header {
    /// The format version (2).
    pub v: u32,
    /// Unique record id (a UUID).
    pub id: String,
    /// Position among the journal's non-blank lines, 1-based.
    pub seq: u64,
    /// SHA-256 of the previous non-blank line; `None` on the first line.
    pub prev_sha256: Option<String>,
}

#[derive(Serialize)]
struct LineOut<'a> {
    v: u32,
    id: &'a str,
    seq: u64,
    prev_sha256: Option<&'a str>,
    #[serde(flatten)]
    entry: &'a Entry,
}

#[derive(Deserialize)]
struct LineIn {
    v: u32,
    id: String,
    seq: u64,
    prev_sha256: Option<String>,
    #[serde(flatten)]
    entry: Entry,
}

/// `,"sha256":"` — what the seal starts with.
const SEAL_START: &str = ",\"sha256\":\"";
/// The seal's length: its start, 64 hex digits, `"}`.
const SEAL_LEN: usize = SEAL_START.len() + 64 + 2;

/// One line as JSON, sealed with its own SHA-256 (no newline).
pub fn encode_line(header: &Header, entry: &Entry) -> Result<String, serde_json::Error> {
    let body = serde_json::to_string(&LineOut {
        v: header.v,
        id: &header.id,
        seq: header.seq,
        prev_sha256: header.prev_sha256.as_deref(),
        entry,
    })?;
    Ok(seal(&body))
}

/// Appends `,"sha256":"<SHA-256 of body>"` inside a JSON object's closing brace.
fn seal(body: &str) -> String {
    let open = body.strip_suffix('}').unwrap_or(body);
    format!("{open}{SEAL_START}{}\"}}", sha256_hex(body.as_bytes()))
}

/// A line sealed again over its present content (for tools and tests that
/// build lines by hand).
pub fn reseal(line: &str) -> String {
    match unseal(line.as_bytes()) {
        Some((body, _)) => seal(&String::from_utf8_lossy(&body)),
        None => seal(line),
    }
}

/// The sealed content of a line (as it was hashed) and the hash it carries.
fn unseal(line: &[u8]) -> Option<(Vec<u8>, &[u8])> {
    let n = line.len();
    if n < SEAL_LEN || !line.ends_with(b"\"}") {
        return None;
    }
    let start = n - SEAL_LEN;
    if &line[start..start + SEAL_START.len()] != SEAL_START.as_bytes() {
        return None;
    }
    let mut body = line[..start].to_vec();
    body.push(b'}');
    Some((body, &line[start + SEAL_START.len()..n - 2]))
}

/// Whether a line's seal matches its content.
fn seal_holds(line: &[u8]) -> bool {
    unseal(line).is_some_and(|(body, hash)| sha256_hex(&body).as_bytes() == hash)
}

/// A line read.
#[derive(Debug, Clone, PartialEq)]
pub enum Parsed {
    /// A version-1 weld record (unchained).
    V1(WeldRecord),
    /// A version-2 line: its header and what it holds.
    V2(Header, Entry),
}

/// Why a journal line is not a record.
#[derive(Debug, thiserror::Error)]
pub enum LineError {
    /// Not JSON, or JSON without a record's fields.
    #[error(transparent)]
    Json(#[from] serde_json::Error),
    /// A record of a journal version this build does not read.
    #[error("journal version {found}, this build reads versions 1 and {max}", max = super::JOURNAL_VERSION)]
    Version {
        /// The line's `v`, as written.
        found: serde_json::Value,
    },
}

/// Reads one line (no newline). The error says why it is not a record.
pub fn parse_line(line: &[u8]) -> Result<Parsed, LineError> {
    let value: serde_json::Value = serde_json::from_slice(line)?;
    let Some(v) = value.get("v") else {
        let r: WeldRecordV1 = serde_json::from_value(value)?;
        return Ok(Parsed::V1(r.into()));
    };
    if v.as_u64() != Some(u64::from(super::JOURNAL_VERSION)) {
        return Err(LineError::Version { found: v.clone() });
    }
    let l: LineIn = serde_json::from_value(value)?;
    Ok(Parsed::V2(
        Header {
            v: l.v,
            id: l.id,
            seq: l.seq,
            prev_sha256: l.prev_sha256,
        },
        l.entry,
    ))
}

/// What a verification found in a journal as a whole.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum ChainStatus {
    /// Every chained line is as written and in place.
    Verified,
    /// A line was edited, removed, inserted or reordered (see the problems).
    Broken,
    /// Only version-1 lines: nothing to verify.
    Unchained,
    /// No lines.
    Empty,
}

/// What is wrong at a line.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum ProblemKind {
    /// Not JSON, or not a record of a version this build reads.
    NotARecord,
    /// Its content does not match its own hash.
    Edited,
    /// Its content matches its own hash but the next line does not chain to
    /// it: it was rewritten and sealed again (or the next line's link was).
    Rewritten,
    /// Records before it are missing.
    Removed,
    /// It is out of its place.
    Reordered,
    /// A copy of an earlier record.
    Duplicated,
    /// A version-1 line after chained ones.
    Inserted,
    /// It links to something that is not the line before it.
    Unlinked,
}

/// One problem, at a 1-based line.
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
pub struct ChainProblem {
    /// The 1-based line.
    pub line: usize,
    /// What is wrong.
    pub kind: ProblemKind,
    /// One sentence naming the line.
    pub message: String,
}

/// The result of verifying a journal's chain.
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
pub struct ChainReport {
    /// The journal as a whole.
    pub status: ChainStatus,
    /// Non-blank complete lines.
    pub lines: usize,
    /// Version-2 (chained) lines.
    pub chained: usize,
    /// Version-1 (unchained) lines.
    pub unchained: usize,
    /// The first line that was edited, removed, inserted or reordered.
    pub first_bad_line: Option<usize>,
    /// Every problem, by line.
    pub problems: Vec<ChainProblem>,
    /// A last line with no newline (a write cut off by power loss; not tampering).
    pub torn_tail_line: Option<usize>,
}

impl ChainReport {
    /// One sentence about the whole journal.
    pub fn summary(&self, name: &str) -> String {
        let v1 = if self.unchained > 0 {
            format!(
                "; {} version-1 line(s) carry no chain and cannot be verified",
                self.unchained
            )
        } else {
            String::new()
        };
        match self.status {
            ChainStatus::Verified => {
                format!("{name}: chain intact over {} record(s){v1}", self.chained)
            }
            ChainStatus::Broken => format!(
                "{name}: chain broken at line {}: {}",
                self.first_bad_line.unwrap_or(0),
                self.problems.first().map_or("", |p| p.message.as_str())
            ),
            ChainStatus::Unchained => format!(
                "{name}: unchained (version 1): {} record(s), none can be verified",
                self.unchained
            ),
            ChainStatus::Empty => format!("{name}: no records"),
        }
    }
}

/// The previous non-blank line, as the chain check needs it.
struct Prev {
    line: usize,
    sha256: String,
    /// The `seq` slot it holds.
    slot: u64,
    ok: bool,
}

/// Walks the lines once, keeping what the checks need.
#[derive(Default)]
struct Walk {
    prev: Option<Prev>,
    seen: std::collections::HashSet<u64>,
    max_seq: u64,
    /// The slot the next line should hold.
    next_slot: u64,
    problems: Vec<ChainProblem>,
    chained: usize,
    unchained: usize,
}

impl Walk {
    fn problem(&mut self, line: usize, kind: ProblemKind, message: String) {
        self.problems.push(ChainProblem {
            line,
            kind,
            message,
        });
    }

    /// A line that is not a chained record: it holds the next slot.
    fn unchained_line(&mut self, n: usize, line: &[u8], ok: bool) {
        let slot = self.next_slot;
        self.next_slot += 1;
        self.prev = Some(Prev {
            line: n,
            sha256: sha256_hex(line),
            slot,
            ok,
        });
    }

    fn chained_line(&mut self, n: usize, line: &[u8], h: &Header) {
        self.chained += 1;
        let mut ok = true;
        if !seal_holds(line) {
            self.problem(
                n,
                ProblemKind::Edited,
                format!("line {n} was edited after it was written (its content does not match its sha256)"),
            );
            ok = false;
        }
        let s = h.seq;
        if !self.seen.insert(s) {
            self.problem(
                n,
                ProblemKind::Duplicated,
                format!("line {n} repeats record {s}"),
            );
            ok = false;
        } else if s < self.next_slot {
            self.problem(
                n,
                ProblemKind::Reordered,
                format!(
                    "line {n} holds record {s}, which belongs before record {} (lines were reordered)",
                    self.max_seq
                ),
            );
            ok = false;
        } else if s > self.next_slot {
            let missing = if s == self.next_slot + 1 {
                format!("record {} is", self.next_slot)
            } else {
                format!("records {}–{} are", self.next_slot, s - 1)
            };
            self.problem(
                n,
                ProblemKind::Removed,
                format!("{missing} missing before line {n} (removed, or moved later)"),
            );
            ok = false;
        }
        if s >= self.next_slot {
            self.max_seq = self.max_seq.max(s);
            self.next_slot = s + 1;
        }
        self.check_link(n, h, ok);
        self.prev = Some(Prev {
            line: n,
            sha256: sha256_hex(line),
            slot: s,
            ok,
        });
    }

    /// Whether `prev_sha256` names the line before, when that line is in
    /// place and sound (otherwise its problem was already reported).
    fn check_link(&mut self, n: usize, h: &Header, ok: bool) {
        match (&self.prev, &h.prev_sha256) {
            (None, None) => {}
            (None, Some(_)) if ok => self.problem(
                n,
                ProblemKind::Unlinked,
                format!("line {n} links to a line before it, but it is the first: lines were removed from the start"),
            ),
            (Some(p), link)
                if ok
                    && p.ok
                    && p.slot + 1 == h.seq
                    && link.as_deref() != Some(p.sha256.as_str()) =>
            {
                let prev = p.line;
                self.problem(
                    prev,
                    ProblemKind::Rewritten,
                    format!("line {n} does not chain to line {prev}: line {prev} was rewritten (or line {n}'s prev_sha256 was)"),
                );
            }
            _ => {}
        }
    }
}

/// Verifies a journal's bytes: every complete line (a torn last line is
/// only noted).
pub fn verify_bytes(data: &[u8]) -> ChainReport {
    let complete = data.iter().rposition(|&b| b == b'\n').map_or(0, |i| i + 1);
    let mut w = Walk {
        next_slot: 1,
        ..Walk::default()
    };
    let mut lines = 0;
    for (i, line) in data[..complete].split(|&b| b == b'\n').enumerate() {
        if line.iter().all(u8::is_ascii_whitespace) {
            continue;
        }
        lines += 1;
        let n = i + 1;
        match parse_line(line) {
            Ok(Parsed::V2(h, _)) => w.chained_line(n, line, &h),
            Ok(Parsed::V1(_)) if w.chained > 0 => {
                w.problem(
                    n,
                    ProblemKind::Inserted,
                    format!("line {n} is a version-1 record among chained ones: it was inserted"),
                );
                w.unchained_line(n, line, false);
            }
            Ok(Parsed::V1(_)) => {
                w.unchained += 1;
                w.unchained_line(n, line, true);
            }
            Err(why) => {
                w.problem(
                    n,
                    ProblemKind::NotARecord,
                    format!(
                        "line {n} is not a journal record ({why})",
                        why = crate::util::Chain(&why)
                    ),
                );
                w.unchained_line(n, line, false);
            }
        }
    }
    let torn_tail_line = (complete < data.len())
        .then(|| 1 + data[..complete].iter().filter(|&&b| b == b'\n').count());
    w.problems.sort_by_key(|p| p.line);
    let status = if !w.problems.is_empty() {
        ChainStatus::Broken
    } else if lines == 0 {
        ChainStatus::Empty
    } else if w.chained == 0 {
        ChainStatus::Unchained
    } else {
        ChainStatus::Verified
    };
    ChainReport {
        status,
        lines,
        chained: w.chained,
        unchained: w.unchained,
        first_bad_line: w.problems.first().map(|p| p.line),
        problems: w.problems,
        torn_tail_line,
    }
}

#[cfg(test)]
mod tests {
    use super::super::Journal;
    use super::super::tests::{rec, tmp};
    use super::*;

    /// A journal of `n` records, as lines (no newlines).
    fn journal(n: usize) -> Vec<String> {
        let path = tmp(&format!("chain-{n}.jsonl"));
        let (mut j, _) = Journal::open(&path).unwrap();
        let lines = (0..n)
            .map(|k| j.append(rec(&(k + 1).to_string())).unwrap().line)
            .collect();
        drop(j);
        lines
    }

    fn verify(lines: &[String]) -> ChainReport {
        let mut data = lines.join("\n").into_bytes();
        data.push(b'\n');
        verify_bytes(&data)
    }

    #[test]
    fn an_intact_chain_verifies_and_every_tampering_names_its_line() {
        let lines = journal(6);
        let r = verify(&lines);
        assert_eq!(
            (r.status, r.chained, r.first_bad_line),
            (ChainStatus::Verified, 6, None)
        );
        // One byte of record 2 changed.
        let mut edited = lines.clone();
        edited[1] = edited[1].replacen("\"sigma_mm\":0.5", "\"sigma_mm\":0.4", 1);
        assert_ne!(edited[1], lines[1]);
        let r = verify(&edited);
        assert_eq!((r.status, r.first_bad_line), (ChainStatus::Broken, Some(2)));
        assert_eq!(r.problems[0].kind, ProblemKind::Edited);
        assert_eq!(r.problems.len(), 1, "{:?}", r.problems);
        // Record 2 edited and sealed again: line 3 no longer chains to it.
        let mut resealed = lines.clone();
        resealed[1] = reseal(&edited[1]);
        let r = verify(&resealed);
        assert_eq!(r.first_bad_line, Some(2), "{r:?}");
        assert_eq!(r.problems[0].kind, ProblemKind::Rewritten);
        // Line 3 removed.
        let mut removed = lines.clone();
        removed.remove(2);
        let r = verify(&removed);
        assert_eq!(r.first_bad_line, Some(3), "{r:?}");
        assert_eq!(r.problems[0].kind, ProblemKind::Removed);
        assert!(
            r.problems[0].message.contains("record 3 is missing"),
            "{r:?}"
        );
        // Lines 2 and 3 swapped.
        let mut swapped = lines.clone();
        swapped.swap(1, 2);
        let r = verify(&swapped);
        assert_eq!(r.first_bad_line, Some(2), "{r:?}");
        assert!(
            r.problems
                .iter()
                .any(|p| p.kind == ProblemKind::Reordered && p.line == 3)
        );
        assert!(r.problems.iter().all(|p| p.line <= 3), "{r:?}");
        // A line copied, the first line removed, a line of garbage.
        let mut copied = lines.clone();
        copied.insert(4, lines[1].clone());
        assert_eq!(verify(&copied).problems[0].kind, ProblemKind::Duplicated);
        let r = verify(&lines[1..]);
        assert_eq!(
            (r.first_bad_line, r.problems[0].kind),
            (Some(1), ProblemKind::Removed)
        );
        let mut garbage = lines.clone();
        garbage[3] = "not json".into();
        let r = verify(&garbage);
        assert_eq!(
            (r.first_bad_line, r.problems[0].kind),
            (Some(4), ProblemKind::NotARecord)
        );
        assert_eq!(r.problems.len(), 1, "{r:?}");
    }

    #[test]
    fn a_torn_tail_is_noted_not_blamed_and_a_newer_version_is_named() {
        let lines = journal(2);
        let mut data = lines.join("\n").into_bytes();
        data.extend_from_slice(b"\n{\"v\":2,\"id\":");
        let r = verify_bytes(&data);
        assert_eq!(
            (r.status, r.torn_tail_line),
            (ChainStatus::Verified, Some(3))
        );
        let r = verify_bytes(
            b"{\"v\":3,\"id\":\"a\",\"seq\":1,\"prev_sha256\":null,\"kind\":\"weld\"}\n",
        );
        assert_eq!(r.status, ChainStatus::Broken);
        assert!(r.problems[0].message.contains("journal version 3"), "{r:?}");
        assert_eq!(verify_bytes(b"").status, ChainStatus::Empty);
    }
}
