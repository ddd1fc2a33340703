//! Region masks from an external program (SAM + an LLM, say), through the same command
//! protocol as the generators (`docs/plugins.md`): the inspector writes a job directory,
//! runs the program with the directory as its last argument (no shell, time limit, output
//! in `stdout.txt`/`stderr.txt`), and reads the masks the program wrote there in the
//! layout of [`super::import`] — `input_mask.{png,txt,json,npy}` (required) and
//! `candidate_<i>_mask.*` (optional) — image-space PNG masks projected through the camera
//! as the paper does.
//!
//! The job directory holds `job.json` ([`RegionsJob`], schema [`JOB_FORMAT`] version
//! [`JOB_VERSION`]), `depth.png` with its camera sidecar `depth.json`, `partial.ply` (the
//! input cloud) and `candidate_<i>.ply` (each generated shape, in its own frame).

use std::path::Path;
use std::sync::atomic::AtomicBool;

use serde::{Deserialize, Serialize};

use super::{Regions, RegionsError, RegionsRequest};
use crate::cloud::io::{IoError, atomic_write, write_cloud};
use crate::generate::command::{CommandParams, run_program};
use crate::geom::camera::{Intrinsics, Pose};
use crate::geom::depth::io::DEPTH_UNIT_M;
use crate::geom::depth::write_depth;

/// `format` of the regions `job.json`.
pub const JOB_FORMAT: &str = "tosc-regions-job";
/// Its schema version.
pub const JOB_VERSION: u32 = 1;

/// `job.json` of a regions program. Paths are relative to the job directory.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RegionsJob {
    /// Always [`JOB_FORMAT`].
    pub format: String,
    /// [`JOB_VERSION`].
    pub version: u32,
    /// The depth image of the viewpoint (16-bit PNG; value × `depth_unit_m` = metres).
    pub depth_png: String,
    /// Metres per PNG unit.
    pub depth_unit_m: f32,
    /// Camera intrinsics (pixels; `OpenCV` convention); an `input_mask.png` is drawn in
    /// this camera.
    pub intrinsics: Intrinsics,
    /// Camera pose in the object frame.
    pub pose: Pose,
    /// The partial input cloud (PLY).
    pub partial_ply: String,
    /// The generated shapes, one per candidate, in their own frames (PLY).
    pub candidates: Vec<String>,
    /// Category prompt C.
    pub category: String,
    /// Task text G.
    pub task: String,
    /// Seed for every random choice of the program.
    pub seed: u64,
}

/// Runs the program of `params` on a job made from `req` and reads its masks.
///
/// # Errors
/// The program's failures ([`RegionsError::Command`]: it could not start, timed out,
/// exited non-zero), and the import's errors on what it wrote.
pub fn detect(
    params: &CommandParams,
    req: &RegionsRequest<'_>,
    cancel: &AtomicBool,
) -> Result<Regions, RegionsError> {
    if !(params.timeout_s.is_finite() && params.timeout_s > 0.0) {
        return Err(RegionsError::BadMask {
            path: params.program.clone(),
            detail: format!("the time limit must be positive, got {}", params.timeout_s),
        });
    }
    let temp;
    let dir: &Path = if let Some(d) = &params.job_dir {
        std::fs::create_dir_all(d).map_err(|e| IoError::new(d, e))?;
        d
    } else {
        temp = tempfile::Builder::new()
            .prefix("tosc-regions-")
            .tempdir()
            .map_err(|e| IoError::new(&std::env::temp_dir(), e))?;
        temp.path()
    };
    write_job(dir, req)?;
    run_program(params, dir, cancel).map_err(RegionsError::Command)?;
    super::import::detect(dir, req)
}

fn write_job(dir: &Path, req: &RegionsRequest<'_>) -> Result<(), RegionsError> {
    write_depth(&dir.join("depth.png"), req.depth, req.camera)?;
    write_cloud(&dir.join("partial.ply"), req.input)?;
    let mut candidates = Vec::with_capacity(req.generated.candidates.len());
    for (i, c) in req.generated.candidates.iter().enumerate() {
        let name = format!("candidate_{i}.ply");
        write_cloud(&dir.join(&name), &c.cloud)?;
        candidates.push(name);
    }
    let job = RegionsJob {
        format: JOB_FORMAT.into(),
        version: JOB_VERSION,
        depth_png: "depth.png".into(),
        depth_unit_m: DEPTH_UNIT_M,
        intrinsics: req.camera.intrinsics,
        pose: req.camera.pose,
        partial_ply: "partial.ply".into(),
        candidates,
        category: req.category.name().into(),
        task: req.task.into(),
        seed: req.seed,
    };
    let path = dir.join("job.json");
    atomic_write(&path, |w| {
        serde_json::to_writer_pretty(&mut *w, &job).map_err(std::io::Error::other)?;
        w.write_all(b"\n")
    })?;
    Ok(())
}
