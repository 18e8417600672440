//! The simulated world: true parameters, scene, clock, galvo dynamics,
//! rangefinder physics and the per-frame conditions. Devices and the
//! ground-truth handle share one world behind a mutex.

use std::sync::Arc;
use std::time::{Duration, Instant};

use nalgebra::{Isometry3, Point2, Point3, Vector3};
use rand::{RngExt, SeedableRng};
use rand_pcg::Pcg64;

use super::hash::{mix64, unit, value_noise};
use super::params::TrueParameters;
use super::realism::{HoldMotion, RangePhysics, footprint_offsets};
use super::render::{Blob, FrameInputs, Haze, Renderer, SensorFormat, SpotLook};
use super::scene::{Hit, Plate, SceneView, TorchModel};
use super::trajectory::{TorchState, Trajectory};
use crate::config::{Condition, RangeNoise, StationConfig};
use crate::devices::{Frame, GalvoState, Image, RANGE_WINDOW_MM, RangeReading, RangeStatus};
use crate::geometry::dynamics::{AxisState, DiscreteSecondOrder};
use crate::geometry::{BeamRay, GalvoCodes, MirrorAngles};

/// Integration step of the galvo dynamics.
const GALVO_STEP: Duration = Duration::from_micros(10);
/// Exposure at which the renderer's reference level applies.
const REFERENCE_EXPOSURE_MS: f64 = 4.0;

/// Where the beam lands now, for ground truth.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BeamTruth {
    /// The true beam leaving the head, camera frame.
    pub beam_in_cam: BeamRay,
    /// The first surface the beam hits, if any.
    pub hit: Option<Hit>,
    /// True optical path the rangefinder measures (inside the head + outside), mm.
    pub optical_path_mm: Option<f64>,
    /// The spot's true pixel, when the camera sees it.
    pub spot_pixel: Option<Point2<f64>>,
}

/// The state of the simulated world.
pub struct SimWorld {
    /// The station file the world was built from.
    pub config: StationConfig,
    /// The hidden true parameters.
    pub truth: TrueParameters,
    /// The plate, at its true pose (shared with a frame being rendered
    /// outside the world's lock).
    pub plate: Arc<Plate>,
    /// The torch model with its true tip (shared like the plate).
    pub torch: Arc<TorchModel>,
    trajectory: Trajectory,
    /// The scene condition the renderer draws.
    pub condition: Condition,
    /// The camera's renderer for the plate where it is now (`None`: the
    /// plate moved; built again at the next frame, so ranging a plate
    /// stepped along a rail does not pay for a background per step).
    renderer: Option<Renderer>,
    /// Bumped whenever the renderer is invalidated, so that a renderer
    /// lent to a frame outside the lock is not put back stale.
    renderer_generation: u64,
    /// In real time: the host instant of station time zero. Every device
    /// brings the clock up to the wall clock before it acts, so a range
    /// shot on its own thread and the camera's frames share one timeline.
    wall_origin: Option<Instant>,
    clock: Duration,
    frame_seq: u64,
    /// The camera's exposure time.
    pub exposure: Duration,
    /// The camera's analogue gain, dB.
    pub gain_db: f64,
    galvo_cmd: GalvoCodes,
    galvo_axes: [AxisState; 2],
    galvo_disc: Option<DiscreteSecondOrder>,
    range_rng: Pcg64,
    /// A fixed torch pose instead of the trajectory (evaluation, datasets);
    /// set it with [`SimWorld::set_static_torch`], which starts the hold.
    pub static_torch: Option<Isometry3<f64>>,
    /// When the static hold began (its motion runs from there).
    hold_since: Duration,
    /// How a static torch moves while it is held.
    hold_motion: HoldMotion,
    /// The rangefinder's physics beyond white noise.
    range_physics: RangePhysics,
    /// No torch in the scene at all.
    pub torch_hidden: bool,
    /// Forces the arc on or off regardless of the trajectory.
    pub arc_forced: Option<bool>,
    /// Whether the laser is on (the spot is drawn and ranges return).
    pub laser_on: bool,
    /// Whether sensor noise is on (shot, read and range noise).
    pub noise: bool,
    glints: Vec<(Point3<f64>, f64)>,
}

