//! The inside of a shape given only as points: a voxel flood fill of the splatted cloud.
//!
//! Each point is a ball of radius `r_i`: 4 × the cloud's median spacing (so the balls of a
//! random, Poisson-like surface sample overlap into a band without holes: at 2.5 × a
//! 4000-point sphere still leaks), or 1.5 × the distance to its 8th neighbour where the
//! sampling is sparser; the band is rasterised on a grid of pitch `r / 2`,
//! and a flood fill from the grid's border through the cells outside the band marks what
//! the outside can reach. Cells it cannot reach are enclosed: inside. A cavity open to the
//! outside (a mug's) is reached, so it is outside, which a normal-sign test from the
//! nearest point gets wrong on the cavity's wall. Near the surface (within 1.5 r of a
//! point) the nearest point's normal decides, oriented towards the enclosed side of the
//! band; a wall too thin to enclose any cell (the 4 mm wall of a cup sampled at 2048
//! points) has no enclosed side and counts as a shell: nothing is inside it, which errs by
//! at most half the wall's thickness.
//!
//! Written here: the inside test of an oriented-normal-free cloud with open cavities is
//! what no crate at hand provides (parry's queries need a closed mesh).

use std::collections::VecDeque;

use glam::Vec3;

use crate::geom::kdtree::KdTree;

/// Largest cells along one axis (the pitch grows for large objects).
const MAX_CELLS: usize = 160;

/// A cell's state.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Cell {
    /// Within `r` of a point.
    Band,
    /// Reached from the grid's border.
    Outside,
    /// Not reached: enclosed by the band.
    Inside,
}

/// The voxelised solid of a cloud, and each point's normal towards its outside (`None`
/// for a point of a thin shell).
#[derive(Debug, Clone)]
pub struct CloudSolid {
    origin: Vec3,
    pitch: f32,
    dims: [usize; 3],
    cells: Vec<Cell>,
    /// The splat radius of each point, metres.
    pub radii: Vec<f32>,
    /// Per point: the unit normal pointing out of the solid, or `None` on a thin shell.
    pub outward: Vec<Option<[f32; 3]>>,
}

impl CloudSolid {
    /// From `points` (indexed by `tree`) with their (unoriented or roughly oriented) unit
    /// `normals`.
    #[must_use]
    pub fn new(points: &[[f32; 3]], normals: &[[f32; 3]], tree: &KdTree) -> Self {
        // One 9-NN query per point gives both the spacing (the nearest other point, as
        // `geom::spacing::median_spacing`) and the sparse-sampling radius (the 8th).
        let (mut nearest, far): (Vec<f32>, Vec<f32>) = points
            .iter()
            .map(|p| {
                let nb = tree.knn(p, 9);
                let d = |k: usize| nb.get(k).map_or(0.0, |n| n.dist2.sqrt());
                (d(1), d(nb.len().saturating_sub(1)))
            })
            .unzip();
        let mid = nearest.len() / 2;
        let spacing = if nearest.len() < 2 {
            0.0
        } else {
            *nearest.select_nth_unstable_by(mid, f32::total_cmp).1
        };
        let radius = 4.0 * spacing.max(1e-5);
        let radii: Vec<f32> = far.iter().map(|&f| radius.max(1.5 * f)).collect();
        let widest = radii.iter().copied().fold(radius, f32::max);
        let (mut lo, mut hi) = (Vec3::splat(f32::INFINITY), Vec3::splat(f32::NEG_INFINITY));
        for &p in points {
            lo = lo.min(Vec3::from(p));
            hi = hi.max(Vec3::from(p));
        }
        // Two cells of margin past the band, so the border is outside.
        let margin = Vec3::splat(widest + radius);
        let (lo, hi) = (lo - margin, hi + margin);
        let extent = (hi - lo).max_element();
        let pitch = (0.5 * radius).max(extent / MAX_CELLS as f32);
        let n = ((hi - lo) / pitch).ceil();
        let dims = [n.x as usize + 1, n.y as usize + 1, n.z as usize + 1];
        let mut solid = Self {
            origin: lo,
            pitch,
            dims,
            cells: vec![Cell::Inside; dims[0] * dims[1] * dims[2]],
            radii,
            outward: Vec::new(),
        };
        solid.splat(points);
        solid.flood();
        solid.outward = points
            .iter()
            .zip(normals)
            .zip(&solid.radii)
            .map(|((&p, &n), &r)| solid.orient(p, n, r))
            .collect();
        solid
    }

    fn index(&self, c: [usize; 3]) -> usize {
        (c[2] * self.dims[1] + c[1]) * self.dims[0] + c[0]
    }

