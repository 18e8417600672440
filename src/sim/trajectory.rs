//! The simulated welder: the torch visits the layout's holes in sequence —
//! move, settle, weld with the arc on, lift — with slow changes of attitude
//! and a small hand tremor. Ground truth of the tip and of the hole being
//! welded comes from here.

use std::time::Duration;

use nalgebra::{Isometry3, Point3, Rotation3, Translation3, UnitQuaternion, Vector3};

use super::scene::{Plate, TorchModel};

/// The phases of one hole's cycle: moving to the hole (lifted), seconds.
pub const MOVE_S: f64 = 1.6;
/// Settling at the hole before the arc, seconds.
pub const SETTLE_S: f64 = 0.5;
/// Welding (arc on), seconds.
pub const WELD_S: f64 = 2.0;
/// Lifting off after the weld, seconds.
pub const LIFT_S: f64 = 0.3;
/// One hole's cycle, seconds.
pub const CYCLE_S: f64 = MOVE_S + SETTLE_S + WELD_S + LIFT_S;
/// Tip stand-off above the plate while welding, mm.
pub const STANDOFF_MM: f64 = 3.0;

/// The torch state at one instant.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TorchState {
    /// The torch pose (torch frame in the camera frame).
    pub cam_from_torch: Isometry3<f64>,
    /// Whether the arc burns.
    pub arc_on: bool,
    /// Index into the layout of the hole being welded (arc on) or approached.
    pub hole_index: usize,
}

/// The rotation that takes the torch's nozzle axis onto `nozzle_dir` and its
/// face normal as close as possible to `face_dir` (camera frame).
pub fn torch_attitude(
    torch: &TorchModel,
    nozzle_dir: &Vector3<f64>,
    face_dir: &Vector3<f64>,
) -> UnitQuaternion<f64> {
    let frame = |a: Vector3<f64>, b: Vector3<f64>| {
        let a = a.normalize();
        let b = (b - a * a.dot(&b)).normalize();
        Rotation3::from_basis_unchecked(&[a, b, a.cross(&b)])
    };
    let ft = frame(torch.tip - torch.nozzle_start, Vector3::z());
    let fc = frame(*nozzle_dir, *face_dir);
    UnitQuaternion::from_rotation_matrix(&(fc * ft.transpose()))
}

/// The pose that puts the tip at `tip_in_cam` with the nominal attitude
/// for that spot plus extra (roll, pitch, yaw) in radians.
pub fn pose_for_tip(
    torch: &TorchModel,
    plate: &Plate,
    tip_in_cam: &Point3<f64>,
    extra_rpy: [f64; 3],
) -> Isometry3<f64> {
    let n_plate = plate.cam_from_plate.rotation * Vector3::z(); // towards camera
    // Nozzle into the plate, leaning so the body sits above the tip in the image.
    let nozzle_dir = -n_plate * 0.82 + Vector3::new(0.0, 0.57, 0.0);
    let face_dir = -tip_in_cam.coords.normalize();
    let base = torch_attitude(torch, &nozzle_dir, &face_dir);
    let extra = UnitQuaternion::from_euler_angles(extra_rpy[0], extra_rpy[1], extra_rpy[2]);
    let rot = extra * base;
    let t = tip_in_cam.coords - rot * torch.tip.coords;
    Isometry3::from_parts(Translation3::from(t), rot)
}

fn smoothstep5(x: f64) -> f64 {
    let x = x.clamp(0.0, 1.0);
    x * x * x * (10.0 - 15.0 * x + 6.0 * x * x)
}

/// The welder's path over the plate.
#[derive(Debug, Clone)]
pub struct Trajectory {
    seed: u64,
    tilted: Option<crate::config::TiltedWelds>,
}

/// `pose` turned about its tip (`tip_in_cam`) so that its nozzle axis
/// leans `by_rad` further from the plate's inward normal `into_plate`.
fn tilted_further(
    pose: &Isometry3<f64>,
    torch: &TorchModel,
    into_plate: &Vector3<f64>,
    by_rad: f64,
) -> Isometry3<f64> {
    let axis = pose.rotation * (torch.tip - torch.nozzle_start).normalize();
    let Some(turn_axis) = nalgebra::Unit::try_new(into_plate.cross(&axis), 1e-9) else {
        return *pose;
    };
    let turn = UnitQuaternion::from_axis_angle(&turn_axis, by_rad);
    let tip = pose.transform_point(&torch.tip);
    let rot = turn * pose.rotation;
    Isometry3::from_parts(Translation3::from(tip.coords - rot * torch.tip.coords), rot)
}

