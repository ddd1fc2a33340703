//! URDF hands: the kinematic tree (parsed by `urdf-rs`), link meshes (STL, Collada, OBJ via
//! `mesh-loader`, and URDF primitives tessellated by parry), forward kinematics, joint limits,
//! surface samples and convex collision pieces per link.
//!
//! Conventions (the URDF spec): a joint's `origin` places the child frame in the parent frame
//! at zero joint value; `rpy` is roll about x, pitch about y, yaw about z, in fixed axes
//! (R = Rz(yaw) Ry(pitch) Rx(roll)); revolute and continuous joints rotate the child about
//! `axis` (in the joint frame), prismatic ones translate along it. A `mimic` joint takes
//! `multiplier · q(joint) + offset` and takes no entry of the joint vector.
//!
//! The hand may be rooted at any link (`root`): only that link's subtree is posed, and the
//! joints above it stay at zero (the Shadow hand is rooted at its palm, so its two wrist
//! joints are fixed).

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use glam::{EulerRot, Quat, Vec3};
use parry3d::math::{Pose, Vector};
use parry3d::shape::SharedShape;

use super::{HandError, HandSurface, SolidPiece, a3, v3};
use crate::cloud::TriMesh;
use crate::cloud::io::IoError;
use crate::geom::sampling::sample_mesh;

/// How a joint moves.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum JointKind {
    /// Rotation about the axis, within limits.
    Revolute,
    /// Rotation about the axis, unlimited.
    Continuous,
    /// Translation along the axis, within limits.
    Prismatic,
    /// No motion (also what floating, planar and spherical joints become: a hand's base pose
    /// comes from the grasp vector, not from the URDF).
    Fixed,
}

/// A joint of the tree.
#[derive(Debug, Clone)]
pub struct Joint {
    /// URDF name.
    pub name: String,
    /// How it moves.
    pub kind: JointKind,
    /// Index of the parent link in [`UrdfHand::links`].
    pub parent: usize,
    /// Index of the child link.
    pub child: usize,
    /// Child frame in the parent frame at zero joint value.
    pub origin: Pose,
    /// Unit axis in the joint frame.
    pub axis: Vec3,
    /// Lower limit (rad or m); −∞ for continuous joints.
    pub lower: f32,
    /// Upper limit (rad or m); +∞ for continuous joints.
    pub upper: f32,
    /// `(joint index, multiplier, offset)` when the joint mimics another.
    pub mimic: Option<(usize, f32, f32)>,
}

/// A link with its geometry in the link frame.
#[derive(Debug, Clone)]
pub struct Link {
    /// URDF name.
    pub name: String,
    /// The joint whose child this link is (`None` for the root).
    pub parent_joint: Option<usize>,
    /// Visual geometry merged into one mesh, link frame (visual origins and mesh scales
    /// applied). Empty for links without visuals.
    pub visual: TriMesh,
    /// Collision pieces, link frame: convex hulls of the collision meshes, or the URDF
    /// primitives themselves.
    pub collision: Vec<(Pose, SharedShape)>,
}

/// A hand (or any tree robot) read from a URDF.
#[derive(Clone)]
pub struct UrdfHand {
    /// Robot name.
    pub name: String,
    /// Links of the posed subtree, parents before children; `links[0]` is the root.
    pub links: Vec<Link>,
    /// Joints of the posed subtree, in URDF order.
    pub joints: Vec<Joint>,
    /// Joints that take a value from the joint vector (not fixed, not mimic), in URDF order.
    pub actuated: Vec<usize>,
    /// Surface samples in link frames (`part` = link index), drawn once at load.
    samples: HandSurface,
    /// Where the URDF came from.
    pub path: PathBuf,
}

impl std::fmt::Debug for UrdfHand {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("UrdfHand")
            .field("name", &self.name)
            .field("links", &self.links.len())
            .field("joints", &self.joints.len())
            .field("actuated", &self.actuated.len())
            .field("path", &self.path)
            .finish_non_exhaustive()
    }
}

/// Options for [`UrdfHand::load`].
#[derive(Debug, Clone)]
pub struct UrdfOptions {
    /// Root link of the posed subtree (`None`: the URDF's root).
    pub root: Option<String>,
    /// Surface samples over the whole hand (area-weighted over the visual meshes).
    pub samples: usize,
    /// Seed of the surface sampling.
    pub seed: u64,
}

impl Default for UrdfOptions {
    fn default() -> Self {
        Self {
            root: None,
            samples: 2048,
            seed: 0,
        }
    }
}

