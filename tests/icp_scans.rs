//! Scale-aware ICP (Eq. 1) on the pipeline's real case: a complete shape (the source, as the
//! generator would give it) aligned onto one view of the virtual scanner (the target:
//! `tosc::shapes::scan` with its defaults — a camera 0.5 m away, 1 mm depth noise, 10 %
//! foreground occlusion, 2048 points).
//!
//! Every case moves the scanner's complete cloud (resampled to 2048 points, or 8192) by a
//! random similarity (any rotation, scale 0.5–2, translation up to 0.2 m per axis) and
//! aligns it back with the default [`icp`]. Every case falls in one of three classes:
//!
//! - **Posed**: rotation (modulo each mesh's symmetry, as in `tests/icp_metrics.rs`) and the
//!   points' displacement against the truth within [`ANGLE_TOL_DEG`] and [`POINT_TOL`].
//!   Every posed case must also have its scale within [`SCALE_TOL_SPARSE`] /
//!   [`SCALE_TOL_DENSE`].
//! - **Ambiguous**: not posed, but its objective (Eq. 1's one-sided chamfer, target →
//!   source, computed here independently) is at most [`OBJECTIVE_MARGIN`] above the
//!   truth's: a pose the scan cannot tell from the true one (a mug with its handle hidden
//!   behind its body, a cup seen from the side turned or upside down). At most
//!   [`MAX_AMBIGUOUS`] of the cases.
//! - **Missed**: not posed, and the truth fits clearly better: the global search failed.
//!   A measured, documented budget ([`MAX_MISSED`]): thin-walled shapes (the mug, the cup)
//!   have local minima a wall's thickness or a few degrees off that the starts do not leave.

// Fixtures that fail to load or scan should panic.
#![allow(clippy::unwrap_used)]

use std::path::Path;

use nalgebra::{Matrix3, Quaternion, Rotation3, Unit, UnitQuaternion, Vector3};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;
use tosc::cloud::io::read_mesh;
use tosc::cloud::{PointCloud, TriMesh};
use tosc::geom::GeomError;
use tosc::geom::icp::{IcpParams, IcpResult, Pairing, Placement, TaskMasks, icp, icp_from};
use tosc::geom::kdtree::KdTree;
use tosc::geom::pca::PrincipalFrame;
use tosc::geom::sampling::resample;
use tosc::geom::umeyama::Similarity;
use tosc::shapes::{Category, ScanParams, generate, scan};

// ---------------------------------------------------------------------------------------
// Tolerances

/// Scale error allowed for a posed case, 2048-point source. Measured: median 0.5 %, 90th
/// percentile 1.3 %, worst 3.0 % (the thin-walled cup: at 2048 points the source's samples
/// are ~4 mm apart, as far as its wall is thick, and a target point's nearest samples are
/// on the wall's other side as often as not), so 3.5 %.
const SCALE_TOL_SPARSE: f64 = 0.035;
/// Scale error allowed, 8192-point source (measured: median 0.2 %, 90th percentile 0.7 %,
/// worst 1.5 %).
const SCALE_TOL_DENSE: f64 = 0.02;
/// Rotation error of a posed case, degrees, modulo symmetry (measured: median 0.2°, 90th
/// percentile 1.1°).
const ANGLE_TOL_DEG: f64 = 2.5;
/// RMS displacement of the source points against the truth, relative to the shape's RMS
/// radius: 2.5° of rotation and 3.5 % of scale alone move points by ~5 % of their distance
/// from the centre, so 8 %.
const POINT_TOL: f64 = 0.08;
/// A result whose objective is at most this much above the truth's fits the scan as well
/// as the truth (noise and the source's sampling move the minimum that much).
const OBJECTIVE_MARGIN: f64 = 0.05;
/// Ambiguous views allowed (share of the cases; measured 3 of 60 real scans, 3 of 12
/// procedural ones).
const MAX_AMBIGUOUS: f64 = 0.25;
/// Share of the cases allowed to miss (measured: 5 of 60 real scans, 1 of 12 procedural).
const MAX_MISSED: f64 = 0.1;

