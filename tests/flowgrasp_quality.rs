//! The shipped FlowGrasp model's quality (issue bars) on held-out procedural objects
//! (seeds from 7,000,000; training uses seeds below): for each of the 11 categories one
//! object, conditioned on its complete surface (2048 outer-surface samples), the task mask
//! of a random OakInk intent and its sentence; K = 20 grasps, 10 Euler steps; metrics
//! against the object's mesh.
//!
//! Bars: contact ratio ≥ 95 %, mean penetration depth < 0.5 cm, mean simulated
//! displacement below that of random grasps near the object (joints uniform within their
//! limits, the palm on a sphere around the object facing its centre), and with guidance
//! penetration lower than without (`assets/models/flowgrasp_noguide/`).
//!
//! `cargo test --test flowgrasp_quality -- --nocapture` prints the table the model card
//! reports.

#![allow(clippy::unwrap_used, clippy::cast_precision_loss)]

use std::path::Path;

use glam::{Quat, Vec3};
use parry3d::math::Pose;
use rand::{RngExt, SeedableRng};
use tosc::flowgrasp::{FlowGrasp, SampleParams, text};
use tosc::grasp::refine::RefineParams;
use tosc::grasp::{MetricParams, ObjectShape, PhysicsObject, PhysicsParams};
use tosc::hand::random_vector;
use tosc::hand::shadow::ShadowHand;
use tosc::models::runtime::Backend;
use tosc::pipeline::grasp::{
    EvaluatedGrasp, FlowGraspModel, GraspModelSpec, GraspObject, GraspOrigin, GraspParams,
    GraspTarget, evaluate_grasps, grasp,
};
use tosc::shapes::lexicon::{Intent, intent_parts};
use tosc::shapes::surface::sample_outer_surface;
use tosc::shapes::{Category, generate};

const SEED_BASE: u64 = 7_300_000;
/// Grasps per object given to the physics test (of the 20), to keep the test in minutes.
const PHYSICS_PER_OBJECT: usize = 5;

struct Held {
    category: Category,
    mesh: tosc::cloud::TriMesh,
    object: ObjectShape,
    physics: PhysicsObject,
    points: Vec<[f32; 3]>,
    mask: Vec<bool>,
    sentence: String,
    radius: f32,
    centre: [f32; 3],
}

fn held_out() -> Vec<Held> {
    Category::ALL
        .iter()
        .enumerate()
        .map(|(i, &category)| {
            let seed = SEED_BASE + i as u64;
            let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
            let intent = Intent::ALL[rng.random_range(0..Intent::ALL.len())];
            let mesh = generate(category, seed).mesh;
            let cloud = sample_outer_surface(&mesh, 2048, seed).unwrap();
            let parts = intent_parts(category, intent);
            let mask = tosc::shapes::lexicon::part_mask(&cloud, parts);
            let object = ObjectShape::from_mesh(&mesh).unwrap();
            let aabb = object.aabb();
            let centre = ((aabb.mins + aabb.maxs) * 0.5).to_array();
            let radius = ((aabb.maxs - aabb.mins) * 0.5).length();
            Held {
                category,
                mesh,
                physics: PhysicsObject::from_object(&object).unwrap(),
                object,
                points: cloud.positions.clone(),
                mask,
                sentence: tosc::shapes::lexicon::task_sentence(category, intent),
                radius,
                centre,
            }
        })
        .collect()
}

