//! `tosc grasp` end to end on the contract-valid fixture model (`tests/data/flowgrasp/`,
//! random weights: the grasps are not good, the plumbing is what is checked): outputs
//! (`-o`), `--json`, `--rrd` read back with Rerun's decoder, determinism per seed, the task
//! region from the lexicon, contract errors through the CLI.

#![allow(clippy::expect_used, clippy::unwrap_used)]

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use re_log_encoding::DecoderApp;
use rerun::external::arrow::array::Array as _;
use rerun::log::{Chunk, LogMsg};
use serde_json::Value;
use tosc::cloud::io::{Geometry, read_arrays, read_geometry, write_cloud, write_mesh};
use tosc::geom::sampling::sample_mesh;
use tosc::record::paths;
use tosc::shapes::{Category, generate};

fn root() -> &'static Path {
    Path::new(env!("CARGO_MANIFEST_DIR"))
}

fn fixture(rel: &str) -> PathBuf {
    root().join("tests/data/flowgrasp").join(rel)
}

fn mug_partial() -> PathBuf {
    root().join("assets/samples/pybullet_mug_partial.ply")
}

fn tosc(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_tosc"))
        .args(args)
        .output()
        .expect("tosc runs")
}

fn json_of(out: &Output) -> Value {
    assert!(
        out.status.success(),
        "tosc failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).expect("--json prints one JSON object")
}

/// Rows, archetypes and timelines per entity of a recording.
#[derive(Debug, Default)]
struct Entity {
    rows: usize,
    archetypes: BTreeSet<String>,
    timelines: BTreeSet<String>,
    instances: BTreeMap<String, usize>,
}

fn read_rrd(path: &Path) -> BTreeMap<String, Entity> {
    let file = std::fs::File::open(path).expect("the recording exists");
    let mut data: BTreeMap<String, Entity> = BTreeMap::new();
    for msg in DecoderApp::decode_lazy(std::io::BufReader::new(file)) {
        if let LogMsg::ArrowMsg(store, arrow) = msg.expect("every message decodes") {
            if store.kind() == rerun::StoreKind::Blueprint {
                continue;
            }
            let chunk = Chunk::from_arrow_msg(&arrow).expect("a valid chunk");
            let path = chunk.entity_path().to_string();
            let e = data
                .entry(path.trim_start_matches('/').to_owned())
                .or_default();
            e.rows += chunk.num_rows();
            e.timelines
                .extend(chunk.timelines().keys().map(ToString::to_string));
            for column in chunk.components().0.values() {
                if let Some(a) = column.descriptor.archetype {
                    e.archetypes.insert(a.short_name().to_owned());
                }
                *e.instances
                    .entry(column.descriptor.component.to_string())
                    .or_default() += column.list_array.values().len();
            }
        }
    }
    data
}

fn entity<'a>(rrd: &'a BTreeMap<String, Entity>, path: &str) -> &'a Entity {
    rrd.get(path)
        .unwrap_or_else(|| panic!("no {path} in {:?}", rrd.keys().collect::<Vec<_>>()))
}

/// The recording of `grasp_writes_outputs_json_and_a_recording`: shape, task region, hands,
/// the flow and the refinement on `ode_step`, metrics.
fn check_recording(rrd: &Path) {
    let r = read_rrd(rrd);
    assert!(entity(&r, paths::INPUT).archetypes.contains("Points3D"));
    assert!(
        entity(&r, paths::INPUT_TASK)
            .archetypes
            .contains("Points3D")
    );
    // 4 ODE states, then 2 refinement iterations, on one timeline.
    let palms = entity(&r, paths::GRASP_PALMS);
    assert_eq!(
        palms.rows, 6,
        "one row per ODE state and refinement iteration"
    );
    assert!(palms.timelines.contains("ode_step"));
    let hand0 = entity(&r, &paths::grasp_hand(0));
    assert!(hand0.archetypes.contains("Mesh3D"));
    // Its mesh at every ODE state, then at every fifth refinement iteration and the last.
    assert_eq!(
        hand0.rows, 5,
        "the first hand at every ODE step and the last"
    );
    assert_eq!(
        entity(&r, &paths::grasp_hand(3)).rows,
        1,
        "the others at the end"
    );
    assert_eq!(entity(&r, &paths::grasp_hand_points(2)).rows, 6);
    let depth = entity(&r, &paths::grasp_metric(1, "penetration_depth_cm"));
    assert!(depth.archetypes.contains("Scalars"));
    assert_eq!(depth.rows, 1);
    assert_eq!(
        entity(&r, &paths::metric("grasp/contact_ratio_percent")).rows,
        1
    );
    assert!(entity(&r, paths::STAGE).rows >= 1);
}

