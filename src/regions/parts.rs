//! The built-in region detector: the task lexicon picks part names
//! (`shapes::lexicon::task_parts(C, G)`), and the part labels of the fitted category prior
//! carry them onto the clouds. The input takes the label of its nearest prior point (the
//! prior fitted by the generator, or fitted here to the input when the generator was not
//! the prior). A candidate with a `part` label attribute (the prior generator's) is masked
//! directly; any other candidate gets the prior fitted to it (complete-shape fit) and takes
//! its nearest prior labels. The per-category table is in `shapes::lexicon`'s docs.
//!
//! A prompt that names no family uses the generic lexicon (`shapes::lexicon::task_parts_for`),
//! whose parts are height bands along the frame's up axis: every cloud is labelled by the
//! bands of its own height ([`crate::shapes::prompt::height_band`]), no prior fitted.

use std::sync::atomic::AtomicBool;

use super::{Regions, RegionsError, RegionsParams, RegionsRequest};
use crate::cloud::PointCloud;
use crate::generate::fit_prior;
use crate::geom::kdtree::KdTree;
use crate::shapes::prompt::height_bands;
use crate::shapes::{TaskParts, prompt::GENERIC_PARTS, task_parts_for};

/// The part masks (see the module docs).
///
/// # Errors
/// [`RegionsError::Prior`] when a prior fit fails.
pub fn detect(
    params: &RegionsParams,
    req: &RegionsRequest<'_>,
    cancel: &AtomicBool,
) -> Result<Regions, RegionsError> {
    let task = task_parts_for(req.category, req.task);
    let Some(category) = req.category.family() else {
        return Ok(by_height(&task, req));
    };
    let generic_labels = req
        .generated
        .prior
        .as_ref()
        .is_some_and(|p| p.category.is_none());
    let fitted;
    let prior = if let Some(p) = req
        .generated
        .prior
        .as_ref()
        .filter(|p| p.category.is_some())
    {
        &p.cloud
    } else {
        fitted = fit_prior(
            category,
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
        // The generic prior's band labels do not name this family's parts.
        let own = (!generic_labels)
            .then(|| label_mask(&c.cloud, &task.parts))
            .flatten();
        let mask = if let Some(m) = own {
            m
        } else {
            let fit = fit_prior(
                category,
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

/// The generic detector: each cloud's points in the wanted height bands of its own extent
/// along +y (a candidate with the generic prior's `part` labels keeps them).
fn by_height(task: &TaskParts, req: &RegionsRequest<'_>) -> Regions {
    let wanted: Vec<bool> = GENERIC_PARTS
        .iter()
        .map(|p| task.parts.iter().any(|t| t == p))
        .collect();
    let mask = |points: &[[f32; 3]]| -> Vec<bool> {
        height_bands(points)
            .into_iter()
            .map(|b| wanted[b as usize])
            .collect()
    };
    let candidates = req
        .generated
        .candidates
        .iter()
        .map(|c| {
            Some(label_mask(&c.cloud, &task.parts).unwrap_or_else(|| mask(&c.cloud.positions)))
        })
        .collect();
    // The input is partial: its bands are those of the prior's extent when there is one.
    let input = match &req.generated.prior {
        Some(p) => transfer(&p.cloud, &task.parts, &req.input.positions),
        None => mask(&req.input.positions),
    };
    Regions {
        parts: task.parts.clone(),
        intent: Some(task.intent.name().into()),
        fallback: task.fallback,
        input,
        candidates,
    }
}
