//! The starts of a single-view target: its viewing axis, the source's visible parts and the
//! view hypotheses matching them (see [`super`]'s module docs, "Starts").

use nalgebra::{Matrix3, Rotation3, Vector3};
use rayon::prelude::*;
use tracing::debug;

use std::sync::Arc;

use super::{
    Alignment, IcpParams, Indexed, PairSet, Placement, Problem, SPACING_PROBE, Start,
    VISIBILITY_CELL, VISIBILITY_POINTS, subsample, vec3,
};
use crate::geom::kdtree::KdTree;
use crate::geom::spacing::mean_spacing;
use crate::geom::umeyama::Similarity;
use crate::geom::viewpoint::fibonacci_sphere;

impl Alignment {
    /// The view hypotheses (see the module docs), best [`IcpParams::view_keep`] by their
    /// objective on the probe clouds.
    pub(super) fn view_starts(&self, view: &TargetView, params: &IcpParams) -> Vec<Start> {
        let target = &self.fine.main.target.points;
        let v = view.axis;
        let Some(tm) = Moments::of(target.iter().map(vec3)) else {
            return Vec::new();
        };
        let source = subsample(&self.fine.main.source.points, VISIBILITY_POINTS);
        let cell = VISIBILITY_CELL
            * if source.len() == self.fine.main.source.points.len() {
                mean_spacing(
                    &subsample(&source, SPACING_PROBE),
                    &self.fine.main.source.tree,
                )
            } else {
                mean_spacing(&subsample(&source, SPACING_PROBE), &KdTree::new(&source))
            };
        let dirs = fibonacci_sphere(VIEW_DIRECTIONS);
        let views: Vec<(Vector3<f64>, Moments)> = dirs
            .par_iter()
            .filter_map(|d| {
                let u = Vector3::new(f64::from(d[0]), f64::from(d[1]), f64::from(d[2]));
                let grid = DepthGrid::new(&source, &u, cell);
                let m = Moments::of(
                    source
                        .iter()
                        .zip(&grid.depth)
                        .zip(&grid.cell)
                        .filter(|((_, z), c)| **z >= grid.front[**c] - cell)
                        .map(|((p, _), _)| vec3(p)),
                )?;
                Some((u, m))
            })
            .collect();
        let mut hypotheses = Vec::new();
        for (j, (u, m)) in views.iter().enumerate() {
            let k = if params.with_scale && m.rms_radius() > 0.0 {
                tm.rms_radius() / m.rms_radius()
            } else {
                1.0
            };
            let (a_v, round_v) = m.major_axis_across(u);
            for (s, sign) in [1.0, -1.0].into_iter().enumerate() {
                let vs = v * sign;
                let (a_t, round_t) = tm.major_axis_across(&vs);
                let frame = |a: &Vector3<f64>, w: &Vector3<f64>| {
                    Matrix3::from_columns(&[*a, w.cross(a), *w])
                };
                let from = frame(&a_v, u);
                // A round silhouette leaves the roll to quarter turns, else to half turns.
                let rolls: &[f64] = if round_v || round_t {
                    &[0.0, 0.5, 1.0, 1.5]
                } else {
                    &[0.0, 1.0]
                };
                for (l, roll) in rolls.iter().enumerate() {
                    let turn = Rotation3::from_axis_angle(
                        &nalgebra::Unit::new_unchecked(vs),
                        roll * std::f64::consts::PI,
                    );
                    let to = turn * frame(&a_t, &vs);
                    let r = to * from.transpose();
                    // The visible part's centroid onto the target's (the origin).
                    let t = -(k * (r * m.centroid));
                    hypotheses.push(Start {
                        transform: Similarity::from_parts(k, &r, &t),
                        index: 8 * j + 4 * s + l,
                        placement: Placement::View,
                    });
                }
            }
        }
        // Keep the best few by their objective as placed, on fewer queries still, against a
        // strided subset of the source: most hypotheses are far off, and a query far from a
        // kd-tree's points visits most of its leaves (with all 2048 source points, scoring
        // took a third of the alignment).
        let main = &self.fine.main;
        let probe = Problem {
            main: Arc::new(PairSet {
                source: Indexed::new(subsample(&main.source.points, SCORE_SOURCE_POINTS), None),
                target: Indexed::new(subsample(&main.target.points, SCORE_QUERIES), None),
                weight: main.weight,
            }),
            queries: self.coarse.queries.min(SCORE_QUERIES),
            visible: None,
            ..self.coarse.clone()
        };
        let scores: Vec<f64> = hypotheses
            .par_iter()
            .map(|h| probe.evaluate(&h.transform).objective)
            .collect();
        let mut order: Vec<usize> = (0..hypotheses.len()).collect();
        order.sort_by(|&a, &b| scores[a].total_cmp(&scores[b]).then(a.cmp(&b)));
        order.truncate(params.view_keep);
        order.sort_unstable();
        debug!(
            view = ?[v.x, v.y, v.z],
            hypotheses = hypotheses.len(),
            kept = order.len(),
            "ICP view starts"
        );
        order.iter().map(|&i| hypotheses[i]).collect()
    }
}

