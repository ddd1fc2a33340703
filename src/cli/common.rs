//! Helpers shared by the commands: logging, loading with `--scale`, output, progress.

use std::io::IsTerminal;
use std::path::Path;

use anyhow::Context;
use indicatif::{ProgressBar, ProgressStyle};
use serde::Serialize;

use super::GlobalArgs;
use crate::cloud::io::{self, Geometry};
use crate::cloud::{PointCloud, TriMesh};
use crate::geom::sampling::sample_mesh;
use crate::pipeline::grasp::GraspObject;

/// Sets up `tracing` on stderr from `-v`/`-q` (or `RUST_LOG`).
pub fn init_logging(g: &GlobalArgs) {
    let level = match (g.quiet, g.verbose) {
        (true, _) => "error",
        (false, 0) => "warn",
        (false, 1) => "info",
        (false, _) => "debug",
    };
    let filter = tracing_subscriber::EnvFilter::try_from_default_env()
        // The Rerun SDK's gRPC client reports a missing viewer again at shutdown, as an
        // error; `record` already says so as a warning (and `RUST_LOG` can bring it back).
        .unwrap_or_else(|_| {
            tracing_subscriber::EnvFilter::new(format!("{level},re_grpc_client=off"))
        });
    // A second init (tests calling run() twice) is harmless: keep the first subscriber.
    let _ = tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(std::io::stderr)
        .with_ansi(std::io::stderr().is_terminal())
        .with_target(false)
        .try_init();
}

/// Reads any supported file and applies `--scale`.
pub fn load(g: &GlobalArgs, path: &Path) -> anyhow::Result<Geometry> {
    let mut geometry = io::read_geometry(path)?;
    if (g.scale - 1.0).abs() > f32::EPSILON {
        anyhow::ensure!(
            g.scale.is_finite() && g.scale > 0.0,
            "--scale must be a positive number, got {}",
            g.scale
        );
        geometry.scale(g.scale);
    }
    if let Some(b) = geometry.bounds() {
        let e = b.extent();
        tracing::info!(
            "{}: extent {:.4} x {:.4} x {:.4} m",
            path.display(),
            e[0],
            e[1],
            e[2]
        );
    }
    Ok(geometry)
}

/// Reads a mesh file (error for point-only files).
pub fn load_mesh(g: &GlobalArgs, path: &Path) -> anyhow::Result<TriMesh> {
    match load(g, path)? {
        Geometry::Mesh(m) => Ok(m),
        Geometry::Cloud(_) => {
            anyhow::bail!(
                "expected a mesh, but the file holds only points: {}",
                path.display()
            )
        }
    }
}

/// `mesh` (read from `path`) prepared as the grasp metrics' ground-truth object.
pub fn grasp_object(mesh: TriMesh, path: &Path) -> anyhow::Result<GraspObject> {
    GraspObject::new(mesh, path.display().to_string())
        .with_context(|| format!("object {}", path.display()))
}

/// Points of a file for the point kernels: a cloud as it is; a mesh's surface sampled
/// uniformly (`samples` points, seed 0), since mesh vertices are spread by tessellation,
/// not by area.
pub fn load_points(g: &GlobalArgs, path: &Path, samples: usize) -> anyhow::Result<PointCloud> {
    match load(g, path)? {
        Geometry::Cloud(c) => Ok(c),
        Geometry::Mesh(m) => {
            tracing::info!(
                "{}: mesh, sampling {samples} surface points",
                path.display()
            );
            sample_mesh(&m, samples, 0)
                .with_context(|| format!("cannot sample the mesh {}", path.display()))
        }
    }
}

/// Refuses a cloud that is no shape for `what` (a command's step, e.g. "scoring"): fewer
/// than 16 points, or points that coincide or lie on one line. A plane is let through: a
/// thin plate scored or grasped is a shape, if a flat one.
///
/// # Errors
/// Naming `path` and what is wrong.
pub fn check_shape(path: &Path, cloud: &PointCloud, what: &str) -> anyhow::Result<()> {
    use crate::geom::pca::{Degeneracy, PrincipalFrame};
    anyhow::ensure!(
        cloud.len() >= 16,
        "{}: {what} needs at least 16 points, the cloud has {}",
        path.display(),
        cloud.len()
    );
    let frame = PrincipalFrame::of(&cloud.positions)?;
    if let Some(d @ (Degeneracy::Coincident | Degeneracy::Collinear)) = frame.degeneracy() {
        anyhow::bail!(
            "{}: {what} needs a surface, but {d} ({} points)",
            path.display(),
            cloud.len()
        );
    }
    Ok(())
}

