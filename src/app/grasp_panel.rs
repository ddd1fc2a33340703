//! The grasp stage inside the app (the Grasp panel, View ▸ Grasp panel or Ctrl+G):
//! `FlowGrasp`'s K grasps on the restored shape (or the active cloud), each with its metrics
//! in a sortable list; the selected hand drawn on the shape with its contact points (green)
//! and penetrating points (red); an ODE-step slider that scrubs the selected grasp along its
//! flow from noise to the final pose. With "synthesiser" on, the optimisation baseline's
//! grasps are listed beside `FlowGrasp`'s.
//!
//! The shape is the Pipeline panel's restored shape with its task mask when a run got that
//! far, else the active cloud with its painted selection as the task region (the whole
//! cloud when nothing is painted). Sampling and metrics run on a job through the grasp
//! stage's one entry point ([`crate::pipeline::grasp::grasp`] with a
//! [`GraspTarget`], as `tosc run --grasps` and `tosc grasp`); the hand and the model load
//! once.

use std::path::PathBuf;
use std::sync::Arc;

use serde::{Deserialize, Serialize};

use super::command::Command;
use super::inspector::{InspectorApp, Level};
use super::jobs::Outcome;
use super::layer::ColorMode;
use crate::cloud::io::Geometry;
use crate::cloud::{Attribute, PointCloud};
use crate::flowgrasp::{Flow, SampleParams, Solver};
use crate::generate::prior::FittedPrior;
use crate::grasp::Summary;
use crate::pipeline::grasp::{
    EvaluatedGrasp, FlowGraspModel, GraspModel as _, GraspModelSpec, GraspOrigin, GraspOutput,
    GraspParams, GraspTarget, UpSource, grasp, task_mask,
};
use crate::pipeline::{Stage, StageResult};

/// Layer names of the panel's results (fixed, so Rerun entities stay put).
pub mod names {
    /// The selected grasp's hand (at the selected ODE step).
    pub const HAND: &str = "grasp: hand";
    /// Hand points within the contact threshold of the surface.
    pub const CONTACTS: &str = "grasp: contact points";
    /// Hand points inside the object.
    pub const PENETRATING: &str = "grasp: penetrating points";
}

/// Colour of the contact points.
const CONTACT_COLOR: [u8; 3] = [60, 200, 90];
/// Colour of the penetrating points.
const PENETRATING_COLOR: [u8; 3] = [230, 50, 40];
/// Colour of the hand mesh.
const HAND_COLOR: [u8; 3] = [225, 190, 160];

/// The grasp panel's parameters (persisted with the app's state).
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(default)]
pub struct GraspSettings {
    /// K, steps, solver, seed.
    pub sample: SampleParams,
    /// A FlowGrasp model (encoder file or the folder of both); `None`: the shipped one.
    pub model: Option<PathBuf>,
    /// Also run the optimisation baseline (slower: seconds per grasp).
    pub synthesiser: bool,
    /// The shape's up axis for the model.
    pub up: UpAxis,
}

/// The up axis of the shape the panel grasps (the shipped model knows objects standing
/// along +y; [`UpFrame`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum UpAxis {
    /// The fitted prior's up axis when the shape is the pipeline's, else +y.
    #[default]
    Auto,
    /// +x.
    PosX,
    /// +y (the model's own frame).
    PosY,
    /// +z (most scanners' and ROS's convention).
    PosZ,
    /// −x.
    NegX,
    /// −y.
    NegY,
    /// −z.
    NegZ,
}

impl UpAxis {
    /// Every choice, in menu order.
    pub const ALL: [Self; 7] = [
        Self::Auto,
        Self::PosY,
        Self::PosZ,
        Self::PosX,
        Self::NegY,
        Self::NegZ,
        Self::NegX,
    ];

    /// Its label.
    #[must_use]
    pub fn name(self) -> &'static str {
        match self {
            Self::Auto => "auto",
            Self::PosX => "+x",
            Self::PosY => "+y",
            Self::PosZ => "+z",
            Self::NegX => "-x",
            Self::NegY => "-y",
            Self::NegZ => "-z",
        }
    }

    /// The direction, `None` for [`UpAxis::Auto`].
    #[must_use]
    pub fn direction(self) -> Option<[f32; 3]> {
        Some(match self {
            Self::Auto => return None,
            Self::PosX => [1.0, 0.0, 0.0],
            Self::PosY => [0.0, 1.0, 0.0],
            Self::PosZ => [0.0, 0.0, 1.0],
            Self::NegX => [-1.0, 0.0, 0.0],
            Self::NegY => [0.0, -1.0, 0.0],
            Self::NegZ => [0.0, 0.0, -1.0],
        })
    }
}

