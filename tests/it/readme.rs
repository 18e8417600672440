//! The README's command block, run top to bottom in a fresh folder by
//! `scripts/readme-walk.sh` (smaller sizes, shorter runs, its own broker),
//! so the README cannot drift from what the binary does. Its calibration
//! lines that are exactly the library's chain take the files of this test
//! run's calibrated station (made by those same commands) instead of
//! calibrating a second time.

use crate::support::{self, repo};

#[test]
#[ignore = "end-to-end: make test runs it"]
fn the_readme_examples_run_top_to_bottom_as_written() {
    let station = support::calibrated_station();
    let chain: String = support::CHAIN
        .iter()
        .map(|(file, args)| format!("{file} {}\n", args.join(" ")))
        .collect();
    let out = std::process::Command::new("bash")
        .arg(repo("scripts/readme-walk.sh"))
        .env("YLGS_BIN", env!("CARGO_BIN_EXE_ylgs"))
        .env("YLGS_WALK_SHARED_CALIB", station.dir_str())
        .env("YLGS_WALK_CHAIN", chain)
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        out.status.success(),
        "scripts/readme-walk.sh failed:\n{stdout}\n{stderr}"
    );
    assert!(stdout.contains("README examples passed"), "{stdout}");
    // Every step of the library's chain is a README line as written.
    for (file, _) in support::CHAIN {
        assert!(
            stdout.contains(&format!("(calib/{file} from the shared chain)")),
            "the README's chain differs from the library's at {file}:\n{stdout}"
        );
    }
}
