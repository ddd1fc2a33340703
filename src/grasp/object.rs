//! The object the grasp metrics measure against: a ground-truth mesh, or a shape given only as
//! oriented points.
//!
//! - **Mesh**: parry's triangle mesh with duplicate vertices merged and pseudo-normals
//!   (Bærentzen–Aanæs): the closest surface point and the sign of (q − p)·n̂ there give an
//!   exact inside test on a watertight, consistently oriented mesh. The nearest-vertex
//!   distance (the reference's penetration depth) uses a kd-tree over the vertices.
//! - **Cloud**: the distance to the nearest point, and the inside test of
//!   [`super::cloud_solid`]: a voxel flood fill of the splatted points decides what is
//!   enclosed (an open cavity is outside), and near the surface the nearest point's normal,
//!   oriented towards the enclosed side, decides (a wall too thin to enclose anything is a
//!   shell). Missing normals are estimated by PCA. Its solid for the physics test is its
//!   convex hull.

use parry3d::bounding_volume::Aabb;
use parry3d::math::Vector;
use parry3d::query::PointQuery;
use parry3d::shape::TriMesh as ParryMesh;
use parry3d::shape::{SharedShape, TriMeshFlags};

use super::GraspError;
use crate::cloud::{PointCloud, TriMesh};
use crate::geom::kdtree::KdTree;

/// A point's relation to the object surface.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SurfaceQuery {
    /// Distance to the surface, metres (≥ 0).
    pub distance: f32,
    /// Whether the point is inside the object.
    pub inside: bool,
}

impl SurfaceQuery {
    /// Signed distance: negative inside, metres.
    #[must_use]
    pub fn signed(&self) -> f32 {
        if self.inside {
            -self.distance
        } else {
            self.distance
        }
    }
}

enum Kind {
    Mesh {
        mesh: Box<ParryMesh>,
        source: TriMesh,
    },
    Cloud {
        points: Vec<[f32; 3]>,
        solid: Box<super::cloud_solid::CloudSolid>,
    },
}

/// The object of the metrics, with its acceleration structures.
pub struct ObjectShape {
    kind: Kind,
    vertices: KdTree,
    aabb: Aabb,
    volume: f32,
}

impl std::fmt::Debug for ObjectShape {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("ObjectShape")
            .field("kind", &if self.is_mesh() { "mesh" } else { "cloud" })
            .field("aabb", &self.aabb)
            .field("volume", &self.volume)
            .finish_non_exhaustive()
    }
}

/// Signed volume of a closed mesh (divergence theorem), m³.
fn mesh_volume(mesh: &TriMesh) -> f64 {
    mesh.faces
        .iter()
        .map(|f| {
            let [a, b, c] = f.map(|i| glam::DVec3::from(mesh.vertices[i as usize].map(f64::from)));
            a.dot(b.cross(c)) / 6.0
        })
        .sum()
}

impl ObjectShape {
    /// From a (watertight, outward-oriented) mesh.
    ///
    /// # Errors
    /// An empty mesh, or one whose enclosed volume is not positive (open or inside-out: the
    /// inside test would be meaningless).
    pub fn from_mesh(mesh: &TriMesh) -> Result<Self, GraspError> {
        if mesh.faces.is_empty() {
            return Err(GraspError::EmptyObject);
        }
        let volume = mesh_volume(mesh);
        if volume.is_nan() || volume <= 0.0 {
            return Err(GraspError::NotSolid { volume });
        }
        let pm = ParryMesh::with_flags(
            mesh.vertices.iter().map(|&p| Vector::from(p)).collect(),
            mesh.faces.clone(),
            TriMeshFlags::ORIENTED
                | TriMeshFlags::MERGE_DUPLICATE_VERTICES
                | TriMeshFlags::DELETE_DEGENERATE_TRIANGLES,
        )
        .map_err(|e| GraspError::Mesh(e.to_string()))?;
        let aabb = pm.local_aabb();
        Ok(Self {
            vertices: KdTree::new(&mesh.vertices),
            kind: Kind::Mesh {
                mesh: Box::new(pm),
                source: mesh.clone(),
            },
            aabb,
            volume: volume as f32,
        })
    }

