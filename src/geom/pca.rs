//! Principal axes of a point cloud: the frames ICP starts from (and a shape's symmetry axis
//! in the tests).

use nalgebra::{Matrix3, SymmetricEigen, Vector3};

use super::GeomError;

/// Centroid, principal axes and variances of a point cloud.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PrincipalFrame {
    /// Mean of the points.
    pub centroid: Vector3<f64>,
    /// Rows are the unit principal axes, by decreasing variance; a right-handed frame
    /// (det +1), so `axes · (p − centroid)` are the frame coordinates of `p`.
    pub axes: Matrix3<f64>,
    /// Variance along each axis (the covariance eigenvalues), decreasing.
    pub variances: [f64; 3],
    /// Root-mean-square distance of the points from the centroid.
    pub rms_radius: f64,
}

impl PrincipalFrame {
    /// PCA of `points` (covariance in f64, `SymmetricEigen`).
    ///
    /// # Errors
    /// [`GeomError::TooFewPoints`] on an empty cloud.
    pub fn of(points: &[[f32; 3]]) -> Result<Self, GeomError> {
        if points.is_empty() {
            return Err(GeomError::TooFewPoints {
                what: "principal axes",
                needed: 1,
                got: 0,
            });
        }
        let n = points.len() as f64;
        let v = |p: &[f32; 3]| Vector3::new(f64::from(p[0]), f64::from(p[1]), f64::from(p[2]));
        let centroid = points.iter().map(v).sum::<Vector3<f64>>() / n;
        let cov = points
            .iter()
            .map(|p| {
                let d = v(p) - centroid;
                d * d.transpose()
            })
            .sum::<Matrix3<f64>>()
            / n;
        let eig = SymmetricEigen::new(cov);
        let mut order = [0usize, 1, 2];
        order.sort_by(|&a, &b| eig.eigenvalues[b].total_cmp(&eig.eigenvalues[a]));
        let col = |i: usize| eig.eigenvectors.column(order[i]).into_owned();
        let (e0, e1) = (col(0), col(1));
        // Third axis from the cross product: right-handed by construction.
        let e2 = e0.cross(&e1);
        let axes = Matrix3::from_rows(&[e0.transpose(), e1.transpose(), e2.transpose()]);
        let variances = order.map(|i| eig.eigenvalues[i].max(0.0));
        Ok(Self {
            centroid,
            axes,
            variances,
            rms_radius: cov.trace().max(0.0).sqrt(),
        })
    }

    /// Whether the cloud is (numerically) on a line or a point: the second variance is
    /// below `rel` times the first (a point: the first is zero too).
    #[must_use]
    pub fn is_collinear(&self, rel: f64) -> bool {
        self.variances[1] <= rel * self.variances[0] || self.variances[0] <= 0.0
    }

    /// Whether the cloud is (numerically) planar: the third variance is below `rel` times
    /// the first.
    #[must_use]
    pub fn is_planar(&self, rel: f64) -> bool {
        self.variances[2] <= rel * self.variances[0]
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn axes_of_an_elongated_box() {
        // 10 × 3 × 1 grid: axes x, y, z in that order, right-handed.
        let mut pts = Vec::new();
        for i in 0..10 {
            for j in 0..4 {
                for k in 0..2 {
                    pts.push([i as f32 * 1.0, j as f32, k as f32 * 0.5]);
                }
            }
        }
        let f = PrincipalFrame::of(&pts).unwrap();
        assert!((f.axes.row(0)[0].abs() - 1.0).abs() < 1e-9);
        assert!((f.axes.row(1)[1].abs() - 1.0).abs() < 1e-9);
        assert!((f.axes.determinant() - 1.0).abs() < 1e-9);
        assert!(f.variances[0] > f.variances[1] && f.variances[1] > f.variances[2]);
        assert!(!f.is_collinear(1e-6) && !f.is_planar(1e-6));
        let line: Vec<[f32; 3]> = (0..5).map(|i| [i as f32, 2.0 * i as f32, 0.0]).collect();
        assert!(PrincipalFrame::of(&line).unwrap().is_collinear(1e-9));
    }
}
