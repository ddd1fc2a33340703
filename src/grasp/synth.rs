//! An optimisation-based grasp synthesiser for the Shadow hand, after `DexGraspNet`
//! (Wang et al., ICRA 2023): the baseline `FlowGrasp` is compared against and the generator
//! of `FlowGrasp`'s training data (`tosc dataset grasps`).
//!
//! **Energy** (per grasp vector x, physical units):
//! `E = E_dis + w_pen·E_pen + w_spen·E_spen + w_joint·E_joint`
//! - `E_dis`: Σ over the start's `contact_points` fingers (the thumb and distinct others or
//!   the palm, drawn per start) of the distance from the finger's contact candidate nearest
//!   to the task region to its nearest task point (metres). Candidates
//!   ([`crate::hand::contacts`]) are the palmar pads of the distal and middle phalanges and
//!   of the palm, 16 per finger; letting the finger's best pad take the role is the smooth
//!   stand-in for `DexGraspNet`'s random contact switching under MALA;
//! - `E_pen`: Σ over `penetration_points` hand surface samples (farthest point subsample of
//!   the rest pose) of their depth inside the object (metres); hand points only, object
//!   points inside the hand are not counted;
//! - `E_spen`: Σ over pairs of collision spheres on non-adjacent links of their overlap
//!   `max(0, r_a + r_b − |c_a − c_b|)` (metres);
//! - `E_joint`: Σ hinge `max(0, lo − q) + max(0, q − hi)` (radians). The optimiser clamps the
//!   joints into their limits after each step, so it is 0 on every returned grasp.
//!
//! **Initialisation** (`DexGraspNet`'s, on a sphere about the object instead of its inflated
//! hull): a random task point s, the outward direction u from the object's box centre to s
//! jittered by up to `init_jitter_deg`; the palm's palmar side (−y) faces −u with a random
//! roll about u, the palm's pad centre `init_distance` (uniform in the range) out from s along
//! u, moved out in 5 mm steps while a hand point is inside; joints slightly flexed with noise.
//!
//! **Optimiser**: Adam on the normalised vector ([`crate::hand::VectorLayout::normalise`]),
//! step size decayed exponentially from `step_size` to `final_step_size`; after each step the
//! 6D rotation is re-orthonormalised (Gram–Schmidt) and the joints clamped. There is no
//! autodiff in Rust, so the gradient is analytic through the kinematic chain: each point's
//! ∂E/∂p is accumulated per link as a force and torque, a joint's derivative is
//! `a · Σ_subtree (τ − o × f)` (axis a, origin o), the rotation's is the total torque against
//! the 6D columns' induced angular velocities. Penetration uses a signed-distance grid of the
//! object (`sdf_cell`, trilinear; built once per call with the exact inside test of
//! [`ObjectShape::query`]); every returned grasp is re-scored with the exact test.

use std::collections::BTreeMap;

use glam::{Mat3, Quat, Vec3};
use parry3d::math::Pose;
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use super::GraspError;
use super::metrics::point_contacts;
use super::object::ObjectShape;
use super::sdf::SdfGrid;
use crate::geom::kdtree::KdTree;
use crate::geom::sampling::{fps, sample_mesh};
use crate::hand::contacts::{
    LinkSphere, adjacent_links, collision_spheres, contact_candidates, local_samples,
};
use crate::hand::rotation::matrix_from_6d as gs;
use crate::hand::shadow::ShadowHand;
use crate::hand::{HandModel, HandSurface};

