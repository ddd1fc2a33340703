//! File formats of `tosc::cloud::io`: exact round trips of what each format holds, the real
//! meshes of `assets/objects`, hand-written variants of each format, and hostile input
//! (truncated, absurd sizes, garbage), which must give errors naming the file, never panics.

// Helpers panic on setup failures like the tests do; round trips are compared bit-exact.
#![allow(clippy::expect_used, clippy::float_cmp)]

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};

use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use tosc::cloud::io::{
    self, Format, IoError, IoErrorKind, WriteOptions, parse_geometry, read_cloud, read_geometry,
    read_mesh, write_cloud, write_cloud_with, write_mesh, write_mesh_with,
};
use tosc::cloud::{Attribute, PointCloud, TriMesh};

/// A bundled mesh (`assets/objects`, copies of `../shared/data/objects` with their
/// licence notes).
fn object(name: &str) -> PathBuf {
    Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/assets/objects")).join(name)
}

const STLS: [&str; 5] = [
    "metaworld_cup.stl",
    "metaworld_hammerhandle.stl",
    "metaworld_hammerhead.stl",
    "robosuite_bottle.stl",
    "robosuite_can.stl",
];

/// A cloud with every kind of per-point data: points on a helix, unit normals, colours, a
/// scalar with awkward values, a named label, a mask by name, a mask and a label whose names
/// do not say their kind.
fn sample_cloud() -> PointCloud {
    let n = 40;
    let mut cloud = PointCloud::default();
    for i in 0..n {
        let t = i as f32 * 0.3;
        cloud
            .positions
            .push([0.05 * t.cos(), 0.05 * t.sin(), 0.01 * t - 0.1]);
    }
    cloud.normals = Some(
        (0..n)
            .map(|i| {
                let t = i as f32 * 0.3;
                [t.cos(), t.sin(), 0.0]
            })
            .collect(),
    );
    cloud.colors = Some(
        (0..n)
            .map(|i| [(i * 6) as u8, 255 - (i * 3) as u8, (i % 7) as u8])
            .collect(),
    );
    let mut scalar: Vec<f32> = (0..n).map(|i| (i as f32).sqrt() / 7.0).collect();
    scalar[0] = 1e-30;
    scalar[1] = -3.402_823e38;
    scalar[2] = 123_456.79;
    let attrs: BTreeMap<String, Attribute> = [
        ("curvature".to_owned(), Attribute::Scalar(scalar)),
        (
            "part".to_owned(),
            Attribute::Label {
                values: (0..n).map(|i| (i % 3) as u32).collect(),
                names: vec!["handle".into(), "body, upper".into(), "rim 50%".into()],
            },
        ),
        (
            "grasp_mask".to_owned(),
            Attribute::Mask((0..n).map(|i| i % 4 == 0).collect()),
        ),
        (
            "chosen".to_owned(),
            Attribute::Mask((0..n).map(|i| i > 30).collect()),
        ),
        (
            "region_mask".to_owned(),
            Attribute::Label {
                values: (0..n).map(|i| (i / 10) as u32).collect(),
                names: Vec::new(),
            },
        ),
    ]
    .into_iter()
    .collect();
    cloud.attributes = attrs;
    cloud
}

