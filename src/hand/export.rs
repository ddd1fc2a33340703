//! The Shadow hand's kinematics as JSON, for the Python trainer's differentiable forward
//! kinematics (`tosc hand --kinematics OUT.json`; format in `docs/hands.md`).
//!
//! Everything the synthesiser uses is there: the joint tree in FK order (origins as 4×4
//! row-major matrices in the parent link frame, axes, limits, the grasp-vector index of each
//! actuated joint), per link a subsample of its surface samples with normals in the link
//! frame and which of them are contact candidates ([`super::contacts`]), the
//! self-penetration spheres and the adjacent link pairs. The palm is the root, placed by the
//! vector's translation (dims 0..3) and 6D rotation (dims 3..9: the first two columns of
//! the rotation matrix, `[r00 r10 r20 r01 r11 r21]`, back by Gram–Schmidt).

use glam::Mat4;
use parry3d::math::Pose;
use serde::Serialize;

use super::HandModel;
use super::contacts::{adjacent_links, collision_spheres, contact_candidates, local_samples};
use super::shadow::ShadowHand;
use super::urdf::JointKind;
use crate::geom::sampling::fps;

/// Format name in the file.
pub const FORMAT: &str = "tosc-hand-kinematics";
/// Format version.
pub const VERSION: u32 = 1;
/// Most surface points per link.
pub const POINTS_PER_LINK: usize = 64;
/// Most contact candidates per link among those points.
pub const CONTACTS_PER_LINK: usize = 16;

/// The whole export.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Kinematics {
    /// [`FORMAT`].
    pub format: &'static str,
    /// [`VERSION`].
    pub version: u32,
    /// Hand name (`shadow`).
    pub hand: &'static str,
    /// How the vector places the root link.
    pub root: Root,
    /// The grasp vector: names and bounds (normalisation `x_n = 2 (x − lower)/(upper −
    /// lower) − 1`).
    pub vector: VectorInfo,
    /// Links, parents first (`links[0]` is the root).
    pub links: Vec<LinkInfo>,
    /// Joints in FK order (each one's parent link is posed before it).
    pub joints: Vec<JointInfo>,
    /// Link index pairs `[a, b]`, `a < b`, left out of self-penetration.
    pub adjacent_links: Vec<[usize; 2]>,
}

/// The root's placement.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Root {
    /// Root link index (0).
    pub link: usize,
    /// Vector dims of the translation (the root frame's origin, object frame, metres).
    pub translation: [usize; 3],
    /// Vector dims of the 6D rotation.
    pub rotation_6d: [usize; 6],
    /// The convention in words.
    pub convention: &'static str,
}

/// Names and bounds of the vector.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct VectorInfo {
    /// One name per dim.
    pub names: Vec<String>,
    /// Lower bounds (physical units).
    pub lower: Vec<f32>,
    /// Upper bounds.
    pub upper: Vec<f32>,
}

/// A link.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct LinkInfo {
    /// URDF name.
    pub name: String,
    /// Index into `joints` of the joint whose child it is (`None` for the root).
    pub parent_joint: Option<usize>,
    /// Surface points, link frame, metres (≤ [`POINTS_PER_LINK`]; contact candidates first).
    pub points: Vec<[f32; 3]>,
    /// Outward unit normals, link frame.
    pub normals: Vec<[f32; 3]>,
    /// Whether each point is a contact candidate.
    pub contact: Vec<bool>,
    /// Index of each point among the hand's 2048 surface samples (`HandModel::surface`).
    pub sample_index: Vec<usize>,
    /// Self-penetration spheres: centre (link frame) and radius, metres.
    pub spheres: Vec<([f32; 3], f32)>,
}

/// A joint.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct JointInfo {
    /// URDF name.
    pub name: String,
    /// `revolute`, `continuous`, `prismatic` or `fixed`.
    #[serde(rename = "type")]
    pub kind: &'static str,
    /// Parent link index.
    pub parent_link: usize,
    /// Child link index.
    pub child_link: usize,
    /// Child frame in the parent link frame at zero joint value, 4×4 row-major.
    pub origin: [[f32; 4]; 4],
    /// Unit axis in the joint (child) frame.
    pub axis: [f32; 3],
    /// Index into the grasp vector (`None` for fixed and mimic joints).
    pub vector_index: Option<usize>,
    /// Lower limit (rad; `null` when unlimited).
    pub lower: Option<f32>,
    /// Upper limit.
    pub upper: Option<f32>,
    /// `(joint index in this list, multiplier, offset)` of a mimic joint (the Shadow URDF
    /// has none: its distal joints are actuated separately).
    pub mimic: Option<(usize, f32, f32)>,
}

