//! The engine's commands: aiming, scheme and layout changes, alarms
//! acknowledged, a station restart (the only place devices are reopened
//! while running), calibration jobs with Save/Discard, and the daily
//! verification (`engine::verify`) with its journal record.

use crossbeam_channel::{Receiver, TryRecvError};
use nalgebra::Point3;

use super::book::HoleBook;
use super::calibrate;
use super::core::{Engine, device_board};
use super::guided::{GuidedCapture, GuidedCommand};
use super::pipeline::Pipeline;
use super::verify::{self, Verification, VerifyInputs, VerifyPlan};
use super::{AlarmChange, Command, Event};
use crate::calibration::jobs::{self, Job, SimTechnician, Technician};
use crate::calibration::set::CalibrationSet;
use crate::config::StationConfig;

/// What an engine that replays takes from its channel besides Stop: what
/// the window may change while watching (the recorded commands come from
/// the recording).
fn taken_in_replay(c: &Command) -> bool {
    matches!(c, Command::SelectScheme(_) | Command::AcknowledgeAlarms)
}

impl Engine {
    /// Handles the commands waiting; false when the engine must stop.
    pub(super) fn handle_commands(
        &mut self,
        commands: &Receiver<Command>,
        notes: &mut Vec<String>,
    ) -> bool {
        let mut queued = std::mem::take(&mut self.deferred);
        if let Some(source) = self.command_source.as_mut() {
            queued.extend(source());
        }
        let mut deferred = queued.into_iter();
        let replaying = self.command_source.is_some();
        loop {
            let (next, from_channel) = match deferred.next() {
                Some(c) => (Ok(c), false),
                None => (commands.try_recv(), true),
            };
            match next {
                Ok(Command::Stop) | Err(TryRecvError::Disconnected) => return false,
                Ok(c) if from_channel && replaying && !taken_in_replay(&c) => {
                    notes.push(format!(
                        "{} is not available in a replay",
                        c.recorded()["command"].as_str().unwrap_or("that command")
                    ));
                }
                Ok(c) => self.handle(c, notes),
                Err(TryRecvError::Empty) => return true,
            }
        }
    }

    fn handle(&mut self, command: Command, notes: &mut Vec<String>) {
        if let Some(r) = &self.recorder {
            r.json(
                crate::record::Topic::Commands,
                r.clock_ns(),
                &command.recorded(),
            );
        }
        match command {
            Command::Stop => {}
            Command::Calibrate(job) => {
                self.guided = None;
                self.job = Some(job);
            }
            Command::Continue | Command::CancelCalibration => {}
            Command::SaveCalibration { force } => self.save_calibration(force),
            Command::DiscardCalibration => {
                self.finished = None;
                self.guided = None;
            }
            Command::Guided(g) => self.guided_step(g),
            Command::Verify(plan) => self.verify = Some(plan),
            Command::LoadLayout(layout) => {
                self.holes = Some(HoleBook::new(layout, self.journal.as_ref()));
            }
            Command::SelectScheme(s) => {
                self.scheme = s;
                self.pipeline.run_loop = s.uses_laser();
                self.pipeline.reset();
                self.history.clear();
            }
            Command::AcknowledgeAlarms => {
                for alarm in self.alarms.acknowledge_all() {
                    self.emit(Event::Alarm {
                        change: AlarmChange::Acknowledged,
                        alarm,
                    });
                }
            }
            Command::Restart(config) => self.restart(*config),
            Command::OpenReplay(file) => {
                let e = self.window_replay.open(&file, None, false, 1.0);
                self.emit_some(e);
            }
            Command::LeaveReplay => {
                let e = self.window_replay.leave();
                self.emit_some(e);
            }
            Command::Replay(c) => {
                let e = self.window_replay.control(c, notes);
                self.emit_some(e);
            }
            Command::RunEvaluation(request) => {
                let started = self.evaluation.start(
                    &self.station.config,
                    &self.pipeline.cal,
                    &self.events,
                    request,
                );
                if let Err(e) = started {
                    self.emit(Event::EvaluationFailed {
                        reason: crate::util::chain(&e),
                    });
                }
            }
            Command::AimCodes(c) => {
                self.pipeline.run_loop = false;
                if let Err(e) = self.station.galvo.command(c) {
                    notes.push(crate::util::chain(&e));
                }
            }
            Command::AimAtPixel { pixel, depth_mm } => {
                self.pipeline.run_loop = false;
                let cal = &self.pipeline.cal;
                let codes = cal
                    .camera
                    .pixel_to_ray(&pixel)
                    .map(|r| Point3::from(r.into_inner() * (depth_mm / r.z)))
                    .and_then(|p| cal.galvo.codes_for_target_in_cam(&p));
                match codes {
                    Ok(c) => {
                        if let Err(e) = self.station.galvo.command(c) {
                            notes.push(crate::util::chain(&e));
                        }
                    }
                    Err(e) => {
                        notes.push(format!("cannot aim there: {e}", e = crate::util::Chain(&e)))
                    }
                }
            }
        }
    }

