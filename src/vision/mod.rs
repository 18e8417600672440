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
pub mod yolo;

/// Where the trained laser-spot model is shipped (`make model`); while it is
/// absent the classic detector is the default.
pub const DEFAULT_SPOT_MODEL: &str = "assets/models/laser-spot.onnx";
