//! Closed-form similarity between corresponding point sets (Umeyama 1991, "Least-squares
//! estimation of transformation parameters between two point patterns", IEEE TPAMI 13(4)):
//! the scale `s`, rotation `R` and translation `t` minimising
//! `Σ w_i ‖dst_i − (s R src_i + t)‖²`. The solver of every ICP iteration (Eq. 1).
//!
//! Everything is accumulated and solved in f64: the clouds are f32, but the cross-covariance
//! of 10⁵ pairs summed in f32 loses the digits that the rotation is made of.

use nalgebra::{Matrix3, Vector3};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use super::GeomError;

/// A similarity transform `x ↦ s R x + t` (uniform scale, proper rotation, translation).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Similarity {
    /// Uniform scale `s > 0`.
    pub scale: f64,
    /// Rotation `R`, row-major (`rotation[i][j]` is row `i`, column `j`); det +1.
    pub rotation: [[f64; 3]; 3],
    /// Translation `t`, applied after scale and rotation.
    pub translation: [f64; 3],
}

impl Default for Similarity {
    fn default() -> Self {
        Self::IDENTITY
    }
}

impl Similarity {
    /// The identity.
    pub const IDENTITY: Self = Self {
        scale: 1.0,
        rotation: [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]],
        translation: [0.0; 3],
    };

    /// Builds a similarity from nalgebra parts (`r` is taken as given: pass a rotation).
    #[must_use]
    pub fn from_parts(scale: f64, r: &Matrix3<f64>, t: &Vector3<f64>) -> Self {
        Self {
            scale,
            rotation: [
                [r[(0, 0)], r[(0, 1)], r[(0, 2)]],
                [r[(1, 0)], r[(1, 1)], r[(1, 2)]],
                [r[(2, 0)], r[(2, 1)], r[(2, 2)]],
            ],
            translation: [t.x, t.y, t.z],
        }
    }

    /// A pure translation.
    #[must_use]
    pub fn translation(t: [f64; 3]) -> Self {
        Self {
            translation: t,
            ..Self::IDENTITY
        }
    }

    /// The rotation as an nalgebra matrix.
    #[must_use]
    pub fn rotation_matrix(&self) -> Matrix3<f64> {
        let r = &self.rotation;
        Matrix3::new(
            r[0][0], r[0][1], r[0][2], r[1][0], r[1][1], r[1][2], r[2][0], r[2][1], r[2][2],
        )
    }

    /// The translation as an nalgebra vector.
    #[must_use]
    pub fn translation_vector(&self) -> Vector3<f64> {
        Vector3::from(self.translation)
    }

    /// `s R p + t` in f64.
    #[must_use]
    #[inline]
    pub fn apply_f64(&self, p: [f64; 3]) -> [f64; 3] {
        let (r, s, t) = (&self.rotation, self.scale, &self.translation);
        let row = |i: usize| s * (r[i][0] * p[0] + r[i][1] * p[1] + r[i][2] * p[2]) + t[i];
        [row(0), row(1), row(2)]
    }

    /// `s R p + t` for an f32 point (computed in f64, rounded once).
    #[must_use]
    #[inline]
    pub fn apply(&self, p: [f32; 3]) -> [f32; 3] {
        self.apply_f64(p.map(f64::from)).map(|x| x as f32)
    }

    /// The transform applied to every point (in parallel).
    #[must_use]
    pub fn apply_all(&self, points: &[[f32; 3]]) -> Vec<[f32; 3]> {
        points.par_iter().map(|&p| self.apply(p)).collect()
    }

    /// `self ∘ other`: applies `other` first, then `self`.
    #[must_use]
    pub fn compose(&self, other: &Self) -> Self {
        let r = self.rotation_matrix() * other.rotation_matrix();
        let t = self.scale * (self.rotation_matrix() * other.translation_vector())
            + self.translation_vector();
        Self::from_parts(self.scale * other.scale, &r, &t)
    }

    /// The inverse `x ↦ Rᵀ (x − t) / s`.
    ///
    /// The scale must be non-zero (every similarity this crate produces has `s > 0`).
    #[must_use]
    pub fn inverse(&self) -> Self {
        let rt = self.rotation_matrix().transpose();
        let inv_s = 1.0 / self.scale;
        let t = -(rt * self.translation_vector()) * inv_s;
        Self::from_parts(inv_s, &rt, &t)
    }

    /// Angle of the rotation in radians, in `[0, π]`.
    #[must_use]
    pub fn rotation_angle(&self) -> f64 {
        let tr = self.rotation_matrix().trace();
        ((tr - 1.0) / 2.0).clamp(-1.0, 1.0).acos()
    }

    /// Row-major homogeneous 4×4 matrix `[[sR, t], [0, 1]]` (`Open3D`'s `transformation`).
    #[must_use]
    pub fn to_matrix4(&self) -> [[f64; 4]; 4] {
        let r = &self.rotation;
        let s = self.scale;
        let t = &self.translation;
        [
            [s * r[0][0], s * r[0][1], s * r[0][2], t[0]],
            [s * r[1][0], s * r[1][1], s * r[1][2], t[1]],
            [s * r[2][0], s * r[2][1], s * r[2][2], t[2]],
            [0.0, 0.0, 0.0, 1.0],
        ]
    }
}

