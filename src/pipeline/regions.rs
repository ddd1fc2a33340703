//! Stage 4: task-region masks on the input and on each candidate (`crate::regions`).

use std::sync::atomic::AtomicBool;

use super::{DepthOutput, InputOutput, PipelineInput, StageError};
use crate::generate::GenerateOutput;
use crate::regions::{Regions, RegionsParams, RegionsRequest, detect};

/// Runs the chosen detector.
///
/// # Errors
/// The detector's errors.
pub fn run(
    inp: &PipelineInput,
    input: &InputOutput,
    depth: &DepthOutput,
    generated: &GenerateOutput,
    params: &RegionsParams,
    seed: u64,
    cancel: &AtomicBool,
) -> Result<Regions, StageError> {
    let req = RegionsRequest {
        input: &input.cloud,
        source_indices: &input.source_indices,
        generated,
        category: &inp.category,
        task: &inp.task,
        camera: &depth.camera,
        depth: &depth.image,
        seed,
    };
    let r = detect(params, &req, cancel)?;
    if r.input.len() != input.cloud.len() || r.candidates.len() != generated.candidates.len() {
        return Err(StageError::Invalid(
            "the region detector returned masks that do not match the clouds".into(),
        ));
    }
    Ok(r)
}
