//! The completion pipeline inside the app (the Pipeline panel, View ▸ Pipeline panel or
//! Ctrl+P): parameters, a Run button that runs [`crate::pipeline::Worker`] off the UI
//! thread, a stepper with each stage's status, every stage's result as layers in the 3D
//! view, the candidate gallery, and plots of the selected candidate's Eq. 7 terms and ICP
//! convergence.
//!
//! The [`Pipeline`] (with its cache) stays in the app between runs and goes to the worker
//! for each run, so a parameter change re-runs only the stages whose cache key changed
//! (the stepper says which came from the cache). The DAE is loaded once, lazily, on a job.
//! Everything is driven by [`PipelineCommand`]s, so the tests need no window.

use std::path::PathBuf;
use std::sync::Arc;

use serde::{Deserialize, Serialize};

use super::command::Command;
use super::inspector::{InspectorApp, Level};
use super::jobs::{DialogPurpose, Outcome};
use super::layer::ColorMode;
use super::selection::SELECTION_ATTRIBUTE;
use crate::cloud::io::Geometry;
use crate::cloud::{Attribute, PointCloud};
use crate::generate::{GeneratorSpec, PriorParams};
use crate::geom::camera::Camera;
use crate::geom::kdtree::KdTree;
use crate::pipeline::{
    Event, GraspModel, GraspParams, Pipeline, PipelineInput, PipelineParams, ShapeModel, Stage,
    StageResult, Worker, view,
};
use crate::record::StageLogger;
use crate::record::stages::candidate_color;
use crate::regions::RegionMethod;
use crate::render::color::{MASK_OTHER, MASK_SELECTED};
use crate::render::scene::Lines;
use crate::shapes::Category;

/// Name of the scalar attribute: each candidate point's distance to the nearest input
/// point, metres.
pub const DISTANCE_ATTRIBUTE: &str = "distance to input";
/// Name of the scalar attribute: each fused candidate point's distance to the DAE's
/// restoration of that candidate, metres (how far the model moved it); on the restored
/// candidate only.
pub const RESIDUAL_ATTRIBUTE: &str = "DAE residual";
/// Name of the task-region mask on the pipeline's layers.
pub const TASK_ATTRIBUTE: &str = crate::cloud::TASK;

/// Layer names of the pipeline's results (fixed, so Rerun entities stay put).
pub mod names {
    /// Stage 0's cloud with the task mask.
    pub const INPUT: &str = "pipeline: input";
    /// The input points HPR finds visible from the viewpoint.
    pub const VISIBLE: &str = "pipeline: HPR visible";
    /// The selected candidate at the shown stage.
    pub const CANDIDATE: &str = "pipeline: candidate";
    /// The second candidate of the side-by-side view.
    pub const SECOND: &str = "pipeline: candidate (side by side)";
    /// The restored shape.
    pub const RESTORED: &str = "pipeline: restored";
}

/// The pipeline's parameters the panel edits (persisted with the app's state).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct PipelineSettings {
    /// Category C.
    pub category: Category,
    /// Task text G.
    pub task: String,
    /// Control scales λ.
    pub scales: Vec<f32>,
    /// `w_task` of Eq. 1.
    pub w_task: f64,
    /// Candidate generator.
    pub generator: GeneratorSpec,
    /// Task-region detector (`manual` reads the active cloud's painted selection).
    pub regions: RegionMethod,
    /// Seed of every random choice.
    pub seed: u64,
    /// Re-run when a parameter changes (after a first run).
    pub auto_rerun: bool,
}

impl Default for PipelineSettings {
    fn default() -> Self {
        Self {
            category: Category::Mug,
            task: String::new(),
            scales: vec![0.3, 0.5, 0.7, 0.9],
            w_task: 1.0,
            generator: GeneratorSpec::Prior(PriorParams::default()),
            regions: RegionMethod::Parts,
            seed: 0,
            auto_rerun: true,
        }
    }
}

/// How the gallery orders candidates.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum SortBy {
    /// By control scale λ (the generator's order).
    #[default]
    Scale,
    /// Most plausible first.
    Score,
}

/// What the Pipeline panel asks for.
#[derive(Debug, Clone, PartialEq)]
pub enum PipelineCommand {
    /// Show or hide the panel.
    Show(bool),
    /// Category C.
    SetCategory(Category),
    /// Task text G.
    SetTask(String),
    /// Control scales λ.
    SetScales(Vec<f32>),
    /// `w_task`.
    SetWTask(f64),
    /// The generator.
    SetGenerator(GeneratorSpec),
    /// The regions method.
    SetRegions(RegionMethod),
    /// The seed.
    SetSeed(u64),
    /// Re-run on parameter changes.
    SetAutoRerun(bool),
    /// Run the pipeline on the active cloud (again: only what changed recomputes).
    Run,
    /// Stop the running pipeline at the next stage.
    Cancel,
    /// Show what a stage produced in the viewport.
    ShowStage(Stage),
    /// Show candidate `i` in the viewport and the plots.
    SelectCandidate(usize),
    /// Show a second candidate beside the selected one (`None`: off).
    SideBySide(Option<usize>),
    /// Order the gallery.
    Sort(SortBy),
    /// Restore this candidate instead of the most plausible (`None`: the most plausible).
    Choose(Option<usize>),
    /// Write the session of the last run (as `tosc run --session`).
    SaveSession(PathBuf),
}

/// A stage's state in the stepper.
#[derive(Debug, Clone, PartialEq, Default)]
pub enum StepStatus {
    /// Not reached (yet, or in this run).
    #[default]
    Pending,
    /// Computing.
    Running,
    /// Done.
    Done {
        /// Taken from the cache.
        cached: bool,
        /// Wall time, seconds (0 when cached).
        seconds: f64,
    },
    /// Failed with this error.
    Failed(String),
    /// Cancelled by the user (or by a parameter change that re-runs it).
    Cancelled,
}

/// The shape model, loaded once.
#[derive(Clone, Default)]
enum ModelState {
    #[default]
    NotLoaded,
    Loading,
    Loaded(Arc<dyn ShapeModel>),
    Failed(String),
}

/// A loaded model handed back by the loading job.
#[derive(Clone)]
pub struct LoadedModel(pub Arc<dyn ShapeModel>);

impl std::fmt::Debug for LoadedModel {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.0.name())
    }
}

/// Ids of the pipeline's layers (slot ids, stable across removals).
#[derive(Debug, Default, Clone, Copy)]
struct LayerIds {
    input: Option<u64>,
    visible: Option<u64>,
    candidate: Option<u64>,
    second: Option<u64>,
    restored: Option<u64>,
}

/// The viewpoint camera as lines (no layer type draws lines), and its renderer item.
#[derive(Debug, Default)]
pub(super) struct CameraOverlay {
    pub(super) lines: Option<Lines>,
    pub(super) visible: bool,
    pub(super) item: Option<crate::render::ItemId>,
    pub(super) dirty: bool,
}

/// The pipeline's runtime state beside the app's.
#[derive(Default)]
#[allow(clippy::struct_excessive_bools)] // independent flags of the run loop
pub struct PipelineRun {
    pipeline: Option<Pipeline>,
    worker: Option<Worker>,
    model: ModelState,
    steps: [StepStatus; Stage::ALL.len()],
    results: [Option<StageResult>; Stage::ALL.len()],
    pinned: Option<Stage>,
    latest: Option<Stage>,
    candidate: usize,
    second: Option<usize>,
    sort: SortBy,
    choose: Option<usize>,
    /// Parameters changed since the last run started.
    stale: bool,
    /// A run waits for the model.
    pending: bool,
    /// Run again when the (cancelled) worker is back: Run was pressed during a run.
    restart: bool,
    /// At least one run started (auto re-run applies from then).
    ran: bool,
    /// The cloud the last run used: its slot id and file.
    source: Option<(u64, Option<PathBuf>)>,
    layers: LayerIds,
    pub(super) camera: CameraOverlay,
    logger: StageLogger,
    /// The depth image as a texture, rebuilt when the depth stage re-runs.
    depth_texture: Option<egui::TextureHandle>,
    depth_dirty: bool,
    /// Gallery thumbnails of the fused candidates: the fusion result they show (to drop
    /// stale ones), the rendered images, their textures once uploaded.
    thumbs_of: Option<Arc<crate::pipeline::FuseOutput>>,
    thumb_images: Vec<crate::render::Image>,
    thumb_textures: Vec<egui::TextureHandle>,
}

