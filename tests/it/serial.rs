//! The serial drivers against their emulators through real pseudo-terminals,
//! with every fault; the probe CLI; a device unplugged and plugged back
//! while the engine runs.

use crate::support;

use std::process::Child;
use std::time::{Duration, Instant};

use ylgs::devices::protocol::RangeProtocol;
use ylgs::devices::serial::{SerialGalvo, SerialRangefinder};
use ylgs::devices::{Galvo, Rangefinder};

use support::emulator;

fn sent_log(path: &std::path::Path) -> Vec<f64> {
    std::fs::read_to_string(path)
        .unwrap()
        .lines()
        .map(|l| {
            serde_json::from_str::<serde_json::Value>(l).unwrap()["distance_mm"]
                .as_f64()
                .unwrap()
        })
        .collect()
}

/// A rangefinder emulator sending unique distances through every fault,
/// logging what it sent to `log`.
fn faulty_rangefinder(protocol: &str, log: &std::path::Path) -> (Child, String) {
    emulator(&[
        "rangefinder",
        "--protocol",
        protocol,
        "--ramp",
        "--garbage",
        "0.2",
        "--bad-checksum",
        "0.1",
        "--truncate",
        "0.1",
        // Longer than any wait below: the test kills it when done.
        "--seconds",
        "120",
        "--log",
        log.to_str().unwrap(),
    ])
}

/// The readings must be the sent ones, in order, with few missing.
fn check_against_log(got: &[f64], sent: &[f64]) -> f64 {
    assert!(!got.is_empty(), "no readings");
    let first = sent
        .iter()
        .position(|s| *s == got[0])
        .expect("first reading was never sent");
    let mut i = first;
    for g in got {
        while i < sent.len() && sent[i] != *g {
            i += 1;
        }
        assert!(
            i < sent.len(),
            "{g} was not sent (or out of order): got {got:?}, sent {sent:?}"
        );
        i += 1;
    }
    // Valid frames sent over the span the readings cover.
    got.len() as f64 / (i - first) as f64
}

#[test]
fn probe_returns_only_true_benewake_readings_in_order_through_faults() {
    let log = support::tmp("serial", "benewake-sent.jsonl");
    let (mut emu, port) = faulty_rangefinder("benewake", &log);
    let v = support::run_json(support::ylgs().args([
        "probe",
        "rangefinder",
        "--port",
        &port,
        "--protocol",
        "benewake",
        "--count",
        "200",
        // The probe returns once it has 200; the bound is for a hang.
        "--timeout-s",
        "60",
        "--json",
    ]));
    emu.kill().ok();
    emu.wait().ok();
    let got: Vec<f64> = v["readings"]
        .as_array()
        .unwrap()
        .iter()
        .map(|r| r["distance_mm"].as_f64().unwrap())
        .collect();
    assert_eq!(got.len(), 200);
    let recovered = check_against_log(&got, &sent_log(&log));
    eprintln!(
        "benewake: recovered {recovered:.3} of the valid frames, rejected {}",
        v["rejected"]
    );
    assert!(recovered >= 0.9, "recovered only {recovered:.3}");
    assert!(v["rejected"].as_u64().unwrap() > 0);
}

#[test]
#[ignore = "end-to-end: make test runs it"]
fn jrt_and_ascii_drivers_read_their_emulators_through_faults() {
    for protocol in ["jrt", "ascii"] {
        let log = support::tmp("serial", &format!("{protocol}-sent.jsonl"));
        let (mut emu, port) = faulty_rangefinder(protocol, &log);
        let mut rf = SerialRangefinder::new(
            port.into(),
            115_200,
            RangeProtocol::parse(protocol).unwrap(),
        );
        // Single shots: each answered (or refused with a clear error).
        let mut shots = 0;
        for _ in 0..20 {
            if let Ok(r) = rf.single_shot(Duration::from_secs(2))
                && r.distance_mm.is_some()
            {
                shots += 1;
            }
        }
        assert!(shots >= 14, "{protocol}: {shots} of 20 single shots");
        rf.set_continuous(true).unwrap();
        let mut got = Vec::new();
        let deadline = Instant::now() + Duration::from_secs(30);
        while got.len() < 150 {
            assert!(
                Instant::now() < deadline,
                "{protocol}: 150 continuous readings within 30 s (got {})",
                got.len()
            );
            if let Ok(r) = rf.next_reading(Duration::from_millis(200))
                && let Some(d) = r.distance_mm
            {
                got.push(d);
            }
        }
        emu.kill().ok();
        emu.wait().ok();
        let recovered = check_against_log(&got, &sent_log(&log));
        eprintln!(
            "{protocol}: recovered {recovered:.3}, rejected {}",
            rf.rejected()
        );
        assert!(
            recovered >= 0.9,
            "{protocol}: recovered only {recovered:.3}"
        );
        assert!(rf.rejected() > 0);
    }
}

