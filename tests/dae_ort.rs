//! ONNX Runtime and tract give the same DAE outputs.
//!
//! `ort` holds one backend per process, so tract runs here and ONNX Runtime runs in the
//! `tosc score --backend ort:LIB` child process, on the same PLY files. The library comes
//! from `TOSC_ONNXRUNTIME_LIB` (scripts/test.sh installs the `PyPI` `onnxruntime` 1.31 wheel
//! and sets it); without it the test fails: it never passes unchecked.
#![allow(clippy::expect_used)] // the test panics with the reason it cannot run

use std::path::PathBuf;
use std::process::Command;

use tosc::cloud::PointCloud;
use tosc::cloud::io::{read_cloud, write_cloud};
use tosc::dataset::dae::dae_sample;
use tosc::models::Dae;

fn library() -> PathBuf {
    std::env::var_os("TOSC_ONNXRUNTIME_LIB")
        .filter(|p| !p.is_empty())
        .map(PathBuf::from)
        .expect(
            "TOSC_ONNXRUNTIME_LIB is not set: run the tests through scripts/test.sh (it \
             installs the onnxruntime 1.31 wheel and sets it), or point it at a \
             libonnxruntime.so (pip install onnxruntime==1.31.1)",
        )
}

#[test]
fn onnxruntime_matches_tract() {
    let lib = library();
    let dir = tempfile::tempdir().expect("tempdir");
    let clouds: Vec<Vec<[f32; 3]>> = (0..3)
        .map(|i| dae_sample(77, i).expect("sample").input)
        .collect();
    let mut paths = Vec::new();
    for (i, c) in clouds.iter().enumerate() {
        let p = dir.path().join(format!("cand{i}.ply"));
        write_cloud(&p, &PointCloud::from_positions(c.clone())).expect("write");
        paths.push(p);
    }
    // tract, in this process, on what the child will read back.
    let reread: Vec<Vec<[f32; 3]>> = paths
        .iter()
        .map(|p| read_cloud(p).expect("read").positions)
        .collect();
    let dae = Dae::load_default().expect("tract loads the shipped model");
    let tract = dae.run_batch(&reread).expect("tract runs");

    let out_dir = dir.path().join("restored");
    let output = Command::new(env!("CARGO_BIN_EXE_tosc"))
        .args(["score", "--json", "--full", "--as-given", "--backend"])
        .arg(format!("ort:{}", lib.display()))
        .arg("--restored")
        .arg(&out_dir)
        .args(&paths)
        .output()
        .expect("tosc runs");
    assert!(
        output.status.success(),
        "tosc score on ONNX Runtime failed: {}",
        String::from_utf8_lossy(&output.stderr)
    );
    let json: serde_json::Value = serde_json::from_slice(&output.stdout).expect("one JSON object");
    assert!(
        json["backend"]
            .as_str()
            .is_some_and(|b| b.starts_with("ort:")),
        "{json}"
    );
    let candidates = json["candidates"].as_array().expect("candidates");
    assert_eq!(candidates.len(), 3);
    for (i, (c, t)) in candidates.iter().zip(&tract).enumerate() {
        let mu: Vec<f32> = c["mu"]
            .as_array()
            .expect("mu")
            .iter()
            .map(|v| v.as_f64().expect("number") as f32)
            .collect();
        assert_eq!(mu.len(), t.mu.len());
        for (a, b) in mu.iter().zip(&t.mu) {
            assert!(
                (a - b).abs() < 1e-3,
                "cloud {i}: mu {a} (ORT) vs {b} (tract)"
            );
        }
        let s = c["plausibility"].as_f64().expect("plausibility") as f32;
        assert!(
            (s - t.plausibility).abs() < 1e-3,
            "cloud {i}: s {s} vs {}",
            t.plausibility
        );
        let restored = read_cloud(&out_dir.join(format!("cand{i}.restored.ply")))
            .expect("restored cloud")
            .positions;
        assert_eq!(restored.len(), t.restored.len());
        let max_diff = restored
            .iter()
            .zip(&t.restored)
            .flat_map(|(p, q)| (0..3).map(move |k| (p[k] - q[k]).abs()))
            .fold(0.0f32, f32::max);
        // Metres; objects are ~0.1–0.3 m.
        assert!(
            max_diff < 1e-4,
            "cloud {i}: restored clouds differ by {max_diff} m"
        );
    }
}
