//! Stage 9: K dexterous grasps on the restored shape (the paper's FlowGrasp), each measured
//! against the object: the ground-truth mesh when one is given, else the shape itself as
//! oriented points.
//!
//! The model is a plug-in ([`GraspModel`]) as the DAE is for stages 7–8; the shipped
//! `FlowGrasp` pair implements it through [`FlowGraspModel`], which also owns the hand its
//! vectors pose. Without a model the stage fails with [`StageError::NoGraspModel`] and every
//! earlier result stands.
//!
//! Everything that grasps a shape goes through [`grasp`] with one [`GraspTarget`]: the
//! pipeline builds it from stage 8's restored cloud and its `task` mask
//! ([`GraspTarget::restored`]); `tosc grasp` and the app's Grasp panel build it from a cloud
//! or mesh and its mask.
//!
//! **Up axis.** The shipped model knows objects standing along +y (`flowgrasp::frame`): the
//! shape is turned into that frame to encode it and the grasps are turned back. The up axis
//! is [`GraspParams::up`] when given, else the fitted prior's up (its template's +y in the
//! observation's frame), else gravity from the scan's camera file, a table under the
//! object, or the shape's own resting face ([`super::up`]); [`GraspOutput::up_source`]
//! says which.

use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Instant;

use serde::{Deserialize, Serialize};

use super::{RestoreOutput, StageError};
use crate::base::{Key, key_of};
use crate::cloud::{Attribute, PointCloud, TriMesh};
use crate::flowgrasp::text::BUILTIN_ENCODER;
use crate::flowgrasp::{
    Condition, Flow, FlowGrasp, FlowGraspError, FlowGraspInfo, SampleParams, Solver, TextEncoder,
    UpFrame,
};
use crate::generate::GenerateOutput;
use crate::generate::prior::FittedPrior;
use crate::grasp::refine::{RefineAgainst, RefineParams, refine};
use crate::grasp::synth::{SynthParams, synthesise};
use crate::grasp::{
    Diversity, GraspError, GraspMetrics, MetricParams, ObjectShape, PhysicsObject, PhysicsParams,
    Summary, diversity, evaluate, simulate_displacement, six_direction_test, summarise,
};
use crate::hand::shadow::ShadowHand;
use crate::hand::{HandError, HandModel, load_hand};
use crate::models::{Backend, ModelError};

/// Parameters of stage 9; each has a documented default.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct GraspParams {
    /// Grasps K, drawn as one batch (default 20).
    pub k: usize,
    /// ODE steps from noise (t = 0) to grasps (t = 1) (default 10).
    pub steps: usize,
    /// ODE integrator (default Euler, the reference's).
    pub solver: Solver,
    /// Seed of the noise (default 0).
    pub seed: u64,
    /// The shape's up axis (object frame, any length); `None` (default): found
    /// ([`super::up::find_up`]: the fitted prior's up, gravity, a table, the shape).
    pub up: Option<[f32; 3]>,
    /// Also run the optimisation baseline (the `DexGraspNet`-style synthesiser, K grasps; seconds
    /// per grasp; needs the Shadow hand). Default off.
    pub synthesiser: bool,
    /// Also run the simulated tests (displacement under gravity, six directions). Default
    /// off.
    pub physics: bool,
    /// Contact threshold and penetration lattice of the metrics.
    pub metrics: MetricParams,
    /// The refinement of the sampled grasps against the object (on by default, 30
    /// iterations; `iterations: 0` turns it off). The Shadow hand only: another hand's grasps
    /// are left as sampled, with a warning.
    pub refine: RefineParams,
}

impl Default for GraspParams {
    fn default() -> Self {
        let s = SampleParams::default();
        Self {
            k: s.k,
            steps: s.steps,
            solver: s.solver,
            seed: s.seed,
            up: None,
            synthesiser: false,
            physics: false,
            metrics: MetricParams::default(),
            refine: RefineParams::default(),
        }
    }
}

impl GraspParams {
    /// What the sampler takes.
    #[must_use]
    pub fn sample(&self) -> SampleParams {
        SampleParams {
            k: self.k,
            steps: self.steps,
            solver: self.solver,
            seed: self.seed,
        }
    }

