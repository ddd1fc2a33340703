//! Grasp evaluation: the paper's grasp metrics ([`metrics`]: penetration depth and volume,
//! contact ratio, diversity) against an [`object::ObjectShape`] (the ground-truth mesh when
//! known, else the shape as oriented points), and the reference's simulated tests
//! ([`physics`]: displacement under gravity, six-direction test) on rapier3d.
//!
//! Every output states its unit in its name (`_cm`, `_cm3`, `_percent`); inputs are metres.

pub mod cloud_solid;
pub mod metrics;
pub mod object;
pub mod physics;
pub mod refine;
mod sdf;
pub mod synth;

pub use metrics::{
    DepthMode, Diversity, GraspMetrics, MetricParams, PointContacts, Summary, diversity, evaluate,
    evaluate_with_physics, penetration_depth, penetration_volume, point_contacts, summarise,
};
pub use object::{ObjectShape, SurfaceQuery};
pub use physics::{
    PhysicsObject, PhysicsParams, SixDirection, simulate_displacement, six_direction_test,
};

use crate::hand::HandError;

/// What went wrong evaluating grasps.
#[derive(Debug, thiserror::Error)]
pub enum GraspError {
    /// The hand could not be posed.
    #[error(transparent)]
    Hand(#[from] HandError),
    /// The object has no faces or too few points.
    #[error("the object is empty (no faces, or fewer than 4 points)")]
    EmptyObject,
    /// The object mesh encloses no volume: open or inside-out.
    #[error(
        "the object mesh encloses volume {volume:.3e} m³: it must be closed and outward-facing"
    )]
    NotSolid {
        /// The signed volume found, m³.
        volume: f64,
    },
    /// The object's geometry could not be built.
    #[error("object geometry: {0}")]
    Mesh(String),
    /// A parameter out of range.
    #[error("invalid parameter: {0}")]
    InvalidParameter(String),
}

#[cfg(test)]
#[allow(clippy::expect_used, clippy::unwrap_used)]
mod tests;
