//! UI tests with egui_kittest: what the window shows.

use egui_kittest::Harness;
use egui_kittest::kittest::{NodeT, Queryable};
use ylgs::ui::{StationInfo, YlgsApp};

use crate::support;

fn info() -> StationInfo {
    StationInfo {
        version: "0.1.0".into(),
        opencv: "OpenCV 4.6.0".into(),
        onnx_runtime: "ONNX Runtime unavailable: test".into(),
        station: None,
        calibration: Vec::new(),
    }
}

#[test]
fn window_shows_title_and_probed_facts() {
    let mut app = YlgsApp::new(info());
    app.settings.tab = ylgs::ui::Tab::Devices;
    let mut harness = Harness::new_ui(|ui| app.show(ui));
    harness.run();
    harness.get_by_label("YLGS");
    harness.get_by_label("OpenCV 4.6.0");
    harness.get_by_label("ONNX Runtime unavailable: test");
}

#[test]
fn without_a_station_the_window_says_so() {
    let mut app = YlgsApp::new(info());
    app.settings.tab = ylgs::ui::Tab::Devices;
    let mut harness = Harness::new_ui(|ui| app.show(ui));
    harness.run();
    harness.get_by_label("Station: none configured");
}

fn sim_engine() -> ylgs::engine::EngineHandle {
    let mut c = ylgs::config::StationConfig::default_sim().unwrap();
    c.sim.realtime = false;
    let opened = ylgs::station::open(c).unwrap();
    ylgs::engine::start(opened.station, None, Box::new(|| {})).unwrap()
}

fn wait_for_snapshot(e: &ylgs::engine::EngineHandle) {
    support::wait_for("a snapshot from the engine", SECS_30, || {
        e.latest().is_some()
    });
}

/// How long a UI test waits for the engine to do what it was asked.
const SECS_30: std::time::Duration = std::time::Duration::from_secs(30);

/// Waits for the engine to run `scheme`.
fn wait_for_scheme(engine: &ylgs::engine::EngineHandle, scheme: ylgs::engine::pipeline::Scheme) {
    support::wait_for(&format!("the engine to run {scheme:?}"), SECS_30, || {
        engine.latest().is_some_and(|s| s.facts.scheme == scheme)
    });
}

#[test]
fn live_station_shows_its_devices() {
    let engine = sim_engine();
    wait_for_snapshot(&engine);
    let mut app = YlgsApp::with_engine(info(), engine, 1200.0);
    app.settings.tab = ylgs::ui::Tab::Devices;
    let mut harness = Harness::builder()
        .with_size(egui::vec2(1400.0, 860.0))
        .build_ui(|ui| app.show(ui));
    harness.run();
    harness.get_by_label("simulated station");
    harness.get_by_label("Galvo");
    harness.get_by_label("Range");
}

#[test]
fn clicking_the_live_view_steers_the_galvo() {
    let engine = sim_engine();
    wait_for_snapshot(&engine);
    // Where a click on the picture centre must aim: the calibration in force
    // (calib/, nominal where empty), through the centre pixel at 1200 mm.
    let config = ylgs::config::StationConfig::default_sim().unwrap();
    let cal = ylgs::calibration::set::CalibrationSet::load(std::path::Path::new("calib"), &config);
    let ray = cal
        .camera
        .pixel_to_ray(&nalgebra::Point2::new(640.0, 360.0))
        .unwrap()
        .into_inner();
    let expected = cal
        .galvo
        .codes_for_target_in_cam(&nalgebra::Point3::from(ray * (1200.0 / ray.z)))
        .unwrap();
    let mut app = YlgsApp::with_engine(info(), engine, 1200.0);
    {
        let mut harness = Harness::builder()
            .with_size(egui::vec2(1400.0, 860.0))
            .build_ui(|ui| app.show(ui));
        harness.run();
        harness.get_by_role(egui::accesskit::Role::Image).click();
        harness.run();
    }
    let engine = app.into_engine().unwrap();
    let near = |c: ylgs::geometry::GalvoCodes| {
        (i32::from(c.x) - i32::from(expected.x)).abs() <= 60
            && (i32::from(c.y) - i32::from(expected.y)).abs() <= 60
    };
    let commanded = || engine.latest().unwrap().readings.galvo.unwrap().commanded;
    support::wait_for(
        &format!("the galvo to aim at the clicked pixel ({expected:?})"),
        SECS_30,
        || near(commanded()),
    );
    // The click paused the tracking loop: the aim stays while frames go by.
    let now = commanded();
    let seq = |e: &ylgs::engine::EngineHandle| {
        e.latest()
            .and_then(|s| s.camera.frame.as_ref().map(|f| f.seq))
            .unwrap_or(0)
    };
    let from = seq(&engine);
    support::wait_for("ten more frames", SECS_30, || {
        assert_eq!(commanded(), now, "the loop took the galvo back");
        seq(&engine) >= from + 10
    });
}

/// Types `path` into the layout page's field and presses Import.
fn import_layout(harness: &mut Harness<'_>, path: &std::path::Path) {
    harness.get_by_label("Layout CSV").focus();
    harness.run();
    harness
        .get_by_label("Layout CSV")
        .type_text(path.to_str().unwrap());
    harness.run();
    harness.get_by_label("Import").click();
    harness.run();
}

fn harness_for(app: &mut YlgsApp) -> Harness<'_> {
    Harness::builder()
        .with_size(egui::vec2(1500.0, 900.0))
        .build_ui(|ui| app.show(ui))
}

#[test]
fn switching_the_scheme_reaches_the_engine() {
    let engine = sim_engine();
    wait_for_snapshot(&engine);
    let mut app = YlgsApp::with_engine(info(), engine, 1200.0);
    {
        let mut harness = harness_for(&mut app);
        harness.run();
        harness.get_by_label("ArUco").click();
        harness.run();
    }
    let engine = app.into_engine().unwrap();
    wait_for_scheme(&engine, ylgs::engine::pipeline::Scheme::Aruco);
}

