//! Grasp-synthesis helpers of a URDF hand, in link frames: contact candidates (the palmar
//! pads), collision spheres for self-penetration and the link pairs that may touch.
//!
//! Shared by the synthesiser (`grasp::synth`) and the kinematics export ([`super::export`]),
//! so the Python trainer sees exactly the points the synthesiser used.
//!
//! - **Contact candidates** (the `DexGraspNet` idea of fixed contact points on the pads):
//!   surface samples of the distal and middle phalanges (thumb included: links named
//!   `*_distal` or `*_middle`) whose link-frame normal points to the palmar side,
//!   `n · (a × ẑ) > 0.6` with `a` the link's parent-joint axis (the flexion axis) and `ẑ` the
//!   phalanx direction (Shadow links run along +z, and flexing about `a` moves the tip along
//!   `a × ẑ`); plus palm samples whose normal faces the palm side (`n · (−ŷ) > 0.9`, the palm
//!   frame's palmar side is −y) in the palm's middle (|x| < 3 cm, 2 cm < z < 9 cm).
//! - **Collision spheres**: per link, spheres of radius ½ × the smallest side of the link's
//!   sample bounding box, centred on the box's mid-plane along the thin axis and spaced
//!   1.5 r apart along the other two (a phalanx gets a row, the palm a grid).
//! - **Adjacent links** (excluded from self-penetration): links at most two joints apart in
//!   the tree (a phalanx and its neighbours, a proximal phalanx and the palm) and pairs
//!   whose spheres already overlap at the rest pose (parts built into one another).

use glam::Vec3;
use parry3d::math::Pose;

use super::HandSurface;
use super::urdf::UrdfHand;

/// Threshold of the pad rule `n · (a × ẑ)`.
const PAD_COS: f32 = 0.6;
/// Threshold of the palm rule `n · (−ŷ)`.
const PALM_COS: f32 = 0.9;

/// A sphere in a link frame.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct LinkSphere {
    /// Link index ([`UrdfHand::links`]).
    pub link: usize,
    /// Centre, link frame, metres.
    pub centre: [f32; 3],
    /// Radius, metres.
    pub radius: f32,
}

/// The surface samples in their link frames (`part` = link index).
#[must_use]
pub fn local_samples(urdf: &UrdfHand) -> HandSurface {
    urdf.posed_samples(&vec![Pose::IDENTITY; urdf.links.len()])
}

/// Indices into [`local_samples`] of the contact candidates (see the module docs).
#[must_use]
pub fn contact_candidates(urdf: &UrdfHand) -> Vec<usize> {
    let local = local_samples(urdf);
    let palmar: Vec<Option<(Vec3, bool)>> = urdf
        .links
        .iter()
        .map(|l| {
            if l.name == "palm" {
                return Some((Vec3::NEG_Y, true));
            }
            let pad = l.name.ends_with("_distal") || l.name.ends_with("_middle");
            let axis = l.parent_joint.map(|j| urdf.joints[j].axis)?;
            pad.then(|| axis.cross(Vec3::Z).try_normalize().map(|d| (d, false)))
                .flatten()
        })
        .collect();
    (0..local.points.len())
        .filter(|&i| {
            let Some(Some((dir, is_palm))) = palmar.get(local.part[i] as usize) else {
                return false;
            };
            let n = Vec3::from(local.normals[i]);
            if *is_palm {
                let p = local.points[i];
                n.dot(*dir) > PALM_COS && p[0].abs() < 0.03 && p[2] > 0.02 && p[2] < 0.09
            } else {
                n.dot(*dir) > PAD_COS
            }
        })
        .collect()
}

/// The collision spheres of every link with samples (see the module docs).
#[must_use]
pub fn collision_spheres(urdf: &UrdfHand) -> Vec<LinkSphere> {
    let local = local_samples(urdf);
    let mut out = Vec::new();
    for link in 0..urdf.links.len() {
        let pts: Vec<Vec3> = local
            .points
            .iter()
            .zip(&local.part)
            .filter(|(_, l)| **l as usize == link)
            .map(|(p, _)| Vec3::from(*p))
            .collect();
        if pts.len() < 4 {
            continue;
        }
        let lo = pts
            .iter()
            .copied()
            .fold(Vec3::splat(f32::INFINITY), Vec3::min);
        let hi = pts
            .iter()
            .copied()
            .fold(Vec3::splat(f32::NEG_INFINITY), Vec3::max);
        let ext = hi - lo;
        let thin = ext.min_position();
        let r = (ext[thin] * 0.5).max(1e-3);
        let step = 1.5 * r;
        // Centres along each of the two long axes: from lo + r to hi − r, at most `step` apart.
        let ticks = |a: usize| -> Vec<f32> {
            let span = (ext[a] - 2.0 * r).max(0.0);
            let n = (span / step).ceil() as usize + 1;
            (0..n)
                .map(|k| {
                    let f = if n == 1 {
                        0.5
                    } else {
                        k as f32 / (n - 1) as f32
                    };
                    lo[a] + r + f * span
                })
                .collect()
        };
        let (a, b) = ((thin + 1) % 3, (thin + 2) % 3);
        for &u in &ticks(a) {
            for &v in &ticks(b) {
                let mut c = Vec3::ZERO;
                c[thin] = 0.5 * (lo[thin] + hi[thin]);
                c[a] = u;
                c[b] = v;
                out.push(LinkSphere {
                    link,
                    centre: c.to_array(),
                    radius: r,
                });
            }
        }
    }
    out
}

/// Sphere centres posed by link poses, object frame.
#[must_use]
pub fn posed_spheres(spheres: &[LinkSphere], poses: &[Pose]) -> Vec<Vec3> {
    spheres
        .iter()
        .map(|s| poses[s.link].transform_point(Vec3::from(s.centre)))
        .collect()
}

/// The link pairs `(a, b)`, `a < b`, that count as adjacent (see the module docs), sorted.
#[must_use]
pub fn adjacent_links(
    urdf: &UrdfHand,
    spheres: &[LinkSphere],
    rest: &[Pose],
) -> Vec<(usize, usize)> {
    let n = urdf.links.len();
    let parent = |l: usize| urdf.links[l].parent_joint.map(|j| urdf.joints[j].parent);
    let mut adjacent = vec![vec![false; n]; n];
    let mut link = |a: usize, b: usize| {
        adjacent[a][b] = true;
        adjacent[b][a] = true;
    };
    for l in 0..n {
        if let Some(p) = parent(l) {
            link(l, p);
            if let Some(g) = parent(p) {
                link(l, g);
            }
        }
        // Siblings: two joints apart through their common parent.
        for b in 0..l {
            if parent(l).is_some() && parent(l) == parent(b) {
                link(l, b);
            }
        }
    }
    let centres = posed_spheres(spheres, rest);
    for (i, si) in spheres.iter().enumerate() {
        for (j, sj) in spheres.iter().enumerate().skip(i + 1) {
            if centres[i].distance(centres[j]) < si.radius + sj.radius {
                adjacent[si.link][sj.link] = true;
                adjacent[sj.link][si.link] = true;
            }
        }
    }
    let mut out = Vec::new();
    for (a, row) in adjacent.iter().enumerate() {
        for (b, &adj) in row.iter().enumerate().skip(a + 1) {
            if adj {
                out.push((a, b));
            }
        }
    }
    out
}
