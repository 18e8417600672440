//! The set of devices built from a station file: the device factory. It
//! sits above the simulator and the drivers and picks, per role, the
//! simulated device or the real driver the station file names.

use crate::config::{DeviceKind, StationConfig};
use crate::devices::camera::{CameraSource, CaptureSettings, OpenCvCamera};
use crate::devices::serial::{SerialGalvo, SerialRangefinder};
use crate::devices::worker::{ThreadedGalvo, ThreadedRangefinder};
use crate::devices::{Camera, Galvo, GalvoLimits, Rangefinder};
use crate::sim::{self, GroundTruth, SimControl};

/// The devices of one station.
pub struct Station {
    /// The station file the devices were opened from.
    pub config: StationConfig,
    /// The camera.
    pub camera: Box<dyn Camera>,
    /// The galvo scanner.
    pub galvo: Box<dyn Galvo>,
    /// The rangefinder.
    pub rangefinder: Box<dyn Rangefinder>,
}

impl Station {
    /// A station of scripted fakes that never move (`devices::fake`): a
    /// camera of `resolution` that gives no frame, a galvo that accepts
    /// every command, a rangefinder that reads `range_mm`. For unit tests
    /// of what drives a station.
    pub fn of_still_fakes(config: StationConfig, resolution: (u32, u32), range_mm: f64) -> Self {
        use crate::devices::fake::{FakeCamera, FakeGalvo, FakeRangefinder};
        let (galvo, _) = FakeGalvo::accepting();
        Self {
            camera: Box::new(FakeCamera {
                script: Default::default(),
                resolution,
            }),
            galvo: Box::new(galvo),
            rangefinder: Box::new(FakeRangefinder::constant(range_mm)),
            config,
        }
    }
}

/// An opened station: its devices and, for a simulated one, the
/// ground-truth and scenario handles (never given to the engine).
pub struct OpenedStation {
    /// The devices.
    pub station: Station,
    /// The simulator's truth, for a simulated station.
    pub truth: Option<GroundTruth>,
    /// The simulator's scenario control, for a simulated station.
    pub control: Option<SimControl>,
}

/// A station could not be opened.
#[derive(Debug, thiserror::Error)]
pub enum StationError {
    /// The station file names a device it cannot drive.
    #[error("station file [devices]: {0}")]
    Devices(&'static str),
    /// The simulator could not be built from the station file.
    #[error("simulator")]
    Sim(#[from] crate::sim::SimError),
    /// A device's I/O thread could not be started.
    #[error("cannot start the {role} thread")]
    Thread {
        /// camera, galvo or rangefinder.
        role: &'static str,
        /// What the OS said.
        source: std::io::Error,
    },
}

/// Builds the station's devices: the simulator for the simulated roles,
/// the drivers for the real ones (a simulated camera can work with a real
/// galvo or rangefinder). Serial drivers run on their own threads; an
/// OpenCV camera that is absent opens as lost and keeps being retried.
pub fn open(config: StationConfig) -> Result<OpenedStation, StationError> {
    let rig = sim::SimRig::new(&config).map_err(StationError::Sim)?;
    let truth = rig.ground_truth();
    let control = rig.control();
    let (sim_camera, sim_galvo, sim_range) = rig.into_devices();
    let d = &config.devices;
    let camera: Box<dyn Camera> = match d.camera {
        DeviceKind::Sim => Box::new(sim_camera),
        DeviceKind::Opencv => Box::new(opencv_camera(&config)?),
        DeviceKind::Serial => {
            return Err(StationError::Devices(
                "camera = \"serial\": a camera is \"sim\" or \"opencv\"",
            ));
        }
    };
    let galvo: Box<dyn Galvo> = match d.galvo {
        DeviceKind::Sim => Box::new(sim_galvo),
        DeviceKind::Opencv => {
            return Err(StationError::Devices(
                "galvo = \"opencv\": a galvo is \"sim\" or \"serial\"",
            ));
        }
        DeviceKind::Serial => serial_galvo(&config)?,
    };
    let rangefinder: Box<dyn Rangefinder> = match d.rangefinder {
        // In real time a simulated shot takes its time on the wall clock:
        // on its own thread, as a serial rangefinder's, so that a burst
        // never holds up the camera's frames.
        DeviceKind::Sim if config.sim.realtime => Box::new(
            ThreadedRangefinder::spawn(Box::new(sim_range)).map_err(|source| {
                StationError::Thread {
                    role: "rangefinder",
                    source,
                }
            })?,
        ),
        DeviceKind::Sim => Box::new(sim_range),
        DeviceKind::Opencv => {
            return Err(StationError::Devices(
                "rangefinder = \"opencv\": a rangefinder is \"sim\" or \"serial\"",
            ));
        }
        DeviceKind::Serial => serial_rangefinder(&config)?,
    };
    Ok(OpenedStation {
        station: Station {
            config,
            camera,
            galvo,
            rangefinder,
        },
        truth: Some(truth),
        control: Some(control),
    })
}

fn opencv_camera(config: &StationConfig) -> Result<OpenCvCamera, StationError> {
    let d = &config.devices;
    let source = d.camera_source.as_deref().ok_or(StationError::Devices(
        "camera = \"opencv\" needs camera_source (an index, a device, a video file or a URL)",
    ))?;
    let c = &config.camera;
    Ok(OpenCvCamera::new(
        CameraSource::parse(source),
        CaptureSettings {
            width: c.width,
            height: c.height,
            fps: c.fps,
            fourcc: d.camera_fourcc.clone(),
            exposure: std::time::Duration::from_secs_f64(c.exposure_ms / 1000.0),
            gain_db: c.gain_db,
        },
    ))
}

fn serial_galvo(config: &StationConfig) -> Result<Box<dyn Galvo>, StationError> {
    let d = &config.devices;
    let port = d.galvo_port.clone().ok_or(StationError::Devices(
        "galvo = \"serial\" needs galvo_port (the bridge's serial device)",
    ))?;
    let model = config.galvo.model();
    let driver = SerialGalvo::new(
        port,
        d.galvo_baud,
        GalvoLimits {
            max_mechanical_rad: config.galvo.max_mechanical_deg.to_radians(),
            x_map: model.x_map,
            y_map: model.y_map,
        },
    );
    let threaded =
        ThreadedGalvo::spawn(Box::new(driver)).map_err(|source| StationError::Thread {
            role: "galvo",
            source,
        })?;
    Ok(Box::new(threaded))
}

fn serial_rangefinder(config: &StationConfig) -> Result<Box<dyn Rangefinder>, StationError> {
    let d = &config.devices;
    let port = d.rangefinder_port.clone().ok_or(StationError::Devices(
        "rangefinder = \"serial\" needs rangefinder_port (its serial device)",
    ))?;
    let protocol = d.rangefinder_protocol.ok_or(StationError::Devices(
        "rangefinder = \"serial\" needs rangefinder_protocol: benewake, jrt or ascii",
    ))?;
    let driver = SerialRangefinder::new(port, d.rangefinder_baud, protocol);
    let threaded =
        ThreadedRangefinder::spawn(Box::new(driver)).map_err(|source| StationError::Thread {
            role: "rangefinder",
            source,
        })?;
    Ok(Box::new(threaded))
}
