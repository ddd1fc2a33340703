//! Snapshot tests of the inspector app, rendered by `egui_kittest` with wgpu on whatever
//! adapter the machine has (lavapipe/llvmpipe on CI, see scripts/test.sh), the custom 3D
//! paint callback included. `UPDATE_SNAPSHOTS=1 cargo test --test app_snapshots` rewrites
//! the PNGs in tests/snapshots/.

use egui::{Event, Modifiers, PointerButton, Pos2};
use egui_kittest::kittest::Queryable;
use egui_kittest::wgpu::{WgpuTestRenderer, create_render_state, default_wgpu_setup};
use egui_kittest::{Harness, SnapshotOptions};
use tosc::app::{AppState, Command, InspectorApp, Level, Reach, Tool};
use tosc::cloud::io::Geometry;

const BOTTLE: &str = concat!(
    env!("CARGO_MANIFEST_DIR"),
    "/assets/objects/robosuite_bottle.stl"
);

/// Window size of every snapshot, points (at 1 pixel per point).
const SIZE: [f32; 2] = [960.0, 640.0];

/// The tolerance of every snapshot, in one place: a pixel fails when its colour differs
/// by more than `THRESHOLD` (`egui_kittest`'s perceptual difference), and a snapshot fails
/// when more than `MAX_FAILED_PIXELS` pixels do. Small: software rasterisers differ a
/// little between versions at splat and glyph edges, nothing else should change.
const THRESHOLD: f32 = 1.0;
const MAX_FAILED_PIXELS: usize = 400;

fn options() -> SnapshotOptions {
    SnapshotOptions::new()
        .threshold(THRESHOLD)
        .max_failed_pixels(MAX_FAILED_PIXELS)
}

/// The app on a fresh wgpu device, its renderer in egui's callback resources, in a
/// harness of fixed size with the frame time hidden.
fn harness() -> Harness<'static, InspectorApp> {
    let rs = create_render_state(
        default_wgpu_setup(),
        eframe::egui_wgpu::RendererOptions::PREDICTABLE,
    );
    let mut app = InspectorApp::new(AppState::default(), Some(rs.clone()));
    app.set_deterministic(true);
    Harness::builder()
        .with_size(SIZE)
        .with_pixels_per_point(1.0)
        .renderer(WgpuTestRenderer::from_render_state(rs))
        .build_ui_state(|ui, app: &mut InspectorApp| app.ui(ui), app)
}

/// Applies queued commands, waits for their jobs, and lets the UI settle.
fn settle(h: &mut Harness<'_, InspectorApp>) {
    h.state_mut().apply_commands(true);
    h.run_steps(3);
    h.state_mut().apply_commands(true);
    h.run_steps(2);
}

/// The bundled bottle mesh, sampled into a cloud by the app, the mesh hidden.
fn bottle_cloud(h: &mut Harness<'_, InspectorApp>) {
    h.state_mut().push(Command::Open(vec![BOTTLE.into()]));
    settle(h);
    h.state_mut().state.sample_points = 8000;
    h.get_by_label("Sample to cloud").click();
    h.run_steps(1);
    settle(h);
    h.state_mut().push(Command::SetVisible(0, false));
    settle(h);
}

#[test]
fn cloud_loaded() {
    let mut h = harness();
    bottle_cloud(&mut h);
    let app = h.state();
    let layers: Vec<_> = app.layers().map(|l| l.name.clone()).collect();
    assert_eq!(
        layers,
        ["robosuite_bottle.stl", "robosuite_bottle (8000 pts)"]
    );
    assert_eq!(app.active_layer().unwrap().point_count(), 8000);
    assert!(
        app.log().iter().all(|e| e.level == Level::Info),
        "{:?}",
        app.log()
    );
    h.remove_cursor();
    h.run_steps(1);
    h.snapshot_options("cloud_loaded", &options());
}