    /// Sets K, steps, solver and seed from the sampler's parameters.
    pub fn set_sample(&mut self, s: &SampleParams) {
        self.k = s.k;
        self.steps = s.steps;
        self.solver = s.solver;
        self.seed = s.seed;
    }
}

/// Why the grasp stage failed (beside a parameter or a missing model).
#[derive(Debug, thiserror::Error)]
pub enum GraspStageError {
    /// The model could not load or run.
    #[error(transparent)]
    Flow(#[from] FlowGraspError),
    /// A model file breaks its contract.
    #[error(transparent)]
    Model(#[from] ModelError),
    /// A grasp could not be evaluated, or the object cannot be measured against.
    #[error(transparent)]
    Metrics(#[from] GraspError),
    /// The hand could not load or pose a grasp.
    #[error(transparent)]
    Hand(#[from] HandError),
}

/// A model that samples grasps for a shape (`FlowGrasp`).
pub trait GraspModel: Send + Sync {
    /// A name that identifies the model and its weights (part of the cache key).
    fn name(&self) -> String;

    /// The hand its vectors pose.
    fn hand(&self) -> Arc<dyn HandModel>;

    /// The Shadow hand, when that is the hand (the synthesiser's kinematics are its).
    fn shadow(&self) -> Option<&ShadowHand> {
        None
    }

    /// The task text's embedding, by the encoder the model was trained on.
    ///
    /// # Errors
    /// The encoder is not the model's, or fails.
    fn embed_text(&self, task: &str) -> Result<Vec<f32>, StageError>;

    /// Encodes a shape (object frame) turned into the model's frame by `frame`.
    ///
    /// # Errors
    /// The model rejects the input or fails.
    fn encode(
        &self,
        frame: UpFrame,
        shape: &[[f32; 3]],
        mask: &[bool],
        text: &[f32],
    ) -> Result<Condition, StageError>;

    /// Samples `params.k` grasps for a condition (the flow in the model's frame).
    ///
    /// # Errors
    /// As [`GraspModel::encode`].
    fn sample(&self, cond: &Condition, params: &SampleParams) -> Result<Flow, StageError>;
}

/// Where a `FlowGrasp` model, its hand and its text encoder come from.
#[derive(Debug, Clone, PartialEq)]
pub struct GraspModelSpec {
    /// A folder with both ONNX files, or the encoder file; `None`: the shipped model.
    pub model: Option<PathBuf>,
    /// `shadow` (bundled) or `mano:FILE.npz`; the model must be trained for it.
    pub hand: String,
    /// The ONNX backend.
    pub backend: Backend,
    /// A user ONNX text encoder and its vocabulary (`docs/models.md`); `None`: the built-in
    /// encoder.
    pub text_encoder: Option<(PathBuf, PathBuf)>,
}

impl Default for GraspModelSpec {
    fn default() -> Self {
        Self {
            model: None,
            hand: "shadow".to_owned(),
            backend: Backend::default(),
            text_encoder: None,
        }
    }
}

/// `FlowGrasp` with its hand and text encoder: the [`GraspModel`] every front end loads.
pub struct FlowGraspModel {
    model: FlowGrasp,
    hand: Arc<dyn HandModel>,
    shadow: Option<Arc<ShadowHand>>,
    text_encoder: Option<TextEncoder>,
    spec: GraspModelSpec,
}

impl std::fmt::Debug for FlowGraspModel {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("FlowGraspModel")
            .field("model", &self.model.info().encoder)
            .field("hand", &self.hand.name())
            .finish_non_exhaustive()
    }
}

impl FlowGraspModel {
    /// Loads the hand, the model (checked against the hand) and the text encoder of `spec`.
    ///
    /// # Errors
    /// [`GraspStageError`] naming the file and what is wrong.
    pub fn load(spec: &GraspModelSpec) -> Result<Self, GraspStageError> {
        let (hand, shadow): (Arc<dyn HandModel>, _) = if spec.hand == "shadow" {
            let s = Arc::new(ShadowHand::load_default()?);
            (s.clone(), Some(s))
        } else {
            (Arc::from(load_hand(&spec.hand)?), None)
        };
        Self::with_hand(spec, hand, shadow)
    }

    /// As [`FlowGraspModel::load`], reusing a loaded hand (`shadow`: the same hand, when it
    /// is the Shadow hand).
    ///
    /// # Errors
    /// As [`FlowGraspModel::load`].
    pub fn with_hand(
        spec: &GraspModelSpec,
        hand: Arc<dyn HandModel>,
        shadow: Option<Arc<ShadowHand>>,
    ) -> Result<Self, GraspStageError> {
        let path = match &spec.model {
            Some(p) => p.clone(),
            None => FlowGrasp::default_path()?,
        };
        let model = FlowGrasp::load(&path, &spec.backend, hand.as_ref())?;
        let text_encoder = match &spec.text_encoder {
            Some((m, t)) => Some(TextEncoder::load(m, t, &spec.backend)?),
            None => None,
        };
        Ok(Self {
            model,
            hand,
            shadow,
            text_encoder,
            spec: spec.clone(),
        })
    }

    /// What the model declares.
    #[must_use]
    pub fn info(&self) -> &FlowGraspInfo {
        self.model.info()
    }

    /// The model itself.
    #[must_use]
    pub fn flowgrasp(&self) -> &FlowGrasp {
        &self.model
    }

    /// The spec it was loaded from.
    #[must_use]
    pub fn spec(&self) -> &GraspModelSpec {
        &self.spec
    }

    /// The text encoder's name (`builtin-hash-v1` or the user encoder's).
    #[must_use]
    pub fn text_encoder_name(&self) -> &str {
        self.text_encoder
            .as_ref()
            .map_or(BUILTIN_ENCODER, TextEncoder::name)
    }

    /// The loaded Shadow hand, when that is the hand.
    #[must_use]
    pub fn shadow_hand(&self) -> Option<&Arc<ShadowHand>> {
        self.shadow.as_ref()
    }
}

fn flow_error(e: FlowGraspError) -> StageError {
    StageError::Grasp(GraspStageError::Flow(e))
}

impl GraspModel for FlowGraspModel {
    fn name(&self) -> String {
        let info = self.model.info();
        let file = info
            .encoder
            .file_name()
            .map_or_else(String::new, |f| f.to_string_lossy().into_owned());
        format!(
            "flowgrasp:{file}@{}/{}/{}",
            info.digest,
            self.hand.name(),
            self.text_encoder_name()
        )
    }

    fn hand(&self) -> Arc<dyn HandModel> {
        Arc::clone(&self.hand)
    }

    fn shadow(&self) -> Option<&ShadowHand> {
        self.shadow.as_deref()
    }

    fn embed_text(&self, task: &str) -> Result<Vec<f32>, StageError> {
        self.model
            .embed_text(task, self.text_encoder.as_ref())
            .map_err(flow_error)
    }

    fn encode(
        &self,
        frame: UpFrame,
        shape: &[[f32; 3]],
        mask: &[bool],
        text: &[f32],
    ) -> Result<Condition, StageError> {
        self.model
            .encode_in(frame, shape, mask, text)
            .map_err(flow_error)
    }

    fn sample(&self, cond: &Condition, params: &SampleParams) -> Result<Flow, StageError> {
        self.model.sample(cond, params).map_err(flow_error)
    }
}

/// The ground-truth object the metrics measure against, prepared once (vertex-merged,
/// pseudo-normals, volume) and named by a digest of its geometry for the cache key.
pub struct GraspObject {
    /// The mesh (object frame, metres).
    pub mesh: Arc<TriMesh>,
    /// Its measuring structures.
    pub shape: Arc<ObjectShape>,
    /// The file (or other name) it came from.
    pub name: String,
    digest: Key,
}

impl std::fmt::Debug for GraspObject {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("GraspObject")
            .field("name", &self.name)
            .field("vertices", &self.mesh.vertices.len())
            .finish_non_exhaustive()
    }
}

impl GraspObject {
    /// Prepares `mesh` as the object.
    ///
    /// # Errors
    /// [`GraspError`] when the mesh cannot be measured against (no faces, not closed).
    pub fn new(mesh: TriMesh, name: impl Into<String>) -> Result<Self, GraspError> {
        let shape = ObjectShape::from_mesh(&mesh)?;
        let digest = key_of(&[
            bytemuck::cast_slice(&mesh.vertices),
            bytemuck::cast_slice(&mesh.faces),
        ]);
        Ok(Self {
            mesh: Arc::new(mesh),
            shape: Arc::new(shape),
            name: name.into(),
            digest,
        })
    }

    /// The digest of its vertices and faces.
    #[must_use]
    pub fn digest(&self) -> &Key {
        &self.digest
    }
}

/// What a grasp run is for: the shape `FlowGrasp` sees, its task region and text, and what
/// the metrics measure against.
#[derive(Clone, Copy)]
pub struct GraspTarget<'a> {
    /// The shape (object frame, metres).
    pub shape: &'a PointCloud,
    /// Its task region, one flag per point.
    pub mask: &'a [bool],
    /// Task text G.
    pub task: &'a str,
    /// The fitted prior's up axis, when the shape comes from the pipeline.
    pub prior_up: Option<[f32; 3]>,
    /// Gravity's up from the scan's camera file, when known.
    pub gravity_up: Option<[f32; 3]>,
    /// The shape model that finds the up axis from the shape's resting faces when nothing
    /// else gives it ([`super::up::shape_up`]); `None`: +y then.
    pub up_model: Option<&'a dyn super::ShapeModel>,
    /// The ground-truth object; `None`: the shape as oriented points.
    pub object: Option<&'a GraspObject>,
}

impl std::fmt::Debug for GraspTarget<'_> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("GraspTarget")
            .field("points", &self.shape.len())
            .field("task", &self.task)
            .field("prior_up", &self.prior_up)
            .field("gravity_up", &self.gravity_up)
            .field("up_model", &self.up_model.map(super::ShapeModel::name))
            .field("object", &self.object.is_some())
            .finish_non_exhaustive()
    }
}

