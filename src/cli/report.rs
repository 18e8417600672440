//! `ylgs report` (and its alias `ylgs layout report`): the per-hole weld
//! report of a journal against a layout, as PDF or CSV (docs/protocols/report.md).

use std::path::PathBuf;

use anyhow::Context;
use clap::Args;

use crate::report::welds::{self, ReportParams};

/// `ylgs report --layout L --journal J [--out report.pdf|report.csv]`.
#[derive(Debug, Args)]
#[command(
    after_help = "Each hole is welded, missing, welded twice or suspect (and why); the PDF draws \
                  the hole map to scale (plate frame) in those colours, the CSV's columns are in \
                  docs/protocols/report.md. A journal of another layout is refused; a broken \
                  chain is reported, marked UNVERIFIED.\n\n\
                  Examples:\n  \
                  ylgs report --layout layouts/mock-plate.csv --journal welds.jsonl --out report.pdf\n  \
                  ylgs report --layout layouts/mock-plate.csv --journal welds.jsonl --out report.csv"
)]
pub struct ReportArgs {
    /// The layout CSV the journal was written against.
    #[arg(long)]
    pub layout: PathBuf,
    /// The weld journal (read, never changed).
    #[arg(long)]
    pub journal: PathBuf,
    /// The report: a `.pdf` or a `.csv` file (default: the CSV on standard
    /// output, the summary on stderr).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// A weld further than this from its hole's centre is suspect, mm.
    #[arg(long, default_value_t = ReportParams::default().far_mm)]
    pub far_mm: f64,
    /// A weld whose tip σ is above this is suspect, mm.
    #[arg(long, default_value_t = ReportParams::default().tolerance_mm)]
    pub tolerance_mm: f64,
    /// Print the summary as JSON (`{"out","verified","counts",…}`; needs --out).
    #[arg(long, requires = "out")]
    pub json: bool,
}

/// The output format, from the file name.
enum Format {
    Pdf,
    Csv,
}

/// Runs `ylgs report`.
pub fn run(a: ReportArgs) -> anyhow::Result<()> {
    let ext = a.out.as_ref().map(|out| {
        out.extension()
            .map(|e| e.to_string_lossy().to_ascii_lowercase())
    });
    let format = match ext {
        None => Format::Csv,
        Some(Some(e)) if e == "pdf" => Format::Pdf,
        Some(Some(e)) if e == "csv" => Format::Csv,
        Some(_) => anyhow::bail!(
            "--out: expected a file name ending in .pdf or .csv, found {}",
            a.out.as_deref().unwrap_or_else(|| "".as_ref()).display()
        ),
    };
    for (name, v) in [("far-mm", a.far_mm), ("tolerance-mm", a.tolerance_mm)] {
        if !(v > 0.0 && v.is_finite()) {
            anyhow::bail!("--{name}: expected a positive number of mm, found {v}");
        }
    }
    let params = ReportParams {
        far_mm: a.far_mm,
        tolerance_mm: a.tolerance_mm,
    };
    let (layout, _) = crate::layout::csv_io::read_layout(&a.layout)?;
    let r = welds::build(&layout, &a.journal, params)?;
    let bytes = match format {
        Format::Pdf => welds::pdf(&r)?,
        Format::Csv => welds::csv(&r)?,
    };
    for why in &r.unverified_because {
        eprintln!("warning: UNVERIFIED: {why}");
    }
    let Some(out) = &a.out else {
        print!("{}", String::from_utf8_lossy(&bytes));
        for line in summary_lines(&r) {
            eprintln!("{line}");
        }
        return Ok(());
    };
    crate::util::write_atomic(out, &bytes)
        .with_context(|| format!("cannot write {}", out.display()))?;
    if a.json {
        let v = serde_json::json!({
            "out": out.display().to_string(),
            "verified": r.verified,
            "unverified_because": r.unverified_because,
            "journal_notes": r.journal_notes,
            "suspect_because": welds::suspect_summary(&r),
            "counts": r.counts,
            "chain": r.chain,
            "layout": r.layout,
            "journal": r.journal,
        });
        println!("{v}");
    } else {
        println!("wrote {}", out.display());
        for line in summary_lines(&r) {
            println!("{line}");
        }
    }
    Ok(())
}

/// The report's summary for a person: the counts, why holes are suspect
/// and what reading the journal set aside.
fn summary_lines(r: &welds::WeldReport) -> Vec<String> {
    let mut lines = vec![welds::summary_line(&r.counts)];
    lines.extend(welds::suspect_summary(r));
    lines.extend(r.journal_notes.iter().map(|n| format!("note: {n}")));
    lines
}
