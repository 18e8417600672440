//! `ylgs journal verify`: checks a weld journal's hash chain and names the
//! first line that was edited, removed, inserted or reordered; and the
//! journal-record flags of `ylgs run` (job, operator, layout).

use std::path::{Path, PathBuf};

use anyhow::Context;
use clap::{Args, Subcommand};

use crate::layout::Layout;
use crate::layout::journal::{self, ChainStatus, Journal, RecordContext};

/// `ylgs journal …`.
#[derive(Debug, Subcommand)]
pub enum JournalCommand {
    /// Verify a weld journal's hash chain. Exit 0: intact; 1: a line was
    /// edited, removed, inserted or reordered (the first is named); 2: only
    /// version-1 (unchained) records, nothing to verify.
    #[command(after_help = "Example:\n  ylgs journal verify welds.jsonl --json")]
    Verify(VerifyArgs),
}

/// `ylgs journal verify FILE [--json]`.
#[derive(Debug, Args)]
pub struct VerifyArgs {
    /// The journal (JSON Lines).
    pub file: PathBuf,
    /// Print the report as JSON (`status`, `first_bad_line`, `problems`, …).
    #[arg(long)]
    pub json: bool,
}

/// What a command line asks of the journal records of a run.
#[derive(Debug, Args)]
pub struct RecordArgs {
    /// Append welds to this journal (JSON Lines; `ylgs journal verify`,
    /// `ylgs report` reads it). One refused when it
    /// holds welds of another layout.
    #[arg(long)]
    pub journal: Option<PathBuf>,
    /// Work on this layout CSV (default: the station file's generated layout).
    #[arg(long)]
    pub layout: Option<PathBuf>,
    /// The job, recorded with every weld.
    #[arg(long)]
    pub job: Option<String>,
    /// The operator, recorded with every weld.
    #[arg(long)]
    pub operator: Option<String>,
}

/// A journal command failed with this exit code.
#[derive(Debug, thiserror::Error)]
#[error("{message}")]
pub struct ExitWith {
    /// The process's exit code.
    pub code: u8,
    /// The failure in one sentence.
    pub message: String,
    /// The command already printed `message` (on standard output), so the
    /// error edge does not print it again on stderr.
    pub printed: bool,
}

/// Runs `ylgs journal …`.
pub fn run(what: JournalCommand) -> anyhow::Result<()> {
    match what {
        JournalCommand::Verify(a) => verify(&a.file, a.json),
    }
}

fn verify(file: &Path, json: bool) -> anyhow::Result<()> {
    let data = std::fs::read(file)
        .with_context(|| format!("cannot read the weld journal {}", file.display()))?;
    let report = journal::verify_bytes(&data);
    let name = file.display().to_string();
    if json {
        let mut v = serde_json::to_value(&report)?;
        v["file"] = name.clone().into();
        println!("{v}");
    } else {
        println!("{}", report.summary(&name));
        for p in report.problems.iter().skip(1) {
            println!("  also: {}", p.message);
        }
        if let Some(l) = report.torn_tail_line {
            println!(
                "  note: line {l} was cut off mid-write (power loss?); it is not part of the chain"
            );
        }
    }
    match report.status {
        ChainStatus::Verified | ChainStatus::Empty => Ok(()),
        // The text form has printed the summary; the JSON form has not.
        ChainStatus::Broken => Err(ExitWith {
            code: 1,
            message: report.summary(&name),
            printed: !json,
        }
        .into()),
        ChainStatus::Unchained => Err(ExitWith {
            code: 2,
            message: report.summary(&name),
            printed: !json,
        }
        .into()),
    }
}

/// The layout a run works on: the file given, or the station's generated
/// one (named by its CSV's hash).
pub fn run_layout(args: &RecordArgs, generated: Layout) -> anyhow::Result<Layout> {
    let Some(path) = &args.layout else {
        let mut l = generated;
        l.source = Some(l.identity());
        return Ok(l);
    };
    let (layout, warnings) = crate::layout::csv_io::read_layout(path)?;
    for w in warnings {
        eprintln!(
            "warning: {}: line {}: {}",
            path.display(),
            w.line,
            w.message
        );
    }
    Ok(layout)
}

/// Opens the run's journal, refusing one that holds welds of another layout.
pub fn open_for(path: &Path, layout: &Layout) -> anyhow::Result<Journal> {
    let (j, report) = Journal::open(path)?;
    for m in report.messages(path) {
        eprintln!("{m}");
    }
    let id = layout.identity();
    if let Some((line, other)) = j.contents().other_layout(&id) {
        anyhow::bail!(
            "weld journal {} (line {line}) holds welds of layout {} (sha256 {}), not of {} (sha256 {}); \
             use another journal for this layout",
            path.display(),
            other.file,
            other.sha256,
            id.file,
            id.sha256
        );
    }
    Ok(j)
}

/// The record context of a run: job and operator.
pub fn record_context(args: &RecordArgs) -> RecordContext {
    RecordContext {
        job: args.job.clone(),
        operator: args.operator.clone(),
        recording: None,
    }
}
