//! Layout CSV import and export (the `csv` crate). Import accepts `,` `;` or
//! tab (sniffed from the header), a UTF-8 BOM, `#` comment lines and blank
//! lines; header aliases in any case; units from a header suffix (`x_mm`,
//! `x [in]`, …). Every problem names the file, line and column.

use std::collections::HashMap;
use std::path::Path;

use serde::Serialize;

use super::{Hole, Layout};

/// One problem found in a layout file: 1-based line and column (the column
/// is absent when the problem concerns a whole line or the file).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct LayoutIssue {
    /// 1-based line (0 when the file could not be read).
    pub line: usize,
    /// 1-based column, when the problem is in one field.
    pub column: Option<usize>,
    /// What is wrong and what was expected.
    pub message: String,
}

/// The outcome of reading a layout file.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct LayoutCheck {
    /// Holes read (0 when the file has errors).
    pub holes: usize,
    /// Problems that stop the import.
    pub errors: Vec<LayoutIssue>,
    /// Problems the import goes on with (overlapping holes, no diameters).
    pub warnings: Vec<LayoutIssue>,
}

/// A layout file could not be imported.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{path}: {}", first_issue(.errors))]
pub struct LayoutError {
    /// The layout file.
    pub path: String,
    /// Every error found.
    pub errors: Vec<LayoutIssue>,
}

