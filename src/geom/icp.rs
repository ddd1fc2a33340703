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
//! point-to-point ICP (as `Open3D`'s `registration_icp`), right when the *source* is the
//! part. With a scale, source → target pairs onto a partial target are ill-posed: the
//! objective is not scale-invariant in that direction, and shrinking the whole source onto
//! one patch drives it to zero. A run whose transformed source shrinks below
//! [`COLLAPSE_RATIO`] of the target's size is stopped and reported as
//! [`GeomError::Degenerate`] instead of returning a scale of 1e-17.
//!
//! **Task weighting.** With [`TaskMasks`], a second set of pairs between the task subsets
//! (neighbours searched within the subsets only, same directions) enters the same solve
//! with total weight `w_task` — each set's pairs are weighted by `1 / pairs`, so the
//! objective is exactly `CD + w_task · CD_task` in the chosen directions.
//!
//! **Starts.** ICP is local; with `multi_start` it starts from the identity rotation and from
//! every proper rotation mapping the source's principal axes onto the target's (4 sign
//! choices, or all 24 axis permutations). Each rotation is placed in up to three ways
//! ([`Placement`]): centroids aligned with the scale set to the ratio of the clouds' RMS
//! radii, and — for a single-view target — twice on the *visible side*. A single view's
//! centroid lies ~0.3 radii in front of the complete shape's and its RMS radius is 5–25 %
//! smaller, so the centroid placement starts the partial surface inside the shape, where
//! ICP settles 3–10° and several per cent off. A depth scan is flattest along its viewing
//! direction, so the target's least-variance axis `±e₃` is taken as the camera direction;
//! for each sign the part of the rotated source a distant camera there would see is found
//! with a coarse z-buffer, and its centroid and RMS radius (not the whole source's) are
//! matched to the target's. Every start is probed for a few iterations on subsampled
//! clouds (in parallel), the best few get a short run at full resolution, and the best of
//! those runs to convergence.
//!
//! **Point-to-plane refinement.** Between two independent samplings of one surface the
//! point-to-point chamfer minimiser is itself off: a target point's nearest source sample
//! lies about half the sampling spacing away along the surface, and shrinking the source
//! shrinks that spacing, which biases the scale low by roughly (spacing / radius)² — 1–4 %
//! for a 2048-point source against a single view. So by default ([`IcpParams::plane_iterations`])
//! the point-to-point result is refined by Gauss–Newton steps on the point-to-plane form
//! of the same one-sided objective, `Σ (n_p · (tr(k p) − q))²` with `n_p` the source's
//! normal (PCA of its [`IcpParams::normal_neighbours`] nearest neighbours): the distance to
//! the generated *surface* rather than to its samples. Those iterations are reported
//! separately ([`IcpResult::refinement`]); `plane_iterations = 0` returns the plain Eq. 1
//! (point-to-point) minimiser.
//!
//! **Accuracy.** Complete shapes aligned onto single-view scans (1 mm noise, 10 %
//! occlusion, 2048 points) of the test meshes, from random similarities: see
//! `tests/icp_scans.rs` for the table. Between complete clouds of 8192 points: scale within
//! 0.3 % and rotation within 0.35°.

use nalgebra::{Matrix3, Rotation3, SMatrix, SVector, Vector3};
use std::sync::Arc;

use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use tracing::debug;

use super::GeomError;
use super::kdtree::KdTree;
use super::normals::plane_normal;
use super::pca::PrincipalFrame;
use super::viewpoint::fibonacci_sphere;
use super::umeyama::{PairMoments, Similarity};

/// Which nearest-neighbour directions make the correspondences (see the module docs).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Pairing {
    /// Each transformed source point to its nearest target point (classic ICP). With
    /// `with_scale` only for a source that is the part: onto a partial target the scale
    /// collapses (reported as [`GeomError::Degenerate`]).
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
    /// Full-resolution point-to-point iterations at most (default 100; point-to-point ICP
    /// crawls along near-symmetries such as a cup turning about its axis).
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
    /// With `multi_start`, also start from view hypotheses ([`Placement::View`]; default
    /// true): what a single-view target needs.
    pub view_starts: bool,
    /// With `view_starts`, how many view hypotheses (of up to 336) are probed: the best
    /// by their objective as placed (default 24).
    pub view_keep: usize,
    /// For a single-view target with [`Pairing::TargetToSource`]: the weight of the
    /// visible-source term in the point-to-point objective (default 1; 0 turns it off).
    pub visible_weight: f64,
    /// With `multi_start`, iterations of each probe, and of each finalist's short run at full
    /// resolution (default 8).
    pub probe_iterations: usize,
    /// With `multi_start`, starts are probed on evenly strided subsets of at most this many
    /// points per cloud (default 256): ranking starts needs no full resolution.
    pub probe_points: usize,
    /// With `multi_start`, how many of the probed starts settle for `settle_iterations`
    /// more at probe resolution (default 8).
    pub keep_starts: usize,
    /// With `multi_start`, iterations of the settling runs (default 24: point-to-point
    /// ICP takes that long to turn a mug about its axis until the handle matches).
    pub settle_iterations: usize,
    /// With `multi_start`, how many settled starts run to convergence at full resolution;
    /// the best of them (by the objective) is refined (default 2).
    pub final_starts: usize,
    /// Point-to-plane iterations refining the point-to-point result (default 10; 0 turns
    /// the refinement off). Each stops early at `tolerance` or when a step would increase
    /// the point-to-plane objective.
    pub plane_iterations: usize,
    /// Neighbours of each source point (itself included) whose PCA gives its normal and to
    /// which its local quadric is fitted for the refinement (default 12, at least 6).
    pub normal_neighbours: usize,
}

