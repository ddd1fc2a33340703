//! Procedural household objects with part labels, their task lexicon, and the virtual
//! depth scanner that turns any mesh into OakInk-PartialPC-style partial clouds.
//!
//! - [`build`]: watertight mesh building blocks (revolution, swept tubes, rounded boxes,
//!   extrusions);
//! - [`objects`]: the object library — one parameter struct per [`Category`], randomised
//!   from a seed, built as a union of labelled closed parts;
//! - [`lexicon`]: which parts serve a task sentence (OakInk intents and verbs);
//! - [`prompt`]: the category prompt C as free text, and the family it names, if any;
//! - [`scanner`]: the paper's dataset recipe (§Experimental Dataset): viewpoints around the
//!   object, depth with noise and foreground occlusion, back-projection, resampling;
//! - [`surface`]: the outer surface of a union of overlapping parts, for complete clouds.
//!
//! Frame: metres, y up for upright objects (the reference applies gravity along −y), the
//! bounding box centred at the origin (the reference's object frame).

pub mod build;
pub mod lexicon;
pub mod objects;
pub mod prompt;
pub mod scanner;
pub mod surface;

use std::fmt;
use std::str::FromStr;

use serde::{Deserialize, Serialize};

use crate::cloud::TriMesh;

pub use lexicon::{Intent, TaskParts, task_parts, task_parts_for};
pub use objects::ShapeParams;
pub use prompt::CategoryPrompt;
pub use scanner::{Scan, ScanError, ScanParams, ScanStats, Viewpoints, scan, write_scan};

/// Object seeds of the benchmark start here: far from the prior's template seeds (the
/// pipeline seed onwards, 0–5 by default) and the DAE data streams.
pub const OBJECT_SEED_BASE: u64 = 7_000_000;

/// A precondition of shape building that failed.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ShapeError {
    /// A parameter outside its domain (a profile point, a wall thicker than its radius…).
    #[error("invalid {name}: {detail}")]
    InvalidParameter {
        /// What was invalid.
        name: &'static str,
        /// Why.
        detail: String,
    },
    /// A category name that is not in [`Category::ALL`].
    #[error(
        "unknown category {0:?} (expected one of mug, cup, bowl, bottle, cylinder_bottle, \
         knife, hammer, fryingpan, spatula, trigger_sprayer, pen)"
    )]
    UnknownCategory(String),
}

/// Object categories of the procedural library. Names are OakInk's where OakInk has the
/// category (`fryingpan`, not `pan`); `spatula` is ours (OakInk has none).
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Category {
    /// Mug: body (thick-walled vessel), handle (swept tube sunk into the wall).
    Mug,
    /// Cup or tumbler without handle: body.
    Cup,
    /// Bowl with a foot: body.
    Bowl,
    /// Bottle with shoulder: body, neck, cap.
    Bottle,
    /// Straight cylindrical bottle or jar (OakInk `cylinder_bottle`): body, cap.
    CylinderBottle,
    /// Kitchen knife lying along x: blade, handle.
    Knife,
    /// Claw hammer, handle along y: head, handle.
    Hammer,
    /// Frying pan (OakInk `fryingpan`): body, handle.
    Fryingpan,
    /// Kitchen spatula (turner) lying along x: blade, handle.
    Spatula,
    /// Trigger spray bottle: body, neck (screw collar), head, trigger, nozzle.
    TriggerSprayer,
    /// Capped pen lying along x: barrel, cap (with its clip).
    Pen,
}

impl Category {
    /// Every category, in declaration order.
    pub const ALL: [Self; 11] = [
        Self::Mug,
        Self::Cup,
        Self::Bowl,
        Self::Bottle,
        Self::CylinderBottle,
        Self::Knife,
        Self::Hammer,
        Self::Fryingpan,
        Self::Spatula,
        Self::TriggerSprayer,
        Self::Pen,
    ];

