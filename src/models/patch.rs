//! Point grouping for the point-cloud Transformers (the DAE and the `FlowGrasp` encoder):
//! `n_groups` centres by farthest point sampling, each with its `group_size` nearest
//! neighbours, centred on it (Point-MAE's FPS + KNN tokenisation, paper §Network
//! architecture). Done once per cloud, in Rust, before the model runs.

use crate::geom::GeomError;
use crate::geom::kdtree::KdTree;
use crate::geom::sampling::fps;

/// A cloud split into local patches.
#[derive(Debug, Clone, PartialEq)]
pub struct Patches {
    /// Patch centres, `n_groups` points of the cloud (FPS order, the first is point 0).
    pub centres: Vec<[f32; 3]>,
    /// `n_groups × group_size` points, patch after patch, each minus its centre; within a
    /// patch nearest first (the centre itself, at the origin, comes first).
    pub neighbourhoods: Vec<[f32; 3]>,
    /// Index into the cloud of every neighbourhood point (same layout).
    pub indices: Vec<usize>,
    /// Number of patches.
    pub n_groups: usize,
    /// Points per patch.
    pub group_size: usize,
}

impl Patches {
    /// The centred points of patch `g` (empty when `g` is out of range).
    #[must_use]
    pub fn neighbourhood(&self, g: usize) -> &[[f32; 3]] {
        let k = self.group_size;
        self.neighbourhoods
            .get(g * k..(g + 1) * k)
            .unwrap_or_default()
    }
}

/// Splits `points` into `n_groups` patches of `group_size` points: FPS centres (starting at
/// point 0, as the training code does), then each centre's KNN, centred. Patches overlap
/// where they are close; points far from every centre may be in no patch.
///
/// # Errors
/// [`GeomError::TooFewPoints`] when there are fewer points than `n_groups` or
/// `group_size`; [`GeomError::InvalidParameter`] when either is 0.
pub fn patchify(
    points: &[[f32; 3]],
    n_groups: usize,
    group_size: usize,
) -> Result<Patches, GeomError> {
    if n_groups == 0 || group_size == 0 {
        return Err(GeomError::InvalidParameter {
            name: if n_groups == 0 {
                "n_groups"
            } else {
                "group_size"
            },
            detail: "must be at least 1".into(),
        });
    }
    let needed = n_groups.max(group_size);
    if points.len() < needed {
        return Err(GeomError::TooFewPoints {
            what: "patchify",
            needed,
            got: points.len(),
        });
    }
    let picks = fps(points, n_groups, 0)?;
    let centres: Vec<[f32; 3]> = picks.iter().map(|&i| points[i]).collect();
    let tree = KdTree::new(points);
    let knn = tree.knn_all(&centres, group_size);
    let mut neighbourhoods = Vec::with_capacity(n_groups * group_size);
    let mut indices = Vec::with_capacity(n_groups * group_size);
    for (c, nbs) in centres.iter().zip(&knn) {
        for nb in nbs {
            let p = points[nb.index];
            neighbourhoods.push([p[0] - c[0], p[1] - c[1], p[2] - c[2]]);
            indices.push(nb.index);
        }
    }
    Ok(Patches {
        centres,
        neighbourhoods,
        indices,
        n_groups,
        group_size,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geom::sampling::sample_mesh;
    use crate::shapes::{Category, generate};

    #[test]
    fn patches_are_fps_centres_with_their_nearest_points() {
        let mesh = generate(Category::Mug, 1).mesh;
        let pts = sample_mesh(&mesh, 2048, 0).unwrap().positions;
        let p = patchify(&pts, 64, 32).unwrap();
        assert_eq!(p.centres.len(), 64);
        assert_eq!(p.neighbourhoods.len(), 64 * 32);
        assert_eq!(p.centres[0], pts[0]);
        for g in 0..64 {
            let nb = p.neighbourhood(g);
            // The centre is its own nearest neighbour, at the origin after centring.
            assert_eq!(nb[0], [0.0; 3]);
            // Nearest first, and no cloud point outside the patch is closer than its
            // farthest member (brute force).
            let d2 = |q: &[f32; 3]| q.iter().map(|v| v * v).sum::<f32>();
            let far = d2(&nb[31]);
            assert!(nb.windows(2).all(|w| d2(&w[0]) <= d2(&w[1])));
            let c = p.centres[g];
            let closer = pts
                .iter()
                .filter(|q| d2(&[q[0] - c[0], q[1] - c[1], q[2] - c[2]]) < far)
                .count();
            assert!(
                closer <= 31,
                "patch {g}: {closer} points closer than its farthest"
            );
        }
        // Centres spread out: the smallest gap between centres is far above the mean
        // neighbour spacing.
        let mut min_gap = f32::INFINITY;
        for i in 0..64 {
            for j in 0..i {
                let (a, b) = (p.centres[i], p.centres[j]);
                let d =
                    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt();
                min_gap = min_gap.min(d);
            }
        }
        assert!(min_gap > 0.01, "centres closer than 1 cm: {min_gap}");
    }

    #[test]
    fn too_few_points_is_an_error() {
        let pts = vec![[0.0; 3]; 10];
        assert!(matches!(
            patchify(&pts, 64, 32),
            Err(GeomError::TooFewPoints {
                needed: 64,
                got: 10,
                ..
            })
        ));
        assert!(patchify(&pts, 0, 4).is_err());
    }
}
