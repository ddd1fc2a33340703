//! Test-time refinement of sampled grasps (after `GraspTTA`, Jiang et al., ICCV 2021): a few
//! steps of the synthesiser's energies from each sampled grasp, by the same analytic
//! gradient through the kinematic chain ([`super::synth`]), so that a grasp the flow put a
//! few millimetres into the object comes out touching it instead.
//!
//! **Energy** (per grasp vector x, physical units):
//! `E = w_pen·E_pen + w_contact·E_contact + w_spen·E_spen + w_joint·E_joint`
//! - `E_pen`: Σ over every hand surface sample of `max(0, margin − sdf)`, the object's signed
//!   distance on a lazily filled grid ([`super::sdf`]). The margin keeps the samples a hair
//!   outside, so that the grid's trilinear error does not leave them a hair inside by the
//!   exact test the metrics use;
//! - `E_contact`: Σ over the fingers and the palm whose nearest pad point is within
//!   `contact_radius` of the surface of `max(0, sdf − margin)` at that point: what touches
//!   stays touching, what was held away (a finger the flow kept clear) is not pulled in.
//!   The thumb and the nearest other finger (or the palm) are held at any distance: a grasp
//!   pushed out of the object must come back to it, opposed;
//! - `E_spen`, `E_joint`: the synthesiser's (self-penetration of non-adjacent links, joint
//!   limits).
//!
//! Unlike the synthesiser there is no task term: the sampled grasp is already where the task
//! text put it, and the refinement moves it by millimetres to a few centimetres (out of
//! the object), so the task-contact share stays the model's (measured in
//! `tests/flowgrasp_ycb.rs`).
//!
//! The optimiser is the synthesiser's Adam ([`super::synth`]) with shorter memories (β₁ 0.5,
//! β₂ 0.9, see [`RefineParams`]); every iterate is returned,
//! so the app and the recording can scrub the refinement as they scrub the flow.

use glam::Vec3;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use super::GraspError;
use super::object::ObjectShape;
use super::sdf::SdfGrid;
use super::synth::{Adam, Prepared, chain_gradient, joint_limits};
use crate::hand::HandModel;
use crate::hand::shadow::ShadowHand;

/// What the stage-9 refinement refines against.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum RefineAgainst {
    /// The object the metrics measure against: the mesh when one is given, else the shape.
    #[default]
    Object,
    /// The shape grasped, as oriented points, even when a mesh is given: what a run without
    /// the true object knows (`tosc eval` measures the pipeline this way).
    Shape,
}

/// Parameters of [`refine`]; `iterations: 0` turns the refinement off.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct RefineParams {
    /// Adam iterations per grasp; 0: no refinement. Default 40.
    pub iterations: usize,
    /// Initial step size in normalised units. Default 0.006 (1.5 mm of translation).
    pub step_size: f32,
    /// Final step size (exponential decay). Default 0.002.
    pub final_step_size: f32,
    /// Adam's first-moment decay. Default 0.5: with the synthesiser's 0.9 a hand pushed out
    /// of a box it was sampled 3 cm into overshoots by centimetres.
    pub beta1: f32,
    /// Adam's second-moment decay. Default 0.9: with the synthesiser's 0.999 the large
    /// penetration gradients of the first steps are remembered and the contact term, all
    /// that is left once the hand is out, barely moves it.
    pub beta2: f32,
    /// Weight of the penetration term. Default 20.
    pub w_pen: f32,
    /// Weight of the contact term. Default 5.
    pub w_contact: f32,
    /// Weight of the self-penetration term. Default 10.
    pub w_spen: f32,
    /// Weight of the joint-limit term. Default 1.
    pub w_joint: f32,
    /// Clearance the penetration term asks of every hand sample, metres. Default 0.001.
    pub margin: f32,
    /// A finger (or the palm) whose nearest pad point is this close to the surface is held
    /// on it, metres (the thumb and the nearest other finger are held at any distance).
    /// Default 0.03.
    pub contact_radius: f32,
    /// Cell of the object's signed-distance grid, metres (enlarged so that no axis has more
    /// than 192 cells). Default 0.002.
    pub sdf_cell: f32,
    /// In stage 9: what to refine against (default: the metrics' object).
    pub against: RefineAgainst,
}

