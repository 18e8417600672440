//! The simulated station against independent geometry: where the spot is
//! rendered, what the rangefinder returns, how the galvo moves, determinism
//! and the effect of each condition.

use std::time::Duration;

use nalgebra::{Point2, Point3, Vector3};
use ylgs::config::{Condition, StationConfig};
use ylgs::devices::{Image, RangeStatus};
use ylgs::geometry::dynamics::SecondOrder;
use ylgs::geometry::{GalvoCodes, Plane};
use ylgs::sim::SimWorld;

fn config(noise: bool) -> StationConfig {
    let mut c = StationConfig::default_sim().unwrap();
    c.sim.realtime = false;
    c.sim.noise = noise;
    c
}

fn aim_at(world: &mut SimWorld, target_in_cam: &Point3<f64>) {
    let codes = world
        .truth
        .galvo
        .codes_for_target_in_cam(target_in_cam)
        .unwrap();
    world.command_galvo(codes);
    let t = world.clock() + Duration::from_millis(5);
    world.advance_to(t);
}

fn plate_point(world: &SimWorld, x: f64, y: f64) -> Point3<f64> {
    world
        .plate
        .cam_from_plate
        .transform_point(&Point3::new(x, y, 0.0))
}

/// Centroid of the red-channel difference of two frames in a window.
fn red_centroid(on: &Image, off: &Image, around: Point2<f64>, half: i64) -> Point2<f64> {
    let (mut sw, mut sx, mut sy) = (0.0, 0.0, 0.0);
    for y in (around.y.round() as i64 - half)..=(around.y.round() as i64 + half) {
        for x in (around.x.round() as i64 - half)..=(around.x.round() as i64 + half) {
            // Undo the sensor's tone curve: light adds linearly.
            let lin = |v: u8| (f64::from(v) / 255.0).powf(2.2);
            let a = lin(on.pixel(x as u32, y as u32).unwrap()[2]);
            let b = lin(off.pixel(x as u32, y as u32).unwrap()[2]);
            let w = (a - b).max(0.0);
            sw += w;
            sx += w * x as f64;
            sy += w * y as f64;
        }
    }
    assert!(sw > 1.0, "no spot rendered near {around:?}");
    Point2::new(sx / sw, sy / sw)
}

#[test]
fn rendered_spot_lies_on_the_projected_true_hit_point() {
    let mut w = SimWorld::new(&config(false)).unwrap();
    w.torch_hidden = true;
    for (x, y) in [(0.0, 0.0), (150.0, -60.0), (-170.0, 90.0), (60.0, 200.0)] {
        // Between holes: aim at plate metal.
        let target = plate_point(&w, x + 22.0, y + 1.0);
        aim_at(&mut w, &target);
        let truth = w.beam_truth().unwrap();
        let px = truth.spot_pixel.expect("spot visible");
        w.laser_on = true;
        let on = w.render_next_frame();
        w.laser_on = false;
        let off = w.render_next_frame();
        w.laser_on = true;
        let c = red_centroid(&on.image, &off.image, px, 12);
        assert!((c - px).norm() < 0.2, "spot at {c:?}, geometry says {px:?}");
        // And the geometry's own hit agrees with the true camera projection.
        let hit = truth.hit.unwrap().point;
        let proj = w.truth.camera.project(&hit).unwrap();
        assert!((proj - px).norm() < 1e-9);
    }
}

#[test]
fn noise_free_rangefinder_returns_the_exact_beam_length() {
    // The exact length of an ideal beam: no footprint, cyclic error or
    // surface bias (tests of those are in `sim::realism`).
    let mut c = config(false);
    c.sim.realism = ylgs::config::RealismConfig::OFF;
    let mut w = SimWorld::new(&c).unwrap();
    w.torch_hidden = true;
    let tp = w.truth.clone();
    let plane = Plane::new(
        Point3::from(tp.cam_from_plate.translation.vector),
        tp.cam_from_plate.rotation * Vector3::z(),
        Vector3::x(),
    )
    .unwrap();
    for (x, y) in [(22.0, 1.0), (172.0, -59.0), (-148.0, 91.0)] {
        let target = plate_point(&w, x, y);
        aim_at(&mut w, &target);
        let reading = w.measure_range();
        assert_eq!(
            reading.status,
            RangeStatus::Ok,
            "{:?} {:?}",
            w.beam_truth(),
            w.galvo_state()
        );
        // Independent geometry: the beam of the true galvo model for the
        // settled codes, intersected with the true plate plane.
        let st = w.galvo_state();
        let codes = GalvoCodes {
            x: st.position_codes[0].round() as u16,
            y: st.position_codes[1].round() as u16,
        };
        let beam = tp.galvo.beam_in_cam(codes).unwrap();
        let hit = plane.intersect_ray(&beam.origin, &beam.direction).unwrap();
        let length = beam.internal_path_mm + (hit - beam.origin).norm();
        let corrected = tp.range_k * reading.distance_mm.unwrap() + tp.range_b_mm;
        assert!((corrected - length).abs() < 0.02, "{corrected} vs {length}");
    }
}