/// Two disjoint parts (a tetrahedron and a square pyramid) with per-vertex normals, vertices
/// in the order faces first use them and faces grouped by part, so that every mesh format
/// can give it back exactly.
fn sample_mesh() -> TriMesh {
    let vertices = vec![
        [0.0, 0.0, 0.0],
        [0.0, 0.1, 0.0],
        [0.1, 0.0, 0.0],
        [0.0, 0.0, 0.1],
        [0.2, 0.0, 0.0],
        [0.3, 0.1, 0.0],
        [0.3, 0.0, 0.0],
        [0.2, 0.1, 0.0],
        [0.25, 0.05, 0.08],
    ];
    let faces = vec![
        [0, 1, 2],
        [0, 2, 3],
        [0, 3, 1],
        [2, 1, 3],
        [4, 5, 6],
        [4, 7, 5],
        [4, 6, 8],
        [6, 5, 8],
        [5, 7, 8],
        [7, 4, 8],
    ];
    let normals = vertices
        .iter()
        .map(|v: &[f32; 3]| {
            let l = (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt().max(1e-6);
            [v[0] / l, v[1] / l, v[2] / l]
        })
        .collect();
    TriMesh {
        vertices,
        faces,
        normals: Some(normals),
        face_parts: Some(vec![0, 0, 0, 0, 1, 1, 1, 1, 1, 1]),
        part_names: vec!["tetra".into(), "pyramid".into()],
    }
}

fn tmp() -> tempfile::TempDir {
    tempfile::tempdir().expect("temp dir")
}

fn file_name(path: &Path) -> String {
    path.file_name()
        .expect("file name")
        .to_string_lossy()
        .into_owned()
}

/// Asserts `r` failed, with a message naming the file; returns the error.
fn fails<T: std::fmt::Debug>(path: &Path, r: Result<T, IoError>) -> IoError {
    let e = r.expect_err("expected an error");
    let msg = e.to_string();
    assert!(
        msg.contains(&file_name(path)),
        "error does not name the file: {msg}"
    );
    e
}

fn write_bytes(path: &Path, bytes: &[u8]) {
    std::fs::write(path, bytes).expect("write test file");
}

// ---------------------------------------------------------------------------------------
// Round trips

#[test]
fn ply_keeps_every_attribute_kind_in_binary_and_ascii() {
    let dir = tmp();
    let cloud = sample_cloud();
    for options in [WriteOptions::default(), WriteOptions::ascii()] {
        let path = dir.path().join(format!("cloud-{}.ply", options.ascii));
        write_cloud_with(&path, &cloud, &options).expect("write PLY");
        let text = std::fs::read(&path).expect("read back");
        let head = String::from_utf8_lossy(&text[..200]);
        let expected = if options.ascii {
            "format ascii 1.0"
        } else {
            "format binary_little_endian 1.0"
        };
        assert!(head.contains(expected), "{head}");
        assert_eq!(read_cloud(&path).expect("read PLY"), cloud);
    }
}

#[test]
fn pcd_keeps_every_attribute_kind_in_binary_and_ascii() {
    let dir = tmp();
    let cloud = sample_cloud();
    for options in [WriteOptions::default(), WriteOptions::ascii()] {
        let path = dir.path().join(format!("cloud-{}.pcd", options.ascii));
        write_cloud_with(&path, &cloud, &options).expect("write PCD");
        let text = String::from_utf8_lossy(&std::fs::read(&path).expect("read back")).into_owned();
        assert_eq!(
            text.contains("DATA ascii"),
            options.ascii,
            "{}",
            &text[..300]
        );
        assert_eq!(read_cloud(&path).expect("read PCD"), cloud);
    }
}

#[test]
fn npz_keeps_every_attribute_kind() {
    let dir = tmp();
    let cloud = sample_cloud();
    let path = dir.path().join("cloud.npz");
    write_cloud(&path, &cloud).expect("write NPZ");
    assert_eq!(read_cloud(&path).expect("read NPZ"), cloud);
}

#[test]
fn xyz_keeps_positions_and_normals() {
    let dir = tmp();
    let cloud = sample_cloud();
    for ext in ["xyz", "txt", "pts"] {
        let path = dir.path().join(format!("cloud.{ext}"));
        write_cloud(&path, &cloud).expect("write XYZ");
        let back = read_cloud(&path).expect("read XYZ");
        assert_eq!(back.positions, cloud.positions);
        assert_eq!(back.normals, cloud.normals);
        assert_eq!(back.colors, None);
        assert!(back.attributes.is_empty());
    }
    let bare = PointCloud::from_positions(cloud.positions.clone());
    let path = dir.path().join("bare.xyz");
    write_cloud(&path, &bare).expect("write XYZ");
    assert_eq!(read_cloud(&path).expect("read XYZ"), bare);
}

#[test]
fn npy_keeps_positions() {
    let dir = tmp();
    let cloud = sample_cloud();
    let path = dir.path().join("cloud.npy");
    write_cloud(&path, &cloud).expect("write NPY");
    assert_eq!(
        read_cloud(&path).expect("read NPY"),
        PointCloud::from_positions(cloud.positions)
    );
}

#[test]
fn mesh_formats_keep_what_they_hold() {
    let dir = tmp();
    let mesh = sample_mesh();
    for name in ["mesh.ply", "mesh.obj", "mesh.glb", "mesh.npz"] {
        let path = dir.path().join(name);
        write_mesh(&path, &mesh).expect("write mesh");
        assert_eq!(read_mesh(&path).expect("read mesh"), mesh, "{name}");
    }
    let path = dir.path().join("mesh-ascii.ply");
    write_mesh_with(&path, &mesh, &WriteOptions::ascii()).expect("write ASCII PLY");
    assert_eq!(read_mesh(&path).expect("read ASCII PLY"), mesh);

    // STL holds bare triangles.
    let path = dir.path().join("mesh.stl");
    write_mesh(&path, &mesh).expect("write STL");
    let back = read_mesh(&path).expect("read STL");
    assert_eq!(back.vertices, mesh.vertices);
    assert_eq!(back.faces, mesh.faces);
    assert_eq!((back.normals, back.face_parts), (None, None));

    // Without normals or parts, the formats say so rather than invent them.
    let plain = TriMesh {
        normals: None,
        face_parts: None,
        part_names: Vec::new(),
        ..mesh
    };
    for name in [
        "plain.ply",
        "plain.obj",
        "plain.glb",
        "plain.npz",
        "plain.stl",
    ] {
        let path = dir.path().join(name);
        write_mesh(&path, &plain).expect("write mesh");
        assert_eq!(read_mesh(&path).expect("read mesh"), plain, "{name}");
    }
}

#[test]
fn a_mesh_read_as_a_cloud_gives_its_vertices() {
    let dir = tmp();
    let mesh = sample_mesh();
    let path = dir.path().join("mesh.ply");
    write_mesh(&path, &mesh).expect("write");
    let cloud = read_cloud(&path).expect("read");
    assert_eq!(cloud.positions, mesh.vertices);
    assert_eq!(cloud.normals, mesh.normals);
}

#[test]
fn writers_refuse_what_the_format_cannot_hold() {
    let dir = tmp();
    let cloud = sample_cloud();
    let mesh = sample_mesh();
    for name in ["c.stl", "c.obj", "c.glb"] {
        let path = dir.path().join(name);
        let e = fails(&path, write_cloud(&path, &cloud));
        assert!(matches!(e.kind, IoErrorKind::Unsupported { .. }), "{e}");
        assert!(!path.exists());
    }
    for name in ["m.pcd", "m.xyz", "m.npy"] {
        let path = dir.path().join(name);
        let e = fails(&path, write_mesh(&path, &mesh));
        assert!(matches!(e.kind, IoErrorKind::Unsupported { .. }), "{e}");
    }
    // Names that cannot be a column, or collide with one.
    for (ext, reserved) in [("ply", "red"), ("pcd", "rgb"), ("npz", "normals")] {
        for bad in ["two words", "3d", "", reserved] {
            let mut c = sample_cloud();
            c.attributes
                .insert(bad.to_owned(), Attribute::Scalar(vec![0.0; c.len()]));
            let path = dir.path().join(format!("bad-name.{ext}"));
            let e = fails(&path, write_cloud(&path, &c));
            assert!(matches!(e.kind, IoErrorKind::Invalid(_)), "{bad:?}: {e}");
        }
    }
    // Lengths that disagree.
    let mut c = sample_cloud();
    c.attributes
        .insert("short".into(), Attribute::Scalar(vec![1.0]));
    let path = dir.path().join("short.ply");
    assert!(matches!(
        fails(&path, write_cloud(&path, &c)).kind,
        IoErrorKind::Invalid(_)
    ));
    // ASCII PLY cannot spell NaN; binary can.
    let mut c = sample_cloud();
    if let Some(Attribute::Scalar(v)) = c.attributes.get_mut("curvature") {
        v[3] = f32::NAN;
    }
    let path = dir.path().join("nan.ply");
    let e = fails(&path, write_cloud_with(&path, &c, &WriteOptions::ascii()));
    assert!(matches!(e.kind, IoErrorKind::Unsupported { .. }), "{e}");
    write_cloud(&path, &c).expect("binary PLY holds NaN");
    let back = read_cloud(&path).expect("read");
    let Some(Attribute::Scalar(v)) = back.attributes.get("curvature") else {
        panic!("curvature lost")
    };
    assert!(v[3].is_nan());
    // Empty.
    let path = dir.path().join("empty.ply");
    assert!(matches!(
        fails(&path, write_cloud(&path, &PointCloud::default())).kind,
        IoErrorKind::Empty
    ));
    // A folder that does not exist: the OS error, naming the file.
    let path = dir.path().join("missing-folder").join("c.ply");
    assert!(matches!(
        fails(&path, write_cloud(&path, &cloud)).kind,
        IoErrorKind::Io(_)
    ));
}

// ---------------------------------------------------------------------------------------
// Real meshes

#[test]
fn real_stl_meshes_read_with_sane_counts_and_extents() {
    for name in STLS {
        let path = object(name);
        let bytes = std::fs::read(&path).expect("bundled mesh");
        let triangles = (bytes.len() - 84) / 50;
        let mesh = read_mesh(&path).expect("read STL");
        assert_eq!(mesh.faces.len(), triangles, "{name}");
        assert!(mesh.vertices.len() >= 4 && mesh.vertices.len() <= 3 * triangles);
        let extent = mesh.bounds().expect("bounds").extent();
        let largest = extent[0].max(extent[1]).max(extent[2]);
        assert!((0.05..0.3).contains(&largest), "{name}: {largest} m");
        assert!(mesh.area() > 1e-4, "{name}");
    }
}

#[test]
fn real_obj_mug_reads_with_normals_and_triangulated_quads() {
    let path = object("pybullet_mug.obj");
    let mesh = read_mesh(&path).expect("read OBJ");
    // 48 triangles and 408 quads, each quad fanned into two triangles.
    assert_eq!(mesh.faces.len(), 48 + 2 * 408);
    assert!(mesh.vertices.len() >= 446);
    assert_eq!(
        mesh.normals.as_ref().map(Vec::len),
        Some(mesh.vertices.len())
    );
    for n in mesh.normals.iter().flatten() {
        let l = (n[0] * n[0] + n[1] * n[1] + n[2] * n[2]).sqrt();
        assert!((l - 1.0).abs() < 1e-3, "{l}");
    }
    // One object: no part labelling.
    assert_eq!(mesh.face_parts, None);
    let extent = mesh.bounds().expect("bounds").extent();
    let largest = extent[0].max(extent[1]).max(extent[2]);
    // The bundled mug is 0.082 × 0.122 × 0.100 m.
    assert!((largest - 0.1216).abs() < 1e-3, "{largest}");
}

/// Collects what `f` logs at WARN and above.
fn warnings_of<T>(f: impl FnOnce() -> T) -> (T, String) {
    #[derive(Clone)]
    struct Sink(Arc<Mutex<Vec<u8>>>);
    impl std::io::Write for Sink {
        fn write(&mut self, b: &[u8]) -> std::io::Result<usize> {
            self.0.lock().expect("lock").extend_from_slice(b);
            Ok(b.len())
        }
        fn flush(&mut self) -> std::io::Result<()> {
            Ok(())
        }
    }
    let buf = Arc::new(Mutex::new(Vec::new()));
    let sink = Sink(buf.clone());
    let subscriber = tracing_subscriber::fmt()
        .with_max_level(tracing::Level::WARN)
        .with_ansi(false)
        .with_writer(move || sink.clone())
        .finish();
    let out = tracing::subscriber::with_default(subscriber, f);
    let text = String::from_utf8_lossy(&buf.lock().expect("lock")).into_owned();
    (out, text)
}

#[test]
fn objects_over_two_metres_get_a_units_warning() {
    let path = object("pybullet_mug.obj");
    let (mesh, quiet) = warnings_of(|| read_mesh(&path).expect("read"));
    assert!(!quiet.contains("units across"), "{quiet}");

    // The same mug in millimetres-as-metres scale (×20 puts it at 2.4 m).
    let dir = tmp();
    let mut big = mesh;
    big.scale(20.0);
    let scaled = dir.path().join("mug-x20.obj");
    write_mesh(&scaled, &big).expect("write");
    let (back, loud) = warnings_of(|| read_mesh(&scaled).expect("read scaled"));
    assert!(loud.contains("units across"), "{loud}");
    assert!(loud.contains("mug-x20.obj"), "{loud}");
    assert_eq!(back.faces.len(), big.faces.len());
}

// ---------------------------------------------------------------------------------------
// Format variants written by hand

fn ply_header(
    encoding: &str,
    vertex_props: &str,
    n: usize,
    faces: Option<(usize, &str)>,
) -> Vec<u8> {
    let mut h = format!(
        "ply\nformat {encoding} 1.0\ncomment made by hand\nelement vertex {n}\n{vertex_props}"
    );
    if let Some((m, props)) = faces {
        h = format!("{h}element face {m}\n{props}");
    }
    h.push_str("end_header\n");
    h.into_bytes()
}

#[test]
fn ply_big_endian_with_doubles_float_colours_masks_labels_and_quads() {
    let props = "property double x\nproperty double y\nproperty double z\n\
                 property float red\nproperty float green\nproperty float blue\n\
                 property uchar selected\nproperty int label\nproperty float confidence\n\
                 property short offset\n";
    let face_props = "property list uchar int vertex_indices\nproperty uchar part\n";
    let mut b = ply_header("binary_big_endian", props, 4, Some((2, face_props)));
    let verts = [
        [0.0f64, 0.0, 0.0],
        [0.1, 0.0, 0.0],
        [0.1, 0.1, 0.0],
        [0.0, 0.1, 0.0],
    ];
    for (i, v) in verts.iter().enumerate() {
        for c in v {
            b.extend_from_slice(&c.to_be_bytes());
        }
        for c in [1.0f32, 0.5, 0.0] {
            b.extend_from_slice(&c.to_be_bytes());
        }
        b.push(u8::from(i == 2) * 7);
        b.extend_from_slice(&(i as i32).to_be_bytes());
        b.extend_from_slice(&(i as f32 * 0.25).to_be_bytes());
        b.extend_from_slice(&(-(i as i16)).to_be_bytes());
    }
    // A quad (part 1) and a degenerate 2-gon (skipped).
    b.push(4);
    for i in [0i32, 1, 2, 3] {
        b.extend_from_slice(&i.to_be_bytes());
    }
    b.push(1);
    b.push(2);
    for i in [0i32, 1] {
        b.extend_from_slice(&i.to_be_bytes());
    }
    b.push(0);
    let dir = tmp();
    let path = dir.path().join("be.ply");
    write_bytes(&path, &b);
    let mesh = read_mesh(&path).expect("read BE mesh");
    assert_eq!(mesh.faces, vec![[0, 1, 2], [0, 2, 3]]);
    assert_eq!(mesh.face_parts, Some(vec![1, 1]));
    assert_eq!(mesh.part_names, vec!["part0", "part1"]);
    assert_eq!(mesh.vertices[2], [0.1, 0.1, 0.0]);

    // Without faces the vertex properties become attributes.
    let mut b = ply_header("binary_big_endian", props, 4, None);
    b.extend_from_slice(&{
        let mut v = Vec::new();
        for (i, p) in verts.iter().enumerate() {
            for c in p {
                v.extend_from_slice(&c.to_be_bytes());
            }
            for c in [1.0f32, 0.5, 0.0] {
                v.extend_from_slice(&c.to_be_bytes());
            }
            v.push(u8::from(i == 2) * 7);
            v.extend_from_slice(&(i as i32).to_be_bytes());
            v.extend_from_slice(&(i as f32 * 0.25).to_be_bytes());
            v.extend_from_slice(&(-(i as i16)).to_be_bytes());
        }
        v
    });
    let path = dir.path().join("be-cloud.ply");
    write_bytes(&path, &b);
    let cloud = read_cloud(&path).expect("read BE cloud");
    assert_eq!(cloud.colors, Some(vec![[255, 128, 0]; 4]));
    assert_eq!(
        cloud.mask("selected"),
        Some(&[false, false, true, false][..])
    );
    assert_eq!(cloud.labels("label"), Some((&[0, 1, 2, 3][..], &[][..])));
    assert_eq!(
        cloud.attributes.get("confidence"),
        Some(&Attribute::Scalar(vec![0.0, 0.25, 0.5, 0.75]))
    );
    // Negative integers cannot be labels: they stay numbers.
    assert_eq!(
        cloud.attributes.get("offset"),
        Some(&Attribute::Scalar(vec![0.0, -1.0, -2.0, -3.0]))
    );
}

#[test]
fn ply_ascii_by_hand_with_vertex_index_and_blank_lines() {
    let text = "ply\nformat ascii 1.0\ncomment tosc-parts lid,cup\nelement vertex 3\n\
                property float x\nproperty float y\nproperty float z\n\
                element face 1\nproperty list uchar uint vertex_index\nproperty int label\n\
                end_header\n0 0 0\n\n1 0 0\n0 1 0\n3 0 1 2 1\n";
    let dir = tmp();
    let path = dir.path().join("hand.ply");
    write_bytes(&path, text.as_bytes());
    let mesh = read_mesh(&path).expect("read");
    assert_eq!(mesh.faces, vec![[0, 1, 2]]);
    assert_eq!(mesh.face_parts, Some(vec![1]));
    assert_eq!(mesh.part_names, vec!["lid", "cup"]);

    let bad = text.replace("0 1 0\n", "0 one 0\n");
    write_bytes(&path, bad.as_bytes());
    let e = fails(&path, read_mesh(&path));
    assert!(e.to_string().contains("line 15"), "{e}");
}

#[test]
fn pcd_variants_compressed_packed_rgb_padding_and_histograms() {
    use pcd_rs::{DataKind, DynRecord, DynWriter, Field, Schema, ValueKind, WriterInit};
    let dir = tmp();
    let path = dir.path().join("compressed.pcd");
    {
        let schema = Schema::from_iter([
            ("x", ValueKind::F32, 1),
            ("y", ValueKind::F32, 1),
            ("z", ValueKind::F32, 1),
            ("rgb", ValueKind::U32, 1),
            ("intensity", ValueKind::F64, 1),
            ("ring", ValueKind::U16, 1),
        ]);
        let mut w: DynWriter<_> = WriterInit {
            width: 5,
            height: 1,
            viewpoint: pcd_rs::ViewPoint::default(),
            data_kind: DataKind::BinaryCompressed,
            schema: Some(schema),
            version: None,
        }
        .create(&path)
        .expect("pcd writer");
        for i in 0..5u32 {
            w.push(&DynRecord(vec![
                Field::F32(vec![i as f32 * 0.01]),
                Field::F32(vec![0.02]),
                Field::F32(vec![-0.03]),
                Field::U32(vec![(10 * i) << 16 | 200 << 8 | 7]),
                Field::F64(vec![f64::from(i) / 4.0]),
                Field::U16(vec![i as u16 % 2]),
            ]))
            .expect("push");
        }
        w.finish().expect("finish");
    }
    let cloud = read_cloud(&path).expect("read compressed PCD");
    assert_eq!(cloud.len(), 5);
    assert_eq!(cloud.positions[3], [0.03, 0.02, -0.03]);
    assert_eq!(cloud.colors.as_ref().map(|c| c[2]), Some([20, 200, 7]));
    assert_eq!(
        cloud.attributes.get("intensity"),
        Some(&Attribute::Scalar(vec![0.0, 0.25, 0.5, 0.75, 1.0]))
    );
    assert_eq!(
        cloud.labels("ring").map(|l| l.0),
        Some(&[0, 1, 0, 1, 0][..])
    );

    // ASCII from PCL: packed float rgb, a padding field, a 3-value histogram (skipped).
    let rgb = f32::from_bits(0x00ff_8001);
    let text = format!(
        "# .PCD v0.7 - Point Cloud Data file format\nVERSION 0.7\nFIELDS x y z _ rgb hist\n\
         SIZE 4 4 4 1 4 4\nTYPE F F F U F F\nCOUNT 1 1 1 1 1 3\nWIDTH 2\nHEIGHT 1\n\
         VIEWPOINT 0 0 0 1 0 0 0\nPOINTS 2\nDATA ascii\n\
         0.1 0.2 0.3 0 {rgb} 1 2 3\n0.4 0.5 0.6 0 {rgb} 4 5 6\n"
    );
    let path = dir.path().join("pcl.pcd");
    write_bytes(&path, text.as_bytes());
    let cloud = read_cloud(&path).expect("read PCL ASCII");
    assert_eq!(cloud.positions, vec![[0.1, 0.2, 0.3], [0.4, 0.5, 0.6]]);
    assert_eq!(cloud.colors, Some(vec![[255, 128, 1]; 2]));
    assert!(cloud.attributes.is_empty());

    let bad = text.replace("0.4 0.5 0.6", "0.4 0.5");
    write_bytes(&path, bad.as_bytes());
    let e = fails(&path, read_cloud(&path));
    assert!(e.to_string().contains("line 13"), "{e}");
}

#[test]
fn xyz_variants_commas_comments_headers_and_pts_counts() {
    let dir = tmp();
    let path = dir.path().join("scan.txt");
    write_bytes(
        &path,
        b"x,y,z,intensity\n// exported\n0.1, 0.2, 0.3, 7\n# note\n0.4,0.5,0.6,8\n\n",
    );
    let cloud = read_cloud(&path).expect("read");
    assert_eq!(cloud.positions, vec![[0.1, 0.2, 0.3], [0.4, 0.5, 0.6]]);
    assert_eq!(
        cloud.attributes.get("col3"),
        Some(&Attribute::Scalar(vec![7.0, 8.0]))
    );

    let path = dir.path().join("scan.pts");
    write_bytes(&path, b"2\n1 2 3 10 255 0 0\n4 5 6 11 0 255 0\n");
    let cloud = read_cloud(&path).expect("read PTS");
    assert_eq!(cloud.len(), 2);
    assert_eq!(
        cloud.attributes.keys().collect::<Vec<_>>(),
        ["col3", "col4", "col5", "col6"]
    );

    let path = dir.path().join("normals.xyz");
    write_bytes(&path, b"0 0 0 0 0 1\n1 0 0 0 1 0\n");
    let cloud = read_cloud(&path).expect("read");
    assert_eq!(cloud.normals, Some(vec![[0.0, 0.0, 1.0], [0.0, 1.0, 0.0]]));

    let path = dir.path().join("ragged.xyz");
    write_bytes(&path, b"0 0 0\n1 0 0\n1 2\n");
    let e = fails(&path, read_cloud(&path));
    assert!(e.to_string().contains("line 3"), "{e}");
    write_bytes(&path, b"0 0 0\n1 zero 0\n");
    let e = fails(&path, read_cloud(&path));
    assert!(
        e.to_string().contains("line 2") && e.to_string().contains("zero"),
        "{e}"
    );
}

#[test]
fn npy_big_endian_fortran_doubles_and_flat_arrays() {
    use npyz::WriterBuilder;
    let dir = tmp();
    // 3 points × 4 columns, stored column-major, big-endian f64.
    let rows = [
        [0.1, 0.2, 0.3, 9.0],
        [0.4, 0.5, 0.6, 8.0],
        [0.7, 0.8, 0.9, 7.0],
    ];
    let mut bytes = Vec::new();
    {
        let mut w = npyz::WriteOptions::new()
            .dtype(npyz::DType::Plain(">f8".parse().expect("dtype")))
            .shape(&[3, 4])
            .order(npyz::Order::Fortran)
            .writer(&mut bytes)
            .begin_nd()
            .expect("npy writer");
        for j in 0..4 {
            for r in &rows {
                w.push(&r[j]).expect("push");
            }
        }
        w.finish().expect("finish");
    }
    let path = dir.path().join("fortran.npy");
    write_bytes(&path, &bytes);
    let cloud = read_cloud(&path).expect("read NPY");
    assert_eq!(cloud.positions[1], [0.4, 0.5, 0.6]);
    assert_eq!(
        cloud.attributes.get("col3"),
        Some(&Attribute::Scalar(vec![9.0, 8.0, 7.0]))
    );

    // A flat array of 3N values: refused, with the reason.
    let mut bytes = Vec::new();
    {
        let mut w = npyz::WriteOptions::new()
            .default_dtype()
            .shape(&[9])
            .writer(&mut bytes)
            .begin_nd()
            .expect("npy writer");
        w.extend((0..9).map(|i| i as f32)).expect("extend");
        w.finish().expect("finish");
    }
    let path = dir.path().join("flat.npy");
    write_bytes(&path, &bytes);
    let e = fails(&path, read_cloud(&path));
    assert!(e.to_string().contains("reshape"), "{e}");
}

fn npz_with(
    path: &Path,
    f: impl FnOnce(&mut npyz::npz::NpzWriter<std::io::BufWriter<std::fs::File>>),
) {
    let mut npz = npyz::npz::NpzWriter::create(path).expect("npz");
    f(&mut npz);
    npz.zip_writer().finish().expect("finish zip");
}

fn npz_put<T: npyz::AutoSerialize + Copy>(
    npz: &mut npyz::npz::NpzWriter<std::io::BufWriter<std::fs::File>>,
    name: &str,
    shape: &[u64],
    values: &[T],
) {
    use npyz::WriterBuilder;
    let mut w = npz
        .array::<T>(name, npyz::zip::write::FileOptions::default())
        .expect("entry")
        .default_dtype()
        .shape(shape)
        .begin_nd()
        .expect("begin");
    w.extend(values.iter().copied()).expect("extend");
    w.finish().expect("finish");
}

#[test]
fn npz_keys_kinds_and_fallback_positions() {
    let dir = tmp();
    let path = dir.path().join("scan.npz");
    npz_with(&path, |npz| {
        npz_put(npz, "meta", &[2], &[1.0f32, 2.0]);
        npz_put(
            npz,
            "xyz",
            &[3, 3],
            &[0.0f64, 0.0, 0.0, 0.1, 0.0, 0.0, 0.0, 0.1, 0.0],
        );
        npz_put(
            npz,
            "colors",
            &[3, 3],
            &[1.0f32, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.5],
        );
        npz_put(npz, "seen", &[3], &[true, false, true]);
        npz_put(npz, "segment", &[3], &[2i64, 0, 1]);
        npz_put(npz, "depth", &[3], &[0.5f64, 0.6, 0.7]);
    });
    let cloud = read_cloud(&path).expect("read NPZ");
    assert_eq!(cloud.positions[1], [0.1, 0.0, 0.0]);
    assert_eq!(
        cloud.colors,
        Some(vec![[255, 0, 0], [0, 255, 0], [0, 0, 128]])
    );
    assert_eq!(cloud.mask("seen"), Some(&[true, false, true][..]));
    assert_eq!(cloud.labels("segment").map(|l| l.0), Some(&[2, 0, 1][..]));
    assert_eq!(
        cloud.attributes.get("depth"),
        Some(&Attribute::Scalar(vec![0.5, 0.6, 0.7]))
    );
    // `meta` has another length: not an attribute.
    assert_eq!(cloud.attributes.len(), 3);

    // No known key: the first float N×3 array in archive order.
    let path = dir.path().join("anon.npz");
    npz_with(&path, |npz| {
        npz_put(npz, "ids", &[2, 3], &[1i32, 2, 3, 4, 5, 6]);
        npz_put(npz, "arr_0", &[2, 3], &[0.5f32, 0.5, 0.5, 0.25, 0.25, 0.25]);
        npz_put(npz, "faces", &[1, 3], &[0u32, 1, 1]);
    });
    let mesh = read_mesh(&path).expect("NPZ with faces is a mesh");
    assert_eq!(mesh.vertices, vec![[0.5; 3], [0.25; 3]]);

    let path = dir.path().join("bad-faces.npz");
    npz_with(&path, |npz| {
        npz_put(
            npz,
            "points",
            &[2, 3],
            &[0.5f32, 0.5, 0.5, 0.25, 0.25, 0.25],
        );
        npz_put(npz, "faces", &[1, 3], &[0i32, 1, 5]);
    });
    fails(&path, read_mesh(&path));
}

fn gltf_json(buffer_uri: &str, byte_length: usize, extra_primitive: bool) -> String {
    let points = if extra_primitive {
        r#",{"attributes":{"POSITION":0},"mode":0}"#
    } else {
        ""
    };
    format!(
        r#"{{"asset":{{"version":"2.0"}},"scene":0,"scenes":[{{"nodes":[0,1]}}],
        "nodes":[{{"name":"left","mesh":0,"translation":[1,0,0]}},
                 {{"name":"right","mesh":0,"scale":[2,2,-2],"children":[2]}},
                 {{"mesh":0,"translation":[0,0,5]}}],
        "meshes":[{{"name":"tri","primitives":[{{"attributes":{{"POSITION":0}},"indices":1}}{points}]}}],
        "buffers":[{{"uri":"{buffer_uri}","byteLength":{byte_length}}}],
        "bufferViews":[{{"buffer":0,"byteOffset":0,"byteLength":36}},{{"buffer":0,"byteOffset":36,"byteLength":6}}],
        "accessors":[{{"bufferView":0,"componentType":5126,"count":3,"type":"VEC3","min":[0,0,0],"max":[1,1,0]}},
                     {{"bufferView":1,"componentType":5123,"count":3,"type":"SCALAR"}}]}}"#
    )
}

