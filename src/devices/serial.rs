//! Real serial drivers (serialport): a rangefinder speaking Benewake,
//! JRT-style or ASCII, and the galvo bridge. A port that disappears is
//! reported as `Disconnected` and reopened with backoff on later calls;
//! nothing blocks longer than the caller's timeout and nothing panics.

use std::io::{Read, Write};
use std::path::PathBuf;
use std::time::{Duration, Instant};

use serialport::SerialPort;

use super::protocol::galvo_bridge::{self, Reply, Request};
use super::protocol::{Decoder, RangeFrame, RangeProtocol, ascii, jrt};
use super::{DeviceError, Galvo, GalvoLimits, GalvoState, RangeReading, Rangefinder};
use crate::geometry::GalvoCodes;

/// Reopening a lost port: waits double from 100 ms up to 2 s.
#[derive(Debug, Clone)]
struct Backoff {
    next_try: Option<Instant>,
    wait: Duration,
}

impl Backoff {
    fn new() -> Self {
        Self {
            next_try: None,
            wait: Duration::from_millis(100),
        }
    }

    fn ready(&self) -> bool {
        self.next_try.is_none_or(|t| Instant::now() >= t)
    }

    fn failed(&mut self) {
        self.next_try = Some(Instant::now() + self.wait);
        self.wait = (self.wait * 2).min(Duration::from_secs(2));
    }

    fn succeeded(&mut self) {
        *self = Self::new();
    }
}

/// A serial port that reopens itself.
struct Link {
    name: String,
    path: PathBuf,
    baud: u32,
    port: Option<Box<dyn SerialPort>>,
    backoff: Backoff,
}

impl Link {
    fn new(name: String, path: PathBuf, baud: u32) -> Self {
        Self {
            name,
            path,
            baud,
            port: None,
            backoff: Backoff::new(),
        }
    }

    fn lost(&self) -> DeviceError {
        DeviceError::Disconnected {
            device: format!("{} ({})", self.name, self.path.display()),
        }
    }

    fn port(&mut self) -> Result<&mut Box<dyn SerialPort>, DeviceError> {
        if self.port.is_none() {
            if !self.backoff.ready() {
                return Err(self.lost());
            }
            match serialport::new(self.path.to_string_lossy(), self.baud)
                .timeout(Duration::from_millis(10))
                .open()
            {
                Ok(p) => {
                    self.backoff.succeeded();
                    self.port = Some(p);
                }
                Err(_) => {
                    self.backoff.failed();
                    return Err(self.lost());
                }
            }
        }
        let lost = self.lost();
        self.port.as_mut().ok_or(lost)
    }

    fn drop_port(&mut self) -> DeviceError {
        self.port = None;
        self.backoff.failed();
        self.lost()
    }

    fn write(&mut self, bytes: &[u8]) -> Result<(), DeviceError> {
        let r = self.port()?.write_all(bytes);
        r.map_err(|_| self.drop_port())
    }

    /// Reads what is there (waiting at most the port's short timeout).
    fn read(&mut self, buf: &mut [u8]) -> Result<usize, DeviceError> {
        match self.port()?.read(buf) {
            Ok(0) => Err(self.drop_port()),
            Ok(n) => Ok(n),
            Err(e) if e.kind() == std::io::ErrorKind::TimedOut => Ok(0),
            Err(e) if e.kind() == std::io::ErrorKind::Interrupted => Ok(0),
            Err(_) => Err(self.drop_port()),
        }
    }
}

/// How long a single shot waits for its answer before asking again.
const SHOT_RETRY: Duration = Duration::from_millis(60);

/// A rangefinder on a serial port.
pub struct SerialRangefinder {
    link: Link,
    protocol: RangeProtocol,
    decoder: Box<dyn Decoder>,
    pending: std::collections::VecDeque<RangeFrame>,
    continuous: bool,
    started: Instant,
    received: usize,
    sample: Vec<u8>,
}

/// How many of the first bytes a rangefinder sent are kept for
/// [`SerialRangefinder::first_bytes`].
const SAMPLE_BYTES: usize = 4096;

impl SerialRangefinder {
    /// A rangefinder speaking `protocol` on the port at `path`, `baud` baud; the port opens on first use.
    pub fn new(path: PathBuf, baud: u32, protocol: RangeProtocol) -> Self {
        Self {
            link: Link::new(format!("{} rangefinder", protocol.name()), path, baud),
            protocol,
            decoder: protocol.decoder(),
            pending: Default::default(),
            continuous: protocol == RangeProtocol::Benewake,
            started: Instant::now(),
            received: 0,
            sample: Vec::new(),
        }
    }

    /// Frames rejected by the decoder so far.
    pub fn rejected(&self) -> usize {
        self.decoder.rejected()
    }

    /// Bytes read from the port so far.
    pub fn bytes_received(&self) -> usize {
        self.received
    }

    /// The first bytes read from the port (up to 4 KiB), to tell which
    /// protocol a device speaks when its frames do not parse
    /// ([`crate::devices::protocol::sniff`]).
    pub fn first_bytes(&self) -> &[u8] {
        &self.sample
    }

    fn request_one(&mut self) -> Result<(), DeviceError> {
        match self.protocol {
            RangeProtocol::Benewake => Ok(()),
            RangeProtocol::Jrt => self.link.write(&jrt::single_shot()),
            RangeProtocol::Ascii => self.link.write(ascii::seal("S").as_bytes()),
        }
    }

