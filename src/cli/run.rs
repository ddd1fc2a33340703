//! `tosc run` and `tosc replay`: the completion pipeline (stages 0–8) on a partial cloud,
//! and a saved session run again with a bit-for-bit check.

use std::path::{Path, PathBuf};
use std::sync::Arc;

use anyhow::Context;
use serde::Serialize;

use super::GlobalArgs;
use super::common::{RecordArgs, emit, finish_recording, load};
use crate::cloud::PointCloud;
use crate::cloud::io::{Geometry, write_cloud};
use crate::flowgrasp::UpFrame;
use crate::generate::import::ImportParams;
use crate::generate::{FittedPrior, GeneratorSpec, PriorParams};
use crate::geom::depth::write_depth;
use crate::grasp::{Diversity, Summary};
use crate::pipeline::grasp::{
    EvaluatedGrasp, FlowGraspModel, GraspModel, GraspModelSpec, GraspOutput, RefineReport, UpSource,
};
use crate::pipeline::{
    Pipeline, PipelineError, PipelineInput, PipelineParams, ShapeModel, Stage, StageError, view,
};
use crate::plugin::CommandParams;
use crate::record::{Recorder, StageLogger};
use crate::regions::RegionMethod;
use crate::session::Session;
use crate::shapes::CategoryPrompt;

/// Arguments of `tosc run`.
#[derive(Debug, clap::Args)]
pub struct RunArgs {
    /// The partial cloud (any format `tosc` reads; a mesh is sampled).
    pub cloud: PathBuf,
    /// Category prompt C: any word or phrase. A procedural family's name or synonym (mug,
    /// cup, bowl, bottle, `cylinder_bottle`, knife, hammer, fryingpan, spatula,
    /// `trigger_sprayer`, pen; "coffee mug", "skillet", "spray bottle" …) fits that family's
    /// prior; anything else ("cracker box", "power drill") the category-agnostic one.
    #[arg(long)]
    pub category: String,
    /// Task text G, e.g. "pour water from the mug".
    #[arg(long, default_value = "")]
    pub task: String,
    /// The pipeline's parameters.
    #[command(flatten)]
    pub pipeline: PipelineArgs,
    /// Where the sensor that took the cloud was, in the cloud's frame: `X,Y,Z` (metres) or
    /// a JSON file with a camera (`tosc scan`'s `scan.json`, the sample's
    /// `pybullet_mug_scan.json`: `camera.pose.position`). The prior generator's template
    /// fit then judges visibility from there and tries each template upside down. In the
    /// cloud file's units (`--scale` applies).
    #[arg(long, value_name = "X,Y,Z|FILE")]
    pub sensor: Option<String>,
    /// Go on to K FlowGrasp grasps on the restored shape (its task region carried over),
    /// with their metrics (see `tosc grasp`).
    #[arg(long, value_name = "K")]
    pub grasps: Option<usize>,
    /// The ground-truth object mesh the grasp metrics measure against (default: the
    /// restored shape as oriented points).
    #[arg(long, value_name = "MESH", requires = "grasps")]
    pub object: Option<PathBuf>,
    /// The FlowGrasp model (a folder or its encoder file; default: the shipped one).
    #[arg(long, value_name = "PATH", requires = "grasps")]
    pub grasp_model: Option<PathBuf>,
    /// The object's up axis for the grasp model (`x`, `y`, `z`, `-x`, `-y`, `-z` or
    /// `X,Y,Z`; default: the fitted prior's up axis, else +y). The shipped model knows
    /// objects standing along +y; the restored shape is turned upright to encode it.
    #[arg(long, requires = "grasps")]
    pub up: Option<UpFrame>,
    /// Refinement iterations of the grasps against the object (default 40; 0: as sampled).
    #[arg(long, value_name = "N", requires = "grasps")]
    pub refine: Option<usize>,
    /// Simulate the grasps: displacement under gravity and the six-direction test.
    #[arg(long, requires = "grasps")]
    pub physics: bool,
    /// Write every stage's clouds (PLY with masks), the depth image and report.json here.
    #[arg(short, long)]
    pub output: Option<PathBuf>,
    /// Save the session (inputs by path and hash, every parameter) to this JSON file.
    #[arg(long)]
    pub session: Option<PathBuf>,
    /// Rerun: every stage as it finishes (docs/recording.md).
    #[command(flatten)]
    pub record: RecordArgs,
}

