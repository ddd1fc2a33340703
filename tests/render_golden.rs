//! Offscreen renderer: golden images, agreement with `geom::camera` and `geom::depth`,
//! determinism, and `tosc render` end to end.
//!
//! Needs a GPU adapter; on a machine without a GPU a software one:
//! `apt-get install -y mesa-vulkan-drivers libvulkan1` (lavapipe) — and/or
//! `libegl1 libegl-mesa0 libgl1-mesa-dri` (llvmpipe through GL). Without any adapter the
//! tests fail with that message; they never skip.
//!
//! Golden PNGs live in `tests/golden/`; `UPDATE_SNAPSHOTS=1 cargo test --test
//! render_golden` rewrites them. A mismatch writes the new image and a diff beside the
//! test binary's temp folder and names them in the failure.

// Test helpers outside #[test] functions panic on failure by design.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::path::{Path, PathBuf};

use glam::Vec3;
use tosc::cloud::io::{Geometry, read_mesh};
use tosc::cloud::{Attribute, PointCloud};
use tosc::geom::camera::{Camera, Intrinsics};
use tosc::geom::sampling::sample_mesh;
use tosc::render::color::{ColorBy, ColorMap};
use tosc::render::legend::draw_legend;
use tosc::render::scene::{
    PointShading, PointSize, Points, SceneOptions, Shading, Style, compose, correspondences, frame,
    mesh_item, points_item,
};
use tosc::render::{CameraSpec, Edl, Image, Item, Offscreen, OrbitCamera, Preset, View};
use tosc::shapes::{Category, generate};

/// The golden-image tolerance, in one place: a pixel differs when any channel differs by
/// more than `channel`; an image fails when more than `max_share` of its pixels differ.
/// lavapipe (Vulkan) and llvmpipe (GL) of one Mesa agree to a handful of pixels (EDL's
/// log2 and pow round differently); the margin is for other Mesa versions, while a
/// recoloured or missing object, or a one-pixel shift of the mug golden (4 % of its pixels
/// differ), still fails.
struct Tolerance {
    channel: u8,
    max_share: f64,
}
const TOLERANCE: Tolerance = Tolerance {
    channel: 16,
    max_share: 0.005,
};

/// Golden size: small PNGs in the repository.
const W: u32 = 320;
const H: u32 = 240;

fn data(name: &str) -> PathBuf {
    Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/assets/objects")).join(name)
}

fn offscreen() -> Offscreen {
    match Offscreen::new() {
        Ok(o) => o,
        Err(e) => panic!("render tests need a GPU adapter: {e}"),
    }
}

fn render(items: &[Item], view: &View) -> Image {
    let mut off = offscreen();
    for item in items {
        off.add(item);
    }
    off.render(view).expect("render")
}

fn check_golden(name: &str, image: &Image) {
    let golden = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/golden")
        .join(format!("{name}.png"));
    if std::env::var_os("UPDATE_SNAPSHOTS").is_some_and(|v| v != "0") {
        image.write_png(&golden).expect("write golden");
        return;
    }
    let expected = Image::read_png(&golden).unwrap_or_else(|e| {
        panic!("{e}\n(run with UPDATE_SNAPSHOTS=1 to create the golden image)")
    });
    assert_eq!(
        (expected.width, expected.height),
        (image.width, image.height),
        "{name}: size differs from the golden image"
    );
    let mut diff = Image::filled(image.width, image.height, [255; 4]);
    let mut differing = 0usize;
    for y in 0..image.height {
        for x in 0..image.width {
            let (a, b) = (image.pixel(x, y).unwrap(), expected.pixel(x, y).unwrap());
            let d = a.iter().zip(&b).map(|(p, q)| p.abs_diff(*q)).max().unwrap();
            if d > TOLERANCE.channel {
                differing += 1;
                diff.set_pixel(x, y, [255, 0, 0, 255]);
            }
        }
    }
    let share = differing as f64 / f64::from(image.width * image.height);
    if share > TOLERANCE.max_share {
        let out = Path::new(env!("CARGO_TARGET_TMPDIR")).join("golden");
        std::fs::create_dir_all(&out).unwrap();
        let (actual, diff_path) = (
            out.join(format!("{name}.png")),
            out.join(format!("{name}.diff.png")),
        );
        image.write_png(&actual).unwrap();
        diff.write_png(&diff_path).unwrap();
        panic!(
            "{name}: {differing} pixels ({:.3} %) differ by more than {} (allowed {:.2} %); new \
             image {}, diff {}; UPDATE_SNAPSHOTS=1 accepts it",
            100.0 * share,
            TOLERANCE.channel,
            100.0 * TOLERANCE.max_share,
            actual.display(),
            diff_path.display()
        );
    }
}