#[test]
fn the_galvo_driver_moves_the_emulated_bridge_and_retries_through_bad_checksums() {
    let (mut emu, port) = emulator(&["galvo", "--bad-checksum", "0.2", "--seconds", "120"]);
    let config = ylgs::config::StationConfig::default_sim().unwrap();
    let model = config.galvo.model();
    let mut g = SerialGalvo::new(
        port.clone().into(),
        115_200,
        ylgs::devices::GalvoLimits {
            max_mechanical_rad: config.galvo.max_mechanical_deg.to_radians(),
            x_map: model.x_map,
            y_map: model.y_map,
        },
    );
    for (x, y) in [(30_000u16, 34_000u16), (33_000, 31_000), (32_768, 32_768)] {
        g.command(ylgs::geometry::GalvoCodes { x, y }).unwrap();
        let s = g.state().unwrap();
        assert_eq!((s.commanded.x, s.commanded.y), (x, y));
    }
    assert!(g.rejected > 0, "the emulator's broken replies were noticed");
    drop(g); // a serial port is opened by one program at a time
    let v = support::run_json(support::ylgs().args([
        "probe", "galvo", "--port", &port, "--x", "31000", "--y", "33000", "--json",
    ]));
    assert_eq!(v["applied"], serde_json::json!([31000, 33000]));
    assert!(v["version"].as_str().unwrap().contains("protocol 1"));
    emu.kill().ok();
    emu.wait().ok();
}

#[test]
fn a_galvo_move_settles_and_a_repeated_move_is_settled() {
    let (mut emu, port) = emulator(&["galvo", "--seconds", "20"]);
    let probe = |x: &str, y: &str| {
        support::run_json(support::ylgs().args([
            "probe", "galvo", "--port", &port, "--x", x, "--y", y, "--json",
        ]))
    };
    let first = probe("31000", "33000");
    assert_eq!(first["settled"], true, "{first}");
    let again = probe("31000", "33000");
    assert_eq!(again["settled"], true, "{again}");
    assert_eq!(again["applied"], serde_json::json!([31000, 33000]));
    emu.kill().ok();
    emu.wait().ok();
}

#[test]
fn a_probe_in_the_wrong_protocol_says_bytes_came_and_which_protocol_they_look_like() {
    let (mut emu, port) = emulator(&["rangefinder", "--protocol", "benewake", "--seconds", "20"]);
    let t = Instant::now();
    let out = support::ylgs()
        .args([
            "probe",
            "rangefinder",
            "--port",
            &port,
            "--protocol",
            "jrt",
            "--count",
            "5",
            "--timeout-s",
            "30",
        ])
        .output()
        .unwrap();
    assert!(!out.status.success());
    // It stops once plenty of bytes did not parse, not at the 30 s timeout.
    assert!(
        t.elapsed() < Duration::from_secs(15),
        "the probe waited {:?}: it should stop once bytes arrive that do not parse",
        t.elapsed()
    );
    let err = String::from_utf8_lossy(&out.stderr);
    let line = err.trim();
    assert_eq!(line.lines().count(), 1, "{err}");
    assert!(line.starts_with(&format!("ylgs: {port}: ")), "{err}");
    assert!(line.contains("bytes arrived"), "{err}");
    assert!(line.contains("none parsed as jrt frames"), "{err}");
    assert!(
        line.contains("they look like benewake frames (try --protocol benewake)"),
        "{err}"
    );
    let v: serde_json::Value = serde_json::from_slice(
        &support::ylgs()
            .args([
                "probe",
                "rangefinder",
                "--port",
                &port,
                "--protocol",
                "ascii",
                "--json",
            ])
            .output()
            .unwrap()
            .stdout,
    )
    .unwrap();
    assert_eq!(v["looks_like"], "benewake", "{v}");
    assert!(v["bytes"].as_u64().unwrap() > 0, "{v}");
    emu.kill().ok();
    emu.wait().ok();
}

