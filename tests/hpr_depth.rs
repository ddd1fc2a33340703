//! Hidden Point Removal, viewpoint search, sampling, normals and depth images on real
//! meshes (assets/objects, copies of ../shared/data/objects) and shapes with known answers.
// The helpers outside #[test] functions are test code too.
#![allow(clippy::unwrap_used, clippy::float_cmp)]

use std::path::Path;

use glam::Vec3;
use parry3d::query::{Ray, RayCast};
use tosc::cloud::TriMesh;
use tosc::cloud::io::read_mesh;
use tosc::geom::camera::{Camera, Intrinsics};
use tosc::geom::depth::mesh_shape;
use tosc::geom::hpr::{HprRadius, hpr};
use tosc::geom::sampling::sample_mesh;
use tosc::geom::viewpoint::{fibonacci_sphere, fit_distance};

const OBJECTS: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/assets/objects");

/// A real mesh, scaled to about 0.2 m across if it is a toy-sized file (pybullet's mug).
fn mesh(name: &str) -> TriMesh {
    let mut m = read_mesh(&Path::new(OBJECTS).join(name)).unwrap();
    let diag = m.bounds().unwrap().diagonal();
    if diag > 0.6 {
        m.scale(0.2 / diag);
    }
    m
}

fn centroid(points: &[[f32; 3]]) -> Vec3 {
    points.iter().fold(Vec3::ZERO, |s, p| s + Vec3::from(*p)) / points.len() as f32
}

/// Ground truth: a surface sample is visible when the ray from the camera reaches it
/// before any other part of the mesh (0.1 mm slack for the sample's own triangle).
fn raycast_visible(shape: &parry3d::shape::TriMesh, points: &[[f32; 3]], cam: Vec3) -> Vec<bool> {
    points
        .iter()
        .map(|p| {
            let to = Vec3::from(*p) - cam;
            let d = to.length();
            let ray = Ray::new(cam, to / d);
            shape
                .cast_local_ray(&ray, d, false)
                .is_none_or(|t| t >= d - 1e-4)
        })
        .collect()
}

/// Precision, recall and F1 of `found` (sorted indices) against `truth`.
fn prf(found: &[usize], truth: &[bool]) -> (f64, f64, f64) {
    let tp = found.iter().filter(|&&i| truth[i]).count() as f64;
    let positives = truth.iter().filter(|&&t| t).count() as f64;
    let (p, r) = (tp / found.len().max(1) as f64, tp / positives.max(1.0));
    (p, r, 2.0 * p * r / (p + r).max(1e-12))
}

/// Prints HPR's agreement with ray-cast visibility per γ; the data behind
/// `hpr::DEFAULT_GAMMA`. Run with `cargo test --test hpr_depth -- --ignored --nocapture`.
#[test]
#[ignore = "study, prints a table"]
fn hpr_gamma_study() {
    let names = [
        "robosuite_bottle.stl",
        "robosuite_can.stl",
        "pybullet_mug.obj",
        "metaworld_cup.stl",
        "metaworld_hammerhead.stl",
    ];
    let gammas = [0.5f32, 1.0, 1.5, 2.0, 2.5, 3.0, 4.0];
    for n in [2048usize, 20_000] {
        for fit in [true, false] {
            println!(
                "n = {n}, camera at {}",
                if fit { "fitted distance" } else { "0.5 m" }
            );
            let mut table = vec![(0.0, 0.0, 0.0, 0.0); gammas.len()];
            let mut views = 0.0;
            for name in names {
                let m = mesh(name);
                let shape = mesh_shape(&m).unwrap();
                let cloud = sample_mesh(&m, n, 3).unwrap();
                let c = centroid(&cloud.positions);
                let radius = cloud
                    .positions
                    .iter()
                    .map(|p| Vec3::from(*p).distance(c))
                    .fold(0.0f32, f32::max);
                let dist = if fit {
                    fit_distance(radius, &Intrinsics::default())
                } else {
                    0.5
                };
                for dir in fibonacci_sphere(8) {
                    let cam = c + Vec3::from(dir) * dist;
                    let truth = raycast_visible(&shape, &cloud.positions, cam);
                    views += 1.0;
                    for (g, row) in gammas.iter().zip(&mut table) {
                        let v =
                            hpr(&cloud.positions, cam.to_array(), HprRadius::Gamma(*g)).unwrap();
                        let (p, r, f) = prf(&v, &truth);
                        row.0 += p;
                        row.1 += r;
                        row.2 += f;
                        row.3 += v.len() as f64 / truth.iter().filter(|&&t| t).count() as f64;
                    }
                }
            }
            println!("  gamma precision recall F1 found/true");
            for (g, row) in gammas.iter().zip(&table) {
                println!(
                    "  {g:4.1}  {:.3}     {:.3}  {:.3}  {:.3}",
                    row.0 / views,
                    row.1 / views,
                    row.2 / views,
                    row.3 / views
                );
            }
        }
    }
}

