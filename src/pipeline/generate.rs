//! Stage 3: one generated shape per control scale λ, by the chosen generator
//! (`crate::generate`: `prior`, `command` or `import`).

use std::sync::atomic::AtomicBool;

use serde::{Deserialize, Serialize};

use super::{DepthOutput, InputOutput, PipelineInput, StageError};
use crate::generate::{GenerateOutput, GenerateRequest, GeneratorSpec};

/// Parameters of stage 3.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct GenerateParams {
    /// The generator (default: the built-in prior).
    pub generator: GeneratorSpec,
    /// Control scales λ (default 0.3, 0.5, 0.7, 0.9).
    pub scales: Vec<f32>,
    /// Points per generated shape `N_gen` (default 2048).
    pub points: usize,
}

impl Default for GenerateParams {
    fn default() -> Self {
        Self {
            generator: GeneratorSpec::default(),
            scales: vec![0.3, 0.5, 0.7, 0.9],
            points: 2048,
        }
    }
}

/// Runs the generator.
///
/// # Errors
/// [`StageError::Invalid`] for no scales or no candidates; the generator's errors.
pub fn run(
    inp: &PipelineInput,
    input: &InputOutput,
    depth: &DepthOutput,
    params: &GenerateParams,
    seed: u64,
    cancel: &AtomicBool,
) -> Result<GenerateOutput, StageError> {
    if params.scales.is_empty() {
        return Err(StageError::Invalid("no control scales given".into()));
    }
    if let Some(bad) = params.scales.iter().find(|l| !l.is_finite()) {
        return Err(StageError::Invalid(format!(
            "control scale {bad} is not finite"
        )));
    }
    let generator = params.generator.build();
    let request = GenerateRequest {
        input: &input.cloud,
        depth: &depth.image,
        camera: &depth.camera,
        category: &inp.category,
        task: &inp.task,
        scales: &params.scales,
        seed,
        points: params.points,
    };
    let out = generator.generate(&request, cancel)?;
    if out.candidates.is_empty() {
        return Err(StageError::Invalid(format!(
            "the generator {} returned no candidates",
            generator.name()
        )));
    }
    if let Some((i, _)) = out
        .candidates
        .iter()
        .enumerate()
        .find(|(_, c)| c.cloud.len() < 16)
    {
        return Err(StageError::Invalid(format!(
            "candidate {i} of {} has fewer than 16 points",
            generator.name()
        )));
    }
    Ok(out)
}