fn first_issue(errors: &[LayoutIssue]) -> String {
    match errors.first() {
        Some(e) => match e.column {
            Some(c) => format!("line {}, column {}: {}", e.line, c, e.message),
            // Line 0: the file itself (it could not be read).
            None if e.line == 0 => e.message.clone(),
            None => format!("line {}: {}", e.line, e.message),
        },
        None => "unknown problem".to_owned(),
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Field {
    Id,
    X,
    Y,
    Diameter,
    Row,
    Col,
    Sequence,
}

/// What is wrong with one header or cell of a layout file (the line and
/// column are added where it is reported).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
enum CellProblem {
    #[error("unknown unit {unit:?} in header {header:?} (expected mm, cm, m or in)")]
    UnknownUnit { unit: String, header: String },
    #[error("expected a number, found {0:?}")]
    NotANumber(String),
    #[error("expected a finite number, found {0:?}")]
    NotFinite(String),
    #[error("expected a whole number, found {0:?}")]
    NotWhole(String),
    #[error("the hole id is empty")]
    EmptyId,
    #[error("expected a positive diameter, found {0:?}")]
    NotPositive(String),
}

/// Splits a header such as `X [mm]`, `x_in` or `Dia (mm)` into a field and a
/// unit factor to millimetres.
fn parse_header(raw: &str) -> Result<Option<(Field, f64)>, CellProblem> {
    let h = raw.trim().to_ascii_lowercase();
    let (name, unit) = if let Some(i) = h.find(['[', '(']) {
        let unit = h[i + 1..].trim_end_matches([']', ')']).trim().to_owned();
        (h[..i].trim().to_owned(), Some(unit))
    } else if let Some((n, u)) = h.rsplit_once('_')
        && matches!(u, "mm" | "in" | "inch" | "cm" | "m")
    {
        (n.to_owned(), Some(u.to_owned()))
    } else {
        (h.clone(), None)
    };
    let field = match name.as_str() {
        "id" | "index" | "hole" | "no" => Field::Id,
        "x" => Field::X,
        "y" => Field::Y,
        "diameter" | "dia" => Field::Diameter,
        "row" => Field::Row,
        "col" | "column" => Field::Col,
        "sequence" | "seq" => Field::Sequence,
        _ => return Ok(None),
    };
    let factor = match unit.as_deref() {
        None | Some("mm") => 1.0,
        Some("in" | "inch") => 25.4,
        Some("cm") => 10.0,
        Some("m") => 1000.0,
        Some(u) => {
            return Err(CellProblem::UnknownUnit {
                unit: u.to_owned(),
                header: raw.to_owned(),
            });
        }
    };
    Ok(Some((field, factor)))
}

/// Reads and checks a layout file.
pub fn read_layout(path: &Path) -> Result<(Layout, Vec<LayoutIssue>), LayoutError> {
    let display = path.display().to_string();
    let bytes = std::fs::read(path).map_err(|e| LayoutError {
        path: display.clone(),
        errors: vec![LayoutIssue {
            line: 0,
            column: None,
            message: format!("cannot read the file: {e}", e = crate::util::Chain(&e)),
        }],
    })?;
    let source = crate::util::FileIdentity::of_bytes(display.clone(), &bytes);
    let text = String::from_utf8(bytes).map_err(|e| LayoutError {
        path: display.clone(),
        errors: vec![LayoutIssue {
            line: line_of_offset_bytes(e.as_bytes(), e.utf8_error().valid_up_to()),
            column: None,
            message: "the file is not UTF-8 text".to_owned(),
        }],
    })?;
    let name = path
        .file_stem()
        .map_or_else(|| display.clone(), |s| s.to_string_lossy().into_owned());
    let (mut layout, warnings) = parse_layout(&text, &name).map_err(|errors| LayoutError {
        path: display,
        errors,
    })?;
    layout.source = Some(source);
    Ok((layout, warnings))
}

fn line_of_offset_bytes(b: &[u8], offset: usize) -> usize {
    1 + b[..offset.min(b.len())]
        .iter()
        .filter(|&&c| c == b'\n')
        .count()
}

/// The layout columns found in the header: column index (0-based) to field
/// and unit factor to millimetres.
type Columns = HashMap<usize, (Field, f64)>;

/// One accepted hole row: the hole, its 1-based line and its `sequence`
/// value when the file has one.
type HoleRow = (Hole, usize, Option<i64>);

/// The values read from one data row, before the hole is built.
#[derive(Default)]
struct RowValues {
    id: Option<String>,
    x: Option<f64>,
    y: Option<f64>,
    diameter: Option<f64>,
    row: Option<i64>,
    col: Option<i64>,
    sequence: Option<i64>,
}

fn issue(line: usize, column: Option<usize>, message: String) -> LayoutIssue {
    LayoutIssue {
        line,
        column,
        message,
    }
}

/// The 1-based column of a field, if the header has it.
fn column_of(columns: &Columns, field: Field) -> Option<usize> {
    columns
        .iter()
        .find(|(_, (f, _))| *f == field)
        .map(|(i, _)| i + 1)
}

/// The delimiter of a header line: whichever of `,` `;` and tab it has most.
fn sniff_delimiter(header_line: &str) -> u8 {
    [b',', b';', b'\t']
        .into_iter()
        .max_by_key(|d| header_line.bytes().filter(|b| b == d).count())
        .unwrap_or(b',')
}

/// Reads the header record into columns; a repeated or badly-unitted
/// column, or a missing x or y column, is pushed onto `errors`.
fn read_header(
    record: &csv::StringRecord,
    line: usize,
    header_no: usize,
    errors: &mut Vec<LayoutIssue>,
) -> Columns {
    let mut columns = Columns::new();
    for (i, h) in record.iter().enumerate() {
        match parse_header(h) {
            Ok(Some((f, factor))) => {
                if let Some(prev) = column_of(&columns, f) {
                    errors.push(issue(
                        line,
                        Some(i + 1),
                        format!("column {h:?} repeats column {prev}"),
                    ));
                } else {
                    columns.insert(i, (f, factor));
                }
            }
            Ok(None) => {}
            Err(m) => errors.push(issue(line, Some(i + 1), m.to_string())),
        }
    }
    for (f, n) in [(Field::X, "x"), (Field::Y, "y")] {
        if column_of(&columns, f).is_none() {
            errors.push(issue(
                header_no,
                None,
                format!(
                    "no {n} column in the header (expected a column named {n}, {n}_mm or {n} [in])"
                ),
            ));
        }
    }
    columns
}

/// The name of a field in error messages.
fn field_name(field: Field) -> &'static str {
    match field {
        Field::Id => "id",
        Field::X => "x",
        Field::Y => "y",
        Field::Diameter => "diameter",
        Field::Row => "row",
        Field::Col => "col",
        Field::Sequence => "sequence",
    }
}

/// Reads one cell into `values`; the problem with it, if any.
fn read_cell(
    field: Field,
    factor: f64,
    value: &str,
    values: &mut RowValues,
) -> Option<CellProblem> {
    let number = |v: &str| -> Result<f64, CellProblem> {
        let n: f64 = v
            .parse()
            .map_err(|_| CellProblem::NotANumber(v.to_owned()))?;
        if n.is_finite() {
            Ok(n * factor)
        } else {
            Err(CellProblem::NotFinite(v.to_owned()))
        }
    };
    let whole = |v: &str| -> Result<i64, CellProblem> {
        v.parse().map_err(|_| CellProblem::NotWhole(v.to_owned()))
    };
    let res = match field {
        Field::Id => {
            if value.is_empty() {
                Err(CellProblem::EmptyId)
            } else {
                values.id = Some(value.to_owned());
                Ok(())
            }
        }
        Field::X => number(value).map(|v| values.x = Some(v)),
        Field::Y => number(value).map(|v| values.y = Some(v)),
        Field::Diameter if value.is_empty() => Ok(()),
        Field::Diameter => number(value).and_then(|v| {
            if v > 0.0 {
                values.diameter = Some(v);
                Ok(())
            } else {
                Err(CellProblem::NotPositive(value.to_owned()))
            }
        }),
        Field::Row if value.is_empty() => Ok(()),
        Field::Row => whole(value).map(|v| values.row = Some(v)),
        Field::Col if value.is_empty() => Ok(()),
        Field::Col => whole(value).map(|v| values.col = Some(v)),
        Field::Sequence => whole(value).map(|v| values.sequence = Some(v)),
    };
    res.err()
}

/// Reads one data row; `None` (with every bad cell pushed onto `errors`)
/// when any cell is bad.
fn read_row(
    record: &csv::StringRecord,
    line: usize,
    columns: &Columns,
    errors: &mut Vec<LayoutIssue>,
) -> Option<RowValues> {
    let mut values = RowValues::default();
    let mut bad = false;
    for (i, value) in record.iter().enumerate() {
        let Some(&(field, factor)) = columns.get(&i) else {
            continue;
        };
        if let Some(m) = read_cell(field, factor, value, &mut values) {
            let name = field_name(field);
            errors.push(issue(line, Some(i + 1), format!("{name}: {m}")));
            bad = true;
        }
    }
    (!bad).then_some(values)
}

/// Pushes an error for every hole whose `sequence` repeats an earlier one.
fn check_sequences(holes: &[HoleRow], columns: &Columns, errors: &mut Vec<LayoutIssue>) {
    let mut by_seq: HashMap<i64, usize> = HashMap::new();
    for (_, line, seq) in holes {
        if let Some(s) = seq
            && let Some(first) = by_seq.insert(*s, *line)
        {
            errors.push(issue(
                *line,
                column_of(columns, Field::Sequence),
                format!("sequence {s} repeats line {first}"),
            ));
        }
    }
}

/// The layout from checked rows (in `sequence` order when the file has
/// one, else file order) and its warnings.
fn build_layout(
    name: &str,
    mut holes: Vec<HoleRow>,
    has_seq: bool,
    header_no: usize,
) -> (Layout, Vec<LayoutIssue>) {
    if has_seq {
        holes.sort_by_key(|(_, _, s)| s.unwrap_or(i64::MAX));
    }
    let lines: Vec<usize> = holes.iter().map(|(_, l, _)| *l).collect();
    let mut layout = Layout {
        name: name.to_owned(),
        holes: holes.into_iter().map(|(h, _, _)| h).collect(),
        source: None,
    };
    for (i, h) in layout.holes.iter_mut().enumerate() {
        h.sequence = i;
    }
    let mut warnings = overlap_warnings(&layout, &lines);
    if layout.holes.iter().all(|h| h.diameter_mm == 0.0) {
        warnings.insert(
            0,
            issue(
                header_no,
                None,
                "no diameter column: holes are matched as points (gate = tolerance)".into(),
            ),
        );
    }
    (layout, warnings)
}

/// Parses layout CSV text; on success returns the layout and its warnings,
/// otherwise every error found.
pub fn parse_layout(
    text: &str,
    name: &str,
) -> Result<(Layout, Vec<LayoutIssue>), Vec<LayoutIssue>> {
    let text = text.strip_prefix('\u{feff}').unwrap_or(text);
    // The header: the first line that is neither blank nor a comment.
    let Some((header_idx, header_line)) = text
        .lines()
        .enumerate()
        .find(|(_, l)| !l.trim().is_empty() && !l.trim_start().starts_with('#'))
    else {
        return Err(vec![issue(
            1,
            None,
            "the layout is empty: no header and no holes".into(),
        )]);
    };
    let header_no = header_idx + 1;
    let mut reader = csv::ReaderBuilder::new()
        .delimiter(sniff_delimiter(header_line))
        .comment(Some(b'#'))
        .has_headers(false)
        .flexible(true)
        .trim(csv::Trim::All)
        .from_reader(text.as_bytes());
    let mut errors = Vec::new();
    let mut header: Option<(Columns, usize)> = None;
    let mut holes: Vec<HoleRow> = Vec::new();
    let mut seen: HashMap<String, usize> = HashMap::new();
    let mut record = csv::StringRecord::new();
    loop {
        match reader.read_record(&mut record) {
            Ok(false) => break,
            Ok(true) => {}
            Err(e) => {
                let line = e.position().map_or(0, |p| p.line() as usize);
                errors.push(issue(
                    line,
                    None,
                    format!("unreadable CSV: {e}", e = crate::util::Chain(&e)),
                ));
                continue;
            }
        }
        let line = record.position().map_or(0, |p| p.line() as usize);
        if record.iter().all(str::is_empty) {
            continue;
        }
        let Some((columns, header_len)) = &header else {
            let columns = read_header(&record, line, header_no, &mut errors);
            if !errors.is_empty() {
                return Err(errors);
            }
            header = Some((columns, record.len()));
            continue;
        };
        if record.len() != *header_len {
            errors.push(issue(
                line,
                None,
                format!("{} fields, but the header has {header_len}", record.len()),
            ));
            continue;
        }
        let Some(values) = read_row(&record, line, columns, &mut errors) else {
            continue;
        };
        let (Some(x), Some(y)) = (values.x, values.y) else {
            continue;
        };
        let id = values.id.unwrap_or_else(|| (holes.len() + 1).to_string());
        if let Some(first) = seen.get(&id) {
            errors.push(issue(
                line,
                column_of(columns, Field::Id),
                format!("duplicate hole id {id:?} (first on line {first})"),
            ));
            continue;
        }
        seen.insert(id.clone(), line);
        let hole = Hole {
            id,
            x_mm: x,
            y_mm: y,
            diameter_mm: values.diameter.unwrap_or(0.0),
            sequence: 0,
            row: values.row,
            col: values.col,
        };
        holes.push((hole, line, values.sequence));
    }
    let Some((columns, _)) = header else {
        return Err(vec![issue(
            header_no,
            None,
            "the layout is empty: no header".into(),
        )]);
    };
    if holes.is_empty() && errors.is_empty() {
        errors.push(issue(
            header_no,
            None,
            "the layout is empty: a header but no holes".into(),
        ));
    }
    // Sequence: given (unique) or file order.
    let has_seq = column_of(&columns, Field::Sequence).is_some();
    if has_seq {
        check_sequences(&holes, &columns, &mut errors);
    }
    if !errors.is_empty() {
        errors.sort_by_key(|e| (e.line, e.column));
        return Err(errors);
    }
    Ok(build_layout(name, holes, has_seq, header_no))
}

/// Warnings for holes whose centres are closer than their mean diameter.
fn overlap_warnings(layout: &Layout, lines: &[usize]) -> Vec<LayoutIssue> {
    let index = super::index::HoleIndex::new(layout);
    let mut out = Vec::new();
    for (i, h) in layout.holes.iter().enumerate() {
        if h.diameter_mm <= 0.0 {
            continue;
        }
        for (j, d) in index.within(h.x_mm, h.y_mm, h.diameter_mm * 2.0) {
            let o = &layout.holes[j];
            if j > i && d < (h.diameter_mm + o.diameter_mm) / 2.0 {
                out.push(LayoutIssue {
                    line: lines[i].max(lines[j]),
                    column: None,
                    message: format!(
                        "hole {:?} overlaps hole {:?} (centres {d:.2} mm apart)",
                        o.id, h.id
                    ),
                });
            }
        }
    }
    out.sort_by_key(|w| w.line);
    out
}

/// Checks a file for `ylgs layout check`.
pub fn check(path: &Path) -> LayoutCheck {
    match read_layout(path) {
        Ok((layout, warnings)) => LayoutCheck {
            holes: layout.holes.len(),
            errors: Vec::new(),
            warnings,
        },
        Err(e) => LayoutCheck {
            holes: 0,
            errors: e.errors,
            warnings: Vec::new(),
        },
    }
}

/// A layout as CSV text (`id,x_mm,y_mm,diameter_mm,sequence`, its name as a
/// `#` comment first).
pub fn layout_csv(layout: &Layout) -> std::io::Result<Vec<u8>> {
    let mut w = csv::Writer::from_writer(format!("# {}\n", layout.name).into_bytes());
    let io = |e: csv::Error| std::io::Error::other(crate::util::chain(&e));
    w.write_record(["id", "x_mm", "y_mm", "diameter_mm", "sequence"])
        .map_err(io)?;
    for h in &layout.holes {
        w.write_record([
            h.id.clone(),
            format!("{:.4}", h.x_mm),
            format!("{:.4}", h.y_mm),
            format!("{:.3}", h.diameter_mm),
            h.sequence.to_string(),
        ])
        .map_err(io)?;
    }
    w.into_inner()
        .map_err(|e| std::io::Error::other(crate::util::chain(&e)))
}

/// Writes a layout as CSV, atomically.
pub fn write_layout(path: &Path, layout: &Layout) -> std::io::Result<()> {
    crate::util::write_atomic(path, &layout_csv(layout)?)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn odd_but_valid_files_import() {
        let a = "\u{feff}Hole;X [mm];Y [mm];Dia\n1;0;0;19\n2;45,5;0;19\n";
        // Semicolons with a decimal comma are not numbers: use dots.
        assert!(parse_layout(a, "a").is_err());
        let a = "\u{feff}Hole;X [mm];Y [mm];Dia\n1;0;0;19\n2;45.5;0;19\n3;0;45.5;19\n";
        let (l, w) = parse_layout(a, "a").unwrap();
        assert_eq!(l.holes.len(), 3);
        assert!(w.is_empty(), "{w:?}");
        let b = "# tube sheet 7\n\n# units: inch\nID\tx_in\ty_in\n\nA1\t1\t2\n# a comment between rows\nA2\t2\t2\n";
        let (l, w) = parse_layout(b, "b").unwrap();
        assert_eq!(l.holes.len(), 2);
        assert!((l.holes[1].x_mm - 50.8).abs() < 1e-9);
        assert_eq!(w.len(), 1); // no diameter column
    }

    #[test]
    fn errors_name_line_and_column() {
        let e = parse_layout("id,x,y\n1,0,0\n2,abc,3\n", "t").unwrap_err();
        assert_eq!(
            e[0],
            LayoutIssue {
                line: 3,
                column: Some(2),
                message: "x: expected a number, found \"abc\"".into()
            }
        );
        let e = parse_layout("# c\nid,x,y\n7,0,0\n8,1,1\n7,2,2\n", "t").unwrap_err();
        assert_eq!((e[0].line, e[0].column), (5, Some(1)));
        assert_eq!(e[0].message, "duplicate hole id \"7\" (first on line 3)");
        let e = parse_layout("id,x,z\n1,0,0\n", "t").unwrap_err();
        assert_eq!((e[0].line, e[0].column), (1, None));
        assert!(e[0].message.starts_with("no y column"), "{}", e[0].message);
        let e = parse_layout("# only comments\n\n", "t").unwrap_err();
        assert!(e[0].message.contains("empty"));
        let e = parse_layout("id,x,y\n", "t").unwrap_err();
        assert_eq!(e[0].message, "the layout is empty: a header but no holes");
        let e = parse_layout("id,x,y\n1,0\n", "t").unwrap_err();
        assert_eq!(
            e[0],
            LayoutIssue {
                line: 2,
                column: None,
                message: "2 fields, but the header has 3".into()
            }
        );
        let e = parse_layout("id,x [ft],y\n1,0,0\n", "t").unwrap_err();
        assert_eq!(e[0].column, Some(2));
    }

    #[test]
    fn overlapping_holes_warn_and_sequence_orders() {
        let (l, w) = parse_layout(
            "id,x,y,diameter,seq\na,0,0,20,2\nb,10,0,20,1\nc,100,0,20,3\n",
            "t",
        )
        .unwrap();
        assert_eq!(l.holes[0].id, "b");
        assert_eq!(w.len(), 1);
        assert_eq!(w[0].line, 3);
        assert!(w[0].message.contains("overlaps"));
    }
}