/// Prints, per γ, how far the viewpoint search lands from the direction a partial cloud
/// was scanned from (ray-cast visible part of a dense sample, resampled to 2048 points as
/// the paper does). Run like `hpr_gamma_study`.
#[test]
#[ignore = "study, prints a table"]
fn viewpoint_gamma_study() {
    use tosc::geom::sampling::resample;
    use tosc::geom::viewpoint::{ViewpointParams, best_viewpoint};
    let names = [
        "robosuite_bottle.stl",
        "robosuite_can.stl",
        "pybullet_mug.obj",
        "metaworld_cup.stl",
        "metaworld_hammerhead.stl",
    ];
    let gammas = [0.25f32, 0.5, 1.0, 1.5, 2.0, 3.0];
    let mut err = vec![Vec::new(); gammas.len()];
    let mut frac = vec![0.0f64; gammas.len()];
    for name in names {
        let m = mesh(name);
        let shape = mesh_shape(&m).unwrap();
        let dense = sample_mesh(&m, 20_000, 5).unwrap();
        let c = centroid(&dense.positions);
        let radius = dense
            .positions
            .iter()
            .map(|p| Vec3::from(*p).distance(c))
            .fold(0.0f32, f32::max);
        for scan in fibonacci_sphere(6) {
            let cam = c + Vec3::from(scan) * fit_distance(radius, &Intrinsics::default());
            let seen = raycast_visible(&shape, &dense.positions, cam);
            let keep: Vec<usize> = (0..seen.len()).filter(|&i| seen[i]).collect();
            let partial = resample(&dense.select(&keep), 2048, 1).unwrap();
            for (k, g) in gammas.iter().enumerate() {
                let params = ViewpointParams {
                    directions: 128,
                    hpr: HprRadius::Gamma(*g),
                    side_hpr: None,
                    smoothing_passes: 0,
                    ..Default::default()
                };
                let v = best_viewpoint(&partial.positions, &params).unwrap();
                err[k].push(
                    Vec3::from(v.direction)
                        .angle_between(Vec3::from(scan))
                        .to_degrees(),
                );
                frac[k] += v.visible.len() as f64 / 2048.0;
            }
        }
    }
    println!("gamma  median-angle  mean-angle  max-angle  visible-fraction");
    for (k, g) in gammas.iter().enumerate() {
        let e = &mut err[k];
        e.sort_by(f32::total_cmp);
        let mean = e.iter().sum::<f32>() / e.len() as f32;
        println!(
            "{g:4.1}   {:6.1}        {:6.1}      {:6.1}     {:.3}",
            e[e.len() / 2],
            mean,
            e[e.len() - 1],
            frac[k] / e.len() as f64
        );
    }
}

/// The unit sphere of radius `r` sampled uniformly (Fibonacci spiral).
fn sphere(n: usize, r: f32) -> Vec<[f32; 3]> {
    fibonacci_sphere(n)
        .iter()
        .map(|d| d.map(|c| c * r))
        .collect()
}

fn unit(v: [f32; 3]) -> Vec3 {
    Vec3::from(v).normalize()
}

#[test]
fn hpr_on_a_sphere_matches_the_visible_cap() {
    // From distance d the visible cap of a sphere of radius r is the fraction (1 − r/d)/2
    // of its area. HPR also keeps the ring of samples just past the horizon (they are
    // corners of the hull's cone), about one sample spacing wide: 1–2.5 % of the points
    // at these densities, so the tolerance is 2.5 percentage points.
    let r = 0.1;
    for (n, d) in [(10_000, 0.3f32), (10_000, 1.0), (2048, 0.5)] {
        let pts = sphere(n, r);
        let cam = unit([0.3, -0.4, 0.8]) * d;
        for gamma in [0.5, tosc::geom::hpr::DEFAULT_GAMMA, 2.0] {
            let v = hpr(&pts, cam.to_array(), HprRadius::Gamma(gamma)).unwrap();
            let frac = v.len() as f32 / n as f32;
            let truth = (1.0 - r / d) / 2.0;
            assert!(
                (frac - truth).abs() < 0.025,
                "n {n} d {d} γ {gamma}: {frac} vs {truth}"
            );
            // Every visible point faces the camera, or lies in the ring past the horizon
            // (two sample spacings of √(4π/n) rad).
            let limit = (r / d).acos() + 2.0 * (4.0 * std::f32::consts::PI / n as f32).sqrt();
            for &i in &v {
                assert!(Vec3::from(pts[i]).angle_between(cam) < limit);
            }
            assert!(v.windows(2).all(|w| w[0] < w[1]));
        }
        // The radius given directly: the same as the equivalent γ.
        let max_len = pts
            .iter()
            .map(|p| Vec3::from(*p).distance(cam))
            .fold(0.0f32, f32::max);
        let by_radius = hpr(
            &pts,
            cam.to_array(),
            HprRadius::Radius(max_len * 10f32.powf(1.5)),
        )
        .unwrap();
        let by_gamma = hpr(&pts, cam.to_array(), HprRadius::Gamma(1.5)).unwrap();
        let common = by_radius
            .iter()
            .filter(|i| by_gamma.binary_search(i).is_ok())
            .count();
        assert!(common as f32 > 0.99 * by_gamma.len() as f32);
    }
}

