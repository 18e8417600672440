//! The station file's types (TOML in `calib/`): device kinds per role,
//! nominal calibration, scene and simulator settings, detectors. A bottom
//! module: the simulator, the devices and the engine read it; it reads
//! nothing of theirs. `calib/sim-station.toml` is the default.

use std::path::{Path, PathBuf};

use nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion, Vector3};
use serde::{Deserialize, Serialize};

use crate::geometry::dynamics::SecondOrder;
use crate::geometry::{CameraModel, GalvoCodeMap, GalvoGeometry, GalvoModel};
use crate::layout::{Layout, generate};

/// Schema version this build reads and writes.
pub const SCHEMA_VERSION: u32 = 1;

/// The default station file, relative to the project root.
pub const DEFAULT_STATION: &str = "calib/sim-station.toml";

/// The built-in simulated station's file (`calib/sim-station.toml` as built).
pub const DEFAULT_SIM_TOML: &str = include_str!("../calib/sim-station.toml");

/// A station configuration could not be used.
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    /// The station file could not be read.
    #[error("cannot read {path}")]
    Read {
        /// The station file.
        path: PathBuf,
        /// The I/O error.
        source: std::io::Error,
    },
    /// The station file is not valid TOML for a station.
    #[error("{path}: {message}")]
    Parse {
        /// The station file.
        path: PathBuf,
        /// The parser's message (line and column included).
        message: String,
    },
    /// A field holds a value the station cannot use.
    #[error("{path}: field `{field}`: {message}")]
    Invalid {
        /// The station file.
        path: PathBuf,
        /// The field, as written in the file (`camera.fps`).
        field: &'static str,
        /// What is wrong and what was expected.
        message: String,
    },
}

/// Which implementation drives a device role.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum DeviceKind {
    /// The simulator's device for this role.
    #[default]
    Sim,
    /// A serial device (rangefinder or galvo bridge) on `*_port`.
    Serial,
    /// A camera through OpenCV (`camera_source`: index, device, file, URL).
    Opencv,
}

/// Which implementation drives each role, and where the real ones are.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
#[serde(deny_unknown_fields)]
pub struct DevicesConfig {
    /// What drives the camera.
    pub camera: DeviceKind,
    /// What drives the galvo.
    pub galvo: DeviceKind,
    /// What drives the rangefinder.
    pub rangefinder: DeviceKind,
    /// OpenCV camera: `0`, `/dev/video2`, a video file or a URL, and the
    /// FOURCC to ask for (`MJPG` for 1280×720 at 30–60 Hz over USB 2).
    #[serde(default)]
    pub camera_source: Option<String>,
    /// OpenCV camera: the FOURCC to ask for (`MJPG`); the device's default when absent.
    #[serde(default)]
    pub camera_fourcc: Option<String>,
    /// Serial rangefinder: port, protocol and baud rate.
    #[serde(default)]
    pub rangefinder_port: Option<PathBuf>,
    /// Serial rangefinder: the protocol it speaks.
    #[serde(default)]
    pub rangefinder_protocol: Option<RangeProtocol>,
    /// Serial rangefinder: baud rate (default 115 200).
    #[serde(default = "default_baud")]
    pub rangefinder_baud: u32,
    /// Serial galvo bridge: port and baud rate.
    #[serde(default)]
    pub galvo_port: Option<PathBuf>,
    /// Serial galvo bridge: baud rate (default 115 200).
    #[serde(default = "default_baud")]
    pub galvo_baud: u32,
}

fn default_baud() -> u32 {
    115_200
}

/// Nominal camera intrinsics and capture settings.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CameraConfig {
    /// Image width, px.
    pub width: u32,
    /// Image height, px.
    pub height: u32,
    /// Frame rate, Hz.
    pub fps: f64,
    /// Focal length along x, px.
    pub fx: f64,
    /// Focal length along y, px.
    pub fy: f64,
    /// Principal point x, px.
    pub cx: f64,
    /// Principal point y, px.
    pub cy: f64,
    /// k1 k2 p1 p2 k3
    pub dist: [f64; 5],
    /// Exposure time, ms.
    pub exposure_ms: f64,
    /// Sensor gain, dB.
    pub gain_db: f64,
}

impl CameraConfig {
    /// The nominal camera model (intrinsics and distortion).
    pub fn model(&self) -> CameraModel {
        CameraModel {
            fx: self.fx,
            fy: self.fy,
            cx: self.cx,
            cy: self.cy,
            dist: self.dist,
            width: self.width,
            height: self.height,
        }
    }
}

