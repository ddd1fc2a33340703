//! Selection logic of the viewer, without any UI type: which points of a cloud a screen
//! region covers as seen through a [`Camera`], "front points only" tests, and a mask with
//! undo and redo.
//!
//! Screen coordinates are the camera's continuous pixel coordinates, those
//! [`Camera::project`] returns (origin at the image's top-left corner, pixel centres at
//! +½): the app converts pointer positions to them with the viewport's pixel size, so a
//! test can drive this module with a known camera and known points.
//!
//! A selection is stored on its cloud as the mask attribute [`SELECTION_ATTRIBUTE`]; the
//! pipeline's `manual` region detector reads it as the task region.

use glam::Vec3;

use crate::geom::camera::Camera;
use crate::geom::depth::{DepthImage, SplatParams, SplatRadius, render_cloud};
use crate::geom::hpr::{HprError, HprRadius, hpr};

/// Name of the mask attribute a selection is stored in.
pub const SELECTION_ATTRIBUTE: &str = crate::cloud::SELECTION;

/// Undo steps kept per cloud; older ones are dropped.
pub const UNDO_LIMIT: usize = 100;

/// A region of the image, in pixel coordinates.
#[derive(Debug, Clone, PartialEq)]
pub enum Region {
    /// A brush stroke: every point within `radius_px` of the polyline through `path` (a
    /// single entry is a disc).
    Brush {
        /// Centres the brush passed through, in order.
        path: Vec<[f32; 2]>,
        /// Brush radius, pixels.
        radius_px: f32,
    },
    /// A closed polygon (the last vertex joins the first); may be concave or
    /// self-intersecting (even-odd rule).
    Lasso(Vec<[f32; 2]>),
    /// An axis-aligned rectangle between two corners (in any order).
    Rect {
        /// One corner.
        a: [f32; 2],
        /// The opposite corner.
        b: [f32; 2],
    },
}

impl Region {
    /// Whether the image point (`u`, `v`) lies in the region.
    #[must_use]
    pub fn contains(&self, u: f32, v: f32) -> bool {
        match self {
            Self::Brush { path, radius_px } => {
                let r2 = radius_px * radius_px;
                match path.as_slice() {
                    [] => false,
                    [c] => dist2([u, v], *c) <= r2,
                    _ => path
                        .windows(2)
                        .any(|s| segment_dist2([u, v], s[0], s[1]) <= r2),
                }
            }
            Self::Lasso(poly) => point_in_polygon([u, v], poly),
            Self::Rect { a, b } => {
                let (x0, x1) = (a[0].min(b[0]), a[0].max(b[0]));
                let (y0, y1) = (a[1].min(b[1]), a[1].max(b[1]));
                (x0..=x1).contains(&u) && (y0..=y1).contains(&v)
            }
        }
    }
}

fn dist2(p: [f32; 2], q: [f32; 2]) -> f32 {
    (p[0] - q[0]).powi(2) + (p[1] - q[1]).powi(2)
}

/// Squared distance from `p` to the segment `a`–`b`.
fn segment_dist2(p: [f32; 2], a: [f32; 2], b: [f32; 2]) -> f32 {
    let d = [b[0] - a[0], b[1] - a[1]];
    let len2 = d[0] * d[0] + d[1] * d[1];
    let t = if len2 > 0.0 {
        (((p[0] - a[0]) * d[0] + (p[1] - a[1]) * d[1]) / len2).clamp(0.0, 1.0)
    } else {
        0.0
    };
    dist2(p, [a[0] + t * d[0], a[1] + t * d[1]])
}

/// Even-odd point-in-polygon test (crossing number): right for concave and
/// self-intersecting outlines, which a hand-drawn lasso often is.
#[must_use]
pub fn point_in_polygon(p: [f32; 2], poly: &[[f32; 2]]) -> bool {
    if poly.len() < 3 {
        return false;
    }
    let mut inside = false;
    let mut j = poly.len() - 1;
    for (i, &a) in poly.iter().enumerate() {
        let b = poly[j];
        // The half-open test on y counts a vertex on the ray once.
        if (a[1] > p[1]) != (b[1] > p[1]) {
            let x = a[0] + (p[1] - a[1]) / (b[1] - a[1]) * (b[0] - a[0]);
            if p[0] < x {
                inside = !inside;
            }
        }
        j = i;
    }
    inside
}

