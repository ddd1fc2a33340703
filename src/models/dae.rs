//! The 3D discriminative autoencoder (paper §TOSC Selection and Restoration): it scores a
//! candidate's plausibility (Eq. 7) and restores its shape (Eq. 6), as stages 7 and 8.
//!
//! A cloud goes through the model as follows (the contract of `docs/models.md`):
//! 1. resampled to the model's `tosc.n_points` (2048) points when it has another count
//!    (`geom::sampling::resample_indices`, seed 0: a subset, or all points plus
//!    duplicates);
//! 2. normalised: minus the centre `c` of its axis-aligned bounding box, divided by
//!    `r = max_i ‖p_i − c‖` (the cloud then fits the unit ball);
//! 3. split into `tosc.n_groups` patches of `tosc.group_size` points ([`patchify`]);
//! 4. run: `centres [B, G, 3]`, `neighbourhoods [B, G, K, 3]` (and, for a contract
//!    version 2 model, `points [B, N, 3]` and `point_neighbours [B, N, k, 3]`, each point's
//!    `tosc.point_k` nearest other points minus it) → `mu [B, L]`, `sigma [B, L]`,
//!    `restored [B, R, 3]` (version 2: `R = N`, point `i` restored from input point `i`);
//! 5. the restored cloud is de-normalised with the same `c` and `r`: `p = r · p̂ + c`.
//!
//! [`Dae::score_batch`] runs only what `mu` and `sigma` depend on (the file's graph cut
//! down by `ModelFile::pruned`; for the shipped model no per-point inputs are computed),
//! [`Dae::run_batch`] the whole graph. On tract every session's graph is optimised for a
//! batch of one cloud (`ModelFile::with_batch`), since it runs one cloud per call.
//!
//! The plausibility is computed here from μ: for a diagonal posterior
//! d = N(μ, diag σ²), KL(d‖N(1, I)) − KL(d‖N(0, I)) = `Σ_j (½ − μ_j)`, so
//! `s = sigmoid(Σ_j (½ − μ_j))` and σ does not enter.

use std::path::{Path, PathBuf};
use std::sync::Mutex;

use ort::session::Session;
use ort::value::TensorRef;

use super::ModelError;
use super::patch::patchify;
use super::runtime::{self, Backend, Dim, Dtype, ModelFile, TensorSpec};
use crate::geom::kdtree::KdTree;
use crate::geom::sampling::resample_indices;

/// The contract versions this code runs (`tosc.version`): 1 (patches in), 2 (patches and
/// per-point neighbourhoods in, one restored point per input point).
pub const DAE_VERSIONS: [&str; 2] = ["1", "2"];
/// The normalisation this code applies (`tosc.normalisation`).
pub const DAE_NORMALISATION: &str = "bbox_centre_max_radius";
/// Where the shipped model lives, relative to the crate root.
pub const DEFAULT_MODEL: &str = "assets/models/dae.onnx";

/// What the DAE says about one cloud.
#[derive(Debug, Clone, PartialEq)]
pub struct DaeOutput {
    /// Posterior mean, one value per latent dimension.
    pub mu: Vec<f32>,
    /// Posterior standard deviation, one value per latent dimension.
    pub sigma: Vec<f32>,
    /// s = sigmoid(KL(d‖N(1,1)) − KL(d‖N(0,1))) in [0, 1]: high is plausible (Eq. 7).
    pub plausibility: f32,
    /// The restored cloud, metres, the input's frame.
    pub restored: Vec<[f32; 3]>,
}

impl DaeOutput {
    /// Per-dimension terms `½ − μ_j` whose sum goes through the sigmoid.
    #[must_use]
    pub fn terms(&self) -> Vec<f32> {
        self.mu.iter().map(|m| 0.5 - m).collect()
    }

    /// `Σ_j (½ − μ_j)`, the plausibility before the sigmoid (the log-odds): use it to rank
    /// candidates, since the sigmoid rounds to 1 in `f32` once the sum passes ≈ 17.
    #[must_use]
    pub fn logit(&self) -> f32 {
        self.terms().iter().sum()
    }
}

