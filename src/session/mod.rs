//! Session files (DESIGN §3): one versioned JSON file with the input by path and SHA-256,
//! every parameter and seed of the pipeline, the user's choices (painted masks and the
//! chosen candidate live in the parameters: `regions.painted_*`, `restore.choose`), and a
//! fingerprint (SHA-256 of the JSON) of every stage result the run produced. Loading a
//! session and running it again reproduces those results bit for bit; [`Session::replay`]
//! checks it stage by stage.
//!
//! The input path is stored twice: relative to the session file's directory (so a session
//! travels with its data, as the examples in `sessions/` do) and absolute; replay tries them
//! in that order and refuses a file whose hash differs.

use std::path::{Component, Path, PathBuf};
use std::sync::Arc;

use serde::{Deserialize, Serialize};
use sha2::{Digest, Sha256};

use crate::cloud::io::{IoError, atomic_write, read_cloud};
use crate::pipeline::grasp::{GraspModel, load_object};
use crate::pipeline::{
    Pipeline, PipelineError, PipelineInput, PipelineParams, ShapeModel, Stage, StageError,
};
use crate::shapes::CategoryPrompt;

/// `format` of a session file.
pub const SESSION_FORMAT: &str = "tosc-session";
/// Schema version.
pub const SESSION_VERSION: u32 = 1;

/// Why a session could not be saved, loaded or replayed.
#[derive(Debug, thiserror::Error)]
pub enum SessionError {
    /// A file error.
    #[error(transparent)]
    Io(#[from] IoError),
    /// Not a session file, or another version.
    #[error("{path}: {detail}")]
    Format {
        /// The session file.
        path: PathBuf,
        /// What is wrong.
        detail: String,
    },
    /// The input file changed since the session was saved.
    #[error(
        "{}: its input {} changed since it was recorded (SHA-256 {found}, recorded \
         {expected})",
        session.display(),
        path.display()
    )]
    InputChanged {
        /// The session file.
        session: PathBuf,
        /// The input.
        path: PathBuf,
        /// Recorded hash.
        expected: String,
        /// Hash now.
        found: String,
    },
    /// The input file is not where the session says.
    #[error(
        "{}: its input is missing (tried {})",
        session.display(),
        tried.iter().map(|p| p.display().to_string()).collect::<Vec<_>>().join(", ")
    )]
    InputMissing {
        /// The session file.
        session: PathBuf,
        /// Where the input was looked for.
        tried: Vec<PathBuf>,
    },
    /// The recorded object mesh cannot be prepared for the grasp metrics.
    #[error("the session's object: {0}")]
    Object(#[source] StageError),
}

/// The input file of a session.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct InputRef {
    /// Relative to the session file's directory.
    pub path: PathBuf,
    /// Absolute, as it was when saved; empty in a session meant to travel (the examples in
    /// `sessions/`), where only the relative path means anything.
    #[serde(default, skip_serializing_if = "path_is_empty")]
    pub absolute: PathBuf,
    /// SHA-256 of the file's bytes, hex.
    pub sha256: String,
    /// The `--scale` applied on loading (1 = none).
    pub scale: f32,
}

/// A stage result's fingerprint.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct Fingerprint {
    /// The stage.
    pub stage: Stage,
    /// SHA-256 of its result's JSON, hex.
    pub sha256: String,
}

/// A session file.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Session {
    /// Always [`SESSION_FORMAT`].
    pub format: String,
    /// [`SESSION_VERSION`].
    pub version: u32,
    /// The `tosc` version that wrote it.
    pub tosc_version: String,
    /// The CPU class it was recorded on ([`machine_class`]): tract picks its matrix kernels
    /// by the CPU's vector extensions, so the model stages' results (score, restore) are bit
    /// for bit only on the same class. `None` in sessions written before it was recorded.
    #[serde(default)]
    pub machine: Option<String>,
    /// The input cloud.
    pub input: InputRef,
    /// Category C (the prompt as typed; a family's name in older sessions reads the same).
    pub category: CategoryPrompt,
    /// Task text G.
    pub task: String,
    /// Every parameter and seed, with the user's choices.
    pub params: PipelineParams,
    /// The plausibility model's name, when one was used.
    pub model: Option<String>,
    /// The grasp model's name, when stage 9 ran.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub grasp_model: Option<String>,
    /// The ground-truth object mesh stage 9 measured against, when one was given.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub object: Option<InputRef>,
    /// The last stage the run was asked to reach.
    pub until: Stage,
    /// The results it produced.
    pub results: Vec<Fingerprint>,
}

