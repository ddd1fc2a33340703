//! Depth images: rendering a mesh by ray casting on a BVH (here), and of a cloud by
//! z-buffered splats, 16-bit PNG I/O and back-projection (submodules).

pub mod backproject;
pub mod io;
pub mod splat;

pub use backproject::{backproject, backproject_with_pixels};
pub use io::{read_depth, write_depth};
pub use splat::{SplatParams, SplatRadius, render_cloud, render_cloud_indexed};

use glam::Vec3;
use parry3d::query::{Ray, RayCast};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use super::GeomError;
use super::camera::Camera;
use crate::cloud::TriMesh;

/// A depth image: z in metres per pixel, row-major, 0 where nothing was hit.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DepthImage {
    /// Width in pixels.
    pub width: u32,
    /// Height in pixels.
    pub height: u32,
    /// Depth per pixel, metres (camera z), 0 = empty.
    pub depth: Vec<f32>,
    /// Index of the mesh face seen at each pixel (`u32::MAX` = none), for mesh renders;
    /// this is how part labels travel from a mesh to a scan.
    pub face: Option<Vec<u32>>,
}

impl DepthImage {
    /// Depth at pixel (x, y).
    #[must_use]
    pub fn at(&self, x: u32, y: u32) -> f32 {
        self.depth[(y * self.width + x) as usize]
    }

    /// Number of pixels that saw something.
    #[must_use]
    pub fn valid_count(&self) -> usize {
        self.depth.iter().filter(|&&d| d > 0.0).count()
    }
}

/// Builds parry's BVH-backed mesh once, for many renders of the same mesh.
///
/// # Errors
/// [`GeomError::ZeroArea`] for a mesh without triangles or area.
pub fn mesh_shape(mesh: &TriMesh) -> Result<parry3d::shape::TriMesh, GeomError> {
    if mesh.faces.is_empty() || mesh.area() <= 0.0 {
        return Err(GeomError::ZeroArea);
    }
    let vertices = mesh.vertices.iter().map(|&v| Vec3::from(v)).collect();
    // Only zero-area faces or bad indices make parry refuse; the loaders reject the latter.
    parry3d::shape::TriMesh::new(vertices, mesh.faces.clone()).map_err(|e| GeomError::Degenerate {
        what: "mesh BVH",
        detail: e.to_string(),
    })
}

/// Renders the depth of a mesh by casting one ray per pixel centre (in parallel by row).
/// Back faces are hit too, so open meshes still render.
///
/// # Errors
/// As [`mesh_shape`].
pub fn render_mesh(mesh: &TriMesh, camera: &Camera) -> Result<DepthImage, GeomError> {
    Ok(render_shape(&mesh_shape(mesh)?, camera))
}

/// [`render_mesh`] on a prebuilt shape.
#[must_use]
pub fn render_shape(shape: &parry3d::shape::TriMesh, camera: &Camera) -> DepthImage {
    let (w, h) = (camera.intrinsics.width, camera.intrinsics.height);
    let origin = Vec3::from(camera.pose.position);
    let forward = camera.pose.forward();
    let rows: Vec<(Vec<f32>, Vec<u32>)> = (0..h)
        .into_par_iter()
        .map(|y| {
            let mut depth = vec![0.0; w as usize];
            let mut face = vec![u32::MAX; w as usize];
            for x in 0..w {
                let dir = camera.pixel_ray(x, y);
                let ray = Ray::new(origin, dir);
                if let Some(hit) = shape.cast_local_ray_and_get_normal(&ray, f32::MAX, true) {
                    depth[x as usize] = hit.time_of_impact * dir.dot(forward);
                    // parry 0.31 reports the triangle in `subshape`; `feature` is only
                    // Face(0) or Face(1) (front or back side of that triangle).
                    face[x as usize] = hit.subshape;
                }
            }
            (depth, face)
        })
        .collect();
    let mut depth = Vec::with_capacity((w * h) as usize);
    let mut face = Vec::with_capacity((w * h) as usize);
    for (d, f) in rows {
        depth.extend(d);
        face.extend(f);
    }
    DepthImage {
        width: w,
        height: h,
        depth,
        face: Some(face),
    }
}
