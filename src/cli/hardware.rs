//! `ylgs emulate …`, `ylgs probe …` and `ylgs devices`: device emulators on
//! a pseudo-terminal, probes of a real (or emulated) serial device, and the
//! serial ports and cameras this machine has.

use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::AtomicBool;
use std::time::{Duration, Instant};

use anyhow::Context;
use clap::{Args, Subcommand};

use crate::devices::protocol::RangeProtocol;
use crate::devices::protocol::galvo_bridge::{Reply, Request};
use crate::devices::serial::{SerialGalvo, SerialRangefinder};
use crate::devices::{Galvo, Rangefinder};
use crate::sim::emulate::{self, EmulatorOptions, Faults};

/// Faults an emulator injects.
#[derive(Debug, Args)]
pub struct FaultArgs {
    /// Probability of a run of random bytes before a frame.
    #[arg(long, default_value_t = 0.0)]
    garbage: f64,
    /// Probability of a frame with a broken checksum.
    #[arg(long, default_value_t = 0.0)]
    bad_checksum: f64,
    /// Probability of a truncated frame.
    #[arg(long, default_value_t = 0.0)]
    truncate: f64,
    /// Probability of a stall before a frame (of --stall-ms).
    #[arg(long, default_value_t = 0.0)]
    stall: f64,
    /// Length of a stall, ms.
    #[arg(long, default_value_t = 200)]
    stall_ms: u64,
    /// Hang up (close the port) after this many seconds.
    #[arg(long)]
    hangup_after_s: Option<f64>,
    /// Seed of the fault dice (the same seed injects the same faults).
    #[arg(long, default_value_t = 1)]
    seed: u64,
}

impl FaultArgs {
    fn faults(&self) -> anyhow::Result<Faults> {
        for (name, p) in [
            ("--garbage", self.garbage),
            ("--bad-checksum", self.bad_checksum),
            ("--truncate", self.truncate),
            ("--stall", self.stall),
        ] {
            if !(0.0..=1.0).contains(&p) {
                anyhow::bail!("{name}: expected a probability 0–1, found {p}");
            }
        }
        Ok(Faults {
            garbage: self.garbage,
            bad_checksum: self.bad_checksum,
            truncate: self.truncate,
            stall: self.stall,
            stall_ms: self.stall_ms,
            hangup_after: self.hangup_after_s.map(Duration::from_secs_f64),
            seed: self.seed,
        })
    }
}

/// `ylgs emulate …`.
#[derive(Debug, Subcommand)]
pub enum EmulateCommand {
    /// A rangefinder on a pseudo-terminal (prints its path, then runs until
    /// --seconds, SIGTERM or Ctrl-C, and removes its --link).
    #[command(
        after_help = "Example:\n  ylgs emulate rangefinder --protocol benewake --garbage 0.2 --link /tmp/rf &\n  \
                            ylgs probe rangefinder --port /tmp/rf --protocol benewake --count 20 --json"
    )]
    Rangefinder {
        /// The protocol it speaks.
        #[arg(long, value_enum, default_value_t = RangeProtocol::Benewake)]
        protocol: RangeProtocol,
        /// Frames per second when streaming.
        #[arg(long, default_value_t = 100.0)]
        rate_hz: f64,
        #[command(flatten)]
        run: EmulatorRunArgs,
        /// Write every valid reading sent as a JSON line `{"distance_mm","strength"}` here.
        #[arg(long)]
        log: Option<PathBuf>,
        /// Protocol tests: distances 500, 510, 520, … mm instead of the simulator's.
        #[arg(long)]
        ramp: bool,
        #[command(flatten)]
        faults: FaultArgs,
    },
    /// The galvo bridge on a pseudo-terminal (prints its path, then runs
    /// until --seconds, SIGTERM or Ctrl-C, and removes its --link).
    #[command(after_help = "Example:\n  ylgs emulate galvo --link /tmp/galvo &\n  \
                            ylgs probe galvo --port /tmp/galvo --x 31000 --y 33000 --json")]
    Galvo {
        #[command(flatten)]
        run: EmulatorRunArgs,
        #[command(flatten)]
        faults: FaultArgs,
    },
}

/// Where an emulator appears and how long it runs.
#[derive(Debug, Args)]
pub struct EmulatorRunArgs {
    /// Also make this symlink to the pseudo-terminal (a stable name for a
    /// station file); removed when the emulator stops, SIGTERM and Ctrl-C included.
    #[arg(long)]
    link: Option<PathBuf>,
    /// Stop after this many seconds (default: run until SIGTERM or Ctrl-C).
    #[arg(long)]
    seconds: Option<f64>,
}

