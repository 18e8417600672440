//! What the plant sees of a station: [`StationStatus`] built from an engine
//! snapshot (the MQTT status message, JSON) and the Modbus input register
//! image derived from it. Pure functions, tested without a network.

use serde::{Deserialize, Serialize};

use crate::engine::pipeline::Scheme;
use crate::engine::{DeviceRole, Snapshot};

/// Input registers served (addresses 0 to `INPUT_REGISTERS - 1`).
pub const INPUT_REGISTERS: u16 = 18;
/// The first holding register.
pub const HOLDING_FIRST: u16 = 100;
/// Holding registers served (addresses 100–103).
pub const HOLDING_REGISTERS: u16 = 4;
/// σ register value when the tip is unknown or σ ≥ 655.35 mm.
pub const SIGMA_UNKNOWN: u16 = u16::MAX;
/// Work-angle register value (15, 16) when the attitude is unknown.
pub const ANGLE_UNKNOWN: u16 = u16::MAX;

/// Status bits of input register 1.
pub mod bits {
    /// The engine publishes snapshots (its heartbeat moved within a second).
    pub const ENGINE_RUNNING: u16 = 1 << 0;
    /// The camera answers.
    pub const CAMERA_OK: u16 = 1 << 1;
    /// The galvo answers.
    pub const GALVO_OK: u16 = 1 << 2;
    /// The rangefinder answers.
    pub const RANGEFINDER_OK: u16 = 1 << 3;
    /// Every calibration is in force from its own file.
    pub const CALIBRATED: u16 = 1 << 4;
    /// The laser loop is locked on its target.
    pub const LASER_LOCKED: u16 = 1 << 5;
    /// The arc burns.
    pub const ARC_ON: u16 = 1 << 6;
    /// An alarm is listed: its condition holds or it awaits acknowledgement.
    pub const ALARM_ACTIVE: u16 = 1 << 7;
    /// Registers 8–14 hold a tip estimate.
    pub const TIP_VALID: u16 = 1 << 8;
    /// The last weld was outside the weld procedure (register 17 is 2).
    pub const LAST_WELD_OUTSIDE_PROCEDURE: u16 = 1 << 9;
}

/// Register 17: the last weld's verdict against the weld procedure.
pub mod verdict {
    /// No weld yet, or none judged (no procedure, no attitude measured).
    pub const NOT_JUDGED: u16 = 0;
    /// Within the procedure.
    pub const WITHIN: u16 = 1;
    /// Outside the procedure.
    pub const OUTSIDE: u16 = 2;
}

/// The Modbus code of a scheme (holding register 100).
pub fn scheme_code(s: Scheme) -> u16 {
    match s {
        Scheme::Color => 0,
        Scheme::Aruco => 1,
        Scheme::Ylgs => 2,
        Scheme::Fused => 3,
        Scheme::YlgsPaperFormula => 4,
    }
}

/// The scheme of a Modbus code, if it names one.
pub fn scheme_from_code(code: u16) -> Option<Scheme> {
    Scheme::ALL.into_iter().find(|s| scheme_code(*s) == code)
}

/// A hole of the layout: its index and id.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct HoleRef {
    /// Index in the layout (0-based).
    pub index: usize,
    /// The hole's id.
    pub id: String,
}

/// One listed alarm, as the plant sees it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct AlarmLine {
    /// Unique within the station's engine run.
    pub id: u64,
    /// What it is about (`device_lost`, `spot_lost`, …).
    pub kind: String,
    /// One sentence.
    pub message: String,
    /// Its condition holds.
    pub active: bool,
    /// It was acknowledged.
    pub acknowledged: bool,
    /// When it was raised, seconds since the Unix epoch.
    pub raised_unix_s: f64,
}

impl AlarmLine {
    /// The plant's view of an engine alarm.
    pub fn from_alarm(a: &crate::engine::Alarm) -> Self {
        let kind = serde_json::to_value(&a.kind)
            .ok()
            .and_then(|v| v.get("kind").and_then(|k| k.as_str()).map(str::to_owned))
            .unwrap_or_default();
        Self {
            id: a.id,
            kind,
            message: a.message.clone(),
            active: a.active,
            acknowledged: a.acknowledged,
            raised_unix_s: a.raised_unix_s,
        }
    }
}

