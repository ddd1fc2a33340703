//! The window's tiles (`egui_tiles`, as Rerun's viewer lays out its views): the 3D view,
//! the second 3D view, the layers, the log and the Pipeline, Grasp and Cases tabs, which a user
//! can split, stack and resize by dragging their tabs. The layout persists (eframe
//! storage, [`STORAGE_KEY`]); the View menu shows and hides the tabs and resets the
//! layout.

use egui_tiles::{Behavior, SimplificationOptions, TileId, Tiles, Tree, UiResponse};
use serde::{Deserialize, Serialize};

use super::cases::CasesCommand;
use super::command::Command;
use super::grasp::GraspCommand;
use super::inspector::InspectorApp;
use super::pipeline::PipelineCommand;

/// eframe storage key of the layout.
pub const STORAGE_KEY: &str = "tosc-inspector-layout";

/// What a tile shows.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum Pane {
    /// The 3D view the selection tools act in.
    View,
    /// A second 3D view with the same camera: the side-by-side candidate.
    SecondView,
    /// Layers, selection tools, the picked point.
    Layers,
    /// The log.
    Log,
    /// The Pipeline panel.
    Pipeline,
    /// The Grasp panel.
    Grasps,
    /// The Cases panel (a batch's cases).
    Cases,
}

impl Pane {
    /// Every pane.
    pub const ALL: [Self; 7] = [
        Self::View,
        Self::SecondView,
        Self::Layers,
        Self::Log,
        Self::Pipeline,
        Self::Grasps,
        Self::Cases,
    ];

    /// The command that hides it (the main view stays).
    fn hide(self) -> Option<Command> {
        Some(match self {
            Self::View => return None,
            Self::SecondView => Command::Pipeline(PipelineCommand::SideBySide(None)),
            Self::Layers => Command::ShowLayers(false),
            Self::Log => Command::ShowLog(false),
            Self::Pipeline => Command::Pipeline(PipelineCommand::Show(false)),
            Self::Grasps => Command::Grasp(GraspCommand::Show(false)),
            Self::Cases => Command::Cases(CasesCommand::Show(false)),
        })
    }
}

/// The tiles.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Layout {
    tree: Tree<Pane>,
}

impl Default for Layout {
    /// Layers over the Cases panel on the left; the two 3D views side by side over the log
    /// in the middle; the Pipeline and Grasp panels stacked as tabs on the right, so opening
    /// both leaves the views their width (and a case's list stays beside its stages).
    fn default() -> Self {
        let mut tiles = Tiles::default();
        let view = tiles.insert_pane(Pane::View);
        let second = tiles.insert_pane(Pane::SecondView);
        let views = tiles.insert_horizontal_tile(vec![view, second]);
        let log = tiles.insert_pane(Pane::Log);
        let centre = tiles.insert_vertical_tile(vec![views, log]);
        let layer_pane = tiles.insert_pane(Pane::Layers);
        let cases = tiles.insert_pane(Pane::Cases);
        let layers = tiles.insert_vertical_tile(vec![layer_pane, cases]);
        let pipeline = tiles.insert_pane(Pane::Pipeline);
        let grasps = tiles.insert_pane(Pane::Grasps);
        let side = tiles.insert_tab_tile(vec![pipeline, grasps]);
        let root = tiles.insert_horizontal_tile(vec![layers, centre, side]);
        share(&mut tiles, centre, &[(views, 5.0), (log, 1.0)]);
        share(&mut tiles, layers, &[(layer_pane, 1.0), (cases, 1.6)]);
        share(
            &mut tiles,
            root,
            &[(layers, 1.2), (centre, 3.0), (side, 1.8)],
        );
        Self {
            tree: Tree::new(egui::Id::unique("tosc-tiles"), root, tiles),
        }
    }
}

/// Sets the shares of a linear container's children.
fn share(tiles: &mut Tiles<Pane>, container: TileId, shares: &[(TileId, f32)]) {
    if let Some(egui_tiles::Tile::Container(egui_tiles::Container::Linear(l))) =
        tiles.get_mut(container)
    {
        for &(child, s) in shares {
            l.shares.set_share(child, s);
        }
    }
}

impl Layout {
    /// Whether every pane has a tile (a layout saved by another version may lack one).
    #[must_use]
    pub fn is_complete(&self) -> bool {
        Pane::ALL
            .iter()
            .all(|p| self.tree.tiles.find_pane(p).is_some())
    }

    /// Whether `pane` gets space in the window now (a tab behind another counts).
    #[must_use]
    pub fn is_shown(&self, pane: Pane) -> bool {
        self.tree
            .tiles
            .find_pane(&pane)
            .is_some_and(|id| self.tree.is_visible_in_layout(id))
    }
}

/// Whether the app wants `pane` shown (the View menu's toggles; the second view while
/// side by side is on).
pub(super) fn wanted(app: &InspectorApp, pane: Pane) -> bool {
    match pane {
        Pane::View => true,
        Pane::SecondView => app.pipeline_run().second().is_some(),
        Pane::Layers => app.state.show_layers,
        Pane::Log => app.state.show_log,
        Pane::Pipeline => app.state.show_pipeline,
        Pane::Grasps => app.state.show_grasps,
        Pane::Cases => app.state.show_cases,
    }
}

/// Draws the tiles into `ui` (the central panel).
pub(super) fn show(app: &mut InspectorApp, ui: &mut egui::Ui) {
    let mut tree = std::mem::replace(
        &mut app.layout.tree,
        Tree::empty(egui::Id::unique("tosc-tiles")),
    );
    for pane in Pane::ALL {
        if let Some(id) = tree.tiles.find_pane(&pane) {
            tree.tiles.set_visible(id, wanted(app, pane));
        }
    }
    tree.ui(&mut Tabs { app }, ui);
    app.layout.tree = tree;
}

