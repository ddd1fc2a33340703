//! `tosc score CLOUD... [--model M] [--backend tract|ort:LIB] [--restored OUT.ply]`: DAE
//! plausibility (the paper's Eq. 7) of candidate clouds, with the per-dimension terms, and
//! the restored cloud on request (stages 7–8). Each cloud is scored in the canonical frame
//! the model finds for it (`pipeline::find_frame`: the most plausible of 48 axis-aligned
//! orientations), printed with its up axis; `--as-given` scores it as it lies.

use std::path::{Path, PathBuf};

use anyhow::Context;
use clap::Args;
use serde::Serialize;

use super::GlobalArgs;
use super::common::{check_shape, emit, load_dae, load_points};
use crate::cloud::PointCloud;
use crate::cloud::io;
use crate::pipeline::score::turn;

/// Arguments of `tosc score`.
#[derive(Debug, Args)]
pub struct ScoreArgs {
    /// Candidate clouds (or meshes: surface-sampled), scored in one batch.
    #[arg(required = true)]
    pub clouds: Vec<PathBuf>,
    /// The DAE model (default: the shipped assets/models/dae.onnx).
    #[arg(long)]
    pub model: Option<PathBuf>,
    /// `tract` (built in) or `ort:/path/to/libonnxruntime.so`.
    #[arg(long, default_value = "tract")]
    pub backend: String,
    /// Write the restored cloud here (one cloud); with several clouds, a folder that gets
    /// `<stem>.restored.ply` per cloud.
    #[arg(long, value_name = "OUT")]
    pub restored: Option<PathBuf>,
    /// Print every `μ_j` and `σ_j`, not only a summary of the terms.
    #[arg(long)]
    pub full: bool,
    /// Score each cloud as it lies, without looking for its canonical frame.
    #[arg(long)]
    pub as_given: bool,
}

/// The frame a cloud was scored in.
#[derive(Serialize)]
struct FrameOut {
    /// `"given"` or `"principal"`: the axes the orientation is built on.
    basis: String,
    /// The model's up (+y) in the cloud's frame.
    up: [f64; 3],
    /// The rotation R (row-major): the cloud's p was scored as Rᵀp.
    rotation: [[f64; 3]; 3],
    /// The plausibility of the cloud as it lies, for comparison.
    plausibility_as_given: f32,
}

#[derive(Serialize)]
struct Terms {
    sum: f32,
    min: f32,
    mean: f32,
    max: f32,
    /// Dimensions ranked by how much they pull the score down (most negative term first).
    lowest: Vec<(usize, f32)>,
}

#[derive(Serialize)]
struct Scored {
    cloud: PathBuf,
    points: usize,
    plausibility: f32,
    logit: f32,
    terms: Terms,
    #[serde(skip_serializing_if = "Option::is_none")]
    mu: Option<Vec<f32>>,
    #[serde(skip_serializing_if = "Option::is_none")]
    sigma: Option<Vec<f32>>,
    #[serde(skip_serializing_if = "Option::is_none")]
    restored: Option<PathBuf>,
    /// The canonical frame it was scored in (`None` with `--as-given`).
    frame: Option<FrameOut>,
}

#[derive(Serialize)]
struct ScoreOut {
    model: PathBuf,
    backend: String,
    best: usize,
    candidates: Vec<Scored>,
}

fn restored_path(out: &Path, cloud: &Path, many: bool) -> PathBuf {
    if many {
        let stem = cloud
            .file_stem()
            .map_or_else(|| "cloud".into(), |s| s.to_string_lossy().into_owned());
        out.join(format!("{stem}.restored.ply"))
    } else {
        out.to_owned()
    }
}

/// Each cloud's canonical frame (none with `--as-given`).
fn found_frames(
    dae: &crate::models::dae::Dae,
    a: &ScoreArgs,
    clouds: &[Vec<[f32; 3]>],
) -> anyhow::Result<Vec<crate::pipeline::FoundFrame>> {
    if a.as_given {
        return Ok(Vec::new());
    }
    a.clouds
        .iter()
        .zip(clouds)
        .map(|(path, c)| {
            crate::pipeline::find_frame(dae, c)
                .with_context(|| format!("cannot find a canonical frame for {}", path.display()))
        })
        .collect()
}