/// The pipeline's parameters on the command line, shared by `tosc run` and `tosc batch`.
#[derive(Debug, Clone, clap::Args)]
pub struct PipelineArgs {
    /// Serve the prompt by the category-agnostic prior even when it names a family.
    #[arg(long)]
    pub generic: bool,
    // Flags left out keep `PipelineParams::default()`'s value, named in each help text.
    /// Control scales λ, comma-separated (default 0.3,0.5,0.7,0.9).
    #[arg(long, value_delimiter = ',')]
    pub scales: Option<Vec<f32>>,
    /// Candidate generator: `prior` (default), `command:PROG` (the external protocol,
    /// docs/plugins.md) or `import:DIR`.
    #[arg(long)]
    pub generator: Option<String>,
    /// Time limit of a `command:` generator or regions program, seconds (default 600).
    #[arg(long)]
    pub timeout: Option<f64>,
    /// Task regions: `parts` (default: prior part labels + task lexicon), `manual` (the
    /// input's "selection" mask), `import:DIR` or `command:PROG` (the external protocol,
    /// docs/plugins.md).
    #[arg(long)]
    pub regions: Option<String>,
    /// `w_task` of Eq. 1 (default 1).
    #[arg(long)]
    pub w_task: Option<f64>,
    /// Carve the fused candidates by what the scan disproves (`FuseParams`): `off` (the
    /// default), `front` (points the camera saw through in front of the surface, and under
    /// the support) or `full` (also points on background rays).
    #[arg(long, value_enum)]
    pub carve: Option<CarveArg>,
    /// Seed of every random choice (default 0).
    #[arg(long)]
    pub seed: Option<u64>,
}

impl PipelineArgs {
    /// The pipeline's defaults with every flag given applied.
    ///
    /// # Errors
    /// A flag's bad value, named.
    pub fn params(&self) -> anyhow::Result<PipelineParams> {
        let mut params = PipelineParams::default();
        if let Some(seed) = self.seed {
            params.seed = seed;
            params.grasp.seed = seed;
        }
        if let Some(spec) = &self.generator {
            params.generate.generator = parse_generator(spec, self.timeout)?;
        }
        if self.generic {
            let GeneratorSpec::Prior(prior) = &mut params.generate.generator else {
                anyhow::bail!(
                    "--generic chooses the prior generator's prior; --generator is not prior"
                );
            };
            prior.generic_only = true;
        }
        if let Some(scales) = &self.scales {
            params.generate.scales.clone_from(scales);
        }
        if let Some(spec) = &self.regions {
            params.regions.method = parse_regions(spec, self.timeout)?;
        }
        if let Some(c) = self.carve {
            params.fuse.carve = match c {
                CarveArg::Off => crate::pipeline::Carve::Off,
                CarveArg::Front => crate::pipeline::Carve::Front,
                CarveArg::Full => crate::pipeline::Carve::Full,
            };
            params.fuse.support = c != CarveArg::Off;
        }
        if let Some(w) = self.w_task {
            params.align.icp.w_task = w;
        }
        Ok(params)
    }
}

/// Arguments of `tosc replay`.
#[derive(Debug, clap::Args)]
pub struct ReplayArgs {
    /// The session file.
    pub session: PathBuf,
    /// Write every stage's clouds here, as `tosc run -o` does.
    #[arg(short, long)]
    pub output: Option<PathBuf>,
}

/// The plausibility model for `run` and `replay`: the shipped DAE on tract; without it (a checkout missing `assets/models/dae.onnx`) the
/// score stage fails with its own error and stages 0–6 stand.
fn shape_model() -> Option<Arc<dyn ShapeModel>> {
    match crate::models::dae::Dae::load_default() {
        Ok(dae) => Some(Arc::new(dae)),
        Err(e) => {
            tracing::warn!("no plausibility model: {e}");
            None
        }
    }
}

/// `tosc run --carve`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum CarveArg {
    /// No carving.
    Off,
    /// In front of the observed surface, and under the support.
    Front,
    /// Also on background rays.
    Full,
}

