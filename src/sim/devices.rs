//! The simulated devices: camera, galvo and rangefinder implementing the
//! device traits over the shared simulated world.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex, MutexGuard};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use crossbeam_channel::{Receiver, RecvTimeoutError, Sender, TrySendError};

use super::world::SimWorld;
use crate::devices::{
    Camera, DeviceError, Frame, Galvo, GalvoLimits, GalvoState, RangeReading, Rangefinder,
};
use crate::geometry::GalvoCodes;

pub(crate) type Shared = Arc<Mutex<SimWorld>>;

fn lock<'a>(world: &'a Shared, device: &str) -> Result<MutexGuard<'a, SimWorld>, DeviceError> {
    world.lock().map_err(|_| DeviceError::Failed {
        device: device.to_owned(),
        message: "the simulator failed in another thread".to_owned(),
    })
}

/// Frames the real-time camera thread may hold ahead of the engine; when
/// the engine is slower, the oldest is dropped, as a camera driver's ring
/// buffer does, and the gap in `seq` shows it.
const FRAMES_AHEAD: usize = 1;

/// The simulated camera. In real-time mode a named thread
/// (`ylgs-sim-camera`) renders each frame at its time on the wall clock,
/// ahead of the engine, and hands it over through a bounded queue; a
/// frame's `seq` counts the sensor's frame slots, so a frame skipped or
/// dropped leaves a gap. Otherwise each call renders the next frame at once.
pub struct SimCamera {
    pub(crate) world: Shared,
    pub(crate) realtime: bool,
    pub(crate) started: Instant,
    pub(crate) resolution: (u32, u32),
    pub(crate) feed: Option<Feed>,
}

/// The real-time camera thread and the end of its queue.
pub(crate) struct Feed {
    frames: Receiver<Result<Frame, DeviceError>>,
    stop: Arc<AtomicBool>,
    thread: Option<JoinHandle<()>>,
}

impl Drop for Feed {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(t) = self.thread.take() {
            // A camera thread that panicked has nothing left to give.
            t.join().ok();
        }
    }
}

impl SimCamera {
    /// Starts the real-time camera thread.
    fn start_feed(&mut self) -> Result<&Feed, DeviceError> {
        if self.feed.is_none() {
            let (tx, rx) = crossbeam_channel::bounded(FRAMES_AHEAD);
            let stop = Arc::new(AtomicBool::new(false));
            let (world, started, drain, halt) =
                (self.world.clone(), self.started, rx.clone(), stop.clone());
            let thread = std::thread::Builder::new()
                .name("ylgs-sim-camera".into())
                .spawn(move || run_feed(&world, started, &tx, &drain, &halt))
                .map_err(|e| DeviceError::Failed {
                    device: "sim camera".into(),
                    message: format!("cannot start its thread: {e}", e = crate::util::Chain(&e)),
                })?;
            self.feed = Some(Feed {
                frames: rx,
                stop,
                thread: Some(thread),
            });
        }
        self.feed.as_ref().ok_or_else(|| DeviceError::Failed {
            device: "sim camera".into(),
            message: "its thread did not start".into(),
        })
    }
}

/// The real-time camera thread: each frame slot `k` (at `k` frame periods
/// on the wall clock) is fixed under the world's lock and rendered outside
/// it; a slot already past by more than a period is skipped.
fn run_feed(
    world: &Shared,
    started: Instant,
    tx: &Sender<Result<Frame, DeviceError>>,
    drain: &Receiver<Result<Frame, DeviceError>>,
    stop: &AtomicBool,
) {
    let mut slot: u64 = 1;
    while !stop.load(Ordering::Relaxed) {
        let period = match lock(world, "sim camera") {
            Ok(w) => w.frame_period(),
            Err(e) => {
                // The reader may be gone; there is no one else to tell.
                tx.send(Err(e)).ok();
                return;
            }
        };
        let due = period.mul_f64(slot as f64);
        let now = started.elapsed();
        if due > now {
            // Sleep in short steps so that a stop is seen promptly.
            std::thread::sleep((due - now).min(Duration::from_millis(50)));
            continue;
        }
        if now > due + period {
            slot = (now.as_secs_f64() / period.as_secs_f64()).floor() as u64;
            continue;
        }
        let prepared = match lock(world, "sim camera") {
            Ok(mut w) => w.prepare_frame(due),
            Err(e) => {
                // The reader may be gone; there is no one else to tell.
                tx.send(Err(e)).ok();
                return;
            }
        };
        let (mut frame, lent) = prepared.render();
        if let Ok(mut w) = lock(world, "sim camera") {
            w.return_renderer(lent);
        }
        frame.seq = slot;
        frame.exposed_at = Some(started + due);
        slot += 1;
        let mut item = Ok(frame);
        loop {
            match tx.try_send(item) {
                Ok(()) => break,
                Err(TrySendError::Full(back)) => {
                    // The engine is behind: the oldest frame goes.
                    drain.try_recv().ok();
                    item = back;
                }
                Err(TrySendError::Disconnected(_)) => return,
            }
        }
    }
}