/// URDF `origin` → pose.
fn pose_of(o: &urdf_rs::Pose) -> Pose {
    let [x, y, z] = o.xyz.0.map(|v| v as f32);
    let [r, p, yaw] = o.rpy.0.map(|v| v as f32);
    Pose::from_parts(
        Vector::new(x, y, z),
        Quat::from_euler(EulerRot::ZYX, yaw, p, r),
    )
}

/// Resolves a mesh `filename` of the URDF: `package://pkg/rest` and `file://` are read
/// relative to the URDF's folder (no ROS package path here), plain paths likewise.
fn mesh_path(urdf_dir: &Path, filename: &str) -> PathBuf {
    let rest = if let Some(r) = filename.strip_prefix("package://") {
        r.split_once('/').map_or(r, |(_, tail)| tail)
    } else if let Some(r) = filename.strip_prefix("file://") {
        r
    } else {
        filename
    };
    let p = Path::new(rest);
    if p.is_absolute() {
        p.to_path_buf()
    } else {
        urdf_dir.join(p)
    }
}

/// Loads one mesh file (STL, DAE, OBJ) as a merged triangle mesh.
fn load_mesh_file(path: &Path) -> Result<TriMesh, HandError> {
    let scene = mesh_loader::Loader::default()
        .merge_meshes(true)
        .load(path)
        .map_err(|e| IoError::new(path, e))?;
    let mut mesh = TriMesh::default();
    for m in &scene.meshes {
        let offset = mesh.vertices.len() as u32;
        mesh.vertices.extend_from_slice(&m.vertices);
        mesh.faces
            .extend(m.faces.iter().map(|f| f.map(|i| i + offset)));
    }
    if mesh.faces.is_empty() {
        return Err(HandError::Invalid {
            path: path.to_path_buf(),
            detail: "mesh has no triangles".into(),
        });
    }
    if let Some(bad) = mesh
        .faces
        .iter()
        .flatten()
        .find(|&&i| i as usize >= mesh.vertices.len())
    {
        return Err(HandError::Invalid {
            path: path.to_path_buf(),
            detail: format!("face index {bad} out of range"),
        });
    }
    Ok(mesh)
}

/// Transforms a mesh in place.
fn transform_mesh(mesh: &mut TriMesh, pose: &Pose) {
    for p in &mut mesh.vertices {
        *p = a3(pose.transform_point(v3(*p)));
    }
    if let Some(ns) = &mut mesh.normals {
        for n in ns {
            *n = a3(pose.transform_vector(v3(*n)));
        }
    }
}

/// A URDF primitive as a parry shape in its own frame. URDF cylinders and capsules run
/// along z, parry's along y: the returned pose turns one into the other.
fn primitive(geometry: &urdf_rs::Geometry) -> Option<(Pose, SharedShape)> {
    let zup = Pose::from_rotation(Quat::from_rotation_x(std::f32::consts::FRAC_PI_2));
    match *geometry {
        urdf_rs::Geometry::Box { size } => {
            let [x, y, z] = size.0.map(|v| v as f32 * 0.5);
            Some((Pose::IDENTITY, SharedShape::cuboid(x, y, z)))
        }
        urdf_rs::Geometry::Cylinder { radius, length } => Some((
            zup,
            SharedShape::cylinder(length as f32 * 0.5, radius as f32),
        )),
        urdf_rs::Geometry::Capsule { radius, length } => Some((
            zup,
            SharedShape::capsule_y(length as f32 * 0.5, radius as f32),
        )),
        urdf_rs::Geometry::Sphere { radius } => {
            Some((Pose::IDENTITY, SharedShape::ball(radius as f32)))
        }
        urdf_rs::Geometry::Mesh { .. } => None,
    }
}

/// Tessellation of a parry shape (for primitives' visual meshes).
fn shape_mesh(shape: &SharedShape) -> TriMesh {
    let (vs, faces) = if let Some(c) = shape.as_cuboid() {
        c.to_trimesh()
    } else if let Some(c) = shape.as_cylinder() {
        c.to_trimesh(24)
    } else if let Some(c) = shape.as_capsule() {
        c.to_trimesh(16, 8)
    } else if let Some(b) = shape.as_ball() {
        b.to_trimesh(16, 8)
    } else if let Some(c) = shape.as_convex_polyhedron() {
        c.to_trimesh()
    } else {
        (Vec::new(), Vec::new())
    };
    TriMesh {
        vertices: vs.into_iter().map(a3).collect(),
        faces,
        ..TriMesh::default()
    }
}

