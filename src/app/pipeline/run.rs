//! Run control: commands, the worker and its events, the model, sessions.

use std::sync::Arc;

use super::{
    GraspStageDone, LoadedModel, ModelState, PipelineCommand, PipelinePanel, PipelineSettings,
    StepStatus,
};
use crate::app::host::Host;
use crate::app::jobs::Outcome;
use crate::app::log::Level;
use crate::app::selection::SELECTION_ATTRIBUTE;
use crate::cloud::io::Geometry;
use crate::pipeline::{
    Event, GraspModel, GraspParams, Pipeline, PipelineInput, PipelineParams, Stage, StageResult,
    Worker,
};
use crate::record::StageLogger;
use crate::regions::RegionMethod;

/// Sets `slot` to `value`; whether it changed.
fn replace<T: PartialEq>(slot: &mut T, value: T) -> bool {
    if *slot == value {
        false
    } else {
        *slot = value;
        true
    }
}

/// The edited parameters within their ranges; the choice of candidate is the panel's.
fn checked(mut p: PipelineParams) -> PipelineParams {
    for l in &mut p.generate.scales {
        *l = l.clamp(0.0, 1.0);
    }
    p.align.icp.w_task = p.align.icp.w_task.max(0.0);
    p.restore.choose = None;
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

impl PipelinePanel {
    /// Carries out one command; `show` is the panel's visibility, `settings` its
    /// persisted parameters.
    pub(in crate::app) fn apply(
        &mut self,
        c: PipelineCommand,
        show: &mut bool,
        s: &mut PipelineSettings,
        host: &mut Host<'_>,
    ) {
        let changed = match c {
            PipelineCommand::Show(on) => {
                *show = on;
                false
            }
            PipelineCommand::SetCategory(v) => replace(&mut s.category, v),
            PipelineCommand::SetTask(v) => replace(&mut s.task, v),
            PipelineCommand::EditParams(p) => replace(&mut s.params, checked(*p)),
            PipelineCommand::SetAutoRerun(v) => {
                s.auto_rerun = v;
                false
            }
            PipelineCommand::Run => {
                self.pinned = None;
                self.start_run(s, host);
                false
            }
            PipelineCommand::Cancel => {
                self.pending = false;
                self.stale = false;
                self.restart = false;
                if let Some(w) = &self.worker {
                    w.cancel();
                }
                false
            }
            PipelineCommand::ShowStage(stage) => {
                self.pinned = Some(stage);
                self.refresh_layers(host);
                false
            }
            PipelineCommand::SelectCandidate(i) => {
                if i < self.candidate_count() {
                    self.candidate = i;
                    self.show_candidates();
                    self.refresh_layers(host);
                }
                false
            }
            PipelineCommand::SideBySide(j) => {
                self.second = j.filter(|&j| j < self.candidate_count());
                if self.second.is_some() {
                    self.show_candidates();
                }
                self.refresh_layers(host);
                false
            }
            PipelineCommand::Sort(by) => {
                self.sort = by;
                false
            }
            PipelineCommand::Choose(i) => replace(&mut self.choose, i),
            PipelineCommand::SaveSession(path) => {
                self.save_session(&path, host);
                false
            }
        };
        if changed {
            self.mark_stale();
        }
    }

    /// The restored view shows no candidate: go to the fused one (else the generated).
    fn show_candidates(&mut self) {
        if self.shown_stage().is_none_or(|st| !shows_candidates(st)) {
            self.pinned = Some(if self.result(Stage::Fuse).is_some() {
                Stage::Fuse
            } else {
                Stage::Generate
            });
        }
    }

    /// Parameters changed: the next run (or, mid-run, a restart at the next stage)
    /// recomputes what they feed.
    fn mark_stale(&mut self) {
        self.stale = true;
        if let Some(w) = &self.worker {
            // Stop at the next stage; the run starts again when the worker is back.
            w.cancel();
        }
    }

    /// A selection edit on layer `id`: with `manual` regions on the run's cloud, the task
    /// region changed (auto re-run then runs the regions stage onwards).
    pub(in crate::app) fn selection_edited(&mut self, id: u64, s: &PipelineSettings) {
        if s.params.regions.method == RegionMethod::Manual
            && self.source.as_ref().is_some_and(|(src, _)| *src == id)
        {
            self.mark_stale();
        }
    }

    /// Starts a run on the active cloud (or asks for the model first, or restarts a
    /// running one).
    fn start_run(&mut self, s: &PipelineSettings, host: &mut Host<'_>) {
        if let Some(w) = &self.worker {
            w.cancel();
            self.restart = true;
            return;
        }
        match &self.model {
            ModelState::NotLoaded => {
                self.model = ModelState::Loading;
                self.pending = true;
                host.spawn("loading the DAE", || {
                    Outcome::Model(
                        crate::models::dae::Dae::load_default()
                            .map(|d| LoadedModel(Arc::new(d)))
                            .map_err(|e| e.to_string()),
                    )
                });
                return;
            }
            ModelState::Loading => {
                self.pending = true;
                return;
            }
            ModelState::Loaded(_) | ModelState::Failed(_) => {}
        }
        self.pending = false;
        let Some(i) = host.scene.active else {
            host.note(
                Level::Warn,
                "pipeline: open a cloud first (the run uses the active cloud)".to_owned(),
            );
            return;
        };
        let slot = &host.scene.slots[i];
        let Geometry::Cloud(cloud) = &slot.layer.geometry else {
            let name = slot.layer.name.clone();
            host.note(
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
            .map(|sel| sel.mask().to_vec())
            .unwrap_or_default();
        let source = (host.scene.slot_id(i), slot.layer.path.clone());
        let mut params = s.params.clone();
        params.restore.choose = self.choose;
        if params.regions.method == RegionMethod::Manual {
            params.regions.painted_source = painted_source(&selection);
        }
        let model = match &self.model {
            ModelState::Loaded(m) => Some(Arc::clone(m)),
            _ => None,
        };
        let mut pipeline = self
            .pipeline
            .take()
            .unwrap_or_else(|| Pipeline::new(params.clone(), None));
        pipeline.params = params;
        pipeline.set_model(model);
        pipeline.set_input(PipelineInput {
            cloud,
            category: s.category.clone(),
            task: s.task.clone(),
        });
        // A new source cloud: hide it (the input layer shows the same points).
        if self.source.as_ref().is_none_or(|(id, _)| *id != source.0) {
            host.scene.set_visible_id(source.0, false);
        }
        self.source = Some(source);
        self.steps = Default::default();
        self.stale = false;
        self.ran = true;
        self.logger = StageLogger::new();
        self.worker = Some(Worker::spawn(pipeline, Stage::Restore));
    }

    /// Runs the pipeline on to stage 9 with `model` and `params` (the Grasp panel's run on
    /// the restored shape): stages 0-8 come from the cache.
    ///
    /// # Errors
    /// While a run goes on, or before the first.
    pub(in crate::app) fn start_grasp_stage(
        &mut self,
        model: Arc<dyn GraspModel>,
        params: GraspParams,
    ) -> Result<(), String> {
        if self.worker.is_some() {
            return Err("the pipeline is running; grasp when it is done".to_owned());
        }
        let mut pipeline = self.pipeline.take().ok_or("run the pipeline first")?;
        pipeline.set_grasp_model(Some(model));
        pipeline.params.grasp = params;
        self.steps[Stage::Grasp.index()] = StepStatus::Pending;
        self.worker = Some(Worker::spawn(pipeline, Stage::Grasp));
        Ok(())
    }

    /// The model job is back.
    pub(in crate::app) fn model_loaded(
        &mut self,
        result: Result<LoadedModel, String>,
        s: &PipelineSettings,
        host: &mut Host<'_>,
    ) {
        self.model = match result {
            Ok(m) => {
                tracing::debug!("loaded the plausibility model {m:?}");
                host.note(
                    Level::Info,
                    "loaded the plausibility model (DAE)".to_owned(),
                );
                ModelState::Loaded(m.0)
            }
            Err(e) => {
                host.note(
                    Level::Error,
                    format!("cannot load the DAE (the score stage will fail): {e}"),
                );
                ModelState::Failed(e)
            }
        };
        if self.pending {
            self.start_run(s, host);
        }
    }

    /// Handles the worker's events; with `wait`, until the run ends. Returns whether
    /// anything happened.
    pub(in crate::app) fn poll(
        &mut self,
        wait: bool,
        s: &PipelineSettings,
        host: &mut Host<'_>,
    ) -> bool {
        let Some(worker) = &self.worker else {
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
            self.event(e, host);
        }
        if done && let Some(worker) = self.worker.take() {
            let (pipeline, result) = worker.join();
            self.pipeline = pipeline;
            // A run that stopped before stage 9 without failing (never, but say so).
            self.grasp_done(Err("the pipeline run ended before the grasps".to_owned()));
            if let Err(e) = result
                && self.pipeline.is_none()
            {
                host.note(Level::Error, format!("pipeline: {e}"));
            }
            if self.restart || (self.stale && s.auto_rerun) {
                self.restart = false;
                self.start_run(s, host);
            }
        }
        any
    }

    /// Starts a re-run after parameter changes, when auto re-run is on.
    pub(in crate::app) fn auto_rerun(&mut self, s: &PipelineSettings, host: &mut Host<'_>) {
        if self.stale && self.ran && s.auto_rerun && self.worker.is_none() && !self.pending {
            self.start_run(s, host);
        }
    }

    /// Stage 9's outcome, for the Grasp panel (only the first after a grasp run counts:
    /// the Grasp panel drops the rest).
    fn grasp_done(&mut self, out: GraspStageDone) {
        self.grasp_done.push(out);
    }

    fn event(&mut self, e: Event, host: &mut Host<'_>) {
        match e {
            Event::Started { stage } => self.steps[stage.index()] = StepStatus::Running,
            Event::Finished {
                stage,
                result,
                cached,
                seconds,
            } => {
                self.steps[stage.index()] = StepStatus::Done { cached, seconds };
                for e in host.stream.log_stage(&mut self.logger, &result) {
                    host.note(Level::Warn, format!("Rerun: stage {stage}: {e}"));
                }
                if result.stage() == Stage::Depth && !cached {
                    self.depth_dirty = true;
                }
                if let StageResult::Fuse(f) = &result {
                    self.thumbs.request(f, host);
                }
                if let StageResult::Grasp(g) = &result {
                    // The Grasp panel shows stage 9; the view stays on the restoration.
                    self.grasp_done(Ok((Arc::clone(g), seconds)));
                    self.results[stage.index()] = Some(result);
                    return;
                }
                self.results[stage.index()] = Some(result);
                self.latest = Some(stage);
                if stage == Stage::Generate && self.candidate >= self.candidate_count() {
                    self.candidate = 0;
                    self.second = None;
                }
                if stage == Stage::Restore
                    && let Some(c) = self.chosen()
                    && self.pinned.is_none()
                {
                    self.candidate = c;
                }
                self.refresh_layers(host);
            }
            Event::Failed { stage, error } => {
                let cancelled = error.is_cancelled();
                self.steps[stage.index()] = if cancelled {
                    StepStatus::Cancelled
                } else {
                    StepStatus::Failed(error.to_string())
                };
                for r in &mut self.results[stage.index()..] {
                    *r = None;
                }
                if !cancelled {
                    host.note(
                        Level::Error,
                        format!("pipeline: stage {stage} failed: {error}"),
                    );
                }
                self.grasp_done(Err(format!("stage {stage}: {error}")));
                self.refresh_layers(host);
            }
        }
    }

    /// A new viewer link or file starts empty: the finished stages go to Rerun again, in
    /// pipeline order.
    pub(in crate::app) fn restream(&mut self, host: &mut Host<'_>) {
        let mut logger = StageLogger::new();
        let mut errors = Vec::new();
        for r in self.results.iter().flatten() {
            errors.extend(host.stream.log_stage(&mut logger, r));
        }
        self.logger = logger;
        for e in errors {
            host.note(Level::Warn, format!("Rerun: {e}"));
        }
    }

    fn save_session(&self, path: &std::path::Path, host: &mut Host<'_>) {
        let Some(p) = &self.pipeline else {
            host.note(
                Level::Warn,
                "pipeline: no finished run to save (wait for the run to end)".to_owned(),
            );
            return;
        };
        let Some((_, Some(input_path))) = &self.source else {
            host.note(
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
            Ok(()) => host.note(
                Level::Info,
                format!("saved the session to {}", path.display()),
            ),
            Err(e) => host.note(Level::Error, format!("cannot save the session: {e}")),
        }
    }
}

/// Whether the viewport shows candidates at `stage` (rather than the input or the
/// restoration).
pub(super) fn shows_candidates(stage: Stage) -> bool {
    matches!(
        stage,
        Stage::Generate | Stage::Regions | Stage::Align | Stage::Fuse | Stage::Score
    )
}
