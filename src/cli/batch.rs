//! `tosc batch` and `tosc compare`: many cases through the pipeline into one run directory
//! with flags and an HTML report (docs/batch.md), and two such runs compared.

use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::AtomicBool;

use anyhow::Context;
use serde::Serialize;

use super::GlobalArgs;
use super::common::emit;
use super::run::PipelineArgs;
use crate::batch::bench::BenchmarkSpec;
use crate::batch::{self, BatchParams, Models, Progress, RrdMode, Rules, RunOptions, Shard};

/// Arguments of `tosc batch`.
#[derive(Debug, clap::Args)]
#[allow(clippy::struct_excessive_bools)] // command-line switches
pub struct BatchArgs {
    /// Folders of scans (each `SCAN.ext` with an optional `SCAN.json` sidecar: category,
    /// task, sensor, up, object, truth), manifests (`.jsonl`, `.csv`, one case a row, the
    /// same fields and `input`), the reference's OakInk-PartialPC tree, or single scans.
    #[arg(value_name = "INPUT")]
    pub inputs: Vec<PathBuf>,
    /// Run a benchmark instead: `procedural[:N]` (N held-out procedural objects, default
    /// 22) or `ycb[:SCANS]` (the YCB test split, SCANS virtual scans per object, default 1;
    /// `scripts/ycb.sh` installs the meshes). Its scans are written under `RUN_DIR/inputs`.
    #[arg(long, value_name = "NAME[:N]", conflicts_with = "inputs")]
    pub benchmark: Option<BenchmarkSpec>,
    /// The run directory.
    #[arg(short, long, value_name = "RUN_DIR")]
    pub output: PathBuf,
    /// Category for cases that give none.
    #[arg(long)]
    pub category: Option<String>,
    /// Task for cases that give none.
    #[arg(long)]
    pub task: Option<String>,
    /// The pipeline's parameters, as `tosc run` takes them.
    #[command(flatten)]
    pub pipeline: PipelineArgs,
    /// Go on to K grasps per case (stage 9), measured against the case's object mesh when
    /// it has one, else the restored shape.
    #[arg(long, value_name = "K")]
    pub grasps: Option<usize>,
    /// Simulate the grasps (displacement and the six-direction test).
    #[arg(long, requires = "grasps")]
    pub physics: bool,
    /// Refinement iterations of the grasps against the object (default 40; 0: as sampled).
    #[arg(long, value_name = "N", requires = "grasps")]
    pub refine: Option<usize>,
    /// A folder of reference grasps (another method's, measured beside ours on the same
    /// object and flagged by `worse_than_reference`): `{cat}-{intent}-{oid}.npz` for
    /// OakInk-PartialPC samples (`scripts/convert_reference_grasps.py res_diffuser.pkl DIR`),
    /// else `ID.npz` / `ID.json`. Sidecars and manifests may name a case's own file
    /// (`reference_grasps`).
    #[arg(long, value_name = "DIR", requires = "grasps")]
    pub reference_grasps: Option<PathBuf>,
    /// The hand that poses the reference grasps: `shadow`, or `mano:FILE.npz` for the
    /// reference's 61-value MANO vectors (MANO cannot ship; see docs/hands.md).
    #[arg(long, value_name = "HAND")]
    pub reference_hand: Option<String>,
    /// Seconds per case before it is stopped and recorded as timed out.
    #[arg(long, value_name = "S")]
    pub time_limit: Option<f64>,
    /// `per-case`: a `case.rrd` recording in each case folder.
    #[arg(long, value_enum, default_value = "none")]
    pub rrd: RrdArg,
    /// No thumbnails (no renderer needed).
    #[arg(long)]
    pub no_thumbnails: bool,
    /// Skip cases whose report has the same key (input files and parameters).
    #[arg(long)]
    pub resume: bool,
    /// Cases run at once.
    #[arg(long, default_value_t = 1, value_name = "N")]
    pub jobs: usize,
    /// Run only shard I of N (case k belongs to shard k mod N); shards may share `RUN_DIR`.
    #[arg(long, value_name = "I/N")]
    pub shard: Option<Shard>,
    /// The failure rules (TOML; default the shipped `assets/batch/rules.toml`).
    #[arg(long, value_name = "FILE")]
    pub rules: Option<PathBuf>,
    /// Merge: gather the case folders of these run directories (shards of one batch) into
    /// `RUN_DIR` and write its report; no case runs.
    #[arg(long, value_name = "SHARD_DIR", num_args = 1.., conflicts_with_all = ["inputs", "benchmark"])]
    pub merge: Vec<PathBuf>,
    /// Re-flag `RUN_DIR`'s cases by `--rules` and rewrite its report; no case runs.
    #[arg(long, conflicts_with_all = ["inputs", "benchmark", "merge"])]
    pub report_only: bool,
}

