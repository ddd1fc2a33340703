//! Scale-aware ICP: the alignment of a generated shape onto the input (the paper's Eq. 1,
//! DESIGN stage 5),
//!
//! ```text
//! argmin_{k, tr}  CD(P_in, tr(k P_gen)) + w_task · CD(P_in^task, tr(k P_gen^task))
//! ```
//!
//! with the *source* `P_gen` (the generated, complete shape) moved onto the *target* `P_in`
//! (the observed, partial input). Point-to-point iterations alternate nearest-neighbour
//! correspondences with a weighted Umeyama solve ([`super::umeyama`]) over all pairs,
//! which decreases the squared-distance (CD-ℓ2) form of the objective monotonically.
//!
//! **Which chamfer directions** ([`Pairing`]). The input is partial and the generated shape
//! complete: every observed point should lie on the generated surface, but most of the
//! generated surface has no observed counterpart. Pairs from the source to the target
//! therefore pull the unobserved side of the shape onto the observed points (shrinking it
//! and shifting it towards the camera), while pairs from the target to the source are all
//! meaningful. The default is [`Pairing::TargetToSource`] (the one-sided chamfer
//! `mean_{q∈P_in} d²(q, tr(k P_gen))`); [`Pairing::Symmetric`] is Eq. 1's full chamfer, right
//! when both clouds are complete; [`Pairing::SourceToTarget`] is the classic
//! point-to-point ICP (as `Open3D`'s `registration_icp`).
//!
//! **Task weighting.** With [`TaskMasks`], a second set of pairs between the task subsets
//! (neighbours searched within the subsets only, same directions) enters the same solve
//! with total weight `w_task` — each set's pairs are weighted by `1 / pairs`, so the
//! objective is exactly `CD + w_task · CD_task` in the chosen directions.
//!
//! **Starts.** ICP is local; with `multi_start` it starts from the identity rotation and from
//! every proper rotation mapping the source's principal axes onto the target's (4 sign
//! choices, or all 24 axis permutations), centroids aligned and scale set to the ratio of
//! the clouds' RMS radii (of the whole clouds, not the task regions, which are rarely
//! equally complete in both). Every start is probed for a few iterations on subsampled
//! clouds (in parallel), the best few get a short run at full resolution, and the best of
//! those runs to convergence.
//!
//! **Accuracy.** Between two independent samplings of one surface the chamfer minimiser is
//! itself slightly off: nearest neighbours add the sampling spacing to the spread of the
//! matched points, which biases the scale low by roughly (spacing / radius)². Measured on
//! the test meshes with 8192 points per cloud: scale within 0.3 % and rotation within 0.35°
//! for complete clouds and a two-thirds view, scale −0.4…−0.6 % for half an object. The
//! paper's shapes differ by far more than that; point-to-plane pairs would remove the bias.

use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use tracing::debug;

use super::GeomError;
use super::kdtree::KdTree;
use super::pca::PrincipalFrame;
use super::umeyama::{PairMoments, Similarity};
use nalgebra::Matrix3;

/// Which nearest-neighbour directions make the correspondences (see the module docs).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Pairing {
    /// Each transformed source point to its nearest target point (classic ICP).
    SourceToTarget,
    /// Each target point to its nearest transformed source point: right for a complete
    /// source and a partial target (the default).
    #[default]
    TargetToSource,
    /// Both, each direction weighted as a mean: Eq. 1's chamfer distance.
    Symmetric,
}

