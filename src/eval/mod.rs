//! Stage 10 for completion: a procedural benchmark with known answers, and the paper's
//! ablations (Table 4's completion part) measured with the paper's metrics (Table 2).
//!
//! Each sample is a procedural object (`shapes::generate`, seeds far from the prior's
//! templates and the DAE's data) scanned once by the virtual scanner from a table-top
//! elevation (noise and a foreground occluder, as OakInk-PartialPC), with a task sentence
//! for one of OakInk's four intents. Its ground truth is the complete surface sample; its
//! task region is the points of the intent's parts (the lexicon's `intent_parts`, the same
//! definition the `parts` region detector uses).
//!
//! Variants (the paper's §Ablation Studies):
//! - **full**: stages 0–8 with the defaults; the restored shape of the most plausible
//!   candidate.
//! - **w/o TCG**: no candidate generation: the input (`P_in`) is the only candidate, and
//!   the DAE restores it.
//! - **w/o TSR**: no selection and restoration: the fused candidate with the smallest
//!   chamfer distance to the input, as is.
//! - **w/o TOSC**: generic completion: the same candidates, but no task term in the
//!   alignment (`w_task = 0`); fused, scored and restored as in **full**. (The paper swaps
//!   in a generic completion network; ours differs from the full method only where the task
//!   term moves the alignment, so expect the two rows to be close.)
//!
//! Metrics (the conventions of the code the paper cites, `../shared/reference/METRICS.md`):
//! CD-ℓ2 (the mean squared nearest distance one way plus the other, no ½; ×10⁴ in the
//! tables), F-Score at 0.01 (linear), DCD with α = 1000 on squared distances; overall and
//! on the task region (the predicted points whose nearest ground-truth point is in the
//! task region, against those ground-truth points). In two frames, each labelled in every
//! output ([`Frame`]): **metres in the object frame**, as the paper reports OakInk (F at
//! 1 cm), and the **unit sphere** of the ground truth (F at 1 % of its radius). The ground
//! truth is dense (the scanner's 16 384-point outer-surface sample), the prediction 2048
//! points. Every table has a **floor** row: a second, independent 2048-point sample of the
//! true surface, what a perfect completion scores; every cell is a mean with a 95 %
//! bootstrap interval ([`stats`]), and each ablation is compared with the full method on
//! the same samples (paired), separated or not ([`report`]).

pub mod report;
pub mod stats;
pub mod ycb;

use std::sync::Arc;
use std::sync::atomic::AtomicBool;

use serde::Serialize;

use crate::cloud::{Attribute, PointCloud};
use crate::generate::{GeneratorSpec, PriorParams};
use crate::geom::GeomError;
use crate::geom::kdtree::KdTree;
use crate::geom::metrics::{
    CompletionMetrics, MetricsParams, Normalization, Normalize, chamfer_l2, completion_metrics,
};
use crate::grasp::refine::RefineAgainst;
use crate::pipeline::{
    FuseParams, GraspModel, GraspObject, Pipeline, PipelineError, PipelineInput, PipelineParams,
    ShapeModel, Stage,
};
use crate::shapes::OBJECT_SEED_BASE;
use crate::shapes::lexicon::{Intent, intent_parts, task_sentence};
use crate::shapes::scanner::{ScanParams, Viewpoints, scan};
use crate::shapes::surface::sample_outer_surface;

use crate::shapes::{Category, CategoryPrompt, generate};
pub use report::{Frame, Table, markdown};

/// Which objects.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Benchmark {
    /// Held-out procedural objects of the 11 families, with part labels.
    Procedural,
    /// Virtual scans of the YCB meshes of a split ([`ycb`]).
    Ycb(ycb::Split),
}

