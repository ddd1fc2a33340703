//! The pipeline (DESIGN §1, stages 0–9): input → viewpoint → depth → generate → regions →
//! align → fuse → score → restore → grasp, one file per stage, listed once in the stage
//! table below.
//!
//! **Caching.** Every stage result is stored with a key: the SHA-256 of the upstream
//! stage's key, the stage's name and its parameters (as JSON), so a key changes exactly when
//! something the stage depends on changed. Running the pipeline recomputes only stages
//! whose key differs from the stored one: a parameter change invalidates that stage and
//! everything downstream, nothing upstream. The align stage keeps a second, inner cache:
//! its global multi-start search depends on the shapes alone (no task term, no masks), so
//! a change of `w_task` or of the regions only re-runs the local refinement, warm-started
//! from the cached search (see [`align`]).
//!
//! **Running.** [`Pipeline::run`] runs synchronously and reports [`Event`]s (each stage's
//! start, its result as soon as it exists, or its error); [`Worker`] runs it on a thread
//! with cancellation, for the app. A failed stage reports which stage and why, drops its
//! own (now stale) result and those downstream, and leaves every earlier result intact.
//!
//! **Determinism.** Every random choice takes [`PipelineParams::seed`]; the same input and
//! parameters give bit-identical results (sessions check this on replay).

pub mod align;
pub mod depth;
pub mod fuse;
pub mod generate;
pub mod grasp;
pub mod input;
pub mod regions;
pub mod restore;
pub mod score;
pub mod up;
pub mod view;
pub mod viewpoint;

use std::fmt;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc::{Receiver, Sender, channel};
use std::thread::JoinHandle;
use std::time::Instant;

use serde::{Deserialize, Serialize};

use crate::base::{Key, hex, json_bytes, key_of};
use crate::cloud::PointCloud;
use crate::cloud::io::IoError;
use crate::generate::{GenerateError, GenerateOutput};
use crate::geom::GeomError;
use crate::geom::hpr::HprError;
use crate::regions::{Regions, RegionsError, RegionsParams};
use crate::shapes::CategoryPrompt;

pub use align::{AlignOutput, AlignParams, AlignedCandidate};
pub use depth::{DepthOutput, DepthParams};
pub use fuse::{Carve, FuseOutput, FuseParams};
pub use generate::GenerateParams;
pub use grasp::{
    EvaluatedGrasp, FlowGraspModel, GraspModel, GraspModelSpec, GraspObject, GraspOrigin,
    GraspOutput, GraspParams, GraspStageError, GraspTarget,
};
pub use input::{InputOutput, InputParams};
pub use restore::{RestoreOutput, RestoreParams};
pub use score::{Evaluation, FoundFrame, ScoreFrame, ScoreOutput, ShapeModel, find_frame};
pub use viewpoint::ViewpointOutput;

