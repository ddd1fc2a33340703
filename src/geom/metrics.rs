//! Completion metrics (the paper's §Evaluation metrics, DESIGN stage 10): chamfer distances,
//! F-Score and the density-aware chamfer distance, in the conventions of the point cloud
//! completion literature (`PoinTr`, `VRCNet`/MVP, Wu et al. 2021).
//!
//! Notation: `A` is the prediction (`pred`), `B` the ground truth (`gt`), `d(a→B)` the
//! Euclidean distance from a point of `A` to its nearest point of `B`.
//!
//! The nearest neighbours are found once per direction ([`NearestPairs`], both kd-tree
//! passes in parallel) and every metric is read off them. The kd-tree finds the neighbour
//! in f32; its distance is then recomputed in f64 from the f32 coordinates, so the metrics
//! are exact sums of exact squared distances.
//!
//! **Units.** Every number is in the units of the (normalised) clouds: with
//! [`Normalize::None`] metres (`cd_l2` in m²), with [`Normalize::UnitSphere`] fractions of
//! the ground truth's radius. The paper's table reports CD-ℓ2 "×10⁻⁴", i.e. its column is
//! `cd_l2 × 10⁴` ([`CD_L2_PAPER_FACTOR`]) on normalised shapes, and F-Score@1% is
//! [`fscore`] with `threshold = 0.01` on normalised shapes.

use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use super::GeomError;
use super::kdtree::KdTree;

/// The paper reports CD-ℓ2 ×10⁻⁴: multiply [`CompletionMetrics::cd_l2`] by this to get the
/// number in its table.
pub const CD_L2_PAPER_FACTOR: f64 = 1e4;

/// How both clouds are normalised before measuring.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Normalize {
    /// Measure in the clouds' own units (metres in this crate).
    None,
    /// Translate both clouds by the ground truth's centroid and divide both by the ground
    /// truth's largest distance from that centroid, so the ground truth fits the unit
    /// sphere (the ShapeNet/PCN convention the paper's thresholds assume). The prediction
    /// is moved with the ground truth's transform, never its own, so misplacement and
    /// mis-scaling still count.
    #[default]
    UnitSphere,
}

/// The normalisation that was applied: `p' = (p − centroid) / scale`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Normalization {
    /// Which mode.
    pub mode: Normalize,
    /// Subtracted from both clouds (zero for [`Normalize::None`]).
    pub centroid: [f64; 3],
    /// Both clouds divided by this (1 for [`Normalize::None`]).
    pub scale: f64,
}

impl Normalization {
    /// The normalisation `mode` defines for a ground truth `gt`. Compute it on the whole
    /// ground truth and apply it to subsets (e.g. the task region) so that task-region
    /// metrics are in the same units as the overall ones.
    ///
    /// # Errors
    /// [`GeomError::TooFewPoints`] for an empty `gt`; [`GeomError::Degenerate`] when
    /// [`Normalize::UnitSphere`] meets a ground truth whose points all coincide.
    pub fn from_ground_truth(gt: &[[f32; 3]], mode: Normalize) -> Result<Self, GeomError> {
        check_cloud("ground truth", gt)?;
        match mode {
            Normalize::None => Ok(Self {
                mode,
                centroid: [0.0; 3],
                scale: 1.0,
            }),
            Normalize::UnitSphere => {
                let n = gt.len() as f64;
                let mut c = [0.0f64; 3];
                for p in gt {
                    for k in 0..3 {
                        c[k] += f64::from(p[k]);
                    }
                }
                let c = c.map(|x| x / n);
                let r = gt
                    .iter()
                    .map(|p| dist2_f64(p, &c))
                    .fold(0.0f64, f64::max)
                    .sqrt();
                if r.is_nan() || r <= 0.0 {
                    return Err(GeomError::Degenerate {
                        what: "unit-sphere normalisation",
                        detail: "all ground-truth points coincide".into(),
                    });
                }
                Ok(Self {
                    mode,
                    centroid: c,
                    scale: r,
                })
            }
        }
    }

    /// `(p − centroid) / scale` for every point.
    #[must_use]
    pub fn apply(&self, points: &[[f32; 3]]) -> Vec<[f32; 3]> {
        let inv = 1.0 / self.scale;
        points
            .par_iter()
            .map(|p| std::array::from_fn(|k| ((f64::from(p[k]) - self.centroid[k]) * inv) as f32))
            .collect()
    }
}

