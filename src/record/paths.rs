//! The one entity tree and the timelines of every recording (DESIGN §3, `docs/recording.md`).
//!
//! Every caller builds paths through these constants and functions, so the app, the CLI and
//! the pipeline write the same tree and the blueprint ([`super::blueprint`]) finds it.
//!
//! ```text
//! world/input                 the partial input cloud P_in (object frame, metres)
//! world/input/visible         its points visible from the viewpoint under HPR
//! world/input/task            its task region (the regions stage)
//! world/truth                 the ground truth, when known (demo, evaluation)
//! world/layers/{id}_{name}    a layer of the app's scene (`tosc view`)
//! world/layers/{id}_{name}/selection  its selected points
//! world/viewpoint             Transform3D + Pinhole of the chosen viewpoint (OpenCV = RDF)
//! world/viewpoint/depth       its depth image (metres)
//! world/scans/{v}/points      view v of a virtual scan (`tosc scan`, the demo's input)
//! world/scans/{v}/camera      its scanner camera (Transform3D + Pinhole)
//! world/scans/{v}/camera/depth  its depth image
//! candidates/{i}/image        candidate i's RGB image, when the generator makes one
//! candidates/{i}/generated    P_gen^i in the generator's own frame
//! candidates/{i}/aligned      tr(k P_gen^i) in the input frame, one row per ICP iteration
//! candidates/{i}/fused        the fused candidate P_can^i
//! candidates/{i}/task         the task region of candidate i
//! candidates/{i}/icp_residual the ICP objective per iteration (scalar)
//! candidates/{i}/icp_refine_residual  the refinement's objective per step (scalar)
//! candidates/{i}/plausibility the DAE plausibility score s (scalar, Eq. 7)
//! restored                    the DAE-restored shape
//! grasps/{k}/hand             grasp k's hand mesh
//! metrics/{name}              evaluation scalars (CD-ℓ2, F-Score, …)
//! pipeline/stage              the current stage's name (a state lane)
//! log                         text messages
//! ```

use crate::pipeline::Stage;

/// Root of everything in the input's object frame.
pub const WORLD: &str = "world";
/// The partial input cloud.
pub const INPUT: &str = "world/input";
/// The input points visible from the viewpoint (HPR).
pub const INPUT_VISIBLE: &str = "world/input/visible";
/// The input points in the task region.
pub const INPUT_TASK: &str = "world/input/task";
/// The ground-truth complete shape, when known.
pub const TRUTH: &str = "world/truth";
/// The viewpoint camera: `Transform3D` (camera to object frame) and `Pinhole`.
pub const VIEWPOINT: &str = "world/viewpoint";
/// The viewpoint's depth image; under the pinhole so the viewer back-projects it in 3D.
pub const VIEWPOINT_DEPTH: &str = "world/viewpoint/depth";
/// Parent of the views of a virtual scan.
pub const SCANS: &str = "world/scans";
/// Parent of all candidates.
pub const CANDIDATES: &str = "candidates";
/// The DAE-restored shape.
pub const RESTORED: &str = "restored";
/// Parent of all grasps.
pub const GRASPS: &str = "grasps";
/// Parent of the evaluation scalars.
pub const METRICS: &str = "metrics";
/// The current stage's name, as a state lane over the `stage` timeline.
pub const STAGE: &str = "pipeline/stage";
/// Text messages.
pub const LOG: &str = "log";

/// `world/scans/{v}/points`: the partial cloud of scan view `v`.
#[must_use]
pub fn scan_points(v: usize) -> String {
    format!("{SCANS}/{v}/points")
}

/// `world/scans/{v}/camera`: the scanner camera of view `v`.
#[must_use]
pub fn scan_camera(v: usize) -> String {
    format!("{SCANS}/{v}/camera")
}

/// `world/scans/{v}/camera/depth`: the depth image of view `v`.
#[must_use]
pub fn scan_depth(v: usize) -> String {
    format!("{SCANS}/{v}/camera/depth")
}

/// Parent of the app's layers.
pub const LAYERS: &str = "world/layers";

/// `world/layers/{id}_{name}`: the app's layer `id` (a number that stays with the layer
/// while others come and go), named after its file; characters outside `[A-Za-z0-9_.-]`
/// become `_` so the name is one path part.
#[must_use]
pub fn layer(id: u64, name: &str) -> String {
    let clean: String = name
        .chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() || matches!(c, '_' | '-' | '.') {
                c
            } else {
                '_'
            }
        })
        .collect();
    format!("{LAYERS}/{id}_{clean}")
}

/// `world/layers/{id}_{name}/selection`: the selected points of that layer.
#[must_use]
pub fn layer_selection(id: u64, name: &str) -> String {
    format!("{}/selection", layer(id, name))
}

/// `candidates/{i}`: the root of candidate `i`.
#[must_use]
pub fn candidate(i: usize) -> String {
    format!("{CANDIDATES}/{i}")
}

/// `candidates/{i}/image`: candidate `i`'s RGB image.
#[must_use]
pub fn candidate_image(i: usize) -> String {
    format!("{CANDIDATES}/{i}/image")
}

/// `candidates/{i}/generated`: the generated shape in the generator's frame.
#[must_use]
pub fn candidate_generated(i: usize) -> String {
    format!("{CANDIDATES}/{i}/generated")
}