/// The target's viewing axis and how much of it a camera along that axis would not see.
pub(super) fn target_view(target: &Indexed) -> TargetView {
    let points = &target.points;
    let cell = VISIBILITY_CELL * mean_spacing(&subsample(points, SPACING_PROBE), &target.tree);
    // The axis search on a strided subset (cells grown to hold as many points each).
    let subset = subsample(points, VIEW_SEARCH_POINTS);
    let sub_cell = cell * (points.len() as f64 / subset.len().max(1) as f64).sqrt();
    let axis = view_direction(&subset, sub_cell);
    let grid = DepthGrid::new(points, &axis, cell);
    let hidden = grid
        .depth
        .iter()
        .zip(&grid.cell)
        .filter(|(z, c)| **z < grid.front[**c] - cell)
        .count();
    let view = TargetView {
        axis,
        hidden_share: hidden as f64 / points.len().max(1) as f64,
    };
    debug!(axis = ?[axis.x, axis.y, axis.z], hidden_share = view.hidden_share, "ICP target view");
    view
}

/// Count, centroid and covariance of a set of points.
struct Moments {
    centroid: Vector3<f64>,
    cov: Matrix3<f64>,
}

impl Moments {
    /// `None` for fewer than 4 points.
    fn of(points: impl Iterator<Item = Vector3<f64>>) -> Option<Self> {
        let (mut n, mut sum, mut outer) = (0usize, Vector3::zeros(), Matrix3::zeros());
        for v in points {
            n += 1;
            sum += v;
            outer += v * v.transpose();
        }
        if n < 4 {
            return None;
        }
        let c = sum / n as f64;
        Some(Self {
            centroid: c,
            cov: outer / n as f64 - c * c.transpose(),
        })
    }

    fn rms_radius(&self) -> f64 {
        self.cov.trace().max(0.0).sqrt()
    }

    /// The major axis of the spread across `w` (unit, ⟂ `w`), and whether that spread is
    /// nearly round (minor/major variance above [`ROUND_SILHOUETTE`]).
    fn major_axis_across(&self, w: &Vector3<f64>) -> (Vector3<f64>, bool) {
        let a = if w.x.abs() < 0.9 {
            Vector3::x()
        } else {
            Vector3::y()
        };
        let a = (a - w * w.dot(&a)).normalize();
        let b = w.cross(&a);
        let (xx, xy, yy) = (
            a.dot(&(self.cov * a)),
            a.dot(&(self.cov * b)),
            b.dot(&(self.cov * b)),
        );
        // 2×2 symmetric eigen-problem in closed form.
        let half = 0.5 * (xx - yy);
        let root = (half * half + xy * xy).sqrt();
        let (major, minor) = (0.5 * (xx + yy) + root, 0.5 * (xx + yy) - root);
        let angle = 0.5 * (2.0 * xy).atan2(xx - yy);
        let axis = a * angle.cos() + b * angle.sin();
        (axis, major <= 0.0 || minor >= ROUND_SILHOUETTE * major)
    }
}

/// The viewing axis of a target (up to sign) and the share of its points hidden behind
/// others along it.
#[derive(Clone, Copy)]
pub(super) struct TargetView {
    pub(super) axis: Vector3<f64>,
    pub(super) hidden_share: f64,
}

/// A target with fewer of its points hidden along its best axis counts as a single view
/// (measured: 0–39 % for 50 scanner views of the test meshes, the most for a mug seen into
/// its opening; 53–71 % for complete clouds and two-thirds cuts).
pub(super) const SINGLE_VIEW_HIDDEN: f64 = 0.45;

/// Minor/major variance ratio above which a silhouette counts as round.
const ROUND_SILHOUETTE: f64 = 0.6;

/// Target queries that score each view hypothesis as placed.
const SCORE_QUERIES: usize = 48;

/// Source points (strided) the view hypotheses are scored against.
const SCORE_SOURCE_POINTS: usize = 512;

/// Directions in the source frame a view hypothesis is made for (spread by the
/// Fibonacci spiral: neighbours about 30° apart).
const VIEW_DIRECTIONS: usize = 42;

/// An orthographic depth buffer of points along a direction: square cells across it, the
/// frontmost depth per cell.
///
/// Hand-written rather than [`super::hpr`]: it runs for dozens of directions per
/// alignment, and a coarse depth buffer answers "which points face this way" in O(n)
/// without a convex hull.
pub(super) struct DepthGrid {
    /// Depth of each point along the direction (larger: nearer the camera).
    pub(super) depth: Vec<f64>,
    /// Cell of each point.
    pub(super) cell: Vec<usize>,
    /// Frontmost depth per cell.
    pub(super) front: Vec<f64>,
}