/// Thumbnail size, pixels.
const THUMB: (u32, u32) = (96, 72);

/// Renders each fused candidate offscreen (one iso camera framing them all, so sizes
/// compare), coloured by the observed mask.
///
/// # Errors
/// The renderer's, as text (no adapter, a failed read-back).
pub fn render_thumbnails(clouds: &[PointCloud]) -> Result<Vec<crate::render::Image>, String> {
    use crate::render::{ColorBy, Edl, OrbitCamera, PointSize, Preset, View, scene};
    let mut off = crate::render::Offscreen::new().map_err(|e| e.to_string())?;
    let style = scene::Style {
        color_by: ColorBy::Attribute(crate::cloud::OBSERVED.to_owned()),
        point_size: PointSize::Pixels(2.0),
        ..scene::Style::default()
    };
    let mut ids = Vec::new();
    let mut bounds = None;
    for c in clouds {
        let styled = scene::points_item(c, &style)
            .or_else(|_| {
                scene::points_item(
                    c,
                    &scene::Style {
                        color_by: ColorBy::Solid(MASK_OTHER),
                        ..style.clone()
                    },
                )
            })
            .map_err(|e| e.to_string())?;
        bounds = scene::union(bounds, styled.item.bounds());
        ids.push(off.add(&styled.item));
    }
    let Some(b) = bounds else {
        return Ok(Vec::new());
    };
    let camera = OrbitCamera::preset(Preset::Iso, &b, THUMB.0 as f32 / THUMB.1 as f32)
        .to_camera(THUMB.0, THUMB.1);
    let mut view = View::new(camera);
    view.background = [27, 27, 27, 255];
    view.edl = Some(Edl::default());
    let mut out = Vec::new();
    for (i, _) in ids.iter().enumerate() {
        for (j, id) in ids.iter().enumerate() {
            off.renderer.set_visible(*id, i == j);
        }
        out.push(off.render(&view).map_err(|e| e.to_string())?);
    }
    Ok(out)
}

impl std::fmt::Debug for PipelineRun {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("PipelineRun")
            .field("steps", &self.steps)
            .field("running", &self.worker.is_some())
            .finish_non_exhaustive()
    }
}

/// The prior's sensor position (`PriorParams::sensor`): a checkbox, then x, y, z. Turned
/// on it starts at the depth view's camera when a run has one.
fn sensor_editor(app: &mut InspectorApp, ui: &mut egui::Ui, p: &PriorParams) {
    let mut on = p.sensor.is_some();
    let toggled = ui
        .checkbox(&mut on, "sensor")
        .on_hover_text(
            "Where the scanner was (the cloud's frame, metres): the prior's template fit \
             judges visibility from there and tries each template upside down (tosc run \
             --sensor). Off: from the estimated depth view, where a vessel's open end and \
             bottom can look alike.",
        )
        .changed();
    let mut sensor = p.sensor;
    if toggled {
        sensor = on.then(|| match app.pipe.result(Stage::Depth) {
            Some(StageResult::Depth(d)) => d.camera.pose.position,
            _ => [0.0, 0.0, 0.5],
        });
    }
    let mut edited = false;
    if let Some(v) = &mut sensor {
        for (axis, x) in ["x", "y", "z"].iter().zip(v.iter_mut()) {
            edited |= ui
                .add(
                    egui::DragValue::new(x)
                        .speed(0.005)
                        .max_decimals(3)
                        .prefix(format!("{axis} ")),
                )
                .changed();
        }
    }
    if toggled || edited {
        push(
            app,
            PipelineCommand::SetGenerator(GeneratorSpec::Prior(PriorParams {
                sensor,
                ..p.clone()
            })),
        );
    }
}

/// The pipeline's parameters from the panel's settings and the user's choice.
fn params_of(s: &PipelineSettings, choose: Option<usize>) -> PipelineParams {
    let mut p = PipelineParams {
        seed: s.seed,
        ..PipelineParams::default()
    };
    p.generate.generator = s.generator.clone();
    p.generate.scales.clone_from(&s.scales);
    p.regions.method = s.regions.clone();
    p.align.icp.w_task = s.w_task;
    p.restore.choose = choose;
    p
}

/// The painted selection as indices into the loaded cloud (`regions.painted_source`): the
/// regions stage maps them into `P_in` through stage 0's source indices, and handing
/// indices (rather than the mask attribute) keeps stage 0's key free of the selection, so
/// painting re-runs the regions stage and after, nothing before. `None` when nothing is
/// painted.
fn painted_source(selection: &[bool]) -> Option<Vec<u32>> {
    selection.iter().any(|&b| b).then(|| {
        selection
            .iter()
            .enumerate()
            .filter(|&(_, &b)| b)
            .map(|(i, _)| i as u32)
            .collect()
    })
}

/// Nearest-neighbour distances from `points` to `to`, metres (zeros when `to` is empty).
fn distances(points: &[[f32; 3]], to: &[[f32; 3]]) -> Vec<f32> {
    KdTree::new(to).nearest_all(points).map_or_else(
        || vec![0.0; points.len()],
        |nb| nb.iter().map(|n| n.dist2.sqrt()).collect(),
    )
}

fn with_scalar(mut cloud: PointCloud, name: &str, values: Vec<f32>) -> PointCloud {
    if values.len() == cloud.len() {
        cloud
            .attributes
            .insert(name.to_owned(), Attribute::Scalar(values));
    }
    cloud
}

/// The viewpoint camera as a small frustum (apex at the eye, the image rectangle at a
/// quarter of the distance to the target) and its line of sight.
#[must_use]
pub fn frustum_lines(camera: &Camera, target: [f32; 3]) -> Lines {
    let eye = glam::Vec3::from(camera.pose.position);
    let d = (glam::Vec3::from(target) - eye).length().max(1e-3);
    let z = 0.25 * d;
    let (w, h) = (
        camera.intrinsics.width as f32,
        camera.intrinsics.height as f32,
    );
    let c = [(0.0, 0.0), (w, 0.0), (w, h), (0.0, h)].map(|(u, v)| camera.unproject(u, v, z));
    let mut segments = Vec::new();
    for i in 0..4 {
        segments.push([eye.to_array(), c[i].to_array()]);
        segments.push([c[i].to_array(), c[(i + 1) % 4].to_array()]);
    }
    // The image's top edge is marked by a tick towards -y (OpenCV: y down).
    let top = 0.5 * (c[0] + c[1]);
    let up = (c[0] - c[3]).normalize_or_zero() * 0.15 * (c[1] - c[0]).length();
    segments.push([top.to_array(), (top + up).to_array()]);
    let accent = [MASK_SELECTED[0], MASK_SELECTED[1], MASK_SELECTED[2], 255];
    let mut colors = vec![accent; segments.len()];
    segments.push([eye.to_array(), target]);
    colors.push([MASK_OTHER[0], MASK_OTHER[1], MASK_OTHER[2], 255]);
    Lines {
        segments,
        colors,
        width_px: 2.0,
    }
}

impl PipelineRun {
    /// Each stage's status in the last (or current) run, in stage order.
    #[must_use]
    pub fn steps(&self) -> &[StepStatus; Stage::ALL.len()] {
        &self.steps
    }

    /// Whether a run is in progress (or waits for the model).
    #[must_use]
    pub fn running(&self) -> bool {
        self.worker.is_some() || self.pending
    }

    /// The pipeline with its cache, while no run holds it.
    #[must_use]
    pub fn pipeline(&self) -> Option<&Pipeline> {
        self.pipeline.as_ref()
    }

    /// The latest result of `stage` (also while a run goes on).
    #[must_use]
    pub fn result(&self, stage: Stage) -> Option<&StageResult> {
        self.results[stage.index()].as_ref()
    }