/// The logistic sigmoid, stable for large |x|.
#[must_use]
pub fn sigmoid(x: f32) -> f32 {
    if x >= 0.0 {
        1.0 / (1.0 + (-x).exp())
    } else {
        let e = x.exp();
        e / (1.0 + e)
    }
}

/// KL(N(μ, diag σ²) ‖ N(m, I)) for a diagonal Gaussian: `½ Σ_j (σ_j² + (μ_j − m)² − 1 − ln σ_j²)`.
#[must_use]
pub fn kl_diag_to_unit(mu: &[f32], sigma: &[f32], m: f32) -> f64 {
    mu.iter()
        .zip(sigma)
        .map(|(&u, &s)| {
            let (u, s, m) = (f64::from(u), f64::from(s), f64::from(m));
            0.5 * (s * s + (u - m) * (u - m) - 1.0 - (s * s).ln())
        })
        .sum()
}

/// Most tract sessions a DAE keeps (one per core it runs clouds on at once).
const MAX_TRACT_SESSIONS: usize = 8;

/// A loaded DAE: its sessions and the sizes its metadata declares.
pub struct Dae {
    /// On tract, one session per core: tract runs a session on one thread, so a batch's
    /// clouds go through these side by side, one cloud per call (the result of a cloud
    /// then does not depend on the batch or the core count, which keeps replays bit for
    /// bit across machines). On ONNX Runtime one session, the batch in one call (it
    /// threads itself).
    sessions: Vec<Mutex<Session>>,
    /// The same, on the graph cut down to `mu` and `sigma` ([`ModelFile::pruned`]): what
    /// scoring needs. The decoder and the restoration head are most of the model's cost
    /// (on the shipped one ≈ 85 %), and the pipeline restores one candidate, not all.
    score_sessions: Vec<Mutex<Session>>,
    /// Whether the cut graph still reads the per-point inputs (version 2 models whose
    /// encoder uses them; the shipped one's does not).
    score_reads_points: bool,
    per_cloud: bool,
    path: PathBuf,
    /// The first 16 hex digits of the file's SHA-256: names the weights wherever the file is.
    digest: String,
    sizes: Sizes,
}

/// The sizes a model's metadata declares (docs/models.md): its tensors' fixed dimensions.
#[derive(Debug, Clone, Copy)]
struct Sizes {
    n_points: usize,
    n_groups: usize,
    group_size: usize,
    latent_dim: usize,
    restored_points: usize,
    /// Neighbours per point of the `point_neighbours` input (version 2; `None` for 1).
    point_k: Option<usize>,
}

// The pipeline shares one model between threads.
const _: () = {
    const fn assert_send_sync<T: Send + Sync>() {}
    assert_send_sync::<Dae>();
};

impl std::fmt::Debug for Dae {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Dae")
            .field("path", &self.path)
            .field("sizes", &self.sizes)
            .finish_non_exhaustive()
    }
}

/// Bounding-box centre and the largest distance from it (at least 1e-9, so a cloud of one
/// repeated point normalises to the origin instead of dividing by zero).
fn normalisation(points: &[[f32; 3]]) -> ([f32; 3], f32) {
    let (c, r) = crate::cloud::Bounds::centre_radius(points).unwrap_or(([0.0; 3], 0.0));
    (c, r.max(1e-9))
}

impl Dae {
    /// Loads a DAE from an ONNX file on `backend`, checking its contract (metadata
    /// `tosc.model = dae`, `tosc.version`, sizes, normalisation; input and output names,
    /// dtypes and shapes).
    ///
    /// # Errors
    /// [`ModelError`] naming the file and what differs; [`ModelError::BackendConflict`]
    /// when this process already runs the other backend.
    pub fn load(path: &Path, backend: &Backend) -> Result<Self, ModelError> {
        let cores = std::thread::available_parallelism().map_or(1, std::num::NonZero::get);
        Self::load_with_sessions(path, backend, cores.clamp(1, MAX_TRACT_SESSIONS))
    }

