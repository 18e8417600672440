//! Detectors (laser spot, colour markers, ArUco), image I/O, composites for
//! testing on real photographs, and the inference runtime.

pub mod aruco;
pub mod classic;
pub mod color;
pub mod composite;
pub mod edges;
pub mod holes;
pub mod image_io;
pub mod runtime;
pub mod spot;
pub mod spot_finder;
pub mod yolo;

/// Where the trained laser-spot model is shipped (`make model`). The engine
/// uses it whenever ONNX Runtime is present; else the classic detector.
pub const DEFAULT_SPOT_MODEL: &str = "assets/models/laser-spot.onnx";
