//! Region masks from an external program (SAM + an LLM, say), through the same protocol
//! as the generators ([`crate::plugin`], `docs/plugins.md`): the inspector writes a job
//! directory, runs the program with the directory as its last argument (no shell, time
//! limit, output in `stdout.txt`/`stderr.txt`), and reads the masks the program wrote in the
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
use crate::cloud::io::write_cloud;
use crate::plugin::{
    CommandParams, JobDir, JobHeader, JobInputs, run_program, write_inputs, write_json,
};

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
    /// The depth view (an `input_mask.png` is drawn in its camera), the input cloud, C, G
    /// and the seed.
    #[serde(flatten)]
    pub header: JobHeader,
    /// The generated shapes, one per candidate, in their own frames (PLY).
    pub candidates: Vec<String>,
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
    let job = JobDir::new(params, "tosc-regions-")?;
    let dir = job.path();
    write_job(dir, req)?;
    run_program(params, dir, cancel)?;
    super::import::detect(dir, req)
}

fn write_job(dir: &Path, req: &RegionsRequest<'_>) -> Result<(), RegionsError> {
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
    let mut candidates = Vec::with_capacity(req.generated.candidates.len());
    for (i, c) in req.generated.candidates.iter().enumerate() {
        let name = format!("candidate_{i}.ply");
        write_cloud(&dir.join(&name), &c.cloud)?;
        candidates.push(name);
    }
    let job = RegionsJob {
        format: JOB_FORMAT.into(),
        version: JOB_VERSION,
        header,
        candidates,
    };
    write_json(&dir.join("job.json"), &job)?;
    Ok(())
}
