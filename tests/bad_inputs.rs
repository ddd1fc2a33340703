//! The bad-input matrix: every class of bad input a lab produces × every entry point that
//! reads it (`info`, `convert`, `run`, `grasp`, `score`, `replay`, the app's loader).
//!
//! Each must give one clear message that names the file and what is wrong, exit non-zero,
//! never panic, print no repeated "x: x" chain, and leave earlier results in place; where a
//! user would expect it to go on (NaN rows, millimetre units, a few bad faces) it goes on
//! with one warning. The external programs' hangs, crashes and garbage are covered where
//! their protocol is (`src/plugin`, `src/generate/command.rs`, `src/regions/command.rs`).
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use prost::Message as _;
use tosc::app::{AppState, Command as AppCommand, InspectorApp, Level};
use tosc::cloud::io::{self, WriteOptions};
use tract_onnx::pb;

const MUG_PARTIAL: &str = concat!(
    env!("CARGO_MANIFEST_DIR"),
    "/assets/samples/pybullet_mug_partial.ply"
);
const MUG_MESH: &str = concat!(
    env!("CARGO_MANIFEST_DIR"),
    "/assets/objects/pybullet_mug.obj"
);
const MODELS: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/assets/models");
const SESSION: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/sessions/mug_pour.json");
const TASK: &str = "pour water from the mug";

