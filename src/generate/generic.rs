//! The category-agnostic prior: a completion built from the observation alone, for prompts
//! that name no procedural family ([`crate::shapes::prompt`]).
//!
//! Shape from symmetry and free space (after Thrun & Wegbreit, *Shape from symmetry*,
//! ICCV 2005), in three steps:
//!
//! 1. **Free space.** The observation is splatted into a depth map seen from the sensor
//!    (else the depth view's camera), discs of 1.5 × the median spacing so that dropout and
//!    sparse sampling leave no gaps. A point is in *free space* when it lies more than a
//!    margin (2 × spacing) in front of the observed depth, or projects onto background — an
//!    empty pixel joined to the image's border by empty pixels: the camera saw through it,
//!    so no surface can be there. Empty pixels the object encloses (an occluder segmented
//!    away, dropout, a handle's hole) prove nothing.
//! 2. **Symmetries.** Hypotheses are tested on the observation itself:
//!    - mirror planes with normals along the frame's up axis, 12 horizontal directions 15°
//!      apart and the three principal axes, each at 32 offsets across the cloud's extent,
//!      then refined. A plane scores by its *overlap* (the share of mirrored points, among
//!      those not within the support radius of the plane, that land on observed surface)
//!      and its *violation* (the share that land in free space, or, under gravity, below
//!      the support: a lid's handle mirrored under the lid); it is accepted when the
//!      violation is at most [`GenericParams::max_violation`] (0.2) and the overlap at least
//!      [`GenericParams::min_overlap`]. Up to three planes at least 30° apart, best first;
//!    - a rotation axis (the up axis or a principal axis) through the median centre of
//!      circles fitted to ten slices across it (algebraic least squares), accepted when
//!      80 % of the points lie within max(2 × support radius, 8 %) of their slice's median
//!      radius and the turns by 60°, 120° … 300° put at most `max_violation` of the points
//!      in free space: then turns 30° apart complete the observation.
//!
//!    The accepted symmetries are applied in turn to the growing evidence (so two mirror
//!    planes give the four quarters of a box); an image is kept only outside free space (and
//!    above the support) and where it adds a point (farther than the spacing from the
//!    evidence).
//! 3. **Hull.** What no symmetry reaches is filled by the convex hull of the evidence,
//!    sampled at the evidence's density and carved by the free space (a mug's opening seen
//!    from above, the gap between scissor blades): those points are the prior's *holes*,
//!    which the candidates keep with probability 1 − λ. Under gravity (+y) the object rests
//!    on a support at its lowest observed point ([`GenericParams::support`]): the hull spans
//!    the evidence and its drop onto that plane, so a box's hidden corner and the underside
//!    of a tool lying flat are filled.
//!
//! The prior `Q` is evidence ∪ hull, labelled with the height bands of
//! [`crate::shapes::prompt::GENERIC_PARTS`] along the frame's up axis (+y), so the task
//! regions of an unknown category follow the generic lexicon.

use glam::Vec3;
use serde::{Deserialize, Serialize};

use super::{GenerateError, Symmetry, geom};
use crate::cloud::{Attribute, PART, PointCloud, TriMesh};
use crate::geom::camera::{Camera, Intrinsics};
use crate::geom::depth::DepthImage;
use crate::geom::depth::splat::{SplatParams, SplatRadius, render_cloud};
use crate::geom::kdtree::KdTree;
use crate::geom::pca::PrincipalFrame;
use crate::geom::sampling::sample_mesh;
use crate::geom::spacing::median_spacing;
use crate::shapes::prompt::{GENERIC_PARTS, height_bands};

/// Width and height of the free-space depth map, pixels.
const FREE_SPACE_PX: u32 = 192;
/// Mirror-plane offsets tried per direction, before refinement.
const MIRROR_STEPS: usize = 32;
/// Slices across a rotation axis candidate, each fitted with a circle.
const SLICES: usize = 10;

/// Parameters of the category-agnostic prior; every field has a default.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct GenericParams {
    /// Complete by detected symmetries (default true).
    pub symmetry: bool,
    /// Fill what symmetries leave by the free-space-carved convex hull (default true).
    pub hull: bool,
    /// Largest share of a symmetry's images allowed in free space (default 0.2: an
    /// occluder segmented away at the object's border reads as background, 15 % of a true
    /// box plane's images in `tests/generic_prior.rs`).
    pub max_violation: f32,
    /// Smallest share of a mirror's images that must land on observed surface (default 0.3).
    pub min_overlap: f32,
    /// The object rests on a support under its lowest observed point (gravity along +y):
    /// the hull reaches down to that plane, so the unseen underside of a box or a tool
    /// lying flat is filled (default true).
    pub support: bool,
}

impl Default for GenericParams {
    fn default() -> Self {
        Self {
            symmetry: true,
            hull: true,
            max_violation: 0.2,
            min_overlap: 0.3,
            support: true,
        }
    }
}

