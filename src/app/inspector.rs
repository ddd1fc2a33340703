//! The app: persisted state, runtime data beside it, and the command loop.
//!
//! Each frame: finished jobs are drained, the panels and the viewport are drawn (they only
//! push [`Command`]s), the commands are applied, and changed layers are uploaded to the
//! renderer that lives in egui's `callback_resources`.

use std::path::{Path, PathBuf};
use std::sync::Arc;

use super::command::Command;
use super::jobs::{Captured, DialogPurpose, Jobs, Outcome};
use super::layer::{ColorMode, Layer};
use super::selection::{self, Depth, Region};
use super::state::AppState;
use super::stream::Stream;
use super::viewport::{self, Gesture, ViewportResources};
use crate::cloud::io::{Format, Geometry};
use crate::cloud::{Attribute, Bounds};
use crate::geom::camera::Camera;
use crate::render::{CameraSpec, Edl, ItemId, Legend, OrbitCamera, Preset};

/// How bad a log line is.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
pub enum Level {
    /// Something done.
    Info,
    /// Something to check (units, dropped rows).
    Warn,
    /// Something failed.
    Error,
}

/// One line of the log panel.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct LogEntry {
    /// Severity.
    pub level: Level,
    /// The message (names the file it is about).
    pub text: String,
}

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

/// What the GPU copy of a layer needs.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Dirty {
    Clean,
    Colors,
    Upload,
}

/// What the Rerun copy of a layer needs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
enum Streamed {
    Clean,
    Selection,
    All,
}

/// A layer and its GPU and Rerun state.
#[derive(Debug)]
pub(super) struct Slot {
    pub(super) layer: Layer,
    item: Option<ItemId>,
    dirty: Dirty,
    pub(super) legend: Option<Legend>,
    /// Its Rerun entity number ([`crate::record::paths::layer`]), unique in this app.
    id: u64,
    streamed: Streamed,
}

/// Visibility of one layer's points through one camera, kept for the length of a brush
/// stroke so each step only projects.
#[derive(Debug)]
struct VisibleCache {
    layer: usize,
    camera: Camera,
    depth: Depth,
    mask: Vec<bool>,
}

/// The TOSC Inspector app.
pub struct InspectorApp {
    /// What persists between runs.
    pub state: AppState,
    pub(super) slots: Vec<Slot>,
    pub(super) active: Option<usize>,
    pub(super) camera: OrbitCamera,
    pub(super) log: Vec<LogEntry>,
    pub(super) jobs: Jobs,
    pub(super) picked: Option<Picked>,
    pub(super) gesture: Gesture,
    /// Viewport size in pixels at the last frame (screenshots use it).
    pub(super) viewport_px: (u32, u32),
    /// Frame time shown in the status bar (smoothed), ms; `None` hides it.
    pub(super) frame_ms: Option<f32>,
    deterministic: bool,
    commands: Vec<Command>,
    render_state: Option<eframe::egui_wgpu::RenderState>,
    removed: Vec<ItemId>,
    pixels_per_point: f32,
    fit_pending: bool,
    visible_cache: Option<VisibleCache>,
    /// The Rerun viewer and `.rrd` file the scene goes to.
    pub(super) stream: Stream,
    next_id: u64,
    /// Removed layers whose Rerun entities still need a clear.
    unstreamed: Vec<(u64, String)>,
    /// The completion pipeline's runtime state (the Pipeline panel).
    pub(super) pipe: super::pipeline_panel::PipelineRun,
    pub(super) grasps: super::grasp_panel::GraspRun,
}

impl std::fmt::Debug for InspectorApp {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("InspectorApp")
            .field("state", &self.state)
            .field("layers", &self.slots.len())
            .finish_non_exhaustive()
    }
}

impl InspectorApp {
    /// An app with `state`, drawing its 3D view on `render_state` (none: the viewport
    /// says so and stays empty).
    #[must_use]
    pub fn new(state: AppState, render_state: Option<eframe::egui_wgpu::RenderState>) -> Self {
        if let Some(rs) = &render_state {
            let renderer = crate::render::Renderer::new(
                &rs.device,
                crate::render::Target::color(rs.target_format),
            );
            rs.renderer
                .write()
                .callback_resources
                .insert(ViewportResources {
                    renderer,
                    pixels_per_point: 0.0,
                });
        }
        Self {
            state,
            slots: Vec::new(),
            active: None,
            camera: OrbitCamera::default(),
            log: Vec::new(),
            jobs: Jobs::default(),
            picked: None,
            gesture: Gesture::None,
            viewport_px: (1, 1),
            frame_ms: None,
            deterministic: false,
            commands: Vec::new(),
            render_state,
            removed: Vec::new(),
            pixels_per_point: 1.0,
            fit_pending: true,
            visible_cache: None,
            stream: Stream::default(),
            next_id: 0,
            unstreamed: Vec::new(),
            pipe: super::pipeline_panel::PipelineRun::default(),
            grasps: super::grasp_panel::GraspRun::default(),
        }
    }

