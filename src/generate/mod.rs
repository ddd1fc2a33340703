//! Candidate generation (DESIGN stage 3): from the depth view of the partial cloud, the
//! category prompt C and the control scales λ₁…λₙ, one generated shape `P_gen^i` per λ.
//!
//! Three generators implement [`Generator`]:
//! - [`prior`] (built-in, offline): the category's procedural shape model fitted to the
//!   observation, completed by the object's symmetries; λ trades faithfulness to the
//!   observed points (and their holes) against the prior, like the paper's `ControlNet` scale.
//!   A prompt that names no procedural family ("cracker box", "power drill") is served by
//!   the category-agnostic prior of [`generic`] (symmetries and free space detected on the
//!   observation, the rest filled by its carved convex hull), under the same λ rule;
//! - [`command`]: the external command protocol (`job.json` in, files and `result.json`
//!   out), for `ControlNet` + `Hunyuan3D` or anything else (`docs/plugins.md`);
//! - [`import`]: a directory of precomputed candidates, or the reference's per-sample files.

pub mod command;
pub mod generic;
pub mod import;
pub mod prior;

use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};

use serde::{Deserialize, Serialize};

use crate::cloud::io::IoError;
use crate::cloud::{PointCloud, TriMesh};
use crate::geom::GeomError;
use crate::geom::camera::Camera;
use crate::geom::depth::DepthImage;
use crate::shapes::CategoryPrompt;

pub use generic::{GenericFit, GenericParams, fit_generic};
pub use prior::{FittedPrior, PriorGenerator, PriorParams, Symmetry, fit_prior};

/// Everything a generator may use (stages 0–2's outputs and the parameters of stage 3).
#[derive(Debug, Clone, Copy)]
pub struct GenerateRequest<'a> {
    /// The partial input `P_in` (object frame, `N_in` points).
    pub input: &'a PointCloud,
    /// The depth image of the chosen viewpoint (stage 2).
    pub depth: &'a DepthImage,
    /// The camera of `depth`.
    pub camera: &'a Camera,
    /// The category prompt C (any word or phrase; the family it names, if any, picks the
    /// prior).
    pub category: &'a CategoryPrompt,
    /// The task text G (generators may ignore it; the paper's `ControlNet` does).
    pub task: &'a str,
    /// Control scales λ, one candidate each.
    pub scales: &'a [f32],
    /// Seed of every random choice.
    pub seed: u64,
    /// Points per generated shape `N_gen` (meshes are sampled to this many).
    pub points: usize,
}

/// Which frame a generated shape is in.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ShapeFrame {
    /// Already placed on the input (the prior generator fits it): alignment starts from the
    /// identity.
    Input,
    /// Its own frame and scale (a generative model's output): alignment searches starts.
    Own,
}

/// An RGBA image (8 bits per channel, row-major).
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct RgbaImage {
    /// Width in pixels.
    pub width: u32,
    /// Height in pixels.
    pub height: u32,
    /// `width · height · 4` bytes.
    pub rgba: Vec<u8>,
}

/// One generated candidate shape.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Generated {
    /// Its control scale λ.
    pub scale: f32,
    /// The generated points `P_gen` (`N_gen`, with a `part` label when the generator knows
    /// the parts, and any mask attribute it wrote).
    pub cloud: PointCloud,
    /// The mesh it was sampled from, when the generator made one.
    pub mesh: Option<TriMesh>,
    /// The generated RGB image, when the generator made one.
    pub image: Option<RgbaImage>,
    /// The frame of `cloud`.
    pub frame: ShapeFrame,
    /// Where it came from (a file, or "prior").
    pub source: String,
}

/// What a generator returns.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct GenerateOutput {
    /// One candidate per control scale, in the order of the request's scales (or of the
    /// imported directory).
    pub candidates: Vec<Generated>,
    /// The fitted shape prior, when the generator fitted one (the `parts` regions reuse it).
    pub prior: Option<FittedPrior>,
}

