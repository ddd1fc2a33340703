//! The external command protocol (DESIGN §1; `docs/plugins.md`): the inspector writes a job
//! directory, runs the user's program with the directory as its last argument — directly,
//! never through a shell — under a time limit, and reads back what the program listed in
//! `result.json`.
//!
//! The job directory holds `job.json` ([`Job`], schema [`JOB_FORMAT`] version
//! [`JOB_VERSION`]), `depth.png` (16-bit, millimetres) with its camera sidecar
//! `depth.json`, and `partial.ply` (the input cloud). The program writes its shapes (any
//! cloud or mesh format `tosc` reads) and images (PNG) beside them, and `result.json`
//! ([`JobResult`]) listing one entry per control scale. The program's stdout and stderr go
//! to `stdout.txt` and `stderr.txt` there.
//!
//! Failures are errors that name the program and the file: a program that cannot start, a
//! timeout (the process is killed), a non-zero exit (with the tail of its stderr), a
//! missing or malformed `result.json`, a scale that was asked for and is not listed, a
//! listed file that is missing or unreadable.

use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::sync::atomic::AtomicBool;
use std::time::{Duration, Instant};

use serde::{Deserialize, Serialize};

use super::import::{load_image, load_shape};
use super::{
    GenerateError, GenerateOutput, GenerateRequest, Generated, Generator, ShapeFrame, check_cancel,
};
use crate::cloud::io::{IoError, atomic_write, write_cloud};
use crate::geom::camera::{Intrinsics, Pose};
use crate::geom::depth::io::DEPTH_UNIT_M;
use crate::geom::depth::write_depth;

/// `format` of `job.json`.
pub const JOB_FORMAT: &str = "tosc-generate-job";
/// Schema version of `job.json`.
pub const JOB_VERSION: u32 = 1;
/// `format` of `result.json`.
pub const RESULT_FORMAT: &str = "tosc-generate-result";
/// Schema version of `result.json` this reader accepts.
pub const RESULT_VERSION: u32 = 1;

/// Parameters of the command generator.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct CommandParams {
    /// The program (a path, or a name looked up on `PATH`).
    pub program: PathBuf,
    /// Arguments before the job directory (default none).
    pub args: Vec<String>,
    /// Time limit in seconds (default 600: a diffusion model on a CPU is slow).
    pub timeout_s: f64,
    /// Where to make the job directory (it is kept); `None` = a temporary directory,
    /// removed afterwards (default).
    pub job_dir: Option<PathBuf>,
    /// Ask for RGB images as well as shapes (default true).
    pub images: bool,
}

impl Default for CommandParams {
    fn default() -> Self {
        Self {
            program: PathBuf::new(),
            args: Vec::new(),
            timeout_s: 600.0,
            job_dir: None,
            images: true,
        }
    }
}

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
    /// The depth image (16-bit PNG; value × `depth_unit_m` = metres along the camera z; 0 =
    /// no depth).
    pub depth_png: String,
    /// Metres per PNG unit.
    pub depth_unit_m: f32,
    /// Camera intrinsics (pixels; `OpenCV` convention).
    pub intrinsics: Intrinsics,
    /// Camera pose in the object frame (rotation columns = camera axes; position).
    pub pose: Pose,
    /// The partial input cloud (PLY).
    pub partial_ply: String,
    /// Category prompt C.
    pub category: String,
    /// Task text G.
    pub task: String,
    /// Control scales λ, one shape each.
    pub scales: Vec<f32>,
    /// Seed for every random choice of the program.
    pub seed: u64,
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
        if !(p.timeout_s.is_finite() && p.timeout_s > 0.0) {
            return Err(GenerateError::InvalidParameter {
                name: "command.timeout_s",
                detail: format!("must be positive, got {}", p.timeout_s),
            });
        }
        let temp;
        let dir: &Path = if let Some(d) = &p.job_dir {
            std::fs::create_dir_all(d).map_err(|e| IoError::new(d, e))?;
            d
        } else {
            temp = tempfile::Builder::new()
                .prefix("tosc-job-")
                .tempdir()
                .map_err(|e| IoError::new(&std::env::temp_dir(), e))?;
            temp.path()
        };
        write_job(dir, req, p.images)?;
        run_program(p, dir, cancel)?;
        read_result(dir, req)
    }
}

