//! The DAE's score in a canonical frame it finds itself (`pipeline::find_frame`): a true
//! complete shape scores as plausible in any pose. Real data: the 18 YCB test meshes
//! (`bash scripts/ycb.sh`, the README's test command installs them), each sampled at
//! 2048 points on its outer surface and turned into random poses.

use nalgebra::{Rotation3, Unit, Vector3};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use tosc::eval::ycb;
use tosc::models::dae::Dae;
use tosc::pipeline::{ShapeModel, find_frame};
use tosc::shapes::surface::sample_outer_surface;

fn random_turn(rng: &mut ChaCha8Rng) -> Rotation3<f64> {
    let axis = Vector3::new(
        rng.random_range(-1.0..1.0),
        rng.random_range(-1.0..1.0),
        rng.random_range(-1.0..1.0),
    );
    let angle = rng.random_range(0.0..std::f64::consts::PI);
    Rotation3::from_axis_angle(&Unit::new_normalize(axis), angle)
}

#[test]
fn true_ycb_shapes_score_plausible_in_any_pose() {
    let dir = ycb::dir().expect("the YCB meshes: run `bash scripts/ycb.sh`");
    let dae = Dae::load_default().expect("the shipped DAE");
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    let (mut plausible, mut total, mut as_given) = (0, 0, 0);
    let mut rows = Vec::new();
    for id in ycb::TEST {
        let mesh = ycb::load(&dir, id).unwrap();
        let cloud = sample_outer_surface(&mesh, 2048, 3).unwrap().positions;
        for pose in 0..3 {
            // The first pose is the object frame itself (y up), the others random.
            let turn = if pose == 0 {
                Rotation3::identity()
            } else {
                random_turn(&mut rng)
            };
            let turned: Vec<[f32; 3]> = cloud
                .iter()
                .map(|p| {
                    let v = turn * Vector3::new(f64::from(p[0]), f64::from(p[1]), f64::from(p[2]));
                    [v.x as f32, v.y as f32, v.z as f32]
                })
                .collect();
            let found = find_frame(&dae, &turned).unwrap();
            let s = 1.0 / (1.0 + (-found.logit).exp());
            let s0 = 1.0 / (1.0 + (-found.logit_as_given).exp());
            // The found up against the object's true up, turned with it.
            let true_up = turn * Vector3::y();
            let up = found.up();
            let cos = up[0] * true_up.x + up[1] * true_up.y + up[2] * true_up.z;
            rows.push(format!(
                "| {id} | {pose} | {s0:.4} | {s:.4} | {:.0}° | {} |",
                cos.clamp(-1.0, 1.0).acos().to_degrees(),
                found.basis
            ));
            total += 1;
            plausible += usize::from(s > 0.5);
            as_given += usize::from(s0 > 0.5);
            // The score in the found frame is the model's own: the same cloud turned so
            // scores the same.
            let again: Vec<[f32; 3]> = turned
                .iter()
                .map(|&p| tosc::pipeline::score::turn(&found.rotation, p, true))
                .collect();
            let e = dae.evaluate(&[again]).unwrap();
            let logit: f64 = e[0].mu.iter().map(|&m| 0.5 - f64::from(m)).sum();
            assert!(
                (logit - found.logit).abs() < 1e-3,
                "{id}: {logit} vs {}",
                found.logit
            );
        }
    }
    println!(
        "| object | pose | plausibility as it lies | in the found frame | up off by | basis |"
    );
    println!("| --- | --- | --- | --- | --- | --- |");
    for r in &rows {
        println!("{r}");
    }
    println!("plausible: {plausible} of {total} in the found frame, {as_given} as they lie");
    // Measured at the shipped DAE (assets/models/dae.md, retrained with the YCB train
    // split): 54 of 54 in the found frame (the procedural-only model: 32), 29 as they lie
    // (it: 3); the lowest, the skillet lid, at 0.63-0.69. How plausible a shape looks as
    // it lies is the model's business (a box or a lemon looks alike in many poses) and is
    // only printed.
    assert!(
        plausible >= 51,
        "{plausible} of {total} plausible in the found frame"
    );
}