    /// [`Dae::load`] with `sessions` tract sessions (at least 1; ONNX Runtime always gets
    /// one): how many clouds of a batch run at once. A cloud's result does not depend on it.
    ///
    /// # Errors
    /// As [`Dae::load`].
    pub fn load_with_sessions(
        path: &Path,
        backend: &Backend,
        sessions: usize,
    ) -> Result<Self, ModelError> {
        let file = ModelFile::read(path)?;
        let digest = file.digest();
        let kind = file.require("tosc.model")?;
        if kind != "dae" {
            return Err(ModelError::Metadata {
                path: path.to_owned(),
                key: "tosc.model",
                found: kind.to_owned(),
                expected: "`dae`".into(),
            });
        }
        let version = file.require("tosc.version")?;
        if !DAE_VERSIONS.contains(&version) {
            return Err(ModelError::Metadata {
                path: path.to_owned(),
                key: "tosc.version",
                found: version.to_owned(),
                expected: "`1` or `2`".into(),
            });
        }
        let v2 = version == "2";
        let norm = file.require("tosc.normalisation")?;
        if norm != DAE_NORMALISATION {
            return Err(ModelError::Metadata {
                path: path.to_owned(),
                key: "tosc.normalisation",
                found: norm.to_owned(),
                expected: format!("`{DAE_NORMALISATION}`"),
            });
        }
        let n_points = file.require_count("tosc.n_points")?;
        let n_groups = file.require_count("tosc.n_groups")?;
        let group_size = file.require_count("tosc.group_size")?;
        let latent_dim = file.require_count("tosc.latent_dim")?;
        let restored_points = file.require_count("tosc.restored_points")?;
        let point_k = if v2 {
            Some(version_2_point_k(&file, path, n_points, restored_points)?)
        } else {
            None
        };
        if n_groups.max(group_size) > n_points {
            return Err(ModelError::Metadata {
                path: path.to_owned(),
                key: "tosc.n_points",
                found: n_points.to_string(),
                expected: format!("at least n_groups ({n_groups}) and group_size ({group_size})"),
            });
        }
        let sizes = Sizes {
            n_points,
            n_groups,
            group_size,
            latent_dim,
            restored_points,
            point_k,
        };
        let (inputs, outputs) = sizes.signature();
        file.check_signature(&inputs, &outputs)?;
        runtime::install(backend)?;
        let per_cloud = matches!(backend, Backend::Tract);
        let count = if per_cloud { sessions.max(1) } else { 1 };
        // On tract a session runs one cloud per call: its graph is optimised for a batch of
        // one (`ModelFile::with_batch`). ONNX Runtime gets the batch whole.
        let file = if per_cloud { file.with_batch(1) } else { file };
        let sessions = (0..count)
            .map(|_| file.session_best().map(Mutex::new))
            .collect::<Result<Vec<_>, _>>()?;
        let scoring = file.pruned(&["mu", "sigma"])?;
        let score_reads_points = scoring
            .input_names()
            .iter()
            .any(|&n| n == "points" || n == "point_neighbours");
        let score_sessions = (0..count)
            .map(|_| scoring.session_best().map(Mutex::new))
            .collect::<Result<Vec<_>, _>>()?;
        tracing::debug!(path = %path.display(), %backend, n_groups, group_size, latent_dim, sessions = count, score_reads_points, "DAE loaded");
        Ok(Self {
            sessions,
            score_sessions,
            score_reads_points,
            per_cloud,
            path: path.to_owned(),
            digest,
            sizes,
        })
    }

    /// The shipped model (`assets/models/dae.onnx` under the crate root) on tract.
    ///
    /// # Errors
    /// As [`Dae::load`].
    pub fn load_default() -> Result<Self, ModelError> {
        let path = Path::new(env!("CARGO_MANIFEST_DIR")).join(DEFAULT_MODEL);
        Self::load(&path, &Backend::Tract)
    }

