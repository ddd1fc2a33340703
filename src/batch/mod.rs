//! Failure triage at data-set scale (`tosc batch`, `tosc compare`): every case through the
//! pipeline, its figures turned into flags, one self-contained HTML page over the run.
//!
//! A run directory holds `batch.json` (what ran: the cases in order, the parameters),
//! `cases/ID/` (`report.json`, `session.json`, thumbnails, `case.rrd`), `summary.json` and
//! `index.html`. Shards of one batch (`--shard I/N`) write into one run directory (or into
//! several that `--merge` gathers); every file is written atomically, so an interrupted run
//! loses at most the cases in flight and `--resume` skips the finished ones by key.

pub mod bench;
pub mod case;
pub mod cases;
pub mod compare;
pub mod flags;
pub mod html;

use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};

use serde::{Deserialize, Serialize};

pub use cases::CaseSpec;
pub use flags::{Flag, Rules};

use crate::cloud::io::atomic_write;
use crate::pipeline::grasp::GraspModel;
use crate::pipeline::{PipelineParams, ShapeModel};

/// Errors of a batch as a whole (a case's own failure is in its [`CaseReport`]).
#[derive(Debug, thiserror::Error)]
pub enum BatchError {
    /// An input that is no folder of scans, manifest or scan; or a bad sidecar or row.
    #[error("{}: {detail}", path.display())]
    Input {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        detail: String,
    },
    /// A benchmark sample could not be made.
    #[error("benchmark: {0}")]
    Benchmark(String),
    /// A rules file that cannot be read or parsed.
    #[error("rules {}: {detail}", path.display())]
    Rules {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        detail: String,
    },
    /// A run directory's file that cannot be read or written.
    #[error("{}: {detail}", path.display())]
    Run {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        detail: String,
    },
    /// No cases.
    #[error("no cases to run")]
    Empty,
}

fn run_error(path: &Path, e: impl std::fmt::Display) -> BatchError {
    BatchError::Run {
        path: path.to_path_buf(),
        detail: e.to_string(),
    }
}

/// How a case ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Status {
    /// Every stage ran.
    Ok,
    /// A stage (or reading the case) failed.
    Failed,
    /// The time limit stopped it.
    TimedOut,
}

/// Why a case failed.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CaseError {
    /// The stage that failed (`None`: before the pipeline, reading the case).
    pub stage: Option<String>,
    /// The message, naming the file where there is one.
    pub message: String,
}

/// A finished stage's time.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct StageTime {
    /// The stage's name.
    pub stage: String,
    /// Seconds.
    pub seconds: f64,
}

/// A candidate's alignment.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct IcpFigures {
    /// Scale of `tr(k ·)`.
    pub scale: f64,
    /// Whole-shape RMSE, mm.
    pub rmse_mm: f64,
    /// Task-region RMSE, mm (masks on both sides).
    pub task_rmse_mm: Option<f64>,
    /// Point-to-point iterations.
    pub iterations: usize,
    /// Whether the point-to-point run met its tolerance (or the refinement converged).
    pub converged: bool,
}

/// Figures against the ground truth (metres, object frame; CD-ℓ2 as the paper's, F-Score at
/// 1 cm).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TruthFigures {
    /// Points of the truth.
    pub truth_points: usize,
    /// The partial scan's CD-ℓ2, m².
    pub input_cd_l2: f64,
    /// The restored shape's CD-ℓ2, m² (`None` when the run stopped before stage 8).
    pub restored_cd_l2: Option<f64>,
    /// The restored shape's F-Score at 1 cm.
    pub restored_fscore: Option<f64>,
    /// Each fused candidate's CD-ℓ2, m².
    pub candidates_cd_l2: Vec<f64>,
    /// The candidate closest to the truth.
    pub closest: Option<usize>,
}

/// Figures of stage 9.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct GraspFigures {
    /// Grasps sampled.
    pub count: usize,
    /// What they were measured against: `mesh` or `restored`.
    pub against: String,
    /// Mean penetration depth, cm.
    pub depth_cm: f64,
    /// Mean penetration volume, cm³.
    pub volume_cm3: f64,
    /// Share in contact, %.
    pub contact_percent: f64,
    /// Mean simulated displacement, cm (when simulated).
    pub displacement_cm: Option<f64>,
    /// Six-direction success, % (when simulated).
    pub success_percent: Option<f64>,
    /// The grasp with the smallest penetration among those in contact, and the one with
    /// the largest.
    pub best: Option<usize>,
    /// See `best`.
    pub worst: Option<usize>,
}