// ---------------------------------------------------------------------------------------
// Helpers (as in tests/icp_metrics.rs)

fn rot(axis: Vector3<f64>, angle: f64) -> Matrix3<f64> {
    *Rotation3::from_axis_angle(&Unit::new_normalize(axis), angle).matrix()
}

fn angle_between(a: &Matrix3<f64>, b: &Matrix3<f64>) -> f64 {
    let tr = (a * b.transpose()).trace();
    ((tr - 1.0) / 2.0).clamp(-1.0, 1.0).acos().to_degrees()
}

/// Uniformly random rotation (Shoemake), scale in [0.5, 2), translation in [−0.2, 0.2)³ m.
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
        rng.random_range(-0.2..0.2),
        rng.random_range(-0.2..0.2),
        rng.random_range(-0.2..0.2),
    );
    Similarity::from_parts(s, q.to_rotation_matrix().matrix(), &t)
}

/// The proper symmetries of a mesh in its own frame (axes through the origin).
#[derive(Clone, Copy, Debug)]
enum Symmetry {
    None,
    /// Rotations by multiples of 360°/n about an axis.
    Cyclic(Vector3<f64>, usize),
    /// Any rotation about an axis; with `flip`, also the half turns that reverse it.
    Axial(Vector3<f64>, bool),
}

/// The rotation error of `est` against `truth` modulo a symmetry `S` acting first
/// (`est ≈ truth ∘ S`), in degrees, and the `S` that explains `est` best.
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
                    // Swing–twist: the twist about `a` is a symmetry, the swing the error.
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

/// The meshes and their symmetries, measured in `tests/icp_metrics.rs` (`MESHES` there).
const MESHES: [(&str, Symmetry); 5] = [
    ("pybullet_mug.obj", Symmetry::None),
    (
        "robosuite_bottle.stl",
        Symmetry::Cyclic(Vector3::new(0.0, 0.0, 1.0), 6),
    ),
    (
        "metaworld_cup.stl",
        Symmetry::Axial(Vector3::new(0.0, 0.0, 1.0), false),
    ),
    (
        "robosuite_can.stl",
        Symmetry::Axial(Vector3::new(0.0, 0.0, 1.0), true),
    ),
    (
        "metaworld_hammerhead.stl",
        Symmetry::Axial(Vector3::new(0.0, 1.0, 0.0), true),
    ),
];

fn mesh(name: &str) -> TriMesh {
    let path = format!("{}/assets/objects/{name}", env!("CARGO_MANIFEST_DIR"));
    read_mesh(Path::new(&path)).unwrap()
}

/// One scanned view: the partial cloud and the complete cloud, object frame.
struct View {
    sym: Symmetry,
    label: String,
    partial: Vec<[f32; 3]>,
    complete: PointCloud,
}

/// `n_views` views of mesh `m` with scanner seed `seed` (scanner defaults otherwise).
fn views(m: usize, seed: u64, n_views: usize) -> Vec<View> {
    let (name, sym) = MESHES[m];
    scan_views(&mesh(name), name, sym, seed, n_views)
}

fn scan_views(mesh: &TriMesh, name: &str, sym: Symmetry, seed: u64, n_views: usize) -> Vec<View> {
    let params = ScanParams {
        views: n_views,
        seed,
        ..ScanParams::default()
    };
    scan(mesh, &params)
        .unwrap()
        .into_iter()
        .map(|s| View {
            sym,
            label: format!("{name} seed {seed} view {}", s.view_index),
            partial: s.partial.positions,
            complete: s.complete,
        })
        .collect()
}