/// Parameters of [`synthesise`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct SynthParams {
    /// Independent starts (one grasp each). Default 32.
    pub starts: usize,
    /// Adam iterations per start. Default 300.
    pub iterations: usize,
    /// Initial Adam step size in normalised units. Default 0.02 (5 mm of translation).
    pub step_size: f32,
    /// Final step size (exponential decay). Default 0.002.
    pub final_step_size: f32,
    /// Weight of the penetration term. Default 20.
    pub w_pen: f32,
    /// Weight of the self-penetration term. Default 10.
    pub w_spen: f32,
    /// Weight of the joint-limit term. Default 1.
    pub w_joint: f32,
    /// Seed (each start draws from its own stream). Default 0.
    pub seed: u64,
    /// Contact points per grasp: the thumb and `contact_points − 1` distinct other fingers
    /// or the palm, each represented by its pad point nearest to the task region. Default
    /// 4, as `DexGraspNet`.
    pub contact_points: usize,
    /// A contact point within this distance of the task region counts as touching, metres
    /// ([`SynthGrasp::touching`]). Default 0.005.
    pub contact_threshold: f32,
    /// Hand surface points of the penetration term. Default 512.
    pub penetration_points: usize,
    /// Start distance range of the palm from the task point, metres. Default [0.03, 0.08].
    pub init_distance: [f32; 2],
    /// Jitter of the palm's approach direction, degrees. Default 30.
    pub init_jitter_deg: f32,
    /// Cell of the object's signed-distance grid, metres (enlarged so no axis has more
    /// than 96 cells). Default 0.003.
    pub sdf_cell: f32,
}

impl Default for SynthParams {
    fn default() -> Self {
        Self {
            starts: 32,
            iterations: 300,
            step_size: 0.02,
            final_step_size: 0.002,
            w_pen: 20.0,
            w_spen: 10.0,
            w_joint: 1.0,
            seed: 0,
            contact_points: 4,
            contact_threshold: 0.005,
            penetration_points: 512,
            init_distance: [0.03, 0.08],
            init_jitter_deg: 30.0,
            sdf_cell: 0.003,
        }
    }
}

impl SynthParams {
    fn check(&self) -> Result<(), GraspError> {
        let bad = |m: &str| Err(GraspError::InvalidParameter(m.to_owned()));
        if self.starts == 0 {
            return bad("synth: starts must be ≥ 1");
        }
        if self.contact_points == 0 {
            return bad("synth: contact_points must be ≥ 1");
        }
        if !(self.step_size > 0.0 && self.final_step_size > 0.0) {
            return bad("synth: step sizes must be > 0");
        }
        if self.sdf_cell.is_nan() || self.sdf_cell <= 0.0 {
            return bad("synth: sdf_cell must be > 0");
        }
        let [a, b] = self.init_distance;
        if !(a >= 0.0 && b >= a) {
            return bad("synth: init_distance must be [min, max] with 0 ≤ min ≤ max");
        }
        Ok(())
    }
}

/// The energy terms of a grasp (unweighted, metres; joints radians).
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct EnergyTerms {
    /// `E_dis`: Σ contact-point distances to the task region.
    pub contact: f32,
    /// `E_pen`: Σ penetration depths of the hand points (exact inside test).
    pub penetration: f32,
    /// `E_spen`: Σ sphere overlaps between non-adjacent links.
    pub self_penetration: f32,
    /// `E_joint`: Σ joint-limit violations (0: joints are clamped).
    pub joint_limits: f32,
}

/// A synthesised grasp.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SynthGrasp {
    /// The grasp vector, physical units (metres, 6D, radians).
    pub vector: Vec<f32>,
    /// The weighted energy.
    pub energy: f32,
    /// Its terms.
    pub terms: EnergyTerms,
    /// The contact points at the end (per chosen finger its pad point nearest to the task
    /// region), indices into the hand's link-frame surface samples
    /// ([`crate::hand::contacts::local_samples`]).
    pub contacts: Vec<usize>,
    /// The largest contact-point distance to the task region, metres.
    pub max_contact_distance: f32,
    /// Contact points within `contact_threshold` of the task region.
    pub touching: usize,
    /// The deepest hand surface sample (all of them, exact test) inside the object, metres.
    pub penetration_depth: f32,
    /// The start it came from.
    pub start: usize,
}

/// Pad points per finger group in the contact term.
const GROUP_POINTS: usize = 16;

