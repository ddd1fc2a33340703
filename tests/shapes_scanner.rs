//! Procedural objects (watertight labelled parts, sizes, seeds), the task lexicon, and the
//! virtual scanner (reproducibility, visibility, noise, occlusion, labels).
#![allow(
    clippy::unwrap_used,
    reason = "in test helpers a failed unwrap is a failed test"
)]

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use glam::Vec3;
use parry3d::query::PointQuery;
use tosc::cloud::{PointCloud, TriMesh};
use tosc::geom::camera::{Camera, Intrinsics};
use tosc::geom::depth::{mesh_shape, render_mesh};
use tosc::shapes::build::{Edges, rounded_box};
use tosc::shapes::{
    Category, Intent, ScanError, ScanParams, ShapeParams, Viewpoints, generate, scan, task_parts,
    write_scan,
};

// ---------------------------------------------------------------------------------------
// Helpers

fn object(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("assets/objects")
        .join(name)
}

/// Faces of part `label`, as a mesh sharing the vertex buffer.
fn part(mesh: &TriMesh, label: u32) -> TriMesh {
    let parts = mesh.face_parts.as_ref().unwrap();
    TriMesh {
        vertices: mesh.vertices.clone(),
        faces: mesh
            .faces
            .iter()
            .zip(parts)
            .filter(|(_, p)| **p == label)
            .map(|(f, _)| *f)
            .collect(),
        ..TriMesh::default()
    }
}

/// Bounds of part `label`'s vertices.
fn bounds_of(mesh: &TriMesh, label: u32) -> tosc::cloud::Bounds {
    let p = part(mesh, label);
    let v: Vec<[f32; 3]> = p
        .faces
        .iter()
        .flatten()
        .map(|&i| mesh.vertices[i as usize])
        .collect();
    tosc::cloud::Bounds::of(&v).unwrap()
}

/// Closed and consistently oriented: every directed edge once, its reverse once.
fn edge_defects(mesh: &TriMesh) -> usize {
    let mut edges: BTreeMap<(u32, u32), u32> = BTreeMap::new();
    for f in &mesh.faces {
        for k in 0..3 {
            *edges.entry((f[k], f[(k + 1) % 3])).or_default() += 1;
        }
    }
    edges
        .iter()
        .filter(|&(&(a, b), &c)| c != 1 || edges.get(&(b, a)) != Some(&1))
        .count()
}

/// Signed volume by the divergence theorem (positive for outward faces), m³.
fn volume(mesh: &TriMesh) -> f64 {
    mesh.faces
        .iter()
        .map(|f| {
            let [a, b, c] = f.map(|i| {
                let v = mesh.vertices[i as usize];
                glam::DVec3::new(v[0].into(), v[1].into(), v[2].into())
            });
            a.dot(b.cross(c)) / 6.0
        })
        .sum()
}

/// (min, max) of the largest bounding-box extent, metres, per category.
fn size_range(c: Category) -> (f32, f32) {
    match c {
        Category::Mug => (0.09, 0.14),
        Category::Cup => (0.08, 0.14),
        Category::Bowl => (0.11, 0.18),
        Category::Bottle => (0.16, 0.28),
        Category::CylinderBottle => (0.1, 0.22),
        Category::Knife => (0.19, 0.31),
        Category::Hammer => (0.25, 0.35),
        Category::Fryingpan => (0.33, 0.47),
        Category::Spatula => (0.2, 0.3),
        Category::TriggerSprayer => (0.22, 0.32),
        Category::Pen => (0.12, 0.16),
    }
}

fn part_fraction(cloud: &PointCloud, name: &str) -> f64 {
    let (values, names) = cloud.labels("part").unwrap();
    let label = names.iter().position(|n| n == name).unwrap() as u32;
    values.iter().filter(|&&v| v == label).count() as f64 / values.len() as f64
}

fn one_view(dir: [f32; 3]) -> ScanParams {
    ScanParams {
        viewpoints: Viewpoints::Directions(vec![dir]),
        ..ScanParams::default()
    }
}

// ---------------------------------------------------------------------------------------
// Procedural objects

