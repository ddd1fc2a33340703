//! MANO-format hands: linear blend skinning (Romero et al. 2017, the SMPL formulation) and
//! the reference's 61-dim grasp vector.
//!
//! Skinning, for J joints, pose θ (J axis-angle triples, joint 0 the global rotation) and
//! shape β:
//! ```text
//! 1. v_shaped = T + S β                     (template plus shape blend shapes)
//! 2. J = 𝒥 v_shaped                          (joint regressor)
//! 3. v_posed = v_shaped + P (R(θ_k) − I)_k≥1 (pose blend shapes on the flattened,
//!                                             row-major rotation residuals of joints 1..J)
//! 4. G_k = G_parent(k) · [R(θ_k) | J_k − J_parent(k)],  G_0 = [R(θ_0) | J_0]
//! 5. v = Σ_k w_ik · G_k · [I | −J_k] · v_posed_i
//! ```
//!
//! MANO's flat hand mean is used (no `hands_mean` is added), as in the reference. The grasp
//! vector (`grasp_normalization.json`, bundled in `assets/hands/mano/`) is
//! `[global rotation 3 | 15 finger joints × 3 | betas 10 | translation 3]`, and the hand's
//! vertices in the object frame are `MANO(θ, β) − J_centre + translation` with `J_centre` the
//! posed middle-finger MCP (MANO joint 4, the reference's keypoint 9).
//!
//! The `.npz` (made by `scripts/convert_mano.py`) holds `v_template` (N×3), `faces` (F×3),
//! `J_regressor` (J×N), `weights` (N×J), `kintree_table` (2×J, row 0 the parents; the
//! root's parent any value outside 0..J), `shapedirs` (N×3×B), `posedirs` (N×3×9(J−1)),
//! all float64 or int64; see `docs/hands.md`.

use std::io::Cursor;

use npyz::WriterBuilder;
use std::path::{Path, PathBuf};

use glam::{DMat3, DVec3, Vec3};
use parry3d::math::Pose;
use parry3d::shape::{SharedShape, TriMeshFlags};
use serde::Deserialize;

use super::layout::{Block, BlockKind, VectorLayout};
use super::{HandError, HandModel, HandSurface, SolidPiece, check_vector, rotation, v3};
use crate::cloud::TriMesh;
use crate::cloud::io::{IoError, NumArray, read_arrays};

/// The joint the reference centres the hand on (middle-finger MCP, keypoint 9 in SNAP order).
pub const MANO_CENTER_JOINT: usize = 4;
/// MANO finger names per joint (MANO order: index, middle, pinky, ring, thumb; 3 each).
pub const MANO_JOINT_NAMES: [&str; 16] = [
    "wrist", "index1", "index2", "index3", "middle1", "middle2", "middle3", "pinky1", "pinky2",
    "pinky3", "ring1", "ring2", "ring3", "thumb1", "thumb2", "thumb3",
];
/// The reference's layout and bounds, bundled.
const NORMALISATION_JSON: &str = include_str!("../../assets/hands/mano/grasp_normalization.json");

/// A MANO-format skinned model.
#[derive(Debug, Clone, PartialEq)]
pub struct ManoModel {
    /// Rest template, N vertices.
    pub v_template: Vec<[f64; 3]>,
    /// Triangles of the model.
    pub faces: Vec<[u32; 3]>,
    /// Joint regressor, J×N row-major.
    pub j_regressor: Vec<f64>,
    /// Skinning weights, N×J row-major.
    pub weights: Vec<f64>,
    /// Parent of each joint (`None` for the root); parents come before children.
    pub parents: Vec<Option<usize>>,
    /// Shape blend shapes, N×3×B row-major.
    pub shapedirs: Vec<f64>,
    /// Number of shape coefficients B.
    pub num_betas: usize,
    /// Pose blend shapes, N×3×9(J−1) row-major.
    pub posedirs: Vec<f64>,
}