fn background_share(img: &Image, bg: [u8; 4]) -> f64 {
    let n = img.rgba.chunks_exact(4).filter(|p| *p == bg).count();
    n as f64 / f64::from(img.width * img.height)
}

#[test]
fn golden_real_mesh_smooth_with_grid() {
    let mesh = read_mesh(&data("pybullet_mug.obj")).unwrap();
    let geometries = [Geometry::Mesh(mesh)];
    let options = SceneOptions {
        grid: true,
        axes: true,
        ..SceneOptions::default()
    };
    let scene = compose(&geometries, &options).unwrap();
    let cam = CameraSpec::Preset(Preset::Iso).resolve(&scene.bounds.unwrap(), W, H);
    let img = render(&scene.items, &View::new(cam));
    // Shaded: the mesh shows many grey levels, not one flat colour.
    let mut greys: Vec<u8> = img
        .rgba
        .chunks_exact(4)
        .filter(|p| p[0] < 250 && p[0].abs_diff(p[2]) < 20)
        .map(|p| p[0])
        .collect();
    greys.sort_unstable();
    greys.dedup();
    assert!(greys.len() > 40, "only {} grey levels", greys.len());
    check_golden("mesh_mug_smooth_grid", &img);
}

#[test]
fn golden_cloud_100k_scalar_edl_legend() {
    let obj = generate(Category::TriggerSprayer, 0);
    let cloud = sample_mesh(&obj.mesh, 100_000, 1).unwrap();
    assert_eq!(cloud.len(), 100_000);
    let style = Style {
        color_by: ColorBy::Axis(1),
        map: ColorMap::Turbo,
        point_size: PointSize::Pixels(2.0),
        ..Style::default()
    };
    let styled = points_item(&cloud, &style).unwrap();
    let b = cloud.bounds().unwrap();
    let cam = OrbitCamera::preset(Preset::Iso, &b, W as f32 / H as f32).to_camera(W, H);
    let mut view = View::new(cam);
    view.edl = Some(Edl::default());
    let mut img = render(&[styled.item], &view);
    let flat = {
        let mut v = view;
        v.edl = None;
        let styled = points_item(&cloud, &style).unwrap();
        render(&[styled.item], &v)
    };
    // EDL darkens (never lightens) and leaves the background alone.
    let lum = |i: &Image| i.rgba.chunks_exact(4).map(|p| u64::from(p[1])).sum::<u64>();
    assert!(lum(&img) < lum(&flat));
    assert_eq!(
        background_share(&img, [255; 4]),
        background_share(&flat, [255; 4])
    );
    draw_legend(&mut img, styled.legend.as_ref().unwrap());
    check_golden("cloud_100k_height_turbo_edl", &img);
}

#[test]
fn golden_procedural_mug_by_part_label() {
    let obj = generate(Category::Mug, 0);
    let cloud = sample_mesh(&obj.mesh, 30_000, 0).unwrap();
    let (labels, names) = cloud.labels("part").unwrap();
    assert_eq!(names, ["body", "handle"]);
    let style = Style {
        color_by: ColorBy::Attribute("part".into()),
        point_size: PointSize::Pixels(2.5),
        ..Style::default()
    };
    let styled = points_item(&cloud, &style).unwrap();
    let cam = CameraSpec::Preset(Preset::Front).resolve(&cloud.bounds().unwrap(), W, H);
    let mut view = View::new(cam);
    view.edl = Some(Edl::default());
    let mut img = render(&[styled.item], &view);
    // Both part colours appear, the handle (label 1) on the +x side (right in the front
    // view) of the body.
    let body = tosc::render::color::label_color(0);
    let handle = tosc::render::color::label_color(1);
    let columns = |c: [u8; 3]| {
        let xs: Vec<u32> = (0..H)
            .flat_map(|y| (0..W).map(move |x| (x, y)))
            .filter(|&(x, y)| img.pixel(x, y).unwrap()[..3] == c)
            .map(|(x, _)| x)
            .collect();
        xs.iter().map(|&x| f64::from(x)).sum::<f64>() / xs.len().max(1) as f64
    };
    let handle_mean = columns(handle);
    assert!(handle_mean > columns(body) + 40.0);
    assert!(labels.contains(&1));
    draw_legend(&mut img, styled.legend.as_ref().unwrap());
    check_golden("mug_parts_labels_edl", &img);
}

