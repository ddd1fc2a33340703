//! Criterion bench of the pipeline's interactive path: after a change of `w_task`, re-run
//! align → fuse for 5 candidates of 2048 points (the target: < 100 ms in all). The global
//! ICP search comes from the cache; each candidate's Eq. 1 refinement warm-starts from it.
//!
//! # Input
//! `../shared/data/objects/pybullet_mug.obj`, one view of `tosc::shapes::scan` (seed 3,
//! default noise and occlusion, 2048 points), category mug, task "pour water from the mug",
//! scales 0.1, 0.3, 0.5, 0.7, 0.9, the prior generator with default parameters. The
//! pipeline runs to fusion once; every iteration then alternates `w_task` between 1 and 2,
//! so each one re-runs exactly align (refinement only) and fuse.
//!
//! The score and restore stages join the measured path once the DAE is wired (the bench
//! `rerun/align_fuse_score_restore` is added then).
#![allow(missing_docs, clippy::expect_used)]

use std::path::Path;
use std::time::Duration;

use criterion::{Criterion, criterion_group, criterion_main};
use tosc::cloud::io::read_mesh;
use tosc::pipeline::{Pipeline, PipelineInput, PipelineParams, Stage};
use tosc::shapes::{Category, ScanParams, scan};

fn setup() -> Pipeline {
    let mesh = read_mesh(Path::new(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../shared/data/objects/pybullet_mug.obj"
    )))
    .expect("the shared mug mesh");
    let params = ScanParams {
        views: 1,
        seed: 3,
        ..ScanParams::default()
    };
    let s = scan(&mesh, &params)
        .expect("scan")
        .into_iter()
        .next()
        .expect("one view");
    let mut p = PipelineParams::default();
    p.generate.scales = vec![0.1, 0.3, 0.5, 0.7, 0.9];
    let mut pipeline = Pipeline::new(p, None);
    pipeline.set_input(PipelineInput {
        cloud: s.partial,
        category: Category::Mug,
        task: "pour water from the mug".into(),
    });
    pipeline.run_quiet(Stage::Fuse).expect("the first run");
    pipeline
}

fn bench(c: &mut Criterion) {
    let mut pipeline = setup();
    let mut flip = false;
    let mut g = c.benchmark_group("rerun");
    g.sample_size(20).measurement_time(Duration::from_secs(10));
    g.bench_function("align_fuse_after_w_task", |b| {
        b.iter(|| {
            flip = !flip;
            pipeline.params.align.icp.w_task = if flip { 2.0 } else { 1.0 };
            pipeline.run_quiet(Stage::Fuse).expect("re-run");
            assert_eq!(pipeline.recomputed(), &[Stage::Align, Stage::Fuse]);
        });
    });
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