/// How DCD corrects for clouds of different sizes (Wu et al.'s reference code, `calc_dcd`'s
/// `non_reg` flag). Both are 1 when the clouds have the same number of points.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum DcdSizeRatio {
    /// `frac_BA = |B| / |A|`, `frac_AB = |A| / |B|` (`non_reg = False`, the reference
    /// default, used by its evaluation scripts).
    #[default]
    Plain,
    /// `max(1, |B| / |A|)`, `max(1, |A| / |B|)` (`non_reg = True`).
    AtLeastOne,
}

impl DcdSizeRatio {
    fn factor(self, n_query: usize, n_other: usize) -> f64 {
        let r = n_query as f64 / n_other as f64;
        match self {
            Self::Plain => r,
            Self::AtLeastOne => r.max(1.0),
        }
    }
}

/// Parameters of the density-aware chamfer distance.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct DcdParams {
    /// `α`, applied to *squared* distances (default 1000, Wu et al.).
    pub alpha: f64,
    /// `n_λ`, the exponent of the query counts (default 1).
    pub n_lambda: f64,
    /// Size correction (default [`DcdSizeRatio::Plain`]).
    pub size_ratio: DcdSizeRatio,
}

impl Default for DcdParams {
    fn default() -> Self {
        Self {
            alpha: 1000.0,
            n_lambda: 1.0,
            size_ratio: DcdSizeRatio::Plain,
        }
    }
}

/// Parameters of [`completion_metrics`].
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct MetricsParams {
    /// F-Score distance threshold τ, in normalised units (default 0.01: the paper's
    /// F-Score@1%).
    pub threshold: f64,
    /// Normalisation applied to both clouds first (default [`Normalize::UnitSphere`]).
    pub normalize: Normalize,
    /// DCD `α` (default 1000).
    pub dcd_alpha: f64,
    /// DCD `n_λ` (default 1).
    pub dcd_n_lambda: f64,
    /// DCD size correction (default [`DcdSizeRatio::Plain`]).
    pub dcd_size_ratio: DcdSizeRatio,
}

impl Default for MetricsParams {
    fn default() -> Self {
        let dcd = DcdParams::default();
        Self {
            threshold: 0.01,
            normalize: Normalize::UnitSphere,
            dcd_alpha: dcd.alpha,
            dcd_n_lambda: dcd.n_lambda,
            dcd_size_ratio: dcd.size_ratio,
        }
    }
}

/// F-Score with its parts.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct FScore {
    /// `2PR / (P + R)`, 0 when `P + R = 0`.
    pub fscore: f64,
    /// `P`: share of predicted points closer than τ to the ground truth.
    pub precision: f64,
    /// `R`: share of ground-truth points closer than τ to the prediction.
    pub recall: f64,
}

/// All completion metrics of one prediction against one ground truth, every number under
/// [`CompletionMetrics::normalization`].
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct CompletionMetrics {
    /// CD-ℓ1 (`PoinTr`): `(mean d(a→B) + mean d(b→A)) / 2`.
    pub cd_l1: f64,
    /// CD-ℓ2 (`PoinTr`): `mean d²(a→B) + mean d²(b→A)`. The paper's column is this ×10⁴.
    pub cd_l2: f64,
    /// F-Score@τ.
    pub fscore: f64,
    /// Precision at τ.
    pub precision: f64,
    /// Recall at τ.
    pub recall: f64,
    /// Density-aware chamfer distance, in `[0, 1]` for equal-size clouds.
    pub dcd: f64,
    /// What the clouds were normalised by.
    pub normalization: Normalization,
}

/// Nearest neighbours from every point of one cloud into another.
#[derive(Debug, Clone, PartialEq)]
pub struct OneSided {
    /// For each query point, the index of its nearest point in the other cloud.
    pub index: Vec<usize>,
    /// The squared distance to it (f64, recomputed from the coordinates).
    pub dist2: Vec<f64>,
}

