//! Task-relevant regions (DESIGN stage 4): a mask over the input `P_in^task` and over each
//! generated shape `P_gen^task`, the sets Eq. 1's task term aligns.
//!
//! - [`parts`] (built-in): the fitted prior's part labels chosen by the category's task
//!   lexicon (`shapes::lexicon::task_parts`), carried to the input and to each candidate
//!   by nearest prior point;
//! - [`manual`]: a mask painted in the app (a `Mask` attribute, "selection" by default, or
//!   painted indices stored in the session) on the input or on a candidate;
//! - [`import`]: mask files made elsewhere (SAM + an LLM, as the paper does): per-point
//!   masks, or image-space masks projected through a camera onto the clouds.
//!
//! A candidate without a mask (`None`) gets one at alignment, transferred from the input
//! at the initial pose (`pipeline::align`).

pub mod command;
pub mod import;
pub mod manual;
pub mod parts;

use std::collections::BTreeMap;
use std::path::PathBuf;
use std::sync::atomic::AtomicBool;

use serde::{Deserialize, Serialize};

use crate::cloud::PointCloud;
use crate::cloud::io::IoError;
use crate::generate::{GenerateError, GenerateOutput, PriorParams};
use crate::geom::camera::Camera;
use crate::shapes::CategoryPrompt;

/// Which detector makes the masks.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case", tag = "kind")]
pub enum RegionMethod {
    /// Part labels of the fitted prior + the task lexicon (default).
    #[default]
    Parts,
    /// Painted masks.
    Manual,
    /// Mask files in a directory (`docs/plugins.md`).
    Import {
        /// The directory.
        dir: PathBuf,
    },
    /// Masks from an external program (the command protocol, `docs/plugins.md`).
    Command(crate::plugin::CommandParams),
}

impl RegionMethod {
    /// A fingerprint of the mask files an import reads (names, sizes, times): part of the
    /// stage's cache key, so editing a mask re-runs the stage.
    #[must_use]
    pub fn external_fingerprint(&self) -> Vec<u8> {
        match self {
            Self::Import { dir } => crate::base::files_fingerprint(dir),
            // The program itself: replacing it re-runs the stage.
            Self::Command(p) => crate::base::files_fingerprint(&p.program),
            _ => Vec::new(),
        }
    }
}

/// Parameters of the regions stage; every field has a default.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct RegionsParams {
    /// The detector (default [`RegionMethod::Parts`]).
    pub method: RegionMethod,
    /// The mask attribute [`RegionMethod::Manual`] reads (default "selection", the name the
    /// app's selection tools save).
    pub attribute: String,
    /// Painted input points (indices into `P_in`), overriding the attribute (user choice,
    /// stored in sessions).
    pub painted_input: Option<Vec<u32>>,
    /// Painted points of the cloud as given (before stage 0 resampled it; what the app's
    /// selection tools paint), mapped into `P_in` through stage 0's source indices; used
    /// when `painted_input` is `None`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub painted_source: Option<Vec<u32>>,
    /// Painted candidate points, by candidate index (indices into its `P_gen`).
    pub painted_candidates: BTreeMap<usize, Vec<u32>>,
    /// Prior fit used by [`RegionMethod::Parts`] when the generator fitted none.
    pub prior: PriorParams,
}

impl Default for RegionsParams {
    fn default() -> Self {
        Self {
            method: RegionMethod::Parts,
            attribute: crate::cloud::SELECTION.into(),
            painted_input: None,
            painted_source: None,
            painted_candidates: BTreeMap::new(),
            prior: PriorParams::default(),
        }
    }
}

/// The masks.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Regions {
    /// Part names chosen (parts method), else empty.
    pub parts: Vec<String>,
    /// The lexicon's intent (parts method).
    pub intent: Option<String>,
    /// Whether the lexicon understood nothing and fell back to the use parts.
    pub fallback: bool,
    /// Mask over `P_in`.
    pub input: Vec<bool>,
    /// Mask over each candidate's `P_gen` (`None`: transferred at alignment).
    pub candidates: Vec<Option<Vec<bool>>>,
}

/// Why the regions stage failed.
#[derive(Debug, thiserror::Error)]
pub enum RegionsError {
    /// No mask where one is needed.
    #[error("no task mask for {what}: {hint}")]
    NoMask {
        /// On what.
        what: String,
        /// How to give one.
        hint: String,
    },
    /// A mask that does not fit its cloud or image.
    #[error("bad mask {path}: {detail}")]
    BadMask {
        /// The file, or a description.
        path: PathBuf,
        /// What is wrong.
        detail: String,
    },
    /// A file error.
    #[error(transparent)]
    Io(#[from] IoError),
    /// The prior fit failed.
    #[error("fitting the prior for the part regions: {0}")]
    Prior(#[from] GenerateError),
    /// The regions program failed.
    #[error("the regions program: {0}")]
    Program(#[source] crate::plugin::ProgramError),
    /// The run was cancelled.
    #[error("cancelled")]
    Cancelled,
}

impl From<crate::plugin::ProgramError> for RegionsError {
    fn from(e: crate::plugin::ProgramError) -> Self {
        match e {
            crate::plugin::ProgramError::Cancelled => Self::Cancelled,
            crate::plugin::ProgramError::Io(e) => Self::Io(e),
            e => Self::Program(e),
        }
    }
}

/// What the detectors see.
#[derive(Debug, Clone, Copy)]
pub struct RegionsRequest<'a> {
    /// `P_in`.
    pub input: &'a PointCloud,
    /// For each point of `P_in`, its index in the cloud as given (stage 0's).
    pub source_indices: &'a [u32],
    /// Stage 3's output.
    pub generated: &'a GenerateOutput,
    /// Category C (the prompt; its family, if any, picks the lexicon).
    pub category: &'a CategoryPrompt,
    /// Task text G.
    pub task: &'a str,
    /// The depth stage's camera.
    pub camera: &'a Camera,
    /// The depth stage's image (what a `command` detector's program segments).
    pub depth: &'a crate::geom::depth::DepthImage,
    /// Seed.
    pub seed: u64,
}

/// Runs the chosen detector.
///
/// # Errors
/// See [`RegionsError`].
pub fn detect(
    params: &RegionsParams,
    req: &RegionsRequest<'_>,
    cancel: &AtomicBool,
) -> Result<Regions, RegionsError> {
    match &params.method {
        RegionMethod::Parts => parts::detect(params, req, cancel),
        RegionMethod::Manual => manual::detect(params, req),
        RegionMethod::Import { dir } => import::detect(dir, req),
        RegionMethod::Command(p) => command::detect(p, req, cancel),
    }
}

/// A mask of `n` flags from indices.
///
/// # Errors
/// [`RegionsError::BadMask`] for an index past `n`.
pub fn mask_from_indices(indices: &[u32], n: usize, what: &str) -> Result<Vec<bool>, RegionsError> {
    let mut m = vec![false; n];
    for &i in indices {
        *m.get_mut(i as usize).ok_or_else(|| RegionsError::BadMask {
            path: PathBuf::from(what),
            detail: format!("index {i} is past the {n} points"),
        })? = true;
    }
    Ok(m)
}
