//! `tosc dataset dae --count N --seed S -o DIR`: training or test data for the DAE
//! (`dataset::dae`), written as `NumPy` arrays for `training/dae/train.py`.
//! `tosc dataset grasps --objects N --grasps G --seed S -o DIR`: `FlowGrasp` training data
//! (`dataset::grasps`: procedural objects and, with `--ycb-train-share`, YCB train meshes;
//! task masks and texts, synthesised grasps).

use std::path::{Path, PathBuf};

use anyhow::Context;
use clap::{Args, Subcommand};
use npyz::WriterBuilder;
use rayon::prelude::*;
use serde::Serialize;

use super::GlobalArgs;
use super::common::{emit, progress};
use crate::cloud::io::atomic_write;
use crate::dataset::dae::{DaeObject, DaeSample, DaeStream, N_POINTS, RealMeshes, dae_sample_from};
use crate::dataset::grasps::{
    GraspDataParams, GraspObject, GraspSource, GraspStream, N_POINTS as GRASP_POINTS,
    grasp_object_from,
};
use crate::flowgrasp::text::TEXT_DIM;
use crate::grasp::metrics::{Summary, summarise};
use crate::hand::HandModel;
use crate::hand::shadow::ShadowHand;
use crate::shapes::Category;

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
    /// Procedural objects with a task and synthesised grasps on it (`FlowGrasp` training).
    Grasps(GraspArgs),
}

/// Arguments of `tosc dataset grasps`.
#[derive(Debug, Args)]
pub struct GraspArgs {
    /// Number of objects (all 11 categories in turn).
    #[arg(long, default_value_t = 300)]
    pub objects: u64,
    /// Grasps kept per object (the lowest-energy ones passing the filter).
    #[arg(long, default_value_t = 12)]
    pub grasps: usize,
    /// Seed of the object stream (object seeds stay below 7,000,000, the held-out range).
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Synthesiser starts per object (default: the data set's, 24).
    #[arg(long)]
    pub starts: Option<usize>,
    /// Synthesiser iterations per start (default: the data set's, 200).
    #[arg(long)]
    pub iterations: Option<usize>,
    /// Share of the objects made from the YCB train split's real meshes (0–1; never a test
    /// object), from `TOSC_YCB_DIR` or `scripts/ycb.sh`'s cache; meta.json's `real` names
    /// each one's mesh.
    #[arg(long, default_value_t = 0.0, value_parser = share)]
    pub ycb_train_share: f32,
    /// Output folder: points.npy (N,2048,3 f32, centred), normals.npy (N,2048,3 f32),
    /// mask.npy (N,2048 u8), text.npy
    /// (N,64 f32), grasps.npy (M,31 f32, normalised), `grasp_object.npy` (M u32),
    /// energy.npy (M f32), meta.json.
    #[arg(short, long)]
    pub output: PathBuf,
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
    /// Also write dense.npy (N,D,3 f32): a D-point sample of the same clean surface as
    /// target.npy, for restoration losses that measure coverage as the tests do (0: none).
    #[arg(long, default_value_t = 0)]
    pub dense: usize,
    /// Share of the (plausible, sabotaged) pairs made from the YCB train split's real
    /// meshes (0–1; never a test object). The meshes come from `TOSC_YCB_DIR` or
    /// `scripts/ycb.sh`'s cache; such samples have category code 255 in category.npy and
    /// their object id in meta.json's `real`.
    #[arg(long, default_value_t = 0.0, value_parser = share)]
    pub ycb_train_share: f32,
}

fn share(s: &str) -> Result<f32, String> {
    let v: f32 = s.parse().map_err(|e| format!("{s}: {e}"))?;
    if (0.0..=1.0).contains(&v) {
        Ok(v)
    } else {
        Err(format!("{s}: a share is between 0 and 1"))
    }
}

#[derive(Serialize)]
struct Meta<'a> {
    count: u64,
    seed: u64,
    n_points: usize,
    /// Points per sample in dense.npy (0: not written).
    dense: usize,
    categories: Vec<&'static str>,
    /// Share of pairs from the YCB train split.
    ycb_train_share: f32,
    /// Per sample: the real mesh's id, or null for a procedural object.
    real: Vec<Option<&'a str>>,
    output: &'a Path,
}

