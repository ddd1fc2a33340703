//! `tosc dataset dae --count N --seed S -o DIR`: training or test data for the DAE
//! (`shapes::dae_data`), written as `NumPy` arrays for `training/dae/train.py`.

use std::path::{Path, PathBuf};

use anyhow::Context;
use clap::{Args, Subcommand};
use npyz::WriterBuilder;
use rayon::prelude::*;
use serde::Serialize;

use super::GlobalArgs;
use super::common::{emit, progress};
use crate::cloud::io::atomic_write;
use crate::shapes::Category;
use crate::shapes::dae_data::{DaeSample, N_POINTS, dae_sample};

/// Arguments of `tosc dataset`.
#[derive(Debug, Args)]
pub struct DatasetArgs {
    /// Which data set.
    #[command(subcommand)]
    pub which: DatasetKind,
}

/// The data sets `tosc dataset` makes.
#[derive(Debug, Subcommand)]
pub enum DatasetKind {
    /// Plausible and sabotaged candidates with clean restore targets (DAE training).
    Dae(DaeArgs),
}

/// Arguments of `tosc dataset dae`.
#[derive(Debug, Args)]
pub struct DaeArgs {
    /// Number of samples (half plausible, half sabotaged).
    #[arg(long, default_value_t = 1000)]
    pub count: u64,
    /// Seed of the sample stream (use different seeds for training and held-out sets).
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Output folder: input.npy (N,2048,3 f32), target.npy (N,2048,3 f32), task.npy
    /// (N,2048 u8), plausible.npy (N u8), kind.npy (N u8: 0 complete, 1 fused, 2 sabotaged),
    /// category.npy (N u8, index into the category list), meta.json.
    #[arg(short, long)]
    pub output: PathBuf,
}

#[derive(Serialize)]
struct Meta<'a> {
    count: u64,
    seed: u64,
    n_points: usize,
    categories: Vec<&'static str>,
    output: &'a Path,
}

pub(super) fn run(g: &GlobalArgs, a: &DatasetArgs) -> anyhow::Result<()> {
    match &a.which {
        DatasetKind::Dae(d) => run_dae(g, d),
    }
}

fn write_npy<T: npyz::AutoSerialize + Copy>(
    path: &Path,
    shape: &[u64],
    values: impl IntoIterator<Item = T>,
) -> anyhow::Result<()> {
    atomic_write(path, |w| {
        let mut writer = npyz::WriteOptions::<T>::new()
            .default_dtype()
            .shape(shape)
            .writer(w)
            .begin_nd()?;
        writer.extend(values)?;
        writer.finish()
    })?;
    Ok(())
}

fn run_dae(g: &GlobalArgs, a: &DaeArgs) -> anyhow::Result<()> {
    let dir = &a.output;
    std::fs::create_dir_all(dir).with_context(|| format!("cannot create {}", dir.display()))?;
    let bar = progress(g, a.count, "making DAE samples");
    let samples: Vec<DaeSample> = (0..a.count)
        .into_par_iter()
        .map(|i| {
            let s = dae_sample(a.seed, i);
            bar.inc(1);
            s
        })
        .collect::<Result<_, _>>()?;
    bar.finish_and_clear();
    let n = a.count;
    let p = N_POINTS as u64;
    write_npy(
        &dir.join("input.npy"),
        &[n, p, 3],
        samples
            .iter()
            .flat_map(|s| s.input.iter().flatten().copied()),
    )?;
    write_npy(
        &dir.join("target.npy"),
        &[n, p, 3],
        samples
            .iter()
            .flat_map(|s| s.target.iter().flatten().copied()),
    )?;
    write_npy(
        &dir.join("task.npy"),
        &[n, p],
        samples
            .iter()
            .flat_map(|s| s.task.iter().map(|&t| u8::from(t))),
    )?;
    write_npy(
        &dir.join("plausible.npy"),
        &[n],
        samples.iter().map(|s| u8::from(s.plausible())),
    )?;
    write_npy(
        &dir.join("kind.npy"),
        &[n],
        samples.iter().map(|s| s.kind.code()),
    )?;
    write_npy(
        &dir.join("category.npy"),
        &[n],
        samples.iter().map(|s| {
            Category::ALL
                .iter()
                .position(|&c| c == s.category)
                .unwrap_or_default() as u8
        }),
    )?;
    let meta = Meta {
        count: n,
        seed: a.seed,
        n_points: N_POINTS,
        categories: Category::ALL.iter().map(|c| c.name()).collect(),
        output: dir,
    };
    atomic_write(&dir.join("meta.json"), |w| {
        serde_json::to_writer_pretty(&mut *w, &meta).map_err(std::io::Error::other)?;
        w.write_all(b"\n")
    })?;
    emit(g, &meta, || {
        format!("{n} DAE samples (seed {}) -> {}", a.seed, dir.display())
    })
}
