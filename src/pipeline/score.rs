//! Stage 7: the plausibility of each fused candidate from a shape model's posterior
//! (the paper's 3D DAE, Eq. 7): `s = sigmoid(KL(d‖N(1,1)) − KL(d‖N(0,1)))`. For a diagonal
//! Gaussian `d = N(μ, σ)` the σ terms cancel and `s = sigmoid(Σ_j (½ − μ_j))`; the
//! per-dimension terms `½ − μ_j` are kept for the UI, since they are what a researcher
//! debugging a ranking needs to see.
//!
//! The model is a plug-in ([`ShapeModel`]); the DAE of `models::dae` implements it. With
//! no model the stage fails with [`StageError::NoModel`] and every earlier result stands.
//! Scoring needs only the model's encoder: the restoration (its decoder, most of its cost)
//! runs in stage 8 for the one candidate chosen, as in the paper.
//!
//! **Canonical frame.** A shape model learns shapes in its category's canonical pose (the
//! shipped DAE: the procedural library's, standing along +y with the category's own
//! heading), and a real scan is in the camera's frame: a mug on its side or turned about its
//! axis looks implausible to it whatever its shape (the README's mug scored 0.0003 with the
//! true pose, 0.9985 when turned into the template's). So with a fitted prior the stage turns
//! every candidate by the prior's rotation R⁻¹ (about the origin; the model normalises
//! position and scale) before the model sees it; stage 8 restores in the same frame and
//! turns the restored cloud back by R.

use serde::{Deserialize, Serialize};

use super::{FuseOutput, StageError};

/// What a shape model says about one cloud's plausibility.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Evaluation {
    /// Posterior mean μ (one value per latent dimension).
    pub mu: Vec<f32>,
    /// Posterior standard deviation σ.
    pub sigma: Vec<f32>,
    /// Plausibility s ∈ (0, 1).
    pub plausibility: f32,
}

/// A model that scores and restores candidate clouds (the DAE).
pub trait ShapeModel: Send + Sync {
    /// A name that identifies the model and its weights (part of the cache key: another
    /// model re-runs scoring).
    fn name(&self) -> String;

    /// Scores a batch of clouds (each `N_can` points, metres): stage 7.
    ///
    /// # Errors
    /// [`StageError::Model`] (or any stage error) when the model cannot run.
    fn evaluate(&self, clouds: &[Vec<[f32; 3]>]) -> Result<Vec<Evaluation>, StageError>;

    /// Restores one cloud (`P_restore`, in the cloud's frame): stage 8.
    ///
    /// # Errors
    /// As [`ShapeModel::evaluate`].
    fn restore(&self, cloud: &[[f32; 3]]) -> Result<Vec<[f32; 3]>, StageError>;

    /// Whether the model wants the candidates in the canonical frame of the fitted prior
    /// (the default: a learned model knows its training data's pose) or as observed (a
    /// model that compares them with something in the observation's frame).
    fn canonical(&self) -> bool {
        true
    }
}

/// Stage 7's result.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ScoreOutput {
    /// The model that scored.
    pub model: String,
    /// One evaluation per fused candidate.
    pub evaluations: Vec<Evaluation>,
    /// Per candidate, the per-dimension terms `½ − μ_j` of Eq. 7's logit.
    pub kl_terms: Vec<Vec<f32>>,
    /// The most plausible candidate (first on ties).
    pub best: usize,
    /// The rotation R (row-major) of the canonical frame the candidates were scored in
    /// (the fitted prior's; a candidate p was evaluated as Rᵀp), `None` when scored as given.
    #[serde(default)]
    pub frame: Option<[[f64; 3]; 3]>,
}

/// `R p` for a row-major rotation, `Rᵀ p` with `transpose`.
pub(super) fn turn(r: &[[f64; 3]; 3], p: [f32; 3], transpose: bool) -> [f32; 3] {
    let v = [f64::from(p[0]), f64::from(p[1]), f64::from(p[2])];
    let m = |i: usize, j: usize| if transpose { r[j][i] } else { r[i][j] };
    std::array::from_fn(|i| (m(i, 0) * v[0] + m(i, 1) * v[1] + m(i, 2) * v[2]) as f32)
}

/// Scores every fused candidate, in the canonical frame `frame` (the fitted prior's
/// rotation, see the module docs) when given and the model wants it
/// ([`ShapeModel::canonical`]).
///
/// # Errors
/// [`StageError::NoModel`] without a model; the model's errors; [`StageError::Model`] when
/// it returns the wrong number of evaluations or a non-finite plausibility.
pub fn run(
    model: Option<&dyn ShapeModel>,
    fused: &FuseOutput,
    frame: Option<&[[f64; 3]; 3]>,
) -> Result<ScoreOutput, StageError> {
    let model = model.ok_or(StageError::NoModel)?;
    let frame = frame.filter(|_| model.canonical());
    let clouds: Vec<Vec<[f32; 3]>> = fused
        .candidates
        .iter()
        .map(|c| match frame {
            Some(r) => c.positions.iter().map(|&p| turn(r, p, true)).collect(),
            None => c.positions.clone(),
        })
        .collect();
    let evaluations = model.evaluate(&clouds)?;
    if evaluations.len() != clouds.len() {
        return Err(StageError::Model(format!(
            "{} returned {} evaluations for {} candidates",
            model.name(),
            evaluations.len(),
            clouds.len()
        )));
    }
    if let Some(i) = evaluations.iter().position(|e| !e.plausibility.is_finite()) {
        return Err(StageError::Model(format!(
            "{} gave candidate {i} a non-finite plausibility",
            model.name()
        )));
    }
    // Ranked by the logit Σ(½ − μ_j), which orders exactly as the plausibility does but
    // does not saturate: in f32 the sigmoid is 1.0 for every logit above ≈ 17.
    let logits: Vec<f64> = evaluations
        .iter()
        .map(|e| e.mu.iter().map(|&m| 0.5 - f64::from(m)).sum())
        .collect();
    let best = (0..logits.len()).fold(0, |b, i| if logits[i] > logits[b] { i } else { b });
    let kl_terms = evaluations
        .iter()
        .map(|e| e.mu.iter().map(|m| 0.5 - m).collect())
        .collect();
    Ok(ScoreOutput {
        model: model.name(),
        evaluations,
        kl_terms,
        best,
        frame: frame.copied(),
    })
}