    /// The stage the viewport shows: the one clicked in the stepper, else the latest done.
    #[must_use]
    pub fn shown_stage(&self) -> Option<Stage> {
        self.pinned.or(self.latest)
    }

    /// The candidate shown and plotted.
    #[must_use]
    pub fn candidate(&self) -> usize {
        self.candidate
    }

    /// The candidate shown beside it, when on.
    #[must_use]
    pub fn second(&self) -> Option<usize> {
        self.second
    }

    fn candidate_count(&self) -> usize {
        match self.result(Stage::Generate) {
            Some(StageResult::Generate(g)) => g.candidates.len(),
            _ => 0,
        }
    }

    fn chosen(&self) -> Option<usize> {
        match self.result(Stage::Restore) {
            Some(StageResult::Restore(r)) => Some(r.chosen),
            _ => None,
        }
    }

    /// Candidate indices in gallery order.
    #[must_use]
    pub fn gallery_order(&self) -> Vec<usize> {
        let n = self.candidate_count();
        let mut order: Vec<usize> = (0..n).collect();
        if let Some(StageResult::Generate(g)) = self.result(Stage::Generate) {
            match self.sort {
                SortBy::Scale => order.sort_by(|&a, &b| {
                    g.candidates[a]
                        .scale
                        .total_cmp(&g.candidates[b].scale)
                        .then(a.cmp(&b))
                }),
                SortBy::Score => {
                    if let Some(StageResult::Score(s)) = self.result(Stage::Score) {
                        // By the logit: the sigmoid saturates at 1 in f32.
                        let logit = |i: usize| -> f64 {
                            s.kl_terms.get(i).map_or(f64::NEG_INFINITY, |t| {
                                t.iter().map(|&v| f64::from(v)).sum()
                            })
                        };
                        order.sort_by(|&a, &b| logit(b).total_cmp(&logit(a)).then(a.cmp(&b)));
                    }
                }
            }
        }
        order
    }
}

impl InspectorApp {
    /// A new viewer link or file starts empty: the finished stages go to Rerun again, in
    /// pipeline order.
    pub(super) fn restream_stages(&mut self) {
        let results: Vec<StageResult> = self.pipe.results.iter().flatten().cloned().collect();
        let mut logger = StageLogger::new();
        let mut errors = Vec::new();
        for r in &results {
            errors.extend(self.stream.log_stage(&mut logger, r));
        }
        self.pipe.logger = logger;
        for e in errors {
            self.note(Level::Warn, format!("Rerun: {e}"));
        }
    }

    /// The pipeline panel's runtime state (steps, results, the pipeline between runs).
    #[must_use]
    pub fn pipeline_run(&self) -> &PipelineRun {
        &self.pipe
    }

    /// Applies one pipeline command.
    pub(super) fn apply_pipeline(&mut self, c: PipelineCommand) {
        let s = &mut self.state.pipeline;
        let changed = match c {
            PipelineCommand::Show(on) => {
                self.state.show_pipeline = on;
                false
            }
            PipelineCommand::SetCategory(v) => replace(&mut s.category, v),
            PipelineCommand::SetTask(v) => replace(&mut s.task, v),
            PipelineCommand::SetScales(v) => {
                let v: Vec<f32> = v.into_iter().map(|l| l.clamp(0.0, 1.0)).collect();
                replace(&mut s.scales, v)
            }
            PipelineCommand::SetWTask(v) => replace(&mut s.w_task, v.max(0.0)),
            PipelineCommand::SetGenerator(v) => replace(&mut s.generator, v),
            PipelineCommand::SetRegions(v) => replace(&mut s.regions, v),
            PipelineCommand::SetSeed(v) => replace(&mut s.seed, v),
            PipelineCommand::SetAutoRerun(v) => {
                s.auto_rerun = v;
                false
            }
            PipelineCommand::Run => {
                self.pipe.pinned = None;
                self.start_run();
                false
            }
            PipelineCommand::Cancel => {
                self.pipe.pending = false;
                self.pipe.stale = false;
                self.pipe.restart = false;
                if let Some(w) = &self.pipe.worker {
                    w.cancel();
                }
                false
            }
            PipelineCommand::ShowStage(stage) => {
                self.pipe.pinned = Some(stage);
                self.refresh_pipeline_layers();
                false
            }
            PipelineCommand::SelectCandidate(i) => {
                if i < self.pipe.candidate_count() {
                    self.pipe.candidate = i;
                    // The restored view shows no candidate: go to the fused one.
                    if self.pipe.shown_stage().is_none_or(|st| {
                        !matches!(
                            st,
                            Stage::Generate
                                | Stage::Regions
                                | Stage::Align
                                | Stage::Fuse
                                | Stage::Score
                        )
                    }) {
                        self.pipe.pinned = Some(if self.pipe.result(Stage::Fuse).is_some() {
                            Stage::Fuse
                        } else {
                            Stage::Generate
                        });
                    }
                    self.refresh_pipeline_layers();
                }
                false
            }
            PipelineCommand::SideBySide(j) => {
                self.pipe.second = j.filter(|&j| j < self.pipe.candidate_count());
                self.refresh_pipeline_layers();
                false
            }
            PipelineCommand::Sort(by) => {
                self.pipe.sort = by;
                false
            }
            PipelineCommand::Choose(i) => {
                self.pipe.choose = i;
                true
            }
            PipelineCommand::SaveSession(path) => {
                self.save_session(&path);
                false
            }
        };
        if changed {
            self.pipe.stale = true;
            if let Some(w) = &self.pipe.worker {
                // Stop at the next stage; the run starts again when the worker is back.
                w.cancel();
            }
        }
    }

    /// A selection edit on layer `id`: with `manual` regions on the run's cloud, the task
    /// region changed (auto re-run then runs the regions stage onwards).
    pub(super) fn pipeline_selection_edited(&mut self, id: u64) {
        if self.state.pipeline.regions == RegionMethod::Manual
            && self.pipe.source.as_ref().is_some_and(|(s, _)| *s == id)
        {
            self.pipe.stale = true;
            if let Some(w) = &self.pipe.worker {
                w.cancel();
            }
        }
    }

    /// Starts a run on the active cloud (or asks the model first, or restarts a running
    /// one).
    fn start_run(&mut self) {
        if let Some(w) = &self.pipe.worker {
            w.cancel();
            self.pipe.restart = true;
            return;
        }
        match &self.pipe.model {
            ModelState::NotLoaded => {
                self.pipe.model = ModelState::Loading;
                self.pipe.pending = true;
                self.jobs.spawn("loading the DAE".to_owned(), || {
                    Outcome::Model(
                        crate::models::dae::Dae::load_default()
                            .map(|d| LoadedModel(Arc::new(d)))
                            .map_err(|e| e.to_string()),
                    )
                });
                return;
            }
            ModelState::Loading => {
                self.pipe.pending = true;
                return;
            }
            ModelState::Loaded(_) | ModelState::Failed(_) => {}
        }
        self.pipe.pending = false;
        let Some(i) = self.active else {
            self.note(
                Level::Warn,
                "pipeline: open a cloud first (the run uses the active cloud)".to_owned(),
            );
            return;
        };
        let slot = &self.slots[i];
        let Geometry::Cloud(cloud) = &slot.layer.geometry else {
            let name = slot.layer.name.clone();
            self.note(
                Level::Warn,
                format!("pipeline: {name} is a mesh; sample it into a cloud to run on it"),
            );
            return;
        };
        let mut cloud = cloud.clone();
        cloud.attributes.remove(SELECTION_ATTRIBUTE);
        let selection: Vec<bool> = slot
            .layer
            .selection
            .as_ref()
            .map(|s| s.mask().to_vec())
            .unwrap_or_default();
        let source = (self.slot_id(i), slot.layer.path.clone());
        let mut params = params_of(&self.state.pipeline, self.pipe.choose);
        if params.regions.method == RegionMethod::Manual {
            params.regions.painted_source = painted_source(&selection);
        }
        let model = match &self.pipe.model {
            ModelState::Loaded(m) => Some(Arc::clone(m)),
            _ => None,
        };
        let mut pipeline = self
            .pipe
            .pipeline
            .take()
            .unwrap_or_else(|| Pipeline::new(params.clone(), None));
        pipeline.params = params;
        pipeline.set_model(model);
        pipeline.set_input(PipelineInput {
            cloud,
            category: self.state.pipeline.category,
            task: self.state.pipeline.task.clone(),
        });
        // A new source cloud: hide it (the input layer shows the same points).
        if self
            .pipe
            .source
            .as_ref()
            .is_none_or(|(id, _)| *id != source.0)
        {
            self.set_slot_visible(source.0, false);
        }
        self.pipe.source = Some(source);
        self.pipe.steps = Default::default();
        self.pipe.stale = false;
        self.pipe.ran = true;
        self.pipe.logger = StageLogger::new();
        self.pipe.worker = Some(Worker::spawn(pipeline, Stage::Restore));
    }