/// A geometry element as a mesh in the link frame.
fn geometry_mesh(
    urdf_dir: &Path,
    geometry: &urdf_rs::Geometry,
    origin: &Pose,
) -> Result<TriMesh, HandError> {
    let mut mesh = match geometry {
        urdf_rs::Geometry::Mesh { filename, scale } => {
            let mut m = load_mesh_file(&mesh_path(urdf_dir, filename))?;
            if let Some(s) = scale {
                let s = s.0.map(|v| v as f32);
                for p in &mut m.vertices {
                    *p = [p[0] * s[0], p[1] * s[1], p[2] * s[2]];
                }
            }
            m
        }
        g => {
            let Some((pose, shape)) = primitive(g) else {
                return Ok(TriMesh::default());
            };
            let mut m = shape_mesh(&shape);
            transform_mesh(&mut m, &pose);
            m
        }
    };
    transform_mesh(&mut mesh, origin);
    Ok(mesh)
}

impl UrdfHand {
    /// Reads a URDF and its meshes.
    ///
    /// # Errors
    /// The URDF or a mesh cannot be read; the root link is unknown; a joint names a missing
    /// link, a link has two parents, or a mimic joint names a missing joint.
    #[allow(clippy::too_many_lines)] // one pass over the tree; helpers would thread 6 maps
    pub fn load(path: &Path, options: &UrdfOptions) -> Result<Self, HandError> {
        let text = std::fs::read_to_string(path).map_err(|e| IoError::new(path, e))?;
        let robot = urdf_rs::read_from_string(&text).map_err(|e| HandError::Urdf {
            path: path.to_path_buf(),
            detail: e.to_string(),
        })?;
        let invalid = |detail: String| HandError::Invalid {
            path: path.to_path_buf(),
            detail,
        };
        let dir = path.parent().unwrap_or(Path::new("."));

        // The tree: children per link, parent joint per link.
        let link_index: BTreeMap<&str, usize> = robot
            .links
            .iter()
            .enumerate()
            .map(|(i, l)| (l.name.as_str(), i))
            .collect();
        let mut parent_of: Vec<Option<usize>> = vec![None; robot.links.len()];
        let mut children: Vec<Vec<usize>> = vec![Vec::new(); robot.links.len()];
        for (j, joint) in robot.joints.iter().enumerate() {
            let find = |n: &str| {
                link_index.get(n).copied().ok_or_else(|| {
                    invalid(format!("joint {:?} names unknown link {n:?}", joint.name))
                })
            };
            let (p, c) = (find(&joint.parent.link)?, find(&joint.child.link)?);
            if parent_of[c].replace(j).is_some() {
                return Err(invalid(format!(
                    "link {:?} has two parent joints",
                    joint.child.link
                )));
            }
            children[p].push(j);
        }
        let root = match &options.root {
            Some(name) => *link_index
                .get(name.as_str())
                .ok_or_else(|| invalid(format!("root link {name:?} not in the URDF")))?,
            None => (0..robot.links.len())
                .find(|&i| parent_of[i].is_none())
                .ok_or_else(|| invalid("no root link (the joints form a cycle)".into()))?,
        };

        // Breadth-first from the root: parents before children.
        let mut order = vec![root];
        let mut joint_order = Vec::new();
        let mut k = 0;
        while k < order.len() {
            for &j in &children[order[k]] {
                let c = link_index[robot.joints[j].child.link.as_str()];
                if order.contains(&c) {
                    return Err(invalid("the joints form a cycle".into()));
                }
                order.push(c);
                joint_order.push(j);
            }
            k += 1;
        }
        joint_order.sort_unstable(); // URDF order for the joint vector
        let new_link: BTreeMap<usize, usize> =
            order.iter().enumerate().map(|(n, &o)| (o, n)).collect();
        let new_joint: BTreeMap<usize, usize> = joint_order
            .iter()
            .enumerate()
            .map(|(n, &o)| (o, n))
            .collect();

        let mut joints = Vec::with_capacity(joint_order.len());
        for &j in &joint_order {
            let u = &robot.joints[j];
            let kind = match u.joint_type {
                urdf_rs::JointType::Revolute => JointKind::Revolute,
                urdf_rs::JointType::Continuous => JointKind::Continuous,
                urdf_rs::JointType::Prismatic => JointKind::Prismatic,
                _ => JointKind::Fixed,
            };
            let axis = Vec3::from(u.axis.xyz.0.map(|v| v as f32))
                .try_normalize()
                .ok_or_else(|| invalid(format!("joint {:?} has a zero axis", u.name)))?;
            let (lower, upper) = if kind == JointKind::Continuous {
                (f32::NEG_INFINITY, f32::INFINITY)
            } else {
                (u.limit.lower as f32, u.limit.upper as f32)
            };
            if lower > upper {
                return Err(invalid(format!(
                    "joint {:?}: lower limit above upper",
                    u.name
                )));
            }
            let mimic = match &u.mimic {
                None => None,
                Some(m) => {
                    let target = robot
                        .joints
                        .iter()
                        .position(|o| o.name == m.joint)
                        .and_then(|o| new_joint.get(&o).copied())
                        .ok_or_else(|| {
                            invalid(format!(
                                "joint {:?} mimics unknown joint {:?}",
                                u.name, m.joint
                            ))
                        })?;
                    Some((
                        target,
                        m.multiplier.unwrap_or(1.0) as f32,
                        m.offset.unwrap_or(0.0) as f32,
                    ))
                }
            };
            joints.push(Joint {
                name: u.name.clone(),
                kind,
                parent: new_link[&link_index[u.parent.link.as_str()]],
                child: new_link[&link_index[u.child.link.as_str()]],
                origin: pose_of(&u.origin),
                axis,
                lower,
                upper,
                mimic,
            });
        }
        let actuated = joints
            .iter()
            .enumerate()
            .filter(|(_, j)| j.kind != JointKind::Fixed && j.mimic.is_none())
            .map(|(i, _)| i)
            .collect();

        let mut links = Vec::with_capacity(order.len());
        for &o in &order {
            let u = &robot.links[o];
            let mut visual = TriMesh::default();
            for v in &u.visual {
                let m = geometry_mesh(dir, &v.geometry, &pose_of(&v.origin))?;
                visual.append_part(&m, &u.name);
            }
            visual.face_parts = None;
            visual.part_names.clear();
            let mut collision = Vec::new();
            for c in &u.collision {
                let origin = pose_of(&c.origin);
                if let Some((pose, shape)) = primitive(&c.geometry) {
                    collision.push((origin * pose, shape));
                } else {
                    let m = geometry_mesh(dir, &c.geometry, &origin)?;
                    let pts: Vec<Vector> = m.vertices.iter().map(|&p| v3(p)).collect();
                    let shape = SharedShape::convex_hull(&pts).ok_or_else(|| {
                        invalid(format!(
                            "link {:?}: collision mesh has no convex hull",
                            u.name
                        ))
                    })?;
                    collision.push((Pose::IDENTITY, shape));
                }
            }
            links.push(Link {
                name: u.name.clone(),
                parent_joint: parent_of[o].and_then(|j| new_joint.get(&j).copied()),
                visual,
                collision,
            });
        }
        let mut hand = Self {
            name: robot.name.clone(),
            links,
            joints,
            actuated,
            samples: HandSurface::default(),
            path: path.to_path_buf(),
        };
        hand.samples = hand.draw_samples(options.samples, options.seed)?;
        Ok(hand)
    }

