//! Precomputed candidates from a directory (`docs/plugins.md` documents the layout).
//!
//! A directory is read in the first of these layouts that fits:
//! 1. `candidates.json`: the command protocol's `result.json` schema
//!    ([`super::command::JobResult`]), paths relative to the directory;
//! 2. files named by their control scale: `lambda_<λ>.<ext>` for shapes (any cloud or mesh
//!    format `tosc` reads: PLY, PCD, XYZ, NPY, NPZ, OBJ, STL, glTF/GLB) and
//!    `lambda_<λ>.png` for images (e.g. `lambda_0.3.ply`, `lambda_0.3.png`);
//! 3. the reference implementation's per-sample layout (OakInk-PartialPC, see
//!    `../shared/reference/REFERENCE-NOTES.md`): `complete.npy` becomes one candidate with
//!    λ = 1 in the input's frame; `partial_point_cloud.ply` and `viewpoint.json` are read by
//!    [`read_reference_sample`].
//!
//! The directory's candidates are used in ascending λ; requested scales that differ are
//! reported in the log, not an error (the directory is what was computed).

use std::path::{Path, PathBuf};
use std::sync::atomic::AtomicBool;

use serde::{Deserialize, Serialize};

use super::command::{JobResult, RESULT_FORMAT, RESULT_VERSION};
use super::{
    GenerateError, GenerateOutput, GenerateRequest, Generated, Generator, RgbaImage, ShapeFrame,
    check_cancel, geom,
};
use crate::cloud::io::{Geometry, IoError, read_cloud, read_geometry};
use crate::cloud::{PointCloud, TriMesh};
use crate::geom::sampling::{resample, sample_mesh};

/// Parameters of the import generator.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(default)]
pub struct ImportParams {
    /// The directory.
    pub dir: PathBuf,
}

/// The import generator.
#[derive(Debug, Clone)]
pub struct ImportGenerator {
    params: ImportParams,
}

impl ImportGenerator {
    /// A generator reading `params.dir`.
    #[must_use]
    pub fn new(params: ImportParams) -> Self {
        Self { params }
    }
}

impl Generator for ImportGenerator {
    fn name(&self) -> String {
        format!("import:{}", self.params.dir.display())
    }

    fn generate(
        &self,
        req: &GenerateRequest<'_>,
        cancel: &AtomicBool,
    ) -> Result<GenerateOutput, GenerateError> {
        let dir = &self.params.dir;
        let listed = list_candidates(dir)?;
        check_cancel(cancel)?;
        let found: Vec<f32> = listed.iter().map(|c| c.scale).collect();
        if found.len() != req.scales.len()
            || found
                .iter()
                .zip(req.scales)
                .any(|(a, b)| (a - b).abs() > 1e-6)
        {
            tracing::info!(
                "{}: using the directory's scales {found:?} (asked {:?})",
                dir.display(),
                req.scales
            );
        }
        let mut candidates = Vec::with_capacity(listed.len());
        for (i, entry) in listed.into_iter().enumerate() {
            check_cancel(cancel)?;
            let (cloud, mesh) =
                load_shape(&entry.shape, req.points, req.seed.wrapping_add(i as u64))?;
            let image = entry.image.as_deref().map(load_image).transpose()?;
            candidates.push(Generated {
                scale: entry.scale,
                cloud,
                mesh,
                image,
                frame: entry.frame,
                source: entry.shape.display().to_string(),
            });
        }
        Ok(GenerateOutput {
            candidates,
            prior: None,
        })
    }
}

/// One candidate found in a directory.
#[derive(Debug, Clone, PartialEq)]
pub struct ListedCandidate {
    /// Control scale.
    pub scale: f32,
    /// Shape file.
    pub shape: PathBuf,
    /// Image file.
    pub image: Option<PathBuf>,
    /// Frame of the shape.
    pub frame: ShapeFrame,
}

/// The candidates of an import directory, ascending in λ (see the module docs).
///
/// # Errors
/// [`GenerateError::BadOutput`] naming the directory or file: not a directory, a malformed
/// `candidates.json`, a listed file that is missing, two shapes for one λ, or no candidate.
pub fn list_candidates(dir: &Path) -> Result<Vec<ListedCandidate>, GenerateError> {
    let bad = |path: &Path, detail: String| GenerateError::BadOutput {
        path: path.to_path_buf(),
        detail,
    };
    if !dir.is_dir() {
        return Err(bad(dir, "not a directory".into()));
    }
    let manifest = dir.join("candidates.json");
    let mut out = Vec::new();
    if manifest.is_file() {
        let text = std::fs::read(&manifest).map_err(|e| IoError::new(&manifest, e))?;
        let r: JobResult = serde_json::from_slice(&text)
            .map_err(|e| bad(&manifest, format!("not a valid {RESULT_FORMAT} JSON: {e}")))?;
        if r.format != RESULT_FORMAT || r.version != RESULT_VERSION {
            return Err(bad(
                &manifest,
                format!(
                    "expected format {RESULT_FORMAT:?} version {RESULT_VERSION}, got {:?} version {}",
                    r.format, r.version
                ),
            ));
        }
        for c in r.candidates {
            out.push(ListedCandidate {
                scale: c.scale,
                shape: dir.join(&c.shape),
                image: c.image.map(|i| dir.join(i)),
                frame: c.frame,
            });
        }
    } else if dir.join("complete.npy").is_file() {
        out.push(ListedCandidate {
            scale: 1.0,
            shape: dir.join("complete.npy"),
            image: None,
            frame: ShapeFrame::Input,
        });
    } else {
        let entries = std::fs::read_dir(dir).map_err(|e| IoError::new(dir, e))?;
        let mut names: Vec<PathBuf> = entries.filter_map(Result::ok).map(|e| e.path()).collect();
        names.sort();
        let mut images = Vec::new();
        for path in names {
            let Some(stem) = path.file_stem().and_then(|s| s.to_str()) else {
                continue;
            };
            let Some(value) = stem.strip_prefix("lambda_") else {
                continue;
            };
            let Ok(scale) = value.parse::<f32>() else {
                return Err(bad(
                    &path,
                    format!("{value:?} after lambda_ is not a number"),
                ));
            };
            let ext = path
                .extension()
                .and_then(|e| e.to_str())
                .unwrap_or_default()
                .to_ascii_lowercase();
            if ext == "png" {
                images.push((scale, path));
            } else {
                if out.iter().any(|c: &ListedCandidate| c.scale == scale) {
                    return Err(bad(&path, format!("a second shape for λ = {scale}")));
                }
                out.push(ListedCandidate {
                    scale,
                    shape: path,
                    image: None,
                    frame: ShapeFrame::Own,
                });
            }
        }
        for (scale, path) in images {
            match out.iter_mut().find(|c| c.scale == scale) {
                Some(c) => c.image = Some(path),
                None => return Err(bad(&path, format!("an image for λ = {scale} but no shape"))),
            }
        }
    }
    if out.is_empty() {
        return Err(bad(
            dir,
            "no candidates: expected candidates.json, lambda_<λ>.<ext> files or complete.npy"
                .into(),
        ));
    }
    for c in &out {
        if !c.shape.is_file() {
            return Err(bad(&c.shape, "listed shape file is missing".into()));
        }
        if let Some(i) = &c.image
            && !i.is_file()
        {
            return Err(bad(i, "listed image file is missing".into()));
        }
    }
    out.sort_by(|a, b| a.scale.total_cmp(&b.scale));
    Ok(out)
}

