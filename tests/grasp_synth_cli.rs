//! `tosc dataset grasps` and `tosc hand --kinematics` end to end.
#![allow(missing_docs, clippy::expect_used, clippy::unwrap_used)]

use std::process::Command;

use tosc::cloud::io::read_arrays;

fn tosc() -> Command {
    Command::new(env!("CARGO_BIN_EXE_tosc"))
}

#[test]
fn dataset_grasps_writes_consistent_arrays() {
    let dir = tempfile::tempdir().unwrap();
    let o = tosc()
        .args([
            "--json",
            "dataset",
            "grasps",
            "--objects",
            "2",
            "--grasps",
            "3",
            "--starts",
            "6",
            "--iterations",
            "120",
            "-o",
        ])
        .arg(dir.path())
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let meta: serde_json::Value =
        serde_json::from_slice(&std::fs::read(dir.path().join("meta.json")).unwrap()).unwrap();
    assert_eq!(meta["categories"], serde_json::json!(["mug", "cup"]));
    assert!(
        meta["seeds"]
            .as_array()
            .unwrap()
            .iter()
            .all(|s| s.as_u64().unwrap() < 7_000_000)
    );
    assert_eq!(meta["names"].as_array().unwrap().len(), 31);
    let shape = |name: &str| {
        read_arrays(&dir.path().join(name)).unwrap()[0]
            .shape
            .clone()
    };
    assert_eq!(shape("points.npy"), [2, 2048, 3]);
    assert_eq!(shape("mask.npy"), [2, 2048]);
    assert_eq!(shape("text.npy"), [2, 64]);
    let m = meta["grasps"].as_u64().unwrap() as usize;
    assert!(m >= 1, "no grasp passed the filter");
    assert_eq!(shape("grasps.npy"), [m, 31]);
    assert_eq!(shape("grasp_object.npy"), [m]);
    assert_eq!(shape("energy.npy"), [m]);
    let owners = &read_arrays(&dir.path().join("grasp_object.npy")).unwrap()[0].values;
    assert!(owners.windows(2).all(|w| w[0] <= w[1]) && owners.iter().all(|&o| o < 2.0));
    // Normalised vectors: the 6D block has unit columns, joints lie within [-1, 1].
    let grasps = &read_arrays(&dir.path().join("grasps.npy")).unwrap()[0].values;
    for g in grasps.chunks_exact(31) {
        let c1 = (g[3] * g[3] + g[4] * g[4] + g[5] * g[5]).sqrt();
        assert!((c1 - 1.0).abs() < 1e-4, "{g:?}");
        assert!(
            g[9..]
                .iter()
                .all(|v| (-1.0 - 1e-5..=1.0 + 1e-5).contains(v))
        );
    }
}

#[test]
fn hand_kinematics_json() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("k.json");
    let o = tosc()
        .args(["hand", "--kinematics"])
        .arg(&out)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let k: serde_json::Value = serde_json::from_slice(&std::fs::read(&out).unwrap()).unwrap();
    assert_eq!(k["format"], "tosc-hand-kinematics");
    assert_eq!(k["links"][0]["name"], "palm");
    assert_eq!(k["vector"]["names"].as_array().unwrap().len(), 31);
    // MANO has no URDF kinematics to export.
    let o = tosc()
        .args(["hand", "--hand", "mano:x.npz", "--kinematics"])
        .arg(&out)
        .output()
        .unwrap();
    assert!(!o.status.success());
}