/// The hand's fixed data for the energy.
pub(super) struct Prepared<'a> {
    pub(super) hand: &'a ShadowHand,
    pub(super) local: HandSurface,
    /// Penetration points: indices into `local`.
    pub(super) pen: Vec<usize>,
    /// Contact candidates per finger (the thumb first, then the other fingers and the palm
    /// by name), at most [`GROUP_POINTS`] each, indices into `local`.
    pub(super) groups: Vec<Vec<usize>>,
    spheres: Vec<LinkSphere>,
    /// Sphere pairs on non-adjacent links.
    pairs: Vec<(usize, usize)>,
    /// Palm pad centre in the palm frame.
    palm_centre: Vec3,
}

impl<'a> Prepared<'a> {
    /// The hand's data with `penetration_points` penetration samples (farthest points; all
    /// of them when it is at least their number).
    pub(super) fn new(hand: &'a ShadowHand, penetration_points: usize) -> Result<Self, GraspError> {
        let urdf = &hand.urdf;
        let local = local_samples(urdf);
        let rest = hand.rest_vector();
        let rest_poses = hand.link_poses(&rest)?;
        let posed = urdf.posed_samples(&rest_poses);
        let n_pen = penetration_points.clamp(1, posed.points.len().max(1));
        let pen = if posed.points.is_empty() {
            Vec::new()
        } else if n_pen == posed.points.len() {
            (0..n_pen).collect()
        } else {
            fps(&posed.points, n_pen, 0).map_err(|e| GraspError::Mesh(e.to_string()))?
        };
        let candidates = contact_candidates(urdf);
        let name = |i: usize| urdf.links[local.part[i] as usize].name.as_str();
        let finger_of = |n: &str| n.split('_').next().unwrap_or(n).to_owned();
        let mut by_finger: BTreeMap<String, Vec<usize>> = BTreeMap::default();
        for &i in &candidates {
            by_finger.entry(finger_of(name(i))).or_default().push(i);
        }
        let thumb = by_finger.remove("thumb").unwrap_or_default();
        let mut groups = Vec::new();
        for g in std::iter::once(thumb).chain(by_finger.into_values()) {
            if g.is_empty() {
                continue;
            }
            // Spread over the pads (farthest points at the rest pose), few enough to query
            // every one each step.
            let pts: Vec<[f32; 3]> = g.iter().map(|&i| posed.points[i]).collect();
            let keep = fps(&pts, GROUP_POINTS.min(g.len()), 0)
                .map_err(|e| GraspError::Mesh(e.to_string()))?;
            groups.push(keep.into_iter().map(|k| g[k]).collect());
        }
        let palm: Vec<Vec3> = candidates
            .iter()
            .filter(|&&i| name(i) == "palm")
            .map(|&i| Vec3::from(local.points[i]))
            .collect();
        let palm_centre = if palm.is_empty() {
            Vec3::new(0.0, -0.01, 0.05)
        } else {
            palm.iter().sum::<Vec3>() / palm.len() as f32
        };
        let spheres = collision_spheres(urdf);
        let adjacent = adjacent_links(urdf, &spheres, &rest_poses);
        let mut pairs = Vec::new();
        for (a, sa) in spheres.iter().enumerate() {
            for (b, sb) in spheres.iter().enumerate().skip(a + 1) {
                let key = (sa.link.min(sb.link), sa.link.max(sb.link));
                if sa.link != sb.link && adjacent.binary_search(&key).is_err() {
                    pairs.push((a, b));
                }
            }
        }
        Ok(Self {
            hand,
            local,
            pen,
            groups,
            spheres,
            pairs,
            palm_centre,
        })
    }

