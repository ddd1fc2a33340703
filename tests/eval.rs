//! The procedural benchmark and the ablations (`tosc eval`): real runs of the pipeline
//! with the shipped DAE on held-out procedural scans with known complete shapes.

use std::sync::Arc;
use std::sync::atomic::AtomicBool;

use tosc::eval::{EvalParams, Frame, Variant, markdown, run, sample, score};
use tosc::models::Dae;
use tosc::pipeline::ShapeModel;

#[test]
fn samples_have_a_task_region_on_the_intent_parts() {
    let s = sample(0, 0).expect("sample 0");
    assert_eq!(s.category, tosc::shapes::Category::Mug.into());
    assert_eq!(s.task, "use the mug");
    let n_task = s.task_mask.iter().filter(|&&m| m).count();
    assert!(n_task > 0 && n_task < s.complete.len(), "{n_task}");
    assert_eq!(s.partial.len(), 2048);
    // The complete shape scores perfectly against itself; the partial scan does not.
    assert!(s.complete.len() >= 8192, "a dense ground truth");
    let perfect = score(&s.complete, &s).expect("scores");
    for f in [perfect.metres, perfect.unit_sphere] {
        assert!(f.overall.cd_l2 < 1e-12 && f.overall.fscore > 0.999);
    }
    let partial = score(&s.partial.positions, &s).expect("scores");
    assert!(
        partial.unit_sphere.overall.cd_l2 > 1e-3,
        "{}",
        partial.unit_sphere.overall.cd_l2
    );
    assert!(partial.metres.overall.fscore < 0.9, "{:?}", partial.metres);
    // Metres against the unit sphere: the same clouds, CD scaled by the radius squared.
    let r2 = partial.unit_sphere.overall.cd_l2 / partial.metres.overall.cd_l2;
    assert!(r2 > 10.0, "an object a few cm across: radius² ratio {r2}");
    // The floor: a second, independent 2048-point sample of the true surface is far
    // closer than the partial scan, and not zero (it is another sample).
    assert_eq!(s.floor.len(), 2048);
    let floor = score(&s.floor, &s).expect("scores");
    assert!(floor.metres.overall.cd_l2 > 0.0);
    assert!(floor.metres.overall.cd_l2 < 0.05 * partial.metres.overall.cd_l2);
    assert!(floor.metres.overall.fscore > 0.95, "{:?}", floor.metres);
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
        ..EvalParams::default()
    };
    let mut seen = Vec::new();
    let report = run(&params, &model, &AtomicBool::new(false), &mut |d, n| {
        seen.push((d, n));
    })
    .expect("the benchmark runs");
    assert_eq!(seen, [(1, 2), (2, 2)]);
    assert_eq!(report.samples.len(), 2);
    let frames: Vec<Frame> = report.tables.iter().map(|t| t.frame).collect();
    assert_eq!(frames, [Frame::Metres, Frame::UnitSphere]);
    for t in &report.tables {
        let names: Vec<&str> = t.rows.iter().map(|r| r.name.as_str()).collect();
        assert_eq!(
            names,
            [
                "floor",
                "input",
                "w/o TCG",
                "w/o TSR",
                "w/o TOSC",
                "full method"
            ]
        );
        for r in &t.rows {
            let c = r.overall.cd_l2;
            assert!(
                c.n == 2 && c.lo <= c.mean && c.mean <= c.hi,
                "{}: {c:?}",
                r.name
            );
        }
        // The floor is below everything a method reaches.
        let floor = t.rows[0].overall.cd_l2.mean;
        assert!(t.rows[1..].iter().all(|r| r.overall.cd_l2.mean > floor));
    }
    assert_eq!(report.separation.len(), 3);
    for s in &report.samples {
        assert_eq!(s.variants.len(), Variant::ALL.len());
        for (_, v) in &s.variants {
            for f in [v.metres, v.unit_sphere] {
                assert!(f.overall.cd_l2.is_finite() && f.overall.cd_l2 > 0.0);
                assert!((0.0..=1.0).contains(&f.overall.fscore));
            }
        }
        // Completion from candidates (w/o TSR keeps the observed points and adds the
        // aligned prior) is closer to the whole object than the partial input.
        let tsr = &s.variants[1].1;
        assert!(
            tsr.metres.overall.cd_l2 < s.input.metres.overall.cd_l2,
            "sample {}: candidate {} vs input {}",
            s.index,
            tsr.metres.overall.cd_l2,
            s.input.metres.overall.cd_l2
        );
    }
    let table = markdown(&report);
    assert!(table.contains("| full method |") && table.contains("| w/o TCG |"));
    assert!(table.contains("| floor |") && table.contains("F@1cm"));
    assert!(table.contains("2 procedural samples"));
    let json = serde_json::to_value(&report).unwrap();
    assert_eq!(json["tables"][0]["frame"], "metres");
    assert!(
        json["tables"][0]["units"]
            .as_str()
            .unwrap()
            .contains("0.01 m")
    );
}

