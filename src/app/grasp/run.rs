//! The panel's logic: commands, the job or the pipeline's stage 9, the result as layers.

use std::sync::Arc;

use super::{
    CONTACT_COLOR, GraspCommand, GraspOutcome, GraspPanel, GraspPanelResult, GraspTools,
    HAND_COLOR, PENETRATING_COLOR, names,
};
use crate::app::host::Host;
use crate::app::jobs::Outcome;
use crate::app::layer::ColorMode;
use crate::app::log::Level;
use crate::app::pipeline::{GraspStageDone, PipelinePanel};
use crate::app::scene::Scene;
use crate::app::state::AppState;
use crate::cloud::io::Geometry;
use crate::cloud::{Attribute, PointCloud};
use crate::generate::prior::FittedPrior;
use crate::pipeline::grasp::{
    FlowGraspModel, GraspModel as _, GraspModelSpec, GraspOrigin, GraspOutput, GraspParams,
    GraspTarget, UpSource, grasp, task_mask,
};
use crate::pipeline::{Stage, StageResult};

/// The fitted prior's up axis when the shape is the pipeline's restored one ([`shape_of`]'s
/// first choice).
fn prior_up_of(pipeline: &PipelinePanel) -> Option<[f32; 3]> {
    pipeline.result(Stage::Restore)?;
    match pipeline.result(Stage::Generate) {
        Some(StageResult::Generate(g)) => g.prior.as_ref().map(FittedPrior::up),
        _ => None,
    }
}

/// The shape the panel grasps: the pipeline's restored shape, else the active cloud.
fn shape_of(
    pipeline: &PipelinePanel,
    scene: &Scene,
) -> Result<(PointCloud, Vec<bool>, String), String> {
    if let Some(StageResult::Restore(r)) = pipeline.result(Stage::Restore) {
        let mask = task_mask(&r.restored);
        return Ok((r.restored.clone(), mask, "the restored shape".to_owned()));
    }
    let layer = scene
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
fn tools(
    cached: Option<&GraspTools>,
    model: Option<&std::path::PathBuf>,
) -> Result<GraspTools, String> {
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
        dae: cached.and_then(|t| t.dae.clone()),
    })
}