impl Trajectory {
    /// A path over the holes in layout order; the seed sets the hand's wobble.
    pub fn new(seed: u64) -> Self {
        Self { seed, tilted: None }
    }

    /// The same path, with some welds made tilted further (none: none).
    pub fn with_tilted_welds(mut self, tilted: Option<crate::config::TiltedWelds>) -> Self {
        self.tilted = tilted;
        self
    }

    /// How much of the extra tilt is on at `within` s into hole `idx`'s
    /// cycle (after hole `prev`): it comes and goes over the move.
    fn tilt_share(&self, idx: usize, prev: usize, within: f64) -> f64 {
        let Some(t) = &self.tilted else {
            return 0.0;
        };
        let (now, before) = (t.tilts(idx), t.tilts(prev));
        let s = smoothstep5(within / MOVE_S);
        match (before, now) {
            (false, true) => s,
            (true, true) => 1.0,
            (true, false) => 1.0 - s,
            (false, false) => 0.0,
        }
    }

    fn wobble(&self, t: f64, k: f64) -> f64 {
        let phase = (self.seed % 997) as f64 * 0.37 + k;
        (t * (0.23 + 0.05 * k) + phase).sin() * 0.6
            + (t * (0.61 + 0.03 * k) + 2.0 * phase).sin() * 0.4
    }

    /// The state at time `time`; the true tool offset is in `torch.tip`.
    pub fn state_at(&self, time: Duration, torch: &TorchModel, plate: &Plate) -> TorchState {
        let t = time.as_secs_f64();
        let n = plate.layout().holes.len().max(1);
        let cycle = (t / CYCLE_S).floor();
        let within = t - cycle * CYCLE_S;
        let idx = (cycle as usize) % n;
        let prev = (idx + n - 1) % n;
        let hole_xy = |i: usize| {
            plate
                .layout()
                .holes
                .get(i)
                .map_or((0.0, 0.0), |h| (h.x_mm, h.y_mm))
        };
        let (hx, hy) = hole_xy(idx);
        let (px, py) = hole_xy(prev);
        // Position over the plate (W) with lift during the move.
        let (x, y, lift) = if within < MOVE_S {
            let s = smoothstep5(within / MOVE_S);
            (
                px + (hx - px) * s,
                py + (hy - py) * s,
                35.0 * (std::f64::consts::PI * s).sin() + STANDOFF_MM,
            )
        } else if within < MOVE_S + SETTLE_S {
            let s = smoothstep5((within - MOVE_S) / SETTLE_S);
            (hx, hy, STANDOFF_MM + 6.0 * (1.0 - s))
        } else {
            (hx, hy, STANDOFF_MM)
        };
        let arc_on = (MOVE_S + SETTLE_S..MOVE_S + SETTLE_S + WELD_S).contains(&within);
        // Hand tremor: sub-millimetre, a few hertz.
        let tremor = Vector3::new(
            (t * 37.0).sin() * 0.25,
            (t * 29.0 + 1.0).sin() * 0.25,
            (t * 23.0).sin() * 0.15,
        );
        let tip_in_plate = Point3::new(x, y, lift) + tremor;
        let tip_in_cam = plate.cam_from_plate.transform_point(&tip_in_plate);
        let rpy = [
            self.wobble(t, 0.0) * 0.06,
            self.wobble(t, 1.0) * 0.08,
            self.wobble(t, 2.0) * 0.10,
        ];
        let mut cam_from_torch = pose_for_tip(torch, plate, &tip_in_cam, rpy);
        let share = self.tilt_share(idx, prev, within);
        if let Some(t) = &self.tilted
            && share > 0.0
        {
            let into_plate = -(plate.cam_from_plate.rotation * Vector3::z());
            cam_from_torch = tilted_further(
                &cam_from_torch,
                torch,
                &into_plate,
                share * t.by_deg.to_radians(),
            );
        }
        TorchState {
            cam_from_torch,
            arc_on,
            hole_index: idx,
        }
    }
}
