//! The simulated grasp tests of the reference, on rapier3d 0.36.1 (the release built on
//! parry3d 0.31.1, so hand pieces and object parts are the same parry shapes).
//!
//! - **Displacement**: the hand's solid pieces are fixed colliders; the object is a dynamic
//!   body made of its convex decomposition (parry's V-HACD; a cloud's convex hull), mass
//!   1 kg, friction 3, restitution 0.5; gravity 9.8 m/s² along −y of the object frame;
//!   dt = 1/240 s; 35 steps; the result is |final − initial| of the object's centre of mass.
//! - **Six-direction test**: from the same start, a force of 500 N/m³ × the object's volume
//!   along each of ±x, ±y, ±z for 50 steps (one run per direction, gravity on as in the
//!   reference's simulation loop); success when the object moves less than 2 cm in every
//!   direction. With [`PhysicsParams::squeeze`] the hand first closes on the object (its
//!   pieces near the object move towards it on kinematic bodies, gravity off), and the
//!   displacement counts from where the squeeze left the object.
//!
//! Contact coefficients combine by product, as in Bullet (the reference's engine): the hand
//! has friction 3 and restitution 0, so a contact has friction 9 and restitution 0 there as
//! in `PyBullet`. Bullet's 150 solver iterations have no exact rapier counterpart; rapier's
//! substeps (`solver_iterations`, 4 by default) play that role.

use parry3d::math::{Pose, Vector};
use parry3d::shape::SharedShape;
use parry3d::transformation::vhacd::VHACDParameters;
use rapier3d::prelude::{
    CoefficientCombineRule, ColliderBuilder, PhysicsWorld, RigidBodyBuilder, RigidBodyHandle,
};
use serde::Serialize;

use super::GraspError;
use super::object::ObjectShape;
use crate::hand::SolidPiece;

/// Parameters of the physics tests (defaults: the reference protocol).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct PhysicsParams {
    /// Gravity magnitude along −y, m/s².
    pub gravity: f32,
    /// Time step, s.
    pub dt: f32,
    /// Steps of the displacement test.
    pub steps: usize,
    /// Object mass, kg.
    pub mass: f32,
    /// Object friction coefficient.
    pub friction: f32,
    /// Object restitution.
    pub restitution: f32,
    /// Hand friction coefficient.
    pub hand_friction: f32,
    /// rapier solver iterations (substeps) per step.
    pub solver_iterations: usize,
    /// Steps per direction of the six-direction test.
    pub six_steps: usize,
    /// Force per object volume of the six-direction test, N/m³.
    pub force_per_volume: f32,
    /// Largest displacement that still passes the six-direction test, m.
    pub six_threshold: f32,
    /// How far the hand closes on the object before the six-direction forces act, m: every
    /// hand piece within [`PhysicsParams::squeeze_reach`] of the object moves this far
    /// towards it (along the contact normal) over [`PhysicsParams::squeeze_steps`] steps
    /// without gravity, as a position-controlled hand squeezes its contacts (`DexGraspNet`'s
    /// evaluation closes the hand so). 0: the reference's static hand, which holds only
    /// what it penetrates.
    pub squeeze: f32,
    /// Pieces nearer the object than this close on it, m.
    pub squeeze_reach: f32,
    /// Steps over which the hand closes.
    pub squeeze_steps: usize,
    /// A contact skin around the hand, m: contacts form this far from its surface, as
    /// Bullet's collision margin makes them in the reference's `PyBullet` set-up (a cube
    /// there rests 1 mm above a static mesh; `scripts/pybullet_compare.sh`). 0: contacts
    /// at touching only.
    pub hand_skin: f32,
}

impl Default for PhysicsParams {
    fn default() -> Self {
        Self {
            gravity: 9.8,
            dt: 1.0 / 240.0,
            steps: 35,
            mass: 1.0,
            friction: 3.0,
            restitution: 0.5,
            hand_friction: 3.0,
            solver_iterations: 4,
            six_steps: 50,
            force_per_volume: 500.0,
            six_threshold: 0.02,
            squeeze: 0.0,
            squeeze_reach: 0.01,
            squeeze_steps: 20,
            hand_skin: 0.0,
        }
    }
}

