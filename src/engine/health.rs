//! Typed device state: for each role (camera, galvo, rangefinder) one
//! state — simulated, connected, reconnecting since a time, or lost since a
//! time with the reason — kept by the engine from what each device call
//! returned, with an event at each change.

use std::time::SystemTime;

use serde::{Serialize, Serializer};

use crate::devices::DeviceError;

pub use crate::kinds::DeviceRole;

/// Serializes a wall-clock time as seconds since the Unix epoch.
fn unix_s<S: Serializer>(t: &SystemTime, s: S) -> Result<S::Ok, S::Error> {
    s.serialize_f64(
        t.duration_since(SystemTime::UNIX_EPOCH)
            .map_or(0.0, |d| d.as_secs_f64()),
    )
}

/// A device call that failed, with the role of the device.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{error}")]
pub struct RoleError {
    /// Whose call it was.
    pub role: DeviceRole,
    /// What it returned.
    pub error: DeviceError,
}

impl RoleError {
    /// Tags a galvo error.
    pub fn galvo(error: DeviceError) -> Self {
        Self {
            role: DeviceRole::Galvo,
            error,
        }
    }

    /// Tags a rangefinder error.
    pub fn rangefinder(error: DeviceError) -> Self {
        Self {
            role: DeviceRole::Rangefinder,
            error,
        }
    }
}

/// The state of one role.
#[derive(Debug, Clone, PartialEq, Serialize)]
#[serde(tag = "state", rename_all = "snake_case")]
pub enum DeviceState {
    /// The simulator drives it, and it answers.
    Simulated,
    /// A real device that answers.
    Connected,
    /// Failing since `since`; the driver is reopening it with backoff.
    Reconnecting {
        /// When it first failed (wall clock).
        #[serde(serialize_with = "unix_s")]
        since: SystemTime,
        /// The last real error.
        reason: String,
    },
    /// Failing since `since`, for `reason`.
    Lost {
        /// When it first failed (wall clock).
        #[serde(serialize_with = "unix_s")]
        since: SystemTime,
        /// The last error.
        reason: String,
    },
}

impl DeviceState {
    /// True when it answers (simulated or connected).
    pub fn is_ok(&self) -> bool {
        matches!(self, Self::Simulated | Self::Connected)
    }

    /// When it started failing, if it is.
    pub fn since(&self) -> Option<SystemTime> {
        match self {
            Self::Reconnecting { since, .. } | Self::Lost { since, .. } => Some(*since),
            _ => None,
        }
    }

    /// Why it fails, if it does.
    pub fn reason(&self) -> Option<&str> {
        match self {
            Self::Reconnecting { reason, .. } | Self::Lost { reason, .. } => Some(reason),
            _ => None,
        }
    }
}

/// One role's device and state, as the snapshot carries it.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct DeviceStatus {
    /// The role.
    pub role: DeviceRole,
    /// The device's own name ("sim camera", "/dev/ttyUSB0").
    pub name: String,
    /// Whether the simulator drives it.
    pub simulated: bool,
    /// Its state now.
    pub state: DeviceState,
}

/// A change of state worth an event.
#[derive(Debug, Clone, PartialEq)]
pub enum Transition {
    /// It stopped answering.
    Lost {
        /// The role.
        role: DeviceRole,
        /// The error.
        reason: String,
    },
    /// It answers again.
    Back {
        /// The role.
        role: DeviceRole,
    },
}

/// The engine's record of every role.
#[derive(Debug, Clone)]
pub struct DeviceBoard {
    devices: Vec<DeviceStatus>,
}

impl DeviceBoard {
    /// Every role answering, by its name and whether it is simulated.
    pub fn new(roles: [(DeviceRole, String, bool); 3]) -> Self {
        Self {
            devices: roles
                .into_iter()
                .map(|(role, name, simulated)| DeviceStatus {
                    role,
                    name,
                    simulated,
                    state: if simulated {
                        DeviceState::Simulated
                    } else {
                        DeviceState::Connected
                    },
                })
                .collect(),
        }
    }

    /// The roles' states, in display order.
    pub fn statuses(&self) -> &[DeviceStatus] {
        &self.devices
    }

    /// The state of one role.
    pub fn state(&self, role: DeviceRole) -> Option<&DeviceState> {
        self.devices
            .iter()
            .find(|d| d.role == role)
            .map(|d| &d.state)
    }

    /// Records a call's outcome; returns the change, if any.
    pub fn observe(
        &mut self,
        role: DeviceRole,
        outcome: Result<(), &DeviceError>,
        now: SystemTime,
    ) -> Option<Transition> {
        let d = self.devices.iter_mut().find(|d| d.role == role)?;
        match outcome {
            Ok(()) => {
                if d.state.is_ok() {
                    return None;
                }
                d.state = if d.simulated {
                    DeviceState::Simulated
                } else {
                    DeviceState::Connected
                };
                Some(Transition::Back { role })
            }
            Err(e) => {
                let was_ok = d.state.is_ok();
                let since = d.state.since().unwrap_or(now);
                let previous = d.state.reason().map(str::to_owned);
                d.state = match (e, previous) {
                    // The driver only says it is retrying: keep the cause.
                    (DeviceError::Disconnected { .. }, Some(reason)) => {
                        DeviceState::Reconnecting { since, reason }
                    }
                    (DeviceError::Disconnected { .. }, None) => DeviceState::Reconnecting {
                        since,
                        reason: crate::util::chain(&e),
                    },
                    _ => DeviceState::Lost {
                        since,
                        reason: crate::util::chain(&e),
                    },
                };
                was_ok.then(|| Transition::Lost {
                    role,
                    reason: crate::util::chain(&e),
                })
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::time::Duration;

    fn board() -> DeviceBoard {
        DeviceBoard::new([
            (DeviceRole::Camera, "cam".into(), false),
            (DeviceRole::Galvo, "sim galvo".into(), true),
            (DeviceRole::Rangefinder, "rf".into(), false),
        ])
    }

    #[test]
    fn a_failure_is_one_lost_event_and_keeps_its_first_time() {
        let mut b = board();
        let t0 = SystemTime::UNIX_EPOCH + Duration::from_secs(100);
        let e = DeviceError::Failed {
            device: "cam".into(),
            message: "cannot open".into(),
        };
        assert_eq!(
            b.observe(DeviceRole::Camera, Err(&e), t0),
            Some(Transition::Lost {
                role: DeviceRole::Camera,
                reason: "cam: cannot open".into()
            })
        );
        let retry = DeviceError::Disconnected {
            device: "cam".into(),
        };
        let t1 = t0 + Duration::from_secs(1);
        assert_eq!(b.observe(DeviceRole::Camera, Err(&retry), t1), None);
        assert_eq!(
            b.state(DeviceRole::Camera),
            Some(&DeviceState::Reconnecting {
                since: t0,
                reason: "cam: cannot open".into()
            })
        );
        assert_eq!(
            b.observe(DeviceRole::Camera, Ok(()), t1),
            Some(Transition::Back {
                role: DeviceRole::Camera
            })
        );
        assert_eq!(b.state(DeviceRole::Camera), Some(&DeviceState::Connected));
        assert_eq!(b.state(DeviceRole::Galvo), Some(&DeviceState::Simulated));
    }
}