/// `ylgs probe …`.
#[derive(Debug, Subcommand)]
pub enum ProbeCommand {
    /// Read a rangefinder.
    #[command(
        after_help = "Example:\n  ylgs probe rangefinder --port /dev/ttyUSB0 --protocol jrt --count 20 --json"
    )]
    Rangefinder {
        /// Serial port (a device such as /dev/ttyUSB0, or an emulator's --link).
        #[arg(long)]
        port: PathBuf,
        /// The protocol it speaks.
        #[arg(long, value_enum, default_value_t = RangeProtocol::Benewake)]
        protocol: RangeProtocol,
        /// Baud rate.
        #[arg(long, default_value_t = 115_200)]
        baud: u32,
        /// Readings to collect.
        #[arg(long, default_value_t = 10)]
        count: usize,
        /// Give up after this many seconds.
        #[arg(long, default_value_t = 5.0)]
        timeout_s: f64,
        /// Print `{"readings":[{"distance_mm","strength"}],"rejected","bytes","looks_like",
        /// "port","protocol"}` (`rejected`: frames and garbage runs the decoder discarded;
        /// `looks_like`: the protocol the bytes parse as when none parsed as --protocol)
        /// instead of text.
        #[arg(long)]
        json: bool,
    },
    /// Talk to a galvo bridge: its version, a move, the applied position.
    #[command(
        after_help = "Example:\n  ylgs probe galvo --port /dev/ttyACM0 --x 31000 --y 33000 --json"
    )]
    Galvo {
        /// Serial port (a device such as /dev/ttyACM0, or an emulator's --link).
        #[arg(long)]
        port: PathBuf,
        /// Baud rate.
        #[arg(long, default_value_t = 115_200)]
        baud: u32,
        /// X code to move to (16-bit, 32768 = centre).
        #[arg(long, default_value_t = 32768)]
        x: u16,
        /// Y code to move to (16-bit, 32768 = centre).
        #[arg(long, default_value_t = 32768)]
        y: u16,
        /// Print `{"version","commanded":[x,y],"applied":[x,y],"settled","ack_ms","rejected"}`
        /// (codes; `rejected`: bad replies discarded) instead of text.
        #[arg(long)]
        json: bool,
    },
}

/// `ylgs devices`.
#[derive(Debug, Args)]
#[command(after_help = "Example:\n  ylgs devices --json")]
pub struct DevicesArgs {
    /// Print `{"serial_ports":[{"port","kind"}],"cameras":["/dev/video0",…]}` instead of text.
    #[arg(long)]
    json: bool,
}

/// A stop flag set after `seconds` (if given) and by SIGTERM, SIGINT or
/// SIGHUP; a second signal ends the process at once.
fn stopper(seconds: Option<f64>) -> anyhow::Result<Arc<AtomicBool>> {
    use signal_hook::consts::{SIGHUP, SIGINT, SIGTERM};
    let stop = emulate::stop_flag();
    for signal in [SIGTERM, SIGINT, SIGHUP] {
        signal_hook::flag::register_conditional_shutdown(signal, 1, stop.clone())
            .and_then(|_| signal_hook::flag::register(signal, stop.clone()))
            .context("cannot install the emulator's signal handlers")?;
    }
    if let Some(s) = seconds {
        let flag = stop.clone();
        std::thread::Builder::new()
            .name("emulator-timer".into())
            .spawn(move || {
                std::thread::sleep(Duration::from_secs_f64(s.max(0.0)));
                flag.store(true, std::sync::atomic::Ordering::Relaxed);
            })
            .context("cannot start the emulator's timer")?;
    }
    Ok(stop)
}

/// Removes the emulator's `--link` when it stops, if it still points at
/// this emulator's pseudo-terminal (a newer emulator may own it by then).
struct LinkGuard {
    link: Option<PathBuf>,
    pty: PathBuf,
}

impl Drop for LinkGuard {
    fn drop(&mut self) {
        if let Some(l) = &self.link
            && std::fs::read_link(l).is_ok_and(|target| target == self.pty)
            && let Err(e) = std::fs::remove_file(l)
        {
            eprintln!(
                "warning: cannot remove the link {}: {e}",
                l.display(),
                e = crate::util::Chain(&e)
            );
        }
    }
}