/// Skinned vertices and posed joints.
#[derive(Debug, Clone, PartialEq)]
pub struct ManoOutput {
    /// Posed vertices.
    pub vertices: Vec<[f64; 3]>,
    /// Posed joint positions.
    pub joints: Vec<[f64; 3]>,
}

fn mat_of(r: [[f64; 3]; 3]) -> DMat3 {
    // `rodrigues` is row-major; glam is column-major.
    DMat3::from_cols_array_2d(&r).transpose()
}

impl ManoModel {
    /// Number of vertices N.
    #[must_use]
    pub fn num_vertices(&self) -> usize {
        self.v_template.len()
    }

    /// Number of joints J.
    #[must_use]
    pub fn num_joints(&self) -> usize {
        self.parents.len()
    }

    /// Checks every array's size against N, J and B.
    fn validate(&self, path: &Path) -> Result<(), HandError> {
        let (n, j, b) = (self.num_vertices(), self.num_joints(), self.num_betas);
        let bad = |detail: String| {
            Err(HandError::Invalid {
                path: path.to_path_buf(),
                detail,
            })
        };
        if n == 0 || j == 0 {
            return bad("the model has no vertices or no joints".into());
        }
        if self.j_regressor.len() != j * n {
            return bad(format!(
                "J_regressor has {} values, expected {j}×{n}",
                self.j_regressor.len()
            ));
        }
        if self.weights.len() != n * j {
            return bad(format!(
                "weights has {} values, expected {n}×{j}",
                self.weights.len()
            ));
        }
        if self.shapedirs.len() != n * 3 * b {
            return bad(format!(
                "shapedirs has {} values, expected {n}×3×{b}",
                self.shapedirs.len()
            ));
        }
        let p = 9 * (j - 1);
        if self.posedirs.len() != n * 3 * p {
            return bad(format!(
                "posedirs has {} values, expected {n}×3×{p}",
                self.posedirs.len()
            ));
        }
        if let Some(f) = self.faces.iter().flatten().find(|&&i| i as usize >= n) {
            return bad(format!("face index {f} out of range (N = {n})"));
        }
        for (k, p) in self.parents.iter().enumerate() {
            if p.is_some_and(|p| p >= k) {
                return bad(format!("joint {k}'s parent does not come before it"));
            }
        }
        if self.parents.first() != Some(&None) {
            return bad("joint 0 must be the root".into());
        }
        Ok(())
    }

    /// Reads a model from the `.npz` of `scripts/convert_mano.py` (keys in the module docs).
    ///
    /// # Errors
    /// The file cannot be read, a key is missing, or the arrays' sizes disagree.
    pub fn load(path: &Path) -> Result<Self, HandError> {
        let arrays = read_arrays(path)?;
        let invalid = |detail: String| HandError::Invalid {
            path: path.to_path_buf(),
            detail,
        };
        let get = |key: &str| -> Result<&NumArray, HandError> {
            arrays
                .iter()
                .find(|a| a.name == key)
                .ok_or_else(|| invalid(format!("key {key:?} missing")))
        };
        let rows3 = |a: &NumArray| -> Result<Vec<[f64; 3]>, HandError> {
            if a.shape.len() != 2 || a.shape[1] != 3 {
                return Err(invalid(format!(
                    "{:?} must be N×3, is {:?}",
                    a.name, a.shape
                )));
            }
            Ok(a.values
                .chunks_exact(3)
                .map(|c| [c[0], c[1], c[2]])
                .collect())
        };
        let v_template = rows3(get("v_template")?)?;
        let faces = rows3(get("faces")?)?
            .into_iter()
            .map(|f| {
                if f.iter()
                    .all(|&i| i >= 0.0 && i.fract() == 0.0 && i < f64::from(u32::MAX))
                {
                    Ok(f.map(|i| i as u32))
                } else {
                    Err(invalid("faces must hold non-negative integers".into()))
                }
            })
            .collect::<Result<Vec<_>, _>>()?;
        let kin = get("kintree_table")?;
        if kin.shape.len() != 2 || kin.shape[0] != 2 {
            return Err(invalid(format!(
                "kintree_table must be 2×J, is {:?}",
                kin.shape
            )));
        }
        let j = kin.shape[1];
        let parents = kin.values[..j]
            .iter()
            .map(|&p| (p >= 0.0 && p < j as f64).then_some(p as usize))
            .collect();
        let shapedirs = get("shapedirs")?;
        let num_betas = match shapedirs.shape.as_slice() {
            [_, 3, b] => *b,
            s => return Err(invalid(format!("shapedirs must be N×3×B, is {s:?}"))),
        };
        let model = Self {
            v_template,
            faces,
            j_regressor: get("J_regressor")?.values.clone(),
            weights: get("weights")?.values.clone(),
            parents,
            shapedirs: shapedirs.values.clone(),
            num_betas,
            posedirs: get("posedirs")?.values.clone(),
        };
        model.validate(path)?;
        Ok(model)
    }