    /// Closes the devices and opens the station again with `config`; on
    /// failure the station runs on as before and says why.
    fn restart(&mut self, config: StationConfig) {
        let cal = CalibrationSet::load(&self.calib_dir, &config);
        let pipeline = match Pipeline::new(&config, cal) {
            Ok(p) => p,
            Err(e) => {
                self.emit(Event::RestartFailed {
                    reason: crate::util::chain(&e),
                });
                return;
            }
        };
        // The old devices close first: a real port cannot be opened twice.
        let opened = match crate::station::open(config.clone()) {
            Ok(o) => o,
            Err(e) => {
                self.emit(Event::RestartFailed {
                    reason: crate::util::chain(&e),
                });
                return;
            }
        };
        self.station = match &self.recorder {
            Some(r) => r.wrap(opened.station),
            None => opened.station,
        };
        self.sim_technician = opened
            .control
            .map(|control| SimTechnician { control, config });
        self.pipeline = pipeline;
        self.pipeline.run_loop = self.scheme.uses_laser();
        self.devices = device_board(&self.station);
        // The new station file may name another verification journal.
        self.verification_journal = None;
        // A guided capture was planned with the old station's camera.
        self.guided = None;
        self.history.clear();
        self.emit(Event::StationRestarted {
            station: self.station.config.name.clone(),
        });
        self.announce_calibration();
    }

    /// Runs a calibration job on the engine's devices (tracking paused).
    pub(super) fn run_job(&mut self, job: &Job, commands: &Receiver<Command>) {
        let desk = calibrate::Desk {
            job: job.name(),
            commands,
            events: &self.events,
            deferred: Default::default(),
            cancelled: Default::default(),
        };
        let config = self.station.config.clone();
        if let Some(s) = &self.sim_technician {
            // The simulated welder steps back while the technician works.
            s.control.set_torch_hidden(true);
        }
        let result = {
            let mut tech = calibrate::WizardTechnician {
                desk: &desk,
                sim: self.sim_technician.as_mut(),
            };
            jobs::run(
                job,
                &mut self.station,
                &config,
                &self.pipeline.cal,
                &mut tech,
                &mut |stage, i, n| desk.progress(stage, i, n),
            )
        };
        self.scene_back(&config);
        self.deferred = desk.deferred.into_inner();
        self.pipeline.reset();
        match result {
            Ok(r) => {
                self.emit(Event::CalibrationFinished {
                    job: job.name(),
                    pass: r.pass,
                    threshold: r.threshold.clone(),
                    measured: r.measured.clone(),
                    summary: r.summary.clone(),
                });
                self.finished = Some((job.name(), r));
            }
            Err(e) => self.emit(Event::CalibrationFailed {
                job: job.name(),
                reason: crate::util::chain(&e),
            }),
        }
    }

    /// After a job or a verification: the simulated welder and the plate
    /// back where the station file has them.
    fn scene_back(&self, config: &StationConfig) {
        if let Some(s) = &self.sim_technician {
            s.control.set_static_torch(None);
            s.control.set_torch_hidden(false);
            if let Err(e) = s.control.place_plate(config.plate.distance_mm) {
                tracing::error!(
                    "simulator: the plate could not go back: {e}",
                    e = crate::util::Chain(&e)
                );
            }
        }
    }

