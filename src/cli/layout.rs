//! `ylgs layout check|generate`: tube-sheet layouts (and `ylgs layout
//! report`, an alias of `ylgs report`).

use std::path::{Path, PathBuf};

use anyhow::Context;
use clap::Subcommand;

use crate::layout::{Layout, csv_io, generate};

/// `ylgs layout …`.
#[derive(Debug, Subcommand)]
pub enum LayoutCommand {
    /// Check a layout CSV (problems by line and column); exit 1 on errors.
    #[command(after_help = "Example:\n  ylgs layout check layouts/hx-1000.csv --json")]
    Check {
        /// The layout CSV.
        file: PathBuf,
        /// Print `{"holes","errors":[{"line","column","message"}],"warnings":[…]}` instead of text.
        #[arg(long)]
        json: bool,
    },
    /// Write a generated layout as CSV (mm).
    #[command(
        after_help = "Example:\n  ylgs layout generate rings --rings 5 --pitch 45 --out plate.csv\n  \
                            ylgs layout generate triangular --radius 500 --pitch 25 --out hx.csv"
    )]
    Generate {
        #[command(subcommand)]
        kind: GenerateKind,
        /// Output CSV (default: standard output).
        #[arg(long, global = true)]
        out: Option<PathBuf>,
    },
    /// The weld report: an alias of `ylgs report` (the same arguments and
    /// output), kept for scripts written for it.
    #[command(hide = true)]
    Report(super::report::ReportArgs),
}

/// Layout generators.
#[derive(Debug, Subcommand)]
pub enum GenerateKind {
    /// Concentric rings around a centre hole (the paper's mock plate).
    #[command(
        after_help = "Example (the simulated station's plate, layouts/mock-plate.csv):\n  \
                            ylgs layout generate rings --rings 5 --pitch 45 --diameter 19 --out plate.csv"
    )]
    Rings {
        /// Rings around the centre hole.
        #[arg(long, default_value_t = 5)]
        rings: usize,
        /// Distance between rings, mm.
        #[arg(long, default_value_t = 45.0)]
        pitch: f64,
        /// Hole diameter, mm.
        #[arg(long, default_value_t = 19.0)]
        diameter: f64,
    },
    /// Square pitch inside a circle.
    #[command(
        after_help = "Example:\n  ylgs layout generate square --radius 400 --pitch 32 --out square.csv"
    )]
    Square(GridArgs),
    /// Triangular (60°) pitch inside a circle.
    #[command(
        after_help = "Example (the 1 015-hole sheet of layouts/hx-1000.csv):\n  \
                            ylgs layout generate triangular --radius 427 --pitch 25 --out hx.csv"
    )]
    Triangular(GridArgs),
}

/// A pitch grid inside a bounding circle.
#[derive(Debug, clap::Args)]
pub struct GridArgs {
    /// Radius of the bounding circle, mm.
    #[arg(long)]
    radius: f64,
    /// Centre-to-centre distance of neighbouring holes, mm.
    #[arg(long)]
    pitch: f64,
    /// Hole diameter, mm.
    #[arg(long, default_value_t = 19.0)]
    diameter: f64,
}

/// Runs one layout command.
pub fn run(what: LayoutCommand) -> anyhow::Result<()> {
    match what {
        LayoutCommand::Check { file, json } => check(&file, json),
        LayoutCommand::Generate { kind, out } => {
            let l = generated(&kind)?;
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
        LayoutCommand::Report(args) => super::report::run(args),
    }
}

/// `ylgs layout check`.
fn check(file: &Path, json: bool) -> anyhow::Result<()> {
    // A file that cannot be opened is one sentence, not a report of 0 holes.
    std::fs::read(file).with_context(|| format!("cannot read the layout {}", file.display()))?;
    let report = csv_io::check(file);
    if json {
        println!("{}", serde_json::to_string(&report)?);
    } else {
        println!("{}: {} holes", file.display(), report.holes);
        for (kind, list) in [("error", &report.errors), ("warning", &report.warnings)] {
            for e in list {
                match e.column {
                    Some(c) => println!("{kind}: line {}, column {c}: {}", e.line, e.message),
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

/// The layout `kind` describes, its sizes checked.
fn generated(kind: &GenerateKind) -> anyhow::Result<Layout> {
    let positive = |name: &str, v: f64| {
        if v > 0.0 && v.is_finite() {
            Ok(())
        } else {
            Err(anyhow::anyhow!(
                "--{name}: expected a positive number of mm, found {v}"
            ))
        }
    };
    Ok(match kind {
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
    })
}