    /// Writes the model in the `.npz` layout [`Self::load`] reads (float64, int64).
    ///
    /// # Errors
    /// The file cannot be written.
    pub fn write_npz(&self, path: &Path) -> Result<(), IoError> {
        let (n, j, b) = (
            self.num_vertices() as u64,
            self.num_joints() as u64,
            self.num_betas as u64,
        );
        let write = || -> std::io::Result<Vec<u8>> {
            let mut npz = npyz::npz::NpzWriter::new(Cursor::new(Vec::new()));
            let mut put = |name: &str, shape: &[u64], values: Vec<f64>| -> std::io::Result<()> {
                let mut w = npz
                    .array::<f64>(name, npyz::zip::write::FileOptions::default())?
                    .default_dtype()
                    .shape(shape)
                    .begin_nd()?;
                w.extend(values)?;
                w.finish()
            };
            put(
                "v_template",
                &[n, 3],
                self.v_template.iter().flatten().copied().collect(),
            )?;
            put("J_regressor", &[j, n], self.j_regressor.clone())?;
            put("weights", &[n, j], self.weights.clone())?;
            put("shapedirs", &[n, 3, b], self.shapedirs.clone())?;
            put("posedirs", &[n, 3, 9 * (j - 1)], self.posedirs.clone())?;
            let mut put_i = |name: &str, shape: &[u64], values: Vec<i64>| -> std::io::Result<()> {
                let mut w = npz
                    .array::<i64>(name, npyz::zip::write::FileOptions::default())?
                    .default_dtype()
                    .shape(shape)
                    .begin_nd()?;
                w.extend(values)?;
                w.finish()
            };
            put_i(
                "faces",
                &[self.faces.len() as u64, 3],
                self.faces.iter().flatten().map(|&i| i64::from(i)).collect(),
            )?;
            let mut kin: Vec<i64> = self
                .parents
                .iter()
                .map(|p| p.map_or(-1, |p| p as i64))
                .collect();
            kin.extend(0..j as i64);
            put_i("kintree_table", &[2, j], kin)?;
            let cursor = npz.zip_writer().finish()?;
            Ok(cursor.into_inner())
        };
        let bytes = write().map_err(|e| IoError::new(path, e))?;
        crate::cloud::io::atomic_write(path, |w| w.write_all(&bytes))
    }

