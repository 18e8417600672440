//! `ylgs layout check|generate|report`: tube-sheet layouts and the weld report.

use std::path::PathBuf;

use anyhow::Context;
use clap::Subcommand;

/// `ylgs layout …`.
#[derive(Debug, Subcommand)]
pub enum LayoutCommand {
    /// Check a layout CSV: `{"holes","errors":[{"line","column","message"}],"warnings"}`; exit 1 on errors.
    Check {
        file: PathBuf,
        #[arg(long)]
        json: bool,
    },
    /// Write a generated layout as CSV.
    Generate {
        #[command(subcommand)]
        kind: GenerateKind,
        #[arg(long, global = true)]
        out: Option<PathBuf>,
    },
    /// Export the weld report (CSV, one row per hole) from a weld journal.
    Report {
        #[arg(long)]
        layout: PathBuf,
        #[arg(long)]
        journal: PathBuf,
        /// Output CSV (default: standard output).
        #[arg(long)]
        out: Option<PathBuf>,
    },
}

/// Layout generators.
#[derive(Debug, Subcommand)]
pub enum GenerateKind {
    /// Concentric rings around a centre hole (the paper's mock plate).
    Rings {
        #[arg(long, default_value_t = 5)]
        rings: usize,
        #[arg(long, default_value_t = 45.0)]
        pitch: f64,
        #[arg(long, default_value_t = 19.0)]
        diameter: f64,
    },
    /// Square pitch inside a circle.
    Square(GridArgs),
    /// Triangular (60°) pitch inside a circle.
    Triangular(GridArgs),
}

/// A pitch grid inside a bounding circle.
#[derive(Debug, clap::Args)]
pub struct GridArgs {
    #[arg(long)]
    radius: f64,
    #[arg(long)]
    pitch: f64,
    #[arg(long, default_value_t = 19.0)]
    diameter: f64,
}

/// Runs one layout command.
pub fn run(what: LayoutCommand) -> anyhow::Result<()> {
    use crate::layout::{csv_io, generate, journal};
    match what {
        LayoutCommand::Check { file, json } => {
            let report = csv_io::check(&file);
            if json {
                println!("{}", serde_json::to_string(&report)?);
            } else {
                println!("{}: {} holes", file.display(), report.holes);
                for (kind, list) in [("error", &report.errors), ("warning", &report.warnings)] {
                    for e in list {
                        match e.column {
                            Some(c) => {
                                println!("{kind}: line {}, column {c}: {}", e.line, e.message)
                            }
                            None => println!("{kind}: line {}: {}", e.line, e.message),
                        }
                    }
                }
            }
            if report.errors.is_empty() {
                Ok(())
            } else {
                Err(anyhow::anyhow!(
                    "{}: {} error(s) in the layout",
                    file.display(),
                    report.errors.len()
                ))
            }
        }
        LayoutCommand::Generate { kind, out } => {
            let positive = |name: &str, v: f64| {
                if v > 0.0 && v.is_finite() {
                    Ok(())
                } else {
                    Err(anyhow::anyhow!(
                        "--{name}: expected a positive number of mm, found {v}"
                    ))
                }
            };
            let l = match &kind {
                &GenerateKind::Rings {
                    rings,
                    pitch,
                    diameter,
                } => {
                    positive("pitch", pitch)?;
                    positive("diameter", diameter)?;
                    generate::circular_rings(rings, pitch, diameter)
                }
                GenerateKind::Square(g) | GenerateKind::Triangular(g) => {
                    positive("radius", g.radius)?;
                    positive("pitch", g.pitch)?;
                    positive("diameter", g.diameter)?;
                    if matches!(kind, GenerateKind::Square(_)) {
                        generate::square_pitch(g.radius, g.pitch, g.diameter)
                    } else {
                        generate::triangular_pitch(g.radius, g.pitch, g.diameter)
                    }
                }
            };
            let bytes = csv_io::layout_csv(&l)?;
            match out {
                Some(p) => {
                    crate::util::write_atomic(&p, &bytes)
                        .with_context(|| format!("cannot write {}", p.display()))?;
                    eprintln!("wrote {} holes to {}", l.holes.len(), p.display());
                }
                None => print!("{}", String::from_utf8_lossy(&bytes)),
            }
            Ok(())
        }
        LayoutCommand::Report {
            layout,
            journal,
            out,
        } => {
            let (l, _) = csv_io::read_layout(&layout)?;
            if !journal.is_file() {
                anyhow::bail!("weld journal {} does not exist", journal.display());
            }
            let (j, replay) = journal::Journal::open(&journal)?;
            for m in replay.messages(&journal) {
                eprintln!("warning: {m}");
            }
            let csv = j.report_csv(&l)?;
            match out {
                Some(p) => crate::util::write_atomic(&p, &csv)
                    .with_context(|| format!("cannot write {}", p.display()))?,
                None => print!("{}", String::from_utf8_lossy(&csv)),
            }
            Ok(())
        }
    }
}