/// Nominal galvo mount, geometry, range and dynamics.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GalvoConfig {
    /// Position of the galvo frame's origin in the camera frame, mm.
    pub translation_mm: [f64; 3],
    /// Rotation of the galvo frame, roll-pitch-yaw about x, y, z, degrees.
    pub rotation_deg: [f64; 3],
    /// Distance between the x and y mirrors along the beam, mm.
    pub mirror_separation_mm: f64,
    /// Mechanical half-range of each mirror, degrees.
    pub max_mechanical_deg: f64,
    /// Time constant of a mirror's step response, µs.
    pub tau_us: f64,
    /// Damping ratio of a mirror's step response.
    pub zeta: f64,
}

impl GalvoConfig {
    /// The galvo frame's pose in the camera frame (`cam_from_galvo`).
    pub fn cam_from_galvo(&self) -> Isometry3<f64> {
        crate::geometry::pose_from_mm_deg(self.translation_mm, self.rotation_deg)
    }

    /// The nominal galvo model: mount, mirror geometry and symmetric code maps.
    pub fn model(&self) -> GalvoModel {
        let map = GalvoCodeMap::symmetric(self.max_mechanical_deg.to_radians());
        GalvoModel {
            cam_from_galvo: self.cam_from_galvo(),
            geometry: GalvoGeometry {
                mirror_separation_mm: self.mirror_separation_mm,
                axis_skew_rad: 0.0,
            },
            x_map: map,
            y_map: map,
        }
    }

    /// The mirrors' second-order step response (unit gain).
    pub fn dynamics(&self) -> SecondOrder {
        SecondOrder {
            gain: 1.0,
            tau_s: self.tau_us * 1e-6,
            zeta: self.zeta,
        }
    }
}

/// The rangefinder's accuracy class, as its datasheet states it (the
/// simulator draws its noise from it; the engine takes it as the prior its
/// range calibration refines).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum RangeNoise {
    /// σ = 1 mm + 0.05 % of range (phase-shift modules).
    #[default]
    MmClass,
    /// σ ≈ 0.5 % of range (the paper, §3.2).
    PaperLike,
}

impl RangeNoise {
    /// The class's name in the station file.
    pub fn name(self) -> &'static str {
        match self {
            RangeNoise::MmClass => "mm-class",
            RangeNoise::PaperLike => "paper-like",
        }
    }

    /// The datasheet's σ of one reading at `range_mm`, mm.
    pub fn datasheet_sigma_mm(self, range_mm: f64) -> f64 {
        match self {
            RangeNoise::MmClass => 1.0 + 0.0005 * range_mm,
            RangeNoise::PaperLike => 0.005 * range_mm,
        }
    }
}

/// Nominal rangefinder calibration and behaviour.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RangefinderConfig {
    /// Calibration `D_true = k·D_meas + b`.
    pub k: f64,
    /// Calibration offset `b`, mm.
    pub b_mm: f64,
    /// Noise profile of the simulated rangefinder.
    pub noise: RangeNoise,
    /// Time one measurement takes, ms.
    pub measure_ms: f64,
}

/// Nominal torch tool calibration.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TorchConfig {
    /// Nozzle tip in the torch's face frame, mm (nominal, before tool calibration).
    pub nozzle_offset_mm: [f64; 3],
    /// Where the nozzle leaves the torch body, face frame, mm (the
    /// drawing): with the tip it gives the nozzle's axis, the torch's
    /// attitude that the work angle is measured on.
    #[serde(default = "default_nozzle_base")]
    pub nozzle_base_mm: [f64; 3],
    /// The fiducial face as drawn — x along the face, y down it, z out of
    /// it, origin at its centre: the blue sticker centres, mm.
    #[serde(default = "default_stickers")]
    pub stickers_mm: Vec<[f64; 2]>,
    /// The ArUco tags on the face.
    #[serde(default = "default_tags")]
    pub tags: Vec<TagConfig>,
    /// OpenCV ArUco dictionary of the tags (`DICT_6X6_250`).
    #[serde(default = "default_dictionary")]
    pub aruco_dictionary: String,
    /// The face drawing's manufacturing tolerance of a sticker centre, ±mm
    /// (each coordinate): how far the torch as built may depart from the
    /// drawing the engine uses.
    #[serde(default = "default_sticker_tolerance")]
    pub sticker_tolerance_mm: f64,
    /// The tolerance on each tag as printed and stuck on, carried into every
    /// estimate's systematic covariance: its centre within ± this (mm), its
    /// turn within ± `tag_turn_tolerance_deg` and its print scale within
    /// ± `tag_scale_tolerance`. Default 0: the drawing is trusted (true of
    /// the simulator unless `[sim.realism] as_built`; a real torch is
    /// within ±0.3 mm, ±0.5° and ±0.2 %, and its tags are not measured yet).
    #[serde(default)]
    pub tag_tolerance_mm: f64,
    /// The tags' turn tolerance, degrees (default 0).
    #[serde(default)]
    pub tag_turn_tolerance_deg: f64,
    /// The tags' print-scale tolerance, a fraction: 0.002 is ±0.2 % (default 0).
    #[serde(default)]
    pub tag_scale_tolerance: f64,
}