    /// From eframe's creation context: restores the persisted state and takes the wgpu
    /// render state.
    #[must_use]
    pub fn from_creation(cc: &eframe::CreationContext<'_>) -> Self {
        let state = cc
            .storage
            .and_then(|s| eframe::get_value(s, super::state::STORAGE_KEY))
            .unwrap_or_default();
        let mut app = Self::new(state, cc.wgpu_render_state.clone());
        let ctx = cc.egui_ctx.clone();
        app.jobs.set_waker(move || ctx.request_repaint());
        app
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

    /// Layers, in drawing order.
    pub fn layers(&self) -> impl Iterator<Item = &Layer> {
        self.slots.iter().map(|s| &s.layer)
    }

    /// The layer selection tools act on.
    #[must_use]
    pub fn active_layer(&self) -> Option<&Layer> {
        self.slots.get(self.active?).map(|s| &s.layer)
    }

    /// The log, oldest first.
    #[must_use]
    pub fn log(&self) -> &[LogEntry] {
        &self.log
    }

    /// The camera.
    #[must_use]
    pub fn camera(&self) -> &OrbitCamera {
        &self.camera
    }

    /// The point last picked.
    #[must_use]
    pub fn picked(&self) -> Option<&Picked> {
        self.picked.as_ref()
    }

    /// Jobs or a pipeline run still running.
    #[must_use]
    pub fn busy(&self) -> bool {
        !self.jobs.running().is_empty() || self.pipe.running()
    }

    pub(super) fn note(&mut self, level: Level, text: String) {
        match level {
            Level::Error => tracing::error!("{text}"),
            Level::Warn => tracing::warn!("{text}"),
            Level::Info => tracing::info!("{text}"),
        }
        self.log.push(LogEntry { level, text });
    }

    /// Draws one frame into `ui` and applies what it asked for (what `eframe::App::ui`
    /// calls; a test harness calls it directly).
    pub fn ui(&mut self, ui: &mut egui::Ui) {
        let started = std::time::Instant::now();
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
        if self.state.show_log {
            super::panels::log_panel(self, ui);
        }
        if self.state.show_layers {
            super::panels::layer_panel(self, ui);
        }
        if self.state.show_pipeline {
            super::pipeline_panel::panel(self, ui);
        }
        if self.state.show_grasps {
            super::grasp_panel::panel(self, ui);
        }
        egui::CentralPanel::no_frame().show(ui, |ui| viewport::show(self, ui));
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
    }

    pub(super) fn queue(&mut self, command: Command) {
        self.commands.push(command);
    }

    /// Total points (clouds) and vertices (meshes) of the visible layers.
    #[must_use]
    pub fn visible_points(&self) -> usize {
        self.slots
            .iter()
            .filter(|s| s.layer.visible)
            .map(|s| s.layer.point_count())
            .sum()
    }

    /// Selected points of the active layer.
    #[must_use]
    pub fn selected_count(&self) -> usize {
        self.active_layer()
            .and_then(|l| l.selection.as_ref())
            .map_or(0, selection::Selection::count)
    }

    fn scene_bounds(&self) -> Option<Bounds> {
        self.slots
            .iter()
            .filter(|s| s.layer.visible)
            .fold(None, |acc, s| {
                crate::render::scene::union(acc, s.layer.bounds())
            })
    }

    fn aspect(&self) -> f32 {
        self.viewport_px.0 as f32 / self.viewport_px.1.max(1) as f32
    }

    /// Applies one command now.
    #[allow(clippy::too_many_lines)] // one arm per command, each short
    pub fn apply(&mut self, command: Command) {
        match command {
            Command::Dialog(purpose) => self.dialog(purpose),
            Command::Open(paths) => {
                for path in paths {
                    self.open(path);
                }
            }
            Command::OpenBytes { name, bytes } => {
                let path = PathBuf::from(&name);
                self.jobs.spawn(format!("loading {name}"), move || {
                    let result = Format::of(&path)
                        .and_then(|f| crate::cloud::io::parse_geometry(&path, f, &bytes));
                    Outcome::Loaded {
                        path,
                        from_disk: false,
                        result,
                    }
                });
            }
            Command::SaveScreenshot(path) => self.screenshot(path),
            Command::SaveView(path) => {
                let spec = CameraSpec::Orbit(self.camera);
                let result = serde_json::to_string_pretty(&spec)
                    .map_err(|e| e.to_string())
                    .and_then(|json| {
                        crate::cloud::io::atomic_write(&path, |w| w.write_all(json.as_bytes()))
                            .map_err(|e| e.to_string())
                    });
                self.finish(
                    Outcome::Saved {
                        what: "view",
                        path,
                        result,
                    },
                    Vec::new(),
                );
            }
            Command::LoadView(path) => self.load_view(&path),
            Command::SaveCloud(path) => self.save_cloud(path),
            Command::RemoveLayer(i) => {
                if i < self.slots.len() {
                    let slot = self.slots.remove(i);
                    self.removed.extend(slot.item);
                    self.unstreamed.push((slot.id, slot.layer.name.clone()));
                    self.active = match self.active {
                        Some(a) if a == i => {
                            (!self.slots.is_empty()).then(|| i.min(self.slots.len() - 1))
                        }
                        Some(a) if a > i => Some(a - 1),
                        a => a,
                    };
                    self.visible_cache = None;
                    if self
                        .picked
                        .as_ref()
                        .is_some_and(|p| p.layer == slot.layer.name)
                    {
                        self.picked = None;
                    }
                }
            }
            Command::SetActive(i) => {
                if i < self.slots.len() {
                    self.active = Some(i);
                }
            }
            Command::SetVisible(i, v) => {
                if let Some(s) = self.slots.get_mut(i) {
                    s.layer.visible = v;
                    s.streamed = Streamed::All;
                }
            }
            Command::SetColor(i, mode) => {
                if let Some(s) = self.slots.get_mut(i) {
                    s.layer.color = mode;
                    // Legends and mesh colours come with a rebuild; clouds just recolour.
                    s.dirty = Dirty::Upload;
                    s.streamed = Streamed::All;
                }
            }
            Command::SetPointSize(i, px) => {
                if let Some(s) = self.slots.get_mut(i) {
                    s.layer.point_size = px.clamp(0.5, 64.0);
                    s.dirty = Dirty::Upload;
                    self.visible_cache = None;
                }
            }
            Command::SampleMesh(i) => self.sample(i),
            Command::FitView => {
                if let Some(b) = self.scene_bounds() {
                    self.camera.fit(&b, self.aspect());
                }
            }
            Command::Preset(p) => {
                if let Some(b) = self.scene_bounds() {
                    self.camera = OrbitCamera::preset(p, &b, self.aspect());
                } else {
                    let (yaw, pitch) = p.angles();
                    self.camera.yaw_deg = yaw;
                    self.camera.pitch_deg = pitch;
                }
            }
            Command::SetTool(t) => self.state.tool = t,
            Command::SetReach(r) => {
                self.state.reach = r;
                self.visible_cache = None;
            }
            Command::Select { region, op, camera } => self.select(&region, op, &camera),
            Command::BeginStroke => {
                if let Some(sel) = self.active_selection() {
                    sel.begin_stroke();
                }
            }
            Command::EndStroke => {
                if let Some(sel) = self.active_selection() {
                    sel.end_stroke();
                }
                self.visible_cache = None;
            }
            Command::Pick { at, camera } => self.pick(at, &camera),
            Command::InvertSelection => self.edit_selection(selection::Selection::invert),
            Command::ClearSelection => self.edit_selection(selection::Selection::clear),
            Command::Undo => self.edit_selection(|s| {
                s.undo();
            }),
            Command::Redo => self.edit_selection(|s| {
                s.redo();
            }),
            Command::SetStreaming(on) => {
                let url = on.then(|| self.state.rerun_url.clone());
                match self.stream.set_viewer(url) {
                    Ok(()) if on => {
                        self.restream();
                        self.note(
                            Level::Info,
                            format!("streaming to the Rerun viewer at {}", self.state.rerun_url),
                        );
                    }
                    Ok(()) => self.note(Level::Info, "stopped streaming to Rerun".to_owned()),
                    Err(e) => self.note(Level::Error, format!("cannot stream to Rerun: {e}")),
                }
            }
            Command::RecordTo(path) => match self.stream.set_file(Some(path.clone())) {
                Ok(()) => {
                    self.restream();
                    self.note(Level::Info, format!("recording to {}", path.display()));
                }
                Err(e) => self.note(Level::Error, format!("cannot record: {e}")),
            },
            Command::StopRecording => {
                if let Some(path) = self.stream.recording().map(Path::to_path_buf) {
                    match self.stream.set_file(None) {
                        Ok(()) => self.note(
                            Level::Info,
                            format!("recording written to {}", path.display()),
                        ),
                        Err(e) => self.note(Level::Error, format!("cannot stop recording: {e}")),
                    }
                }
            }
            Command::ClearLog => self.log.clear(),
            Command::ClearRecent => self.state.recent.clear(),
            Command::Pipeline(c) => self.apply_pipeline(c),
            Command::Grasp(c) => self.apply_grasp(c),
        }
    }

    fn dialog(&mut self, purpose: DialogPurpose) {
        // rfd's dialogs block the calling thread, so they run on a worker; the choice
        // comes back as an outcome like any job's.
        let start_dir = self
            .state
            .recent
            .first()
            .and_then(|p| p.parent())
            .map(Path::to_path_buf);
        let stem = self
            .active_layer()
            .map_or_else(|| "view".to_owned(), |l| stem(&l.name));
        self.jobs.spawn("file dialog".to_owned(), move || {
            let mut d = rfd::FileDialog::new();
            if let Some(dir) = start_dir {
                d = d.set_directory(dir);
            }
            let paths = match purpose {
                DialogPurpose::Open => d
                    .add_filter(
                        "clouds and meshes",
                        &[
                            "ply", "pcd", "xyz", "txt", "pts", "npy", "npz", "obj", "stl", "gltf",
                            "glb",
                        ],
                    )
                    .pick_files()
                    .unwrap_or_default(),
                DialogPurpose::Screenshot => d
                    .add_filter("PNG", &["png"])
                    .set_file_name(format!("{stem}.png"))
                    .save_file()
                    .into_iter()
                    .collect(),
                DialogPurpose::SaveView => d
                    .add_filter("camera JSON", &["json"])
                    .set_file_name(format!("{stem}.view.json"))
                    .save_file()
                    .into_iter()
                    .collect(),
                DialogPurpose::LoadView => d
                    .add_filter("camera JSON", &["json"])
                    .pick_file()
                    .into_iter()
                    .collect(),
                DialogPurpose::SaveCloud => d
                    .add_filter("clouds", &["ply", "pcd", "npz"])
                    .set_file_name(format!("{stem}.selection.ply"))
                    .save_file()
                    .into_iter()
                    .collect(),
                DialogPurpose::Record => d
                    .add_filter("Rerun recording", &["rrd"])
                    .set_file_name(format!("{stem}.rrd"))
                    .save_file()
                    .into_iter()
                    .collect(),
                DialogPurpose::SaveSession => d
                    .add_filter("session JSON", &["json"])
                    .set_file_name(format!("{stem}.session.json"))
                    .save_file()
                    .into_iter()
                    .collect(),
                DialogPurpose::GraspModel => d
                    .add_filter("FlowGrasp encoder ONNX", &["onnx"])
                    .pick_file()
                    .into_iter()
                    .collect(),
            };
            Outcome::Picked { purpose, paths }
        });
    }

    fn open(&mut self, path: PathBuf) {
        let name = file_name(&path);
        self.jobs.spawn(format!("loading {name}"), move || {
            let result = crate::cloud::io::read_geometry(&path);
            Outcome::Loaded {
                path,
                from_disk: true,
                result,
            }
        });
    }

    /// Handles a finished job.
    fn finish(&mut self, outcome: Outcome, captured: Vec<Captured>) {
        let about = match &outcome {
            Outcome::Loaded { path, .. } | Outcome::Saved { path, .. } => file_name(path),
            Outcome::Sampled { name, .. } => name.clone(),
            Outcome::Picked { .. } => "file dialog".to_owned(),
            Outcome::Model(_) => "the DAE".to_owned(),
            Outcome::Grasps(_) => "grasps".to_owned(),
            Outcome::GraspTools(_) => "loading FlowGrasp".to_owned(),
            Outcome::Thumbnails { .. } => "thumbnails".to_owned(),
        };
        for c in captured {
            let level = if c.level == tracing::Level::ERROR {
                Level::Error
            } else {
                Level::Warn
            };
            self.log.push(LogEntry {
                level,
                text: format!("{about}: {}", c.message),
            });
        }
        match outcome {
            Outcome::Loaded {
                path,
                from_disk,
                result,
            } => match result {
                Ok(geometry) => {
                    if from_disk {
                        self.state.remember(&path);
                    }
                    let mut layer = Layer::new(
                        file_name(&path),
                        geometry,
                        self.slots.len(),
                        self.state.point_size,
                    );
                    layer.path = from_disk.then_some(path);
                    self.add_layer(layer);
                }
                Err(e) => self.note(Level::Error, format!("cannot open {about}: {e}")),
            },
            Outcome::Sampled { name, result } => match result {
                Ok(cloud) => {
                    let layer = Layer::new(
                        name,
                        Geometry::Cloud(cloud),
                        self.slots.len(),
                        self.state.point_size,
                    );
                    self.add_layer(layer);
                }
                Err(e) => self.note(Level::Error, format!("cannot sample {about}: {e}")),
            },
            Outcome::Saved { what, path, result } => match result {
                Ok(()) => self.note(
                    Level::Info,
                    format!("saved the {what} to {}", path.display()),
                ),
                Err(e) => self.note(Level::Error, format!("cannot save the {what}: {e}")),
            },
            Outcome::Picked { purpose, paths } => {
                let Some(first) = paths.first().cloned() else {
                    return;
                };
                self.queue(match purpose {
                    DialogPurpose::Open => Command::Open(paths),
                    DialogPurpose::Screenshot => Command::SaveScreenshot(first),
                    DialogPurpose::SaveView => Command::SaveView(first),
                    DialogPurpose::LoadView => Command::LoadView(first),
                    DialogPurpose::SaveCloud => Command::SaveCloud(first),
                    DialogPurpose::Record => Command::RecordTo(first),
                    DialogPurpose::SaveSession => Command::Pipeline(
                        super::pipeline_panel::PipelineCommand::SaveSession(first),
                    ),
                    DialogPurpose::GraspModel => {
                        Command::Grasp(super::grasp_panel::GraspCommand::SetModel(Some(first)))
                    }
                });
            }
            Outcome::Model(result) => self.model_loaded(result),
            Outcome::Grasps(out) => self.grasps_done(out),
            Outcome::GraspTools(t) => self.grasp_tools_ready(t),
            Outcome::Thumbnails { of, result } => self.thumbnails_done(&of, result),
        }
    }

    /// The Rerun/slot id of layer `i`.
    pub(super) fn slot_id(&self, i: usize) -> u64 {
        self.slots[i].id
    }

    /// Multiplies the point size of the layer with slot id `id` by `factor`.
    pub(super) fn scale_point_size(&mut self, id: u64, factor: f32) {
        if let Some(s) = self.slots.iter_mut().find(|s| s.id == id) {
            s.layer.point_size = (s.layer.point_size * factor).clamp(0.5, 64.0);
            s.dirty = Dirty::Upload;
        }
    }

    /// Shows or hides the layer with slot id `id`.
    pub(super) fn set_slot_visible(&mut self, id: u64, visible: bool) {
        if let Some(s) = self.slots.iter_mut().find(|s| s.id == id)
            && s.layer.visible != visible
        {
            s.layer.visible = visible;
            s.streamed = Streamed::All;
        }
    }

    /// Adds a layer as a new slot (active when none is); returns its slot id.
    fn push_slot(&mut self, layer: Layer) -> u64 {
        let id = self.next_id;
        self.next_id += 1;
        self.slots.push(Slot {
            layer,
            item: None,
            dirty: Dirty::Upload,
            legend: None,
            id,
            streamed: Streamed::All,
        });
        if self.active.is_none() {
            self.active = Some(self.slots.len() - 1);
        }
        id
    }

    /// Replaces the mesh of the layer with slot id `id`, or adds a mesh layer named `name`;
    /// the active layer stays. Returns the layer's slot id. (The grasp panel's hand.)
    pub(super) fn put_mesh_layer(
        &mut self,
        id: Option<u64>,
        name: &str,
        mesh: crate::cloud::TriMesh,
        color: ColorMode,
    ) -> u64 {
        if let Some(k) = id.and_then(|id| self.slots.iter().position(|s| s.id == id)) {
            let s = &mut self.slots[k];
            s.layer.geometry = Geometry::Mesh(mesh);
            s.layer.visible = true;
            s.dirty = Dirty::Upload;
            s.streamed = Streamed::All;
            return s.id;
        }
        let mut layer = Layer::new(
            name.to_owned(),
            Geometry::Mesh(mesh),
            self.slots.len(),
            self.state.point_size,
        );
        layer.color = color;
        self.push_slot(layer)
    }

    /// Replaces the cloud of the layer with slot id `id` (keeping its colouring when the
    /// new cloud has the attribute it reads), or adds a layer named `name`; the active
    /// layer stays. Returns the layer's slot id. (The pipeline panel's result layers.)
    pub(super) fn put_layer(
        &mut self,
        id: Option<u64>,
        name: &str,
        cloud: crate::cloud::PointCloud,
        color: ColorMode,
        visible: bool,
    ) -> u64 {
        if let Some(k) = id.and_then(|id| self.slots.iter().position(|s| s.id == id)) {
            if self.visible_cache.as_ref().is_some_and(|c| c.layer == k) {
                self.visible_cache = None;
            }
            let s = &mut self.slots[k];
            let keep = match &s.layer.color {
                ColorMode::Attribute(a) => cloud.attributes.contains_key(a),
                _ => false,
            };
            if !keep {
                s.layer.color = color;
            }
            s.layer.selection = Some(selection::Selection::new(cloud.len()));
            s.layer.geometry = Geometry::Cloud(cloud);
            s.layer.visible = visible;
            s.dirty = Dirty::Upload;
            s.streamed = Streamed::All;
            return s.id;
        }
        let mut layer = Layer::new(
            name.to_owned(),
            Geometry::Cloud(cloud),
            self.slots.len(),
            self.state.point_size,
        );
        layer.color = color;
        layer.visible = visible;
        self.push_slot(layer)
    }

    /// Adds a layer for `geometry` made in code rather than read from a file.
    pub fn add_geometry(&mut self, name: String, geometry: Geometry) {
        let layer = Layer::new(name, geometry, self.slots.len(), self.state.point_size);
        self.add_layer(layer);
    }

    fn add_layer(&mut self, layer: Layer) {
        let what = match &layer.geometry {
            Geometry::Cloud(c) => format!("{} points", c.len()),
            Geometry::Mesh(m) => format!("{} vertices, {} faces", m.vertices.len(), m.faces.len()),
        };
        let is_cloud = layer.selection.is_some();
        self.note(Level::Info, format!("loaded {}: {what}", layer.name));
        self.slots.push(Slot {
            layer,
            item: None,
            dirty: Dirty::Upload,
            legend: None,
            id: self.next_id,
            streamed: Streamed::All,
        });
        self.next_id += 1;
        // Selection tools act on the newest cloud.
        if is_cloud || self.active.is_none() {
            self.active = Some(self.slots.len() - 1);
        }
        if self.fit_pending
            && let Some(b) = self.scene_bounds()
        {
            self.camera = OrbitCamera::preset(Preset::Iso, &b, self.aspect());
            self.fit_pending = false;
        }
    }

    fn sample(&mut self, i: usize) {
        let Some(slot) = self.slots.get(i) else {
            return;
        };
        let Geometry::Mesh(mesh) = &slot.layer.geometry else {
            self.note(
                Level::Warn,
                format!("{} is already a cloud", slot.layer.name),
            );
            return;
        };
        let mesh = mesh.clone();
        let n = self.state.sample_points.max(1);
        let name = format!("{} ({n} pts)", stem(&slot.layer.name));
        self.jobs
            .spawn(format!("sampling {name}"), move || Outcome::Sampled {
                name,
                result: crate::geom::sampling::sample_mesh(&mesh, n, 0).map_err(|e| e.to_string()),
            });
    }

    fn load_view(&mut self, path: &Path) {
        let about = file_name(path);
        let text = match std::fs::read_to_string(path) {
            Ok(t) => t,
            Err(e) => {
                self.note(
                    Level::Error,
                    format!("cannot read the view {}: {e}", path.display()),
                );
                return;
            }
        };
        match CameraSpec::from_json(&text) {
            Ok(CameraSpec::Orbit(o)) => self.camera = o,
            Ok(CameraSpec::Preset(p)) => self.apply(Command::Preset(p)),
            Ok(CameraSpec::Pinhole(cam)) => {
                let eye = glam::Vec3::from(cam.pose.position);
                let d = self.scene_bounds().map_or(1.0, |b| {
                    (glam::Vec3::from(b.center()) - eye).length().max(1e-3)
                });
                self.camera = OrbitCamera::from_camera(&cam, d);
            }
            Err(e) => {
                self.note(Level::Error, format!("cannot use the view {about}: {e}"));
                return;
            }
        }
        self.note(Level::Info, format!("loaded the view {about}"));
    }

    fn save_cloud(&mut self, path: PathBuf) {
        let Some(i) = self.active else {
            self.note(Level::Warn, "no cloud to save".to_owned());
            return;
        };
        let slot = &mut self.slots[i];
        slot.layer.store_selection();
        let Geometry::Cloud(cloud) = &slot.layer.geometry else {
            let name = slot.layer.name.clone();
            self.note(
                Level::Warn,
                format!("{name} is a mesh; sample it into a cloud to save a selection"),
            );
            return;
        };
        let cloud = cloud.clone();
        self.jobs
            .spawn(format!("saving {}", file_name(&path)), move || {
                let result =
                    crate::cloud::io::write_cloud(&path, &cloud).map_err(|e| e.to_string());
                Outcome::Saved {
                    what: "cloud",
                    path,
                    result,
                }
            });
    }

    fn screenshot(&mut self, path: PathBuf) {
        let mut items = Vec::new();
        for s in self.slots.iter().filter(|s| s.layer.visible) {
            match s.layer.item(self.pixels_per_point) {
                Ok((item, _)) => items.push(item),
                Err(e) => self.log.push(LogEntry {
                    level: Level::Warn,
                    text: format!("screenshot without {}: {e}", s.layer.name),
                }),
            }
        }
        let (w, h) = self.viewport_px;
        let camera = self.camera.to_camera(w.max(1), h.max(1));
        let edl = self.state.edl.then(Edl::default);
        self.jobs
            .spawn(format!("screenshot {}", file_name(&path)), move || {
                let result = (|| -> Result<(), String> {
                    let mut off = crate::render::Offscreen::new().map_err(|e| e.to_string())?;
                    for item in &items {
                        off.add(item);
                    }
                    let mut view = crate::render::View::new(camera);
                    view.edl = edl;
                    let image = off.render(&view).map_err(|e| e.to_string())?;
                    image.write_png(&path).map_err(|e| e.to_string())
                })();
                Outcome::Saved {
                    what: "screenshot",
                    path,
                    result,
                }
            });
    }

    fn active_selection(&mut self) -> Option<&mut selection::Selection> {
        let i = self.active?;
        self.slots.get_mut(i)?.layer.selection.as_mut()
    }

    fn edit_selection(&mut self, edit: impl FnOnce(&mut selection::Selection)) {
        let Some(i) = self.active else { return };
        let Some(slot) = self.slots.get_mut(i) else {
            return;
        };
        let Some(sel) = slot.layer.selection.as_mut() else {
            return;
        };
        edit(sel);
        slot.layer.store_selection();
        if slot.dirty == Dirty::Clean {
            slot.dirty = Dirty::Colors;
        }
        slot.streamed = slot.streamed.max(Streamed::Selection);
        let id = slot.id;
        self.pipeline_selection_edited(id);
    }

    fn depth_for(&self, i: usize) -> Depth {
        let px = self.slots[i].layer.point_size * self.pixels_per_point;
        self.state.reach.depth(px)
    }

    /// Visibility of the active layer's points through `camera`, cached per stroke.
    fn visible_mask(&mut self, i: usize, camera: &Camera) -> Result<Vec<bool>, String> {
        let depth = self.depth_for(i);
        if let Some(c) = &self.visible_cache
            && c.layer == i
            && c.camera == *camera
            && c.depth == depth
        {
            return Ok(c.mask.clone());
        }
        let Some(points) = self.slots[i].layer.points() else {
            return Err("not a cloud".to_owned());
        };
        let mask = selection::visible(points, camera, depth).map_err(|e| e.to_string())?;
        self.visible_cache = Some(VisibleCache {
            layer: i,
            camera: *camera,
            depth,
            mask: mask.clone(),
        });
        Ok(mask)
    }

    fn select(&mut self, region: &Region, op: selection::Op, camera: &Camera) {
        let Some(i) = self.active else { return };
        let Some(points) = self.slots[i].layer.points() else {
            let name = self.slots[i].layer.name.clone();
            self.note(
                Level::Warn,
                format!("{name} is a mesh: sample it into a cloud (layer panel) to select points"),
            );
            return;
        };
        let inside = match selection::select(points, camera, region, Depth::Through) {
            Ok(v) => v,
            Err(e) => {
                self.note(Level::Error, e.to_string());
                return;
            }
        };
        let chosen = if self.state.reach == super::state::Reach::Through || inside.is_empty() {
            inside
        } else {
            match self.visible_mask(i, camera) {
                Ok(vis) => inside.into_iter().filter(|&k| vis[k]).collect(),
                Err(e) => {
                    self.note(Level::Error, format!("front-only selection failed: {e}"));
                    return;
                }
            }
        };
        self.edit_selection(|s| {
            s.apply(op, &chosen);
        });
    }

    fn pick(&mut self, at: [f32; 2], camera: &Camera) {
        let Some(i) = self.active else { return };
        let depth = self.depth_for(i);
        let layer = &self.slots[i].layer;
        let Geometry::Cloud(cloud) = &layer.geometry else {
            self.picked = None;
            return;
        };
        let max_px =
            (6.0 * self.pixels_per_point).max(0.5 * layer.point_size * self.pixels_per_point);
        match selection::pick(&cloud.positions, camera, at, max_px, depth) {
            Ok(Some(index)) => {
                let attributes = cloud
                    .attributes
                    .iter()
                    .filter_map(|(name, a)| Some((name.clone(), attribute_value(a, index)?)))
                    .collect();
                self.picked = Some(Picked {
                    layer: layer.name.clone(),
                    index,
                    position: cloud.positions[index],
                    attributes,
                });
            }
            Ok(None) => self.picked = None,
            Err(e) => self.note(Level::Error, e.to_string()),
        }
    }

    /// Uploads new and changed layers, removes dropped ones, applies visibility.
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
        for s in &mut self.slots {
            s.streamed = Streamed::All;
        }
        self.restream_stages();
    }