#[test]
fn importing_a_layout_with_errors_lists_the_line() {
    let dir = std::env::temp_dir().join(format!("ylgs-ui-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let bad = dir.join("bad-layout.csv");
    std::fs::write(&bad, "id,x_mm,y_mm\n1,0,0\n2,abc,5\n").unwrap();
    let mut app = YlgsApp::new(info());
    app.settings.tab = ylgs::ui::Tab::Layout;
    let mut harness = harness_for(&mut app);
    harness.run();
    import_layout(&mut harness, &bad);
    harness.get_by_label_contains("line 3");
    harness.get_by_label_contains("not imported");
}

#[test]
fn a_good_layout_import_is_listed_in_the_recent_files() {
    let dir = std::env::temp_dir().join(format!("ylgs-ui-good-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let good = dir.join("good-layout.csv");
    std::fs::write(&good, "id,x_mm,y_mm\n1,0,0\n2,40,5\n3,80,0\n").unwrap();
    let mut app = YlgsApp::new(info());
    app.settings.tab = ylgs::ui::Tab::Layout;
    {
        let mut harness = harness_for(&mut app);
        harness.run();
        import_layout(&mut harness, &good);
        harness.get_by_label_contains("3 holes imported");
    }
    assert_eq!(
        app.settings.recent_layouts,
        vec![good.display().to_string()]
    );
}

#[test]
fn overlay_toggles_are_kept_in_the_settings() {
    let mut app = YlgsApp::new(info());
    {
        let mut harness = harness_for(&mut app);
        harness.run();
        harness.get_by_label("Overlays").click();
        harness.run();
        harness.get_by_label("Tip crosshair").click();
        harness.run();
    }
    assert!(!app.settings.overlays.tip);
    assert!(
        app.settings.overlays.spot,
        "only the clicked overlay changed"
    );
    // The settings survive a round trip through eframe's storage format.
    let text = serde_json::to_string(&app.settings).unwrap();
    let back: ylgs::ui::Settings = serde_json::from_str(&text).unwrap();
    assert_eq!(back, app.settings);
    let old: ylgs::ui::Settings = serde_json::from_str("{}").unwrap();
    assert!(old.overlays.tip, "missing fields take their defaults");
}

#[test]
fn the_error_plot_shows_a_loaded_evaluation_beside_the_paper() {
    let dir = std::env::temp_dir().join(format!("ylgs-ui-plot-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let eval = dir.join("eval.json");
    std::fs::write(
        &eval,
        r#"{"schemes": {"ylgs": {"groups": [{"distance_m": 0.9, "rmse_mm": 0.5, "mae_mm": 0.4, "max_mm": 1.0, "n": 9}], "avg_rmse_mm": 0.5, "avg_mae_mm": 0.4}}}"#,
    )
    .unwrap();
    let mut app = YlgsApp::new(info());
    app.settings.tab = ylgs::ui::Tab::ErrorPlot;
    app.settings.eval_json = eval.display().to_string();
    let settings = app.settings.clone();
    let mut app = app.with_settings(settings);
    let mut harness = harness_for(&mut app);
    harness.run();
    harness.get_by_label_contains("1 evaluated scheme(s), solid; dashed: the paper's Tables 3–5");
}

/// A private copy of the shared calibrated station (the CLI chain, made once
/// per test run).
fn calibrated_dir() -> std::path::PathBuf {
    support::calibrated_station().copy("ui-weld")
}

#[test]
#[ignore = "end-to-end: make test runs it"]
fn a_simulated_weld_highlights_its_hole_and_names_it_last_welded() {
    let dir = calibrated_dir();
    let mut config = ylgs::config::StationConfig::default_sim().unwrap();
    config.sim.realtime = false;
    let cal = ylgs::calibration::set::CalibrationSet::load(&dir, &config);
    let pipeline = ylgs::engine::pipeline::Pipeline::new(&config, cal).unwrap();
    let layout = Some(config.plate.layout.build());
    let opened = ylgs::station::open(config).unwrap();
    let engine = ylgs::engine::start_with(
        opened.station,
        ylgs::engine::EngineSetup {
            pipeline,
            scheme: ylgs::engine::pipeline::Scheme::Ylgs,
            layout,
            journal: None,
            calib_dir: dir.clone(),
            sim_technician: None,
            record: Default::default(),
            recorder: None,
            command_source: None,
            replay: None,
        },
        Box::new(|| {}),
    )
    .unwrap();
    let mut app = YlgsApp::with_engine(info(), engine, 1200.0);
    let mut harness = harness_for(&mut app);
    let started = std::time::Instant::now();
    loop {
        harness.run();
        if harness
            .query_by_label_contains("weld recorded: hole")
            .is_some()
        {
            break;
        }
        assert!(
            started.elapsed() < std::time::Duration::from_secs(120),
            "no weld recorded in two minutes"
        );
        // The event log page lists each weld.
        harness.get_by_label("Events").click();
        std::thread::sleep(std::time::Duration::from_millis(50));
    }
    let node = harness.get_by_label_contains("weld recorded: hole");
    let line = node
        .accesskit_node()
        .label()
        .or_else(|| node.value())
        .unwrap_or_default();
    let hole = line
        .split("hole ")
        .nth(1)
        .and_then(|s| s.split(' ').next())
        .unwrap()
        .to_owned();
    harness.get_by_label("Hole map").click();
    harness.run();
    // The big "last welded" index and the progress count, on the hole map
    // and in the operator view.
    assert!(harness.query_all_by_label(&hole).count() >= 2);
    assert!(harness.query_all_by_label_contains("/ 95").count() >= 2);
}

/// An engine on the simulated station whose calibrations live in `dir`,
/// with the simulator's scenario as the technician's hands.
fn engine_calibrating_into(dir: &std::path::Path) -> ylgs::engine::EngineHandle {
    let mut config = ylgs::config::StationConfig::default_sim().unwrap();
    config.sim.realtime = false;
    let cal = ylgs::calibration::set::CalibrationSet::load(dir, &config);
    let pipeline = ylgs::engine::pipeline::Pipeline::new(&config, cal).unwrap();
    let opened = ylgs::station::open(config.clone()).unwrap();
    let sim = opened
        .control
        .map(|control| ylgs::calibration::jobs::SimTechnician { control, config });
    ylgs::engine::start_with(
        opened.station,
        ylgs::engine::EngineSetup {
            sim_technician: sim,
            ..ylgs::engine::EngineSetup::new(
                pipeline,
                ylgs::engine::pipeline::Scheme::Ylgs,
                dir.to_path_buf(),
            )
        },
        Box::new(|| {}),
    )
    .unwrap()
}

/// The app on the calibration page of an engine calibrating into a fresh
/// folder (returned).
fn calibration_page(tag: &str) -> (std::path::PathBuf, YlgsApp) {
    let dir = std::env::temp_dir().join(format!("ylgs-ui-{tag}-{}", std::process::id()));
    std::fs::remove_dir_all(&dir).ok();
    std::fs::create_dir_all(&dir).unwrap();
    let engine = engine_calibrating_into(&dir);
    wait_for_snapshot(&engine);
    let mut app = YlgsApp::with_engine(info(), engine, 1200.0);
    app.settings.tab = ylgs::ui::Tab::Calibration;
    (dir, app)
}

/// Runs the harness until a label containing `text` shows (or panics).
fn run_until(harness: &mut Harness<'_>, text: &str, secs: u64) {
    let started = std::time::Instant::now();
    loop {
        harness.run();
        if harness.query_by_label_contains(text).is_some() {
            return;
        }
        assert!(
            started.elapsed() < std::time::Duration::from_secs(secs),
            "{text:?} never showed"
        );
        std::thread::sleep(std::time::Duration::from_millis(20));
    }
}

#[test]
#[ignore = "end-to-end: make test runs it"]
fn the_rangefinder_wizard_runs_on_the_simulated_station_and_saves_with_a_backup() {
    let (dir, mut app) = calibration_page("wizard");
    let file = dir.join("range.toml");
    let mut harness = harness_for(&mut app);
    for round in 0..2 {
        harness.run();
        harness.get_by_label("Rangefinder").click();
        harness.run();
        harness.get_by_label("Start").click();
        // The verdict shows what was measured beside the threshold.
        run_until(&mut harness, "PASS (measured RMS ", 60);
        assert!(
            harness
                .query_by_label_contains("; threshold RMS ≤ 2.27 mm)")
                .is_some(),
            "round {round}: the verdict does not show the threshold"
        );
        harness.get_by_label("Save").click();
        run_until(&mut harness, "Saved to", 30);
        assert!(file.is_file(), "round {round}: no range.toml written");
        // The calibration report is written beside it, and named.
        run_until(&mut harness, "Calibration report: ", 5);
    }
    let reports: Vec<_> = std::fs::read_dir(&dir)
        .unwrap()
        .filter_map(|e| e.ok())
        .filter(|e| {
            let name = e.file_name().to_string_lossy().into_owned();
            name.starts_with("report-") && name.ends_with(".pdf")
        })
        .collect();
    assert!(
        !reports.is_empty(),
        "no calibration report in {}",
        dir.display()
    );
    // The second save kept the first as the backup.
    assert!(dir.join("range.toml.bak").is_file());
}

#[test]
fn cancelling_the_galvo_wizard_changes_nothing() {
    let (dir, mut app) = calibration_page("cancel");
    let mut harness = harness_for(&mut app);
    harness.run();
    harness.get_by_label("Galvo").click();
    harness.run();
    harness.get_by_label("Start").click();
    run_until(&mut harness, "Now: raster", 60);
    harness.get_by_label("Cancel").click();
    run_until(&mut harness, "Stopped: cancelled by the technician", 60);
    assert!(
        !dir.join("galvo.toml").exists(),
        "a cancelled job wrote a file"
    );
}

#[test]
fn the_hole_map_draws_each_state_in_its_colour() {
    use std::sync::Arc;
    use ylgs::layout::{Hole, Layout};
    // A 5 × 4 grid: two welded, one under the tip, the next in sequence,
    // and the last welded.
    let holes: Vec<Hole> = (0..20)
        .map(|i| Hole {
            id: format!("{}", i + 1),
            x_mm: f64::from(i % 5) * 30.0 - 60.0,
            y_mm: f64::from(i / 5) * 30.0 - 45.0,
            diameter_mm: 19.0,
            sequence: i as usize,
            row: None,
            col: None,
        })
        .collect();
    let mut welded = vec![false; 20];
    welded[0] = true;
    welded[1] = true;
    welded[2] = true;
    let state = ylgs::engine::HoleMapState {
        layout: Arc::new(Layout {
            name: "grid".into(),
            holes,
            source: None,
        }),
        welded: Arc::new(welded),
        next: Some(3),
        last_welded: Some(2),
    };
    let mut view = ylgs::ui::hole_map::HoleMapView::default();
    let mut stats = ylgs::ui::hole_map::HoleMapStats::default();
    let mut harness = Harness::builder()
        .with_size(egui::vec2(420.0, 380.0))
        .wgpu()
        .build_ui(|ui| stats = view.show(ui, &state, Some(12)));
    harness.run();
    harness.get_by_label("3");
    harness.get_by_label("3 / 20");
    harness.snapshot("hole_map_states");
    drop(harness);
    assert_eq!(stats.drawn, 20);
    assert!(stats.labels >= 20, "labels are drawn when holes are large");
}

#[test]
#[ignore = "end-to-end: make test runs it"]
fn the_camera_wizard_fits_the_lens_from_the_simulated_board_and_discards_on_request() {
    let (dir, mut app) = calibration_page("camera");
    let mut harness = harness_for(&mut app);
    harness.run();
    harness.get_by_label("Camera").click();
    harness.run();
    harness.get_by_label("Start").click();
    run_until(&mut harness, "PASS (measured RMS ", 120);
    assert!(
        harness
            .query_by_label_contains("px; threshold RMS ≤ 0.5 px)")
            .is_some()
    );
    harness.get_by_label_contains("coverage map");
    harness.get_by_label_contains("worst view");
    // Each parameter's uncertainty, and every view with its error.
    let lens = harness.get_by_label_contains("  fy ");
    assert!(format!("{lens:?}").contains(" ± "), "{lens:?}");
    harness.get_by_label_contains("projection uncertainty");
    harness.get_by_label("Per-view errors (24 views)");
    let first = harness.get_by_label_contains("sim-view-00 ");
    let line = first
        .accesskit_node()
        .label()
        .or_else(|| first.value())
        .unwrap_or_default();
    assert!(line.contains(" px ") && line.ends_with("used"), "{line:?}");
    harness.get_by_label("Discard").click();
    harness.run();
    harness.get_by_label("Start");
    assert!(
        !dir.join("camera.yaml").exists(),
        "a discarded result was written"
    );
}

/// The label whose text contains `text`, as its text.
fn label_text(harness: &Harness<'_>, text: &str) -> String {
    let node = harness.get_by_label_contains(text);
    node.accesskit_node()
        .label()
        .or_else(|| node.value())
        .unwrap_or_default()
}

/// The camera wizard's guided capture started on the simulated station.
fn guided_capture(harness: &mut Harness<'_>) {
    harness.run();
    harness.get_by_label("Camera").click();
    harness.run();
    harness.get_by_label("Guided capture").click();
    run_until(
        harness,
        "Next view: inside the yellow box on the live view",
        30,
    );
}

#[test]
fn the_guided_capture_shows_its_target_and_refuses_a_shaken_view_with_the_reason() {
    let (_dir, mut app) = calibration_page("guided");
    {
        let mut harness = harness_for(&mut app);
        guided_capture(&mut harness);
        let hint = label_text(&harness, "Next view: ");
        assert!(hint.contains("tilt ≈") || hint.contains("square"), "{hint}");
        harness.get_by_label("Take view (hand shaking)").click();
        run_until(&mut harness, "Refused: blurred: the board's edges are ", 30);
        harness.get_by_label("Guided capture — views kept: 0");
        harness.get_by_label("Take view").click();
        run_until(&mut harness, "Guided capture — views kept: 1", 30);
        assert!(
            harness.query_by_label_contains("Refused:").is_none(),
            "the refusal stayed after a view was kept"
        );
        harness.get_by_label("view-01");
    }
    // The engine's snapshot holds the target box inside the picture.
    let engine = app.into_engine().unwrap();
    let snap = engine.latest().unwrap();
    let g = snap
        .session
        .guided
        .as_ref()
        .expect("no guided capture in the snapshot");
    let t = g.target.as_ref().expect("no target box");
    assert!(t.min_px[0] >= 0.0 && t.min_px[1] >= 0.0, "{t:?}");
    assert!(t.max_px[0] <= f64::from(g.width_px) && t.max_px[1] <= f64::from(g.height_px));
    assert!(t.max_px[0] - t.min_px[0] > 100.0, "{t:?}");
}

#[test]
fn a_finished_guided_capture_saves_its_views_beside_the_calibration() {
    let (dir, mut app) = calibration_page("guided-save");
    let mut harness = harness_for(&mut app);
    guided_capture(&mut harness);
    for n in 1..=10 {
        harness.get_by_label("Take view").click();
        run_until(
            &mut harness,
            &format!("Guided capture — views kept: {n}"),
            30,
        );
    }
    harness.get_by_label("Finish").click();
    run_until(&mut harness, "PASS (measured RMS ", 60);
    harness.get_by_label("Save").click();
    run_until(&mut harness, "Saved to", 30);
    assert!(dir.join("camera.yaml").is_file(), "no camera.yaml written");
    // calib/views/<calibration time>/view-NN.png, one per view kept.
    let stamps: Vec<_> = std::fs::read_dir(dir.join("views"))
        .unwrap()
        .map(|e| e.unwrap().path())
        .collect();
    assert_eq!(stamps.len(), 1, "{stamps:?}");
    let mut views: Vec<String> = std::fs::read_dir(&stamps[0])
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    views.sort();
    assert_eq!(views.len(), 10, "{views:?}");
    assert_eq!(views[0], "view-01.png");
    let img = ylgs::vision::image_io::read_image(&stamps[0].join("view-01.png")).unwrap();
    assert_eq!((img.width, img.height), (1280, 720));
}

#[test]
fn removing_a_guided_view_shrinks_the_list_and_refits() {
    let (_dir, mut app) = calibration_page("guided-remove");
    let mut harness = harness_for(&mut app);
    guided_capture(&mut harness);
    for n in 1..=4 {
        harness.get_by_label("Take view").click();
        run_until(
            &mut harness,
            &format!("Guided capture — views kept: {n}"),
            30,
        );
    }
    run_until(&mut harness, "RMS ", 10);
    let before = label_text(&harness, "RMS ");
    assert!(before.contains("over 4 views"), "{before}");
    harness.get_by_label("Remove view-02").click();
    run_until(&mut harness, "Guided capture — views kept: 3", 30);
    assert!(
        harness.query_by_label("view-02").is_none(),
        "view-02 is still listed"
    );
    let after = label_text(&harness, "RMS ");
    assert!(after.contains("over 3 views"), "{after}");
    let rms = |l: &str| l.split_whitespace().nth(1).unwrap().parse::<f64>().unwrap();
    assert_ne!(
        rms(&before),
        rms(&after),
        "the fit did not change: {before} / {after}"
    );
    harness.get_by_label("Undo last view").click();
    run_until(&mut harness, "Guided capture — views kept: 2", 30);
    assert!(
        harness.query_by_label("view-04").is_none(),
        "undo left view-04"
    );
}

#[test]
fn the_settings_page_switches_the_rangefinder_to_a_serial_device_without_leaving_the_app() {
    // A JRT-style rangefinder emulator behind a fixed link.
    let link = std::env::temp_dir().join(format!("ylgs-ui-rf-{}", std::process::id()));
    let mut emu = std::process::Command::new(env!("CARGO_BIN_EXE_ylgs"))
        .args([
            "emulate",
            "rangefinder",
            "--protocol",
            "jrt",
            "--seconds",
            "60",
            "--link",
        ])
        .arg(&link)
        .stdout(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    {
        use std::io::BufRead;
        let mut line = String::new();
        std::io::BufReader::new(emu.stdout.take().unwrap())
            .read_line(&mut line)
            .unwrap();
    }
    let engine = sim_engine();
    wait_for_snapshot(&engine);
    let mut config = ylgs::config::StationConfig::default_sim().unwrap();
    config.sim.realtime = false;
    let mut app = YlgsApp::with_engine(info(), engine, 1200.0).with_config(config);
    app.settings.tab = ylgs::ui::Tab::Settings;
    let mut harness = harness_for(&mut app);
    harness.run();
    harness.get_by_label("Rangefinder").click();
    harness.run();
    harness.get_by_label("serial").click();
    harness.run();
    harness.get_by_label("Rangefinder port").focus();
    harness.run();
    harness
        .get_by_label("Rangefinder port")
        .type_text(link.to_str().unwrap());
    harness.run();
    harness.get_by_label("Apply (restart the station)").click();
    harness.run();
    harness.get_by_label("Events").click();
    run_until(&mut harness, "restarted", 30);
    // The serial rangefinder is the one in use: unplugging it is reported.
    emu.kill().ok();
    emu.wait().ok();
    run_until(&mut harness, "rangefinder lost (", 30);
}

#[test]
fn the_settings_page_switches_modbus_on_and_the_plant_page_shows_it() {
    let engine = sim_engine();
    wait_for_snapshot(&engine);
    let mut config = ylgs::config::StationConfig::default_sim().unwrap();
    config.sim.realtime = false;
    let port = std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port();
    let mut app = YlgsApp::with_engine(info(), engine, 1200.0).with_config(config);
    app.settings.tab = ylgs::ui::Tab::Settings;
    let mut harness = harness_for(&mut app);
    harness.run();
    assert!(
        harness.query_by_label("Plant").is_none(),
        "no link, no page"
    );
    harness.get_by_label("Plant link").click();
    harness.run();
    harness.get_by_label("Modbus TCP server").click();
    harness.run();
    harness.get_by_label("Modbus address (ADDR:PORT)").focus();
    harness.run();
    harness.key_press_modifiers(egui::Modifiers::COMMAND, egui::Key::A);
    harness
        .get_by_label("Modbus address (ADDR:PORT)")
        .type_text(&format!("127.0.0.1:{port}"));
    harness.run();
    harness.get_by_label("Apply (restart the station)").click();
    harness.run();
    harness.get_by_label("Plant").click();
    harness.run();
    harness.get_by_label_contains(&format!("127.0.0.1:{port}"));
    harness.get_by_label("Modbus TCP");
    std::net::TcpStream::connect(("127.0.0.1", port)).expect("the Modbus server listens");
}

// ----- The operator view, the alarm strip, device state, calibration -----

use ylgs::engine::{Alarm, AlarmKind, Command, Snapshot};

/// A snapshot with nothing in it but a station name (the engine builds the
/// real ones; these tests set the fields they check).
fn bare_snapshot() -> Snapshot {
    Snapshot {
        seq: 1,
        clock: std::time::Duration::from_secs(10),
        facts: std::sync::Arc::new(ylgs::engine::StationFacts {
            station_name: "test station".into(),
            spot_detector: "classic".into(),
            scheme: ylgs::engine::pipeline::Scheme::Ylgs,
            devices: Vec::new(),
            calibration: Default::default(),
            procedure: None,
            verification: Default::default(),
        }),
        alarms: std::sync::Arc::new([]),
        camera: ylgs::engine::CameraView {
            fps: 30.0,
            ..Default::default()
        },
        readings: Default::default(),
        timing: ylgs::engine::FrameTiming {
            frame_ms: 5.0,
            stages: Vec::new(),
        },
        notes: Vec::new(),
        tracking: Default::default(),
        candidate: None,
        work: Default::default(),
        session: Default::default(),
    }
}

/// A layout of `n` holes 19 mm across (tolerance 4.75 mm), ids B1…Bn.
fn hole_state(n: usize) -> ylgs::engine::HoleMapState {
    use std::sync::Arc;
    let holes = (0..n)
        .map(|i| ylgs::layout::Hole {
            id: format!("B{}", i + 1),
            x_mm: i as f64 * 30.0,
            y_mm: 0.0,
            diameter_mm: 19.0,
            sequence: i,
            row: None,
            col: None,
        })
        .collect();
    ylgs::engine::HoleMapState {
        layout: Arc::new(ylgs::layout::Layout {
            name: "row".into(),
            holes,
            source: None,
        }),
        welded: Arc::new(vec![false; n]),
        next: None,
        last_welded: None,
    }
}

/// A snapshot of a tip at (12.34, −56.78, 3.21) mm on the plate with
/// 1σ = `sigma_mm`, over hole B7 (1.26 mm from its centre), after B6 of 95.
fn operator_snapshot(sigma_mm: f64) -> Snapshot {
    let mut s = bare_snapshot();
    s.tracking.tip = Some(ylgs::engine::TipView {
        estimate: ylgs::engine::pipeline::Estimate {
            scheme: ylgs::engine::pipeline::Scheme::Ylgs,
            tip_in_cam: nalgebra::Point3::new(10.0, 60.0, 1195.0),
            // √trace = σ: the variance split over the three axes.
            covariance: nalgebra::Matrix3::identity() * (sigma_mm * sigma_mm / 3.0),
            axis_in_cam: nalgebra::Vector3::new(0.0, 0.57, 0.82).normalize(),
            axis_covariance: nalgebra::Matrix3::identity() * 1e-4,
            at: s.clock,
        },
        in_plate: nalgebra::Point3::new(12.34, -56.78, 3.21),
        attitude: attitude(36.4, 3.21),
        pixel: None,
        nozzle_pixel: None,
    });
    s.candidate = Some(ylgs::engine::HoleUnderTip {
        index: 6,
        id: "B7".into(),
        distance_mm: 1.26,
    });
    s.work.last_welded = Some("B6".into());
    s.work.welds = 12;
    s.work.holes = Some(hole_state(95));
    std::sync::Arc::make_mut(&mut s.facts).procedure =
        Some(std::sync::Arc::new(ylgs::layout::procedure::Procedure {
            work_angle_deg: Some(ylgs::layout::procedure::Limits {
                min: Some(20.0),
                max: Some(50.0),
            }),
            ..Default::default()
        }));
    s
}

/// A harness drawing one page function with a context on `snap` and a
/// channel whose receiving end the test keeps.
fn page_harness<'a>(
    snap: &'a Snapshot,
    tx: &'a crossbeam_channel::Sender<Command>,
    page: fn(&mut egui::Ui, &ylgs::ui::ViewerContext<'_>),
) -> Harness<'a> {
    page_harness_sized(snap, tx, page, 260.0)
}

/// [`page_harness`] `height` px tall (the operator view's three rows).
fn page_harness_sized<'a>(
    snap: &'a Snapshot,
    tx: &'a crossbeam_channel::Sender<Command>,
    page: fn(&mut egui::Ui, &ylgs::ui::ViewerContext<'_>),
    height: f32,
) -> Harness<'a> {
    Harness::builder()
        .with_size(egui::vec2(1000.0, height))
        .wgpu()
        .build_ui(move |ui| {
            let ctx = ylgs::ui::ViewerContext {
                snapshot: Some(snap),
                commands: tx,
            };
            page(ui, &ctx);
        })
}

#[test]
fn the_operator_view_shows_the_tip_on_the_plate_its_sigma_and_the_hole() {
    let snap = operator_snapshot(2.0);
    let (tx, _rx) = crossbeam_channel::unbounded();
    let mut harness = page_harness_sized(&snap, &tx, ylgs::ui::operator_view::show, 340.0);
    harness.run();
    for text in ["12.3", "-56.8", "3.2", "±2.0", "B7", "B6", "12 / 95"] {
        harness.get_by_label(text);
    }
    harness.get_by_label("STANDOFF Z (mm)");
    harness.get_by_label("1.3 mm from centre");
    harness.get_by_label("within tolerance 4.8");
    harness.get_by_label("13 % welded");
    harness.snapshot("operator_view");
    drop(harness);
    // σ above the hole's tolerance says so.
    let snap = operator_snapshot(6.0);
    let mut harness = page_harness_sized(&snap, &tx, ylgs::ui::operator_view::show, 340.0);
    harness.run();
    harness.get_by_label("±6.0");
    harness.get_by_label("ABOVE tolerance 4.8");
}

#[test]
fn an_old_tip_estimate_is_shown_as_held_and_says_why() {
    let (tx, _rx) = crossbeam_channel::unbounded();
    let held = |snap: &Snapshot, why: &str| {
        let mut harness = page_harness_sized(snap, &tx, ylgs::ui::operator_view::show, 340.0);
        harness.run();
        assert!(
            harness.query_all_by_label(why).count() >= 4,
            "X, Y, Z and σ are marked {why:?}"
        );
    };
    let mut snap = operator_snapshot(2.0);
    snap.clock += std::time::Duration::from_secs(2);
    // No marker on the frame.
    held(&snap, "held: torch not in view");
    // The stickers seen, the loop aiming, no spot.
    snap.tracking.stickers = Some(vec![nalgebra::Point2::new(600.0, 300.0); 4]);
    snap.tracking.loop_state.target = Some(nalgebra::Point2::new(600.0, 300.0));
    held(&snap, "held: laser spot lost");
    // Markers and spot seen, yet no estimate holds: the torch moves.
    snap.tracking.loop_state.spot = Some(nalgebra::Point2::new(600.4, 300.2));
    held(&snap, "held: torch moving fast");
}

fn alarm(id: u64, kind: AlarmKind, message: &str, active: bool, acknowledged: bool) -> Alarm {
    Alarm {
        id,
        kind,
        message: message.into(),
        raised_unix_s: 1_700_000_000.0 + id as f64,
        active,
        acknowledged,
    }
}

#[test]
fn the_alarm_strip_shows_each_alarm_state_and_acknowledge_sends_the_command() {
    let mut snap = bare_snapshot();
    snap.alarms = std::sync::Arc::from(vec![
        alarm(
            1,
            AlarmKind::DeviceLost {
                device: ylgs::kinds::DeviceRole::Camera,
            },
            "camera lost: cannot open /nonexistent/cam.avi",
            true,
            false,
        ),
        alarm(
            2,
            AlarmKind::SecondWeld { hole: "B3".into() },
            "hole B3 welded a second time",
            false,
            false,
        ),
        alarm(
            3,
            AlarmKind::SpotLost,
            "laser spot not found for 1.4 s",
            true,
            true,
        ),
    ]);
    let (tx, rx) = crossbeam_channel::unbounded();
    {
        let mut harness = page_harness(&snap, &tx, ylgs::ui::alarm_strip::show);
        harness.run();
        harness.get_by_label("camera lost: cannot open /nonexistent/cam.avi");
        harness.get_by_label("hole B3 welded a second time");
        harness.get_by_label("3 listed, 2 unacknowledged");
        assert_eq!(harness.query_all_by_label("ACTIVE").count(), 2);
        assert_eq!(harness.query_all_by_label("cleared").count(), 1);
        assert_eq!(harness.query_all_by_label("UNACKNOWLEDGED").count(), 2);
        assert_eq!(harness.query_all_by_label("acknowledged").count(), 1);
        harness.snapshot("alarm_strip");
        harness.get_by_label("Acknowledge").click();
        harness.run();
    }
    assert_eq!(rx.try_recv(), Ok(Command::AcknowledgeAlarms));
    // Nothing to acknowledge: the button is disabled and sends nothing.
    let quiet = bare_snapshot();
    let mut harness = page_harness(&quiet, &tx, ylgs::ui::alarm_strip::show);
    harness.run();
    harness.get_by_label("none");
    let button = harness.get_by_label("Acknowledge");
    assert!(button.accesskit_node().is_disabled());
    button.click();
    harness.run();
    drop(harness);
    assert!(rx.try_recv().is_err());
}

/// Runs the app until a label containing `text` shows (or panics).
fn run_app_until(app: &mut YlgsApp, text: &str, secs: u64) {
    let mut harness = harness_for(app);
    run_until(&mut harness, text, secs);
}

#[test]
fn the_status_bar_says_the_camera_is_lost() {
    let mut config = ylgs::config::StationConfig::default_sim().unwrap();
    config.devices.camera = ylgs::config::DeviceKind::Opencv;
    config.devices.camera_source = Some("/nonexistent/cam.avi".into());
    let dir = std::env::temp_dir().join(format!("ylgs-ui-lost-{}", std::process::id()));
    let engine = ylgs::engine::launch(config, dir, Box::new(|| {})).unwrap();
    let mut app = YlgsApp::with_engine(info(), engine, 1200.0);
    let mut harness = harness_for(&mut app);
    run_until(&mut harness, "camera LOST since", 30);
    // The galvo and the rangefinder are simulated and answer; the alarm
    // strip lists the lost camera.
    harness.get_by_label("galvo simulated");
    harness.get_by_label("rangefinder simulated");
    harness.get_by_label_contains("camera lost:");
}

#[test]
fn a_corrupt_galvo_calibration_shows_the_red_banner_and_an_alarm_to_acknowledge() {
    let dir = std::env::temp_dir().join(format!("ylgs-ui-corrupt-{}", std::process::id()));
    std::fs::remove_dir_all(&dir).ok();
    std::fs::create_dir_all(&dir).unwrap();
    std::fs::write(
        dir.join("galvo.toml"),
        "schema_version = 1\nthis is not toml [",
    )
    .unwrap();
    let mut config = ylgs::config::StationConfig::default_sim().unwrap();
    config.sim.realtime = false;
    let engine = ylgs::engine::launch(config, dir.clone(), Box::new(|| {})).unwrap();
    let mut app = YlgsApp::with_engine(info(), engine, 1200.0);
    let mut harness = harness_for(&mut app);
    run_until(
        &mut harness,
        "UNCALIBRATED — welds are recorded as unverified",
        10,
    );
    let galvo = dir.join("galvo.toml").display().to_string();
    harness.get_by_label_contains(&format!("galvo: {galvo}"));
    // The alarm strip lists the uncalibrated station, active, until
    // acknowledged (other alarms may come and go meanwhile).
    let alarm = "galvo, tool, plate not from its own file; welds are unverified";
    harness.get_by_label_contains(alarm);
    assert!(harness.query_all_by_label("UNACKNOWLEDGED").count() >= 1);
    harness.get_by_label("Acknowledge").click();
    let started = std::time::Instant::now();
    while harness.query_all_by_label("acknowledged").count() == 0 {
        assert!(
            started.elapsed() < SECS_30,
            "the alarm was not shown acknowledged within {SECS_30:?}"
        );
        std::thread::sleep(std::time::Duration::from_millis(20));
        harness.run();
    }
    // Still active: it stays listed, and the banner stays.
    harness.get_by_label_contains(alarm);
    assert!(harness.query_all_by_label("ACTIVE").count() >= 1);
    harness.get_by_label("UNCALIBRATED — welds are recorded as unverified");
}

#[test]
fn function_keys_switch_pages_and_digits_switch_schemes() {
    let engine = sim_engine();
    wait_for_snapshot(&engine);
    let mut app = YlgsApp::with_engine(info(), engine, 1200.0);
    {
        let mut harness = harness_for(&mut app);
        harness.run();
        // The Keys menu lists them.
        harness.get_by_label("Keys").click();
        harness.run();
        harness.get_by_label("Error plot page");
        harness.get_by_label("acknowledge every alarm");
        harness.key_press(egui::Key::Escape);
        harness.run();
        harness.key_press(egui::Key::F3);
        harness.run();
        harness.get_by_label("Run evaluation");
        harness.key_press(egui::Key::F2);
        harness.run();
        assert!(harness.query_by_label("Run evaluation").is_none());
        harness.key_press(egui::Key::Num2);
        harness.run();
    }
    assert_eq!(app.settings.tab, ylgs::ui::Tab::Events);
    let engine = app.into_engine().unwrap();
    wait_for_scheme(&engine, ylgs::engine::pipeline::Scheme::Aruco);
}

#[test]
#[ignore = "end-to-end: make test runs it"]
fn run_evaluation_runs_on_the_engine_plots_ours_and_keeps_the_result() {
    let dir = std::env::temp_dir().join(format!("ylgs-ui-eval-{}", std::process::id()));
    std::fs::remove_dir_all(&dir).ok();
    std::fs::create_dir_all(&dir).unwrap();
    let store = dir.join("eval.json");
    // A station at its camera rate leaves the machine to the evaluation.
    let config = ylgs::config::StationConfig::default_sim().unwrap();
    let opened = ylgs::station::open(config).unwrap();
    let engine = ylgs::engine::start(opened.station, None, Box::new(|| {})).unwrap();
    wait_for_snapshot(&engine);
    // One distance, one condition: three trials.
    let small = ylgs::engine::EvaluationParams {
        reps: 1,
        conditions: vec![ylgs::config::Condition::Lab],
        distances_m: vec![1.2],
    };
    let mut app = YlgsApp::with_engine(info(), engine, 1200.0)
        .with_eval_store(store.clone())
        .with_eval_request(small);
    app.settings.tab = ylgs::ui::Tab::ErrorPlot;
    {
        let mut harness = harness_for(&mut app);
        harness.run();
        harness.get_by_label_contains("0 evaluated scheme(s)");
        harness.get_by_label("Run evaluation").click();
        run_until(&mut harness, "trials", 30);
        run_until(&mut harness, "5 evaluated scheme(s)", 120);
        harness.get_by_label_contains("1 repetition(s), lab");
        harness.get_by_label_contains("ylgs: ours");
    }
    let kept = std::fs::read_to_string(&store).unwrap();
    let curves = ylgs::ui::error_plot::parse_eval(&kept).unwrap();
    assert_eq!(curves.len(), 5);
    assert!(
        curves
            .iter()
            .any(|c| c.scheme == ylgs::kinds::Scheme::Ylgs && c.points.len() == 1)
    );
    assert_eq!(app.settings.eval_json, store.display().to_string());
    // The next start shows it again.
    let settings = app.settings.clone();
    let mut again = YlgsApp::new(info())
        .with_eval_store(store.clone())
        .with_settings(settings);
    again.settings.tab = ylgs::ui::Tab::ErrorPlot;
    run_app_until(&mut again, "5 evaluated scheme(s)", 5);
}

#[test]
fn a_recorded_station_says_rec_in_the_status_bar_and_closes_its_file() {
    let dir = std::env::temp_dir().join(format!("ylgs-ui-rec-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let file = dir.join("window.mcap");
    let (rec, thread) = ylgs::record::start(ylgs::record::RecordOptions {
        path: Some(file.clone()),
        max_bytes: None,
        split_ns: None,
        attachments: Vec::new(),
        session: vec![("station".into(), "simulated station".into())],
        clips: None,
    })
    .unwrap();
    let mut config = ylgs::config::StationConfig::default_sim().unwrap();
    config.sim.realtime = false;
    let engine =
        ylgs::engine::launch_recorded(config, dir.clone(), Box::new(|| {}), Some(rec)).unwrap();
    {
        let mut app = YlgsApp::with_engine(info(), engine, 1200.0);
        let mut harness = harness_for(&mut app);
        run_until(&mut harness, "REC window.mcap", 30);
        harness.get_by_label_contains("dropped");
    }
    // The window gone, its engine stopped: the recorder closes the file.
    let status = thread
        .finish_within(std::time::Duration::from_secs(10))
        .unwrap();
    assert!(status.messages > 0 && status.error.is_none(), "{status:?}");
    let (_, header) = ylgs::record::replay::ReplaySource::open(&file).unwrap();
    assert_eq!(header.devices.camera, "sim camera");
    assert_eq!(header.session["station"], "simulated station");
}

/// A file dropped on the window, as the window system hands it to egui.
#[derive(Debug)]
struct DroppedPath(std::path::PathBuf);

impl egui::DroppedFile for DroppedPath {
    fn path(&self) -> &std::path::Path {
        &self.0
    }

    fn bytes(&self) -> Result<Vec<u8>, String> {
        std::fs::read(&self.0).map_err(|e| e.to_string())
    }
}

/// Runs the harness until one label or more containing `text` show
/// (`shown`), or none does (or panics).
fn run_until_shown(harness: &mut Harness<'_>, text: &str, shown: bool, secs: u64) {
    let started = std::time::Instant::now();
    loop {
        harness.run();
        if harness.query_all_by_label_contains(text).next().is_some() == shown {
            return;
        }
        assert!(
            started.elapsed() < std::time::Duration::from_secs(secs),
            "{text:?} never {}",
            if shown { "showed" } else { "went" }
        );
        std::thread::sleep(std::time::Duration::from_millis(20));
    }
}

#[test]
#[ignore = "end-to-end: make test runs it"]
fn a_recording_dropped_on_the_window_replays_frame_by_frame_to_its_weld_on_the_hole_map() {
    let cal = support::calibrated_station();
    let dir = support::tmp_dir("ui-replay");
    let file = dir.join("session.mcap");
    let live = support::run_ok(
        support::ylgs()
            .args(["run", "--headless", "--fast", "--seconds", "5", "--json"])
            .args(["--calib-dir", cal.dir_str()])
            .arg("--record")
            .arg(&file),
    );
    let hole = String::from_utf8_lossy(&live.stdout)
        .lines()
        .filter_map(|l| serde_json::from_str::<serde_json::Value>(l).ok())
        .find(|v| v["event"] == "weld_recorded")
        .map(|v| v["hole"].as_str().unwrap().to_owned())
        .expect("the 5 s run welds a hole");
    let engine = sim_engine();
    wait_for_snapshot(&engine);
    let mut app = YlgsApp::with_engine(info(), engine, 1200.0);
    let mut harness = harness_for(&mut app);
    harness.run();
    harness
        .input_mut()
        .dropped_files
        .push(std::sync::Arc::new(DroppedPath(file.clone())));
    run_until_shown(&mut harness, "REPLAY session.mcap", true, 30);
    // Paused on the first frame; a frame at a time, forward and back.
    run_until(&mut harness, "frame 1 /", 30);
    for n in 2..=4 {
        harness.get_by_label("Step forward").click();
        run_until(&mut harness, &format!("frame {n} /"), 30);
    }
    harness.get_by_label("Step back").click();
    run_until(&mut harness, "frame 3 /", 30);
    // Nothing welded yet in the replayed session.
    harness.get_by_label("Hole map").click();
    run_until_shown(&mut harness, "0 / 95", true, 10);
    // Played on: the recorded weld shows on the hole map and in the
    // operator view (the big last-welded index, the progress).
    harness.get_by_label("Play").click();
    run_until_shown(&mut harness, "1 / 95", true, 60);
    assert!(
        harness.query_all_by_label(&hole).count() >= 2,
        "hole {hole}"
    );
    harness.get_by_label("Events").click();
    run_until(&mut harness, &format!("weld recorded: hole {hole} "), 10);
    // Leaving the replay gives the live station back.
    harness.get_by_label("Leave replay").click();
    run_until_shown(&mut harness, "REPLAY", false, 30);
    drop(harness);
    let engine = app.into_engine().unwrap();
    assert!(engine.replay().is_none());
    assert!(engine.latest().unwrap().session.replay.is_none());
}

// ----- The daily verification: the window reads the journal -----

/// A verification record made `ago_s` seconds ago.
fn verification_record(pass: bool, ago_s: u64) -> ylgs::layout::journal::VerificationRecord {
    use ylgs::layout::journal::{HoleResidual, VerificationRecord, iso8601};
    let at = std::time::SystemTime::now() - std::time::Duration::from_secs(ago_s);
    let worst = if pass { 0.6 } else { 3.4 };
    VerificationRecord {
        time: iso8601(at),
        station: Some("sim".into()),
        operator: None,
        layout: None,
        calibrations: Vec::new(),
        pass,
        tolerance_mm: 2.3,
        rms_mm: Some(worst * 0.8),
        worst_mm: Some(worst),
        holes: vec![HoleResidual {
            hole_id: "58".into(),
            residual_mm: worst,
        }],
        note: None,
    }
}

/// The simulated station's engine recording to `journal` (calibrations
/// nominal: the test is about the journal).
fn engine_with_journal(journal: &std::path::Path) -> ylgs::engine::EngineHandle {
    let mut config = ylgs::config::StationConfig::default_sim().unwrap();
    config.sim.realtime = false;
    let dir = journal.with_extension("calib");
    let cal = ylgs::calibration::set::CalibrationSet::load(&dir, &config);
    let pipeline = ylgs::engine::pipeline::Pipeline::new(&config, cal).unwrap();
    let opened = ylgs::station::open(config).unwrap();
    let (journal, _) = ylgs::layout::journal::Journal::open(journal).unwrap();
    ylgs::engine::start_with(
        opened.station,
        ylgs::engine::EngineSetup {
            journal: Some(journal),
            ..ylgs::engine::EngineSetup::new(pipeline, ylgs::engine::pipeline::Scheme::Ylgs, dir)
        },
        Box::new(|| {}),
    )
    .unwrap()
}

/// A journal holding `records`, made afresh.
fn journal_of(
    tag: &str,
    records: Vec<ylgs::layout::journal::VerificationRecord>,
) -> std::path::PathBuf {
    let path = support::tmp("ui-verify", &format!("{tag}.jsonl"));
    std::fs::remove_file(&path).ok();
    let (mut j, _) = ylgs::layout::journal::Journal::open(&path).unwrap();
    for r in records {
        j.append_verification(r).unwrap();
    }
    path
}

#[test]
fn a_failed_verification_shows_not_verified_and_an_alarm_and_a_fresh_pass_clears_it() {
    let path = journal_of(
        "failed",
        vec![
            verification_record(true, 3600),
            verification_record(false, 600),
        ],
    );
    let engine = engine_with_journal(&path);
    let mut app = YlgsApp::with_engine(info(), engine, 1200.0);
    let mut harness = harness_for(&mut app);
    run_until_shown(&mut harness, "NOT VERIFIED", true, 20);
    harness.get_by_label("last check FAILED 10 min ago");
    // The alarm strip and the window's warning name the failure.
    let alarm = "not verified: the last verification, 10 min ago, FAILED (hole 58: 3.40 mm against 2.30 mm)";
    run_until_shown(&mut harness, alarm, true, 20);
    assert!(
        harness.query_all_by_label_contains(alarm).count() >= 2,
        "strip and banner"
    );
    // A verification run beside the station (another writer) is read in:
    // a PASS now clears the warning.
    let (mut other, _) = ylgs::layout::journal::Journal::open(&path).unwrap();
    other
        .append_verification(verification_record(true, 0))
        .unwrap();
    run_until_shown(&mut harness, "NOT VERIFIED", false, 20);
    let labels: Vec<String> = harness
        .query_all_by_label_contains("verified ")
        .filter_map(|n| n.accesskit_node().label().or_else(|| n.value()))
        .collect();
    assert!(
        labels
            .iter()
            .any(|l| l.starts_with("verified ") && l.ends_with(" s ago")),
        "the tile says how long ago the PASS was: {labels:?}"
    );
    drop(harness);
    // The chain holds with both writers' lines.
    let report = ylgs::layout::journal::verify_bytes(&std::fs::read(&path).unwrap());
    assert_eq!(
        (report.status, report.chained),
        (ylgs::layout::journal::ChainStatus::Verified, 3)
    );
}

#[test]
fn a_stale_pass_or_none_is_not_verified_and_a_fresh_one_says_how_long_ago() {
    let cases = [
        (
            "stale",
            vec![verification_record(true, 9 * 3600)],
            "last PASS 9 h ago (> 8 h)",
            true,
        ),
        ("never", vec![], "no verification in the journal", true),
        (
            "fresh",
            vec![verification_record(true, 2 * 3600)],
            "verified 2 h ago",
            false,
        ),
    ];
    for (tag, records, text, alarmed) in cases {
        let engine = engine_with_journal(&journal_of(tag, records));
        let mut app = YlgsApp::with_engine(info(), engine, 1200.0);
        let mut harness = harness_for(&mut app);
        run_until_shown(&mut harness, text, true, 20);
        let shown = harness
            .query_all_by_label_contains("not verified: ")
            .count();
        if alarmed {
            harness.get_by_label("NOT VERIFIED");
            assert!(shown >= 2, "{tag}: the alarm in the strip and the banner");
        } else {
            assert_eq!(shown, 0, "{tag}: no alarm");
            assert!(harness.query_by_label("NOT VERIFIED").is_none(), "{tag}");
        }
    }
}

#[test]
fn the_operator_view_without_a_journal_is_not_verified_and_raises_no_alarm() {
    let snap = operator_snapshot(2.0);
    let (tx, _rx) = crossbeam_channel::unbounded();
    let mut harness = page_harness_sized(&snap, &tx, ylgs::ui::operator_view::show, 340.0);
    harness.run();
    harness.get_by_label("NOT VERIFIED");
    harness.get_by_label("no journal to know from");
    assert_eq!(snap.facts.verification.alarm(0.0), None);
}

/// An engine on the calibrated simulated station (a private copy of the
/// shared calibrations) with the simulator's scenario as the technician's
/// hands and a weld journal in that folder.
fn calibrated_engine_with_journal(tag: &str) -> (std::path::PathBuf, ylgs::engine::EngineHandle) {
    let dir = support::calibrated_station().copy(tag);
    let journal = dir.join("welds.jsonl");
    std::fs::remove_file(&journal).ok();
    let mut config = ylgs::config::StationConfig::default_sim().unwrap();
    config.sim.realtime = false;
    let cal = ylgs::calibration::set::CalibrationSet::load(&dir, &config);
    let pipeline = ylgs::engine::pipeline::Pipeline::new(&config, cal).unwrap();
    let mut layout = config.plate.layout.build();
    layout.source = Some(layout.identity());
    let opened = ylgs::station::open(config.clone()).unwrap();
    let sim = opened
        .control
        .map(|control| ylgs::calibration::jobs::SimTechnician { control, config });
    let (journal, _) = ylgs::layout::journal::Journal::open(&journal).unwrap();
    let engine = ylgs::engine::start_with(
        opened.station,
        ylgs::engine::EngineSetup {
            layout: Some(layout),
            journal: Some(journal),
            sim_technician: sim,
            ..ylgs::engine::EngineSetup::new(
                pipeline,
                ylgs::engine::pipeline::Scheme::Ylgs,
                dir.clone(),
            )
        },
        Box::new(|| {}),
    )
    .unwrap();
    (dir, engine)
}

#[test]
#[ignore = "end-to-end: make test runs it"]
fn the_verification_page_passes_on_the_calibrated_station_and_journals_the_record() {
    let (dir, engine) = calibrated_engine_with_journal("ui-verify");
    wait_for_snapshot(&engine);
    let mut app = YlgsApp::with_engine(info(), engine, 1200.0);
    app.settings.tab = ylgs::ui::Tab::Calibration;
    {
        let mut harness = harness_for(&mut app);
        harness.run();
        harness.get_by_label("Verification").click();
        harness.run();
        harness.get_by_label("Run verification").click();
        run_until(&mut harness, "Recorded in ", 300);
        harness.get_by_label("PASS");
        assert!(harness.query_by_label("FAIL").is_none());
        harness.get_by_label_contains("× the largest predicted σ");
        // The residual table: its header, a row per hole (8 by default),
        // the largest named and marked in its row.
        harness.get_by_label("Residual, mm");
        assert!(
            harness
                .query_by_label_contains("8 of 8 holes measured")
                .is_some()
        );
        let named = harness.get_by_label_contains("Largest: hole ");
        let text = named
            .accesskit_node()
            .label()
            .or_else(|| named.value())
            .unwrap_or_default();
        let hole = text
            .trim_start_matches("Largest: hole ")
            .split(',')
            .next()
            .unwrap()
            .to_owned();
        assert!(
            harness.query_all_by_label(&hole).count() >= 1,
            "no row of hole {hole}"
        );
        harness.get_by_label("largest");
        assert!(
            harness.query_by_label("over").is_none(),
            "a PASS has no row over"
        );
    }
    // The record is chained in the journal, and the snapshot's status reads it.
    let lines: Vec<serde_json::Value> = std::fs::read_to_string(dir.join("welds.jsonl"))
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    assert_eq!(lines.len(), 1, "{lines:?}");
    assert_eq!(lines[0]["kind"], "verification");
    assert_eq!(lines[0]["pass"], true);
    assert_eq!(lines[0]["holes"].as_array().map(Vec::len), Some(8));
    let engine = app.into_engine().unwrap();
    support::wait_for("the snapshot to hold the PASS", SECS_30, || {
        engine
            .latest()
            .is_some_and(|s| s.facts.verification.last.as_ref().is_some_and(|l| l.pass))
    });
}

/// An attitude on the plate: `work_deg` work angle, `standoff_mm` standoff.
fn attitude(work_deg: f64, standoff_mm: f64) -> ylgs::geometry::attitude::Attitude {
    use ylgs::geometry::attitude::WithSigma;
    ylgs::geometry::attitude::Attitude {
        work_angle_deg: WithSigma {
            value: work_deg,
            sigma: 0.3,
        },
        lean_azimuth_deg: None,
        standoff_mm: WithSigma {
            value: standoff_mm,
            sigma: 0.4,
        },
    }
}

/// Pixels (RGBA) of a rendered page within 40 of `c` in each channel.
fn pixels_near(pixels: impl Iterator<Item = [u8; 4]>, c: egui::Color32) -> usize {
    pixels
        .filter(|p| {
            let [r, g, b, _] = *p;
            [(r, c.r()), (g, c.g()), (b, c.b())]
                .iter()
                .all(|(a, b)| a.abs_diff(*b) <= 40)
        })
        .count()
}

/// The operator view of `snap` and how many of its pixels are red (the
/// theme's `bad`, dark or light).
fn operator_red_pixels<'a>(
    snap: &'a Snapshot,
    tx: &'a crossbeam_channel::Sender<Command>,
) -> (Harness<'a>, usize) {
    let mut harness = page_harness_sized(snap, tx, ylgs::ui::operator_view::show, 340.0);
    harness.run();
    let image = harness.render().unwrap();
    let count = [
        egui::Color32::from_rgb(240, 80, 70),
        egui::Color32::from_rgb(185, 0, 0),
    ]
    .map(|bad| pixels_near(image.pixels().map(|p| p.0), bad))
    .iter()
    .sum::<usize>();
    (harness, count)
}

/// Issue 33: the live work angle (with its gauge) and the standoff on the
/// operator view, green within the weld procedure's limits and red
/// outside them, the limits named.
#[test]
fn the_operator_view_judges_the_work_angle_and_standoff_against_the_procedure() {
    use ylgs::layout::procedure::{Limits, Procedure};
    let limits = |lo: f64, hi: f64| {
        Some(Limits {
            min: Some(lo),
            max: Some(hi),
        })
    };
    let mut snap = operator_snapshot(2.0);
    std::sync::Arc::make_mut(&mut snap.facts).procedure = Some(std::sync::Arc::new(Procedure {
        work_angle_deg: limits(20.0, 50.0),
        standoff_mm: limits(1.0, 5.0),
        ..Procedure::default()
    }));
    let (tx, _rx) = crossbeam_channel::unbounded();
    let tip = snap.tracking.tip.as_mut().unwrap();
    tip.attitude = attitude(35.2, 3.21);
    let (harness, red_inside) = operator_red_pixels(&snap, &tx);
    harness.get_by_label("WORK ANGLE (°)");
    harness.get_by_label("35.2");
    harness.get_by_label("±0.3° · within procedure 20.0–50.0°");
    harness.get_by_label("within procedure 1.0–5.0");
    drop(harness);
    let tip = snap.tracking.tip.as_mut().unwrap();
    tip.attitude = attitude(61.4, 7.5);
    tip.in_plate = nalgebra::Point3::new(12.34, -56.78, 7.5);
    let (harness, red_outside) = operator_red_pixels(&snap, &tx);
    harness.get_by_label("61.4");
    harness.get_by_label("7.5");
    harness.get_by_label("±0.3° · OUTSIDE procedure 20.0–50.0°");
    harness.get_by_label("OUTSIDE procedure 1.0–5.0");
    // Two large values and their notes turn red.
    assert!(
        red_outside > red_inside + 400,
        "red pixels {red_inside} inside, {red_outside} outside"
    );
}
