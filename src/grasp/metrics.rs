//! Grasp metrics of the paper's §Evaluation Metrics (definitions and units in
//! `docs/hands.md`):
//!
//! - **penetration depth**: the deepest hand surface point inside the object, by distance to
//!   the object surface (cm); [`DepthMode::NearestVertex`] is the reference's variant
//!   (distance to the nearest object vertex);
//! - **penetration volume**: cells of a lattice at `voxel_pitch` (5 mm by default; finer is
//!   closer to the true volume) whose centres are inside both the object and a hand solid
//!   piece, times pitch³ (cm³). The reference counts only the object's *surface* voxels
//!   inside the hand; this is the filled version the issue asks for;
//! - **contact**: whether any hand point is inside the object or within `contact_threshold`
//!   (5 mm) of its surface; the contact ratio is the share of grasps in contact (%);
//! - **diversity**: not defined by the paper or the reference; here the mean standard
//!   deviation of the normalised joint dimensions over the grasps (unitless, 0 for identical
//!   grasps, ≈ 0.58 for joints uniform over their range), with the base translation's
//!   standard deviation (cm, mean over axes) and the mean pairwise rotation angle (degrees).

use glam::Vec3;
use parry3d::bounding_volume::{Aabb, BoundingVolume};
use parry3d::math::Vector;
use serde::{Deserialize, Serialize};

use super::GraspError;
use super::object::ObjectShape;
use super::physics::{
    PhysicsObject, PhysicsParams, SixDirection, simulate_displacement, six_direction_test,
};
use crate::hand::{BlockKind, HandModel, SolidPiece};

/// How the penetration depth measures a point's depth.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum DepthMode {
    /// Distance to the object surface (exact on a mesh).
    #[default]
    Surface,
    /// Distance to the nearest object vertex (the reference's variant; over-estimates on
    /// coarse meshes).
    NearestVertex,
}

/// Parameters of the geometric metrics.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct MetricParams {
    /// A grasp is in contact when a hand point is within this distance of the surface (or
    /// inside), metres.
    pub contact_threshold: f32,
    /// Lattice pitch of the penetration volume, metres.
    pub voxel_pitch: f32,
    /// Depth measure.
    pub depth_mode: DepthMode,
}

impl Default for MetricParams {
    fn default() -> Self {
        Self {
            contact_threshold: 0.005,
            voxel_pitch: 0.005,
            depth_mode: DepthMode::Surface,
        }
    }
}

/// Per-point results on the hand's surface samples.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct PointContacts {
    /// Signed distance per hand point (negative inside), metres; `+∞` for points known to
    /// be farther than the contact threshold (outside the object's padded bounding box).
    pub signed_distance: Vec<f32>,
}

impl PointContacts {
    /// Indices of points inside the object.
    #[must_use]
    pub fn penetrating(&self) -> Vec<usize> {
        (0..self.signed_distance.len())
            .filter(|&i| self.signed_distance[i] < 0.0)
            .collect()
    }

    /// Indices of points in contact (inside or within `threshold` of the surface).
    #[must_use]
    pub fn in_contact(&self, threshold: f32) -> Vec<usize> {
        (0..self.signed_distance.len())
            .filter(|&i| self.signed_distance[i] < threshold)
            .collect()
    }
}

/// The metrics of one grasp, units in the names.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct GraspMetrics {
    /// Deepest hand point inside the object, cm (0 when none is inside).
    pub penetration_depth_cm: f32,
    /// Volume inside both hand and object, cm³.
    pub penetration_volume_cm3: f32,
    /// Whether any hand point is inside or within the contact threshold.
    pub contact: bool,
    /// Smallest signed distance of a hand point to the surface, cm (negative inside).
    pub min_signed_distance_cm: f32,
    /// Hand points inside the object.
    pub penetrating_points: usize,
    /// Hand points in contact.
    pub contact_points: usize,
    /// Simulated displacement under gravity, cm (when the physics test ran).
    pub displacement_cm: Option<f32>,
    /// The six-direction test (when it ran).
    pub six_direction: Option<SixDirection>,
}

/// Signed distances of points to the object; points outside the object's bounding box
/// padded by `threshold` are not queried (`+∞`).
#[must_use]
pub fn point_contacts(object: &ObjectShape, points: &[[f32; 3]], threshold: f32) -> PointContacts {
    let padded = object.aabb().loosened(threshold.max(0.0));
    let signed_distance = points
        .iter()
        .map(|&p| {
            if padded.contains_local_point(Vector::from(p)) {
                object.query(p).signed()
            } else {
                f32::INFINITY
            }
        })
        .collect();
    PointContacts { signed_distance }
}

/// Penetration depth of points, metres (0 when none is inside).
#[must_use]
pub fn penetration_depth(object: &ObjectShape, points: &[[f32; 3]], mode: DepthMode) -> f32 {
    let contacts = point_contacts(object, points, 0.0);
    depth_of(object, points, &contacts, mode)
}