#[test]
fn galvo_follows_the_analytic_second_order_step_response() {
    let c = config(false);
    let mut w = SimWorld::new(&c).unwrap();
    let sys = SecondOrder {
        gain: 1.0,
        ..c.galvo.dynamics()
    };
    let start = w.clock();
    w.command_galvo(GalvoCodes {
        x: 32768 + 2000,
        y: 32768 - 1000,
    });
    for k in 1..=30 {
        let dt = Duration::from_micros(20 * k);
        w.advance_to(start + dt);
        let s = w.galvo_state();
        let ts = dt.as_secs_f64();
        let want_x = 32768.0 + 2000.0 * sys.step_response(ts);
        let want_y = 32768.0 - 1000.0 * sys.step_response(ts);
        assert!(
            (s.position_codes[0] - want_x).abs() < 0.05,
            "t={ts}: {} vs {want_x}",
            s.position_codes[0]
        );
        assert!((s.position_codes[1] - want_y).abs() < 0.05);
    }
    w.advance_to(start + Duration::from_millis(5));
    assert!(w.galvo_state().settled);
}

#[test]
fn the_same_seed_gives_identical_frames() {
    let c = config(true);
    let mut a = SimWorld::new(&c).unwrap();
    let mut b = SimWorld::new(&c).unwrap();
    let fa = a.render_next_frame();
    let fb = b.render_next_frame();
    assert_eq!(fa.image.data, fb.image.data);
    assert_eq!(a.measure_range(), b.measure_range());
    let mut other = c.clone();
    other.sim.seed = 2;
    let fo = SimWorld::new(&other).unwrap().render_next_frame();
    assert_ne!(fa.image.data, fo.image.data);
    // Consecutive frames differ by sensor noise alone when nothing moves.
    a.static_torch = None;
    let f2 = a.render_next_frame();
    assert_ne!(fa.image.data, f2.image.data);
}

fn luminance_stats(img: &Image) -> (f64, f64) {
    let n = img.data.len() as f64;
    let mean = img.mean_luminance();
    let var = img
        .data
        .iter()
        .map(|&v| (f64::from(v) - mean).powi(2))
        .sum::<f64>()
        / n;
    (mean, var.sqrt())
}

#[test]
fn conditions_change_the_image_as_intended() {
    let c = config(true);
    let mut w = SimWorld::new(&c).unwrap();
    let tip = plate_point(&w, 45.0, 0.0) + Vector3::new(0.0, 0.0, -3.0);
    let pose = ylgs::sim::trajectory::pose_for_tip(&w.torch, &w.plate, &tip, [0.0; 3]);
    w.static_torch = Some(pose);
    let frame = |w: &mut SimWorld, cond: Condition| {
        w.condition = cond;
        luminance_stats(&w.render_next_frame().image)
    };
    let lab = frame(&mut w, Condition::Lab);
    let arc = frame(&mut w, Condition::Arc);
    let fume = frame(&mut w, Condition::Fume);
    let flash = frame(&mut w, Condition::Flashlight);
    assert!(arc.0 > lab.0 * 1.15, "arc mean {} vs lab {}", arc.0, lab.0);
    assert!(
        fume.1 < lab.1 * 0.8,
        "fume contrast {} vs lab {}",
        fume.1,
        lab.1
    );
    assert!(
        flash.0 > lab.0 * 1.03,
        "flashlight mean {} vs lab {}",
        flash.0,
        lab.0
    );
}

