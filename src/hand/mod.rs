//! Hand models and grasp vectors.
//!
//! A [`HandModel`] turns a de-normalised grasp vector into a posed hand in the object frame:
//! surface points with normals (for the metrics), solid pieces (for inside tests and the
//! physics test) and a triangle mesh (for rendering and export). Each model declares its
//! vector layout ([`VectorLayout`]: names, blocks and the bounds that normalise every
//! dimension to [-1, 1]).
//!
//! - [`shadow::ShadowHand`] (the default): the Shadow hand URDF through [`urdf::UrdfHand`];
//!   translation 3 + rotation 6D 6 + 22 finger joints (the `DexGraspNet` layout).
//! - [`mano::ManoHand`]: a MANO-format model (linear blend skinning) in the reference's
//!   61-dim layout. MANO cannot ship: `scripts/convert_mano.py` turns a user's
//!   `MANO_RIGHT.pkl` into the `.npz` that [`mano::ManoModel::load`] reads.
//!
//! Layouts, bounds and npz keys: `docs/hands.md`.

pub mod assets;
pub mod contacts;
pub mod export;
pub mod grasp_file;
pub mod layout;
pub mod mano;
pub mod rotation;
pub mod shadow;
pub mod urdf;

use std::path::PathBuf;

use parry3d::math::{Pose, Vector};
use parry3d::shape::SharedShape;

use crate::cloud::TriMesh;
use crate::cloud::io::IoError;

pub use grasp_file::GraspFile;
pub use layout::{Block, BlockKind, VectorLayout};

/// What went wrong loading or posing a hand.
#[derive(Debug, thiserror::Error)]
pub enum HandError {
    /// A file could not be read or parsed.
    #[error(transparent)]
    Io(#[from] IoError),
    /// The URDF could not be parsed.
    #[error("{path}: URDF: {detail}")]
    Urdf {
        /// The URDF file.
        path: PathBuf,
        /// What the parser said.
        detail: String,
    },
    /// A model file parsed but breaks a precondition (names the file and what).
    #[error("{path}: {detail}")]
    Invalid {
        /// The model file.
        path: PathBuf,
        /// The precondition that failed.
        detail: String,
    },
    /// A grasp vector of the wrong length.
    #[error("grasp vector has {got} values, the {hand} hand's layout has {expected}")]
    VectorLength {
        /// The hand's name.
        hand: String,
        /// The layout's dimension.
        expected: usize,
        /// The vector's length.
        got: usize,
    },
    /// A grasp vector with a NaN or infinite value.
    #[error("grasp vector value {index} ({name}) is not finite")]
    NotFinite {
        /// Index into the vector.
        index: usize,
        /// The dimension's name.
        name: String,
    },
    /// A bundled asset was not found by the lookup of [`assets::find`].
    #[error("asset {relative:?} not found (looked in: {searched})")]
    AssetNotFound {
        /// The path below `assets/`.
        relative: String,
        /// The folders searched, in order.
        searched: String,
    },
}

/// A posed hand's surface samples in the object frame.
#[derive(Debug, Clone, Default)]
pub struct HandSurface {
    /// Points (metres, object frame).
    pub points: Vec<[f32; 3]>,
    /// Outward unit normals, one per point.
    pub normals: Vec<[f32; 3]>,
    /// The part (link or finger) each point belongs to, an index into [`HandModel::part_names`].
    pub part: Vec<u32>,
}

/// A convex (or closed triangle-mesh) piece of the posed hand, in the object frame.
#[derive(Clone)]
pub struct SolidPiece {
    /// Where the shape sits.
    pub pose: Pose,
    /// The shape: a convex polyhedron for URDF hands, a closed triangle mesh with
    /// pseudo-normals for MANO.
    pub shape: SharedShape,
    /// The part it belongs to (index into [`HandModel::part_names`]).
    pub part: u32,
}

impl std::fmt::Debug for SolidPiece {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("SolidPiece")
            .field("pose", &self.pose)
            .field("shape", &self.shape.shape_type())
            .field("part", &self.part)
            .finish()
    }
}