    /// Runs the daily verification on the engine's devices (tracking
    /// paused): progress and prompts as the calibration events of job
    /// [`verify::JOB`], the result as `VerificationFinished`, its record
    /// appended to the station's journal.
    pub(super) fn run_verification(&mut self, plan: &VerifyPlan, commands: &Receiver<Command>) {
        let config = self.station.config.clone();
        let mut layout = config.plate.layout.build();
        layout.source = Some(layout.identity());
        let desk = calibrate::Desk {
            job: verify::JOB,
            commands,
            events: &self.events,
            deferred: Default::default(),
            cancelled: Default::default(),
        };
        if let Some(s) = &self.sim_technician {
            // The simulated welder steps back while the plate is checked.
            s.control.set_torch_hidden(true);
        }
        let result = verify::ready(&self.pipeline.cal, &self.calib_dir)
            .map_err(|e| crate::util::chain(&e))
            .and_then(|()| {
                let mut tech = calibrate::WizardTechnician {
                    desk: &desk,
                    sim: self.sim_technician.as_mut(),
                };
                tech.clear_plate().map_err(|e| {
                    format!(
                        "the plate's view must be clear: {e}",
                        e = crate::util::Chain(&e)
                    )
                })
            })
            .and_then(|()| {
                let inputs = VerifyInputs {
                    config: &config,
                    cal: &self.pipeline.cal,
                    layout: &layout,
                };
                let mut progress = |stage: &str, i: usize, n: usize| desk.progress(stage, i, n);
                verify::run(&mut self.station, &inputs, plan, &mut progress)
                    .map_err(|e| crate::util::chain(&e))
            })
            .and_then(|v| {
                desk.poll();
                if desk.cancelled.get() {
                    Err("cancelled by the technician; nothing was recorded".to_owned())
                } else {
                    Ok(v)
                }
            });
        self.scene_back(&config);
        self.deferred = desk.deferred.into_inner();
        self.pipeline.reset();
        match result {
            Ok(v) => {
                let (recorded, note) = match self.record_verification(&v, &config, &layout) {
                    Ok(r) => (r, None),
                    Err(e) => (None, Some(e)),
                };
                self.emit(Event::VerificationFinished {
                    result: Box::new(v),
                    recorded,
                    note,
                });
            }
            Err(reason) => self.emit(Event::CalibrationFailed {
                job: verify::JOB,
                reason,
            }),
        }
    }

    /// Appends a verification's record to the station's journal: the
    /// engine's own (its status in the snapshot follows at once), else the
    /// station file's `[verification] journal`; the file and line, or
    /// `None` when no journal is configured.
    fn record_verification(
        &mut self,
        v: &Verification,
        config: &StationConfig,
        layout: &crate::layout::Layout,
    ) -> Result<Option<(String, u64)>, String> {
        let inputs = VerifyInputs {
            config,
            cal: &self.pipeline.cal,
            layout,
        };
        let record = v.record(&inputs, self.record.operator.clone());
        let hours = config.verification.interval_h;
        if let Some(j) = self.journal.as_mut() {
            let a = j
                .append_verification(record)
                .map_err(|e| crate::util::chain(&e))?;
            self.verification =
                verify::VerificationStatus::from_records(j.contents().verifications(), hours);
            return Ok(Some((j.path().display().to_string(), a.seq)));
        }
        let Some(path) = &config.verification.journal else {
            return Ok(None);
        };
        let mut j = match self.verification_journal.take() {
            Some(j) if j.path() == path.as_path() => j,
            _ => {
                crate::layout::journal::Journal::open(path)
                    .map_err(|e| crate::util::chain(&e))?
                    .0
            }
        };
        let id = layout.identity();
        if let Some((line, other)) = j.contents().other_layout(&id) {
            return Err(format!(
                "the verification was not recorded: journal {} (line {line}) holds welds of \
                 layout {}, not of {}",
                path.display(),
                other.file,
                id.file
            ));
        }
        let a = j
            .append_verification(record)
            .map_err(|e| crate::util::chain(&e))?;
        self.verification =
            verify::VerificationStatus::from_records(j.contents().verifications(), hours);
        self.verification_journal = Some(j);
        Ok(Some((path.display().to_string(), a.seq)))
    }