/// What the generic prior found.
#[derive(Debug, Clone, PartialEq)]
pub struct GenericFit {
    /// The prior `Q` (evidence ∪ carved hull) with generic part labels.
    pub cloud: PointCloud,
    /// `P_in` and its accepted symmetric images.
    pub evidence: Vec<[f32; 3]>,
    /// The accepted symmetries.
    pub symmetries: Vec<Symmetry>,
    /// Hull points kept (the prior's holes).
    pub hull_points: usize,
    /// When only rings of the observation turn about the rotation axis (a lid's rim, not
    /// its handle): their share of the observation; `None` when the whole of it turns or
    /// nothing does.
    pub revolved: Option<f32>,
}

/// The free space seen from one eye (module docs, step 1).
pub(crate) struct FreeSpace {
    camera: Camera,
    depth: DepthImage,
    /// Empty pixels that an empty path joins to the image's border (the background); an
    /// empty pixel enclosed by the object is a hole of unknown cause (an occluder segmented
    /// away, dropout, or a see-through hole) and proves nothing.
    background: Vec<bool>,
    margin: f32,
}

impl FreeSpace {
    pub(crate) fn new(points: &[[f32; 3]], eye: [f32; 3], spacing: f32) -> Self {
        let c = centroid(points);
        let eye_v = Vec3::from(eye);
        let fwd = (c - eye_v).normalize_or(Vec3::NEG_Z);
        // The widest angle of a point from the view axis sets the focal length so the cloud
        // fills 90 % of a 192-pixel image.
        let tan_max = points
            .iter()
            .map(|&p| {
                let d = Vec3::from(p) - eye_v;
                let z = d.dot(fwd).max(1e-6);
                (d - z * fwd).length() / z
            })
            .fold(1e-3f32, f32::max);
        #[allow(clippy::cast_precision_loss)]
        let focal = 0.45 * FREE_SPACE_PX as f32 / tan_max;
        // Any up not parallel to the view: the image's roll does not matter here.
        let up = if fwd.y.abs() < 0.95 { Vec3::Y } else { Vec3::X };
        let camera = Camera {
            intrinsics: Intrinsics::centered(FREE_SPACE_PX, FREE_SPACE_PX, focal),
            pose: crate::geom::camera::Pose::look_at(eye, c.to_array(), up.to_array()),
        };
        let depth = render_cloud(
            points,
            &camera,
            &SplatParams {
                radius: SplatRadius::Metres(1.5 * spacing),
            },
        );
        let background = background(&depth);
        Self {
            camera,
            depth,
            background,
            margin: 2.0 * spacing,
        }
    }

    /// Whether the camera saw through `p` (see the module docs).
    pub(crate) fn is_free(&self, p: [f32; 3]) -> bool {
        self.seen_through(p, true)
    }

    /// The pixel `p` projects to and its depth along the view, or `None` outside the image.
    fn pixel(&self, p: [f32; 3]) -> Option<(u32, u32, f32)> {
        let (u, v, z) = self.camera.project(Vec3::from(p))?;
        let (w, h) = (self.depth.width, self.depth.height);
        #[allow(clippy::cast_precision_loss)]
        if !(u >= 0.0 && v >= 0.0 && u < w as f32 && v < h as f32) {
            return None;
        }
        #[allow(clippy::cast_possible_truncation, clippy::cast_sign_loss)]
        Some((u as u32, v as u32, z))
    }

    /// Whether `p` lies more than the margin behind the observed surface along its ray:
    /// hidden by it, where the unseen back of a thin object is.
    pub(crate) fn behind(&self, p: [f32; 3]) -> bool {
        self.pixel(p).is_some_and(|(x, y, z)| {
            let d = self.depth.at(x, y);
            d.is_finite() && d > 0.0 && z > d + self.margin
        })
    }

    /// Whether `p` lies more than the margin in front of the observed surface, or, when
    /// `background` is set, on a background ray (outside the image counts as background).
    pub(crate) fn seen_through(&self, p: [f32; 3], background: bool) -> bool {
        let Some((x, y, z)) = self.pixel(p) else {
            return background;
        };
        let d = self.depth.at(x, y);
        if d.is_finite() && d > 0.0 {
            z < d - self.margin
        } else {
            let i = (y * self.depth.width + x) as usize;
            background && self.background[i]
        }
    }
}

/// The empty pixels joined to the border by empty pixels (4-connected flood fill).
fn background(depth: &DepthImage) -> Vec<bool> {
    let (w, h) = (depth.width as usize, depth.height as usize);
    let empty = |i: usize| !(depth.depth[i].is_finite() && depth.depth[i] > 0.0);
    let mut seen = vec![false; w * h];
    let mut stack: Vec<usize> = (0..w)
        .flat_map(|x| [x, (h - 1) * w + x])
        .chain((0..h).flat_map(|y| [y * w, y * w + w - 1]))
        .filter(|&i| empty(i))
        .collect();
    while let Some(i) = stack.pop() {
        if seen[i] {
            continue;
        }
        seen[i] = true;
        let (x, y) = (i % w, i / w);
        let mut push = |j: usize| {
            if !seen[j] && empty(j) {
                stack.push(j);
            }
        };
        if x > 0 {
            push(i - 1);
        }
        if x + 1 < w {
            push(i + 1);
        }
        if y > 0 {
            push(i - w);
        }
        if y + 1 < h {
            push(i + w);
        }
    }
    seen
}

