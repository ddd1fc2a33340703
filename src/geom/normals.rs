//! Normal estimation: PCA of each point's k nearest neighbours (the normal is the
//! eigenvector of the neighbourhood covariance with the smallest eigenvalue), oriented
//! consistently towards a viewpoint or away from the centroid.

use nalgebra::Matrix3;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use super::GeomError;
use super::kdtree::KdTree;

/// Which of the two opposite PCA normals to keep.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub enum NormalOrientation {
    /// Facing the given point (a camera or scanner position): right for single-view scans.
    Towards([f32; 3]),
    /// Pointing away from the cloud's centroid: right for closed, roughly convex shapes.
    AwayFromCentroid,
    /// As PCA gives them (the sign is arbitrary).
    Unoriented,
}

/// A unit normal per point from the covariance of its `k` nearest neighbours (the point
/// itself included), oriented by `orientation`. A neighbourhood that spans no plane (all
/// neighbours coincident) gets the zero vector.
///
/// # Errors
/// [`GeomError::InvalidParameter`] for `k < 3`; [`GeomError::TooFewPoints`] for fewer than
/// 3 points.
///
/// # Performance
/// One kd-tree, then one k-NN query and a closed-form 3×3 eigen-solve per point, in
/// parallel.
pub fn estimate_normals(
    points: &[[f32; 3]],
    k: usize,
    orientation: NormalOrientation,
) -> Result<Vec<[f32; 3]>, GeomError> {
    if k < 3 {
        return Err(GeomError::InvalidParameter {
            name: "k",
            detail: format!("a plane needs at least 3 neighbours, got {k}"),
        });
    }
    if points.len() < 3 {
        return Err(GeomError::TooFewPoints {
            what: "normal estimation",
            needed: 3,
            got: points.len(),
        });
    }
    let tree = KdTree::new(points);
    let centroid = {
        let mut s = [0.0f64; 3];
        for p in points {
            for c in 0..3 {
                s[c] += f64::from(p[c]);
            }
        }
        s.map(|c| (c / points.len() as f64) as f32)
    };
    Ok(points
        .par_iter()
        .map(|p| {
            let nb = tree.knn(p, k);
            let n = plane_normal(nb.iter().map(|n| points[n.index]));
            let reference = match orientation {
                NormalOrientation::Towards(v) => [v[0] - p[0], v[1] - p[1], v[2] - p[2]],
                NormalOrientation::AwayFromCentroid => {
                    [p[0] - centroid[0], p[1] - centroid[1], p[2] - centroid[2]]
                }
                NormalOrientation::Unoriented => return n,
            };
            if n[0] * reference[0] + n[1] * reference[1] + n[2] * reference[2] < 0.0 {
                n.map(|c| -c)
            } else {
                n
            }
        })
        .collect())
}

/// Unit normal of the best-fit plane of `points` (smallest-eigenvalue eigenvector of their
/// covariance), zero when they do not define a direction.
#[must_use]
pub fn plane_normal(points: impl Iterator<Item = [f32; 3]>) -> [f32; 3] {
    // One pass, relative to the first point (a neighbour, so f64 loses nothing):
    // cov = E[d dᵀ] − E[d] E[d]ᵀ with d = p − first.
    let mut points = points.map(|p| p.map(f64::from));
    let Some(r) = points.next() else {
        return [0.0; 3];
    };
    let (mut n, mut m, mut a) = (1.0f64, [0.0f64; 3], [0.0f64; 6]);
    for p in points {
        let d = [p[0] - r[0], p[1] - r[1], p[2] - r[2]];
        n += 1.0;
        for c in 0..3 {
            m[c] += d[c];
        }
        // Upper triangle: xx, xy, xz, yy, yz, zz.
        a[0] += d[0] * d[0];
        a[1] += d[0] * d[1];
        a[2] += d[0] * d[2];
        a[3] += d[1] * d[1];
        a[4] += d[1] * d[2];
        a[5] += d[2] * d[2];
    }
    let m = m.map(|c| c / n);
    let cov = [
        a[0] / n - m[0] * m[0],
        a[1] / n - m[0] * m[1],
        a[2] / n - m[0] * m[2],
        a[3] / n - m[1] * m[1],
        a[4] / n - m[1] * m[2],
        a[5] / n - m[2] * m[2],
    ];
    smallest_eigenvector(cov).map(|c| c as f32)
}

