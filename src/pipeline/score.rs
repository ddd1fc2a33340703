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
    /// (the fitted prior's; a candidate p was evaluated as Rᵀp), `None` when scored as given
    /// or each in its own found frame ([`ScoreOutput::frames`]).
    #[serde(default)]
    pub frame: Option<[[f64; 3]; 3]>,
    /// Without a prior, each candidate's own canonical frame ([`find_frame`]), in order;
    /// empty otherwise.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub frames: Vec<FoundFrame>,
}

impl ScoreOutput {
    /// The rotation candidate `i` was scored in (and is restored in), if any.
    #[must_use]
    pub fn frame_of(&self, i: usize) -> Option<[[f64; 3]; 3]> {
        self.frame
            .or_else(|| self.frames.get(i).map(|f| f.rotation))
    }
}

/// Which frame stage 7 scores the candidates in.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum ScoreFrame<'a> {
    /// The fitted prior's rotation R (module docs).
    Prior(&'a [[f64; 3]; 3]),
    /// No prior: each candidate in the frame the model finds for it ([`find_frame`]).
    Search,
    /// As given.
    AsGiven,
}

/// `R p` for a row-major rotation, `Rᵀ p` with `transpose`.
#[must_use]
pub fn turn(r: &[[f64; 3]; 3], p: [f32; 3], transpose: bool) -> [f32; 3] {
    let v = [f64::from(p[0]), f64::from(p[1]), f64::from(p[2])];
    let m = |i: usize, j: usize| if transpose { r[j][i] } else { r[i][j] };
    std::array::from_fn(|i| (m(i, 0) * v[0] + m(i, 1) * v[1] + m(i, 2) * v[2]) as f32)
}

/// Scores every fused candidate in `frame` (the fitted prior's rotation, see the module
/// docs, or each candidate's found frame) when the model wants a canonical frame
/// ([`ShapeModel::canonical`]), else as given.
///
/// # Errors
/// [`StageError::NoModel`] without a model; the model's errors; [`StageError::Model`] when
/// it returns the wrong number of evaluations or a non-finite plausibility.
pub fn run(
    model: Option<&dyn ShapeModel>,
    fused: &FuseOutput,
    frame: ScoreFrame<'_>,
) -> Result<ScoreOutput, StageError> {
    let model = model.ok_or(StageError::NoModel)?;
    let frame = if model.canonical() {
        frame
    } else {
        ScoreFrame::AsGiven
    };
    let frames = match frame {
        ScoreFrame::Search => fused
            .candidates
            .iter()
            .map(|c| find_frame(model, &c.positions))
            .collect::<Result<Vec<_>, _>>()?,
        _ => Vec::new(),
    };
    let prior = match frame {
        ScoreFrame::Prior(r) => Some(*r),
        _ => None,
    };
    let clouds: Vec<Vec<[f32; 3]>> = fused
        .candidates
        .iter()
        .enumerate()
        .map(
            |(i, c)| match prior.or_else(|| frames.get(i).map(|f| f.rotation)) {
                Some(r) => c.positions.iter().map(|&p| turn(&r, p, true)).collect(),
                None => c.positions.clone(),
            },
        )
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
    let logits: Vec<f64> = evaluations.iter().map(|e| logit(&e.mu)).collect();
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
        frame: prior,
        frames,
    })
}

/// A canonical frame found for a cloud by the model itself ([`find_frame`]).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FoundFrame {
    /// The rotation R (row-major): the cloud's point p is evaluated as Rᵀp, so R's middle
    /// column is the model's up (+y) in the cloud's frame.
    pub rotation: [[f64; 3]; 3],
    /// The logit `Σ(½ − μ_j)` in that frame.
    pub logit: f64,
    /// The logit of the cloud as given, for comparison.
    pub logit_as_given: f64,
    /// Which axes the winning frame is built on: `"given"` (the cloud's own axes) or
    /// `"principal"` (its principal axes).
    pub basis: String,
}

impl FoundFrame {
    /// The model's up (+y) in the cloud's frame.
    #[must_use]
    pub fn up(&self) -> [f64; 3] {
        [
            self.rotation[0][1],
            self.rotation[1][1],
            self.rotation[2][1],
        ]
    }
}

