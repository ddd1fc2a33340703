//! Vertices of a 3D convex hull: quickhull in f64 on Shewchuk's exact orientation predicate
//! (`robust::orient3d`).
//!
//! Hand-written rather than parry's `transformation::convex_hull` because on HPR's flipped
//! point sets (a thin cap on a sphere of radius ≈ 2R plus the camera, many near-coplanar
//! facets) parry, which works in f32 with tolerances, is both slow and wrong: on the
//! bench input (100k-point sample of `robosuite_bottle.stl`, camera 0.5 m away, γ = 1.5)
//! it finds 36,323 hull vertices where qhull (`Open3D`'s `hidden_point_removal`) and this
//! module agree on 43,152 (43,151 points and the camera), and it takes ≈ 250 ms against
//! ≈ 50 ms here (`benches/sampling_hpr_depth.rs`, `hpr/parry3d_hull_100000`). Exact
//! predicates make every "is this point above that facet" decision consistent, so the
//! hull stays convex and closed whatever the input's conditioning; only the choice of the
//! next point (the farthest) uses rounded plane distances, which affects speed, not the
//! result.
//!
//! Points exactly coplanar with a facet are treated as not above it, so a point lying
//! exactly on the hull's surface (not at a corner) is not reported, and of coincident
//! points at most one is.

use robust::{Coord3D, orient3d};

/// Why no hull could be built.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub(crate) enum HullError {
    /// Fewer than four points.
    #[error("fewer than 4 points")]
    TooFew,
    /// 2³² points or more (faces index them with u32).
    #[error("2^32 points or more")]
    TooMany,
    /// All points are the same point.
    #[error("all points coincide")]
    Coincident,
    /// All points lie on one line.
    #[error("all points are collinear")]
    Collinear,
    /// All points lie on one plane.
    #[error("all points are coplanar")]
    Coplanar,
    /// The horizon seen from a point was not a simple loop. Cannot happen with exact
    /// predicates on a convex hull; kept as a guard so a bug surfaces as an error (the
    /// caller retries on slightly perturbed input) instead of a corrupt hull.
    #[error("inconsistent hull topology while inserting point {0}")]
    Inconsistent(usize),
}

const NONE: u32 = u32::MAX;

struct Face {
    /// Counter-clockwise seen from outside.
    v: [u32; 3],
    /// `adj[s]` is the face across edge `(v[s], v[s + 1])`.
    adj: [u32; 3],
    /// First vertex, rounded normal `(b − a) × (c − a)` and the error-bound weights of
    /// `n·(q − a)` (see [`Hull::side`]).
    a: [f64; 3],
    n: [f64; 3],
    perm: [f64; 3],
    /// Points strictly above this face and assigned to it (each point to one face).
    outside: Vec<u32>,
    /// The outside point farthest from the plane, and its (unnormalised) distance.
    far: u32,
    far_d: f64,
    alive: bool,
    /// Visit stamp of the visibility search, and its result for that stamp.
    stamp: u32,
    visible: bool,
}

struct Hull<'a> {
    pts: &'a [[f64; 3]],
    faces: Vec<Face>,
    free: Vec<u32>,
    pool: Vec<Vec<u32>>,
    stamp: u32,
    /// Per vertex: (stamp, new face whose horizon edge starts at this vertex).
    head: Vec<(u32, u32)>,
}

fn coord(p: [f64; 3]) -> Coord3D<f64> {
    Coord3D {
        x: p[0],
        y: p[1],
        z: p[2],
    }
}

fn sub(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}

fn cross(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    ]
}

fn dot(a: [f64; 3], b: [f64; 3]) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

/// Exact: positive when `d` is below the plane of counter-clockwise `(a, b, c)`.
fn orient(pts: &[[f64; 3]], a: u32, b: u32, c: u32, d: u32) -> f64 {
    orient3d(
        coord(pts[a as usize]),
        coord(pts[b as usize]),
        coord(pts[c as usize]),
        coord(pts[d as usize]),
    )
}