impl OneSided {
    fn compute(queries: &[[f32; 3]], tree: &KdTree, points: &[[f32; 3]]) -> Self {
        let (index, dist2) = queries
            .par_iter()
            .map(|q| {
                // A non-empty tree always answers (checked by the caller).
                let i = tree.nearest(q).map_or(0, |n| n.index);
                let p = points.get(i).copied().unwrap_or(*q);
                (i, dist2_f64(q, &p.map(f64::from)))
            })
            .unzip();
        Self { index, dist2 }
    }

    /// Mean distance `mean d(q→other)`.
    #[must_use]
    pub fn mean_distance(&self) -> f64 {
        mean(self.dist2.iter().map(|d| d.sqrt()))
    }

    /// Mean squared distance `mean d²(q→other)`.
    #[must_use]
    pub fn mean_squared_distance(&self) -> f64 {
        mean(self.dist2.iter().copied())
    }

    /// Share of query points strictly closer than `threshold`.
    #[must_use]
    pub fn share_within(&self, threshold: f64) -> f64 {
        let t2 = threshold * threshold;
        self.dist2.iter().filter(|&&d| d < t2).count() as f64 / self.dist2.len().max(1) as f64
    }

    /// One half of DCD: `mean over queries q of 1 − frac · e^{−α d²(q)} / n̂(q)^λ`, with
    /// `n̂(q)` the number of queries sharing `q`'s nearest neighbour.
    fn dcd_term(&self, n_other: usize, frac: f64, alpha: f64, n_lambda: f64) -> f64 {
        let mut counts = vec![0u32; n_other];
        for &i in &self.index {
            if let Some(c) = counts.get_mut(i) {
                *c += 1;
            }
        }
        mean(self.index.iter().zip(&self.dist2).map(|(&i, &d2)| {
            // n̂ ≥ 1: the query itself chose this point.
            let n_hat = f64::from(counts.get(i).copied().unwrap_or(1).max(1));
            1.0 - frac * (-alpha * d2).exp() / n_hat.powf(n_lambda)
        }))
    }
}

/// The nearest-neighbour passes both ways between a prediction and a ground truth; every
/// metric of this module is a function of them.
#[derive(Debug, Clone, PartialEq)]
pub struct NearestPairs {
    /// From each predicted point to the ground truth (`d(a→B)`).
    pub pred_to_gt: OneSided,
    /// From each ground-truth point to the prediction (`d(b→A)`).
    pub gt_to_pred: OneSided,
}

impl NearestPairs {
    /// Builds a kd-tree on each cloud and queries the other, both passes in parallel.
    ///
    /// # Errors
    /// [`GeomError::TooFewPoints`] when either cloud is empty;
    /// [`GeomError::InvalidParameter`] for a non-finite coordinate.
    pub fn compute(pred: &[[f32; 3]], gt: &[[f32; 3]]) -> Result<Self, GeomError> {
        check_cloud("prediction", pred)?;
        check_cloud("ground truth", gt)?;
        let (pred_to_gt, gt_to_pred) = rayon::join(
            || OneSided::compute(pred, &KdTree::new(gt), gt),
            || OneSided::compute(gt, &KdTree::new(pred), pred),
        );
        Ok(Self {
            pred_to_gt,
            gt_to_pred,
        })
    }

    /// CD-ℓ1 (`PoinTr`'s `ChamferDistanceL1`): `(mean d(a→B) + mean d(b→A)) / 2`.
    #[must_use]
    pub fn cd_l1(&self) -> f64 {
        f64::midpoint(
            self.pred_to_gt.mean_distance(),
            self.gt_to_pred.mean_distance(),
        )
    }

    /// CD-ℓ2 (`PoinTr`'s `ChamferDistanceL2`): `mean d²(a→B) + mean d²(b→A)`.
    #[must_use]
    pub fn cd_l2(&self) -> f64 {
        self.pred_to_gt.mean_squared_distance() + self.gt_to_pred.mean_squared_distance()
    }

    /// F-Score@τ (Tatarchenko et al. 2019, as `PoinTr` computes it): `P` = share of `A`
    /// with `d(a→B) < τ`, `R` = share of `B` with `d(b→A) < τ` (strict, as `Open3D`-based
    /// evaluations), `F = 2PR / (P + R)`, 0 when `P + R = 0`.
    #[must_use]
    pub fn fscore(&self, threshold: f64) -> FScore {
        let precision = self.pred_to_gt.share_within(threshold);
        let recall = self.gt_to_pred.share_within(threshold);
        let sum = precision + recall;
        FScore {
            fscore: if sum > 0.0 {
                2.0 * precision * recall / sum
            } else {
                0.0
            },
            precision,
            recall,
        }
    }

