//! The Pipeline panel of the inspector: the completion pipeline run from the app on the
//! bundled partial mug, driven by commands without a window (and one snapshot with one).
//! `UPDATE_SNAPSHOTS=1 cargo test --test app_pipeline` rewrites
//! `tests/snapshots/pipeline_panel.png`.

// The helpers below panic like the tests that call them.
#![allow(clippy::unwrap_used)]

use egui_kittest::kittest::Queryable;
use egui_kittest::wgpu::{WgpuTestRenderer, create_render_state, default_wgpu_setup};
use egui_kittest::{Harness, SnapshotOptions};
use re_log_encoding::DecoderApp;
use rerun::log::{Chunk, LogMsg};
use tosc::app::pipeline::{DISTANCE_ATTRIBUTE, RESIDUAL_ATTRIBUTE, names};
use tosc::app::scene::ViewId;
use tosc::app::selection::{Op, Region, SELECTION_ATTRIBUTE};
use tosc::app::{
    AppState, ColorMode, Command, InspectorApp, Layer, Level, Pane, PipelineCommand, Reach,
    StepStatus,
};
use tosc::cloud::io::Geometry;
use tosc::pipeline::Stage;
use tosc::record::paths;
use tosc::regions::RegionMethod;
use tosc::shapes::Category;

const MUG_PARTIAL: &str = concat!(
    env!("CARGO_MANIFEST_DIR"),
    "/assets/samples/pybullet_mug_partial.ply"
);

fn load_mug(app: &mut InspectorApp) {
    let cloud = tosc::cloud::io::read_cloud(std::path::Path::new(MUG_PARTIAL)).unwrap();
    assert_eq!(cloud.len(), 2048);
    app.add_geometry(
        "pybullet_mug_partial.ply".to_owned(),
        Geometry::Cloud(cloud),
    );
}

fn pipe(app: &mut InspectorApp, c: PipelineCommand) {
    app.push(Command::Pipeline(c));
}

/// Category mug, the pouring task, two control scales.
fn mug_params(app: &mut InspectorApp) {
    pipe(app, PipelineCommand::SetCategory(Category::Mug.into()));
    pipe(
        app,
        PipelineCommand::SetTask("pour water from the mug".to_owned()),
    );
    edit(app, |p| p.generate.scales = vec![0.3, 0.9]);
    // Applied now, so later edits start from these (no run has started: nothing runs).
    app.apply_commands(false);
}

/// The pipeline's parameters edited whole, as the panel's editors do: a copy of the
/// persisted ones, changed, handed back (queued).
fn edit(app: &mut InspectorApp, change: impl FnOnce(&mut tosc::pipeline::PipelineParams)) {
    let mut p = app.state.pipeline.params.clone();
    change(&mut p);
    pipe(app, PipelineCommand::EditParams(Box::new(p)));
}

fn layer<'a>(app: &'a InspectorApp, name: &str) -> &'a Layer {
    app.layers()
        .find(|l| l.name == name)
        .unwrap_or_else(|| panic!("no layer {name}"))
}

fn errors(app: &InspectorApp) -> Vec<String> {
    app.log()
        .iter()
        .filter(|e| e.level == Level::Error)
        .map(|e| e.text.clone())
        .collect()
}

/// `(cached, recomputed)` stage indices of the last run up to the restoration (the Pipeline
/// panel's run; stage 9 is the Grasp panel's); panics on a stage not done.
fn cached_and_recomputed(app: &InspectorApp) -> (Vec<usize>, Vec<usize>) {
    let mut cached = Vec::new();
    let mut fresh = Vec::new();
    let steps = app.pipeline_run().steps();
    for (i, s) in steps[..=tosc::pipeline::Stage::Restore.index()]
        .iter()
        .enumerate()
    {
        match s {
            StepStatus::Done { cached: true, .. } => cached.push(i),
            StepStatus::Done { cached: false, .. } => fresh.push(i),
            other => panic!("stage {i} did not finish: {other:?}"),
        }
    }
    (cached, fresh)
}

/// Entity paths of a recording's data store (Rerun's own decoder).
fn rrd_entities(path: &std::path::Path) -> std::collections::BTreeSet<String> {
    let file = std::fs::File::open(path).unwrap();
    let mut out = std::collections::BTreeSet::new();
    for msg in DecoderApp::decode_lazy(std::io::BufReader::new(file)) {
        if let LogMsg::ArrowMsg(store, arrow) = msg.unwrap()
            && store.kind() == rerun::StoreKind::Recording
        {
            let chunk = Chunk::from_arrow_msg(&arrow).unwrap();
            out.insert(
                chunk
                    .entity_path()
                    .to_string()
                    .trim_start_matches('/')
                    .to_owned(),
            );
        }
    }
    out
}

