//! `tosc hand` and `tosc grasp-metrics` end to end on the bundled Shadow hand and a real mesh.
#![allow(missing_docs, clippy::expect_used, clippy::unwrap_used)]

use std::process::Command;

use tosc::hand::HandModel;

fn tosc() -> Command {
    Command::new(env!("CARGO_BIN_EXE_tosc"))
}

#[test]
fn hand_writes_a_posed_mesh() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("hand.ply");
    let o = tosc()
        .args(["--json", "hand", "--pose", "random", "--seed", "4", "-o"])
        .arg(&out)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(v["hand"], "shadow");
    assert_eq!(v["vector"].as_array().unwrap().len(), 31);
    let mesh = tosc::cloud::io::read_mesh(&out).unwrap();
    assert_eq!(mesh.faces.len(), v["faces"].as_u64().unwrap() as usize);
    // A wrong-length grasp is refused with the hand's dimension named.
    let bad = dir.path().join("bad.json");
    std::fs::write(&bad, "[[0, 0, 0]]").unwrap();
    let o = tosc()
        .args(["hand", "--grasp"])
        .arg(&bad)
        .arg("-o")
        .arg(&out)
        .output()
        .unwrap();
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("31"));
}

#[test]
fn grasp_metrics_reports_units_and_contact() {
    let dir = tempfile::tempdir().unwrap();
    let hand = tosc::hand::shadow::ShadowHand::load_default().unwrap();
    let near = hand.rest_vector();
    let mut far = near.clone();
    far[0] = 1.0;
    let grasps = dir.path().join("g.json");
    std::fs::write(
        &grasps,
        serde_json::to_string(&serde_json::json!({"grasps": [near, far]})).unwrap(),
    )
    .unwrap();
    let object = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/assets/objects/robosuite_can.stl"
    );
    let o = tosc()
        .args(["--json", "grasp-metrics", "--object", object, "--grasps"])
        .arg(&grasps)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let g = v["grasps"].as_array().unwrap();
    assert_eq!(g.len(), 2);
    // The can (5 × 5 × 8 cm, centred on the origin) overlaps the rest hand's palm.
    assert_eq!(g[0]["contact"], true);
    assert_eq!(g[1]["contact"], false);
    assert_eq!(g[1]["penetration_depth_cm"], 0.0);
    assert_eq!(v["summary"]["contact_ratio_percent"], 50.0);
    // Far from the hand the can falls freely: ½ g t² ≈ 10.4 cm in 35 steps.
    let d = g[1]["displacement_cm"].as_f64().unwrap();
    assert!((d - 10.42).abs() < 0.6, "{d}");
    assert_eq!(g[1]["six_direction"]["success"], false);
}
