//! Region masks made elsewhere (for example SAM segments chosen by an LLM, as the paper
//! does), read from a directory (`docs/plugins.md`):
//!
//! - `input_mask.txt` (one 0/1 per line), `input_mask.json` (a list of point indices) or
//!   `input_mask.npy` (1-D, bool or numbers, non-zero = in) — one flag per input point; or
//!   `input_mask.png`, an image-space mask in the depth stage's camera (a pixel whose
//!   brightest channel exceeds 127 is in), projected onto the input;
//! - `candidate_<i>_mask.{txt,json,npy}` per generated point of candidate `i`, or
//!   `candidate_<i>_mask.png` with the camera it was drawn in beside it
//!   (`candidate_<i>_mask.camera.json`, a `geom::camera::Camera` in the candidate's frame;
//!   without it, the depth stage's camera). A candidate with no file gets the input's mask
//!   at alignment.
//!
//! Image-space projection (the paper's "regions are projected onto the point clouds"): a
//! point is in the region when its pixel is in the mask and it is visible from the camera,
//! i.e. within 2 × the median spacing of the nearest depth of the cloud's own splatted
//! z-buffer (`geom::depth::render_cloud`), so the mask does not leak onto the back side.

use std::path::Path;

use super::{Regions, RegionsError, RegionsRequest};
use crate::cloud::io::IoError;
use crate::cloud::io::mask::read_mask as read_mask_file;
use crate::generate::import::load_image;
use crate::geom::camera::Camera;
use crate::geom::depth::{SplatParams, render_cloud};
use crate::geom::spacing::median_spacing;

/// Reads the masks of `dir`.
///
/// # Errors
/// [`RegionsError::NoMask`] without an input mask; [`RegionsError::BadMask`] for a file of
/// the wrong length, size or content.
pub fn detect(dir: &Path, req: &RegionsRequest<'_>) -> Result<Regions, RegionsError> {
    let input =
        read_mask(dir, "input_mask", &req.input.positions, req.camera)?.ok_or_else(|| {
            RegionsError::NoMask {
                what: "the input".into(),
                hint: format!("{} has no input_mask.{{txt,json,npy,png}}", dir.display()),
            }
        })?;
    let candidates = req
        .generated
        .candidates
        .iter()
        .enumerate()
        .map(|(i, c)| {
            let stem = format!("candidate_{i}_mask");
            let cam_path = dir.join(format!("{stem}.camera.json"));
            let camera = if cam_path.is_file() {
                let text = std::fs::read(&cam_path).map_err(|e| IoError::new(&cam_path, e))?;
                serde_json::from_slice::<Camera>(&text)
                    .map_err(|e| IoError::malformed(&cam_path, "camera JSON", e))?
            } else {
                *req.camera
            };
            read_mask(dir, &stem, &c.cloud.positions, &camera)
        })
        .collect::<Result<Vec<_>, _>>()?;
    Ok(Regions {
        parts: Vec::new(),
        intent: None,
        fallback: false,
        input,
        candidates,
    })
}

/// The mask `stem.{txt,json,npy,png}` for `points`, if one of them exists.
fn read_mask(
    dir: &Path,
    stem: &str,
    points: &[[f32; 3]],
    camera: &Camera,
) -> Result<Option<Vec<bool>>, RegionsError> {
    let n = points.len();
    for ext in ["txt", "json", "npy", "png"] {
        let path = dir.join(format!("{stem}.{ext}"));
        if !path.is_file() {
            continue;
        }
        if ext == "png" {
            return project_image_mask(&path, points, camera).map(Some);
        }
        return Ok(Some(read_mask_file(&path, n)?));
    }
    Ok(None)
}

/// Projects an image-space mask through `camera` onto the visible points (see the module
/// docs).
///
/// # Errors
/// [`RegionsError::BadMask`] when the image size differs from the camera's.
pub fn project_image_mask(
    path: &Path,
    points: &[[f32; 3]],
    camera: &Camera,
) -> Result<Vec<bool>, RegionsError> {
    let image = load_image(path).map_err(|e| RegionsError::BadMask {
        path: path.to_path_buf(),
        detail: e.to_string(),
    })?;
    let k = camera.intrinsics;
    if (image.width, image.height) != (k.width, k.height) {
        return Err(RegionsError::BadMask {
            path: path.to_path_buf(),
            detail: format!(
                "the mask is {}x{} but the camera is {}x{}",
                image.width, image.height, k.width, k.height
            ),
        });
    }
    let zbuf = render_cloud(points, camera, &SplatParams::default());
    let tol = 2.0 * median_spacing(points);
    Ok(points
        .iter()
        .map(|&p| {
            let Some((u, v, z)) = camera.project(glam::Vec3::from(p)) else {
                return false;
            };
            if u < 0.0 || v < 0.0 || u >= k.width as f32 || v >= k.height as f32 {
                return false;
            }
            let (x, y) = (u as u32, v as u32);
            let at = (y * k.width + x) as usize;
            let px = &image.rgba[at * 4..at * 4 + 3];
            let visible = zbuf.at(x, y) > 0.0 && z <= zbuf.at(x, y) + tol;
            visible && px.iter().copied().max().unwrap_or(0) > 127
        })
        .collect())
}
