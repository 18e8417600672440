//! The simulated station through the device traits, and the dataset and
//! bench commands as a user runs them.

use std::time::Duration;

use ylgs::config::StationConfig;
use ylgs::devices::RangeStatus;
use ylgs::geometry::GalvoCodes;
use ylgs::station;

use crate::support;
use support::{run_ok, ylgs};

#[test]
fn devices_work_through_their_traits() {
    let mut c = StationConfig::default_sim().unwrap();
    c.sim.realtime = false;
    let opened = station::open(c).unwrap();
    let mut s = opened.station;
    assert_eq!(s.camera.resolution(), (1280, 720));
    let a = s.camera.next_frame(Duration::from_secs(1)).unwrap();
    let b = s.camera.next_frame(Duration::from_secs(1)).unwrap();
    assert_eq!(b.seq, a.seq + 1);
    let dt = (b.timestamp - a.timestamp).as_secs_f64();
    assert!((dt - 1.0 / 30.0).abs() < 1e-6, "{dt}");
    assert_eq!(a.image.data.len(), 1280 * 720 * 3);
    assert!(s.camera.set_exposure(Duration::from_millis(2)).is_ok());
    assert!(s.camera.set_exposure(Duration::from_millis(50)).is_err());
    assert!(s.camera.set_gain_db(40.0).is_err());
    s.galvo.command(GalvoCodes { x: 33000, y: 32000 }).unwrap();
    let r = s
        .rangefinder
        .single_shot(Duration::from_millis(100))
        .unwrap();
    let st = s.galvo.state().unwrap();
    assert_eq!(st.commanded, GalvoCodes { x: 33000, y: 32000 });
    assert!(st.settled, "5 ms of measurement is plenty to settle");
    if r.status == RangeStatus::Ok {
        let d = r.distance_mm.unwrap();
        assert!((900.0..1600.0).contains(&d), "{d}");
    }
    assert!(
        s.rangefinder
            .next_reading(Duration::from_millis(10))
            .is_err()
    );
    s.rangefinder.set_continuous(true).unwrap();
    assert!(
        s.rangefinder
            .next_reading(Duration::from_millis(10))
            .is_ok()
    );
    // Out-of-range angle commands are refused with the device named.
    let e = s
        .galvo
        .command_angles(ylgs::geometry::MirrorAngles {
            x_rad: 0.5,
            y_rad: 0.0,
        })
        .unwrap_err();
    assert!(
        e.to_string()
            .starts_with("sim galvo: galvo angle is out of range"),
        "{e}"
    );
}

#[test]
fn dataset_command_writes_a_valid_yolo_dataset() {
    let dir = std::env::temp_dir().join(format!("ylgs-ds-{}", std::process::id()));
    std::fs::remove_dir_all(&dir).ok();
    run_ok(ylgs().args([
        "dataset",
        "--out",
        dir.to_str().unwrap(),
        "--n",
        "24",
        "--seed",
        "5",
    ]));
    let yaml = std::fs::read_to_string(dir.join("data.yaml")).unwrap();
    assert!(yaml.contains("names:\n  0: laser"), "{yaml}");
    let (mut images, mut lines, mut empty) = (0, 0, 0);
    for split in ["train", "val"] {
        for e in std::fs::read_dir(dir.join("images").join(split)).unwrap() {
            let p = e.unwrap().path();
            images += 1;
            let stem = p.file_stem().unwrap().to_str().unwrap().to_owned();
            let label =
                std::fs::read_to_string(dir.join("labels").join(split).join(format!("{stem}.txt")))
                    .unwrap();
            if label.trim().is_empty() {
                empty += 1;
            }
            for line in label.lines() {
                let f: Vec<&str> = line.split_whitespace().collect();
                assert_eq!(f.len(), 5, "{line}");
                assert_eq!(f[0], "0");
                for v in &f[1..] {
                    let v: f64 = v.parse().unwrap();
                    assert!((0.0..=1.0).contains(&v), "{line}");
                }
                lines += 1;
            }
            let img = ylgs::vision::image_io::read_image(&p).unwrap();
            assert_eq!((img.width, img.height), (320, 320));
        }
    }
    assert_eq!(images, 24);
    assert!(lines >= 8, "only {lines} spots in 24 images");
    assert!(empty >= 1, "no negative images");
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn dataset_composites_use_real_photos_but_not_the_detector_tests_own() {
    let dir = std::env::temp_dir().join(format!("ylgs-dsc-{}", std::process::id()));
    std::fs::remove_dir_all(&dir).ok();
    let out = run_ok(ylgs().args([
        "dataset",
        "--out",
        dir.to_str().unwrap(),
        "--n",
        "30",
        "--size",
        "160",
        "--composites",
        "1",
        "--val-fraction",
        "0",
    ]));
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(v["composites"].as_u64(), Some(30), "{v}");
    assert!(v["with_spot"].as_u64().unwrap() >= 10, "{v}");
    let img = ylgs::vision::image_io::read_image(&dir.join("images/train/000000.jpg")).unwrap();
    assert_eq!((img.width, img.height), (160, 160));
    let held_out = ylgs::sim::dataset::training_backgrounds(std::path::Path::new(
        ylgs::vision::composite::OPENCV_DOC_DATA,
    ))
    .unwrap();
    assert!(held_out.len() > 20);
    for name in ylgs::vision::composite::BACKGROUNDS {
        assert!(
            !held_out.iter().any(|p| p.ends_with(name)),
            "{name} is a test image"
        );
    }
    std::fs::remove_dir_all(&dir).ok();
    let err = dataset_stderr(&["--composites", "1.5"]);
    assert!(
        err.contains("--composites: expected a fraction 0–1, found 1.5"),
        "{err}"
    );
    let err = dataset_stderr(&[
        "--composites",
        "0.5",
        "--backgrounds",
        "/nonexistent/photos",
    ]);
    assert!(
        err.contains("--backgrounds /nonexistent/photos: cannot read the folder"),
        "{err}"
    );
}

/// What `ylgs dataset` says on stderr for three images and `extra`.
fn dataset_stderr(extra: &[&str]) -> String {
    let out = ylgs()
        .args(["dataset", "--out", "/tmp/x", "--n", "3"])
        .args(extra)
        .output()
        .unwrap();
    assert!(!out.status.success());
    String::from_utf8_lossy(&out.stderr).into_owned()
}

#[test]
fn dataset_command_rejects_bad_arguments_in_one_sentence() {
    let out = ylgs()
        .args(["dataset", "--out", "/tmp/x", "--n", "0"])
        .output()
        .unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(err.trim(), "ylgs: --n: expected at least 1 image");
    let err = dataset_stderr(&["--size", "5000"]);
    assert!(
        err.contains("--size: expected 32–720 px, found 5000"),
        "{err}"
    );
}

#[test]
fn a_broken_station_file_is_named_in_the_error() {
    let p = std::env::temp_dir().join(format!("ylgs-bad-{}.toml", std::process::id()));
    std::fs::write(&p, "schema_version = 1\nname = 3\n").unwrap();
    let out = ylgs()
        .args([
            "snapshot",
            "--out",
            "/tmp/never.png",
            "--station",
            p.to_str().unwrap(),
        ])
        .output()
        .unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.starts_with(&format!("ylgs: {}: ", p.display())),
        "{err}"
    );
    assert_eq!(err.trim().lines().count(), 1, "{err}");
    std::fs::remove_file(&p).ok();
}
