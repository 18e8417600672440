//! The simulated station: scene, renderer, galvo dynamics, rangefinder
//! physics and hidden ground truth, behind the same device traits as real
//! hardware. Deterministic from a seed.

pub mod backdrop;
mod devices;
pub mod hash;
pub mod markers;
pub mod params;
pub mod realism;
pub mod render;
pub mod scene;
pub mod trajectory;
mod truth;
pub mod world;

use std::sync::{Arc, Mutex};
use std::time::Instant;

pub use devices::{SimCamera, SimGalvo, SimRangefinder};
pub use truth::{GroundTruth, SimControl, TruthSnapshot};
pub use world::SimWorld;

use crate::config::StationConfig;
use crate::devices::GalvoLimits;

/// The simulator could not do what was asked.
#[derive(Debug, thiserror::Error)]
pub enum SimError {
    /// A torch tag names a marker its dictionary does not have.
    #[error("torch tag {id}: {dictionary} has no marker {id} ({reason})")]
    Marker {
        /// The dictionary's name.
        dictionary: String,
        /// The marker id.
        id: i32,
        /// OpenCV's reason.
        reason: String,
    },
    /// A ChArUco calibration target OpenCV cannot lay out.
    #[error("ChArUco target: {0}")]
    Board(String),
    /// A plate distance outside the simulated room.
    #[error("plate distance: expected 100–10 000 mm, found {found_mm}")]
    PlateDistance {
        /// The distance asked for, mm.
        found_mm: f64,
    },
    /// Another thread panicked while it held the simulated world.
    #[error("the simulated world is poisoned (a simulator thread failed)")]
    Poisoned,
    /// The built-in station file does not parse.
    #[error(transparent)]
    Config(#[from] crate::config::ConfigError),
}

/// A simulated rig: one world shared by its devices and its truth handles.
pub struct SimRig {
    world: devices::Shared,
    realtime: bool,
    limits: GalvoLimits,
    resolution: (u32, u32),
}

impl SimRig {
    /// Builds the rig of a station configuration.
    pub fn new(config: &StationConfig) -> Result<Self, SimError> {
        let world = SimWorld::new(config)?;
        let nominal = config.galvo.model();
        let limits = GalvoLimits {
            max_mechanical_rad: config.galvo.max_mechanical_deg.to_radians(),
            x_map: nominal.x_map,
            y_map: nominal.y_map,
        };
        Ok(Self {
            resolution: (world.truth.camera.width, world.truth.camera.height),
            world: Arc::new(Mutex::new(world)),
            realtime: config.sim.realtime,
            limits,
        })
    }

    /// A read-only handle on the simulator's truth (evaluation, tests).
    pub fn ground_truth(&self) -> GroundTruth {
        GroundTruth {
            world: self.world.clone(),
        }
    }

    /// A handle that steers the scenario (torch pose, condition, plate).
    pub fn control(&self) -> SimControl {
        SimControl {
            world: self.world.clone(),
        }
    }

    /// The three devices.
    pub fn into_devices(self) -> (SimCamera, SimGalvo, SimRangefinder) {
        let started = Instant::now();
        if self.realtime
            && let Ok(mut w) = self.world.lock()
        {
            w.start_wall_clock(started);
        }
        (
            SimCamera {
                world: self.world.clone(),
                realtime: self.realtime,
                started,
                resolution: self.resolution,
                feed: None,
            },
            SimGalvo {
                world: self.world.clone(),
                limits: self.limits,
            },
            SimRangefinder {
                world: self.world,
                realtime: self.realtime,
                continuous: false,
                last: None,
            },
        )
    }
}
pub mod dataset;
pub mod emulate;
