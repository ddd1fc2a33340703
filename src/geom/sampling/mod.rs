//! Point sampling: area-weighted sampling of mesh surfaces (here); farthest point and voxel
//! down-sampling (submodules).

use glam::Vec3;
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::GeomError;
use crate::cloud::{Attribute, PointCloud, TriMesh};

/// `n` points uniformly distributed over the surface of `mesh` (faces chosen by area,
/// then uniform barycentric coordinates), with the face normal per point and, when the
/// mesh has parts, a `part` label attribute. Deterministic for a seed.
///
/// # Errors
/// [`GeomError::ZeroArea`] for a mesh without area.
pub fn sample_mesh(mesh: &TriMesh, n: usize, seed: u64) -> Result<PointCloud, GeomError> {
    let mut cdf = Vec::with_capacity(mesh.faces.len());
    let mut total = 0.0f64;
    for f in &mesh.faces {
        total += f64::from(mesh.face_area(f));
        cdf.push(total);
    }
    if !(total > 0.0) {
        return Err(GeomError::ZeroArea);
    }
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut positions = Vec::with_capacity(n);
    let mut normals = Vec::with_capacity(n);
    let mut faces = Vec::with_capacity(n);
    for _ in 0..n {
        let r = rng.random::<f64>() * total;
        let fi = cdf.partition_point(|&c| c < r).min(mesh.faces.len() - 1);
        let [a, b, c] = mesh.faces[fi].map(|i| Vec3::from(mesh.vertices[i as usize]));
        let (mut u, mut v) = (rng.random::<f32>(), rng.random::<f32>());
        if u + v > 1.0 {
            (u, v) = (1.0 - u, 1.0 - v);
        }
        positions.push((a + (b - a) * u + (c - a) * v).to_array());
        normals.push((b - a).cross(c - a).normalize_or_zero().to_array());
        faces.push(fi);
    }
    let mut cloud = PointCloud {
        positions,
        normals: Some(normals),
        ..PointCloud::default()
    };
    if let Some(parts) = &mesh.face_parts {
        cloud.attributes.insert(
            "part".into(),
            Attribute::Label {
                values: faces.iter().map(|&f| parts[f]).collect(),
                names: mesh.part_names.clone(),
            },
        );
    }
    Ok(cloud)
}
