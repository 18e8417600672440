//! Weld attribution around arc start: the most precise estimate of a
//! window that opens before the arc and closes shortly after it (a laser
//! fix made as the torch comes to rest, in the first moments of the arc,
//! names the weld), the hole under it, the journal record, and the alarms
//! of an ambiguous hole or a second weld.

use std::collections::VecDeque;
use std::time::Duration;

use super::Event;
use super::alarms::AlarmKind;
use super::arc::ArcEdge;
use super::book::{HoleBook, HoleUnderTip, NoHole};
use super::pipeline::Estimate;
use crate::calibration::set::CalibrationSet;
use crate::layout::journal::{ClipRef, Journal, RecordContext, WeldFacts, WeldRecord};
use crate::record::clips::ClipError;

/// Older than this before the arc, the estimate may be of the previous hole.
const OLDEST: Duration = Duration::from_millis(900);
/// The window closes this long after the arc start: the weld is named then
/// (or when the arc stops, or the station stops, if sooner).
pub(super) const AFTER_ARC: Duration = Duration::from_millis(1000);

/// Chi-square of 3 degrees of freedom at 99 %: two estimates of one tip
/// differ by less than this (Mahalanobis², under their summed covariance).
const AGREE_CHI2: f64 = 11.34;

/// Of `window` (oldest first), the estimate with the smallest covariance
/// that agrees with the newest one: a YLGS fix a few frames old beats
/// this frame's ArUco estimate while the torch has not moved, and loses to
/// it once the torch has (the two no longer agree).
pub(super) fn most_precise_agreeing(window: &[Estimate]) -> Option<Estimate> {
    let newest = window.last()?;
    window
        .iter()
        .filter(|e| {
            let d = e.tip_in_cam - newest.tip_in_cam;
            crate::geometry::metrics::nees(&d, &(e.covariance + newest.covariance))
                .is_some_and(|v| v <= AGREE_CHI2)
        })
        .min_by(|a, b| a.covariance.trace().total_cmp(&b.covariance.trace()))
        .copied()
        .or(Some(*newest))
}

/// The hole under a tip (camera frame) through the plate calibration.
pub(super) fn hole_at(
    tip: &Estimate,
    holes: Option<&HoleBook>,
    cal: &CalibrationSet,
) -> Result<HoleUnderTip, NoHole> {
    let book = holes.ok_or(NoHole::NoLayout)?;
    let p = cal.cam_from_plate.inverse_transform_point(&tip.tip_in_cam);
    book.hole_at(p.x, p.y)
}

/// The estimate a weld starting at `at` is attributed from: the most
/// precise of the window around the arc start that still agrees with the
/// newest (see [`most_precise_agreeing`]).
fn estimate_around(history: &VecDeque<Estimate>, at: Duration) -> Option<Estimate> {
    let oldest = at.saturating_sub(OLDEST);
    let window: Vec<Estimate> = history
        .iter()
        .filter(|e| e.at >= oldest && e.at <= at + AFTER_ARC)
        .copied()
        .collect();
    most_precise_agreeing(&window)
}

/// What an arc edge asks of the engine.
#[derive(Debug, Clone, PartialEq)]
pub(super) enum ArcStep {
    /// Say so (the arc started or stopped).
    Emit(Event),
    /// Name the weld struck at this time.
    Name(Duration),
}

/// The arc start whose weld waits for its window to close.
#[derive(Debug, Default)]
pub(super) struct WeldWindow {
    pending_arc: Option<Duration>,
}

impl WeldWindow {
    /// An arc edge found on a frame captured at `frame_at`: a strike opens
    /// the weld's window; the window closes (the weld is named) once the
    /// frames have passed it, or at once when the arc stops first.
    pub(super) fn on_arc_edge(
        &mut self,
        edge: ArcEdge,
        frame_at: Option<Duration>,
    ) -> Vec<ArcStep> {
        let mut steps = Vec::new();
        match edge {
            ArcEdge::Started(at) => {
                steps.extend(self.pending_arc.take().map(ArcStep::Name));
                steps.push(ArcStep::Emit(Event::ArcStart {
                    at_s: at.as_secs_f64(),
                }));
                self.pending_arc = Some(at);
            }
            ArcEdge::Stopped(at) => {
                steps.extend(self.pending_arc.take().map(ArcStep::Name));
                steps.push(ArcStep::Emit(Event::ArcStop {
                    at_s: at.as_secs_f64(),
                }));
            }
            ArcEdge::None => {}
        }
        if let (Some(open), Some(now)) = (self.pending_arc, frame_at)
            && now >= open + AFTER_ARC
        {
            self.pending_arc = None;
            steps.push(ArcStep::Name(open));
        }
        steps
    }

