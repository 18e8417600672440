//! The README's command block, run top to bottom in a fresh folder by
//! `scripts/readme-walk.sh` (smaller sizes, shorter runs, its own broker),
//! so the README cannot drift from what the binary does.

use crate::support::repo;

#[test]
#[ignore = "end-to-end: make test runs it"]
fn the_readme_examples_run_top_to_bottom_as_written() {
    let out = std::process::Command::new("bash")
        .arg(repo("scripts/readme-walk.sh"))
        .env("YLGS_BIN", env!("CARGO_BIN_EXE_ylgs"))
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        out.status.success(),
        "scripts/readme-walk.sh failed:\n{stdout}\n{stderr}"
    );
    assert!(stdout.contains("README examples passed"), "{stdout}");
}
