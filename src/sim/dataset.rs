//! `ylgs dataset`: a YOLO-format laser-spot dataset rendered by the
//! simulator — random plates, torch poses, beam targets, exposures and all
//! conditions, with hard negatives (glare, glints, no spot).

use std::io::Write;
use std::path::{Path, PathBuf};

use nalgebra::{Point2, Point3};
use rand::{RngExt, SeedableRng};
use rand_pcg::Pcg64;
use serde::Serialize;

use super::world::SimWorld;
use crate::config::{Condition, StationConfig};
use crate::vision::{composite, image_io};

/// Images rendered from one world (same plate) before a new one is built.
const IMAGES_PER_WORLD: usize = 8;

/// A dataset could not be written.
#[derive(Debug, thiserror::Error)]
pub enum DatasetError {
    /// An option is out of range or a folder unusable; the message names the option.
    #[error("{0}")]
    Argument(String),
    /// A file or folder could not be written.
    #[error("cannot write {path}")]
    Io {
        /// The file or folder.
        path: PathBuf,
        /// The I/O error.
        source: std::io::Error,
    },
    /// An image could not be encoded or written.
    #[error(transparent)]
    Image(#[from] image_io::ImageIoError),
    /// The simulator could not build a world.
    #[error("simulator: {0}")]
    Sim(String),
}

/// What was written.
#[derive(Debug, Clone, Serialize)]
pub struct DatasetSummary {
    /// The dataset folder, absolute.
    pub out: String,
    /// Images written.
    pub images: usize,
    /// Of `images`, in the training split.
    pub train: usize,
    /// Of `images`, in the validation split.
    pub val: usize,
    /// Of `images`, with a laser spot (and a label).
    pub with_spot: usize,
    /// Of `images`, how many are real-photo composites.
    pub composites: usize,
}

fn io(path: &Path) -> impl FnOnce(std::io::Error) -> DatasetError + '_ {
    move |source| DatasetError::Io {
        path: path.to_path_buf(),
        source,
    }
}

/// One label line: class 0 and the normalized centre and size.
pub fn label_line(center: Point2<f64>, side_px: f64, crop: u32) -> String {
    let s = f64::from(crop);
    format!(
        "0 {:.6} {:.6} {:.6} {:.6}\n",
        center.x / s,
        center.y / s,
        side_px / s,
        side_px / s
    )
}

fn random_world(
    base: &StationConfig,
    rng: &mut Pcg64,
    seed: u64,
) -> Result<SimWorld, DatasetError> {
    let mut c = base.clone();
    c.sim.seed = seed;
    c.sim.realtime = false;
    c.sim.noise = true;
    c.plate.distance_mm = rng.random_range(900.0..1500.0);
    c.plate.tilt_deg = [rng.random_range(-18.0..18.0), rng.random_range(-18.0..18.0)];
    c.plate.offset_mm = [rng.random_range(-80.0..80.0), rng.random_range(-40.0..90.0)];
    SimWorld::new(&c).map_err(|e| DatasetError::Sim(crate::util::chain(&e)))
}

/// What to write.
#[derive(Debug, Clone)]
pub struct DatasetOptions {
    /// Images to write.
    pub n: usize,
    /// Seed of the random scenes.
    pub seed: u64,
    /// Square crop side, px.
    pub size: u32,
    /// Fraction of the images in the validation split (0 ≤ f < 1).
    pub val_fraction: f64,
    /// Fraction of the images that are real photographs with spots, glare
    /// and glints composited in (so a model does not learn the simulator's
    /// look); the rest are rendered by the simulator.
    pub composites: f64,
    /// Folder of background photographs for the composites.
    pub backgrounds: PathBuf,
}

