//! What survives a restart (eframe persistence): recent files, panel settings and tool
//! settings. Runtime data (loaded geometry, GPU resources, workers) lives in
//! [`super::InspectorApp`] beside it, never in here.

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use super::selection::{Depth, Op};

/// Key of [`AppState`] in eframe's storage.
pub const STORAGE_KEY: &str = "tosc-inspector";

/// Recent files kept.
pub const RECENT_LIMIT: usize = 10;

/// The persisted state.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default)]
#[allow(clippy::struct_excessive_bools)] // independent panel and view toggles
pub struct AppState {
    /// Recently opened files, most recent first.
    pub recent: Vec<PathBuf>,
    /// Whether the layer panel is shown.
    pub show_layers: bool,
    /// Whether the log panel is shown.
    pub show_log: bool,
    /// The active viewport tool.
    pub tool: Tool,
    /// Brush radius, screen points.
    pub brush_radius: f32,
    /// What lasso and box selections do.
    pub region_op: Op,
    /// Which points selections reach.
    pub reach: Reach,
    /// Point size of newly loaded clouds, screen points.
    pub point_size: f32,
    /// Eye-dome lighting in the viewport.
    pub edl: bool,
    /// Points sampled when a mesh is turned into a cloud.
    pub sample_points: usize,
    /// The Rerun viewer address "Stream to Rerun" connects to.
    pub rerun_url: String,
    /// Whether the Pipeline panel is shown (hidden until opened).
    pub show_pipeline: bool,
    /// Show the Grasp panel.
    pub show_grasps: bool,
    /// Show the Cases panel.
    pub show_cases: bool,
    /// The Grasp panel's parameters.
    pub grasp: super::grasp::GraspSettings,
    /// The Pipeline panel's parameters.
    pub pipeline: super::pipeline::PipelineSettings,
}

impl Default for AppState {
    fn default() -> Self {
        Self {
            recent: Vec::new(),
            show_layers: true,
            show_log: true,
            tool: Tool::Navigate,
            brush_radius: 12.0,
            region_op: Op::Add,
            reach: Reach::FrontDepth,
            point_size: 3.0,
            edl: true,
            sample_points: 20_000,
            rerun_url: crate::record::DEFAULT_URL.to_owned(),
            show_pipeline: false,
            show_grasps: false,
            show_cases: false,
            grasp: super::grasp::GraspSettings::default(),
            pipeline: super::pipeline::PipelineSettings::default(),
        }
    }
}

impl AppState {
    /// Puts `path` first among the recent files (once), dropping the oldest beyond
    /// [`RECENT_LIMIT`].
    pub fn remember(&mut self, path: &Path) {
        self.recent.retain(|p| p != path);
        self.recent.insert(0, path.to_path_buf());
        self.recent.truncate(RECENT_LIMIT);
    }
}

/// What a left drag in the viewport does.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Tool {
    /// Orbit the camera.
    Navigate,
    /// Click a point to see its index and attributes.
    Pick,
    /// Paint points into the selection.
    Brush,
    /// Erase points from the selection.
    Erase,
    /// Draw a polygon around points.
    Lasso,
    /// Drag a rectangle around points.
    Box,
}

impl Tool {
    /// Every tool, in toolbar order.
    pub const ALL: [Self; 6] = [
        Self::Navigate,
        Self::Pick,
        Self::Brush,
        Self::Erase,
        Self::Lasso,
        Self::Box,
    ];

    /// Toolbar label.
    #[must_use]
    pub fn label(self) -> &'static str {
        match self {
            Self::Navigate => "Navigate",
            Self::Pick => "Pick",
            Self::Brush => "Brush",
            Self::Erase => "Erase",
            Self::Lasso => "Lasso",
            Self::Box => "Box",
        }
    }

    /// What it does, for its tooltip.
    #[must_use]
    pub fn help(self) -> &'static str {
        match self {
            Self::Navigate => "Left drag orbits, right drag pans, the wheel zooms",
            Self::Pick => "Click a point to see its index and attributes",
            Self::Brush => "Drag to paint points into the selection",
            Self::Erase => "Drag to erase points from the selection",
            Self::Lasso => "Drag a closed outline around points",
            Self::Box => "Drag a rectangle around points",
        }
    }

    /// Whether the tool edits the selection.
    #[must_use]
    pub fn selects(self) -> bool {
        matches!(self, Self::Brush | Self::Erase | Self::Lasso | Self::Box)
    }
}

/// Which points a selection reaches (the persisted choice; [`Depth`] adds the numbers).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Reach {
    /// Front points as drawn (the rendered depth).
    FrontDepth,
    /// Front points by Hidden Point Removal from the eye.
    FrontHpr,
    /// Every point under the region, hidden ones too.
    Through,
}

impl Reach {
    /// Every choice, in menu order.
    pub const ALL: [Self; 3] = [Self::FrontDepth, Self::FrontHpr, Self::Through];

    /// Menu label.
    #[must_use]
    pub fn label(self) -> &'static str {
        match self {
            Self::FrontDepth => "Front (depth)",
            Self::FrontHpr => "Front (HPR)",
            Self::Through => "Through",
        }
    }

    /// The selection module's test for points drawn `point_px` pixels wide.
    #[must_use]
    pub fn depth(self, point_px: f32) -> Depth {
        match self {
            Self::FrontDepth => Depth::FrontDepth {
                splat_px: 0.5 * point_px,
                tolerance: 0.01,
            },
            Self::FrontHpr => Depth::FrontHpr {
                gamma: crate::geom::hpr::DEFAULT_GAMMA,
            },
            Self::Through => Depth::Through,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn recent_files_are_unique_newest_first_and_bounded() {
        let mut s = AppState::default();
        for i in 0..15 {
            s.remember(Path::new(&format!("f{i}.ply")));
        }
        s.remember(Path::new("f10.ply"));
        assert_eq!(s.recent.len(), RECENT_LIMIT);
        assert_eq!(s.recent[0], Path::new("f10.ply"));
        assert_eq!(s.recent[1], Path::new("f14.ply"));
        assert_eq!(
            s.recent.iter().filter(|p| p.ends_with("f10.ply")).count(),
            1
        );
    }

    #[test]
    fn state_round_trips_and_tolerates_missing_fields() {
        let mut s = AppState {
            tool: Tool::Lasso,
            ..AppState::default()
        };
        s.remember(Path::new("a.ply"));
        let json = serde_json::to_string(&s).unwrap();
        assert_eq!(serde_json::from_str::<AppState>(&json).unwrap(), s);
        let old: AppState = serde_json::from_str(r#"{"tool":"brush"}"#).unwrap();
        assert_eq!(old.tool, Tool::Brush);
        assert_eq!(old.brush_radius, AppState::default().brush_radius);
    }
}