fn triangle_buffer() -> Vec<u8> {
    let mut b = Vec::new();
    for v in [0.0f32, 0.0, 0.0, 0.1, 0.0, 0.0, 0.0, 0.1, 0.0] {
        b.extend_from_slice(&v.to_le_bytes());
    }
    for i in [0u16, 1, 2] {
        b.extend_from_slice(&i.to_le_bytes());
    }
    b
}

fn base64(bytes: &[u8]) -> String {
    const A: &[u8; 64] = b"ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789+/";
    let mut s = String::new();
    for c in bytes.chunks(3) {
        let n = (u32::from(c[0]) << 16)
            | (u32::from(*c.get(1).unwrap_or(&0)) << 8)
            | u32::from(*c.get(2).unwrap_or(&0));
        for k in 0..4 {
            if k <= c.len() {
                s.push(A[(n >> (18 - 6 * k) & 63) as usize] as char);
            } else {
                s.push('=');
            }
        }
    }
    s
}

#[test]
fn gltf_data_uri_and_external_buffers_with_node_transforms() {
    let dir = tmp();
    let buffer = triangle_buffer();
    let uri = format!("data:application/octet-stream;base64,{}", base64(&buffer));
    let path = dir.path().join("scene.gltf");
    write_bytes(&path, gltf_json(&uri, buffer.len(), true).as_bytes());
    let (mesh, warnings) = warnings_of(|| read_mesh(&path).expect("read glTF"));
    assert!(warnings.contains("not triangle lists"), "{warnings}");
    // Three nodes use the mesh: left, right (mirrored: winding flipped) and right's unnamed
    // child, named by its mesh.
    assert_eq!(mesh.faces.len(), 3);
    assert_eq!(mesh.vertices.len(), 9);
    assert_eq!(mesh.part_names, vec!["left", "right", "tri"]);
    let left = &mesh.vertices[mesh.faces[0][1] as usize];
    assert!((left[0] - 1.1).abs() < 1e-6, "{left:?}");
    // right ∘ child: scale (2, 2, -2) after translating z by 5.
    let moved = mesh.vertices[mesh.faces[2][0] as usize];
    assert_eq!(moved, [0.0, 0.0, -10.0]);
    // Mirroring keeps triangles facing out: (1,0,0)×(0,1,0) = +z, mirrored z flips it back.
    let [a, b, c] = mesh.faces[1].map(|i| mesh.vertices[i as usize]);
    let cross_z = (b[0] - a[0]) * (c[1] - a[1]) - (b[1] - a[1]) * (c[0] - a[0]);
    assert!(cross_z < 0.0, "{cross_z}");

    // The same with the buffer in a file next to the .gltf (percent-escaped name).
    write_bytes(&dir.path().join("tri angle.bin"), &buffer);
    let path = dir.path().join("external.gltf");
    write_bytes(
        &path,
        gltf_json("tri%20angle.bin", buffer.len(), false).as_bytes(),
    );
    let external = read_mesh(&path).expect("read external glTF");
    assert_eq!(external.vertices, mesh.vertices);

    // A buffer shorter than declared, or missing.
    write_bytes(&path, gltf_json("tri%20angle.bin", 4096, false).as_bytes());
    fails(&path, read_mesh(&path));
    write_bytes(
        &path,
        gltf_json("nowhere.bin", buffer.len(), false).as_bytes(),
    );
    fails(&path, read_mesh(&path));
    write_bytes(&path, gltf_json("%ff.bin", buffer.len(), false).as_bytes());
    fails(&path, read_mesh(&path));
}

