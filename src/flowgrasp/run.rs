//! The grasp stage as one call, shared by `tosc grasp`, `tosc run --grasps` and the app's
//! Grasp panel: FlowGrasp's K grasps on a shape with its task region, each evaluated
//! against the object (the ground-truth mesh when known, else the shape as oriented
//! points), with the hand points in contact and inside highlighted.

use serde::Serialize;

use super::{Flow, FlowGrasp, FlowGraspError, SampleParams, UpFrame};
use crate::grasp::{
    Diversity, GraspError, GraspMetrics, MetricParams, ObjectShape, PhysicsObject, PhysicsParams,
    Summary, diversity, evaluate, simulate_displacement, six_direction_test, summarise,
};
use crate::hand::{HandError, HandModel};

/// What went wrong in the grasp stage.
#[derive(Debug, thiserror::Error)]
pub enum GraspStageError {
    /// The model could not run.
    #[error(transparent)]
    Flow(#[from] FlowGraspError),
    /// A grasp could not be evaluated.
    #[error(transparent)]
    Metrics(#[from] GraspError),
    /// A grasp could not be posed.
    #[error(transparent)]
    Hand(#[from] HandError),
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

/// `FlowGrasp`'s grasps on one shape, evaluated.
#[derive(Debug, Clone)]
pub struct GraspSet {
    /// The sampled flow: every ODE state of every grasp.
    pub flow: Flow,
    /// The final grasps with their metrics, in sampling order.
    pub grasps: Vec<EvaluatedGrasp>,
    /// Means and rates over the grasps.
    pub summary: Summary,
    /// How different the grasps are.
    pub diversity: Diversity,
}

/// What the grasps are for.
#[derive(Debug, Clone, Copy)]
pub struct GraspTarget<'a> {
    /// The shape FlowGrasp sees (metres, object frame).
    pub shape: &'a [[f32; 3]],
    /// Its task mask, one flag per point.
    pub mask: &'a [bool],
    /// The task text's embedding.
    pub text: &'a [f32],
    /// What the metrics measure against (the ground-truth mesh when known, else the shape).
    pub object: &'a ObjectShape,
    /// The shape's frame: the shipped model knows objects standing along +y, so a shape
    /// with another up axis is turned into the model's frame to encode it and its grasps
    /// are turned back ([`UpFrame`]).
    pub frame: UpFrame,
}

/// Samples `params.k` grasps for a target and evaluates them against its object.
///
/// # Errors
/// The model fails or rejects the input; a grasp cannot be evaluated.
pub fn sample_and_evaluate(
    model: &FlowGrasp,
    hand: &dyn HandModel,
    target: &GraspTarget<'_>,
    params: &SampleParams,
    metrics: &MetricParams,
    physics: Option<(&PhysicsObject, &PhysicsParams)>,
) -> Result<GraspSet, GraspStageError> {
    let cond = model.encode_in(target.frame, target.shape, target.mask, target.text)?;
    let flow = model.sample(&cond, params)?.in_frame(target.frame);
    let grasps = evaluate_grasps(
        hand,
        target.object,
        &flow.grasps,
        GraspOrigin::FlowGrasp,
        metrics,
        physics,
    )?;
    let all: Vec<GraspMetrics> = grasps.iter().map(|g| g.metrics.clone()).collect();
    let summary = summarise(&all);
    let diversity = diversity(hand, &flow.grasps)?;
    Ok(GraspSet {
        flow,
        grasps,
        summary,
        diversity,
    })
}