/// One ArUco tag on the torch face.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TagConfig {
    /// ArUco marker id.
    pub id: i32,
    /// Centre on the face, mm.
    pub center_mm: [f64; 2],
    /// Outer side (black border included), mm.
    pub side_mm: f64,
}

fn default_nozzle_base() -> [f64; 3] {
    [0.0, 40.0, -20.0]
}

fn default_sticker_tolerance() -> f64 {
    0.3
}

fn default_stickers() -> Vec<[f64; 2]> {
    vec![[-52.0, -28.0], [52.0, -28.0], [52.0, 28.0], [-52.0, 28.0]]
}

fn default_tags() -> Vec<TagConfig> {
    vec![
        TagConfig {
            id: 23,
            center_mm: [-21.0, 0.0],
            side_mm: 34.0,
        },
        TagConfig {
            id: 40,
            center_mm: [21.0, 0.0],
            side_mm: 34.0,
        },
    ]
}

fn default_dictionary() -> String {
    "DICT_6X6_250".into()
}

/// The layout on the plate.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "kebab-case", deny_unknown_fields)]
pub enum LayoutConfig {
    /// Concentric rings of holes around the centre.
    Rings {
        /// Number of rings.
        rings: usize,
        /// Radial pitch between rings, mm.
        pitch_mm: f64,
        /// Hole diameter, mm.
        diameter_mm: f64,
    },
    /// A square pitch grid within a disc.
    Square {
        /// Radius of the disc the holes lie in, mm.
        radius_mm: f64,
        /// Centre-to-centre pitch, mm.
        pitch_mm: f64,
        /// Hole diameter, mm.
        diameter_mm: f64,
    },
    /// A triangular (60°) pitch grid within a disc.
    Triangular {
        /// Radius of the disc the holes lie in, mm.
        radius_mm: f64,
        /// Centre-to-centre pitch, mm.
        pitch_mm: f64,
        /// Hole diameter, mm.
        diameter_mm: f64,
    },
}

impl LayoutConfig {
    /// The hole layout these settings generate.
    pub fn build(&self) -> Layout {
        match *self {
            LayoutConfig::Rings {
                rings,
                pitch_mm,
                diameter_mm,
            } => generate::circular_rings(rings, pitch_mm, diameter_mm),
            LayoutConfig::Square {
                radius_mm,
                pitch_mm,
                diameter_mm,
            } => generate::square_pitch(radius_mm, pitch_mm, diameter_mm),
            LayoutConfig::Triangular {
                radius_mm,
                pitch_mm,
                diameter_mm,
            } => generate::triangular_pitch(radius_mm, pitch_mm, diameter_mm),
        }
    }
}

/// Nominal plate (tube sheet) pose.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PlateConfig {
    /// Distance of the plate centre along the optical axis, mm.
    pub distance_mm: f64,
    /// Lateral offset of the plate centre (x, y), mm.
    pub offset_mm: [f64; 2],
    /// Tilt about the camera x and y axes, degrees.
    pub tilt_deg: [f64; 2],
    /// Radius of the plate disc, mm.
    pub radius_mm: f64,
    /// The hole layout on the plate.
    pub layout: LayoutConfig,
    /// Show a chessboard target instead of the tube sheet (camera calibration).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub board: Option<ChessboardConfig>,
}

/// A chessboard calibration target: inner corners and square size; with
/// `charuco`, a ChArUco board of (`cols` + 1) × (`rows` + 1) squares.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ChessboardConfig {
    /// Inner corners along a row.
    pub cols: i32,
    /// Inner corners along a column.
    pub rows: i32,
    /// Side of one square, mm.
    pub square_mm: f64,
    /// The markers when the target is a ChArUco board; `None` for a plain chessboard.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub charuco: Option<CharucoMarkersConfig>,
}

