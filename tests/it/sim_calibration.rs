//! The calibration chain on the simulated station, from the nominal values
//! in `calib/` to the simulator's hidden truth: camera → rangefinder →
//! galvo → plate → tool, each procedure driving the station's devices.

use nalgebra::UnitQuaternion;
use ylgs::calibration::galvo::{self, RasterPlan};
use ylgs::calibration::measure::Ranger;
use ylgs::calibration::plate::PlateFit;
use ylgs::calibration::plate::{self, PlateInputs, PlatePlan};
use ylgs::calibration::range::RangeCalibration;
use ylgs::calibration::{camera, range, tool};
use ylgs::config::StationConfig;
use ylgs::geometry::CameraModel;
use ylgs::geometry::TorchFrame;
use ylgs::geometry::{GalvoCodes, GalvoModel};
use ylgs::layout::Layout;
use ylgs::sim::params::TrueParameters;
use ylgs::sim::{GroundTruth, SimControl};
use ylgs::station::{self, Station};

/// The default simulated station; `YLGS_TEST_SEED` picks another hidden
/// truth (for sweeping seeds by hand; CI runs seed 1).
fn sim_config() -> StationConfig {
    let mut c = StationConfig::default_sim().unwrap();
    c.sim.realtime = false;
    if let Some(seed) = std::env::var("YLGS_TEST_SEED")
        .ok()
        .and_then(|s| s.parse().ok())
    {
        c.sim.seed = seed;
    }
    c
}

fn rot_deg(a: &UnitQuaternion<f64>, b: &UnitQuaternion<f64>) -> f64 {
    a.angle_to(b).to_degrees()
}

/// Largest distance between the beams of two models where they cross the
/// working distances, over the codes the raster used.
fn worst_beam_gap_mm(a: &GalvoModel, b: &GalvoModel, codes: &[GalvoCodes]) -> f64 {
    let mut worst: f64 = 0.0;
    for &c in codes {
        let (ra, rb) = (a.beam_in_cam(c).unwrap(), b.beam_in_cam(c).unwrap());
        for z in [900.0, 1500.0] {
            let pa = ra.at((z - ra.origin.z) / ra.direction.z);
            let pb = rb.at((z - rb.origin.z) / rb.direction.z);
            worst = worst.max((pa - pb).norm());
        }
    }
    worst
}

/// The simulated station under calibration, with its hidden truth.
struct Sim {
    config: StationConfig,
    st: Station,
    control: SimControl,
    gt: GroundTruth,
    truth: TrueParameters,
}

#[test]
#[ignore = "end-to-end: make test runs it"]
fn full_calibration_recovers_the_hidden_truth() {
    let config = sim_config();
    let opened = station::open(config.clone()).unwrap();
    let gt = opened.truth.unwrap();
    let truth = gt.parameters().unwrap();
    let control = opened.control.unwrap();
    control.set_torch_hidden(true);
    let mut sim = Sim {
        config,
        st: opened.station,
        control,
        gt,
        truth,
    };
    let cam = calibrate_camera(&sim);
    let range_cal = range::fit(&range::sim_pairs(&sim.config).unwrap().pairs).unwrap();
    let galvo = calibrate_galvo(&mut sim, &cam, &range_cal);
    let layout = sim.config.plate.layout.build();
    let pf = register_plate(&mut sim, &layout, &cam, &range_cal, &galvo);
    let ranger = Ranger {
        camera: &cam,
        range: &range_cal,
        galvo: &galvo,
        shots: 30,
    };
    calibrate_tool(&mut sim, &layout, &pf, &ranger);
}

/// Camera intrinsics from 24 rendered chessboard views, against the true lens.
fn calibrate_camera(sim: &Sim) -> CameraModel {
    let board = camera::Board::parse("13x7", 40.0).unwrap();
    let cam = camera::calibrate_grays(camera::sim_views(&sim.config, 24, &board).unwrap(), &board)
        .unwrap()
        .camera;
    {
        let mut worst: f64 = 0.0;
        for v in (0..=720).step_by(60) {
            for u in (0..=1280).step_by(80) {
                let px = nalgebra::Point2::new(u as f64, v as f64);
                let a = cam.pixel_to_ray(&px).unwrap();
                let b = sim.truth.camera.pixel_to_ray(&px).unwrap();
                worst = worst.max(a.angle(&b) * 1200.0);
            }
        }
        eprintln!(
            "camera: {:?}\n truth {:?}\n worst ray gap at 1.2 m {worst:.3} mm",
            cam, sim.truth.camera
        );
    }
    cam
}

