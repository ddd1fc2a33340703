//! Mesh building blocks for the procedural objects: surfaces of revolution, swept tubes,
//! rounded and bevelled boxes, extruded polygons, and the transforms that place them.
//!
//! Every builder returns a closed 2-manifold — each edge is shared by exactly two faces
//! that traverse it in opposite directions — with outward (counter-clockwise seen from
//! outside) winding and no zero-area face, in metres. Builders compute their winding and
//! then check it against the sign of the enclosed volume, so callers may give profiles and
//! polygons in either direction.

use glam::{Affine3A, Quat, Vec2, Vec3};

use super::ShapeError;
use crate::cloud::TriMesh;

/// Points closer than this (metres) count as one: they would make zero-area faces.
const COINCIDENT: f32 = 1e-9;

fn invalid(what: &'static str, detail: impl Into<String>) -> ShapeError {
    ShapeError::InvalidParameter {
        name: what,
        detail: detail.into(),
    }
}

fn finite2(p: [f32; 2]) -> bool {
    p[0].is_finite() && p[1].is_finite()
}

/// Signed volume enclosed by a closed mesh, m³ (divergence theorem: the sum of the signed
/// tetrahedra spanned by the origin and each face). Positive for outward winding.
#[must_use]
pub fn signed_volume(mesh: &TriMesh) -> f64 {
    mesh.faces
        .iter()
        .map(|f| {
            let [a, b, c] = f.map(|i| {
                let v = mesh.vertices[i as usize];
                [f64::from(v[0]), f64::from(v[1]), f64::from(v[2])]
            });
            let cross = [
                b[1] * c[2] - b[2] * c[1],
                b[2] * c[0] - b[0] * c[2],
                b[0] * c[1] - b[1] * c[0],
            ];
            (a[0] * cross[0] + a[1] * cross[1] + a[2] * cross[2]) / 6.0
        })
        .sum()
}

/// Reverses the winding of every face.
pub fn flip(mesh: &mut TriMesh) {
    for f in &mut mesh.faces {
        f.swap(1, 2);
    }
    mesh.normals = None;
}

/// Makes the winding outward: flips all faces when the enclosed volume is negative.
/// Only meaningful for a closed mesh whose faces are consistently oriented.
pub fn orient_outward(mesh: &mut TriMesh) {
    if signed_volume(mesh) < 0.0 {
        flip(mesh);
    }
}

/// `mesh` with `m` applied to its vertices; the winding is reversed when `m` mirrors
/// (negative determinant), so faces stay outward.
#[must_use]
pub fn transformed(mesh: &TriMesh, m: Affine3A) -> TriMesh {
    let mut out = TriMesh {
        vertices: mesh
            .vertices
            .iter()
            .map(|&v| m.transform_point3(Vec3::from(v)).to_array())
            .collect(),
        faces: mesh.faces.clone(),
        normals: None,
        face_parts: mesh.face_parts.clone(),
        part_names: mesh.part_names.clone(),
    };
    if m.matrix3.determinant() < 0.0 {
        flip(&mut out);
    }
    out
}

/// `mesh` moved by `offset`.
#[must_use]
pub fn translated(mesh: &TriMesh, offset: Vec3) -> TriMesh {
    transformed(mesh, Affine3A::from_translation(offset))
}

/// The union of closed components as one unlabelled mesh (for a part made of several
/// pieces, e.g. a hammer head with its striking face and claw). Components may overlap;
/// each stays closed, so the result is closed too.
#[must_use]
pub fn merge(components: &[TriMesh]) -> TriMesh {
    let mut out = TriMesh::default();
    for c in components {
        let offset = out.vertices.len() as u32;
        out.vertices.extend_from_slice(&c.vertices);
        out.faces
            .extend(c.faces.iter().map(|f| f.map(|i| i + offset)));
    }
    out
}