fn centroid(points: &[[f32; 3]]) -> Vec3 {
    #[allow(clippy::cast_precision_loss)]
    let n = points.len().max(1) as f32;
    points.iter().map(|&p| Vec3::from(p)).sum::<Vec3>() / n
}

/// How a symmetry's images sit against the observation.
#[derive(Debug, Clone, Copy)]
struct Evidence {
    overlap: f32,
    violation: f32,
    /// Share of points whose image moved farther than the support radius.
    moved: f32,
}

struct Observation<'a> {
    points: &'a [[f32; 3]],
    tree: KdTree,
    free: FreeSpace,
    r: f32,
    /// Under gravity ([`GenericParams::support`]): images lower than this (the lowest
    /// observed point less the support radius, or a quarter of the observed height if
    /// more) would lie under the support.
    floor: Option<f32>,
}

impl Observation<'_> {
    fn test(&self, s: &Symmetry) -> Evidence {
        let r2 = self.r * self.r;
        let (mut moved, mut overlap, mut violation) = (0usize, 0usize, 0usize);
        for &p in self.points {
            let q = s.apply(p);
            let d2: f32 = (0..3).map(|k| (q[k] - p[k]).powi(2)).sum();
            if d2 <= r2 {
                continue;
            }
            moved += 1;
            if self.tree.nearest(&q).is_some_and(|nb| nb.dist2 <= r2) {
                overlap += 1;
            }
            if self.free.is_free(q) || self.floor.is_some_and(|f| q[1] < f) {
                violation += 1;
            }
        }
        #[allow(clippy::cast_precision_loss)]
        let m = moved.max(1) as f32;
        #[allow(clippy::cast_precision_loss)]
        Evidence {
            overlap: overlap as f32 / m,
            violation: violation as f32 / m,
            moved: moved as f32 / self.points.len().max(1) as f32,
        }
    }
}

fn unit(v: Vec3) -> [f32; 3] {
    v.normalize_or(Vec3::Y).to_array()
}

/// Candidate directions: up, 12 horizontal ones, the principal axes (near-duplicates
/// dropped).
fn directions(frame: Option<&PrincipalFrame>, horizontal: bool) -> Vec<Vec3> {
    let mut dirs = vec![Vec3::Y];
    if horizontal {
        for k in 0..12 {
            let a = (15.0f32 * k as f32).to_radians();
            dirs.push(Vec3::new(a.cos(), 0.0, a.sin()));
        }
    }
    if let Some(f) = frame {
        for i in 0..3 {
            #[allow(clippy::cast_possible_truncation)]
            let a = Vec3::new(
                f.axes[(i, 0)] as f32,
                f.axes[(i, 1)] as f32,
                f.axes[(i, 2)] as f32,
            );
            if dirs.iter().all(|d| d.dot(a).abs() < 0.996) {
                dirs.push(a.normalize_or(Vec3::Y));
            }
        }
    }
    dirs
}

fn quantiles(mut v: Vec<f32>, qs: &[f32]) -> Vec<f32> {
    v.sort_by(f32::total_cmp);
    #[allow(
        clippy::cast_possible_truncation,
        clippy::cast_sign_loss,
        clippy::cast_precision_loss
    )]
    qs.iter()
        .map(|q| v[((v.len() - 1) as f32 * q).round() as usize])
        .collect()
}

/// The best-scoring mirror plane along `n`, with its evidence.
fn best_mirror(obs: &Observation<'_>, n: Vec3) -> (f32, Symmetry, Evidence) {
    let t: Vec<f32> = obs.points.iter().map(|&p| Vec3::from(p).dot(n)).collect();
    let q = quantiles(t, &[0.01, 0.99]);
    let (lo, hi) = (q[0], q[1]);
    let plane = |d: f32| Symmetry::Mirror {
        point: (n * d).to_array(),
        normal: n.to_array(),
    };
    let score = |e: &Evidence| e.overlap - 3.0 * e.violation;
    let consider = |best: &mut Option<(f32, f32, Evidence)>, d: f32| {
        let e = obs.test(&plane(d));
        let s = score(&e);
        if best.as_ref().is_none_or(|b| s > b.0) {
            *best = Some((s, d, e));
        }
    };
    #[allow(clippy::cast_precision_loss)]
    let step = (hi - lo) / MIRROR_STEPS as f32;
    let mut best = None;
    for i in 0..=MIRROR_STEPS {
        #[allow(clippy::cast_precision_loss)]
        consider(&mut best, lo + step * i as f32);
    }
    let centre = best.as_ref().map_or(0.5 * (lo + hi), |b| b.1);
    for i in -4i32..=4 {
        #[allow(clippy::cast_precision_loss)]
        consider(&mut best, centre + step * i as f32 / 4.0);
    }
    // `consider` ran at least once, so `best` is set (invariant).
    let (s, d, e) = best.unwrap_or((f32::NEG_INFINITY, centre, obs.test(&plane(centre))));
    (s, plane(d), e)
}