/// The result of the six-direction test.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct SixDirection {
    /// Displacement per direction (+x, −x, +y, −y, +z, −z), cm.
    pub displacements_cm: [f32; 6],
    /// Whether every displacement is below the threshold.
    pub success: bool,
}

/// The object as the simulation sees it.
#[derive(Clone)]
pub struct PhysicsObject {
    /// Convex parts (a compound), object frame.
    pub shape: SharedShape,
    /// Volume used for the six-direction force, m³.
    pub volume: f32,
    /// Number of convex parts.
    pub parts: usize,
}

impl std::fmt::Debug for PhysicsObject {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("PhysicsObject")
            .field("volume", &self.volume)
            .field("parts", &self.parts)
            .finish_non_exhaustive()
    }
}

impl PhysicsObject {
    /// The object's convex decomposition: V-HACD (resolution 64, at most 32 hulls) for a mesh,
    /// the convex hull for a cloud.
    ///
    /// # Errors
    /// [`GraspError::Mesh`] when no convex part could be built.
    pub fn from_object(object: &ObjectShape) -> Result<Self, GraspError> {
        let params = VHACDParameters {
            resolution: 64,
            max_convex_hulls: 32,
            ..VHACDParameters::default()
        };
        let shape = if let Some(mesh) = object.mesh() {
            let vs: Vec<Vector> = mesh.vertices.iter().map(|&p| Vector::from(p)).collect();
            SharedShape::convex_decomposition_with_params(&vs, &mesh.faces, &params)
        } else {
            let vs: Vec<Vector> = object.points().iter().map(|&p| Vector::from(p)).collect();
            SharedShape::convex_hull(&vs)
                .ok_or_else(|| GraspError::Mesh("the cloud has no convex hull".into()))?
        };
        let parts = shape.as_compound().map_or(1, |c| c.shapes().len());
        if parts == 0 {
            return Err(GraspError::Mesh("V-HACD gave no convex part".into()));
        }
        Ok(Self {
            shape,
            volume: object.volume(),
            parts,
        })
    }

    /// An object from any parry shape (tests, primitives).
    #[must_use]
    pub fn from_shape(shape: SharedShape, volume: f32) -> Self {
        Self {
            shape,
            volume,
            parts: 1,
        }
    }
}

/// A world with the object dynamic at the identity pose and the hand fixed, but for the
/// pieces that squeeze (`closing[i]` given): those ride kinematic bodies, returned with
/// their direction.
fn world(
    object: &PhysicsObject,
    hand: &[SolidPiece],
    closing: &[Option<Vector>],
    p: &PhysicsParams,
) -> (
    PhysicsWorld,
    RigidBodyHandle,
    Vec<(RigidBodyHandle, Vector)>,
) {
    let mut w = PhysicsWorld::new();
    w.gravity = Vector::new(0.0, -p.gravity, 0.0);
    w.integration_parameters.dt = p.dt;
    w.integration_parameters.num_solver_iterations = p.solver_iterations.max(1);
    let mut movers = Vec::new();
    for (i, piece) in hand.iter().enumerate() {
        let collider = ColliderBuilder::new(piece.shape.clone())
            .position(piece.pose)
            .contact_skin(p.hand_skin)
            .friction(p.hand_friction)
            .restitution(0.0)
            .friction_combine_rule(CoefficientCombineRule::Multiply)
            .restitution_combine_rule(CoefficientCombineRule::Multiply);
        if let Some(dir) = closing.get(i).copied().flatten() {
            let b = w
                .bodies
                .insert(RigidBodyBuilder::kinematic_position_based());
            w.colliders.insert_with_parent(collider, b, &mut w.bodies);
            movers.push((b, dir));
        } else {
            w.colliders.insert(collider);
        }
    }
    let body = w.bodies.insert(
        RigidBodyBuilder::dynamic()
            .pose(Pose::IDENTITY)
            .can_sleep(false),
    );
    let collider = ColliderBuilder::new(object.shape.clone())
        .mass(p.mass)
        .friction(p.friction)
        .restitution(p.restitution)
        .friction_combine_rule(CoefficientCombineRule::Multiply)
        .restitution_combine_rule(CoefficientCombineRule::Multiply);
    w.colliders
        .insert_with_parent(collider, body, &mut w.bodies);
    (w, body, movers)
}

