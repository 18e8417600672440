//! `ylgs eval --stations N --first-seed S`: N simulated stations with
//! consecutive seeds, each calibrated with the full chain into its own
//! folder (as a technician would: `ylgs calibrate camera|range|galvo|plate|tool`),
//! each evaluated; per station, the median and the worst.

use std::path::{Path, PathBuf};
use std::process::Command;

use anyhow::Context;

use super::progress::Progress;
use crate::calibration::set::CalibrationSet;
use crate::config::StationConfig;
use crate::eval::tables::{self, EvalParams, EvalReport};

/// The calibration chain on the simulated station, in order: (the file it
/// writes, `ylgs calibrate` arguments), as `scripts/calibrate-sim.sh` runs it.
pub const CHAIN: [(&str, &[&str]); 5] = [
    (
        "camera.yaml",
        &[
            "camera",
            "--sim",
            "--views",
            "24",
            "--board",
            "13x7",
            "--square-mm",
            "40",
        ],
    ),
    ("range.toml", &["range"]),
    ("galvo.toml", &["galvo"]),
    ("plate.toml", &["plate"]),
    ("tool.toml", &["tool"]),
];

/// What to run.
pub struct StationsPlan<'a> {
    /// Stations to build.
    pub stations: u64,
    /// The first station's seed.
    pub first_seed: u64,
    /// Where each station's file and calibrations go.
    pub work_dir: &'a Path,
    /// The station every one is made from (its seed replaced).
    pub base: &'a StationConfig,
    /// The evaluation of each (its seed replaced).
    pub params: EvalParams,
}

/// Writes station `seed`'s file and calibrates it (steps whose file is
/// already there are kept, so an interrupted run goes on where it stopped).
fn calibrate_station(
    base: &StationConfig,
    seed: u64,
    dir: &Path,
) -> anyhow::Result<(StationConfig, PathBuf)> {
    let mut config = base.clone();
    config.sim.seed = seed;
    config.name = format!("simulated station, seed {seed}");
    let calib = dir.join("calib");
    std::fs::create_dir_all(&calib)
        .with_context(|| format!("cannot create {}", calib.display()))?;
    let station_file = dir.join("station.toml");
    let text = toml::to_string_pretty(&config).context("cannot write the station file")?;
    crate::util::write_atomic(&station_file, text.as_bytes())
        .with_context(|| format!("cannot write {}", station_file.display()))?;
    let exe = std::env::current_exe().context("cannot find the ylgs executable")?;
    for (file, args) in CHAIN {
        if calib.join(file).exists() {
            continue;
        }
        let out = Command::new(&exe)
            .arg("calibrate")
            .args(args)
            .arg("--station")
            .arg(&station_file)
            .arg("--calib-dir")
            .arg(&calib)
            .arg("--save")
            .output()
            .with_context(|| format!("cannot run {}", exe.display()))?;
        if !out.status.success() {
            let why = String::from_utf8_lossy(&out.stderr);
            anyhow::bail!(
                "station seed {seed}: `ylgs calibrate {}` failed: {}",
                args.first().unwrap_or(&""),
                why.lines().last().unwrap_or("no message")
            );
        }
    }
    Ok((config, calib))
}

/// One station's result.
#[derive(serde::Serialize)]
struct StationResult {
    seed: u64,
    #[serde(flatten)]
    report: EvalReport,
}

/// Runs the plan and prints per station, the median and the worst.
pub fn run(plan: StationsPlan<'_>, json: bool) -> anyhow::Result<()> {
    let mut results = Vec::new();
    let started = std::time::Instant::now();
    let mut bar = Progress::new("eval stations");
    for k in 0..plan.stations {
        let seed = plan.first_seed + k;
        bar.update(
            &format!("calibrating station seed {seed}"),
            k as usize,
            plan.stations as usize,
        );
        let dir = plan.work_dir.join(format!("seed-{seed}"));
        let (config, calib) = calibrate_station(plan.base, seed, &dir)?;
        let cal = CalibrationSet::load(&calib, &config);
        if let Some(gap) = cal.status().uncalibrated.first() {
            anyhow::bail!(
                "station seed {seed}: {} is not calibrated ({})",
                gap.name,
                gap.reason
            );
        }
        let params = EvalParams {
            seed,
            ..plan.params.clone()
        };
        let stage = format!("evaluating station seed {seed}");
        let report = tables::run(&config, &cal, &params, &mut |i, n| {
            bar.update(&stage, i, n);
        })?;
        results.push(StationResult { seed, report });
    }
    drop(bar);
    let summary = summarize(&results);
    if json {
        let median = summary.median.and_then(|i| results.get(i));
        let v = serde_json::json!({
            "stations": results,
            "schemes": median.map(|m| &m.report.schemes),
            "median_seed": median.map(|m| m.seed),
            "summary": summary.per_scheme,
            "protocol": plan.params.protocol.name(),
            "seconds": started.elapsed().as_secs_f64(),
        });
        println!("{}", serde_json::to_string_pretty(&v)?);
    } else {
        print!("{}", markdown(&results, &summary));
        println!(
            "{} stations in {:.0} s",
            results.len(),
            started.elapsed().as_secs_f64()
        );
    }
    Ok(())
}