    /// The model file.
    #[must_use]
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Points per cloud the model expects (`tosc.n_points`).
    #[must_use]
    pub fn n_points(&self) -> usize {
        self.sizes.n_points
    }

    /// Patches per cloud (`tosc.n_groups`).
    #[must_use]
    pub fn n_groups(&self) -> usize {
        self.sizes.n_groups
    }

    /// Points per patch (`tosc.group_size`).
    #[must_use]
    pub fn group_size(&self) -> usize {
        self.sizes.group_size
    }

    /// Dimensions of μ and σ (`tosc.latent_dim`).
    #[must_use]
    pub fn latent_dim(&self) -> usize {
        self.sizes.latent_dim
    }

    /// The first 16 hex digits of the model file's SHA-256.
    #[must_use]
    pub fn digest(&self) -> &str {
        &self.digest
    }

    /// The contract version of the file: 2 when it takes per-point neighbourhoods and
    /// restores each input point, else 1.
    #[must_use]
    pub fn version(&self) -> u32 {
        if self.sizes.point_k.is_some() { 2 } else { 1 }
    }

    /// Points of the restored cloud (`tosc.restored_points`).
    #[must_use]
    pub fn restored_points(&self) -> usize {
        self.sizes.restored_points
    }

    /// Scores and restores one cloud (metres, any frame).
    ///
    /// # Errors
    /// [`ModelError::Input`] for an empty cloud or non-finite coordinates;
    /// [`ModelError::Runtime`] when the backend fails.
    pub fn run(&self, points: &[[f32; 3]]) -> Result<DaeOutput, ModelError> {
        let mut out = self.run_batch(std::slice::from_ref(&points.to_vec()))?;
        out.pop()
            .ok_or_else(|| ModelError::Input("the model returned no result".into()))
    }

    /// Scores and restores several clouds: on ONNX Runtime in one model call, on tract
    /// one call per cloud, side by side on the cores.
    ///
    /// # Errors
    /// As [`Dae::run`], naming the cloud that cannot be used.
    pub fn run_batch(&self, clouds: &[Vec<[f32; 3]>]) -> Result<Vec<DaeOutput>, ModelError> {
        self.batch(clouds, Outputs::All)
    }

    /// Scores several clouds without restoring them (μ, σ and the plausibility;
    /// `restored` is empty), on the graph cut down to the encoder and the posterior heads:
    /// on the shipped model ≈ 5× cheaper than [`Dae::run_batch`] on tract. μ and σ are
    /// those the whole graph computes (the same operators on the same inputs).
    ///
    /// # Errors
    /// As [`Dae::run_batch`].
    pub fn score_batch(&self, clouds: &[Vec<[f32; 3]>]) -> Result<Vec<DaeOutput>, ModelError> {
        self.batch(clouds, Outputs::Posterior)
    }

    fn batch(&self, clouds: &[Vec<[f32; 3]>], what: Outputs) -> Result<Vec<DaeOutput>, ModelError> {
        use rayon::prelude::*;
        if clouds.is_empty() {
            return Ok(Vec::new());
        }
        let per_point = what == Outputs::All || self.score_reads_points;
        let prepared = clouds
            .par_iter()
            .enumerate()
            .map(|(i, c)| self.prepare(i, c, per_point))
            .collect::<Result<Vec<_>, _>>()?;
        if !self.per_cloud {
            return self.run_prepared(self.session(0, what), &prepared, what);
        }
        prepared
            .par_iter()
            .enumerate()
            .map(|(i, p)| {
                let mut out =
                    self.run_prepared(self.session(i, what), std::slice::from_ref(p), what)?;
                out.pop().ok_or_else(|| ModelError::Runtime {
                    what: "the DAE returned no result",
                    detail: format!("cloud {i}"),
                })
            })
            .collect()
    }