/// The markers of a ChArUco target, in its white squares.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CharucoMarkersConfig {
    /// Side of each ArUco marker, mm.
    pub marker_mm: f64,
    /// An OpenCV dictionary name (`DICT_6X6_250`).
    pub dictionary: String,
}

impl PlateConfig {
    /// Pose of the plate frame W in the camera frame; W's z (the plate
    /// normal) points back towards the camera.
    pub fn cam_from_plate(&self) -> Isometry3<f64> {
        let [tx, ty] = self.tilt_deg.map(f64::to_radians);
        // Start facing the camera: W z = −C z, W x = C x, W y = −C y.
        let facing = UnitQuaternion::from_euler_angles(std::f64::consts::PI, 0.0, 0.0);
        let tilt = UnitQuaternion::from_euler_angles(tx, ty, 0.0);
        Isometry3::from_parts(
            Translation3::new(self.offset_mm[0], self.offset_mm[1], self.distance_mm),
            tilt * facing,
        )
    }
}

/// Scene conditions of the simulator (DESIGN §1, issue 3).
#[derive(
    Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize, Default, clap::ValueEnum,
)]
#[serde(rename_all = "kebab-case")]
#[value(rename_all = "kebab-case")]
pub enum Condition {
    /// Even lab lighting.
    #[default]
    Lab,
    /// The paper's lab glare: a wandering flashlight bloom.
    Flashlight,
    /// A welding arc burning at the tip: bloom, luminance jump, flare.
    Arc,
    /// Welding fume: drifting haze that lowers contrast.
    Fume,
}

impl Condition {
    /// Every condition, in the order the evaluation reports them.
    pub const ALL: [Condition; 4] = [
        Condition::Lab,
        Condition::Flashlight,
        Condition::Arc,
        Condition::Fume,
    ];

    /// The condition's name in files and on the command line (`lab`, `arc`, …).
    pub fn name(self) -> &'static str {
        match self {
            Condition::Lab => "lab",
            Condition::Flashlight => "flashlight",
            Condition::Arc => "arc",
            Condition::Fume => "fume",
        }
    }

    /// Parses a condition name.
    pub fn parse(s: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|c| c.name() == s)
    }
}

/// Simulator settings.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SimConfig {
    /// Seed of the simulator's random numbers.
    pub seed: u64,
    /// The scene condition.
    pub condition: Condition,
    /// Pace frames at the camera rate (the GUI); off for tests and benchmarks.
    pub realtime: bool,
    /// How far the hidden truth departs from the nominal values (1 = realistic, 0 = none).
    pub truth_scale: f64,
    /// Sensor noise on (shot, read, range noise).
    pub noise: bool,
    /// The camera is a single-chip colour sensor with an RGGB Bayer filter,
    /// demosaiced in the camera (all such cameras are).
    #[serde(default = "default_true")]
    pub bayer: bool,
    /// JPEG quality of the camera's MJPG stream (a USB 2 UVC camera sends
    /// 1280×720 at 30–60 Hz only as MJPG); 0 = raw frames.
    #[serde(default = "default_mjpg_quality")]
    pub mjpg_quality: u8,
    /// Multiplies the simulated rangefinder's noise (1: its class as the
    /// datasheet states it). The engine never reads it: it is how a test
    /// checks that the engine's range σ is learned by the range
    /// calibration, not borrowed from the simulator.
    #[serde(default = "default_one")]
    pub range_noise_scale: f64,
    /// How far the simulated station departs from an ideal one: as-built
    /// tolerances, the hand, the rangefinder's physics. All on by default.
    #[serde(default)]
    pub realism: RealismConfig,
    /// The simulated welder tilts the torch beyond its habit on some welds
    /// (to try a weld procedure): none by default.
    #[serde(default)]
    pub tilted_welds: Option<TiltedWelds>,
}

/// Welds the simulated welder makes with the torch tilted further than
/// its habit: every `every`-th hole of the sequence (the 3rd, 6th, … for
/// 3), with the work angle `by_deg` larger, leaning the same way. The tilt
/// comes in and goes out over the moves between holes, as a hand's would.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TiltedWelds {
    /// Every how many holes, from 1.
    pub every: usize,
    /// How much more work angle, degrees.
    pub by_deg: f64,
}