/// The median and the worst over the stations, per scheme.
struct Summary {
    /// The station whose YLGS RMSE is the median one (index into the results).
    median: Option<usize>,
    per_scheme: serde_json::Map<String, serde_json::Value>,
}

fn median(mut v: Vec<f64>) -> f64 {
    v.retain(|x| x.is_finite());
    crate::geometry::metrics::median(&mut v).unwrap_or(f64::NAN)
}

fn summarize(results: &[StationResult]) -> Summary {
    let mut per_scheme = serde_json::Map::new();
    let names: Vec<&'static str> = crate::engine::pipeline::Scheme::ALL
        .iter()
        .map(|s| s.name())
        .collect();
    for name in &names {
        let rmse: Vec<f64> = results
            .iter()
            .filter_map(|r| r.report.schemes.get(name).map(|t| t.avg_rmse_mm))
            .collect();
        let nees: Vec<f64> = results
            .iter()
            .filter_map(|r| r.report.schemes.get(name)?.consistency.map(|c| c.nees_mean))
            .collect();
        let w2: Vec<f64> = results
            .iter()
            .filter_map(|r| {
                r.report
                    .schemes
                    .get(name)?
                    .consistency
                    .map(|c| c.within_2sigma)
            })
            .collect();
        per_scheme.insert(
            (*name).to_owned(),
            serde_json::json!({
                "median_rmse_mm": median(rmse.clone()),
                "worst_rmse_mm": rmse.iter().copied().fold(f64::NAN, f64::max),
                "median_nees": median(nees),
                "within_2sigma_range": [
                    w2.iter().copied().fold(f64::NAN, f64::min),
                    w2.iter().copied().fold(f64::NAN, f64::max),
                ],
            }),
        );
    }
    let mut order: Vec<(usize, f64)> = results
        .iter()
        .enumerate()
        .filter_map(|(i, r)| Some((i, r.report.schemes.get("ylgs")?.avg_rmse_mm)))
        .collect();
    order.sort_by(|a, b| a.1.total_cmp(&b.1));
    Summary {
        median: order.get(order.len().saturating_sub(1) / 2).map(|p| p.0),
        per_scheme,
    }
}

fn markdown(results: &[StationResult], summary: &Summary) -> String {
    let names = ["ylgs", "fused", "ylgs_paper_formula", "aruco", "color"];
    let mut s = String::from("| seed |");
    for n in names {
        s += &format!(" {n} RMSE (mm) |");
    }
    s += " ylgs within 2σ | ylgs NEES |\n| --- |";
    s += &" --- |".repeat(names.len() + 2);
    s += "\n";
    for r in results {
        s += &format!("| {} |", r.seed);
        for n in names {
            match r.report.schemes.get(n) {
                Some(t) => s += &format!(" {:.2} |", t.avg_rmse_mm),
                None => s += " |",
            }
        }
        match r.report.schemes.get("ylgs").and_then(|t| t.consistency) {
            Some(c) => s += &format!(" {:.2} | {:.2} |\n", c.within_2sigma, c.nees_mean),
            None => s += " | |\n",
        }
    }
    for (label, key) in [("median", "median_rmse_mm"), ("worst", "worst_rmse_mm")] {
        s += &format!("| **{label}** |");
        for n in names {
            let v = summary.per_scheme.get(n).and_then(|v| v[key].as_f64());
            match v {
                Some(v) => s += &format!(" {v:.2} |"),
                None => s += " |",
            }
        }
        s += " | |\n";
    }
    s
}
