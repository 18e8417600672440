//! What a replay needs besides the recorded calls, from the recording's
//! own attachments and metadata: the station file, the calibrations in
//! force (written into a private temporary folder), the layout in force and
//! the scheme at its start. `ylgs replay` and the window's replay open a
//! recording through [`ReplaySession::open`].

use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};

use super::RecordError;
use super::replay::{Header, ReplaySource};
use crate::config::StationConfig;
use crate::layout::Layout;

/// A recording opened for replay.
pub struct ReplaySession {
    /// The recording, read up to its first message.
    pub source: ReplaySource,
    /// Its attachments and metadata.
    pub header: Header,
    /// The station file it carries.
    pub config: StationConfig,
    /// The folder its calibration files were written into (remove it with
    /// [`ReplaySession::remove_calibrations`] once they are loaded).
    pub calib_dir: PathBuf,
    /// The layout in force when it was made.
    pub layout: Layout,
    /// The scheme at its start, by name (`ylgs`, `aruco`, …), if it says.
    pub scheme: Option<String>,
}

/// Temporary folders made by this process, numbered.
static FOLDERS: AtomicU64 = AtomicU64::new(0);

impl ReplaySession {
    /// Opens a recording and writes its calibrations into a fresh
    /// temporary folder.
    pub fn open(file: &Path) -> Result<Self, RecordError> {
        let (source, header) = ReplaySource::open(file)?;
        let config = station(&header, file)?;
        let n = FOLDERS.fetch_add(1, Ordering::Relaxed);
        let calib_dir =
            std::env::temp_dir().join(format!("ylgs-replay-calib-{}-{n}", std::process::id()));
        calibrations(&header, &calib_dir)?;
        let layout = layout(&header, &config, file)?;
        let scheme = header.session.get("scheme").cloned();
        Ok(Self {
            source,
            header,
            config,
            calib_dir,
            layout,
            scheme,
        })
    }

    /// Removes the calibrations' temporary folder.
    pub fn remove_calibrations(dir: &Path) {
        // Already gone, or never made: nothing to clean.
        std::fs::remove_dir_all(dir).ok();
    }
}

fn invalid(file: &Path, message: String) -> RecordError {
    RecordError::Invalid {
        path: file.to_path_buf(),
        message,
    }
}

/// The station file a recording carries.
fn station(header: &Header, file: &Path) -> Result<StationConfig, RecordError> {
    let a = header.attachment("station.toml").ok_or_else(|| {
        invalid(
            file,
            "has no station.toml attachment: not a ylgs recording".into(),
        )
    })?;
    let text = String::from_utf8(a.data.clone())
        .map_err(|_| invalid(file, "its station.toml attachment is not UTF-8".into()))?;
    let name = format!("{} (attached station.toml)", file.display());
    StationConfig::parse(&text, Path::new(&name)).map_err(|e| {
        invalid(
            file,
            format!(
                "its station.toml attachment: {e}",
                e = crate::util::Chain(&e)
            ),
        )
    })
}

/// The calibration files a recording carries, written into `dir`.
fn calibrations(header: &Header, dir: &Path) -> Result<(), RecordError> {
    let io = |source| RecordError::Io {
        path: dir.to_path_buf(),
        source,
    };
    std::fs::create_dir_all(dir).map_err(io)?;
    for a in &header.attachments {
        if let Some(name) = a.name.strip_prefix("calib/")
            && !name.contains('/')
            && !name.starts_with('.')
        {
            std::fs::write(dir.join(name), &a.data).map_err(io)?;
        }
    }
    Ok(())
}

/// The layout in force when the recording was made.
fn layout(header: &Header, config: &StationConfig, file: &Path) -> Result<Layout, RecordError> {
    let s = &header.session;
    if s.get("layout_source").map(String::as_str) != Some("file") {
        let mut l = config.plate.layout.build();
        l.source = Some(l.identity());
        return Ok(l);
    }
    let a = header
        .attachment("layout.csv")
        .ok_or_else(|| invalid(file, "has no layout.csv attachment".into()))?;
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
        invalid(
            file,
            format!("its layout.csv attachment does not read ({first})"),
        )
    })?;
    l.source = Some(crate::util::FileIdentity {
        file: name,
        sha256: s.get("layout_sha256").cloned().unwrap_or_default(),
    });
    Ok(l)
}