/// Weighted first and second moments of point pairs `(src_i, dst_i)`, enough for the
/// closed form. Accumulated in one pass (and merged across threads), so ICP never copies
/// its correspondences; callers keep coordinates near the origin (ICP centres both clouds)
/// so that the one-pass covariance does not cancel digits.
///
/// Plain arrays rather than nalgebra types: this is the inner loop of every ICP iteration,
/// and generic nalgebra code is compiled at the crate's own (low, in dev) optimisation level.
#[derive(Debug, Clone, Copy, Default)]
pub(crate) struct PairMoments {
    /// Σ w.
    weight: f64,
    /// Number of pairs with w > 0.
    count: usize,
    /// Σ w src.
    sum_src: [f64; 3],
    /// Σ w dst.
    sum_dst: [f64; 3],
    /// Σ w dst srcᵀ, row-major (`cross[i][j] = Σ w dst_i src_j`).
    cross: [[f64; 3]; 3],
    /// Σ w ‖src‖².
    sq_src: f64,
}

impl PairMoments {
    /// Adds one pair with weight `w`.
    #[inline]
    pub(crate) fn add(&mut self, src: [f64; 3], dst: [f64; 3], w: f64) {
        if w <= 0.0 {
            return;
        }
        self.weight += w;
        self.count += 1;
        let ws = [w * src[0], w * src[1], w * src[2]];
        for i in 0..3 {
            self.sum_src[i] += ws[i];
            self.sum_dst[i] += w * dst[i];
            for (c, wsj) in self.cross[i].iter_mut().zip(ws) {
                *c += dst[i] * wsj;
            }
        }
        self.sq_src += ws[0] * src[0] + ws[1] * src[1] + ws[2] * src[2];
    }

    /// Sum of two accumulations (for rayon's `reduce`).
    pub(crate) fn merge(mut self, other: &Self) -> Self {
        self.weight += other.weight;
        self.count += other.count;
        for i in 0..3 {
            self.sum_src[i] += other.sum_src[i];
            self.sum_dst[i] += other.sum_dst[i];
            for j in 0..3 {
                self.cross[i][j] += other.cross[i][j];
            }
        }
        self.sq_src += other.sq_src;
        self
    }

    /// The minimiser of `Σ w ‖dst − (s R src + t)‖²` (`s = 1` unless `with_scale`).
    ///
    /// Umeyama's Eqs. 34–42: with weighted means `μ_s, μ_d`, source variance `σ²` and
    /// cross-covariance `Σ = U D Vᵀ`, `R = U S Vᵀ` with `S = diag(1, 1, sign(det U det V))`
    /// (the reflection fix), `s = tr(D S) / σ²`, `t = μ_d − s R μ_s`.
    pub(crate) fn solve(&self, with_scale: bool) -> Result<Similarity, GeomError> {
        const WHAT: &str = "umeyama";
        if self.count < 3 {
            return Err(GeomError::TooFewPoints {
                what: WHAT,
                needed: 3,
                got: self.count,
            });
        }
        let w = self.weight;
        let mu_s = Vector3::from(self.sum_src) / w;
        let mu_d = Vector3::from(self.sum_dst) / w;
        let var_s = (self.sq_src / w - mu_s.norm_squared()).max(0.0);
        let c = &self.cross;
        let cross = Matrix3::new(
            c[0][0], c[0][1], c[0][2], c[1][0], c[1][1], c[1][2], c[2][0], c[2][1], c[2][2],
        );
        let cov = cross / w - mu_d * mu_s.transpose();
        // Relative to the spread of the source: a cloud 1 µm across is still fine.
        if !var_s.is_finite() || var_s <= 0.0 {
            return Err(GeomError::Degenerate {
                what: WHAT,
                detail: "the source points coincide (zero variance)".into(),
            });
        }
        let svd = cov.svd(true, true);
        let (Some(u), Some(v_t)) = (svd.u, svd.v_t) else {
            return Err(GeomError::Degenerate {
                what: WHAT,
                detail: "SVD of the cross-covariance failed".into(),
            });
        };
        let mut d = svd.singular_values;
        // nalgebra does not sort singular values; the reflection fix flips the smallest.
        let mut order = [0usize, 1, 2];
        order.sort_by(|&a, &b| d[b].total_cmp(&d[a]));
        let (d_max, d_mid) = (d[order[0]], d[order[1]]);
        // Rank < 2 (collinear pairs): the rotation about the line is undetermined.
        if d_mid.is_nan() || d_mid <= 1e-12 * d_max {
            return Err(GeomError::Degenerate {
                what: WHAT,
                detail: "the correspondences are collinear (cross-covariance rank < 2)".into(),
            });
        }
        let mut s_diag = Vector3::new(1.0, 1.0, 1.0);
        if u.determinant() * v_t.determinant() < 0.0 {
            s_diag[order[2]] = -1.0;
        }
        let r = u * Matrix3::from_diagonal(&s_diag) * v_t;
        d.component_mul_assign(&s_diag);
        let scale = if with_scale { d.sum() / var_s } else { 1.0 };
        if !scale.is_finite() || scale <= 0.0 {
            return Err(GeomError::Degenerate {
                what: WHAT,
                detail: format!("estimated scale {scale} is not positive"),
            });
        }
        let t = mu_d - scale * (r * mu_s);
        Ok(Similarity::from_parts(scale, &r, &t))
    }
}