/// The galvo raster at three plate distances, against the true head.
fn calibrate_galvo(sim: &mut Sim, cam: &CameraModel, range_cal: &RangeCalibration) -> GalvoModel {
    let nominal = sim.config.galvo.model();
    let run = galvo::run(
        &mut sim.st,
        cam,
        range_cal,
        &nominal,
        &[900.0, 1200.0, 1500.0],
        &RasterPlan::default(),
        &mut |d| Ok(sim.control.place_plate(d)?),
        &mut |_, _, _| {},
    )
    .unwrap();
    let fit = &run.fit;
    let expected = sim.truth.galvo.with_y_zero_code(nominal.y_map.zero_code);
    let dt = (fit.model.cam_from_galvo.translation.vector
        - expected.cam_from_galvo.translation.vector)
        .norm();
    let dr = rot_deg(
        &fit.model.cam_from_galvo.rotation,
        &expected.cam_from_galvo.rotation,
    );
    let codes: Vec<GalvoCodes> = run.samples.iter().map(|s| s.codes).collect();
    let gap = worst_beam_gap_mm(&fit.model, &sim.truth.galvo, &codes);
    let start_gap = worst_beam_gap_mm(&nominal, &sim.truth.galvo, &codes);
    eprintln!(
        "galvo: {} samples ({} rejected, {} missed), rms {:.3} px / {:.3} mm, worst {:.3} px; \
         pose error {dt:.3} mm {dr:.4}°; beam gap {gap:.3} mm (nominal {start_gap:.2} mm); \
         e {:.3} vs {:.3}, skew {:.5} vs {:.5}, x0 {:.1} vs {:.1}",
        fit.samples_used,
        fit.samples_rejected,
        run.missed,
        fit.rms_px,
        fit.rms_mm,
        fit.worst_px,
        fit.model.geometry.mirror_separation_mm,
        sim.truth.galvo.geometry.mirror_separation_mm,
        fit.model.geometry.axis_skew_rad,
        sim.truth.galvo.geometry.axis_skew_rad,
        fit.model.x_map.zero_code,
        sim.truth.galvo.x_map.zero_code,
    );
    assert!(dt < 1.0, "galvo translation off by {dt} mm");
    assert!(dr < 0.05, "galvo rotation off by {dr}°");
    // The beams are compared in the true camera frame, so what is left is
    // mostly the calibrated lens's own error (see docs/RESULTS.md).
    assert!(
        gap < 1.5 && gap < 0.15 * start_gap,
        "beams {gap} mm apart (nominal {start_gap} mm)"
    );

    fit.model
}

/// Plate registration, against the true plate pose.
fn register_plate(
    sim: &mut Sim,
    layout: &Layout,
    cam: &CameraModel,
    range_cal: &RangeCalibration,
    galvo: &GalvoModel,
) -> PlateFit {
    // Plate registration, back at the working distance.
    sim.control
        .place_plate(sim.config.plate.distance_mm)
        .unwrap();
    let pf = plate::run(
        &mut sim.st,
        &PlateInputs {
            camera: cam,
            range: range_cal,
            galvo,
            camera_covariance: None,
            galvo_covariance: None,
            layout,
            nominal: sim.config.plate.cam_from_plate(),
        },
        &PlatePlan::default(),
        &mut |_, _, _| {},
    )
    .unwrap();
    let true_plate = sim.truth.cam_from_plate;
    let dt = (pf.cam_from_plate.translation.vector - true_plate.translation.vector).norm();
    let dr = rot_deg(&pf.cam_from_plate.rotation, &true_plate.rotation);
    eprintln!(
        "plate: {} holes detected, {} matched, {} points ranged; rms {:.3} px, plane {:.3} mm; \
         pose error {dt:.3} mm {dr:.4}°",
        pf.holes_detected,
        pf.pairs.len(),
        pf.points.len(),
        pf.rms_px,
        pf.plane_rms_mm
    );
    assert!(
        pf.pairs.len() >= 20,
        "only {} holes matched",
        pf.pairs.len()
    );
    assert!(dt < 0.5, "plate translation off by {dt} mm");
    assert!(dr < 0.05, "plate rotation off by {dr}°");
    // Each pose parameter's σ from the fit's Jacobian: there, positive and
    // below the tolerance the pose itself is held to.
    let (t_std, r_std) = (pf.translation_std_mm.unwrap(), pf.rotation_std_deg.unwrap());
    eprintln!("plate σ: translation {t_std:.4?} mm, rotation {r_std:.5?}°");
    assert!(t_std.iter().all(|s| *s > 0.0 && *s < 0.5), "{t_std:?}");
    assert!(r_std.iter().all(|s| *s > 0.0 && *s < 0.05), "{r_std:?}");

    pf
}

