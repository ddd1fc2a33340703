//! The app: persisted state, runtime data beside it, and the command loop.
//!
//! Each frame: finished jobs are drained, the menu, the status bar and the tiles (3D
//! views, layers, log, Pipeline and Grasp tabs) are drawn (they only return or push
//! [`Command`]s), the commands are applied, and changed layers are uploaded to the
//! renderers that live in egui's `callback_resources`.
//!
//! - `apply`: one command, one finished job.
//! - `files`: dialogs, loading, saving, screenshots.
//! - `select`: selection and picking through a camera.

mod apply;
mod files;
mod select;

use std::path::Path;
use std::sync::Arc;

use super::cases::CasesPanel;
use super::command::Command;
use super::grasp::GraspPanel;
use super::host::Host;
use super::jobs::Jobs;
use super::layer::Layer;
use super::log::{Level, Log, LogEntry};
use super::pipeline::PipelinePanel;
use super::scene::Scene;
use super::state::AppState;
use super::stream::Stream;
use super::tiles::{Layout, Pane};
use super::viewport::{Gesture, ViewportResources};
use crate::cloud::io::Geometry;
use crate::render::{Edl, Legend, OrbitCamera, Preset};

/// The point a click picked.
#[derive(Debug, Clone, PartialEq)]
pub struct Picked {
    /// Layer name.
    pub layer: String,
    /// Point index in its cloud.
    pub index: usize,
    /// Its position, metres.
    pub position: [f32; 3],
    /// Attribute name and value, sorted by name.
    pub attributes: Vec<(String, String)>,
}

/// Frames closer than this count as drawn back to back (an orbit, a drag).
const BACK_TO_BACK: std::time::Duration = std::time::Duration::from_millis(500);

/// The TOSC Inspector app.
pub struct InspectorApp {
    /// What persists between runs.
    pub state: AppState,
    pub(super) scene: Scene,
    pub(super) camera: OrbitCamera,
    /// When the user last moved the camera (the views draw a subsample shortly after).
    pub(super) camera_moved: Option<std::time::Instant>,
    pub(super) log: Log,
    pub(super) jobs: Jobs,
    pub(super) picked: Option<Picked>,
    pub(super) gesture: Gesture,
    /// Main viewport size in pixels at the last frame (screenshots use it).
    pub(super) viewport_px: (u32, u32),
    /// Frame time shown in the status bar (smoothed), ms; `None` hides it. The time of
    /// this app's own update, not of the GPU's drawing.
    pub(super) frame_ms: Option<f32>,
    /// The period between frames drawn back to back (smoothed), ms: the frame rate while
    /// the view moves, drawing included. `None` until two frames come within
    /// [`BACK_TO_BACK`].
    pub(super) frame_period_ms: Option<f32>,
    last_frame: Option<std::time::Instant>,
    deterministic: bool,
    commands: Vec<Command>,
    render_state: Option<eframe::egui_wgpu::RenderState>,
    pixels_per_point: f32,
    fit_pending: bool,
    /// The Rerun viewer and `.rrd` file the scene goes to.
    pub(super) stream: Stream,
    /// The Pipeline tab.
    pub(super) pipeline: PipelinePanel,
    /// The Grasp tab.
    pub(super) grasp: GraspPanel,
    /// The Cases tab.
    pub(super) cases: CasesPanel,
    /// The tiles (persisted apart from [`AppState`], under [`super::tiles::STORAGE_KEY`]).
    pub(super) layout: Layout,
    /// Close the window after this many frames ([`Self::quit_after_frames`]).
    quit_after: Option<QuitAfter>,
}

/// A window that closes itself after a number of frames (start-up timing, smoke tests).
#[derive(Debug, Clone, Copy)]
struct QuitAfter {
    frames: u32,
    drawn: u32,
    since: std::time::Instant,
}

impl std::fmt::Debug for InspectorApp {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("InspectorApp")
            .field("state", &self.state)
            .field("layers", &self.scene.slots.len())
            .finish_non_exhaustive()
    }
}

/// The app's parts a panel command needs, borrowed apart.
pub(super) struct Parts<'a> {
    pub(super) host: Host<'a>,
    pub(super) state: &'a mut AppState,
    pub(super) pipeline: &'a mut PipelinePanel,
    pub(super) grasp: &'a mut GraspPanel,
    pub(super) cases: &'a mut CasesPanel,
}