impl Hull<'_> {
    /// `Some(h)` with `h > 0` proportional to the height of `p` above face `f` when `p` is
    /// strictly above it, `None` otherwise; the sign is exact.
    ///
    /// Semi-static filter: `h = n·(q − a)` with the face's rounded normal; its rounding
    /// error is below `16ε Σ|w_i| perm_i` (first-order analysis of the three differences,
    /// the cross product and the dot product, ≈ 9ε, doubled for margin), so only
    /// near-coplanar cases fall through to Shewchuk's adaptive exact `orient3d`. This
    /// halves the cost of the test that dominates the hull.
    fn side(&self, f: u32, p: u32) -> Option<f64> {
        const BOUND: f64 = 16.0 * f64::EPSILON / 2.0;
        let face = &self.faces[f as usize];
        let q = self.pts[p as usize];
        let w = sub(q, face.a);
        let h = dot(face.n, w);
        let bound = BOUND
            * (w[0].abs() * face.perm[0] + w[1].abs() * face.perm[1] + w[2].abs() * face.perm[2]);
        if h > bound {
            Some(h)
        } else if h < -bound {
            None
        } else {
            let [a, b, c] = face.v;
            (orient(self.pts, a, b, c, p) < 0.0).then_some(h.max(f64::MIN_POSITIVE))
        }
    }

    fn new_face(&mut self, v: [u32; 3]) -> u32 {
        let [a, b, c] = v.map(|i| self.pts[i as usize]);
        let (u, w) = (sub(b, a), sub(c, a));
        let face = Face {
            v,
            adj: [NONE; 3],
            a,
            n: cross(u, w),
            perm: [
                (u[1] * w[2]).abs() + (u[2] * w[1]).abs(),
                (u[2] * w[0]).abs() + (u[0] * w[2]).abs(),
                (u[0] * w[1]).abs() + (u[1] * w[0]).abs(),
            ],
            outside: self.pool.pop().unwrap_or_default(),
            far: NONE,
            far_d: f64::NEG_INFINITY,
            alive: true,
            stamp: 0,
            visible: false,
        };
        if let Some(i) = self.free.pop() {
            self.faces[i as usize] = face;
            i
        } else {
            self.faces.push(face);
            (self.faces.len() - 1) as u32
        }
    }

    /// Adds `p`, at height `d` above `f`, to `f`'s outside set.
    fn assign(&mut self, f: u32, p: u32, d: f64) {
        let face = &mut self.faces[f as usize];
        if d > face.far_d {
            face.far = p;
            face.far_d = d;
        }
        face.outside.push(p);
    }

    /// Inserts the farthest outside point of `f`: removes the faces it sees, cones the
    /// horizon to it and hands the orphaned outside points to the new faces (listed in
    /// `scratch.new_faces`).
    fn insert(&mut self, f: u32, scratch: &mut Scratch) -> Result<(), HullError> {
        let p = self.faces[f as usize].far;
        self.stamp = self.stamp.wrapping_add(1);
        let stamp = self.stamp;
        let Scratch {
            visible,
            stack,
            horizon,
            orphans,
            new_faces,
        } = scratch;
        visible.clear();
        stack.clear();
        horizon.clear();
        orphans.clear();
        new_faces.clear();

        // Faces seen from p form a connected patch around f (exact predicates).
        {
            let face = &mut self.faces[f as usize];
            face.stamp = stamp;
            face.visible = true;
        }
        visible.push(f);
        stack.push(f);
        while let Some(g) = stack.pop() {
            for s in 0..3 {
                let h = self.faces[g as usize].adj[s];
                if self.faces[h as usize].stamp != stamp {
                    let vis = self.side(h, p).is_some();
                    let face = &mut self.faces[h as usize];
                    face.stamp = stamp;
                    face.visible = vis;
                    if vis {
                        visible.push(h);
                        stack.push(h);
                    }
                }
            }
        }
        // Horizon edges: from a seen face to an unseen neighbour, in the seen face's order.
        for &g in visible.iter() {
            let face = &self.faces[g as usize];
            for s in 0..3 {
                let h = face.adj[s];
                if !self.faces[h as usize].visible {
                    let (u, w) = (face.v[s], face.v[(s + 1) % 3]);
                    let hv = self.faces[h as usize].v;
                    let sh = (0..3)
                        .find(|&t| hv[t] == w && hv[(t + 1) % 3] == u)
                        .ok_or(HullError::Inconsistent(p as usize))?;
                    horizon.push((u, w, h, sh));
                }
            }
        }
        // Retire the seen faces, keeping their outside points.
        for &g in visible.iter() {
            let face = &mut self.faces[g as usize];
            face.alive = false;
            face.visible = false;
            let mut out = std::mem::take(&mut face.outside);
            orphans.extend(out.iter().copied().filter(|&q| q != p));
            out.clear();
            self.pool.push(out);
            self.free.push(g);
        }
        // Cone the horizon to p: face (u, w, p) per horizon edge (u, w).
        for &(u, w, h, sh) in horizon.iter() {
            let nf = self.new_face([u, w, p]);
            self.faces[nf as usize].adj[0] = h;
            self.faces[h as usize].adj[sh] = nf;
            let head = &mut self.head[u as usize];
            if head.0 == stamp {
                return Err(HullError::Inconsistent(p as usize));
            }
            *head = (stamp, nf);
            new_faces.push(nf);
        }
        for &nf in new_faces.iter() {
            let w = self.faces[nf as usize].v[1];
            let (st, next) = self.head[w as usize];
            if st != stamp {
                return Err(HullError::Inconsistent(p as usize));
            }
            // Edge (w, p) of nf is edge (p, w) of the face whose horizon edge starts at w.
            self.faces[nf as usize].adj[1] = next;
            self.faces[next as usize].adj[2] = nf;
        }
        for &q in orphans.iter() {
            if let Some((nf, d)) = new_faces
                .iter()
                .find_map(|&nf| self.side(nf, q).map(|d| (nf, d)))
            {
                self.assign(nf, q, d);
            }
        }
        Ok(())
    }
}