impl TiltedWelds {
    /// What is wrong with these values, if anything, and what was expected.
    fn problem(&self) -> Option<String> {
        (self.every == 0 || self.by_deg.is_nan() || self.by_deg.abs() > 45.0).then(|| {
            format!(
                "expected every ≥ 1 and by_deg within ±45°, found every = {}, by_deg = {}",
                self.every, self.by_deg
            )
        })
    }

    /// Whether the hole at `index` of the sequence is welded tilted.
    pub fn tilts(&self, index: usize) -> bool {
        self.every > 0 && index % self.every == self.every - 1
    }
}

/// How a torch held still for the evaluation moves.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "snake_case")]
pub enum Hold {
    /// The nozzle rests in the hole: the tip stays put, the body sways by
    /// micro-motion (≈ 0.01 mm at the tip, 0.02° at the body).
    #[default]
    Rest,
    /// Held in the hand above the hole: physiological tremor (8–12 Hz,
    /// 0.05–0.2 mm) and a slow drift (≈ 0.3 mm and 0.3° over seconds).
    Hand,
    /// Perfectly still (the idealized simulator).
    Off,
}

impl Hold {
    /// Its name on the command line and in reports.
    pub fn name(self) -> &'static str {
        match self {
            Hold::Rest => "rest",
            Hold::Hand => "hand",
            Hold::Off => "off",
        }
    }
}

/// The simulator's departures from an ideal station, each with its own
/// switch (`[sim.realism]`); docs/SIMULATOR.md gives each value's source.
/// All on by default.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RealismConfig {
    /// The torch as built, not as drawn: stickers ±0.3 mm; tags ±0.2 %
    /// print scale, ±0.3 mm and ±0.5° placement; a face bowed 0.1–0.2 mm.
    pub as_built: bool,
    /// How the held torch moves during an evaluation trial.
    pub hold: Hold,
    /// The rangefinder's reading arrives 3–8 ms after its measurement,
    /// stamped with the measurement's time.
    pub range_latency: bool,
    /// The beam has a footprint (19 rays over its waist); over an edge the
    /// reading mixes the surfaces it covers, weighted by their return.
    pub beam_footprint: bool,
    /// The cyclic (phase) nonlinearity left after a linear `k, b` fit:
    /// 0.3–0.5 mm amplitude, 200–300 mm period.
    pub cyclic_error: bool,
    /// The range depends on the surface: a sticker reads 0.8–1.2 mm
    /// longer than bare metal, the white label and tags 0.4–0.6 mm.
    pub surface_bias: bool,
}

impl Default for RealismConfig {
    fn default() -> Self {
        Self::ON
    }
}

impl RealismConfig {
    /// Every effect on (the default).
    pub const ON: Self = Self {
        as_built: true,
        hold: Hold::Rest,
        range_latency: true,
        beam_footprint: true,
        cyclic_error: true,
        surface_bias: true,
    };
    /// The idealized simulator of earlier rounds.
    pub const OFF: Self = Self {
        as_built: false,
        hold: Hold::Off,
        range_latency: false,
        beam_footprint: false,
        cyclic_error: false,
        surface_bias: false,
    };
}

fn default_one() -> f64 {
    1.0
}

fn default_true() -> bool {
    true
}

fn default_mjpg_quality() -> u8 {
    85
}

/// A whole station file.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct StationConfig {
    /// Schema version of the file (see [`SCHEMA_VERSION`]).
    pub schema_version: u32,
    /// The station's name, shown in the window and the journal.
    pub name: String,
    /// What drives each device role.
    #[serde(default)]
    pub devices: DevicesConfig,
    /// Nominal camera intrinsics and capture settings.
    pub camera: CameraConfig,
    /// Nominal galvo mount, geometry and dynamics.
    pub galvo: GalvoConfig,
    /// Nominal rangefinder calibration.
    pub rangefinder: RangefinderConfig,
    /// Nominal torch tool calibration.
    pub torch: TorchConfig,
    /// Nominal plate pose and layout.
    pub plate: PlateConfig,
    /// Simulator settings.
    pub sim: SimConfig,
    /// The detectors' settings.
    #[serde(default)]
    pub vision: VisionConfig,
    /// The cell's PLC link (Modbus TCP); none unless configured.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub plc: Option<PlcConfig>,
    /// The plant link (MQTT); none unless configured.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub plant: Option<PlantLinkConfig>,
    /// The daily verification: how long a PASS holds, and the station's
    /// journal it is recorded in.
    #[serde(default)]
    pub verification: VerificationConfig,
}

