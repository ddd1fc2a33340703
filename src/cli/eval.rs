//! `tosc eval --benchmark procedural [--count N] [--ablations]`: completion quality of the
//! full method and its ablations on a procedural benchmark (stage 10; `eval`): metre and
//! unit-sphere tables with a floor row and 95 % bootstrap intervals, the paired
//! comparison of each ablation with the full method, per-category means.

use std::path::PathBuf;
use std::sync::Arc;

use anyhow::Context;
use clap::{Args, ValueEnum};

use super::GlobalArgs;
use super::common::{emit, load_dae, progress};
use crate::eval::ycb::Split;
use crate::eval::{Benchmark, EvalParams, markdown};
use crate::pipeline::ShapeModel;

/// Arguments of `tosc eval`.
#[derive(Debug, Args)]
pub struct EvalArgs {
    /// The benchmark: `procedural` (procedural objects scanned by the virtual scanner,
    /// with known complete shapes and part-labelled task regions) or `ycb` (virtual scans
    /// of the YCB meshes, `bash scripts/ycb.sh` installs them).
    #[arg(long, value_enum, default_value_t = BenchmarkArg::Procedural)]
    pub benchmark: BenchmarkArg,
    /// The YCB split (`test`: the 18 objects of docs/evaluation.md; `train`: the other 60,
    /// prompted by their names, for tuning rules away from the test figures).
    #[arg(long, value_enum, default_value_t = SplitArg::Test)]
    pub split: SplitArg,
    /// YCB: scans per object (default 4).
    #[arg(long)]
    pub scans: Option<usize>,
    /// Samples (procedural: the 11 categories and 4 intents in turn, default 22; YCB: at
    /// most this many, default every object's scans).
    #[arg(long)]
    pub count: Option<usize>,
    /// Seed of the sample stream and the pipeline (default 0).
    #[arg(long)]
    pub seed: Option<u64>,
    /// Control scales λ, comma-separated (default: the pipeline's, 0.3,0.5,0.7,0.9).
    #[arg(long, value_delimiter = ',')]
    pub scales: Option<Vec<f32>>,
    /// Also run w/o TCG, w/o TSR and w/o TOSC.
    #[arg(long)]
    pub ablations: bool,
    /// FlowGrasp grasps per sample on the full method's restored shape, measured against
    /// the true mesh (stage 9; default none).
    #[arg(long, default_value_t = 0)]
    pub grasps: usize,
    /// The FlowGrasp model for `--grasps` (default: the shipped one).
    #[arg(long)]
    pub grasp_model: Option<PathBuf>,
    /// Give the prior generator each scan's camera position (`tosc run --sensor`).
    #[arg(long)]
    pub sensor: bool,
    /// Serve every prompt by the category-agnostic prior (`tosc run --generic`).
    #[arg(long)]
    pub generic: bool,
    /// The prior generator's parameters, a JSON file of `PriorParams` (fields left out
    /// keep their defaults; `--sensor` and `--generic` apply on top).
    #[arg(long, value_name = "FILE")]
    pub prior: Option<PathBuf>,
    /// YCB: only these objects, comma-separated ids (`025_mug,048_hammer`).
    #[arg(long, value_delimiter = ',')]
    pub objects: Vec<String>,
    /// Stage 6's parameters, a JSON file of `FuseParams` (fields left out keep their
    /// defaults): `docs/params/fuse-carve.json` measures the fusion with carving.
    #[arg(long, value_name = "FILE")]
    pub fuse: Option<PathBuf>,
    /// Write each sample's clouds (scan, truth, fused candidates, restored; PLY) under
    /// this folder, one sub-folder per sample.
    #[arg(long, value_name = "DIR")]
    pub dump: Option<PathBuf>,
    /// The DAE model (default: the shipped assets/models/dae.onnx).
    #[arg(long)]
    pub model: Option<PathBuf>,
    /// `tract` (built in) or `ort:/path/to/libonnxruntime.so`.
    #[arg(long, default_value = "tract")]
    pub backend: String,
    /// Write the markdown table here (and the per-sample figures as JSON beside it,
    /// `<stem>.json`).
    #[arg(short, long)]
    pub output: Option<PathBuf>,
}