    /// Runs the pipeline on to stage 9 with `model` and `params` (the Grasp panel's run on the
    /// restored shape): stages 0-8 come from the cache.
    pub(super) fn start_grasp_stage(
        &mut self,
        model: Arc<dyn GraspModel>,
        params: GraspParams,
    ) -> Result<(), String> {
        if self.pipe.worker.is_some() {
            return Err("the pipeline is running; grasp when it is done".to_owned());
        }
        let mut pipeline = self.pipe.pipeline.take().ok_or("run the pipeline first")?;
        pipeline.set_grasp_model(Some(model));
        pipeline.params.grasp = params;
        self.pipe.steps[Stage::Grasp.index()] = StepStatus::Pending;
        self.pipe.worker = Some(Worker::spawn(pipeline, Stage::Grasp));
        Ok(())
    }

    /// The model job is back.
    pub(super) fn model_loaded(&mut self, result: Result<LoadedModel, String>) {
        self.pipe.model = match result {
            Ok(m) => {
                tracing::debug!("loaded the plausibility model {m:?}");
                self.note(
                    Level::Info,
                    "loaded the plausibility model (DAE)".to_owned(),
                );
                ModelState::Loaded(m.0)
            }
            Err(e) => {
                self.note(
                    Level::Error,
                    format!("cannot load the DAE (the score stage will fail): {e}"),
                );
                ModelState::Failed(e)
            }
        };
        if self.pipe.pending {
            self.start_run();
        }
    }

    /// The thumbnail job is back.
    pub(super) fn thumbnails_done(
        &mut self,
        of: &Arc<crate::pipeline::FuseOutput>,
        result: Result<Vec<crate::render::Image>, String>,
    ) {
        if !self
            .pipe
            .thumbs_of
            .as_ref()
            .is_some_and(|t| Arc::ptr_eq(t, of))
        {
            return; // a newer fusion is being drawn
        }
        match result {
            Ok(images) => {
                self.pipe.thumb_images = images;
                self.pipe.thumb_textures.clear();
            }
            Err(e) => self.note(Level::Warn, format!("no candidate thumbnails: {e}")),
        }
    }

    /// Handles the worker's events; with `wait`, until the run ends. Returns whether
    /// anything happened.
    pub(super) fn poll_pipeline(&mut self, wait: bool) -> bool {
        let Some(worker) = &self.pipe.worker else {
            return false;
        };
        let mut events = Vec::new();
        if wait {
            while let Ok(e) = worker.events().recv() {
                events.push(e);
            }
        } else {
            while let Ok(e) = worker.events().try_recv() {
                events.push(e);
            }
        }
        // The sender goes with the thread: finished and drained means every event is in.
        let done = worker.is_finished() && worker.events().try_recv().is_err();
        let any = !events.is_empty() || done;
        for e in events {
            self.pipeline_event(e);
        }
        if done && let Some(worker) = self.pipe.worker.take() {
            let (pipeline, result) = worker.join();
            self.pipe.pipeline = pipeline;
            // A run that stopped before stage 9 without failing (never, but say so).
            self.grasp_stage_done(Err("the pipeline run ended before the grasps".to_owned()));
            if let Err(e) = result
                && self.pipe.pipeline.is_none()
            {
                self.note(Level::Error, format!("pipeline: {e}"));
            }
            if self.pipe.restart || (self.pipe.stale && self.state.pipeline.auto_rerun) {
                self.pipe.restart = false;
                self.start_run();
            }
        }
        any
    }

    /// Starts a re-run after parameter changes, when auto re-run is on.
    pub(super) fn auto_rerun(&mut self) {
        if self.pipe.stale
            && self.pipe.ran
            && self.state.pipeline.auto_rerun
            && self.pipe.worker.is_none()
            && !self.pipe.pending
        {
            self.start_run();
        }
    }

    fn pipeline_event(&mut self, e: Event) {
        match e {
            Event::Started { stage } => self.pipe.steps[stage.index()] = StepStatus::Running,
            Event::Finished {
                stage,
                result,
                cached,
                seconds,
            } => {
                self.pipe.steps[stage.index()] = StepStatus::Done { cached, seconds };
                for e in self.stream.log_stage(&mut self.pipe.logger, &result) {
                    self.note(Level::Warn, format!("Rerun: stage {stage}: {e}"));
                }
                if result.stage() == Stage::Depth && !cached {
                    self.pipe.depth_dirty = true;
                }
                if let StageResult::Fuse(f) = &result
                    && self.has_gpu()
                    && self
                        .pipe
                        .thumbs_of
                        .as_ref()
                        .is_none_or(|t| !Arc::ptr_eq(t, f))
                {
                    // Thumbnails only where there is a GPU to show them (not in tests
                    // without a window).
                    self.pipe.thumbs_of = Some(Arc::clone(f));
                    let of = Arc::clone(f);
                    self.jobs.spawn("rendering thumbnails".to_owned(), move || {
                        Outcome::Thumbnails {
                            result: render_thumbnails(&of.candidates),
                            of,
                        }
                    });
                }
                if let StageResult::Grasp(g) = &result {
                    // The Grasp panel shows stage 9; the view stays on the restoration.
                    self.grasp_stage_done(Ok((g, seconds)));
                    self.pipe.results[stage.index()] = Some(result);
                    return;
                }
                self.pipe.results[stage.index()] = Some(result);
                self.pipe.latest = Some(stage);
                if stage == Stage::Generate && self.pipe.candidate >= self.pipe.candidate_count() {
                    self.pipe.candidate = 0;
                    self.pipe.second = None;
                }
                if stage == Stage::Restore
                    && let Some(c) = self.pipe.chosen()
                    && self.pipe.pinned.is_none()
                {
                    self.pipe.candidate = c;
                }
                self.refresh_pipeline_layers();
            }
            Event::Failed { stage, error } => {
                let cancelled = error.is_cancelled();
                self.pipe.steps[stage.index()] = if cancelled {
                    StepStatus::Cancelled
                } else {
                    StepStatus::Failed(error.to_string())
                };
                for r in &mut self.pipe.results[stage.index()..] {
                    *r = None;
                }
                if !cancelled {
                    self.note(
                        Level::Error,
                        format!("pipeline: stage {stage} failed: {error}"),
                    );
                }
                self.grasp_stage_done(Err(format!("stage {stage}: {error}")));
                self.refresh_pipeline_layers();
            }
        }
    }

