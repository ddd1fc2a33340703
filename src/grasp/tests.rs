//! Metric and physics tests with known answers, on the bundled Shadow hand and real meshes.

use glam::Vec3;
use parry3d::math::{Pose, Vector};
use parry3d::shape::SharedShape;

use super::*;
use crate::cloud::TriMesh;
use crate::hand::shadow::ShadowHand;
use crate::hand::{HandModel, SolidPiece};

fn box_mesh(min: [f32; 3], max: [f32; 3]) -> TriMesh {
    let (lo, hi) = (Vec3::from(min), Vec3::from(max));
    let cube = parry3d::shape::Cuboid::new((hi - lo) * 0.5);
    let (vs, faces) = cube.to_trimesh();
    let c = (lo + hi) * 0.5;
    TriMesh {
        vertices: vs.iter().map(|v| (*v + c).to_array()).collect(),
        faces,
        ..TriMesh::default()
    }
}

fn sphere_mesh(centre: [f32; 3], r: f32) -> TriMesh {
    let (vs, faces) = parry3d::shape::Ball::new(r).to_trimesh(64, 32);
    TriMesh {
        vertices: vs
            .iter()
            .map(|v| (*v + Vec3::from(centre)).to_array())
            .collect(),
        faces,
        ..TriMesh::default()
    }
}

fn shadow() -> ShadowHand {
    ShadowHand::load_default().expect("bundled Shadow hand loads")
}

#[test]
fn inside_test_and_surface_distance_on_a_box() {
    let obj = ObjectShape::from_mesh(&box_mesh([-0.1; 3], [0.1; 3])).expect("closed box");
    assert!((obj.volume() - 0.008).abs() < 1e-7);
    let q = obj.query([0.0, 0.07, 0.0]);
    assert!(q.inside && (q.distance - 0.03).abs() < 1e-6);
    let q = obj.query([0.0, 0.13, 0.0]);
    assert!(!q.inside && (q.distance - 0.03).abs() < 1e-6);
    // Near an edge and a corner the pseudo-normals still give the right side.
    assert!(obj.contains([0.099, 0.099, 0.099]));
    assert!(!obj.contains([0.101, 0.1, 0.0995]));
    // The reference's nearest-vertex distance from the centre: the corner, √3·0.1.
    assert!((obj.nearest_vertex_distance([0.0; 3]) - 0.1 * 3f32.sqrt()).abs() < 1e-6);
    // An inside-out mesh is refused.
    let mut flipped = box_mesh([-0.1; 3], [0.1; 3]);
    for f in &mut flipped.faces {
        f.swap(1, 2);
    }
    assert!(ObjectShape::from_mesh(&flipped).is_err());
}

#[test]
fn inside_test_on_a_real_mesh() {
    let mesh = crate::cloud::io::read_mesh(std::path::Path::new(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/assets/objects/robosuite_bottle.stl"
    )))
    .expect("bottle loads");
    let obj = ObjectShape::from_mesh(&mesh).expect("closed");
    let b = mesh.bounds().expect("non-empty");
    let c = b.center();
    assert!(obj.contains(c), "the bottle's centre is inside");
    assert!(!obj.contains([b.max[0] + 0.01, c[1], c[2]]));
    // Points just inside / outside the surface along the normal of a sampled point.
    let s = crate::geom::sampling::sample_mesh(&mesh, 200, 1).expect("samples");
    let normals = s.normals.expect("normals");
    let mut agree = 0;
    for (p, n) in s.positions.iter().zip(&normals) {
        let (p, n) = (Vec3::from(*p), Vec3::from(*n));
        agree += usize::from(obj.contains((p - n * 1e-3).to_array()))
            + usize::from(!obj.contains((p + n * 1e-3).to_array()));
    }
    assert!(agree >= 396, "{agree}/400 agree");
}

#[test]
fn hand_pressed_into_a_box_has_the_known_depth() {
    let hand = shadow();
    let x = hand.rest_vector();
    let s = hand.surface(&x).expect("poses");
    // The flat hand's palm side faces −y: a box whose top face sits 1 cm above the hand's
    // lowest point (and spans far beyond it otherwise) is entered exactly 1 cm deep.
    let ymin = s.points.iter().map(|p| p[1]).fold(f32::INFINITY, f32::min);
    let top = ymin + 0.01;
    let obj =
        ObjectShape::from_mesh(&box_mesh([-0.5, top - 0.5, -0.5], [0.5, top, 0.5])).expect("box");
    let (m, contacts) = evaluate(&obj, &hand, &x, &MetricParams::default()).expect("valid");
    assert!(
        (m.penetration_depth_cm - 1.0).abs() < 1e-3,
        "{}",
        m.penetration_depth_cm
    );
    assert!(m.contact && m.penetrating_points > 0);
    assert_eq!(
        m.penetrating_points,
        s.points.iter().filter(|p| p[1] < top).count()
    );
    assert_eq!(contacts.penetrating().len(), m.penetrating_points);
    assert!(m.penetration_volume_cm3 > 0.0);
    // The reference's nearest-vertex depth is larger here (the box's vertices are far).
    let nv = penetration_depth(&obj, &s.points, DepthMode::NearestVertex);
    assert!(nv > 0.3);
}