/// `[verification]`: the daily check of the station against the plate
/// (`ylgs calibrate verify`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct VerificationConfig {
    /// A PASS holds this long, hours (0–168; 8 by default): after it the
    /// window warns and raises the `unverified` alarm.
    #[serde(default = "default_verification_hours")]
    pub interval_h: f64,
    /// The station's weld journal, where `ylgs calibrate verify` records
    /// its result unless `--journal` names another (relative to the
    /// working folder); none: the flag is needed to record one.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub journal: Option<PathBuf>,
}

impl Default for VerificationConfig {
    fn default() -> Self {
        Self {
            interval_h: default_verification_hours(),
            journal: None,
        }
    }
}

/// A verification's PASS holds 8 hours (a shift) by default.
fn default_verification_hours() -> f64 {
    8.0
}

/// `[plc]`: the Modbus TCP server for the cell's PLC (see
/// `docs/protocols/modbus.md`).
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PlcConfig {
    /// Listen here, `ADDR:PORT` (`127.0.0.1:1502`, or the cell network's
    /// address); none: no listener.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub modbus: Option<String>,
    /// Accept writes to the holding registers (read-only by default).
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub modbus_write: bool,
}

/// `[plant]`: the MQTT link to the plant's broker.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PlantLinkConfig {
    /// `mqtt://HOST:PORT/PREFIX` (or `mqtts://` for TLS); none: no link.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub mqtt: Option<String>,
    /// A TOML file with `username` and `password` for the broker (never
    /// the station file itself, never the command line).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub credentials_file: Option<PathBuf>,
    /// PEM file of the certificate authority for `mqtts://` (default: the
    /// system's roots).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub ca_file: Option<PathBuf>,
}

/// The detectors' settings.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct VisionConfig {
    /// The laser-spot detector: `auto` (the trained YOLO model whenever ONNX
    /// Runtime is present, else classic), `yolo` or `classic`.
    #[serde(default)]
    pub spot_detector: SpotChoice,
    /// A model other than the shipped `assets/models/laser-spot.onnx`.
    #[serde(default)]
    pub spot_model: Option<PathBuf>,
}

impl StationConfig {
    /// The built-in default simulated station (same as `calib/sim-station.toml`).
    pub fn default_sim() -> Result<Self, ConfigError> {
        // The shipped file is embedded so the default works from any folder.
        Self::parse(DEFAULT_SIM_TOML, Path::new(DEFAULT_STATION))
    }

    /// Reads and checks a station file.
    pub fn load(path: &Path) -> Result<Self, ConfigError> {
        let text = std::fs::read_to_string(path).map_err(|source| ConfigError::Read {
            path: path.to_path_buf(),
            source,
        })?;
        Self::parse(&text, path)
    }

    /// Parses and checks station TOML; `path` names it in errors.
    pub fn parse(text: &str, path: &Path) -> Result<Self, ConfigError> {
        let config: StationConfig = toml::from_str(text).map_err(|e| ConfigError::Parse {
            path: path.to_path_buf(),
            message: crate::util::chain(&e).trim_end().replace('\n', " "),
        })?;
        config.validate(path)?;
        Ok(config)
    }