/// Moves `mesh` so that the centre of its bounding box is the origin (the reference's
/// object frame is bounding-box-centred); returns the offset applied.
pub fn center_bounds(mesh: &mut TriMesh) -> Vec3 {
    let Some(b) = mesh.bounds() else {
        return Vec3::ZERO;
    };
    let offset = -Vec3::from(b.center());
    for v in &mut mesh.vertices {
        *v = (Vec3::from(*v) + offset).to_array();
    }
    offset
}

/// Revolves a profile of `(r, y)` points (r ≥ 0, metres) about the y axis, with
/// `segments` steps around.
///
/// Two kinds of profile give closed surfaces:
/// - **axis to axis**: the first and last points have r = 0 exactly (they become single
///   pole vertices) and every other point has r > 0 — a solid of revolution (bottle, cap)
///   or, with a profile that runs out along the bottom, up the outer wall, over the rim,
///   down the inner wall and in along the inner bottom, a thick-walled vessel (cup, bowl);
/// - **closed loop**: no point on the axis; the last point joins the first (a ring,
///   torus-like).
///
/// # Errors
/// [`ShapeError::InvalidParameter`] for fewer than 3 segments or profile points,
/// non-finite or negative radii, a pole in the middle or at one end only, or two
/// consecutive equal points (they would make zero-area faces).
pub fn revolve(profile: &[[f32; 2]], segments: u32) -> Result<TriMesh, ShapeError> {
    const WHAT: &str = "revolve profile";
    if segments < 3 {
        return Err(invalid(
            WHAT,
            format!("needs at least 3 segments, got {segments}"),
        ));
    }
    let (Some(first), Some(last)) = (profile.first(), profile.last()) else {
        return Err(invalid(WHAT, "is empty"));
    };
    if profile.len() < 3 {
        return Err(invalid(
            WHAT,
            format!("needs at least 3 points, got {}", profile.len()),
        ));
    }
    if let Some(i) = profile.iter().position(|&p| !finite2(p) || p[0] < 0.0) {
        return Err(invalid(
            WHAT,
            format!("point {i} is not finite or has r < 0"),
        ));
    }
    let poles = (first[0] == 0.0, last[0] == 0.0);
    if poles.0 != poles.1 {
        return Err(invalid(
            WHAT,
            "only one end lies on the axis (both or neither must)",
        ));
    }
    let closed_loop = !poles.0;
    let interior = &profile[1..profile.len() - 1];
    if let Some(i) = interior.iter().position(|p| p[0] == 0.0) {
        return Err(invalid(WHAT, format!("point {} lies on the axis", i + 1)));
    }
    let pairs = profile.len() - usize::from(!closed_loop);
    for i in 0..pairs {
        let (a, b) = (profile[i], profile[(i + 1) % profile.len()]);
        if Vec2::from(a).distance(Vec2::from(b)) <= COINCIDENT {
            return Err(invalid(WHAT, format!("points {i} and {} coincide", i + 1)));
        }
    }

    let s = segments;
    let mut vertices = Vec::new();
    // Index of each profile point's first vertex, and whether it is a pole.
    let mut rings = Vec::with_capacity(profile.len());
    for p in profile {
        let start = vertices.len() as u32;
        if p[0] == 0.0 {
            vertices.push([0.0, p[1], 0.0]);
            rings.push((start, true));
        } else {
            for j in 0..s {
                let t = std::f32::consts::TAU * j as f32 / s as f32;
                vertices.push([p[0] * t.cos(), p[1], p[0] * t.sin()]);
            }
            rings.push((start, false));
        }
    }
    let mut faces = Vec::new();
    for i in 0..pairs {
        let (a, pole_a) = rings[i];
        let (b, pole_b) = rings[(i + 1) % rings.len()];
        for j in 0..s {
            let k = (j + 1) % s;
            match (pole_a, pole_b) {
                (false, false) => {
                    faces.push([a + j, b + j, b + k]);
                    faces.push([a + j, b + k, a + k]);
                }
                (true, false) => faces.push([a, b + j, b + k]),
                (false, true) => faces.push([a + j, b, a + k]),
                // Rejected above: two poles are never consecutive (interior r > 0).
                (true, true) => {}
            }
        }
    }
    let mut mesh = TriMesh {
        vertices,
        faces,
        ..TriMesh::default()
    };
    orient_outward(&mut mesh);
    Ok(mesh)
}

