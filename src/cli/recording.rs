//! `--record FILE.mcap` of `ylgs run` (and `ylgs gui`): the recorder's
//! options from the command line — rotation, the station file, the
//! calibrations in force and the layout attached, the session's facts;
//! `--weld-clips DIR` and the clips' length.

use std::path::{Path, PathBuf};

use clap::Args;

use crate::calibration::set::CalibrationSet;
use crate::layout::Layout;
use crate::record::clips::ClipOptions;
use crate::record::{Attachment, RecordOptions};

/// The recording flags.
#[derive(Debug, Clone, Default, Args)]
pub struct RecordFlags {
    /// Record the session into this MCAP file (docs/protocols/recording.md):
    /// camera frames as foxglove.CompressedImage, device calls, estimates,
    /// detections and events; replay it with `ylgs replay FILE`.
    #[arg(long, value_name = "FILE.mcap")]
    pub record: Option<PathBuf>,
    /// Start a new part (`FILE-001.mcap`, …) once a part reaches this many MB.
    #[arg(long, value_name = "MB", requires = "record")]
    pub record_max_mb: Option<f64>,
    /// Start a new part after this many seconds of station time.
    #[arg(long, value_name = "S", requires = "record")]
    pub record_split_s: Option<f64>,
    /// Write an MCAP clip of each weld into this folder (the seconds
    /// around its arc start; the journal record names the clip and its
    /// SHA-256); replay one with `ylgs replay CLIP`.
    #[arg(long, value_name = "DIR")]
    pub weld_clips: Option<PathBuf>,
    /// Seconds of station time a weld clip keeps before the arc start.
    #[arg(long, value_name = "S", default_value_t = 2.0, requires = "weld_clips")]
    pub clip_before_s: f64,
    /// Seconds of station time a weld clip keeps after the arc start.
    #[arg(long, value_name = "S", default_value_t = 1.0, requires = "weld_clips")]
    pub clip_after_s: f64,
}

/// What a recording attaches and says about its session.
pub struct SessionFacts<'a> {
    /// The station file given, if any (the built-in station otherwise).
    pub station: Option<&'a Path>,
    /// The station's name.
    pub station_name: &'a str,
    /// The calibrations in force.
    pub cal: &'a CalibrationSet,
    /// The layout in force, and the file it was read from (none: generated).
    pub layout: &'a Layout,
    /// The layout file given, if any.
    pub layout_file: Option<&'a Path>,
    /// The scheme at start.
    pub scheme: &'a str,
    /// Job and operator, if given.
    pub job: Option<&'a str>,
    /// The operator.
    pub operator: Option<&'a str>,
}

fn read(path: &Path, what: &str) -> anyhow::Result<Vec<u8>> {
    std::fs::read(path).map_err(|e| {
        anyhow::anyhow!(
            "cannot read the {what} {} to attach it to the recording: {e}",
            path.display(),
            e = crate::util::Chain(&e)
        )
    })
}

fn media_type(path: &Path) -> &'static str {
    match path.extension().and_then(|e| e.to_str()) {
        Some("toml") => "application/toml",
        Some("yaml" | "yml") => "application/yaml",
        Some("csv") => "text/csv",
        _ => "application/octet-stream",
    }
}

/// The weld clips' options, or `None` without `--weld-clips`.
fn clip_options(flags: &RecordFlags) -> anyhow::Result<Option<ClipOptions>> {
    let Some(dir) = &flags.weld_clips else {
        return Ok(None);
    };
    let secs = |v: f64, flag: &str| -> anyhow::Result<std::time::Duration> {
        if !(0.0..=60.0).contains(&v) {
            anyhow::bail!("{flag}: expected seconds from 0 to 60, found {v}");
        }
        Ok(std::time::Duration::from_secs_f64(v))
    };
    Ok(Some(ClipOptions {
        dir: dir.clone(),
        before: secs(flags.clip_before_s, "--clip-before-s")?,
        after: secs(flags.clip_after_s, "--clip-after-s")?,
    }))
}

/// The recorder's options, or `None` without `--record` and `--weld-clips`.
pub fn options(flags: &RecordFlags, facts: &SessionFacts) -> anyhow::Result<Option<RecordOptions>> {
    let clips = clip_options(flags)?;
    if flags.record.is_none() && clips.is_none() {
        return Ok(None);
    }
    let positive = |v: Option<f64>, flag: &str| -> anyhow::Result<Option<f64>> {
        match v {
            Some(x) if !(x > 0.0 && x.is_finite()) => {
                anyhow::bail!("{flag}: expected a positive number, found {x}")
            }
            other => Ok(other),
        }
    };
    let max_mb = positive(flags.record_max_mb, "--record-max-mb")?;
    let split_s = positive(flags.record_split_s, "--record-split-s")?;
    let station = match facts.station {
        Some(p) => read(p, "station file")?,
        None => crate::config::DEFAULT_SIM_TOML.as_bytes().to_vec(),
    };
    let mut attachments = vec![Attachment {
        name: "station.toml".into(),
        media_type: "application/toml".into(),
        data: station,
    }];
    for p in &facts.cal.provenance {
        if let Some(file) = &p.file {
            let name = p
                .expected
                .file_name()
                .map(|n| n.to_string_lossy().into_owned())
                .unwrap_or_default();
            attachments.push(Attachment {
                name: format!("calib/{name}"),
                media_type: media_type(file).into(),
                data: read(file, "calibration file")?,
            });
        }
    }
    let (layout_bytes, layout_source) = match facts.layout_file {
        Some(p) => (read(p, "layout")?, "file"),
        None => (
            crate::layout::csv_io::layout_csv(facts.layout)?,
            "generated",
        ),
    };
    attachments.push(Attachment {
        name: "layout.csv".into(),
        media_type: "text/csv".into(),
        data: layout_bytes,
    });
    let id = facts.layout.identity();
    let mut session = vec![
        (
            "ylgs_version".to_owned(),
            env!("CARGO_PKG_VERSION").to_owned(),
        ),
        ("station".to_owned(), facts.station_name.to_owned()),
        ("scheme".to_owned(), facts.scheme.to_owned()),
        ("layout_source".to_owned(), layout_source.to_owned()),
        ("layout_file".to_owned(), id.file.clone()),
        ("layout_sha256".to_owned(), id.sha256.clone()),
        (
            "started_utc".to_owned(),
            humantime::format_rfc3339_seconds(std::time::SystemTime::now()).to_string(),
        ),
    ];
    for (k, v) in [("job", facts.job), ("operator", facts.operator)] {
        if let Some(v) = v {
            session.push((k.to_owned(), v.to_owned()));
        }
    }
    Ok(Some(RecordOptions {
        path: flags.record.clone(),
        max_bytes: max_mb.map(|mb| (mb * 1e6) as u64),
        split_ns: split_s.map(|s| (s * 1e9) as u64),
        attachments,
        session,
        clips,
    }))
}