impl InspectorApp {
    /// An app with `state`, drawing its 3D views on `render_state` (none: the viewport
    /// says so and stays empty).
    #[must_use]
    pub fn new(state: AppState, render_state: Option<eframe::egui_wgpu::RenderState>) -> Self {
        if let Some(rs) = &render_state {
            let target = crate::render::Target::color(rs.target_format);
            let renderers = [(); 2].map(|()| crate::render::Renderer::new(&rs.device, target));
            rs.renderer
                .write()
                .callback_resources
                .insert(ViewportResources {
                    renderers,
                    pixels_per_point: 0.0,
                });
        }
        Self {
            state,
            scene: Scene::default(),
            camera: OrbitCamera::default(),
            camera_moved: None,
            log: Log::default(),
            jobs: Jobs::default(),
            picked: None,
            gesture: Gesture::None,
            viewport_px: (1, 1),
            frame_ms: None,
            frame_period_ms: None,
            last_frame: None,
            deterministic: false,
            commands: Vec::new(),
            render_state,
            pixels_per_point: 1.0,
            fit_pending: true,
            stream: Stream::default(),
            pipeline: PipelinePanel::default(),
            grasp: GraspPanel::default(),
            cases: CasesPanel::default(),
            layout: Layout::default(),
            quit_after: None,
        }
    }

    /// From eframe's creation context: restores the persisted state and layout and takes
    /// the wgpu render state.
    #[must_use]
    pub fn from_creation(cc: &eframe::CreationContext<'_>) -> Self {
        let state = cc
            .storage
            .and_then(|s| eframe::get_value(s, super::state::STORAGE_KEY))
            .unwrap_or_default();
        if let Some(rs) = &cc.wgpu_render_state {
            let info = rs.adapter.get_info();
            tracing::info!("adapter: {} ({:?})", info.name, info.backend);
        }
        let mut app = Self::new(state, cc.wgpu_render_state.clone());
        if let Some(layout) = cc
            .storage
            .and_then(|s| eframe::get_value::<Layout>(s, super::tiles::STORAGE_KEY))
            .filter(Layout::is_complete)
        {
            app.layout = layout;
        }
        let ctx = cc.egui_ctx.clone();
        app.jobs.set_waker(move || ctx.request_repaint());
        app
    }

    /// Closes the window once `frames` frames are drawn (at least 1), logging how long the
    /// first took from `since` (the start-up time `tosc view --quit-after-frames` reports).
    pub fn quit_after_frames(&mut self, frames: u32, since: std::time::Instant) {
        self.quit_after = Some(QuitAfter {
            frames: frames.max(1),
            drawn: 0,
            since,
        });
    }

    /// Hides everything time-dependent (the frame time) so pictures of the UI repeat
    /// exactly (snapshot tests).
    pub fn set_deterministic(&mut self, on: bool) {
        self.deterministic = on;
    }

    /// Whether time-dependent text is hidden ([`Self::set_deterministic`]).
    pub(super) fn is_deterministic(&self) -> bool {
        self.deterministic
    }

    /// Queues a command, applied after the next frame's drawing (or by
    /// [`Self::apply_commands`]).
    pub fn push(&mut self, command: Command) {
        self.commands.push(command);
    }

    pub(super) fn queue(&mut self, command: Command) {
        self.commands.push(command);
    }

    /// Applies queued commands and finished jobs now; with `wait`, first waits for every
    /// running job and pipeline run (tests and scripts; the UI never waits).
    pub fn apply_commands(&mut self, wait: bool) {
        loop {
            let commands = std::mem::take(&mut self.commands);
            for c in commands {
                self.apply(c);
            }
            self.auto_rerun();
            let done = if wait {
                self.jobs.wait_all()
            } else {
                self.jobs.drain()
            };
            let idle = done.is_empty();
            for (outcome, captured) in done {
                self.finish(outcome, captured);
            }
            let piped = self.poll_pipeline(wait);
            if idle && !piped && self.commands.is_empty() {
                break;
            }
        }
        self.sync_stream();
    }

    /// Lends the parts a panel command needs, borrowed apart, to `f`.
    pub(super) fn lend<R>(&mut self, f: impl FnOnce(&mut Parts<'_>) -> R) -> R {
        f(&mut self.parts())
    }

    /// The parts a panel command needs, borrowed apart.
    fn parts(&mut self) -> Parts<'_> {
        self.scene.point_size = self.state.point_size;
        Parts {
            host: Host {
                scene: &mut self.scene,
                log: &mut self.log,
                jobs: &mut self.jobs,
                stream: &mut self.stream,
                gpu: self.render_state.is_some(),
            },
            state: &mut self.state,
            pipeline: &mut self.pipeline,
            grasp: &mut self.grasp,
            cases: &mut self.cases,
        }
    }

