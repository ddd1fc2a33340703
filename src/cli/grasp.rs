//! `tosc grasp SHAPE --task "…"`: `FlowGrasp` grasps on a shape (stage 9), with their
//! metrics against the object (stage 10's grasp half), written as hand meshes, vectors and
//! the whole flow, and recorded to Rerun.

use std::path::{Path, PathBuf};

use anyhow::Context;
use clap::{Args, ValueEnum};
use npyz::WriterBuilder;
use serde::Serialize;

use super::GlobalArgs;
use super::common::{RecordArgs, emit, finish_recording, load, load_mask};
use crate::cloud::io::{Geometry, atomic_write, read_cloud, write_mesh};
use crate::cloud::{PointCloud, TriMesh};
use crate::flowgrasp::{Flow, FlowGraspInfo, SampleParams, Solver, UpFrame};
use crate::geom::kdtree::KdTree;
use crate::geom::sampling::sample_mesh;
use crate::grasp::refine::RefineParams;
use crate::grasp::{Diversity, GraspMetrics, MetricParams, PhysicsParams, Summary};
use crate::models::Backend;
use crate::pipeline::ShapeModel;
use crate::pipeline::grasp::{
    FlowGraspModel, GraspModelSpec, GraspObject, GraspOutput, GraspParams, GraspTarget,
    RefineReport, UpSource, grasp,
};
use crate::record::GraspLogger;
use crate::shapes::lexicon::task_parts;
use crate::shapes::{Category, CategoryPrompt};

/// Points a mesh SHAPE is sampled to (the model's `tosc.n_points`).
const MESH_SAMPLES: usize = 2048;

/// The ODE integrator, as on the command line.
#[derive(Debug, Clone, Copy, ValueEnum)]
pub enum SolverArg {
    /// Explicit Euler (the reference).
    Euler,
    /// Explicit midpoint (2 velocity calls per step).
    Midpoint,
    /// Classic Runge–Kutta (4 calls per step).
    Rk4,
}

impl From<SolverArg> for Solver {
    fn from(s: SolverArg) -> Self {
        match s {
            SolverArg::Euler => Self::Euler,
            SolverArg::Midpoint => Self::Midpoint,
            SolverArg::Rk4 => Self::Rk4,
        }
    }
}