/// Which points a region may select.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Depth {
    /// Every point projecting into the region, hidden ones too.
    Through,
    /// Only points on the front surface as drawn: the cloud is z-buffered with splats of
    /// `splat_px` radius (what the viewport draws), and a point counts when its depth is
    /// within `tolerance` (relative) plus one splat radius in metres (`splat_px · z / f`)
    /// of the nearest depth at its pixel. The splat term is the depth a neighbour's disc
    /// covering the point can differ by on a surface sloped up to 45°.
    FrontDepth {
        /// Splat radius, pixels (half the drawn point size).
        splat_px: f32,
        /// Relative depth tolerance (0.01 = 1 %).
        tolerance: f32,
    },
    /// Only points Hidden Point Removal finds visible from the eye (Katz et al. 2007):
    /// right for sparse clouds, whose back points show through the gaps between splats.
    FrontHpr {
        /// HPR's γ (`R = max‖p − C‖ · 10^γ`).
        gamma: f32,
    },
}

impl Default for Depth {
    fn default() -> Self {
        Self::FrontDepth {
            splat_px: 1.5,
            tolerance: 0.01,
        }
    }
}

/// Why a selection could not be computed.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SelectionError {
    /// HPR failed (too few or degenerate points).
    #[error("front-only selection by hidden point removal: {0}")]
    Hpr(#[from] HprError),
}

/// Per point: whether the camera sees it under `depth` (all true for [`Depth::Through`]).
///
/// # Errors
/// [`SelectionError::Hpr`] when HPR cannot run on these points.
pub fn visible(
    positions: &[[f32; 3]],
    camera: &Camera,
    depth: Depth,
) -> Result<Vec<bool>, SelectionError> {
    match depth {
        Depth::Through => Ok(vec![true; positions.len()]),
        Depth::FrontDepth {
            splat_px,
            tolerance,
        } => {
            let image = render_cloud(
                positions,
                camera,
                &SplatParams {
                    radius: SplatRadius::Pixels(splat_px.max(0.0)),
                },
            );
            Ok(positions
                .iter()
                .map(|&p| on_front(&image, camera, p, splat_px.max(0.0), tolerance))
                .collect())
        }
        Depth::FrontHpr { gamma } => {
            let eye = camera.pose.position;
            let mut out = vec![false; positions.len()];
            for i in hpr(positions, eye, HprRadius::Gamma(gamma))? {
                out[i] = true;
            }
            Ok(out)
        }
    }
}

/// Whether `p` is within `tolerance` of the z-buffer at its pixel.
fn on_front(
    image: &DepthImage,
    camera: &Camera,
    p: [f32; 3],
    splat_px: f32,
    tolerance: f32,
) -> bool {
    let Some((u, v, z)) = camera.project(Vec3::from(p)) else {
        return false;
    };
    if u < 0.0 || v < 0.0 {
        return false;
    }
    let (x, y) = (u as u32, v as u32);
    if x >= image.width || y >= image.height {
        return false;
    }
    let front = image.at(x, y);
    let splat_m = splat_px * z / camera.intrinsics.fx.abs().max(1e-6);
    front > 0.0 && z <= front * (1.0 + tolerance.max(0.0)) + splat_m
}

/// Indices (ascending) of the points in front of the camera that project into `region`
/// and pass `depth`.
///
/// # Errors
/// [`SelectionError::Hpr`] when [`Depth::FrontHpr`] cannot run on these points.
pub fn select(
    positions: &[[f32; 3]],
    camera: &Camera,
    region: &Region,
    depth: Depth,
) -> Result<Vec<usize>, SelectionError> {
    let inside: Vec<usize> = positions
        .iter()
        .enumerate()
        .filter(|&(_, &p)| {
            camera
                .project(Vec3::from(p))
                .is_some_and(|(u, v, _)| region.contains(u, v))
        })
        .map(|(i, _)| i)
        .collect();
    if inside.is_empty() || depth == Depth::Through {
        return Ok(inside);
    }
    let vis = visible(positions, camera, depth)?;
    Ok(inside.into_iter().filter(|&i| vis[i]).collect())
}