    /// Puts every stage result the shown stage needs into layers and shows only those.
    #[allow(clippy::too_many_lines)] // one layer after another
    fn refresh_pipeline_layers(&mut self) {
        let shown = self.pipe.shown_stage();
        let at = |s: &[Stage]| shown.is_some_and(|x| s.contains(&x));
        let input = match self.pipe.result(Stage::Input) {
            Some(StageResult::Input(i)) => Some(Arc::clone(i)),
            _ => None,
        };
        let regions = match self.pipe.result(Stage::Regions) {
            Some(StageResult::Regions(r)) => Some(Arc::clone(r)),
            _ => None,
        };
        if let Some(inp) = &input {
            let cloud = view::input_cloud(inp, regions.as_deref());
            let color = if regions.is_some() {
                ColorMode::Attribute(TASK_ATTRIBUTE.to_owned())
            } else {
                ColorMode::Solid(MASK_OTHER)
            };
            let visible = at(&[
                Stage::Input,
                Stage::Viewpoint,
                Stage::Depth,
                Stage::Regions,
                Stage::Align,
                Stage::Restore,
            ]);
            self.pipe.layers.input =
                Some(self.put_layer(self.pipe.layers.input, names::INPUT, cloud, color, visible));
        }
        if let (Some(inp), Some(StageResult::Viewpoint(v))) =
            (&input, self.pipe.result(Stage::Viewpoint))
        {
            let pts: Vec<[f32; 3]> = v
                .viewpoint
                .visible
                .iter()
                .filter_map(|&k| inp.cloud.positions.get(k).copied())
                .collect();
            let target = v.viewpoint.target;
            let camera = v
                .viewpoint
                .camera(crate::geom::camera::Intrinsics::default());
            let visible = at(&[Stage::Viewpoint, Stage::Depth]);
            let created = self.pipe.layers.visible.is_none();
            let id = self.put_layer(
                self.pipe.layers.visible,
                names::VISIBLE,
                PointCloud::from_positions(pts),
                ColorMode::Solid(MASK_SELECTED),
                visible,
            );
            if created {
                // The visible points are input points: drawn larger, so they show over
                // the input layer's splats at the same places.
                self.scale_point_size(id, 1.6);
            }
            self.pipe.layers.visible = Some(id);
            let camera = match self.pipe.result(Stage::Depth) {
                Some(StageResult::Depth(d)) => d.camera,
                _ => camera,
            };
            self.pipe.camera.lines = Some(frustum_lines(&camera, target));
            self.pipe.camera.visible = visible;
            self.pipe.camera.dirty = true;
        } else if self.pipe.camera.lines.is_some() {
            self.pipe.camera.lines = None;
            self.pipe.camera.dirty = true;
        }
        let cand_stage = shown.filter(|s| {
            matches!(
                s,
                Stage::Generate | Stage::Regions | Stage::Align | Stage::Fuse | Stage::Score
            )
        });
        let first = self.candidate_cloud(cand_stage.unwrap_or(Stage::Fuse), self.pipe.candidate);
        let mut offset = 0.0;
        if let Some((cloud, color)) = first {
            offset = cloud.bounds().map_or(0.0, |b| 1.2 * (b.max[0] - b.min[0]));
            self.pipe.layers.candidate = Some(self.put_layer(
                self.pipe.layers.candidate,
                names::CANDIDATE,
                cloud,
                color,
                cand_stage.is_some(),
            ));
        } else if let Some(id) = self.pipe.layers.candidate {
            self.set_slot_visible(id, false);
        }
        let second = self
            .pipe
            .second
            .and_then(|j| self.candidate_cloud(cand_stage.unwrap_or(Stage::Fuse), j));
        if let Some((mut cloud, color)) = second {
            for p in &mut cloud.positions {
                p[0] += offset;
            }
            self.pipe.layers.second = Some(self.put_layer(
                self.pipe.layers.second,
                names::SECOND,
                cloud,
                color,
                cand_stage.is_some(),
            ));
        } else if let Some(id) = self.pipe.layers.second {
            self.set_slot_visible(id, false);
        }
        if let Some(StageResult::Restore(r)) = self.pipe.result(Stage::Restore) {
            let cloud = r.restored.clone();
            // Not the candidate's palette colour: candidate 0's is the task/selection orange.
            let color = ColorMode::Solid(crate::render::color::POINTS_DEFAULT);
            self.pipe.layers.restored = Some(self.put_layer(
                self.pipe.layers.restored,
                names::RESTORED,
                cloud,
                color,
                at(&[Stage::Restore]),
            ));
        } else if let Some(id) = self.pipe.layers.restored {
            self.set_slot_visible(id, false);
        }
    }

    /// Candidate `k` as the shown stage has it, with its attributes and default colour.
    fn candidate_cloud(&self, stage: Stage, k: usize) -> Option<(PointCloud, ColorMode)> {
        let input = match self.pipe.result(Stage::Input) {
            Some(StageResult::Input(i)) => Some(&i.cloud.positions),
            _ => None,
        };
        // The palette after Rerun's candidate colour 0, which is the task/selection orange.
        let solid = ColorMode::Solid(candidate_color(k + 1));
        let generated = || -> Option<(PointCloud, ColorMode)> {
            let Some(StageResult::Generate(g)) = self.pipe.result(Stage::Generate) else {
                return None;
            };
            let regions = match self.pipe.result(Stage::Regions) {
                Some(StageResult::Regions(r)) => Some(&**r),
                _ => None,
            };
            let cloud = view::generated_cloud(g, regions, k)?;
            let own_mask =
                regions.is_some_and(|r| r.candidates.get(k).is_some_and(Option::is_some));
            let color = if stage == Stage::Regions && own_mask {
                ColorMode::Attribute(TASK_ATTRIBUTE.to_owned())
            } else if cloud.attributes.contains_key(crate::cloud::PART) {
                ColorMode::Attribute(crate::cloud::PART.to_owned())
            } else {
                solid.clone()
            };
            Some((cloud, color))
        };
        let aligned = || -> Option<(PointCloud, ColorMode)> {
            let Some(StageResult::Align(a)) = self.pipe.result(Stage::Align) else {
                return None;
            };
            let mut cloud = view::aligned_cloud(a, k)?;
            if let Some(inp) = input {
                let d = distances(&cloud.positions, inp);
                cloud = with_scalar(cloud, DISTANCE_ATTRIBUTE, d);
            }
            Some((cloud, solid.clone()))
        };
        let fused = || -> Option<(PointCloud, ColorMode)> {
            let Some(StageResult::Fuse(f)) = self.pipe.result(Stage::Fuse) else {
                return None;
            };
            let mut cloud = f.candidates.get(k)?.clone();
            if let Some(inp) = input {
                let d = distances(&cloud.positions, inp);
                cloud = with_scalar(cloud, DISTANCE_ATTRIBUTE, d);
            }
            // The model restores the chosen candidate only (stage 8): "restore" in the
            // gallery moves the residual to another.
            if let Some(StageResult::Restore(r)) = self.pipe.result(Stage::Restore)
                && r.chosen == k
            {
                let d = distances(&cloud.positions, &r.restored.positions);
                cloud = with_scalar(cloud, RESIDUAL_ATTRIBUTE, d);
            }
            Some((
                cloud,
                ColorMode::Attribute(crate::cloud::OBSERVED.to_owned()),
            ))
        };
        match stage {
            Stage::Generate | Stage::Regions => generated(),
            Stage::Align => aligned().or_else(generated),
            _ => fused().or_else(aligned).or_else(generated),
        }
    }

    fn save_session(&mut self, path: &std::path::Path) {
        let Some(p) = &self.pipe.pipeline else {
            self.note(
                Level::Warn,
                "pipeline: no finished run to save (wait for the run to end)".to_owned(),
            );
            return;
        };
        let Some((_, Some(input_path))) = &self.pipe.source else {
            self.note(
                Level::Warn,
                "pipeline: the session needs the input cloud's file; this cloud was not read \
                 from one"
                    .to_owned(),
            );
            return;
        };
        let result =
            crate::session::Session::record(p, input_path, None, 1.0, Stage::Restore, path)
                .and_then(|s| s.save(path));
        match result {
            Ok(()) => self.note(
                Level::Info,
                format!("saved the session to {}", path.display()),
            ),
            Err(e) => self.note(Level::Error, format!("cannot save the session: {e}")),
        }
    }

