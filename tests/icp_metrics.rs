//! Scale-aware ICP (Eq. 1) on the real meshes and completion metrics on hand-computed cases.
//!
//! ICP inputs: source and target are *independent* samplings of the same mesh (different
//! seeds), so no point has an exact counterpart and the errors below include the sampling
//! noise of point-to-point chamfer alignment.

// Fixtures that fail to load or sample should panic; exact float comparisons are intended
// where the value is exact by construction (0, 1, counts).
#![allow(clippy::unwrap_used, clippy::float_cmp)]

use std::path::Path;

use nalgebra::{Matrix3, Quaternion, Rotation3, Unit, UnitQuaternion, Vector3};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;
use tosc::cloud::TriMesh;
use tosc::cloud::io::read_mesh;
use tosc::geom::GeomError;
use tosc::geom::icp::{IcpParams, Pairing, TaskMasks, icp, icp_from};
use tosc::geom::metrics::{
    DcdParams, DcdSizeRatio, MetricsParams, NearestPairs, Normalize, chamfer_l1, chamfer_l2,
    completion_metrics, density_aware_chamfer, fscore,
};
use tosc::geom::pca::PrincipalFrame;
use tosc::geom::sampling::sample_mesh;
use tosc::geom::umeyama::Similarity;

// ---------------------------------------------------------------------------------------
// Helpers

/// Points per cloud for the accuracy tests. Point-to-point chamfer alignment between two
/// independent samplings has an error of the order of the sampling spacing: at 4096 points
/// the mug's handle alone decides its rotation about the body axis and some seeds end
/// 0.7° off; at 8192 every case below stays under 0.3°.
const N: usize = 8192;

/// The accuracy asked for: scale within 0.5 %, rotation within 0.5° (modulo symmetry).
const SCALE_TOL: f64 = 0.005;
const ANGLE_TOL_DEG: f64 = 0.5;
/// RMS point displacement against the truth (modulo symmetry), relative to the target's
/// RMS radius: 0.5° of rotation alone displaces points by 0.87 % of their distance from the
/// centre, so 1 % is the tolerance consistent with the two above.
const RMSE_TOL: f64 = 0.01;

fn mesh(name: &str) -> TriMesh {
    let path = format!("{}/assets/objects/{name}", env!("CARGO_MANIFEST_DIR"));
    read_mesh(Path::new(&path)).unwrap()
}

fn sample(name: &str, n: usize, seed: u64) -> Vec<[f32; 3]> {
    sample_mesh(&mesh(name), n, seed).unwrap().positions
}

/// Uniformly random rotation (Shoemake's method), scale in [0.5, 2), translation in
/// [−0.5, 0.5)³ m.
fn random_similarity(seed: u64) -> Similarity {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let (u1, u2, u3) = (
        rng.random::<f64>(),
        rng.random::<f64>(),
        rng.random::<f64>(),
    );
    let tau = std::f64::consts::TAU;
    let q = UnitQuaternion::from_quaternion(Quaternion::new(
        u1.sqrt() * (tau * u3).cos(),
        (1.0 - u1).sqrt() * (tau * u2).sin(),
        (1.0 - u1).sqrt() * (tau * u2).cos(),
        u1.sqrt() * (tau * u3).sin(),
    ));
    let s = rng.random_range(0.5..2.0);
    let t = Vector3::new(
        rng.random_range(-0.5..0.5),
        rng.random_range(-0.5..0.5),
        rng.random_range(-0.5..0.5),
    );
    Similarity::from_parts(s, q.to_rotation_matrix().matrix(), &t)
}

fn rot(axis: Vector3<f64>, angle: f64) -> Matrix3<f64> {
    *Rotation3::from_axis_angle(&Unit::new_normalize(axis), angle).matrix()
}

fn angle_between(a: &Matrix3<f64>, b: &Matrix3<f64>) -> f64 {
    let tr = (a * b.transpose()).trace();
    ((tr - 1.0) / 2.0).clamp(-1.0, 1.0).acos().to_degrees()
}

/// The proper symmetries of a mesh, in its own frame (all axes through the origin, which
/// the meshes below are centred on).
#[derive(Clone, Copy, Debug)]
enum Symmetry {
    /// None: the rotation must match exactly.
    None,
    /// Rotations by multiples of 360°/n about an axis.
    Cyclic(Vector3<f64>, usize),
    /// Any rotation about an axis; with `flip`, also the half turns that reverse it.
    Axial(Vector3<f64>, bool),
}