/// Mean squared distance from each target point to its nearest source point under `t`: the
/// one-sided chamfer of Eq. 1, computed here independently of the ICP code.
fn one_sided(source: &[[f32; 3]], target: &[[f32; 3]], t: &Similarity) -> f64 {
    let tree = KdTree::new(&t.apply_all(source));
    let nn = tree.nearest_all(target).unwrap();
    nn.iter().map(|n| f64::from(n.dist2)).sum::<f64>() / nn.len() as f64
}

struct Outcome {
    label: String,
    sparse: bool,
    scale_err: f64,
    angle_err: f64,
    /// RMS of `‖est(p) − S truth(p)‖` over the source, relative to the shape's RMS radius.
    point_err: f64,
    /// Objective at the result over the objective at the truth.
    objective_ratio: f64,
    placement: Placement,
}

impl Outcome {
    fn posed(&self) -> bool {
        self.angle_err < ANGLE_TOL_DEG && self.point_err < POINT_TOL
    }

    /// Whether the result fits the scan about as well as the truth does.
    fn as_good_as_truth(&self) -> bool {
        self.objective_ratio <= 1.0 + OBJECTIVE_MARGIN
    }

    fn scale_ok(&self) -> bool {
        let tol = if self.sparse {
            SCALE_TOL_SPARSE
        } else {
            SCALE_TOL_DENSE
        };
        self.scale_err.abs() < tol
    }
}

/// The parameters of the cases: the defaults (`ICP_PARAMS`, a JSON `IcpParams`, overrides
/// them for studies).
fn test_params() -> IcpParams {
    std::env::var("ICP_PARAMS")
        .ok()
        .map_or_else(IcpParams::default, |j| serde_json::from_str(&j).unwrap())
}

/// Aligns `n_source` points of the view's complete cloud, moved by `random_similarity(pose)`,
/// back onto the view.
fn align(view: &View, n_source: usize, pose_seed: u64) -> (Outcome, IcpResult) {
    let sym = view.sym;
    let pose = random_similarity(pose_seed);
    let local = resample(&view.complete, n_source, pose_seed)
        .unwrap()
        .positions;
    let source = pose.apply_all(&local);
    let truth = pose.inverse();
    let r = icp(&source, &view.partial, None, &test_params()).unwrap();
    let est = r.transform;
    // est ≈ S ∘ pose⁻¹ ⇔ est⁻¹ ≈ pose ∘ S⁻¹: the symmetry acts first on est⁻¹.
    let (angle_err, s) = symmetric_error(&est.inverse(), &pose, sym);
    let s_inv = s.transpose();
    let radius = PrincipalFrame::of(&local).unwrap().rms_radius;
    let sum: f64 = source
        .iter()
        .map(|p| {
            let a = Vector3::from(est.apply_f64(p.map(f64::from)));
            let b = s_inv * Vector3::from(truth.apply_f64(p.map(f64::from)));
            (a - b).norm_squared()
        })
        .sum();
    let outcome = Outcome {
        label: format!("{} ({n_source} source points)", view.label),
        sparse: n_source <= 2048,
        scale_err: est.scale * pose.scale - 1.0,
        angle_err,
        point_err: (sum / source.len() as f64).sqrt() / radius,
        objective_ratio: one_sided(&source, &view.partial, &est)
            / one_sided(&source, &view.partial, &truth),
        placement: r.placement,
    };
    (outcome, r)
}

fn print(o: &Outcome) {
    println!(
        "{:52} scale {:+6.2} %  rotation {:6.2}°  points {:5.2} %  objective ×{:.3}  {:?}",
        o.label,
        100.0 * o.scale_err,
        o.angle_err,
        100.0 * o.point_err,
        o.objective_ratio,
        o.placement
    );
}

// ---------------------------------------------------------------------------------------
// Tests