impl Default for IcpParams {
    fn default() -> Self {
        Self {
            max_iterations: 10,
            tolerance: 1e-6,
            with_scale: true,
            w_task: 1.0,
            trim_fraction: 1.0,
            pairing: Pairing::TargetToSource,
            multi_start: true,
            axis_permutations: true,
            view_starts: true,
            view_keep: 16,
            visible_weight: 1.0,
            probe_iterations: 5,
            probe_points: 128,
            keep_starts: 6,
            settle_iterations: 8,
            final_starts: 1,
            plane_iterations: 10,
            normal_neighbours: 12,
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

/// How a start places the source on the target (see the module docs).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Placement {
    /// The transform given to [`icp_from`].
    Given,
    /// A principal-frame rotation, centroids aligned, scale the ratio of the clouds' RMS
    /// radii.
    Centroids,
    /// A view hypothesis: the source's part visible from one direction matched to the
    /// target seen along its viewing axis (rotation, centroids, RMS radii).
    View,
}

/// The outcome of [`icp`] / [`icp_from`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct IcpResult {
    /// The similarity taking source points onto the target: `tr(k ·)` of Eq. 1 (after the
    /// point-to-plane refinement, when it ran).
    pub transform: Similarity,
    /// Root-mean-square distance of the (kept) whole-shape point-to-point pairs at
    /// `transform`, in target units.
    pub rmse: f64,
    /// RMS distance of the kept task-region pairs at `transform`, when masks were given.
    pub task_rmse: Option<f64>,
    /// Point-to-point objective (Eq. 1) of the winning start at full resolution, one value
    /// per transform: `residuals[0]` where the full-resolution iterations began (the start
    /// itself, or the end of its probe with `multi_start`), `residuals[i]` after iteration
    /// `i` (so `iterations + 1` values); non-increasing up to rounding.
    pub residuals: Vec<f64>,
    /// The winning start's transform at each entry of `residuals` (for the `icp_iter`
    /// timeline).
    pub history: Vec<Similarity>,
    /// Full-resolution point-to-point iterations the winning start ran.
    pub iterations: usize,
    /// Iterations of its probe before that (0 without `multi_start`).
    pub probe_iterations: usize,
    /// Which rotation won: 0 the identity (or the given transform), then the
    /// principal-frame starts (1–4 the sign flips, 5–24 the other axis permutations).
    pub start_index: usize,
    /// How that start placed the source.
    pub placement: Placement,
    /// Number of starts tried (rotations × placements).
    pub starts: usize,
    /// Whether the winning start's point-to-point run met the tolerance before
    /// `max_iterations`.
    pub converged: bool,
    /// The point-to-plane refinement that followed, unless `plane_iterations = 0`.
    pub refinement: Option<Refinement>,
}

/// The point-to-plane refinement of an [`IcpResult`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Refinement {
    /// Point-to-plane objective (the weighted mean of squared distances to the source's
    /// tangent planes, task term included) at the last point-to-point transform, then after
    /// each accepted step (`iterations + 1` values, non-increasing).
    pub residuals: Vec<f64>,
    /// The transform at each entry of `residuals`; the last is [`IcpResult::transform`].
    pub history: Vec<Similarity>,
    /// Accepted steps.
    pub iterations: usize,
    /// Whether it stopped at the tolerance (or on a step that would not decrease the
    /// objective) rather than at `plane_iterations`.
    pub converged: bool,
}

/// Below this ratio of the transformed source's RMS radius to the target's, a run counts as
/// collapsed (see [`Pairing::SourceToTarget`]): a genuine alignment of a part onto a whole
/// is rarely smaller than a tenth of it, and a collapse passes any threshold on its way to
/// zero.
pub const COLLAPSE_RATIO: f64 = 0.01;

