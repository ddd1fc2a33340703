//! The model's frame and the object's.
//!
//! The shipped `FlowGrasp` was trained on procedural objects standing along **+y** (every
//! training shape and its grasps were turned about y only; `training/flowgrasp/train.py`),
//! so it knows objects in any yaw but not lying on their side. A scan in another frame (the
//! README's z-up mug, say) is turned into the model's frame before encoding, and the grasps
//! are turned back: an [`UpFrame`] is that rotation, from the object's up axis. The up axis
//! comes from the user (`tosc grasp --up`) or from the category prior fitted by the
//! completion pipeline (its template's +y in the observation's frame).

use glam::{Quat, Vec3};

use super::sampler::to_physical;
use crate::hand::layout::{BlockKind, VectorLayout};
use crate::hand::rotation::{from_6d, to_6d};

/// The rotation taking the model's frame (up = +y) to an object's frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct UpFrame {
    /// Model frame → object frame.
    to_object: Quat,
}

impl Default for UpFrame {
    fn default() -> Self {
        Self::IDENTITY
    }
}

impl UpFrame {
    /// The object already stands along +y.
    pub const IDENTITY: Self = Self {
        to_object: Quat::IDENTITY,
    };

    /// The frame of an object whose up direction is `up` (any length but zero): the
    /// shortest rotation taking +y to `up`. `None` for a zero or non-finite vector.
    #[must_use]
    pub fn from_up(up: [f32; 3]) -> Option<Self> {
        let u = Vec3::from(up);
        if !u.is_finite() {
            return None;
        }
        let u = u.try_normalize()?;
        // glam's from_rotation_arc picks a fixed orthogonal axis for the antiparallel case.
        Some(Self {
            to_object: Quat::from_rotation_arc(Vec3::Y, u),
        })
    }

    /// The object's up direction (unit).
    #[must_use]
    pub fn up(&self) -> [f32; 3] {
        (self.to_object * Vec3::Y).to_array()
    }

    /// Whether this is (numerically) the model's own frame.
    #[must_use]
    pub fn is_identity(&self) -> bool {
        self.to_object.abs_diff_eq(Quat::IDENTITY, 1e-6)
            || self.to_object.abs_diff_eq(-Quat::IDENTITY, 1e-6)
    }

    /// Object-frame points in the model's frame (turned about the origin).
    #[must_use]
    pub fn to_model(&self, points: &[[f32; 3]]) -> Vec<[f32; 3]> {
        let r = self.to_object.inverse();
        points
            .iter()
            .map(|&p| (r * Vec3::from(p)).to_array())
            .collect()
    }

    /// A physical grasp in the model's frame → the same grasp in the object's frame: the
    /// translation and the wrist rotation turn; the joints do not.
    #[must_use]
    pub fn grasp_to_object(&self, layout: &VectorLayout, x: &[f32]) -> Vec<f32> {
        let mut x = x.to_vec();
        // Exactly the model's grasp in the model's own frame (no rounding by a no-op turn).
        if self.is_identity() {
            return x;
        }
        if let Some(b) = layout.block(BlockKind::Translation)
            && b.end - b.start == 3
            && let Some(t) = x.get_mut(b.start..b.end)
        {
            let v = self.to_object * Vec3::new(t[0], t[1], t[2]);
            t.copy_from_slice(&v.to_array());
        }
        if let Some(b) = layout.block(BlockKind::Rotation6d)
            && let Some(r) = x.get_mut(b.start..b.end)
            && let Ok(r6) = <[f32; 6]>::try_from(&*r)
        {
            r.copy_from_slice(&to_6d(self.to_object * from_6d(&r6)));
        }
        x
    }

    /// A model state (normalised, translation relative to `centre`, both in the model's
    /// frame) → a physical grasp in the object's frame.
    #[must_use]
    pub fn state_to_object(&self, layout: &VectorLayout, centre: [f32; 3], xn: &[f32]) -> Vec<f32> {
        self.grasp_to_object(layout, &to_physical(layout, centre, xn))
    }
}

impl std::str::FromStr for UpFrame {
    type Err = String;

