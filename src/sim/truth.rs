//! Ground truth and scenario control of the simulated station. These handles
//! are for evaluation, tests and datasets; the engine never receives them.

use nalgebra::{Isometry3, Point2, Point3};

use super::devices::Shared;
use super::params::TrueParameters;
use super::world::BeamTruth;
use crate::config::Condition;

/// The truth at one instant.
#[derive(Debug, Clone, PartialEq)]
pub struct TruthSnapshot {
    /// Simulation clock time.
    pub time: std::time::Duration,
    /// The torch pose, when a torch is in the scene.
    pub cam_from_torch: Option<Isometry3<f64>>,
    /// The true nozzle tip, camera frame, mm.
    pub tip_in_cam: Option<Point3<f64>>,
    /// Whether the arc burns.
    pub arc_on: bool,
    /// The hole being welded (arc on), by id.
    pub welding_hole: Option<String>,
    /// Where the beam lands.
    pub beam: Option<BeamTruth>,
    /// True pixels of the four sticker centres (camera sees them or not).
    pub sticker_pixels: Vec<Option<Point2<f64>>>,
}

/// Read-only access to the simulator's truth.
#[derive(Clone)]
pub struct GroundTruth {
    pub(crate) world: Shared,
}

impl GroundTruth {
    /// The hidden true parameters.
    pub fn parameters(&self) -> Option<TrueParameters> {
        self.world.lock().ok().map(|w| w.truth.clone())
    }

    /// The true nozzle tip at station time `t`, camera frame, mm.
    pub fn tip_at(&self, t: std::time::Duration) -> Option<Point3<f64>> {
        self.world.lock().ok()?.tip_in_cam_at(t)
    }

    /// The true nozzle axis (unit, body → tip) at station time `t`,
    /// camera frame.
    pub fn nozzle_axis_at(&self, t: std::time::Duration) -> Option<nalgebra::Vector3<f64>> {
        self.world.lock().ok()?.nozzle_axis_in_cam_at(t)
    }

    /// The hole being welded at station time `t`, by id (none with the arc
    /// off or a fixed torch).
    pub fn welding_hole_at(&self, t: std::time::Duration) -> Option<String> {
        self.world.lock().ok()?.welding_hole_at(t)
    }

    /// Everything true about the current instant.
    pub fn snapshot(&self) -> Option<TruthSnapshot> {
        let w = self.world.lock().ok()?;
        let state = w.torch_state();
        let pose = state.map(|s| s.cam_from_torch);
        let arc_on = state.is_some_and(|s| s.arc_on);
        let welding_hole = state
            .filter(|s| s.arc_on && w.static_torch.is_none())
            .and_then(|s| w.plate.layout().holes.get(s.hole_index))
            .map(|h| h.id.clone());
        let sticker_pixels = w
            .torch
            .sticker_points()
            .iter()
            .map(|p| pose.and_then(|pose| w.truth.camera.project(&pose.transform_point(p)).ok()))
            .collect();
        Some(TruthSnapshot {
            time: w.clock(),
            cam_from_torch: pose,
            tip_in_cam: w.tip_in_cam(),
            arc_on,
            welding_hole,
            beam: w.beam_truth(),
            sticker_pixels,
        })
    }
}

/// Scenario control: fixed poses, conditions, arc, laser, noise.
#[derive(Clone)]
pub struct SimControl {
    pub(crate) world: Shared,
}

impl SimControl {
    fn with(&self, f: impl FnOnce(&mut super::world::SimWorld)) {
        if let Ok(mut w) = self.world.lock() {
            f(&mut w);
        }
    }

    /// Holds the torch at a fixed pose (`None`: back to the trajectory).
    pub fn set_static_torch(&self, pose: Option<Isometry3<f64>>) {
        self.with(|w| w.set_static_torch(pose));
    }

    /// Sets how a held torch moves from the next hold on.
    pub fn set_hold(&self, hold: crate::config::Hold) {
        self.with(|w| w.set_hold(hold));
    }

    /// Moves the plate to another nominal distance along the optical axis.
    pub fn place_plate(&self, distance_mm: f64) -> Result<(), super::SimError> {
        let mut w = self.world.lock().map_err(|_| super::SimError::Poisoned)?;
        w.place_plate(distance_mm)
    }

    /// Advances the simulation clock to `t` (since the world started),
    /// integrating the galvo's dynamics; an earlier `t` changes nothing. A
    /// device emulator with no camera frames keeps the world's time so.
    pub fn advance_to(&self, t: std::time::Duration) {
        self.with(|w| w.advance_to(t));
    }

    /// Takes the torch out of the scene, or puts it back.
    pub fn set_torch_hidden(&self, hidden: bool) {
        self.with(|w| w.torch_hidden = hidden);
    }

    /// Sets the scene condition.
    pub fn set_condition(&self, c: Condition) {
        self.with(|w| w.condition = c);
    }

    /// Forces the arc on or off; `None` follows the trajectory.
    pub fn force_arc(&self, on: Option<bool>) {
        self.with(|w| w.arc_forced = on);
    }

    /// Switches the laser on or off.
    pub fn set_laser(&self, on: bool) {
        self.with(|w| w.laser_on = on);
    }

    /// Switches sensor noise on or off.
    pub fn set_noise(&self, on: bool) {
        self.with(|w| w.noise = on);
    }

    /// The pose that puts the true tip at a point with extra attitude.
    pub fn pose_for_tip(
        &self,
        tip_in_cam: &Point3<f64>,
        extra_rpy: [f64; 3],
    ) -> Option<Isometry3<f64>> {
        let w = self.world.lock().ok()?;
        Some(super::trajectory::pose_for_tip(
            &w.torch, &w.plate, tip_in_cam, extra_rpy,
        ))
    }

    /// Holds the torch with its tip on a point of the plate (plate frame,
    /// mm), turned by `extra_rpy` — the technician resting the nozzle in a
    /// hole's mouth for tool calibration.
    pub fn hold_tip_on_plate(
        &self,
        point_in_plate: &Point2<f64>,
        extra_rpy: [f64; 3],
    ) -> Result<(), super::SimError> {
        let mut w = self.world.lock().map_err(|_| super::SimError::Poisoned)?;
        let tip = w.plate.cam_from_plate.transform_point(&Point3::new(
            point_in_plate.x,
            point_in_plate.y,
            0.0,
        ));
        let pose = super::trajectory::pose_for_tip(&w.torch, &w.plate, &tip, extra_rpy);
        w.set_static_torch(Some(pose));
        w.torch_hidden = false;
        Ok(())
    }

    /// The torch model (fiducial layout) the simulator uses.
    pub fn torch_model(&self) -> Option<super::scene::TorchModel> {
        self.world.lock().ok().map(|w| (*w.torch).clone())
    }
}
