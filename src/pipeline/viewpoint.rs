//! Stage 1: the viewpoint V that sees the most input points under Hidden Point Removal
//! (Katz et al. 2007), searched over a Fibonacci sphere (`geom::viewpoint`).

use serde::{Deserialize, Serialize};

use super::{InputOutput, StageError};
use crate::geom::viewpoint::{Viewpoint, ViewpointParams, best_viewpoint};

/// Stage 1's result.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ViewpointOutput {
    /// The chosen viewpoint and the visibility over the sphere.
    pub viewpoint: Viewpoint,
}

/// Searches the viewpoint.
///
/// # Errors
/// HPR's errors (too few points, a degenerate cloud, bad parameters).
pub fn run(input: &InputOutput, params: &ViewpointParams) -> Result<ViewpointOutput, StageError> {
    Ok(ViewpointOutput {
        viewpoint: best_viewpoint(&input.cloud.positions, params)?,
    })
}
