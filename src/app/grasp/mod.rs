//! The grasp stage inside the app (the Grasp tab, View ▸ Grasp panel or Ctrl+G):
//! `FlowGrasp`'s K grasps on the restored shape (or the active cloud), each with its metrics
//! in a sortable list; the selected hand drawn on the shape with its contact points (green)
//! and penetrating points (red); an ODE-step slider that scrubs the selected grasp along its
//! flow from noise to the final pose. With "synthesiser" on, the optimisation baseline's
//! grasps are listed beside `FlowGrasp`'s.
//!
//! The shape is the Pipeline panel's restored shape with its task mask when a run got that
//! far (then the grasps are stage 9 of the Pipeline panel's pipeline, cached with the
//! stages before it), else the active cloud with its painted selection as the task region
//! (the whole cloud when nothing is painted), on a job through the grasp stage's one entry
//! point ([`crate::pipeline::grasp::grasp`] with a
//! [`GraspTarget`](crate::pipeline::grasp::GraspTarget), as `tosc run --grasps`
//! and `tosc grasp`); the hand and the model load once.
//!
//! [`GraspPanel`] owns its state: `ui` (in `ui.rs`) returns [`Command`]s, `apply` (in
//! `run.rs`) carries them out. Stage 9's parameters are
//! [`PipelineParams::grasp`](crate::pipeline::PipelineParams) of the persisted pipeline
//! settings, edited whole ([`GraspCommand::EditParams`]).

mod run;
mod ui;

use std::path::PathBuf;
use std::sync::Arc;

use serde::{Deserialize, Serialize};

use super::command::Command;
use crate::cloud::PointCloud;
use crate::flowgrasp::Flow;
use crate::grasp::Summary;
use crate::pipeline::grasp::{EvaluatedGrasp, FlowGraspModel, GraspModel as _, GraspParams};

/// Layer names of the panel's results (fixed, so Rerun entities stay put).
pub mod names {
    /// The selected grasp's hand (at the selected step: of the flow, then of the refinement).
    pub const HAND: &str = "grasp: hand";
    /// Hand points within the contact threshold of the surface.
    pub const CONTACTS: &str = "grasp: contact points";
    /// Hand points inside the object.
    pub const PENETRATING: &str = "grasp: penetrating points";
}

/// Colour of the contact points.
const CONTACT_COLOR: [u8; 3] = [60, 200, 90];
/// Colour of the penetrating points.
const PENETRATING_COLOR: [u8; 3] = [230, 50, 40];
/// Colour of the hand mesh.
const HAND_COLOR: [u8; 3] = [225, 190, 160];

/// The grasp panel's own setting (persisted with the app's state); stage 9's parameters
/// are the pipeline settings'.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(default)]
pub struct GraspSettings {
    /// A FlowGrasp model (encoder file or the folder of both); `None`: the shipped one.
    pub model: Option<PathBuf>,
}

/// The up axis of the shape the panel grasps (the shipped model knows objects standing
/// along +y; [`UpFrame`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum UpAxis {
    /// The fitted prior's up axis when the shape is the pipeline's, else +y.
    #[default]
    Auto,
    /// +x.
    PosX,
    /// +y (the model's own frame).
    PosY,
    /// +z (most scanners' and ROS's convention).
    PosZ,
    /// −x.
    NegX,
    /// −y.
    NegY,
    /// −z.
    NegZ,
}

impl UpAxis {
    /// Every choice, in menu order.
    pub const ALL: [Self; 7] = [
        Self::Auto,
        Self::PosY,
        Self::PosZ,
        Self::PosX,
        Self::NegY,
        Self::NegZ,
        Self::NegX,
    ];

    /// Its label.
    #[must_use]
    pub fn name(self) -> &'static str {
        match self {
            Self::Auto => "auto",
            Self::PosX => "+x",
            Self::PosY => "+y",
            Self::PosZ => "+z",
            Self::NegX => "-x",
            Self::NegY => "-y",
            Self::NegZ => "-z",
        }
    }

    /// The choice for a direction (`GraspParams::up`); a direction off the axes shows as
    /// the nearest axis.
    #[must_use]
    pub fn of(up: Option<[f32; 3]>) -> Self {
        let Some(d) = up else {
            return Self::Auto;
        };
        let dot = |u: Self| {
            u.direction().map_or(f32::NEG_INFINITY, |v| {
                v[0] * d[0] + v[1] * d[1] + v[2] * d[2]
            })
        };
        Self::ALL
            .into_iter()
            .max_by(|a, b| dot(*a).total_cmp(&dot(*b)))
            .unwrap_or(Self::Auto)
    }

    /// The direction, `None` for [`UpAxis::Auto`].
    #[must_use]
    pub fn direction(self) -> Option<[f32; 3]> {
        Some(match self {
            Self::Auto => return None,
            Self::PosX => [1.0, 0.0, 0.0],
            Self::PosY => [0.0, 1.0, 0.0],
            Self::PosZ => [0.0, 0.0, 1.0],
            Self::NegX => [-1.0, 0.0, 0.0],
            Self::NegY => [0.0, -1.0, 0.0],
            Self::NegZ => [0.0, 0.0, -1.0],
        })
    }
}

