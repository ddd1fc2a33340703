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
//! which decreases the squared-distance (CD-ℓ2) form of the objective monotonically; a
//! point-to-plane refinement follows (below).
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
//! one patch drives it to zero (to 1e-17 before this was guarded). A single-view target
//! (see below) with this pairing and a scale is refused up front
//! ([`GeomError::InvalidParameter`] naming `pairing`); against any other target, a run
//! whose transformed source shrinks below [`COLLAPSE_RATIO`] of the target's size is
//! stopped and reported as [`GeomError::Degenerate`].
//!
//! **Single-view targets.** The one-sided chamfer does not mind a source that extends
//! beyond what the camera saw: against one view a larger mug whose bottom contains the
//! scanned bottom, or a shape tilted a few degrees with its handle off, are local minima
//! 1.1–2× the truth's objective that no start escaped. A target that is a depth scan —
//! fewer than 45 % of its points hidden behind others along its best axis — therefore gets,
//! with target → source pairs, a second term ([`IcpParams::visible_weight`]): the part of
//! the transformed source a camera on the target's side of it would see (an orthographic
//! z-buffer along that axis) paired to its nearest target points, the closest 80 % kept
//! (the scanner's occluder and grazing surfaces leave seen-looking source points without
//! scan points). That is the symmetric chamfer restricted to what one camera can see.
//!
//! **Task weighting.** With [`TaskMasks`], a second set of pairs between the task subsets
//! (neighbours searched within the subsets only, same directions) enters the same solve
//! with total weight `w_task` — each set's pairs are weighted by `1 / pairs`, so the
//! objective is exactly `CD + w_task · CD_task` in the chosen directions.
//!
//! **Starts.** ICP is local. With `multi_start` and a complete target, it starts from the
//! identity and from every proper rotation mapping the source's principal axes onto the
//! target's (4 sign choices, or all 24 axis permutations), centroids aligned and scale set
//! to the ratio of the clouds' RMS radii. Against a single view those starts fail: its
//! centroid lies ~0.3 radii in front of the complete shape's, its RMS radius is 5–25 %
//! smaller, and its principal axes are unrelated to the shape's. So a single view gets
//! *view hypotheses* instead ([`Placement::View`]): the target's viewing axis is the
//! direction along which it is most nearly a height field; for each of 42 directions the
//! part of the source a camera there would see is found with a z-buffer; each is matched
//! to the target seen from either end of the axis — the direction onto the axis, the roll
//! from the major axes of the two silhouettes (half or quarter turns), the scale from the
//! RMS radii and the translation from the centroids of the *visible part* and the target —
//! and the best [`IcpParams::view_keep`] of those (up to 336) by their objective as placed
//! are kept.
//!
//! **Schedule.** Every start is probed for `probe_iterations` point-to-point iterations at
//! probe resolution (at most `probe_points` queries per direction, strided, against the
//! full trees); the best `keep_starts` settle (`settle_iterations` more, then the
//! refinement, still at probe resolution); the best `final_starts` of those are refined at
//! full resolution and the one with the lowest point-to-point objective wins. (Without the
//! refinement, `plane_iterations = 0`, they run `max_iterations` point-to-point iterations
//! at full resolution instead; a single start — [`icp_from`], or `multi_start` off — runs
//! `max_iterations` point-to-point iterations, then the refinement.)
//!
//! **Refinement.** Between two independent samplings of one surface the point-to-point
//! chamfer minimiser is itself off: a target point's nearest source sample lies about half
//! the sampling spacing away along the surface, and shrinking the source shrinks that
//! spacing, which biases the scale low by roughly (spacing / radius)² — 1–4 % for a 2048-point
//! source against a single view, 0.3–0.6 % between complete 8192-point clouds. The
//! refinement ([`IcpParams::plane_iterations`], see [`Refinement`]) instead measures each
//! target point's distance to the source *surface*: a second-order jet fitted to each source
//! sample's neighbours, blended over its nearest samples so that the residual does not
//! jump when the nearest sample changes, under a Cauchy loss (width twice the residuals'
//! robust deviation at its start), minimised by Gauss–Newton steps over the similarity
//! with a line search. `plane_iterations = 0` returns the plain point-to-point result.
//!
//! **Accuracy** (`tests/icp_scans.rs` and `tests/icp_metrics.rs` print their tables). Complete
//! 8192-point clouds from random similarities: scale within 0.03 %, rotation within 0.05°.
//! A complete source aligned onto one scanner view (1 mm noise, 10 % occlusion; 5 real
//! meshes × 6 views, random similarities with scale 0.5–2): with 2048 source points, scale
//! errors median 0.5 %, 90th percentile 1.3 %, worst 3 %, rotation median 0.2°, 90th
//! percentile 1.1°; with 8192, scale median 0.2 %, 90th percentile 0.7 %. The worst scale
//! errors are thin-walled vessels (the cup, the mugs), whose 2048 samples lie about a
//! wall's thickness apart. Views that do not determine the pose (a mug with its handle
//! hidden, a cup seen from its side) end in whichever pose fits best (3 of 60 cases), and
//! 5 of 60 end in a local minimum that the truth beats clearly (listed by the test).
//!
//! **Performance.** A source's jets and a target's viewing axis depend on that cloud
//! alone, so the last few are remembered (keyed by their exact coordinates): re-aligning
//! the same clouds (a warm start with another `w_task`, the app's interactive re-run)
//! skips their preparation. Bench numbers: `cargo bench --bench icp_metrics -- icp/`.
//!
//! **Determinism.** Probes run in parallel but every sum is taken in a fixed order (chunks
//! of 4096 pairs), so results are bit-identical run to run and independent of the number of
//! threads.