#[test]
fn icp_aligns_complete_shapes_onto_single_view_scans() {
    // 5 meshes × scanner seeds 0–2 × 2 views, each with a 2048- and an 8192-point source.
    let all: Vec<View> = (0..MESHES.len())
        .flat_map(|m| (0..3u64).map(move |seed| (m, seed)))
        .collect::<Vec<_>>()
        .par_iter()
        .flat_map(|&(m, seed)| views(m, seed, 2))
        .collect();
    let cases: Vec<(usize, usize)> = (0..all.len())
        .flat_map(|v| [2048, 8192].map(|n| (v, n)))
        .collect();
    let outcomes: Vec<Outcome> = cases
        .par_iter()
        .map(|&(v, n)| align(&all[v], n, 1000 + 10 * v as u64 + n as u64).0)
        .collect();
    check_outcomes(&outcomes);
}

/// Prints the cases and a summary, and asserts the rules of the module docs.
fn check_outcomes(outcomes: &[Outcome]) {
    for o in outcomes {
        print(o);
    }
    let ambiguous: Vec<&Outcome> = outcomes
        .iter()
        .filter(|o| !o.posed() && o.as_good_as_truth())
        .collect();
    let missed: Vec<&Outcome> = outcomes
        .iter()
        .filter(|o| !o.posed() && !o.as_good_as_truth())
        .collect();
    let summary = |sparse: bool| {
        let mut scale: Vec<f64> = Vec::new();
        let mut angle: Vec<f64> = Vec::new();
        for o in outcomes.iter().filter(|o| o.posed() && o.sparse == sparse) {
            scale.push(100.0 * o.scale_err.abs());
            angle.push(o.angle_err);
        }
        scale.sort_by(f64::total_cmp);
        angle.sort_by(f64::total_cmp);
        let (n, mid) = (scale.len(), scale.len() / 2);
        if n > 0 {
            println!(
                "{} source points, {n} posed: |scale error| median {:.2} %, 90th {:.2} %, max {:.2} %; rotation median {:.2}°, 90th {:.2}°, max {:.2}°",
                if sparse { "≤ 2048" } else { "8192" },
                scale[mid],
                scale[(9 * n) / 10],
                scale[n - 1],
                angle[mid],
                angle[(9 * n) / 10],
                angle[n - 1],
            );
        }
    };
    summary(true);
    summary(false);
    println!(
        "{} cases: {} ambiguous views, {} missed",
        outcomes.len(),
        ambiguous.len(),
        missed.len()
    );
    for o in outcomes.iter().filter(|o| o.posed()) {
        assert!(o.scale_ok(), "scale off: {}", o.label);
    }
    assert!(
        ambiguous.len() as f64 <= MAX_AMBIGUOUS * outcomes.len() as f64,
        "{} ambiguous views",
        ambiguous.len()
    );
    assert!(
        missed.len() as f64 <= MAX_MISSED * outcomes.len() as f64,
        "missed the basin: {:?}",
        missed.iter().map(|o| &o.label).collect::<Vec<_>>()
    );
}

#[test]
fn icp_aligns_procedural_shapes_onto_single_view_scans() {
    // Procedural objects without a proper symmetry (a handle or a head breaks it): 4
    // categories × 3 shape seeds, one scanner view each, a 2048-point source.
    let categories = [
        Category::Mug,
        Category::Hammer,
        Category::Fryingpan,
        Category::TriggerSprayer,
    ];
    let all: Vec<View> = categories
        .iter()
        .flat_map(|&c| (0..3u64).map(move |seed| (c, seed)))
        .collect::<Vec<_>>()
        .par_iter()
        .flat_map(|&(c, seed)| {
            let object = generate(c, seed);
            scan_views(&object.mesh, c.name(), Symmetry::None, seed, 1)
        })
        .collect();
    let outcomes: Vec<Outcome> = all
        .par_iter()
        .enumerate()
        .map(|(v, view)| align(view, 2048, 5000 + v as u64).0)
        .collect();
    check_outcomes(&outcomes);
}