#[test]
fn hand_inside_a_sphere_and_far_away() {
    let hand = shadow();
    let mut x = hand.rest_vector();
    let obj = ObjectShape::from_mesh(&sphere_mesh([0.0, 0.0, 0.1], 0.5)).expect("sphere");
    let (m, _) = evaluate(&obj, &hand, &x, &MetricParams::default()).expect("valid");
    // Wholly inside: every point penetrates, depth = 0.5 m − the closest point's radius.
    let s = hand.surface(&x).expect("poses");
    let rmin = s
        .points
        .iter()
        .map(|p| (Vec3::from(*p) - Vec3::new(0.0, 0.0, 0.1)).length())
        .fold(f32::INFINITY, f32::min);
    assert_eq!(m.penetrating_points, s.points.len());
    // The tessellated sphere's facets sit up to r(1 − cos(π/32)) ≈ 0.24 cm inside the ideal one.
    let ideal = (0.5 - rmin) * 100.0;
    assert!(
        m.penetration_depth_cm <= ideal && m.penetration_depth_cm > ideal - 0.5,
        "{}",
        m.penetration_depth_cm
    );
    // Far away: nothing.
    x[0] = 2.0;
    let (m, _) = evaluate(&obj, &hand, &x, &MetricParams::default()).expect("valid");
    assert_eq!(m.penetration_depth_cm, 0.0);
    assert_eq!(m.penetration_volume_cm3, 0.0);
    assert!(!m.contact);
    let summary = summarise(&[m]);
    assert_eq!(summary.contact_ratio_percent, 0.0);
}

#[test]
fn contact_threshold_is_5_mm() {
    let obj = ObjectShape::from_mesh(&box_mesh([-0.1; 3], [0.1; 3])).expect("box");
    let c = point_contacts(
        &obj,
        &[[0.0, 0.104, 0.0], [0.0, 0.106, 0.0], [0.0, 0.3, 0.0]],
        0.005,
    );
    assert_eq!(c.in_contact(0.005), vec![0]);
    assert!(c.signed_distance[2].is_infinite());
}

#[test]
fn voxel_volume_of_a_sphere_in_a_box() {
    // A ball piece (r = 3 cm) wholly inside a box: 4/3 π r³ = 113.1 cm³; half of it when the
    // box face cuts through its centre.
    let r = 0.03;
    let ball = SolidPiece {
        pose: Pose::from_translation(Vector::new(0.0, 0.0, 0.0)),
        shape: SharedShape::ball(r),
        part: 0,
    };
    let exact = 4.0 / 3.0 * std::f32::consts::PI * r.powi(3);
    let inside = ObjectShape::from_mesh(&box_mesh([-0.1; 3], [0.1; 3])).expect("box");
    let half = ObjectShape::from_mesh(&box_mesh([-0.1, -0.1, -0.1], [0.1, 0.0, 0.1])).expect("box");
    for (pitch, tol) in [(0.005, 0.1), (0.002, 0.03)] {
        let v = penetration_volume(&inside, std::slice::from_ref(&ball), pitch).expect("valid");
        assert!(
            (v / exact - 1.0).abs() < tol,
            "pitch {pitch}: {v} vs {exact}"
        );
        let v = penetration_volume(&half, std::slice::from_ref(&ball), pitch).expect("valid");
        assert!(
            (v / (exact * 0.5) - 1.0).abs() < tol * 2.0,
            "pitch {pitch}: {v}"
        );
    }
    // Overlapping pieces count a cell once.
    let two = [ball.clone(), ball];
    let v1 = penetration_volume(&inside, &two[..1], 0.005).expect("valid");
    let v2 = penetration_volume(&inside, &two, 0.005).expect("valid");
    assert_eq!(v1, v2);
    assert!(penetration_volume(&inside, &two, 0.0).is_err());
}

#[test]
fn cloud_object_signed_distance() {
    let mesh = sphere_mesh([0.0; 3], 0.1);
    let cloud = crate::geom::sampling::sample_mesh(&mesh, 4000, 2).expect("samples");
    let obj = ObjectShape::from_cloud(&cloud).expect("cloud");
    assert!(obj.contains([0.0, 0.0, 0.05]));
    assert!(!obj.contains([0.0, 0.0, 0.15]));
    // Without normals they are estimated and turned outward.
    let mut bare = cloud.clone();
    bare.normals = None;
    let obj = ObjectShape::from_cloud(&bare).expect("cloud");
    assert!(obj.contains([0.03, 0.0, 0.05]));
    assert!(!obj.contains([0.0, 0.13, 0.0]));
    // Volume: the convex hull's, close to the sphere's 4.19 dm³·10⁻³.
    assert!((obj.volume() / (4.0 / 3.0 * std::f32::consts::PI * 1e-3) - 1.0).abs() < 0.05);
}