#[test]
fn every_category_is_watertight_labelled_outward_and_sized() {
    for c in Category::ALL {
        for seed in 0..6 {
            let obj = generate(c, seed);
            let mesh = &obj.mesh;
            assert_eq!(obj.category, c);
            assert_eq!(mesh.part_names, c.parts(), "{c}");
            let parts = mesh.face_parts.as_ref().expect("labelled");
            assert_eq!(parts.len(), mesh.faces.len());
            assert!(mesh.vertices.iter().flatten().all(|x| x.is_finite()));
            for f in &mesh.faces {
                assert!(
                    f[0] != f[1] && f[1] != f[2] && f[0] != f[2],
                    "{c} {seed}: repeated index"
                );
                assert!(
                    mesh.face_area(f) > 1e-10,
                    "{c} {seed}: degenerate face {f:?}"
                );
            }
            for (label, name) in c.parts().iter().enumerate() {
                let p = part(mesh, label as u32);
                assert!(!p.faces.is_empty(), "{c} {seed}: part {name} missing");
                assert!(p.area() > 1e-5, "{c} {seed}: part {name} has no area");
                assert_eq!(edge_defects(&p), 0, "{c} {seed}: part {name} is not closed");
                assert!(volume(&p) > 1e-8, "{c} {seed}: part {name} is not outward");
            }
            let b = mesh.bounds().unwrap();
            assert!(Vec3::from(b.center()).length() < 1e-5, "{c}: not centred");
            let e = b.extent();
            let (lo, hi) = size_range(c);
            let largest = e[0].max(e[1]).max(e[2]);
            assert!(
                (lo..=hi).contains(&largest),
                "{c} {seed}: {largest} m outside {lo}..{hi}"
            );
            assert!(e.iter().all(|&x| x > 0.008), "{c} {seed}: flat {e:?}");
        }
    }
}

#[test]
fn sampled_parameters_always_build_closed_parts() {
    // `generate` relies on every sampled parameter set being valid: try many seeds.
    for c in Category::ALL {
        for seed in 100..150 {
            let mesh = ShapeParams::sample(c, seed)
                .build()
                .unwrap_or_else(|e| panic!("{c} {seed}: {e}"));
            for label in 0..c.parts().len() as u32 {
                let p = part(&mesh, label);
                assert!(
                    edge_defects(&p) == 0 && volume(&p) > 0.0,
                    "{c} {seed}: part {label}"
                );
            }
        }
    }
}

#[test]
fn upright_objects_stand_along_y() {
    for c in [
        Category::Mug,
        Category::Cup,
        Category::Bottle,
        Category::CylinderBottle,
        Category::TriggerSprayer,
        Category::Hammer,
    ] {
        let e = generate(c, 11).mesh.bounds().unwrap().extent();
        assert!(e[1] > e[2], "{c}: {e:?}");
    }
    // The bottle's cap is on top, the mug's handle on +x.
    let bottle = generate(Category::Bottle, 2).mesh;
    let cap = part(&bottle, 2);
    let cap_y = cap
        .faces
        .iter()
        .flatten()
        .map(|&i| bottle.vertices[i as usize][1])
        .fold(f32::MIN, f32::max);
    assert!((cap_y - bottle.bounds().unwrap().max[1]).abs() < 1e-6);
    let mug = generate(Category::Mug, 2).mesh;
    let handle = part(&mug, 1);
    let handle_x = handle
        .faces
        .iter()
        .flatten()
        .map(|&i| mug.vertices[i as usize][0])
        .fold(f32::MIN, f32::max);
    assert!((handle_x - mug.bounds().unwrap().max[0]).abs() < 1e-6);
}

#[test]
fn seeds_change_the_shape_and_repeat_it() {
    for c in Category::ALL {
        let a = generate(c, 1);
        assert_eq!(a, generate(c, 1), "{c}: not deterministic");
        assert_ne!(
            a.mesh.vertices,
            generate(c, 2).mesh.vertices,
            "{c}: seed ignored"
        );
        // The parameters round-trip through JSON and rebuild the same mesh.
        let json = serde_json::to_string(&a.params).unwrap();
        assert!(json.contains(&format!("\"category\":\"{c}\"")), "{json}");
        let back: ShapeParams = serde_json::from_str(&json).unwrap();
        assert_eq!(back.build().unwrap(), a.mesh);
    }
}

#[test]
fn category_names_parse_and_print() {
    for c in Category::ALL {
        assert_eq!(c.to_string().parse::<Category>().unwrap(), c);
        assert_eq!(serde_json::to_string(&c).unwrap(), format!("\"{c}\""));
    }
    assert_eq!(
        "Trigger Sprayer".parse::<Category>().unwrap(),
        Category::TriggerSprayer
    );
    assert_eq!(
        "frying_pan".parse::<Category>().unwrap(),
        Category::Fryingpan
    );
    assert!("teapot".parse::<Category>().is_err());
}