/// `tosc batch --rrd`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum RrdArg {
    /// No recordings.
    None,
    /// `cases/ID/case.rrd`.
    PerCase,
}

#[derive(Serialize)]
struct BatchReport<'a> {
    run_dir: &'a std::path::Path,
    report: PathBuf,
    summary: batch::Summary,
    wall_seconds: f64,
    cases_per_second: Option<f64>,
}

#[allow(clippy::too_many_lines)] // parse, collect the cases, load the models, run, print
pub(super) fn run(g: &GlobalArgs, a: &BatchArgs) -> anyhow::Result<()> {
    let rules = match &a.rules {
        Some(p) => Rules::load(p)?,
        None => Rules::default(),
    };
    let t0 = std::time::Instant::now();
    if a.report_only || !a.merge.is_empty() {
        let summary = if a.report_only {
            batch::finish(&a.output, &rules)?
        } else {
            batch::merge(&a.merge, &a.output, &rules)?
        };
        return print(g, a, summary, t0, 0);
    }
    let mut pipeline = a.pipeline.params()?;
    if let Some(k) = a.grasps {
        anyhow::ensure!(k > 0, "--grasps must be at least 1");
        pipeline.grasp.physics = a.physics;
        if let Some(n) = a.refine {
            pipeline.grasp.refine.iterations = n;
        }
    }
    if let Some(t) = a.time_limit {
        anyhow::ensure!(
            t.is_finite() && t > 0.0,
            "--time-limit must be positive, got {t}"
        );
    }
    anyhow::ensure!(a.jobs > 0, "--jobs must be at least 1");
    super::common::prepare_outputs(&[a.output.as_path()], &[])?;
    let cases = if let Some(spec) = a.benchmark {
        batch::bench::materialise(spec, pipeline.seed, &a.output.join("inputs"))?
    } else {
        anyhow::ensure!(
            !a.inputs.is_empty(),
            "give inputs (folders, manifests, scans), --benchmark or --merge"
        );
        batch::cases::collect(&a.inputs)?
    };
    let mut cases = cases;
    if let Some(dir) = &a.reference_grasps {
        anyhow::ensure!(
            dir.is_dir(),
            "--reference-grasps {}: not a folder",
            dir.display()
        );
        let n = batch::cases::attach_reference_grasps(&mut cases, dir);
        tracing::info!(
            "reference grasps for {n} of {} case(s) in {}",
            cases.len(),
            dir.display()
        );
    }
    if let Some(h) = &a.reference_hand {
        // A hand that cannot load fails before any case runs.
        crate::hand::load_hand(h).with_context(|| format!("--reference-hand {h}"))?;
    }
    let params = BatchParams {
        pipeline,
        category: a.category.clone(),
        task: a.task.clone(),
        grasps: a.grasps.unwrap_or(0),
        time_limit_s: a.time_limit,
        rrd: match a.rrd {
            RrdArg::None => RrdMode::None,
            RrdArg::PerCase => RrdMode::PerCase,
        },
        thumbnails: !a.no_thumbnails,
        scale: g.scale,
        reference_hand: a.reference_hand.clone(),
    };
    let shape = match crate::models::dae::Dae::load_default() {
        Ok(d) => Some(Arc::new(d) as Arc<dyn crate::pipeline::ShapeModel>),
        Err(e) => {
            tracing::warn!("no plausibility model: every case stops at the score stage: {e}");
            None
        }
    };
    let grasp = match a.grasps {
        Some(_) => Some(Arc::new(super::run::load_grasp_model(None)?)
            as Arc<dyn crate::pipeline::grasp::GraspModel>),
        None => None,
    };
    let models = Models { shape, grasp };
    let options = RunOptions {
        jobs: a.jobs,
        resume: a.resume,
        shard: a.shard,
        rules,
    };
    let bar = super::common::progress(g, 0, "cases");
    if let Ok(style) = indicatif::ProgressStyle::with_template(
        "{msg} {bar:30} {pos}/{len} {per_sec} eta {eta} ({elapsed})",
    ) {
        bar.set_style(style);
    }
    let mut ran = 0usize;
    let mut failed = 0usize;
    let cancel = AtomicBool::new(false);
    let summary = batch::run(
        &cases,
        &params,
        &models,
        &options,
        &a.output,
        &cancel,
        &mut |p| match p {
            Progress::Start { total, resumed } => {
                bar.set_length(total as u64);
                if resumed > 0 {
                    tracing::info!("{resumed} case(s) finished before: skipped (--resume)");
                }
            }
            Progress::Finished { id, status, flags } => {
                ran += 1;
                if status != batch::Status::Ok {
                    failed += 1;
                    bar.suspend(|| tracing::warn!("case {id}: {status:?}"));
                }
                bar.set_message(format!(
                    "cases ({failed} failed, last {id}: {flags} flag(s))"
                ));
                bar.inc(1);
            }
        },
    )?;
    bar.finish_and_clear();
    print(g, a, summary, t0, ran)
}

