//! The inspector's real window: `tosc view` opens it under a virtual X server (Xvfb, which
//! `scripts/test.sh` installs), draws, and closes itself (`--quit-after-frames`), on the
//! adapter the app picks (llvmpipe through GL without a GPU). The other app tests draw
//! egui offscreen; this one is the window, the surface and eframe's loop as a user gets
//! them.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::process::Command;

#[test]
fn the_window_opens_draws_and_closes_with_a_cloud() {
    let xvfb = ["/usr/bin/xvfb-run", "/bin/xvfb-run"]
        .into_iter()
        .find(|p| std::path::Path::new(p).exists())
        .expect("xvfb-run is installed (apt-get install xvfb xauth; scripts/test.sh does)");
    // A fresh home: no persisted layout or recent files.
    let home = tempfile::tempdir().unwrap();
    let cloud = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/assets/samples/ycb_025_mug_partial.ply"
    );
    let out = Command::new(xvfb)
        .args(["-a", "-s", "-screen 0 1280x800x24"])
        .arg(env!("CARGO_BIN_EXE_tosc"))
        .args(["view", cloud, "--quit-after-frames", "5"])
        .env("HOME", home.path())
        .env("XDG_DATA_HOME", home.path())
        .env("RUST_LOG", "tosc=info")
        .output()
        .expect("xvfb-run runs");
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "tosc view failed: {stderr}");
    assert!(!stderr.contains("panicked"), "{stderr}");
    assert!(
        stderr.contains("adapter: "),
        "the adapter is named: {stderr}"
    );
    assert!(stderr.contains("first frame drawn"), "{stderr}");
    assert!(stderr.contains("closing frames=5"), "{stderr}");
}