impl DepthGrid {
    pub(super) fn new(points: &[[f32; 3]], u: &Vector3<f64>, cell: f64) -> Self {
        /// Cells per side at most (a cloud a few hundred spacings across).
        const MAX_CELLS: usize = 256;
        let a = if u.x.abs() < 0.9 {
            Vector3::x()
        } else {
            Vector3::y()
        };
        let a = (a - u * u.dot(&a)).normalize();
        let b = u.cross(&a);
        let proj: Vec<[f64; 3]> = points
            .iter()
            .map(|p| {
                let v = vec3(p);
                [v.dot(&a), v.dot(&b), v.dot(u)]
            })
            .collect();
        let (mut lo, mut hi) = ([f64::INFINITY; 2], [f64::NEG_INFINITY; 2]);
        for q in &proj {
            for k in 0..2 {
                lo[k] = lo[k].min(q[k]);
                hi[k] = hi[k].max(q[k]);
            }
        }
        let cells = |k: usize| {
            let n = (hi[k] - lo[k]) / cell;
            if n.is_finite() && n >= 0.0 {
                (n as usize + 1).min(MAX_CELLS)
            } else {
                1
            }
        };
        let (nx, ny) = (cells(0), cells(1));
        let index = |q: &[f64; 3]| {
            let ix = (((q[0] - lo[0]) / cell) as usize).min(nx - 1);
            let iy = (((q[1] - lo[1]) / cell) as usize).min(ny - 1);
            iy * nx + ix
        };
        let cell_of: Vec<usize> = proj.iter().map(index).collect();
        let mut front = vec![f64::NEG_INFINITY; nx * ny];
        for (q, &c) in proj.iter().zip(&cell_of) {
            front[c] = front[c].max(q[2]);
        }
        Self {
            depth: proj.iter().map(|q| q[2]).collect(),
            cell: cell_of,
            front,
        }
    }

    /// Mean depth of the points behind their cell's front: 0 for a surface that is a
    /// height field along the direction (every point seen).
    fn mean_hidden_depth(&self) -> f64 {
        self.depth
            .iter()
            .zip(&self.cell)
            .map(|(z, &c)| self.front[c] - z)
            .sum::<f64>()
            / self.depth.len().max(1) as f64
    }
}

/// The viewing axis of a single-view scan (up to sign): the direction along which the
/// points are most nearly a height field (least depth hidden behind the front of a depth
/// buffer), over a hemisphere of directions, then refined once around the best. Each
/// direction's score also counts a tenth of the depth spread, so that among the directions
/// a flat patch is a height field for, the one it is flattest along wins.
fn view_direction(points: &[[f32; 3]], cell: f64) -> Vector3<f64> {
    let score = |u: &Vector3<f64>| {
        let grid = DepthGrid::new(points, u, cell);
        let n = grid.depth.len().max(1) as f64;
        let mean = grid.depth.iter().sum::<f64>() / n;
        let var = grid.depth.iter().map(|z| (z - mean).powi(2)).sum::<f64>() / n;
        grid.mean_hidden_depth() + 0.1 * var.sqrt()
    };
    let candidates: Vec<Vector3<f64>> = fibonacci_sphere(2 * VIEW_SEARCH)
        .iter()
        .filter(|d| d[2] >= 0.0)
        .map(|d| Vector3::new(f64::from(d[0]), f64::from(d[1]), f64::from(d[2])))
        .collect();
    let best = |cands: &[Vector3<f64>]| -> Vector3<f64> {
        let scores: Vec<f64> = cands.par_iter().map(score).collect();
        let i = (0..cands.len())
            .min_by(|&a, &b| scores[a].total_cmp(&scores[b]).then(a.cmp(&b)))
            .unwrap_or(0);
        cands.get(i).copied().unwrap_or_else(Vector3::z)
    };
    let coarse = best(&candidates);
    // Six neighbours at a third of the search spacing.
    let step = 0.35 * (4.0 * std::f64::consts::PI / (2 * VIEW_SEARCH) as f64).sqrt();
    let a = if coarse.x.abs() < 0.9 {
        Vector3::x()
    } else {
        Vector3::y()
    };
    let a = (a - coarse * coarse.dot(&a)).normalize();
    let b = coarse.cross(&a);
    let mut local = vec![coarse];
    for k in 0..6u8 {
        let phi = f64::from(k) * std::f64::consts::FRAC_PI_3;
        local.push((coarse + step * (a * phi.cos() + b * phi.sin())).normalize());
    }
    best(&local)
}

/// Target points the viewing-axis search runs on at most.
const VIEW_SEARCH_POINTS: usize = 512;

/// Directions (over a hemisphere) searched for a scan's viewing axis.
const VIEW_SEARCH: usize = 64;