use nalgebra::{Matrix3, Vector3};
use std::collections::VecDeque;
use std::sync::{Arc, Mutex, OnceLock};

use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use tracing::debug;

mod nearest;
mod surface;
mod views;

use super::spacing::mean_spacing;
use surface::{Jet, fit_jets, refine};
use views::{DepthGrid, SINGLE_VIEW_HIDDEN, TargetView, target_view};

use super::GeomError;
use super::kdtree::KdTree;
use super::pca::PrincipalFrame;
use super::umeyama::{PairMoments, Similarity};

/// Which nearest-neighbour directions make the correspondences (see the module docs).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Pairing {
    /// Each transformed source point to its nearest target point (classic ICP). With
    /// `with_scale` only for a source that is the part: onto a partial target the scale
    /// collapses. [`icp`] and [`icp_from`] refuse it for a single-view target
    /// ([`GeomError::InvalidParameter`] naming `pairing`), and stop a run whose scale
    /// collapses below [`COLLAPSE_RATIO`] against any other target
    /// ([`GeomError::Degenerate`]).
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
#[allow(clippy::struct_excessive_bools)] // independent switches of a serialised config
pub struct IcpParams {
    /// Full-resolution point-to-point iterations at most (default 10: the refinement
    /// finishes the alignment; without it, 100 lets point-to-point ICP crawl along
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
    /// Start from several initial transforms (default true); else from the identity with
    /// centroids aligned ([`icp`]) or from the given transform ([`icp_from`]).
    pub multi_start: bool,
    /// With `multi_start` and a complete target, try all 24 axis permutations of the
    /// principal frames instead of the 4 sign flips (default true: near-equal variances
    /// make the principal axes of cylinders and cups arbitrary, and 24 starts leave at most
    /// 45° to turn about each principal axis).
    pub axis_permutations: bool,
    /// With `multi_start` and a single-view target, start from view hypotheses instead of
    /// principal frames ([`Placement::View`]; default true).
    pub view_starts: bool,
    /// With `view_starts`, how many view hypotheses (of up to 336) are probed: the best
    /// by their objective as placed (default 16).
    pub view_keep: usize,
    /// For a single-view target with [`Pairing::TargetToSource`]: the weight of the
    /// visible-source term in the point-to-point objective (default 1, as the target term;
    /// 0 turns it off and with it the single-view test unless `view_starts`).
    pub visible_weight: f64,
    /// With `multi_start`, point-to-point iterations of each probe (default 5).
    pub probe_iterations: usize,
    /// With `multi_start`, probes and settling runs query at most this many points per
    /// correspondence direction, evenly strided, against the full kd-trees (default 128):
    /// ranking starts needs no full resolution.
    pub probe_points: usize,
    /// With `multi_start`, how many of the probed starts settle (default 6).
    pub keep_starts: usize,
    /// With `multi_start`, point-to-point iterations of each settling run before its
    /// refinement at probe resolution (default 8).
    pub settle_iterations: usize,
    /// With `multi_start`, how many settled starts run at full resolution; the one with
    /// the lowest objective wins (default 1).
    pub final_starts: usize,
    /// Iterations of the point-to-plane refinement (default 10; 0 turns it off). It stops
    /// earlier at `tolerance`, or when no step along the Gauss–Newton direction decreases
    /// its objective.
    pub plane_iterations: usize,
    /// Neighbours of each source point (itself included) to which its local surface (PCA
    /// normal and jet) is fitted for the refinement (default 12, at least 6).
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
    /// A principal-frame rotation (or the identity), centroids aligned, scale the ratio of
    /// the clouds' RMS radii.
    Centroids,
    /// A view hypothesis: the source's part visible from one direction matched to the
    /// target seen along its viewing axis (rotation, centroids, RMS radii).
    View,
}

