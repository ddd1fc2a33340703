//! Sampled grasps on the entity tree (stage 9, `grasp`): the shape and its task region, each
//! grasp's hand, the flow and then its refinement on the `ode_step` timeline, the metrics
//! as scalars.
//!
//! The flow is kept small: every step logs the palms of all K grasps as points
//! ([`paths::GRASP_PALMS`]), every hand as a quarter of its surface samples (512 points,
//! [`paths::grasp_hand_points`]) and the hands of the first [`GraspLogger::flow_hands`]
//! grasps as meshes; the other meshes appear at the last step only. A welded Shadow hand
//! mesh is ~0.4 MB in a recording, so 20 grasps × 11 steps of meshes would be ~80 MB.

use super::{RecordError, Recorder, Timeline, paths};
use crate::cloud::{Attribute, PointCloud, TriMesh};
use crate::flowgrasp::Flow;
use crate::grasp::{GraspMetrics, Summary};
use crate::hand::{BlockKind, HandModel};
use crate::pipeline::Stage;
use crate::pipeline::grasp::{GraspOutput, task_mask};
use crate::record::stages::candidate_color;
use crate::render::color::{ColorBy, MASK_SELECTED};

/// Every how many of the hand's surface samples go into its per-step point cloud.
const HAND_POINT_STRIDE: usize = 4;

/// Every how many refinement iterations the first `flow_hands` hands are logged as meshes
/// (their points are logged at every one): 40 iterations of a mesh took a 20-grasp
/// recording from 13 to 33 MB.
const REFINE_MESH_EVERY: usize = 5;

/// What [`GraspLogger::log`] records.
#[derive(Clone, Copy)]
pub struct GraspScene<'a> {
    /// The shape the grasps were sampled on (object frame, metres).
    pub shape: &'a PointCloud,
    /// The task region, one flag per shape point.
    pub mask: &'a [bool],
    /// The ground-truth object mesh, when known.
    pub object: Option<&'a TriMesh>,
    /// The hand the vectors pose.
    pub hand: &'a dyn HandModel,
    /// The sampled flow (states and final grasps).
    pub flow: &'a Flow,
    /// Metrics per grasp (empty to skip).
    pub metrics: &'a [GraspMetrics],
    /// Their summary.
    pub summary: Option<&'a Summary>,
}

/// Logs grasps and their flow.
#[derive(Debug, Clone, Copy)]
pub struct GraspLogger {
    /// Grasps whose hand mesh is logged at every ODE step (the others: points per step,
    /// the mesh at the last step). Default 1.
    pub flow_hands: usize,
}

impl Default for GraspLogger {
    fn default() -> Self {
        Self { flow_hands: 1 }
    }
}

/// The mesh with coincident vertices merged and no stored normals (the recorder computes
/// smooth ones): the hand's posed mesh repeats every vertex per face (flat shading), six
/// times as many as a shared mesh needs, which is most of a recording's size.
/// Hand-written: it is a map from exact coordinates to the first index seen.
#[must_use]
pub fn weld(mesh: &TriMesh) -> TriMesh {
    let mut index: std::collections::HashMap<[u32; 3], u32> = std::collections::HashMap::new();
    let mut vertices = Vec::new();
    let remap: Vec<u32> = mesh
        .vertices
        .iter()
        .map(|p| {
            let key = p.map(f32::to_bits);
            *index.entry(key).or_insert_with(|| {
                vertices.push(*p);
                u32::try_from(vertices.len() - 1).unwrap_or(u32::MAX)
            })
        })
        .collect();
    let faces = mesh
        .faces
        .iter()
        .map(|f| f.map(|i| remap.get(i as usize).copied().unwrap_or(i)))
        .collect();
    TriMesh {
        vertices,
        faces,
        normals: None,
        face_parts: mesh.face_parts.clone(),
        part_names: mesh.part_names.clone(),
    }
}

fn pose_err(entity: &str, e: &dyn std::fmt::Display) -> RecordError {
    RecordError::Log {
        entity: entity.to_owned(),
        reason: format!("cannot pose the hand: {e}"),
    }
}

impl GraspLogger {
    /// Logs stage 9's result ([`GraspOutput`]): its shape with the task region, the object
    /// mesh when the metrics measured against one, and `FlowGrasp`'s flow and metrics (as
    /// [`GraspLogger::log`]).
    ///
    /// # Errors
    /// As [`GraspLogger::log`].
    pub fn log_output(&self, rec: &Recorder, out: &GraspOutput) -> Result<(), RecordError> {
        // `log` colours the shape by `mask`, replacing the shape's own task attribute.
        let mask = task_mask(&out.shape);
        let metrics = out.flow_metrics();
        self.log(
            rec,
            &GraspScene {
                shape: &out.shape,
                mask: &mask,
                object: out.object.as_deref(),
                hand: out.hand.as_ref(),
                flow: &out.flow,
                metrics: &metrics,
                summary: Some(&out.summary),
            },
        )
    }

