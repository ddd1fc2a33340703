//! Point sampling: area-weighted sampling of mesh surfaces and random resampling to a fixed
//! count (here); farthest point and voxel down-sampling (submodules).

pub mod fps;
pub mod voxel;

pub use fps::fps;
pub use voxel::voxel_downsample;

use glam::Vec3;
use rand::seq::index;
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
    if total.is_nan() || total <= 0.0 {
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
            crate::cloud::PART.into(),
            Attribute::Label {
                values: faces.iter().map(|&f| parts[f]).collect(),
                names: mesh.part_names.clone(),
            },
        );
    }
    Ok(cloud)
}

/// `n` indices into a cloud of `len` points, for a fixed-size copy (the paper resamples
/// partial clouds to `N_in` = 2048): without replacement, ascending, when `len ≥ n`;
/// otherwise every index once followed by `n − len` uniformly drawn duplicates.
/// Deterministic for a seed.
///
/// # Errors
/// [`GeomError::TooFewPoints`] when `len` is 0 and `n` is not.
pub fn resample_indices(len: usize, n: usize, seed: u64) -> Result<Vec<usize>, GeomError> {
    if len == 0 && n > 0 {
        return Err(GeomError::TooFewPoints {
            what: "resampling",
            needed: 1,
            got: 0,
        });
    }
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    if len >= n {
        let mut picks = index::sample(&mut rng, len, n).into_vec();
        picks.sort_unstable();
        Ok(picks)
    } else {
        let mut picks: Vec<usize> = (0..len).collect();
        picks.extend((len..n).map(|_| rng.random_range(0..len)));
        Ok(picks)
    }
}

/// The cloud resampled to exactly `n` points with all attributes, as chosen by
/// [`resample_indices`].
///
/// # Errors
/// As [`resample_indices`].
pub fn resample(cloud: &PointCloud, n: usize, seed: u64) -> Result<PointCloud, GeomError> {
    Ok(cloud.select(&resample_indices(cloud.len(), n, seed)?))
}

#[cfg(test)]
#[allow(clippy::float_cmp)]
mod tests {
    use super::*;

    #[test]
    fn resample_with_and_without_replacement() {
        let down = resample_indices(100, 30, 7).unwrap();
        assert_eq!(down.len(), 30);
        assert!(down.windows(2).all(|w| w[0] < w[1]));
        assert_eq!(down, resample_indices(100, 30, 7).unwrap());
        assert_ne!(down, resample_indices(100, 30, 8).unwrap());
        let up = resample_indices(10, 25, 7).unwrap();
        assert_eq!(&up[..10], &(0..10).collect::<Vec<_>>()[..]);
        assert!(up[10..].iter().all(|&i| i < 10));
        assert!(resample_indices(0, 5, 0).is_err());
        assert!(resample_indices(0, 0, 0).unwrap().is_empty());
        let cloud = PointCloud::from_positions((0..10).map(|i| [i as f32, 0.0, 0.0]).collect());
        let r = resample(&cloud, 25, 7).unwrap();
        assert_eq!(r.len(), 25);
        assert_eq!(r.positions[12][0], up[12] as f32);
    }
}