/// `candidates/{i}/aligned`: the generated shape aligned onto the input (Eq. 1).
#[must_use]
pub fn candidate_aligned(i: usize) -> String {
    format!("{CANDIDATES}/{i}/aligned")
}

/// `candidates/{i}/fused`: the fused candidate.
#[must_use]
pub fn candidate_fused(i: usize) -> String {
    format!("{CANDIDATES}/{i}/fused")
}

/// `candidates/{i}/task`: the candidate's task region.
#[must_use]
pub fn candidate_task(i: usize) -> String {
    format!("{CANDIDATES}/{i}/task")
}

/// `candidates/{i}/icp_residual`: the alignment objective per ICP iteration.
#[must_use]
pub fn candidate_icp_residual(i: usize) -> String {
    format!("{CANDIDATES}/{i}/icp_residual")
}

/// `candidates/{i}/icp_refine_residual`: the point-to-surface refinement's objective per
/// step (after the point-to-point iterations on `icp_iter`).
#[must_use]
pub fn candidate_icp_refine_residual(i: usize) -> String {
    format!("{CANDIDATES}/{i}/icp_refine_residual")
}

/// `candidates/{i}/plausibility`: the DAE plausibility score.
#[must_use]
pub fn candidate_plausibility(i: usize) -> String {
    format!("{CANDIDATES}/{i}/plausibility")
}

/// `grasps/{k}/hand`: grasp `k`'s hand.
#[must_use]
pub fn grasp_hand(k: usize) -> String {
    format!("{GRASPS}/{k}/hand")
}

/// `grasps/{k}/hand_points`: grasp `k`'s hand as sparse surface points (every ODE step).
#[must_use]
pub fn grasp_hand_points(k: usize) -> String {
    format!("{GRASPS}/{k}/hand_points")
}

/// `grasps/palms`: the palm positions of every sampled grasp, one row per ODE step.
pub const GRASP_PALMS: &str = "grasps/palms";

/// `grasps/{k}/{name}`: a metric of grasp `k` (e.g. `penetration_depth_cm`).
#[must_use]
pub fn grasp_metric(k: usize, name: &str) -> String {
    format!("{GRASPS}/{k}/{name}")
}

/// `metrics/{name}`: one evaluation scalar.
#[must_use]
pub fn metric(name: &str) -> String {
    format!("{METRICS}/{name}")
}

/// The timelines of a recording. All three are sequences; every row carries all three
/// (the recorder sets each to 0 at the start, and they are sticky), so an entity logged at
/// an early stage stays visible whichever timeline the viewer scrubs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Timeline {
    /// The pipeline stage (DESIGN §1's numbers, [`STAGE_NAMES`]).
    Stage,
    /// The ICP iteration of an alignment (0 = the start).
    IcpIter,
    /// The ODE step of the grasp flow (0 = the noise sample `x_0`).
    OdeStep,
}

impl Timeline {
    /// All timelines.
    pub const ALL: [Self; 3] = [Self::Stage, Self::IcpIter, Self::OdeStep];

    /// Its name in the recording.
    #[must_use]
    pub fn name(self) -> &'static str {
        match self {
            Self::Stage => "stage",
            Self::IcpIter => "icp_iter",
            Self::OdeStep => "ode_step",
        }
    }
}

/// The `stage` timeline index of the evaluation (stage 10 of DESIGN §1), after the
/// pipeline's stages ([`Stage::ALL`], whose indices the timeline uses).
pub const EVALUATE_STAGE: u32 = Stage::ALL.len() as u32;

/// The `stage` timeline index of a stage name ([`Stage::name`], or `evaluate`).
#[must_use]
pub fn stage_index(name: &str) -> Option<u32> {
    Stage::ALL
        .iter()
        .find(|s| s.name() == name)
        .map(|s| s.index() as u32)
        .or((name == "evaluate").then_some(EVALUATE_STAGE))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn paths_follow_the_design_tree() {
        assert_eq!(candidate_aligned(3), "candidates/3/aligned");
        assert_eq!(candidate_plausibility(0), "candidates/0/plausibility");
        assert_eq!(grasp_hand(12), "grasps/12/hand");
        assert_eq!(
            grasp_metric(3, "penetration_depth_cm"),
            "grasps/3/penetration_depth_cm"
        );
        assert!(GRASP_PALMS.starts_with(GRASPS));
        assert_eq!(metric("cd_l2"), "metrics/cd_l2");
        assert_eq!(layer(3, "my mug/v2.ply"), "world/layers/3_my_mug_v2.ply");
        assert_eq!(
            layer_selection(0, "a.ply"),
            "world/layers/0_a.ply/selection"
        );
        assert!(VIEWPOINT_DEPTH.starts_with(VIEWPOINT));
        assert!(INPUT.starts_with(WORLD) && TRUTH.starts_with(WORLD));
    }

    #[test]
    fn stages_are_numbered_as_in_the_design() {
        assert_eq!(stage_index("input"), Some(0));
        assert_eq!(stage_index("align"), Some(5));
        assert_eq!(stage_index("evaluate"), Some(10));
        assert_eq!(stage_index("nope"), None);
        let names: Vec<_> = Timeline::ALL.iter().map(|t| t.name()).collect();
        assert_eq!(names, ["stage", "icp_iter", "ode_step"]);
    }
}