/// The point a click at (`u`, `v`) picks: among points passing `depth` whose projection
/// is within `max_px`, the nearest on screen, ties to the nearer in depth, then the lower
/// index.
///
/// # Errors
/// [`SelectionError::Hpr`] when [`Depth::FrontHpr`] cannot run on these points.
pub fn pick(
    positions: &[[f32; 3]],
    camera: &Camera,
    at: [f32; 2],
    max_px: f32,
    depth: Depth,
) -> Result<Option<usize>, SelectionError> {
    let near: Vec<(usize, f32, f32)> = positions
        .iter()
        .enumerate()
        .filter_map(|(i, &p)| {
            let (u, v, z) = camera.project(Vec3::from(p))?;
            let d2 = dist2([u, v], at);
            (d2 <= max_px * max_px).then_some((i, d2, z))
        })
        .collect();
    if near.is_empty() {
        return Ok(None);
    }
    let vis = if depth == Depth::Through {
        None
    } else {
        Some(visible(positions, camera, depth)?)
    };
    Ok(near
        .into_iter()
        .filter(|&(i, _, _)| vis.as_ref().is_none_or(|v| v[i]))
        .min_by(|a, b| a.1.total_cmp(&b.1).then(a.2.total_cmp(&b.2)))
        .map(|(i, _, _)| i))
}

/// What an edit does with the points it covers.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Op {
    /// Adds them to the selection (paint).
    Add,
    /// Removes them from it (erase).
    Remove,
    /// The selection becomes exactly them.
    Replace,
}

/// A per-point selection mask with undo and redo.
///
/// Each undo step stores the indices it flipped (a symmetric difference), so an edit of
/// a few points on a million-point cloud costs a few indices, not a copy of the mask.
/// Edits between [`Selection::begin_stroke`] and [`Selection::end_stroke`] (a brush drag)
/// are one step.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Selection {
    mask: Vec<bool>,
    undo: Vec<Vec<u32>>,
    redo: Vec<Vec<u32>>,
    stroke: Option<Vec<bool>>,
}

impl Selection {
    /// Nothing selected among `n` points.
    #[must_use]
    pub fn new(n: usize) -> Self {
        Self::from_mask(vec![false; n])
    }

    /// Starts from an existing mask (one loaded with the cloud), with empty history.
    #[must_use]
    pub fn from_mask(mask: Vec<bool>) -> Self {
        Self {
            mask,
            ..Self::default()
        }
    }

    /// The mask, one entry per point.
    #[must_use]
    pub fn mask(&self) -> &[bool] {
        &self.mask
    }

    /// Number of points.
    #[must_use]
    pub fn len(&self) -> usize {
        self.mask.len()
    }

    /// Whether the cloud has no point.
    #[must_use]
    pub fn is_empty(&self) -> bool {
        self.mask.is_empty()
    }

    /// Number of selected points.
    #[must_use]
    pub fn count(&self) -> usize {
        self.mask.iter().filter(|&&m| m).count()
    }

    /// Applies `op` to `indices` (out-of-range ones are ignored). Returns whether the mask
    /// changed; an unchanged mask adds no undo step.
    pub fn apply(&mut self, op: Op, indices: &[usize]) -> bool {
        let before = self.stroke.is_none().then(|| self.mask.clone());
        let mut changed = false;
        if op == Op::Replace {
            for m in &mut self.mask {
                changed |= *m;
                *m = false;
            }
        }
        for &i in indices {
            if let Some(m) = self.mask.get_mut(i) {
                let new = op != Op::Remove;
                changed |= *m != new;
                *m = new;
            }
        }
        if let Some(before) = before {
            self.commit(&before);
        }
        changed
    }

