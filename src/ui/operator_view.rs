//! The operator view under the live picture: what a welder reads from two
//! metres, in large type — the tip in plate coordinates (X, Y and the
//! standoff Z from the plate), its σ, the hole under the tip with the tip's
//! distance from its centre, the last welded hole, the progress and the
//! daily verification ("verified 2 h ago" or "NOT VERIFIED"), and the
//! torch's work angle with a gauge. σ and the distance are coloured
//! against the hole's tolerance, the work angle and the standoff against
//! the weld procedure's limits (green inside, red outside); a tip estimate
//! older than half a second is greyed and says so.

use std::time::Duration;

use egui::{Color32, RichText};

use super::context::ViewerContext;
use super::theme;
use crate::engine::Snapshot;
use crate::engine::book::tolerance_mm;

/// A tip estimate older than this is shown as held, not live.
const STALE_AFTER: Duration = Duration::from_millis(500);

/// One tile: a caption, a large value and an optional line under it.
struct Tile {
    caption: &'static str,
    value: String,
    color: Option<Color32>,
    note: Option<(String, Color32)>,
    /// The value's size against the large type.
    scale: f32,
    /// A gauge under the value: (value, its limits, the gauge's range).
    gauge: Option<Gauge>,
}

/// A horizontal gauge: the value's needle over its range, the procedure's
/// band shaded.
#[derive(Debug, Clone, Copy)]
struct Gauge {
    value: f64,
    band: Option<(f64, f64)>,
    range: (f64, f64),
    color: Color32,
}

impl Tile {
    fn new(caption: &'static str, value: String) -> Self {
        Self {
            caption,
            value,
            color: None,
            note: None,
            scale: 1.0,
            gauge: None,
        }
    }
}

/// The gauge's range of work angles, degrees.
const WORK_ANGLE_GAUGE_DEG: (f64, f64) = (0.0, 90.0);

/// Draws the view; without a snapshot, every value is a dash.
pub fn show(ui: &mut egui::Ui, ctx: &ViewerContext<'_>) {
    let big = (ui.available_width() / 4.0 / 4.4).clamp(24.0, 56.0);
    let (first, second, third) = match ctx.snapshot {
        Some(s) => tiles(ui, s),
        None => {
            let dash = || "—".to_owned();
            (
                vec![
                    Tile::new("TIP X (mm)", dash()),
                    Tile::new("TIP Y (mm)", dash()),
                    Tile::new("STANDOFF Z (mm)", dash()),
                    Tile::new("σ (mm)", dash()),
                ],
                vec![
                    Tile::new("HOLE UNDER TIP", dash()),
                    Tile::new("LAST WELDED", dash()),
                    Tile::new("PROGRESS", dash()),
                ],
                vec![
                    Tile::new("WORK ANGLE (°)", dash()),
                    Tile::new("VERIFICATION", dash()),
                ],
            )
        }
    };
    for row in [first, second, third] {
        ui.columns(row.len(), |cols| {
            for (ui, t) in cols.iter_mut().zip(&row) {
                tile(ui, t, big);
            }
        });
    }
}

/// Why the operator's numbers are held (no fresh estimate): the torch is
/// not in view, the laser spot is lost, or, with the markers seen and the
/// spot found, the torch moves too fast for an estimate to hold together.
fn held_because(s: &Snapshot) -> &'static str {
    let t = &s.tracking;
    if t.stickers.is_none() && t.tags.is_empty() {
        "torch not in view"
    } else if t.loop_state.target.is_some() && t.loop_state.spot.is_none() {
        "laser spot lost"
    } else {
        "torch moving fast"
    }
}

/// The rows of tiles for a snapshot (the verification alone on the last).
type Rows = (Vec<Tile>, Vec<Tile>, Vec<Tile>);