#[test]
fn invalid_parameters_are_errors_not_panics() {
    let ShapeParams::Mug(mut p) = ShapeParams::sample(Category::Mug, 0) else {
        unreachable!()
    };
    p.wall = p.radius_bottom;
    assert!(ShapeParams::Mug(p.clone()).build().is_err());
    p.wall = f32::NAN;
    assert!(ShapeParams::Mug(p).build().is_err());
    let ShapeParams::Knife(mut k) = ShapeParams::sample(Category::Knife, 0) else {
        unreachable!()
    };
    k.blade_thickness = k.handle_thickness;
    assert!(ShapeParams::Knife(k).build().is_err());
}

#[test]
fn mug_handle_ends_stay_in_the_wall() {
    // Known answer: every handle vertex lies outside the cavity (inner radius at its
    // height), so the handle's capped ends are buried in the wall, not in the drink.
    for seed in 0..8 {
        let obj = generate(Category::Mug, seed);
        let ShapeParams::Mug(p) = &obj.params else {
            unreachable!()
        };
        let body = bounds_of(&obj.mesh, 0);
        let (ax, az, y0) = (body.center()[0], body.center()[2], body.min[1]);
        let r_out =
            |y: f32| p.radius_bottom + (p.radius_top - p.radius_bottom) * (y - y0) / p.height;
        let handle = part(&obj.mesh, 1);
        for &i in handle.faces.iter().flatten() {
            let v = obj.mesh.vertices[i as usize];
            let r = (v[0] - ax).hypot(v[2] - az);
            assert!(
                r > r_out(v[1]) - p.wall + 1e-4,
                "seed {seed}: {v:?} in the cavity"
            );
        }
    }
}

#[test]
fn complete_clouds_have_no_buried_points() {
    use tosc::shapes::surface::sample_outer_surface;
    // Pen: the barrel's front runs inside the cap; no barrel sample may lie there.
    let pen = generate(Category::Pen, 2).mesh;
    let cap_start = bounds_of(&pen, 1).min[0];
    let barrel_under_cap = |c: &PointCloud| {
        let (values, _) = c.labels("part").unwrap();
        c.positions
            .iter()
            .zip(values)
            .filter(|(p, v)| **v == 0 && p[0] > cap_start + 1e-3)
            .count()
    };
    let cloud = sample_outer_surface(&pen, 4000, 1).unwrap();
    assert_eq!(cloud.len(), 4000);
    assert_eq!(barrel_under_cap(&cloud), 0);
    // Plain sampling does put them there (so the test can fail).
    assert!(barrel_under_cap(&tosc::geom::sampling::sample_mesh(&pen, 4000, 1).unwrap()) > 100);
    // Knife: no blade sample inside the handle (its tang).
    let knife = generate(Category::Knife, 3).mesh;
    let h = bounds_of(&knife, 1);
    let cloud = sample_outer_surface(&knife, 4000, 1).unwrap();
    let (values, _) = cloud.labels("part").unwrap();
    let inside = |p: &[f32; 3]| (0..3).all(|k| p[k] > h.min[k] + 5e-4 && p[k] < h.max[k] - 5e-4);
    assert_eq!(
        cloud
            .positions
            .iter()
            .zip(values)
            .filter(|(p, v)| **v == 0 && inside(p))
            .count(),
        0
    );
    // A mug's cavity is surface, not buried: inner-wall and inner-bottom samples remain
    // (points nearer the axis than mid-wall, above the base).
    let obj = generate(Category::Mug, 0);
    let ShapeParams::Mug(p) = &obj.params else {
        unreachable!()
    };
    let cloud = sample_outer_surface(&obj.mesh, 4000, 1).unwrap();
    let body = bounds_of(&obj.mesh, 0);
    let (ax, az, y0) = (body.center()[0], body.center()[2], body.min[1]);
    let r_out = |y: f32| p.radius_bottom + (p.radius_top - p.radius_bottom) * (y - y0) / p.height;
    let inner = cloud
        .positions
        .iter()
        .filter(|v| (v[0] - ax).hypot(v[2] - az) < r_out(v[1]) - p.wall / 2.0 && v[1] > y0 + 1e-3)
        .count();
    // The cavity is about 40 % of the mug's area.
    assert!(inner > 1200, "{inner}");
    // Without parts: plain area sampling.
    let can = tosc::cloud::io::read_mesh(&object("robosuite_can.stl")).unwrap();
    assert_eq!(
        sample_outer_surface(&can, 500, 4).unwrap(),
        tosc::geom::sampling::sample_mesh(&can, 500, 4).unwrap()
    );
}