    /// The cell holding `p`, when on the grid.
    fn cell_of(&self, p: Vec3) -> Option<[usize; 3]> {
        let f = (p - self.origin) / self.pitch;
        if f.min_element() < 0.0 {
            return None;
        }
        let c = [f.x as usize, f.y as usize, f.z as usize];
        (c[0] < self.dims[0] && c[1] < self.dims[1] && c[2] < self.dims[2]).then_some(c)
    }

    fn centre(&self, c: [usize; 3]) -> Vec3 {
        self.origin + (Vec3::new(c[0] as f32, c[1] as f32, c[2] as f32) + 0.5) * self.pitch
    }

    /// Marks the cells whose centre lies within the radius of a point.
    fn splat(&mut self, points: &[[f32; 3]]) {
        for (k, &p) in points.iter().enumerate() {
            let reach = (self.radii[k] / self.pitch).ceil() as isize;
            let r2 = self.radii[k] * self.radii[k];
            let p = Vec3::from(p);
            let Some(c) = self.cell_of(p) else { continue };
            for dz in -reach..=reach {
                for dy in -reach..=reach {
                    for dx in -reach..=reach {
                        let q = [c[0] as isize + dx, c[1] as isize + dy, c[2] as isize + dz];
                        if q.iter()
                            .zip(&self.dims)
                            .any(|(&v, &d)| v < 0 || v as usize >= d)
                        {
                            continue;
                        }
                        let q = q.map(|v| v as usize);
                        if self.centre(q).distance_squared(p) <= r2 {
                            let i = self.index(q);
                            self.cells[i] = Cell::Band;
                        }
                    }
                }
            }
        }
    }

    /// Marks what the grid's border reaches through cells off the band.
    fn flood(&mut self) {
        let [nx, ny, nz] = self.dims;
        let mut queue = VecDeque::new();
        for z in 0..nz {
            for y in 0..ny {
                for x in 0..nx {
                    let border =
                        x == 0 || y == 0 || z == 0 || x == nx - 1 || y == ny - 1 || z == nz - 1;
                    let i = self.index([x, y, z]);
                    if border && self.cells[i] == Cell::Inside {
                        self.cells[i] = Cell::Outside;
                        queue.push_back([x, y, z]);
                    }
                }
            }
        }
        while let Some(c) = queue.pop_front() {
            for (axis, step) in [(0, -1), (0, 1), (1, -1), (1, 1), (2, -1), (2, 1)] {
                let v = c[axis] as isize + step;
                if v < 0 || v as usize >= self.dims[axis] {
                    continue;
                }
                let mut q = c;
                q[axis] = v as usize;
                let i = self.index(q);
                if self.cells[i] == Cell::Inside {
                    self.cells[i] = Cell::Outside;
                    queue.push_back(q);
                }
            }
        }
    }

    /// Whether the cell at `p` is enclosed.
    fn enclosed(&self, p: Vec3) -> bool {
        self.cell_of(p)
            .is_some_and(|c| self.cells[self.index(c)] == Cell::Inside)
    }

    /// `n` turned to point away from the enclosed side at `p`, or `None` where neither
    /// side is enclosed (a thin shell).
    fn orient(&self, p: [f32; 3], n: [f32; 3], radius: f32) -> Option<[f32; 3]> {
        let (p, n) = (Vec3::from(p), Vec3::from(n).normalize_or_zero());
        if n == Vec3::ZERO {
            return None;
        }
        // Just past the band on each side.
        let step = radius + self.pitch;
        match (self.enclosed(p - step * n), self.enclosed(p + step * n)) {
            (true, false) => Some(n.to_array()),
            (false, true) => Some((-n).to_array()),
            _ => None,
        }
    }

    /// Whether `q` is inside, given its nearest point (index and distance).
    #[must_use]
    pub fn contains(&self, q: [f32; 3], points: &[[f32; 3]], nearest: (usize, f32)) -> bool {
        let (i, d) = nearest;
        if d <= 1.5 * self.radii[i] {
            return self.outward[i]
                .is_some_and(|n| (Vec3::from(q) - Vec3::from(points[i])).dot(Vec3::from(n)) < 0.0);
        }
        self.enclosed(Vec3::from(q))
    }
}

