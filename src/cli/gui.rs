//! `ylgs gui` (and plain `ylgs`): the operator window.

use std::path::{Path, PathBuf};

use anyhow::Context;
use clap::Args;

use crate::ui::{self, StationInfo};

/// `ylgs gui`.
#[derive(Debug, Default, Args)]
#[command(after_help = "Example:\n  ylgs gui --layout layouts/mock-plate.csv --frame-log-s 10")]
pub struct GuiArgs {
    /// Station file (default: the built-in simulated station).
    #[arg(long)]
    station: Option<PathBuf>,
    /// Import this layout CSV at start (as the Layout page would).
    #[arg(long)]
    layout: Option<PathBuf>,
    /// Log the UI frame time (median and worst) every this many seconds.
    #[arg(long)]
    frame_log_s: Option<f64>,
    #[command(flatten)]
    plant: super::plant::PlantFlags,
    /// Open on this page (for scripts/screenshot.sh).
    #[arg(long, hide = true)]
    page: Option<String>,
    /// dark or light (for scripts/screenshot.sh).
    #[arg(long, hide = true, value_parser = ["dark", "light"])]
    theme: Option<String>,
    /// Run the window's evaluation at start (for scripts/screenshot.sh).
    #[arg(long, hide = true)]
    run_eval: bool,
    /// Run the wizard's verification at start (for scripts/screenshot.sh).
    #[arg(long, hide = true)]
    run_verify: bool,
    /// Start the camera wizard's guided capture and take this many views,
    /// then a shaken one (for scripts/screenshot.sh).
    #[arg(long, hide = true)]
    guided_views: Option<usize>,
    #[command(flatten)]
    recording: super::recording::RecordFlags,
    /// Replay this recording (or weld clip) at start, as File ▸ Open
    /// recording… does; the live station runs on behind it.
    #[arg(long, value_name = "FILE.mcap")]
    replay: Option<PathBuf>,
    /// With --replay: go to this frame (for scripts/screenshot.sh).
    #[arg(long, hide = true, requires = "replay")]
    replay_frame: Option<u64>,
}

/// Opens the window on the station.
pub fn run(args: GuiArgs) -> anyhow::Result<()> {
    let has_display = ["DISPLAY", "WAYLAND_DISPLAY", "WAYLAND_SOCKET"]
        .iter()
        .any(|v| std::env::var_os(v).is_some_and(|s| !s.is_empty()));
    if !has_display {
        anyhow::bail!(
            "no display to open the window on (DISPLAY and WAYLAND_DISPLAY are not set); \
             run it in a desktop session, or use `ylgs run --headless`"
        );
    }
    let page = args
        .page
        .map(|p| {
            ui::Tab::from_name(&p).with_context(|| {
                let names: Vec<&str> = ui::Tab::ALL.iter().map(|t| t.name()).collect();
                format!("--page: expected one of {}, found {p:?}", names.join(", "))
            })
        })
        .transpose()?;
    let mut config = super::station_config(args.station.as_deref())?;
    let plant = super::plant::options(&args.plant, &config, args.station.as_deref(), None)?;
    super::plant::apply_flags(&args.plant, &mut config);
    let mut info = StationInfo::probe();
    let cal = crate::calibration::set::CalibrationSet::load(Path::new("calib"), &config);
    let recorder = start_recorder(
        &args.recording,
        &config,
        args.station.as_deref(),
        &cal,
        args.layout.as_deref(),
    )?;
    info.calibration = cal.provenance;
    let (recorder, recorder_thread) = recorder.unzip();
    let shown = ui::run_native(
        info,
        config,
        ui::StartOptions {
            layout: args.layout,
            frame_log_s: args.frame_log_s,
            plant,
            page,
            dark: args.theme.map(|t| t == "dark"),
            run_eval: args.run_eval,
            run_verify: args.run_verify,
            guided_views: args.guided_views,
            recorder,
            replay: args.replay,
            replay_frame: args.replay_frame,
        },
    )
    .map_err(|e| anyhow::anyhow!("{}", without_source_location(&format!("{e:#}"))));
    if let Some(t) = recorder_thread {
        let status = t.finish_within(std::time::Duration::from_secs(10))?;
        if !status.file.is_empty() {
            eprintln!(
                "recorded {} ({} part(s), {} messages, {} dropped)",
                status.file, status.parts, status.messages, status.drops
            );
        }
        if let Some(n) = status.clips {
            eprintln!("{n} weld clip(s) written");
        }
    }
    shown
}

/// The recorder of `ylgs gui --record`, with the station's generated
/// layout (or the `--layout` file it imports) attached.
fn start_recorder(
    flags: &super::recording::RecordFlags,
    config: &crate::config::StationConfig,
    station: Option<&Path>,
    cal: &crate::calibration::set::CalibrationSet,
    layout_file: Option<&Path>,
) -> anyhow::Result<Option<(crate::record::Recorder, crate::record::RecorderThread)>> {
    let mut layout = config.plate.layout.build();
    layout.source = Some(layout.identity());
    let facts = super::recording::SessionFacts {
        station,
        station_name: &config.name,
        cal,
        layout: &layout,
        layout_file,
        scheme: crate::engine::pipeline::Scheme::Ylgs.name(),
        job: None,
        operator: None,
    };
    Ok(match super::recording::options(flags, &facts)? {
        Some(o) => Some(crate::record::start(o)?),
        None => None,
    })
}

/// `text` without the " at /…/file.rs:123:" a windowing library puts in
/// its errors (a path into the cargo registry means nothing to an operator).
fn without_source_location(text: &str) -> String {
    let mut out = String::new();
    let mut rest = text;
    while let Some(at) = rest.find(" at /") {
        let tail = &rest[at + 4..];
        let Some(end) = tail.find(": ") else { break };
        let location = &tail[..end];
        let is_source = location
            .rsplit_once(':')
            .is_some_and(|(file, line)| file.ends_with(".rs") && line.parse::<u32>().is_ok());
        if !is_source {
            out.push_str(&rest[..at + 4]);
            rest = tail;
            continue;
        }
        out.push_str(&rest[..at]);
        out.push_str(": ");
        rest = &tail[end + 2..];
    }
    out.push_str(rest);
    out
}

#[cfg(test)]
mod tests {
    use super::without_source_location;

    #[test]
    fn a_source_location_is_left_out_of_window_errors() {
        let winit = "could not open the window: winit EventLoopError: os error at \
                     /root/.cargo/registry/src/index.crates.io-1949/winit-0.30.13/src/platform_impl/linux/mod.rs:788: \
                     Failed to open connection to X server";
        assert_eq!(
            without_source_location(winit),
            "could not open the window: winit EventLoopError: os error: Failed to open connection to X server"
        );
        let plain = "cannot read /tmp/a at /tmp/b: no such file";
        assert_eq!(without_source_location(plain), plain);
    }
}
