//! Synthesiser tests on a procedural mug (task region from the lexicon) and the real
//! robosuite bottle.

use super::*;
use crate::cloud::io::read_mesh;
use crate::grasp::metrics::{MetricParams, evaluate, summarise};
use crate::shapes::lexicon::{Intent, intent_parts};
use crate::shapes::{Category, generate};

fn shadow() -> ShadowHand {
    ShadowHand::load_default().expect("bundled Shadow hand loads")
}

/// A mug, its object and the surface samples of its parts for `intent`.
fn mug(intent: Intent) -> (ObjectShape, Vec<[f32; 3]>) {
    let obj = generate(Category::Mug, 3);
    let shape = ObjectShape::from_mesh(&obj.mesh).unwrap();
    let cloud = sample_mesh(&obj.mesh, 2048, 0).unwrap();
    let (labels, names) = cloud.labels("part").unwrap();
    let parts = intent_parts(Category::Mug, intent);
    let task = cloud
        .positions
        .iter()
        .zip(labels)
        .filter(|(_, l)| parts.contains(&names[**l as usize].as_str()))
        .map(|(p, _)| *p)
        .collect();
    (shape, task)
}

fn quick() -> SynthParams {
    SynthParams {
        starts: 16,
        ..SynthParams::default()
    }
}

#[test]
fn analytic_gradient_matches_finite_differences() {
    let hand = shadow();
    let (object, task) = mug(Intent::Hold);
    let params = SynthParams::default();
    // A start pose (touching the mug), then joints nudged off the limits.
    let prep = Prepared::new(&hand, params.penetration_points).unwrap();
    let tgt = target(&object, &task, &params).unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    let mut x = initial(&prep, &tgt, &params, &mut rng);
    x[0] -= 0.01; // into the mug a little, so the penetration term is live
    for v in &mut x[9..] {
        *v += 0.05;
    }
    let x = hand.layout().clamp_joints(&x);
    let (e0, grad, _) = energy_for_test(&hand, &object, &task, &params, &x);
    assert!(e0 > 0.0);
    let mut checked = 0;
    for d in 0..x.len() {
        let h = if d < 3 { 1e-4 } else { 1e-3 };
        let mut xp = x.clone();
        let mut xm = x.clone();
        xp[d] += h;
        xm[d] -= h;
        let (ep, _, _) = energy_for_test(&hand, &object, &task, &params, &xp);
        let (em, _, _) = energy_for_test(&hand, &object, &task, &params, &xm);
        let fd = (ep - em) / (2.0 * h);
        // The trilinear grid's gradient is piecewise constant and the hinges have kinks, so
        // central differences agree only to a few per cent.
        let tol = 0.1 * fd.abs().max(grad[d].abs()) + 0.02;
        assert!(
            (fd - grad[d]).abs() <= tol,
            "dim {d} ({}): analytic {} vs finite differences {fd}",
            hand.layout().names[d],
            grad[d]
        );
        checked += 1;
    }
    assert_eq!(checked, 31);
}

#[test]
fn mug_grasps_touch_the_task_region_without_penetrating() {
    let hand = shadow();
    let (object, task) = mug(Intent::Hold); // body and handle
    let out = synthesise_traced(&hand, &object, &task, &quick()).unwrap();
    assert_eq!(out.len(), 16);
    for w in out.windows(2) {
        assert!(w[0].0.energy <= w[1].0.energy);
    }
    for (g, e0) in &out {
        assert!(
            g.energy < *e0,
            "start {}: {} ≥ initial {e0}",
            g.start,
            g.energy
        );
    }
    let best: Vec<&SynthGrasp> = out.iter().map(|(g, _)| g).take(4).collect();
    let metrics: Vec<_> = best
        .iter()
        .map(|g| {
            evaluate(&object, &hand, &g.vector, &MetricParams::default())
                .unwrap()
                .0
        })
        .collect();
    let s = summarise(&metrics);
    eprintln!(
        "mug body+handle: best energies {:?}, max contact distance {:?} mm, {s:?}",
        best.iter().map(|g| g.energy).collect::<Vec<_>>(),
        best.iter()
            .map(|g| g.max_contact_distance * 1e3)
            .collect::<Vec<_>>()
    );
    for g in &best {
        assert!(g.max_contact_distance < 0.005, "{g:?}");
    }
    assert!((s.contact_ratio_percent - 100.0).abs() < 1e-3, "{s:?}");
    assert!(s.mean_penetration_depth_cm < 0.5, "{s:?}");
}