/// The three rows of tiles for a snapshot.
fn tiles(ui: &egui::Ui, s: &Snapshot) -> Rows {
    let stale = s
        .tip()
        .is_some_and(|t| s.clock.saturating_sub(t.at) > STALE_AFTER);
    let weak = theme::weak(ui);
    let why = held_because(s);
    let held = |t: &mut Tile| {
        if stale {
            t.color = Some(weak);
            t.note = Some((format!("held: {why}"), weak));
        }
    };
    let coord = |v: Option<f64>| v.map_or("—".to_owned(), |v| format!("{v:.1}"));
    let p = s.tip_in_plate();
    let mut x = Tile::new("TIP X (mm)", coord(p.map(|p| p.x)));
    let mut y = Tile::new("TIP Y (mm)", coord(p.map(|p| p.y)));
    let mut z = Tile::new("STANDOFF Z (mm)", coord(p.map(|p| p.z)));
    // The tolerance of the hole under the tip, when there is one.
    let tolerance = s.candidate.as_ref().and_then(|c| {
        let holes = s.work.holes.as_ref()?;
        holes.layout.holes.get(c.index).map(tolerance_mm)
    });
    let mut sigma = Tile::new(
        "σ (mm)",
        s.sigma_mm().map_or("—".to_owned(), |v| format!("±{v:.1}")),
    );
    if let (Some(v), Some(tol)) = (s.sigma_mm(), tolerance) {
        let ok = v <= tol;
        sigma.color = Some(if ok { theme::good(ui) } else { theme::bad(ui) });
        let word = if ok { "within" } else { "ABOVE" };
        sigma.note = Some((
            format!("{word} tolerance {tol:.1}"),
            sigma.color.unwrap_or(weak),
        ));
    }
    let procedure = s.facts.procedure.as_deref();
    let mut work = work_angle_tile(ui, s, procedure.and_then(|p| p.work_angle_deg));
    if let Some(l) = procedure.and_then(|p| p.standoff_mm) {
        judge_tile(ui, &mut z, s.attitude().map(|a| a.standoff_mm.value), l, "");
    }
    for t in [&mut x, &mut y, &mut z, &mut sigma, &mut work] {
        held(t);
    }
    let mut hole = Tile::new(
        "HOLE UNDER TIP",
        s.candidate
            .as_ref()
            .map_or("—".to_owned(), |c| c.id.clone()),
    );
    if let Some(c) = &s.candidate {
        let within = tolerance.is_none_or(|tol| c.distance_mm <= tol);
        let color = if within {
            theme::good(ui)
        } else {
            theme::warn(ui)
        };
        hole.note = Some((format!("{:.1} mm from centre", c.distance_mm), color));
    }
    held(&mut hole);
    let last = Tile::new(
        "LAST WELDED",
        s.work.last_welded.clone().unwrap_or_else(|| "—".to_owned()),
    );
    let (welds, total) = (s.work.welds, s.total_holes());
    let mut progress = Tile::new("PROGRESS", format!("{welds} / {total}"));
    if total > 0 {
        let pct = 100.0 * welds as f64 / total as f64;
        progress.note = Some((format!("{pct:.0} % welded"), weak));
    }
    let verified = verification_tile(ui, s);
    (
        vec![x, y, z, sigma],
        vec![hole, last, progress],
        vec![work, verified],
    )
}

/// The work angle with its σ and gauge, judged against the procedure's
/// limits when it has some.
fn work_angle_tile(
    ui: &egui::Ui,
    s: &Snapshot,
    limits: Option<crate::layout::procedure::Limits>,
) -> Tile {
    let angle = s.attitude().map(|a| a.work_angle_deg);
    let mut t = Tile::new(
        "WORK ANGLE (°)",
        angle.map_or("—".to_owned(), |a| format!("{:.1}", a.value)),
    );
    let Some(a) = angle else {
        return t;
    };
    t.note = Some((format!("±{:.1}° (1σ)", a.sigma), theme::weak(ui)));
    if let Some(l) = limits {
        judge_tile(ui, &mut t, Some(a.value), l, "°");
        // The σ stays beside the verdict.
        if let Some((note, color)) = t.note.take() {
            t.note = Some((format!("±{:.1}° · {note}", a.sigma), color));
        }
    }
    t.gauge = Some(Gauge {
        value: a.value,
        band: limits.map(|l| {
            (
                l.min.unwrap_or(WORK_ANGLE_GAUGE_DEG.0),
                l.max.unwrap_or(WORK_ANGLE_GAUGE_DEG.1),
            )
        }),
        range: WORK_ANGLE_GAUGE_DEG,
        color: t.color.unwrap_or(theme::weak(ui)),
    });
    t
}

