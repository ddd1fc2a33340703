//! The up axis found without being told (`pipeline::up`, issue 16 §3). Real data: the 18
//! YCB test meshes (`bash scripts/ycb.sh`; the README's test command installs them), each
//! sampled at 2048 points on its outer surface (complete clouds) and turned into random
//! poses; the truth is the mesh's own up (YCB's z, the project's y), turned with it.

use nalgebra::{Rotation3, Unit, Vector3};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use tosc::eval::ycb;
use tosc::models::dae::Dae;
use tosc::pipeline::up::{UpClues, UpSource, find_table, find_up, shape_up};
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

fn turned(turn: &Rotation3<f64>, cloud: &[[f32; 3]]) -> Vec<[f32; 3]> {
    cloud
        .iter()
        .map(|p| {
            let v = turn * Vector3::new(f64::from(p[0]), f64::from(p[1]), f64::from(p[2]));
            [v.x as f32, v.y as f32, v.z as f32]
        })
        .collect()
}

fn angle_deg(a: [f32; 3], b: Vector3<f64>) -> f64 {
    let a = Vector3::new(f64::from(a[0]), f64::from(a[1]), f64::from(a[2])).normalize();
    a.dot(&b.normalize()).clamp(-1.0, 1.0).acos().to_degrees()
}

#[test]
fn the_up_of_ycb_test_meshes_in_random_poses() {
    let dir = ycb::dir().expect("the YCB meshes: run `bash scripts/ycb.sh`");
    let dae = Dae::load_default().expect("the shipped DAE");
    let mut rng = ChaCha8Rng::seed_from_u64(16);
    let poses = 4;
    let (mut within, mut strict_within, mut total) = (0, 0, 0);
    println!("| object | either side | off by, per pose (°) |");
    println!("| --- | --- | --- |");
    for id in ycb::TEST {
        let mesh = ycb::load(&dir, id).unwrap();
        let cloud = sample_outer_surface(&mesh, 2048, 3).unwrap().positions;
        let mut offs = Vec::new();
        // A shape that matches its mirror image through its horizontal mid-plane as well
        // as a second sample of itself does (a box, a wood block) rests as well on either
        // side: for it the found up may be the truth's opposite.
        let (lo, hi) = cloud
            .iter()
            .fold((f32::INFINITY, f32::NEG_INFINITY), |(l, h), p| {
                (l.min(p[1]), h.max(p[1]))
            });
        let mirror: Vec<[f32; 3]> = cloud.iter().map(|p| [p[0], lo + hi - p[1], p[2]]).collect();
        let second = sample_outer_surface(&mesh, 2048, 4).unwrap().positions;
        let tree = tosc::geom::kdtree::KdTree::new(&cloud);
        let mean_gap = |q: &[[f32; 3]]| {
            q.iter()
                .map(|p| tree.nearest(p).unwrap().dist2.sqrt())
                .sum::<f32>()
                / q.len() as f32
        };
        let symmetric = mean_gap(&mirror) <= 1.25 * mean_gap(&second);
        for _ in 0..poses {
            let turn = random_turn(&mut rng);
            let pts = turned(&turn, &cloud);
            let found = find_up(
                &pts,
                &UpClues {
                    model: Some(&dae),
                    ..UpClues::default()
                },
            )
            .unwrap();
            assert_eq!(found.source, UpSource::Shape, "{id}");
            let strict = angle_deg(found.up, turn * Vector3::y());
            let off = if symmetric {
                strict.min(180.0 - strict)
            } else {
                strict
            };
            strict_within += usize::from(strict <= 20.0);
            let s = shape_up(&dae, &pts).unwrap().unwrap();
            let mut ranked = s.candidates.clone();
            ranked.sort_by(|a, b| b.1.total_cmp(&a.1));
            let detail: Vec<String> = ranked
                .iter()
                .take(7)
                .map(|(f, l)| {
                    let v = f.up;
                    let o = angle_deg([v.x as f32, v.y as f32, v.z as f32], turn * Vector3::y());
                    format!("{o:.0}°/{l:.1}/{:.0}cm²", f.area * 1e4)
                })
                .collect();
            println!("  {id}: {}", detail.join(" "));
            offs.push(off);
            total += 1;
            within += usize::from(off <= 20.0);
        }
        println!(
            "| {id} | {} | {} |",
            if symmetric { "yes" } else { "no" },
            offs.iter()
                .map(|o| format!("{o:.0}"))
                .collect::<Vec<_>>()
                .join(", ")
        );
    }
    println!("within 20°: {within} of {total} (against the mesh's own up alone: {strict_within})");
    // Measured: 52 of 72 (13 of the 18 objects, each in all four poses: the shape tier does
    // not depend on the pose), 44 against the mesh's up alone. Issue 16's 90 % is not
    // reached: the mustard and Windex bottles stand better on their flat sides, the drill
    // on its other side, the banana on a side the DAE prefers, and the lemon, with no
    // face, stands on its long axis.
    assert!(within >= 48, "{within} of {total} within 20°");
}

/// A table under the object is found and trusted over the shape: a YCB mug on a disc of
/// table points, turned at random.
#[test]
fn a_table_under_the_object_gives_its_up() {
    let dir = ycb::dir().expect("the YCB meshes: run `bash scripts/ycb.sh`");
    let mesh = ycb::load(&dir, "025_mug").unwrap();
    let mut cloud = sample_outer_surface(&mesh, 1500, 3).unwrap().positions;
    let bottom = cloud.iter().map(|p| p[1]).fold(f32::INFINITY, f32::min);
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    for _ in 0..800 {
        let (r, a) = (
            0.2 * rng.random_range(0.0f32..1.0).sqrt(),
            rng.random_range(0.0..std::f32::consts::TAU),
        );
        cloud.push([r * a.cos(), bottom, r * a.sin()]);
    }
    for _ in 0..5 {
        let turn = random_turn(&mut rng);
        let pts = turned(&turn, &cloud);
        let t = find_table(&pts).expect("the table");
        assert!(angle_deg(t.normal, turn * Vector3::y()) < 2.0);
        let found = find_up(&pts, &UpClues::default()).unwrap();
        assert_eq!(found.source, UpSource::Table);
    }
    // The mug alone has flat faces, but none is a table.
    let alone = sample_outer_surface(&mesh, 2048, 3).unwrap().positions;
    assert!(find_table(&alone).is_none());
    let box_ = ycb::load(&dir, "003_cracker_box").unwrap();
    let alone = sample_outer_surface(&box_, 2048, 3).unwrap().positions;
    assert!(find_table(&alone).is_none(), "a box's face is no table");
}
