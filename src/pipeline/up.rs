//! The up axis of a shape that comes without one (issue 16 §3): the grasp stage turns every
//! shape upright before `FlowGrasp` sees it (the model knows objects standing along +y), so
//! a shape lying on its side is grasped as if it stood. [`find_up`] takes, in this order of
//! trust, what is known and what can be found:
//!
//! 1. **given** (`--up`, [`super::GraspParams::up`]);
//! 2. **prior**: the fitted category prior's up axis (the pipeline's own shapes);
//! 3. **gravity**: the scan's camera file (`"up"` of a sensor sidecar: the virtual
//!    scanner writes the object frame's up there, a real rig its IMU's);
//! 4. **table**: the supporting plane of a table-top scan ([`find_table`]), a plane that
//!    carries a share of the points and reaches beyond the object's footprint, the object
//!    on one side of it;
//! 5. **shape**: the object's own resting faces ([`rest_faces`]: the planar faces of its
//!    convex hull on which it stands stably, the centroid above the face's polygon, and
//!    the principal axes for a shape without a flat face), the one chosen by the shape
//!    model (the DAE, trained on objects standing along +y) as the pose in which the shape
//!    is most plausible ([`shape_up`]);
//! 6. **default**: +y, when nothing else can be found (too few points, no model).
//!
//! Measured on the YCB test meshes in random poses in `tests/up_axis.rs`.

use nalgebra::{Matrix3, Rotation3, Unit, Vector3};
use serde::{Deserialize, Serialize};

use super::{ShapeModel, StageError};

/// Where the up axis of a run came from ([`find_up`]'s tiers, in order of trust).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum UpSource {
    /// [`super::GraspParams::up`] (`--up`).
    Given,
    /// The fitted category prior.
    Prior,
    /// The scan's camera file (its `"up"`).
    Gravity,
    /// The supporting plane of a table-top scan.
    Table,
    /// The shape's own resting faces, chosen by the shape model.
    Shape,
    /// +y, for want of anything else.
    Default,
}

impl UpSource {
    /// A phrase for logs and reports.
    #[must_use]
    pub fn describe(self) -> &'static str {
        match self {
            Self::Given => "given",
            Self::Prior => "the fitted prior's up",
            Self::Gravity => "gravity from the scan's camera file",
            Self::Table => "the supporting plane under the object",
            Self::Shape => "the shape's resting face the DAE finds most plausible",
            Self::Default => "+y (nothing else to go by)",
        }
    }
}

/// What [`find_up`] may go by, besides the points.
#[derive(Clone, Copy, Default)]
pub struct UpClues<'a> {
    /// The user's up axis.
    pub given: Option<[f32; 3]>,
    /// The fitted prior's up axis.
    pub prior: Option<[f32; 3]>,
    /// Gravity's up from the scan's camera file.
    pub gravity: Option<[f32; 3]>,
    /// The shape model that chooses among resting faces; `None`: the shape tier is skipped.
    pub model: Option<&'a dyn ShapeModel>,
}

impl std::fmt::Debug for UpClues<'_> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("UpClues")
            .field("given", &self.given)
            .field("prior", &self.prior)
            .field("gravity", &self.gravity)
            .field("model", &self.model.map(ShapeModel::name))
            .finish()
    }
}

/// An up axis found, and how.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FoundUp {
    /// Unit up, the cloud's frame.
    pub up: [f32; 3],
    /// Which tier gave it.
    pub source: UpSource,
}

