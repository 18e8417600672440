//! Command line of the `ylgs` binary (clap); the GUI is the default command.
//! This is the binary's edge: errors become one sentence on stderr and a
//! non-zero exit code. Each subcommand lives in its own file with its clap
//! `Args` and a `run`.

use std::io::IsTerminal;
use std::path::Path;
use std::process::ExitCode;

use clap::{CommandFactory, FromArgMatches, Parser, Subcommand};

use crate::config::StationConfig;

mod bench;
mod calib_report;
mod calibrate;
mod dataset;
mod detect;
mod eval;
mod eval_stations;
pub use eval_stations::CHAIN as CALIBRATION_CHAIN;
mod gui;
mod hardware;
mod info;
mod journal;
mod layout;
mod plant;
mod progress;
mod recording;
mod replay;
mod report;
mod run;
mod snapshot;
mod station_setup;
mod verify;

/// YLGS — torch-tip localization station.
#[derive(Debug, Parser)]
#[command(
    name = "ylgs",
    version,
    about,
    after_help = "Each command's --help lists its flags and shows an example.\n\n\
                  Examples:\n  \
                  ylgs                               # the operator window\n  \
                  ylgs run --headless --seconds 10 --json   # the engine without a window\n  \
                  ylgs info                          # what this build and machine provide"
)]
pub struct Cli {
    /// The subcommand; none opens the operator window.
    #[command(subcommand)]
    pub command: Option<Command>,
}

/// The subcommands.
#[derive(Debug, Subcommand)]
pub enum Command {
    /// Open the operator window (the default).
    Gui(gui::GuiArgs),
    /// The engine without a window: tip estimates and events as JSON lines.
    Run(run::RunArgs),
    /// Replay a recording (`run --record`) through the unchanged engine, as `run` prints.
    Replay(replay::ReplayArgs),
    /// Print what this build and machine provide (OpenCV, ONNX Runtime).
    Info(info::InfoArgs),
    /// Per-stage timings (medians) on the simulated station.
    Bench(bench::BenchArgs),
    /// Write a YOLO-format laser-spot dataset rendered by the simulator.
    Dataset(dataset::DatasetArgs),
    /// Device emulators on a pseudo-terminal (for tests and bring-up).
    #[command(
        after_help = "Example:\n  ylgs emulate rangefinder --protocol benewake --link /tmp/rf &"
    )]
    Emulate {
        /// Which emulator.
        #[command(subcommand)]
        what: hardware::EmulateCommand,
    },
    /// Probe a serial device.
    #[command(
        after_help = "Example:\n  ylgs probe rangefinder --port /tmp/rf --protocol benewake --count 20"
    )]
    Probe {
        /// Which device.
        #[command(subcommand)]
        what: hardware::ProbeCommand,
    },
    /// List serial ports and cameras.
    Devices(hardware::DevicesArgs),
    /// Calibrate the camera, rangefinder, galvo, torch tool or plate.
    #[command(
        after_help = "Examples (the five in order on the simulated station, as \
                      scripts/calibrate-sim.sh runs them):\n  \
                      ylgs calibrate camera --sim --views 24 --board 13x7 --square-mm 40 --save\n  \
                      ylgs calibrate range --save\n  \
                      ylgs calibrate galvo --save\n  \
                      ylgs calibrate plate --save\n  \
                      ylgs calibrate tool --save"
    )]
    Calibrate {
        /// Which calibration.
        #[command(subcommand)]
        what: calibrate::CalibrateCommand,
    },
    /// Weld journals: verify the hash chain.
    #[command(after_help = "Example:\n  ylgs journal verify welds.jsonl")]
    Journal {
        /// What to do with the journal.
        #[command(subcommand)]
        what: journal::JournalCommand,
    },
    /// The per-hole weld report of a journal against its layout (PDF or CSV).
    Report(report::ReportArgs),
    /// Tube-sheet layouts: check and generate (the weld report is `ylgs report`).
    #[command(after_help = "Example:\n  ylgs layout check layouts/mock-plate.csv")]
    Layout {
        /// What to do with the layout.
        #[command(subcommand)]
        what: layout::LayoutCommand,
    },
    /// Run a detector on an image file.
    #[command(after_help = "Example:\n  ylgs detect spot --image f.png --json")]
    Detect {
        /// Which detector.
        #[command(subcommand)]
        what: detect::DetectCommand,
    },
    /// The paper's evaluation (Tables 3–5) on the simulated station.
    Eval(eval::EvalArgs),
    /// Save one frame of the simulated station as an image.
    Snapshot(snapshot::SnapshotArgs),
    /// Every station under an MQTT prefix: status, job progress, last weld, alarms.
    Plant(plant::PlantArgs),
}

/// The station file given, or the built-in default.
fn station_config(path: Option<&Path>) -> anyhow::Result<StationConfig> {
    Ok(match path {
        Some(p) => StationConfig::load(p)?,
        None => StationConfig::default_sim()?,
    })
}

/// Entry point used by `main`.
pub fn main() -> ExitCode {
    init_tracing();
    let cli = parse_args(std::env::args_os());
    match run(cli) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => match e.downcast_ref::<journal::ExitWith>() {
            Some(x) => {
                if !x.printed {
                    eprintln!("ylgs: {}", x.message);
                }
                ExitCode::from(x.code)
            }
            None => {
                let error: &(dyn std::error::Error + 'static) = e.as_ref();
                eprintln!("ylgs: {}", crate::util::Chain(error));
                ExitCode::FAILURE
            }
        },
    }
}