/// The background photographs of `dir`: its `.jpg`/`.png` files, less the
/// twelve that the detector tests hold out (`composite::BACKGROUNDS`).
pub fn training_backgrounds(dir: &Path) -> Result<Vec<PathBuf>, DatasetError> {
    let entries = std::fs::read_dir(dir).map_err(|e| {
        DatasetError::Argument(format!(
            "--backgrounds {}: cannot read the folder ({e}); expected photographs \
             (Debian's opencv-doc installs them at {})",
            dir.display(),
            composite::OPENCV_DOC_DATA,
            e = crate::util::Chain(&e)
        ))
    })?;
    let mut out: Vec<PathBuf> = entries
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| {
            let name = p.file_name().and_then(|n| n.to_str()).unwrap_or("");
            let photo = name.ends_with(".jpg") || name.ends_with(".png");
            photo && !composite::BACKGROUNDS.contains(&name)
        })
        .collect();
    out.sort();
    if out.is_empty() {
        return Err(DatasetError::Argument(format!(
            "--backgrounds {}: no .jpg or .png photographs besides the detector tests' own",
            dir.display()
        )));
    }
    Ok(out)
}

/// Renders `options.n` images into `out`; `progress(done, n)` after each.
pub fn write(
    out: &Path,
    options: &DatasetOptions,
    progress: &mut dyn FnMut(usize, usize),
) -> Result<DatasetSummary, DatasetError> {
    let DatasetOptions {
        n,
        seed,
        size,
        val_fraction,
        composites,
        ..
    } = *options;
    let base =
        StationConfig::default_sim().map_err(|e| DatasetError::Sim(crate::util::chain(&e)))?;
    if n == 0 {
        return Err(DatasetError::Argument(
            "--n: expected at least 1 image".into(),
        ));
    }
    let max = base.camera.width.min(base.camera.height);
    if !(32..=max).contains(&size) {
        return Err(DatasetError::Argument(format!(
            "--size: expected 32–{max} px, found {size}"
        )));
    }
    if !(0.0..1.0).contains(&val_fraction) {
        return Err(DatasetError::Argument(format!(
            "--val-fraction: expected 0 ≤ f < 1, found {val_fraction}"
        )));
    }
    if !(0.0..=1.0).contains(&composites) {
        return Err(DatasetError::Argument(format!(
            "--composites: expected a fraction 0–1, found {composites}"
        )));
    }
    let backgrounds = if composites > 0.0 {
        training_backgrounds(&options.backgrounds)?
    } else {
        Vec::new()
    };
    for split in ["train", "val"] {
        for kind in ["images", "labels"] {
            let d = out.join(kind).join(split);
            std::fs::create_dir_all(&d).map_err(io(&d))?;
        }
    }
    let n_train = ((n as f64) * (1.0 - val_fraction)).round().max(1.0) as usize;
    let mut rng = Pcg64::seed_from_u64(seed ^ 0x6461_7461);
    let mut world: Option<SimWorld> = None;
    let mut with_spot = 0;
    let mut n_composites = 0;
    for i in 0..n {
        progress(i, n);
        let split = if i < n_train { "train" } else { "val" };
        let stem = format!("{i:06}");
        if !backgrounds.is_empty() && rng.random::<f64>() < composites {
            let bg = &backgrounds[rng.random_range(0..backgrounds.len())];
            let (image, label) = composite_sample(bg, &mut rng, size)?;
            with_spot += usize::from(label.is_some());
            n_composites += 1;
            write_sample(out, split, &stem, &image, label)?;
            continue;
        }
        if world.is_none() || i % IMAGES_PER_WORLD == 0 {
            world = Some(random_world(
                &base,
                &mut rng,
                seed.wrapping_mul(1_000_003).wrapping_add(i as u64),
            )?);
        }
        let Some(w) = world.as_mut() else {
            return Err(DatasetError::Sim("no world".into()));
        };
        let (image, label) = render_sample(w, &mut rng, size);
        with_spot += usize::from(label.is_some());
        write_sample(out, split, &stem, &image, label)?;
    }
    progress(n, n);
    let yaml = out.join("data.yaml");
    let abs = std::fs::canonicalize(out).map_err(io(out))?;
    let mut f = std::fs::File::create(&yaml).map_err(io(&yaml))?;
    write!(
        f,
        "# YLGS laser-spot dataset: ylgs dataset --n {n} --seed {seed} --size {size} --composites {composites}\npath: {}\ntrain: images/train\nval: images/val\nnames:\n  0: laser\n",
        abs.display()
    )
    .map_err(io(&yaml))?;
    Ok(DatasetSummary {
        out: abs.display().to_string(),
        images: n,
        train: n_train.min(n),
        val: n - n_train.min(n),
        with_spot,
        composites: n_composites,
    })
}

