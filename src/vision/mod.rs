//! Detectors and the inference runtime they share.

pub mod runtime;