/// Prints `value` as one JSON object with `--json`, else the human text.
pub fn emit<T: Serialize>(
    g: &GlobalArgs,
    value: &T,
    text: impl FnOnce() -> String,
) -> anyhow::Result<()> {
    if g.json {
        println!("{}", serde_json::to_string(value)?);
    } else {
        println!("{}", text());
    }
    Ok(())
}

/// A progress bar on stderr, hidden with `--json`, `--quiet` or without a terminal.
pub fn progress(g: &GlobalArgs, len: u64, message: &'static str) -> ProgressBar {
    if g.json || g.quiet || !std::io::stderr().is_terminal() {
        return ProgressBar::hidden();
    }
    let bar = ProgressBar::new(len).with_message(message);
    if let Ok(style) = ProgressStyle::with_template("{msg} {bar:30} {pos}/{len} {elapsed}") {
        bar.set_style(style);
    }
    bar
}

/// Parses "X,Y,Z".
pub fn parse_vec3(s: &str) -> Result<[f32; 3], String> {
    let parts: Vec<&str> = s.split(',').map(str::trim).collect();
    let [x, y, z] = parts.as_slice() else {
        return Err(format!(
            "expected X,Y,Z (three comma-separated numbers), got {s:?}"
        ));
    };
    let num = |t: &str| {
        t.parse::<f32>()
            .map_err(|e| format!("{t:?} is not a number: {e}"))
    };
    let v = [num(x)?, num(y)?, num(z)?];
    if v.iter().all(|c| c.is_finite()) {
        Ok(v)
    } else {
        Err(format!("coordinates must be finite, got {s:?}"))
    }
}

/// A per-point mask for `cloud` (read from `path`) from a command-line spec:
/// `@NAME` (a mask attribute), `@NAME=CLASS` (a label attribute's class, by name or
/// number), or a file: NPY (N bools or 0/1 numbers), JSON (a list of point indices) or text
/// (N lines of 0/1).
pub fn load_mask(spec: &str, cloud: &PointCloud, path: &Path) -> anyhow::Result<Vec<bool>> {
    use crate::cloud::Attribute;
    let n = cloud.len();
    if let Some(attr) = spec.strip_prefix('@') {
        let (name, class) = match attr.split_once('=') {
            Some((n, c)) => (n, Some(c)),
            None => (attr, None),
        };
        return match (cloud.attributes.get(name), class) {
            (Some(Attribute::Mask(m)), None) => Ok(m.clone()),
            (Some(Attribute::Label { values, names }), Some(class)) => {
                let id = match names.iter().position(|n| n == class) {
                    Some(i) => i as u32,
                    None => class.parse::<u32>().map_err(|_| {
                        anyhow::anyhow!(
                            "label attribute {name:?} has no class {class:?} (classes: {}): {}",
                            names.join(", "),
                            path.display()
                        )
                    })?,
                };
                Ok(values.iter().map(|&v| v == id).collect())
            }
            (Some(_), _) => anyhow::bail!(
                "attribute {name:?} is not a mask (or, with =CLASS, not a label): {}",
                path.display()
            ),
            (None, _) => anyhow::bail!(
                "no attribute {name:?} (attributes: {}): {}",
                cloud
                    .attributes
                    .keys()
                    .cloned()
                    .collect::<Vec<_>>()
                    .join(", "),
                path.display()
            ),
        };
    }
    Ok(crate::cloud::io::mask::read_mask(Path::new(spec), n)?)
}

/// `--connect [URL]`, `--spawn`, `--rrd FILE`: where the commands that produce data record
/// to Rerun (see `docs/recording.md`).
#[derive(Debug, Clone, Default, clap::Args)]
pub struct RecordArgs {
    /// Stream to a running Rerun viewer (default address `rerun+http://127.0.0.1:9876/proxy`).
    /// A missing viewer is a warning, not an error.
    #[arg(long, value_name = "URL", num_args = 0..=1,
          default_missing_value = crate::record::DEFAULT_URL)]
    pub connect: Option<String>,
    /// Start a Rerun viewer (`rerun` on PATH: `pip install rerun-sdk==0.36.3`) and stream
    /// to it.
    #[arg(long, conflicts_with = "connect")]
    pub spawn: bool,
    /// Record to an .rrd file (open it with `rerun FILE`).
    #[arg(long, value_name = "FILE")]
    pub rrd: Option<std::path::PathBuf>,
}

