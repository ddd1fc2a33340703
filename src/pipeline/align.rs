//! Stage 5: Eq. 1, the scale-aware, task-weighted ICP of `geom::icp` —
//! `argmin_{k,tr} CD(P_in, tr(k P_gen)) + w_task · CD(P_in^task, tr(k P_gen^task))`.
//!
//! Two steps per candidate:
//! 1. **Search** — the global pose from the whole shapes (`w_task` = 0, no masks): for a
//!    shape in its own frame, `geom::icp::icp`'s multi-start search; for one the generator
//!    already placed on the input (the prior), a local run from the identity. Its key is the
//!    generated shapes' key and the ICP parameters without `w_task`, so a change of `w_task`
//!    or of the regions reuses it.
//! 2. **Refine** — the full Eq. 1 with the task term, warm-started from the search
//!    (`geom::icp::icp_from`, one start). The task region is small and often half-seen, a
//!    poor basis for a global search, but it decides the local optimum. Without masks on
//!    both sides or with `w_task` = 0 the refinement is the search.
//!
//! A candidate without a task mask gets the input's, transferred at the search pose: a
//! generated point is in the region when its nearest input point, within the transfer
//! radius (default 3 × the input's median spacing), is. Every ICP iteration's objective is
//! kept (`residuals`) for the convergence plot.

use std::sync::atomic::{AtomicBool, Ordering};

use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use super::{InputOutput, StageError};
use crate::base::{Key, json_bytes, key_of};
use crate::generate::{GenerateOutput, ShapeFrame};
use crate::geom::GeomError;
use crate::geom::icp::{IcpParams, IcpResult, TaskMasks, icp, icp_from};
use crate::geom::kdtree::KdTree;
use crate::geom::spacing::median_spacing;
use crate::geom::umeyama::Similarity;
use crate::regions::Regions;

/// Parameters of stage 5.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[serde(default)]
pub struct AlignParams {
    /// The ICP (default `geom::icp` defaults: `w_task` = 1, scale estimated, input → shape
    /// pairs, multi-start).
    pub icp: IcpParams,
    /// Radius for transferring the input's mask to a candidate without one, metres
    /// (`None` = 3 × the input's median spacing, default).
    pub transfer_radius: Option<f32>,
}

/// The global search of every candidate, with the key it is valid for.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Search {
    /// Key of the shapes and the search parameters.
    pub key: Key,
    /// One search per candidate.
    pub results: Vec<IcpResult>,
}

/// One aligned candidate.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct AlignedCandidate {
    /// The refinement (Eq. 1 with the task term), or the search's copy without one.
    pub refine: IcpResult,
    /// Whether the task term entered (masks on both sides, `w_task` > 0).
    pub task_term: bool,
    /// `tr(k ·)`: generated shape → input.
    pub transform: Similarity,
    /// `tr(k P_gen)`.
    pub aligned: Vec<[f32; 3]>,
    /// The candidate's task mask (from the regions stage, or transferred).
    pub task_mask: Vec<bool>,
    /// Whether `task_mask` was transferred from the input.
    pub mask_transferred: bool,
}

/// Stage 5's result.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct AlignOutput {
    /// One per candidate.
    pub candidates: Vec<AlignedCandidate>,
    /// The search the refinements started from.
    pub search: Search,
    /// Whether the search came from the cache (not part of the result's fingerprint).
    #[serde(skip)]
    pub search_reused: bool,
}

/// The search's key: the generated shapes' key and the ICP parameters without `w_task`.
#[must_use]
pub fn search_key(generate_key: &Key, params: &AlignParams) -> Key {
    let icp = IcpParams {
        w_task: 0.0,
        ..params.icp
    };
    key_of(&[generate_key, b"align-search", &json_bytes(&icp)])
}

/// The stage error of candidate `candidate`'s ICP, keeping the ICP's error as its source.
fn align_error(what: &'static str, candidate: usize) -> impl FnOnce(GeomError) -> StageError {
    move |source| StageError::Align {
        what,
        candidate,
        source,
    }
}

/// Aligns every candidate (in parallel; each is independent, so the result does not
/// depend on scheduling).
///
/// # Errors
/// ICP's errors, naming the candidate; [`StageError::Cancelled`].
pub fn run(
    input: &InputOutput,
    generated: &GenerateOutput,
    regions: &Regions,
    params: &AlignParams,
    search_key: Key,
    previous: Option<&Search>,
    cancel: &AtomicBool,
) -> Result<AlignOutput, StageError> {
    let target = &input.cloud.positions;
    let n = generated.candidates.len();
    let reuse = previous.filter(|s| s.key == search_key && s.results.len() == n);
    let search_params = IcpParams {
        w_task: 0.0,
        ..params.icp
    };
    let results: Vec<IcpResult> = match reuse {
        Some(s) => s.results.clone(),
        None => generated
            .candidates
            .par_iter()
            .enumerate()
            .map(|(i, c)| {
                if cancel.load(Ordering::Relaxed) {
                    return Err(StageError::Cancelled);
                }
                let src = &c.cloud.positions;
                let r = match c.frame {
                    ShapeFrame::Own => icp(src, target, None, &search_params),
                    ShapeFrame::Input => icp_from(src, target, None, &identity(), &search_params),
                };
                r.map_err(align_error("aligning", i))
            })
            .collect::<Result<_, _>>()?,
    };
    let radius = params
        .transfer_radius
        .unwrap_or_else(|| 3.0 * median_spacing(target));
    let input_tree = KdTree::new(target);
    let candidates = generated
        .candidates
        .par_iter()
        .zip(&results)
        .enumerate()
        .map(|(i, (c, search))| {
            if cancel.load(Ordering::Relaxed) {
                return Err(StageError::Cancelled);
            }
            let src = &c.cloud.positions;
            let (task_mask, mask_transferred) = match regions.candidates.get(i) {
                Some(Some(m)) if m.len() == src.len() => (m.clone(), false),
                Some(Some(m)) => {
                    return Err(StageError::Invalid(format!(
                        "candidate {i}: task mask of {} entries for {} points",
                        m.len(),
                        src.len()
                    )));
                }
                _ => {
                    let r2 = radius * radius;
                    let placed = search.transform.apply_all(src);
                    let m = placed
                        .iter()
                        .map(|p| {
                            input_tree
                                .nearest(p)
                                .is_some_and(|nb| nb.dist2 <= r2 && regions.input[nb.index])
                        })
                        .collect();
                    (m, true)
                }
            };
            let task_term = params.icp.w_task > 0.0
                && task_mask.iter().any(|&b| b)
                && regions.input.iter().any(|&b| b);
            let refine = if task_term {
                let masks = TaskMasks {
                    source: &task_mask,
                    target: &regions.input,
                };
                icp_from(src, target, Some(masks), &search.transform, &params.icp)
                    .map_err(align_error("refining", i))?
            } else {
                search.clone()
            };
            let transform = refine.transform;
            Ok(AlignedCandidate {
                aligned: transform.apply_all(src),
                refine,
                task_term,
                transform,
                task_mask,
                mask_transferred,
            })
        })
        .collect::<Result<Vec<_>, StageError>>()?;
    Ok(AlignOutput {
        candidates,
        search: Search {
            key: search_key,
            results,
        },
        search_reused: reuse.is_some(),
    })
}

/// The identity similarity.
fn identity() -> Similarity {
    Similarity::translation([0.0; 3])
}
