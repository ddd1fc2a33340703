//! The `tosc` commands, run as a user runs them, on the real meshes in `assets/objects`
//! (`assets/objects`, copies of `../shared/data/objects`).
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use serde_json::Value;

fn tosc(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_tosc"))
        .args(args)
        .env("RUST_LOG", "warn")
        .output()
        .expect("the tosc binary runs")
}

/// Runs a command that must succeed with `--json` and returns its one JSON object.
fn json(args: &[&str]) -> Value {
    let mut all = args.to_vec();
    all.push("--json");
    let out = tosc(&all);
    assert!(
        out.status.success(),
        "tosc {args:?} failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let stdout = String::from_utf8(out.stdout).unwrap();
    assert_eq!(
        stdout.trim().lines().count(),
        1,
        "one JSON line on stdout: {stdout}"
    );
    serde_json::from_str(&stdout).unwrap()
}

fn asset(name: &str) -> String {
    format!("{}/assets/objects/{name}", env!("CARGO_MANIFEST_DIR"))
}

fn tmp() -> tempfile::TempDir {
    tempfile::tempdir().unwrap()
}

fn p(dir: &Path, name: &str) -> String {
    dir.join(name).to_string_lossy().into_owned()
}

const MESHES: [&str; 6] = [
    "pybullet_mug.obj",
    "robosuite_bottle.stl",
    "robosuite_can.stl",
    "metaworld_cup.stl",
    "metaworld_hammerhead.stl",
    "metaworld_hammerhandle.stl",
];

#[test]
fn info_reports_real_meshes_in_metres() {
    for m in MESHES {
        let v = json(&["info", &asset(m)]);
        assert_eq!(v["kind"], "mesh", "{m}");
        assert!(v["faces"].as_u64().unwrap() > 100, "{m}");
        let extent: Vec<f64> = v["extent"]
            .as_array()
            .unwrap()
            .iter()
            .map(|x| x.as_f64().unwrap())
            .collect();
        let largest = extent.iter().copied().fold(0.0, f64::max);
        assert!((0.05..0.35).contains(&largest), "{m}: {largest} m");
    }
}

#[test]
fn sample_convert_and_info_agree() {
    let d = tmp();
    for method in ["uniform", "fps"] {
        let out = p(d.path(), &format!("cup_{method}.ply"));
        let v = json(&[
            "sample",
            &asset("metaworld_cup.stl"),
            "-n",
            "1000",
            "--method",
            method,
            "--seed",
            "2",
            "-o",
            &out,
        ]);
        assert_eq!(v["points"], 1000);
        let npz = p(d.path(), &format!("cup_{method}.npz"));
        json(&["convert", &out, &npz]);
        let info = json(&["info", &npz]);
        assert_eq!(info["points"], 1000);
        assert_eq!(info["kind"], "cloud");
    }
    // Same seed, same points: the outputs are byte-identical.
    let a = p(d.path(), "a.ply");
    let b = p(d.path(), "b.ply");
    json(&[
        "sample",
        &asset("robosuite_can.stl"),
        "-n",
        "500",
        "--seed",
        "9",
        "-o",
        &a,
    ]);
    json(&[
        "sample",
        &asset("robosuite_can.stl"),
        "-n",
        "500",
        "--seed",
        "9",
        "-o",
        &b,
    ]);
    assert_eq!(std::fs::read(&a).unwrap(), std::fs::read(&b).unwrap());
    // --scale: a cloud in millimetres comes back in metres.
    let mm = p(d.path(), "mm.ply");
    json(&["convert", &a, &mm, "--scale", "1000"]);
    let back = json(&["info", &mm, "--scale", "0.001"]);
    let e0 = json(&["info", &a])["extent"][0].as_f64().unwrap();
    assert!((back["extent"][0].as_f64().unwrap() - e0).abs() < 1e-6);
}

#[test]
fn hpr_and_viewpoint_see_part_of_the_cloud() {
    let d = tmp();
    let cloud = p(d.path(), "bottle.ply");
    json(&[
        "sample",
        &asset("robosuite_bottle.stl"),
        "-n",
        "4000",
        "--seed",
        "1",
        "-o",
        &cloud,
    ]);
    let vis = p(d.path(), "visible.ply");
    let v = json(&["hpr", &cloud, "--camera", "0,-0.5,0", "-o", &vis]);
    let count = v["count"].as_u64().unwrap();
    assert_eq!(count as usize, v["visible"].as_array().unwrap().len());
    assert!(
        (800..2800).contains(&count),
        "a convex-ish body shows about half: {count}"
    );
    assert_eq!(json(&["info", &vis])["points"].as_u64(), Some(count));
    // The flipping radius can be given directly (Open3D style) instead of γ.
    let by_radius = json(&["hpr", &cloud, "--camera", "0,-0.5,0", "--radius", "100"]);
    assert!(by_radius["count"].as_u64().unwrap() > 0);

    let vp = json(&["viewpoint", &cloud, "--directions", "32", "--scores"]);
    assert_eq!(vp["scores"].as_array().unwrap().len(), 32);
    let best = vp["visible"].as_u64().unwrap();
    let max = vp["scores"]
        .as_array()
        .unwrap()
        .iter()
        .map(|s| s[1].as_u64().unwrap())
        .max()
        .unwrap();
    assert_eq!(best, max);
}

#[test]
fn depth_writes_png_and_camera() {
    let d = tmp();
    let png = p(d.path(), "depth.png");
    let v = json(&[
        "depth",
        &asset("robosuite_bottle.stl"),
        "--camera",
        "0.3,0.2,0.3",
        "-o",
        &png,
    ]);
    assert!(v["valid_pixels"].as_u64().unwrap() > 500);
    let (image, camera) = tosc::geom::depth::read_depth(Path::new(&png)).unwrap();
    assert_eq!((image.width, image.height), (400, 300));
    assert!(camera.is_some());
    // 0.3,0.2,0.3 is about 0.47 m from the bottle: depths lie around there.
    let valid: Vec<f32> = image.depth.iter().copied().filter(|&z| z > 0.0).collect();
    assert!(valid.iter().all(|&z| (0.3..0.6).contains(&z)));
    let small = p(d.path(), "small.png");
    let s = json(&[
        "depth",
        &asset("metaworld_cup.stl"),
        "--camera",
        "0,0.3,0.1",
        "--width",
        "64",
        "--height",
        "48",
        "--focal",
        "40",
        "-o",
        &small,
    ]);
    assert_eq!(s["width"], 64);
}

#[test]
fn align_recovers_a_known_similarity() {
    use tosc::cloud::io::{read_mesh, write_cloud};
    use tosc::geom::sampling::sample_mesh;
    let d = tmp();
    let mesh = read_mesh(Path::new(&asset("pybullet_mug.obj"))).unwrap();
    let target = sample_mesh(&mesh, 3000, 1).unwrap();
    let mut source = sample_mesh(&mesh, 3000, 2).unwrap();
    // source = (R_z(40°) · target) · 1.25 + t, so aligning it back needs scale 0.8.
    let (s, c) = (40f32.to_radians().sin(), 40f32.to_radians().cos());
    for q in &mut source.positions {
        let [x, y, z] = *q;
        *q = [
            1.25 * (c * x - s * y) + 0.1,
            1.25 * (s * x + c * y) - 0.05,
            1.25 * z + 0.02,
        ];
    }
    source.normals = None;
    let (sp, tp) = (p(d.path(), "source.ply"), p(d.path(), "target.ply"));
    write_cloud(Path::new(&sp), &source).unwrap();
    write_cloud(Path::new(&tp), &target).unwrap();
    let v = json(&["align", &sp, &tp, "-o", &p(d.path(), "aligned.ply")]);
    let scale = v["scale"].as_f64().unwrap();
    assert!((scale - 0.8).abs() < 0.004, "scale {scale}");
    assert!(v["rmse"].as_f64().unwrap() < 0.003);
    assert!(!v["residuals"].as_array().unwrap().is_empty());
    let rigid = json(&["align", &sp, &tp, "--no-scale"]);
    assert_eq!(rigid["scale"].as_f64(), Some(1.0));
    // Task masks as text files (one 0/1 per point): the upper half of each cloud.
    let mask = |cloud: &tosc::cloud::PointCloud, name: &str| {
        let path = d.path().join(name);
        let zs: Vec<f32> = cloud.positions.iter().map(|q| q[2]).collect();
        let mid = f32::midpoint(
            zs.iter().copied().fold(f32::MAX, f32::min),
            zs.iter().copied().fold(f32::MIN, f32::max),
        );
        let lines: Vec<&str> = zs
            .iter()
            .map(|&z| if z > mid { "1" } else { "0" })
            .collect();
        std::fs::write(&path, lines.join("\n")).unwrap();
        path.to_string_lossy().into_owned()
    };
    let (sm, tm) = (mask(&source, "s.txt"), mask(&target, "t.txt"));
    let task = json(&[
        "align",
        &sp,
        &tp,
        "--source-mask",
        &sm,
        "--target-mask",
        &tm,
        "--w-task",
        "2",
    ]);
    assert!(task["task_rmse"].as_f64().unwrap() < 0.003);
    let half = tosc(&["align", &sp, &tp, "--source-mask", &sm]);
    assert!(!half.status.success(), "one mask alone is refused");
}

#[test]
fn metrics_of_identical_and_shifted_clouds() {
    let d = tmp();
    let a = p(d.path(), "a.ply");
    json(&[
        "sample",
        &asset("robosuite_can.stl"),
        "-n",
        "2048",
        "--seed",
        "1",
        "-o",
        &a,
    ]);
    let same = json(&["metrics", &a, &a]);
    for frame in ["metres", "unit_sphere"] {
        assert_eq!(same[frame]["cd_l1"].as_f64(), Some(0.0));
        assert_eq!(same[frame]["fscore"].as_f64(), Some(1.0));
        assert!(
            same[frame]["frame"].as_str().is_some(),
            "every frame says what it is"
        );
    }
    let other = json(&[
        "metrics",
        &a,
        &asset("robosuite_can.stl"),
        "--threshold",
        "0.005",
    ]);
    let m = &other["metres"];
    let cd = m["cd_l1"].as_f64().unwrap();
    assert!(
        cd > 0.0 && cd < 0.005,
        "a sample of the same surface is close to it: {cd}"
    );
    assert_eq!(m["normalization"]["mode"], "none");
    assert_eq!(m["fscore_threshold"].as_f64(), Some(0.005));
    // The unit sphere scales CD-ℓ2 by 1/radius²: a can a few cm across.
    let u = &other["unit_sphere"];
    assert_eq!(u["normalization"]["mode"], "unit_sphere");
    let ratio = u["cd_l2"].as_f64().unwrap() / m["cd_l2"].as_f64().unwrap();
    let r = u["normalization"]["scale"].as_f64().unwrap();
    assert!((ratio * r * r - 1.0).abs() < 1e-3, "{ratio} {r}");
}

#[test]
fn synth_and_scan_make_labelled_partial_clouds() {
    let d = tmp();
    let dir = p(d.path(), "mug");
    let v = json(&[
        "synth",
        "--category",
        "mug",
        "--seed",
        "3",
        "--task",
        "pour water from the mug",
        "-o",
        &dir,
    ]);
    assert_eq!(v["parts"], serde_json::json!(["body", "handle"]));
    assert_eq!(v["task"]["parts"], serde_json::json!(["handle"]));
    let cloud = tosc::cloud::io::read_cloud(&PathBuf::from(&dir).join("complete.ply")).unwrap();
    let (labels, names) = cloud.labels("part").unwrap();
    let task = cloud.mask("task").unwrap();
    let handle = names.iter().position(|n| n == "handle").unwrap() as u32;
    assert!(labels.iter().zip(task).all(|(&l, &t)| t == (l == handle)));

    let scans = p(d.path(), "scans");
    let mesh = PathBuf::from(&dir).join("mesh.ply");
    let views = json(&[
        "scan",
        mesh.to_str().unwrap(),
        "--views",
        "3",
        "--seed",
        "5",
        "-o",
        &scans,
    ]);
    assert_eq!(views.as_array().unwrap().len(), 3);
    let partial = tosc::cloud::io::read_cloud(
        &PathBuf::from(&scans).join("view_001/partial_point_cloud.ply"),
    )
    .unwrap();
    assert_eq!(partial.len(), 2048);
    assert!(
        partial.labels("part").is_some(),
        "part labels travel from the mesh to the scan"
    );
    for f in ["complete.npy", "scan.json", "depth.png", "depth.json"] {
        assert!(
            PathBuf::from(&scans).join("view_000").join(f).exists(),
            "{f}"
        );
    }
    let list = json(&["synth", "--list"]);
    assert!(list.as_array().unwrap().len() >= 10);
}

#[test]
fn demo_runs_the_main_job() {
    let d = tmp();
    let out = p(d.path(), "demo");
    let v = json(&["demo", "--mesh", &asset("pybullet_mug.obj"), "-o", &out]);
    assert_eq!(v["partial_points"], 2048);
    assert!(v["viewpoint_visible"].as_u64().unwrap() > 200);
    // The search looks at the side the scanner saw, not at the back of the open shell.
    assert!(v["viewpoint_angle_to_scan_deg"].as_f64().unwrap() < 90.0);
    assert!(v["depth_valid_pixels"].as_u64().unwrap() > 1000);
    // The perturbed copy is aligned back onto the single view (measured: 1.6 % and 0.17°;
    // 2.6 % and 5.5° before the view starts and the point-to-surface refinement).
    assert!(v["scale_error_percent"].as_f64().unwrap() < 2.5, "{v}");
    assert!(v["rotation_error_deg"].as_f64().unwrap() < 1.0, "{v}");
    for f in v["outputs"].as_array().unwrap() {
        assert!(Path::new(f.as_str().unwrap()).exists(), "{f}");
    }
}

#[test]
fn bad_input_gives_errors_that_name_the_file() {
    let d = tmp();
    let missing = p(d.path(), "missing.ply");
    let garbage = p(d.path(), "garbage.stl");
    std::fs::write(&garbage, b"solid x\n facet nonsense\n").unwrap();
    let unknown = p(d.path(), "cloud.abc");
    std::fs::write(&unknown, b"1 2 3\n").unwrap();
    for (args, needle) in [
        (vec!["info", missing.as_str()], "missing.ply"),
        (vec!["info", garbage.as_str()], "garbage.stl"),
        (vec!["info", unknown.as_str()], "cloud.abc"),
        (
            vec!["hpr", garbage.as_str(), "--camera", "0,0,1"],
            "garbage.stl",
        ),
        (vec!["hpr", missing.as_str(), "--camera", "0,0"], "X,Y,Z"),
        (
            vec!["synth", "--category", "teapot", "-o", missing.as_str()],
            "teapot",
        ),
    ] {
        let out = tosc(&args);
        assert!(!out.status.success(), "{args:?} must fail");
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(err.contains(needle), "{args:?}: {err}");
        assert!(!err.contains("panicked"), "{args:?}: {err}");
    }
}

/// `tosc eval -o` makes the table's folder and writes the table and its JSON beside it.
#[test]
fn eval_writes_its_table_into_a_new_folder() {
    let dir = tempfile::tempdir().unwrap();
    let table = dir.path().join("new/deeper/table.md");
    let out = tosc(&["eval", "--count", "1", "-q", "-o", table.to_str().unwrap()]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let md = std::fs::read_to_string(&table).unwrap();
    assert!(md.contains("| full method |"), "{md}");
    let j: Value =
        serde_json::from_slice(&std::fs::read(table.with_extension("json")).unwrap()).unwrap();
    assert!(j.is_object());
}
