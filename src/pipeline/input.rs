//! Stage 0: the partial cloud `P_in`, resampled to `N_in` points (the paper: 2048), with
//! its attributes (a painted "selection" mask survives).

use serde::{Deserialize, Serialize};

use super::{PipelineInput, StageError};
use crate::cloud::PointCloud;
use crate::geom::sampling::resample_indices;

/// Parameters of stage 0.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct InputParams {
    /// `N_in` (default 2048, the paper's); 0 keeps the cloud as it is.
    pub points: usize,
}

impl Default for InputParams {
    fn default() -> Self {
        Self { points: 2048 }
    }
}

/// Stage 0's result.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct InputOutput {
    /// `P_in` at `N_in` points (random subset without replacement, ascending; duplicates
    /// when the scan has fewer points).
    pub cloud: PointCloud,
    /// Points of the cloud as given.
    pub source_points: usize,
    /// For each point of `cloud`, the index of the point of the cloud as given it copies:
    /// what maps a selection painted on the loaded cloud into `P_in`. Left out of the JSON
    /// (and so of the stage's fingerprint): it follows from the same input, `N_in` and seed
    /// as `cloud`, and sessions recorded before it keep replaying.
    #[serde(skip)]
    pub source_indices: Vec<u32>,
}

/// Resamples the input.
///
/// # Errors
/// [`StageError::Invalid`] for a cloud under 16 points, with non-finite coordinates, or
/// whose points coincide or lie on one line or in one plane.
pub fn run(
    input: &PipelineInput,
    params: &InputParams,
    seed: u64,
) -> Result<InputOutput, StageError> {
    let c = &input.cloud;
    if c.len() < 16 {
        return Err(StageError::Invalid(format!(
            "the input cloud has {} points; at least 16 are needed",
            c.len()
        )));
    }
    if c.positions.iter().flatten().any(|v| !v.is_finite()) {
        return Err(StageError::Invalid(
            "the input cloud has non-finite coordinates".into(),
        ));
    }
    // Caught here, with what is wrong, rather than as a kernel's precondition stages later
    // (a point cloud of one place used to fail the viewpoint's distance check).
    if let Some(d) = crate::geom::pca::PrincipalFrame::of(&c.positions)?.degeneracy() {
        return Err(StageError::Invalid(format!(
            "the input cloud of {} points is degenerate: {d}; hidden point removal and the \
             depth view need a surface that spans three dimensions",
            c.len()
        )));
    }
    let picks: Vec<usize> = if params.points == 0 {
        (0..c.len()).collect()
    } else {
        resample_indices(c.len(), params.points, seed)?
    };
    let cloud = if params.points == 0 {
        c.clone()
    } else {
        c.select(&picks)
    };
    Ok(InputOutput {
        cloud,
        source_points: c.len(),
        source_indices: picks.into_iter().map(|i| i as u32).collect(),
    })
}