fn depth_of(object: &ObjectShape, points: &[[f32; 3]], c: &PointContacts, mode: DepthMode) -> f32 {
    c.signed_distance
        .iter()
        .zip(points)
        .filter(|(d, _)| **d < 0.0)
        .map(|(d, &p)| match mode {
            DepthMode::Surface => -d,
            DepthMode::NearestVertex => object.nearest_vertex_distance(p),
        })
        .fold(0.0, f32::max)
}

/// Volume inside both the object and any hand piece, m³, on a lattice of pitch `pitch`
/// (cell centres at (i + ½)·pitch in the object frame, so results do not depend on the
/// order of the pieces).
///
/// # Errors
/// [`GraspError::InvalidParameter`] for a pitch that is not positive, or one so fine that
/// the overlap box would need more than 2²⁷ cells.
pub fn penetration_volume(
    object: &ObjectShape,
    pieces: &[SolidPiece],
    pitch: f32,
) -> Result<f32, GraspError> {
    if pitch.is_nan() || pitch <= 0.0 {
        return Err(GraspError::InvalidParameter(format!(
            "voxel pitch {pitch} must be > 0"
        )));
    }
    let oa = object.aabb();
    let boxes: Vec<Aabb> = pieces
        .iter()
        .map(|p| p.shape.compute_aabb(&p.pose))
        .collect();
    let mut total = 0usize;
    for (me, (piece, pa)) in pieces.iter().zip(&boxes).enumerate() {
        let Some(ov) = pa.intersection(&oa) else {
            continue;
        };
        let lo = (ov.mins / pitch - 0.5).ceil();
        let hi = (ov.maxs / pitch - 0.5).floor();
        if hi.x < lo.x || hi.y < lo.y || hi.z < lo.z {
            continue;
        }
        let cells = f64::from(hi.x - lo.x + 1.0)
            * f64::from(hi.y - lo.y + 1.0)
            * f64::from(hi.z - lo.z + 1.0);
        if cells > f64::from(1u32 << 27) {
            return Err(GraspError::InvalidParameter(format!(
                "voxel pitch {pitch} m gives {cells:.0} cells for one hand piece"
            )));
        }
        let (i0, i1) = (lo.x as i64, hi.x as i64);
        let (j0, j1) = (lo.y as i64, hi.y as i64);
        let (k0, k1) = (lo.z as i64, hi.z as i64);
        for i in i0..=i1 {
            for j in j0..=j1 {
                for k in k0..=k1 {
                    let c = Vector::new(
                        (i as f32 + 0.5) * pitch,
                        (j as f32 + 0.5) * pitch,
                        (k as f32 + 0.5) * pitch,
                    );
                    if !piece.shape.contains_point(&piece.pose, c) {
                        continue;
                    }
                    // Count a cell once: only for the first piece containing it.
                    let earlier = pieces[..me].iter().zip(&boxes).any(|(p, b)| {
                        b.contains_local_point(c) && p.shape.contains_point(&p.pose, c)
                    });
                    if !earlier && object.contains(c.to_array()) {
                        total += 1;
                    }
                }
            }
        }
    }
    Ok(total as f32 * pitch.powi(3))
}

/// The geometric metrics of one grasp (no physics).
///
/// # Errors
/// A grasp vector that does not fit the hand, or an invalid voxel pitch.
pub fn evaluate(
    object: &ObjectShape,
    hand: &dyn HandModel,
    x: &[f32],
    params: &MetricParams,
) -> Result<(GraspMetrics, PointContacts), GraspError> {
    let surface = hand.surface(x)?;
    let contacts = point_contacts(object, &surface.points, params.contact_threshold);
    let depth = depth_of(object, &surface.points, &contacts, params.depth_mode);
    let pieces = hand.solid_pieces(x)?;
    let volume = penetration_volume(object, &pieces, params.voxel_pitch)?;
    let min = contacts
        .signed_distance
        .iter()
        .copied()
        .fold(f32::INFINITY, f32::min);
    let penetrating = contacts.penetrating().len();
    let touching = contacts.in_contact(params.contact_threshold).len();
    Ok((
        GraspMetrics {
            penetration_depth_cm: depth * 100.0,
            penetration_volume_cm3: volume * 1e6,
            contact: touching > 0,
            min_signed_distance_cm: min * 100.0,
            penetrating_points: penetrating,
            contact_points: touching,
            displacement_cm: None,
            six_direction: None,
        },
        contacts,
    ))
}

/// Geometric metrics and, when `physics` is given, the physics tests of one grasp.
///
/// # Errors
/// As [`evaluate`].
pub fn evaluate_with_physics(
    object: &ObjectShape,
    physics: Option<(&PhysicsObject, &PhysicsParams)>,
    hand: &dyn HandModel,
    x: &[f32],
    params: &MetricParams,
) -> Result<GraspMetrics, GraspError> {
    let (mut m, _) = evaluate(object, hand, x, params)?;
    if let Some((obj, p)) = physics {
        let pieces = hand.solid_pieces(x)?;
        m.displacement_cm = Some(simulate_displacement(obj, &pieces, p) * 100.0);
        m.six_direction = Some(six_direction_test(obj, &pieces, p));
    }
    Ok(m)
}