    /// The station stops: the arc start still waiting, if one.
    pub(super) fn take_pending(&mut self) -> Option<Duration> {
        self.pending_arc.take()
    }
}

/// What naming a weld reads of the engine.
pub(super) struct WeldContext<'a> {
    /// The recent estimates, oldest first.
    pub history: &'a VecDeque<Estimate>,
    /// The layout's holes, if a layout is loaded.
    pub holes: Option<&'a HoleBook>,
    /// The calibrations in force.
    pub cal: &'a CalibrationSet,
    /// The journal's context, when a journal is kept.
    pub journal: Option<&'a RecordContext>,
    /// The station's name.
    pub station: &'a str,
    /// The station runs on nominal or fallback calibrations.
    pub unverified: bool,
}

/// A weld that could not be named: its event, and the alarm it raises.
pub(super) struct Unnamed {
    /// The `weld_unattributed` event.
    pub event: Event,
    /// An ambiguous hole's alarm.
    pub alarm: Option<(AlarmKind, String)>,
}

/// Names the weld struck at `at` from its window's estimate.
pub(super) fn name_weld(at: Duration, ctx: &WeldContext<'_>) -> Result<NamedWeld, Box<Unnamed>> {
    let at_s = at.as_secs_f64();
    let Some(est) = estimate_around(ctx.history, at) else {
        return Err(Box::new(Unnamed {
            event: Event::WeldUnattributed {
                at_s,
                reason: "no tip estimate around the arc start".into(),
            },
            alarm: None,
        }));
    };
    let hole = hole_at(&est, ctx.holes, ctx.cal).map_err(|e| {
        Box::new(Unnamed {
            alarm: matches!(e, NoHole::Ambiguous { .. }).then(|| {
                (
                    AlarmKind::AmbiguousHole,
                    format!(
                        "arc at {at_s:.1} s: {e}; not attributed",
                        e = crate::util::Chain(&e)
                    ),
                )
            }),
            event: Event::WeldUnattributed {
                at_s,
                reason: crate::util::chain(&e),
            },
        })
    })?;
    let sigma = crate::geometry::metrics::sigma_radius(&est.covariance);
    let offset_s = est.at.as_secs_f64() - at_s;
    let named_by = format!(
        "{} estimate {:.2} s {} the arc start",
        est.scheme.name(),
        offset_s.abs(),
        if offset_s > 0.0 { "after" } else { "before" }
    );
    let record = ctx.journal.map(|context| {
        let t = est.tip_in_cam;
        let p = ctx.cal.cam_from_plate.inverse_transform_point(&t);
        let mut record = context.weld_record(WeldFacts {
            hole_id: hole.id.clone(),
            station_time: at,
            layout: ctx.holes.map(|b| b.layout.identity()),
            station: ctx.station.to_owned(),
            calibrations: ctx.cal.journal_hashes(),
            tip_in_plate_mm: [p.x, p.y, p.z],
            tip_in_cam_mm: [t.x, t.y, t.z],
            distance_mm: hole.distance_mm,
            sigma_mm: sigma,
            scheme: est.scheme,
            unverified: ctx.unverified,
        });
        record.note = Some(format!("named by the {named_by}"));
        record
    });
    let event = Event::WeldRecorded {
        at_s,
        hole: hole.id.clone(),
        hole_index: hole.index,
        tip_mm: [est.tip_in_cam.x, est.tip_in_cam.y, est.tip_in_cam.z],
        sigma_mm: sigma,
        scheme: est.scheme,
        distance_mm: hole.distance_mm,
        unverified: ctx.unverified,
        estimate_at_s: est.at.as_secs_f64(),
        named_by,
        clip: None,
        quality: Default::default(),
    };
    Ok(NamedWeld {
        at,
        hole,
        record,
        event,
    })
}

/// A named weld as recorded: its event, and the alarm of a second weld.
pub(super) struct Recorded {
    /// The `weld_recorded` event (with its clip's file, if one).
    pub event: Event,
    /// The hole was welded before.
    pub alarm: Option<(AlarmKind, String)>,
    /// The hole welded.
    pub hole: HoleUnderTip,
}