/// ICP parameters; every field has a default (`#[serde(default)]`).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct IcpParams {
    /// Full-resolution iterations at most (default 100; point-to-point ICP crawls along
    /// near-symmetries such as a cup turning about its axis).
    pub max_iterations: usize,
    /// Stop when the objective's relative change `|f_{k−1} − f_k| / f_{k−1}` falls below this
    /// (default 1e-6). 0 runs exactly `max_iterations` (unless the fit becomes exact).
    pub tolerance: f64,
    /// Estimate the scale `k` (default true; the paper's generated shapes have arbitrary
    /// scale).
    pub with_scale: bool,
    /// `w_task` of Eq. 1 (default 1: the task chamfer weighs as much as the whole shape's;
    /// the paper gives no value). Ignored without [`TaskMasks`].
    pub w_task: f64,
    /// Share ρ ∈ (0, 1] of each correspondence set kept per iteration, the closest pairs
    /// (trimmed ICP, Chetverikov et al. 2002); 1 keeps all (default).
    pub trim_fraction: f64,
    /// Correspondence directions (default [`Pairing::TargetToSource`]).
    pub pairing: Pairing,
    /// Start from several initial rotations (default true); else from the identity with
    /// centroids aligned ([`icp`]) or from the given transform ([`icp_from`]).
    pub multi_start: bool,
    /// With `multi_start`, try all 24 axis permutations of the principal frames instead of
    /// the 4 sign flips (default true: near-equal variances make the principal axes of
    /// cylinders and cups arbitrary, and 24 starts leave at most 45° to turn about each
    /// principal axis).
    pub axis_permutations: bool,
    /// With `multi_start`, iterations of each probe, and of each finalist's short run at full
    /// resolution (default 8).
    pub probe_iterations: usize,
    /// With `multi_start`, starts are probed on evenly strided subsets of at most this many
    /// points per cloud (default 1024): ranking starts needs no full resolution.
    pub probe_points: usize,
    /// With `multi_start`, how many of the probed starts get a second, full-resolution probe
    /// before the best of them runs to convergence (default 3).
    pub keep_starts: usize,
}

impl Default for IcpParams {
    fn default() -> Self {
        Self {
            max_iterations: 100,
            tolerance: 1e-6,
            with_scale: true,
            w_task: 1.0,
            trim_fraction: 1.0,
            pairing: Pairing::TargetToSource,
            multi_start: true,
            axis_permutations: true,
            probe_iterations: 8,
            probe_points: 1024,
            keep_starts: 3,
        }
    }
}

/// Task-region masks (Eq. 1's `P_gen^task` and `P_in^task`), one flag per point.
#[derive(Debug, Clone, Copy)]
pub struct TaskMasks<'a> {
    /// Over the source (generated shape) points.
    pub source: &'a [bool],
    /// Over the target (input) points.
    pub target: &'a [bool],
}

/// The outcome of [`icp`] / [`icp_from`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct IcpResult {
    /// The similarity taking source points onto the target: `tr(k ·)` of Eq. 1.
    pub transform: Similarity,
    /// Root-mean-square distance of the (kept) whole-shape pairs at `transform`, in target
    /// units.
    pub rmse: f64,
    /// RMS distance of the kept task-region pairs at `transform`, when masks were given.
    pub task_rmse: Option<f64>,
    /// Objective of the winning start at full resolution, one value per transform:
    /// `residuals[0]` where the full-resolution iterations began (the start itself, or the end
    /// of its probe with `multi_start`), `residuals[i]` after iteration `i` (so
    /// `iterations + 1` values); non-increasing up to rounding.
    pub residuals: Vec<f64>,
    /// The winning start's transform at each entry of `residuals` (for the `icp_iter`
    /// timeline).
    pub history: Vec<Similarity>,
    /// Full-resolution iterations the winning start ran.
    pub iterations: usize,
    /// Iterations of its probe before that (0 without `multi_start`).
    pub probe_iterations: usize,
    /// Which start won: 0 the identity rotation (or the given transform), then the
    /// principal-frame starts (1–4 the sign flips, 5–24 the other axis permutations).
    pub start_index: usize,
    /// Number of starts tried.
    pub starts: usize,
    /// Whether the winning start met the tolerance before `max_iterations`.
    pub converged: bool,
}

/// Aligns `source` onto `target` from automatic starts (see [`IcpParams::multi_start`]).
///
/// # Errors
/// [`GeomError::TooFewPoints`] for clouds under 4 points; [`GeomError::Degenerate`] for a
/// collinear (or coincident) cloud, or when the correspondences of every start degenerate;
/// [`GeomError::InvalidParameter`] for parameters out of range, non-finite points, masks of
/// the wrong length, or an empty task region with `w_task > 0`.
///
/// Coplanar clouds are accepted (a planar patch is a legitimate partial input), but their
/// principal frames leave the normal's sign to the starts.
///
/// # Example
/// ```
/// use tosc::geom::icp::{icp, IcpParams};
/// let pts: Vec<[f32; 3]> = (0..400)
///     .map(|i| { let t = i as f32 * 0.1; [t.cos() * (1.0 + 0.01 * t), t.sin(), 0.02 * t] })
///     .collect();
/// let moved: Vec<[f32; 3]> = pts.iter().map(|p| [2.0 * p[0] + 0.3, 2.0 * p[1], 2.0 * p[2]]).collect();
/// let r = icp(&pts, &moved, None, &IcpParams::default()).unwrap();
/// assert!((r.transform.scale - 2.0).abs() < 1e-3);
/// ```
pub fn icp(
    source: &[[f32; 3]],
    target: &[[f32; 3]],
    task: Option<TaskMasks<'_>>,
    params: &IcpParams,
) -> Result<IcpResult, GeomError> {
    let alignment = Alignment::new(source, target, task, params)?;
    let starts = alignment.starts(params);
    alignment.run(&starts, params)
}

