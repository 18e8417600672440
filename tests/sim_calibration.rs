//! The calibration chain on the simulated station, from the nominal values
//! in `calib/` to the simulator's hidden truth: camera → rangefinder →
//! galvo → plate → tool, each procedure driving the station's devices.

use nalgebra::UnitQuaternion;
use ylgs::calibration::galvo::{self, RasterPlan};
use ylgs::calibration::{camera, range};
use ylgs::geometry::{GalvoCodes, GalvoModel};
use ylgs::station::{self, StationConfig};

fn sim_config() -> StationConfig {
    let mut c = StationConfig::default_sim().unwrap();
    c.sim.realtime = false;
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

#[test]
fn galvo_calibration_recovers_the_hidden_head() {
    let config = sim_config();
    let opened = station::open(config.clone()).unwrap();
    let truth = opened.truth.unwrap().parameters().unwrap();
    let control = opened.control.unwrap();
    let mut st = opened.station;
    control.set_torch_hidden(true);
    let board = camera::Board::parse("9x6", 25.0).unwrap();
    let cam = camera::calibrate_grays(camera::sim_views(&config, 14, &board).unwrap(), &board)
        .unwrap()
        .camera;
    {
        let mut worst: f64 = 0.0;
        for v in (0..=720).step_by(60) {
            for u in (0..=1280).step_by(80) {
                let px = nalgebra::Point2::new(u as f64, v as f64);
                let a = cam.pixel_to_ray(&px).unwrap();
                let b = truth.camera.pixel_to_ray(&px).unwrap();
                worst = worst.max(a.angle(&b) * 1200.0);
            }
        }
        eprintln!(
            "camera: {:?}\n truth {:?}\n worst ray gap at 1.2 m {worst:.3} mm",
            cam, truth.camera
        );
    }
    let range_cal = range::fit(&range::sim_pairs(&config).unwrap()).unwrap();
    let nominal = config.galvo.model();
    let run = galvo::run(
        &mut st,
        &cam,
        &range_cal,
        &nominal,
        &[900.0, 1200.0, 1500.0],
        &RasterPlan::default(),
        &mut |d| control.place_plate(d),
        &mut |_, _, _| {},
    )
    .unwrap();
    let fit = &run.fit;
    let expected = truth.galvo.with_y_zero_code(nominal.y_map.zero_code);
    let dt = (fit.model.cam_from_galvo.translation.vector
        - expected.cam_from_galvo.translation.vector)
        .norm();
    let dr = rot_deg(
        &fit.model.cam_from_galvo.rotation,
        &expected.cam_from_galvo.rotation,
    );
    let codes: Vec<GalvoCodes> = run.samples.iter().map(|s| s.codes).collect();
    let gap = worst_beam_gap_mm(&fit.model, &truth.galvo, &codes);
    let start_gap = worst_beam_gap_mm(&nominal, &truth.galvo, &codes);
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
        truth.galvo.geometry.mirror_separation_mm,
        fit.model.geometry.axis_skew_rad,
        truth.galvo.geometry.axis_skew_rad,
        fit.model.x_map.zero_code,
        truth.galvo.x_map.zero_code,
    );
    assert!(dt < 1.0, "galvo translation off by {dt} mm");
    assert!(dr < 0.05, "galvo rotation off by {dr}°");
    // The beams are compared in the true camera frame, so what is left is
    // mostly the calibrated lens's own error (see docs/RESULTS.md).
    assert!(
        gap < 1.5 && gap < 0.15 * start_gap,
        "beams {gap} mm apart (nominal {start_gap} mm)"
    );
}