    /// Density-aware chamfer distance (Wu et al. 2021), exactly as their reference
    /// `calc_dcd(x = A, gt = B, alpha, n_lambda, non_reg)`:
    ///
    /// ```text
    /// DCD = ½ [ 1/|B| Σ_{b∈B} (1 − f_BA · e^{−α ‖b − â(b)‖²} / n̂_{â(b)}^λ)
    ///         + 1/|A| Σ_{a∈A} (1 − f_AB · e^{−α ‖a − b̂(a)‖²} / n̂_{b̂(a)}^λ) ]
    /// ```
    ///
    /// where `â(b)` is the nearest point of `A` to `b` and `n̂_{â}` the number of points of
    /// `B` whose nearest is `â` (likewise `b̂`, counting points of `A`), and the size
    /// factors are `f_BA = |B|/|A|`, `f_AB = |A|/|B|` ([`DcdSizeRatio::Plain`], the reference
    /// default) or `max(1, ·)` of them ([`DcdSizeRatio::AtLeastOne`], `non_reg=True`).
    ///
    /// Two details follow the reference code rather than the paper's printed equation:
    /// the exponent uses the **squared** distance (the CUDA chamfer kernel returns squared
    /// distances, and α = 1000 is calibrated for them), and the size factors. The reference
    /// adds 1e-6 to `n̂^λ` to guard a division; here `n̂ ≥ 1` always holds (the query
    /// itself chose that point), so the guard is omitted, which changes the value by less
    /// than 1e-6 and makes identical clouds score exactly 0. For equal sizes the value is
    /// in `[0, 1)`; with unequal sizes the `Plain` factor can push a term below 0.
    #[must_use]
    pub fn dcd(&self, params: &DcdParams) -> f64 {
        let (n_a, n_b) = (self.pred_to_gt.index.len(), self.gt_to_pred.index.len());
        let f_ba = params.size_ratio.factor(n_b, n_a);
        let f_ab = params.size_ratio.factor(n_a, n_b);
        let term_b = self
            .gt_to_pred
            .dcd_term(n_a, f_ba, params.alpha, params.n_lambda);
        let term_a = self
            .pred_to_gt
            .dcd_term(n_b, f_ab, params.alpha, params.n_lambda);
        f64::midpoint(term_a, term_b)
    }
}

/// CD-ℓ1 of `pred` against `gt` in their own units (see [`NearestPairs::cd_l1`]).
///
/// # Errors
/// As [`NearestPairs::compute`].
pub fn chamfer_l1(pred: &[[f32; 3]], gt: &[[f32; 3]]) -> Result<f64, GeomError> {
    Ok(NearestPairs::compute(pred, gt)?.cd_l1())
}

/// CD-ℓ2 of `pred` against `gt` in their own units (see [`NearestPairs::cd_l2`]).
///
/// # Errors
/// As [`NearestPairs::compute`].
pub fn chamfer_l2(pred: &[[f32; 3]], gt: &[[f32; 3]]) -> Result<f64, GeomError> {
    Ok(NearestPairs::compute(pred, gt)?.cd_l2())
}

/// F-Score@`threshold` of `pred` against `gt` in their own units (see
/// [`NearestPairs::fscore`]).
///
/// # Errors
/// As [`NearestPairs::compute`]; [`GeomError::InvalidParameter`] for a threshold that is
/// not positive and finite.
pub fn fscore(pred: &[[f32; 3]], gt: &[[f32; 3]], threshold: f64) -> Result<FScore, GeomError> {
    check_threshold(threshold)?;
    Ok(NearestPairs::compute(pred, gt)?.fscore(threshold))
}

/// Density-aware chamfer distance of `pred` against `gt` in their own units (see
/// [`NearestPairs::dcd`]).
///
/// # Errors
/// As [`NearestPairs::compute`]; [`GeomError::InvalidParameter`] for `α ≤ 0` or a negative
/// or non-finite `n_λ`.
pub fn density_aware_chamfer(
    pred: &[[f32; 3]],
    gt: &[[f32; 3]],
    params: &DcdParams,
) -> Result<f64, GeomError> {
    check_dcd(params)?;
    Ok(NearestPairs::compute(pred, gt)?.dcd(params))
}