/// Aligns `source` onto `target` starting from `initial` (one start; `multi_start` is
/// ignored). With `tolerance = 0` this runs exactly `max_iterations` iterations, like
/// `Open3D`'s `registration_icp` with `TransformationEstimationPointToPoint(with_scaling)`
/// and [`Pairing::SourceToTarget`].
///
/// # Errors
/// As [`icp`].
pub fn icp_from(
    source: &[[f32; 3]],
    target: &[[f32; 3]],
    task: Option<TaskMasks<'_>>,
    initial: &Similarity,
    params: &IcpParams,
) -> Result<IcpResult, GeomError> {
    let params = IcpParams {
        multi_start: false,
        ..*params
    };
    let alignment = Alignment::new(source, target, task, &params)?;
    // Into the centred frames: T' = Tr(−c_t) ∘ T ∘ Tr(c_s).
    let local = Similarity::translation(alignment.target_centroid.map(|x| -x))
        .compose(initial)
        .compose(&Similarity::translation(alignment.source_centroid));
    alignment.run(&[local], &params)
}

/// Fixed pairs per parallel chunk: the moments are summed chunk by chunk in order, so the
/// result does not depend on how rayon splits the work.
const CHUNK: usize = 4096;

/// Variance ratio below which a cloud counts as collinear.
const COLLINEAR_REL: f64 = 1e-10;

/// One cloud (centred) and the kd-tree on it.
struct Indexed {
    points: Vec<[f32; 3]>,
    tree: KdTree,
}

impl Indexed {
    fn new(points: Vec<[f32; 3]>) -> Self {
        let tree = KdTree::new(&points);
        Self { points, tree }
    }
}

/// A set of correspondences searched between two clouds with a total weight.
struct PairSet {
    source: Indexed,
    target: Indexed,
    weight: f64,
}

/// Squared distances and moments of one evaluation of the objective.
#[derive(Clone)]
struct Evaluation {
    objective: f64,
    moments: PairMoments,
    main_sq: f64,
    main_pairs: usize,
    task_sq: f64,
    task_pairs: usize,
}

/// Everything the starts share: centroids, principal frames, the full-resolution problem
/// and its subsampled copy for probing starts.
struct Alignment {
    source_centroid: [f64; 3],
    target_centroid: [f64; 3],
    source_frame: PrincipalFrame,
    target_frame: PrincipalFrame,
    fine: Problem,
    /// `None` when the clouds are no larger than `probe_points` (probe on `fine`).
    coarse: Option<Problem>,
}

/// Centred clouds and their trees: one objective.
struct Problem {
    main: PairSet,
    task: Option<PairSet>,
    pairing: Pairing,
    trim: f64,
    with_scale: bool,
}

