//! The Cases panel of the inspector: a `tosc batch` run of three procedural benchmark cases
//! (virtual scans), opened in the app, stepped through failure by failure with F8 and
//! Shift+F8; each case's session is run by the Pipeline panel, its results equal the ones
//! the batch recorded, and the view opens on the flagged stage. One snapshot,
//! `tests/snapshots/cases_panel.png` (`UPDATE_SNAPSHOTS=1 cargo test --test app_cases`
//! rewrites it).

// The helpers below panic like the tests that call them.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::path::{Path, PathBuf};

use egui::{Key, Modifiers};
use egui_kittest::wgpu::{WgpuTestRenderer, create_render_state, default_wgpu_setup};
use egui_kittest::{Harness, SnapshotOptions};
use serde_json::Value;
use tosc::app::cases::{CaseFilter, CasesCommand, is_failure};
use tosc::app::{AppState, Command, InspectorApp, Level, Pane, StepStatus};
use tosc::pipeline::Stage;
use tosc::session::Session;

fn tosc(args: &[&str]) {
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_tosc"))
        .args(args)
        .env("RUST_LOG", "warn")
        .output()
        .expect("the tosc binary runs");
    assert!(
        out.status.success(),
        "tosc {args:?} failed:\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
}

fn read(path: &Path) -> Value {
    serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap()
}

/// Three procedural benchmark cases, re-flagged by a rules file whose task-region bound is
/// the least of the three chosen candidates' task-region RMSE: the other two are the
/// failures, both flagged at the align stage.
fn batch_with_two_failures(dir: &Path) -> PathBuf {
    let run = dir.join("run");
    let r = run.to_str().unwrap();
    tosc(&["batch", "--benchmark", "procedural:3", "-o", r]);
    let ids: Vec<String> = read(&run.join("batch.json"))["cases"]
        .as_array()
        .unwrap()
        .iter()
        .map(|c| c["id"].as_str().unwrap().to_owned())
        .collect();
    assert_eq!(ids.len(), 3);
    let task_rmse = |id: &str| {
        let f = &read(&run.join("cases").join(id).join("report.json"))["figures"];
        let chosen = usize::try_from(f["chosen"].as_u64().unwrap()).unwrap();
        f["icp"][chosen]["task_rmse_mm"].as_f64().unwrap()
    };
    let least = ids
        .iter()
        .map(|id| task_rmse(id))
        .fold(f64::INFINITY, f64::min);
    let rules = dir.join("rules.toml");
    // Only this rule decides: the shipped DAE finds every candidate of these scans
    // plausible (0.9996–0.9998), which `plausibility_saturated` would flag on each case.
    std::fs::write(
        &rules,
        format!(
            "[task_rmse_mm]\nthreshold = {least}\n[plausibility_saturated]\nthreshold = 0.001\nenabled = false\n"
        ),
    )
    .unwrap();
    tosc(&[
        "batch",
        "--report-only",
        "--rules",
        rules.to_str().unwrap(),
        "-o",
        r,
    ]);
    run
}

/// The app on a fresh wgpu device, the frame time hidden, the log panel off (so the
/// Pipeline panel's stepper fits).
fn harness() -> Harness<'static, InspectorApp> {
    let rs = create_render_state(
        default_wgpu_setup(),
        eframe::egui_wgpu::RendererOptions::PREDICTABLE,
    );
    let state = AppState {
        show_log: false,
        ..AppState::default()
    };
    let mut app = InspectorApp::new(state, Some(rs.clone()));
    app.set_deterministic(true);
    Harness::builder()
        .with_size([1280.0, 900.0])
        .with_pixels_per_point(1.0)
        .renderer(WgpuTestRenderer::from_render_state(rs))
        .build_ui_state(|ui, app: &mut InspectorApp| app.ui(ui), app)
}

