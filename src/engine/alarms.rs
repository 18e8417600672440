//! Alarms for the operator, the PLC and the plant: raised by a condition
//! (a device lost, the spot lost for more than a second, σ above the hole's
//! tolerance, an uncalibrated station) or by an occurrence (an ambiguous
//! hole at arc start, a second weld of a hole, a calibration report that
//! could not be written). An alarm stays listed until
//! it has both cleared and been acknowledged (ISA-18.2's states).

use std::time::SystemTime;

use serde::Serialize;

use crate::kinds::DeviceRole;

/// What an alarm is about. Equal kinds are one alarm.
#[derive(Debug, Clone, PartialEq, Eq, Hash, Serialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum AlarmKind {
    /// A device role stopped answering.
    DeviceLost {
        /// camera, galvo or rangefinder.
        device: DeviceRole,
    },
    /// The laser spot has not been found for more than a second while the
    /// loop runs.
    SpotLost,
    /// The tip's σ is above the tolerance of the hole under it.
    SigmaAboveTolerance,
    /// An arc struck where two holes were about equally near.
    AmbiguousHole,
    /// An arc struck on a hole already welded.
    SecondWeld {
        /// The hole's id.
        hole: String,
    },
    /// A calibration is on nominal values.
    Uncalibrated,
    /// The station's journal holds no verification, its last PASS is older
    /// than `[verification] interval_h`, or its last verification failed.
    Unverified,
    /// A weld ended outside the weld procedure (`calib/procedure.toml`).
    OutsideProcedure {
        /// The hole's id.
        hole: String,
    },
    /// The weld procedure (`calib/procedure.toml`) cannot be read: no weld
    /// is judged.
    ProcedureUnreadable,
    /// A calibration was saved but its report (`calib/report-….pdf`) could
    /// not be written.
    CalibrationReportNotWritten,
    /// A guided camera capture's calibration was saved but its views
    /// (`calib/views/<time>/`) could not be written.
    CalibrationViewsNotWritten,
}

/// One alarm.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Alarm {
    /// Unique within this engine run, increasing.
    pub id: u64,
    /// What it is about.
    #[serde(flatten)]
    pub kind: AlarmKind,
    /// One sentence for the operator.
    pub message: String,
    /// When it was raised (wall clock), seconds since the Unix epoch.
    pub raised_unix_s: f64,
    /// Its condition still holds.
    pub active: bool,
    /// Someone acknowledged it.
    pub acknowledged: bool,
}

/// A change in the alarm list worth an event.
#[derive(Debug, Clone, PartialEq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum AlarmChange {
    /// Newly raised.
    Raised,
    /// Its condition went away.
    Cleared,
    /// Acknowledged.
    Acknowledged,
}

fn unix_s(t: SystemTime) -> f64 {
    t.duration_since(SystemTime::UNIX_EPOCH)
        .map_or(0.0, |d| d.as_secs_f64())
}

/// The engine's alarms.
#[derive(Debug, Clone, Default)]
pub struct AlarmBoard {
    alarms: Vec<Alarm>,
    next_id: u64,
}

impl AlarmBoard {
    /// The alarms listed now, oldest first.
    pub fn alarms(&self) -> &[Alarm] {
        &self.alarms
    }

    /// True when an alarm is active or not yet acknowledged.
    pub fn any(&self) -> bool {
        !self.alarms.is_empty()
    }

    /// Holds a condition alarm on or off; returns what changed.
    pub fn hold(
        &mut self,
        kind: AlarmKind,
        active: bool,
        message: impl FnOnce() -> String,
        now: SystemTime,
    ) -> Option<(Alarm, AlarmChange)> {
        let found = self.alarms.iter().position(|a| a.kind == kind);
        match (found, active) {
            (Some(i), true) if !self.alarms[i].active => {
                // Back before it was acknowledged: the same alarm again.
                let a = &mut self.alarms[i];
                a.active = true;
                a.acknowledged = false;
                Some((a.clone(), AlarmChange::Raised))
            }
            (Some(i), false) if self.alarms[i].active => {
                let a = &mut self.alarms[i];
                a.active = false;
                let out = a.clone();
                if a.acknowledged {
                    self.alarms.remove(i);
                }
                Some((out, AlarmChange::Cleared))
            }
            (None, true) => Some((self.push(kind, message(), true, now), AlarmChange::Raised)),
            _ => None,
        }
    }

    /// Raises an occurrence: listed until acknowledged.
    pub fn occur(&mut self, kind: AlarmKind, message: String, now: SystemTime) -> Alarm {
        self.alarms.retain(|a| a.kind != kind || a.active);
        self.push(kind, message, false, now)
    }

    fn push(&mut self, kind: AlarmKind, message: String, active: bool, now: SystemTime) -> Alarm {
        self.next_id += 1;
        let a = Alarm {
            id: self.next_id,
            kind,
            message,
            raised_unix_s: unix_s(now),
            active,
            acknowledged: false,
        };
        self.alarms.push(a.clone());
        a
    }

    /// Acknowledges every alarm; those whose condition is gone leave the list.
    pub fn acknowledge_all(&mut self) -> Vec<Alarm> {
        let mut changed = Vec::new();
        for a in &mut self.alarms {
            if !a.acknowledged {
                a.acknowledged = true;
                changed.push(a.clone());
            }
        }
        self.alarms.retain(|a| a.active);
        changed
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_alarm_leaves_only_when_cleared_and_acknowledged() {
        let mut b = AlarmBoard::default();
        let now = SystemTime::UNIX_EPOCH;
        let k = AlarmKind::SpotLost;
        let (a, c) = b.hold(k.clone(), true, || "spot lost".into(), now).unwrap();
        assert_eq!((a.id, c), (1, AlarmChange::Raised));
        assert!(b.hold(k.clone(), true, || unreachable!(), now).is_none());
        assert_eq!(b.acknowledge_all().len(), 1);
        assert_eq!(b.alarms().len(), 1, "still active");
        let (_, c) = b.hold(k.clone(), false, String::new, now).unwrap();
        assert_eq!(c, AlarmChange::Cleared);
        assert!(!b.any());
        let second = b.occur(
            AlarmKind::SecondWeld { hole: "A1".into() },
            "again".into(),
            now,
        );
        assert_eq!(second.id, 2);
        assert!(b.any());
        b.acknowledge_all();
        assert!(!b.any());
    }
}
