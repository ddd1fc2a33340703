//! Criterion benches of the grasp synthesiser (`tosc::grasp::synth`).
//!
//! # Inputs
//! Object: `../shared/data/objects/robosuite_bottle.stl` (closed, 5.5 × 5.9 × 16 cm), task
//! region = the whole surface; and a procedural mug (seed 3) with its `hold` parts (body
//! and handle). Hand: the bundled Shadow hand.
//! - `synth/bottle_1_start_default`: one start at the default parameters (300 iterations),
//!   the time per synthesised grasp; includes building the object's SDF grid;
//! - `synth/bottle_8_starts_default`: 8 starts (rayon over starts);
//! - `synth/mug_dataset_object`: one data-set object's synthesis at the data set's settings
//!   (24 starts × 200 iterations), what `tosc dataset grasps` spends per object.
#![allow(missing_docs, clippy::expect_used)]

use std::hint::black_box;
use std::path::Path;
use std::time::Duration;

use criterion::{Criterion, criterion_group, criterion_main};
use tosc::cloud::io::read_mesh;
use tosc::dataset::grasps::dataset_synth_params;
use tosc::geom::sampling::sample_mesh;
use tosc::grasp::ObjectShape;
use tosc::grasp::synth::{SynthParams, synthesise};
use tosc::hand::shadow::ShadowHand;
use tosc::shapes::lexicon::{Intent, intent_parts};
use tosc::shapes::{Category, generate};

fn bench(c: &mut Criterion) {
    let hand = ShadowHand::load_default().expect("bundled hand");
    let path = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/assets/objects/robosuite_bottle.stl"
    );
    let bottle = ObjectShape::from_mesh(&read_mesh(Path::new(path)).expect("bottle"))
        .expect("closed bottle");
    let mug = generate(Category::Mug, 3);
    let mug_shape = ObjectShape::from_mesh(&mug.mesh).expect("closed mug");
    let cloud = sample_mesh(&mug.mesh, 2048, 0).expect("mug samples");
    let (labels, names) = cloud.labels("part").expect("part labels");
    let parts = intent_parts(Category::Mug, Intent::Hold);
    let task: Vec<[f32; 3]> = cloud
        .positions
        .iter()
        .zip(labels)
        .filter(|(_, l)| parts.contains(&names[**l as usize].as_str()))
        .map(|(p, _)| *p)
        .collect();

    let mut g = c.benchmark_group("synth");
    g.sample_size(10).measurement_time(Duration::from_secs(20));
    let one = SynthParams {
        starts: 1,
        ..SynthParams::default()
    };
    g.bench_function("bottle_1_start_default", |b| {
        b.iter(|| black_box(synthesise(&hand, &bottle, &[], &one).expect("synth")));
    });
    let eight = SynthParams {
        starts: 8,
        ..SynthParams::default()
    };
    g.bench_function("bottle_8_starts_default", |b| {
        b.iter(|| black_box(synthesise(&hand, &bottle, &[], &eight).expect("synth")));
    });
    let ds = dataset_synth_params();
    g.bench_function("mug_dataset_object", |b| {
        b.iter(|| black_box(synthesise(&hand, &mug_shape, &task, &ds).expect("synth")));
    });
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
