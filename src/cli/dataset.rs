//! `ylgs dataset`: a YOLO-format laser-spot dataset rendered by the simulator.

use std::path::PathBuf;

use clap::Args;

/// `ylgs dataset`.
#[derive(Debug, Args)]
pub struct DatasetArgs {
    #[arg(long)]
    out: PathBuf,
    #[arg(long)]
    n: usize,
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Square crop size, px (native resolution, no resizing).
    #[arg(long, default_value_t = 320)]
    size: u32,
    /// Fraction of images for validation.
    #[arg(long, default_value_t = 0.2)]
    val_fraction: f64,
    /// Fraction of images that are real photographs with spots, glare
    /// and glints composited in (0 = all rendered by the simulator).
    #[arg(long, default_value_t = 0.0)]
    composites: f64,
    /// Background photographs for the composites (the detector tests'
    /// twelve are left out).
    #[arg(long, default_value = crate::vision::composite::OPENCV_DOC_DATA)]
    backgrounds: PathBuf,
}

/// Writes the dataset and prints its summary.
pub fn run(args: DatasetArgs) -> anyhow::Result<()> {
    let options = crate::sim::dataset::DatasetOptions {
        n: args.n,
        seed: args.seed,
        size: args.size,
        val_fraction: args.val_fraction,
        composites: args.composites,
        backgrounds: args.backgrounds,
    };
    let summary = crate::sim::dataset::write(&args.out, &options)?;
    println!("{}", serde_json::to_string(&summary)?);
    Ok(())
}