/// Every completion metric of `pred` (prediction `A`) against `gt` (ground truth `B`),
/// after normalising both clouds by `params.normalize` (computed from `gt`); one
/// nearest-neighbour pass per direction serves all metrics.
///
/// # Errors
/// [`GeomError::TooFewPoints`] for an empty cloud; [`GeomError::InvalidParameter`] for a
/// non-finite coordinate or a parameter out of its domain; [`GeomError::Degenerate`] for a
/// one-point ground truth under [`Normalize::UnitSphere`].
///
/// # Example
/// ```
/// use tosc::geom::metrics::{completion_metrics, MetricsParams, Normalize};
/// let gt = [[0.0f32, 0.0, 0.0], [1.0, 0.0, 0.0]];
/// let pred = [[0.0f32, 0.0, 0.0], [1.0, 0.0, 0.0]];
/// let p = MetricsParams { normalize: Normalize::None, ..MetricsParams::default() };
/// let m = completion_metrics(&pred, &gt, &p).unwrap();
/// assert_eq!((m.cd_l2, m.fscore, m.dcd), (0.0, 1.0, 0.0));
/// ```
pub fn completion_metrics(
    pred: &[[f32; 3]],
    gt: &[[f32; 3]],
    params: &MetricsParams,
) -> Result<CompletionMetrics, GeomError> {
    check_threshold(params.threshold)?;
    let dcd_params = DcdParams {
        alpha: params.dcd_alpha,
        n_lambda: params.dcd_n_lambda,
        size_ratio: params.dcd_size_ratio,
    };
    check_dcd(&dcd_params)?;
    check_cloud("prediction", pred)?;
    let normalization = Normalization::from_ground_truth(gt, params.normalize)?;
    let pairs = match params.normalize {
        Normalize::None => NearestPairs::compute(pred, gt)?,
        Normalize::UnitSphere => {
            NearestPairs::compute(&normalization.apply(pred), &normalization.apply(gt))?
        }
    };
    let f = pairs.fscore(params.threshold);
    Ok(CompletionMetrics {
        cd_l1: pairs.cd_l1(),
        cd_l2: pairs.cd_l2(),
        fscore: f.fscore,
        precision: f.precision,
        recall: f.recall,
        dcd: pairs.dcd(&dcd_params),
        normalization,
    })
}

fn check_cloud(what: &'static str, points: &[[f32; 3]]) -> Result<(), GeomError> {
    if points.is_empty() {
        return Err(GeomError::TooFewPoints {
            what,
            needed: 1,
            got: 0,
        });
    }
    if let Some(i) = points.iter().position(|p| !p.iter().all(|x| x.is_finite())) {
        return Err(GeomError::InvalidParameter {
            name: what,
            detail: format!("point {i} has a non-finite coordinate"),
        });
    }
    Ok(())
}

fn check_threshold(threshold: f64) -> Result<(), GeomError> {
    if threshold > 0.0 && threshold.is_finite() {
        Ok(())
    } else {
        Err(GeomError::InvalidParameter {
            name: "threshold",
            detail: format!("must be positive and finite, got {threshold}"),
        })
    }
}

fn check_dcd(p: &DcdParams) -> Result<(), GeomError> {
    if !(p.alpha > 0.0 && p.alpha.is_finite()) {
        return Err(GeomError::InvalidParameter {
            name: "dcd_alpha",
            detail: format!("must be positive and finite, got {}", p.alpha),
        });
    }
    if !(p.n_lambda >= 0.0 && p.n_lambda.is_finite()) {
        return Err(GeomError::InvalidParameter {
            name: "dcd_n_lambda",
            detail: format!("must be non-negative and finite, got {}", p.n_lambda),
        });
    }
    Ok(())
}

fn dist2_f64(p: &[f32; 3], q: &[f64; 3]) -> f64 {
    (0..3).map(|k| (f64::from(p[k]) - q[k]).powi(2)).sum()
}

fn mean(values: impl Iterator<Item = f64>) -> f64 {
    let (sum, n) = values.fold((0.0, 0usize), |(s, n), v| (s + v, n + 1));
    if n == 0 { 0.0 } else { sum / n as f64 }
}