impl RecordArgs {
    /// The recorder these flags ask for (disabled without any). A viewer that cannot be
    /// spawned is a warning (the file, if any, is still written); a file that cannot be
    /// created is an error.
    ///
    /// # Errors
    /// The `--rrd` file, for [`prepare_outputs`].
    #[must_use]
    pub fn file(&self) -> Option<&Path> {
        self.rrd.as_deref()
    }

    /// An invalid `--connect` address or an `--rrd` file that cannot be created.
    pub fn recorder(&self) -> anyhow::Result<crate::record::Recorder> {
        use crate::record::{APP_ID, RecordError, Recorder, Sink};
        let sink = Sink {
            connect: self.connect.clone(),
            spawn: self.spawn,
            rrd: self.rrd.clone(),
        };
        match Recorder::new(APP_ID, &sink) {
            Err(err @ RecordError::Spawn(_)) => {
                tracing::warn!("{err}; not streaming");
                let file_only = Sink {
                    spawn: false,
                    ..sink
                };
                Ok(Recorder::new(APP_ID, &file_only)?)
            }
            other => Ok(other?),
        }
    }
}

/// Finishes a recording: writes the file's footer (the file appears under its name only
/// now, complete) and warns when the viewer never got the data.
///
/// # Errors
/// The `.rrd` file could not be written whole (a full disk): nothing is left under its
/// name, and an earlier file there is kept.
pub fn finish_recording(rec: crate::record::Recorder) -> anyhow::Result<()> {
    if !rec.is_enabled() {
        return Ok(());
    }
    let status = rec.finish();
    if let Some(problem) = status.problem() {
        tracing::warn!("{problem}");
    }
    if let Some(err) = status.file_error {
        anyhow::bail!(err);
    }
    if let Some(file) = &status.file {
        tracing::info!("recording written to {}", file.display());
    }
    Ok(())
}

/// Checks every output folder in `dirs` and every output file's folder in `files`, then
/// makes the missing ones: all before any work, so that a path under a regular file (or a
/// file that is a folder) fails at once and makes nothing. A missing folder is made, as
/// `-o DIR` always has.
///
/// # Errors
/// Naming the path and why.
pub fn prepare_outputs(dirs: &[&Path], files: &[&Path]) -> anyhow::Result<()> {
    let parent = |f: &Path| -> Option<std::path::PathBuf> {
        f.parent()
            .filter(|d| !d.as_os_str().is_empty())
            .map(Path::to_path_buf)
    };
    let mut folders: Vec<(std::path::PathBuf, &Path)> =
        dirs.iter().map(|d| (d.to_path_buf(), *d)).collect();
    for f in files {
        if f.is_dir() {
            anyhow::bail!("cannot write {}: it is a folder", f.display());
        }
        folders.extend(parent(f).map(|d| (d, *f)));
    }
    for (dir, output) in &folders {
        // The nearest existing ancestor must be a folder.
        if let Some(blocker) = dir.ancestors().find(|a| a.exists())
            && !blocker.is_dir()
        {
            anyhow::bail!(
                "cannot write {}: {} is a file, not a folder",
                output.display(),
                blocker.display()
            );
        }
    }
    for (dir, output) in &folders {
        std::fs::create_dir_all(dir).with_context(|| {
            format!(
                "cannot write {}: cannot make the folder {}",
                output.display(),
                dir.display()
            )
        })?;
    }
    Ok(())
}

/// [`prepare_outputs`] for one output folder.
///
/// # Errors
/// Naming `dir` and why.
pub fn prepare_dir(dir: &Path) -> anyhow::Result<()> {
    prepare_outputs(&[dir], &[])
}

/// [`prepare_outputs`] for one output file.
///
/// # Errors
/// Naming `path` and why.
pub fn prepare_parent(path: &Path) -> anyhow::Result<()> {
    prepare_outputs(&[], &[path])
}

/// The DAE of `--model` (default: the shipped `assets/models/dae.onnx`) on `--backend`
/// (`tract` or `ort:LIB`), for `score` and `eval`.
///
/// # Errors
/// A bad backend spec, or a model that does not load or breaks the contract.
pub fn load_dae(
    model: Option<&std::path::Path>,
    backend: &str,
) -> anyhow::Result<crate::models::Dae> {
    use crate::models::{Backend, Dae};
    let backend: Backend = backend.parse()?;
    Ok(match model {
        Some(m) => Dae::load(m, &backend)?,
        None if backend == Backend::Tract => Dae::load_default()?,
        None => Dae::load(
            &std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
                .join(crate::models::dae::DEFAULT_MODEL),
            &backend,
        )?,
    })
}