/// Aligns `source` onto `target` from automatic starts (see [`IcpParams::multi_start`]).
///
/// # Errors
/// [`GeomError::TooFewPoints`] for clouds under 4 points; [`GeomError::Degenerate`] for a
/// collinear (or coincident) cloud, when the correspondences of every start degenerate, or
/// when every start's scale collapses ([`COLLAPSE_RATIO`]);
/// [`GeomError::InvalidParameter`] for parameters out of range, non-finite points, masks of
/// the wrong length, or an empty task region with `w_task > 0`.
///
/// Coplanar clouds are accepted (a planar patch is a legitimate partial input), but their
/// principal frames leave the normal's sign to the starts.
///
/// # Performance
/// 2048 against 2048 points with the defaults (75 starts): see the `icp/multi_start`
/// criterion bench.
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
/// ignored). With `tolerance = 0` and `plane_iterations = 0` this runs exactly
/// `max_iterations` iterations, like `Open3D`'s `registration_icp` with
/// `TransformationEstimationPointToPoint(with_scaling)` and [`Pairing::SourceToTarget`].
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
    let start = Start {
        transform: local,
        rotation: 0,
        placement: Placement::Given,
    };
    alignment.run(&[start], &params)
}

/// Fixed pairs per parallel chunk: the moments are summed chunk by chunk in order, so the
/// result does not depend on how rayon splits the work (or whether it runs at all).
const CHUNK: usize = 4096;

/// Queries below which a correspondence search runs on the calling thread: probes are
/// already run in parallel, one per thread, and the results are the same either way.
const PARALLEL_MIN: usize = 1024;

/// Variance ratio below which a cloud counts as collinear.
const COLLINEAR_REL: f64 = 1e-10;

/// At most this many source points go into the visibility z-buffer of the view starts.
const VISIBILITY_POINTS: usize = 4096;

/// The z-buffer cell, in mean nearest-neighbour distances of the source: about two sample
/// spacings, so that each cell holds a few front points.
const VISIBILITY_CELL: f64 = 4.0;

/// One cloud (centred), the kd-tree on it and, for the refinement, the local surface at
/// each point.
struct Indexed {
    points: Vec<[f32; 3]>,
    tree: KdTree,
    jets: Option<Vec<Jet>>,
}

impl Indexed {
    fn new(points: Vec<[f32; 3]>, jets: Option<Vec<Jet>>) -> Self {
        let tree = KdTree::new(&points);
        Self { points, tree, jets }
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
    /// The same clouds with at most `probe_points` queries per direction, for probing.
    coarse: Problem,
    /// The target's viewing axis when it is a single view.
    view: Option<TargetView>,
}

/// Centred clouds and their trees: one objective.
#[derive(Clone)]
struct Problem {
    main: Arc<PairSet>,
    task: Option<Arc<PairSet>>,
    /// Query points per correspondence direction at most (evenly strided; the trees keep
    /// every point, so a probe's nearest neighbours are as close as at full resolution).
    queries: usize,
    pairing: Pairing,
    trim: f64,
    with_scale: bool,
    /// RMS radius of the target (centred): the reference of the collapse test.
    target_radius: f64,
    /// RMS radius of the source (centred).
    source_radius: f64,
    /// For a single-view target: the visible-source term.
    visible: Option<VisibleTerm>,
}

/// The source → target pairs of a single-view target's objective: from the part of the
/// transformed source a camera on the target's side would see.
#[derive(Clone, Copy)]
struct VisibleTerm {
    /// The target's viewing axis (unsigned).
    axis: Vector3<f64>,
    /// The z-buffer cell in source units.
    cell: f64,
    /// The weight of the term (the target → source term weighs 1).
    weight: f64,
}

/// Share of the visible source pairs kept (the closest): the scanner's occluder and
/// grazing surfaces leave seen-looking source points without target points.
const VISIBLE_TRIM: f64 = 0.8;

/// Source points in the visible term's z-buffer per query at most.
const VISIBLE_SUBSET: usize = 4;

/// Depth below a z-buffer cell's front, in cells, within which a point counts as seen.
const VISIBLE_DEPTH: f64 = 0.5;

/// A starting transform (centred frames) and where it came from.
#[derive(Clone, Copy)]
struct Start {
    transform: Similarity,
    rotation: usize,
    placement: Placement,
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
        let jets = (params.plane_iterations > 0).then(|| fit_jets(&src, params.normal_neighbours));
        let task = match task {
            Some(m) if params.w_task > 0.0 => Some((
                task_subset(&src, m.source, "task.source")?,
                task_subset(&tgt, m.target, "task.target")?,
                jets.as_ref()
                    .map(|j| task_subset(j, m.source, "task.source"))
                    .transpose()?,
            )),
            _ => None,
        };
        let pair_set = |s: Vec<[f32; 3]>, t: Vec<[f32; 3]>, jets: Option<Vec<Jet>>, weight: f64| {
            let (source, target) =
                rayon::join(|| Indexed::new(s, jets), || Indexed::new(t, None));
            Arc::new(PairSet {
                source,
                target,
                weight,
            })
        };
        let main = pair_set(src, tgt, jets, 1.0);
        let task = task.map(|(s, t, j)| pair_set(s, t, j, params.w_task));
        // A single-view target (see `SINGLE_VIEW_HIDDEN`): view starts and, with target →
        // source pairs, the visible-source term.
        let view = (params.view_starts || params.visible_weight > 0.0)
            .then(|| target_view(&main.target))
            .filter(|v| v.hidden_share < SINGLE_VIEW_HIDDEN);
        let visible = view
            .as_ref()
            .filter(|_| params.visible_weight > 0.0 && params.pairing == Pairing::TargetToSource)
            .map(|v| VisibleTerm {
                axis: v.axis,
                cell: VISIBILITY_CELL * mean_spacing(&main.source.points, &main.source.tree),
                weight: params.visible_weight,
            });
        let problem = |queries: usize| Problem {
            main: Arc::clone(&main),
            task: task.as_ref().map(Arc::clone),
            queries,
            pairing: params.pairing,
            trim: params.trim_fraction,
            with_scale: params.with_scale,
            target_radius: target_frame.rms_radius,
            source_radius: source_frame.rms_radius,
            visible,
        };
        Ok(Self {
            source_centroid: cs,
            target_centroid: ct,
            source_frame,
            target_frame,
            fine: problem(usize::MAX),
            coarse: problem(params.probe_points),
            view,
        })
    }