/// How the grasp list is ordered.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum GraspSort {
    /// Origin, then sampling order.
    #[default]
    Index,
    /// Shallowest penetration first.
    Depth,
    /// Smallest penetration volume first.
    Volume,
    /// Most hand points in contact first.
    Contact,
}

/// What the Grasp panel asks for.
#[derive(Debug, Clone, PartialEq)]
pub enum GraspCommand {
    /// Show or hide the panel.
    Show(bool),
    /// K, steps, solver and seed at once.
    SetSample(SampleParams),
    /// The model (`None`: the shipped one).
    SetModel(Option<PathBuf>),
    /// Run the synthesiser too.
    SetSynthesiser(bool),
    /// The shape's up axis.
    SetUp(UpAxis),
    /// Sample and evaluate on the current shape.
    Run,
    /// Show grasp `i` of the list (in run order: FlowGrasp's, then the synthesiser's).
    Select(usize),
    /// Show the selected grasp at ODE step `s` (`None`: the final pose).
    SetStep(Option<usize>),
    /// Order the list.
    Sort(GraspSort),
}

/// What a run produced.
#[derive(Debug)]
pub struct GraspPanelResult {
    /// The shape grasped, with its `task` mask.
    pub shape: PointCloud,
    /// Where the shape came from (for the panel's label).
    pub source: String,
    /// `FlowGrasp`'s flow (every ODE state).
    pub flow: Flow,
    /// Every grasp with its metrics: `FlowGrasp`'s in sampling order, then the
    /// synthesiser's.
    pub grasps: Vec<EvaluatedGrasp>,
    /// `FlowGrasp`'s summary.
    pub summary: Summary,
    /// The up axis the grasps were sampled in (object frame) and where it came from.
    pub up: ([f32; 3], &'static str),
    /// Wall time of the run, seconds.
    pub seconds: f64,
}

/// The loaded hand and model, handed back by the job so the next run reuses them.
#[derive(Clone)]
pub struct GraspTools {
    model: Arc<FlowGraspModel>,
    model_path: Option<PathBuf>,
}

impl std::fmt::Debug for GraspTools {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("GraspTools")
            .field("model", &self.model.info().encoder)
            .field("hand", &self.model.hand().name())
            .finish_non_exhaustive()
    }
}

/// A finished grasp job.
pub type GraspOutcome = Result<(GraspTools, Arc<GraspPanelResult>), String>;

/// The panel's runtime state beside the app's.
#[derive(Debug, Default)]
pub struct GraspRun {
    tools: Option<GraspTools>,
    running: bool,
    result: Option<Arc<GraspPanelResult>>,
    error: Option<String>,
    selected: usize,
    step: Option<usize>,
    sort: GraspSort,
    hand_layer: Option<u64>,
    contacts_layer: Option<u64>,
    penetrating_layer: Option<u64>,
    /// A run waits for stage 9 of the app's pipeline (the restored shape's grasps).
    via_pipeline: bool,
}

impl GraspRun {
    /// The last run's result.
    #[must_use]
    pub fn result(&self) -> Option<&GraspPanelResult> {
        self.result.as_deref()
    }

    /// Whether a run is in progress.
    #[must_use]
    pub fn running(&self) -> bool {
        self.running
    }

    /// The last run's error.
    #[must_use]
    pub fn error(&self) -> Option<&str> {
        self.error.as_deref()
    }

    /// The selected grasp (index into [`GraspPanelResult::grasps`]) and ODE step.
    #[must_use]
    pub fn selection(&self) -> (usize, Option<usize>) {
        (self.selected, self.step)
    }

    /// The list's order: indices into [`GraspPanelResult::grasps`].
    #[must_use]
    pub fn order(&self) -> Vec<usize> {
        let Some(r) = &self.result else {
            return Vec::new();
        };
        let mut idx: Vec<usize> = (0..r.grasps.len()).collect();
        let m = |i: usize| &r.grasps[i].metrics;
        match self.sort {
            GraspSort::Index => {}
            GraspSort::Depth => idx.sort_by(|&a, &b| {
                m(a).penetration_depth_cm
                    .total_cmp(&m(b).penetration_depth_cm)
            }),
            GraspSort::Volume => idx.sort_by(|&a, &b| {
                m(a).penetration_volume_cm3
                    .total_cmp(&m(b).penetration_volume_cm3)
            }),
            GraspSort::Contact => {
                idx.sort_by_key(|&i| std::cmp::Reverse(m(i).contact_points));
            }
        }
        idx
    }
}