#[test]
fn stl_ascii_by_hand_and_binary_with_a_solid_header() {
    let dir = tmp();
    let ascii = "solid\n facet normal 0 0 1\n  outer loop\n   vertex 0 0 0\n   vertex 0.1 0 0\n   \
                 vertex 0 0.1 0\n  endloop\n endfacet\n facet normal 0 0 1\n  outer loop\n   \
                 vertex 0.1 0 0\n   vertex 0.1 0.1 0\n   vertex 0 0.1 0\n  endloop\n endfacet\nendsolid\n";
    let path = dir.path().join("hand.stl");
    write_bytes(&path, ascii.as_bytes());
    let mesh = read_mesh(&path).expect("read ASCII STL");
    assert_eq!(mesh.faces.len(), 2);
    assert_eq!(mesh.vertices.len(), 4);
    assert!((mesh.area() - 0.01).abs() < 1e-7);

    // A real binary STL whose 80-byte header starts with "solid".
    let mut bytes = std::fs::read(object("robosuite_bottle.stl")).expect("mesh");
    bytes[..6].copy_from_slice(b"solid ");
    let path = dir.path().join("solid-header.stl");
    write_bytes(&path, &bytes);
    let solid = read_mesh(&path).expect("binary STL with a solid header");
    let original = read_mesh(&object("robosuite_bottle.stl")).expect("mesh");
    assert_eq!(solid, original);
    // And with trailing bytes after the triangles.
    bytes.extend_from_slice(&[0u8; 7]);
    write_bytes(&path, &bytes);
    assert_eq!(read_mesh(&path).expect("trailing bytes"), original);
}

