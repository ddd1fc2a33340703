//! `tosc score CLOUD... [--model M] [--backend tract|ort:LIB] [--restored OUT.ply]`: DAE
//! plausibility (the paper's Eq. 7) of candidate clouds, with the per-dimension terms, and
//! the restored cloud on request (stages 7–8).

use std::path::{Path, PathBuf};

use anyhow::Context;
use clap::Args;
use serde::Serialize;

use super::GlobalArgs;
use super::common::{emit, load_dae, load_points};
use crate::cloud::PointCloud;
use crate::cloud::io;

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

pub(super) fn run(g: &GlobalArgs, a: &ScoreArgs) -> anyhow::Result<()> {
    let dae = load_dae(a.model.as_deref(), &a.backend)?;
    let clouds: Vec<Vec<[f32; 3]>> = a
        .clouds
        .iter()
        .map(|p| load_points(g, p, dae.n_points()).map(|c| c.positions))
        .collect::<anyhow::Result<_>>()?;
    // Without `--restored` the decoder is not needed: the graph cut down to μ and σ.
    let outputs = if a.restored.is_some() {
        dae.run_batch(&clouds)
    } else {
        dae.score_batch(&clouds)
    }
    .with_context(|| format!("cannot run {}", dae.path().display()))?;
    let many = a.clouds.len() > 1;
    if let (Some(out), true) = (&a.restored, many) {
        std::fs::create_dir_all(out).with_context(|| format!("cannot create {}", out.display()))?;
    }
    let mut candidates = Vec::with_capacity(outputs.len());
    for ((path, cloud), o) in a.clouds.iter().zip(&clouds).zip(&outputs) {
        let terms = o.terms();
        let mut ranked: Vec<(usize, f32)> = terms.iter().copied().enumerate().collect();
        ranked.sort_by(|x, y| x.1.total_cmp(&y.1).then(x.0.cmp(&y.0)));
        ranked.truncate(4);
        let sum: f32 = terms.iter().sum();
        let restored = match &a.restored {
            Some(out) => {
                let dest = restored_path(out, path, many);
                io::write_cloud(&dest, &PointCloud::from_positions(o.restored.clone()))?;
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
    emit(g, &out, || {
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
            if let Some(r) = &c.restored {
                lines.push(format!("    restored -> {}", r.display()));
            }
        }
        lines.push(format!("model {} on {}", out.model.display(), out.backend));
        lines.join("\n")
    })
}