    /// Starting transforms in the centred frames: the identity with centroids aligned, then
    /// with `multi_start` the view hypotheses for a single-view target (with `view_starts`)
    /// or else the principal-frame rotations.
    fn starts(&self, params: &IcpParams) -> Vec<Start> {
        let rms_scale = if params.with_scale && self.source_frame.rms_radius > 0.0 {
            self.target_frame.rms_radius / self.source_frame.rms_radius
        } else {
            1.0
        };
        let zero = Vector3::zeros();
        let centred = |i: usize, r: &Matrix3<f64>| Start {
            transform: Similarity::from_parts(rms_scale, r, &zero),
            rotation: i,
            placement: Placement::Centroids,
        };
        let mut starts = vec![centred(0, &Matrix3::identity())];
        if !params.multi_start {
            return starts;
        }
        if let Some(view) = self.view.as_ref().filter(|_| params.view_starts) {
            let views = self.view_starts(view, params);
            starts.extend(views.into_iter().enumerate().map(|(k, s)| Start {
                rotation: 1 + k,
                ..s
            }));
        } else {
            let (es, et) = (&self.source_frame.axes, &self.target_frame.axes);
            for m in axis_maps(params.axis_permutations) {
                // Source frame coordinates `E_s p`, mapped by `M`, back out by `E_tᵀ`.
                let r = et.transpose() * m * es;
                starts.push(centred(starts.len(), &r));
            }
        }
        starts
    }

