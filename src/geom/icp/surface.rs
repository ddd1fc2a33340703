//! The point-to-plane refinement on the source's local surface: osculating jets, the
//! blended residual of a target point, and robust Gauss–Newton steps (see [`super`]'s
//! module docs, "Refinement").

use nalgebra::{Matrix3, Rotation3, SMatrix, SVector, Vector3};
use rayon::prelude::*;
use tracing::debug;

use super::{CHUNK, PARALLEL_MIN, PairSet, Problem, Refinement, correspondences, trim, vec3};
use crate::geom::kdtree::KdTree;
use crate::geom::normals::plane_normal;
use crate::geom::umeyama::Similarity;

/// The source surface around one of its points to second order (an osculating jet,
/// Cazals & Pouget 2005): its height above the point's PCA tangent plane,
/// `h(u, v) = c₀ + c₁u + c₂v + ½(c₃u² + 2c₄uv + c₅v²)`, fitted by least squares to the
/// point's neighbours, in the frame `(e₁, e₂, n)`. The refinement measures a target point's
/// distance to this surface rather than to the tangent plane: the tangent plane of the
/// nearest *sample* misses a curved surface by `κℓ²/2` at the sample spacing ℓ, which
/// biases the scale of a sparse source and makes the objective jump whenever the nearest
/// sample changes.
#[derive(Debug, Clone, Copy)]
pub(super) struct Jet {
    frame: [[f32; 3]; 3],
    coef: [f32; 6],
}

impl Jet {
    /// `(r, m)`: the signed distance `r = k h(u, v) − n'·d` (target units) of the target point
    /// at offset `d` from the transformed sample, along the sample's normal rotated by `rot`
    /// (tangential coordinates `(u, v)` in source units, `k` the scale), and the gradient
    /// `m = ∂r/∂y = n' − h_u e₁' − h_v e₂'` with respect to the transformed sample `y`.
    fn residual(&self, rot: &Matrix3<f64>, k: f64, d: &Vector3<f64>) -> (f64, Vector3<f64>) {
        let axis = |i: usize| rot * vec3(&self.frame[i]);
        let (e1, e2, n) = (axis(0), axis(1), axis(2));
        let (u, v) = (e1.dot(d) / k, e2.dot(d) / k);
        let c = self.coef.map(f64::from);
        let h =
            c[0] + c[1] * u + c[2] * v + 0.5 * (c[3] * u * u + 2.0 * c[4] * u * v + c[5] * v * v);
        let (hu, hv) = (c[1] + c[3] * u + c[4] * v, c[2] + c[4] * u + c[5] * v);
        (k * h - n.dot(d), n - e1 * hu - e2 * hv)
    }
}

/// A [`Jet`] per point from its `k` nearest neighbours (itself included), on the point's
/// own sheet: neighbours further than [`SHEET`] times the neighbourhood's radius from the
/// point's PCA tangent plane are dropped before the fit (the other wall of a thin mug or
/// cup, the far side of a handle). Too few neighbours left for the six coefficients keep
/// the tangent plane (all zero); no normal at all gives a zero frame, which the refinement
/// skips.
pub(super) fn fit_jets(points: &[[f32; 3]], k: usize) -> Vec<Jet> {
    let tree = KdTree::new(points);
    points
        .par_iter()
        .map(|p| {
            let flat = Jet {
                frame: [[0.0; 3]; 3],
                coef: [0.0; 6],
            };
            let o = vec3(p);
            let nb = tree.knn(p, k);
            let radius = nb.last().map_or(0.0, |m| f64::from(m.dist2).sqrt());
            let n = vec3(&plane_normal(nb.iter().map(|m| points[m.index])));
            if n.norm_squared() == 0.0 {
                return flat;
            }
            let sheet: Vec<Vector3<f64>> = nb
                .iter()
                .map(|m| vec3(&points[m.index]) - o)
                .filter(|d| n.dot(d).abs() <= SHEET * radius)
                .collect();
            let n = vec3(&plane_normal(sheet.iter().map(|d| {
                let q = o + d;
                [q.x as f32, q.y as f32, q.z as f32]
            })));
            if n.norm_squared() == 0.0 {
                return flat;
            }
            let a = if n.x.abs() < 0.9 {
                Vector3::x()
            } else {
                Vector3::y()
            };
            let e1 = (a - n * n.dot(&a)).normalize();
            let e2 = n.cross(&e1);
            let mut ata = SMatrix::<f64, 6, 6>::zeros();
            let mut atb = SVector::<f64, 6>::zeros();
            for d in &sheet {
                let (u, v, h) = (e1.dot(d), e2.dot(d), n.dot(d));
                let row = SVector::<f64, 6>::from([1.0, u, v, 0.5 * u * u, u * v, 0.5 * v * v]);
                ata += row * row.transpose();
                atb += row * h;
            }
            let coef = if sheet.len() < 8 {
                [0.0; 6]
            } else {
                ata.cholesky()
                    .map(|c| c.solve(&atb))
                    .filter(|x| x.iter().all(|v| v.is_finite()))
                    .map_or([0.0; 6], |x| std::array::from_fn(|i| x[i] as f32))
            };
            let f = |v: Vector3<f64>| [v.x as f32, v.y as f32, v.z as f32];
            Jet {
                frame: [f(e1), f(e2), f(n)],
                coef,
            }
        })
        .collect()
}