/// The tiles' behaviour: what each pane draws and which tabs close.
struct Tabs<'a> {
    app: &'a mut InspectorApp,
}

impl Behavior<Pane> for Tabs<'_> {
    fn pane_ui(&mut self, ui: &mut egui::Ui, _tile: TileId, pane: &mut Pane) -> UiResponse {
        let app = &mut *self.app;
        match pane {
            Pane::View => super::viewport::show(app, ui),
            Pane::SecondView => super::viewport::show_second(app, ui),
            Pane::Layers => super::panels::layer_panel(app, ui),
            Pane::Log => super::panels::log_panel(app, ui),
            Pane::Pipeline => {
                for c in super::panels::pipeline_tab(app, ui) {
                    app.queue(c);
                }
            }
            Pane::Grasps => {
                for c in super::panels::grasp_tab(app, ui) {
                    app.queue(c);
                }
            }
            Pane::Cases => {
                for c in super::panels::cases_tab(app, ui) {
                    app.queue(c);
                }
            }
        }
        UiResponse::None
    }

    fn tab_title_for_pane(&mut self, pane: &Pane) -> egui::WidgetText {
        match pane {
            Pane::View => "3D view".into(),
            Pane::SecondView => match self.app.pipeline_run().second() {
                Some(j) => format!("candidate #{j}").into(),
                None => "second view".into(),
            },
            Pane::Layers => "Layers".into(),
            Pane::Log => "Log".into(),
            Pane::Pipeline => "Pipeline".into(),
            Pane::Grasps => "Grasps".into(),
            Pane::Cases => "Cases".into(),
        }
    }

    fn is_tab_closable(&self, tiles: &Tiles<Pane>, tile: TileId) -> bool {
        matches!(tiles.get_pane(&tile), Some(p) if p.hide().is_some())
    }

    fn on_tab_close(&mut self, tiles: &mut Tiles<Pane>, tile: TileId) -> bool {
        // The tile stays in the layout, hidden, so it comes back where it was.
        if let Some(c) = tiles.get_pane(&tile).and_then(|p| p.hide()) {
            self.app.queue(c);
        }
        false
    }

    fn simplification_options(&self) -> SimplificationOptions {
        SimplificationOptions {
            // Every pane has a tab to drag it by.
            all_panes_must_have_tabs: true,
            ..SimplificationOptions::default()
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::app::AppState;

    #[test]
    fn the_default_layout_has_every_pane_and_survives_a_round_trip() {
        let layout = Layout::default();
        assert!(layout.is_complete());
        let json = serde_json::to_string(&layout).unwrap();
        let back: Layout = serde_json::from_str(&json).unwrap();
        assert!(back.is_complete());
        for pane in Pane::ALL {
            assert_eq!(
                back.tree.tiles.find_pane(&pane),
                layout.tree.tiles.find_pane(&pane),
                "{pane:?}"
            );
        }
        // A layout saved without a pane is not restored (the default is used instead).
        let mut partial = Layout::default();
        let log = partial.tree.tiles.find_pane(&Pane::Log).unwrap();
        partial.tree.remove_recursively(log);
        assert!(!partial.is_complete());
    }

    #[test]
    fn the_tiles_follow_the_view_toggles() {
        let ctx = egui::Context::default();
        let mut app = InspectorApp::new(AppState::default(), None);
        let frame = |app: &mut InspectorApp| {
            let mut out = ctx.run_ui(egui::RawInput::default(), |ui| app.ui(ui));
            // No renderer takes the font atlas here.
            out.textures_delta.clear();
        };
        frame(&mut app);
        let shown = |app: &InspectorApp| {
            Pane::ALL
                .into_iter()
                .filter(|&p| app.layout().is_shown(p))
                .collect::<Vec<_>>()
        };
        assert_eq!(shown(&app), [Pane::View, Pane::Layers, Pane::Log]);
        app.push(Command::ShowLog(false));
        app.push(Command::Pipeline(PipelineCommand::Show(true)));
        app.push(Command::Grasp(GraspCommand::Show(true)));
        app.push(Command::Cases(CasesCommand::Show(true)));
        app.apply_commands(false);
        frame(&mut app);
        // Pipeline and Grasps are stacked as tabs: the 3D view keeps its width.
        assert_eq!(
            shown(&app),
            [
                Pane::View,
                Pane::Layers,
                Pane::Pipeline,
                Pane::Grasps,
                Pane::Cases
            ]
        );
        let tiles = &app.layout().tree.tiles;
        let parent = |p: Pane| tiles.parent_of(tiles.find_pane(&p).unwrap());
        assert_eq!(parent(Pane::Pipeline), parent(Pane::Grasps));
        // The cases stay beside the stages: below the layers (each in its own tab, in one
        // column), not behind the Pipeline tab.
        let column = |p: Pane| parent(p).and_then(|t| tiles.parent_of(t));
        assert_ne!(parent(Pane::Layers), parent(Pane::Cases));
        assert_eq!(column(Pane::Layers), column(Pane::Cases));
        assert_ne!(parent(Pane::Pipeline), parent(Pane::Cases));
        // Closing a tab hides it (the tile stays, to come back where it was).
        let hide = Pane::Pipeline.hide().unwrap();
        app.push(hide);
        app.push(Command::ResetLayout);
        app.apply_commands(false);
        frame(&mut app);
        assert!(!app.state.show_pipeline);
        assert!(app.layout().is_complete());
        assert!(!app.layout().is_shown(Pane::Pipeline));
        assert!(Pane::View.hide().is_none(), "the main view always stays");
    }
}