#[test]
fn hpr_from_inside_a_sphere_sees_everything() {
    // From the centre every point of a sphere is visible; the flipped points all lie on
    // one sphere around the camera, so all are hull vertices.
    let pts = sphere(3000, 0.1);
    let v = hpr(&pts, [0.0; 3], HprRadius::default()).unwrap();
    assert_eq!(v.len(), 3000);
}

#[test]
fn hpr_matches_qhull_on_the_bench_input() {
    // The bench's 2048-point bottle sample (seed 1), camera 0.5 m along +x of the
    // centroid, R from the default γ: Open3D 0.20's hidden_point_removal (qhull) finds
    // 906 visible points on exactly this input (and 43151 on the 100k one).
    let pts = sample_mesh(&mesh("robosuite_bottle.stl"), 2048, 1)
        .unwrap()
        .positions;
    let cam = centroid(&pts) + Vec3::X * 0.5;
    let max_len = pts
        .iter()
        .map(|p| f64::from(Vec3::from(*p).distance(cam)))
        .fold(0.0, f64::max);
    let r = tosc::geom::hpr::flip_radius(HprRadius::Gamma(1.5), max_len).unwrap() as f32;
    let v = hpr(&pts, cam.to_array(), HprRadius::Radius(r)).unwrap();
    assert_eq!(v.len(), 906);
}

#[test]
fn hpr_agrees_with_ray_casting_on_a_real_mesh() {
    // Surface samples of the robosuite bottle, seen from 6 directions at 0.4 m: HPR's
    // visible set against the mesh's own ray-cast visibility (hpr_gamma_study has the
    // full table; F1 ≈ 0.9 at this density for the default γ).
    let m = mesh("robosuite_bottle.stl");
    let shape = mesh_shape(&m).unwrap();
    let cloud = sample_mesh(&m, 4096, 11).unwrap();
    let c = centroid(&cloud.positions);
    for dir in fibonacci_sphere(6) {
        let cam = c + Vec3::from(dir) * 0.4;
        let truth = raycast_visible(&shape, &cloud.positions, cam);
        let v = hpr(&cloud.positions, cam.to_array(), HprRadius::default()).unwrap();
        let (p, r, f1) = prf(&v, &truth);
        assert!(
            f1 > 0.85 && p > 0.85 && r > 0.8,
            "{dir:?}: precision {p} recall {r} F1 {f1}"
        );
    }
}

#[test]
fn hpr_rejects_degenerate_input() {
    use tosc::geom::hpr::HprError;
    let cam = [0.0, 0.0, 1.0];
    let three = [[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]];
    assert_eq!(
        hpr(&three, cam, HprRadius::default()),
        Err(HprError::TooFewPoints { got: 3 })
    );
    let plane: Vec<[f32; 3]> = (0..100)
        .map(|i| [(i % 10) as f32 * 0.01, (i / 10) as f32 * 0.01, 0.2])
        .collect();
    let err = hpr(&plane, cam, HprRadius::default()).unwrap_err();
    assert!(
        matches!(&err, HprError::Degenerate { detail } if detail.contains("coplanar")),
        "{err}"
    );
    let line: Vec<[f32; 3]> = (0..10).map(|i| [i as f32 * 0.01, 0.0, 0.0]).collect();
    assert!(matches!(
        hpr(&line, cam, HprRadius::default()),
        Err(HprError::Degenerate { .. })
    ));
    let pts = sphere(100, 0.1);
    assert!(matches!(
        hpr(&pts, cam, HprRadius::Gamma(0.0)),
        Err(HprError::InvalidRadius { .. })
    ));
    assert!(matches!(
        hpr(&pts, cam, HprRadius::Radius(0.5)),
        Err(HprError::InvalidRadius { .. })
    ));
    assert!(matches!(
        hpr(&pts, pts[7], HprRadius::default()),
        Err(HprError::PointAtCamera { index: 7 })
    ));
    let mut nan = pts.clone();
    nan[3][1] = f32::NAN;
    assert!(matches!(
        hpr(&nan, cam, HprRadius::default()),
        Err(HprError::NonFinite { .. })
    ));
}

