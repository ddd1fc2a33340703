//! Stage 8: the restored shape `P_restore` of the chosen candidate — the most plausible
//! one, or the user's choice (`RestoreParams::choose`, stored in sessions). Only this
//! candidate goes through the model's decoder (stage 7 ran its encoder on all of them),
//! in the frame stage 7 scored it in (the fitted prior's canonical frame, turned back
//! after), so a change of choice re-runs nothing but this, for one cloud. The restored
//! cloud gets the chosen candidate's `task` mask, carried over point by point (nearest
//! fused point).

use serde::{Deserialize, Serialize};

use super::score::turn;
use super::{FuseOutput, ScoreOutput, ShapeModel, StageError};
use crate::cloud::{Attribute, PointCloud};
use crate::geom::kdtree::KdTree;

/// The task-region mask attribute (as on the fused candidates).
use crate::cloud::TASK;

/// Parameters of stage 8.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(default)]
pub struct RestoreParams {
    /// The user's choice of candidate (`None` = the most plausible, default).
    pub choose: Option<usize>,
}

/// Stage 8's result.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RestoreOutput {
    /// The chosen candidate.
    pub chosen: usize,
    /// Whether the user chose it (else the score did).
    pub user_choice: bool,
    /// Its plausibility.
    pub plausibility: f32,
    /// `P_restore`.
    pub restored: PointCloud,
}

/// Picks the candidate and restores it with `model` (the one that scored).
///
/// # Errors
/// [`StageError::NoModel`] without a model; [`StageError::Invalid`] for a choice past the
/// candidates; the model's errors; [`StageError::Model`] for an empty or non-finite
/// restoration.
pub fn run(
    model: Option<&dyn ShapeModel>,
    fused: &FuseOutput,
    score: &ScoreOutput,
    params: &RestoreParams,
) -> Result<RestoreOutput, StageError> {
    let model = model.ok_or(StageError::NoModel)?;
    let n = fused.candidates.len().min(score.evaluations.len());
    let chosen = params.choose.unwrap_or(score.best);
    let (Some(e), Some(source)) = (score.evaluations.get(chosen), fused.candidates.get(chosen))
    else {
        return Err(StageError::Invalid(format!(
            "candidate {chosen} chosen, but there are {n}"
        )));
    };
    let frame = score.frame_of(chosen);
    let frame = frame.as_ref();
    let cloud: Vec<[f32; 3]> = match frame {
        Some(r) => source.positions.iter().map(|&p| turn(r, p, true)).collect(),
        None => source.positions.clone(),
    };
    let mut points = model.restore(&cloud)?;
    if points.is_empty() {
        return Err(StageError::Model(format!(
            "{} restored candidate {chosen} to an empty cloud",
            score.model
        )));
    }
    if points.iter().flatten().any(|v| !v.is_finite()) {
        return Err(StageError::Model(format!(
            "{} restored candidate {chosen} to non-finite points",
            score.model
        )));
    }
    if let Some(r) = frame {
        for q in &mut points {
            *q = turn(r, *q, false);
        }
    }
    let mut restored = PointCloud::from_positions(points);
    // The task region carries over from the chosen fused candidate (nearest point): the
    // grasp stage needs it on the shape it grasps.
    if let Some(Attribute::Mask(mask)) = source.attributes.get(TASK) {
        let tree = KdTree::new(&source.positions);
        let transferred = restored
            .positions
            .iter()
            .map(|p| {
                tree.nearest(p)
                    .is_some_and(|nb| mask.get(nb.index) == Some(&true))
            })
            .collect();
        restored
            .attributes
            .insert(TASK.to_owned(), Attribute::Mask(transferred));
    }
    Ok(RestoreOutput {
        chosen,
        user_choice: params.choose.is_some(),
        plausibility: e.plausibility,
        restored,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::pipeline::Evaluation;

    /// Records what it restores; restores every point to itself shifted by +1 in its x.
    struct Shift(std::sync::Mutex<Vec<Vec<[f32; 3]>>>);

    impl ShapeModel for Shift {
        fn name(&self) -> String {
            "shift".into()
        }
        fn evaluate(&self, clouds: &[Vec<[f32; 3]>]) -> Result<Vec<Evaluation>, StageError> {
            Ok(clouds
                .iter()
                .map(|_| Evaluation {
                    mu: vec![0.0],
                    sigma: vec![1.0],
                    plausibility: 0.5,
                })
                .collect())
        }
        fn restore(&self, cloud: &[[f32; 3]]) -> Result<Vec<[f32; 3]>, StageError> {
            self.0.lock().unwrap().push(cloud.to_vec());
            Ok(cloud.iter().map(|p| [p[0] + 1.0, p[1], p[2]]).collect())
        }
    }

    fn score(best: usize, n: usize, frame: Option<[[f64; 3]; 3]>) -> ScoreOutput {
        let e = Evaluation {
            mu: vec![0.0],
            sigma: vec![1.0],
            plausibility: 0.5,
        };
        ScoreOutput {
            model: "shift".into(),
            evaluations: vec![e; n],
            kl_terms: vec![vec![0.5]; n],
            best,
            frame,
            frames: Vec::new(),
        }
    }

    #[test]
    fn only_the_chosen_candidate_is_restored_in_the_scoring_frame() {
        // R turns the canonical +y (up) to the scan's +z.
        let r = [[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]];
        let mut a = PointCloud::from_positions(vec![[0.0, 0.0, 2.0], [1.0, 0.0, 0.0]]);
        a.attributes
            .insert(TASK.into(), Attribute::Mask(vec![true, false]));
        let b = PointCloud::from_positions(vec![[5.0, 5.0, 5.0]]);
        let fused = FuseOutput {
            candidates: vec![b, a],
            fill_distance: 0.0,
            carved: Vec::new(),
        };
        let model = Shift(std::sync::Mutex::new(Vec::new()));
        let out = run(
            Some(&model),
            &fused,
            &score(1, 2, Some(r)),
            &RestoreParams::default(),
        )
        .unwrap();
        assert_eq!(out.chosen, 1);
        assert!(!out.user_choice);
        // One cloud went through the model, turned into its frame (scan +z → model +y).
        let seen = model.0.lock().unwrap().clone();
        assert_eq!(seen, vec![vec![[0.0, 2.0, 0.0], [1.0, 0.0, 0.0]]]);
        // The +1 along the model's x (the scan's x) comes back in the scan's frame, with
        // the candidate's task mask.
        assert_eq!(
            out.restored.positions,
            vec![[1.0, 0.0, 2.0], [2.0, 0.0, 0.0]]
        );
        assert_eq!(
            out.restored.attributes.get(TASK),
            Some(&Attribute::Mask(vec![true, false]))
        );
        // The user's choice wins; a choice past the candidates is named.
        let out = run(
            Some(&model),
            &fused,
            &score(1, 2, None),
            &RestoreParams { choose: Some(0) },
        )
        .unwrap();
        assert!(out.user_choice);
        assert_eq!(out.restored.positions, vec![[6.0, 5.0, 5.0]]);
        let e = run(
            Some(&model),
            &fused,
            &score(1, 2, None),
            &RestoreParams { choose: Some(2) },
        )
        .unwrap_err();
        assert!(e.to_string().contains("candidate 2 chosen"), "{e}");
        assert!(matches!(
            run(None, &fused, &score(1, 2, None), &RestoreParams::default()),
            Err(StageError::NoModel)
        ));
    }
}
