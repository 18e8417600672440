//! `ylgs detect spot|aruco|color`: a detector on an image file.

use std::path::PathBuf;

use clap::{Subcommand, ValueEnum};

use super::print_json_or;
use super::progress::Progress;

/// The laser-spot detectors.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum SpotDetector {
    /// The trained YOLO model on ONNX Runtime.
    Yolo,
    /// White-core top-hat with a red-halo test (no model needed).
    Classic,
}

/// The detectors `ylgs detect` runs.
#[derive(Debug, Subcommand)]
pub enum DetectCommand {
    /// Laser spots in an image.
    #[command(after_help = "Example:\n  ylgs snapshot --out f.png --time 5\n  \
                            ylgs detect spot --image f.png --json\n  \
                            ylgs detect spot --image f.png --detector classic")]
    Spot {
        /// Image file (anything OpenCV reads).
        #[arg(long)]
        image: PathBuf,
        /// Detector (default: yolo when a model and ONNX Runtime are present, else classic).
        #[arg(long, value_enum)]
        detector: Option<SpotDetector>,
        /// ONNX model for the YOLO detector (default: the shipped assets/models/laser-spot.onnx).
        #[arg(long)]
        model: Option<PathBuf>,
        /// Print `{"detections":[{"x","y","w","h","score"}],"elapsed_ms","detector",
        /// "detector_note"}` (centre and box size in pixels; the detector that ran and, when
        /// the default fell back to classic, why) instead of text.
        #[arg(long)]
        json: bool,
    },
    /// ArUco markers in an image.
    #[command(
        after_help = "Example:\n  ylgs detect aruco --image f.png --dict DICT_6X6_250 --json"
    )]
    Aruco {
        /// Image file (anything OpenCV reads).
        #[arg(long)]
        image: PathBuf,
        /// OpenCV predefined dictionary.
        #[arg(long, default_value = "DICT_6X6_250")]
        dict: String,
        /// Print `{"markers":[{"id","center":[x,y],"corners":[[x,y]×4]}]}` (pixels) instead of text.
        #[arg(long)]
        json: bool,
    },
    /// Colour markers (the blue stickers) in an image.
    #[command(after_help = "Example:\n  ylgs detect color --image f.png --json\n  \
                            ylgs detect color --image f.png --hsv 100,120,70,130,255,255")]
    Color {
        /// Image file (anything OpenCV reads).
        #[arg(long)]
        image: PathBuf,
        /// H1,S1,V1,H2,S2,V2 on OpenCV's scale (H 0–180; default: the paper's blue, 100,120,70,130,255,255).
        #[arg(long)]
        hsv: Option<String>,
        /// Print `{"markers":[{"x","y","area"}]}` (centroid in pixels, area in pixels²) instead of text.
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
            // Left to choose, a missing model or runtime is said, not hidden.
            let (use_yolo, why_classic) = match detector {
                Some(d) => (d == SpotDetector::Yolo, None),
                None if !model_path.is_file() => (
                    false,
                    Some(format!("no YOLO model at {}", model_path.display())),
                ),
                None => match crate::vision::runtime::locate() {
                    Err(e) => (
                        false,
                        Some(format!(
                            "ONNX Runtime is not available ({e})",
                            e = crate::util::Chain(&e)
                        )),
                    ),
                    Ok(_) => (true, None),
                },
            };
            if let Some(why) = &why_classic {
                eprintln!(
                    "ylgs detect spot: {why}; using the classic detector (--detector classic chooses it)"
                );
            }
            let progress = Progress::spinner("detect", "looking for laser spots");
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
            drop(progress);
            let v = serde_json::json!({
                "detections": dets.0,
                "elapsed_ms": elapsed_ms,
                "detector": if use_yolo { "yolo" } else { "classic" },
                "detector_note": why_classic,
            });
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
                params.range = color::HsvRange::parse(&h)?;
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
