//! The built-in region detector: the task lexicon picks part names
//! (`shapes::lexicon::task_parts(C, G)`), and the part labels of the fitted category prior
//! carry them onto the clouds. The input takes the label of its nearest prior point (the
//! prior fitted by the generator, or fitted here to the input when the generator was not
//! the prior). A candidate with a `part` label attribute (the prior generator's) is masked
//! directly; any other candidate gets the prior fitted to it (complete-shape fit) and takes
//! its nearest prior labels. The per-category table is in `shapes::lexicon`'s docs.

use std::sync::atomic::AtomicBool;

use super::{Regions, RegionsError, RegionsParams, RegionsRequest};
use crate::cloud::PointCloud;
use crate::generate::fit_prior;
use crate::geom::kdtree::KdTree;
use crate::shapes::task_parts;

/// The part masks (see the module docs).
///
/// # Errors
/// [`RegionsError::Prior`] when a prior fit fails.
pub fn detect(
    params: &RegionsParams,
    req: &RegionsRequest<'_>,
    cancel: &AtomicBool,
) -> Result<Regions, RegionsError> {
    let task = task_parts(req.category, req.task);
    let fitted;
    let prior = if let Some(p) = &req.generated.prior {
        &p.cloud
    } else {
        fitted = fit_prior(
            req.category,
            &req.input.positions,
            Some(req.camera),
            &params.prior,
            req.seed,
            cancel,
        )?;
        &fitted.cloud
    };
    let input = transfer(prior, &task.parts, &req.input.positions);
    let mut candidates = Vec::with_capacity(req.generated.candidates.len());
    for c in &req.generated.candidates {
        let mask = if let Some(m) = label_mask(&c.cloud, &task.parts) {
            m
        } else {
            let fit = fit_prior(
                req.category,
                &c.cloud.positions,
                None,
                &params.prior,
                req.seed,
                cancel,
            )?;
            transfer(&fit.cloud, &task.parts, &c.cloud.positions)
        };
        candidates.push(Some(mask));
    }
    Ok(Regions {
        parts: task.parts,
        intent: Some(task.intent.name().into()),
        fallback: task.fallback,
        input,
        candidates,
    })
}

/// The mask of a cloud's own `part` labels that are in `parts`, when it has them.
fn label_mask(cloud: &PointCloud, parts: &[String]) -> Option<Vec<bool>> {
    let (values, names) = cloud.labels(crate::cloud::PART)?;
    let wanted: Vec<bool> = names.iter().map(|n| parts.contains(n)).collect();
    Some(
        values
            .iter()
            .map(|&v| wanted.get(v as usize).copied().unwrap_or(false))
            .collect(),
    )
}

/// Each point takes the part of its nearest `prior` point: in `parts` or not.
fn transfer(prior: &PointCloud, parts: &[String], points: &[[f32; 3]]) -> Vec<bool> {
    let Some(prior_mask) = label_mask(prior, parts) else {
        return vec![false; points.len()];
    };
    let tree = KdTree::new(&prior.positions);
    points
        .iter()
        .map(|p| tree.nearest(p).is_some_and(|nb| prior_mask[nb.index]))
        .collect()
}