/// The canonical frame of a cloud that comes with no fitted prior (`tosc score`, an
/// imported or external candidate): the orientation, among the 24 axis-aligned turns of the
/// cloud's own axes and the 24 of its principal axes, in which the model finds it most
/// plausible. A learned model knows its data's pose (standing along +y), so the search asks
/// it which way the cloud stands; 48 orientations cover every up direction along either
/// set of axes and four headings about each. A shape that is implausible in every pose
/// stays implausible; what the search removes is the pose's effect on the score.
///
/// # Errors
/// The model's errors; [`StageError::Invalid`] for an empty cloud.
pub fn find_frame(model: &dyn ShapeModel, cloud: &[[f32; 3]]) -> Result<FoundFrame, StageError> {
    if cloud.is_empty() {
        return Err(StageError::Invalid(
            "a canonical frame needs at least one point".into(),
        ));
    }
    let principal = crate::geom::pca::PrincipalFrame::of(cloud)
        .map_or_else(|_| nalgebra::Matrix3::identity(), |f| f.axes);
    // Evaluated as C·B·p for each cube turn C of the basis B (rows: the axes), so the
    // rotation recorded is R = (C·B)ᵀ.
    let mut frames = Vec::with_capacity(48);
    for (name, base) in [
        ("given", nalgebra::Matrix3::identity()),
        ("principal", principal),
    ] {
        for c in crate::geom::icp::axis_maps(true) {
            let r = (c * base).transpose();
            frames.push((
                name,
                std::array::from_fn(|i| std::array::from_fn(|j| r[(i, j)])),
            ));
        }
    }
    let clouds: Vec<Vec<[f32; 3]>> = frames
        .iter()
        .map(|(_, r)| cloud.iter().map(|&p| turn(r, p, true)).collect())
        .collect();
    let logits = pose_logits(model, &clouds, "orientations")?;
    let best = (0..logits.len()).fold(0, |b, i| if logits[i] > logits[b] { i } else { b });
    Ok(FoundFrame {
        rotation: frames[best].1,
        logit: logits[best],
        logit_as_given: logits[0],
        basis: frames[best].0.to_owned(),
    })
}

/// The logit `Σ_j (½ − μ_j)` of Eq. 7, which orders as the plausibility does without
/// saturating.
#[must_use]
pub fn logit(mu: &[f32]) -> f64 {
    mu.iter().map(|&m| 0.5 - f64::from(m)).sum()
}

/// The model's logit for each of `clouds` (one cloud per pose of one shape: `what` names
/// them in the error).
///
/// # Errors
/// The model's errors; [`StageError::Model`] for a missing or non-finite score.
pub(crate) fn pose_logits(
    model: &dyn ShapeModel,
    clouds: &[Vec<[f32; 3]>],
    what: &str,
) -> Result<Vec<f64>, StageError> {
    let logits: Vec<f64> = model
        .evaluate(clouds)?
        .iter()
        .map(|e| logit(&e.mu))
        .collect();
    if logits.len() != clouds.len() || logits.iter().any(|l| !l.is_finite()) {
        return Err(StageError::Model(format!(
            "{} gave {} finite scores for {} {what}",
            model.name(),
            logits.iter().filter(|l| l.is_finite()).count(),
            clouds.len()
        )));
    }
    Ok(logits)
}