#[test]
fn diversity_of_identical_and_random_grasps() {
    let hand = shadow();
    let x = hand.rest_vector();
    let d = diversity(&hand, &[x.clone(), x.clone()]).expect("valid");
    assert_eq!(d.joint_std, 0.0);
    assert_eq!(d.translation_std_cm, 0.0);
    let randoms: Vec<Vec<f32>> = (0..200)
        .map(|s| crate::hand::random_vector(&hand, s))
        .collect();
    let d = diversity(&hand, &randoms).expect("valid");
    // Uniform on [-1, 1] has standard deviation 1/√3.
    assert!(
        (d.joint_std - 1.0 / 3f32.sqrt()).abs() < 0.05,
        "{}",
        d.joint_std
    );
}

fn cube_object(h: f32) -> PhysicsObject {
    PhysicsObject::from_shape(SharedShape::cuboid(h, h, h), 8.0 * h * h * h)
}

#[test]
fn physics_free_fall_and_six_direction_without_a_hand() {
    let p = PhysicsParams::default();
    let d = simulate_displacement(&cube_object(0.03), &[], &p);
    let t = p.steps as f32 * p.dt;
    let expected = 0.5 * p.gravity * t * t; // 10.4 cm
    assert!((d / expected - 1.0).abs() < 0.05, "{d} vs {expected}");
    // An object whose centre of mass is away from its body origin falls the same.
    let offset = PhysicsObject::from_shape(
        SharedShape::compound(vec![(
            Pose::from_translation(Vector::new(0.5, 0.2, -0.3)),
            SharedShape::cuboid(0.03, 0.03, 0.03),
        )]),
        2.16e-4,
    );
    let d2 = simulate_displacement(&offset, &[], &p);
    assert!((d2 / expected - 1.0).abs() < 0.05, "{d2} vs {expected}");
    let six = six_direction_test(&cube_object(0.03), &[], &p);
    assert!(!six.success);
    assert!(six.displacements_cm.iter().all(|&d| d > 2.0));
}

#[test]
fn physics_object_resting_on_a_fixed_plate_barely_moves() {
    let p = PhysicsParams::default();
    let plate = SolidPiece {
        pose: Pose::from_translation(Vector::new(0.0, -0.03 - 0.01, 0.0)),
        shape: SharedShape::cuboid(0.2, 0.01, 0.2),
        part: 0,
    };
    let d = simulate_displacement(&cube_object(0.03), &[plate], &p);
    assert!(d < 0.002, "moved {d} m");
}

#[test]
fn physics_on_a_real_mesh_decomposition() {
    let mesh = crate::cloud::io::read_mesh(std::path::Path::new(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/assets/objects/robosuite_can.stl"
    )))
    .expect("can loads");
    let obj = ObjectShape::from_mesh(&mesh).expect("closed");
    let phys = PhysicsObject::from_object(&obj).expect("decomposes");
    assert!(phys.parts >= 1);
    let p = PhysicsParams::default();
    let d = simulate_displacement(&phys, &[], &p);
    let t = p.steps as f32 * p.dt;
    assert!((d / (0.5 * p.gravity * t * t) - 1.0).abs() < 0.05);
}

/// Two side plates 1 mm clear of a cube hold nothing standing still (the reference's static
/// hand); squeezed 3 mm onto it they hold it in every direction.
#[test]
fn physics_a_squeeze_holds_what_touching_plates_do_not() {
    let plate = |x: f32| SolidPiece {
        pose: Pose::from_translation(Vector::new(x, 0.0, 0.0)),
        shape: SharedShape::cuboid(0.005, 0.04, 0.04),
        part: 0,
    };
    let hand = [plate(-0.036), plate(0.036)];
    let cube = cube_object(0.03);
    let still = six_direction_test(&cube, &hand, &PhysicsParams::default());
    assert!(!still.success, "{:?}", still.displacements_cm);
    let squeezed = PhysicsParams {
        squeeze: 0.003,
        ..PhysicsParams::default()
    };
    let held = six_direction_test(&cube, &hand, &squeezed);
    assert!(held.success, "{:?}", held.displacements_cm);
    // Out of reach, a squeeze closes nothing.
    let far = [plate(-0.06), plate(0.06)];
    assert!(!six_direction_test(&cube, &far, &squeezed).success);
}