    /// Logs changed layers to Rerun (when streaming or recording) and reports a viewer
    /// that is missing or went away, once.
    fn sync_stream(&mut self) {
        if !self.stream.enabled() {
            return;
        }
        let mut logged = false;
        let mut errors = Vec::new();
        for (id, name) in self.unstreamed.drain(..) {
            if let Err(e) = self.stream.clear_layer(id, &name) {
                errors.push(format!("Rerun: {name}: {e}"));
            }
            logged = true;
        }
        for s in &mut self.slots {
            let result = match s.streamed {
                Streamed::Clean => continue,
                Streamed::Selection => self.stream.log_selection(s.id, &s.layer),
                Streamed::All => self.stream.log_layer(s.id, &s.layer),
            };
            if let Err(e) = result {
                errors.push(format!("Rerun: {}: {e}", s.layer.name));
            }
            s.streamed = Streamed::Clean;
            logged = true;
        }
        if logged {
            self.stream.flush_soon();
        }
        for e in errors {
            self.note(Level::Error, e);
        }
        if let Some(problem) = self.stream.new_problem() {
            self.note(Level::Warn, problem);
        }
    }

    fn sync_gpu(&mut self) {
        let ppp = self.pixels_per_point;
        let Some(rs) = &self.render_state else {
            // No GPU: keep legends current all the same.
            for s in &mut self.slots {
                if s.dirty == Dirty::Upload {
                    s.legend = s.layer.item(ppp).ok().and_then(|(_, l)| l);
                }
                s.dirty = Dirty::Clean;
            }
            return;
        };
        let mut guard = rs.renderer.write();
        let Some(res) = guard.callback_resources.get_mut::<ViewportResources>() else {
            return;
        };
        let renderer = &mut res.renderer;
        for id in self.removed.drain(..) {
            renderer.remove(id);
        }
        let mut errors = Vec::new();
        for s in &mut self.slots {
            let ppp_changed = (res.pixels_per_point - ppp).abs() > f32::EPSILON;
            if ppp_changed && s.layer.selection.is_some() {
                s.dirty = Dirty::Upload;
            }
            if s.dirty == Dirty::Colors {
                let ok = match (s.item, s.layer.point_colors()) {
                    (Some(id), Ok(Some(colors))) => {
                        renderer.set_point_colors(&rs.queue, id, &colors)
                    }
                    _ => false,
                };
                if !ok {
                    s.dirty = Dirty::Upload;
                }
            }
            if s.dirty == Dirty::Upload {
                if let Some(id) = s.item.take() {
                    renderer.remove(id);
                }
                match s.layer.item(ppp) {
                    Ok((item, legend)) => {
                        s.item = Some(renderer.add(&rs.device, &item));
                        s.legend = legend;
                    }
                    Err(e) => {
                        errors.push(format!("cannot draw {}: {e}", s.layer.name));
                        s.layer.color = ColorMode::Solid(crate::render::color::POINTS_DEFAULT);
                        s.legend = None;
                        if let Ok((item, _)) = s.layer.item(ppp) {
                            s.item = Some(renderer.add(&rs.device, &item));
                        }
                    }
                }
            }
            s.dirty = Dirty::Clean;
            if let Some(id) = s.item {
                renderer.set_visible(id, s.layer.visible);
            }
        }
        super::pipeline_panel::sync_camera(&mut self.pipe.camera, renderer, &rs.device);
        res.pixels_per_point = ppp;
        // Keep draw order = layer order: items are drawn in insertion order, and a
        // re-upload appends, so order follows the last upload (good enough for opaque
        // items; translucent meshes are not made by the app).
        drop(guard);
        for e in errors {
            self.note(Level::Error, e);
        }
    }