// ---------------------------------------------------------------------------------------
// Bad input

#[test]
fn truncated_binary_files_are_clean_errors() {
    let dir = tmp();
    let path = dir.path().join("whole.ply");
    write_cloud(&path, &sample_cloud()).expect("write");
    let bytes = std::fs::read(&path).expect("read");
    let cut = dir.path().join("truncated-cloud.ply");
    write_bytes(&cut, &bytes[..bytes.len() / 2]);
    let e = fails(&cut, read_cloud(&cut));
    assert!(matches!(e.kind, IoErrorKind::Malformed { .. }), "{e}");

    let mesh_path = dir.path().join("whole-mesh.ply");
    write_mesh(&mesh_path, &sample_mesh()).expect("write");
    let bytes = std::fs::read(&mesh_path).expect("read");
    // Cut inside the face lists, which the size check cannot foresee.
    let cut = dir.path().join("truncated-mesh.ply");
    write_bytes(&cut, &bytes[..bytes.len() - 3]);
    fails(&cut, read_mesh(&cut));

    let bytes = std::fs::read(object("robosuite_can.stl")).expect("mesh");
    let cut = dir.path().join("truncated.stl");
    write_bytes(&cut, &bytes[..bytes.len() - 100]);
    let e = fails(&cut, read_mesh(&cut));
    assert!(e.to_string().contains("truncated"), "{e}");

    for (name, geometry_bytes) in [
        ("cloud.pcd", None),
        ("cloud.npy", None),
        ("cloud.npz", None),
        ("mesh.glb", Some(())),
    ] {
        let whole = dir.path().join(name);
        match geometry_bytes {
            None => write_cloud(&whole, &sample_cloud()).expect("write"),
            Some(()) => write_mesh(&whole, &sample_mesh()).expect("write"),
        }
        let bytes = std::fs::read(&whole).expect("read");
        for keep in [bytes.len() / 3, bytes.len() - 1] {
            let cut = dir.path().join(format!("cut-{keep}-{name}"));
            write_bytes(&cut, &bytes[..keep]);
            fails(&cut, read_geometry(&cut));
        }
    }
}