/// One set of grasps measured against an object (no simulation).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct GraspSetFigures {
    /// Grasps measured.
    pub count: usize,
    /// Mean penetration depth, cm.
    pub depth_cm: f64,
    /// Mean penetration volume, cm³.
    pub volume_cm3: f64,
    /// Share in contact, %.
    pub contact_percent: f64,
}

/// Our grasps beside the reference's on the same object, measured the same way.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ReferenceFigures {
    /// What both sets were measured against: `mesh` (the case's object) or `truth` (its
    /// ground truth, a cloud or mesh).
    pub against: String,
    /// The hand that poses the reference's vectors (`--reference-hand`).
    pub hand: String,
    /// Our `FlowGrasp` grasps.
    pub ours: GraspSetFigures,
    /// The reference's.
    pub reference: GraspSetFigures,
}

/// Everything measured of a case.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct Figures {
    /// Points after stage 0.
    pub input_points: Option<usize>,
    /// Which prior served ("prior:mug template 3", "prior:generic …").
    pub prior: Option<String>,
    /// The fitted prior's up (category priors that rest upright).
    pub prior_up: Option<[f32; 3]>,
    /// Angle of `prior_up` to the case's gravity up, degrees.
    pub prior_up_angle_deg: Option<f64>,
    /// Task parts the regions stage chose.
    pub task_parts: Vec<String>,
    /// Each candidate's DAE plausibility.
    pub plausibility: Vec<f32>,
    /// Each candidate's Eq. 7 logit.
    pub logits: Vec<f32>,
    /// The restored candidate.
    pub chosen: Option<usize>,
    /// Each candidate's alignment.
    pub icp: Vec<IcpFigures>,
    /// Against the ground truth, when the case has one.
    pub truth: Option<TruthFigures>,
    /// Stage 9, when grasps were asked for.
    pub grasps: Option<GraspFigures>,
    /// Our grasps against the reference's, when the case imports them.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub reference: Option<ReferenceFigures>,
    /// Why a case with reference grasps has no comparison (no object, a bad file, a hand
    /// that does not fit the vectors).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub reference_note: Option<String>,
}

/// A case's `report.json`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CaseReport {
    /// The case's id.
    pub id: String,
    /// The key of its input files and parameters (`--resume`).
    pub key: String,
    /// The case as given.
    pub spec: CaseSpec,
    /// How it ended.
    pub status: Status,
    /// Why it failed.
    pub error: Option<CaseError>,
    /// Wall time, s.
    pub seconds: f64,
    /// The time limit it ran under, s.
    pub time_limit_s: Option<f64>,
    /// Each finished stage's time.
    pub stages: Vec<StageTime>,
    /// What was measured.
    pub figures: Figures,
    /// The flags raised (by the run's rules).
    pub flags: Vec<Flag>,
    /// Files written, relative to the case folder: `session.json`, thumbnails, `case.rrd`.
    pub files: Vec<String>,
}

/// Where recordings go.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum RrdMode {
    /// None.
    #[default]
    None,
    /// `cases/ID/case.rrd`.
    PerCase,
}

/// The models a batch shares among its cases.
#[derive(Clone, Default)]
pub struct Models {
    /// Stages 7–8.
    pub shape: Option<Arc<dyn ShapeModel>>,
    /// Stage 9 (grasps asked for).
    pub grasp: Option<Arc<dyn GraspModel>>,
}

/// What every case runs with.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct BatchParams {
    /// The pipeline's parameters (a case's sensor goes into the prior's on top).
    pub pipeline: PipelineParams,
    /// Category for cases that give none.
    pub category: Option<String>,
    /// Task for cases that give none.
    pub task: Option<String>,
    /// Grasps per case (stage 9), 0: stop at stage 8.
    pub grasps: usize,
    /// Seconds per case before it is stopped (`None`: no limit).
    pub time_limit_s: Option<f64>,
    /// Recordings.
    pub rrd: RrdMode,
    /// Offscreen thumbnails.
    pub thumbnails: bool,
    /// Unit scale applied to every file read.
    pub scale: f32,
    /// The hand of the cases' reference grasps (`shadow`, or `mano:FILE.npz` for the
    /// reference's 61-value MANO vectors); `None`: the Shadow hand.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub reference_hand: Option<String>,
}

impl Default for BatchParams {
    fn default() -> Self {
        Self {
            pipeline: PipelineParams::default(),
            category: None,
            task: None,
            grasps: 0,
            time_limit_s: None,
            rrd: RrdMode::None,
            thumbnails: true,
            scale: 1.0,
            reference_hand: None,
        }
    }
}