/// The fitted prior's up axis when the shape is the pipeline's restored one ([`shape_of`]'s
/// first choice).
fn prior_up_of(app: &InspectorApp) -> Option<[f32; 3]> {
    app.pipeline_run().result(Stage::Restore)?;
    match app.pipeline_run().result(Stage::Generate) {
        Some(StageResult::Generate(g)) => g.prior.as_ref().map(FittedPrior::up),
        _ => None,
    }
}

/// The shape the panel grasps: the pipeline's restored shape, else the active cloud.
fn shape_of(app: &InspectorApp) -> Result<(PointCloud, Vec<bool>, String), String> {
    if let Some(StageResult::Restore(r)) = app.pipeline_run().result(Stage::Restore) {
        let mask = task_mask(&r.restored);
        return Ok((r.restored.clone(), mask, "the restored shape".to_owned()));
    }
    let layer = app
        .active_layer()
        .ok_or("open a cloud first, or run the pipeline")?;
    let Geometry::Cloud(cloud) = &layer.geometry else {
        return Err(format!(
            "{} is a mesh; sample it into a cloud to grasp it",
            layer.name
        ));
    };
    let n = cloud.len();
    let painted: Vec<bool> = layer
        .selection
        .as_ref()
        .map(|s| s.mask().to_vec())
        .filter(|m| m.len() == n && m.iter().any(|&b| b))
        .unwrap_or_default();
    let mask = if painted.is_empty() {
        match cloud.attributes.get(crate::cloud::TASK) {
            Some(Attribute::Mask(m)) if m.len() == n && m.iter().any(|&b| b) => m.clone(),
            _ => vec![true; n],
        }
    } else {
        painted
    };
    Ok((cloud.clone(), mask, layer.name.clone()))
}

/// Loads what a run needs, reusing the last run's hand and model.
fn tools(cached: Option<&GraspTools>, model: Option<&PathBuf>) -> Result<GraspTools, String> {
    if let Some(t) = cached
        && t.model_path.as_ref() == model
    {
        return Ok(t.clone());
    }
    let spec = GraspModelSpec {
        model: model.cloned(),
        backend: crate::models::runtime::active_backend().unwrap_or_default(),
        ..GraspModelSpec::default()
    };
    let m = match cached {
        Some(t) => FlowGraspModel::with_hand(&spec, t.model.hand(), t.model.shadow_hand().cloned()),
        None => FlowGraspModel::load(&spec),
    }
    .map_err(|e| e.to_string())?;
    Ok(GraspTools {
        model: Arc::new(m),
        model_path: model.cloned(),
    })
}

/// The job: stage 9's grasps (and the synthesiser's when asked) on the shape.
fn run_job(
    tools: &GraspTools,
    shape: &PointCloud,
    mask: &[bool],
    source: String,
    task: &str,
    prior_up: Option<[f32; 3]>,
    settings: &GraspSettings,
) -> Result<GraspPanelResult, String> {
    let start = std::time::Instant::now();
    let params = grasp_params(settings);
    let target = GraspTarget {
        shape,
        mask,
        task,
        prior_up,
        object: None,
    };
    let out = grasp(Some(tools.model.as_ref()), &target, &params).map_err(|e| e.to_string())?;
    Ok(panel_result(&out, source, start.elapsed().as_secs_f64()))
}

/// Stage 9's parameters from the panel's settings.
fn grasp_params(settings: &GraspSettings) -> GraspParams {
    let mut params = GraspParams {
        up: settings.up.direction(),
        synthesiser: settings.synthesiser,
        ..GraspParams::default()
    };
    params.set_sample(&settings.sample);
    params
}

/// What the panel shows of a grasp run.
fn panel_result(out: &GraspOutput, source: String, seconds: f64) -> GraspPanelResult {
    let up_source = match out.up_source {
        UpSource::Given => "chosen",
        UpSource::Prior => "prior",
        UpSource::Default => "default",
    };
    GraspPanelResult {
        shape: (*out.shape).clone(),
        source,
        up: (out.up, up_source),
        flow: out.flow.clone(),
        grasps: out.grasps.clone(),
        summary: out.summary.clone(),
        seconds,
    }
}

impl InspectorApp {
    /// The Grasp panel's state.
    #[must_use]
    pub fn grasp_run(&self) -> &GraspRun {
        &self.grasps
    }

