//! Tests on the bundled Shadow hand and on a synthetic MANO-format model with known answers.

use glam::{DVec3, Quat, Vec3};
use parry3d::math::Pose;

use super::mano::{MANO_CENTER_JOINT, ManoHand, ManoModel, reference_layout};
use super::shadow::ShadowHand;
use super::urdf::UrdfHand;
use super::{BlockKind, HandModel, random_vector};

fn shadow() -> ShadowHand {
    ShadowHand::load_default().expect("bundled Shadow hand loads")
}

fn link_pos(hand: &UrdfHand, poses: &[Pose], name: &str) -> Vec3 {
    poses[hand.link(name).expect("link exists")].translation
}

fn close(a: Vec3, b: [f32; 3]) -> bool {
    (a - Vec3::from(b)).length() < 1e-6
}

#[test]
fn shadow_loads_with_22_finger_joints() {
    let h = shadow();
    assert_eq!(h.urdf.actuated.len(), 22);
    assert_eq!(h.layout().dims(), 31);
    // Rooted at the palm: the forearm, wrist and their joints are not posed.
    assert_eq!(h.urdf.links[0].name, "palm");
    assert!(h.urdf.link("forearm").is_none());
    assert!(
        !h.urdf
            .joint_names()
            .iter()
            .any(|n| n == "wrist_joint" || n == "forearm_joint")
    );
    assert_eq!(h.urdf.joint_names()[0], "thumb_joint1");
    // Every link with a collision STL has one convex piece.
    let pieces = h.solid_pieces(&h.rest_vector()).expect("poses");
    assert_eq!(pieces.len(), 21);
    assert!(
        pieces
            .iter()
            .all(|p| p.shape.as_convex_polyhedron().is_some())
    );
    // Surface samples: the default count, with unit normals.
    let s = h.surface(&h.rest_vector()).expect("poses");
    assert_eq!(s.points.len(), 2048);
    assert!(
        s.normals
            .iter()
            .all(|n| (Vec3::from(*n).length() - 1.0).abs() < 1e-3)
    );
}

#[test]
fn shadow_zero_pose_matches_the_urdf_offsets() {
    let h = shadow();
    let p = h.urdf.link_poses(Pose::IDENTITY, &[0.0; 22]);
    let u = &h.urdf;
    // Hand-summed <origin> offsets of shadow_hand.urdf.
    assert!(close(
        link_pos(u, &p, "index_finger_knuckle"),
        [0.033, 0.0, 0.095]
    ));
    assert!(close(
        link_pos(u, &p, "index_finger_middle"),
        [0.033, 0.0, 0.140]
    ));
    assert!(close(
        link_pos(u, &p, "index_finger_distal"),
        [0.033, 0.0, 0.165]
    ));
    assert!(close(
        link_pos(u, &p, "middle_finger_distal"),
        [0.011, 0.0, 0.169]
    ));
    assert!(close(
        link_pos(u, &p, "little_finger_knuckle"),
        [-0.033, 0.0, 0.0865]
    ));
    // thumb_base is pitched by π/4 about y, so the hub's 38 mm offset along z leans to +x.
    let s = 0.038 * std::f32::consts::FRAC_1_SQRT_2;
    assert!(close(
        link_pos(u, &p, "thumb_hub"),
        [0.034 + s, -0.0085, 0.029 + s]
    ));
}

#[test]
fn shadow_joint_rotation_moves_the_child_chain() {
    let h = shadow();
    let names = h.urdf.joint_names();
    let mut q = vec![0.0; 22];
    let j2 = names
        .iter()
        .position(|n| n == "index_finger_joint2")
        .expect("joint");
    q[j2] = std::f32::consts::FRAC_PI_2;
    let p = h.urdf.link_poses(Pose::IDENTITY, &q);
    // Axis +x, 90°: the 45 mm proximal phalanx turns from +z to −y (towards the palm side).
    assert!(close(
        link_pos(&h.urdf, &p, "index_finger_middle"),
        [0.033, -0.045, 0.095]
    ));
    // The base pose carries everything.
    let base = Pose::from_parts(Vec3::new(0.1, 0.2, 0.3), Quat::from_rotation_z(0.5));
    let moved = h.urdf.link_poses(base, &q);
    for (a, b) in p.iter().zip(&moved) {
        assert!((base.transform_point(a.translation) - b.translation).length() < 1e-6);
    }
}

