//! The shipped DAE (`assets/models/dae.onnx`) on a held-out procedural set and on the YCB
//! test split's meshes, through tract.
//!
//! The sets are made by the same recipe as the training data (`dataset::dae`) from a
//! stream seed training never used (training: seed 1, validation: seed 2), so every object
//! is a new draw of the shape parameters; the real set's meshes are the 18 test objects,
//! which no training set holds (training drew its real pairs from the train split).
//!
//! - Plausibility: AUROC of plausible (complete or fused candidates) against sabotaged ones
//!   (task segment removed, noise, perturbed patches) must reach 0.95 (0.78 on the real set). The ranking uses
//!   `Σ_j(½ − μ_j)`, which the sigmoid maps monotonically to s (the sigmoid itself ties at 1.0
//!   in f32 for confident candidates).
//! - Restoration: on ≥ 80 % of the plausible samples (85 % on the real set) the restored cloud must be closer
//!   (CD-ℓ2, metres) to the ground truth than the candidate itself. The ground truth is a
//!   dense (8192-point) sample of the clean surface; the candidates are what the pipeline
//!   hands to stage 8 — a generated shape slightly misplaced and noisy, or observed scan
//!   points fused with such a shape — so restoring means denoising and evening out density.

use tosc::dataset::dae::{
    DaeObject, DaeSample, DaeStream, RealMeshes, dae_sample, dae_sample_from,
};
use tosc::eval::ycb;
use tosc::geom::metrics::chamfer_l2;
use tosc::models::Dae;
use tosc::shapes::generate;
use tosc::shapes::surface::sample_outer_surface;

/// Never used by training (1) or validation (2).
const TEST_SEED: u64 = 20_261_213;
/// 6 pairs (plausible, sabotaged) per category.
const SAMPLES: u64 = 132;

fn auroc(scores: &[(f32, bool)]) -> f64 {
    // Mann–Whitney U with ties counted half.
    let pos: Vec<f32> = scores.iter().filter(|s| s.1).map(|s| s.0).collect();
    let neg: Vec<f32> = scores.iter().filter(|s| !s.1).map(|s| s.0).collect();
    let mut u = 0.0;
    for &p in &pos {
        for &n in &neg {
            u += if p > n {
                1.0
            } else if p == n {
                0.5
            } else {
                0.0
            };
        }
    }
    u / (pos.len() * neg.len()) as f64
}

/// AUROC of plausible vs sabotaged, and the share of plausible samples restored closer to
/// the ground truth than their candidate (both printed, with the mean CD ratio), on the
/// held-out procedural stream.
#[allow(clippy::expect_used)] // a test helper: a failure here is a failed test
fn held_out_quality() -> (f64, f64) {
    let samples: Vec<DaeSample> = (0..SAMPLES)
        .map(|i| dae_sample(TEST_SEED, i).expect("held-out sample"))
        .collect();
    quality("procedural held out", &samples)
}

/// The same on the YCB test split's meshes (never in any training set), made by the same
/// recipe as the training data's real pairs (`dataset::dae::RealMeshes`: upright, random
/// heading, the height-rule task segment): 4 pairs per object.
#[allow(clippy::expect_used)] // a test helper: a failure here is a failed test
fn real_quality() -> (f64, f64) {
    let dir = ycb::dir().expect("the YCB meshes: run `bash scripts/ycb.sh`");
    let test = RealMeshes::ycb(&dir, ycb::Split::Test).expect("the test split loads");
    assert_eq!(test.ids.len(), 18);
    let stream = DaeStream {
        seed: TEST_SEED,
        real: Some(&test),
        real_share: 1.0,
    };
    let samples: Vec<DaeSample> = (0..144)
        .map(|i| dae_sample_from(&stream, i, 8192).expect("held-out sample"))
        .collect();
    quality("YCB test split", &samples)
}