    fn validate(&self, path: &Path) -> Result<(), ConfigError> {
        let invalid = |field: &'static str, message: String| ConfigError::Invalid {
            path: path.to_path_buf(),
            field,
            message,
        };
        if self.schema_version != SCHEMA_VERSION {
            return Err(invalid(
                "schema_version",
                format!("expected {SCHEMA_VERSION}, found {}", self.schema_version),
            ));
        }
        let c = &self.camera;
        if c.width < 64 || c.height < 64 || c.width > 8192 || c.height > 8192 {
            return Err(invalid(
                "camera.width",
                format!("image size {}×{} is not 64–8192 px", c.width, c.height),
            ));
        }
        if !(c.fps > 0.0 && c.fps <= 1000.0) {
            return Err(invalid(
                "camera.fps",
                format!("expected 0–1000, found {}", c.fps),
            ));
        }
        if let Err(e) = c.model().validate() {
            return Err(invalid("camera.fx", crate::util::chain(&e)));
        }
        if !(c.exposure_ms > 0.0 && c.exposure_ms < 1000.0 / c.fps) {
            return Err(invalid(
                "camera.exposure_ms",
                format!(
                    "expected 0 < exposure < frame period, found {}",
                    c.exposure_ms
                ),
            ));
        }
        if let Some(t) = &self.sim.tilted_welds
            && let Some(message) = t.problem()
        {
            return Err(invalid("sim.tilted_welds", message));
        }
        let g = &self.galvo;
        if !(g.max_mechanical_deg > 0.0 && g.max_mechanical_deg < 40.0) {
            return Err(invalid(
                "galvo.max_mechanical_deg",
                format!("expected 0–40, found {}", g.max_mechanical_deg),
            ));
        }
        if !(g.tau_us > 0.0 && g.zeta > 0.0) {
            return Err(invalid(
                "galvo.tau_us",
                "time constant and damping must be positive".into(),
            ));
        }
        if !(g.mirror_separation_mm >= 0.0 && g.mirror_separation_mm < 100.0) {
            return Err(invalid(
                "galvo.mirror_separation_mm",
                format!("expected 0–100, found {}", g.mirror_separation_mm),
            ));
        }
        let r = &self.rangefinder;
        if !(r.k > 0.5 && r.k < 2.0 && r.b_mm.is_finite()) {
            return Err(invalid(
                "rangefinder.k",
                format!("expected 0.5 < k < 2, found {}", r.k),
            ));
        }
        if !(r.measure_ms > 0.0 && r.measure_ms < 1000.0) {
            return Err(invalid(
                "rangefinder.measure_ms",
                format!("expected 0–1000, found {}", r.measure_ms),
            ));
        }
        let p = &self.plate;
        if !(p.distance_mm >= 300.0 && p.distance_mm <= 5000.0) {
            return Err(invalid(
                "plate.distance_mm",
                format!("expected 300–5000, found {}", p.distance_mm),
            ));
        }
        if p.radius_mm.is_nan() || p.radius_mm <= 10.0 {
            return Err(invalid(
                "plate.radius_mm",
                format!("expected > 10, found {}", p.radius_mm),
            ));
        }
        if p.layout.build().holes.is_empty() {
            return Err(invalid("plate.layout", "the layout has no holes".into()));
        }
        if !(self.sim.truth_scale >= 0.0 && self.sim.truth_scale <= 10.0) {
            return Err(invalid(
                "sim.truth_scale",
                format!("expected 0–10, found {}", self.sim.truth_scale),
            ));
        }
        if let Some(addr) = self.plc.as_ref().and_then(|p| p.modbus.as_deref())
            && addr.parse::<std::net::SocketAddr>().is_err()
        {
            return Err(invalid(
                "plc.modbus",
                format!("expected ADDR:PORT such as 127.0.0.1:1502, found {addr:?}"),
            ));
        }
        if let Some(url) = self.plant.as_ref().and_then(|p| p.mqtt.as_deref())
            && !(url.starts_with("mqtt://") || url.starts_with("mqtts://"))
        {
            return Err(invalid(
                "plant.mqtt",
                format!("expected mqtt://HOST:PORT/PREFIX or mqtts://…, found {url:?}"),
            ));
        }
        let h = self.verification.interval_h;
        if !(h > 0.0 && h <= 168.0) {
            return Err(invalid(
                "verification.interval_h",
                format!("expected hours, 0 < interval ≤ 168, found {h}"),
            ));
        }
        Ok(())
    }

    /// Nominal tip in the torch frame.
    pub fn nozzle_offset(&self) -> Point3<f64> {
        Point3::from(Vector3::from(self.torch.nozzle_offset_mm))
    }
}

/// The rangefinder protocols the serial driver speaks.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "lowercase")]
#[value(rename_all = "lowercase")]
pub enum RangeProtocol {
    /// Benewake TF family (9-byte frames, checksum).
    Benewake,
    /// JRT-style mm-class modules.
    Jrt,
    /// An ASCII bridge (`D=1234.5 S=…`).
    Ascii,
}

impl RangeProtocol {
    /// The protocol by its station-file name.
    pub fn parse(s: &str) -> Option<Self> {
        match s {
            "benewake" => Some(Self::Benewake),
            "jrt" => Some(Self::Jrt),
            "ascii" => Some(Self::Ascii),
            _ => None,
        }
    }

    /// Its station-file name.
    pub fn name(self) -> &'static str {
        match self {
            Self::Benewake => "benewake",
            Self::Jrt => "jrt",
            Self::Ascii => "ascii",
        }
    }
}