/// Parses the command line, or prints clap's message and exits. A
/// subcommand that does not exist is suggested another only when it is a
/// likely typo of it (`ylgs repot`: `report`), not for a name merely alike
/// (`ylgs replay` is not `plant`).
fn parse_args<I, T>(args: I) -> Cli
where
    I: IntoIterator<Item = T>,
    T: Into<std::ffi::OsString> + Clone,
{
    let mut cmd = Cli::command();
    let parsed = cmd
        .try_get_matches_from_mut(args)
        .and_then(|mut m| Cli::from_arg_matches_mut(&mut m));
    match parsed {
        Ok(cli) => cli,
        Err(e) => without_far_suggestion(e, &mut cmd).exit(),
    }
}

/// `e` without its "a similar subcommand exists" tip when the suggestion is
/// more than a typo away from what was typed.
fn without_far_suggestion(e: clap::Error, cmd: &mut clap::Command) -> clap::Error {
    use clap::error::{ContextKind, ContextValue, ErrorKind};
    if e.kind() != ErrorKind::InvalidSubcommand {
        return e;
    }
    let typed = match e.get(ContextKind::InvalidSubcommand) {
        Some(ContextValue::String(s)) => s.clone(),
        _ => return e,
    };
    let near = match e.get(ContextKind::SuggestedSubcommand) {
        Some(ContextValue::String(s)) => is_typo_of(&typed, s),
        Some(ContextValue::Strings(v)) => v.iter().any(|s| is_typo_of(&typed, s)),
        _ => return e,
    };
    if near {
        return e;
    }
    let mut plain = clap::Error::new(ErrorKind::InvalidSubcommand).with_cmd(cmd);
    plain.insert(ContextKind::InvalidSubcommand, ContextValue::String(typed));
    if let Some(usage) = e.get(ContextKind::Usage) {
        plain.insert(ContextKind::Usage, usage.clone());
    }
    plain
}

/// `typed` is at most two edits (or one per three letters) from `name`.
fn is_typo_of(typed: &str, name: &str) -> bool {
    let a: Vec<char> = typed.chars().collect();
    let b: Vec<char> = name.chars().collect();
    let mut row: Vec<usize> = (0..=b.len()).collect();
    for (i, ca) in a.iter().enumerate() {
        let mut prev = row[0];
        row[0] = i + 1;
        for (j, cb) in b.iter().enumerate() {
            let here = row[j + 1];
            row[j + 1] = (prev + usize::from(ca != cb)).min(row[j] + 1).min(here + 1);
            prev = here;
        }
    }
    let distance = row[b.len()];
    distance <= 2.min(b.len().max(a.len()) / 3).max(1)
}

fn init_tracing() {
    let filter = tracing_subscriber::EnvFilter::try_from_default_env()
        .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("warn,ylgs=info"));
    // A second initialisation (tests) is harmless: keep the first.
    // Colour only on a terminal: a log redirected to a file stays plain text.
    tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_ansi(std::io::stderr().is_terminal())
        .with_writer(progress::log_writer)
        .try_init()
        .ok();
}

/// Runs one parsed command line.
pub fn run(cli: Cli) -> anyhow::Result<()> {
    match cli.command.unwrap_or(Command::Gui(gui::GuiArgs::default())) {
        Command::Gui(args) => gui::run(args),
        Command::Run(args) => run::run(args),
        Command::Replay(args) => replay::run(args),
        Command::Info(args) => info::run(args),
        Command::Bench(args) => bench::run(args),
        Command::Dataset(args) => dataset::run(args),
        Command::Detect { what } => detect::run(what),
        Command::Layout { what } => layout::run(what),
        Command::Journal { what } => journal::run(what),
        Command::Report(args) => report::run(args),
        Command::Calibrate { what } => calibrate::calibrate(what),
        Command::Emulate { what } => hardware::emulate(what),
        Command::Probe { what } => hardware::probe(what),
        Command::Devices(args) => hardware::devices(args),
        Command::Eval(args) => eval::run(args),
        Command::Snapshot(args) => snapshot::run(args),
        Command::Plant(args) => plant::plant(args),
    }
}

/// Prints `value` as one JSON line, or runs `text` for the human form.
fn print_json_or(json: bool, value: &serde_json::Value, text: impl FnOnce()) -> anyhow::Result<()> {
    if json {
        println!("{}", serde_json::to_string(value)?);
    } else {
        text();
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use clap::CommandFactory;

    use super::Cli;

    /// Every flag of `cmd` and its subcommands has help, and every command
    /// that runs something shows an example.
    fn check(cmd: &clap::Command, path: &str, problems: &mut Vec<String>) {
        for arg in cmd.get_arguments() {
            let id = arg.get_id().as_str();
            if !matches!(id, "help" | "version") && arg.get_help().is_none() {
                problems.push(format!("{path} --{id}: no help"));
            }
        }
        let subs: Vec<_> = cmd
            .get_subcommands()
            .filter(|s| s.get_name() != "help")
            .collect();
        if subs.is_empty() {
            let example = cmd
                .get_after_help()
                .is_some_and(|h| h.to_string().contains("Example"));
            if !example {
                problems.push(format!("{path}: no example in --help"));
            }
        }
        for s in subs {
            check(s, &format!("{path} {}", s.get_name()), problems);
        }
    }

    #[test]
    fn every_flag_has_help_and_every_command_an_example() {
        let mut cli = Cli::command();
        cli.build();
        cli.clone().debug_assert();
        let mut problems = Vec::new();
        for s in cli.get_subcommands().filter(|s| s.get_name() != "help") {
            check(s, &format!("ylgs {}", s.get_name()), &mut problems);
        }
        assert!(problems.is_empty(), "{}", problems.join("\n"));
    }
}