    /// Polls the pipeline's worker and hands stage 9's outcomes to the Grasp panel; once
    /// a case the Cases panel opened at stage 9 is restored, asks for its grasps.
    fn poll_pipeline(&mut self, wait: bool) -> bool {
        let any = self.lend(|p| {
            let any = p.pipeline.poll(wait, &p.state.pipeline, &mut p.host);
            for out in p.pipeline.take_grasp_outcomes() {
                p.grasp.stage_done(out, &mut p.host);
            }
            any
        });
        // Not before the queued run (opening the case queues it) has started.
        if self.cases.grasp_pending() && self.commands.is_empty() && !self.pipeline.running() {
            self.cases.take_grasp_pending();
            let restored = matches!(
                self.pipeline.steps()[crate::pipeline::Stage::Restore.index()],
                super::pipeline::StepStatus::Done { .. }
            );
            if restored {
                self.queue(Command::Grasp(super::grasp::GraspCommand::Run));
            }
        }
        any
    }

    fn auto_rerun(&mut self) {
        self.lend(|p| p.pipeline.auto_rerun(&p.state.pipeline, &mut p.host));
    }

    /// Layers, in drawing order.
    pub fn layers(&self) -> impl Iterator<Item = &Layer> {
        self.scene.layers()
    }

    /// Layers with the 3D view that draws each.
    pub fn layer_views(&self) -> impl Iterator<Item = (&Layer, super::scene::ViewId)> {
        self.scene.slots.iter().map(|s| (&s.layer, s.view))
    }

    /// The layer selection tools act on.
    #[must_use]
    pub fn active_layer(&self) -> Option<&Layer> {
        self.scene.active_layer()
    }

    /// The log, oldest first.
    #[must_use]
    pub fn log(&self) -> &[LogEntry] {
        self.log.entries()
    }

    /// The camera (both 3D views share it).
    #[must_use]
    pub fn camera(&self) -> &OrbitCamera {
        &self.camera
    }

    /// The point last picked.
    #[must_use]
    pub fn picked(&self) -> Option<&Picked> {
        self.picked.as_ref()
    }

    /// The Pipeline panel (steps, results, the pipeline between runs).
    #[must_use]
    pub fn pipeline_run(&self) -> &PipelinePanel {
        &self.pipeline
    }

    /// The Grasp panel's state.
    #[must_use]
    pub fn grasp_run(&self) -> &GraspPanel {
        &self.grasp
    }

    /// The Cases panel's state.
    #[must_use]
    pub fn cases(&self) -> &CasesPanel {
        &self.cases
    }

    /// The tile layout.
    #[must_use]
    pub fn layout(&self) -> &Layout {
        &self.layout
    }

    /// Jobs or a pipeline run still running.
    #[must_use]
    pub fn busy(&self) -> bool {
        !self.jobs.running().is_empty() || self.pipeline.running()
    }

    pub(super) fn note(&mut self, level: Level, text: String) {
        self.log.note(level, text);
    }

    /// Draws one frame into `ui` and applies what it asked for (what `eframe::App::ui`
    /// calls; a test harness calls it directly).
    pub fn ui(&mut self, ui: &mut egui::Ui) {
        let started = std::time::Instant::now();
        if !self.deterministic {
            // Frames further apart waited for input: they say nothing of the frame rate.
            if let Some(dt) = self.last_frame.map(|t| started.duration_since(t))
                && dt < BACK_TO_BACK
            {
                let ms = 1e3 * dt.as_secs_f32();
                self.frame_period_ms =
                    Some(self.frame_period_ms.map_or(ms, |m| 0.9 * m + 0.1 * ms));
            }
            self.last_frame = Some(started);
        }
        self.pixels_per_point = ui.ctx().pixels_per_point();
        for (outcome, captured) in self.jobs.drain() {
            self.finish(outcome, captured);
        }
        self.poll_pipeline(false);
        let pressed = super::panels::shortcuts(ui, self);
        self.commands.extend(pressed);
        super::panels::dropped_files(ui, &mut self.commands);
        super::panels::menu_bar(self, ui);
        super::panels::status_bar(self, ui);
        egui::CentralPanel::no_frame().show(ui, |ui| super::tiles::show(self, ui));
        let commands = std::mem::take(&mut self.commands);
        for c in commands {
            self.apply(c);
        }
        self.auto_rerun();
        self.sync_gpu();
        self.sync_stream();
        if self.busy() {
            // Keep the spinner turning; finished jobs also wake the UI themselves.
            ui.ctx()
                .request_repaint_after(std::time::Duration::from_millis(100));
        }
        if !self.deterministic {
            let ms = 1e3 * started.elapsed().as_secs_f32();
            self.frame_ms = Some(self.frame_ms.map_or(ms, |m| 0.9 * m + 0.1 * ms));
        }
        if let Some(q) = &mut self.quit_after {
            q.drawn += 1;
            let ms = 1e3 * q.since.elapsed().as_secs_f64();
            if q.drawn == 1 {
                tracing::info!(ms = %format!("{ms:.1}"), "first frame drawn");
            }
            if q.drawn >= q.frames {
                tracing::info!(frames = q.drawn, ms = %format!("{ms:.1}"), "closing");
                ui.ctx().send_viewport_cmd(egui::ViewportCommand::Close);
            } else {
                ui.ctx().request_repaint();
            }
        }
    }

