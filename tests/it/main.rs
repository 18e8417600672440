//! Every integration test of `ylgs`, in one binary (one link per change of
//! the library, not one per area). One module per area; `support` holds the
//! helpers and the shared fixtures.
//!
//! Two tiers (docs/CONTRIBUTING.md): the end-to-end tests — the whole
//! calibration chain, real-time runs of the station, the broker outage —
//! are `#[ignore = "end-to-end …"]`, so `make check` (plain `cargo test`)
//! leaves them out and `make test` runs them with `--include-ignored`.
//! `make check TEST=plant` runs one area with its end-to-end tests.

#![allow(clippy::unwrap_used, clippy::expect_used, missing_docs)]

mod support;

mod calibration;
mod calibration_report;
mod cli;
mod detect_cli;
mod geometry_vs_opencv;
mod help;
mod journal;
mod layout;
mod plant;
mod readme;
mod recording;
mod serial;
mod sim;
mod sim_calibration;
mod station;
mod stations;
mod trust;
mod ui;
mod verification;
mod vision;