/// What to evaluate.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct EvalParams {
    /// The objects.
    pub benchmark: Benchmark,
    /// Samples: procedural, the categories in turn, the intents in turn; YCB, at most
    /// this many of the split's objects × `scans`, object by object.
    pub count: usize,
    /// YCB: scans per object (elevations 20°, 35°, 50°, 65° in turn, azimuths apart;
    /// tasks `hold` and `use` in turn).
    pub scans: usize,
    /// Seed of the sample stream (objects, scans) and of the pipeline.
    pub seed: u64,
    /// Control scales λ of the candidates.
    pub scales: Vec<f32>,
    /// Whether to run the ablations besides the full method.
    pub ablations: bool,
    /// FlowGrasp grasps per sample on the full method's restored shape (stage 9), measured
    /// against the true mesh; 0: none.
    pub grasps: usize,
    /// Give the prior generator the scan camera's position (`PriorParams::sensor`; the
    /// reference's `viewpoint.json` carries it too). Default false: the estimated view.
    pub sensor: bool,
    /// Serve every prompt by the category-agnostic prior (`PriorParams::generic_only`,
    /// `tosc run --generic`). Default false: the prompt chooses.
    pub generic: bool,
    /// YCB: only these object ids (empty: every object of the split).
    pub objects: Vec<String>,
    /// The prior generator's parameters (`None`: its defaults); `sensor` and `generic`
    /// apply on top.
    pub prior: Option<PriorParams>,
    /// Stage 6's parameters (`None`: its defaults, no carving), to measure carving.
    pub fuse: Option<FuseParams>,
    /// Write each sample's clouds here (`NNN_GROUP/`: the scan, the truth, every fused
    /// candidate and the restored shape, PLY, and `sample.json` saying what it is).
    /// Not part of the report (a path of this machine).
    #[serde(skip)]
    pub dump: Option<std::path::PathBuf>,
}

impl Default for EvalParams {
    fn default() -> Self {
        Self {
            benchmark: Benchmark::Procedural,
            count: 22,
            scans: 4,
            seed: 0,
            scales: PipelineParams::default().generate.scales,
            ablations: true,
            grasps: 0,
            sensor: false,
            generic: false,
            objects: Vec::new(),
            prior: None,
            fuse: None,
            dump: None,
        }
    }
}

/// A variant of the method.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Variant {
    /// The input as the only candidate, restored by the DAE.
    WithoutTcg,
    /// The min-chamfer fused candidate, not restored.
    WithoutTsr,
    /// No task regions (`w_task = 0`), restored.
    WithoutTosc,
    /// Everything.
    Full,
}

impl Variant {
    /// The table's order (the paper's).
    pub const ALL: [Self; 4] = [
        Self::WithoutTcg,
        Self::WithoutTsr,
        Self::WithoutTosc,
        Self::Full,
    ];

    /// The table's label.
    #[must_use]
    pub fn label(self) -> &'static str {
        match self {
            Self::WithoutTcg => "w/o TCG",
            Self::WithoutTsr => "w/o TSR",
            Self::WithoutTosc => "w/o TOSC",
            Self::Full => "full method",
        }
    }
}

/// The metrics of one prediction in one frame.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct FrameScores {
    /// Against the whole ground truth.
    pub overall: Figures,
    /// On the task region (`None` when the prediction has no point there).
    pub task: Option<Figures>,
}

/// The metrics of one prediction, in both frames.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Scores {
    /// Metres, the object frame; F-Score at 1 cm.
    pub metres: FrameScores,
    /// The ground truth's unit sphere; F-Score at 1 % of its radius.
    pub unit_sphere: FrameScores,
}

impl Scores {
    /// The scores in `frame`.
    #[must_use]
    pub fn of(&self, frame: Frame) -> &FrameScores {
        match frame {
            Frame::Metres => &self.metres,
            Frame::UnitSphere => &self.unit_sphere,
        }
    }
}

/// The three figures of the paper's completion table.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Figures {
    /// CD-ℓ2 in the frame's units squared (the tables show ×10⁴).
    pub cd_l2: f64,
    /// F-Score@1 %.
    pub fscore: f64,
    /// Density-aware chamfer distance.
    pub dcd: f64,
}