/// Distance from a point's tangent plane, in neighbourhood radii, beyond which a neighbour
/// is on another sheet (a smooth sheet curving at the radius of the neighbourhood itself
/// stays within 0.3).
const SHEET: f64 = 0.3;

impl Problem {
    /// The point-to-plane residuals `n · (y − q)` at `t` of every kept pair, set by set, with
    /// the pair's weight, its transformed source point `y` and rotated normal `n`.
    fn plane_pairs(&self, t: &Similarity) -> Vec<PlanePair> {
        let mut out = Vec::new();
        let inv = t.inverse();
        let r = t.rotation_matrix();
        for (set, is_task) in self.sets() {
            let Some(jets) = set.source.jets.as_deref() else {
                continue;
            };
            let source_point =
                |i: usize| Vector3::from(t.apply_f64(set.source.points[i].map(f64::from)));
            for &from_source in self.directions() {
                let pairs: Vec<PlanePair> = if from_source {
                    correspondences(set, t, &inv, true, self.queries, None)
                        .iter()
                        .map(|p| {
                            let y = source_point(p.source as usize);
                            let q = vec3(&set.target.points[p.target as usize]);
                            let (residual, m) =
                                jets[p.source as usize].residual(&r, t.scale, &(q - y));
                            PlanePair::new(&[(1.0, y, m)], residual, p.dist2, is_task)
                        })
                        .collect()
                } else {
                    let points = &set.target.points;
                    let (len, count) = (points.len(), points.len().min(self.queries));
                    let index = |i: usize| if count == len { i } else { i * len / count };
                    let pair = |i: usize| {
                        let q = vec3(&points[index(i)]);
                        blended(set, jets, t, &r, &inv, &q, is_task)
                    };
                    if count < PARALLEL_MIN {
                        (0..count).filter_map(pair).collect()
                    } else {
                        (0..count).into_par_iter().filter_map(pair).collect()
                    }
                };
                let kept = trim(pairs, self.trim, |p| p.dist2);
                let w = set.weight / kept.len().max(1) as f64;
                out.extend(kept.into_iter().map(|p| PlanePair { weight: w, ..p }));
            }
        }
        out
    }

    /// The robust point-to-plane objective at `t` and its Gauss–Newton system (see
    /// [`refine`]), with Cauchy width `c`.
    fn evaluate_plane(&self, t: &Similarity, c: f64) -> PlaneMoments {
        PlaneMoments::of(&self.plane_pairs(t), c)
    }
}

