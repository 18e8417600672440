//! Detectors, image I/O and the inference runtime they share.

pub mod image_io;
pub mod runtime;
