//! The guided camera capture the engine runs for the wizard, beside the
//! frame loop (tracking goes on): the session (`calibration::guided`)
//! takes a view from the newest frame of a live camera, or has the
//! simulated technician hold the board at the target; its status goes
//! into every snapshot until the capture is finished or cancelled.

use std::path::{Path, PathBuf};
use std::sync::Arc;

use opencv::core::Mat;

use crate::calibration::camera::{Board, CameraCalibration, MIN_VIEWS};
use crate::calibration::guided::{GuidedError, GuidedSession, GuidedStatus, HAND_SHAKE_PX};
use crate::calibration::jobs::SimTechnician;
use crate::devices::Frame;
use crate::geometry::CameraModel;

/// What the wizard asks of a guided capture.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum GuidedCommand {
    /// Start a guided capture of the default board (13 × 7, 40 mm).
    Start,
    /// Take a view: the newest frame (a live camera), or the simulated
    /// technician's board held at the target.
    Take,
    /// The simulated technician's hand shakes while the view is taken
    /// (a motion blur of [`HAND_SHAKE_PX`]); a live camera takes its frame.
    TakeShaken,
    /// Remove the view at this place of the list, and refit.
    Remove(usize),
    /// Remove the last view taken, and refit.
    Undo,
    /// Fit the lens from the views kept: the result awaits Save or Discard.
    Finish,
    /// Drop the capture.
    Cancel,
}

impl GuidedCommand {
    /// Its name in a recording's `/commands` message.
    pub fn name(&self) -> &'static str {
        match self {
            GuidedCommand::Start => "start",
            GuidedCommand::Take => "take",
            GuidedCommand::TakeShaken => "take_shaken",
            GuidedCommand::Remove(_) => "remove",
            GuidedCommand::Undo => "undo",
            GuidedCommand::Finish => "finish",
            GuidedCommand::Cancel => "cancel",
        }
    }
}

/// A guided capture on the engine thread.
pub(super) struct GuidedCapture {
    session: GuidedSession,
    /// What the snapshots carry (renewed after each change).
    status: Arc<GuidedStatus>,
    /// The newest frame and the one before (a live camera's views and
    /// their motion check).
    newest: Option<Frame>,
    previous: Option<Frame>,
    /// Finished: its result awaits Save (which writes its views) or Discard.
    pub finished: bool,
}

fn gray_of(frame: &Frame) -> Result<Mat, opencv::Error> {
    let bgr = crate::vision::image_io::to_mat(&frame.image)?;
    let mut gray = Mat::default();
    opencv::imgproc::cvt_color_def(&bgr, &mut gray, opencv::imgproc::COLOR_BGR2GRAY)?;
    Ok(gray)
}

impl GuidedCapture {
    /// A capture planned with the lens in force.
    pub fn start(camera: CameraModel, plate: crate::config::PlateConfig, simulated: bool) -> Self {
        let session = GuidedSession::new(Board::chessboard(13, 7, 40.0), camera, plate, simulated);
        Self {
            status: Arc::new(session.status().clone()),
            session,
            newest: None,
            previous: None,
            finished: false,
        }
    }

    /// The status the snapshot shows (none once finished).
    pub fn status(&self) -> Option<Arc<GuidedStatus>> {
        (!self.finished).then(|| self.status.clone())
    }

    /// Keeps the newest frame (shared, not copied) and the one before.
    pub fn see(&mut self, frame: &Frame) {
        self.previous = self.newest.replace(frame.clone());
    }

    /// Takes a view (`shaken`: the simulated technician's hand moves).
    pub fn take(&mut self, sim: Option<&SimTechnician>, shaken: bool) {
        let outcome = match sim {
            Some(s) => self.take_simulated(s, shaken),
            None => self.take_live(),
        };
        if let Err(e) = outcome {
            self.session.refuse(crate::util::chain(&e));
        }
        self.publish();
    }

    fn take_live(&mut self) -> Result<bool, GuidedError> {
        let Some(frame) = &self.newest else {
            self.session
                .refuse("no camera frame yet: is the camera connected?".into());
            return Ok(false);
        };
        let gray = gray_of(frame)?;
        let previous = self.previous.as_ref().map(gray_of).transpose()?;
        self.session.offer(gray, previous.as_ref())
    }

    fn take_simulated(&mut self, sim: &SimTechnician, shaken: bool) -> Result<bool, GuidedError> {
        let Some(pose) = self.session.target_pose() else {
            self.session.refuse("no target to hold the board at".into());
            return Ok(false);
        };
        let shake_px = if shaken { HAND_SHAKE_PX } else { 0.0 };
        let gray = sim.board_view_at(self.session.board(), &pose, shake_px)?;
        self.session.offer(gray, None)
    }

    /// Removes a view (or the last one) and refits.
    pub fn remove(&mut self, index: Option<usize>) {
        match index {
            Some(i) => {
                if let Err(e) = self.session.remove(i) {
                    self.session.refuse(crate::util::chain(&e));
                }
            }
            None => self.session.undo(),
        }
        self.publish();
    }

    /// The calibration to put up for Save, when enough views are kept.
    pub fn finish(&mut self) -> Option<CameraCalibration> {
        let kept = self.status.views.len();
        let cal = self.session.calibration().cloned();
        match cal {
            Some(c) if kept >= MIN_VIEWS => {
                self.finished = true;
                Some(c)
            }
            _ => {
                self.session.refuse(format!(
                    "{kept} views kept: Finish needs {MIN_VIEWS} at least, over the whole picture"
                ));
                self.publish();
                None
            }
        }
    }

    /// Writes the views kept under `calib_dir/views/<stamp>/`.
    pub fn write_views(&self, calib_dir: &Path, stamp: &str) -> Result<PathBuf, GuidedError> {
        let dir = calib_dir.join("views").join(stamp.replace(':', "-"));
        self.session.write_views(&dir)?;
        Ok(dir)
    }

    fn publish(&mut self) {
        self.status = Arc::new(self.session.status().clone());
    }
}