    /// The next decoded frame, waiting at most `timeout`.
    pub fn next_frame(&mut self, timeout: Duration) -> Result<RangeFrame, DeviceError> {
        let deadline = Instant::now() + timeout;
        loop {
            if let Some(f) = self.pending.pop_front() {
                return Ok(f);
            }
            let mut buf = [0u8; 512];
            let n = self.link.read(&mut buf)?;
            self.received += n;
            let keep = n.min(SAMPLE_BYTES - self.sample.len().min(SAMPLE_BYTES));
            self.sample.extend_from_slice(&buf[..keep]);
            self.pending.extend(self.decoder.push(&buf[..n]));
            if self.pending.is_empty() && Instant::now() >= deadline {
                return Err(DeviceError::Timeout {
                    device: self.link.name.clone(),
                    timeout,
                });
            }
        }
    }

    fn to_reading(&self, f: RangeFrame) -> RangeReading {
        RangeReading {
            distance_mm: f.distance_mm,
            strength: f.strength,
            status: f.status,
            timestamp: self.started.elapsed(),
        }
    }
}

impl Rangefinder for SerialRangefinder {
    fn name(&self) -> &str {
        &self.link.name
    }

    fn single_shot(&mut self, timeout: Duration) -> Result<RangeReading, DeviceError> {
        self.pending.clear();
        if self.continuous {
            // A streaming module: the next frame is the measurement.
            let f = self.next_frame(timeout)?;
            return Ok(self.to_reading(f));
        }
        // Ask, and ask again when an answer was lost (broken or silent).
        let deadline = Instant::now() + timeout;
        loop {
            self.request_one()?;
            let left = deadline.saturating_duration_since(Instant::now());
            match self.next_frame(left.min(SHOT_RETRY)) {
                Ok(f) => return Ok(self.to_reading(f)),
                Err(DeviceError::Timeout { .. }) if Instant::now() < deadline => {}
                Err(e) => return Err(e),
            }
        }
    }

    fn set_continuous(&mut self, on: bool) -> Result<(), DeviceError> {
        match self.protocol {
            RangeProtocol::Benewake => {}
            RangeProtocol::Jrt => self.link.write(&jrt::continuous(on))?,
            RangeProtocol::Ascii => self
                .link
                .write(ascii::seal(if on { "C 1" } else { "C 0" }).as_bytes())?,
        }
        self.continuous = on || self.protocol == RangeProtocol::Benewake;
        Ok(())
    }

    fn next_reading(&mut self, timeout: Duration) -> Result<RangeReading, DeviceError> {
        let f = self.next_frame(timeout)?;
        Ok(self.to_reading(f))
    }
}

/// The galvo bridge on a serial port (docs/protocols/galvo-bridge.md).
pub struct SerialGalvo {
    link: Link,
    limits: GalvoLimits,
    seq: u16,
    inbox: Vec<u8>,
    /// Answer timeout per try.
    pub timeout: Duration,
    /// Tries per request before it fails.
    pub tries: usize,
    /// Replies refused (bad checksum, malformed, stale sequence).
    pub rejected: usize,
}

impl SerialGalvo {
    /// The galvo bridge on the port at `path`, `baud` baud; the port opens on first use.
    pub fn new(path: PathBuf, baud: u32, limits: GalvoLimits) -> Self {
        Self {
            link: Link::new("galvo bridge".into(), path, baud),
            limits,
            seq: 0,
            inbox: Vec::new(),
            timeout: Duration::from_millis(50),
            tries: 3,
            rejected: 0,
        }
    }

    /// Sends a request and waits for its answer (retrying on silence).
    pub fn request(&mut self, r: Request) -> Result<Reply, DeviceError> {
        for _ in 0..self.tries.max(1) {
            self.seq = self.seq.wrapping_add(1);
            let seq = self.seq;
            self.link
                .write(galvo_bridge::encode_request(seq, &r).as_bytes())?;
            let deadline = Instant::now() + self.timeout;
            while Instant::now() < deadline {
                let mut buf = [0u8; 256];
                let n = self.link.read(&mut buf)?;
                self.inbox.extend_from_slice(&buf[..n]);
                let mut dropped = 0;
                for line in ascii::take_lines(&mut self.inbox, &mut dropped) {
                    match galvo_bridge::decode_reply(&line) {
                        Ok((s, reply)) if s == seq => return Ok(reply),
                        _ => self.rejected += 1,
                    }
                }
                self.rejected += dropped;
            }
        }
        Err(DeviceError::Timeout {
            device: self.link.name.clone(),
            timeout: self.timeout * self.tries.max(1) as u32,
        })
    }

    fn refused(&self, code: u32, text: String) -> DeviceError {
        DeviceError::Failed {
            device: self.link.name.clone(),
            message: format!("error {code}: {text}"),
        }
    }
}

impl Galvo for SerialGalvo {
    fn name(&self) -> &str {
        &self.link.name
    }

    fn limits(&self) -> GalvoLimits {
        self.limits
    }

    fn command(&mut self, codes: GalvoCodes) -> Result<(), DeviceError> {
        match self.request(Request::Set {
            x: codes.x,
            y: codes.y,
        })? {
            Reply::Ok { .. } => Ok(()),
            Reply::Error { code, text } => Err(self.refused(code, text)),
            other => Err(self.refused(0, format!("unexpected answer {other:?}"))),
        }
    }

    fn state(&mut self) -> Result<GalvoState, DeviceError> {
        match self.request(Request::Query)? {
            Reply::Position { x, y, settled } => Ok(GalvoState {
                commanded: GalvoCodes { x, y },
                // The bridge reports the applied position, not the mirrors'.
                position_codes: [f64::from(x), f64::from(y)],
                settled,
            }),
            Reply::Error { code, text } => Err(self.refused(code, text)),
            other => Err(self.refused(0, format!("unexpected answer {other:?}"))),
        }
    }
}