/// `--shard I/N`: case `k` of the collected order belongs to shard `k mod N`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct Shard {
    /// This shard, `0..count`.
    pub index: usize,
    /// Shards in all.
    pub count: usize,
}

impl std::str::FromStr for Shard {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        let (i, n) = s
            .split_once('/')
            .ok_or_else(|| format!("--shard must be I/N, got {s:?}"))?;
        let i: usize = i
            .trim()
            .parse()
            .map_err(|_| format!("bad shard index {i:?}"))?;
        let n: usize = n
            .trim()
            .parse()
            .map_err(|_| format!("bad shard count {n:?}"))?;
        if n == 0 || i >= n {
            return Err(format!("--shard I/N needs 0 <= I < N, got {s}"));
        }
        Ok(Self { index: i, count: n })
    }
}

/// How to run.
#[derive(Debug, Clone)]
pub struct RunOptions {
    /// Parallel cases.
    pub jobs: usize,
    /// Skip cases whose `report.json` has the same key.
    pub resume: bool,
    /// Run only this shard.
    pub shard: Option<Shard>,
    /// The flags' rules.
    pub rules: Rules,
}

impl Default for RunOptions {
    fn default() -> Self {
        Self {
            jobs: 1,
            resume: false,
            shard: None,
            rules: Rules::default(),
        }
    }
}

/// What [`run`] reports as it goes.
#[derive(Debug, Clone)]
pub enum Progress {
    /// Cases to run (after the shard and resumed cases).
    Start {
        /// To run.
        total: usize,
        /// Skipped, finished before.
        resumed: usize,
    },
    /// A case finished.
    Finished {
        /// Its id.
        id: String,
        /// How.
        status: Status,
        /// Flags raised.
        flags: usize,
    },
}

/// `batch.json`: what ran.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct BatchManifest {
    /// `tosc-batch`.
    pub format: String,
    /// The tool's version.
    pub tosc_version: String,
    /// The parameters.
    pub params: BatchParams,
    /// Every case of the batch, in order (all shards).
    pub cases: Vec<CaseSpec>,
}

impl BatchManifest {
    /// The cases' ids, in order: what makes two manifests one batch (with the parameters).
    fn case_ids(&self) -> Vec<&str> {
        self.cases.iter().map(|c| c.id.as_str()).collect()
    }
}

/// Format tag of `batch.json`.
pub const BATCH_FORMAT: &str = "tosc-batch";

/// The run's summary (`summary.json`, the report's header).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Summary {
    /// Cases in the report.
    pub cases: usize,
    /// Cases that ran through.
    pub ok: usize,
    /// Failed cases.
    pub failed: usize,
    /// Timed-out cases.
    pub timed_out: usize,
    /// Cases listed in `batch.json` with no report (not run yet, or another shard's).
    pub missing: usize,
    /// Cases with at least one flag.
    pub flagged: usize,
    /// Count per rule, sorted by rule.
    pub flag_counts: Vec<(String, usize)>,
    /// Sum of the cases' wall times, s.
    pub case_seconds: f64,
}

/// Folder of case `id` in `run_dir`.
#[must_use]
pub fn case_dir(run_dir: &Path, id: &str) -> PathBuf {
    run_dir.join("cases").join(id)
}

/// Writes JSON atomically.
///
/// # Errors
/// [`BatchError::Run`] naming the file.
pub fn write_json<T: Serialize>(path: &Path, value: &T) -> Result<(), BatchError> {
    let text = serde_json::to_string_pretty(value).map_err(|e| run_error(path, e))?;
    atomic_write(path, |w| {
        w.write_all(text.as_bytes())?;
        w.write_all(b"\n")
    })
    .map_err(|e| run_error(path, e))
}

fn read_json<T: for<'de> Deserialize<'de>>(path: &Path) -> Result<T, BatchError> {
    let text = std::fs::read_to_string(path).map_err(|e| run_error(path, e))?;
    serde_json::from_str(&text).map_err(|e| run_error(path, e))
}

/// Reads a run directory's `batch.json`.
///
/// # Errors
/// [`BatchError::Run`] when it is missing or not a batch manifest.
pub fn read_manifest(run_dir: &Path) -> Result<BatchManifest, BatchError> {
    let path = run_dir.join("batch.json");
    let m: BatchManifest = read_json(&path)?;
    if m.format != BATCH_FORMAT {
        return Err(run_error(&path, format!("not a {BATCH_FORMAT} file")));
    }
    Ok(m)
}