#[test]
fn grasp_writes_outputs_json_and_a_recording() {
    let dir = tempfile::tempdir().unwrap();
    let out_dir = dir.path().join("out");
    let rrd = dir.path().join("grasp.rrd");
    let (model, shape) = (fixture(""), mug_partial());
    let out = tosc(&[
        "grasp",
        shape.to_str().unwrap(),
        "--task",
        "pour water from the mug",
        "--model",
        model.to_str().unwrap(),
        "-k",
        "4",
        "--steps",
        "3",
        "--refine",
        "2",
        "-o",
        out_dir.to_str().unwrap(),
        "--rrd",
        rrd.to_str().unwrap(),
        "--json",
    ]);
    let j = json_of(&out);
    // No mask, no labels: the whole shape, with a warning.
    assert_eq!(j["task_region"]["source"], "whole shape");
    assert_eq!(j["task_region"]["points"], 2048);
    assert!(String::from_utf8_lossy(&out.stderr).contains("whole shape"));
    assert_eq!(j["object_kind"], "cloud");
    assert_eq!(j["params"]["solver"], "euler");
    assert_eq!(j["model"]["cond_dim"], 32);
    assert_eq!(j["summary"]["grasps"], 4);
    assert_eq!(j["refine_params"]["iterations"], 2);
    assert_eq!(j["refinement"]["iterations"], 2);
    assert_eq!(j["refinement"]["against"], "cloud");
    let grasps = j["grasps"].as_array().unwrap();
    assert_eq!(grasps.len(), 4);
    for g in grasps {
        assert_eq!(g["vector"].as_array().unwrap().len(), 31);
        assert!(g["metrics"]["penetration_depth_cm"].as_f64().unwrap() >= 0.0);
    }
    assert!(j["diversity"]["translation_std_cm"].as_f64().unwrap() > 0.0);

    // -o: hand meshes, vectors, the flow.
    for k in 0..4 {
        let p = out_dir.join(format!("grasp_{k:02}.ply"));
        let Geometry::Mesh(m) = read_geometry(&p).unwrap() else {
            panic!("{} is not a mesh", p.display());
        };
        assert!(m.faces.len() > 1000);
    }
    let g = read_arrays(&out_dir.join("grasps.npy")).unwrap().remove(0);
    assert_eq!(g.shape, [4, 31]);
    let first: Vec<f64> = grasps[0]["vector"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_f64().unwrap())
        .collect();
    for (a, b) in g.values[..31].iter().zip(&first) {
        approx::assert_relative_eq!(a, b, epsilon = 1e-6);
    }
    let flow = read_arrays(&out_dir.join("flow.npy")).unwrap().remove(0);
    assert_eq!(flow.shape, [4, 4, 31]);
    assert!(out_dir.join("report.json").is_file());
    // grasps.json is what `tosc grasp-metrics` reads, and it measures the same.
    let gm = json_of(&tosc(&[
        "grasp-metrics",
        "--object",
        shape.to_str().unwrap(),
        "--grasps",
        out_dir.join("grasps.json").to_str().unwrap(),
        "--no-physics",
        "--json",
    ]));
    approx::assert_relative_eq!(
        gm["summary"]["mean_penetration_depth_cm"].as_f64().unwrap(),
        j["summary"]["mean_penetration_depth_cm"].as_f64().unwrap(),
        epsilon = 1e-4
    );

    check_recording(&rrd);
}