/// Arguments of `tosc grasp`.
#[derive(Debug, Args)]
pub struct GraspArgs {
    /// The shape to grasp: a cloud (e.g. `tosc run`'s restored shape) or a mesh (sampled to
    /// 2048 points), object frame, metres.
    pub shape: PathBuf,
    /// Task text, e.g. "pour water from the mug".
    #[arg(long)]
    pub task: String,
    /// The task region: a mask file (NPY, JSON indices or 0/1 text, one flag per SHAPE
    /// point), `@NAME` (a mask attribute of SHAPE), or a cloud file with a `task` mask
    /// (as `tosc run -o` writes; transferred by nearest point). Without it: SHAPE's own
    /// `task` mask, else its part labels through the task lexicon, else the whole shape.
    #[arg(long)]
    pub mask: Option<String>,
    /// Category for the task lexicon (default: the one whose parts SHAPE's labels name).
    #[arg(long)]
    pub category: Option<String>,
    /// The ground-truth object mesh the metrics are measured against (default: SHAPE, a
    /// mesh as it is, a cloud as oriented points).
    #[arg(long)]
    pub object: Option<PathBuf>,
    // Flags left out keep `GraspParams::default()`'s value, named in each help text.
    /// Grasps to sample (default 20).
    #[arg(short, long)]
    pub k: Option<usize>,
    /// ODE steps from noise (t = 0) to grasps (t = 1) (default 10).
    #[arg(long)]
    pub steps: Option<usize>,
    /// ODE integrator (default euler).
    #[arg(long, value_enum)]
    pub solver: Option<SolverArg>,
    /// Seed of the noise (default 0).
    #[arg(long)]
    pub seed: Option<u64>,
    /// SHAPE's up axis: `x`, `y`, `z`, `-x`, `-y`, `-z` or `X,Y,Z`. The shipped model was
    /// trained on objects standing along +y; a shape standing along another axis (a z-up
    /// scan) is turned upright to encode it and the grasps are turned back. Default: found
    /// (gravity from `--sensor`, a table under the object, else the resting face of the
    /// shape in which the DAE finds it most plausible); the report says which.
    #[arg(long)]
    pub up: Option<UpFrame>,
    /// The scan's camera file: its `"up"` is gravity's up in SHAPE's frame.
    #[arg(long, value_name = "FILE")]
    pub sensor: Option<PathBuf>,
    /// `shadow` (bundled) or `mano:FILE.npz`; the model must be trained for it.
    #[arg(long, default_value = "shadow")]
    pub hand: String,
    /// The model: a folder with `flowgrasp_encoder.onnx` and `flowgrasp_velocity.onnx`, or
    /// the encoder file (default: `assets/models/`).
    #[arg(long)]
    pub model: Option<PathBuf>,
    /// `tract` or `ort:/path/libonnxruntime.so`.
    #[arg(long, default_value = "tract")]
    pub backend: String,
    /// A user ONNX text encoder (docs/models.md), with `--tokenizer`.
    #[arg(long, requires = "tokenizer")]
    pub text_encoder: Option<PathBuf>,
    /// The text encoder's word → id vocabulary (JSON).
    #[arg(long, requires = "text_encoder")]
    pub tokenizer: Option<PathBuf>,
    /// Also run the simulated tests (displacement under gravity, six directions).
    #[arg(long)]
    pub physics: bool,
    /// Refinement iterations against the object after sampling (default 40; 0: the grasps
    /// as sampled). Shadow hand only.
    #[arg(long, value_name = "N")]
    pub refine: Option<usize>,
    /// Contact threshold, metres (default 0.005).
    #[arg(long)]
    pub contact_threshold: Option<f32>,
    /// Penetration-volume lattice pitch, metres (default 0.005).
    #[arg(long)]
    pub voxel: Option<f32>,
    /// Write `grasp_KK.ply` (hand meshes, object frame), `grasps.npy` (K×D physical),
    /// `grasps.json`, `flow.npy` (steps+1 × K × D, normalised, the model's frame) and
    /// `report.json` here.
    #[arg(short, long)]
    pub output: Option<PathBuf>,
    /// Hand meshes logged at every ODE step in a recording (every hand gets points per
    /// step and its mesh at the last).
    #[arg(long, default_value_t = 1)]
    pub flow_hands: usize,
    /// Rerun: the shape, task region, hands, flow and metrics (docs/recording.md).
    #[command(flatten)]
    pub record: RecordArgs,
}

/// Where the task region came from.
#[derive(Debug, Clone, Serialize)]
struct TaskRegion {
    source: String,
    parts: Vec<String>,
    points: usize,
}

#[derive(Debug, Serialize)]
struct GraspReport {
    k: usize,
    /// Physical units: metres, radians, object frame.
    vector: Vec<f32>,
    metrics: GraspMetrics,
}

#[derive(Debug, Serialize)]
struct Report {
    shape: PathBuf,
    task: String,
    hand: String,
    model: FlowGraspInfo,
    text_encoder: String,
    params: SampleParams,
    task_region: TaskRegion,
    /// SHAPE's up axis (the model's +y in the object frame).
    up: [f32; 3],
    /// Where it came from.
    up_source: UpSource,
    /// The shape's bounding-box centre in the model's frame (translations of `flow.npy`
    /// are relative to it).
    centre: [f32; 3],
    object_kind: &'static str,
    object_volume_cm3: f32,
    metric_params: MetricParams,
    physics: Option<PhysicsParams>,
    encode_ms: f64,
    sample_ms: f64,
    refine_ms: f64,
    /// The refinement's parameters and what it did (`null`: off).
    refine_params: RefineParams,
    refinement: Option<RefineReport>,
    summary: Summary,
    diversity: Diversity,
    grasps: Vec<GraspReport>,
}

/// SHAPE as points (a mesh sampled) and the mesh when it is one.
fn load_shape(g: &GlobalArgs, path: &Path) -> anyhow::Result<(PointCloud, Option<TriMesh>)> {
    let shape = match load(g, path)? {
        Geometry::Cloud(c) => (c, None),
        Geometry::Mesh(m) => {
            let c = sample_mesh(&m, MESH_SAMPLES, 0)
                .with_context(|| format!("cannot sample the mesh {}", path.display()))?;
            (c, Some(m))
        }
    };
    super::common::check_shape(path, &shape.0, "grasping")?;
    Ok(shape)
}

/// The category whose parts are exactly the label names present in the cloud's `part`.
fn infer_category(names: &[String]) -> Option<Category> {
    Category::ALL.into_iter().find(|c| {
        let parts = c.parts();
        !names.is_empty() && names.iter().all(|n| parts.contains(&n.as_str()))
    })
}

