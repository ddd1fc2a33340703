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

    /// How the cloud fails to span 3D, if it does: every point at one place (within
    /// f32 rounding of the centroid, or a micrometre), on one line, or in one plane (a
    /// spread across the axis below 10⁻⁴ of the spread along the first: far under any
    /// scanner's noise on a real object, and above f32 rounding of printed coordinates).
    #[must_use]
    pub fn degeneracy(&self) -> Option<Degeneracy> {
        const REL_VARIANCE: f64 = 1e-8;
        let at_one_place = 1e-6_f64.max(1e-6 * self.centroid.norm());
        if self.rms_radius <= at_one_place {
            Some(Degeneracy::Coincident)
        } else if self.is_collinear(REL_VARIANCE) {
            Some(Degeneracy::Collinear)
        } else if self.is_planar(REL_VARIANCE) {
            Some(Degeneracy::Planar)
        } else {
            None
        }
    }
}

/// How a cloud fails to span 3D ([`PrincipalFrame::degeneracy`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Degeneracy {
    /// Every point at one place.
    Coincident,
    /// Every point on one line.
    Collinear,
    /// Every point in one plane.
    Planar,
}

impl std::fmt::Display for Degeneracy {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Self::Coincident => "all its points coincide",
            Self::Collinear => "all its points lie on one line",
            Self::Planar => "all its points lie in one plane",
        })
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

    #[test]
    fn degeneracy_of_points_lines_planes_and_a_thin_plate() {
        let of = |pts: &[[f32; 3]]| PrincipalFrame::of(pts).unwrap().degeneracy();
        // Far from the origin, as a scan in a robot's base frame may be.
        let at = [0.3_f32, 1.2, -0.7];
        assert_eq!(of(&[at; 50]), Some(Degeneracy::Coincident));
        let line: Vec<[f32; 3]> = (0..50)
            .map(|i| {
                let t = i as f32 * 0.01;
                [at[0] + t, at[1] + 2.0 * t, at[2]]
            })
            .collect();
        assert_eq!(of(&line), Some(Degeneracy::Collinear));
        let grid = |depth: f32| -> Vec<[f32; 3]> {
            (0..400)
                .map(|i| {
                    let (u, v) = ((i % 20) as f32 * 0.005, (i / 20) as f32 * 0.005);
                    // A checkerboard of ±depth: a 10 cm plate `2 depth` thick.
                    let w = if (i + i / 20) % 2 == 0 { depth } else { -depth };
                    [at[0] + u, at[1] + v, at[2] + w]
                })
                .collect()
        };
        assert_eq!(of(&grid(0.0)), Some(Degeneracy::Planar));
        // A millimetre of scanner noise on a 10 cm plate is a shape.
        assert_eq!(of(&grid(0.0005)), None);
    }
}
