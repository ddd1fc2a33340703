//! The category-agnostic prior (`generate::generic`) on shapes with known answers: a box
//! (two vertical mirror planes and a horizontal one), a cylinder (a rotation about +y), and
//! the pipeline run on a prompt no family names.
#![allow(clippy::unwrap_used)]

use glam::Vec3;
use tosc::cloud::{PointCloud, TriMesh};
use tosc::generate::{GenericParams, Symmetry, fit_generic};
use tosc::geom::metrics::chamfer_l2;
use tosc::pipeline::{Pipeline, PipelineInput, PipelineParams, Stage};
use tosc::shapes::build::{Edges, revolve, rounded_box};
use tosc::shapes::surface::sample_outer_surface;
use tosc::shapes::{CategoryPrompt, ScanParams, Viewpoints, scan};

/// One view of `mesh` from `direction` (object → camera), with the scanner's noise, dropout
/// and occluder: (partial, its sensor position, dense truth).
fn view(mesh: &TriMesh, direction: [f32; 3], seed: u64) -> (PointCloud, [f32; 3], Vec<[f32; 3]>) {
    let params = ScanParams {
        views: 1,
        seed,
        viewpoints: Viewpoints::Directions(vec![direction]),
        ..ScanParams::default()
    };
    let s = scan(mesh, &params).unwrap().into_iter().next().unwrap();
    let truth = sample_outer_surface(mesh, 8192, seed + 1)
        .unwrap()
        .positions;
    (s.partial, s.camera.pose.position, truth)
}

fn elevated(azimuth_deg: f32, elevation_deg: f32) -> [f32; 3] {
    let (a, e) = (azimuth_deg.to_radians(), elevation_deg.to_radians());
    [e.cos() * a.cos(), e.sin(), e.cos() * a.sin()]
}

/// The generic prior is at least 4× closer (CD-ℓ2) to the truth than the scan.
fn assert_four_times_closer(what: &str, prior: &PointCloud, scan: &PointCloud, truth: &[[f32; 3]]) {
    let input = chamfer_l2(&scan.positions, truth).unwrap();
    let prior = chamfer_l2(&prior.positions, truth).unwrap();
    assert!(
        prior < 0.25 * input,
        "the generic prior {prior:.2e} is not 4x closer to the {what} than the scan {input:.2e}"
    );
}

fn mirrors(s: &[Symmetry]) -> Vec<Vec3> {
    s.iter()
        .filter_map(|s| match s {
            Symmetry::Mirror { normal, .. } => Some(Vec3::from(*normal)),
            Symmetry::Rotation { .. } => None,
        })
        .collect()
}

#[test]
fn a_box_is_completed_by_its_mirror_planes() {
    let mesh = rounded_box(Vec3::new(0.08, 0.05, 0.03), Edges::Sharp).unwrap();
    let (partial, eye, truth) = view(&mesh, elevated(35.0, 30.0), 3);
    let fit = fit_generic(&partial.positions, eye, &GenericParams::default(), 0).unwrap();
    let normals = mirrors(&fit.symmetries);
    // The box's planes are x, y and z; at least the two vertical ones are found, each
    // within 5° of its axis.
    for axis in [Vec3::X, Vec3::Z] {
        assert!(
            normals.iter().any(|n| n.dot(axis).abs() > 0.996),
            "no mirror plane along {axis:?}: {normals:?}"
        );
    }
    assert_four_times_closer("box", &fit.cloud, &partial, &truth);
}

#[test]
fn a_cylinder_is_completed_by_its_rotation() {
    // A tumbler-like solid of revolution, 12 cm tall, radius 3.5-4 cm.
    let profile = [[0.0, 0.0], [0.035, 0.0], [0.04, 0.12], [0.0, 0.12]];
    let mesh = revolve(&profile, 64).unwrap();
    let (partial, eye, truth) = view(&mesh, elevated(10.0, 25.0), 5);
    let fit = fit_generic(&partial.positions, eye, &GenericParams::default(), 0).unwrap();
    let axis = fit.symmetries.iter().find_map(|s| match s {
        Symmetry::Rotation { axis, .. } => Some(Vec3::from(*axis)),
        Symmetry::Mirror { .. } => None,
    });
    let axis = axis.expect("no rotation found on a solid of revolution");
    assert!(axis.dot(Vec3::Y).abs() > 0.99, "rotation axis {axis:?}");
    assert_four_times_closer("cylinder", &fit.cloud, &partial, &truth);
}

#[test]
fn free_space_rejects_a_false_symmetry() {
    // An L-shaped block seen from the open side of the L: mirroring the long arm onto the
    // short one would put surface where the camera saw through.
    let a = rounded_box(Vec3::new(0.08, 0.02, 0.02), Edges::Sharp).unwrap();
    let b = tosc::shapes::build::translated(
        &rounded_box(Vec3::new(0.02, 0.05, 0.02), Edges::Sharp).unwrap(),
        Vec3::new(-0.06, 0.07, 0.0),
    );
    let mesh = tosc::shapes::build::merge(&[a, b]);
    let (partial, eye, _) = view(&mesh, elevated(90.0, 20.0), 7);
    let fit = fit_generic(&partial.positions, eye, &GenericParams::default(), 0).unwrap();
    // No mirror with an x normal (which would copy the upright arm to +x).
    assert!(
        mirrors(&fit.symmetries)
            .iter()
            .all(|n| n.dot(Vec3::X).abs() < 0.9),
        "{:?}",
        fit.symmetries
    );
}