#[allow(clippy::expect_used)] // a test helper: a failure here is a failed test
fn quality(name: &str, samples: &[DaeSample]) -> (f64, f64) {
    let dae = Dae::load_default().expect("the shipped model loads on tract");
    let clouds: Vec<Vec<[f32; 3]>> = samples.iter().map(|s| s.input.clone()).collect();
    let mut outputs = Vec::new();
    for chunk in clouds.chunks(16) {
        outputs.extend(dae.run_batch(chunk).expect("the DAE runs"));
    }

    let scores: Vec<(f32, bool)> = outputs
        .iter()
        .zip(samples)
        .map(|(o, s)| (o.logit(), s.plausible()))
        .collect();
    let auc = auroc(&scores);

    let mut better = 0;
    let mut plausible = 0;
    let mut ratio_sum = 0.0;
    for (o, s) in outputs.iter().zip(samples) {
        if !s.plausible() {
            continue;
        }
        plausible += 1;
        let gt = match &s.object {
            DaeObject::Procedural {
                category,
                shape_seed,
            } => {
                let mesh = generate(*category, *shape_seed).mesh;
                sample_outer_surface(&mesh, 8192, 7)
                    .expect("ground truth")
                    .positions
            }
            DaeObject::Real { .. } => s.dense.clone(),
        };
        let cd_candidate = chamfer_l2(&s.input, &gt).expect("cd");
        let cd_restored = chamfer_l2(&o.restored, &gt).expect("cd");
        if cd_restored < cd_candidate {
            better += 1;
        }
        ratio_sum += cd_restored / cd_candidate;
    }
    let share = f64::from(better) / f64::from(plausible);
    eprintln!(
        "{name}: AUROC {auc:.4} on {} samples; restored closer than the candidate \
         on {better}/{plausible} plausible samples ({:.1} %), mean CD ratio restored/candidate {:.3}",
        samples.len(),
        share * 100.0,
        ratio_sum / f64::from(plausible)
    );
    (auc, share)
}

#[test]
fn shipped_dae_separates_plausible_from_sabotaged() {
    let (auc, _) = held_out_quality();
    // 0.990 measured with the model retrained on the data without padding duplicates, real
    // meshes beside the procedural ones (the model before it, trained on padded data:
    // 0.923 here).
    assert!(auc >= 0.95, "plausibility AUROC {auc:.4} < 0.95");
}

/// Measured (assets/models/dae.md): AUROC 0.813, restored closer on 91.7 % (the
/// procedural-only model before it: 0.606 and 73.6 %).
#[test]
fn shipped_dae_on_real_shapes_it_never_saw() {
    let (auc, share) = real_quality();
    assert!(
        auc >= 0.78,
        "plausibility AUROC {auc:.4} < 0.78 on the YCB test split"
    );
    assert!(
        share >= 0.85,
        "restored closer on only {:.1} % of the YCB test split's plausible samples (< 85 %)",
        share * 100.0
    );
}

#[test]
fn shipped_dae_restores_closer_than_the_candidate() {
    let (_, share) = held_out_quality();
    assert!(
        share >= 0.8,
        "restored closer on only {:.1} % of plausible samples (< 80 %)",
        share * 100.0
    );
}

#[test]
fn batch_and_single_runs_agree() {
    let dae = Dae::load_default().expect("the shipped model loads on tract");
    let clouds: Vec<Vec<[f32; 3]>> = (0..3)
        .map(|i| dae_sample(TEST_SEED + 1, i).expect("sample").input)
        .collect();
    let batch = dae.run_batch(&clouds).expect("batch");
    // Informational only (no timed assertion; benches/dae.rs is the measurement): wall time
    // of score + restore, and of the score alone, of 5 candidates in one batch, median of 9.
    let five: Vec<Vec<[f32; 3]>> = (0..5)
        .map(|i| dae_sample(TEST_SEED + 2, i).expect("sample").input)
        .collect();
    let median_ms = |f: &dyn Fn()| {
        let mut times: Vec<f64> = (0..9)
            .map(|_| {
                let t = std::time::Instant::now();
                f();
                t.elapsed().as_secs_f64() * 1e3
            })
            .collect();
        times.sort_by(f64::total_cmp);
        times[4]
    };
    let all = median_ms(&|| {
        dae.run_batch(&five).expect("batch of 5");
    });
    let scores = median_ms(&|| {
        dae.score_batch(&five).expect("scores of 5");
    });
    eprintln!("5 candidates, tract: score + restore median {all:.1} ms, score only {scores:.1} ms");
    // Scoring runs the graph cut down to μ and σ: the same posterior, no restoration.
    let scored = dae.score_batch(&clouds).expect("scores");
    for (s, b) in scored.iter().zip(&batch) {
        assert!(s.restored.is_empty());
        assert_eq!(s.mu.len(), b.mu.len());
        for (x, y) in s.mu.iter().zip(&b.mu).chain(s.sigma.iter().zip(&b.sigma)) {
            assert!((x - y).abs() <= 1e-6 * y.abs().max(1.0), "{x} vs {y}");
        }
        assert!((s.plausibility - b.plausibility).abs() < 1e-6);
    }
    // On tract each cloud runs in its own call: its result is the same alone, in a batch
    // and with any number of sessions, bit for bit (so sessions replay across machines).
    let one_session = Dae::load_with_sessions(
        std::path::Path::new(concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/assets/models/dae.onnx"
        )),
        &tosc::models::Backend::Tract,
        1,
    )
    .expect("one session");
    assert_eq!(one_session.run_batch(&clouds).expect("batch"), batch);
    // The model is named by its file name and content, not where the checkout lies (the
    // score stage's result carries the name, so sessions replay in any checkout).
    let name = tosc::pipeline::ShapeModel::name(&dae);
    assert_eq!(name, format!("dae:dae.onnx@{}", dae.digest()));
    assert_eq!(dae.digest().len(), 16);
    for (cloud, b) in clouds.iter().zip(&batch) {
        let one = dae.run(cloud).expect("single");
        assert_eq!(&one, b);
        for (x, y) in one.mu.iter().zip(&b.mu) {
            assert!((x - y).abs() < 1e-4, "mu {x} vs {y}");
        }
        assert_eq!(one.restored.len(), dae.restored_points());
        let max_diff = one
            .restored
            .iter()
            .zip(&b.restored)
            .flat_map(|(p, q)| (0..3).map(move |k| (p[k] - q[k]).abs()))
            .fold(0.0f32, f32::max);
        assert!(max_diff < 1e-4, "restored differs by {max_diff}");
        // The plausibility is the sigmoid of the summed terms.
        let s = 1.0 / (1.0 + (-b.logit()).exp());
        assert!((s - b.plausibility).abs() < 1e-6);
        assert_eq!(b.terms().len(), dae.latent_dim());
    }
}