    /// From oriented points (normals estimated when missing, see the module docs).
    ///
    /// # Errors
    /// Fewer than 4 points, or normal estimation failed.
    pub fn from_cloud(cloud: &PointCloud) -> Result<Self, GraspError> {
        if cloud.len() < 4 {
            return Err(GraspError::EmptyObject);
        }
        let points = cloud.positions.clone();
        let normals = if let Some(n) = &cloud.normals {
            n.clone()
        } else {
            crate::geom::normals::estimate_normals(
                &points,
                16,
                crate::geom::normals::NormalOrientation::AwayFromCentroid,
            )
            .map_err(|e| GraspError::Mesh(e.to_string()))?
        };
        let pts: Vec<Vector> = points.iter().map(|&p| Vector::from(p)).collect();
        let aabb = Aabb::from_points(pts.iter().copied());
        let volume = SharedShape::convex_hull(&pts).map_or(0.0, |h| h.mass_properties(1.0).mass());
        let vertices = KdTree::new(&points);
        let solid = Box::new(super::cloud_solid::CloudSolid::new(
            &points, &normals, &vertices,
        ));
        Ok(Self {
            vertices,
            kind: Kind::Cloud { points, solid },
            aabb,
            volume,
        })
    }

    /// Whether this is a mesh (else oriented points).
    #[must_use]
    pub fn is_mesh(&self) -> bool {
        matches!(self.kind, Kind::Mesh { .. })
    }

    /// The mesh, when built from one.
    #[must_use]
    pub fn mesh(&self) -> Option<&TriMesh> {
        match &self.kind {
            Kind::Mesh { source, .. } => Some(source),
            Kind::Cloud { .. } => None,
        }
    }

    /// The points of a cloud object, or the mesh vertices.
    #[must_use]
    pub fn points(&self) -> &[[f32; 3]] {
        match &self.kind {
            Kind::Mesh { source, .. } => &source.vertices,
            Kind::Cloud { points, .. } => points,
        }
    }

    /// Bounding box, object frame.
    #[must_use]
    pub fn aabb(&self) -> Aabb {
        self.aabb
    }

    /// Enclosed volume, m³ (the convex hull's for a cloud).
    #[must_use]
    pub fn volume(&self) -> f32 {
        self.volume
    }

    /// Distance to the surface and inside flag of a point.
    #[must_use]
    pub fn query(&self, p: [f32; 3]) -> SurfaceQuery {
        match &self.kind {
            Kind::Mesh { mesh, .. } => {
                let proj = mesh.project_local_point(Vector::from(p), false);
                SurfaceQuery {
                    distance: (proj.point - Vector::from(p)).length(),
                    inside: proj.is_inside,
                }
            }
            Kind::Cloud { points, solid } => {
                let Some(nb) = self.vertices.nearest(&p) else {
                    return SurfaceQuery {
                        distance: f32::INFINITY,
                        inside: false,
                    };
                };
                let distance = nb.dist2.sqrt();
                SurfaceQuery {
                    distance,
                    inside: solid.contains(p, points, (nb.index, distance)),
                }
            }
        }
    }

    /// Whether a point is inside (cheap rejection outside the bounding box).
    #[must_use]
    pub fn contains(&self, p: [f32; 3]) -> bool {
        self.aabb.contains_local_point(Vector::from(p)) && self.query(p).inside
    }

    /// Distance from a point to the nearest object vertex (or cloud point), metres.
    #[must_use]
    pub fn nearest_vertex_distance(&self, p: [f32; 3]) -> f32 {
        self.vertices
            .nearest(&p)
            .map_or(f32::INFINITY, |nb| nb.dist2.sqrt())
    }
}
