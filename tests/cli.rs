//! The `ylgs` binary's command line, run as a user would.

use std::process::Command;

fn ylgs() -> Command {
    Command::new(env!("CARGO_BIN_EXE_ylgs"))
}

#[test]
fn info_reports_real_opencv_and_onnx_runtime() {
    let out = ylgs().args(["info", "--json"]).output().unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert!(
        v["opencv"].as_str().unwrap().starts_with("OpenCV 4."),
        "{v}"
    );
    // make test exports ORT_DYLIB_PATH to the library from PyPI's wheel.
    assert!(
        v["onnx_runtime"]
            .as_str()
            .unwrap()
            .starts_with("ONNX Runtime loaded"),
        "{v}"
    );
}

#[test]
fn missing_onnx_runtime_is_reported_not_fatal() {
    let out = ylgs()
        .args(["info"])
        .env("ORT_DYLIB_PATH", "/nonexistent/libonnxruntime.so")
        .output()
        .unwrap();
    assert!(out.status.success());
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(
        text.contains("ONNX Runtime unavailable: ORT_DYLIB_PATH names /nonexistent"),
        "{text}"
    );
}

#[test]
fn unknown_subcommand_fails_with_a_message() {
    let out = ylgs().arg("frobnicate").output().unwrap();
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("frobnicate"));
}
