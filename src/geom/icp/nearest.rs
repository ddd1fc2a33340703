//! Nearest neighbours with a known upper bound: ICP's warm queries.
//!
//! From one ICP iteration to the next a query point moves a little, so its previous
//! correspondence, at its new distance `d`, bounds the new one: the nearest point lies in
//! the ball of radius `d`. A uniform grid over the searched cloud answers that exactly by
//! scanning the cells of the ball's bounding box, a handful of short contiguous rows. This
//! is written here because no kd-tree crate takes such a bound (kiddo's `nearest_one`
//! starts every query at infinity, and its leaf scans were 70 % of a 30-iteration ICP at
//! 2048 points); a query whose box would span many cells goes back to the kd-tree.

use super::super::kdtree::KdTree;
use super::super::spacing::mean_spacing;
use super::subsample;
use crate::cloud::Bounds;

/// Cells at most per point of the cloud: a dense grid over a surface is mostly empty.
const CELLS_PER_POINT: f64 = 8.0;

/// The cell edge in mean nearest-neighbour spacings (before the cap above).
const CELL_SPACINGS: f64 = 2.0;

/// Cells a bounded query may scan before it falls back to the kd-tree.
const MAX_CELLS: usize = 64;

/// Points a bounded query may scan before it falls back to the kd-tree: a dense cluster
/// (many points in a few cells) is the kd-tree's case, not the grid's.
const MAX_POINTS: usize = 512;

/// Points probed for the spacing estimate.
const SPACING_PROBE: usize = 256;

/// A uniform grid over a fixed cloud, its points sorted by cell (x fastest), so that a row
/// of cells along x is one contiguous slice.
pub(super) struct Grid {
    origin: [f32; 3],
    cell: f32,
    inv_cell: f32,
    dims: [usize; 3],
    /// `start[c]..start[c + 1]`: the sorted points of cell `c`.
    start: Vec<u32>,
    points: Vec<[f32; 3]>,
    index: Vec<u32>,
}

impl Grid {
    /// The grid over `points` (indexed by `tree`, used for the spacing estimate); `None`
    /// for an empty cloud or one whose extent is not finite.
    pub(super) fn new(points: &[[f32; 3]], tree: &KdTree) -> Option<Self> {
        let Bounds { min: lo, max: hi } = Bounds::of(points)?;
        let extent: [f64; 3] = std::array::from_fn(|k| f64::from(hi[k] - lo[k]));
        if extent.iter().any(|e| !e.is_finite()) {
            return None;
        }
        let spacing = mean_spacing(&subsample(points, SPACING_PROBE), tree);
        let spacing = if spacing.is_finite() { spacing } else { 0.0 };
        let largest = extent.iter().copied().fold(0.0, f64::max);
        let mut cell = (CELL_SPACINGS * spacing).max(largest * 1e-6).max(1e-12);
        let cells = |c: f64| -> f64 { extent.iter().map(|e| (e / c).floor() + 1.0).product() };
        let cap = CELLS_PER_POINT * points.len() as f64;
        if cells(cell) > cap {
            cell *= (cells(cell) / cap).cbrt();
            while cells(cell) > cap {
                cell *= 1.05;
            }
        }
        let inv_cell = (1.0 / cell) as f32;
        let dims: [usize; 3] =
            std::array::from_fn(|k| (f64::from(hi[k] - lo[k]) / cell).floor() as usize + 1);
        let mut grid = Self {
            origin: lo,
            cell: cell as f32,
            inv_cell,
            dims,
            start: vec![0; dims[0] * dims[1] * dims[2] + 1],
            points: Vec::with_capacity(points.len()),
            index: Vec::with_capacity(points.len()),
        };
        // Counting sort by cell.
        let of: Vec<usize> = points.iter().map(|p| grid.cell_of(p)).collect();
        for &c in &of {
            grid.start[c + 1] += 1;
        }
        for c in 0..grid.start.len() - 1 {
            grid.start[c + 1] += grid.start[c];
        }
        let mut next = grid.start.clone();
        let mut order = vec![0u32; points.len()];
        for (i, &c) in of.iter().enumerate() {
            order[next[c] as usize] = i as u32;
            next[c] += 1;
        }
        grid.points = order.iter().map(|&i| points[i as usize]).collect();
        grid.index = order;
        Some(grid)
    }

    /// The cell coordinate of `v` along axis `k`, clamped into the grid. (A cast truncates
    /// as `floor` does for positive values; `floorf` is a library call on baseline x86-64.)
    #[inline]
    fn coord(&self, v: f32, k: usize) -> usize {
        let c = (v - self.origin[k]) * self.inv_cell;
        if c > 0.0 {
            (c as usize).min(self.dims[k] - 1)
        } else {
            0
        }
    }

    fn cell_of(&self, p: &[f32; 3]) -> usize {
        let (x, y, z) = (
            self.coord(p[0], 0),
            self.coord(p[1], 1),
            self.coord(p[2], 2),
        );
        (z * self.dims[1] + y) * self.dims[0] + x
    }