impl From<&CompletionMetrics> for Figures {
    fn from(m: &CompletionMetrics) -> Self {
        Self {
            cd_l2: m.cd_l2,
            fscore: m.fscore,
            dcd: m.dcd,
        }
    }
}

/// One benchmark sample's results.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct SampleResult {
    /// Its index in the stream.
    pub index: usize,
    /// What the per-category table groups it by: the category (procedural) or the YCB
    /// object id.
    pub group: String,
    /// The category prompt the pipeline was given.
    pub category: CategoryPrompt,
    /// Which prior served it ([`crate::generate::FittedPrior::describe`]).
    pub prior: Option<String>,
    /// A family prior's up axis in the object frame (`None`: generic, no prior, or a family
    /// whose +y is not its top at rest).
    pub prior_up: Option<[f32; 3]>,
    /// Object seed.
    pub object_seed: u64,
    /// The task sentence.
    pub task: String,
    /// Ground-truth task parts.
    pub task_parts: Vec<String>,
    /// The input alone against the ground truth (what completion starts from).
    pub input: Scores,
    /// The floor: a second, independent sample of the true surface (what a perfect
    /// completion scores).
    pub floor: Scores,
    /// Per variant, in [`Variant::ALL`] order (only `Full` without ablations).
    pub variants: Vec<(Variant, Scores)>,
    /// The candidate the DAE chose (full method).
    pub chosen: usize,
    /// Each fused candidate's CD-ℓ2 against the truth (metres, object frame), before
    /// restoration: how the DAE's choice ranks among them ([`report::Ranking`]).
    pub candidates: Vec<f64>,
    /// Each candidate's logit `Σ(½ − μ_j)` from the shape model (the plausibility before its
    /// sigmoid, which saturates), in the same order.
    pub logits: Vec<f64>,
    /// The full method's grasps against the true mesh, when asked for.
    pub grasps: Option<GraspFigures>,
}

/// The grasps of one sample, against the true mesh (means over its K grasps).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct GraspFigures {
    /// Grasps.
    pub count: usize,
    /// Mean penetration depth, cm.
    pub depth_cm: f64,
    /// Mean penetration volume, cm³.
    pub volume_cm3: f64,
    /// Share of grasps in contact, %.
    pub contact_percent: f64,
}

/// The whole evaluation.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct EvalReport {
    /// What ran.
    pub params: EvalParams,
    /// The shape model's name.
    pub model: String,
    /// Every sample.
    pub samples: Vec<SampleResult>,
    /// The tables: metres first, then the unit sphere ([`report::tables`]).
    pub tables: Vec<Table>,
    /// Each ablation against the full method on the same samples (metres).
    pub separation: Vec<report::Separation>,
    /// Per-category means (metres).
    pub categories: Vec<report::CategoryRow>,
    /// Per category: the full method against the input, and upside-down priors.
    pub headline: report::Headline,
    /// How the DAE's choice ranks among the candidates ([`report::ranking`]).
    pub ranking: Option<report::Ranking>,
    /// The full method's grasps over the samples, when asked for.
    pub grasps: Option<report::GraspRow>,
}

/// Why the evaluation failed.
#[derive(Debug, thiserror::Error)]
pub enum EvalError {
    /// A parameter out of range.
    #[error("invalid evaluation parameter: {0}")]
    Invalid(String),
    /// Making a sample failed.
    #[error("sample {index}: {detail}")]
    Sample {
        /// Which.
        index: usize,
        /// What failed.
        detail: String,
    },
    /// The pipeline failed on a sample.
    #[error("sample {index}: {source}")]
    Pipeline {
        /// Which.
        index: usize,
        /// The error.
        #[source]
        source: PipelineError,
    },
    /// A metric could not be computed.
    #[error("sample {index}: metrics: {source}")]
    Metrics {
        /// Which.
        index: usize,
        /// The error.
        #[source]
        source: GeomError,
    },
    /// The evaluation was cancelled.
    #[error("cancelled")]
    Cancelled,
}