/// Journals a named weld (with its clip, if one was written) and marks its
/// hole; `Err` is the `weld_unattributed` event of a journal that refused
/// the record.
pub(super) fn record_weld(
    mut weld: NamedWeld,
    clip: Option<Result<ClipRef, ClipError>>,
    journal: Option<&mut Journal>,
    holes: Option<&mut HoleBook>,
) -> Result<Recorded, Box<Event>> {
    let at_s = weld.at.as_secs_f64();
    let clip_file = match &clip {
        Some(Ok(c)) => Some(c.file.clone()),
        _ => None,
    };
    if let Some(mut record) = weld.record.take()
        && let Some(j) = journal
    {
        match clip {
            Some(Ok(c)) => record.clip = Some(c),
            Some(Err(why)) => {
                let note = record.note.take().unwrap_or_default();
                record.note = Some(format!(
                    "{note}; no clip: {why}",
                    why = crate::util::Chain(&why)
                ));
            }
            None => {}
        }
        if let Err(e) = j.append(record) {
            tracing::error!("{e}", e = crate::util::Chain(&e));
            return Err(Box::new(Event::WeldUnattributed {
                at_s,
                reason: crate::util::chain(&e),
            }));
        }
    }
    let hole = weld.hole;
    let mut alarm = None;
    if let Some(book) = holes {
        if book.is_welded(hole.index) {
            alarm = Some((
                AlarmKind::SecondWeld {
                    hole: hole.id.clone(),
                },
                format!("hole {} welded a second time", hole.id),
            ));
        }
        book.mark_welded(hole.index);
    }
    if let Event::WeldRecorded { clip, .. } = &mut weld.event {
        *clip = clip_file;
    }
    Ok(Recorded {
        event: weld.event,
        alarm,
        hole,
    })
}

/// A weld named (its hole, journal record and event made) but not yet
/// recorded: with weld clips, it waits for its clip.
pub(super) struct NamedWeld {
    /// The arc start.
    pub at: Duration,
    /// The hole it was attributed to.
    pub hole: HoleUnderTip,
    /// Its journal record, when a journal is kept.
    pub record: Option<WeldRecord>,
    /// Its `weld_recorded` event.
    pub event: Event,
}

#[cfg(test)]
mod tests {
    use nalgebra::{Matrix3, Point3};

    use super::*;
    use crate::calibration::set::CalibrationSet;
    use crate::config::{SpotChoice, StationConfig};
    use crate::engine::core::Engine;
    use crate::engine::pipeline::{Pipeline, Scheme};
    use crate::engine::{AlarmKind, EngineSetup};
    use crate::layout::journal::RecordContext;
    use crate::layout::{Hole, Layout};
    use crate::station::Station;

    fn hole(id: &str, x_mm: f64, sequence: usize) -> Hole {
        Hole {
            id: id.into(),
            x_mm,
            y_mm: 0.0,
            diameter_mm: 19.0,
            sequence,
            row: None,
            col: None,
        }
    }

    /// An engine on scripted fakes with holes A (x 0), B (x 25) and C, D
    /// 21 mm apart (x 100, 121: a tip between them is ambiguous).
    fn engine() -> (Engine, crossbeam_channel::Receiver<Event>) {
        engine_journaling(None, RecordContext::default())
    }

    /// [`engine`] writing to a journal with a record context.
    fn engine_journaling(
        journal: Option<crate::layout::journal::Journal>,
        record: RecordContext,
    ) -> (Engine, crossbeam_channel::Receiver<Event>) {
        let mut config = StationConfig::default_sim().unwrap();
        config.vision.spot_detector = SpotChoice::Classic;
        let station = Station::of_still_fakes(config.clone(), (1280, 720), 1200.0);
        let cal = CalibrationSet::nominal(&config);
        let layout = Layout {
            name: "test".into(),
            holes: vec![
                hole("A", 0.0, 0),
                hole("B", 25.0, 1),
                hole("C", 100.0, 2),
                hole("D", 121.0, 3),
            ],
            source: None,
        };
        let setup = EngineSetup {
            pipeline: Pipeline::new(&config, cal).unwrap(),
            scheme: Scheme::Ylgs,
            layout: Some(layout),
            journal,
            calib_dir: std::env::temp_dir().join("ylgs-no-calib"),
            sim_technician: None,
            record,
            recorder: None,
            command_source: None,
            replay: None,
        };
        let (tx, rx) = crossbeam_channel::unbounded();
        (Engine::new(station, setup, tx), rx)
    }