/// Gauss–Newton (iteratively reweighted) on the robust point-to-plane objective
/// `Σ w c² ln(1 + r²/c²)`, `r = n · (y − q)`, from `t`: `y` the transformed source point, `n`
/// its rotated normal, `q` its target point. The Cauchy loss is `r²` for small residuals;
/// its width `c` is fixed at the start, [`PLANE_KERNEL`] times the robust standard
/// deviation (1.4826 · median |r|) of the whole-shape residuals, so that pairs across a
/// thin wall (a nearest sample on the inner side of a mug) or onto an occluder count
/// little. Each step linearises a similarity `Δ(y) = e^σ exp([ω]×) y + τ` applied after `t`
/// (about the target's centroid, the origin of the centred frame): `r + σ n·y + ω·(y × n) +
/// τ·n`, normals held at their current rotation within a step. A step that would increase
/// the objective (with fresh correspondences) is halved up to 3 times, then the
/// refinement stops; it also stops at the tolerance.
pub(super) fn refine(problem: &Problem, t: Similarity, iterations: usize, tol: f64) -> Refinement {
    let pairs = problem.plane_pairs(&t);
    let mut abs: Vec<f64> = pairs
        .iter()
        .filter(|p| !p.task)
        .map(|p| p.residual.abs())
        .collect();
    let c = if abs.is_empty() {
        f64::INFINITY
    } else {
        let mid = abs.len() / 2;
        let (_, median, _) = abs.select_nth_unstable_by(mid, f64::total_cmp);
        // A perfect fit still needs a positive width.
        (PLANE_KERNEL * 1.4826 * *median).max(1e-9 * problem.target_radius)
    };
    let mut m = PlaneMoments::of(&pairs, c);
    let mut out = Refinement {
        residuals: vec![m.objective()],
        history: vec![t],
        iterations: 0,
        converged: false,
    };
    let mut current = t;
    while out.iterations < iterations {
        let prev = m.objective();
        let Some(step) = m.solve(problem.with_scale) else {
            out.converged = true;
            break;
        };
        // Along the Gauss–Newton direction: halve until the objective decreases, then keep
        // doubling while it does — the step of a fixed-pair model undershoots along the
        // poorly constrained directions (a single view's scale against its depth), where
        // plain iterations crawl.
        let try_step = |factor: f64| {
            let next = scaled_step(&step, factor).compose(&current);
            if problem.collapsed(&next) {
                return None;
            }
            let mn = problem.evaluate_plane(&next, c);
            Some((next, mn))
        };
        let mut best: Option<(Similarity, PlaneMoments)> = None;
        let mut factor = 1.0;
        for _ in 0..4 {
            match try_step(factor) {
                Some((n, mn)) if mn.objective() <= prev => {
                    best = Some((n, mn));
                    break;
                }
                _ => factor *= 0.5,
            }
        }
        let Some(mut accepted) = best else {
            debug!(objective = prev, "ICP refinement: no decreasing step");
            out.converged = true;
            break;
        };
        if factor >= 1.0 {
            for _ in 0..LINE_DOUBLINGS {
                factor *= 2.0;
                match try_step(factor) {
                    Some((n, mn)) if mn.objective() < accepted.1.objective() => accepted = (n, mn),
                    _ => break,
                }
            }
        }
        let (next, m_next) = accepted;
        let f = m_next.objective();
        out.iterations += 1;
        out.residuals.push(f);
        out.history.push(next);
        current = next;
        m = m_next;
        if prev <= 0.0 || (prev - f) / prev < tol || tiny(&scaled_step(&step, factor), problem) {
            out.converged = true;
            break;
        }
    }
    out
}

/// Whether a refinement step moved the source by less than [`STEP_TOL`]: in scale
/// (relative), rotation (radians) and translation (relative to the target's RMS radius).
/// The objective's relative change alone rarely falls under a tight tolerance: each step
/// re-pairs the target points, which moves the objective by ~1e-5 even at the minimum.
fn tiny(step: &Similarity, problem: &Problem) -> bool {
    step.scale.ln().abs() < STEP_TOL
        && step.rotation_angle() < STEP_TOL
        && step.translation_vector().norm() < STEP_TOL * problem.target_radius
}

/// Step size under which the refinement has converged (5e-4: 0.05 % of scale, 0.03°, 0.05 %
/// of the target's radius; Gauss–Newton steps shrink geometrically, so what is left is
/// smaller still, and the errors that matter are ten times larger). Re-pairing alone moves
/// a converged pose by ~1e-4, so a tighter bound would rarely stop a warm start.
const STEP_TOL: f64 = 5e-4;

/// Doublings of the refinement's line search at most (steps up to 2× Gauss–Newton's).
const LINE_DOUBLINGS: usize = 1;

/// Cauchy width of the refinement in robust standard deviations of its first residuals.
const PLANE_KERNEL: f64 = 2.0;

/// A similarity step scaled in its parameters: `factor · (σ, ω, τ)`.
fn scaled_step(step: &Similarity, factor: f64) -> Similarity {
    let r = Rotation3::from_matrix_unchecked(step.rotation_matrix());
    let w = r.scaled_axis() * factor;
    Similarity::from_parts(
        step.scale.powf(factor),
        Rotation3::new(w).matrix(),
        &(step.translation_vector() * factor),
    )
}

/// One point-to-plane pair of [`Problem::plane_pairs`]: its residual, the residual's
/// gradient with respect to the step `(σ, ω, τ)`, and its weight.
#[derive(Clone, Copy)]
struct PlanePair {
    jacobian: [f64; 7],
    residual: f64,
    /// Squared distance to the nearest sample (what trimming ranks by).
    dist2: f64,
    weight: f64,
    task: bool,
}