/// Specular glints scattered over the plate, camera frame, with a phase.
fn glints(plate: &Plate, seed: u64) -> Vec<(Point3<f64>, f64)> {
    let mut rng = Pcg64::seed_from_u64(seed ^ 0x676c_696e_7473);
    (0..12)
        .map(|_| {
            let a = rng.random_range(0.0..std::f64::consts::TAU);
            let r = plate.radius_mm * rng.random_range(0.1f64..0.95).sqrt();
            let p =
                plate
                    .cam_from_plate
                    .transform_point(&Point3::new(r * a.cos(), r * a.sin(), 0.0));
            (p, rng.random_range(0.0..std::f64::consts::TAU))
        })
        .collect()
}

/// The ChArUco layout of a ChArUco calibration target.
fn charuco_layout(
    board: Option<&crate::config::ChessboardConfig>,
) -> Result<Option<super::markers::CharucoLayout>, super::SimError> {
    let Some((b, m)) = board.and_then(|b| b.charuco.as_ref().map(|m| (b, m))) else {
        return Ok(None);
    };
    super::markers::CharucoLayout::new(
        (b.cols + 1, b.rows + 1),
        b.square_mm,
        m.marker_mm,
        &m.dictionary,
    )
    .map(Some)
}

impl SimWorld {
    /// Builds the world of a station configuration.
    pub fn new(config: &StationConfig) -> Result<Self, super::SimError> {
        let truth = TrueParameters::from_config(config);
        let plate = Plate::new(
            truth.cam_from_plate,
            config.plate.radius_mm,
            config.plate.layout.build(),
            1.2,
            config.plate.board.clone(),
            charuco_layout(config.plate.board.as_ref())?,
        );
        let mut torch = TorchModel::from_drawing(&config.torch, truth.tip_in_torch)?;
        let seed = config.sim.seed;
        let realism = config.sim.realism;
        if realism.as_built {
            super::realism::build_torch(&mut torch, seed);
        }
        let renderer = Renderer::new(truth.camera, &plate, seed, sensor_format(config));
        let glints = glints(&plate, seed);
        let galvo_disc = truth.galvo_dynamics.discretize(GALVO_STEP).ok();
        Ok(Self {
            config: config.clone(),
            plate: Arc::new(plate),
            torch: Arc::new(torch),
            trajectory: Trajectory::new(seed).with_tilted_welds(config.sim.tilted_welds),
            condition: config.sim.condition,
            renderer: Some(renderer),
            renderer_generation: 0,
            wall_origin: None,
            clock: Duration::ZERO,
            frame_seq: 0,
            exposure: Duration::from_secs_f64(config.camera.exposure_ms / 1000.0),
            gain_db: config.camera.gain_db,
            galvo_cmd: GalvoCodes::CENTER,
            galvo_axes: [
                AxisState {
                    position: 32768.0,
                    velocity: 0.0,
                },
                AxisState {
                    position: 32768.0,
                    velocity: 0.0,
                },
            ],
            galvo_disc,
            range_rng: Pcg64::seed_from_u64(seed ^ 0x0072_616e_6765),
            static_torch: None,
            hold_since: Duration::ZERO,
            hold_motion: HoldMotion::new(realism.hold, seed),
            range_physics: RangePhysics::new(&realism, seed),
            torch_hidden: false,
            arc_forced: None,
            laser_on: true,
            noise: config.sim.noise,
            glints,
            truth,
        })
    }