/// The tool: pivot calibration and the paper's method, against the true tip.
fn calibrate_tool(sim: &mut Sim, layout: &Layout, pf: &PlateFit, ranger: &Ranger<'_>) {
    // Tool: the nozzle rested in the mouth of the hole nearest the plate
    // centre, the torch turned about it (pivot), then the paper's method
    // with D = that hole's centre from the plate registration.
    let hole = layout
        .holes
        .iter()
        .min_by(|a, b| a.x_mm.hypot(a.y_mm).total_cmp(&b.x_mm.hypot(b.y_mm)))
        .unwrap()
        .clone();
    let spot = nalgebra::Point2::new(hole.x_mm, hole.y_mm);
    let attitudes = tool::pivot_attitudes(24);
    let drawn = sim.config.torch.stickers_mm.clone();
    let plan = tool::PosePlan {
        drawn_stickers: &drawn,
        first_depth_mm: sim.config.plate.distance_mm
            - 0.8 * sim.config.nozzle_offset().coords.norm(),
        poses: attitudes.len(),
        needed: 4,
        aruco_dictionary: Some(&sim.config.torch.aruco_dictionary.clone()),
    };
    let measured = tool::measure_poses(
        &mut sim.st,
        ranger,
        plan,
        &mut |i| Ok(sim.control.hold_tip_on_plate(&spot, attitudes[i])?),
        &mut |_, _| {},
    )
    .unwrap();
    let poses = measured.fiducials.clone();
    let (pivot_cal, pivot_fit) = tool::pivot(&poses, "test".into()).unwrap();
    // The sticker detector's precision was measured on the still torch.
    let sticker = measured
        .sticker_sigma_px
        .expect("the centroid scatter was measured");
    assert!(sticker > 0.0 && sticker < 1.0, "sticker σ {sticker} px");
    assert!(pivot_fit.tip_std_mm.is_some(), "the pivot fit states its σ");
    // Truth in the same fiducial frame: the true stickers at the first pose,
    // matched to the measured ones.
    sim.control.hold_tip_on_plate(&spot, attitudes[0]).unwrap();
    let snap = sim.gt.snapshot().unwrap();
    let pose0 = snap.cam_from_torch.unwrap();
    let model = sim.control.torch_model().unwrap();
    let true_stickers: Vec<nalgebra::Point3<f64>> = poses[0]
        .iter()
        .map(|m| {
            model
                .sticker_points()
                .into_iter()
                .min_by(|a, b| {
                    (pose0.transform_point(a) - m)
                        .norm()
                        .total_cmp(&(pose0.transform_point(b) - m).norm())
                })
                .unwrap()
        })
        .collect();
    let true_frame =
        TorchFrame::from_fiducials(&true_stickers[0], &true_stickers[1], &true_stickers[2])
            .unwrap();
    let true_g = true_frame.nozzle_offset(&sim.truth.tip_in_torch);
    let pivot_err = (pivot_cal.tip_in_torch() - true_g).norm();
    let d = pf
        .cam_from_plate
        .transform_point(&nalgebra::Point3::new(hole.x_mm, hole.y_mm, 0.0));
    let paper_cal = tool::paper_method(&poses, &d, "test".into()).unwrap();
    let paper_err = (paper_cal.tip_in_torch() - true_g).norm();
    eprintln!(
        "tool: {} poses, layout rms {:.3} mm, pivot rms {:.3} mm, pivot tip error {pivot_err:.3} mm \
         (pivot point {:.1?} vs D {d:.1?}), paper-method tip error {paper_err:.3} mm",
        poses.len(),
        pivot_cal.layout_rms_mm,
        pivot_fit.rms_mm,
        pivot_fit.pivot_in_world,
    );
    assert!(poses.len() >= 10, "only {} poses measured", poses.len());
    // The pivot fit states its own uncertainty: its error must lie within
    // it (NEES of 3 degrees of freedom below 14.2, the 99.7 % point), and
    // stay small in absolute terms.
    let sigma = pivot_fit.tip_std_mm.expect("the pivot fit states its σ");
    let e = pivot_cal.tip_in_torch() - true_g;
    let nees: f64 = (0..3).map(|i| (e[i] / sigma[i]).powi(2)).sum();
    eprintln!(
        "pivot tip σ {sigma:.3?} mm, error {:.3?} mm, NEES {nees:.2}",
        [e.x, e.y, e.z]
    );
    assert!(
        nees < 14.2,
        "pivot tip off by {pivot_err} mm, beyond its stated σ {sigma:?}"
    );
    assert!(pivot_err < 1.5, "pivot tip off by {pivot_err} mm");
    // The paper's method takes the hole's centre for the tip in the frame
    // of the ranged stickers, which read long on a sticker (realism's
    // surface bias and footprint, ≈ 2 mm here): its tip moves by a part of
    // that. 0.61 mm on this station with realism on, 0.35 mm without.
    assert!(paper_err < 0.8, "paper-method tip off by {paper_err} mm");
    check_measured_tags(ranger.camera, &measured, &model, &true_stickers);
}