/// Colours a tile green inside the procedure's limits and red outside,
/// with the limits under it.
fn judge_tile(
    ui: &egui::Ui,
    t: &mut Tile,
    value: Option<f64>,
    l: crate::layout::procedure::Limits,
    unit: &str,
) {
    let Some(v) = value else { return };
    let inside = l.min.is_none_or(|lo| v >= lo) && l.max.is_none_or(|hi| v <= hi);
    let color = if inside {
        theme::good(ui)
    } else {
        theme::bad(ui)
    };
    let range = match (l.min, l.max) {
        (Some(lo), Some(hi)) => format!("{lo:.1}–{hi:.1}{unit}"),
        (Some(lo), None) => format!("≥ {lo:.1}{unit}"),
        (None, Some(hi)) => format!("≤ {hi:.1}{unit}"),
        (None, None) => return,
    };
    let word = if inside { "within" } else { "OUTSIDE" };
    t.color = Some(color);
    t.note = Some((format!("{word} procedure {range}"), color));
}

/// Draws a gauge `width` px wide.
fn gauge(ui: &mut egui::Ui, g: &Gauge) {
    let (rect, _) =
        ui.allocate_exact_size(egui::vec2(ui.available_width(), 10.0), egui::Sense::hover());
    let painter = ui.painter();
    let (lo, hi) = g.range;
    let x = |v: f64| {
        let f = ((v - lo) / (hi - lo)).clamp(0.0, 1.0) as f32;
        rect.left() + f * rect.width()
    };
    painter.rect_filled(rect, 2.0, ui.visuals().extreme_bg_color);
    if let Some((a, b)) = g.band {
        let band = egui::Rect::from_x_y_ranges(x(a)..=x(b), rect.y_range());
        painter.rect_filled(band, 2.0, theme::good(ui).gamma_multiply(0.35));
    }
    let needle = x(g.value);
    painter.line_segment(
        [
            egui::pos2(needle, rect.top() - 2.0),
            egui::pos2(needle, rect.bottom() + 2.0),
        ],
        egui::Stroke::new(3.0, g.color),
    );
}

/// "verified 2 h ago" while the last PASS holds; "NOT VERIFIED" when it is
/// older than the station's interval, the last check failed, there was
/// none, or there is no journal to know from.
fn verification_tile(ui: &egui::Ui, s: &Snapshot) -> Tile {
    use crate::engine::verify::{Verified, age_text};
    let now = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0.0, |d| d.as_secs_f64());
    let v = &s.facts.verification;
    let hours = v.interval_s / 3600.0;
    let (value, note, good) = match v.state(now) {
        Verified::Fresh(age) => (
            format!("verified {} ago", age_text(age)),
            format!("holds {hours} h"),
            true,
        ),
        Verified::Stale(age) => (
            "NOT VERIFIED".to_owned(),
            format!("last PASS {} ago (> {hours} h)", age_text(age)),
            false,
        ),
        Verified::Failed(age) => (
            "NOT VERIFIED".to_owned(),
            format!("last check FAILED {} ago", age_text(age)),
            false,
        ),
        Verified::Never => (
            "NOT VERIFIED".to_owned(),
            "no verification in the journal".to_owned(),
            false,
        ),
        Verified::NoJournal => (
            "NOT VERIFIED".to_owned(),
            "no journal to know from".to_owned(),
            false,
        ),
    };
    let color = if good {
        theme::good(ui)
    } else {
        theme::bad(ui)
    };
    Tile {
        caption: "VERIFICATION",
        value,
        color: Some(color),
        note: Some((note, color)),
        scale: 0.55,
        gauge: None,
    }
}

/// One tile in its frame.
fn tile(ui: &mut egui::Ui, t: &Tile, big: f32) {
    egui::Frame::new()
        .fill(ui.visuals().faint_bg_color)
        .stroke(ui.visuals().widgets.noninteractive.bg_stroke)
        .corner_radius(4.0)
        .inner_margin(egui::Margin::symmetric(8, 2))
        .show(ui, |ui| {
            ui.set_width(ui.available_width());
            ui.label(RichText::new(t.caption).size(15.0).strong());
            let mut value = RichText::new(&t.value)
                .monospace()
                .size(big * t.scale)
                .strong();
            if let Some(c) = t.color {
                value = value.color(c);
            }
            ui.label(value);
            if let Some(g) = &t.gauge {
                gauge(ui, g);
            }
            match &t.note {
                Some((note, c)) => ui.label(RichText::new(note).size(15.0).color(*c)),
                None => ui.label(RichText::new(" ").size(15.0)),
            };
        });
}