    /// Uploads the depth image of the last run as a texture, when it changed.
    fn depth_texture(&mut self, ctx: &egui::Context) -> Option<egui::TextureHandle> {
        if self.pipe.depth_dirty || self.pipe.depth_texture.is_none() {
            self.pipe.depth_dirty = false;
            self.pipe.depth_texture = match self.pipe.result(Stage::Depth) {
                Some(StageResult::Depth(d)) => {
                    let img = &d.image;
                    let valid = img.depth.iter().copied().filter(|&z| z > 0.0);
                    let (lo, hi) =
                        valid.fold((f32::INFINITY, 0.0f32), |(a, b), z| (a.min(z), b.max(z)));
                    let span = (hi - lo).max(1e-6);
                    let pixels: Vec<egui::Color32> = img
                        .depth
                        .iter()
                        .map(|&z| {
                            if z > 0.0 {
                                // Near is bright, as depth viewers draw it.
                                let t = 1.0 - (z - lo) / span;
                                let c = crate::render::ColorMap::Viridis.eval(t);
                                egui::Color32::from_rgb(c[0], c[1], c[2])
                            } else {
                                egui::Color32::BLACK
                            }
                        })
                        .collect();
                    let image =
                        egui::ColorImage::new([img.width as usize, img.height as usize], pixels);
                    Some(ctx.load_texture("pipeline-depth", image, egui::TextureOptions::LINEAR))
                }
                _ => None,
            };
        }
        self.pipe.depth_texture.clone()
    }
}

fn replace<T: PartialEq>(slot: &mut T, value: T) -> bool {
    if *slot == value {
        false
    } else {
        *slot = value;
        true
    }
}

// ---------------------------------------------------------------------------------------
// Drawing

/// The Pipeline panel (right side).
pub fn panel(app: &mut InspectorApp, ui: &mut egui::Ui) {
    egui::Panel::right("pipeline")
        .resizable(true)
        .default_size(330.0)
        .show(ui, |ui| {
            egui::ScrollArea::vertical().show(ui, |ui| {
                ui.heading("Pipeline");
                parameters(app, ui);
                ui.separator();
                stepper(app, ui);
                ui.separator();
                gallery(app, ui);
                plots(app, ui);
            });
        });
}

fn push(app: &mut InspectorApp, c: PipelineCommand) {
    app.queue(Command::Pipeline(c));
}

#[allow(clippy::too_many_lines)] // one widget per parameter
fn parameters(app: &mut InspectorApp, ui: &mut egui::Ui) {
    let s = app.state.pipeline.clone();
    egui::Grid::new("pipeline-params")
        .num_columns(2)
        .show(ui, |ui| {
            let name = ui.label("category").id;
            egui::ComboBox::from_id_salt("pipeline-category")
                .selected_text(s.category.name())
                .show_ui(ui, |ui| {
                    for c in Category::ALL {
                        if ui.selectable_label(c == s.category, c.name()).clicked() {
                            push(app, PipelineCommand::SetCategory(c));
                        }
                    }
                })
                .response
                .labelled_by(name);
            ui.end_row();
            ui.label("task");
            let id = ui.make_persistent_id("pipeline-task");
            let mut text = ui
                .data(|d| d.get_temp::<String>(id))
                .unwrap_or_else(|| s.task.clone());
            let r = ui.add(
                egui::TextEdit::singleline(&mut text)
                    .hint_text("pour water from the mug")
                    .desired_width(200.0),
            );
            if r.lost_focus() && text != s.task {
                push(app, PipelineCommand::SetTask(text.clone()));
            }
            if r.has_focus() {
                ui.data_mut(|d| d.insert_temp(id, text));
            } else {
                ui.data_mut(|d| d.remove::<String>(id));
            }
            r.on_hover_text("Task text G (applied when the field loses focus or on Enter)");
            ui.end_row();
            ui.label("w_task");
            let mut w = s.w_task;
            if ui
                .add(egui::Slider::new(&mut w, 0.0..=5.0))
                .on_hover_text("Weight of the task term of Eq. 1")
                .changed()
            {
                push(app, PipelineCommand::SetWTask(w));
            }
            ui.end_row();
            let name = ui.label("generator").id;
            let kind = match &s.generator {
                GeneratorSpec::Prior(_) => "prior",
                GeneratorSpec::Command(_) => "command",
                GeneratorSpec::Import(_) => "import",
            };
            ui.horizontal(|ui| {
                egui::ComboBox::from_id_salt("pipeline-generator")
                    .selected_text(kind)
                    .show_ui(ui, |ui| {
                        for k in ["prior", "command", "import"] {
                            if ui.selectable_label(k == kind, k).clicked() && k != kind {
                                let g = match k {
                                    "prior" => GeneratorSpec::Prior(PriorParams::default()),
                                    "command" => GeneratorSpec::Command(
                                        crate::plugin::CommandParams::default(),
                                    ),
                                    _ => GeneratorSpec::Import(
                                        crate::generate::import::ImportParams {
                                            dir: PathBuf::new(),
                                        },
                                    ),
                                };
                                push(app, PipelineCommand::SetGenerator(g));
                            }
                        }
                    })
                    .response
                    .labelled_by(name);
                match &s.generator {
                    GeneratorSpec::Command(c) => {
                        let mut prog = c.program.display().to_string();
                        if ui
                            .add(egui::TextEdit::singleline(&mut prog).desired_width(120.0))
                            .on_hover_text("The generator program (docs/plugins.md)")
                            .lost_focus()
                        {
                            let mut c = c.clone();
                            c.program = PathBuf::from(prog);
                            push(
                                app,
                                PipelineCommand::SetGenerator(GeneratorSpec::Command(c)),
                            );
                        }
                    }
                    GeneratorSpec::Import(p) => {
                        let mut dir = p.dir.display().to_string();
                        if ui
                            .add(egui::TextEdit::singleline(&mut dir).desired_width(120.0))
                            .on_hover_text("Directory of precomputed candidates")
                            .lost_focus()
                        {
                            push(
                                app,
                                PipelineCommand::SetGenerator(GeneratorSpec::Import(
                                    crate::generate::import::ImportParams {
                                        dir: PathBuf::from(dir),
                                    },
                                )),
                            );
                        }
                    }
                    GeneratorSpec::Prior(p) => sensor_editor(app, ui, p),
                }
            });
            ui.end_row();
            let name = ui.label("regions").id;
            let kind = match &s.regions {
                RegionMethod::Parts => "parts",
                RegionMethod::Manual => "manual",
                RegionMethod::Import { .. } => "import",
                RegionMethod::Command(_) => "command",
            };
            ui.horizontal(|ui| {
                egui::ComboBox::from_id_salt("pipeline-regions")
                    .selected_text(kind)
                    .show_ui(ui, |ui| {
                        for k in ["parts", "manual", "import", "command"] {
                            if ui.selectable_label(k == kind, k).clicked() && k != kind {
                                let m = match k {
                                    "parts" => RegionMethod::Parts,
                                    "manual" => RegionMethod::Manual,
                                    "command" => RegionMethod::Command(
                                        crate::plugin::CommandParams::default(),
                                    ),
                                    _ => RegionMethod::Import {
                                        dir: PathBuf::new(),
                                    },
                                };
                                push(app, PipelineCommand::SetRegions(m));
                            }
                        }
                    })
                    .response
                    .labelled_by(name)
                    .on_hover_text(
                        "parts: the prior's part labels and the task lexicon; manual: the \
                         active cloud's painted selection; import: mask files; command: an \
                         external program (docs/plugins.md)",
                    );
                if let RegionMethod::Command(c) = &s.regions {
                    let mut prog = c.program.display().to_string();
                    if ui
                        .add(egui::TextEdit::singleline(&mut prog).desired_width(120.0))
                        .on_hover_text("The region program (docs/plugins.md)")
                        .lost_focus()
                    {
                        let mut c = c.clone();
                        c.program = PathBuf::from(prog);
                        push(app, PipelineCommand::SetRegions(RegionMethod::Command(c)));
                    }
                }
                if let RegionMethod::Import { dir } = &s.regions {
                    let mut d = dir.display().to_string();
                    if ui
                        .add(egui::TextEdit::singleline(&mut d).desired_width(120.0))
                        .lost_focus()
                    {
                        push(
                            app,
                            PipelineCommand::SetRegions(RegionMethod::Import {
                                dir: PathBuf::from(d),
                            }),
                        );
                    }
                }
            });
            ui.end_row();
        });
    scales_editor(app, ui, &s.scales);
    ui.horizontal(|ui| {
        let running = app.pipe.running();
        let has_cloud = app.active_layer().is_some_and(|l| l.selection.is_some());
        if ui
            .add_enabled(has_cloud, egui::Button::new("Run"))
            .on_hover_text("Run the pipeline on the active cloud (only what changed recomputes)")
            .clicked()
        {
            push(app, PipelineCommand::Run);
        }
        if ui
            .add_enabled(running, egui::Button::new("Cancel"))
            .clicked()
        {
            push(app, PipelineCommand::Cancel);
        }
        let mut auto = s.auto_rerun;
        if ui
            .checkbox(&mut auto, "auto re-run")
            .on_hover_text("Run again when a parameter changes")
            .changed()
        {
            push(app, PipelineCommand::SetAutoRerun(auto));
        }
        if running {
            ui.spinner();
        }
    });
    match &app.pipe.model {
        ModelState::NotLoaded => {
            ui.label(
                egui::RichText::new("DAE: loaded on the first run")
                    .weak()
                    .small(),
            );
        }
        ModelState::Loading => {
            ui.label(egui::RichText::new("DAE: loading…").small());
        }
        ModelState::Loaded(_) => {
            ui.label(egui::RichText::new("DAE: loaded").weak().small());
        }
        ModelState::Failed(e) => {
            ui.label(
                egui::RichText::new("DAE: not available")
                    .color(ui.visuals().error_fg_color)
                    .small(),
            )
            .on_hover_text(e.as_str());
        }
    }
    if ui
        .add_enabled(
            app.pipe.pipeline.is_some() && app.pipe.ran,
            egui::Button::new("Save session…"),
        )
        .on_hover_text("The run's inputs, parameters and result fingerprints (tosc replay)")
        .clicked()
    {
        app.queue(Command::Dialog(DialogPurpose::SaveSession));
    }
}

