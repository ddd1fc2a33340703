//! `tosc eval --benchmark procedural [--count N] [--ablations]`: completion quality of the
//! full method and its ablations on a procedural benchmark (stage 10; `eval`).

use std::path::PathBuf;
use std::sync::Arc;

use anyhow::Context;
use clap::Args;

use super::GlobalArgs;
use super::common::{emit, load_dae, progress};
use crate::eval::{EvalParams, markdown};
use crate::pipeline::ShapeModel;

/// Arguments of `tosc eval`.
#[derive(Debug, Args)]
pub struct EvalArgs {
    /// The benchmark: `procedural` (procedural objects scanned by the virtual scanner,
    /// with known complete shapes and task regions).
    #[arg(long, default_value = "procedural")]
    pub benchmark: String,
    /// Samples (the 11 categories and 4 intents in turn).
    #[arg(long, default_value_t = 22)]
    pub count: usize,
    /// Seed of the sample stream and the pipeline.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Control scales λ, comma-separated.
    #[arg(long, default_value = "0.3,0.5,0.7,0.9", value_delimiter = ',')]
    pub scales: Vec<f32>,
    /// Also run w/o TCG, w/o TSR and w/o TOSC.
    #[arg(long)]
    pub ablations: bool,
    /// Give the prior generator each scan's camera position (`tosc run --sensor`).
    #[arg(long)]
    pub sensor: bool,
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

pub(super) fn run(g: &GlobalArgs, a: &EvalArgs) -> anyhow::Result<()> {
    anyhow::ensure!(
        a.benchmark == "procedural",
        "--benchmark must be procedural, got {:?}",
        a.benchmark
    );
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
    let params = EvalParams {
        count: a.count,
        seed: a.seed,
        scales: a.scales.clone(),
        ablations: a.ablations,
        sensor: a.sensor,
    };
    let bar = progress(g, a.count as u64, "evaluating");
    let cancel = std::sync::atomic::AtomicBool::new(false);
    let report = crate::eval::run(&params, &model, &cancel, &mut |done, _| {
        bar.set_position(done as u64);
    })?;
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