// ---------------------------------------------------------------------------------------
// Task lexicon

/// Task sentences and what they must give: intent and parts.
const TASKS: &[(Category, &str, Intent, &[&str])] = &[
    (
        Category::Mug,
        "I am drinking coffee",
        Intent::Use,
        &["handle"],
    ),
    (
        Category::Mug,
        "hold the mug by its body",
        Intent::Hold,
        &["body"],
    ),
    (
        Category::Mug,
        "hand the mug over to him",
        Intent::HandOver,
        &["body"],
    ),
    (
        Category::Mug,
        "pick the mug up and drink",
        Intent::Use,
        &["handle"],
    ),
    (Category::Knife, "slicing bread", Intent::Use, &["handle"]),
    (
        Category::Knife,
        "Cut the apple with the blade",
        Intent::Use,
        &["handle"],
    ),
    (
        Category::Knife,
        "give the knife to a friend",
        Intent::HandOver,
        &["blade"],
    ),
    (
        Category::Knife,
        "lift the knife and pass it to her",
        Intent::HandOver,
        &["blade"],
    ),
    (
        Category::Hammer,
        "hammer a nail into the wall",
        Intent::Use,
        &["handle"],
    ),
    (
        Category::Hammer,
        "hold the hammer",
        Intent::Hold,
        &["handle"],
    ),
    (
        Category::Hammer,
        "hand the hammer over",
        Intent::HandOver,
        &["head"],
    ),
    (Category::Bottle, "open the bottle", Intent::Use, &["cap"]),
    (
        Category::Bottle,
        "pick up the bottle",
        Intent::LiftUp,
        &["body", "neck"],
    ),
    (
        Category::Bottle,
        "grab the bottle at the neck",
        Intent::Hold,
        &["neck"],
    ),
    (
        Category::CylinderBottle,
        "unscrew the lid",
        Intent::Use,
        &["cap"],
    ),
    (
        Category::TriggerSprayer,
        "spray the plants",
        Intent::Use,
        &["head", "trigger"],
    ),
    (
        Category::TriggerSprayer,
        "lift the sprayer",
        Intent::LiftUp,
        &["body"],
    ),
    (Category::Pen, "writes a letter", Intent::Use, &["barrel"]),
    (Category::Pen, "pass me the pen", Intent::HandOver, &["cap"]),
    (Category::Fryingpan, "fry an egg", Intent::Use, &["handle"]),
    (
        Category::Spatula,
        "flipping pancakes",
        Intent::Use,
        &["handle"],
    ),
    (Category::Bowl, "scoop some soup", Intent::Use, &["body"]),
    (Category::Cup, "carry the cup", Intent::LiftUp, &["body"]),
];

#[test]
fn lexicon_maps_tasks_to_parts() {
    let t = task_parts(Category::Mug, "Pour water from the mug");
    assert_eq!(
        (t.intent, t.parts.as_slice(), t.fallback),
        (Intent::Use, &["handle".to_owned()][..], false)
    );
    assert_eq!(t.matched, ["pour"]);
    for &(c, text, intent, parts) in TASKS {
        let t = task_parts(c, text);
        assert_eq!(t.intent, intent, "{c}: {text:?} -> {t:?}");
        assert_eq!(t.parts, parts, "{c}: {text:?} -> {t:?}");
        assert!(!t.fallback && !t.matched.is_empty(), "{c}: {text:?}");
    }
}

#[test]
fn unmatched_text_falls_back_with_the_flag() {
    // "us" is not "use"; nothing else matches, so the use parts come back flagged.
    let t = task_parts(Category::Knife, "show us the kitchen");
    assert!(t.fallback && t.matched.is_empty());
    assert_eq!(
        (t.intent, t.parts.as_slice()),
        (Intent::Use, &["handle".to_owned()][..])
    );
    let t = task_parts(Category::Mug, "");
    assert!(t.fallback);
    assert_eq!(t.parts, ["handle"]);
}

// ---------------------------------------------------------------------------------------
// Scanner