/// The task region of SHAPE (see `GraspArgs::mask`).
fn task_region(
    g: &GlobalArgs,
    a: &GraspArgs,
    shape: &PointCloud,
) -> anyhow::Result<(Vec<bool>, TaskRegion)> {
    let n = shape.len();
    let region = |mask: Vec<bool>, source: String, parts: Vec<String>| {
        let points = mask.iter().filter(|&&b| b).count();
        (
            mask,
            TaskRegion {
                source,
                parts,
                points,
            },
        )
    };
    if let Some(spec) = &a.mask {
        let p = Path::new(spec);
        let ext = p
            .extension()
            .and_then(|e| e.to_str())
            .unwrap_or_default()
            .to_ascii_lowercase();
        if matches!(ext.as_str(), "ply" | "pcd") {
            let mut other = read_cloud(p)?;
            if (g.scale - 1.0).abs() > f32::EPSILON {
                other.scale(g.scale);
            }
            let Some(m) = other.mask(crate::cloud::TASK) else {
                anyhow::bail!("{} has no `task` mask attribute", p.display());
            };
            let m = m.to_vec();
            let mask = if m.len() == n {
                m
            } else {
                // Another cloud of the same object: each point takes its nearest's flag.
                let tree = KdTree::new(&other.positions);
                shape
                    .positions
                    .iter()
                    .map(|&q| tree.nearest(&q).is_some_and(|nb| m[nb.index]))
                    .collect()
            };
            return Ok(region(mask, format!("mask {}", p.display()), Vec::new()));
        }
        let mask = load_mask(spec, shape, &a.shape)?;
        return Ok(region(mask, format!("mask {spec}"), Vec::new()));
    }
    if let Some(m) = shape.mask(crate::cloud::TASK) {
        return Ok(region(
            m.to_vec(),
            "the shape's task mask".into(),
            Vec::new(),
        ));
    }
    if let Some((values, names)) = shape.labels(crate::cloud::PART) {
        let category = match &a.category {
            Some(c) => c
                .parse::<CategoryPrompt>()
                .map_err(|e| anyhow::anyhow!("{e}"))?
                .family()
                .or_else(|| infer_category(names)),
            None => infer_category(names),
        };
        if let Some(category) = category {
            let tp = task_parts(category, &a.task);
            if tp.fallback {
                tracing::warn!(
                    "the task lexicon matched nothing in {:?}; using the {category}'s use parts",
                    a.task
                );
            }
            let ids: Vec<u32> = names
                .iter()
                .enumerate()
                .filter(|(_, nm)| tp.parts.contains(nm))
                .filter_map(|(i, _)| u32::try_from(i).ok())
                .collect();
            let mask: Vec<bool> = values.iter().map(|v| ids.contains(v)).collect();
            if mask.iter().any(|&b| b) {
                return Ok(region(mask, format!("lexicon ({category})"), tp.parts));
            }
            tracing::warn!(
                "no point of the shape is on the task parts [{}]; the task region is the whole shape",
                tp.parts.join(", ")
            );
        } else {
            tracing::warn!(
                "the shape's part labels [{}] match no category (give --category); the task region is the whole shape",
                names.join(", ")
            );
        }
    } else {
        tracing::warn!(
            "no --mask, no task mask and no part labels on {}: the task region is the whole shape",
            a.shape.display()
        );
    }
    Ok(region(vec![true; n], "whole shape".into(), Vec::new()))
}

fn write_npy(path: &Path, shape: &[u64], values: &[f32]) -> anyhow::Result<()> {
    atomic_write(path, |w| {
        let mut writer = npyz::WriteOptions::<f32>::new()
            .default_dtype()
            .shape(shape)
            .writer(w)
            .begin_nd()?;
        writer.extend(values.iter().copied())?;
        writer.finish()
    })?;
    Ok(())
}