impl PlanePair {
    /// From the jets of one or more samples, each `(w, y, m)`: blend weight, transformed
    /// sample and gradient of its residual with respect to it (`J = [m·y, y × m, m]`,
    /// blended).
    fn new(
        parts: &[(f64, Vector3<f64>, Vector3<f64>)],
        residual: f64,
        dist2: f64,
        task: bool,
    ) -> Self {
        let total: f64 = parts.iter().map(|p| p.0).sum();
        let mut jacobian = [0.0; 7];
        for (w, y, m) in parts {
            let c = y.cross(m);
            let j = [m.dot(y), c.x, c.y, c.z, m.x, m.y, m.z];
            for (a, b) in jacobian.iter_mut().zip(j) {
                *a += w / total * b;
            }
        }
        Self {
            jacobian,
            residual,
            dist2,
            weight: 1.0,
            task,
        }
    }
}

/// Samples whose jets a target point's residual blends (the nearest [`BLEND`] − 1, weighted
/// `1 − d²/d²_BLEND` by the squared distance to the last: the weight of a sample vanishes as
/// it leaves the set, so the residual is continuous in the pose instead of jumping whenever
/// the nearest sample changes).
const BLEND: usize = 4;

/// The blended jet residual of target point `q` (see [`BLEND`]).
///
/// PCA normals are unoriented, so each blended sample's residual and gradient are first
/// turned to agree with the nearest sample's normal (else two samples of one sheet with
/// opposite normals cancel); samples on another sheet than the nearest one — a normal
/// more than 60° from its, or off its tangent plane by more than [`SHEET`] of their
/// distance to it (the other wall of a thin mug, whose normal is anti-parallel) — are left
/// out.
fn blended(
    set: &PairSet,
    jets: &[Jet],
    t: &Similarity,
    r: &Matrix3<f64>,
    inv: &Similarity,
    q: &Vector3<f64>,
    task: bool,
) -> Option<PlanePair> {
    let local = inv.apply_f64([q.x, q.y, q.z]).map(|v| v as f32);
    let nb = set.source.tree.knn(&local, BLEND);
    let first = nb.first()?;
    let far = f64::from(nb.last()?.dist2);
    let p0 = vec3(&set.source.points[first.index]);
    let n0 = vec3(&jets[first.index].frame[2]);
    let mut parts = [(0.0, Vector3::zeros(), Vector3::zeros()); BLEND];
    let (mut residual, mut total, mut used) = (0.0, 0.0, 0);
    for n in &nb {
        let p = vec3(&set.source.points[n.index]);
        let orient = vec3(&jets[n.index].frame[2]).dot(&n0);
        let off = p - p0;
        if n.index != first.index
            && (orient.abs() < SAME_SHEET_NORMALS || n0.dot(&off).abs() > SHEET * off.norm())
        {
            continue;
        }
        let w = if nb.len() < BLEND || far <= 0.0 {
            1.0
        } else {
            1.0 - f64::from(n.dist2) / far
        };
        let y = Vector3::from(t.apply_f64([p.x, p.y, p.z]));
        let (rv, m) = jets[n.index].residual(r, t.scale, &(q - y));
        let sign = if orient < 0.0 { -1.0 } else { 1.0 };
        parts[used] = (w, y, m * sign);
        used += 1;
        residual += w * sign * rv;
        total += w;
    }
    let y0 = Vector3::from(t.apply_f64([p0.x, p0.y, p0.z]));
    let dist2 = (y0 - q).norm_squared();
    if total <= 0.0 {
        // The nearest sample alone, at the blend's edge (all at one distance).
        let (rv, m) = jets[first.index].residual(r, t.scale, &(q - y0));
        return Some(PlanePair::new(&[(1.0, y0, m)], rv, dist2, task));
    }
    Some(PlanePair::new(
        &parts[..used],
        residual / total,
        dist2,
        task,
    ))
}

/// |cos| of the angle between two samples' normals below which they are on different
/// sheets (60°).
const SAME_SHEET_NORMALS: f64 = 0.5;

/// Weighted normal equations of one point-to-plane Gauss–Newton step: `Σ w J Jᵀ` (upper
/// triangle of the 7×7, parameters `σ, ω, τ`), `Σ w r J` and the robust objective.
#[derive(Clone, Copy, Default)]
struct PlaneMoments {
    jj: [f64; 28],
    jr: [f64; 7],
    loss: f64,
    count: usize,
}

impl PlaneMoments {
    /// The sums over `pairs` (chunk by chunk, in order: deterministic).
    fn of(pairs: &[PlanePair], c: f64) -> Self {
        let mut total = Self::default();
        for chunk in pairs.chunks(CHUNK) {
            let mut m = Self::default();
            for p in chunk {
                m.add(p, c);
            }
            total.merge(&m);
        }
        total
    }