/// Random grasps near the object: joints uniform within their limits, the palm's origin on
/// a sphere of radius (object radius + 0–3 cm) around the centre, its palmar side (−y of
/// the palm frame, docs/hands.md) turned towards the centre, random roll.
fn random_near(hand: &ShadowHand, h: &Held, k: usize, seed: u64) -> Vec<Vec<f32>> {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    (0..k)
        .map(|i| {
            let x = random_vector(hand, seed * 1000 + i as u64);
            let dir = loop {
                let v = Vec3::new(
                    rng.random_range(-1.0..1.0),
                    rng.random_range(-1.0..1.0),
                    rng.random_range(-1.0..1.0),
                );
                if v.length_squared() > 0.01 && v.length_squared() <= 1.0 {
                    break v.normalize();
                }
            };
            let dist = h.radius + rng.random_range(0.0..0.03);
            let origin = Vec3::from(h.centre) + dir * dist;
            let face = Quat::from_rotation_arc(Vec3::NEG_Y, -dir);
            let roll = Quat::from_axis_angle(-dir, rng.random_range(0.0..std::f32::consts::TAU));
            let palm = Pose::from_parts(origin, roll * face);
            hand.compose(&palm, &x[9..])
        })
        .collect()
}

fn mean(v: impl Iterator<Item = f32>) -> f32 {
    let (s, n) = v.fold((0.0, 0usize), |(s, n), x| (s + x, n + 1));
    if n == 0 { f32::NAN } else { s / n as f32 }
}

struct Score {
    contact_percent: f32,
    depth_cm: f32,
    volume_cm3: f32,
    displacement_cm: f32,
    /// Six-direction success of the simulated grasps, %.
    success_percent: f32,
}

fn score(grasps: &[EvaluatedGrasp], physics: &[EvaluatedGrasp]) -> Score {
    Score {
        contact_percent: 100.0
            * mean(
                grasps
                    .iter()
                    .map(|g| f32::from(u8::from(g.metrics.contact))),
            ),
        depth_cm: mean(grasps.iter().map(|g| g.metrics.penetration_depth_cm)),
        volume_cm3: mean(grasps.iter().map(|g| g.metrics.penetration_volume_cm3)),
        displacement_cm: mean(physics.iter().filter_map(|g| g.metrics.displacement_cm)),
        success_percent: 100.0
            * mean(
                physics
                    .iter()
                    .filter_map(|g| g.metrics.six_direction.as_ref())
                    .map(|t| f32::from(u8::from(t.success))),
            ),
    }
}

fn flow_grasps(
    model: &FlowGrasp,
    hand: &ShadowHand,
    held: &[Held],
    refinement: Option<&RefineParams>,
) -> (Vec<EvaluatedGrasp>, Vec<EvaluatedGrasp>) {
    let metrics = MetricParams::default();
    let pp = PhysicsParams::default();
    let mut all = Vec::new();
    let mut phys = Vec::new();
    for (i, h) in held.iter().enumerate() {
        let t = model.embed_text(&h.sentence, None).unwrap();
        let cond = model.encode(&h.points, &h.mask, &t).unwrap();
        let flow = model
            .sample(
                &cond,
                &SampleParams {
                    seed: i as u64,
                    ..SampleParams::default()
                },
            )
            .unwrap();
        let grasps = match refinement {
            Some(p) => tosc::grasp::refine::refine(hand, &h.object, &flow.grasps, p)
                .unwrap()
                .grasps()
                .cloned()
                .unwrap(),
            None => flow.grasps,
        };
        let g = evaluate_grasps(
            hand,
            &h.object,
            &grasps,
            GraspOrigin::FlowGrasp,
            &metrics,
            None,
        )
        .unwrap();
        let p = evaluate_grasps(
            hand,
            &h.object,
            &grasps[..PHYSICS_PER_OBJECT],
            GraspOrigin::FlowGrasp,
            &metrics,
            Some((&h.physics, &pp)),
        )
        .unwrap();
        let s = score(&g, &p);
        println!(
            "{:>10} {:<28} contact {:5.1} % depth {:5.2} cm volume {:6.2} cm³ displacement {:5.2} cm six-direction {:3.0} %",
            h.category.name(),
            h.sentence,
            s.contact_percent,
            s.depth_cm,
            s.volume_cm3,
            s.displacement_cm,
            s.success_percent
        );
        all.extend(g);
        phys.extend(p);
    }
    (all, phys)
}