impl<'a> GraspTarget<'a> {
    /// Stage 8's restored shape with `mask` (its [`task_mask`]), stage 3's prior up axis
    /// and the pipeline's shape model for a shape without a prior.
    #[must_use]
    pub fn restored(
        restored: &'a RestoreOutput,
        generated: Option<&GenerateOutput>,
        mask: &'a [bool],
        task: &'a str,
        object: Option<&'a GraspObject>,
        up_model: Option<&'a dyn super::ShapeModel>,
    ) -> Self {
        Self {
            shape: &restored.restored,
            mask,
            task,
            prior_up: generated
                .and_then(|g| g.prior.as_ref())
                .map(FittedPrior::up),
            gravity_up: None,
            up_model,
            object,
        }
    }
}

/// A cloud's `task` mask when it has one of its length, else every point.
#[must_use]
pub fn task_mask(cloud: &PointCloud) -> Vec<bool> {
    match cloud.attributes.get(crate::cloud::TASK) {
        Some(Attribute::Mask(m)) if m.len() == cloud.len() => m.clone(),
        _ => vec![true; cloud.len()],
    }
}

pub use super::up::UpSource;

/// What the metrics measured against.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum ObjectKind {
    /// The ground-truth mesh.
    Mesh,
    /// The shape's own points, with estimated normals.
    Cloud,
}