#[test]
fn golden_overlay_translucent_mesh_mask_lines() {
    let obj = generate(Category::Hammer, 0);
    let mut cloud = sample_mesh(&obj.mesh, 8_000, 2).unwrap();
    let mask: Vec<bool> = cloud.positions.iter().map(|p| p[1] > 0.05).collect();
    cloud.attributes.insert("sel".into(), Attribute::Mask(mask));
    let b = cloud.bounds().unwrap();
    let points = points_item(
        &cloud,
        &Style {
            color_by: ColorBy::Attribute("sel".into()),
            point_size: PointSize::Metres(0.003),
            point_shading: PointShading::Sphere,
            ..Style::default()
        },
    )
    .unwrap();
    // The same hammer shifted and flat-shaded by part, translucent over the cloud.
    let shift = 0.07;
    let mut shifted = obj.mesh.clone();
    for v in &mut shifted.vertices {
        v[0] += shift;
    }
    let mesh = mesh_item(
        &shifted,
        &Style {
            color_by: ColorBy::Attribute("part".into()),
            shading: Shading::Flat,
            opacity: 0.5,
            ..Style::default()
        },
    )
    .unwrap();
    // Correspondences from every 250th point to its shifted copy, and a hand-like frame
    // beside the head.
    let from: Vec<[f32; 3]> = cloud.positions.iter().step_by(250).copied().collect();
    let to: Vec<[f32; 3]> = from.iter().map(|p| [p[0] + shift, p[1], p[2]]).collect();
    let lines = correspondences(&from, &to, [30, 30, 30, 255], 1.5).unwrap();
    let pose = tosc::geom::camera::Pose::look_at(
        [-0.05, b.max[1], 0.03],
        [0.0, 0.05, 0.0],
        [0.0, 1.0, 0.0],
    );
    let hand_frame = frame(&pose, 0.03, 3.0);
    let items = [
        points.item,
        Item::Lines(lines),
        Item::Lines(hand_frame),
        mesh.item,
    ];
    let grown = items
        .iter()
        .fold(None, |acc, i| tosc::render::scene::union(acc, i.bounds()))
        .unwrap();
    let cam = OrbitCamera::preset(Preset::Front, &grown, W as f32 / H as f32).to_camera(W, H);
    let img = render(&items, &View::new(cam));
    // Both mask colours are present, lit (sphere shading scales them).
    let count = |f: &dyn Fn(&[u8]) -> bool| img.rgba.chunks_exact(4).filter(|p| f(p)).count();
    let orange = count(&|p| {
        let [r, g, b] = [p[0], p[1], p[2]].map(i32::from);
        r > 120 && r > g + 40 && g > b + 40
    });
    let grey =
        count(&|p| p[0] > 60 && p[0] < 230 && p[0].abs_diff(p[1]) < 4 && p[1].abs_diff(p[2]) < 4);
    assert!(orange > 200 && grey > 200, "orange {orange}, grey {grey}");
    check_golden("overlay_mesh_mask_lines", &img);
}

/// Distinct, exactly representable colours for isolated splats.
fn marker_color(i: usize) -> [u8; 4] {
    [40 + 20 * (i % 10) as u8, 200 - 15 * (i / 10) as u8, 90, 255]
}