#[test]
#[allow(clippy::too_many_lines)] // one run, then each re-run and what it must reuse
fn run_in_the_app_then_rerun_only_what_w_task_changes() {
    let mut app = InspectorApp::new(AppState::default(), None);
    // From the file, so that the session can name it.
    app.push(Command::Open(vec![MUG_PARTIAL.into()]));
    app.apply_commands(true);
    mug_params(&mut app);
    let dir = tempfile::tempdir().unwrap();
    let rrd = dir.path().join("app.rrd");
    app.push(Command::RecordTo(rrd.clone()));
    pipe(&mut app, PipelineCommand::Run);
    app.apply_commands(true);
    assert!(errors(&app).is_empty(), "{:?}", errors(&app));
    let (cached, fresh) = cached_and_recomputed(&app);
    assert!(cached.is_empty());
    assert_eq!(fresh, (0..9).collect::<Vec<_>>());

    let run = app.pipeline_run();
    assert!(!run.running());
    let p = run
        .pipeline()
        .expect("the pipeline is back from the worker");
    assert_eq!(p.input().unwrap().task, "pour water from the mug");
    let scores = p.score_output().unwrap();
    assert_eq!(scores.evaluations.len(), 2);
    for e in &scores.evaluations {
        assert!((0.0..=1.0).contains(&e.plausibility), "{}", e.plausibility);
    }
    assert_eq!(scores.kl_terms[0].len(), scores.evaluations[0].mu.len());
    let chosen = p.restore_output().unwrap().chosen;
    assert!(chosen < 2);
    assert_eq!(chosen, scores.best);
    let restored_points = p.restore_output().unwrap().restored.len();

    // Every stage's result is a layer; the restored shape is shown, the input hidden.
    assert_eq!(layer(&app, names::RESTORED).point_count(), 2048);
    assert_eq!(restored_points, 2048);
    assert!(layer(&app, names::RESTORED).visible);
    assert!(!layer(&app, "pybullet_mug_partial.ply").visible);
    assert_eq!(layer(&app, names::INPUT).point_count(), 2048);
    assert!(layer(&app, names::VISIBLE).point_count() > 100);
    // The candidate layer (the chosen one, fused) offers the computed colourings.
    let cand = layer(&app, names::CANDIDATE);
    assert_eq!(cand.point_count(), 2048);
    let modes = cand.color_modes();
    for a in [DISTANCE_ATTRIBUTE, RESIDUAL_ATTRIBUTE, "task", "observed"] {
        assert!(
            modes.contains(&ColorMode::Attribute(a.to_owned())),
            "{a}: {modes:?}"
        );
    }
    let Geometry::Cloud(c) = &cand.geometry else {
        panic!("a cloud")
    };
    let Some(tosc::cloud::Attribute::Scalar(d)) = c.attributes.get(DISTANCE_ATTRIBUTE) else {
        panic!("distance to input is a scalar")
    };
    // Observed points are input points: at distance 0.
    let observed = c.mask("observed").unwrap();
    assert!(observed.iter().zip(d).all(|(&o, &v)| !o || v == 0.0));
    assert!(d.iter().any(|&v| v > 0.0));

    // Selecting the other candidate shows it (fused); side by side draws the chosen one in
    // the second 3D view (same camera), unshifted.
    let other = 1 - chosen;
    pipe(&mut app, PipelineCommand::SelectCandidate(other));
    pipe(&mut app, PipelineCommand::SideBySide(Some(chosen)));
    app.apply_commands(true);
    assert_eq!(app.pipeline_run().candidate(), other);
    assert_eq!(app.pipeline_run().shown_stage(), Some(Stage::Fuse));
    assert!(layer(&app, names::CANDIDATE).visible);
    assert!(layer(&app, names::SECOND).visible);
    assert!(!layer(&app, names::RESTORED).visible);
    let view = |name: &str| {
        app.layer_views()
            .find(|(l, _)| l.name == name)
            .map(|(_, v)| v)
    };
    assert_eq!(view(names::SECOND), Some(ViewId::Second));
    assert_eq!(view(names::CANDIDATE), Some(ViewId::Main));
    assert!(app.shows(Pane::SecondView));
    let restored = match app.pipeline_run().result(Stage::Fuse) {
        Some(tosc::pipeline::StageResult::Fuse(f)) => f.candidates[chosen].positions.clone(),
        _ => panic!("fused candidates"),
    };
    let Geometry::Cloud(second) = &layer(&app, names::SECOND).geometry else {
        panic!("a cloud")
    };
    assert_eq!(
        second.positions, restored,
        "the second view's copy is not shifted"
    );

    // w_task changes: stages 0–4 come from the cache, 5–8 recompute.
    edit(&mut app, |p| p.align.icp.w_task = 4.0);
    pipe(&mut app, PipelineCommand::Run);
    app.apply_commands(true);
    let (cached, fresh) = cached_and_recomputed(&app);
    assert_eq!(cached, [0, 1, 2, 3, 4]);
    assert_eq!(fresh, [5, 6, 7, 8]);
    let p = app.pipeline_run().pipeline().unwrap();
    assert_eq!(p.params.align.icp.w_task, 4.0);
    assert!(p.align_output().unwrap().search_reused);

    // Auto re-run: a parameter change alone re-runs, here only the restoration.
    pipe(&mut app, PipelineCommand::Choose(Some(other)));
    app.apply_commands(true);
    let (cached, fresh) = cached_and_recomputed(&app);
    assert_eq!(cached, (0..8).collect::<Vec<_>>());
    assert_eq!(fresh, [8]);
    let r = app
        .pipeline_run()
        .pipeline()
        .unwrap()
        .restore_output()
        .unwrap();
    assert_eq!(r.chosen, other);
    assert!(r.user_choice);
    assert!(errors(&app).is_empty(), "{:?}", errors(&app));

    // The recording has every stage, as `tosc run --rrd` logs it, beside the layers.
    app.close_recordings();
    let entities = rrd_entities(&rrd);
    for e in [
        paths::INPUT.to_owned(),
        paths::VIEWPOINT.to_owned(),
        paths::candidate_fused(1),
        paths::candidate_plausibility(0),
        paths::RESTORED.to_owned(),
        paths::STAGE.to_owned(),
    ] {
        assert!(entities.contains(&e), "{e} not in {entities:?}");
    }
    assert!(
        entities.iter().any(|e| e.starts_with("world/layers/")),
        "{entities:?}"
    );
    // A recording started after the run gets the finished stages too, not just the layers.
    let late = dir.path().join("late.rrd");
    app.push(Command::RecordTo(late.clone()));
    app.apply_commands(true);
    app.close_recordings();
    let entities = rrd_entities(&late);
    for e in [
        paths::INPUT.to_owned(),
        paths::candidate_fused(0),
        paths::RESTORED.to_owned(),
    ] {
        assert!(
            entities.contains(&e),
            "{e} not in the late recording {entities:?}"
        );
    }

    // The session of the last run replays bit for bit (as `tosc replay` checks it).
    let session_path = dir.path().join("app.session.json");
    pipe(&mut app, PipelineCommand::SaveSession(session_path.clone()));
    app.apply_commands(true);
    assert!(errors(&app).is_empty(), "{:?}", errors(&app));
    let session = tosc::session::Session::load(&session_path).unwrap();
    assert_eq!(session.params.align.icp.w_task, 4.0);
    assert_eq!(session.params.restore.choose, Some(other));
    assert_eq!(session.results.len(), 9);
    let dae: std::sync::Arc<dyn tosc::pipeline::ShapeModel> =
        std::sync::Arc::new(tosc::models::dae::Dae::load_default().unwrap());
    let replay = session.replay(&session_path, Some(dae), None).unwrap();
    assert!(replay.mismatched.is_empty(), "{:?}", replay.mismatched);
    assert_eq!(replay.matched.len(), 9);
}

