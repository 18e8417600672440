//! Command line of the `ylgs` binary (clap); the GUI is the default command.
//! This is the binary's edge: errors become one sentence on stderr and a
//! non-zero exit code.

use std::process::ExitCode;

use clap::{Parser, Subcommand};

use crate::ui::{self, StationInfo};

/// YLGS — torch-tip localization station.
#[derive(Debug, Parser)]
#[command(name = "ylgs", version, about)]
pub struct Cli {
    #[command(subcommand)]
    pub command: Option<Command>,
}

/// The subcommands.
#[derive(Debug, Subcommand)]
pub enum Command {
    /// Open the operator window (the default).
    Gui,
    /// Print what this build and machine provide (OpenCV, ONNX Runtime).
    Info {
        /// Print JSON instead of text.
        #[arg(long)]
        json: bool,
    },
}

/// Entry point used by `main`.
pub fn main() -> ExitCode {
    init_tracing();
    let cli = Cli::parse();
    match run(cli) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("ylgs: {e:#}");
            ExitCode::FAILURE
        }
    }
}

fn init_tracing() {
    let filter = tracing_subscriber::EnvFilter::try_from_default_env()
        .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("warn,ylgs=info"));
    // A second initialisation (tests) is harmless: keep the first.
    let _ = tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(std::io::stderr)
        .try_init();
}

/// Runs one parsed command line.
pub fn run(cli: Cli) -> anyhow::Result<()> {
    match cli.command.unwrap_or(Command::Gui) {
        Command::Gui => ui::run_native(StationInfo::probe()),
        Command::Info { json } => {
            let info = StationInfo::probe();
            if json {
                println!("{}", serde_json::to_string_pretty(&info)?);
            } else {
                for line in info.lines() {
                    println!("{line}");
                }
            }
            Ok(())
        }
    }
}