#[test]
fn hpr_gives_coincident_points_one_verdict() {
    // A resampled cloud repeats points: each copy gets its original's verdict.
    let pts = sphere(1000, 0.1);
    let doubled: Vec<[f32; 3]> = pts.iter().chain(&pts).copied().collect();
    let cam = [0.0, 0.2, 0.3];
    let once = hpr(&pts, cam, HprRadius::default()).unwrap();
    let twice = hpr(&doubled, cam, HprRadius::default()).unwrap();
    let expected: Vec<usize> = once
        .iter()
        .copied()
        .chain(once.iter().map(|i| i + 1000))
        .collect();
    assert_eq!(twice, expected);
}

/// The ray-cast visible part of a dense sample of `m` seen from `eye`, resampled to 2048
/// points: a single-view partial cloud as the paper's input.
fn scan(m: &TriMesh, eye_dir: Vec3, distance: f32) -> Vec<[f32; 3]> {
    let shape = mesh_shape(m).unwrap();
    let dense = sample_mesh(m, 20_000, 5).unwrap();
    let eye = centroid(&dense.positions) + eye_dir * distance;
    let seen = raycast_visible(&shape, &dense.positions, eye);
    let keep: Vec<usize> = (0..seen.len()).filter(|&i| seen[i]).collect();
    tosc::geom::sampling::resample(&dense.select(&keep), 2048, 1)
        .unwrap()
        .positions
}

#[test]
fn viewpoint_search_faces_the_kept_side() {
    use tosc::geom::viewpoint::{ViewpointParams, best_viewpoint};
    let params = ViewpointParams::default();
    // Real meshes with the half below the centroid along x, y or z removed: the camera
    // ends up on the kept side (25–70° off the axis: oblique views see the most).
    for name in [
        "robosuite_bottle.stl",
        "pybullet_mug.obj",
        "metaworld_hammerhead.stl",
    ] {
        let full = sample_mesh(&mesh(name), 6000, 2).unwrap();
        let c = centroid(&full.positions);
        for axis in 0..3 {
            let keep: Vec<usize> = (0..full.len())
                .filter(|&i| full.positions[i][axis] > c[axis])
                .collect();
            let half = tosc::geom::sampling::resample(&full.select(&keep), 2048, 0).unwrap();
            let v = best_viewpoint(&half.positions, &params).unwrap();
            assert!(
                v.direction[axis] > 0.25,
                "{name} axis {axis}: chose {:?}",
                v.direction
            );
        }
    }
    // A sphere with the cap below z = −0.3r removed: seen from above. (A thin hemisphere
    // would be seen from below: the inside of a bowl is all visible, and HPR agrees.)
    let cap: Vec<[f32; 3]> = sphere(6000, 0.1)
        .into_iter()
        .filter(|p| p[2] > -0.03)
        .collect();
    let v = best_viewpoint(&cap, &params).unwrap();
    assert!(v.direction[2] > 0.9, "chose {:?}", v.direction);

    // The whole search is kept and consistent with the choice: the first direction seeing
    // the most within the chosen side's hemisphere.
    assert_eq!(v.scores.len(), params.directions);
    let side = Vec3::from(v.side);
    let best = v
        .scores
        .iter()
        .filter(|s| Vec3::from(s.0).dot(side) > 0.0)
        .map(|s| s.1)
        .max()
        .unwrap();
    assert_eq!(v.visible.len(), best);
    assert_eq!(
        v.scores
            .iter()
            .find(|s| s.1 == best && Vec3::from(s.0).dot(side) > 0.0)
            .map(|s| s.0),
        Some(v.direction)
    );
    // The camera sits on the chosen direction and sees the target at the image centre.
    let cam = v.camera(Intrinsics::default());
    let (u, w, z) = cam.project(Vec3::from(v.target)).unwrap();
    assert!((u - 200.0).abs() < 0.01 && (w - 150.0).abs() < 0.01 && (z - v.distance).abs() < 1e-5);
    assert_eq!(best_viewpoint(&cap, &params).unwrap(), v);

    // Single-view scans: the search lands near the scan direction (viewpoint_gamma_study:
    // median 16°, worst 48° over 30 clean scans with the plain rule).
    for (name, dir) in [
        ("pybullet_mug.obj", unit([0.2, 0.5, 0.8])),
        ("metaworld_hammerhead.stl", unit([1.0, 0.1, 0.0])),
    ] {
        let partial = scan(&mesh(name), dir, 0.3);
        let v = best_viewpoint(&partial, &params).unwrap();
        let angle = Vec3::from(v.direction).angle_between(dir).to_degrees();
        assert!(
            angle < 35.0,
            "{name}: chose {:?}, {angle}° from the scan direction",
            v.direction
        );
    }
    // The virtual scanner's noisy, occluded views (viewpoint_two_radius_study: median 11°,
    // worst 54° over 80 scans): the median of these 16 stays under 20°, none goes behind.
    let mut errors = Vec::new();
    for name in ["pybullet_mug.obj", "robosuite_bottle.stl"] {
        let m = mesh(name);
        let c = Vec3::from(m.bounds().unwrap().center());
        let scans = tosc::shapes::scan(
            &m,
            &tosc::shapes::ScanParams {
                views: 8,
                seed: 3,
                ..Default::default()
            },
        )
        .unwrap();
        for s in scans {
            let dir = (Vec3::from(s.camera.pose.position) - c).normalize();
            let v = best_viewpoint(&s.partial.positions, &params).unwrap();
            errors.push(Vec3::from(v.direction).angle_between(dir).to_degrees());
        }
    }
    errors.sort_by(f32::total_cmp);
    assert!(errors[errors.len() / 2] < 20.0, "{errors:?}");
    assert!(errors[errors.len() - 1] < 90.0, "{errors:?}");
}