#[test]
fn any_category_word_runs_the_pipeline_on_the_generic_prior() {
    let mesh = rounded_box(Vec3::new(0.07, 0.1, 0.03), Edges::Sharp).unwrap();
    let (partial, _, truth) = view(&mesh, elevated(30.0, 35.0), 11);
    let mut p = Pipeline::new(PipelineParams::default(), None);
    p.set_input(PipelineInput {
        cloud: partial.clone(),
        category: CategoryPrompt::new("cracker box").unwrap(),
        task: "open the top of the cracker box".into(),
    });
    p.run_quiet(Stage::Fuse).unwrap();
    let g = p.generate_output().unwrap();
    let prior = g.prior.as_ref().unwrap();
    assert_eq!(prior.category, None);
    assert!(
        prior.describe().starts_with("prior:generic"),
        "{}",
        prior.describe()
    );
    // The generic lexicon: "open the top" is a use, on the top band.
    let r = p.regions_output().unwrap();
    assert_eq!(r.parts, ["top"]);
    assert!(r.input.iter().any(|&b| b) && !r.input.iter().all(|&b| b));
    // Every fused candidate is closer to the truth than the scan.
    let input = chamfer_l2(&partial.positions, &truth).unwrap();
    for (i, c) in p.fuse_output().unwrap().candidates.iter().enumerate() {
        let cd = chamfer_l2(&c.positions, &truth).unwrap();
        assert!(
            cd < input,
            "candidate {i}: {cd:.2e} vs the scan's {input:.2e}"
        );
    }
}

#[test]
fn the_support_plane_fills_what_the_camera_cannot_see() {
    // A box lying on a table seen from above: its top and two sides are in view, the
    // corner behind and the bottom face are not. Without symmetries, only the support
    // (the plane under the lowest observed point, gravity +y) fills them.
    let mesh = rounded_box(Vec3::new(0.05, 0.02, 0.035), Edges::Sharp).unwrap();
    let (partial, eye, truth) = view(&mesh, elevated(30.0, 55.0), 7);
    let bare = GenericParams {
        symmetry: false,
        support: false,
        ..GenericParams::default()
    };
    let supported = GenericParams {
        support: true,
        ..bare
    };
    let without = fit_generic(&partial.positions, eye, &bare, 0).unwrap();
    let with = fit_generic(&partial.positions, eye, &supported, 0).unwrap();
    let cd = |c: &PointCloud| chamfer_l2(&c.positions, &truth).unwrap();
    assert!(
        cd(&with.cloud) < 0.7 * cd(&without.cloud),
        "with the support {:.2e}, without {:.2e}",
        cd(&with.cloud),
        cd(&without.cloud)
    );
    assert!(with.hull_points > without.hull_points);
    // The box's bottom (y = -0.02) is where the support put the hull's floor.
    let floor = with
        .cloud
        .positions
        .iter()
        .map(|p| p[1])
        .fold(f32::INFINITY, f32::min);
    assert!((floor + 0.02).abs() < 0.004, "floor at {floor}");
}

#[test]
fn no_symmetry_puts_surface_under_the_support() {
    // A lid-like object: a thin disc-shaped plate with a handle bar on top, seen from above.
    // A mirror about a horizontal plane would copy the handle under the plate, where an
    // object resting on a support has none; under gravity such images count against it.
    let plate = rounded_box(Vec3::new(0.09, 0.004, 0.09), Edges::Sharp).unwrap();
    let post = |x: f32| {
        tosc::shapes::build::translated(
            &rounded_box(Vec3::new(0.006, 0.015, 0.006), Edges::Sharp).unwrap(),
            Vec3::new(x, 0.019, 0.0),
        )
    };
    let bar = tosc::shapes::build::translated(
        &rounded_box(Vec3::new(0.05, 0.005, 0.008), Edges::Sharp).unwrap(),
        Vec3::new(0.0, 0.036, 0.0),
    );
    let mesh = tosc::shapes::build::merge(&[plate, post(-0.045), post(0.045), bar]);
    for (k, elevation) in [35.0f32, 50.0, 65.0].into_iter().enumerate() {
        let (partial, eye, _) = view(&mesh, elevated(20.0 + 40.0 * k as f32, elevation), 11);
        let fit = fit_generic(&partial.positions, eye, &GenericParams::default(), 0).unwrap();
        let lowest = fit
            .cloud
            .positions
            .iter()
            .map(|p| p[1])
            .fold(f32::INFINITY, f32::min);
        // The plate's bottom is at y = -0.004; the support radius allows a few millimetres.
        assert!(
            lowest > -0.012,
            "elevation {elevation}: the prior reaches y = {lowest} under the support ({:?})",
            fit.symmetries
        );
    }
}