    /// Linear blend skinning for an axis-angle pose (3J values) and shape coefficients (up to
    /// B; missing ones are 0, extra ones ignored).
    #[must_use]
    pub fn forward(&self, pose: &[f64], betas: &[f64]) -> ManoOutput {
        let (n, jn, b) = (self.num_vertices(), self.num_joints(), self.num_betas);
        let beta = |k: usize| betas.get(k).copied().unwrap_or(0.0);
        // 1. Shape blend shapes.
        let v_shaped: Vec<DVec3> = (0..n)
            .map(|i| {
                let mut v = DVec3::from(self.v_template[i]);
                for (d, c) in [&mut v.x, &mut v.y, &mut v.z].into_iter().enumerate() {
                    let row = &self.shapedirs[(i * 3 + d) * b..(i * 3 + d + 1) * b];
                    *c += row
                        .iter()
                        .enumerate()
                        .map(|(k, s)| s * beta(k))
                        .sum::<f64>();
                }
                v
            })
            .collect();
        // 2. Joint regressor.
        let joints: Vec<DVec3> = (0..jn)
            .map(|k| {
                self.j_regressor[k * n..(k + 1) * n]
                    .iter()
                    .zip(&v_shaped)
                    .filter(|(w, _)| **w != 0.0)
                    .map(|(w, v)| *w * *v)
                    .sum()
            })
            .collect();
        let rot: Vec<DMat3> = (0..jn)
            .map(|k| {
                let a = |d: usize| pose.get(3 * k + d).copied().unwrap_or(0.0);
                mat_of(rotation::rodrigues([a(0), a(1), a(2)]))
            })
            .collect();
        // 3. Pose blend shapes on (R_k − I), k ≥ 1, row-major.
        let mut feature = Vec::with_capacity(9 * (jn - 1));
        for r in &rot[1..] {
            let m = *r - DMat3::IDENTITY;
            for row in 0..3 {
                for col in 0..3 {
                    feature.push(m.col(col)[row]);
                }
            }
        }
        let p = feature.len();
        let v_posed: Vec<DVec3> = if feature.iter().all(|&f| f == 0.0) {
            v_shaped
        } else {
            v_shaped
                .iter()
                .enumerate()
                .map(|(i, v)| {
                    let mut out = *v;
                    for (d, c) in [&mut out.x, &mut out.y, &mut out.z].into_iter().enumerate() {
                        let row = &self.posedirs[(i * 3 + d) * p..(i * 3 + d + 1) * p];
                        *c += row.iter().zip(&feature).map(|(a, f)| a * f).sum::<f64>();
                    }
                    out
                })
                .collect()
        };
        // 4. Kinematic chain: world rotation and translation of each joint.
        let mut g_rot = vec![DMat3::IDENTITY; jn];
        let mut g_t = vec![DVec3::ZERO; jn];
        for k in 0..jn {
            match self.parents[k] {
                None => {
                    g_rot[k] = rot[k];
                    g_t[k] = joints[k];
                }
                Some(par) => {
                    g_rot[k] = g_rot[par] * rot[k];
                    g_t[k] = g_rot[par] * (joints[k] - joints[par]) + g_t[par];
                }
            }
        }
        // 5. Skinning with the rest-pose offsets removed: A_k x = G_k (x − J_k).
        let vertices = v_posed
            .iter()
            .enumerate()
            .map(|(i, v)| {
                let mut out = DVec3::ZERO;
                for k in 0..jn {
                    let w = self.weights[i * jn + k];
                    if w != 0.0 {
                        out += w * (g_rot[k] * (*v - joints[k]) + g_t[k]);
                    }
                }
                out.to_array()
            })
            .collect();
        ManoOutput {
            vertices,
            joints: g_t.iter().map(DVec3::to_array).collect(),
        }
    }

    /// Faces that close the mesh's boundary loops (MANO's open wrist: one loop of 16 edges,
    /// closed by a fan of 14 triangles, as the reference's 1552-face hand), oriented so that
    /// each boundary edge gets its opposite half-edge.
    #[must_use]
    pub fn closing_faces(&self) -> Vec<[u32; 3]> {
        use std::collections::BTreeMap;
        let mut half: BTreeMap<(u32, u32), usize> = BTreeMap::new();
        for f in &self.faces {
            for e in 0..3 {
                *half.entry((f[e], f[(e + 1) % 3])).or_default() += 1;
            }
        }
        // Boundary half-edges: a→b with no b→a. Follow them into loops.
        let mut next: BTreeMap<u32, u32> = BTreeMap::new();
        for &(a, b) in half.keys() {
            if !half.contains_key(&(b, a)) {
                next.insert(a, b);
            }
        }
        let mut out = Vec::new();
        while let Some((&start, _)) = next.iter().next() {
            let mut ring = vec![start];
            let mut cur = start;
            while let Some(n) = next.remove(&cur) {
                if n == start {
                    break;
                }
                ring.push(n);
                cur = n;
            }
            // The new faces traverse each boundary edge v_i → v_{i+1} backwards.
            for i in 1..ring.len().saturating_sub(1) {
                out.push([ring[0], ring[i + 1], ring[i]]);
            }
        }
        out
    }
}