#[test]
fn fps_covers_better_than_random() {
    use tosc::geom::kdtree::KdTree;
    use tosc::geom::sampling::{fps, resample_indices};
    let m = mesh("metaworld_hammerhead.stl");
    let cloud = sample_mesh(&m, 20_000, 4).unwrap();
    let picks = fps(&cloud.positions, 256, 17).unwrap();
    assert_eq!(picks[0], 17);
    let mut sorted = picks.clone();
    sorted.sort_unstable();
    sorted.dedup();
    assert_eq!(sorted.len(), 256);
    // Coverage radius: the farthest any sample is from its nearest pick.
    let coverage = |idx: &[usize]| {
        let sub: Vec<[f32; 3]> = idx.iter().map(|&i| cloud.positions[i]).collect();
        let tree = KdTree::new(&sub);
        tree.nearest_all(&cloud.positions)
            .unwrap()
            .iter()
            .map(|n| n.dist2.sqrt())
            .fold(0.0f32, f32::max)
    };
    let random = resample_indices(cloud.len(), 256, 9).unwrap();
    let (c_fps, c_rand) = (coverage(&picks), coverage(&random));
    assert!(c_fps < 0.6 * c_rand, "fps {c_fps} random {c_rand}");
}

#[test]
fn voxel_downsample_keeps_one_point_per_voxel() {
    use std::collections::BTreeSet;
    use tosc::geom::sampling::voxel_downsample;
    let m = mesh("robosuite_can.stl");
    let cloud = sample_mesh(&m, 30_000, 6).unwrap();
    let size = 0.005;
    let out = voxel_downsample(&cloud, size).unwrap();
    let min = Vec3::from(cloud.bounds().unwrap().min);
    let key = |p: &[f32; 3]| {
        ((Vec3::from(*p) - min) / size)
            .floor()
            .as_ivec3()
            .to_array()
    };
    let occupied: BTreeSet<[i32; 3]> = cloud.positions.iter().map(key).collect();
    assert_eq!(out.len(), occupied.len());
    // Each output point is its voxel's centroid, so it lies in the voxel (up to rounding)
    // and no two share one.
    let keys: BTreeSet<[i32; 3]> = out.positions.iter().map(key).collect();
    assert!(keys.len() as f32 > 0.99 * out.len() as f32);
    let normals = out.normals.as_ref().unwrap();
    assert!(
        normals
            .iter()
            .all(|n| (Vec3::from(*n).length() - 1.0).abs() < 1e-4 || Vec3::from(*n) == Vec3::ZERO)
    );
    assert_eq!(voxel_downsample(&cloud, size).unwrap(), out);
}