#[test]
fn grasps_are_deterministic_per_seed() {
    let (model, shape) = (fixture(""), mug_partial());
    let run = |seed: &str, solver: &str| {
        let j = json_of(&tosc(&[
            "grasp",
            shape.to_str().unwrap(),
            "--task",
            "hold the mug",
            "--model",
            model.to_str().unwrap(),
            "-k",
            "3",
            "--seed",
            seed,
            "--solver",
            solver,
            "--json",
            "-q",
        ]));
        j["grasps"].clone()
    };
    let a = run("5", "euler");
    assert_eq!(a, run("5", "euler"));
    assert_ne!(a, run("6", "euler"));
    assert_ne!(a, run("5", "rk4"));
}

/// `--up` turns the shape into the model's frame and the grasps back: the grasps of a shape
/// turned by a quarter turn (y → z) with `--up z` are those of the upright shape turned.
#[test]
fn up_axis_turns_the_grasps_with_the_shape() {
    let dir = tempfile::tempdir().unwrap();
    let model = fixture("");
    let upright = tosc::cloud::io::read_cloud(&mug_partial()).unwrap();
    let mut turned = upright.clone();
    for p in &mut turned.positions {
        *p = [p[0], -p[2], p[1]];
    }
    turned.attributes.remove("normal");
    let path = dir.path().join("turned.ply");
    tosc::cloud::io::write_cloud(&path, &turned).unwrap();
    let run_with = |shape: &Path, up: &[&str]| {
        let mut args = vec![
            "grasp",
            shape.to_str().unwrap(),
            "--task",
            "hold the mug",
            "--model",
            model.to_str().unwrap(),
            "-k",
            "3",
            // The sampler's frame alone: the refinement's grid is axis-aligned, so refined
            // grasps of a turned shape differ by its interpolation.
            "--refine",
            "0",
            "--json",
            "-q",
        ];
        args.extend_from_slice(up);
        json_of(&tosc(&args))
    };
    let run = |shape: &Path, up: &str| run_with(shape, &["--up", up]);
    let a = run(&mug_partial(), "y");
    let b = run(&path, "z");
    assert_eq!(b["up_source"], "given");
    // Gravity from a scan's camera file stands in for --up, and gives the same grasps.
    let camera = dir.path().join("scan.json");
    std::fs::write(&camera, r#"{"camera": {}, "up": [0, 0, 2]}"#).unwrap();
    let c = run_with(&path, &["--sensor", camera.to_str().unwrap()]);
    assert_eq!(c["up_source"], "gravity");
    assert_eq!(c["grasps"], b["grasps"]);
    // Without either the shape's resting faces give it, and the report says so.
    let d = run_with(&path, &[]);
    assert_eq!(d["up_source"], "shape");
    let bad_camera = dir.path().join("bad.json");
    std::fs::write(&bad_camera, r#"{"up": [0, 0, 0]}"#).unwrap();
    let bad = tosc(&[
        "grasp",
        path.to_str().unwrap(),
        "--task",
        "t",
        "--sensor",
        bad_camera.to_str().unwrap(),
    ]);
    assert!(!bad.status.success());
    let err = String::from_utf8_lossy(&bad.stderr);
    assert!(err.contains("bad.json") && err.contains("zero"), "{err}");
    let up: Vec<f64> = b["up"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_f64().unwrap())
        .collect();
    assert!(
        up.iter()
            .zip([0.0, 0.0, 1.0])
            .all(|(u, e)| (u - e).abs() < 1e-6),
        "{up:?}"
    );
    for (ga, gb) in a["grasps"]
        .as_array()
        .unwrap()
        .iter()
        .zip(b["grasps"].as_array().unwrap())
    {
        let t = |g: &Value| -> Vec<f64> {
            g["vector"].as_array().unwrap()[..3]
                .iter()
                .map(|v| v.as_f64().unwrap())
                .collect()
        };
        let (ta, tb) = (t(ga), t(gb));
        // (x, y, z) → (x, −z, y) on the palm too.
        for (u, v) in [ta[0], -ta[2], ta[1]].iter().zip(&tb) {
            assert!((u - v).abs() < 1e-3, "{ta:?} turned vs {tb:?}");
        }
        // The joints do not turn.
        assert_eq!(
            ga["vector"].as_array().unwrap()[9..],
            gb["vector"].as_array().unwrap()[9..]
        );
    }
    let bad = tosc(&["grasp", "x.ply", "--task", "t", "--up", "sideways"]);
    assert!(!bad.status.success());
    let err = String::from_utf8_lossy(&bad.stderr);
    assert!(err.contains("up axis"), "{err}");
}

#[test]
fn a_labelled_shape_gets_its_task_region_from_the_lexicon() {
    let dir = tempfile::tempdir().unwrap();
    let mesh = generate(Category::Mug, 2).mesh;
    let cloud = sample_mesh(&mesh, 2048, 1).unwrap();
    let shape = dir.path().join("mug.ply");
    write_cloud(&shape, &cloud).unwrap();
    let object = dir.path().join("mug_mesh.ply");
    write_mesh(&object, &mesh).unwrap();
    let model = fixture("");
    let j = json_of(&tosc(&[
        "grasp",
        shape.to_str().unwrap(),
        "--task",
        "hold the mug by the handle",
        "--model",
        model.to_str().unwrap(),
        "--object",
        object.to_str().unwrap(),
        "-k",
        "2",
        "--json",
    ]));
    assert_eq!(j["task_region"]["source"], "lexicon (mug)");
    assert_eq!(j["task_region"]["parts"], serde_json::json!(["handle"]));
    let n = j["task_region"]["points"].as_u64().unwrap();
    assert!(n > 20 && n < 1024, "{n} handle points");
    assert_eq!(j["object_kind"], "mesh");

    // The same region through --mask: a cloud with a `task` mask, another point count
    // (transferred by nearest point).
    let mut masked = sample_mesh(&mesh, 3000, 9).unwrap();
    let (values, names) = masked.labels("part").unwrap();
    let handle = names.iter().position(|p| p == "handle").unwrap() as u32;
    let task: Vec<bool> = values.iter().map(|&v| v == handle).collect();
    masked
        .attributes
        .insert("task".into(), tosc::cloud::Attribute::Mask(task));
    let mask_file = dir.path().join("task.ply");
    write_cloud(&mask_file, &masked).unwrap();
    let m = json_of(&tosc(&[
        "grasp",
        shape.to_str().unwrap(),
        "--task",
        "hold the mug by the handle",
        "--model",
        model.to_str().unwrap(),
        "--mask",
        mask_file.to_str().unwrap(),
        "-k",
        "1",
        "--json",
    ]));
    let transferred = m["task_region"]["points"].as_u64().unwrap();
    assert!(
        transferred.abs_diff(n) < n / 5,
        "{transferred} vs {n} handle points"
    );
}

#[test]
fn contract_and_text_encoder_errors_reach_the_command_line() {
    let shape = mug_partial();
    let bad = fixture("bad_hand");
    let out = tosc(&[
        "grasp",
        shape.to_str().unwrap(),
        "--task",
        "pour",
        "--model",
        bad.to_str().unwrap(),
    ]);
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("bad_hand/flowgrasp_velocity.onnx") && err.contains("tosc.hand"),
        "{err}"
    );
    let (model, te, tok) = (
        fixture(""),
        fixture("text_encoder.onnx"),
        fixture("tokenizer.json"),
    );
    let out = tosc(&[
        "grasp",
        shape.to_str().unwrap(),
        "--task",
        "pour",
        "--model",
        model.to_str().unwrap(),
        "--text-encoder",
        te.to_str().unwrap(),
        "--tokenizer",
        tok.to_str().unwrap(),
    ]);
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("builtin-hash-v1") && err.contains("fixture-words-v1"),
        "{err}"
    );
    // With the model trained on that encoder it runs.
    let user = fixture("text_user");
    let j = json_of(&tosc(&[
        "grasp",
        shape.to_str().unwrap(),
        "--task",
        "pour water from the mug",
        "--model",
        user.to_str().unwrap(),
        "--text-encoder",
        te.to_str().unwrap(),
        "--tokenizer",
        tok.to_str().unwrap(),
        "-k",
        "1",
        "--json",
    ]));
    assert_eq!(j["text_encoder"], "fixture-words-v1");
}