/// The outcome of [`icp`] / [`icp_from`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct IcpResult {
    /// The similarity taking source points onto the target: `tr(k ·)` of Eq. 1 (after the
    /// refinement, when it ran).
    pub transform: Similarity,
    /// Root-mean-square distance of the (kept) whole-shape point-to-point pairs at
    /// `transform`, in target units (target → source pairs for the default pairing).
    pub rmse: f64,
    /// RMS distance of the kept task-region pairs at `transform`, when masks were given.
    pub task_rmse: Option<f64>,
    /// Point-to-point objective of the winning start at full resolution (Eq. 1 in the
    /// chosen directions, with the visible-source term for a single-view target), one value
    /// per transform: `residuals[0]` where the full-resolution iterations began (the start
    /// itself, or where it settled with `multi_start`), `residuals[i]` after iteration `i`
    /// (so `iterations + 1` values). Non-increasing up to rounding, except with the
    /// visible-source term, whose visible part moves with the pose (increases of up to
    /// ~1 % occur).
    pub residuals: Vec<f64>,
    /// The winning start's transform at each entry of `residuals` (for the `icp_iter`
    /// timeline); the refinement's follow in [`Refinement::history`].
    pub history: Vec<Similarity>,
    /// Full-resolution point-to-point iterations the winning start ran.
    pub iterations: usize,
    /// Point-to-point iterations of its probe and settling run before that (0 without
    /// `multi_start`).
    pub probe_iterations: usize,
    /// Which start won: 0 the identity (or the given transform); then for a complete target
    /// the principal-frame starts (1–4 the sign flips, 5–24 the other axis permutations),
    /// for a single-view target the kept view hypotheses in the order they were made.
    pub start_index: usize,
    /// How that start placed the source.
    pub placement: Placement,
    /// Number of starts probed.
    pub starts: usize,
    /// Whether the winning start's full-resolution point-to-point run met the tolerance
    /// before `max_iterations`.
    pub converged: bool,
    /// The refinement that followed, unless `plane_iterations = 0`.
    pub refinement: Option<Refinement>,
}

/// The point-to-plane refinement of an [`IcpResult`] (see the module docs).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Refinement {
    /// Its objective, the weighted mean of the Cauchy loss `c² ln(1 + r²/c²)` of each
    /// target point's distance `r` to the source's local surface (task term included), at
    /// the last point-to-point transform, then after each accepted step (`iterations + 1`
    /// values, non-increasing: a step that would increase it is not taken). `c` is fixed
    /// at the start, so values compare within one refinement only.
    pub residuals: Vec<f64>,
    /// The transform at each entry of `residuals`; the last is [`IcpResult::transform`].
    pub history: Vec<Similarity>,
    /// Accepted steps.
    pub iterations: usize,
    /// Whether it stopped at the tolerance or because no step decreased the objective,
    /// rather than at `plane_iterations`.
    pub converged: bool,
}