#[test]
fn bottle_grasps_on_the_whole_surface() {
    let hand = shadow();
    let path = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/assets/objects/robosuite_bottle.stl"
    );
    let mesh = read_mesh(std::path::Path::new(path)).unwrap();
    let object = ObjectShape::from_mesh(&mesh).unwrap();
    let out = synthesise_traced(&hand, &object, &[], &quick()).unwrap();
    for (g, e0) in &out {
        assert!(g.energy < *e0);
    }
    let best: Vec<&SynthGrasp> = out.iter().map(|(g, _)| g).take(4).collect();
    let metrics: Vec<_> = best
        .iter()
        .map(|g| {
            evaluate(&object, &hand, &g.vector, &MetricParams::default())
                .unwrap()
                .0
        })
        .collect();
    let s = summarise(&metrics);
    eprintln!(
        "bottle: best energies {:?}, max contact distance {:?} mm, {s:?}",
        best.iter().map(|g| g.energy).collect::<Vec<_>>(),
        best.iter()
            .map(|g| g.max_contact_distance * 1e3)
            .collect::<Vec<_>>()
    );
    for g in &best {
        assert!(g.max_contact_distance < 0.005, "{g:?}");
    }
    assert!((s.contact_ratio_percent - 100.0).abs() < 1e-3, "{s:?}");
    assert!(s.mean_penetration_depth_cm < 0.5, "{s:?}");
}

#[test]
fn deterministic_for_a_seed_and_different_across_seeds() {
    let hand = shadow();
    let (object, task) = mug(Intent::Hold);
    let params = SynthParams {
        starts: 3,
        iterations: 40,
        ..SynthParams::default()
    };
    let a = synthesise(&hand, &object, &task, &params).unwrap();
    let b = synthesise(&hand, &object, &task, &params).unwrap();
    assert_eq!(a, b);
    let c = synthesise(&hand, &object, &task, &SynthParams { seed: 1, ..params }).unwrap();
    for g in &c {
        assert!(a.iter().all(|h| h.vector != g.vector));
    }
}

#[test]
fn invalid_parameters_are_refused() {
    let hand = shadow();
    let (object, task) = mug(Intent::Hold);
    let bad = SynthParams {
        starts: 0,
        ..SynthParams::default()
    };
    assert!(matches!(
        synthesise(&hand, &object, &task, &bad),
        Err(GraspError::InvalidParameter(_))
    ));
}

/// Parameter study (prints; run with `--ignored --nocapture`).
#[test]
#[ignore = "study: prints quality and time of parameter variants"]
fn study_parameters() {
    let hand = shadow();
    let (mug_obj, handle) = mug(Intent::Use);
    let (_, body) = mug(Intent::Hold);
    // Measured 2026-12-14 (16 starts each, dev profile, shared 2-core machine): the data
    // set's settings put 9–15 of 16 body+handle grasps within 5 mm, 0–2 handle-only ones.
    let d = crate::dataset::grasps::dataset_synth_params();
    let variants: Vec<(&str, SynthParams)> = vec![
        ("default", SynthParams::default()),
        ("dataset", d.clone()),
        (
            "near wpen5",
            SynthParams {
                init_distance: [0.015, 0.05],
                w_pen: 5.0,
                ..d
            },
        ),
    ];
    for (name, p) in variants {
        for (tname, task) in [("handle", &handle), ("body+handle", &body)] {
            let t0 = std::time::Instant::now();
            let out = synthesise(
                &hand,
                &mug_obj,
                task,
                &SynthParams {
                    starts: 16,
                    ..p.clone()
                },
            )
            .unwrap();
            let dt = t0.elapsed().as_secs_f32();
            let ok = out
                .iter()
                .filter(|g| g.max_contact_distance < 0.01 && g.penetration_depth < 0.01)
                .count();
            let ok5 = out
                .iter()
                .filter(|g| g.max_contact_distance < 0.005 && g.penetration_depth < 0.005)
                .count();
            let best: Vec<String> = out
                .iter()
                .take(4)
                .map(|g| {
                    format!(
                        "{:.1}/{:.1}",
                        g.max_contact_distance * 1e3,
                        g.penetration_depth * 1e3
                    )
                })
                .collect();
            eprintln!(
                "{name:14} {tname:12} {dt:.2}s ({:.0} ms/start) ok1cm {ok}/16 ok5mm {ok5}/16 best contact/depth mm {best:?}",
                dt * 1e3 / 16.0
            );
        }
    }
}