    /// A free session for `what` if there is one, else session `i` modulo their number,
    /// once free.
    fn session(&self, i: usize, what: Outputs) -> std::sync::MutexGuard<'_, Session> {
        let sessions = match what {
            Outputs::All => &self.sessions,
            Outputs::Posterior => &self.score_sessions,
        };
        for m in sessions {
            if let Ok(s) = m.try_lock() {
                return s;
            }
        }
        // Invariant: `load` makes at least one session of each kind.
        sessions[i % sessions.len()]
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner)
    }

    /// Checks, resamples, normalises and patches cloud `i`, with the per-point inputs of a
    /// version 2 model when `per_point`.
    fn prepare(
        &self,
        i: usize,
        cloud: &[[f32; 3]],
        per_point: bool,
    ) -> Result<Prepared, ModelError> {
        if cloud.is_empty() {
            return Err(ModelError::Input(format!("cloud {i} has no points")));
        }
        if cloud.iter().flatten().any(|v| !v.is_finite()) {
            return Err(ModelError::Input(format!(
                "cloud {i} has non-finite coordinates"
            )));
        }
        let resampled: Vec<[f32; 3]> = if cloud.len() == self.sizes.n_points {
            cloud.to_vec()
        } else {
            resample_indices(cloud.len(), self.sizes.n_points, 0)
                .map_err(|e| ModelError::Input(format!("cloud {i}: {e}")))?
                .into_iter()
                .map(|j| cloud[j])
                .collect()
        };
        let (c, r) = normalisation(&resampled);
        let normalised: Vec<[f32; 3]> = resampled
            .iter()
            .map(|p| [(p[0] - c[0]) / r, (p[1] - c[1]) / r, (p[2] - c[2]) / r])
            .collect();
        let patches = patchify(&normalised, self.sizes.n_groups, self.sizes.group_size)
            .map_err(|e| ModelError::Input(format!("cloud {i}: {e}")))?;
        let point_k = self.sizes.point_k.filter(|_| per_point);
        let point_neighbours = point_k
            .map(|k| point_neighbours(&normalised, k))
            .unwrap_or_default();
        Ok(Prepared {
            centres: patches.centres.iter().flatten().copied().collect(),
            neighbourhoods: patches.neighbourhoods.iter().flatten().copied().collect(),
            points: if point_k.is_some() {
                normalised.iter().flatten().copied().collect()
            } else {
                Vec::new()
            },
            point_neighbours,
            frame: (c, r),
        })
    }

    /// One model call on prepared clouds (one batch).
    fn run_prepared(
        &self,
        mut session: std::sync::MutexGuard<'_, Session>,
        prepared: &[Prepared],
        what: Outputs,
    ) -> Result<Vec<DaeOutput>, ModelError> {
        let (g, k) = (self.sizes.n_groups, self.sizes.group_size);
        let b = prepared.len();
        let centres = batched(prepared, |p| &p.centres);
        let neigh = batched(prepared, |p| &p.neighbourhoods);
        let rt = |what: &'static str| {
            move |e: ort::Error| ModelError::Runtime {
                what,
                detail: e.to_string(),
            }
        };
        let centres_t = TensorRef::from_array_view(([b, g, 3], centres.as_slice()))
            .map_err(rt("cannot make the centres tensor"))?;
        let neigh_t = TensorRef::from_array_view(([b, g, k, 3], neigh.as_slice()))
            .map_err(rt("cannot make the neighbourhoods tensor"))?;
        let per_point = what == Outputs::All || self.score_reads_points;
        let outputs = if let Some(pk) = self.sizes.point_k.filter(|_| per_point) {
            let n = self.sizes.n_points;
            let points = batched(prepared, |p| &p.points);
            let point_neigh = batched(prepared, |p| &p.point_neighbours);
            let points_t = TensorRef::from_array_view(([b, n, 3], points.as_slice()))
                .map_err(rt("cannot make the points tensor"))?;
            let point_neigh_t = TensorRef::from_array_view(([b, n, pk, 3], point_neigh.as_slice()))
                .map_err(rt("cannot make the point_neighbours tensor"))?;
            session.run(ort::inputs![
                "centres" => centres_t,
                "neighbourhoods" => neigh_t,
                "points" => points_t,
                "point_neighbours" => point_neigh_t
            ])
        } else {
            session.run(ort::inputs!["centres" => centres_t, "neighbourhoods" => neigh_t])
        }
        .map_err(rt("the DAE failed to run"))?;
        let take = |name: &'static str, per: usize| -> Result<Vec<f32>, ModelError> {
            let (_, data) = outputs[name]
                .try_extract_tensor::<f32>()
                .map_err(rt("cannot read a DAE output"))?;
            if data.len() != b * per {
                return Err(ModelError::Runtime {
                    what: "the DAE returned a wrong-sized output",
                    detail: format!("`{name}` has {} values, expected {}", data.len(), b * per),
                });
            }
            Ok(data.to_vec())
        };
        let l = self.sizes.latent_dim;
        let rp = self.sizes.restored_points;
        let mu = take("mu", l)?;
        let sigma = take("sigma", l)?;
        let restored = match what {
            Outputs::All => take("restored", rp * 3)?,
            Outputs::Posterior => Vec::new(),
        };
        drop(outputs);
        drop(session);
        Ok(prepared
            .iter()
            .enumerate()
            .map(|(i, p)| {
                let (c, r) = p.frame;
                let mu = mu[i * l..(i + 1) * l].to_vec();
                let logit: f32 = mu.iter().map(|m| 0.5 - m).sum();
                DaeOutput {
                    sigma: sigma[i * l..(i + 1) * l].to_vec(),
                    plausibility: sigmoid(logit),
                    mu,
                    restored: restored
                        .get(i * rp * 3..(i + 1) * rp * 3)
                        .unwrap_or_default()
                        .chunks_exact(3)
                        .map(|q| [q[0] * r + c[0], q[1] * r + c[1], q[2] * r + c[2]])
                        .collect(),
                }
            })
            .collect())
    }
}

