//! The station's shared vocabulary: the enums that cross module
//! boundaries (the engine, the journal, the plant link, the reports), each
//! serialized under the wire names the files and messages already use.

use serde::{Deserialize, Serialize};

/// The localization schemes (their command-line names are `name()`'s).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "snake_case")]
#[value(rename_all = "snake_case")]
pub enum Scheme {
    /// I: colour stickers, PnP.
    Color,
    /// II: ArUco tags, PnP.
    Aruco,
    /// III: the closed galvo loop, pose from fiducial pixels and ranges.
    Ylgs,
    /// III as the paper does it: its range formula and a rigid fit.
    YlgsPaperFormula,
    /// The ArUco pose rescaled to the ranged depths.
    Fused,
}

impl Scheme {
    /// Every scheme, in table order.
    pub const ALL: [Scheme; 5] = [
        Scheme::Color,
        Scheme::Aruco,
        Scheme::Ylgs,
        Scheme::YlgsPaperFormula,
        Scheme::Fused,
    ];

    /// The scheme's name on the command line and in reports (`ylgs_paper_formula`).
    pub fn name(self) -> &'static str {
        match self {
            Scheme::Color => "color",
            Scheme::Aruco => "aruco",
            Scheme::Ylgs => "ylgs",
            Scheme::YlgsPaperFormula => "ylgs_paper_formula",
            Scheme::Fused => "fused",
        }
    }

    /// The scheme of a name from [`Scheme::name`].
    pub fn parse(s: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|x| x.name() == s)
    }

    /// The scheme's position in [`Scheme::ALL`].
    pub fn index(self) -> usize {
        self as usize
    }

    /// Whether the scheme needs the galvo loop.
    pub fn uses_laser(self) -> bool {
        matches!(
            self,
            Scheme::Ylgs | Scheme::YlgsPaperFormula | Scheme::Fused
        )
    }
}

/// A device role of the station.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum DeviceRole {
    /// The camera.
    Camera,
    /// The galvanometer scanner.
    Galvo,
    /// The laser rangefinder.
    Rangefinder,
}

impl DeviceRole {
    /// Every role, in display order.
    pub const ALL: [DeviceRole; 3] = [Self::Camera, Self::Galvo, Self::Rangefinder];

    /// Its name in events and JSON (`camera`, `galvo`, `rangefinder`).
    pub fn name(self) -> &'static str {
        match self {
            Self::Camera => "camera",
            Self::Galvo => "galvo",
            Self::Rangefinder => "rangefinder",
        }
    }
}

impl std::fmt::Display for DeviceRole {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

impl std::fmt::Display for Scheme {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}
