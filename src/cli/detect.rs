//! `ylgs detect spot|aruco|color`: a detector on an image file.

use std::path::PathBuf;

use clap::Subcommand;

use super::print_json_or;

/// The detectors `ylgs detect` runs.
#[derive(Debug, Subcommand)]
pub enum DetectCommand {
    /// Laser spots: `{"detections":[{"x","y","w","h","score"}],"elapsed_ms"}`.
    Spot {
        #[arg(long)]
        image: PathBuf,
        /// yolo or classic (default: yolo when a model and ONNX Runtime are present).
        #[arg(long)]
        detector: Option<String>,
        /// ONNX model for the YOLO detector.
        #[arg(long)]
        model: Option<PathBuf>,
        #[arg(long)]
        json: bool,
    },
    /// ArUco markers: `{"markers":[{"id","center","corners"}]}`.
    Aruco {
        #[arg(long)]
        image: PathBuf,
        #[arg(long, default_value = "DICT_6X6_250")]
        dict: String,
        #[arg(long)]
        json: bool,
    },
    /// Colour markers: `{"markers":[{"x","y","area"}]}`.
    Color {
        #[arg(long)]
        image: PathBuf,
        /// H1,S1,V1,H2,S2,V2 on OpenCV's scale (default: the paper's blue).
        #[arg(long)]
        hsv: Option<String>,
        #[arg(long)]
        json: bool,
    },
}

/// Runs the chosen detector and prints what it found.
pub fn run(what: DetectCommand) -> anyhow::Result<()> {
    use crate::vision::{aruco, classic, color, image_io, yolo};
    match what {
        DetectCommand::Spot {
            image,
            detector,
            model,
            json,
        } => {
            let img = image_io::read_image(&image)?;
            let model_path = model
                .or_else(crate::vision::spot_finder::default_model_path)
                .unwrap_or_else(|| PathBuf::from(crate::vision::DEFAULT_SPOT_MODEL));
            let use_yolo = match detector.as_deref() {
                Some("yolo") => true,
                Some("classic") => false,
                None => model_path.is_file() && crate::vision::runtime::locate().is_ok(),
                Some(other) => {
                    anyhow::bail!("--detector: expected yolo or classic, found {other:?}")
                }
            };
            let start = std::time::Instant::now();
            let dets = if use_yolo {
                let mut d = yolo::YoloDetector::load(&model_path, yolo::YoloParams::default())?;
                let t = std::time::Instant::now();
                let dets = d.detect_full(&img)?;
                (dets, t)
            } else {
                (classic::ClassicDetector::default().detect(&img), start)
            };
            let elapsed_ms = dets.1.elapsed().as_secs_f64() * 1000.0;
            let v = serde_json::json!({"detections": dets.0, "elapsed_ms": elapsed_ms});
            print_json_or(json, &v, || {
                for d in &dets.0 {
                    println!("spot at ({:.2}, {:.2}) score {:.3}", d.x, d.y, d.score);
                }
                println!("{} detections in {elapsed_ms:.2} ms", dets.0.len());
            })
        }
        DetectCommand::Aruco { image, dict, json } => {
            let img = image_io::read_image(&image)?;
            let markers = aruco::ArucoDetector::new(&dict)?.detect(&img)?;
            let v = serde_json::json!({"markers": markers});
            print_json_or(json, &v, || {
                for m in &markers {
                    println!(
                        "marker {} at ({:.2}, {:.2})",
                        m.id, m.center[0], m.center[1]
                    );
                }
            })
        }
        DetectCommand::Color { image, hsv, json } => {
            let img = image_io::read_image(&image)?;
            let mut params = color::ColorParams::default();
            if let Some(h) = hsv {
                params.range = color::HsvRange::parse(&h).map_err(anyhow::Error::msg)?;
            }
            let markers = color::detect(&img, &params)?;
            let v = serde_json::json!({"markers": markers});
            print_json_or(json, &v, || {
                for m in &markers {
                    println!("marker at ({:.2}, {:.2}) area {}", m.x, m.y, m.area);
                }
            })
        }
    }
}