/// Below this ratio of the transformed source's RMS radius to the target's, a run counts as
/// collapsed (see [`Pairing::SourceToTarget`]): a part aligned onto a whole is rarely under
/// a tenth of its size, and a collapse passes any threshold on its way to zero.
pub const COLLAPSE_RATIO: f64 = 0.1;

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
/// 2048 against 2048 points with the defaults: see the `icp/multi_start` (complete target)
/// and `icp/single_view` criterion benches.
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
/// **Warm starts.** To re-align from a previous result after `w_task` or the task masks
/// changed (the app's interactive re-run), pass `max_iterations: 0`: the refinement alone
/// then runs from `initial` (see the `icp/warm_start` bench). Point-to-point iterations from
/// a refined result only pull it towards the point-to-point minimum (biased low in scale)
/// for the refinement to undo.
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
        index: 0,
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
/// Points probed (strided) for a spacing estimate ([`spacing::mean_spacing`](super::spacing::mean_spacing)).
const SPACING_PROBE: usize = 256;

/// What the last few alignments derived from their clouds alone, for the next call on
/// the same cloud (the app re-aligns one candidate onto one input many times): a source's
/// jets ([`fit_jets`], the costliest preparation: a KNN query and two small fits per point)
/// and a target's viewing axis. Keyed by the exact bits of the centred points (and the
/// neighbour count), so a hit gives what a fresh computation would, bit for bit.
struct Memo<T> {
    entries: Mutex<VecDeque<MemoEntry<T>>>,
}

type MemoEntry<T> = (Vec<[f32; 3]>, usize, Arc<T>);

/// Entries kept per memo, and points kept over all of a memo's entries.
const MEMO_ENTRIES: usize = 16;
const MEMO_POINTS: usize = 1 << 19;

static JETS: Memo<Vec<Jet>> = Memo::new();
static VIEWS: Memo<TargetView> = Memo::new();

impl<T> Memo<T> {
    const fn new() -> Self {
        Self {
            entries: Mutex::new(VecDeque::new()),
        }
    }

    /// The value for `(points, key)`, from the memo or made (and remembered).
    fn get_or_insert(&self, points: &[[f32; 3]], key: usize, make: impl FnOnce() -> T) -> Arc<T> {
        let same = |p: &[[f32; 3]]| {
            p.len() == points.len()
                && p.iter()
                    .zip(points)
                    .all(|(a, b)| a.map(f32::to_bits) == b.map(f32::to_bits))
        };
        // A poisoned lock (a panic elsewhere) only costs the memo.
        if let Ok(entries) = self.entries.lock()
            && let Some((_, _, v)) = entries.iter().find(|(p, k, _)| *k == key && same(p))
        {
            return Arc::clone(v);
        }
        let value = Arc::new(make());
        if points.len() <= MEMO_POINTS
            && let Ok(mut entries) = self.entries.lock()
        {
            entries.push_back((points.to_vec(), key, Arc::clone(&value)));
            while entries.len() > MEMO_ENTRIES
                || entries.iter().map(|e| e.0.len()).sum::<usize>() > MEMO_POINTS
            {
                entries.pop_front();
            }
        }
        value
    }
}

/// One cloud (centred), the kd-tree on it and, for the refinement, the local surface at
/// each point.
struct Indexed {
    points: Vec<[f32; 3]>,
    tree: KdTree,
    /// For warm queries (built on the first).
    grid: OnceLock<Option<nearest::Grid>>,
    jets: Option<Vec<Jet>>,
}

impl Indexed {
    fn new(points: Vec<[f32; 3]>, jets: Option<Vec<Jet>>) -> Self {
        let tree = KdTree::new(&points);
        Self {
            points,
            tree,
            grid: OnceLock::new(),
            jets,
        }
    }