/// Where a grasp came from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum GraspOrigin {
    /// Sampled by `FlowGrasp`.
    FlowGrasp,
    /// Optimised by the synthesiser (the baseline).
    Synthesiser,
}

/// One grasp with its metrics.
#[derive(Debug, Clone, Serialize)]
pub struct EvaluatedGrasp {
    /// Who made it.
    pub origin: GraspOrigin,
    /// Its index among its origin's grasps.
    pub index: usize,
    /// The grasp vector, physical units (metres, radians), object frame.
    pub vector: Vec<f32>,
    /// Its metrics (units in the names).
    pub metrics: GraspMetrics,
    /// Hand surface points within the contact threshold of the surface (outside it).
    #[serde(skip)]
    pub contact_points: Vec<[f32; 3]>,
    /// Hand surface points inside the object.
    #[serde(skip)]
    pub penetrating_points: Vec<[f32; 3]>,
}

/// What the refinement did to a run's grasps.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct RefineReport {
    /// Iterations per grasp.
    pub iterations: usize,
    /// What it refined against: `mesh` (the given object) or `cloud` (the shape's points).
    pub against: ObjectKind,
    /// The refinement energy (`grasp::refine`), mean over the grasps, as sampled.
    pub energy_before: f32,
    /// The same after the last iteration.
    pub energy_after: f32,
}