#[test]
fn a_mesh_shape_is_sampled_and_is_the_object_with_physics() {
    let mesh = root().join("assets/objects/pybullet_mug.obj");
    let model = fixture("");
    let j = json_of(&tosc(&[
        "grasp",
        mesh.to_str().unwrap(),
        "--task",
        "pour water",
        "--model",
        model.to_str().unwrap(),
        "-k",
        "2",
        "--physics",
        "--json",
    ]));
    assert_eq!(j["object_kind"], "mesh");
    assert_eq!(j["task_region"]["points"], 2048);
    assert!(j["physics"].is_object());
    for g in j["grasps"].as_array().unwrap() {
        // Far from the mug with random weights: the object falls freely.
        assert!(g["metrics"]["displacement_cm"].as_f64().unwrap() > 1.0);
        assert!(g["metrics"]["six_direction"].is_object());
    }
}

#[test]
fn the_default_model_runs_when_it_ships() {
    // `assets/models/flowgrasp_{encoder,velocity}.onnx` ship: `tosc grasp` without
    // --model must find and run them.
    tosc::flowgrasp::FlowGrasp::default_path().expect("the shipped FlowGrasp model");
    let shape = mug_partial();
    let j = json_of(&tosc(&[
        "grasp",
        shape.to_str().unwrap(),
        "--task",
        "pour water from the mug",
        "-k",
        "2",
        "--json",
    ]));
    assert_eq!(j["grasps"].as_array().unwrap().len(), 2);
    assert_eq!(j["model"]["hand"], "shadow");
}