/// `--benchmark`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum BenchmarkArg {
    /// Procedural objects.
    Procedural,
    /// YCB meshes.
    Ycb,
}

/// `--split`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum SplitArg {
    /// The 18 test objects.
    Test,
    /// The 60 others.
    Train,
}

pub(super) fn run(g: &GlobalArgs, a: &EvalArgs) -> anyhow::Result<()> {
    // The folder first: a missing one must not cost the whole evaluation at the end.
    if let Some(dir) = a
        .output
        .as_deref()
        .and_then(std::path::Path::parent)
        .filter(|d| !d.as_os_str().is_empty())
    {
        std::fs::create_dir_all(dir).with_context(|| format!("cannot create {}", dir.display()))?;
    }
    let dae = load_dae(a.model.as_deref(), &a.backend)?;
    let model: Arc<dyn ShapeModel> = Arc::new(dae);
    let defaults = EvalParams::default();
    let benchmark = match (a.benchmark, a.split) {
        (BenchmarkArg::Procedural, _) => Benchmark::Procedural,
        (BenchmarkArg::Ycb, SplitArg::Test) => Benchmark::Ycb(Split::Test),
        (BenchmarkArg::Ycb, SplitArg::Train) => Benchmark::Ycb(Split::Train),
    };
    let count = a.count.unwrap_or(match benchmark {
        Benchmark::Procedural => defaults.count,
        Benchmark::Ycb(_) => usize::MAX,
    });
    let params = EvalParams {
        benchmark,
        scans: a.scans.unwrap_or(defaults.scans),
        count,
        seed: a.seed.unwrap_or(defaults.seed),
        scales: a.scales.clone().unwrap_or(defaults.scales),
        ablations: a.ablations,
        grasps: a.grasps,
        sensor: a.sensor,
        generic: a.generic,
        objects: a.objects.clone(),
        fuse: read_params(a.fuse.as_deref(), "fusion")?,
        dump: a.dump.clone(),
        prior: read_params(a.prior.as_deref(), "prior")?,
    };
    let grasp_model: Option<Arc<dyn crate::pipeline::GraspModel>> = if a.grasps > 0 {
        Some(Arc::new(super::run::load_grasp_model(
            a.grasp_model.clone(),
        )?))
    } else {
        None
    };
    let bar = progress(g, params.count.min(10_000) as u64, "evaluating");
    let cancel = std::sync::atomic::AtomicBool::new(false);
    let report = crate::eval::run_with_grasps(
        &params,
        &model,
        grasp_model.as_ref(),
        &cancel,
        &mut |done, total| {
            bar.set_length(total as u64);
            bar.set_position(done as u64);
        },
    )?;
    bar.finish_and_clear();
    let table = markdown(&report);
    if let Some(path) = &a.output {
        crate::cloud::io::atomic_write(path, |w| w.write_all(table.as_bytes()))
            .with_context(|| format!("cannot write {}", path.display()))?;
        let json = path.with_extension("json");
        let body = serde_json::to_vec_pretty(&report)?;
        crate::cloud::io::atomic_write(&json, |w| w.write_all(&body))
            .with_context(|| format!("cannot write {}", json.display()))?;
    }
    emit(g, &report, || table.clone())
}

/// A JSON parameter file (`--prior`, `--fuse`): fields left out keep their defaults.
fn read_params<T: serde::de::DeserializeOwned>(
    path: Option<&std::path::Path>,
    what: &str,
) -> anyhow::Result<Option<T>> {
    let Some(path) = path else {
        return Ok(None);
    };
    let text =
        std::fs::read_to_string(path).with_context(|| format!("cannot read {}", path.display()))?;
    let params = serde_json::from_str(&text)
        .with_context(|| format!("{} is not a {what} parameter file", path.display()))?;
    Ok(Some(params))
}
