//! Offscreen frame time of point clouds at 100k, 1M and 5M points (800x600, 2 px splats,
//! eye-dome lighting on), on whatever adapter `Gpu::headless` picks (a software one on
//! machines without a GPU: `WGPU_BACKEND=vulkan` for lavapipe, `gl` for llvmpipe).
//!
//! `render_lod_800x600`: the app's level of detail at 1M and 10M points, moving and resting.
//!
//! A frame is everything a screenshot costs once the cloud is on the GPU: uniforms,
//! the scene pass, the composite, the copy back and the map. Upload is timed apart.
#![allow(missing_docs, clippy::expect_used)]

use std::time::Duration;

use criterion::{
    BenchmarkId, Criterion, SamplingMode, Throughput, criterion_group, criterion_main,
};
use tosc::cloud::TriMesh;
use tosc::geom::sampling::sample_mesh;
use tosc::render::scene::{PointSize, Style, points_item};
use tosc::render::{CameraSpec, ColorBy, ColorMap, Edl, Item, Offscreen, Preset, View};
use tosc::shapes::{Category, generate};

/// Frames of millions of points take seconds on a software rasteriser: ten samples of
/// one iteration each.
fn slow_group<'a>(
    c: &'a mut Criterion,
    name: &str,
) -> criterion::BenchmarkGroup<'a, criterion::measurement::WallTime> {
    let mut group = c.benchmark_group(name);
    group.sample_size(10);
    group.sampling_mode(SamplingMode::Flat);
    group.warm_up_time(Duration::from_secs(1));
    group.measurement_time(Duration::from_secs(8));
    group
}

/// `n` points sampled on `mesh` drawn in `style`, and an 800 × 600 iso view of them with
/// eye-dome lighting.
fn points_scene(mesh: &TriMesh, n: usize, style: &Style) -> (Item, View) {
    let cloud = sample_mesh(mesh, n, 0).expect("sampling a procedural mesh");
    let item = points_item(&cloud, style).expect("a points item").item;
    let bounds = cloud.bounds().expect("non-empty cloud");
    let mut view = View::new(CameraSpec::Preset(Preset::Iso).resolve(&bounds, 800, 600));
    view.edl = Some(Edl::default());
    (item, view)
}

fn frames(c: &mut Criterion) {
    let mesh = generate(Category::TriggerSprayer, 0).mesh;
    let mut group = slow_group(c, "render_points_800x600");
    for n in [100_000usize, 1_000_000, 5_000_000] {
        let (item, view) = points_scene(
            &mesh,
            n,
            &Style {
                color_by: ColorBy::Axis(1),
                map: ColorMap::Viridis,
                point_size: PointSize::Pixels(2.0),
                ..Style::default()
            },
        );
        let mut off = Offscreen::new().expect("a GPU adapter (software is fine)");
        eprintln!("adapter: {}", off.gpu.describe());
        group.throughput(Throughput::Elements(n as u64));
        group.bench_with_input(BenchmarkId::new("upload", n), &n, |b, _| {
            b.iter(|| {
                let id = off.add(&item);
                off.renderer.remove(id);
                // Uploads are queued as pending writes that hold their buffers until the
                // next submit; submit and wait, so the upload is complete and memory does
                // not pile up across iterations.
                off.gpu.queue.submit([]);
                off.gpu
                    .device
                    .poll(wgpu::PollType::wait_indefinitely())
                    .expect("device poll");
            });
        });
        off.add(&item);
        // The first frame builds targets and compiles shaders lazily on some drivers.
        off.render(&view).expect("first frame");
        group.bench_with_input(BenchmarkId::new("frame", n), &n, |b, _| {
            b.iter(|| off.render(&view).expect("frame"));
        });
    }
    group.finish();
}

/// The app's level of detail (`Renderer::set_point_budget`) on the adapter the app takes
/// (`render::gpu::for_long_running`: llvmpipe through GL on a machine without a GPU): frames
/// of 1M and 10M points while the camera moves (`MOVING_POINT_BUDGET`, 500k points drawn)
/// and at rest (every point).
fn level_of_detail(c: &mut Criterion) {
    let mesh = generate(Category::TriggerSprayer, 0).mesh;
    let mut group = slow_group(c, "render_lod_800x600");
    let gpu = tosc::render::Gpu::headless_long_running().expect("a GPU adapter");
    let mut off = Offscreen::with_gpu(gpu).expect("the pipelines");
    eprintln!("adapter: {}", off.gpu.describe());
    for n in [1_000_000usize, 10_000_000] {
        let (item, view) = points_scene(
            &mesh,
            n,
            &Style {
                point_size: PointSize::Pixels(2.0),
                ..Style::default()
            },
        );
        off.renderer.clear();
        off.add(&item);
        for (label, budget) in [("moving", Some(500_000)), ("resting", None)] {
            off.renderer.set_point_budget(budget);
            off.render(&view).expect("first frame");
            group.bench_with_input(BenchmarkId::new(label, n), &n, |b, _| {
                b.iter(|| off.render(&view).expect("frame"));
            });
        }
    }
    group.finish();
}

criterion_group!(benches, frames, level_of_detail);
criterion_main!(benches);