/// The tags the tool calibration measured from its pivot views, against
/// the simulator's true tags: the measured stickers and corners fitted
/// rigidly onto the true ones (the torch frame is the measured stickers',
/// so the comparison is of shape, not of frame), each corner within 0.4 mm:
/// better than the drawing, whose ±0.3 mm and ±0.5° allow 0.45 mm at a corner.
fn check_measured_tags(
    camera: &ylgs::geometry::CameraModel,
    measured: &tool::PoseMeasurements,
    model: &ylgs::sim::scene::TorchModel,
    true_stickers: &[nalgebra::Point3<f64>],
) {
    let layout = tool::fit_layout(&measured.fiducials).unwrap();
    let tags = tool::measure_tags(camera, &layout, &measured.tags, 10);
    assert_eq!(tags.len(), model.tags.len(), "{tags:?}");
    let (mut truth, mut ours) = (true_stickers.to_vec(), layout.fiducials_in_torch.clone());
    for t in &tags {
        let placed = model.tags.iter().find(|p| p.id == t.id).unwrap();
        for (corner, m) in model.tag_corners(placed).iter().zip(&t.corners_in_torch_mm) {
            truth.push(*corner);
            ours.push(nalgebra::Point3::from(*m));
        }
        eprintln!(
            "tag {}: {} views, corner σ {:.3} mm, reprojection {:.2} px",
            t.id, t.views, t.std_mm, t.rms_px
        );
        assert!(t.rms_px < 1.0, "tag {} reprojection {} px", t.id, t.rms_px);
    }
    let fit = ylgs::geometry::torch::fit_rigid(&truth, &ours).unwrap();
    let worst = truth
        .iter()
        .zip(&ours)
        .skip(true_stickers.len())
        .map(|(t, o)| (fit.measured_from_model.transform_point(t) - o).norm())
        .fold(0.0, f64::max);
    eprintln!(
        "tags: worst corner {worst:.3} mm off the true shape (rigid fit RMS {:.3} mm)",
        fit.rms_mm
    );
    assert!(worst < 0.4, "a tag corner is {worst} mm off the true shape");
}

use crate::support;

/// The technician's chain through the command line (`ylgs calibrate …`).
/// The technician's chain through the command line, into one calibration
/// folder, then what `ylgs info` says is in force; a corrupt file falls back
/// to its `.bak` and says why.
#[test]
#[ignore = "end-to-end: make test runs it"]
fn every_calibration_runs_from_the_cli_and_is_in_force() {
    let station = support::calibrated_station();
    for (step, v) in &station.steps {
        assert_eq!(v["pass"], true, "{step:?}: {v}");
        assert!(v["saved"].as_str().is_some(), "{step:?}: {v}");
    }
    for (f, _) in support::CHAIN {
        assert!(station.dir.join(f).is_file(), "{f} missing");
    }
    let shared = station.dir_str();
    let info = support::run_json(support::ylgs().args(["info", "--json", "--calib-dir", shared]));
    let cal = info["calibration"].as_array().unwrap();
    assert_eq!(cal.len(), 5);
    // No file is older than the shared chain (made earlier in this run).
    let made_s = station.started.elapsed().as_secs() + 1;
    for c in cal {
        assert!(c["file"].as_str().is_some(), "{c}");
        assert!(c["age_s"].as_u64().unwrap() <= made_s, "{c}");
        assert!(c["problem"].is_null(), "{c}");
    }
    // What follows changes files: on a copy of the shared station.
    let dir = station.copy("calib-chain");
    let d = dir.to_str().unwrap();
    // Save the galvo again (the first becomes .bak), then corrupt the new one.
    support::run_ok(support::ylgs().args([
        "calibrate",
        "galvo",
        "--grid",
        "5x4",
        "--calib-dir",
        d,
        "--save",
    ]));
    assert!(dir.join("galvo.toml.bak").is_file());
    std::fs::write(
        dir.join("galvo.toml"),
        "schema_version = 1\nrms_px = \"x\"\n",
    )
    .unwrap();
    let info = support::run_json(support::ylgs().args(["info", "--json", "--calib-dir", d]));
    let galvo = &info["calibration"][2];
    assert_eq!(galvo["name"], "galvo");
    assert!(
        galvo["file"].as_str().unwrap().ends_with("galvo.toml.bak"),
        "{galvo}"
    );
    let problem = galvo["problem"].as_str().unwrap();
    assert!(
        problem.contains("galvo.toml") && problem.contains("previous"),
        "{problem}"
    );
    // A failing result is not saved over a good one.
    let before = std::fs::read(dir.join("range.toml")).unwrap();
    let bad_pairs = support::tmp("calib-chain", "pairs.csv");
    std::fs::write(
        &bad_pairs,
        "reference_mm,reading_mm\n1000,1000\n1500,1480\n2000,2100\n2500,2400\n",
    )
    .unwrap();
    let out = support::ylgs()
        .args(["calibrate", "range", "--calib-dir", d, "--save", "--pairs"])
        .arg(&bad_pairs)
        .output()
        .unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("fails its threshold"), "{err}");
    // The FAIL says what it measured beside the limit.
    assert!(
        err.contains("measured RMS ") && err.contains(" mm; threshold RMS ≤ "),
        "{err}"
    );
    assert_eq!(std::fs::read(dir.join("range.toml")).unwrap(), before);
}