#[test]
fn contract_violations_name_what_differs() {
    use tosc::models::{Backend, ModelError};
    let dir = tempfile::tempdir().expect("tempdir");
    // Not an ONNX file.
    let junk = dir.path().join("junk.onnx");
    std::fs::write(&junk, b"definitely not protobuf").expect("write");
    let e = Dae::load(&junk, &Backend::Tract).expect_err("junk is rejected");
    assert!(e.to_string().contains("junk.onnx"), "{e}");
    // A missing file names itself.
    let e = Dae::load(&dir.path().join("absent.onnx"), &Backend::Tract).expect_err("absent");
    assert!(matches!(e, ModelError::Read { .. }), "{e}");
}

#[test]
fn each_input_point_is_restored_near_itself() {
    // Contract version 2: restored point i is input point i moved by a correction of the
    // size of the noise and the spacing, not a new cloud.
    let dae = Dae::load_default().expect("the shipped model loads on tract");
    assert_eq!(dae.version(), 2);
    assert_eq!(dae.restored_points(), dae.n_points());
    let s = dae_sample(TEST_SEED + 3, 0).expect("sample");
    assert!(s.plausible());
    let out = dae.run(&s.input).expect("runs");
    let (_, radius) = tosc::cloud::Bounds::centre_radius(&s.input).expect("bounds");
    let moves: Vec<f32> = s
        .input
        .iter()
        .zip(&out.restored)
        .map(|(p, q)| {
            ((p[0] - q[0]).powi(2) + (p[1] - q[1]).powi(2) + (p[2] - q[2]).powi(2)).sqrt()
        })
        .collect();
    let mean = moves.iter().sum::<f32>() / moves.len() as f32;
    let max = moves.iter().copied().fold(0.0f32, f32::max);
    eprintln!(
        "restoration moves points by {:.2} % of the radius on average, {:.2} % at most",
        100.0 * mean / radius,
        100.0 * max / radius
    );
    // It moves them (not the identity) but by less than the point spacing (~5 %).
    assert!(
        mean > 1e-4 * radius && mean < 0.05 * radius,
        "mean move {mean}"
    );
    assert!(max < 0.25 * radius, "largest move {max}");
}

#[test]
fn a_version_2_model_without_point_k_is_named() {
    use tosc::models::{Backend, ModelError};
    // The shipped file with its `tosc.point_k` key renamed (the same length in the protobuf).
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("assets/models/dae.onnx");
    let mut bytes = std::fs::read(&path).expect("read the shipped model");
    let key = b"tosc.point_k";
    let at = bytes
        .windows(key.len())
        .position(|w| w == key)
        .expect("the shipped model declares tosc.point_k");
    bytes[at + key.len() - 1] = b'x';
    let dir = tempfile::tempdir().expect("tempdir");
    let patched = dir.path().join("no_point_k.onnx");
    std::fs::write(&patched, &bytes).expect("write");
    let e = Dae::load(&patched, &Backend::Tract).expect_err("missing key is rejected");
    assert!(matches!(e, ModelError::MissingMetadata { .. }), "{e:?}");
    let msg = e.to_string();
    assert!(
        msg.contains("no_point_k.onnx") && msg.contains("tosc.point_k"),
        "{msg}"
    );
}