impl Default for RefineParams {
    fn default() -> Self {
        Self {
            iterations: 40,
            step_size: 0.006,
            final_step_size: 0.002,
            beta1: 0.5,
            beta2: 0.9,
            w_pen: 20.0,
            w_contact: 5.0,
            w_spen: 10.0,
            w_joint: 1.0,
            margin: 0.001,
            contact_radius: 0.03,
            sdf_cell: 0.002,
            against: RefineAgainst::Object,
        }
    }
}

impl RefineParams {
    /// No refinement.
    #[must_use]
    pub fn off() -> Self {
        Self {
            iterations: 0,
            ..Self::default()
        }
    }

    /// Checks the ranges.
    ///
    /// # Errors
    /// [`GraspError::InvalidParameter`] naming the parameter.
    pub fn check(&self) -> Result<(), GraspError> {
        let bad = |m: &str| Err(GraspError::InvalidParameter(format!("refine: {m}")));
        let finite_pos = |v: f32| v.is_finite() && v > 0.0;
        if !(finite_pos(self.step_size) && finite_pos(self.final_step_size)) {
            return bad("step sizes must be finite and > 0");
        }
        if !finite_pos(self.sdf_cell) {
            return bad("sdf_cell must be finite and > 0");
        }
        let weights = [self.w_pen, self.w_contact, self.w_spen, self.w_joint];
        if weights.iter().any(|w| !w.is_finite() || *w < 0.0) {
            return bad("weights must be finite and ≥ 0");
        }
        if !(self.beta1 >= 0.0 && self.beta1 < 1.0 && self.beta2 > 0.0 && self.beta2 < 1.0) {
            return bad("beta1 must be in [0, 1) and beta2 in (0, 1)");
        }
        if !(self.margin.is_finite() && self.margin >= 0.0) {
            return bad("margin must be finite and ≥ 0");
        }
        if !(self.contact_radius.is_finite() && self.contact_radius >= self.margin) {
            return bad("contact_radius must be finite and ≥ margin");
        }
        Ok(())
    }
}

/// The refinement of a batch of grasps.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Refinement {
    /// Every iterate, `[iteration 1..=iterations][grasp][dims]`, physical units, object
    /// frame; the last is the refined batch.
    pub iterates: Vec<Vec<Vec<f32>>>,
    /// The energy of each grasp before (`[0]`) and after each iteration, `[iteration
    /// 0..=iterations][grasp]`.
    pub energies: Vec<Vec<f32>>,
}

impl Refinement {
    /// The refined grasps (`None` when no iteration ran).
    #[must_use]
    pub fn grasps(&self) -> Option<&Vec<Vec<f32>>> {
        self.iterates.last()
    }
}

/// The signed distance in two grids: a coarse one that tells which points are too far out to
/// matter, and the fine one for those that do. Most of a grasping hand is centimetres from
/// the object; without the coarse test every one of its 2048 samples filled fine nodes, and
/// filling (the exact inside test) was most of the refinement's time.
struct Band<'a> {
    coarse: SdfGrid<'a>,
    fine: SdfGrid<'a>,
    /// The most the coarse grid's trilinear value can exceed the true distance: the
    /// distance is 1-Lipschitz, so every node is within a cell diagonal of the point's
    /// value, and so is their convex combination.
    slack: f32,
}

impl<'a> Band<'a> {
    fn new(object: &'a ObjectShape, cell: f32, pad: f32) -> Self {
        let coarse = SdfGrid::new(object, 4.0 * cell, pad, 48);
        let slack = coarse.cell() * 3f32.sqrt();
        Self {
            coarse,
            fine: SdfGrid::new(object, cell, pad, 192),
            slack,
        }
    }

    /// The fine grid's distance and gradient at `p`; `None` where the point is farther
    /// out than `reach` (or off the grid).
    fn sample(&self, p: Vec3, reach: f32) -> Option<(f32, Vec3)> {
        let (c, _) = self.coarse.sample(p)?;
        if c > reach + self.slack {
            return None;
        }
        self.fine.sample(p)
    }
}

