//! Stage 6: fusion of the input and each aligned generated shape into a candidate
//! `P_can` of `N_can` points (the paper: 2048).
//!
//! Rule: every observed point is kept unmoved; a generated point is added only where
//! nothing was observed — farther than the fill distance (default 2 × the input's median
//! spacing) from every input point. The union is thinned to `N_can` by farthest point
//! sampling, starting from an observed point, so the density is even: otherwise a
//! 2048-point scan alone would fill the whole budget and the completion would vanish.
//! (When the union has fewer than `N_can` points it is padded with random duplicates.)
//! Each candidate carries `observed` (from `P_in`) and `task` masks (the input's mask on
//! observed points, the candidate's on generated ones).

use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use super::{AlignOutput, InputOutput, StageError};
use crate::cloud::{Attribute, PointCloud};
use crate::geom::kdtree::KdTree;
use crate::geom::sampling::{fps, resample_indices};
use crate::geom::spacing::median_spacing;
use crate::regions::Regions;

/// Parameters of stage 6.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct FuseParams {
    /// `N_can` (default 2048).
    pub points: usize,
    /// Fill distance, metres (`None` = 2 × the input's median spacing, default).
    pub fill_distance: Option<f32>,
}

impl Default for FuseParams {
    fn default() -> Self {
        Self {
            points: 2048,
            fill_distance: None,
        }
    }
}

/// Stage 6's result.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FuseOutput {
    /// One fused candidate per aligned candidate, with `observed` and `task` masks.
    pub candidates: Vec<PointCloud>,
    /// The fill distance used, metres.
    pub fill_distance: f32,
}

/// Fuses every candidate.
///
/// # Errors
/// [`StageError::Invalid`] for `N_can` = 0 or a bad fill distance.
pub fn run(
    input: &InputOutput,
    regions: &Regions,
    aligned: &AlignOutput,
    params: &FuseParams,
) -> Result<FuseOutput, StageError> {
    if params.points == 0 {
        return Err(StageError::Invalid("fuse.points must be positive".into()));
    }
    let observed = &input.cloud.positions;
    let fill = params
        .fill_distance
        .unwrap_or_else(|| 2.0 * median_spacing(observed));
    if !(fill.is_finite() && fill >= 0.0) {
        return Err(StageError::Invalid(format!(
            "fuse.fill_distance must be finite and non-negative, got {fill}"
        )));
    }
    let tree = KdTree::new(observed);
    let fill2 = fill * fill;
    let candidates = aligned
        .candidates
        .par_iter()
        .map(|c| {
            let mut positions = observed.clone();
            let mut is_observed = vec![true; observed.len()];
            let mut task = regions.input.clone();
            for (p, &t) in c.aligned.iter().zip(&c.task_mask) {
                if tree.nearest(p).is_none_or(|nb| nb.dist2 > fill2) {
                    positions.push(*p);
                    is_observed.push(false);
                    task.push(t);
                }
            }
            let picks = if positions.len() >= params.points {
                fps(&positions, params.points, 0)?
            } else {
                resample_indices(positions.len(), params.points, 0)?
            };
            let mut cloud =
                PointCloud::from_positions(picks.iter().map(|&i| positions[i]).collect());
            cloud.attributes.insert(
                crate::cloud::OBSERVED.into(),
                Attribute::Mask(picks.iter().map(|&i| is_observed[i]).collect()),
            );
            cloud.attributes.insert(
                crate::cloud::TASK.into(),
                Attribute::Mask(picks.iter().map(|&i| task[i]).collect()),
            );
            Ok(cloud)
        })
        .collect::<Result<Vec<_>, StageError>>()?;
    Ok(FuseOutput {
        candidates,
        fill_distance: fill,
    })
}