/// Drags the brush across the middle of the viewport with real pointer events.
fn brush_stroke(h: &mut Harness<'_, InspectorApp>, from: Pos2, to: Pos2) {
    h.event(Event::PointerMoved(from));
    h.step();
    h.event(Event::PointerButton {
        pos: from,
        button: PointerButton::Primary,
        pressed: true,
        modifiers: Modifiers::NONE,
    });
    h.step();
    for k in 1..=10 {
        let p = from + (to - from) * (k as f32 / 10.0);
        h.event(Event::PointerMoved(p));
        h.step();
    }
    h.event(Event::PointerButton {
        pos: to,
        button: PointerButton::Primary,
        pressed: false,
        modifiers: Modifiers::NONE,
    });
    h.step();
    h.event(Event::PointerGone);
    h.run_steps(2);
}

#[test]
fn brush_selection() {
    let mut h = harness();
    bottle_cloud(&mut h);
    h.key_press(egui::Key::B);
    h.run_steps(1);
    assert_eq!(h.state().state.tool, Tool::Brush);
    // Across the viewport's middle (it spans x 250..960 beside the layer panel).
    brush_stroke(&mut h, Pos2::new(520.0, 300.0), Pos2::new(700.0, 300.0));
    let app = h.state();
    let n = app.selected_count();
    assert!(n > 50 && n < 4000, "{n} points selected");
    let layer = app.active_layer().unwrap();
    let Geometry::Cloud(cloud) = &layer.geometry else {
        panic!("the active layer is the cloud")
    };
    let mask = cloud
        .mask(tosc::app::selection::SELECTION_ATTRIBUTE)
        .unwrap();
    assert_eq!(mask.iter().filter(|&&m| m).count(), n);
    let front: Vec<bool> = mask.to_vec();
    h.remove_cursor();
    h.run_steps(1);
    h.snapshot_options("brush_selection", &options());

    // One undo removes the whole stroke; redo brings it back.
    h.key_press_modifiers(Modifiers::COMMAND, egui::Key::Z);
    h.run_steps(2);
    assert_eq!(h.state().selected_count(), 0);
    h.key_press_modifiers(Modifiers::COMMAND | Modifiers::SHIFT, egui::Key::Z);
    h.run_steps(2);
    assert_eq!(h.state().selected_count(), n);

    // The same stroke reaching through the cloud takes the far side too: a superset, and
    // clearly larger (the front-only default kept only what the eye sees).
    h.state_mut().push(Command::SetReach(Reach::Through));
    h.state_mut().push(Command::ClearSelection);
    h.run_steps(1);
    brush_stroke(&mut h, Pos2::new(520.0, 300.0), Pos2::new(700.0, 300.0));
    let through = h.state().selected_count();
    let Geometry::Cloud(cloud) = &h.state().active_layer().unwrap().geometry else {
        panic!("the active layer is the cloud")
    };
    let all = cloud
        .mask(tosc::app::selection::SELECTION_ATTRIBUTE)
        .unwrap();
    assert!(front.iter().zip(all).all(|(&f, &a)| !f || a));
    assert!(through * 10 > n * 13, "through {through}, front {n}");
}

#[test]
fn layer_panel() {
    let mut h = harness();
    // A procedural mug with part labels, as a cloud coloured by part, and the bottle mesh.
    let mug = tosc::shapes::generate(tosc::shapes::Category::Mug, 0).mesh;
    let cloud = tosc::geom::sampling::sample_mesh(&mug, 6000, 0).unwrap();
    h.state_mut()
        .add_geometry("mug (6000 pts)".to_owned(), Geometry::Cloud(cloud));
    h.state_mut().push(Command::Open(vec![BOTTLE.into()]));
    settle(&mut h);
    h.state_mut().push(Command::SetActive(0));
    h.state_mut().push(Command::SetVisible(1, false));
    h.state_mut().push(Command::FitView);
    settle(&mut h);
    let app = h.state();
    assert_eq!(
        app.layers().next().unwrap().color,
        tosc::app::ColorMode::Attribute("part".to_owned())
    );
    h.remove_cursor();
    h.run_steps(1);
    h.snapshot_options("layer_panel", &options());
}

