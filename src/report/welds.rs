//! The per-hole weld report (`ylgs report`): each hole of a layout welded,
//! missing, welded twice or suspect (far from its centre, or σ above the
//! tolerance) from a weld journal, with summary counts, who and when, and
//! the identities of the layout, journal, station and calibrations; as CSV
//! or as a PDF with the hole map to scale. A journal written against
//! another layout is refused; one whose chain is broken still reports,
//! marked unverified.

use std::collections::BTreeSet;
use std::path::Path;

use serde::Serialize;

use super::pdf::{self, Color, Document, Flow, ScaleMap, Typeface};
use crate::layout::Layout;
use crate::layout::journal::{
    CalibrationHash, ChainReport, ChainStatus, ClipRef, Contents, JournalError, WeldRecord,
    verify_bytes,
};
use crate::util::FileIdentity;

/// A hole's state in the report.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum HoleState {
    /// Welded once, within the thresholds.
    Welded,
    /// Not welded.
    Missing,
    /// Two welds or more.
    WeldedTwice,
    /// One weld, far from the centre or with σ above the tolerance.
    Suspect,
}

impl HoleState {
    /// Every state, in the report's order.
    pub const ALL: [HoleState; 4] = [
        HoleState::Welded,
        HoleState::Missing,
        HoleState::WeldedTwice,
        HoleState::Suspect,
    ];

    /// The state in words.
    pub fn label(self) -> &'static str {
        match self {
            HoleState::Welded => "welded",
            HoleState::Missing => "missing",
            HoleState::WeldedTwice => "welded twice",
            HoleState::Suspect => "suspect",
        }
    }

    /// The state as one word (CSV, tables).
    pub fn word(self) -> &'static str {
        match self {
            HoleState::Welded => "welded",
            HoleState::Missing => "missing",
            HoleState::WeldedTwice => "twice",
            HoleState::Suspect => "suspect",
        }
    }

    /// Its colour on the hole map.
    pub fn color(self) -> Color {
        match self {
            HoleState::Welded => Color(60, 170, 90),
            HoleState::Missing => Color(232, 232, 232),
            HoleState::WeldedTwice => Color(205, 50, 50),
            HoleState::Suspect => Color(240, 165, 20),
        }
    }
}

/// Thresholds of the report.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct ReportParams {
    /// A weld further than this from the hole's centre is suspect, mm.
    pub far_mm: f64,
    /// A weld whose tip σ is above this is suspect, mm.
    pub tolerance_mm: f64,
}

impl Default for ReportParams {
    fn default() -> Self {
        Self {
            far_mm: 3.0,
            tolerance_mm: 2.0,
        }
    }
}

/// One hole of the layout.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct HoleRow {
    /// Its place in the welding sequence (0-based).
    pub sequence: usize,
    /// Its id in the layout.
    pub id: String,
    /// Its centre, plate frame, mm.
    pub x_mm: f64,
    /// Its centre, plate frame, mm.
    pub y_mm: f64,
    /// Its diameter, mm (0 when the layout gives none).
    pub diameter_mm: f64,
    /// Its state.
    pub state: HoleState,
    /// How many weld records name it.
    pub welds: usize,
    /// Its first weld's time, ISO 8601 UTC.
    pub first_weld: Option<String>,
    /// Its last weld's time, ISO 8601 UTC.
    pub last_weld: Option<String>,
    /// The largest distance of its welds from the centre, mm.
    pub distance_mm: Option<f64>,
    /// The largest σ of its welds, mm.
    pub sigma_mm: Option<f64>,
    /// The scheme of its last weld.
    pub scheme: Option<String>,
    /// Why it is suspect.
    pub why: Option<String>,
    /// The clips of its welds (`--weld-clips`), in weld order.
    pub clips: Vec<ClipRef>,
    /// Its last weld's mean work angle over the arc, degrees.
    pub work_angle_deg: Option<f64>,
    /// Its last weld's mean standoff over the arc, mm.
    pub standoff_mm: Option<f64>,
    /// Its last weld's arc time, s.
    pub arc_s: Option<f64>,
    /// Whether every weld of it was within the weld procedure (none: not
    /// judged).
    pub within_procedure: Option<bool>,
    /// What was outside the procedure, in words.
    pub outside_procedure: Option<String>,
}

