//! Hidden Point Removal (Katz, Tal, Basri 2007, "Direct visibility of point sets"): which
//! points of a cloud a camera at `C` sees, without a surface. The paper's stage 1 counts
//! them to choose the rendering viewpoint.
//!
//! In camera-centred coordinates `q = p − C`, each point is spherically flipped about a
//! sphere of radius `R`: `q' = q + 2(R − ‖q‖) q/‖q‖`. A point is visible iff its flip is
//! a vertex of the convex hull of the flipped points and the camera (Katz et al.'s
//! visibility theorem). `R` must exceed every `‖q‖`; larger `R` counts more points
//! visible (in concave regions too), smaller `R` hides more near grazing angles.
//!
//! The convex hull is computed by the exact-predicate quickhull in `hull` (see there for
//! why not parry's).

mod hull;

use std::collections::HashMap;

use foldhash::fast::FixedState;
use serde::{Deserialize, Serialize};

use hull::{HullError, hull_vertices};

/// Default `γ` for [`HprRadius::Gamma`]: `R = max‖p − C‖ · 10^γ`.
///
/// Chosen on ray-cast ground truth (`hpr_gamma_study` in `tests/hpr_depth.rs`: surface
/// samples of 5 real meshes, 8 views each, camera at the fitted distance or 0.5 m). F1 of
/// HPR's visible set against the mesh's own visibility, at the paper's 2048 points:
/// γ = 1: 0.91 / 0.87, γ = 1.5: 0.92 / 0.90, γ = 2: 0.87 / 0.93, γ = 3: 0.59 / 0.84.
/// Denser clouds move the optimum up (20k points: best at γ = 2–3); too large an `R`
/// flattens the flipped set onto a sphere and everything becomes "visible" (γ = 4: found
/// 2.5× the truly visible points). γ = 1.5 is the best or within 0.03 of it for
/// 2048-point clouds; it is also what `Open3D`'s documented `radius = diameter · 100` gives
/// for a camera about 3 diameters away. The viewpoint search uses a smaller one, see
/// [`crate::geom::viewpoint::DEFAULT_VIEWPOINT_GAMMA`].
pub const DEFAULT_GAMMA: f32 = 1.5;

/// The flipping sphere's radius.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub enum HprRadius {
    /// `R = max‖p − C‖ · 10^γ`, γ > 0 (Katz et al.'s parameterisation; scale-free).
    Gamma(f32),
    /// `R` in metres, directly (`Open3D`'s `radius`); must exceed every `‖p − C‖`.
    Radius(f32),
}

impl Default for HprRadius {
    fn default() -> Self {
        Self::Gamma(DEFAULT_GAMMA)
    }
}

/// Why Hidden Point Removal could not run.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum HprError {
    /// The hull needs at least four points.
    #[error("hidden point removal needs at least 4 points, got {got}")]
    TooFewPoints {
        /// How many were given.
        got: usize,
    },
    /// The points do not span 3D.
    #[error("hidden point removal: the points are degenerate ({detail})")]
    Degenerate {
        /// Which degeneracy (coincident, collinear, coplanar).
        detail: String,
    },
    /// A point has a NaN or infinite coordinate, or the camera does.
    #[error("hidden point removal: non-finite coordinate in {what}")]
    NonFinite {
        /// `"point {i}"` or `"the camera position"`.
        what: String,
    },
    /// A point sits exactly at the camera: its direction, hence its flip, is undefined.
    #[error("hidden point removal: point {index} coincides with the camera")]
    PointAtCamera {
        /// The point.
        index: usize,
    },
    /// The radius parameter is out of its domain.
    #[error("hidden point removal: invalid radius ({detail})")]
    InvalidRadius {
        /// What is wrong with it.
        detail: String,
    },
    /// Another parameter (of a caller such as the viewpoint search) is out of its domain.
    #[error("invalid parameter {name}: {detail}")]
    InvalidParameter {
        /// Parameter name.
        name: &'static str,
        /// Why it is invalid.
        detail: String,
    },
}

