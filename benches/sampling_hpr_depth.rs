//! Criterion benches of the sampling, HPR, viewpoint and depth kernels on sampled real
//! meshes. `cargo bench --bench sampling_hpr_depth` (about two minutes).
//!
//! The inputs are written first, deterministically, to `out/bench-inputs/` (`*.npy`, f32
//! N×3, plus `manifest.json` with every parameter: cameras, radii, sizes), so a Python
//! peer script can time `Open3D` on exactly the same inputs and operations.
#![allow(missing_docs, clippy::unwrap_used, clippy::expect_used)]

use std::hint::black_box;
use std::path::{Path, PathBuf};
use std::time::Duration;

use criterion::{BenchmarkId, Criterion, criterion_group, criterion_main};
use glam::Vec3;
use npyz::WriterBuilder;
use serde_json::json;
use tosc::cloud::TriMesh;
use tosc::cloud::io::read_mesh;
use tosc::geom::camera::{Camera, Intrinsics};
use tosc::geom::depth::{SplatParams, SplatRadius, render_cloud, render_mesh};
use tosc::geom::hpr::{DEFAULT_GAMMA, HprRadius, flip_radius, hpr};
use tosc::geom::normals::{NormalOrientation, estimate_normals};
use tosc::geom::sampling::{fps, sample_mesh, voxel_downsample};
use tosc::geom::viewpoint::{ViewpointParams, best_viewpoint};

const OBJECTS: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/assets/objects");
const INPUTS: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/out/bench-inputs");
/// Seed of every sampled input.
const SEED: u64 = 1;
/// Camera distance from the cloud's centroid for HPR and the depth renders, metres.
const CAMERA_DISTANCE: f32 = 0.5;
const VOXEL: f32 = 0.005;
const NORMAL_K: usize = 16;
const SPLAT_PX: f32 = 2.0;
const VIEW_DIRECTIONS: usize = 64;

fn mesh(name: &str) -> TriMesh {
    read_mesh(&Path::new(OBJECTS).join(name)).unwrap()
}

fn centroid(points: &[[f32; 3]]) -> Vec3 {
    points.iter().fold(Vec3::ZERO, |s, p| s + Vec3::from(*p)) / points.len() as f32
}

fn write_npy(path: &Path, points: &[[f32; 3]]) {
    let file = std::io::BufWriter::new(std::fs::File::create(path).unwrap());
    let mut w = npyz::WriteOptions::new()
        .default_dtype()
        .shape(&[points.len() as u64, 3])
        .writer(file)
        .begin_nd()
        .unwrap();
    w.extend(points.iter().flatten().copied()).unwrap();
    w.finish().unwrap();
}

/// A named input cloud, its HPR camera (`+x` of the centroid at [`CAMERA_DISTANCE`]) and
/// the flipping radius that the default γ gives there.
struct Input {
    name: String,
    points: Vec<[f32; 3]>,
    camera_pos: [f32; 3],
    hpr_radius: f32,
}

fn input(mesh_name: &str, n: usize) -> Input {
    let points = sample_mesh(&mesh(mesh_name), n, SEED).unwrap().positions;
    let c = centroid(&points);
    let camera_pos = (c + Vec3::X * CAMERA_DISTANCE).to_array();
    let max_len = points
        .iter()
        .map(|p| f64::from(Vec3::from(*p).distance(Vec3::from(camera_pos))))
        .fold(0.0, f64::max);
    let hpr_radius = flip_radius(HprRadius::Gamma(DEFAULT_GAMMA), max_len).unwrap() as f32;
    let stem = mesh_name.split('.').next().unwrap();
    Input {
        name: format!("{stem}_{n}"),
        points,
        camera_pos,
        hpr_radius,
    }
}

fn depth_camera(inp: &Input) -> Camera {
    Camera::looking_at(
        Intrinsics::default(),
        inp.camera_pos,
        centroid(&inp.points).to_array(),
    )
}

/// Writes the inputs and the manifest once per run.
fn write_inputs(inputs: &[&Input], mesh_cam: &Camera, mesh_name: &str) {
    let dir = PathBuf::from(INPUTS);
    std::fs::create_dir_all(&dir).unwrap();
    let clouds: Vec<_> = inputs
        .iter()
        .map(|inp| {
            let file = format!("{}.npy", inp.name);
            write_npy(&dir.join(&file), &inp.points);
            json!({
                "name": inp.name, "file": file, "points": inp.points.len(),
                "hpr_camera": inp.camera_pos, "hpr_radius": inp.hpr_radius,
                "hpr_gamma": DEFAULT_GAMMA, "depth_camera": depth_camera(inp),
            })
        })
        .collect();
    let manifest = json!({
        "seed": SEED,
        "sampling": "tosc::geom::sampling::sample_mesh (area-weighted, ChaCha8)",
        "clouds": clouds,
        "fps": {"512_from_2048": {"cloud": inputs[0].name, "n": 512, "start_index": 0},
                "2048_from_100000": {"cloud": inputs[1].name, "n": 2048, "start_index": 0}},
        "voxel_size": VOXEL,
        "normals_k": NORMAL_K,
        "splat_radius_px": SPLAT_PX,
        "viewpoint_directions": VIEW_DIRECTIONS,
        "mesh_render": {"mesh": format!("../shared/data/objects/{mesh_name}"), "camera": mesh_cam},
    });
    std::fs::write(
        dir.join("manifest.json"),
        serde_json::to_string_pretty(&manifest).unwrap(),
    )
    .unwrap();
}