/// What a replay found.
#[derive(Debug)]
pub struct Replay {
    /// The pipeline after the replay (its results are inspectable).
    pub pipeline: Pipeline,
    /// The run's error, if a stage failed (as it may have when recorded, e.g. no model).
    pub error: Option<PipelineError>,
    /// Stages whose result equals the recorded one.
    pub matched: Vec<Stage>,
    /// Stages whose result differs, or that were recorded and not reproduced, or the
    /// reverse.
    pub mismatched: Vec<Stage>,
}

impl Replay {
    /// Whether every recorded result was reproduced bit for bit.
    #[must_use]
    pub fn identical(&self) -> bool {
        self.mismatched.is_empty()
    }
}

/// SHA-256 of a file, hex.
///
/// # Errors
/// The file's [`IoError`].
pub fn file_sha256(path: &Path) -> Result<String, IoError> {
    let bytes = std::fs::read(path).map_err(|e| IoError::new(path, e))?;
    Ok(crate::base::hex(&Sha256::digest(&bytes).into()))
}

/// The architecture and the widest vector extension tract's kernels use on this CPU
/// (`x86_64+avx512f`, `x86_64+avx2+fma`, `x86_64`, `aarch64`, …).
#[must_use]
pub fn machine_class() -> String {
    let arch = std::env::consts::ARCH;
    #[cfg(target_arch = "x86_64")]
    {
        if std::arch::is_x86_feature_detected!("avx512f") {
            return format!("{arch}+avx512f");
        }
        if std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("fma")
        {
            return format!("{arch}+avx2+fma");
        }
    }
    arch.to_owned()
}

impl Session {
    /// Records a session of `pipeline` (after its run up to `until`) for the input at
    /// `input_path` (and the grasp stage's object mesh at `object_path`, if any), to be saved
    /// at `session_path`.
    ///
    /// # Errors
    /// [`SessionError::Io`] when the input cannot be read or resolved; [`SessionError::Format`]
    /// when the pipeline has no input.
    pub fn record(
        pipeline: &Pipeline,
        input_path: &Path,
        object_path: Option<&Path>,
        scale: f32,
        until: Stage,
        session_path: &Path,
    ) -> Result<Self, SessionError> {
        let input = pipeline.input().ok_or_else(|| SessionError::Format {
            path: session_path.to_path_buf(),
            detail: "the pipeline has no input to record".into(),
        })?;
        let base = absolute_dir(session_path)?;
        let file_ref = |path: &Path| -> Result<InputRef, SessionError> {
            let absolute = std::fs::canonicalize(path).map_err(|e| IoError::new(path, e))?;
            Ok(InputRef {
                path: relative_to(&absolute, &base),
                sha256: file_sha256(&absolute)?,
                absolute,
                scale,
            })
        };
        Ok(Self {
            format: SESSION_FORMAT.into(),
            version: SESSION_VERSION,
            tosc_version: env!("CARGO_PKG_VERSION").into(),
            machine: Some(machine_class()),
            input: file_ref(input_path)?,
            category: input.category.clone(),
            task: input.task.clone(),
            params: pipeline.params.clone(),
            model: pipeline.model_name(),
            grasp_model: if until >= Stage::Grasp {
                pipeline.grasp_model_name()
            } else {
                None
            },
            object: object_path.map(file_ref).transpose()?,
            until,
            results: pipeline
                .fingerprints()
                .into_iter()
                .map(|(stage, sha256)| Fingerprint { stage, sha256 })
                .collect(),
        })
    }

    /// Writes the session (atomically, pretty JSON).
    ///
    /// # Errors
    /// The file's [`IoError`].
    pub fn save(&self, path: &Path) -> Result<(), SessionError> {
        atomic_write(path, |w| {
            serde_json::to_writer_pretty(&mut *w, self).map_err(std::io::Error::other)?;
            w.write_all(b"\n")
        })?;
        Ok(())
    }

    /// Reads a session file.
    ///
    /// # Errors
    /// [`SessionError::Io`]; [`SessionError::Format`] for malformed JSON, another format or
    /// version.
    pub fn load(path: &Path) -> Result<Self, SessionError> {
        let text = std::fs::read(path).map_err(|e| IoError::new(path, e))?;
        let value: serde_json::Value =
            serde_json::from_slice(&text).map_err(|e| IoError::malformed(path, "JSON", e))?;
        let format = value.get("format").and_then(serde_json::Value::as_str);
        let version = value.get("version").and_then(serde_json::Value::as_u64);
        let wrong = if format != Some(SESSION_FORMAT) {
            Some(format!(
                "not a TOSC session (its \"format\" is {}, expected \"{SESSION_FORMAT}\")",
                format.map_or_else(|| "missing".to_owned(), |f| format!("\"{f}\""))
            ))
        } else if version != Some(u64::from(SESSION_VERSION)) {
            Some(format!(
                "a session of version {}; this tosc reads version {SESSION_VERSION}",
                version.map_or_else(|| "(missing)".to_owned(), |v| v.to_string())
            ))
        } else {
            None
        };
        if let Some(detail) = wrong {
            return Err(SessionError::Format {
                path: path.to_path_buf(),
                detail,
            });
        }
        serde_json::from_value(value).map_err(|e| SessionError::Format {
            path: path.to_path_buf(),
            detail: format!("malformed session: {e}"),
        })
    }