/// The YCB benchmark (`bash scripts/ycb.sh` installs the meshes; the README's test command
/// runs it): the mug of the test split as a virtual scan, in the y-up frame, with its task
/// regions by rule, and a short run of the benchmark.
#[test]
fn ycb_test_scans_are_virtual_scans_of_the_real_mesh() {
    use tosc::eval::ycb;
    let dir = ycb::dir().expect("the YCB meshes: run `bash scripts/ycb.sh`");
    let test = ycb::ids(&dir, ycb::Split::Test).unwrap();
    assert_eq!(test, ycb::TEST, "all 18 test objects are installed");
    let train = ycb::ids(&dir, ycb::Split::Train).unwrap();
    assert_eq!(train.len(), 60);
    assert!(train.iter().all(|id| !ycb::TEST.contains(&id.as_str())));

    let mesh = ycb::load(&dir, "025_mug").unwrap();
    let b = mesh.bounds().unwrap();
    let size = [
        b.max[0] - b.min[0],
        b.max[1] - b.min[1],
        b.max[2] - b.min[2],
    ];
    // YCB's mug is 8.1 cm tall along its z: along y here.
    assert!((size[1] - 0.081).abs() < 0.003, "{size:?}");
    let obj = ycb::row("025_mug");
    let hold = tosc::eval::ycb_sample(&mesh, &obj, 0, 0, 0).unwrap();
    let take = tosc::eval::ycb_sample(&mesh, &obj, 1, 0, 1).unwrap();
    assert_eq!(hold.task, "hold the mug");
    assert_eq!(take.task, "drink from the rim of the mug");
    for s in [&hold, &take] {
        assert_eq!(s.partial.len(), 2048);
        assert!(s.complete.len() >= 8192);
        let n = s.task_mask.iter().filter(|&&m| m).count();
        assert!(n > 500 && n < s.complete.len() / 2, "{n}");
        let floor = score(&s.floor, s).unwrap();
        let input = score(&s.partial.positions, s).unwrap();
        assert!(floor.metres.overall.cd_l2 < 0.1 * input.metres.overall.cd_l2);
    }
    assert_ne!(hold.sensor, take.sensor, "another view");

    let model: Arc<dyn ShapeModel> = Arc::new(Dae::load_default().expect("the shipped DAE"));
    let params = EvalParams {
        benchmark: tosc::eval::Benchmark::Ycb(ycb::Split::Test),
        count: 2,
        scans: 2,
        ablations: false,
        grasps: 3,
        ..EvalParams::default()
    };
    let grasp_model: Arc<dyn tosc::pipeline::GraspModel> = Arc::new(
        tosc::pipeline::FlowGraspModel::load(&tosc::pipeline::GraspModelSpec::default())
            .expect("the shipped FlowGrasp"),
    );
    assert!(
        run(&params, &model, &AtomicBool::new(false), &mut |_, _| {}).is_err(),
        "grasps need a grasp model"
    );
    let report = tosc::eval::run_with_grasps(
        &params,
        &model,
        Some(&grasp_model),
        &AtomicBool::new(false),
        &mut |_, _| {},
    )
    .expect("the benchmark runs");
    assert_eq!(report.samples.len(), 2);
    assert!(report.samples.iter().all(|s| s.group == "003_cracker_box"));
    // Every candidate measured against the truth, and the DAE's logit beside it: the
    // ranking line says how the choice compares with a random candidate.
    for s in &report.samples {
        assert_eq!(s.candidates.len(), params.scales.len());
        assert_eq!(s.logits.len(), s.candidates.len());
        assert!(s.candidates.iter().all(|c| c.is_finite() && *c > 0.0));
        let best =
            (0..s.logits.len()).fold(0, |b, i| if s.logits[i] > s.logits[b] { i } else { b });
        assert_eq!(s.chosen, best, "the DAE chose the highest logit");
    }
    // --objects picks objects by id and names an unknown one.
    let only = EvalParams {
        objects: vec!["no_such_object".into()],
        grasps: 0,
        ..params.clone()
    };
    let e = run(&only, &model, &AtomicBool::new(false), &mut |_, _| {}).unwrap_err();
    assert!(e.to_string().contains("no_such_object"), "{e}");
    let ranking = report.ranking.expect("a ranking");
    assert_eq!(ranking.samples, 2);
    assert!((0.0..=1.0).contains(&ranking.beats_random.mean));
    assert!(
        (ranking.closest_by_chance - 0.5).abs() < 1e-9,
        "1/4 per sample"
    );
    let table = markdown(&report);
    assert!(table.contains("virtual scans of the YCB test meshes"));
    // Stage 9 on the restored shape, measured against the true mesh.
    let g = report.grasps.expect("grasp figures");
    assert_eq!((g.per_sample, g.depth_cm.n), (3, 2));
    assert!(g.depth_cm.mean >= 0.0 && g.depth_cm.mean.is_finite());
    assert!((0.0..=100.0).contains(&g.contact_percent.mean));
    assert!(table.contains("Grasps on the full method's restored shape"));
}