/// How many holes are in each state.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize)]
pub struct Counts {
    /// Holes in the layout.
    pub holes: usize,
    /// Holes welded once, within the thresholds.
    pub welded: usize,
    /// Holes not welded.
    pub missing: usize,
    /// Holes welded two times or more.
    pub welded_twice: usize,
    /// Holes welded once, off centre or with σ above the tolerance.
    pub suspect: usize,
    /// Weld records in the journal.
    pub welds: usize,
    /// Weld records naming holes the layout does not have.
    pub welds_not_in_layout: usize,
    /// Holes with a weld outside the weld procedure.
    pub outside_procedure: usize,
}

impl Counts {
    /// The count of one state.
    pub fn of(&self, s: HoleState) -> usize {
        match s {
            HoleState::Welded => self.welded,
            HoleState::Missing => self.missing,
            HoleState::WeldedTwice => self.welded_twice,
            HoleState::Suspect => self.suspect,
        }
    }
}

/// The report of one journal against one layout.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct WeldReport {
    /// The layout's name.
    pub layout_name: String,
    /// The layout's identity (the file given and its SHA-256).
    pub layout: FileIdentity,
    /// The journal's identity (its file and SHA-256).
    pub journal: FileIdentity,
    /// What verifying the journal's chain found.
    pub chain: ChainReport,
    /// The chain is intact and every record is chained.
    pub verified: bool,
    /// Why the report is not verified, one sentence each.
    pub unverified_because: Vec<String>,
    /// What reading the journal found and set aside (a line torn by a power
    /// cut, kept in a `.torn-…` file), one sentence each.
    pub journal_notes: Vec<String>,
    /// The thresholds used.
    pub params: ReportParams,
    /// How many holes are in each state.
    pub counts: Counts,
    /// Every hole, in welding sequence.
    pub holes: Vec<HoleRow>,
    /// Hole ids welded that the layout does not have, with their weld counts.
    pub not_in_layout: Vec<(String, usize)>,
    /// The jobs the records name.
    pub jobs: Vec<String>,
    /// The operators the records name.
    pub operators: Vec<String>,
    /// The stations the records name.
    pub stations: Vec<String>,
    /// The distinct calibrations the records name.
    pub calibrations: Vec<CalibrationHash>,
    /// Records made on a nominal or fallback calibration.
    pub records_on_unverified_calibration: usize,
    /// The first weld's time, ISO 8601 UTC.
    pub first_weld: Option<String>,
    /// The last weld's time, ISO 8601 UTC.
    pub last_weld: Option<String>,
    /// When the report was made (ISO 8601 UTC).
    pub generated: String,
}

/// A journal written against another layout than the one given.
#[derive(Debug, thiserror::Error)]
#[error(
    "weld journal {journal} (line {line}) was written against layout {} (sha256 {}), \
     not the layout given, {} (sha256 {}); refusing to report it against another layout",
    .journal_layout.file, .journal_layout.sha256, .layout.file, .layout.sha256
)]
pub struct LayoutMismatch {
    /// The journal file.
    pub journal: String,
    /// The first record of the other layout.
    pub line: usize,
    /// The layout the journal names.
    pub journal_layout: FileIdentity,
    /// The layout given.
    pub layout: FileIdentity,
}

