//! Voxel down-sampling: one point per occupied cubic voxel, at the centroid of the points
//! in it.

use std::collections::HashMap;

use foldhash::fast::FixedState;

use crate::cloud::{Attribute, PointCloud};
use crate::geom::GeomError;

/// Voxel indices are packed into 21 bits per axis.
const AXIS_BITS: u32 = 21;

/// One point per occupied voxel of edge `voxel_size` (grid anchored at the cloud's minimum
/// corner), at the centroid of the voxel's points. Attributes are merged per voxel:
/// normals averaged and renormalised (zero if they cancel), colours and scalars averaged,
/// labels by majority (ties → the smaller label), masks by "any".
///
/// Output order is deterministic: voxels in the order of their first point in the input.
///
/// # Errors
/// [`GeomError::InvalidParameter`] for a non-positive or non-finite `voxel_size`, one so
/// small that the cloud spans more than 2²¹ voxels on an axis, non-finite positions, or
/// attributes whose length differs from the number of points.
pub fn voxel_downsample(cloud: &PointCloud, voxel_size: f32) -> Result<PointCloud, GeomError> {
    check_lengths(cloud)?;
    let (of, count) = voxel_of(&cloud.positions, voxel_size)?;
    let nv = count.len();
    // Per-voxel sums, accumulated in f64 in input order (deterministic).
    let sum3 = |values: &[[f32; 3]]| {
        let mut s = vec![[0.0f64; 3]; nv];
        for (&v, p) in of.iter().zip(values) {
            for k in 0..3 {
                s[v as usize][k] += f64::from(p[k]);
            }
        }
        s
    };
    let positions = sum3(&cloud.positions)
        .iter()
        .zip(&count)
        .map(|(s, &c)| s.map(|x| (x / f64::from(c)) as f32))
        .collect();
    let normals = cloud.normals.as_ref().map(|n| {
        sum3(n)
            .iter()
            .map(|s| {
                let len = (s[0] * s[0] + s[1] * s[1] + s[2] * s[2]).sqrt();
                if len > 0.0 {
                    s.map(|c| (c / len) as f32)
                } else {
                    [0.0; 3]
                }
            })
            .collect()
    });
    let colors = cloud.colors.as_ref().map(|c| {
        sum3(&c.iter().map(|c| c.map(f32::from)).collect::<Vec<_>>())
            .iter()
            .zip(&count)
            .map(|(s, &n)| s.map(|x| (x / f64::from(n)).round().clamp(0.0, 255.0) as u8))
            .collect()
    });
    let attributes = cloud
        .attributes
        .iter()
        .map(|(name, a)| {
            let merged = match a {
                Attribute::Scalar(values) => {
                    let mut s = vec![0.0f64; nv];
                    for (&v, &x) in of.iter().zip(values) {
                        s[v as usize] += f64::from(x);
                    }
                    Attribute::Scalar(
                        s.iter()
                            .zip(&count)
                            .map(|(s, &c)| (s / f64::from(c)) as f32)
                            .collect(),
                    )
                }
                Attribute::Label { values, names } => Attribute::Label {
                    values: majority(&of, values, nv),
                    names: names.clone(),
                },
                Attribute::Mask(m) => {
                    let mut any = vec![false; nv];
                    for (&v, &x) in of.iter().zip(m) {
                        any[v as usize] |= x;
                    }
                    Attribute::Mask(any)
                }
            };
            (name.clone(), merged)
        })
        .collect();
    Ok(PointCloud {
        positions,
        normals,
        colors,
        attributes,
    })
}

/// The voxel of each point (voxels numbered in order of their first point) and the number
/// of points per voxel.
fn voxel_of(points: &[[f32; 3]], voxel_size: f32) -> Result<(Vec<u32>, Vec<u32>), GeomError> {
    voxel_of_with(points, voxel_size, (4 * points.len() as u64).max(1 << 16))
}

/// [`voxel_of`] with a dense grid when the bounds span at most `dense_cells` cells, a hash
/// map otherwise.
fn voxel_of_with(
    points: &[[f32; 3]],
    voxel_size: f32,
    dense_cells: u64,
) -> Result<(Vec<u32>, Vec<u32>), GeomError> {
    if !(voxel_size.is_finite() && voxel_size > 0.0) {
        return Err(GeomError::InvalidParameter {
            name: "voxel_size",
            detail: format!("must be finite and > 0, got {voxel_size}"),
        });
    }
    if let Some(i) = points.iter().position(|p| !p.iter().all(|c| c.is_finite())) {
        return Err(GeomError::InvalidParameter {
            name: "cloud",
            detail: format!("point {i} has a NaN or infinite coordinate"),
        });
    }
    let Some(bounds) = crate::cloud::Bounds::of(points) else {
        return Ok((Vec::new(), Vec::new()));
    };
    let inv = 1.0 / f64::from(voxel_size);
    let cells = bounds.extent().map(|e| (f64::from(e) * inv).floor());
    if cells.iter().any(|&c| c >= f64::from(1u32 << AXIS_BITS)) {
        return Err(GeomError::InvalidParameter {
            name: "voxel_size",
            detail: format!(
                "{voxel_size} m is too small: the cloud spans {cells:?} voxels, at most 2^21 per axis"
            ),
        });
    }
    let min = bounds.min.map(f64::from);
    // Cell coordinates are ≥ 0, so truncation is the floor (and needs no libm call); a
    // point on a voxel face belongs to the upper voxel (half-open cells).
    let cell = |p: &[f32; 3]| {
        let mut c = [0u64; 3];
        for k in 0..3 {
            c[k] = ((f64::from(p[k]) - min[k]) * inv) as u64;
        }
        c
    };
    let dims = cells.map(|c| c as u64 + 1);
    let n_cells = dims[0] * dims[1] * dims[2];
    let mut count: Vec<u32> = Vec::new();
    let new_voxel = |count: &mut Vec<u32>| {
        count.push(0);
        (count.len() - 1) as u32
    };
    let of: Vec<u32> = if n_cells <= dense_cells {
        // Few cells (the usual case: an object at a few mm): a dense grid of voxel ids.
        let mut grid = vec![u32::MAX; n_cells as usize];
        points
            .iter()
            .map(|p| {
                let [x, y, z] = cell(p);
                let g = &mut grid[((x * dims[1] + y) * dims[2] + z) as usize];
                if *g == u32::MAX {
                    *g = new_voxel(&mut count);
                }
                count[*g as usize] += 1;
                *g
            })
            .collect()
    } else {
        let mut index: HashMap<u64, u32, FixedState> =
            HashMap::with_capacity_and_hasher(points.len() / 4, FixedState::default());
        points
            .iter()
            .map(|p| {
                let [x, y, z] = cell(p);
                // In [0, 2^21) per axis by the extent check.
                let key = (x << (2 * AXIS_BITS)) | (y << AXIS_BITS) | z;
                let v = *index.entry(key).or_insert_with(|| new_voxel(&mut count));
                count[v as usize] += 1;
                v
            })
            .collect()
    };
    Ok((of, count))
}

