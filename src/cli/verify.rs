//! `ylgs calibrate verify`: the daily verification (`engine::verify`) on
//! the configured station, its result printed (or as JSON) and appended to
//! the weld journal as a chained `verification` record.

use std::path::PathBuf;

use anyhow::Context;
use clap::Args;

use super::station_setup::{CliTechnician, StationArgs, config_of, open_station};
use crate::calibration::jobs::Technician;
use crate::calibration::set::CalibrationSet;
use crate::engine::verify::{self, VerifyInputs, VerifyPlan};

/// `ylgs calibrate verify`.
#[derive(Debug, Args)]
pub struct VerifyArgs {
    /// Holes to check (2–64), spread over the sheet.
    #[arg(long, default_value_t = 8)]
    pub holes: usize,
    /// Range readings per point (median), 1–200.
    #[arg(long, default_value_t = 60)]
    pub shots: usize,
    /// The tolerance in predicted σ (1–10).
    #[arg(long, default_value_t = 3.0)]
    pub k_sigma: f64,
    /// Append the result to this weld journal (default: the station
    /// file's `[verification] journal`; none: not recorded).
    #[arg(long)]
    pub journal: Option<PathBuf>,
    /// Who ran the check, recorded with it.
    #[arg(long)]
    pub operator: Option<String>,
    /// Print the result as one JSON object (`pass`, `tolerance_mm`,
    /// `rms_mm`, `worst`, `points`, `missed`, `journal`).
    #[arg(long)]
    pub json: bool,
    #[command(flatten)]
    pub station: StationArgs,
}

/// Runs the check, prints it, records it; a FAIL exits 1.
pub fn run(a: &VerifyArgs) -> anyhow::Result<()> {
    if !(1..=200).contains(&a.shots) {
        anyhow::bail!(
            "--shots: expected 1–200 readings per point, found {}",
            a.shots
        );
    }
    if !(a.k_sigma >= 1.0 && a.k_sigma <= 10.0) {
        anyhow::bail!("--k-sigma: expected 1–10, found {}", a.k_sigma);
    }
    if !(2..=64).contains(&a.holes) {
        anyhow::bail!("--holes: expected 2–64, found {}", a.holes);
    }
    let config = config_of(&a.station)?;
    let cal = CalibrationSet::load(&a.station.calib_dir, &config);
    verify::ready(&cal, &a.station.calib_dir)?;
    let journal_path = a.journal.clone().or(config.verification.journal.clone());
    let mut layout = config.plate.layout.build();
    layout.source = Some(layout.identity());
    // The journal is opened first: a journal of another layout is refused
    // before the station moves.
    let mut journal = match &journal_path {
        Some(p) => Some(super::journal::open_for(p, &layout)?),
        None => None,
    };
    let mut opened = open_station(&config)?;
    CliTechnician::new(&opened, &config)
        .clear_plate()
        .context("the plate's view must be clear")?;
    let inputs = VerifyInputs {
        config: &config,
        cal: &cal,
        layout: &layout,
    };
    let plan = VerifyPlan {
        holes: a.holes,
        shots: a.shots,
        k_sigma: a.k_sigma,
        ..VerifyPlan::default()
    };
    let mut bar = super::progress::Progress::new("verify");
    let mut progress = |stage: &str, i: usize, n: usize| bar.update(stage, i, n);
    let result = verify::run(&mut opened.station, &inputs, &plan, &mut progress)?;
    drop(bar);
    let recorded = match journal.as_mut() {
        Some(j) => {
            let appended = j.append_verification(result.record(&inputs, a.operator.clone()))?;
            Some((j.path().to_path_buf(), appended.seq))
        }
        None => None,
    };
    print(a, &result, recorded.as_ref())?;
    if result.pass {
        Ok(())
    } else {
        Err(super::journal::ExitWith {
            code: 1,
            message: result.reason.clone().unwrap_or_else(|| "FAIL".into()),
            printed: !a.json,
        }
        .into())
    }
}

fn print(
    a: &VerifyArgs,
    result: &verify::Verification,
    recorded: Option<&(PathBuf, u64)>,
) -> anyhow::Result<()> {
    let mut v = serde_json::to_value(result)?;
    v["worst"] = match &result.worst {
        Some((hole, mm)) => serde_json::json!({ "hole_id": hole, "residual_mm": mm }),
        None => serde_json::Value::Null,
    };
    v["journal"] = recorded.map_or(
        serde_json::Value::Null,
        |(p, seq)| serde_json::json!({ "file": p.display().to_string(), "seq": seq }),
    );
    if recorded.is_none() {
        eprintln!(
            "note: no journal (--journal FILE or the station file's [verification] journal): \
             the result is not recorded"
        );
    }
    super::print_json_or(a.json, &v, || {
        for line in result.lines() {
            println!("{line}");
        }
        println!("{}", if result.pass { "PASS" } else { "FAIL" });
        if let Some((p, seq)) = recorded {
            println!("recorded in {} (line {seq})", p.display());
        }
    })
}