/// Energy and gradient of one vector.
fn energy(
    prep: &Prepared,
    sdf: &Band,
    params: &RefineParams,
    x: &[f32],
) -> Result<(f32, Vec<f32>), GraspError> {
    let hand = prep.hand;
    let poses = hand.link_poses(x)?;
    let n_links = poses.len();
    let mut force = vec![Vec3::ZERO; n_links];
    let mut torque = vec![Vec3::ZERO; n_links];
    let mut push = |link: usize, p: Vec3, g: Vec3| {
        force[link] += g;
        torque[link] += p.cross(g);
    };
    let point = |i: usize| {
        let l = prep.local.part[i] as usize;
        (
            l,
            poses[l].transform_point(Vec3::from(prep.local.points[i])),
        )
    };
    let mut e = 0.0;
    for &i in &prep.pen {
        let (l, p) = point(i);
        if let Some((d, g)) = sdf.sample(p, params.margin)
            && d < params.margin
        {
            e += params.w_pen * (params.margin - d);
            push(l, p, -params.w_pen * g);
        }
    }
    // Per group its pad point nearest to the surface (the thumb is group 0).
    let nearest: Vec<Option<(f32, usize, Vec3, Vec3)>> = prep
        .groups
        .iter()
        .map(|group| {
            group
                .iter()
                .filter_map(|&i| {
                    let (l, p) = point(i);
                    sdf.sample(p, f32::INFINITY).map(|(d, g)| (d, l, p, g))
                })
                .min_by(|a, b| a.0.total_cmp(&b.0))
        })
        .collect();
    // The thumb and the nearest other group oppose each other whatever their distance.
    let other = (1..nearest.len())
        .filter_map(|k| nearest[k].map(|n| (k, n.0)))
        .min_by(|a, b| a.1.total_cmp(&b.1))
        .map(|(k, _)| k);
    for (k, n) in nearest.iter().enumerate() {
        let held = k == 0 || Some(k) == other;
        if let Some((d, l, p, g)) = *n
            && d > params.margin
            && (held || d < params.contact_radius)
        {
            e += params.w_contact * (d - params.margin);
            push(l, p, params.w_contact * g);
        }
    }
    e += params.w_spen * prep.self_penetration(&poses, params.w_spen, &mut push);
    let mut grad = chain_gradient(hand, &poses, x, force, torque);
    e += params.w_joint * joint_limits(hand, x, params.w_joint, &mut grad);
    Ok((e, grad))
}

/// Refines `grasps` (physical units, object frame) against `object` (see the module docs).
/// Deterministic: each grasp is refined on its own, in parallel.
///
/// # Errors
/// Invalid parameters, or a vector that does not fit the hand.
pub fn refine(
    hand: &ShadowHand,
    object: &ObjectShape,
    grasps: &[Vec<f32>],
    params: &RefineParams,
) -> Result<Refinement, GraspError> {
    params.check()?;
    if params.iterations == 0 || grasps.is_empty() {
        return Ok(Refinement::default());
    }
    let dims = hand.layout().dims();
    if let Some(x) = grasps.iter().find(|x| x.len() != dims) {
        return Err(GraspError::InvalidParameter(format!(
            "refine: a grasp of {} values for a hand of {dims}",
            x.len()
        )));
    }
    // Every surface sample: the metrics' penetration depth is the deepest of them all.
    let prep = Prepared::new(hand, usize::MAX)?;
    let pad = params.contact_radius.max(0.01) + 2.0 * params.sdf_cell;
    let sdf = Band::new(object, params.sdf_cell, pad);
    // Per grasp: its iterates and energies.
    let runs = grasps
        .par_iter()
        .map(|x0| {
            let mut x = x0.clone();
            let mut adam = Adam::new(
                hand,
                params.step_size,
                params.final_step_size,
                params.iterations,
            )
            .with_betas(params.beta1, params.beta2);
            let mut xs = Vec::with_capacity(params.iterations);
            let mut es = Vec::with_capacity(params.iterations + 1);
            let (mut e, mut grad) = energy(&prep, &sdf, params, &x)?;
            for _ in 0..params.iterations {
                es.push(e);
                adam.step(&mut x, &grad);
                xs.push(x.clone());
                (e, grad) = energy(&prep, &sdf, params, &x)?;
            }
            es.push(e);
            Ok((xs, es))
        })
        .collect::<Result<Vec<_>, GraspError>>()?;
    let iterates: Vec<Vec<Vec<f32>>> = (0..params.iterations)
        .map(|it| runs.iter().map(|(xs, _)| xs[it].clone()).collect())
        .collect();
    let energies: Vec<Vec<f32>> = (0..=params.iterations)
        .map(|it| runs.iter().map(|(_, es)| es[it]).collect())
        .collect();
    Ok(Refinement { iterates, energies })
}

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::cast_precision_loss)]
mod tests {
    use super::*;
    use crate::grasp::metrics::{MetricParams, evaluate};
    use crate::grasp::synth::{SynthParams, synthesise};
    use crate::shapes::{Category, generate};