    /// `x`, `y`, `z`, `-x`, `-y`, `-z` or `X,Y,Z` (any non-zero direction).
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        let t = s.trim().to_ascii_lowercase();
        let (neg, axis) = t
            .strip_prefix('-')
            .map_or((false, t.as_str()), |a| (true, a));
        let sign = if neg { -1.0 } else { 1.0 };
        let up = match axis.strip_prefix('+').unwrap_or(axis) {
            "x" => [sign, 0.0, 0.0],
            "y" => [0.0, sign, 0.0],
            "z" => [0.0, 0.0, sign],
            _ => {
                let v: Vec<f32> = t
                    .split(',')
                    .map(|c| c.trim().parse::<f32>())
                    .collect::<Result<_, _>>()
                    .map_err(|e| {
                        format!("up axis {s:?}: {e} (give x, y, z, -x, -y, -z or X,Y,Z)")
                    })?;
                <[f32; 3]>::try_from(v.as_slice()).map_err(|_| {
                    format!("up axis {s:?}: give x, y, z, -x, -y, -z or three numbers X,Y,Z")
                })?
            }
        };
        Self::from_up(up).ok_or_else(|| format!("up axis {s:?} is zero or not finite"))
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;
    use crate::hand::HandModel;
    use crate::hand::shadow::ShadowHand;

    #[test]
    fn up_axes_map_y_onto_them() {
        for up in [
            [0.0, 0.0, 1.0],
            [0.0, 0.0, -2.0],
            [1.0, 0.0, 0.0],
            [0.0, -1.0, 0.0],
            [0.3, 0.4, 0.5],
        ] {
            let f = UpFrame::from_up(up).unwrap();
            let u = Vec3::from(up).normalize();
            assert!(Vec3::from(f.up()).abs_diff_eq(u, 1e-5), "{up:?}");
            // The up axis in the model's frame is +y.
            let m = f.to_model(&[u.to_array()])[0];
            assert!(Vec3::from(m).abs_diff_eq(Vec3::Y, 1e-5), "{up:?}: {m:?}");
        }
        assert!(UpFrame::from_up([0.0; 3]).is_none());
        assert!(UpFrame::from_up([f32::NAN, 0.0, 1.0]).is_none());
        assert!(UpFrame::from_up([0.0, 3.0, 0.0]).unwrap().is_identity());
    }

    #[test]
    fn up_axes_parse() {
        let up = |s: &str| s.parse::<UpFrame>().map(|f| f.up());
        assert!(Vec3::from(up("z").unwrap()).abs_diff_eq(Vec3::Z, 1e-6));
        assert!(Vec3::from(up("-X").unwrap()).abs_diff_eq(-Vec3::X, 1e-6));
        assert!(Vec3::from(up("+y").unwrap()).abs_diff_eq(Vec3::Y, 1e-6));
        assert!(Vec3::from(up("0, 0, -2").unwrap()).abs_diff_eq(-Vec3::Z, 1e-6));
        for bad in ["w", "1,2", "0,0,0", "a,b,c", ""] {
            let e = up(bad).unwrap_err();
            assert!(e.contains("up axis"), "{bad}: {e}");
        }
    }

    /// Turning the shape into the model's frame and the grasp back poses the same hand as
    /// the rigid motion of the model-frame hand: every hand point moves by the rotation.
    #[test]
    fn grasps_turn_back_rigidly() {
        let hand = ShadowHand::load_default().unwrap();
        let layout = hand.layout().clone();
        let f = UpFrame::from_up([0.2, -0.3, 0.9]).unwrap();
        let mut x = vec![0.0; layout.dims()];
        x[0..3].copy_from_slice(&[0.05, 0.12, -0.03]);
        let q = Quat::from_euler(glam::EulerRot::XYZ, 0.4, -1.1, 2.0);
        x[3..9].copy_from_slice(&to_6d(q));
        for (i, v) in x.iter_mut().enumerate().skip(9) {
            #[allow(clippy::cast_precision_loss)]
            let a = 0.1 + 0.02 * i as f32;
            *v = a.clamp(layout.lower[i], layout.upper[i]);
        }
        let model_pts = hand.surface(&x).unwrap().points;
        let obj_pts = hand
            .surface(&f.grasp_to_object(&layout, &x))
            .unwrap()
            .points;
        assert_eq!(model_pts.len(), obj_pts.len());
        let back = f.to_model(&obj_pts);
        for (a, b) in model_pts.iter().zip(&back) {
            assert!(
                Vec3::from(*a).abs_diff_eq(Vec3::from(*b), 1e-4),
                "{a:?} {b:?}"
            );
        }
    }
}