/// The separations `docs/evaluation.md` reports for the procedural benchmark (22 samples,
/// the default): the full method beats w/o TCG and w/o TSR on every metric in metres, as the
/// paper says; w/o TOSC is not told apart at this size (the docs say so).
#[test]
fn the_procedural_table_separates_as_documented() {
    use tosc::eval::stats::Verdict;
    let model: Arc<dyn ShapeModel> = Arc::new(Dae::load_default().expect("the shipped DAE"));
    let params = EvalParams::default();
    let report = run(&params, &model, &AtomicBool::new(false), &mut |_, _| {}).unwrap();
    let sep = |v: Variant| {
        let s = report.separation.iter().find(|s| s.variant == v).unwrap();
        [s.cd_l2, s.fscore, s.dcd]
    };
    assert_eq!(sep(Variant::WithoutTcg), [Verdict::FullBetter; 3]);
    // With the template's parts re-fitted one by one (`PriorParams::parts`, 2026-12-25):
    // better on all three, CD-ℓ2 0.028 [0.011, 0.045] ×10⁻⁴ (fitted whole, with the DAE
    // retrained with real meshes: 0.017 [-0.008, 0.037], not separated).
    assert_eq!(sep(Variant::WithoutTsr), [Verdict::FullBetter; 3]);
    assert_eq!(sep(Variant::WithoutTosc), [Verdict::NotSeparated; 3]);
    // Every method row stands above the floor, and the full method gets within 3x of it.
    let metres = &report.tables[0];
    let floor = metres.rows[0].overall.cd_l2.mean;
    let full = metres.rows.last().unwrap().overall.cd_l2.mean;
    assert!(
        full > floor && full < 3.0 * floor,
        "full {full} floor {floor}"
    );
}