/// Eq. 7 for a diagonal Gaussian posterior: `sigmoid(Σ_j (½ − μ_j))` (σ cancels).
#[must_use]
pub fn plausibility_from_mu(mu: &[f32]) -> f32 {
    (1.0 / (1.0 + (-logit(mu)).exp())) as f32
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
            carved: Vec::new(),
        };
        let model = Echo(std::sync::Mutex::new(Vec::new()));
        let out = run(Some(&model), &fused, ScoreFrame::Prior(&r)).unwrap();
        // The model saw the scan's up (+z) as its own up (+y).
        assert_eq!(
            model.0.lock().unwrap()[0],
            vec![[0.0, 2.0, 0.0], [1.0, 0.0, 0.0]]
        );
        assert_eq!(out.frame, Some(r));
        // Without a frame the clouds go as given.
        let out = run(Some(&model), &fused, ScoreFrame::AsGiven).unwrap();
        assert_eq!(model.0.lock().unwrap()[1], pts);
        assert_eq!(out.frame, None);
        // So they do for a model that works in the observation's frame.
        let observed = Observed(Echo(std::sync::Mutex::new(Vec::new())));
        let out = run(Some(&observed), &fused, ScoreFrame::Prior(&r)).unwrap();
        assert_eq!(observed.0.0.lock().unwrap()[0], pts);
        assert_eq!(out.frame, None);
    }

    /// Likes clouds that stand tall along +y with their mass at the bottom (a thin top).
    struct Upright;

    impl ShapeModel for Upright {
        fn name(&self) -> String {
            "upright".into()
        }
        fn evaluate(&self, clouds: &[Vec<[f32; 3]>]) -> Result<Vec<Evaluation>, StageError> {
            Ok(clouds
                .iter()
                .map(|c| {
                    let n = c.len() as f32;
                    let mean_y = c.iter().map(|p| p[1]).sum::<f32>() / n;
                    let var = |k: usize| c.iter().map(|p| p[k] * p[k]).sum::<f32>() / n;
                    let skew = c.iter().map(|p| (p[1] - mean_y).powi(3)).sum::<f32>() / n;
                    // logit = ½ − μ: tall along y and skewed upwards is plausible.
                    let mu = 0.5 - (var(1) - var(0).max(var(2)) + skew);
                    Evaluation {
                        mu: vec![mu],
                        sigma: vec![1.0],
                        plausibility: plausibility_from_mu(&[mu]),
                    }
                })
                .collect())
        }
        fn restore(&self, cloud: &[[f32; 3]]) -> Result<Vec<[f32; 3]>, StageError> {
            Ok(cloud.to_vec())
        }
    }

    #[test]
    fn the_cube_turns_are_the_24_rotations() {
        // The cube group the search turns the axes by (`geom::icp::axis_maps`), row-major.
        let turns: Vec<[[f64; 3]; 3]> = crate::geom::icp::axis_maps(true)
            .iter()
            .map(|m| std::array::from_fn(|i| std::array::from_fn(|j| m[(i, j)])))
            .collect();
        assert_eq!(turns.len(), 24);
        assert_eq!(
            turns[0],
            [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]
        );
        for (i, a) in turns.iter().enumerate() {
            let det = a[0][0] * (a[1][1] * a[2][2] - a[1][2] * a[2][1])
                - a[0][1] * (a[1][0] * a[2][2] - a[1][2] * a[2][0])
                + a[0][2] * (a[1][0] * a[2][1] - a[1][1] * a[2][0]);
            assert!((det - 1.0).abs() < 1e-12, "turn {i} has det {det}");
            assert!(turns[..i].iter().all(|b| b != a), "turn {i} repeats");
        }
    }

    #[test]
    fn the_found_frame_stands_the_cloud_up() {
        // A cone along the scan's −z, its apex at z = −2, its points as dense per area as
        // a surface sample (so its mass sits at the base): the model wants the apex up.
        let mut cloud = Vec::new();
        for i in 0..40 {
            let t = i as f32 / 40.0; // 0 at the base, towards 1 at the apex
            let ring = (48.0 * (1.0 - t)).ceil() as usize;
            for j in 0..ring {
                let a = j as f32 * std::f32::consts::TAU / ring as f32;
                let r = 0.5 * (1.0 - t);
                cloud.push([r * a.cos(), r * a.sin(), -2.0 * t]);
            }
        }
        let found = find_frame(&Upright, &cloud).unwrap();
        let up = found.up();
        assert!(up[2] < -0.99, "up {up:?}");
        assert!(found.logit > found.logit_as_given);
        // Turned into the found frame, the apex end is the top.
        let turned: Vec<[f32; 3]> = cloud
            .iter()
            .map(|&p| turn(&found.rotation, p, true))
            .collect();
        let top = turned.iter().map(|p| p[1]).fold(f32::MIN, f32::max);
        let apex = turned[cloud.len() - 1][1];
        assert!(top - apex < 0.1, "apex at {apex}, top {top}");
        // Stage 7 without a prior scores each candidate in its found frame, and says so.
        let fused = FuseOutput {
            candidates: vec![PointCloud::from_positions(cloud)],
            fill_distance: 0.0,
            carved: Vec::new(),
        };
        let out = run(Some(&Upright), &fused, ScoreFrame::Search).unwrap();
        assert_eq!(out.frame, None);
        assert_eq!(out.frames.len(), 1);
        assert_eq!(out.frame_of(0), Some(found.rotation));
        assert!(out.evaluations[0].plausibility > 0.5);
        assert!(find_frame(&Upright, &[]).is_err());
    }
}