#[test]
fn a_bad_ply_header_is_a_clean_error() {
    let dir = tmp();
    let path = dir.path().join("bad-header.ply");
    for header in [
        "ply\nformat ascii 1.0\nelement vertex 1\nproperty floot x\nend_header\n0\n",
        "ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\n0\n",
        "ply\nformat binary_middle_endian 1.0\nend_header\n",
        "ply\nformat ascii 1.0\nproperty float x\nend_header\n",
        "ply\nformat ascii 1.0\nelement vertex 1\nproperty float a\nend_header\n1\n",
        "ply\nformat ascii 1.0\nelement vertex 1000000000\nend_header\n",
    ] {
        write_bytes(&path, header.as_bytes());
        let e = fails(&path, read_geometry(&path));
        assert!(matches!(e.kind, IoErrorKind::Malformed { .. }), "{e}");
    }
}

#[test]
fn headers_claiming_a_billion_elements_fail_before_allocating() {
    let dir = tmp();
    let billion = 1_000_000_000u64;
    let mut cases: Vec<(&str, Vec<u8>)> = Vec::new();
    let mut ply = ply_header(
        "binary_little_endian",
        "property float x\nproperty float y\nproperty float z\n",
        billion as usize,
        None,
    );
    ply.extend_from_slice(&[0u8; 120]);
    cases.push(("billion.ply", ply));
    let mut stl = vec![0u8; 80];
    stl.extend_from_slice(&(billion as u32).to_le_bytes());
    stl.extend_from_slice(&[0u8; 500]);
    cases.push(("billion.stl", stl));
    let pcd = format!(
        "VERSION 0.7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nCOUNT 1 1 1\nWIDTH {billion}\n\
         HEIGHT 1\nPOINTS {billion}\nDATA binary\n"
    )
    .into_bytes();
    cases.push(("billion.pcd", [pcd, vec![0u8; 120]].concat()));
    let pcd_count = "VERSION 0.7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nCOUNT 1 1 1000000000000\n\
                     WIDTH 1\nHEIGHT 1\nPOINTS 1\nDATA ascii\n0 0 0\n";
    cases.push(("huge-count.pcd", pcd_count.as_bytes().to_vec()));
    let header = "{'descr': '<f4', 'fortran_order': False, 'shape': (1000000000, 3), }";
    let mut npy = b"\x93NUMPY\x01\x00".to_vec();
    npy.extend_from_slice(&(header.len() as u16).to_le_bytes());
    npy.extend_from_slice(header.as_bytes());
    npy.extend_from_slice(&[0u8; 120]);
    cases.push(("billion.npy", npy));
    let header = "{'descr': '<f4', 'fortran_order': False, 'shape': (4294967296, 4294967296, 3), }";
    let mut npy = b"\x93NUMPY\x01\x00".to_vec();
    npy.extend_from_slice(&(header.len() as u16).to_le_bytes());
    npy.extend_from_slice(header.as_bytes());
    cases.push(("overflow.npy", npy));
    let mut npy2 = b"\x93NUMPY\x02\x00".to_vec();
    npy2.extend_from_slice(&u32::MAX.to_le_bytes());
    cases.push(("huge-header.npy", npy2));
    let glb_json = gltf_json("data:application/octet-stream;base64,AAAA", 3, false).replace(
        r#""count":3,"type":"VEC3""#,
        r#""count":1000000000,"type":"VEC3""#,
    );
    cases.push(("billion.gltf", glb_json.into_bytes()));
    for (name, bytes) in cases {
        let path = dir.path().join(name);
        write_bytes(&path, &bytes);
        let e = fails(&path, read_geometry(&path));
        assert!(
            matches!(e.kind, IoErrorKind::Malformed { .. }),
            "{name}: {e}"
        );
    }
}