/// What the panel shows of a grasp run.
fn panel_result(out: &GraspOutput, source: String, seconds: f64) -> GraspPanelResult {
    let up_source = match out.up_source {
        UpSource::Given => "chosen",
        UpSource::Prior => "prior",
        UpSource::Gravity => "gravity",
        UpSource::Table => "table",
        UpSource::Shape => "resting face",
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

/// Stage 9's parameters within their ranges.
fn checked(mut p: GraspParams) -> GraspParams {
    p.k = p.k.clamp(1, 256);
    p.steps = p.steps.clamp(1, 200);
    p
}

impl GraspPanel {
    /// Carries out one command.
    pub(in crate::app) fn apply(
        &mut self,
        c: GraspCommand,
        state: &mut AppState,
        pipeline: &mut PipelinePanel,
        host: &mut Host<'_>,
    ) {
        match c {
            GraspCommand::Show(on) => state.show_grasps = on,
            GraspCommand::EditParams(p) => state.pipeline.params.grasp = checked(*p),
            GraspCommand::SetModel(m) => state.grasp.model = m,
            GraspCommand::Run => self.start(state, pipeline, host),
            GraspCommand::Select(i) => {
                if self.result.as_ref().is_some_and(|r| i < r.grasps.len()) {
                    self.selected = i;
                    self.refresh_layers(host);
                }
            }
            GraspCommand::SetStep(s) => {
                let frames = self.result.as_ref().map_or(0, |r| r.flow.frames());
                self.step = s.filter(|&s| s < frames);
                self.refresh_layers(host);
            }
            GraspCommand::Sort(by) => self.sort = by,
        }
    }

    fn start(&mut self, state: &AppState, pipeline: &mut PipelinePanel, host: &mut Host<'_>) {
        if self.running {
            host.note(Level::Warn, "grasps: a run is in progress".to_owned());
            return;
        }
        let (shape, mask, source) = match shape_of(pipeline, host.scene) {
            Ok(s) => s,
            Err(e) => {
                host.note(Level::Warn, format!("grasps: {e}"));
                return;
            }
        };
        let model = state.grasp.model.clone();
        let params = state.pipeline.params.grasp.clone();
        let cached = self.tools.clone();
        self.running = true;
        self.error = None;
        if pipeline.result(Stage::Restore).is_some() {
            // The restored shape: stage 9 of the app's pipeline, cached with the stages
            // before it (a change of K re-runs stage 9 alone), once the model is loaded.
            self.via_pipeline = true;
            match cached {
                Some(t) if t.model_path == model => {
                    self.tools_ready(Ok(t), &params, pipeline, host);
                }
                _ => host.spawn("loading FlowGrasp", move || {
                    Outcome::GraspTools(tools(cached.as_ref(), model.as_ref()))
                }),
            }
            return;
        }
        let prior_up = prior_up_of(pipeline);
        let task = state.pipeline.task.clone();
        host.spawn("sampling grasps", move || {
            let out = tools(cached.as_ref(), model.as_ref()).and_then(|mut t| {
                let start = std::time::Instant::now();
                // Without a chosen or prior axis the DAE finds it from the shape's
                // resting faces (`pipeline::up`), loaded once and kept with the tools;
                // one that cannot load leaves +y.
                if params.up.is_none() && prior_up.is_none() && t.dae.is_none() {
                    t.dae = crate::models::dae::Dae::load_default().ok().map(Arc::new);
                }
                let dae = t.dae.clone();
                let target = GraspTarget {
                    shape: &shape,
                    mask: &mask,
                    task: &task,
                    prior_up,
                    gravity_up: None,
                    up_model: dae
                        .as_deref()
                        .map(|d| d as &dyn crate::pipeline::ShapeModel),
                    object: None,
                };
                let out =
                    grasp(Some(t.model.as_ref()), &target, &params).map_err(|e| e.to_string())?;
                let r = panel_result(&out, source, start.elapsed().as_secs_f64());
                Ok((t, Arc::new(r)))
            });
            Outcome::Grasps(out)
        });
    }

    /// The grasp model for a stage-9 run is loaded: the pipeline runs on to stage 9.
    pub(in crate::app) fn tools_ready(
        &mut self,
        tools: Result<GraspTools, String>,
        params: &GraspParams,
        pipeline: &mut PipelinePanel,
        host: &mut Host<'_>,
    ) {
        let started = tools.and_then(|t| {
            self.tools = Some(t.clone());
            pipeline.start_grasp_stage(t.model, params.clone())
        });
        if let Err(e) = started {
            self.via_pipeline = false;
            self.done(Err(e), host);
        }
    }

    /// Stage 9 of the app's pipeline finished, failed, or its run stopped before it.
    pub(in crate::app) fn stage_done(&mut self, out: GraspStageDone, host: &mut Host<'_>) {
        if !self.via_pipeline {
            return;
        }
        self.via_pipeline = false;
        let done = match (out, self.tools.clone()) {
            (Ok((o, seconds)), Some(t)) => Ok((
                t,
                Arc::new(panel_result(&o, "the restored shape".to_owned(), seconds)),
            )),
            (Ok(_), None) => Err("the grasp model is gone".to_owned()),
            (Err(e), _) => Err(e),
        };
        self.done(done, host);
    }

    /// A grasp job finished.
    pub(in crate::app) fn done(&mut self, out: GraspOutcome, host: &mut Host<'_>) {
        self.running = false;
        match out {
            Ok((tools, result)) => {
                let s = &result.summary;
                host.note(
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
                self.tools = Some(tools);
                self.result = Some(result);
                self.selected = 0;
                self.step = None;
                self.refresh_layers(host);
            }
            Err(e) => {
                host.note(Level::Error, format!("grasps: {e}"));
                self.error = Some(e);
            }
        }
    }

    /// Puts the selected grasp's hand (at the selected step) and its contact and
    /// penetrating points into layers.
    fn refresh_layers(&mut self, host: &mut Host<'_>) {
        let (Some(r), Some(t)) = (self.result.clone(), self.tools.clone()) else {
            return;
        };
        let Some(g) = r.grasps.get(self.selected) else {
            return;
        };
        let vector = match (self.step, g.origin) {
            (Some(s), GraspOrigin::FlowGrasp) => r
                .flow
                .physical_at(s)
                .and_then(|all| all.get(g.index).cloned())
                .unwrap_or_else(|| g.vector.clone()),
            _ => g.vector.clone(),
        };
        match t.model.hand().posed_mesh(&vector) {
            Ok(mesh) => {
                self.hand_layer = Some(host.scene.put_mesh(
                    self.hand_layer,
                    names::HAND,
                    mesh,
                    ColorMode::Solid(HAND_COLOR),
                ));
            }
            Err(e) => host.note(Level::Error, format!("grasps: posing the hand: {e}")),
        }
        // Contacts belong to the final pose only.
        let final_pose = self.step.is_none() || g.origin != GraspOrigin::FlowGrasp;
        let (contacts, penetrating) = if final_pose {
            (g.contact_points.clone(), g.penetrating_points.clone())
        } else {
            (Vec::new(), Vec::new())
        };
        self.contacts_layer = Some(host.scene.put_cloud(
            self.contacts_layer,
            names::CONTACTS,
            PointCloud::from_positions(contacts),
            ColorMode::Solid(CONTACT_COLOR),
            final_pose,
        ));
        self.penetrating_layer = Some(host.scene.put_cloud(
            self.penetrating_layer,
            names::PENETRATING,
            PointCloud::from_positions(penetrating),
            ColorMode::Solid(PENETRATING_COLOR),
            final_pose,
        ));
    }
}