pub(super) fn run(g: &GlobalArgs, a: &DatasetArgs) -> anyhow::Result<()> {
    match &a.which {
        DatasetKind::Dae(d) => run_dae(g, d),
        DatasetKind::Grasps(d) => run_grasps(g, d),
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

/// The YCB train split's meshes when a share of a data set is to come from them.
fn ycb_train(share: f32) -> anyhow::Result<Option<RealMeshes>> {
    if share <= 0.0 {
        return Ok(None);
    }
    let real = RealMeshes::ycb_train(&crate::eval::ycb::dir()?)?;
    tracing::info!(meshes = real.ids.len(), "YCB train split loaded");
    Ok(Some(real))
}

fn run_dae(g: &GlobalArgs, a: &DaeArgs) -> anyhow::Result<()> {
    let dir = &a.output;
    std::fs::create_dir_all(dir).with_context(|| format!("cannot create {}", dir.display()))?;
    let real = ycb_train(a.ycb_train_share)?;
    let stream = DaeStream {
        seed: a.seed,
        real: real.as_ref(),
        real_share: a.ycb_train_share,
    };
    let bar = progress(g, a.count, "making DAE samples");
    let samples: Vec<DaeSample> = (0..a.count)
        .into_par_iter()
        .map(|i| {
            let s = dae_sample_from(&stream, i, a.dense);
            bar.inc(1);
            s
        })
        .collect::<Result<_, _>>()?;
    bar.finish_and_clear();
    write_dae_arrays(dir, &samples, a.dense)?;
    let meta = Meta {
        count: a.count,
        seed: a.seed,
        n_points: N_POINTS,
        dense: a.dense,
        categories: Category::ALL.iter().map(|c| c.name()).collect(),
        ycb_train_share: a.ycb_train_share,
        real: samples
            .iter()
            .map(|s| match &s.object {
                DaeObject::Real { id } => Some(id.as_str()),
                DaeObject::Procedural { .. } => None,
            })
            .collect(),
        output: dir,
    };
    atomic_write(&dir.join("meta.json"), |w| {
        serde_json::to_writer_pretty(&mut *w, &meta).map_err(std::io::Error::other)?;
        w.write_all(b"\n")
    })?;
    emit(g, &meta, || {
        format!(
            "{} DAE samples (seed {}) -> {}",
            a.count,
            a.seed,
            dir.display()
        )
    })
}

/// The arrays of `tosc dataset dae` (see [`DaeArgs::output`]).
fn write_dae_arrays(dir: &Path, samples: &[DaeSample], dense: usize) -> anyhow::Result<()> {
    let n = samples.len() as u64;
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
    if dense > 0 {
        write_npy(
            &dir.join("dense.npy"),
            &[n, dense as u64, 3],
            samples
                .iter()
                .flat_map(|s| s.dense.iter().flatten().copied()),
        )?;
    }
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
        samples.iter().map(|s| match &s.object {
            DaeObject::Procedural { category, .. } => Category::ALL
                .iter()
                .position(|c| c == category)
                .unwrap_or_default() as u8,
            DaeObject::Real { .. } => u8::MAX,
        }),
    )?;
    Ok(())
}

#[derive(Serialize)]
struct GraspMeta<'a> {
    objects: u64,
    grasps: usize,
    seed: u64,
    n_points: usize,
    hand: &'static str,
    /// Per object: its category, or `ycb` for a real mesh.
    categories: Vec<&'a str>,
    intents: Vec<&'static str>,
    sentences: Vec<&'a str>,
    /// Per object: its procedural object seed, or null for a real mesh.
    seeds: Vec<Option<u64>>,
    /// Share of the objects from the YCB train split.
    ycb_train_share: f32,
    /// Per object: the real mesh's id, or null for a procedural object.
    real: Vec<Option<&'a str>>,
    /// Bounding-box centre subtracted per object (object frame, metres).
    centres: Vec<[f32; 3]>,
    /// Grasps kept per object.
    grasps_per_object: Vec<usize>,
    /// Grasps synthesised per object before the filter.
    synthesised_per_object: Vec<usize>,
    params: &'a GraspDataParams,
    /// The kept grasps measured against their objects' meshes, procedural and real apart.
    quality: Quality,
    names: &'a [String],
    lower: &'a [f32],
    upper: &'a [f32],
    seconds: f32,
    output: &'a Path,
}

/// The data's grasps measured against their meshes ([`GraspObject::metrics`]).
#[derive(Serialize)]
struct Quality {
    /// Over the procedural objects' kept grasps.
    procedural: Summary,
    /// Over the real (YCB train) objects' kept grasps.
    real: Summary,
}

impl Quality {
    fn of(objects: &[GraspObject]) -> Self {
        let part = |real: bool| {
            let m: Vec<_> = objects
                .iter()
                .filter(|o| matches!(o.source, GraspSource::Real { .. }) == real)
                .flat_map(|o| o.metrics.iter().cloned())
                .collect();
            summarise(&m)
        };
        Self {
            procedural: part(false),
            real: part(true),
        }
    }
}