    /// Applies a Grasp panel command.
    pub(super) fn apply_grasp(&mut self, c: GraspCommand) {
        match c {
            GraspCommand::Show(on) => self.state.show_grasps = on,
            GraspCommand::SetSample(p) => {
                self.state.grasp.sample = SampleParams {
                    k: p.k.clamp(1, 256),
                    steps: p.steps.clamp(1, 200),
                    ..p
                };
            }
            GraspCommand::SetModel(m) => self.state.grasp.model = m,
            GraspCommand::SetSynthesiser(on) => self.state.grasp.synthesiser = on,
            GraspCommand::SetUp(up) => self.state.grasp.up = up,
            GraspCommand::Run => self.start_grasps(),
            GraspCommand::Select(i) => {
                if self
                    .grasps
                    .result
                    .as_ref()
                    .is_some_and(|r| i < r.grasps.len())
                {
                    self.grasps.selected = i;
                    self.refresh_grasp_layers();
                }
            }
            GraspCommand::SetStep(s) => {
                let steps = self.grasps.result.as_ref().map_or(0, |r| r.flow.steps());
                self.grasps.step = s.filter(|&s| s < steps);
                self.refresh_grasp_layers();
            }
            GraspCommand::Sort(by) => self.grasps.sort = by,
        }
    }

    fn start_grasps(&mut self) {
        if self.grasps.running {
            self.note(Level::Warn, "grasps: a run is in progress".to_owned());
            return;
        }
        let (shape, mask, source) = match shape_of(self) {
            Ok(s) => s,
            Err(e) => {
                self.note(Level::Warn, format!("grasps: {e}"));
                return;
            }
        };
        let settings = self.state.grasp.clone();
        let cached = self.grasps.tools.clone();
        if self.pipeline_run().result(Stage::Restore).is_some() {
            // The restored shape: stage 9 of the app's pipeline, cached with the stages
            // before it (a change of K re-runs stage 9 alone), once the model is loaded.
            self.grasps.running = true;
            self.grasps.error = None;
            self.grasps.via_pipeline = true;
            match cached {
                Some(t) if t.model_path == settings.model => self.grasp_tools_ready(Ok(t)),
                _ => self.jobs.spawn("loading FlowGrasp".to_owned(), move || {
                    Outcome::GraspTools(tools(cached.as_ref(), settings.model.as_ref()))
                }),
            }
            return;
        }
        let prior_up = prior_up_of(self);
        let task = self.state.pipeline.task.clone();
        self.grasps.running = true;
        self.grasps.error = None;
        self.jobs.spawn("sampling grasps".to_owned(), move || {
            let out = tools(cached.as_ref(), settings.model.as_ref()).and_then(|t| {
                let r = run_job(&t, &shape, &mask, source, &task, prior_up, &settings)?;
                Ok((t, Arc::new(r)))
            });
            Outcome::Grasps(out)
        });
    }

    /// The grasp model for a stage-9 run is loaded: the pipeline runs on to stage 9.
    pub(super) fn grasp_tools_ready(&mut self, tools: Result<GraspTools, String>) {
        let params = grasp_params(&self.state.grasp);
        let started = tools.and_then(|t| {
            self.grasps.tools = Some(t.clone());
            self.start_grasp_stage(t.model, params)
        });
        if let Err(e) = started {
            self.grasps.via_pipeline = false;
            self.grasps_done(Err(e));
        }
    }

    /// Stage 9 of the app's pipeline finished, failed, or its run stopped before it.
    pub(super) fn grasp_stage_done(&mut self, out: Result<(&GraspOutput, f64), String>) {
        if !self.grasps.via_pipeline {
            return;
        }
        self.grasps.via_pipeline = false;
        let done = match (out, self.grasps.tools.clone()) {
            (Ok((o, seconds)), Some(t)) => Ok((
                t,
                Arc::new(panel_result(o, "the restored shape".to_owned(), seconds)),
            )),
            (Ok(_), None) => Err("the grasp model is gone".to_owned()),
            (Err(e), _) => Err(e),
        };
        self.grasps_done(done);
    }

