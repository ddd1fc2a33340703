//! The external-program protocol (DESIGN §1; `docs/plugins.md`), shared by the candidate
//! generator (`generate::command`) and the region detector (`regions::command`): the
//! inspector writes a job directory, runs the user's program with the directory as its last
//! argument — directly, never through a shell — under a time limit, and reads back what the
//! program wrote there. Each stage adds its own fields to `job.json` beside the shared
//! [`JobHeader`] and reads its own answer.
//!
//! Failures are [`ProgramError`]s that name the program: one that cannot start, a timeout
//! (the process is killed), a non-zero exit (with the tail of its stderr).

use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use serde::{Deserialize, Serialize};

use crate::cloud::PointCloud;
use crate::cloud::io::{IoError, atomic_write, write_cloud};
use crate::geom::camera::{Camera, Intrinsics, Pose};
use crate::geom::depth::io::DEPTH_UNIT_M;
use crate::geom::depth::{DepthImage, write_depth};

/// How to run an external program.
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
    /// Ask for RGB images as well as shapes (default true; the generator's only).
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

/// Why a program did not run to a successful exit.
#[derive(Debug, thiserror::Error)]
pub enum ProgramError {
    /// The time limit is not a positive number of seconds.
    #[error("the time limit of {program} must be positive, got {seconds} s")]
    BadTimeout {
        /// The program.
        program: PathBuf,
        /// The limit given.
        seconds: f64,
    },
    /// The job directory or the output files could not be made.
    #[error(transparent)]
    Io(#[from] IoError),
    /// The program could not be started.
    #[error("cannot start the program {program}: {source}")]
    Spawn {
        /// The program.
        program: PathBuf,
        /// The OS error.
        source: std::io::Error,
    },
    /// The program ran past its time limit (it was killed).
    #[error("the program {program} did not finish within {seconds} s (killed); job dir {job_dir}")]
    Timeout {
        /// The program.
        program: PathBuf,
        /// The limit.
        seconds: f64,
        /// The job directory.
        job_dir: PathBuf,
    },
    /// The program exited with a failure status.
    #[error("the program {program} failed ({status}); last stderr: {stderr}")]
    Failed {
        /// The program.
        program: PathBuf,
        /// Exit status as text.
        status: String,
        /// The tail of its standard error.
        stderr: String,
    },
    /// The run was cancelled (the program was killed).
    #[error("cancelled")]
    Cancelled,
}

/// A job directory: the user's (kept) or a temporary one (removed when this is dropped).
#[derive(Debug)]
pub struct JobDir {
    path: PathBuf,
    _temp: Option<tempfile::TempDir>,
}

impl JobDir {
    /// The directory of `params` (made if missing), else a new temporary one named
    /// `prefix…`.
    ///
    /// # Errors
    /// [`ProgramError::BadTimeout`] for a time limit that is not positive (checked before
    /// anything is written); the directory's [`IoError`].
    pub fn new(params: &CommandParams, prefix: &str) -> Result<Self, ProgramError> {
        if !(params.timeout_s.is_finite() && params.timeout_s > 0.0) {
            return Err(ProgramError::BadTimeout {
                program: params.program.clone(),
                seconds: params.timeout_s,
            });
        }
        if let Some(d) = &params.job_dir {
            std::fs::create_dir_all(d).map_err(|e| IoError::new(d, e))?;
            return Ok(Self {
                path: d.clone(),
                _temp: None,
            });
        }
        let temp = tempfile::Builder::new()
            .prefix(prefix)
            .tempdir()
            .map_err(|e| IoError::new(&std::env::temp_dir(), e))?;
        Ok(Self {
            path: temp.path().to_path_buf(),
            _temp: Some(temp),
        })
    }

    /// Its path.
    #[must_use]
    pub fn path(&self) -> &Path {
        &self.path
    }
}

/// The part of `job.json` every stage's job shares. Paths are relative to the job
/// directory.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct JobHeader {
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
    /// Seed for every random choice of the program.
    pub seed: u64,
}

/// What every job is made from.
#[derive(Debug, Clone, Copy)]
pub struct JobInputs<'a> {
    /// The depth view.
    pub depth: &'a DepthImage,
    /// Its camera.
    pub camera: &'a Camera,
    /// The partial input cloud.
    pub input: &'a PointCloud,
    /// Category prompt C.
    pub category: &'a str,
    /// Task text G.
    pub task: &'a str,
    /// Seed.
    pub seed: u64,
}

/// Writes `depth.png` (+ its camera sidecar `depth.json`) and `partial.ply` into `dir`
/// and returns the header that names them.
///
/// # Errors
/// The files' [`IoError`].
pub fn write_inputs(dir: &Path, inputs: &JobInputs<'_>) -> Result<JobHeader, IoError> {
    write_depth(&dir.join("depth.png"), inputs.depth, inputs.camera)?;
    write_cloud(&dir.join("partial.ply"), inputs.input)?;
    Ok(JobHeader {
        depth_png: "depth.png".into(),
        depth_unit_m: DEPTH_UNIT_M,
        intrinsics: inputs.camera.intrinsics,
        pose: inputs.camera.pose,
        partial_ply: "partial.ply".into(),
        category: inputs.category.into(),
        task: inputs.task.into(),
        seed: inputs.seed,
    })
}

/// Writes `value` as pretty JSON to `path`, atomically.
///
/// # Errors
/// The file's [`IoError`].
pub fn write_json<T: Serialize>(path: &Path, value: &T) -> Result<(), IoError> {
    atomic_write(path, |w| {
        serde_json::to_writer_pretty(&mut *w, value).map_err(std::io::Error::other)?;
        w.write_all(b"\n")
    })
}

/// Runs the program on `dir` (no shell), polling for exit, cancellation and the time limit;
/// its output goes to `stdout.txt` and `stderr.txt` there.
///
/// # Errors
/// [`ProgramError::Spawn`], [`ProgramError::Timeout`], [`ProgramError::Failed`] (with the
/// tail of its stderr), [`ProgramError::Cancelled`].
pub fn run_program(p: &CommandParams, dir: &Path, cancel: &AtomicBool) -> Result<(), ProgramError> {
    let out_path = dir.join("stdout.txt");
    let err_path = dir.join("stderr.txt");
    let stdout = std::fs::File::create(&out_path).map_err(|e| IoError::new(&out_path, e))?;
    let stderr = std::fs::File::create(&err_path).map_err(|e| IoError::new(&err_path, e))?;
    let spawn_err = |source| ProgramError::Spawn {
        program: p.program.clone(),
        source,
    };
    let mut child = Command::new(&p.program)
        .args(&p.args)
        .arg(dir)
        .current_dir(dir)
        .stdin(Stdio::null())
        .stdout(stdout)
        .stderr(stderr)
        .spawn()
        .map_err(spawn_err)?;
    let start = Instant::now();
    let limit = Duration::from_secs_f64(p.timeout_s);
    let status = loop {
        if let Some(status) = child.try_wait().map_err(spawn_err)? {
            break status;
        }
        let cancelled = cancel.load(Ordering::Relaxed);
        if cancelled || start.elapsed() > limit {
            // Kill and reap; errors here mean it already exited.
            let _ = child.kill();
            let _ = child.wait();
            if cancelled {
                return Err(ProgramError::Cancelled);
            }
            return Err(ProgramError::Timeout {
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
        return Err(ProgramError::Failed {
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