/// A pose as a row-major 4×4 matrix.
fn rows(p: &Pose) -> [[f32; 4]; 4] {
    let m = Mat4::from_rotation_translation(p.rotation, p.translation);
    let c = m.to_cols_array_2d();
    [0, 1, 2, 3].map(|r| [0, 1, 2, 3].map(|k| c[k][r]))
}

/// The export of a Shadow hand.
///
/// # Panics
/// Never: the rest vector always fits the hand's own layout.
#[must_use]
#[allow(clippy::too_many_lines)] // one struct literal per level of the format
pub fn kinematics(hand: &ShadowHand) -> Kinematics {
    let urdf = &hand.urdf;
    let layout = hand.layout();
    let local = local_samples(urdf);
    let candidates = contact_candidates(urdf);
    let spheres = collision_spheres(urdf);
    #[expect(
        clippy::expect_used,
        reason = "the rest vector is built from the layout"
    )]
    let rest = hand
        .link_poses(&hand.rest_vector())
        .expect("the rest vector fits the layout");
    // FK order: each link's parent joint, links parents first.
    let order: Vec<usize> = urdf.links.iter().filter_map(|l| l.parent_joint).collect();
    let position = |j: usize| order.iter().position(|&o| o == j);
    let joints = order
        .iter()
        .map(|&j| {
            let joint = &urdf.joints[j];
            let limited = joint.lower.is_finite() && joint.upper.is_finite();
            JointInfo {
                name: joint.name.clone(),
                kind: match joint.kind {
                    JointKind::Revolute => "revolute",
                    JointKind::Continuous => "continuous",
                    JointKind::Prismatic => "prismatic",
                    JointKind::Fixed => "fixed",
                },
                parent_link: joint.parent,
                child_link: joint.child,
                origin: rows(&joint.origin),
                axis: joint.axis.to_array(),
                vector_index: urdf.actuated.iter().position(|&a| a == j).map(|k| 9 + k),
                lower: limited.then_some(joint.lower),
                upper: limited.then_some(joint.upper),
                mimic: joint
                    .mimic
                    .and_then(|(t, m, o)| position(t).map(|t| (t, m, o))),
            }
        })
        .collect();
    let links = urdf
        .links
        .iter()
        .enumerate()
        .map(|(l, link)| {
            let mine: Vec<usize> = (0..local.points.len())
                .filter(|&i| local.part[i] as usize == l)
                .collect();
            let pads: Vec<usize> = mine
                .iter()
                .copied()
                .filter(|i| candidates.binary_search(i).is_ok())
                .collect();
            let spread = |set: &[usize], n: usize| -> Vec<usize> {
                if set.is_empty() || n == 0 {
                    return Vec::new();
                }
                let pts: Vec<[f32; 3]> = set.iter().map(|&i| local.points[i]).collect();
                fps(&pts, n.min(set.len()), 0)
                    .map(|k| k.into_iter().map(|k| set[k]).collect())
                    .unwrap_or_default()
            };
            let mut chosen = spread(&pads, CONTACTS_PER_LINK);
            let others: Vec<usize> = mine
                .iter()
                .copied()
                .filter(|i| !chosen.contains(i))
                .collect();
            let n_pads = chosen.len();
            chosen.extend(spread(&others, POINTS_PER_LINK - n_pads));
            LinkInfo {
                name: link.name.clone(),
                parent_joint: link.parent_joint.and_then(position),
                points: chosen.iter().map(|&i| local.points[i]).collect(),
                normals: chosen.iter().map(|&i| local.normals[i]).collect(),
                contact: (0..chosen.len()).map(|k| k < n_pads).collect(),
                sample_index: chosen,
                spheres: spheres
                    .iter()
                    .filter(|s| s.link == l)
                    .map(|s| (s.centre, s.radius))
                    .collect(),
            }
        })
        .collect();
    Kinematics {
        format: FORMAT,
        version: VERSION,
        hand: "shadow",
        root: Root {
            link: 0,
            translation: [0, 1, 2],
            rotation_6d: [3, 4, 5, 6, 7, 8],
            convention: "root pose = [R | t]: t = x[0..3] (metres, object frame); R's first \
                         two columns from x[3..9] = [r00 r10 r20 r01 r11 r21] by Gram-Schmidt \
                         (b1 = a1/|a1|, b2 = normalise(a2 - (b1.a2) b1), b3 = b1 x b2); \
                         child = parent * origin * motion, motion = rotation about axis by \
                         q (revolute), translation along axis (prismatic); mimic q = m q_t + o",
        },
        vector: VectorInfo {
            names: layout.names.clone(),
            lower: layout.lower.clone(),
            upper: layout.upper.clone(),
        },
        links,
        joints,
        adjacent_links: adjacent_links(urdf, &spheres, &rest)
            .into_iter()
            .map(|(a, b)| [a, b])
            .collect(),
    }
}