/// Which of the model's outputs a call computes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Outputs {
    /// μ, σ and the restored cloud: the whole graph.
    All,
    /// μ and σ: the graph without the decoder.
    Posterior,
}

/// One input of every prepared cloud, end to end: the batch's tensor data.
fn batched(prepared: &[Prepared], field: impl Fn(&Prepared) -> &Vec<f32>) -> Vec<f32> {
    prepared
        .iter()
        .flat_map(|p| field(p).iter().copied())
        .collect()
}

/// The inputs and outputs the metadata's sizes call for (version 2 with `point_k`).
impl Sizes {
    fn signature(&self) -> (Vec<TensorSpec>, Vec<TensorSpec>) {
        let Self {
            n_points,
            n_groups,
            group_size,
            latent_dim,
            restored_points,
            point_k,
        } = *self;
        let fixed = |v: usize| Dim::Fixed(v as i64);
        let f32s = |name, shape| TensorSpec {
            name,
            dtype: Dtype::F32,
            shape,
        };
        let (g, k) = (fixed(n_groups), fixed(group_size));
        let mut inputs = vec![
            f32s("centres", vec![Dim::Any, g, fixed(3)]),
            f32s("neighbourhoods", vec![Dim::Any, g, k, fixed(3)]),
        ];
        if let Some(pk) = point_k {
            let n = fixed(n_points);
            inputs.push(f32s("points", vec![Dim::Any, n, fixed(3)]));
            inputs.push(f32s(
                "point_neighbours",
                vec![Dim::Any, n, fixed(pk), fixed(3)],
            ));
        }
        let l = fixed(latent_dim);
        let outputs = vec![
            f32s("mu", vec![Dim::Any, l]),
            f32s("sigma", vec![Dim::Any, l]),
            f32s("restored", vec![Dim::Any, fixed(restored_points), fixed(3)]),
        ];
        (inputs, outputs)
    }
}

