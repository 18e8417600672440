//! YLGS: locates a welding-torch tip in 3D with a camera, a galvo-steered
//! laser rangefinder and a laser-spot detector, and names the tube-sheet hole
//! just welded. See `docs/ARCHITECTURE.md` for the modules and data flow.

pub mod calibration;
pub mod cli;
pub mod config;
pub mod devices;
pub mod engine;
pub mod eval;
pub mod frame;
pub mod geometry;
pub mod kinds;
pub mod layout;
pub mod plant;
pub mod record;
pub mod report;
pub mod sim;
pub mod station;
pub mod ui;
pub mod util;
pub mod vision;
