//! The viewer layout sent with every recording.
//!
//! Rerun 0.36's Rust SDK has a declarative blueprint API (`rerun::blueprint`: containers,
//! views, panels) that serialises the layout into a blueprint store and sends it through the
//! same sink as the data, so a `.rrd` file carries its layout and a live viewer switches to it.
//! No `.rbl` file or Python script is needed.
//!
//! ```text
//! ┌───────────────────────────────┬──────────────────┐
//! │ 3D: world (input, truth,      │ 2D: viewpoint    │
//! │ viewpoint frustum + depth,    │ depth image      │
//! │ restored, grasps)             ├──────────────────┤
//! │                               │ metrics | scores │
//! ├──────────┬──────────┬─────────┴──────────────────┤
//! │ cand. 0  │ cand. 1  │ …   (3D each, side by side) │
//! ├──────────┴──────────┴────────────────────────────┤
//! │ stage lane                    │ text log         │
//! └───────────────────────────────┴──────────────────┘
//! ```

use rerun::blueprint::{
    Blueprint, ContainerLike, Grid, Horizontal, Spatial2DView, Spatial3DView, StateTimelineView,
    TextLogView, TimePanel, TimeSeriesView, Vertical,
};

use super::paths;

/// What the layout has room for.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Layout {
    /// Number of candidates shown side by side (0: no candidate row).
    pub candidates: usize,
    /// Whether each candidate also gets a 2D view of its RGB image.
    pub candidate_images: bool,
}

/// Candidates per row of the grid before it wraps.
const GRID_COLUMNS: usize = 4;

/// The blueprint of `layout`, starting on the `stage` timeline.
pub(super) fn blueprint(layout: &Layout) -> Blueprint {
    let world = Spatial3DView::new("world").with_origin("/").with_contents([
        format!("+ /{}/**", paths::WORLD),
        format!("+ /{}/**", paths::RESTORED),
        format!("+ /{}/**", paths::GRASPS),
    ]);
    let depth = Spatial2DView::new("viewpoint depth").with_origin(format!("/{}", paths::VIEWPOINT));
    let metrics = TimeSeriesView::new("metrics").with_origin(format!("/{}", paths::METRICS));
    let scores = TimeSeriesView::new("ICP residual, plausibility")
        .with_origin(format!("/{}", paths::CANDIDATES));
    let side = Vertical::new([
        depth.into(),
        Horizontal::new([metrics.into(), scores.into()]).into(),
    ]);
    let top = Horizontal::new([world.into(), side.into()]).with_column_shares([2.0, 1.0]);

    let mut rows: Vec<ContainerLike> = vec![top.into()];
    let mut shares = vec![3.0];
    if layout.candidates > 0 {
        let views: Vec<ContainerLike> = (0..layout.candidates)
            .map(|i| candidate_view(i, layout.candidate_images))
            .collect();
        let columns = layout.candidates.min(GRID_COLUMNS) as u32;
        rows.push(
            Grid::new(views)
                .with_name("candidates")
                .with_grid_columns(columns)
                .into(),
        );
        shares.push(2.0);
    }
    let stage = StateTimelineView::new("stage").with_origin(format!("/{}", paths::STAGE));
    let log = TextLogView::new("log").with_origin(format!("/{}", paths::LOG));
    rows.push(Horizontal::new([stage.into(), log.into()]).into());
    shares.push(1.0);

    Blueprint::new(Vertical::new(rows).with_row_shares(shares))
        .with_time_panel(TimePanel::new().with_timeline(paths::Timeline::Stage.name()))
}

/// Candidate `i`: its 3D view (generated, aligned, fused, task), with its image above when
/// the generator makes one.
fn candidate_view(i: usize, with_image: bool) -> ContainerLike {
    let shape = Spatial3DView::new(format!("candidate {i}"))
        .with_origin(format!("/{}", paths::candidate(i)));
    if with_image {
        let image = Spatial2DView::new(format!("candidate {i} image"))
            .with_origin(format!("/{}", paths::candidate_image(i)));
        Vertical::new([image.into(), shape.into()]).into()
    } else {
        shape.into()
    }
}
