//! The paper's stage 1: the viewpoint from which the partial cloud is rendered to a depth
//! image is the one that sees the most points under Hidden Point Removal (§TOSC candidate
//! generation, after Katz et al. 2007), searched over a Fibonacci sphere of directions
//! around the cloud's centroid.

use glam::Vec3;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use super::camera::{Camera, Intrinsics};
use super::hpr::{HprCloud, HprError, HprRadius};

/// Default number of candidate directions: ≈ 18° between neighbours, fine enough that the
/// count changes little between neighbouring directions on the paper's 2048-point clouds,
/// and ≈ 60 ms on 2 cores.
pub const DEFAULT_DIRECTIONS: usize = 128;

/// Default `γ` of the search's Hidden Point Removal (`R = max‖p − C‖ · 10^γ`): smaller than
/// [`crate::geom::hpr::DEFAULT_GAMMA`] on purpose.
///
/// A single-view partial cloud is an open shell, and an open shell is genuinely visible
/// from behind too (one sees its inside). With a large `R`, HPR counts nearly every point
/// from both sides and the maximum lands on the back as often as on the front
/// (`viewpoint_gamma_study` in `tests/hpr_depth.rs`: ray-cast scans of 5 real meshes from
/// 6 directions, resampled to 2048 points, 128 directions: median error 113° at γ = 2).
/// A small `R` makes HPR conservative — points seen at grazing angles or on the concave
/// side drop out — so the count peaks where the surface faces the camera squarely, which
/// is the scanner's side and the view whose depth image looks like a real one: median
/// 16°, worst 48° at γ = 0.5 (γ ≤ 0.5 all behave alike; outliers past 150° start at
/// γ = 0.75).
pub const DEFAULT_VIEWPOINT_GAMMA: f32 = 0.5;

/// Fraction of the image's half-extent (the narrower one) that the cloud's bounding sphere
/// fills when the distance is fitted.
pub const FIT_MARGIN: f32 = 0.9;

/// Parameters of [`best_viewpoint`].
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ViewpointParams {
    /// Number of candidate directions M (Fibonacci sphere).
    pub directions: usize,
    /// Camera distance from the centroid, metres; `None` fits the cloud in `intrinsics`
    /// (see [`fit_distance`]).
    pub distance: Option<f32>,
    /// The camera the depth image will be rendered with (for the fitted distance).
    pub intrinsics: Intrinsics,
    /// HPR flipping radius (default γ = [`DEFAULT_VIEWPOINT_GAMMA`]).
    pub hpr: HprRadius,
}

impl Default for ViewpointParams {
    fn default() -> Self {
        Self {
            directions: DEFAULT_DIRECTIONS,
            distance: None,
            intrinsics: Intrinsics::default(),
            hpr: HprRadius::Gamma(DEFAULT_VIEWPOINT_GAMMA),
        }
    }
}

/// The chosen viewpoint and the whole search.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Viewpoint {
    /// Camera centre, world.
    pub camera_pos: [f32; 3],
    /// Unit direction from the centroid to the camera (the camera looks along its negative).
    pub direction: [f32; 3],
    /// The cloud's centroid, which the camera looks at.
    pub target: [f32; 3],
    /// Camera distance from the centroid, metres.
    pub distance: f32,
    /// Indices (ascending) of the points HPR finds visible from `camera_pos`.
    pub visible: Vec<usize>,
    /// Every candidate direction (centroid → camera) with its visible-point count, in
    /// Fibonacci order: the visibility over the sphere.
    pub scores: Vec<([f32; 3], usize)>,
}

impl Viewpoint {
    /// The camera at `camera_pos` looking at `target` (world up +y) with `intrinsics`.
    #[must_use]
    pub fn camera(&self, intrinsics: Intrinsics) -> Camera {
        Camera::looking_at(intrinsics, self.camera_pos, self.target)
    }
}

/// `m` unit directions spread evenly over the sphere (Fibonacci / golden-angle spiral:
/// `z = 1 − (2i + 1)/m`, azimuth `i · π(3 − √5)`), deterministic.
#[must_use]
pub fn fibonacci_sphere(m: usize) -> Vec<[f32; 3]> {
    let golden = std::f64::consts::PI * (3.0 - 5f64.sqrt());
    (0..m)
        .map(|i| {
            let z = 1.0 - (2.0 * i as f64 + 1.0) / m as f64;
            let r = (1.0 - z * z).max(0.0).sqrt();
            let phi = golden * i as f64;
            [(r * phi.cos()) as f32, (r * phi.sin()) as f32, z as f32]
        })
        .collect()
}