fn scales_editor(app: &mut InspectorApp, ui: &mut egui::Ui, scales: &[f32]) {
    ui.horizontal(|ui| {
        ui.label("control scales λ");
        if ui
            .small_button("+")
            .on_hover_text("Add a control scale")
            .clicked()
        {
            let mut v = scales.to_vec();
            v.push(v.last().map_or(0.5, |&l| (l + 0.1).min(1.0)));
            push(app, PipelineCommand::SetScales(v));
        }
    });
    let mut edited: Option<Vec<f32>> = None;
    for (i, &l) in scales.iter().enumerate() {
        ui.push_id(("scale", i), |ui| {
            ui.horizontal(|ui| {
                let mut v = l;
                // Only on release: every λ change re-runs generation.
                let r = ui.add(egui::Slider::new(&mut v, 0.0..=1.0).text(format!("λ{i}")));
                if r.drag_stopped() || (r.changed() && !r.dragged()) {
                    let mut all = scales.to_vec();
                    all[i] = v;
                    edited = Some(all);
                }
                if ui
                    .add_enabled(scales.len() > 1, egui::Button::new("x").small())
                    .on_hover_text("Remove this scale")
                    .clicked()
                {
                    let mut all = scales.to_vec();
                    all.remove(i);
                    edited = Some(all);
                }
            });
        });
    }
    if let Some(v) = edited {
        push(app, PipelineCommand::SetScales(v));
    }
}

fn stepper(app: &mut InspectorApp, ui: &mut egui::Ui) {
    ui.strong("Stages");
    let shown = app.pipe.shown_stage();
    let deterministic = app.is_deterministic();
    for stage in Stage::ALL {
        let status = app.pipe.steps[stage.index()].clone();
        // (filled, detail, colour): a painted dot, as the default fonts lack symbol glyphs.
        let (mark, detail, color) = match &status {
            StepStatus::Pending => (false, String::new(), ui.visuals().weak_text_color()),
            StepStatus::Running => (false, "running…".to_owned(), ui.visuals().text_color()),
            StepStatus::Done { cached: true, .. } => {
                (true, "cached".to_owned(), ui.visuals().weak_text_color())
            }
            StepStatus::Done { seconds, .. } => (
                true,
                if deterministic {
                    "done".to_owned()
                } else {
                    format!("{seconds:.2} s")
                },
                egui::Color32::from_rgb(44, 160, 44),
            ),
            StepStatus::Cancelled => (true, "cancelled".to_owned(), ui.visuals().warn_fg_color),
            StepStatus::Failed(_) => (true, "failed".to_owned(), ui.visuals().error_fg_color),
        };
        ui.horizontal(|ui| {
            let (rect, _) = ui.allocate_exact_size(egui::vec2(10.0, 10.0), egui::Sense::hover());
            if mark {
                ui.painter().circle_filled(rect.center(), 4.5, color);
            } else {
                ui.painter()
                    .circle_stroke(rect.center(), 4.0, egui::Stroke::new(1.2, color));
            }
            let label = format!("{} {}", stage.index(), stage.label());
            let r = ui.selectable_label(shown == Some(stage), label);
            let r = match &status {
                StepStatus::Failed(e) => r.on_hover_text(e.as_str()),
                _ => r.on_hover_text("Show what this stage produced"),
            };
            if r.clicked() {
                push(app, PipelineCommand::ShowStage(stage));
            }
            if status == StepStatus::Running {
                ui.spinner();
            }
            ui.label(egui::RichText::new(detail).color(color).small());
        });
    }
    if shown == Some(Stage::Depth)
        && let Some(tex) = app.depth_texture(ui.ctx())
    {
        let w = ui.available_width().min(300.0);
        let size = tex.size_vec2();
        ui.image((tex.id(), egui::vec2(w, w * size.y / size.x.max(1.0))));
    }
}

#[allow(clippy::too_many_lines)] // one row per candidate and its controls
fn gallery(app: &mut InspectorApp, ui: &mut egui::Ui) {
    let Some(StageResult::Generate(g)) = app.pipe.result(Stage::Generate).cloned() else {
        return;
    };
    let score = match app.pipe.result(Stage::Score) {
        Some(StageResult::Score(s)) => Some(Arc::clone(s)),
        _ => None,
    };
    let chosen = app.pipe.chosen();
    ui.horizontal(|ui| {
        ui.strong("Candidates");
        ui.label("sort by");
        let mut by = app.pipe.sort;
        ui.selectable_value(&mut by, SortBy::Scale, "λ");
        ui.selectable_value(&mut by, SortBy::Score, "score");
        if by != app.pipe.sort {
            push(app, PipelineCommand::Sort(by));
        }
    });
    if app.pipe.thumb_textures.is_empty() && !app.pipe.thumb_images.is_empty() {
        let ctx = ui.ctx().clone();
        app.pipe.thumb_textures = app
            .pipe
            .thumb_images
            .iter()
            .enumerate()
            .map(|(i, img)| {
                let image = egui::ColorImage::from_rgba_unmultiplied(
                    [img.width as usize, img.height as usize],
                    &img.rgba,
                );
                ctx.load_texture(
                    format!("pipeline-thumb-{i}"),
                    image,
                    egui::TextureOptions::LINEAR,
                )
            })
            .collect();
    }
    let thumbs = app.pipe.thumb_textures.clone();
    let current = app.pipe.candidate;
    for i in app.pipe.gallery_order() {
        let Some(c) = g.candidates.get(i) else {
            continue;
        };
        ui.horizontal(|ui| {
            if let Some(t) = thumbs.get(i) {
                let r = ui
                    .add(egui::Image::new((t.id(), t.size_vec2())).sense(egui::Sense::click()))
                    .on_hover_text("Fused candidate (observed points orange)");
                if r.clicked() {
                    push(app, PipelineCommand::SelectCandidate(i));
                }
            }
            let star = if chosen == Some(i) { " (restored)" } else { "" };
            let r = ui
                .selectable_label(current == i, format!("#{i}  λ {:.2}{star}", c.scale))
                .on_hover_text(format!("{} ({} points)", c.source, c.cloud.len()));
            if r.clicked() {
                push(app, PipelineCommand::SelectCandidate(i));
            }
            if let Some(e) = score.as_ref().and_then(|s| s.evaluations.get(i)) {
                let logit: f32 = score
                    .as_ref()
                    .and_then(|s| s.kl_terms.get(i))
                    .map_or(0.0, |t| t.iter().sum());
                // The bar is s itself; the text adds the logit, which still ranks where s
                // saturates at 0 or 1 in f32.
                ui.add(
                    egui::ProgressBar::new(e.plausibility)
                        .desired_width(130.0)
                        .text(format!("{:.3}  logit {logit:.1}", e.plausibility)),
                )
                .on_hover_text(format!(
                    "plausibility s = sigmoid(Σ(½ - μ_j)) = {:.4}; logit Σ(½ - μ_j) = {logit:.2}",
                    e.plausibility
                ));
                if chosen != Some(i)
                    && ui
                        .small_button("restore")
                        .on_hover_text("Restore this candidate instead")
                        .clicked()
                {
                    push(app, PipelineCommand::Choose(Some(i)));
                }
            }
        });
    }
    ui.horizontal(|ui| {
        let mut on = app.pipe.second.is_some();
        if ui
            .checkbox(&mut on, "side by side")
            .on_hover_text("Show a second candidate next to the selected one")
            .changed()
        {
            let other = (0..g.candidates.len()).find(|&j| j != current);
            push(
                app,
                PipelineCommand::SideBySide(on.then_some(other).flatten()),
            );
        }
        if let Some(j) = app.pipe.second {
            egui::ComboBox::new("pipeline-second", "beside")
                .selected_text(format!("#{j}"))
                .show_ui(ui, |ui| {
                    for k in 0..g.candidates.len() {
                        if ui.selectable_label(k == j, format!("#{k}")).clicked() {
                            push(app, PipelineCommand::SideBySide(Some(k)));
                        }
                    }
                });
        }
        if app.pipe.choose.is_some()
            && ui
                .small_button("most plausible")
                .on_hover_text("Restore the most plausible candidate again")
                .clicked()
        {
            push(app, PipelineCommand::Choose(None));
        }
    });
}