    /// The `snake_case` name (as in OakInk, and as serde writes it).
    #[must_use]
    pub fn name(self) -> &'static str {
        match self {
            Self::Mug => "mug",
            Self::Cup => "cup",
            Self::Bowl => "bowl",
            Self::Bottle => "bottle",
            Self::CylinderBottle => "cylinder_bottle",
            Self::Knife => "knife",
            Self::Hammer => "hammer",
            Self::Fryingpan => "fryingpan",
            Self::Spatula => "spatula",
            Self::TriggerSprayer => "trigger_sprayer",
            Self::Pen => "pen",
        }
    }

    /// Whether the model's +y is where the object's top is when it rests on a table (every
    /// family but the hammer, which stands on its handle's end along +y and rests on its
    /// side).
    #[must_use]
    pub fn rests_upright(self) -> bool {
        self != Self::Hammer
    }

    /// Part names of the generated meshes, in label order (`TriMesh::part_names`).
    #[must_use]
    pub fn parts(self) -> &'static [&'static str] {
        match self {
            Self::Mug | Self::Fryingpan => &["body", "handle"],
            Self::Cup | Self::Bowl => &["body"],
            Self::Bottle => &["body", "neck", "cap"],
            Self::CylinderBottle => &["body", "cap"],
            Self::Knife | Self::Spatula => &["blade", "handle"],
            Self::Hammer => &["head", "handle"],
            Self::TriggerSprayer => &["body", "neck", "head", "trigger", "nozzle"],
            Self::Pen => &["barrel", "cap"],
        }
    }
}

impl fmt::Display for Category {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

impl FromStr for Category {
    type Err = ShapeError;

    /// Parses a `snake_case` name, ignoring case and surrounding space; `frying_pan` and
    /// `pan` are accepted for `fryingpan`.
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        let key = s.trim().to_ascii_lowercase().replace(['-', ' '], "_");
        match key.as_str() {
            "frying_pan" | "pan" => return Ok(Self::Fryingpan),
            _ => {}
        }
        Self::ALL
            .into_iter()
            .find(|c| c.name() == key)
            .ok_or_else(|| ShapeError::UnknownCategory(s.to_owned()))
    }
}

/// A generated object: its mesh with part labels and the parameters that made it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ProceduralObject {
    /// Category.
    pub category: Category,
    /// Seed the parameters were drawn from.
    pub seed: u64,
    /// Closed parts (possibly interpenetrating where they join), labelled per face with
    /// `part_names` = [`Category::parts`]; metres, bounding box centred at the origin.
    pub mesh: TriMesh,
    /// The parameters (serialisable; `params.build()` rebuilds `mesh`).
    pub params: ShapeParams,
}

/// Generates an object of `category` with parameters drawn from `seed`
/// (`ChaCha8Rng`); the same seed always gives the same mesh.
///
/// # Panics
/// Never in practice: sampled parameters lie inside the ranges the builders accept (the
/// tests build every category for many seeds).
#[must_use]
pub fn generate(category: Category, seed: u64) -> ProceduralObject {
    let params = ShapeParams::sample(category, seed);
    #[expect(
        clippy::expect_used,
        reason = "sampled parameters lie inside the ranges build() accepts; the tests build \
                  every category for many seeds"
    )]
    let mesh = params
        .build()
        .expect("sampled shape parameters are always valid");
    ProceduralObject {
        category,
        seed,
        mesh,
        params,
    }
}

/// The library entry point the CLI's `tosc synth` uses: [`generate`].
#[must_use]
pub fn synth(category: Category, seed: u64) -> ProceduralObject {
    generate(category, seed)
}

/// Builds an object from explicit parameters (for example edited JSON).
///
/// # Errors
/// [`ShapeError::InvalidParameter`] when the parameters do not make a valid shape.
pub fn generate_with(params: ShapeParams, seed: u64) -> Result<ProceduralObject, ShapeError> {
    let mesh = params.build()?;
    Ok(ProceduralObject {
        category: params.category(),
        seed,
        mesh,
        params,
    })
}