/// A station's state as published on `PREFIX/status` (retained).
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(default)]
pub struct StationStatus {
    /// The station's level of the topic (`s1` of `ylgs/s1`).
    pub station: String,
    /// The station file's name.
    pub name: String,
    /// `running`, `stalled` (no snapshot for a second), `starting` or
    /// `offline` (the last will, or a clean stop).
    pub state: String,
    /// When this status was made, seconds since the Unix epoch.
    pub time_unix_s: f64,
    /// The engine's snapshot count (input register 0 is its low 16 bits).
    pub heartbeat: u64,
    /// Input register 1.
    pub status_bits: u16,
    /// The scheme in force; none before the first snapshot (written `""`,
    /// as every version has written it, and read back from `""`).
    #[serde(with = "scheme_or_empty")]
    pub scheme: Option<Scheme>,
    /// The job number (holding registers 102–103).
    pub job: u32,
    /// Welds recorded on this layout (journal included).
    pub welds: u64,
    /// Holes in the layout.
    pub holes: u64,
    /// The hole welded last.
    pub last_welded: Option<HoleRef>,
    /// The hole under the tip now.
    pub hole_under_tip: Option<HoleRef>,
    /// The tip in the plate frame, mm.
    pub tip_in_plate_mm: Option<[f64; 3]>,
    /// The tip's 1σ radius, mm.
    pub sigma_mm: Option<f64>,
    /// The torch's work angle now (nozzle axis against the plate normal),
    /// degrees.
    pub work_angle_deg: Option<f64>,
    /// Its 1σ, degrees.
    pub work_angle_sigma_deg: Option<f64>,
    /// Whether the last weld was within the weld procedure (none: no weld
    /// judged yet).
    pub last_weld_within_procedure: Option<bool>,
    /// The alarms listed now.
    pub alarms: Vec<AlarmLine>,
    /// Journal records not yet acknowledged by the broker.
    pub outbox: usize,
}

/// The status bits of a snapshot (`running`: its heartbeat moves).
pub fn status_bits(s: &Snapshot, running: bool) -> u16 {
    let ok = |r: DeviceRole| s.device(r).is_some_and(|d| d.state.is_ok());
    let mut b = 0;
    for (on, bit) in [
        (running, bits::ENGINE_RUNNING),
        (ok(DeviceRole::Camera), bits::CAMERA_OK),
        (ok(DeviceRole::Galvo), bits::GALVO_OK),
        (ok(DeviceRole::Rangefinder), bits::RANGEFINDER_OK),
        (!s.facts.calibration.is_uncalibrated(), bits::CALIBRATED),
        (s.tracking.loop_state.locked, bits::LASER_LOCKED),
        (s.tracking.arc_on, bits::ARC_ON),
        (!s.alarms.is_empty(), bits::ALARM_ACTIVE),
        (s.tip_in_plate().is_some(), bits::TIP_VALID),
        (
            s.work.last_weld_within_procedure == Some(false),
            bits::LAST_WELD_OUTSIDE_PROCEDURE,
        ),
    ] {
        if on {
            b |= bit;
        }
    }
    b
}

/// A status's scheme on the wire: its name, or `""` when there is none yet.
mod scheme_or_empty {
    use serde::{Deserialize, Deserializer, Serializer};

    use crate::kinds::Scheme;

    pub fn serialize<S: Serializer>(scheme: &Option<Scheme>, s: S) -> Result<S::Ok, S::Error> {
        s.serialize_str(scheme.map_or("", Scheme::name))
    }

    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<Option<Scheme>, D::Error> {
        let name = String::deserialize(d)?;
        if name.is_empty() {
            return Ok(None);
        }
        Scheme::parse(&name)
            .map(Some)
            .ok_or_else(|| serde::de::Error::custom(format!("unknown scheme {name:?}")))
    }
}