/// A benchmark sample: the partial scan, the ground truth and its task region.
#[derive(Debug, Clone)]
pub struct Sample {
    /// The per-category table's group (category, or YCB id).
    pub group: String,
    /// The category prompt.
    pub category: CategoryPrompt,
    /// Object seed.
    pub object_seed: u64,
    /// Intent of the task.
    pub intent: Intent,
    /// The task sentence.
    pub task: String,
    /// Ground-truth task parts.
    pub task_parts: Vec<String>,
    /// The partial scan (part labels kept).
    pub partial: PointCloud,
    /// The true mesh (object frame), what grasps are measured against.
    pub mesh: crate::cloud::TriMesh,
    /// The complete surface sample (16 384 points: dense ground truth).
    pub complete: Vec<[f32; 3]>,
    /// A second, independent 2048-point sample of the same surface (the floor).
    pub floor: Vec<[f32; 3]>,
    /// Where the scan camera was (object frame).
    pub sensor: [f32; 3],
    /// Which complete points are in the task region.
    pub task_mask: Vec<bool>,
}

/// Points of the floor sample (the prediction's size).
pub const FLOOR_POINTS: usize = 2048;
/// Mixed into the object seed for the floor sample's seed.
const FLOOR_SEED: u64 = 0x00f1_0025_eed5;

/// Sample `index` of the stream `seed`.
///
/// # Errors
/// [`EvalError::Sample`] when the scan sees too little of the object.
pub fn sample(seed: u64, index: usize) -> Result<Sample, EvalError> {
    let fail = |detail: String| EvalError::Sample { index, detail };
    let category = Category::ALL[index % Category::ALL.len()];
    let intent = Intent::ALL[(index / Category::ALL.len()) % Intent::ALL.len()];
    let object_seed = OBJECT_SEED_BASE + seed * 100_000 + index as u64;
    let object = generate(category, object_seed);
    let params = ScanParams {
        views: 1,
        seed: object_seed,
        viewpoints: Viewpoints::Elevation {
            min_deg: 15.0,
            max_deg: 60.0,
        },
        ..ScanParams::default()
    };
    let view = scan(&object.mesh, &params)
        .map_err(|e| fail(e.to_string()))?
        .into_iter()
        .next()
        .ok_or_else(|| fail("the scanner made no view".into()))?;
    let task_parts: Vec<String> = intent_parts(category, intent)
        .iter()
        .map(|&p| p.to_owned())
        .collect();
    let task_mask = match view.complete.attributes.get(crate::cloud::PART) {
        Some(Attribute::Label { values, names }) => values
            .iter()
            .map(|&v| {
                names
                    .get(v as usize)
                    .is_some_and(|n| task_parts.iter().any(|p| p == n))
            })
            .collect(),
        _ => return Err(fail("the complete cloud has no part labels".into())),
    };
    // Another seed than the scan's complete cloud: an independent sample.
    let floor = sample_outer_surface(&object.mesh, FLOOR_POINTS, object_seed ^ FLOOR_SEED)
        .map_err(|e| fail(e.to_string()))?
        .positions;
    Ok(Sample {
        group: category.name().to_owned(),
        mesh: object.mesh,
        floor,
        category: category.into(),
        object_seed,
        intent,
        task: task_sentence(category, intent),
        task_parts,
        sensor: view.camera.pose.position,
        partial: view.partial,
        complete: view.complete.positions,
        task_mask,
    })
}

