//! Criterion bench of the pipeline's interactive path: after a change of `w_task`, re-run
//! align → fuse (→ score → restore with the shipped DAE) for 5 candidates of 2048 points
//! (the target: < 100 ms in all). The global ICP search comes from the cache; each
//! candidate's Eq. 1 refinement warm-starts from it.
//!
//! # Input
//! `../shared/data/objects/pybullet_mug.obj`, one view of `tosc::shapes::scan` (seed 3,
//! default noise and occlusion, 2048 points), category mug, task "pour water from the mug",
//! scales 0.1, 0.3, 0.5, 0.7, 0.9, the prior generator with default parameters. The
//! pipeline runs to fusion once; every iteration then alternates `w_task` between 1 and 2,
//! so each one re-runs exactly align (refinement only) and fuse.
//!
//! `rerun/align_fuse_score_restore_tract` adds stages 7–8 with the DAE on tract (the
//! default backend); with `TOSC_ONNXRUNTIME_LIB` naming the library (`scripts/test.sh`
//! shows where the `PyPI` wheel puts it) the same runs on ONNX Runtime instead, as
//! `…_ort` (one backend per process: run the bench once with and once without it).
//! `…_tract_1_session` runs the DAE's clouds in turn on one tract session, the default
//! one session per core side by side.
#![allow(missing_docs, clippy::expect_used)]

use std::path::Path;
use std::time::Duration;

use criterion::{Criterion, criterion_group, criterion_main};
use std::sync::Arc;
use tosc::cloud::io::read_mesh;

use tosc::models::{Backend, Dae};
use tosc::pipeline::{Pipeline, PipelineInput, PipelineParams, ShapeModel, Stage};
use tosc::shapes::{Category, ScanParams, scan};

fn setup(model: Option<Arc<dyn ShapeModel>>, until: Stage) -> Pipeline {
    let mesh = read_mesh(Path::new(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/assets/objects/pybullet_mug.obj"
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
    let mut pipeline = Pipeline::new(p, model);
    pipeline.set_input(PipelineInput {
        cloud: s.partial,
        category: Category::Mug.into(),
        task: "pour water from the mug".into(),
    });
    pipeline.run_quiet(until).expect("the first run");
    pipeline
}

/// Re-runs `pipeline` up to `until` with `w_task` flipped, checking what recomputed.
fn rerun(pipeline: &mut Pipeline, flip: &mut bool, until: Stage, expect: &[Stage]) {
    *flip = !*flip;
    pipeline.params.align.icp.w_task = if *flip { 2.0 } else { 1.0 };
    pipeline.run_quiet(until).expect("re-run");
    assert_eq!(pipeline.recomputed(), expect);
}

fn bench(c: &mut Criterion) {
    let mut g = c.benchmark_group("rerun");
    g.sample_size(20).measurement_time(Duration::from_secs(10));
    let mut flip = false;
    let mut pipeline = setup(None, Stage::Fuse);
    g.bench_function("align_fuse_after_w_task", |b| {
        b.iter(|| {
            rerun(
                &mut pipeline,
                &mut flip,
                Stage::Fuse,
                &[Stage::Align, Stage::Fuse],
            );
        });
    });
    let all = [Stage::Align, Stage::Fuse, Stage::Score, Stage::Restore];
    let (name, backend) = match std::env::var_os("TOSC_ONNXRUNTIME_LIB") {
        Some(lib) => ("ort", Backend::OnnxRuntime(lib.into())),
        None => ("tract", Backend::Tract),
    };
    // On tract the DAE runs a batch's clouds side by side, one session per core
    // (`Dae::load`); `…_1_session` is the same with one session, the clouds in turn.
    let sessions: &[(usize, &str)] = if name == "tract" {
        &[(1, "_1_session"), (0, "")]
    } else {
        &[(0, "")]
    };
    for &(count, suffix) in sessions {
        let path = Path::new(concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/assets/models/dae.onnx"
        ));
        let model = if count == 0 {
            Dae::load(path, &backend)
        } else {
            Dae::load_with_sessions(path, &backend, count)
        }
        .expect("the shipped DAE");
        let mut pipeline = setup(Some(Arc::new(model)), Stage::Restore);
        // The setup ran at w_task = 1: the first re-run must change it.
        flip = false;
        g.bench_function(format!("align_fuse_score_restore_{name}{suffix}"), |b| {
            b.iter(|| {
                rerun(&mut pipeline, &mut flip, Stage::Restore, &all);
            });
        });
    }
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
