//! DAE training data with real meshes (`tosc dataset dae --ycb-train-share`): only the YCB
//! train split serves, pairs share their object, the recipe is the procedural one's (a
//! sabotaged real candidate misses part of the surface, a plausible one covers it), and no
//! trivial feature separates the classes, on the procedural data or on the training mix.

use tosc::dataset::dae::{
    DaeObject, DaeSample, DaeStream, N_POINTS, RealMeshes, dae_sample, dae_sample_from,
};
use tosc::eval::ycb;
use tosc::geom::kdtree::KdTree;

#[test]
fn real_samples_come_from_the_train_split_and_follow_the_recipe() {
    let dir = ycb::dir().expect("the YCB meshes: run `bash scripts/ycb.sh`");
    let real = RealMeshes::ycb_train(&dir).expect("the train split loads");
    assert_eq!(real.ids.len(), 60, "the train split is the other 60 of 78");
    assert!(real.ids.iter().all(|id| !ycb::TEST.contains(&id.as_str())));
    let stream = DaeStream {
        seed: 5,
        real: Some(&real),
        real_share: 0.5,
    };
    let samples: Vec<_> = (0..40)
        .map(|i| dae_sample_from(&stream, i, 1024).expect("sample"))
        .collect();
    let n_real = samples
        .iter()
        .filter(|s| matches!(s.object, DaeObject::Real { .. }))
        .count();
    // 20 pairs at a share of ½: far from none and from all.
    assert!((8..=32).contains(&n_real), "{n_real} of 40 real");
    let mut far_plausible = Vec::new();
    let mut far_sabotaged = Vec::new();
    for (i, s) in samples.iter().enumerate() {
        assert_eq!(s.input.len(), N_POINTS);
        assert_eq!(s.dense.len(), 1024);
        // A pair (2k, 2k+1) is one object.
        if i % 2 == 1 {
            assert_eq!(s.object, samples[i - 1].object);
        }
        // Deterministic.
        assert_eq!(
            *s,
            dae_sample_from(&stream, i as u64, 1024).expect("sample")
        );
        if let DaeObject::Real { id } = &s.object {
            assert!(real.ids.contains(id));
            // (A sabotaged candidate may have lost all of it.)
            assert!(
                !s.plausible() || s.task.iter().any(|&t| t),
                "{id}: an empty task segment"
            );
            // Share of the clean surface farther than 8 % of the radius from the candidate.
            let tree = KdTree::new(&s.input);
            let (_, r) = tosc::cloud::Bounds::centre_radius(&s.target).expect("points");
            let far = s
                .dense
                .iter()
                .filter(|p| {
                    tree.nearest(p)
                        .is_some_and(|n| n.dist2 > (0.08 * r).powi(2))
                })
                .count() as f32
                / s.dense.len() as f32;
            if s.plausible() {
                far_plausible.push(far);
            } else {
                far_sabotaged.push(far);
            }
        }
    }
    let mean = |v: &[f32]| v.iter().sum::<f32>() / v.len().max(1) as f32;
    let (fp, fs) = (mean(&far_plausible), mean(&far_sabotaged));
    eprintln!("uncovered surface: plausible {fp:.3}, sabotaged {fs:.3}");
    // Measured: 0.041 and 0.228 (the plausible share is not 0: the generated rest of a
    // fused candidate is noisy and misplaced by up to 3°, and the density gradient thins it).
    assert!(fp < 0.08, "plausible real candidates leave {fp} uncovered");
    assert!(fs > 3.0 * fp.max(0.005), "sabotaged {fs} vs plausible {fp}");
    // A share of 0 is the procedural stream, sample for sample.
    let procedural = DaeStream {
        real_share: 0.0,
        ..stream
    };
    for i in 0..4 {
        let a = dae_sample_from(&procedural, i, 0).expect("sample");
        assert_eq!(a, dae_sample(5, i).expect("sample"));
    }
}