/// The reports in `run_dir` of the manifest's cases, in its order (cases without one are
/// left out); unreadable reports are errors.
///
/// # Errors
/// [`BatchError::Run`] naming the report.
pub fn read_reports(
    run_dir: &Path,
    manifest: &BatchManifest,
) -> Result<Vec<CaseReport>, BatchError> {
    let mut out = Vec::new();
    for c in &manifest.cases {
        let path = case_dir(run_dir, &c.id).join("report.json");
        if path.is_file() {
            out.push(read_json(&path)?);
        }
    }
    Ok(out)
}

/// The summary of `reports` (of a manifest with `listed` cases).
#[must_use]
pub fn summarise(reports: &[CaseReport], listed: usize) -> Summary {
    let mut counts = std::collections::BTreeMap::<String, usize>::new();
    for r in reports {
        let mut rules: Vec<&str> = r.flags.iter().map(|f| f.rule.as_str()).collect();
        rules.dedup();
        for rule in rules {
            *counts.entry(rule.to_owned()).or_default() += 1;
        }
    }
    let status = |s: Status| reports.iter().filter(|r| r.status == s).count();
    Summary {
        cases: reports.len(),
        ok: status(Status::Ok),
        failed: status(Status::Failed),
        timed_out: status(Status::TimedOut),
        missing: listed.saturating_sub(reports.len()),
        flagged: reports.iter().filter(|r| !r.flags.is_empty()).count(),
        flag_counts: counts.into_iter().collect(),
        case_seconds: reports.iter().map(|r| r.seconds).sum(),
    }
}

/// Runs `cases` into `run_dir` (made if missing): writes `batch.json` (the whole list, all
/// shards), each case's folder, then [`finish`]'s summary and page. `progress` is called on
/// this thread.
///
/// # Errors
/// [`BatchError`] for the run directory; a case's failure is in its report.
#[allow(clippy::too_many_lines)] // the directory, the cases to run, the workers, the writer
pub fn run(
    cases: &[CaseSpec],
    params: &BatchParams,
    models: &Models,
    options: &RunOptions,
    run_dir: &Path,
    cancel: &AtomicBool,
    progress: &mut dyn FnMut(Progress),
) -> Result<Summary, BatchError> {
    if cases.is_empty() {
        return Err(BatchError::Empty);
    }
    std::fs::create_dir_all(run_dir.join("cases")).map_err(|e| run_error(run_dir, e))?;
    let manifest = BatchManifest {
        format: BATCH_FORMAT.into(),
        tosc_version: env!("CARGO_PKG_VERSION").into(),
        params: params.clone(),
        cases: cases.to_vec(),
    };
    let manifest_path = run_dir.join("batch.json");
    match read_manifest(run_dir) {
        Ok(old) if old == manifest => {}
        // The same batch: the same cases by id (a case's fields may have been edited: its key
        // tells), the same parameters. Shards of one batch share the directory.
        Ok(old) if old.case_ids() == manifest.case_ids() && old.params == manifest.params => {
            write_json(&manifest_path, &manifest)?;
        }
        Ok(_) if !options.resume && options.shard.is_none() => {
            write_json(&manifest_path, &manifest)?;
        }
        Ok(_) => {
            return Err(run_error(
                &manifest_path,
                "the run directory holds another batch (other cases or parameters): use a new \
                 one",
            ));
        }
        Err(_) => write_json(&manifest_path, &manifest)?,
    }
    let mine: Vec<&CaseSpec> = cases
        .iter()
        .enumerate()
        .filter(|(k, _)| options.shard.is_none_or(|s| k % s.count == s.index))
        .map(|(_, c)| c)
        .collect();
    let mut todo = Vec::new();
    let mut resumed = 0;
    for c in mine {
        let key = case::key(c, params);
        let report_path = case_dir(run_dir, &c.id).join("report.json");
        let done =
            options.resume && read_json::<CaseReport>(&report_path).is_ok_and(|r| r.key == key);
        if done {
            resumed += 1;
        } else {
            todo.push((c, key));
        }
    }
    progress(Progress::Start {
        total: todo.len(),
        resumed,
    });
    let next = AtomicUsize::new(0);
    let (tx, rx) = std::sync::mpsc::channel::<CaseReport>();
    let jobs = options.jobs.clamp(1, todo.len().max(1));
    let mut write_error = None;
    std::thread::scope(|scope| {
        for w in 0..jobs {
            let tx = tx.clone();
            let (next, todo) = (&next, &todo);
            let spawned = std::thread::Builder::new()
                .name(format!("tosc-batch-{w}"))
                .spawn_scoped(scope, move || {
                    let mut worker = case::Worker::default();
                    loop {
                        if cancel.load(Ordering::Relaxed) {
                            break;
                        }
                        let i = next.fetch_add(1, Ordering::Relaxed);
                        let Some((spec, key)) = todo.get(i) else {
                            break;
                        };
                        let mut report = worker.run(spec, key, params, models, run_dir, cancel);
                        report.flags = flags::evaluate(&report, &options.rules);
                        if tx.send(report).is_err() {
                            break;
                        }
                    }
                });
            if let Err(e) = spawned {
                tracing::error!("cannot start a batch worker: {e}");
            }
        }
        drop(tx);
        for report in rx {
            let path = case_dir(run_dir, &report.id).join("report.json");
            // The report last: a case with a report is finished.
            if let Err(e) = write_json(&path, &report) {
                tracing::error!("{e}");
                write_error.get_or_insert(e);
                continue;
            }
            progress(Progress::Finished {
                id: report.id.clone(),
                status: report.status,
                flags: report.flags.len(),
            });
        }
    });
    if let Some(e) = write_error {
        return Err(e);
    }
    finish(run_dir, &options.rules)
}

