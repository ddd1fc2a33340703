//! One command, one finished job.

use std::path::{Path, PathBuf};

use super::{InspectorApp, file_name};
use crate::app::cases::CasesCommand;
use crate::app::command::Command;
use crate::app::grasp::GraspCommand;
use crate::app::jobs::{Captured, DialogPurpose, Outcome};
use crate::app::layer::Layer;
use crate::app::log::{Level, LogEntry};
use crate::app::pipeline::PipelineCommand;
use crate::app::selection;
use crate::cloud::io::{Format, Geometry};
use crate::render::{CameraSpec, OrbitCamera};

impl InspectorApp {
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
            Command::SaveView(path) => self.save_view(path),
            Command::LoadView(path) => self.load_view(&path),
            Command::SaveCloud(path) => self.save_cloud(path),
            Command::RemoveLayer(i) => {
                if let Some(layer) = self.scene.remove(i)
                    && self.picked.as_ref().is_some_and(|p| p.layer == layer.name)
                {
                    self.picked = None;
                }
            }
            Command::SetActive(i) => {
                if i < self.scene.slots.len() {
                    self.scene.active = Some(i);
                }
            }
            Command::SetVisible(i, v) => self.scene.set_visible(i, v),
            Command::SetColor(i, mode) => self.scene.set_color(i, mode),
            Command::SetPointSize(i, px) => self.scene.set_point_size(i, px),
            Command::SampleMesh(i) => self.sample(i),
            Command::FitView => {
                if let Some(b) = self.scene.bounds() {
                    self.camera.fit(&b, self.aspect());
                }
            }
            Command::Preset(p) => {
                if let Some(b) = self.scene.bounds() {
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
                self.scene.visible_cache = None;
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
                self.scene.visible_cache = None;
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
            Command::SetStreaming(on) => self.set_streaming(on),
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
            Command::ShowLayers(on) => self.state.show_layers = on,
            Command::ShowLog(on) => self.state.show_log = on,
            Command::ClearRecent => self.state.recent.clear(),
            Command::Pipeline(c) => {
                self.lend(|p| {
                    p.pipeline.apply(
                        c,
                        &mut p.state.show_pipeline,
                        &mut p.state.pipeline,
                        &mut p.host,
                    );
                });
            }
            Command::Grasp(c) => {
                self.lend(|p| p.grasp.apply(c, p.state, p.pipeline, &mut p.host));
            }
            Command::Cases(c) => {
                let then = self.lend(|p| p.cases.apply(c, &mut p.state.show_cases, &mut p.host));
                for c in then {
                    self.queue(c);
                }
            }
            Command::ResetLayout => self.layout = crate::app::tiles::Layout::default(),
        }
    }

    fn set_streaming(&mut self, on: bool) {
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

    /// Handles a finished job.
    pub(super) fn finish(&mut self, outcome: Outcome, captured: Vec<Captured>) {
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
                        self.scene.slots.len(),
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
                        self.scene.slots.len(),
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
            Outcome::Picked { purpose, paths } => self.dialog_chose(purpose, paths),
            Outcome::Model(result) => {
                self.lend(|p| {
                    p.pipeline
                        .model_loaded(result, &p.state.pipeline, &mut p.host);
                });
            }
            Outcome::Grasps(out) => {
                self.lend(|p| p.grasp.done(out, &mut p.host));
            }
            Outcome::GraspTools(t) => {
                self.lend(|p| {
                    p.grasp
                        .tools_ready(t, &p.state.pipeline.params.grasp, p.pipeline, &mut p.host);
                });
            }
            Outcome::Thumbnails { of, result } => {
                self.lend(|p| p.pipeline.thumbnails_done(&of, result, &mut p.host));
            }
        }
    }

    /// A file dialog's choice becomes the command it was opened for.
    fn dialog_chose(&mut self, purpose: DialogPurpose, paths: Vec<PathBuf>) {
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
            DialogPurpose::SaveSession => Command::Pipeline(PipelineCommand::SaveSession(first)),
            DialogPurpose::GraspModel => Command::Grasp(GraspCommand::SetModel(Some(first))),
            DialogPurpose::OpenBatch => Command::Cases(CasesCommand::OpenBatch(first)),
        });
    }

    /// Writes the camera as JSON (`tosc render --camera` reads it).
    fn save_view(&mut self, path: PathBuf) {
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
}