/// AUROC of `score` between two classes, either direction (max(auc, 1 − auc): 0.5 is no
/// better than chance).
fn auroc(a: &[f64], b: &[f64]) -> f64 {
    let mut wins = 0.0;
    for &p in a {
        for &n in b {
            wins += match p.total_cmp(&n) {
                std::cmp::Ordering::Greater => 1.0,
                std::cmp::Ordering::Equal => 0.5,
                std::cmp::Ordering::Less => 0.0,
            };
        }
    }
    let auc = wins / (a.len() * b.len()) as f64;
    auc.max(1.0 - auc)
}

/// The trivial features' AUROCs (printed) of plausible against sabotaged samples:
/// duplicate points, and the median and 10th-percentile nearest-neighbour spacing over the
/// radius (what the DAE sees after its normalisation).
#[allow(clippy::expect_used)] // a test helper: a failure here is a failed test
fn trivia_aurocs(samples: impl Iterator<Item = DaeSample>) -> [f64; 3] {
    let (mut plausible, mut sabotaged) = (Vec::new(), Vec::new());
    for s in samples {
        let tree = KdTree::new(&s.input);
        let mut d: Vec<f64> = tosc::geom::spacing::nearest_other_dist2(&s.input, &tree)
            .into_iter()
            .map(|d2| f64::from(d2.sqrt()))
            .collect();
        let dups = d.iter().filter(|&&v| v == 0.0).count() as f64;
        d.sort_by(f64::total_cmp);
        let (_, r) = tosc::cloud::Bounds::centre_radius(&s.input).expect("points");
        let r = f64::from(r);
        let f = [dups, d[d.len() / 2] / r, d[d.len() / 10] / r];
        if s.plausible() {
            plausible.push(f);
        } else {
            sabotaged.push(f);
        }
    }
    std::array::from_fn(|k| {
        let a: Vec<f64> = plausible.iter().map(|f| f[k]).collect();
        let b: Vec<f64> = sabotaged.iter().map(|f| f[k]).collect();
        let auc = auroc(&a, &b);
        eprintln!("{}: AUROC {auc:.3}", TRIVIA[k]);
        auc
    })
}

const TRIVIA: [&str; 3] = ["duplicates", "median spacing", "p10 spacing"];

/// On the procedural data, over 176 samples (88 a class): no duplicate points in either
/// class (AUROC 0.50, was 0.75 when sabotaged candidates were padded with duplicates); the
/// spacing statistics stay near 0.6 (0.60 and 0.61 measured: a candidate missing a part has
/// its points on less surface, so it is denser), held below 0.65 here.
#[test]
fn trivia_do_not_separate_the_classes() {
    let aucs = trivia_aurocs((0..176).map(|i| dae_sample(5, i).expect("sample")));
    for (k, limit) in [0.55, 0.65, 0.65].into_iter().enumerate() {
        assert!(
            aucs[k] < limit,
            "{} separates the classes: AUROC {:.3}",
            TRIVIA[k],
            aucs[k]
        );
    }
}

/// Issue 18 §4: on the training mix (40 % real pairs, as training/dae/run.sh makes it), no
/// trivial feature tells plausible from sabotaged candidates: each AUROC is below 0.6.
/// Measured on 160 samples: 0.50, 0.54 and 0.57 (printed).
#[test]
fn trivia_do_not_separate_the_classes_on_the_training_mix() {
    let dir = ycb::dir().expect("the YCB meshes: run `bash scripts/ycb.sh`");
    let real = RealMeshes::ycb_train(&dir).expect("the train split loads");
    let stream = DaeStream {
        seed: 6,
        real: Some(&real),
        real_share: 0.4,
    };
    let aucs = trivia_aurocs((0..160).map(|i| dae_sample_from(&stream, i, 0).expect("sample")));
    for (k, auc) in aucs.into_iter().enumerate() {
        assert!(
            auc < 0.6,
            "{} separates the classes: AUROC {auc:.3}",
            TRIVIA[k]
        );
    }
}