    /// `E_spen` at `poses` (Σ sphere overlaps of non-adjacent links, metres), its gradient
    /// × `w_spen` pushed per link as `push(link, point, ∂E/∂point)`.
    pub(super) fn self_penetration(
        &self,
        poses: &[Pose],
        w_spen: f32,
        push: &mut impl FnMut(usize, Vec3, Vec3),
    ) -> f32 {
        let centres: Vec<Vec3> = self
            .spheres
            .iter()
            .map(|s| poses[s.link].transform_point(Vec3::from(s.centre)))
            .collect();
        let mut e = 0.0;
        for &(a, b) in &self.pairs {
            let (sa, sb) = (&self.spheres[a], &self.spheres[b]);
            let delta = centres[a] - centres[b];
            let d = delta.length();
            let overlap = sa.radius + sb.radius - d;
            if overlap > 0.0 && d > 1e-9 {
                e += overlap;
                let g = w_spen * delta / d;
                push(sa.link, centres[a], -g);
                push(sb.link, centres[b], g);
            }
        }
        e
    }
}

/// The object side of the energy.
struct Target<'a> {
    sdf: SdfGrid<'a>,
    task: KdTree,
    task_points: Vec<[f32; 3]>,
    centre: Vec3,
}

/// Energy and gradient (physical units) of one vector.
struct Eval {
    energy: f32,
    terms: EnergyTerms,
    grad: Vec<f32>,
}

fn energy(
    prep: &Prepared,
    target: &Target,
    params: &SynthParams,
    contacts: &[usize],
    x: &[f32],
) -> Result<Eval, GraspError> {
    let hand = prep.hand;
    let poses = hand.link_poses(x)?;
    let n_links = poses.len();
    let mut force = vec![Vec3::ZERO; n_links];
    let mut torque = vec![Vec3::ZERO; n_links];
    let mut push = |link: usize, p: Vec3, g: Vec3| {
        force[link] += g;
        torque[link] += p.cross(g);
    };
    let mut terms = EnergyTerms::default();
    let point = |i: usize| {
        let l = prep.local.part[i] as usize;
        (
            l,
            poses[l].transform_point(Vec3::from(prep.local.points[i])),
        )
    };
    for &i in &prep.pen {
        let (l, p) = point(i);
        if let Some((d, g)) = target.sdf.sample(p)
            && d < 0.0
        {
            terms.penetration -= d;
            push(l, p, -params.w_pen * g);
        }
    }
    // E_dis per group: the group's pad point nearest to the task region takes the role.
    for &g in contacts {
        let best = prep.groups[g]
            .iter()
            .filter_map(|&i| {
                let (l, p) = point(i);
                let nb = target.task.nearest(&p.to_array())?;
                Some((nb.dist2, l, p, nb.index))
            })
            .min_by(|a, b| a.0.total_cmp(&b.0));
        if let Some((d2, l, p, k)) = best {
            let d = d2.sqrt();
            terms.contact += d;
            if d > 1e-9 {
                push(l, p, (p - Vec3::from(target.task_points[k])) / d);
            }
        }
    }
    terms.self_penetration = prep.self_penetration(&poses, params.w_spen, &mut push);
    let mut grad = chain_gradient(hand, &poses, x, force, torque);
    terms.joint_limits = joint_limits(hand, x, params.w_joint, &mut grad);
    let energy = terms.contact
        + params.w_pen * terms.penetration
        + params.w_spen * terms.self_penetration
        + params.w_joint * terms.joint_limits;
    Ok(Eval {
        energy,
        terms,
        grad,
    })
}