#[derive(Serialize)]
struct CandidateReport {
    index: usize,
    scale: f32,
    source: String,
    generated_points: usize,
    task_points_generated: usize,
    icp_scale: f64,
    icp_rmse_m: f64,
    icp_task_rmse_m: Option<f64>,
    icp_iterations: usize,
    observed_in_fused: usize,
    /// Generated points carved away at fusion (seen through by the camera, or under the
    /// support).
    carved_in_fused: usize,
    plausibility: Option<f32>,
    /// Eq. 7's logit `Σ_j(½ − μ_j)`, which ranks the candidates (the plausibility saturates).
    logit: Option<f32>,
}

#[derive(Serialize)]
struct RunReport {
    input: PathBuf,
    category: CategoryPrompt,
    task: String,
    input_points: usize,
    viewpoint: Option<[f32; 3]>,
    /// Which prior served the run ("prior:mug template 3", "prior:generic (2 mirrors)").
    prior: Option<String>,
    prior_template_seed: Option<u64>,
    task_parts: Vec<String>,
    task_points_input: usize,
    candidates: Vec<CandidateReport>,
    chosen: Option<usize>,
    /// Why the run stopped early (no model: the score stage).
    stopped: Option<String>,
    stages: Vec<StageTime>,
    outputs: Vec<PathBuf>,
    session: Option<PathBuf>,
    /// The grasp stage (`--grasps K`).
    grasps: Option<GraspsReport>,
}

/// What `--grasps K` produced.
#[derive(Serialize)]
struct GraspsReport {
    model: PathBuf,
    /// The object's up axis the grasps were sampled in (object frame).
    up: [f32; 3],
    /// Where it came from: `--up`, `prior` or `default`.
    up_source: &'static str,
    /// What the metrics measured against: `mesh` (`--object`) or `restored` (points).
    against: &'static str,
    sample_ms: f64,
    /// What the refinement did (`null`: off).
    refinement: Option<RefineReport>,
    refine_ms: f64,
    summary: Summary,
    diversity: Diversity,
    grasps: Vec<EvaluatedGrasp>,
}

#[derive(Serialize)]
struct StageTime {
    stage: Stage,
    cached: bool,
    seconds: f64,
}

/// `--sensor`: `X,Y,Z`, or a JSON file whose `camera.pose.position` (or `pose.position`,
/// or `position`) is the sensor's position.
fn parse_sensor(spec: &str) -> anyhow::Result<[f32; 3]> {
    let parts: Vec<&str> = spec.split(',').map(str::trim).collect();
    if parts.len() == 3
        && let Ok(v) = parts
            .iter()
            .map(|p| p.parse::<f32>())
            .collect::<Result<Vec<f32>, _>>()
    {
        anyhow::ensure!(
            v.iter().all(|x| x.is_finite()),
            "--sensor {spec}: not finite"
        );
        return Ok([v[0], v[1], v[2]]);
    }
    let path = std::path::Path::new(spec);
    let text = std::fs::read_to_string(path)
        .with_context(|| format!("--sensor {spec}: neither X,Y,Z nor a readable JSON file"))?;
    let json: serde_json::Value = serde_json::from_str(&text)
        .with_context(|| format!("--sensor: {} is not JSON", path.display()))?;
    crate::geom::camera::sensor_position(&json)
        .map_err(|why| anyhow::anyhow!("--sensor: {}: {why}", path.display()))
}

/// Gravity's up in a `--sensor` camera file, when it is a file that has one.
fn sensor_file_up(spec: &str) -> anyhow::Result<Option<[f32; 3]>> {
    let Ok(text) = std::fs::read_to_string(spec) else {
        return Ok(None);
    };
    let json: serde_json::Value =
        serde_json::from_str(&text).with_context(|| format!("--sensor: {spec} is not JSON"))?;
    if json.pointer("/up").is_none() && json.pointer("/camera/up").is_none() {
        return Ok(None);
    }
    crate::geom::camera::sensor_up(&json)
        .map(Some)
        .map_err(|why| anyhow::anyhow!("--sensor: {spec}: {why}"))
}

/// `command:PROG ARGS…` after its prefix: the program, its arguments and the time limit
/// (`--timeout`, else `CommandParams`'s default).
fn parse_command(prog: &str, timeout: Option<f64>) -> anyhow::Result<CommandParams> {
    let mut words = prog.split_whitespace();
    let program = words.next().context("command: needs a program")?;
    let defaults = CommandParams::default();
    Ok(CommandParams {
        program: PathBuf::from(program),
        args: words.map(str::to_owned).collect(),
        timeout_s: timeout.unwrap_or(defaults.timeout_s),
        ..defaults
    })
}