/// The engine on the calibrated simulated station: `ylgs eval` (a reduced
/// grid) and a headless welding run, on the shared calibrated station.
#[test]
#[ignore = "end-to-end: make test runs it"]
fn calibrated_engine_evaluates_and_names_the_welded_holes() {
    let d = support::calibrated_station().dir_str();
    check_lab_eval(d);
    check_field_eval(d);
    check_headless_welds(d);
}

/// `ylgs eval` in the lab on the calibrated station: the shipped YOLO model
/// in the loop, and the exact fusion beating the paper's formula, ArUco and
/// the colour stickers.
fn check_lab_eval(d: &str) {
    let v = support::run_json(support::ylgs().args([
        "eval",
        "--reps",
        "1",
        "--conditions",
        "lab",
        "--distances",
        "0.9,1.5",
        "--json",
        "--calib-dir",
        d,
    ]));
    // The shipped model in the loop, as in docs/RESULTS.md.
    let detector = v["spot_detector"].as_str().unwrap();
    assert!(detector.contains("YOLO"), "{detector}");
    // The held torch: each trial's rest ends in a complete laser cycle.
    let l = &v["loop_stats"];
    assert!(l["fix_latency"]["n"].as_u64().unwrap() >= 1, "{l}");
    assert!(l["fix_latency"]["median_ms"].as_f64().unwrap() > 0.0, "{l}");
    let avg = |s: &str| v["schemes"][s]["avg_rmse_mm"].as_f64().unwrap();
    let (ylgs, paper, aruco, fused) = (
        avg("ylgs"),
        avg("ylgs_paper_formula"),
        avg("aruco"),
        avg("fused"),
    );
    eprintln!(
        "eval: ylgs {ylgs:.2}, paper formula {paper:.2}, aruco {aruco:.2}, fused {fused:.2}, color {:.2} mm",
        avg("color")
    );
    assert!(ylgs <= 2.4, "YLGS RMSE {ylgs} mm");
    assert!(
        ylgs < paper,
        "exact fusion {ylgs} vs the paper's formula {paper}"
    );
    assert!(ylgs < aruco, "YLGS {ylgs} vs ArUco {aruco}");
    // The camera's pixels and the laser's ranges together beat the camera alone.
    assert!(
        ylgs < avg("color"),
        "YLGS {ylgs} vs colour {}",
        avg("color")
    );
    for g in v["schemes"]["ylgs"]["groups"].as_array().unwrap() {
        assert_eq!(g["failures"], 0, "{g}");
    }
    // The torch's attitude (issue 33): every scheme's work-angle error;
    // YLGS's within 1° on the default station.
    for s in ["color", "aruco", "ylgs", "ylgs_paper_formula", "fused"] {
        let w = &v["schemes"][s];
        assert!(w["work_angle_rmse_deg"].as_f64().is_some(), "{s}: {w}");
        assert!(w["axis_nees_mean"].as_f64().is_some(), "{s}: {w}");
    }
    let work = v["schemes"]["ylgs"]["work_angle_rmse_deg"]
        .as_f64()
        .unwrap();
    eprintln!("eval: ylgs work angle RMSE {work:.2}°");
    assert!(work <= 1.0, "YLGS work angle RMSE {work}°");
    check_plate_sigma(&v["plate"]);
}

/// The plate calibration's stated σ against its true error (issue 31):
/// it carries the camera's, the range's and the galvo's uncertainty, so
/// no parameter is off by more than 4 σ, and the σ is not so wide that
/// every error is a small fraction of it. (Over the stations of
/// docs/RESULTS.md the mean (error/σ)² is about 1; with the fit's noise
/// alone it was in the hundreds.)
fn check_plate_sigma(p: &serde_json::Value) {
    let three = |k: &str| -> Vec<f64> {
        p[k].as_array()
            .unwrap_or_else(|| panic!("plate.{k}: {p}"))
            .iter()
            .map(|v| v.as_f64().unwrap())
            .collect()
    };
    let errors = [three("translation_error_mm"), three("rotation_error_deg")].concat();
    let sigmas = [three("translation_std_mm"), three("rotation_std_deg")].concat();
    let z: Vec<f64> = errors.iter().zip(&sigmas).map(|(e, s)| e / s).collect();
    eprintln!("plate: error/σ {z:.2?}");
    assert!(z.iter().all(|z| z.abs() <= 4.0), "plate error/σ {z:?}: {p}");
    let mean_sq = p["normalized_error_sq_mean"].as_f64().unwrap();
    assert!(
        (0.02..=4.0).contains(&mean_sq),
        "plate mean (error/σ)² {mean_sq}: {p}"
    );
}