    /// Moves the plate along the optical axis to a new nominal distance
    /// (the technician carrying the tube sheet or target to another place);
    /// its true pose keeps the same hidden departure from nominal.
    pub fn place_plate(&mut self, distance_mm: f64) -> Result<(), super::SimError> {
        if !(100.0..=10_000.0).contains(&distance_mm) {
            return Err(super::SimError::PlateDistance {
                found_mm: distance_mm,
            });
        }
        self.config.plate.distance_mm = distance_mm;
        let pose = TrueParameters::from_config(&self.config).cam_from_plate;
        self.truth.cam_from_plate = pose;
        Arc::make_mut(&mut self.plate).cam_from_plate = pose;
        self.renderer = None;
        self.renderer_generation += 1;
        self.glints = glints(&self.plate, self.config.sim.seed);
        Ok(())
    }

    /// Holds the torch at a pose from now on (`None`: back to the
    /// welder's path); the hold's motion (`[sim.realism] hold`) starts now.
    pub fn set_static_torch(&mut self, pose: Option<Isometry3<f64>>) {
        self.static_torch = pose;
        self.hold_since = self.clock;
    }

    /// Sets how a held torch moves (the evaluation's `--hold`).
    pub fn set_hold(&mut self, hold: crate::config::Hold) {
        self.hold_motion = HoldMotion::new(hold, self.config.sim.seed);
    }

    /// The static torch's pose at time `t`, with the hold's motion.
    fn held_pose(&self, at_rest: &Isometry3<f64>, t: Duration) -> Isometry3<f64> {
        self.hold_motion
            .pose_at(at_rest, &self.torch.tip, t.saturating_sub(self.hold_since))
    }

    /// The simulation clock (since the world started).
    pub fn clock(&self) -> Duration {
        self.clock
    }

    /// The camera's frame period.
    pub fn frame_period(&self) -> Duration {
        Duration::from_secs_f64(1.0 / self.config.camera.fps)
    }

    /// Time of the next frame after the current clock.
    pub fn next_frame_time(&self) -> Duration {
        let period = self.frame_period().as_secs_f64();
        // The index of the frame at or before the clock, robust to the clock
        // sitting a rounding error below a frame time (which once froze it).
        let index = (self.clock.as_secs_f64() / period + 1e-6).floor();
        let mut next = Duration::from_secs_f64((index + 1.0) * period);
        while next <= self.clock {
            next += Duration::from_nanos(1);
        }
        next
    }

    /// Advances the clock, integrating the galvo.
    pub fn advance_to(&mut self, t: Duration) {
        if t <= self.clock {
            return;
        }
        if let Some(disc) = self.galvo_disc {
            let steps = ((t - self.clock).as_nanos() / GALVO_STEP.as_nanos()).max(1);
            let cmd = [f64::from(self.galvo_cmd.x), f64::from(self.galvo_cmd.y)];
            for _ in 0..steps.min(1_000_000) {
                for (axis, &c) in self.galvo_axes.iter_mut().zip(&cmd) {
                    *axis = disc.advance(*axis, c);
                }
            }
        }
        self.clock = t;
    }

    /// Commands the galvo; the mirrors follow through their dynamics as the clock advances.
    pub fn command_galvo(&mut self, codes: GalvoCodes) {
        self.galvo_cmd = codes;
    }

    /// The commanded codes, the mirrors' position and whether they are settled.
    pub fn galvo_state(&self) -> GalvoState {
        let [x, y] = self.galvo_axes;
        let settled = (x.position - f64::from(self.galvo_cmd.x)).abs() < 1.0
            && (y.position - f64::from(self.galvo_cmd.y)).abs() < 1.0
            && x.velocity.abs() < 1000.0
            && y.velocity.abs() < 1000.0;
        GalvoState {
            commanded: self.galvo_cmd,
            position_codes: [x.position, y.position],
            settled,
        }
    }

