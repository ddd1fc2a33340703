//! Depth of a point cloud by z-buffered splats: each point is drawn as a small disc at its
//! own depth and the nearest wins, so a 2048-point cloud gives a solid-looking depth image
//! (the paper's stage 2 feeds such an image to `ControlNet`).

use std::sync::atomic::{AtomicU64, Ordering};

use glam::Vec3;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use super::DepthImage;
use crate::geom::camera::Camera;
use crate::geom::spacing::median_spacing;

/// Largest splat radius drawn, pixels: bounds the cost of a point right in front of the
/// camera with a metric radius.
pub const MAX_SPLAT_PX: f32 = 32.0;

/// From this many points on, splatting runs in parallel.
const PAR_MIN_POINTS: usize = 8192;

/// How large each point's disc is.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub enum SplatRadius {
    /// A fixed radius in pixels (0 draws only the pixel the point falls in).
    Pixels(f32),
    /// A radius in metres on the object, projected per point (`f · r / z` pixels): the
    /// image looks the same at any resolution or distance.
    Metres(f32),
    /// [`SplatRadius::Metres`] with `r` = [`AUTO_SPACING_FACTOR`] × the median distance
    /// from a point to its nearest neighbour: discs just overlap on a uniform sample.
    Auto,
}

/// Splat radius over median nearest-neighbour spacing for [`SplatRadius::Auto`]: discs of
/// radius 0.75 × spacing cover the gaps of a uniform surface sample with little bleeding
/// at the silhouette.
pub const AUTO_SPACING_FACTOR: f32 = 0.75;

/// Parameters of [`render_cloud`].
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct SplatParams {
    /// Disc radius.
    pub radius: SplatRadius,
}

impl Default for SplatParams {
    fn default() -> Self {
        Self {
            radius: SplatRadius::Auto,
        }
    }
}

/// Renders the depth of `points` seen by `camera`: every point in front of the camera is
/// splatted as a disc of constant depth (its camera z) covering the pixels whose centres
/// lie within the radius of its projection (always at least the pixel it falls in); per
/// pixel the nearest depth wins. `face` is `None`.
///
/// Pass only the points visible from the camera ([`crate::geom::hpr::hpr`]) when the
/// cloud is sparse, or back-surface discs show through the gaps between front discs.
///
/// # Performance
/// O(N · r²); lock-free parallel z-buffer (atomic min) from 8192 points on.
#[must_use]
pub fn render_cloud(points: &[[f32; 3]], camera: &Camera, params: &SplatParams) -> DepthImage {
    render_cloud_indexed(points, camera, params).0
}

/// [`render_cloud`], also returning, per pixel, the index of the point whose disc won it
/// (`u32::MAX` where empty): how per-point labels travel into the image. Ties in depth go
/// to the lower index, so the result does not depend on the thread count.
#[must_use]
pub fn render_cloud_indexed(
    points: &[[f32; 3]],
    camera: &Camera,
    params: &SplatParams,
) -> (DepthImage, Vec<u32>) {
    let (w, h) = (camera.intrinsics.width, camera.intrinsics.height);
    // Depth in the high 32 bits (positive f32 bit patterns order like the floats), point
    // index in the low ones: one atomic min is the whole z-test.
    let zbuf: Vec<AtomicU64> = (0..(w as usize * h as usize))
        .map(|_| AtomicU64::new(u64::MAX))
        .collect();
    let metres = match params.radius {
        SplatRadius::Pixels(_) => None,
        SplatRadius::Metres(r) => Some(r),
        SplatRadius::Auto => Some(AUTO_SPACING_FACTOR * median_spacing(points)),
    };
    let fx = camera.intrinsics.fx;
    let splat = |(i, p): (usize, &[f32; 3])| {
        let Some((u, v, z)) = camera.project(Vec3::from(*p)) else {
            return;
        };
        let r = match (metres, params.radius) {
            (Some(m), _) => fx * m / z,
            (None, SplatRadius::Pixels(px)) => px,
            (None, _) => 0.0,
        };
        let r = if r.is_finite() {
            r.clamp(0.0, MAX_SPLAT_PX)
        } else {
            0.0
        };
        let key = (u64::from(z.to_bits()) << 32) | i as u64;
        let x0 = (u - r - 0.5).ceil().max(0.0) as i64;
        let x1 = ((u + r - 0.5).floor() as i64).min(i64::from(w) - 1);
        let y0 = (v - r - 0.5).ceil().max(0.0) as i64;
        let y1 = ((v + r - 0.5).floor() as i64).min(i64::from(h) - 1);
        let r2 = r * r;
        for y in y0..=y1 {
            let dy = y as f32 + 0.5 - v;
            for x in x0..=x1 {
                let dx = x as f32 + 0.5 - u;
                if dx * dx + dy * dy <= r2 {
                    zbuf[y as usize * w as usize + x as usize].fetch_min(key, Ordering::Relaxed);
                }
            }
        }
        // The pixel the point falls in, whatever the radius.
        let (px, py) = (u.floor(), v.floor());
        if px >= 0.0 && py >= 0.0 && px < w as f32 && py < h as f32 {
            zbuf[py as usize * w as usize + px as usize].fetch_min(key, Ordering::Relaxed);
        }
    };
    if points.len() >= PAR_MIN_POINTS {
        points.par_iter().enumerate().for_each(splat);
    } else {
        points.iter().enumerate().for_each(splat);
    }
    let mut depth = Vec::with_capacity(zbuf.len());
    let mut index = Vec::with_capacity(zbuf.len());
    for cell in zbuf {
        let k = cell.into_inner();
        if k == u64::MAX {
            depth.push(0.0);
            index.push(u32::MAX);
        } else {
            depth.push(f32::from_bits((k >> 32) as u32));
            index.push(k as u32);
        }
    }
    (
        DepthImage {
            width: w,
            height: h,
            depth,
            face: None,
        },
        index,
    )
}