    /// The view hypotheses (see the module docs), best [`IcpParams::view_keep`] by their
    /// objective on the probe clouds.
    fn view_starts(&self, view: &TargetView, params: &IcpParams) -> Vec<Start> {
        let target = &self.fine.main.target.points;
        let v = view.axis;
        let Some(tm) = Moments::of(target.iter().map(|p| vec3(p))) else {
            return Vec::new();
        };
        let source = subsample(&self.fine.main.source.points, VISIBILITY_POINTS);
        let cell = VISIBILITY_CELL
            * if source.len() == self.fine.main.source.points.len() {
                mean_spacing(&source, &self.fine.main.source.tree)
            } else {
                mean_spacing(&source, &KdTree::new(&source))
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
                        rotation: 8 * j + 4 * s + l,
                        placement: Placement::View,
                    });
                }
            }
        }
        // Keep the best few by their objective as placed, on fewer queries still.
        let probe = Problem {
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

    /// With several starts: probes each (in parallel, at probe resolution), lets the best
    /// `keep_starts` settle for `settle_iterations` more, runs the best `final_starts` of
    /// those at full resolution to convergence, and refines the best of them. Returns the
    /// winner in the original frames.
    fn run(&self, starts: &[Start], params: &IcpParams) -> Result<IcpResult, GeomError> {
        let (tol, max_it) = (params.tolerance, params.max_iterations);
        let finals: Vec<Finalist> = if starts.len() > 1 {
            self.finalists(starts, params)?
        } else {
            starts
                .iter()
                .map(|s| Finalist {
                    start: *s,
                    probe_iterations: 0,
                    run: Ok(Run::initial(&self.fine, s.transform)),
                })
                .collect()
        };
        // Each finalist to convergence at full resolution, then refined; the winner has the
        // lowest objective (Eq. 1, point-to-point) at its final transform.
        let done: Vec<Result<Done, GeomError>> = finals
            .into_par_iter()
            .map(|f| {
                let run = f.run?.restart(&self.fine, max_it, tol)?;
                let refinement = (params.plane_iterations > 0)
                    .then(|| refine(&self.fine, run.transform, params.plane_iterations, tol));
                let (transform, eval) = match &refinement {
                    Some(r) => {
                        let t = *r.history.last().unwrap_or(&run.transform);
                        (t, self.fine.evaluate(&t))
                    }
                    None => (run.transform, run.eval.clone()),
                };
                Ok(Done {
                    start: f.start,
                    probe_iterations: f.probe_iterations,
                    run,
                    refinement,
                    transform,
                    eval,
                })
            })
            .collect();
        for d in done.iter().flatten() {
            debug!(
                start = d.start.rotation,
                objective = d.eval.objective,
                scale = d.transform.scale,
                "ICP finalist"
            );
        }
        let best = done
            .iter()
            .enumerate()
            .filter_map(|(k, d)| d.as_ref().ok().map(|d| (k, d)))
            .min_by(|(_, a), (_, b)| {
                a.eval
                    .objective
                    .total_cmp(&b.eval.objective)
                    .then(a.start.rotation.cmp(&b.start.rotation))
            })
            .map(|(k, _)| k);
        let mut done = done;
        let Some(best) = best else {
            return Err(done
                .into_iter()
                .find_map(Result::err)
                .unwrap_or(GeomError::Degenerate {
                    what: "ICP",
                    detail: "no start".into(),
                }));
        };
        let Done {
            start,
            probe_iterations,
            run,
            refinement,
            transform,
            eval,
        } = done.swap_remove(best)?;
        debug!(
            start = start.rotation,
            placement = ?start.placement,
            objective = run.eval.objective,
            iterations = run.iterations,
            converged = run.converged,
            plane_iterations = refinement.as_ref().map_or(0, |r| r.iterations),
            "ICP result"
        );
        let to_world = |t: &Similarity| {
            Similarity::translation(self.target_centroid)
                .compose(t)
                .compose(&Similarity::translation(self.source_centroid.map(|x| -x)))
        };
        Ok(IcpResult {
            transform: to_world(&transform),
            rmse: (eval.main_sq / eval.main_pairs.max(1) as f64).sqrt(),
            task_rmse: self
                .fine
                .task
                .as_ref()
                .map(|_| (eval.task_sq / eval.task_pairs.max(1) as f64).sqrt()),
            residuals: run.residuals,
            history: run.history.iter().map(to_world).collect(),
            iterations: run.iterations,
            probe_iterations,
            start_index: start.rotation,
            placement: start.placement,
            starts: starts.len(),
            converged: run.converged,
            refinement: refinement.map(|r| Refinement {
                history: r.history.iter().map(to_world).collect(),
                ..r
            }),
        })
    }

    /// Probes every start, lets the best `keep_starts` settle, and returns the best
    /// `final_starts` (still at probe resolution).
    fn finalists(&self, starts: &[Start], params: &IcpParams) -> Result<Vec<Finalist>, GeomError> {
        let tol = params.tolerance;
        let probe = &self.coarse;
        let probed: Vec<Result<Run, GeomError>> = starts
            .par_iter()
            .map(|s| Run::start(probe, s.transform, params.probe_iterations, tol))
            .collect();
        for (s, r) in starts.iter().zip(&probed) {
            match r {
                Ok(run) => debug!(
                    start = s.rotation,
                    placement = ?s.placement,
                    objective = run.eval.objective,
                    scale = run.transform.scale,
                    "ICP probe"
                ),
                Err(e) => {
                    debug!(start = s.rotation, placement = ?s.placement, error = %e, "ICP probe failed");
                }
            }
        }
        let best = |runs: &[Result<Run, GeomError>], keep: usize| -> Vec<usize> {
            let mut order: Vec<usize> = (0..runs.len()).filter(|&i| runs[i].is_ok()).collect();
            order.sort_by(|&a, &b| {
                objective(&runs[a])
                    .total_cmp(&objective(&runs[b]))
                    .then(a.cmp(&b))
            });
            order.truncate(keep);
            order
        };
        let kept = best(&probed, params.keep_starts);
        if kept.is_empty() {
            return Err(first_error(probed));
        }
        let settle = params.probe_iterations + params.settle_iterations;
        // Settling: more point-to-point iterations, then the point-to-plane refinement (at
        // probe resolution), which leaves local minima of the point-to-point objective such
        // as a mug tilted a few degrees with its handle off. Ranked by the point-to-point
        // objective where each ends.
        let settled: Vec<(usize, Result<Run, GeomError>)> = kept
            .par_iter()
            .map(|&i| {
                let run = probed[i].clone().and_then(|r| r.resume(probe, settle, tol));
                let run = run.map(|r| {
                    if params.plane_iterations == 0 {
                        return r;
                    }
                    let refined = refine(probe, r.transform, params.plane_iterations, tol);
                    let t = *refined.history.last().unwrap_or(&r.transform);
                    Run {
                        transform: t,
                        eval: probe.evaluate(&t),
                        ..r
                    }
                });
                (i, run)
            })
            .collect();
        let runs: Vec<Result<Run, GeomError>> = settled.iter().map(|(_, r)| r.clone()).collect();
        let order = best(&runs, params.final_starts);
        Ok(order
            .iter()
            .map(|&k| {
                let (i, run) = settled[k].clone();
                Finalist {
                    start: starts[i],
                    probe_iterations: run.as_ref().map_or(0, |r| r.iterations),
                    run,
                }
            })
            .collect())
    }
}