/// The up axis of `cloud` from the first tier that gives one (module docs).
///
/// # Errors
/// [`StageError::Invalid`] for a given, prior or gravity axis that is zero or not finite;
/// the shape model's errors.
pub fn find_up(cloud: &[[f32; 3]], clues: &UpClues<'_>) -> Result<FoundUp, StageError> {
    for (axis, source, what) in [
        (clues.given, UpSource::Given, "grasp.up"),
        (clues.prior, UpSource::Prior, "the prior's up axis"),
        (clues.gravity, UpSource::Gravity, "the camera file's up"),
    ] {
        if let Some(u) = axis {
            let up = unit(u).ok_or_else(|| {
                StageError::Invalid(format!("{what} must be a non-zero direction, got {u:?}"))
            })?;
            return Ok(FoundUp { up, source });
        }
    }
    // Only finite points say anything about the shape (hull and RANSAC want them so).
    let finite: Vec<[f32; 3]> = cloud
        .iter()
        .copied()
        .filter(|p| p.iter().all(|v| v.is_finite()))
        .collect();
    let cloud = finite.as_slice();
    if let Some(t) = find_table(cloud) {
        return Ok(FoundUp {
            up: t.normal,
            source: UpSource::Table,
        });
    }
    if let Some(model) = clues.model
        && let Some(s) = shape_up(model, cloud)?
    {
        return Ok(FoundUp {
            up: s.up,
            source: UpSource::Shape,
        });
    }
    Ok(FoundUp {
        up: [0.0, 1.0, 0.0],
        source: UpSource::Default,
    })
}

fn unit(u: [f32; 3]) -> Option<[f32; 3]> {
    let v = Vector3::from(u);
    let n = v.norm();
    (n.is_finite() && n > 1e-12).then(|| (v / n).into())
}

fn v64(p: [f32; 3]) -> Vector3<f64> {
    Vector3::new(f64::from(p[0]), f64::from(p[1]), f64::from(p[2]))
}

fn f32s(v: Vector3<f64>) -> [f32; 3] {
    [v.x as f32, v.y as f32, v.z as f32]
}

/// A supporting plane found under a table-top scan.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Table {
    /// Unit normal, towards the object (up).
    pub normal: [f32; 3],
    /// The plane's offset: `normal · p = offset` on it.
    pub offset: f32,
    /// Points on the plane.
    pub inliers: usize,
}

/// The supporting plane of a table-top scan: the plane (RANSAC, 256 seeded draws, a
/// tolerance of 1 % of the cloud's bounding diagonal) with the most points on it, taken
/// for a table only when it carries at least 15 % of the points, at least 95 % of the
/// others lie on one side of it, and its points reach at least 1.25 times as far from
/// the others' footprint centre as the others do: a table is wider than what stands on
/// it, where a box's own face is not. `None` when no plane passes (an object alone).
///
/// RANSAC is written here: it is a dozen lines over the kd-tree-free inlier count, and
/// no well-kept crate fits a single plane to a cloud.
#[must_use]
pub fn find_table(cloud: &[[f32; 3]]) -> Option<Table> {
    use rand::{RngExt, SeedableRng};
    const DRAWS: usize = 256;
    let n = cloud.len();
    if n < 32 {
        return None;
    }
    let pts: Vec<Vector3<f64>> = cloud.iter().map(|&p| v64(p)).collect();
    let (lo, hi) = pts.iter().fold(
        (
            Vector3::repeat(f64::INFINITY),
            Vector3::repeat(f64::NEG_INFINITY),
        ),
        |(lo, hi), p| (lo.inf(p), hi.sup(p)),
    );
    let tol = 0.01 * (hi - lo).norm();
    if !(tol.is_finite() && tol > 0.0) {
        return None;
    }
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(0x0074_6162_6c65);
    let mut best: Option<(usize, Vector3<f64>, f64)> = None;
    for _ in 0..DRAWS {
        let [a, b, c] = [0; 3].map(|_| pts[rng.random_range(0..n)]);
        let Some(normal) = (b - a).cross(&(c - a)).try_normalize(1e-12) else {
            continue;
        };
        let d = normal.dot(&a);
        let count = pts
            .iter()
            .filter(|p| (normal.dot(p) - d).abs() < tol)
            .count();
        if best.is_none_or(|(k, _, _)| count > k) {
            best = Some((count, normal, d));
        }
    }
    let (count, mut normal, mut d) = best?;
    if count * 100 < n * 15 {
        return None;
    }
    let off: Vec<f64> = pts
        .iter()
        .map(|p| normal.dot(p) - d)
        .filter(|s| s.abs() >= tol)
        .collect();
    if off.is_empty() {
        return None;
    }
    let above = off.iter().filter(|&&s| s > 0.0).count();
    let below = off.len() - above;
    if above.max(below) * 100 < off.len() * 95 {
        return None;
    }
    if below > above {
        normal = -normal;
        d = -d;
    }
    // A table surrounds what stands on it: the object's footprint lies inside the plane
    // points' outline, which is at least twice as large (a flat object's own face, a
    // spatula's blade, has the rest of the object reaching past it).
    let (u, v) = basis(normal);
    let flat = |p: &Vector3<f64>| [p.dot(&u), p.dot(&v)];
    let on_plane: Vec<[f64; 2]> = pts
        .iter()
        .filter(|p| (normal.dot(p) - d).abs() < tol)
        .map(flat)
        .collect();
    let object: Vec<[f64; 2]> = pts
        .iter()
        .filter(|p| normal.dot(p) - d >= tol)
        .map(flat)
        .collect();
    let (table, foot) = (hull_2d(&on_plane), hull_2d(&object));
    if table.len() < 3 || polygon_area(&table) < 2.0 * polygon_area(&foot) {
        return None;
    }
    let outside = object
        .iter()
        .filter(|&&q| inside_margin(&table, q) < 0.0)
        .count();
    (outside * 100 <= object.len()).then(|| Table {
        normal: f32s(normal),
        offset: d as f32,
        inliers: count,
    })
}

