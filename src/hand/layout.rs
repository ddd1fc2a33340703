//! Grasp-vector layouts: dimension names, blocks and per-dimension bounds.
//!
//! Normalisation is the reference's min-max map, `x_n = 2 (x − lower) / (upper − lower) − 1`,
//! per dimension; values outside the bounds map outside [-1, 1] (extrapolated, not clamped).

use serde::Serialize;

/// What a block of the vector holds.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum BlockKind {
    /// Position of the base frame in the object frame, metres.
    Translation,
    /// Base rotation as the 6D representation (two rotation-matrix columns).
    Rotation6d,
    /// Base rotation as an axis-angle vector, radians.
    AxisAngle,
    /// Joint angles, radians (URDF joints or MANO axis-angle triples).
    Joints,
    /// Shape coefficients (MANO betas), unitless.
    Shape,
}

/// A contiguous run of dimensions.
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
pub struct Block {
    /// Name (as in `grasp_normalization.json` for MANO).
    pub name: String,
    /// What it holds.
    pub kind: BlockKind,
    /// First index.
    pub start: usize,
    /// One past the last index.
    pub end: usize,
}

/// A hand's grasp-vector layout.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct VectorLayout {
    /// One name per dimension.
    pub names: Vec<String>,
    /// Blocks, in order, covering every dimension.
    pub blocks: Vec<Block>,
    /// Lower bound per dimension (physical units).
    pub lower: Vec<f32>,
    /// Upper bound per dimension (physical units), `> lower`.
    pub upper: Vec<f32>,
}

impl VectorLayout {
    /// Number of dimensions.
    #[must_use]
    pub fn dims(&self) -> usize {
        self.names.len()
    }

    /// The first block of a kind.
    #[must_use]
    pub fn block(&self, kind: BlockKind) -> Option<&Block> {
        self.blocks.iter().find(|b| b.kind == kind)
    }

    /// Physical → normalised, per dimension (extrapolates outside the bounds).
    #[must_use]
    pub fn normalise(&self, x: &[f32]) -> Vec<f32> {
        x.iter()
            .zip(self.lower.iter().zip(&self.upper))
            .map(|(&v, (&lo, &hi))| 2.0 * (v - lo) / (hi - lo) - 1.0)
            .collect()
    }

    /// Normalised → physical, the inverse of [`Self::normalise`].
    #[must_use]
    pub fn denormalise(&self, xn: &[f32]) -> Vec<f32> {
        xn.iter()
            .zip(self.lower.iter().zip(&self.upper))
            .map(|(&v, (&lo, &hi))| lo + (v + 1.0) * 0.5 * (hi - lo))
            .collect()
    }

    /// Clamps every [`BlockKind::Joints`] dimension into its bounds (the joint limits for
    /// URDF hands); other blocks are left alone.
    #[must_use]
    pub fn clamp_joints(&self, x: &[f32]) -> Vec<f32> {
        let mut out = x.to_vec();
        for b in self.blocks.iter().filter(|b| b.kind == BlockKind::Joints) {
            for i in b.start..b.end.min(out.len()) {
                out[i] = out[i].clamp(self.lower[i], self.upper[i]);
            }
        }
        out
    }
}