#[test]
fn bad_file_is_reported() {
    let mut h = harness();
    // Declares 10 vertices but holds 2.
    let bytes = b"ply\nformat ascii 1.0\nelement vertex 10\nproperty float x\nproperty float y\nproperty float z\nend_header\n0 0 0\n1 1 1\n";
    h.state_mut().push(Command::OpenBytes {
        name: "broken.ply".to_owned(),
        bytes: tosc::app::inspector::bytes(bytes),
    });
    settle(&mut h);
    // One after the other, so the log's order (and the picture) is fixed.
    h.state_mut()
        .push(Command::Open(vec!["/nonexistent/missing.stl".into()]));
    settle(&mut h);
    let app = h.state();
    assert_eq!(app.layers().count(), 0);
    let errors: Vec<&str> = app
        .log()
        .iter()
        .filter(|e| e.level == Level::Error)
        .map(|e| e.text.as_str())
        .collect();
    assert_eq!(errors.len(), 2, "{errors:?}");
    assert!(
        errors.iter().any(|e| e.contains("broken.ply")),
        "{errors:?}"
    );
    assert!(
        errors.iter().any(|e| e.contains("missing.stl")),
        "{errors:?}"
    );
    h.remove_cursor();
    h.run_steps(1);
    h.snapshot_options("bad_file", &options());
}

#[test]
fn screenshot_view_and_selection_files() {
    let mut h = harness();
    bottle_cloud(&mut h);
    let dir = tempfile::tempdir().unwrap();
    // A box selection through the command interface, then saved with the cloud.
    let (w, hgt) = (400, 300);
    let camera = h.state().camera().to_camera(w, hgt);
    h.state_mut().push(Command::Select {
        region: tosc::app::selection::Region::Rect {
            a: [150.0, 100.0],
            b: [250.0, 200.0],
        },
        op: tosc::app::selection::Op::Add,
        camera,
    });
    let cloud_path = dir.path().join("bottle.selection.ply");
    let shot = dir.path().join("shot.png");
    let view = dir.path().join("bottle.view.json");
    h.state_mut().push(Command::SaveCloud(cloud_path.clone()));
    h.state_mut().push(Command::SaveScreenshot(shot.clone()));
    h.state_mut().push(Command::SaveView(view.clone()));
    settle(&mut h);
    let n = h.state().selected_count();
    assert!(n > 0);
    let errors: Vec<_> = h
        .state()
        .log()
        .iter()
        .filter(|e| e.level != Level::Info)
        .collect();
    assert!(errors.is_empty(), "{errors:?}");

    let saved = tosc::cloud::io::read_cloud(&cloud_path).unwrap();
    let mask = saved
        .mask(tosc::app::selection::SELECTION_ATTRIBUTE)
        .unwrap();
    assert_eq!(mask.iter().filter(|&&m| m).count(), n);

    let img = tosc::render::Image::read_png(&shot).unwrap();
    let (vw, vh) = (img.width, img.height);
    assert!(vw > 400 && vh > 300, "{vw}x{vh}");
    // Something was drawn: not every pixel is the background.
    let first = img.pixel(0, 0).unwrap();
    assert!((0..vw).any(|x| img.pixel(x, vh / 2) != Some(first)));

    // The view round-trips: move the camera, load the file, it is back.
    let before = *h.state().camera();
    h.state_mut()
        .push(Command::Preset(tosc::render::Preset::Top));
    settle(&mut h);
    assert_ne!(*h.state().camera(), before);
    h.state_mut().push(Command::LoadView(view));
    settle(&mut h);
    assert_eq!(*h.state().camera(), before);
}