#[test]
fn trajectory_welds_holes_in_sequence_with_the_arc() {
    let mut w = SimWorld::new(&config(false)).unwrap();
    let mut welded = Vec::new();
    let mut t = Duration::ZERO;
    while t < Duration::from_secs(20) {
        t += Duration::from_millis(100);
        w.advance_to(t);
        let s = w.torch_state().unwrap();
        if s.arc_on && welded.last() != Some(&s.hole_index) {
            welded.push(s.hole_index);
        }
    }
    // Welds start 2.1 s into each 4.4 s cycle: five start within 20 s.
    assert_eq!(welded, vec![0, 1, 2, 3, 4]);
    // While welding the tip is at its hole, a few mm above the plate.
    w.advance_to(Duration::from_secs_f64(4.3 + 3.0));
    let s = w.torch_state().unwrap();
    assert!(s.arc_on);
    let tip = w.tip_in_cam().unwrap();
    let in_plate = w.plate.cam_from_plate.inverse_transform_point(&tip);
    let hole = &w.plate.layout().holes[s.hole_index];
    assert!((in_plate.x - hole.x_mm).hypot(in_plate.y - hole.y_mm) < 1.0);
    assert!((in_plate.z - 3.0).abs() < 1.0);
}

/// A clock resting a rounding error below a frame time once froze the
/// simulated camera (every frame rendered at the same instant).
#[test]
fn the_camera_clock_always_moves_on() {
    let mut c = ylgs::config::StationConfig::default_sim().unwrap();
    c.sim.realtime = false;
    let mut w = ylgs::sim::SimWorld::new(&c).unwrap();
    for k in 1..200u32 {
        w.advance_to(std::time::Duration::from_secs_f64(f64::from(k) / 30.0));
        let before = w.clock();
        let next = w.next_frame_time();
        assert!(
            next > before,
            "frame {k}: next {next:?} not after {before:?}"
        );
        assert!(next - before <= std::time::Duration::from_secs_f64(1.0 / 30.0 + 1e-6));
    }
}

/// In real time the simulated camera renders on its own thread at the
/// camera's rate, ahead of its reader: each frame's `seq` counts the
/// sensor's frame slots and its timestamp is its slot's time; a reader
/// that stalls gets the newest frame, not a queue of old ones, and the
/// frames it missed show as a gap in `seq`.
#[test]
fn the_real_time_camera_runs_ahead_and_a_stalled_reader_sees_the_gap() {
    let mut c = StationConfig::default_sim().unwrap();
    c.sim.realtime = true;
    let period = Duration::from_secs_f64(1.0 / c.camera.fps);
    let mut station = ylgs::station::open(c).unwrap().station;
    let wait = Duration::from_secs(2);
    let mut last = station.camera.next_frame(wait).unwrap().seq;
    for _ in 0..5 {
        let f = station.camera.next_frame(wait).unwrap();
        assert!(f.seq > last, "frame {} after {last}", f.seq);
        let slot = period.mul_f64(f.seq as f64);
        assert!(
            f.timestamp >= slot && f.timestamp < slot + period,
            "frame {} at {:?}, its slot at {slot:?}",
            f.seq,
            f.timestamp
        );
        assert!(
            f.exposed_at.is_some(),
            "a real-time frame has its exposure instant"
        );
        last = f.seq;
    }
    std::thread::sleep(period * 10);
    // A queue of old frames would hand them over one period apart; the
    // camera keeps only the newest, so the reader is back at the present
    // within a read or two (three, on a machine too busy to render at once).
    let seqs: Vec<u64> = (0..3)
        .map(|_| station.camera.next_frame(wait).unwrap().seq)
        .collect();
    assert!(
        seqs.iter().any(|&s| s >= last + 6),
        "after a stall of 10 frame periods (last read {last}) the reader got frames {seqs:?}: old frames were queued"
    );
}

/// In real time a simulated range burst takes its time on the wall clock
/// on the rangefinder's own thread: asking for it returns at once (in
/// flight), the camera's frames keep coming meanwhile, and the readings
/// arrive later, stamped in order.
#[test]
fn a_real_time_range_burst_runs_beside_the_camera() {
    let mut c = StationConfig::default_sim().unwrap();
    c.sim.realtime = true;
    let mut station = ylgs::station::open(c).unwrap().station;
    let wait = Duration::from_secs(2);
    let first = station.camera.next_frame(wait).unwrap().seq;
    let asked = std::time::Instant::now();
    assert!(
        station.rangefinder.burst(5, wait).is_none(),
        "the burst returned before its shots were taken"
    );
    assert!(asked.elapsed() < Duration::from_millis(20));
    let mut frames = 0;
    let readings = loop {
        if let Some(r) = station.rangefinder.burst(5, wait) {
            break r.unwrap();
        }
        station.camera.next_frame(wait).unwrap();
        frames += 1;
        assert!(
            asked.elapsed() < Duration::from_secs(2),
            "the burst never came"
        );
    };
    assert_eq!(readings.len(), 5);
    assert!(readings.windows(2).all(|w| w[0].timestamp < w[1].timestamp));
    assert!(
        frames >= 1,
        "no frame came during the burst (from frame {first})"
    );
}
