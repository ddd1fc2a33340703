//! Point spacing: the distance from each point to its nearest *other* point, the one
//! estimator behind every "spacing" of the crate (splat radii, support and visibility
//! radii, fusion and projection tolerances, ICP's visibility cells). Callers reduce it as
//! they need: the median over all points ([`median_spacing`]) or the mean over a probe
//! ([`mean_spacing`]).

use rayon::prelude::*;

use super::kdtree::KdTree;

/// Squared distance from each of `points` to its nearest other point of `tree` (which
/// holds `points` or a superset), in order; 0 where the tree has no second point.
#[must_use]
pub fn nearest_other_dist2(points: &[[f32; 3]], tree: &KdTree) -> Vec<f32> {
    points
        .par_iter()
        .map(|p| tree.knn(p, 2).get(1).map_or(0.0, |n| n.dist2))
        .collect()
}

/// Median distance from a point to its nearest other point (0 for fewer than 2 points).
#[must_use]
pub fn median_spacing(points: &[[f32; 3]]) -> f32 {
    if points.len() < 2 {
        return 0.0;
    }
    let tree = KdTree::new(points);
    let mut d: Vec<f32> = nearest_other_dist2(points, &tree)
        .into_iter()
        .map(f32::sqrt)
        .collect();
    let mid = d.len() / 2;
    *d.select_nth_unstable_by(mid, f32::total_cmp).1
}

/// Mean distance from each point of `probe` to its nearest other point of `tree` (0 for an
/// empty probe).
#[must_use]
pub fn mean_spacing(probe: &[[f32; 3]], tree: &KdTree) -> f64 {
    nearest_other_dist2(probe, tree)
        .into_iter()
        .map(|d| f64::from(d).sqrt())
        .sum::<f64>()
        / probe.len().max(1) as f64
}
