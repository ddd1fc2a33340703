//! `FlowGrasp` (§FlowGrasp): a conditional flow-matching model that turns noise into grasp
//! vectors of a hand, conditioned on the restored shape, its task region and the task text.
//!
//! - [`text`]: the built-in deterministic task-text encoder;
//! - [`text_onnx`]: a user's ONNX text encoder with a word-vocabulary tokenizer;
//! - [`frame`]: the model's frame (+y up) and an object's, for shapes in another frame;
//! - [`model`]: the two ONNX files (encoder, velocity net), their contract checks
//!   (`docs/models.md`, section `FlowGrasp`), encoding a shape;
//! - [`sampler`]: the ODE integrators (Euler, midpoint, RK4) behind [`sampler::VelocityField`],
//!   the seeded noise, the flow of every state and its de-normalisation.
//!
//! ```no_run
//! use tosc::flowgrasp::{FlowGrasp, SampleParams, text};
//! use tosc::hand::{HandModel, shadow::ShadowHand};
//! # fn main() -> Result<(), Box<dyn std::error::Error>> {
//! # let points: Vec<[f32; 3]> = Vec::new();
//! let hand = ShadowHand::load_default()?;
//! let model = FlowGrasp::load_default(&hand)?;
//! let mask = vec![true; points.len()];
//! let cond = model.encode(&points, &mask, &text::embed("pour water from the mug"))?;
//! let flow = model.sample(&cond, &SampleParams::default())?;
//! let grasps = &flow.grasps; // K × 31, metres and radians, object frame
//! # Ok(()) }
//! ```

pub mod frame;
pub mod model;
pub mod sampler;
pub mod text;
pub mod text_onnx;

use std::path::PathBuf;

pub use frame::UpFrame;
pub use model::{Condition, FlowGrasp, FlowGraspInfo};
pub use sampler::{Flow, SampleParams, Solver, VelocityField};
pub use text_onnx::{TextEncoder, Tokenizer};

use crate::models::ModelError;

/// What went wrong loading or running `FlowGrasp`.
#[derive(Debug, thiserror::Error)]
pub enum FlowGraspError {
    /// A model file breaks its contract or the backend failed.
    #[error(transparent)]
    Model(#[from] ModelError),
    /// The tokenizer file cannot be used.
    #[error("tokenizer {path}: {detail}")]
    Tokenizer {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        detail: String,
    },
    /// The text encoder given is not the one the model was trained on.
    #[error(
        "{model} was trained on the text encoder `{trained}`, not `{given}` \
         (give --text-encoder/--tokenizer for a user encoder, none for builtin-hash-v1)"
    )]
    TextEncoder {
        /// The model's encoder file.
        model: PathBuf,
        /// `tosc.text_encoder` of the model.
        trained: String,
        /// The name of the encoder given.
        given: String,
    },
    /// An input that cannot be used (shape, mask, condition, K).
    #[error("invalid FlowGrasp input: {0}")]
    Input(String),
}