/// An orthonormal pair perpendicular to unit `a`.
fn basis(a: Vec3) -> (Vec3, Vec3) {
    let b1 = a.any_orthonormal_vector();
    (b1, a.cross(b1))
}

/// Algebraic (Kåsa) circle fit: centre and radius of 2-D points, `None` when degenerate.
fn circle_fit(pts: &[(f32, f32)]) -> Option<((f64, f64), f64)> {
    // Minimise Σ (x² + y² + D x + E y + F)²: normal equations, 3×3.
    let mut m = nalgebra::Matrix3::<f64>::zeros();
    let mut b = nalgebra::Vector3::<f64>::zeros();
    for &(x, y) in pts {
        let (x, y) = (f64::from(x), f64::from(y));
        let row = nalgebra::Vector3::new(x, y, 1.0);
        m += row * row.transpose();
        b -= row * (x * x + y * y);
    }
    let sol = m.lu().solve(&b)?;
    let (cx, cy) = (-sol[0] / 2.0, -sol[1] / 2.0);
    let r2 = cx * cx + cy * cy - sol[2];
    (r2 > 0.0).then(|| ((cx, cy), r2.sqrt()))
}

/// The indices of `points` in [`SLICES`] equal slices across the axis `a`, between the 2 %
/// and 98 % height quantiles (the points beyond them in the end slices); `None` when those
/// coincide.
fn slices_along(points: &[[f32; 3]], a: Vec3) -> Option<Vec<Vec<usize>>> {
    let h: Vec<f32> = points.iter().map(|&p| Vec3::from(p).dot(a)).collect();
    let q = quantiles(h.clone(), &[0.02, 0.98]);
    let (lo, hi) = (q[0], q[1]);
    if hi - lo <= 0.0 {
        return None;
    }
    let mut slices: Vec<Vec<usize>> = vec![Vec::new(); SLICES];
    for (i, &hv) in h.iter().enumerate() {
        #[allow(
            clippy::cast_possible_truncation,
            clippy::cast_sign_loss,
            clippy::cast_precision_loss
        )]
        let s =
            ((((hv - lo) / (hi - lo)) * SLICES as f32).floor().max(0.0) as usize).min(SLICES - 1);
        slices[s].push(i);
    }
    Some(slices)
}

/// A rotation axis along `a` when the observation is a surface of revolution about it.
fn rotation_axis(obs: &Observation<'_>, a: Vec3, max_violation: f32) -> Option<(f32, Vec3)> {
    let (b1, b2) = basis(a);
    let slices: Vec<Vec<(f32, f32)>> = slices_along(obs.points, a)?
        .iter()
        .map(|s| {
            s.iter()
                .map(|&i| {
                    let v = Vec3::from(obs.points[i]);
                    (v.dot(b1), v.dot(b2))
                })
                .collect()
        })
        .collect();
    let fits: Vec<(f64, f64)> = slices
        .iter()
        .filter(|s| s.len() >= 15)
        .filter_map(|s| circle_fit(s))
        .map(|(c, _)| c)
        .collect();
    if fits.len() < 3 {
        return None;
    }
    #[allow(clippy::cast_possible_truncation)]
    let med = |mut v: Vec<f64>| {
        v.sort_by(f64::total_cmp);
        v[v.len() / 2] as f32
    };
    let cx = med(fits.iter().map(|c| c.0).collect());
    let cy = med(fits.iter().map(|c| c.1).collect());
    // Radial consistency per slice.
    let mut consistent = 0usize;
    for s in &slices {
        if s.is_empty() {
            continue;
        }
        let rho: Vec<f32> = s
            .iter()
            .map(|&(x, y)| ((x - cx).powi(2) + (y - cy).powi(2)).sqrt())
            .collect();
        let m = quantiles(rho.clone(), &[0.5])[0];
        let tol = (2.0 * obs.r).max(0.08 * m);
        consistent += rho.iter().filter(|&&v| (v - m).abs() <= tol).count();
    }
    #[allow(clippy::cast_precision_loss)]
    if (consistent as f32) < 0.8 * obs.points.len() as f32 {
        tracing::debug!(
            "generic prior: no rotation about {:?}: {consistent} of {} points radially consistent",
            a.to_array(),
            obs.points.len()
        );
        return None;
    }
    let point = b1 * cx + b2 * cy;
    let worst = worst_turn(point, a, max_violation, |s| obs.test(s).violation)
        .map_err(|(deg, worst)| {
            tracing::debug!(
                "generic prior: no rotation about {:?}: a turn by {deg}° puts {worst:.2} of the images in free space",
                a.to_array()
            );
        })
        .ok()?;
    Some((worst, point))
}

/// The worst `violation` of the turns about `a` through `point` by 60°, 120° … 300°:
/// `Err((degrees, worst))` at the first turn that pushes it past `max_violation`.
fn worst_turn(
    point: Vec3,
    a: Vec3,
    max_violation: f32,
    violation: impl Fn(&Symmetry) -> f32,
) -> Result<f32, (u32, f32)> {
    let mut worst = 0.0f32;
    for k in 1..6u8 {
        let s = Symmetry::Rotation {
            point: point.to_array(),
            axis: a.to_array(),
            angle_deg: 60.0 * f32::from(k),
        };
        worst = worst.max(violation(&s));
        if worst > max_violation {
            return Err((60 * u32::from(k), worst));
        }
    }
    Ok(worst)
}