    pub(super) fn has_gpu(&self) -> bool {
        self.render_state.is_some()
    }

    pub(super) fn active_legend(&self) -> Option<&Legend> {
        self.slots.get(self.active?)?.legend.as_ref()
    }

    /// The edl setting as the renderer wants it.
    pub(super) fn edl(&self) -> Option<Edl> {
        self.state.edl.then(Edl::default)
    }
}

impl eframe::App for InspectorApp {
    fn ui(&mut self, ui: &mut egui::Ui, _frame: &mut eframe::Frame) {
        InspectorApp::ui(self, ui);
    }

    fn save(&mut self, storage: &mut dyn eframe::Storage) {
        eframe::set_value(storage, super::state::STORAGE_KEY, &self.state);
    }

    fn on_exit(&mut self) {
        self.close_recordings();
    }
}

/// The file name of `path` (the whole path when it has none).
fn file_name(path: &Path) -> String {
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

fn attribute_value(a: &Attribute, i: usize) -> Option<String> {
    Some(match a {
        Attribute::Scalar(v) => format!("{:.4}", v.get(i)?),
        Attribute::Label { values, names } => {
            let v = *values.get(i)?;
            match names.get(v as usize).filter(|n| !n.is_empty()) {
                Some(n) => format!("{v} ({n})"),
                None => v.to_string(),
            }
        }
        Attribute::Mask(m) => m.get(i)?.to_string(),
    })
}

/// A shared byte buffer for [`Command::OpenBytes`].
#[must_use]
pub fn bytes(data: &[u8]) -> Arc<[u8]> {
    Arc::from(data)
}