fn parse_generator(spec: &str, timeout: Option<f64>) -> anyhow::Result<GeneratorSpec> {
    if spec == "prior" {
        return Ok(GeneratorSpec::Prior(PriorParams::default()));
    }
    if let Some(prog) = spec.strip_prefix("command:") {
        return Ok(GeneratorSpec::Command(parse_command(prog, timeout)?));
    }
    if let Some(dir) = spec.strip_prefix("import:") {
        return Ok(GeneratorSpec::Import(ImportParams {
            dir: PathBuf::from(dir),
        }));
    }
    anyhow::bail!("--generator must be prior, command:PROG or import:DIR, got {spec:?}")
}

fn parse_regions(spec: &str, timeout: Option<f64>) -> anyhow::Result<RegionMethod> {
    match spec {
        "parts" => Ok(RegionMethod::Parts),
        "manual" => Ok(RegionMethod::Manual),
        _ => {
            if let Some(dir) = spec.strip_prefix("import:") {
                return Ok(RegionMethod::Import {
                    dir: PathBuf::from(dir),
                });
            }
            if let Some(prog) = spec.strip_prefix("command:") {
                return Ok(RegionMethod::Command(CommandParams {
                    images: false,
                    ..parse_command(prog, timeout)?
                }));
            }
            anyhow::bail!(
                "--regions must be parts, manual, import:DIR or command:PROG, got {spec:?}"
            )
        }
    }
}

#[allow(clippy::too_many_lines)] // parse, configure stage 9, run, record, report, in order
pub(super) fn run(g: &GlobalArgs, a: &RunArgs) -> anyhow::Result<()> {
    let category: CategoryPrompt = a.category.parse()?;
    // Every flag given overrides the pipeline's defaults; the rest stay as they are.
    let mut params = a.pipeline.params()?;
    let cloud = match load(g, &a.cloud)? {
        Geometry::Cloud(c) => c,
        Geometry::Mesh(m) => {
            crate::geom::sampling::sample_mesh(&m, params.input.points.max(1), params.seed)
                .with_context(|| format!("cannot sample the mesh {}", a.cloud.display()))?
        }
    };
    if let Some(spec) = &a.sensor {
        let GeneratorSpec::Prior(prior) = &mut params.generate.generator else {
            anyhow::bail!(
                "--sensor informs the prior generator's fit; --generator is {}",
                a.pipeline.generator.as_deref().unwrap_or_default()
            );
        };
        // In the cloud file's units, as the cloud is: `--scale` applies to both.
        prior.sensor = Some(parse_sensor(spec)?.map(|v| v * g.scale));
        // A camera file's gravity (its `"up"`) replaces the object frame's +y.
        if let Some(up) = sensor_file_up(spec)? {
            prior.gravity_up = Some(up);
        }
    }
    if let Some(k) = a.grasps {
        anyhow::ensure!(k > 0, "--grasps must be at least 1");
        params.grasp.k = k;
        params.grasp.up = a.up.map(|f| f.up());
        if let Some(n) = a.refine {
            params.grasp.refine.iterations = n;
        }
        params.grasp.physics = a.physics;
    }
    let mut pipeline = Pipeline::new(params, shape_model());
    pipeline.set_input(PipelineInput {
        cloud,
        category,
        task: a.task.clone(),
    });
    let grasp_model = match a.grasps {
        Some(_) => {
            let m = Arc::new(load_grasp_model(a.grasp_model.clone())?);
            pipeline.set_grasp_model(Some(m.clone()));
            if let Some(path) = &a.object {
                let mesh = super::common::load_mesh(g, path)?;
                let object = super::common::grasp_object(mesh, path)?;
                pipeline.set_object(Some(Arc::new(object)));
            }
            Some(m)
        }
        None => None,
    };
    let until = if a.grasps.is_some() {
        Stage::Grasp
    } else {
        Stage::Restore
    };
    // Every output's folder before any work: a path under a regular file fails now, not
    // after the pipeline ran.
    let files: Vec<&Path> = [a.session.as_deref(), a.record.file()]
        .into_iter()
        .flatten()
        .collect();
    super::common::prepare_outputs(a.output.as_deref().as_slice(), &files)?;
    let rec = a.record.recorder()?;
    let (stages, error) = execute(&mut pipeline, &rec, until);
    if error
        .as_ref()
        .is_some_and(|e| !matches!(*e.source, StageError::NoModel))
    {
        // A failed run does not replace an earlier recording: its own stays beside it.
        if let Some(part) = rec.abandon() {
            tracing::warn!("the failed run's recording: {}", part.display());
        }
    } else {
        finish_recording(rec)?;
    }
    let stopped = check_stop(error).with_context(|| a.cloud.display().to_string())?;
    let session = match &a.session {
        Some(path) => {
            let s = Session::record(
                &pipeline,
                &a.cloud,
                a.object.as_deref(),
                g.scale,
                until,
                path,
            )?;
            s.save(path)?;
            Some(path.clone())
        }
        None => None,
    };
    let mut outputs = match &a.output {
        Some(dir) => write_outputs(&pipeline, dir)?,
        None => Vec::new(),
    };
    let grasps = match (pipeline.grasp_output(), &grasp_model) {
        (Some(out), Some(m)) => {
            if let Some(dir) = &a.output {
                outputs.extend(write_grasps(dir, out)?);
            }
            let seconds = stages
                .iter()
                .find(|t| t.stage == Stage::Grasp)
                .map_or(0.0, |t| t.seconds);
            Some(grasps_report(out, m, seconds))
        }
        _ => None,
    };
    report(
        g,
        &pipeline,
        &a.cloud,
        stages,
        stopped,
        Extra {
            outputs,
            session,
            grasps,
        },
    )
}