impl From<HullError> for HprError {
    fn from(e: HullError) -> Self {
        match e {
            HullError::TooFew => Self::TooFewPoints { got: 0 },
            other => Self::Degenerate {
                detail: other.to_string(),
            },
        }
    }
}

/// Indices (ascending) of the points of `points` visible from `camera` by Hidden Point
/// Removal with flipping radius `radius`. Coincident points are all visible or all hidden.
/// For many cameras on one cloud, prepare it once with [`HprCloud`].
///
/// # Errors
/// Fewer than 4 points, points that are all coplanar (or collinear, coincident), a
/// non-finite coordinate, a point at the camera, or a radius that does not exceed the
/// farthest point's distance.
///
/// # Performance
/// One exact-predicate convex hull of N + 1 points, O(N log N) in practice, single
/// threaded: ≈ 0.7 ms for 2048 points, ≈ 50 ms for 100k (`benches/sampling_hpr_depth.rs`;
/// `Open3D`'s qhull-based `hidden_point_removal`: ≈ 2.5 ms and ≈ 300 ms on the same
/// inputs, with the same visible sets).
pub fn hpr(
    points: &[[f32; 3]],
    camera: [f32; 3],
    radius: HprRadius,
) -> Result<Vec<usize>, HprError> {
    HprCloud::new(points)?.visible_from(camera, radius)
}

/// A cloud checked and prepared once for Hidden Point Removal from many cameras (the
/// viewpoint search): finite, at least 4 distinct points spanning 3D, coincident points
/// merged.
#[derive(Debug, Clone)]
pub struct HprCloud {
    /// Distinct positions, f64.
    unique: Vec<[f64; 3]>,
    /// For each input point, its distinct position.
    rep: Vec<u32>,
    /// For each distinct position, its first input point.
    first_of: Vec<usize>,
}

impl HprCloud {
    /// Checks and prepares `points`.
    ///
    /// # Errors
    /// Fewer than 4 points, a non-finite coordinate, or points that do not span 3D.
    pub fn new(points: &[[f32; 3]]) -> Result<Self, HprError> {
        if points.len() < 4 {
            return Err(HprError::TooFewPoints { got: points.len() });
        }
        // Coincident copies would make all but one fall inside the hull: flip each distinct
        // position once and share the verdict (resampled clouds repeat points on purpose).
        let mut index: HashMap<[u32; 3], u32, FixedState> =
            HashMap::with_capacity_and_hasher(points.len(), FixedState::default());
        let mut unique: Vec<[f64; 3]> = Vec::with_capacity(points.len() + 1);
        let mut first_of = Vec::new();
        let mut rep = Vec::with_capacity(points.len());
        for (i, p) in points.iter().enumerate() {
            if !p.iter().all(|x| x.is_finite()) {
                return Err(HprError::NonFinite {
                    what: format!("point {i}"),
                });
            }
            let id = *index.entry(p.map(f32::to_bits)).or_insert_with(|| {
                unique.push(p.map(f64::from));
                first_of.push(i);
                (unique.len() - 1) as u32
            });
            rep.push(id);
        }
        if unique.len() < 4 {
            return Err(HprError::Degenerate {
                detail: format!("only {} distinct points", unique.len()),
            });
        }
        // Katz et al. require the points to span 3D; the flipped set plus the camera could
        // span 3D even for a planar cloud, so check the cloud itself.
        hull::check_spans_3d(&unique)?;
        Ok(Self {
            unique,
            rep,
            first_of,
        })
    }

    /// Number of input points.
    #[must_use]
    pub fn len(&self) -> usize {
        self.rep.len()
    }

    /// Always false: a prepared cloud has at least 4 points.
    #[must_use]
    pub fn is_empty(&self) -> bool {
        self.rep.is_empty()
    }

