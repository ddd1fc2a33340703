//! FlowGrasp training data with real meshes (`tosc dataset grasps --ycb-train-share`): only
//! the YCB train split serves, a real object's task region is the benchmark's height rule
//! and its sentence names it, its grasps pass the data set's filter against the mesh, and a
//! share of 0 is the procedural set exactly.

use tosc::dataset::grasps::{
    GraspDataParams, GraspSource, GraspStream, grasp_object, grasp_object_from,
};
use tosc::eval::ycb;
use tosc::grasp::synth::SynthParams;
use tosc::hand::shadow::ShadowHand;

fn params() -> GraspDataParams {
    GraspDataParams {
        grasps_per_object: 4,
        synth: SynthParams {
            starts: 12,
            ..tosc::dataset::grasps::dataset_synth_params()
        },
        ..GraspDataParams::default()
    }
}

#[test]
fn real_objects_come_from_the_train_split_with_valid_grasps() {
    let dir = ycb::dir().expect("the YCB meshes: run `bash scripts/ycb.sh`");
    let real = tosc::dataset::dae::RealMeshes::ycb_train(&dir).expect("the train split loads");
    let hand = ShadowHand::load_default().expect("the bundled hand");
    let stream = GraspStream {
        seed: 3,
        real: Some(&real),
        real_share: 1.0,
    };
    let p = params();
    for index in 0..2 {
        let o = grasp_object_from(&hand, &stream, index, &p).expect("a real object");
        let GraspSource::Real { id } = &o.source else {
            panic!("a share of 1 drew {:?}", o.source);
        };
        assert!(!ycb::TEST.contains(&id.as_str()), "{id} is a test object");
        assert!(o.sentence.contains(&ycb::object_name(id)), "{}", o.sentence);
        let on = o.mask.iter().filter(|&&m| m).count();
        // The height rule marks a band: a quarter (use) to two fifths (hold) of the height.
        assert!(
            on > 100 && on < o.mask.len() - 100,
            "{id}: {on} task points"
        );
        assert!(!o.grasps.is_empty(), "{id}: no grasp passed the filter");
        assert_eq!(o.metrics.len(), o.grasps.len());
        for m in &o.metrics {
            // Measured against the mesh, as the benchmark measures.
            assert!(
                m.contact && m.penetration_depth_cm <= 1.0 + 1e-3,
                "{id}: {m:?}"
            );
        }
    }
}

#[test]
fn a_share_of_zero_is_the_procedural_set() {
    let hand = ShadowHand::load_default().expect("the bundled hand");
    let p = params();
    let plain = grasp_object(&hand, 4, 0, &p).expect("object 0");
    let stream = GraspStream {
        seed: 4,
        real: None,
        real_share: 0.0,
    };
    let same = grasp_object_from(&hand, &stream, 0, &p).expect("object 0");
    assert_eq!(plain, same);
    assert!(matches!(same.source, GraspSource::Procedural { .. }));
}