#[allow(clippy::format_push_string)] // a few lines of text
fn print(
    g: &GlobalArgs,
    a: &BatchArgs,
    summary: batch::Summary,
    t0: std::time::Instant,
    ran: usize,
) -> anyhow::Result<()> {
    let wall = t0.elapsed().as_secs_f64();
    #[allow(clippy::cast_precision_loss)]
    let rep = BatchReport {
        run_dir: &a.output,
        report: a.output.join("index.html"),
        cases_per_second: (ran > 0).then(|| ran as f64 / wall),
        wall_seconds: wall,
        summary,
    };
    emit(g, &rep, || {
        let s = &rep.summary;
        let mut t = format!(
            "{} cases: {} ok, {} failed, {} timed out{}; {} flagged",
            s.cases,
            s.ok,
            s.failed,
            s.timed_out,
            if s.missing > 0 {
                format!(", {} not run", s.missing)
            } else {
                String::new()
            },
            s.flagged
        );
        for (rule, n) in &s.flag_counts {
            t += &format!("\n  {rule}: {n}");
        }
        if let Some(r) = rep.cases_per_second {
            t += &format!("\n{ran} case(s) run in {wall:.1} s ({r:.3} cases/s)");
        }
        t += &format!("\nreport: {}", rep.report.display());
        t
    })
}

/// Arguments of `tosc compare`.
#[derive(Debug, clap::Args)]
pub struct CompareArgs {
    /// The baseline run directory.
    pub a: PathBuf,
    /// The run compared with it.
    pub b: PathBuf,
    /// Write `compare.json` and `index.html` here.
    #[arg(short, long, value_name = "DIR")]
    pub output: Option<PathBuf>,
}

#[allow(clippy::format_push_string)] // a few lines of text
pub(super) fn compare(g: &GlobalArgs, a: &CompareArgs) -> anyhow::Result<()> {
    if let Some(dir) = &a.output {
        super::common::prepare_dir(dir)?;
    }
    let c = batch::compare::compare(&a.a, &a.b)?;
    if let Some(dir) = &a.output {
        batch::write_json(&dir.join("compare.json"), &c)?;
        let page = batch::compare::page(&c);
        let path = dir.join("index.html");
        crate::cloud::io::atomic_write(&path, |w| w.write_all(page.as_bytes()))
            .with_context(|| path.display().to_string())?;
    }
    emit(g, &c, || {
        let mut t = format!(
            "{} -> {}: {} regressions, {} improvements, {} unchanged",
            c.a, c.b, c.regressions, c.improvements, c.unchanged
        );
        for d in c.cases.iter().filter(|d| d.verdict != "same").take(10) {
            t += &format!(
                "\n  {} {}: {:?} -> {:?}, CD x{}{}",
                d.verdict,
                d.id,
                d.status.0,
                d.status.1,
                d.log_cd_ratio
                    .map_or_else(|| "?".to_owned(), |l| format!("{:.2}", l.exp())),
                if d.new_flags.is_empty() {
                    String::new()
                } else {
                    format!(", new flags {}", d.new_flags.join(", "))
                }
            );
        }
        t
    })
}