/// Distance at which a sphere of radius `radius` around the look-at point fits the image
/// of `intrinsics`, filling [`FIT_MARGIN`] of the narrower half-extent: with
/// `tan α = FIT_MARGIN · min(cx/fx, (w − cx)/fx, cy/fy, (h − cy)/fy)` the sphere subtends
/// the half-angle α at `radius / sin α`. For the default 400×300, f = 250 camera,
/// `tan α = 0.54` and the distance is ≈ 2.1 × radius.
#[must_use]
pub fn fit_distance(radius: f32, intrinsics: &Intrinsics) -> f32 {
    let k = intrinsics;
    let half = [
        k.cx / k.fx,
        (k.width as f32 - k.cx) / k.fx,
        k.cy / k.fy,
        (k.height as f32 - k.cy) / k.fy,
    ]
    .into_iter()
    .fold(f32::INFINITY, f32::min);
    let alpha = (FIT_MARGIN * half).atan();
    radius / alpha.sin()
}

/// Searches `params.directions` directions around the centroid of `points`, places the
/// camera at `params.distance` along each, runs HPR from each (in parallel) and keeps the
/// one that sees the most points (ties → the lowest direction index).
///
/// # Errors
/// [`HprError::InvalidParameter`] for zero directions or a distance that is not positive
/// and finite or puts the camera within the cloud's bounding sphere; HPR's errors for the
/// cloud itself (fewer than 4 points, coplanar).
pub fn best_viewpoint(
    points: &[[f32; 3]],
    params: &ViewpointParams,
) -> Result<Viewpoint, HprError> {
    if params.directions == 0 {
        return Err(HprError::InvalidParameter {
            name: "directions",
            detail: "at least one direction is needed".into(),
        });
    }
    let cloud = HprCloud::new(points)?;
    let centroid = {
        let mut s = [0.0f64; 3];
        for p in points {
            for k in 0..3 {
                s[k] += f64::from(p[k]);
            }
        }
        Vec3::from(s.map(|c| (c / points.len() as f64) as f32))
    };
    let radius = points
        .iter()
        .map(|p| Vec3::from(*p).distance(centroid))
        .fold(0.0f32, f32::max);
    let distance = params
        .distance
        .unwrap_or_else(|| fit_distance(radius, &params.intrinsics));
    if !(distance.is_finite() && distance > radius) {
        return Err(HprError::InvalidParameter {
            name: "distance",
            detail: format!(
                "{distance} m must be finite and exceed the cloud's radius {radius} m around its centroid"
            ),
        });
    }
    let dirs = fibonacci_sphere(params.directions);
    let mut runs: Vec<Vec<usize>> = dirs
        .par_iter()
        .map(|d| {
            cloud.visible_from(
                (centroid + Vec3::from(*d) * distance).to_array(),
                params.hpr,
            )
        })
        .collect::<Result<_, _>>()?;
    let best = (0..runs.len()).fold(0, |b, i| if runs[i].len() > runs[b].len() { i } else { b });
    let scores = dirs.iter().zip(&runs).map(|(d, v)| (*d, v.len())).collect();
    let direction = dirs[best];
    Ok(Viewpoint {
        camera_pos: (centroid + Vec3::from(direction) * distance).to_array(),
        direction,
        target: centroid.to_array(),
        distance,
        visible: std::mem::take(&mut runs[best]),
        scores,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fibonacci_directions_are_unit_and_spread() {
        let d = fibonacci_sphere(128);
        assert_eq!(d.len(), 128);
        let mean = d.iter().fold(Vec3::ZERO, |s, v| s + Vec3::from(*v)) / 128.0;
        assert!(mean.length() < 1e-3);
        for v in &d {
            assert!((Vec3::from(*v).length() - 1.0).abs() < 1e-5);
        }
        // Nearest-neighbour angle close to the ideal √(4π/M) ≈ 18°.
        let min_angle = d
            .iter()
            .enumerate()
            .map(|(i, a)| {
                d.iter()
                    .enumerate()
                    .filter(|(j, _)| *j != i)
                    .map(|(_, b)| Vec3::from(*a).angle_between(Vec3::from(*b)))
                    .fold(f32::INFINITY, f32::min)
            })
            .fold(f32::INFINITY, f32::min);
        assert!(min_angle.to_degrees() > 12.0, "{}", min_angle.to_degrees());
    }

    #[test]
    fn fitted_sphere_fills_the_image() {
        let k = Intrinsics::default();
        let d = fit_distance(0.1, &k);
        assert!((d / 0.1 - 2.103).abs() < 0.01, "{d}");
        // The sphere's silhouette reaches 0.9 of the half-height (135 px from the centre).
        let alpha = (0.1f32 / d).asin();
        assert!((alpha.tan() * k.fy - 135.0).abs() < 0.1);
    }
}
