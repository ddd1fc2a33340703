//! The Shadow hand (the default hand): the URDF in `assets/hands/shadow/` rooted at its palm.
//!
//! Grasp vector, 31 dims (the `DexGraspNet` layout):
//! - 0..3 `translation`: the palm frame's origin in the object frame, metres, bounds
//!   [-0.25, 0.25] per axis ([`TRANSLATION_BOUND`]: the palm of a hand grasping an object
//!   up to ~0.3 m across stays within 0.25 m of its centre);
//! - 3..9 `rotation_6d`: the palm frame's rotation as its first two matrix columns
//!   ([`super::rotation`]), bounds [-1, 1] (unit-vector entries);
//! - 9..31 the 22 finger joints in URDF order (thumb 1–5, index 1–4, middle 1–4, ring 1–4,
//!   little 1–5), radians, bounds = the URDF joint limits.
//!
//! The two wrist joints (`forearm_joint`, `wrist_joint`) sit above the palm, so they stay at
//! zero and the forearm and wrist links are not part of the posed hand.

use std::path::Path;

use glam::Vec3;
use parry3d::math::Pose;

use super::layout::{Block, BlockKind, VectorLayout};
use super::urdf::{UrdfHand, UrdfOptions};
use super::{HandError, HandModel, HandSurface, SolidPiece, check_vector, rotation};
use crate::cloud::TriMesh;

/// The asset path of the URDF below `assets/`.
pub const SHADOW_URDF: &str = "hands/shadow/shadow_hand.urdf";
/// The link the grasp vector places.
pub const SHADOW_ROOT: &str = "palm";
/// Translation bound per axis, metres.
pub const TRANSLATION_BOUND: f32 = 0.25;

/// The Shadow hand as a [`HandModel`].
#[derive(Debug, Clone)]
pub struct ShadowHand {
    /// The kinematic model.
    pub urdf: UrdfHand,
    layout: VectorLayout,
    parts: Vec<String>,
}

impl ShadowHand {
    /// Loads the bundled hand (found by [`super::assets::find`]) with 2048 surface samples.
    ///
    /// # Errors
    /// The asset is missing or unreadable.
    pub fn load_default() -> Result<Self, HandError> {
        Self::load(&super::assets::find(SHADOW_URDF)?, &UrdfOptions::default())
    }

    /// Loads a Shadow-hand URDF rooted at its palm (`options.root` is overridden).
    ///
    /// # Errors
    /// The URDF or a mesh cannot be read, or it has no `palm` link.
    pub fn load(path: &Path, options: &UrdfOptions) -> Result<Self, HandError> {
        let options = UrdfOptions {
            root: Some(SHADOW_ROOT.into()),
            ..options.clone()
        };
        let urdf = UrdfHand::load(path, &options)?;
        Ok(Self::from_urdf(urdf))
    }

    /// Wraps a palm-rooted URDF hand: builds the layout from its actuated joints.
    #[must_use]
    pub fn from_urdf(urdf: UrdfHand) -> Self {
        let mut names: Vec<String> = ["tx", "ty", "tz"].map(String::from).into();
        names.extend(["r00", "r10", "r20", "r01", "r11", "r21"].map(String::from));
        let mut lower = vec![-TRANSLATION_BOUND; 3];
        let mut upper = vec![TRANSLATION_BOUND; 3];
        lower.extend([-1.0; 6]);
        upper.extend([1.0; 6]);
        for (name, (lo, hi)) in urdf.joint_names().into_iter().zip(urdf.limits()) {
            names.push(name);
            lower.push(lo);
            upper.push(hi);
        }
        let dims = names.len();
        let layout = VectorLayout {
            names,
            blocks: vec![
                block("translation", BlockKind::Translation, 0, 3),
                block("rotation_6d", BlockKind::Rotation6d, 3, 9),
                block("finger_joints", BlockKind::Joints, 9, dims),
            ],
            lower,
            upper,
        };
        let parts = urdf.links.iter().map(|l| l.name.clone()).collect();
        Self {
            urdf,
            layout,
            parts,
        }
    }

    /// Palm pose and joint vector of a grasp vector.
    ///
    /// # Errors
    /// A vector of the wrong length or with non-finite values.
    pub fn split(&self, x: &[f32]) -> Result<(Pose, Vec<f32>), HandError> {
        check_vector("shadow", &self.layout, x)?;
        let r: [f32; 6] = [x[3], x[4], x[5], x[6], x[7], x[8]];
        let pose = Pose::from_parts(Vec3::new(x[0], x[1], x[2]), rotation::from_6d(&r));
        Ok((pose, x[9..].to_vec()))
    }

    /// The grasp vector of a palm pose and joint vector.
    #[must_use]
    pub fn compose(&self, palm: &Pose, q: &[f32]) -> Vec<f32> {
        let mut x = palm.translation.to_array().to_vec();
        x.extend(rotation::to_6d(palm.rotation));
        x.extend_from_slice(q);
        x
    }

    /// Every link's pose for a grasp vector.
    ///
    /// # Errors
    /// A vector of the wrong length or with non-finite values.
    pub fn link_poses(&self, x: &[f32]) -> Result<Vec<Pose>, HandError> {
        let (palm, q) = self.split(x)?;
        Ok(self.urdf.link_poses(palm, &q))
    }
}

fn block(name: &str, kind: BlockKind, start: usize, end: usize) -> Block {
    Block {
        name: name.into(),
        kind,
        start,
        end,
    }
}

impl HandModel for ShadowHand {
    fn name(&self) -> &'static str {
        "shadow"
    }

    fn layout(&self) -> &VectorLayout {
        &self.layout
    }

    fn part_names(&self) -> &[String] {
        &self.parts
    }

    fn rest_vector(&self) -> Vec<f32> {
        self.compose(&Pose::IDENTITY, &vec![0.0; self.urdf.actuated.len()])
            .into_iter()
            .zip(self.layout.lower.iter().zip(&self.layout.upper))
            .enumerate()
            // Joints whose range excludes 0 rest at their nearest limit.
            .map(|(i, (v, (&lo, &hi)))| if i >= 9 { v.clamp(lo, hi) } else { v })
            .collect()
    }

    fn base_pose(&self, x: &[f32]) -> Result<Pose, HandError> {
        Ok(self.split(x)?.0)
    }

    fn surface(&self, x: &[f32]) -> Result<HandSurface, HandError> {
        Ok(self.urdf.posed_samples(&self.link_poses(x)?))
    }

    fn solid_pieces(&self, x: &[f32]) -> Result<Vec<SolidPiece>, HandError> {
        Ok(self.urdf.posed_pieces(&self.link_poses(x)?))
    }

    fn posed_mesh(&self, x: &[f32]) -> Result<TriMesh, HandError> {
        Ok(self.urdf.posed_mesh(&self.link_poses(x)?))
    }
}
