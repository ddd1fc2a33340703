//! The virtual depth scanner: the paper's OakInk-PartialPC recipe (§Experimental Dataset)
//! — "uniformly sample viewpoints around each object and render depth images with random
//! scanning noise and random foreground occlusion" — on any mesh.
//!
//! Per view:
//! 1. **Viewpoint**: a direction drawn uniformly on the sphere (default), or with the
//!    elevation above the x-z plane in a range (uniform in area on that band), or given.
//!    The camera sits `distance` (0.5 m, like the reference's Blender renderer) from the
//!    bounding-box centre and looks at it, world +y up in the image, with the default
//!    intrinsics (400×300, f = 250 px).
//! 2. **Depth**: ray-cast ([`render_shape`], the BVH built once per mesh); the face seen at
//!    each pixel carries the part label.
//! 3. **Foreground occlusion** (fraction `occlusion` of the visible pixels, off at 0): an
//!    elliptic blob in front of the object — centred on a random visible pixel, random
//!    orientation, aspect ratio in [1, 3] — grown until it covers exactly that fraction of
//!    the object's pixels (pixels ranked by their elliptic distance to the centre). The
//!    occluder itself is assumed segmented away (as a hand or a foreground object would be
//!    masked), so its pixels are simply missing.
//! 4. **Dropout**: each visible pixel is lost independently with probability `dropout`.
//! 5. **Noise**: Gaussian on depth, σ = `noise_std` metres: each point moves along its
//!    pixel ray (in the camera's z by exactly the drawn amount).
//! 6. **Back-projection** of the remaining pixels at their centres, into the object frame
//!    (`geom::depth::backproject_with_pixels`), with a `part` label per point from the
//!    face seen at its pixel when the mesh has parts.
//! 7. **Resampling** to `n_points` (2048, the pipeline's `N_in`): a random subset without
//!    replacement, or all points plus random duplicates when fewer are visible
//!    (farthest-point sampling could replace this later); indices sorted so the cloud
//!    keeps the image's raster order.
//!
//! The complete cloud is the mesh surface sampled by area (`complete_points`, default
//! 16384 as PCN's complete clouds), the same for every view; for a mesh of overlapping
//! parts only the union's outer surface ([`sample_outer_surface`]: no point buried in
//! another part, such as a knife's tang inside its handle).
//!
//! Randomness: every view and every step has its own ChaCha8 stream (seed, stream =
//! 8·view + step), and noise and dropout are drawn for every visible pixel in raster
//! order, so changing one parameter (the occluded fraction, the number of views) leaves
//! the other steps' draws unchanged, and a seed reproduces a scan bit for bit.

use std::path::Path;

use glam::Vec3;
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};
use serde::{Deserialize, Serialize};

use super::surface::sample_outer_surface;
use crate::cloud::io::{IoError, atomic_write, write_cloud};
use crate::cloud::{Attribute, PointCloud, TriMesh};
use crate::geom::GeomError;
use crate::geom::camera::{Camera, Intrinsics};
use crate::geom::depth::{DepthImage, backproject_with_pixels, mesh_shape, render_shape};

/// How viewpoints are chosen.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Viewpoints {
    /// Uniform on the whole sphere (the paper: "uniformly sample viewpoints").
    Sphere,
    /// Uniform (by area) on the band of elevations `min_deg..=max_deg` above the x-z plane
    /// (y up), azimuth uniform: e.g. 10°..60° for a table-top camera.
    Elevation {
        /// Lowest elevation, degrees (−90..=90).
        min_deg: f32,
        /// Highest elevation, degrees (min..=90).
        max_deg: f32,
    },
    /// These directions, from the object towards the camera (normalised; one view each;
    /// `views` is ignored).
    Directions(Vec<[f32; 3]>),
}

/// Scanner parameters (see the module docs for the model).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct ScanParams {
    /// Number of views (for `Sphere` and `Elevation`).
    pub views: usize,
    /// Seed of every random draw.
    pub seed: u64,
    /// How viewpoints are chosen.
    pub viewpoints: Viewpoints,
    /// Camera distance from the bounding-box centre, metres.
    pub distance: f32,
    /// Camera intrinsics.
    pub intrinsics: Intrinsics,
    /// Standard deviation of the depth noise, metres (0 = none).
    pub noise_std: f32,
    /// Probability that a visible pixel is lost, in [0, 1).
    pub dropout: f32,
    /// Fraction of the visible pixels hidden by the foreground occluder, in [0, 1)
    /// (0 = no occluder).
    pub occlusion: f32,
    /// Points per partial cloud (0 = keep every back-projected pixel).
    pub n_points: usize,
    /// Points of the complete cloud.
    pub complete_points: usize,
}