    /// Grasps of a procedural bottle by the synthesiser (touching it, barely penetrating),
    /// then pushed in palm first until 1 cm deep: what a sampled grasp too deep looks like.
    fn pushed_in() -> (ShadowHand, ObjectShape, Vec<Vec<f32>>) {
        let hand = ShadowHand::load_default().unwrap();
        // A solid bottle: a vessel's walls are too thin to be 1 cm deep in.
        let obj = generate(Category::CylinderBottle, 3);
        let object = ObjectShape::from_mesh(&obj.mesh).unwrap();
        let params = SynthParams {
            starts: 6,
            iterations: 150,
            ..SynthParams::default()
        };
        let grasps = synthesise(&hand, &object, &[], &params)
            .unwrap()
            .into_iter()
            .map(|g| {
                let mut x = g.vector;
                // Palm first (the palmar side is the palm's −y) until 1 cm deep.
                let palmar = -crate::hand::rotation::matrix_from_6d(&x[3..9]).y_axis;
                for _ in 0..20 {
                    let (m, _) = evaluate(&object, &hand, &x, &MetricParams::default()).unwrap();
                    if m.penetration_depth_cm >= 1.0 {
                        break;
                    }
                    for (d, v) in x[..3].iter_mut().zip((palmar * 0.004).to_array()) {
                        *d += v;
                    }
                }
                x
            })
            .collect();
        (hand, object, grasps)
    }

    fn depths(hand: &ShadowHand, object: &ObjectShape, xs: &[Vec<f32>]) -> Vec<(f32, bool)> {
        xs.iter()
            .map(|x| {
                let (m, _) = evaluate(object, hand, x, &MetricParams::default()).unwrap();
                (m.penetration_depth_cm, m.contact)
            })
            .collect()
    }

    #[test]
    fn refinement_takes_grasps_out_of_the_object_and_keeps_them_touching() {
        let (hand, object, grasps) = pushed_in();
        let before = depths(&hand, &object, &grasps);
        let mean = |v: &[(f32, bool)]| v.iter().map(|d| d.0).sum::<f32>() / v.len() as f32;
        assert!(
            before.iter().all(|d| d.0 >= 1.0),
            "pushed in only {before:?}"
        );
        let r = refine(&hand, &object, &grasps, &RefineParams::default()).unwrap();
        assert_eq!(r.iterates.len(), RefineParams::default().iterations);
        assert_eq!(r.energies.len(), r.iterates.len() + 1);
        let after = depths(&hand, &object, r.grasps().unwrap());
        // Pushed in this deep, a hand wrapped round the bottle can stay caught in a local
        // minimum (measured: 2 of 6 keep 0.7–0.9 cm, also after 160 iterations); sampled
        // grasps are shallower (`tests/flowgrasp_ycb.rs`).
        let out = after.iter().filter(|d| d.0 < 0.15).count();
        assert!(out >= 4, "{before:?} -> {after:?}");
        assert!(
            mean(&after) < 0.4 * mean(&before),
            "{before:?} -> {after:?}"
        );
        assert!(after.iter().all(|d| d.1), "a grasp lost contact: {after:?}");
        for k in 0..grasps.len() {
            let (e0, e1) = (r.energies[0][k], r.energies[r.iterates.len()][k]);
            assert!(e1 < 0.8 * e0, "grasp {k}: energy {e0} -> {e1}");
        }
        // Deterministic, grasp by grasp, whatever the thread count.
        assert_eq!(
            refine(&hand, &object, &grasps, &RefineParams::default()).unwrap(),
            r
        );
    }

    #[test]
    fn off_and_bad_parameters() {
        let (hand, object, grasps) = pushed_in();
        let off = refine(&hand, &object, &grasps, &RefineParams::off()).unwrap();
        assert!(off.grasps().is_none() && off.energies.is_empty());
        let bad = RefineParams {
            margin: f32::NAN,
            ..RefineParams::default()
        };
        let e = refine(&hand, &object, &grasps, &bad)
            .unwrap_err()
            .to_string();
        assert!(e.contains("margin"), "{e}");
        let e = refine(&hand, &object, &[vec![0.0; 5]], &RefineParams::default())
            .unwrap_err()
            .to_string();
        assert!(e.contains("5 values"), "{e}");
    }
}
