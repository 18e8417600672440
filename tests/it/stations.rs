//! Issue 28's reduced two-station check: two simulated stations other
//! than the default (realism on, as shipped), each calibrated by the CLI
//! chain into its own folder and evaluated in the lab and under the arc.
//! Per station YLGS is the most accurate scheme; over both, its σ
//! describes its errors (the consistency figures of `ylgs eval --json`).
//!
//! Why pooled: the calibrations' error is one draw per station and
//! dominates a filtered estimate's covariance, so one station's NEES
//! scatters like a χ² of few degrees of freedom about 3 even when every σ
//! is right (docs/RESULTS.md). The bounds catch a σ that is wrong by a
//! factor of about two, not one station's draw: measured after the
//! review of issue 28's third round, seed 7 gave YLGS 0.70 mm, NEES 3.88
//! (within 2σ 0.67) and seed 8 0.68 mm, NEES 4.90 (within 2σ 0.44).

use crate::support;

/// The stations (seeds) checked: neither is the default station (seed 1).
const SEEDS: [u64; 2] = [7, 8];

/// One station calibrated and evaluated: its `ylgs eval --json`.
fn evaluate(seed: u64) -> serde_json::Value {
    let dir = support::tmp_dir(&format!("station-{seed}"));
    std::fs::remove_dir_all(&dir).ok();
    std::fs::create_dir_all(&dir).unwrap();
    let station = dir.join("sim-station.toml");
    let text = std::fs::read_to_string(support::repo("calib/sim-station.toml")).unwrap();
    let text: String = text
        .lines()
        .map(|l| {
            if l.starts_with("seed = ") {
                format!("seed = {seed}\n")
            } else {
                format!("{l}\n")
            }
        })
        .collect();
    assert!(
        text.contains(&format!("seed = {seed}\n")),
        "no [sim] seed line"
    );
    std::fs::write(&station, text).unwrap();
    for (_, step) in support::CHAIN {
        support::run_json(
            support::ylgs()
                .arg("calibrate")
                .args(step)
                .arg("--station")
                .arg(&station)
                .arg("--calib-dir")
                .arg(&dir)
                .args(["--save", "--json"]),
        );
    }
    support::run_json(
        support::ylgs()
            .args(["eval", "--reps", "1", "--conditions", "lab,arc"])
            .args(["--distances", "0.9,1.2,1.5", "--json"])
            .arg("--station")
            .arg(&station)
            .arg("--calib-dir")
            .arg(&dir),
    )
}

#[test]
#[ignore = "end-to-end: make test runs it"]
fn two_other_stations_are_accurate_and_their_sigma_is_honest() {
    let mut pooled = (0.0, 0.0, 0.0);
    for seed in SEEDS {
        let v = evaluate(seed);
        assert_eq!(v["seed"], seed, "the evaluation simulated another station");
        let ylgs = &v["schemes"]["ylgs"];
        let rmse = |s: &str| v["schemes"][s]["avg_rmse_mm"].as_f64().unwrap();
        let (nees, within, n) = (
            ylgs["nees_mean"].as_f64().unwrap(),
            ylgs["within_2sigma"].as_f64().unwrap(),
            ylgs["nees_n"].as_f64().unwrap(),
        );
        eprintln!(
            "seed {seed}: YLGS {:.2} mm (fused {:.2}, ArUco {:.2}, colour {:.2}, paper formula {:.2}), NEES {nees:.2}, within 2σ {within:.2} over {n} trials",
            rmse("ylgs"),
            rmse("fused"),
            rmse("aruco"),
            rmse("color"),
            rmse("ylgs_paper_formula")
        );
        assert!(rmse("ylgs") <= 1.2, "seed {seed}: YLGS {} mm", rmse("ylgs"));
        for other in ["fused", "aruco", "color", "ylgs_paper_formula"] {
            assert!(
                rmse("ylgs") < rmse(other),
                "seed {seed}: YLGS {} mm against {other} {} mm",
                rmse("ylgs"),
                rmse(other)
            );
        }
        assert!(
            (0.4..=10.0).contains(&nees),
            "seed {seed}: YLGS NEES {nees}: its σ is wrong by a factor"
        );
        pooled.0 += nees * n;
        pooled.1 += within * n;
        pooled.2 += n;
    }
    let (nees, within) = (pooled.0 / pooled.2, pooled.1 / pooled.2);
    assert!(
        (1.2..=6.5).contains(&nees),
        "YLGS NEES over both stations {nees} (3 for an honest σ)"
    );
    assert!(
        (0.3..=0.97).contains(&within),
        "YLGS within 2σ over both stations {within} (0.74 for an honest σ)"
    );
}