/// Stage 9's result. Its JSON (what a session fingerprints) holds the grasps and their
/// metrics; the flow, the hand, the shape and the timings ride along for the views.
#[derive(Clone, Serialize)]
pub struct GraspOutput {
    /// The model that sampled ([`GraspModel::name`]).
    pub model: String,
    /// The hand the vectors pose.
    pub hand_name: String,
    /// The up axis the grasps were sampled in (object frame, unit).
    pub up: [f32; 3],
    /// Where it came from.
    pub up_source: UpSource,
    /// The shape's bounding-box centre in the model's frame (the flow's translations are
    /// relative to it).
    pub centre: [f32; 3],
    /// What the metrics measured against.
    pub against: ObjectKind,
    /// The object's volume, cm³.
    pub object_volume_cm3: f32,
    /// Points in the task region.
    pub task_points: usize,
    /// Every grasp with its metrics: `FlowGrasp`'s in sampling order, then the
    /// synthesiser's.
    pub grasps: Vec<EvaluatedGrasp>,
    /// `FlowGrasp`'s summary.
    pub summary: Summary,
    /// How different `FlowGrasp`'s grasps are.
    pub diversity: Diversity,
    /// The physics parameters, when the simulated tests ran.
    pub physics: Option<PhysicsParams>,
    /// What the refinement did (`None`: it did not run).
    pub refinement: Option<RefineReport>,
    /// The sampled flow: every ODE state of every grasp (model frame, normalised), the
    /// refinement's iterates and the final grasps (object frame).
    #[serde(skip)]
    pub flow: Flow,
    /// The hand.
    #[serde(skip)]
    pub hand: Arc<dyn HandModel>,
    /// The shape grasped, with its `task` mask.
    #[serde(skip)]
    pub shape: Arc<PointCloud>,
    /// The ground-truth mesh, when the metrics measured against one.
    #[serde(skip)]
    pub object: Option<Arc<TriMesh>>,
    /// Encoding time, ms.
    #[serde(skip)]
    pub encode_ms: f64,
    /// Sampling time, ms.
    #[serde(skip)]
    pub sample_ms: f64,
    /// Refinement time, ms (0 when it did not run).
    #[serde(skip)]
    pub refine_ms: f64,
}

impl std::fmt::Debug for GraspOutput {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("GraspOutput")
            .field("model", &self.model)
            .field("grasps", &self.grasps.len())
            .field("summary", &self.summary)
            .finish_non_exhaustive()
    }
}

impl GraspOutput {
    /// `FlowGrasp`'s grasps' metrics, in sampling order.
    #[must_use]
    pub fn flow_metrics(&self) -> Vec<GraspMetrics> {
        self.grasps
            .iter()
            .filter(|g| g.origin == GraspOrigin::FlowGrasp)
            .map(|g| g.metrics.clone())
            .collect()
    }

    /// Writes `FlowGrasp`'s grasps as JSON (`{"hand", "normalised": false, "frame",
    /// "grasps": [[…]]}`, physical units, object frame), atomically: what
    /// [`crate::hand::GraspFile`] and `tosc grasp-metrics --grasps` read back.
    ///
    /// # Errors
    /// An [`IoError`](crate::cloud::io::IoError) naming `path`.
    pub fn write_json(&self, path: &Path) -> Result<(), crate::cloud::io::IoError> {
        let json = serde_json::json!({
            "hand": self.hand.name(),
            "normalised": false,
            "frame": "object, metres and radians",
            "grasps": self.flow.grasps,
        });
        crate::cloud::io::atomic_write(path, |w| {
            serde_json::to_writer_pretty(&mut *w, &json).map_err(std::io::Error::other)?;
            w.write_all(b"\n")
        })
    }
}

/// Evaluates grasp vectors (physical units) against an object: metrics, and the contact and
/// penetrating hand points; the physics tests when `physics` is given.
///
/// # Errors
/// A vector that does not fit the hand.
pub fn evaluate_grasps(
    hand: &dyn HandModel,
    object: &ObjectShape,
    vectors: &[Vec<f32>],
    origin: GraspOrigin,
    metrics: &MetricParams,
    physics: Option<(&PhysicsObject, &PhysicsParams)>,
) -> Result<Vec<EvaluatedGrasp>, GraspStageError> {
    use rayon::prelude::*;
    vectors
        .par_iter()
        .enumerate()
        .map(|(index, x)| {
            let (mut m, contacts) = evaluate(object, hand, x, metrics)?;
            if let Some((obj, p)) = physics {
                let pieces = hand.solid_pieces(x)?;
                m.displacement_cm = Some(simulate_displacement(obj, &pieces, p) * 100.0);
                m.six_direction = Some(six_direction_test(obj, &pieces, p));
            }
            let surface = hand.surface(x)?;
            let mut contact_points = Vec::new();
            let mut penetrating_points = Vec::new();
            for (p, &d) in surface.points.iter().zip(&contacts.signed_distance) {
                if d < 0.0 {
                    penetrating_points.push(*p);
                } else if d < metrics.contact_threshold {
                    contact_points.push(*p);
                }
            }
            Ok(EvaluatedGrasp {
                origin,
                index,
                vector: x.clone(),
                metrics: m,
                contact_points,
                penetrating_points,
            })
        })
        .collect()
}