#[test]
fn scans_are_reproducible_by_seed() {
    let mug = generate(Category::Mug, 3).mesh;
    let params = ScanParams {
        views: 3,
        seed: 7,
        dropout: 0.05,
        ..ScanParams::default()
    };
    let a = scan(&mug, &params).unwrap();
    let b = scan(&mug, &params).unwrap();
    assert_eq!(a.len(), 3);
    for (x, y) in a.iter().zip(&b) {
        // Bit-identical: compare the bits, not the values.
        let bits = |c: &PointCloud| {
            c.positions
                .iter()
                .flatten()
                .map(|v| v.to_bits())
                .collect::<Vec<_>>()
        };
        assert_eq!(bits(&x.partial), bits(&y.partial));
        assert_eq!(x.partial.attributes, y.partial.attributes);
        assert_eq!(x.depth, y.depth);
        assert_eq!(x.partial.len(), 2048);
        assert_eq!(x.complete.len(), 16384);
    }
    // Views differ from each other, and another seed gives other views.
    assert_ne!(a[0].camera, a[1].camera);
    let c = scan(
        &mug,
        &ScanParams {
            seed: 8,
            ..params.clone()
        },
    )
    .unwrap();
    assert_ne!(a[0].camera, c[0].camera);
    assert_ne!(a[0].partial.positions, c[0].partial.positions);
    // Adding views keeps the first ones (one random stream per view).
    let more = scan(&mug, &ScanParams { views: 4, ..params }).unwrap();
    assert_eq!(more[2].partial, a[2].partial);
}

#[test]
fn viewpoints_follow_their_distribution() {
    let mug = generate(Category::Cup, 0).mesh;
    let params = ScanParams {
        views: 40,
        viewpoints: Viewpoints::Elevation {
            min_deg: 20.0,
            max_deg: 50.0,
        },
        n_points: 64,
        complete_points: 16,
        ..ScanParams::default()
    };
    for s in scan(&mug, &params).unwrap() {
        let eye = Vec3::from(s.camera.pose.position);
        assert!((eye.length() - 0.5).abs() < 1e-4);
        let elevation = (eye.y / eye.length()).asin().to_degrees();
        assert!((19.99..=50.01).contains(&elevation), "{elevation}");
        // The camera looks at the bounding-box centre (the origin).
        assert!((s.camera.pose.forward() + eye.normalize()).length() < 1e-5);
    }
}

#[test]
fn partial_clouds_miss_the_far_side() {
    let can = tosc::cloud::io::read_mesh(&object("robosuite_can.stl")).unwrap();
    let bottle = generate(Category::Bottle, 5).mesh;
    // The can's axis is z, the bottle's y. Views across the axis or along it: from an
    // oblique view a cylinder's end face is visible and does reach past the middle.
    for (mesh, dir) in [
        (&can, [1.0, 0.4, 0.0]),
        (&can, [0.0, 0.0, -1.0]),
        (&bottle, [-0.4, 0.0, 1.0]),
        (&bottle, [0.0, 1.0, 0.0]),
    ] {
        let d = Vec3::from(dir).normalize();
        let centre = Vec3::from(mesh.bounds().unwrap().center());
        let s = &scan(mesh, &one_view(dir)).unwrap()[0];
        let far = |c: &PointCloud, margin: f32| {
            c.positions
                .iter()
                .filter(|p| (Vec3::from(**p) - centre).dot(d) < -margin)
                .count() as f64
                / c.len() as f64
        };
        // Only grazing points near the silhouette (and noise) can stray past the middle.
        assert!(far(&s.partial, 0.003) < 0.01, "{}", far(&s.partial, 0.003));
        let f = far(&s.complete, 0.0);
        assert!((0.4..0.6).contains(&f), "{f}");
        // The can has no parts: no labels.
        assert_eq!(
            s.partial.labels("part").is_some(),
            mesh.face_parts.is_some()
        );
    }
}