/// A hand that poses itself from a grasp vector.
///
/// Every method takes the **de-normalised** vector (physical units: metres, radians);
/// [`VectorLayout::normalise`] and [`VectorLayout::denormalise`] convert.
pub trait HandModel: Send + Sync {
    /// Short name (`shadow`, `mano`).
    fn name(&self) -> &'static str;
    /// The grasp vector's layout and bounds.
    fn layout(&self) -> &VectorLayout;
    /// Part names (links or fingers), indexed by [`HandSurface::part`].
    fn part_names(&self) -> &[String];
    /// A neutral vector: the hand at the origin, identity rotation, joints at rest.
    fn rest_vector(&self) -> Vec<f32>;
    /// The frame the translation and rotation blocks place (palm or wrist), object frame.
    ///
    /// # Errors
    /// A vector of the wrong length or with non-finite values.
    fn base_pose(&self, x: &[f32]) -> Result<Pose, HandError>;
    /// Surface samples of the posed hand.
    ///
    /// # Errors
    /// A vector of the wrong length or with non-finite values.
    fn surface(&self, x: &[f32]) -> Result<HandSurface, HandError>;
    /// Solid pieces of the posed hand (inside tests, penetration volume, physics).
    ///
    /// # Errors
    /// A vector of the wrong length or with non-finite values.
    fn solid_pieces(&self, x: &[f32]) -> Result<Vec<SolidPiece>, HandError>;
    /// The posed hand as one triangle mesh with a part per link or finger.
    ///
    /// # Errors
    /// A vector of the wrong length or with non-finite values.
    fn posed_mesh(&self, x: &[f32]) -> Result<TriMesh, HandError>;
}

/// Checks a vector against a layout: length and finiteness.
///
/// # Errors
/// [`HandError::VectorLength`] or [`HandError::NotFinite`].
pub fn check_vector(hand: &str, layout: &VectorLayout, x: &[f32]) -> Result<(), HandError> {
    if x.len() != layout.dims() {
        return Err(HandError::VectorLength {
            hand: hand.to_owned(),
            expected: layout.dims(),
            got: x.len(),
        });
    }
    if let Some(index) = x.iter().position(|v| !v.is_finite()) {
        return Err(HandError::NotFinite {
            index,
            name: layout.names[index].clone(),
        });
    }
    Ok(())
}

/// `[f32; 3]` → parry vector.
pub(crate) fn v3(p: [f32; 3]) -> Vector {
    Vector::new(p[0], p[1], p[2])
}

/// Parry vector → `[f32; 3]`.
pub(crate) fn a3(v: Vector) -> [f32; 3] {
    [v.x, v.y, v.z]
}

/// A random pose: every [`BlockKind::Joints`] dimension uniform within its bounds, the rest
/// as in [`HandModel::rest_vector`]. Deterministic for a seed.
#[must_use]
pub fn random_vector(hand: &dyn HandModel, seed: u64) -> Vec<f32> {
    use rand::{RngExt, SeedableRng};
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let layout = hand.layout();
    let mut x = hand.rest_vector();
    for b in layout.blocks.iter().filter(|b| b.kind == BlockKind::Joints) {
        let bounds = layout.lower.iter().zip(&layout.upper);
        for (v, (&lo, &hi)) in x.iter_mut().zip(bounds).take(b.end).skip(b.start) {
            if lo.is_finite() && hi.is_finite() && hi > lo {
                *v = rng.random_range(lo..hi);
            }
        }
    }
    x
}

/// Loads a hand by its command-line name: `shadow` (the bundled Shadow hand) or
/// `mano:FILE.npz`.
///
/// # Errors
/// An unknown name, or the model cannot be loaded.
pub fn load_hand(spec: &str) -> Result<Box<dyn HandModel>, HandError> {
    if spec == "shadow" {
        return Ok(Box::new(shadow::ShadowHand::load_default()?));
    }
    if let Some(file) = spec.strip_prefix("mano:") {
        return Ok(Box::new(mano::ManoHand::load(std::path::Path::new(file))?));
    }
    Err(HandError::Invalid {
        path: PathBuf::from(spec),
        detail: "unknown hand: use `shadow` or `mano:FILE.npz`".into(),
    })
}

#[cfg(test)]
#[allow(
    clippy::expect_used,
    clippy::unwrap_used,
    clippy::erasing_op,
    clippy::identity_op
)]
mod tests;