/// The grasp model of `run` and `replay`: `FlowGrasp` (the shipped one, or `path`) with the
/// Shadow hand, on the backend the DAE installed.
pub(super) fn load_grasp_model(path: Option<PathBuf>) -> anyhow::Result<FlowGraspModel> {
    Ok(FlowGraspModel::load(&GraspModelSpec {
        model: path,
        backend: crate::models::runtime::active_backend().unwrap_or_default(),
        ..GraspModelSpec::default()
    })?)
}

/// What `--grasps K` reports of stage 9.
fn grasps_report(out: &GraspOutput, model: &FlowGraspModel, seconds: f64) -> GraspsReport {
    GraspsReport {
        model: model.info().encoder.clone(),
        up: out.up,
        up_source: match out.up_source {
            UpSource::Given => "--up",
            UpSource::Prior => "prior",
            UpSource::Gravity => "gravity",
            UpSource::Table => "table",
            UpSource::Shape => "resting face",
            UpSource::Default => "default",
        },
        against: match out.against {
            crate::pipeline::grasp::ObjectKind::Mesh => "mesh",
            crate::pipeline::grasp::ObjectKind::Cloud => "restored",
        },
        sample_ms: seconds * 1e3,
        refinement: out.refinement,
        refine_ms: out.refine_ms,
        summary: out.summary.clone(),
        diversity: out.diversity,
        grasps: out.grasps.clone(),
    }
}

/// The hands of `--grasps` as meshes (object frame) and their vectors.
fn write_grasps(dir: &Path, out: &GraspOutput) -> anyhow::Result<Vec<PathBuf>> {
    let hand = out.hand.as_ref();
    let mut files = Vec::new();
    for (i, gr) in out.grasps.iter().enumerate() {
        let path = dir.join(format!("grasp_{i:02}.ply"));
        crate::cloud::io::write_mesh(&path, &hand.posed_mesh(&gr.vector)?)?;
        files.push(path);
    }
    let path = dir.join("grasps.json");
    out.write_json(&path)?;
    files.push(path);
    Ok(files)
}