/// Carving at fusion (`FuseParams::carve`, `support`; off by default) on the YCB mustard bottle's second
/// scan, where the bottle template is fitted wrong outright (kept with `refute: 0` and
/// `refute_under: 0`): the
/// points the scan proves empty go, and the restored shape comes out much closer to the
/// truth (measured at 44.1 ×10⁻⁴ m² without carving, 14.5 with; docs/evaluation.md).
#[test]
fn carving_drops_what_the_scan_disproves_on_a_misfit_template() {
    let model: Arc<dyn ShapeModel> = Arc::new(Dae::load_default().expect("the shipped DAE"));
    let off = EvalParams {
        benchmark: tosc::eval::Benchmark::Ycb(tosc::eval::ycb::Split::Test),
        objects: vec!["006_mustard_bottle".into()],
        count: 2,
        ablations: false,
        prior: Some(tosc::generate::PriorParams {
            refute: 0.0,
            refute_under: 0.0,
            ..Default::default()
        }),
        ..EvalParams::default()
    };
    let base = EvalParams {
        fuse: Some(tosc::pipeline::FuseParams {
            carve: tosc::pipeline::Carve::Full,
            support: true,
            ..Default::default()
        }),
        ..off.clone()
    };
    let full_cd = |p: &EvalParams| {
        let r = run(p, &model, &AtomicBool::new(false), &mut |_, _| {}).expect("the run");
        let s = &r.samples[1];
        assert_eq!(s.group, "006_mustard_bottle");
        s.variants[0].1.metres.overall.cd_l2
    };
    let (carved, uncarved) = (full_cd(&base), full_cd(&off));
    assert!(
        carved < 0.5 * uncarved,
        "carved {carved:.3e} vs uncarved {uncarved:.3e}"
    );
}

/// The same misfit scan with the defaults: the bottle template's visible surface disagrees
/// with the scan by far more than [`tosc::generate::PriorParams::refute`] of its size, so
/// the category-agnostic prior serves it and says so, and the restored shape comes out
/// closer to the truth than the scan (with both refutations off, the template: farther).
#[test]
fn a_template_the_scan_refutes_gives_way_to_the_generic_prior() {
    let model: Arc<dyn ShapeModel> = Arc::new(Dae::load_default().expect("the shipped DAE"));
    let base = EvalParams {
        benchmark: tosc::eval::Benchmark::Ycb(tosc::eval::ycb::Split::Test),
        objects: vec!["006_mustard_bottle".into()],
        count: 2,
        ablations: false,
        ..EvalParams::default()
    };
    let kept = EvalParams {
        prior: Some(tosc::generate::PriorParams {
            refute: 0.0,
            refute_under: 0.0,
            ..Default::default()
        }),
        ..base.clone()
    };
    let second = |p: &EvalParams| {
        let r = run(p, &model, &AtomicBool::new(false), &mut |_, _| {}).expect("the run");
        let first = r.samples[0].prior.clone().unwrap_or_default();
        let s = r.samples[1].clone();
        assert_eq!(s.group, "006_mustard_bottle");
        (first, s)
    };
    let (first, refuted) = second(&base);
    assert!(first.starts_with("prior:bottle"), "{first}");
    let prior = |s: &tosc::eval::SampleResult| s.prior.clone().unwrap_or_default();
    assert!(
        prior(&refuted).contains("the bottle template refuted by the scan"),
        "{}",
        prior(&refuted)
    );
    let (_, template) = second(&kept);
    assert!(
        prior(&template).starts_with("prior:bottle"),
        "{}",
        prior(&template)
    );
    let input = refuted.input.metres.overall.cd_l2;
    let full = |s: &tosc::eval::SampleResult| s.variants[0].1.metres.overall.cd_l2;
    assert!(
        full(&template) > input,
        "template {:.3e} vs input {input:.3e}",
        full(&template)
    );
    assert!(
        full(&refuted) < 0.5 * input,
        "generic {:.3e} vs input {input:.3e}",
        full(&refuted)
    );
}