impl StationStatus {
    /// The status of a snapshot. `running`: its heartbeat moved within
    /// the last second; `station`: the topic level; `job`: the job number.
    pub fn from_snapshot(s: &Snapshot, running: bool, station: &str, job: u32) -> Self {
        let layout = s.work.holes.as_ref().map(|h| h.layout.clone());
        let hole = |i: usize| {
            layout
                .as_ref()
                .and_then(|l| l.holes.get(i))
                .map(|h| HoleRef {
                    index: i,
                    id: h.id.clone(),
                })
        };
        Self {
            station: station.to_owned(),
            name: s.facts.station_name.clone(),
            state: if running { "running" } else { "stalled" }.into(),
            time_unix_s: unix_now_s(),
            heartbeat: s.seq,
            status_bits: status_bits(s, running),
            scheme: Some(s.facts.scheme),
            job,
            welds: s.work.welds as u64,
            holes: s.total_holes() as u64,
            last_welded: s
                .work
                .holes
                .as_ref()
                .and_then(|h| h.last_welded)
                .and_then(hole),
            hole_under_tip: s.candidate.as_ref().map(|c| HoleRef {
                index: c.index,
                id: c.id.clone(),
            }),
            tip_in_plate_mm: s.tip_in_plate().map(|p| [p.x, p.y, p.z]),
            sigma_mm: s.sigma_mm(),
            work_angle_deg: s.attitude().map(|a| a.work_angle_deg.value),
            work_angle_sigma_deg: s.attitude().map(|a| a.work_angle_deg.sigma),
            last_weld_within_procedure: s.work.last_weld_within_procedure,
            alarms: s.alarms.iter().map(AlarmLine::from_alarm).collect(),
            outbox: 0,
        }
    }

    /// A station that has not published a snapshot yet.
    pub fn starting(station: &str) -> Self {
        Self {
            station: station.to_owned(),
            state: "starting".into(),
            time_unix_s: unix_now_s(),
            ..Self::default()
        }
    }

    /// This status as a clean stop publishes it: `offline`, now.
    pub fn offline(&self) -> Self {
        Self {
            state: "offline".into(),
            time_unix_s: unix_now_s(),
            status_bits: self.status_bits & !bits::ENGINE_RUNNING,
            ..self.clone()
        }
    }

    /// What a change is judged on: all but the time, the heartbeat, the
    /// tip and σ (which move every frame).
    pub fn change_key(&self) -> Self {
        Self {
            time_unix_s: 0.0,
            heartbeat: 0,
            tip_in_plate_mm: None,
            sigma_mm: None,
            work_angle_deg: None,
            work_angle_sigma_deg: None,
            ..self.clone()
        }
    }

    /// The input registers 0–17 (see `docs/protocols/modbus.md`).
    pub fn input_registers(&self) -> [u16; INPUT_REGISTERS as usize] {
        let mut r = [0u16; INPUT_REGISTERS as usize];
        r[0] = (self.heartbeat & 0xFFFF) as u16;
        r[1] = self.status_bits;
        put_u32(&mut r[2..4], saturate_u32(self.welds));
        let plus_one = |h: &Option<HoleRef>| h.as_ref().map_or(0, |h| h.index as u64 + 1);
        put_u32(&mut r[4..6], saturate_u32(plus_one(&self.last_welded)));
        put_u32(&mut r[6..8], saturate_u32(plus_one(&self.hole_under_tip)));
        if let Some(p) = self.tip_in_plate_mm {
            for (k, v) in p.iter().enumerate() {
                put_u32(&mut r[8 + 2 * k..10 + 2 * k], hundredths_i32(*v) as u32);
            }
        }
        r[14] = hundredths_u16(self.sigma_mm, SIGMA_UNKNOWN);
        r[15] = hundredths_u16(self.work_angle_deg, ANGLE_UNKNOWN);
        r[16] = hundredths_u16(self.work_angle_sigma_deg, ANGLE_UNKNOWN);
        r[17] = match self.last_weld_within_procedure {
            None => verdict::NOT_JUDGED,
            Some(true) => verdict::WITHIN,
            Some(false) => verdict::OUTSIDE,
        };
        r
    }
}