/// Elliptic cross-section of a swept tube, metres.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Section {
    /// Half-axis along the frame normal (the path's `normal_hint` direction).
    pub half_width: f32,
    /// Half-axis along the binormal (tangent × normal).
    pub half_height: f32,
}

/// How a swept tube ends.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum TubeEnds {
    /// Open path, each end closed by a flat cap (a mug handle whose ends sink into the wall).
    Capped,
    /// The path is a loop; its last point joins the first (a ring).
    Closed,
}

/// A tube swept along a polyline.
#[derive(Debug, Clone, PartialEq)]
pub struct Tube {
    /// Centre line, metres; consecutive points distinct.
    pub path: Vec<Vec3>,
    /// Cross-section.
    pub section: Section,
    /// Per-point scale of the section (empty = 1 everywhere), for tapered handles.
    pub scales: Vec<f32>,
    /// Direction the section's width axis should follow at the start; it is carried along
    /// the path by parallel transport (no twist), so a planar path with an out-of-plane
    /// hint keeps the width perpendicular to its plane.
    pub normal_hint: Vec3,
    /// Vertices around each ring (at least 3).
    pub sides: u32,
    /// Capped ends or a closed loop.
    pub ends: TubeEnds,
}

/// Sweeps `tube.section` along `tube.path` with rotation-minimising frames.
///
/// The caller keeps the path's radius of curvature above the section size (a sharper bend
/// would make the tube cross itself; the mesh would still be closed but not embedded).
///
/// # Errors
/// [`ShapeError::InvalidParameter`] for fewer than 2 path points (3 for a loop), fewer
/// than 3 sides, non-positive or non-finite section sizes or scales, a `scales` length
/// that differs from the path's, or a path that doubles back on itself.
pub fn sweep_tube(tube: &Tube) -> Result<TriMesh, ShapeError> {
    const WHAT: &str = "tube";
    let path = &tube.path;
    let n = path.len();
    let closed = tube.ends == TubeEnds::Closed;
    if n < 2 + usize::from(closed) {
        return Err(invalid(WHAT, format!("path has too few points ({n})")));
    }
    if tube.sides < 3 {
        return Err(invalid(
            WHAT,
            format!("needs at least 3 sides, got {}", tube.sides),
        ));
    }
    let positive = |x: f32| x.is_finite() && x > 0.0;
    if !positive(tube.section.half_width) || !positive(tube.section.half_height) {
        return Err(invalid(
            WHAT,
            "section half-axes must be positive and finite",
        ));
    }
    if !tube.scales.is_empty() && tube.scales.len() != n {
        return Err(invalid(
            WHAT,
            format!("{} scales for {n} path points", tube.scales.len()),
        ));
    }
    if !tube.scales.iter().all(|&s| positive(s)) {
        return Err(invalid(WHAT, "scales must be positive and finite"));
    }
    if !path.iter().all(|p| p.is_finite()) {
        return Err(invalid(WHAT, "path has a non-finite point"));
    }

    // Tangents: central differences inside, one-sided at open ends.
    let mut tangents = Vec::with_capacity(n);
    for i in 0..n {
        let (prev, next) = if closed {
            (path[(i + n - 1) % n], path[(i + 1) % n])
        } else {
            (path[i.saturating_sub(1)], path[(i + 1).min(n - 1)])
        };
        let t = (next - prev).normalize_or_zero();
        if t == Vec3::ZERO {
            return Err(invalid(
                WHAT,
                format!("path doubles back or repeats at point {i}"),
            ));
        }
        tangents.push(t);
    }
    // Parallel transport of the normal: rotate it by the rotation taking one tangent to
    // the next (rotation-minimising, so the section does not twist).
    let t0 = tangents[0];
    let mut normal = tube.normal_hint - tube.normal_hint.dot(t0) * t0;
    normal = normal
        .try_normalize()
        .unwrap_or_else(|| t0.any_orthonormal_vector());
    let mut normals = Vec::with_capacity(n);
    normals.push(normal);
    for i in 1..n {
        let q = Quat::from_rotation_arc(tangents[i - 1], tangents[i]);
        let t = tangents[i];
        let m = q * normals[i - 1];
        normals.push((m - m.dot(t) * t).normalize_or(t.any_orthonormal_vector()));
    }
    if closed {
        // Transport once more back to the start and spread the mismatch (holonomy) over
        // the loop so the last ring meets the first without a jump.
        let q = Quat::from_rotation_arc(tangents[n - 1], t0);
        let back = q * normals[n - 1];
        let angle = t0.dot(normals[0].cross(back)).atan2(normals[0].dot(back));
        for (i, nrm) in normals.iter_mut().enumerate() {
            let twist = Quat::from_axis_angle(tangents[i], -angle * i as f32 / n as f32);
            *nrm = twist * *nrm;
        }
    }

    let s = tube.sides;
    let (a, b) = (tube.section.half_width, tube.section.half_height);
    let mut vertices = Vec::with_capacity(n * s as usize + 2);
    for i in 0..n {
        let scale = tube.scales.get(i).copied().unwrap_or(1.0);
        let binormal = tangents[i].cross(normals[i]);
        for j in 0..s {
            let th = std::f32::consts::TAU * j as f32 / s as f32;
            let p = path[i] + scale * (a * th.cos() * normals[i] + b * th.sin() * binormal);
            vertices.push(p.to_array());
        }
    }
    let mut faces = Vec::new();
    let strips = if closed { n } else { n - 1 };
    for i in 0..strips {
        let ra = (i * s as usize) as u32;
        let rb = (((i + 1) % n) * s as usize) as u32;
        for j in 0..s {
            let k = (j + 1) % s;
            faces.push([ra + j, rb + j, rb + k]);
            faces.push([ra + j, rb + k, ra + k]);
        }
    }
    if !closed {
        let start = vertices.len() as u32;
        vertices.push(path[0].to_array());
        let end = start + 1;
        vertices.push(path[n - 1].to_array());
        let last = ((n - 1) * s as usize) as u32;
        for j in 0..s {
            let k = (j + 1) % s;
            faces.push([start, j, k]);
            faces.push([last + j, end, last + k]);
        }
    }
    let mut mesh = TriMesh {
        vertices,
        faces,
        ..TriMesh::default()
    };
    orient_outward(&mut mesh);
    Ok(mesh)
}

