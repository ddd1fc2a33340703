//! `tosc batch` and `tosc compare` end to end: a folder with a bad scan and a scan without a
//! category (recorded, the batch goes on), `--resume` by key, the time limit, shards merged
//! into what one process writes, the rules file, compare's ranking, and the HTML report in
//! headless Chromium (sorting and filtering through the URL's hash, and a screenshot).
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use std::sync::OnceLock;

use serde_json::Value;

const MUG_PARTIAL: &str = concat!(
    env!("CARGO_MANIFEST_DIR"),
    "/assets/samples/pybullet_mug_partial.ply"
);
const MUG_COMPLETE: &str = concat!(
    env!("CARGO_MANIFEST_DIR"),
    "/assets/samples/pybullet_mug_complete.npy"
);
const MUG_SCAN: &str = concat!(
    env!("CARGO_MANIFEST_DIR"),
    "/assets/samples/pybullet_mug_scan.json"
);

fn tosc(args: &[&str]) -> Output {
    let out = Command::new(env!("CARGO_BIN_EXE_tosc"))
        .args(args)
        .env("RUST_LOG", "warn")
        .env("NO_COLOR", "1")
        .output()
        .expect("the tosc binary runs");
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!err.contains("panicked"), "tosc {args:?} panicked:\n{err}");
    out
}

