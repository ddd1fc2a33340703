//! Criterion benches of the alignment and metric kernels, on inputs a Python peer script can
//! rebuild exactly (so `Open3D`, `point-cloud-utils` and `SciPy` can be timed on the same points).
//!
//! # Inputs
//! All clouds are `tosc::geom::sampling::sample_mesh(mesh, n, seed)` of
//! `../shared/data/objects/pybullet_mug.obj` (read with `tosc::cloud::io::read_mesh`), with
//! `n` ∈ {2048, 100 000}:
//! - ICP: source = seed 1; target = seed 2 moved by [`bench_transform`]: scale 1.05,
//!   rotation 5° about the unit vector along (1, 2, 3), translation (0.005, −0.003, 0.004) m,
//!   i.e. `target = 1.05 · R · p + t` (a refinement-sized offset for a 10 cm mug: larger
//!   ones leave plain ICP crawling for all 30 iterations, and the timing then measures
//!   off-surface kd-tree queries). Initial transform: identity.
//!   - `icp/fixed30`: `icp_from` with [`Pairing::SourceToTarget`], `with_scale`, no trimming,
//!     `tolerance = 0`, exactly 30 iterations: comparable to `Open3D`
//!     `registration_icp(source, target, max_correspondence_distance = 1.0, init = eye(4),
//!     TransformationEstimationPointToPoint(with_scaling = True),
//!     ICPConvergenceCriteria(relative_fitness = 0, relative_rmse = 0, max_iteration = 30))`
//!     (includes building the kd-tree on the target, as `Open3D` does).
//!   - `icp/multi_start`: `icp` with `IcpParams::default()` (target → source pairs, a
//!     complete target: principal-frame starts, then the refinement).
//!   - `icp/single_view`: `icp` with the defaults, the mug's complete cloud onto one scanner
//!     view (see [`single_view`]): view starts, visible-source term, refinement.
//!   - `icp/warm_start`: the app's interactive re-run on the same single view: `icp_from`
//!     from the previous result (with task masks) after `w_task` changed from 1 to 3, the
//!     refinement alone (`max_iterations: 0`, as `icp_from`'s docs advise).
//! - Metrics: prediction = seed 3, ground truth = seed 4, no normalisation.
//!   - `metrics/chamfer_fscore`: both nearest-neighbour passes (kd-tree builds included),
//!     CD-ℓ1, CD-ℓ2 and F-Score@0.001 m: comparable to `point-cloud-utils`
//!     `chamfer_distance(a, b)` plus `one_sided_distance` both ways for the F-Score.
//!   - `metrics/dcd`: the same passes plus the density-aware chamfer distance (α = 1000).
//!   - `metrics/all_unit_sphere`: `completion_metrics` with the defaults (unit-sphere
//!     normalisation, τ = 0.01, DCD).
//! - kd-tree: points = seed 3.
//!   - `kdtree/build`: `KdTree::new` (`SciPy` `cKDTree(points)`).
//!   - `kdtree/knn16_all`: `knn_all(points, 16)` on a built tree, every point querying
//!     (`SciPy` `tree.query(points, k=16, workers=-1)`).
//!   - `kdtree/nearest_all`: `nearest_all(queries)` with queries = seed 4 (scipy
//!     `tree.query(queries, k=1, workers=-1)`).
// Fixture failures should abort the bench run.
#![allow(missing_docs, clippy::expect_used)]

use std::hint::black_box;
use std::path::Path;
use std::time::Duration;

use criterion::measurement::WallTime;
use criterion::{
    BenchmarkGroup, BenchmarkId, Criterion, Throughput, criterion_group, criterion_main,
};
use nalgebra::{Rotation3, Unit, Vector3};
use tosc::cloud::io::read_mesh;
use tosc::geom::icp::{IcpParams, Pairing, TaskMasks, icp, icp_from};
use tosc::geom::kdtree::KdTree;
use tosc::geom::metrics::{DcdParams, MetricsParams, NearestPairs, completion_metrics};
use tosc::geom::sampling::{resample, sample_mesh};
use tosc::geom::umeyama::Similarity;
use tosc::shapes::{ScanParams, scan};

const MESH: &str = "pybullet_mug.obj";
const SIZES: [usize; 2] = [2048, 100_000];

fn sample(n: usize, seed: u64) -> Vec<[f32; 3]> {
    let path = format!(
        "{}/../shared/data/objects/{MESH}",
        env!("CARGO_MANIFEST_DIR")
    );
    let mesh = read_mesh(Path::new(&path)).expect("the bench mesh loads");
    sample_mesh(&mesh, n, seed)
        .expect("the bench mesh has area")
        .positions
}

/// The transform from source to target in the ICP benches.
fn bench_transform() -> Similarity {
    let axis = Unit::new_normalize(Vector3::new(1.0, 2.0, 3.0));
    let r = Rotation3::from_axis_angle(&axis, 5f64.to_radians());
    Similarity::from_parts(1.05, r.matrix(), &Vector3::new(0.005, -0.003, 0.004))
}