/// Smallest share of a turn (in 10° sectors about the axis) a slice's points must cover for
/// the slice to count as a ring of a surface of revolution ([`revolved_bands`]).
const BAND_SECTORS: usize = 18;

/// The surface of revolution within an observation that is not one as a whole: the slices
/// across `a` whose points lie on one circle about a common axis over at least half a turn.
///
/// A skillet lid's YCB mesh is its steel rim and a handle bridging it (the glass is not
/// scanned): the rim is a ring, the handle is not, and an occluder took a quarter of the
/// rim away. [`rotation_axis`] refuses the whole turn (the handle's images and the rim's
/// images in the occluded arc land on background), yet the rim's missing arc is exactly
/// what a turn of the rim restores. So the rings alone turn, and their images are judged
/// by what the camera saw *in front of* the surface only: on a background ray an image
/// may lie where an occluder, segmented away, stood; a near-perfect circle over half a
/// turn is stronger evidence than an empty pixel. Returns the worst share of ring images in
/// front of the observed surface over turns by 60° … 300°, the axis point and the indices
/// of the ring points; `None` when the rings hold less than 30 % of the points.
fn revolved_bands(
    obs: &Observation<'_>,
    a: Vec3,
    max_violation: f32,
) -> Option<(f32, Vec3, Vec<usize>)> {
    let (point, members) = rings(obs, a)?;
    let r2 = obs.r * obs.r;
    let ring_violation = |s: &Symmetry| {
        let (mut moved, mut bad) = (0usize, 0usize);
        for &i in &members {
            let p = obs.points[i];
            let q = s.apply(p);
            if (0..3).map(|c| (q[c] - p[c]).powi(2)).sum::<f32>() <= r2 {
                continue;
            }
            moved += 1;
            if obs.free.seen_through(q, false) || obs.floor.is_some_and(|f| q[1] < f) {
                bad += 1;
            }
        }
        #[allow(clippy::cast_precision_loss)]
        let v = bad as f32 / moved.max(1) as f32;
        v
    };
    let worst = worst_turn(point, a, max_violation, ring_violation)
        .map_err(|(deg, worst)| {
            tracing::debug!(
                "generic prior: no rings about {:?}: a turn by {deg}° puts {worst:.2} of their images in front of the surface",
                a.to_array()
            );
        })
        .ok()?;
    Some((worst, point, members))
}

/// A slice across the axis whose points cover at least half a turn about their own circle.
struct Ring {
    /// Which slice.
    slice: usize,
    /// Its points in the plane across the axis.
    pts: Vec<(f32, f32)>,
    /// The centre of its circle fit.
    centre: (f32, f32),
}

/// The rings of [`revolved_bands`]: the axis point and the indices of the ring points, or
/// `None` when they hold less than 30 % of the observation.
fn rings(obs: &Observation<'_>, a: Vec3) -> Option<(Vec3, Vec<usize>)> {
    let (b1, b2) = basis(a);
    let slices = slices_along(obs.points, a)?;
    let planar = |i: usize| {
        let v = Vec3::from(obs.points[i]);
        (v.dot(b1), v.dot(b2))
    };
    let sectors = |pts: &[(f32, f32)], c: (f32, f32)| {
        let mut seen = [false; 36];
        for &(x, y) in pts {
            let t = (y - c.1).atan2(x - c.0).to_degrees() + 180.0;
            #[allow(clippy::cast_possible_truncation, clippy::cast_sign_loss)]
            let k = ((t / 10.0) as usize).min(35);
            seen[k] = true;
        }
        seen.iter().filter(|&&b| b).count()
    };
    // Rings: slices whose own circle fit is covered over half a turn.
    let mut rings: Vec<Ring> = Vec::new();
    for (k, s) in slices.iter().enumerate() {
        if s.len() < 30 {
            continue;
        }
        let pts: Vec<(f32, f32)> = s.iter().map(|&i| planar(i)).collect();
        let Some(((cx, cy), _)) = circle_fit(&pts) else {
            continue;
        };
        #[allow(clippy::cast_possible_truncation)]
        let c = (cx as f32, cy as f32);
        if sectors(&pts, c) >= BAND_SECTORS {
            rings.push(Ring {
                slice: k,
                pts,
                centre: c,
            });
        }
    }
    if rings.is_empty() {
        return None;
    }
    // The common axis: the point-weighted mean of the rings' centres.
    #[allow(clippy::cast_precision_loss)]
    let total = rings.iter().map(|r| r.pts.len()).sum::<usize>() as f32;
    #[allow(clippy::cast_precision_loss)]
    let centre = rings.iter().fold((0.0, 0.0), |acc, r| {
        let w = r.pts.len() as f32 / total;
        (acc.0 + w * r.centre.0, acc.1 + w * r.centre.1)
    });
    let mut members = Vec::new();
    for Ring { slice, pts, .. } in &rings {
        let rho: Vec<f32> = pts
            .iter()
            .map(|&(x, y)| ((x - centre.0).powi(2) + (y - centre.1).powi(2)).sqrt())
            .collect();
        let m = quantiles(rho.clone(), &[0.5])[0];
        let tol = (2.0 * obs.r).max(0.08 * m);
        // A ring is wide against its tolerance: within 2 support radii of the axis any thin
        // cross-section (a spatula's handle) would pass for one.
        if m < 4.0 * tol {
            continue;
        }
        let on: Vec<usize> = (0..pts.len())
            .filter(|&j| (rho[j] - m).abs() <= tol)
            .collect();
        let ring: Vec<(f32, f32)> = on.iter().map(|&j| pts[j]).collect();
        #[allow(clippy::cast_precision_loss)]
        if (on.len() as f32) < 0.9 * pts.len() as f32 || sectors(&ring, centre) < BAND_SECTORS {
            continue;
        }
        members.extend(on.iter().map(|&j| slices[*slice][j]));
    }
    #[allow(clippy::cast_precision_loss)]
    if (members.len() as f32) < 0.3 * obs.points.len() as f32 {
        return None;
    }
    Some((b1 * centre.0 + b2 * centre.1, members))
}

