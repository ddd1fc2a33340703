//! Criterion benches of `FlowGrasp` (stage 9): encoding a shape (resample, patchify, the
//! encoder net) and sampling 20 grasps × 10 Euler steps (10 velocity calls on a batch of
//! 20), plus midpoint and RK4, on the bundled partial mug; then the refinement of the 20
//! grasps against the complete mug as oriented points (40 iterations, its signed-distance
//! grids built anew each time as a run builds them), and sampling and refining together.
//!
//! The model: `TOSC_FLOWGRASP_MODEL` (a folder or encoder file), else the shipped one in
//! `assets/models/`, else the test fixture (`tests/data/flowgrasp/`, a tiny net: it times
//! the plumbing only). `cargo bench --profile dev --bench flowgrasp`. Goals: 20 × 10 Euler
//! under 50 ms with the default model; sampling and refinement of 20 grasps under 1 s
//! (issue 16).
// Fixture failures should abort the bench run.
#![allow(missing_docs, clippy::expect_used)]

use std::hint::black_box;
use std::path::{Path, PathBuf};
use std::time::Duration;

use criterion::{Criterion, criterion_group, criterion_main};
use tosc::cloud::io::read_cloud;
use tosc::flowgrasp::{FlowGrasp, SampleParams, Solver, text};
use tosc::grasp::ObjectShape;
use tosc::grasp::refine::{RefineParams, refine};
use tosc::hand::shadow::ShadowHand;
use tosc::models::Backend;

fn model_path() -> PathBuf {
    if let Some(p) = std::env::var_os("TOSC_FLOWGRASP_MODEL") {
        return PathBuf::from(p);
    }
    FlowGrasp::default_path().unwrap_or_else(|_| {
        eprintln!("no shipped FlowGrasp model: timing the test fixture");
        Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/flowgrasp")
    })
}

fn bench(c: &mut Criterion) {
    let hand = ShadowHand::load_default().expect("the Shadow hand loads");
    let model = FlowGrasp::load(&model_path(), &Backend::Tract, &hand).expect("the model loads");
    let shape = read_cloud(
        &Path::new(env!("CARGO_MANIFEST_DIR")).join("assets/samples/pybullet_mug_partial.ply"),
    )
    .expect("the bundled mug reads");
    let mask = vec![true; shape.len()];
    let embedding = text::embed("pour water from the mug");
    let cond = model
        .encode(&shape.positions, &mask, &embedding)
        .expect("encode");

    let mut g = c.benchmark_group("flowgrasp");
    g.measurement_time(Duration::from_secs(5)).sample_size(20);
    g.bench_function("encode_2048", |b| {
        b.iter(|| {
            model
                .encode(black_box(&shape.positions), &mask, &embedding)
                .expect("encode")
        });
    });
    for (name, solver) in [
        ("sample_20x10_euler", Solver::Euler),
        ("sample_20x10_midpoint", Solver::Midpoint),
        ("sample_20x10_rk4", Solver::Rk4),
    ] {
        let params = SampleParams {
            solver,
            ..SampleParams::default()
        };
        g.bench_function(name, |b| {
            b.iter(|| model.sample(black_box(&cond), &params).expect("sample"));
        });
    }
    let complete = read_cloud(
        &Path::new(env!("CARGO_MANIFEST_DIR")).join("assets/samples/pybullet_mug_complete.npy"),
    )
    .expect("the bundled complete mug reads");
    let object = ObjectShape::from_cloud(&complete).expect("the mug as an object");
    let params = SampleParams::default();
    let grasps = model.sample(&cond, &params).expect("sample").grasps;
    let refine_params = RefineParams::default();
    g.bench_function("refine_20x40", |b| {
        b.iter(|| refine(&hand, &object, black_box(&grasps), &refine_params).expect("refine"));
    });
    g.bench_function("sample_and_refine_20", |b| {
        b.iter(|| {
            let flow = model.sample(black_box(&cond), &params).expect("sample");
            refine(&hand, &object, &flow.grasps, &refine_params).expect("refine")
        });
    });
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