/// The app's case: the mug's complete cloud (2048 of the scanner's 16384 points) moved by
/// [`view_transform`] onto one scanner view (seed 0, defaults: 1 mm noise, 10 % occlusion,
/// 2048 points), with task masks (source, target): the points above the mug's mid-height
/// (object frame), a stand-in for a detected task region.
#[allow(clippy::type_complexity)]
fn single_view() -> (Vec<[f32; 3]>, Vec<[f32; 3]>, (Vec<bool>, Vec<bool>)) {
    let path = format!(
        "{}/../shared/data/objects/{MESH}",
        env!("CARGO_MANIFEST_DIR")
    );
    let mesh = read_mesh(Path::new(&path)).expect("the bench mesh loads");
    let params = ScanParams {
        views: 1,
        ..ScanParams::default()
    };
    let view = scan(&mesh, &params)
        .expect("the bench mesh scans")
        .remove(0);
    let complete = resample(&view.complete, 2048, 0).expect("non-empty");
    let (lo, hi) = complete
        .positions
        .iter()
        .fold((f32::MAX, f32::MIN), |(lo, hi), p| {
            (lo.min(p[2]), hi.max(p[2]))
        });
    let upper =
        |pts: &[[f32; 3]]| -> Vec<bool> { pts.iter().map(|p| p[2] > 0.5 * (lo + hi)).collect() };
    let masks = (upper(&complete.positions), upper(&view.partial.positions));
    (
        view_transform().apply_all(&complete.positions),
        view.partial.positions,
        masks,
    )
}

/// Rotation vector (0.3, 0.4, −0.2) rad, scale 1.5, translation (0.1, −0.05, 0.02) m.
fn view_transform() -> Similarity {
    let r = Rotation3::new(Vector3::new(0.3, 0.4, -0.2));
    Similarity::from_parts(1.5, r.matrix(), &Vector3::new(0.1, -0.05, 0.02))
}

fn configure<'a>(c: &'a mut Criterion, name: &str) -> BenchmarkGroup<'a, WallTime> {
    let mut g = c.benchmark_group(name);
    g.sample_size(10)
        .warm_up_time(Duration::from_secs(1))
        .measurement_time(Duration::from_secs(4));
    g
}

fn bench_icp(c: &mut Criterion) {
    let mut g = configure(c, "icp");
    let truth = bench_transform();
    for n in SIZES {
        let source = sample(n, 1);
        let target = truth.apply_all(&sample(n, 2));
        let fixed = IcpParams {
            pairing: Pairing::SourceToTarget,
            multi_start: false,
            tolerance: 0.0,
            max_iterations: 30,
            plane_iterations: 0,
            ..IcpParams::default()
        };
        g.throughput(Throughput::Elements(n as u64));
        g.bench_with_input(BenchmarkId::new("fixed30", n), &n, |b, _| {
            b.iter(|| {
                icp_from(
                    black_box(&source),
                    black_box(&target),
                    None,
                    &Similarity::IDENTITY,
                    &fixed,
                )
                .expect("bench ICP runs")
            });
        });
        if n == 2048 {
            let params = IcpParams::default();
            g.bench_with_input(BenchmarkId::new("multi_start", n), &n, |b, _| {
                b.iter(|| {
                    icp(black_box(&source), black_box(&target), None, &params)
                        .expect("bench ICP runs")
                });
            });
            let (source, target, masks) = single_view();
            g.bench_with_input(BenchmarkId::new("single_view", n), &n, |b, _| {
                b.iter(|| {
                    icp(black_box(&source), black_box(&target), None, &params)
                        .expect("bench ICP runs")
                });
            });
            // The app's re-run: w_task changed, re-aligned from the previous result.
            let task = TaskMasks {
                source: &masks.0,
                target: &masks.1,
            };
            let previous = icp(&source, &target, Some(task), &params).expect("bench ICP runs");
            let rerun = IcpParams {
                w_task: 3.0,
                max_iterations: 0,
                ..params
            };
            g.bench_with_input(BenchmarkId::new("warm_start", n), &n, |b, _| {
                b.iter(|| {
                    icp_from(
                        black_box(&source),
                        black_box(&target),
                        Some(task),
                        &previous.transform,
                        &rerun,
                    )
                    .expect("bench ICP runs")
                });
            });
        }
    }
    g.finish();
}

fn bench_metrics(c: &mut Criterion) {
    let mut g = configure(c, "metrics");
    for n in SIZES {
        let pred = sample(n, 3);
        let gt = sample(n, 4);
        g.throughput(Throughput::Elements(n as u64));
        g.bench_with_input(BenchmarkId::new("chamfer_fscore", n), &n, |b, _| {
            b.iter(|| {
                let nn =
                    NearestPairs::compute(black_box(&pred), black_box(&gt)).expect("non-empty");
                (nn.cd_l1(), nn.cd_l2(), nn.fscore(0.001))
            });
        });
        if n == 2048 {
            g.bench_with_input(BenchmarkId::new("dcd", n), &n, |b, _| {
                b.iter(|| {
                    let nn =
                        NearestPairs::compute(black_box(&pred), black_box(&gt)).expect("non-empty");
                    nn.dcd(&DcdParams::default())
                });
            });
            let params = MetricsParams::default();
            g.bench_with_input(BenchmarkId::new("all_unit_sphere", n), &n, |b, _| {
                b.iter(|| {
                    completion_metrics(black_box(&pred), black_box(&gt), &params).expect("valid")
                });
            });
        }
    }
    g.finish();
}

fn bench_kdtree(c: &mut Criterion) {
    let mut g = configure(c, "kdtree");
    for n in SIZES {
        let points = sample(n, 3);
        let queries = sample(n, 4);
        let tree = KdTree::new(&points);
        g.throughput(Throughput::Elements(n as u64));
        g.bench_with_input(BenchmarkId::new("build", n), &n, |b, _| {
            b.iter(|| KdTree::new(black_box(&points)));
        });
        g.bench_with_input(BenchmarkId::new("knn16_all", n), &n, |b, _| {
            b.iter(|| tree.knn_all(black_box(&points), 16));
        });
        g.bench_with_input(BenchmarkId::new("nearest_all", n), &n, |b, _| {
            b.iter(|| tree.nearest_all(black_box(&queries)));
        });
    }
    g.finish();
}

criterion_group!(benches, bench_icp, bench_metrics, bench_kdtree);
criterion_main!(benches);