/// Re-flags every report of `run_dir` by `rules`, writes `summary.json` and `index.html`.
///
/// # Errors
/// [`BatchError::Run`] for the run directory's files.
pub fn finish(run_dir: &Path, rules: &Rules) -> Result<Summary, BatchError> {
    let manifest = read_manifest(run_dir)?;
    let mut reports = read_reports(run_dir, &manifest)?;
    for r in &mut reports {
        let flags = flags::evaluate(r, rules);
        if flags != r.flags {
            r.flags = flags;
            write_json(&case_dir(run_dir, &r.id).join("report.json"), r)?;
        }
    }
    let summary = summarise(&reports, manifest.cases.len());
    write_json(&run_dir.join("summary.json"), &summary)?;
    let page = html::page(&manifest, &reports, &summary, run_dir);
    let path = run_dir.join("index.html");
    atomic_write(&path, |w| w.write_all(page.as_bytes())).map_err(|e| run_error(&path, e))?;
    Ok(summary)
}

/// Gathers the case folders of the run directories `shards` (shards of one batch) into
/// `run_dir`, then [`finish`]es it. A shard that is `run_dir` itself stays in place.
///
/// # Errors
/// [`BatchError::Run`] when the shards are of different batches or cannot be copied.
pub fn merge(shards: &[PathBuf], run_dir: &Path, rules: &Rules) -> Result<Summary, BatchError> {
    let first = shards.first().ok_or(BatchError::Empty)?;
    let manifest = read_manifest(first)?;
    for s in &shards[1..] {
        let m = read_manifest(s)?;
        // Shards in their own directories hold their own copies of a benchmark's scans:
        // the same cases by id, at other paths.
        if m.case_ids() != manifest.case_ids() || m.params != manifest.params {
            return Err(run_error(
                &s.join("batch.json"),
                format!("another batch than {}'s", first.display()),
            ));
        }
    }
    std::fs::create_dir_all(run_dir.join("cases")).map_err(|e| run_error(run_dir, e))?;
    let same = |a: &Path| {
        a.canonicalize()
            .ok()
            .zip(run_dir.canonicalize().ok())
            .is_some_and(|(x, y)| x == y)
    };
    if !run_dir.join("batch.json").is_file() {
        write_json(&run_dir.join("batch.json"), &manifest)?;
    }
    for s in shards.iter().filter(|s| !same(s)) {
        for c in &manifest.cases {
            let from = case_dir(s, &c.id);
            if !from.join("report.json").is_file() {
                continue;
            }
            let to = case_dir(run_dir, &c.id);
            std::fs::create_dir_all(&to).map_err(|e| run_error(&to, e))?;
            let entries = std::fs::read_dir(&from).map_err(|e| run_error(&from, e))?;
            let mut files: Vec<PathBuf> =
                entries.filter_map(Result::ok).map(|e| e.path()).collect();
            // The report last, as a run writes it.
            files.sort_by_key(|p| p.file_name().is_some_and(|n| n == "report.json"));
            for f in files.iter().filter(|f| f.is_file()) {
                let Some(name) = f.file_name() else { continue };
                let dest = to.join(name);
                let bytes = std::fs::read(f).map_err(|e| run_error(f, e))?;
                atomic_write(&dest, |w| w.write_all(&bytes)).map_err(|e| run_error(&dest, e))?;
            }
        }
    }
    finish(run_dir, rules)
}