/// The up frame of a run and where it came from ([`super::up::find_up`]).
///
/// # Errors
/// [`StageError::Invalid`] for a zero or non-finite [`GraspParams::up`], prior or gravity
/// axis; the shape model's errors.
pub fn up_frame(
    params: &GraspParams,
    target: &GraspTarget<'_>,
) -> Result<(UpFrame, UpSource), StageError> {
    let found = super::up::find_up(
        &target.shape.positions,
        &super::up::UpClues {
            given: params.up,
            prior: target.prior_up,
            gravity: target.gravity_up,
            model: target.up_model,
        },
    )?;
    let frame = UpFrame::from_up(found.up).ok_or_else(|| {
        StageError::Invalid(format!("the up axis {:?} is not a direction", found.up))
    })?;
    tracing::info!(source = found.source.describe(), up = ?found.up, "grasp up axis");
    Ok((frame, found.source))
}

/// Samples and evaluates `params.k` grasps for a target (stage 9, and `tosc grasp`).
///
/// # Errors
/// [`StageError::NoGraspModel`] without a model; [`StageError::Invalid`] for K or steps of
/// 0 or a mask of another length; the model's and the metrics' errors.
#[allow(clippy::too_many_lines)] // checks, the frame, sampling, metrics, the baseline, in order
pub fn grasp(
    model: Option<&dyn GraspModel>,
    target: &GraspTarget<'_>,
    params: &GraspParams,
) -> Result<GraspOutput, StageError> {
    let model = model.ok_or(StageError::NoGraspModel)?;
    if params.k == 0 || params.steps == 0 {
        return Err(StageError::Invalid(format!(
            "grasp.k and grasp.steps must be at least 1, got {} and {}",
            params.k, params.steps
        )));
    }
    let n = target.shape.len();
    if target.mask.len() != n {
        return Err(StageError::Invalid(format!(
            "the task mask has {} flags for a shape of {n} points",
            target.mask.len()
        )));
    }
    let (frame, up_source) = up_frame(params, target)?;
    let metrics_err = |e: GraspError| StageError::Grasp(GraspStageError::Metrics(e));
    let from_cloud;
    let object: &ObjectShape = if let Some(o) = target.object {
        &o.shape
    } else {
        from_cloud = ObjectShape::from_cloud(target.shape).map_err(metrics_err)?;
        &from_cloud
    };
    let hand = model.hand();
    let t0 = Instant::now();
    let text = model.embed_text(target.task)?;
    let cond = model.encode(frame, &target.shape.positions, target.mask, &text)?;
    let encode_ms = t0.elapsed().as_secs_f64() * 1e3;
    let t1 = Instant::now();
    let flow = model.sample(&cond, &params.sample())?.in_frame(frame);
    let sample_ms = t1.elapsed().as_secs_f64() * 1e3;
    let t2 = Instant::now();
    let shape_object;
    let refine_object = if params.refine.against == RefineAgainst::Shape && object.is_mesh() {
        shape_object = ObjectShape::from_cloud(target.shape).map_err(metrics_err)?;
        &shape_object
    } else {
        object
    };
    let (flow, refinement) = refine_flow(model, refine_object, flow, &params.refine)?;
    let refine_ms = t2.elapsed().as_secs_f64() * 1e3;
    let physics_params = PhysicsParams::default();
    let physics = if params.physics {
        Some(PhysicsObject::from_object(object).map_err(metrics_err)?)
    } else {
        None
    };
    let physics_arg = physics.as_ref().map(|p| (p, &physics_params));
    let stage_err = StageError::Grasp;
    let mut grasps = evaluate_grasps(
        hand.as_ref(),
        object,
        &flow.grasps,
        GraspOrigin::FlowGrasp,
        &params.metrics,
        physics_arg,
    )
    .map_err(stage_err)?;
    let all: Vec<GraspMetrics> = grasps.iter().map(|g| g.metrics.clone()).collect();
    let summary = summarise(&all);
    let diversity = diversity(hand.as_ref(), &flow.grasps).map_err(metrics_err)?;
    if params.synthesiser {
        let shadow = model.shadow().ok_or_else(|| {
            StageError::Invalid("the synthesiser poses the Shadow hand only".into())
        })?;
        let task_points: Vec<[f32; 3]> = target
            .shape
            .positions
            .iter()
            .zip(target.mask)
            .filter(|&(_, &m)| m)
            .map(|(p, _)| *p)
            .collect();
        let synth_params = SynthParams {
            seed: params.seed,
            ..SynthParams::default()
        };
        let vectors: Vec<Vec<f32>> = synthesise(shadow, object, &task_points, &synth_params)
            .map_err(metrics_err)?
            .into_iter()
            .take(params.k)
            .map(|g| g.vector)
            .collect();
        grasps.extend(
            evaluate_grasps(
                hand.as_ref(),
                object,
                &vectors,
                GraspOrigin::Synthesiser,
                &params.metrics,
                physics_arg,
            )
            .map_err(stage_err)?,
        );
    }
    let mut shape = target.shape.clone();
    shape.attributes.insert(
        crate::cloud::TASK.to_owned(),
        Attribute::Mask(target.mask.to_vec()),
    );
    Ok(GraspOutput {
        model: model.name(),
        hand_name: hand.name().to_owned(),
        up: frame.up(),
        up_source,
        centre: cond.centre,
        against: if object.is_mesh() {
            ObjectKind::Mesh
        } else {
            ObjectKind::Cloud
        },
        object_volume_cm3: object.volume() * 1e6,
        task_points: target.mask.iter().filter(|&&b| b).count(),
        grasps,
        summary,
        diversity,
        physics: physics.map(|_| physics_params),
        refinement,
        flow,
        hand,
        shape: Arc::new(shape),
        object: target.object.map(|o| Arc::clone(&o.mesh)),
        encode_ms,
        sample_ms,
        refine_ms,
    })
}