#[test]
fn normals_of_a_sphere_point_outward() {
    use tosc::geom::normals::{NormalOrientation, estimate_normals};
    let pts = sphere(5000, 0.1);
    let n = estimate_normals(&pts, 16, NormalOrientation::AwayFromCentroid).unwrap();
    let worst = pts
        .iter()
        .zip(&n)
        .map(|(p, n)| unit(*p).angle_between(Vec3::from(*n)).to_degrees())
        .fold(0.0f32, f32::max);
    assert!(worst < 3.0, "{worst}°");
    // Towards a viewpoint: every normal faces it.
    let eye = Vec3::new(0.0, 0.0, 1.0);
    let n = estimate_normals(&pts, 16, NormalOrientation::Towards(eye.to_array())).unwrap();
    assert!(
        pts.iter()
            .zip(&n)
            .all(|(p, n)| Vec3::from(*n).dot(eye - Vec3::from(*p)) >= 0.0)
    );
    // A real mesh: PCA normals agree with the face normals up to sign, except near sharp
    // edges, which k-NN blurs (the mug's rim and handle: 10 % of the points are > 10° off).
    let m = mesh("pybullet_mug.obj");
    let cloud = sample_mesh(&m, 20_000, 8).unwrap();
    let n = estimate_normals(&cloud.positions, 16, NormalOrientation::Unoriented).unwrap();
    let mut err: Vec<f32> = n
        .iter()
        .zip(cloud.normals.as_ref().unwrap())
        .map(|(a, b)| {
            Vec3::from(*a)
                .dot(Vec3::from(*b))
                .abs()
                .min(1.0)
                .acos()
                .to_degrees()
        })
        .collect();
    err.sort_by(f32::total_cmp);
    let (median, p75) = (err[err.len() / 2], err[err.len() * 3 / 4]);
    assert!(
        median < 3.0 && p75 < 8.0,
        "median {median}°, 75th percentile {p75}°"
    );
}

#[test]
fn mesh_depth_backprojects_onto_the_mesh() {
    use parry3d::query::PointQuery;
    use tosc::geom::depth::{backproject_with_pixels, render_mesh};
    let m = mesh("robosuite_bottle.stl");
    let shape = mesh_shape(&m).unwrap();
    let c = Vec3::from(m.bounds().unwrap().center());
    let cam = Camera::looking_at(
        Intrinsics::default(),
        (c + unit([0.3, 0.2, 1.0]) * 0.5).to_array(),
        c.to_array(),
    );
    let image = render_mesh(&m, &cam).unwrap();
    // The 0.16 m bottle covers ≈ 900 pixels of the default 400×300, f = 250 image.
    assert!(image.valid_count() > 500);
    let (cloud, pixels) = backproject_with_pixels(&image, &cam).unwrap();
    assert_eq!(cloud.len(), image.valid_count());
    let faces = image.face.as_ref().unwrap();
    for (p, &px) in cloud.positions.iter().zip(&pixels) {
        let d = shape.distance_to_local_point(Vec3::from(*p), true);
        assert!(d < 1e-4, "{d} m off the surface");
        assert_ne!(faces[px as usize], u32::MAX);
    }
}

#[test]
fn cloud_depth_round_trips() {
    use tosc::geom::depth::{
        SplatParams, SplatRadius, backproject, render_cloud, render_cloud_indexed,
    };
    use tosc::geom::kdtree::KdTree;
    // A dense sample (0.4 mm spacing) rendered and back-projected lands back on the cloud.
    // Each pixel takes its disc's depth at the pixel centre, so on a surface slanted by θ
    // the error is up to (pixel footprint / 2 + disc radius) · sin θ: at 0.5 m that is
    // 0.6 mm per pixel with f = 800 (all points within 1 mm), 2 mm with the default
    // f = 250 (95 % within 1 mm, all within 2.5 mm).
    let m = mesh("robosuite_bottle.stl");
    let dense = sample_mesh(&m, 200_000, 1).unwrap();
    let c = centroid(&dense.positions);
    let eye = (c + unit([1.0, 0.3, 0.2]) * 0.5).to_array();
    let tree = KdTree::new(&dense.positions);
    let errors = |cam: &Camera, radius| {
        let image = render_cloud(&dense.positions, cam, &SplatParams { radius });
        let back = backproject(&image, cam).unwrap();
        let mut d: Vec<f32> = tree
            .nearest_all(&back.positions)
            .unwrap()
            .iter()
            .map(|n| n.dist2.sqrt())
            .collect();
        d.sort_by(f32::total_cmp);
        d
    };
    let fine = Camera::looking_at(Intrinsics::centered(640, 480, 800.0), eye, c.to_array());
    for radius in [
        SplatRadius::Pixels(0.0),
        SplatRadius::Pixels(1.0),
        SplatRadius::Auto,
    ] {
        let d = errors(&fine, radius);
        assert!(
            d.len() > 15_000 && d[d.len() - 1] < 0.001,
            "{radius:?}: max {}",
            d[d.len() - 1]
        );
    }
    let default = Camera::looking_at(Intrinsics::default(), eye, c.to_array());
    let d = errors(&default, SplatRadius::Pixels(0.0));
    assert!(d[d.len() * 95 / 100] < 0.001 && d[d.len() - 1] < 0.0025);

    // The indexed render names, per pixel, the point whose disc covers it.
    let params = SplatParams {
        radius: SplatRadius::Pixels(1.5),
    };
    let (image, index) = render_cloud_indexed(&dense.positions, &default, &params);
    assert_eq!(image, render_cloud(&dense.positions, &default, &params));
    for (i, (&z, &k)) in image.depth.iter().zip(&index).enumerate() {
        if z > 0.0 {
            let (u, v, pz) = default
                .project(Vec3::from(dense.positions[k as usize]))
                .unwrap();
            assert_eq!(pz, z);
            let (x, y) = ((i % 400) as f32 + 0.5, (i / 400) as f32 + 0.5);
            assert!((u - x).hypot(v - y) <= 1.5 + 1e-4);
        } else {
            assert_eq!(k, u32::MAX);
        }
    }
}