pub(super) fn replay(g: &GlobalArgs, a: &ReplayArgs) -> anyhow::Result<()> {
    let session = Session::load(&a.session)?;
    let (input_path, _) = session.load_input(&a.session)?;
    let grasp_model: Option<Arc<dyn GraspModel>> = if session.until >= Stage::Grasp {
        Some(Arc::new(load_grasp_model(None)?))
    } else {
        None
    };
    if let Some(dir) = &a.output {
        super::common::prepare_dir(dir)?;
    }
    let r = session.replay(&a.session, shape_model(), grasp_model)?;
    let stopped = check_stop(r.error).with_context(|| a.session.display().to_string())?;
    // A replay that differs is a failed command: it writes nothing over earlier outputs.
    if !r.mismatched.is_empty() {
        let here = crate::session::machine_class();
        // Only the model's stages differing, on another CPU class: say why.
        let note = match &session.machine {
            Some(m)
                if *m != here
                    && r.mismatched
                        .iter()
                        .all(|s| matches!(s, Stage::Score | Stage::Restore | Stage::Grasp)) =>
            {
                format!(
                    " (recorded on a {m} CPU, replayed on {here}: tract's kernels differ by \
                     CPU, and with them the model's results in the last bits; every stage \
                     before the model is identical)"
                )
            }
            _ => String::new(),
        };
        anyhow::bail!(
            "replay of {} differs from the recording at stage(s) {}{note}",
            a.session.display(),
            r.mismatched
                .iter()
                .map(|s| s.name())
                .collect::<Vec<_>>()
                .join(", ")
        );
    }
    let outputs = match &a.output {
        Some(dir) => write_outputs(&r.pipeline, dir)?,
        None => Vec::new(),
    };
    if !g.json {
        eprintln!(
            "replay of {}: {} stage results identical to the recording",
            a.session.display(),
            r.matched.len()
        );
    }
    report(
        g,
        &r.pipeline,
        &input_path,
        Vec::new(),
        stopped,
        Extra {
            outputs,
            session: None,
            grasps: None,
        },
    )
}

/// Runs to the end, logging each stage to `rec`; a missing model is not an error for the
/// CLI (stages 0–6 stand), nor is a recording that fails (a warning).
fn execute(
    pipeline: &mut Pipeline,
    rec: &Recorder,
    until: Stage,
) -> (Vec<StageTime>, Option<PipelineError>) {
    let mut stages = Vec::new();
    let mut logger = StageLogger::new();
    let cancel = std::sync::atomic::AtomicBool::new(false);
    let r = pipeline.run(until, &cancel, &mut |e| {
        if let crate::pipeline::Event::Finished {
            stage,
            cached,
            seconds,
            result,
        } = e
        {
            if let Err(err) = logger.log(rec, &result) {
                tracing::warn!("recording stage {stage}: {err}");
            }
            tracing::info!(
                "stage {stage}: {seconds:.3} s{}",
                if cached { " (cached)" } else { "" }
            );
            stages.push(StageTime {
                stage,
                cached,
                seconds,
            });
        }
    });
    (stages, r.err())
}

/// `Ok(Some(note))` when the run stopped at the score stage for want of a model.
fn check_stop(error: Option<PipelineError>) -> anyhow::Result<Option<String>> {
    match error {
        None => Ok(None),
        Some(e) if matches!(*e.source, StageError::NoModel) => {
            tracing::warn!("{e}");
            Ok(Some(e.to_string()))
        }
        Some(e) => Err(e.into()),
    }
}

/// Writes every stage's clouds as PLY (with their masks), the depth image and nothing else.
/// `dir` was made before the work (`prepare_outputs`).
fn write_outputs(p: &Pipeline, dir: &Path) -> anyhow::Result<Vec<PathBuf>> {
    let mut out = Vec::new();
    let mut put = |name: String, cloud: &PointCloud| -> anyhow::Result<()> {
        let path = dir.join(name);
        write_cloud(&path, cloud)?;
        out.push(path);
        Ok(())
    };
    let regions = p.regions_output();
    if let Some(i) = p.input_output() {
        put("input.ply".into(), &view::input_cloud(i, regions))?;
    }
    if let Some(prior) = p.generate_output().and_then(|g| g.prior.as_ref()) {
        put("prior.ply".into(), &prior.cloud)?;
    }
    if let Some(g) = p.generate_output() {
        for i in 0..g.candidates.len() {
            if let Some(cloud) = view::generated_cloud(g, regions, i) {
                put(format!("candidate_{i}_generated.ply"), &cloud)?;
            }
        }
    }
    if let Some(a) = p.align_output() {
        for i in 0..a.candidates.len() {
            if let Some(cloud) = view::aligned_cloud(a, i) {
                put(format!("candidate_{i}_aligned.ply"), &cloud)?;
            }
        }
    }
    if let Some(f) = p.fuse_output() {
        for (i, c) in f.candidates.iter().enumerate() {
            put(format!("candidate_{i}_fused.ply"), c)?;
        }
    }
    if let Some(r) = p.restore_output() {
        put("restored.ply".into(), &r.restored)?;
    }
    if let Some(d) = p.depth_output() {
        let path = dir.join("depth.png");
        write_depth(&path, &d.image, &d.camera)?;
        out.push(path);
    }
    Ok(out)
}