    /// Area-weighted samples over the visual meshes of all links, link frames.
    fn draw_samples(&self, n: usize, seed: u64) -> Result<HandSurface, HandError> {
        let mut all = TriMesh::default();
        for l in &self.links {
            if l.visual.faces.is_empty() {
                continue;
            }
            all.append_part(&l.visual, &l.name);
        }
        if all.faces.is_empty() || n == 0 {
            return Ok(HandSurface::default());
        }
        let cloud = sample_mesh(&all, n, seed).map_err(|e| HandError::Invalid {
            path: self.path.clone(),
            detail: format!("sampling the visual meshes: {e}"),
        })?;
        let (labels, names) = cloud.labels(crate::cloud::PART).unwrap_or((&[], &[]));
        let part: Vec<u32> = labels
            .iter()
            .map(|&l| {
                let name = &names[l as usize];
                self.links.iter().position(|k| &k.name == name).unwrap_or(0) as u32
            })
            .collect();
        Ok(HandSurface {
            normals: cloud.normals.clone().unwrap_or_default(),
            points: cloud.positions,
            part,
        })
    }

    /// Names of the actuated joints (the joint vector's order).
    #[must_use]
    pub fn joint_names(&self) -> Vec<String> {
        self.actuated
            .iter()
            .map(|&j| self.joints[j].name.clone())
            .collect()
    }

    /// `(lower, upper)` of each actuated joint.
    #[must_use]
    pub fn limits(&self) -> Vec<(f32, f32)> {
        self.actuated
            .iter()
            .map(|&j| (self.joints[j].lower, self.joints[j].upper))
            .collect()
    }

