//! Stage 9 inside the pipeline, on the README's bundled scan (a virtual scan of the
//! `PyBullet` mug) with the shipped DAE and FlowGrasp: the grasps are cached like every other
//! stage (a change of K re-runs stage 9 alone), measured against the object mesh when one is
//! set, and a session that reached them replays them bit for bit.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::path::{Path, PathBuf};
use std::sync::Arc;

use tosc::cloud::io::{read_cloud, read_mesh};
use tosc::models::dae::Dae;
use tosc::pipeline::grasp::{
    FlowGraspModel, GraspModel, GraspModelSpec, GraspObject, ObjectKind, UpSource,
};
use tosc::pipeline::{Pipeline, PipelineInput, PipelineParams, Stage, StageError};
use tosc::session::Session;
use tosc::shapes::Category;

fn asset(rel: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("assets")
        .join(rel)
}

fn mug_pipeline(k: usize) -> Pipeline {
    let mut params = PipelineParams::default();
    params.grasp.k = k;
    let mut p = Pipeline::new(params, Some(Arc::new(Dae::load_default().unwrap())));
    p.set_input(PipelineInput {
        cloud: read_cloud(&asset("samples/pybullet_mug_partial.ply")).unwrap(),
        category: Category::Mug.into(),
        task: "pour water from the mug".into(),
    });
    p
}

fn grasp_model() -> Arc<dyn GraspModel> {
    Arc::new(FlowGraspModel::load(&GraspModelSpec::default()).unwrap())
}

#[test]
fn grasps_are_stage_9_cached_measured_and_replayed() {
    let mut p = mug_pipeline(4);
    // Without a grasp model stage 9 fails on its own; stages 0-8 stand.
    let err = p.run_quiet(Stage::Grasp).unwrap_err();
    assert_eq!(err.stage, Stage::Grasp);
    assert!(matches!(*err.source, StageError::NoGraspModel), "{err}");
    assert!(p.restore_output().is_some() && p.grasp_output().is_none());

    p.set_grasp_model(Some(grasp_model()));
    p.run_quiet(Stage::Grasp).unwrap();
    assert_eq!(p.recomputed(), &[Stage::Grasp], "0-8 came from the cache");
    let first = p.grasp_output().unwrap().clone();
    assert_eq!(first.grasps.len(), 4);
    assert_eq!(first.against, ObjectKind::Cloud);
    // The mug's prior is fitted, so its up axis came from there.
    assert_eq!(first.up_source, UpSource::Prior);
    assert_eq!(
        first.shape.len(),
        p.restore_output().unwrap().restored.len()
    );

    // K changes: stage 9 alone re-runs.
    p.params.grasp.k = 5;
    p.run_quiet(Stage::Grasp).unwrap();
    assert_eq!(p.recomputed(), &[Stage::Grasp]);
    assert_eq!(p.grasp_output().unwrap().grasps.len(), 5);
    // Nothing changed: nothing re-runs.
    p.run_quiet(Stage::Grasp).unwrap();
    assert!(p.recomputed().is_empty());

    // The object mesh: the metrics measure against it, and only stage 9 re-runs.
    let mesh_path = asset("objects/pybullet_mug.obj");
    let object = GraspObject::new(read_mesh(&mesh_path).unwrap(), "mug").unwrap();
    p.set_object(Some(Arc::new(object)));
    p.run_quiet(Stage::Grasp).unwrap();
    assert_eq!(p.recomputed(), &[Stage::Grasp]);
    let measured = p.grasp_output().unwrap();
    assert_eq!(measured.against, ObjectKind::Mesh);
    assert!(measured.object.is_some());

    // A session with grasps (and the object) replays them bit for bit.
    let dir = tempfile::tempdir().unwrap();
    let session_path = dir.path().join("s.json");
    let s = Session::record(
        &p,
        &asset("samples/pybullet_mug_partial.ply"),
        Some(&mesh_path),
        1.0,
        Stage::Grasp,
        &session_path,
    )
    .unwrap();
    assert!(s.results.iter().any(|f| f.stage == Stage::Grasp));
    assert!(
        s.grasp_model
            .as_deref()
            .is_some_and(|m| m.starts_with("flowgrasp:"))
    );
    s.save(&session_path).unwrap();
    let loaded = Session::load(&session_path).unwrap();
    assert_eq!(loaded, s);
    let r = loaded
        .replay(
            &session_path,
            Some(Arc::new(Dae::load_default().unwrap())),
            Some(grasp_model()),
        )
        .unwrap();
    assert!(r.identical(), "mismatched {:?}", r.mismatched);
    assert!(r.matched.contains(&Stage::Grasp));
}