fn benches(c: &mut Criterion) {
    let small = input("robosuite_bottle.stl", 2048);
    let large = input("robosuite_bottle.stl", 100_000);
    let mug = mesh("pybullet_mug.obj");
    let mug_c = Vec3::from(mug.bounds().unwrap().center());
    let mug_cam = Camera::looking_at(
        Intrinsics::default(),
        (mug_c + Vec3::new(0.3, 0.2, 1.0).normalize() * CAMERA_DISTANCE).to_array(),
        mug_c.to_array(),
    );
    write_inputs(&[&small, &large], &mug_cam, "pybullet_mug.obj");

    let mut g = c.benchmark_group("fps");
    g.bench_function("512_from_2048", |b| {
        b.iter(|| fps(black_box(&small.points), 512, 0).unwrap());
    });
    g.bench_function("2048_from_100k", |b| {
        b.iter(|| fps(black_box(&large.points), 2048, 0).unwrap());
    });
    g.finish();

    let large_cloud = sample_mesh(&mesh("robosuite_bottle.stl"), 100_000, SEED).unwrap();
    c.benchmark_group("voxel").bench_function("5mm_100k", |b| {
        b.iter(|| voxel_downsample(black_box(&large_cloud), VOXEL).unwrap());
    });

    let mut g = c.benchmark_group("normals_k16");
    for inp in [&small, &large] {
        g.bench_function(BenchmarkId::from_parameter(inp.points.len()), |b| {
            b.iter(|| {
                estimate_normals(
                    black_box(&inp.points),
                    NORMAL_K,
                    NormalOrientation::Unoriented,
                )
                .unwrap()
            });
        });
    }
    g.finish();

    let mut g = c.benchmark_group("hpr");
    for inp in [&small, &large] {
        g.bench_function(BenchmarkId::from_parameter(inp.points.len()), |b| {
            b.iter(|| {
                hpr(
                    black_box(&inp.points),
                    inp.camera_pos,
                    HprRadius::Radius(inp.hpr_radius),
                )
                .unwrap()
            });
        });
    }
    // The alternative the hand-written hull replaced: parry3d's quickhull (f32) on the same
    // flipped points plus the camera.
    let flipped: Vec<Vec3> = large
        .points
        .iter()
        .map(|p| {
            let q = f64_vec(*p) - f64_vec(large.camera_pos);
            let l = q.length();
            (q * (2.0 * f64::from(large.hpr_radius) / l - 1.0)).as_vec3()
        })
        .chain([Vec3::ZERO])
        .collect();
    g.bench_function("parry3d_hull_100000", |b| {
        b.iter(|| parry3d::transformation::try_convex_hull(black_box(&flipped)).map(|h| h.0.len()));
    });
    g.finish();

    c.benchmark_group("viewpoint")
        .bench_function("2048_64dirs", |b| {
            let params = ViewpointParams {
                directions: VIEW_DIRECTIONS,
                ..ViewpointParams::default()
            };
            b.iter(|| best_viewpoint(black_box(&small.points), &params).unwrap());
        });

    let mut g = c.benchmark_group("render_cloud_2px");
    let splat = SplatParams {
        radius: SplatRadius::Pixels(SPLAT_PX),
    };
    for inp in [&small, &large] {
        let cam = depth_camera(inp);
        g.bench_function(BenchmarkId::from_parameter(inp.points.len()), |b| {
            b.iter(|| render_cloud(black_box(&inp.points), &cam, &splat));
        });
    }
    g.finish();

    c.benchmark_group("render_mesh")
        .bench_function("pybullet_mug_400x300", |b| {
            b.iter(|| render_mesh(black_box(&mug), &mug_cam).unwrap());
        });
}

fn f64_vec(p: [f32; 3]) -> glam::DVec3 {
    glam::DVec3::new(f64::from(p[0]), f64::from(p[1]), f64::from(p[2]))
}

criterion_group! {
    name = group;
    config = Criterion::default()
        .sample_size(10)
        .warm_up_time(Duration::from_millis(500))
        .measurement_time(Duration::from_secs(3));
    targets = benches
}
criterion_main!(group);