#[allow(clippy::too_many_lines)] // one array per file, each a line or two
fn run_grasps(g: &GlobalArgs, a: &GraspArgs) -> anyhow::Result<()> {
    let dir = &a.output;
    std::fs::create_dir_all(dir).with_context(|| format!("cannot create {}", dir.display()))?;
    let hand = ShadowHand::load_default()?;
    let mut params = GraspDataParams {
        grasps_per_object: a.grasps,
        ..GraspDataParams::default()
    };
    if let Some(s) = a.starts {
        params.synth.starts = s;
    }
    if let Some(i) = a.iterations {
        params.synth.iterations = i;
    }
    let real = ycb_train(a.ycb_train_share)?;
    let stream = GraspStream {
        seed: a.seed,
        real: real.as_ref(),
        real_share: a.ycb_train_share,
    };
    let started = std::time::Instant::now();
    let bar = progress(g, a.objects, "synthesising grasps");
    let objects: Vec<GraspObject> = (0..a.objects)
        .into_par_iter()
        .map(|i| {
            let o = grasp_object_from(&hand, &stream, i, &params);
            bar.inc(1);
            o
        })
        .collect::<Result<_, _>>()?;
    bar.finish_and_clear();
    let seconds = started.elapsed().as_secs_f32();
    let n = a.objects;
    let p = GRASP_POINTS as u64;
    let layout = hand.layout();
    write_npy(
        &dir.join("points.npy"),
        &[n, p, 3],
        objects
            .iter()
            .flat_map(|o| o.points.iter().flatten().copied()),
    )?;
    write_npy(
        &dir.join("normals.npy"),
        &[n, p, 3],
        objects
            .iter()
            .flat_map(|o| o.normals.iter().flatten().copied()),
    )?;
    write_npy(
        &dir.join("mask.npy"),
        &[n, p],
        objects
            .iter()
            .flat_map(|o| o.mask.iter().map(|&m| u8::from(m))),
    )?;
    write_npy(
        &dir.join("text.npy"),
        &[n, TEXT_DIM as u64],
        objects.iter().flat_map(|o| o.text.iter().copied()),
    )?;
    let m: usize = objects.iter().map(|o| o.grasps.len()).sum();
    let dims = layout.dims() as u64;
    write_npy(
        &dir.join("grasps.npy"),
        &[m as u64, dims],
        objects
            .iter()
            .flat_map(|o| o.grasps.iter().flat_map(|gr| layout.normalise(&gr.vector))),
    )?;
    write_npy(
        &dir.join("grasp_object.npy"),
        &[m as u64],
        objects
            .iter()
            .enumerate()
            .flat_map(|(i, o)| std::iter::repeat_n(i as u32, o.grasps.len())),
    )?;
    write_npy(
        &dir.join("energy.npy"),
        &[m as u64],
        objects
            .iter()
            .flat_map(|o| o.grasps.iter().map(|gr| gr.energy)),
    )?;
    let meta = GraspMeta {
        objects: n,
        grasps: m,
        seed: a.seed,
        n_points: GRASP_POINTS,
        hand: hand.name(),
        categories: objects
            .iter()
            .map(|o| match &o.source {
                GraspSource::Procedural { category, .. } => category.name(),
                GraspSource::Real { .. } => "ycb",
            })
            .collect(),
        intents: objects.iter().map(|o| o.intent.name()).collect(),
        sentences: objects.iter().map(|o| o.sentence.as_str()).collect(),
        seeds: objects
            .iter()
            .map(|o| match &o.source {
                GraspSource::Procedural { seed, .. } => Some(*seed),
                GraspSource::Real { .. } => None,
            })
            .collect(),
        ycb_train_share: a.ycb_train_share,
        real: objects
            .iter()
            .map(|o| match &o.source {
                GraspSource::Real { id } => Some(id.as_str()),
                GraspSource::Procedural { .. } => None,
            })
            .collect(),
        centres: objects.iter().map(|o| o.centre).collect(),
        grasps_per_object: objects.iter().map(|o| o.grasps.len()).collect(),
        synthesised_per_object: objects.iter().map(|o| o.synthesised).collect(),
        params: &params,
        quality: Quality::of(&objects),
        names: &layout.names,
        lower: &layout.lower,
        upper: &layout.upper,
        seconds,
        output: dir,
    };
    atomic_write(&dir.join("meta.json"), |w| {
        serde_json::to_writer_pretty(&mut *w, &meta).map_err(std::io::Error::other)?;
        w.write_all(b"\n")
    })?;
    let short = objects.iter().filter(|o| o.grasps.len() < a.grasps).count();
    emit(g, &meta, || {
        let q = |what: &str, s: &Summary| {
            if s.grasps == 0 {
                return format!("{what}: none");
            }
            format!(
                "{what}: {} grasps, contact {:.1} %, depth {:.3} cm, volume {:.2} cm3",
                s.grasps,
                s.contact_ratio_percent,
                s.mean_penetration_depth_cm,
                s.mean_penetration_volume_cm3
            )
        };
        format!(
            "{n} objects, {m} grasps (seed {}, {short} objects with fewer than {}) in {seconds:.1} s -> {}\n{}\n{}",
            a.seed,
            a.grasps,
            dir.display(),
            q("procedural", &meta.quality.procedural),
            q("real (YCB train)", &meta.quality.real),
        )
    })
}
