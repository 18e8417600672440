//! `ylgs snapshot`: one frame of the simulated station as an image.

use std::path::PathBuf;

use anyhow::Context;
use clap::Args;

use crate::station::Condition;

/// `ylgs snapshot`.
#[derive(Debug, Args)]
pub struct SnapshotArgs {
    #[arg(long)]
    out: PathBuf,
    /// Station time of the frame, seconds.
    #[arg(long, default_value_t = 3.0)]
    time: f64,
    /// lab, flashlight, arc or fume.
    #[arg(long, default_value = "lab")]
    condition: String,
    #[arg(long)]
    station: Option<PathBuf>,
}

/// Renders the frame at `--time` and writes it.
pub fn run(args: SnapshotArgs) -> anyhow::Result<()> {
    let SnapshotArgs {
        out,
        time,
        condition,
        station,
    } = args;
    let mut config = super::station_config(station.as_deref())?;
    config.sim.condition = Condition::parse(&condition).with_context(|| {
        format!("--condition: expected lab, flashlight, arc or fume, found {condition:?}")
    })?;
    config.sim.realtime = false;
    let mut world = crate::sim::SimWorld::new(&config).map_err(anyhow::Error::msg)?;
    if !(0.0..=3600.0).contains(&time) {
        anyhow::bail!("--time: expected 0–3600 s, found {time}");
    }
    world.advance_to(std::time::Duration::from_secs_f64(time));
    let frame = world.render_next_frame();
    crate::vision::image_io::write_image(&out, &frame.image)?;
    println!("wrote {}", out.display());
    Ok(())
}