fn write_sample(
    out: &Path,
    split: &str,
    stem: &str,
    image: &crate::devices::Image,
    label: Option<String>,
) -> Result<(), DatasetError> {
    let img_path = out.join("images").join(split).join(format!("{stem}.jpg"));
    image_io::write_image(&img_path, image)?;
    let lbl_path = out.join("labels").join(split).join(format!("{stem}.txt"));
    std::fs::write(&lbl_path, label.unwrap_or_default()).map_err(io(&lbl_path))
}

/// One composite: a random `size` crop of a real photograph (scaled to the
/// camera's 1280 px width first, so objects have a plausible size), dimmed,
/// with a spot (four times in five), glare, glints, a blue sticker or haze.
fn composite_sample(
    background: &Path,
    rng: &mut Pcg64,
    size: u32,
) -> Result<(crate::devices::Image, Option<String>), DatasetError> {
    let full = image_io::read_image(background)?;
    let scale = rng.random_range(0.6..1.6) * 1280.0 / f64::from(full.width.max(1));
    let w = ((f64::from(full.width) * scale) as u32).max(size);
    let h = ((f64::from(full.height) * scale) as u32).max(size);
    let big = composite::resize(&full, w as i32, h as i32).map_err(|e| {
        DatasetError::Sim(format!(
            "resizing {}: {e}",
            background.display(),
            e = crate::util::Chain(&e)
        ))
    })?;
    let crop = big.crop(
        rng.random_range(0..=w - size),
        rng.random_range(0..=h - size),
        size,
        size,
    );
    let spec = composite::CompositeSpec {
        with_spot: rng.random::<f64>() < 0.8,
        stickers: rng.random_range(0..2),
        glare: rng.random::<f64>() < 0.5,
        glints: rng.random_range(0..8),
        haze: rng.random::<f64>() < 0.3,
    };
    let (img, truth) = composite::compose(&crop, spec, rng.random()).map_err(|e| {
        DatasetError::Sim(format!(
            "composite on {}: {e}",
            background.display(),
            e = crate::util::Chain(&e)
        ))
    })?;
    let label = truth
        .spot
        .filter(|c| visible(&img, *c))
        .map(|c| label_line(c, (5.0 * truth.halo_sigma_px).max(6.0), size));
    Ok((img, label))
}