#[derive(Deserialize)]
struct NormalisationFile {
    dims: usize,
    lower: Vec<f32>,
    upper: Vec<f32>,
    layout: Vec<NormBlock>,
}

#[derive(Deserialize)]
struct NormBlock {
    name: String,
    start: usize,
    end: usize,
}

/// The reference's 61-dim layout and bounds (`grasp_normalization.json`).
///
/// # Panics
/// Never: the bundled JSON is checked by a unit test.
#[must_use]
pub fn reference_layout() -> VectorLayout {
    #[allow(clippy::expect_used)] // the bundled file is fixed and tested
    let file: NormalisationFile =
        serde_json::from_str(NORMALISATION_JSON).expect("bundled grasp_normalization.json parses");
    let mut names = Vec::with_capacity(file.dims);
    names.extend(["global_rx", "global_ry", "global_rz"].map(String::from));
    for j in &MANO_JOINT_NAMES[1..] {
        names.extend(["x", "y", "z"].map(|a| format!("{j}_{a}")));
    }
    names.extend((0..10).map(|k| format!("beta{k}")));
    names.extend(["tx", "ty", "tz"].map(String::from));
    let blocks = file
        .layout
        .iter()
        .map(|b| Block {
            name: b.name.clone(),
            kind: match b.name.as_str() {
                "global_rotation_axis_angle" => BlockKind::AxisAngle,
                "betas" => BlockKind::Shape,
                "joint9_translation_m" => BlockKind::Translation,
                _ => BlockKind::Joints,
            },
            start: b.start,
            end: b.end,
        })
        .collect();
    VectorLayout {
        names,
        blocks,
        lower: file.lower,
        upper: file.upper,
    }
}

/// A MANO model as a [`HandModel`] in the reference's 61-dim layout.
#[derive(Debug, Clone)]
pub struct ManoHand {
    /// The skinned model (16 joints, ≥ 10 betas).
    pub model: ManoModel,
    /// Faces closing the wrist.
    pub closing: Vec<[u32; 3]>,
    layout: VectorLayout,
    parts: Vec<String>,
    /// Where the model came from.
    pub path: PathBuf,
}

impl ManoHand {
    /// Loads a `.npz` model.
    ///
    /// # Errors
    /// As [`ManoModel::load`]; also a model without 16 joints or 10 betas.
    pub fn load(path: &Path) -> Result<Self, HandError> {
        Self::new(ManoModel::load(path)?, path)
    }

    /// Wraps a model (`path` names it in errors).
    ///
    /// # Errors
    /// A model without 16 joints or with fewer than 10 betas.
    pub fn new(model: ManoModel, path: &Path) -> Result<Self, HandError> {
        if model.num_joints() != 16 || model.num_betas < 10 {
            return Err(HandError::Invalid {
                path: path.to_path_buf(),
                detail: format!(
                    "the 61-dim layout needs 16 joints and 10 betas, the model has {} and {}",
                    model.num_joints(),
                    model.num_betas
                ),
            });
        }
        Ok(Self {
            closing: model.closing_faces(),
            model,
            layout: reference_layout(),
            parts: MANO_JOINT_NAMES.map(String::from).into(),
            path: path.to_path_buf(),
        })
    }

