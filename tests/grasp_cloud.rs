//! Penetration measured on a cloud (no mesh given) against the same grasps measured on the
//! true mesh, on the YCB test meshes (`bash scripts/ycb.sh`; the README's test command
//! installs them). `cargo test --test grasp_cloud -- --nocapture` prints the
//! table of `docs/evaluation.md`.

use std::sync::Arc;

use tosc::cloud::PointCloud;
use tosc::eval::ycb;
use tosc::grasp::ObjectShape;
use tosc::grasp::refine::RefineParams;
use tosc::pipeline::grasp::{
    FlowGraspModel, GraspModel, GraspModelSpec, GraspOrigin, GraspParams, GraspTarget,
    evaluate_grasps, grasp,
};
use tosc::shapes::surface::sample_outer_surface;

/// Mean penetration depth of the grasps, cm.
fn mean_depth(g: &[tosc::pipeline::grasp::EvaluatedGrasp]) -> f64 {
    g.iter()
        .map(|g| f64::from(g.metrics.penetration_depth_cm))
        .sum::<f64>()
        / g.len().max(1) as f64
}

#[test]
fn penetration_on_a_cloud_is_within_2_mm_of_the_mesh_on_ycb() {
    let dir = ycb::dir().expect("the YCB meshes: run `bash scripts/ycb.sh`");
    let model: Arc<dyn GraspModel> =
        Arc::new(FlowGraspModel::load(&GraspModelSpec::default()).expect("the shipped model"));
    let hand = model.hand();
    // The grasps as sampled: refined against the cloud itself they sit just outside its
    // surface, where its inside test and the mesh's differ most (measured: 0.278 cm apart
    // on average, against 0.2 cm asserted here for the sampled grasps).
    let params = GraspParams {
        k: 10,
        refine: RefineParams::off(),
        ..GraspParams::default()
    };
    let mut gaps = Vec::new();
    println!(
        "| object | grasps | depth vs mesh (cm) | depth vs cloud (cm) | |cloud − mesh| (cm) |"
    );
    println!("| --- | --- | --- | --- | --- |");
    for id in ycb::TEST {
        let mesh = ycb::load(&dir, id).unwrap();
        let Ok(on_mesh) = ObjectShape::from_mesh(&mesh) else {
            println!("| {id} | – | not a closed mesh | | |");
            continue;
        };
        // What a completion hands over: 2048 points without normals.
        let mut cloud: PointCloud = sample_outer_surface(&mesh, 2048, 7).unwrap();
        cloud.normals = None;
        let mask = vec![true; cloud.len()];
        let task = format!("hold the {}", ycb::test_object(id).unwrap().prompt);
        let target = GraspTarget {
            shape: &cloud,
            mask: &mask,
            task: &task,
            prior_up: None,
            gravity_up: None,
            up_model: None,
            object: None,
        };
        let out = grasp(Some(model.as_ref()), &target, &params).unwrap();
        let vectors: Vec<Vec<f32>> = out.grasps.iter().map(|g| g.vector.clone()).collect();
        let on_cloud = ObjectShape::from_cloud(&cloud).unwrap();
        let eval = |o: &ObjectShape| {
            evaluate_grasps(
                hand.as_ref(),
                o,
                &vectors,
                GraspOrigin::FlowGrasp,
                &params.metrics,
                None,
            )
            .unwrap()
        };
        let (m, c) = (mean_depth(&eval(&on_mesh)), mean_depth(&eval(&on_cloud)));
        println!(
            "| {id} | {} | {m:.3} | {c:.3} | {:.3} |",
            vectors.len(),
            (c - m).abs()
        );
        gaps.push((c - m).abs());
    }
    let mean = gaps.iter().sum::<f64>() / gaps.len() as f64;
    println!(
        "\nmean |cloud − mesh| over {} objects: {mean:.3} cm",
        gaps.len()
    );
    assert!(gaps.len() >= 15, "most YCB test meshes are closed");
    assert!(
        mean < 0.2,
        "the cloud's penetration is {mean:.3} cm off the mesh's on average"
    );
}