/// How the edges of a box are finished.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Edges {
    /// Plain box.
    Sharp,
    /// Edges and corners rounded with `radius`, `segments` steps per quarter circle.
    Round {
        /// Fillet radius, metres (less than the smallest half-extent).
        radius: f32,
        /// Steps per quarter circle (at least 1).
        segments: u32,
    },
    /// Edges cut by a 45° chamfer of width `size` (and corners by a triangle).
    Bevel {
        /// Chamfer leg, metres (less than the smallest half-extent).
        size: f32,
    },
}

/// A box centred at the origin with half-extents `half`, its edges finished as `edges`.
///
/// Built as a lattice on the cube's surface whose points are pushed out from an inner box
/// by the fillet radius (Euclidean norm for round edges, L1 norm for chamfers); lattice
/// points on shared edges are shared vertices, so the result is closed.
///
/// # Errors
/// [`ShapeError::InvalidParameter`] for non-positive half-extents, a radius or chamfer
/// not in (0, smallest half-extent), or 0 segments.
pub fn rounded_box(half: Vec3, edges: Edges) -> Result<TriMesh, ShapeError> {
    const WHAT: &str = "box";
    if !(half.is_finite() && half.min_element() > 0.0) {
        return Err(invalid(
            WHAT,
            format!("half-extents must be positive, got {half}"),
        ));
    }
    let (radius, segments, round) = match edges {
        Edges::Sharp => (0.0, 0, false),
        Edges::Round { radius, segments } => (radius, segments, true),
        Edges::Bevel { size } => (size, 1, false),
    };
    if edges != Edges::Sharp {
        if !(radius.is_finite() && radius > 0.0 && radius < half.min_element()) {
            return Err(invalid(
                WHAT,
                format!(
                    "edge radius {radius} must lie in (0, {})",
                    half.min_element()
                ),
            ));
        }
        if segments == 0 {
            return Err(invalid(WHAT, "round edges need at least 1 segment"));
        }
    }
    // Lattice coordinates per axis: the band [-h, -(h - r)], the flat middle, and the
    // band [h - r, h]; a sharp box has just the two faces.
    let axis_values = |h: f32| -> Vec<f32> {
        if radius == 0.0 {
            return vec![-h, h];
        }
        let inner = h - radius;
        let mut v: Vec<f32> = (0..segments)
            .map(|k| -h + radius * k as f32 / segments as f32)
            .collect();
        v.push(-inner);
        v.push(inner);
        v.extend((1..=segments).map(|k| inner + radius * k as f32 / segments as f32));
        v
    };
    let values = [
        axis_values(half.x),
        axis_values(half.y),
        axis_values(half.z),
    ];
    let inner = half - Vec3::splat(radius);
    let place = |q: Vec3| -> Vec3 {
        if radius == 0.0 {
            return q;
        }
        let c = q.clamp(-inner, inner);
        let d = q - c;
        let norm = if round {
            d.length()
        } else {
            d.x.abs() + d.y.abs() + d.z.abs()
        };
        // On the cube's surface one coordinate is at ±h, so |d| ≥ r > 0.
        c + d * (radius / norm)
    };
    let n = values[0].len();
    let mut index = vec![u32::MAX; n * n * n];
    let mut vertices = Vec::new();
    let mut vertex = |ijk: [usize; 3], vertices: &mut Vec<[f32; 3]>| -> u32 {
        let slot = &mut index[(ijk[0] * n + ijk[1]) * n + ijk[2]];
        if *slot == u32::MAX {
            *slot = vertices.len() as u32;
            let q = Vec3::new(values[0][ijk[0]], values[1][ijk[1]], values[2][ijk[2]]);
            vertices.push(place(q).to_array());
        }
        *slot
    };
    let mut faces = Vec::new();
    for axis in 0..3 {
        // (axis, b, c) cyclic, so e_b × e_c = e_axis: quads in (b, c) order face +axis.
        let (b, c) = ((axis + 1) % 3, (axis + 2) % 3);
        for (fixed, outward) in [(0, false), (n - 1, true)] {
            for u in 0..n - 1 {
                for v in 0..n - 1 {
                    let mut corner = |du: usize, dv: usize| {
                        let mut ijk = [0; 3];
                        ijk[axis] = fixed;
                        ijk[b] = u + du;
                        ijk[c] = v + dv;
                        vertex(ijk, &mut vertices)
                    };
                    let q00 = corner(0, 0);
                    let q10 = corner(1, 0);
                    let q11 = corner(1, 1);
                    let q01 = corner(0, 1);
                    if outward {
                        faces.push([q00, q10, q11]);
                        faces.push([q00, q11, q01]);
                    } else {
                        faces.push([q00, q11, q10]);
                        faces.push([q00, q01, q11]);
                    }
                }
            }
        }
    }
    let mut mesh = TriMesh {
        vertices,
        faces,
        ..TriMesh::default()
    };
    orient_outward(&mut mesh);
    Ok(mesh)
}