/// The rotation error modulo the symmetry, in degrees, and the symmetry `S*` that explains
/// the estimate best (so that `T_true ∘ S*` is the truth to compare points against).
fn symmetric_error(est: &Similarity, truth: &Similarity, sym: Symmetry) -> (f64, Matrix3<f64>) {
    let (re, rt) = (est.rotation_matrix(), truth.rotation_matrix());
    match sym {
        Symmetry::None => (angle_between(&re, &rt), Matrix3::identity()),
        Symmetry::Cyclic(axis, n) => (0..n)
            .map(|k| {
                let s = rot(axis, std::f64::consts::TAU * k as f64 / n as f64);
                (angle_between(&re, &(rt * s)), s)
            })
            .min_by(|a, b| a.0.total_cmp(&b.0))
            .unwrap(),
        Symmetry::Axial(axis, flip) => {
            let a = axis.normalize();
            // A half turn about an axis perpendicular to `a` reverses it.
            let perp = if a.x.abs() < 0.9 {
                Vector3::x()
            } else {
                Vector3::y()
            };
            let f = rot(a.cross(&perp), std::f64::consts::PI);
            let candidates: &[Matrix3<f64>] = if flip {
                &[Matrix3::identity(), f]
            } else {
                &[Matrix3::identity()]
            };
            candidates
                .iter()
                .map(|c| {
                    // Swing–twist: the twist of R_rel about `a` is a symmetry; what is left
                    // (the swing) is the error, the angle between the transformed axes.
                    let rel = UnitQuaternion::from_matrix(&(c.transpose() * rt.transpose() * re));
                    let (w, v) = (rel.w, rel.vector());
                    let twist =
                        UnitQuaternion::from_quaternion(Quaternion::from_parts(w, a * v.dot(&a)));
                    let s = c * twist.to_rotation_matrix().matrix();
                    (angle_between(&re, &(rt * s)), s)
                })
                .min_by(|a, b| a.0.total_cmp(&b.0))
                .unwrap()
        }
    }
}

/// RMS of `‖T_est(p) − T_true(S* p)‖` over `points`, relative to the target's RMS radius.
fn point_rmse(
    est: &Similarity,
    truth: &Similarity,
    s_star: &Matrix3<f64>,
    points: &[[f32; 3]],
) -> f64 {
    let frame = PrincipalFrame::of(points).unwrap();
    let sum: f64 = points
        .iter()
        .map(|p| {
            let v = Vector3::new(f64::from(p[0]), f64::from(p[1]), f64::from(p[2]));
            let a = Vector3::from(est.apply_f64(v.into()));
            let b = Vector3::from(truth.apply_f64((s_star * v).into()));
            (a - b).norm_squared()
        })
        .sum();
    (sum / points.len() as f64).sqrt() / (truth.scale * frame.rms_radius)
}

/// What each mesh is invariant under, measured by the chamfer-ℓ1 between two 20k-point
/// samplings before (sampling noise) and after turning one of them:
/// - bottle: a rounded hexagonal prism — 60° about z gives 5.84e-4 against a noise of
///   5.85e-4, 30° gives 1.65e-3; upside down 6.3e-3. So C6 about z.
/// - cup: a solid of revolution about z (any angle ≤ 1.04× the noise); upside down 3.2×.
/// - hammerhead: exactly D2 (half turns about x, y, z), and its cross-section about its long
///   axis y is nearly round (45° about y: 1.7× the noise), so ICP may end anywhere about
///   y with an objective difference far below the sampling noise of 8192 points: treated as
///   axial about y with flips.
/// - can: a cylinder about z, nearly symmetric top/bottom (upside down: 1.5× the noise,
///   90° about z: 1.3×): axial about z, flip allowed.
/// - mug: none (the handle breaks the body's symmetry; its mirror symmetry is improper).
const MESHES: [(&str, Symmetry); 5] = [
    (
        "robosuite_bottle.stl",
        Symmetry::Cyclic(Vector3::new(0.0, 0.0, 1.0), 6),
    ),
    (
        "metaworld_cup.stl",
        Symmetry::Axial(Vector3::new(0.0, 0.0, 1.0), false),
    ),
    (
        "metaworld_hammerhead.stl",
        Symmetry::Axial(Vector3::new(0.0, 1.0, 0.0), true),
    ),
    (
        "robosuite_can.stl",
        Symmetry::Axial(Vector3::new(0.0, 0.0, 1.0), true),
    ),
    ("pybullet_mug.obj", Symmetry::None),
];