/// The area of a counter-clockwise polygon.
fn polygon_area(poly: &[[f64; 2]]) -> f64 {
    let n = poly.len();
    if n < 3 {
        return 0.0;
    }
    0.5 * (0..n)
        .map(|k| {
            let (a, b) = (poly[k], poly[(k + 1) % n]);
            a[0] * b[1] - a[1] * b[0]
        })
        .sum::<f64>()
}

/// How far inside a counter-clockwise convex polygon `c` lies (negative outside).
fn inside_margin(hull: &[[f64; 2]], c: [f64; 2]) -> f64 {
    let mut margin = f64::INFINITY;
    for k in 0..hull.len() {
        let (a, b) = (hull[k], hull[(k + 1) % hull.len()]);
        let e = [b[0] - a[0], b[1] - a[1]];
        let len = e[0].hypot(e[1]);
        if len > 0.0 {
            // The inside is to the left of every edge.
            margin = margin.min((e[0] * (c[1] - a[1]) - e[1] * (c[0] - a[0])) / len);
        }
    }
    margin
}

/// A face the shape can rest on, or a principal direction.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RestFace {
    /// The up it gives (unit: minus the face's outward normal).
    pub up: Vector3<f64>,
    /// The face's area, m² (0 for a principal direction).
    pub area: f64,
    /// How far the centroid's foot lies inside the face's polygon, m (0 for a principal
    /// direction).
    pub margin: f64,
}