#[test]
fn icp_recovers_the_briefs_example_pose() {
    // The mug, scanner seed 0, noise and occlusion off: the complete cloud moved by rotation
    // vector (0.3, 0.4, −0.2) rad, scale 1.5, translation (0.1, −0.05, 0.02) m. Before the
    // view starts and the refinement this ended 2–5 % and 4–6° off.
    let params = ScanParams {
        views: 1,
        noise_std: 0.0,
        occlusion: 0.0,
        ..ScanParams::default()
    };
    let s = scan(&mesh("pybullet_mug.obj"), &params).unwrap().remove(0);
    let pose = Similarity::from_parts(
        1.5,
        Rotation3::new(Vector3::new(0.3, 0.4, -0.2)).matrix(),
        &Vector3::new(0.1, -0.05, 0.02),
    );
    for n in [2048, 4096, 16384] {
        let source = pose.apply_all(&resample(&s.complete, n, 1).unwrap().positions);
        let r = icp(&source, &s.partial.positions, None, &IcpParams::default()).unwrap();
        let e = r.transform.compose(&pose);
        println!(
            "{n} points: scale {:+.3} %, rotation {:.3}°, rmse {:.2} mm",
            100.0 * (e.scale - 1.0),
            e.rotation_angle().to_degrees(),
            1e3 * r.rmse
        );
        assert!((e.scale - 1.0).abs() < 0.01, "{n}: scale {}", e.scale);
        assert!(e.rotation_angle().to_degrees() < 1.0, "{n}: {e:?}");
        assert_eq!(r.placement, Placement::View);
    }
}

#[test]
fn source_to_target_pairs_with_a_scale_onto_a_single_view_are_refused() {
    // Each source point to its nearest target point, with a scale, against one view: the
    // whole source would shrink onto a patch of the scan (to ~1e-17 before this was
    // guarded; multi-start ended at scale 0.19 for a true 1), so it is refused.
    let v = views(0, 0, 1).remove(0);
    let source = resample(&v.complete, 2048, 3).unwrap().positions;
    let params = IcpParams {
        pairing: Pairing::SourceToTarget,
        ..IcpParams::default()
    };
    for r in [
        icp(&source, &v.partial, None, &params),
        icp_from(&source, &v.partial, None, &Similarity::IDENTITY, &params),
    ] {
        match r {
            Err(GeomError::InvalidParameter { name, detail }) => {
                assert_eq!(name, "pairing");
                assert!(detail.contains("collapse"), "{detail}");
            }
            other => panic!("expected the pairing to be refused, got {other:?}"),
        }
    }
    // Without a scale there is nothing to collapse.
    let rigid = IcpParams {
        with_scale: false,
        ..params
    };
    assert_eq!(
        icp(&source, &v.partial, None, &rigid)
            .unwrap()
            .transform
            .scale,
        1.0
    );
}

#[test]
fn icp_on_a_scan_is_deterministic() {
    // View starts, parallel probes, refinement: bit-identical results run to run.
    let v = views(2, 1, 1).remove(0);
    let source = random_similarity(5).apply_all(&resample(&v.complete, 2048, 5).unwrap().positions);
    let a = icp(&source, &v.partial, None, &IcpParams::default()).unwrap();
    let b = icp(&source, &v.partial, None, &IcpParams::default()).unwrap();
    assert_eq!(a, b);
    assert_eq!(a.placement, Placement::View);
    let refinement = a.refinement.as_ref().unwrap();
    assert_eq!(refinement.residuals.len(), refinement.iterations + 1);
    assert_eq!(refinement.history.len(), refinement.residuals.len());
    assert_eq!(*refinement.history.last().unwrap(), a.transform);
    for w in refinement.residuals.windows(2) {
        assert!(w[1] <= w[0], "{:?}", refinement.residuals);
    }
    assert_eq!(a.residuals.len(), a.iterations + 1);
}