#[test]
fn shadow_limits_clamp_and_vectors_round_trip() {
    let h = shadow();
    let limits = h.urdf.limits();
    let wild: Vec<f32> = (0..22)
        .map(|i| if i % 2 == 0 { 10.0 } else { -10.0 })
        .collect();
    let clamped = h.urdf.clamp(&wild);
    for (c, (lo, hi)) in clamped.iter().zip(&limits) {
        assert!(*c == *lo || *c == *hi);
    }
    let x = random_vector(&h, 7);
    let xn = h.layout().normalise(&x);
    // Joints uniform within limits normalise into [-1, 1].
    assert!(xn[9..].iter().all(|v| (-1.0..=1.0).contains(v)));
    let back = h.layout().denormalise(&xn);
    assert!(x.iter().zip(&back).all(|(a, b)| (a - b).abs() < 1e-5));
    let lay = h.layout().clamp_joints(&h.layout().denormalise(&[3.0; 31]));
    assert!(lay[9..].iter().zip(&limits).all(|(v, (_, hi))| v == hi));
    // compose/split round trip through the 6D rotation.
    let palm = Pose::from_parts(
        Vec3::new(0.05, -0.02, 0.1),
        Quat::from_euler(glam::EulerRot::XYZ, 0.3, -1.2, 2.0),
    );
    let (p2, q2) = h.split(&h.compose(&palm, &x[9..])).expect("valid");
    assert!(p2.rotation.dot(palm.rotation).abs() > 1.0 - 1e-6);
    assert_eq!(q2, x[9..].to_vec());
    assert!(h.split(&[0.0; 5]).is_err());
    assert!(h.split(&[f32::NAN; 31]).is_err());
}

#[test]
fn shadow_posed_mesh_has_a_part_per_link() {
    let h = shadow();
    let m = h.posed_mesh(&h.rest_vector()).expect("poses");
    assert_eq!(m.part_names.len(), 21);
    let b = m.bounds().expect("non-empty");
    // Palm to middle fingertip ≈ 0.2 m along z.
    assert!(b.max[2] > 0.18 && b.max[2] < 0.23, "{b:?}");
}

/// A 3-joint chain along x: joints at x = 0, 1, 2; vertices 0–2 sit on the joints, 3–5 beside
/// them, each fully weighted to its joint.
fn chain() -> ManoModel {
    let v_template = vec![
        [0.0, 0.0, 0.0],
        [1.0, 0.0, 0.0],
        [2.0, 0.0, 0.0],
        [0.5, 0.1, 0.0],
        [1.5, 0.1, 0.0],
        [2.5, 0.1, 0.0],
    ];
    let n = 6;
    let j = 3;
    let mut j_regressor = vec![0.0; j * n];
    let mut weights = vec![0.0; n * j];
    for k in 0..3 {
        j_regressor[k * n + k] = 1.0;
        weights[k * j + k] = 1.0;
        weights[(k + 3) * j + k] = 1.0;
    }
    // Two shape directions: β0 shifts everything along x, β1 lifts vertex 5 along z.
    let b = 2;
    let mut shapedirs = vec![0.0; n * 3 * b];
    for i in 0..n {
        shapedirs[(i * 3) * b] = 1.0;
    }
    shapedirs[(5 * 3 + 2) * b + 1] = 1.0;
    ManoModel {
        v_template,
        faces: vec![[0, 3, 1], [1, 4, 2], [2, 5, 1]],
        j_regressor,
        weights,
        parents: vec![None, Some(0), Some(1)],
        shapedirs,
        num_betas: b,
        posedirs: vec![0.0; n * 3 * 18],
    }
}