/// The solid's inside test for a cloud and its kd-tree (as `ObjectShape` queries it).
#[cfg(test)]
fn inside(solid: &CloudSolid, tree: &KdTree, points: &[[f32; 3]], q: [f32; 3]) -> bool {
    tree.nearest(&q)
        .is_some_and(|nb| solid.contains(q, points, (nb.index, nb.dist2.sqrt())))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sphere(n: usize, r: f32, c: Vec3) -> (Vec<[f32; 3]>, Vec<[f32; 3]>) {
        let golden = std::f32::consts::PI * (3.0 - 5.0_f32.sqrt());
        (0..n)
            .map(|i| {
                let y = 1.0 - 2.0 * (i as f32 + 0.5) / n as f32;
                let s = (1.0 - y * y).sqrt();
                let t = golden * i as f32;
                let d = Vec3::new(s * t.cos(), y, s * t.sin());
                ((c + r * d).to_array(), d.to_array())
            })
            .unzip()
    }

    #[test]
    fn a_closed_sphere_is_solid_whatever_its_normals_say() {
        let (p, n) = sphere(2048, 0.05, Vec3::ZERO);
        // Half the normals flipped: the flood fill orients them back.
        let flipped: Vec<[f32; 3]> = n
            .iter()
            .enumerate()
            .map(|(i, &v)| {
                if i % 2 == 0 {
                    v
                } else {
                    (-Vec3::from(v)).to_array()
                }
            })
            .collect();
        let tree = KdTree::new(&p);
        let s = CloudSolid::new(&p, &flipped, &tree);
        assert!(inside(&s, &tree, &p, [0.0, 0.0, 0.0]));
        assert!(
            inside(&s, &tree, &p, [0.0, 0.047, 0.0]),
            "just inside the surface"
        );
        assert!(!inside(&s, &tree, &p, [0.0, 0.053, 0.0]), "just outside");
        assert!(!inside(&s, &tree, &p, [0.2, 0.0, 0.0]));
        let oriented = s
            .outward
            .iter()
            .zip(&n)
            .filter(|(o, v)| o.is_some_and(|o| Vec3::from(o).dot(Vec3::from(**v)) > 0.9));
        assert_eq!(oriented.count(), p.len(), "every normal points out");
    }

    #[test]
    fn an_open_cup_has_an_outside_cavity() {
        // A thin-walled cylinder, open at the top, closed at the bottom: 5 cm radius.
        let mut p = Vec::new();
        let mut n = Vec::new();
        for k in 0..40 {
            let y = 0.1 * k as f32 / 39.0;
            for j in 0..48 {
                let a = std::f32::consts::TAU * j as f32 / 48.0;
                p.push([0.05 * a.cos(), y, 0.05 * a.sin()]);
                n.push([a.cos(), 0.0, a.sin()]);
            }
        }
        for k in 0..12 {
            let rr = 0.05 * k as f32 / 12.0;
            for j in 0..=(4 * k) {
                let a = std::f32::consts::TAU * j as f32 / (4 * k + 1) as f32;
                p.push([rr * a.cos(), 0.0, rr * a.sin()]);
                n.push([0.0, -1.0, 0.0]);
            }
        }
        let tree = KdTree::new(&p);
        let s = CloudSolid::new(&p, &n, &tree);
        // The cavity (a finger in the cup) is outside; so is everything off the wall.
        assert!(!inside(&s, &tree, &p, [0.0, 0.05, 0.0]));
        assert!(!inside(&s, &tree, &p, [0.0, 0.02, 0.0]));
        assert!(!inside(&s, &tree, &p, [0.08, 0.05, 0.0]));
    }
}
#[cfg(test)]
fn tests_sphere(n: usize) -> (Vec<[f32; 3]>, Vec<[f32; 3]>) {
    use rand::{RngExt, SeedableRng};
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(2);
    (0..n)
        .map(|_| {
            let d = Vec3::new(
                rng.random_range(-1.0..1.0f32),
                rng.random_range(-1.0..1.0f32),
                rng.random_range(-1.0..1.0f32),
            )
            .normalize();
            ((0.1 * d).to_array(), d.to_array())
        })
        .unzip()
}

#[cfg(test)]
mod sparse_tests {
    use super::*;

    #[test]
    fn an_unevenly_sampled_sphere_does_not_leak() {
        // Directions from a cube, normalised: 5 times sparser at the faces' centres.
        let (pts, n) = super::tests_sphere(4000);
        let tree = KdTree::new(&pts);
        let s = CloudSolid::new(&pts, &n, &tree);
        assert!(inside(&s, &tree, &pts, [0.0, 0.0, 0.0]));
        assert!(inside(&s, &tree, &pts, [0.0, 0.0, 0.05]));
        assert!(!inside(&s, &tree, &pts, [0.0, 0.0, 0.15]));
    }
}