/// Extrudes a simple polygon in the x-y plane (either winding, metres) along z from `z0`
/// to `z1` (a knife or spatula blade, a trigger). The caps are triangulated by ear
/// clipping.
///
/// # Errors
/// [`ShapeError::InvalidParameter`] for fewer than 3 points, repeated consecutive points,
/// zero area, `z1 <= z0`, or a self-intersecting outline (no ear can be cut).
pub fn extrude(polygon: &[[f32; 2]], z0: f32, z1: f32) -> Result<TriMesh, ShapeError> {
    const WHAT: &str = "extruded polygon";
    let n = polygon.len();
    if n < 3 {
        return Err(invalid(WHAT, format!("needs at least 3 points, got {n}")));
    }
    if !(z0.is_finite() && z1.is_finite() && z1 > z0) {
        return Err(invalid(WHAT, format!("needs z0 < z1, got {z0} and {z1}")));
    }
    if !polygon.iter().all(|&p| finite2(p)) {
        return Err(invalid(WHAT, "has a non-finite point"));
    }
    let mut pts: Vec<Vec2> = polygon.iter().map(|&p| Vec2::from(p)).collect();
    for i in 0..n {
        if pts[i].distance(pts[(i + 1) % n]) <= COINCIDENT {
            return Err(invalid(
                WHAT,
                format!("points {i} and {} coincide", (i + 1) % n),
            ));
        }
    }
    let area: f32 = (0..n)
        .map(|i| pts[i].perp_dot(pts[(i + 1) % n]))
        .sum::<f32>()
        / 2.0;
    if area.abs() <= f32::EPSILON * 1e-3 {
        return Err(invalid(WHAT, "has zero area"));
    }
    if area < 0.0 {
        pts.reverse();
    }
    let cap = ear_clip(&pts).ok_or_else(|| invalid(WHAT, "is not simple (self-intersecting)"))?;

    // Bottom ring 0..n at z0, top ring n..2n at z1.
    let mut vertices: Vec<[f32; 3]> = pts.iter().map(|p| [p.x, p.y, z0]).collect();
    vertices.extend(pts.iter().map(|p| [p.x, p.y, z1]));
    let top = n as u32;
    let mut faces = Vec::with_capacity(2 * cap.len() + 2 * n);
    for t in &cap {
        faces.push([t[0] + top, t[1] + top, t[2] + top]);
        faces.push([t[0], t[2], t[1]]);
    }
    for i in 0..n as u32 {
        let j = (i + 1) % n as u32;
        // Counter-clockwise outline: the outside is on the right of each edge.
        faces.push([i, j, j + top]);
        faces.push([i, j + top, i + top]);
    }
    let mut mesh = TriMesh {
        vertices,
        faces,
        ..TriMesh::default()
    };
    orient_outward(&mut mesh);
    Ok(mesh)
}