#[test]
fn manual_regions_are_the_painted_selection() {
    let mut app = InspectorApp::new(AppState::default(), None);
    load_mug(&mut app);
    // A box over part of the view, reaching through the cloud.
    let camera = app.camera().to_camera(400, 300);
    app.push(Command::SetReach(Reach::Through));
    app.push(Command::Select {
        region: Region::Rect {
            a: [0.0, 0.0],
            b: [200.0, 300.0],
        },
        op: Op::Add,
        camera,
    });
    app.apply_commands(true);
    let n = app.selected_count();
    assert!(n > 50 && n < 2000, "{n} selected");
    let Geometry::Cloud(c) = &app.active_layer().unwrap().geometry else {
        panic!("a cloud")
    };
    let selection = c.mask(SELECTION_ATTRIBUTE).unwrap().to_vec();

    mug_params(&mut app);
    edit(&mut app, |p| p.regions.method = RegionMethod::Manual);
    pipe(&mut app, PipelineCommand::Run);
    app.apply_commands(true);
    assert!(errors(&app).is_empty(), "{:?}", errors(&app));
    let regions = app
        .pipeline_run()
        .pipeline()
        .unwrap()
        .regions_output()
        .unwrap();
    // The input has 2048 points, so stage 0 keeps them in order: the masks coincide.
    assert_eq!(regions.input, selection);
    // The input layer carries it as its task mask.
    let Geometry::Cloud(inp) = &layer(&app, names::INPUT).geometry else {
        panic!("a cloud")
    };
    assert_eq!(inp.mask("task").unwrap(), selection.as_slice());

    // Painting again re-runs (auto re-run) the regions stage and after, never the stages
    // before.
    app.push(Command::InvertSelection);
    app.apply_commands(true);
    let (cached, fresh) = cached_and_recomputed(&app);
    assert_eq!(cached, [0, 1, 2, 3]);
    assert_eq!(fresh, [4, 5, 6, 7, 8]);
    let regions = app
        .pipeline_run()
        .pipeline()
        .unwrap()
        .regions_output()
        .unwrap();
    assert!(regions.input.iter().zip(&selection).all(|(a, b)| a != b));

    // Nothing painted: the regions stage fails and says how to paint; stages 0–3 stand.
    pipe(&mut app, PipelineCommand::SetAutoRerun(false));
    app.push(Command::ClearSelection);
    pipe(&mut app, PipelineCommand::Run);
    app.apply_commands(true);
    let steps = app.pipeline_run().steps();
    assert!(
        matches!(&steps[4], StepStatus::Failed(e) if e.contains("paint")),
        "{steps:?}"
    );
    assert!(matches!(steps[3], StepStatus::Done { cached: true, .. }));
    assert!(steps[5..].iter().all(|s| *s == StepStatus::Pending));
    assert!(errors(&app).iter().any(|e| e.contains("regions")));
}

