//! The background station loop: owns the devices, pulls camera frames,
//! reads the rangefinder, steers the galvo on command, and publishes the
//! latest [`Snapshot`] lock-free for the UI. It never waits on the UI; it
//! wakes it through a repaint callback.

pub mod arc;
pub mod filter;
pub mod pipeline;
pub mod torch;
pub mod ylgs;

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use arc_swap::ArcSwapOption;
use crossbeam_channel::{Receiver, Sender, TryRecvError};
use nalgebra::Point2;

use crate::devices::{Frame, GalvoState, RangeReading};
use crate::geometry::{CameraModel, GalvoCodes, GalvoModel};
use crate::station::Station;

/// What the engine publishes after each frame.
#[derive(Debug, Clone)]
pub struct Snapshot {
    pub frame: Frame,
    pub range: Option<RangeReading>,
    pub galvo: Option<GalvoState>,
    /// Frames per second over the last second.
    pub fps: f64,
    /// Time spent on this frame's stages, ms.
    pub frame_ms: f64,
    /// Device problems, one line each.
    pub health: Vec<String>,
    pub station_name: String,
}

/// Commands the UI sends.
#[derive(Debug, Clone, PartialEq)]
pub enum Command {
    /// Steer the beam through this pixel at the given depth using the
    /// nominal (configured) calibration.
    AimAtPixel {
        pixel: Point2<f64>,
        depth_mm: f64,
    },
    AimCodes(GalvoCodes),
    Stop,
}

/// Handle to a running engine.
pub struct EngineHandle {
    snapshot: Arc<ArcSwapOption<Snapshot>>,
    commands: Sender<Command>,
    stop: Arc<AtomicBool>,
    thread: Option<JoinHandle<()>>,
}

impl EngineHandle {
    /// The newest snapshot, if any frame has arrived.
    pub fn latest(&self) -> Option<Arc<Snapshot>> {
        self.snapshot.load_full()
    }

    /// Sends a command; a stopped engine ignores it.
    pub fn send(&self, c: Command) {
        let _ = self.commands.send(c);
    }
}

impl Drop for EngineHandle {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        let _ = self.commands.send(Command::Stop);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

/// Starts the engine thread on a station. `repaint` is called after each
/// published snapshot.
pub fn start(station: Station, repaint: Box<dyn Fn() + Send>) -> std::io::Result<EngineHandle> {
    let snapshot = Arc::new(ArcSwapOption::empty());
    let (tx, rx) = crossbeam_channel::unbounded();
    let stop = Arc::new(AtomicBool::new(false));
    let (s2, stop2) = (snapshot.clone(), stop.clone());
    let thread = std::thread::Builder::new()
        .name("ylgs-engine".into())
        .spawn(move || run(station, &s2, &rx, &stop2, &*repaint))?;
    Ok(EngineHandle {
        snapshot,
        commands: tx,
        stop,
        thread: Some(thread),
    })
}

fn run(
    mut station: Station,
    out: &ArcSwapOption<Snapshot>,
    commands: &Receiver<Command>,
    stop: &AtomicBool,
    repaint: &dyn Fn(),
) {
    let camera_model: CameraModel = station.config.camera.model();
    let galvo_model: GalvoModel = station.config.galvo.model();
    let mut times: std::collections::VecDeque<Instant> = std::collections::VecDeque::new();
    while !stop.load(Ordering::Relaxed) {
        let mut health = Vec::new();
        loop {
            match commands.try_recv() {
                Ok(Command::Stop) | Err(TryRecvError::Disconnected) => return,
                Ok(Command::AimCodes(c)) => {
                    if let Err(e) = station.galvo.command(c) {
                        health.push(e.to_string());
                    }
                }
                Ok(Command::AimAtPixel { pixel, depth_mm }) => {
                    let codes = camera_model
                        .pixel_to_ray(&pixel)
                        .map(|r| nalgebra::Point3::from(r.into_inner() * (depth_mm / r.z)))
                        .and_then(|p| galvo_model.codes_for_target_in_cam(&p));
                    match codes {
                        Ok(c) => {
                            if let Err(e) = station.galvo.command(c) {
                                health.push(e.to_string());
                            }
                        }
                        Err(e) => health.push(format!("cannot aim there: {e}")),
                    }
                }
                Err(TryRecvError::Empty) => break,
            }
        }
        let frame = match station.camera.next_frame(Duration::from_millis(500)) {
            Ok(f) => f,
            Err(e) => {
                tracing::warn!("{e}");
                continue;
            }
        };
        let t0 = Instant::now();
        let range = station
            .rangefinder
            .single_shot(Duration::from_millis(50))
            .map_err(|e| health.push(e.to_string()))
            .ok();
        let galvo = station
            .galvo
            .state()
            .map_err(|e| health.push(e.to_string()))
            .ok();
        let now = Instant::now();
        times.push_back(now);
        while times
            .front()
            .is_some_and(|t| now - *t > Duration::from_secs(1))
        {
            times.pop_front();
        }
        out.store(Some(Arc::new(Snapshot {
            frame,
            range,
            galvo,
            fps: times.len() as f64,
            frame_ms: t0.elapsed().as_secs_f64() * 1000.0,
            health,
            station_name: station.config.name.clone(),
        })));
        repaint();
    }
}
