//! Point clouds and triangle meshes, with their per-point and per-face attributes, and
//! their file formats (`io`).

pub mod io;

use std::collections::BTreeMap;

use serde::{Deserialize, Serialize};

/// The attribute names the pipeline, the app, the recorder and the CLI share (written once
/// here: a typo in one of them would silently lose a mask).
///
/// The task region: a [`Attribute::Mask`] of the points the hand must touch.
pub const TASK: &str = "task";
/// A fused candidate's observed points: a [`Attribute::Mask`].
pub const OBSERVED: &str = "observed";
/// Part labels of procedural objects and scans: a [`Attribute::Label`].
pub const PART: &str = "part";
/// The app's painted selection: a [`Attribute::Mask`].
pub const SELECTION: &str = "selection";

/// A named per-point (or per-face) attribute.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub enum Attribute {
    /// A real value per point (curvature, distance, DAE residual, …).
    Scalar(Vec<f32>),
    /// An integer class per point (part labels), with optional names indexed by value.
    Label {
        /// One value per point.
        values: Vec<u32>,
        /// `names[v]` is the name of class `v`, where known.
        names: Vec<String>,
    },
    /// A boolean per point (a painted selection, a task region).
    Mask(Vec<bool>),
}

impl Attribute {
    /// Number of elements the attribute holds.
    #[must_use]
    pub fn len(&self) -> usize {
        match self {
            Self::Scalar(v) => v.len(),
            Self::Label { values, .. } => values.len(),
            Self::Mask(v) => v.len(),
        }
    }

    /// Whether the attribute holds no element.
    #[must_use]
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Keeps the elements at `indices`, in that order.
    #[must_use]
    pub fn select(&self, indices: &[usize]) -> Self {
        match self {
            Self::Scalar(v) => Self::Scalar(indices.iter().map(|&i| v[i]).collect()),
            Self::Label { values, names } => Self::Label {
                values: indices.iter().map(|&i| values[i]).collect(),
                names: names.clone(),
            },
            Self::Mask(v) => Self::Mask(indices.iter().map(|&i| v[i]).collect()),
        }
    }
}

/// Axis-aligned bounds.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Bounds {
    /// Smallest coordinate on each axis.
    pub min: [f32; 3],
    /// Largest coordinate on each axis.
    pub max: [f32; 3],
}

impl Bounds {
    /// Bounds of `points`, or `None` when there are none.
    #[must_use]
    pub fn of(points: &[[f32; 3]]) -> Option<Self> {
        let first = *points.first()?;
        let mut b = Self {
            min: first,
            max: first,
        };
        for p in points {
            for (k, &c) in p.iter().enumerate() {
                b.min[k] = b.min[k].min(c);
                b.max[k] = b.max[k].max(c);
            }
        }
        Some(b)
    }

    /// Centre of the box.
    #[must_use]
    pub fn centre(&self) -> [f32; 3] {
        [
            0.5 * (self.min[0] + self.max[0]),
            0.5 * (self.min[1] + self.max[1]),
            0.5 * (self.min[2] + self.max[2]),
        ]
    }

    /// The box's centre and the largest distance of `points` from it (`None` when there
    /// are none): the frame the DAE and its training data normalise by.
    #[must_use]
    pub fn centre_radius(points: &[[f32; 3]]) -> Option<([f32; 3], f32)> {
        let c = Self::of(points)?.centre();
        let r = points
            .iter()
            .map(|p| ((p[0] - c[0]).powi(2) + (p[1] - c[1]).powi(2) + (p[2] - c[2]).powi(2)).sqrt())
            .fold(0.0f32, f32::max);
        Some((c, r))
    }

    /// Size along each axis.
    #[must_use]
    pub fn extent(&self) -> [f32; 3] {
        [
            self.max[0] - self.min[0],
            self.max[1] - self.min[1],
            self.max[2] - self.min[2],
        ]
    }

    /// Length of the diagonal.
    #[must_use]
    pub fn diagonal(&self) -> f32 {
        let e = self.extent();
        (e[0] * e[0] + e[1] * e[1] + e[2] * e[2]).sqrt()
    }

    /// Centre of the box.
    #[must_use]
    pub fn center(&self) -> [f32; 3] {
        [
            0.5 * (self.min[0] + self.max[0]),
            0.5 * (self.min[1] + self.max[1]),
            0.5 * (self.min[2] + self.max[2]),
        ]
    }
}

/// A point cloud in metres, object frame.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct PointCloud {
    /// Point positions.
    pub positions: Vec<[f32; 3]>,
    /// Unit normals, one per point, when known.
    pub normals: Option<Vec<[f32; 3]>>,
    /// sRGB colours, one per point, when known.
    pub colors: Option<Vec<[u8; 3]>>,
    /// Named per-point attributes, sorted by name so output is deterministic.
    pub attributes: BTreeMap<String, Attribute>,
}

impl PointCloud {
    /// A cloud of bare positions.
    #[must_use]
    pub fn from_positions(positions: Vec<[f32; 3]>) -> Self {
        Self {
            positions,
            ..Self::default()
        }
    }