/// Mirror planes and a rotation axis of the observation (module docs, step 2), and, when
/// only part of the observation turns ([`revolved_bands`]), the indices of that part.
fn detect_symmetries(
    obs: &Observation<'_>,
    frame: Option<&PrincipalFrame>,
    params: &GenericParams,
) -> (Vec<Symmetry>, Option<Vec<usize>>) {
    let mut symmetries = Vec::new();
    // Mirrors: the best plane per direction, accepted best first.
    let mut planes: Vec<(f32, Symmetry, Evidence, Vec3)> = directions(frame, true)
        .into_iter()
        .map(|n| {
            let (s, sym, e) = best_mirror(obs, n);
            (s, sym, e, n)
        })
        .filter(|(_, _, e, _)| {
            e.violation <= params.max_violation && e.overlap >= params.min_overlap && e.moved >= 0.2
        })
        .collect();
    planes.sort_by(|a, b| b.0.total_cmp(&a.0));
    let mut normals: Vec<Vec3> = Vec::new();
    for (score, sym, e, n) in planes {
        if normals.len() >= 3 || normals.iter().any(|m| m.dot(n).abs() > 0.866) {
            continue;
        }
        tracing::debug!(
            "generic prior: mirror {:?} score {score:.3} overlap {:.2} violation {:.2}",
            n.to_array(),
            e.overlap,
            e.violation
        );
        normals.push(n);
        symmetries.push(sym);
    }
    // A rotation axis: the least violated of the candidates that pass.
    let axis = directions(frame, false)
        .into_iter()
        .filter_map(|a| rotation_axis(obs, a, params.max_violation).map(|(v, p)| (v, p, a)))
        .min_by(|x, y| x.0.total_cmp(&y.0));
    let mut members = None;
    let axis = axis.map(|(v, p, a)| (v, p, a, None)).or_else(|| {
        // No whole turn: the largest set of rings that does turn.
        directions(frame, false)
            .into_iter()
            .filter_map(|a| {
                revolved_bands(obs, a, params.max_violation).map(|(v, p, m)| (v, p, a, Some(m)))
            })
            .max_by_key(|x| x.3.as_ref().map_or(0, Vec::len))
    });
    if let Some((v, point, a, part)) = axis {
        tracing::debug!(
            "generic prior: rotation about {:?} worst violation {v:.2}{}",
            a.to_array(),
            part.as_ref()
                .map_or(String::new(), |m| format!(", of {} ring points", m.len()))
        );
        members = part;
        for k in 1..12 {
            #[allow(clippy::cast_precision_loss)]
            symmetries.push(Symmetry::Rotation {
                point: point.to_array(),
                axis: unit(a),
                angle_deg: 30.0 * k as f32,
            });
        }
    }
    (symmetries, members)
}

/// The eye that stands in for an unknown sensor: the depth view's `camera` position, turned
/// over the horizontal plane through the centroid of `points` when it lies under their
/// lowest point.
///
/// Under gravity (+y, [`GenericParams::support`]) the object rests on a support at its
/// lowest point, so no sensor below that plane saw it. HPR's viewpoint (stage 1) sees a
/// flat scan about equally from both sides and can land under the table (one of the YCB
/// wrench's four scans): judged from there, the hidden underside reads as free space and
/// is carved away.
#[must_use]
pub fn stand_in_eye(camera: [f32; 3], points: &[[f32; 3]]) -> [f32; 3] {
    let lowest = points.iter().map(|p| p[1]).fold(f32::INFINITY, f32::min);
    if points.is_empty() || camera[1] >= lowest {
        return camera;
    }
    let c = centroid(points);
    [camera[0], 2.0 * c.y - camera[1], camera[2]]
}