#[test]
fn the_shipped_flowgrasp_meets_the_quality_bars() {
    let hand = ShadowHand::load_default().unwrap();
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("assets/models");
    let guided = FlowGrasp::load(&root, &Backend::Tract, &hand).unwrap();
    let plain = FlowGrasp::load(&root.join("flowgrasp_noguide"), &Backend::Tract, &hand).unwrap();
    let held = held_out();
    println!("guided:");
    let (g_all, g_phys) = flow_grasps(&guided, &hand, &held, None);
    println!("without guidance:");
    let (u_all, _) = flow_grasps(&plain, &hand, &held, None);
    println!("guided + refinement (the default of the grasp stage):");
    let (f_all, f_phys) = flow_grasps(&guided, &hand, &held, Some(&RefineParams::default()));
    let f = score(&f_all, &f_phys);
    let metrics = MetricParams::default();
    let pp = PhysicsParams::default();
    let mut r_phys = Vec::new();
    for (i, h) in held.iter().enumerate() {
        let r = random_near(&hand, h, PHYSICS_PER_OBJECT, 100 + i as u64);
        r_phys.extend(
            evaluate_grasps(
                &hand,
                &h.object,
                &r,
                GraspOrigin::Synthesiser,
                &metrics,
                Some((&h.physics, &pp)),
            )
            .unwrap(),
        );
    }
    let g = score(&g_all, &g_phys);
    let u = score(&u_all, &[]);
    let r = score(&r_phys, &r_phys);
    println!(
        "overall guided: contact {:.1} %, depth {:.2} cm, volume {:.2} cm³, displacement {:.2} cm, six-direction {:.1} %",
        g.contact_percent, g.depth_cm, g.volume_cm3, g.displacement_cm, g.success_percent
    );
    println!(
        "overall guided + refinement: contact {:.1} %, depth {:.2} cm, volume {:.2} cm³, displacement {:.2} cm, six-direction {:.1} %",
        f.contact_percent, f.depth_cm, f.volume_cm3, f.displacement_cm, f.success_percent
    );
    println!(
        "overall without guidance: contact {:.1} %, depth {:.2} cm, volume {:.2} cm³",
        u.contact_percent, u.depth_cm, u.volume_cm3
    );
    println!(
        "random near the object: contact {:.1} %, depth {:.2} cm, displacement {:.2} cm",
        r.contact_percent, r.depth_cm, r.displacement_cm
    );
    assert!(
        g.contact_percent >= 95.0,
        "contact ratio {:.1} %",
        g.contact_percent
    );
    assert!(
        g.depth_cm < 0.5,
        "mean penetration depth {:.2} cm",
        g.depth_cm
    );
    assert!(
        g.displacement_cm < r.displacement_cm,
        "displacement {:.2} cm vs random {:.2} cm",
        g.displacement_cm,
        r.displacement_cm
    );
    // The refinement (the grasp stage's default): measured 100 %, 0.05 cm.
    assert!(
        f.contact_percent >= 97.0,
        "refined contact {:.1} %",
        f.contact_percent
    );
    assert!(f.depth_cm <= 0.15, "refined depth {:.2} cm", f.depth_cm);
    assert!(
        g.depth_cm < u.depth_cm,
        "guided {:.2} cm vs without {:.2} cm",
        g.depth_cm,
        u.depth_cm
    );
}

#[test]
fn held_out_objects_are_outside_the_training_seeds_and_have_task_regions() {
    let held = held_out();
    assert_eq!(held.len(), 11);
    const { assert!(SEED_BASE >= 7_000_000) };
    for h in &held {
        let n = h.mask.iter().filter(|&&m| m).count();
        assert!(n > 0, "{}: empty task region", h.category.name());
        assert!(!text::words(&h.sentence).is_empty());
    }
}