/// YCB test object `obj`'s scan `j` (see [`EvalParams::scans`]): a virtual scan of the
/// scanned mesh `mesh` (already in the y-up frame, [`ycb::load`]).
///
/// # Errors
/// [`EvalError::Sample`] when the scan sees too little of the object.
pub fn ycb_sample(
    mesh: &crate::cloud::TriMesh,
    obj: &ycb::ObjectRow,
    j: usize,
    seed: u64,
    index: usize,
) -> Result<Sample, EvalError> {
    let fail = |detail: String| EvalError::Sample {
        index,
        detail: format!("{}: {detail}", obj.id),
    };
    let intent = if j.is_multiple_of(2) {
        Intent::Hold
    } else {
        Intent::Use
    };
    let elevation = [20.0_f32, 35.0, 50.0, 65.0][j % 4].to_radians();
    let azimuth = (37.0 + 97.0 * j as f32).to_radians();
    let direction = [
        elevation.cos() * azimuth.cos(),
        elevation.sin(),
        elevation.cos() * azimuth.sin(),
    ];
    // Apart from the procedural stream's seeds (those stay below 50 000 per stream).
    let scan_seed = OBJECT_SEED_BASE + seed * 100_000 + 50_000 + index as u64;
    let params = ScanParams {
        views: 1,
        seed: scan_seed,
        viewpoints: Viewpoints::Directions(vec![direction]),
        dropout: 0.05,
        ..ScanParams::default()
    };
    let view = scan(mesh, &params)
        .map_err(|e| fail(e.to_string()))?
        .into_iter()
        .next()
        .ok_or_else(|| fail("the scanner made no view".into()))?;
    let b = mesh
        .bounds()
        .ok_or_else(|| fail("the mesh has no extent".into()))?;
    let task_mask = ycb::task_mask(&view.complete.positions, (b.min[1], b.max[1]), intent);
    let rule = if intent == Intent::Hold {
        ycb::HOLD
    } else {
        ycb::USE
    };
    let floor = sample_outer_surface(mesh, FLOOR_POINTS, scan_seed ^ FLOOR_SEED)
        .map_err(|e| fail(e.to_string()))?
        .positions;
    Ok(Sample {
        group: obj.id.clone(),
        mesh: mesh.clone(),
        category: CategoryPrompt::new(&obj.prompt).map_err(|e| fail(e.to_string()))?,
        object_seed: scan_seed,
        intent,
        task: if intent == Intent::Hold {
            obj.hold.clone()
        } else {
            obj.use_task.clone()
        },
        task_parts: vec![format!(
            "height band {:.2}-{:.2} (rule)",
            rule.from, rule.to
        )],
        sensor: view.camera.pose.position,
        partial: view.partial,
        complete: view.complete.positions,
        floor,
        task_mask,
    })
}

/// Scores `pred` against the sample's ground truth in both frames (see the module docs).
///
/// # Errors
/// [`GeomError`] on empty clouds.
pub fn score(pred: &[[f32; 3]], s: &Sample) -> Result<Scores, GeomError> {
    let norm = Normalization::from_ground_truth(&s.complete, Normalize::UnitSphere)?;
    Ok(Scores {
        metres: frame_scores(pred, &s.complete, &s.task_mask)?,
        unit_sphere: frame_scores(&norm.apply(pred), &norm.apply(&s.complete), &s.task_mask)?,
    })
}

/// The figures of `pred` against `gt`, as given (no normalisation), overall and on the
/// task region `task_mask` of `gt`.
fn frame_scores(
    pred: &[[f32; 3]],
    gt: &[[f32; 3]],
    task_mask: &[bool],
) -> Result<FrameScores, GeomError> {
    let params = MetricsParams {
        normalize: Normalize::None,
        ..MetricsParams::default()
    };
    let overall = Figures::from(&completion_metrics(pred, gt, &params)?);
    let gt_task: Vec<[f32; 3]> = gt
        .iter()
        .zip(task_mask)
        .filter(|(_, m)| **m)
        .map(|(p, _)| *p)
        .collect();
    let tree = KdTree::new(gt);
    let pred_task: Vec<[f32; 3]> = pred
        .iter()
        .filter(|p| tree.nearest(p).is_some_and(|n| task_mask[n.index]))
        .copied()
        .collect();
    let task = if pred_task.is_empty() || gt_task.is_empty() {
        None
    } else {
        Some(Figures::from(&completion_metrics(
            &pred_task, &gt_task, &params,
        )?))
    };
    Ok(FrameScores { overall, task })
}