/// The generator's sensor position from the panel reaches the prior's fit: the README's
/// mug stands upright with the scan's camera, and only the generator and after re-run.
#[test]
fn the_sensor_set_in_the_app_turns_the_prior_upright() {
    use tosc::generate::{GeneratorSpec, PriorParams};
    let mut app = InspectorApp::new(AppState::default(), None);
    load_mug(&mut app);
    mug_params(&mut app);
    pipe(&mut app, PipelineCommand::Run);
    app.apply_commands(true);
    assert!(errors(&app).is_empty(), "{:?}", errors(&app));
    let up = |app: &InspectorApp| {
        let p = app.pipeline_run().pipeline().unwrap();
        p.generate_output().unwrap().prior.as_ref().unwrap().up()
    };
    eprintln!("prior up from the estimated view: {:?}", up(&app));
    // The scan's camera (assets/samples/pybullet_mug_scan.json).
    let sensor = Some([-0.303_709_75, -0.318_548_05, 0.258_013_96]);
    edit(&mut app, |p| {
        p.generate.generator = GeneratorSpec::Prior(PriorParams {
            sensor,
            ..PriorParams::default()
        });
    });
    app.apply_commands(true);
    assert!(errors(&app).is_empty(), "{:?}", errors(&app));
    let (cached, fresh) = cached_and_recomputed(&app);
    assert_eq!(cached, [0, 1, 2]);
    assert_eq!(fresh, [3, 4, 5, 6, 7, 8]);
    assert!(up(&app)[2] > 0.95, "{:?}", up(&app));
}