/// [`kinematics`] as a JSON value.
#[must_use]
pub fn kinematics_json(hand: &ShadowHand) -> serde_json::Value {
    serde_json::to_value(kinematics(hand)).unwrap_or(serde_json::Value::Null)
}

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::expect_used)]
mod tests {
    use glam::{Mat3, Mat4, Quat, Vec3, Vec4};

    use super::*;
    use crate::hand::random_vector;

    fn mat(v: &serde_json::Value) -> Mat4 {
        let r: Vec<Vec<f32>> = serde_json::from_value(v.clone()).unwrap();
        Mat4::from_cols_array_2d(&[0, 1, 2, 3].map(|c| [0, 1, 2, 3].map(|k| r[k][c])))
    }

    fn v3(v: &serde_json::Value) -> Vec3 {
        let a: [f32; 3] = serde_json::from_value(v.clone()).unwrap();
        Vec3::from(a)
    }

    /// Forward kinematics from the JSON numbers alone, as the Python side would do it.
    fn json_fk(k: &serde_json::Value, x: &[f32]) -> Vec<Mat4> {
        let a1 = Vec3::new(x[3], x[4], x[5]);
        let a2 = Vec3::new(x[6], x[7], x[8]);
        let b1 = a1.normalize();
        let b2 = (a2 - b1.dot(a2) * b1).normalize();
        let r = Mat3::from_cols(b1, b2, b1.cross(b2));
        let root = Mat4::from_translation(Vec3::new(x[0], x[1], x[2])) * Mat4::from_mat3(r);
        let links = k["links"].as_array().unwrap();
        let mut poses = vec![root; links.len()];
        let mut values = vec![0.0f32; k["joints"].as_array().unwrap().len()];
        for (j, joint) in k["joints"].as_array().unwrap().iter().enumerate() {
            let q = match joint["vector_index"].as_u64() {
                Some(i) => x[i as usize],
                None => match joint["mimic"].as_array() {
                    Some(m) => {
                        let t = m[0].as_u64().unwrap() as usize;
                        m[1].as_f64().unwrap() as f32 * values[t] + m[2].as_f64().unwrap() as f32
                    }
                    None => 0.0,
                },
            };
            values[j] = q;
            let axis = v3(&joint["axis"]);
            let motion = match joint["type"].as_str().unwrap() {
                "revolute" | "continuous" => Mat4::from_quat(Quat::from_axis_angle(axis, q)),
                "prismatic" => Mat4::from_translation(axis * q),
                _ => Mat4::IDENTITY,
            };
            let p = joint["parent_link"].as_u64().unwrap() as usize;
            let c = joint["child_link"].as_u64().unwrap() as usize;
            poses[c] = poses[p] * mat(&joint["origin"]) * motion;
        }
        poses
    }

    #[test]
    fn json_forward_kinematics_reproduces_the_hand() {
        let hand = ShadowHand::load_default().unwrap();
        let k = kinematics_json(&hand);
        assert_eq!(k["format"], FORMAT);
        let links = k["links"].as_array().unwrap();
        assert_eq!(links.len(), hand.urdf.links.len());
        let n_joints = k["joints"]
            .as_array()
            .unwrap()
            .iter()
            .filter(|j| j["vector_index"].is_u64())
            .count();
        assert_eq!(n_joints, 22);
        let contacts: usize = links
            .iter()
            .map(|l| {
                l["contact"]
                    .as_array()
                    .unwrap()
                    .iter()
                    .filter(|c| c.as_bool() == Some(true))
                    .count()
            })
            .sum();
        assert!(contacts > 50, "{contacts} contact candidates");
        for seed in 0..5 {
            let mut x = random_vector(&hand, seed);
            // A random base pose too.
            let q = Quat::from_euler(glam::EulerRot::XYZ, 0.3 * seed as f32, -0.7, 1.1);
            let r6 = crate::hand::rotation::to_6d(q);
            x[..3].copy_from_slice(&[0.05, -0.02 * seed as f32, 0.1]);
            x[3..9].copy_from_slice(&r6);
            let want = hand.link_poses(&x).unwrap();
            let got = json_fk(&k, &x);
            let surface = hand.surface(&x).unwrap();
            for (l, (w, g)) in want.iter().zip(&got).enumerate() {
                let wm = Mat4::from_rotation_translation(w.rotation, w.translation);
                assert!(wm.abs_diff_eq(*g, 1e-5), "link {l}: {wm} vs {g}");
                let link = &links[l];
                let pts = link["points"].as_array().unwrap();
                let idx = link["sample_index"].as_array().unwrap();
                for (p, i) in pts.iter().zip(idx) {
                    let world = *g * Vec4::from((v3(p), 1.0));
                    let s = Vec3::from(surface.points[i.as_u64().unwrap() as usize]);
                    assert!((world.truncate() - s).length() < 1e-5);
                }
            }
        }
    }
}
