//! The one kd-tree wrapper of the crate (kiddo's immutable tree, f32, 3D): nearest
//! neighbour, KNN and radius queries, single and batched (rayon).

use std::num::NonZero;

use kiddo::SquaredEuclidean;
use kiddo::immutable::float::kdtree::ImmutableKdTree;
use rayon::prelude::*;

/// Bucket size (points per leaf). Nearest-neighbour queries scan whole leaves, and they
/// are most of what ICP and the metrics cost (kiddo's leaf scan was 70 % of a 30-iteration
/// ICP at 2048 points with 32): 16 makes them 2× faster at 2048 points and about 10 % at
/// 100k, for builds about 25 % slower and KNN-16 queries about 8 % slower.
type Tree = ImmutableKdTree<f32, u32, 3, 16>;

/// A static kd-tree over a set of points; indices returned refer to that set.
pub struct KdTree {
    tree: Tree,
    len: usize,
}

/// A neighbour: its index in the indexed set and its squared distance.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Neighbour {
    /// Index of the point in the set the tree was built on.
    pub index: usize,
    /// Squared Euclidean distance to the query.
    pub dist2: f32,
}

impl KdTree {
    /// Builds a tree over `points` (which may be empty: queries then return nothing).
    #[must_use]
    pub fn new(points: &[[f32; 3]]) -> Self {
        Self {
            tree: Tree::new_from_slice(points),
            len: points.len(),
        }
    }

    /// Number of indexed points.
    #[must_use]
    pub fn len(&self) -> usize {
        self.len
    }

    /// Whether no point is indexed.
    #[must_use]
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// The nearest indexed point, `None` on an empty tree.
    #[must_use]
    pub fn nearest(&self, q: &[f32; 3]) -> Option<Neighbour> {
        if self.len == 0 {
            return None;
        }
        let n = self.tree.nearest_one::<SquaredEuclidean>(q);
        Some(Neighbour {
            index: n.item as usize,
            dist2: n.distance,
        })
    }

    /// The `k` nearest indexed points, nearest first (fewer if the tree is smaller).
    #[must_use]
    pub fn knn(&self, q: &[f32; 3], k: usize) -> Vec<Neighbour> {
        let Some(k) = NonZero::new(k.min(self.len)) else {
            return Vec::new();
        };
        // kiddo's bounded, sorted path (a sorted vector or a heap of `k`). Its unsorted path
        // collects *every* point within the radius — with an infinite radius, the whole
        // tree (kiddo 5.3.1, which rerun's dependency tree forces) — which made each query
        // O(N). Re-sorted here so equal distances come in index order.
        let mut out: Vec<Neighbour> = self
            .tree
            .nearest_n::<SquaredEuclidean>(q, k)
            .into_iter()
            .map(|n| Neighbour {
                index: n.item as usize,
                dist2: n.distance,
            })
            .collect();
        out.sort_unstable_by(|a, b| a.dist2.total_cmp(&b.dist2).then(a.index.cmp(&b.index)));
        out
    }

    /// All indexed points within `radius` (not squared) of `q`, nearest first.
    #[must_use]
    pub fn within(&self, q: &[f32; 3], radius: f32) -> Vec<Neighbour> {
        if self.len == 0 {
            return Vec::new();
        }
        self.tree
            .within::<SquaredEuclidean>(q, radius * radius)
            .into_iter()
            .map(|n| Neighbour {
                index: n.item as usize,
                dist2: n.distance,
            })
            .collect()
    }

    /// Nearest neighbour of every query, in parallel; `None` only on an empty tree.
    #[must_use]
    pub fn nearest_all(&self, queries: &[[f32; 3]]) -> Option<Vec<Neighbour>> {
        if self.len == 0 {
            return None;
        }
        Some(
            queries
                .par_iter()
                .map(|q| {
                    let n = self.tree.nearest_one::<SquaredEuclidean>(q);
                    Neighbour {
                        index: n.item as usize,
                        dist2: n.distance,
                    }
                })
                .collect(),
        )
    }

    /// `k` nearest neighbours of every query, in parallel.
    #[must_use]
    pub fn knn_all(&self, queries: &[[f32; 3]], k: usize) -> Vec<Vec<Neighbour>> {
        queries.par_iter().map(|q| self.knn(q, k)).collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn matches_brute_force() {
        let pts: Vec<[f32; 3]> = (0..500)
            .map(|i| {
                let t = i as f32 * 0.37;
                [t.sin(), (t * 1.3).cos(), (t * 0.7).sin() * 0.5]
            })
            .collect();
        let tree = KdTree::new(&pts);
        let q = [0.1, 0.2, -0.1];
        let d2 = |p: &[f32; 3]| (0..3).map(|k| (p[k] - q[k]).powi(2)).sum::<f32>();
        let mut brute: Vec<(usize, f32)> =
            pts.iter().enumerate().map(|(i, p)| (i, d2(p))).collect();
        brute.sort_by(|a, b| a.1.total_cmp(&b.1));
        let knn = tree.knn(&q, 8);
        for (n, b) in knn.iter().zip(&brute) {
            assert!((n.dist2 - b.1).abs() < 1e-6);
        }
        assert_eq!(tree.nearest(&q).unwrap().index, brute[0].0);
        let r = brute[20].1.sqrt() + 1e-5;
        assert_eq!(tree.within(&q, r).len(), 21);
        assert!(KdTree::new(&[]).nearest(&q).is_none());
    }
}