#[test]
fn nan_rows_are_dropped_from_clouds_and_refused_in_meshes() {
    let dir = tmp();
    let path = dir.path().join("nan.xyz");
    write_bytes(&path, b"0 0 0\nnan 1 1\n1 1 1\ninf 0 0\n");
    let cloud = read_cloud(&path).expect("read");
    assert_eq!(cloud.positions, vec![[0.0; 3], [1.0; 3]]);

    // Attributes stay aligned with the points kept.
    let mut c = sample_cloud();
    c.positions[5][1] = f32::NAN;
    let path = dir.path().join("nan.ply");
    write_cloud(&path, &c).expect("write");
    let back = read_cloud(&path).expect("read");
    let keep: Vec<usize> = (0..c.len()).filter(|&i| i != 5).collect();
    assert_eq!(back, c.select(&keep));

    let mut m = sample_mesh();
    m.vertices[3][2] = f32::INFINITY;
    let path = dir.path().join("nan-mesh.ply");
    write_mesh(&path, &m).expect("write");
    let e = fails(&path, read_mesh(&path));
    assert!(matches!(e.kind, IoErrorKind::Invalid(_)), "{e}");
}

#[test]
fn empty_files_and_unknown_extensions() {
    let dir = tmp();
    for ext in [
        "ply", "pcd", "xyz", "txt", "pts", "npy", "npz", "obj", "stl", "gltf", "glb",
    ] {
        let path = dir.path().join(format!("empty.{ext}"));
        write_bytes(&path, b"");
        let e = fails(&path, read_geometry(&path));
        assert!(matches!(e.kind, IoErrorKind::Empty), "{ext}: {e}");
    }
    // Well-formed files holding nothing.
    let path = dir.path().join("comments-only.xyz");
    write_bytes(&path, b"# nothing\n\n");
    assert!(matches!(
        fails(&path, read_cloud(&path)).kind,
        IoErrorKind::Empty
    ));
    let path = dir.path().join("no-vertex.ply");
    write_bytes(
        &path,
        b"ply\nformat ascii 1.0\nelement vertex 0\nproperty float x\nproperty float y\nproperty float z\nend_header\n",
    );
    assert!(matches!(
        fails(&path, read_cloud(&path)).kind,
        IoErrorKind::Empty
    ));

    let path = dir.path().join("cloud.foo");
    write_bytes(&path, b"0 0 0\n");
    let e = fails(&path, read_geometry(&path));
    assert!(matches!(e.kind, IoErrorKind::UnknownFormat(_)), "{e}");
    assert!(e.to_string().contains("\"foo\""), "{e}");
    let e = fails(&path, write_cloud(&path, &sample_cloud()));
    assert!(matches!(e.kind, IoErrorKind::UnknownFormat(_)), "{e}");
    let missing = dir.path().join("missing.ply");
    assert!(matches!(
        fails(&missing, read_geometry(&missing)).kind,
        IoErrorKind::Io(_)
    ));
}

#[test]
fn garbage_bytes_are_errors_for_every_format() {
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    let formats = [
        (
            "ply",
            Format::Ply,
            &b"ply\nformat binary_little_endian 1.0\n"[..],
        ),
        ("pcd", Format::Pcd, &b"VERSION 0.7\nFIELDS x y z\n"[..]),
        ("xyz", Format::Xyz, &b"0 0 0\n"[..]),
        ("npy", Format::Npy, &b"\x93NUMPY\x01\x00"[..]),
        ("npz", Format::Npz, &b"PK\x03\x04"[..]),
        ("obj", Format::Obj, &b"v 0 0 0\nf "[..]),
        ("stl", Format::Stl, &b"solid x\n"[..]),
        ("glb", Format::Gltf, &b"glTF\x02\x00\x00\x00"[..]),
    ];
    for (ext, format, magic) in formats {
        let path = PathBuf::from(format!("garbage-input.{ext}"));
        assert_eq!(Format::of(&path).expect("format"), format);
        for trial in 0..200 {
            let len = rng.random_range(0..600);
            let mut bytes: Vec<u8> = (0..len).map(|_| rng.random::<u8>()).collect();
            if trial % 2 == 0 {
                bytes.splice(0..0, magic.iter().copied());
            }
            if let Err(e) = parse_geometry(&path, format, &bytes) {
                assert!(e.to_string().contains("garbage-input"), "{e}");
            }
        }
    }
    // Pure garbage is never a valid file for the binary formats.
    let junk = [0xffu8; 300];
    for (ext, format) in [
        ("ply", Format::Ply),
        ("npy", Format::Npy),
        ("npz", Format::Npz),
        ("glb", Format::Gltf),
        ("pcd", Format::Pcd),
    ] {
        let path = PathBuf::from(format!("junk.{ext}"));
        fails(&path, parse_geometry(&path, format, &junk));
    }
}

#[test]
fn writes_are_atomic() {
    let dir = tmp();
    let path = dir.path().join("keep.ply");
    write_cloud(&path, &sample_cloud()).expect("write");
    let before = std::fs::read(&path).expect("read");
    let e = io::atomic_write(&path, |w| {
        std::io::Write::write_all(w, b"half a file")?;
        Err(std::io::Error::other("disk on fire"))
    })
    .expect_err("failed write");
    assert!(e.to_string().contains("keep.ply") && e.to_string().contains("disk on fire"));
    assert_eq!(std::fs::read(&path).expect("read"), before);
    let leftovers = std::fs::read_dir(dir.path()).expect("dir").count();
    assert_eq!(leftovers, 1, "temporary file left behind");
}

// ---------------------------------------------------------------------------------------
// Regressions found by fuzzing (fuzz/README.md)

/// Parses `bytes` as `format` and returns the result; panics only if the parser does.
fn parse(name: &str, format: Format, bytes: &[u8]) -> Result<tosc::cloud::io::Geometry, IoError> {
    parse_geometry(Path::new(name), format, bytes)
}

#[test]
fn fuzz_ply_far_part_label_is_renumbered_not_padded() {
    // A face part of 2^32 - 1 once made the reader name four billion parts.
    let text = "ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\n\
                property float z\nelement face 2\nproperty list uchar int vertex_indices\n\
                property uint part\nend_header\n0 0 0\n1 0 0\n0 1 0\n3 0 1 2 4294967295\n3 0 2 1 3\n";
    let mesh = match parse("far-part.ply", Format::Ply, text.as_bytes()).expect("valid PLY") {
        tosc::cloud::io::Geometry::Mesh(m) => m,
        tosc::cloud::io::Geometry::Cloud(_) => panic!("expected a mesh"),
    };
    assert_eq!(mesh.face_parts, Some(vec![1, 0]));
    assert_eq!(mesh.part_names, vec!["part3", "part4294967295"]);
}

