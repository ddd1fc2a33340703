//! Faults while writing: a full disk (a small tmpfs, mounted in a mount namespace of the
//! test's own, so nothing outlives it), a process killed mid-write, and output paths that
//! cannot be written. Each gives a clear error, and no file under a final name is ever
//! half-written or an earlier one lost.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use std::time::{Duration, Instant};

const MUG_PARTIAL: &str = concat!(
    env!("CARGO_MANIFEST_DIR"),
    "/assets/samples/pybullet_mug_partial.ply"
);
const MUG_MESH: &str = concat!(
    env!("CARGO_MANIFEST_DIR"),
    "/assets/objects/pybullet_mug.obj"
);
const TOSC: &str = env!("CARGO_BIN_EXE_tosc");
const TASK: &str = "pour water from the mug";
const EARLIER: &str = "an earlier result\n";

/// `tosc run` on the bundled partial mug, quiet, then `extra`.
fn run_args<'a>(extra: &[&'a str]) -> Vec<&'a str> {
    let mut args = vec![
        "run",
        MUG_PARTIAL,
        "--category",
        "mug",
        "--task",
        TASK,
        "-q",
    ];
    args.extend_from_slice(extra);
    args
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

fn stderr(out: &Output) -> String {
    String::from_utf8_lossy(&out.stderr).into_owned()
}

/// What a shell script run on a full disk reports about its folder.
struct OnFullDisk {
    /// `tosc`'s exit status.
    status: i32,
    stderr: String,
    /// The folder's file names afterwards.
    names: Vec<String>,
    /// The bytes under `keep` afterwards.
    kept: String,
}

/// Runs `tosc ARGS` with `{DIR}` in them replaced by a fresh tmpfs of `size` (e.g.
/// `"64k"`) that already holds `keep` (an earlier result), in a user and mount namespace
/// (`unshare -rm`: root or not, and the mount dies with the process).
fn on_full_disk(size: &str, keep: &str, args: &[&str]) -> OnFullDisk {
    let scratch = tempfile::tempdir().unwrap();
    let dir = scratch.path().join("disk");
    std::fs::create_dir(&dir).unwrap();
    let args: Vec<String> = args.iter().map(|a| a.replace("{DIR}", s(&dir))).collect();
    let script = r#"
        set -u
        dir="$1"; size="$2"; keep="$3"; shift 3
        mount -t tmpfs -o "size=$size" tmpfs "$dir" || exit 90
        printf '%s' "$EARLIER" > "$dir/$keep" || exit 91
        "$@" 2> "$dir.stderr"
        echo "status=$?"
        echo "names=$(ls -A "$dir" | tr '\n' ' ')"
        echo "kept=$(cat "$dir/$keep" 2>/dev/null | head -c 200 | tr '\n' '|')"
    "#;
    let out = Command::new("unshare")
        .args(["-rm", "sh", "-c", script, "sh", s(&dir), size, keep, TOSC])
        .args(&args)
        .env("EARLIER", EARLIER)
        .env("RUST_LOG", "warn")
        .output()
        .expect("unshare runs");
    let text = String::from_utf8_lossy(&out.stdout).into_owned();
    assert!(
        out.status.success() && text.contains("status="),
        "could not mount a tmpfs in a namespace (unshare -rm; this test needs user \
         namespaces or root): {}\n{text}",
        stderr(&out)
    );
    let field = |k: &str| {
        text.lines()
            .find_map(|l| l.strip_prefix(&format!("{k}=")))
            .unwrap_or_default()
            .to_owned()
    };
    OnFullDisk {
        status: field("status").parse().unwrap(),
        stderr: std::fs::read_to_string(dir.with_extension("stderr")).unwrap_or_default(),
        names: field("names")
            .split_whitespace()
            .map(str::to_owned)
            .collect(),
        kept: field("kept"),
    }
}

/// A clear error naming `file` and the full disk; the earlier file kept; nothing else left.
fn check_full_disk(r: &OnFullDisk, file: &str, keep: &str) {
    let ctx = format!("stderr:\n{}\nfolder: {:?}", r.stderr, r.names);
    assert_ne!(r.status, 0, "must fail: {ctx}");
    assert!(!r.stderr.contains("panicked"), "{ctx}");
    let errors: Vec<&str> = r
        .stderr
        .lines()
        .filter(|l| l.starts_with("error"))
        .collect();
    assert_eq!(errors.len(), 1, "{ctx}");
    assert!(errors[0].contains(file), "names {file}: {ctx}");
    assert!(
        errors[0].contains("No space left on device") || errors[0].contains("disk"),
        "says the disk is full: {ctx}"
    );
    assert_eq!(
        r.kept,
        EARLIER.replace('\n', "|"),
        "the earlier {keep}: {ctx}"
    );
    assert_eq!(
        r.names,
        [keep.to_owned()],
        "nothing but the earlier file: {ctx}"
    );
}

#[test]
fn a_full_disk_while_writing_a_cloud() {
    // 200,000 points of PLY (2.4 MB) onto 256 kB.
    let r = on_full_disk(
        "256k",
        "cloud.ply",
        &[
            "sample",
            MUG_MESH,
            "-n",
            "200000",
            "-q",
            "-o",
            "{DIR}/cloud.ply",
        ],
    );
    check_full_disk(&r, "cloud.ply", "cloud.ply");
}

#[test]
fn a_full_disk_while_writing_a_session() {
    // The session (about 6 kB) onto one free page beside the earlier one.
    let r = on_full_disk("8k", "s.json", &run_args(&["--session", "{DIR}/s.json"]));
    check_full_disk(&r, "s.json", "s.json");
}

