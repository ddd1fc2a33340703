//! The paper's stage 1: the viewpoint from which the partial cloud is rendered to a depth
//! image is the one that sees the most points under Hidden Point Removal (§TOSC candidate
//! generation, after Katz et al. 2007), searched over a Fibonacci sphere of directions
//! around the cloud's centroid.
//!
//! Two refinements make the rule work on real single-view scans (`viewpoint_rule_study` and
//! `viewpoint_two_radius_study` in `tests/hpr_depth.rs`: the virtual scanner's noisy,
//! occluded views of 5 real meshes): the cloud is first smoothed (each point projected onto
//! the PCA plane of its 16 nearest neighbours: depth noise makes HPR hide points in the
//! dips of a frontal view and pushes the maximum oblique), and two flipping radii are used:
//! a conservative one picks the side the surface faces (an open shell is also visible from
//! behind, and a large radius cannot tell), a larger one picks the direction within that
//! hemisphere. On 80 noisy scans the error to the scan direction went from median 50°,
//! worst 69° (one radius γ = 0.5, raw points) to median 11°, 90th percentile 26°, worst 54°.

use glam::Vec3;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use super::camera::{Camera, Intrinsics};
use super::hpr::{HprCloud, HprError, HprRadius};
use super::kdtree::KdTree;
use super::normals::plane_normal;

/// Default number of candidate directions: ≈ 18° between neighbours, fine enough that the
/// count changes little between neighbouring directions on the paper's 2048-point clouds,
/// and ≈ 60 ms on 2 cores.
pub const DEFAULT_DIRECTIONS: usize = 128;

/// Default `γ` of the search's direction radius (`R = max‖p − C‖ · 10^γ`), used within the
/// hemisphere that [`DEFAULT_SIDE_GAMMA`] picked: on smoothed noisy scans γ = 1 finds the
/// scan direction best (median 11°; γ = 0.5 there: 24°), but alone it lands behind the shell
/// on some scans (worst 175°), which the side choice prevents.
pub const DEFAULT_VIEWPOINT_GAMMA: f32 = 1.0;

/// Default smoothing passes before the search (see the module docs; 2 passes did no better).
pub const DEFAULT_SMOOTHING_PASSES: usize = 1;

/// Neighbours of the smoothing's local planes.
const SMOOTHING_NEIGHBOURS: usize = 16;

/// Default `γ` of the radius that picks the side: smaller than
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
pub const DEFAULT_SIDE_GAMMA: f32 = 0.5;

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
    /// HPR flipping radius that picks the direction (default γ = [`DEFAULT_VIEWPOINT_GAMMA`]).
    pub hpr: HprRadius,
    /// HPR flipping radius that picks the side first (default γ = [`DEFAULT_SIDE_GAMMA`]);
    /// `None` searches the whole sphere with `hpr` alone (the paper's plain rule).
    #[serde(default)]
    pub side_hpr: Option<HprRadius>,
    /// Smoothing passes before the search (default [`DEFAULT_SMOOTHING_PASSES`]; 0 = none).
    #[serde(default)]
    pub smoothing_passes: usize,
}

impl Default for ViewpointParams {
    fn default() -> Self {
        Self {
            directions: DEFAULT_DIRECTIONS,
            distance: None,
            intrinsics: Intrinsics::default(),
            hpr: HprRadius::Gamma(DEFAULT_VIEWPOINT_GAMMA),
            side_hpr: Some(HprRadius::Gamma(DEFAULT_SIDE_GAMMA)),
            smoothing_passes: DEFAULT_SMOOTHING_PASSES,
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
    /// Indices (ascending) of the points HPR (direction radius) finds visible from
    /// `camera_pos`.
    pub visible: Vec<usize>,
    /// Every candidate direction (centroid → camera) with its visible-point count at the
    /// direction radius, in Fibonacci order: the visibility over the sphere.
    pub scores: Vec<([f32; 3], usize)>,
    /// The direction that saw the most points at the side radius (the chosen direction lies
    /// within 90° of it); equal to `direction` without a side radius.
    #[serde(default)]
    pub side: [f32; 3],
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
/// camera at `params.distance` along each, runs HPR from each (in parallel, on the smoothed
/// points) and keeps the one that sees the most points (ties → the lowest direction
/// index) — within 90° of the direction that sees the most at the side radius, when there
/// is one.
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
    let mut smoothed = points.to_vec();
    for _ in 0..params.smoothing_passes {
        smoothed = smooth(&smoothed);
    }
    let cloud = HprCloud::new(&smoothed)?;
    let dirs = fibonacci_sphere(params.directions);
    let eye = |d: &[f32; 3]| (centroid + Vec3::from(*d) * distance).to_array();
    let side = match params.side_hpr {
        Some(radius) => {
            let counts: Vec<usize> = dirs
                .par_iter()
                .map(|d| cloud.visible_from(eye(d), radius).map(|v| v.len()))
                .collect::<Result<_, _>>()?;
            Some(dirs[arg_max(&counts, |_| true)])
        }
        None => None,
    };
    let mut runs: Vec<Vec<usize>> = dirs
        .par_iter()
        .map(|d| cloud.visible_from(eye(d), params.hpr))
        .collect::<Result<_, _>>()?;
    let counts: Vec<usize> = runs.iter().map(Vec::len).collect();
    let best = arg_max(&counts, |i| {
        side.is_none_or(|s| Vec3::from(dirs[i]).dot(Vec3::from(s)) > 0.0)
    });
    let scores = dirs.iter().zip(&counts).map(|(d, n)| (*d, *n)).collect();
    let direction = dirs[best];
    Ok(Viewpoint {
        camera_pos: (centroid + Vec3::from(direction) * distance).to_array(),
        direction,
        target: centroid.to_array(),
        distance,
        visible: std::mem::take(&mut runs[best]),
        scores,
        side: side.unwrap_or(direction),
    })
}

/// The index of the largest count among those `allowed` (ties → the lowest index; 0 when
/// none is allowed, which cannot happen for a hemisphere around one of the directions).
fn arg_max(counts: &[usize], allowed: impl Fn(usize) -> bool) -> usize {
    let mut best: Option<usize> = None;
    for (i, &n) in counts.iter().enumerate() {
        if allowed(i) && best.is_none_or(|b| n > counts[b]) {
            best = Some(i);
        }
    }
    best.unwrap_or(0)
}

/// One smoothing pass: every point projected onto the least-squares plane of its
/// [`SMOOTHING_NEIGHBOURS`] nearest neighbours (itself included), which removes depth noise
/// along the surface normal and keeps the order of the points.
fn smooth(points: &[[f32; 3]]) -> Vec<[f32; 3]> {
    let tree = KdTree::new(points);
    tree.knn_all(points, SMOOTHING_NEIGHBOURS)
        .iter()
        .zip(points)
        .map(|(nb, p)| {
            let c = nb
                .iter()
                .fold(Vec3::ZERO, |s, n| s + Vec3::from(points[n.index]))
                / nb.len().max(1) as f32;
            let n = Vec3::from(plane_normal(nb.iter().map(|n| points[n.index])));
            let q = Vec3::from(*p);
            (q - n * (q - c).dot(n)).to_array()
        })
        .collect()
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