    /// Writes the calibration report of the calibration folder next to its
    /// files (`report-<time>.pdf`); a failure raises an alarm and never
    /// undoes the Save.
    fn write_calibration_report(&mut self) -> Option<String> {
        use crate::report::calibration as report;
        let out = report::path_in(&self.calib_dir, &crate::calibration::files::now_rfc3339());
        let written = report::StationEntry::of_config(&self.station.config)
            .and_then(|station| report::write_pdf(&self.calib_dir, station, &out));
        match written {
            Ok(_) => Some(out.display().to_string()),
            Err(e) => {
                self.occur_alarm(
                    super::AlarmKind::CalibrationReportNotWritten,
                    format!(
                        "the calibration was saved, but its report was not written: {e}",
                        e = crate::util::Chain(&e)
                    ),
                );
                None
            }
        }
    }

    /// A step of the guided camera capture.
    fn guided_step(&mut self, step: GuidedCommand) {
        if step == GuidedCommand::Start {
            self.finished = None;
            self.guided = Some(GuidedCapture::start(
                self.pipeline.cal.camera,
                self.station.config.plate.clone(),
                self.sim_technician.is_some(),
            ));
            return;
        }
        let Some(g) = self.guided.as_mut().filter(|g| !g.finished) else {
            return;
        };
        match step {
            GuidedCommand::Start => {}
            GuidedCommand::Take => g.take(self.sim_technician.as_ref(), false),
            GuidedCommand::TakeShaken => g.take(self.sim_technician.as_ref(), true),
            GuidedCommand::Remove(i) => g.remove(Some(i)),
            GuidedCommand::Undo => g.remove(None),
            GuidedCommand::Cancel => self.guided = None,
            GuidedCommand::Finish => {
                if let Some(cal) = g.finish() {
                    let r = jobs::camera_result(&self.pipeline.cal, cal);
                    self.emit(Event::CalibrationFinished {
                        job: "camera",
                        pass: r.pass,
                        threshold: r.threshold.clone(),
                        measured: r.measured.clone(),
                        summary: r.summary.clone(),
                    });
                    self.finished = Some(("camera", r));
                }
            }
        }
    }

    /// A finished guided capture's views, written beside the calibration
    /// (`calib/views/<time>/`); a failure is an alarm and never undoes the Save.
    fn write_guided_views(&mut self, stamp: &str) {
        let Some(g) = self.guided.take().filter(|g| g.finished) else {
            return;
        };
        if let Err(e) = g.write_views(&self.calib_dir, stamp) {
            self.occur_alarm(
                super::AlarmKind::CalibrationViewsNotWritten,
                format!(
                    "the calibration was saved, but its views were not written: {e}",
                    e = crate::util::Chain(&e)
                ),
            );
        }
    }