fn check_lengths(cloud: &PointCloud) -> Result<(), GeomError> {
    let n = cloud.len();
    let bad = |what: String, len: usize| GeomError::InvalidParameter {
        name: "cloud",
        detail: format!("{what} has {len} values for {n} points"),
    };
    if let Some(v) = &cloud.normals
        && v.len() != n
    {
        return Err(bad("normals".into(), v.len()));
    }
    if let Some(v) = &cloud.colors
        && v.len() != n
    {
        return Err(bad("colors".into(), v.len()));
    }
    for (name, a) in &cloud.attributes {
        if a.len() != n {
            return Err(bad(format!("attribute {name:?}"), a.len()));
        }
    }
    Ok(())
}

/// Per voxel, the most frequent label, the smallest among equally frequent ones.
fn majority(of: &[u32], values: &[u32], nv: usize) -> Vec<u32> {
    let mut pairs: Vec<(u32, u32)> = of.iter().copied().zip(values.iter().copied()).collect();
    pairs.sort_unstable();
    let mut best = vec![(0u32, 0usize); nv];
    for run in pairs.chunk_by(|a, b| a == b) {
        let (v, label) = run[0];
        // Runs come in ascending label order, so `>` keeps the smallest on ties.
        if run.len() > best[v as usize].1 {
            best[v as usize] = (label, run.len());
        }
    }
    best.into_iter().map(|(l, _)| l).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn merges_attributes_per_voxel() {
        let mut cloud = PointCloud::from_positions(vec![
            [0.01, 0.01, 0.01],
            [0.45, 0.45, 0.45],
            [0.03, 0.05, 0.07],
            [0.09, 0.02, 0.0],
            [0.42, 0.43, 0.48],
        ]);
        cloud.normals = Some(vec![
            [0.0, 0.0, 1.0],
            [1.0, 0.0, 0.0],
            [0.0, 0.0, 1.0],
            [0.0, 1.0, 0.0],
            [1.0, 0.0, 0.0],
        ]);
        cloud.attributes.insert(
            "part".into(),
            Attribute::Label {
                values: vec![2, 1, 3, 3, 0],
                names: vec![],
            },
        );
        cloud.attributes.insert(
            "task".into(),
            Attribute::Mask(vec![false, false, true, false, false]),
        );
        cloud
            .attributes
            .insert("s".into(), Attribute::Scalar(vec![1.0, 2.0, 2.0, 3.0, 4.0]));
        let out = voxel_downsample(&cloud, 0.1).unwrap();
        assert_eq!(out.len(), 2);
        // First voxel: points 0, 2, 3, in first-appearance order.
        let p = out.positions[0];
        assert!((p[0] - 0.13 / 3.0).abs() < 1e-6 && (p[1] - 0.08 / 3.0).abs() < 1e-6);
        let n = out.normals.as_ref().unwrap()[0];
        assert!((n[2] - 2.0 / 5f32.sqrt()).abs() < 1e-6 && (n[1] - 1.0 / 5f32.sqrt()).abs() < 1e-6);
        assert_eq!(out.labels("part").unwrap().0, &[3, 0]);
        assert_eq!(out.mask("task").unwrap(), &[true, false]);
        assert_eq!(out.attributes["s"], Attribute::Scalar(vec![2.0, 3.0]));
        assert!(voxel_downsample(&cloud, 0.0).is_err());
        // Dense grid and hash map agree.
        let pts: Vec<[f32; 3]> = (0..5000)
            .map(|i| {
                let t = i as f32 * 0.37;
                [t.sin(), (t * 1.3).cos(), (t * 0.7).sin() * 0.5]
            })
            .collect();
        for size in [0.05, 0.2] {
            assert_eq!(
                voxel_of_with(&pts, size, 0).unwrap(),
                voxel_of_with(&pts, size, u64::MAX).unwrap()
            );
        }
        assert!(voxel_downsample(&cloud, 1e-9).is_err());
        assert!(
            voxel_downsample(&PointCloud::default(), 0.1)
                .unwrap()
                .is_empty()
        );
    }
}
