//! The completion pipeline inside the app (the Pipeline tab, View ▸ Pipeline panel or
//! Ctrl+P): parameters, a Run button that runs [`crate::pipeline::Worker`] off the UI
//! thread, a stepper with each stage's status, every stage's result as layers in the 3D
//! views, the candidate gallery, and plots of the selected candidate's Eq. 7 terms and ICP
//! convergence.
//!
//! [`PipelinePanel`] owns all of it: its `ui` draws and returns [`Command`]s, its `apply`
//! carries out a [`PipelineCommand`] with the app's shared parts lent as a
//! [`Host`](super::host::Host).
//!
//! - `run`: run control (the worker, the model, events, sessions).
//! - `layers`: stage results as layers and the viewpoint frustum.
//! - `widgets`: the parameter editors and the stepper.
//! - `gallery`: candidate thumbnails and the gallery.
//! - `plots`: the Eq. 7 terms and ICP convergence (`egui_plot`).
//!
//! The [`Pipeline`] (with its cache) stays in the panel between runs and goes to the worker
//! for each run, so a parameter change re-runs only the stages whose cache key changed
//! (the stepper says which came from the cache). The DAE is loaded once, lazily, on a job.

mod gallery;
mod layers;
mod plots;
mod run;
mod widgets;

use std::path::PathBuf;
use std::sync::Arc;

use serde::{Deserialize, Serialize};

pub use gallery::render_thumbnails;
pub use layers::frustum_lines;

use super::command::Command;
use super::scene::Overlay;
use crate::pipeline::{Pipeline, PipelineParams, ShapeModel, Stage, StageResult, Worker};
use crate::record::StageLogger;
use crate::shapes::{Category, CategoryPrompt};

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
    /// The second candidate, drawn in the second 3D view.
    pub const SECOND: &str = "pipeline: candidate (side by side)";
    /// The restored shape.
    pub const RESTORED: &str = "pipeline: restored";
}

/// What the Pipeline panel edits (persisted with the app's state): the prompt and the
/// pipeline's own parameters, whose defaults are [`PipelineParams::default`]'s.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct PipelineSettings {
    /// Category C.
    pub category: CategoryPrompt,
    /// Task text G.
    pub task: String,
    /// Every parameter of the pipeline (stage 9's are the Grasp panel's).
    pub params: PipelineParams,
    /// Re-run when a parameter changes (after a first run).
    pub auto_rerun: bool,
}

impl Default for PipelineSettings {
    fn default() -> Self {
        Self {
            category: Category::Mug.into(),
            task: String::new(),
            params: PipelineParams::default(),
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
    SetCategory(CategoryPrompt),
    /// Task text G.
    SetTask(String),
    /// Every pipeline parameter at once (the panel's editors change a copy); what changed
    /// decides which stages re-run. The user's choice of candidate is [`Self::Choose`]'s.
    EditParams(Box<PipelineParams>),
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
    /// Show a second candidate in the second 3D view (`None`: off).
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

/// What the panel shows of stage 9 when it finishes or fails (the Grasp panel's run).
pub type GraspStageDone = Result<(Arc<crate::pipeline::GraspOutput>, f64), String>;

/// The Pipeline panel: its run, its results and what it draws.
#[derive(Default)]
#[allow(clippy::struct_excessive_bools)] // independent flags of the run loop
pub struct PipelinePanel {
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
    /// The viewpoint camera's frustum in the main view.
    pub(super) overlay: Overlay,
    logger: StageLogger,
    /// The depth image as a texture, rebuilt when the depth stage re-runs.
    depth_texture: Option<egui::TextureHandle>,
    depth_dirty: bool,
    thumbs: gallery::Thumbnails,
    /// Stage 9's outcomes for the Grasp panel, taken by the app after each poll.
    grasp_done: Vec<GraspStageDone>,
}

impl std::fmt::Debug for PipelinePanel {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("PipelinePanel")
            .field("steps", &self.steps)
            .field("running", &self.worker.is_some())
            .finish_non_exhaustive()
    }
}

impl PipelinePanel {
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

    /// The candidate shown in the second view, when on.
    #[must_use]
    pub fn second(&self) -> Option<usize> {
        self.second
    }

    /// The candidate the user chose to restore (`None`: the most plausible).
    #[must_use]
    pub fn choice(&self) -> Option<usize> {
        self.choose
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

    /// Stage 9's outcomes since the last call (for the Grasp panel).
    pub(super) fn take_grasp_outcomes(&mut self) -> Vec<GraspStageDone> {
        std::mem::take(&mut self.grasp_done)
    }
}

/// What the panel's drawing reads of the app beside its own state.
#[derive(Debug, Clone, Copy)]
pub struct PanelContext<'a> {
    /// The persisted parameters.
    pub settings: &'a PipelineSettings,
    /// Whether the active layer is a cloud (Run needs one).
    pub has_cloud: bool,
    /// Hide timings (snapshot tests).
    pub deterministic: bool,
}

impl PipelinePanel {
    /// Draws the panel into `ui` (a tab); returns what the user asked for.
    pub fn ui(&mut self, ui: &mut egui::Ui, cx: &PanelContext<'_>) -> Vec<Command> {
        let mut out = Vec::new();
        egui::ScrollArea::vertical()
            .id_salt("pipeline-scroll")
            .show(ui, |ui| {
                widgets::parameters(self, ui, cx, &mut out);
                ui.separator();
                widgets::stepper(self, ui, cx, &mut out);
                ui.separator();
                gallery::gallery(self, ui, &mut out);
                plots::plots(self, ui);
            });
        out
    }
}

fn push(out: &mut Vec<Command>, c: PipelineCommand) {
    out.push(Command::Pipeline(c));
}