    /// Writes the finished job's result and puts it in force, with the
    /// calibration report beside it.
    fn save_calibration(&mut self, force: bool) {
        let Some((job, r)) = self.finished.take() else {
            return;
        };
        if !r.pass && !force {
            self.emit(Event::CalibrationFailed {
                job,
                reason: format!(
                    "the result fails its threshold ({}); nothing was saved",
                    r.against_threshold()
                ),
            });
            self.finished = Some((job, r));
            return;
        }
        let path = self.calib_dir.join(r.calibration.file_name());
        let written = std::fs::create_dir_all(&self.calib_dir)
            .map_err(|e| {
                format!(
                    "cannot create {}: {e}",
                    self.calib_dir.display(),
                    e = crate::util::Chain(&e)
                )
            })
            .and_then(|()| {
                r.calibration
                    .write(&path)
                    .map_err(|e| crate::util::chain(&e))
            });
        if let Err(reason) = written {
            self.emit(Event::CalibrationFailed { job, reason });
            return;
        }
        self.write_guided_views(&crate::calibration::files::now_rfc3339());
        let cal = CalibrationSet::load(&self.calib_dir, &self.station.config);
        match Pipeline::new(&self.station.config, cal) {
            Ok(mut p) => {
                p.run_loop = self.scheme.uses_laser();
                self.pipeline = p;
                let report = self.write_calibration_report();
                self.emit(Event::CalibrationSaved {
                    job,
                    path: path.display().to_string(),
                    report,
                });
                self.announce_calibration();
            }
            Err(e) => self.emit(Event::CalibrationFailed {
                job,
                reason: format!(
                    "saved to {}, but it cannot be used: {e}",
                    path.display(),
                    e = crate::util::Chain(&e)
                ),
            }),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::calibration::jobs::{Calibration, JobResult};
    use crate::engine::pipeline::Scheme;
    use crate::engine::{AlarmKind, EngineSetup};
    use crate::station::Station;

    /// An engine on fakes saving into `dir`, with a finished range
    /// calibration waiting to be saved.
    fn engine_with_result(dir: &std::path::Path) -> (Engine, crossbeam_channel::Receiver<Event>) {
        let mut config = StationConfig::default_sim().unwrap();
        config.vision.spot_detector = crate::config::SpotChoice::Classic;
        let station = Station::of_still_fakes(config.clone(), (1280, 720), 1200.0);
        let cal = CalibrationSet::nominal(&config);
        let mut range = cal.range.clone();
        range.created = crate::calibration::files::now_rfc3339();
        let setup = EngineSetup::new(
            Pipeline::new(&config, cal).unwrap(),
            Scheme::Ylgs,
            dir.to_path_buf(),
        );
        let (tx, rx) = crossbeam_channel::unbounded();
        let mut e = Engine::new(station, setup, tx);
        e.finished = Some((
            "range",
            JobResult {
                calibration: Calibration::Range(range),
                pass: true,
                threshold: String::new(),
                measured: String::new(),
                summary: Vec::new(),
                extra: Default::default(),
            },
        ));
        (e, rx)
    }

    fn saved_report(rx: &crossbeam_channel::Receiver<Event>) -> Option<Option<String>> {
        rx.try_iter().find_map(|ev| match ev {
            Event::CalibrationSaved { report, .. } => Some(report),
            _ => None,
        })
    }

    #[test]
    fn a_save_writes_the_calibration_report_beside_the_files() {
        let dir = std::env::temp_dir().join(format!("ylgs-save-report-{}", std::process::id()));
        std::fs::remove_dir_all(&dir).ok();
        let (mut e, rx) = engine_with_result(&dir);
        e.save_calibration(false);
        let report = saved_report(&rx).flatten().expect("a report path");
        assert!(report.contains("report-"), "{report}");
        assert!(std::fs::read(&report).unwrap().starts_with(b"%PDF-"));
        assert!(dir.join("range.toml").is_file());
        std::fs::remove_dir_all(&dir).ok();
    }

    #[test]
    fn a_report_that_cannot_be_written_is_an_alarm_and_the_save_stands() {
        let dir = std::env::temp_dir().join(format!("ylgs-save-noreport-{}", std::process::id()));
        std::fs::remove_dir_all(&dir).ok();
        std::fs::create_dir_all(&dir).unwrap();
        std::fs::write(
            dir.join("galvo.toml"),
            "schema_version = 1\ncreated = \"2026",
        )
        .unwrap();
        let (mut e, rx) = engine_with_result(&dir);
        e.save_calibration(false);
        let events: Vec<Event> = rx.try_iter().collect();
        let saved = events.iter().find_map(|ev| match ev {
            Event::CalibrationSaved { report, .. } => Some(report.clone()),
            _ => None,
        });
        assert_eq!(saved, Some(None), "{events:?}");
        let alarm = events.iter().find_map(|ev| match ev {
            Event::Alarm { alarm, .. } if alarm.kind == AlarmKind::CalibrationReportNotWritten => {
                Some(alarm.message.clone())
            }
            _ => None,
        });
        let message = alarm.expect("an alarm");
        assert!(message.contains("galvo.toml"), "{message}");
        assert!(dir.join("range.toml").is_file());
        std::fs::remove_dir_all(&dir).ok();
    }
}