/// One random sample: a crop of a rendered frame and its label (if a spot shows).
fn render_sample(
    w: &mut SimWorld,
    rng: &mut Pcg64,
    size: u32,
) -> (crate::devices::Image, Option<String>) {
    w.condition = Condition::ALL[rng.random_range(0..4)];
    w.arc_forced = (rng.random::<f64>() < 0.25).then_some(true);
    w.exposure = std::time::Duration::from_secs_f64(rng.random_range(0.0015..0.007));
    w.gain_db = if rng.random::<f64>() < 0.3 {
        rng.random_range(0.0..9.0)
    } else {
        0.0
    };
    let t = w.clock() + std::time::Duration::from_secs_f64(rng.random_range(0.1..3.0));
    w.advance_to(t);
    // Torch at a random hole with a random attitude, sometimes absent.
    w.torch_hidden = rng.random::<f64>() < 0.1;
    let holes = &w.plate.layout().holes;
    let h = &holes[rng.random_range(0..holes.len())];
    let tip = w.plate.cam_from_plate.transform_point(&Point3::new(
        h.x_mm,
        h.y_mm,
        rng.random_range(2.0..40.0),
    ));
    let rpy = [
        rng.random_range(-0.2..0.2),
        rng.random_range(-0.25..0.25),
        rng.random_range(-0.3..0.3),
    ];
    let pose = super::trajectory::pose_for_tip(&w.torch, &w.plate, &tip, rpy);
    w.set_static_torch(Some(pose));
    // Beam target: torch face, plate, or nothing.
    let r: f64 = rng.random();
    w.laser_on = r > 0.12;
    let target = if r < 0.55 && !w.torch_hidden {
        let p = Point3::new(
            rng.random_range(-60.0..60.0),
            rng.random_range(-36.0..36.0),
            0.0,
        );
        w.torch_point_in_cam(&p)
    } else {
        let a = rng.random_range(0.0..std::f64::consts::TAU);
        let rad = w.plate.radius_mm * rng.random::<f64>().sqrt() * 1.1;
        Some(w.plate.cam_from_plate.transform_point(&Point3::new(
            rad * a.cos(),
            rad * a.sin(),
            0.0,
        )))
    };
    if let Some(codes) = target.and_then(|p| w.truth.galvo.codes_for_target_in_cam(&p).ok()) {
        w.command_galvo(codes);
    }
    w.advance_to(w.clock() + std::time::Duration::from_millis(3));
    let beam = w.beam_truth();
    let look = beam.as_ref().and_then(|b| w.spot_look(b));
    let frame = w.render_next_frame();
    let img = &frame.image;
    let (iw, ih) = (img.width, img.height);
    // Crop so the spot (if any) lies inside with a margin.
    let margin = 12.0;
    let (x0, y0) = match look {
        Some(l) if l.center.x >= 0.0 && l.center.y >= 0.0 => {
            let lo_x = (l.center.x + margin - f64::from(size)).max(0.0);
            let hi_x = (l.center.x - margin).min(f64::from(iw - size));
            let lo_y = (l.center.y + margin - f64::from(size)).max(0.0);
            let hi_y = (l.center.y - margin).min(f64::from(ih - size));
            // A spot at the frame's edge cannot have the full margin: the
            // crop then sits against that edge.
            let pick = |lo: f64, hi: f64, extent: u32, rng: &mut Pcg64| {
                let v = if hi > lo {
                    rng.random_range(lo..hi)
                } else {
                    lo
                };
                v.clamp(0.0, f64::from(extent - size)) as u32
            };
            (pick(lo_x, hi_x, iw, rng), pick(lo_y, hi_y, ih, rng))
        }
        _ => (
            rng.random_range(0..=iw - size),
            rng.random_range(0..=ih - size),
        ),
    };
    let mut crop = crate::devices::Image::new(size, size);
    for y in 0..size {
        let src = ((y0 + y) * iw + x0) as usize * 3;
        let dst = (y * size) as usize * 3;
        crop.data[dst..dst + size as usize * 3]
            .copy_from_slice(&img.data[src..src + size as usize * 3]);
    }
    let label = look.and_then(|l| {
        let c = Point2::new(l.center.x - f64::from(x0), l.center.y - f64::from(y0));
        let s = f64::from(size);
        (c.x >= 0.0 && c.y >= 0.0 && c.x < s && c.y < s && visible(&crop, c))
            .then(|| label_line(c, (5.0 * l.halo_sigma_px).max(6.0), size))
    });
    (crop, label)
}

/// Whether a spot at `c` can be seen at all: not inside a region that the
/// arc or glare has saturated (every pixel within 4 px near white). A spot
/// there is labelled as nothing, since no detector could find it.
fn visible(img: &crate::devices::Image, c: Point2<f64>) -> bool {
    let (cx, cy) = (c.x.round() as i64, c.y.round() as i64);
    (-4..=4).any(|dy| {
        (-4..=4).any(|dx| {
            let (x, y) = (cx + dx, cy + dy);
            x >= 0
                && y >= 0
                && img
                    .pixel(x as u32, y as u32)
                    .is_some_and(|p| p.iter().any(|&v| v < 240))
        })
    })
}