/// The target's viewing axis and how much of it a camera along that axis would not see.
fn target_view(target: &Indexed) -> TargetView {
    let points = &target.points;
    let cell = VISIBILITY_CELL * mean_spacing(points, &target.tree);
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

fn vec3(p: &[f32; 3]) -> Vector3<f64> {
    Vector3::new(f64::from(p[0]), f64::from(p[1]), f64::from(p[2]))
}

/// Mean distance to the nearest other point, over at most 256 strided points.
fn mean_spacing(points: &[[f32; 3]], tree: &KdTree) -> f64 {
    let probe = subsample(points, 256);
    probe
        .iter()
        .map(|p| tree.knn(p, 2).get(1).map_or(0.0, |n| f64::from(n.dist2).sqrt()))
        .sum::<f64>()
        / probe.len().max(1) as f64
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
struct TargetView {
    axis: Vector3<f64>,
    hidden_share: f64,
}

/// A target with fewer of its points hidden along its best axis counts as a single view
/// (measured: 0–39 % for 50 scanner views of the test meshes, the most for a mug seen into
/// its opening; 53–71 % for complete clouds and two-thirds cuts).
const SINGLE_VIEW_HIDDEN: f64 = 0.45;

/// Minor/major variance ratio above which a silhouette counts as round.
const ROUND_SILHOUETTE: f64 = 0.6;

/// Target queries that score each view hypothesis as placed.
const SCORE_QUERIES: usize = 48;

/// Directions in the source frame a view hypothesis is made for (spread by the
/// Fibonacci spiral: neighbours about 30° apart).
const VIEW_DIRECTIONS: usize = 42;

/// An orthographic depth buffer of points along a direction: square cells across it, the
/// frontmost depth per cell.
///
/// Hand-written rather than [`super::hpr`]: it runs for dozens of directions per
/// alignment, and a coarse depth buffer answers "which points face this way" in O(n)
/// without a convex hull.
struct DepthGrid {
    /// Depth of each point along the direction (larger: nearer the camera).
    depth: Vec<f64>,
    /// Cell of each point.
    cell: Vec<usize>,
    /// Frontmost depth per cell.
    front: Vec<f64>,
}

impl DepthGrid {
    fn new(points: &[[f32; 3]], u: &Vector3<f64>, cell: f64) -> Self {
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
    for k in 0..6 {
        let phi = k as f64 * std::f64::consts::FRAC_PI_3;
        local.push((coarse + step * (a * phi.cos() + b * phi.sin())).normalize());
    }
    best(&local)
}

/// Target points the viewing-axis search runs on at most.
const VIEW_SEARCH_POINTS: usize = 512;

/// Directions (over a hemisphere) searched for a scan's viewing axis.
const VIEW_SEARCH: usize = 64;

/// The source surface around one of its points to second order (an osculating jet,
/// Cazals & Pouget 2005): its height above the point's PCA tangent plane,
/// `h(u, v) = c₀ + c₁u + c₂v + ½(c₃u² + 2c₄uv + c₅v²)`, fitted by least squares to the
/// point's neighbours, in the frame `(e₁, e₂, n)`. The refinement measures a target point's
/// distance to this surface rather than to the tangent plane: the tangent plane of the
/// nearest *sample* misses a curved surface by `κℓ²/2` at the sample spacing ℓ, which
/// biases the scale of a sparse source and makes the objective jump whenever the nearest
/// sample changes.
#[derive(Debug, Clone, Copy)]
struct Jet {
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
        let h = c[0] + c[1] * u + c[2] * v + 0.5 * (c[3] * u * u + 2.0 * c[4] * u * v + c[5] * v * v);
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
fn fit_jets(points: &[[f32; 3]], k: usize) -> Vec<Jet> {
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

/// A finalist's full-resolution run and refinement.
struct Done {
    start: Start,
    probe_iterations: usize,
    run: Run,
    refinement: Option<Refinement>,
    /// The final transform and the objective there.
    transform: Similarity,
    eval: Evaluation,
}

/// A start that reached the last round.
struct Finalist {
    start: Start,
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
    /// The correspondence directions of the pairing (`true`: from the source).
    fn directions(&self) -> &'static [bool] {
        match self.pairing {
            Pairing::SourceToTarget => &[true],
            Pairing::TargetToSource => &[false],
            Pairing::Symmetric => &[true, false],
        }
    }

    /// The pair sets with whether each is the task set.
    fn sets(&self) -> impl Iterator<Item = (&PairSet, bool)> {
        std::iter::once((&*self.main, false)).chain(self.task.as_deref().map(|s| (s, true)))
    }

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
        for (set, is_task) in self.sets() {
            for &from_source in self.directions() {
                let pairs = correspondences(set, t, &inv, from_source, self.queries);
                let kept = trim(pairs, self.trim, |p| p.dist2);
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
        if let Some(vis) = &self.visible {
            let pairs = self.visible_pairs(vis, t);
            let kept = trim(pairs, VISIBLE_TRIM, |p| p.dist2);
            let w = vis.weight / kept.len().max(1) as f64;
            let (m, sq) = accumulate(&self.main, &kept, w);
            ev.moments = ev.moments.merge(&m);
            ev.objective += w * sq;
        }
        ev
    }

    /// Pairs from the transformed source points a camera on the target's side would see
    /// (a z-buffer along the target's viewing axis, signed towards the target's side of
    /// the transformed source's centroid) to their nearest target points.
    fn visible_pairs(&self, vis: &VisibleTerm, t: &Similarity) -> Vec<Pair> {
        let set = &self.main;
        let all = &set.source.points;
        // At probe resolution the z-buffer too takes an evenly strided subset (its cells
        // grown to hold as many points each).
        let n = all.len().min(self.queries.saturating_mul(VISIBLE_SUBSET));
        let index = |i: usize| if n == all.len() { i } else { i * all.len() / n };
        let moved: Vec<[f32; 3]> = (0..n).map(|i| t.apply(all[index(i)])).collect();
        // The centred source's centroid goes to t's translation; the target's is the origin.
        let side = if Vector3::from(t.translation).dot(&vis.axis) > 0.0 {
            -1.0
        } else {
            1.0
        };
        let cell = vis.cell * t.scale * (all.len() as f64 / n.max(1) as f64).sqrt();
        let grid = DepthGrid::new(&moved, &(vis.axis * side), cell);
        let visible: Vec<usize> = (0..n)
            .filter(|&i| grid.depth[i] >= grid.front[grid.cell[i]] - VISIBLE_DEPTH * cell)
            .collect();
        let (len, count) = (visible.len(), visible.len().min(self.queries));
        let pick = |i: usize| {
            if count == len {
                visible[i]
            } else {
                visible[i * len / count]
            }
        };
        let pair = |i: usize| {
            let k = pick(i);
            let s = index(k);
            let nb = set.target.tree.nearest(&moved[k])?;
            let y = t.apply_f64(all[s].map(f64::from));
            let d = set.target.points[nb.index];
            let dist2 = (0..3).map(|c| (f64::from(d[c]) - y[c]).powi(2)).sum();
            Some(Pair {
                source: s as u32,
                target: nb.index as u32,
                dist2,
            })
        };
        if count < PARALLEL_MIN {
            (0..count).filter_map(pair).collect()
        } else {
            (0..count).into_par_iter().filter_map(pair).collect()
        }
    }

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
            let source_point = |i: usize| Vector3::from(t.apply_f64(set.source.points[i].map(f64::from)));
            for &from_source in self.directions() {
                let pairs: Vec<PlanePair> = if from_source {
                    correspondences(set, t, &inv, true, self.queries)
                        .iter()
                        .map(|p| {
                            let y = source_point(p.source as usize);
                            let q = vec3(&set.target.points[p.target as usize]);
                            let (residual, m) = jets[p.source as usize].residual(&r, t.scale, &(q - y));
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

    /// Whether the transformed source has shrunk to nothing against the target.
    fn collapsed(&self, t: &Similarity) -> bool {
        t.scale * self.source_radius < COLLAPSE_RATIO * self.target_radius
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
    /// A run that has not iterated yet.
    fn initial(problem: &Problem, t: Similarity) -> Self {
        let eval = problem.evaluate(&t);
        Self {
            transform: t,
            residuals: vec![eval.objective],
            history: vec![t],
            eval,
            iterations: 0,
            converged: false,
        }
    }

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

    /// A fresh run on `problem` from where this one ended (its residual history starts
    /// there).
    fn restart(self, problem: &Problem, iterations: usize, tol: f64) -> Result<Self, GeomError> {
        Self::start(problem, self.transform, iterations, tol)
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
            if problem.collapsed(&t) {
                return Err(GeomError::Degenerate {
                    what: "ICP",
                    detail: format!(
                        "the scale collapsed to {:.3e} (the source shrank onto a patch of the \
                         target); source-to-target pairs with a scale need a complete target",
                        t.scale
                    ),
                });
            }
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
fn refine(problem: &Problem, t: Similarity, iterations: usize, tol: f64) -> Refinement {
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
        if prev <= 0.0 || (prev - f) / prev < tol {
            out.converged = true;
            break;
        }
    }
    out
}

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
    fn new(parts: &[(f64, Vector3<f64>, Vector3<f64>)], residual: f64, dist2: f64, task: bool) -> Self {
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
    let mut parts = [(0.0, Vector3::zeros(), Vector3::zeros()); BLEND];
    let (mut residual, mut total) = (0.0, 0.0);
    for (part, n) in parts.iter_mut().zip(&nb) {
        let w = if nb.len() < BLEND || far <= 0.0 {
            1.0
        } else {
            1.0 - f64::from(n.dist2) / far
        };
        let y = Vector3::from(t.apply_f64(set.source.points[n.index].map(f64::from)));
        let (rv, m) = jets[n.index].residual(r, t.scale, &(q - y));
        *part = (w, y, m);
        residual += w * rv;
        total += w;
    }
    if total <= 0.0 {
        return None;
    }
    let y = Vector3::from(t.apply_f64(set.source.points[first.index].map(f64::from)));
    let dist2 = (y - q).norm_squared();
    Some(PlanePair::new(&parts[..nb.len()], residual / total, dist2, task))
}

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
        let step = Similarity::from_parts(scale, rotation.matrix(), &Vector3::new(x[4], x[5], x[6]));
        let finite = step.scale.is_finite() && step.translation.iter().all(|v| v.is_finite());
        finite.then_some(step)
    }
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
    limit: usize,
) -> Vec<Pair> {
    let (queries, map, tree) = if from_source {
        (&set.source.points, t, &set.target.tree)
    } else {
        (&set.target.points, inv, &set.source.tree)
    };
    let pair = |q: usize| {
        let n = tree.nearest(&map.apply(queries[q]))?;
        let (s, g) = if from_source {
            (q, n.index)
        } else {
            (n.index, q)
        };
        // Exact f64 residual in target units.
        let y = t.apply_f64(set.source.points[s].map(f64::from));
        let d = set.target.points[g];
        let dist2 = (0..3).map(|k| (f64::from(d[k]) - y[k]).powi(2)).sum();
        Some(Pair {
            source: s as u32,
            target: g as u32,
            dist2,
        })
    };
    let (len, count) = (queries.len(), queries.len().min(limit));
    // Evenly strided queries when limited (all of them otherwise).
    let index = |i: usize| if count == len { i } else { i * len / count };
    if count < PARALLEL_MIN {
        (0..count).filter_map(|i| pair(index(i))).collect()
    } else {
        (0..count)
            .into_par_iter()
            .filter_map(|i| pair(index(i)))
            .collect()
    }
}

/// The closest `⌈ρ n⌉` pairs (at least 3) by `dist2`, in their original order.
fn trim<T: Copy>(pairs: Vec<T>, rho: f64, dist2: impl Fn(&T) -> f64) -> Vec<T> {
    if rho >= 1.0 || pairs.len() <= 3 {
        return pairs;
    }
    let keep = ((rho * pairs.len() as f64).ceil() as usize).clamp(3, pairs.len());
    let mut order: Vec<usize> = (0..pairs.len()).collect();
    // Ties broken by index: deterministic.
    order.select_nth_unstable_by(keep - 1, |&a, &b| {
        dist2(&pairs[a]).total_cmp(&dist2(&pairs[b])).then(a.cmp(&b))
    });
    let mut chosen = order[..keep].to_vec();
    chosen.sort_unstable();
    chosen.iter().map(|&i| pairs[i]).collect()
}

/// Moments of the pairs with weight `w` each, and the plain sum of their squared distances.
fn accumulate(set: &PairSet, pairs: &[Pair], w: f64) -> (PairMoments, f64) {
    let chunk = |chunk: &[Pair]| {
        let mut m = PairMoments::default();
        let mut sq = 0.0;
        for p in chunk {
            let s = set.source.points[p.source as usize].map(f64::from);
            let d = set.target.points[p.target as usize].map(f64::from);
            m.add(s, d, w);
            sq += p.dist2;
        }
        (m, sq)
    };
    let parts: Vec<(PairMoments, f64)> = if pairs.len() <= CHUNK {
        vec![chunk(pairs)]
    } else {
        pairs.par_chunks(CHUNK).map(chunk).collect()
    };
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
fn task_subset<T: Copy>(
    points: &[T],
    mask: &[bool],
    name: &'static str,
) -> Result<Vec<T>, GeomError> {
    if mask.len() != points.len() {
        return Err(GeomError::InvalidParameter {
            name,
            detail: format!("{} flags for {} points", mask.len(), points.len()),
        });
    }
    let sel: Vec<T> = points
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
fn subsample<T: Copy>(points: &[T], limit: usize) -> Vec<T> {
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
    if p.multi_start && p.final_starts == 0 {
        return bad("final_starts", "must be ≥ 1 with multi_start".into());
    }
    if p.plane_iterations > 0 && p.normal_neighbours < 6 {
        return bad(
            "normal_neighbours",
            format!(
                "a local quadric needs at least 6 neighbours, got {}",
                p.normal_neighbours
            ),
        );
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
        let kept = trim(pairs, 0.5, |p| p.dist2);
        let idx: Vec<u32> = kept.iter().map(|p| p.source).collect();
        assert_eq!(idx, vec![1, 3, 5]);
    }
}
