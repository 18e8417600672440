//! How the simulated station departs from an ideal one (`[sim.realism]`):
//! the torch as built, the hand that holds it, and the rangefinder's
//! physics. Every draw is seeded from the station seed and hidden from the
//! engine, which has to learn what it needs in calibration. The values and
//! their sources are in docs/SIMULATOR.md.

use std::f64::consts::TAU;
use std::time::Duration;

use nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion, Vector3};
use rand::{RngExt, SeedableRng};
use rand_pcg::Pcg64;

use super::scene::{Material, TorchModel};
use crate::config::Hold;

/// Sticker centres land within this of the drawing, mm (a hand-placed
/// self-adhesive dot with a jig).
pub const STICKER_TOLERANCE_MM: f64 = 0.3;
/// Print-scale tolerance of a tag (a laser print: ±0.2 %).
pub const TAG_SCALE_TOLERANCE: f64 = 0.002;
/// Placement tolerance of a tag's centre, mm.
pub const TAG_PLACEMENT_MM: f64 = 0.3;
/// Placement tolerance of a tag's turn, degrees.
pub const TAG_TURN_DEG: f64 = 0.5;
/// The face's bow at its centre, mm (a machined or moulded plate).
pub const FACE_BOW_MM: std::ops::RangeInclusive<f64> = 0.1..=0.2;

/// Moves the drawn torch to a seeded as-built one: stickers, tags and the
/// face's bow within the tolerances above.
pub fn build_torch(torch: &mut TorchModel, seed: u64) {
    let mut rng = Pcg64::seed_from_u64(seed ^ 0x6173_5f62_7569_6c74);
    let mut u = |a: f64| rng.random_range(-a..=a);
    for s in &mut torch.stickers {
        // Uniform in the tolerance disc.
        let (r, a) = (
            STICKER_TOLERANCE_MM * u(1.0).abs().sqrt(),
            u(std::f64::consts::PI),
        );
        s.x += r * a.cos();
        s.y += r * a.sin();
    }
    for t in &mut torch.tags {
        t.side_mm *= 1.0 + u(TAG_SCALE_TOLERANCE);
        t.center.x += u(TAG_PLACEMENT_MM);
        t.center.y += u(TAG_PLACEMENT_MM);
        t.angle_rad = u(TAG_TURN_DEG).to_radians();
    }
    let (lo, hi) = (*FACE_BOW_MM.start(), *FACE_BOW_MM.end());
    torch.bow_mm = lo + (hi - lo) * (u(1.0) + 1.0) / 2.0;
}

/// One sinusoid of a seeded motion: amplitude, frequency (Hz) and phase per axis.
#[derive(Debug, Clone, Copy)]
struct Wave {
    amplitude: f64,
    hz: f64,
    phase: f64,
}

impl Wave {
    /// The wave's displacement `t` seconds into the hold (0 at its start:
    /// the hold begins at the pose it was given).
    fn at(&self, t: f64) -> f64 {
        self.amplitude * ((TAU * self.hz * t + self.phase).sin() - self.phase.sin())
    }
}

/// The seeded motion of a torch held still: a rigid move of the torch
/// about its tip, as a function of time.
#[derive(Debug, Clone)]
pub struct HoldMotion {
    hold: Hold,
    /// Tip translation waves, three per axis.
    shift: Vec<[Wave; 3]>,
    /// Body rotation waves about the tip, three per axis (rad).
    turn: Vec<[Wave; 3]>,
}

impl HoldMotion {
    /// The motion of a hold on the station with this seed.
    pub fn new(hold: Hold, seed: u64) -> Self {
        let mut rng = Pcg64::seed_from_u64(seed ^ 0x686f_6c64);
        let mut wave = |amp: (f64, f64), hz: (f64, f64)| -> [Wave; 3] {
            std::array::from_fn(|_| Wave {
                amplitude: rng.random_range(amp.0..=amp.1),
                hz: rng.random_range(hz.0..=hz.1),
                phase: rng.random_range(0.0..TAU),
            })
        };
        let deg = |d: f64| d.to_radians();
        let (shift, turn) = match hold {
            // The nozzle in the hole: the tip slides by a hundredth of a
            // millimetre, the body sways a few hundredths of a degree.
            Hold::Rest => (
                vec![wave((0.003, 0.01), (0.2, 1.0))],
                vec![wave((deg(0.005), deg(0.02)), (0.2, 1.5))],
            ),
            // Physiological tremor 8–12 Hz, 0.05–0.2 mm (split over three
            // axes), and a slow drift of ≈ 0.3 mm and 0.3° over seconds.
            Hold::Hand => (
                vec![
                    wave((0.03, 0.11), (8.0, 12.0)),
                    wave((0.1, 0.2), (0.05, 0.25)),
                ],
                vec![
                    wave((deg(0.01), deg(0.03)), (8.0, 12.0)),
                    wave((deg(0.1), deg(0.2)), (0.05, 0.25)),
                ],
            ),
            Hold::Off => (Vec::new(), Vec::new()),
        };
        Self { hold, shift, turn }
    }

    /// Which hold this is.
    pub fn hold(&self) -> Hold {
        self.hold
    }