/// Runs the benchmark; `progress(done, total)` after each sample.
///
/// # Errors
/// [`EvalError`] naming the sample that failed.
pub fn run(
    params: &EvalParams,
    model: &Arc<dyn ShapeModel>,
    cancel: &AtomicBool,
    progress: &mut dyn FnMut(usize, usize),
) -> Result<EvalReport, EvalError> {
    run_with_grasps(params, model, None, cancel, progress)
}

/// [`run`] with a grasp model for [`EvalParams::grasps`].
///
/// # Errors
/// [`EvalError`] naming the sample that failed; [`EvalError::Invalid`] when grasps are
/// asked for without a model.
pub fn run_with_grasps(
    params: &EvalParams,
    model: &Arc<dyn ShapeModel>,
    grasp_model: Option<&Arc<dyn GraspModel>>,
    cancel: &AtomicBool,
    progress: &mut dyn FnMut(usize, usize),
) -> Result<EvalReport, EvalError> {
    if params.grasps > 0 && grasp_model.is_none() {
        return Err(EvalError::Invalid("grasps need a grasp model".into()));
    }
    if params.count == 0 || params.scans == 0 {
        return Err(EvalError::Invalid(
            "count and scans must be at least 1".into(),
        ));
    }
    let ycb_objects = match params.benchmark {
        Benchmark::Procedural => Vec::new(),
        Benchmark::Ycb(split) => {
            let dir = ycb::dir().map_err(|e| EvalError::Invalid(e.to_string()))?;
            let ids = ycb::ids(&dir, split).map_err(|e| EvalError::Invalid(e.to_string()))?;
            if let Some(bad) = params.objects.iter().find(|o| !ids.contains(o)) {
                return Err(EvalError::Invalid(format!(
                    "{bad} is not an object of this YCB split (it has {})",
                    ids.join(", ")
                )));
            }
            // Each object keeps its place in the whole split, so its scans (seeded by
            // sample index) are the same with `objects` as without.
            ids.into_iter()
                .enumerate()
                .filter(|(_, id)| params.objects.is_empty() || params.objects.contains(id))
                .map(|(place, id)| (dir.clone(), id, place))
                .collect()
        }
    };
    let total = match params.benchmark {
        Benchmark::Procedural => params.count,
        Benchmark::Ycb(_) => params.count.min(ycb_objects.len() * params.scans),
    };
    let mut samples = Vec::with_capacity(total);
    let mut mesh: Option<(String, crate::cloud::TriMesh)> = None;
    for index in 0..total {
        if cancel.load(std::sync::atomic::Ordering::Relaxed) {
            return Err(EvalError::Cancelled);
        }
        let s = if let Benchmark::Ycb(_) = params.benchmark {
            let (dir, id, place) = &ycb_objects[index / params.scans];
            let scan = index % params.scans;
            let stream = place * params.scans + scan;
            let fail = |detail: String| EvalError::Sample { index, detail };
            let obj = ycb::row(id);
            if mesh.as_ref().is_none_or(|(m, _)| m != id) {
                let m = ycb::load(dir, id).map_err(|e| fail(e.to_string()))?;
                mesh = Some((id.clone(), m));
            }
            let (_, m) = mesh.as_ref().ok_or_else(|| fail("no mesh".into()))?;
            ycb_sample(m, &obj, scan, params.seed, stream)?
        } else {
            sample(params.seed, index)?
        };
        samples.push(evaluate_sample(params, model, grasp_model, index, &s)?);
        progress(index + 1, total);
    }
    let variants: &[Variant] = if params.ablations {
        &Variant::ALL
    } else {
        &[Variant::Full]
    };
    let categories = report::categories(&samples, variants);
    let headline = report::headline(&samples, &categories);
    Ok(EvalReport {
        params: params.clone(),
        model: model.name(),
        tables: report::tables(&samples, variants),
        grasps: report::grasps(&samples),
        separation: report::separation(&samples, variants),
        categories,
        headline,
        ranking: report::ranking(&samples),
        samples,
    })
}