#[test]
fn a_full_disk_while_writing_a_recording() {
    // The run's recording (megabytes) onto 128 kB.
    let r = on_full_disk("128k", "run.rrd", &run_args(&["--rrd", "{DIR}/run.rrd"]));
    check_full_disk(&r, "run.rrd", "run.rrd");
}

/// Starts `tosc ARGS` and kills it (SIGKILL) after `after`; whether it had finished.
fn killed_after(args: &[&str], after: Duration) -> bool {
    let mut child = Command::new(TOSC)
        .args(args)
        .env("RUST_LOG", "error")
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::null())
        .spawn()
        .unwrap();
    std::thread::sleep(after);
    let finished = child.try_wait().unwrap().is_some();
    if !finished {
        child.kill().unwrap();
    }
    child.wait().unwrap();
    finished
}

/// How long `tosc ARGS` takes here, to spread the kills over its whole run.
fn duration(args: &[&str]) -> Duration {
    let t = Instant::now();
    let out = Command::new(TOSC).args(args).output().unwrap();
    assert!(out.status.success(), "{}", stderr(&out));
    t.elapsed()
}

#[test]
fn a_process_killed_mid_write_leaves_the_earlier_file_or_the_whole_new_one() {
    let d = tempfile::tempdir().unwrap();
    let big = d.path().join("big.ply");
    let n = 150_000;
    let out = Command::new(TOSC)
        .args([
            "sample",
            MUG_MESH,
            "-n",
            &n.to_string(),
            "-q",
            "-o",
            s(&big),
        ])
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", stderr(&out));
    let target = d.path().join("converted.pcd");
    let args = ["convert", s(&big), s(&target), "-q"];
    let whole = duration(&args);
    let (mut earlier_seen, mut new_seen) = (0, 0);
    // Kills from early on to past the end (a busy machine may take longer than the
    // measured run).
    for i in 1..=12 {
        std::fs::write(&target, EARLIER).unwrap();
        let finished = killed_after(&args, whole.mul_f64(f64::from(i) / 8.0));
        let bytes = std::fs::read(&target).unwrap();
        if bytes == EARLIER.as_bytes() {
            earlier_seen += 1;
            assert!(!finished, "a finished convert left the earlier file");
        } else {
            // Not the earlier file: then the new one, whole.
            let cloud = tosc::cloud::io::read_cloud(&target)
                .unwrap_or_else(|e| panic!("killed at {i}/8: a half-written file: {e}"));
            assert_eq!(cloud.len(), n, "killed at {i}/8");
            new_seen += 1;
        }
    }
    // The kills fell both before and after the rename.
    assert!(
        earlier_seen > 0 && new_seen > 0,
        "{earlier_seen} {new_seen}"
    );

    // A recording killed mid-run: the earlier one stays, the new one is beside it.
    let rrd = d.path().join("run.rrd");
    let args = run_args(&["--rrd", s(&rrd)]);
    let whole = duration(&args);
    std::fs::write(&rrd, EARLIER).unwrap();
    assert!(!killed_after(&args, whole / 2));
    assert_eq!(std::fs::read(&rrd).unwrap(), EARLIER.as_bytes());
    assert!(d.path().join("run.rrd.part").is_file());
}

/// Output paths under a regular file fail before any work: nothing else gets written.
#[test]
fn output_paths_that_cannot_be_written_fail_before_any_work() {
    let d = tempfile::tempdir().unwrap();
    let file = d.path().join("a_file");
    std::fs::write(&file, "not a folder").unwrap();
    let under = |name: &str| s(&file.join(name)).to_owned();
    let rrd = d.path().join("would_be_written.rrd");
    let out_dir = d.path().join("would_be_made");
    let run = |extra: &[&str]| {
        let args = run_args(extra);
        Command::new(TOSC).args(&args).output().unwrap()
    };
    let (o, sess, r) = (under("out"), under("s.json"), under("r.rrd"));
    let cases: Vec<(String, Output)> = vec![
        ("run -o".into(), run(&["-o", &o, "--rrd", s(&rrd)])),
        (
            "run --session".into(),
            run(&["--session", &sess, "--rrd", s(&rrd)]),
        ),
        ("run --rrd".into(), run(&["--rrd", &r, "-o", s(&out_dir)])),
        (
            "grasp -o".into(),
            Command::new(TOSC)
                .args(["grasp", MUG_PARTIAL, "--task", TASK, "-q", "-o", &o])
                .args(["--rrd", s(&rrd)])
                .output()
                .unwrap(),
        ),
        (
            "convert".into(),
            Command::new(TOSC)
                .args(["convert", MUG_PARTIAL, &under("x.ply")])
                .output()
                .unwrap(),
        ),
        (
            "replay -o".into(),
            Command::new(TOSC)
                .args([
                    "replay",
                    concat!(env!("CARGO_MANIFEST_DIR"), "/sessions/mug_pour.json"),
                    "-q",
                    "-o",
                    &o,
                ])
                .output()
                .unwrap(),
        ),
    ];
    for (what, out) in cases {
        let err = stderr(&out);
        assert!(!out.status.success(), "{what}: {err}");
        assert!(!err.contains("panicked"), "{what}: {err}");
        assert!(err.contains("a_file"), "{what} names the path: {err}");
        assert!(
            err.contains("not a folder") || err.contains("Not a directory"),
            "{what} says why: {err}"
        );
        for p in [&rrd, &out_dir] {
            assert!(
                !p.exists(),
                "{what}: {} written before failing",
                p.display()
            );
            assert!(!part(p).exists(), "{what}: {} written", part(p).display());
        }
    }
}

fn part(p: &Path) -> PathBuf {
    let mut s = p.as_os_str().to_owned();
    s.push(".part");
    PathBuf::from(s)
}
