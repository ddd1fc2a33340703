//! The Grasp panel of the inspector, driven by commands without a window: FlowGrasp's
//! grasps on a cloud with a painted task region, their metrics, the hand and contact
//! layers, the step scrubber (the flow, then the refinement) and the list's order. The model is the small
//! contract-valid fixture of `tests/data/flowgrasp/` (the panel's behaviour, not the
//! shipped model's quality, which `tests/flowgrasp_quality.rs` checks).

#![allow(clippy::unwrap_used)]

use tosc::app::grasp::{GraspCommand, GraspSort, UpAxis, names};
use tosc::app::selection::{Op, Region};
use tosc::app::{AppState, Command, InspectorApp, Layer, Level, Reach};
use tosc::cloud::Attribute;
use tosc::cloud::io::Geometry;
use tosc::flowgrasp::SampleParams;

const MUG: &str = concat!(
    env!("CARGO_MANIFEST_DIR"),
    "/assets/samples/pybullet_mug_complete.npy"
);
const MODEL: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/data/flowgrasp");

fn grasp(app: &mut InspectorApp, c: GraspCommand) {
    app.push(Command::Grasp(c));
    app.apply_commands(true);
}

/// Stage 9's parameters edited whole, as the panel's editors do.
fn edit(app: &mut InspectorApp, change: impl FnOnce(&mut tosc::pipeline::GraspParams)) {
    let mut p = app.state.pipeline.params.grasp.clone();
    change(&mut p);
    grasp(app, GraspCommand::EditParams(Box::new(p)));
}

fn layer<'a>(app: &'a InspectorApp, name: &str) -> &'a Layer {
    app.layers()
        .find(|l| l.name == name)
        .unwrap_or_else(|| panic!("no layer {name}"))
}

fn hand_vertices(app: &InspectorApp) -> Vec<[f32; 3]> {
    match &layer(app, names::HAND).geometry {
        Geometry::Mesh(m) => m.vertices.clone(),
        Geometry::Cloud(_) => panic!("the hand layer is not a mesh"),
    }
}

fn errors(app: &InspectorApp) -> Vec<String> {
    app.log()
        .iter()
        .filter(|e| e.level == Level::Error)
        .map(|e| e.text.clone())
        .collect()
}

#[test]
fn grasps_on_a_cloud_with_metrics_layers_and_a_scrubbable_flow() {
    let mut app = InspectorApp::new(AppState::default(), None);
    app.push(Command::Open(vec![MUG.into()]));
    app.apply_commands(true);
    assert_eq!(app.layers().count(), 1, "{:?}", app.log());
    grasp(&mut app, GraspCommand::SetModel(Some(MODEL.into())));
    let params = SampleParams {
        k: 6,
        steps: 4,
        seed: 3,
        ..SampleParams::default()
    };
    edit(&mut app, |p| p.set_sample(&params));
    grasp(&mut app, GraspCommand::Run);
    assert!(errors(&app).is_empty(), "{:?}", errors(&app));
    let run = app.grasp_run();
    assert!(!run.running());
    let r = run.result().expect("a result");
    assert_eq!(r.grasps.len(), 6);
    assert_eq!(r.flow.states.len(), 5);
    assert_eq!(r.summary.grasps, 6);
    for g in &r.grasps {
        assert_eq!(g.vector.len(), 31);
        assert!(g.metrics.penetration_depth_cm >= 0.0);
        // The highlighted points are the metric's counts.
        assert_eq!(g.penetrating_points.len(), g.metrics.penetrating_points);
        assert!(g.contact_points.len() <= g.metrics.contact_points);
    }
    // The hand of grasp 0 is drawn; another grasp moves it.
    let first = hand_vertices(&app);
    assert!(first.len() > 1000, "{}", first.len());
    grasp(&mut app, GraspCommand::Select(2));
    assert_ne!(hand_vertices(&app), first);
    assert_eq!(app.grasp_run().selection(), (2, None));
    assert!(layer(&app, names::CONTACTS).visible);
    // Scrubbing: step 0 is the noise pose, and its contacts are hidden.
    let last = hand_vertices(&app);
    grasp(&mut app, GraspCommand::SetStep(Some(0)));
    assert_ne!(hand_vertices(&app), last);
    assert!(!layer(&app, names::CONTACTS).visible);
    grasp(&mut app, GraspCommand::SetStep(None));
    assert_eq!(hand_vertices(&app), last);
    // After the ODE's 4 steps come the refinement's iterations (on by default): the grasp
    // as sampled (step 4) is not the refined one, which the last frame is.
    let r = app.grasp_run().result().unwrap();
    let iterations = app.state.pipeline.params.grasp.refine.iterations;
    assert!(iterations > 0);
    assert_eq!(r.flow.refined.len(), iterations);
    assert_eq!(r.flow.frames(), 4 + iterations);
    assert_eq!(r.flow.refine_iteration(4), None);
    assert_eq!(r.flow.refine_iteration(5), Some(1));
    grasp(&mut app, GraspCommand::SetStep(Some(4)));
    assert!(
        hand_vertices(&app) != last,
        "the sampled grasp is the refined one"
    );
    grasp(&mut app, GraspCommand::SetStep(Some(4 + iterations)));
    assert_eq!(app.grasp_run().selection(), (2, None));
    assert!(
        hand_vertices(&app) == last,
        "the last frame is not the refined grasp"
    );
    // Sorting by depth orders the list shallowest first.
    grasp(&mut app, GraspCommand::Sort(GraspSort::Depth));
    let r = app.grasp_run().result().unwrap();
    let depths: Vec<f32> = app
        .grasp_run()
        .order()
        .iter()
        .map(|&i| r.grasps[i].metrics.penetration_depth_cm)
        .collect();
    assert!(depths.windows(2).all(|w| w[0] <= w[1]), "{depths:?}");
}