/// Under gravity, the height below which nothing of an object resting on a support can
/// lie, for observed heights `lo`..`hi` at point spacing `spacing`: a quarter of the seen
/// height under its lowest point, or three spacings if more. A round object's true bottom
/// curves away below its lowest visible point (a lemon seen from 35° shows down to 18 % of
/// its radius above the table), so the margin is generous.
#[must_use]
pub fn support_floor(lo: f32, hi: f32, spacing: f32) -> f32 {
    lo - (3.0 * spacing).max(0.25 * (hi - lo))
}

/// Fits the category-agnostic prior to `input` seen from `eye` (module docs).
///
/// # Errors
/// [`GenerateError::InvalidParameter`] for fewer than 16 input points.
pub fn fit_generic(
    input: &[[f32; 3]],
    eye: [f32; 3],
    params: &GenericParams,
    seed: u64,
) -> Result<GenericFit, GenerateError> {
    if input.len() < 16 {
        return Err(GenerateError::InvalidParameter {
            name: "input",
            detail: format!(
                "the generic prior needs at least 16 points, got {}",
                input.len()
            ),
        });
    }
    let spacing = median_spacing(input).max(1e-6);
    let obs = Observation {
        points: input,
        tree: KdTree::new(input),
        free: FreeSpace::new(input, eye, spacing),
        r: 3.0 * spacing,
        floor: params.support.then(|| {
            let (lo, hi) = input
                .iter()
                .fold((f32::INFINITY, f32::NEG_INFINITY), |(lo, hi), p| {
                    (lo.min(p[1]), hi.max(p[1]))
                });
            support_floor(lo, hi, spacing)
        }),
    };
    let frame = PrincipalFrame::of(input).ok();

    let (symmetries, rings) = if params.symmetry {
        detect_symmetries(&obs, frame.as_ref(), params)
    } else {
        (Vec::new(), None)
    };

    // The evidence, grown by each symmetry in turn (rotations as one group).
    let mut evidence = input.to_vec();
    let s2 = spacing * spacing;
    let apply_group = |group: &[Symmetry], evidence: &mut Vec<[f32; 3]>| {
        let tree = KdTree::new(evidence);
        let mut added: Vec<[f32; 3]> = Vec::new();
        for s in group {
            added.extend(
                evidence
                    .iter()
                    .map(|&p| s.apply(p))
                    .filter(|q| tree.nearest(q).is_none_or(|nb| nb.dist2 > s2))
                    .filter(|&q| !obs.free.is_free(q) && obs.floor.is_none_or(|f| q[1] >= f)),
            );
        }
        // Images of different group members may coincide: thin them to the spacing.
        added = thin(&added, spacing);
        evidence.extend(added);
    };
    let (mirrors, rotations): (Vec<Symmetry>, Vec<Symmetry>) = symmetries
        .iter()
        .partition(|s| matches!(s, Symmetry::Mirror { .. }));
    for m in &mirrors {
        apply_group(std::slice::from_ref(m), &mut evidence);
    }
    match &rings {
        None if !rotations.is_empty() => apply_group(&rotations, &mut evidence),
        None => {}
        Some(members) => turn_rings(&obs, &rotations, members, &mut evidence, spacing),
    }

    let hull = if params.hull {
        let mut outline = evidence.clone();
        if params.support {
            // The evidence dropped onto the support plane (its lowest point along +y):
            // the hull then spans the object's footprint down to the table.
            let floor = evidence.iter().map(|p| p[1]).fold(f32::INFINITY, f32::min);
            let dropped: Vec<[f32; 3]> = evidence.iter().map(|p| [p[0], floor, p[2]]).collect();
            outline.extend(thin(&dropped, spacing));
        }
        carved_hull(
            &outline,
            &evidence,
            &obs.free,
            if rings.is_some() { &rotations } else { &[] },
            (3.0 * spacing, spacing),
            seed,
        )?
    } else {
        Vec::new()
    };
    let hull_points = hull.len();
    let mut positions = evidence.clone();
    positions.extend(hull);
    let labels = height_bands(&positions);
    let mut cloud = PointCloud::from_positions(positions);
    cloud.attributes.insert(
        PART.into(),
        Attribute::Label {
            values: labels,
            names: GENERIC_PARTS.iter().map(|s| (*s).to_owned()).collect(),
        },
    );
    #[allow(clippy::cast_precision_loss)]
    let revolved = rings.map(|m| m.len() as f32 / input.len() as f32);
    Ok(GenericFit {
        cloud,
        evidence,
        symmetries,
        hull_points,
        revolved,
    })
}

/// Adds the images of the ring points `members` under the `turns` to the `evidence`: only
/// what the camera saw in front of the surface refutes an image ([`revolved_bands`]).
fn turn_rings(
    obs: &Observation<'_>,
    turns: &[Symmetry],
    members: &[usize],
    evidence: &mut Vec<[f32; 3]>,
    spacing: f32,
) {
    let tree = KdTree::new(evidence);
    let s2 = spacing * spacing;
    let added: Vec<[f32; 3]> = turns
        .iter()
        .flat_map(|s| members.iter().map(|&i| s.apply(obs.points[i])))
        .filter(|q| tree.nearest(q).is_none_or(|nb| nb.dist2 > s2))
        .filter(|&q| !obs.free.seen_through(q, false) && obs.floor.is_none_or(|f| q[1] >= f))
        .collect();
    evidence.extend(thin(&added, spacing));
}