/// Under arc glare and fume (the paper's field conditions) the colour
/// thresholds lose the stickers; the coded tags and the laser do not.
fn check_field_eval(d: &str) {
    let field = support::run_json(support::ylgs().args([
        "eval",
        "--reps",
        "1",
        "--conditions",
        "arc,fume",
        "--distances",
        "1.2",
        "--json",
        "--calib-dir",
        d,
    ]));
    let summary = |s: &str, c: &str| field["schemes"][s]["by_condition"][c].clone();
    for c in ["arc", "fume"] {
        eprintln!(
            "{c}: color {}, aruco {}, ylgs {}",
            summary("color", c),
            summary("aruco", c),
            summary("ylgs", c)
        );
        assert_eq!(summary("aruco", c)["failures"], 0, "{c}");
        assert_eq!(summary("ylgs", c)["failures"], 0, "{c}");
        assert!(
            summary("ylgs", c)["rmse_mm"].as_f64().unwrap() <= 2.4,
            "{c}"
        );
    }
    let color_failures: u64 = ["arc", "fume"]
        .iter()
        .map(|c| summary("color", c)["failures"].as_u64().unwrap())
        .sum();
    assert!(
        color_failures >= 2,
        "colour lost {color_failures} of 6 trials"
    );
}

/// A headless welding run: every weld named, and named right.
fn check_headless_welds(d: &str) {
    let journal = support::tmp("engine", "welds.jsonl");
    std::fs::remove_file(&journal).ok();
    let out = support::run_ok(
        support::ylgs()
            .args([
                "run",
                "--headless",
                "--fast",
                "--seconds",
                "20",
                "--json",
                "--calib-dir",
                d,
            ])
            .arg("--journal")
            .arg(&journal),
    );
    let lines: Vec<serde_json::Value> = String::from_utf8_lossy(&out.stdout)
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    let welds: Vec<&serde_json::Value> = lines
        .iter()
        .filter(|l| l["event"] == "weld_recorded")
        .collect();
    let right = welds
        .iter()
        .filter(|w| w["hole"] == w["truth_hole"])
        .count();
    assert!(welds.len() >= 4, "{} welds in 20 s", welds.len());
    assert!(
        right * 100 >= 95 * welds.len(),
        "{right} of {} right",
        welds.len()
    );
    let text = std::fs::read_to_string(&journal).unwrap();
    assert_eq!(
        text.lines().count(),
        welds.len(),
        "every weld is in the journal"
    );
    // Each record carries the torch over its arc, each with its σ; with no
    // procedure in the calibration folder, no verdict. An arc the stop cut
    // short may have had no estimate in it: its record says so.
    let mut with_attitude = 0;
    for line in text.lines() {
        let r: serde_json::Value = serde_json::from_str(line).unwrap();
        let arc_s = r["arc_s"]["value"].as_f64().unwrap();
        assert!(
            arc_s > 0.0 && r["arc_s"]["sigma"].as_f64().unwrap() > 0.0,
            "{r}"
        );
        assert!(r.get("within_procedure").is_none(), "{r}");
        if r.get("work_angle_deg").is_none() {
            let note = r["note"].as_str().unwrap_or_default();
            assert!(
                note.contains("no torch attitude over the arc") && arc_s < 1.0,
                "{r}"
            );
            continue;
        }
        with_attitude += 1;
        for q in ["work_angle_deg", "standoff_mm"] {
            let sigma = r[q]["sigma"].as_f64().unwrap_or(-1.0);
            assert!(sigma > 0.0 && r[q]["mean"].is_number(), "{q}: {r}");
        }
    }
    assert!(with_attitude + 1 >= welds.len(), "{text}");
    check_loop_figures(&lines, &welds);
    assert!(
        lines
            .iter()
            .any(|l| l["event"] == "tip" && l["tip_mm"].is_array())
    );
}