/// Diversity of a grasp set (see the module docs).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Diversity {
    /// Mean over the joint dimensions of the standard deviation of the normalised values.
    pub joint_std: f32,
    /// Standard deviation of the base translation, cm, mean over the three axes.
    pub translation_std_cm: f32,
    /// Mean pairwise angle between base rotations, degrees.
    pub rotation_mean_angle_deg: f32,
}

/// Diversity of de-normalised grasp vectors.
///
/// # Errors
/// A vector that does not fit the hand.
pub fn diversity(hand: &dyn HandModel, grasps: &[Vec<f32>]) -> Result<Diversity, GraspError> {
    let layout = hand.layout();
    let n = grasps.len();
    if n < 2 {
        return Ok(Diversity {
            joint_std: 0.0,
            translation_std_cm: 0.0,
            rotation_mean_angle_deg: 0.0,
        });
    }
    let normed: Vec<Vec<f32>> = grasps.iter().map(|g| layout.normalise(g)).collect();
    let std_of = |d: usize, data: &[Vec<f32>]| -> f32 {
        let mean = data.iter().map(|g| f64::from(g[d])).sum::<f64>() / n as f64;
        let var = data
            .iter()
            .map(|g| (f64::from(g[d]) - mean).powi(2))
            .sum::<f64>()
            / n as f64;
        var.sqrt() as f32
    };
    let joint_dims: Vec<usize> = layout
        .blocks
        .iter()
        .filter(|b| b.kind == BlockKind::Joints)
        .flat_map(|b| b.start..b.end)
        .collect();
    let joint_std = if joint_dims.is_empty() {
        0.0
    } else {
        joint_dims.iter().map(|&d| std_of(d, &normed)).sum::<f32>() / joint_dims.len() as f32
    };
    let poses = grasps
        .iter()
        .map(|g| hand.base_pose(g))
        .collect::<Result<Vec<_>, _>>()?;
    let t: Vec<Vec<f32>> = poses
        .iter()
        .map(|p| p.translation.to_array().to_vec())
        .collect();
    let translation_std_cm = (0..3).map(|d| std_of(d, &t)).sum::<f32>() / 3.0 * 100.0;
    let mut angle = 0.0f64;
    let mut pairs = 0usize;
    for a in 0..n {
        for b in a + 1..n {
            let d = poses[a].rotation.dot(poses[b].rotation).abs().min(1.0);
            angle += f64::from(2.0 * d.acos());
            pairs += 1;
        }
    }
    Ok(Diversity {
        joint_std,
        translation_std_cm,
        rotation_mean_angle_deg: (angle / pairs as f64).to_degrees() as f32,
    })
}

/// Aggregates over a grasp set, units in the names.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Summary {
    /// Number of grasps.
    pub grasps: usize,
    /// Mean penetration depth, cm.
    pub mean_penetration_depth_cm: f32,
    /// Mean penetration volume, cm³.
    pub mean_penetration_volume_cm3: f32,
    /// Share of grasps in contact, %.
    pub contact_ratio_percent: f32,
    /// Mean simulated displacement, cm (grasps with a physics result).
    pub mean_displacement_cm: Option<f32>,
    /// Standard deviation of the displacement, cm (the paper's "Var").
    pub std_displacement_cm: Option<f32>,
    /// Share of grasps that pass the six-direction test, %.
    pub six_direction_success_percent: Option<f32>,
}

/// Aggregates per-grasp metrics.
#[must_use]
pub fn summarise(metrics: &[GraspMetrics]) -> Summary {
    let n = metrics.len().max(1) as f32;
    let disp: Vec<f32> = metrics.iter().filter_map(|m| m.displacement_cm).collect();
    let six: Vec<bool> = metrics
        .iter()
        .filter_map(|m| m.six_direction.as_ref().map(|s| s.success))
        .collect();
    let (mean_d, std_d) = if disp.is_empty() {
        (None, None)
    } else {
        let mean = disp.iter().sum::<f32>() / disp.len() as f32;
        let var = disp.iter().map(|d| (d - mean).powi(2)).sum::<f32>() / disp.len() as f32;
        (Some(mean), Some(var.sqrt()))
    };
    Summary {
        grasps: metrics.len(),
        mean_penetration_depth_cm: metrics.iter().map(|m| m.penetration_depth_cm).sum::<f32>() / n,
        mean_penetration_volume_cm3: metrics
            .iter()
            .map(|m| m.penetration_volume_cm3)
            .sum::<f32>()
            / n,
        contact_ratio_percent: metrics.iter().filter(|m| m.contact).count() as f32 / n * 100.0,
        mean_displacement_cm: mean_d,
        std_displacement_cm: std_d,
        six_direction_success_percent: (!six.is_empty())
            .then(|| six.iter().filter(|&&s| s).count() as f32 / six.len() as f32 * 100.0),
    }
}

/// The mean of points (for tests and callers placing hands).
#[must_use]
pub fn centroid(points: &[[f32; 3]]) -> [f32; 3] {
    (points.iter().map(|&p| Vec3::from(p)).sum::<Vec3>() / points.len().max(1) as f32).to_array()
}