    /// Number of points.
    #[must_use]
    pub fn len(&self) -> usize {
        self.positions.len()
    }

    /// Whether the cloud has no point.
    #[must_use]
    pub fn is_empty(&self) -> bool {
        self.positions.is_empty()
    }

    /// Bounds of the positions, `None` for an empty cloud.
    #[must_use]
    pub fn bounds(&self) -> Option<Bounds> {
        Bounds::of(&self.positions)
    }

    /// Keeps the points at `indices` (in that order), with all their attributes.
    #[must_use]
    pub fn select(&self, indices: &[usize]) -> Self {
        Self {
            positions: indices.iter().map(|&i| self.positions[i]).collect(),
            normals: self
                .normals
                .as_ref()
                .map(|n| indices.iter().map(|&i| n[i]).collect()),
            colors: self
                .colors
                .as_ref()
                .map(|c| indices.iter().map(|&i| c[i]).collect()),
            attributes: self
                .attributes
                .iter()
                .map(|(k, a)| (k.clone(), a.select(indices)))
                .collect(),
        }
    }

    /// Multiplies every position by `k` (unit fixes: 0.01 for centimetres, 0.001 for mm).
    pub fn scale(&mut self, k: f32) {
        for p in &mut self.positions {
            for c in p.iter_mut() {
                *c *= k;
            }
        }
    }

    /// The mask attribute `name`, if the cloud has one of that kind.
    #[must_use]
    pub fn mask(&self, name: &str) -> Option<&[bool]> {
        match self.attributes.get(name) {
            Some(Attribute::Mask(m)) => Some(m),
            _ => None,
        }
    }

    /// The label attribute `name` (values, names), if the cloud has one of that kind.
    #[must_use]
    pub fn labels(&self, name: &str) -> Option<(&[u32], &[String])> {
        match self.attributes.get(name) {
            Some(Attribute::Label { values, names }) => Some((values, names)),
            _ => None,
        }
    }
}

/// A triangle mesh in metres, object frame.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct TriMesh {
    /// Vertex positions.
    pub vertices: Vec<[f32; 3]>,
    /// Triangles as counter-clockwise (outward-facing) vertex indices.
    pub faces: Vec<[u32; 3]>,
    /// Per-vertex unit normals, when known.
    pub normals: Option<Vec<[f32; 3]>>,
    /// Part label per face (`part_names[label]` names it), when known.
    pub face_parts: Option<Vec<u32>>,
    /// Names of the part labels.
    pub part_names: Vec<String>,
}

impl TriMesh {
    /// Area-weighted vertex normals (each face adds its cross product, whose length is
    /// twice its area), unit length; +y for vertices no face touches. Faces with an index
    /// out of range are skipped. The one implementation: the renderer, the recorder and the
    /// MANO hand's skinned mesh all use it.
    #[must_use]
    pub fn vertex_normals(&self) -> Vec<[f32; 3]> {
        use glam::Vec3;
        let mut acc = vec![Vec3::ZERO; self.vertices.len()];
        let corner = |i: u32| self.vertices.get(i as usize).map(|&p| Vec3::from(p));
        for f in &self.faces {
            let (Some(a), Some(b), Some(c)) = (corner(f[0]), corner(f[1]), corner(f[2])) else {
                continue;
            };
            let n = (b - a).cross(c - a);
            for &i in f {
                acc[i as usize] += n;
            }
        }
        acc.into_iter()
            .map(|n| n.normalize_or(Vec3::Y).to_array())
            .collect()
    }

    /// Bounds of the vertices, `None` for an empty mesh.
    #[must_use]
    pub fn bounds(&self) -> Option<Bounds> {
        Bounds::of(&self.vertices)
    }

    /// Total surface area, m².
    #[must_use]
    pub fn area(&self) -> f64 {
        self.faces
            .iter()
            .map(|f| f64::from(self.face_area(f)))
            .sum()
    }

    /// Area of one face, m².
    #[must_use]
    pub fn face_area(&self, f: &[u32; 3]) -> f32 {
        let [a, b, c] = f.map(|i| glam::Vec3::from(self.vertices[i as usize]));
        0.5 * (b - a).cross(c - a).length()
    }

    /// Multiplies every vertex by `k`.
    pub fn scale(&mut self, k: f32) {
        for p in &mut self.vertices {
            for c in p.iter_mut() {
                *c *= k;
            }
        }
    }

    /// Appends `other`, offsetting its indices; its faces get part label `part`
    /// (registered under `name` if new).
    pub fn append_part(&mut self, other: &TriMesh, name: &str) {
        let part = if let Some(i) = self.part_names.iter().position(|n| n == name) {
            i as u32
        } else {
            self.part_names.push(name.to_owned());
            (self.part_names.len() - 1) as u32
        };
        let offset = self.vertices.len() as u32;
        let mut parts = self
            .face_parts
            .take()
            .unwrap_or_else(|| vec![0; self.faces.len()]);
        self.vertices.extend_from_slice(&other.vertices);
        self.faces
            .extend(other.faces.iter().map(|f| f.map(|i| i + offset)));
        parts.resize(self.faces.len(), part);
        self.face_parts = Some(parts);
        self.normals = None;
    }
}