struct Check {
    label: String,
    scale_err: f64,
    angle_err: f64,
    rmse: f64,
}

fn check_alignment(
    label: String,
    source: &[[f32; 3]],
    target: &[[f32; 3]],
    truth: &Similarity,
    sym: Symmetry,
    params: &IcpParams,
) -> Check {
    let r = icp(source, target, None, params).unwrap();
    let (angle_err, s_star) = symmetric_error(&r.transform, truth, sym);
    Check {
        label,
        scale_err: (r.transform.scale / truth.scale - 1.0).abs(),
        angle_err,
        rmse: point_rmse(&r.transform, truth, &s_star, source),
    }
}

fn assert_checks(checks: &[Check], scale_tol: f64, angle_tol: f64, rmse_tol: f64) {
    for c in checks {
        println!(
            "{}: scale {:.3} %, rotation {:.3}°, point RMSE {:.3} %",
            c.label,
            100.0 * c.scale_err,
            c.angle_err,
            100.0 * c.rmse
        );
    }
    for c in checks {
        assert!(
            c.scale_err < scale_tol,
            "{}: scale error {:.4}",
            c.label,
            c.scale_err
        );
        assert!(
            c.angle_err < angle_tol,
            "{}: rotation error {:.3}°",
            c.label,
            c.angle_err
        );
        assert!(c.rmse < rmse_tol, "{}: point RMSE {:.4}", c.label, c.rmse);
    }
}

// ---------------------------------------------------------------------------------------
// ICP

#[test]
fn icp_recovers_random_similarities_of_real_meshes() {
    // Three random poses per mesh (these seeds turn by 149°, 117° and 154°), and for the
    // asymmetric mug also a 179.5° turn, the hardest case for local alignment.
    let mut cases: Vec<(usize, u64, Similarity)> = Vec::new();
    for m in 0..MESHES.len() {
        for seed in 0..3 {
            cases.push((m, seed, random_similarity(seed)));
        }
    }
    let half_turn = Similarity::from_parts(
        1.3,
        &rot(Vector3::new(0.3, -0.8, 0.5), 179.5f64.to_radians()),
        &Vector3::new(0.1, 0.2, -0.3),
    );
    cases.push((4, 3, half_turn));
    let checks: Vec<Check> = cases
        .par_iter()
        .map(|&(m, seed, truth)| {
            let (name, sym) = MESHES[m];
            let source = sample(name, N, 10 + seed);
            let target = truth.apply_all(&sample(name, N, 100 + seed));
            let label = format!(
                "{name} seed {seed} ({:.0}°)",
                truth.rotation_angle().to_degrees()
            );
            check_alignment(label, &source, &target, &truth, sym, &IcpParams::default())
        })
        .collect();
    assert_checks(&checks, SCALE_TOL, ANGLE_TOL_DEG, RMSE_TOL);
}

#[test]
fn icp_aligns_a_partial_target() {
    // The target keeps only its points with x > c_x − 0.3 r (c, r: its centroid and RMS
    // radius), about two thirds of the surface, as a single view would. Default pairing
    // (target → source), so the unobserved side of the complete source exerts no pull.
    let checks: Vec<Check> = (0..MESHES.len())
        .flat_map(|m| (0..2u64).map(move |seed| (m, seed)))
        .collect::<Vec<_>>()
        .par_iter()
        .map(|&(m, seed)| {
            let (name, sym) = MESHES[m];
            let truth = random_similarity(seed + 20);
            let source = sample(name, N, 10 + seed);
            let local = sample(name, N, 100 + seed);
            let f = PrincipalFrame::of(&local).unwrap();
            let plane = (f.centroid.x - 0.3 * f.rms_radius) as f32;
            let target: Vec<[f32; 3]> = local
                .iter()
                .filter(|p| p[0] > plane)
                .map(|p| truth.apply(*p))
                .collect();
            let label = format!("{name} seed {seed}, {} of {N} target points", target.len());
            check_alignment(label, &source, &target, &truth, sym, &IcpParams::default())
        })
        .collect();
    assert_checks(&checks, SCALE_TOL, ANGLE_TOL_DEG, RMSE_TOL);
}