/// How the grasp list is ordered.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum GraspSort {
    /// Origin, then sampling order.
    #[default]
    Index,
    /// Shallowest penetration first.
    Depth,
    /// Smallest penetration volume first.
    Volume,
    /// Most hand points in contact first.
    Contact,
}

/// What the Grasp panel asks for.
#[derive(Debug, Clone, PartialEq)]
pub enum GraspCommand {
    /// Show or hide the panel.
    Show(bool),
    /// Stage 9's parameters at once (K, steps, solver, seed, up axis, synthesiser, ...).
    EditParams(Box<GraspParams>),
    /// The model (`None`: the shipped one).
    SetModel(Option<PathBuf>),
    /// Sample and evaluate on the current shape.
    Run,
    /// Show grasp `i` of the list (in run order: FlowGrasp's, then the synthesiser's).
    Select(usize),
    /// Show the selected grasp at step `s` of [`crate::flowgrasp::Flow::physical_at`] (the
    /// ODE's, then the refinement's; `None`: the final pose).
    SetStep(Option<usize>),
    /// Order the list.
    Sort(GraspSort),
}

/// What a run produced.
#[derive(Debug)]
pub struct GraspPanelResult {
    /// The shape grasped, with its `task` mask.
    pub shape: PointCloud,
    /// Where the shape came from (for the panel's label).
    pub source: String,
    /// `FlowGrasp`'s flow (every ODE state).
    pub flow: Flow,
    /// Every grasp with its metrics: `FlowGrasp`'s in sampling order, then the
    /// synthesiser's.
    pub grasps: Vec<EvaluatedGrasp>,
    /// `FlowGrasp`'s summary.
    pub summary: Summary,
    /// The up axis the grasps were sampled in (object frame) and where it came from.
    pub up: ([f32; 3], &'static str),
    /// Wall time of the run, seconds.
    pub seconds: f64,
}

/// The loaded hand and model, handed back by the job so the next run reuses them.
#[derive(Clone)]
pub struct GraspTools {
    model: Arc<FlowGraspModel>,
    model_path: Option<PathBuf>,
    /// The DAE that finds a loaded cloud's up axis (`pipeline::up`), loaded on first need.
    dae: Option<Arc<crate::models::dae::Dae>>,
}

impl std::fmt::Debug for GraspTools {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("GraspTools")
            .field("model", &self.model.info().encoder)
            .field("hand", &self.model.hand().name())
            .finish_non_exhaustive()
    }
}

/// A finished grasp job.
pub type GraspOutcome = Result<(GraspTools, Arc<GraspPanelResult>), String>;

/// The Grasp panel: its run, its result and what it draws.
#[derive(Debug, Default)]
pub struct GraspPanel {
    tools: Option<GraspTools>,
    running: bool,
    result: Option<Arc<GraspPanelResult>>,
    error: Option<String>,
    selected: usize,
    step: Option<usize>,
    sort: GraspSort,
    hand_layer: Option<u64>,
    contacts_layer: Option<u64>,
    penetrating_layer: Option<u64>,
    /// A run waits for stage 9 of the app's pipeline (the restored shape's grasps).
    via_pipeline: bool,
}

impl GraspPanel {
    /// The last run's result.
    #[must_use]
    pub fn result(&self) -> Option<&GraspPanelResult> {
        self.result.as_deref()
    }

    /// Whether a run is in progress.
    #[must_use]
    pub fn running(&self) -> bool {
        self.running
    }

    /// The last run's error.
    #[must_use]
    pub fn error(&self) -> Option<&str> {
        self.error.as_deref()
    }

    /// The selected grasp (index into [`GraspPanelResult::grasps`]) and step.
    #[must_use]
    pub fn selection(&self) -> (usize, Option<usize>) {
        (self.selected, self.step)
    }

    /// The list's order: indices into [`GraspPanelResult::grasps`].
    #[must_use]
    pub fn order(&self) -> Vec<usize> {
        let Some(r) = &self.result else {
            return Vec::new();
        };
        let mut idx: Vec<usize> = (0..r.grasps.len()).collect();
        let m = |i: usize| &r.grasps[i].metrics;
        match self.sort {
            GraspSort::Index => {}
            GraspSort::Depth => idx.sort_by(|&a, &b| {
                m(a).penetration_depth_cm
                    .total_cmp(&m(b).penetration_depth_cm)
            }),
            GraspSort::Volume => idx.sort_by(|&a, &b| {
                m(a).penetration_volume_cm3
                    .total_cmp(&m(b).penetration_volume_cm3)
            }),
            GraspSort::Contact => {
                idx.sort_by_key(|&i| std::cmp::Reverse(m(i).contact_points));
            }
        }
        idx
    }
}

/// What the panel's drawing reads of the app beside its own state.
#[derive(Debug, Clone, Copy)]
pub struct PanelContext<'a> {
    /// The panel's setting.
    pub settings: &'a GraspSettings,
    /// Stage 9's parameters.
    pub params: &'a GraspParams,
}

fn push(out: &mut Vec<Command>, c: GraspCommand) {
    out.push(Command::Grasp(c));
}
