//! Device emulators on a pseudo-terminal, answering with the simulator's
//! physics: a rangefinder speaking Benewake, JRT-style or ASCII, and the
//! galvo bridge. Faults can be injected — garbage bytes, bad checksums,
//! truncated frames, stalls, and a hang-up — so the drivers are tested
//! through a real serial device node. `ylgs emulate …` runs them.

use std::io::{Read, Write};
use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use rand::{RngExt, SeedableRng};
use rand_pcg::Pcg64;
use serialport::{SerialPort, TTYPort};

use crate::config::StationConfig;
use crate::devices::protocol::{RangeProtocol, ascii, benewake, galvo_bridge, jrt};
use crate::devices::{Galvo, RangeStatus, Rangefinder};
use crate::geometry::GalvoCodes;

/// Faults to inject, each a probability per frame (or line).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Faults {
    /// A run of 1–16 random bytes before the frame.
    pub garbage: f64,
    /// The frame's checksum broken.
    pub bad_checksum: f64,
    /// Only the first part of the frame sent.
    pub truncate: f64,
    /// A pause of `stall_ms` before the frame.
    pub stall: f64,
    /// Length of a stall, ms.
    pub stall_ms: u64,
    /// Close the port (hang up) after this long.
    pub hangup_after: Option<Duration>,
    /// Seed of the fault draws.
    pub seed: u64,
}

/// Where the emulator is and what it sent.
pub struct EmulatorOptions {
    /// A symlink made to the pseudo-terminal (stable across restarts).
    pub link: Option<PathBuf>,
    /// JSON lines of every valid reading sent (for tests).
    pub log: Option<PathBuf>,
    /// Frames per second when streaming.
    pub rate_hz: f64,
    /// Protocol tests: distances 500, 510, 520, … mm (each reading unique)
    /// instead of the simulator's.
    pub ramp: bool,
}

/// A pseudo-terminal pair: the emulator keeps the master; the slave's path
/// is what a driver opens.
pub struct Pty {
    /// The master side the emulator reads and writes.
    pub master: TTYPort,
    /// Held open so the master does not see a hang-up before a driver opens it.
    _slave: TTYPort,
    /// The slave's path, which a driver opens.
    pub path: PathBuf,
}