/// Applies queued commands, waits for their jobs and runs, and lets the UI settle.
fn settle(h: &mut Harness<'_, InspectorApp>) {
    h.state_mut().apply_commands(true);
    h.run_steps(3);
    h.state_mut().apply_commands(true);
    h.run_steps(2);
}

/// Presses a key as a user does, and waits for what it started.
fn press(h: &mut Harness<'_, InspectorApp>, modifiers: Modifiers, key: Key) {
    h.key_press_modifiers(modifiers, key);
    h.run_steps(1);
    settle(h);
}

fn errors(app: &InspectorApp) -> Vec<String> {
    app.log()
        .iter()
        .filter(|e| e.level == Level::Error)
        .map(|e| e.text.clone())
        .collect()
}

/// The open case is `id`: its input is the one case layer, the Pipeline panel ran its
/// session to the end with the results the batch recorded, and shows the align stage.
fn assert_opened(app: &InspectorApp, run: &Path, id: &str) {
    assert!(errors(app).is_empty(), "{:?}", errors(app));
    assert_eq!(app.cases().current().map(|c| c.id.as_str()), Some(id));
    let case_layers: Vec<&str> = app
        .layers()
        .map(|l| l.name.as_str())
        .filter(|n| n.starts_with("case "))
        .collect();
    assert_eq!(case_layers.len(), 1, "{case_layers:?}");
    assert!(case_layers[0].starts_with(&format!("case {id}: ")));
    let steps = app.pipeline_run().steps();
    for stage in &Stage::ALL[..=Stage::Restore.index()] {
        assert!(
            matches!(steps[stage.index()], StepStatus::Done { .. }),
            "{stage:?}: {:?}",
            steps[stage.index()]
        );
    }
    assert_eq!(app.pipeline_run().shown_stage(), Some(Stage::Align));
    // What the app computed is what the batch recorded, stage by stage.
    let session = Session::load(&run.join("cases").join(id).join("session.json")).unwrap();
    assert_eq!(app.state.pipeline.task, session.task);
    let now = app.pipeline_run().pipeline().unwrap().fingerprints();
    assert_eq!(session.results.len(), Stage::Restore.index() + 1);
    for f in &session.results {
        let found = now.iter().find(|(s, _)| *s == f.stage).map(|(_, h)| h);
        assert_eq!(found, Some(&f.sha256), "{:?} of case {id}", f.stage);
    }
}

#[test]
fn cases_panel_opens_a_batch_and_steps_through_its_failures() {
    let dir = tempfile::tempdir().unwrap();
    let run = batch_with_two_failures(dir.path());
    let mut h = harness();
    h.state_mut().push(Command::Cases(CasesCommand::OpenBatch(
        run.join("index.html"),
    )));
    settle(&mut h);
    let cases = h.state().cases();
    assert_eq!(cases.run_dir(), Some(run.as_path()));
    assert_eq!(cases.cases().len(), 3);
    let failures: Vec<String> = cases
        .cases()
        .iter()
        .filter(|c| is_failure(c))
        .map(|c| c.id.clone())
        .collect();
    assert_eq!(failures.len(), 2, "{:?}", cases.cases());
    assert!(h.state().shows(Pane::Cases));

    // The filter: by a flag, the failures, a flag no case raised (nothing to step to).
    let filter = |h: &mut Harness<'_, InspectorApp>, f: CaseFilter| {
        h.state_mut().push(Command::Cases(CasesCommand::Filter(f)));
        h.state_mut().apply_commands(true);
        h.state().cases().shown().len()
    };
    assert_eq!(filter(&mut h, CaseFilter::Flag("task_rmse_mm".into())), 2);
    assert_eq!(filter(&mut h, CaseFilter::Flag("timed_out".into())), 0);
    h.state_mut()
        .push(Command::Cases(CasesCommand::NextFailure));
    h.state_mut().apply_commands(true);
    assert!(h.state().cases().current().is_none());
    assert_eq!(filter(&mut h, CaseFilter::Failures), 2);
    assert_eq!(filter(&mut h, CaseFilter::All), 3);

    // F8: the first failure, opened on its flagged stage.
    press(&mut h, Modifiers::NONE, Key::F8);
    assert_opened(h.state(), &run, &failures[0]);
    h.remove_cursor();
    h.run_steps(2);
    h.snapshot_options(
        "cases_panel",
        &SnapshotOptions::new().threshold(1.0).max_failed_pixels(400),
    );
    // F8 again: the second; the first case's layer is gone.
    press(&mut h, Modifiers::NONE, Key::F8);
    assert_opened(h.state(), &run, &failures[1]);
    // Shift+F8: back to the first.
    press(&mut h, Modifiers::SHIFT, Key::F8);
    assert_opened(h.state(), &run, &failures[0]);
}