/// `dir` was made before the work (`prepare_outputs`).
fn write_outputs(dir: &Path, out: &GraspOutput, report: &Report) -> anyhow::Result<()> {
    let hand = out.hand.as_ref();
    let flow: &Flow = &out.flow;
    let dims = hand.layout().dims();
    let k = flow.grasps.len();
    for (i, x) in flow.grasps.iter().enumerate() {
        let mesh = hand.posed_mesh(x).with_context(|| format!("grasp {i}"))?;
        write_mesh(&dir.join(format!("grasp_{i:02}.ply")), &mesh)?;
    }
    let flat: Vec<f32> = flow.grasps.iter().flatten().copied().collect();
    write_npy(&dir.join("grasps.npy"), &[k as u64, dims as u64], &flat)?;
    let states: Vec<f32> = flow.states.iter().flatten().flatten().copied().collect();
    write_npy(
        &dir.join("flow.npy"),
        &[flow.states.len() as u64, k as u64, dims as u64],
        &states,
    )?;
    let grasps_json = serde_json::json!({
        "hand": hand.name(),
        "normalised": false,
        "frame": "object, metres and radians",
        "grasps": flow.grasps,
    });
    for (name, value) in [
        ("grasps.json", serde_json::to_vec_pretty(&grasps_json)?),
        ("report.json", serde_json::to_vec_pretty(report)?),
    ] {
        atomic_write(&dir.join(name), |w| w.write_all(&value))?;
    }
    Ok(())
}

/// The object the metrics measure against: `--object`, else a mesh SHAPE; `None`: SHAPE's
/// points.
fn object(
    g: &GlobalArgs,
    a: &GraspArgs,
    shape_mesh: Option<TriMesh>,
) -> anyhow::Result<Option<GraspObject>> {
    let (mesh, path) = match &a.object {
        Some(p) => (super::common::load_mesh(g, p)?, p),
        None => match shape_mesh {
            Some(m) => (m, &a.shape),
            None => return Ok(None),
        },
    };
    super::common::grasp_object(mesh, path).map(Some)
}

pub(super) fn run(g: &GlobalArgs, a: &GraspArgs) -> anyhow::Result<()> {
    anyhow::ensure!(a.k != Some(0), "-k must be at least 1");
    // The outputs' folders before any work (see `prepare_outputs`).
    super::common::prepare_outputs(a.output.as_deref().as_slice(), a.record.file().as_slice())?;
    let backend: Backend = a.backend.parse()?;
    let model = FlowGraspModel::load(&GraspModelSpec {
        model: a.model.clone(),
        hand: a.hand.clone(),
        backend,
        text_encoder: a.text_encoder.clone().zip(a.tokenizer.clone()),
    })?;
    let (shape, shape_mesh) = load_shape(g, &a.shape)?;
    let (mask, region) = task_region(g, a, &shape)?;
    let object = object(g, a, shape_mesh)?;
    // Every flag given overrides the stage's defaults; the rest stay as they are.
    let mut params = GraspParams {
        up: a.up.map(|u| u.up()),
        physics: a.physics,
        ..GraspParams::default()
    };
    params.k = a.k.unwrap_or(params.k);
    params.steps = a.steps.unwrap_or(params.steps);
    params.solver = a.solver.map_or(params.solver, Solver::from);
    params.seed = a.seed.unwrap_or(params.seed);
    params.refine.iterations = a.refine.unwrap_or(params.refine.iterations);
    let m = &mut params.metrics;
    m.contact_threshold = a.contact_threshold.unwrap_or(m.contact_threshold);
    m.voxel_pitch = a.voxel.unwrap_or(m.voxel_pitch);
    let gravity_up = a.sensor.as_deref().map(sensor_up).transpose()?;
    // The DAE chooses among the shape's resting faces when nothing else gives the up axis;
    // a DAE that cannot load leaves +y, with a warning.
    let dae = (params.up.is_none() && gravity_up.is_none())
        .then(|| match crate::models::dae::Dae::load_default() {
            Ok(d) => Some(d),
            Err(e) => {
                tracing::warn!("no DAE to find the up axis with ({e}); +y is assumed");
                None
            }
        })
        .flatten();
    let target = GraspTarget {
        shape: &shape,
        mask: &mask,
        task: &a.task,
        prior_up: None,
        gravity_up,
        up_model: dae.as_ref().map(|d| d as &dyn ShapeModel),
        object: object.as_ref(),
    };
    let out = grasp(Some(&model), &target, &params)
        .with_context(|| format!("grasping {}", a.shape.display()))?;
    let report = Report {
        shape: a.shape.clone(),
        task: a.task.clone(),
        hand: out.hand_name.clone(),
        model: model.info().clone(),
        text_encoder: model.text_encoder_name().to_owned(),
        params: params.sample(),
        task_region: region,
        up: out.up,
        up_source: out.up_source,
        centre: out.centre,
        object_kind: match out.against {
            crate::pipeline::grasp::ObjectKind::Mesh => "mesh",
            crate::pipeline::grasp::ObjectKind::Cloud => "cloud",
        },
        object_volume_cm3: out.object_volume_cm3,
        metric_params: params.metrics,
        physics: out.physics,
        encode_ms: out.encode_ms,
        sample_ms: out.sample_ms,
        refine_ms: out.refine_ms,
        refine_params: params.refine.clone(),
        refinement: out.refinement,
        diversity: out.diversity,
        summary: out.summary.clone(),
        grasps: out
            .grasps
            .iter()
            .map(|e| GraspReport {
                k: e.index,
                vector: e.vector.clone(),
                metrics: e.metrics.clone(),
            })
            .collect(),
    };
    let rec = a.record.recorder()?;
    let logged = GraspLogger {
        flow_hands: a.flow_hands,
    }
    .log_output(&rec, &out);
    if let Err(e) = logged {
        tracing::warn!("recording the grasps: {e}");
    }
    finish_recording(rec)?;
    if let Some(dir) = &a.output {
        write_outputs(dir, &out, &report)?;
    }
    emit(g, &report, || text(&report))
}