/// A non-negative value in hundredths, `unknown` when absent, not a number
/// or at or beyond `unknown`.
fn hundredths_u16(v: Option<f64>, unknown: u16) -> u16 {
    v.map_or(unknown, |v| {
        let h = (v * 100.0).round();
        if h.is_nan() || h >= f64::from(unknown) {
            unknown
        } else {
            h.max(0.0) as u16
        }
    })
}

/// The last will on `PREFIX/status`: `{"station":…,"state":"offline"}`
/// (a consumer keeps the station's last status and marks it offline).
pub fn offline_will(station: &str) -> Vec<u8> {
    serde_json::to_vec(&serde_json::json!({"station": station, "state": "offline"}))
        .unwrap_or_default()
}

/// Seconds since the Unix epoch now.
pub fn unix_now_s() -> f64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0.0, |d| d.as_secs_f64())
}

/// Writes a 32-bit value high word first.
pub fn put_u32(words: &mut [u16], v: u32) {
    words[0] = (v >> 16) as u16;
    words[1] = (v & 0xFFFF) as u16;
}

/// Reads a 32-bit value high word first.
pub fn get_u32(words: &[u16]) -> u32 {
    (u32::from(words[0]) << 16) | u32::from(words[1])
}

fn saturate_u32(v: u64) -> u32 {
    u32::try_from(v).unwrap_or(u32::MAX)
}

/// mm → i32 in 0.01 mm, saturating (NaN → 0).
fn hundredths_i32(mm: f64) -> i32 {
    let v = (mm * 100.0).round();
    if v.is_nan() {
        0
    } else {
        v.clamp(f64::from(i32::MIN), f64::from(i32::MAX)) as i32
    }
}

/// A snapshot of a running simulated station (all devices ok, the loop
/// locked, a tip over hole index 3, one weld on hole index 0, 70 001 welds
/// counted) on a two-ring layout, for the plant's tests.
#[cfg(test)]
pub(crate) fn fixture_snapshot() -> Snapshot {
    use std::sync::Arc;
    use std::time::Duration;

    use nalgebra::{Matrix3, Point3};

    use crate::engine::pipeline::Estimate;
    use crate::engine::ylgs::LoopState;
    use crate::engine::{
        CameraView, DeviceState, DeviceStatus, HoleMapState, HoleUnderTip, StationFacts, TipView,
        Tracking, WorkProgress,
    };
    use crate::geometry::attitude::{Attitude, WithSigma};
    use crate::layout::generate;

    let layout = Arc::new(generate::circular_rings(2, 45.0, 19.0));
    let devices = DeviceRole::ALL
        .into_iter()
        .map(|role| DeviceStatus {
            role,
            name: role.name().into(),
            simulated: true,
            state: DeviceState::Simulated,
        })
        .collect();
    let estimate = Estimate {
        scheme: Scheme::Ylgs,
        tip_in_cam: Point3::new(1.0, 2.0, 1200.0),
        covariance: Matrix3::from_diagonal_element(0.25 / 3.0),
        axis_in_cam: nalgebra::Vector3::new(0.0, 0.57, 0.82).normalize(),
        axis_covariance: Matrix3::from_diagonal_element(1e-4),
        at: Duration::from_secs(3),
    };
    let attitude = Attitude {
        work_angle_deg: WithSigma {
            value: 36.4,
            sigma: 0.25,
        },
        lean_azimuth_deg: None,
        standoff_mm: WithSigma {
            value: 20.004,
            sigma: 0.3,
        },
    };
    Snapshot {
        seq: 70_000,
        clock: Duration::from_secs(3),
        facts: Arc::new(StationFacts {
            station_name: "sim".into(),
            spot_detector: "classic".into(),
            scheme: Scheme::Ylgs,
            devices,
            calibration: Default::default(),
            procedure: None,
            verification: Default::default(),
        }),
        alarms: Arc::new([]),
        camera: CameraView {
            fresh: true,
            fps: 30.0,
            ..Default::default()
        },
        readings: Default::default(),
        timing: crate::engine::FrameTiming {
            frame_ms: 10.0,
            stages: Vec::new(),
        },
        notes: Vec::new(),
        tracking: Tracking {
            tip: Some(TipView {
                estimate,
                in_plate: Point3::new(-12.346, 45.0, 20.004),
                attitude,
                pixel: None,
                nozzle_pixel: None,
            }),
            loop_state: LoopState {
                locked: true,
                ..Default::default()
            },
            ..Default::default()
        },
        candidate: Some(HoleUnderTip {
            index: 3,
            id: layout.holes[3].id.clone(),
            distance_mm: 0.4,
        }),
        work: WorkProgress {
            welds: 70_001,
            last_welded: Some(layout.holes[0].id.clone()),
            last_weld_within_procedure: Some(false),
            holes: Some(HoleMapState {
                welded: Arc::new(vec![false; layout.holes.len()]),
                layout,
                next: Some(1),
                last_welded: Some(0),
            }),
        },
        session: Default::default(),
    }
}