    fn grid(&self) -> Option<&nearest::Grid> {
        self.grid
            .get_or_init(|| nearest::Grid::new(&self.points, &self.tree))
            .as_ref()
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
    /// Per pair set and direction (in [`Problem::evaluate`]'s order), the nearest point of
    /// every query before trimming: the next evaluation's bounds.
    nearest: Vec<Vec<u32>>,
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
    /// The start's index (see [`IcpResult::start_index`]).
    index: usize,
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
        let jets = (params.plane_iterations > 0).then(|| {
            let k = params.normal_neighbours;
            JETS.get_or_insert(&src, k, || fit_jets(&src, k))
                .as_ref()
                .clone()
        });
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
            let (source, target) = rayon::join(|| Indexed::new(s, jets), || Indexed::new(t, None));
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
        let scaled_from_source = params.pairing == Pairing::SourceToTarget && params.with_scale;
        let view = ((params.multi_start && params.view_starts)
            || (params.visible_weight > 0.0 && params.pairing == Pairing::TargetToSource)
            || scaled_from_source)
            .then(|| *VIEWS.get_or_insert(&main.target.points, 0, || target_view(&main.target)))
            .filter(|v| v.hidden_share < SINGLE_VIEW_HIDDEN);
        if scaled_from_source && view.is_some() {
            // Every source point pulled onto a one-sided target: the objective falls
            // monotonically as the source shrinks onto a patch of it (scale → 0).
            return Err(GeomError::InvalidParameter {
                name: "pairing",
                detail: "source-to-target pairs with a scale onto a single-view (partial) \
                         target collapse the scale towards 0; use target-to-source pairs (the \
                         default), or with_scale = false"
                    .into(),
            });
        }
        let visible = view
            .as_ref()
            .filter(|_| params.visible_weight > 0.0 && params.pairing == Pairing::TargetToSource)
            .map(|v| VisibleTerm {
                axis: v.axis,
                cell: VISIBILITY_CELL
                    * mean_spacing(
                        &subsample(&main.source.points, SPACING_PROBE),
                        &main.source.tree,
                    ),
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
            index: i,
            placement: Placement::Centroids,
        };
        let mut starts = vec![centred(0, &Matrix3::identity())];
        if !params.multi_start {
            return starts;
        }
        if let Some(view) = self.view.as_ref().filter(|_| params.view_starts) {
            let views = self.view_starts(view, params);
            starts.extend(
                views
                    .into_iter()
                    .enumerate()
                    .map(|(k, s)| Start { index: 1 + k, ..s }),
            );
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

    /// Runs the schedule of the module docs from `starts` (one start: straight to full
    /// resolution) and returns the winner in the original frames.
    #[allow(clippy::too_many_lines)] // one schedule, told in order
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
                    at_full: true,
                })
                .collect()
        };
        // Each finalist at full resolution, then refined; the winner has the lowest
        // point-to-point objective at its final transform. A settled finalist has had its
        // point-to-point iterations and a refinement at probe resolution already: more
        // point-to-point iterations at full resolution would only pull it back towards the
        // point-to-point minimum (biased low in scale) for the refinement to undo.
        let settled = starts.len() > 1 && params.plane_iterations > 0;
        let p2p = if settled { 0 } else { max_it };
        let done: Vec<Result<Done, GeomError>> = finals
            .into_par_iter()
            .map(|f| {
                let run = if f.at_full {
                    f.run?.resume(&self.fine, p2p, tol)?
                } else {
                    f.run?.restart(&self.fine, p2p, tol)?
                };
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
                start = d.start.index,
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
                    .then(a.start.index.cmp(&b.start.index))
            })
            .map(|(k, _)| k);
        let mut done = done;
        let Some(best) = best else {
            return Err(first_error(done));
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
            start = start.index,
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
            start_index: start.index,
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
                    start = s.index,
                    placement = ?s.placement,
                    objective = run.eval.objective,
                    scale = run.transform.scale,
                    "ICP probe"
                ),
                Err(e) => {
                    debug!(start = s.index, placement = ?s.placement, error = %e, "ICP probe failed");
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
                    at_full: false,
                }
            })
            .collect())
    }
}

fn vec3(p: &[f32; 3]) -> Vector3<f64> {
    Vector3::new(f64::from(p[0]), f64::from(p[1]), f64::from(p[2]))
}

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
    /// Point-to-point iterations of its probe and settling run.
    probe_iterations: usize,
    /// Where it settled (at probe resolution), or the start itself.
    run: Result<Run, GeomError>,
    /// Whether `run` was evaluated at full resolution already (a single start).
    at_full: bool,
}