/// `tosc.point_k` of a version 2 model, checked against the other sizes.
fn version_2_point_k(
    file: &ModelFile,
    path: &Path,
    n_points: usize,
    restored_points: usize,
) -> Result<usize, ModelError> {
    let k = file.require_count("tosc.point_k")?;
    if k >= n_points {
        return Err(ModelError::Metadata {
            path: path.to_owned(),
            key: "tosc.point_k",
            found: k.to_string(),
            expected: format!("below n_points ({n_points})"),
        });
    }
    if restored_points != n_points {
        return Err(ModelError::Metadata {
            path: path.to_owned(),
            key: "tosc.restored_points",
            found: restored_points.to_string(),
            expected: format!("n_points ({n_points}) in contract version 2"),
        });
    }
    Ok(k)
}

/// A cloud ready for the model: its patches (flat), for version 2 its points and their
/// neighbourhoods (flat), and its normalisation `(c, r)`.
struct Prepared {
    centres: Vec<f32>,
    neighbourhoods: Vec<f32>,
    points: Vec<f32>,
    point_neighbours: Vec<f32>,
    frame: ([f32; 3], f32),
}

/// Each point's `k` nearest other points minus it, flat (`[n, k, 3]`), nearest first. The
/// point itself is left out by index, so a duplicate of it still counts (at distance 0), as
/// in the training code (`training/dae/point_head.py`), whose head pools over the
/// neighbours and so does not depend on their order among equal distances.
fn point_neighbours(points: &[[f32; 3]], k: usize) -> Vec<f32> {
    let tree = KdTree::new(points);
    let knn = tree.knn_all(points, k + 1);
    let mut out = Vec::with_capacity(points.len() * k * 3);
    for (i, (p, nbs)) in points.iter().zip(&knn).enumerate() {
        for nb in nbs.iter().filter(|nb| nb.index != i).take(k) {
            let q = points[nb.index];
            out.extend_from_slice(&[q[0] - p[0], q[1] - p[1], q[2] - p[2]]);
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn score_is_the_kl_difference() {
        // Eq. 7 with the full KL formula against the closed form Σ (½ − μ_j): σ cancels.
        let cases: [(&[f32], &[f32]); 3] = [
            (&[0.0, 0.0, 0.0], &[1.0, 1.0, 1.0]),
            (&[0.9, 1.2, -0.3, 0.5], &[0.2, 3.0, 0.7, 1.1]),
            (&[0.02, -0.01], &[0.05, 0.01]),
        ];
        for (mu, sigma) in cases {
            let full = kl_diag_to_unit(mu, sigma, 1.0) - kl_diag_to_unit(mu, sigma, 0.0);
            let out = DaeOutput {
                mu: mu.to_vec(),
                sigma: sigma.to_vec(),
                plausibility: 0.0,
                restored: Vec::new(),
            };
            approx::assert_relative_eq!(f64::from(out.logit()), full, epsilon = 1e-5);
            let s = sigmoid(full as f32);
            approx::assert_relative_eq!(s, sigmoid(out.logit()), epsilon = 1e-6);
        }
        // Plausible posteriors (μ ≈ 0) score high, implausible ones (μ ≈ 1) low.
        assert!(sigmoid(8.0 * 0.5) > 0.98 && sigmoid(8.0 * -0.5) < 0.02);
        assert_eq!(sigmoid(-200.0), 0.0);
        assert_eq!(sigmoid(200.0), 1.0);
    }

    #[test]
    fn normalisation_fits_the_unit_ball() {
        let pts = [[1.0, 2.0, 3.0], [3.0, 2.0, 3.0], [2.0, 4.0, 3.0]];
        let (c, r) = normalisation(&pts);
        assert_eq!(c, [2.0, 3.0, 3.0]);
        approx::assert_relative_eq!(r, 2.0f32.sqrt(), epsilon = 1e-6);
    }
}