/// The gradient of an energy whose point terms were accumulated per link as `force` (Σ
/// ∂E/∂p) and `torque` (Σ p × ∂E/∂p) through the kinematic chain (see the module docs),
/// joint-limit term excluded ([`joint_limits`] adds it).
pub(super) fn chain_gradient(
    hand: &ShadowHand,
    poses: &[Pose],
    x: &[f32],
    mut force: Vec<Vec3>,
    mut torque: Vec<Vec3>,
) -> Vec<f32> {
    let urdf = &hand.urdf;
    let n_links = poses.len();
    // Subtree sums, children after parents in `links`, so a reverse pass accumulates.
    for l in (1..n_links).rev() {
        if let Some(j) = urdf.links[l].parent_joint {
            let p = urdf.joints[j].parent;
            let (f, t) = (force[l], torque[l]);
            force[p] += f;
            torque[p] += t;
        }
    }
    let mut grad = vec![0.0; x.len()];
    let t = Vec3::new(x[0], x[1], x[2]);
    grad[0..3].copy_from_slice(&force[0].to_array());
    // Rotation: ∂E/∂r_k = ω_k · τ, with ω_k the angular velocity of ∂R/∂r_k (skew of
    // ∂R/∂r_k · Rᵀ, by central differences of Gram–Schmidt) and τ the torque about t.
    let tau = torque[0] - t.cross(force[0]);
    let r0 = gs(&x[3..9]);
    for k in 0..6 {
        let h = 1e-3;
        let mut rp = x[3..9].to_vec();
        let mut rm = rp.clone();
        rp[k] += h;
        rm[k] -= h;
        let d = (gs(&rp) - gs(&rm)) * (0.5 / h) * r0.transpose();
        let w = Vec3::new(
            0.5 * (d.y_axis.z - d.z_axis.y),
            0.5 * (d.z_axis.x - d.x_axis.z),
            0.5 * (d.x_axis.y - d.y_axis.x),
        );
        grad[3 + k] = w.dot(tau);
    }
    for (qi, &j) in urdf.actuated.iter().enumerate() {
        let joint = &urdf.joints[j];
        let c = joint.child;
        let axis = poses[c].rotation * joint.axis;
        let o = poses[c].translation;
        grad[9 + qi] = axis.dot(torque[c] - o.cross(force[c]));
    }
    grad
}

/// `E_joint` of `x` (Σ hinge violations, radians), its gradient × `w_joint` added to `grad`.
pub(super) fn joint_limits(hand: &ShadowHand, x: &[f32], w_joint: f32, grad: &mut [f32]) -> f32 {
    let layout = hand.layout();
    let mut e = 0.0;
    for d in 9..x.len() {
        let (lo, hi, q) = (layout.lower[d], layout.upper[d], x[d]);
        if q < lo {
            e += lo - q;
            grad[d] -= w_joint;
        } else if q > hi {
            e += q - hi;
            grad[d] += w_joint;
        }
    }
    e
}

/// Re-orthonormalises the 6D block and clamps the joints and translation into the bounds.
pub(super) fn project(hand: &ShadowHand, x: &mut [f32]) {
    let m = gs(&x[3..9]);
    x[3..6].copy_from_slice(&m.x_axis.to_array());
    x[6..9].copy_from_slice(&m.y_axis.to_array());
    let layout = hand.layout();
    for (d, v) in x.iter_mut().enumerate() {
        if !(3..9).contains(&d) {
            *v = v.clamp(layout.lower[d], layout.upper[d]);
        }
    }
}

/// A uniformly random unit vector.
fn random_unit(rng: &mut ChaCha8Rng) -> Vec3 {
    loop {
        let v = Vec3::new(
            rng.random_range(-1.0..1.0),
            rng.random_range(-1.0..1.0),
            rng.random_range(-1.0..1.0),
        );
        let l = v.length();
        if l > 1e-3 && l <= 1.0 {
            return v / l;
        }
    }
}