#[test]
fn depth_noise_has_the_requested_magnitude() {
    // A plate seen face-on: depth noise is exactly the distance to its front face.
    let plate = rounded_box(Vec3::new(0.08, 0.06, 0.01), Edges::Sharp).unwrap();
    let sigma = 0.002;
    let noisy = ScanParams {
        noise_std: sigma,
        occlusion: 0.0,
        n_points: 0,
        ..one_view([0.0, 0.0, 1.0])
    };
    let s = &scan(&plate, &noisy).unwrap()[0];
    let shape = mesh_shape(&plate).unwrap();
    let dist: Vec<f64> = s
        .partial
        .positions
        .iter()
        .map(|p| {
            let q = Vec3::from(*p);
            f64::from(shape.project_local_point(q, false).point.distance(q))
        })
        .collect();
    let rms = (dist.iter().map(|d| d * d).sum::<f64>() / dist.len() as f64).sqrt();
    assert!(dist.len() > 5000);
    assert!((rms / f64::from(sigma) - 1.0).abs() < 0.05, "rms {rms}");

    // Against the same view without noise, per pixel: the depth moved by N(0, σ).
    let clean = &scan(
        &plate,
        &ScanParams {
            noise_std: 0.0,
            ..noisy.clone()
        },
    )
    .unwrap()[0];
    let diffs: Vec<f64> = s
        .depth
        .depth
        .iter()
        .zip(&clean.depth.depth)
        .filter(|(a, b)| **a > 0.0 && **b > 0.0)
        .map(|(a, b)| f64::from(a - b))
        .collect();
    let n = diffs.len() as f64;
    let mean = diffs.iter().sum::<f64>() / n;
    let std = (diffs.iter().map(|d| (d - mean).powi(2)).sum::<f64>() / n).sqrt();
    assert!(
        mean.abs() < 1e-4 && (std / f64::from(sigma) - 1.0).abs() < 0.05,
        "{mean} {std}"
    );

    // On a curved real object the distance to the surface is at most σ (the noise runs
    // along the rays, oblique to the surface) and not far below it.
    let can = tosc::cloud::io::read_mesh(&object("robosuite_can.stl")).unwrap();
    let s = &scan(
        &can,
        &ScanParams {
            noise_std: sigma,
            occlusion: 0.0,
            n_points: 0,
            ..one_view([1.0, 0.2, 0.3])
        },
    )
    .unwrap()[0];
    let shape = mesh_shape(&can).unwrap();
    let ms = s
        .partial
        .positions
        .iter()
        .map(|p| {
            let q = Vec3::from(*p);
            f64::from(
                shape
                    .project_local_point(q, false)
                    .point
                    .distance_squared(q),
            )
        })
        .sum::<f64>()
        / s.partial.len() as f64;
    let rms = ms.sqrt() / f64::from(sigma);
    assert!((0.6..1.05).contains(&rms), "{rms}");
}

#[test]
fn occlusion_hides_the_requested_fraction() {
    let obj = generate(Category::TriggerSprayer, 4).mesh;
    let base = ScanParams {
        noise_std: 0.0,
        occlusion: 0.0,
        n_points: 0,
        ..one_view([0.3, 0.2, 1.0])
    };
    let open = &scan(&obj, &base).unwrap()[0];
    for fraction in [0.1, 0.3, 0.6] {
        let s = &scan(
            &obj,
            &ScanParams {
                occlusion: fraction,
                ..base.clone()
            },
        )
        .unwrap()[0];
        assert_eq!(s.stats.visible, open.stats.visible);
        let hidden = 1.0 - s.partial.len() as f64 / open.partial.len() as f64;
        assert!(
            (hidden - f64::from(fraction)).abs() < 0.01,
            "{fraction}: {hidden}"
        );
        // Hidden pixels are a subset of the open view's, and form one blob: their
        // bounding box holds few of the pixels that stayed.
        let w = s.depth.width as usize;
        let gone: Vec<usize> = (0..s.depth.depth.len())
            .filter(|&i| open.depth.depth[i] > 0.0 && s.depth.depth[i] == 0.0)
            .collect();
        assert!(
            (0..s.depth.depth.len()).all(|i| s.depth.depth[i] == 0.0 || open.depth.depth[i] > 0.0)
        );
        let (x0, x1) = (
            gone.iter().map(|i| i % w).min().unwrap(),
            gone.iter().map(|i| i % w).max().unwrap(),
        );
        let (y0, y1) = (
            gone.iter().map(|i| i / w).min().unwrap(),
            gone.iter().map(|i| i / w).max().unwrap(),
        );
        let inside_kept = (0..s.depth.depth.len())
            .filter(|&i| {
                s.depth.depth[i] > 0.0
                    && (x0..=x1).contains(&(i % w))
                    && (y0..=y1).contains(&(i / w))
            })
            .count();
        assert!(
            inside_kept < gone.len(),
            "{fraction}: {inside_kept} kept inside the blob's box of {}",
            gone.len()
        );
    }
    // Dropout removes its share on top.
    let s = &scan(
        &obj,
        &ScanParams {
            dropout: 0.2,
            ..base
        },
    )
    .unwrap()[0];
    let kept = s.stats.valid as f64 / s.stats.visible as f64;
    assert!((kept - 0.8).abs() < 0.02, "{kept}");
}

