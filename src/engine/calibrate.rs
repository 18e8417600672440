//! Calibration jobs on the engine thread, for the GUI's wizards: the job
//! (`calibration::jobs`) drives the engine's own devices; progress,
//! prompts and the result go out as events; the wizard's Continue and
//! Cancel come back as commands. The result waits until the technician
//! saves it (with a backup of the previous file) or discards it: a
//! cancelled or failed job changes nothing.

use std::cell::{Cell, RefCell};
use std::time::Duration;

use crossbeam_channel::{Receiver, RecvTimeoutError, Sender, TryRecvError};

use super::{Command, Event};
use crate::calibration::jobs::{SimTechnician, Technician, TechnicianError};
use crate::layout::Hole;

/// What a job shares with the engine while it runs: the command channel
/// (Continue, Cancel; anything else waits until the job is over) and the
/// event channel.
pub struct Desk<'a> {
    /// The job's name in its progress and prompt events.
    pub job: &'static str,
    /// The engine's commands.
    pub commands: &'a Receiver<Command>,
    /// The engine's events (progress, prompts).
    pub events: &'a Sender<Event>,
    /// Commands that arrived during the job, for after it.
    pub deferred: RefCell<Vec<Command>>,
    /// Whether the technician cancelled the job.
    pub cancelled: Cell<bool>,
}

impl Desk<'_> {
    fn emit(&self, e: Event) {
        // Nobody listening (the window closed) is not an error.
        self.events.send(e).ok();
    }

    /// Takes the commands waiting; notes a Cancel (or Stop).
    pub fn poll(&self) {
        loop {
            match self.commands.try_recv() {
                Ok(Command::CancelCalibration) => self.cancelled.set(true),
                Ok(Command::Stop) => {
                    self.cancelled.set(true);
                    self.deferred.borrow_mut().push(Command::Stop);
                }
                Ok(Command::Continue) => {}
                Ok(other) => self.deferred.borrow_mut().push(other),
                Err(TryRecvError::Empty) => return,
                Err(TryRecvError::Disconnected) => {
                    self.cancelled.set(true);
                    return;
                }
            }
        }
    }

    fn check(&self) -> Result<(), TechnicianError> {
        self.poll();
        if self.cancelled.get() {
            Err(TechnicianError::Cancelled)
        } else {
            Ok(())
        }
    }

    /// Reports progress (and notices a Cancel).
    pub fn progress(&self, stage: &str, done: usize, total: usize) {
        self.poll();
        self.emit(Event::CalibrationProgress {
            job: self.job,
            stage: stage.to_owned(),
            done,
            total,
        });
    }

    /// Asks the technician to do something; returns on Continue.
    fn ask(&self, text: String) -> Result<(), TechnicianError> {
        self.check()?;
        self.emit(Event::CalibrationPrompt {
            job: self.job,
            text,
        });
        loop {
            match self.commands.recv_timeout(Duration::from_millis(100)) {
                Ok(Command::Continue) => return Ok(()),
                Ok(Command::CancelCalibration) => {
                    self.cancelled.set(true);
                    return Err(TechnicianError::Cancelled);
                }
                Ok(Command::Stop) | Err(RecvTimeoutError::Disconnected) => {
                    self.cancelled.set(true);
                    self.deferred.borrow_mut().push(Command::Stop);
                    return Err(TechnicianError::Cancelled);
                }
                Ok(other) => self.deferred.borrow_mut().push(other),
                Err(RecvTimeoutError::Timeout) => {}
            }
        }
    }
}

/// The technician of a job run by the engine: the simulator's scenario
/// when the station is simulated, otherwise the person at the wizard.
pub struct WizardTechnician<'a, 'd> {
    /// The job's channels.
    pub desk: &'a Desk<'d>,
    /// The simulator's scenario when the station is simulated.
    pub sim: Option<&'a mut SimTechnician>,
}

impl Technician for WizardTechnician<'_, '_> {
    fn place_plate(&mut self, distance_mm: f64) -> Result<(), TechnicianError> {
        self.desk.check()?;
        match &mut self.sim {
            Some(s) => s.place_plate(distance_mm),
            None => self.desk.ask(format!(
                "Set the plate square to the camera at about {distance_mm:.0} mm, then press Continue."
            )),
        }
    }

    fn clear_plate(&mut self) -> Result<(), TechnicianError> {
        self.desk.check()?;
        match &mut self.sim {
            Some(s) => s.clear_plate(),
            None => self.desk.ask(
                "Clear the view of the plate (no torch in front of it), then press Continue."
                    .into(),
            ),
        }
    }

    fn hold_tip(
        &mut self,
        hole: &Hole,
        index: usize,
        total: usize,
        attitude: [f64; 3],
    ) -> Result<(), TechnicianError> {
        self.desk.check()?;
        match &mut self.sim {
            Some(s) => s.hold_tip(hole, index, total, attitude),
            None => self.desk.ask(format!(
                "Pose {}/{total}: rest the nozzle in hole {} and tilt the torch a different way, then press Continue.",
                index + 1,
                hole.id
            )),
        }
    }

    fn range_pairs(
        &mut self,
    ) -> Option<Result<crate::calibration::range::RangePairs, TechnicianError>> {
        self.sim.as_mut().and_then(|s| s.range_pairs())
    }

    fn board_views(
        &mut self,
        n: usize,
        board: &crate::calibration::camera::Board,
    ) -> Option<Result<Vec<(std::path::PathBuf, opencv::core::Mat)>, TechnicianError>> {
        self.sim.as_mut().and_then(|s| s.board_views(n, board))
    }

    fn keep_going(&mut self) -> Result<(), TechnicianError> {
        self.desk.check()
    }
}