/// The one table of stages: the [`Stage`] enum, its names and labels, [`StageResult`], the
/// cache's slots, the result accessors of [`Pipeline`] and the fingerprints all come from
/// it, so a stage is added in one row (plus its step in [`Pipeline::run`]).
macro_rules! stage_table {
    ($(
        $(#[$doc:meta])*
        $variant:ident = $index:literal, $name:literal, $label:literal,
        $field:ident: $output:ty, $getter:ident;
    )*) => {
        /// A stage of the pipeline, in order.
        #[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
        #[serde(rename_all = "snake_case")]
        pub enum Stage {
            $($(#[$doc])* $variant = $index,)*
        }

        impl Stage {
            /// Every stage, in order.
            pub const ALL: [Self; [$($name),*].len()] = [$(Self::$variant),*];

            /// Its name (the session's and the recording's).
            #[must_use]
            pub fn name(self) -> &'static str {
                match self {
                    $(Self::$variant => $name,)*
                }
            }

            /// Its label in the app's stepper (the paper's words).
            #[must_use]
            pub fn label(self) -> &'static str {
                match self {
                    $(Self::$variant => $label,)*
                }
            }
        }

        /// A stage's result, shared (the app keeps them while the pipeline runs on).
        #[derive(Debug, Clone)]
        pub enum StageResult {
            $($(#[$doc])* $variant(Arc<$output>),)*
        }

        impl StageResult {
            /// The stage this result belongs to.
            #[must_use]
            pub fn stage(&self) -> Stage {
                match self {
                    $(Self::$variant(_) => Stage::$variant,)*
                }
            }
        }

        /// The stored results, one slot per stage.
        #[derive(Default)]
        struct Slots {
            $($field: Slot<$output>,)*
        }

        impl Slots {
            /// The result of `stage`, if it has one.
            fn get(&self, stage: Stage) -> Option<StageResult> {
                match stage {
                    $(Stage::$variant => {
                        self.$field.as_ref().map(|s| StageResult::$variant(s.1.clone()))
                    })*
                }
            }

            /// Drops `stage`'s result and everything after it.
            fn clear_from(&mut self, stage: Stage) {
                $(if Stage::$variant >= stage {
                    self.$field = None;
                })*
            }

            /// SHA-256 of each existing result's JSON, in stage order.
            fn fingerprints(&self) -> Vec<(Stage, String)> {
                let mut out = Vec::new();
                $(if let Some(s) = &self.$field {
                    out.push((Stage::$variant, hex(&key_of(&[&json_bytes(&*s.1)]))));
                })*
                out
            }
        }

        impl Pipeline {
            $(
                #[doc = concat!("Stage ", $index, "'s result (", $name, ").")]
                #[must_use]
                pub fn $getter(&self) -> Option<&$output> {
                    self.cache.slots.$field.as_ref().map(|s| &*s.1)
                }
            )*
        }
    };
}

stage_table! {
    /// 0: the partial cloud resampled to `N_in`.
    Input = 0, "input", "input", input: InputOutput, input_output;
    /// 1: the HPR viewpoint.
    Viewpoint = 1, "viewpoint", "viewpoint", viewpoint: ViewpointOutput, viewpoint_output;
    /// 2: the depth image.
    Depth = 2, "depth", "depth", depth: DepthOutput, depth_output;
    /// 3: candidates per control scale.
    Generate = 3, "generate", "candidates", generate: GenerateOutput, generate_output;
    /// 4: task-region masks.
    Regions = 4, "regions", "regions", regions: Regions, regions_output;
    /// 5: Eq. 1 alignment.
    Align = 5, "align", "alignment", align: AlignOutput, align_output;
    /// 6: fusion into `N_can` points.
    Fuse = 6, "fuse", "fusion", fuse: FuseOutput, fuse_output;
    /// 7: plausibility.
    Score = 7, "score", "scores", score: ScoreOutput, score_output;
    /// 8: restoration of the chosen candidate.
    Restore = 8, "restore", "restoration", restore: RestoreOutput, restore_output;
    /// 9: dexterous grasps on the restored shape.
    Grasp = 9, "grasp", "grasps", grasp: GraspOutput, grasp_output;
}

impl Stage {
    /// The stage's number (DESIGN §1's table).
    #[must_use]
    pub fn index(self) -> usize {
        self as usize
    }
}

impl fmt::Display for Stage {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

/// Every parameter of the pipeline; each has a documented default.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(default)]
pub struct PipelineParams {
    /// Seed of every random choice (default 0).
    pub seed: u64,
    /// Stage 0.
    pub input: InputParams,
    /// Stage 1 (`geom::viewpoint` defaults: 100 Fibonacci directions, γ = 0.5).
    pub viewpoint: crate::geom::viewpoint::ViewpointParams,
    /// Stage 2.
    pub depth: DepthParams,
    /// Stage 3.
    pub generate: GenerateParams,
    /// Stage 4.
    pub regions: RegionsParams,
    /// Stage 5.
    pub align: AlignParams,
    /// Stage 6.
    pub fuse: FuseParams,
    /// Stage 8 (and the user's choice of candidate).
    pub restore: RestoreParams,
    /// Stage 9.
    pub grasp: GraspParams,
}

/// What the pipeline completes: `P_in` (any size; stage 0 resamples it), C and G.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PipelineInput {
    /// The partial cloud, metres, object frame (attributes such as a "selection" mask are
    /// kept).
    pub cloud: PointCloud,
    /// Category C (the prompt: any word or phrase; a procedural family's name or synonym
    /// picks that family's prior, anything else the category-agnostic one).
    pub category: CategoryPrompt,
    /// Task text G.
    pub task: String,
}

/// Why a stage failed.
#[derive(Debug, thiserror::Error)]
pub enum StageError {
    /// No input was set.
    #[error("no input cloud")]
    NoInput,
    /// The score stage has no model.
    #[error(
        "no plausibility model: the score and restore stages need the DAE (candidates up to \
         fusion are available)"
    )]
    NoModel,
    /// The plausibility model failed.
    #[error("the plausibility model failed: {0}")]
    Model(String),
    /// The grasp stage has no model.
    #[error("no grasp model: the grasp stage needs FlowGrasp (the restored shape is available)")]
    NoGraspModel,
    /// The grasp model, the hand or the grasp metrics failed.
    #[error(transparent)]
    Grasp(#[from] GraspStageError),
    /// Cancelled by the user.
    #[error("cancelled")]
    Cancelled,
    /// A parameter out of range or inputs that do not fit together.
    #[error("{0}")]
    Invalid(String),
    /// A geometry kernel's precondition.
    #[error(transparent)]
    Geom(#[from] GeomError),
    /// Aligning (or refining) one candidate failed.
    #[error("{what} candidate {candidate}: {source}")]
    Align {
        /// `aligning` (the global search) or `refining` (Eq. 1 with the task term).
        what: &'static str,
        /// The candidate.
        candidate: usize,
        /// The ICP's error.
        #[source]
        source: GeomError,
    },
    /// Hidden point removal.
    #[error(transparent)]
    Hpr(#[from] HprError),
    /// A file.
    #[error(transparent)]
    Io(#[from] IoError),
    /// Generation.
    #[error(transparent)]
    Generate(#[from] GenerateError),
    /// Regions.
    #[error(transparent)]
    Regions(#[from] RegionsError),
}

/// A stage failure: which stage, and why.
#[derive(Debug, thiserror::Error)]
#[error("stage {stage} failed: {source}")]
pub struct PipelineError {
    /// The stage.
    pub stage: Stage,
    /// Why (shared with the run's [`Event::Failed`]).
    #[source]
    pub source: Arc<StageError>,
}

impl StageError {
    /// Whether the run was cancelled (not a failure of the stage).
    #[must_use]
    pub fn is_cancelled(&self) -> bool {
        matches!(self, Self::Cancelled)
    }
}

/// What a run reports, in order.
#[derive(Debug, Clone)]
pub enum Event {
    /// A stage started computing (not sent for cached stages).
    Started {
        /// Which.
        stage: Stage,
    },
    /// A stage's result exists.
    Finished {
        /// Which.
        stage: Stage,
        /// The result.
        result: StageResult,
        /// Whether it came from the cache.
        cached: bool,
        /// Wall time, seconds (0 when cached).
        seconds: f64,
    },
    /// A stage failed (or was cancelled); the run stops there.
    Failed {
        /// Which.
        stage: Stage,
        /// Why.
        error: Arc<StageError>,
    },
}

type Slot<T> = Option<(Key, Arc<T>)>;

/// The stored results.
#[derive(Default)]
struct Cache {
    slots: Slots,
    /// The align stage's global search, kept across failures and parameter changes (its own
    /// key says when it is valid).
    search: Option<Arc<align::Search>>,
}

/// The pipeline: input, parameters, optional plausibility model, and the cache.
pub struct Pipeline {
    input: Option<Arc<PipelineInput>>,
    /// Every parameter; edit freely between runs (only what changed re-runs).
    pub params: PipelineParams,
    model: Option<Arc<dyn ShapeModel>>,
    grasp_model: Option<Arc<dyn GraspModel>>,
    object: Option<Arc<GraspObject>>,
    cache: Cache,
    /// Stages computed (not cached) by the last run, in order.
    recomputed: Vec<Stage>,
}

impl fmt::Debug for Pipeline {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("Pipeline")
            .field("params", &self.params)
            .field("has_input", &self.input.is_some())
            .field("model", &self.model.as_ref().map(|m| m.name()))
            .finish_non_exhaustive()
    }
}

impl Pipeline {
    /// A pipeline with these parameters and plausibility model (`None`: the score stage
    /// fails with [`StageError::NoModel`], the stages before it work).
    #[must_use]
    pub fn new(params: PipelineParams, model: Option<Arc<dyn ShapeModel>>) -> Self {
        Self {
            input: None,
            params,
            model,
            grasp_model: None,
            object: None,
            cache: Cache::default(),
            recomputed: Vec::new(),
        }
    }

    /// Sets the input (a new input invalidates every stage whose key it changes, i.e. all).
    pub fn set_input(&mut self, input: PipelineInput) {
        self.input = Some(Arc::new(input));
    }

    /// The input, when set.
    #[must_use]
    pub fn input(&self) -> Option<&PipelineInput> {
        self.input.as_deref()
    }

    /// Replaces the plausibility model.
    pub fn set_model(&mut self, model: Option<Arc<dyn ShapeModel>>) {
        self.model = model;
    }

    /// Sets the grasp model of stage 9 (`None`: the stage fails with
    /// [`StageError::NoGraspModel`]).
    pub fn set_grasp_model(&mut self, model: Option<Arc<dyn GraspModel>>) {
        self.grasp_model = model;
    }

    /// The grasp model's name, when there is one.
    #[must_use]
    pub fn grasp_model_name(&self) -> Option<String> {
        self.grasp_model.as_ref().map(|m| m.name())
    }

    /// Sets the ground-truth object stage 9's metrics measure against (`None`: the restored
    /// shape as oriented points).
    pub fn set_object(&mut self, object: Option<Arc<GraspObject>>) {
        self.object = object;
    }

    /// The ground-truth object, when set.
    #[must_use]
    pub fn object(&self) -> Option<&GraspObject> {
        self.object.as_deref()
    }

    /// The plausibility model's name, when there is one.
    #[must_use]
    pub fn model_name(&self) -> Option<String> {
        self.model.as_ref().map(|m| m.name())
    }

    /// Stages the last [`Pipeline::run`] computed rather than took from the cache.
    #[must_use]
    pub fn recomputed(&self) -> &[Stage] {
        &self.recomputed
    }

    /// The latest result of `stage`, if it has one.
    #[must_use]
    pub fn result(&self, stage: Stage) -> Option<StageResult> {
        self.cache.slots.get(stage)
    }

    /// SHA-256 of each existing stage result's JSON (what a session records and a replay
    /// compares), in stage order.
    #[must_use]
    pub fn fingerprints(&self) -> Vec<(Stage, String)> {
        self.cache.slots.fingerprints()
    }

    /// Runs every stage up to and including `until`, reusing cached results whose key is
    /// unchanged, reporting to `on_event`; stops at the first failure.
    ///
    /// # Errors
    /// [`PipelineError`] naming the stage that failed (earlier results stay).
    #[allow(clippy::too_many_lines)] // one stage after another, in order
    pub fn run(
        &mut self,
        until: Stage,
        cancel: &AtomicBool,
        on_event: &mut dyn FnMut(Event),
    ) -> Result<(), PipelineError> {
        self.recomputed.clear();
        let input = self.input.clone();
        let params = self.params.clone();
        let model = self.model.clone();
        let grasp_model = self.grasp_model.clone();
        let object = self.object.clone();
        let mut ctx = Ctx {
            cancel,
            on_event,
            recomputed: &mut self.recomputed,
        };
        let cache = &mut self.cache;
        let result = (|| -> Result<(), (Stage, StageError)> {
            let inp = input
                .as_deref()
                .ok_or((Stage::Input, StageError::NoInput))?;
            let k0 = key_of(&[
                b"input",
                &json_bytes(inp),
                &json_bytes(&params.input),
                &params.seed.to_le_bytes(),
            ]);
            let s0 = ctx.stage(
                Stage::Input,
                &mut cache.slots.input,
                k0,
                StageResult::Input,
                || input::run(inp, &params.input, params.seed),
            )?;
            if until == Stage::Input {
                return Ok(());
            }
            let k1 = key_of(&[&k0, b"viewpoint", &json_bytes(&params.viewpoint)]);
            let s1 = ctx.stage(
                Stage::Viewpoint,
                &mut cache.slots.viewpoint,
                k1,
                StageResult::Viewpoint,
                || viewpoint::run(&s0, &params.viewpoint),
            )?;
            if until == Stage::Viewpoint {
                return Ok(());
            }
            let k2 = key_of(&[&k1, b"depth", &json_bytes(&params.depth)]);
            let s2 = ctx.stage(
                Stage::Depth,
                &mut cache.slots.depth,
                k2,
                StageResult::Depth,
                || depth::run(&s0, &s1, &params.viewpoint, &params.depth),
            )?;
            if until == Stage::Depth {
                return Ok(());
            }
            let k3 = key_of(&[
                &k2,
                b"generate",
                &json_bytes(&params.generate),
                &params.generate.generator.external_fingerprint(),
            ]);
            let s3 = ctx.stage(
                Stage::Generate,
                &mut cache.slots.generate,
                k3,
                StageResult::Generate,
                || generate::run(inp, &s0, &s2, &params.generate, params.seed, cancel),
            )?;
            if until == Stage::Generate {
                return Ok(());
            }
            let k4 = key_of(&[
                &k3,
                b"regions",
                &json_bytes(&params.regions),
                &params.regions.method.external_fingerprint(),
            ]);
            let s4 = ctx.stage(
                Stage::Regions,
                &mut cache.slots.regions,
                k4,
                StageResult::Regions,
                || regions::run(inp, &s0, &s2, &s3, &params.regions, params.seed, cancel),
            )?;
            if until == Stage::Regions {
                return Ok(());
            }
            let k5 = key_of(&[&k4, b"align", &json_bytes(&params.align)]);
            let search_key = align::search_key(&k3, &params.align);
            let previous = cache.search.clone();
            let s5 = ctx.stage(
                Stage::Align,
                &mut cache.slots.align,
                k5,
                StageResult::Align,
                || {
                    align::run(
                        &s0,
                        &s3,
                        &s4,
                        &params.align,
                        search_key,
                        previous.as_deref(),
                        cancel,
                    )
                },
            )?;
            cache.search = Some(Arc::new(s5.search.clone()));
            if until == Stage::Align {
                return Ok(());
            }
            let k6 = key_of(&[&k5, b"fuse", &json_bytes(&params.fuse)]);
            let s6 = ctx.stage(
                Stage::Fuse,
                &mut cache.slots.fuse,
                k6,
                StageResult::Fuse,
                || {
                    let (sensor, up) = match &params.generate.generator {
                        crate::generate::GeneratorSpec::Prior(p) => (p.sensor, p.gravity_up),
                        // The object frame's convention, as `PriorParams::gravity_up`: +y up.
                        _ => (None, Some([0.0, 1.0, 0.0])),
                    };
                    // The category-agnostic prior builds the support into its hull and
                    // completes undersides by validated symmetries: a second cut here
                    // only removed a banana's mirrored underside (docs/evaluation.md).
                    let generic = s3.prior.as_ref().is_some_and(|p| p.category.is_none());
                    let viewing = fuse::Viewing {
                        eye: sensor.unwrap_or(s2.camera.pose.position),
                        up: up
                            .filter(|_| !generic)
                            .map(|u| glam::Vec3::from(u).normalize_or_zero().to_array()),
                        symmetries: s3.prior.as_ref().map_or(&[], |p| &p.symmetries[..]),
                    };
                    fuse::run(&s0, &s4, &s5, &params.fuse, viewing)
                },
            )?;
            if until == Stage::Fuse {
                return Ok(());
            }
            let model_name = model.as_ref().map(|m| m.name()).unwrap_or_default();
            let k7 = key_of(&[&k6, b"score", model_name.as_bytes()]);
            let s7 = ctx.stage(
                Stage::Score,
                &mut cache.slots.score,
                k7,
                StageResult::Score,
                || {
                    let rotation = s3.prior.as_ref().map(|p| p.transform.rotation);
                    let frame = rotation
                        .as_ref()
                        .map_or(score::ScoreFrame::Search, score::ScoreFrame::Prior);
                    score::run(model.as_deref(), &s6, frame)
                },
            )?;
            if until == Stage::Score {
                return Ok(());
            }
            let k8 = key_of(&[&k7, b"restore", &json_bytes(&params.restore)]);
            let s8 = ctx.stage(
                Stage::Restore,
                &mut cache.slots.restore,
                k8,
                StageResult::Restore,
                || restore::run(model.as_deref(), &s6, &s7, &params.restore),
            )?;
            if until == Stage::Restore {
                return Ok(());
            }
            let grasp_name = grasp_model.as_ref().map(|m| m.name()).unwrap_or_default();
            let k9 = key_of(&[
                &k8,
                b"grasp",
                &json_bytes(&params.grasp),
                grasp_name.as_bytes(),
                object.as_ref().map_or(&[][..], |o| &o.digest()[..]),
            ]);
            ctx.stage(
                Stage::Grasp,
                &mut cache.slots.grasp,
                k9,
                StageResult::Grasp,
                || {
                    let mask = grasp::task_mask(&s8.restored);
                    let target = GraspTarget::restored(
                        &s8,
                        Some(&s3),
                        &mask,
                        &inp.task,
                        object.as_deref(),
                        model.as_deref(),
                    );
                    grasp::grasp(grasp_model.as_deref(), &target, &params.grasp)
                },
            )?;
            Ok(())
        })();
        result.map_err(|(stage, source)| {
            cache.slots.clear_from(stage);
            let source = Arc::new(source);
            (ctx.on_event)(Event::Failed {
                stage,
                error: Arc::clone(&source),
            });
            PipelineError { stage, source }
        })
    }

    /// [`Pipeline::run`] without events.
    ///
    /// # Errors
    /// As [`Pipeline::run`].
    pub fn run_quiet(&mut self, until: Stage) -> Result<(), PipelineError> {
        self.run(until, &AtomicBool::new(false), &mut |_| {})
    }
}

/// What every stage step shares.
struct Ctx<'a> {
    cancel: &'a AtomicBool,
    on_event: &'a mut dyn FnMut(Event),
    recomputed: &'a mut Vec<Stage>,
}

impl Ctx<'_> {
    /// Returns the cached result when its key matches, else computes and stores it.
    fn stage<T>(
        &mut self,
        stage: Stage,
        slot: &mut Slot<T>,
        key: Key,
        wrap: fn(Arc<T>) -> StageResult,
        compute: impl FnOnce() -> Result<T, StageError>,
    ) -> Result<Arc<T>, (Stage, StageError)> {
        if let Some((k, v)) = slot.as_ref()
            && *k == key
        {
            let v = v.clone();
            (self.on_event)(Event::Finished {
                stage,
                result: wrap(v.clone()),
                cached: true,
                seconds: 0.0,
            });
            return Ok(v);
        }
        if self.cancel.load(Ordering::Relaxed) {
            return Err((stage, StageError::Cancelled));
        }
        (self.on_event)(Event::Started { stage });
        let t = Instant::now();
        let value = compute().map_err(|e| match e {
            StageError::Generate(GenerateError::Cancelled)
            | StageError::Regions(RegionsError::Cancelled) => (stage, StageError::Cancelled),
            e => (stage, e),
        })?;
        let value = Arc::new(value);
        *slot = Some((key, value.clone()));
        self.recomputed.push(stage);
        (self.on_event)(Event::Finished {
            stage,
            result: wrap(value.clone()),
            cached: false,
            seconds: t.elapsed().as_secs_f64(),
        });
        Ok(value)
    }
}

/// The pipeline running on a worker thread: events arrive on a channel as each stage
/// finishes; [`Worker::cancel`] stops it at the next stage (or inside generation);
/// [`Worker::join`] gives the pipeline back with its cache.
#[derive(Debug)]
pub struct Worker {
    handle: JoinHandle<(Pipeline, Result<(), PipelineError>)>,
    events: Receiver<Event>,
    cancel: Arc<AtomicBool>,
}

impl Worker {
    /// Moves `pipeline` onto a new thread (named `pipeline`) and runs it up to `until`.
    ///
    /// # Panics
    /// When the OS refuses a thread, as `std::thread::spawn` does.
    #[must_use]
    pub fn spawn(mut pipeline: Pipeline, until: Stage) -> Self {
        let (tx, rx): (Sender<Event>, Receiver<Event>) = channel();
        let cancel = Arc::new(AtomicBool::new(false));
        let flag = cancel.clone();
        let run = move || {
            let r = pipeline.run(until, &flag, &mut |e| {
                // The receiver may be gone (the app closed); the run goes on regardless.
                let _ = tx.send(e);
            });
            (pipeline, r)
        };
        // As `std::thread::spawn` (which panics when the OS refuses a thread), with a name.
        #[allow(clippy::expect_used)]
        let handle = std::thread::Builder::new()
            .name("pipeline".into())
            .spawn(run)
            .expect("the OS refused to start the pipeline thread");
        Self {
            handle,
            events: rx,
            cancel,
        }
    }

    /// The event channel (poll with `try_recv` from a UI loop).
    #[must_use]
    pub fn events(&self) -> &Receiver<Event> {
        &self.events
    }

    /// Asks the run to stop.
    pub fn cancel(&self) {
        self.cancel.store(true, Ordering::Relaxed);
    }

    /// Whether the thread has finished.
    #[must_use]
    pub fn is_finished(&self) -> bool {
        self.handle.is_finished()
    }

    /// Waits for the run and returns the pipeline and its outcome.
    ///
    /// # Errors
    /// The run's [`PipelineError`]; a panic on the worker is reported as
    /// [`StageError::Invalid`] on the input stage (the pipeline is then lost, with `None`).
    pub fn join(self) -> (Option<Pipeline>, Result<(), PipelineError>) {
        match self.handle.join() {
            Ok((p, r)) => (Some(p), r),
            Err(_) => (
                None,
                Err(PipelineError {
                    stage: Stage::Input,
                    source: Arc::new(StageError::Invalid("the pipeline worker panicked".into())),
                }),
            ),
        }
    }
}
