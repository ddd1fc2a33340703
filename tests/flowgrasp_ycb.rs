//! The shipped FlowGrasp models on the YCB test meshes (issue 18 §4, issue 16 §4): never in
//! any training set. Each of the 18 objects with its two tasks of docs/evaluation.md
//! (`hold`, `use`; regions by the height rule), conditioned on its complete surface (2048
//! outer-surface samples of the mesh, y-up), K = 20 grasps, 10 Euler steps, for
//! [`SEEDS`] sampling seeds: guided, guided and refined against the mesh (the defaults,
//! `grasp::refine`), the same with the up axis found (`pipeline::up`) rather than given,
//! and without guidance; metrics against the mesh.
//!
//! Spread: per case (object × task) the mean over the seeds, then a 95 % bootstrap interval
//! over the 36 cases; the guided-minus-unguided difference paired over the cases; and the
//! overall mean of each seed alone (the sampling spread).
//!
//! `cargo test --release --test flowgrasp_ycb -- --nocapture` prints the tables of
//! `assets/models/flowgrasp.md`.

#![allow(clippy::unwrap_used, clippy::cast_precision_loss)]

use std::path::Path;

use tosc::eval::stats::{Verdict, bootstrap_mean, paired};
use tosc::eval::ycb;
use tosc::flowgrasp::{FlowGrasp, SampleParams, UpFrame};
use tosc::geom::kdtree::KdTree;
use tosc::grasp::refine::{RefineParams, refine};
use tosc::grasp::{MetricParams, ObjectShape};
use tosc::hand::shadow::ShadowHand;
use tosc::models::runtime::Backend;
use tosc::pipeline::grasp::{GraspOrigin, evaluate_grasps};
use tosc::pipeline::up::{UpClues, find_up};
use tosc::shapes::lexicon::Intent;
use tosc::shapes::surface::sample_outer_surface;

/// Sampling seeds per case.
const SEEDS: u64 = 3;
/// Grasps per sample.
const K: usize = 20;

struct Case {
    id: &'static str,
    intent: Intent,
    object: std::rc::Rc<ObjectShape>,
    points: Vec<[f32; 3]>,
    mask: Vec<bool>,
    tree: KdTree,
    sentence: &'static str,
    /// The up frame `pipeline::up` finds for the cloud without being told.
    found: UpFrame,
}

fn cases() -> Vec<Case> {
    let dir = ycb::dir().unwrap();
    let dae = tosc::models::dae::Dae::load_default().unwrap();
    let mut out = Vec::new();
    for (i, o) in ycb::TEST_OBJECTS.iter().enumerate() {
        let mesh = ycb::load(&dir, o.id).unwrap();
        let cloud = sample_outer_surface(&mesh, 2048, 500 + i as u64).unwrap();
        let up = find_up(
            &cloud.positions,
            &UpClues {
                model: Some(&dae),
                ..UpClues::default()
            },
        )
        .unwrap();
        let found = UpFrame::from_up(up.up).unwrap();
        let object = std::rc::Rc::new(ObjectShape::from_mesh(&mesh).unwrap());
        let (lo, hi) = (object.aabb().mins.y, object.aabb().maxs.y);
        for (intent, sentence) in [(Intent::Hold, o.hold), (Intent::Use, o.use_task)] {
            out.push(Case {
                id: o.id,
                intent,
                object: std::rc::Rc::clone(&object),
                mask: ycb::task_mask(&cloud.positions, (lo, hi), intent),
                tree: KdTree::new(&cloud.positions),
                points: cloud.positions.clone(),
                sentence,
                found,
            });
        }
    }
    out
}

/// Per case and seed: (contact %, depth cm, volume cm³, share of contact points on the
/// task region %).
type Row = [f64; 4];