/// Reads a generated shape: a cloud resampled to `n` points, or a mesh sampled by area
/// (kept too).
///
/// # Errors
/// The file's [`IoError`]; [`GenerateError::BadOutput`] for an empty shape.
pub fn load_shape(
    path: &Path,
    n: usize,
    seed: u64,
) -> Result<(PointCloud, Option<TriMesh>), GenerateError> {
    let empty = || GenerateError::BadOutput {
        path: path.to_path_buf(),
        detail: "the shape has no points".into(),
    };
    match read_geometry(path)? {
        Geometry::Cloud(c) => {
            if c.is_empty() {
                return Err(empty());
            }
            let c =
                resample(&c, n, seed).map_err(geom(format!("resampling {}", path.display())))?;
            Ok((c, None))
        }
        Geometry::Mesh(m) => {
            if m.faces.is_empty() {
                return Err(empty());
            }
            let c =
                sample_mesh(&m, n, seed).map_err(geom(format!("sampling {}", path.display())))?;
            Ok((c, Some(m)))
        }
    }
}

/// Reads a PNG as 8-bit RGBA (grey, grey + alpha and RGB are expanded; 16-bit samples are
/// reduced to their high byte).
///
/// # Errors
/// An [`IoError`] naming the file.
pub fn load_image(path: &Path) -> Result<RgbaImage, GenerateError> {
    let (width, height, rgba) = crate::cloud::io::png::read_rgba8(path)?;
    Ok(RgbaImage {
        width,
        height,
        rgba,
    })
}

/// One sample of the reference's OakInk-PartialPC layout.
#[derive(Debug, Clone, PartialEq)]
pub struct ReferenceSample {
    /// `partial_point_cloud.ply`.
    pub partial: PointCloud,
    /// `complete.npy`, when present.
    pub complete: Option<PointCloud>,
    /// The `final_viewpoint` of the last `viewpoint.json` entry, as written.
    pub final_viewpoint: Option<serde_json::Value>,
    /// Its `guidence` (the task text), when present.
    pub guidance: Option<String>,
    /// Its `sample_identifier` (test split), when present.
    pub identifier: Option<String>,
}

/// Reads a reference sample directory (`partial_point_cloud.ply`, and `complete.npy` and
/// `viewpoint.json` when present).
///
/// # Errors
/// The files' [`IoError`]s; [`GenerateError::BadOutput`] for a `viewpoint.json` that is not
/// a list of objects.
pub fn read_reference_sample(dir: &Path) -> Result<ReferenceSample, GenerateError> {
    let partial = read_cloud(&dir.join("partial_point_cloud.ply"))?;
    let complete_path = dir.join("complete.npy");
    let complete = if complete_path.is_file() {
        Some(read_cloud(&complete_path)?)
    } else {
        None
    };
    let vp_path = dir.join("viewpoint.json");
    let (mut final_viewpoint, mut guidance, mut identifier) = (None, None, None);
    if vp_path.is_file() {
        let text = std::fs::read(&vp_path).map_err(|e| IoError::new(&vp_path, e))?;
        let value: serde_json::Value =
            serde_json::from_slice(&text).map_err(|e| IoError::malformed(&vp_path, "JSON", e))?;
        let last = value
            .as_array()
            .and_then(|a| a.last())
            .and_then(serde_json::Value::as_object)
            .ok_or_else(|| GenerateError::BadOutput {
                path: vp_path.clone(),
                detail: "expected a non-empty list of objects".into(),
            })?;
        final_viewpoint = last.get("final_viewpoint").cloned();
        guidance = last
            .get("guidence")
            .and_then(serde_json::Value::as_str)
            .map(str::to_owned);
        identifier = last
            .get("sample_identifier")
            .and_then(serde_json::Value::as_str)
            .map(str::to_owned);
    }
    Ok(ReferenceSample {
        partial,
        complete,
        final_viewpoint,
        guidance,
        identifier,
    })
}
