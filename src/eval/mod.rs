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
//! Metrics are computed after normalising both clouds by the ground truth's unit sphere
//! (so the task-region figures share the object's units): CD-ℓ2 (×10⁴ in the table),
//! F-Score@1 %, DCD, overall and on the task region (the predicted points whose nearest
//! ground-truth point is in the task region, against those ground-truth points).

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
use crate::pipeline::{Pipeline, PipelineError, PipelineInput, PipelineParams, ShapeModel, Stage};
use crate::shapes::OBJECT_SEED_BASE;
use crate::shapes::lexicon::{Intent, intent_parts, task_sentence};
use crate::shapes::scanner::{ScanParams, Viewpoints, scan};
use crate::shapes::{Category, generate};

/// What to evaluate.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct EvalParams {
    /// Samples (the categories in turn, the intents in turn).
    pub count: usize,
    /// Seed of the sample stream (objects, scans) and of the pipeline.
    pub seed: u64,
    /// Control scales λ of the candidates.
    pub scales: Vec<f32>,
    /// Whether to run the ablations besides the full method.
    pub ablations: bool,
    /// Give the prior generator the scan camera's position (`PriorParams::sensor`; the
    /// reference's `viewpoint.json` carries it too). Default false: the estimated view.
    pub sensor: bool,
}