fn ok_json(args: &[&str]) -> Value {
    let out = tosc(args);
    assert!(
        out.status.success(),
        "tosc {args:?} failed:\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).unwrap()
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

fn report(run: &Path, id: &str) -> Value {
    let text = std::fs::read_to_string(run.join("cases").join(id).join("report.json")).unwrap();
    serde_json::from_str(&text).unwrap()
}

/// What two runs of the same case must agree on: not the times, not where its files are.
fn timeless(mut r: Value) -> Value {
    r["seconds"] = Value::Null;
    for st in r["stages"].as_array_mut().unwrap() {
        st["seconds"] = Value::Null;
    }
    for f in ["input", "object", "truth"] {
        r["spec"][f] = Value::Null;
    }
    r
}

/// Three procedural benchmark cases run by one process, shared by the tests below.
fn single_run() -> &'static Path {
    static RUN: OnceLock<(tempfile::TempDir, PathBuf)> = OnceLock::new();
    &RUN.get_or_init(|| {
        let dir = tempfile::tempdir().unwrap();
        let run = dir.path().join("single");
        let j = ok_json(&[
            "batch",
            "--benchmark",
            "procedural:3",
            "-o",
            s(&run),
            "--json",
        ]);
        assert_eq!(j["summary"]["cases"], 3, "{j}");
        (dir, run)
    })
    .1
}

#[test]
fn a_folder_with_bad_scans_records_each_failure_goes_on_and_resumes_by_key() {
    let dir = tempfile::tempdir().unwrap();
    let scans = dir.path().join("scans");
    std::fs::create_dir(&scans).unwrap();
    std::fs::copy(MUG_PARTIAL, scans.join("mug.ply")).unwrap();
    std::fs::copy(MUG_COMPLETE, scans.join("mug_truth.npy")).unwrap();
    std::fs::copy(MUG_SCAN, scans.join("mug_camera.json")).unwrap();
    let sidecar = |task: &str| {
        format!(
            r#"{{"category": "mug", "task": "{task}", "sensor": "mug_camera.json", "up": "z", "truth": "mug_truth.npy"}}"#
        )
    };
    std::fs::write(scans.join("mug.json"), sidecar("pour water from the mug")).unwrap();
    // Cut mid-file: a PLY whose body is short of its header's count.
    let bytes = std::fs::read(MUG_PARTIAL).unwrap();
    std::fs::write(scans.join("broken.ply"), &bytes[..bytes.len() * 3 / 5]).unwrap();
    // A good cloud with no sidecar, and no --category.
    std::fs::copy(MUG_PARTIAL, scans.join("nocat.ply")).unwrap();
    let run = dir.path().join("run");
    let args = [
        "batch",
        s(&scans),
        "-o",
        s(&run),
        "--json",
        "--no-thumbnails",
    ];
    let j = ok_json(&args);
    let sum = &j["summary"];
    assert_eq!(sum["cases"], 3, "{j}");
    assert_eq!(sum["ok"], 1, "{j}");
    assert_eq!(sum["failed"], 2, "{j}");
    let broken = report(&run, "broken");
    assert_eq!(broken["status"], "failed");
    let msg = broken["error"]["message"].as_str().unwrap();
    assert!(msg.contains("broken.ply"), "{msg}");
    assert_eq!(broken["flags"][0]["rule"], "stage_failed");
    let nocat = report(&run, "nocat");
    let msg = nocat["error"]["message"].as_str().unwrap();
    assert!(
        msg.contains("nocat.ply") && msg.contains("no category"),
        "{msg}"
    );
    let mug = report(&run, "mug");
    assert_eq!(mug["status"], "ok", "{mug}");
    // The truth is the sample's complete cloud: the restored shape is nearer than the scan.
    let t = &mug["figures"]["truth"];
    assert!(
        t["restored_cd_l2"].as_f64().unwrap() < t["input_cd_l2"].as_f64().unwrap(),
        "{t}"
    );
    // PyBullet's frame is z-up; with the sensor the prior stands upright in it.
    assert!(
        mug["figures"]["prior_up_angle_deg"].as_f64().unwrap() < 45.0,
        "{mug}"
    );
    assert!(run.join("cases/mug/session.json").is_file());
    assert!(run.join("index.html").is_file());
    // The session replays bit for bit.
    let out = tosc(&["replay", s(&run.join("cases/mug/session.json"))]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );

    // Resumed: nothing runs, nothing is rewritten.
    let before = std::fs::read(run.join("cases/mug/report.json")).unwrap();
    let again = ok_json(&[args.as_slice(), &["--resume"]].concat());
    assert!(again["cases_per_second"].is_null(), "{again}");
    assert_eq!(
        std::fs::read(run.join("cases/mug/report.json")).unwrap(),
        before
    );
    // An edited sidecar changes the case's key: only that case runs again.
    std::fs::write(scans.join("mug.json"), sidecar("hold the mug")).unwrap();
    let after = ok_json(&[args.as_slice(), &["--resume"]].concat());
    assert!(after["cases_per_second"].is_number(), "{after}");
    let mug = report(&run, "mug");
    assert_eq!(mug["spec"]["task"], "hold the mug");
    // The batch.json of another batch is refused on resume, not overwritten.
    std::fs::copy(MUG_PARTIAL, scans.join("extra.ply")).unwrap();
    let out = tosc(&[args.as_slice(), &["--resume"]].concat());
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("batch.json") && err.contains("another batch"),
        "{err}"
    );
}

#[test]
fn the_time_limit_stops_a_case_and_records_it() {
    let dir = tempfile::tempdir().unwrap();
    let run = dir.path().join("run");
    let j = ok_json(&[
        "batch",
        MUG_PARTIAL,
        "--category",
        "mug",
        "--time-limit",
        "0.2",
        "-o",
        s(&run),
        "--json",
        "--no-thumbnails",
    ]);
    assert_eq!(j["summary"]["timed_out"], 1, "{j}");
    let r = report(&run, "pybullet_mug_partial");
    assert_eq!(r["status"], "timed_out");
    assert_eq!(r["flags"][0]["rule"], "timed_out");
    assert!(
        r["error"]["message"]
            .as_str()
            .unwrap()
            .contains("time limit"),
        "{r}"
    );
}