#[cfg(test)]
mod tests {
    use std::sync::Arc;

    use nalgebra::Point3;

    use super::*;
    use crate::engine::DeviceState;

    #[test]
    fn registers_follow_the_documented_map() {
        let s = fixture_snapshot();
        let st = StationStatus::from_snapshot(&s, true, "s1", 7);
        let r = st.input_registers();
        assert_eq!(r[0], (70_000u64 & 0xFFFF) as u16);
        let want = bits::ENGINE_RUNNING
            | bits::CAMERA_OK
            | bits::GALVO_OK
            | bits::RANGEFINDER_OK
            | bits::CALIBRATED
            | bits::LASER_LOCKED
            | bits::TIP_VALID
            | bits::LAST_WELD_OUTSIDE_PROCEDURE;
        assert_eq!(r[1], want, "{:#b}", r[1]);
        assert_eq!(
            (r[2], r[3]),
            (1, 4465),
            "70 001 = 0x0001_1171, high word first"
        );
        assert_eq!(get_u32(&r[4..6]), 1, "hole index 0 + 1");
        assert_eq!(get_u32(&r[6..8]), 4, "hole index 3 + 1");
        assert_eq!(get_u32(&r[8..10]) as i32, -1235);
        assert_eq!(get_u32(&r[10..12]) as i32, 4500);
        assert_eq!(get_u32(&r[12..14]) as i32, 2000);
        assert_eq!(r[14], 50, "σ 0.5 mm");
        assert_eq!((r[15], r[16]), (3640, 25), "work angle 36.4° ± 0.25°");
        assert_eq!(r[17], verdict::OUTSIDE);
        assert_eq!(st.job, 7);
    }

    #[test]
    fn missing_values_read_as_documented() {
        let mut s = fixture_snapshot();
        s.tracking.tip = None;
        s.candidate = None;
        s.work.holes = None;
        s.work.last_weld_within_procedure = None;
        s.tracking.arc_on = true;
        s.alarms = Arc::new([crate::engine::Alarm {
            id: 1,
            kind: crate::engine::AlarmKind::SpotLost,
            message: "laser spot not found".into(),
            raised_unix_s: 1.0,
            active: true,
            acknowledged: false,
        }]);
        Arc::make_mut(&mut s.facts).devices[1].state = DeviceState::Lost {
            since: std::time::SystemTime::now(),
            reason: "gone".into(),
        };
        let st = StationStatus::from_snapshot(&s, false, "s1", 0);
        let r = st.input_registers();
        assert_eq!(
            r[1],
            bits::CAMERA_OK
                | bits::RANGEFINDER_OK
                | bits::CALIBRATED
                | bits::LASER_LOCKED
                | bits::ARC_ON
                | bits::ALARM_ACTIVE
        );
        assert_eq!(&r[4..14], &[0; 10]);
        assert_eq!(r[14], SIGMA_UNKNOWN);
        assert_eq!((r[15], r[16]), (ANGLE_UNKNOWN, ANGLE_UNKNOWN));
        assert_eq!(r[17], verdict::NOT_JUDGED);
        assert_eq!(st.state, "stalled");
        assert_eq!(st.alarms[0].kind, "spot_lost");
    }