#[test]
fn fuzz_obj_face_indices_past_the_elements_are_errors() {
    // tobj once overflowed on a relative normal index reaching before the first normal.
    for (face, what) in [
        ("f 1//-15 2//2 3//3", "normal"),
        ("f 1//9223372036854775807 2//2 3//3", "normal"),
        ("f 1/-4 2 3", "texture coordinate"),
        ("f 0 1 2", "vertex"),
        ("f 1 2 4", "vertex"),
    ] {
        let text =
            format!("v 0 0 0\nv 1 0 0\nv 0 1 0\nvt 0 0\nvn 0 0 1\nvn 0 0 1\nvn 0 0 1\n{face}\n");
        let e = parse("bad-index.obj", Format::Obj, text.as_bytes()).expect_err(face);
        let msg = e.to_string();
        assert!(
            msg.contains("bad-index.obj") && msg.contains("line 8") && msg.contains(what),
            "{msg}"
        );
    }
    // ... also when a later line is not UTF-8: tobj uses the lines before it.
    let text = b"v 0 0 0\nv 1 0 0\nv 0 1 0\nvn 0 0 1\ng a\nf 1//1 2//-12 3//1\ng b\nf \x9d\n";
    let e = parse("not-utf8.obj", Format::Obj, text).expect_err("bad index");
    assert!(e.to_string().contains("line 6"), "{e}");
    let ok = "v 0 0 0\nv 1 0 0\nv 0 1 0\nvn 0 0 1\nf -3//-1 -2//-1 -1//-1\n";
    assert!(parse("relative.obj", Format::Obj, ok.as_bytes()).is_ok());
}

#[test]
fn fuzz_glb_length_shorter_than_its_header_is_an_error() {
    // The gltf crate once subtracted the header size from a declared length of 1536.
    let mut glb = b"glTF\x02\x00\x00\x00".to_vec();
    for declared in [0u32, 11] {
        let mut bytes = glb.clone();
        bytes.extend_from_slice(&declared.to_le_bytes());
        bytes.extend_from_slice(b"\x06\x00\x00\x00JSON{}    ");
        let e = parse("short.glb", Format::Gltf, &bytes).expect_err("short GLB");
        assert!(e.to_string().contains("short.glb"), "{e}");
    }
    glb.truncate(6);
    assert!(parse("short.glb", Format::Gltf, &glb).is_err());
}

// ---------------------------------------------------------------------------------------
// Fuzzing seeds

/// Writes small files of every format into `$TOSC_FUZZ_SEEDS/<target>/`, the seed corpora of
/// `fuzz/run.sh`. Ignored: run by that script only.
#[test]
#[ignore = "writes fuzzing seeds; run by fuzz/run.sh"]
fn write_fuzz_seeds() {
    let Some(root) = std::env::var_os("TOSC_FUZZ_SEEDS").map(PathBuf::from) else {
        panic!("set TOSC_FUZZ_SEEDS to the corpus folder");
    };
    let mut small = sample_cloud();
    let keep: Vec<usize> = (0..6).collect();
    small = small.select(&keep);
    let mesh = sample_mesh();
    let put = |target: &str, name: &str, bytes: &[u8]| {
        let dir = root.join(target);
        std::fs::create_dir_all(&dir).expect("corpus dir");
        write_bytes(&dir.join(name), bytes);
    };
    let dir = tmp();
    let written = |name: &str, f: &dyn Fn(&Path)| {
        let p = dir.path().join(name);
        f(&p);
        std::fs::read(&p).expect("seed")
    };
    // Text and binary where the format has both.
    let both = [WriteOptions::default(), WriteOptions::ascii()];
    let one = [WriteOptions::default()];
    for (target, ext, variants) in [
        ("ply", "ply", &both[..]),
        ("pcd", "pcd", &both[..]),
        ("xyz", "xyz", &one[..]),
        ("npy", "npy", &one[..]),
        ("npz", "npz", &one[..]),
    ] {
        for &options in variants {
            let name = format!("cloud-{}.{ext}", options.ascii);
            let bytes = written(&name, &|p| {
                write_cloud_with(p, &small, &options).expect("write seed");
            });
            put(target, &name, &bytes);
        }
    }
    for (target, ext, variants) in [
        ("ply", "ply", &both[..]),
        ("obj", "obj", &one[..]),
        ("stl", "stl", &one[..]),
        ("gltf", "glb", &one[..]),
        ("npz", "npz", &one[..]),
    ] {
        for &options in variants {
            let name = format!("mesh-{}.{ext}", options.ascii);
            let bytes = written(&name, &|p| {
                write_mesh_with(p, &mesh, &options).expect("write seed");
            });
            put(target, &name, &bytes);
        }
    }
    put(
        "ply",
        "hand.ply",
        b"ply\nformat ascii 1.0\ncomment tosc-parts lid,cup\nelement vertex 3\nproperty float x\n\
          property float y\nproperty float z\nproperty uchar red\nproperty uchar green\n\
          property uchar blue\nelement face 1\nproperty list uchar uint vertex_index\n\
          property int label\nend_header\n0 0 0 1 2 3\n1 0 0 4 5 6\n0 1 0 7 8 9\n3 0 1 2 1\n",
    );
    put(
        "pcd",
        "pcl.pcd",
        b"VERSION 0.7\nFIELDS x y z _ rgb\nSIZE 4 4 4 1 4\nTYPE F F F U U\nCOUNT 1 1 1 1 1\n\
          WIDTH 2\nHEIGHT 1\nVIEWPOINT 0 0 0 1 0 0 0\nPOINTS 2\nDATA ascii\n\
          0.1 0.2 0.3 0 16711680\n0.4 0.5 0.6 0 255\n",
    );
    put(
        "xyz",
        "scan.txt",
        b"x,y,z,i\n// c\n0.1, 0.2, 0.3, 7\n0.4,0.5,0.6,8\n",
    );
    put(
        "xyz",
        "scan.pts",
        b"2\n1 2 3 10 255 0 0\n4 5 6 11 0 255 0\n",
    );
    let buffer = triangle_buffer();
    let uri = format!("data:application/octet-stream;base64,{}", base64(&buffer));
    put(
        "gltf",
        "scene.gltf",
        gltf_json(&uri, buffer.len(), true).as_bytes(),
    );
    put(
        "stl",
        "hand.stl",
        b"solid t\nfacet normal 0 0 1\nouter loop\nvertex 0 0 0\nvertex 1 0 0\nvertex 0 1 0\n\
          endloop\nendfacet\nendsolid t\n",
    );
    // The smallest real meshes, as the formats occur in the wild.
    for name in ["metaworld_hammerhandle.stl", "robosuite_bottle.stl"] {
        put("stl", name, &std::fs::read(object(name)).expect("mesh"));
    }
    let mug = std::fs::read_to_string(object("pybullet_mug.obj")).expect("mug");
    let head: String = mug.lines().take(120).collect::<Vec<_>>().join("\n");
    put("obj", "mug-head.obj", head.as_bytes());
}