impl Camera for SimCamera {
    fn name(&self) -> &str {
        "sim camera"
    }

    fn resolution(&self) -> (u32, u32) {
        self.resolution
    }

    fn next_frame(&mut self, timeout: Duration) -> Result<Frame, DeviceError> {
        if !self.realtime {
            return Ok(lock(&self.world, self.name())?.render_next_frame());
        }
        match self.start_feed()?.frames.recv_timeout(timeout) {
            Ok(r) => r,
            Err(RecvTimeoutError::Timeout) => Err(DeviceError::Timeout {
                device: self.name().to_owned(),
                timeout,
            }),
            Err(RecvTimeoutError::Disconnected) => Err(DeviceError::Failed {
                device: self.name().to_owned(),
                message: "its thread stopped".to_owned(),
            }),
        }
    }

    fn exposure(&self) -> Duration {
        self.world.lock().map_or(Duration::ZERO, |w| w.exposure)
    }

    fn set_exposure(&mut self, exposure: Duration) -> Result<(), DeviceError> {
        let mut w = lock(&self.world, "sim camera")?;
        if exposure.is_zero() || exposure >= w.frame_period() {
            return Err(DeviceError::OutOfRange {
                device: "sim camera".into(),
                what: "exposure",
                detail: format!(
                    "{exposure:?} is not between 0 and the frame period {:?}",
                    w.frame_period()
                ),
            });
        }
        w.exposure = exposure;
        Ok(())
    }

    fn gain_db(&self) -> f64 {
        self.world.lock().map_or(0.0, |w| w.gain_db)
    }

    fn set_gain_db(&mut self, gain_db: f64) -> Result<(), DeviceError> {
        if !(0.0..=24.0).contains(&gain_db) {
            return Err(DeviceError::OutOfRange {
                device: "sim camera".into(),
                what: "gain",
                detail: format!("{gain_db} dB is not within 0–24 dB"),
            });
        }
        lock(&self.world, "sim camera")?.gain_db = gain_db;
        Ok(())
    }
}

/// The simulated galvo: commands take effect through the per-axis dynamics.
pub struct SimGalvo {
    pub(crate) world: Shared,
    pub(crate) limits: GalvoLimits,
}

impl Galvo for SimGalvo {
    fn name(&self) -> &str {
        "sim galvo"
    }

    fn limits(&self) -> GalvoLimits {
        self.limits
    }

    fn command(&mut self, codes: GalvoCodes) -> Result<(), DeviceError> {
        let mut w = lock(&self.world, "sim galvo")?;
        w.sync_to_wall();
        w.command_galvo(codes);
        Ok(())
    }

    fn state(&mut self) -> Result<GalvoState, DeviceError> {
        let mut w = lock(&self.world, "sim galvo")?;
        w.sync_to_wall();
        Ok(w.galvo_state())
    }
}

/// The simulated rangefinder: measures along the beam to the first
/// surface. In real time a shot takes its measuring time and its latency
/// on the wall clock (the station runs it on its own thread); otherwise it
/// advances the simulated clock by them at once.
pub struct SimRangefinder {
    pub(crate) world: Shared,
    pub(crate) realtime: bool,
    pub(crate) continuous: bool,
    pub(crate) last: Option<RangeReading>,
}

impl Rangefinder for SimRangefinder {
    fn name(&self) -> &str {
        "sim rangefinder"
    }

    fn single_shot(&mut self, _timeout: Duration) -> Result<RangeReading, DeviceError> {
        let r = if self.realtime {
            let (measure, latency) = lock(&self.world, "sim rangefinder")?.range_times();
            std::thread::sleep(measure);
            let r = lock(&self.world, "sim rangefinder")?.range_at_wall();
            std::thread::sleep(latency);
            r
        } else {
            lock(&self.world, "sim rangefinder")?.measure_range()
        };
        self.last = Some(r);
        Ok(r)
    }

    fn set_continuous(&mut self, on: bool) -> Result<(), DeviceError> {
        self.continuous = on;
        Ok(())
    }

    fn next_reading(&mut self, timeout: Duration) -> Result<RangeReading, DeviceError> {
        if !self.continuous {
            return Err(DeviceError::Failed {
                device: "sim rangefinder".into(),
                message: "continuous mode is off".into(),
            });
        }
        self.single_shot(timeout)
    }

    fn latest_reading(&self) -> Option<RangeReading> {
        self.last
    }
}