/// A held-out object laid on its side (its up axis turned from +y to +z, as a z-up scan
/// has it) gets, through its `UpFrame`, the grasps of the upright object turned with it:
/// the same metrics against the turned mesh. Without the frame the model sees an object
/// lying down it never saw in training (printed, for the model card).
#[test]
fn an_object_on_its_side_gets_the_upright_grasps_turned() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("assets/models");
    let model = FlowGraspModel::load(&GraspModelSpec {
        model: Some(root),
        ..GraspModelSpec::default()
    })
    .unwrap();
    // +y → +z: a quarter turn about x.
    let turn = Quat::from_rotation_x(std::f32::consts::FRAC_PI_2);
    let turned = |p: &[[f32; 3]]| -> Vec<[f32; 3]> {
        p.iter()
            .map(|&v| (turn * Vec3::from(v)).to_array())
            .collect()
    };
    let (mut upright, mut framed, mut unframed) = (Vec::new(), Vec::new(), Vec::new());
    for h in held_out().iter().take(4) {
        let run = |points: &[[f32; 3]], object: &GraspObject, up: [f32; 3]| {
            let shape = tosc::cloud::PointCloud::from_positions(points.to_vec());
            let target = GraspTarget {
                shape: &shape,
                mask: &h.mask,
                task: &h.sentence,
                prior_up: None,
                gravity_up: None,
                up_model: None,
                object: Some(object),
            };
            // The sampler's frame alone: the refinement's grid is axis-aligned, so refined
            // grasps of a turned object differ by its interpolation.
            let params = GraspParams {
                up: Some(up),
                refine: RefineParams::off(),
                ..GraspParams::default()
            };
            grasp(Some(&model), &target, &params).unwrap()
        };
        let upright_object = GraspObject::new(h.mesh.clone(), "upright").unwrap();
        let up = run(&h.points, &upright_object, [0.0, 1.0, 0.0]);
        let mut mesh = h.mesh.clone();
        mesh.vertices = turned(&mesh.vertices);
        mesh.normals = mesh.normals.as_deref().map(turned);
        let side_object = GraspObject::new(mesh, "on its side").unwrap();
        let side_points = turned(&h.points);
        let side = run(&side_points, &side_object, [0.0, 0.0, 1.0]);
        let raw = run(&side_points, &side_object, [0.0, 1.0, 0.0]);
        // The grasps themselves turned with the object.
        for (a, b) in up.flow.grasps.iter().zip(&side.flow.grasps) {
            let ta = turn * Vec3::new(a[0], a[1], a[2]);
            assert!(
                ta.abs_diff_eq(Vec3::new(b[0], b[1], b[2]), 2e-3),
                "{}: palm {ta:?} vs {b:?}",
                h.category.name()
            );
        }
        println!(
            "{:>10}: upright contact {:5.1} % depth {:.2} cm | on its side with the frame {:5.1} % {:.2} cm | without {:5.1} % {:.2} cm",
            h.category.name(),
            up.summary.contact_ratio_percent,
            up.summary.mean_penetration_depth_cm,
            side.summary.contact_ratio_percent,
            side.summary.mean_penetration_depth_cm,
            raw.summary.contact_ratio_percent,
            raw.summary.mean_penetration_depth_cm,
        );
        upright.push(up.summary);
        framed.push(side.summary);
        unframed.push(raw.summary);
    }
    let avg =
        |v: &[tosc::grasp::Summary], f: fn(&tosc::grasp::Summary) -> f32| mean(v.iter().map(f));
    let (cu, cf, cr) = (
        avg(&upright, |s| s.contact_ratio_percent),
        avg(&framed, |s| s.contact_ratio_percent),
        avg(&unframed, |s| s.contact_ratio_percent),
    );
    let (du, df, dr) = (
        avg(&upright, |s| s.mean_penetration_depth_cm),
        avg(&framed, |s| s.mean_penetration_depth_cm),
        avg(&unframed, |s| s.mean_penetration_depth_cm),
    );
    println!(
        "mean: upright {cu:.1} % {du:.2} cm; on its side with the frame {cf:.1} % {df:.2} cm; without {cr:.1} % {dr:.2} cm"
    );
    assert!((cu - cf).abs() <= 2.5, "contact {cu:.1} % vs {cf:.1} %");
    assert!((du - df).abs() <= 0.05, "depth {du:.2} cm vs {df:.2} cm");
}