    /// The nearest point to `q` (index, squared distance; the smaller index on ties) given
    /// that one lies within `bound2` (squared); `None` when the ball spans more than
    /// [`MAX_CELLS`] cells or [`MAX_POINTS`] points (ask the kd-tree).
    pub(super) fn nearest_within(&self, q: &[f32; 3], bound2: f32) -> Option<(u32, f32)> {
        // A little slack: the bounding point itself, and rounding at the box's faces.
        let r = bound2.sqrt() * (1.0 + 1e-5) + f32::EPSILON;
        let lo = [
            self.coord(q[0] - r, 0),
            self.coord(q[1] - r, 1),
            self.coord(q[2] - r, 2),
        ];
        let hi = [
            self.coord(q[0] + r, 0),
            self.coord(q[1] + r, 1),
            self.coord(q[2] + r, 2),
        ];
        if (hi[0] - lo[0] + 1) * (hi[1] - lo[1] + 1) * (hi[2] - lo[2] + 1) > MAX_CELLS {
            return None;
        }
        let row_range = |y: usize, z: usize| {
            let row = (z * self.dims[1] + y) * self.dims[0];
            self.start[row + lo[0]] as usize..self.start[row + hi[0] + 1] as usize
        };
        let mut points = 0;
        for z in lo[2]..=hi[2] {
            for y in lo[1]..=hi[1] {
                points += row_range(y, z).len();
            }
        }
        if points > MAX_POINTS {
            return None;
        }
        let mut best = (u32::MAX, f32::INFINITY);
        // Squared distance from q to the slab of cells `c` along axis `k` (0 inside).
        let gap = |c: usize, k: usize| -> f32 {
            let lo_edge = self.origin[k] + c as f32 * self.cell;
            let hi_edge = lo_edge + self.cell;
            // Less a little: rounding may put a point a hair outside its cell's slab.
            let d = ((lo_edge - q[k]).max(q[k] - hi_edge) - 1e-5 * self.cell).max(0.0);
            d * d
        };
        let bound = bound2 * (1.0 + 1e-5) + f32::MIN_POSITIVE;
        for z in lo[2]..=hi[2] {
            let gz = gap(z, 2);
            if gz > bound.min(best.1) {
                continue;
            }
            for y in lo[1]..=hi[1] {
                if gz + gap(y, 1) > bound.min(best.1) {
                    continue;
                }
                let rows = row_range(y, z);
                for (p, &i) in self.points[rows.clone()].iter().zip(&self.index[rows]) {
                    let d2 = (p[0] - q[0]).powi(2) + (p[1] - q[1]).powi(2) + (p[2] - q[2]).powi(2);
                    if d2 < best.1 || (d2 == best.1 && i < best.0) {
                        best = (i, d2);
                    }
                }
            }
        }
        (best.0 != u32::MAX).then_some(best)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cloud(n: usize, seed: u32) -> Vec<[f32; 3]> {
        // Points on a wavy sphere, hashed: not a lattice.
        (0..n)
            .map(|i| {
                let h = |k: u32| {
                    let x = (i as u32)
                        .wrapping_mul(2_654_435_761)
                        .wrapping_add(k.wrapping_mul(40_503))
                        .wrapping_add(seed.wrapping_mul(97));
                    f32::from((x >> 8) as u16) / 65_535.0
                };
                let (u, v) = (std::f32::consts::TAU * h(1), (2.0 * h(2) - 1.0).acos());
                let r = 0.05 * (1.0 + 0.2 * (3.0 * u).sin());
                [
                    r * v.sin() * u.cos(),
                    r * v.sin() * u.sin(),
                    1.5 * r * v.cos(),
                ]
            })
            .collect()
    }

    #[test]
    fn bounded_queries_find_what_the_kd_tree_finds() {
        let points = cloud(2048, 1);
        let tree = KdTree::new(&points);
        let grid = Grid::new(&points, &tree).unwrap();
        let mut answered = 0;
        for (k, q) in cloud(4000, 2).iter().enumerate() {
            let q = [q[0] * 1.03, q[1] - 0.002, q[2] + 0.001];
            let exact = tree.nearest(&q).unwrap();
            // Bounds from a nearby point (as a previous correspondence is), and the exact one.
            let p = points[tree.knn(&q, 4)[k % 4].index];
            let bound2 = (0..3).map(|c| (p[c] - q[c]).powi(2)).sum::<f32>();
            for b in [bound2, exact.dist2] {
                if let Some((i, d2)) = grid.nearest_within(&q, b) {
                    answered += 1;
                    assert_eq!(d2, exact.dist2, "query {k}");
                    assert_eq!(points[i as usize], points[exact.index]);
                }
            }
        }
        // Bounded queries stay in the grid.
        assert!(answered > 7600, "{answered}");
    }

    #[test]
    fn a_loose_bound_goes_back_to_the_tree() {
        let points = cloud(2048, 3);
        let tree = KdTree::new(&points);
        let grid = Grid::new(&points, &tree).unwrap();
        assert!(grid.nearest_within(&[0.0, 0.0, 0.0], 1.0).is_none());
        assert!(Grid::new(&[], &KdTree::new(&[])).is_none());
        // A dense cluster (every point within a micrometre) is the kd-tree's.
        let cluster: Vec<[f32; 3]> = (0..2000)
            .map(|i| [1e-9 * i as f32, 0.0, 0.0])
            .chain([[0.1, 0.1, 0.1]])
            .collect();
        let g = Grid::new(&cluster, &KdTree::new(&cluster)).unwrap();
        assert!(g.nearest_within(&[0.0, 0.0, 0.0], 1e-6).is_none());
        // One point: every query in range finds it.
        let one = [[0.1, 0.2, 0.3]];
        let g = Grid::new(&one, &KdTree::new(&one)).unwrap();
        assert_eq!(
            g.nearest_within(&[0.1, 0.2, 0.31], 1e-4).map(|b| b.0),
            Some(0)
        );
    }
}