#[derive(Default)]
struct Scratch {
    visible: Vec<u32>,
    stack: Vec<u32>,
    horizon: Vec<(u32, u32, u32, usize)>,
    orphans: Vec<u32>,
    new_faces: Vec<u32>,
}

/// The initial tetrahedron: two extremes on the widest axis, the point farthest from their
/// line, the point farthest from that plane (exactly).
fn simplex(pts: &[[f64; 3]]) -> Result<[u32; 4], HullError> {
    let mut lo = [0usize; 3];
    let mut hi = [0usize; 3];
    for (i, p) in pts.iter().enumerate() {
        for k in 0..3 {
            if p[k] < pts[lo[k]][k] {
                lo[k] = i;
            }
            if p[k] > pts[hi[k]][k] {
                hi[k] = i;
            }
        }
    }
    let axis = (0..3)
        .max_by(|&a, &b| {
            (pts[hi[a]][a] - pts[lo[a]][a]).total_cmp(&(pts[hi[b]][b] - pts[lo[b]][b]))
        })
        .unwrap_or(0);
    let (a, b) = (lo[axis], hi[axis]);
    #[allow(clippy::float_cmp, reason = "exact coincidence is the degeneracy")]
    if pts[a] == pts[b] {
        return Err(HullError::Coincident);
    }
    let ab = sub(pts[b], pts[a]);
    let (mut c, mut best) = (a, 0.0);
    for (i, p) in pts.iter().enumerate() {
        let x = cross(ab, sub(*p, pts[a]));
        let d = dot(x, x);
        if d > best {
            best = d;
            c = i;
        }
    }
    if best <= 0.0 {
        return Err(HullError::Collinear);
    }
    let (a, b, c) = (a as u32, b as u32, c as u32);
    let (mut d, mut best) = (a, 0.0f64);
    for i in 0..pts.len() as u32 {
        let o = orient(pts, a, b, c, i);
        if o.abs() > best {
            best = o.abs();
            d = i;
        }
    }
    if best <= 0.0 {
        return Err(HullError::Coplanar);
    }
    // Make d lie below (a, b, c), so (a, b, c) is counter-clockwise from outside.
    if orient(pts, a, b, c, d) > 0.0 {
        Ok([a, b, c, d])
    } else {
        Ok([a, c, b, d])
    }
}

/// Whether `pts` span 3D (exactly), with the degeneracy otherwise.
pub(crate) fn check_spans_3d(pts: &[[f64; 3]]) -> Result<(), HullError> {
    if pts.len() < 4 {
        return Err(HullError::TooFew);
    }
    simplex(pts).map(|_| ())
}