#[test]
fn points_land_on_the_pixels_geom_camera_projects_them_to() {
    // Off-centre principal point and unequal focal lengths, so every intrinsic counts.
    let intr = Intrinsics {
        width: 320,
        height: 240,
        fx: 300.0,
        fy: 270.0,
        cx: 150.3,
        cy: 131.7,
    };
    let cam = Camera::looking_at(intr, [0.25, 0.18, 0.4], [0.0, 0.02, 0.0]);
    let mut positions = Vec::new();
    let mut expected = Vec::new();
    for i in 0..5 {
        for j in 0..4 {
            // A grid of points on a tilted plane through the target.
            let p = Vec3::new(
                -0.08 + 0.04 * i as f32,
                -0.06 + 0.04 * j as f32,
                0.02 * i as f32,
            );
            let (u, v, _) = cam.project(p).unwrap();
            positions.push(p.to_array());
            expected.push((u, v));
        }
    }
    let colors: Vec<[u8; 4]> = (0..positions.len()).map(marker_color).collect();
    let item = Item::Points(Points {
        positions,
        colors: colors.clone(),
        size: PointSize::Pixels(5.0),
        shading: PointShading::Flat,
    });
    let mut view = View::new(cam);
    view.background = [0, 0, 0, 255];
    let img = render(&[item], &view);
    for (i, &(u, v)) in expected.iter().enumerate() {
        let c = colors[i];
        let (mut sx, mut sy, mut n) = (0.0, 0.0, 0.0);
        for y in 0..img.height {
            for x in 0..img.width {
                if img.pixel(x, y) == Some(c) {
                    // Pixel centres at +½, the geom convention.
                    sx += f64::from(x) + 0.5;
                    sy += f64::from(y) + 0.5;
                    n += 1.0;
                }
            }
        }
        assert!(n >= 9.0, "point {i} at ({u}, {v}) covers {n} pixels");
        let (mu, mv) = (sx / n, sy / n);
        assert!(
            (mu - f64::from(u)).abs() < 0.35 && (mv - f64::from(v)).abs() < 0.35,
            "point {i}: rendered at ({mu:.2}, {mv:.2}), projected to ({u:.2}, {v:.2})"
        );
    }
}

#[test]
fn mesh_silhouette_matches_the_depth_stage() {
    let mesh = generate(Category::Mug, 3).mesh;
    let intr = Intrinsics::default();
    let cam = Camera::looking_at(intr, [0.12, 0.15, 0.25], [0.0, 0.0, 0.0]);
    let depth = tosc::geom::depth::render_mesh(&mesh, &cam).unwrap();
    let styled = mesh_item(&mesh, &Style::default()).unwrap();
    let mut view = View::new(cam);
    view.background = [0, 0, 0, 255];
    let img = render(&[styled.item], &view);
    let (mut both, mut either) = (0u32, 0u32);
    for y in 0..intr.height {
        for x in 0..intr.width {
            let a = depth.at(x, y) > 0.0;
            let b = img.pixel(x, y).unwrap() != [0, 0, 0, 255];
            both += u32::from(a && b);
            either += u32::from(a || b);
        }
    }
    let iou = f64::from(both) / f64::from(either);
    assert!(
        either > 5_000 && iou > 0.98,
        "silhouette IoU {iou:.4} over {either} px"
    );
}

#[test]
fn same_inputs_give_the_same_bytes() {
    let obj = generate(Category::Bowl, 1);
    let cloud = sample_mesh(&obj.mesh, 20_000, 0).unwrap();
    let scene = compose(
        &[Geometry::Mesh(obj.mesh.clone()), Geometry::Cloud(cloud)],
        &SceneOptions {
            grid: true,
            ..SceneOptions::default()
        },
    )
    .unwrap();
    let cam = CameraSpec::Preset(Preset::Side).resolve(&scene.bounds.unwrap(), W, H);
    let mut view = View::new(cam);
    view.edl = Some(Edl::default());
    let a = render(&scene.items, &view).encode_png().unwrap();
    let b = render(&scene.items, &view).encode_png().unwrap();
    assert!(a == b, "two renders of one scene differ");
}

