//! Finds and loads the ONNX Runtime shared library (`load-dynamic`): from
//! `ORT_DYLIB_PATH`, next to the executable, or the set-up cache. The file is
//! checked before `ort::init_from`, because a missing library can hang.

use std::path::{Path, PathBuf};
use std::sync::OnceLock;

/// File name of the library that the set-up extracts from PyPI's wheel.
pub const ORT_LIBRARY_NAME: &str = "libonnxruntime.so.1.31.1";

/// Why ONNX Runtime is not available.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum RuntimeError {
    /// `ORT_DYLIB_PATH` names a file that does not exist.
    #[error("ORT_DYLIB_PATH names {0}, which does not exist")]
    EnvPathMissing(PathBuf),
    /// No library in any of the places searched.
    #[error(
        "no {ORT_LIBRARY_NAME} found (set ORT_DYLIB_PATH, put it next to the executable, or run `make`)"
    )]
    NotFound,
    /// The library was found but would not load.
    #[error("loading {path} failed: {reason}")]
    LoadFailed {
        /// The library file.
        path: PathBuf,
        /// The loader's message.
        reason: String,
    },
}

/// Where to look for the library, in order.
pub fn candidate_paths() -> Vec<PathBuf> {
    let mut out = Vec::new();
    if let Ok(exe) = std::env::current_exe()
        && let Some(dir) = exe.parent()
    {
        out.push(dir.join(ORT_LIBRARY_NAME));
        // target/<profile>/ylgs or target/<profile>/deps/test → project root
        for up in dir.ancestors().take(4) {
            out.push(up.join(".cache/onnxruntime").join(ORT_LIBRARY_NAME));
        }
    }
    out
}

/// Locates the library without loading it.
pub fn locate() -> Result<PathBuf, RuntimeError> {
    if let Some(p) = std::env::var_os("ORT_DYLIB_PATH") {
        let p = PathBuf::from(p);
        return if p.is_file() {
            Ok(p)
        } else {
            Err(RuntimeError::EnvPathMissing(p))
        };
    }
    candidate_paths()
        .into_iter()
        .find(|p| p.is_file())
        .ok_or(RuntimeError::NotFound)
}

/// The process-wide ONNX Runtime environment, loaded once.
pub fn environment() -> Result<&'static ort::environment::Environment, RuntimeError> {
    static ENV: OnceLock<Result<ort::environment::Environment, RuntimeError>> = OnceLock::new();
    ENV.get_or_init(|| {
        let path = locate()?;
        load(&path)
    })
    .as_ref()
    .map_err(Clone::clone)
}

fn load(path: &Path) -> Result<ort::environment::Environment, RuntimeError> {
    let fail = |reason: String| RuntimeError::LoadFailed {
        path: path.to_path_buf(),
        reason,
    };
    ort::init_from(path)
        .map_err(|e| fail(crate::util::chain(&e)))?
        .with_name("ylgs")
        .build()
        .map_err(|e| fail(crate::util::chain(&e)))
}

/// One line on the runtime for status displays: where it was loaded from, or why not.
pub fn status_line() -> String {
    match environment() {
        Ok(_) => match locate() {
            Ok(p) => format!("ONNX Runtime loaded from {}", p.display()),
            Err(e) => format!("ONNX Runtime loaded ({e})", e = crate::util::Chain(&e)),
        },
        Err(e) => format!("ONNX Runtime unavailable: {e}", e = crate::util::Chain(&e)),
    }
}