/// Unit eigenvector of the symmetric matrix `[xx xy xz; xy yy yz; xz yz zz]` for its
/// smallest eigenvalue.
///
/// Closed form (trigonometric eigenvalues, then the eigenvector as the largest cross
/// product of two rows of `A − λI`), ≈ 10× cheaper than nalgebra's iterative
/// `SymmetricEigen`, which is used only when that cross product is ill-conditioned (the
/// two smallest eigenvalues nearly equal: a line-like or isotropic neighbourhood, where
/// the normal is ill-defined anyway).
fn smallest_eigenvector(a: [f64; 6]) -> [f64; 3] {
    let [xx, xy, xz, yy, yz, zz] = a;
    let scale = a.iter().fold(0.0f64, |s, v| s.max(v.abs()));
    if scale == 0.0 || !scale.is_finite() {
        return [0.0; 3];
    }
    let [xx, xy, xz, yy, yz, zz] = [xx, xy, xz, yy, yz, zz].map(|v| v / scale);
    // Smith (1961): eigenvalues of a symmetric 3×3 as q + 2p cos(φ + 2πk/3).
    let q = (xx + yy + zz) / 3.0;
    let off = xy * xy + xz * xz + yz * yz;
    let p2 = (xx - q).powi(2) + (yy - q).powi(2) + (zz - q).powi(2) + 2.0 * off;
    let p = (p2 / 6.0).sqrt();
    if p < 1e-12 {
        // A multiple of the identity: every direction is an eigenvector.
        return [0.0; 3];
    }
    let b = [
        (xx - q) / p,
        xy / p,
        xz / p,
        (yy - q) / p,
        yz / p,
        (zz - q) / p,
    ];
    let det_b = b[0] * (b[3] * b[5] - b[4] * b[4]) - b[1] * (b[1] * b[5] - b[4] * b[2])
        + b[2] * (b[1] * b[4] - b[3] * b[2]);
    let phi = (det_b / 2.0).clamp(-1.0, 1.0).acos() / 3.0;
    let smallest = q + 2.0 * p * (phi + 2.0 * std::f64::consts::FRAC_PI_3).cos();
    let middle = q + 2.0 * p * (phi + 4.0 * std::f64::consts::FRAC_PI_3).cos();
    let rows = [
        [xx - smallest, xy, xz],
        [xy, yy - smallest, yz],
        [xz, yz, zz - smallest],
    ];
    let cross = |u: [f64; 3], v: [f64; 3]| {
        [
            u[1] * v[2] - u[2] * v[1],
            u[2] * v[0] - u[0] * v[2],
            u[0] * v[1] - u[1] * v[0],
        ]
    };
    let best = [
        cross(rows[0], rows[1]),
        cross(rows[0], rows[2]),
        cross(rows[1], rows[2]),
    ]
    .into_iter()
    .map(|c| (c[0] * c[0] + c[1] * c[1] + c[2] * c[2], c))
    .fold((0.0, [0.0; 3]), |a, b| if b.0 > a.0 { b } else { a });
    // The cross product's squared norm is about (λ_mid − λ_min)²(λ_max − λ_min)² in units of
    // the (normalised) matrix: trust it only when the gap is clear.
    if (middle - smallest) > 1e-6 && best.0 > 1e-18 {
        let len = best.0.sqrt();
        return best.1.map(|c| c / len);
    }
    let m = Matrix3::new(xx, xy, xz, xy, yy, yz, xz, yz, zz);
    let eig = m.symmetric_eigen();
    let i = eig.eigenvalues.imin();
    let v = eig.eigenvectors.column(i);
    [v[0], v[1], v[2]]
}

#[cfg(test)]
#[allow(clippy::float_cmp)]
mod tests {
    use super::*;

    fn angle_deg(a: [f32; 3], b: [f64; 3]) -> f64 {
        let d = f64::from(a[0]) * b[0] + f64::from(a[1]) * b[1] + f64::from(a[2]) * b[2];
        d.abs().clamp(0.0, 1.0).acos().to_degrees()
    }

    #[test]
    fn plane_normals_and_eigen_fallback() {
        // A tilted plane z = 0.3x − 0.2y, sampled on a grid.
        let pts: Vec<[f32; 3]> = (0..400)
            .map(|i| {
                let (x, y) = ((i % 20) as f32 * 0.01, (i / 20) as f32 * 0.01);
                [x, y, 0.3 * x - 0.2 * y]
            })
            .collect();
        let n = estimate_normals(&pts, 10, NormalOrientation::Towards([0.0, 0.0, 10.0])).unwrap();
        let truth = {
            let v = [-0.3f64, 0.2, 1.0];
            let l = (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
            v.map(|c| c / l)
        };
        for x in &n {
            assert!(angle_deg(*x, truth) < 0.05, "{x:?}");
            assert!(x[2] > 0.0);
        }
        // Collinear neighbours: the fallback still returns a unit normal ⟂ the line.
        let line = [
            [0.0f32, 0.0, 0.0],
            [1.0, 1.0, 0.0],
            [2.0, 2.0, 0.0],
            [3.0, 3.0, 0.0],
        ];
        let v = plane_normal(line.into_iter());
        assert!(((v[0] * v[0] + v[1] * v[1] + v[2] * v[2]) - 1.0).abs() < 1e-5);
        assert!((v[0] + v[1]).abs() < 1e-5);
        assert_eq!(plane_normal([[1.0f32; 3]; 4].into_iter()), [0.0; 3]);
        assert!(estimate_normals(&pts, 2, NormalOrientation::Unoriented).is_err());
        assert!(estimate_normals(&pts[..2], 8, NormalOrientation::Unoriented).is_err());
    }

    #[test]
    fn closed_form_matches_nalgebra() {
        // Random symmetric positive semi-definite matrices with distinct eigenvalues.
        let mut s = 12345u64;
        let mut next = || {
            s = s
                .wrapping_mul(6_364_136_223_846_793_005)
                .wrapping_add(1_442_695_040_888_963_407);
            (s >> 11) as f64 / (1u64 << 53) as f64 - 0.5
        };
        for _ in 0..200 {
            let g = Matrix3::from_fn(|_, _| next());
            let m = g * g.transpose();
            let a = [
                m[(0, 0)],
                m[(0, 1)],
                m[(0, 2)],
                m[(1, 1)],
                m[(1, 2)],
                m[(2, 2)],
            ];
            let v = smallest_eigenvector(a);
            let eig = m.symmetric_eigen();
            let i = eig.eigenvalues.imin();
            let e = eig.eigenvectors.column(i);
            let d = (v[0] * e[0] + v[1] * e[1] + v[2] * e[2]).abs();
            let mut ev: Vec<f64> = eig.eigenvalues.iter().copied().collect();
            ev.sort_by(f64::total_cmp);
            if ev[1] - ev[0] > 1e-3 {
                assert!(d > 1.0 - 1e-6, "{d} {ev:?}");
            }
        }
    }
}