    /// Selects every unselected point and deselects the rest.
    pub fn invert(&mut self) {
        let before = self.mask.clone();
        for m in &mut self.mask {
            *m = !*m;
        }
        self.commit(&before);
    }

    /// Deselects everything.
    pub fn clear(&mut self) {
        let before = self.mask.clone();
        self.mask.fill(false);
        self.commit(&before);
    }

    /// Opens a stroke: edits until [`Self::end_stroke`] form one undo step.
    pub fn begin_stroke(&mut self) {
        if self.stroke.is_none() {
            self.stroke = Some(self.mask.clone());
        }
    }

    /// Closes the open stroke (if any) into one undo step.
    pub fn end_stroke(&mut self) {
        if let Some(before) = self.stroke.take() {
            self.commit(&before);
        }
    }

    /// Whether a stroke is open.
    #[must_use]
    pub fn in_stroke(&self) -> bool {
        self.stroke.is_some()
    }

    /// Records the change from `before` as an undo step (none when nothing changed) and
    /// forgets the redo history.
    fn commit(&mut self, before: &[bool]) {
        if self.stroke.is_some() {
            return;
        }
        let flipped: Vec<u32> = before
            .iter()
            .zip(&self.mask)
            .enumerate()
            .filter(|(_, (a, b))| a != b)
            .map(|(i, _)| i as u32)
            .collect();
        if flipped.is_empty() {
            return;
        }
        self.undo.push(flipped);
        if self.undo.len() > UNDO_LIMIT {
            self.undo.remove(0);
        }
        self.redo.clear();
    }

    fn flip(&mut self, indices: &[u32]) {
        for &i in indices {
            if let Some(m) = self.mask.get_mut(i as usize) {
                *m = !*m;
            }
        }
    }

    /// Undoes the last step (closing an open stroke first). Returns false when there is
    /// nothing to undo.
    pub fn undo(&mut self) -> bool {
        self.end_stroke();
        let Some(step) = self.undo.pop() else {
            return false;
        };
        self.flip(&step);
        self.redo.push(step);
        true
    }

    /// Redoes the last undone step. Returns false when there is nothing to redo.
    pub fn redo(&mut self) -> bool {
        self.end_stroke();
        let Some(step) = self.redo.pop() else {
            return false;
        };
        self.flip(&step);
        self.undo.push(step);
        true
    }

    /// Whether [`Self::undo`] would do something.
    #[must_use]
    pub fn can_undo(&self) -> bool {
        !self.undo.is_empty() || self.stroke.as_ref().is_some_and(|b| *b != self.mask)
    }