    fn estimate_at(e: &Engine, x_mm: f64, at_ms: u64) -> Estimate {
        let tip = e
            .pipeline
            .cal
            .cam_from_plate
            .transform_point(&Point3::new(x_mm, 0.0, 0.0));
        Estimate {
            scheme: Scheme::Ylgs,
            tip_in_cam: tip,
            covariance: Matrix3::identity() * 0.25,
            axis_in_cam: e.pipeline.cal.cam_from_plate.rotation * -nalgebra::Vector3::z(),
            axis_covariance: Matrix3::identity() * 1e-4,
            at: Duration::from_millis(at_ms),
        }
    }

    fn events(rx: &crossbeam_channel::Receiver<Event>) -> Vec<Event> {
        rx.try_iter().collect()
    }

    #[test]
    fn a_fresh_estimate_names_its_hole_and_the_station_is_unverified() {
        let (mut e, rx) = engine();
        e.history.push_back(estimate_at(&e, 25.4, 1000));
        e.name_weld(Duration::from_millis(1100));
        let ev = events(&rx);
        assert!(
            ev.iter().any(|x| matches!(x, Event::WeldRecorded { hole, hole_index: 1, unverified: true, .. } if hole == "B")),
            "{ev:?}"
        );
        assert_eq!(e.welded, 1);
    }

    #[test]
    fn the_most_precise_estimate_that_agrees_with_the_newest_is_chosen() {
        let (e, _rx) = engine();
        let mut ylgs = estimate_at(&e, 10.0, 900);
        ylgs.covariance = Matrix3::identity() * 0.09;
        let mut aruco = estimate_at(&e, 11.0, 1000);
        aruco.scheme = Scheme::Aruco;
        aruco.covariance = Matrix3::identity() * 4.0;
        // The torch is still: the YLGS fix of 100 ms ago wins.
        let chosen = super::most_precise_agreeing(&[ylgs, aruco]).unwrap();
        assert_eq!(chosen.scheme, Scheme::Ylgs);
        // The torch moved 30 mm since: the fresh ArUco estimate wins.
        let moved = estimate_at(&e, 40.0, 1000);
        let mut moved_aruco = moved;
        moved_aruco.scheme = Scheme::Aruco;
        moved_aruco.covariance = aruco.covariance;
        let chosen = super::most_precise_agreeing(&[ylgs, moved_aruco]).unwrap();
        assert_eq!(chosen.scheme, Scheme::Aruco);
        assert!(super::most_precise_agreeing(&[]).is_none());
    }

    #[test]
    fn a_stale_or_missing_estimate_is_not_attributed() {
        let (mut e, rx) = engine();
        e.name_weld(Duration::from_millis(500));
        e.history.push_back(estimate_at(&e, 0.0, 1000));
        // Older than the attribution window: it may be the previous hole.
        e.name_weld(Duration::from_millis(2500));
        let unattributed = events(&rx)
            .into_iter()
            .filter(|x| matches!(x, Event::WeldUnattributed { .. }))
            .count();
        assert_eq!(unattributed, 2);
        assert_eq!(e.welded, 0);
    }

    #[test]
    fn a_weld_waits_for_its_window_and_a_fix_in_the_arc_names_it() {
        let (mut e, rx) = engine();
        let ms = Duration::from_millis;
        let mut aruco = estimate_at(&e, 26.5, 1000);
        aruco.scheme = Scheme::Aruco;
        aruco.covariance = Matrix3::identity() * 4.0;
        e.history.push_back(aruco);
        e.on_arc_edge(ArcEdge::Started(ms(1100)), Some(ms(1100)));
        assert_eq!(e.welded, 0, "named before its window closed");
        // The first laser fix comes 150 ms into the arc.
        e.history.push_back(estimate_at(&e, 25.2, 1250));
        e.on_arc_edge(ArcEdge::None, Some(ms(1300)));
        assert_eq!(e.welded, 0);
        e.on_arc_edge(ArcEdge::None, Some(ms(1100) + AFTER_ARC));
        // Named now; recorded when the arc goes out, with the torch's
        // attitude over the whole arc.
        assert_eq!(e.welded, 0, "recorded before its arc went out");
        e.on_arc_edge(ArcEdge::Stopped(ms(3100)), Some(ms(3100)));
        assert_eq!(e.welded, 1);
        let named: Vec<String> = events(&rx)
            .into_iter()
            .filter_map(|x| match x {
                Event::WeldRecorded {
                    named_by, scheme, ..
                } => Some(format!("{scheme}: {named_by}")),
                _ => None,
            })
            .collect();
        assert_eq!(named, ["ylgs: ylgs estimate 0.15 s after the arc start"]);
        // An arc that stops inside its window is named at once.
        e.history.push_back(estimate_at(&e, 25.2, 3300));
        e.on_arc_edge(ArcEdge::Started(ms(3400)), Some(ms(3400)));
        e.on_arc_edge(ArcEdge::Stopped(ms(3450)), Some(ms(3450)));
        assert_eq!(e.welded, 2);
    }