#[test]
fn shards_merge_into_what_one_process_writes_and_compare_ranks_regressions() {
    let single = single_run();
    let dir = tempfile::tempdir().unwrap();
    let (s0, s1, merged) = (
        dir.path().join("s0"),
        dir.path().join("s1"),
        dir.path().join("merged"),
    );
    for (shard, out) in [("0/2", &s0), ("1/2", &s1)] {
        ok_json(&[
            "batch",
            "--benchmark",
            "procedural:3",
            "--shard",
            shard,
            "-o",
            s(out),
            "--json",
        ]);
    }
    let j = ok_json(&[
        "batch",
        "--merge",
        s(&s0),
        s(&s1),
        "-o",
        s(&merged),
        "--json",
    ]);
    assert_eq!(j["summary"]["cases"], 3, "{j}");
    assert_eq!(j["summary"]["missing"], 0, "{j}");
    let ids = ["0000_mug", "0001_cup", "0002_bowl"];
    for id in ids {
        assert_eq!(
            timeless(report(&merged, id)),
            timeless(report(single, id)),
            "{id}"
        );
    }
    // A shard alone reports the other shard's cases as not run.
    let part: Value =
        serde_json::from_str(&std::fs::read_to_string(s0.join("summary.json")).unwrap()).unwrap();
    assert_eq!(part["missing"], 1, "{part}");

    // Same results: nothing to rank.
    let c = ok_json(&["compare", s(single), s(&merged), "--json"]);
    assert_eq!(c["regressions"], 0, "{c}");
    assert_eq!(c["unchanged"], 3, "{c}");

    // Stricter rules flag every case (no completion is that close), as a re-report.
    let rules = dir.path().join("strict.toml");
    std::fs::write(&rules, "[worse_than_input]\nthreshold = 0.0\n").unwrap();
    let j = ok_json(&[
        "batch",
        "--report-only",
        "--rules",
        s(&rules),
        "-o",
        s(&merged),
        "--json",
    ]);
    assert_eq!(j["summary"]["flagged"], 3, "{j}");
    // One case made three times as far from the truth in the merged run: the worst first.
    let path = merged.join("cases/0001_cup/report.json");
    let mut r: Value = serde_json::from_str(&std::fs::read_to_string(&path).unwrap()).unwrap();
    let cd = r["figures"]["truth"]["restored_cd_l2"].as_f64().unwrap();
    r["figures"]["truth"]["restored_cd_l2"] = (cd * 3.0).into();
    std::fs::write(&path, serde_json::to_string(&r).unwrap()).unwrap();
    let out = dir.path().join("cmp");
    let c = ok_json(&["compare", s(single), s(&merged), "-o", s(&out), "--json"]);
    assert_eq!(c["regressions"], 3, "{c}");
    assert_eq!(c["cases"][0]["id"], "0001_cup", "{c}");
    assert!((c["cases"][0]["log_cd_ratio"].as_f64().unwrap() - 3f64.ln()).abs() < 1e-9);
    assert_eq!(c["cases"][1]["new_flags"][0], "worse_than_input");
    let page = std::fs::read_to_string(out.join("index.html")).unwrap();
    assert!(page.contains("3 regressions"), "{page}");
    // A bad rules file names itself and the key.
    std::fs::write(&rules, "[worse_than_inptu]\nthreshold = 0.0\n").unwrap();
    let bad = tosc(&[
        "batch",
        "--report-only",
        "--rules",
        s(&rules),
        "-o",
        s(&merged),
    ]);
    assert!(!bad.status.success());
    let err = String::from_utf8_lossy(&bad.stderr);
    assert!(
        err.contains("strict.toml") && err.contains("worse_than_inptu"),
        "{err}"
    );
}

/// Debian's Chromium, which scripts/test.sh installs; the test fails without it.
fn chromium() -> PathBuf {
    let bin = std::env::var_os("CHROMIUM_BIN")
        .map_or_else(|| PathBuf::from("/usr/bin/chromium"), PathBuf::from);
    assert!(
        bin.is_file(),
        "{} missing: scripts/test.sh installs Debian's chromium (or set CHROMIUM_BIN)",
        bin.display()
    );
    bin
}