    /// Whether [`Self::redo`] would do something.
    #[must_use]
    pub fn can_redo(&self) -> bool {
        !self.redo.is_empty()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geom::camera::Intrinsics;

    /// A camera at z = 2 looking at the origin (image x = world x, image y = −world y),
    /// 400x300, f = 250: world (x, y, 0) lands at (200 + 125x, 150 − 125y).
    fn front_camera() -> Camera {
        Camera::looking_at(Intrinsics::default(), [0.0, 0.0, 2.0], [0.0; 3])
    }

    #[test]
    fn known_points_project_where_expected() {
        let cam = front_camera();
        let (u, v, z) = cam.project(Vec3::new(0.4, 0.4, 0.0)).unwrap();
        assert!((u - 250.0).abs() < 1e-3 && (v - 100.0).abs() < 1e-3 && (z - 2.0).abs() < 1e-6);
        // A disc brush of 10 px around (250, 100) takes that point, not one 0.1 m away
        // (12.5 px), nor one behind the camera.
        let pts = [[0.4, 0.4, 0.0], [0.5, 0.4, 0.0], [0.4, 0.4, 3.0]];
        let brush = Region::Brush {
            path: vec![[250.0, 100.0]],
            radius_px: 10.0,
        };
        assert_eq!(select(&pts, &cam, &brush, Depth::Through).unwrap(), vec![0]);
        // A stroke's capsule covers points between its samples.
        let stroke = Region::Brush {
            path: vec![[200.0, 150.0], [300.0, 150.0]],
            radius_px: 2.0,
        };
        let line: Vec<[f32; 3]> = (0..9).map(|i| [0.1 * i as f32, 0.0, 0.0]).collect();
        // x = 0..=0.8 → u = 200..=300.
        assert_eq!(
            select(&line, &cam, &stroke, Depth::Through).unwrap(),
            (0..9).collect::<Vec<_>>()
        );
        let rect = Region::Rect {
            a: [260.0, 140.0],
            b: [210.0, 160.0],
        };
        // u 210..=260 → x 0.08..=0.48.
        assert_eq!(
            select(&line, &cam, &rect, Depth::Through).unwrap(),
            vec![1, 2, 3, 4]
        );
    }

    /// Two parallel 11×11 grids facing the camera, 0.15 m apart in depth: the front one at
    /// z = 0.5 hides the back one at z = 0.35 pixel for pixel.
    fn two_layers() -> Vec<[f32; 3]> {
        let mut pts = Vec::new();
        for z in [0.5f32, 0.35] {
            for i in 0..11 {
                for j in 0..11 {
                    pts.push([-0.5 + 0.1 * i as f32, -0.5 + 0.1 * j as f32, z]);
                }
            }
        }
        pts
    }

    #[test]
    fn front_only_skips_hidden_points_and_through_takes_them() {
        let cam = front_camera();
        let pts = two_layers();
        let all = Region::Rect {
            a: [0.0, 0.0],
            b: [400.0, 300.0],
        };
        let through = select(&pts, &cam, &all, Depth::Through).unwrap();
        assert_eq!(through.len(), 242);
        // Each back point projects at most 7.6 px along each axis from its front twin
        // (1.5 m against 1.65 m deep), so 12 px splats of the front grid cover every back
        // point.
        let depth = Depth::FrontDepth {
            splat_px: 12.0,
            tolerance: 0.01,
        };
        let front = select(&pts, &cam, &all, depth).unwrap();
        assert_eq!(front, (0..121).collect::<Vec<_>>());
        // Picking at the centre: the front centre point, not the one behind it.
        let centre = pick(&pts, &cam, [200.0, 150.0], 5.0, depth).unwrap();
        assert_eq!(centre, Some(60));
        let behind = pick(&pts, &cam, [200.0, 150.0], 5.0, Depth::Through).unwrap();
        // Through: both project to (200, 150); the nearer in depth wins the tie.
        assert_eq!(behind, Some(60));
        assert_eq!(
            pick(&pts, &cam, [5.0, 5.0], 3.0, Depth::Through).unwrap(),
            None
        );
    }

    #[test]
    fn front_only_by_hpr_keeps_the_near_cap_of_a_sphere() {
        // 600 Fibonacci points on a sphere of radius 0.3 at the origin, eye at z = 2: the
        // eye sees the cap z > r²/d = 0.045.
        let n = 600;
        let pts: Vec<[f32; 3]> = (0..n)
            .map(|i| {
                let y = 1.0 - 2.0 * (i as f32 + 0.5) / n as f32;
                let r = (1.0 - y * y).sqrt();
                let phi = i as f32 * std::f32::consts::PI * (3.0 - 5f32.sqrt());
                [0.3 * r * phi.cos(), 0.3 * y, 0.3 * r * phi.sin()]
            })
            .collect();
        let cam = front_camera();
        let all = Region::Rect {
            a: [0.0, 0.0],
            b: [400.0, 300.0],
        };
        let through = select(&pts, &cam, &all, Depth::Through).unwrap();
        assert_eq!(through.len(), n);
        for depth in [
            Depth::FrontHpr {
                gamma: crate::geom::hpr::DEFAULT_GAMMA,
            },
            Depth::FrontDepth {
                splat_px: 4.0,
                tolerance: 0.01,
            },
        ] {
            let front = select(&pts, &cam, &all, depth).unwrap();
            assert!(
                front.iter().all(|&i| pts[i][2] > 0.0),
                "{depth:?}: a point of the far side"
            );
            // Within 60° of the view axis.
            let cap = pts.iter().filter(|p| p[2] > 0.15).count();
            let got = front.iter().filter(|&&i| pts[i][2] > 0.15).count();
            assert!(got * 10 >= cap * 9, "{depth:?}: {got} of {cap} near points");
        }
    }

    #[test]
    fn lasso_follows_a_concave_outline() {
        // A "U": two arms (x 100..140 and 260..300) joined by a base (y 200..240); the
        // notch between the arms (x 140..260, y 60..200) is outside.
        let u_shape = vec![
            [100.0, 60.0],
            [140.0, 60.0],
            [140.0, 200.0],
            [260.0, 200.0],
            [260.0, 60.0],
            [300.0, 60.0],
            [300.0, 240.0],
            [100.0, 240.0],
        ];
        let lasso = Region::Lasso(u_shape);
        assert!(lasso.contains(120.0, 100.0)); // left arm
        assert!(lasso.contains(280.0, 100.0)); // right arm
        assert!(lasso.contains(200.0, 220.0)); // base
        assert!(!lasso.contains(200.0, 100.0)); // the notch
        assert!(!lasso.contains(50.0, 100.0));
        // Through the camera: a row of points at v = 100 keeps only those in the arms.
        let cam = front_camera();
        let row: Vec<[f32; 3]> = (0..17)
            .map(|i| [(-180.0 + 22.5 * i as f32) / 125.0, 0.4, 0.0])
            .collect();
        let got = select(&row, &cam, &lasso, Depth::Through).unwrap();
        let us: Vec<f32> = got
            .iter()
            .map(|&i| cam.project(Vec3::from(row[i])).unwrap().0)
            .collect();
        assert!(!got.is_empty());
        assert!(
            us.iter()
                .all(|&u| (100.0..=140.0).contains(&u) || (260.0..=300.0).contains(&u)),
            "{us:?}"
        );
        assert!(us.iter().any(|&u| u < 200.0) && us.iter().any(|&u| u > 200.0));
        // Degenerate outlines select nothing.
        assert!(!Region::Lasso(vec![[0.0, 0.0], [10.0, 10.0]]).contains(5.0, 5.0));
    }

    #[test]
    fn undo_redo_and_strokes() {
        let mut s = Selection::new(10);
        assert!(!s.can_undo());
        assert!(s.apply(Op::Add, &[1, 2, 3]));
        assert!(!s.apply(Op::Add, &[1, 2]), "no change, no step");
        s.begin_stroke();
        s.apply(Op::Add, &[4]);
        s.apply(Op::Add, &[5, 6]);
        s.apply(Op::Remove, &[1]);
        s.end_stroke();
        assert_eq!(s.count(), 5);
        s.invert();
        assert_eq!(s.count(), 5);
        assert!(s.mask()[0] && s.mask()[1] && !s.mask()[2]);
        s.apply(Op::Replace, &[9, 42]);
        assert_eq!(s.count(), 1);

        assert!(s.undo()); // replace
        assert!(s.undo()); // invert
        assert_eq!(
            s.mask(),
            [
                false, false, true, true, true, true, true, false, false, false
            ]
        );
        assert!(s.undo()); // the whole stroke at once
        assert_eq!(s.count(), 3);
        assert!(s.undo());
        assert_eq!(s.count(), 0);
        assert!(!s.undo());
        assert!(s.redo() && s.redo());
        assert_eq!(s.count(), 5);
        // A new edit forgets what could be redone.
        s.clear();
        assert!(!s.can_redo());
        assert!(s.undo());
        assert_eq!(s.count(), 5);
    }

    #[test]
    fn undo_history_is_bounded() {
        let mut s = Selection::new(UNDO_LIMIT + 20);
        for i in 0..UNDO_LIMIT + 20 {
            s.apply(Op::Add, &[i]);
        }
        let mut n = 0;
        while s.undo() {
            n += 1;
        }
        assert_eq!(n, UNDO_LIMIT);
        assert_eq!(s.count(), 20);
    }
}