    /// Object-frame vertices and joints of a 61-dim (de-normalised) vector.
    ///
    /// # Errors
    /// A vector of the wrong length or with non-finite values.
    pub fn pose(&self, x: &[f32]) -> Result<ManoOutput, HandError> {
        check_vector("mano", &self.layout, x)?;
        let pose: Vec<f64> = x[..48].iter().map(|&v| f64::from(v)).collect();
        let betas: Vec<f64> = x[48..58].iter().map(|&v| f64::from(v)).collect();
        let t = DVec3::new(f64::from(x[58]), f64::from(x[59]), f64::from(x[60]));
        let mut out = self.model.forward(&pose, &betas);
        let shift = t - DVec3::from(out.joints[MANO_CENTER_JOINT]);
        for v in out.vertices.iter_mut().chain(out.joints.iter_mut()) {
            *v = (DVec3::from(*v) + shift).to_array();
        }
        Ok(out)
    }

    fn mesh_of(&self, out: &ManoOutput) -> TriMesh {
        let vertices: Vec<[f32; 3]> = out.vertices.iter().map(|v| v.map(|c| c as f32)).collect();
        let mut faces = self.model.faces.clone();
        faces.extend_from_slice(&self.closing);
        // Part per face: the joint with most weight at the face's first vertex.
        let jn = self.model.num_joints();
        let parts = faces
            .iter()
            .map(|f| {
                let w = &self.model.weights[f[0] as usize * jn..(f[0] as usize + 1) * jn];
                w.iter()
                    .enumerate()
                    .max_by(|a, b| a.1.total_cmp(b.1))
                    .map_or(0, |(k, _)| k as u32)
            })
            .collect();
        let mut mesh = TriMesh {
            vertices,
            faces,
            normals: None,
            face_parts: Some(parts),
            part_names: self.parts.clone(),
        };
        mesh.normals = Some(mesh.vertex_normals());
        mesh
    }
}

impl HandModel for ManoHand {
    fn name(&self) -> &'static str {
        "mano"
    }

    fn layout(&self) -> &VectorLayout {
        &self.layout
    }

    fn part_names(&self) -> &[String] {
        &self.parts
    }

    fn rest_vector(&self) -> Vec<f32> {
        vec![0.0; 61]
    }

    fn base_pose(&self, x: &[f32]) -> Result<Pose, HandError> {
        check_vector("mano", &self.layout, x)?;
        Ok(Pose::from_parts(
            Vec3::new(x[58], x[59], x[60]),
            rotation::from_axis_angle(Vec3::new(x[0], x[1], x[2])),
        ))
    }

    fn surface(&self, x: &[f32]) -> Result<HandSurface, HandError> {
        let out = self.pose(x)?;
        let mesh = self.mesh_of(&out);
        let jn = self.model.num_joints();
        let part = (0..self.model.num_vertices())
            .map(|i| {
                self.model.weights[i * jn..(i + 1) * jn]
                    .iter()
                    .enumerate()
                    .max_by(|a, b| a.1.total_cmp(b.1))
                    .map_or(0, |(k, _)| k as u32)
            })
            .collect();
        Ok(HandSurface {
            normals: mesh.normals.unwrap_or_default(),
            points: mesh.vertices,
            part,
        })
    }

    fn solid_pieces(&self, x: &[f32]) -> Result<Vec<SolidPiece>, HandError> {
        let mesh = self.mesh_of(&self.pose(x)?);
        let shape = SharedShape::trimesh_with_flags(
            mesh.vertices.iter().map(|&p| v3(p)).collect(),
            mesh.faces,
            TriMeshFlags::ORIENTED | TriMeshFlags::MERGE_DUPLICATE_VERTICES,
        )
        .map_err(|e| HandError::Invalid {
            path: self.path.clone(),
            detail: format!("posed mesh: {e}"),
        })?;
        Ok(vec![SolidPiece {
            pose: Pose::IDENTITY,
            shape,
            part: 0,
        }])
    }

    fn posed_mesh(&self, x: &[f32]) -> Result<TriMesh, HandError> {
        Ok(self.mesh_of(&self.pose(x)?))
    }
}
