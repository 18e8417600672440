//! Evaluations on the engine's side: [`Command::RunEvaluation`] starts the
//! paper's evaluation on a named thread (`ylgs-eval`) with the station file
//! and the calibrations in force, and reports its progress and its result
//! as events. The evaluation itself (`eval::tables`, which sits above the
//! engine) comes with the request as a function, so the engine names no
//! module above it.
//!
//! [`Command::RunEvaluation`]: super::Command::RunEvaluation

use std::thread::JoinHandle;
use std::time::Instant;

use crossbeam_channel::Sender;

use super::Event;
use super::eval_report::EvalReport;
use crate::calibration::set::CalibrationSet;
use crate::config::{Condition, DeviceKind, StationConfig};

/// An evaluation that failed.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum EvaluationError {
    /// The station has real devices: there is no truth to compare with.
    #[error(
        "the evaluation needs the simulated station (it compares with the simulator's truth); this station has real devices"
    )]
    NotSimulated,
    /// One is running already.
    #[error("an evaluation is already running")]
    Busy,
    /// The evaluation stopped.
    #[error("the evaluation stopped: {0}")]
    Run(String),
    /// Its thread could not start.
    #[error("cannot start the evaluation thread: {0}")]
    Thread(String),
}

/// Runs an evaluation on `config` with the calibrations `cal`, calling
/// `progress(done, total)` after each trial; returns the report.
pub type EvaluateFn = fn(
    config: &StationConfig,
    cal: &CalibrationSet,
    request: &EvaluationParams,
    progress: &mut dyn FnMut(usize, usize),
) -> Result<EvalReport, EvaluationError>;

/// What to evaluate.
#[derive(Debug, Clone, PartialEq)]
pub struct EvaluationParams {
    /// Repetitions per distance group and position.
    pub reps: usize,
    /// Conditions, pooled per distance group.
    pub conditions: Vec<Condition>,
    /// Distance groups, m.
    pub distances_m: Vec<f64>,
}

/// A request to evaluate: the parameters and the evaluation to run.
#[derive(Clone)]
pub struct EvaluationRequest {
    /// What to evaluate.
    pub params: EvaluationParams,
    /// The evaluation (`eval::tables::evaluate`).
    pub run: EvaluateFn,
}

impl std::fmt::Debug for EvaluationRequest {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("EvaluationRequest")
            .field("params", &self.params)
            .finish_non_exhaustive()
    }
}

impl PartialEq for EvaluationRequest {
    /// Requests are equal when they ask for the same evaluation parameters.
    fn eq(&self, other: &Self) -> bool {
        self.params == other.params
    }
}

/// The evaluation thread while it runs.
/// The evaluation runner the engine owns: at most one evaluation at a
/// time, on its own thread.
#[derive(Default)]
pub(super) struct EvaluationRunner {
    running: Option<JoinHandle<()>>,
}

impl EvaluationRunner {
    /// Starts an evaluation of `config` with the calibrations `cal` on the
    /// `ylgs-eval` thread, its progress and result sent to `events`;
    /// refuses a second one and a station with real devices.
    pub(super) fn start(
        &mut self,
        config: &StationConfig,
        cal: &CalibrationSet,
        events: &Sender<Event>,
        request: EvaluationRequest,
    ) -> Result<(), EvaluationError> {
        if self.running.as_ref().is_some_and(|t| !t.is_finished()) {
            return Err(EvaluationError::Busy);
        }
        let d = &config.devices;
        if [d.camera, d.galvo, d.rangefinder] != [DeviceKind::Sim; 3] {
            return Err(EvaluationError::NotSimulated);
        }
        let (config, cal, events) = (config.clone(), cal.clone(), events.clone());
        let thread = std::thread::Builder::new()
            .name("ylgs-eval".into())
            .spawn(move || evaluate(&config, &cal, &request, &events))
            .map_err(|e| EvaluationError::Thread(crate::util::chain(&e)))?;
        self.running = Some(thread);
        Ok(())
    }
}

/// The evaluation thread's body: progress, then the report or the reason.
fn evaluate(
    config: &StationConfig,
    cal: &CalibrationSet,
    request: &EvaluationRequest,
    events: &Sender<Event>,
) {
    let started = Instant::now();
    // A closed channel (the engine stopped) only silences the reports.
    let send = |e: Event| events.send(e).is_ok();
    send(Event::EvaluationProgress { done: 0, total: 0 });
    let result = (request.run)(config, cal, &request.params, &mut |done, total| {
        send(Event::EvaluationProgress { done, total });
    });
    match result {
        Ok(report) => send(Event::EvaluationFinished {
            report: Box::new(report),
            seconds: started.elapsed().as_secs_f64(),
        }),
        Err(e) => send(Event::EvaluationFailed {
            reason: crate::util::chain(&e),
        }),
    };
}
