//! Stage 7: the plausibility of each fused candidate from a shape model's posterior
//! (the paper's 3D DAE, Eq. 7): `s = sigmoid(KL(d‖N(1,1)) − KL(d‖N(0,1)))`. For a diagonal
//! Gaussian `d = N(μ, σ)` the σ terms cancel and `s = sigmoid(Σ_j (½ − μ_j))`; the
//! per-dimension terms `½ − μ_j` are kept for the UI, since they are what a researcher
//! debugging a ranking needs to see.
//!
//! The model is a plug-in ([`ShapeModel`]); the DAE of `models::dae` implements it. With
//! no model the stage fails with [`StageError::NoModel`] and every earlier result stands.

use serde::{Deserialize, Serialize};

use super::{FuseOutput, StageError};

/// What a shape model says about one cloud.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Evaluation {
    /// Posterior mean μ (one value per latent dimension).
    pub mu: Vec<f32>,
    /// Posterior standard deviation σ.
    pub sigma: Vec<f32>,
    /// Plausibility s ∈ (0, 1).
    pub plausibility: f32,
    /// The restored cloud `P_restore`.
    pub restored: Vec<[f32; 3]>,
}

/// A model that scores and restores candidate clouds (the DAE).
pub trait ShapeModel: Send + Sync {
    /// A name that identifies the model and its weights (part of the cache key: another
    /// model re-runs scoring).
    fn name(&self) -> String;

    /// Evaluates a batch of clouds (each `N_can` points, object frame, metres).
    ///
    /// # Errors
    /// [`StageError::Model`] (or any stage error) when the model cannot run.
    fn evaluate(&self, clouds: &[Vec<[f32; 3]>]) -> Result<Vec<Evaluation>, StageError>;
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
}

/// Scores every fused candidate.
///
/// # Errors
/// [`StageError::NoModel`] without a model; the model's errors; [`StageError::Model`] when
/// it returns the wrong number of evaluations or a non-finite plausibility.
pub fn run(model: Option<&dyn ShapeModel>, fused: &FuseOutput) -> Result<ScoreOutput, StageError> {
    let model = model.ok_or(StageError::NoModel)?;
    let clouds: Vec<Vec<[f32; 3]>> = fused
        .candidates
        .iter()
        .map(|c| c.positions.clone())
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
        self.run_batch(clouds)
            .map(|v| {
                v.into_iter()
                    .map(|o| Evaluation {
                        mu: o.mu,
                        sigma: o.sigma,
                        plausibility: o.plausibility,
                        restored: o.restored,
                    })
                    .collect()
            })
            .map_err(|e| StageError::Model(e.to_string()))
    }
}