impl Alignment {
    fn new(
        source: &[[f32; 3]],
        target: &[[f32; 3]],
        task: Option<TaskMasks<'_>>,
        params: &IcpParams,
    ) -> Result<Self, GeomError> {
        check_params(params)?;
        let source_frame = check_cloud("ICP source", source)?;
        let target_frame = check_cloud("ICP target", target)?;
        let cs: [f64; 3] = source_frame.centroid.into();
        let ct: [f64; 3] = target_frame.centroid.into();
        // Both clouds centred on their own centroids: the moments stay well conditioned.
        let centre = |pts: &[[f32; 3]], c: &[f64; 3]| -> Vec<[f32; 3]> {
            pts.iter()
                .map(|p| std::array::from_fn(|k| (f64::from(p[k]) - c[k]) as f32))
                .collect()
        };
        let (src, tgt) = (centre(source, &cs), centre(target, &ct));
        let task = match task {
            Some(m) if params.w_task > 0.0 => Some((
                task_subset(&src, m.source, "task.source")?,
                task_subset(&tgt, m.target, "task.target")?,
            )),
            _ => None,
        };
        let build = |limit: usize| -> Problem {
            let pair_set = |s: &[[f32; 3]], t: &[[f32; 3]], weight: f64| {
                let (source, target) = rayon::join(
                    || Indexed::new(subsample(s, limit)),
                    || Indexed::new(subsample(t, limit)),
                );
                PairSet {
                    source,
                    target,
                    weight,
                }
            };
            Problem {
                main: pair_set(&src, &tgt, 1.0),
                task: task.as_ref().map(|(s, t)| pair_set(s, t, params.w_task)),
                pairing: params.pairing,
                trim: params.trim_fraction,
                with_scale: params.with_scale,
            }
        };
        let coarse = (params.multi_start && src.len().max(tgt.len()) > params.probe_points)
            .then(|| build(params.probe_points));
        Ok(Self {
            source_centroid: cs,
            target_centroid: ct,
            source_frame,
            target_frame,
            fine: build(usize::MAX),
            coarse,
        })
    }

    /// Starting transforms in the centred frames (centroids coincide, so no translation).
    fn starts(&self, params: &IcpParams) -> Vec<Similarity> {
        let scale = if params.with_scale && self.source_frame.rms_radius > 0.0 {
            self.target_frame.rms_radius / self.source_frame.rms_radius
        } else {
            1.0
        };
        let zero = nalgebra::Vector3::zeros();
        let mut starts = vec![Similarity::from_parts(scale, &Matrix3::identity(), &zero)];
        if params.multi_start {
            let (es, et) = (&self.source_frame.axes, &self.target_frame.axes);
            for m in axis_maps(params.axis_permutations) {
                // Source frame coordinates `E_s p`, mapped by `M`, back out by `E_tᵀ`.
                let r = et.transpose() * m * es;
                starts.push(Similarity::from_parts(scale, &r, &zero));
            }
        }
        starts
    }

    /// With several starts: probes each (in parallel, on the subsampled clouds), runs the
    /// best `keep_starts` for `probe_iterations` more at full resolution from where their
    /// probes ended, and continues the best of those to the end. Returns the winner in the
    /// original frames.
    fn run(&self, starts: &[Similarity], params: &IcpParams) -> Result<IcpResult, GeomError> {
        let (tol, max_it) = (params.tolerance, params.max_iterations);
        let finals = if starts.len() > 1 {
            self.finalists(starts, params)?
        } else {
            starts
                .iter()
                .map(|s| Finalist {
                    start: 0,
                    probe_iterations: 0,
                    run: Run::start(&self.fine, *s, max_it, tol),
                })
                .collect()
        };
        let best = finals
            .iter()
            .enumerate()
            .filter(|(_, f)| f.run.is_ok())
            .min_by(|(_, a), (_, b)| {
                objective(&a.run)
                    .total_cmp(&objective(&b.run))
                    .then(a.start.cmp(&b.start))
            })
            .map(|(k, _)| k);
        let mut finals = finals;
        let Some(best) = best else {
            return Err(first_error(finals.into_iter().map(|f| f.run)));
        };
        let Finalist {
            start: start_index,
            probe_iterations,
            run,
        } = finals.swap_remove(best);
        let run = run?.resume(&self.fine, max_it, tol)?;
        debug!(
            start = start_index,
            objective = run.eval.objective,
            iterations = run.iterations,
            converged = run.converged,
            "ICP result"
        );
        let to_world = |t: &Similarity| {
            Similarity::translation(self.target_centroid)
                .compose(t)
                .compose(&Similarity::translation(self.source_centroid.map(|x| -x)))
        };
        let e = &run.eval;
        Ok(IcpResult {
            transform: to_world(&run.transform),
            rmse: (e.main_sq / e.main_pairs.max(1) as f64).sqrt(),
            task_rmse: self
                .fine
                .task
                .as_ref()
                .map(|_| (e.task_sq / e.task_pairs.max(1) as f64).sqrt()),
            residuals: run.residuals,
            history: run.history.iter().map(to_world).collect(),
            iterations: run.iterations,
            probe_iterations,
            start_index,
            starts: starts.len(),
            converged: run.converged,
        })
    }