    /// A grasp job finished.
    pub(super) fn grasps_done(&mut self, out: GraspOutcome) {
        self.grasps.running = false;
        match out {
            Ok((tools, result)) => {
                let s = &result.summary;
                self.note(
                    Level::Info,
                    format!(
                        "grasps: {} on {} in {:.2} s: penetration {:.2} cm, contact {:.0} %",
                        s.grasps,
                        result.source,
                        result.seconds,
                        s.mean_penetration_depth_cm,
                        s.contact_ratio_percent
                    ),
                );
                self.grasps.tools = Some(tools);
                self.grasps.result = Some(result);
                self.grasps.selected = 0;
                self.grasps.step = None;
                self.refresh_grasp_layers();
            }
            Err(e) => {
                self.note(Level::Error, format!("grasps: {e}"));
                self.grasps.error = Some(e);
            }
        }
    }

    /// Puts the selected grasp's hand (at the selected step) and its contact and
    /// penetrating points into layers.
    fn refresh_grasp_layers(&mut self) {
        let (Some(r), Some(t)) = (self.grasps.result.clone(), self.grasps.tools.clone()) else {
            return;
        };
        let Some(g) = r.grasps.get(self.grasps.selected) else {
            return;
        };
        let vector = match (self.grasps.step, g.origin) {
            (Some(s), GraspOrigin::FlowGrasp) => r
                .flow
                .physical_at(s)
                .and_then(|all| all.get(g.index).cloned())
                .unwrap_or_else(|| g.vector.clone()),
            _ => g.vector.clone(),
        };
        match t.model.hand().posed_mesh(&vector) {
            Ok(mesh) => {
                self.grasps.hand_layer = Some(self.put_mesh_layer(
                    self.grasps.hand_layer,
                    names::HAND,
                    mesh,
                    ColorMode::Solid(HAND_COLOR),
                ));
            }
            Err(e) => self.note(Level::Error, format!("grasps: posing the hand: {e}")),
        }
        // Contacts belong to the final pose only.
        let final_pose = self.grasps.step.is_none() || g.origin != GraspOrigin::FlowGrasp;
        let (contacts, penetrating) = if final_pose {
            (g.contact_points.clone(), g.penetrating_points.clone())
        } else {
            (Vec::new(), Vec::new())
        };
        self.grasps.contacts_layer = Some(self.put_layer(
            self.grasps.contacts_layer,
            names::CONTACTS,
            PointCloud::from_positions(contacts),
            ColorMode::Solid(CONTACT_COLOR),
            final_pose,
        ));
        self.grasps.penetrating_layer = Some(self.put_layer(
            self.grasps.penetrating_layer,
            names::PENETRATING,
            PointCloud::from_positions(penetrating),
            ColorMode::Solid(PENETRATING_COLOR),
            final_pose,
        ));
    }
}

fn push(app: &mut InspectorApp, c: GraspCommand) {
    app.queue(Command::Grasp(c));
}

/// Draws the Grasp panel.
pub fn panel(app: &mut InspectorApp, ui: &mut egui::Ui) {
    egui::Panel::left("grasps")
        .resizable(true)
        .default_size(300.0)
        .show(ui, |ui| {
            egui::ScrollArea::vertical().show(ui, |ui| {
                ui.heading("Grasps");
                parameters(app, ui);
                ui.separator();
                list(app, ui);
                scrubber(app, ui);
            });
        });
}