/// One sample through the pipeline (and stage 9 with `params.grasps`), scored as
/// [`run`] scores it; `index` names it in errors. For a test that needs one scan of an
/// object rather than the run's whole stream.
///
/// # Errors
/// The pipeline's and the metrics' errors, named by `index`.
#[allow(clippy::too_many_lines)] // the pipeline, stage 9, then each ablation on its cache
pub fn evaluate_sample(
    params: &EvalParams,
    model: &Arc<dyn ShapeModel>,
    grasp_model: Option<&Arc<dyn GraspModel>>,
    index: usize,
    s: &Sample,
) -> Result<SampleResult, EvalError> {
    let metrics =
        |pred: &[[f32; 3]]| score(pred, s).map_err(|source| EvalError::Metrics { index, source });
    let pipeline_error = |source| EvalError::Pipeline { index, source };
    let mut p = PipelineParams {
        seed: params.seed,
        ..PipelineParams::default()
    };
    p.generate.scales.clone_from(&params.scales);
    if let Some(fuse) = params.fuse {
        p.fuse = fuse;
    }
    if params.sensor || params.generic || params.prior.is_some() {
        let base = params.prior.clone().unwrap_or_default();
        p.generate.generator = GeneratorSpec::Prior(PriorParams {
            sensor: if params.sensor {
                Some(s.sensor)
            } else {
                base.sensor
            },
            generic_only: params.generic || base.generic_only,
            ..base
        });
    }
    let mut pipeline = Pipeline::new(p, Some(Arc::clone(model)));
    pipeline.set_input(PipelineInput {
        cloud: s.partial.clone(),
        category: s.category.clone(),
        task: s.task.clone(),
    });
    pipeline.run_quiet(Stage::Restore).map_err(pipeline_error)?;
    let missing = |what: &str| EvalError::Sample {
        index,
        detail: format!("the pipeline left no {what}"),
    };
    let input = pipeline
        .input_output()
        .ok_or_else(|| missing("input"))?
        .cloud
        .positions
        .clone();
    let restore = pipeline
        .restore_output()
        .ok_or_else(|| missing("restoration"))?;
    let chosen = restore.chosen;
    let fitted = pipeline.generate_output().and_then(|g| g.prior.as_ref());
    let prior = fitted.map(crate::generate::FittedPrior::describe);
    let prior_up = fitted
        .filter(|f| f.category.is_some_and(Category::rests_upright))
        .map(crate::generate::FittedPrior::up);
    let full = metrics(&restore.restored.positions)?;
    let candidates = pipeline
        .fuse_output()
        .ok_or_else(|| missing("fused candidates"))?
        .candidates
        .iter()
        .map(|c| metrics(&c.positions).map(|m| m.metres.overall.cd_l2))
        .collect::<Result<Vec<_>, _>>()?;
    let logits = pipeline
        .score_output()
        .ok_or_else(|| missing("scores"))?
        .kl_terms
        .iter()
        .map(|t| t.iter().map(|&v| f64::from(v)).sum())
        .collect();
    if let Some(dir) = &params.dump {
        dump_sample(dir, index, s, &pipeline, &input, &restore.restored).map_err(|e| {
            EvalError::Sample {
                index,
                detail: format!("dumping its clouds: {e}"),
            }
        })?;
    }
    let grasps = match grasp_model {
        Some(gm) if params.grasps > 0 => {
            // Stage 9 on the restored shape, against the true mesh.
            let object = GraspObject::new(s.mesh.clone(), s.group.clone()).map_err(|e| {
                EvalError::Sample {
                    index,
                    detail: format!("the true mesh as a grasp object: {e}"),
                }
            })?;
            pipeline.set_grasp_model(Some(Arc::clone(gm)));
            pipeline.set_object(Some(Arc::new(object)));
            pipeline.params.grasp.k = params.grasps;
            // The refinement knows what a run knows: the restored shape, not the truth.
            pipeline.params.grasp.refine.against = RefineAgainst::Shape;
            pipeline.run_quiet(Stage::Grasp).map_err(pipeline_error)?;
            let g = pipeline.grasp_output().ok_or_else(|| missing("grasps"))?;
            Some(GraspFigures {
                count: g.summary.grasps,
                depth_cm: f64::from(g.summary.mean_penetration_depth_cm),
                volume_cm3: f64::from(g.summary.mean_penetration_volume_cm3),
                contact_percent: f64::from(g.summary.contact_ratio_percent),
            })
        }
        _ => None,
    };
    let mut variants = Vec::new();
    if params.ablations {
        // w/o TCG: the input is the only candidate.
        let restored = model.restore(&input).map_err(|e| EvalError::Sample {
            index,
            detail: format!("the model on the input: {e}"),
        })?;
        variants.push((Variant::WithoutTcg, metrics(&restored)?));
        // w/o TSR: the min-chamfer fused candidate.
        let fused = pipeline
            .fuse_output()
            .ok_or_else(|| missing("fused candidates"))?;
        let mut best: Option<(f64, &PointCloud)> = None;
        for c in &fused.candidates {
            let cd = chamfer_l2(&c.positions, &input)
                .map_err(|source| EvalError::Metrics { index, source })?;
            if best.is_none_or(|(b, _)| cd < b) {
                best = Some((cd, c));
            }
        }
        let (_, closest) = best.ok_or_else(|| missing("candidate"))?;
        variants.push((Variant::WithoutTsr, metrics(&closest.positions)?));
        // w/o TOSC: no task term in the alignment (stages 0–4 are reused from the cache).
        pipeline.params.align.icp.w_task = 0.0;
        pipeline.run_quiet(Stage::Restore).map_err(pipeline_error)?;
        let generic = pipeline
            .restore_output()
            .ok_or_else(|| missing("restoration"))?;
        variants.push((Variant::WithoutTosc, metrics(&generic.restored.positions)?));
    }
    variants.push((Variant::Full, full));
    Ok(SampleResult {
        index,
        group: s.group.clone(),
        category: s.category.clone(),
        prior,
        prior_up,
        object_seed: s.object_seed,
        task: s.task.clone(),
        task_parts: s.task_parts.clone(),
        input: metrics(&input)?,
        floor: metrics(&s.floor)?,
        grasps,
        variants,
        chosen,
        candidates,
        logits,
    })
}