/// The report could not be made.
#[derive(Debug, thiserror::Error)]
pub enum ReportError {
    /// The journal file is not there.
    #[error("weld journal {} does not exist", .0)]
    NoJournal(String),
    /// The journal could not be read.
    #[error(transparent)]
    Journal(#[from] JournalError),
    /// The journal belongs to another layout.
    #[error(transparent)]
    LayoutMismatch(Box<LayoutMismatch>),
    /// The CSV could not be written.
    #[error("cannot write the CSV report")]
    Csv(#[from] csv::Error),
    /// The PDF could not be written.
    #[error(transparent)]
    Pdf(#[from] pdf::PdfError),
}

fn read_with_bytes(
    layout: &Layout,
    journal: &Path,
) -> Result<(Contents, Vec<u8>, ChainReport), ReportError> {
    let name = journal.display().to_string();
    if !journal.is_file() {
        return Err(ReportError::NoJournal(name));
    }
    let (contents, bytes) = Contents::read(journal)?;
    let chain = verify_bytes(&bytes);
    let layout_id = layout.identity();
    if let Some((line, other)) = contents.other_layout(&layout_id) {
        return Err(ReportError::LayoutMismatch(Box::new(LayoutMismatch {
            journal: name,
            line,
            journal_layout: other.clone(),
            layout: layout_id,
        })));
    }
    Ok((contents, bytes, chain))
}

/// Reads a journal (without changing it), verifies its chain and reports it
/// against a layout.
pub fn build(
    layout: &Layout,
    journal: &Path,
    params: ReportParams,
) -> Result<WeldReport, ReportError> {
    let (contents, bytes, chain) = read_with_bytes(layout, journal)?;
    let name = journal.display().to_string();
    let mut report = analyse(layout, contents.records(), params);
    report.unverified_because = unverified_because(&chain, contents.records(), &name);
    report.journal_notes = contents.replay_report().messages(journal);
    report.verified = report.unverified_because.is_empty();
    report.chain = chain;
    report.journal = FileIdentity::of_bytes(name, &bytes);
    Ok(report)
}

fn unverified_because(chain: &ChainReport, records: &[WeldRecord], name: &str) -> Vec<String> {
    let mut why = Vec::new();
    if chain.status == ChainStatus::Broken || chain.unchained > 0 {
        why.push(chain.summary(name));
    }
    let no_layout = records.iter().filter(|r| r.layout.is_none()).count();
    if no_layout > 0 {
        why.push(format!(
            "{no_layout} record(s) name no layout (version 1): matched by hole id only"
        ));
    }
    why
}

/// The per-hole states of a layout from weld records.
pub fn analyse(layout: &Layout, records: &[WeldRecord], params: ReportParams) -> WeldReport {
    let by_id: std::collections::HashMap<&str, usize> = layout
        .holes
        .iter()
        .enumerate()
        .map(|(i, h)| (h.id.as_str(), i))
        .collect();
    let mut mine: Vec<Vec<&WeldRecord>> = vec![Vec::new(); layout.holes.len()];
    let mut not_in_layout: std::collections::BTreeMap<String, usize> = Default::default();
    for r in records {
        match by_id.get(r.hole_id.as_str()) {
            Some(&i) => mine[i].push(r),
            None => *not_in_layout.entry(r.hole_id.clone()).or_insert(0) += 1,
        }
    }
    let mut order: Vec<usize> = (0..layout.holes.len()).collect();
    order.sort_by_key(|&i| layout.holes[i].sequence);
    let holes: Vec<HoleRow> = order
        .into_iter()
        .map(|i| hole_row(layout, i, &mine[i], params))
        .collect();
    let mut counts = Counts {
        holes: holes.len(),
        welds: records.len(),
        welds_not_in_layout: not_in_layout.values().sum(),
        ..Counts::default()
    };
    counts.outside_procedure = holes
        .iter()
        .filter(|h| h.within_procedure == Some(false))
        .count();
    for h in &holes {
        match h.state {
            HoleState::Welded => counts.welded += 1,
            HoleState::Missing => counts.missing += 1,
            HoleState::WeldedTwice => counts.welded_twice += 1,
            HoleState::Suspect => counts.suspect += 1,
        }
    }
    let distinct = |f: &dyn Fn(&WeldRecord) -> Option<String>| -> Vec<String> {
        let set: BTreeSet<String> = records.iter().filter_map(f).collect();
        set.into_iter().collect()
    };
    let mut calibrations: Vec<CalibrationHash> = Vec::new();
    for c in records.iter().flat_map(|r| &r.calibrations) {
        if !calibrations.contains(c) {
            calibrations.push(c.clone());
        }
    }
    let times: BTreeSet<&str> = records.iter().map(|r| r.time.as_str()).collect();
    WeldReport {
        layout_name: layout.name.clone(),
        layout: layout.identity(),
        journal: FileIdentity::of_bytes("", b""),
        chain: verify_bytes(b""),
        verified: true,
        unverified_because: Vec::new(),
        journal_notes: Vec::new(),
        params,
        counts,
        holes,
        not_in_layout: not_in_layout.into_iter().collect(),
        jobs: distinct(&|r| r.job.clone()),
        operators: distinct(&|r| r.operator.clone()),
        stations: distinct(&|r| r.station.clone()),
        calibrations,
        records_on_unverified_calibration: records.iter().filter(|r| r.unverified).count(),
        first_weld: times.first().map(|t| t.to_string()),
        last_weld: times.last().map(|t| t.to_string()),
        generated: crate::layout::journal::iso8601(std::time::SystemTime::now()),
    }
}

fn hole_row(layout: &Layout, i: usize, welds: &[&WeldRecord], p: ReportParams) -> HoleRow {
    let h = &layout.holes[i];
    let max =
        |f: &dyn Fn(&WeldRecord) -> Option<f64>| welds.iter().filter_map(|r| f(r)).reduce(f64::max);
    let distance_mm = max(&|r| r.distance_mm);
    let sigma_mm = max(&|r| Some(r.sigma_mm));
    let mut why = Vec::new();
    if let Some(d) = distance_mm.filter(|&d| d > p.far_mm) {
        why.push(format!("{d:.1} mm off centre"));
    }
    if let Some(s) = sigma_mm.filter(|&s| s > p.tolerance_mm) {
        why.push(format!("σ {s:.2} mm"));
    }
    let last = welds.last().map(|r| &r.quality);
    let judged = welds.iter().filter_map(|r| r.quality.within_procedure);
    let outside: Vec<String> = welds
        .iter()
        .flat_map(|r| r.quality.outside_procedure.iter().map(ToString::to_string))
        .collect();
    let state = match welds.len() {
        0 => HoleState::Missing,
        1 if why.is_empty() => HoleState::Welded,
        1 => HoleState::Suspect,
        _ => HoleState::WeldedTwice,
    };
    HoleRow {
        sequence: h.sequence,
        id: h.id.clone(),
        x_mm: h.x_mm,
        y_mm: h.y_mm,
        diameter_mm: h.diameter_mm,
        state,
        welds: welds.len(),
        first_weld: welds.first().map(|r| r.time.clone()),
        last_weld: welds.last().map(|r| r.time.clone()),
        distance_mm,
        sigma_mm,
        scheme: welds.last().map(|r| r.scheme.name().to_owned()),
        why: (!why.is_empty()).then(|| why.join(", ")),
        clips: welds.iter().filter_map(|r| r.clip.clone()).collect(),
        work_angle_deg: last.and_then(|q| q.work_angle_deg).map(|w| w.mean),
        standoff_mm: last.and_then(|q| q.standoff_mm).map(|w| w.mean),
        arc_s: last.and_then(|q| q.arc_s).map(|a| a.value),
        within_procedure: judged.clone().reduce(|a, b| a && b),
        outside_procedure: (!outside.is_empty()).then(|| outside.join("; ")),
    }
}

/// The report as CSV: one row per hole in sequence order, then one per hole
/// id welded that the layout does not have (state `not_in_layout`).
pub fn csv(report: &WeldReport) -> Result<Vec<u8>, ReportError> {
    let mut w = csv::Writer::from_writer(Vec::new());
    w.write_record([
        "sequence",
        "id",
        "x_mm",
        "y_mm",
        "diameter_mm",
        "state",
        "welds",
        "first_weld",
        "last_weld",
        "distance_mm",
        "sigma_mm",
        "scheme",
        "why",
        "clips",
        "work_angle_deg",
        "standoff_mm",
        "arc_s",
        "within_procedure",
        "outside_procedure",
    ])?;
    let f = |v: Option<f64>| v.map_or(String::new(), |v| format!("{v:.2}"));
    for h in &report.holes {
        w.write_record([
            h.sequence.to_string(),
            h.id.clone(),
            format!("{:.3}", h.x_mm),
            format!("{:.3}", h.y_mm),
            format!("{:.3}", h.diameter_mm),
            h.state.word().to_owned(),
            h.welds.to_string(),
            h.first_weld.clone().unwrap_or_default(),
            h.last_weld.clone().unwrap_or_default(),
            f(h.distance_mm),
            f(h.sigma_mm),
            h.scheme.clone().unwrap_or_default(),
            h.why.clone().unwrap_or_default(),
            h.clips
                .iter()
                .map(|c| c.file.as_str())
                .collect::<Vec<_>>()
                .join(";"),
            f(h.work_angle_deg),
            f(h.standoff_mm),
            f(h.arc_s),
            h.within_procedure.map_or(String::new(), |w| w.to_string()),
            h.outside_procedure.clone().unwrap_or_default(),
        ])?;
    }
    for (id, n) in &report.not_in_layout {
        let mut row = vec![String::new(); 19];
        row[1] = id.clone();
        row[5] = "not_in_layout".into();
        row[6] = n.to_string();
        w.write_record(&row)?;
    }
    w.into_inner()
        .map_err(|e| ReportError::Csv(csv::Error::from(e.into_error())))
}

/// The summary counts in one line.
pub fn summary_line(c: &Counts) -> String {
    let mut s = format!(
        "{} holes: {} welded, {} missing, {} welded twice, {} suspect ({} weld records",
        c.holes, c.welded, c.missing, c.welded_twice, c.suspect, c.welds
    );
    if c.welds_not_in_layout > 0 {
        s.push_str(&format!(
            ", {} of holes not in the layout",
            c.welds_not_in_layout
        ));
    }
    s.push(')');
    if c.outside_procedure > 0 {
        s.push_str(&format!(
            "; {} outside the weld procedure",
            c.outside_procedure
        ));
    }
    s
}

/// Why the suspect holes are suspect, in one sentence (`None` when none is):
/// how many have σ above the tolerance and how many are off centre.
pub fn suspect_summary(r: &WeldReport) -> Option<String> {
    let suspect = || r.holes.iter().filter(|h| h.state == HoleState::Suspect);
    let sigma = suspect()
        .filter(|h| h.sigma_mm.is_some_and(|s| s > r.params.tolerance_mm))
        .count();
    let far = suspect()
        .filter(|h| h.distance_mm.is_some_and(|d| d > r.params.far_mm))
        .count();
    let mut parts = Vec::new();
    if sigma > 0 {
        parts.push(format!(
            "{sigma} with the tip's σ above the {} mm tolerance (the hole is not certain)",
            r.params.tolerance_mm
        ));
    }
    if far > 0 {
        parts.push(format!(
            "{far} welded more than {} mm from the hole's centre",
            r.params.far_mm
        ));
    }
    (!parts.is_empty()).then(|| format!("Suspect: {}.", parts.join("; ")))
}

const MARGIN: f32 = 40.0;
/// Text about suspect holes (darker than their map colour, to be read).
const SUSPECT_TEXT: Color = Color(175, 105, 0);
/// A hole welded outside the weld procedure.
const OUTSIDE_PROCEDURE_TEXT: Color = Color(190, 30, 120);
/// Where the identity block's values start (continuation lines).
const IDENT: &str = "             ";

/// The report as a PDF: identities, counts and the hole map on the first
/// page, then a table of every hole.
pub fn pdf(report: &WeldReport) -> Result<Vec<u8>, ReportError> {
    let mut doc = Document::new(pdf::A4, &format!("Weld report: {}", report.layout_name));
    let mut flow = Flow::new(&mut doc, MARGIN);
    header(&mut flow, report);
    let (page, top) = flow.position();
    let (w, h) = pdf::A4;
    let map_box = (MARGIN, top + 8.0, w - 2.0 * MARGIN, h - MARGIN - top - 30.0);
    hole_map(doc.page(page), report, map_box);
    table(&mut doc, report);
    Ok(doc.finish()?)
}

fn header(flow: &mut Flow<'_>, r: &WeldReport) {
    flow.line(
        16.0,
        Typeface::Sans,
        &format!("Weld report: {}", r.layout_name),
    );
    if !r.verified {
        for why in &r.unverified_because {
            let text = format!("UNVERIFIED: {why}");
            flow.paragraph(9.0, Typeface::Sans, Color(190, 0, 0), &text, "    ");
        }
    }
    flow.gap(4.0);
    let list = |v: &[String]| {
        if v.is_empty() {
            "—".to_owned()
        } else {
            v.join(", ")
        }
    };
    let when = match (&r.first_weld, &r.last_weld) {
        (Some(a), Some(b)) => format!("{a} to {b}"),
        _ => "no welds".into(),
    };
    let mut mono = vec![
        format!("Layout       {}", r.layout.file),
        format!("  sha256     {}", r.layout.sha256),
        format!("Journal      {}", r.journal.file),
        format!("  sha256     {}", r.journal.sha256),
        format!("  chain      {}", r.chain.summary("journal")),
        format!("Station      {}", list(&r.stations)),
        format!("Job          {}", list(&r.jobs)),
        format!("Operator     {}", list(&r.operators)),
        format!("Welds        {when}"),
    ];
    for c in &r.calibrations {
        let what = match (&c.file, &c.sha256) {
            (Some(f), Some(s)) => format!("{f} sha256 {s}"),
            (Some(f), None) => f.clone(),
            _ => "nominal (station file, not calibrated)".into(),
        };
        mono.push(format!("Calibration  {:<6} {what}", c.name));
    }
    if r.records_on_unverified_calibration > 0 {
        mono.push(format!(
            "{IDENT}{} record(s) made on a nominal or fallback calibration",
            r.records_on_unverified_calibration
        ));
    }
    mono.push(format!(
        "Generated    {} by ylgs {}; suspect: > {} mm from the centre or σ > {} mm",
        r.generated,
        env!("CARGO_PKG_VERSION"),
        r.params.far_mm,
        r.params.tolerance_mm
    ));
    for l in &mono {
        flow.paragraph(7.5, Typeface::Mono, Color::BLACK, l, IDENT);
    }
    flow.gap(6.0);
    flow.line(11.0, Typeface::Sans, &summary_line(&r.counts));
    if let Some(why) = suspect_summary(r) {
        flow.paragraph(9.0, Typeface::Sans, SUSPECT_TEXT, &why, "    ");
    }
    for note in &r.journal_notes {
        flow.paragraph(8.0, Typeface::Sans, Color::BLACK, note, "    ");
    }
    legend(flow, r);
}

fn legend(flow: &mut Flow<'_>, r: &WeldReport) {
    let (page, top) = flow.reserve(16.0);
    let x0 = flow.margin();
    let _ = page;
    let p = flow.page();
    let mut x = x0;
    for s in HoleState::ALL {
        p.circles(
            vec![(x + 4.0, top + 8.0, 4.0)],
            Some(s.color()),
            Some((Color::GREY, 0.4)),
        );
        let label = format!("{} {}", s.label(), r.counts.of(s));
        p.text(x + 11.0, top + 11.0, 9.0, Typeface::Sans, &label);
        x += 24.0 + label.chars().count() as f32 * 4.3;
    }
}

/// The hole map to scale in the states' colours, with a scale bar.
fn hole_map(page: &mut pdf::Page, r: &WeldReport, (x, y, w, h): (f32, f32, f32, f32)) {
    if r.holes.is_empty() || h < 50.0 {
        return;
    }
    let (mut x0, mut y0, mut x1, mut y1) = (f64::MAX, f64::MAX, f64::MIN, f64::MIN);
    for hole in &r.holes {
        let rad = hole.diameter_mm / 2.0;
        x0 = x0.min(hole.x_mm - rad);
        y0 = y0.min(hole.y_mm - rad);
        x1 = x1.max(hole.x_mm + rad);
        y1 = y1.max(hole.y_mm + rad);
    }
    let map = ScaleMap::fit(((x0, y0), (x1, y1)), (x, y, w, h - 14.0));
    let radius = |d: f64| map.len(d / 2.0).max(0.8);
    for s in HoleState::ALL {
        let circles = r
            .holes
            .iter()
            .filter(|hole| hole.state == s)
            .map(|hole| {
                let (px, py) = map.to_page(hole.x_mm, hole.y_mm);
                (px, py, radius(hole.diameter_mm))
            })
            .collect();
        let outline = (Color::GREY, (map.len(0.4)).clamp(0.1, 0.5));
        page.circles(circles, Some(s.color()), Some(outline));
    }
    // Hole ids where they fit inside the holes.
    let size = |hole: &HoleRow| {
        let chars = hole.id.chars().count().max(2) as f32;
        (2.0 * radius(hole.diameter_mm) * 0.8 / (chars * pdf::MONO_ADVANCE)).min(7.0)
    };
    if r.holes.iter().all(|hole| size(hole) >= 3.0) {
        for hole in &r.holes {
            let (px, py) = map.to_page(hole.x_mm, hole.y_mm);
            let s = size(hole);
            let half = hole.id.chars().count() as f32 * s * pdf::MONO_ADVANCE / 2.0;
            page.text(px - half, py + s * 0.35, s, Typeface::Mono, &hole.id);
        }
    }
    let bar_y = y + h - 2.0;
    map.draw_bar(page, x, bar_y, w / 4.0);
    page.text(
        x + w / 2.0,
        bar_y + 2.5,
        7.0,
        Typeface::Sans,
        &format!(
            "hole map to scale, 1 : {} on A4 (plate frame, x right, y up)",
            ratio_text(map.ratio())
        ),
    );
}

/// A scale's denominator, to two significant digits or more.
fn ratio_text(n: f64) -> String {
    if n < 10.0 {
        format!("{n:.1}")
    } else {
        format!("{n:.0}")
    }
}

/// Every hole, one row each, in sequence order (the column header on every page).
fn table(doc: &mut Document, r: &WeldReport) {
    const SIZE: f32 = 7.0;
    let cols = |c: [&str; 13]| {
        format!(
            "{:>6} {:<8} {:<7} {:>5} {:>7} {:>6} {:>6} {:>6} {:>5} {:<4} {:<24} {:<7} {}",
            c[0], c[1], c[2], c[3], c[4], c[5], c[6], c[7], c[8], c[9], c[10], c[11], c[12]
        )
    };
    let head = cols([
        "seq",
        "id",
        "state",
        "welds",
        "dist mm",
        "σ mm",
        "work°",
        "stand",
        "arc s",
        "proc",
        "first weld (UTC)",
        "scheme",
        "why",
    ]);
    let mut flow = Flow::new(doc, MARGIN);
    flow.line(11.0, Typeface::Sans, "Holes in welding sequence");
    flow.line(SIZE, Typeface::Mono, &head);
    let f = |v: Option<f64>| v.map_or("—".to_owned(), |v| format!("{v:.2}"));
    let mut rows: Vec<(String, Color)> = r
        .holes
        .iter()
        .map(|h| {
            let color = match (h.state, h.within_procedure) {
                (HoleState::WeldedTwice, _) => HoleState::WeldedTwice.color(),
                (_, Some(false)) => OUTSIDE_PROCEDURE_TEXT,
                (HoleState::Welded | HoleState::Missing, _) => Color::BLACK,
                (HoleState::Suspect, _) => SUSPECT_TEXT,
            };
            let one = |v: Option<f64>| v.map_or("—".to_owned(), |v| format!("{v:.1}"));
            let proc = match h.within_procedure {
                Some(true) => "ok",
                Some(false) => "OUT",
                None => "",
            };
            let why = [h.why.as_deref(), h.outside_procedure.as_deref()]
                .into_iter()
                .flatten()
                .collect::<Vec<_>>()
                .join("; ");
            let row = cols([
                &h.sequence.to_string(),
                &h.id,
                h.state.word(),
                &h.welds.to_string(),
                &f(h.distance_mm),
                &f(h.sigma_mm),
                &one(h.work_angle_deg),
                &one(h.standoff_mm),
                &one(h.arc_s),
                proc,
                h.first_weld.as_deref().unwrap_or("—"),
                h.scheme.as_deref().unwrap_or(""),
                &why,
            ]);
            (row, color)
        })
        .collect();
    rows.extend(r.not_in_layout.iter().map(|(id, n)| {
        let row = cols([
            "—",
            id,
            "extra",
            &n.to_string(),
            "",
            "",
            "",
            "",
            "",
            "",
            "",
            "",
            "not in the layout",
        ]);
        (row, HoleState::WeldedTwice.color())
    }));
    for (row, color) in rows {
        let before = flow.position().0;
        let (page, top) = flow.reserve(SIZE * 1.3);
        let x = flow.margin();
        if page != before {
            flow.page().text(x, top + SIZE, SIZE, Typeface::Mono, &head);
            let (_, top) = flow.reserve(SIZE * 1.3);
            flow.page()
                .text_colored(x, top + SIZE, SIZE, Typeface::Mono, color, &row);
        } else {
            flow.page()
                .text_colored(x, top + SIZE, SIZE, Typeface::Mono, color, &row);
        }
    }
    clips(&mut flow, r);
}

/// The welds' clips, one line each: the hole, the clip's SHA-256, its file.
fn clips(flow: &mut Flow<'_>, r: &WeldReport) {
    const SIZE: f32 = 7.0;
    let clips: Vec<(&str, &ClipRef)> = r
        .holes
        .iter()
        .flat_map(|h| h.clips.iter().map(move |c| (h.id.as_str(), c)))
        .collect();
    if clips.is_empty() {
        return;
    }
    flow.gap(10.0);
    flow.line(11.0, Typeface::Sans, "Weld clips (SHA-256, file)");
    for (id, c) in clips {
        let text = format!("{id:<8} {} {}", c.sha256, c.file);
        flow.paragraph(SIZE, Typeface::Mono, Color::BLACK, &text, "         ");
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn weld(hole: &str, distance_mm: f64, sigma_mm: f64) -> WeldRecord {
        crate::layout::journal::RecordContext::default().weld_record(
            crate::layout::journal::WeldFacts {
                hole_id: hole.into(),
                station_time: std::time::Duration::ZERO,
                layout: None,
                station: "sim".into(),
                calibrations: Vec::new(),
                tip_in_plate_mm: [0.0; 3],
                tip_in_cam_mm: [0.0, 0.0, 1200.0],
                distance_mm,
                sigma_mm,
                scheme: crate::kinds::Scheme::Ylgs,
                unverified: false,
            },
        )
    }

    #[test]
    fn states_follow_the_welds() {
        let layout = crate::layout::generate::circular_rings(1, 45.0, 19.0);
        let p = ReportParams::default();
        let records = vec![
            weld("1", 0.5, 0.3),
            weld("2", 0.5, 0.3),
            weld("2", 0.7, 0.3),
            weld("3", 5.0, 0.3),
            weld("4", 0.2, 2.5),
            weld("99", 0.1, 0.1),
        ];
        let r = analyse(&layout, &records, p);
        let states: Vec<HoleState> = r.holes.iter().map(|h| h.state).collect();
        use HoleState::*;
        assert_eq!(
            states,
            [
                Welded,
                WeldedTwice,
                Suspect,
                Suspect,
                Missing,
                Missing,
                Missing
            ]
        );
        assert_eq!(
            (
                r.counts.welded,
                r.counts.missing,
                r.counts.welded_twice,
                r.counts.suspect
            ),
            (1, 3, 1, 2)
        );
        assert_eq!(r.not_in_layout, vec![("99".to_owned(), 1)]);
        assert!(
            r.holes[2]
                .why
                .as_deref()
                .unwrap()
                .contains("5.0 mm off centre")
        );
        assert!(r.holes[3].why.as_deref().unwrap().contains("σ 2.50 mm"));
        let csv = String::from_utf8(csv(&r).unwrap()).unwrap();
        assert_eq!(csv.lines().count(), 1 + 7 + 1);
        assert!(
            csv.lines()
                .nth(2)
                .unwrap()
                .starts_with("1,2,45.000,0.000,19.000,twice,2,")
        );
        assert!(csv.lines().last().unwrap().contains(",99,"));
        let bytes = pdf(&r).unwrap();
        assert!(bytes.starts_with(b"%PDF-"));
    }
}