impl Default for EvalParams {
    fn default() -> Self {
        Self {
            count: 22,
            seed: 0,
            scales: PipelineParams::default().generate.scales,
            ablations: true,
            sensor: false,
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

/// The metrics of one prediction.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Scores {
    /// Against the whole ground truth.
    pub overall: Figures,
    /// On the task region (`None` when the prediction has no point there).
    pub task: Option<Figures>,
}

/// The three figures of the paper's completion table.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Figures {
    /// CD-ℓ2 in normalised units (the table shows ×10⁴).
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
    /// Category.
    pub category: Category,
    /// Object seed.
    pub object_seed: u64,
    /// The task sentence.
    pub task: String,
    /// Ground-truth task parts.
    pub task_parts: Vec<String>,
    /// The input alone against the ground truth (what completion starts from).
    pub input: Scores,
    /// Per variant, in [`Variant::ALL`] order (only `Full` without ablations).
    pub variants: Vec<(Variant, Scores)>,
    /// The candidate the DAE chose (full method).
    pub chosen: usize,
}

/// Means over the samples of one row.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Row {
    /// Overall.
    pub overall: Figures,
    /// Task region (over the samples where it is defined).
    pub task: Figures,
    /// Samples where the task-region figures were defined.
    pub task_samples: usize,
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
    /// The input row, then one row per variant.
    pub rows: Vec<(String, Row)>,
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
    /// Category.
    pub category: Category,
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
    /// The complete surface sample.
    pub complete: Vec<[f32; 3]>,
    /// Where the scan camera was (object frame).
    pub sensor: [f32; 3],
    /// Which complete points are in the task region.
    pub task_mask: Vec<bool>,
}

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
    Ok(Sample {
        category,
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

/// Scores `pred` against the sample's ground truth (see the module docs).
///
/// # Errors
/// [`GeomError`] on empty clouds.
pub fn score(pred: &[[f32; 3]], s: &Sample) -> Result<Scores, GeomError> {
    let norm = Normalization::from_ground_truth(&s.complete, Normalize::UnitSphere)?;
    let gt = norm.apply(&s.complete);
    let pred = norm.apply(pred);
    let params = MetricsParams {
        normalize: Normalize::None,
        ..MetricsParams::default()
    };
    let overall = Figures::from(&completion_metrics(&pred, &gt, &params)?);
    let gt_task: Vec<[f32; 3]> = gt
        .iter()
        .zip(&s.task_mask)
        .filter(|(_, m)| **m)
        .map(|(p, _)| *p)
        .collect();
    let tree = KdTree::new(&gt);
    let pred_task: Vec<[f32; 3]> = pred
        .iter()
        .filter(|p| tree.nearest(p).is_some_and(|n| s.task_mask[n.index]))
        .copied()
        .collect();
    let task = if pred_task.is_empty() || gt_task.is_empty() {
        None
    } else {
        Some(Figures::from(&completion_metrics(
            &pred_task, &gt_task, &params,
        )?))
    };
    Ok(Scores { overall, task })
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
    if params.count == 0 {
        return Err(EvalError::Invalid("count must be at least 1".into()));
    }
    let mut samples = Vec::with_capacity(params.count);
    for index in 0..params.count {
        if cancel.load(std::sync::atomic::Ordering::Relaxed) {
            return Err(EvalError::Cancelled);
        }
        samples.push(evaluate_sample(params, model, index)?);
        progress(index + 1, params.count);
    }
    let mut rows = vec![(
        "input".to_owned(),
        mean_row(samples.iter().map(|s| &s.input)),
    )];
    let variants: &[Variant] = if params.ablations {
        &Variant::ALL
    } else {
        &[Variant::Full]
    };
    for &v in variants {
        rows.push((
            v.label().to_owned(),
            mean_row(
                samples
                    .iter()
                    .filter_map(|s| s.variants.iter().find(|(w, _)| *w == v).map(|(_, r)| r)),
            ),
        ));
    }
    Ok(EvalReport {
        params: params.clone(),
        model: model.name(),
        samples,
        rows,
    })
}

fn evaluate_sample(
    params: &EvalParams,
    model: &Arc<dyn ShapeModel>,
    index: usize,
) -> Result<SampleResult, EvalError> {
    let s = sample(params.seed, index)?;
    let metrics =
        |pred: &[[f32; 3]]| score(pred, &s).map_err(|source| EvalError::Metrics { index, source });
    let pipeline_error = |source| EvalError::Pipeline { index, source };
    let mut p = PipelineParams {
        seed: params.seed,
        ..PipelineParams::default()
    };
    p.generate.scales.clone_from(&params.scales);
    if params.sensor {
        p.generate.generator = GeneratorSpec::Prior(PriorParams {
            sensor: Some(s.sensor),
            ..PriorParams::default()
        });
    }
    let mut pipeline = Pipeline::new(p, Some(Arc::clone(model)));
    pipeline.set_input(PipelineInput {
        cloud: s.partial.clone(),
        category: s.category,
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
    let full = metrics(&restore.restored.positions)?;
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
        category: s.category,
        object_seed: s.object_seed,
        task: s.task.clone(),
        task_parts: s.task_parts.clone(),
        input: metrics(&input)?,
        variants,
        chosen,
    })
}

fn mean_row<'a>(scores: impl Iterator<Item = &'a Scores>) -> Row {
    let mut overall = [0.0; 3];
    let mut task = [0.0; 3];
    let (mut n, mut nt) = (0_usize, 0_usize);
    for s in scores {
        n += 1;
        overall[0] += s.overall.cd_l2;
        overall[1] += s.overall.fscore;
        overall[2] += s.overall.dcd;
        if let Some(t) = s.task {
            nt += 1;
            task[0] += t.cd_l2;
            task[1] += t.fscore;
            task[2] += t.dcd;
        }
    }
    let mean = |v: [f64; 3], k: usize| {
        let k = k.max(1) as f64;
        Figures {
            cd_l2: v[0] / k,
            fscore: v[1] / k,
            dcd: v[2] / k,
        }
    };
    Row {
        overall: mean(overall, n),
        task: mean(task, nt),
        task_samples: nt,
    }
}

/// The report as a markdown table in the paper's form (Table 2's columns, Table 4's
/// rows), with what ran under it.
#[must_use]
pub fn markdown(report: &EvalReport) -> String {
    use std::fmt::Write as _;
    let mut out = String::new();
    let _ = writeln!(
        out,
        "| method | CD-ℓ2 ×10⁴ ↓ | F@1% ↑ | DCD ↓ | task CD-ℓ2 ×10⁴ ↓ | task F@1% ↑ | task DCD ↓ |"
    );
    let _ = writeln!(out, "| --- | --- | --- | --- | --- | --- | --- |");
    for (name, r) in &report.rows {
        let _ = writeln!(
            out,
            "| {name} | {:.2} | {:.3} | {:.3} | {:.2} | {:.3} | {:.3} |",
            r.overall.cd_l2 * 1e4,
            r.overall.fscore,
            r.overall.dcd,
            r.task.cd_l2 * 1e4,
            r.task.fscore,
            r.task.dcd,
        );
    }
    let task_samples = report.rows.last().map_or(0, |(_, r)| r.task_samples);
    let _ = writeln!(
        out,
        "\n{} procedural samples (stream seed {}; the 11 categories and 4 intents in turn), \
         λ = {:?}, model {}; task-region figures over {task_samples} samples; the prior \
         fitted {}. Clouds normalised by the ground truth's unit sphere.",
        report.samples.len(),
        report.params.seed,
        report.params.scales,
        report.model,
        if report.params.sensor {
            "from each scan's camera (--sensor)"
        } else {
            "from the estimated view"
        }
    );
    out
}
