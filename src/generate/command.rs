//! Candidates from an external program through the protocol of [`crate::plugin`]
//! (DESIGN §1; `docs/plugins.md`): the inspector writes a job directory, runs the user's
//! program on it and reads back what the program listed in `result.json`.
//!
//! The job directory holds `job.json` ([`Job`], schema [`JOB_FORMAT`] version
//! [`JOB_VERSION`]: the shared [`JobHeader`] and the scales), `depth.png` (16-bit,
//! millimetres) with its camera sidecar `depth.json`, and `partial.ply` (the input cloud). The program writes its shapes (any
//! cloud or mesh format `tosc` reads) and images (PNG) beside them, and `result.json`
//! ([`JobResult`]) listing one entry per control scale. The program's stdout and stderr go
//! to `stdout.txt` and `stderr.txt` there.
//!
//! Failures are errors that name the program and the file: a program that cannot start, a
//! timeout (the process is killed), a non-zero exit (with the tail of its stderr), a
//! missing or malformed `result.json`, a scale that was asked for and is not listed, a
//! listed file that is missing or unreadable.

use std::path::{Path, PathBuf};
use std::sync::atomic::AtomicBool;

use serde::{Deserialize, Serialize};

use super::import::{load_image, load_shape};
use super::{GenerateError, GenerateOutput, GenerateRequest, Generated, Generator, ShapeFrame};
use crate::cloud::io::IoError;
use crate::plugin::CommandParams;
use crate::plugin::{JobDir, JobHeader, JobInputs, run_program, write_inputs, write_json};

/// `format` of `job.json`.
pub const JOB_FORMAT: &str = "tosc-generate-job";
/// Schema version of `job.json`.
pub const JOB_VERSION: u32 = 1;
/// `format` of `result.json`.
pub const RESULT_FORMAT: &str = "tosc-generate-result";
/// Schema version of `result.json` this reader accepts.
pub const RESULT_VERSION: u32 = 1;

/// What the program is asked to produce.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Produce {
    /// One shape per scale (always true).
    pub shapes: bool,
    /// One RGB image per scale, optional for the program.
    pub images: bool,
    /// Points the inspector will sample from each shape (a program writing clouds may write
    /// this many).
    pub points: usize,
}

/// `job.json`: everything the program needs. Paths are relative to the job directory.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Job {
    /// Always [`JOB_FORMAT`].
    pub format: String,
    /// [`JOB_VERSION`].
    pub version: u32,
    /// The depth view, the input cloud, C, G and the seed.
    #[serde(flatten)]
    pub header: JobHeader,
    /// Control scales λ, one shape each.
    pub scales: Vec<f32>,
    /// What to produce.
    pub produce: Produce,
}

/// One entry of `result.json`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ResultCandidate {
    /// The control scale it answers.
    pub scale: f32,
    /// The shape file (cloud or mesh), relative to the job directory.
    pub shape: String,
    /// The RGB image (PNG), if any.
    #[serde(default)]
    pub image: Option<String>,
    /// Which frame the shape is in: `own` (default; aligned by search) or `input`.
    #[serde(default = "own_frame")]
    pub frame: ShapeFrame,
}

fn own_frame() -> ShapeFrame {
    ShapeFrame::Own
}

/// `result.json`: what the program wrote.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct JobResult {
    /// Always [`RESULT_FORMAT`].
    pub format: String,
    /// [`RESULT_VERSION`].
    pub version: u32,
    /// One entry per scale of the job.
    pub candidates: Vec<ResultCandidate>,
}

/// The command generator.
#[derive(Debug, Clone)]
pub struct CommandGenerator {
    params: CommandParams,
}

impl CommandGenerator {
    /// A generator running `params.program`.
    #[must_use]
    pub fn new(params: CommandParams) -> Self {
        Self { params }
    }
}

impl Generator for CommandGenerator {
    fn name(&self) -> String {
        format!("command:{}", self.params.program.display())
    }