    #[test]
    fn values_saturate() {
        let mut st = StationStatus {
            tip_in_plate_mm: Some([1e12, -1e12, f64::NAN]),
            sigma_mm: Some(1e9),
            welds: u64::MAX,
            ..StationStatus::default()
        };
        let r = st.input_registers();
        assert_eq!(get_u32(&r[2..4]), u32::MAX);
        assert_eq!(get_u32(&r[8..10]) as i32, i32::MAX);
        assert_eq!(get_u32(&r[10..12]) as i32, i32::MIN);
        assert_eq!(get_u32(&r[12..14]), 0);
        assert_eq!(r[14], SIGMA_UNKNOWN);
        st.sigma_mm = Some(-0.0);
        assert_eq!(st.input_registers()[14], 0);
    }

    #[test]
    fn a_status_without_a_scheme_yet_reads_and_writes_as_before() {
        // As a station that has not published a snapshot writes it (every
        // version before the scheme was typed wrote `""`).
        let v = serde_json::json!({"station": "s1", "state": "starting", "scheme": ""});
        let st: StationStatus = serde_json::from_value(v).unwrap();
        assert_eq!(st.scheme, None);
        assert_eq!(serde_json::to_value(&st).unwrap()["scheme"], "");
        let mut running = st.clone();
        running.scheme = Some(Scheme::YlgsPaperFormula);
        let text = serde_json::to_string(&running).unwrap();
        assert!(text.contains(r#""scheme":"ylgs_paper_formula""#), "{text}");
        let back: StationStatus = serde_json::from_str(&text).unwrap();
        assert_eq!(back.scheme, Some(Scheme::YlgsPaperFormula));
        let bad = serde_json::json!({"station": "s1", "scheme": "laser"});
        let err = serde_json::from_value::<StationStatus>(bad).unwrap_err();
        assert!(
            err.to_string().contains("unknown scheme \"laser\""),
            "{err}"
        );
    }

    #[test]
    fn schemes_have_stable_codes() {
        assert_eq!(scheme_code(Scheme::Color), 0);
        assert_eq!(scheme_code(Scheme::Aruco), 1);
        assert_eq!(scheme_code(Scheme::Ylgs), 2);
        assert_eq!(scheme_code(Scheme::Fused), 3);
        for s in Scheme::ALL {
            assert_eq!(scheme_from_code(scheme_code(s)), Some(s));
        }
        assert_eq!(scheme_from_code(5), None);
    }

    #[test]
    fn the_change_key_ignores_what_moves_every_frame() {
        let s = fixture_snapshot();
        let a = StationStatus::from_snapshot(&s, true, "s1", 0);
        let mut s2 = s.clone();
        s2.seq += 1;
        if let Some(t) = &mut s2.tracking.tip {
            t.in_plate = Point3::new(0.0, 0.0, 0.0);
        }
        let b = StationStatus::from_snapshot(&s2, true, "s1", 0);
        assert_eq!(a.change_key(), b.change_key());
        s2.tracking.arc_on = true;
        let c = StationStatus::from_snapshot(&s2, true, "s1", 0);
        assert_ne!(a.change_key(), c.change_key());
        let back: StationStatus =
            serde_json::from_str(&serde_json::to_string(&a).unwrap()).unwrap();
        assert_eq!(back.change_key(), a.change_key(), "JSON round trip");
        let will: StationStatus = serde_json::from_slice(&offline_will("s1")).unwrap();
        assert_eq!(
            (will.station.as_str(), will.state.as_str()),
            ("s1", "offline")
        );
        let off = a.offline();
        assert_eq!((off.state.as_str(), off.welds), ("offline", a.welds));
        assert_eq!(off.status_bits & bits::ENGINE_RUNNING, 0);
    }
}