/// The faces `cloud` can rest on: its convex hull's facets merged into planes (normals
/// within 10°, largest facet first), kept where the points' centroid projects inside the
/// plane's polygon (a stable rest) and the plane holds at least 2 % of the hull's area,
/// largest first, at most `max_faces`; when there is none, the six principal directions
/// (a lemon has no flat face to stand on).
#[must_use]
pub fn rest_faces(cloud: &[[f32; 3]], max_faces: usize) -> Vec<RestFace> {
    let mut out = Vec::new();
    let pts: Vec<parry3d::math::Vector> = cloud
        .iter()
        .map(|p| parry3d::math::Vector::new(p[0], p[1], p[2]))
        .collect();
    let centroid =
        cloud.iter().fold(Vector3::zeros(), |s, &p| s + v64(p)) / cloud.len().max(1) as f64;
    if let Ok((verts, faces)) = parry3d::transformation::try_convex_hull(&pts) {
        let vx: Vec<Vector3<f64>> = verts
            .iter()
            .map(|v| Vector3::new(f64::from(v.x), f64::from(v.y), f64::from(v.z)))
            .collect();
        let facets: Vec<(Vector3<f64>, f64)> = faces
            .iter()
            .map(|f| {
                let [a, b, c] = f.map(|i| vx[i as usize]);
                let n = (b - a).cross(&(c - a));
                let area = 0.5 * n.norm();
                (n.try_normalize(1e-18).unwrap_or_else(Vector3::zeros), area)
            })
            .collect();
        let total: f64 = facets.iter().map(|f| f.1).sum();
        let mut order: Vec<usize> = (0..facets.len()).collect();
        order.sort_by(|&a, &b| facets[b].1.total_cmp(&facets[a].1));
        let mut used = vec![false; facets.len()];
        let cos10 = 10f64.to_radians().cos();
        let mut planes = Vec::new();
        for &i in &order {
            if used[i] || facets[i].1 <= 0.0 {
                continue;
            }
            let seed = facets[i].0;
            let (mut n, mut area, mut members) = (Vector3::zeros(), 0.0, Vec::new());
            for &j in &order {
                if !used[j] && facets[j].0.dot(&seed) > cos10 {
                    used[j] = true;
                    n += facets[j].0 * facets[j].1;
                    area += facets[j].1;
                    members.push(j);
                }
            }
            let Some(n) = n.try_normalize(1e-18) else {
                continue;
            };
            if area < 0.02 * total {
                continue;
            }
            let corners: Vec<Vector3<f64>> = members
                .iter()
                .flat_map(|&j| faces[j].map(|i| vx[i as usize]))
                .collect();
            if let Some(margin) = foot_margin(&corners, n, centroid)
                && margin > 0.0
            {
                planes.push(RestFace {
                    up: -n,
                    area,
                    margin,
                });
            }
        }
        planes.truncate(max_faces);
        out.extend(planes);
    }
    // A shape with a face to stand on stands on one: its principal axes are no rest.
    if out.is_empty()
        && let Ok(f) = crate::geom::pca::PrincipalFrame::of(cloud)
    {
        for k in 0..3 {
            let a: Vector3<f64> = f.axes.row(k).transpose();
            for s in [1.0, -1.0] {
                out.push(RestFace {
                    up: a * s,
                    area: 0.0,
                    margin: 0.0,
                });
            }
        }
    }
    out
}

/// How far inside the 2D convex hull of `corners` (projected along `n`) the foot of
/// `centroid` lies; negative outside; `None` when the corners span no area.
fn foot_margin(corners: &[Vector3<f64>], n: Vector3<f64>, centroid: Vector3<f64>) -> Option<f64> {
    let (u, v) = basis(n);
    let flat: Vec<[f64; 2]> = corners.iter().map(|p| [p.dot(&u), p.dot(&v)]).collect();
    let hull = hull_2d(&flat);
    if hull.len() < 3 {
        return None;
    }
    let margin = inside_margin(&hull, [centroid.dot(&u), centroid.dot(&v)]);
    margin.is_finite().then_some(margin)
}

/// An orthonormal pair spanning the plane normal to `n` (unit).
fn basis(n: Vector3<f64>) -> (Vector3<f64>, Vector3<f64>) {
    let helper = if n.x.abs() < 0.9 {
        Vector3::x()
    } else {
        Vector3::y()
    };
    let u = n.cross(&helper).normalize();
    (u, n.cross(&u))
}

/// The 2D convex hull, counter-clockwise (Andrew's monotone chain: a 2D hull of a few
/// hundred points, where parry's is 3D).
fn hull_2d(points: &[[f64; 2]]) -> Vec<[f64; 2]> {
    let mut p = points.to_vec();
    p.sort_by(|a, b| a[0].total_cmp(&b[0]).then(a[1].total_cmp(&b[1])));
    p.dedup();
    if p.len() < 3 {
        return p;
    }
    let cross = |o: [f64; 2], a: [f64; 2], b: [f64; 2]| {
        (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0])
    };
    let mut h: Vec<[f64; 2]> = Vec::with_capacity(2 * p.len());
    for pass in 0..2 {
        let start = h.len();
        let iter: Box<dyn Iterator<Item = &[f64; 2]>> = if pass == 0 {
            Box::new(p.iter())
        } else {
            Box::new(p.iter().rev())
        };
        for &q in iter {
            while h.len() >= start + 2 && cross(h[h.len() - 2], h[h.len() - 1], q) <= 0.0 {
                h.pop();
            }
            h.push(q);
        }
        h.pop();
    }
    h
}