    fn generate(
        &self,
        req: &GenerateRequest<'_>,
        cancel: &AtomicBool,
    ) -> Result<GenerateOutput, GenerateError> {
        let p = &self.params;
        let job = JobDir::new(p, "tosc-job-")?;
        let dir = job.path();
        write_job(dir, req, p.images)?;
        run_program(p, dir, cancel)?;
        read_result(dir, req)
    }
}

/// Writes `job.json`, `depth.png` (+ `depth.json`) and `partial.ply` into `dir`.
fn write_job(dir: &Path, req: &GenerateRequest<'_>, images: bool) -> Result<(), GenerateError> {
    let header = write_inputs(
        dir,
        &JobInputs {
            depth: req.depth,
            camera: req.camera,
            input: req.input,
            category: req.category.text(),
            task: req.task,
            seed: req.seed,
        },
    )?;
    let job = Job {
        format: JOB_FORMAT.into(),
        version: JOB_VERSION,
        header,
        scales: req.scales.to_vec(),
        produce: Produce {
            shapes: true,
            images,
            points: req.points,
        },
    };
    write_json(&dir.join("job.json"), &job)?;
    Ok(())
}

/// Reads and checks `result.json` and every file it lists.
fn read_result(dir: &Path, req: &GenerateRequest<'_>) -> Result<GenerateOutput, GenerateError> {
    let path = dir.join("result.json");
    let bad = |path: &Path, detail: String| GenerateError::BadOutput {
        path: path.to_path_buf(),
        detail,
    };
    let text = match std::fs::read(&path) {
        Ok(t) => t,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => {
            return Err(bad(
                &path,
                "the program exited successfully but wrote no result.json".into(),
            ));
        }
        Err(e) => return Err(IoError::new(&path, e).into()),
    };
    let result: JobResult = serde_json::from_slice(&text)
        .map_err(|e| bad(&path, format!("not a valid {RESULT_FORMAT} JSON: {e}")))?;
    if result.format != RESULT_FORMAT || result.version != RESULT_VERSION {
        return Err(bad(
            &path,
            format!(
                "expected format {RESULT_FORMAT:?} version {RESULT_VERSION}, got {:?} version {}",
                result.format, result.version
            ),
        ));
    }
    let mut candidates = Vec::with_capacity(req.scales.len());
    let mut missing = Vec::new();
    for (i, &scale) in req.scales.iter().enumerate() {
        let Some(entry) = result
            .candidates
            .iter()
            .find(|c| (c.scale - scale).abs() <= 1e-6)
        else {
            missing.push(scale);
            continue;
        };
        let shape_path = resolve(dir, &entry.shape).map_err(|d| bad(&path, d))?;
        let (cloud, mesh) = load_shape(&shape_path, req.points, req.seed.wrapping_add(i as u64))?;
        let image = match &entry.image {
            Some(name) => {
                let image_path = resolve(dir, name).map_err(|d| bad(&path, d))?;
                Some(load_image(&image_path)?)
            }
            None => None,
        };
        candidates.push(Generated {
            scale,
            cloud,
            mesh,
            image,
            frame: entry.frame,
            source: shape_path.display().to_string(),
        });
    }
    if !missing.is_empty() {
        return Err(bad(
            &path,
            format!(
                "partial output: no candidate for scale(s) {missing:?} (listed: {:?})",
                result
                    .candidates
                    .iter()
                    .map(|c| c.scale)
                    .collect::<Vec<_>>()
            ),
        ));
    }
    Ok(GenerateOutput {
        candidates,
        prior: None,
    })
}

/// A listed file, relative to the job directory, that must stay inside it.
fn resolve(dir: &Path, name: &str) -> Result<PathBuf, String> {
    let rel = Path::new(name);
    if rel.is_absolute()
        || rel
            .components()
            .any(|c| matches!(c, std::path::Component::ParentDir))
    {
        return Err(format!(
            "listed file {name:?} must be a path relative to the job directory, inside it"
        ));
    }
    Ok(dir.join(rel))
}
