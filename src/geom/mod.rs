//! Geometry kernels: neighbour search, sampling, Hidden Point Removal and the viewpoint
//! search, depth rendering, scale-aware ICP (the paper's Eq. 1) and completion metrics.

pub mod camera;
pub mod depth;
pub mod hpr;
pub mod icp;
pub mod kdtree;
pub mod metrics;
pub mod normals;
pub mod pca;
pub mod sampling;
pub mod spacing;
pub mod umeyama;
pub mod viewpoint;

/// Preconditions shared by the kernels.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum GeomError {
    /// The input has fewer points than the operation needs.
    #[error("{what} needs at least {needed} points, got {got}")]
    TooFewPoints {
        /// The operation.
        what: &'static str,
        /// The minimum.
        needed: usize,
        /// What was given.
        got: usize,
    },
    /// The points do not span 3D (all on a plane or a line, or coincident).
    #[error("{what}: the points are degenerate ({detail})")]
    Degenerate {
        /// The operation.
        what: &'static str,
        /// Which degeneracy.
        detail: String,
    },
    /// A mesh with no area to sample or hit.
    #[error("the mesh has zero surface area")]
    ZeroArea,
    /// A parameter outside its domain.
    #[error("invalid parameter {name}: {detail}")]
    InvalidParameter {
        /// Parameter name.
        name: &'static str,
        /// Why it is invalid.
        detail: String,
    },
}