fn tosc(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_tosc"))
        .args(args)
        .env("RUST_LOG", "warn")
        .env("NO_COLOR", "1")
        .output()
        .expect("the tosc binary runs")
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

fn name(p: &Path) -> String {
    p.file_name().unwrap().to_string_lossy().into_owned()
}

/// Whether a run of `": "`-separated segments repeats right after itself ("x: x").
fn repeats(message: &str) -> Option<String> {
    let parts: Vec<&str> = message.split(": ").collect();
    for len in 1..=parts.len() / 2 {
        for i in 0..=parts.len() - 2 * len {
            if parts[i..i + len] == parts[i + len..i + 2 * len] {
                return Some(parts[i..i + len].join(": "));
            }
        }
    }
    None
}

/// What an entry point must do with a bad input.
#[derive(Debug, Clone, Copy)]
enum Expect {
    /// Fail with one error naming the file and containing each of these (any case).
    Fails(&'static [&'static str]),
    /// Succeed, with exactly one warning containing this (`""`: no warning asked for).
    GoesOn(&'static str),
}

/// Checks a `tosc` run against `expect` for the bad file `file`.
fn check(what: &str, out: &Output, file: &Path, expect: Expect) {
    let stderr = String::from_utf8_lossy(&out.stderr);
    let ctx = format!("{what}\n--- stderr:\n{stderr}");
    assert!(!stderr.contains("panicked"), "{ctx}");
    match expect {
        Expect::Fails(needles) => {
            assert!(!out.status.success(), "must fail: {ctx}");
            let errors: Vec<&str> = stderr.lines().filter(|l| l.starts_with("error")).collect();
            assert_eq!(errors.len(), 1, "one error line: {ctx}");
            let error = errors[0];
            assert!(error.contains(&name(file)), "names {}: {ctx}", name(file));
            let lower = error.to_lowercase();
            for n in needles {
                assert!(lower.contains(&n.to_lowercase()), "says {n:?}: {ctx}");
            }
            assert_eq!(repeats(error), None, "a repeated chain: {ctx}");
        }
        Expect::GoesOn(warning) => {
            assert!(out.status.success(), "must go on: {ctx}");
            if !warning.is_empty() {
                let n = stderr.lines().filter(|l| l.contains(warning)).count();
                assert_eq!(n, 1, "one warning with {warning:?}: {ctx}");
            }
        }
    }
}

/// Earlier results that a failed command must leave as they are.
struct Earlier {
    files: Vec<(PathBuf, Vec<u8>)>,
}

impl Earlier {
    fn new(paths: &[PathBuf]) -> Self {
        let files = paths
            .iter()
            .enumerate()
            .map(|(i, p)| {
                std::fs::create_dir_all(p.parent().unwrap()).unwrap();
                let bytes = format!("earlier result {i}\n").into_bytes();
                std::fs::write(p, &bytes).unwrap();
                (p.clone(), bytes)
            })
            .collect();
        Self { files }
    }

    fn check(&self, what: &str) {
        for (p, bytes) in &self.files {
            let now = std::fs::read(p).unwrap_or_default();
            assert_eq!(&now, bytes, "{what}: {} changed or vanished", p.display());
        }
    }
}

/// Every CLI entry point that reads a cloud or mesh file, with its expectation.
struct Entries {
    info: Expect,
    convert: Expect,
    run: Expect,
    grasp: Expect,
    score: Expect,
    app: Expect,
}

impl Entries {
    fn all(e: Expect) -> Self {
        Self {
            info: e,
            convert: e,
            run: e,
            grasp: e,
            score: e,
            app: e,
        }
    }
}

/// Runs `file` through every entry point. `work` is a scratch folder of this file's own.
fn through_every_entry(file: &Path, e: &Entries, work: &Path) {
    let what = |cmd: &str| format!("{cmd} {}", name(file));
    check(&what("info"), &tosc(&["info", s(file)]), file, e.info);

    let converted = work.join("converted.ply");
    let earlier = Earlier::new(std::slice::from_ref(&converted));
    let out = tosc(&["convert", s(file), s(&converted)]);
    check(&what("convert"), &out, file, e.convert);
    if out.status.success() {
        io::read_geometry(&converted).expect("what convert wrote reads back");
    } else {
        earlier.check(&what("convert"));
    }

    let run_dir = work.join("run");
    let session = work.join("run.session.json");
    let rrd = work.join("run.rrd");
    let earlier = Earlier::new(&[run_dir.join("report.json"), session.clone(), rrd.clone()]);
    let out = tosc(&[
        "run",
        s(file),
        "--category",
        "mug",
        "--task",
        TASK,
        "-q",
        "-o",
        s(&run_dir),
        "--session",
        s(&session),
        "--rrd",
        s(&rrd),
    ]);
    check(&what("run"), &out, file, e.run);
    if !out.status.success() {
        earlier.check(&what("run"));
    }

    let grasp_dir = work.join("grasp");
    let earlier = Earlier::new(&[grasp_dir.join("grasps.json")]);
    let out = tosc(&[
        "grasp",
        s(file),
        "--task",
        TASK,
        "-k",
        "2",
        "--steps",
        "2",
        "-q",
        "-o",
        s(&grasp_dir),
    ]);
    check(&what("grasp"), &out, file, e.grasp);
    if !out.status.success() {
        earlier.check(&what("grasp"));
    }

    check(&what("score"), &tosc(&["score", s(file)]), file, e.score);
    app_loads(file, e.app);
}

/// The app's loader (a job, as File ▸ Open runs it): an error in the log naming the file
/// and no layer, or the layer with at most the one warning.
fn app_loads(file: &Path, expect: Expect) {
    let mut app = InspectorApp::new(AppState::default(), None);
    app.push(AppCommand::Open(vec![file.to_path_buf()]));
    app.apply_commands(true);
    let log: Vec<(Level, String)> = app
        .log()
        .iter()
        .map(|e| (e.level, e.text.clone()))
        .collect();
    let errors: Vec<&String> = log
        .iter()
        .filter(|(l, _)| *l == Level::Error)
        .map(|(_, t)| t)
        .collect();
    let ctx = format!("app loading {}: {log:?}", name(file));
    match expect {
        Expect::Fails(needles) => {
            assert_eq!(app.layers().count(), 0, "{ctx}");
            assert_eq!(errors.len(), 1, "{ctx}");
            assert!(errors[0].contains(&name(file)), "{ctx}");
            for n in needles {
                assert!(
                    errors[0].to_lowercase().contains(&n.to_lowercase()),
                    "{ctx}"
                );
            }
            assert_eq!(repeats(errors[0]), None, "{ctx}");
        }
        Expect::GoesOn(warning) => {
            assert!(errors.is_empty(), "{ctx}");
            assert_eq!(app.layers().count(), 1, "{ctx}");
            if !warning.is_empty() {
                let n = log.iter().filter(|(_, t)| t.contains(warning)).count();
                assert_eq!(n, 1, "{ctx}");
            }
        }
    }
}

fn mug_cloud() -> tosc::cloud::PointCloud {
    io::read_cloud(Path::new(MUG_PARTIAL)).unwrap()
}

/// The mug's partial scan and mesh in every format we read, written by our writers.
fn every_format(dir: &Path) -> Vec<PathBuf> {
    let cloud = mug_cloud();
    let mesh = io::read_mesh(Path::new(MUG_MESH)).unwrap();
    let mut files = Vec::new();
    for ext in ["ply", "pcd", "npy", "npz"] {
        let p = dir.join(format!("scan.{ext}"));
        io::write_cloud(&p, &cloud).unwrap();
        files.push(p);
    }
    let p = dir.join("scan_ascii.ply");
    io::write_cloud_with(&p, &cloud, &WriteOptions { ascii: true }).unwrap();
    files.push(p);
    for ext in ["stl", "glb"] {
        let p = dir.join(format!("mesh.{ext}"));
        io::write_mesh(&p, &mesh).unwrap();
        files.push(p);
    }
    files
}

#[test]
fn truncated_files_of_each_format() {
    let d = tempfile::tempdir().unwrap();
    for full in every_format(d.path()) {
        let bytes = std::fs::read(&full).unwrap();
        let cut = d.path().join(format!("truncated_{}", name(&full)));
        std::fs::write(&cut, &bytes[..bytes.len() * 3 / 5]).unwrap();
        let work = d.path().join(format!("work_{}", name(&cut)));
        through_every_entry(&cut, &Entries::all(Expect::Fails(&[])), &work);
    }
}

#[test]
fn empty_files_and_random_bytes_of_each_format() {
    let d = tempfile::tempdir().unwrap();
    let mut state = 0x2545_f491_4f6c_dd1d_u64;
    for ext in [
        "ply", "pcd", "xyz", "npy", "npz", "obj", "stl", "glb", "gltf",
    ] {
        let empty = d.path().join(format!("empty.{ext}"));
        std::fs::write(&empty, b"").unwrap();
        let work = d.path().join(format!("work_empty_{ext}"));
        through_every_entry(&empty, &Entries::all(Expect::Fails(&["empty"])), &work);

        let random = d.path().join(format!("random.{ext}"));
        let bytes: Vec<u8> = (0..4096)
            .map(|_| {
                // xorshift: fixed bytes, no dependency.
                state ^= state << 13;
                state ^= state >> 7;
                state ^= state << 17;
                state.to_le_bytes()[3]
            })
            .collect();
        std::fs::write(&random, &bytes).unwrap();
        let work = d.path().join(format!("work_random_{ext}"));
        through_every_entry(&random, &Entries::all(Expect::Fails(&[])), &work);
    }
}

#[test]
fn headers_that_claim_four_billion_points() {
    let d = tempfile::tempdir().unwrap();
    let files: [(&str, Vec<u8>); 4] = [
        (
            "lying.ply",
            b"ply\nformat binary_little_endian 1.0\nelement vertex 4000000000\nproperty float x\n\
              property float y\nproperty float z\nend_header\n"
                .iter()
                .copied()
                .chain([0u8; 120])
                .collect(),
        ),
        (
            "lying.pcd",
            b"VERSION .7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nCOUNT 1 1 1\nWIDTH 4000000000\n\
              HEIGHT 1\nPOINTS 4000000000\nDATA binary\n"
                .iter()
                .copied()
                .chain([0u8; 120])
                .collect(),
        ),
        ("lying.stl", {
            let mut b = vec![0u8; 80];
            b.extend_from_slice(&4_000_000_000_u32.to_le_bytes());
            b.extend_from_slice(&[0u8; 100]);
            b
        }),
        ("lying.npy", {
            let header = "{'descr': '<f4', 'fortran_order': False, 'shape': (4000000000, 3), }";
            let mut h = header.to_owned();
            while !(10 + h.len() + 1).is_multiple_of(64) {
                h.push(' ');
            }
            h.push('\n');
            let mut b = b"\x93NUMPY\x01\x00".to_vec();
            b.extend_from_slice(&u16::try_from(h.len()).unwrap().to_le_bytes());
            b.extend_from_slice(h.as_bytes());
            b.extend_from_slice(&[0u8; 96]);
            b
        }),
    ];
    for (file, bytes) in files {
        let p = d.path().join(file);
        std::fs::write(&p, bytes).unwrap();
        let work = d.path().join(format!("work_{file}"));
        through_every_entry(&p, &Entries::all(Expect::Fails(&["4000000000"])), &work);
    }
}

fn write_xyz(path: &Path, rows: impl IntoIterator<Item = String>) {
    let text: String = rows.into_iter().map(|r| r + "\n").collect();
    std::fs::write(path, text).unwrap();
}

fn rows(points: &[[f32; 3]]) -> Vec<String> {
    points
        .iter()
        .map(|p| format!("{} {} {}", p[0], p[1], p[2]))
        .collect()
}

#[test]
fn nan_rows_and_millimetre_units_go_on_with_one_warning() {
    let d = tempfile::tempdir().unwrap();
    let cloud = mug_cloud();
    let nan = d.path().join("nan_rows.xyz");
    let mut lines = rows(&cloud.positions);
    for i in (0..lines.len()).step_by(97) {
        lines[i] = if i % 2 == 0 { "nan 0 0" } else { "0 inf -inf" }.to_owned();
    }
    write_xyz(&nan, lines);
    let work = d.path().join("work_nan");
    through_every_entry(&nan, &Entries::all(Expect::GoesOn("NaN")), &work);

    let mm = d.path().join("millimetres.ply");
    let mut scaled = cloud.clone();
    for p in &mut scaled.positions {
        *p = p.map(|c| c * 1000.0);
    }
    io::write_cloud(&mm, &scaled).unwrap();
    let work = d.path().join("work_mm");
    through_every_entry(&mm, &Entries::all(Expect::GoesOn("units across")), &work);
}

#[test]
fn points_that_span_no_surface() {
    let d = tempfile::tempdir().unwrap();
    let n = 600;
    let at = [0.2_f32, 0.9, -0.4];
    let one = d.path().join("one_point.xyz");
    write_xyz(&one, rows(&[at]));
    let same = d.path().join("all_identical.xyz");
    write_xyz(&same, rows(&vec![at; n]));
    let line = d.path().join("collinear.xyz");
    let t = |i: usize| i as f32 / n as f32 * 0.1;
    write_xyz(
        &line,
        rows(
            &(0..n)
                .map(|i| [at[0] + t(i), at[1] - 2.0 * t(i), at[2] + 0.5 * t(i)])
                .collect::<Vec<_>>(),
        ),
    );
    let plane = d.path().join("coplanar.xyz");
    write_xyz(
        &plane,
        rows(
            &(0..n)
                .map(|i| [at[0] + t(i), at[1] + t((i * 7919) % n), at[2]])
                .collect::<Vec<_>>(),
        ),
    );
    // Files that read fine: viewing them is no error, computing on them is.
    let reads = Expect::GoesOn("");
    let refused = |needles| Entries {
        info: reads,
        convert: reads,
        run: Expect::Fails(needles),
        grasp: Expect::Fails(needles),
        score: Expect::Fails(needles),
        app: reads,
    };
    for (file, entries) in [
        (&one, refused(&["at least 16", "1"])),
        (&same, refused(&["coincide"])),
        (&line, refused(&["one line"])),
        (
            &plane,
            // A flat cloud is a thin plate to score and grasp, but hidden point removal
            // and the depth view need depth.
            Entries {
                run: Expect::Fails(&["one plane"]),
                grasp: reads,
                score: reads,
                ..refused(&[])
            },
        ),
    ] {
        let work = d.path().join(format!("work_{}", name(file)));
        through_every_entry(file, &entries, &work);
    }
}

/// A closed cube, plus zero-area faces and a fin on one of its edges.
fn write_bad_mesh(path: &Path, zero_area_only: bool) {
    let mut text = String::new();
    for x in [0.0, 0.1] {
        for y in [0.0, 0.1] {
            for z in [0.0, 0.1] {
                writeln!(text, "v {x} {y} {z}").unwrap();
            }
        }
    }
    text += "v 0.05 0.05 0.05\nv 0.2 0.05 0.05\n";
    let cube = [
        [1, 2, 4],
        [1, 4, 3],
        [5, 7, 8],
        [5, 8, 6],
        [1, 5, 6],
        [1, 6, 2],
        [3, 4, 8],
        [3, 8, 7],
        [1, 3, 7],
        [1, 7, 5],
        [2, 6, 8],
        [2, 8, 4],
    ];
    let bad = [[1, 1, 2], [1, 2, 2], [9, 9, 9], [1, 2, 10]];
    let faces: Vec<[i32; 3]> = if zero_area_only {
        vec![[1, 1, 2], [1, 2, 2]]
    } else {
        cube.into_iter().chain(bad).collect()
    };
    for f in faces {
        writeln!(text, "f {} {} {}", f[0], f[1], f[2]).unwrap();
    }
    std::fs::write(path, text).unwrap();
}

#[test]
fn meshes_with_degenerate_and_non_manifold_faces() {
    let d = tempfile::tempdir().unwrap();
    let bad = d.path().join("fin_and_slivers.obj");
    write_bad_mesh(&bad, false);
    let work = d.path().join("work_bad");
    through_every_entry(&bad, &Entries::all(Expect::GoesOn("degenerate")), &work);

    let flat = d.path().join("zero_area.obj");
    write_bad_mesh(&flat, true);
    let sampled = Expect::Fails(&["zero surface area"]);
    let entries = Entries {
        run: sampled,
        grasp: sampled,
        score: sampled,
        ..Entries::all(Expect::GoesOn("degenerate"))
    };
    let work = d.path().join("work_flat");
    through_every_entry(&flat, &entries, &work);

    // As the object the grasp metrics are measured against.
    let out = tosc(&[
        "grasp",
        MUG_PARTIAL,
        "--object",
        s(&flat),
        "--task",
        TASK,
        "-k",
        "1",
        "--steps",
        "2",
        "-q",
    ]);
    check(
        "grasp --object zero_area.obj",
        &out,
        &flat,
        Expect::Fails(&[]),
    );
}

/// `model` with its first input changed by `edit` (its name, shape or element type).
fn edited_model(model: &Path, out: &Path, edit: impl FnOnce(&mut pb::ValueInfoProto)) {
    let mut m = pb::ModelProto::decode(&*std::fs::read(model).unwrap()).unwrap();
    edit(&mut m.graph.as_mut().unwrap().input[0]);
    std::fs::write(out, m.encode_to_vec()).unwrap();
}

fn tensor_type(v: &mut pb::ValueInfoProto) -> &mut pb::type_proto::Tensor {
    let pb::type_proto::Value::TensorType(t) = v.r#type.as_mut().unwrap().value.as_mut().unwrap();
    t
}

/// Garbage, empty, and models whose first input has another name, shape or element type.
fn bad_models(dir: &Path, model: &Path) -> Vec<(PathBuf, &'static [&'static str])> {
    let stem = model.file_stem().unwrap().to_string_lossy().into_owned();
    let garbage = dir.join(format!("{stem}.garbage.onnx"));
    std::fs::write(&garbage, b"\x08\x07garbage that is not protobuf \xff\xfe").unwrap();
    let empty = dir.join(format!("{stem}.empty.onnx"));
    std::fs::write(&empty, b"").unwrap();
    let renamed = dir.join(format!("{stem}.renamed.onnx"));
    edited_model(model, &renamed, |v| "not_the_input".clone_into(&mut v.name));
    let shaped = dir.join(format!("{stem}.shape.onnx"));
    edited_model(model, &shaped, |v| {
        let dims = &mut tensor_type(v).shape.as_mut().unwrap().dim;
        dims[1].value = Some(pb::tensor_shape_proto::dimension::Value::DimValue(63));
    });
    let typed = dir.join(format!("{stem}.dtype.onnx"));
    edited_model(model, &typed, |v| tensor_type(v).elem_type = 11); // double
    vec![
        (garbage, &["not an ONNX model"]),
        (empty, &[]),
        (renamed, &["not_the_input"]),
        (shaped, &["63"]),
        (typed, &[]),
    ]
}