/// The seed of start `i`'s stream (`SplitMix64` of seed and index, so streams differ).
fn start_seed(seed: u64, i: usize) -> u64 {
    let mut z = seed
        ^ (i as u64)
            .wrapping_add(1)
            .wrapping_mul(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// The contact groups of a start: the thumb and `n − 1` distinct other fingers or the palm
/// (all of them when `n` exceeds the groups).
fn pick_contacts(prep: &Prepared, n: usize, rng: &mut ChaCha8Rng) -> Vec<usize> {
    let mut out = Vec::with_capacity(n);
    if !prep.groups.is_empty() {
        out.push(0);
    }
    let mut rest: Vec<usize> = (1..prep.groups.len()).collect();
    while out.len() < n && !rest.is_empty() {
        out.push(rest.swap_remove(rng.random_range(0..rest.len())));
    }
    out.sort_unstable();
    out
}

/// The initial vector of a start (see the module docs).
fn initial(
    prep: &Prepared,
    target: &Target,
    params: &SynthParams,
    rng: &mut ChaCha8Rng,
) -> Vec<f32> {
    let hand = prep.hand;
    let s = Vec3::from(target.task_points[rng.random_range(0..target.task_points.len())]);
    let u0 = (s - target.centre).try_normalize().unwrap_or(Vec3::Z);
    let jitter = params.init_jitter_deg.to_radians().sin();
    let u = (u0 + random_unit(rng) * jitter * rng.random::<f32>())
        .try_normalize()
        .unwrap_or(u0);
    // Palm frame: y = u (the palmar side −y faces the object), z (fingers) a random
    // perpendicular, x = y × z.
    let z = Quat::from_axis_angle(u, rng.random_range(0.0..std::f32::consts::TAU))
        * u.any_orthonormal_vector();
    let rot = Quat::from_mat3(&Mat3::from_cols(u.cross(z), u, z)).normalize();
    let [dmin, dmax] = params.init_distance;
    let dist = if dmax > dmin {
        rng.random_range(dmin..dmax)
    } else {
        dmin
    };
    let mut t = s + u * dist - rot * prep.palm_centre;
    let layout = hand.layout();
    let rest = hand.rest_vector();
    let mut q: Vec<f32> = (9..layout.dims())
        .map(|d| {
            let (lo, hi) = (layout.lower[d], layout.upper[d]);
            let mid = 0.5 * (lo + hi);
            let thumb = layout.names[d].starts_with("thumb");
            let alpha = if thumb { 0.6 } else { 0.3 };
            let noise: f32 = rng.sample(rand_distr::StandardNormal);
            (rest[d] + alpha * (mid - rest[d]) + 0.08 * (hi - lo) * noise).clamp(lo, hi)
        })
        .collect();
    q = hand.urdf.clamp(&q);
    // Move out while a hand point is inside.
    for _ in 0..30 {
        let x = hand.compose(&Pose::from_parts(t, rot), &q);
        let Ok(poses) = hand.link_poses(&x) else {
            break;
        };
        let inside = prep.pen.iter().any(|&i| {
            let p = poses[prep.local.part[i] as usize]
                .transform_point(Vec3::from(prep.local.points[i]));
            target.sdf.sample(p).is_some_and(|(d, _)| d < 0.0)
        });
        if !inside {
            break;
        }
        t += u * 0.005;
    }
    hand.compose(&Pose::from_parts(t, rot), &q)
}

/// Adam on the normalised vector with an exponentially decaying step, then the projection
/// ([`project`]): the optimiser of the synthesiser and the refinement.
pub(super) struct Adam<'a> {
    hand: &'a ShadowHand,
    /// Half the range per dimension: the gradient's scale into normalised units.
    scale: Vec<f32>,
    m: Vec<f32>,
    v: Vec<f32>,
    it: usize,
    iterations: usize,
    step_size: f32,
    final_step_size: f32,
    beta1: f32,
    beta2: f32,
}

impl<'a> Adam<'a> {
    /// An optimiser for `iterations` steps from `step_size` down to `final_step_size`.
    pub(super) fn new(
        hand: &'a ShadowHand,
        step_size: f32,
        final_step_size: f32,
        iterations: usize,
    ) -> Self {
        let layout = hand.layout();
        let scale: Vec<f32> = layout
            .lower
            .iter()
            .zip(&layout.upper)
            .map(|(lo, hi)| 0.5 * (hi - lo))
            .collect();
        let dims = scale.len();
        Self {
            hand,
            scale,
            m: vec![0.0; dims],
            v: vec![0.0; dims],
            it: 0,
            iterations,
            step_size,
            final_step_size,
            beta1: 0.9,
            beta2: 0.999,
        }
    }

    /// The same with the moments' decays (defaults 0.9 and 0.999).
    pub(super) fn with_betas(mut self, beta1: f32, beta2: f32) -> Self {
        self.beta1 = beta1;
        self.beta2 = beta2;
        self
    }

    /// One step of `x` (physical units) down `grad` (physical units).
    pub(super) fn step(&mut self, x: &mut Vec<f32>, grad: &[f32]) {
        let (b1, b2, eps) = (self.beta1, self.beta2, 1e-8f32);
        let layout = self.hand.layout();
        let frac = self.it as f32 / self.iterations.max(2).saturating_sub(1) as f32;
        let lr = self.step_size * (self.final_step_size / self.step_size).powf(frac);
        let mut xn = layout.normalise(x);
        self.it += 1;
        let t = i32::try_from(self.it).unwrap_or(i32::MAX);
        for d in 0..xn.len().min(grad.len()) {
            let g = grad[d] * self.scale[d];
            self.m[d] = b1 * self.m[d] + (1.0 - b1) * g;
            self.v[d] = b2 * self.v[d] + (1.0 - b2) * g * g;
            let mh = self.m[d] / (1.0 - b1.powi(t));
            let vh = self.v[d] / (1.0 - b2.powi(t));
            xn[d] -= lr * mh / (vh.sqrt() + eps);
        }
        *x = layout.denormalise(&xn);
        project(self.hand, x);
    }
}

/// One start: initialise, run Adam, re-score exactly.
fn run_start(
    prep: &Prepared,
    target: &Target,
    object: &ObjectShape,
    params: &SynthParams,
    start: usize,
) -> Result<(SynthGrasp, f32), GraspError> {
    let hand = prep.hand;
    let mut rng = ChaCha8Rng::seed_from_u64(start_seed(params.seed, start));
    let contacts = pick_contacts(prep, params.contact_points, &mut rng);
    let mut x = initial(prep, target, params, &mut rng);
    let initial_energy = energy(prep, target, params, &contacts, &x)?.energy;
    let iters = params.iterations;
    let mut adam = Adam::new(hand, params.step_size, params.final_step_size, iters);
    let mut best = (f32::INFINITY, x.clone());
    for _ in 0..iters {
        let e = energy(prep, target, params, &contacts, &x)?;
        if e.energy < best.0 {
            best = (e.energy, x.clone());
        }
        adam.step(&mut x, &e.grad);
    }
    let e = energy(prep, target, params, &contacts, &x)?;
    if e.energy < best.0 {
        best = (e.energy, x);
    }
    let x = best.1;
    Ok((
        score(prep, target, object, params, &contacts, x, start)?,
        initial_energy,
    ))
}

/// The exact terms of a final vector.
fn score(
    prep: &Prepared,
    target: &Target,
    object: &ObjectShape,
    params: &SynthParams,
    contacts: &[usize],
    x: Vec<f32>,
    start: usize,
) -> Result<SynthGrasp, GraspError> {
    let hand = prep.hand;
    let e = energy(prep, target, params, contacts, &x)?;
    let poses = hand.link_poses(&x)?;
    let posed = hand.urdf.posed_samples(&poses);
    let all = point_contacts(object, &posed.points, 0.0);
    let penetration: f32 = prep
        .pen
        .iter()
        .map(|&i| (-all.signed_distance[i]).max(0.0))
        .sum();
    let depth = all
        .signed_distance
        .iter()
        .map(|d| (-d).max(0.0))
        .fold(0.0, f32::max);
    let near = |i: usize| {
        target
            .task
            .nearest(&posed.points[i])
            .map_or(f32::INFINITY, |nb| nb.dist2.sqrt())
    };
    let (points, dists): (Vec<usize>, Vec<f32>) = contacts
        .iter()
        .filter_map(|&g| {
            prep.groups[g]
                .iter()
                .map(|&i| (i, near(i)))
                .min_by(|a, b| a.1.total_cmp(&b.1))
        })
        .unzip();
    let terms = EnergyTerms {
        penetration,
        ..e.terms
    };
    Ok(SynthGrasp {
        energy: terms.contact
            + params.w_pen * terms.penetration
            + params.w_spen * terms.self_penetration
            + params.w_joint * terms.joint_limits,
        terms,
        max_contact_distance: dists.iter().copied().fold(0.0, f32::max),
        touching: dists
            .iter()
            .filter(|&&d| d <= params.contact_threshold)
            .count(),
        penetration_depth: depth,
        contacts: points,
        vector: x,
        start,
    })
}

fn target<'a>(
    object: &'a ObjectShape,
    task_points: &[[f32; 3]],
    params: &SynthParams,
) -> Result<Target<'a>, GraspError> {
    let task_points = if task_points.is_empty() {
        match object.mesh() {
            Some(mesh) => {
                sample_mesh(mesh, 2048, params.seed)
                    .map_err(|e| GraspError::Mesh(e.to_string()))?
                    .positions
            }
            None => object.points().to_vec(),
        }
    } else {
        task_points.to_vec()
    };
    if task_points.is_empty() {
        return Err(GraspError::EmptyObject);
    }
    let aabb = object.aabb();
    Ok(Target {
        sdf: SdfGrid::new(object, params.sdf_cell, 0.02, 96),
        task: KdTree::new(&task_points),
        task_points,
        centre: (aabb.mins + aabb.maxs) * 0.5,
    })
}