impl Default for ScanParams {
    /// 8 views on the sphere at 0.5 m, 1 mm depth noise, 10 % occlusion, no dropout,
    /// 2048 partial and 16384 complete points.
    fn default() -> Self {
        Self {
            views: 8,
            seed: 0,
            viewpoints: Viewpoints::Sphere,
            distance: 0.5,
            intrinsics: Intrinsics::default(),
            noise_std: 0.001,
            dropout: 0.0,
            occlusion: 0.1,
            n_points: 2048,
            complete_points: 16384,
        }
    }
}

/// Pixel counts of one view.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct ScanStats {
    /// Pixels that saw the object.
    pub visible: usize,
    /// Of those, hidden by the occluder.
    pub occluded: usize,
    /// Of the rest, lost to dropout.
    pub dropped: usize,
    /// Pixels back-projected into the partial cloud (before resampling).
    pub valid: usize,
}

/// One scanned view.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Scan {
    /// Index of the view (0-based).
    pub view_index: usize,
    /// The scan's seed ([`ScanParams::seed`]).
    pub seed: u64,
    /// The camera, object frame.
    pub camera: Camera,
    /// The depth image as scanned: noisy, with occluded and dropped pixels at 0 (and their
    /// face ids at `u32::MAX`).
    pub depth: DepthImage,
    /// Partial cloud, object frame, `n_points` points, `part` labels when the mesh has
    /// parts.
    pub partial: PointCloud,
    /// Complete cloud sampled on the mesh surface, with normals (and `part` labels).
    pub complete: PointCloud,
    /// Pixel counts.
    pub stats: ScanStats,
}

/// Why a scan failed.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ScanError {
    /// A parameter outside its domain.
    #[error("invalid scan parameter {name}: {detail}")]
    InvalidParameter {
        /// Parameter name.
        name: &'static str,
        /// Why it is invalid.
        detail: String,
    },
    /// The mesh cannot be rendered or sampled (no area, degenerate).
    #[error("cannot scan the mesh: {0}")]
    Mesh(#[from] GeomError),
    /// A view saw nothing (the object is outside the image, or everything was occluded
    /// or dropped).
    #[error("view {view} saw no point of the object")]
    NothingVisible {
        /// The view.
        view: usize,
    },
}

fn bad(name: &'static str, detail: impl Into<String>) -> ScanError {
    ScanError::InvalidParameter {
        name,
        detail: detail.into(),
    }
}

impl ScanParams {
    fn validate(&self) -> Result<(), ScanError> {
        if !(self.distance.is_finite() && self.distance > 0.0) {
            return Err(bad(
                "distance",
                format!("must be positive, got {}", self.distance),
            ));
        }
        if !(self.noise_std.is_finite() && self.noise_std >= 0.0) {
            return Err(bad(
                "noise_std",
                format!("must be ≥ 0, got {}", self.noise_std),
            ));
        }
        if !(0.0..1.0).contains(&self.dropout) {
            return Err(bad(
                "dropout",
                format!("must lie in [0, 1), got {}", self.dropout),
            ));
        }
        if !(0.0..1.0).contains(&self.occlusion) {
            return Err(bad(
                "occlusion",
                format!("must lie in [0, 1), got {}", self.occlusion),
            ));
        }
        if self.complete_points == 0 {
            return Err(bad("complete_points", "must be at least 1"));
        }
        let k = &self.intrinsics;
        if k.width == 0 || k.height == 0 || !(k.fx > 0.0 && k.fy > 0.0) {
            return Err(bad(
                "intrinsics",
                "need a non-empty image and positive focal lengths",
            ));
        }
        match &self.viewpoints {
            Viewpoints::Sphere | Viewpoints::Elevation { .. } if self.views == 0 => {
                Err(bad("views", "must be at least 1"))
            }
            Viewpoints::Elevation { min_deg, max_deg }
                if !(-90.0 <= *min_deg && min_deg <= max_deg && *max_deg <= 90.0) =>
            {
                Err(bad(
                    "viewpoints",
                    format!("elevations need -90 <= min <= max <= 90, got {min_deg}..{max_deg}"),
                ))
            }
            Viewpoints::Directions(d) if d.is_empty() => {
                Err(bad("viewpoints", "no direction given"))
            }
            Viewpoints::Directions(d) => match d.iter().position(|v| {
                let v = Vec3::from(*v);
                !(v.is_finite() && v.length_squared() > 0.0)
            }) {
                Some(i) => Err(bad(
                    "viewpoints",
                    format!("direction {i} is zero or not finite"),
                )),
                None => Ok(()),
            },
            _ => Ok(()),
        }
    }

    fn view_count(&self) -> usize {
        match &self.viewpoints {
            Viewpoints::Directions(d) => d.len(),
            _ => self.views,
        }
    }
}