    /// The joint vector clamped into the limits.
    #[must_use]
    pub fn clamp(&self, q: &[f32]) -> Vec<f32> {
        q.iter()
            .zip(self.limits())
            .map(|(&v, (lo, hi))| v.clamp(lo, hi))
            .collect()
    }

    /// The value of every joint (fixed: 0; mimic: multiplier · value + offset) for an
    /// actuated joint vector. Values are not clamped.
    fn all_values(&self, q: &[f32]) -> Vec<f32> {
        let mut values = vec![0.0; self.joints.len()];
        for (&j, &v) in self.actuated.iter().zip(q) {
            values[j] = v;
        }
        // Mimic chains resolve in at most `joints` passes; one suffices for real hands.
        for _ in 0..self.joints.len() {
            let mut changed = false;
            for (j, joint) in self.joints.iter().enumerate() {
                if let Some((t, m, o)) = joint.mimic {
                    let v = m * values[t] + o;
                    if v != values[j] {
                        values[j] = v;
                        changed = true;
                    }
                }
            }
            if !changed {
                break;
            }
        }
        values
    }

    /// Forward kinematics: every link's pose for a root pose and an actuated joint vector
    /// (shorter vectors leave the rest at 0), in [`Self::links`] order.
    #[must_use]
    pub fn link_poses(&self, root: Pose, q: &[f32]) -> Vec<Pose> {
        let values = self.all_values(q);
        let mut poses = vec![root; self.links.len()];
        // Links are parents-first, so each parent pose is final when its child is reached.
        for (i, link) in self.links.iter().enumerate().skip(1) {
            let Some(j) = link.parent_joint else { continue };
            let joint = &self.joints[j];
            let motion = match joint.kind {
                JointKind::Revolute | JointKind::Continuous => {
                    Pose::from_rotation(Quat::from_axis_angle(joint.axis, values[j]))
                }
                JointKind::Prismatic => Pose::from_translation(joint.axis * values[j]),
                JointKind::Fixed => Pose::IDENTITY,
            };
            poses[i] = poses[joint.parent] * joint.origin * motion;
        }
        poses
    }

    /// Surface samples posed by `poses` (from [`Self::link_poses`]).
    #[must_use]
    pub fn posed_samples(&self, poses: &[Pose]) -> HandSurface {
        let s = &self.samples;
        let mut out = HandSurface {
            points: Vec::with_capacity(s.points.len()),
            normals: Vec::with_capacity(s.points.len()),
            part: s.part.clone(),
        };
        for ((p, n), &l) in s.points.iter().zip(&s.normals).zip(&s.part) {
            let pose = &poses[l as usize];
            out.points.push(a3(pose.transform_point(v3(*p))));
            out.normals.push(a3(pose.transform_vector(v3(*n))));
        }
        out
    }

    /// Collision pieces posed by `poses`.
    #[must_use]
    pub fn posed_pieces(&self, poses: &[Pose]) -> Vec<SolidPiece> {
        let mut out = Vec::new();
        for (i, (l, pose)) in self.links.iter().zip(poses).enumerate() {
            for (local, shape) in &l.collision {
                out.push(SolidPiece {
                    pose: *pose * *local,
                    shape: shape.clone(),
                    part: i as u32,
                });
            }
        }
        out
    }

    /// The visual meshes posed by `poses`, one part per link (links without visuals are
    /// left out).
    #[must_use]
    pub fn posed_mesh(&self, poses: &[Pose]) -> TriMesh {
        let mut mesh = TriMesh::default();
        for (l, pose) in self.links.iter().zip(poses) {
            if l.visual.faces.is_empty() {
                continue;
            }
            let mut m = l.visual.clone();
            transform_mesh(&mut m, pose);
            mesh.append_part(&m, &l.name);
        }
        mesh
    }

    /// The collision pieces as one mesh (convex hulls tessellated), for inspection.
    #[must_use]
    pub fn collision_mesh(&self, poses: &[Pose]) -> TriMesh {
        let mut mesh = TriMesh::default();
        for piece in self.posed_pieces(poses) {
            let mut m = shape_mesh(&piece.shape);
            transform_mesh(&mut m, &piece.pose);
            mesh.append_part(&m, &self.links[piece.part as usize].name);
        }
        mesh
    }

    /// Index of a link by name.
    #[must_use]
    pub fn link(&self, name: &str) -> Option<usize> {
        self.links.iter().position(|l| l.name == name)
    }
}