#[test]
fn a_folder_that_is_not_a_batch_is_reported() {
    let dir = tempfile::tempdir().unwrap();
    let mut app = InspectorApp::new(AppState::default(), None);
    app.push(Command::Cases(CasesCommand::OpenBatch(
        dir.path().to_path_buf(),
    )));
    app.apply_commands(true);
    let errors = errors(&app);
    assert_eq!(errors.len(), 1, "{errors:?}");
    assert!(
        errors[0].contains("batch.json") && errors[0].contains(&dir.path().display().to_string()),
        "{errors:?}"
    );
    assert!(app.cases().run_dir().is_none());
    // Stepping with no batch open does nothing.
    app.push(Command::Cases(CasesCommand::NextFailure));
    app.apply_commands(true);
    assert!(app.cases().current().is_none());
}

#[test]
fn a_case_flagged_at_the_grasp_stage_opens_on_the_restored_shape_and_is_grasped() {
    let dir = tempfile::tempdir().unwrap();
    let run = dir.path().join("run");
    let r = run.to_str().unwrap();
    tosc(&[
        "batch",
        "--benchmark",
        "procedural:1",
        "--grasps",
        "3",
        "-o",
        r,
    ]);
    // No grasp touches more than all of its points: every case is flagged at stage 9.
    let rules = dir.path().join("rules.toml");
    // Only stage 9 is flagged: the earlier stages' rules that the shipped DAE's choice may
    // raise on this scan (saturated plausibilities, a chosen candidate not the closest)
    // are off, or the case would open at their stage.
    std::fs::write(
        &rules,
        "[contact_ratio_percent]\nthreshold = 100.5\n\
         [plausibility_saturated]\nthreshold = 0.001\nenabled = false\n\
         [chosen_not_closest]\nthreshold = 1.1\nenabled = false\n",
    )
    .unwrap();
    tosc(&[
        "batch",
        "--report-only",
        "--rules",
        rules.to_str().unwrap(),
        "-o",
        r,
    ]);
    let mut app = InspectorApp::new(AppState::default(), None);
    app.push(Command::Cases(CasesCommand::OpenBatch(run.clone())));
    app.push(Command::Cases(CasesCommand::NextFailure));
    app.apply_commands(true);
    assert!(errors(&app).is_empty(), "{:?}", errors(&app));
    let case = app.cases().current().expect("a case is open").clone();
    assert!(
        case.flags.iter().any(|f| f.rule == "contact_ratio_percent"),
        "{:?}",
        case.flags
    );
    assert_eq!(app.pipeline_run().shown_stage(), Some(Stage::Restore));
    assert!(app.state.show_grasps);
    // The Grasp panel grasped the restored shape with the batch's K.
    let grasps = app.grasp_run().result().expect("the Grasp panel ran");
    let flowgrasp = grasps
        .grasps
        .iter()
        .filter(|g| g.origin == tosc::pipeline::grasp::GraspOrigin::FlowGrasp)
        .count();
    assert_eq!(flowgrasp, 3);
    assert_eq!(app.state.pipeline.params.grasp.k, 3);
}