#[test]
fn icp_aligns_a_half_mug_with_a_documented_bias() {
    // Half of the mug (x > centroid): still the right pose, but the scale is now biased low
    // by 0.4–0.6 % (0.56 % here), so the tolerances are doubled. This is the minimiser of the chamfer objective itself, not a failure to
    // converge: started at the true transform, ICP drifts to the same scale (−0.37 % with
    // 8192 points). Nearest-neighbour pairs between independent samplings add the sampling
    // spacing to the matched source points' spread (regression dilution), which counts more
    // against the smaller spread of half a shape.
    let truth = random_similarity(1);
    let source = sample("pybullet_mug.obj", N, 11);
    let local = sample("pybullet_mug.obj", N, 101);
    let cx = PrincipalFrame::of(&local).unwrap().centroid.x as f32;
    let target: Vec<[f32; 3]> = local
        .iter()
        .filter(|p| p[0] > cx)
        .map(|p| truth.apply(*p))
        .collect();
    let c = check_alignment(
        "half mug".into(),
        &source,
        &target,
        &truth,
        Symmetry::None,
        &IcpParams::default(),
    );
    assert_checks(&[c], 2.0 * SCALE_TOL, ANGLE_TOL_DEG, 1.5 * RMSE_TOL);
}

/// A box body with a small cubic knob centred on one end (`knob_side` = ±1 along x); parts
/// "body" and "knob".
fn knobbed_box(knob_side: f32) -> TriMesh {
    fn cuboid(lo: [f32; 3], hi: [f32; 3]) -> TriMesh {
        let v = |i: u32| {
            [
                if i & 1 == 0 { lo[0] } else { hi[0] },
                if i & 2 == 0 { lo[1] } else { hi[1] },
                if i & 4 == 0 { lo[2] } else { hi[2] },
            ]
        };
        TriMesh {
            vertices: (0..8).map(v).collect(),
            faces: vec![
                [0, 2, 1],
                [1, 2, 3],
                [4, 5, 6],
                [5, 7, 6], // z faces
                [0, 1, 4],
                [1, 5, 4],
                [2, 6, 3],
                [3, 6, 7], // y faces
                [0, 4, 2],
                [2, 4, 6],
                [1, 3, 5],
                [3, 7, 5], // x faces
            ],
            ..TriMesh::default()
        }
    }
    let mut m = TriMesh::default();
    m.append_part(&cuboid([-0.06, -0.04, -0.025], [0.06, 0.04, 0.025]), "body");
    let (a, b) = if knob_side > 0.0 {
        (0.06, 0.075)
    } else {
        (-0.075, -0.06)
    };
    m.append_part(&cuboid([a, -0.0075, -0.0075], [b, 0.0075, 0.0075]), "knob");
    m
}

#[test]
fn task_weight_resolves_a_symmetry_the_geometry_gets_wrong() {
    // A box is symmetric under half turns; the task region is the +x end of the body in
    // both clouds (what SAM + the language model would mark). The generated shape (source)
    // has a knob on its +x end but the input (target) has it on its −x end — a detail the
    // generator put on the wrong side. Plain ICP matches knob to knob and so puts the task
    // ends at opposite ends; with w_task > 0 (Eq. 1's second term) the task ends meet.
    let truth = Similarity::from_parts(
        1.4,
        &rot(Vector3::new(0.2, 1.0, -0.4), 2.2),
        &Vector3::new(0.05, -0.1, 0.2),
    );
    let cloud = |side: f32, seed: u64| {
        let c = sample_mesh(&knobbed_box(side), 6000, seed).unwrap();
        let (labels, names) = c.labels("part").unwrap();
        let body = names.iter().position(|n| n == "body").unwrap() as u32;
        let mask: Vec<bool> = c
            .positions
            .iter()
            .zip(labels)
            .map(|(p, &l)| l == body && p[0] > 0.035)
            .collect();
        (c.positions.clone(), mask)
    };
    let (source, source_task) = cloud(1.0, 5);
    let (target_local, target_task) = cloud(-1.0, 6);
    let target = truth.apply_all(&target_local);
    let masks = TaskMasks {
        source: &source_task,
        target: &target_task,
    };
    let pick = |pts: &[[f32; 3]], mask: &[bool]| -> Vec<[f32; 3]> {
        pts.iter()
            .zip(mask)
            .filter(|(_, m)| **m)
            .map(|(p, _)| *p)
            .collect()
    };
    let target_region = pick(&target, &target_task);
    let task_cd = |w_task: f64| {
        let params = IcpParams {
            w_task,
            ..IcpParams::default()
        };
        let r = icp(&source, &target, Some(masks), &params).unwrap();
        let moved = r.transform.apply_all(&pick(&source, &source_task));
        (chamfer_l2(&moved, &target_region).unwrap(), r)
    };
    let (plain, plain_r) = task_cd(0.0);
    let (weighted, weighted_r) = task_cd(1.0);
    println!(
        "task-region CD-l2: plain {plain:.3e} (task rmse {:?}), weighted {weighted:.3e} (task rmse {:?})",
        plain_r.task_rmse, weighted_r.task_rmse
    );
    // Plain: the task ends are a box length apart (CD-l2 of order (0.12 m · 1.4)²).
    assert!(
        plain > 1e-3,
        "plain ICP unexpectedly aligned the task ends: {plain}"
    );
    assert!(
        weighted < 0.01 * plain,
        "weighted {weighted} vs plain {plain}"
    );
    // The weighted pose is the true one up to the half turn about x that keeps the +x end.
    let (err, _) = symmetric_error(
        &weighted_r.transform,
        &truth,
        Symmetry::Cyclic(Vector3::x(), 2),
    );
    assert!(err < 2.0, "weighted rotation error {err}°");
    assert!(plain_r.task_rmse.is_none() && weighted_r.task_rmse.is_some());
}