    /// Probes every start and gives the best `keep_starts` a short full-resolution run.
    fn finalists(
        &self,
        starts: &[Similarity],
        params: &IcpParams,
    ) -> Result<Vec<Finalist>, GeomError> {
        let tol = params.tolerance;
        let probe = self.coarse.as_ref().unwrap_or(&self.fine);
        let probed: Vec<Result<Run, GeomError>> = starts
            .par_iter()
            .map(|s| Run::start(probe, *s, params.probe_iterations, tol))
            .collect();
        for (i, r) in probed.iter().enumerate() {
            match r {
                Ok(run) => debug!(
                    start = i,
                    objective = run.eval.objective,
                    scale = run.transform.scale,
                    "ICP probe"
                ),
                Err(e) => debug!(start = i, error = %e, "ICP probe failed"),
            }
        }
        let mut order: Vec<usize> = (0..probed.len()).filter(|&i| probed[i].is_ok()).collect();
        if order.is_empty() {
            return Err(first_error(probed));
        }
        order.sort_by(|&a, &b| {
            objective(&probed[a])
                .total_cmp(&objective(&probed[b]))
                .then(a.cmp(&b))
        });
        order.truncate(params.keep_starts);
        // A short run each; only the best goes on to convergence.
        let short = params.probe_iterations.min(params.max_iterations);
        Ok(order
            .par_iter()
            .filter_map(|&i| {
                let run = probed[i].as_ref().ok()?;
                Some(Finalist {
                    start: i,
                    probe_iterations: run.iterations,
                    run: Run::start(&self.fine, run.transform, short, tol),
                })
            })
            .collect())
    }
}

/// A start that reached full resolution.
struct Finalist {
    /// Index into the starts.
    start: usize,
    /// Iterations of its probe.
    probe_iterations: usize,
    /// Its full-resolution run so far.
    run: Result<Run, GeomError>,
}

/// The first error of failed runs (every run failed), for the caller.
fn first_error(runs: impl IntoIterator<Item = Result<Run, GeomError>>) -> GeomError {
    runs.into_iter()
        .find_map(Result::err)
        .unwrap_or(GeomError::Degenerate {
            what: "ICP",
            detail: "no start".into(),
        })
}

impl Problem {
    /// The objective at `t` (centred frames) and the moments of its correspondences.
    fn evaluate(&self, t: &Similarity) -> Evaluation {
        let mut ev = Evaluation {
            objective: 0.0,
            moments: PairMoments::default(),
            main_sq: 0.0,
            main_pairs: 0,
            task_sq: 0.0,
            task_pairs: 0,
        };
        let inv = t.inverse();
        for (set, is_task) in
            std::iter::once((&self.main, false)).chain(self.task.as_ref().map(|s| (s, true)))
        {
            let dirs: &[bool] = match self.pairing {
                Pairing::SourceToTarget => &[true],
                Pairing::TargetToSource => &[false],
                Pairing::Symmetric => &[true, false],
            };
            for &from_source in dirs {
                let pairs = correspondences(set, t, &inv, from_source);
                let kept = trim(pairs, self.trim);
                let w = set.weight / kept.len().max(1) as f64;
                let (m, sq) = accumulate(set, &kept, w);
                ev.moments = ev.moments.merge(&m);
                ev.objective += w * sq;
                if is_task {
                    ev.task_sq += sq;
                    ev.task_pairs += kept.len();
                } else {
                    ev.main_sq += sq;
                    ev.main_pairs += kept.len();
                }
            }
        }
        ev
    }
}

/// One start's state.
#[derive(Clone)]
struct Run {
    transform: Similarity,
    eval: Evaluation,
    residuals: Vec<f64>,
    history: Vec<Similarity>,
    iterations: usize,
    converged: bool,
}

impl Run {
    fn start(
        problem: &Problem,
        t: Similarity,
        iterations: usize,
        tol: f64,
    ) -> Result<Self, GeomError> {
        let eval = problem.evaluate(&t);
        let run = Self {
            transform: t,
            residuals: vec![eval.objective],
            history: vec![t],
            eval,
            iterations: 0,
            converged: false,
        };
        run.resume(problem, iterations, tol)
    }