/// The similarity `x ↦ s R x + t` minimising `Σ w_i ‖dst_i − (s R src_i + t)‖²`
/// (Umeyama 1991); `s = 1` unless `with_scale`. `R` is always a proper rotation (det +1).
///
/// # Arguments
/// * `src`, `dst` — corresponding points (same length).
/// * `weights` — optional non-negative weight per pair (all 1 when `None`).
/// * `with_scale` — estimate the uniform scale, else a rigid transform.
///
/// # Errors
/// [`GeomError::InvalidParameter`] for mismatched lengths or negative / non-finite weights;
/// [`GeomError::TooFewPoints`] for fewer than 3 pairs with positive weight;
/// [`GeomError::Degenerate`] when the source points coincide or all pairs are collinear.
///
/// # Example
/// ```
/// use tosc::geom::umeyama::{umeyama, Similarity};
/// let src = [[0.0f32, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]];
/// let dst: Vec<[f32; 3]> = src.iter().map(|p| [2.0 * p[0] + 1.0, 2.0 * p[1], 2.0 * p[2]]).collect();
/// let t = umeyama(&src, &dst, None, true).unwrap();
/// assert!((t.scale - 2.0).abs() < 1e-9 && (t.translation[0] - 1.0).abs() < 1e-9);
/// ```
pub fn umeyama(
    src: &[[f32; 3]],
    dst: &[[f32; 3]],
    weights: Option<&[f32]>,
    with_scale: bool,
) -> Result<Similarity, GeomError> {
    if src.len() != dst.len() {
        return Err(GeomError::InvalidParameter {
            name: "dst",
            detail: format!("{} source points but {} targets", src.len(), dst.len()),
        });
    }
    if let Some(w) = weights {
        if w.len() != src.len() {
            return Err(GeomError::InvalidParameter {
                name: "weights",
                detail: format!("{} weights for {} pairs", w.len(), src.len()),
            });
        }
        if let Some(bad) = w.iter().find(|w| !(w.is_finite() && **w >= 0.0)) {
            return Err(GeomError::InvalidParameter {
                name: "weights",
                detail: format!("weights must be finite and non-negative, got {bad}"),
            });
        }
    }
    // Centre on the unweighted centroids first so the one-pass moments stay exact for
    // clouds far from the origin.
    let centroid = |pts: &[[f32; 3]]| -> [f64; 3] {
        let n = pts.len().max(1) as f64;
        let mut c = [0.0; 3];
        for p in pts {
            for k in 0..3 {
                c[k] += f64::from(p[k]);
            }
        }
        c.map(|x| x / n)
    };
    let (cs, cd) = (centroid(src), centroid(dst));
    let sub = |p: &[f32; 3], c: &[f64; 3]| -> [f64; 3] {
        std::array::from_fn(|k| f64::from(p[k]) - c[k])
    };
    let mut m = PairMoments::default();
    for (i, (s, d)) in src.iter().zip(dst).enumerate() {
        let w = weights.map_or(1.0, |w| f64::from(w[i]));
        m.add(sub(s, &cs), sub(d, &cd), w);
    }
    let local = m.solve(with_scale)?;
    // x ↦ local(x − cs) + cd.
    Ok(Similarity::translation(cd)
        .compose(&local)
        .compose(&Similarity::translation(cs.map(|x| -x))))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn rot(axis: Vector3<f64>, angle: f64) -> Matrix3<f64> {
        *nalgebra::Rotation3::from_axis_angle(&nalgebra::Unit::new_normalize(axis), angle).matrix()
    }

    #[test]
    fn recovers_exact_similarity_including_half_turns() {
        let src: Vec<[f32; 3]> = (0..40)
            .map(|i| {
                let t = i as f32 * 0.61;
                [
                    t.sin(),
                    (1.7 * t).cos() * 0.5,
                    (0.3 * t).sin() * 0.2 + 0.01 * t,
                ]
            })
            .collect();
        for angle in [0.0, 0.4, 2.0, std::f64::consts::PI] {
            let truth = Similarity::from_parts(
                1.7,
                &rot(Vector3::new(0.3, -1.0, 0.5), angle),
                &Vector3::new(0.2, -3.0, 1.0),
            );
            let dst = truth.apply_all(&src);
            let est = umeyama(&src, &dst, None, true).unwrap();
            assert!((est.scale - 1.7).abs() < 1e-5, "{est:?}");
            let dr = est.rotation_matrix() - truth.rotation_matrix();
            assert!(dr.norm() < 1e-5, "angle {angle}: {dr}");
            assert!((est.translation_vector() - truth.translation_vector()).norm() < 1e-5);
            assert!((est.rotation_matrix().determinant() - 1.0).abs() < 1e-9);
        }
    }

    #[test]
    fn reflection_is_fixed_and_weights_matter() {
        // dst is a mirror image: the best proper rotation, never det −1.
        let src = [
            [1.0f32, 0.0, 0.0],
            [0.0, 1.0, 0.0],
            [0.0, 0.0, 1.0],
            [1.0, 1.0, 1.0],
        ];
        let dst: Vec<[f32; 3]> = src.iter().map(|p| [-p[0], p[1], p[2]]).collect();
        let est = umeyama(&src, &dst, None, false).unwrap();
        assert!((est.rotation_matrix().determinant() - 1.0).abs() < 1e-9);
        // Zero weight on an outlier: exact fit on the rest.
        let mut dst2 = src.to_vec();
        dst2.push([100.0, 0.0, 0.0]);
        let mut src2 = src.to_vec();
        src2.push([0.5, 0.5, 0.0]);
        let est = umeyama(&src2, &dst2, Some(&[1.0, 1.0, 1.0, 1.0, 0.0]), true).unwrap();
        assert!((est.scale - 1.0).abs() < 1e-6 && est.rotation_angle() < 1e-6);
    }

    #[test]
    fn compose_inverse_roundtrip() {
        let a = Similarity::from_parts(0.7, &rot(Vector3::x(), 1.0), &Vector3::new(1.0, 2.0, 3.0));
        let b = Similarity::from_parts(2.0, &rot(Vector3::y(), -0.5), &Vector3::new(0.0, 1.0, 0.0));
        let p = [0.3, -0.2, 0.9];
        let ab = a.compose(&b).apply_f64(p);
        let seq = a.apply_f64(b.apply_f64(p));
        let back = a.inverse().apply_f64(a.apply_f64(p));
        for k in 0..3 {
            assert!((ab[k] - seq[k]).abs() < 1e-12);
            assert!((back[k] - p[k]).abs() < 1e-12);
        }
        let json = serde_json::to_string(&a).unwrap();
        assert_eq!(serde_json::from_str::<Similarity>(&json).unwrap(), a);
    }

    #[test]
    fn degenerate_inputs() {
        let p = [[0.0f32; 3]; 2];
        assert!(matches!(
            umeyama(&p, &p, None, true),
            Err(GeomError::TooFewPoints { .. })
        ));
        let same = [[1.0f32, 2.0, 3.0]; 5];
        assert!(matches!(
            umeyama(&same, &same, None, true),
            Err(GeomError::Degenerate { .. })
        ));
        let line: Vec<[f32; 3]> = (0..5).map(|i| [i as f32, 0.0, 0.0]).collect();
        assert!(matches!(
            umeyama(&line, &line, None, true),
            Err(GeomError::Degenerate { .. })
        ));
        assert!(matches!(
            umeyama(&line, &line[..4], None, true),
            Err(GeomError::InvalidParameter { .. })
        ));
        assert!(matches!(
            umeyama(&line, &line, Some(&[1.0, -1.0, 1.0, 1.0, 1.0]), true),
            Err(GeomError::InvalidParameter { .. })
        ));
    }
}