#[test]
fn items_hide_move_and_recolour() {
    let cloud = PointCloud::from_positions(vec![[0.0, 0.0, 0.0]]);
    let styled = points_item(
        &cloud,
        &Style {
            color_by: ColorBy::Solid([10, 200, 30]),
            point_size: PointSize::Pixels(9.0),
            ..Style::default()
        },
    )
    .unwrap();
    let cam = Camera::looking_at(
        Intrinsics::centered(64, 48, 50.0),
        [0.0, 0.0, 1.0],
        [0.0; 3],
    );
    let mut view = View::new(cam);
    view.background = [0, 0, 0, 255];
    let mut off = offscreen();
    let id = off.add(&styled.item);
    let centre = |img: &Image| img.pixel(32, 24).unwrap();
    assert_eq!(centre(&off.render(&view).unwrap()), [10, 200, 30, 255]);
    assert!(
        off.renderer
            .set_point_colors(&off.gpu.queue, id, &[[200, 10, 10, 255]])
    );
    assert_eq!(centre(&off.render(&view).unwrap()), [200, 10, 10, 255]);
    // 0.1 m right at 1 m with f = 50 px is 5 px right.
    off.renderer
        .set_transform(id, glam::Mat4::from_translation(Vec3::new(0.1, 0.0, 0.0)));
    let moved = off.render(&view).unwrap();
    assert_eq!(moved.pixel(37, 24).unwrap(), [200, 10, 10, 255]);
    assert_eq!(moved.pixel(29, 24).unwrap(), [0, 0, 0, 255]);
    off.renderer.set_visible(id, false);
    let hidden = off.render(&view).unwrap();
    assert_eq!(background_share(&hidden, [0, 0, 0, 255]), 1.0);
    assert!(
        !off.renderer
            .set_point_colors(&off.gpu.queue, id, &[[0; 4]; 2])
    );
    // A zero-sized image is an error, not a panic.
    let mut bad = view;
    bad.camera.intrinsics.width = 0;
    assert!(off.render(&bad).unwrap_err().to_string().contains("0x48"));
}

#[test]
fn cli_render_writes_a_png_and_repeats_it_from_the_saved_camera() {
    use clap::Parser;
    let dir = tempfile::tempdir().unwrap();
    let cloud_path = dir.path().join("mug.ply");
    let obj = generate(Category::Mug, 0);
    let cloud = sample_mesh(&obj.mesh, 5_000, 0).unwrap();
    tosc::cloud::io::write_cloud(&cloud_path, &cloud).unwrap();
    let out1 = dir.path().join("a.png");
    let out2 = dir.path().join("b.png");
    let cam_json = dir.path().join("cam.json");
    let mesh = data("robosuite_bottle.stl");
    let run = |args: &[&str]| {
        let cli = tosc::cli::Cli::try_parse_from(args).unwrap();
        tosc::cli::run(cli).unwrap();
    };
    let s = |p: &Path| p.to_str().unwrap().to_owned();
    run(&[
        "tosc",
        "-q",
        "render",
        &s(&cloud_path),
        &s(&mesh),
        "--scale",
        "1",
        "--color-by",
        "y",
        "--camera",
        "top",
        "--size",
        "160x120",
        "--save-camera",
        &s(&cam_json),
        "-o",
        &s(&out1),
    ]);
    let img = Image::read_png(&out1).unwrap();
    assert_eq!((img.width, img.height), (160, 120));
    assert!(background_share(&img, [255; 4]) < 0.97);
    // The saved pinhole, without --size, repeats the picture exactly.
    run(&[
        "tosc",
        "-q",
        "render",
        &s(&cloud_path),
        &s(&mesh),
        "--color-by",
        "y",
        "--camera",
        &s(&cam_json),
        "-o",
        &s(&out2),
    ]);
    assert_eq!(std::fs::read(&out1).unwrap(), std::fs::read(&out2).unwrap());
    // A colouring the mesh cannot take names the problem.
    let cli = tosc::cli::Cli::try_parse_from([
        "tosc",
        "render",
        &s(&mesh),
        "--color-by",
        "curvature",
        "-o",
        &s(&out2),
    ])
    .unwrap();
    let err = format!("{:#}", tosc::cli::run(cli).unwrap_err());
    assert!(err.contains("curvature"), "{err}");
}