    /// Iterates until `max_iterations` in total or convergence.
    fn resume(
        mut self,
        problem: &Problem,
        max_iterations: usize,
        tol: f64,
    ) -> Result<Self, GeomError> {
        while !self.converged && self.iterations < max_iterations {
            let prev = self.eval.objective;
            if prev.is_nan() || prev <= 0.0 {
                // An exact fit: nothing left to improve.
                self.converged = true;
                break;
            }
            let t = match self.eval.moments.solve(problem.with_scale) {
                Ok(t) => t,
                // Degenerate pairs after some progress: keep the last good state.
                Err(e) if self.iterations > 0 => {
                    debug!(error = %e, iterations = self.iterations, "ICP start stopped");
                    break;
                }
                Err(e) => return Err(e),
            };
            let eval = problem.evaluate(&t);
            self.iterations += 1;
            self.converged = ((prev - eval.objective) / prev).abs() < tol;
            self.residuals.push(eval.objective);
            self.history.push(t);
            self.transform = t;
            self.eval = eval;
        }
        Ok(self)
    }
}

fn objective(r: &Result<Run, GeomError>) -> f64 {
    r.as_ref().map_or(f64::INFINITY, |r| r.eval.objective)
}

/// A correspondence: source index, target index, squared distance at the current transform.
#[derive(Clone, Copy)]
struct Pair {
    source: u32,
    target: u32,
    dist2: f64,
}

/// Nearest-neighbour pairs under `t`: from the transformed source into the target tree, or
/// from the target, mapped back by `t⁻¹`, into the source tree (a similarity preserves
/// nearest neighbours, so the source tree is built once and never re-built).
fn correspondences(
    set: &PairSet,
    t: &Similarity,
    inv: &Similarity,
    from_source: bool,
) -> Vec<Pair> {
    let (queries, tree) = if from_source {
        (t.apply_all(&set.source.points), &set.target.tree)
    } else {
        (inv.apply_all(&set.target.points), &set.source.tree)
    };
    let Some(nn) = tree.nearest_all(&queries) else {
        return Vec::new();
    };
    nn.par_iter()
        .enumerate()
        .map(|(q, n)| {
            let (s, g) = if from_source {
                (q, n.index)
            } else {
                (n.index, q)
            };
            // Exact f64 residual in target units.
            let p = t.apply_f64(set.source.points[s].map(f64::from));
            let d = set.target.points[g];
            let dist2 = (0..3).map(|k| (f64::from(d[k]) - p[k]).powi(2)).sum();
            Pair {
                source: s as u32,
                target: g as u32,
                dist2,
            }
        })
        .collect()
}

/// The closest `⌈ρ n⌉` pairs (at least 3), in their original order.
fn trim(pairs: Vec<Pair>, rho: f64) -> Vec<Pair> {
    if rho >= 1.0 || pairs.len() <= 3 {
        return pairs;
    }
    let keep = ((rho * pairs.len() as f64).ceil() as usize).clamp(3, pairs.len());
    let mut order: Vec<usize> = (0..pairs.len()).collect();
    // Ties broken by index: deterministic.
    order.select_nth_unstable_by(keep - 1, |&a, &b| {
        pairs[a].dist2.total_cmp(&pairs[b].dist2).then(a.cmp(&b))
    });
    let mut chosen = order[..keep].to_vec();
    chosen.sort_unstable();
    chosen.iter().map(|&i| pairs[i]).collect()
}

/// Moments of the pairs with weight `w` each, and the plain sum of their squared distances.
fn accumulate(set: &PairSet, pairs: &[Pair], w: f64) -> (PairMoments, f64) {
    let parts: Vec<(PairMoments, f64)> = pairs
        .par_chunks(CHUNK)
        .map(|chunk| {
            let mut m = PairMoments::default();
            let mut sq = 0.0;
            for p in chunk {
                let s = set.source.points[p.source as usize].map(f64::from);
                let d = set.target.points[p.target as usize].map(f64::from);
                m.add(s, d, w);
                sq += p.dist2;
            }
            (m, sq)
        })
        .collect();
    parts
        .iter()
        .fold((PairMoments::default(), 0.0), |(m, s), (pm, ps)| {
            (m.merge(pm), s + ps)
        })
}

/// The proper signed permutation matrices: the 4 sign flips of the identity permutation
/// first, then (with `permutations`) the 20 others — the rotation group of the cube.
fn axis_maps(permutations: bool) -> Vec<Matrix3<f64>> {
    const PERMS: [[usize; 3]; 6] = [
        [0, 1, 2],
        [0, 2, 1],
        [1, 0, 2],
        [1, 2, 0],
        [2, 0, 1],
        [2, 1, 0],
    ];
    let mut out = Vec::new();
    for perm in &PERMS[..if permutations { 6 } else { 1 }] {
        for signs in 0..8u8 {
            let mut m = Matrix3::zeros();
            for (row, &col) in perm.iter().enumerate() {
                m[(row, col)] = if signs & (1 << row) == 0 { 1.0 } else { -1.0 };
            }
            if m.determinant() > 0.0 {
                out.push(m);
            }
        }
    }
    out
}