fn headless(args: &[String]) -> Output {
    let profile = tempfile::tempdir().unwrap();
    let out = Command::new(chromium())
        .args([
            "--headless",
            "--no-sandbox",
            "--disable-gpu",
            "--disable-quic",
            "--no-first-run",
            "--disable-background-networking",
            "--disable-component-update",
            "--disable-sync",
            "--allow-file-access-from-files",
        ])
        .arg(format!("--user-data-dir={}", profile.path().display()))
        .args(args)
        .output()
        .expect("chromium runs");
    assert!(
        out.status.success(),
        "chromium failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    out
}

/// The case ids of the table's rows, in order, after the page's script ran at `hash`.
fn rows(page: &Path, hash: &str) -> Vec<String> {
    let url = format!("file://{}#{hash}", page.display());
    let out = headless(&["--dump-dom".into(), url]);
    let dom = String::from_utf8_lossy(&out.stdout);
    let tbody = dom.split("<tbody>").last().unwrap_or_default();
    tbody
        .split("<tr data-id=\"")
        .skip(1)
        .map(|r| r.split('"').next().unwrap().to_owned())
        .collect()
}

#[test]
fn the_report_sorts_and_filters_in_chromium() {
    let run = single_run();
    let page = run.join("index.html");
    let cd = |id: &str| {
        report(run, id)["figures"]["truth"]["restored_cd_l2"]
            .as_f64()
            .unwrap()
    };
    let mut by_cd = vec!["0000_mug", "0001_cup", "0002_bowl"];
    by_cd.sort_by(|a, b| cd(b).total_cmp(&cd(a)));
    assert_eq!(rows(&page, ""), ["0000_mug", "0001_cup", "0002_bowl"]);
    assert_eq!(rows(&page, "sort=cd&desc=1"), by_cd);
    assert_eq!(rows(&page, "category=cup"), ["0001_cup"]);
    assert_eq!(rows(&page, "q=bowl"), ["0002_bowl"]);
    assert!(rows(&page, "flag=timed_out").is_empty());
    // Thumbnails are on the page and the page renders.
    let dom = String::from_utf8_lossy(
        &headless(&["--dump-dom".into(), format!("file://{}", page.display())]).stdout,
    )
    .into_owned();
    assert!(
        dom.contains("cases/0000_mug/restored.png"),
        "no thumbnail in the page"
    );
    let shot = run.join("page.png");
    headless(&[
        format!("--screenshot={}", shot.display()),
        "--window-size=1280,900".into(),
        format!("file://{}", page.display()),
    ]);
    let img = tosc::render::Image::read_png(&shot).unwrap();
    let white = (0..img.height)
        .flat_map(|y| (0..img.width).map(move |x| (x, y)))
        .filter(|&(x, y)| {
            img.pixel(x, y)
                .is_some_and(|p| p[0] > 245 && p[1] > 245 && p[2] > 245)
        })
        .count();
    let total = (img.width * img.height) as usize;
    assert!(white < total * 98 / 100, "the screenshot is blank");
}

/// A case's reference grasps (another method's) are measured beside ours on the same mesh,
/// the same way: our own grasps given as the reference measure exactly as ours; the best of
/// ours repeated measures better and raises `worse_than_reference` at zero margins; 61-value
/// MANO vectors without a MANO hand leave a note, and the case stands.
#[test]
#[allow(clippy::too_many_lines)] // two batches, then three cases checked in turn
fn reference_grasps_are_measured_beside_ours_and_flag_ours_when_worse() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let root = env!("CARGO_MANIFEST_DIR");
    let row = |id: &str, refs: Option<&Path>| {
        serde_json::json!({
            "id": id,
            "input": format!("{root}/assets/samples/ycb_025_mug_partial.ply"),
            "category": "mug",
            "task": "pour water from the mug",
            "sensor": format!("{root}/assets/samples/ycb_025_mug_scan.json"),
            "object": format!("{root}/assets/objects/ycb_025_mug.stl"),
            "reference_grasps": refs,
        })
        .to_string()
    };
    let one = d.join("one.jsonl");
    std::fs::write(&one, row("mug", None) + "\n").unwrap();
    let run1 = d.join("run1");
    let batch = |manifest: &Path, run: &Path, extra: &[&str]| {
        let mut args = vec![
            "batch",
            s(manifest),
            "-o",
            s(run),
            "--grasps",
            "4",
            // As sampled: refined, all four can be as good as the best (0 cm, 100 %), and
            // the comparison needs a reference that is better.
            "--refine",
            "0",
            "--no-thumbnails",
            "--json",
        ];
        args.extend_from_slice(extra);
        ok_json(&args)
    };
    batch(&one, &run1, &[]);
    let first = report(&run1, "mug");
    assert_eq!(first["status"], "ok", "{first}");
    let ours: Value =
        serde_json::from_str(&std::fs::read_to_string(run1.join("cases/mug/grasps.json")).unwrap())
            .unwrap();
    let vectors = ours["grasps"].as_array().unwrap();
    assert_eq!(vectors.len(), 4);
    let best = usize::try_from(
        first["figures"]["grasps"]["best"]
            .as_u64()
            .expect("a best grasp"),
    )
    .unwrap();

    let equal = d.join("equal.json");
    std::fs::write(&equal, ours.to_string()).unwrap();
    let best_file = d.join("best.json");
    std::fs::write(
        &best_file,
        serde_json::json!({"normalised": false, "grasps": vec![vectors[best].clone(); 4]})
            .to_string(),
    )
    .unwrap();
    let mano = d.join("mano.json");
    std::fs::write(&mano, serde_json::json!([vec![0.0; 61]]).to_string()).unwrap();
    let rules = d.join("rules.toml");
    std::fs::write(
        &rules,
        "[worse_than_reference]\ndepth_margin_cm = 0.0\ncontact_margin_percent = 0.0\n",
    )
    .unwrap();
    let two = d.join("two.jsonl");
    std::fs::write(
        &two,
        [
            row("equal", Some(&equal)),
            row("best", Some(&best_file)),
            row("mano", Some(&mano)),
        ]
        .join("\n"),
    )
    .unwrap();
    let run2 = d.join("run2");
    batch(&two, &run2, &["--rules", s(&rules)]);
    let flagged = |r: &Value| {
        r["flags"]
            .as_array()
            .unwrap()
            .iter()
            .any(|f| f["rule"] == "worse_than_reference")
    };
    let num = |v: &Value| v.as_f64().unwrap();

    let e = report(&run2, "equal");
    assert_eq!(e["status"], "ok", "{e}");
    let c = &e["figures"]["reference"];
    assert_eq!(c["against"], "mesh", "{c}");
    assert_eq!(c["hand"], "shadow");
    // The same grasps, measured the same way on the same mesh: the same figures, and the
    // same as the grasp stage's own.
    assert_eq!(c["ours"], c["reference"], "{c}");
    assert_eq!(c["ours"]["count"], 4);
    assert!(
        (num(&c["ours"]["depth_cm"]) - num(&first["figures"]["grasps"]["depth_cm"])).abs() < 1e-4,
        "{c} vs {}",
        first["figures"]["grasps"]
    );
    assert!(!flagged(&e), "{}", e["flags"]);

    let b = report(&run2, "best");
    let c = &b["figures"]["reference"];
    assert!(
        (num(&c["reference"]["contact_percent"]) - 100.0).abs() < 1e-9,
        "{c}"
    );
    assert!(
        num(&c["reference"]["depth_cm"]) <= num(&c["ours"]["depth_cm"]),
        "{c}"
    );
    let worse = num(&c["ours"]["depth_cm"]) > num(&c["reference"]["depth_cm"])
        || num(&c["ours"]["contact_percent"]) < 100.0;
    assert!(worse, "four grasps as good as their best: {c}");
    assert!(flagged(&b), "{}", b["flags"]);
    let flag = b["flags"]
        .as_array()
        .unwrap()
        .iter()
        .find(|f| f["rule"] == "worse_than_reference")
        .unwrap();
    assert_eq!(flag["stage"], "grasp");

    let m = report(&run2, "mano");
    assert_eq!(m["status"], "ok", "{m}");
    assert!(m["figures"]["reference"].is_null());
    let note = m["figures"]["reference_note"].as_str().unwrap();
    assert!(
        note.contains("mano.json") && note.contains("--reference-hand mano:"),
        "{note}"
    );

    let page = std::fs::read_to_string(run2.join("index.html")).unwrap();
    assert!(page.contains("ref. pen. cm"));
}