/// Issue 33's job: the simulated welder tilts the torch 25° further than
/// its habit on every third weld, against a procedure whose work angle
/// holds 15° either side of the habit. Exactly those welds are outside the
/// procedure in the journal (which still verifies) and in the PDF report,
/// each with its alarm.
#[test]
#[ignore = "end-to-end: make test runs it"]
fn welds_tilted_beyond_the_procedure_are_marked_outside_it() {
    let calibrated = support::calibrated_station();
    let dir = support::tmp("procedure", "calib");
    std::fs::remove_dir_all(&dir).ok();
    std::fs::create_dir_all(&dir).unwrap();
    for f in std::fs::read_dir(&calibrated.dir).unwrap() {
        let f = f.unwrap().path();
        if f.extension().is_some_and(|e| e == "toml" || e == "yaml") {
            std::fs::copy(&f, dir.join(f.file_name().unwrap())).unwrap();
        }
    }
    let station = std::fs::read_to_string(support::repo("calib/sim-station.toml"))
        .unwrap()
        .replace(
            "[sim]\n",
            "[sim]\ntilted_welds = { every = 3, by_deg = 25.0 }\n",
        );
    assert!(station.contains("tilted_welds"));
    let station_file = dir.join("tilted-station.toml");
    std::fs::write(&station_file, station).unwrap();
    // The welder's habit on this station is 35–40°: 15° either side.
    std::fs::write(
        dir.join("procedure.toml"),
        "name = \"WPS-33\"\nwork_angle_deg = { min = 22.0, max = 52.0 }\n",
    )
    .unwrap();
    let journal = dir.join("welds.jsonl");
    let out = support::run_ok(
        support::ylgs()
            .args(["run", "--headless", "--fast", "--seconds", "27", "--json"])
            .arg("--calib-dir")
            .arg(&dir)
            .arg("--station")
            .arg(&station_file)
            .arg("--journal")
            .arg(&journal),
    );
    let said = String::from_utf8_lossy(&out.stdout);
    let records: Vec<serde_json::Value> = std::fs::read_to_string(&journal)
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    assert!(records.len() >= 6, "{} welds: {said}", records.len());
    for r in &records {
        // Holes are named 1, 2, … in sequence: every third is tilted.
        let hole: usize = r["hole_id"].as_str().unwrap().parse().unwrap();
        let tilted = hole.is_multiple_of(3);
        assert_eq!(r["within_procedure"], !tilted, "hole {hole}: {r}");
        assert_eq!(r["procedure"], "WPS-33", "{r}");
        let work = r["work_angle_deg"]["mean"].as_f64().unwrap();
        if tilted {
            assert_eq!(
                r["outside_procedure"][0]["quantity"], "work_angle_deg",
                "{r}"
            );
            assert!(work > 52.0, "{r}");
        } else {
            assert!(r.get("outside_procedure").is_none(), "{r}");
        }
    }
    // Each weld named right (the simulator's truth), each tilted one with
    // its alarm naming its hole.
    let lines: Vec<serde_json::Value> = said
        .lines()
        .filter_map(|l| serde_json::from_str(l).ok())
        .collect();
    for w in lines.iter().filter(|l| l["event"] == "weld_recorded") {
        assert_eq!(w["hole"], w["truth_hole"], "{w}");
    }
    let mut alarmed: Vec<&str> = lines
        .iter()
        .filter(|l| l["event"] == "alarm" && l["kind"] == "outside_procedure")
        .filter_map(|l| l["hole"].as_str())
        .collect();
    alarmed.sort_unstable();
    let mut outside: Vec<&str> = records
        .iter()
        .filter(|r| r["within_procedure"] == false)
        .filter_map(|r| r["hole_id"].as_str())
        .collect();
    outside.sort_unstable();
    assert_eq!(alarmed, outside, "{said}");
    let verify = support::run_ok(support::ylgs().args(["journal", "verify"]).arg(&journal));
    assert!(String::from_utf8_lossy(&verify.stdout).contains("chain intact"));
    check_procedure_report(&dir, &journal, &records);
}

/// The PDF report marks exactly the tilted holes OUT (pdftotext reads it).
fn check_procedure_report(
    dir: &std::path::Path,
    journal: &std::path::Path,
    records: &[serde_json::Value],
) {
    let layout = dir.join("layout.csv");
    support::run_ok(
        support::ylgs()
            .args(["layout", "generate", "rings", "--out"])
            .arg(&layout),
    );
    let pdf = dir.join("report.pdf");
    let out = support::run_ok(
        support::ylgs()
            .arg("report")
            .arg("--layout")
            .arg(&layout)
            .arg("--journal")
            .arg(journal)
            .arg("--out")
            .arg(&pdf),
    );
    let outside = records
        .iter()
        .filter(|r| r["within_procedure"] == false)
        .count();
    let said = String::from_utf8_lossy(&out.stdout);
    assert!(
        said.contains(&format!("{outside} outside the weld procedure")),
        "{said}"
    );
    let text = support::run_ok(
        std::process::Command::new("pdftotext")
            .arg("-layout")
            .arg(&pdf)
            .arg("-"),
    );
    let text = String::from_utf8_lossy(&text.stdout).into_owned();
    let out_rows: Vec<&str> = text.lines().filter(|l| l.contains(" OUT ")).collect();
    assert_eq!(out_rows.len(), outside, "{text}");
    for row in out_rows {
        let hole: usize = row.split_whitespace().nth(1).unwrap().parse().unwrap();
        assert!(hole.is_multiple_of(3), "{row}");
    }
}

