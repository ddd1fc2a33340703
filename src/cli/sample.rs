//! `tosc sample MESH -n N [--method uniform|fps] [--seed S] -o OUT`.

use std::path::PathBuf;

use anyhow::Context;
use clap::{Args, ValueEnum};
use serde::Serialize;

use super::GlobalArgs;
use super::common::{emit, load_mesh};
use crate::cloud::io;
use crate::geom::sampling::{fps, sample_mesh};

/// How points are chosen.
#[derive(Debug, Clone, Copy, ValueEnum, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Method {
    /// Uniform by area.
    Uniform,
    /// Farthest point sampling from a dense uniform sample (even spacing).
    Fps,
}

/// Arguments of `tosc sample`.
#[derive(Debug, Args)]
pub struct SampleArgs {
    /// A mesh file.
    pub mesh: PathBuf,
    /// Number of points.
    #[arg(short, default_value_t = 2048)]
    pub n: usize,
    /// Sampling method.
    #[arg(long, value_enum, default_value_t = Method::Uniform)]
    pub method: Method,
    /// Random seed (the same seed gives the same points).
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Output cloud file.
    #[arg(short, long)]
    pub output: PathBuf,
}

#[derive(Serialize)]
struct Sampled<'a> {
    output: &'a PathBuf,
    points: usize,
    method: Method,
    seed: u64,
}

pub(super) fn run(g: &GlobalArgs, a: &SampleArgs) -> anyhow::Result<()> {
    anyhow::ensure!(a.n > 0, "-n must be at least 1");
    let mesh = load_mesh(g, &a.mesh)?;
    let cloud = match a.method {
        Method::Uniform => sample_mesh(&mesh, a.n, a.seed),
        // FPS over a dense uniform sample: evenly spaced points that still follow the area.
        Method::Fps => sample_mesh(&mesh, (a.n * 16).max(20_000), a.seed)
            .and_then(|dense| fps(&dense.positions, a.n, 0).map(|picked| dense.select(&picked))),
    }
    .with_context(|| format!("cannot sample {}", a.mesh.display()))?;
    io::write_cloud(&a.output, &cloud)?;
    let out = Sampled {
        output: &a.output,
        points: cloud.len(),
        method: a.method,
        seed: a.seed,
    };
    emit(g, &out, || {
        format!("wrote {} points to {}", out.points, a.output.display())
    })
}