fn near(a: [f64; 3], b: [f64; 3]) -> bool {
    (DVec3::from(a) - DVec3::from(b)).length() < 1e-9
}

#[test]
fn lbs_rest_pose_reproduces_the_template() {
    let m = chain();
    let out = m.forward(&[0.0; 9], &[]);
    assert_eq!(out.vertices, m.v_template);
    assert!(near(out.joints[2], [2.0, 0.0, 0.0]));
}

#[test]
fn lbs_joint_rotation_moves_exactly_the_weighted_vertices() {
    let m = chain();
    let half_pi = std::f64::consts::FRAC_PI_2;
    // Leaf joint 2, 90° about z: only vertex 5 moves (vertex 2 is its pivot).
    let out = m.forward(&[0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, half_pi], &[]);
    for i in 0..5 {
        assert!(near(out.vertices[i], m.v_template[i]), "vertex {i} moved");
    }
    assert!(
        near(out.vertices[5], [1.9, 0.5, 0.0]),
        "{:?}",
        out.vertices[5]
    );
    // Joint 1: vertices weighted to joint 1 and its child move, the root's stay.
    let out = m.forward(&[0.0, 0.0, 0.0, 0.0, 0.0, half_pi, 0.0, 0.0, 0.0], &[]);
    for i in [0, 1, 3] {
        assert!(near(out.vertices[i], m.v_template[i]));
    }
    assert!(near(out.vertices[2], [1.0, 1.0, 0.0]));
    assert!(near(out.vertices[4], [0.9, 0.5, 0.0]));
    assert!(near(out.joints[2], [1.0, 1.0, 0.0]));
}

#[test]
fn lbs_shape_blend_shapes_add_linearly() {
    let m = chain();
    let delta = |b: &[f64]| -> Vec<DVec3> {
        m.forward(&[0.0; 9], b)
            .vertices
            .iter()
            .zip(&m.v_template)
            .map(|(v, t)| DVec3::from(*v) - DVec3::from(*t))
            .collect()
    };
    let (a, b, ab) = (delta(&[0.3, 0.0]), delta(&[0.0, -0.7]), delta(&[0.3, -0.7]));
    for i in 0..6 {
        assert!((a[i] + b[i] - ab[i]).length() < 1e-12);
    }
    assert!((a[0] - DVec3::new(0.3, 0.0, 0.0)).length() < 1e-12);
    assert!((b[5] - DVec3::new(0.0, 0.0, -0.7)).length() < 1e-12);
}

#[test]
fn lbs_pose_blend_shapes_use_the_rotation_residual() {
    let mut m = chain();
    // Vertex 0 (root-weighted, so not moved by skinning) gets +1 × (R_2 − I)[0][0] along x.
    let p = 18;
    m.posedirs[(0 * 3) * p + 9] = 1.0;
    let angle = 0.4f64;
    let out = m.forward(&[0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, angle], &[]);
    assert!(
        near(out.vertices[0], [angle.cos() - 1.0, 0.0, 0.0]),
        "{:?}",
        out.vertices[0]
    );
}

#[test]
fn mano_npz_round_trips_through_the_loader() {
    let m = chain();
    let dir = tempfile::tempdir().expect("temp dir");
    let path = dir.path().join("chain.npz");
    m.write_npz(&path).expect("writes");
    let back = ManoModel::load(&path).expect("loads");
    assert_eq!(back, m);
    // A missing key is named: a mesh NPZ has no MANO arrays.
    let other = dir.path().join("mesh.npz");
    let mesh = crate::cloud::TriMesh {
        vertices: vec![[0.0; 3], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]],
        faces: vec![[0, 1, 2]],
        ..Default::default()
    };
    crate::cloud::io::write_mesh(&other, &mesh).expect("writes");
    let e = ManoModel::load(&other).expect_err("not MANO").to_string();
    assert!(e.contains("v_template"), "{e}");
}