/// The YCB tuna can (a train object) seen from 50°: the cylinder family's template fits its
/// lid well (its visible surface disagrees with the scan by 3 % of the scan's size) but is
/// a tall can, hung under the table where the camera cannot see (more of it under the
/// support than `refute_under`'s 10 %). Refuted, the category-agnostic prior serves, and
/// the restored shape is closer to the truth than the scan; kept (`refute_under: 0`), it
/// is many times farther (measured 45 ×10⁻⁴ m² against the scan's 1.8; docs/evaluation.md).
#[test]
fn a_template_that_hangs_under_the_support_gives_way_to_the_generic_prior() {
    use tosc::eval::ycb;
    let Ok(dir) = ycb::dir() else {
        panic!("the YCB meshes are missing: run `bash scripts/ycb.sh`");
    };
    let model: Arc<dyn ShapeModel> = Arc::new(Dae::load_default().expect("the shipped DAE"));
    let id = "007_tuna_fish_can";
    let place = ycb::ids(&dir, ycb::Split::Train)
        .unwrap()
        .iter()
        .position(|i| i == id)
        .unwrap();
    let mesh = ycb::load(&dir, id).unwrap();
    let scans = 4;
    let s = tosc::eval::ycb_sample(&mesh, &ycb::row(id), 2, 0, place * scans + 2).unwrap();
    let base = EvalParams {
        benchmark: tosc::eval::Benchmark::Ycb(tosc::eval::ycb::Split::Train),
        ablations: false,
        ..EvalParams::default()
    };
    let kept = EvalParams {
        prior: Some(tosc::generate::PriorParams {
            refute_under: 0.0,
            ..Default::default()
        }),
        ..base.clone()
    };
    let eval = |p: &EvalParams| tosc::eval::evaluate_sample(p, &model, None, 0, &s).unwrap();
    let (refuted, template) = (eval(&base), eval(&kept));
    let prior = |r: &tosc::eval::SampleResult| r.prior.clone().unwrap_or_default();
    let full = |r: &tosc::eval::SampleResult| r.variants[0].1.metres.overall.cd_l2;
    assert!(
        prior(&refuted).contains("the cylinder_bottle template refuted by the scan"),
        "{}",
        prior(&refuted)
    );
    assert!(
        prior(&template).starts_with("prior:cylinder_bottle"),
        "{}",
        prior(&template)
    );
    let input = refuted.input.metres.overall.cd_l2;
    assert!(
        full(&refuted) < input,
        "generic {:.3e} vs input {input:.3e}",
        full(&refuted)
    );
    assert!(
        full(&template) > 5.0 * input,
        "template {:.3e} vs input {input:.3e}",
        full(&template)
    );
}

/// Scan `k` of YCB test object `id`, as `tosc eval --benchmark ycb` makes it.
#[allow(clippy::unwrap_used)] // a test helper: a failure is the test's
fn ycb_test_scan(id: &str, k: usize) -> tosc::eval::Sample {
    use tosc::eval::ycb;
    let Ok(dir) = ycb::dir() else {
        panic!("the YCB meshes are missing: run `bash scripts/ycb.sh`");
    };
    let place = ycb::ids(&dir, ycb::Split::Test)
        .unwrap()
        .iter()
        .position(|i| i == id)
        .unwrap();
    let mesh = ycb::load(&dir, id).unwrap();
    tosc::eval::ycb_sample(&mesh, &ycb::row(id), k, 0, place * 4 + k).unwrap()
}

/// The YCB skillet lid is its steel rim and a handle bridging it (the glass is not in the
/// mesh), and the first scan's occluder hid a quarter of the rim. The whole does not turn
/// about its axis, but the rim's rings do: the generic prior turns them alone
/// (`generic::revolved_bands`), says so, and the restored shape is at least twice as close
/// to the truth as the scan (before the rings, 1.25× farther; docs/evaluation.md).
#[test]
fn the_rim_of_the_skillet_lid_turns_and_restores_its_hidden_arc() {
    let model: Arc<dyn ShapeModel> = Arc::new(Dae::load_default().expect("the shipped DAE"));
    let s = ycb_test_scan("028_skillet_lid", 0);
    let p = EvalParams {
        benchmark: tosc::eval::Benchmark::Ycb(tosc::eval::ycb::Split::Test),
        ablations: false,
        ..EvalParams::default()
    };
    let r = tosc::eval::evaluate_sample(&p, &model, None, 0, &s).unwrap();
    let prior = r.prior.clone().unwrap_or_default();
    assert!(prior.contains("rotation of"), "{prior}");
    let input = r.input.metres.overall.cd_l2;
    let full = r.variants[0].1.metres.overall.cd_l2;
    assert!(
        full < 0.5 * input,
        "restored {full:.3e} vs scan {input:.3e}"
    );
}

