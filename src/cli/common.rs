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
    let file = Path::new(spec);
    let ext = file
        .extension()
        .and_then(|e| e.to_str())
        .unwrap_or_default()
        .to_ascii_lowercase();
    let mask = match ext.as_str() {
        "npy" => read_npy_flags(file)?,
        "json" => {
            let text = std::fs::read_to_string(file)
                .with_context(|| format!("cannot read the mask {}", file.display()))?;
            let indices: Vec<usize> = serde_json::from_str(&text).with_context(|| {
                format!("expected a JSON list of point indices: {}", file.display())
            })?;
            let mut m = vec![false; n];
            for i in indices {
                *m.get_mut(i).ok_or_else(|| {
                    anyhow::anyhow!("index {i} is past the {n} points: {}", file.display())
                })? = true;
            }
            m
        }
        _ => {
            let text = std::fs::read_to_string(file)
                .with_context(|| format!("cannot read the mask {}", file.display()))?;
            text.lines()
                .map(str::trim)
                .filter(|l| !l.is_empty() && !l.starts_with('#'))
                .enumerate()
                .map(|(i, l)| match l {
                    "0" | "false" => Ok(false),
                    "1" | "true" => Ok(true),
                    _ => anyhow::bail!(
                        "line {}: expected 0 or 1, got {l:?}: {}",
                        i + 1,
                        file.display()
                    ),
                })
                .collect::<anyhow::Result<Vec<bool>>>()?
        }
    };
    anyhow::ensure!(
        mask.len() == n,
        "the mask has {} entries but the cloud has {n} points: {}",
        mask.len(),
        file.display()
    );
    Ok(mask)
}

/// The values of a 1-D NPY array (bool, integer or float) as flags (non-zero = set).
fn read_npy_flags(file: &Path) -> anyhow::Result<Vec<bool>> {
    use npyz::TypeChar::{Bool, Float, Int, Uint};
    let bytes =
        std::fs::read(file).with_context(|| format!("cannot read the mask {}", file.display()))?;
    let bad =
        |e: &dyn std::fmt::Display| anyhow::anyhow!("malformed NPY mask ({e}): {}", file.display());
    let npy = npyz::NpyFile::new(&bytes[..]).map_err(|e| bad(&e))?;
    let shape = npy.shape().to_vec();
    anyhow::ensure!(
        shape.len() == 1,
        "the mask must be a 1-D array, got shape {shape:?}: {}",
        file.display()
    );
    let npyz::DType::Plain(ty) = npy.dtype() else {
        anyhow::bail!("the mask must be a plain numeric array: {}", file.display());
    };
    // npyz reads only the exact stored element type, so dispatch on kind and size.
    macro_rules! flags {
        ($t:ty) => {
            npy.into_vec::<$t>()
                .map_err(|e| bad(&e))?
                .into_iter()
                .map(|v| v != <$t>::default())
                .collect()
        };
    }
    Ok(match (ty.type_char(), ty.size_field()) {
        (Bool, _) => npy.into_vec::<bool>().map_err(|e| bad(&e))?,
        (Float, 4) => flags!(f32),
        (Float, 8) => flags!(f64),
        (Int, 1) => flags!(i8),
        (Int, 2) => flags!(i16),
        (Int, 4) => flags!(i32),
        (Int, 8) => flags!(i64),
        (Uint, 1) => flags!(u8),
        (Uint, 2) => flags!(u16),
        (Uint, 4) => flags!(u32),
        (Uint, 8) => flags!(u64),
        (kind, size) => anyhow::bail!(
            "the mask has an unsupported element type {kind:?}{size}: {}",
            file.display()
        ),
    })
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

/// Finishes a recording: writes the file's footer and warns when the viewer never got the
/// data.
pub fn finish_recording(rec: crate::record::Recorder) {
    if !rec.is_enabled() {
        return;
    }
    let status = rec.finish();
    if let Some(problem) = status.problem() {
        tracing::warn!("{problem}");
    }
    if let Some(file) = &status.file {
        tracing::info!("recording written to {}", file.display());
    }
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