/// `ray stop` when the test ends, however it ends.
struct RayCluster {
    ray: PathBuf,
}

impl Drop for RayCluster {
    fn drop(&mut self) {
        let _ = Command::new(&self.ray).args(["stop", "--force"]).output();
    }
}

#[test]
fn a_local_ray_cluster_runs_the_shards_and_merges_them_into_the_single_process_run() {
    let python = PathBuf::from(std::env::var_os("TOSC_RAY_PYTHON").expect(
        "TOSC_RAY_PYTHON unset: scripts/test.sh installs Ray (scripts/ray-requirements.txt) \
         and sets it",
    ));
    let ray = python.with_file_name("ray");
    assert!(ray.is_file(), "{} missing", ray.display());
    let single = single_run();
    // A head and one worker node on 127.0.0.1, one CPU each: two workers.
    let port = "6391";
    let start = |extra: &[&str]| {
        let out = Command::new(&ray)
            .arg("start")
            .args(extra)
            .args([
                "--num-cpus=1",
                "--disable-usage-stats",
                "--node-ip-address=127.0.0.1",
            ])
            .env("RAY_USAGE_STATS_ENABLED", "0")
            .output()
            .unwrap();
        assert!(
            out.status.success(),
            "ray start {extra:?}: {}",
            String::from_utf8_lossy(&out.stderr)
        );
    };
    let _cluster = RayCluster { ray: ray.clone() };
    start(&[
        "--head",
        &format!("--port={port}"),
        "--include-dashboard=false",
    ]);
    let address = format!("127.0.0.1:{port}");
    start(&[&format!("--address={address}")]);
    let dir = tempfile::tempdir().unwrap();
    let run = dir.path().join("ray");
    let script = concat!(env!("CARGO_MANIFEST_DIR"), "/scripts/ray_batch.py");
    let out = Command::new(&python)
        .args([
            script,
            "--address",
            &address,
            "--shards",
            "2",
            "--tosc",
            env!("CARGO_BIN_EXE_tosc"),
            "-o",
            s(&run),
            "--",
            "--benchmark",
            "procedural:3",
        ])
        .env("RUST_LOG", "warn")
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "ray_batch.py: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let j: Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(j["summary"]["cases"], 3, "{j}");
    assert_eq!(j["summary"]["missing"], 0, "{j}");
    for id in ["0000_mug", "0001_cup", "0002_bowl"] {
        assert_eq!(
            timeless(report(&run, id)),
            timeless(report(single, id)),
            "{id}"
        );
    }
    let read = |p: &Path| -> Value {
        serde_json::from_str(&std::fs::read_to_string(p.join("summary.json")).unwrap()).unwrap()
    };
    let (mut a, mut b) = (read(&run), read(single));
    a["case_seconds"] = Value::Null;
    b["case_seconds"] = Value::Null;
    assert_eq!(a, b);
}