#[test]
fn the_hidden_back_of_a_thin_object_is_filled() {
    // A tool-like plate lying flat, 8 mm thick, seen from above in a sparse scan: its
    // underside lies within three scan spacings of the visible top face, yet is exactly
    // what the scan misses (without the hidden-side clearance the hull kept no point and
    // 48 % of the underside was covered; with it 90 %).
    let mesh = rounded_box(Vec3::new(0.06, 0.004, 0.09), Edges::Sharp).unwrap();
    let (partial, eye, truth) = view(&mesh, elevated(30.0, 60.0), 13);
    // About as sparse as the YCB wrench's sparsest scan (469 distinct points).
    let step = (partial.len() / 450).max(1);
    let sparse: Vec<[f32; 3]> = partial.positions.iter().step_by(step).copied().collect();
    let fit = fit_generic(&sparse, eye, &GenericParams::default(), 0).unwrap();
    let tree = tosc::geom::kdtree::KdTree::new(&fit.cloud.positions);
    let bottom: Vec<&[f32; 3]> = truth.iter().filter(|p| p[1] < -0.0035).collect();
    let covered = bottom
        .iter()
        .filter(|p| {
            tree.nearest(p)
                .is_some_and(|nb| nb.dist2 < 0.008f32.powi(2))
        })
        .count();
    #[allow(clippy::cast_precision_loss)]
    let share = covered as f32 / bottom.len() as f32;
    assert!(
        share > 0.8,
        "{:.0} % of the underside has a prior point within 8 mm (two spacings)",
        100.0 * share
    );
}

/// A skillet lid as YCB scanned it: a steel rim 25 cm across (the glass is not in the mesh)
/// and a handle bridging it. The whole does not turn about its axis (the handle's images
/// land in free space, and so do the rim's in the arc the occluder hid), but the rim does:
/// its rings turn, the handle does not, and the arc comes back.
#[test]
fn the_rings_of_a_partly_revolved_object_turn_and_its_handle_does_not() {
    let rim = revolve(
        &[[0.112, 0.0], [0.125, 0.0], [0.125, 0.014], [0.112, 0.014]],
        96,
    )
    .unwrap();
    let bar = tosc::shapes::build::translated(
        &rounded_box(Vec3::new(0.07, 0.006, 0.012), Edges::Sharp).unwrap(),
        Vec3::new(0.0, 0.05, 0.0),
    );
    let posts: Vec<TriMesh> = [-0.065f32, 0.065]
        .iter()
        .map(|&x| {
            tosc::shapes::build::translated(
                &rounded_box(Vec3::new(0.006, 0.025, 0.012), Edges::Sharp).unwrap(),
                Vec3::new(x, 0.025, 0.0),
            )
        })
        .collect();
    let mesh = tosc::shapes::build::merge(&[rim, bar, posts[0].clone(), posts[1].clone()]);
    let params = ScanParams {
        views: 1,
        seed: 11,
        viewpoints: Viewpoints::Directions(vec![elevated(30.0, 35.0)]),
        occlusion: 0.25,
        ..ScanParams::default()
    };
    let s = scan(&mesh, &params).unwrap().into_iter().next().unwrap();
    let truth = sample_outer_surface(&mesh, 8192, 12).unwrap().positions;
    let fit = fit_generic(
        &s.partial.positions,
        s.camera.pose.position,
        &GenericParams::default(),
        0,
    )
    .unwrap();
    let share = fit.revolved.expect("the rim's rings turn");
    assert!((0.4..0.95).contains(&share), "share {share}");
    assert!(
        fit.symmetries.iter().any(|s| matches!(
            s,
            Symmetry::Rotation { axis, .. } if Vec3::from(*axis).dot(Vec3::Y).abs() > 0.99
        )),
        "{:?}",
        fit.symmetries
    );
    // The rim's missing arc is restored: the truth's rim is close to the prior.
    let rim_truth: Vec<[f32; 3]> = truth.iter().copied().filter(|p| p[1] < 0.015).collect();
    let near = |cloud: &[[f32; 3]]| {
        let tree = tosc::geom::kdtree::KdTree::new(cloud);
        let hit = rim_truth
            .iter()
            .filter(|q| tree.nearest(q).is_some_and(|nb| nb.dist2 < 0.006 * 0.006))
            .count();
        hit as f32 / rim_truth.len() as f32
    };
    let (seen, prior) = (near(&s.partial.positions), near(&fit.cloud.positions));
    assert!(
        seen < 0.85 && prior > 0.97,
        "rim covered: scan {seen:.2}, prior {prior:.2}"
    );
    // The handle is not copied around the axis: nothing of the prior floats above the rim
    // away from the bar and its posts (|z| > 3 cm, higher than 2 cm).
    let strays = fit
        .cloud
        .positions
        .iter()
        .filter(|p| p[1] > 0.02 && p[2].abs() > 0.03)
        .count();
    assert!(strays < 20, "{strays} prior points turned off the handle");
    assert_four_times_closer("lid", &fit.cloud, &s.partial, &truth);
}