/// Eq. 7 for a diagonal Gaussian posterior: `sigmoid(Σ_j (½ − μ_j))` (σ cancels).
#[must_use]
pub fn plausibility_from_mu(mu: &[f32]) -> f32 {
    let logit: f64 = mu.iter().map(|&m| 0.5 - f64::from(m)).sum();
    (1.0 / (1.0 + (-logit).exp())) as f32
}

/// The shipped DAE (or a user's ONNX export) as the pipeline's shape model.
impl ShapeModel for crate::models::dae::Dae {
    /// `dae:FILE@DIGEST`: the file name and its content hash, not its path, so that a
    /// session recorded in one checkout replays in another.
    fn name(&self) -> String {
        let file = self.path().file_name().map_or_else(
            || self.path().display().to_string(),
            |f| f.to_string_lossy().into_owned(),
        );
        format!("dae:{file}@{}", self.digest())
    }

    fn evaluate(&self, clouds: &[Vec<[f32; 3]>]) -> Result<Vec<Evaluation>, StageError> {
        self.score_batch(clouds)
            .map(|v| {
                v.into_iter()
                    .map(|o| Evaluation {
                        mu: o.mu,
                        sigma: o.sigma,
                        plausibility: o.plausibility,
                    })
                    .collect()
            })
            .map_err(|e| StageError::Model(e.to_string()))
    }

    fn restore(&self, cloud: &[[f32; 3]]) -> Result<Vec<[f32; 3]>, StageError> {
        self.run(cloud)
            .map(|o| o.restored)
            .map_err(|e| StageError::Model(e.to_string()))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::cloud::PointCloud;

    /// Records what it was given; restores every point to itself shifted by +1 in its x.
    struct Echo(std::sync::Mutex<Vec<Vec<[f32; 3]>>>);

    impl ShapeModel for Echo {
        fn name(&self) -> String {
            "echo".into()
        }
        fn evaluate(&self, clouds: &[Vec<[f32; 3]>]) -> Result<Vec<Evaluation>, StageError> {
            self.0.lock().unwrap().extend(clouds.iter().cloned());
            Ok(clouds
                .iter()
                .map(|_| Evaluation {
                    mu: vec![0.0; 2],
                    sigma: vec![1.0; 2],
                    plausibility: 0.7,
                })
                .collect())
        }
        fn restore(&self, cloud: &[[f32; 3]]) -> Result<Vec<[f32; 3]>, StageError> {
            self.0.lock().unwrap().push(cloud.to_vec());
            Ok(cloud.iter().map(|p| [p[0] + 1.0, p[1], p[2]]).collect())
        }
    }

    /// [`Echo`] in the observation's frame.
    struct Observed(Echo);

    impl ShapeModel for Observed {
        fn name(&self) -> String {
            "observed".into()
        }
        fn evaluate(&self, clouds: &[Vec<[f32; 3]>]) -> Result<Vec<Evaluation>, StageError> {
            self.0.evaluate(clouds)
        }
        fn restore(&self, cloud: &[[f32; 3]]) -> Result<Vec<[f32; 3]>, StageError> {
            self.0.restore(cloud)
        }
        fn canonical(&self) -> bool {
            false
        }
    }

    #[test]
    fn candidates_are_scored_in_the_canonical_frame() {
        // R turns the canonical +y (up) to the scan's +z: columns are R's images of x, y, z.
        let r = [[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]];
        let pts = vec![[0.0, 0.0, 2.0], [1.0, 0.0, 0.0]];
        let fused = FuseOutput {
            candidates: vec![PointCloud::from_positions(pts.clone())],
            fill_distance: 0.0,
        };
        let model = Echo(std::sync::Mutex::new(Vec::new()));
        let out = run(Some(&model), &fused, Some(&r)).unwrap();
        // The model saw the scan's up (+z) as its own up (+y).
        assert_eq!(
            model.0.lock().unwrap()[0],
            vec![[0.0, 2.0, 0.0], [1.0, 0.0, 0.0]]
        );
        assert_eq!(out.frame, Some(r));
        // Without a frame the clouds go as given.
        let out = run(Some(&model), &fused, None).unwrap();
        assert_eq!(model.0.lock().unwrap()[1], pts);
        assert_eq!(out.frame, None);
        // So they do for a model that works in the observation's frame.
        let observed = Observed(Echo(std::sync::Mutex::new(Vec::new())));
        let out = run(Some(&observed), &fused, Some(&r)).unwrap();
        assert_eq!(observed.0.0.lock().unwrap()[0], pts);
        assert_eq!(out.frame, None);
    }
}