    /// Indices (ascending) of the input points visible from `camera` (see [`hpr`]).
    ///
    /// # Errors
    /// A non-finite camera, a point at the camera, or a radius that does not exceed the
    /// farthest point's distance.
    pub fn visible_from(
        &self,
        camera: [f32; 3],
        radius: HprRadius,
    ) -> Result<Vec<usize>, HprError> {
        if !camera.iter().all(|c| c.is_finite()) {
            return Err(HprError::NonFinite {
                what: "the camera position".into(),
            });
        }
        let c = camera.map(f64::from);
        let mut q: Vec<[f64; 3]> = Vec::with_capacity(self.unique.len() + 1);
        let mut lens = Vec::with_capacity(self.unique.len());
        let mut max_len = 0.0f64;
        for (u, p) in self.unique.iter().enumerate() {
            let v = [p[0] - c[0], p[1] - c[1], p[2] - c[2]];
            let l = dot(v, v).sqrt();
            if l == 0.0 {
                return Err(HprError::PointAtCamera {
                    index: self.first_of[u],
                });
            }
            max_len = max_len.max(l);
            q.push(v);
            lens.push(l);
        }
        let r = flip_radius(radius, max_len)?;
        // Spherical flipping: q' = q + 2(R − ‖q‖) q/‖q‖ = q (2R/‖q‖ − 1).
        for (v, &l) in q.iter_mut().zip(&lens) {
            let s = 2.0 * r / l - 1.0;
            *v = v.map(|x| x * s);
        }
        q.push([0.0; 3]);
        let camera_index = q.len() - 1;
        let hull = match hull_vertices(&q) {
            Err(HullError::Inconsistent(at)) => joggled_hull(&q, r, at)?,
            other => other?,
        };
        let mut seen = vec![false; camera_index];
        for v in hull {
            if v != camera_index {
                seen[v] = true;
            }
        }
        Ok((0..self.rep.len())
            .filter(|&i| seen[self.rep[i] as usize])
            .collect())
    }
}

/// `R` for `radius`, given the farthest point's distance from the camera.
///
/// # Errors
/// [`HprError::InvalidRadius`] for γ ≤ 0 or non-finite, or `R` not above `max_len`.
pub fn flip_radius(radius: HprRadius, max_len: f64) -> Result<f64, HprError> {
    let r = match radius {
        HprRadius::Gamma(g) => {
            if !(g.is_finite() && g > 0.0) {
                return Err(HprError::InvalidRadius {
                    detail: format!("gamma must be finite and > 0, got {g}"),
                });
            }
            max_len * 10f64.powf(f64::from(g))
        }
        HprRadius::Radius(r) => f64::from(r),
    };
    if !(r.is_finite() && r > max_len) {
        return Err(HprError::InvalidRadius {
            detail: format!(
                "R = {r} m must be finite and exceed the farthest point's distance {max_len} m"
            ),
        });
    }
    Ok(r)
}

/// Guard path of [`hull_vertices`]'s consistency check (never seen in practice): retry on
/// coordinates perturbed by a few ulps of `2R`, as qhull's `QJ` option does.
fn joggled_hull(q: &[[f64; 3]], r: f64, at: usize) -> Result<Vec<usize>, HprError> {
    use rand::{RngExt, SeedableRng};
    let mut last = HullError::Inconsistent(at);
    for attempt in 0..3u64 {
        tracing::warn!(
            point = at,
            attempt,
            "hull inconsistent, retrying on joggled input"
        );
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(attempt);
        let eps = 2.0 * r * 1e-14 * 100f64.powi(attempt as i32);
        let mut j = q.to_vec();
        let last_index = j.len() - 1;
        for v in &mut j[..last_index] {
            for x in v.iter_mut() {
                *x += eps * (rng.random::<f64>() - 0.5);
            }
        }
        match hull_vertices(&j) {
            Ok(v) => return Ok(v),
            Err(e) => last = e,
        }
    }
    Err(last.into())
}

fn dot(a: [f64; 3], b: [f64; 3]) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}