#[test]
#[ignore = "end-to-end: make test runs it"]
fn an_unplugged_rangefinder_is_reported_and_recovered_without_a_restart() {
    let link = support::tmp("serial", "rangefinder-link");
    let l = link.to_str().unwrap().to_owned();
    // A JRT-style rangefinder plugged in behind the link.
    let plug_in = || {
        emulator(&[
            "rangefinder",
            "--protocol",
            "jrt",
            "--link",
            &l,
            "--seconds",
            "120",
        ])
    };
    let (mut first, _) = plug_in();
    let mut config = ylgs::config::StationConfig::default_sim().unwrap();
    config.sim.realtime = false;
    config.devices.rangefinder = ylgs::config::DeviceKind::Serial;
    config.devices.rangefinder_port = Some(link.clone());
    config.devices.rangefinder_protocol = Some(RangeProtocol::Jrt);
    let opened = ylgs::station::open(config).unwrap();
    let engine = ylgs::engine::start(opened.station, None, Box::new(|| {})).unwrap();
    let wait_for = |what: &str, pred: &dyn Fn(&ylgs::engine::Event) -> bool| {
        let deadline = Instant::now() + Duration::from_secs(30);
        while Instant::now() < deadline {
            if let Ok(e) = engine.events().recv_timeout(Duration::from_millis(100))
                && pred(&e)
            {
                return e;
            }
        }
        panic!("timed out after 30 s waiting for the {what} event");
    };
    // Running: ranges arrive.
    let wait_for_range = |what: &str| {
        support::wait_for(&format!("a range {what}"), Duration::from_secs(30), || {
            engine
                .latest()
                .and_then(|s| s.readings.range)
                .and_then(|r| r.distance_mm)
                .is_some()
        });
    };
    wait_for_range("from the serial rangefinder");
    // Unplugged.
    first.kill().ok();
    first.wait().ok();
    let lost = wait_for(
        "device lost",
        &|e| matches!(e, ylgs::engine::Event::DeviceLost { device, .. } if *device == ylgs::kinds::DeviceRole::Rangefinder),
    );
    eprintln!("{lost:?}");
    assert!(
        engine
            .latest()
            .unwrap()
            .camera
            .frame
            .as_ref()
            .is_some_and(|f| f.seq > 0),
        "the engine kept running"
    );
    // Plugged back (a new pseudo-terminal behind the same link).
    let (mut second, _) = plug_in();
    wait_for(
        "device back",
        &|e| matches!(e, ylgs::engine::Event::DeviceBack { device } if *device == ylgs::kinds::DeviceRole::Rangefinder),
    );
    wait_for_range("after the device came back");
    second.kill().ok();
    second.wait().ok();
}

#[test]
fn a_video_file_plays_as_a_camera_at_its_own_rate_and_loops() {
    use opencv::core::{Mat, Scalar, Size};
    use opencv::prelude::*;
    use ylgs::devices::Camera;
    use ylgs::devices::camera::{CameraSource, CaptureSettings, OpenCvCamera};
    let path = support::tmp("camera", "clip.avi");
    let fourcc = opencv::videoio::VideoWriter::fourcc('M', 'J', 'P', 'G').unwrap();
    let mut w = opencv::videoio::VideoWriter::new_def(
        path.to_str().unwrap(),
        fourcc,
        20.0,
        Size::new(64, 48),
    )
    .unwrap();
    assert!(w.is_opened().unwrap(), "OpenCV cannot write MJPG AVI here");
    for i in 0..10 {
        // Frame i is a flat grey of level 20·i.
        let m = Mat::new_rows_cols_with_default(
            48,
            64,
            opencv::core::CV_8UC3,
            Scalar::all(f64::from(20 * i)),
        )
        .unwrap();
        w.write(&m).unwrap();
    }
    w.release().unwrap();
    let settings = CaptureSettings {
        width: 64,
        height: 48,
        fps: 30.0,
        fourcc: None,
        exposure: Duration::from_millis(4),
        gain_db: 0.0,
    };
    let mut cam = OpenCvCamera::open(
        CameraSource::parse(path.to_str().unwrap()),
        settings.clone(),
    )
    .unwrap();
    let t0 = Instant::now();
    let mut levels = Vec::new();
    for _ in 0..15 {
        let f = cam.next_frame(Duration::from_secs(1)).unwrap();
        assert_eq!((f.image.width, f.image.height), (64, 48));
        levels.push(f.image.data[0]);
    }
    let took = t0.elapsed().as_secs_f64();
    // 15 frames at the file's 20 fps: about 0.7 s, not as fast as it decodes.
    assert!(took > 0.6, "played in {took:.2} s");
    // Frame 10 is the first again (JPEG moves a flat level by a little).
    assert!(
        (i32::from(levels[10]) - i32::from(levels[0])).abs() <= 3,
        "{levels:?}"
    );
    assert!((i32::from(levels[5]) - 100).abs() <= 4, "{levels:?}");
    // A missing device is an error that names it.
    let e = OpenCvCamera::open(CameraSource::parse("/dev/video-none"), settings)
        .err()
        .unwrap();
    assert!(e.to_string().contains("/dev/video-none"), "{e}");
}