/// The shape tier's choice.
#[derive(Debug, Clone, PartialEq)]
pub struct ShapeUp {
    /// Unit up, the cloud's frame.
    pub up: [f32; 3],
    /// The model's logit `Σ(½ − μ_j)` in the chosen pose.
    pub logit: f64,
    /// Every candidate: its face and its best logit over headings.
    pub candidates: Vec<(RestFace, f64)>,
}

/// Headings tried about each candidate up (the in-plane principal axis turned by
/// multiples of 90°).
const HEADINGS: usize = 4;

/// The rotation (rows: the canonical frame's axes in the cloud's frame) that stands `up`
/// along +y with `heading` along +x.
fn upright(up: Vector3<f64>, heading: Vector3<f64>) -> Matrix3<f64> {
    let x = (heading - up * up.dot(&heading))
        .try_normalize(1e-12)
        .unwrap_or_else(|| basis(up).0);
    let z = x.cross(&up);
    Matrix3::from_rows(&[x.transpose(), up.transpose(), z.transpose()])
}

/// The shape tier ([`find_up`], step 5): each of [`rest_faces`] (at most 12 faces) stood
/// upright in four headings and scored by `model`; the up of the pose with the highest
/// logit. `None` for fewer than 16 points.
///
/// # Errors
/// The model's errors, or [`StageError::Model`] for a non-finite score.
pub fn shape_up(model: &dyn ShapeModel, cloud: &[[f32; 3]]) -> Result<Option<ShapeUp>, StageError> {
    if cloud.len() < 16 {
        return Ok(None);
    }
    let faces = rest_faces(cloud, 12);
    let centroid = cloud.iter().fold(Vector3::zeros(), |s, &p| s + v64(p)) / cloud.len() as f64;
    let mut clouds = Vec::with_capacity(faces.len() * HEADINGS);
    for f in &faces {
        // The heading: the principal axis of the points flattened onto the face's plane.
        let (u, v) = basis(f.up);
        let (mut suu, mut suv, mut svv) = (0.0, 0.0, 0.0);
        for &p in cloud {
            let d = v64(p) - centroid;
            let (a, b) = (d.dot(&u), d.dot(&v));
            suu += a * a;
            suv += a * b;
            svv += b * b;
        }
        let angle = 0.5 * (2.0 * suv).atan2(suu - svv);
        let heading = u * angle.cos() + v * angle.sin();
        for k in 0..HEADINGS {
            let turn = Rotation3::from_axis_angle(
                &Unit::new_normalize(f.up),
                k as f64 * std::f64::consts::FRAC_PI_2,
            );
            let m = upright(f.up, turn * heading);
            clouds.push(cloud.iter().map(|&p| f32s(m * v64(p))).collect());
        }
    }
    let logits = super::score::pose_logits(model, &clouds, "poses")?;
    let candidates: Vec<(RestFace, f64)> = faces
        .iter()
        .zip(logits.chunks(HEADINGS))
        .map(|(f, l)| (*f, l.iter().copied().fold(f64::NEG_INFINITY, f64::max)))
        .collect();
    let Some(best) = candidates
        .iter()
        .max_by(|a, b| a.1.total_cmp(&b.1))
        .copied()
    else {
        return Ok(None);
    };
    Ok(Some(ShapeUp {
        up: f32s(best.0.up),
        logit: best.1,
        candidates,
    }))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::pipeline::score::Evaluation;

    /// Scores a cloud by how low its centroid sits in its bounding box (a shape standing on
    /// its heavy end scores higher): a stand-in for the DAE with a known preference.
    struct LowCentroid;

    impl ShapeModel for LowCentroid {
        fn name(&self) -> String {
            "low-centroid".into()
        }
        fn evaluate(&self, clouds: &[Vec<[f32; 3]>]) -> Result<Vec<Evaluation>, StageError> {
            Ok(clouds
                .iter()
                .map(|c| {
                    let (lo, hi) = c.iter().fold((f32::INFINITY, f32::NEG_INFINITY), |a, p| {
                        (a.0.min(p[1]), a.1.max(p[1]))
                    });
                    let mean = c.iter().map(|p| p[1]).sum::<f32>() / c.len().max(1) as f32;
                    let share = if hi > lo {
                        (mean - lo) / (hi - lo)
                    } else {
                        0.5
                    };
                    Evaluation {
                        mu: vec![share],
                        sigma: vec![1.0],
                        plausibility: 1.0 - share,
                    }
                })
                .collect())
        }
        fn restore(&self, cloud: &[[f32; 3]]) -> Result<Vec<[f32; 3]>, StageError> {
            Ok(cloud.to_vec())
        }
    }

    fn clues(model: &LowCentroid) -> UpClues<'_> {
        UpClues {
            model: Some(model),
            ..UpClues::default()
        }
    }

    #[test]
    fn degenerate_clouds_give_an_axis_and_no_panic() {
        let model = LowCentroid;
        let line: Vec<[f32; 3]> = (0..100).map(|i| [i as f32 * 0.01, 0.0, 0.0]).collect();
        let square: Vec<[f32; 3]> = (0..400)
            .map(|i| [(i % 20) as f32 * 0.01, 0.0, (i / 20) as f32 * 0.01])
            .collect();
        let mut nan = square.clone();
        nan.push([f32::NAN, 0.0, 1.0]);
        nan.push([f32::INFINITY, 0.0, 1.0]);
        for cloud in [
            Vec::new(),
            vec![[0.1, 0.2, 0.3]],
            vec![[0.1, 0.2, 0.3]; 100],
            line,
            square,
            nan,
        ] {
            let f = find_up(&cloud, &clues(&model)).unwrap();
            let n = Vector3::from(f.up).norm();
            assert!(
                (n - 1.0).abs() < 1e-5,
                "{:?} for {} points",
                f.up,
                cloud.len()
            );
        }
    }

    #[test]
    fn the_given_axis_outranks_the_prior_and_gravity_and_zero_is_an_error() {
        let cloud = vec![[0.0; 3]; 4];
        let c = UpClues {
            given: Some([0.0, 0.0, 2.0]),
            prior: Some([1.0, 0.0, 0.0]),
            gravity: Some([0.0, 1.0, 0.0]),
            model: None,
        };
        let f = find_up(&cloud, &c).unwrap();
        assert_eq!((f.up, f.source), ([0.0, 0.0, 1.0], UpSource::Given));
        let f = find_up(&cloud, &UpClues { given: None, ..c }).unwrap();
        assert_eq!(f.source, UpSource::Prior);
        let e = find_up(
            &cloud,
            &UpClues {
                given: Some([0.0; 3]),
                ..c
            },
        )
        .unwrap_err();
        assert!(e.to_string().contains("grasp.up"), "{e}");
    }

    /// A cone (a heavy disc base, a point on top) lying on its side in any of several
    /// poses stands on its base: the only rest face whose upright pose puts the centroid
    /// low.
    #[test]
    fn a_cone_stands_on_its_base() {
        let model = LowCentroid;
        let mut cone = Vec::new();
        for i in 0..40 {
            let a = i as f32 / 40.0 * std::f32::consts::TAU;
            for j in 0..10 {
                let r = 0.05 * j as f32 / 9.0;
                cone.push([r * a.cos(), 0.0, r * a.sin()]);
                // The mantle: from the rim up to the apex at 0.1.
                let t = j as f32 / 10.0;
                cone.push([
                    0.05 * (1.0 - t) * a.cos(),
                    0.1 * t,
                    0.05 * (1.0 - t) * a.sin(),
                ]);
            }
        }
        for axis in [[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [1.0, 1.0, 0.3]] {
            let turn = Rotation3::from_axis_angle(&Unit::new_normalize(Vector3::from(axis)), 1.9);
            let pts: Vec<[f32; 3]> = cone
                .iter()
                .map(|&p| f32s(turn.cast::<f64>() * v64(p)))
                .collect();
            let f = find_up(&pts, &clues(&model)).unwrap();
            assert_eq!(f.source, UpSource::Shape);
            let truth = turn.cast::<f64>() * Vector3::y();
            assert!(v64(f.up).dot(&truth) > 0.99, "{:?} against {truth:?}", f.up);
        }
    }
}
