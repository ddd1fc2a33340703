//! The procedural benchmark and the ablations (`tosc eval`): real runs of the pipeline
//! with the shipped DAE on held-out procedural scans with known complete shapes.

use std::sync::Arc;
use std::sync::atomic::AtomicBool;

use tosc::eval::{EvalParams, Variant, markdown, run, sample, score};
use tosc::models::Dae;
use tosc::pipeline::ShapeModel;

#[test]
fn samples_have_a_task_region_on_the_intent_parts() {
    let s = sample(0, 0).expect("sample 0");
    assert_eq!(s.category, tosc::shapes::Category::Mug);
    assert_eq!(s.task, "use the mug");
    let n_task = s.task_mask.iter().filter(|&&m| m).count();
    assert!(n_task > 0 && n_task < s.complete.len(), "{n_task}");
    assert_eq!(s.partial.len(), 2048);
    // The complete shape scores perfectly against itself; the partial scan does not.
    let perfect = score(&s.complete, &s).expect("scores");
    assert!(perfect.overall.cd_l2 < 1e-12 && perfect.overall.fscore > 0.999);
    let partial = score(&s.partial.positions, &s).expect("scores");
    assert!(partial.overall.cd_l2 > 1e-3, "{}", partial.overall.cd_l2);
    assert!(partial.overall.fscore < 0.9, "{}", partial.overall.fscore);
    // Another intent on another stream gives another object and sentence.
    let t = sample(1, 11).expect("sample 11");
    assert_eq!(t.task, "hold the mug");
    assert_ne!(t.object_seed, s.object_seed);
}

#[test]
fn completion_beats_the_input_and_every_ablation_is_measured() {
    let model: Arc<dyn ShapeModel> = Arc::new(Dae::load_default().expect("the shipped DAE"));
    let params = EvalParams {
        count: 2,
        seed: 0,
        scales: vec![0.3, 0.9],
        ablations: true,
        // The scan camera's position informs the prior's fit (`tosc eval --sensor`).
        sensor: true,
    };
    let mut seen = Vec::new();
    let report = run(&params, &model, &AtomicBool::new(false), &mut |d, n| {
        seen.push((d, n));
    })
    .expect("the benchmark runs");
    assert_eq!(seen, [(1, 2), (2, 2)]);
    assert_eq!(report.samples.len(), 2);
    let names: Vec<&str> = report.rows.iter().map(|(n, _)| n.as_str()).collect();
    assert_eq!(
        names,
        ["input", "w/o TCG", "w/o TSR", "w/o TOSC", "full method"]
    );
    for s in &report.samples {
        assert_eq!(s.variants.len(), Variant::ALL.len());
        for (_, v) in &s.variants {
            assert!(v.overall.cd_l2.is_finite() && v.overall.cd_l2 > 0.0);
            assert!((0.0..=1.0).contains(&v.overall.fscore));
        }
        // Completion from candidates (w/o TSR keeps the observed points and adds the
        // aligned prior) is closer to the whole object than the partial input.
        let tsr = &s.variants[1].1;
        assert!(
            tsr.overall.cd_l2 < s.input.overall.cd_l2,
            "sample {}: candidate {} vs input {}",
            s.index,
            tsr.overall.cd_l2,
            s.input.overall.cd_l2
        );
    }
    let table = markdown(&report);
    assert!(table.contains("| full method |") && table.contains("| w/o TCG |"));
    assert!(table.contains("2 procedural samples"));
}