/// An emulator could not start or run.
#[derive(Debug, thiserror::Error)]
pub enum EmulatorError {
    /// No pseudo-terminal could be opened.
    #[error("cannot open a pseudo-terminal")]
    Pty(#[from] serialport::Error),
    /// The pseudo-terminal has no device name.
    #[error("the pseudo-terminal has no device name")]
    Unnamed,
    /// The `--link` symlink could not be made.
    #[error("cannot link {} to {}", .link.display(), .target.display())]
    Link {
        /// The link asked for.
        link: PathBuf,
        /// The pseudo-terminal.
        target: PathBuf,
        /// What the OS said.
        source: std::io::Error,
    },
    /// A file (the readings log) could not be written.
    #[error("{}", .path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// What the OS said.
        source: std::io::Error,
    },
    /// The simulator behind it failed.
    #[error(transparent)]
    Sim(#[from] super::SimError),
    /// The simulated device failed.
    #[error(transparent)]
    Device(#[from] crate::devices::DeviceError),
}

/// Opens a pseudo-terminal and, if asked, points `link` at it.
pub fn open_pty(link: Option<&PathBuf>) -> Result<Pty, EmulatorError> {
    let (master, slave) = TTYPort::pair()?;
    let path = PathBuf::from(slave.name().ok_or(EmulatorError::Unnamed)?);
    if let Some(l) = link {
        // A stale link from an earlier run, if any; any other problem
        // shows in the symlink below.
        std::fs::remove_file(l).ok();
        std::os::unix::fs::symlink(&path, l).map_err(|source| EmulatorError::Link {
            link: l.clone(),
            target: path.clone(),
            source,
        })?;
    }
    Ok(Pty {
        master,
        _slave: slave,
        path,
    })
}

/// The simulator behind an emulator (built before the port is announced:
/// rendering its background takes a moment).
pub fn simulator() -> Result<super::SimRig, EmulatorError> {
    let mut c = StationConfig::default_sim().map_err(super::SimError::from)?;
    c.sim.realtime = false;
    Ok(super::SimRig::new(&c)?)
}

/// The bytes of one reading in `protocol`, and the distance the host must
/// decode from them (mm; `None` for a no-reading frame).
fn encode(protocol: RangeProtocol, mm: Option<f64>, strength: u16) -> (Vec<u8>, Option<f64>) {
    match (protocol, mm) {
        (RangeProtocol::Benewake, Some(mm)) => {
            let cm = (mm / 10.0).round().clamp(1.0, 2200.0) as u16;
            let s = strength.clamp(100, 65_534);
            (
                benewake::encode(cm, s, benewake::temperature_raw(35.0)).to_vec(),
                Some(f64::from(cm) * 10.0),
            )
        }
        (RangeProtocol::Benewake, None) => (
            benewake::encode(0, 20, benewake::temperature_raw(35.0)).to_vec(),
            None,
        ),
        (RangeProtocol::Jrt, Some(mm)) => {
            let d = mm.round().max(0.0) as u32;
            (jrt::encode_result(d, strength), Some(f64::from(d)))
        }
        (RangeProtocol::Jrt, None) => (jrt::encode_error(3), None),
        (RangeProtocol::Ascii, Some(mm)) => {
            let d = (mm * 10.0).round() / 10.0;
            (ascii::encode_reading(d, strength).into_bytes(), Some(d))
        }
        (RangeProtocol::Ascii, None) => (
            ascii::encode_error(RangeStatus::WeakSignal).into_bytes(),
            None,
        ),
    }
}

/// Breaks a frame's checksum (its last byte, or the `*HH` of a line).
fn break_checksum(protocol: RangeProtocol, f: &mut [u8]) {
    let n = f.len();
    match protocol {
        RangeProtocol::Ascii if n >= 3 => f[n - 2] = if f[n - 2] == b'0' { b'1' } else { b'0' },
        _ if n > 0 => f[n - 1] ^= 0x5A,
        _ => {}
    }
}

/// Runs a rangefinder emulator until `stop` (or the hang-up fault).
/// Benewake streams at `rate_hz`; JRT and ASCII answer single-shot and
/// continuous commands. Prints nothing: the caller reports `pty.path`.
pub fn run_rangefinder(
    rig: super::SimRig,
    protocol: RangeProtocol,
    faults: &Faults,
    options: &EmulatorOptions,
    pty: &mut Pty,
    stop: &AtomicBool,
) -> Result<(), EmulatorError> {
    let (_camera, _galvo, mut range) = rig.into_devices();
    let mut rng = Pcg64::seed_from_u64(faults.seed);
    let mut log = match &options.log {
        Some(p) => Some(
            std::fs::File::create(p).map_err(|source| EmulatorError::Io {
                path: p.clone(),
                source,
            })?,
        ),
        None => None,
    };
    let started = Instant::now();
    let period = Duration::from_secs_f64(1.0 / options.rate_hz.max(1.0));
    let mut streaming = protocol == RangeProtocol::Benewake;
    let mut inbox = Vec::new();
    let mut count = 0u64;
    let port = &mut pty.master;
    port.set_timeout(Duration::from_millis(2))?;
    while !stop.load(Ordering::Relaxed) {
        if faults.hangup_after.is_some_and(|h| started.elapsed() >= h) {
            return Ok(());
        }
        // Commands from the host.
        let mut buf = [0u8; 256];
        let mut shots = 0usize;
        if let Ok(n) = port.read(&mut buf)
            && n > 0
        {
            inbox.extend_from_slice(&buf[..n]);
            match protocol {
                RangeProtocol::Jrt => {
                    for c in jrt::decode_commands(&mut inbox) {
                        match c {
                            jrt::HostCommand::SingleShot => {
                                streaming = false;
                                shots += 1;
                            }
                            jrt::HostCommand::Continuous => streaming = true,
                        }
                    }
                }
                RangeProtocol::Ascii => {
                    let mut dropped = 0;
                    for l in ascii::take_lines(&mut inbox, &mut dropped) {
                        match ascii::open(&l) {
                            Ok("S") => shots += 1,
                            Ok("C 1") => streaming = true,
                            Ok("C 0") => streaming = false,
                            _ => {}
                        }
                    }
                }
                RangeProtocol::Benewake => inbox.clear(),
            }
        }
        if streaming {
            shots += 1;
            std::thread::sleep(period);
        }
        for _ in 0..shots {
            let mut r = range.single_shot(Duration::from_millis(100))?;
            if options.ramp {
                r.distance_mm = Some(500.0 + (count % 2000) as f64 * 10.0);
                r.strength = 1000;
            }
            count += 1;
            let (mut bytes, truth) = encode(protocol, r.distance_mm, r.strength);
            let mut out = Vec::new();
            if rng.random::<f64>() < faults.stall {
                std::thread::sleep(Duration::from_millis(faults.stall_ms));
            }
            if rng.random::<f64>() < faults.garbage {
                let n = rng.random_range(1..=16);
                out.extend((0..n).map(|_| rng.random::<u8>()));
            }
            let mut valid = true;
            if rng.random::<f64>() < faults.bad_checksum {
                break_checksum(protocol, &mut bytes);
                valid = false;
            } else if rng.random::<f64>() < faults.truncate {
                // Cut inside the frame (for a line, before its line end).
                let whole = if protocol == RangeProtocol::Ascii {
                    bytes.len() - 1
                } else {
                    bytes.len()
                };
                let keep = rng.random_range(1..whole.max(2));
                bytes.truncate(keep);
                if protocol == RangeProtocol::Ascii {
                    bytes.push(b'\n');
                }
                valid = false;
            }
            out.extend_from_slice(&bytes);
            // Logged before it is sent: a reader never sees a reading the
            // log does not have yet.
            if valid && let (Some(f), Some(d)) = (log.as_mut(), truth) {
                let line = serde_json::json!({"distance_mm": d, "strength": r.strength});
                writeln!(f, "{line}").map_err(|source| EmulatorError::Io {
                    path: options.log.clone().unwrap_or_default(),
                    source,
                })?;
            }
            // Nobody listening: the reading is lost.
            let _ = write_fully(port, &out, stop);
        }
    }
    Ok(())
}

/// Runs the galvo bridge emulator until `stop` (or the hang-up fault):
/// each request line answered from the simulator's galvo (its dynamics).
pub fn run_galvo(
    rig: super::SimRig,
    faults: &Faults,
    pty: &mut Pty,
    stop: &AtomicBool,
) -> Result<(), EmulatorError> {
    use galvo_bridge::{Reply, Request};
    // No camera renders frames here, so the world's clock follows the wall
    // clock: the mirrors move and settle as a real bridge's would.
    let clock = rig.control();
    let (_camera, mut galvo, _range) = rig.into_devices();
    let started = Instant::now();
    let mut inbox = Vec::new();
    let port = &mut pty.master;
    port.set_timeout(Duration::from_millis(5))?;
    let mut rng = Pcg64::seed_from_u64(faults.seed);
    while !stop.load(Ordering::Relaxed) {
        if faults.hangup_after.is_some_and(|h| started.elapsed() >= h) {
            return Ok(());
        }
        clock.advance_to(started.elapsed());
        let mut buf = [0u8; 256];
        let n = match port.read(&mut buf) {
            Ok(n) => n,
            Err(e) if e.kind() == std::io::ErrorKind::TimedOut => continue,
            Err(_) => {
                std::thread::sleep(Duration::from_millis(5));
                continue;
            }
        };
        inbox.extend_from_slice(&buf[..n]);
        let mut dropped = 0;
        for line in ascii::take_lines(&mut inbox, &mut dropped) {
            let (seq, reply) = match galvo_bridge::decode_request(&line) {
                Ok((seq, Request::Set { x, y })) => match galvo.command(GalvoCodes { x, y }) {
                    Ok(()) => (
                        seq,
                        Reply::Ok {
                            x,
                            y,
                            t_us: started.elapsed().as_micros() as u64,
                        },
                    ),
                    Err(e) => (
                        seq,
                        Reply::Error {
                            code: 4,
                            text: crate::util::chain(&e),
                        },
                    ),
                },
                Ok((seq, Request::Query)) => match galvo.state() {
                    Ok(s) => (
                        seq,
                        Reply::Position {
                            x: s.commanded.x,
                            y: s.commanded.y,
                            settled: s.settled,
                        },
                    ),
                    Err(e) => (
                        seq,
                        Reply::Error {
                            code: 4,
                            text: crate::util::chain(&e),
                        },
                    ),
                },
                Ok((seq, Request::Version)) => (
                    seq,
                    Reply::Version {
                        protocol: 1,
                        output: "xy2-100 (emulated)".into(),
                    },
                ),
                Err(galvo_bridge::BridgeError::Line(_)) => (
                    0,
                    Reply::Error {
                        code: 2,
                        text: "checksum".into(),
                    },
                ),
                Err(galvo_bridge::BridgeError::Malformed(_)) => (
                    0,
                    Reply::Error {
                        code: 1,
                        text: "syntax".into(),
                    },
                ),
            };
            if rng.random::<f64>() < faults.stall {
                std::thread::sleep(Duration::from_millis(faults.stall_ms));
            }
            let mut text = galvo_bridge::encode_reply(seq, &reply).into_bytes();
            if rng.random::<f64>() < faults.bad_checksum {
                break_checksum(RangeProtocol::Ascii, &mut text);
            }
            if let Err(e) = port.write_all(&text) {
                tracing::warn!(
                    "galvo bridge emulator: a reply was not sent ({e})",
                    e = crate::util::Chain(&e)
                );
            }
        }
    }
    Ok(())
}

/// Writes all of `bytes`, waiting while the reader is slow (a full
/// pseudo-terminal buffer); false when nobody is listening any more.
fn write_fully(port: &mut TTYPort, mut bytes: &[u8], stop: &AtomicBool) -> bool {
    let give_up = Instant::now() + Duration::from_secs(2);
    while !bytes.is_empty() {
        match port.write(bytes) {
            Ok(0) => return false,
            Ok(n) => bytes = &bytes[n..],
            Err(e)
                if matches!(
                    e.kind(),
                    std::io::ErrorKind::TimedOut
                        | std::io::ErrorKind::WouldBlock
                        | std::io::ErrorKind::Interrupted
                ) =>
            {
                if stop.load(Ordering::Relaxed) || Instant::now() > give_up {
                    return false;
                }
                std::thread::sleep(Duration::from_millis(1));
            }
            Err(_) => return false,
        }
    }
    true
}

/// A stop flag set by Ctrl-C … or by a test.
pub fn stop_flag() -> Arc<AtomicBool> {
    Arc::new(AtomicBool::new(false))
}