#[test]
fn run_goes_on_to_grasps_on_the_restored_shape() {
    let dir = tempfile::tempdir().unwrap();
    let out_dir = dir.path().join("run");
    let rrd = dir.path().join("run.rrd");
    let (model, cloud) = (fixture(""), mug_partial());
    let out = tosc(&[
        "run",
        cloud.to_str().unwrap(),
        "--category",
        "mug",
        "--task",
        "pour water from the mug",
        "--scales",
        "0.5,0.9",
        "--grasps",
        "3",
        "--grasp-model",
        model.to_str().unwrap(),
        "-o",
        out_dir.to_str().unwrap(),
        "--rrd",
        rrd.to_str().unwrap(),
        "--json",
    ]);
    let j = json_of(&out);
    let g = &j["grasps"];
    assert_eq!(g["against"], "restored");
    // The up axis is the fitted prior's (a unit vector), not a default.
    assert_eq!(g["up_source"], "prior");
    let up: Vec<f64> = g["up"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_f64().unwrap())
        .collect();
    assert!(
        (up.iter().map(|v| v * v).sum::<f64>() - 1.0).abs() < 1e-4,
        "{up:?}"
    );
    assert_eq!(g["summary"]["grasps"], 3);
    assert_eq!(g["grasps"].as_array().unwrap().len(), 3);
    for (k, gr) in g["grasps"].as_array().unwrap().iter().enumerate() {
        assert_eq!(gr["origin"], "flowgrasp");
        assert_eq!(gr["vector"].as_array().unwrap().len(), 31);
        // Each hand is written as a mesh in the object frame.
        let Geometry::Mesh(m) = read_geometry(&out_dir.join(format!("grasp_{k:02}.ply"))).unwrap()
        else {
            panic!("grasp_{k:02}.ply is not a mesh");
        };
        assert!(m.faces.len() > 1000);
    }
    let back: Value =
        serde_json::from_slice(&std::fs::read(out_dir.join("grasps.json")).unwrap()).unwrap();
    assert_eq!(back["grasps"].as_array().unwrap().len(), 3);
    // The restored shape carries the task mask the grasps were conditioned on.
    let restored = tosc::cloud::io::read_cloud(&out_dir.join("restored.ply")).unwrap();
    assert!(restored.mask("task").is_some_and(|m| m.iter().any(|&t| t)));
    // The pipeline's stages and the grasps share the recording.
    let rec = read_rrd(&rrd);
    assert!(
        rec.contains_key(&paths::grasp_hand(0)),
        "{:?}",
        rec.keys().collect::<Vec<_>>()
    );
    assert!(rec.keys().any(|k| k.starts_with("candidates/")));
}