/// The laser loop's figures on the summary line (issue 27's measurements):
/// each weld says which estimate named it and, on the simulator, how far
/// that estimate was from the true tip; the summary's shares add up.
fn check_loop_figures(lines: &[serde_json::Value], welds: &[&serde_json::Value]) {
    for w in welds {
        let err = w["truth_error_mm"].as_f64().unwrap();
        assert!((0.0..50.0).contains(&err), "{w}");
        let named_by = w["named_by"].as_str().unwrap();
        assert!(
            named_by.starts_with(w["scheme"].as_str().unwrap()),
            "{named_by} / {w}"
        );
    }
    let summary = lines.iter().find(|l| l["event"] == "summary").unwrap();
    eprintln!("headless run: {summary}");
    let by_scheme: u64 = summary["welds_by_scheme"]
        .as_object()
        .unwrap()
        .values()
        .map(|n| n.as_u64().unwrap())
        .sum();
    assert_eq!(by_scheme, welds.len() as u64, "{summary}");
    let fresh = summary["fresh_share"].as_f64().unwrap();
    assert!((0.0..=1.0).contains(&fresh), "{summary}");
    assert!(summary["fixes"].as_u64().unwrap() > 0, "{summary}");
    let latency = summary["fix_latency_ms"].as_f64().unwrap();
    let p90 = summary["fix_latency_p90_ms"].as_f64().unwrap();
    assert!(0.0 < latency && latency <= p90, "{summary}");
    assert!(summary["truth_error_median_mm"].as_f64().unwrap() > 0.0);
    // Issue 27's bar, on this run (the real-time figures of docs/RESULTS.md
    // come from scripts/job-figures.sh): the laser names the welds, a laser
    // estimate comes within 300 ms of rest, the operator's scheme is live,
    // and no weld is left unnamed.
    let share = |k: &str| summary[k].as_f64().unwrap();
    assert!(share("laser_weld_share") >= 0.8, "{summary}");
    assert!(share("fresh_share") >= 0.9, "{summary}");
    assert!(latency <= 300.0, "{summary}");
    assert_eq!(summary["welds_unattributed"], 0, "{summary}");
    // The weld's σ and its distance from the true tip: 1.0 mm median on
    // the 40 s real-time runs (docs/RESULTS.md; 0.93 and 0.80 mm on this
    // 20 s run when written); a tenth more here for a run of five welds.
    assert!(share("weld_sigma_median_mm") <= 1.1, "{summary}");
    assert!(share("truth_error_median_mm") <= 1.1, "{summary}");
}

/// The simulated technician's board views: on stations the code was not
/// developed on, at least 90 % of the views show the whole board and are
/// found (the planner keeps it in the picture and not too oblique).
#[test]
#[ignore = "end-to-end: make test runs it"]
fn simulated_chessboard_views_are_found_on_any_station() {
    let board = camera::Board::parse("13x7", 40.0).unwrap();
    for seed in [17, 4242, 90_001] {
        let mut config = sim_config();
        config.sim.seed = seed;
        let views = camera::sim_views(&config, 16, &board).unwrap();
        let found = views
            .iter()
            .filter(|(_, gray)| camera::find_corners(gray, &board).unwrap().is_some())
            .count();
        eprintln!(
            "seed {seed}: board found in {found} of {} views",
            views.len()
        );
        assert!(
            found * 10 >= views.len() * 9,
            "seed {seed}: the board was found in only {found} of {} views",
            views.len()
        );
    }
}

/// Fewer than 10 usable views are refused, naming how many and why.
#[test]
fn fewer_than_ten_simulated_views_are_refused() {
    let out = support::ylgs()
        .args([
            "calibrate",
            "camera",
            "--sim",
            "--views",
            "6",
            "--board",
            "13x7",
            "--square-mm",
            "40",
        ])
        .output()
        .unwrap();
    assert!(!out.status.success());
    let e = String::from_utf8_lossy(&out.stderr);
    assert!(
        e.contains("only 6 of 6 views of the 13×7 chessboard")
            && e.contains("at least 10 are needed"),
        "{e}"
    );
}

/// `--sim` renders a ChArUco board too, some views running off the
/// picture; they count, and the lens comes out near the hidden truth.
#[test]
#[ignore = "end-to-end: make test runs it"]
fn simulated_charuco_board_calibrates_with_partial_views() {
    let config = sim_config();
    let truth = ylgs::sim::params::TrueParameters::from_config(&config).camera;
    let board = camera::Board::parse_charuco("7x5", 30.0, 22.0, "DICT_6X6_250").unwrap();
    let cal =
        camera::calibrate_grays(camera::sim_views(&config, 24, &board).unwrap(), &board).unwrap();
    let c = cal.camera;
    eprintln!("sim ChArUco: {c:?}\n truth {truth:?}\n std {:?}", cal.std);
    let partial: Vec<_> = cal
        .per_view
        .iter()
        .filter(|v| v.used && v.corners < 24)
        .collect();
    assert!(partial.len() >= 3, "{:?}", cal.per_view);
    assert!(
        cal.per_view.iter().filter(|v| v.used).count() >= 22,
        "{:?}",
        cal.per_view
    );
    // A small board close up: looser than the 13 × 7 chessboard's fit,
    // and the truth within three of its standard deviations.
    assert!((c.fx / truth.fx - 1.0).abs() < 0.01, "{c:?} vs {truth:?}");
    let s = cal.std;
    for (name, ours, theirs, sd) in [
        ("fx", c.fx, truth.fx, s.fx),
        ("fy", c.fy, truth.fy, s.fy),
        ("cx", c.cx, truth.cx, s.cx),
        ("cy", c.cy, truth.cy, s.cy),
    ] {
        assert!(
            (ours - theirs).abs() < 3.0 * sd && sd < 5.0,
            "{name}: {ours} vs true {theirs}, σ {sd}"
        );
    }
}