#[test]
fn part_labels_are_carried_over() {
    let mug = generate(Category::Mug, 6).mesh;
    // The handle is on +x: seen from there it shows; from −x the body hides it.
    let side = &scan(&mug, &one_view([1.0, 0.2, 0.1])).unwrap()[0];
    let back = &scan(&mug, &one_view([-1.0, 0.2, 0.1])).unwrap()[0];
    assert!(part_fraction(&side.partial, "handle") > 0.05);
    assert!(part_fraction(&back.partial, "handle") < 0.005);
    // Points labelled handle lie where the handle is (outside the body's radius).
    let (values, _) = side.partial.labels("part").unwrap();
    let body_bounds = bounds_of(&mug, 0);
    let (axis_x, radius) = (body_bounds.center()[0], body_bounds.extent()[0] / 2.0);
    for (p, &v) in side.partial.positions.iter().zip(values) {
        if v == 1 {
            assert!(p[0] - axis_x > radius * 0.8, "{p:?}");
        }
    }
    // A knife from the side shows both its parts.
    let knife = generate(Category::Knife, 1).mesh;
    let s = &scan(&knife, &one_view([0.1, 0.3, 1.0])).unwrap()[0];
    assert!(part_fraction(&s.partial, "blade") > 0.2 && part_fraction(&s.partial, "handle") > 0.2);
}

#[test]
fn small_views_are_padded_and_bad_input_refused() {
    // A pen at 0.5 m covers fewer than 2048 pixels: all of them, plus duplicates.
    let pen = generate(Category::Pen, 0).mesh;
    let s = &scan(&pen, &one_view([0.0, 1.0, 0.2])).unwrap()[0];
    assert!(s.stats.valid < 2048);
    assert_eq!(s.partial.len(), 2048);
    let bad = |p: ScanParams| matches!(scan(&pen, &p), Err(ScanError::InvalidParameter { .. }));
    assert!(bad(ScanParams {
        occlusion: 1.0,
        ..ScanParams::default()
    }));
    assert!(bad(ScanParams {
        noise_std: -1.0,
        ..ScanParams::default()
    }));
    assert!(bad(ScanParams {
        views: 0,
        ..ScanParams::default()
    }));
    assert!(bad(one_view([0.0, 0.0, 0.0])));
    assert!(matches!(
        scan(&TriMesh::default(), &ScanParams::default()),
        Err(ScanError::Mesh(_))
    ));
    // Looking away from a far object sees nothing.
    let far = tosc::shapes::build::translated(&pen, Vec3::new(0.0, 0.0, 0.0));
    let s = scan(
        &far,
        &ScanParams {
            distance: 50.0,
            ..one_view([0.0, 0.0, 1.0])
        },
    );
    assert!(
        matches!(s, Err(ScanError::NothingVisible { view: 0 })),
        "{s:?}"
    );
}

#[test]
fn write_scan_writes_the_reference_files() {
    let mug = generate(Category::Mug, 0).mesh;
    let s = &scan(
        &mug,
        &ScanParams {
            views: 1,
            ..ScanParams::default()
        },
    )
    .unwrap()[0];
    let dir = tempfile::tempdir().unwrap();
    write_scan(dir.path(), s).unwrap();
    let meta: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.path().join("scan.json")).unwrap())
            .unwrap();
    assert_eq!(meta["view_index"], 0);
    assert_eq!(meta["stats"]["valid"], s.stats.valid);
    // Gravity's up for `tosc grasp --sensor` (the object frame's +y).
    assert_eq!(
        tosc::geom::camera::sensor_up(&meta).unwrap(),
        [0.0, 1.0, 0.0]
    );
    let partial = tosc::cloud::io::read_cloud(&dir.path().join("partial_point_cloud.ply")).unwrap();
    assert_eq!(partial.positions, s.partial.positions);
    assert_eq!(
        partial.labels("part").map(|l| l.0),
        s.partial.labels("part").map(|l| l.0)
    );
    let complete = tosc::cloud::io::read_cloud(&dir.path().join("complete.npy")).unwrap();
    assert_eq!(complete.positions, s.complete.positions);
}

// ---------------------------------------------------------------------------------------
// Previews