/// Which laser-spot detector to use.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum SpotChoice {
    /// YOLO when it can be loaded, else classic.
    #[default]
    Auto,
    /// The trained YOLO model (ONNX Runtime).
    Yolo,
    /// The classic top-hat detector.
    Classic,
}
#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shipped_default_station_parses_and_validates() {
        let c = StationConfig::default_sim().unwrap();
        assert_eq!(c.camera.width, 1280);
        assert_eq!(c.sim.condition, Condition::Lab);
        assert!(c.plate.layout.build().holes.len() > 50);
    }

    #[test]
    fn bad_station_files_name_the_file_and_field() {
        let good = include_str!("../calib/sim-station.toml");
        let p = Path::new("calib/broken.toml");
        let e = StationConfig::parse(&good.replace("fps = 30.0", "fps = -3.0"), p).unwrap_err();
        assert_eq!(
            e.to_string(),
            "calib/broken.toml: field `camera.fps`: expected 0–1000, found -3"
        );
        let e = StationConfig::parse(&good.replace("schema_version = 1", "schema_version = 7"), p)
            .unwrap_err();
        assert!(
            e.to_string()
                .contains("`schema_version`: expected 1, found 7"),
            "{e}"
        );
        let e = StationConfig::parse(&good.replace("fx = ", "fxx = "), p).unwrap_err();
        assert!(e.to_string().starts_with("calib/broken.toml: "), "{e}");
        assert!(e.to_string().contains("fxx"), "{e}");
        let e = StationConfig::load(Path::new("/nonexistent/station.toml")).unwrap_err();
        assert!(
            e.to_string()
                .contains("cannot read /nonexistent/station.toml"),
            "{e}"
        );
    }

    #[test]
    fn plc_and_plant_sections_are_optional_checked_and_round_trip() {
        let good = include_str!("../calib/sim-station.toml");
        let p = Path::new("calib/plant.toml");
        let plain = StationConfig::parse(good, p).unwrap();
        assert_eq!((plain.plc.clone(), plain.plant.clone()), (None, None));
        let text = toml::to_string(&plain).unwrap();
        assert!(
            !text.contains("[plc]") && !text.contains("[plant]"),
            "{text}"
        );
        let with = format!(
            "{good}\n[plc]\nmodbus = \"127.0.0.1:1502\"\n\n[plant]\nmqtt = \"mqtt://127.0.0.1:1883/ylgs/s1\"\n"
        );
        let c = StationConfig::parse(&with, p).unwrap();
        let plc = c.plc.clone().unwrap();
        assert_eq!(plc.modbus.as_deref(), Some("127.0.0.1:1502"));
        assert!(!plc.modbus_write);
        let back = StationConfig::parse(&toml::to_string(&c).unwrap(), p).unwrap();
        assert_eq!(back, c);
        let e = StationConfig::parse(&with.replace("127.0.0.1:1502", "localhost"), p).unwrap_err();
        assert!(
            e.to_string().contains("`plc.modbus`: expected ADDR:PORT"),
            "{e}"
        );
        let e = StationConfig::parse(&with.replace("mqtt://", "http://"), p).unwrap_err();
        assert!(e.to_string().contains("`plant.mqtt`"), "{e}");
        let e = StationConfig::parse(&with.replace("modbus =", "modbuss ="), p).unwrap_err();
        assert!(e.to_string().contains("modbuss"), "{e}");
    }

    #[test]
    fn the_verification_interval_defaults_to_8_h_and_is_checked() {
        let good = include_str!("../calib/sim-station.toml");
        let p = Path::new("calib/v.toml");
        let plain = StationConfig::parse(good, p).unwrap();
        assert_eq!(plain.verification, VerificationConfig::default());
        assert_eq!(plain.verification.interval_h, 8.0);
        let with = format!("{good}\n[verification]\ninterval_h = 12\njournal = \"welds.jsonl\"\n");
        let c = StationConfig::parse(&with, p).unwrap();
        assert_eq!(c.verification.interval_h, 12.0);
        assert_eq!(
            c.verification.journal.as_deref(),
            Some(Path::new("welds.jsonl"))
        );
        assert_eq!(
            StationConfig::parse(&toml::to_string(&c).unwrap(), p).unwrap(),
            c
        );
        let e = StationConfig::parse(&with.replace("interval_h = 12", "interval_h = 0"), p)
            .unwrap_err();
        assert_eq!(
            e.to_string(),
            "calib/v.toml: field `verification.interval_h`: expected hours, 0 < interval ≤ 168, found 0"
        );
    }

    #[test]
    fn plate_normal_faces_the_camera() {
        let c = StationConfig::default_sim().unwrap();
        let pose = c.plate.cam_from_plate();
        let n = pose.rotation * Vector3::z();
        assert!(n.z < -0.9, "{n:?}");
    }
}
