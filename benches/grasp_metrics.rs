//! Criterion benches of the grasp metrics and physics tests, per grasp.
//!
//! # Inputs
//! Object: `../shared/data/objects/robosuite_bottle.stl` (5.5 × 5.9 × 16 cm, closed). Hand:
//! the bundled Shadow hand (2048 surface samples, 21 convex pieces). Grasps: 8 palms facing
//! the bottle's axis from 8 directions around it, the palm 1 cm from the bottle's radius,
//! fingers half closed (`place` below), so that every grasp touches the bottle and some
//! penetrate it.
//! - `grasp/contact_depth`: `point_contacts` + penetration depth (the per-point queries);
//! - `grasp/evaluate_5mm`: `evaluate` (posing, contacts, depth, volume at 5 mm);
//! - `grasp/evaluate_2mm`: the same with a 2 mm lattice;
//! - `grasp/displacement`: the 35-step gravity test (world built per grasp);
//! - `grasp/six_direction`: the six 50-step runs;
//! - `grasp/vhacd`: the object's convex decomposition (once per object, not per grasp).
#![allow(missing_docs, clippy::expect_used)]

use std::hint::black_box;
use std::path::Path;
use std::time::Duration;

use criterion::{Criterion, criterion_group, criterion_main};
use glam::{Mat3, Quat, Vec3};
use parry3d::math::Pose;
use tosc::cloud::io::read_mesh;
use tosc::grasp::{
    DepthMode, MetricParams, ObjectShape, PhysicsObject, PhysicsParams, evaluate,
    penetration_depth, point_contacts, simulate_displacement, six_direction_test,
};
use tosc::hand::HandModel;
use tosc::hand::shadow::ShadowHand;

/// Palm facing the z axis from direction `angle` (radians about z), fingers along +z.
fn place(hand: &ShadowHand, angle: f32, radius: f32, z: f32) -> Vec<f32> {
    let out = Vec3::new(angle.cos(), angle.sin(), 0.0);
    // Palm frame: −y (the palm side) towards the axis, +z (the fingers) along world +z.
    let y = out;
    let zf = Vec3::Z;
    let x = y.cross(zf);
    let rot = Quat::from_mat3(&Mat3::from_cols(x, y, zf));
    let palm = Pose::from_parts(out * (radius + 0.01) + Vec3::new(0.0, 0.0, z), rot);
    let q: Vec<f32> = hand
        .urdf
        .limits()
        .iter()
        .map(|&(lo, hi)| lo + 0.5 * (hi - lo) * 0.6)
        .collect();
    hand.compose(&palm, &q)
}

fn bench(c: &mut Criterion) {
    let path = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/assets/objects/robosuite_bottle.stl"
    );
    let mut mesh = read_mesh(Path::new(path)).expect("bottle");
    // Centre the bottle on its axis so the grasps surround it.
    let b = mesh.bounds().expect("non-empty");
    let centre = b.center();
    for v in &mut mesh.vertices {
        *v = [v[0] - centre[0], v[1] - centre[1], v[2] - b.min[2]];
    }
    let object = ObjectShape::from_mesh(&mesh).expect("closed");
    let hand = ShadowHand::load_default().expect("hand");
    let radius = 0.5 * (b.extent()[0].max(b.extent()[1]));
    let grasps: Vec<Vec<f32>> = (0..8)
        .map(|k| place(&hand, k as f32 * std::f32::consts::FRAC_PI_4, radius, 0.02))
        .collect();
    let params = MetricParams::default();
    let physics = PhysicsObject::from_object(&object).expect("decomposes");
    let pp = PhysicsParams::default();
    let mut g = c.benchmark_group("grasp");
    g.measurement_time(Duration::from_secs(4)).sample_size(20);
    let mut k = 0usize;
    let mut next = || {
        k = (k + 1) % grasps.len();
        &grasps[k]
    };
    g.bench_function("contact_depth", |b| {
        b.iter(|| {
            let s = hand.surface(next()).expect("poses");
            let c = point_contacts(&object, &s.points, 0.005);
            black_box((c, penetration_depth(&object, &s.points, DepthMode::Surface)))
        });
    });
    g.bench_function("evaluate_5mm", |b| {
        b.iter(|| black_box(evaluate(&object, &hand, next(), &params).expect("valid")));
    });
    let fine = MetricParams {
        voxel_pitch: 0.002,
        ..params
    };
    g.bench_function("evaluate_2mm", |b| {
        b.iter(|| black_box(evaluate(&object, &hand, next(), &fine).expect("valid")));
    });
    g.bench_function("displacement", |b| {
        b.iter(|| {
            let pieces = hand.solid_pieces(next()).expect("poses");
            black_box(simulate_displacement(&physics, &pieces, &pp))
        });
    });
    g.bench_function("six_direction", |b| {
        b.iter(|| {
            let pieces = hand.solid_pieces(next()).expect("poses");
            black_box(six_direction_test(&physics, &pieces, &pp))
        });
    });
    g.sample_size(10);
    g.bench_function("vhacd", |b| {
        b.iter(|| black_box(PhysicsObject::from_object(&object).expect("decomposes")));
    });
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