/// Random steps of a view, each with its own stream.
#[derive(Clone, Copy)]
enum Step {
    Viewpoint = 0,
    Occlusion = 1,
    Dropout = 2,
    Noise = 3,
    Resample = 4,
}

fn stream(seed: u64, view: usize, step: Step) -> ChaCha8Rng {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    rng.set_stream(view as u64 * 8 + step as u64);
    rng
}

fn view_direction(params: &ScanParams, view: usize) -> Vec3 {
    let mut rng = stream(params.seed, view, Step::Viewpoint);
    let (sin_lo, sin_hi) = match &params.viewpoints {
        Viewpoints::Directions(d) => return Vec3::from(d[view]).normalize(),
        Viewpoints::Sphere => (-1.0f32, 1.0f32),
        Viewpoints::Elevation { min_deg, max_deg } => {
            (min_deg.to_radians().sin(), max_deg.to_radians().sin())
        }
    };
    // Archimedes: y = sin(elevation) uniform gives a uniform density by area.
    let y = sin_lo + (sin_hi - sin_lo) * rng.random::<f32>();
    let azimuth = std::f32::consts::TAU * rng.random::<f32>();
    let r = (1.0 - y * y).max(0.0).sqrt();
    Vec3::new(r * azimuth.cos(), y, r * azimuth.sin())
}

/// Scans `mesh` from `params.views` viewpoints (see the module docs).
///
/// # Errors
/// [`ScanError::InvalidParameter`] for parameters outside their domain,
/// [`ScanError::Mesh`] for a mesh without area, [`ScanError::NothingVisible`] when a view
/// sees nothing.
pub fn scan(mesh: &TriMesh, params: &ScanParams) -> Result<Vec<Scan>, ScanError> {
    params.validate()?;
    let shape = mesh_shape(mesh)?;
    let complete = sample_outer_surface(mesh, params.complete_points, params.seed)?;
    let bounds = mesh.bounds().ok_or(GeomError::ZeroArea)?;
    let center = Vec3::from(bounds.center());
    if params.distance < bounds.diagonal() / 2.0 {
        tracing::warn!(
            distance = params.distance,
            half_diagonal = bounds.diagonal() / 2.0,
            "the camera may be inside the object's bounding sphere"
        );
    }
    (0..params.view_count())
        .map(|view| {
            let eye = center + params.distance * view_direction(params, view);
            let camera = Camera::looking_at(params.intrinsics, eye.to_array(), center.to_array());
            let depth = render_shape(&shape, &camera);
            scan_view(mesh, depth, camera, params, view, complete.clone())
        })
        .collect()
}

fn scan_view(
    mesh: &TriMesh,
    mut depth: DepthImage,
    camera: Camera,
    params: &ScanParams,
    view: usize,
    complete: PointCloud,
) -> Result<Scan, ScanError> {
    let w = depth.width as usize;
    let visible: Vec<usize> = (0..depth.depth.len())
        .filter(|&i| depth.depth[i] > 0.0)
        .collect();
    let mut keep = vec![false; depth.depth.len()];
    for &i in &visible {
        keep[i] = true;
    }

    let occluded = occlude(
        &visible,
        w,
        params.occlusion,
        &mut stream(params.seed, view, Step::Occlusion),
    );
    for &i in &occluded {
        keep[i] = false;
    }
    let mut dropped = 0;
    if params.dropout > 0.0 {
        let mut rng = stream(params.seed, view, Step::Dropout);
        for &i in &visible {
            // Drawn for every visible pixel so the pattern does not depend on occlusion.
            let lost = rng.random::<f32>() < params.dropout;
            if lost && keep[i] {
                keep[i] = false;
                dropped += 1;
            }
        }
    }
    if params.noise_std > 0.0 {
        let mut rng = stream(params.seed, view, Step::Noise);
        for &i in &visible {
            let n: f32 = StandardNormal.sample(&mut rng);
            let z = depth.depth[i] + params.noise_std * n;
            // A draw beyond the camera plane (σ comparable to the distance) is no return.
            if z > 0.0 {
                depth.depth[i] = z;
            } else {
                keep[i] = false;
            }
        }
    }
    for (i, k) in keep.iter().enumerate() {
        if !k {
            depth.depth[i] = 0.0;
            if let Some(face) = depth.face.as_mut() {
                face[i] = u32::MAX;
            }
        }
    }

    let mut partial = labelled_points(&depth, &camera, mesh)?;
    let valid = partial.len();
    if valid == 0 {
        return Err(ScanError::NothingVisible { view });
    }
    if params.n_points > 0 {
        let mut rng = stream(params.seed, view, Step::Resample);
        let mut idx: Vec<usize> = if valid >= params.n_points {
            rand::seq::index::sample(&mut rng, valid, params.n_points).into_vec()
        } else {
            let mut all: Vec<usize> = (0..valid).collect();
            all.extend((valid..params.n_points).map(|_| rng.random_range(0..valid)));
            all
        };
        idx.sort_unstable();
        partial = partial.select(&idx);
    }
    Ok(Scan {
        view_index: view,
        seed: params.seed,
        camera,
        depth,
        partial,
        complete,
        stats: ScanStats {
            visible: visible.len(),
            occluded: occluded.len(),
            dropped,
            valid,
        },
    })
}