    #[test]
    fn an_ambiguous_tip_raises_an_alarm_and_records_nothing() {
        let (mut e, rx) = engine();
        e.history.push_back(estimate_at(&e, 110.5, 1000));
        e.name_weld(Duration::from_millis(1100));
        let ev = events(&rx);
        assert!(
            ev.iter()
                .any(|x| matches!(x, Event::WeldUnattributed { .. })),
            "{ev:?}"
        );
        assert!(
            e.alarms
                .alarms()
                .iter()
                .any(|a| a.kind == AlarmKind::AmbiguousHole),
            "{:?}",
            e.alarms.alarms()
        );
        assert_eq!(e.welded, 0);
    }

    #[test]
    fn a_second_weld_of_a_hole_is_recorded_and_raises_an_alarm() {
        let (mut e, rx) = engine();
        e.history.push_back(estimate_at(&e, 0.2, 1000));
        e.name_weld(Duration::from_millis(1100));
        e.history.push_back(estimate_at(&e, -0.3, 3000));
        e.name_weld(Duration::from_millis(3100));
        assert_eq!(e.welded, 2);
        let again = e
            .alarms
            .alarms()
            .iter()
            .any(|a| a.kind == AlarmKind::SecondWeld { hole: "A".into() });
        assert!(again, "{:?} {:?}", e.alarms.alarms(), events(&rx));
    }

    #[test]
    fn a_journaled_weld_carries_its_identities_and_both_frames() {
        let path =
            std::env::temp_dir().join(format!("ylgs-welds-unit-{}.jsonl", std::process::id()));
        std::fs::remove_file(&path).ok();
        let (journal, _) = crate::layout::journal::Journal::open(&path).unwrap();
        let record = RecordContext {
            job: Some("J-9".into()),
            operator: Some("kim".into()),
            recording: Some("r.mcap".into()),
        };
        let (mut e, _rx) = engine_journaling(Some(journal), record);
        e.history.push_back(estimate_at(&e, 25.4, 1000));
        e.name_weld(Duration::from_millis(1100));
        let line = std::fs::read_to_string(&path).unwrap();
        let v: serde_json::Value = serde_json::from_str(line.trim()).unwrap();
        assert_eq!(
            (v["kind"].as_str(), v["hole_id"].as_str()),
            (Some("weld"), Some("B"))
        );
        assert_eq!(
            (v["job"].as_str(), v["operator"].as_str()),
            (Some("J-9"), Some("kim"))
        );
        let p: Vec<f64> = serde_json::from_value(v["tip_in_plate_mm"].clone()).unwrap();
        assert!(
            (p[0] - 25.4).abs() < 1e-9 && p[1].abs() < 1e-9 && p[2].abs() < 1e-9,
            "{p:?}"
        );
        assert!((v["distance_mm"].as_f64().unwrap() - 0.4).abs() < 1e-9);
        let c: Vec<f64> = serde_json::from_value(v["tip_in_cam_mm"].clone()).unwrap();
        assert!(c[2] > 500.0, "{c:?}");
        assert_eq!(v["layout"]["file"], "generated: test");
        assert_eq!(v["calibrations"].as_array().unwrap().len(), 5);
        assert_eq!(v["unverified"], true, "nominal calibrations");
        assert_eq!(v["recording"]["file"], "r.mcap");
        assert_eq!(v["recording"]["time_s"], 1.1);
        assert_eq!(v["station_time_s"], 1.1);
        std::fs::remove_file(&path).ok();
    }
}