pub(super) fn run(g: &GlobalArgs, a: &ScoreArgs) -> anyhow::Result<()> {
    let dae = load_dae(a.model.as_deref(), &a.backend)?;
    let clouds: Vec<Vec<[f32; 3]>> = a
        .clouds
        .iter()
        .map(|p| {
            let c = load_points(g, p, dae.n_points())?;
            check_shape(p, &c, "scoring")?;
            Ok(c.positions)
        })
        .collect::<anyhow::Result<_>>()?;
    let frames = found_frames(&dae, a, &clouds)?;
    let turned: Vec<Vec<[f32; 3]>> = clouds
        .iter()
        .enumerate()
        .map(|(i, c)| match frames.get(i) {
            Some(f) => c.iter().map(|&p| turn(&f.rotation, p, true)).collect(),
            None => c.clone(),
        })
        .collect();
    // Without `--restored` the decoder is not needed: the graph cut down to μ and σ.
    let outputs = if a.restored.is_some() {
        dae.run_batch(&turned)
    } else {
        dae.score_batch(&turned)
    }
    .with_context(|| format!("cannot run {}", dae.path().display()))?;
    let many = a.clouds.len() > 1;
    if let (Some(out), true) = (&a.restored, many) {
        std::fs::create_dir_all(out).with_context(|| format!("cannot create {}", out.display()))?;
    }
    let mut candidates = Vec::with_capacity(outputs.len());
    for (i, ((path, cloud), o)) in a.clouds.iter().zip(&clouds).zip(&outputs).enumerate() {
        let frame = frames.get(i);
        let terms = o.terms();
        let mut ranked: Vec<(usize, f32)> = terms.iter().copied().enumerate().collect();
        ranked.sort_by(|x, y| x.1.total_cmp(&y.1).then(x.0.cmp(&y.0)));
        ranked.truncate(4);
        let sum: f32 = terms.iter().sum();
        let restored = match &a.restored {
            Some(out) => {
                let dest = restored_path(out, path, many);
                // Back from the canonical frame into the cloud's own.
                let back = o
                    .restored
                    .iter()
                    .map(|&p| frame.map_or(p, |f| turn(&f.rotation, p, false)))
                    .collect();
                io::write_cloud(&dest, &PointCloud::from_positions(back))?;
                Some(dest)
            }
            None => None,
        };
        candidates.push(Scored {
            cloud: path.clone(),
            points: cloud.len(),
            plausibility: o.plausibility,
            logit: sum,
            terms: Terms {
                sum,
                min: terms.iter().copied().fold(f32::INFINITY, f32::min),
                mean: sum / terms.len().max(1) as f32,
                max: terms.iter().copied().fold(f32::NEG_INFINITY, f32::max),
                lowest: ranked,
            },
            mu: a.full.then(|| o.mu.clone()),
            sigma: a.full.then(|| o.sigma.clone()),
            restored,
            frame: frame.map(|f| FrameOut {
                basis: f.basis.clone(),
                up: f.up(),
                rotation: f.rotation,
                #[allow(clippy::cast_possible_truncation)]
                plausibility_as_given: (1.0 / (1.0 + (-f.logit_as_given).exp())) as f32,
            }),
        });
    }
    let best = candidates
        .iter()
        .enumerate()
        .max_by(|x, y| x.1.logit.total_cmp(&y.1.logit).then(y.0.cmp(&x.0)))
        .map_or(0, |(i, _)| i);
    let out = ScoreOut {
        model: dae.path().to_owned(),
        backend: a.backend.clone(),
        best,
        candidates,
    };
    emit(g, &out, || text(&out))
}

/// The human-readable report.
fn text(out: &ScoreOut) -> String {
    let mut lines = Vec::new();
    for (i, c) in out.candidates.iter().enumerate() {
        let lowest: Vec<String> = c
            .terms
            .lowest
            .iter()
            .map(|(j, t)| format!("{j}:{t:+.2}"))
            .collect();
        lines.push(format!(
            "{}{}: plausibility {:.4} (Σ(½−μ) = {:+.3}; terms min {:+.3} mean {:+.3} max {:+.3}; lowest {})",
            if i == out.best { "* " } else { "  " },
            c.cloud.display(),
            c.plausibility,
            c.terms.sum,
            c.terms.min,
            c.terms.mean,
            c.terms.max,
            lowest.join(" ")
        ));
        if let Some(f) = &c.frame {
            lines.push(format!(
                "    canonical frame: up = [{:+.2}, {:+.2}, {:+.2}] on the {} axes \
                 (as it lies: plausibility {:.4})",
                f.up[0], f.up[1], f.up[2], f.basis, f.plausibility_as_given
            ));
        }
        if let Some(r) = &c.restored {
            lines.push(format!("    restored -> {}", r.display()));
        }
    }
    lines.push(format!("model {} on {}", out.model.display(), out.backend));
    lines.join("\n")
}