/// The flow with its grasps refined against `object` (`grasp::refine`), and the report;
/// unchanged when the refinement is off or the hand is not the Shadow hand (warned).
fn refine_flow(
    model: &dyn GraspModel,
    object: &ObjectShape,
    flow: Flow,
    params: &RefineParams,
) -> Result<(Flow, Option<RefineReport>), StageError> {
    if params.iterations == 0 {
        return Ok((flow, None));
    }
    let Some(shadow) = model.shadow() else {
        tracing::warn!("grasp refinement poses the Shadow hand only; the grasps stay as sampled");
        return Ok((flow, None));
    };
    let r = refine(shadow, object, &flow.grasps, params)
        .map_err(|e| StageError::Grasp(GraspStageError::Metrics(e)))?;
    #[allow(clippy::cast_precision_loss)] // K is small
    let mean =
        |e: Option<&Vec<f32>>| e.map_or(0.0, |e| e.iter().sum::<f32>() / e.len().max(1) as f32);
    let report = RefineReport {
        iterations: r.iterates.len(),
        against: if object.is_mesh() {
            ObjectKind::Mesh
        } else {
            ObjectKind::Cloud
        },
        energy_before: mean(r.energies.first()),
        energy_after: mean(r.energies.last()),
    };
    Ok((flow.with_refinement(r.iterates), Some(report)))
}

/// The object file a front end names, read (with `scale` applied) and prepared.
///
/// # Errors
/// The file's error, or [`GraspError`] for a mesh that cannot be measured against.
pub fn load_object(path: &Path, scale: f32) -> Result<GraspObject, StageError> {
    let mut mesh = crate::cloud::io::read_mesh(path)?;
    if (scale - 1.0).abs() > f32::EPSILON {
        mesh.scale(scale);
    }
    GraspObject::new(mesh, path.display().to_string())
        .map_err(|e| StageError::Grasp(GraspStageError::Metrics(e)))
}