#[test]
fn residuals_do_not_increase() {
    let name = "pybullet_mug.obj";
    let truth = random_similarity(7);
    let source = sample(name, 3000, 1);
    let target = truth.apply_all(&sample(name, 3000, 2));
    // A start 20° and 10 % off, every pairing, trimming, and a task set (the handle side).
    let start = Similarity::from_parts(
        truth.scale * 1.1,
        &(truth.rotation_matrix() * rot(Vector3::new(1.0, 1.0, 0.0), 20f64.to_radians())),
        &(truth.translation_vector() + Vector3::new(0.01, 0.0, -0.01)),
    );
    let source_task: Vec<bool> = source.iter().map(|p| p[1] > 0.03).collect();
    let target_task: Vec<bool> = sample(name, 3000, 2).iter().map(|p| p[1] > 0.03).collect();
    let masks = TaskMasks {
        source: &source_task,
        target: &target_task,
    };
    for pairing in [
        Pairing::TargetToSource,
        Pairing::SourceToTarget,
        Pairing::Symmetric,
    ] {
        for (trim, task) in [
            (1.0, None),
            (0.8, None),
            (1.0, Some(masks)),
            (0.9, Some(masks)),
        ] {
            let params = IcpParams {
                pairing,
                trim_fraction: trim,
                tolerance: 0.0,
                max_iterations: 40,
                ..IcpParams::default()
            };
            let r = icp_from(&source, &target, task, &start, &params).unwrap();
            assert_eq!(r.iterations, 40);
            assert_eq!(r.residuals.len(), 41);
            assert_eq!(r.history.len(), 41);
            assert!(!r.converged);
            for w in r.residuals.windows(2) {
                // Nearest neighbours are searched in f32: allow that rounding.
                assert!(
                    w[1] <= w[0] * (1.0 + 1e-6),
                    "{pairing:?} trim {trim} task {}: {} -> {}",
                    task.is_some(),
                    w[0],
                    w[1]
                );
            }
            assert!(
                r.residuals[40] < 0.2 * r.residuals[0],
                "{pairing:?}: {:?}",
                r.residuals
            );
        }
    }
}

#[test]
fn icp_rejects_degenerate_input() {
    let p = IcpParams::default();
    let three = [[0.0f32, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]];
    let ok = sample("robosuite_can.stl", 100, 1);
    assert!(matches!(
        icp(&three, &ok, None, &p),
        Err(GeomError::TooFewPoints {
            needed: 4,
            got: 3,
            ..
        })
    ));
    assert!(matches!(
        icp(&ok, &three, None, &p),
        Err(GeomError::TooFewPoints { .. })
    ));
    let line: Vec<[f32; 3]> = (0..50)
        .map(|i| [0.01 * i as f32, 0.02 * i as f32, 0.5])
        .collect();
    assert!(matches!(
        icp(&line, &ok, None, &p),
        Err(GeomError::Degenerate { .. })
    ));
    assert!(matches!(
        icp(&ok, &line, None, &p),
        Err(GeomError::Degenerate { .. })
    ));
    let same = vec![[0.1f32, 0.2, 0.3]; 10];
    assert!(matches!(
        icp(&same, &ok, None, &p),
        Err(GeomError::Degenerate { .. })
    ));
    // A planar target (one face of a box seen head-on) is legitimate.
    let plane: Vec<[f32; 3]> = (0..100)
        .map(|i| [0.01 * (i % 10) as f32, 0.01 * (i / 10) as f32, 0.0])
        .collect();
    assert!(icp(&ok, &plane, None, &p).is_ok());
    // Masks of the wrong length, an empty task region, bad parameters.
    let short = vec![true; 10];
    let all = vec![true; 100];
    let none = vec![false; 100];
    let bad = |source: &[bool], target: &[bool]| {
        matches!(
            icp(&ok, &ok, Some(TaskMasks { source, target }), &p),
            Err(GeomError::InvalidParameter { .. })
        )
    };
    assert!(bad(&short, &all) && bad(&all, &short) && bad(&none, &all));
    for params in [
        IcpParams {
            trim_fraction: 0.0,
            ..p
        },
        IcpParams { w_task: -1.0, ..p },
        IcpParams {
            tolerance: f64::NAN,
            ..p
        },
        IcpParams {
            keep_starts: 0,
            ..p
        },
    ] {
        assert!(matches!(
            icp(&ok, &ok, None, &params),
            Err(GeomError::InvalidParameter { .. })
        ));
    }
}

