//! Criterion benches of the DAE (stages 7–8): patchify, score + restore of 1 and 5
//! candidates in one batch (the whole graph), and score only of 5 (the graph cut down to μ
//! and σ, as stage 7 runs it), on held-out `dataset::dae` samples (seed 20261213).
//!
//! One backend per process (`ort` holds one API per process): tract by default;
//! `TOSC_DAE_BENCH_BACKEND=ort:/path/libonnxruntime.so cargo bench --bench dae` times ONNX
//! Runtime on the same inputs (the group names carry the backend).
// Fixture failures should abort the bench run.
#![allow(missing_docs, clippy::expect_used)]

use std::hint::black_box;
use std::path::Path;
use std::time::Duration;

use criterion::{Criterion, criterion_group, criterion_main};
use tosc::dataset::dae::dae_sample;
use tosc::models::{Backend, Dae, patchify};

fn bench(c: &mut Criterion) {
    let backend: Backend = std::env::var("TOSC_DAE_BENCH_BACKEND")
        .unwrap_or_else(|_| "tract".into())
        .parse()
        .expect("TOSC_DAE_BENCH_BACKEND is `tract` or `ort:PATH`");
    let name = match &backend {
        Backend::Tract => "tract",
        Backend::OnnxRuntime(_) => "onnxruntime",
    };
    let model = Path::new(env!("CARGO_MANIFEST_DIR")).join("assets/models/dae.onnx");
    let dae = Dae::load(&model, &backend).expect("the shipped DAE loads");
    let clouds: Vec<Vec<[f32; 3]>> = (0..5)
        .map(|i| dae_sample(20_261_213, i).expect("sample").input)
        .collect();

    let mut g = c.benchmark_group("dae");
    g.measurement_time(Duration::from_secs(5)).sample_size(20);
    g.bench_function("patchify_2048_64x32", |b| {
        b.iter(|| patchify(black_box(&clouds[0]), 64, 32).expect("patchify"));
    });
    g.bench_function(format!("{name}/score_restore_1"), |b| {
        b.iter(|| dae.run(black_box(&clouds[0])).expect("run"));
    });
    g.bench_function(format!("{name}/score_restore_5"), |b| {
        b.iter(|| dae.run_batch(black_box(&clouds)).expect("run"));
    });
    g.bench_function(format!("{name}/score_5"), |b| {
        b.iter(|| dae.score_batch(black_box(&clouds)).expect("score"));
    });
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