/// A batch's renderer draws frames without end in one process, so it leaves lavapipe
/// (which keeps memory after every frame of point splats) for GL where both exist, and
/// draws the same picture there. Elsewhere it is the one-off device.
#[test]
fn long_running_renders_leave_lavapipe_for_gl_and_draw_the_same() {
    use tosc::render::Gpu;
    let one = Gpu::headless().expect("a GPU adapter");
    let long = Gpu::headless_long_running().expect("a GPU adapter");
    let info = one.adapter.get_info();
    let lavapipe =
        info.backend == wgpu::Backend::Vulkan && info.device_type == wgpu::DeviceType::Cpu;
    if lavapipe && std::env::var_os("WGPU_BACKEND").is_none() {
        // scripts/test.sh installs llvmpipe's EGL beside lavapipe.
        assert_eq!(
            long.adapter.get_info().backend,
            wgpu::Backend::Gl,
            "{}",
            long.describe()
        );
    } else {
        assert_eq!(long.describe(), one.describe());
    }
    let obj = generate(Category::Mug, 2);
    let cloud = sample_mesh(&obj.mesh, 2048, 0).unwrap();
    let scene = compose(&[Geometry::Cloud(cloud)], &SceneOptions::default()).unwrap();
    let cam = CameraSpec::Preset(Preset::Iso).resolve(&scene.bounds.unwrap(), W, H);
    let mut view = View::new(cam);
    view.edl = Some(Edl::default());
    let draw = |gpu: Gpu| {
        let mut off = Offscreen::with_gpu(gpu).expect("pipelines");
        for item in &scene.items {
            off.add(item);
        }
        off.render(&view).expect("render")
    };
    let (a, b) = (draw(one), draw(long));
    let differing = a
        .rgba
        .chunks(4)
        .zip(b.rgba.chunks(4))
        .filter(|(p, q)| {
            p.iter()
                .zip(*q)
                .any(|(x, y)| x.abs_diff(*y) > TOLERANCE.channel)
        })
        .count();
    let share = differing as f64 / f64::from(W * H);
    assert!(
        share <= TOLERANCE.max_share,
        "{:.2} % of the pixels differ",
        100.0 * share
    );
    // Something was drawn: not all background.
    assert!(background_share(&a, view.background) < 0.99);
}

/// The level of detail (`Renderer::set_point_budget`) draws a stable subsample spread over
/// the whole cloud: a budget at or above the cloud's size draws every point (the same
/// bytes as none), a tenth of it every tenth point, the same ones each frame, covering the
/// same extent.
#[test]
fn a_point_budget_draws_a_stable_subsample_of_the_whole_cloud() {
    let obj = generate(Category::Bowl, 1);
    let cloud = sample_mesh(&obj.mesh, 20_000, 0).unwrap();
    let options = SceneOptions {
        style: Style {
            point_size: PointSize::Pixels(1.0),
            ..Style::default()
        },
        ..SceneOptions::default()
    };
    let scene = compose(&[Geometry::Cloud(cloud)], &options).unwrap();
    let cam = CameraSpec::Preset(Preset::Side).resolve(&scene.bounds.unwrap(), W, H);
    let view = View::new(cam);
    let mut off = offscreen();
    for item in &scene.items {
        off.add(item);
    }
    let full = off.render(&view).unwrap();
    off.renderer.set_point_budget(Some(20_000));
    assert_eq!(
        off.render(&view).unwrap(),
        full,
        "a budget the cloud fits draws it all"
    );
    assert_eq!(off.renderer.point_stride(), 1);
    off.renderer.set_point_budget(Some(2_000));
    let lod = off.render(&view).unwrap();
    assert_eq!(off.renderer.point_stride(), 10);
    assert_eq!(
        off.render(&view).unwrap(),
        lod,
        "the same subsample every frame"
    );
    let bg = view.background;
    let drawn = |img: &Image| {
        let pixels: Vec<(u32, u32)> = (0..img.height)
            .flat_map(|y| (0..img.width).map(move |x| (x, y)))
            .filter(|&(x, y)| img.pixel(x, y) != Some(bg))
            .collect();
        let (x0, x1) = pixels
            .iter()
            .fold((u32::MAX, 0), |(a, b), p| (a.min(p.0), b.max(p.0)));
        let (y0, y1) = pixels
            .iter()
            .fold((u32::MAX, 0), |(a, b), p| (a.min(p.1), b.max(p.1)));
        (pixels.len(), [x0, x1, y0, y1])
    };
    let ((n_full, box_full), (n_lod, box_lod)) = (drawn(&full), drawn(&lod));
    assert!(
        n_lod > 0 && 2 * n_lod < n_full,
        "{n_lod} of {n_full} pixels"
    );
    for (a, b) in box_full.iter().zip(box_lod) {
        assert!(
            a.abs_diff(b) <= W / 20,
            "extent {box_lod:?} against {box_full:?}"
        );
    }
    off.renderer.set_point_budget(None);
    assert_eq!(off.render(&view).unwrap(), full);
}