    /// Logs the scene at stage 9 (`grasp`): `world/input` (the shape coloured by its task
    /// mask), `world/input/task`, `world/truth` (the object mesh), then for `ode_step`
    /// 0..=steps (the flow) and steps+1..=steps+R (the refinement's R iterations) the palms of every grasp at `grasps/palms`, each hand's surface points at
    /// `grasps/{k}/hand_points` and the hand meshes of the first `flow_hands` grasps at
    /// `grasps/{k}/hand`; at the last step every hand mesh; the metrics at
    /// `grasps/{k}/{name}` and the summary at `metrics/grasp/{name}`. Leaves `ode_step` at
    /// the last step.
    ///
    /// # Errors
    /// What the recorder reports; a hand that cannot be posed (named by its entity).
    #[allow(clippy::too_many_lines)] // the shape, the object, each ODE step, the metrics
    pub fn log(&self, rec: &Recorder, scene: &GraspScene<'_>) -> Result<(), RecordError> {
        if !rec.is_enabled() {
            return Ok(());
        }
        let stage = Stage::Grasp;
        rec.set_stage(stage.index() as u32, stage.name())?;
        rec.set_time(Timeline::OdeStep, 0);
        let mut shape = scene.shape.clone();
        if scene.mask.len() == shape.len() {
            shape.attributes.insert(
                crate::cloud::TASK.to_owned(),
                Attribute::Mask(scene.mask.to_vec()),
            );
            rec.log_cloud(
                paths::INPUT,
                &shape,
                &ColorBy::Attribute(crate::cloud::TASK.to_owned()),
            )?;
            let task: Vec<[f32; 3]> = shape
                .positions
                .iter()
                .zip(scene.mask)
                .filter(|(_, m)| **m)
                .map(|(p, _)| *p)
                .collect();
            rec.log_positions(paths::INPUT_TASK, &task, MASK_SELECTED, None)?;
        } else {
            rec.log_cloud(paths::INPUT, &shape, &ColorBy::Rgb)?;
        }
        if let Some(mesh) = scene.object {
            rec.log_mesh(
                paths::TRUTH,
                mesh,
                &ColorBy::Solid(crate::render::color::MESH_DEFAULT),
            )?;
        }
        let flow = scene.flow;
        // The ODE's states, then the refinement's iterates (when the grasps were refined).
        let last = flow.frames();
        let translation = scene.hand.layout().block(BlockKind::Translation).cloned();
        for step in 0..=last {
            rec.set_time(Timeline::OdeStep, i64::try_from(step).unwrap_or(i64::MAX));
            let Some(xs) = flow.physical_at(step) else {
                break;
            };
            if let Some(b) = &translation {
                let palms: Vec<[f32; 3]> = xs
                    .iter()
                    .filter_map(|x| x.get(b.start..b.start + 3))
                    .map(|t| [t[0], t[1], t[2]])
                    .collect();
                rec.log_positions(paths::GRASP_PALMS, &palms, MASK_SELECTED, Some(0.004))?;
            }
            // Of the refinement's iterations only every REFINE_MESH_EVERY-th carries meshes.
            let mesh_step = flow
                .refine_iteration(step)
                .is_none_or(|i| i % REFINE_MESH_EVERY == 0);
            for (k, x) in xs.iter().enumerate() {
                let entity = paths::grasp_hand(k);
                let color = candidate_color(k);
                // Intermediate states may leave the joint limits; show them clamped.
                let x = scene.hand.layout().clamp_joints(x);
                let surface = scene.hand.surface(&x).map_err(|e| pose_err(&entity, &e))?;
                let sparse: Vec<[f32; 3]> = surface
                    .points
                    .iter()
                    .step_by(HAND_POINT_STRIDE)
                    .copied()
                    .collect();
                rec.log_positions(&paths::grasp_hand_points(k), &sparse, color, Some(0.002))?;
                if (k < self.flow_hands && mesh_step) || step == last {
                    let mesh = scene
                        .hand
                        .posed_mesh(&x)
                        .map_err(|e| pose_err(&entity, &e))?;
                    rec.log_mesh(&entity, &weld(&mesh), &ColorBy::Solid(color))?;
                }
            }
        }
        for (k, m) in scene.metrics.iter().enumerate() {
            let scalar =
                |name: &str, v: f32| rec.log_scalar(&paths::grasp_metric(k, name), f64::from(v));
            scalar("penetration_depth_cm", m.penetration_depth_cm)?;
            scalar("penetration_volume_cm3", m.penetration_volume_cm3)?;
            scalar("contact", if m.contact { 1.0 } else { 0.0 })?;
            scalar("min_signed_distance_cm", m.min_signed_distance_cm)?;
            if let Some(d) = m.displacement_cm {
                scalar("displacement_cm", d)?;
            }
            if let Some(s) = &m.six_direction {
                scalar("six_direction_success", if s.success { 1.0 } else { 0.0 })?;
            }
        }
        if let Some(s) = scene.summary {
            let metric = |name: &str, v: f32| {
                rec.log_scalar(&paths::metric(&format!("grasp/{name}")), f64::from(v))
            };
            metric("mean_penetration_depth_cm", s.mean_penetration_depth_cm)?;
            metric("mean_penetration_volume_cm3", s.mean_penetration_volume_cm3)?;
            metric("contact_ratio_percent", s.contact_ratio_percent)?;
            if let Some(d) = s.mean_displacement_cm {
                metric("mean_displacement_cm", d)?;
            }
            if let Some(p) = s.six_direction_success_percent {
                metric("six_direction_success_percent", p)?;
            }
        }
        rec.flush()
    }
}