#[test]
fn pipeline_panel_snapshot() {
    let rs = create_render_state(
        default_wgpu_setup(),
        eframe::egui_wgpu::RendererOptions::PREDICTABLE,
    );
    // The log panel hidden, so the plots fit in the picture.
    let state = AppState {
        show_log: false,
        ..AppState::default()
    };
    let mut app = InspectorApp::new(state, Some(rs.clone()));
    app.set_deterministic(true);
    load_mug(&mut app);
    pipe(&mut app, PipelineCommand::Show(true));
    mug_params(&mut app);
    pipe(&mut app, PipelineCommand::Run);
    app.apply_commands(true);
    let mut h = Harness::builder()
        .with_size([1280.0, 1080.0])
        .with_pixels_per_point(1.0)
        .renderer(WgpuTestRenderer::from_render_state(rs))
        .build_ui_state(|ui, app: &mut InspectorApp| app.ui(ui), app);
    h.state_mut().push(Command::FitView);
    h.run_steps(3);
    h.state_mut().apply_commands(true);
    h.run_steps(2);
    assert!(h.state().state.show_pipeline);
    h.remove_cursor();
    h.run_steps(1);
    h.snapshot_options(
        "pipeline_panel",
        &SnapshotOptions::new().threshold(1.0).max_failed_pixels(400),
    );

    // Side by side: the second candidate in its own 3D view beside the first, one camera
    // for both; a drag in the second view turns the camera both views share.
    h.state_mut()
        .push(Command::Pipeline(PipelineCommand::SideBySide(Some(1))));
    h.state_mut().apply_commands(true);
    h.run_steps(3);
    assert!(h.state().layout().is_shown(Pane::SecondView));
    h.snapshot_options(
        "side_by_side",
        &SnapshotOptions::new().threshold(1.0).max_failed_pixels(400),
    );
    let before = *h.state().camera();
    let at = h
        .query_by_label("candidate #1")
        .expect("the second view's tab")
        .rect()
        .center()
        + egui::vec2(0.0, 200.0);
    h.drag_at(at);
    h.run_steps(1);
    h.hover_at(at + egui::vec2(60.0, 0.0));
    h.run_steps(1);
    h.drop_at(at + egui::vec2(60.0, 0.0));
    h.run_steps(1);
    assert_ne!(h.state().camera().yaw_deg, before.yaw_deg, "linked camera");
}

/// The Grasp panel on the restored shape runs stage 9 of the app's pipeline: stages 0-8
/// come from the cache, and a change of K re-runs stage 9 alone.
#[test]
fn grasps_on_the_restored_shape_are_stage_9_of_the_apps_pipeline() {
    use tosc::app::grasp::GraspCommand;
    use tosc::flowgrasp::SampleParams;
    let mut app = InspectorApp::new(AppState::default(), None);
    load_mug(&mut app);
    mug_params(&mut app);
    pipe(&mut app, PipelineCommand::Run);
    app.apply_commands(true);
    assert!(errors(&app).is_empty(), "{:?}", errors(&app));
    assert_eq!(app.pipeline_run().steps()[9], StepStatus::Pending);

    let sample = |k| SampleParams {
        k,
        ..SampleParams::default()
    };
    let mut p = app.state.pipeline.params.grasp.clone();
    p.set_sample(&sample(3));
    app.push(Command::Grasp(GraspCommand::EditParams(Box::new(
        p.clone(),
    ))));
    app.push(Command::Grasp(GraspCommand::Run));
    app.apply_commands(true);
    assert!(errors(&app).is_empty(), "{:?}", errors(&app));
    let r = app
        .grasp_run()
        .result()
        .expect("grasps on the restored shape");
    assert_eq!(r.source, "the restored shape");
    assert_eq!(r.grasps.len(), 3);
    assert_eq!(r.up.1, "prior");
    let steps = app.pipeline_run().steps();
    assert!(matches!(steps[9], StepStatus::Done { cached: false, .. }));
    let (cached, fresh) = cached_and_recomputed(&app);
    assert_eq!(
        cached,
        (0..9).collect::<Vec<_>>(),
        "stages 0-8 from the cache"
    );
    assert!(fresh.is_empty());
    let stage9 = app
        .pipeline_run()
        .pipeline()
        .unwrap()
        .grasp_output()
        .unwrap();
    assert_eq!(stage9.grasps.len(), 3);

    p.set_sample(&sample(4));
    app.push(Command::Grasp(GraspCommand::EditParams(Box::new(p))));
    app.push(Command::Grasp(GraspCommand::Run));
    app.apply_commands(true);
    assert_eq!(app.grasp_run().result().unwrap().grasps.len(), 4);
    assert!(matches!(
        app.pipeline_run().steps()[9],
        StepStatus::Done { cached: false, .. }
    ));
    assert_eq!(cached_and_recomputed(&app).0, (0..9).collect::<Vec<_>>());
}