    /// The true mechanical angles now, limited by the mirror stops.
    fn mirror_angles(&self) -> MirrorAngles {
        let lim = self.truth.galvo_max_mechanical_rad;
        let ang = |pos: f64, map: &crate::geometry::GalvoCodeMap| {
            ((pos - map.zero_code) * map.rad_per_code).clamp(-lim, lim)
        };
        MirrorAngles {
            x_rad: ang(self.galvo_axes[0].position, &self.truth.galvo.x_map),
            y_rad: ang(self.galvo_axes[1].position, &self.truth.galvo.y_map),
        }
    }

    /// The torch now.
    pub fn torch_state(&self) -> Option<TorchState> {
        if self.torch_hidden {
            return None;
        }
        let mut s = match self.static_torch {
            Some(pose) => TorchState {
                cam_from_torch: self.held_pose(&pose, self.clock),
                arc_on: false,
                hole_index: 0,
            },
            None => self
                .trajectory
                .state_at(self.clock, &self.torch, &self.plate),
        };
        if self.condition == Condition::Arc {
            s.arc_on = true;
        }
        if let Some(a) = self.arc_forced {
            s.arc_on = a;
        }
        Some(s)
    }

    fn scene_view(&self, pose: Option<Isometry3<f64>>) -> SceneView<'_> {
        SceneView {
            plate: &self.plate,
            torch: &self.torch,
            cam_from_torch: pose,
        }
    }

    /// Where the beam is and what it hits, now.
    pub fn beam_truth(&self) -> Option<BeamTruth> {
        let beam = self
            .truth
            .galvo
            .beam_in_cam_for_angles(self.mirror_angles())
            .ok()?;
        let pose = self.torch_state().map(|s| s.cam_from_torch);
        let view = self.scene_view(pose);
        let hit = view.intersect(&beam.origin, &beam.direction);
        let optical_path_mm = hit
            .filter(|h| h.material != super::scene::Material::Hole)
            .map(|h| beam.internal_path_mm + h.t);
        let spot_pixel = hit
            .filter(|h| h.material != super::scene::Material::Hole && self.laser_on)
            .filter(|h| view.visible_from_camera(&h.point))
            .and_then(|h| self.truth.camera.project(&h.point).ok())
            .filter(|p| self.truth.camera.contains(p));
        Some(BeamTruth {
            beam_in_cam: beam,
            hit,
            optical_path_mm,
            spot_pixel,
        })
    }

    /// How the camera sees the spot of a beam.
    pub fn spot_look(&self, beam: &BeamTruth) -> Option<SpotLook> {
        let (hit, center) = (beam.hit?, beam.spot_pixel?);
        let d = hit.t;
        let cos = hit.normal.dot(&beam.beam_in_cam.direction).abs().max(0.05);
        let waist_mm = 0.8 + 0.0006 * d;
        let px_per_mm = self.truth.camera.fx / hit.point.z.max(1.0);
        let core_sigma_px = (0.5 * waist_mm * px_per_mm).max(0.7);
        let rho = hit.material.laser_reflectance();
        let core_peak = (25.0 * rho / 0.45 * cos * (1200.0 / d).powi(2)) as f32;
        Some(SpotLook {
            center,
            core_sigma_px,
            halo_sigma_px: 2.2 + 1.2 * core_sigma_px,
            core_peak,
        })
    }

    /// Light sources and haze of the current condition.
    fn condition_inputs(&self, torch: Option<&TorchState>, inputs: &mut FrameInputs) {
        let t = self.clock.as_secs_f64();
        let cam = &self.truth.camera;
        let view = self.scene_view(torch.map(|s| s.cam_from_torch));
        // Specular glints on the plate: tiny, white, flickering.
        let count = if self.condition == Condition::Lab {
            6
        } else {
            12
        };
        for (p, phase) in self.glints.iter().take(count) {
            let s = (t * 2.3 + phase).sin().max(0.0).powi(6) as f32;
            if s > 0.02
                && view.visible_from_camera(p)
                && let Ok(px) = cam.project(p)
            {
                inputs.blobs.push(Blob {
                    center: px,
                    sigma_px: 0.6,
                    peak_rgb: [3.0 * s, 3.0 * s, 3.0 * s],
                });
            }
        }
        let (w, h) = (f64::from(cam.width), f64::from(cam.height));
        if self.condition == Condition::Flashlight {
            let c = Point2::new(
                w / 2.0 + 0.3 * w * (0.31 * t).cos(),
                h / 2.0 + 0.3 * h * (0.43 * t).sin(),
            );
            inputs.blobs.push(Blob {
                center: c,
                sigma_px: 40.0,
                peak_rgb: [2.6, 2.5, 2.3],
            });
            inputs.blobs.push(Blob {
                center: c,
                sigma_px: 150.0,
                peak_rgb: [0.35, 0.34, 0.32],
            });
            inputs.scene_light *= 1.15;
        }
        if let Some(s) = torch.filter(|s| s.arc_on) {
            let tip = s.cam_from_torch.transform_point(&self.torch.tip);
            if let Ok(p) = cam.project(&tip) {
                let f = 0.85 + 0.3 * unit(mix64(self.config.sim.seed ^ self.frame_seq)) as f32;
                inputs.blobs.push(Blob {
                    center: p,
                    sigma_px: 5.0,
                    peak_rgb: [30.0 * f, 32.0 * f, 40.0 * f],
                });
                inputs.blobs.push(Blob {
                    center: p,
                    sigma_px: 45.0,
                    peak_rgb: [1.1 * f, 1.15 * f, 1.3 * f],
                });
                inputs.blobs.push(Blob {
                    center: p,
                    sigma_px: 140.0,
                    peak_rgb: [0.22 * f, 0.23 * f, 0.26 * f],
                });
                // Flare ghosts on the line through the image centre.
                let c = Point2::new(w / 2.0, h / 2.0);
                for (k, r, a) in [(0.5, 18.0, 0.10f32), (1.1, 30.0, 0.07), (1.6, 12.0, 0.12)] {
                    inputs.blobs.push(Blob {
                        center: c + (c - p) * k,
                        sigma_px: r,
                        peak_rgb: [a * 0.8 * f, a * f, a * 1.2 * f],
                    });
                }
                inputs.scene_light *= 1.0 + 0.8 * f;
            }
        }
        if self.condition == Condition::Fume {
            let (cols, rows) = (33usize, 19usize);
            let seed = self.config.sim.seed ^ 0x6675_6d65;
            let transmission = (0..rows * cols)
                .map(|i| {
                    let (r, c) = ((i / cols) as f64, (i % cols) as f64);
                    let n = value_noise(seed, c * 0.22 + 0.25 * t, r * 0.22 + 0.07 * t);
                    (0.35 + 0.45 * n) as f32
                })
                .collect();
            inputs.haze = Some(Haze {
                cols,
                rows,
                transmission,
                airlight: 0.42,
            });
        }
    }

    /// Advances to the next frame time and renders it.
    pub fn render_next_frame(&mut self) -> Frame {
        let t = self.next_frame_time();
        let prepared = self.prepare_frame(t);
        let (frame, lent) = prepared.render();
        self.return_renderer(lent);
        frame
    }

    /// Fixes the scene of the frame at `t` (or now, when the clock is
    /// already past it): the clock advanced, the torch posed, the light
    /// and spot drawn up, the renderer lent out. Rendering it
    /// ([`PreparedFrame::render`]) needs no access to the world, so a
    /// camera thread does it without holding the world's lock.
    pub(crate) fn prepare_frame(&mut self, t: Duration) -> PreparedFrame {
        self.advance_to(t);
        self.frame_seq += 1;
        let torch = self.torch_state();
        let mut inputs = FrameInputs {
            seq: self.frame_seq,
            seed: self.config.sim.seed,
            scene_light: 1.0,
            exposure_gain: (self.exposure.as_secs_f64() * 1000.0 / REFERENCE_EXPOSURE_MS) as f32,
            gain: 10f32.powf(self.gain_db as f32 / 20.0),
            noise: self.noise,
            ..Default::default()
        };
        if let Some(beam) = self.beam_truth() {
            inputs.spot = self.spot_look(&beam);
        }
        self.condition_inputs(torch.as_ref(), &mut inputs);
        let (camera, seed) = (self.truth.camera, self.config.sim.seed);
        let format = sensor_format(&self.config);
        let renderer = self
            .renderer
            .take()
            .unwrap_or_else(|| Renderer::new(camera, &self.plate, seed, format));
        PreparedFrame {
            seq: self.frame_seq,
            timestamp: self.clock,
            exposed_at: self.wall_origin.map(|o| o + self.clock),
            inputs,
            plate: self.plate.clone(),
            torch: self.torch.clone(),
            cam_from_torch: torch.map(|s| s.cam_from_torch),
            lent: LentRenderer {
                renderer,
                generation: self.renderer_generation,
            },
            size: (camera.width, camera.height),
            seed,
        }
    }

    /// Takes back a renderer lent to a frame, unless the scene changed
    /// (the plate moved) while it was out.
    pub(crate) fn return_renderer(&mut self, lent: LentRenderer) {
        if lent.generation == self.renderer_generation && self.renderer.is_none() {
            self.renderer = Some(lent.renderer);
        }
    }

    /// Runs the clock in real time from `origin` (station time zero) on:
    /// see [`SimWorld::sync_to_wall`].
    pub(crate) fn start_wall_clock(&mut self, origin: Instant) {
        self.wall_origin = Some(origin);
    }

    /// In real time, brings the clock up to the wall clock (a device acts
    /// now); without a wall clock, nothing.
    pub(crate) fn sync_to_wall(&mut self) {
        if let Some(o) = self.wall_origin {
            self.advance_to(o.elapsed());
        }
    }

    /// The rangefinder's measuring time, and a draw of its reporting
    /// latency when the station has one.
    pub(crate) fn range_times(&mut self) -> (Duration, Duration) {
        let measure = Duration::from_secs_f64(self.config.rangefinder.measure_ms / 1000.0);
        let latency = match self.range_physics.latency {
            Some((lo, hi)) => self.range_rng.random_range(lo..=hi),
            None => Duration::ZERO,
        };
        (measure, latency)
    }

    /// A real-time range shot after its measuring time has passed on the
    /// wall clock: the beam as it is now, stamped now.
    pub(crate) fn range_at_wall(&mut self) -> RangeReading {
        self.sync_to_wall();
        self.range_now()
    }

    /// One rangefinder measurement: takes `measure_ms` of world time and
    /// measures along the beam as it is at the end of that time; the
    /// reading carries that instant as its device timestamp, and with
    /// `range_latency` it arrives 3–8 ms later.
    pub fn measure_range(&mut self) -> RangeReading {
        let dt = Duration::from_secs_f64(self.config.rangefinder.measure_ms / 1000.0);
        self.advance_to(self.clock + dt);
        let reading = self.range_now();
        if let Some((lo, hi)) = self.range_physics.latency {
            let latency = self.range_rng.random_range(lo..=hi);
            self.advance_to(self.clock + latency);
        }
        reading
    }

    /// The return of one surface hit: (optical path with the surface's
    /// bias, signal strength).
    fn surface_return(&self, hit: &Hit, beam: &crate::geometry::BeamRay) -> (f64, f64) {
        let path = beam.internal_path_mm + hit.t + self.range_physics.surface_mm(hit.material);
        let cos = hit.normal.dot(&beam.direction).abs();
        let strength = 40_000.0 * hit.material.laser_reflectance() * cos * (1000.0 / path).powi(2);
        (path, strength.min(65_535.0))
    }

    /// The return of the whole footprint around the beam's hit: 19 rays
    /// over its radius, the path mixed by each ray's weight and signal (a
    /// phase or time-of-flight module averages what it sees).
    fn footprint_return(
        &self,
        beam: &crate::geometry::BeamRay,
        centre: &Hit,
    ) -> Option<(f64, f64)> {
        let d = beam.direction.normalize();
        let a = if d.x.abs() < 0.9 {
            Vector3::x()
        } else {
            Vector3::y()
        };
        let e1 = d.cross(&a).normalize();
        let e2 = d.cross(&e1);
        let radius_mm = 0.5 * (0.8 + 0.0006 * centre.t);
        let view = self.scene_view(self.torch_state().map(|s| s.cam_from_torch));
        let (mut total, mut signal, mut weighted_path) = (0.0, 0.0, 0.0);
        for (x, y, w) in footprint_offsets() {
            total += w;
            let o = beam.origin + (e1 * x + e2 * y) * radius_mm;
            let Some(hit) = view.intersect(&o, &d) else {
                continue;
            };
            if hit.material == super::scene::Material::Hole {
                continue;
            }
            let (path, strength) = self.surface_return(&hit, beam);
            signal += w * strength;
            weighted_path += w * strength * path;
        }
        (signal > 0.0).then(|| (weighted_path / signal, signal / total))
    }

    /// The reading of the beam as it is now.
    fn range_now(&mut self) -> RangeReading {
        let timestamp = self.clock;
        let none = |status| RangeReading {
            distance_mm: None,
            strength: 0,
            status,
            timestamp,
        };
        let Some(beam) = self.beam_truth() else {
            return none(RangeStatus::NoTarget);
        };
        let Some(hit) = beam
            .hit
            .filter(|h| h.material != super::scene::Material::Hole)
        else {
            return none(RangeStatus::NoTarget);
        };
        let ray = beam.beam_in_cam;
        let (path, strength) = if self.range_physics.footprint {
            match self.footprint_return(&ray, &hit) {
                Some(r) => r,
                None => return none(RangeStatus::NoTarget),
            }
        } else {
            self.surface_return(&hit, &ray)
        };
        let path = path + self.range_physics.cyclic_mm(path);
        let noise = self.noise;
        let rng = &mut self.range_rng;
        if noise && rng.random::<f64>() < 0.01 {
            return none(RangeStatus::NoTarget);
        }
        if strength < 250.0 {
            return RangeReading {
                strength: strength as u16,
                ..none(RangeStatus::WeakSignal)
            };
        }
        if strength >= 65_000.0 {
            return RangeReading {
                strength: 65_535,
                ..none(RangeStatus::Saturated)
            };
        }
        let mut reading = (path - self.truth.range_b_mm) / self.truth.range_k;
        if noise {
            let sigma = match self.config.rangefinder.noise {
                RangeNoise::MmClass => 1.0 + 0.0005 * path,
                RangeNoise::PaperLike => 0.005 * path,
            } * (2000.0 / strength).sqrt().max(1.0)
                * self.config.sim.range_noise_scale;
            let n: f64 = rand_distr::Distribution::sample(&rand_distr::StandardNormal, rng);
            reading += sigma * n;
            if rng.random::<f64>() < 0.003 {
                reading += rng.random_range(-300.0..300.0);
            }
        }
        if !RANGE_WINDOW_MM.contains(&reading) {
            return none(RangeStatus::OutOfWindow);
        }
        RangeReading {
            distance_mm: Some(reading),
            strength: strength as u16,
            status: RangeStatus::Ok,
            timestamp,
        }
    }

    /// The true tip, camera frame.
    pub fn tip_in_cam(&self) -> Option<Point3<f64>> {
        self.torch_state()
            .map(|s| s.cam_from_torch.transform_point(&self.torch.tip))
    }

    /// The true tip at station time `t` (camera frame): the static pose
    /// when one is set, the welder's path otherwise; `None` when hidden.
    pub fn tip_in_cam_at(&self, t: Duration) -> Option<Point3<f64>> {
        Some(self.torch_pose_at(t)?.transform_point(&self.torch.tip))
    }

    /// The true nozzle axis (unit, body → tip) at station time `t`,
    /// camera frame.
    pub fn nozzle_axis_in_cam_at(&self, t: Duration) -> Option<nalgebra::Vector3<f64>> {
        let axis = (self.torch.tip - self.torch.nozzle_start).normalize();
        Some(self.torch_pose_at(t)?.rotation * axis)
    }

    /// The hole being welded at station time `t` (the arc on), by id; none
    /// with a fixed torch.
    pub fn welding_hole_at(&self, t: Duration) -> Option<String> {
        if self.static_torch.is_some() {
            return None;
        }
        let state = self.trajectory.state_at(t, &self.torch, &self.plate);
        state
            .arc_on
            .then(|| self.plate.layout().holes.get(state.hole_index))
            .flatten()
            .map(|h| h.id.clone())
    }

    /// The torch's true pose at station time `t` (none while hidden).
    fn torch_pose_at(&self, t: Duration) -> Option<nalgebra::Isometry3<f64>> {
        if self.torch_hidden {
            return None;
        }
        Some(match self.static_torch {
            Some(pose) => self.held_pose(&pose, t),
            None => {
                self.trajectory
                    .state_at(t, &self.torch, &self.plate)
                    .cam_from_torch
            }
        })
    }

    /// True position of a torch-frame point in the camera frame.
    pub fn torch_point_in_cam(&self, p: &Point3<f64>) -> Option<Point3<f64>> {
        self.torch_state()
            .map(|s| s.cam_from_torch.transform_point(p))
    }

    /// A unit direction of the true camera ray through a pixel.
    pub fn true_ray(&self, px: &Point2<f64>) -> Option<Vector3<f64>> {
        self.truth
            .camera
            .pixel_to_ray(px)
            .ok()
            .map(|r| r.into_inner())
    }
}

