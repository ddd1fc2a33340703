//! Rotation representations: the continuous 6D form (Zhou et al., CVPR 2019) and axis-angle.
//!
//! The 6D vector is the first two **columns** of the rotation matrix, `[r00 r10 r20 r01 r11
//! r21]`; back to a matrix by Gram–Schmidt: b1 = a1/|a1|, b2 = (a2 − (b1·a2) b1)/|…|,
//! b3 = b1 × b2.

use glam::{Mat3, Quat, Vec3};

/// The 6D representation of a rotation.
#[must_use]
pub fn to_6d(q: Quat) -> [f32; 6] {
    let m = Mat3::from_quat(q);
    [
        m.x_axis.x, m.x_axis.y, m.x_axis.z, m.y_axis.x, m.y_axis.y, m.y_axis.z,
    ]
}

/// The rotation matrix of a 6D vector (its first six values) by Gram–Schmidt. Degenerate
/// input (a zero or parallel pair) falls back to a fixed orthogonal completion, so every
/// input gives a rotation. The one implementation: the hands pose with it and the grasp
/// synthesiser differentiates through it.
///
/// # Panics
/// When `r` has fewer than six values.
#[must_use]
pub fn matrix_from_6d(r: &[f32]) -> Mat3 {
    let a1 = Vec3::new(r[0], r[1], r[2]);
    let a2 = Vec3::new(r[3], r[4], r[5]);
    let b1 = a1.try_normalize().unwrap_or(Vec3::X);
    let b2 = (a2 - b1.dot(a2) * b1)
        .try_normalize()
        .unwrap_or_else(|| b1.any_orthonormal_vector());
    Mat3::from_cols(b1, b2, b1.cross(b2))
}

/// The rotation of a 6D vector ([`matrix_from_6d`]).
#[must_use]
pub fn from_6d(r: &[f32; 6]) -> Quat {
    Quat::from_mat3(&matrix_from_6d(r)).normalize()
}

/// Rotation of an axis-angle vector (angle = length, radians).
#[must_use]
pub fn from_axis_angle(v: Vec3) -> Quat {
    let angle = v.length();
    if angle < 1e-12 {
        return Quat::IDENTITY;
    }
    Quat::from_axis_angle(v / angle, angle)
}

/// Axis-angle vector of a rotation, angle in [0, π].
#[must_use]
pub fn to_axis_angle(q: Quat) -> Vec3 {
    let q = if q.w < 0.0 { -q } else { q };
    let (axis, angle) = q.to_axis_angle();
    axis * angle
}

/// Rodrigues' matrix of an axis-angle vector, in f64 (MANO's skinning runs in f64).
#[must_use]
pub fn rodrigues(v: [f64; 3]) -> [[f64; 3]; 3] {
    let angle = (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
    if angle < 1e-12 {
        return [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]];
    }
    let [x, y, z] = [v[0] / angle, v[1] / angle, v[2] / angle];
    let (s, c) = angle.sin_cos();
    let t = 1.0 - c;
    [
        [t * x * x + c, t * x * y - s * z, t * x * z + s * y],
        [t * x * y + s * z, t * y * y + c, t * y * z - s * x],
        [t * x * z - s * y, t * y * z + s * x, t * z * z + c],
    ]
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{RngExt, SeedableRng};

    #[test]
    fn six_d_round_trips_random_rotations() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        for _ in 0..200 {
            let axis = Vec3::new(
                rng.random_range(-1.0..1.0),
                rng.random_range(-1.0..1.0),
                rng.random_range(-1.0..1.0),
            );
            let q = Quat::from_axis_angle(axis.normalize(), rng.random_range(-3.1..3.1));
            let back = from_6d(&to_6d(q));
            assert!(q.dot(back).abs() > 1.0 - 1e-5, "{q:?} vs {back:?}");
        }
    }

    #[test]
    fn six_d_gram_schmidt_orthonormalises_noisy_input() {
        // Scaled and skewed columns of the identity still give the identity.
        let q = from_6d(&[2.0, 0.0, 0.0, 0.3, 5.0, 0.0]);
        assert!(q.dot(Quat::IDENTITY).abs() > 1.0 - 1e-6);
        // Degenerate input still gives a unit rotation.
        assert!((from_6d(&[0.0; 6]).length() - 1.0).abs() < 1e-6);
    }

    #[test]
    fn axis_angle_and_rodrigues_agree() {
        let v = Vec3::new(0.3, -0.8, 0.5);
        let q = from_axis_angle(v);
        assert!((to_axis_angle(q) - v).length() < 1e-5);
        let r = rodrigues([0.3, -0.8, 0.5]);
        let m = Mat3::from_quat(q);
        for (i, row) in r.iter().enumerate() {
            for (j, &x) in row.iter().enumerate() {
                assert!((m.col(j)[i] - x as f32).abs() < 1e-5);
            }
        }
    }
}