#[test]
fn warm_start_after_a_task_weight_change_matches_a_cold_alignment() {
    // The app's re-run: w_task goes from 1 to 3 and the candidate is re-aligned from the
    // previous result with the refinement alone (`max_iterations: 0`, as `icp_from`'s docs
    // advise). It must land where a cold multi-start alignment with w_task = 3 does. The
    // task region: the points above the mug's mid-height (object frame), both clouds.
    let v = views(0, 0, 1).remove(0);
    let local = resample(&v.complete, 2048, 7).unwrap().positions;
    let pose = random_similarity(11);
    let source = pose.apply_all(&local);
    let (lo, hi) = local.iter().fold((f32::MAX, f32::MIN), |(lo, hi), p| {
        (lo.min(p[2]), hi.max(p[2]))
    });
    let upper =
        |pts: &[[f32; 3]]| -> Vec<bool> { pts.iter().map(|p| p[2] > 0.5 * (lo + hi)).collect() };
    let (ms, mt) = (upper(&local), upper(&v.partial));
    let task = TaskMasks {
        source: &ms,
        target: &mt,
    };
    let first = icp(&source, &v.partial, Some(task), &IcpParams::default()).unwrap();
    let heavier = IcpParams {
        w_task: 3.0,
        ..IcpParams::default()
    };
    let cold = icp(&source, &v.partial, Some(task), &heavier).unwrap();
    let warm_params = IcpParams {
        max_iterations: 0,
        ..heavier
    };
    let warm = icp_from(
        &source,
        &v.partial,
        Some(task),
        &first.transform,
        &warm_params,
    )
    .unwrap();
    let d = warm.transform.compose(&cold.transform.inverse());
    let refinement = warm.refinement.as_ref().unwrap();
    for (name, r) in [("w_task 1", &first), ("cold, 3", &cold), ("warm, 3", &warm)] {
        let e = r.transform.compose(&pose);
        println!(
            "{name}: scale {:+.3} %, rotation {:.3}° against the truth",
            100.0 * (e.scale - 1.0),
            e.rotation_angle().to_degrees()
        );
    }
    println!(
        "warm start: {} refinement steps, {:+.3} % and {:.3}° from the cold result",
        refinement.iterations,
        100.0 * (d.scale - 1.0),
        d.rotation_angle().to_degrees()
    );
    assert_eq!(warm.iterations, 0);
    // Stopped by its tolerance in a few steps, not by the cap (measured: 4 steps).
    assert!(
        refinement.converged && refinement.iterations < 8,
        "{refinement:?}"
    );
    // Measured: 0.22 % and 2.6° from the cold result, the angle about the mug's axis, which
    // its half-seen handle pins only weakly (the objective is flat there).
    assert!((d.scale - 1.0).abs() < 0.005, "{d:?}");
    // Against the truth both are equally off (measured: −4.1 % cold, −4.3 % warm; the
    // stand-in task region, half of the mug by height, weighs a one-sided patch three times):
    // the accuracy without task masks is the subject of the tests above.
    assert!(d.rotation_angle().to_degrees() < 4.0, "{d:?}");
}

#[test]
#[ignore = "the accuracy study of the report: `SEEDS=0,1,2 cargo test --test icp_scans -- --ignored --nocapture`"]
fn study() {
    let seeds: Vec<u64> = std::env::var("SEEDS").ok().map_or(vec![0, 1, 2], |v| {
        v.split(',').filter_map(|x| x.parse().ok()).collect()
    });
    for m in 0..MESHES.len() {
        for &seed in &seeds {
            for (k, v) in views(m, seed, 2).iter().enumerate() {
                for n in [2048, 8192] {
                    let (o, r) = align(
                        v,
                        n,
                        1000 + 10 * (6 * m + 2 * seed as usize + k) as u64 + n as u64,
                    );
                    print(&o);
                    let _ = r;
                }
            }
        }
    }
}