/// The refinement's one line in the text reports of `tosc grasp` and `tosc run --grasps`.
pub(super) fn refine_line(r: Option<&RefineReport>, ms: f64) -> String {
    match r {
        Some(r) => format!(
            "refined against the {}: {} iterations, energy {:.3} -> {:.3} (mean), {ms:.0} ms",
            match r.against {
                crate::pipeline::grasp::ObjectKind::Mesh => "mesh",
                crate::pipeline::grasp::ObjectKind::Cloud => "shape's points",
            },
            r.iterations,
            r.energy_before,
            r.energy_after
        ),
        None => "not refined (--refine 0, or not the Shadow hand): the grasps as sampled".into(),
    }
}

fn text(r: &Report) -> String {
    use std::fmt::Write;
    let mut s = String::new();
    let _ = writeln!(
        s,
        "{} grasps ({} hand, {} × {} steps) on {} for {:?}; task region: {} ({} points{})",
        r.grasps.len(),
        r.hand,
        r.params.solver.name(),
        r.params.steps,
        r.shape.display(),
        r.task,
        r.task_region.source,
        r.task_region.points,
        if r.task_region.parts.is_empty() {
            String::new()
        } else {
            format!(": {}", r.task_region.parts.join(", "))
        }
    );
    let _ = writeln!(
        s,
        "up axis ({:.2}, {:.2}, {:.2}), {}; metrics against the {} ({:.2} cm³); encode {:.1} ms, sample {:.1} ms",
        r.up[0],
        r.up[1],
        r.up[2],
        r.up_source.describe(),
        r.object_kind,
        r.object_volume_cm3,
        r.encode_ms,
        r.sample_ms
    );
    let _ = writeln!(s, "{}", refine_line(r.refinement.as_ref(), r.refine_ms));
    let _ = writeln!(
        s,
        "  #  palm x,y,z cm           depth cm  volume cm³  contact  displacement cm  six-dir"
    );
    for g in &r.grasps {
        let m = &g.metrics;
        let t = |i: usize| g.vector.get(i).copied().unwrap_or(f32::NAN) * 100.0;
        let _ = writeln!(
            s,
            "{:>3}  {:>6.1},{:>6.1},{:>6.1}   {:>8.3}  {:>10.3}  {:>7}  {:>15}  {}",
            g.k,
            t(0),
            t(1),
            t(2),
            m.penetration_depth_cm,
            m.penetration_volume_cm3,
            if m.contact { "yes" } else { "no" },
            m.displacement_cm.map_or("-".into(), |d| format!("{d:.3}")),
            m.six_direction
                .as_ref()
                .map_or("-", |d| if d.success { "pass" } else { "fail" }),
        );
    }
    super::grasp_metrics::summary_text(&mut s, &r.summary, &r.diversity);
    s
}

/// Gravity's up from a scan's camera file (its `"up"`).
fn sensor_up(path: &Path) -> anyhow::Result<[f32; 3]> {
    let text = std::fs::read_to_string(path)
        .with_context(|| format!("--sensor: cannot read {}", path.display()))?;
    let json: serde_json::Value = serde_json::from_str(&text)
        .with_context(|| format!("--sensor: {} is not JSON", path.display()))?;
    crate::geom::camera::sensor_up(&json)
        .map_err(|why| anyhow::anyhow!("--sensor: {}: {why}", path.display()))
}