    fn add(&mut self, p: &PlanePair, c: f64) {
        let (j, r) = (&p.jacobian, p.residual);
        if p.weight <= 0.0 || j.iter().all(|v| *v == 0.0) {
            return;
        }
        let u = (r / c).powi(2);
        // IRLS weight of the Cauchy loss c² ln(1 + r²/c²): ρ'(r) / (2r) = 1 / (1 + r²/c²).
        let w = p.weight / (1.0 + u);
        let mut k = 0;
        for a in 0..7 {
            for b in a..7 {
                self.jj[k] += w * j[a] * j[b];
                k += 1;
            }
            self.jr[a] += w * r * j[a];
        }
        self.loss += if c.is_finite() {
            p.weight * c * c * u.ln_1p()
        } else {
            p.weight * r * r
        };
        self.count += 1;
    }

    fn merge(&mut self, o: &Self) {
        for (a, b) in self.jj.iter_mut().zip(&o.jj) {
            *a += b;
        }
        for (a, b) in self.jr.iter_mut().zip(&o.jr) {
            *a += b;
        }
        self.loss += o.loss;
        self.count += o.count;
    }

    fn objective(&self) -> f64 {
        self.loss
    }

    /// The step `Δ` minimising the linearised objective, `None` when there are too few
    /// pairs. Directions the pairs do not constrain (a plane slides along itself) get no
    /// step: eigenvalues below 1e-10 of the largest are dropped from the inverse.
    fn solve(&self, with_scale: bool) -> Option<Similarity> {
        if self.count < 7 {
            return None;
        }
        let mut a = SMatrix::<f64, 7, 7>::zeros();
        let mut k = 0;
        for i in 0..7 {
            for j in i..7 {
                a[(i, j)] = self.jj[k];
                a[(j, i)] = self.jj[k];
                k += 1;
            }
        }
        let mut b = SVector::<f64, 7>::from(self.jr);
        if !with_scale {
            // σ = 0: decouple its row and column.
            for i in 0..7 {
                a[(0, i)] = 0.0;
                a[(i, 0)] = 0.0;
            }
            a[(0, 0)] = 1.0;
            b[0] = 0.0;
        }
        let eig = a.symmetric_eigen();
        let max = eig.eigenvalues.iter().fold(0.0f64, |m, v| m.max(*v));
        if !(max > 0.0 && max.is_finite()) {
            return None;
        }
        let mut x = SVector::<f64, 7>::zeros();
        for (i, &l) in eig.eigenvalues.iter().enumerate() {
            if l > 1e-10 * max {
                let v = eig.eigenvectors.column(i);
                x -= v * (v.dot(&b) / l);
            }
        }
        let scale = if with_scale { x[0].exp() } else { 1.0 };
        let rotation = Rotation3::new(Vector3::new(x[1], x[2], x[3]));
        let step =
            Similarity::from_parts(scale, rotation.matrix(), &Vector3::new(x[4], x[5], x[6]));
        let finite = step.scale.is_finite() && step.translation.iter().all(|v| v.is_finite());
        finite.then_some(step)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geom::icp::Indexed;

    /// Flat jets on two parallel sheets 4 mm apart (the walls of a thin vessel), samples
    /// 10 mm apart, every other column's normal flipped (PCA leaves the sign free): a point
    /// 2 mm above the upper sheet is 2 mm from the surface, whatever its nearest samples.
    #[test]
    fn blended_residual_ignores_normal_signs_and_the_other_wall() {
        let mut points = Vec::new();
        let mut jets = Vec::new();
        for (z, sheet) in [(0.0f32, 0), (-0.004, 1)] {
            for i in 0..20 {
                for j in 0..20 {
                    points.push([i as f32 * 0.01, j as f32 * 0.01, z]);
                    let n = if (i + sheet) % 2 == 0 { 1.0 } else { -1.0 };
                    jets.push(Jet {
                        frame: [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, n]],
                        coef: [0.0; 6],
                    });
                }
            }
        }
        let q = Vector3::new(0.103, 0.1, 0.002);
        let set = PairSet {
            source: Indexed::new(points, Some(jets.clone())),
            target: Indexed::new(vec![[0.103, 0.1, 0.002]], None),
            weight: 1.0,
        };
        let id = Similarity::IDENTITY;
        let pair = blended(&set, &jets, &id, &Matrix3::identity(), &id, &q, false).unwrap();
        assert!(
            (pair.residual.abs() - 0.002).abs() < 1e-6,
            "{}",
            pair.residual
        );
    }
}