#[test]
fn onnx_models_that_are_garbage_or_break_the_contract() {
    let d = tempfile::tempdir().unwrap();
    let dae = Path::new(MODELS).join("dae.onnx");
    for (model, needles) in bad_models(d.path(), &dae) {
        let out = tosc(&["score", MUG_PARTIAL, "--model", s(&model)]);
        check(
            &format!("score --model {}", name(&model)),
            &out,
            &model,
            Expect::Fails(needles),
        );
    }
    // FlowGrasp's two networks: a bad one beside a good other, found by its name
    // (`…encoder…` ↔ `…velocity…`).
    for (bad_net, good_net) in [("encoder", "velocity"), ("velocity", "encoder")] {
        let dir = d.path().join(bad_net);
        std::fs::create_dir_all(&dir).unwrap();
        let shipped = Path::new(MODELS).join(format!("flowgrasp_{bad_net}.onnx"));
        for (model, needles) in bad_models(&dir, &shipped) {
            let other = dir.join(name(&model).replace(bad_net, good_net));
            std::fs::copy(
                Path::new(MODELS).join(format!("flowgrasp_{good_net}.onnx")),
                &other,
            )
            .unwrap();
            let encoder = if bad_net == "encoder" { &model } else { &other };
            let out = tosc(&[
                "grasp",
                MUG_PARTIAL,
                "--task",
                TASK,
                "-k",
                "1",
                "-q",
                "--model",
                s(encoder),
            ]);
            let what = format!("grasp --model {} ({})", name(encoder), name(&model));
            check(&what, &out, &model, Expect::Fails(needles));
            let run_dir = dir.join("run");
            let earlier = Earlier::new(&[run_dir.join("report.json")]);
            let out = tosc(&[
                "run",
                MUG_PARTIAL,
                "--category",
                "mug",
                "--task",
                TASK,
                "-q",
                "--grasps",
                "1",
                "--grasp-model",
                s(encoder),
                "-o",
                s(&run_dir),
            ]);
            let what = format!("run --grasp-model {} ({})", name(encoder), name(&model));
            check(&what, &out, &model, Expect::Fails(needles));
            earlier.check(&what);
        }
    }
}