/// Why generation failed. Every variant names what was wrong and where.
#[derive(Debug, thiserror::Error)]
pub enum GenerateError {
    /// A parameter out of range.
    #[error("invalid generator parameter {name}: {detail}")]
    InvalidParameter {
        /// Which.
        name: &'static str,
        /// Why.
        detail: String,
    },
    /// A geometry kernel's precondition failed.
    #[error("{what}: {source}")]
    Geom {
        /// What was being done.
        what: String,
        /// The kernel's error.
        source: GeomError,
    },
    /// A file could not be read or written.
    #[error(transparent)]
    Io(#[from] IoError),
    /// The external program did not run to a successful exit.
    #[error("the generator program: {0}")]
    Program(#[source] crate::plugin::ProgramError),
    /// An output (`result.json`, a shape or image file) is missing, malformed or does not
    /// cover what was asked.
    #[error("bad generator output {path}: {detail}")]
    BadOutput {
        /// The file (or directory) at fault.
        path: PathBuf,
        /// What is wrong.
        detail: String,
    },
    /// The run was cancelled.
    #[error("cancelled")]
    Cancelled,
}

/// A candidate generator (DESIGN stage 3's plug-in point).
pub trait Generator: Send + Sync {
    /// A short name for logs and the UI ("prior", "command:PROG", "import:DIR").
    fn name(&self) -> String;

    /// Generates the candidates. Implementations poll `cancel` between expensive steps and
    /// return [`GenerateError::Cancelled`] when it is set.
    ///
    /// # Errors
    /// See [`GenerateError`].
    fn generate(
        &self,
        request: &GenerateRequest<'_>,
        cancel: &AtomicBool,
    ) -> Result<GenerateOutput, GenerateError>;
}

/// Which generator to use, as a serialisable parameter (sessions store it).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case", tag = "kind")]
pub enum GeneratorSpec {
    /// The built-in shape-prior generator.
    Prior(PriorParams),
    /// An external program (DESIGN's command protocol).
    Command(crate::plugin::CommandParams),
    /// A directory of precomputed candidates.
    Import(import::ImportParams),
}

impl Default for GeneratorSpec {
    fn default() -> Self {
        Self::Prior(PriorParams::default())
    }
}

impl GeneratorSpec {
    /// A fingerprint of the files this generator reads besides its parameters (the import
    /// directory's or the program's names, sizes and times): part of the stage's cache key.
    #[must_use]
    pub fn external_fingerprint(&self) -> Vec<u8> {
        match self {
            Self::Prior(_) => Vec::new(),
            Self::Command(p) => crate::base::files_fingerprint(&p.program),
            Self::Import(p) => crate::base::files_fingerprint(&p.dir),
        }
    }

    /// Builds the generator.
    #[must_use]
    pub fn build(&self) -> Box<dyn Generator> {
        match self {
            Self::Prior(p) => Box::new(PriorGenerator::new(p.clone())),
            Self::Command(p) => Box::new(command::CommandGenerator::new(p.clone())),
            Self::Import(p) => Box::new(import::ImportGenerator::new(p.clone())),
        }
    }
}

/// [`GenerateError::Cancelled`] when `cancel` is set.
impl From<crate::plugin::ProgramError> for GenerateError {
    fn from(e: crate::plugin::ProgramError) -> Self {
        match e {
            crate::plugin::ProgramError::Cancelled => Self::Cancelled,
            crate::plugin::ProgramError::Io(e) => Self::Io(e),
            e => Self::Program(e),
        }
    }
}

pub(crate) fn check_cancel(cancel: &AtomicBool) -> Result<(), GenerateError> {
    if cancel.load(Ordering::Relaxed) {
        Err(GenerateError::Cancelled)
    } else {
        Ok(())
    }
}

/// Wraps a geometry error with what was being done.
pub(crate) fn geom(what: impl Into<String>) -> impl FnOnce(GeomError) -> GenerateError {
    let what = what.into();
    move |source| GenerateError::Geom { what, source }
}
