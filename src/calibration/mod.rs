//! Calibration procedures and files: camera intrinsics (Zhang, OpenCV;
//! chessboard or ChArUco),
//! the rangefinder's linear correction (robust), the torch tool (the paper's
//! three-fiducial method and pivot calibration), and the files they write.

pub mod board;
pub mod camera;
pub mod change;
pub mod charuco;
pub mod files;
pub mod fit;
pub mod galvo;
pub mod guided;
pub mod jobs;
pub mod measure;
pub mod plate;
pub mod range;
pub mod set;
pub mod sim_views;
pub mod technician;
pub mod tool;
pub mod uncertainty;