/// Writes `job.json`, `depth.png` (+ `depth.json`) and `partial.ply` into `dir`.
fn write_job(dir: &Path, req: &GenerateRequest<'_>, images: bool) -> Result<(), GenerateError> {
    write_depth(&dir.join("depth.png"), req.depth, req.camera)?;
    write_cloud(&dir.join("partial.ply"), req.input)?;
    let job = Job {
        format: JOB_FORMAT.into(),
        version: JOB_VERSION,
        depth_png: "depth.png".into(),
        depth_unit_m: DEPTH_UNIT_M,
        intrinsics: req.camera.intrinsics,
        pose: req.camera.pose,
        partial_ply: "partial.ply".into(),
        category: req.category.name().into(),
        task: req.task.into(),
        scales: req.scales.to_vec(),
        seed: req.seed,
        produce: Produce {
            shapes: true,
            images,
            points: req.points,
        },
    };
    let path = dir.join("job.json");
    atomic_write(&path, |w| {
        serde_json::to_writer_pretty(&mut *w, &job).map_err(std::io::Error::other)?;
        w.write_all(b"\n")
    })?;
    Ok(())
}

/// Runs the program on `dir` (no shell), polling for exit, cancellation and the time limit;
/// its output goes to `stdout.txt` and `stderr.txt` there. Shared with the regions stage's
/// command protocol (`regions::command`).
///
/// # Errors
/// [`GenerateError::Spawn`], [`GenerateError::Timeout`], [`GenerateError::Failed`] (with
/// the tail of its stderr), [`GenerateError::Cancelled`].
pub fn run_program(
    p: &CommandParams,
    dir: &Path,
    cancel: &AtomicBool,
) -> Result<(), GenerateError> {
    let out_path = dir.join("stdout.txt");
    let err_path = dir.join("stderr.txt");
    let stdout = std::fs::File::create(&out_path).map_err(|e| IoError::new(&out_path, e))?;
    let stderr = std::fs::File::create(&err_path).map_err(|e| IoError::new(&err_path, e))?;
    let mut child = Command::new(&p.program)
        .args(&p.args)
        .arg(dir)
        .current_dir(dir)
        .stdin(Stdio::null())
        .stdout(stdout)
        .stderr(stderr)
        .spawn()
        .map_err(|source| GenerateError::Spawn {
            program: p.program.clone(),
            source,
        })?;
    let start = Instant::now();
    let limit = Duration::from_secs_f64(p.timeout_s);
    let status = loop {
        match child.try_wait() {
            Ok(Some(status)) => break status,
            Ok(None) => {}
            Err(source) => {
                return Err(GenerateError::Spawn {
                    program: p.program.clone(),
                    source,
                });
            }
        }
        let cancelled = check_cancel(cancel).is_err();
        if cancelled || start.elapsed() > limit {
            // Kill and reap; errors here mean it already exited.
            let _ = child.kill();
            let _ = child.wait();
            if cancelled {
                return Err(GenerateError::Cancelled);
            }
            return Err(GenerateError::Timeout {
                program: p.program.clone(),
                seconds: p.timeout_s,
                job_dir: dir.to_path_buf(),
            });
        }
        std::thread::sleep(Duration::from_millis(10));
    };
    if !status.success() {
        let text = std::fs::read_to_string(&err_path).unwrap_or_default();
        let tail: Vec<&str> = text.lines().rev().take(5).collect();
        let tail: Vec<&str> = tail.into_iter().rev().collect();
        return Err(GenerateError::Failed {
            program: p.program.clone(),
            status: status.to_string(),
            stderr: if tail.is_empty() {
                "(empty)".into()
            } else {
                tail.join(" | ")
            },
        });
    }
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