/// What a run produced besides the pipeline.
struct Extra {
    outputs: Vec<PathBuf>,
    session: Option<PathBuf>,
    grasps: Option<GraspsReport>,
}

#[allow(clippy::too_many_lines, clippy::format_push_string)] // one report, field by field
fn report(
    g: &GlobalArgs,
    p: &Pipeline,
    input: &Path,
    stages: Vec<StageTime>,
    stopped: Option<String>,
    extra: Extra,
) -> anyhow::Result<()> {
    let Extra {
        outputs,
        session,
        grasps,
    } = extra;
    let inp = p.input().context("the pipeline has no input")?;
    let regions = p.regions_output();
    let scores = p.score_output();
    let mut candidates = Vec::new();
    if let (Some(gen_out), Some(al), Some(fu)) =
        (p.generate_output(), p.align_output(), p.fuse_output())
    {
        for (i, ((c, a), f)) in gen_out
            .candidates
            .iter()
            .zip(&al.candidates)
            .zip(&fu.candidates)
            .enumerate()
        {
            candidates.push(CandidateReport {
                index: i,
                scale: c.scale,
                source: c.source.clone(),
                generated_points: c.cloud.len(),
                task_points_generated: a.task_mask.iter().filter(|&&b| b).count(),
                icp_scale: a.transform.scale,
                icp_rmse_m: a.refine.rmse,
                icp_task_rmse_m: a.refine.task_rmse,
                icp_iterations: a.refine.iterations,
                observed_in_fused: f
                    .mask(crate::cloud::OBSERVED)
                    .map_or(0, |m| m.iter().filter(|&&b| b).count()),
                carved_in_fused: fu.carved.get(i).copied().unwrap_or(0),
                plausibility: scores
                    .and_then(|s| s.evaluations.get(i))
                    .map(|e| e.plausibility),
                logit: scores
                    .and_then(|s| s.kl_terms.get(i))
                    .map(|t| t.iter().sum()),
            });
        }
    }
    let rep = RunReport {
        input: input.to_path_buf(),
        category: inp.category.clone(),
        task: inp.task.clone(),
        input_points: p.input_output().map_or(0, |i| i.cloud.len()),
        viewpoint: p.viewpoint_output().map(|v| v.viewpoint.camera_pos),
        prior: p
            .generate_output()
            .and_then(|g| g.prior.as_ref())
            .map(FittedPrior::describe),
        prior_template_seed: p
            .generate_output()
            .and_then(|g| g.prior.as_ref())
            .filter(|pr| pr.category.is_some())
            .map(|pr| pr.template_seed),
        task_parts: regions.map(|r| r.parts.clone()).unwrap_or_default(),
        task_points_input: regions.map_or(0, |r| r.input.iter().filter(|&&b| b).count()),
        candidates,
        chosen: p.restore_output().map(|r| r.chosen),
        stopped,
        stages,
        outputs,
        session,
        grasps,
    };
    if let Some(dir) = rep.outputs.first().and_then(|p| p.parent()) {
        let path = dir.join("report.json");
        crate::cloud::io::atomic_write(&path, |w| {
            serde_json::to_writer_pretty(&mut *w, &rep).map_err(std::io::Error::other)?;
            w.write_all(b"\n")
        })?;
    }
    emit(g, &rep, || {
        let mut s = format!(
            "{} ({} points), category {:?} ({}), task {:?} -> parts [{}] ({} input points)\n",
            rep.input.display(),
            rep.input_points,
            rep.category.text(),
            rep.prior.as_deref().unwrap_or("no prior"),
            rep.task,
            rep.task_parts.join(", "),
            rep.task_points_input
        );
        for c in &rep.candidates {
            s += &format!(
                "  candidate {} λ={:.2}: {} generated points ({} task), ICP scale {:.3} rmse {:.2} mm{} in {} it, fused: {} observed, {} carved{}\n",
                c.index,
                c.scale,
                c.generated_points,
                c.task_points_generated,
                c.icp_scale,
                c.icp_rmse_m * 1e3,
                c.icp_task_rmse_m
                    .map(|t| format!(" (task {:.2} mm)", t * 1e3))
                    .unwrap_or_default(),
                c.icp_iterations,
                c.observed_in_fused,
                c.carved_in_fused,
                c.plausibility
                    .zip(c.logit)
                    .map(|(p, l)| format!(", plausibility {p:.3} (logit {l:.2})"))
                    .unwrap_or_default()
            );
        }
        match (rep.chosen, &rep.stopped) {
            (Some(c), _) => s += &format!("chosen: candidate {c}"),
            (None, Some(why)) => s += &format!("no choice: {why}"),
            (None, None) => s += "no choice",
        }
        if let Some(gr) = &rep.grasps {
            let m = &gr.summary;
            s += &format!(
                "\n{} grasps in {:.0} ms (against the {}, up ({:.2}, {:.2}, {:.2}) from {}): mean penetration depth {:.2} cm, volume {:.2} cm³, contact {:.0} %",
                m.grasps,
                gr.sample_ms,
                gr.against,
                gr.up[0],
                gr.up[1],
                gr.up[2],
                gr.up_source,
                m.mean_penetration_depth_cm,
                m.mean_penetration_volume_cm3,
                m.contact_ratio_percent
            );
            if let (Some(success), Some(d)) =
                (m.six_direction_success_percent, m.mean_displacement_cm)
            {
                s += &format!(
                    "; simulated: six-direction success {success:.0} %, displacement {d:.2} cm"
                );
            }
            s += &format!(
                "\n{}",
                super::grasp::refine_line(gr.refinement.as_ref(), gr.refine_ms)
            );
        }
        if let Some(dir) = rep.outputs.first().and_then(|p| p.parent()) {
            s += &format!("\noutputs in {}", dir.display());
        }
        if let Some(sp) = &rep.session {
            s += &format!("\nsession saved to {}", sp.display());
        }
        s
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sensor_positions_parse_from_numbers_and_camera_files() {
        assert_eq!(parse_sensor("0.1, -2,3e-1").unwrap(), [0.1, -2.0, 0.3]);
        let dir = tempfile::tempdir().unwrap();
        let scan = dir.path().join("scan.json");
        std::fs::write(&scan, r#"{"camera": {"pose": {"position": [1, 2, 3]}}}"#).unwrap();
        assert_eq!(
            parse_sensor(scan.to_str().unwrap()).unwrap(),
            [1.0, 2.0, 3.0]
        );
        let bare = dir.path().join("bare.json");
        std::fs::write(&bare, r#"{"position": [4, 5, 6]}"#).unwrap();
        assert_eq!(
            parse_sensor(bare.to_str().unwrap()).unwrap(),
            [4.0, 5.0, 6.0]
        );
        let none = dir.path().join("none.json");
        std::fs::write(&none, r#"{"camera": {}}"#).unwrap();
        let e = parse_sensor(none.to_str().unwrap())
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("none.json") && e.contains("camera.pose.position"),
            "{e}"
        );
        let e = parse_sensor("1,2").unwrap_err().to_string();
        assert!(e.contains("neither X,Y,Z nor a readable JSON file"), "{e}");
        assert!(parse_sensor("1,inf,2").is_err());
        // Gravity's up rides along in the same file when it has one.
        std::fs::write(&scan, r#"{"position": [1, 2, 3], "up": [0, 0, 1]}"#).unwrap();
        assert_eq!(
            sensor_file_up(scan.to_str().unwrap()).unwrap(),
            Some([0.0, 0.0, 1.0])
        );
        assert_eq!(sensor_file_up(bare.to_str().unwrap()).unwrap(), None);
        assert_eq!(sensor_file_up("1,2,3").unwrap(), None);
        std::fs::write(&scan, r#"{"position": [1, 2, 3], "up": [0, 0, 0]}"#).unwrap();
        let e = sensor_file_up(scan.to_str().unwrap())
            .unwrap_err()
            .to_string();
        assert!(e.contains("scan.json") && e.contains("zero"), "{e}");
    }
}