fn plots(app: &InspectorApp, ui: &mut egui::Ui) {
    let k = app.pipe.candidate;
    if let Some(StageResult::Score(s)) = app.pipe.result(Stage::Score)
        && let Some(terms) = s.kl_terms.get(k)
    {
        ui.separator();
        ui.strong(format!("Eq. 7 terms ½ - μ_j of candidate #{k}"));
        let values: Vec<f64> = terms.iter().map(|&v| f64::from(v)).collect();
        bar_plot(ui, &values).on_hover_text(
            "For a diagonal Gaussian posterior the σ terms cancel and the plausibility is \
             sigmoid(Σ_j(½ - μ_j)): bars above the line raise it, below lower it",
        );
        let sum: f64 = values.iter().sum();
        ui.label(egui::RichText::new(format!("Σ = {sum:.2}")).small());
    }
    if let Some(StageResult::Align(a)) = app.pipe.result(Stage::Align)
        && let Some(c) = a.candidates.get(k)
    {
        ui.separator();
        ui.strong(format!("ICP convergence of candidate #{k}"));
        line_plot(
            ui,
            &c.refine.residuals,
            "point-to-point objective per iteration",
        );
        if let Some(r) = &c.refine.refinement {
            line_plot(
                ui,
                &r.residuals,
                "point-to-surface refinement (Cauchy loss)",
            );
        }
    }
}

/// Bars around a zero line, painted (`egui_plot` is not a dependency).
fn bar_plot(ui: &mut egui::Ui, values: &[f64]) -> egui::Response {
    let (rect, response) = ui.allocate_exact_size(
        egui::vec2(ui.available_width().min(300.0), 90.0),
        egui::Sense::hover(),
    );
    let painter = ui.painter_at(rect);
    painter.rect_filled(rect, 2.0, ui.visuals().extreme_bg_color);
    let m = values.iter().fold(1e-9f64, |m, v| m.max(v.abs()));
    let zero = rect.center().y;
    let bw = rect.width() / values.len().max(1) as f32;
    for (j, &v) in values.iter().enumerate() {
        let x0 = rect.min.x + j as f32 * bw;
        let hgt = (v / m) as f32 * 0.45 * rect.height();
        let r = egui::Rect::from_two_pos(
            egui::pos2(x0 + 0.1 * bw, zero),
            egui::pos2(x0 + 0.9 * bw, zero - hgt),
        );
        let color = if v >= 0.0 {
            egui::Color32::from_rgb(44, 160, 44)
        } else {
            egui::Color32::from_rgb(214, 39, 40)
        };
        painter.rect_filled(r, 0.0, color);
    }
    painter.line_segment(
        [egui::pos2(rect.min.x, zero), egui::pos2(rect.max.x, zero)],
        egui::Stroke::new(1.0, ui.visuals().weak_text_color()),
    );
    let font = egui::FontId::proportional(10.0);
    let text = ui.visuals().weak_text_color();
    painter.text(
        rect.left_top(),
        egui::Align2::LEFT_TOP,
        format!("{m:+.2}"),
        font.clone(),
        text,
    );
    painter.text(
        rect.left_bottom(),
        egui::Align2::LEFT_BOTTOM,
        format!("{:+.2}", -m),
        font,
        text,
    );
    response
}

/// A polyline over iterations, painted, with its first and last values.
fn line_plot(ui: &mut egui::Ui, values: &[f64], caption: &str) {
    if values.is_empty() {
        return;
    }
    let (rect, _) = ui.allocate_exact_size(
        egui::vec2(ui.available_width().min(300.0), 70.0),
        egui::Sense::hover(),
    );
    let painter = ui.painter_at(rect);
    painter.rect_filled(rect, 2.0, ui.visuals().extreme_bg_color);
    let (lo, hi) = values
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &v| {
            (a.min(v), b.max(v))
        });
    let span = (hi - lo).max(1e-12);
    let n = (values.len() - 1).max(1) as f32;
    let inner = rect.shrink(6.0);
    let pts: Vec<egui::Pos2> = values
        .iter()
        .enumerate()
        .map(|(i, &v)| {
            egui::pos2(
                inner.min.x + inner.width() * i as f32 / n,
                inner.max.y - inner.height() * ((v - lo) / span) as f32,
            )
        })
        .collect();
    let stroke = egui::Stroke::new(1.5, egui::Color32::from_rgb(31, 119, 180));
    painter.add(egui::Shape::line(pts.clone(), stroke));
    for p in pts {
        painter.circle_filled(p, 2.0, stroke.color);
    }
    ui.label(
        egui::RichText::new(format!(
            "{caption}: {} values, {:.3e} to {:.3e}",
            values.len(),
            values[0],
            values[values.len() - 1]
        ))
        .small(),
    );
}

/// Uploads the viewpoint camera's lines when they changed (the GPU side of
/// [`CameraOverlay`]).
pub(super) fn sync_camera(
    overlay: &mut CameraOverlay,
    renderer: &mut crate::render::Renderer,
    device: &wgpu::Device,
) {
    if overlay.dirty {
        overlay.dirty = false;
        if let Some(id) = overlay.item.take() {
            renderer.remove(id);
        }
        if let Some(lines) = &overlay.lines {
            overlay.item = Some(renderer.add(device, &crate::render::Item::Lines(lines.clone())));
        }
    }
    if let Some(id) = overlay.item {
        renderer.set_visible(id, overlay.visible);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn frustum_starts_at_the_eye() {
        let cam = Camera::looking_at(
            crate::geom::camera::Intrinsics::default(),
            [0.0, 0.0, 1.0],
            [0.0, 0.0, 0.0],
        );
        let l = frustum_lines(&cam, [0.0, 0.0, 0.0]);
        assert_eq!(l.segments.len(), l.colors.len());
        assert_eq!(l.segments[0][0], [0.0, 0.0, 1.0]);
        // The image rectangle lies a quarter of the way to the target.
        assert!(
            (l.segments[0][1][2] - 0.75).abs() < 1e-4,
            "{:?}",
            l.segments[0]
        );
    }
}
