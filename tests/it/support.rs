//! Helpers shared by the integration tests, written once: run the `ylgs`
//! binary and read its JSON, per-process temporary folders, a wait for a
//! condition that says what did not happen, a child's JSON lines as they
//! come, and the fixtures that are expensive to make (the calibrated
//! simulated station), made once per test run.

#![allow(dead_code)]

use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Output, Stdio};
use std::sync::OnceLock;
use std::sync::mpsc::Receiver;
use std::time::{Duration, Instant};

use serde_json::Value;

/// The `ylgs` binary under test.
pub fn ylgs() -> Command {
    Command::new(env!("CARGO_BIN_EXE_ylgs"))
}

/// A path in the repository (`tests/tools/…`, `assets/…`, `calib/…`).
pub fn repo(rel: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join(rel)
}

/// Runs a command and asserts it exited 0, showing its stderr if not.
pub fn run_ok(cmd: &mut Command) -> Output {
    let out = cmd.output().unwrap();
    assert!(
        out.status.success(),
        "{:?} failed: {}",
        cmd,
        String::from_utf8_lossy(&out.stderr)
    );
    out
}

/// Runs a command that must succeed and parses its stdout as JSON.
pub fn run_json(cmd: &mut Command) -> Value {
    let out = run_ok(cmd);
    serde_json::from_slice(&out.stdout).unwrap_or_else(|e| {
        panic!(
            "{cmd:?}: stdout is not JSON ({e}): {}",
            String::from_utf8_lossy(&out.stdout)
        )
    })
}

/// `ylgs ARGS` that must succeed, its stdout as JSON.
pub fn ylgs_json(args: &[&str]) -> Value {
    run_json(ylgs().args(args))
}

/// A temporary folder private to this test process and `tag` (made).
pub fn tmp_dir(tag: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("ylgs-{tag}-{}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// A path in the temporary folder of `tag` (see [`tmp_dir`]).
pub fn tmp(tag: &str, name: &str) -> PathBuf {
    tmp_dir(tag).join(name)
}

/// Polls `done` every 20 ms until it holds; panics after `timeout` naming
/// `what` did not happen and how long it was waited for.
pub fn wait_for(what: &str, timeout: Duration, mut done: impl FnMut() -> bool) {
    let t0 = Instant::now();
    while !done() {
        assert!(
            t0.elapsed() < timeout,
            "timed out after {timeout:?} waiting for {what}"
        );
        std::thread::sleep(Duration::from_millis(20));
    }
}

/// A child whose stdout's JSON lines arrive on a channel as they are
/// written (lines that are not JSON are skipped), each with the time it
/// arrived since the child started.
pub struct JsonLines {
    /// The child (stdout taken).
    pub child: Child,
    /// Its JSON lines.
    pub lines: Receiver<(Duration, Value)>,
}

impl JsonLines {
    /// Spawns `cmd` with stdout piped and read on a thread.
    pub fn spawn(cmd: &mut Command) -> Self {
        let mut child = cmd.stdout(Stdio::piped()).spawn().unwrap();
        let stdout = child.stdout.take().unwrap();
        let (tx, lines) = std::sync::mpsc::channel();
        let t0 = Instant::now();
        std::thread::Builder::new()
            .name("test-json-lines".into())
            .spawn(move || {
                for line in BufReader::new(stdout).lines().map_while(Result::ok) {
                    if let Ok(v) = serde_json::from_str::<Value>(&line) {
                        tx.send((t0.elapsed(), v)).ok();
                    }
                }
            })
            .unwrap();
        Self { child, lines }
    }

    /// The next line, waiting at most `timeout`; `None` when the child
    /// closed its stdout or nothing came in time.
    pub fn next(&self, timeout: Duration) -> Option<Value> {
        self.lines.recv_timeout(timeout).ok().map(|(_, v)| v)
    }
}

/// `ylgs run --headless --json ARGS` (real time unless `--fast`), its
/// stdout read line by line as it comes; stderr piped.
pub fn spawn_run(args: &[&str]) -> JsonLines {
    JsonLines::spawn(
        ylgs()
            .args(["run", "--headless", "--json"])
            .args(args)
            .stderr(Stdio::piped()),
    )
}

/// The technician's calibration chain on the simulated station: (the file
/// each step writes, its `ylgs calibrate` arguments), the library's own.
pub use ylgs::cli::CALIBRATION_CHAIN as CHAIN;

/// The simulated station calibrated once per test run by the CLI chain
/// (`ylgs calibrate STEP --save --json` for each step of [`CHAIN`]).
pub struct CalibratedStation {
    /// The calibration folder. Tests read it and never write into it:
    /// one that changes files works on a [`CalibratedStation::copy`].
    pub dir: PathBuf,
    /// Each step's arguments and the JSON it printed.
    pub steps: Vec<(&'static [&'static str], Value)>,
    /// When the chain started: no file is older.
    pub started: Instant,
}

impl CalibratedStation {
    /// The folder as a string argument.
    pub fn dir_str(&self) -> &str {
        self.dir.to_str().unwrap()
    }

    /// A private copy of the calibration files in the folder of `tag`.
    pub fn copy(&self, tag: &str) -> PathBuf {
        let to = tmp(tag, "calib");
        std::fs::remove_dir_all(&to).ok();
        std::fs::create_dir_all(&to).unwrap();
        for (f, _) in CHAIN {
            std::fs::copy(self.dir.join(f), to.join(f)).unwrap();
        }
        to
    }
}

/// The calibrated simulated station of this test run (made on first use;
/// a test that asks while it is being made waits for it).
pub fn calibrated_station() -> &'static CalibratedStation {
    static STATION: OnceLock<CalibratedStation> = OnceLock::new();
    STATION.get_or_init(|| {
        let dir = tmp("calibrated-station", "calib");
        std::fs::remove_dir_all(&dir).ok();
        let started = Instant::now();
        let steps = CHAIN
            .iter()
            .map(|&(_, step)| {
                let v = run_json(
                    ylgs()
                        .arg("calibrate")
                        .args(step)
                        .arg("--calib-dir")
                        .arg(&dir)
                        .args(["--save", "--json"]),
                );
                (step, v)
            })
            .collect();
        CalibratedStation {
            dir,
            steps,
            started,
        }
    })
}

/// The Python of the test venv (`scripts/setup.sh test` makes it: OpenCV's
/// own Python bindings for independent checks), or `None` with a message
/// saying why the caller skips.
pub fn test_python(test: &str) -> Option<PathBuf> {
    let py = repo(".cache/test-venv/bin/python");
    if py.is_file() {
        Some(py)
    } else {
        eprintln!(
            "SKIPPED {test}: no test venv at {} (run scripts/setup.sh test)",
            py.display()
        );
        None
    }
}

/// Starts `ylgs emulate …` and returns it with the pty path it printed.
pub fn emulator(args: &[&str]) -> (Child, String) {
    let mut child = ylgs()
        .arg("emulate")
        .args(args)
        .stdout(Stdio::piped())
        .stderr(Stdio::inherit())
        .spawn()
        .unwrap();
    let mut line = String::new();
    std::io::BufReader::new(child.stdout.take().unwrap())
        .read_line(&mut line)
        .unwrap();
    (child, line.trim().to_owned())
}