/// Writes sample `index`'s clouds under `dir/NNN_GROUP/` (see [`EvalParams::dump`]).
fn dump_sample(
    dir: &std::path::Path,
    index: usize,
    s: &Sample,
    pipeline: &Pipeline,
    input: &[[f32; 3]],
    restored: &PointCloud,
) -> Result<(), crate::cloud::io::IoError> {
    use crate::cloud::io::{IoError, atomic_write, write_cloud};
    let case = dir.join(format!("{index:03}_{}", s.group.replace(['/', ' '], "_")));
    std::fs::create_dir_all(&case).map_err(|e| IoError::new(&case, e))?;
    write_cloud(
        &case.join("input.ply"),
        &PointCloud::from_positions(input.to_vec()),
    )?;
    write_cloud(
        &case.join("truth.ply"),
        &PointCloud::from_positions(s.complete.clone()),
    )?;
    write_cloud(&case.join("restored.ply"), restored)?;
    if let Some(fused) = pipeline.fuse_output() {
        for (i, c) in fused.candidates.iter().enumerate() {
            write_cloud(&case.join(format!("candidate_{i}.ply")), c)?;
        }
    }
    let about = serde_json::json!({
        "what": "a virtual scan of the object's mesh by the project's scanner (not a real scan)",
        "group": s.group,
        "category": s.category.text(),
        "task": s.task,
        "sensor": s.sensor,
        "object_seed": s.object_seed,
    });
    let text = serde_json::to_string_pretty(&about).unwrap_or_default();
    atomic_write(&case.join("sample.json"), |w| w.write_all(text.as_bytes()))
}