/// Opens the pseudo-terminal (and its link), prints its path and runs `body`.
fn serve(
    run: &EmulatorRunArgs,
    body: impl FnOnce(&mut emulate::Pty, &AtomicBool) -> Result<(), emulate::EmulatorError>,
) -> anyhow::Result<()> {
    let stop = stopper(run.seconds)?;
    let mut pty = emulate::open_pty(run.link.as_ref())?;
    let _guard = LinkGuard {
        link: run.link.clone(),
        pty: pty.path.clone(),
    };
    println!("{}", pty.path.display());
    Ok(body(&mut pty, &stop)?)
}

/// Runs one emulator.
pub fn emulate(what: EmulateCommand) -> anyhow::Result<()> {
    match what {
        EmulateCommand::Rangefinder {
            protocol,
            rate_hz,
            run,
            log,
            ramp,
            faults,
        } => {
            let faults = faults.faults()?;
            let rig = emulate::simulator()?;
            let options = EmulatorOptions {
                link: run.link.clone(),
                log,
                rate_hz,
                ramp,
            };
            serve(&run, |pty, stop| {
                emulate::run_rangefinder(rig, protocol, &faults, &options, pty, stop)
            })
        }
        EmulateCommand::Galvo { run, faults } => {
            let faults = faults.faults()?;
            let rig = emulate::simulator()?;
            serve(&run, |pty, stop| {
                emulate::run_galvo(rig, &faults, pty, stop)
            })
        }
    }
}

/// Fails at once, naming the port, when nothing is at `port`.
fn existing_port(port: &Path) -> anyhow::Result<()> {
    match std::fs::metadata(port) {
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => anyhow::bail!(
            "no such port: {} (`ylgs devices` lists the serial ports)",
            port.display()
        ),
        _ => Ok(()),
    }
}

/// Probes one device.
pub fn probe(what: ProbeCommand) -> anyhow::Result<()> {
    match what {
        ProbeCommand::Rangefinder {
            port,
            protocol,
            baud,
            count,
            timeout_s,
            json,
        } => {
            existing_port(&port)?;
            probe_rangefinder(&port, protocol, baud, count, timeout_s, json)
        }
        ProbeCommand::Galvo {
            port,
            baud,
            x,
            y,
            json,
        } => {
            existing_port(&port)?;
            probe_galvo(&port, baud, crate::geometry::GalvoCodes { x, y }, json)
        }
    }
}

/// `ylgs probe rangefinder`: `count` readings within `timeout_s`.
fn probe_rangefinder(
    port: &Path,
    protocol: RangeProtocol,
    baud: u32,
    count: usize,
    timeout_s: f64,
    json: bool,
) -> anyhow::Result<()> {
    let mut rf = SerialRangefinder::new(port.to_path_buf(), baud, protocol);
    let started = Instant::now();
    let deadline = started + Duration::from_secs_f64(timeout_s);
    let mut readings = Vec::new();
    let mut frames = 0usize;
    let mut problem = None;
    if protocol != RangeProtocol::Benewake {
        rf.set_continuous(true)
            .with_context(|| format!("cannot open {}", port.display()))?;
    }
    while readings.len() < count && Instant::now() < deadline {
        // Plenty of bytes and not one frame: the wrong protocol or baud rate.
        if frames == 0 && rf.bytes_received() >= UNPARSED_BYTES_ENOUGH {
            break;
        }
        match rf.next_reading(Duration::from_millis(200)) {
            Ok(r) => {
                frames += 1;
                if let Some(d) = r.distance_mm {
                    readings.push(serde_json::json!({"distance_mm": d, "strength": r.strength}));
                }
            }
            Err(crate::devices::DeviceError::Timeout { .. }) => {}
            Err(e) => {
                problem = Some(crate::util::chain(&e));
                std::thread::sleep(Duration::from_millis(50));
            }
        }
    }
    let looks_like = (frames == 0)
        .then(|| crate::devices::protocol::sniff(rf.first_bytes()))
        .flatten();
    let v = serde_json::json!({
        "readings": readings,
        "rejected": rf.rejected(),
        "bytes": rf.bytes_received(),
        "looks_like": looks_like.map(RangeProtocol::name),
        "port": port.display().to_string(),
        "protocol": protocol.name(),
    });
    super::print_json_or(json, &v, || {
        for r in &readings {
            println!("{} mm  strength {}", r["distance_mm"], r["strength"]);
        }
        println!("{} readings, {} rejected", readings.len(), rf.rejected());
    })?;
    if readings.len() < count {
        let waited = started.elapsed().as_secs_f64();
        anyhow::bail!(
            "{}",
            short_of_readings(
                port,
                protocol,
                &rf,
                (readings.len(), count, frames),
                waited,
                looks_like,
                problem
            )
        );
    }
    Ok(())
}