fn run(
    model: &FlowGrasp,
    hand: &ShadowHand,
    cases: &[Case],
    refinement: Option<&RefineParams>,
    found_up: bool,
) -> Vec<Vec<Row>> {
    let metrics = MetricParams::default();
    cases
        .iter()
        .map(|c| {
            let t = model.embed_text(c.sentence, None).unwrap();
            let frame = if found_up { c.found } else { UpFrame::IDENTITY };
            let cond = model.encode_in(frame, &c.points, &c.mask, &t).unwrap();
            (0..SEEDS)
                .map(|seed| {
                    let flow = model
                        .sample(
                            &cond,
                            &SampleParams {
                                seed,
                                k: K,
                                ..SampleParams::default()
                            },
                        )
                        .unwrap()
                        .in_frame(frame);
                    let grasps = match refinement {
                        Some(p) => refine(hand, &c.object, &flow.grasps, p)
                            .unwrap()
                            .grasps()
                            .cloned()
                            .unwrap(),
                        None => flow.grasps,
                    };
                    let g = evaluate_grasps(
                        hand,
                        &c.object,
                        &grasps,
                        GraspOrigin::FlowGrasp,
                        &metrics,
                        None,
                    )
                    .unwrap();
                    let n = g.len().max(1) as f64;
                    let task: Vec<f64> = g
                        .iter()
                        .filter_map(|e| task_share(c, &e.contact_points))
                        .collect();
                    [
                        100.0 * g.iter().filter(|e| e.metrics.contact).count() as f64 / n,
                        g.iter()
                            .map(|e| f64::from(e.metrics.penetration_depth_cm))
                            .sum::<f64>()
                            / n,
                        g.iter()
                            .map(|e| f64::from(e.metrics.penetration_volume_cm3))
                            .sum::<f64>()
                            / n,
                        if task.is_empty() {
                            0.0
                        } else {
                            task.iter().sum::<f64>() / task.len() as f64
                        },
                    ]
                })
                .collect()
        })
        .collect()
}

/// Share (%) of a grasp's contact points whose nearest surface sample is on the task
/// region; `None` without contact.
fn task_share(c: &Case, contacts: &[[f32; 3]]) -> Option<f64> {
    if contacts.is_empty() {
        return None;
    }
    let on = contacts
        .iter()
        .filter(|p| c.tree.nearest(p).is_some_and(|nb| c.mask[nb.index]))
        .count();
    Some(100.0 * on as f64 / contacts.len() as f64)
}

fn case_means(rows: &[Vec<Row>], k: usize) -> Vec<f64> {
    rows.iter()
        .map(|r| r.iter().map(|x| x[k]).sum::<f64>() / r.len() as f64)
        .collect()
}

fn seed_means(rows: &[Vec<Row>], k: usize) -> Vec<f64> {
    (0..SEEDS as usize)
        .map(|s| rows.iter().map(|r| r[s][k]).sum::<f64>() / rows.len() as f64)
        .collect()
}

fn rounded(v: &[f64]) -> Vec<f64> {
    v.iter().map(|x| (x * 1000.0).round() / 1000.0).collect()
}

/// The per-case table of assets/models/flowgrasp.md.
fn print_table(cases: &[Case], r: &[Vec<Row>], g: &[Vec<Row>], u: &[Vec<Row>]) {
    println!(
        "| object | task | guided + refinement contact % | depth cm | volume cm³ | task contacts % | guided contact % | depth cm | volume cm³ | task contacts % | unguided contact % | depth cm | volume cm³ |"
    );
    println!(
        "| --- | --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: |"
    );
    for (i, c) in cases.iter().enumerate() {
        let m = |rows: &[Vec<Row>], k: usize| {
            rows[i].iter().map(|x| x[k]).sum::<f64>() / rows[i].len() as f64
        };
        println!(
            "| {} | {} | {:.1} | {:.3} | {:.2} | {:.1} | {:.1} | {:.3} | {:.2} | {:.1} | {:.1} | {:.3} | {:.2} |",
            c.id,
            c.intent.name(),
            m(r, 0),
            m(r, 1),
            m(r, 2),
            m(r, 3),
            m(g, 0),
            m(g, 1),
            m(g, 2),
            m(g, 3),
            m(u, 0),
            m(u, 1),
            m(u, 2)
        );
    }
}

/// The run with the up axis found: each object's found up against +y, and the means.
fn print_found(cases: &[Case], a: &[Vec<Row>], names: &[&str]) {
    let off: Vec<String> = cases
        .iter()
        .step_by(2)
        .map(|c| {
            let cos = c.found.up()[1].clamp(-1.0, 1.0);
            format!("{} {:.0}°", c.id, cos.acos().to_degrees())
        })
        .collect();
    println!("the found up off +y: {}", off.join(", "));
    for (k, name) in names.iter().enumerate() {
        let ai = bootstrap_mean(&case_means(a, k), 51 + k as u64);
        println!(
            "{name}: guided + refinement, up found {:.3} [{:.3}, {:.3}] (seeds {:?})",
            ai.mean,
            ai.lo,
            ai.hi,
            rounded(&seed_means(a, k)),
        );
    }
}

