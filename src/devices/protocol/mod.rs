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
    /// Signal strength in device units.
    pub strength: u16,
    /// Whether the reading is valid, and why not.
    pub status: crate::devices::RangeStatus,
}

/// Counts what a decoder throws away: each run of skipped bytes once.
#[derive(Debug, Clone, Copy, Default)]
pub struct Rejects {
    /// Runs of bytes skipped so far.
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

pub use crate::config::RangeProtocol;

impl RangeProtocol {
    /// A decoder for this protocol (Benewake in its default cm mode).
    pub fn decoder(self) -> Box<dyn Decoder> {
        match self {
            Self::Benewake => Box::new(benewake::Parser::new(benewake::Unit::Cm)),
            Self::Jrt => Box::new(jrt::Parser::default()),
            Self::Ascii => Box::new(ascii::Parser::default()),
        }
    }
}

/// The protocol `bytes` look like: the one whose decoder reads the most
/// frames from them, at least two; `None` when no decoder reads two.
pub fn sniff(bytes: &[u8]) -> Option<RangeProtocol> {
    [
        RangeProtocol::Benewake,
        RangeProtocol::Jrt,
        RangeProtocol::Ascii,
    ]
    .into_iter()
    .map(|p| (p, p.decoder().push(bytes).len()))
    .filter(|&(_, frames)| frames >= 2)
    .max_by_key(|&(_, frames)| frames)
    .map(|(p, _)| p)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sniff_names_the_protocol_a_stream_speaks() {
        let benewake: Vec<u8> = (0..20)
            .flat_map(|i| benewake::encode(100 + i, 900, benewake::temperature_raw(35.0)))
            .collect();
        assert_eq!(sniff(&benewake), Some(RangeProtocol::Benewake));
        let jrt: Vec<u8> = (0..20)
            .flat_map(|i| jrt::encode_result(1000 + i, 900))
            .collect();
        assert_eq!(sniff(&jrt), Some(RangeProtocol::Jrt));
        let ascii: String = (0..20)
            .map(|i| ascii::encode_reading(1000.0 + f64::from(i), 900))
            .collect();
        assert_eq!(sniff(ascii.as_bytes()), Some(RangeProtocol::Ascii));
        let noise: Vec<u8> = (0..4096u32)
            .map(|i| (i.wrapping_mul(2_654_435_761) >> 13) as u8)
            .collect();
        assert_eq!(sniff(&noise), None);
        assert_eq!(sniff(&[]), None);
    }
}