    /// Total points (clouds) and vertices (meshes) of the visible layers.
    #[must_use]
    pub fn visible_points(&self) -> usize {
        self.scene.visible_points()
    }

    /// Selected points of the active layer.
    #[must_use]
    pub fn selected_count(&self) -> usize {
        self.active_layer()
            .and_then(|l| l.selection.as_ref())
            .map_or(0, super::selection::Selection::count)
    }

    fn aspect(&self) -> f32 {
        self.viewport_px.0 as f32 / self.viewport_px.1.max(1) as f32
    }

    /// Adds a layer for `geometry` made in code rather than read from a file.
    pub fn add_geometry(&mut self, name: String, geometry: Geometry) {
        let layer = Layer::new(
            name,
            geometry,
            self.scene.slots.len(),
            self.state.point_size,
        );
        self.add_layer(layer);
    }

    /// Adds a loaded layer (the active one when it is a cloud); the first frames the
    /// camera on it.
    fn add_layer(&mut self, layer: Layer) {
        let what = match &layer.geometry {
            Geometry::Cloud(c) => format!("{} points", c.len()),
            Geometry::Mesh(m) => format!("{} vertices, {} faces", m.vertices.len(), m.faces.len()),
        };
        self.note(Level::Info, format!("loaded {}: {what}", layer.name));
        self.scene.push(layer, true);
        if self.fit_pending
            && let Some(b) = self.scene.bounds()
        {
            self.camera = OrbitCamera::preset(Preset::Iso, &b, self.aspect());
            self.fit_pending = false;
        }
    }

    /// Stops streaming and recording, waiting until every `.rrd` file is complete (the
    /// app's exit; tests). Problems with the viewer go to the log.
    pub fn close_recordings(&mut self) {
        for problem in self.stream.close() {
            self.note(Level::Warn, problem);
        }
    }

    /// Where the scene goes: the viewer address and the `.rrd` file, when on.
    #[must_use]
    pub fn recording(&self) -> (Option<&str>, Option<&Path>) {
        (self.stream.streaming(), self.stream.recording())
    }

    /// A new viewer link or file starts empty: every layer and every finished pipeline
    /// stage goes again.
    fn restream(&mut self) {
        self.scene.restream();
        self.lend(|p| p.pipeline.restream(&mut p.host));
    }

    /// Logs changed layers to Rerun and reports a viewer that is missing or went away,
    /// once.
    fn sync_stream(&mut self) {
        for e in self.scene.sync_stream(&self.stream) {
            self.note(Level::Error, e);
        }
        if self.stream.enabled()
            && let Some(problem) = self.stream.new_problem()
        {
            self.note(Level::Warn, problem);
        }
    }

    fn sync_gpu(&mut self) {
        let errors = self.scene.sync_gpu(
            self.render_state.as_ref(),
            self.pixels_per_point,
            &mut self.pipeline.overlay,
        );
        for e in errors {
            self.note(Level::Error, e);
        }
    }

    pub(super) fn has_gpu(&self) -> bool {
        self.render_state.is_some()
    }

    pub(super) fn active_legend(&self) -> Option<&Legend> {
        self.scene.active_legend()
    }

    /// The edl setting as the renderer wants it.
    pub(super) fn edl(&self) -> Option<Edl> {
        self.state.edl.then(Edl::default)
    }

    /// Whether `pane` is shown (its tab may be behind another in a stack).
    #[must_use]
    pub fn shows(&self, pane: Pane) -> bool {
        super::tiles::wanted(self, pane)
    }
}

impl eframe::App for InspectorApp {
    fn ui(&mut self, ui: &mut egui::Ui, _frame: &mut eframe::Frame) {
        InspectorApp::ui(self, ui);
    }

    fn save(&mut self, storage: &mut dyn eframe::Storage) {
        eframe::set_value(storage, super::state::STORAGE_KEY, &self.state);
        eframe::set_value(storage, super::tiles::STORAGE_KEY, &self.layout);
    }

    fn on_exit(&mut self) {
        self.close_recordings();
    }
}

/// The file name of `path` (the whole path when it has none).
pub(in crate::app) fn file_name(path: &Path) -> String {
    path.file_name().map_or_else(
        || path.display().to_string(),
        |n| n.to_string_lossy().into_owned(),
    )
}

/// A file name without its extension.
fn stem(name: &str) -> String {
    Path::new(name)
        .file_stem()
        .map_or_else(|| name.to_owned(), |s| s.to_string_lossy().into_owned())
}

/// A shared byte buffer for [`Command::OpenBytes`].
#[must_use]
pub fn bytes(data: &[u8]) -> Arc<[u8]> {
    Arc::from(data)
}