#[test]
fn depth_png_round_trips_with_its_camera() {
    use tosc::geom::depth::{read_depth, render_mesh, write_depth};
    let m = mesh("metaworld_cup.stl");
    let c = Vec3::from(m.bounds().unwrap().center());
    let cam = Camera::looking_at(
        Intrinsics::default(),
        (c + unit([0.0, 0.6, 1.0]) * 0.4).to_array(),
        c.to_array(),
    );
    let image = render_mesh(&m, &cam).unwrap();
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("view.png");
    write_depth(&path, &image, &cam).unwrap();
    assert!(dir.path().join("view.json").exists());
    let (back, cam_back) = read_depth(&path).unwrap();
    assert_eq!(cam_back, Some(cam));
    assert_eq!((back.width, back.height), (image.width, image.height));
    for (a, b) in image.depth.iter().zip(&back.depth) {
        assert_eq!(*a > 0.0, *b > 0.0);
        assert!((a - b).abs() <= 0.0005 + 1e-6, "{a} vs {b}");
    }
    // Without the sidecar the image still reads, with no camera.
    std::fs::remove_file(dir.path().join("view.json")).unwrap();
    assert_eq!(read_depth(&path).unwrap().1, None);
    // Errors name the file.
    let missing = dir.path().join("missing.png");
    let err = read_depth(&missing).unwrap_err();
    assert!(err.to_string().contains("missing.png"), "{err}");
    std::fs::write(dir.path().join("junk.png"), b"not a png").unwrap();
    let err = read_depth(&dir.path().join("junk.png")).unwrap_err();
    assert!(err.to_string().contains("junk.png"), "{err}");
    std::fs::write(dir.path().join("view.json"), b"{\"format\": 3}").unwrap();
    let err = read_depth(&path).unwrap_err();
    assert!(err.to_string().contains("view.json"), "{err}");
    // A camera of another size is refused.
    let small = Camera {
        intrinsics: Intrinsics::centered(64, 48, 50.0),
        ..cam
    };
    assert!(write_depth(&path, &image, &small).is_err());
}

/// Prints how far the viewpoint search lands from the scan direction on the virtual
/// scanner's noisy, occluded single views (5 real meshes × 8 views), for the plain arg-max
/// and for the centre of the near-best plateau at several tolerances. Run like
/// `hpr_gamma_study`.
#[test]
#[ignore = "study, prints a table"]
fn viewpoint_rule_study() {
    use tosc::geom::viewpoint::{ViewpointParams, best_viewpoint};
    use tosc::shapes::scanner::{ScanParams, scan};
    let names = [
        "robosuite_bottle.stl",
        "robosuite_can.stl",
        "pybullet_mug.obj",
        "metaworld_cup.stl",
        "metaworld_hammerhead.stl",
    ];
    let eps = [0.0f32, 0.005, 0.01, 0.02, 0.03, 0.05, 0.1];
    let gammas = [0.25f32, 0.5, 1.0];
    for (g, denoise) in gammas.iter().flat_map(|g| [(*g, false), (*g, true)]) {
        let mut err = vec![Vec::new(); eps.len()];
        for name in names {
            let m = mesh(name);
            let c = m.bounds().unwrap().center();
            let scans = scan(
                &m,
                &ScanParams {
                    views: 8,
                    seed: 3,
                    ..Default::default()
                },
            )
            .unwrap();
            for s in scans {
                let dir = (Vec3::from(s.camera.pose.position) - Vec3::from(c)).normalize();
                let params = ViewpointParams {
                    hpr: HprRadius::Gamma(g),
                    side_hpr: None,
                    smoothing_passes: 0,
                    ..Default::default()
                };
                let pts = if denoise {
                    smooth(&s.partial.positions)
                } else {
                    s.partial.positions.clone()
                };
                let v = best_viewpoint(&pts, &params).unwrap();
                let best = v.scores.iter().map(|s| s.1).max().unwrap() as f32;
                for (k, e) in eps.iter().enumerate() {
                    let arg = Vec3::from(v.direction);
                    let mut sum = Vec3::ZERO;
                    for (d, n) in &v.scores {
                        let d = Vec3::from(*d);
                        if *n as f32 >= (1.0 - e) * best && d.dot(arg) > 0.0 {
                            sum += d;
                        }
                    }
                    err[k].push(sum.normalize().angle_between(dir).to_degrees());
                }
            }
        }
        println!("gamma {g} denoise {denoise}: eps  median  mean  p90  max");
        for (k, e) in eps.iter().enumerate() {
            let x = &mut err[k];
            x.sort_by(f32::total_cmp);
            let mean = x.iter().sum::<f32>() / x.len() as f32;
            println!(
                "  {e:5.3}  {:6.1} {:6.1} {:6.1} {:6.1}",
                x[x.len() / 2],
                mean,
                x[x.len() * 9 / 10],
                x[x.len() - 1]
            );
        }
    }
}

