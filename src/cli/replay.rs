//! `ylgs replay FILE`: the unchanged engine on replay devices fed from a
//! recording (read by streaming), printing the same JSON lines as `ylgs run`.

use std::path::{Path, PathBuf};

use clap::Args;

use crate::engine::pipeline::{Pipeline, Scheme};
use crate::record::replay::{ReplaySource, Tape};
use crate::record::session::ReplaySession;

/// `ylgs replay`.
#[derive(Debug, Args)]
#[command(after_help = "Example:\n  \
                        ylgs run --headless --fast --seconds 30 --record s.mcap --json > live.jsonl\n  \
                        ylgs replay s.mcap --json --fast > replay.jsonl   # the same weld_recorded holes\n  \
                        ylgs replay s.mcap --at 12.5 --out frame.png     # the frame at 12.5 s")]
pub struct ReplayArgs {
    /// The recording (its later parts, `FILE-001.mcap`, …, follow on).
    file: PathBuf,
    /// Print one JSON object per line, as `ylgs run --json` does.
    #[arg(long)]
    json: bool,
    /// Play as fast as the engine goes (default: at the recorded pace).
    #[arg(long)]
    fast: bool,
    /// Instead of replaying: save the first frame at or after this station
    /// time, s, to --out (no engine runs).
    #[arg(long, value_name = "S", requires = "out")]
    at: Option<f64>,
    /// The image file of --at (PNG, JPEG, … by its extension).
    #[arg(long, value_name = "FILE", requires = "at")]
    out: Option<PathBuf>,
}

/// `--at S --out FILE`: the recorded frame at a station time, as an image.
fn save_frame(args: &ReplayArgs, at: f64, out: &Path) -> anyhow::Result<()> {
    use crate::devices::Camera;
    if !(at >= 0.0 && at.is_finite()) {
        anyhow::bail!("--at: expected a station time in seconds, 0 or more, found {at}");
    }
    let (source, header) = ReplaySource::open(&args.file)?;
    let tape = Tape::new(source);
    let (mut camera, _, _) = tape.devices(&header.devices, false);
    let wanted = std::time::Duration::from_secs_f64(at);
    loop {
        if tape.finished() {
            anyhow::bail!(
                "{} has no frame at or after {at} s (its last is before)",
                args.file.display()
            );
        }
        match camera.next_frame(std::time::Duration::from_millis(1)) {
            Ok(f) if f.timestamp >= wanted => {
                crate::vision::image_io::write_image(out, &f.image)?;
                println!(
                    "{}",
                    serde_json::json!({"frame": f.seq, "at_s": f.timestamp.as_secs_f64(),
                                       "out": out.display().to_string()})
                );
                return Ok(());
            }
            _ => {}
        }
    }
}

/// Runs the replay.
pub fn run(args: ReplayArgs) -> anyhow::Result<()> {
    use crate::engine::{self, EngineSetup};
    if let (Some(at), Some(out)) = (args.at, &args.out) {
        return save_frame(&args, at, out);
    }
    let ReplaySession {
        source,
        header,
        config,
        calib_dir: dir,
        layout,
        scheme,
    } = ReplaySession::open(&args.file)?;
    let cal = crate::calibration::set::CalibrationSet::load(&dir, &config);
    ReplaySession::remove_calibrations(&dir);
    let scheme = scheme
        .and_then(|n| Scheme::ALL.into_iter().find(|s| s.name() == n))
        .unwrap_or(Scheme::Ylgs);
    let tape = Tape::new(source);
    let (camera, galvo, rangefinder) = tape.devices(&header.devices, !args.fast);
    let station = crate::station::Station {
        config: config.clone(),
        camera: Box::new(camera),
        galvo: Box::new(galvo),
        rangefinder: Box::new(rangefinder),
    };
    let pipeline = Pipeline::new(&config, cal).map_err(anyhow::Error::msg)?;
    let t3 = tape.clone();
    let handle = engine::start_with(
        station,
        EngineSetup {
            pipeline,
            scheme,
            layout: Some(layout),
            journal: None,
            calib_dir: dir.clone(),
            sim_technician: None,
            record: crate::layout::journal::RecordContext {
                job: header.session.get("job").cloned(),
                operator: header.session.get("operator").cloned(),
                recording: Some(args.file.display().to_string()),
            },
            recorder: None,
            command_source: Some(Box::new(move || {
                t3.commands_before_next_frame()
                    .iter()
                    .filter_map(|b| serde_json::from_slice(b).ok())
                    .filter_map(|v| engine::Command::from_recorded(&v))
                    .collect()
            })),
            replay: None,
        },
        Box::new(|| {}),
    )?;
    let t2 = tape.clone();
    let session = super::run::print_session(handle, args.json, None, &move |_| t2.finished())?;
    let report = tape.report();
    let mut summary = serde_json::json!({
        "event": "summary",
        "seconds": session.last_t,
        "replay": {
            "file": args.file.display().to_string(),
            "frames": tape.frames(),
            "messages": report.messages,
            "parts": report.parts,
            "desyncs": report.desyncs,
            "problem": report.problem,
        },
    });
    session.summarize(&mut summary, false);
    println!("{summary}");
    if let Some(p) = &report.problem {
        eprintln!("warning: {p}");
    }
    Ok(())
}