/// Which way each hand piece closes on the object: towards it along the contact normal,
/// for the pieces within `p.squeeze_reach`; `None` for the rest (and for all when
/// `p.squeeze` is 0).
fn closing_directions(
    object: &PhysicsObject,
    hand: &[SolidPiece],
    p: &PhysicsParams,
) -> Vec<Option<Vector>> {
    hand.iter()
        .map(|piece| {
            if p.squeeze <= 0.0 {
                return None;
            }
            let c = parry3d::query::contact(
                &piece.pose,
                piece.shape.as_ref(),
                &Pose::IDENTITY,
                object.shape.as_ref(),
                p.squeeze_reach,
            )
            .ok()
            .flatten()?;
            c.normal1.is_finite().then_some(c.normal1)
        })
        .collect()
}

fn com(w: &PhysicsWorld, body: RigidBodyHandle) -> Vector {
    w.bodies
        .get(body)
        .map_or(Vector::ZERO, rapier3d::dynamics::RigidBody::center_of_mass)
}

/// Runs `steps` steps with a constant extra force, after the hand's squeeze when
/// `closing` has any direction; returns the centre-of-mass displacement, m, from where
/// the object is when the force starts.
fn run(
    object: &PhysicsObject,
    hand: &[SolidPiece],
    closing: &[Option<Vector>],
    p: &PhysicsParams,
    steps: usize,
    force: Vector,
) -> f32 {
    let (mut w, body, movers) = world(object, hand, closing, p);
    // The start is the centre of mass of the colliders as attached (the body at identity);
    // rapier's world-space centre of mass is only refreshed by a step.
    let mut start = Vector::ZERO;
    if let Some(b) = w.bodies.get_mut(body) {
        b.recompute_mass_properties_from_colliders(&w.colliders);
        start = b.position().transform_point(b.local_center_of_mass());
    }
    if !movers.is_empty() {
        let gravity = w.gravity;
        w.gravity = Vector::ZERO;
        let n = p.squeeze_steps.max(1);
        for k in 1..=n {
            #[allow(clippy::cast_precision_loss)] // a step count
            let s = p.squeeze * k as f32 / n as f32;
            for &(h, dir) in &movers {
                if let Some(b) = w.bodies.get_mut(h) {
                    b.set_next_kinematic_translation(dir * s);
                }
            }
            w.step();
        }
        w.gravity = gravity;
        start = com(&w, body);
    }
    if let Some(b) = w.bodies.get_mut(body) {
        b.add_force(force, true);
    }
    for _ in 0..steps {
        w.step();
    }
    (com(&w, body) - start).length()
}

/// The displacement test: object displacement under gravity after `steps` steps, m.
#[must_use]
pub fn simulate_displacement(
    object: &PhysicsObject,
    hand: &[SolidPiece],
    p: &PhysicsParams,
) -> f32 {
    run(object, hand, &[], p, p.steps, Vector::ZERO)
}

/// The six-direction test.
#[must_use]
pub fn six_direction_test(
    object: &PhysicsObject,
    hand: &[SolidPiece],
    p: &PhysicsParams,
) -> SixDirection {
    let f = p.force_per_volume * object.volume;
    let dirs = [
        Vector::X,
        -Vector::X,
        Vector::Y,
        -Vector::Y,
        Vector::Z,
        -Vector::Z,
    ];
    let closing = closing_directions(object, hand, p);
    let mut displacements_cm = [0.0; 6];
    for (d, dir) in displacements_cm.iter_mut().zip(dirs) {
        *d = run(object, hand, &closing, p, p.six_steps, dir * f) * 100.0;
    }
    SixDirection {
        success: displacements_cm
            .iter()
            .all(|&d| d < p.six_threshold * 100.0),
        displacements_cm,
    }
}