/// The visible pixels (raster indices) the foreground occluder hides: the `fraction` of
/// them nearest, in an elliptic metric, to a random visible pixel.
fn occlude(visible: &[usize], width: usize, fraction: f32, rng: &mut ChaCha8Rng) -> Vec<usize> {
    let count = (fraction * visible.len() as f32).round() as usize;
    if count == 0 || visible.is_empty() {
        return Vec::new();
    }
    let centre = visible[rng.random_range(0..visible.len())];
    let (cx, cy) = ((centre % width) as f32, (centre / width) as f32);
    let angle = std::f32::consts::PI * rng.random::<f32>();
    let aspect = rng.random_range(1.0f32..3.0);
    let (s, c) = angle.sin_cos();
    let mut ranked: Vec<(f32, usize)> = visible
        .iter()
        .map(|&i| {
            let (dx, dy) = ((i % width) as f32 - cx, (i / width) as f32 - cy);
            let (u, v) = (c * dx + s * dy, -s * dx + c * dy);
            ((u / aspect).powi(2) + v * v, i)
        })
        .collect();
    ranked.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
    ranked.truncate(count);
    ranked.into_iter().map(|(_, i)| i).collect()
}

/// Back-projects every pixel with depth ([`backproject_with_pixels`]: pixel centres, object
/// frame) and labels each point with the part of the face it saw. Pixels whose face is
/// unknown are skipped when labels are needed.
fn labelled_points(
    depth: &DepthImage,
    camera: &Camera,
    mesh: &TriMesh,
) -> Result<PointCloud, GeomError> {
    let (cloud, pixels) = backproject_with_pixels(depth, camera)?;
    let Some(parts) = mesh.face_parts.as_deref() else {
        return Ok(cloud);
    };
    let faces = depth.face.as_deref();
    let label_of = |pixel: u32| {
        faces
            .and_then(|f| f.get(pixel as usize))
            .and_then(|&f| parts.get(f as usize))
            .copied()
    };
    let labels: Vec<Option<u32>> = pixels.iter().map(|&px| label_of(px)).collect();
    let known: Vec<usize> = (0..labels.len()).filter(|&i| labels[i].is_some()).collect();
    if known.len() < labels.len() {
        tracing::debug!(
            unlabelled = labels.len() - known.len(),
            "skipped pixels without a face id"
        );
    }
    let mut cloud = if known.len() < labels.len() {
        cloud.select(&known)
    } else {
        cloud
    };
    cloud.attributes.insert(
        crate::cloud::PART.into(),
        Attribute::Label {
            values: labels.into_iter().flatten().collect(),
            names: mesh.part_names.clone(),
        },
    );
    Ok(cloud)
}

/// Writes a scan into `dir` with the reference's file names: `partial_point_cloud.ply`,
/// `complete.npy`, and `scan.json` (view, seed, camera, gravity's up, pixel counts).
///
/// # Errors
/// An [`IoError`] naming the first file that could not be written.
pub fn write_scan(dir: &Path, scan: &Scan) -> Result<(), IoError> {
    #[derive(Serialize)]
    struct Meta<'a> {
        view_index: usize,
        seed: u64,
        camera: &'a Camera,
        /// Gravity's up in the cloud's frame: the object frame's +y, in which the
        /// scanner sees every mesh (`geom::camera::sensor_up`).
        up: [f32; 3],
        stats: &'a ScanStats,
    }
    std::fs::create_dir_all(dir).map_err(|e| IoError::new(dir, e))?;
    let meta = Meta {
        view_index: scan.view_index,
        seed: scan.seed,
        camera: &scan.camera,
        up: [0.0, 1.0, 0.0],
        stats: &scan.stats,
    };
    let json = dir.join("scan.json");
    atomic_write(&json, |w| {
        serde_json::to_writer_pretty(&mut *w, &meta).map_err(std::io::Error::other)?;
        w.write_all(b"\n")
    })?;
    write_cloud(&dir.join("partial_point_cloud.ply"), &scan.partial)?;
    write_cloud(&dir.join("complete.npy"), &scan.complete)
}