/// Bytes after which a probe that has decoded no frame stops waiting.
const UNPARSED_BYTES_ENOUGH: usize = 1024;

/// Why a probe got fewer readings than asked, in one sentence: nothing
/// arrived, bytes arrived that did not parse (and the protocol they look
/// like), or too few readings.
fn short_of_readings(
    port: &Path,
    protocol: RangeProtocol,
    rf: &SerialRangefinder,
    (got, count, frames): (usize, usize, usize),
    waited_s: f64,
    looks_like: Option<RangeProtocol>,
    problem: Option<String>,
) -> String {
    let port = port.display();
    let proto = protocol.name();
    let cause = problem.map(|p| format!(" ({p})")).unwrap_or_default();
    let bytes = rf.bytes_received();
    if bytes == 0 {
        return format!(
            "{port}: no bytes arrived in {waited_s:.1} s{cause}; is the {proto} rangefinder \
             powered, wired to this port and at this baud rate?"
        );
    }
    if frames == 0 {
        let hint = match looks_like {
            Some(p) if p != protocol => format!(
                "they look like {} frames (try --protocol {})",
                p.name(),
                p.name()
            ),
            _ => "they look like no protocol ylgs knows (benewake, jrt, ascii); \
                  check the baud rate"
                .to_owned(),
        };
        return format!(
            "{port}: {bytes} bytes arrived in {waited_s:.1} s but none parsed as {proto} frames; {hint}"
        );
    }
    format!("{port}: {got} of {count} readings in {waited_s:.1} s{cause}")
}

/// `ylgs probe galvo`: the bridge's version, a move to `to`, the applied codes.
fn probe_galvo(
    port: &Path,
    baud: u32,
    to: crate::geometry::GalvoCodes,
    json: bool,
) -> anyhow::Result<()> {
    let config = crate::config::StationConfig::default_sim()?;
    let limits = crate::devices::GalvoLimits {
        max_mechanical_rad: config.galvo.max_mechanical_deg.to_radians(),
        x_map: config.galvo.model().x_map,
        y_map: config.galvo.model().y_map,
    };
    let mut g = SerialGalvo::new(port.to_path_buf(), baud, limits);
    let version = match g.request(Request::Version)? {
        Reply::Version { protocol, output } => format!("protocol {protocol}, {output}"),
        other => format!("{other:?}"),
    };
    let t = Instant::now();
    g.command(to)?;
    let ack_ms = t.elapsed().as_secs_f64() * 1000.0;
    let mut state = g.state()?;
    let settle_deadline = Instant::now() + Duration::from_millis(500);
    while !state.settled && Instant::now() < settle_deadline {
        std::thread::sleep(Duration::from_millis(5));
        state = g.state()?;
    }
    let v = serde_json::json!({
        "version": version,
        "commanded": [to.x, to.y],
        "applied": [state.commanded.x, state.commanded.y],
        "settled": state.settled,
        "ack_ms": ack_ms,
        "rejected": g.rejected,
    });
    super::print_json_or(json, &v, || {
        println!("{version}");
        println!(
            "moved to {} {}: acknowledged in {ack_ms:.1} ms; applied {} {}, {}",
            to.x,
            to.y,
            state.commanded.x,
            state.commanded.y,
            if state.settled { "settled" } else { "moving" }
        );
    })
}

/// Serial ports and V4L2 cameras.
pub fn devices(args: DevicesArgs) -> anyhow::Result<()> {
    let ports: Vec<serde_json::Value> = serialport::available_ports()
        .unwrap_or_default()
        .into_iter()
        .map(|p| serde_json::json!({"port": p.port_name, "kind": format!("{:?}", p.port_type)}))
        .collect();
    let mut cameras: Vec<String> = std::fs::read_dir("/dev")
        .map(|d| {
            d.filter_map(Result::ok)
                .map(|e| e.path().display().to_string())
                .filter(|p| p.starts_with("/dev/video"))
                .collect()
        })
        .unwrap_or_default();
    cameras.sort();
    let v = serde_json::json!({"serial_ports": ports, "cameras": cameras});
    super::print_json_or(args.json, &v, || {
        println!(
            "serial ports: {}",
            if ports.is_empty() {
                "none".into()
            } else {
                ports
                    .iter()
                    .map(|p| p["port"].as_str().unwrap_or("?").to_owned())
                    .collect::<Vec<_>>()
                    .join(", ")
            }
        );
        println!(
            "cameras: {}",
            if cameras.is_empty() {
                "none".into()
            } else {
                cameras.join(", ")
            }
        );
    })
}