#[test]
fn icp_is_deterministic() {
    // Parallel starts, searches and sums, yet bit-identical results run to run.
    let truth = random_similarity(3);
    let source = sample("pybullet_mug.obj", 2048, 1);
    let target = truth.apply_all(&sample("pybullet_mug.obj", 2048, 2));
    let a = icp(&source, &target, None, &IcpParams::default()).unwrap();
    let b = icp(&source, &target, None, &IcpParams::default()).unwrap();
    assert_eq!(a, b);
    assert_eq!(a.starts, 25);
}

#[test]
fn icp_params_serde_defaults() {
    let p: IcpParams = serde_json::from_str(r#"{"w_task": 2.5, "pairing": "symmetric"}"#).unwrap();
    assert_eq!(p.w_task, 2.5);
    assert_eq!(p.pairing, Pairing::Symmetric);
    assert_eq!(p.max_iterations, IcpParams::default().max_iterations);
    let back: IcpParams = serde_json::from_str(&serde_json::to_string(&p).unwrap()).unwrap();
    assert_eq!(back, p);
}

// ---------------------------------------------------------------------------------------
// Metrics

/// A = prediction, B = ground truth; integer coordinates, no ties.
///
/// Nearest neighbours (distance):
///   a1 (0,0,0) → b1 (1)     a2 (2,0,0) → b2 (1)     a3 (0,0,3) → b1 (2)
///   b1 (0,0,1) → a1 (1)     b2 (2,1,0) → a2 (1)
const A: [[f32; 3]; 3] = [[0.0, 0.0, 0.0], [2.0, 0.0, 0.0], [0.0, 0.0, 3.0]];
const B: [[f32; 3]; 2] = [[0.0, 0.0, 1.0], [2.0, 1.0, 0.0]];

#[test]
fn chamfer_by_hand() {
    // CD-l1 = (mean(1, 1, 2) + mean(1, 1)) / 2 = (4/3 + 1) / 2 = 7/6.
    assert!((chamfer_l1(&A, &B).unwrap() - 7.0 / 6.0).abs() < 1e-12);
    // CD-l2 = mean(1, 1, 4) + mean(1, 1) = 2 + 1 = 3.
    assert!((chamfer_l2(&A, &B).unwrap() - 3.0).abs() < 1e-12);
    let nn = NearestPairs::compute(&A, &B).unwrap();
    assert_eq!(nn.pred_to_gt.index, vec![0, 1, 0]);
    assert_eq!(nn.gt_to_pred.index, vec![0, 1]);
    // Symmetric in CD, asymmetric in which side is "prediction".
    assert!((chamfer_l2(&B, &A).unwrap() - 3.0).abs() < 1e-12);
}

#[test]
fn fscore_by_hand_and_edge_cases() {
    // τ = 1.5: P = 2/3 (a3 is 2 away), R = 1, F = 2·(2/3)·1 / (5/3) = 0.8.
    let f = fscore(&A, &B, 1.5).unwrap();
    assert!((f.precision - 2.0 / 3.0).abs() < 1e-12 && (f.recall - 1.0).abs() < 1e-12);
    assert!((f.fscore - 0.8).abs() < 1e-12);
    // τ = 1 exactly: "within" is strict (d < τ, as PoinTr/Open3D), so P = R = 0 → F = 0.
    let f = fscore(&A, &B, 1.0).unwrap();
    assert_eq!((f.precision, f.recall, f.fscore), (0.0, 0.0, 0.0));
    // τ = 2.5: everything within, F = 1.
    assert!((fscore(&A, &B, 2.5).unwrap().fscore - 1.0).abs() < 1e-12);
    // Identical clouds: F = 1 at any τ.
    assert!((fscore(&A, &A, 1e-6).unwrap().fscore - 1.0).abs() < 1e-12);
    // Far apart: P = R = 0 → F = 0 (not NaN).
    let far: Vec<[f32; 3]> = A.iter().map(|p| [p[0] + 100.0, p[1], p[2]]).collect();
    assert_eq!(fscore(&far, &B, 1.0).unwrap().fscore, 0.0);
    // Only recall: a prediction that covers B but has an outlier majority.
    let pred = [
        [0.0f32, 0.0, 1.0],
        [2.0, 1.0, 0.0],
        [50.0, 0.0, 0.0],
        [60.0, 0.0, 0.0],
    ];
    let f = fscore(&pred, &B, 0.1).unwrap();
    // P = 2/4, R = 1, F = 2·0.5 / 1.5 = 2/3.
    assert!((f.fscore - 2.0 / 3.0).abs() < 1e-12);
    assert!(matches!(
        fscore(&A, &B, 0.0),
        Err(GeomError::InvalidParameter { .. })
    ));
    assert!(matches!(
        fscore(&A, &B, f64::NAN),
        Err(GeomError::InvalidParameter { .. })
    ));
    assert!(matches!(
        fscore(&[], &B, 1.0),
        Err(GeomError::TooFewPoints { .. })
    ));
    assert!(matches!(
        fscore(&A, &[], 1.0),
        Err(GeomError::TooFewPoints { .. })
    ));
}

#[test]
fn dcd_by_hand() {
    // α = 1, n_λ = 1, |A| = 3, |B| = 2. Query counts: b1 is chosen by a1 and a3 (n̂ = 2),
    // b2 by a2 (1); a1 by b1 (1), a2 by b2 (1).
    // Plain size factors: over B f = |B|/|A| = 2/3, over A f = |A|/|B| = 3/2.
    //   over B: b1, b2: 1 − (2/3)e⁻¹ = 0.7547470 each → mean 0.7547470
    //   over A: a1: 1 − 1.5e⁻¹/2 = 0.7240911, a2: 1 − 1.5e⁻¹ = 0.4481821,
    //           a3: 1 − 1.5e⁻⁴/2 = 0.9862633 → mean 0.7195115
    //   DCD = (0.7547470 + 0.7195115) / 2 = 0.7371293
    let plain = DcdParams {
        alpha: 1.0,
        n_lambda: 1.0,
        size_ratio: DcdSizeRatio::Plain,
    };
    assert!((density_aware_chamfer(&A, &B, &plain).unwrap() - 0.737_129_274_3).abs() < 1e-9);
    // max(1, ·) factors (non_reg): over B f = 1 → 1 − e⁻¹ = 0.6321206; over A unchanged;
    // DCD = (0.6321206 + 0.7195115) / 2 = 0.6758160.
    let at_least_one = DcdParams {
        size_ratio: DcdSizeRatio::AtLeastOne,
        ..plain
    };
    assert!((density_aware_chamfer(&A, &B, &at_least_one).unwrap() - 0.675_816_034_1).abs() < 1e-9);
    // Equal sizes, default α = 1000 on squared distances: every point 0.01 from its own
    // copy (d² = 1e-4, n̂ = 1) → DCD = 1 − e^(−0.1) = 0.0951626.
    let p = [
        [0.0f32, 0.0, 0.0],
        [0.1, 0.0, 0.0],
        [0.0, 0.1, 0.0],
        [0.0, 0.0, 0.1],
    ];
    let q: Vec<[f32; 3]> = p.iter().map(|v| [v[0] + 0.01, v[1], v[2]]).collect();
    let d = density_aware_chamfer(&p, &q, &DcdParams::default()).unwrap();
    assert!((d - 0.095_162_58).abs() < 1e-5, "{d}");
    assert!(matches!(
        density_aware_chamfer(
            &A,
            &B,
            &DcdParams {
                alpha: 0.0,
                ..plain
            }
        ),
        Err(GeomError::InvalidParameter { .. })
    ));
}

#[test]
fn dcd_is_zero_on_identical_clouds_and_between_zero_and_one_otherwise() {
    let c = sample("pybullet_mug.obj", 2048, 1);
    let params = DcdParams::default();
    assert_eq!(density_aware_chamfer(&c, &c, &params).unwrap(), 0.0);
    // Normalised to the unit sphere, as the completion metrics do.
    let other = sample("pybullet_mug.obj", 2048, 2);
    let m = completion_metrics(&other, &c, &MetricsParams::default()).unwrap();
    assert!(m.dcd > 0.0 && m.dcd < 1.0, "{}", m.dcd);
    // A worse prediction (another object) scores higher.
    let can = sample("robosuite_can.stl", 2048, 2);
    let worse = completion_metrics(&can, &c, &MetricsParams::default()).unwrap();
    assert!(worse.dcd > m.dcd && worse.dcd < 1.0);
    assert!(worse.cd_l2 > m.cd_l2 && worse.fscore < m.fscore);
}

#[test]
fn completion_metrics_agree_with_the_individual_functions() {
    let gt = sample("robosuite_bottle.stl", 3000, 1);
    let pred = sample("robosuite_bottle.stl", 2000, 2);
    let params = MetricsParams {
        normalize: Normalize::None,
        threshold: 0.002,
        ..MetricsParams::default()
    };
    let m = completion_metrics(&pred, &gt, &params).unwrap();
    assert!((m.cd_l1 - chamfer_l1(&pred, &gt).unwrap()).abs() < 1e-15);
    assert!((m.cd_l2 - chamfer_l2(&pred, &gt).unwrap()).abs() < 1e-15);
    let f = fscore(&pred, &gt, 0.002).unwrap();
    assert_eq!(
        (m.fscore, m.precision, m.recall),
        (f.fscore, f.precision, f.recall)
    );
    assert_eq!(
        m.dcd,
        density_aware_chamfer(&pred, &gt, &DcdParams::default()).unwrap()
    );
    assert_eq!(m.normalization.scale, 1.0);
    let json = serde_json::to_string(&m).unwrap();
    assert!(json.contains("\"mode\":\"none\""), "{json}");
}

#[test]
fn unit_sphere_normalisation_is_invariant_to_scaling_both_clouds() {
    let gt = sample("metaworld_cup.stl", 2048, 3);
    let pred = sample("metaworld_cup.stl", 2048, 4);
    let params = MetricsParams::default();
    let base = completion_metrics(&pred, &gt, &params).unwrap();
    let moved = |pts: &[[f32; 3]]| -> Vec<[f32; 3]> {
        pts.iter()
            .map(|p| [3.7 * p[0] + 1.0, 3.7 * p[1] - 2.0, 3.7 * p[2] + 0.5])
            .collect()
    };
    let m = completion_metrics(&moved(&pred), &moved(&gt), &params).unwrap();
    let close = |a: f64, b: f64| (a - b).abs() <= 1e-4 * a.abs().max(b.abs()).max(1e-12);
    assert!(
        close(base.cd_l1, m.cd_l1) && close(base.cd_l2, m.cd_l2),
        "{base:?} {m:?}"
    );
    assert!(close(base.dcd, m.dcd));
    // F-Score counts points: a distance can cross τ by rounding, at most a point or two.
    assert!((base.fscore - m.fscore).abs() < 2.0 / 2048.0);
    assert!((m.normalization.scale / base.normalization.scale - 3.7).abs() < 1e-5);
    // Without normalisation CD-l2 scales with the square.
    let raw = MetricsParams {
        normalize: Normalize::None,
        ..params
    };
    let r0 = completion_metrics(&pred, &gt, &raw).unwrap();
    let r1 = completion_metrics(&moved(&pred), &moved(&gt), &raw).unwrap();
    assert!(close(r1.cd_l2, 3.7 * 3.7 * r0.cd_l2));
    // The prediction is moved with the ground truth's normalisation, not its own: a
    // uniformly scaled prediction is penalised.
    let big: Vec<[f32; 3]> = pred.iter().map(|p| p.map(|x| 1.2 * x)).collect();
    assert!(completion_metrics(&big, &gt, &params).unwrap().cd_l2 > 5.0 * base.cd_l2);
    assert!(matches!(
        completion_metrics(&pred, &[[1.0, 2.0, 3.0]], &params),
        Err(GeomError::Degenerate { .. })
    ));
    assert!(matches!(
        completion_metrics(&[], &gt, &params),
        Err(GeomError::TooFewPoints { .. })
    ));
}