#[test]
fn flowgrasp_on_the_ycb_test_meshes() {
    let hand = ShadowHand::load_default().unwrap();
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("assets/models");
    let guided = FlowGrasp::load(&root, &Backend::Tract, &hand).unwrap();
    let plain = FlowGrasp::load(&root.join("flowgrasp_noguide"), &Backend::Tract, &hand).unwrap();
    let cases = cases();
    assert_eq!(cases.len(), 36);
    let g = run(&guided, &hand, &cases, None, false);
    let u = run(&plain, &hand, &cases, None, false);
    // The shipped defaults: guided, then refined against the mesh.
    let r = run(
        &guided,
        &hand,
        &cases,
        Some(&RefineParams::default()),
        false,
    );
    // The same with the up axis found, not given (issue 16's done-when).
    let a = run(&guided, &hand, &cases, Some(&RefineParams::default()), true);

    print_table(&cases, &r, &g, &u);
    let names = [
        "contact %",
        "penetration depth cm",
        "penetration volume cm³",
        "task contacts %",
    ];
    for (k, name) in names.iter().enumerate() {
        let gi = bootstrap_mean(&case_means(&g, k), 1 + k as u64);
        let ui = bootstrap_mean(&case_means(&u, k), 11 + k as u64);
        let diff: Vec<f64> = case_means(&u, k)
            .iter()
            .zip(case_means(&g, k))
            .map(|(a, b)| a - b)
            .collect();
        let (d, verdict) = paired(&diff, 21 + k as u64);
        // Lower is better for depth and volume, higher for contact and task share.
        let lower_better = k == 1 || k == 2;
        let verdict = match (verdict, lower_better) {
            (Verdict::NotSeparated, _) => "not separated",
            (Verdict::FullBetter, true) | (Verdict::FullWorse, false) => "guided better",
            _ => "guided worse",
        };
        println!(
            "{name}: guided {:.3} [{:.3}, {:.3}] (seeds {:?}), unguided {:.3} [{:.3}, {:.3}] (seeds {:?}); unguided - guided {:.3} [{:.3}, {:.3}]: {verdict}",
            gi.mean,
            gi.lo,
            gi.hi,
            rounded(&seed_means(&g, k)),
            ui.mean,
            ui.lo,
            ui.hi,
            rounded(&seed_means(&u, k)),
            d.mean,
            d.lo,
            d.hi,
        );
    }
    print_found(&cases, &a, &names);
    for (k, name) in names.iter().enumerate() {
        let ri = bootstrap_mean(&case_means(&r, k), 31 + k as u64);
        let diff: Vec<f64> = case_means(&r, k)
            .iter()
            .zip(case_means(&g, k))
            .map(|(a, b)| a - b)
            .collect();
        let (d, _) = paired(&diff, 41 + k as u64);
        println!(
            "{name}: guided + refinement {:.3} [{:.3}, {:.3}] (seeds {:?}); minus guided {:.3} [{:.3}, {:.3}]",
            ri.mean,
            ri.lo,
            ri.hi,
            rounded(&seed_means(&r, k)),
            d.mean,
            d.lo,
            d.hi,
        );
    }
    let contact = bootstrap_mean(&case_means(&g, 0), 1);
    let depth = bootstrap_mean(&case_means(&g, 1), 2);
    // Bars below the measured figures (assets/models/flowgrasp.md: 92.3 %, 0.776 cm; the
    // procedural-only model it replaced had 1.053 cm and fails the depth bar).
    assert!(contact.mean >= 90.0, "contact {:.1} %", contact.mean);
    assert!(depth.mean < 1.0, "depth {:.3} cm", depth.mean);
    // With the refinement (the default): issue 16's targets, 0.15 cm and 97 % (measured
    // 0.080 cm, 100 %), and the task-contact share kept (measured 49.2 % against 48.2).
    let mean = |rows: &[Vec<Row>], k: usize| {
        let v = case_means(rows, k);
        v.iter().sum::<f64>() / v.len() as f64
    };
    assert!(mean(&r, 0) >= 97.0, "refined contact {:.1} %", mean(&r, 0));
    // And with the up axis found (measured 100 %, 0.098 cm; the task share falls to 43.2 %
    // where the up is wrong).
    assert!(
        mean(&a, 0) >= 97.0,
        "up found: contact {:.1} %",
        mean(&a, 0)
    );
    assert!(mean(&a, 1) <= 0.15, "up found: depth {:.3} cm", mean(&a, 1));
    assert!(mean(&r, 1) <= 0.15, "refined depth {:.3} cm", mean(&r, 1));
    assert!(
        mean(&r, 3) >= mean(&g, 3) - 1.0,
        "task contacts {:.1} % refined against {:.1} %",
        mean(&r, 3),
        mean(&g, 3)
    );
}

