//! Device protocols as pure functions over bytes: encoders, and streaming
//! decoders that resynchronize byte by byte after garbage, bad checksums or
//! truncated frames, lose no valid frame that follows, and count what they
//! rejected. No I/O here: the serial drivers and the emulators feed them.

pub mod ascii;
pub mod benewake;
pub mod galvo_bridge;
pub mod jrt;

use serde::Serialize;

/// One distance reading decoded from a rangefinder's byte stream.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct RangeFrame {
    /// `None` when the device marks the reading invalid.
    pub distance_mm: Option<f64>,
    pub strength: u16,
    pub status: crate::devices::RangeStatus,
}

/// Counts what a decoder throws away: each run of skipped bytes once.
#[derive(Debug, Clone, Copy, Default)]
pub struct Rejects {
    pub count: usize,
    skipping: bool,
}

impl Rejects {
    /// Bytes were skipped (a new run counts once).
    pub fn skipped(&mut self) {
        if !self.skipping {
            self.count += 1;
            self.skipping = true;
        }
    }

    /// A frame was accepted: the next skip starts a new run.
    pub fn accepted(&mut self) {
        self.skipping = false;
    }
}

/// A streaming decoder: bytes in, frames out.
pub trait Decoder: Send {
    /// Feeds bytes; returns the frames completed by them, in order.
    fn push(&mut self, bytes: &[u8]) -> Vec<RangeFrame>;
    /// Candidate frames and garbage runs discarded so far.
    fn rejected(&self) -> usize;
}

/// The rangefinder protocols we speak.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, serde::Deserialize, clap::ValueEnum)]
#[serde(rename_all = "lowercase")]
#[value(rename_all = "lowercase")]
pub enum RangeProtocol {
    /// Benewake TF family (9-byte frames, checksum).
    Benewake,
    /// JRT-style mm-class modules.
    Jrt,
    /// An ASCII bridge.
    Ascii,
}

impl RangeProtocol {
    pub fn parse(s: &str) -> Option<Self> {
        match s {
            "benewake" => Some(Self::Benewake),
            "jrt" => Some(Self::Jrt),
            "ascii" => Some(Self::Ascii),
            _ => None,
        }
    }

    pub fn name(self) -> &'static str {
        match self {
            Self::Benewake => "benewake",
            Self::Jrt => "jrt",
            Self::Ascii => "ascii",
        }
    }

    /// A decoder for this protocol (Benewake in its default cm mode).
    pub fn decoder(self) -> Box<dyn Decoder> {
        match self {
            Self::Benewake => Box::new(benewake::Parser::new(benewake::Unit::Cm)),
            Self::Jrt => Box::new(jrt::Parser::default()),
            Self::Ascii => Box::new(ascii::Parser::default()),
        }
    }
}