/// Indices (ascending) of the points that are vertices of the convex hull of `pts`.
///
/// # Errors
/// Fewer than four points, or points that do not span 3D.
pub(crate) fn hull_vertices(pts: &[[f64; 3]]) -> Result<Vec<usize>, HullError> {
    if pts.len() < 4 {
        return Err(HullError::TooFew);
    }
    if pts.len() >= u32::MAX as usize {
        // u32 indices keep faces small; no HPR input comes near this.
        return Err(HullError::TooMany);
    }
    let [a, b, c, d] = simplex(pts)?;
    let mut hull = Hull {
        pts,
        faces: Vec::with_capacity(2 * pts.len().min(1 << 20) + 8),
        free: Vec::new(),
        pool: Vec::new(),
        stamp: 0,
        head: vec![(0, NONE); pts.len()],
    };
    // With d below (a, b, c) these four are counter-clockwise from outside (each face's
    // opposite vertex is below it: orient3d is alternating in its arguments).
    let tet = [[a, b, c], [b, a, d], [c, b, d], [a, c, d]];
    for v in tet {
        hull.new_face(v);
    }
    // Adjacency of the tetrahedron: the face holding the reversed edge.
    for f in 0..4 {
        for s in 0..3 {
            let (u, w) = (tet[f][s], tet[f][(s + 1) % 3]);
            let g = (0..4)
                .find(|&g| (0..3).any(|t| tet[g][t] == w && tet[g][(t + 1) % 3] == u))
                .ok_or(HullError::Inconsistent(u as usize))?;
            hull.faces[f].adj[s] = g as u32;
        }
    }
    for i in 0..pts.len() as u32 {
        if i == a || i == b || i == c || i == d {
            continue;
        }
        if let Some((f, d)) = (0..4u32).find_map(|f| hull.side(f, i).map(|d| (f, d))) {
            hull.assign(f, i, d);
        }
    }
    let mut pending: Vec<u32> = (0..4)
        .filter(|&f| !hull.faces[f as usize].outside.is_empty())
        .collect();
    let mut scratch = Scratch::default();
    while let Some(f) = pending.pop() {
        let face = &hull.faces[f as usize];
        if !face.alive || face.outside.is_empty() {
            continue;
        }
        hull.insert(f, &mut scratch)?;
        pending.extend(
            scratch
                .new_faces
                .iter()
                .copied()
                .filter(|&nf| !hull.faces[nf as usize].outside.is_empty()),
        );
    }
    let mut is_vertex = vec![false; pts.len()];
    for face in hull.faces.iter().filter(|f| f.alive) {
        for &v in &face.v {
            is_vertex[v as usize] = true;
        }
    }
    Ok((0..pts.len()).filter(|&i| is_vertex[i]).collect())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cube_corners_and_interior() {
        let mut pts = Vec::new();
        for i in 0..8 {
            pts.push([
                f64::from(i & 1),
                f64::from((i >> 1) & 1),
                f64::from((i >> 2) & 1),
            ]);
        }
        // Interior, face-centre and edge-midpoint points are not vertices.
        pts.push([0.5, 0.5, 0.5]);
        pts.push([0.5, 0.5, 1.0]);
        pts.push([0.5, 0.0, 0.0]);
        pts.push([0.2, 0.3, 0.4]);
        assert_eq!(hull_vertices(&pts).unwrap(), (0..8).collect::<Vec<_>>());
    }

    #[test]
    fn grid_with_coplanar_faces() {
        // Every face of a 6×6×6 grid is a plane full of points: only the 8 corners are
        // vertices, whatever the insertion order makes of the coplanar ties.
        let pts: Vec<[f64; 3]> = (0..216)
            .map(|i| [f64::from(i % 6), f64::from((i / 6) % 6), f64::from(i / 36)])
            .collect();
        let corners: Vec<usize> = (0..216)
            .filter(|&i| {
                [i % 6, (i / 6) % 6, i / 36]
                    .iter()
                    .all(|&c| c == 0 || c == 5)
            })
            .collect();
        assert_eq!(hull_vertices(&pts).unwrap(), corners);
    }

    #[test]
    fn random_points_on_sphere_are_all_vertices() {
        // Points on a sphere are all extreme; a few interior points are not.
        let mut pts: Vec<[f64; 3]> = (0..2000)
            .map(|i| {
                let z = 1.0 - (2.0 * f64::from(i) + 1.0) / 2000.0;
                let r = (1.0 - z * z).sqrt();
                let phi = f64::from(i) * 2.399_963_229_728_653;
                [r * phi.cos(), r * phi.sin(), z]
            })
            .collect();
        pts.extend((0..100).map(|i| {
            let t = f64::from(i) / 100.0;
            [0.5 * t, 0.3 - 0.2 * t, -0.4 * t]
        }));
        let v = hull_vertices(&pts).unwrap();
        assert_eq!(v, (0..2000).collect::<Vec<_>>());
    }

    #[test]
    fn degenerate_inputs() {
        assert_eq!(hull_vertices(&[[0.0; 3]; 3]), Err(HullError::TooFew));
        assert_eq!(hull_vertices(&[[1.0; 3]; 5]), Err(HullError::Coincident));
        let line: Vec<[f64; 3]> = (0..6)
            .map(|i| [f64::from(i), 2.0 * f64::from(i), 0.0])
            .collect();
        assert_eq!(hull_vertices(&line), Err(HullError::Collinear));
        let plane: Vec<[f64; 3]> = (0..30)
            .map(|i| [f64::from(i % 5), f64::from(i / 5), 0.25])
            .collect();
        assert_eq!(hull_vertices(&plane), Err(HullError::Coplanar));
    }
}
