//! `ylgs replay FILE`: the unchanged engine on replay devices fed from a
//! recording (read by streaming), printing the same JSON lines as `ylgs run`.

use std::path::{Path, PathBuf};

use clap::Args;

use crate::config::StationConfig;
use crate::engine::pipeline::{Pipeline, Scheme};
use crate::record::replay::{Header, ReplaySource, Tape};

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

/// The station file a recording carries.
fn station(header: &Header, file: &Path) -> anyhow::Result<StationConfig> {
    let a = header.attachment("station.toml").ok_or_else(|| {
        anyhow::anyhow!(
            "{} has no station.toml attachment: not a ylgs recording",
            file.display()
        )
    })?;
    let text = String::from_utf8(a.data.clone()).map_err(|_| {
        anyhow::anyhow!(
            "{}: its station.toml attachment is not UTF-8",
            file.display()
        )
    })?;
    let name = format!("{} (attached station.toml)", file.display());
    Ok(StationConfig::parse(&text, Path::new(&name))?)
}

/// The calibration files a recording carries, written into `dir`.
fn calibrations(header: &Header, dir: &Path) -> anyhow::Result<()> {
    std::fs::create_dir_all(dir)?;
    for a in &header.attachments {
        if let Some(name) = a.name.strip_prefix("calib/")
            && !name.contains('/')
            && !name.starts_with('.')
        {
            std::fs::write(dir.join(name), &a.data)?;
        }
    }
    Ok(())
}

/// The layout in force when the recording was made.
fn layout(
    header: &Header,
    config: &StationConfig,
    file: &Path,
) -> anyhow::Result<crate::layout::Layout> {
    let s = &header.session;
    if s.get("layout_source").map(String::as_str) != Some("file") {
        let mut l = config.plate.layout.build();
        l.source = Some(l.identity());
        return Ok(l);
    }
    let a = header
        .attachment("layout.csv")
        .ok_or_else(|| anyhow::anyhow!("{} has no layout.csv attachment", file.display()))?;
    let text = String::from_utf8_lossy(&a.data);
    let name = s
        .get("layout_file")
        .cloned()
        .unwrap_or_else(|| "layout.csv".into());
    let (mut l, _) = crate::layout::csv_io::parse_layout(&text, &name).map_err(|issues| {
        let first = issues
            .first()
            .map(|i| format!("line {}: {}", i.line, i.message))
            .unwrap_or_default();
        anyhow::anyhow!(
            "{}: its layout.csv attachment does not read ({first})",
            file.display()
        )
    })?;
    l.source = Some(crate::util::FileIdentity {
        file: name,
        sha256: s.get("layout_sha256").cloned().unwrap_or_default(),
    });
    Ok(l)
}

/// Runs the replay.
pub fn run(args: ReplayArgs) -> anyhow::Result<()> {
    use crate::engine::{self, EngineSetup};
    if let (Some(at), Some(out)) = (args.at, &args.out) {
        return save_frame(&args, at, out);
    }
    let (source, header) = ReplaySource::open(&args.file)?;
    let config = station(&header, &args.file)?;
    let dir = std::env::temp_dir().join(format!("ylgs-replay-calib-{}", std::process::id()));
    calibrations(&header, &dir)?;
    let cal = crate::calibration::set::CalibrationSet::load(&dir, &config);
    let layout = layout(&header, &config, &args.file)?;
    let scheme = header
        .session
        .get("scheme")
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
        },
        Box::new(|| {}),
    )?;
    let t2 = tape.clone();
    let session = super::run::print_session(handle, args.json, None, &move |_| t2.finished())?;
    std::fs::remove_dir_all(&dir).ok();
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