/// The first error of failed runs (every run failed), for the caller.
fn first_error<T>(runs: impl IntoIterator<Item = Result<T, GeomError>>) -> GeomError {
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
        self.evaluate_near(t, None)
    }

    /// [`Self::evaluate`], the correspondences searched from those of `previous` (an
    /// evaluation of this problem at a nearby transform), which bound them: the same
    /// result, found faster.
    fn evaluate_near(&self, t: &Similarity, previous: Option<&Evaluation>) -> Evaluation {
        let mut ev = Evaluation {
            objective: 0.0,
            moments: PairMoments::default(),
            main_sq: 0.0,
            main_pairs: 0,
            task_sq: 0.0,
            task_pairs: 0,
            nearest: Vec::new(),
        };
        let inv = t.inverse();
        for (set, is_task) in self.sets() {
            for &from_source in self.directions() {
                let hint = previous
                    .and_then(|p| p.nearest.get(ev.nearest.len()))
                    .map(Vec::as_slice);
                let pairs = correspondences(set, t, &inv, from_source, self.queries, hint);
                ev.nearest.push(
                    pairs
                        .iter()
                        .map(|p| if from_source { p.target } else { p.source })
                        .collect(),
                );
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
        Self::initial(problem, t).resume(problem, iterations, tol)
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
            let eval = problem.evaluate_near(&t, Some(&self.eval));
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
///
/// `hint` (one per query, from the previous iteration): each query's previous nearest
/// point, whose distance now bounds the search ([`nearest::Grid`]); the answers are those of
/// the kd-tree.
fn correspondences(
    set: &PairSet,
    t: &Similarity,
    inv: &Similarity,
    from_source: bool,
    limit: usize,
    hint: Option<&[u32]>,
) -> Vec<Pair> {
    let (queries, map, searched) = if from_source {
        (&set.source.points, t, &set.target)
    } else {
        (&set.target.points, inv, &set.source)
    };
    let (len, count) = (queries.len(), queries.len().min(limit));
    let hint = hint.filter(|h| h.len() == count);
    let grid = hint.and_then(|_| searched.grid());
    let pair = |i: usize, q: usize| {
        let p = queries[q];
        // From the source, the query is the residual's own transformed point.
        let moved = from_source.then(|| t.apply_f64([p[0], p[1], p[2]].map(f64::from)));
        let m = match moved {
            Some(y) => [y[0] as f32, y[1] as f32, y[2] as f32],
            None => map.apply(p),
        };
        let bounded = grid.zip(hint).and_then(|(g, h)| {
            let c = searched.points.get(h[i] as usize)?;
            let bound2 = (0..3).map(|k| (c[k] - m[k]).powi(2)).sum::<f32>();
            g.nearest_within(&m, bound2)
        });
        let n = match bounded {
            Some((index, dist2)) => super::kdtree::Neighbour {
                index: index as usize,
                dist2,
            },
            None => searched.tree.nearest(&m)?,
        };
        let (s, g) = if from_source {
            (q, n.index)
        } else {
            (n.index, q)
        };
        // Exact f64 residual in target units.
        let y = moved.unwrap_or_else(|| t.apply_f64(set.source.points[s].map(f64::from)));
        let d = set.target.points[g];
        let dist2 = (0..3).map(|k| (f64::from(d[k]) - y[k]).powi(2)).sum();
        Some(Pair {
            source: s as u32,
            target: g as u32,
            dist2,
        })
    };
    // Evenly strided queries when limited (all of them otherwise).
    let index = |i: usize| if count == len { i } else { i * len / count };
    if searched.tree.is_empty() {
        return Vec::new();
    }
    // Every query has a nearest point (the tree is not empty): an indexed collect.
    let pair = |i: usize| {
        pair(i, index(i)).unwrap_or(Pair {
            source: 0,
            target: 0,
            dist2: f64::INFINITY,
        })
    };
    if count < PARALLEL_MIN {
        (0..count).map(pair).collect()
    } else {
        (0..count).into_par_iter().map(pair).collect()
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
        dist2(&pairs[a])
            .total_cmp(&dist2(&pairs[b]))
            .then(a.cmp(&b))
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
#[must_use]
pub fn axis_maps(permutations: bool) -> Vec<Matrix3<f64>> {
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
