//! Experiments and benchmarks: per-stage timings (`ylgs bench`).

pub mod bench;
pub mod tables;