/// Each point projected onto the PCA plane of its 16 nearest neighbours (one pass).
fn smooth(points: &[[f32; 3]]) -> Vec<[f32; 3]> {
    let tree = tosc::geom::kdtree::KdTree::new(points);
    tree.knn_all(points, 16)
        .iter()
        .zip(points)
        .map(|(nb, p)| {
            let c = nb
                .iter()
                .fold(Vec3::ZERO, |s, n| s + Vec3::from(points[n.index]))
                / nb.len() as f32;
            let n = Vec3::from(tosc::geom::normals::plane_normal(
                nb.iter().map(|n| points[n.index]),
            ));
            let q = Vec3::from(*p);
            (q - n * (q - c).dot(n)).to_array()
        })
        .collect()
}

/// The two-radius rule: the conservative radius picks the side, the larger one the
/// direction within that hemisphere (on smoothed points). Run like `hpr_gamma_study`.
#[test]
#[ignore = "study, prints a table"]
fn viewpoint_two_radius_study() {
    use tosc::geom::viewpoint::{ViewpointParams, best_viewpoint};
    use tosc::shapes::scanner::{ScanParams, scan};
    let names = [
        "robosuite_bottle.stl",
        "robosuite_can.stl",
        "pybullet_mug.obj",
        "metaworld_cup.stl",
        "metaworld_hammerhead.stl",
    ];
    for (passes, g_side, g_dir) in [
        (1, 0.5f32, 1.0f32),
        (1, 0.5, 1.5),
        (2, 0.5, 1.0),
        (1, 0.25, 1.0),
        (0, 0.5, 1.0),
        (2, 0.5, 1.5),
    ] {
        let mut err = Vec::new();
        for seed in [3u64, 4] {
            for name in names {
                let m = mesh(name);
                let c = m.bounds().unwrap().center();
                let scans = scan(
                    &m,
                    &ScanParams {
                        views: 8,
                        seed,
                        ..Default::default()
                    },
                )
                .unwrap();
                for s in scans {
                    let dir = (Vec3::from(s.camera.pose.position) - Vec3::from(c)).normalize();
                    let mut pts = s.partial.positions.clone();
                    for _ in 0..passes {
                        pts = smooth(&pts);
                    }
                    let side = best_viewpoint(
                        &pts,
                        &ViewpointParams {
                            hpr: HprRadius::Gamma(g_side),
                            side_hpr: None,
                            smoothing_passes: 0,
                            ..Default::default()
                        },
                    )
                    .unwrap();
                    let d0 = Vec3::from(side.direction);
                    let v = best_viewpoint(
                        &pts,
                        &ViewpointParams {
                            hpr: HprRadius::Gamma(g_dir),
                            side_hpr: None,
                            smoothing_passes: 0,
                            ..Default::default()
                        },
                    )
                    .unwrap();
                    let pick = v
                        .scores
                        .iter()
                        .filter(|(d, _)| Vec3::from(*d).dot(d0) > 0.0)
                        .fold(None::<([f32; 3], usize)>, |b, s| match b {
                            Some(b) if b.1 >= s.1 => Some(b),
                            _ => Some(*s),
                        })
                        .unwrap();
                    err.push(Vec3::from(pick.0).angle_between(dir).to_degrees());
                }
            }
        }
        err.sort_by(f32::total_cmp);
        let mean = err.iter().sum::<f32>() / err.len() as f32;
        println!(
            "passes {passes} side γ {g_side} dir γ {g_dir}: median {:5.1} mean {:5.1} p90 {:5.1} max {:5.1}",
            err[err.len() / 2],
            mean,
            err[err.len() * 9 / 10],
            err[err.len() - 1]
        );
    }
}