/// A renderer lent to a frame outside the world's lock, with the
/// generation of the scene it was built for.
pub(crate) struct LentRenderer {
    renderer: Renderer,
    generation: u64,
}

/// A frame whose scene is fixed ([`SimWorld::prepare_frame`]), ready to
/// render without the world.
pub(crate) struct PreparedFrame {
    seq: u64,
    timestamp: Duration,
    exposed_at: Option<Instant>,
    inputs: FrameInputs,
    plate: Arc<Plate>,
    torch: Arc<TorchModel>,
    cam_from_torch: Option<Isometry3<f64>>,
    lent: LentRenderer,
    size: (u32, u32),
    seed: u64,
}

impl PreparedFrame {
    /// Renders the frame; gives back the renderer for
    /// [`SimWorld::return_renderer`].
    pub(crate) fn render(mut self) -> (Frame, LentRenderer) {
        let mut image = Image::new(self.size.0, self.size.1);
        let view = SceneView {
            plate: &self.plate,
            torch: &self.torch,
            cam_from_torch: self.cam_from_torch,
        };
        let r = &mut self.lent.renderer;
        r.render(&view, &self.inputs, self.seed, &mut image);
        let frame = Frame {
            seq: self.seq,
            timestamp: self.timestamp,
            image: Arc::new(image),
            jpeg: r.last_jpeg(),
            exposed_at: self.exposed_at.or_else(|| Some(Instant::now())),
        };
        (frame, self.lent)
    }
}

/// The simulated camera's sensor and link, from the station's `[sim]` table.
fn sensor_format(config: &StationConfig) -> SensorFormat {
    SensorFormat {
        bayer: config.sim.bayer,
        mjpg_quality: config.sim.mjpg_quality,
    }
}