/// One point per `spacing`-sized voxel, the first in order (deterministic).
fn thin(points: &[[f32; 3]], spacing: f32) -> Vec<[f32; 3]> {
    // A voxel grid of cell `spacing`: one point per cell keeps the density of the evidence.
    let mut seen = std::collections::HashSet::new();
    points
        .iter()
        .copied()
        .filter(|p| {
            #[allow(clippy::cast_possible_truncation)]
            let key = p.map(|c| (c / spacing).floor() as i64);
            seen.insert(key)
        })
        .collect()
}

/// The convex hull of `outline` sampled at the evidence's density, without the points in
/// free space or within `r` of the evidence — within `spacing` only where the point is
/// hidden behind the observed surface and its nearest evidence is not (lies on the visible
/// surface): the back of a thin object (a wrench lying flat, 1.5 cm thick, whose sparsest
/// scan has 469 distinct points) lies within `r` of its visible face, yet is the part the
/// scan is missing. Points on the observed surface are not behind it, and points beside a
/// symmetry's images on the hidden side (a lemon's back) have hidden neighbours, so the
/// wider clearance still keeps the hull from doubling the evidence there.
///
/// Where only rings of the observation turn (`turns`, [`revolved_bands`]), free space turns
/// too: a hull point is also dropped when more than half of its turns land in free space.
/// The floor inside a lid's rim, hidden behind the far rim, is seen through on the near
/// side; a point of the true rim turns onto the observed rim, or, in the arc an occluder
/// hid, onto background, which the majority outvotes. (Where the whole observation turns,
/// its hull is left as it was: measured on the YCB test scans, turned carving helps the
/// apple, 0.391 → 0.358 ×10⁻⁴ m², and costs the pitcher, whose handle's hull turns into
/// free space, 1.408 → 1.549.)
fn carved_hull(
    outline: &[[f32; 3]],
    evidence: &[[f32; 3]],
    free: &FreeSpace,
    turns: &[Symmetry],
    (r, spacing): (f32, f32),
    seed: u64,
) -> Result<Vec<[f32; 3]>, GenerateError> {
    let pts: Vec<parry3d::math::Vector> = outline
        .iter()
        .map(|p| parry3d::math::Vector::new(p[0], p[1], p[2]))
        .collect();
    let Ok((verts, faces)) = parry3d::transformation::try_convex_hull(&pts) else {
        // A flat or degenerate evidence has no volume to fill.
        return Ok(Vec::new());
    };
    let mesh = TriMesh {
        vertices: verts.iter().map(|v| [v.x, v.y, v.z]).collect(),
        faces,
        normals: None,
        face_parts: None,
        part_names: Vec::new(),
    };
    let total: f32 = mesh.faces.iter().map(|f| mesh.face_area(f)).sum();
    // A uniform sample of density ρ has median nearest-neighbour distance ≈ 0.5/√ρ.
    let density = 0.25 / (spacing * spacing);
    #[allow(clippy::cast_possible_truncation, clippy::cast_sign_loss)]
    let count = ((total * density) as usize).min(200_000);
    if count == 0 || !total.is_finite() {
        return Ok(Vec::new());
    }
    let sample = match sample_mesh(&mesh, count, seed ^ 0x4875_6c6c) {
        Ok(s) => s,
        Err(crate::geom::GeomError::ZeroArea) => return Ok(Vec::new()),
        Err(e) => return Err(geom("sampling the generic prior's hull")(e)),
    };
    let tree = KdTree::new(evidence);
    let (r2, s2) = (r * r, spacing * spacing);
    let out = sample
        .positions
        .into_iter()
        .filter(|p| {
            tree.nearest(p).is_some_and(|nb| {
                nb.dist2 > r2
                    || (nb.dist2 > s2 && free.behind(*p) && !free.behind(evidence[nb.index]))
            }) && !free.is_free(*p)
                && 2 * turns.iter().filter(|t| free.is_free(t.apply(*p))).count() <= turns.len()
        })
        .collect();
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::stand_in_eye;

    #[test]
    fn an_eye_under_the_support_is_turned_over_and_one_above_it_is_kept() {
        // A flat tool lying on y = 0, 5 mm thick, centroid at y = 2.5 mm.
        let points: Vec<[f32; 3]> = (0..100)
            .map(|i| {
                let t = i as f32 / 99.0;
                [0.1 * t, if i % 2 == 0 { 0.0 } else { 0.005 }, 0.05 * t]
            })
            .collect();
        let below = stand_in_eye([0.0, -0.3, 0.01], &points);
        assert!((below[1] - (0.005 + 0.3)).abs() < 1e-5, "{below:?}");
        assert_eq!([below[0], below[2]], [0.0, 0.01]);
        let above = [0.3, 0.2, 0.1];
        assert_eq!(stand_in_eye(above, &points), above);
        // A side view a little under the centroid but above the support stays.
        let side = [0.4, 0.001, 0.0];
        assert_eq!(stand_in_eye(side, &points), side);
    }
}