/// The YCB spatula's blade bends up from its handle, which no procedural spatula does: the
/// template fitted whole matches the blade and floats its handle above the scanned one. Its
/// parts re-fitted one by one (`PriorParams::parts`), the second scan's restoration is
/// closer to the truth than the scan by more than 1.5× (measured 2.1×); fitted whole
/// (`parts: false`), it is farther than the scan (measured 0.61×).
#[test]
fn the_parts_of_a_bent_spatula_are_refitted_one_by_one() {
    let model: Arc<dyn ShapeModel> = Arc::new(Dae::load_default().expect("the shipped DAE"));
    let s = ycb_test_scan("033_spatula", 1);
    let base = EvalParams {
        benchmark: tosc::eval::Benchmark::Ycb(tosc::eval::ycb::Split::Test),
        ablations: false,
        ..EvalParams::default()
    };
    let whole = EvalParams {
        prior: Some(tosc::generate::PriorParams {
            parts: false,
            ..Default::default()
        }),
        ..base.clone()
    };
    let eval = |p: &EvalParams| tosc::eval::evaluate_sample(p, &model, None, 0, &s).unwrap();
    let (parts, whole) = (eval(&base), eval(&whole));
    let full = |r: &tosc::eval::SampleResult| r.variants[0].1.metres.overall.cd_l2;
    let input = parts.input.metres.overall.cd_l2;
    assert!(
        parts
            .prior
            .as_deref()
            .unwrap_or_default()
            .starts_with("prior:spatula"),
        "{:?}",
        parts.prior
    );
    assert!(
        full(&parts) < input / 1.5,
        "parts {:.3e} vs scan {input:.3e}",
        full(&parts)
    );
    assert!(
        full(&whole) > input,
        "whole {:.3e} vs scan {input:.3e}",
        full(&whole)
    );
}

/// The fourth scan of YCB's cup 065-h sees most of the cup: the cup template fits what it
/// saw (rms 2.4 mm) but a fifth of it lies where the camera saw through, and the DAE
/// prefers its candidates; served by the template (the default, `refute_free` 0), the
/// restoration is farther from the truth than the scan (measured 7×). With the free-space
/// refutation at the train split's 10 % (`PriorParams::refute_free`, docs/evaluation.md)
/// the scan refutes the template and the category-agnostic prior serves: closer than the
/// scan.
#[test]
fn a_cup_template_in_the_free_space_of_its_scan_is_refuted() {
    let model: Arc<dyn ShapeModel> = Arc::new(Dae::load_default().expect("the shipped DAE"));
    let s = ycb_test_scan("065-h_cups", 3);
    let kept = EvalParams {
        benchmark: tosc::eval::Benchmark::Ycb(tosc::eval::ycb::Split::Test),
        ablations: false,
        ..EvalParams::default()
    };
    let refuting = EvalParams {
        prior: Some(tosc::generate::PriorParams {
            refute_free: 0.1,
            ..Default::default()
        }),
        ..kept.clone()
    };
    let eval = |p: &EvalParams| tosc::eval::evaluate_sample(p, &model, None, 0, &s).unwrap();
    let (refuted, kept) = (eval(&refuting), eval(&kept));
    let full = |r: &tosc::eval::SampleResult| r.variants[0].1.metres.overall.cd_l2;
    let input = refuted.input.metres.overall.cd_l2;
    let said = refuted.prior.as_deref().unwrap_or_default();
    assert!(
        said.starts_with("prior:generic (the cup template refuted"),
        "{said}"
    );
    assert!(
        kept.prior
            .as_deref()
            .unwrap_or_default()
            .starts_with("prior:cup"),
        "{:?}",
        kept.prior
    );
    assert!(
        full(&refuted) < input,
        "refuted {:.3e} vs scan {input:.3e}",
        full(&refuted)
    );
    assert!(
        full(&kept) > 2.0 * input,
        "kept {:.3e} vs scan {input:.3e}",
        full(&kept)
    );
}