#[test]
fn closing_faces_close_an_open_box() {
    // A unit cube without its top (2 triangles removed): one 4-edge loop, closed by 2.
    let cube = parry3d::shape::Cuboid::new(Vec3::splat(0.5));
    let (vs, faces) = cube.to_trimesh();
    let top: Vec<usize> = (0..faces.len())
        .filter(|&f| faces[f].iter().all(|&i| vs[i as usize].y > 0.0))
        .collect();
    assert_eq!(top.len(), 2);
    let open: Vec<[u32; 3]> = (0..faces.len())
        .filter(|f| !top.contains(f))
        .map(|f| faces[f])
        .collect();
    let mut m = chain();
    m.v_template = vs
        .iter()
        .map(|v| [f64::from(v.x), f64::from(v.y), f64::from(v.z)])
        .collect();
    m.faces = open.clone();
    let closing = m.closing_faces();
    assert_eq!(closing.len(), 2);
    let mut all = open;
    all.extend(closing);
    let mesh = crate::cloud::TriMesh {
        vertices: vs.iter().map(Vec3::to_array).collect(),
        faces: all,
        ..Default::default()
    };
    // Closed and outward: the enclosed volume is the cube's.
    let obj = crate::grasp::ObjectShape::from_mesh(&mesh).expect("closed");
    assert!((obj.volume() - 1.0).abs() < 1e-5);
}

/// A 16-joint MANO-format model in MANO's tree, one vertex per joint (regressor = identity).
fn mano16() -> ManoModel {
    let parents = [
        None,
        Some(0),
        Some(1),
        Some(2),
        Some(0),
        Some(4),
        Some(5),
        Some(0),
        Some(7),
        Some(8),
        Some(0),
        Some(10),
        Some(11),
        Some(0),
        Some(13),
        Some(14),
    ];
    let n = 16;
    let v_template: Vec<[f64; 3]> = (0..n)
        .map(|k| {
            let finger = if k == 0 { 0.0 } else { ((k - 1) / 3) as f64 };
            let seg = if k == 0 {
                0.0
            } else {
                ((k - 1) % 3 + 1) as f64
            };
            [0.02 * finger - 0.04, 0.0, 0.03 * seg]
        })
        .collect();
    let mut eye = vec![0.0; n * n];
    for k in 0..n {
        eye[k * n + k] = 1.0;
    }
    ManoModel {
        v_template,
        faces: vec![[0, 1, 4], [0, 4, 7], [0, 7, 10]],
        j_regressor: eye.clone(),
        weights: eye,
        parents: parents.to_vec(),
        shapedirs: vec![0.0; n * 3 * 10],
        num_betas: 10,
        posedirs: vec![0.0; n * 3 * 135],
    }
}

#[test]
fn mano_hand_uses_the_reference_layout_and_centres_on_joint_4() {
    let layout = reference_layout();
    assert_eq!(layout.dims(), 61);
    assert_eq!(layout.lower[0], -2.8087);
    assert_eq!(layout.upper[60], 0.065_491);
    assert_eq!(
        layout
            .block(BlockKind::Translation)
            .map(|b| (b.start, b.end)),
        Some((58, 61))
    );
    assert_eq!(
        layout.block(BlockKind::Shape).map(|b| (b.start, b.end)),
        Some((48, 58))
    );
    let hand = ManoHand::new(mano16(), std::path::Path::new("synthetic")).expect("16 joints");
    let mut x = vec![0.0f32; 61];
    x[0] = 0.7; // global rotation about x
    x[58..61].copy_from_slice(&[0.1, 0.2, 0.3]);
    let out = hand.pose(&x).expect("valid");
    // (f32 inputs: 0.1 etc. are exact only to ~1e-8.)
    let c = DVec3::from(out.joints[MANO_CENTER_JOINT]);
    assert!((c - DVec3::new(0.1, 0.2, 0.3)).length() < 1e-6, "{c:?}");
    let v = DVec3::from(out.vertices[MANO_CENTER_JOINT]);
    assert!((v - c).length() < 1e-12);
    assert_eq!(hand.surface(&x).expect("valid").points.len(), 16);
    assert!(ManoHand::new(chain(), std::path::Path::new("chain")).is_err());
}