    /// Loads the input the session names (relative path first, then absolute), checking
    /// its hash, with the recorded scale applied.
    ///
    /// # Errors
    /// [`SessionError::InputMissing`], [`SessionError::InputChanged`], the file's errors.
    pub fn load_input(
        &self,
        session_path: &Path,
    ) -> Result<(PathBuf, PipelineInput), SessionError> {
        let path = self.input.resolve(session_path)?;
        let mut cloud = read_cloud(&path)?;
        if self.input.scale != 1.0 {
            cloud.scale(self.input.scale);
        }
        Ok((
            path,
            PipelineInput {
                cloud,
                category: self.category.clone(),
                task: self.task.clone(),
            },
        ))
    }

    /// Runs the session again from scratch and compares every stage result with the
    /// recorded fingerprints.
    ///
    /// # Errors
    /// As [`Session::load_input`]. A failing stage is not an error here: it is reported in
    /// [`Replay::error`] (and as a mismatch when the recording had that stage's result).
    pub fn replay(
        &self,
        session_path: &Path,
        model: Option<Arc<dyn ShapeModel>>,
        grasp_model: Option<Arc<dyn GraspModel>>,
    ) -> Result<Replay, SessionError> {
        let (_, input) = self.load_input(session_path)?;
        let mut pipeline = Pipeline::new(self.params.clone(), model);
        pipeline.set_input(input);
        pipeline.set_grasp_model(grasp_model);
        if let Some(object) = &self.object {
            let path = object.resolve(session_path)?;
            let o = load_object(&path, object.scale).map_err(SessionError::Object)?;
            pipeline.set_object(Some(Arc::new(o)));
        }
        let error = pipeline.run_quiet(self.until).err();
        let now = pipeline.fingerprints();
        let (mut matched, mut mismatched) = (Vec::new(), Vec::new());
        for stage in Stage::ALL {
            let recorded = self.results.iter().find(|f| f.stage == stage);
            let found = now.iter().find(|(s, _)| *s == stage);
            match (recorded, found) {
                (Some(r), Some((_, h))) if &r.sha256 == h => matched.push(stage),
                (None, None) => {}
                _ => mismatched.push(stage),
            }
        }
        Ok(Replay {
            pipeline,
            error,
            matched,
            mismatched,
        })
    }
}

impl InputRef {
    /// The file (relative to the session's directory first, then absolute), checked against
    /// its recorded hash.
    ///
    /// # Errors
    /// [`SessionError::InputMissing`], [`SessionError::InputChanged`], the file's errors.
    pub fn resolve(&self, session_path: &Path) -> Result<PathBuf, SessionError> {
        let base = absolute_dir(session_path)?;
        let mut tried = vec![base.join(&self.path)];
        if !path_is_empty(&self.absolute) {
            tried.push(self.absolute.clone());
        }
        let path = tried.iter().find(|p| p.is_file()).cloned().ok_or_else(|| {
            SessionError::InputMissing {
                session: session_path.to_path_buf(),
                tried: tried.clone(),
            }
        })?;
        let found = file_sha256(&path)?;
        if found != self.sha256 {
            return Err(SessionError::InputChanged {
                session: session_path.to_path_buf(),
                path,
                expected: self.sha256.clone(),
                found,
            });
        }
        Ok(path)
    }
}

fn path_is_empty(p: &Path) -> bool {
    p.as_os_str().is_empty()
}

/// The absolute directory holding `file` (which may not exist yet).
fn absolute_dir(file: &Path) -> Result<PathBuf, IoError> {
    let dir = file
        .parent()
        .filter(|d| !d.as_os_str().is_empty())
        .unwrap_or(Path::new("."));
    std::fs::canonicalize(dir).map_err(|e| IoError::new(dir, e))
}

/// `path` relative to `base` (both absolute): shared prefix dropped, `..` for the rest of
/// `base`. Hand-written: seven lines do not justify a dependency.
fn relative_to(path: &Path, base: &Path) -> PathBuf {
    let p: Vec<Component<'_>> = path.components().collect();
    let b: Vec<Component<'_>> = base.components().collect();
    let common = p.iter().zip(&b).take_while(|(x, y)| x == y).count();
    let mut out = PathBuf::new();
    for _ in common..b.len() {
        out.push("..");
    }
    for c in &p[common..] {
        out.push(c.as_os_str());
    }
    out
}