/// Ear clipping of a counter-clockwise simple polygon, choosing at each step the ear with
/// the largest smallest angle (fewer slivers). Hand-written: outlines here have tens of
/// points, where O(n³) is instant and a triangulation crate would be a dependency for
/// forty lines. `None` when no ear exists (the outline is not simple).
fn ear_clip(pts: &[Vec2]) -> Option<Vec<[u32; 3]>> {
    let mut remaining: Vec<usize> = (0..pts.len()).collect();
    let mut triangles = Vec::with_capacity(pts.len() - 2);
    let min_angle_cos = |a: Vec2, b: Vec2, c: Vec2| -> f32 {
        // Largest cosine among the three corners = smallest angle.
        let corner = |p: Vec2, q: Vec2, r: Vec2| (q - p).normalize().dot((r - p).normalize());
        corner(a, b, c).max(corner(b, c, a)).max(corner(c, a, b))
    };
    while remaining.len() > 3 {
        let m = remaining.len();
        let mut best: Option<(usize, f32)> = None;
        for k in 0..m {
            let (ia, ib, ic) = (
                remaining[(k + m - 1) % m],
                remaining[k],
                remaining[(k + 1) % m],
            );
            let (a, b, c) = (pts[ia], pts[ib], pts[ic]);
            let convex = (b - a).perp_dot(c - b) > 0.0;
            if !convex {
                continue;
            }
            let blocked = remaining.iter().any(|&i| {
                i != ia && i != ib && i != ic && pts[i] != a && pts[i] != b && pts[i] != c && {
                    let p = pts[i];
                    (b - a).perp_dot(p - a) >= 0.0
                        && (c - b).perp_dot(p - b) >= 0.0
                        && (a - c).perp_dot(p - c) >= 0.0
                }
            });
            if blocked {
                continue;
            }
            let score = min_angle_cos(a, b, c);
            if best.is_none_or(|(_, s)| score < s) {
                best = Some((k, score));
            }
        }
        let (k, _) = best?;
        let m = remaining.len();
        triangles.push([
            remaining[(k + m - 1) % m] as u32,
            remaining[k] as u32,
            remaining[(k + 1) % m] as u32,
        ]);
        remaining.remove(k);
    }
    let [a, b, c] = [remaining[0], remaining[1], remaining[2]];
    if (pts[b] - pts[a]).perp_dot(pts[c] - pts[b]) <= 0.0 {
        return None;
    }
    triangles.push([a as u32, b as u32, c as u32]);
    Some(triangles)
}