/// The example session, beside a copy of its input, edited by `edit` (or its bytes cut).
fn session_copy(dir: &Path, file: &str, edit: impl FnOnce(&mut serde_json::Value)) -> PathBuf {
    let sessions = dir.join("sessions");
    std::fs::create_dir_all(&sessions).unwrap();
    let samples = dir.join("assets/samples");
    std::fs::create_dir_all(&samples).unwrap();
    let input = samples.join("pybullet_mug_partial.ply");
    if !input.exists() {
        std::fs::copy(MUG_PARTIAL, &input).unwrap();
    }
    let mut v: serde_json::Value =
        serde_json::from_slice(&std::fs::read(SESSION).unwrap()).unwrap();
    edit(&mut v);
    let p = sessions.join(file);
    std::fs::write(&p, serde_json::to_vec_pretty(&v).unwrap()).unwrap();
    p
}

#[test]
fn sessions_truncated_edited_or_whose_input_changed_or_vanished() {
    let d = tempfile::tempdir().unwrap();
    let replay = |session: &Path, expect: Expect| {
        let out_dir = d.path().join(format!("replayed_{}", name(session)));
        let earlier = Earlier::new(&[out_dir.join("input.ply")]);
        let out = tosc(&["replay", s(session), "-q", "-o", s(&out_dir)]);
        check(&format!("replay {}", name(session)), &out, session, expect);
        earlier.check(&format!("replay {}", name(session)));
    };
    let whole = session_copy(d.path(), "whole.json", |_| {});
    let bytes = std::fs::read(&whole).unwrap();
    let cut = d.path().join("sessions/truncated.json");
    std::fs::write(&cut, &bytes[..bytes.len() / 2]).unwrap();
    replay(&cut, Expect::Fails(&["EOF"]));
    let empty = d.path().join("sessions/empty.json");
    std::fs::write(&empty, b"").unwrap();
    replay(&empty, Expect::Fails(&[]));
    let other = session_copy(d.path(), "not_a_session.json", |v| {
        v["format"] = "something-else".into();
    });
    replay(&other, Expect::Fails(&["not a TOSC session"]));
    let version = session_copy(d.path(), "version_99.json", |v| v["version"] = 99.into());
    replay(&version, Expect::Fails(&["version 99"]));
    let typed = session_copy(d.path(), "bad_type.json", |v| {
        v["params"]["viewpoint"] = "everywhere".into();
    });
    replay(&typed, Expect::Fails(&["malformed session"]));
    let seed = session_copy(d.path(), "edited_seed.json", |v| {
        v["params"]["seed"] = 7.into();
    });
    replay(&seed, Expect::Fails(&["differs from the recording"]));
    let results = session_copy(d.path(), "edited_results.json", |v| {
        let r = v["results"].as_array_mut().unwrap();
        r.truncate(2);
    });
    replay(&results, Expect::Fails(&["differs from the recording"]));
    let moved = session_copy(d.path(), "input_moved.json", |v| {
        v["input"]["path"] = "../assets/samples/elsewhere.ply".into();
    });
    replay(
        &moved,
        Expect::Fails(&["input is missing", "elsewhere.ply"]),
    );

    // The input changed under the session (one byte of the file it points at).
    let changed = session_copy(d.path(), "input_changed.json", |v| {
        v["input"]["path"] = "../assets/samples/changed.ply".into();
    });
    let mut input = std::fs::read(MUG_PARTIAL).unwrap();
    let last = input.len() - 5;
    input[last] ^= 1;
    std::fs::write(d.path().join("assets/samples/changed.ply"), input).unwrap();
    replay(&changed, Expect::Fails(&["changed", "changed.ply"]));

    // And the untouched copy still replays: bit for bit on the CPU class it was recorded
    // on; on another, tract rounds the model's stages in the last bits, and the replay
    // says only those differ (as `tests/pipeline.rs` `the_example_session_replays`).
    let out = tosc(&["replay", s(&whole), "-q"]);
    let recorded_on: serde_json::Value = serde_json::from_slice(&bytes).unwrap();
    if recorded_on["machine"].as_str() == Some(tosc::session::machine_class().as_str()) {
        check("replay whole.json", &out, &whole, Expect::GoesOn(""));
    } else if !out.status.success() {
        check(
            "replay whole.json",
            &out,
            &whole,
            Expect::Fails(&["(recorded on a", "stage(s) score, restore"]),
        );
    }
}

#[test]
fn repeated_chains_are_found() {
    assert_eq!(repeats("a: b: b"), Some("b".to_owned()));
    assert_eq!(repeats("a: b c: d: b c: d"), Some("b c: d".to_owned()));
    assert_eq!(
        repeats("cannot read x.ply: malformed PLY file: x.ply"),
        None
    );
}