/// The six-direction test (issue 16 §2) on the YCB test meshes: 10 grasps per object for its
/// `hold` task, sampled and refined, each simulated against the mesh's convex decomposition.
/// A measurement, not a bar (issue 16's 80 % is not reached):
/// `cargo test --test flowgrasp_ycb -- --ignored --nocapture six_direction` (six variants;
/// 18 min on a loaded machine).
#[test]
#[ignore = "a measurement of several minutes; run it by name"]
fn six_direction_success_on_the_ycb_test_meshes() {
    use std::fmt::Write as _;
    use tosc::grasp::{PhysicsObject, PhysicsParams, simulate_displacement, six_direction_test};
    use tosc::hand::HandModel;
    let hand = ShadowHand::load_default().unwrap();
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("assets/models");
    let model = FlowGrasp::load(&root, &Backend::Tract, &hand).unwrap();
    let physics = PhysicsParams::default();
    // The hand closing on its contacts before the forces act (`PhysicsParams::squeeze`).
    let squeezed = |m: f32| PhysicsParams {
        squeeze: m,
        ..PhysicsParams::default()
    };
    let variants = [
        ("sampled", false, physics),
        ("refined", true, physics),
        ("sampled, squeeze 3 mm", false, squeezed(0.003)),
        ("refined, squeeze 3 mm", true, squeezed(0.003)),
        ("refined, squeeze 5 mm", true, squeezed(0.005)),
        (
            "refined, 1 mm hand skin",
            true,
            PhysicsParams {
                hand_skin: 0.001,
                ..PhysicsParams::default()
            },
        ),
    ];
    let mut results: Vec<Vec<(f64, f64)>> = vec![Vec::new(); variants.len()];
    println!(
        "| object | {} |",
        variants
            .iter()
            .map(|v| format!("{} success % | displacement cm", v.0))
            .collect::<Vec<_>>()
            .join(" | ")
    );
    println!("| --- |{}", " ---: | ---: |".repeat(variants.len()));
    for c in cases().iter().filter(|c| c.intent == Intent::Hold) {
        let object = PhysicsObject::from_object(&c.object).unwrap();
        let t = model.embed_text(c.sentence, None).unwrap();
        let cond = model.encode(&c.points, &c.mask, &t).unwrap();
        let params = SampleParams {
            k: 10,
            ..SampleParams::default()
        };
        let flow = model.sample(&cond, &params).unwrap();
        let r = refine(&hand, &c.object, &flow.grasps, &RefineParams::default()).unwrap();
        let test = |xs: &[Vec<f32>], physics: &PhysicsParams| {
            let (mut ok, mut disp) = (0usize, 0.0f64);
            for x in xs {
                let pieces = hand.solid_pieces(x).unwrap();
                ok += usize::from(six_direction_test(&object, &pieces, physics).success);
                disp += f64::from(simulate_displacement(&object, &pieces, physics)) * 100.0;
            }
            let n = xs.len() as f64;
            (100.0 * ok as f64 / n, disp / n)
        };
        let mut row = format!("| {} |", c.id);
        for (v, out) in variants.iter().zip(&mut results) {
            let xs = if v.1 {
                r.grasps().unwrap()
            } else {
                &flow.grasps
            };
            let (s, d) = test(xs, &v.2);
            let _ = write!(row, " {s:.0} | {d:.2} |");
            out.push((s, d));
        }
        println!("{row}");
    }
    let ci = |v: &[(f64, f64)], k: usize, seed: u64| {
        let x: Vec<f64> = v.iter().map(|p| if k == 0 { p.0 } else { p.1 }).collect();
        bootstrap_mean(&x, seed)
    };
    for ((name, ..), v) in variants.iter().zip(&results) {
        let (s, d) = (ci(v, 0, 51), ci(v, 1, 52));
        println!(
            "{name}: six-direction success {:.1} % [{:.1}, {:.1}], displacement {:.2} cm [{:.2}, {:.2}] over {} objects",
            s.mean,
            s.lo,
            s.hi,
            d.mean,
            d.lo,
            d.hi,
            v.len()
        );
    }
    assert_eq!(results[0].len(), 18);
}