/// Writes a PNG per category (three views, parts coloured, Lambert-shaded) into
/// `/tmp/tosc_shapes`, to look at: `cargo test --test shapes_scanner -- --ignored previews`.
#[test]
#[ignore = "writes preview images for a visual check"]
fn previews() {
    let dir = Path::new("/tmp/tosc_shapes");
    std::fs::create_dir_all(dir).unwrap();
    for c in Category::ALL {
        for seed in [0, 1] {
            let mesh = generate(c, seed).mesh;
            let img = preview(
                &mesh,
                &[
                    [0.35, 0.4, 1.0],
                    [1.0, 0.25, 0.15],
                    [0.15, 1.0, 0.35],
                    [-1.0, 0.3, -0.4],
                ],
            );
            save_rgb(&dir.join(format!("{c}_{seed}.png")), 4 * 300, 300, &img);
        }
    }
    // Scanned depth (noise, occlusion 25 %), near = bright, as the scanner returns it.
    for c in [Category::Mug, Category::TriggerSprayer] {
        let mesh = generate(c, 0).mesh;
        let params = ScanParams {
            occlusion: 0.25,
            ..one_view([0.6, 0.3, 1.0])
        };
        let d = &scan(&mesh, &params).unwrap()[0].depth;
        let (lo, hi) = d
            .depth
            .iter()
            .filter(|&&z| z > 0.0)
            .fold((f32::MAX, 0f32), |(a, b), &z| (a.min(z), b.max(z)));
        let rgb: Vec<u8> = d
            .depth
            .iter()
            .flat_map(|&z| {
                let g = if z > 0.0 {
                    (255.0 * (1.0 - 0.8 * (z - lo) / (hi - lo))) as u8
                } else {
                    0
                };
                [g, g, g]
            })
            .collect();
        save_rgb(
            &dir.join(format!("{c}_scan.png")),
            d.width as usize,
            d.height as usize,
            &rgb,
        );
    }
    let can = tosc::cloud::io::read_mesh(&object("robosuite_can.stl")).unwrap();
    let img = preview(
        &can,
        &[
            [0.35, 0.4, 1.0],
            [1.0, 0.25, 0.15],
            [0.15, 1.0, 0.35],
            [-1.0, 0.3, -0.4],
        ],
    );
    save_rgb(&dir.join("robosuite_can.png"), 4 * 300, 300, &img);
}

const PALETTE: [[f32; 3]; 6] = [
    [0.85, 0.85, 0.85],
    [0.9, 0.45, 0.2],
    [0.25, 0.55, 0.9],
    [0.3, 0.75, 0.35],
    [0.85, 0.3, 0.6],
    [0.9, 0.8, 0.2],
];

/// Views side by side, 300×300 each, camera framed on the object.
fn preview(mesh: &TriMesh, dirs: &[[f32; 3]]) -> Vec<u8> {
    let b = mesh.bounds().unwrap();
    let centre = Vec3::from(b.center());
    let dist = 1.3 * b.diagonal();
    let intr = Intrinsics::centered(300, 300, 300.0);
    let width = 300 * dirs.len();
    let mut img = vec![255u8; width * 300 * 3];
    for (k, d) in dirs.iter().enumerate() {
        let eye = centre + dist * Vec3::from(*d).normalize();
        let cam = Camera::looking_at(intr, eye.to_array(), centre.to_array());
        let depth = render_mesh(mesh, &cam).unwrap();
        let faces = depth.face.as_ref().unwrap();
        for y in 0..300u32 {
            for x in 0..300u32 {
                let i = (y * 300 + x) as usize;
                if depth.depth[i] <= 0.0 || faces[i] == u32::MAX {
                    continue;
                }
                let f = mesh.faces[faces[i] as usize];
                let [a, bb, c] = f.map(|v| Vec3::from(mesh.vertices[v as usize]));
                let n = (bb - a).cross(c - a).normalize_or_zero();
                let r = cam.pixel_ray(x, y);
                // Front faces light, back faces (inside views) darker and bluish.
                let front = n.dot(r) < 0.0;
                let shade = 0.25 + 0.75 * n.dot(r).abs();
                let part = mesh
                    .face_parts
                    .as_ref()
                    .map_or(0, |p| p[faces[i] as usize] as usize);
                let col = if front {
                    PALETTE[part % PALETTE.len()]
                } else {
                    [0.2, 0.2, 0.5]
                };
                let o = ((y as usize) * width + k * 300 + x as usize) * 3;
                for ch in 0..3 {
                    img[o + ch] = (255.0 * shade * col[ch]).clamp(0.0, 255.0) as u8;
                }
            }
        }
    }
    img
}

fn save_rgb(path: &Path, w: usize, h: usize, rgb: &[u8]) {
    let file = std::fs::File::create(path).unwrap();
    let mut enc = png::Encoder::new(std::io::BufWriter::new(file), w as u32, h as u32);
    enc.set_color(png::ColorType::Rgb);
    enc.set_depth(png::BitDepth::Eight);
    enc.write_header().unwrap().write_image_data(rgb).unwrap();
}