/// Synthesises `params.starts` grasps of `object` touching `task_points` (the task region's
/// surface points, object frame; empty: the whole surface), sorted by energy, lowest first.
/// Deterministic for a seed (each start has its own stream; starts run in parallel).
///
/// # Errors
/// Invalid parameters, an empty object, or a hand that cannot be posed.
pub fn synthesise(
    hand: &ShadowHand,
    object: &ObjectShape,
    task_points: &[[f32; 3]],
    params: &SynthParams,
) -> Result<Vec<SynthGrasp>, GraspError> {
    Ok(synthesise_traced(hand, object, task_points, params)?
        .into_iter()
        .map(|(g, _)| g)
        .collect())
}

/// As [`synthesise`], with each grasp's energy at its initial pose (model energy, before
/// the optimisation) beside it.
///
/// # Errors
/// As [`synthesise`].
pub fn synthesise_traced(
    hand: &ShadowHand,
    object: &ObjectShape,
    task_points: &[[f32; 3]],
    params: &SynthParams,
) -> Result<Vec<(SynthGrasp, f32)>, GraspError> {
    params.check()?;
    let prep = Prepared::new(hand, params.penetration_points)?;
    let target = target(object, task_points, params)?;
    let mut out = (0..params.starts)
        .into_par_iter()
        .map(|s| run_start(&prep, &target, object, params, s))
        .collect::<Result<Vec<_>, _>>()?;
    out.sort_by(|a, b| {
        a.0.energy
            .total_cmp(&b.0.energy)
            .then(a.0.start.cmp(&b.0.start))
    });
    Ok(out)
}

/// Energy and analytic gradient of a vector, for the gradient check in the tests.
#[cfg(test)]
fn energy_for_test(
    hand: &ShadowHand,
    object: &ObjectShape,
    task_points: &[[f32; 3]],
    params: &SynthParams,
    x: &[f32],
) -> (f32, Vec<f32>, Vec<usize>) {
    let prep = Prepared::new(hand, params.penetration_points).unwrap();
    let target = target(object, task_points, params).unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    let contacts = pick_contacts(&prep, params.contact_points, &mut rng);
    let e = energy(&prep, &target, params, &contacts, x).unwrap();
    (e.energy, e.grad, contacts)
}

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::expect_used)]
mod tests;