    /// The held pose at time `t` after the hold began, given the pose at
    /// rest and the tip in the torch frame.
    pub fn pose_at(
        &self,
        at_rest: &Isometry3<f64>,
        tip_in_torch: &Point3<f64>,
        t: Duration,
    ) -> Isometry3<f64> {
        if self.hold == Hold::Off {
            return *at_rest;
        }
        let t = t.as_secs_f64();
        let sum = |waves: &[[Wave; 3]]| {
            waves.iter().fold(Vector3::zeros(), |acc, w| {
                acc + Vector3::new(w[0].at(t), w[1].at(t), w[2].at(t))
            })
        };
        let shift = sum(&self.shift);
        let turn = UnitQuaternion::from_scaled_axis(sum(&self.turn));
        // Turn the body about the tip (camera frame), then shift it.
        let tip = at_rest.transform_point(tip_in_torch);
        let rotation = turn * at_rest.rotation;
        let translation = tip.coords + shift - rotation * tip_in_torch.coords;
        Isometry3::from_parts(Translation3::from(translation), rotation)
    }
}

/// The rangefinder's physics beyond white noise, seeded per station.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RangePhysics {
    /// Latency from the measurement to the reading (`None`: none).
    pub latency: Option<(Duration, Duration)>,
    /// Whether the beam has a footprint.
    pub footprint: bool,
    /// Cyclic error: amplitude (mm), period (mm), phase (rad); `None`: none.
    pub cyclic: Option<(f64, f64, f64)>,
    /// Extra reading on a sticker and on the paper label and tags, mm.
    pub surface_bias_mm: Option<(f64, f64)>,
}

impl RangePhysics {
    /// The physics the realism switches ask for on the station with this seed.
    pub fn new(realism: &crate::config::RealismConfig, seed: u64) -> Self {
        let mut rng = Pcg64::seed_from_u64(seed ^ 0x7261_6e67_6570);
        let cyclic = (
            rng.random_range(0.3..=0.5),
            rng.random_range(200.0..=300.0),
            rng.random_range(0.0..TAU),
        );
        let bias = (rng.random_range(0.8..=1.2), rng.random_range(0.4..=0.6));
        Self {
            latency: realism
                .range_latency
                .then_some((Duration::from_millis(3), Duration::from_millis(8))),
            footprint: realism.beam_footprint,
            cyclic: realism.cyclic_error.then_some(cyclic),
            surface_bias_mm: realism.surface_bias.then_some(bias),
        }
    }

    /// The cyclic error at an optical path, mm.
    pub fn cyclic_mm(&self, path_mm: f64) -> f64 {
        self.cyclic.map_or(0.0, |(a, period, phase)| {
            a * (TAU * path_mm / period + phase).sin()
        })
    }

    /// The reading's extra length on a surface, mm (bare metal: 0).
    pub fn surface_mm(&self, material: Material) -> f64 {
        let Some((sticker, paper)) = self.surface_bias_mm else {
            return 0.0;
        };
        match material {
            Material::Sticker => sticker,
            Material::Label | Material::TagWhite | Material::TagBlack => paper,
            Material::Body => 0.5 * paper,
            _ => 0.0,
        }
    }
}

/// Offsets of the footprint's 19 rays in units of the beam radius: the
/// centre, a ring of 6 at half the radius and a ring of 12 at the radius,
/// each with its Gaussian weight.
pub fn footprint_offsets() -> [(f64, f64, f64); 19] {
    std::array::from_fn(|i| match i {
        0 => (0.0, 0.0, 1.0),
        1..=6 => {
            let a = TAU * (i - 1) as f64 / 6.0;
            (0.5 * a.cos(), 0.5 * a.sin(), (-0.5f64).exp())
        }
        _ => {
            let a = TAU * (i - 7) as f64 / 12.0 + TAU / 24.0;
            (a.cos(), a.sin(), (-2.0f64).exp())
        }
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_resting_hold_keeps_the_tip_within_a_few_hundredths() {
        let motion = HoldMotion::new(Hold::Rest, 7);
        let rest = Isometry3::translation(10.0, 20.0, 1200.0);
        let tip = Point3::new(0.0, 90.0, -60.0);
        let at_rest = rest.transform_point(&tip);
        let worst = (0..200)
            .map(|k| {
                let p = motion.pose_at(&rest, &tip, Duration::from_millis(10 * k));
                (p.transform_point(&tip) - at_rest).norm()
            })
            .fold(0.0, f64::max);
        // Three axes of at most 0.01 mm, each moving by up to twice that
        // from where the hold began.
        assert!(worst > 0.0 && worst < 0.04, "{worst}");
    }

    #[test]
    fn a_hand_hold_trembles_and_drifts_by_tenths() {
        let motion = HoldMotion::new(Hold::Hand, 7);
        let rest = Isometry3::identity();
        let tip = Point3::new(0.0, 90.0, -60.0);
        let worst = (0..500)
            .map(|k| {
                let p = motion.pose_at(&rest, &tip, Duration::from_millis(10 * k));
                (p.transform_point(&tip) - tip).norm()
            })
            .fold(0.0, f64::max);
        assert!((0.1..1.0).contains(&worst), "{worst}");
        let off = HoldMotion::new(Hold::Off, 7);
        assert_eq!(off.pose_at(&rest, &tip, Duration::from_secs(1)), rest);
    }

    #[test]
    fn the_footprints_weights_are_symmetric() {
        let o = footprint_offsets();
        let (sx, sy) = o
            .iter()
            .fold((0.0, 0.0), |a, (x, y, w)| (a.0 + x * w, a.1 + y * w));
        assert!(sx.abs() < 1e-12 && sy.abs() < 1e-12);
    }
}
