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
        .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new(level));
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
            anyhow::bail!("expected a mesh, but the file holds only points: {}", path.display())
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
            tracing::info!("{}: mesh, sampling {samples} surface points", path.display());
            sample_mesh(&m, samples, 0)
                .with_context(|| format!("cannot sample the mesh {}", path.display()))
        }
    }
}

/// Prints `value` as one JSON object with `--json`, else the human text.
pub fn emit<T: Serialize>(g: &GlobalArgs, value: &T, text: impl FnOnce() -> String) -> anyhow::Result<()> {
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
        return Err(format!("expected X,Y,Z (three comma-separated numbers), got {s:?}"));
    };
    let num = |t: &str| t.parse::<f32>().map_err(|e| format!("{t:?} is not a number: {e}"));
    let v = [num(x)?, num(y)?, num(z)?];
    if v.iter().all(|c| c.is_finite()) {
        Ok(v)
    } else {
        Err(format!("coordinates must be finite, got {s:?}"))
    }
}