fn parameters(app: &mut InspectorApp, ui: &mut egui::Ui) {
    let s = app.state.grasp.clone();
    let mut p = s.sample;
    egui::Grid::new("grasp-params")
        .num_columns(2)
        .show(ui, |ui| {
            ui.label("grasps K");
            ui.add(egui::DragValue::new(&mut p.k).range(1..=256));
            ui.end_row();
            ui.label("ODE steps");
            ui.add(egui::DragValue::new(&mut p.steps).range(1..=200));
            ui.end_row();
            ui.label("solver");
            egui::ComboBox::from_id_salt("grasp-solver")
                .selected_text(p.solver.name())
                .show_ui(ui, |ui| {
                    for v in [Solver::Euler, Solver::Midpoint, Solver::Rk4] {
                        ui.selectable_value(&mut p.solver, v, v.name());
                    }
                });
            ui.end_row();
            ui.label("seed");
            ui.add(egui::DragValue::new(&mut p.seed));
            ui.end_row();
            ui.label("up axis").on_hover_text(
                "The shape's up direction. The shipped model was trained on objects standing \
                 along +y: the shape is turned upright to sample and the grasps turned back. \
                 auto: the fitted prior's up axis on the restored shape, else +y.",
            );
            let mut up = s.up;
            egui::ComboBox::from_id_salt("grasp-up")
                .selected_text(up.name())
                .show_ui(ui, |ui| {
                    for v in UpAxis::ALL {
                        ui.selectable_value(&mut up, v, v.name());
                    }
                });
            if up != s.up {
                push(app, GraspCommand::SetUp(up));
            }
            ui.end_row();
            ui.label("model");
            let label = s
                .model
                .as_ref()
                .map_or_else(|| "shipped".to_owned(), |m| m.display().to_string());
            ui.horizontal(|ui| {
                ui.label(label).on_hover_text(
                    "The FlowGrasp model: its encoder file (the velocity file beside it)",
                );
                if ui
                    .small_button("…")
                    .on_hover_text("Choose a model")
                    .clicked()
                {
                    app.queue(Command::Dialog(super::jobs::DialogPurpose::GraspModel));
                }
                if s.model.is_some() && ui.small_button("shipped").clicked() {
                    push(app, GraspCommand::SetModel(None));
                }
            });
            ui.end_row();
        });
    if p != s.sample {
        push(app, GraspCommand::SetSample(p));
    }
    let mut synth = s.synthesiser;
    if ui
        .checkbox(&mut synth, "synthesiser grasps beside")
        .on_hover_text("Also run the optimisation baseline (DexGraspNet-style energy; slower)")
        .changed()
    {
        push(app, GraspCommand::SetSynthesiser(synth));
    }
    ui.horizontal(|ui| {
        let run = ui.add_enabled(!app.grasps.running, egui::Button::new("Sample grasps"));
        if run.on_hover_text("On the restored shape, else the active cloud (its painted selection is the task region)").clicked() {
            push(app, GraspCommand::Run);
        }
        if app.grasps.running {
            ui.spinner();
        }
    });
    if let Some(e) = &app.grasps.error {
        ui.colored_label(egui::Color32::from_rgb(230, 80, 60), e);
    }
}

fn list(app: &mut InspectorApp, ui: &mut egui::Ui) {
    let Some(r) = app.grasps.result.clone() else {
        ui.label("No grasps yet.");
        return;
    };
    let s = &r.summary;
    ui.label(format!(
        "{} grasps on {} (up ({:.2}, {:.2}, {:.2}), {}): mean penetration {:.2} cm, {:.2} cm³, contact {:.0} %",
        s.grasps,
        r.source,
        r.up.0[0],
        r.up.0[1],
        r.up.0[2],
        r.up.1,
        s.mean_penetration_depth_cm,
        s.mean_penetration_volume_cm3,
        s.contact_ratio_percent
    ));
    let order = app.grasps.order();
    egui::Grid::new("grasp-list")
        .num_columns(5)
        .striped(true)
        .show(ui, |ui| {
            let head = |ui: &mut egui::Ui, app: &mut InspectorApp, text: &str, by: GraspSort| {
                let on = app.grasps.sort == by;
                if ui.selectable_label(on, text).clicked() {
                    push(app, GraspCommand::Sort(by));
                }
            };
            head(ui, app, "#", GraspSort::Index);
            ui.label("by");
            head(ui, app, "depth cm", GraspSort::Depth);
            head(ui, app, "vol cm³", GraspSort::Volume);
            head(ui, app, "contacts", GraspSort::Contact);
            ui.end_row();
            for i in order {
                let g = &r.grasps[i];
                let origin = match g.origin {
                    GraspOrigin::FlowGrasp => "flow",
                    GraspOrigin::Synthesiser => "synth",
                };
                if ui
                    .selectable_label(app.grasps.selected == i, format!("{}", g.index))
                    .clicked()
                {
                    push(app, GraspCommand::Select(i));
                }
                ui.label(origin);
                ui.label(format!("{:.2}", g.metrics.penetration_depth_cm));
                ui.label(format!("{:.2}", g.metrics.penetration_volume_cm3));
                ui.label(format!("{}", g.metrics.contact_points));
                ui.end_row();
            }
        });
}

fn scrubber(app: &mut InspectorApp, ui: &mut egui::Ui) {
    let Some(r) = app.grasps.result.clone() else {
        return;
    };
    let Some(g) = r.grasps.get(app.grasps.selected) else {
        return;
    };
    if g.origin != GraspOrigin::FlowGrasp {
        return;
    }
    ui.separator();
    let steps = r.flow.steps();
    let mut s = app.grasps.step.unwrap_or(steps);
    let changed = ui
        .add(egui::Slider::new(&mut s, 0..=steps).text("ODE step"))
        .on_hover_text("Scrub the selected grasp along its flow: 0 is the noise x₀, the last step the final grasp")
        .changed();
    if changed {
        push(app, GraspCommand::SetStep((s < steps).then_some(s)));
    }
}