/// The masked points (`points` already centred).
fn task_subset(
    points: &[[f32; 3]],
    mask: &[bool],
    name: &'static str,
) -> Result<Vec<[f32; 3]>, GeomError> {
    if mask.len() != points.len() {
        return Err(GeomError::InvalidParameter {
            name,
            detail: format!("{} flags for {} points", mask.len(), points.len()),
        });
    }
    let sel: Vec<[f32; 3]> = points
        .iter()
        .zip(mask)
        .filter_map(|(p, &m)| m.then_some(*p))
        .collect();
    if sel.is_empty() {
        return Err(GeomError::InvalidParameter {
            name,
            detail: "the task region is empty but w_task > 0".into(),
        });
    }
    Ok(sel)
}

/// At most `limit` points, evenly strided (all of them when there are no more).
fn subsample(points: &[[f32; 3]], limit: usize) -> Vec<[f32; 3]> {
    if points.len() <= limit {
        return points.to_vec();
    }
    (0..limit)
        .map(|i| points[i * points.len() / limit])
        .collect()
}

fn check_cloud(what: &'static str, points: &[[f32; 3]]) -> Result<PrincipalFrame, GeomError> {
    if points.len() < 4 {
        return Err(GeomError::TooFewPoints {
            what,
            needed: 4,
            got: points.len(),
        });
    }
    if let Some(i) = points.iter().position(|p| !p.iter().all(|x| x.is_finite())) {
        return Err(GeomError::InvalidParameter {
            name: what,
            detail: format!("point {i} has a non-finite coordinate"),
        });
    }
    let frame = PrincipalFrame::of(points)?;
    if frame.is_collinear(COLLINEAR_REL) {
        return Err(GeomError::Degenerate {
            what,
            detail:
                "the points are collinear or coincide; a rotation about their line is undetermined"
                    .into(),
        });
    }
    Ok(frame)
}

fn check_params(p: &IcpParams) -> Result<(), GeomError> {
    let bad =
        |name: &'static str, detail: String| Err(GeomError::InvalidParameter { name, detail });
    if !(p.tolerance >= 0.0 && p.tolerance.is_finite()) {
        return bad(
            "tolerance",
            format!("must be finite and ≥ 0, got {}", p.tolerance),
        );
    }
    if !(p.w_task >= 0.0 && p.w_task.is_finite()) {
        return bad(
            "w_task",
            format!("must be finite and ≥ 0, got {}", p.w_task),
        );
    }
    if !(p.trim_fraction > 0.0 && p.trim_fraction <= 1.0) {
        return bad(
            "trim_fraction",
            format!("must be in (0, 1], got {}", p.trim_fraction),
        );
    }
    if p.multi_start && p.keep_starts == 0 {
        return bad("keep_starts", "must be ≥ 1 with multi_start".into());
    }
    if p.multi_start && p.probe_points < 4 {
        return bad(
            "probe_points",
            format!("must be ≥ 4, got {}", p.probe_points),
        );
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cube_rotation_group() {
        assert_eq!(axis_maps(false).len(), 4);
        let all = axis_maps(true);
        assert_eq!(all.len(), 24);
        for (i, a) in all.iter().enumerate() {
            assert!((a.determinant() - 1.0).abs() < 1e-12);
            for b in &all[..i] {
                assert!((a - b).norm() > 0.5);
            }
        }
        assert_eq!(all[0], Matrix3::identity());
    }

    #[test]
    fn trim_keeps_closest() {
        let pairs: Vec<Pair> = [5.0, 1.0, 3.0, 2.0, 4.0, 0.5]
            .iter()
            .enumerate()
            .map(|(i, &d)| Pair {
                source: i as u32,
                target: 0,
                dist2: d,
            })
            .collect();
        let kept = trim(pairs, 0.5);
        let idx: Vec<u32> = kept.iter().map(|p| p.source).collect();
        assert_eq!(idx, vec![1, 3, 5]);
    }
}
