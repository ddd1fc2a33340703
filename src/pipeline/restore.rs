//! Stage 8: the restored shape `P_restore` of the chosen candidate — the most plausible
//! one, or the user's choice (`RestoreParams::choose`, stored in sessions). The model's
//! decoder ran with the scoring batch; this stage picks and packages its output, so a
//! change of choice re-runs nothing but this. The restored cloud gets the chosen
//! candidate's `task` mask, carried over point by point (nearest fused point).

use serde::{Deserialize, Serialize};

use super::{FuseOutput, ScoreOutput, StageError};
use crate::cloud::{Attribute, PointCloud};
use crate::geom::kdtree::KdTree;

/// The task-region mask attribute (as on the fused candidates).
const TASK: &str = "task";

/// Parameters of stage 8.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(default)]
pub struct RestoreParams {
    /// The user's choice of candidate (`None` = the most plausible, default).
    pub choose: Option<usize>,
}

/// Stage 8's result.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RestoreOutput {
    /// The chosen candidate.
    pub chosen: usize,
    /// Whether the user chose it (else the score did).
    pub user_choice: bool,
    /// Its plausibility.
    pub plausibility: f32,
    /// `P_restore`.
    pub restored: PointCloud,
}

/// Picks the candidate and its restoration.
///
/// # Errors
/// [`StageError::Invalid`] for a choice past the candidates or an empty restoration.
pub fn run(
    fused: &FuseOutput,
    score: &ScoreOutput,
    params: &RestoreParams,
) -> Result<RestoreOutput, StageError> {
    let n = fused.candidates.len().min(score.evaluations.len());
    let chosen = params.choose.unwrap_or(score.best);
    let e = score
        .evaluations
        .get(chosen)
        .filter(|_| chosen < n)
        .ok_or_else(|| {
            StageError::Invalid(format!("candidate {chosen} chosen, but there are {n}"))
        })?;
    if e.restored.is_empty() {
        return Err(StageError::Model(format!(
            "{} restored candidate {chosen} to an empty cloud",
            score.model
        )));
    }
    let mut restored = PointCloud::from_positions(e.restored.clone());
    // The task region carries over from the chosen fused candidate (nearest point): the
    // grasp stage needs it on the shape it grasps.
    if let Some(source) = fused.candidates.get(chosen)
        && let Some(Attribute::Mask(mask)) = source.attributes.get(TASK)
    {
        let tree = KdTree::new(&source.positions);
        let transferred = restored
            .positions
            .iter()
            .map(|p| {
                tree.nearest(p)
                    .is_some_and(|nb| mask.get(nb.index) == Some(&true))
            })
            .collect();
        restored
            .attributes
            .insert(TASK.to_owned(), Attribute::Mask(transferred));
    }
    Ok(RestoreOutput {
        chosen,
        user_choice: params.choose.is_some(),
        plausibility: e.plausibility,
        restored,
    })
}
