//! The outer surface of a union of parts, for complete (ground-truth) clouds.
//!
//! Procedural objects are unions of closed parts that overlap where they join (a knife's
//! tang inside its handle, a pen's tip under its cap). Sampling their faces directly would
//! put points inside the object; this keeps only the samples of each part that lie outside
//! every other part, which is the surface of the union — what a scanner could ever see,
//! cavities (a mug's inside) included.

use glam::Vec3;
use parry3d::query::{Ray, RayCast};
use parry3d::shape::FeatureId;
use rayon::prelude::*;

use crate::cloud::{PointCloud, TriMesh};
use crate::geom::GeomError;
use crate::geom::depth::mesh_shape;
use crate::geom::sampling::sample_mesh;

/// A direction no axis-aligned edge or face lies along, so rays rarely graze an edge.
const PROBE: Vec3 = Vec3::new(0.573_204, 0.615_432, 0.541_387);
/// How far past a hit the next ray starts, metres (far below any feature size here).
const STEP: f32 = 1e-6;
/// Most crossings followed along one ray.
const MAX_CROSSINGS: usize = 64;

/// `n` points on the surface of the union of `mesh`'s parts, by area, with normals and
/// `part` labels: [`sample_mesh`] with the samples that lie inside another part discarded
/// (more are drawn until `n` remain). A mesh without parts is sampled as it is.
/// Deterministic for a seed.
///
/// # Errors
/// [`GeomError::ZeroArea`] for a mesh without area.
pub fn sample_outer_surface(mesh: &TriMesh, n: usize, seed: u64) -> Result<PointCloud, GeomError> {
    let Some(face_parts) = mesh.face_parts.as_deref() else {
        return sample_mesh(mesh, n, seed);
    };
    let labels: Vec<u32> = {
        let mut l = face_parts.to_vec();
        l.sort_unstable();
        l.dedup();
        l
    };
    if labels.len() < 2 || n == 0 {
        return sample_mesh(mesh, n, seed);
    }
    // One BVH per part.
    let shapes = labels
        .iter()
        .map(|&label| {
            let part = TriMesh {
                vertices: mesh.vertices.clone(),
                faces: mesh
                    .faces
                    .iter()
                    .zip(face_parts)
                    .filter(|&(_, &p)| p == label)
                    .map(|(f, _)| *f)
                    .collect(),
                ..TriMesh::default()
            };
            mesh_shape(&part).map(|s| (label, s))
        })
        .collect::<Result<Vec<_>, _>>()?;

    let mut draw = 2 * n;
    let mut round = 0u64;
    loop {
        let cloud = sample_mesh(mesh, draw, seed.wrapping_add(round))?;
        let (values, _) = cloud
            .labels(crate::cloud::PART)
            .ok_or(GeomError::ZeroArea)?;
        let outside: Vec<bool> = cloud
            .positions
            .par_iter()
            .zip(values)
            .map(|(p, &own)| {
                shapes
                    .iter()
                    .filter(|(label, _)| *label != own)
                    .all(|(_, shape)| winding(shape, Vec3::from(*p)) <= 0)
            })
            .collect();
        let keep: Vec<usize> = (0..cloud.len()).filter(|&i| outside[i]).take(n).collect();
        // Parts buried entirely inside others could starve the loop; after a few rounds
        // the buried share is known to be almost everything, so give what there is.
        if keep.len() == n || round >= 4 {
            if keep.len() < n {
                tracing::warn!(
                    kept = keep.len(),
                    n,
                    "most of the surface is buried inside other parts"
                );
            }
            return Ok(cloud.select(&keep));
        }
        draw *= 2;
        round += 1;
    }
}

/// Winding number of a closed, outward-wound surface around `p`: 1 inside, 0 outside (2
/// inside two overlapping components), counted from the signed crossings of one ray.
fn winding(shape: &parry3d::shape::TriMesh, p: Vec3) -> i32 {
    let dir = PROBE.normalize();
    let mut origin = p;
    let mut crossings = 0i32;
    for _ in 0..MAX_CROSSINGS {
        let ray = Ray::new(origin, dir);
        let Some(hit) = shape.cast_local_ray_and_get_normal(&ray, f32::MAX, false) else {
            break;
        };
        // parry: Face(0) = the ray hit the triangle's front (entering an outward surface),
        // Face(1) = its back (leaving).
        crossings += if hit.feature == FeatureId::Face(0) {
            1
        } else {
            -1
        };
        origin = ray.point_at(hit.time_of_impact + STEP);
    }
    // Going out to infinity, every enclosing layer is left once more than it is entered.
    -crossings
}