/// Points of a cubic Bézier curve, `samples` + 1 of them including both ends.
#[must_use]
pub fn bezier(p0: Vec3, p1: Vec3, p2: Vec3, p3: Vec3, samples: usize) -> Vec<Vec3> {
    let samples = samples.max(1);
    (0..=samples)
        .map(|i| {
            let t = i as f32 / samples as f32;
            let u = 1.0 - t;
            u * u * u * p0 + 3.0 * u * u * t * p1 + 3.0 * u * t * t * p2 + t * t * t * p3
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Every directed edge once, and its reverse once: closed and consistently oriented.
    fn closed(mesh: &TriMesh) -> bool {
        let mut edges = std::collections::BTreeMap::new();
        for f in &mesh.faces {
            for k in 0..3 {
                *edges.entry((f[k], f[(k + 1) % 3])).or_insert(0) += 1;
            }
        }
        edges
            .iter()
            .all(|(&(a, b), &c)| c == 1 && edges.get(&(b, a)) == Some(&1))
    }

    #[test]
    fn box_volume_and_closure() {
        let half = Vec3::new(0.05, 0.02, 0.01);
        let sharp = rounded_box(half, Edges::Sharp).unwrap();
        assert!(closed(&sharp));
        assert!((signed_volume(&sharp) - 0.1 * 0.04 * 0.02).abs() < 1e-9);
        let round = rounded_box(
            half,
            Edges::Round {
                radius: 0.005,
                segments: 4,
            },
        )
        .unwrap();
        assert!(closed(&round));
        let v = signed_volume(&round);
        assert!(v > 0.0 && v < 0.1 * 0.04 * 0.02);
        let bevel = rounded_box(half, Edges::Bevel { size: 0.004 }).unwrap();
        assert!(closed(&bevel));
        // A chamfer of leg s loses a prism of section s²/2 along each edge's straight part
        // and 5/6 s³ at each corner: in all s²/2·4·Σ(2h − 2s) + 8·5/6·s³.
        let s = 0.004f64;
        let lost = 2.0 * s * s * (0.1 + 0.04 + 0.02 - 6.0 * s) + 20.0 / 3.0 * s * s * s;
        assert!((0.1 * 0.04 * 0.02 - signed_volume(&bevel) - lost).abs() < 1e-10);
    }

    #[test]
    fn revolve_cylinder_volume_and_ring() {
        let r = 0.03;
        let h = 0.1;
        let cyl = revolve(&[[0.0, 0.0], [r, 0.0], [r, h], [0.0, h]], 64).unwrap();
        assert!(closed(&cyl));
        let exact = std::f64::consts::PI * f64::from(r * r * h);
        // A 64-gon holds sin(2π/64)·64/(2π) of the circle's area.
        let ratio = signed_volume(&cyl) / exact;
        assert!((ratio - 0.9984).abs() < 1e-3, "{ratio}");
        // Reversed profile: same solid, still outward.
        let rev = revolve(&[[0.0, h], [r, h], [r, 0.0], [0.0, 0.0]], 64).unwrap();
        assert!((signed_volume(&rev) - signed_volume(&cyl)).abs() < 1e-12);
        // A square ring.
        let ring = revolve(&[[0.02, 0.0], [0.03, 0.0], [0.03, 0.01], [0.02, 0.01]], 32).unwrap();
        assert!(closed(&ring) && signed_volume(&ring) > 0.0);
        assert!(revolve(&[[0.0, 0.0], [0.01, 0.0], [0.01, 0.1]], 16).is_err());
        assert!(revolve(&[[0.0, 0.0], [0.01, 0.0], [0.01, 0.0], [0.0, 0.1]], 16).is_err());
    }

    #[test]
    fn tubes_close_and_keep_their_section() {
        let arc: Vec<Vec3> = (0..=16)
            .map(|i| {
                let t = std::f32::consts::PI * i as f32 / 16.0;
                Vec3::new(0.03 * t.sin(), 0.03 * t.cos(), 0.0)
            })
            .collect();
        let tube = Tube {
            path: arc.clone(),
            section: Section {
                half_width: 0.006,
                half_height: 0.004,
            },
            scales: Vec::new(),
            normal_hint: Vec3::Z,
            sides: 12,
            ends: TubeEnds::Capped,
        };
        let mesh = sweep_tube(&tube).unwrap();
        assert!(closed(&mesh) && signed_volume(&mesh) > 0.0);
        // The width axis stays along z (parallel transport of an out-of-plane normal).
        let zmax = mesh.vertices.iter().map(|v| v[2]).fold(0.0f32, f32::max);
        assert!((zmax - 0.006).abs() < 1e-5, "{zmax}");
        let ring: Vec<Vec3> = (0..24)
            .map(|i| {
                let t = std::f32::consts::TAU * i as f32 / 24.0;
                Vec3::new(0.05 * t.cos(), 0.0, 0.05 * t.sin())
            })
            .collect();
        let torus = sweep_tube(&Tube {
            path: ring,
            ends: TubeEnds::Closed,
            ..tube
        })
        .unwrap();
        assert!(closed(&torus) && signed_volume(&torus) > 0.0);
    }

    #[test]
    fn extrusion_of_a_concave_outline() {
        // An L shape, clockwise: area 3 (unit squares), extruded 0.5.
        let l = [
            [0.0, 0.0],
            [0.0, 2.0],
            [1.0, 2.0],
            [1.0, 1.0],
            [2.0, 1.0],
            [2.0, 0.0],
        ];
        let mesh = extrude(&l, 0.0, 0.5).unwrap();
        assert!(closed(&mesh));
        assert!((signed_volume(&mesh) - 1.5).abs() < 1e-6);
        let bow = [[0.0, 0.0], [1.0, 1.0], [1.0, 0.0], [0.0, 1.0]];
        assert!(extrude(&bow, 0.0, 1.0).is_err());
    }

    #[test]
    fn mirroring_keeps_faces_outward() {
        let b = rounded_box(Vec3::new(0.01, 0.02, 0.03), Edges::Sharp).unwrap();
        let m = transformed(&b, Affine3A::from_scale(Vec3::new(-1.0, 1.0, 1.0)));
        assert!(signed_volume(&m) > 0.0);
    }
}