/// The up axis: on a cloud without a pipeline run, auto finds it from the shape; a chosen
/// axis turns the grasps (the palm positions) with it.
#[test]
fn the_up_axis_turns_the_grasps() {
    let mut app = InspectorApp::new(AppState::default(), None);
    app.push(Command::Open(vec![MUG.into()]));
    app.apply_commands(true);
    grasp(&mut app, GraspCommand::SetModel(Some(MODEL.into())));
    let params = SampleParams {
        k: 3,
        steps: 4,
        ..SampleParams::default()
    };
    edit(&mut app, |p| p.set_sample(&params));
    grasp(&mut app, GraspCommand::Run);
    let r = app.grasp_run().result().expect("a result");
    // Without a pipeline run nor a chosen axis, the shape's resting faces give it: this
    // mug (PyBullet's, z up) stands on its base.
    assert_eq!(r.up.1, "resting face");
    assert!(r.up.0[2] > 0.999, "{:?}", r.up.0);
    let auto: Vec<Vec<f32>> = r.grasps.iter().map(|g| g.vector.clone()).collect();
    edit(&mut app, |p| p.up = UpAxis::PosY.direction());
    assert_eq!(UpAxis::of(app.state.pipeline.params.grasp.up), UpAxis::PosY);
    grasp(&mut app, GraspCommand::Run);
    assert!(errors(&app).is_empty(), "{:?}", errors(&app));
    let r = app.grasp_run().result().expect("a result");
    assert_eq!(r.up.1, "chosen");
    assert!((r.up.0[1] - 1.0).abs() < 1e-6, "{:?}", r.up.0);
    let turned: Vec<Vec<f32>> = r.grasps.iter().map(|g| g.vector.clone()).collect();
    assert_ne!(auto, turned);
    for g in &r.grasps {
        assert!(g.metrics.penetration_depth_cm >= 0.0);
    }
}

#[test]
fn a_painted_selection_is_the_task_region_and_a_bad_model_is_an_error() {
    let mut app = InspectorApp::new(AppState::default(), None);
    app.push(Command::Open(vec![MUG.into()]));
    app.apply_commands(true);
    // A model folder without the files: a clear error, and the app goes on.
    grasp(
        &mut app,
        GraspCommand::SetModel(Some("/nonexistent/flowgrasp".into())),
    );
    grasp(&mut app, GraspCommand::Run);
    let e = app.grasp_run().error().expect("an error");
    assert!(e.contains("/nonexistent/flowgrasp"), "{e}");
    assert!(app.grasp_run().result().is_none());

    // The task region is the painted selection, else the whole cloud.
    grasp(&mut app, GraspCommand::SetModel(Some(MODEL.into())));
    edit(&mut app, |p| {
        p.set_sample(&SampleParams {
            k: 3,
            steps: 3,
            ..SampleParams::default()
        });
    });
    grasp(&mut app, GraspCommand::Run);
    let task = |app: &InspectorApp| match app
        .grasp_run()
        .result()
        .unwrap()
        .shape
        .attributes
        .get("task")
    {
        Some(Attribute::Mask(m)) => m.iter().filter(|&&t| t).count(),
        _ => panic!("no task mask"),
    };
    // Nothing painted: the whole cloud.
    let total = app.active_layer().unwrap().point_count();
    assert_eq!(task(&app), total);
    // The left half of the view, through the cloud.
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
    assert!(n > 50 && n < total, "{n} of {total} selected");
    grasp(&mut app, GraspCommand::Run);
    // Only the bad model's error was logged.
    assert_eq!(errors(&app).len(), 1, "{:?}", errors(&app));
    assert_eq!(task(&app), n);
}

/// *Simulate* runs the six-direction test and the displacement on every grasp, and the
/// summary carries the success rate the panel shows.
#[test]
fn simulated_grasps_carry_their_success() {
    let mut app = InspectorApp::new(AppState::default(), None);
    app.push(Command::Open(vec![MUG.into()]));
    app.apply_commands(true);
    grasp(&mut app, GraspCommand::SetModel(Some(MODEL.into())));
    edit(&mut app, |p| {
        p.k = 2;
        p.steps = 2;
        p.physics = true;
    });
    grasp(&mut app, GraspCommand::Run);
    assert!(errors(&app).is_empty(), "{:?}", errors(&app));
    let r = app.grasp_run().result().expect("a result");
    let success = r
        .summary
        .six_direction_success_percent
        .expect("a success rate");
    assert!((0.0..=100.0).contains(&success));
    assert!(r.summary.mean_displacement_cm.is_some());
    for g in &r.grasps {
        assert!(g.metrics.six_direction.is_some() && g.metrics.displacement_cm.is_some());
    }
}
